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

Both answer :class:`~skylane.cognition.policy.Outcome` with kind ``rule`` and backend ``rule``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from skylane.schemas import HapsActionKind, HapsDecision, Maneuver, SemanticDirective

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
        self._memo: dict[tuple[str, str, str, str, str], SemanticDirective] = {}

    def decide(self, contexts: list[UavContext]) -> list[Outcome[SemanticDirective]]:
        out = []
        for ctx in contexts:
            t0 = time.perf_counter()
            out.append(_outcome(self.directive(ctx.features), t0))
        return out

    def directive(self, f: dict[str, str]) -> SemanticDirective:
        """The rule table applied to one T(o) (memoised on the features it reads)."""
        key = (f["progress"], f["risk"], f["threat"], f["altitude"], f["traffic"])
        d = self._memo.get(key)
        if d is None:
            d = self._memo[key] = self._table(f)
        return d

    def _table(self, f: dict[str, str]) -> SemanticDirective:
        p = self.p
        if f["progress"] == "arrived":
            return SemanticDirective(maneuver=Maneuver.hold, speed_mps=0.0, rationale="rule: target reached, hold")
        risk, threat, alt = f["risk"], f["threat"], f["altitude"]
        if risk in ("high", "imminent") and threat != "behind":
            speed = p.evade_speed_mps if risk == "imminent" else p.slow_speed_mps
            maneuver = self._evasion(threat, alt)
            return SemanticDirective(
                maneuver=maneuver,
                speed_mps=speed,
                altitude_change_m=p.altitude_step_m
                if maneuver is Maneuver.climb
                else (-p.altitude_step_m if maneuver is Maneuver.descend else 0.0),
                lane_offset_m=p.lane_offset_m if maneuver.value.startswith("lane_change") else 0.0,
                rationale=f"rule: {risk} risk, neighbour {threat}: {maneuver.value}",
            )
        if alt == "below_band":
            return SemanticDirective(
                maneuver=Maneuver.climb,
                speed_mps=p.slow_speed_mps,
                altitude_change_m=p.altitude_step_m,
                rationale="rule: below the corridor, climb",
            )
        if alt == "above_band":
            return SemanticDirective(
                maneuver=Maneuver.descend,
                speed_mps=p.slow_speed_mps,
                altitude_change_m=-p.altitude_step_m,
                rationale="rule: above the corridor, descend",
            )
        if risk in ("medium", "high", "imminent"):
            return SemanticDirective(
                maneuver=Maneuver.cruise, speed_mps=p.slow_speed_mps, rationale=f"rule: {risk} risk, slow down"
            )
        if f["traffic"] == "dense":
            return SemanticDirective(
                maneuver=Maneuver.cruise, speed_mps=p.dense_speed_mps, rationale="rule: dense traffic, slow down"
            )
        return SemanticDirective(
            maneuver=Maneuver.cruise, speed_mps=p.cruise_speed_mps, rationale="rule: keep lane and speed to target"
        )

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


@dataclass(frozen=True)
class RuleHapsParams:
    recall_margin: float = 0.0
    """Recall only while the predicted load stays ≤ (1 − recall_margin)·C_max (0 = Algorithm 1 as printed)."""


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
                return HapsDecision(
                    action=HapsActionKind.recall,
                    uav_ids=chosen,
                    rationale=f"rule: room for {len(chosen)} (predicted load {predicted / 1e6:.1f} Mb/s), recall",
                )
        return HapsDecision(action=HapsActionKind.idle, rationale="rule: load within capacity, keep associations")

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
