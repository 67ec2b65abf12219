"""`skylane lab train METHOD` end to end on tiny budgets (real episodes in-process): each method writes a
checkpoint that loads into an episode, a curve with its budget, a PNG; Fig. 8 from several curves; the
convergence rule; the shipped folder is refused without --ship; training seeds are never evaluation seeds."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from skylane.lab.train import (
    COMPACT_FIELDS,
    METHODS,
    app,
    compact,
    convergence,
    heldout_seed,
    method_label,
    objective_weights,
    paired_comparison,
    plot_curves,
    train_seed,
    training_verdict,
    value_runaway,
)
from skylane.schemas.joint_config import JointAlgorithm, JointPolicyConfig
from skylane.uav_agent.checkpoints import DEFAULT_CHECKPOINTS
from skylane.uav_agent.ddqn import DdqnPool
from skylane.uav_agent.host import DEFAULT_CHECKPOINT
from skylane.uav_agent.joint import DdqnJoint, EnvelopeJoint, load_joint_policy

TINY = ["--episodes", "2", "--duration-s", "2", "--eval-episodes", "1", "--n-uavs", "4"]


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_train_writes_checkpoint_curve_png_and_budget(method, tmp_path):
    out = tmp_path / method
    res = CliRunner().invoke(app, [method, *TINY, "--out", str(out)])
    assert res.exit_code == 0, res.output
    curve = json.loads((out / "curve.json").read_text())
    assert curve["method"] == method and [r["episode"] for r in curve["episodes"]] == [0, 1]
    row = curve["episodes"][0]
    assert row["seed"] == train_seed(0, 0) and row["transitions"] > 0
    assert row["total_return"] == pytest.approx(
        row["transport_return"] + row["telecom_return"] + row["safety_return"] + row["handover_return"]
    )
    b = curve["budget"]
    assert (b["episodes"], b["duration_s"], b["n_uavs"], b["simulated_s"]) == (2, 2.0, 4, 4.0) and b["wall_s"] > 0
    assert curve["evaluation"]["seeds"] == [heldout_seed(0, 0)]
    assert curve["command"].startswith(f"skylane lab train {method} --episodes 2 --seed 0 --duration-s 2.0")
    assert (out / "curve.png").stat().st_size > 10_000
    ckpt = out / "checkpoint.pt"
    if method == "tele-ddqn":
        pool = DdqnPool.load(ckpt)
        assert pool.meta["record"]["action_space"] == "tele" and pool.cfg.obs_dim == 37
        return
    algorithm = JointAlgorithm.ddqn if method == "ddqn-joint" else JointAlgorithm.envelope
    policy = load_joint_policy(JointPolicyConfig(algorithm=algorithm, checkpoint=str(ckpt)), 4, seed=1)
    assert isinstance(policy, DdqnJoint if method == "ddqn-joint" else EnvelopeJoint)
    rec = (policy.pool.meta if method == "ddqn-joint" else policy.learner.meta)["record"]
    assert rec["action_space"] == "joint" and rec["n_actions"] == 60 and rec["intents"][0] == "hold"


@pytest.mark.slow
def test_plot_draws_fig8_from_several_curves(tmp_path):
    paths = []
    for seed in (0, 1):
        out = tmp_path / f"s{seed}"
        res = CliRunner().invoke(
            app, ["ddqn-joint", *TINY, "--eval-episodes", "0", "--seed", str(seed), "--out", str(out)]
        )
        assert res.exit_code == 0, res.output
        paths.append(str(out / "curve.json"))
    data = tmp_path / "fig8.json"
    res = CliRunner().invoke(app, ["plot", *paths, "--out", str(tmp_path / "fig8.png"), "--data", str(data)])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output.splitlines()[-1])["methods"]["ddqn-joint"]["seeds"] == [0, 1]
    assert (tmp_path / "fig8.png").stat().st_size > 10_000
    runs = json.loads(data.read_text())  # the compact curves redraw the same figure
    assert [r["seed"] for r in runs] == [0, 1] and set(runs[0]["episodes"][0]) == set(COMPACT_FIELDS)
    res = CliRunner().invoke(app, ["plot", str(data), "--out", str(tmp_path / "again.png")])
    assert res.exit_code == 0 and json.loads(res.output.splitlines()[-1])["methods"]["ddqn-joint"]["seeds"] == [0, 1]


def test_fig8_says_when_seeds_ran_different_lengths(tmp_path):
    assert method_label("tele-ddqn", [40, 40, 40], 60.0) == "tele-ddqn: 60 s episodes, 3 seeds × 40 episodes"
    label = method_label("ddqn-joint", [170, 71, 74], 60.0)
    assert "170/71/74" in label and "first 71" in label and "wall budget" in label

    def curve(method, seed, n):
        rows = [{"total_return": float(e), "transport_return": 1.0, "telecom_return": 2.0} for e in range(n)]
        return {
            "method": method,
            "seed": seed,
            "episodes": rows,
            "budget": {"n_uavs": 4, "duration_s": 2.0, "physics": "vectorized"},
        }

    png = plot_curves(
        [curve("ddqn-joint", 0, 30), curve("ddqn-joint", 1, 12), curve("tele-ddqn", 0, 20)], tmp_path / "f.png", 3
    )
    assert png.stat().st_size > 10_000


@pytest.mark.slow
def test_evaluate_flies_checkpoints_greedily_on_held_out_seeds(tmp_path):
    out = tmp_path / "heldout.json"
    ck = str(DEFAULT_CHECKPOINT)
    args = ["evaluate", "tele-ddqn", ck, ck, "--episodes", "1", "--seed", "3", "--duration-s", "2"]
    res = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    r = data["results"][0]
    # the same checkpoint twice: greedy on the same seeds, the same episodes, so a zero paired difference
    (p,) = data["paired"]
    assert p["objective"]["mean"] == 0.0 and p["wins"] == 0 and p["weights"] == [0.0, 1.0, 0.0, 1.0]
    assert r["seeds"] == [heldout_seed(3, 0)] and r["checkpoint"] == str(DEFAULT_CHECKPOINT)
    assert {"mission_completion", "handover_probability", "transport_reward", "telecom_reward"} <= set(r)
    assert [e["seed"] for e in r["episodes"]] == r["seeds"]  # the per-episode rows, for a paired comparison
    res = CliRunner().invoke(app, ["evaluate", "tele-ddqn", str(tmp_path / "none.pt")])
    text = "".join(c for c in res.output if c.isalnum())  # rich wraps the message in a box
    assert res.exit_code == 2 and "nosuchcheckpointfile" in text


def test_objective_weights_are_what_each_shipped_learner_maximised():
    assert objective_weights(DEFAULT_CHECKPOINT) == (0.0, 1.0, 0.0, 1.0)  # R_tele − C_HO
    assert objective_weights(DEFAULT_CHECKPOINTS[JointAlgorithm.ddqn]) == (1.0, 0.01, 0.1, 1.0)
    assert objective_weights(DEFAULT_CHECKPOINTS[JointAlgorithm.envelope]) == (0.5, 0.0, 0.0, 0.5)


def test_paired_comparison_on_hand_built_episodes():
    def res(name, returns):
        eps = [
            {"seed": s, "transport_return": t, "telecom_return": c, "safety_return": 0.0, "handover_return": h,
             "collision_rate": 0.0, "mission_completion": None}
            for s, (t, c, h) in zip((7, 8, 9), returns, strict=True)
        ]  # fmt: skip
        return {"checkpoint": name, "seeds": [7, 8, 9], "episodes": eps}

    base = res("a.pt", [(1.0, 10.0, -1.0), (1.0, 20.0, -2.0), (1.0, 30.0, -3.0)])
    new = res("b.pt", [(5.0, 12.0, -1.0), (0.0, 19.0, -1.0), (1.0, 33.0, -3.0)])
    p = paired_comparison(base, new, (0.0, 1.0, 0.0, 1.0))  # objective R_tele − C_HO: +2, 0, +3
    assert p["objective"]["mean"] == pytest.approx(5 / 3) and p["wins"] == 2 and p["episodes"] == 3
    assert p["transport_return"]["mean"] == pytest.approx(1.0)  # each metric's paired difference too
    assert "mission_completion" not in p  # a metric missing in an episode is left out, not compared
    with pytest.raises(ValueError, match="not paired"):
        paired_comparison(base, {**new, "seeds": [1, 2, 3]}, (0.0, 1.0, 0.0, 1.0))


def test_the_shipped_folder_needs_ship(tmp_path):
    res = CliRunner().invoke(app, ["ddqn-joint", *TINY, "--out", str(DEFAULT_CHECKPOINT.parent / "x")])
    assert res.exit_code != 0 and "use --ship" in res.output


def test_convergence_rule():
    flat = [10.0] * 18 + [10.2, 10.3]
    c = convergence(flat)
    assert c["converged"] and c["window"] == 2 and c["relative_change"] == pytest.approx(0.025)
    rising = list(range(1, 21))
    assert not convergence([float(x) for x in rising])["converged"]  # 19.5 vs 17.5: 11 %
    assert convergence([1.0] * 19)["window"] == 1  # 10 % of 19 episodes rounds down to 1 per window
    assert convergence([1.0] * 5)["reason"].startswith("5 episodes")


def test_a_run_whose_q_values_ran_away_is_not_converged():
    # returns settled on a lower plateau in both late windows: the return rule alone says converged
    returns = [12_500.0] * 20 + [9_000.0] * 20
    healthy = [0.0, 20.0, 40.0] + [60.0 + (i % 5) for i in range(37)]  # Q finds its scale, then stays
    runaway = healthy[:20] + [60.0 * 2 ** (i / 2) for i in range(20)]  # doubling every 2 episodes
    rows = lambda q: [{"total_return": r, "q_mean": x} for r, x in zip(returns, q, strict=True)]  # noqa: E731
    assert convergence(returns)["converged"]
    ok, bad = training_verdict(rows(healthy)), training_verdict(rows(runaway))
    assert ok["converged"] and ok["q_runaway"] is False and 60 <= ok["q_scale"] <= 64
    assert not bad["converged"] and bad["q_runaway"] and "ran away" in bad["reason"]
    # no Q-values (Envelope's curves) or too few episodes: not judged, the return rule decides
    assert value_runaway([None] * 40) == {"q_runaway": None}
    assert value_runaway([1.0] * 5) == {"q_runaway": None}
    assert value_runaway([None, *healthy])["q_runaway"] is False  # before the first gradient step: no Q yet
    assert training_verdict([{"total_return": r} for r in returns])["converged"]
    # a curve written under the return rule alone is re-judged when compacted for a figure's data
    old = {"method": "tele-ddqn", "seed": 2, "convergence": {"converged": True}, "episodes": rows(runaway)}
    assert compact(old)["convergence"]["converged"] is False


def test_training_seeds_are_never_evaluation_or_warmup_seeds():
    xp = pytest.importorskip("skylane.lab.experiments")
    top_eval = xp.episode_seed(xp.WARMUP_SEED_BASE - 1, 0, 0)  # any experiment seed is below the warm-up base
    top_warmup = xp.warmup_seed(1000, xp.SEED_STRIDE - 1)
    assert train_seed(0, 0) > max(top_eval, top_warmup)
    assert heldout_seed(0, 0) not in {train_seed(s, e) for s in range(3) for e in range(0, 50_000, 997)}
    with pytest.raises(ValueError):
        train_seed(0, 50_000)


@pytest.mark.slow
def test_a_wall_budget_stops_training_and_ship_installs_a_finished_run(tmp_path, monkeypatch):
    from skylane.lab import train as tr

    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["ddqn-joint", *TINY, "--episodes", "50", "--max-wall-s", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    curve = json.loads((out / "curve.json").read_text())
    b = curve["budget"]  # the stack's start-up alone takes longer than 1 s: not one episode is flown
    assert b["episodes"] == len(curve["episodes"]) < b["episodes_requested"] == 50 and b["max_wall_s"] == 1.0
    assert "--max-wall-s 1.0" in curve["command"] and curve["evaluation"]["seeds"] == [heldout_seed(0, 0)]
    dest = tmp_path / "data" / "ddqn_joint_default.pt"
    dest.parent.mkdir()
    monkeypatch.setitem(tr.SHIPPED, "ddqn-joint", dest)  # never the real package data in a test
    res = CliRunner().invoke(app, ["ship", str(out)])
    assert res.exit_code == 0, res.output
    rec = json.loads(dest.with_suffix(".json").read_text())
    assert dest.read_bytes() == (out / "checkpoint.pt").read_bytes()
    assert rec["method"] == "ddqn-joint" and rec["budget"] == b and rec["checkpoint"] == dest.name
    (out / "curve.json").write_text(json.dumps({**curve, "partial": True}))
    assert CliRunner().invoke(app, ["ship", str(out)]).exit_code != 0  # an unfinished run is refused
