"""A sweep's results as the report reads them: the episodes of ``DIR/episodes.jsonl``, one per
(method, M, seed), with the failed ones counted per cell, and the metrics the report knows.

The metric catalogue (``METRICS``) is the one place that says which ``metrics.json`` keys the report
shows, with their label, unit and which direction is better. A metric a record does not carry (older
records, or a key the sim does not write yet) is *missing* for that episode: counted, never filled in.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from .records import EPISODES_FILE, EpisodeRecord, read_records

PROPOSED = "proposed"


class ReportError(ValueError):
    """Bad report input: the message names the file (and line) and what to do."""


class MetricSpec(BaseModel):
    """One reported metric: ``metrics.json[key] × scale``, in ``unit``."""

    model_config = ConfigDict(frozen=True)

    key: str
    label: str
    unit: str = ""
    scale: float = 1.0
    better: Literal["higher", "lower"] | None = None


def _m(key: str, label: str, unit: str = "", scale: float = 1.0, better=None, name: str | None = None):
    return name or key, MetricSpec(key=key, label=label, unit=unit, scale=scale, better=better)


# name → spec. Names are the report's (CSV ``metric`` column); ``key`` is the metrics.json key (docs/metrics.md).
METRICS: dict[str, MetricSpec] = dict(
    [
        _m("transport_reward", "transport reward R_tran (mean per UAV-tick)", better="higher"),
        _m("telecom_reward", "telecom reward WR (mean per UAV-tick)", "Mb/s", better="higher"),
        _m("vertical_handover_probability", "vertical handover probability (BS↔HAPS, per UAV-tick)", better="lower"),
        _m("all_handover_probability", "handover probability (all: BS↔BS and BS↔HAPS, per UAV-tick)", better="lower"),
        _m("handover_probability", "UAV-requested handover probability (per UAV-tick)", better="lower"),
        _m("collision_rate", "collision rate (fraction of UAVs in a collision)", better="lower"),
        _m("collision_events", "collisions (pairs entering d_safe, per episode)", better="lower"),
        _m("close_encounters", "close encounters (pairs closer than 2·d_safe, per episode)", better="lower"),
        _m(
            "avg_data_rate_mbps",
            "average data rate per UAV",
            "Gb/s",
            scale=1e-3,
            better="higher",
            name="avg_data_rate_gbps",
        ),
        _m("aggregate_rate_gbps", "aggregate data rate (sum over UAVs)", "Gb/s", better="higher"),
        _m("haps_capacity_violation_pct", "HAPS capacity violations (% of ticks)", "%", better="lower"),
        _m("mission_completion", "mission completion (fraction of UAVs)", better="higher"),
    ]
)


def metric_spec(name: str) -> MetricSpec:
    """The catalogue's spec, or for a metrics.json key it does not know (an experiment's ``metrics``) a plain
    one: that key, unscaled."""
    return METRICS.get(name) or MetricSpec(key=name, label=name)


@dataclass
class Cell:
    """The episodes of one (method, M): ``values[metric][seed]`` for the ok ones."""

    method: str
    n_uavs: int
    ok: dict[int, EpisodeRecord] = field(default_factory=dict)  # seed → record, in seed order
    failed: dict[int, EpisodeRecord] = field(default_factory=dict)  # seed → its last failed record
    retried: int = 0  # ok episodes that needed a second attempt

    def values(self, metric: str) -> dict[int, float]:
        """seed → the metric's value (scaled) for every ok episode that carries it."""
        spec = metric_spec(metric)
        out = {}
        for seed, rec in self.ok.items():
            v = rec.metrics.get(spec.key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                continue
            out[seed] = float(v) * spec.scale
        return out

    def n_missing(self, metric: str) -> int:
        return len(self.ok) - len(self.values(metric))


@dataclass
class Results:
    """Everything the report derives its tables and figures from."""

    dir: Path
    cells: dict[tuple[str, int], Cell]
    versions: Counter  # CodeVersion.label → ok + failed episodes
    experiments: list[str]
    superseded: int  # records replaced by a later record of the same (method, M, seed)
    experiment: ExperimentInfo | None = None  # the experiment behind the results, if the sweep wrote it
    experiment_source: str = ""  # where it was read from

    @property
    def methods(self) -> list[str]:
        seen = {m for m, _ in self.cells}
        order = list(self.experiment.methods) if self.experiment is not None else []
        order = [m for m in order if m in seen]
        rest = sorted(seen - set(order), key=lambda m: (m != PROPOSED, m))
        return order + rest

    @property
    def metric_names(self) -> list[str]:
        """The catalogue's metrics, then the experiment's ``metrics`` keys the catalogue does not cover."""
        keys = {spec.key for spec in METRICS.values()}
        extra = [k for k in (self.experiment.metrics if self.experiment is not None else []) if k not in keys]
        return [*METRICS, *extra]

    def expected(self) -> int | None:
        """Episodes per cell the experiment asks for (None: unknown)."""
        return self.experiment.episodes if self.experiment is not None else None

    @property
    def densities(self) -> list[int]:
        return sorted({n for _, n in self.cells})

    def cell(self, method: str, n_uavs: int) -> Cell | None:
        return self.cells.get((method, n_uavs))

    def paired(self, metric: str, method: str, base: str, n_uavs: int | None = None) -> tuple[list[float], list[float]]:
        """(method's values, base's values) over the (M, seed) both have ok with the metric; every M when
        ``n_uavs`` is None."""
        a, b = [], []
        for n in [n_uavs] if n_uavs is not None else self.densities:
            ca, cb = self.cell(method, n), self.cell(base, n)
            if ca is None or cb is None:
                continue
            va, vb = ca.values(metric), cb.values(metric)
            for seed in sorted(va.keys() & vb.keys()):
                a.append(va[seed])
                b.append(vb[seed])
        return a, b

    def artifact(self, rec: EpisodeRecord, name: str) -> Path | None:
        """An episode's file (``uav_series.csv``, ``ticks.csv``, ``scenario.json``), or None."""
        if rec.artifacts is None:
            return None
        p = self.dir / rec.artifacts / name
        return p if p.is_file() else None


INFO_FILES = ("experiment.json", "experiment.yaml", "experiment.yml")


class ExperimentInfo(BaseModel):
    """What the report reads of the experiment the sweep ran (its copy ``DIR/experiment.json``, written by
    ``skylane lab sweep`` with ``--episodes`` / ``--methods`` applied); other fields are ignored."""

    model_config = ConfigDict(extra="ignore")

    name: str
    methods: list[str] = Field(default_factory=list)
    densities: list[int] = Field(default_factory=list)
    episodes: int | None = None
    duration_s: float | None = None
    metrics: list[str] = Field(default_factory=list)
    figures: list[str] = Field(default_factory=list)
    snapshots_s: list[float] = Field(default_factory=list)


def _experiment(d: Path) -> tuple[ExperimentInfo | None, str]:
    for name in INFO_FILES:
        p = d / name
        if not p.is_file():
            continue
        try:
            data = json.loads(p.read_text()) if p.suffix == ".json" else yaml.safe_load(p.read_text())
            return ExperimentInfo.model_validate(data), str(p)
        except (ValueError, yaml.YAMLError) as exc:
            raise ReportError(f"{p}: not an experiment ({str(exc).splitlines()[0]})") from None
    return None, ""


def load_results(results_dir: Path | str) -> Results:
    """Read ``results_dir/episodes.jsonl``. Per (method, M, seed) the last ok record counts (a retried
    episode's failed first attempt is superseded); a key with no ok record is a failed episode of its
    cell. Raises ReportError naming the file (and line) on missing or bad input."""
    d = Path(results_dir)
    path = d / EPISODES_FILE
    if not path.is_file():
        raise ReportError(f"{path}: no such file (run `skylane lab sweep EXPERIMENT --results {d}` first)")
    try:
        records = list(read_records(d))
    except ValueError as exc:
        raise ReportError(str(exc)) from None
    if not records:
        raise ReportError(f"{path}: no episode records")
    last: dict[tuple[str, int, int], EpisodeRecord] = {}
    superseded = 0
    versions: Counter = Counter()
    experiments: list[str] = []
    for rec in records:
        k = (rec.key.method, rec.key.n_uavs, rec.key.seed)
        if rec.experiment not in experiments:
            experiments.append(rec.experiment)
        prev = last.get(k)
        if prev is not None:
            superseded += 1
            if prev.status == "ok" and rec.status == "failed":
                continue  # an ok episode is never replaced by a later failure
        last[k] = rec
    cells: dict[tuple[str, int], Cell] = {}
    for (method, n, seed), rec in sorted(last.items()):  # a cell's episodes in seed order, whatever order the
        # workers finished them in (a bootstrap CI resamples by position)
        c = cells.setdefault((method, n), Cell(method=method, n_uavs=n))
        versions[rec.code_version.label] += 1
        if rec.status == "ok":
            c.ok[seed] = rec
            c.retried += int(rec.attempt > 1)
        else:
            c.failed[seed] = rec
    exp, exp_source = _experiment(d)
    return Results(
        dir=d,
        cells=dict(sorted(cells.items(), key=lambda kv: (kv[0][1], kv[0][0]))),
        versions=versions,
        experiments=experiments,
        superseded=superseded,
        experiment=exp,
        experiment_source=exp_source,
    )


def decision_sources(cell: Cell) -> dict[str, list[str]]:
    """tier → the directive sources/outcomes its episodes report (``decision_outcomes``): ``rule`` means the
    rule-based reasoner decided; anything else (an LLM backend's outcomes) is listed as it is."""
    out: dict[str, set[str]] = defaultdict(set)
    for rec in cell.ok.values():
        for tier, counts in (rec.metrics.get("decision_outcomes") or {}).items():
            out[tier] |= {k for k, v in counts.items() if v}
    return {tier: sorted(v) for tier, v in sorted(out.items())}
