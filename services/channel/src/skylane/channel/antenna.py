"""BS antenna: 3GPP element pattern (TR 38.901 Table 7.3-1) and a vertical ULA with electrical down-tilt.

Angles are in degrees. ``elevation_deg`` is the elevation of the UAV seen from the BS (positive upward),
so the zenith angle of TR 38.901 is θ'' = 90° − elevation and (θ'' − 90°) = −elevation.
All functions broadcast over arrays of any shape, e.g. (n_uav, n_bs) or (n_uav, n_bs, n_sector).
"""

from __future__ import annotations

import numpy as np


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
