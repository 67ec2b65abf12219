"""BS antenna: 3GPP element pattern (TR 38.901 Table 7.3-1) and a vertical ULA with electrical down-tilt.

Angles are in degrees. ``elevation_deg`` is the elevation of the UAV seen from the BS (positive upward),
so the zenith angle of TR 38.901 is θ'' = 90° − elevation and (θ'' − 90°) = −elevation.
All functions broadcast over arrays of any shape, e.g. (n_uav, n_bs) or (n_uav, n_bs, n_sector).
The formulas are the scalar functions of :mod:`.compiled`; these are the same functions as numpy ufuncs.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import _array_gain_u, _element_gain_u, _h_att_u, _v_att_u, _wrap_u


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angle wrapped to [−180°, 180°)."""
    return _wrap_u(angle_deg)


def horizontal_attenuation_db(azimuth_off_deg: np.ndarray, beamwidth_deg: float, cap_db: float) -> np.ndarray:
    """min{12·(φ''/φ_3dB)², A_m} ≥ 0 (the negated A_H of TR 38.901); φ'' relative to the sector boresight."""
    return _h_att_u(azimuth_off_deg, beamwidth_deg, cap_db)


def vertical_attenuation_db(elevation_deg: np.ndarray, beamwidth_deg: float, sla_db: float) -> np.ndarray:
    """min{12·((θ'' − 90°)/θ_3dB)², SLA_V} ≥ 0 (the negated A_V), element boresight at the horizon."""
    return _v_att_u(elevation_deg, beamwidth_deg, sla_db)


def element_gain_db(
    elevation_deg: np.ndarray,
    azimuth_off_deg: np.ndarray,
    peak_dbi: float = 8.0,
    beamwidth_deg: float = 65.0,
    cap_db: float = 30.0,
    sla_db: float = 30.0,
) -> np.ndarray:
    """G_E,max − min{−(A_V + A_H), A_m} in dBi: the standard form (the paper's eq. 3 has the sign wrong)."""
    return _element_gain_u(elevation_deg, azimuth_off_deg, peak_dbi, beamwidth_deg, cap_db, sla_db)


def array_floor(n_elements: int, null_depth_db: float) -> float:
    """Linear floor of the array gain: ``null_depth_db`` below its peak N."""
    return n_elements * 10.0 ** (-null_depth_db / 10.0)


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
    return _array_gain_u(
        np.sin(np.radians(elevation_deg)),
        n_elements,
        spacing_wavelengths,
        math.sin(math.radians(downtilt_deg)),
        array_floor(n_elements, null_depth_db),
    )
