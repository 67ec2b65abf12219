"""UAV → HAPS uplink: free-space gain with antenna gain B_H, Rician small-scale fading, the rate of eq. (10).

TR 38.811: at 2 GHz and 87–90° elevation, gas absorption and scintillation are negligible, so the
large-scale loss is free space. Rician fading has unit mean power (the paper's eq. 9 scales the LoS term
by 1/√2 too, which gives E|h|² ≈ 0.515; see docs/channel-model.md).
"""

from __future__ import annotations

import numpy as np

from .compiled import haps_rate_u
from .pathloss import fspl_db


def rician_power(rng: np.random.Generator, shape: tuple[int, ...], k_db: float) -> np.ndarray:
    """|h|² samples of shape ``shape``: h = √(K/(K+1))·e^{jθ} + √(1/(K+1))·(g_I + j·g_Q)/√2, E|h|² = 1."""
    k = 10.0 ** (k_db / 10.0)
    theta = rng.uniform(0.0, 2.0 * np.pi, size=shape)
    g = rng.standard_normal(size=(*shape, 2))
    los = np.sqrt(k / (k + 1.0))
    sc = np.sqrt(1.0 / (2.0 * (k + 1.0)))
    re = los * np.cos(theta) + sc * g[..., 0]
    im = los * np.sin(theta) + sc * g[..., 1]
    return re * re + im * im


def haps_gain_db(d3d_m: np.ndarray, fc_ghz: float, antenna_gain_dbi: float) -> np.ndarray:
    """B_H·(c/(4π d f))² in dB, without fading."""
    return antenna_gain_dbi - fspl_db(d3d_m, fc_ghz)


def haps_rate_bps(snr_per_hz: np.ndarray, bandwidth_fraction: np.ndarray | float, bandwidth_hz: float) -> np.ndarray:
    """Eq. (10): b·B·log2(1 + p·P_max·G·|h|² / (b·B·N0·F)); ``snr_per_hz`` = p·P_max·G·|h|² / (N0·F) in Hz.

    The formula's one implementation is the compiled kernels' (:func:`.compiled._haps_rate`), here elementwise."""
    bw = np.asarray(bandwidth_fraction, dtype=np.float64) * bandwidth_hz
    return haps_rate_u(np.asarray(snr_per_hz, dtype=np.float64), bw)
