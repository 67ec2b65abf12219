"""The rule reasoners' memory-grounded mode: retrieved cases choose among the table's allowed answers.

Memories are real records in a real InProcessMemory, retrieved top-K by the real φ; the situations are
built from observations as the host builds them.
"""

from __future__ import annotations

import numpy as np
from uav_builders import meta, nb, obs

from skylane.cognition.cases import choose
from skylane.cognition.discretize import (
    describe_haps_action,
    describe_uav_action,
    features_of_text,
    features_text,
    haps_embedding,
    haps_features,
    uav_embedding,
    uav_features,
)
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.policy import HapsContext, OutcomeKind, UavContext
from skylane.cognition.rule import RuleHapsParams, RuleHapsPolicy, RuleUavParams, RuleUavPolicy
from skylane.schemas import HapsActionKind, HapsDecision, Maneuver, MemoryRecord

CRASH = [0.1, 5.0, -100.0, 0.0]
FINE = [0.5, 5.0, 0.0, 0.0]

#: S: a neighbour 12 m dead ahead (risk high) mid-corridor: the table evades with a lane change to the right.
S = obs(position_m=(100.0, 100.0, 200.0), neighbours=[nb((12.0, 0.0, 0.0))])


def record(o, action: str, reward, correction: str = "") -> MemoryRecord:
    return MemoryRecord(
        embedding=uav_embedding(o).tolist(),
        observation=features_text(uav_features(o)),
        action=action,
        reward=list(reward),
        correction=correction,
    )


def directive_of(policy: RuleUavPolicy, o, memory: InProcessMemory | None, k: int = 5):
    hits = memory.query("uav-0", uav_embedding(o), k) if memory is not None else []
    [out] = policy.decide([UavContext(agent_id="uav-0", tick=o.tick, features=uav_features(o), memories=hits)])
    assert out.kind is OutcomeKind.rule and out.backend == "rule"  # rule-based, memory-grounded or not
    return out.value


def text(d) -> str:
    return describe_uav_action(d)


def test_features_text_round_trips():
    f = uav_features(S)
    assert features_of_text(features_text(f)) == f
    assert features_of_text("") == {} and features_of_text("risk=high; junk") == {"risk": "high"}


def test_a_directive_that_crashed_in_the_same_situation_is_avoided():
    pol = RuleUavPolicy()
    table = pol.directive(uav_features(S))
    assert table.maneuver is Maneuver.lane_change_right
    mem = InProcessMemory()
    mem.insert("uav-0", [record(S, text(table), CRASH, "rule reflection: collision")])
    # nearer records of other directives in other situations must not matter
    far = obs(position_m=(400.0, 100.0, 150.0))
    mem.insert("uav-0", [record(far, "cruise at 14 m/s", CRASH)])
    with_mem = directive_of(pol, S, mem)
    without = directive_of(RuleUavPolicy(), S, None)
    assert without == table and directive_of(pol, S, None) is table  # no memory: the plain table
    assert with_mem.maneuver is not Maneuver.lane_change_right
    assert with_mem.maneuver in (Maneuver.climb, Maneuver.descend)  # an allowed escape, never toward the neighbour
    assert with_mem.speed_mps == table.speed_mps and with_mem.rationale.startswith("rule, memory-grounded")
    assert "crash" in with_mem.rationale
    assert directive_of(pol, S, mem) is with_mem  # deterministic and memoised


def test_the_mode_can_be_switched_off_and_empty_memories_change_nothing():
    mem = InProcessMemory()
    mem.insert("uav-0", [record(S, "lane_change_right offset 10 m at 6 m/s", CRASH)])
    off = RuleUavPolicy(RuleUavParams(memory_grounded=False))
    assert directive_of(off, S, mem).maneuver is Maneuver.lane_change_right
    assert directive_of(RuleUavPolicy(), S, InProcessMemory()).maneuver is Maneuver.lane_change_right


def test_a_crash_in_another_situation_or_of_another_directive_is_no_case():
    pol = RuleUavPolicy()
    lcr = text(pol.directive(uav_features(S)))
    mem = InProcessMemory()
    other = obs(neighbours=[nb((0.0, 0.0, 8.0))])  # neighbour above: another situation (threat above)
    assert uav_features(other)["threat"] != uav_features(S)["threat"]
    mem.insert("uav-0", [record(other, lcr, CRASH), record(S, "climb +10 m at 6 m/s", CRASH)])
    d = directive_of(pol, S, mem)
    assert d.maneuver is Maneuver.lane_change_right  # the table's answer had no failed case in S


def test_better_past_outcomes_are_preferred_and_worse_ones_are_not():
    pol = RuleUavPolicy()
    cands = pol.candidates(uav_features(S)).directives
    table, climb = cands[0], next(d for d in cands if d.maneuver is Maneuver.climb)
    mem = InProcessMemory()
    mem.insert("uav-0", [record(S, text(table), [0.2, 3.0, 0.0, 0.0]), record(S, text(climb), [0.4, 6.0, 0.0, 0.0])])
    assert directive_of(pol, S, mem).maneuver is Maneuver.climb  # mean w·R 6.4 > 3.2
    mem2 = InProcessMemory()
    mem2.insert("uav-0", [record(S, text(table), [0.2, 9.0, 0.0, 0.0]), record(S, text(climb), [0.4, 6.0, 0.0, 0.0])])
    assert directive_of(pol, S, mem2) is table
    # the scenario's w decides what "better" means: with w = (1, 0, 1, 1) the data rate no longer counts
    transport_only = RuleUavPolicy(RuleUavParams(reward_weights=(1.0, 0.0, 1.0, 1.0)))
    assert directive_of(transport_only, S, mem2).maneuver is Maneuver.climb


def test_when_every_allowed_directive_crashed_the_least_bad_is_flown():
    pol = RuleUavPolicy()
    cands = pol.candidates(uav_features(S)).directives
    assert [d.maneuver for d in cands] == [Maneuver.lane_change_right, Maneuver.climb, Maneuver.descend]
    mem = InProcessMemory()
    mem.insert(
        "uav-0",
        [
            record(S, text(cands[0]), [0.0, 1.0, -100.0, 0.0]),
            record(S, text(cands[1]), [0.0, 1.0, -100.0, -1.0]),
            record(S, text(cands[2]), [0.0, 5.0, -100.0, 0.0]),
        ],
    )
    assert directive_of(pol, S, mem).maneuver is Maneuver.descend


def test_forced_answers_have_no_alternative():
    pol = RuleUavPolicy()
    arrived = obs(target_m=(102.0, 100.0, 150.0))
    below = obs(position_m=(100.0, 100.0, 80.0))
    for o in (arrived, below):
        table = pol.directive(uav_features(o))
        mem = InProcessMemory()
        mem.insert("uav-0", [record(o, text(table), CRASH)])
        assert directive_of(pol, o, mem) is table


def test_alternatives_never_head_toward_the_neighbour_or_out_of_the_band():
    pol = RuleUavPolicy()
    f = uav_features(S)
    for threat, banned in (("left", Maneuver.lane_change_left), ("right", Maneuver.lane_change_right)):
        ms = [d.maneuver for d in pol.candidates(dict(f, threat=threat)).directives]
        assert banned not in ms
    assert Maneuver.climb not in [d.maneuver for d in pol.candidates(dict(f, threat="above")).directives]
    assert Maneuver.lane_change_left not in [d.maneuver for d in pol.candidates(dict(f, threat="ahead")).directives]
    assert Maneuver.climb not in [d.maneuver for d in pol.candidates(dict(f, altitude="high")).directives]
    assert Maneuver.descend not in [d.maneuver for d in pol.candidates(dict(f, altitude="low")).directives]


def test_choose_ranks_ok_then_untried_then_failed():
    assert choose(3, [], [], []) == 0
    assert choose(3, [0], [5.0], [True]) == 1  # the table failed: the first untried alternative
    assert choose(3, [0, 2], [5.0, 1.0], [True, False]) == 2  # a tried, fine one before an untried one
    assert choose(3, [0, 1], [1.0, 1.0], [False, False]) == 0  # ties: table order
    assert choose(2, [0, 1], [-90.0, -50.0], [True, True]) == 1


# --- HAPS ---------------------------------------------------------------------------------------------------
#: A Recall situation: room on the HAPS (load 50 of 100 Mb/s), offloaded UAVs 3, 4, 5 (Algorithm 1 recalls 4).
USERS = ((0, 30e6), (1, 20e6))
CAND = [0, 0, 0, 15e6, 40e6, 30e6]
RECALL = meta(load=50e6, users=USERS, offloaded=(3, 4, 5), cand=CAND)
VIOLATED = meta(load=130e6, users=(*USERS, (4, 80e6)), offloaded=(3, 5), cand=CAND)


def haps_record(m, action: str, r: float, next_m) -> MemoryRecord:
    return MemoryRecord(
        embedding=haps_embedding(m).tolist(),
        observation=features_text(haps_features(m)),
        action=action,
        reward=[r],
        next_observation=features_text(haps_features(next_m)),
    )


def haps_decide(policy: RuleHapsPolicy, m, memory: InProcessMemory | None):
    hits = memory.query("haps", haps_embedding(m), 5) if memory is not None else []
    out = policy.decide(HapsContext(tick=m.tick, observation=m, features=haps_features(m), memories=hits))
    assert out.kind is OutcomeKind.rule and out.backend == "rule"
    return out.value


def test_haps_recall_that_led_to_a_violation_becomes_idle():
    pol = RuleHapsPolicy()
    plain = haps_decide(pol, RECALL, None)
    assert plain.action is HapsActionKind.recall and plain.uav_ids == [4]
    mem = InProcessMemory()
    mem.insert("haps", [haps_record(RECALL, describe_haps_action(plain), -5.0, VIOLATED)])
    d = haps_decide(pol, RECALL, mem)
    assert d.action is HapsActionKind.idle and "capacity violation" in d.rationale
    assert d.rationale.startswith("rule, memory-grounded")
    off = RuleHapsPolicy(RuleHapsParams(memory_grounded=False))
    assert haps_decide(off, RECALL, mem).action is HapsActionKind.recall
    # a recall that went well stays a recall
    fine = InProcessMemory()
    fine.insert("haps", [haps_record(RECALL, "recall [4]", 120.0, RECALL)])
    assert haps_decide(pol, RECALL, fine).action is HapsActionKind.recall


def test_haps_offload_is_never_replaced():
    pol = RuleHapsPolicy()
    m = meta(load=120e6)
    mem = InProcessMemory()
    mem.insert("haps", [haps_record(m, "offload [0, 1]", -60.0, VIOLATED)])
    d = haps_decide(pol, m, mem)
    assert isinstance(d, HapsDecision) and d.action is HapsActionKind.offload


def test_memory_grounded_choice_is_cheap():
    """An LLM tick of 30 UAVs with K = 5 cases each: the choice stays far below the tick's memory round trip."""
    import time

    pol = RuleUavPolicy()
    mem = InProcessMemory()
    situations = [obs(uav_id=u, position_m=(100.0, 100.0, 200.0), neighbours=[nb((12.0, 0.0, 0.0))]) for u in range(30)]
    mem.insert("uav-0", [record(situations[0], text(pol.directive(uav_features(S))), CRASH) for _ in range(5)])
    hits = mem.query("uav-0", uav_embedding(S), 5)
    ctxs = [
        UavContext(agent_id=f"uav-{i}", tick=0, features=uav_features(o), memories=hits)
        for i, o in enumerate(situations)
    ]
    pol.decide(ctxs)  # warm the memos
    t = time.perf_counter()
    for _ in range(20):
        out = pol.decide(ctxs)
    per_tick = (time.perf_counter() - t) / 20
    assert all(o.value.maneuver is Maneuver.climb for o in out)  # the first allowed escape
    assert per_tick < 5e-3, f"{per_tick * 1e3:.2f} ms per 30-UAV tick"
    assert np.isfinite(per_tick)
