"""Observation builders (UAV and HAPS) shared by the discretization and rule tests."""

from __future__ import annotations

from skylane.schemas import HapsMetaObservation, HapsUserState, Neighbour, UavObservation


def obs(**kw) -> UavObservation:
    base = dict(
        episode_id="ep",
        tick=0,
        uav_id=0,
        position_m=(100.0, 100.0, 150.0),
        velocity_mps=(10.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(9000.0, 9000.0, 9000.0, 9000.0),
        target_m=(900.0, 100.0, 150.0),
        serving_node=2,
        sinr_db=7.0,
    )
    base.update(kw)
    return UavObservation(**base)


def nb(rel, vel=(0.0, 0.0, 0.0), uid=1) -> Neighbour:
    return Neighbour(uav_id=uid, rel_position_m=rel, rel_velocity_mps=vel)


def meta(load=120e6, users=((0, 30e6), (1, 10e6), (2, 80e6)), offloaded=(), cand=None) -> HapsMetaObservation:
    return HapsMetaObservation(
        episode_id="ep",
        tick=100,
        load_bps=load,
        capacity_bps=100e6,
        capacity_remaining_bps=100e6 - load,
        haps_users=[HapsUserState(uav_id=i, distance_m=20000.0, weighted_rate_bps=r, rate_bps=r) for i, r in users],
        distances_m=[20000.0] * 6,
        offloaded=list(offloaded),
        candidate_rates_bps=list(cand or []),
        bs_loads=[1, 2, 0, 5],
        n_uavs=6,
    )
