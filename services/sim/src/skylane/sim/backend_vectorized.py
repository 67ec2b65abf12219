"""Vectorized explicit-dynamics backend: all UAVs and all physics sub-steps of a tick in one compiled call."""

from __future__ import annotations

import numpy as np

from skylane.schemas import DroneModel, SimConfig

from .dynamics import RotorModel
from .kernels.physics import integrate_tick, pack_params


class VectorizedBackend:
    """Integrates the paper's equations itself (semi-implicit Euler at physics_hz).

    There is no contact solver: a UAV that reaches the ground is reported by the world's analytic
    check at the end of the tick and taken out of the episode, so nothing ever rests on (or falls
    through) the ground. Inactive UAVs are frozen where they left.
    """

    name = "vectorized"

    def __init__(self, drone: DroneModel, config: SimConfig) -> None:
        self.model = RotorModel(drone)
        self._params = pack_params(self.model)
        self.dt_s = 1.0 / config.physics_hz
        self.substeps = config.physics_hz // config.decision_hz
        self.pos = self.vel = self.omega = np.zeros((0, 3))
        self.quat = np.zeros((0, 4))

    def reset(self, origins_m: np.ndarray) -> None:
        m = origins_m.shape[0]
        self.pos = np.array(origins_m, dtype=float)
        self.vel = np.zeros((m, 3))
        self.omega = np.zeros((m, 3))
        self.quat = np.tile([0.0, 0.0, 0.0, 1.0], (m, 1))

    def step(self, rpm: np.ndarray, active: np.ndarray) -> None:
        """Advance one decision tick with RPMs (M, 4) held; only rows where active (M,) move."""
        idx = np.flatnonzero(active)
        if idx.size == 0:
            return
        integrate_tick(
            self.pos,
            self.vel,
            self.quat,
            self.omega,
            np.ascontiguousarray(rpm, dtype=np.float64),
            idx,
            self._params,
            self.model.rotors_body,
            self.substeps,
            self.dt_s,
        )

    def read_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(positions (M, 3), velocities (M, 3), quaternions xyzw (M, 4), body rates (M, 3)), copies."""
        return self.pos.copy(), self.vel.copy(), self.quat.copy(), self.omega.copy()

    def deactivate(self, ids: np.ndarray) -> None:
        self.vel[ids] = 0.0
        self.omega[ids] = 0.0

    def ground_contacts(self) -> None:
        """Contacts the engine itself detected: none here (the world's analytic check finds them)."""
        return None

    def close(self) -> None:
        pass
