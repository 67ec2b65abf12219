"""Network geometry: where the BSs and the HAPS are (a link's own geometry: ``compiled.link_geometry_scalar``)."""

from __future__ import annotations

import math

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
