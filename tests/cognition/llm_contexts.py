"""Observation → context builders shared by the LLM backend tests (real T(o) from skylane.cognition.discretize)."""

from __future__ import annotations

from uav_builders import nb, obs

from skylane.cognition.discretize import features_text, haps_features, uav_features
from skylane.cognition.policy import HapsContext, ReflectionContext, UavContext
from skylane.schemas import HapsMetaObservation, HapsUserState, MemoryHit, MemoryRecord, UavObservation


def uav_obs(uav_id: int = 0, x_m: float = 10.0, neighbour_m: float | None = 12.0) -> UavObservation:
    nbs = [] if neighbour_m is None else [nb((neighbour_m, 0, 0), vel=(-3, 0, 0), uid=9)]
    return obs(
        episode_id="ep-test",
        tick=20,
        uav_id=uav_id,
        position_m=(x_m, 20.0, 110.0),
        velocity_mps=(8.0, 0, 0),
        rpm=(1, 1, 1, 1),
        target_m=(900.0, 20.0, 110.0),
        sinr_db=3.2,
        rate_bps=4.2e6,
        neighbours=nbs,
        last_reward=[0.5, 1.0, 0.0, 0.0],
    )


def memory_hits(features: dict[str, str], n: int = 2) -> list[MemoryHit]:
    return [
        MemoryHit(
            distance=0.1 * (i + 1),
            record=MemoryRecord(
                embedding=[0.0],
                observation=features_text(features),
                action="cruise at 10 m/s",
                reward=[1.0, 2.0, -3.0, 0.0],
                correction="slow down before the neighbour closes in" if i else "",
            ),
        )
        for i in range(n)
    ]


def uav_ctx(uav_id: int = 0, memories: int = 2, **kw) -> UavContext:
    obs = uav_obs(uav_id, **kw)
    f = uav_features(obs)
    return UavContext(
        agent_id=f"uav-{uav_id}", tick=obs.tick, observation=obs, features=f, memories=memory_hits(f, memories)
    )


def haps_obs(over: bool = True) -> HapsMetaObservation:
    load = 120e6 if over else 40e6
    return HapsMetaObservation(
        episode_id="ep-test",
        tick=100,
        load_bps=load,
        capacity_bps=100e6,
        capacity_remaining_bps=100e6 - load,
        haps_users=[
            HapsUserState(uav_id=3, distance_m=20000, weighted_rate_bps=2e6, rate_bps=3e6),
            HapsUserState(uav_id=5, distance_m=21000, weighted_rate_bps=9e6, rate_bps=9e6),
        ],
        distances_m=[2e4] * 6,
        offloaded=[1],
        candidate_rates_bps=[1e6] * 6,
        bs_loads=[3, 5],
        n_uavs=6,
    )


def haps_ctx(over: bool = True) -> HapsContext:
    obs = haps_obs(over)
    f = haps_features(obs)
    return HapsContext(tick=obs.tick, observation=obs, features=f, memories=memory_hits(f, 1))


def reflection_ctx() -> ReflectionContext:
    ctx = uav_ctx()
    return ReflectionContext(
        tier="uav",
        agent_id="uav-0",
        tick=20,
        features=ctx.features,
        action="cruise at 10 m/s; tele stay",
        reward=[0.1, 0.2, -30.0, 0.0],
        scalar_reward=-29.7,
    )
