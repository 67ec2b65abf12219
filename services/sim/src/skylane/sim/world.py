"""The physical world of one episode: missions, a physics backend, RPM sanitising and per-tick safety.

``World`` is what the sim's tick loop drives. Both backends ('pybullet', 'vectorized') sit behind the
same API. A UAV that completes its mission or crashes (ground contact, physical contact with another
UAV, leaving the airspace) becomes inactive: it is taken out of the physics (PyBullet removes the
body; the vectorized backend stops integrating it), its state stays frozen where it left with zero
velocity and 0 RPM, and it takes no further part in separation, no-fly or neighbour checks.
"""

from __future__ import annotations

import functools

import numpy as np

from skylane.schemas import DroneModel, PhysicsBackend, RewardConfig, SimConfig, UavKinematics, WorldState
from skylane.schemas.nodes import HAPS, NO_NODE

from .backend_pybullet import PyBulletBackend
from .backend_vectorized import VectorizedBackend
from .drone import hover_rpm, load_drone_model
from .dynamics import quat_to_euler
from .kernels.metrics import node_changes, tick_sums
from .kernels.pairs import pair_list
from .kernels.safety import CONTACT, GROUND, NO_FLY, OUTSIDE, REACHED, all_within, distances, step_checks
from .missions import generate_missions, validate_scenario
from .observation import Observations, observe
from .rewards import mission_lengths, uav_rewards
from .state import KinematicState, StepEvents


class World:
    """M UAVs on the aerial highway. Construct once, ``reset`` per episode, ``step`` once per tick."""

    def __init__(self, config: SimConfig, n_uavs: int, seed: int, drone: DroneModel | None = None) -> None:
        validate_scenario(config, n_uavs)
        self.config = config
        self.n_uavs = n_uavs
        self.drone = drone or load_drone_model(config.drone_model)
        self.hover_rpm = hover_rpm(self.drone)
        if config.backend == PhysicsBackend.pybullet:
            self.backend: PyBulletBackend | VectorizedBackend = PyBulletBackend(self.drone, config)
        else:
            self.backend = VectorizedBackend(self.drone, config)
        self._half_extents = np.asarray(self.drone.body_half_extents_m, dtype=float)
        self._bounds = np.asarray(config.airspace_m, dtype=float)
        self._zones = np.array(
            [(*z.center_xy_m, z.radius_m, z.height_m) for z in config.no_fly_zones], dtype=float
        ).reshape(-1, 4)
        self.reset(seed)

    # -- episode -----------------------------------------------------------------------------
    def reset(self, seed: int, origins_m: np.ndarray | None = None, targets_m: np.ndarray | None = None) -> None:
        """New episode in place: missions given here, else ``sim.missions``, else seeded; UAVs hover at origins."""
        self.seed = seed
        if (origins_m is None or targets_m is None) and self.config.missions is not None:
            if len(self.config.missions) != self.n_uavs:
                raise ValueError(
                    f"sim.missions has {len(self.config.missions)} entries for {self.n_uavs} UAVs: give one per UAV"
                )
            origins_m = [m.origin_m for m in self.config.missions]
            targets_m = [m.target_m for m in self.config.missions]
        if origins_m is None or targets_m is None:
            origins, targets = generate_missions(self.config, self.n_uavs, np.random.default_rng(seed))
        else:
            origins, targets = np.array(origins_m, dtype=float), np.array(targets_m, dtype=float)
            if origins.shape != (self.n_uavs, 3) or targets.shape != (self.n_uavs, 3):
                raise ValueError(f"origins_m and targets_m must both have shape ({self.n_uavs}, 3)")
        self.origins_m: np.ndarray = origins
        self.targets_m: np.ndarray = targets
        self.backend.reset(origins)
        self.tick = 0
        self.active = np.ones(self.n_uavs, dtype=bool)
        self._all_active = True  # until the first UAV leaves: no masking needed
        self._no_clips = np.zeros(self.n_uavs, dtype=np.int64)
        self._no_clips.flags.writeable = False
        self.rpm = np.full((self.n_uavs, 4), self.hover_rpm)
        self.clip_count = 0
        self.nan_count = 0
        self.completed_mask = np.zeros(self.n_uavs, dtype=bool)
        self.crashed_mask = np.zeros(self.n_uavs, dtype=bool)
        self.last_events = StepEvents.empty(self.n_uavs)
        self._state: KinematicState | None = None
        self._target_dist: np.ndarray | None = None  # (M,) distance to target after the last step

    @property
    def sim_time_s(self) -> float:
        return self.tick * self.config.tick_s

    # -- physics -----------------------------------------------------------------------------
    def sanitize_rpm(self, rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Clip RPMs (M, 4) into [rpm_min, rpm_max]; NaN/inf become hover RPM. Returns (rpm, per-UAV count, nans)."""
        rpm = np.asarray(rpm, dtype=float)
        if rpm.shape != (self.n_uavs, 4):
            raise ValueError(f"rpm must have shape ({self.n_uavs}, 4), got {rpm.shape}")
        lo, hi = self.drone.rpm_min, self.drone.rpm_max
        if all_within(np.ascontiguousarray(rpm), lo, hi):  # the usual tick: one compiled pass, nothing clipped
            return rpm.copy(), self._no_clips, 0
        ok = (rpm >= lo) & (rpm <= hi)  # False for NaN too
        bad_value = ~np.isfinite(rpm)
        clean = np.clip(np.where(bad_value, self.hover_rpm, rpm), lo, hi)
        per_uav = (~ok).sum(axis=1) * self.active
        return clean, per_uav, int((bad_value.any(axis=1) & self.active).sum())

    def step(self, rpm: np.ndarray) -> StepEvents:
        """Advance one decision tick (physics_hz/decision_hz sub-steps) with the RPMs (M, 4) held."""
        clean, per_uav, nans = self.sanitize_rpm(rpm)
        if not self._all_active:
            clean[~self.active] = 0.0
        self.backend.step(clean, self.active)
        self.rpm = clean
        self.tick += 1
        self._state = None
        events = self._check(per_uav)
        events.nan_count = nans
        self.clip_count += events.clip_count
        self.nan_count += nans
        self.last_events = events
        return events

    def _check(self, clipped_per_uav: np.ndarray) -> StepEvents:
        pos, quat = self.backend.pos, self.backend.quat  # read-only here: no copies
        active, m, c = self.active, self.n_uavs, self.config
        flags, min_sep, self._target_dist = np.empty(m, dtype=np.int64), np.empty(m), np.empty(m)
        pairs, touching = step_checks(
            pos,
            quat,
            active,
            self.targets_m,
            self._zones,
            self._bounds,
            self._half_extents,
            c.d_safe_m,
            c.crash_distance_m,
            c.target_radius_m,
            flags,
            min_sep,
            self._target_dist,
        )
        engine_ground = self.backend.ground_contacts()
        if engine_ground is not None:
            flags[engine_ground] |= GROUND
        if not np.count_nonzero(flags):  # the common tick: nothing happened (pairs need flags only when touching)
            return StepEvents.empty(
                self.n_uavs,
                self.tick,
                collisions=pairs,
                min_separation_m=min_sep,
                clipped_per_uav=clipped_per_uav,
                clip_count=0 if clipped_per_uav is self._no_clips else None,
            )
        crashed = (flags & (GROUND | OUTSIDE | CONTACT)) != 0
        completed = ((flags & REACHED) != 0) & ~crashed
        self.completed_mask |= completed
        self.crashed_mask |= crashed
        leave_ids = np.flatnonzero(crashed | completed)
        if leave_ids.size:
            self.backend.deactivate(leave_ids)
            self.active = active & ~(crashed | completed)
            self._all_active = False
            self.rpm[leave_ids] = 0.0
        return StepEvents(
            tick=self.tick,
            collisions=pairs,
            contacts=pairs[touching],
            no_fly_entries=np.flatnonzero(flags & NO_FLY),
            out_of_airspace=np.flatnonzero(flags & OUTSIDE),
            ground_contacts=np.flatnonzero(flags & GROUND),
            completed=np.flatnonzero(completed),
            deactivated=leave_ids,
            min_separation_m=min_sep,
            clipped_per_uav=clipped_per_uav,
            clip_count=int(clipped_per_uav.sum()),
        )

    # -- views -------------------------------------------------------------------------------
    def state(self) -> KinematicState:
        """The state after the last tick, read once per tick and shared by every view (do not mutate it)."""
        if self._state is None:
            self._state = self._read_state()
        return self._state

    def _read_state(self) -> KinematicState:
        pos, vel, quat, omega = self.backend.read_state()
        return KinematicState(
            positions_m=pos,
            velocities_mps=vel,
            quaternions_xyzw=quat,
            euler_rad=quat_to_euler(quat),
            angular_velocity_radps=omega,
            rpm=self.rpm.copy(),
            active=self.active.copy(),
        )

    def observe(self, rng: np.random.Generator) -> Observations:
        """Noisy per-UAV readings and neighbours (see :mod:`.observation` for the noise model)."""
        return observe(self.state(), self.config, rng)

    def transport_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance to target (M,), rpm (M, 4), euler (M, 3)) for R_tran = α1·P(d) − α2‖a_mot‖² − α3‖θ‖² (rewards)."""
        s = self.state()
        # the distances of the last step's checks (the same positions), computed there in the same pass
        dist = self._target_dist if self._target_dist is not None else distances(s.positions_m, self.targets_m)
        return dist, s.rpm, s.euler_rad

    def world_state(self, episode_id: str, tick: int | None = None) -> WorldState:
        """The WorldState message for the current tick (events are those of the last step)."""
        s = self.state()
        ev = self.last_events
        pos, vel = s.positions_m.tolist(), s.velocities_mps.tolist()
        eul, rates, rpm = s.euler_rad.tolist(), s.angular_velocity_radps.tolist(), s.rpm.tolist()
        # Built without validation: every value comes from this process's own arrays, and this runs
        # every tick (receivers validate what arrives anyway).
        uavs = [
            UavKinematics.model_construct(
                position_m=tuple(pos[i]),
                velocity_mps=tuple(vel[i]),
                euler_rad=tuple(eul[i]),
                angular_velocity_radps=tuple(rates[i]),
                rpm=tuple(rpm[i]),
            )
            for i in range(self.n_uavs)
        ]
        tick = self.tick if tick is None else tick
        return WorldState.model_construct(
            schema_version="1.0",
            episode_id=episode_id,
            tick=tick,
            sim_time_s=tick * self.config.tick_s,
            uavs=uavs,
            targets_m=[tuple(t) for t in self.targets_m.tolist()],
            active=s.active.tolist(),
            collisions=[(int(i), int(j)) for i, j in ev.collisions],
            no_fly_entries=ev.no_fly_entries.tolist(),
            out_of_airspace=ev.out_of_airspace.tolist(),
            ground_contacts=ev.ground_contacts.tolist(),
            completed=ev.completed.tolist(),
        )

    def close(self) -> None:
        self.backend.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@functools.cache
def warm_up(backend: PhysicsBackend, drone_model: str) -> None:
    """Load the per-tick kernels with the argument types of an episode's calls, once a process, by one
    throwaway tick of a two-UAV world (observe, step, safety checks, rewards as the runner computes them).

    numba loads a cached kernel's machine code on its first call (seconds when it has to compile): without
    this, that lands in the first ticks of the timed loop."""
    cfg = SimConfig(backend=backend, drone_model=drone_model)
    with World(cfg, 2, seed=0) as w:
        w.observe(np.random.default_rng(0))
        w.step(np.full((2, 4), w.hover_rpm))
        dist, rpm, euler = w.transport_terms()
        pair_list(w.state().positions_m, w.state().active, 2.0 * cfg.d_safe_m)  # metrics: close encounters
        length = mission_lengths(w.origins_m, w.targets_m, cfg.target_radius_m)
        no = np.zeros(2, dtype=bool)
        r = uav_rewards(dist, rpm, euler, np.zeros(2), no, np.asarray([False, False]), RewardConfig(), length)
        tick_sums(r, no, np.zeros(2), np.zeros(2), no, np.zeros((2, 4)))  # the metrics' reductions
        node_changes(np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64), no, NO_NODE, HAPS)
