"""Observation builders shared by the discretization and rule tests."""

from __future__ import annotations

from skylane.schemas import Neighbour, UavObservation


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
