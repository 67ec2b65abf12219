"""Assembling each UAV's partial observation o^m_t from the world (noisy kinematics, neighbours) and the
network state (serving node, distance, SINR, rates), plus its last reward, the HAPS directive naming it
and its modem's measurements, as the columns of one :class:`ObservationBatch` per agent host.

Batches are built with ``model_construct`` from values this process computed itself (validation would
add nothing for data that never came from outside; receivers over the wire validate what arrives).
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import HapsActionKind, HapsDirective, NetworkState, ObservationBatch
from skylane.schemas.agent import OBSERVATION_COLUMNS, OPTIONAL_OBSERVATION_COLUMNS

from .observation import Observations


class TickObservations:
    """Every UAV's observation of one tick as full-M columns; :meth:`batch` cuts out one host's rows."""

    def __init__(
        self,
        sensed: Observations,
        targets_m: list[list[float]],
        episode_id: str,
        tick: int,
        net: NetworkState,
        last_reward: np.ndarray | None,
        directive: HapsDirective | None,
        llm_tick: bool,
        haps_tick: bool = False,
    ) -> None:
        """``sensed``: the UAVs' noisy readings of this tick (``World.observe``); ``targets_m``: (M, 3) as lists."""
        o = sensed
        m = len(o.position_m)
        self.episode_id, self.tick, self.m = episode_id, tick, m
        self.llm_tick, self.haps_tick = llm_tick, haps_tick
        cols: dict[str, list | None] = {
            "position_m": o.position_m.tolist(),
            "velocity_mps": o.velocity_mps.tolist(),
            "euler_rad": o.euler_rad.tolist(),
            "angular_velocity_radps": o.angular_velocity_radps.tolist(),
            "rpm": o.rpm.tolist(),
            "target_m": targets_m,
            "serving_node": net.serving_node,
            "serving_distance_m": net.serving_distance_m,
            "sinr_db": net.sinr_db,
            "rate_bps": net.rate_bps,
            "weighted_rate_bps": net.weighted_rate_bps,
            "last_reward": last_reward.tolist() if last_reward is not None else None,
            "haps_directive": None,
            "best_sinr_db_per_bs": net.best_sinr_db_per_bs,
            "haps_sinr_db": None,
        }
        if directive is not None and directive.action is not HapsActionKind.idle and directive.uav_ids:
            named = dict.fromkeys(directive.uav_ids, directive.action.value)
            cols["haps_directive"] = [named.get(i) for i in range(m)]
        if net.best_sinr_db_per_bs is not None:
            haps = getattr(net, "haps_sinr_db", None)
            cols["haps_sinr_db"] = list(haps) if haps is not None else [None] * m
        self.cols = cols
        self.node_loads = net.loads if net.best_sinr_db_per_bs is not None else None
        self.nb_offsets = o.nb_offsets.tolist()
        self.nb_ids = o.nb_ids.tolist()
        self.nb_rel_p = o.nb_rel_position_m.tolist()
        self.nb_rel_v = o.nb_rel_velocity_mps.tolist()

    def batch(self, rows: list[int], finals: list[int] | None = None) -> ObservationBatch:
        """The ObservationBatch of UAVs ``rows`` (in that order), and the last rewards of ``finals``: UAVs
        that stopped flying after the previous tick (their row of ``last_reward``)."""
        c, off = self.cols, self.nb_offsets
        whole = len(rows) == self.m and rows == list(range(self.m))
        out: dict = {}
        for name in OBSERVATION_COLUMNS + OPTIONAL_OBSERVATION_COLUMNS:
            col = c[name]
            out[name] = col if col is None or whole else [col[i] for i in rows]
        if whole:
            offsets, ids, rel_p, rel_v = off, self.nb_ids, self.nb_rel_p, self.nb_rel_v
        else:
            offsets, ids, rel_p, rel_v = [0], [], [], []
            for i in rows:
                a, b = off[i], off[i + 1]
                ids += self.nb_ids[a:b]
                rel_p += self.nb_rel_p[a:b]
                rel_v += self.nb_rel_v[a:b]
                offsets.append(len(ids))
        fin = list(finals or []) if c["last_reward"] is not None else []
        return ObservationBatch.model_construct(
            schema_version="1.0",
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
            final_rewards=[c["last_reward"][i] for i in fin],
            **out,
        )
