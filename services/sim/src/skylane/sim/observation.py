"""Per-UAV observation inputs (the paper's õ^m_t): noisy own kinematics and neighbours in range.

Noise model (all seeded from the caller's ``np.random.Generator``, independent per UAV, axis and call):
additive zero-mean Gaussian with the scenario's std per quantity (``position_noise_std_m``,
``velocity_noise_std_mps``, ``attitude_noise_std_rad``, ``rate_noise_std_radps``, ``rpm_noise_std``);
yaw is wrapped back into (−π, π] and noisy RPMs are floored at 0. Neighbours are the other *active*
UAVs whose true distance is below ``perception_radius_m``; their relative position/velocity is the
difference of the two UAVs' noisy readings (each UAV broadcasts what its own sensors measure, as
ADS-B / Remote ID would), so both ends see consistent, equally noisy numbers.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from skylane.schemas import Neighbour, SimConfig

from .kernels.observation import noisy_readings
from .kernels.pairs import neighbour_ids
from .state import KinematicState


@dataclass
class NeighbourSet:
    """Neighbours of one UAV: ids (K,), rel_position_m (K, 3), rel_velocity_mps (K, 3) (neighbour − self)."""

    ids: np.ndarray
    rel_position_m: np.ndarray
    rel_velocity_mps: np.ndarray


@dataclass
class Observations:
    """Noisy readings for all M UAVs: arrays (M, 3) / rpm (M, 4); neighbours as flat arrays grouped by
    observer: UAV i's are rows ``nb_offsets[i]:nb_offsets[i + 1]`` of ``nb_ids`` (P,), ``nb_rel_position_m``
    (P, 3) and ``nb_rel_velocity_mps`` (P, 3) (flat, so a tick's messages are sliced from one ``tolist``)."""

    position_m: np.ndarray
    velocity_mps: np.ndarray
    euler_rad: np.ndarray
    angular_velocity_radps: np.ndarray
    rpm: np.ndarray
    nb_offsets: np.ndarray
    nb_ids: np.ndarray
    nb_rel_position_m: np.ndarray
    nb_rel_velocity_mps: np.ndarray

    @property
    def neighbours(self) -> list[NeighbourSet]:
        """One NeighbourSet per UAV."""
        o = self.nb_offsets
        return [
            NeighbourSet(self.nb_ids[a:b], self.nb_rel_position_m[a:b], self.nb_rel_velocity_mps[a:b])
            for a, b in zip(o[:-1].tolist(), o[1:].tolist(), strict=True)
        ]

    def message_fields(self, i: int) -> dict:
        """UAV i's kinematic fields of a ``UavObservation`` (the caller adds episode, tick, target, telecom)."""
        nb = self.neighbours[i]
        return {
            "uav_id": i,
            "position_m": tuple(self.position_m[i].tolist()),
            "velocity_mps": tuple(self.velocity_mps[i].tolist()),
            "euler_rad": tuple(self.euler_rad[i].tolist()),
            "angular_velocity_radps": tuple(self.angular_velocity_radps[i].tolist()),
            "rpm": tuple(self.rpm[i].tolist()),
            "neighbours": [
                Neighbour(uav_id=int(j), rel_position_m=tuple(rp), rel_velocity_mps=tuple(rv))
                for j, rp, rv in zip(
                    nb.ids.tolist(), nb.rel_position_m.tolist(), nb.rel_velocity_mps.tolist(), strict=True
                )
            ],
        }


@functools.lru_cache(maxsize=64)
def _stds(*stds: float) -> np.ndarray:
    """The kernel's (5,) noise stds, built once per set of values (the kernel only reads it)."""
    return np.array(stds, dtype=np.float64)


def observe(state: KinematicState, config: SimConfig, rng: np.random.Generator) -> Observations:
    m = state.positions_m.shape[0]
    stds = _stds(
        config.position_noise_std_m,
        config.velocity_noise_std_mps,
        config.attitude_noise_std_rad,
        config.rate_noise_std_radps,
        config.rpm_noise_std,
    )
    # One draw for the five noise arrays (position, velocity, attitude, rate: (M, 3) each; rpm (M, 4)), in
    # that order: the stream is the same as five rng.normal calls.
    z = rng.standard_normal(16 * m)
    # neighbours by the true distance (the search is over a grid of perception-radius cells)
    offsets = np.empty(m + 1, dtype=np.int64)
    ids = neighbour_ids(state.positions_m, state.active, config.perception_radius_m, offsets)
    out, rpm, rel = np.empty((4, m, 3)), np.empty((m, 4)), np.empty((2, ids.shape[0], 3))
    noisy_readings(
        state.positions_m,
        state.velocities_mps,
        state.euler_rad,
        state.angular_velocity_radps,
        state.rpm,
        z,
        stds,
        offsets,
        ids,
        out,
        rpm,
        rel,
    )
    pos, vel, euler, rates = out
    return Observations(pos, vel, euler, rates, rpm, offsets, ids, rel[0], rel[1])
