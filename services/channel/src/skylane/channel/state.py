"""NetworkArrays: the network state of one tick as arrays, and its conversion to the bus messages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from skylane.schemas.base import HAPS_NODE_ID, SCHEMA_VERSION
from skylane.schemas.haps import HapsMetaObservation, HapsUserState
from skylane.schemas.network import Denial, DenialReason, NetworkState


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

    def _node_id(self, idx: int) -> int:
        return HAPS_NODE_ID if idx == self.haps_index else idx

    def to_message(self, episode_id: str, tick: int) -> NetworkState:
        served = self.serving >= 0
        ids = self.node_ids.tolist()
        sec = self.serving_sector.tolist()
        dist = self.serving_distance_m.tolist()
        sinr = self.sinr_db.tolist()
        ok = served.tolist()
        # Built without validation: every value is this tick's own arrays (receivers over the wire validate,
        # and tests/channel check it is what validation would give); this runs every tick.
        return NetworkState.model_construct(
            schema_version=SCHEMA_VERSION,
            episode_id=episode_id,
            tick=tick,
            serving_node=[n if s else None for n, s in zip(ids, ok, strict=True)],
            serving_distance_m=[d if s else None for d, s in zip(dist, ok, strict=True)],
            sinr_db=[x if s else None for x, s in zip(sinr, ok, strict=True)],
            rate_bps=self.rate_bps.tolist(),
            weighted_rate_bps=self.weighted_rate_bps.tolist(),
            handover=self.handover.tolist(),
            handover_count=self.handover_count.tolist(),
            loads=self.loads.tolist(),
            haps_load_bps=float(self.haps_load_bps),
            haps_capacity_bps=float(self.haps_capacity_bps),
            offloaded=np.flatnonzero(self.offloaded).tolist(),
            denials=[Denial(uav_id=u, requested=self._node_id(n), reason=r) for u, n, r in self.denials],
            outage=np.flatnonzero(self.outage).tolist(),
            over_quota=int(self.over_quota),
            serving_sector=[x if x >= 0 else None for x in sec],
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
