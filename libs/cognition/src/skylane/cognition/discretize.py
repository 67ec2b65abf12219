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

import math

import numpy as np

from skylane.schemas import (
    HAPS_NODE_ID,
    HapsDecision,
    HapsDirective,
    HapsMetaObservation,
    SemanticDirective,
    SimConfig,
    TeleAction,
    UavObservation,
)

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


def closest_neighbour(obs: UavObservation) -> tuple[np.ndarray, float, float] | None:
    """(rel_position_m (3,), distance_m, closing_speed_mps) of the nearest neighbour, or None."""
    if not obs.neighbours:
        return None
    rel = np.asarray([n.rel_position_m for n in obs.neighbours], dtype=np.float64)
    vel = np.asarray([n.rel_velocity_mps for n in obs.neighbours], dtype=np.float64)
    dist = np.linalg.norm(rel, axis=1)
    i = int(np.argmin(dist))
    d = float(dist[i])
    closing = float(-(rel[i] @ vel[i]) / d) if d > 1e-9 else 0.0
    return rel[i], d, closing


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


def _track_dir(obs: UavObservation) -> np.ndarray:
    """Unit horizontal direction toward the target (x axis when on top of it)."""
    d = np.asarray(obs.target_m, dtype=np.float64)[:2] - np.asarray(obs.position_m, dtype=np.float64)[:2]
    n = np.linalg.norm(d)
    return d / n if n > 1e-6 else np.array([1.0, 0.0])


def threat_bearing(rel_m: np.ndarray, track_xy: np.ndarray) -> str:
    """Where a neighbour at rel_m (3,) sits relative to the track: the dominant of six directions."""
    fwd = float(rel_m[:2] @ track_xy)
    left = float(rel_m[0] * -track_xy[1] + rel_m[1] * track_xy[0])
    up = float(rel_m[2])
    axis = int(np.argmax(np.abs([fwd, left, up])))
    if axis == 0:
        return "ahead" if fwd >= 0 else "behind"
    if axis == 1:
        return "left" if left >= 0 else "right"
    return "above" if up >= 0 else "below"


def serving_label(node: int | None) -> str:
    if node is None:
        return "none"
    return "haps" if node == HAPS_NODE_ID else f"bs{node}"


def uav_features(obs: UavObservation, sim: SimConfig | None = None) -> dict[str, str]:
    """T(o^m): the categorical features of one UAV observation (see the module docstring)."""
    sim = sim or _SIM
    pos = np.asarray(obs.position_m, dtype=np.float64)
    to_target = np.asarray(obs.target_m, dtype=np.float64) - pos
    dist = float(np.linalg.norm(to_target))
    vel = np.asarray(obs.velocity_mps, dtype=np.float64)
    speed = float(np.linalg.norm(vel))
    if speed < 1.0:
        heading = "stationary"
    else:
        heading = "on_track" if dist > 1e-6 and float(vel @ to_target) / (speed * dist) > 0.8 else "off_track"
    nb = closest_neighbour(obs)
    lo, hi = sim.altitude_band_m
    z = pos[2]
    if z < lo:
        altitude = "below_band"
    elif z > hi:
        altitude = "above_band"
    else:
        altitude = _band((z - lo) / (hi - lo), (1 / 3, 2 / 3), ("low", "mid", "high"))
    n_nb = len(obs.neighbours)
    return {
        "signal": signal_band(obs.sinr_db),
        "risk": risk_level(nb[1] if nb else None, nb[2] if nb else 0.0, sim.d_safe_m),
        "threat": threat_bearing(nb[0], _track_dir(obs)) if nb else "none",
        "traffic": "sparse" if n_nb <= 1 else ("moderate" if n_nb <= 3 else "dense"),
        "progress": "arrived" if dist < sim.target_radius_m else _band(dist, (100.0, 400.0), ("near", "mid", "far")),
        "heading": heading,
        "altitude": altitude,
        "serving": serving_label(obs.serving_node),
        "haps_directive": obs.haps_directive or "none",
    }


def uav_embedding(obs: UavObservation, sim: SimConfig | None = None) -> np.ndarray:
    """φ(o^m): (UAV_EMBED_DIM,) float32, components named in UAV_EMBED_NAMES, each roughly in [−1, 1]."""
    sim = sim or _SIM
    diag = float(np.linalg.norm(sim.airspace_m))
    pos = np.asarray(obs.position_m, dtype=np.float64)
    to_target = (np.asarray(obs.target_m, dtype=np.float64) - pos) / diag
    lo, hi = sim.altitude_band_m
    nb = closest_neighbour(obs)
    nb_rel = nb[0] / sim.perception_radius_m if nb else np.zeros(3)
    closing = nb[2] / 20.0 if nb else 0.0
    sinr = 0.0 if obs.sinr_db is None else min(max((obs.sinr_db + 10.0) / 40.0, 0.0), 1.0)
    node = obs.serving_node
    roll, pitch, yaw = obs.euler_rad
    vec = [
        *to_target,
        float(np.linalg.norm(to_target)),
        *(np.asarray(obs.velocity_mps, dtype=np.float64) / 20.0),
        (pos[2] - lo) / (hi - lo),
        *nb_rel,
        closing,
        len(obs.neighbours) / 10.0,
        sinr,
        float(node is None),
        float(node == HAPS_NODE_ID),
        float(node is not None and node != HAPS_NODE_ID),
        float(obs.haps_directive == "offload"),
        float(obs.haps_directive == "recall"),
        roll / (math.pi / 4),
        pitch / (math.pi / 4),
        yaw / math.pi,
    ]
    return np.asarray(vec, dtype=np.float32)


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
