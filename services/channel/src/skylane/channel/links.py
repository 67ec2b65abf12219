"""The radio links of one tick, for all UAVs × all nodes at once: BS downlink SINR/rate and HAPS uplink SNR.

This is the hot path, run every 50 ms tick: one compiled kernel (:func:`.compiled.links_kernel`) walks
every UAV × BS × sector link once; as ~100 numpy calls on (M, B[, S]) arrays the same computation was
mostly per-call overhead at M = 30 (bench/channel.py --numpy). The kernel owns the composition (best
sector, LoS/NLoS choice, shadowing, interference sum, SINR); each formula it evaluates is a scalar
function of :mod:`.compiled`, the same code the array API of :mod:`.pathloss` / :mod:`.antenna` runs.
``tests/channel/test_kernel_equal.py`` holds it equal (1e-9 relative) to the numpy implementation it
replaced, kept as the oracle in ``tests/channel/numpy_reference.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skylane.schemas.channel_config import ChannelConfig, InterferenceModel, LosMode

from . import compiled as k
from .antenna import array_floor
from .geometry import bs_positions_m, haps_position_m
from .haps_link import haps_rate_bps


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
        self.carrier = np.arange(c.n_bs, dtype=np.int64) % c.bs_reuse_factor  # only co-channel BSs interfere
        noise_dbm = c.noise_psd_dbm_hz + 10.0 * np.log10(c.bs_bandwidth_hz) + c.ue_noise_figure_db
        self.noise_bs_mw = 10.0 ** (noise_dbm / 10.0)
        # HAPS: p·P_max/(N0·F_H) in linear (mW / (mW/Hz)), times B_H; the distance and fading enter per tick.
        self.haps_const_db = (
            c.uav_tx_power_dbm
            + 10.0 * np.log10(c.haps_power_fraction)
            + c.haps_antenna_gain_dbi
            - c.noise_psd_dbm_hz
            - c.haps_noise_figure_db
        )
        par = np.empty(k.N_LINK_PARAMS)
        par[k.P_TX], par[k.P_PEAK] = c.bs_tx_power_dbm, c.element_gain_dbi
        par[k.P_BW], par[k.P_CAP], par[k.P_SLA] = c.element_beamwidth_deg, c.element_front_back_db, c.element_sla_db
        par[k.P_FC], par[k.P_HBS] = c.carrier_ghz, c.bs_height_m
        par[k.P_SPACING], par[k.P_SIN_TILT] = c.element_spacing_wavelengths, np.sin(np.radians(c.downtilt_deg))
        par[k.P_FLOOR] = array_floor(c.n_vertical_elements, c.array_null_depth_db)
        par[k.P_NOISE], par[k.P_BS_BW] = self.noise_bs_mw, c.bs_bandwidth_hz
        par[k.P_HAPS_CONST], par[k.P_HAPS_FC] = self.haps_const_db, c.haps_carrier_ghz
        self._par = par
        flags = [k.SCENARIO_CODE[c.scenario], c.n_vertical_elements, c.los_mode is LosMode.draw]
        flags.append(c.interference is InterferenceModel.per_bs)
        # Indexed by "shadow_z given": the shadowing branch is a flag, not a second compiled function.
        self._flags = (np.array([*flags, 0], dtype=np.int64), np.array([*flags, 1], dtype=np.int64))
        self._no_shadow = np.zeros((1, 1))
        # Compile (or load from numba's cache) now, so that the episode's first tick is not seconds late; the
        # HAPS rate's ufunc too (the meta observation's candidate rates, on HAPS ticks).
        self.compute(np.array([[0.0, 0.0, 100.0]]), np.ones(1), np.zeros((1, c.n_bs)), np.zeros((1, c.n_bs)))
        self.haps_rates(np.ones(1), 1.0)

    def compute(
        self, positions_m: np.ndarray, fading: np.ndarray, los_u: np.ndarray, shadow_z: np.ndarray | None
    ) -> Links:
        """positions_m: (M, 3); fading: (M,) |h|² of the HAPS link; los_u: (M, B) uniforms; shadow_z: (M, B) or None."""
        m, b = positions_m.shape[0], self.bs_m.shape[0]
        f, best, los, h = np.empty((4, m, b)), np.empty((m, b), np.int64), np.empty((m, b), np.bool_), np.empty((2, m))
        k.links_kernel(
            np.ascontiguousarray(positions_m, dtype=np.float64),
            self.bs_m,
            self.sector_az_deg,
            self.carrier,
            self.haps_m,
            np.ascontiguousarray(fading, dtype=np.float64),
            np.ascontiguousarray(los_u, dtype=np.float64),
            self._no_shadow if shadow_z is None else np.ascontiguousarray(shadow_z, dtype=np.float64),
            self._par,
            self._flags[shadow_z is not None],
            f,
            best,
            los,
            h,
        )
        return Links(
            d3d_bs_m=f[0],
            sinr_bs=f[1],
            sinr_bs_db=f[2],
            rate_bs_bps=f[3],
            best_sector=best,
            los=los,
            d_haps_m=h[0],
            haps_snr_per_hz=h[1],
        )

    def haps_rates(self, snr_per_hz: np.ndarray, fraction: np.ndarray | float) -> np.ndarray:
        return haps_rate_bps(snr_per_hz, fraction, self.config.haps_bandwidth_hz)
