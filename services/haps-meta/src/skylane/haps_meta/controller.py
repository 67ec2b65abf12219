"""The HAPS meta-controller (the paper's Algorithm 1): Offload(U) / Recall(U) / Idle every T_HAPS.

Per decision (``decide``):

1. score the *previous* decision from this meta-observation (the next state of that decision):
   R_HAPS = η1·ΣWR − η2·I(ℓ > C_max) − η3·ΣI(HO), with ΣWR in Mb/s (WR_bps / RewardConfig.rate_scale_bps)
   over all UAVs, ℓ and C_max as observed now, and ΣI(HO) the handovers of all UAVs since the previous
   HAPS tick (difference of ``handover_count_total``). When the meta-observation lacks those totals,
   ΣWR falls back to the HAPS users' WR and ΣI(HO) to the number of UAVs the previous directive moved;
2. when R_HAPS < HapsConfig.reflection_threshold: the policy reflects → correction note c;
3. memory: (o, a, R_HAPS, o', c) into pool 'haps';
4. T(o), top-K retrieval from 'haps' (HapsConfig.memory), ``policy.decide``; a retrieval that fails or
   passes the service's memory_timeout_s decides without memories (``HapsDirective.memory_unavailable``);
5. the decision is checked against the observation: Offload only names current HAPS users, Recall only
   offloaded UAVs (others are dropped and counted); nothing left → Idle.

The decision's reflection and LLM exchanges (:class:`skylane.cognition.reports.Reports`) travel in the
HapsDirective, as a host's in its ActionBatch: the sim counts and publishes both tiers' reports.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from skylane.cognition import advisory
from skylane.cognition.discretize import describe_haps_action, features_text, haps_embedding, haps_features
from skylane.cognition.memory import InProcessMemory, Memory
from skylane.cognition.policy import HapsContext, HapsPolicy, ReflectionContext
from skylane.cognition.reports import Reports, outcome_source
from skylane.schemas import (
    EpisodeAck,
    EpisodeStart,
    EpisodeStop,
    HapsActionKind,
    HapsDecision,
    HapsDirective,
    HapsMetaObservation,
    MemoryRecord,
    ScenarioConfig,
)

log = logging.getLogger("skylane.haps_meta.controller")

POOL = "haps"


def _default_policy(sc: ScenarioConfig) -> HapsPolicy:
    from skylane.cognition.factory import make_haps_policy

    # preflight: an LLM backend whose server or model is missing refuses the episode (PreflightError)
    return make_haps_policy(sc.haps.llm, preflight=True)


def haps_reward(
    meta: HapsMetaObservation, prev_ho_total: int | None, moved_last: int, sc: ScenarioConfig
) -> tuple[float, list[float]]:
    """(R_HAPS, [η1·ΣWR, −η2·I(ℓ > C_max), −η3·ΣI(HO)]) for the decision that led to ``meta``."""
    eta1, eta2, eta3 = sc.rewards.eta
    if meta.sum_weighted_rate_bps is not None:
        wr_bps = meta.sum_weighted_rate_bps
    else:
        wr_bps = sum(u.weighted_rate_bps for u in meta.haps_users)
    if meta.handover_count_total is not None and prev_ho_total is not None:
        n_ho = max(meta.handover_count_total - prev_ho_total, 0)
    else:
        n_ho = moved_last
    terms = [
        eta1 * wr_bps / sc.rewards.rate_scale_bps,
        -eta2 * float(meta.load_bps > meta.capacity_bps),
        -eta3 * float(n_ho),
    ]
    return sum(terms), terms


@dataclass
class _Episode:
    id: str
    sc: ScenarioConfig
    policy: HapsPolicy
    prev: tuple[dict[str, str], list[float], str, int, int] | None = None  # (T(o), φ(o), action, tick, moved)
    prev_ho_total: int | None = None
    counts: Counter = field(default_factory=Counter)
    lock: threading.Lock = field(default_factory=threading.Lock)


class MetaController:
    """Algorithm 1 for any number of concurrent episodes (keyed by episode id)."""

    def __init__(
        self,
        memory: Memory | None = None,
        *,
        policy_factory: Callable[[ScenarioConfig], HapsPolicy] | None = None,
    ) -> None:
        self.memory: Memory = memory if memory is not None else InProcessMemory()
        self._policy_factory = policy_factory or _default_policy
        self._episodes: dict[str, _Episode] = {}
        self._lock = threading.Lock()
        self.totals: Counter = Counter()

    def reset(self, start: EpisodeStart) -> EpisodeAck:
        try:
            policy = self._policy_factory(start.scenario)
        except (ValueError, ImportError) as exc:
            return EpisodeAck(episode_id=start.episode_id, accepted=False, detail=str(exc))
        with self._lock:
            self._episodes[start.episode_id] = _Episode(id=start.episode_id, sc=start.scenario, policy=policy)
        if start.scenario.agents.memory_fresh:
            self.memory.clear(POOL)
        return EpisodeAck(episode_id=start.episode_id, accepted=True, detail=f"haps policy {policy.label}")

    def end(self, stop: EpisodeStop) -> EpisodeAck:
        with self._lock:
            ep = self._episodes.pop(stop.episode_id, None)
        if ep is None:
            return EpisodeAck(episode_id=stop.episode_id, accepted=False, detail="unknown episode")
        return EpisodeAck(episode_id=stop.episode_id, accepted=True, detail=f"decisions {dict(ep.counts)}")

    def stats(self) -> dict:
        with self._lock:
            eps = sorted(self._episodes)
        return {"episodes": eps, **dict(self.totals)}

    # -------------------------------------------------------------------------------------------
    def decide(self, meta: HapsMetaObservation) -> HapsDirective:
        with self._lock:
            ep = self._episodes.get(meta.episode_id)
        if ep is None:
            raise ValueError(f"episode {meta.episode_id!r} was not reset on haps-meta (send reset first)")
        with ep.lock:
            return self._decide(ep, meta)

    def _decide(self, ep: _Episode, meta: HapsMetaObservation) -> HapsDirective:
        sc = ep.sc
        feats = haps_features(meta)
        emb = haps_embedding(meta)
        reports = Reports(meta.episode_id, "haps", sc.haps.llm.log_prompts)
        if ep.prev is not None:
            self._score_previous(ep, meta, feats, reports)
        ep.prev_ho_total = meta.handover_count_total
        hits, unavailable = [], False
        if sc.haps.memory:
            found = advisory.query_many(self.memory, [(POOL, emb, sc.haps.memory_k)], self.totals, log)
            hits, unavailable = ([], True) if found is None else (found[0], False)
        out = ep.policy.decide(HapsContext(tick=meta.tick, observation=meta, features=feats, memories=hits))
        reports.exchange(out, "haps", meta.tick)
        decision = self._checked(out.value, meta)
        directive = HapsDirective(
            episode_id=meta.episode_id,
            tick=meta.tick,
            action=decision.action,
            uav_ids=decision.uav_ids,
            rationale=decision.rationale[:400],
            source=outcome_source(out),
            memory_unavailable=unavailable,
            reflections=reports.reflections,
            exchanges=reports.exchanges,
        )
        ep.counts[directive.action.value] += 1
        self.totals[f"outcome_{out.kind.value}"] += 1
        ep.prev = (feats, emb.tolist(), describe_haps_action(directive), meta.tick, len(directive.uav_ids))
        return directive

    def _score_previous(self, ep: _Episode, meta: HapsMetaObservation, feats: dict[str, str], reports: Reports) -> None:
        """R_HAPS of the previous decision from ``meta`` (its next state); reflect when below the threshold;
        the record (o, a, R_HAPS, o', c) into the pool."""
        prev_feats, prev_emb, action, tick, moved = ep.prev
        r, terms = haps_reward(meta, ep.prev_ho_total, moved, ep.sc)
        note = ""
        if r < ep.sc.haps.reflection_threshold:
            ctx = ReflectionContext(
                tier="haps",
                agent_id="haps",
                tick=tick,
                features=prev_feats,
                action=action,
                reward=terms,
                scalar_reward=r,
            )
            note = reports.reflect(ep.policy, ctx)
            self.totals["reflections"] += 1
        rec = MemoryRecord(
            embedding=prev_emb,
            observation=features_text(prev_feats),
            action=action,
            reward=[r],
            next_observation=features_text(feats),
            correction=note,
            episode_id=meta.episode_id,
            tick=tick,
        )
        advisory.insert(self.memory, {POOL: [rec]}, self.totals, log)

    def _checked(self, d: HapsDecision, meta: HapsMetaObservation) -> HapsDecision:
        """Keep only ids the action can apply to (a model may name UAVs that are not there)."""
        if d.action is HapsActionKind.idle:
            return d
        allowed = {u.uav_id for u in meta.haps_users} if d.action is HapsActionKind.offload else set(meta.offloaded)
        ids = list(dict.fromkeys(u for u in d.uav_ids if u in allowed))
        dropped = len(d.uav_ids) - len(ids)
        if dropped:
            self.totals["dropped_ids"] += dropped
        if not ids:
            return HapsDecision(action=HapsActionKind.idle, rationale=f"{d.action.value} named no eligible UAV")
        return HapsDecision(action=d.action, uav_ids=ids, rationale=d.rationale)
