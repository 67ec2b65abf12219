"""Independent scalar re-implementations of the standard formulas, for hand-computed test references.

Written from TR 36.777 / TR 38.901 / eq. (10) with ``math`` only (no numpy, no code under test); the array
factor is the explicit phasor sum rather than the closed form the library uses.
"""

from __future__ import annotations

import cmath
import math

C = 299_792_458.0


def element_gain_dbi(elev_deg: float, az_off_deg: float) -> float:
    a_v = min(12.0 * ((-elev_deg) / 65.0) ** 2, 30.0)  # θ'' − 90° = −elevation
    a_h = min(12.0 * (az_off_deg / 65.0) ** 2, 30.0)
    return 8.0 - min(a_v + a_h, 30.0)


def array_gain_db(elev_deg: float, n: int, spacing: float, tilt_deg: float) -> float:
    """|Σ_k exp(j·k·ψ)|² / N with ψ = 2π d (sin ζ + sin β): weights steer the beam to ζ = −β."""
    psi = 2 * math.pi * spacing * (math.sin(math.radians(elev_deg)) + math.sin(math.radians(tilt_deg)))
    af = sum(cmath.exp(1j * k * psi) for k in range(n))
    return 10 * math.log10(abs(af) ** 2 / n)


def wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def uma_av_los_pl_db(d3d: float, fc_ghz: float) -> float:
    return 28.0 + 22.0 * math.log10(d3d) + 20.0 * math.log10(fc_ghz)


def noise_dbm(bw_hz: float, nf_db: float) -> float:
    return -174.0 + 10 * math.log10(bw_hz) + nf_db


def fspl_db(d: float, f_hz: float) -> float:
    return 20 * math.log10(4 * math.pi * d * f_hz / C)
