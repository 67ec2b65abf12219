"""The radio links of one tick, for all UAVs × all nodes at once: BS downlink SINR/rate and HAPS uplink SNR.

This is the hot path: pure numpy over (M, B[, S]) arrays, no per-UAV Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skylane.schemas.channel_config import ChannelConfig, InterferenceModel, LosMode

from .geometry import bs_positions_m, haps_position_m, link_geometry
from .haps_link import haps_rate_bps
from .pathloss import certain_los, fspl_db, los_probability, path_loss_db, shadow_sigma_db


@dataclass
class Links:
    """One channel realization. (M, B) arrays unless noted."""

    d3d_bs_m: np.ndarray
    sinr_bs: np.ndarray  # linear downlink SINR if served by that BS (best sector)
    sinr_bs_db: np.ndarray
    rate_bs_bps: np.ndarray  # full-carrier Shannon rate B_b·log2(1 + SINR)
    best_sector: np.ndarray  # (M, B) int
    los: np.ndarray  # (M, B) bool in draw mode; P_LoS ≥ 0.5 in average mode
    d_haps_m: np.ndarray  # (M,)
    haps_snr_per_hz: np.ndarray  # (M,) p·P_max·G_H·|h|²/(N0·F_H), in Hz: SNR = this / bandwidth


class LinkCalculator:
    """Constants of the configured network, and the per-tick link computation."""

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

    def haps_rates(self, snr_per_hz: np.ndarray, fraction: np.ndarray | float) -> np.ndarray:
        return haps_rate_bps(snr_per_hz, fraction, self.config.haps_bandwidth_hz)
