"""PyBullet backend (headless DIRECT): single-body drones, two API calls per drone per force update.

Per decision tick the rotor thrusts, X-configuration torques, drag and ground effect are computed for
all UAVs in one compiled call (:func:`.kernels.physics.pybullet_wrench`, the wrench law the vectorized
backend integrates) from the state read back at the start of the tick. At
each force update (``pybullet_force_hz``, default 80 Hz = every 3rd 240 Hz sub-step) one body-frame
force (collective thrust + drag) and one body-frame torque are applied per drone; PyBullet converts
them to the world frame with the body's orientation at that moment and holds them over its internal
sub-steps (``numSubSteps``), integrating at ``physics_hz``. The state is read back once per tick.
Drag and ground effect are held over the tick (their change within 50 ms is < 1 % of the thrust at
15 m/s). Ground contact is PyBullet's own contact detection against a static plane, which exists
only while some active drone is below ``GROUND_ARM_M``: an infinite plane overlaps every drone's
bounding box, so it would cost a narrow-phase test per drone per sub-step at cruise altitude
(``bench/sim.py``, ``pybullet_step_cost_m30``), and collision filters cannot drop those pairs once made.
"""

from __future__ import annotations

import tempfile
import weakref
from itertools import chain
from pathlib import Path

import numpy as np
import pybullet as p

from skylane.schemas import DroneModel, SimConfig

from .drone import urdf_text
from .dynamics import RotorModel
from .kernels.physics import pack_params, pybullet_wrench, store_states

_ORIGIN = (0.0, 0.0, 0.0)
#: The ground plane is in the PyBullet world while any active drone's lowest point is below this
#: altitude at the start of a tick (no UAV falls 20 m within one 50 ms tick).
GROUND_ARM_M = 20.0


class PyBulletBackend:
    name = "pybullet"

    def __init__(self, drone: DroneModel, config: SimConfig, maximal_coordinates: bool = True) -> None:
        self.model = RotorModel(drone)
        self._params = pack_params(self.model)
        self._half_extents = np.asarray(drone.body_half_extents_m, dtype=float)
        self.config = config
        self.substeps = config.physics_hz // config.decision_hz
        #: physics sub-steps per force update
        self.hold = config.physics_hz // config.pybullet_force_hz
        self.maximal = maximal_coordinates
        self._dir = tempfile.TemporaryDirectory(prefix="skylane-sim-")
        self._urdf = Path(self._dir.name) / f"{drone.name}.urdf"
        self._urdf.write_text(urdf_text(drone))
        self.cid = p.connect(p.DIRECT)
        # A World the caller forgets to close() must not leak its physics server.
        self._finalizer = weakref.finalize(self, _disconnect, self.cid)
        self.uids: list[int] = []
        self.plane = -1
        self.pos = self.vel = self.omega = np.zeros((0, 3))
        self.quat = np.zeros((0, 4))
        self._active = np.zeros(0, dtype=bool)

    def reset(self, origins_m: np.ndarray) -> None:
        cid = self.cid
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0.0, 0.0, -self.model.g, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.hold / self.config.physics_hz,
            numSubSteps=self.hold if self.hold > 1 else 0,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        self._plane_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        self.plane = -1
        self.uids = []
        for xyz in np.asarray(origins_m, dtype=float):
            # Without URDF_USE_INERTIA_FROM_FILE PyBullet recomputes inertia from the collision box.
            uid = p.loadURDF(
                str(self._urdf),
                xyz.tolist(),
                useMaximalCoordinates=self.maximal,
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )
            # Bullet damps every body by default (0.04); the paper's only damping is the drag term.
            p.changeDynamics(uid, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
            self.uids.append(uid)
        m = len(self.uids)
        self._active = np.ones(m, dtype=bool)

        self.pos = np.array(origins_m, dtype=float)
        self.vel = np.zeros((m, 3))
        self.omega = np.zeros((m, 3))
        self.quat = np.tile([0.0, 0.0, 0.0, 1.0], (m, 1))

    def step(self, rpm: np.ndarray, active: np.ndarray) -> None:
        idx = np.flatnonzero(active & self._active)
        if idx.size == 0:
            return
        model = self.model
        force, tau = np.empty((idx.size, 3)), np.empty((idx.size, 3))
        lowest = pybullet_wrench(
            self.pos,
            self.vel,
            self.quat,
            np.ascontiguousarray(rpm, dtype=np.float64),
            idx,
            self._params,
            model.rotors_body,
            self._half_extents,
            force,
            tau,
        )
        self._arm_ground(lowest < GROUND_ARM_M)
        uids = [self.uids[i] for i in idx.tolist()]
        jobs = list(zip(uids, force.tolist(), tau.tolist(), strict=True))
        # Positional arguments: PyBullet parses keywords on every call.
        apply_force, apply_torque, step = p.applyExternalForce, p.applyExternalTorque, p.stepSimulation
        cid, frame = self.cid, p.LINK_FRAME
        for _ in range(self.substeps // self.hold):
            for uid, f, t in jobs:
                apply_force(uid, -1, f, _ORIGIN, frame, cid)
                apply_torque(uid, -1, t, frame, cid)
            step(cid)
        self._read(idx, uids)

    def _arm_ground(self, low: bool) -> None:
        """Plane in the world while ``low`` (some active drone's lowest point below ``GROUND_ARM_M``)."""
        if low and self.plane < 0:
            self.plane = p.createMultiBody(0.0, self._plane_shape, physicsClientId=self.cid)
        elif not low and self.plane >= 0:
            p.removeBody(self.plane, physicsClientId=self.cid)
            self.plane = -1

    def _read(self, idx: np.ndarray, uids: list[int]) -> None:
        """State of UAVs ``idx`` (their bodies ``uids``) read back from PyBullet into the arrays."""
        cid = self.cid
        cids = [cid] * len(uids)
        pose = map(p.getBasePositionAndOrientation, uids, cids)  # ((x, y, z), (qx, qy, qz, qw)) each
        twist = map(p.getBaseVelocity, uids, cids)  # ((vx, vy, vz), (wx, wy, wz)) each, world frame
        # zip pulls pose then twist of each drone; the 13 floats of all drones flattened in C, no Python loop
        flat = chain.from_iterable(chain.from_iterable(chain.from_iterable(zip(pose, twist, strict=True))))
        s = np.fromiter(flat, np.float64, 13 * len(uids)).reshape(-1, 13)
        # PyBullet reports world-frame angular velocity; the contract's p, q, r are body rates.
        store_states(s, idx, self.pos, self.quat, self.vel, self.omega)

    def read_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.pos.copy(), self.vel.copy(), self.quat.copy(), self.omega.copy()

    def deactivate(self, ids: np.ndarray) -> None:
        """Remove the bodies from the PyBullet world; their last state stays frozen in the arrays."""
        for i in ids:
            if self._active[i]:
                p.removeBody(self.uids[i], physicsClientId=self.cid)
                self._active[i] = False
        self.vel[ids] = 0.0
        self.omega[ids] = 0.0

    def ground_contacts(self) -> np.ndarray:
        """(M,) bool: bodies PyBullet reports in contact with the ground plane this tick."""
        out = np.zeros(len(self.uids), dtype=bool)
        if self.plane < 0:
            return out
        contacts = p.getContactPoints(bodyA=self.plane, physicsClientId=self.cid)
        if contacts:
            index = {uid: i for i, uid in enumerate(self.uids)}
            for c in contacts:
                i = index.get(c[2])
                if i is not None and self._active[i]:
                    out[i] = True
        return out

    def close(self) -> None:
        self._finalizer()
        self.cid = -1
        self._dir.cleanup()


def _disconnect(cid: int) -> None:
    try:
        p.disconnect(physicsClientId=cid)
    except p.error:
        pass
