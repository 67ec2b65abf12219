"""R_tran's progress factor: 'normalised' (the default, clip(1 − d/L, 0, 1)) and the paper's exp(−d), by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skylane.schemas import RewardConfig
from skylane.sim.rewards import mission_lengths, transport_progress, uav_rewards


def _r_tran(distance_m: list[float], length_m: list[float] | None, cfg: RewardConfig) -> np.ndarray:
    n = len(distance_m)
    zeros = np.zeros(n)
    no = np.zeros(n, dtype=bool)
    # hover-free, level flight: only the progress term is left (effort and tilt are 0)
    out = uav_rewards(
        np.array(distance_m),
        np.zeros((n, 4)),
        np.zeros((n, 3)),
        zeros,
        no,
        no,
        cfg,
        None if length_m is None else np.array(length_m),
    )
    return out[:, 0]


def test_normalised_progress_grows_from_origin_to_target() -> None:
    cfg = RewardConfig()
    assert cfg.transport_progress.value == "normalised"
    # L = 600 m: at the origin 0, a third of the way 1/3, half-way 0.5, at the target 1, behind the origin 0
    got = _r_tran([600.0, 400.0, 300.0, 0.0, 750.0], [600.0] * 5, cfg)
    np.testing.assert_allclose(got, [0.0, 1.0 / 3.0, 0.5, 1.0, 0.0], rtol=0, atol=1e-15)
    # α1 scales it; the other terms subtract as before: α2·‖1e-4·P‖² = 0.1·4·1² = 0.4, α3·‖θ‖² = 0.2·0.01
    cfg2 = RewardConfig(alpha=(2.0, 0.1, 0.2))
    r = uav_rewards(
        np.array([150.0]),
        np.full((1, 4), 1e4),
        np.array([[0.1, 0.0, 0.0]]),
        np.zeros(1),
        np.zeros(1, dtype=bool),
        np.zeros(1, dtype=bool),
        cfg2,
        np.array([600.0]),
    )
    assert r[0, 0] == pytest.approx(2.0 * 0.75 - 0.4 - 0.002, abs=1e-12)


def test_paper_exp_is_the_literal_form_and_vanishes_beyond_a_few_metres() -> None:
    cfg = RewardConfig(transport_progress="paper_exp")
    got = _r_tran([0.0, 1.0, 10.0, 300.0], None, cfg)  # needs no mission length
    np.testing.assert_allclose(got, [1.0, math.exp(-1.0), math.exp(-10.0), math.exp(-300.0)], rtol=1e-15, atol=0)
    assert got[2] < 5e-5  # exp(−10) ≈ 4.5e-5: why the default normalises


def test_normalised_progress_needs_the_mission_length() -> None:
    with pytest.raises(ValueError, match="mission_length_m"):
        transport_progress(np.array([1.0]), None, RewardConfig())


def test_mission_lengths_are_straight_lines_at_least_the_target_radius() -> None:
    o = np.array([[0.0, 0.0, 100.0], [5.0, 5.0, 100.0]])
    t = np.array([[300.0, 400.0, 100.0], [5.0, 6.0, 100.0]])
    np.testing.assert_array_equal(mission_lengths(o, t, 10.0), [500.0, 10.0])
