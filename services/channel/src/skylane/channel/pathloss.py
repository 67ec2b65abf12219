"""G2A large-scale channel: 3GPP TR 36.777 Annex B (Tables B-1, B-2, B-3) for aerial UEs.

Heights below each scenario's aerial band use the terrestrial TR 38.901 models the TR refers to
(UMa/UMi); RMa-AV below 10 m uses the RMa-AV formulas at h = 10 m (documented simplification).
``d2d_m``, ``d3d_m``: (n_uav, n_bs) distances; ``h_m``: (n_uav, 1) UAV heights (broadcast); log = log10.
Returns float arrays of the broadcast shape. ``fc_ghz`` in GHz.

The formulas themselves are the scalar functions of :mod:`.compiled` (its docstring says why there);
these functions are those same functions as numpy ufuncs, and the per-tick kernel calls them directly.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas.channel_config import AerialScenario

from .compiled import (
    C_MPS,
    SCENARIO_CODE,
    _fspl_u,
    _los_probability_u,
    _pl_los_u,
    _pl_nlos_u,
    _sigma_los_u,
    _sigma_nlos_u,
)

__all__ = ["AERIAL_MIN_HEIGHT_M", "C_MPS", "fspl_db", "los_probability", "path_loss_db", "shadow_sigma_db"]

#: Lower height limit of the aerial formulas per scenario (TR 36.777 Table B-1/B-2).
AERIAL_MIN_HEIGHT_M = {AerialScenario.uma_av: 22.5, AerialScenario.umi_av: 22.5, AerialScenario.rma_av: 10.0}


def los_probability(d2d_m: np.ndarray, h_m: np.ndarray, scenario: AerialScenario) -> np.ndarray:
    """P_LoS(d2D, h) in [0, 1] (TR 36.777 Table B-1); d2D, not d3D (the paper's eq. 5 uses d3D)."""
    return _los_probability_u(d2d_m, h_m, SCENARIO_CODE[scenario])


def fspl_db(d3d_m: np.ndarray, fc_ghz: float) -> np.ndarray:
    """Free-space path loss 20·log10(4π·d·f/c) in dB (= 32.45 + 20 log fc[GHz] + 20 log d[m])."""
    return _fspl_u(d3d_m, fc_ghz)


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
    code = SCENARIO_CODE[scenario]
    los = _pl_los_u(d2d_m, d3d_m, h_m, fc_ghz, h_bs_m, code)
    return los, None if los_only else _pl_nlos_u(d2d_m, d3d_m, h_m, fc_ghz, h_bs_m, code)


def shadow_sigma_db(h_m: np.ndarray, scenario: AerialScenario) -> tuple[np.ndarray, np.ndarray]:
    """(σ_LoS, σ_NLoS) of log-normal shadow fading in dB (TR 36.777 Table B-2; TR 38.901 below the band)."""
    code = SCENARIO_CODE[scenario]
    return _sigma_los_u(h_m, code), _sigma_nlos_u(h_m, code)
