"""Directive scheduling (Algorithm 2's slow timescale): which UAVs of an episode get a new directive this
tick, and how the edge policy is asked for it.

A UAV's directive is refreshed on LLM ticks and HAPS ticks, and on any tick while it has none. Refreshing
closes the UAV's epoch (its memory record goes in the same memory round trip as the retrieval), computes
T(o) and φ(o), retrieves the top-K memories of its pool and asks the policy. In lockstep, and with the rule
reasoner, the answers apply within the tick. In real time with a model backend the request runs on the
host's thread pool and its answers apply on the first tick after they land; meanwhile a UAV that has no
directive yet flies the rule reasoner's.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future

import numpy as np
from pydantic import TypeAdapter

from skylane.cognition import advisory
from skylane.cognition.discretize import UavArrays, describe_uav_action, uav_embeddings, uav_features_texts
from skylane.cognition.memory import Memory
from skylane.cognition.policy import Outcome, UavContext, UavPolicy
from skylane.cognition.reports import Reports
from skylane.schemas import ObservationBatch, SemanticDirective

from .epochs import pool_of
from .host_episode import HostEpisode

log = logging.getLogger("skylane.uav_agent.host")

#: (batch index, host row, context) of one UAV asked for a directive
Asked = tuple[int, int, UavContext]
_CONTEXTS = TypeAdapter(list[UavContext])


def due(ep: HostEpisode, batch: ObservationBatch, rows: np.ndarray) -> list[int]:
    """Batch indices of the UAVs whose directive is refreshed now: every UAV on LLM and HAPS ticks, else those
    with none yet."""
    if batch.llm_tick or batch.haps_tick:
        return list(range(batch.n))
    directive = ep.rows.directive
    if None not in directive:  # the usual tick: every UAV of the host has its directive
        return []
    if rows is ep.rows.all_rows:
        return [j for j, d in enumerate(directive) if d is None]
    return [j for j, i in enumerate(rows.tolist()) if directive[i] is None]


class DirectiveScheduler:
    """Asks an episode's edge policy for directives and applies them. ``memory`` / ``totals``: the host's
    (read at each call: the lab may swap a host's memory between episodes); ``submit``: the host's thread
    pool, for real-time requests."""

    def __init__(self, memory: Callable[[], Memory], totals: Counter, submit: Callable[..., Future]) -> None:
        self._memory, self.totals, self._submit = memory, totals, submit

    def tick(
        self,
        ep: HostEpisode,
        batch: ObservationBatch,
        rows: np.ndarray,
        k: int,
        kin: np.ndarray,
        reports: Reports,
        outcomes: Counter,
    ) -> dict[int, Outcome[SemanticDirective]]:
        """This tick's new directives, by batch index (late real-time answers apply too, under no index).
        ``kin``: the batch's kinematics (n, 12)."""
        refresh = due(ep, batch, rows)
        new_dir: dict[int, Outcome[SemanticDirective]] = {}
        if ep.future is not None and ep.future.done():
            self._apply_late(ep, reports, outcomes)
        if not refresh:
            return new_dir
        if ep.is_async():
            # Until the first model answer lands, a UAV flies the rule directive (never an empty one).
            first = [j for j in refresh if ep.rows.directive[rows[j]] is None]
            if first:
                asked = self._contexts(ep, ep.rule, batch, rows, first, k, kin)
                new_dir.update(self._apply(ep, asked, ep.rule.decide([c for *_, c in asked]), reports, outcomes, k))
            if ep.future is None:
                asked = self._contexts(ep, ep.policy, batch, rows, refresh, k, kin)
                ep.future = self._submit(lambda a=asked: (a, ep.policy.decide([c for *_, c in a])))
        else:
            asked = self._contexts(ep, ep.policy, batch, rows, refresh, k, kin)
            new_dir.update(self._apply(ep, asked, ep.policy.decide([c for *_, c in asked]), reports, outcomes, k))
        return new_dir

    def _contexts(
        self,
        ep: HostEpisode,
        policy: UavPolicy,
        batch: ObservationBatch,
        rows: np.ndarray,
        refresh: list[int],
        k: int,
        kin: np.ndarray,
    ) -> list[Asked]:
        """The refreshing UAVs' contexts; closes their previous epochs first (their records are stored in the
        round trip that retrieves the memories). Observations only for a ``policy`` that reads them."""
        with_obs = getattr(policy, "reads_observation", True)
        ids = batch.uav_ids
        arrays = UavArrays.of_batch(batch, refresh, kin)
        feats, texts = uav_features_texts(arrays, ep.sc.sim)  # texts: T(o') of the closing epochs, T(o) of the new
        ii = rows[refresh].tolist()  # the refreshing UAVs' host rows
        closed = ep.epochs.closed_records(ii, ep.rows.uav_ids, ep.id, texts)
        embs = list(uav_embeddings(arrays, ep.sc.sim))
        all_hits: list[list] = [[] for _ in refresh]
        memory = self._memory()
        if ep.sc.agents.memory and refresh:
            # One round trip for the whole tick: the closed epochs are stored, then every UAV retrieves.
            requests = [(pool_of(ids[j]), e, ep.sc.agents.memory_k) for j, e in zip(refresh, embs, strict=True)]
            found = advisory.query_many(memory, requests, self.totals, log, inserts=closed)
            if found is None:  # counted in the next ActionBatch's memory_unavailable, thus in the metrics
                ep.counts["memory_unavailable"] += len(refresh)
            else:
                all_hits = found
        else:
            advisory.insert(memory, closed, self.totals, log)
        for i, f, text, emb in zip(ii, feats, texts, embs, strict=True):
            ep.epochs.begin(i, f, text, emb, k)
        # one validation of the tick's contexts (cheaper than a constructor per UAV)
        contexts = _CONTEXTS.validate_python(
            [
                {
                    "agent_id": pool_of(ids[j]),
                    "tick": k,
                    "observation": batch.observation(j) if with_obs else None,
                    "features": f,
                    "memories": hits,
                }
                for j, f, hits in zip(refresh, feats, all_hits, strict=True)
            ]
        )
        return list(zip(refresh, ii, contexts, strict=True))

    def _apply(
        self,
        ep: HostEpisode,
        asked: list[Asked],
        results: list[Outcome[SemanticDirective]],
        reports: Reports,
        outcomes: Counter,
        k: int,
    ) -> dict[int, Outcome[SemanticDirective]]:
        """Hand the answers to G and the epochs; count them; keep their exchanges."""
        if len(results) != len(asked):
            raise RuntimeError(f"policy {ep.policy.label} answered {len(results)} directives for {len(asked)} UAVs")
        r = ep.rows
        out = {}
        for (j, i, c), res in zip(asked, results, strict=True):
            r.directive[i] = res.value
            ep.epochs.action[i] = describe_uav_action(res.value)
            ep.decoder.set_directive(i, res.value, r.kin[i, 0:3], r.targets[i])
            outcomes[res.kind.value] += 1
            reports.exchange(res, c.agent_id, k)
            out[j] = res
        return out

    def _apply_late(self, ep: HostEpisode, reports: Reports, outcomes: Counter) -> None:
        """The real-time request that landed: its directives apply now (not reported as this tick's changes:
        they were asked for with an older batch, whose indices mean nothing now)."""
        fut, ep.future = ep.future, None
        try:
            asked, results = fut.result()
        except Exception as exc:
            self.totals["policy_errors"] += 1
            log.warning("async directive failed; keeping the last ones", extra={"error": str(exc)})
            return
        self._apply(ep, asked, results, reports, outcomes, asked[0][2].tick if asked else 0)
