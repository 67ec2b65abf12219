"""UAV edge agent: semantic directive, action, reward vector, reflection."""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from .base import SCHEMA_VERSION, Model, TickColumns, TickMessage, UavId, Vec3, Vec4
from .columns import Column
from .network import TeleAction, TeleKindColumn, TeleTargetColumn, check_tele_columns
from .nodes import NO_NODE
from .scenario import ScenarioConfig
from .world import DroneModel, Neighbour, UavObservation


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
    directive_source: str = Field(
        default="", description="rule / ollama / openai / fallback when the directive was refreshed."
    )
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


Row3 = Column("float64", 3)
Row4 = Column("float64", 4)
_NULL_RATE = Column("float64", nullable=True, ge=0, description="(n,) null without a serving link.")


def _ints() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


def _rows(width: int) -> Callable[[], np.ndarray]:
    return lambda: np.zeros((0, width))


#: ObservationBatch's array columns with one row per UAV (named as the UavObservation field they hold), and
#: those that may be absent as a whole.
OBSERVATION_COLUMNS: tuple[str, ...] = (
    "position_m",
    "velocity_mps",
    "euler_rad",
    "angular_velocity_radps",
    "rpm",
    "target_m",
    "serving_node",
    "serving_distance_m",
    "sinr_db",
    "rate_bps",
    "weighted_rate_bps",
)
OPTIONAL_OBSERVATION_COLUMNS: tuple[str, ...] = ("haps_directive", "last_reward", "best_sinr_db_per_bs", "haps_sinr_db")


class ObservationBatch(TickColumns):
    """Lockstep: one request per agent host per tick with the partial observations of its UAVs, as columns.

    Row j of every per-UAV column belongs to UAV ``uav_ids[j]``, and together the rows carry exactly what
    that UAV's :class:`UavObservation` holds (``observation(j)`` builds it) plus its modem's measurements
    (:class:`TeleHints`). Array columns (:mod:`.columns`): the sim fills them from its arrays and the host
    computes on them, with no conversion in one process and one JSON encode/decode across processes.
    Serving nodes are node codes (:mod:`.nodes`).
    """

    uav_ids: list[UavId]
    position_m: Row3
    velocity_mps: Row3
    euler_rad: Row3
    angular_velocity_radps: Row3
    rpm: Row4
    target_m: Row3 = Field(description="Each UAV's mission destination.")
    neighbour_offsets: Column("int64", ge=0) = Field(
        description="(n+1,): UAV j's neighbours are entries neighbour_offsets[j]:neighbour_offsets[j+1] "
        "of the neighbour_* columns."
    )
    neighbour_ids: Column("int64", ge=0) = Field(default_factory=_ints)
    neighbour_rel_position_m: Row3 = Field(default_factory=_rows(3), description="Neighbour − observer.")
    neighbour_rel_velocity_mps: Row3 = Field(default_factory=_rows(3))
    serving_node: Column("int64", ge=NO_NODE) = Field(description=f"Node code; {NO_NODE} = outage (no node).")
    serving_distance_m: _NULL_RATE
    sinr_db: Column("float64", nullable=True)
    rate_bps: _NULL_RATE
    weighted_rate_bps: Column("float64", nullable=True)
    haps_directive: list[Literal["offload", "recall"] | None] | None = Field(
        default=None, description="Per UAV: the HAPS directive of this HAPS tick if it names the UAV (None: none)."
    )
    last_reward: Row4 | None = Field(
        default=None, description="Per UAV: reward vector of the previous tick [R_tran, R_tele, -C_safe, -C_HO]."
    )
    llm_tick: bool = Field(default=False, description="True when the semantic directives must be refreshed now.")
    haps_tick: bool = False
    best_sinr_db_per_bs: Column("float64", None) | None = Field(
        default=None, description="Per UAV (B,): TeleHints.best_sinr_db_per_bs (None: no hints in this batch)."
    )
    haps_sinr_db: Column("float64", nullable=True) | None = Field(
        default=None, description="Per UAV: TeleHints.haps_sinr_db."
    )
    node_loads: Column("int64", ge=0) | None = Field(
        default=None, description="(B+1,) UAVs per node as broadcast to every UAV: BSs 0..B-1, then HAPS."
    )
    final_uav_ids: list[UavId] = Field(
        default_factory=list,
        description="UAVs of this host that stopped flying after the previous tick (mission complete, crash, "
        "left the airspace, or the episode's end): no observation and no action for them, only the reward of "
        "their last tick in final_rewards. At the end of an episode a batch may carry only these.",
    )
    final_rewards: Row4 = Field(
        default_factory=_rows(4), description="Per final UAV: the reward vector of its last tick, as last_reward."
    )

    @property
    def n(self) -> int:
        return len(self.uav_ids)

    @property
    def observations(self) -> list[UavObservation]:
        """Every row as a :class:`UavObservation` (for clients and tests; the host reads the columns)."""
        return [self.observation(j) for j in range(self.n)]

    @property
    def has_hints(self) -> bool:
        return self.best_sinr_db_per_bs is not None

    @model_validator(mode="after")
    def _columns_align(self) -> ObservationBatch:
        n = len(self.uav_ids)
        if len(set(self.uav_ids)) != n:
            raise ValueError("a UAV appears twice in the observation batch")
        for name in OBSERVATION_COLUMNS + OPTIONAL_OBSERVATION_COLUMNS:
            col = getattr(self, name)
            if col is not None and len(col) != n:
                raise ValueError(f"{name} has {len(col)} rows for {n} UAVs")
        off = self.neighbour_offsets
        p = len(self.neighbour_ids)
        if len(off) != n + 1 or off[0] != 0 or off[-1] != p or (n and (off[1:] < off[:-1]).any()):
            raise ValueError(f"neighbour_offsets must rise from 0 to {p} in {n + 1} entries")
        if len(self.neighbour_rel_position_m) != p or len(self.neighbour_rel_velocity_mps) != p:
            raise ValueError(f"neighbour columns must all have {p} rows")
        if (self.haps_sinr_db is None) != (self.best_sinr_db_per_bs is None):
            raise ValueError("best_sinr_db_per_bs and haps_sinr_db come together (the modem's hints)")
        if len(self.final_rewards) != len(self.final_uav_ids):
            raise ValueError(f"{len(self.final_rewards)} final rewards for {len(self.final_uav_ids)} final UAVs")
        if set(self.final_uav_ids) & set(self.uav_ids):
            raise ValueError("a final UAV cannot also have an observation in the same batch")
        return self

    def observation(self, j: int) -> UavObservation:
        """Row j as the UAV's own :class:`UavObservation` (what its policy and memory see)."""
        a, b = int(self.neighbour_offsets[j]), int(self.neighbour_offsets[j + 1])
        neighbours = [
            Neighbour.model_construct(uav_id=i, rel_position_m=tuple(p), rel_velocity_mps=tuple(v))
            for i, p, v in zip(
                self.neighbour_ids[a:b].tolist(),
                self.neighbour_rel_position_m[a:b].tolist(),
                self.neighbour_rel_velocity_mps[a:b].tolist(),
                strict=True,
            )
        ]
        node = int(self.serving_node[j])
        return UavObservation.model_construct(
            schema_version=SCHEMA_VERSION,
            episode_id=self.episode_id,
            tick=self.tick,
            uav_id=self.uav_ids[j],
            position_m=tuple(self.position_m[j].tolist()),
            velocity_mps=tuple(self.velocity_mps[j].tolist()),
            euler_rad=tuple(self.euler_rad[j].tolist()),
            angular_velocity_radps=tuple(self.angular_velocity_radps[j].tolist()),
            rpm=tuple(self.rpm[j].tolist()),
            neighbours=neighbours,
            target_m=tuple(self.target_m[j].tolist()),
            serving_node=None if node == NO_NODE else node,
            serving_distance_m=_opt(self.serving_distance_m[j]),
            sinr_db=_opt(self.sinr_db[j]),
            rate_bps=_opt(self.rate_bps[j]),
            weighted_rate_bps=_opt(self.weighted_rate_bps[j]),
            haps_directive=self.haps_directive[j] if self.haps_directive is not None else None,
            last_reward=self.last_reward[j].tolist() if self.last_reward is not None else None,
            llm_tick=self.llm_tick,
            haps_tick=self.haps_tick,
        )

    def hints(self, j: int) -> TeleHints | None:
        if self.best_sinr_db_per_bs is None or self.haps_sinr_db is None:
            return None
        return TeleHints(
            best_sinr_db_per_bs=self.best_sinr_db_per_bs[j].tolist(),
            haps_sinr_db=_opt(self.haps_sinr_db[j]),
            node_loads=self.node_loads.tolist() if self.node_loads is not None else [],
        )

    @classmethod
    def of(cls, observations: list[UavObservation], hints: list[TeleHints] | None = None, **fields) -> ObservationBatch:
        """The batch of these observations (one tick of one episode), validated: for clients and tests."""
        if not observations:
            raise ValueError("an observation batch needs at least one observation")
        o0 = observations[0]
        if hints is not None and len(hints) != len(observations):
            raise ValueError(f"{len(hints)} tele hints for {len(observations)} observations")
        offsets = [0]
        for o in observations:
            offsets.append(offsets[-1] + len(o.neighbours))
        nbs = [nb for o in observations for nb in o.neighbours]

        def col(name: str) -> list:
            return [getattr(o, name) for o in observations]

        def opt(name: str) -> list | None:
            c = col(name)
            return None if all(v is None for v in c) else c

        data = {
            "episode_id": o0.episode_id,
            "tick": o0.tick,
            "uav_ids": col("uav_id"),
            **{k: col(k) for k in OBSERVATION_COLUMNS},
            "serving_node": [NO_NODE if v is None else v for v in col("serving_node")],
            "neighbour_offsets": offsets,
            "neighbour_ids": [nb.uav_id for nb in nbs],
            "neighbour_rel_position_m": [nb.rel_position_m for nb in nbs],
            "neighbour_rel_velocity_mps": [nb.rel_velocity_mps for nb in nbs],
            "haps_directive": opt("haps_directive"),
            "last_reward": opt("last_reward"),
            "llm_tick": any(o.llm_tick for o in observations),
            "haps_tick": any(o.haps_tick for o in observations),
        }
        if hints is not None:
            data["best_sinr_db_per_bs"] = [h.best_sinr_db_per_bs for h in hints]
            data["haps_sinr_db"] = [h.haps_sinr_db for h in hints]
            data["node_loads"] = hints[0].node_loads
        return cls.model_validate({**data, **fields})


def _opt(x: float) -> float | None:
    """One entry of a nullable float column as the object field holds it: NaN → None."""
    return None if x != x else float(x)


class DirectiveChange(Model):
    """A UAV whose semantic directive was refreshed this tick, and by what."""

    uav_id: UavId
    directive: SemanticDirective
    source: str = Field(default="rule", description="rule / ollama / openai / fallback.")
    decision_latency_s: float = Field(default=0.0, ge=0)


class ActionBatch(TickColumns):
    """A host's answer to an :class:`ObservationBatch`: a^m_t = [a_mot, a_tele] per UAV, as array columns.

    The tele action of UAV ``uav_ids[j]`` is row j of (``tele_kind``, ``tele_target``): the codes of
    :data:`~.network.TELE_CODE`, the target BS for a handover and NO_NODE otherwise."""

    uav_ids: list[UavId]
    rpm: Row4 = Field(description="Per UAV: the four rotor RPMs of the motion decoder G.")
    tele_kind: TeleKindColumn = Field(description="Per UAV: the tele kind (0 stay, 1 handover, 2 request HAPS).")
    tele_target: TeleTargetColumn = Field(description="Per UAV: the handover target BS, else NO_NODE.")
    directives: list[DirectiveChange] = Field(default_factory=list, description="Directives refreshed this tick.")
    reflections: list[Reflection] = Field(default_factory=list)
    exchanges: list[LlmExchange] = Field(default_factory=list)
    outcomes: dict[str, int] = Field(
        default_factory=dict, description="Directives decided in this batch by outcome kind (rule/valid/fallback/...)."
    )
    memory_unavailable: int = Field(
        default=0,
        ge=0,
        description="Directives of this batch decided without memories because the memory request failed or "
        "passed its deadline (the uav-agent's memory_timeout_s); counted in metrics.json memory_unavailable.",
    )
    decision_latency_s: float = Field(default=0.0, ge=0, description="Wall time the host spent on this batch.")

    @model_validator(mode="after")
    def _columns_align(self) -> ActionBatch:
        n = len(self.uav_ids)
        if len(self.rpm) != n:
            raise ValueError(f"rpm has {len(self.rpm)} rows for {n} UAVs")
        check_tele_columns(self.tele_kind, self.tele_target, n)
        return self

    @classmethod
    def empty(cls, episode_id: str, tick: int, **fields) -> ActionBatch:
        """An answer with no actions (a batch that carried only final rewards)."""
        z = np.zeros(0, dtype=np.int64)
        return cls(
            episode_id=episode_id, tick=tick, uav_ids=[], rpm=np.zeros((0, 4)), tele_kind=z.astype(np.int8),
            tele_target=z, **fields,
        )  # fmt: skip

    @property
    def tele(self) -> list[TeleAction]:
        """Every row's tele action as a :class:`TeleAction` (for clients and tests)."""
        return [
            TeleAction.of_codes(k, t) for k, t in zip(self.tele_kind.tolist(), self.tele_target.tolist(), strict=True)
        ]

    @property
    def actions(self) -> list[UavAction]:
        """Every row as a :class:`UavAction` (for clients and tests; the sim reads the columns)."""
        changed = {c.uav_id: c for c in self.directives}
        return [self.action(j, changed) for j in range(len(self.uav_ids))]

    def action(self, j: int, changed: dict[int, DirectiveChange] | None = None) -> UavAction:
        """Row j as one :class:`UavAction` (``changed``: the directives by UAV, if the caller has them)."""
        u = self.uav_ids[j]
        d = (changed if changed is not None else {c.uav_id: c for c in self.directives}).get(u)
        return UavAction(
            episode_id=self.episode_id,
            tick=self.tick,
            uav_id=u,
            rpm=tuple(self.rpm[j].tolist()),
            tele=TeleAction.of_codes(int(self.tele_kind[j]), int(self.tele_target[j])),
            directive=d.directive if d else None,
            directive_source=d.source if d else "",
            decision_latency_s=d.decision_latency_s if d else 0.0,
        )
