"""Learned baselines over several training seeds: the crossed bootstrap, the checkpoint slots they fly, the
report's pooled rows on hand-built results, and the sweep's refusal of a missing slot."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from skylane.lab import experiments as xp
from skylane.lab import stats, sweep, training_seeds
from skylane.lab import train as tr
from skylane.lab.report import build_report
from skylane.lab.results import load_results
from skylane.schemas.joint_config import JointAlgorithm, JointPolicyConfig
from skylane.uav_agent.checkpoints import DEFAULT_CHECKPOINTS, resolve_joint_checkpoint, shipped_checkpoint

from .hand_results import write_results

DENSITIES = (5, 10)
SEEDS = range(6)
#: transport reward offset of each method (a training seed of ddqn-joint is its own draw)
OFFSET = {"proposed": 0.5, "ddqn-joint": 0.30, "ddqn-joint-s1": 0.10, "ddqn-joint-s2": 0.20, "no-memory": 0.4}


def _value(method: str, m: int, seed: int) -> float:
    return OFFSET[method] + 0.01 * seed + m / 1000


def _results(root: Path, methods=tuple(OFFSET), drop=()) -> Path:
    episodes = {
        (method, m, seed): {"transport_reward": _value(method, m, seed), "mission_completion": 1.0}
        for method in methods
        for m in DENSITIES
        for seed in SEEDS
        if (method, m, seed) not in drop
    }
    return write_results(root / "results", episodes)


def test_crossed_bootstrap_resamples_training_seeds_and_episodes() -> None:
    rng = np.random.default_rng(3)
    episodes = rng.normal(0.0, 1.0, 60)
    same = np.tile(episodes, (3, 1))  # three training seeds that learned the same policy
    spread = same + np.array([[-1.0], [0.0], [1.0]])  # ... or three different ones
    e_same, e_spread = stats.crossed_mean_ci(same), stats.crossed_mean_ci(spread)
    assert e_same.mean == pytest.approx(episodes.mean()) and e_spread.mean == pytest.approx(episodes.mean())
    assert e_same.n == e_spread.n == 60 and not e_same.flag
    assert e_same.lo < e_same.mean < e_same.hi
    # with no seed-to-seed difference it is the episode bootstrap (another generator: close, not equal)
    ep = stats.mean_ci(episodes)
    assert e_same.hi - e_same.lo == pytest.approx(ep.hi - ep.lo, rel=0.15)
    # seeds that differ widen it well beyond the episode bootstrap of the pooled 180 episodes
    pooled = stats.mean_ci(spread.reshape(-1))
    assert (e_spread.hi - e_spread.lo) > 3 * (pooled.hi - pooled.lo)
    assert stats.crossed_mean_ci(spread) == e_spread  # deterministic
    one = stats.crossed_mean_ci(spread[:1])
    assert one.flag == "one training seed" and (one.lo, one.hi) == (
        stats.mean_ci(spread[0]).lo,
        stats.mean_ci(spread[0]).hi,
    )
    assert stats.crossed_mean_ci(np.zeros((3, 4))).flag == "constant"
    assert stats.crossed_mean_ci(np.zeros((0, 0))).flag == "empty"
    with pytest.raises(ValueError, match="finite"):
        stats.crossed_mean_ci(np.array([[1.0, np.nan]]))


def test_pooled_rows_per_m_and_over_every_m(tmp_path) -> None:
    res = load_results(_results(tmp_path, drop={("ddqn-joint-s2", 10, 5)}))
    assert training_seeds.families(res) == {"ddqn-joint": {0: "ddqn-joint", 1: "ddqn-joint-s1", 2: "ddqn-joint-s2"}}
    rows = {(r["n_uavs"], r["metric"]): r for r in training_seeds.rows(res)}
    r5 = rows[("5", "transport_reward")]
    want = [np.mean([_value(f, 5, s) for s in SEEDS]) for f in ("ddqn-joint", "ddqn-joint-s1", "ddqn-joint-s2")]
    assert [float(x) for x in r5["seed_means"].split("|")] == pytest.approx(want)
    assert float(r5["mean"]) == pytest.approx(np.mean(want)) and r5["n"] == 6 and r5["training_seeds"] == "0,1,2"
    assert float(r5["seed_min"]) == pytest.approx(min(want)) and float(r5["ci_lo"]) <= float(r5["mean"])
    # the paired difference from proposed: each seed's constant shift, pooled
    shifts = [OFFSET[f] - OFFSET["proposed"] for f in ("ddqn-joint", "ddqn-joint-s1", "ddqn-joint-s2")]
    assert [float(x) for x in r5["diff_vs_proposed_by_seed"].split("|")] == pytest.approx(shifts)
    assert float(r5["diff_vs_proposed"]) == pytest.approx(np.mean(shifts))
    assert float(r5["diff_ci_lo"]) < np.mean(shifts) < float(r5["diff_ci_hi"])
    # M = 10: the episode seed 5 that training seed 2 lacks is left out for every training seed
    assert rows[("10", "transport_reward")]["n"] == 5
    assert rows[("all", "transport_reward")]["n"] == 11 and rows[("all", "transport_reward")]["n_paired"] == 11


def test_the_report_pools_training_seeds_only_when_there_are_several(tmp_path) -> None:
    out = tmp_path / "a" / "report"
    rep = build_report(_results(tmp_path / "a"), out)
    assert {"training_seeds.csv", "training_seeds.png"} <= {p.name for p in rep.written}
    with open(out / "training_seeds.csv") as fh:
        assert {r["method"] for r in csv.DictReader(fh)} == {"ddqn-joint"}
    img = mpimg.imread(out / "training_seeds.png")
    assert img.shape[0] > 200 and np.ptp(img[..., :3]) > 0.5  # a drawn figure, not a blank canvas
    # the section's pooled row: the family under the base method's name, its three seeds' means and the pool
    section = (out / "summary.md").read_text().split("## Training seeds")[1].split("\n## ")[0]
    row = next(line for line in section.splitlines() if "transport_reward" in line)
    seeds = [
        np.mean([_value(f, m, s) for m in DENSITIES for s in SEEDS])
        for f in ("ddqn-joint", "ddqn-joint-s1", "ddqn-joint-s2")
    ]
    assert row.startswith("| ddqn-joint | 0,1,2 | transport_reward | 12 | ")
    assert ", ".join(f"{v:.4g}" for v in seeds) in row and f"{np.mean(seeds):.4g} [" in row
    plain = build_report(_results(tmp_path / "b", methods=("proposed", "ddqn-joint", "no-memory")))
    assert "training_seeds.csv" not in {p.name for p in plain.written}
    assert "## Training seeds" not in (tmp_path / "b" / "results" / "report" / "summary.md").read_text()


def test_checkpoint_slots_resolve_and_a_missing_one_is_named(tmp_path) -> None:
    assert shipped_checkpoint(JointAlgorithm.ddqn, 0) == DEFAULT_CHECKPOINTS[JointAlgorithm.ddqn]
    assert shipped_checkpoint(JointAlgorithm.envelope, 2).name == "envelope_s2.pt"
    cfg = JointPolicyConfig(algorithm="ddqn", checkpoint="seed0")
    assert resolve_joint_checkpoint(cfg) == DEFAULT_CHECKPOINTS[JointAlgorithm.ddqn]
    with pytest.raises(ValueError, match=r"no shipped checkpoint ddqn_joint_s999.pt .*ship RUN --slot seed"):
        resolve_joint_checkpoint(JointPolicyConfig(algorithm="ddqn", checkpoint="seed999"))
    exp = xp.load("paper-fig9").model_copy(update={"methods": ["ddqn-joint-s999"], "episodes": 1, "densities": [5]})
    with pytest.raises(xp.ExperimentError, match=r"method 'ddqn-joint-s999': no shipped checkpoint"):
        sweep.plan(exp, tmp_path)


def test_ship_into_a_training_seed_slot(tmp_path, monkeypatch) -> None:
    dest = tmp_path / "data" / "ddqn_joint_default.pt"
    dest.parent.mkdir()
    monkeypatch.setitem(tr.SHIPPED, "ddqn-joint", dest)  # never the real package data in a test
    assert tr.shipped_path("ddqn-joint") == tr.shipped_path("ddqn-joint", 0) == dest
    assert tr.shipped_path("ddqn-joint", 3) == dest.with_name("ddqn_joint_s3.pt")
    with pytest.raises(ValueError, match="tele-ddqn ships one checkpoint only"):
        tr.shipped_path("tele-ddqn", 1)
    ckpt, curve = tmp_path / "checkpoint.pt", tmp_path / "curve.json"
    ckpt.write_bytes(b"weights")
    curve.write_text("{}")
    out = tr.install("ddqn-joint", ckpt, {"method": "ddqn-joint", "network_seed": 3}, curve, 3)
    assert out.read_bytes() == b"weights" and not dest.exists()
    assert '"checkpoint": "ddqn_joint_s3.pt"' in out.with_suffix(".json").read_text()
