"""Heterogeneous transit missions along the corridor, and the scenario checks that refuse impossible ones.

The corridor runs along x across the airspace, centred on y = Y/2, ``corridor_width_m`` wide. Origins lie
in a box at the west end (x in [margin, margin + depth]), destinations in a box at the east end; both
span the altitude band. Slots are a lattice of pitch ``spawn_spacing_m``; each UAV draws one origin and
one destination slot without replacement, jittered by at most a quarter pitch, so any two origins (and
any two destinations) stay more than half a pitch (> d_safe) apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skylane.schemas import SimConfig


@dataclass(frozen=True)
class Box:
    lo: np.ndarray  # (3,)
    hi: np.ndarray  # (3,)


def spawn_boxes(config: SimConfig) -> tuple[Box, Box]:
    """(origin box, target box) for a scenario."""
    x_len, y_len, _ = config.airspace_m
    y_c = y_len / 2.0
    half_w = config.corridor_width_m / 2.0
    # Half a pitch inside the band, so a slot jittered to the band's edge is not at the airspace ceiling.
    inset = config.spawn_spacing_m / 2.0
    z_lo, z_hi = config.altitude_band_m[0] + inset, config.altitude_band_m[1] - inset
    if z_hi < z_lo:
        z_lo = z_hi = sum(config.altitude_band_m) / 2.0
    m, d = config.spawn_margin_m, config.spawn_depth_m
    origin = Box(np.array([m, y_c - half_w, z_lo]), np.array([m + d, y_c + half_w, z_hi]))
    target = Box(np.array([x_len - m - d, y_c - half_w, z_lo]), np.array([x_len - m, y_c + half_w, z_hi]))
    return origin, target


def lattice(box: Box, pitch_m: float) -> np.ndarray:
    """Slot centres (K, 3) of a lattice of the given pitch inside the box, centred in it."""
    axes = []
    for lo, hi in zip(box.lo, box.hi, strict=True):
        n = int(np.floor((hi - lo) / pitch_m)) + 1
        start = lo + ((hi - lo) - (n - 1) * pitch_m) / 2.0
        axes.append(start + pitch_m * np.arange(n))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return grid.reshape(-1, 3)


def validate_scenario(config: SimConfig, n_uavs: int) -> None:
    """Raise ValueError naming what to change when the scenario cannot be flown."""
    if config.physics_hz <= 0 or config.decision_hz <= 0:
        raise ValueError(
            f"physics_hz ({config.physics_hz}) and decision_hz ({config.decision_hz}) must be positive: "
            "set sim.physics_hz / sim.decision_hz to positive integers"
        )
    if config.physics_hz % config.decision_hz:
        raise ValueError(f"sim.physics_hz ({config.physics_hz}) must be a multiple of sim.decision_hz")
    force_hz = config.pybullet_force_hz
    if config.physics_hz % force_hz or force_hz % config.decision_hz:
        raise ValueError(
            f"sim.pybullet_force_hz ({force_hz}) must divide sim.physics_hz ({config.physics_hz}) and be a "
            f"multiple of sim.decision_hz ({config.decision_hz}); e.g. set it to {config.physics_hz}"
        )
    if n_uavs < 1:
        raise ValueError(f"n_uavs must be at least 1 (got {n_uavs})")
    x_len, y_len, z_len = config.airspace_m
    z_lo, z_hi = config.altitude_band_m
    if not 0 < z_lo <= z_hi <= z_len:
        raise ValueError(f"sim.altitude_band_m {config.altitude_band_m} must lie within (0, {z_len}] m")
    if config.corridor_width_m > y_len:
        raise ValueError(f"sim.corridor_width_m ({config.corridor_width_m}) exceeds the airspace width {y_len} m")
    if 2 * (config.spawn_margin_m + config.spawn_depth_m) > x_len:
        raise ValueError(
            f"origin and target boxes overlap: 2·(spawn_margin_m + spawn_depth_m) must be ≤ {x_len} m; "
            "reduce sim.spawn_depth_m or sim.spawn_margin_m"
        )
    if config.spawn_spacing_m <= 2 * config.d_safe_m:
        raise ValueError(
            f"sim.spawn_spacing_m ({config.spawn_spacing_m}) must exceed 2·d_safe_m ({2 * config.d_safe_m}) "
            "so that spawned UAVs start separated"
        )
    origin, target = spawn_boxes(config)
    for label, box in (("origin", origin), ("target", target)):
        for k, zone in enumerate(config.no_fly_zones):
            cx, cy = zone.center_xy_m
            nx = min(max(cx, box.lo[0]), box.hi[0])
            ny = min(max(cy, box.lo[1]), box.hi[1])
            if np.hypot(cx - nx, cy - ny) < zone.radius_m and zone.height_m > box.lo[2]:
                raise ValueError(
                    f"no-fly zone {k} (centre {zone.center_xy_m}, radius {zone.radius_m} m) covers {label} "
                    f"spawn points in x∈[{box.lo[0]:.0f}, {box.hi[0]:.0f}], y∈[{box.lo[1]:.0f}, "
                    f"{box.hi[1]:.0f}] m: move the zone or change sim.spawn_margin_m / spawn_depth_m"
                )
    capacity = len(lattice(origin, config.spawn_spacing_m))
    if n_uavs > capacity:
        raise ValueError(
            f"{n_uavs} UAVs do not fit the spawn area ({capacity} slots of {config.spawn_spacing_m} m): "
            "lower n_uavs, or enlarge sim.spawn_depth_m / corridor_width_m / altitude_band_m, "
            "or reduce sim.spawn_spacing_m"
        )


def generate_missions(config: SimConfig, n_uavs: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seeded (origins_m, targets_m), each (M, 3). Call validate_scenario first."""
    boxes = spawn_boxes(config)
    out = []
    for box in boxes:
        slots = lattice(box, config.spawn_spacing_m)
        pick = rng.choice(len(slots), size=n_uavs, replace=False)
        jitter = rng.uniform(-0.25, 0.25, size=(n_uavs, 3)) * config.spawn_spacing_m
        pts = slots[pick] + jitter
        pts = np.clip(pts, box.lo, box.hi)
        out.append(pts)
    return out[0], out[1]
