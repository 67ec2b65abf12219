"""Sim benchmark: the naive gym-pybullet-drones-style loop vs Skylane's PyBullet and vectorized backends.

    .venv/bin/python bench/sim.py [--ticks 200] [--repeats 3] [--m 5 30 100] [--force-sweep]

All three fly the same 1.5 kg drone at 240 Hz physics / 20 Hz decisions with the motion decoder in the
loop (every tick: read the state, ``MotionDecoder.act`` for all UAVs, integrate one tick), every UAV
cruising toward its mission target at 15 m/s. The naive loop is written the way gym-pybullet-drones'
BaseAviary works in its PYB mode: a multi-link URDF (base + 4 propeller links + a centre-of-mass link,
all massless fixed joints, not merged), a per-drone Python loop with forces computed per drone in numpy
and 4 ``applyExternalForce`` + 1 ``applyExternalTorque`` per drone per sub-step, the state of every
drone read back after the control step. It applies no drag or ground effect (gym's PYB mode has none),
which only flatters it. Prints JSON: × real time (median of the repeats) per loop and M, and ratios
measured side by side in this one run, each by wall clock and by this process's CPU time (on a shared
machine the CPU-time figure is the one that does not count time spent waiting for a core).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as p

from skylane.schemas import DroneModel, Maneuver, PhysicsBackend, SemanticDirective, SimConfig
from skylane.sim.drone import load_drone_model
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder

log = logging.getLogger("bench.sim")


def multilink_urdf(drone: DroneModel) -> str:
    """gym-pybullet-drones' layout (cf2x.urdf): base + prop0..3 + center_of_mass_link on fixed joints."""
    ixx, iyy, izz = drone.inertia_kgm2
    a = drone.arm_length_m / np.sqrt(2.0)
    rotors = [(-a, a), (-a, -a), (a, -a), (a, a)]
    links = [
        f"""<link name="base_link"><inertial><origin xyz="0 0 0"/><mass value="{drone.mass_kg}"/>
<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
<collision><geometry><box size="0.62 0.62 0.12"/></geometry></collision></link>"""
    ]
    names = [f"prop{k}_link" for k in range(4)] + ["center_of_mass_link"]
    xyz = [(x, y, 0.0) for x, y in rotors] + [(0.0, 0.0, 0.0)]
    for name, (x, y, z) in zip(names, xyz, strict=True):
        links.append(
            f"""<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="0"/>
<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
<joint name="{name}_joint" type="fixed"><parent link="base_link"/><child link="{name}"/>
<origin xyz="{x} {y} {z}"/></joint>"""
        )
    return f'<?xml version="1.0"?><robot name="naive">{"".join(links)}</robot>'


class NaiveLoop:
    """The reference: per-drone Python loop, PyBullet force/torque calls per drone per sub-step.

    physics="pyb": gym-pybullet-drones' PYB mode (thrust and yaw torque only, state read after the
    control step). physics="pyb_gnd_drag": its PYB_GND_DRAG mode, the same physics as Skylane's
    backends (thrust, torque, ground effect, drag): the state of every drone is read every sub-step
    and ground effect (getLinkStates + 4 forces) and drag (1 force) are added per drone.
    """

    def __init__(self, drone: DroneModel, origins: np.ndarray, substeps: int, physics_hz: int, physics: str) -> None:
        self.drone, self.substeps, self.physics = drone, substeps, physics
        self.dir = tempfile.TemporaryDirectory()
        path = Path(self.dir.name) / "naive.urdf"
        path.write_text(multilink_urdf(drone))
        self.cid = p.connect(p.DIRECT)
        p.setGravity(0, 0, -drone.gravity_mps2, physicsClientId=self.cid)
        p.setTimeStep(1.0 / physics_hz, physicsClientId=self.cid)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.cid), physicsClientId=self.cid)
        self.ids = [
            p.loadURDF(str(path), xyz.tolist(), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.cid)
            for xyz in origins
        ]
        for uid in self.ids:
            p.changeDynamics(uid, -1, linearDamping=0, angularDamping=0, physicsClientId=self.cid)
        self.drag = np.asarray(drone.drag_coeff_n_s_per_m)
        self._state = self.state()

    def _physics(self, rpm: np.ndarray, nth: int) -> None:
        # as BaseAviary._physics: forces and torques computed per drone, per sub-step
        forces = np.array(rpm**2) * self.drone.kf_n_per_rpm2
        torques = np.array(rpm**2) * self.drone.km_nm_per_rpm2
        z_torque = torques[0] - torques[1] + torques[2] - torques[3]
        for i in range(4):
            p.applyExternalForce(
                self.ids[nth],
                i,
                forceObj=[0, 0, forces[i]],
                posObj=[0, 0, 0],
                flags=p.LINK_FRAME,
                physicsClientId=self.cid,
            )
        p.applyExternalTorque(
            self.ids[nth], 4, torqueObj=[0, 0, z_torque], flags=p.LINK_FRAME, physicsClientId=self.cid
        )

    def _ground_effect(self, rpm: np.ndarray, nth: int) -> None:
        # as BaseAviary._groundEffect: propeller heights from the link states, 4 more forces
        d = self.drone
        link_states = p.getLinkStates(
            self.ids[nth],
            linkIndices=[0, 1, 2, 3, 4],
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=self.cid,
        )
        heights = np.maximum(np.array([link_states[i][0][2] for i in range(4)]), 1e-3)
        gain = np.minimum(d.ground_effect_coeff * (d.prop_radius_m / (4 * heights)) ** 2, d.ground_effect_max_gain)
        extra = np.array(rpm**2) * d.kf_n_per_rpm2 * gain
        euler = self._state[2][nth]
        if np.abs(euler[0]) < np.pi / 2 and np.abs(euler[1]) < np.pi / 2:
            for i in range(4):
                p.applyExternalForce(
                    self.ids[nth],
                    i,
                    forceObj=[0, 0, extra[i]],
                    posObj=[0, 0, 0],
                    flags=p.LINK_FRAME,
                    physicsClientId=self.cid,
                )

    def _drag(self, nth: int) -> None:
        # as BaseAviary._drag: body-frame drag from the world velocity, one force on the base
        rot = np.array(p.getMatrixFromQuaternion(self._quats[nth])).reshape(3, 3)
        drag = -self.drag * (rot.T @ self._state[1][nth])
        p.applyExternalForce(
            self.ids[nth], -1, forceObj=drag.tolist(), posObj=[0, 0, 0], flags=p.LINK_FRAME, physicsClientId=self.cid
        )

    def step(self, rpm: np.ndarray) -> None:
        full = self.physics == "pyb_gnd_drag"
        for _ in range(self.substeps):
            if full:
                self._state = self.state()
            for i in range(len(self.ids)):
                self._physics(rpm[i, :], i)
                if full:
                    self._ground_effect(rpm[i, :], i)
                    self._drag(i)
            p.stepSimulation(physicsClientId=self.cid)
        self._state = self.state()

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        pos, euler, vel, rates, quats = [], [], [], [], []
        for uid in self.ids:
            xyz, q = p.getBasePositionAndOrientation(uid, physicsClientId=self.cid)
            v, w = p.getBaseVelocity(uid, physicsClientId=self.cid)
            pos.append(xyz)
            quats.append(q)
            euler.append(p.getEulerFromQuaternion(q))
            vel.append(v)
            rot = np.reshape(p.getMatrixFromQuaternion(q), (3, 3))
            rates.append(rot.T @ np.asarray(w))
        self._quats = quats
        return np.array(pos), np.array(vel), np.array(euler), np.array(rates)

    def close(self) -> None:
        p.disconnect(self.cid)
        self.dir.cleanup()


def _decoder(drone: DroneModel, origins: np.ndarray, targets: np.ndarray, tick_s: float) -> MotionDecoder:
    dec = MotionDecoder(drone, len(origins), tick_s)
    for i in range(len(origins)):
        dec.set_directive(i, SemanticDirective(maneuver=Maneuver.cruise, speed_mps=15.0), origins[i], targets[i])
    return dec


def run_naive(m: int, ticks: int, physics: str) -> tuple[float, float]:
    cfg = SimConfig()
    with World(SimConfig(backend=PhysicsBackend.vectorized), m, 1) as w:  # only for the seeded missions
        origins, targets = w.origins_m, w.targets_m
    drone = load_drone_model()
    loop = NaiveLoop(drone, origins, cfg.substeps, cfg.physics_hz, physics)
    dec = _decoder(drone, origins, targets, cfg.tick_s)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(ticks):
            pos, vel, euler, rates = loop._state
            loop.step(dec.act(pos, vel, euler, rates))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        loop.close()
    return ticks * cfg.tick_s / wall, ticks * cfg.tick_s / cpu


def run_world(backend: str, m: int, ticks: int, decoder: bool = True) -> tuple[float, float]:
    cfg = SimConfig(backend=PhysicsBackend(backend))
    with World(cfg, m, 1) as w:
        dec = _decoder(w.drone, w.origins_m, w.targets_m, cfg.tick_s)
        hover = np.full((m, 4), w.hover_rpm)

        def tick() -> None:
            s = w.state()
            rpm = dec.act(s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps) if decoder else hover
            w.step(rpm)

        tick()  # JIT warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(ticks):
            tick()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        left = int((~w.active).sum())
        if left:
            log.warning("%s, M=%d: %d UAVs left the episode (contact/completion) during the run", backend, m, left)
    return ticks * cfg.tick_s / wall, ticks * cfg.tick_s / cpu


def force_rate_sweep(ticks: int) -> dict[str, dict[str, float]]:
    """PyBullet backend at each force-update rate: × real time at M = 30 and the cross-validation gap.

    The gap is the largest position difference to the vectorized backend over the 10 s replayed flight
    of tests/sim/test_cross_validation.py (hover, 10 m climb, 20 m lateral waypoint).
    """
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim"))
    from test_cross_validation import ORIGIN, TARGET, _closed_loop_rpms

    rpms = _closed_loop_rpms()

    def replay(cfg: SimConfig) -> np.ndarray:
        with World(cfg, 1, 0) as w:
            w.reset(0, ORIGIN, TARGET)
            out = []
            for rpm in rpms:
                w.step(rpm)
                out.append(w.state().positions_m[0])
        return np.array(out)

    ref = replay(SimConfig(backend=PhysicsBackend.vectorized, no_fly_zones=[]))
    out = {}
    for hz in (240, 120, 80, 60, 40, 20):
        gap = np.linalg.norm(replay(SimConfig(pybullet_force_hz=hz, no_fly_zones=[])) - ref, axis=1).max()
        cfg = SimConfig(pybullet_force_hz=hz)
        with World(cfg, 30, 1) as w:
            rpm = np.full((30, 4), w.hover_rpm)
            w.step(rpm)
            c0 = time.process_time()
            for _ in range(ticks):
                w.step(rpm)
            x_cpu = ticks * cfg.tick_s / (time.process_time() - c0)
        out[f"{hz}Hz"] = {"x_realtime_cpu_m30_no_decoder": round(x_cpu, 1), "xval_max_position_gap_m": round(gap, 4)}
    return out


def plane_cost(steps: int = 2400, m: int = 30) -> dict[str, float]:
    """CPU µs per 240 Hz stepSimulation with M drones at cruise altitude: without a ground plane (the
    backend's state up there) and with an infinite plane in the world."""
    out = {}
    for label, with_plane in (("no_plane_us", False), ("with_plane_us", True)):
        with World(SimConfig(pybullet_force_hz=240), m, 1) as w:
            cid = w.backend.cid
            if with_plane:
                p.createMultiBody(0.0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
            c0 = time.process_time()
            for _ in range(steps):
                p.stepSimulation(physicsClientId=cid)
            out[label] = round((time.process_time() - c0) / steps * 1e6, 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200, help="decision ticks per measurement (0.05 s each)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--m", type=int, nargs="+", default=[5, 30, 100])
    ap.add_argument("--force-sweep", action="store_true", help="also sweep sim.pybullet_force_hz")
    args = ap.parse_args()
    results: dict[str, dict[str, float]] = {}
    for m in args.m:
        ticks = max(20, args.ticks * 30 // max(m, 30))  # keep the naive loop at M = 100 bounded
        names = ("naive", "naive_pyb", "pybullet", "vectorized", "pybullet_no_decoder", "vectorized_no_decoder")
        runs: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
        for _ in range(args.repeats):  # interleaved so machine load hits all of them alike
            runs["naive"].append(run_naive(m, ticks, "pyb_gnd_drag"))
            runs["naive_pyb"].append(run_naive(m, ticks, "pyb"))
            runs["pybullet"].append(run_world("pybullet", m, ticks))
            runs["vectorized"].append(run_world("vectorized", m, ticks))
            runs["pybullet_no_decoder"].append(run_world("pybullet", m, ticks, decoder=False))
            runs["vectorized_no_decoder"].append(run_world("vectorized", m, ticks, decoder=False))
        row: dict[str, float] = {"ticks": ticks}
        for clock, col in (("wall", 0), ("cpu", 1)):
            x = {k: float(np.median([r[col] for r in v])) for k, v in runs.items()}
            row |= {
                f"naive_x_realtime_{clock}": round(x["naive"], 2),
                f"naive_pyb_x_realtime_{clock}": round(x["naive_pyb"], 2),
                f"pybullet_x_realtime_{clock}": round(x["pybullet"], 2),
                f"vectorized_x_realtime_{clock}": round(x["vectorized"], 2),
                f"pybullet_no_decoder_x_realtime_{clock}": round(x["pybullet_no_decoder"], 2),
                f"vectorized_no_decoder_x_realtime_{clock}": round(x["vectorized_no_decoder"], 2),
                f"pybullet_over_naive_{clock}": round(x["pybullet"] / x["naive"], 2),
                f"pybullet_over_naive_pyb_{clock}": round(x["pybullet"] / x["naive_pyb"], 2),
                f"vectorized_over_naive_{clock}": round(x["vectorized"] / x["naive"], 2),
                f"vectorized_over_pybullet_{clock}": round(x["vectorized"] / x["pybullet"], 2),
            }
        results[f"M={m}"] = row
    print(
        json.dumps(
            {
                "bench": "sim",
                "physics_hz": 240,
                "decision_hz": 20,
                "decoder_in_loop": True,
                "repeats": args.repeats,
                "python": platform.python_version(),
                "load_average_1m": round(os.getloadavg()[0], 2),
                "cpus": os.cpu_count(),
                "pybullet_api": p.getAPIVersion(),
                "results": results,
                **({"pybullet_force_hz_sweep": force_rate_sweep(args.ticks)} if args.force_sweep else {}),
                "pybullet_step_cost_m30": plane_cost(),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
