"""The numpy link computation and ``_finalize`` as they were before the compiled kernels (commit f925f02), and
``grant_by_quota`` / ``ChannelModel._apply_tele`` (with ``_admission``) as they were before theirs (commit
aadeb8b), and ``ChannelModel._greedy`` as it was before its kernel (commit c8207c2), kept verbatim as the
oracle.

``tests/channel/test_kernel_equal.py`` checks the compiled formulas, ``LinkCalculator.compute``,
``ChannelModel._finalize``, ``grant_by_quota``, the tele step and the greedy step against this over random
geometries and episodes; ``bench/channel.py --numpy`` times the links. Not used by the library.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skylane.channel.geometry import bs_positions_m, haps_position_m
from skylane.channel.links import Links
from skylane.channel.state import NetworkArrays
from skylane.schemas.channel_config import AerialScenario, ChannelConfig, InterferenceModel, LosMode
from skylane.schemas.network import DenialReason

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


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angle wrapped to [−180°, 180°)."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0


def horizontal_attenuation_db(azimuth_off_deg: np.ndarray, beamwidth_deg: float, cap_db: float) -> np.ndarray:
    """min{12·(φ''/φ_3dB)², A_m} ≥ 0 (the negated A_H of TR 38.901); φ'' relative to the sector boresight."""
    return np.minimum(12.0 * np.square(azimuth_off_deg / beamwidth_deg), cap_db)


def vertical_attenuation_db(elevation_deg: np.ndarray, beamwidth_deg: float, sla_db: float) -> np.ndarray:
    """min{12·((θ'' − 90°)/θ_3dB)², SLA_V} ≥ 0 (the negated A_V), element boresight at the horizon."""
    return np.minimum(12.0 * np.square(elevation_deg / beamwidth_deg), sla_db)


def element_gain_db(
    elevation_deg: np.ndarray,
    azimuth_off_deg: np.ndarray,
    peak_dbi: float = 8.0,
    beamwidth_deg: float = 65.0,
    cap_db: float = 30.0,
    sla_db: float = 30.0,
) -> np.ndarray:
    """G_E,max − min{−(A_V + A_H), A_m} in dBi: the standard form (the paper's eq. 3 has the sign wrong)."""
    att = vertical_attenuation_db(elevation_deg, beamwidth_deg, sla_db) + horizontal_attenuation_db(
        azimuth_off_deg, beamwidth_deg, cap_db
    )
    return peak_dbi - np.minimum(att, cap_db)


def array_gain_db(
    elevation_deg: np.ndarray,
    n_elements: int,
    spacing_wavelengths: float = 0.5,
    downtilt_deg: float = 0.0,
    null_depth_db: float = 30.0,
) -> np.ndarray:
    """Power gain of an N-element vertical ULA steered to −downtilt, in dB (peak 10·log10 N at ζ = −β).

    10·log10( sin²(Nψ/2) / (N·sin²(ψ/2)) ), ψ = 2π(d_V/λ)(sin ζ + sin β). Floored ``null_depth_db`` below
    the peak so that exact nulls stay finite.
    """
    half_psi = np.pi * spacing_wavelengths * (np.sin(np.radians(elevation_deg)) + np.sin(np.radians(downtilt_deg)))
    den = n_elements * np.square(np.sin(half_psi))
    num = np.square(np.sin(n_elements * half_psi))
    # At ψ → 0 (and the grating lobes) the ratio tends to N; the guard avoids 0/0 there.
    ratio = np.divide(num, den, out=np.full(np.shape(den), float(n_elements)), where=den > 1e-12)
    floor = n_elements * 10.0 ** (-null_depth_db / 10.0)
    return 10.0 * np.log10(np.maximum(ratio, floor))


@dataclass(frozen=True)
class LinkGeometry:
    """UAV↔BS geometry. All arrays (M, B) except ``azimuth_off_deg`` (M, B, S)."""

    d2d_m: np.ndarray
    d3d_m: np.ndarray
    dz_m: np.ndarray  # UAV height above the BS antenna
    elevation_deg: np.ndarray  # of the UAV seen from the BS, positive upward
    azimuth_off_deg: np.ndarray  # UAV azimuth relative to each sector boresight, in [−180, 180)


def link_geometry(positions_m: np.ndarray, bs_m: np.ndarray, sector_az_deg: np.ndarray) -> LinkGeometry:
    """positions_m: (M, 3); bs_m: (B, 3); sector_az_deg: (S,)."""
    dx = positions_m[:, None, 0] - bs_m[None, :, 0]
    dy = positions_m[:, None, 1] - bs_m[None, :, 1]
    dz = positions_m[:, None, 2] - bs_m[None, :, 2]
    d2d = np.hypot(dx, dy)
    d3d = np.hypot(d2d, dz)
    elev = np.degrees(np.arctan2(dz, d2d))
    az = np.degrees(np.arctan2(dy, dx))
    off = (az[..., None] - sector_az_deg + 180.0) % 360.0 - 180.0
    return LinkGeometry(d2d, d3d, dz, elev, off)


class NumpyLinkCalculator:
    """``skylane.channel.links.LinkCalculator`` before the kernel: same constants, numpy ``compute``."""

    def __init__(self, config: ChannelConfig) -> None:
        c = config
        self.config = c
        self.bs_m = bs_positions_m(c)
        self.haps_m = haps_position_m(c)
        self.sector_az_deg = np.asarray(c.sector_azimuths_deg, dtype=float)
        color = np.arange(c.n_bs) % c.bs_reuse_factor
        self.cochannel = (color[:, None] == color[None, :]).astype(float)  # (B, B), 1 = same carrier
        noise_dbm = c.noise_psd_dbm_hz + 10.0 * np.log10(c.bs_bandwidth_hz) + c.ue_noise_figure_db
        self.noise_bs_mw = 10.0 ** (noise_dbm / 10.0)
        self.bs_tx_dbm = c.bs_tx_power_dbm
        self.sin_tilt = np.sin(np.radians(c.downtilt_deg))
        self.array_floor = c.n_vertical_elements * 10.0 ** (-c.array_null_depth_db / 10.0)
        # HAPS: p·P_max/(N0·F_H) in linear (mW / (mW/Hz)), times B_H; the distance and fading enter per tick.
        self.haps_const_db = (
            c.uav_tx_power_dbm
            + 10.0 * np.log10(c.haps_power_fraction)
            + c.haps_antenna_gain_dbi
            - c.noise_psd_dbm_hz
            - c.haps_noise_figure_db
        )

    def compute(
        self, positions_m: np.ndarray, fading: np.ndarray, los_u: np.ndarray, shadow_z: np.ndarray | None
    ) -> Links:
        """positions_m: (M, 3); fading: (M,) |h|² of the HAPS link; los_u: (M, B) uniforms; shadow_z: (M, B) or None."""
        c = self.config
        g = link_geometry(positions_m, self.bs_m, self.sector_az_deg)
        k_bw = 12.0 / c.element_beamwidth_deg**2
        abs_off = np.abs(g.azimuth_off_deg)  # (M, B, S)
        best_sector = np.argmin(abs_off, axis=2)
        v_att = np.minimum(k_bw * np.square(g.elevation_deg), c.element_sla_db)  # (M, B)
        # Array factor of the vertical ULA (see antenna.array_gain_db), inlined: sin ζ = Δz / d3D.
        half_psi = (np.pi * c.element_spacing_wavelengths) * (g.dz_m / g.d3d_m + self.sin_tilt)
        n = c.n_vertical_elements
        den = n * np.square(np.sin(half_psi))
        ratio = np.divide(np.square(np.sin(n * half_psi)), den, out=np.full(den.shape, float(n)), where=den > 1e-12)
        arr_db = 10.0 * np.log10(np.maximum(ratio, self.array_floor))

        h = positions_m[:, 2:3]
        if certain_los(float(h.min()), c.scenario):  # the corridor case (UMa-AV above 100 m): no draw needed
            pl, _ = path_loss_db(g.d2d_m, g.d3d_m, h, c.carrier_ghz, c.bs_height_m, c.scenario, los_only=True)
            p_los = None
            los = np.ones(pl.shape, dtype=bool)
        else:
            pl_los, pl_nlos = path_loss_db(g.d2d_m, g.d3d_m, h, c.carrier_ghz, c.bs_height_m, c.scenario)
            p_los = los_probability(g.d2d_m, h, c.scenario)
            if c.los_mode is LosMode.draw:
                los = los_u < p_los
                pl = np.where(los, pl_los, pl_nlos)
            else:
                los = p_los >= 0.5
                pl = p_los * pl_los + (1.0 - p_los) * pl_nlos
        if shadow_z is not None:
            s_los, s_nlos = shadow_sigma_db(h, c.scenario)
            if p_los is None or c.los_mode is LosMode.draw:
                sigma = np.where(los, s_los, s_nlos)
            else:
                sigma = p_los * s_los + (1.0 - p_los) * s_nlos
            pl = pl + sigma * shadow_z

        common_db = self.bs_tx_dbm + c.element_gain_dbi + arr_db - pl  # (M, B): the sector-independent part
        cap = c.element_front_back_db
        if c.interference is InterferenceModel.per_bs:
            # The best sector is the one closest in azimuth (the total attenuation is monotone in |φ|).
            h_att = np.minimum(k_bw * np.square(np.min(abs_off, axis=2)), cap)
            p_mw = 10.0 ** ((common_db - np.minimum(h_att + v_att, cap)) / 10.0)
            interference = np.maximum(p_mw @ self.cochannel - p_mw, 0.0)
        else:
            h_att_all = np.minimum(k_bw * np.square(abs_off), cap)
            p_all = 10.0 ** ((common_db[..., None] - np.minimum(h_att_all + v_att[..., None], cap)) / 10.0)
            p_mw = np.max(p_all, axis=2)
            interference = np.maximum(p_all.sum(axis=2) @ self.cochannel - p_mw, 0.0)
        sinr = p_mw / (self.noise_bs_mw + interference)
        rate_bs = c.bs_bandwidth_hz * np.log2(1.0 + sinr)

        d_h = np.sqrt(np.sum(np.square(positions_m - self.haps_m), axis=1))
        snr_hz = 10.0 ** ((self.haps_const_db - fspl_db(d_h, c.haps_carrier_ghz)) / 10.0) * fading
        return Links(
            d3d_bs_m=g.d3d_m,
            sinr_bs=sinr,
            sinr_bs_db=10.0 * np.log10(sinr),
            rate_bs_bps=rate_bs,
            best_sector=best_sector,
            los=los,
            d_haps_m=d_h,
            haps_snr_per_hz=snr_hz,
        )


def numpy_finalize(self) -> NetworkArrays:
    """``ChannelModel._finalize`` before the kernel (``self`` is the model), for the same comparison."""
    c = self.config
    lk = self.links
    srv = self.serving
    m_idx = np.arange(self.n_uavs)
    served = srv >= 0
    on_h = srv == self.haps
    loads = self._loads()
    frac = self._haps_fraction(int(loads[self.haps]))
    bw_h = frac * c.haps_bandwidth_hz
    col = np.where(on_h, 0, srv)  # any valid column where the BS value is not used
    rate = np.where(on_h, bw_h * np.log2(1.0 + lk.haps_snr_per_hz / bw_h), lk.rate_bs_bps[m_idx, col]) * served
    ho = served & (self.prev_serving >= 0) & (srv != self.prev_serving)
    share = np.maximum(np.minimum(c.quota_per_node, loads[srv]), 1)  # loads[−1] for unserved: rate is 0 anyway
    if not c.haps_weighted_share:  # the HAPS sub-band rate is already a per-user share
        share = np.where(on_h, 1, share)
    wr = rate / share * (1.0 - c.handover_penalty_gamma * ho)
    sinr_db = np.where(on_h, 10.0 * np.log10(lk.haps_snr_per_hz / bw_h), lk.sinr_bs_db[m_idx, col])
    dist = np.where(on_h, lk.d_haps_m, lk.d3d_bs_m[m_idx, col])
    if not served.all():
        sinr_db[~served] = np.nan
        dist[~served] = np.nan
    self.ho_count = self._ho_base + ho
    self.latest = NetworkArrays(
        serving=srv.copy(),
        haps_index=self.haps,
        serving_sector=np.where(served & ~on_h, lk.best_sector[m_idx, col], -1),
        serving_distance_m=dist,
        sinr_db=sinr_db,
        rate_bps=rate,
        weighted_rate_bps=wr,
        handover=ho,
        handover_count=self.ho_count.copy(),
        loads=loads,
        haps_load_bps=float(rate[on_h].sum()),
        haps_capacity_bps=c.haps_capacity_bps,
        offloaded=self.offloaded.copy(),
        outage=self.active & ~served,
        over_quota=int(np.maximum(loads - c.quota_per_node, 0).sum()),
        best_sinr_db_per_bs=lk.sinr_bs_db,
        haps_distance_m=lk.d_haps_m,
        denials=list(self._denials),
        haps_sinr_db=10.0 * np.log10(lk.haps_snr_per_hz / _haps_join_bandwidth_hz(self, int(loads[self.haps]))),
    )
    return self.latest


def _haps_join_bandwidth_hz(self, n_haps: int) -> np.ndarray | float:
    """Bandwidth a UAV would get on the HAPS: its current share if on it, else as the next user."""
    on_h = self.serving == self.haps
    now = self._haps_fraction(max(n_haps, 1)) * self.config.haps_bandwidth_hz
    joined = self._haps_fraction(n_haps + 1) * self.config.haps_bandwidth_hz
    return np.where(on_h, now, joined)


def grant_by_quota(targets: np.ndarray, priority: np.ndarray, free_slots: np.ndarray) -> np.ndarray:
    """Which of K requests are granted: per target node, the ``free_slots[c]`` highest-priority ones."""
    k = targets.size
    if k == 0:
        return np.zeros(0, dtype=bool)
    order = np.lexsort((-priority, targets))
    t_sorted = targets[order]
    counts = np.bincount(t_sorted, minlength=free_slots.size)
    starts = np.cumsum(counts) - counts
    rank = np.arange(k) - starts[t_sorted]
    granted = np.empty(k, dtype=bool)
    granted[order] = rank < free_slots[t_sorted]
    return granted


STAY, HANDOVER, REQUEST_HAPS = 0, 1, 2


def numpy_apply_tele(self, kind: np.ndarray, target: np.ndarray) -> None:
    """``ChannelModel._apply_tele`` before the kernel (``self`` is the model, ``kind``/``target`` its tick's
    tele arrays)."""
    if not kind.any():  # every UAV stays (STAY = 0): nothing to gate, grant or deny
        self._haps_denied_capacity = {}
        return
    srv = self.serving
    req = np.where(kind == HANDOVER, target, np.where(kind == REQUEST_HAPS, self.haps, srv))
    movers = self.active & (kind != STAY) & (req != srv)
    gated = movers & (req == self.haps) & self.offloaded
    for k in np.flatnonzero(gated):
        self._denials.append((int(k), self.haps, DenialReason.haps_offloaded))
    cand = np.flatnonzero(movers & ~gated)
    self._haps_denied_capacity = {}
    if cand.size == 0:
        return
    q = self.config.quota_per_node
    free = np.maximum(q - self._loads(), 0)
    tgt = req[cand]
    ok = grant_by_quota(tgt, self._prio_rng.random(cand.size), free)
    if self.config.haps_admission_control:
        ok = _numpy_admission(self, cand, tgt, ok)
    for k, t in zip(cand[~ok].tolist(), tgt[~ok].tolist(), strict=True):
        reason = DenialReason.quota_full
        if t == self.haps and self._haps_denied_capacity.get(k):
            reason = DenialReason.haps_capacity
        self._denials.append((k, t, reason))
    srv[cand[ok]] = tgt[ok]


def _numpy_admission(self, cand: np.ndarray, tgt: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Optional C3 gate: granted HAPS joiners are admitted while ℓ + their candidate rates ≤ C_max."""
    joiners = np.flatnonzero(ok & (tgt == self.haps))
    if joiners.size == 0:
        return ok
    on_h = self.serving == self.haps
    n_after = int(on_h.sum()) + joiners.size
    frac = self._haps_fraction(n_after)
    rates = self.links_calc.haps_rates(self.links.haps_snr_per_hz, frac)
    load = rates[on_h].sum() + np.cumsum(rates[cand[joiners]])
    reject = joiners[load > self.config.haps_capacity_bps]
    ok = ok.copy()
    ok[reject] = False
    self._haps_denied_capacity = {int(cand[j]): True for j in reject}
    return ok


def numpy_greedy(self) -> None:
    """``ChannelModel._greedy`` before the kernel (``self`` is the model)."""
    c = self.config
    srv = self.serving
    rates = self._node_rates()
    loads = self._loads()
    m_idx = np.arange(self.n_uavs)
    allowed = (loads < c.quota_per_node)[None, :] | (np.arange(self.n_bs + 1)[None, :] == srv[:, None])
    sc = np.where(allowed, rates, -np.inf)
    best = np.argmax(sc, axis=1)
    best_rate = sc[m_idx, best]
    cur_rate = np.where(srv >= 0, rates[m_idx, np.maximum(srv, 0)], 0.0)
    switch = self.active & (best != srv) & (best_rate > cur_rate * (1.0 + c.greedy_switch_margin))
    cand = np.flatnonzero(switch)
    if cand.size:
        free = np.maximum(c.quota_per_node - loads, 0)
        ok = grant_by_quota(best[cand], best_rate[cand], free)
        srv[cand[ok]] = best[cand[ok]]
