"""NetworkArrays: the network state of one tick as arrays, and its conversion to the bus messages."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from skylane.schemas.base import TICK_SCHEMA_VERSION
from skylane.schemas.haps import HapsMetaObservation, HapsUserState
from skylane.schemas.network import Denial, DenialReason, NetworkState
from skylane.schemas.nodes import node_code, to_codes


@functools.lru_cache(maxsize=1 << 16)
def _denial(uav: int, requested: int, reason: DenialReason) -> Denial:
    """The validated Denial of (UAV, requested node id, reason), built once: the same denials recur tick after
    tick (a UAV asking for the same full node) and Denial is frozen, so the messages share them."""
    return Denial(uav_id=uav, requested=requested, reason=reason)


@functools.lru_cache(maxsize=256)
def _denials(denials: tuple[tuple[int, int, DenialReason], ...], haps_index: int) -> tuple[Denial, ...]:
    """The Denials of a tick's (UAV, requested slot, reason) triples, built once per distinct set: the same
    requests are denied tick after tick until the node frees up."""
    return tuple(_denial(u, node_code(n, haps_index), r) for u, n, r in denials)


@dataclass
class NetworkArrays:
    """Per-UAV arrays are (M,); ``loads`` is (B+1,) with the HAPS last; ``best_sinr_db_per_bs`` is (M, B).

    ``serving`` holds slots of the loads layout (:mod:`skylane.schemas.nodes`): 0..B−1 BS, ``haps_index`` (= B)
    HAPS, NO_NODE none. Rates: BS links are downlink (BS → UAV), the HAPS link uplink (UAV → HAPS). NaN marks
    "no serving link" in float arrays, as in the message's nullable columns.
    """

    serving: np.ndarray
    haps_index: int
    serving_sector: np.ndarray
    serving_distance_m: np.ndarray
    sinr_db: np.ndarray
    rate_bps: np.ndarray
    weighted_rate_bps: np.ndarray
    handover: np.ndarray
    handover_count: np.ndarray
    loads: np.ndarray
    haps_load_bps: float
    haps_capacity_bps: float
    offloaded: np.ndarray
    outage: np.ndarray
    over_quota: int
    best_sinr_db_per_bs: np.ndarray
    haps_distance_m: np.ndarray
    denials: list[tuple[int, int, DenialReason]] = field(default_factory=list)
    haps_sinr_db: np.ndarray | None = None  # (M,) SNR of each UAV's HAPS link if it were on the HAPS now
    codes: np.ndarray | None = None  # (M,) ``serving`` as node codes, when the kernel wrote them (node_ids)

    @property
    def node_ids(self) -> np.ndarray:
        """(M,) serving node as node codes (:mod:`skylane.schemas.nodes`)."""
        return to_codes(self.serving, self.haps_index) if self.codes is None else self.codes

    @property
    def capacity_violated(self) -> bool:
        return self.haps_load_bps > self.haps_capacity_bps

    def to_message(self, episode_id: str, tick: int) -> NetworkState:
        h = self.haps_index
        # Built without validation, the arrays by reference (a message's arrays are values: this tick's arrays
        # are never written again); receivers over the wire validate, and tests/channel check it is what
        # validation would give. This runs every tick.
        return NetworkState.build(
            schema_version=TICK_SCHEMA_VERSION,
            episode_id=episode_id,
            tick=tick,
            serving_node=self.node_ids,
            serving_distance_m=self.serving_distance_m,
            sinr_db=self.sinr_db,
            rate_bps=self.rate_bps,
            weighted_rate_bps=self.weighted_rate_bps,
            handover=self.handover,
            handover_count=self.handover_count,
            loads=self.loads,
            haps_load_bps=float(self.haps_load_bps),
            haps_capacity_bps=float(self.haps_capacity_bps),
            offloaded=self.offloaded.nonzero()[0],
            denials=list(_denials(tuple(self.denials), h)) if self.denials else [],
            outage=self.outage.nonzero()[0],
            over_quota=int(self.over_quota),
            serving_sector=self.serving_sector,
            best_sinr_db_per_bs=self.best_sinr_db_per_bs,
            haps_sinr_db=self.haps_sinr_db,
        )

    def meta_observation(
        self, episode_id: str, tick: int, candidate_rates_bps: np.ndarray, quota_per_node: int
    ) -> HapsMetaObservation:
        on_h = np.flatnonzero(self.serving == self.haps_index)
        return HapsMetaObservation(
            episode_id=episode_id,
            tick=tick,
            load_bps=self.haps_load_bps,
            capacity_bps=self.haps_capacity_bps,
            capacity_remaining_bps=self.haps_capacity_bps - self.haps_load_bps,
            haps_users=[
                HapsUserState(
                    uav_id=int(m),
                    distance_m=float(self.haps_distance_m[m]),
                    weighted_rate_bps=float(self.weighted_rate_bps[m]),
                    rate_bps=float(self.rate_bps[m]),
                )
                for m in on_h
            ],
            distances_m=self.haps_distance_m.tolist(),
            offloaded=np.flatnonzero(self.offloaded).tolist(),
            candidate_rates_bps=candidate_rates_bps.tolist(),
            bs_loads=self.loads[:-1].tolist(),
            quota_per_node=quota_per_node,
            n_uavs=int(self.serving.size),
            sum_weighted_rate_bps=float(self.weighted_rate_bps.sum()),
            handover_count_total=int(self.handover_count.sum()),
        )
