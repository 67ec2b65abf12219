"""A PettingZoo Parallel environment over the real closed loop (docs/env.md).

``reset()`` starts a real episode on the in-process stack (memory-store, channel, haps-meta, uav-agent and
sim on one bus session, the same service classes as ``make demo``), started over the bus with an
``EpisodeStart`` like ``skylane episode run``; the sim's episode runner drives it in its own thread as
always. The scenario's tele selector is ``external``: on every tick the agent host computes each UAV's
tele state s = f(o, a_mot, hints) and hands it here (:class:`~skylane.uav_agent.tele.ExternalSelector`);
``step()`` gives the actions back and the runner goes on. Motion stays with the host (directives from the
configured edge backend, the motion decoder G), exactly as in an episode. No second simulator.

Agents ``uav-<i>``. Observation: s, float32 (tele_state_dim(B),). Action: Discrete(2 + B), 0 = stay,
1..B = handover to BS b−1, B+1 = request HAPS (``tele_state.action_table``); the allowed ones are in
``infos[agent]["action_mask"]``. ``step(a_k)`` returns s_{k+1} and the reward of tick k, w·R (w from
:class:`EnvConfig`), with the vector R = [R_tran, R_tele, −C_safe, −C_HO] in ``infos[agent]["reward_vector"]``.

``EnvConfig.action_space = "joint"``: the policy flies the UAVs too. Observation: the joint state
(``joint_state.joint_state_dim(B)``), action: Discrete(N_INTENTS · (B + 2)), a = intent · (B + 2) + tele
(``skylane.schemas.intents``), every tick; the host hands a changed intent to the motion decoder G (the
host's joint path, ``agents.joint.algorithm: external``). ``EnvConfig.vector_reward``: the rewards are the
float32 vectors R themselves (MOMAland's multi-objective contract, ``reward_space``).
"""

from __future__ import annotations

import operator
import queue
import shutil
import tempfile
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from skylane.bus import BusError
from skylane.schemas import (
    EpisodeAck,
    EpisodeMode,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    ScenarioConfig,
    TeleSelector,
    keys,
    scenarios,
)

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # an optional extra: say how to get it rather than a bare ModuleNotFoundError
    raise ImportError(f"skylane.lab.env needs PettingZoo: pip install skylane-lab ({exc})") from exc

from skylane.schemas.intents import N_INTENTS, joint_action_count
from skylane.uav_agent.joint import JOINT_REWARD_WEIGHTS
from skylane.uav_agent.joint_state import joint_state_dim
from skylane.uav_agent.tele import ExternalSelector, TeleRequest
from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim

#: ``SkylaneParallelEnv()`` without a scenario: the default scenario, small and short (fast tests, smoke runs).
SMALL_DEFAULT = {"n_uavs": 4, "duration_s": 10.0}

FINAL_STATES = (EpisodeState.completed, EpisodeState.stopped, EpisodeState.failed)


class EnvConfig(BaseModel):
    """How the environment wraps the episode (the scenario itself says what is simulated)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    action_space: Literal["tele", "joint"] = Field(
        default="tele",
        description="tele: Discrete(2 + B) tele actions, motion stays with the host's edge policy; joint: "
        "Discrete(N_INTENTS·(B + 2)) intent × tele actions every tick (the learned baselines' space).",
    )
    reward_weights: tuple[float, float, float, float] | None = Field(
        default=None,
        description="w of the scalar reward w·R over [R_tran, R_tele, −C_safe, −C_HO] (units: the scenario's "
        "rewards.weights); None = the tele DDQN's (the scenario's rewards.tele_weights) for 'tele', ddqn-joint's "
        "(skylane.uav_agent.joint.JOINT_REWARD_WEIGHTS) for 'joint'.",
    )
    vector_reward: bool = Field(
        default=False,
        description="The rewards of step() are the float32 vectors R (shape reward_space(agent).shape), as "
        "MOMAland's multi-objective environments return them; False = the scalar w·R.",
    )
    step_timeout_s: float = Field(
        default=600.0,
        gt=0,
        description="How long the runner waits for step() after an observation, s (added to the scenario's "
        "host deadlines). A later step() finds the episode abandoned (flown on 'stay' to its end) and raises.",
    )
    setup_timeout_s: float = Field(default=120.0, gt=0, description="reset(): set-up until the first observation, s.")
    runs_dir: Path | None = Field(
        default=None,
        description="Episodes write <runs_dir>/<episode_id>/metrics.json and ticks.csv; None = a temporary "
        "folder removed by close().",
    )
    fresh_memory: bool = Field(
        default=True,
        description="Every reset starts from empty memory pools (reset(seed) reproducible); False = memory "
        "accumulates across episodes (agents.memory_fresh of the scenario is overridden either way).",
    )
    stack_settings: dict[str, dict] = Field(
        default_factory=dict,
        description="Settings overrides per service of the in-process stack, e.g. {'sim': {'publish_world': False}}.",
    )


def _merged(base: dict, over: Mapping) -> dict:
    """``base`` with ``over`` merged in, nested dicts key by key ({'agents': {'memory': False}} keeps the rest)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


class SkylaneParallelEnv(ParallelEnv[str, np.ndarray, int]):
    """Tele decisions of every UAV over a real Skylane episode (PettingZoo Parallel API).

    ``scenario``: a ScenarioConfig or a shipped scenario name; None = the default scenario with
    ``SMALL_DEFAULT``. ``overrides`` are merged into it (nested: ``{"agents": {"llm_period_ticks": 10}}``).
    Lockstep only: real-time mode would pace the loop on the wall clock and not wait for step().
    """

    metadata = {"name": "skylane_tele_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        scenario: ScenarioConfig | str | None = None,
        overrides: Mapping[str, Any] | None = None,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (metadata['render_modes'] is empty)")
        self.render_mode = None
        self.config = config or EnvConfig()
        if scenario is None:
            base = _merged(scenarios.load("default").model_dump(), SMALL_DEFAULT)
        elif isinstance(scenario, str):
            base = scenarios.load(scenario).model_dump()
        else:
            base = scenario.model_dump()
        self.scenario = ScenarioConfig.model_validate(_merged(base, overrides or {}))
        if self.scenario.mode is not EpisodeMode.lockstep:
            raise ValueError("SkylaneParallelEnv needs mode: lockstep (real-time mode does not wait for step())")
        self.n_bs = self.scenario.channel.n_bs
        self.joint = self.config.action_space == "joint"
        if self.joint:
            dim, n_act = joint_state_dim(self.n_bs), joint_action_count(self.n_bs)
            w = self.config.reward_weights or JOINT_REWARD_WEIGHTS
            self.metadata = {**self.metadata, "name": "skylane_joint_v0"}
        else:
            dim, n_act = tele_state_dim(self.n_bs), n_tele_actions(self.n_bs)
            w = self.config.reward_weights or self.scenario.rewards.tele_weights
        self._n_actions = n_act
        self.reward_weights = np.asarray(w, dtype=np.float64)
        self.possible_agents = [f"uav-{i}" for i in range(self.scenario.n_uavs)]
        self.agents: list[str] = []
        # One space object per agent, built once: the API wants the same object on every call.
        self._obs_spaces = {a: spaces.Box(-np.inf, np.inf, (dim,), np.float32) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(n_act) for a in self.possible_agents}
        self._reward_spaces = {a: spaces.Box(-np.inf, np.inf, (4,), np.float32) for a in self.possible_agents}
        self._stack = None
        self._tmp: Path | None = None
        self._events: queue.Queue = queue.Queue()
        self._selector = ExternalSelector(lambda r: self._events.put(r), self.config.step_timeout_s)
        self._episode_id: str | None = None
        self._sub = None
        self._request: TeleRequest | None = None
        self._last_obs: dict[str, np.ndarray] = {}
        self._next_seed = self.scenario.seed
        self._count = 0
        self.last_status: EpisodeStatus | None = None
        #: Worst case of one tick after step(): the host's LLM tier, the HAPS tier and the channel (10 s).
        self._tick_timeout_s = self.scenario.agents.llm_decision_deadline_s + self.scenario.haps.decision_deadline_s
        self._tick_timeout_s += 30.0

    # --- spaces ---------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    def reward_space(self, agent: str) -> spaces.Box:
        """MOMAland-style: the space of ``infos[agent]["reward_vector"]``, [R_tran, R_tele, −C_safe, −C_HO]."""
        return self._reward_spaces[agent]

    @property
    def episode_dir(self) -> Path | None:
        """Where the current (or last) episode writes its metrics.json and ticks.csv."""
        return None if self._episode_id is None else self._runs_dir / self._episode_id

    # --- lifecycle ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """A fresh episode with scenario seed ``seed`` (None: the scenario's seed first, then +1 per reset).
        ``options`` is accepted for the API and not used."""
        self._end_episode("reset")
        self._ensure_stack()
        seed = self._next_seed if seed is None else int(seed)
        self._next_seed = seed + 1
        self._count += 1
        stem = "".join(c if c.isalnum() or c in "_-" else "-" for c in self.scenario.name)[:32]
        ep = f"{stem}-env{self._count:04d}-{uuid.uuid4().hex[:8]}"
        self._episode_id, self._events = ep, queue.Queue()
        self._selector.open(ep)
        events = self._events  # bound now: a late status of an older episode cannot land in this one's queue

        def on_status(st: EpisodeStatus, _key: str) -> None:
            if st.state in FINAL_STATES:
                events.put(st)

        self._sub = self._stack.bus.subscribe(keys.status(ep), EpisodeStatus, on_status)
        start = EpisodeStart(episode_id=ep, scenario=self._episode_scenario(seed), runs_dir=str(self._runs_dir))
        ack = self._stack.bus.request(keys.ctl("start"), start, EpisodeAck, 30.0)
        if not ack.accepted:
            self._forget_episode()
            raise RuntimeError(f"the sim refused the episode: {ack.detail}")
        event = self._next_event(self.config.setup_timeout_s, "the first observation")
        if isinstance(event, EpisodeStatus):
            self._episode_over(event)
            raise RuntimeError(f"episode {ep} ended before its first tick: {event.state.value}: {event.reason}")
        self._request = event
        self.agents = [f"uav-{u}" for u in event.batch.uav_ids]
        obs = {a: event.states[j].copy() for j, a in enumerate(self.agents)}
        self._last_obs = obs
        infos = {a: self._info(event, j) for j, a in enumerate(self.agents)}
        return obs, infos

    def step(self, actions: Mapping[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        req = self._request
        if req is None:
            raise RuntimeError("no episode running: call reset() first (an ended episode needs a reset too)")
        chosen = self._validate(actions, req)
        try:
            self._selector.answer(req.batch.tick, chosen)
        except RuntimeError:
            if not self._selector.expired:
                raise
            raise RuntimeError(
                f"step() came more than step_timeout_s = {self.config.step_timeout_s} s after its observation: the "
                "runner flew the rest of the episode on 'stay'; call reset() (or raise EnvConfig.step_timeout_s)"
            ) from None
        event = self._next_event(self._tick_timeout_s, f"the observation after tick {req.batch.tick}")
        last: dict[str, list[float]] = {}
        if isinstance(event, TeleRequest) and event.batch.n == 0:  # the episode's end: its last rewards first
            b = event.batch
            last = {f"uav-{u}": fr for u, fr in zip(b.final_uav_ids, b.final_rewards, strict=True)}
            event = self._next_event(self._tick_timeout_s, f"the final status after tick {req.batch.tick}")
        agents = self.agents
        zero = np.zeros(4, dtype=np.float32)
        obs = {a: self._last_obs[a] for a in agents}
        rewards = {a: self._reward(None) for a in agents}
        terms, truncs = dict.fromkeys(agents, False), dict.fromkeys(agents, False)
        # A UAV that stops flying gets its last tick's reward with the next batch (final_rewards), or at the
        # episode's end with a batch of only those; a reward still missing (a stop from outside) is 0, flagged.
        infos = {a: {"tick": req.batch.tick + 1, "reward_vector": zero, "reward_missing": True} for a in agents}
        if isinstance(event, EpisodeStatus):
            self._episode_over(event)
            if event.state is EpisodeState.failed:
                raise RuntimeError(f"episode {self._episode_id} failed: {event.reason}")
            # Ended before its duration with every UAV done (all inactive) = terminal; the duration or a
            # stop from outside = truncation.
            done = terms if event.state is EpisodeState.completed and event.tick < self.scenario.n_ticks else truncs
            done.update(dict.fromkeys(agents, True))
            for a in agents:
                if a in last:
                    vec = np.asarray(last[a], dtype=np.float64)[:4]
                    rewards[a] = self._reward(vec)
                    infos[a] = {**infos[a], "reward_vector": vec.astype(np.float32), "reward_missing": False}
            self.agents = []
            return obs, rewards, terms, truncs, infos
        row = {f"uav-{u}": j for j, u in enumerate(event.batch.uav_ids)}
        lr = event.batch.last_reward
        r = np.asarray(lr if lr is not None else [], dtype=np.float64).reshape(event.batch.n, -1)[:, :4]
        final = {f"uav-{u}": fr for u, fr in zip(event.batch.final_uav_ids, event.batch.final_rewards, strict=True)}
        for a in agents:
            j = row.get(a)
            if j is None:  # inactive now: its mission completed, or it crashed / left the airspace
                terms[a] = True
                if a in final:  # its last tick's reward (a crash's penalty included) came with this batch
                    vec = np.asarray(final[a], dtype=np.float64)[:4]
                    rewards[a] = self._reward(vec)
                    infos[a] = {**infos[a], "reward_vector": vec.astype(np.float32), "reward_missing": False}
                continue
            obs[a] = event.states[j].copy()
            rewards[a] = self._reward(r[j] if len(r) else None)
            infos[a] = self._info(event, j, r[j] if len(r) else None)
        self._request = event
        self.agents = [a for a in agents if a in row]
        self._last_obs = {a: obs[a] for a in self.agents}
        return obs, rewards, terms, truncs, infos

    def _reward(self, vec: np.ndarray | None) -> float | np.ndarray:
        """The reward step() returns for a vector R (None: no reward, 0): w·R, or R as float32 (vector_reward)."""
        if self.config.vector_reward:
            return np.zeros(4, dtype=np.float32) if vec is None else np.asarray(vec, dtype=np.float32)
        return 0.0 if vec is None else float(vec @ self.reward_weights)

    def close(self) -> None:
        """Stop the episode and the stack; nothing of it keeps running. Safe to call twice."""
        self._end_episode("environment closed")
        if self._stack is not None:
            self._stack["uav-agent"].host.external = None
            self._stack.stop()
            self._stack = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None
        self.agents = []

    # --- internals ------------------------------------------------------------------------------
    @property
    def _runs_dir(self) -> Path:
        return self.config.runs_dir if self.config.runs_dir is not None else self._tmp / "runs"

    def _ensure_stack(self) -> None:
        if self._stack is not None:
            return
        from .stack import InProcessStack

        self._tmp = Path(tempfile.mkdtemp(prefix="skylane-env-"))
        over = {"memory-store": {"db_path": str(self._tmp / "memory.sqlite")}}
        for svc, values in self.config.stack_settings.items():
            over[svc] = {**over.get(svc, {}), **values}
        self._stack = InProcessStack(settings_overrides=over)
        self._stack.start()
        # The selector reaches the host as an attribute of the host object of this process's uav-agent
        # service (as `skylane lab train ddqn` hands the host its DdqnPool): no new bus operation, service
        # setting or sim change, and a scenario naming `external` on any other host is refused at assign.
        self._stack["uav-agent"].host.external = self._selector

    def _episode_scenario(self, seed: int) -> ScenarioConfig:
        sc = self.scenario
        agents = {
            "tele_selector": TeleSelector.external,
            "memory_fresh": self.config.fresh_memory,
            # joint: the host's joint path asks this environment every tick (it holds a repeated intent)
            **(
                {"motion_selector": "joint", "joint": {"algorithm": "external", "checkpoint": None, "period_ticks": 1}}
                if self.joint
                else {}
            ),
            # The runner waits for the host's answer, which now includes the user's time until step().
            "decision_deadline_s": sc.agents.decision_deadline_s + self.config.step_timeout_s,
            "llm_decision_deadline_s": sc.agents.llm_decision_deadline_s + self.config.step_timeout_s,
        }
        return ScenarioConfig.model_validate(_merged(sc.model_dump(), {"seed": seed, "agents": agents}))

    def _next_event(self, timeout_s: float, what: str) -> TeleRequest | EpisodeStatus:
        try:
            return self._events.get(timeout=timeout_s)
        except queue.Empty:
            raise RuntimeError(f"episode {self._episode_id}: no {what} within {timeout_s} s") from None

    def _validate(self, actions: Mapping[str, int], req: TeleRequest) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(f"step() takes a dict {{agent: action}}, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step() needs an action for every live agent: missing {missing} (live: {self.agents})")
        extra = [a for a in actions if a not in self.agents]
        if extra:
            raise ValueError(f"step() got actions for agents that are not live: {extra} (live: {self.agents})")
        n = self._n_actions
        out = np.zeros(len(self.agents), dtype=np.int64)
        for j, a in enumerate(self.agents):
            try:
                v = operator.index(actions[a])
            except TypeError:
                v = None
            if v is None or not 0 <= v < n:
                if self.joint:
                    meaning = f"intent · {self.n_bs + 2} + tele, {N_INTENTS} intents of skylane.schemas.intents"
                else:
                    meaning = f"0 = stay, 1..{self.n_bs} = handover to BS b−1, {n - 1} = request HAPS"
                raise ValueError(f"action for {a!r} is {actions[a]!r}: expected an integer in [0, {n - 1}] ({meaning})")
            out[j] = v
        return out

    def _info(self, req: TeleRequest, j: int, reward: np.ndarray | None = None) -> dict:
        info = {"tick": req.batch.tick, "action_mask": req.mask[j].astype(np.int8)}
        if reward is not None:
            info["reward_vector"] = reward.astype(np.float32)
            info["reward_missing"] = False
        return info

    def _episode_over(self, st: EpisodeStatus) -> None:
        self.last_status = st
        self._forget_episode()

    def _forget_episode(self) -> None:
        self._selector.release()
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
        self._request = None

    def _end_episode(self, reason: str) -> None:
        """Stop the running episode (if any) and wait for its final status, so the next one starts clean."""
        if self._request is None or self._stack is None:
            return
        try:  # stop first, then release the selector: the runner takes its next tick as the stop point
            self._stack.bus.request(
                keys.ctl("stop"), EpisodeStop(episode_id=self._episode_id, reason=reason), EpisodeAck, 10.0
            )
        except BusError:
            pass  # already over: its final status is on the way or in the queue
        self._selector.release()
        while True:
            event = self._next_event(self._tick_timeout_s, "final status after the stop")
            if isinstance(event, EpisodeStatus):
                self._episode_over(event)
                return
