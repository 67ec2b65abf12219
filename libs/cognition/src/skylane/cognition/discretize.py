"""Task discretization T(·) and the state embedding φ(·) of both tiers (paper, "Task Discretization").

T(o) maps a numerical observation to categorical features — the dynamic prompt p_dyn of an LLM
backend and the input of the rule reasoners. φ(o) is a fixed-length, roughly unit-scaled float32
vector for Euclidean top-K memory retrieval (d_i = ‖φ(o_t) − φ(o_i)‖₂).

UAV features (:func:`uav_features`), every value a short lowercase token:

======================  ==========================================================================
``signal``              outage | weak (SINR < 0 dB) | fair (< 5) | good (< 15) | strong
``risk``                none | low | medium | high | imminent (closest neighbour, see below)
``threat``              none | ahead | behind | left | right | above | below (closest neighbour)
``traffic``             sparse (≤ 1 neighbour) | moderate (2–3) | dense (≥ 4)
``progress``            arrived | near (< 100 m) | mid (< 400 m) | far
``heading``             on_track | off_track | stationary (velocity vs. direction to the target)
``altitude``            below_band | low | mid | high | above_band (thirds of the corridor)
``serving``             none | haps | bs<b>
``haps_directive``      none | offload | recall
======================  ==========================================================================

Risk uses the closest neighbour's distance d and closing speed v_c (time to reach d_safe,
ttc = (d − d_safe)/v_c): imminent if d < 1.5·d_safe or ttc < 1 s; high if d < 3·d_safe or
ttc < 3 s; medium if d < 6·d_safe or ttc < 6 s; low otherwise (a neighbour is within the
perception radius); none without neighbours.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from skylane.schemas import (
    HapsDecision,
    HapsDirective,
    HapsMetaObservation,
    ObservationBatch,
    SemanticDirective,
    SimConfig,
    TeleAction,
    UavObservation,
)
from skylane.schemas.nodes import HAPS, NO_NODE, node_label

#: Names of the components of φ_UAV, in order (UAV_EMBED_DIM of them).
UAV_EMBED_NAMES: tuple[str, ...] = (
    "target_dx",  # (target − x) / airspace diagonal
    "target_dy",
    "target_dz",
    "target_dist",  # ‖target − x‖ / airspace diagonal
    "vx",  # velocity / 20 m/s
    "vy",
    "vz",
    "altitude",  # (z − band_lo) / (band_hi − band_lo)
    "nb_dx",  # closest neighbour rel. position / perception radius (0 without one)
    "nb_dy",
    "nb_dz",
    "nb_closing",  # closing speed / 20 m/s
    "nb_count",  # neighbours / 10
    "sinr",  # clip((SINR + 10) / 40, 0, 1), 0 in outage
    "outage",
    "on_haps",
    "on_bs",
    "offloaded",
    "recalled",
    "roll",  # / (π/4)
    "pitch",
    "yaw",  # / π
)
UAV_EMBED_DIM = len(UAV_EMBED_NAMES)

#: Names of the components of φ_HAPS, in order (HAPS_EMBED_DIM of them).
HAPS_EMBED_NAMES: tuple[str, ...] = (
    "load",  # ℓ / C_max
    "remaining",  # C_rem / C_max
    "haps_users",  # users on the HAPS / quota
    "offloaded",  # offloaded UAVs / M
    "mean_user_rate",  # mean rate of HAPS users / C_max
    "min_user_rate",  # lowest rate of a HAPS user / C_max
    "mean_candidate_rate",  # mean candidate rate of offloaded UAVs / C_max
    "mean_bs_load",  # mean UAVs per BS / quota
    "max_bs_load",  # max UAVs per BS / quota
    "haps_share",  # users on the HAPS / M
)
HAPS_EMBED_DIM = len(HAPS_EMBED_NAMES)

_SIM = SimConfig()


def _band(value: float, edges: tuple[float, ...], names: tuple[str, ...]) -> str:
    for edge, name in zip(edges, names, strict=False):
        if value < edge:
            return name
    return names[-1]


def signal_band(sinr_db: float | None) -> str:
    if sinr_db is None:
        return "outage"
    return _band(sinr_db, (0.0, 5.0, 15.0), ("weak", "fair", "good", "strong"))


def batch_kinematics(batch: ObservationBatch) -> np.ndarray:
    """(n, 12) float64 of a batch: position, velocity, attitude, body rates per row (a new array)."""
    return np.concatenate((batch.position_m, batch.velocity_mps, batch.euler_rad, batch.angular_velocity_radps), 1)


@dataclass(frozen=True)
class UavArrays:
    """The numbers T(·) and φ(·) read, for n UAVs at once: (n, 3) position, velocity, attitude and target;
    sinr_db (n,) with NaN for none; serving (n,) int (HAPS for the HAPS, NO_NODE for none);
    haps_directive per UAV; neighbours flat as in ObservationBatch (UAV j's rows ``offsets[j]:offsets[j+1]``)."""

    position_m: np.ndarray
    velocity_mps: np.ndarray
    euler_rad: np.ndarray
    target_m: np.ndarray
    sinr_db: np.ndarray
    serving: np.ndarray
    haps_directive: list[str | None]
    nb_offsets: np.ndarray
    nb_rel_position_m: np.ndarray
    nb_rel_velocity_mps: np.ndarray

    @property
    def n(self) -> int:
        return len(self.serving)

    @functools.cached_property
    def closest(self) -> ClosestNeighbours:
        """:func:`closest_neighbours` of these arrays, computed once (T(·) and φ(·) of an LLM tick both read it)."""
        return closest_neighbours(self)

    @classmethod
    def of_batch(cls, batch: ObservationBatch, rows: list[int], kinematics: np.ndarray | None = None) -> UavArrays:
        """Rows ``rows`` of a batch. ``kinematics``: its :func:`batch_kinematics`, when the caller has them
        already (the host converts them once per tick)."""
        kin = (batch_kinematics(batch) if kinematics is None else kinematics)[rows]
        off = batch.neighbour_offsets
        idx = np.asarray(rows, dtype=np.int64)
        counts = off[idx + 1] - off[idx]
        sel = np.concatenate([np.arange(off[j], off[j + 1]) for j in rows]) if len(rows) else np.zeros(0, np.int64)
        hd = batch.haps_directive
        return cls(
            position_m=kin[:, 0:3],
            velocity_mps=kin[:, 3:6],
            euler_rad=kin[:, 6:9],
            target_m=batch.target_m[idx],
            sinr_db=batch.sinr_db[idx],
            serving=batch.serving_node[idx],
            haps_directive=[hd[j] for j in rows] if hd is not None else [None] * len(rows),
            nb_offsets=np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64),
            nb_rel_position_m=batch.neighbour_rel_position_m[sel],
            nb_rel_velocity_mps=batch.neighbour_rel_velocity_mps[sel],
        )

    @classmethod
    def of_observations(cls, observations: list[UavObservation]) -> UavArrays:
        nbs = [nb for o in observations for nb in o.neighbours]
        return cls(
            position_m=np.array([o.position_m for o in observations], dtype=np.float64).reshape(-1, 3),
            velocity_mps=np.array([o.velocity_mps for o in observations], dtype=np.float64).reshape(-1, 3),
            euler_rad=np.array([o.euler_rad for o in observations], dtype=np.float64).reshape(-1, 3),
            target_m=np.array([o.target_m for o in observations], dtype=np.float64).reshape(-1, 3),
            sinr_db=np.array([o.sinr_db for o in observations], dtype=np.float64),
            serving=np.array([_node(o.serving_node) for o in observations], dtype=np.int64),
            haps_directive=[o.haps_directive for o in observations],
            nb_offsets=np.concatenate([[0], np.cumsum([len(o.neighbours) for o in observations])]).astype(np.int64),
            nb_rel_position_m=np.array([nb.rel_position_m for nb in nbs], dtype=np.float64).reshape(-1, 3),
            nb_rel_velocity_mps=np.array([nb.rel_velocity_mps for nb in nbs], dtype=np.float64).reshape(-1, 3),
        )


def _node(node: int | None) -> int:
    return NO_NODE if node is None else node


@dataclass(frozen=True)
class ClosestNeighbours:
    """Per UAV: has (n,) bool, rel_position_m (n, 3) (0 without one), distance_m (n,), closing_mps (n,)."""

    has: np.ndarray
    rel_position_m: np.ndarray
    distance_m: np.ndarray
    closing_mps: np.ndarray


def closest_neighbours(a: UavArrays) -> ClosestNeighbours:
    """The nearest neighbour of every UAV (the first on ties), its distance and closing speed −(r·v)/|r|."""
    n, off = a.n, a.nb_offsets
    counts = np.diff(off)
    has = counts > 0
    rel = np.zeros((n, 3))
    dist = np.full(n, np.inf)
    closing = np.zeros(n)
    if has.any():
        d_all = np.linalg.norm(a.nb_rel_position_m, axis=1)
        seg = np.repeat(np.arange(n), counts)
        first = np.lexsort((d_all, seg))[off[:-1][has]]  # stable: the lowest index among equal distances
        rel[has] = a.nb_rel_position_m[first]
        dist[has] = d_all[first]
        dot = np.einsum("ij,ij->i", a.nb_rel_position_m[first], a.nb_rel_velocity_mps[first])
        d = dist[has]
        closing[has] = np.where(d > 1e-9, -dot / np.where(d > 1e-9, d, 1.0), 0.0)
    return ClosestNeighbours(has, rel, dist, closing)


def closest_neighbour(obs: UavObservation) -> tuple[np.ndarray, float, float] | None:
    """(rel_position_m (3,), distance_m, closing_speed_mps) of the nearest neighbour, or None."""
    c = closest_neighbours(UavArrays.of_observations([obs]))
    if not c.has[0]:
        return None
    return c.rel_position_m[0], float(c.distance_m[0]), float(c.closing_mps[0])


def risk_level(distance_m: float | None, closing_mps: float, d_safe_m: float) -> str:
    if distance_m is None:
        return "none"
    ttc_s = (distance_m - d_safe_m) / closing_mps if closing_mps > 1e-6 else math.inf
    ttc_s = max(ttc_s, 0.0)
    if distance_m < 1.5 * d_safe_m or ttc_s < 1.0:
        return "imminent"
    if distance_m < 3 * d_safe_m or ttc_s < 3.0:
        return "high"
    # A neighbour flying alongside (not closing) at 20-30 m is ordinary corridor traffic, not a risk.
    if distance_m < 4 * d_safe_m or (distance_m < 6 * d_safe_m and closing_mps > 0.5) or ttc_s < 6.0:
        return "medium"
    return "low"


def _track_dirs(a: UavArrays) -> np.ndarray:
    """(n, 2) unit horizontal directions toward the targets (the x axis when on top of one)."""
    d = a.target_m[:, :2] - a.position_m[:, :2]
    norm = np.linalg.norm(d, axis=1)
    ok = norm > 1e-6
    out = np.tile([1.0, 0.0], (a.n, 1))
    out[ok] = d[ok] / norm[ok, None]
    return out


def _bearing(fwd: float, left: float, up: float) -> str:
    """The dominant of six directions (the first of equal magnitudes, as argmax)."""
    af, al, au = abs(fwd), abs(left), abs(up)
    if af >= al and af >= au:
        return "ahead" if fwd >= 0 else "behind"
    if al >= au:
        return "left" if left >= 0 else "right"
    return "above" if up >= 0 else "below"


def threat_bearing(rel_m: np.ndarray, track_xy: np.ndarray) -> str:
    """Where a neighbour at rel_m (3,) sits relative to the track: the dominant of six directions."""
    return _bearing(
        float(rel_m[:2] @ track_xy), float(rel_m[0] * -track_xy[1] + rel_m[1] * track_xy[0]), float(rel_m[2])
    )


def serving_label(node: int | None) -> str:
    return node_label(node)


#: The UAV features, in the order T(o) lists them (its dict's keys, its text's parts).
UAV_FEATURE_NAMES: tuple[str, ...] = (
    "signal",
    "risk",
    "threat",
    "traffic",
    "progress",
    "heading",
    "altitude",
    "serving",
    "haps_directive",
)


def _named(names: tuple[str, ...], codes: np.ndarray) -> list[str]:
    """``names[c]`` for each code."""
    return [names[c] for c in codes.tolist()]


def _bands(values: np.ndarray, edges: tuple[float, ...]) -> np.ndarray:
    """:func:`_band`'s choice for each value, as an index into its names: how many edges are ≤ the value (a NaN,
    never below an edge: the last name)."""
    return np.searchsorted(np.asarray(edges, dtype=np.float64), values, side="right")


def _uav_feature_columns(a: UavArrays, sim: SimConfig) -> list[list[str]]:
    """T(o^m) of n UAVs as one list per feature (UAV_FEATURE_NAMES' order), every rule of the module docstring
    decided on the arrays at once: :func:`signal_band`, :func:`risk_level`, :func:`_bearing`, :func:`_band` of
    the numbers, compared in the same order with the same floating-point operations (tests/cognition checks
    them against the one-UAV functions)."""
    to_target = a.target_m - a.position_m
    dist = np.linalg.norm(to_target, axis=1)
    speed = np.linalg.norm(a.velocity_mps, axis=1)
    along = np.einsum("ij,ij->i", a.velocity_mps, to_target) / np.maximum(speed * dist, 1e-300)
    on_track = (dist > 1e-6) & (along > 0.8)
    nb = a.closest
    track = _track_dirs(a)
    rel = nb.rel_position_m
    fwd = np.einsum("ij,ij->i", rel[:, :2], track)
    left = rel[:, 0] * -track[:, 1] + rel[:, 1] * track[:, 0]
    up = rel[:, 2]
    lo, hi = sim.altitude_band_m
    counts = np.diff(a.nb_offsets)
    has = nb.has
    with np.errstate(invalid="ignore", divide="ignore"):
        # signal: NaN is no link (outage)
        sinr = a.sinr_db
        signal = np.where(np.isnan(sinr), 4, _bands(sinr, (0.0, 5.0, 15.0)))
        # risk (risk_level): the closest neighbour's distance and time to reach d_safe
        d, c, ds = nb.distance_m, nb.closing_mps, sim.d_safe_m
        ttc = np.where(c > 1e-6, (d - ds) / np.where(c > 1e-6, c, 1.0), math.inf)
        ttc = np.where(ttc > 0.0, ttc, np.where(np.isnan(ttc), ttc, 0.0))  # max(ttc, 0.0), NaN kept
        risk = np.select(
            [
                ~has,
                (d < 1.5 * ds) | (ttc < 1.0),
                (d < 3 * ds) | (ttc < 3.0),
                (d < 4 * ds) | ((d < 6 * ds) & (c > 0.5)) | (ttc < 6.0),
            ],
            [0, 4, 3, 2],
            1,
        )
        # threat (_bearing): the dominant of six directions, the first of equal magnitudes
        af, al, au = np.abs(fwd), np.abs(left), np.abs(up)
        first = (af >= al) & (af >= au)
        second = ~first & (al >= au)
        threat = np.where(
            ~has,
            0,
            np.where(
                first, np.where(fwd >= 0, 1, 2), np.where(second, np.where(left >= 0, 3, 4), np.where(up >= 0, 5, 6))
            ),
        )
        traffic = np.where(counts <= 1, 0, np.where(counts <= 3, 1, 2))
        progress = np.where(dist < sim.target_radius_m, 0, 1 + _bands(dist, (100.0, 400.0)))
        heading = np.where(speed < 1.0, 2, np.where(on_track, 0, 1))
        z = a.position_m[:, 2]
        altitude = np.where(z < lo, 0, np.where(z > hi, 4, 1 + _bands((z - lo) / (hi - lo), (1 / 3, 2 / 3))))
    labels = _NODE_LABELS
    serving = []
    for node in a.serving.tolist():
        name = labels.get(node)
        if name is None:
            name = labels[node] = serving_label(node)
        serving.append(name)
    return [
        _named(("weak", "fair", "good", "strong", "outage"), signal),
        _named(("none", "low", "medium", "high", "imminent"), risk),
        _named(("none", "ahead", "behind", "left", "right", "above", "below"), threat),
        _named(("sparse", "moderate", "dense"), traffic),
        _named(("arrived", "near", "mid", "far"), progress),
        _named(("on_track", "off_track", "stationary"), heading),
        _named(("below_band", "low", "mid", "high", "above_band"), altitude),
        serving,
        [hd or "none" for hd in a.haps_directive],
    ]


#: node code → serving_label (a few nodes per scenario)
_NODE_LABELS: dict[int, str] = {}


def uav_features_many(a: UavArrays, sim: SimConfig | None = None) -> list[dict[str, str]]:
    """T(o^m) of n UAVs (see the module docstring): the numbers and the rules for all at once, then one dict
    per UAV."""
    cols = _uav_feature_columns(a, sim or _SIM)
    return [dict(zip(UAV_FEATURE_NAMES, row, strict=True)) for row in zip(*cols, strict=True)]


def uav_features_texts(a: UavArrays, sim: SimConfig | None = None) -> tuple[list[dict[str, str]], list[str]]:
    """:func:`uav_features_many` and the :func:`features_text` of each, built together from the same columns."""
    cols = _uav_feature_columns(a, sim or _SIM)
    feats = [dict(zip(UAV_FEATURE_NAMES, row, strict=True)) for row in zip(*cols, strict=True)]
    parts = [[f"{name}={v}" for v in col] for name, col in zip(UAV_FEATURE_NAMES, cols, strict=True)]
    return feats, ["; ".join(row) for row in zip(*parts, strict=True)]


def uav_features(obs: UavObservation, sim: SimConfig | None = None) -> dict[str, str]:
    """T(o^m) of one UAV observation (see the module docstring)."""
    return uav_features_many(UavArrays.of_observations([obs]), sim)[0]


def uav_embeddings(a: UavArrays, sim: SimConfig | None = None) -> np.ndarray:
    """φ(o^m) of n UAVs: (n, UAV_EMBED_DIM) float32, components named in UAV_EMBED_NAMES, each roughly in
    [−1, 1]."""
    sim = sim or _SIM
    diag = float(np.linalg.norm(sim.airspace_m))
    to_target = (a.target_m - a.position_m) / diag
    lo, hi = sim.altitude_band_m
    nb = a.closest
    node = a.serving
    out = np.empty((a.n, UAV_EMBED_DIM), dtype=np.float64)
    out[:, 0:3] = to_target
    out[:, 3] = np.linalg.norm(to_target, axis=1)
    out[:, 4:7] = a.velocity_mps / 20.0
    out[:, 7] = (a.position_m[:, 2] - lo) / (hi - lo)
    out[:, 8:11] = nb.rel_position_m / sim.perception_radius_m  # zeros without a neighbour
    out[:, 11] = nb.closing_mps / 20.0
    out[:, 12] = np.diff(a.nb_offsets) / 10.0
    out[:, 13] = np.fmin(np.fmax((a.sinr_db + 10.0) / 40.0, 0.0), 1.0)  # NaN (outage) → 0
    out[:, 14] = node == NO_NODE
    out[:, 15] = node == HAPS
    out[:, 16] = (node != NO_NODE) & (node != HAPS)
    out[:, 17] = [d == "offload" for d in a.haps_directive]
    out[:, 18] = [d == "recall" for d in a.haps_directive]
    out[:, 19:21] = a.euler_rad[:, 0:2] / (math.pi / 4)
    out[:, 21] = a.euler_rad[:, 2] / math.pi
    return out.astype(np.float32)


def uav_embedding(obs: UavObservation, sim: SimConfig | None = None) -> np.ndarray:
    """φ(o^m) of one UAV observation: (UAV_EMBED_DIM,) float32."""
    return uav_embeddings(UavArrays.of_observations([obs]), sim)[0]


def haps_features(meta: HapsMetaObservation) -> dict[str, str]:
    """T(o^HAPS): load band, headroom, HAPS users vs quota, offloaded count, weakest user, BS congestion."""
    util = meta.load_bps / meta.capacity_bps
    n_users = len(meta.haps_users)
    min_rate = min((u.rate_bps for u in meta.haps_users), default=0.0)
    max_bs = max(meta.bs_loads, default=0)
    return {
        "load": "violated" if util > 1.0 else _band(util, (0.5, 0.8), ("low", "moderate", "high")),
        "headroom_mbps": f"{meta.capacity_remaining_bps / 1e6:.0f}",
        "haps_users": "none" if n_users == 0 else ("over_quota" if n_users > meta.quota_per_node else str(n_users)),
        "offloaded": str(len(meta.offloaded)),
        "weakest_user": "none" if not meta.haps_users else _band(min_rate / 1e6, (2.0, 10.0), ("poor", "fair", "good")),
        "bs_congestion": "free"
        if max_bs < meta.quota_per_node
        else ("full" if max_bs == meta.quota_per_node else "over_quota"),
    }


def haps_embedding(meta: HapsMetaObservation) -> np.ndarray:
    """φ(o^HAPS): (HAPS_EMBED_DIM,) float32, components named in HAPS_EMBED_NAMES."""
    cap = meta.capacity_bps
    rates = [u.rate_bps for u in meta.haps_users]
    cand = [meta.candidate_rates_bps[i] for i in meta.offloaded if i < len(meta.candidate_rates_bps)]
    q = meta.quota_per_node
    m = max(meta.n_uavs, 1)
    vec = [
        meta.load_bps / cap,
        meta.capacity_remaining_bps / cap,
        len(rates) / q,
        len(meta.offloaded) / m,
        float(np.mean(rates)) / cap if rates else 0.0,
        min(rates) / cap if rates else 0.0,
        float(np.mean(cand)) / cap if cand else 0.0,
        float(np.mean(meta.bs_loads)) / q if meta.bs_loads else 0.0,
        max(meta.bs_loads) / q if meta.bs_loads else 0.0,
        len(rates) / m,
    ]
    return np.asarray(vec, dtype=np.float32)


def features_text(features: dict[str, str]) -> str:
    """The one-line text form of T(o) stored in memory records: 'signal=weak; risk=high; ...'."""
    return "; ".join(f"{k}={v}" for k, v in features.items())


def features_of_text(text: str) -> dict[str, str]:
    """The inverse of :func:`features_text`: T(o) back from a memory record's text (malformed parts skipped)."""
    out = {}
    for part in text.split("; "):
        k, sep, v = part.partition("=")
        if sep:
            out[k] = v
    return out


def describe_uav_action(directive: SemanticDirective | None, tele: TeleAction | None = None) -> str:
    """a^m as text, e.g. 'lane_change_right offset 10 m at 5 m/s; tele stay'."""
    parts = []
    if directive is not None:
        d = directive.maneuver.value
        if d in ("climb", "descend"):
            d += f" {directive.altitude_change_m:+.0f} m"
        elif d.startswith("lane_change"):
            d += f" offset {directive.lane_offset_m:.0f} m"
        elif d == "waypoint" and directive.waypoint_m is not None:
            d += " to (" + ", ".join(f"{c:.0f}" for c in directive.waypoint_m) + ")"
        if d != "hold":
            d += f" at {directive.speed_mps:.0f} m/s"
        parts.append(d)
    if tele is not None:
        t = tele.kind.value
        parts.append(f"tele {t}" + (f" bs{tele.target_bs}" if tele.target_bs is not None else ""))
    return "; ".join(parts) or "none"


def describe_haps_action(action: HapsDirective | HapsDecision) -> str:
    """a^HAPS as text, e.g. 'offload [3, 7]' or 'idle'."""
    if not action.uav_ids:
        return action.action.value
    return f"{action.action.value} {sorted(action.uav_ids)}"
