"""The intent catalogue, scenario overrides (--set, nested merges) and the version stamp."""

from __future__ import annotations

import pytest

from skylane.runtime.version import CodeVersion, code_version
from skylane.schemas import ScenarioConfig, SemanticDirective, intents, overrides, scenarios


def test_intents_are_valid_directives_in_a_fixed_order() -> None:
    assert intents.N_INTENTS == len(intents.INTENT_NAMES) == 10
    for i, name in enumerate(intents.INTENT_NAMES):
        d = intents.intent(i)
        assert isinstance(d, SemanticDirective)
        assert intents.intent(name) is d
        assert intents.intent_index(name) == i
    assert intents.intent("hold").maneuver.value == "hold"
    with pytest.raises(IndexError, match=r"0\.\.9"):
        intents.intent(10)
    with pytest.raises(KeyError, match="known: hold"):
        intents.intent("loop")


@pytest.mark.parametrize("n_bs", [1, 4])
def test_joint_actions_round_trip(n_bs: int) -> None:
    n = intents.joint_action_count(n_bs)
    assert n == intents.N_INTENTS * (n_bs + 2)
    seen = set()
    for a in range(n):
        i, t = intents.split_joint_action(a, n_bs)
        assert 0 <= i < intents.N_INTENTS and 0 <= t < n_bs + 2
        assert intents.joint_action(i, t, n_bs) == a
        seen.add((i, t))
    assert len(seen) == n
    with pytest.raises(IndexError):
        intents.split_joint_action(n, n_bs)


def test_merge_is_nested_and_pure() -> None:
    base = {"agents": {"memory": True, "memory_k": 5}, "n_uavs": 3}
    out = overrides.merge(base, {"agents": {"memory": False}})
    assert out == {"agents": {"memory": False, "memory_k": 5}, "n_uavs": 3}
    assert base["agents"]["memory"] is True


def test_parse_set_reads_yaml_values() -> None:
    assert overrides.parse_set("agents.edge.backend=ollama") == {"agents": {"edge": {"backend": "ollama"}}}
    assert overrides.parse_set("n_uavs=12") == {"n_uavs": 12}
    assert overrides.parse_set("haps.enabled=false") == {"haps": {"enabled": False}}
    assert overrides.parse_sets(["n_uavs=3", "n_uavs=4", "seed=2"]) == {"n_uavs": 4, "seed": 2}
    for bad in ("n_uavs", "=3", "a..b=1"):
        with pytest.raises(overrides.OverrideError, match="KEY=VALUE"):
            overrides.parse_set(bad)


def test_apply_names_the_field_and_suggests() -> None:
    sc = scenarios.load("default")
    with pytest.raises(overrides.OverrideError, match=r"unknown field 'agents.memry'; did you mean 'agents.memory'"):
        overrides.apply(ScenarioConfig, sc, {"agents": {"memry": False}})
    with pytest.raises(overrides.OverrideError, match=r"^n_uavs: .*greater than or equal to 1 \(got -1\)"):
        overrides.apply(ScenarioConfig, sc, {"n_uavs": -1})
    out = overrides.apply(ScenarioConfig, sc, overrides.parse_set("agents.memory=false"))
    assert out.agents.memory is False and sc.agents.memory is True
    assert out.model_dump(exclude={"agents"}) == sc.model_dump(exclude={"agents"})


def test_code_version_of_this_checkout() -> None:
    v = code_version()
    assert v.version and v.commit and len(v.commit) == 40
    assert v.label.startswith(f"{v.version}+{v.commit[:12]}")
    assert CodeVersion(version="1.0").label == "1.0"
    assert CodeVersion(version="1.0", commit="a" * 40, dirty=True).label == "1.0+aaaaaaaaaaaa.dirty"
