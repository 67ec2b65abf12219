"""Downlink SINR with interference and the HAPS uplink SNR/rate, at concrete positions, computed by hand."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from skylane.channel.links import LinkCalculator
from skylane.schemas.channel_config import ChannelConfig, InterferenceModel

from .channel_reference import array_gain_db, element_gain_dbi, fspl_db, noise_dbm, uma_av_los_pl_db, wrap

TWO_BS = ChannelConfig(n_bs=2, bs_positions_xy_m=[(0.0, 0.0), (400.0, 0.0)])


def _compute(cfg: ChannelConfig, positions: list[tuple[float, float, float]], fading: float = 1.0):
    calc = LinkCalculator(cfg)
    pos = np.asarray(positions, dtype=float)
    m = len(positions)
    return calc.compute(pos, np.full(m, fading), np.zeros((m, cfg.n_bs)), None)


def _rx_dbm(uav, bs, sectors=(30.0, 150.0, 270.0)) -> float:
    """P_T + best-sector element gain + array gain − UMa-AV LoS path loss (h > 100 m: P_LoS = 1)."""
    dx, dy, dz = (u - b for u, b in zip(uav, bs, strict=True))
    d2d = math.hypot(dx, dy)
    d3d = math.hypot(d2d, dz)
    elev = math.degrees(math.atan2(dz, d2d))
    az = math.degrees(math.atan2(dy, dx))
    g_el = max(element_gain_dbi(elev, wrap(az - s)) for s in sectors)
    return 40.0 + g_el + array_gain_db(elev, 8, 0.5, 10.0) - uma_av_los_pl_db(d3d, 2.1)


def test_sinr_with_interference_hand_value():
    uav = (100.0, 50.0, 150.0)
    # BS 0 at (0, 0, 25): d2D = 111.80, d3D = 167.71, elevation 48.19°, azimuth 26.57° → sector 30° (3.43° off)
    #   element 8 − (12·(48.19/65)² + 12·(3.43/65)²) = 1.371 dBi, array −10.362 dB, PL 83.384 dB → −52.376 dBm
    # BS 1 at (400, 0, 25): d2D = 304.14, d3D = 328.82, elevation 22.34°, azimuth 170.54° → sector 150°
    #   element 5.384 dBi, array −10.769 dB, PL 89.818 dB → −55.203 dBm
    # noise −174 + 10·log10(20e6) + 9 = −91.990 dBm
    # SINR_0 = 10^(−5.2376) / (10^(−9.1990) + 10^(−5.5203)) → 2.826 dB; rate 20 MHz·log2(1 + 1.917) = 30.89 Mb/s
    p0, p1 = 10 ** (_rx_dbm(uav, (0.0, 0.0, 25.0)) / 10), 10 ** (_rx_dbm(uav, (400.0, 0.0, 25.0)) / 10)
    n = 10 ** (noise_dbm(20e6, 9.0) / 10)
    want0 = 10 * math.log10(p0 / (n + p1))
    want1 = 10 * math.log10(p1 / (n + p0))
    assert want0 == pytest.approx(2.826, abs=1e-3)
    lk = _compute(TWO_BS, [uav])
    assert lk.sinr_bs_db[0, 0] == pytest.approx(want0, abs=1e-6)
    assert lk.sinr_bs_db[0, 1] == pytest.approx(want1, abs=1e-6)
    assert lk.rate_bs_bps[0, 0] == pytest.approx(20e6 * math.log2(1 + 10 ** (want0 / 10)), rel=1e-9)
    assert lk.rate_bs_bps[0, 0] == pytest.approx(30.888e6, rel=1e-4)
    assert lk.best_sector[0].tolist() == [0, 1]


def test_all_sectors_interference_counts_every_other_sector():
    uav = (100.0, 50.0, 150.0)
    cfg = ChannelConfig(n_bs=2, bs_positions_xy_m=TWO_BS.bs_positions_xy_m, interference=InterferenceModel.all_sectors)
    lk = _compute(cfg, [uav])

    def sector_mw(bs, s):
        return 10 ** (_rx_dbm(uav, bs, sectors=(s,)) / 10)

    bs0, bs1 = (0.0, 0.0, 25.0), (400.0, 0.0, 25.0)
    sig = sector_mw(bs0, 30.0)
    interf = sector_mw(bs0, 150.0) + sector_mw(bs0, 270.0) + sum(sector_mw(bs1, s) for s in (30.0, 150.0, 270.0))
    n = 10 ** (noise_dbm(20e6, 9.0) / 10)
    assert lk.sinr_bs_db[0, 0] == pytest.approx(10 * math.log10(sig / (n + interf)), abs=1e-6)


def test_sinr_decreases_as_interferers_are_added():
    uav = [(260.0, 240.0, 180.0)]
    sites = [(250.0, 250.0), (750.0, 250.0), (250.0, 750.0), (750.0, 750.0), (500.0, 500.0)]
    sinr = []
    for n in range(1, len(sites) + 1):
        lk = _compute(ChannelConfig(n_bs=n, bs_positions_xy_m=sites[:n]), uav)
        sinr.append(lk.sinr_bs_db[0, 0])
    assert all(a > b for a, b in itertools.pairwise(sinr)), sinr


def test_reuse_removes_other_carrier_interference():
    uav = [(100.0, 50.0, 150.0)]
    lk = _compute(ChannelConfig(n_bs=2, bs_positions_xy_m=[(0.0, 0.0), (400.0, 0.0)], bs_reuse_factor=2), uav)
    # alone on its carrier: SNR = −52.376 − (−91.990) = 39.614 dB
    assert lk.sinr_bs_db[0, 0] == pytest.approx(_rx_dbm(uav[0], (0.0, 0.0, 25.0)) - noise_dbm(20e6, 9.0), abs=1e-6)


def test_haps_snr_and_rate_hand_value():
    # UAV (500, 500, 200) under the HAPS (500, 500, 20000): d = 19 800 m;
    # FSPL = 20·log10(4π·19800·2e9/c) = 124.402 dB; one quota slot = 20 MHz / 5 = 4 MHz;
    # SNR = 23 dBm + 10 dBi − 124.402 − (−174 + 10·log10(4e6)) = 23 + 10 − 124.402 + 107.979 = 16.578 dB (|h|² = 1)
    # rate = 4 MHz·log2(1 + 10^1.6578) = 22.154 Mb/s
    cfg = ChannelConfig()
    lk = _compute(cfg, [(500.0, 500.0, 200.0)])
    snr_db = 23.0 + 10.0 - fspl_db(19800.0, 2e9) - noise_dbm(4e6, 0.0)
    assert snr_db == pytest.approx(16.578, abs=1e-3)
    assert lk.d_haps_m[0] == pytest.approx(19800.0)
    assert 10 * math.log10(lk.haps_snr_per_hz[0] / 4e6) == pytest.approx(snr_db, abs=1e-9)
    rate = LinkCalculator(cfg).haps_rates(lk.haps_snr_per_hz, 1 / 5)
    assert rate[0] == pytest.approx(4e6 * math.log2(1 + 10 ** (snr_db / 10)), rel=1e-12)
    assert rate[0] == pytest.approx(22.154e6, rel=1e-4)
    # fading scales the SNR linearly: |h|² = 0.5 → −3.01 dB
    lk_half = _compute(cfg, [(500.0, 500.0, 200.0)], fading=0.5)
    assert 10 * math.log10(lk_half.haps_snr_per_hz[0] / lk.haps_snr_per_hz[0]) == pytest.approx(-3.0103, abs=1e-4)


def test_haps_rate_equal_share():
    cfg = ChannelConfig()
    lk = _compute(cfg, [(500.0, 500.0, 200.0)])
    rate = LinkCalculator(cfg).haps_rates(lk.haps_snr_per_hz, 1.0)
    # alone on the full 20 MHz: SNR = 16.578 − 10·log10(5) = 9.588 dB → 20 MHz·log2(1 + 9.097) = 66.63 Mb/s
    assert rate[0] == pytest.approx(20e6 * math.log2(1 + 10 ** ((16.5777 - 10 * math.log10(5)) / 10)), rel=1e-4)
