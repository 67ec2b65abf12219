"""Network side: tele actions, per-link state, loads, the network state of one tick."""

from __future__ import annotations

from enum import Enum

import numpy as np
from pydantic import ConfigDict, Field, model_validator

from .base import Model, NodeId, TickColumns, TickMessage, UavId, Vec3
from .channel_config import ChannelConfig
from .columns import Column
from .nodes import NO_NODE, NO_SECTOR


class TeleKind(str, Enum):
    stay = "stay"
    handover = "handover"
    request_haps = "request_haps"


class TeleAction(Model):
    """The paper's a_tele: Stay, HO to b (a terrestrial BS), or Request HAPS."""

    kind: TeleKind = TeleKind.stay
    target_bs: int | None = Field(default=None, ge=0, description="BS index for kind='handover'.")

    @model_validator(mode="after")
    def _target_matches_kind(self) -> TeleAction:
        if self.kind is TeleKind.handover and self.target_bs is None:
            raise ValueError("kind='handover' needs target_bs")
        if self.kind is not TeleKind.handover and self.target_bs is not None:
            raise ValueError(f"target_bs is only valid with kind='handover', not {self.kind.value!r}")
        return self

    @property
    def codes(self) -> tuple[int, int]:
        """(kind, target) as in the tele columns: TELE_CODE[kind], the BS for a handover else NO_NODE."""
        return TELE_CODE[self.kind], NO_NODE if self.target_bs is None else self.target_bs

    @classmethod
    def of_codes(cls, kind: int, target: int) -> TeleAction:
        """The action of one row of the tele columns."""
        k = TELE_KINDS[kind]
        return cls(kind=k, target_bs=int(target) if k is TeleKind.handover else None)


#: Tele kinds as the integer codes of the (tele_kind, tele_target) columns, and back (by code).
TELE_STAY, TELE_HANDOVER, TELE_REQUEST_HAPS = 0, 1, 2
TELE_CODE = {TeleKind.stay: TELE_STAY, TeleKind.handover: TELE_HANDOVER, TeleKind.request_haps: TELE_REQUEST_HAPS}
TELE_KINDS = (TeleKind.stay, TeleKind.handover, TeleKind.request_haps)
TeleKindColumn = Column("int8", ge=0, le=2, description="Tele kind per UAV: 0 stay, 1 handover, 2 request HAPS.")
TeleTargetColumn = Column(
    "int64", ge=NO_NODE, description=f"Handover target BS per UAV (0..B-1) for kind 1, else {NO_NODE} (no node)."
)


def check_tele_columns(kind: np.ndarray | None, target: np.ndarray | None, n: int) -> None:
    """Both or neither, n rows each, a BS target on every handover row (ValueError otherwise)."""
    if (kind is None) != (target is None):
        raise ValueError("tele_kind and tele_target come together")
    if kind is None:
        return
    if len(kind) != n or len(target) != n:
        raise ValueError(f"tele_kind has {len(kind)} and tele_target {len(target)} rows for {n} UAVs")
    if ((kind == TELE_HANDOVER) & (target < 0)).any():
        raise ValueError("a handover row (tele_kind 1) needs its target BS in tele_target (≥ 0)")


class DenialReason(str, Enum):
    quota_full = "quota_full"
    haps_capacity = "haps_capacity"
    haps_offloaded = "haps_offloaded"
    unknown_node = "unknown_node"
    no_node_available = "no_node_available"


class Denial(Model):
    # Frozen: the channel shares one Denial per (UAV, node, reason) between its messages.
    model_config = ConfigDict(**Model.model_config, frozen=True)

    uav_id: UavId
    requested: NodeId
    reason: DenialReason


class ChannelStepRequest(TickColumns):
    """Per-tick request to the channel: positions at tick k and the tele actions decided at k-1, as columns."""

    positions_m: Column("float64", 3, description="(M, 3) UAV positions at tick k.")
    tele_kind: TeleKindColumn | None = Field(default=None, description="(M,) decided at k-1; None on the first tick.")
    tele_target: TeleTargetColumn | None = Field(default=None, description="(M,) with tele_kind.")
    active: Column("bool") | None = Field(default=None, description="(M,) inactive UAVs hold no association.")

    @model_validator(mode="after")
    def _columns_align(self) -> ChannelStepRequest:
        m = len(self.positions_m)
        check_tele_columns(self.tele_kind, self.tele_target, m)
        if self.active is not None and len(self.active) != m:
            raise ValueError(f"active has {len(self.active)} rows for {m} UAVs")
        return self


#: NetworkState's per-UAV columns (M rows each); the optional ones may be absent as a whole.
NETWORK_COLUMNS = ("serving_node", "serving_distance_m", "sinr_db", "rate_bps", "weighted_rate_bps", "handover",
                   "handover_count")  # fmt: skip
OPTIONAL_NETWORK_COLUMNS = ("serving_sector", "best_sinr_db_per_bs", "haps_sinr_db")


def _no_uavs() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


class NetworkState(TickColumns):
    """Network state at tick k, as columns: one row per UAV unless named per node.

    ``serving_node`` holds node codes (:mod:`.nodes`: BS 0..B-1, HAPS, NO_NODE); ``loads`` is in the loads
    layout (BSs 0..B-1, then the HAPS at index B). Direction of each rate: BS links are downlink (BS → UAV),
    the HAPS link is uplink (UAV → HAPS), as in the paper (see docs/channel-model.md).
    """

    serving_node: Column("int64", ge=NO_NODE, description="(M,) node code; NO_NODE = outage or not flying.")
    serving_distance_m: Column("float64", nullable=True, ge=0, description="(M,) null without a serving node.")
    sinr_db: Column("float64", nullable=True, description="(M,) null without a serving node.")
    rate_bps: Column("float64", ge=0, description="(M,)")
    weighted_rate_bps: Column("float64", description="(M,)")
    handover: Column("bool", description="(M,)")
    handover_count: Column("int64", ge=0, description="(M,)")
    loads: Column("int64", ge=0, description="(B+1,) UAVs per node: BSs 0..B-1 then the HAPS.")
    haps_load_bps: float = Field(ge=0, description="ℓ: aggregate rate carried by the HAPS.")
    haps_capacity_bps: float = Field(gt=0, description="C_max.")
    offloaded: Column("int64", ge=0) = Field(
        default_factory=_no_uavs, description="UAVs the HAPS has offloaded and not recalled."
    )
    denials: list[Denial] = Field(default_factory=list)
    outage: Column("int64", ge=0) = Field(default_factory=_no_uavs, description="Active UAVs with no serving node.")
    over_quota: int = Field(
        default=0, ge=0, description="UAVs attached beyond Q_c (full_node_policy soft_quota): Σ_c max(0, n_c − Q_c)."
    )
    serving_sector: Column("int64", ge=NO_SECTOR) | None = Field(
        default=None, description=f"(M,) sector index of the serving BS ({NO_SECTOR} on the HAPS or unserved)."
    )
    best_sinr_db_per_bs: Column("float64", None) | None = Field(
        default=None, description="(M, B) best-sector SINR per BS, for agents that choose a handover target."
    )
    haps_sinr_db: Column("float64") | None = Field(
        default=None,
        description="(M,) SNR each UAV's HAPS link has now (on the HAPS) or would have as its next user, dB.",
    )

    @model_validator(mode="after")
    def _columns_align(self) -> NetworkState:
        m = len(self.serving_node)
        for name in NETWORK_COLUMNS + OPTIONAL_NETWORK_COLUMNS:
            col = getattr(self, name)
            if col is not None and len(col) != m:
                raise ValueError(f"{name} has {len(col)} rows for {m} UAVs")
        return self


class ChannelReset(TickMessage):
    """Reset the channel's per-episode state (tick = 0)."""

    n_uavs: int = Field(ge=1)
    seed: int = Field(description="Seeds fading, shadowing and LoS draws for the whole episode.")
    config: ChannelConfig = Field(default_factory=ChannelConfig)


class ChannelInfo(TickMessage):
    """The static network geometry of an episode, for the recorder and the agents."""

    bs_positions_m: list[Vec3]
    bs_sector_azimuth_deg: list[list[float]]
    haps_position_m: Vec3
    haps_capacity_bps: float
    quota_per_node: int
    bs_bandwidth_hz: float = Field(default=20e6, gt=0, description="Bandwidth of each TBS carrier.")
    haps_bandwidth_hz: float = Field(default=20e6, gt=0, description="B_HAPS.")
    association_mode: str = Field(default="controlled", description="controlled or greedy (ablation).")


class ErrorReply(Model):
    """A request that could not be served: what was wrong, so the caller can fix it."""

    error: str = Field(description="Short machine-readable error code, e.g. 'invalid_request'.")
    detail: str = Field(description="Human-readable: which field and why.")
