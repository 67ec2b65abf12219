"""Assembling each UAV's partial observation o^m_t from the world (noisy kinematics, neighbours) and the
network state (serving node, distance, SINR, rates), plus its last reward and the HAPS directive naming it.

Messages are built with ``model_construct`` from values this process computed itself: validation would
cost ~1 ms per tick at M = 30 and adds nothing for data that never came from outside.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import HapsActionKind, HapsDirective, Neighbour, NetworkState, UavObservation


def build_observations(
    world,
    rng: np.random.Generator,
    episode_id: str,
    tick: int,
    net: NetworkState,
    last_reward: np.ndarray | None,
    directive: HapsDirective | None,
    llm_tick: bool,
    haps_tick: bool,
) -> list[UavObservation]:
    """One observation per UAV (index = UAV id)."""
    o = world.observe(rng)
    n = len(o.position_m)
    pos, vel = o.position_m.tolist(), o.velocity_mps.tolist()
    eul, rates, rpm = o.euler_rad.tolist(), o.angular_velocity_radps.tolist(), o.rpm.tolist()
    targets = np.asarray(world.targets_m).tolist()
    named: dict[int, str] = {}
    if directive is not None and directive.action is not HapsActionKind.idle:
        named = dict.fromkeys(directive.uav_ids, directive.action.value)
    rewards = last_reward.tolist() if last_reward is not None else None
    cuts = o.nb_offsets.tolist()
    rel_p, rel_v = o.nb_rel_position_m.tolist(), o.nb_rel_velocity_mps.tolist()
    nb = [
        Neighbour.model_construct(uav_id=j, rel_position_m=tuple(rp), rel_velocity_mps=tuple(rv))
        for j, rp, rv in zip(o.nb_ids.tolist(), rel_p, rel_v, strict=True)
    ]
    serving, dist_m, sinr = net.serving_node, net.serving_distance_m, net.sinr_db
    rate, wr = net.rate_bps, net.weighted_rate_bps
    return [
        UavObservation.model_construct(
            schema_version="1.0",
            episode_id=episode_id,
            tick=tick,
            uav_id=i,
            position_m=tuple(pos[i]),
            velocity_mps=tuple(vel[i]),
            euler_rad=tuple(eul[i]),
            angular_velocity_radps=tuple(rates[i]),
            rpm=tuple(rpm[i]),
            neighbours=nb[cuts[i] : cuts[i + 1]],
            target_m=tuple(targets[i]),
            serving_node=serving[i],
            serving_distance_m=dist_m[i],
            sinr_db=sinr[i],
            rate_bps=rate[i],
            weighted_rate_bps=wr[i],
            haps_directive=named.get(i),
            last_reward=rewards[i] if rewards is not None else None,
            llm_tick=llm_tick,
            haps_tick=haps_tick,
        )
        for i in range(n)
    ]
