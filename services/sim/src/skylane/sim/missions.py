"""Seeded transit missions (``sim.traffic``), and the scenario checks that refuse impossible ones.

``corridor`` (the original generator, unchanged bit for bit): the corridor runs along x across the airspace,
centred on y = Y/2, ``corridor_width_m`` wide. Origins lie in a box at the west end (x in [margin, margin +
depth]), destinations in a box at the east end; both span the altitude band. Slots are a lattice of pitch
``spawn_spacing_m``; each UAV draws one origin and one destination slot without replacement, jittered by at
most a quarter pitch, so any two origins (and any two destinations) stay more than half a pitch (> d_safe)
apart. Every UAV flies west → east: they never meet head-on.

``mixed``: two corridors, the east-west one above and a north-south one (centred on x = X/2, as wide) that
crosses it; ``crossing_share`` of the UAVs fly north-south. Each corridor has ``lanes_per_corridor`` lanes, a
lane being a lateral offset and an altitude (distinct offsets and distinct altitudes, drawn from the
cross-section lattice), and every lane is flown in both directions: half of a corridor's UAVs go one way,
half the other, so opposing UAVs on a lane meet head-on. A UAV's origin lane and target lane are drawn
independently, each balanced over the lanes, so most UAVs change lane, hence altitude, between origin and
target (and cross the other lanes on the way). Along the track, origins and targets sit on slots of pitch
``spawn_spacing_m`` in the boxes at the corridor's ends (``spawn_margin_m``, ``spawn_depth_m``); no two
origins (or targets) share a (box, lane, slot), and the jitter is at most 0.45·(pitch − 2·d_safe) per axis,
so any two origins (and any two targets) are more than 2·d_safe apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skylane.schemas import SimConfig
from skylane.schemas.sim_config import Traffic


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
    if config.traffic is Traffic.mixed:
        _validate_mixed(config, n_uavs)
        return
    origin, target = spawn_boxes(config)
    for label, box in (("origin", origin), ("target", target)):
        _check_zones(config, label, box)
    capacity = len(lattice(origin, config.spawn_spacing_m))
    if n_uavs > capacity:
        raise ValueError(
            f"{n_uavs} UAVs do not fit the spawn area ({capacity} slots of {config.spawn_spacing_m} m): "
            "lower n_uavs, or enlarge sim.spawn_depth_m / corridor_width_m / altitude_band_m, "
            "or reduce sim.spawn_spacing_m"
        )


def _check_zones(config: SimConfig, label: str, box: Box) -> None:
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


def generate_missions(config: SimConfig, n_uavs: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seeded (origins_m, targets_m), each (M, 3), as ``config.traffic`` says. Call validate_scenario first."""
    if config.traffic is Traffic.mixed:
        return _mixed_missions(config, n_uavs, rng)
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


# -- mixed traffic -------------------------------------------------------------------------------------

#: The four flows of mixed traffic: (corridor axis 0 = x / 1 = y, direction +1 / −1).
FLOWS = ((0, 1), (0, -1), (1, 1), (1, -1))
FLOW_NAMES = ("west→east", "east→west", "south→north", "north→south")


@dataclass(frozen=True)
class MixedLayout:
    """The geometry mixed traffic draws from (fixed by the config, not the seed)."""

    centre: tuple[float, float]  # corridor centre lines: y of the east-west one, x of the north-south one
    offsets: np.ndarray  # lateral lane positions across a corridor, relative to its centre line (L,)
    levels: np.ndarray  # lane altitudes (A,)
    along: tuple[np.ndarray, np.ndarray]  # along-track slots of the (low end, high end) boxes, per axis length
    jitter_m: float


def flow_counts(config: SimConfig, n_uavs: int) -> list[int]:
    """UAVs per flow (FLOWS order): crossing_share of them north-south, each corridor split in half by direction."""
    n_ns = round(n_uavs * config.crossing_share)
    n_ew = n_uavs - n_ns
    return [n_ew - n_ew // 2, n_ew // 2, n_ns - n_ns // 2, n_ns // 2]


def _axis_slots(lo: float, hi: float, pitch: float) -> np.ndarray:
    n = int(np.floor((hi - lo) / pitch)) + 1
    return lo + ((hi - lo) - (n - 1) * pitch) / 2.0 + pitch * np.arange(n)


def mixed_layout(config: SimConfig) -> MixedLayout:
    x_len, y_len, _ = config.airspace_m
    pitch, half_w = config.spawn_spacing_m, config.corridor_width_m / 2.0
    inset = pitch / 2.0
    z_lo, z_hi = config.altitude_band_m[0] + inset, config.altitude_band_m[1] - inset
    if z_hi < z_lo:
        z_lo = z_hi = sum(config.altitude_band_m) / 2.0
    m, d = config.spawn_margin_m, config.spawn_depth_m
    lengths = (x_len, y_len)
    along = tuple(_axis_slots(m, m + d, pitch) for _ in lengths)  # the low-end box (west / south)
    return MixedLayout(
        centre=(y_len / 2.0, x_len / 2.0),
        offsets=_axis_slots(-half_w, half_w, pitch),
        levels=_axis_slots(z_lo, z_hi, pitch),
        along=(along[0], along[1]),
        jitter_m=0.45 * (pitch - 2.0 * config.d_safe_m),
    )


def mixed_boxes(config: SimConfig) -> list[tuple[str, Box]]:
    """The four end boxes of mixed traffic, (name, box) for west, east, south, north: where origins and targets
    lie (the slot lattice of lane offsets × along-track slots × levels, grown by the jitter)."""
    x_len, y_len, _ = config.airspace_m
    lay = mixed_layout(config)
    j = lay.jitter_m
    z = (float(lay.levels[0]) - j, float(lay.levels[-1]) + j)
    lat = (float(lay.offsets[0]) - j, float(lay.offsets[-1]) + j)
    out = []
    for name, axis, high in (("west", 0, False), ("east", 0, True), ("south", 1, False), ("north", 1, True)):
        slots = lay.along[axis]
        a = (float(slots[0]) - j, float(slots[-1]) + j)
        if high:
            a = ((x_len, y_len)[axis] - a[1], (x_len, y_len)[axis] - a[0])
        c = lay.centre[axis]
        lo, hi = np.empty(3), np.empty(3)
        lo[axis], hi[axis] = a
        lo[1 - axis], hi[1 - axis] = c + lat[0], c + lat[1]
        lo[2], hi[2] = z
        out.append((name, Box(lo, hi)))
    return out


def _validate_mixed(config: SimConfig, n_uavs: int) -> None:
    x_len, y_len, _ = config.airspace_m
    if config.corridor_width_m > x_len:
        raise ValueError(
            f"sim.corridor_width_m ({config.corridor_width_m}) exceeds the airspace length {x_len} m, which the "
            "north-south corridor of traffic 'mixed' spans: reduce sim.corridor_width_m"
        )
    if 2 * (config.spawn_margin_m + config.spawn_depth_m) > y_len:
        raise ValueError(
            f"traffic 'mixed': the south and north boxes overlap: 2·(spawn_margin_m + spawn_depth_m) must be ≤ "
            f"{y_len} m; reduce sim.spawn_depth_m or sim.spawn_margin_m"
        )
    half_w = config.corridor_width_m / 2.0
    if config.spawn_margin_m + config.spawn_depth_m > min(x_len, y_len) / 2.0 - half_w:
        raise ValueError(
            "traffic 'mixed': the end boxes reach into the crossing of the two corridors: spawn_margin_m + "
            f"spawn_depth_m must be ≤ {min(x_len, y_len) / 2.0 - half_w:.0f} m (half the airspace minus half of "
            "corridor_width_m); reduce sim.spawn_depth_m / spawn_margin_m or sim.corridor_width_m"
        )
    lay = mixed_layout(config)
    lanes = config.lanes_per_corridor
    if lanes > min(len(lay.offsets), len(lay.levels)):
        raise ValueError(
            f"sim.lanes_per_corridor ({lanes}) exceeds the distinct lane positions of a corridor "
            f"({len(lay.offsets)} lateral offsets, {len(lay.levels)} altitudes at a pitch of "
            f"{config.spawn_spacing_m} m): lower it, or widen sim.corridor_width_m / altitude_band_m"
        )
    for name, box in mixed_boxes(config):
        _check_zones(config, f"{name}-end", box)
    per_lane = len(lay.along[0])
    counts = flow_counts(config, n_uavs)
    worst = max(-(-c // lanes) for c in counts)  # a flow's UAVs are spread evenly over the lanes
    if worst > per_lane:
        k = int(np.argmax(counts))
        raise ValueError(
            f"{n_uavs} UAVs do not fit traffic 'mixed': the {FLOW_NAMES[k]} flow puts {worst} UAVs on one lane, whose "
            f"end box holds {per_lane} slots of {config.spawn_spacing_m} m: lower n_uavs, or raise "
            "sim.lanes_per_corridor / spawn_depth_m, or reduce sim.spawn_spacing_m"
        )


def _balanced_lanes(n: int, lanes: int, rng: np.random.Generator) -> np.ndarray:
    """n lane indices, each lane used ⌊n/L⌋ or ⌈n/L⌉ times, in random order."""
    return rng.permutation(np.arange(n) % lanes)


def _mixed_missions(config: SimConfig, n_uavs: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    lay = mixed_layout(config)
    lanes = config.lanes_per_corridor
    x_len, y_len, _ = config.airspace_m
    lengths = (x_len, y_len)
    # per corridor: lanes at distinct lateral offsets; the lane altitudes (flight levels) are distinct and
    # shared by the two corridors, so UAVs on the crossing corridor cut through the other's levels
    lane_off = [rng.choice(lay.offsets, size=lanes, replace=False) for _ in range(2)]
    levels = rng.choice(lay.levels, size=lanes, replace=False)
    lane_z = [levels, rng.permutation(levels)]
    flow_of = rng.permutation(np.repeat(np.arange(4), flow_counts(config, n_uavs)))
    origins = np.empty((n_uavs, 3))
    targets = np.empty((n_uavs, 3))
    for f, (axis, sign) in enumerate(FLOWS):
        ids = np.flatnonzero(flow_of == f)
        n = ids.size
        if n == 0:
            continue
        low_slots = lay.along[axis]
        high_slots = lengths[axis] - low_slots[::-1]
        start_slots, end_slots = (low_slots, high_slots) if sign > 0 else (high_slots, low_slots)
        for pts, slots in ((origins, start_slots), (targets, end_slots)):
            lane = _balanced_lanes(n, lanes, rng)
            slot = np.empty(n, dtype=np.int64)
            for k in range(lanes):  # distinct along-track slots per lane
                on = np.flatnonzero(lane == k)
                slot[on] = rng.choice(len(slots), size=on.size, replace=False)
            jitter = rng.uniform(-1.0, 1.0, size=(n, 3)) * lay.jitter_m
            along = slots[slot] + jitter[:, 0]
            lateral = lay.centre[axis] + lane_off[axis][lane] + jitter[:, 1]
            p = pts[ids]
            p[:, axis] = along
            p[:, 1 - axis] = lateral
            p[:, 2] = lane_z[axis][lane] + jitter[:, 2]
            pts[ids] = p
    return origins, targets
