"""TR 36.777 aerial LoS probability and path loss, against hand-computed values and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skylane.channel.pathloss import fspl_db, los_probability, path_loss_db
from skylane.schemas.channel_config import AerialScenario

UMA, UMI, RMA = AerialScenario.uma_av, AerialScenario.umi_av, AerialScenario.rma_av


def test_uma_av_los_probability_hand_value():
    # h = 50 m, d2D = 300 m: d1 = max(460·log10 50 − 700, 18) = 460·1.698970 − 700 = 81.526 m,
    # p1 = 4300·1.698970 − 3800 = 3505.57 m; P = 81.526/300 + exp(−300/3505.57)·(1 − 81.526/300)
    #    = 0.271754 + 0.917970·0.728246 = 0.940270
    assert float(los_probability(np.array(300.0), np.array(50.0), UMA)) == pytest.approx(0.940270, abs=2e-6)


def test_los_probability_uses_d2d():
    # h = 50 m, d2D = 60 m < d1 = 81.5 m → LoS for sure, although d3D = √(60² + 25²) = 65 m or more
    assert float(los_probability(np.array(60.0), np.array(50.0), UMA)) == 1.0


def test_umi_and_rma_hand_values():
    # UMi-AV, h = 100 m, d2D = 400 m: d1 = max(294.05·2 − 432.94, 18) = 155.16, p1 = 233.98·2 − 0.95 = 467.01
    # P = 155.16/400 + exp(−400/467.01)·(1 − 155.16/400) = 0.3879 + 0.424640·0.6121 = 0.647822
    assert float(los_probability(np.array(400.0), np.array(100.0), UMI)) == pytest.approx(0.647822, abs=2e-6)
    # RMa-AV, h = 20 m, d2D = 2000 m: d1 = max(1350.8·1.30103 − 1602, 18) = 155.431,
    # p1 = max(15021·1.30103 − 16053, 1000) = 3489.77; P = 0.0777157 + exp(−0.573103)·0.9222843 = 0.597675
    assert float(los_probability(np.array(2000.0), np.array(20.0), RMA)) == pytest.approx(0.597675, abs=2e-6)
    assert float(los_probability(np.array(5000.0), np.array(41.0), RMA)) == 1.0


def test_uma_av_los_probability_properties():
    d = np.linspace(1.0, 4000.0, 400)[None, :]
    h = np.linspace(1.5, 300.0, 120)[:, None]
    for sc in (UMA, UMI, RMA):
        p = los_probability(d, h, sc)
        assert np.all((p >= 0.0) & (p <= 1.0)), sc
    p = los_probability(d, np.array([[100.5], [150.0], [300.0]]), UMA)
    assert np.all(p == 1.0), "UMa-AV: P_LoS is exactly 1 above 100 m"


def test_uma_av_path_loss_hand_values():
    # LoS: 28 + 22·log10(500) + 20·log10(2.1) = 28 + 22·2.698970 + 20·0.322219 = 93.8217 dB
    los, nlos = path_loss_db(np.array(480.0), np.array(500.0), np.array(150.0), 2.1, 25.0, UMA)
    assert float(los) == pytest.approx(93.8217, abs=1e-3)
    # NLoS, h = 50: −17.5 + (46 − 7·1.698970)·2.698970 + 20·log10(40π·2.1/3) = −17.5 + 92.0543 + 38.8862 = 113.4405
    _, nlos = path_loss_db(np.array(480.0), np.array(500.0), np.array(50.0), 2.1, 25.0, UMA)
    want = -17.5 + (46 - 7 * math.log10(50)) * math.log10(500) + 20 * math.log10(40 * math.pi * 2.1 / 3)
    assert float(nlos) == pytest.approx(want, abs=1e-9)
    assert float(nlos) == pytest.approx(113.4405, abs=1e-3)


def test_fspl_hand_value():
    # 20·log10(4π·1000·2e9/c) = 20·log10(83 833.8) = 98.4684 dB (≈ 32.45 + 20·log10 2 + 20·log10 1000)
    assert float(fspl_db(np.array(1000.0), 2.0)) == pytest.approx(98.4683, abs=1e-3)


@pytest.mark.parametrize("scenario", [UMA, UMI, RMA])
@pytest.mark.parametrize("h", [1.5, 15.0, 30.0, 80.0, 150.0, 300.0])
def test_path_loss_increases_with_distance(scenario, h):
    d2d = np.linspace(10.0, 3000.0, 600)
    d3d = np.hypot(d2d, h - 25.0)
    los, nlos = path_loss_db(d2d, d3d, np.array(h), 2.1, 25.0, scenario)
    assert np.all(np.diff(los) > 0) and np.all(np.diff(nlos) > 0)
    assert np.all(nlos >= los - 1e-9) or scenario is UMA  # UMa-AV NLoS has no max() with LoS in the TR
