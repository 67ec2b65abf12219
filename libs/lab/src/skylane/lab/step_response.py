"""Step responses of the motion decoder on the real physics: hover, 50 m climb, 200 m leg at 15 m/s, lane change.

``python -m skylane.lab.step_response [--backend pybullet] [--out runs/step-response.png]`` (the figure in
docs/physics.md is ``--out docs/decoder-step-response.png``)
flies the four manoeuvres side by side (one UAV each, 40 s, decoder fed the *noisy* observations as an
agent would be), prints the acceptance figures as JSON and saves the plot. The decoder test calls
:func:`run` and :func:`acceptance` on the same flights.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skylane.schemas import Maneuver, PhysicsBackend, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder

log = logging.getLogger("skylane.lab.step_response")

MANOEUVRES = ("hover", "climb_50m", "leg_200m_15mps", "lane_change_15m")
ORIGIN_X_M, ORIGIN_Z_M = 100.0, 150.0
LANES_Y_M = (200.0, 400.0, 600.0, 800.0)
LANE_CHANGE_AT_S = 5.0


@dataclass
class Flight:
    """Time series of one manoeuvre: t (T,), pos/vel/euler/rates (T, 3), rpm (T, 4), reference goal (3,)."""

    name: str
    t_s: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    rpm: np.ndarray
    goal: np.ndarray


def run(backend: str = "pybullet", duration_s: float = 40.0, seed: int = 0, noisy: bool = True) -> dict[str, Flight]:
    config = SimConfig(backend=PhysicsBackend(backend), no_fly_zones=[])
    origins = np.array([[ORIGIN_X_M, y, ORIGIN_Z_M] for y in LANES_Y_M])
    # The world's mission targets are far away so no UAV "completes" mid-manoeuvre.
    world_targets = np.array([[900.0, y, 290.0] for y in LANES_Y_M])
    goals = origins.copy()
    goals[1, 2] += 50.0
    goals[2, 0] += 200.0
    world = World(config, 4, seed)
    try:
        world.reset(seed, origins_m=origins, targets_m=world_targets)
        dec = MotionDecoder(world.drone, 4, config.tick_s, config.altitude_band_m)
        rng = np.random.default_rng(seed)
        far = origins + np.array([700.0, 0.0, 0.0])
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.hold), origins[0], origins[0])
        dec.set_directive(
            1, SemanticDirective(maneuver=Maneuver.climb, altitude_change_m=50.0, speed_mps=0.0), origins[1], origins[1]
        )
        dec.set_directive(2, SemanticDirective(maneuver=Maneuver.cruise, speed_mps=15.0), origins[2], goals[2])
        dec.set_directive(3, SemanticDirective(maneuver=Maneuver.cruise, speed_mps=10.0), origins[3], far[3])
        n_ticks = round(duration_s / config.tick_s)
        rec = {k: [] for k in ("pos", "vel", "euler", "rates", "rpm")}
        for k in range(n_ticks):
            if k == round(LANE_CHANGE_AT_S / config.tick_s):
                s = world.state()
                dec.set_directive(
                    3,
                    SemanticDirective(maneuver=Maneuver.lane_change_left, speed_mps=10.0, lane_offset_m=15.0),
                    s.positions_m[3],
                    far[3],
                )
            if noisy:
                o = world.observe(rng)
                rpm = dec.act(o.position_m, o.velocity_mps, o.euler_rad, o.angular_velocity_radps)
            else:
                s = world.state()
                rpm = dec.act(s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps)
            world.step(rpm)
            s = world.state()
            for key, arr in zip(
                rec, (s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps, s.rpm), strict=True
            ):
                rec[key].append(arr.copy())
        t = (np.arange(n_ticks) + 1) * config.tick_s
        arrays = {k: np.stack(v, axis=1) for k, v in rec.items()}  # (4, T, ·)
        goals[3] = origins[3]
        goals[3, 1] += 15.0  # the lane change's lateral target (track along +x)
        return {name: Flight(name, t, *(arrays[k][i] for k in rec), goals[i]) for i, name in enumerate(MANOEUVRES)}
    finally:
        world.close()


def acceptance(f: Flight, tail_s: float = 5.0) -> dict[str, float]:
    """Figures the issue's acceptance bounds are checked on (degrees for angles, rad/s for rates)."""
    tail = f.t_s > f.t_s[-1] - tail_s
    rp = np.degrees(f.euler[:, :2])
    out = {
        "max_abs_roll_deg": float(np.abs(rp[:, 0]).max()),
        "max_abs_pitch_deg": float(np.abs(rp[:, 1]).max()),
        "max_abs_rate_radps": float(np.abs(f.rates).max()),
        "tail_rms_rate_radps": float(np.sqrt(np.mean(f.rates[tail] ** 2))),
        "tail_std_tilt_deg": float(rp[tail].std(axis=0).max()),
        "peak_speed_mps": float(np.linalg.norm(f.vel[:, :2], axis=1).max()),
        "max_rpm": float(f.rpm.max()),
        "min_rpm": float(f.rpm.min()),
    }
    if f.name == "lane_change_15m":
        out["final_error_m"] = float(abs(f.pos[-1, 1] - f.goal[1]))
        out["final_altitude_error_m"] = float(abs(f.pos[-1, 2] - f.goal[2]))
    else:
        out["final_error_m"] = float(np.linalg.norm(f.pos[-1] - f.goal))
    if f.name == "hover":
        out["max_deviation_m"] = float(np.linalg.norm(f.pos - f.goal, axis=1).max())
    return out


def plot(flights: dict[str, Flight], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(flights), 4, figsize=(18, 3.2 * len(flights)), sharex=True)
    for row, f in zip(axes, flights.values(), strict=True):
        err = f.pos - f.goal
        if f.name == "leg_200m_15mps":
            row[0].plot(f.t_s, f.pos[:, 0] - f.pos[0, 0], label="along-track x (m)")
            row[0].plot(f.t_s, np.linalg.norm(f.vel[:, :2], axis=1) * 10, label="speed ×10 (m/s)")
        elif f.name == "lane_change_15m":
            row[0].plot(f.t_s, f.pos[:, 1] - f.pos[0, 1], label="lateral y (m)")
            row[0].plot(f.t_s, err[:, 2], label="altitude error (m)")
        else:
            for k, lab in enumerate("xyz"):
                row[0].plot(f.t_s, err[:, k], label=f"{lab} error (m)")
        row[0].set_ylabel(f.name)
        row[0].legend(fontsize=7)
        row[1].plot(f.t_s, np.degrees(f.euler[:, 0]), label="roll")
        row[1].plot(f.t_s, np.degrees(f.euler[:, 1]), label="pitch")
        for lim in (-15, 15):
            row[1].axhline(lim, color="r", ls="--", lw=0.8)
        row[1].set_title("roll / pitch (deg)", fontsize=8)
        row[1].legend(fontsize=7)
        for k, lab in enumerate("pqr"):
            row[2].plot(f.t_s, f.rates[:, k], label=lab)
        row[2].set_title("body rates (rad/s)", fontsize=8)
        row[2].legend(fontsize=7)
        for k in range(4):
            row[3].plot(f.t_s, f.rpm[:, k], lw=0.8, label=f"P{k + 1}")
        row[3].set_title("rotor RPM", fontsize=8)
        row[3].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Motion decoder step responses (1.5 kg quad, 20 Hz decisions, 240 Hz physics, noisy observations)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="pybullet", choices=[b.value for b in PhysicsBackend])
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("runs/step-response.png"),
        help="PNG path (a tracked docs/ file only when asked).",
    )
    ap.add_argument("--duration-s", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    flights = run(args.backend, args.duration_s, args.seed)
    plot(flights, args.out)
    figures = {name: acceptance(f) for name, f in flights.items()}
    json.dump({"backend": args.backend, "plot": str(args.out), "manoeuvres": figures}, fp=sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
