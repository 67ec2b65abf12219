"""`skylane lab train ddqn` end to end on a tiny budget: real episodes in-process, a checkpoint that loads."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from skylane.lab.train import app
from skylane.uav_agent.ddqn import DdqnPool


@pytest.mark.slow
def test_train_ddqn_writes_checkpoint_curve_and_evaluation(tmp_path):
    out, curve = tmp_path / "c.pt", tmp_path / "curve.png"
    res = CliRunner().invoke(
        app,
        [
            "--episodes",
            "2",
            "--duration-s",
            "2",
            "--eval-seeds",
            "1",
            "--out",
            str(out),
            "--curve",
            str(curve),
            "--runs-dir",
            str(tmp_path / "runs"),
            "--eps-decay-steps",
            "100",
        ],
    )
    assert res.exit_code == 0, res.output
    data = json.loads(curve.with_suffix(".json").read_text())
    assert [r["episode"] for r in data["episodes"]] == [0, 1]
    assert data["episodes"][0]["transitions"] == 390  # 10 UAVs × (40 ticks − 1): the last one is truncated
    assert data["episodes"][1]["epsilon"] == pytest.approx(0.05)
    assert set(data["evaluation"]) == {"ddqn", "greedy", "stay"}
    assert curve.stat().st_size > 10_000
    pool = DdqnPool.load(out)
    assert pool.meta["episodes"] == 2 and pool.cfg.obs_dim == 37
