"""Experiments: methods × densities × seeds × duration on a base scenario, validated like scenarios.

An experiment is a YAML file; the shipped ones are package data in the ``experiments/`` folder beside
this module (``load("paper-fig9")``); any other path ending in ``.yaml`` loads too. Every cell
(method, M) flies the same missions: episode ``i`` at density ``M`` has the scenario seed
:func:`episode_seed` (seed base, M, i) whatever the method, worker or order. The scenario of an episode
is the base scenario, then the experiment's ``overrides``, then M / seed / duration / series recording,
then the method's overrides (:func:`episode_scenario`).

A bad file is a one- or two-line error naming the file, the field and a fix (:class:`ExperimentError`).
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import Enum
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from skylane.schemas import ScenarioConfig, scenarios
from skylane.schemas import overrides as ov

from . import methods as mth

DIR = Path(__file__).resolve().parent / "experiments"

#: Scenario seeds of warm-up (memory) episodes start here; evaluation seeds stay below it, so no training
#: seed is ever an evaluation seed.
WARMUP_SEED_BASE = 1_000_000_000
#: Seeds of one density: ``seed_base + SEED_STRIDE · M + i`` for i < SEED_STRIDE.
SEED_STRIDE = 10_000
#: Scenario fields an experiment sets per episode; a method may not override them (it would change the
#: missions it is compared on).
PER_EPISODE_FIELDS = ("n_uavs", "seed", "duration_s")


class Figure(str, Enum):
    """What a report draws from an experiment's records (``skylane lab report``)."""

    fig9a = "fig9a"  # transport reward vs M, one line per method
    fig9b = "fig9b"  # vertical handover probability vs M, one line per method
    table1 = "table1"  # collision rate, aggregate data rate, HAPS capacity violations per method (M = 30)
    fig5 = "fig5"  # case study: attitude, body rates, 3D trajectories, distance vs data rate (uav series)
    fig7 = "fig7"  # association topologies at the snapshot times (uav series)


class ExperimentError(ValueError):
    """A bad experiment: one or two lines naming the file, the field and a fix."""


class Warmup(BaseModel):
    """How the fixed warm-up memory of each density is built (docs/lab.md, "Memory state")."""

    model_config = ConfigDict(extra="forbid")

    method: str = Field(default="proposed", description="Method whose episodes fill the memory.")
    episodes: int = Field(default=2, ge=0, le=100, description="Warm-up episodes per density, chained.")
    duration_s: float | None = Field(default=None, gt=0, description="Per warm-up episode, s; None: the experiment's.")


class Experiment(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$", description="Results go to results/<name>/.")
    description: str = ""
    base_scenario: str = Field(
        default="default", description="A shipped scenario name, or a YAML path (relative to the experiment file)."
    )
    overrides: dict[str, Any] = Field(default_factory=dict, description="Scenario overrides for every episode.")
    methods: list[str] = Field(min_length=1, description="Method names (skylane lab methods).")
    densities: list[int] = Field(min_length=1, description="Values of M (UAVs per episode).")
    episodes: int = Field(default=10, ge=1, lt=SEED_STRIDE, description="Episodes (seeds) per (method, M) cell.")
    duration_s: float = Field(default=60.0, gt=0, description="Simulated flight time per episode, s.")
    seed_base: int = Field(default=0, ge=0, description="Scenario seeds derive from it, M and the seed index.")
    metrics: list[str] = Field(
        default_factory=list, description="metrics.json keys the report tabulates (the report checks them)."
    )
    figures: list[Figure] = Field(default_factory=list)
    record_uav_series: bool = Field(default=False, description="sim.record_uav_series for every episode.")
    snapshots_s: list[float] = Field(
        default_factory=list, description="Fig. 7: simulated times (s) of the association snapshots."
    )
    warmup: Warmup = Field(default_factory=Warmup)

    @field_validator("methods")
    @classmethod
    def _methods_known(cls, v: list[str]) -> list[str]:
        for name in v:
            mth.check_name(name)
        if len(set(v)) != len(v):
            raise ValueError(f"methods listed twice: {sorted({n for n in v if v.count(n) > 1})}")
        return v

    @field_validator("densities")
    @classmethod
    def _densities(cls, v: list[int]) -> list[int]:
        if any(m < 1 or m > 1000 for m in v) or len(set(v)) != len(v):
            raise ValueError(f"densities must be distinct values of M in 1..1000, got {v}")
        return v

    @field_validator("metrics")
    @classmethod
    def _metric_names(cls, v: list[str]) -> list[str]:
        bad = [m for m in v if not m.isidentifier()]
        if bad:
            raise ValueError(f"metric names are metrics.json keys (identifiers), got {bad}")
        return v

    @model_validator(mode="after")
    def _seeds_below_warmup(self) -> Experiment:
        top = episode_seed(self.seed_base, max(self.densities), self.episodes - 1)
        if top >= WARMUP_SEED_BASE:
            raise ValueError(
                f"seed_base {self.seed_base} reaches seed {top}, into the warm-up seeds (≥ {WARMUP_SEED_BASE}): "
                "use a smaller seed_base"
            )
        if self.snapshots_s and max(self.snapshots_s) > self.duration_s:
            raise ValueError(f"snapshots_s {self.snapshots_s} go past duration_s {self.duration_s:g}")
        return self

    # -------------------------------------------------------------------------------------------------
    def select(self, names: Iterable[str] | None) -> Experiment:
        """This experiment restricted to ``names`` (in the experiment's order); each must be one of its methods."""
        if names is None:
            return self
        names = [n.strip() for n in names if n.strip()]
        extra = [n for n in names if n not in self.methods]
        if extra:
            raise ExperimentError(
                f"--methods {','.join(extra)}: not in experiment {self.name!r} (its methods: {', '.join(self.methods)})"
            )
        return self.model_copy(update={"methods": [m for m in self.methods if m in names]})

    def registered_methods(self) -> list[mth.Method]:
        """The experiment's methods, each registered; a planned or unknown one is :class:`ExperimentError`."""
        missing = [n for n in self.methods if mth.variant(n) is None]  # a variant is registered on first use
        if missing:
            why = mth.PLANNED.get(missing[0], "not registered")
            ready = ",".join(n for n in self.methods if n in mth.CATALOGUE)
            fix = f"; run the registered ones with --methods {ready}" if ready else ""
            raise ExperimentError(f"experiment {self.name!r}: method {missing[0]!r} is {why}{fix}")
        return [mth.CATALOGUE[n] for n in self.methods]


def episode_seed(seed_base: int, n_uavs: int, index: int) -> int:
    """The scenario seed of episode ``index`` at density ``n_uavs``: the same for every method."""
    return seed_base + SEED_STRIDE * n_uavs + index


def warmup_seed(n_uavs: int, index: int) -> int:
    """The scenario seed of warm-up episode ``index`` at density ``n_uavs`` (never an evaluation seed)."""
    return WARMUP_SEED_BASE + SEED_STRIDE * n_uavs + index


def names() -> list[str]:
    return sorted(p.stem for p in DIR.glob("*.yaml"))


def path_of(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise ExperimentError(f"{p}: no such experiment file")
        return p
    shipped = DIR / f"{name_or_path}.yaml"
    if not shipped.is_file():
        raise ExperimentError(f"no shipped experiment {str(name_or_path)!r}; known: {', '.join(names())} (or a .yaml)")
    return shipped


def load(name_or_path: str | Path) -> Experiment:
    """A shipped experiment by name, or a YAML file; validated down to every cell's scenario."""
    path = path_of(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f":{where.line + 1}" if where is not None else ""
        raise ExperimentError(f"{path}{at}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ExperimentError(f"{path}: an experiment is a mapping of fields (name, methods, densities, …)")
    try:
        ov.check_fields(Experiment, data)  # a misspelt field gets the nearest name as its fix
        exp = Experiment.model_validate(data)
    except ov.OverrideError as exc:
        raise ExperimentError(f"{path}: {exc}") from None
    except ValidationError as exc:
        raise ExperimentError(ov.describe(exc, str(path))) from None
    except mth.UnknownMethod as exc:  # raised inside a validator: pydantic passes KeyErrors through
        raise ExperimentError(f"{path}: methods: {exc}") from None
    ref = Path(exp.base_scenario)
    if ref.suffix in (".yaml", ".yml") and not ref.is_absolute():  # relative to the experiment file
        exp = exp.model_copy(update={"base_scenario": str((path.parent / ref).resolve())})
    check(exp, path)
    return exp


def check(exp: Experiment, path: Path | str = "") -> None:
    """Build the scenario of one episode of every (registered method, M): a field that does not exist or a
    value it cannot take is an :class:`ExperimentError` naming the file and the field."""
    src = str(path) or f"experiment {exp.name!r}"
    base = base_scenario(exp, src=src)
    if exp.warmup.method not in mth.CATALOGUE:
        raise ExperimentError(f"{src}: warmup.method {exp.warmup.method!r} is not a registered method")
    for name in exp.methods:
        if name not in mth.CATALOGUE:
            continue  # planned: checked when it is registered
        m = mth.CATALOGUE[name]
        touched = [f for f in PER_EPISODE_FIELDS if f in m.overrides]
        if touched:
            raise ExperimentError(f"{src}: method {name!r} overrides {touched}, which the experiment sets per episode")
        for n in exp.densities:
            try:
                _build(exp, base, m, n, 0)
            except ov.OverrideError as exc:
                raise ExperimentError(f"{src}: {exc}") from None


def base_scenario(exp: Experiment, src: str = "") -> ScenarioConfig:
    """The base scenario with the experiment's overrides applied."""
    src = src or f"experiment {exp.name!r}"
    ref = Path(exp.base_scenario)
    try:
        yaml_file = ref.suffix in (".yaml", ".yml")
        base = ScenarioConfig.from_yaml(ref) if yaml_file else scenarios.load(exp.base_scenario)
    except KeyError as exc:
        raise ExperimentError(f"{src}: base_scenario: {exc.args[0]}") from None
    except (OSError, ValidationError, ValueError) as exc:
        raise ExperimentError(f"{src}: base_scenario {exp.base_scenario!r}: {str(exc).splitlines()[0]}") from None
    if not exp.overrides:
        return base
    try:
        return ov.apply(ScenarioConfig, base, exp.overrides)
    except ov.OverrideError as exc:
        raise ExperimentError(f"{src}: overrides: {exc}") from None


def _build(exp: Experiment, base: ScenarioConfig, method: mth.Method, n_uavs: int, index: int) -> ScenarioConfig:
    data = base.model_dump()
    data.update(n_uavs=n_uavs, seed=episode_seed(exp.seed_base, n_uavs, index), duration_s=exp.duration_s)
    data["name"] = f"{exp.name}-m{n_uavs}"
    if exp.record_uav_series:
        data["sim"]["record_uav_series"] = True
    try:
        sc = ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ov.OverrideError(f"M = {n_uavs}: {ov.describe(exc)}") from None
    return method.scenario(sc)


@lru_cache(maxsize=64)
def _cell_template(exp_json: str, method: str, n_uavs: int) -> ScenarioConfig:
    exp = Experiment.model_validate_json(exp_json)
    return _build(exp, base_scenario(exp), mth.get(method), n_uavs, 0)


def episode_scenario(exp: Experiment, method: str, n_uavs: int, index: int) -> ScenarioConfig:
    """The scenario of episode ``index`` of cell (``method``, ``n_uavs``). Its seed is
    :func:`episode_seed` (never the method's, worker's or the order's)."""
    tpl = _cell_template(exp.model_dump_json(), method, n_uavs)
    return tpl.model_copy(update={"seed": episode_seed(exp.seed_base, n_uavs, index)})


def warmup_scenario(exp: Experiment, n_uavs: int, index: int) -> ScenarioConfig:
    """Warm-up episode ``index`` at ``n_uavs``: the warm-up method on a warm-up seed."""
    tpl = _cell_template(exp.model_dump_json(), exp.warmup.method, n_uavs)
    upd: dict[str, Any] = {"seed": warmup_seed(n_uavs, index), "name": f"{exp.name}-warmup-m{n_uavs}"}
    if exp.warmup.duration_s is not None:
        upd["duration_s"] = exp.warmup.duration_s
    sc = tpl.model_copy(update=upd)
    return ScenarioConfig.model_validate(sc.model_dump())  # re-checks whole ticks for a new duration
