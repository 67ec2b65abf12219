"""The agent host (the paper's Algorithm 2 for many UAVs at once): one host flies the UAVs assigned to it.

Per episode (:class:`~skylane.uav_agent.host_episode.HostEpisode`) the host keeps, for its UAVs:

* their rows (:mod:`.rows`: targets, kinematics, directives, HAPS offload flags, open tele transitions);
* a :class:`~skylane.uav_agent.decoder.MotionDecoder` G for all rows (directive → 4 RPMs, every tick);
* the tele selector (ddqn | greedy | stay | external, AgentConfig.tele_selector) on s = f(o, a_mot, hints);
  or, under ``agents.motion_selector: joint``, a learned joint policy (:mod:`.host_joint`, :mod:`.joint`)
  that picks each UAV's intent (a catalogue directive for G) and tele action together every
  ``agents.joint.period_ticks``;
* the edge policy (rule / LLM backends) asked on LLM ticks and HAPS ticks with T(o) and the top-K
  memories of pool ``uav-<id>`` (:mod:`.directives`);
* the current *directive epoch* of each UAV (T(o), φ(o), directive, reward sum) for memory and reflection
  (:mod:`.epochs`).

One tick (:meth:`AgentHost.act`), as Algorithm 2's loop body: book the reward vector of the previous tick
(``obs.last_reward``, computed by the runner) into the epochs, reflecting where w·R < ρ_thresh, and complete
the DDQN transition (s_{k−1}, a_{k−1}, r, s_k); refresh the directives that are due; G → RPMs; the tele
selector on (o, a_mot). The tier's reflections and LLM exchanges travel back in the ActionBatch
(:class:`skylane.cognition.reports.Reports`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from skylane.cognition import advisory
from skylane.cognition.discretize import UavArrays, batch_kinematics, features_text, uav_features_many
from skylane.cognition.memory import InProcessMemory, Memory
from skylane.cognition.policy import UavPolicy
from skylane.cognition.reports import Reports, outcome_source
from skylane.schemas import (
    ActionBatch,
    AgentAssignment,
    DirectiveChange,
    EpisodeAck,
    EpisodeStop,
    ObservationBatch,
)
from skylane.schemas.base import TICK_SCHEMA_VERSION

from .ddqn import DdqnPool
from .directives import DirectiveScheduler
from .epochs import pool_of
from .host_episode import DecoderFactory, HostEpisode, no_actions
from .host_joint import act_joint
from .joint import JointPolicy
from .selection import DEFAULT_CHECKPOINT, resolve_checkpoint
from .tele import ExternalSelector
from .tele_state import tele_inputs

__all__ = ["DEFAULT_CHECKPOINT", "AgentHost", "resolve_checkpoint"]

log = logging.getLogger("skylane.uav_agent.host")


def _default_decoder(drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=None, gains=None):
    from .decoder import MotionDecoder

    return MotionDecoder(drone, n_uavs, tick_s, altitude_band_m, gains=gains, no_fly_zones=no_fly_zones)


def _default_policy(sc) -> UavPolicy:
    from skylane.cognition.factory import make_uav_policy

    # preflight: an LLM backend whose server or model is missing refuses the episode (PreflightError);
    # the rule reasoner (backend or fallback) compares retrieved cases by the scenario's w·R
    return make_uav_policy(sc.agents.edge, preflight=True, reward_weights=sc.rewards.weights)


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
        self._episodes: dict[str, HostEpisode] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=max_async, thread_name_prefix="uav-llm")
        self.totals: Counter = Counter()
        self._directives = DirectiveScheduler(lambda: self.memory, self.totals, self._pool.submit)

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
                    ep = HostEpisode(
                        a, policy_factory=self._policy_factory, ddqn=self.ddqn, joint=self.joint, external=self.external
                    )
            with ep.lock:
                ep.add_uavs(a, self._decoder_factory)
            if fresh:
                with self._lock:
                    self._episodes[a.episode_id] = ep
                if a.scenario.agents.memory_fresh:
                    for u in a.uav_ids:
                        self.memory.clear(pool_of(u))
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
            open_epochs = ep.epochs.closed_records(list(range(len(ep.uav_ids))), ep.uav_ids, ep.id, None)
            advisory.insert(self.memory, open_epochs, self.totals, log)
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
            rows = ep.rows.of(batch.uav_ids)
        except KeyError as exc:
            raise ValueError(
                f"UAV {exc.args[0]} is not assigned to host {self.host_id!r} in episode {ep.id!r}"
            ) from None
        with ep.lock:
            if ep.joint is not None:
                out = act_joint(ep, batch, rows, t0, self.host_id)
                if batch.n:
                    self.totals["ticks"] += 1
                return out
            return self._act(ep, batch, rows, t0)

    def _act(self, ep: HostEpisode, batch: ObservationBatch, rows: np.ndarray, t0: float) -> ActionBatch:
        k, n = batch.tick, batch.n
        reports = Reports(ep.id, "uav", ep.sc.agents.edge.log_prompts)
        if n == 0:  # only the last rewards of UAVs that stopped flying: nothing to decide
            self._book_rewards(ep, batch, rows, k, reports)
            hook = getattr(ep.selector, "finals", None)  # a selector that reports rewards outward (the env)
            if hook is not None and batch.final_uav_ids:
                hook(batch)
            return no_actions(ep.id, k, t0, reports.reflections, reports.exchanges)
        r = ep.rows
        kin = batch_kinematics(batch)
        r.set_kinematics(rows, kin)
        r.note_haps_directives(batch, rows)
        outcomes: Counter = Counter()
        j_r, rew = self._book_rewards(ep, batch, rows, k, reports, kin)
        # directives: on LLM/HAPS ticks, and for any UAV that has none yet
        new_dir = self._directives.tick(ep, batch, rows, k, kin, reports, outcomes)
        # every tick: G → RPMs, then the tele selector on (o, a_mot)
        rpm_all = np.asarray(
            ep.decoder.act(r.kin[:, 0:3], r.kin[:, 3:6], r.kin[:, 6:9], r.kin[:, 9:12]), dtype=np.float64
        )
        full = rows is r.all_rows
        rpm = rpm_all if full else rpm_all[rows]
        if ep.tele_ignored:  # greedy association: the channel would ignore any tele action
            actions = np.zeros(n, dtype=np.int64)  # action 0: stay
        else:
            offloaded = r.offloaded.copy() if full else r.offloaded[rows]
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
            self._learn(ep, batch, rows, j_r, rew, states, k)
            r.pend_s[rows], r.pend_a[rows], r.pend_tick[rows] = states, actions, k
        directives = [
            DirectiveChange(
                uav_id=batch.uav_ids[j],
                directive=res.value,
                source=outcome_source(res),
                decision_latency_s=res.latency_s,
            )
            for j, res in new_dir.items()
        ]
        self.totals["ticks"] += 1
        # Built without validation: every value is this host's own (receivers over the wire validate).
        return ActionBatch.build(
            schema_version=TICK_SCHEMA_VERSION,
            episode_id=ep.id,
            tick=k,
            uav_ids=list(batch.uav_ids),
            rpm=rpm,
            tele_kind=ep.table.kind[actions],
            tele_target=ep.table.target[actions],
            directives=directives,
            reflections=reports.reflections,
            exchanges=reports.exchanges,
            outcomes=dict(outcomes),
            memory_unavailable=ep.counts.pop("memory_unavailable", 0),
            decision_latency_s=time.perf_counter() - t0,
        )

    # --- rewards: epochs, reflection, the DDQN's transitions --------------------------------------
    def _book_rewards(
        self,
        ep: HostEpisode,
        batch: ObservationBatch,
        rows: np.ndarray,
        k: int,
        reports: Reports,
        kin: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Book the batch's last_reward (tick k−1) into the epochs, and the last rewards of its final UAVs;
        reflect where w·R < ρ_thresh; the reflections' records go to memory.

        Returns (batch indices that carried a reward (n_r,), their reward vectors (n_r, 4)). ``kin``: the
        batch's :func:`batch_kinematics` when the caller has them (None: converted if a reflection needs them).
        """
        if batch.final_uav_ids:
            try:
                final_rows = np.asarray([ep.rows.row[u] for u in batch.final_uav_ids], dtype=np.int64)
            except KeyError as exc:
                raise ValueError(f"final UAV {exc.args[0]} is not assigned to host {self.host_id!r}") from None
            r_f = np.asarray(batch.final_rewards, dtype=np.float64).reshape(len(final_rows), -1)[:, :4]
            # A UAV that stopped flying has no next observation: o' stays empty in its memory record.
            self._book(ep, final_rows, r_f, batch.final_uav_ids, lambda bs: [""] * len(bs), k, reports)
        if batch.last_reward is None or batch.n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 4))
        r = np.asarray(batch.last_reward, dtype=np.float64).reshape(batch.n, -1)[:, :4]

        def next_texts(bs: list[int]) -> list[str]:  # T(o') of the reflecting UAVs, from the batch's columns
            return [features_text(f) for f in uav_features_many(UavArrays.of_batch(batch, bs, kin), ep.sc.sim)]

        self._book(ep, rows, r, batch.uav_ids, next_texts, k, reports)
        return np.arange(batch.n), r

    def _book(self, ep: HostEpisode, rr, r, uav_ids, next_texts, k: int, reports: Reports) -> None:
        n0 = len(reports.reflections)
        records = ep.epochs.book(
            rr, r, uav_ids, next_texts, k, w=ep.w, rho=ep.sc.rewards.rho_thresh, policy=ep.policy, reports=reports
        )
        advisory.insert(self.memory, records, self.totals, log)
        self.totals["reflections"] += len(reports.reflections) - n0

    def _learn(
        self, ep: HostEpisode, batch: ObservationBatch, rows, j_r: np.ndarray, r: np.ndarray, states: np.ndarray, k: int
    ) -> None:
        """Complete (s_{k−1}, a_{k−1}, r_{k−1}, s_k) for the UAVs that acted last tick; train the DDQN.

        No observation is terminal for the tele task (a UAV that leaves simply stops sending), so
        ``terminated`` is 0 and the last transition of a UAV is dropped unfinished (a truncation).
        """
        if len(j_r) == 0:
            return
        p = ep.rows
        rr = rows[j_r]
        ok = p.pend_tick[rr] == k - 1
        j_r, rr = j_r[ok], rr[ok]
        if len(j_r) == 0:
            return
        reward = (r[ok] @ ep.w_tele).astype(np.float32)
        ids = [batch.uav_ids[j] for j in j_r.tolist()]
        for learner, g in ep.ddqn.groups(ids):
            learner.observe(
                p.pend_s[rr[g]], p.pend_a[rr[g]], reward[g], states[j_r[g]], np.zeros(len(g), dtype=np.float32)
            )
