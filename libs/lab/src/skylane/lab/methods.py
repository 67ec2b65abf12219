"""Methods: the named, documented variants of the system that an experiment compares.

A method is a set of scenario overrides (tier backends, ablation switches, selectors, checkpoints) built
from the scenario's existing switches, plus how its episodes start their memory (``warm``: the
experiment's fixed warm-up memory; ``fresh``: empty pools). Two optional hooks cover what a scenario
field cannot say: ``stack_settings`` (service settings of the worker's in-process stack; methods with
the same settings share one stack) and ``prepare`` (called in the worker before each episode with the
stack and the episode's scenario, e.g. to hand the agent host a learned policy; it returns a callable
that undoes it after the episode, or None).

Adding a method is one entry in :data:`CATALOGUE` (see ``proposed`` below). ``PLANNED`` names methods that
experiments may list before they exist (the learned baselines): a sweep refuses them with that note.

Labels are truthful: ``{reasoner}`` in a label is filled from the scenario the method runs on, so a run
with the rule-based reasoners never reads "LLM".

Learning while evaluated (Algorithm 2) is the field ``learning`` (:mod:`skylane.lab.learning`): ``off`` for
every shipped method; the variants ``<method>-learn`` (within each episode, from the checkpoint) and
``<method>-carried`` (carried across episodes, a serial chain in seed order) are derived by name on demand.
So is ``<method>-s<S>`` for a learned baseline: the same method from its shipped checkpoint of training seed
S (``skylane lab train ship RUN --slot seed``), so an experiment can fly several training seeds of it and the
report can pool them (:mod:`skylane.lab.training_seeds`).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from enum import Enum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from skylane.schemas import BackendKind, ScenarioConfig
from skylane.schemas import overrides as ov

from .learning import LABELS as LEARNING_LABELS
from .learning import LearningMode, learner_kind, split_name


class MethodKind(str, Enum):
    framework = "framework"  # the system the paper proposes
    ablation = "ablation"  # the framework with one part switched off
    baseline = "baseline"  # another approach to the same task


class MemoryMode(str, Enum):
    warm = "warm"  # every episode starts from the experiment's fixed warm-up memory (docs/lab.md)
    fresh = "fresh"  # every episode starts from empty pools


#: ``prepare(stack, scenario)`` → an undo callable or None; runs in the worker before each episode.
PrepareHook = Callable[[Any, ScenarioConfig], Callable[[], None] | None]


class Method(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[a-z0-9][a-z0-9-]{0,31}$", description="Key in experiments and records.")
    label: str = Field(description="Shown in tables and legends; '{reasoner}' is filled from the scenario.")
    kind: MethodKind
    description: str = Field(description="What the method changes, in one or two sentences.")
    overrides: dict[str, Any] = Field(default_factory=dict, description="Scenario overrides (schemas.overrides).")
    memory: MemoryMode = MemoryMode.warm
    stack_settings: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="Settings per service of the in-process stack, on top of the sweep's."
    )
    prepare: PrepareHook | None = Field(default=None, exclude=True, description="Per-episode hook (see module).")
    learning: LearningMode = Field(
        default=LearningMode.off,
        description="off: act from the checkpoint; episode: learn within each episode; carried: learn across "
        "episodes as one serial chain in seed order (skylane.lab.learning).",
    )

    def scenario(self, base: ScenarioConfig) -> ScenarioConfig:
        """``base`` with this method's overrides; an override that no longer fits the scenario is an
        :class:`~skylane.schemas.overrides.OverrideError` naming the method and the field, and so is a
        learning method whose scenario runs no learner."""
        if not self.overrides:
            return base
        try:
            sc = ov.apply(ScenarioConfig, base, self.overrides)
        except ov.OverrideError as exc:
            raise ov.OverrideError(f"method {self.name!r}: {exc}") from None
        if self.learning is not LearningMode.off and learner_kind(sc) is None:
            raise ov.OverrideError(
                f"method {self.name!r} learns ({self.learning.value}) but its scenario runs no learner "
                f"(motion_selector {sc.agents.motion_selector.value}, tele_selector {sc.agents.tele_selector.value})"
            )
        return sc

    def label_for(self, sc: ScenarioConfig) -> str:
        return self.label.format(reasoner=reasoner_label(sc))

    def changes(self) -> str:
        """The overrides as dotted ``key=value`` pairs (for listings), or '(none)'."""
        pairs = [f"{k}={v!r}" for k, v in _flatten(self.overrides)]
        if self.memory is MemoryMode.fresh:
            pairs.append("memory state: fresh pools")
        if self.stack_settings:
            pairs.append(f"stack settings: {self.stack_settings}")
        if self.prepare is not None:
            pairs.append(f"per-episode hook {getattr(self.prepare, '__qualname__', 'prepare')}")
        if self.learning is not LearningMode.off:
            pairs.append(f"learning: {LEARNING_LABELS[self.learning]}")
        return ", ".join(pairs) or "(none)"


def _flatten(d: dict[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for k, v in d.items():
        if isinstance(v, dict) and v:
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _tier(cfg) -> str:
    return "rule-based" if cfg.backend is BackendKind.rule else f"LLM {cfg.model} ({cfg.backend.value})"


def reasoner_label(sc: ScenarioConfig) -> str:
    """Which reasoners the scenario really runs: 'rule-based reasoner' when both tiers (or the only tier
    left) are the rule backend, else each tier's backend and model."""
    edge = _tier(sc.agents.edge)
    if not sc.haps.enabled:
        return "rule-based reasoner" if sc.agents.edge.backend is BackendKind.rule else f"edge {edge}"
    haps = _tier(sc.haps.llm)
    if sc.agents.edge.backend is BackendKind.rule and sc.haps.llm.backend is BackendKind.rule:
        return "rule-based reasoner"
    return f"edge {edge}, HAPS {haps}"


#: The shipped methods, by name. One entry per method.
CATALOGUE: dict[str, Method] = {
    m.name: m
    for m in (
        Method(
            name="proposed",
            label="Proposed ({reasoner})",
            kind=MethodKind.framework,
            description="The hierarchical framework as the scenario configures it: HAPS meta-controller, "
            "UAV edge reasoners with memory retrieval, the scenario's tele selector. No overrides.",
        ),
        Method(
            name="no-memory",
            label="w/o memory ({reasoner})",
            kind=MethodKind.ablation,
            description="The paper's 'w/o Memory Prompt': the UAV edge agents retrieve no memories "
            "(agents.memory: false); the HAPS tier keeps its own. Under the rule backend the UAV reasoner then "
            "flies its table alone, without the memory-grounded choice among the directives the table allows "
            "(docs/agents.md).",
            overrides={"agents": {"memory": False}},
        ),
        Method(
            name="no-meta",
            label="w/o meta-controller ({reasoner})",
            kind=MethodKind.ablation,
            description="The paper's 'w/o Meta-Controller' (as scenario greedy-m10): the HAPS meta-controller is "
            "off (haps.enabled: false) and every UAV associates greedily (channel.association_mode: greedy), "
            "with no HAPS capacity gating. The channel ignores tele actions then, so the UAVs' tele selectors are "
            "not asked.",
            overrides={"haps": {"enabled": False}, "channel": {"association_mode": "greedy"}},
        ),
        Method(
            name="ddqn-joint",
            label="DDQN (learned, joint intent × tele)",
            kind=MethodKind.baseline,
            description="The paper's DDQN baseline: one Double DQN, shared by the UAVs, picks each UAV's motion "
            "intent (skylane.schemas.intents, flown by the same motion decoder G) and tele action together every "
            "T_LLM, on w·R with w = (1, 0.01, 0.1, 1) (JOINT_REWARD_WEIGHTS); no edge reasoner, no memory. The HAPS "
            "tier is the scenario's. "
            "Acts greedily from the shipped checkpoint uav_agent/data/ddqn_joint_default.pt (its training record "
            "beside it); agents.ddqn_train: true learns online within each episode from it.",
            overrides={"agents": {"motion_selector": "joint", "joint": {"algorithm": "ddqn", "checkpoint": "default"}}},
            memory=MemoryMode.fresh,
        ),
        Method(
            name="envelope-morl",
            label="Envelope MORL (learned, joint intent × tele)",
            kind=MethodKind.baseline,
            description="The paper's Envelope-MORL baseline (Yang et al. 2019): envelope Q-learning over [R_tran, "
            "−C_HO] on the same joint space, acting at the preference w = (0.5, 0.5); no edge reasoner, no memory. "
            "The HAPS tier is the scenario's. Shipped checkpoint uav_agent/data/envelope_default.pt (record "
            "beside it); agents.ddqn_train: true learns online within each episode from it.",
            overrides={
                "agents": {"motion_selector": "joint", "joint": {"algorithm": "envelope", "checkpoint": "default"}}
            },
            memory=MemoryMode.fresh,
        ),
    )
}

#: Methods experiments may name before they are registered: name → where they come from.
PLANNED: dict[str, str] = {}


class UnknownMethod(KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def register(method: Method) -> Method:
    """Add ``method`` to the catalogue (a second method of the same name is an error)."""
    if method.name in CATALOGUE:
        raise ValueError(f"method {method.name!r} is registered already")
    CATALOGUE[method.name] = method
    return method


#: ``<method>-s<S>``: a learned baseline flown from its shipped checkpoint of training seed S ≥ 1.
_TRAINING_SEED = re.compile(r"^(?P<base>[a-z0-9][a-z0-9-]*?)-s(?P<seed>[1-9][0-9]{0,2})$")


def training_seed_of(name: str) -> tuple[str, int]:
    """(the method a name flies, its training seed): ``ddqn-joint-s2`` → ('ddqn-joint', 2); any other name is
    training seed 0 of itself (the shipped default checkpoint)."""
    hit = _TRAINING_SEED.match(name)
    if hit and _joint_checkpoint(CATALOGUE.get(hit["base"])) == "default":
        return hit["base"], int(hit["seed"])
    return name, 0


def _joint_checkpoint(m: Method | None) -> str | None:
    return ((m.overrides.get("agents") or {}).get("joint") or {}).get("checkpoint") if m is not None else None


def _seed_variant(name: str) -> Method | None:
    """``<method>-s<S>`` of a registered method that flies a shipped joint checkpoint ('default'): the same
    method on its shipped checkpoint of training seed S (agents.joint.checkpoint: seed<S>)."""
    base_name, seed = training_seed_of(name)
    if seed == 0:
        return None
    base = CATALOGUE[base_name]
    return register(
        Method(
            name=name,
            label=f"{base.label} [training seed {seed}]",
            kind=base.kind,
            description=f"{base.description} Here from its shipped checkpoint of training seed {seed} "
            f"(agents.joint.checkpoint: seed{seed}; the plain name flies training seed 0).",
            overrides=ov.merge(base.overrides, {"agents": {"joint": {"checkpoint": f"seed{seed}"}}}),
            memory=base.memory,
            stack_settings=base.stack_settings,
            prepare=base.prepare,
            learning=base.learning,
        )
    )


def variant(name: str) -> Method | None:
    """The variant ``name``, registered on first use: ``<method>-s<S>`` (a learned baseline from its shipped
    checkpoint of training seed S), ``<method>-learn`` / ``<method>-carried`` (the learning modes of a method,
    itself possibly such a training-seed variant, that does not learn itself); None if ``name`` is none."""
    if name in CATALOGUE:
        return CATALOGUE[name]
    if (seeded := _seed_variant(name)) is not None:
        return seeded
    split = split_name(name)
    base = variant(split[0]) if split is not None else None
    if base is None or base.learning is not LearningMode.off:
        return None
    mode = split[1]
    m = Method(
        name=name,
        label=f"{base.label} [{LEARNING_LABELS[mode]}]",
        kind=base.kind,
        description=f"{base.description} Learning ({mode.value}): {LEARNING_LABELS[mode]} (agents.ddqn_train: true; "
        "skylane.lab.learning).",
        overrides=ov.merge(base.overrides, {"agents": {"ddqn_train": True}}),
        memory=base.memory,
        stack_settings=base.stack_settings,
        prepare=base.prepare,
        learning=mode,
    )
    return register(m)


def known() -> list[str]:
    """Every name an experiment may list: registered and planned (and ``<method>-learn`` / ``-carried``)."""
    return [*CATALOGUE, *(n for n in PLANNED if n not in CATALOGUE)]


def check_name(name: str) -> None:
    """Raise :class:`UnknownMethod` unless ``name`` is registered, planned or a variant (:func:`variant`)."""
    if name not in CATALOGUE and name not in PLANNED and variant(name) is None:
        raise UnknownMethod(
            f"unknown method {name!r}; known: {', '.join(known())} (and the variants <learned baseline>-s<S>, "
            "<method>-learn, <method>-carried)"
        )


def get(name: str) -> Method:
    """The registered method ``name``; a planned one or an unknown name is :class:`UnknownMethod`."""
    if name in CATALOGUE or variant(name) is not None:
        return CATALOGUE[name]
    if name in PLANNED:
        raise UnknownMethod(f"method {name!r} is {PLANNED[name]}")
    check_name(name)
    raise AssertionError  # unreachable


def validate_catalogue() -> None:
    """Every method's overrides name real scenario fields (run by the tests and ``skylane lab methods``)."""
    base = ScenarioConfig()
    for m in CATALOGUE.values():
        try:
            m.scenario(base)
        except (ov.OverrideError, ValidationError) as exc:
            raise ValueError(str(exc)) from None
