"""NetworkArrays: the network state of one tick as arrays, and its conversion to the bus messages."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from skylane.schemas.base import HAPS_NODE_ID, SCHEMA_VERSION
from skylane.schemas.haps import HapsMetaObservation, HapsUserState
from skylane.schemas.network import Denial, DenialReason, NetworkState


@functools.lru_cache(maxsize=1 << 16)
def _denial(uav: int, requested: int, reason: DenialReason) -> Denial:
    """The validated Denial of (UAV, requested node id, reason), built once: the same denials recur tick after
    tick (a UAV asking for the same full node) and Denial is frozen, so the messages share them."""
    return Denial(uav_id=uav, requested=requested, reason=reason)


@dataclass
class NetworkArrays:
    """Per-UAV arrays are (M,); ``loads`` is (B+1,) with the HAPS last; ``best_sinr_db_per_bs`` is (M, B).

    ``serving`` uses library indices: 0..B−1 BS, ``haps_index`` (= B) HAPS, −1 none. Rates: BS links are
    downlink (BS → UAV), the HAPS link uplink (UAV → HAPS). NaN marks "no serving link" in float arrays.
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

    @property
    def node_ids(self) -> np.ndarray:
        """(M,) serving node in contract ids: 0..B−1 BS, −1 HAPS, −2 none."""
        return np.where(self.serving == self.haps_index, HAPS_NODE_ID, np.where(self.serving < 0, -2, self.serving))

    @property
    def capacity_violated(self) -> bool:
        return self.haps_load_bps > self.haps_capacity_bps

    def to_message(self, episode_id: str, tick: int) -> NetworkState:
        h = self.haps_index
        srv = self.serving.tolist()
        # NaN / −1 mark "no serving link" in the arrays; the message says None
        node = [None if s < 0 else (HAPS_NODE_ID if s == h else s) for s in srv]
        dist = [None if s < 0 else x for s, x in zip(srv, self.serving_distance_m.tolist(), strict=True)]
        sinr = [None if s < 0 else x for s, x in zip(srv, self.sinr_db.tolist(), strict=True)]
        # Built without validation: every value is this tick's own arrays (receivers over the wire validate,
        # and tests/channel check it is what validation would give); this runs every tick.
        return NetworkState.model_construct(
            schema_version=SCHEMA_VERSION,
            episode_id=episode_id,
            tick=tick,
            serving_node=node,
            serving_distance_m=dist,
            sinr_db=sinr,
            rate_bps=self.rate_bps.tolist(),
            weighted_rate_bps=self.weighted_rate_bps.tolist(),
            handover=self.handover.tolist(),
            handover_count=self.handover_count.tolist(),
            loads=self.loads.tolist(),
            haps_load_bps=float(self.haps_load_bps),
            haps_capacity_bps=float(self.haps_capacity_bps),
            offloaded=self.offloaded.nonzero()[0].tolist(),
            denials=[_denial(u, HAPS_NODE_ID if n == h else n, r) for u, n, r in self.denials],
            outage=self.outage.nonzero()[0].tolist(),
            over_quota=int(self.over_quota),
            serving_sector=[x if x >= 0 else None for x in self.serving_sector.tolist()],
            best_sinr_db_per_bs=self.best_sinr_db_per_bs.tolist(),
            haps_sinr_db=self.haps_sinr_db.tolist() if self.haps_sinr_db is not None else None,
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
