"""The method catalogue: every entry applies to a scenario, labels follow the reasoners truthfully, names
are checked with the known ones listed."""

from __future__ import annotations

import pytest

from skylane.lab import methods
from skylane.schemas import ScenarioConfig, scenarios
from skylane.schemas import overrides as ov


def test_catalogue_applies_and_ablations_change_what_they_say() -> None:
    methods.validate_catalogue()
    base = scenarios.load("paper-m10")
    assert methods.get("proposed").scenario(base) == base
    nm = methods.get("no-memory").scenario(base)
    assert nm.agents.memory is False and nm.haps.memory is True
    meta = methods.get("no-meta").scenario(base)
    greedy = scenarios.load("greedy-m10")
    assert meta.haps.enabled is greedy.haps.enabled is False
    assert meta.channel.association_mode == greedy.channel.association_mode


def test_labels_are_truthful_about_the_reasoner() -> None:
    rule = scenarios.load("default")
    assert methods.get("proposed").label_for(rule) == "Proposed (rule-based reasoner)"
    for m in methods.CATALOGUE.values():
        assert "LLM" not in m.label_for(rule)
    llm = ov.apply(ScenarioConfig, rule, {"agents": {"edge": {"backend": "ollama", "model": "qwen3.5:9b"}}})
    label = methods.get("proposed").label_for(llm)
    assert "LLM qwen3.5:9b (ollama)" in label and "HAPS rule-based" in label
    # no meta-controller: only the edge tier is left to name
    assert methods.get("no-meta").label_for(rule) == "w/o meta-controller (rule-based reasoner)"


def test_unknown_and_planned_names() -> None:
    with pytest.raises(methods.UnknownMethod, match="unknown method 'propsed'; known: proposed, no-memory"):
        methods.check_name("propsed")
    methods.check_name("ddqn-joint")  # planned: an experiment may list it
    if "ddqn-joint" not in methods.CATALOGUE:
        with pytest.raises(methods.UnknownMethod, match="not registered yet"):
            methods.get("ddqn-joint")


def test_a_bad_override_names_the_method_and_field() -> None:
    bad = methods.Method(name="bad", label="x", kind="ablation", description="d", overrides={"agents": {"memroy": 1}})
    with pytest.raises(
        ov.OverrideError, match=r"method 'bad': unknown field 'agents.memroy'; did you mean 'agents.memory'"
    ):
        bad.scenario(ScenarioConfig())
    with pytest.raises(ValueError, match="registered already"):
        methods.register(methods.get("proposed"))


def test_methods_command_lists_each_method_with_what_it_changes() -> None:
    from typer.testing import CliRunner

    from skylane.cli import app

    r = CliRunner().invoke(app, ["lab", "methods"])
    assert r.exit_code == 0, r.output
    for m in methods.CATALOGUE.values():
        assert f"{m.name}  [{m.kind.value}]" in r.output and m.changes() in r.output
    assert "changes: haps.enabled=False, channel.association_mode='greedy'" in r.output
    heads = [ln for ln in r.output.splitlines() if ln and not ln.startswith(" ")]
    assert "Proposed (rule-based reasoner)" in heads[0]
    assert not [h for h in heads if "LLM" in h]  # the default scenario runs the rule-based reasoners


def test_training_seed_variants_fly_the_seed_slot_of_a_learned_baseline() -> None:
    base = scenarios.load("paper-m10")
    v = methods.get("ddqn-joint-s2")
    sc = v.scenario(base)
    assert sc.agents.joint.checkpoint == "seed2" and sc.agents.joint.algorithm.value == "ddqn"
    assert v.label.endswith("[training seed 2]") and v.kind is methods.MethodKind.baseline
    assert v.memory is methods.get("ddqn-joint").memory
    assert methods.training_seed_of("envelope-morl-s1") == ("envelope-morl", 1)
    assert methods.training_seed_of("ddqn-joint") == ("ddqn-joint", 0)
    # the learning modes of a training-seed variant
    learn = methods.get("envelope-morl-s1-learn").scenario(base)
    assert learn.agents.joint.checkpoint == "seed1" and learn.agents.ddqn_train is True
    # only a method that flies a shipped joint checkpoint has training seeds; seed 0 is the plain name
    for name in ("proposed-s1", "no-memory-s2", "ddqn-joint-s0", "ddqn-joint-s01"):
        assert methods.training_seed_of(name) == (name, 0)
        with pytest.raises(methods.UnknownMethod, match=r"<learned baseline>-s<S>"):
            methods.check_name(name)
