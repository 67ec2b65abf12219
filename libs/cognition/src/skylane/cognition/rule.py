"""The ``rule`` backend: deterministic reasoners over T(o) for both tiers. Rule-based, not an LLM.

UAV (:class:`RuleUavPolicy`), first matching rule wins:

1. ``progress=arrived`` → hold.
2. ``risk`` high or imminent → evade by where the closest neighbour is: ahead → lane change right
   (both of two head-on UAVs turn right, so they separate); left → lane change right; right → lane
   change left; above → descend; below → climb (vertical moves fall back to a lane change at the
   corridor's edge); behind → keep cruising. Speed: evade_speed_mps when imminent, else slow_speed_mps.
3. outside the altitude band → climb/descend back into it.
4. ``risk=medium`` → cruise at slow_speed_mps; ``traffic=dense`` → cruise at dense_speed_mps.
5. otherwise → cruise toward the target at cruise_speed_mps, keeping the lane.

HAPS (:class:`RuleHapsPolicy`) = the paper's Algorithm 1:

* ℓ > C_max → Offload(U): the HAPS users with the lowest rates, lowest first, until the predicted
  load ℓ − Σ_{u∈U} R_u is ≤ C_max;
* ℓ < C_max and offloaded UAVs exist → Recall(U'): offloaded UAVs with the best candidate rate first,
  while the predicted load stays ≤ C_max and the HAPS stays within its quota;
* else Idle.

Memory-grounded (both, on by default: ``memory_grounded`` in their params): where the table allows more
than one answer (UAV: the other escape moves while evading, another speed or a lane change while
cruising; HAPS: Idle instead of a Recall), the retrieved memories choose among them case by case
(:mod:`skylane.cognition.cases`): an answer that led to a crash (UAV) or a capacity violation (HAPS) in a
retrieved record of the same situation is avoided, and the one whose records had the better scalarised
reward is preferred. Without memories (``agents.memory: false``, an empty pool) each is the plain table.

Both answer :class:`~skylane.cognition.policy.Outcome` with kind ``rule`` and backend ``rule``: rule-based
reasoners, memory-grounded, never a model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pydantic import TypeAdapter

from skylane.schemas import HapsActionKind, HapsDecision, Maneuver, MemoryHit, RewardConfig, SemanticDirective

from .cases import choose, failed_candidates
from .discretize import describe_uav_action, features_of_text
from .policy import HapsContext, Outcome, OutcomeKind, ReflectionContext, UavContext

RULE_MODEL = "rule-v1"


@dataclass(frozen=True)
class RuleUavParams:
    cruise_speed_mps: float = 14.0
    """Speed on a free corridor."""
    slow_speed_mps: float = 6.0
    """Speed at medium/high risk."""
    dense_speed_mps: float = 10.0
    """Speed in dense traffic (≥ 4 neighbours in range) with no nearer risk."""
    evade_speed_mps: float = 4.0
    """Speed while evading an imminent conflict."""
    altitude_step_m: float = 10.0
    """Signed altitude change of one climb/descend directive (+ up, − down)."""
    lane_offset_m: float = 10.0
    """Lateral offset of one lane change (2·d_safe by default)."""
    memory_grounded: bool = True
    """Choose among the table's allowed directives by the retrieved memories (module docstring); False:
    the table alone, whatever is retrieved."""
    reward_weights: tuple[float, float, float, float] = RewardConfig.model_fields["weights"].default
    """w of the scalarised reward w·R by which retrieved cases are compared: the scenario's rewards.weights
    (its owner: meaning and units there), the same w as reflection."""


#: The five features the UAV rule table reads: its memo key, and what "the same situation" means for a case.
TABLE_FEATURES = ("progress", "risk", "threat", "altitude", "traffic")
_Key = tuple[str, str, str, str, str]
#: Situations parsed from memory records' T(o) texts, kept at most this many (texts repeat heavily).
_SITUATION_CACHE = 65536


class _Candidates:
    """The directives the table allows in one situation (0 = the table's own), and their action texts."""

    __slots__ = ("directives", "grounded", "index")

    def __init__(self, directives: tuple[SemanticDirective, ...]) -> None:
        self.directives = directives
        texts = [describe_uav_action(d) for d in directives]
        # the first of equal texts wins (an alternative never repeats the table's answer)
        self.index: dict[str, int] = {}
        for i, t in enumerate(texts):
            self.index.setdefault(t, i)
        self.grounded: dict[tuple[int, bool], SemanticDirective] = {}


#: What every rule outcome says about itself.
_RULE_OUTCOME = {"kind": OutcomeKind.rule, "backend": "rule", "model": RULE_MODEL}
_OUTCOMES = TypeAdapter(list[Outcome])


def _outcome(value, t0: float) -> Outcome:
    return Outcome(
        value=value, kind=OutcomeKind.rule, backend="rule", model=RULE_MODEL, latency_s=time.perf_counter() - t0
    )


class RuleUavPolicy:
    """The UAV tier's deterministic reasoner (implements :class:`~skylane.cognition.policy.UavPolicy`)."""

    label = "rule"
    reads_observation = False  # the rule table reads T(o) only

    def __init__(self, params: RuleUavParams | None = None) -> None:
        self.p = params or RuleUavParams()
        # The table reads five categorical features, so it has a few hundred possible answers: each is built
        # once and shared (directives are never mutated), not rebuilt per UAV and LLM tick.
        self._memo: dict[_Key, SemanticDirective] = {}
        self._cands: dict[_Key, _Candidates] = {}
        self._situations: dict[str, _Key | None] = {}

    def decide(self, contexts: list[UavContext]) -> list[Outcome[SemanticDirective]]:
        grounded = self.p.memory_grounded
        clock = time.perf_counter
        answers = []
        for ctx in contexts:
            t0 = clock()
            if grounded and ctx.memories:
                d = self.grounded_directive(ctx.features, ctx.memories)
            else:
                d = self.directive(ctx.features)
            answers.append({**_RULE_OUTCOME, "value": d, "latency_s": clock() - t0})
        return _OUTCOMES.validate_python(answers)  # one validation for all (cheaper than a constructor each)

    def directive(self, f: dict[str, str]) -> SemanticDirective:
        """The rule table applied to one T(o) (memoised on the features it reads)."""
        key = (f["progress"], f["risk"], f["threat"], f["altitude"], f["traffic"])
        d = self._memo.get(key)
        if d is None:
            d = self._memo[key] = self._table(f)
        return d

    # --- memory-grounded choice -------------------------------------------------------------------
    def grounded_directive(self, f: dict[str, str], hits: list[MemoryHit]) -> SemanticDirective:
        """The table's directive, or the allowed alternative the retrieved cases favour
        (:mod:`skylane.cognition.cases`). A case is a hit of the same situation (the table's five features of
        its T(o)) whose action is one of the allowed directives; it failed if its −C_safe was negative."""
        key = (f["progress"], f["risk"], f["threat"], f["altitude"], f["traffic"])
        cands = self._cands.get(key) or self.candidates(f)
        if len(cands.directives) == 1:
            return cands.directives[0]
        w0, w1, w2, w3 = self.p.reward_weights
        index, situations = cands.index, self._situations
        idx: list[int] = []
        scalar: list[float] = []
        failed: list[bool] = []
        for h in hits:
            rec = h.record
            i = index.get(rec.action)
            if i is None:
                continue
            seen = situations.get(rec.observation, _MISSING)
            if seen is _MISSING:
                seen = self._situation(rec.observation)
            r = rec.reward
            if seen != key or len(r) < 4:  # a UAV record carries the 4-vector R
                continue
            idx.append(i)
            scalar.append(w0 * r[0] + w1 * r[1] + w2 * r[2] + w3 * r[3])
            failed.append(r[2] < 0.0)
        j = choose(len(cands.directives), idx, scalar, failed)
        if j == 0:
            return cands.directives[0]
        table_failed = failed_candidates(len(cands.directives), idx, failed)[0]
        d = cands.grounded.get((j, table_failed))
        if d is None:
            table, alt = describe_uav_action(cands.directives[0]), describe_uav_action(cands.directives[j])
            why = "led to a crash in a similar case" if table_failed else "did worse in similar cases"
            d = cands.grounded[(j, table_failed)] = cands.directives[j].model_copy(
                update={"rationale": f"rule, memory-grounded: '{table}' {why}; {alt}"[:200]}
            )
        return d

    def candidates(self, f: dict[str, str]) -> _Candidates:
        """The directives the table allows for T(o) = f, its own first (memoised like the table)."""
        key = (f["progress"], f["risk"], f["threat"], f["altitude"], f["traffic"])
        c = self._cands.get(key)
        if c is None:
            first = self.directive(f)
            c = self._cands[key] = _Candidates((first, *self._alternatives(f, first)))
        return c

    def _situation(self, text: str) -> _Key | None:
        """The table's five features of a memory record's T(o) text (None if it lacks one)."""
        key = self._situations.get(text, _MISSING)
        if key is _MISSING:
            f = features_of_text(text)
            key = tuple(f[n] for n in TABLE_FEATURES) if all(n in f for n in TABLE_FEATURES) else None
            if len(self._situations) >= _SITUATION_CACHE:
                self._situations.clear()
            self._situations[text] = key
        return key  # type: ignore[return-value]

    def _alternatives(self, f: dict[str, str], first: SemanticDirective) -> list[SemanticDirective]:
        """What the table also allows where it answered ``first``: none when the answer is forced (hold at the
        target, back into the band); while evading, the other escape moves (never toward the neighbour,
        vertical ones only inside the band, no left turn head-on so that a head-on pair never mixes sides);
        while cruising, a lane change or another speed."""
        p = self.p
        if f["progress"] == "arrived":
            return []
        risk, threat, alt = f["risk"], f["threat"], f["altitude"]
        if risk in ("high", "imminent") and threat != "behind":
            away = {
                "ahead": (Maneuver.lane_change_right, Maneuver.climb, Maneuver.descend),
                "left": (Maneuver.lane_change_right, Maneuver.climb, Maneuver.descend),
                "right": (Maneuver.lane_change_left, Maneuver.climb, Maneuver.descend),
                "above": (Maneuver.lane_change_right, Maneuver.lane_change_left, Maneuver.descend),
                "below": (Maneuver.lane_change_right, Maneuver.lane_change_left, Maneuver.climb),
            }.get(threat, (Maneuver.lane_change_right,))
            ok = [
                m
                for m in away
                if m is not first.maneuver
                and not (m is Maneuver.climb and alt in ("high", "above_band"))
                and not (m is Maneuver.descend and alt in ("low", "below_band"))
            ]
            return [self._move(m, first.speed_mps) for m in ok]
        if alt in ("below_band", "above_band"):
            return []
        if risk in ("medium", "high", "imminent"):  # slowed down for a risk (or a neighbour behind)
            return [
                self._move(Maneuver.lane_change_right, p.slow_speed_mps),
                self._move(Maneuver.lane_change_left, p.slow_speed_mps),
                self._move(Maneuver.cruise, p.cruise_speed_mps),
            ]
        if f["traffic"] == "dense":
            return [self._move(Maneuver.cruise, p.slow_speed_mps)]
        return [self._move(Maneuver.cruise, p.dense_speed_mps)]

    def _move(self, m: Maneuver, speed_mps: float, rationale: str | None = None) -> SemanticDirective:
        """Maneuver ``m`` at ``speed_mps``; its altitude change and lane offset are the table's steps for ``m``
        (±altitude_step_m for climb/descend, lane_offset_m for a lane change, else 0)."""
        p = self.p
        return SemanticDirective(
            maneuver=m,
            speed_mps=speed_mps,
            altitude_change_m=p.altitude_step_m
            if m is Maneuver.climb
            else (-p.altitude_step_m if m is Maneuver.descend else 0.0),
            lane_offset_m=p.lane_offset_m if m.value.startswith("lane_change") else 0.0,
            rationale=f"rule, memory-grounded: {m.value}" if rationale is None else rationale,
        )

    def _table(self, f: dict[str, str]) -> SemanticDirective:
        p = self.p
        if f["progress"] == "arrived":
            return self._move(Maneuver.hold, 0.0, "rule: target reached, hold")
        risk, threat, alt = f["risk"], f["threat"], f["altitude"]
        if risk in ("high", "imminent") and threat != "behind":
            speed = p.evade_speed_mps if risk == "imminent" else p.slow_speed_mps
            maneuver = self._evasion(threat, alt)
            return self._move(maneuver, speed, f"rule: {risk} risk, neighbour {threat}: {maneuver.value}")
        if alt == "below_band":
            return self._move(Maneuver.climb, p.slow_speed_mps, "rule: below the corridor, climb")
        if alt == "above_band":
            return self._move(Maneuver.descend, p.slow_speed_mps, "rule: above the corridor, descend")
        if risk in ("medium", "high", "imminent"):
            return self._move(Maneuver.cruise, p.slow_speed_mps, f"rule: {risk} risk, slow down")
        if f["traffic"] == "dense":
            return self._move(Maneuver.cruise, p.dense_speed_mps, "rule: dense traffic, slow down")
        return self._move(Maneuver.cruise, p.cruise_speed_mps, "rule: keep lane and speed to target")

    @staticmethod
    def _evasion(threat: str, altitude: str) -> Maneuver:
        if threat == "above":
            return Maneuver.descend if altitude not in ("low", "below_band") else Maneuver.lane_change_right
        if threat == "below":
            return Maneuver.climb if altitude not in ("high", "above_band") else Maneuver.lane_change_right
        if threat == "right":
            return Maneuver.lane_change_left
        return Maneuver.lane_change_right  # ahead, left (and 'none' should not reach here)

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        t0 = time.perf_counter()
        f, r = context.features, context.reward
        notes = []
        if len(r) >= 3 and r[2] < 0:
            notes.append(
                f"collision penalty with a neighbour {f.get('threat', '?')} at risk {f.get('risk', '?')} after "
                f"'{context.action}': evade earlier (from risk=medium) and slow down when traffic is "
                f"{f.get('traffic', '?')}"
            )
        if len(r) >= 4 and r[3] < 0:
            notes.append(
                f"handover cost on signal={f.get('signal', '?')} from {f.get('serving', '?')}: "
                "stay on the serving node unless the signal is weak"
            )
        if len(r) >= 2 and r[1] <= 0 and f.get("signal") in ("outage", "weak"):
            notes.append("no useful data rate: request a better node before the link drops")
        if not notes:
            notes.append(f"scalar reward {context.scalar_reward:.1f} below threshold after '{context.action}'")
        return _outcome(("rule reflection: " + "; ".join(notes))[:600], t0)


_MISSING = object()

#: What "the same situation" means for a HAPS case: these features of T(o^HAPS) equal.
HAPS_SITUATION = ("load", "haps_users", "offloaded", "bs_congestion")


@dataclass(frozen=True)
class RuleHapsParams:
    recall_margin: float = 0.0
    """Recall only while the predicted load stays ≤ (1 − recall_margin)·C_max (0 = Algorithm 1 as printed)."""
    memory_grounded: bool = True
    """A Recall that retrieved records of the same situation (HAPS_SITUATION) say was followed by a capacity
    violation (or did worse than Idle) becomes Idle (module docstring); False: Algorithm 1 alone."""


class RuleHapsPolicy:
    """Algorithm 1's if/else (implements :class:`~skylane.cognition.policy.HapsPolicy`)."""

    label = "rule"

    def __init__(self, params: RuleHapsParams | None = None) -> None:
        self.p = params or RuleHapsParams()

    def decide(self, context: HapsContext) -> Outcome[HapsDecision]:
        t0 = time.perf_counter()
        return _outcome(self.decision(context), t0)

    def decision(self, context: HapsContext) -> HapsDecision:
        o = context.observation
        cap, load = o.capacity_bps, o.load_bps
        if load > cap and o.haps_users:
            chosen, predicted = [], load
            for u in sorted(o.haps_users, key=lambda u: (u.rate_bps, u.uav_id)):
                if predicted <= cap:
                    break
                chosen.append(u.uav_id)
                predicted -= u.rate_bps
            return HapsDecision(
                action=HapsActionKind.offload,
                uav_ids=chosen,
                rationale=f"rule: load {load / 1e6:.1f} > C_max {cap / 1e6:.1f} Mb/s, offload lowest-rate users",
            )
        if load < cap and o.offloaded:
            limit = (1.0 - self.p.recall_margin) * cap
            fallback_rate = load / len(o.haps_users) if o.haps_users else cap / o.quota_per_node
            rates = o.candidate_rates_bps

            def rate_of(uav: int) -> float:
                return rates[uav] if uav < len(rates) else fallback_rate

            room = o.quota_per_node - len(o.haps_users)
            chosen, predicted = [], load
            for uav in sorted(o.offloaded, key=lambda m: (-rate_of(m), m)):
                if len(chosen) >= room or predicted + rate_of(uav) > limit:
                    break
                chosen.append(uav)
                predicted += rate_of(uav)
            if chosen:
                recall = HapsDecision(
                    action=HapsActionKind.recall,
                    uav_ids=chosen,
                    rationale=f"rule: room for {len(chosen)} (predicted load {predicted / 1e6:.1f} Mb/s), recall",
                )
                if self.p.memory_grounded and context.memories:
                    return self._grounded_recall(recall, context)
                return recall
        return HapsDecision(action=HapsActionKind.idle, rationale="rule: load within capacity, keep associations")

    @staticmethod
    def _grounded_recall(recall: HapsDecision, context: HapsContext) -> HapsDecision:
        """Recall (candidate 0) or Idle (1) by the retrieved cases: records of the same situation (HAPS_SITUATION
        features of T(o)) whose action was a recall or idle; a case failed if its next observation's load was
        ``violated``. Scalar: R_HAPS."""
        f = context.features
        situation = tuple(f.get(n) for n in HAPS_SITUATION)
        band = f.get("load")
        idx: list[int] = []
        scalar: list[float] = []
        failed: list[bool] = []
        for h in context.memories:
            rec = h.record
            kind = rec.action.split(" ", 1)[0]
            if kind not in ("recall", "idle") or not rec.reward:
                continue
            seen = features_of_text(rec.observation)
            if tuple(seen.get(n) for n in HAPS_SITUATION) != situation:
                continue
            idx.append(0 if kind == "recall" else 1)
            scalar.append(float(rec.reward[0]))
            failed.append(features_of_text(rec.next_observation).get("load") == "violated")
        if choose(2, idx, scalar, failed) == 0:
            return recall
        why = "led to a capacity violation" if failed_candidates(2, idx, failed)[0] else "did worse than idle"
        return HapsDecision(
            action=HapsActionKind.idle,
            rationale=f"rule, memory-grounded: recall {why} in a similar case (load {band}); idle",
        )

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        t0 = time.perf_counter()
        f, r = context.features, context.reward
        notes = []
        if len(r) >= 2 and r[1] < 0:
            notes.append(f"capacity violated after '{context.action}' (load {f.get('load', '?')}): offload earlier")
        if len(r) >= 3 and r[2] < 0:
            notes.append(f"handover cost {r[2]:.0f}: move fewer UAVs per directive, avoid recall/offload loops")
        if not notes:
            notes.append(f"R_HAPS {context.scalar_reward:.1f} below threshold after '{context.action}'")
        return _outcome(("rule reflection: " + "; ".join(notes))[:600], t0)
