"""Network side: tele actions, per-link state, loads, the network state of one tick."""

from __future__ import annotations

from enum import Enum

from pydantic import ConfigDict, Field, model_validator

from .base import Model, NodeId, TickMessage, UavId, Vec3
from .channel_config import ChannelConfig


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


class ChannelStepRequest(TickMessage):
    """Per-tick request to the channel: positions at tick k and the tele actions decided at k-1."""

    positions_m: list[Vec3]
    tele_actions: list[TeleAction] | None = Field(
        default=None, description="One per UAV (decided at k-1); None on the first tick."
    )
    active: list[bool] | None = Field(default=None, description="Inactive UAVs hold no association.")


class NetworkState(TickMessage):
    """Network state at tick k. Arrays are per UAV unless named per node.

    ``loads`` lists the number of UAVs per node: index 0..B-1 for the BSs, index B for the HAPS.
    Direction of each rate: BS links are downlink (BS → UAV), the HAPS link is uplink (UAV → HAPS),
    as in the paper (see docs/channel-model.md).
    """

    serving_node: list[NodeId | None]
    serving_distance_m: list[float | None]
    sinr_db: list[float | None]
    rate_bps: list[float]
    weighted_rate_bps: list[float]
    handover: list[bool]
    handover_count: list[int]
    loads: list[int] = Field(description="UAVs per node: BSs 0..B-1 then the HAPS.")
    haps_load_bps: float = Field(ge=0, description="ℓ: aggregate rate carried by the HAPS.")
    haps_capacity_bps: float = Field(gt=0, description="C_max.")
    offloaded: list[UavId] = Field(default_factory=list, description="UAVs the HAPS has offloaded and not recalled.")
    denials: list[Denial] = Field(default_factory=list)
    outage: list[UavId] = Field(default_factory=list, description="Active UAVs with no serving node.")
    over_quota: int = Field(
        default=0, ge=0, description="UAVs attached beyond Q_c (full_node_policy soft_quota): Σ_c max(0, n_c − Q_c)."
    )
    serving_sector: list[int | None] | None = Field(
        default=None, description="Sector index of the serving BS (None on the HAPS or unserved)."
    )
    best_sinr_db_per_bs: list[list[float]] | None = Field(
        default=None, description="(M, B) best-sector SINR per BS, for agents that choose a handover target."
    )
    haps_sinr_db: list[float] | None = Field(
        default=None,
        description="(M,) SNR each UAV's HAPS link has now (on the HAPS) or would have as its next user, dB.",
    )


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
