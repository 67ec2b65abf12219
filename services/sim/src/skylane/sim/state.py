"""Plain array containers the world hands out: the kinematic state and the per-tick safety events."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class KinematicState:
    """Ground-truth kinematics of all M UAVs after a tick.

    positions_m, velocities_mps (M, 3) world frame; quaternions_xyzw (M, 4); euler_rad (M, 3) roll,
    pitch, yaw; angular_velocity_radps (M, 3) body rates p, q, r; rpm (M, 4) the RPMs last applied
    (0 for inactive UAVs); active (M,) bool.
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    quaternions_xyzw: np.ndarray
    euler_rad: np.ndarray
    angular_velocity_radps: np.ndarray
    rpm: np.ndarray
    active: np.ndarray


_NO_IDS = np.zeros(0, dtype=np.int64)
_NO_IDS.flags.writeable = False
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)
_NO_PAIRS.flags.writeable = False


@dataclass
class StepEvents:
    """What happened during one decision tick (checked on the state at the end of the tick).

    collisions (K, 2) int pairs i < j of active UAVs closer than d_safe; contacts (C, 2) pairs closer
    than crash_distance (a physical crash); the id arrays list UAVs; min_separation_m (M,) distance to
    the nearest other active UAV when it is closer than d_safe (inf otherwise: the search covers the close
    pairs only); clipped_per_uav (M,) RPM values clipped this tick.
    """

    tick: int
    collisions: np.ndarray
    contacts: np.ndarray
    no_fly_entries: np.ndarray
    out_of_airspace: np.ndarray
    ground_contacts: np.ndarray
    completed: np.ndarray
    deactivated: np.ndarray
    min_separation_m: np.ndarray
    clipped_per_uav: np.ndarray
    clip_count: int = 0
    nan_count: int = 0
    extra: dict[str, float] = field(default_factory=dict)

    @classmethod
    def empty(
        cls,
        n_uavs: int,
        tick: int = 0,
        *,
        collisions: np.ndarray = _NO_PAIRS,
        min_separation_m: np.ndarray | None = None,
        clipped_per_uav: np.ndarray | None = None,
        clip_count: int | None = None,
    ) -> StepEvents:
        """A tick where no UAV crashed, entered a no-fly zone, left or arrived (pairs within d_safe may exist);
        ``clip_count``: the sum of ``clipped_per_uav`` when the caller knows it."""
        if clipped_per_uav is None:
            clipped_per_uav = np.zeros(n_uavs, dtype=np.int64)
        return cls(
            tick=tick,
            collisions=collisions,
            contacts=_NO_PAIRS,
            no_fly_entries=_NO_IDS,
            out_of_airspace=_NO_IDS,
            ground_contacts=_NO_IDS,
            completed=_NO_IDS,
            deactivated=_NO_IDS,
            min_separation_m=np.full(n_uavs, np.inf) if min_separation_m is None else min_separation_m,
            clipped_per_uav=clipped_per_uav,
            clip_count=int(clipped_per_uav.sum()) if clip_count is None else clip_count,
        )
