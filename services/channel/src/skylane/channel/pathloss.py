"""G2A large-scale channel: 3GPP TR 36.777 Annex B (Tables B-1, B-2, B-3) for aerial UEs.

Heights below each scenario's aerial band use the terrestrial TR 38.901 models the TR refers to
(UMa/UMi); RMa-AV below 10 m uses the RMa-AV formulas at h = 10 m (documented simplification).
``d2d_m``, ``d3d_m``: (n_uav, n_bs) distances; ``h_m``: (n_uav, 1) UAV heights (broadcast); log = log10.
Returns float arrays of the broadcast shape. ``fc_ghz`` in GHz.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas.channel_config import AerialScenario

C_MPS = 299_792_458.0

#: Lower height limit of the aerial formulas per scenario (TR 36.777 Table B-1/B-2).
AERIAL_MIN_HEIGHT_M = {AerialScenario.uma_av: 22.5, AerialScenario.umi_av: 22.5, AerialScenario.rma_av: 10.0}


def certain_los(h_min_m: float, scenario: AerialScenario) -> bool:
    """True when every link of UAVs at or above ``h_min_m`` is LoS with probability exactly 1 (Table B-1)."""
    return (scenario is AerialScenario.uma_av and h_min_m > 100.0) or (
        scenario is AerialScenario.rma_av and h_min_m > 40.0
    )


def _los_prob_formula(d2d: np.ndarray, d1: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """1 if d2D ≤ d1, else d1/d2D + exp(−d2D/p1)·(1 − d1/d2D)."""
    ratio = d1 / d2d
    return np.where(d2d <= d1, 1.0, ratio + np.exp(-d2d / p1) * (1.0 - ratio))


def los_probability(d2d_m: np.ndarray, h_m: np.ndarray, scenario: AerialScenario) -> np.ndarray:
    """P_LoS(d2D, h) in [0, 1] (TR 36.777 Table B-1)."""
    h = np.maximum(h_m, 1.5)
    d2d = np.maximum(d2d_m, 1e-3)
    logh = np.log10(h)
    if scenario is AerialScenario.uma_av:
        d1 = np.maximum(460.0 * logh - 700.0, 18.0)
        p1 = np.maximum(4300.0 * logh - 3800.0, 1e-3)
        aerial = np.where(h > 100.0, 1.0, _los_prob_formula(d2d, d1, p1))
        if np.all(h > 22.5):
            return aerial
        # TR 38.901 Table 7.4.2-1, UMa, 1.5 m ≤ h ≤ 22.5 m.
        c_h = np.where(h <= 13.0, 0.0, np.power(np.maximum(h - 13.0, 0.0) / 10.0, 1.5))
        base = _los_prob_formula(d2d, 18.0, 63.0)
        ground = np.where(d2d <= 18.0, 1.0, base * (1.0 + c_h * 1.25 * (d2d / 100.0) ** 3 * np.exp(-d2d / 150.0)))
        return np.where(h <= 22.5, np.minimum(ground, 1.0), aerial)
    if scenario is AerialScenario.umi_av:
        hh = np.minimum(h, 300.0)
        lh = np.log10(hh)
        d1 = np.maximum(294.05 * lh - 432.94, 18.0)
        p1 = 233.98 * lh - 0.95
        aerial = _los_prob_formula(d2d, d1, p1)
        ground = _los_prob_formula(d2d, 18.0, 36.0)  # TR 38.901 UMi street canyon
        return np.where(h <= 22.5, ground, aerial)
    # RMa-AV
    d1 = np.maximum(1350.8 * logh - 1602.0, 18.0)
    p1 = np.maximum(15021.0 * logh - 16053.0, 1000.0)
    aerial = np.where(h > 40.0, 1.0, _los_prob_formula(d2d, d1, p1))
    ground = np.where(d2d <= 10.0, 1.0, np.exp(-(d2d - 10.0) / 1000.0))  # TR 38.901 RMa
    return np.where(h <= 10.0, ground, aerial)


def fspl_db(d3d_m: np.ndarray, fc_ghz: float) -> np.ndarray:
    """Free-space path loss 20·log10(4π·d·f/c) in dB (= 32.45 + 20 log fc[GHz] + 20 log d[m])."""
    return 20.0 * np.log10(4.0 * np.pi * np.asarray(d3d_m) * fc_ghz * 1e9 / C_MPS)


def _breakpoint_los(d2d, d3d, h, fc_ghz, h_bs, a, slope1, slope2, bp_coeff):
    """TR 38.901 UMa/UMi LoS with the breakpoint d'BP = 4·h'BS·h'UT·fc/c (h_E = 1 m)."""
    d_bp = 4.0 * (h_bs - 1.0) * np.maximum(h - 1.0, 0.1) * fc_ghz * 1e9 / C_MPS
    pl1 = a + slope1 * np.log10(d3d) + 20.0 * np.log10(fc_ghz)
    pl2 = a + slope2 * np.log10(d3d) + 20.0 * np.log10(fc_ghz) - bp_coeff * np.log10(d_bp**2 + (h_bs - h) ** 2)
    return np.where(d2d <= d_bp, pl1, pl2)


def path_loss_db(
    d2d_m: np.ndarray,
    d3d_m: np.ndarray,
    h_m: np.ndarray,
    fc_ghz: float,
    h_bs_m: float,
    scenario: AerialScenario,
    los_only: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(PL_LoS, PL_NLoS) in dB (TR 36.777 Table B-2; TR 38.901 Table 7.4.1-1 below the aerial band).

    ``los_only``: skip the NLoS term (returned as None) when every link is known to be LoS.
    """
    h = np.maximum(h_m, 1.5)
    d3d = np.maximum(d3d_m, 1.0)
    logd = np.log10(d3d)
    logh = np.log10(h)
    logf = np.log10(fc_ghz)
    shape = np.broadcast_shapes(d3d.shape, h.shape)
    if scenario is AerialScenario.uma_av:
        los = 28.0 + 22.0 * logd + 20.0 * logf
        if los_only and np.all(h > 22.5):
            return los if los.shape == shape else np.broadcast_to(los, shape), None
        nlos = -17.5 + (46.0 - 7.0 * logh) * logd + 20.0 * np.log10(40.0 * np.pi * fc_ghz / 3.0)
        if np.any(h <= 22.5):
            g_los = _breakpoint_los(d2d_m, d3d, h, fc_ghz, h_bs_m, 28.0, 22.0, 40.0, 9.0)
            g_nlos = np.maximum(g_los, 13.54 + 39.08 * logd + 20.0 * logf - 0.6 * (h - 1.5))
            low = h <= 22.5
            los, nlos = np.where(low, g_los, los), np.where(low, g_nlos, nlos)
        return np.broadcast_to(los, shape), np.broadcast_to(nlos, shape)
    if scenario is AerialScenario.umi_av:
        fs = fspl_db(d3d, fc_ghz)
        los = np.maximum(fs, 30.9 + (22.25 - 0.5 * logh) * logd + 20.0 * logf)
        nlos = np.maximum(los, 32.4 + (43.2 - 7.6 * logh) * logd + 20.0 * logf)
        if np.any(h <= 22.5):
            g_los = _breakpoint_los(d2d_m, d3d, h, fc_ghz, h_bs_m, 32.4, 21.0, 40.0, 9.5)
            g_nlos = np.maximum(g_los, 22.4 + 35.3 * logd + 21.3 * logf - 0.3 * (h - 1.5))
            low = h <= 22.5
            los, nlos = np.where(low, g_los, los), np.where(low, g_nlos, nlos)
        return np.broadcast_to(los, shape), np.broadcast_to(nlos, shape)
    # RMa-AV; below 10 m the formulas are evaluated at 10 m.
    lh = np.log10(np.maximum(h, 10.0))
    ff = 20.0 * np.log10(40.0 * np.pi * fc_ghz / 3.0)
    los = np.maximum(23.9 - 1.8 * lh, 20.0) * logd + ff
    if los_only:
        return np.broadcast_to(los, shape), None
    nlos = np.maximum(los, -12.0 + (35.0 - 5.3 * lh) * logd + ff)
    return np.broadcast_to(los, shape), np.broadcast_to(nlos, shape)


def shadow_sigma_db(h_m: np.ndarray, scenario: AerialScenario) -> tuple[np.ndarray, np.ndarray]:
    """(σ_LoS, σ_NLoS) of log-normal shadow fading in dB (TR 36.777 Table B-2; TR 38.901 below the band)."""
    h = np.maximum(h_m, 1.5)
    if scenario is AerialScenario.uma_av:
        low = h <= 22.5
        return np.where(low, 4.0, 4.64 * np.exp(-0.0066 * h)), np.where(low, 6.0, 6.0)
    if scenario is AerialScenario.umi_av:
        low = h <= 22.5
        return np.where(low, 4.0, np.maximum(5.0 * np.exp(-0.01 * h), 2.0)), np.where(low, 7.82, 8.0)
    low = h <= 10.0
    return np.where(low, 4.0, 4.2 * np.exp(-0.0046 * h)), np.where(low, 8.0, 6.0)
