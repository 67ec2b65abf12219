"""The agent host (the paper's Algorithm 2 for many UAVs at once): one host flies the UAVs assigned to it.

Per episode the host keeps, for its UAVs (rows, in assignment order):

* a :class:`~skylane.uav_agent.decoder.MotionDecoder` G for all rows (directive → 4 RPMs, every tick);
* the tele selector (ddqn | greedy | stay | external, AgentConfig.tele_selector) on s = f(o, a_mot, hints);
  or, under ``agents.motion_selector: joint``, a learned joint policy (:mod:`.joint`) that picks each UAV's
  intent (a catalogue directive for G) and tele action together every ``agents.joint.period_ticks``;
* the edge policy (rule / LLM backends) asked on LLM ticks and HAPS ticks with T(o) and the top-K
  memories of pool ``uav-<id>``;
* the current *directive epoch* of each UAV (T(o), φ(o), directive, reward sum) for memory and reflection.

On every ``act`` the reward vector of the previous tick (``obs.last_reward``, computed by the runner)
is booked first: it completes the DDQN transition (s_{k−1}, a_{k−1}, r, s_k) and adds to the epoch's
sum; when w·R < ρ_thresh the policy reflects (at most once per UAV and epoch, so a collision that
lasts many ticks costs one reflection) and the record (o, a, R, o', c) goes to memory with its
correction note. An epoch without reflection is stored as a positive exemplar (c = ∅) with the mean
reward vector when the next directive replaces it (or at the episode's end).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from skylane.cognition.discretize import (
    UavArrays,
    batch_kinematics,
    describe_uav_action,
    features_text,
    uav_embeddings,
    uav_features,
    uav_features_many,
)
from skylane.cognition.memory import InProcessMemory, Memory
from skylane.cognition.policy import Outcome, OutcomeKind, ReflectionContext, UavContext, UavPolicy
from skylane.cognition.rule import RuleUavPolicy
from skylane.schemas import (
    ActionBatch,
    AgentAssignment,
    DirectiveChange,
    EpisodeAck,
    EpisodeMode,
    EpisodeStop,
    LlmExchange,
    MemoryRecord,
    ObservationBatch,
    Reflection,
    SemanticDirective,
    TeleSelector,
)
from skylane.schemas.intents import intent
from skylane.schemas.joint_config import MotionSelector

from .ddqn import DdqnConfig, DdqnPool
from .host_kernel import book_rows, warm_up
from .joint import JointPolicy, arrived_mask, load_joint_policy
from .joint_state import joint_inputs, joint_state_dim
from .tele import DdqnSelector, ExternalSelector, GreedySelector, StaySelector
from .tele_state import action_table, n_tele_actions, tele_inputs, tele_state_dim

log = logging.getLogger("skylane.uav_agent.host")

DEFAULT_CHECKPOINT = Path(__file__).parent / "data" / "ddqn_default.pt"

DecoderFactory = Callable[..., object]


def _default_decoder(drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=None):
    from .decoder import MotionDecoder

    return MotionDecoder(drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=no_fly_zones)


def _default_policy(sc) -> UavPolicy:
    from skylane.cognition.factory import make_uav_policy

    # preflight: an LLM backend whose server or model is missing refuses the episode (PreflightError);
    # the rule reasoner (backend or fallback) compares retrieved cases by the scenario's w·R
    return make_uav_policy(sc.agents.edge, preflight=True, reward_weights=sc.rewards.weights)


def resolve_checkpoint(name: str | None) -> Path | None:
    """AgentConfig.ddqn_checkpoint → a file: 'default' = the committed one, None = untrained."""
    if name is None:
        return None
    path = DEFAULT_CHECKPOINT if name == "default" else Path(name)
    if not path.is_file():
        raise ValueError(f"DDQN checkpoint {str(path)!r} not found (agents.ddqn_checkpoint={name!r})")
    return path


class _Episode:
    """What a host holds for one episode. Guarded by ``lock``: one act at a time per episode."""

    def __init__(self, a: AgentAssignment, host: AgentHost) -> None:
        self.id = a.episode_id
        self.sc = a.scenario
        self.drone = a.drone
        self.n_bs = a.n_bs
        self.lock = threading.Lock()
        self.uav_ids: list[int] = []
        self.row: dict[int, int] = {}
        self.all_rows = np.zeros(0, dtype=np.int64)
        self.targets = np.zeros((0, 3))
        self.kin = np.zeros((0, 12))
        self.directive: list[SemanticDirective | None] = []
        self.ep_feat: list[dict[str, str] | None] = []
        self.ep_text: list[str] = []  # features_text(ep_feat): T(o) of the epoch as its memory records store it
        self.ep_emb: list[np.ndarray | None] = []
        self.ep_action: list[str] = []
        self.ep_tick = np.zeros(0, dtype=np.int64)  # tick the UAV's current epoch began; −1 before its first
        self.ep_rsum = np.zeros((0, 4))
        self.ep_n = np.zeros(0, dtype=np.int64)
        self.ep_reflected = np.zeros(0, dtype=bool)
        self.offloaded = np.zeros(0, dtype=bool)
        self.pend_s = np.zeros((0, tele_state_dim(self.n_bs)), dtype=np.float32)
        self.pend_a = np.zeros(0, dtype=np.int64)
        self.pend_tick = np.zeros(0, dtype=np.int64)
        self.decoder = None
        self.rule = RuleUavPolicy()
        joint = self.sc.agents.motion_selector is MotionSelector.joint
        # under a joint policy the edge policy is never asked: no model client, no server check
        self.policy: UavPolicy = self.rule if joint else host._policy_factory(self.sc)
        self.joint: JointPolicy | None = None
        self.selector, self.ddqn = None, None
        if joint:
            self.joint = host._joint_for(self.sc, self.n_bs)
            self.period = self.sc.agents.joint.period_ticks or self.sc.agents.llm_period_ticks
        else:
            self.selector, self.ddqn = host._selector_for(self.sc, self.n_bs)
        # joint policy, per row: the intent flown (−1: none yet), the RPMs of the last tick, and the open
        # decision step (state, action, reward-vector sum and ticks since the decision)
        self.intent = np.zeros(0, dtype=np.int64)
        self.last_rpm = np.zeros((0, 4))
        self.jp_s = np.zeros((0, joint_state_dim(self.n_bs)), dtype=np.float32)
        self.jp_a = np.zeros(0, dtype=np.int64)
        self.jp_r = np.zeros((0, 4))
        self.jp_n = np.zeros(0, dtype=np.int64)
        self.jp_open = np.zeros(0, dtype=bool)
        warm_up(self.n_bs)
        self.table = action_table(self.n_bs)
        self.w = np.asarray(self.sc.rewards.weights, dtype=np.float64)
        self.w_tele = np.asarray(self.ddqn.cfg.reward_weights if self.ddqn else (0, 1, 0, 1), dtype=np.float64)
        self.future: Future | None = None
        self.counts: Counter = Counter()

    def add_uavs(self, a: AgentAssignment, host: AgentHost) -> None:
        new = [u for u in a.uav_ids if u not in self.row]
        if not new:
            return
        k = len(new)
        self.uav_ids += new
        self.row = {u: i for i, u in enumerate(self.uav_ids)}
        self.all_rows = np.arange(len(self.uav_ids), dtype=np.int64)  # ``rows`` of a batch of every UAV, in order
        tmap = dict(zip(a.uav_ids, a.targets_m, strict=True))
        self.targets = np.vstack([self.targets, np.asarray([tmap[u] for u in new], dtype=np.float64)])
        self.kin = np.vstack([self.kin, np.zeros((k, 12))])
        self.directive += [None] * k
        self.ep_feat += [None] * k
        self.ep_text += [""] * k
        self.ep_emb += [None] * k
        self.ep_action += [""] * k
        self.ep_tick = np.concatenate([self.ep_tick, np.full(k, -1, dtype=np.int64)])
        self.ep_rsum = np.vstack([self.ep_rsum, np.zeros((k, 4))])
        self.ep_n = np.concatenate([self.ep_n, np.zeros(k, dtype=np.int64)])
        self.ep_reflected = np.concatenate([self.ep_reflected, np.zeros(k, dtype=bool)])
        self.offloaded = np.concatenate([self.offloaded, np.zeros(k, dtype=bool)])
        self.pend_s = np.vstack([self.pend_s, np.zeros((k, self.pend_s.shape[1]), dtype=np.float32)])
        self.pend_a = np.concatenate([self.pend_a, np.zeros(k, dtype=np.int64)])
        self.pend_tick = np.concatenate([self.pend_tick, np.full(k, -2, dtype=np.int64)])
        self.intent = np.concatenate([self.intent, np.full(k, -1, dtype=np.int64)])
        self.last_rpm = np.vstack([self.last_rpm, np.zeros((k, 4))])
        self.jp_s = np.vstack([self.jp_s, np.zeros((k, self.jp_s.shape[1]), dtype=np.float32)])
        self.jp_a = np.concatenate([self.jp_a, np.zeros(k, dtype=np.int64)])
        self.jp_r = np.vstack([self.jp_r, np.zeros((k, 4))])
        self.jp_n = np.concatenate([self.jp_n, np.zeros(k, dtype=np.int64)])
        self.jp_open = np.concatenate([self.jp_open, np.zeros(k, dtype=bool)])
        # The decoder is sized at construction: rebuild it for the grown set and replay the directives.
        sim = self.sc.sim
        zones = [(*z.center_xy_m, z.radius_m, z.height_m) for z in sim.no_fly_zones]  # the geofence map
        self.decoder = host._decoder_factory(
            self.drone, len(self.uav_ids), sim.tick_s, sim.altitude_band_m, no_fly_zones=zones
        )
        for i, d in enumerate(self.directive):
            if d is not None:
                self.decoder.set_directive(i, d, tuple(self.kin[i, 0:3]), tuple(self.targets[i]))


class AgentHost:
    """Flies the UAVs assigned to it, in any number of concurrent episodes (keyed by episode id)."""

    def __init__(
        self,
        host_id: str,
        memory: Memory | None = None,
        *,
        ddqn: DdqnPool | None = None,
        checkpoint_dir: str | Path = "runs/checkpoints",
        decoder_factory: DecoderFactory | None = None,
        policy_factory: Callable[..., UavPolicy] | None = None,
        max_async: int = 4,
    ) -> None:
        """``ddqn``: a learner pool that persists across episodes (training); else each episode loads
        AgentConfig.ddqn_checkpoint. ``memory``: the Memory pools (InProcessMemory by default)."""
        self.host_id = host_id
        self.memory: Memory = memory if memory is not None else InProcessMemory()
        self.ddqn = ddqn
        #: A joint policy that persists across episodes (training, ``skylane lab train``); None: each episode
        #: under motion_selector joint loads agents.joint's checkpoint.
        self.joint: JointPolicy | None = None
        #: Set by an RL environment in this process (skylane.lab.env): episodes with
        #: agents.tele_selector = external take their tele actions from it; None refuses such episodes.
        self.external: ExternalSelector | None = None
        self.checkpoint_dir = Path(checkpoint_dir)
        self._decoder_factory = decoder_factory or _default_decoder
        self._policy_factory = policy_factory or _default_policy
        self._episodes: dict[str, _Episode] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=max_async, thread_name_prefix="uav-llm")
        self.totals: Counter = Counter()

    # -------------------------------------------------------------------------------------------
    def _selector_for(self, sc, n_bs: int):
        kind = sc.agents.tele_selector
        if kind is TeleSelector.stay:
            return StaySelector(), None
        if kind is TeleSelector.greedy:
            return GreedySelector(n_bs), None
        if kind is TeleSelector.external:
            if self.external is None:
                raise ValueError(
                    "agents.tele_selector=external needs an RL environment attached to this host "
                    "(skylane.lab.env.SkylaneParallelEnv); a host without one cannot fly the episode"
                )
            return self.external, None
        pool = self.ddqn
        if pool is None:
            path = resolve_checkpoint(sc.agents.ddqn_checkpoint)
            if path is None:
                cfg = DdqnConfig(obs_dim=tele_state_dim(n_bs), n_actions=n_tele_actions(n_bs), seed=sc.seed)
                pool = DdqnPool(cfg, shared=sc.agents.ddqn_shared)
            else:
                pool = DdqnPool.load(path, shared=sc.agents.ddqn_shared, seed=sc.seed)
            pool.set_train(sc.agents.ddqn_train)
        if pool.cfg.obs_dim != tele_state_dim(n_bs) or pool.cfg.n_actions != n_tele_actions(n_bs):
            raise ValueError(
                f"DDQN expects {pool.cfg.n_actions - 2} BSs (obs_dim {pool.cfg.obs_dim}) but the episode has "
                f"{n_bs}: set agents.ddqn_checkpoint to null or to a checkpoint trained for B={n_bs}"
            )
        return DdqnSelector(pool), pool

    def _joint_for(self, sc, n_bs: int) -> JointPolicy:
        """The episode's joint policy: the persistent one (training), else loaded from agents.joint, in train
        mode when agents.ddqn_train (learning within the episode from its checkpoint)."""
        if self.joint is not None:
            return self.joint
        policy = load_joint_policy(
            sc.agents.joint, n_bs, seed=sc.seed, shared=sc.agents.ddqn_shared, external=self.external
        )
        policy.set_train(sc.agents.ddqn_train)
        return policy

    def episodes(self) -> list[str]:
        with self._lock:
            return sorted(self._episodes)

    def stats(self) -> dict:
        with self._lock:
            eps = {e: len(s.uav_ids) for e, s in self._episodes.items()}
        return {"episodes": eps, **dict(self.totals)}

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    # -------------------------------------------------------------------------------------------
    def assign(self, a: AgentAssignment) -> EpisodeAck:
        """Take (more) UAVs of an episode. A refusal says why (bad checkpoint, unknown backend, …)."""
        if a.host_id != self.host_id:
            return EpisodeAck(episode_id=a.episode_id, accepted=False, detail=f"this is host {self.host_id!r}")
        if len(a.targets_m) != len(a.uav_ids):
            return EpisodeAck(
                episode_id=a.episode_id,
                accepted=False,
                detail=f"{len(a.targets_m)} targets for {len(a.uav_ids)} UAVs",
            )
        try:
            with self._lock:
                ep = self._episodes.get(a.episode_id)
                fresh = ep is None
                if fresh:
                    ep = _Episode(a, self)
            with ep.lock:
                ep.add_uavs(a, self)
            if fresh:
                with self._lock:
                    self._episodes[a.episode_id] = ep
                if a.scenario.agents.memory_fresh:
                    for u in a.uav_ids:
                        self.memory.clear(f"uav-{u}")
        except (ValueError, ImportError) as exc:
            return EpisodeAck(episode_id=a.episode_id, accepted=False, detail=str(exc))
        log.info("assigned", extra={"episode": a.episode_id, "uavs": a.uav_ids, "host": self.host_id})
        return EpisodeAck(episode_id=a.episode_id, accepted=True, detail=f"flying {len(ep.uav_ids)} UAVs")

    def end(self, stop: EpisodeStop) -> EpisodeAck:
        """Flush open epochs to memory; in DDQN train mode save the checkpoint."""
        with self._lock:
            ep = self._episodes.pop(stop.episode_id, None)
        if ep is None:
            return EpisodeAck(episode_id=stop.episode_id, accepted=False, detail="unknown episode on this host")
        detail = []
        with ep.lock:
            if ep.future is not None:
                ep.future.cancel()
            # the epochs still open end with the episode, with no next observation
            self._insert(self._epoch_records(ep, list(range(len(ep.uav_ids))), None))
            if ep.ddqn is not None and ep.sc.agents.ddqn_train and self.ddqn is None:
                path = ep.ddqn.save(self.checkpoint_dir / f"{ep.id}-{self.host_id}.pt", meta={"episode": ep.id})
                detail.append(f"checkpoint {path}")
        return EpisodeAck(episode_id=stop.episode_id, accepted=True, detail="; ".join(detail) or "ended")

    # -------------------------------------------------------------------------------------------
    def act(self, batch: ObservationBatch) -> ActionBatch:
        """RPMs + tele action for every UAV in the batch (Algorithm 2, one tick)."""
        t0 = time.perf_counter()
        with self._lock:
            ep = self._episodes.get(batch.episode_id)
        if ep is None:
            raise ValueError(f"episode {batch.episode_id!r} has no UAVs on host {self.host_id!r} (assign first)")
        try:
            if batch.uav_ids == ep.uav_ids:  # the usual batch: every UAV of the host, in assignment order
                rows = ep.all_rows
            else:
                rows = np.asarray([ep.row[u] for u in batch.uav_ids], dtype=np.int64)
        except KeyError as exc:
            raise ValueError(
                f"UAV {exc.args[0]} is not assigned to host {self.host_id!r} in episode {ep.id!r}"
            ) from None
        with ep.lock:
            if ep.joint is not None:
                return self._act_joint(ep, batch, rows, t0)
            return self._act(ep, batch, rows, t0)

    def _act(self, ep: _Episode, batch: ObservationBatch, rows: np.ndarray, t0: float) -> ActionBatch:
        k, n = batch.tick, batch.n
        if n == 0:  # only the last rewards of UAVs that stopped flying: nothing to decide
            reflections, exchanges = [], []
            self._book_rewards(ep, batch, rows, k, reflections, exchanges)
            hook = getattr(ep.selector, "finals", None)  # a selector that reports rewards outward (the env)
            if hook is not None and batch.final_uav_ids:
                hook(batch)
            return ActionBatch(
                episode_id=ep.id,
                tick=k,
                uav_ids=[],
                rpm=[],
                tele=[],
                reflections=reflections,
                exchanges=exchanges,
                decision_latency_s=time.perf_counter() - t0,
            )
        kin = batch_kinematics(batch)
        ep.kin[rows] = kin
        _note_haps_directives(ep, batch, rows)
        reflections, exchanges, outcomes = [], [], Counter()
        j_r, r = self._book_rewards(ep, batch, rows, k, reflections, exchanges)

        # directives: on LLM/HAPS ticks, and for any UAV that has none yet
        if batch.llm_tick or batch.haps_tick:
            refresh = list(range(n))
        elif rows is ep.all_rows:
            refresh = [j for j, d in enumerate(ep.directive) if d is None]
        else:
            refresh = [j for j, i in enumerate(rows.tolist()) if ep.directive[i] is None]
        new_dir: dict[int, Outcome[SemanticDirective]] = {}
        if ep.future is not None and ep.future.done():
            new_dir.update(self._apply_async(ep, exchanges, outcomes))
        if refresh and self._is_async(ep):
            # Until the first model answer lands, a UAV flies the rule directive (never an empty one).
            first = [j for j in refresh if ep.directive[rows[j]] is None]
            if first:
                ctx0 = self._contexts(ep, ep.rule, batch, rows, first, k, kin)
                new_dir.update(self._apply(ep, ctx0, ep.rule.decide([x for *_, x in ctx0]), exchanges, outcomes, k))
        if refresh:
            if self._is_async(ep) and ep.future is None:
                ctx = self._contexts(ep, ep.policy, batch, rows, refresh, k, kin)
                ep.future = self._pool.submit(lambda c=ctx: (c, ep.policy.decide([x for *_, x in c])))
            elif not self._is_async(ep):
                ctx = self._contexts(ep, ep.policy, batch, rows, refresh, k, kin)
                results = ep.policy.decide([x for *_, x in ctx])
                new_dir.update(self._apply(ep, ctx, results, exchanges, outcomes, k))
        # every tick: G → RPMs, then the tele selector on (o, a_mot)
        rpm_all = np.asarray(
            ep.decoder.act(ep.kin[:, 0:3], ep.kin[:, 3:6], ep.kin[:, 6:9], ep.kin[:, 9:12]), dtype=np.float64
        )
        full = rows is ep.all_rows
        rpm = rpm_all if full else rpm_all[rows]
        offloaded = ep.offloaded.copy() if full else ep.offloaded[rows]
        states, mask = tele_inputs(
            batch,
            rpm,
            offloaded,
            n_bs=ep.n_bs,
            rpm_max=ep.drone.rpm_max,
            airspace_m=ep.sc.sim.airspace_m,
            quota_per_node=ep.sc.channel.quota_per_node,
            kinematics=kin,
        )
        actions = ep.selector.select(batch.uav_ids, states, mask, batch, offloaded)
        if ep.ddqn is not None and ep.sc.agents.ddqn_train:
            self._learn(ep, batch, rows, j_r, r, states, k)
            ep.pend_s[rows], ep.pend_a[rows], ep.pend_tick[rows] = states, actions, k
        directives = [
            DirectiveChange(
                uav_id=batch.uav_ids[j], directive=res.value, source=_source(res), decision_latency_s=res.latency_s
            )
            for j, res in new_dir.items()
        ]
        self.totals["ticks"] += 1
        # Built without validation: every value is this host's own (receivers over the wire validate).
        return ActionBatch.model_construct(
            episode_id=ep.id,
            tick=k,
            uav_ids=list(batch.uav_ids),
            rpm=rpm.tolist(),
            tele=[ep.table[a] for a in actions.tolist()],
            directives=directives,
            reflections=reflections,
            exchanges=exchanges,
            outcomes=dict(outcomes),
            memory_unavailable=ep.counts.pop("memory_unavailable", 0),
            decision_latency_s=time.perf_counter() - t0,
        )

    # --- the joint policy (motion_selector: joint) ------------------------------------------------
    def _act_joint(self, ep: _Episode, batch: ObservationBatch, rows: np.ndarray, t0: float) -> ActionBatch:
        """One tick under a joint policy: book the rewards into the open decision steps; every
        ``ep.period`` ticks (and for a UAV without an intent yet) close the steps with the new state, ask the
        policy for intent × tele, hand changed intents to G; every tick G gives the RPMs. No edge policy, no
        memory and no reflection run (the joint policy is not a reasoner)."""
        k, n = batch.tick, batch.n
        if batch.final_uav_ids:
            self._joint_finals(ep, batch)
        if n == 0:
            hook = getattr(ep.joint, "finals", None)  # the env's hand-off reports the last rewards outward
            if hook is not None and batch.final_uav_ids:
                hook(batch)
            return ActionBatch(
                episode_id=ep.id, tick=k, uav_ids=[], rpm=[], tele=[], decision_latency_s=time.perf_counter() - t0
            )
        kin = batch_kinematics(batch)
        ep.kin[rows] = kin
        _note_haps_directives(ep, batch, rows)
        if batch.last_reward is not None:
            ep.jp_r[rows] += np.asarray(batch.last_reward, dtype=np.float64).reshape(n, -1)[:, :4]
            ep.jp_n[rows] += 1
        full = rows is ep.all_rows
        cur = ep.intent[rows]
        decide = np.arange(n) if k % ep.period == 0 else np.flatnonzero(cur < 0)
        tele = np.zeros(n, dtype=np.int64)
        directives: list[DirectiveChange] = []
        outcomes: Counter = Counter()
        if len(decide):
            t_dec = time.perf_counter()
            states, mask = joint_inputs(
                batch,
                ep.last_rpm[rows],
                ep.offloaded[rows],
                cur,
                n_bs=ep.n_bs,
                rpm_max=ep.drone.rpm_max,
                sim=ep.sc.sim,
                quota_per_node=ep.sc.channel.quota_per_node,
                kinematics=kin,
            )
            if len(decide) < n:
                states, mask = states[decide], mask[decide]
            rr = rows[decide]
            ids = [batch.uav_ids[j] for j in decide.tolist()]
            op = np.flatnonzero(ep.jp_open[rr])
            if len(op):  # the previous decision step of these UAVs ends in this state
                ro = rr[op]
                r_mean = ep.jp_r[ro] / np.maximum(ep.jp_n[ro], 1)[:, None]
                ep.joint.observe(
                    [ids[j] for j in op.tolist()], ep.jp_s[ro], ep.jp_a[ro], r_mean, states[op],
                    np.zeros(len(op), dtype=np.float32),
                )  # fmt: skip
            fresh = [ids[j] for j in np.flatnonzero(cur[decide] < 0).tolist()]
            if fresh:
                ep.joint.start(fresh)
            actions = np.asarray(ep.joint.act(ids, states, mask, batch), dtype=np.int64)
            intents, tele[decide] = np.divmod(actions, ep.n_bs + 2)
            ep.jp_s[rr], ep.jp_a[rr], ep.jp_r[rr], ep.jp_n[rr], ep.jp_open[rr] = states, actions, 0.0, 0, True
            latency = time.perf_counter() - t_dec
            for j, i, it in zip(decide.tolist(), rr.tolist(), intents.tolist(), strict=True):
                if ep.intent[i] == it:  # an intent chosen again is held, not restarted (docs/agents.md)
                    continue
                d = intent(it)
                ep.intent[i], ep.directive[i] = it, d
                ep.decoder.set_directive(i, d, ep.kin[i, 0:3], ep.targets[i])
                change = DirectiveChange(
                    uav_id=batch.uav_ids[j], directive=d, source=ep.joint.label, decision_latency_s=latency
                )
                directives.append(change)
            outcomes[ep.joint.label] += len(decide)
        rpm_all = np.asarray(
            ep.decoder.act(ep.kin[:, 0:3], ep.kin[:, 3:6], ep.kin[:, 6:9], ep.kin[:, 9:12]), dtype=np.float64
        )
        ep.last_rpm[:] = rpm_all
        rpm = rpm_all if full else rpm_all[rows]
        self.totals["ticks"] += 1
        return ActionBatch.model_construct(
            episode_id=ep.id,
            tick=k,
            uav_ids=list(batch.uav_ids),
            rpm=rpm.tolist(),
            tele=[ep.table[a] for a in tele.tolist()],
            directives=directives,
            reflections=[],
            exchanges=[],
            outcomes=dict(outcomes),
            decision_latency_s=time.perf_counter() - t0,
        )

    def _joint_finals(self, ep: _Episode, batch: ObservationBatch) -> None:
        """UAVs that stopped flying: their last reward closes their open decision step. Before the episode's
        last tick the stop is the UAV's own end (crash, mission done, out of the airspace): a terminal
        transition; at the episode's end it is a truncation and the step is dropped unfinished."""
        try:
            fr = np.asarray([ep.row[u] for u in batch.final_uav_ids], dtype=np.int64)
        except KeyError as exc:
            raise ValueError(f"final UAV {exc.args[0]} is not assigned to host {self.host_id!r}") from None
        r_f = np.asarray(batch.final_rewards, dtype=np.float64).reshape(len(fr), -1)[:, :4]
        ep.jp_r[fr] += r_f
        ep.jp_n[fr] += 1
        op = np.flatnonzero(ep.jp_open[fr])
        if len(op) and batch.tick < ep.sc.n_ticks:
            ro = fr[op]
            r_mean = ep.jp_r[ro] / np.maximum(ep.jp_n[ro], 1)[:, None]
            ep.joint.observe(
                [batch.final_uav_ids[j] for j in op.tolist()], ep.jp_s[ro], ep.jp_a[ro], r_mean, ep.jp_s[ro],
                np.ones(len(op), dtype=np.float32), arrived=arrived_mask(ep.kin[ro], ep.targets[ro], ep.sc.sim),
            )  # fmt: skip
        ep.jp_open[fr] = False

    # --- rewards, reflection, memory -------------------------------------------------------------
    def _book_rewards(self, ep: _Episode, batch: ObservationBatch, rows: np.ndarray, k: int, reflections, exchanges):
        """Book the batch's last_reward (tick k−1) into the epochs, and the last rewards of its final UAVs;
        reflect where w·R < ρ_thresh.

        Returns (batch indices that carried a reward (n_r,), their reward vectors (n_r, 4)).
        """
        if batch.final_uav_ids:
            try:
                final_rows = np.asarray([ep.row[u] for u in batch.final_uav_ids], dtype=np.int64)
            except KeyError as exc:
                raise ValueError(f"final UAV {exc.args[0]} is not assigned to host {self.host_id!r}") from None
            r_f = np.asarray(batch.final_rewards, dtype=np.float64).reshape(len(final_rows), -1)[:, :4]
            # A UAV that stopped flying has no next observation: o' stays empty in its memory record.
            self._book(ep, final_rows, r_f, batch.final_uav_ids, lambda b: None, k, reflections, exchanges)
        if batch.last_reward is None or batch.n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 4))
        r = np.asarray(batch.last_reward, dtype=np.float64).reshape(batch.n, -1)[:, :4]
        self._book(ep, rows, r, batch.uav_ids, batch.observation, k, reflections, exchanges)
        return np.arange(batch.n), r

    def _book(self, ep: _Episode, rr: np.ndarray, r: np.ndarray, uav_ids, observation, k: int, reflections, exchanges):
        """Add reward vectors r (n, 4) of rows rr to their epochs; reflect (once per epoch) where w·R < ρ_thresh.
        ``observation(b)``: the b-th UAV's observation now (o' of its memory record), or None."""
        scalar = r @ ep.w
        bad = np.empty(len(rr), dtype=np.int64)
        bad = bad[
            : book_rows(rr, r, scalar, ep.sc.rewards.rho_thresh, ep.ep_tick, ep.ep_rsum, ep.ep_n, ep.ep_reflected, bad)
        ]
        if not len(bad):
            return
        records: dict[str, list[MemoryRecord]] = {}
        for b in bad.tolist():
            i, uav, o = int(rr[b]), uav_ids[b], observation(b)
            ctx = ReflectionContext(
                tier="uav",
                agent_id=f"uav-{uav}",
                tick=max(k - 1, 0),
                features=ep.ep_feat[i],
                action=ep.ep_action[i],
                reward=r[b].tolist(),
                scalar_reward=float(scalar[b]),
            )
            note = ep.policy.reflect(ctx)
            ep.ep_reflected[i] = True
            reflections.append(
                Reflection(
                    episode_id=ep.id,
                    tick=ctx.tick,
                    tier="uav",
                    agent_id=ctx.agent_id,
                    scalar_reward=ctx.scalar_reward,
                    note=note.value[:600],
                    source=_source(note),
                )
            )
            self._log_exchange(ep, note, ctx.agent_id, ctx.tick, exchanges)
            records.setdefault(f"uav-{uav}", []).append(
                MemoryRecord(
                    embedding=ep.ep_emb[i].tolist(),
                    observation=ep.ep_text[i],
                    action=ep.ep_action[i],
                    reward=r[b].tolist(),
                    next_observation=features_text(uav_features(o, ep.sc.sim)) if o is not None else "",
                    correction=note.value[:600],
                    episode_id=ep.id,
                    tick=ctx.tick,
                )
            )
        self._insert(records)
        self.totals["reflections"] += len(bad)

    def _learn(
        self, ep: _Episode, batch: ObservationBatch, rows, j_r: np.ndarray, r: np.ndarray, states: np.ndarray, k: int
    ) -> None:
        """Complete (s_{k−1}, a_{k−1}, r_{k−1}, s_k) for the UAVs that acted last tick; train the DDQN.

        No observation is terminal for the tele task (a UAV that leaves simply stops sending), so
        ``terminated`` is 0 and the last transition of a UAV is dropped unfinished (a truncation).
        """
        if len(j_r) == 0:
            return
        rr = rows[j_r]
        ok = ep.pend_tick[rr] == k - 1
        j_r, rr = j_r[ok], rr[ok]
        if len(j_r) == 0:
            return
        reward = (r[ok] @ ep.w_tele).astype(np.float32)
        ids = [batch.uav_ids[j] for j in j_r.tolist()]
        for learner, g in ep.ddqn.groups(ids):
            learner.observe(
                ep.pend_s[rr[g]], ep.pend_a[rr[g]], reward[g], states[j_r[g]], np.zeros(len(g), dtype=np.float32)
            )

    def _epoch_records(
        self, ep: _Episode, rows: list[int], next_texts: list[str] | None
    ) -> dict[str, list[MemoryRecord]]:
        """The memory records of the finished epochs of ``rows`` that had no reflection, per pool."""
        records: dict[str, list[MemoryRecord]] = {}
        for j, i in enumerate(rows):
            if ep.ep_feat[i] is None or ep.ep_reflected[i] or ep.ep_n[i] == 0:
                continue
            records.setdefault(f"uav-{ep.uav_ids[i]}", []).append(
                MemoryRecord(
                    embedding=ep.ep_emb[i].tolist(),
                    observation=ep.ep_text[i],
                    action=ep.ep_action[i],
                    reward=(ep.ep_rsum[i] / ep.ep_n[i]).tolist(),
                    next_observation=next_texts[j] if next_texts is not None else "",
                    episode_id=ep.id,
                    tick=int(ep.ep_tick[i]),
                )
            )
        return records

    def _insert(self, records: dict[str, list[MemoryRecord]]) -> None:
        if not records:
            return
        try:
            self.memory.insert_many(records)
            self.totals["memory_inserts"] += sum(len(r) for r in records.values())
        except Exception as exc:  # memory is advisory: a dead store must not stop the UAVs
            self.totals["memory_errors"] += 1
            log.warning("memory insert failed", extra={"pools": len(records), "error": str(exc)})

    def _memory_unavailable(self, ep: _Episode, n: int, exc: Exception) -> None:
        """The memory request of ``n`` deciding UAVs failed or passed its deadline (the service's
        memory_timeout_s): they decide without memories; counted in the host's totals and, through the next
        ActionBatch's ``memory_unavailable``, in the episode's metrics."""
        self.totals["memory_errors"] += 1
        self.totals["memory_unavailable"] += n
        ep.counts["memory_unavailable"] += n
        log.warning("memory query failed; deciding without memories", extra={"uavs": n, "error": str(exc)})

    # --- directives -----------------------------------------------------------------------------
    def _is_async(self, ep: _Episode) -> bool:
        return ep.sc.mode == EpisodeMode.realtime and ep.policy.label != "rule"

    def _contexts(
        self,
        ep: _Episode,
        policy: UavPolicy,
        batch: ObservationBatch,
        rows,
        refresh: list[int],
        k: int,
        kin: np.ndarray,
    ) -> list[tuple[int, int, UavContext]]:
        """(batch index, host row, UavContext) for the refreshing UAVs; closes their previous epoch first.
        The contexts carry observations only for a ``policy`` that reads them.
        ``kin``: the batch's kinematics (n, 12), converted once per tick."""
        with_obs = getattr(policy, "reads_observation", True)
        ids = batch.uav_ids
        arrays = UavArrays.of_batch(batch, refresh, kin)
        feats = uav_features_many(arrays, ep.sc.sim)
        texts = [features_text(f) for f in feats]  # T(o') of the closing epochs, T(o) of the new ones
        closed = self._epoch_records(ep, [int(rows[j]) for j in refresh], texts)
        out = []
        embs = list(uav_embeddings(arrays, ep.sc.sim))
        all_hits: list[list] = [[] for _ in refresh]
        if ep.sc.agents.memory and refresh:
            # One round trip for the whole tick: the closed epochs are stored, then every UAV retrieves.
            try:
                all_hits = self.memory.query_many(
                    [(f"uav-{ids[j]}", e, ep.sc.agents.memory_k) for j, e in zip(refresh, embs, strict=True)],
                    inserts=closed,
                )
                self.totals["memory_inserts"] += sum(len(r) for r in closed.values())
            except Exception as exc:  # memory is advisory: a dead store must not stop the UAVs
                self._memory_unavailable(ep, len(refresh), exc)
        else:
            self._insert(closed)
        for j, f, text, emb, hits in zip(refresh, feats, texts, embs, all_hits, strict=True):
            i = int(rows[j])
            ep.ep_feat[i], ep.ep_text[i], ep.ep_emb[i], ep.ep_tick[i] = f, text, emb, k
            ep.ep_rsum[i], ep.ep_n[i], ep.ep_reflected[i] = 0.0, 0, False
            o = batch.observation(j) if with_obs else None
            out.append((j, i, UavContext(agent_id=f"uav-{ids[j]}", tick=k, observation=o, features=f, memories=hits)))
        return out

    def _apply(self, ep, ctx, results, exchanges, outcomes, k) -> dict[int, Outcome]:
        if len(results) != len(ctx):
            raise RuntimeError(f"policy {ep.policy.label} answered {len(results)} directives for {len(ctx)} UAVs")
        out = {}
        for (j, i, c), res in zip(ctx, results, strict=True):
            ep.directive[i] = res.value
            ep.ep_action[i] = describe_uav_action(res.value)
            ep.decoder.set_directive(i, res.value, ep.kin[i, 0:3], ep.targets[i])
            outcomes[res.kind.value] += 1
            self._log_exchange(ep, res, c.agent_id, k, exchanges)
            out[j] = res
        return out

    def _apply_async(self, ep, exchanges, outcomes) -> dict[int, Outcome]:
        fut, ep.future = ep.future, None
        try:
            ctx, results = fut.result()
        except Exception as exc:
            self.totals["policy_errors"] += 1
            log.warning("async directive failed; keeping the last ones", extra={"error": str(exc)})
            return {}
        # A late directive was asked for with an older batch: its batch indices mean nothing now.
        self._apply(ep, ctx, results, exchanges, outcomes, ctx[0][2].tick if ctx else 0)
        return {}

    def _log_exchange(self, ep: _Episode, res: Outcome, agent_id: str, tick: int, out: list[LlmExchange]) -> None:
        if not ep.sc.agents.edge.log_prompts or res.prompt is None:
            return
        out.append(
            LlmExchange(
                episode_id=ep.id,
                tick=tick,
                tier="uav",
                agent_id=agent_id,
                backend=res.backend,
                model=res.model,
                prompt=res.prompt,
                answer=res.answer or "",
                outcome=res.kind.value,
                latency_s=max(res.latency_s, 0.0),
            )
        )


def _note_haps_directives(ep: _Episode, batch: ObservationBatch, rows: np.ndarray) -> None:
    """Keep each UAV's 'offloaded' flag from the HAPS directives in the batch (offload sets, recall clears)."""
    if batch.haps_directive is not None:
        for j, d in enumerate(batch.haps_directive):
            if d is not None:
                ep.offloaded[rows[j]] = d == "offload"


def _source(res: Outcome) -> str:
    return "fallback" if res.kind is OutcomeKind.fallback else res.backend
