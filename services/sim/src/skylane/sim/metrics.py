"""Episode metrics: per-tick rows (ticks.csv), the episode summary (metrics.json) and, when asked for, the
per-UAV time series (uav_series.csv).

Every metric is defined in docs/metrics.md; the names here are the names there.
"""

from __future__ import annotations

import csv
import json
import math
import operator
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skylane.schemas.nodes import HAPS, NO_NODE

from .kernels.metrics import node_changes, tick_sums
from .kernels.pairs import pair_list

TICK_COLUMNS = (
    "tick",
    "sim_time_s",
    "n_active",
    "mean_r_tran",
    "mean_r_tele",
    "mean_rate_mbps",
    "mean_wr_mbps",
    "separation_violations",
    "collision_events",
    "handovers",
    "haps_users",
    "haps_load_mbps",
    "haps_violation",
    "outage",
    "denials",
    "no_fly_entries",
    "out_of_airspace",
    "ground_contacts",
    "completed_total",
    "fallback_actions",
    "deadline_misses",
    "haps_action",
    "aggregate_rate_mbps",
    "all_handovers",
    "vertical_handovers",
    "close_pairs",
    "close_encounters",
)


#: A denial's reason (a DenialReason, or its text) → the key it is counted under, built once per reason.
_REASON_NAMES: dict = {}


def _nodes(serving) -> np.ndarray:
    """NetworkState.serving_node (M,) node codes as int64 (the column itself when it is one)."""
    return np.asarray(serving, dtype=np.int64)


def _f64(a) -> np.ndarray:
    """A float64 array (the column itself when it is one)."""
    return np.asarray(a, dtype=np.float64)


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


@dataclass
class EpisodeMetrics:
    """Accumulates what happened, tick by tick, for one episode."""

    n_uavs: int
    tick_s: float
    haps_capacity_bps: float
    close_distance_m: float = 10.0
    """Pairs closer than this are a close encounter (the runner passes 2·d_safe)."""
    rows: list[dict] = field(default_factory=list)
    uav_ticks: int = 0
    r_tran_sum: float = 0.0
    r_tele_sum: float = 0.0
    rate_sum_bps: float = 0.0
    wr_sum_bps: float = 0.0
    handovers: int = 0
    separation_violations: int = 0
    collision_events: int = 0
    close_encounters: int = 0
    close_pair_ticks: int = 0
    all_handovers: int = 0
    vertical_handovers: int = 0
    no_fly_entries: int = 0
    out_of_airspace: int = 0
    ground_contacts: int = 0
    haps_violation_ticks: int = 0
    outage_uav_ticks: int = 0
    denials: Counter = field(default_factory=Counter)
    fallback_actions: int = 0
    deadline_misses: int = 0
    rejected_replies: int = 0
    haps_fallbacks: int = 0
    memory_unavailable: Counter = field(default_factory=lambda: Counter({"uav": 0, "haps": 0}))
    """Decisions per tier made without memories (the tier's memory request failed or passed its deadline)."""
    haps_actions: Counter = field(default_factory=Counter)
    rpm_clips: int = 0
    reflections: Counter = field(default_factory=Counter)
    outcomes: dict[str, Counter] = field(default_factory=lambda: defaultdict(Counter))
    latency_s: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    events: list[str] = field(default_factory=list)
    return_per_uav: np.ndarray | None = None
    collided_ever: np.ndarray | None = None
    completed_ever: np.ndarray | None = None
    close_ever: np.ndarray | None = None
    series: UavSeries | None = None
    _pairs_prev: set = field(default_factory=set)
    _close_prev: set = field(default_factory=set)
    _serving_prev: np.ndarray | None = None
    _completed_total: int = 0
    _timers: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.return_per_uav = np.zeros((self.n_uavs, 4))
        self.collided_ever = np.zeros(self.n_uavs, dtype=bool)
        self.completed_ever = np.zeros(self.n_uavs, dtype=bool)
        self.close_ever = np.zeros(self.n_uavs, dtype=bool)

    def record_tick(
        self,
        *,
        tick: int,
        rewards: np.ndarray,
        active: np.ndarray,
        rate_bps: np.ndarray,
        wr_bps: np.ndarray,
        handover: np.ndarray,
        pairs,
        haps_users: int,
        haps_load_bps: float,
        outage: int,
        denials: list,
        no_fly: list[int],
        out_of_airspace: list[int],
        ground: list[int],
        completed: list[int],
        fallback_actions: int,
        deadline_misses: int,
        haps_action: str = "",
        serving=None,
        positions_m: np.ndarray | None = None,
    ) -> None:
        """Record tick k. Arrays are (M, …); ``active`` marks the UAVs that flew during k.

        ``serving`` (M,): NetworkState.serving_node of the state that completed tick k (node codes), compared
        with the previous tick's for the handover counts that include the HAPS's offloads and recalls;
        ``positions_m`` (M, 3): where the UAVs are at the end of tick k, for the close encounters (pairs of
        ``active`` UAVs closer than ``close_distance_m``). Either left out: that count stays 0."""
        act = np.asarray(active, dtype=bool)
        # One compiled pass: the sums as numpy computes them over the active rows (the same bits), the returns
        # and the handover flags (:mod:`.kernels.metrics`).
        n_act, r_tran, r_tele, rate, wr, n_ho = tick_sums(
            _f64(rewards), act, _f64(rate_bps), _f64(wr_bps), np.asarray(handover, dtype=bool), self.return_per_uav
        )
        self.uav_ticks += n_act
        self.r_tran_sum += r_tran
        self.r_tele_sum += r_tele
        self.rate_sum_bps += rate
        self.wr_sum_bps += wr
        self.handovers += n_ho
        if len(pairs) or self._pairs_prev:
            pairs_now = {(int(min(a, b)), int(max(a, b))) for a, b in np.asarray(pairs).reshape(-1, 2).tolist()}
            new_pairs = pairs_now - self._pairs_prev
            self._pairs_prev = pairs_now
            for a, b in pairs_now:
                self.collided_ever[a] = self.collided_ever[b] = True
        else:  # the common tick: nobody within d_safe, now or before
            pairs_now = new_pairs = self._pairs_prev
        self.separation_violations += len(pairs_now)
        self.collision_events += len(new_pairs)
        n_close = n_close_new = 0
        if positions_m is not None:
            pos = np.ascontiguousarray(positions_m, dtype=np.float64)
            close = pair_list(pos, act, self.close_distance_m)  # i < j, both active
            if len(close) or self._close_prev:
                close_now = set(zip(close[:, 0].tolist(), close[:, 1].tolist(), strict=True))
                self.close_ever[close.reshape(-1)] = True
                n_close, n_close_new = len(close_now), len(close_now - self._close_prev)
                self._close_prev = close_now
            self.close_pair_ticks += n_close
            self.close_encounters += n_close_new
        n_all = n_vertical = 0
        if serving is not None:
            srv = _nodes(serving)
            prev = self._serving_prev
            if prev is not None:
                n_all, n_vertical = node_changes(srv, prev, act, NO_NODE, HAPS)
            self._serving_prev = srv
            self.all_handovers += n_all
            self.vertical_handovers += n_vertical
        self.no_fly_entries += len(no_fly)
        self.out_of_airspace += len(out_of_airspace)
        self.ground_contacts += len(ground)
        if len(completed):
            self.completed_ever[np.asarray(completed, dtype=np.int64)] = True
            self._completed_total = int(self.completed_ever.sum())
        violation = haps_load_bps > self.haps_capacity_bps
        self.haps_violation_ticks += int(violation)
        self.outage_uav_ticks += outage
        if denials:  # the same reasons recur (a UAV asking for a full node every tick): counted per reason
            counts, names = self.denials, _REASON_NAMES
            for d in denials:
                reason = getattr(d, "reason", d)
                name = names.get(reason)
                if name is None:
                    name = names[reason] = str(getattr(reason, "value", reason))
                counts[name] += 1
        self.fallback_actions += fallback_actions
        self.deadline_misses += deadline_misses
        self.rows.append(
            {
                "tick": tick,
                "sim_time_s": round(tick * self.tick_s, 6),
                "n_active": n_act,
                "mean_r_tran": r_tran / n_act if n_act else 0.0,
                "mean_r_tele": r_tele / n_act if n_act else 0.0,
                "mean_rate_mbps": rate / n_act / 1e6 if n_act else 0.0,
                "mean_wr_mbps": wr / n_act / 1e6 if n_act else 0.0,
                "separation_violations": len(pairs_now),
                "collision_events": len(new_pairs),
                "handovers": n_ho,
                "haps_users": haps_users,
                "haps_load_mbps": haps_load_bps / 1e6,
                "haps_violation": int(violation),
                "outage": outage,
                "denials": len(denials),
                "no_fly_entries": len(no_fly),
                "out_of_airspace": len(out_of_airspace),
                "ground_contacts": len(ground),
                "completed_total": self._completed_total,
                "fallback_actions": fallback_actions,
                "deadline_misses": deadline_misses,
                "haps_action": haps_action,
                "aggregate_rate_mbps": rate / 1e6,
                "all_handovers": n_all,
                "vertical_handovers": n_vertical,
                "close_pairs": n_close,
                "close_encounters": n_close_new,
            }
        )

    def on_network_state(self, tick: int, state, net) -> None:
        """The network state of tick k as it arrives, with the kinematic state it was computed from: the first
        one is the baseline the handover counts compare tick 0's serving nodes with (so the HAPS's first
        offloads count); the series, when recorded, takes its rows."""
        if self._serving_prev is None:
            self._serving_prev = _nodes(net.serving_node)
        if self.series is not None:
            self.series.add(tick, state, net)

    def timed(self, tier: str, accumulate: bool = False) -> _Timed:
        """``with m.timed(tier):`` times the block as one call of ``tier`` (``accumulate``: as more of the
        tier's last call)."""
        key = (tier, accumulate)
        t = self._timers.get(key)
        if t is None:  # one per tier and mode, reused every tick (tiers are not nested in themselves)
            t = self._timers[key] = _Timed(self, tier, accumulate)
        return t

    def add_latency(self, tier: str, seconds: float, accumulate: bool = False) -> None:
        """One call of ``tier``; ``accumulate`` adds to the tier's last call (a tier done in two parts)."""
        calls = self.latency_s[tier]
        if accumulate and calls:
            calls[-1] += seconds
        else:
            calls.append(seconds)

    def add_outcomes(self, tier: str, counts: dict[str, int]) -> None:
        for k, v in counts.items():
            self.outcomes[tier][k] += int(v)

    def summary(self, *, wall_time_s: float | None = None, loop_s: float | None = None) -> dict:
        """The episode's metrics. ``real_time_factor`` = simulated s / wall s of the tick loop (``loop_s``,
        episode set-up excluded); ``wall_time_s`` is the whole episode."""
        ticks = len(self.rows)
        ut = max(self.uav_ticks, 1)
        out = {
            "ticks": ticks,
            "sim_time_s": round(ticks * self.tick_s, 6),
            "n_uavs": self.n_uavs,
            "transport_reward": self.r_tran_sum / ut,
            "telecom_reward": self.r_tele_sum / ut,
            "episode_return_mean": [float(x) for x in self.return_per_uav.mean(axis=0)],
            "collision_rate": float(self.collided_ever.mean()),
            "collision_events": self.collision_events,
            "separation_violations": self.separation_violations,
            "handover_probability": self.handovers / ut,
            "handovers": self.handovers,
            "all_handover_probability": self.all_handovers / ut,
            "all_handovers": self.all_handovers,
            "vertical_handover_probability": self.vertical_handovers / ut,
            "vertical_handovers": self.vertical_handovers,
            "close_encounters": self.close_encounters,
            "close_encounter_rate": float(self.close_ever.mean()),
            "close_pair_ticks": self.close_pair_ticks,
            "avg_data_rate_mbps": self.rate_sum_bps / ut / 1e6,
            "aggregate_rate_gbps": self.rate_sum_bps / max(ticks, 1) / 1e9,
            "avg_weighted_rate_mbps": self.wr_sum_bps / ut / 1e6,
            "haps_capacity_violation_pct": 100.0 * self.haps_violation_ticks / max(ticks, 1),
            "mission_completion": float(self.completed_ever.mean()),
            "no_fly_entries": self.no_fly_entries,
            "out_of_airspace": self.out_of_airspace,
            "ground_contacts": self.ground_contacts,
            "outage_uav_ticks": self.outage_uav_ticks,
            "denials": dict(self.denials),
            "fallback_actions": self.fallback_actions,
            "deadline_misses": self.deadline_misses,
            "rejected_replies": self.rejected_replies,
            "haps_fallbacks": self.haps_fallbacks,
            "memory_unavailable": dict(self.memory_unavailable),
            "haps_actions": dict(self.haps_actions),
            "rpm_clips": self.rpm_clips,
            "reflections": dict(self.reflections),
            "decision_outcomes": {tier: dict(c) for tier, c in self.outcomes.items()},
            "latency_s": {
                tier: {
                    "p50": _pct(v, 50),
                    "p95": _pct(v, 95),
                    "max": max(v) if v else None,
                    "total": float(sum(v)),
                    "n": len(v),
                }
                for tier, v in self.latency_s.items()
            },
            "events": list(self.events),
        }
        if wall_time_s is not None:
            out["wall_time_s"] = wall_time_s
            loop = loop_s if loop_s else wall_time_s
            out["real_time_factor"] = (ticks * self.tick_s) / loop if loop > 0 else None
        return _finite(out)

    def live(self) -> dict:
        """A small snapshot for progress messages."""
        ut = max(self.uav_ticks, 1)
        return {
            "ticks": len(self.rows),
            "collision_events": self.collision_events,
            "close_encounters": self.close_encounters,
            "handovers": self.handovers,
            "avg_data_rate_mbps": self.rate_sum_bps / ut / 1e6,
            "haps_capacity_violation_pct": 100.0 * self.haps_violation_ticks / max(len(self.rows), 1),
            "mission_completion": float(self.completed_ever.mean()),
            "fallback_actions": self.fallback_actions,
        }

    def write(self, out_dir: Path, summary: dict) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "metrics.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        with open(out_dir / "ticks.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(TICK_COLUMNS)
            w.writerows(map(operator.itemgetter(*TICK_COLUMNS), self.rows))  # DictWriter's rows, ~3× cheaper
        if self.series is not None:
            self.series.write(out_dir / "uav_series.csv")


class _Timed:
    """The context manager of :meth:`EpisodeMetrics.timed` (a class: cheaper than a generator per block)."""

    __slots__ = ("accumulate", "calls", "t0")

    def __init__(self, m: EpisodeMetrics, tier: str, accumulate: bool) -> None:
        self.calls, self.accumulate = m.latency_s[tier], accumulate  # the tier's list of call durations

    def __enter__(self) -> None:
        self.t0 = time.perf_counter()

    def __exit__(self, *exc) -> None:
        d = time.perf_counter() - self.t0
        calls = self.calls
        if self.accumulate and calls:
            calls[-1] += d
        else:
            calls.append(d)


#: Columns of uav_series.csv, one row per UAV per tick (docs/metrics.md, "Per-UAV time series").
SERIES_COLUMNS = (
    "tick",
    "sim_time_s",
    "uav",
    "active",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "p_radps",
    "q_radps",
    "r_radps",
    "serving_node",
    "sinr_db",
    "rate_mbps",
    "distance_to_target_m",
)


@dataclass
class UavSeries:
    """The per-UAV time series of one episode: row (k, m) = UAV m at time k·T, after k ticks of flight, with the
    network state computed from those positions (the one the UAVs observe at tick k). Filled only when the
    scenario sets ``sim.record_uav_series``."""

    n_uavs: int
    tick_s: float
    targets_m: np.ndarray  # (M, 3)
    _blocks: list[np.ndarray] = field(default_factory=list)

    def add(self, tick: int, state, net) -> None:
        """Tick ``tick``'s rows from a KinematicState and the NetworkState of the same tick."""
        n = self.n_uavs
        block = np.empty((n, len(SERIES_COLUMNS)))
        block[:, 0] = tick
        block[:, 1] = tick * self.tick_s
        block[:, 2] = np.arange(n)
        block[:, 3] = state.active
        block[:, 4:7] = state.positions_m
        block[:, 7:10] = state.velocities_mps
        block[:, 10:13] = state.euler_rad
        block[:, 13:16] = state.angular_velocity_radps
        srv = np.asarray(net.serving_node, dtype=np.float64)
        block[:, 16] = np.where(srv == NO_NODE, np.nan, srv)  # an empty field in the CSV
        block[:, 17] = np.asarray(net.sinr_db, dtype=np.float64)
        block[:, 18] = np.asarray(net.rate_bps, dtype=np.float64) / 1e6
        block[:, 19] = np.linalg.norm(state.positions_m - self.targets_m, axis=1)
        self._blocks.append(block)

    def array(self) -> np.ndarray:
        """All rows (ticks × M, len(SERIES_COLUMNS)), tick-major."""
        return np.concatenate(self._blocks) if self._blocks else np.empty((0, len(SERIES_COLUMNS)))

    def write(self, path: Path) -> None:
        """CSV with SERIES_COLUMNS, floats to 7 significant digits (mm at the airspace's scale); an empty field
        where a UAV has no serving node (serving_node, sinr_db)."""
        ints = np.array([c in ("tick", "uav", "active", "serving_node") for c in SERIES_COLUMNS])
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(SERIES_COLUMNS)
            for row in self.array().tolist():
                w.writerow(
                    ["" if v != v else (str(int(v)) if i else f"{v:.7g}") for v, i in zip(row, ints, strict=True)]
                )


def _finite(obj):
    """JSON-safe: NaN/inf → None, numpy scalars → Python."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
