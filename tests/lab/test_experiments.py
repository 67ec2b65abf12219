"""Experiments: the shipped files load and validate down to every cell's scenario; a bad file is a short
error naming the file, the field and a fix; seeds depend on (seed base, M, index) only."""

from __future__ import annotations

from pathlib import Path

import pytest

from skylane.lab import experiments as xp
from skylane.lab import methods as mth
from skylane.lab.sweep import SweepError, plan


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "exp.yaml"
    p.write_text(body)
    return p


def test_shipped_experiments_load() -> None:
    assert {"paper-fig9", "paper-table1", "paper-fig5", "paper-fig7", "smoke"} <= set(xp.names())
    fig9 = xp.load("paper-fig9")
    assert fig9.densities == [5, 10, 15, 20, 25, 30] and fig9.episodes == 50 and fig9.duration_s == 60
    assert fig9.methods == ["proposed", "no-memory", "no-meta", "ddqn-joint", "envelope-morl"]
    assert xp.load("paper-table1").methods == ["proposed", "no-memory", "no-meta"]
    fig5 = xp.load("paper-fig5")
    sc = xp.episode_scenario(fig5, "proposed", 3, 0)
    assert sc.channel.n_bs == 1 and sc.agents.tele_selector.value == "greedy" and sc.sim.record_uav_series
    assert sc.duration_s == 20


def test_seeds_are_shared_by_methods_and_never_warmup_seeds() -> None:
    exp = xp.load("smoke")
    seeds = {m: [xp.episode_scenario(exp, m, 3, i).seed for i in range(exp.episodes)] for m in exp.methods}
    assert len({tuple(v) for v in seeds.values()}) == 1
    assert seeds["proposed"] == [xp.episode_seed(exp.seed_base, 3, i) for i in range(exp.episodes)]
    assert xp.warmup_scenario(exp, 3, 0).seed >= xp.WARMUP_SEED_BASE > max(seeds["proposed"])
    meta = xp.episode_scenario(exp, "no-meta", 3, 1)
    assert meta.haps.enabled is False and meta.n_uavs == 3 and meta.duration_s == exp.duration_s


def test_unknown_method_lists_the_known_ones(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: x\nmethods: [proposed, propsed]\ndensities: [2]\n")
    with pytest.raises(xp.ExperimentError) as e:
        xp.load(p)
    msg = str(e.value)
    assert str(p) in msg and "unknown method 'propsed'" in msg and "known: proposed, no-memory, no-meta" in msg
    assert len(msg.splitlines()) <= 2


def test_bad_field_and_bad_override_name_file_field_and_fix(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: x\nmethods: [proposed]\ndensities: [2]\nepisodez: 3\n")
    with pytest.raises(xp.ExperimentError, match=r"exp.yaml: unknown field 'episodez'; did you mean 'episodes'\?"):
        xp.load(p)
    p = _write(tmp_path, "name: x\nmethods: [proposed]\ndensities: [2]\noverrides: {agents: {memroy: false}}\n")
    with pytest.raises(xp.ExperimentError, match=r"exp.yaml: overrides: unknown field 'agents.memroy'; did you mean"):
        xp.load(p)
    p = _write(tmp_path, "name: x\nmethods: [proposed]\ndensities: [2]\nduration_s: 0.01\n")
    with pytest.raises(xp.ExperimentError, match=r"exp.yaml: .*whole number of ticks"):
        xp.load(p)
    p = _write(tmp_path, "name: x\nmethods: [proposed]\ndensities: [2]\nbase_scenario: nope\n")
    with pytest.raises(xp.ExperimentError, match=r"base_scenario: no shipped scenario 'nope'; known:"):
        xp.load(p)
    p = _write(tmp_path, "name: x\nmethods: [proposed\n")
    with pytest.raises(xp.ExperimentError, match=r"exp.yaml:\d+: not valid YAML"):
        xp.load(p)
    p = _write(tmp_path, "name: x\nmethods: [proposed]\ndensities: [30]\nseed_base: 999990000\n")
    with pytest.raises(xp.ExperimentError, match="into the warm-up seeds"):
        xp.load(p)
    with pytest.raises(xp.ExperimentError, match=r"no shipped experiment 'nope'; known: .*smoke"):
        xp.load("nope")


def test_planned_methods_are_refused_by_the_sweep_and_can_be_filtered(tmp_path: Path) -> None:
    exp = xp.load("paper-fig9").model_copy(update={"episodes": 1})
    missing = [m for m in exp.methods if m not in mth.CATALOGUE]
    if missing:
        ready = ",".join(m for m in exp.methods if m in mth.CATALOGUE)
        with pytest.raises(
            xp.ExperimentError, match=f"method '{missing[0]}' is .*not registered yet; .*--methods {ready}"
        ):
            plan(exp, tmp_path)
    sel = exp.select(["no-meta", "proposed"])
    assert sel.methods == ["proposed", "no-meta"]  # the experiment's order
    assert len(plan(sel, tmp_path)) == 2 * 6
    with pytest.raises(xp.ExperimentError, match="--methods bogus: not in experiment 'paper-fig9'"):
        exp.select(["bogus"])
    assert issubclass(SweepError, RuntimeError)
