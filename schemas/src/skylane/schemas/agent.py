"""UAV edge agent: semantic directive, action, reward vector, reflection."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from .base import Model, TickMessage, UavId, Vec3, Vec4
from .network import TeleAction
from .scenario import ScenarioConfig
from .world import DroneModel, UavObservation


class Maneuver(str, Enum):
    """What the motion decoder G should fly."""

    cruise = "cruise"  # toward the mission target at speed_mps, holding the altitude band
    climb = "climb"  # gain altitude_change_m (or to the band's top) while cruising slowly
    descend = "descend"
    lane_change_left = "lane_change_left"  # lateral offset of lane_offset_m, left of the track
    lane_change_right = "lane_change_right"
    hold = "hold"  # hover at the current position
    waypoint = "waypoint"  # fly to waypoint_m


class SemanticDirective(Model):
    """The edge LLM's output (a^sem): a high-level flight intent the decoder turns into RPMs.

    This is also the JSON schema given to an LLM as its structured output format, so every
    field is bounded.
    """

    maneuver: Maneuver
    speed_mps: float = Field(default=10.0, ge=0.0, le=20.0, description="Horizontal speed to hold.")
    altitude_change_m: float = Field(default=0.0, ge=-50.0, le=50.0, description="For climb/descend.")
    lane_offset_m: float = Field(default=0.0, ge=0.0, le=30.0, description="For lane changes.")
    waypoint_m: Vec3 | None = Field(default=None, description="For 'waypoint'.")
    rationale: str = Field(default="", max_length=200)


class RewardVector(Model):
    """The paper's per-UAV vector reward [R_tran, R_tele, −C_safe, −C_HO] (signs as listed)."""

    r_tran: float
    r_tele: float
    neg_c_safe: float = Field(le=0)
    neg_c_ho: float = Field(le=0)

    def as_list(self) -> list[float]:
        return [self.r_tran, self.r_tele, self.neg_c_safe, self.neg_c_ho]


class UavAction(TickMessage):
    """a^m_t = [a_mot, a_tele]: four rotor RPMs and a tele action."""

    uav_id: UavId
    rpm: Vec4
    tele: TeleAction = Field(default_factory=TeleAction)
    directive: SemanticDirective | None = Field(default=None, description="Set when the directive was refreshed.")
    directive_source: str = Field(default="rule", description="rule / ollama / openai / fallback.")
    decision_latency_s: float = Field(default=0.0, ge=0)


class Reflection(TickMessage):
    """A correction note written when w·R < ρ_thresh (the paper's cognitive reflection)."""

    tier: str = Field(description="'uav' or 'haps'.")
    agent_id: str
    scalar_reward: float
    note: str = Field(max_length=600)
    source: str = "rule"


class LlmExchange(TickMessage):
    """One prompt/answer pair, for logging and the recorder."""

    tier: str
    agent_id: str
    backend: str
    model: str
    prompt: str
    answer: str
    outcome: str = Field(description="valid / retried / fallback / cached.")
    latency_s: float = Field(ge=0)


class AgentAssignment(TickMessage):
    """Sim → agent host at episode start (or on reassignment mid-episode): which UAVs it flies, and how."""

    host_id: str
    uav_ids: list[UavId]
    drone: DroneModel
    targets_m: list[Vec3] = Field(description="Mission targets of the assigned UAVs, same order as uav_ids.")
    n_bs: int = Field(ge=0)
    scenario: ScenarioConfig


class TeleHints(Model):
    """What one UAV's modem measures besides its serving link: the inputs of the tele selector (DDQN/greedy).

    A real UE reports neighbour-cell measurements and decodes broadcast load information, so this is
    still that UAV's own partial view, not the global state.
    """

    best_sinr_db_per_bs: list[float] = Field(description="(B,) best-sector SINR this UAV would get from each BS.")
    haps_sinr_db: float | None = Field(default=None, description="SINR of this UAV's HAPS link if it joined now.")
    node_loads: list[int] = Field(default_factory=list, description="(B+1,) UAVs per node: BSs 0..B-1, then HAPS.")


class ObservationBatch(TickMessage):
    """Lockstep: one request per agent host per tick carrying the observations of its UAVs."""

    observations: list[UavObservation]
    tele_hints: list[TeleHints] | None = Field(
        default=None, description="One per observation, same order (None: the selector sees only the serving link)."
    )

    @model_validator(mode="after")
    def _hints_align(self) -> ObservationBatch:
        if self.tele_hints is not None and len(self.tele_hints) != len(self.observations):
            raise ValueError(f"tele_hints has {len(self.tele_hints)} entries for {len(self.observations)} observations")
        return self


class ActionBatch(TickMessage):
    actions: list[UavAction]
    reflections: list[Reflection] = Field(default_factory=list)
    exchanges: list[LlmExchange] = Field(default_factory=list)
    outcomes: dict[str, int] = Field(
        default_factory=dict, description="Directives decided in this batch by outcome kind (rule/valid/fallback/...)."
    )
    decision_latency_s: float = Field(default=0.0, ge=0, description="Wall time the host spent on this batch.")
