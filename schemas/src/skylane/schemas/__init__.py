"""Skylane's message contract: pydantic v2 models (the source of truth) and Zenoh key expressions."""

from . import columns, keys, nodes
from .agent import (
    ActionBatch,
    AgentAssignment,
    DirectiveChange,
    LlmExchange,
    Maneuver,
    ObservationBatch,
    Reflection,
    RewardVector,
    SemanticDirective,
    TeleHints,
    UavAction,
)
from .agent_config import (
    AgentConfig,
    AnswerStyle,
    BackendKind,
    HapsConfig,
    LlmConfig,
    ReplayMode,
    RewardConfig,
    TeleSelector,
)
from .base import SCHEMA_VERSION, TICK_SCHEMA_VERSION, EpisodeMessage, Message, Model, TickColumns, TickMessage
from .channel_config import AerialScenario, ChannelConfig, FullNodePolicy, LosMode
from .episode import EpisodeAck, EpisodeQuery, EpisodeStart, EpisodeState, EpisodeStatus, EpisodeStop, TickRequest
from .haps import HapsActionKind, HapsDecision, HapsDirective, HapsMetaObservation, HapsUserState
from .health import HealthQuery, HealthReport, HealthStatus
from .memory import (
    MemoryEntry,
    MemoryHit,
    MemoryInsert,
    MemoryInsertReply,
    MemoryPoolReply,
    MemoryPoolRequest,
    MemoryQuery,
    MemoryRecord,
    MemoryResult,
)
from .network import (
    ChannelInfo,
    ChannelReset,
    ChannelStepRequest,
    Denial,
    DenialReason,
    ErrorReply,
    NetworkState,
    TeleAction,
    TeleKind,
)
from .scenario import EpisodeMode, ScenarioConfig
from .sim_config import Mission, NoFlyZone, PhysicsBackend, SimConfig
from .world import DroneModel, Neighbour, UavKinematics, UavObservation, WorldState

__all__ = [name for name in dir() if not name.startswith("_")]
