"""Everything of the channel that numba compiles: each formula once, as a scalar function, the ufuncs of the
array API built from them, and the per-tick link kernel that composes them.

One module on purpose: numba's on-disk cache (``cache=True``) is invalidated only by changes to the file
that defines the cached function, not to the functions it calls from other files (a documented
limitation), so a kernel here calling formulas elsewhere could keep running an edited formula's old code.

- TR 36.777 Annex B / TR 38.901 large-scale loss: ``los_probability_scalar``, ``path_loss_los_scalar``,
  ``path_loss_nlos_scalar``, ``shadow_sigma_*_scalar``, ``fspl_db_scalar`` (described in :mod:`.pathloss`).
- TR 38.901 Table 7.3-1 element and the vertical ULA: ``*_attenuation_scalar``,
  ``element_gain_from_attenuation``, ``array_gain_*`` (described in :mod:`.antenna`).
- :func:`links_kernel`: every UAV × BS × sector link of one tick (called by :class:`.links.LinkCalculator`).

``code`` arguments are the scenario's :data:`SCENARIO_CODE`. The ``_*_u`` ufuncs are what the array API of
:mod:`.pathloss` and :mod:`.antenna` calls; they broadcast like any numpy ufunc.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from numba import njit, vectorize

from skylane.schemas.channel_config import AerialScenario
from skylane.schemas.nodes import HAPS, NO_NODE, NO_SECTOR

C_MPS = 299_792_458.0

UMA, UMI, RMA = 0, 1, 2
#: The scenario as the integer the compiled functions take.
SCENARIO_CODE = {AerialScenario.uma_av: UMA, AerialScenario.umi_av: UMI, AerialScenario.rma_av: RMA}

_F8 = "float64(float64, float64)"
_PL_SIG = "float64(float64, float64, float64, float64, float64, int64)"


def lazy_ufunc(signature: str) -> Callable[[Callable], Callable]:
    """Decorator: ``fn`` as a numba ufunc of ``signature``, compiled (or loaded from numba's cache) at first call.

    Eager ``@vectorize`` would load every ufunc from the cache at each import of the channel (tens of ms
    each); only tests, surveys and benches call the array API, the per-tick kernels call the scalar functions.
    """

    def decorate(fn: Callable) -> Callable:
        build = functools.cache(lambda: vectorize([signature], cache=True)(fn))

        @functools.wraps(fn)
        def call(*args):
            return build()(*args)

        return call

    return decorate


# --- large-scale loss (TR 36.777 Annex B; TR 38.901 below the aerial band) ---


@njit(cache=True)
def _los_prob_formula(d2d: float, d1: float, p1: float) -> float:
    """1 if d2D ≤ d1, else d1/d2D + exp(−d2D/p1)·(1 − d1/d2D)."""
    if d2d <= d1:
        return 1.0
    ratio = d1 / d2d
    return ratio + math.exp(-d2d / p1) * (1.0 - ratio)


@njit(cache=True)
def los_probability_scalar(d2d_m: float, h_m: float, code: int) -> float:
    """P_LoS(d2D, h) in [0, 1] (TR 36.777 Table B-1; TR 38.901 Table 7.4.2-1 below the aerial band)."""
    h = max(h_m, 1.5)
    d2d = max(d2d_m, 1e-3)
    if code == UMA:
        if h <= 22.5:  # TR 38.901 UMa, 1.5 m ≤ h ≤ 22.5 m
            if d2d <= 18.0:
                return 1.0
            c_h = 0.0 if h <= 13.0 else ((h - 13.0) / 10.0) ** 1.5
            base = _los_prob_formula(d2d, 18.0, 63.0)
            return min(base * (1.0 + c_h * 1.25 * (d2d / 100.0) ** 3 * math.exp(-d2d / 150.0)), 1.0)
        if h > 100.0:
            return 1.0
        logh = math.log10(h)
        return _los_prob_formula(d2d, max(460.0 * logh - 700.0, 18.0), max(4300.0 * logh - 3800.0, 1e-3))
    if code == UMI:
        if h <= 22.5:
            return _los_prob_formula(d2d, 18.0, 36.0)  # TR 38.901 UMi street canyon
        lh = math.log10(min(h, 300.0))
        return _los_prob_formula(d2d, max(294.05 * lh - 432.94, 18.0), 233.98 * lh - 0.95)
    # RMa-AV
    if h <= 10.0:
        return 1.0 if d2d <= 10.0 else math.exp(-(d2d - 10.0) / 1000.0)  # TR 38.901 RMa
    if h > 40.0:
        return 1.0
    logh = math.log10(h)
    return _los_prob_formula(d2d, max(1350.8 * logh - 1602.0, 18.0), max(15021.0 * logh - 16053.0, 1000.0))


@njit(cache=True)
def fspl_db_scalar(d3d_m: float, fc_ghz: float) -> float:
    """Free-space path loss 20·log10(4π·d·f/c) in dB (= 32.45 + 20 log fc[GHz] + 20 log d[m])."""
    return 20.0 * math.log10(4.0 * math.pi * d3d_m * fc_ghz * 1e9 / C_MPS)


@njit(cache=True)
def _breakpoint_los(d2d, logd, h, fc_ghz, h_bs, a, slope1, slope2, bp_coeff):
    """TR 38.901 UMa/UMi LoS with the breakpoint d'BP = 4·h'BS·h'UT·fc/c (h_E = 1 m)."""
    d_bp = 4.0 * (h_bs - 1.0) * max(h - 1.0, 0.1) * fc_ghz * 1e9 / C_MPS
    if d2d <= d_bp:
        return a + slope1 * logd + 20.0 * math.log10(fc_ghz)
    return a + slope2 * logd + 20.0 * math.log10(fc_ghz) - bp_coeff * math.log10(d_bp**2 + (h_bs - h) ** 2)


@njit(cache=True)
def path_loss_los_scalar(d2d_m: float, d3d_m: float, h_m: float, fc_ghz: float, h_bs_m: float, code: int) -> float:
    """PL_LoS in dB (TR 36.777 Table B-2; TR 38.901 Table 7.4.1-1 below the aerial band)."""
    h = max(h_m, 1.5)
    logd = math.log10(max(d3d_m, 1.0))
    logf = math.log10(fc_ghz)
    if code == UMA:
        if h <= 22.5:
            return _breakpoint_los(d2d_m, logd, h, fc_ghz, h_bs_m, 28.0, 22.0, 40.0, 9.0)
        return 28.0 + 22.0 * logd + 20.0 * logf
    if code == UMI:
        if h <= 22.5:
            return _breakpoint_los(d2d_m, logd, h, fc_ghz, h_bs_m, 32.4, 21.0, 40.0, 9.5)
        fs = fspl_db_scalar(max(d3d_m, 1.0), fc_ghz)
        return max(fs, 30.9 + (22.25 - 0.5 * math.log10(h)) * logd + 20.0 * logf)
    # RMa-AV; below 10 m the formulas are evaluated at 10 m.
    lh = math.log10(max(h, 10.0))
    return max(23.9 - 1.8 * lh, 20.0) * logd + 20.0 * math.log10(40.0 * math.pi * fc_ghz / 3.0)


@njit(cache=True)
def path_loss_nlos_scalar(pl_los_db: float, d3d_m: float, h_m: float, fc_ghz: float, code: int) -> float:
    """PL_NLoS in dB, given this link's PL_LoS (the UMi, RMa and terrestrial forms are max(LoS, ·))."""
    h = max(h_m, 1.5)
    logd = math.log10(max(d3d_m, 1.0))
    logf = math.log10(fc_ghz)
    if code == UMA:
        if h <= 22.5:
            return max(pl_los_db, 13.54 + 39.08 * logd + 20.0 * logf - 0.6 * (h - 1.5))
        # No max() with LoS here: the TR's UMa-AV NLoS has none.
        return -17.5 + (46.0 - 7.0 * math.log10(h)) * logd + 20.0 * math.log10(40.0 * math.pi * fc_ghz / 3.0)
    if code == UMI:
        if h <= 22.5:
            return max(pl_los_db, 22.4 + 35.3 * logd + 21.3 * logf - 0.3 * (h - 1.5))
        return max(pl_los_db, 32.4 + (43.2 - 7.6 * math.log10(h)) * logd + 20.0 * logf)
    lh = math.log10(max(h, 10.0))
    return max(pl_los_db, -12.0 + (35.0 - 5.3 * lh) * logd + 20.0 * math.log10(40.0 * math.pi * fc_ghz / 3.0))


@njit(cache=True)
def shadow_sigma_los_scalar(h_m: float, code: int) -> float:
    """σ_LoS of log-normal shadow fading in dB (TR 36.777 Table B-2; TR 38.901 below the band)."""
    h = max(h_m, 1.5)
    if code == UMA:
        return 4.0 if h <= 22.5 else 4.64 * math.exp(-0.0066 * h)
    if code == UMI:
        return 4.0 if h <= 22.5 else max(5.0 * math.exp(-0.01 * h), 2.0)
    return 4.0 if h <= 10.0 else 4.2 * math.exp(-0.0046 * h)


@njit(cache=True)
def shadow_sigma_nlos_scalar(h_m: float, code: int) -> float:
    """σ_NLoS of log-normal shadow fading in dB."""
    h = max(h_m, 1.5)
    if code == UMA:
        return 6.0
    if code == UMI:
        return 7.82 if h <= 22.5 else 8.0
    return 8.0 if h <= 10.0 else 6.0


# --- BS antenna (TR 38.901 Table 7.3-1) and the vertical ULA ---


@njit(cache=True)
def wrap_deg_scalar(angle_deg: float) -> float:
    """Angle wrapped to [−180°, 180°) (floored modulo, as Python and numpy define %)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


@njit(cache=True)
def horizontal_attenuation_scalar(azimuth_off_deg: float, beamwidth_deg: float, cap_db: float) -> float:
    """min{12·(φ''/φ_3dB)², A_m} ≥ 0 (the negated A_H of TR 38.901); φ'' relative to the sector boresight."""
    return min(12.0 * (azimuth_off_deg / beamwidth_deg) ** 2, cap_db)


@njit(cache=True)
def vertical_attenuation_scalar(elevation_deg: float, beamwidth_deg: float, sla_db: float) -> float:
    """min{12·((θ'' − 90°)/θ_3dB)², SLA_V} ≥ 0 (the negated A_V), element boresight at the horizon."""
    return min(12.0 * (elevation_deg / beamwidth_deg) ** 2, sla_db)


@njit(cache=True)
def element_gain_from_attenuation(v_att_db: float, h_att_db: float, peak_dbi: float, cap_db: float) -> float:
    """G_E,max − min{−(A_V + A_H), A_m} in dBi: the standard form (the paper's eq. 3 has the sign wrong)."""
    return peak_dbi - min(v_att_db + h_att_db, cap_db)


@njit(cache=True)
def array_gain_scalar(sin_elevation: float, n_elements: int, spacing_wavelengths: float, sin_tilt: float) -> float:
    """sin²(Nψ/2) / (N·sin²(ψ/2)), ψ = 2π(d_V/λ)(sin ζ + sin β): the ULA's linear power gain, N at ζ = −β."""
    half_psi = math.pi * spacing_wavelengths * (sin_elevation + sin_tilt)
    s = math.sin(half_psi)
    den = n_elements * (s * s)
    if den <= 1e-12:  # at ψ → 0 (and the grating lobes) the ratio tends to N; the guard avoids 0/0 there
        return float(n_elements)
    num = math.sin(n_elements * half_psi)
    return (num * num) / den


@njit(cache=True)
def array_gain_db_scalar(
    sin_elevation: float, n_elements: int, spacing_wavelengths: float, sin_tilt: float, floor: float
) -> float:
    """:func:`array_gain_scalar` in dB, floored at ``floor`` (linear) so that exact nulls stay finite."""
    return 10.0 * math.log10(max(array_gain_scalar(sin_elevation, n_elements, spacing_wavelengths, sin_tilt), floor))


# --- the array API's ufuncs ---


@lazy_ufunc("float64(float64, float64, int64)")
def _los_probability_u(d2d, h, code):
    return los_probability_scalar(d2d, h, code)


@lazy_ufunc(_F8)
def _fspl_u(d, fc):
    return fspl_db_scalar(d, fc)


@lazy_ufunc(_PL_SIG)
def _pl_los_u(d2d, d3d, h, fc, h_bs, code):
    return path_loss_los_scalar(d2d, d3d, h, fc, h_bs, code)


@lazy_ufunc(_PL_SIG)
def _pl_nlos_u(d2d, d3d, h, fc, h_bs, code):
    return path_loss_nlos_scalar(path_loss_los_scalar(d2d, d3d, h, fc, h_bs, code), d3d, h, fc, code)


@lazy_ufunc("float64(float64, int64)")
def _sigma_los_u(h, code):
    return shadow_sigma_los_scalar(h, code)


@lazy_ufunc("float64(float64, int64)")
def _sigma_nlos_u(h, code):
    return shadow_sigma_nlos_scalar(h, code)


@lazy_ufunc("float64(float64)")
def _wrap_u(angle_deg):
    return wrap_deg_scalar(angle_deg)


@lazy_ufunc("float64(float64, float64, float64)")
def _h_att_u(azimuth_off_deg, beamwidth_deg, cap_db):
    return horizontal_attenuation_scalar(azimuth_off_deg, beamwidth_deg, cap_db)


@lazy_ufunc("float64(float64, float64, float64)")
def _v_att_u(elevation_deg, beamwidth_deg, sla_db):
    return vertical_attenuation_scalar(elevation_deg, beamwidth_deg, sla_db)


@lazy_ufunc("float64(float64, float64, float64, float64, float64, float64)")
def _element_gain_u(elevation_deg, azimuth_off_deg, peak_dbi, beamwidth_deg, cap_db, sla_db):
    return element_gain_from_attenuation(
        vertical_attenuation_scalar(elevation_deg, beamwidth_deg, sla_db),
        horizontal_attenuation_scalar(azimuth_off_deg, beamwidth_deg, cap_db),
        peak_dbi,
        cap_db,
    )


@lazy_ufunc("float64(float64, int64, float64, float64, float64)")
def _array_gain_u(sin_elevation, n_elements, spacing_wavelengths, sin_tilt, floor):
    return array_gain_db_scalar(sin_elevation, n_elements, spacing_wavelengths, sin_tilt, floor)


# --- the per-tick kernel ---


@njit(cache=True)
def link_geometry_scalar(ux: float, uy: float, uz: float, bx: float, by: float, bz: float):
    """(d2D, d3D, Δz, elevation°, azimuth°) of one UAV↔BS link: Δz is the UAV's height above the BS antenna,
    the elevation that of the UAV seen from the BS (positive upward), the azimuth from +x in (−180°, 180°]."""
    dx = ux - bx
    dy = uy - by
    dz = uz - bz
    d2d = math.hypot(dx, dy)
    return d2d, math.hypot(d2d, dz), dz, math.degrees(math.atan2(dz, d2d)), math.degrees(math.atan2(dy, dx))


#: Indices into :func:`links_kernel`'s packed float parameters (one array: each argument costs dispatch time).
(
    P_TX,
    P_PEAK,
    P_BW,
    P_CAP,
    P_SLA,
    P_FC,
    P_HBS,
    P_SPACING,
    P_SIN_TILT,
    P_FLOOR,
    P_NOISE,
    P_BS_BW,
    P_HAPS_CONST,
    P_HAPS_FC,
) = range(14)
N_LINK_PARAMS = 14


@njit(cache=True)
def links_kernel(pos, bs, sector_az, color, haps, fading, los_u, shadow_z, par, flags, links_f, best, los_out, haps_f):
    """pos (M, 3), bs (B, 3), sector_az (S,), color (B,) carrier of each BS, haps (3,), fading (M,),
    los_u (M, B), shadow_z (M, B) (read only when shadowing is on), par: packed floats (see the P_TX… indices),
    flags: scenario code, N elements, LoS drawn (1) or averaged (0), per-BS (1) or all-sector (0)
    interference, shadowing on (1).

    Writes the outputs given (an array a kernel returns costs more to hand back than to allocate here):
    links_f (4, M, B) float: d3D, linear SINR, SINR dB, rate; best (M, B) int64 sector; los_out (M, B) bool;
    haps_f (2, M) float: HAPS distance, HAPS SNR per Hz."""
    m_n, b_n, s_n = pos.shape[0], bs.shape[0], sector_az.shape[0]
    code, n_el, draw, per_bs, shadow = flags[0], flags[1], flags[2] == 1, flags[3] == 1, flags[4] == 1
    tx, peak, bw, cap, sla = par[P_TX], par[P_PEAK], par[P_BW], par[P_CAP], par[P_SLA]
    d3d_out, sinr, sinr_db, rate = links_f[0], links_f[1], links_f[2], links_f[3]
    d_h, snr_hz = haps_f[0], haps_f[1]
    p_mw = np.empty(b_n)  # serving-sector power of each BS at this UAV
    p_tot = np.empty(b_n)  # all sectors of each BS together (all-sector interference)
    for m in range(m_n):
        ux, uy, h = pos[m, 0], pos[m, 1], pos[m, 2]
        for b in range(b_n):
            d2d, d3d, dz, elev, az = link_geometry_scalar(ux, uy, h, bs[b, 0], bs[b, 1], bs[b, 2])
            d3d_out[m, b] = d3d
            v_att = vertical_attenuation_scalar(elev, bw, sla)
            arr_db = array_gain_db_scalar(dz / d3d, n_el, par[P_SPACING], par[P_SIN_TILT], par[P_FLOOR])
            p = los_probability_scalar(d2d, h, code)
            pl_los = path_loss_los_scalar(d2d, d3d, h, par[P_FC], par[P_HBS], code)
            if p >= 1.0:  # certain LoS (UMa-AV above 100 m: the whole corridor): no NLoS term needed
                los = True
                pl = pl_los
                weight = 1.0
            else:
                pl_nlos = path_loss_nlos_scalar(pl_los, d3d, h, par[P_FC], code)
                if draw:
                    los = los_u[m, b] < p
                    weight = 1.0 if los else 0.0
                    pl = pl_los if los else pl_nlos
                else:
                    los = p >= 0.5
                    weight = p
                    pl = p * pl_los + (1.0 - p) * pl_nlos
            if shadow:
                s_los = shadow_sigma_los_scalar(h, code)
                sigma = s_los if weight == 1.0 else weight * s_los + (1.0 - weight) * shadow_sigma_nlos_scalar(h, code)
                pl = pl + sigma * shadow_z[m, b]
            los_out[m, b] = los
            common_db = tx + arr_db - pl  # the sector-independent part
            # The best sector is the one closest in azimuth (the total attenuation is monotone in |φ|).
            best_s = 0
            best_off = 1e300
            tot = 0.0
            for s in range(s_n):
                off = abs(wrap_deg_scalar(az - sector_az[s]))
                if off < best_off:
                    best_off = off
                    best_s = s
                if not per_bs:
                    gain = element_gain_from_attenuation(v_att, horizontal_attenuation_scalar(off, bw, cap), peak, cap)
                    tot += 10.0 ** ((common_db + gain) / 10.0)
            best[m, b] = best_s
            gain = element_gain_from_attenuation(v_att, horizontal_attenuation_scalar(best_off, bw, cap), peak, cap)
            p_mw[b] = 10.0 ** ((common_db + gain) / 10.0)
            p_tot[b] = tot
        for b in range(b_n):
            # Co-channel BSs other than b: their serving sector (per BS, eq. 7) or all their sectors; with
            # all sectors, b's own other sectors too.
            interf = 0.0 if per_bs else max(p_tot[b] - p_mw[b], 0.0)
            for b2 in range(b_n):
                if b2 != b and color[b2] == color[b]:
                    interf += p_mw[b2] if per_bs else p_tot[b2]
            x = p_mw[b] / (par[P_NOISE] + interf)
            sinr[m, b] = x
            sinr_db[m, b] = 10.0 * math.log10(x)
            rate[m, b] = par[P_BS_BW] * math.log2(1.0 + x)
        hx, hy, hz = ux - haps[0], uy - haps[1], h - haps[2]
        d = math.sqrt(hx * hx + hy * hy + hz * hz)
        d_h[m] = d
        snr_hz[m] = 10.0 ** ((par[P_HAPS_CONST] - fspl_db_scalar(d, par[P_HAPS_FC])) / 10.0) * fading[m]


@njit(inline="always")
def _haps_rate(snr_per_hz: float, bw_hz: float) -> float:
    """Eq. (10) for one UAV on bandwidth ``bw_hz`` (``haps_link.haps_rate_bps``'s formula, the same operations):
    the one copy the finalize and tele-grant kernels share."""
    return bw_hz * math.log2(1.0 + snr_per_hz / bw_hz)


@lazy_ufunc(_F8)
def haps_rate_u(snr_per_hz: float, bw_hz: float) -> float:
    """Eq. (10) elementwise (:func:`_haps_rate`): the array form ``haps_link.haps_rate_bps`` calls."""
    return _haps_rate(snr_per_hz, bw_hz)


@njit(cache=True)
def finalize_kernel(
    srv, prev, active, ho_base, rate_bs, sinr_bs_db, d3d, best_sector, haps_snr, d_haps, par, loads, out_f, out_i, out_b
):
    """The per-UAV state of a tick from its associations (``model.ChannelModel._finalize``): UAVs per node,
    link rate, WR (eq. 11), HO, serving SINR / distance / sector, the HAPS SNR each UAV would see, ℓ and the
    over-quota count.

    par: (quota Q_c, B_HAPS in Hz, γ, HAPS WR divided by the share (1/0), HAPS split quota_slots (1) or
    equal_share (0)). Library node indices: 0..B−1 BS, B the HAPS, −1 none. NaN where a UAV has no serving link.

    Writes the outputs given: loads (B+1,) int64; out_f (5, M) float: rate, WR, SINR dB, distance, HAPS SINR dB;
    out_i (3, M) int64: handover count, sector, serving node code (:mod:`skylane.schemas.nodes`); out_b (2, M)
    bool: handover, outage. Returns (ℓ, over quota).
    """
    m_n, b_n = rate_bs.shape
    haps = b_n
    quota, bw_haps, gamma, weighted_share, quota_slots = par[0], par[1], par[2], par[3] == 1.0, par[4] == 1.0
    loads[:] = 0
    for m in range(m_n):
        if srv[m] >= 0:
            loads[srv[m]] += 1
    n_h = loads[haps]
    # the HAPS bandwidth fraction b of a user now, and of a UAV that would join as the next user
    frac_now = 1.0 / quota if quota_slots else 1.0 / max(n_h, 1)
    frac_join = 1.0 / quota if quota_slots else 1.0 / (n_h + 1)
    bw_h = frac_now * bw_haps
    rate, wr, sinr_db, dist, haps_sinr_db = out_f[0], out_f[1], out_f[2], out_f[3], out_f[4]
    ho_count, sector, code = out_i[0], out_i[1], out_i[2]
    ho, outage = out_b[0], out_b[1]
    haps_load = 0.0
    for m in range(m_n):
        s = srv[m]
        on_h = s == haps
        code[m] = HAPS if on_h else s
        haps_sinr_db[m] = 10.0 * math.log10(haps_snr[m] / ((frac_now if on_h else frac_join) * bw_haps))
        outage[m] = active[m] and s < 0
        sector[m] = NO_SECTOR
        if s < 0:
            rate[m] = 0.0
            wr[m] = 0.0
            sinr_db[m] = np.nan
            dist[m] = np.nan
            ho[m] = False
            ho_count[m] = ho_base[m]
            continue
        if on_h:
            r = _haps_rate(haps_snr[m], bw_h)
            sinr_db[m] = 10.0 * math.log10(haps_snr[m] / bw_h)
            dist[m] = d_haps[m]
            haps_load += r
        else:
            r = rate_bs[m, s]
            sinr_db[m] = sinr_bs_db[m, s]
            dist[m] = d3d[m, s]
            sector[m] = best_sector[m, s]
        h = prev[m] >= 0 and s != prev[m]
        # eq. (11) with n_c ≥ 1 the UAV's own node's load; the HAPS sub-band rate is already a per-user share
        share = 1.0 if (on_h and not weighted_share) else float(max(min(quota, loads[s]), 1))
        rate[m] = r
        wr[m] = r / share * (1.0 - gamma * h)
        ho[m] = h
        ho_count[m] = ho_base[m] + h
    over = 0
    for c in range(b_n + 1):
        over += max(loads[c] - int(quota), 0)
    return haps_load, over


# --- associations: quota grants and the tele actions of a tick ---

#: Denial reasons as the kernels report them (``model.DENIAL_REASONS`` maps them to :class:`DenialReason`).
DENY_QUOTA, DENY_OFFLOADED, DENY_CAPACITY = 0, 1, 2


@njit(cache=True)
def grant_by_quota_kernel(targets, priority, free_slots):
    """Which of K requests are granted: per target node, the ``free_slots[c]`` highest-priority ones; equal
    priorities in request order. targets (K,) node indices, priority (K,) float, free_slots (C,) ≥ 0."""
    k_n = targets.size
    granted = np.zeros(k_n, dtype=np.bool_)
    # by target, then by priority (highest first), ties in request order: two stable sorts, minor key first
    order = np.argsort(-priority, kind="mergesort")
    order = order[np.argsort(targets[order], kind="mergesort")]
    taken = np.zeros(free_slots.size, dtype=np.int64)
    for i in order:
        t = targets[i]
        granted[i] = taken[t] < free_slots[t]
        taken[t] += 1
    return granted


@njit(cache=True)
def greedy_kernel(serving, active, rate_bs, rate_haps, quota, factor):
    """The greedy association of one tick (the w/o-meta-controller ablation), in place on ``serving`` (M,)
    node slots (the HAPS is B, NO_NODE none): every active UAV asks for the node with the best rate among
    those with room (its own counts as having room), and moves if that beats its current rate by ``factor``
    (1 + margin); the requests are granted per node by rate (:func:`grant_by_quota_kernel`), against the
    loads before anyone moves. rate_bs (M, B) full-carrier BS rates, rate_haps (M,) each UAV's HAPS rate.
    The best node is ``np.argmax``'s: the first of equal rates, the first NaN if any."""
    m_n, b_n = rate_bs.shape
    loads = np.zeros(b_n + 1, dtype=np.int64)
    for m in range(m_n):
        if serving[m] >= 0:
            loads[serving[m]] += 1
    cand = np.empty(m_n, dtype=np.int64)
    best = np.empty(m_n, dtype=np.int64)
    best_rate = np.empty(m_n, dtype=np.float64)
    n_cand = 0
    for m in range(m_n):
        s = serving[m]
        arg = 0
        top = 0.0
        for c in range(b_n + 1):
            r = rate_bs[m, c] if c < b_n else rate_haps[m]
            v = r if (loads[c] < quota or c == s) else -np.inf
            if c == 0:
                top = v
            elif v > top:
                top, arg = v, c
            if v != v:  # NaN: argmax's answer, whatever follows
                top, arg = v, c
                break
        if not active[m] or arg == s:
            continue
        cur = 0.0
        if s >= 0:
            cur = rate_bs[m, s] if s < b_n else rate_haps[m]
        if top > cur * factor:
            cand[n_cand], best[n_cand], best_rate[n_cand] = m, arg, top
            n_cand += 1
    if n_cand:
        free = np.maximum(quota - loads, 0)
        ok = grant_by_quota_kernel(best[:n_cand], best_rate[:n_cand], free)
        for i in range(n_cand):
            if ok[i]:
                serving[cand[i]] = best[i]


@njit(cache=True)
def tele_requests_kernel(kind, target, serving, active, offloaded, haps, req):
    """Writes ``req`` (M,) int64: the node each UAV's tele action asks to move to (−1: none: Stay, inactive, or
    already there).

    kind (M,): 0 stay, 1 handover to ``target``, 2 request HAPS (node ``haps`` = B). Returns (number of
    movers, number of movers not gated by their offload mark — the requests that draw a priority —, the first
    UAV whose handover names no BS or −1)."""
    m_n = kind.size
    req[:] = -1
    bad = -1
    n_move = 0
    n_cand = 0
    for m in range(m_n):
        kd = kind[m]
        if kd == 1 and (target[m] < 0 or target[m] >= haps):
            if bad < 0:
                bad = m
            continue
        if kd == 0 or not active[m]:
            continue
        r = target[m] if kd == 1 else (haps if kd == 2 else serving[m])
        if r == serving[m]:
            continue
        req[m] = r
        n_move += 1
        if not (r == haps and offloaded[m]):
            n_cand += 1
    return n_move, n_cand, bad


@njit(cache=True)
def tele_grant_kernel(req, serving, offloaded, priority, haps_snr, haps, par):
    """Apply the tick's tele requests ``req`` (from :func:`tele_requests_kernel`) to ``serving`` in place.

    A HAPS request of an offloaded UAV is denied (offloaded); the others are granted per node while it had a
    free slot at the start of the tick, by ``priority`` (one per such request, in UAV order); with admission
    control, granted HAPS joiners in request order while ℓ plus their rates stays ≤ C_max (capacity).
    ``haps``: the HAPS's node index (B); par: (Q_c, admission 1/0, HAPS split quota_slots 1 / equal_share 0,
    B_HAPS in Hz, C_max in b/s). ℓ is summed in UAV order (numpy's sum, the reference's, is too below 8 terms).
    Returns the denials (UAV, requested node, DENY_* reason), gated ones first, each group in UAV order."""
    m_n = req.size
    quota, admission, quota_slots, bw_haps, capacity = int(par[0]), par[1] == 1.0, par[2] == 1.0, par[3], par[4]
    loads = np.zeros(haps + 1, dtype=np.int64)
    for m in range(m_n):
        if serving[m] >= 0:
            loads[serving[m]] += 1
    free = np.maximum(quota - loads, 0)
    den_uav = np.empty(m_n, dtype=np.int64)
    den_node = np.empty(m_n, dtype=np.int64)
    den_reason = np.empty(m_n, dtype=np.int64)
    n_den = 0
    cand = np.empty(m_n, dtype=np.int64)
    tgt = np.empty(m_n, dtype=np.int64)
    n_c = 0
    for m in range(m_n):
        r = req[m]
        if r < 0:
            continue
        if r == haps and offloaded[m]:
            den_uav[n_den], den_node[n_den], den_reason[n_den] = m, haps, DENY_OFFLOADED
            n_den += 1
            continue
        cand[n_c] = m
        tgt[n_c] = r
        n_c += 1
    cand, tgt = cand[:n_c], tgt[:n_c]
    ok = grant_by_quota_kernel(tgt, priority, free)
    capped = np.zeros(n_c, dtype=np.bool_)
    if admission:
        n_join = 0
        for j in range(n_c):
            n_join += ok[j] and tgt[j] == haps
        if n_join:
            frac = 1.0 / quota if quota_slots else 1.0 / max(loads[haps] + n_join, 1)
            bw = frac * bw_haps
            base = 0.0  # ℓ of the present HAPS users at the bandwidth they share after the joiners
            for m in range(m_n):
                if serving[m] == haps:
                    base += _haps_rate(haps_snr[m], bw)
            cum = 0.0
            for j in range(n_c):
                if ok[j] and tgt[j] == haps:
                    cum += _haps_rate(haps_snr[cand[j]], bw)
                    if base + cum > capacity:
                        ok[j] = False
                        capped[j] = True
    for j in range(n_c):
        if not ok[j]:
            den_uav[n_den], den_node[n_den] = cand[j], tgt[j]
            den_reason[n_den] = DENY_CAPACITY if capped[j] else DENY_QUOTA
            n_den += 1
    for j in range(n_c):
        if ok[j]:
            serving[cand[j]] = tgt[j]
    return den_uav[:n_den], den_node[:n_den], den_reason[:n_den]


@njit(cache=True)
def first_outside_kernel(pos, lo, hi, active):
    """The first active UAV whose position (M, 3) is outside [lo, hi] per axis or not finite, or −1."""
    for m in range(pos.shape[0]):
        if active[m]:
            for j in range(3):
                x = pos[m, j]
                if not (x >= lo[j] and x <= hi[j]):  # NaN compares False
                    return m
    return -1


@njit(cache=True)
def release_inactive_kernel(serving, active):
    """``serving[~active] = NO_NODE`` in place; returns how many active UAVs hold no node."""
    n = 0
    for m in range(serving.size):
        if not active[m]:
            serving[m] = NO_NODE
        elif serving[m] < 0:
            n += 1
    return n
