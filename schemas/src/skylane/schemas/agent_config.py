"""Agent settings (part of the scenario): backends per tier, memory, DDQN, rewards."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from .base import Model
from .joint_config import JointPolicyConfig, MotionSelector


class BackendKind(str, Enum):
    rule = "rule"
    ollama = "ollama"
    openai = "openai"


class OllamaApi(str, Enum):
    generate = "generate"  # /api/generate: enforces `format` even with think=False (ollama#14645)
    chat = "chat"  # /api/chat: with Qwen 3.5 and think=False the schema is silently ignored


class OpenAiResponseFormat(str, Enum):
    json_schema = "json_schema"  # {"type": "json_schema", "json_schema": {...}}: vLLM, SGLang, Ollama /v1
    json_object = "json_object"  # {"type": "json_object", "schema": {...}}: llama-cpp-python's server


class AnswerStyle(str, Enum):
    full = "full"  # UAV: the directive menu (manoeuvre, speed, altitude, lane) + rationale; HAPS: + rationale
    compact = "compact"  # UAV: one intent name of skylane.schemas.intents; HAPS: action + ids, no free text


class ReplayMode(str, Enum):
    off = "off"
    record = "record"  # ask the model, write every exchange to replay_dir
    replay = "replay"  # answer from replay_dir only: no model calls, a missing exchange is an error
    replay_or_live = "replay_or_live"  # answer from replay_dir; a missing exchange asks the model and is recorded


class LlmConfig(Model):
    """One tier's policy backend. ``rule`` needs no model; the others talk to a server.

    The LLM backends validate every answer; an invalid, refused, late or unreachable answer gets one
    bounded retry, then the tier's rule decision (kind ``fallback``). See docs/llm.md.
    """

    backend: BackendKind = BackendKind.rule
    model: str = Field(default="qwen3.5:9b", description="Model name on the server.")
    base_url: str | None = Field(
        default=None,
        description="Server URL; default per backend (ollama: $OLLAMA_HOST or http://127.0.0.1:11434, "
        "openai: http://127.0.0.1:8000/v1).",
    )
    api_key_env: str = Field(default="SKYLANE_LLM_API_KEY", description="Environment variable holding the API key.")
    temperature: float = Field(default=0.0, ge=0, le=2)
    seed: int | None = None
    num_predict: int = Field(default=160, ge=1, description="Max generated tokens.")
    num_ctx: int = Field(default=4096, ge=256)
    keep_alive: str = "10m"
    timeout_s: float = Field(default=30.0, gt=0, description="Per-request timeout (always set).")
    max_retries: int = Field(default=1, ge=0, le=3, description="Bounded retries after an invalid answer.")
    max_concurrency: int = Field(default=8, ge=1, description="UAV decisions of one LLM tick in flight at once.")
    cache: bool = Field(default=True, description="Serve identical (model, prompt, options) from cache at T=0.")
    cache_size: int = Field(default=4096, ge=1)
    log_prompts: bool = True
    prompt_version: str = Field(
        default="v3",
        pattern=r"^[A-Za-z0-9_.-]{1,32}$",
        description="prompts/<version>/: v3 (default: the fewest uncached tokens), v2 (plain words), v1 (the layout "
        "earlier results were recorded with; full answers only). docs/llm.md.",
    )
    ollama_api: OllamaApi = OllamaApi.generate
    openai_response_format: OpenAiResponseFormat = OpenAiResponseFormat.json_schema
    rationale_max_chars: int = Field(
        default=80, ge=0, le=200, description="Bound on free text in the LLM's schema (cut answers are invalid)."
    )
    answer_style: AnswerStyle = Field(
        default=AnswerStyle.compact,
        description="compact (default): an intent name (UAV) / action + ids (HAPS), no free text (reflections keep "
        "theirs); full: directive menu + rationale. compact needs a prompt version with an intent menu (v2, v3); "
        "with prompt_version v1 the default is full.",
    )
    replay: ReplayMode = Field(
        default=ReplayMode.off, description="Replay cache of model exchanges in replay_dir (docs/llm.md)."
    )
    replay_dir: str | None = Field(
        default=None, description="Directory of the replay cache: one JSONL file per policy (tier, episode, host)."
    )
    preflight_timeout_s: float = Field(
        default=5.0,
        gt=0,
        description="Seconds the episode set-up waits for the server's model check (below the sim's 10 s "
        "set-up requests to haps-meta and the hosts, so a hanging server is refused with its message).",
    )

    @model_validator(mode="before")
    @classmethod
    def _v1_answers_in_full(cls, data: object) -> object:
        """Prompts v1 offer the full directive menu only: there answer_style defaults to full."""
        if isinstance(data, dict) and data.get("prompt_version") == "v1" and "answer_style" not in data:
            return {**data, "answer_style": AnswerStyle.full}
        return data

    @model_validator(mode="after")
    def _replay_needs_dir(self) -> LlmConfig:
        if self.replay is not ReplayMode.off and not self.replay_dir:
            raise ValueError(f"replay={self.replay.value!r} needs replay_dir (a directory for the exchanges)")
        return self


class TeleSelector(str, Enum):
    ddqn = "ddqn"
    greedy = "greedy"  # hand over to the best-SINR BS when it beats the serving link by the hysteresis
    stay = "stay"
    # the actions come from outside the host: an RL environment's step() (skylane.lab.env); only an
    # in-process host with an environment attached accepts it, a service host refuses the episode
    external = "external"


class AgentConfig(Model):
    edge: LlmConfig = Field(default_factory=LlmConfig)
    tele_selector: TeleSelector = TeleSelector.ddqn
    ddqn_checkpoint: str | None = Field(
        default="default", description="'default' = the committed checkpoint; a path; None = untrained."
    )
    ddqn_train: bool = Field(
        default=False,
        description="Update the episode's learned policy online (Algorithm 2): the tele DDQN, or the joint policy "
        "under motion_selector joint; it starts from its checkpoint in every episode (episodes stay independent).",
    )
    ddqn_shared: bool = Field(default=True, description="One network for all UAVs of a host (else per UAV).")
    motion_selector: MotionSelector = Field(
        default=MotionSelector.directive,
        description="directive: the edge policy's directives fly the UAVs (the framework); joint: the learned "
        "policy agents.joint picks intent × tele action per UAV (the learned baselines; tele_selector unused).",
    )
    decoder_gains: dict[str, float] = Field(
        default_factory=dict,
        description="Overrides of the motion decoder G's gains by name: fields of skylane.uav_agent.decoder."
        "DecoderGains (each documented there, its unit in its name), e.g. {lookahead_m: 60}; a name it does not "
        "have refuses the episode at assignment. Empty: the tuned defaults.",
    )
    joint: JointPolicyConfig = Field(
        default_factory=JointPolicyConfig, description="The joint policy of motion_selector joint."
    )
    memory: bool = Field(default=True, description="Ablation 'w/o memory prompt' when False.")
    memory_k: int = Field(default=5, ge=1, le=50)
    memory_fresh: bool = Field(default=False, description="Start from empty pools instead of accumulated memory.")
    llm_period_ticks: int = Field(default=20, ge=1, description="T_LLM / T_fast.")
    decision_deadline_s: float = Field(
        default=2.0, gt=0, description="Lockstep: deadline for a host's actions on a plain tick, seconds."
    )
    llm_decision_deadline_s: float = Field(
        default=120.0,
        gt=0,
        description="Lockstep: deadline on LLM/HAPS ticks, when directives are refreshed (model latency), seconds.",
    )
    max_fallback_share: float = Field(
        default=0.1,
        ge=0,
        le=1,
        description="Share (0..1) of a tier's directives that may come from the policy's safe fallback (invalid, "
        "refused, late or unreachable model) before the episode is marked degraded (docs/reliability.md).",
    )


class HapsConfig(Model):
    enabled: bool = Field(default=True, description="False = ablation 'w/o meta-controller' (greedy association).")
    llm: LlmConfig = Field(default_factory=lambda: LlmConfig(model="qwen3.5:122b"))
    period_ticks: int = Field(default=100, ge=1, description="T_HAPS / T_fast.")
    memory: bool = True
    memory_k: int = Field(default=5, ge=1, le=50)
    decision_deadline_s: float = Field(default=120.0, gt=0, description="Lockstep: deadline for a directive, s.")
    reflection_threshold: float = Field(
        default=-10.0, description="R_HAPS below this triggers a reflection (the HAPS tier's ρ_thresh)."
    )


class TransportProgress(str, Enum):
    """The progress factor P that R_tran's α1 multiplies (docs/metrics.md, "The reward vector")."""

    # P = clip(1 − d/L, 0, 1): d the distance to the target (m), L the mission's straight-line length
    # origin → target (m); 0 at the origin, 1 at the target, linear in between (a deviation from the paper)
    normalised = "normalised"
    # P = exp(−d) with d in metres: the paper's literal term, ≈ 0 until the last few metres (exp(−10) ≈ 4.5e-5)
    paper_exp = "paper_exp"


class RewardConfig(Model):
    alpha: tuple[float, float, float] = Field(default=(1.0, 0.1, 0.2), description="α1..α3 of R_tran.")
    transport_progress: TransportProgress = Field(
        default=TransportProgress.normalised,
        description="R_tran's progress factor (dimensionless, in [0, 1]): 'normalised' = clip(1 − d/L, 0, 1) with d "
        "the distance to the target and L the mission's straight-line length (m), varying over the whole mission; "
        "'paper_exp' = exp(−d / 1 m), the paper's form, ≈ 0 beyond ~10 m from the target.",
    )
    rpm_scale: float = Field(default=1e-4, gt=0, description="RPMs are scaled by this before ‖a_mot‖² (documented).")
    rate_scale_bps: float = Field(default=1e6, gt=0, description="R_tele is WR in units of this (Mb/s).")
    rho_crash: float = -100.0
    rho_thresh: float = -10.0
    beta_ho: float = Field(default=1.0, ge=0, description="C_HO severity β.")
    weights: tuple[float, float, float, float] = Field(
        default=(1.0, 1.0, 1.0, 1.0),
        description="w of reflection: both UAV-tier reasoners' scalar reward w·R over the reward vector R = "
        "[R_tran (dimensionless), R_tele (Mb/s: WR / rate_scale_bps), −C_safe (rho_crash per collision), −C_HO "
        "(−beta_ho per handover)]; w·R < rho_thresh triggers a reflection, and the rule reasoner ranks retrieved "
        "cases by it. Dimensionless weights, one per component.",
    )
    tele_weights: tuple[float, float, float, float] = Field(
        default=(0.0, 1.0, 0.0, 1.0),
        description="w_tele of the tele DDQN's scalar reward w_tele·R (same R and units as weights): R_tele − C_HO "
        "by default (the motion terms do not depend on the tele action and would only add variance). The "
        "default of DdqnConfig.reward_weights: a DDQN created for an episode (agents.ddqn_checkpoint null) and "
        "the one `skylane lab train tele-ddqn` trains learn with it; a checkpoint keeps the w_tele it was "
        "trained with.",
    )
    eta: tuple[float, float, float] = Field(default=(1.0, 50.0, 5.0), description="η1..η3 of R_HAPS.")
