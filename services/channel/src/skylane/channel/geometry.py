"""Network geometry: where the BSs and the HAPS are, and the UAV↔BS link geometry of one tick."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skylane.schemas.channel_config import ChannelConfig


def bs_positions_m(config: ChannelConfig) -> np.ndarray:
    """(B, 3) BS antenna positions. Default: a regular grid over the area, one BS per cell centre.

    B = 4 on 1000 × 1000 m gives (250, 250), (750, 250), (250, 750), (750, 750): "uniformly placed".
    """
    n = config.n_bs
    if config.bs_positions_xy_m is not None:
        xy = np.asarray(config.bs_positions_xy_m, dtype=float)
    else:
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        ax, ay = config.area_m
        idx = np.arange(n)
        xy = np.stack([(idx % cols + 0.5) * ax / cols, (idx // cols + 0.5) * ay / rows], axis=1)
    return np.column_stack([xy, np.full(n, config.bs_height_m)])


def haps_position_m(config: ChannelConfig) -> np.ndarray:
    """(3,) HAPS position: above the area centre unless ``haps_xy_m`` says otherwise."""
    xy = config.haps_xy_m or (config.area_m[0] / 2.0, config.area_m[1] / 2.0)
    return np.array([xy[0], xy[1], config.haps_altitude_m], dtype=float)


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
