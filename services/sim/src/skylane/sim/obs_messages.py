"""Assembling each UAV's partial observation o^m_t from the world (noisy kinematics, neighbours) and the
network state (serving node, distance, SINR, rates), plus its last reward, the HAPS directive naming it
and its modem's measurements, as the columns of one :class:`ObservationBatch` per agent host.

Batches are built with ``model_construct`` from arrays this process computed itself (validation would
add nothing for data that never came from outside; receivers over the wire validate what arrives); in one
process the host reads these very arrays.
"""

from __future__ import annotations

import functools

import numpy as np

from skylane.schemas import HapsActionKind, HapsDirective, NetworkState, ObservationBatch
from skylane.schemas.agent import OBSERVATION_COLUMNS, OPTIONAL_OBSERVATION_COLUMNS
from skylane.schemas.base import TICK_SCHEMA_VERSION

from .observation import Observations

_F, _I = np.float64, np.int64
_COLUMNS = OBSERVATION_COLUMNS + OPTIONAL_OBSERVATION_COLUMNS


@functools.lru_cache(maxsize=8)
def _identity(m: int) -> list[int]:
    """[0, …, m−1], built once per M (compared with, never handed out)."""
    return list(range(m))


class TickObservations:
    """Every UAV's observation of one tick as full-M array columns; :meth:`batch` cuts out one host's rows
    (the whole columns by reference when a host flies every UAV)."""

    def __init__(
        self,
        sensed: Observations,
        targets_m: np.ndarray,
        episode_id: str,
        tick: int,
        net: NetworkState,
        last_reward: np.ndarray | None,
        directive: HapsDirective | None,
        llm_tick: bool,
        haps_tick: bool = False,
    ) -> None:
        """``sensed``: the UAVs' noisy readings of this tick (``World.observe``); ``targets_m``: (M, 3)."""
        o = sensed
        m = len(o.position_m)
        self.episode_id, self.tick, self.m = episode_id, tick, m
        self.llm_tick, self.haps_tick = llm_tick, haps_tick
        hints = net.best_sinr_db_per_bs is not None
        cols: dict[str, np.ndarray | list | None] = {
            "position_m": np.asarray(o.position_m, _F),
            "velocity_mps": np.asarray(o.velocity_mps, _F),
            "euler_rad": np.asarray(o.euler_rad, _F),
            "angular_velocity_radps": np.asarray(o.angular_velocity_radps, _F),
            "rpm": np.asarray(o.rpm, _F),
            "target_m": np.asarray(targets_m, _F),
            "serving_node": net.serving_node,
            "serving_distance_m": net.serving_distance_m,
            "sinr_db": net.sinr_db,
            "rate_bps": net.rate_bps,
            "weighted_rate_bps": net.weighted_rate_bps,
            "last_reward": last_reward,
            "haps_directive": None,
            "best_sinr_db_per_bs": net.best_sinr_db_per_bs,
            "haps_sinr_db": None,
        }
        if directive is not None and directive.action is not HapsActionKind.idle and directive.uav_ids:
            named = dict.fromkeys(directive.uav_ids, directive.action.value)
            cols["haps_directive"] = [named.get(i) for i in range(m)]
        if hints:
            haps = net.haps_sinr_db
            cols["haps_sinr_db"] = haps if haps is not None else np.full(m, np.nan)
        self.cols = cols
        self.node_loads = net.loads if hints else None
        self.nb_offsets = np.asarray(o.nb_offsets, _I)
        self.nb_ids = np.asarray(o.nb_ids, _I)
        self.nb_rel_p = np.asarray(o.nb_rel_position_m, _F).reshape(-1, 3)
        self.nb_rel_v = np.asarray(o.nb_rel_velocity_mps, _F).reshape(-1, 3)

    def batch(self, rows: list[int], finals: list[int] | None = None) -> ObservationBatch:
        """The ObservationBatch of UAVs ``rows`` (in that order), and the last rewards of ``finals``: UAVs
        that stopped flying after the previous tick (their row of ``last_reward``)."""
        c, off = self.cols, self.nb_offsets
        whole = len(rows) == self.m and rows == _identity(self.m)
        out: dict
        if whole:  # one host flies every UAV (in one process, the usual case): the columns by reference
            out = {name: c[name] for name in _COLUMNS}
            offsets, ids, rel_p, rel_v = off, self.nb_ids, self.nb_rel_p, self.nb_rel_v
        else:
            idx = np.asarray(rows, dtype=_I)
            out = {}
            for name in _COLUMNS:
                col = c[name]
                if col is None:
                    out[name] = col
                elif isinstance(col, list):
                    out[name] = [col[i] for i in rows]
                else:
                    out[name] = col[idx]
            start = off[idx]
            counts = off[idx + 1] - start
            offsets = np.zeros(len(rows) + 1, dtype=_I)
            np.cumsum(counts, out=offsets[1:])
            # the neighbour rows of each chosen UAV, in order: entry n of its run is start + n − its new offset
            sel = np.arange(offsets[-1], dtype=_I) + np.repeat(start - offsets[:-1], counts)
            ids, rel_p, rel_v = self.nb_ids[sel], self.nb_rel_p[sel], self.nb_rel_v[sel]
        reward = c["last_reward"]
        fin = list(finals or []) if reward is not None else []
        return ObservationBatch.build(
            schema_version=TICK_SCHEMA_VERSION,
            episode_id=self.episode_id,
            tick=self.tick,
            uav_ids=list(rows),
            neighbour_offsets=offsets,
            neighbour_ids=ids,
            neighbour_rel_position_m=rel_p,
            neighbour_rel_velocity_mps=rel_v,
            llm_tick=self.llm_tick,
            haps_tick=self.haps_tick,
            node_loads=self.node_loads,
            final_uav_ids=fin,
            final_rewards=reward[np.asarray(fin, dtype=_I)] if fin else np.zeros((0, 4)),
            **out,
        )
