"""BS antenna: 3GPP element pattern and the vertical ULA, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skylane.channel.antenna import array_gain_db, element_gain_db, wrap_deg

from .channel_reference import array_gain_db as ref_array


def test_element_gain_hand_values():
    # elevation 30°, 20° off boresight: 8 − (12·(30/65)² + 12·(20/65)²) = 8 − (2.5562 + 1.1361) = 4.3077 dBi
    assert element_gain_db(30.0, 20.0) == pytest.approx(4.3077, abs=1e-3)
    # boresight: the peak 8 dBi
    assert element_gain_db(0.0, 0.0) == pytest.approx(8.0)
    # elevation 80°, 100° off: 12·(80/65)² = 18.18, 12·(100/65)² = 28.40, sum capped at 30 → 8 − 30 = −22 dBi
    assert element_gain_db(80.0, 100.0) == pytest.approx(-22.0)
    # 65° below boresight only: 12 dB down (3 dB at half the beamwidth: 12·(32.5/65)² = 3)
    assert element_gain_db(-32.5, 0.0) == pytest.approx(5.0)


def test_element_gain_falls_away_from_boresight():
    az = np.linspace(0, 180, 50)
    g = element_gain_db(0.0, az)
    assert np.all(np.diff(g) <= 1e-12), "eq. (3) as printed grows away from boresight; the standard form must not"


def test_array_gain_hand_values():
    # peak: 10·log10(8) = 9.0309 dB, at the down-tilt angle below the horizon (ζ = −β)
    assert array_gain_db(-10.0, 8, 0.5, 10.0) == pytest.approx(10 * math.log10(8), abs=1e-9)
    # ζ = 30°, β = 10°, N = 8, d = λ/2: ψ/2 = π/2·(0.5 + 0.173648) = 1.058164;
    # sin²(8·1.058164) / (8·sin²(1.058164)) = sin²(8.465313)/(8·0.759436) = 0.670572 / 6.075491 = 0.110373
    # → 10·log10(0.110373) = −9.571 dB
    assert array_gain_db(30.0, 8, 0.5, 10.0) == pytest.approx(-9.571, abs=1e-3)
    for zeta in (-60.0, -25.0, -3.0, 0.0, 14.0, 45.0, 75.0):
        want = max(ref_array(zeta, 8, 0.5, 10.0), 10 * math.log10(8) - 30.0)
        assert array_gain_db(zeta, 8, 0.5, 10.0) == pytest.approx(want, abs=1e-6)


def test_tilt_steers_down_not_up():
    assert array_gain_db(-10.0, 8, 0.5, 10.0) > array_gain_db(10.0, 8, 0.5, 10.0) + 10.0


def test_total_gain_never_above_peak_plus_array_gain():
    elev = np.linspace(-90, 90, 361)[:, None]
    az = np.linspace(-180, 180, 361)[None, :]
    for n in (1, 4, 8, 16):
        total = element_gain_db(elev, az) + array_gain_db(elev, n, 0.5, 6.0)
        assert total.max() <= 8.0 + 10 * math.log10(n) + 1e-9
        assert np.isfinite(total).all()


def test_wrap():
    assert wrap_deg(190.0) == pytest.approx(-170.0)
    assert wrap_deg(-180.0) == pytest.approx(-180.0)
