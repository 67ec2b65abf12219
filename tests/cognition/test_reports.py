"""Both tiers' reports (skylane.cognition.reports) and their advisory memory use (skylane.cognition.advisory)."""

from __future__ import annotations

import logging
from collections import Counter

import numpy as np

from skylane.cognition import advisory
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.policy import Outcome, OutcomeKind, ReflectionContext
from skylane.cognition.reports import NOTE_CHARS, Reports, outcome_source
from skylane.cognition.rule import RuleHapsPolicy, RuleUavPolicy
from skylane.schemas import MemoryRecord

LOG = logging.getLogger("test.reports")


def _outcome(kind=OutcomeKind.valid, prompt: str | None = "P", value="v") -> Outcome:
    return Outcome(value=value, kind=kind, backend="ollama", model="m", latency_s=-1.0, prompt=prompt, answer=None)


def _ctx(tier: str) -> ReflectionContext:
    return ReflectionContext(
        tier=tier,
        agent_id="uav-3" if tier == "uav" else "haps",
        tick=40,
        features={"signal": "weak", "hazard": "collision"},
        action="cruise",
        reward=[0.0, 0.0, -100.0, 0.0],
        scalar_reward=-100.0,
    )


def test_source_names_the_backend_or_the_fallback():
    assert outcome_source(_outcome()) == "ollama"
    assert outcome_source(_outcome(OutcomeKind.fallback)) == "fallback"


def test_an_exchange_is_kept_only_with_log_prompts_and_a_prompt():
    off = Reports("e", "uav", log_prompts=False)
    off.exchange(_outcome(), "uav-1", 5)
    on = Reports("e", "haps", log_prompts=True)
    on.exchange(_outcome(prompt=None), "haps", 5)  # a rule reasoner's outcome: no prompt
    on.exchange(_outcome(), "haps", 5)
    assert off.exchanges == [] and len(on.exchanges) == 1
    x = on.exchanges[0]
    assert (x.tier, x.agent_id, x.tick, x.prompt, x.answer, x.outcome) == ("haps", "haps", 5, "P", "", "valid")
    assert x.latency_s == 0.0  # a negative latency is clipped


def test_reflect_keeps_the_note_and_its_source_for_either_tier():
    for tier, policy in (("uav", RuleUavPolicy()), ("haps", RuleHapsPolicy())):
        rep = Reports("ep", tier, log_prompts=True)
        note = rep.reflect(policy, _ctx(tier))
        assert note and len(note) <= NOTE_CHARS
        (r,) = rep.reflections
        assert (r.tier, r.episode_id, r.tick, r.scalar_reward, r.note, r.source) == (
            tier, "ep", 40, -100.0, note, "rule",
        )  # fmt: skip
        assert rep.exchanges == []  # the rule reasoner has no prompt to log


def test_a_long_note_is_cut_to_what_a_record_holds():
    class Wordy:
        def reflect(self, ctx):
            return _outcome(value="x" * 2000)

    rep = Reports("ep", "uav", log_prompts=True)
    assert len(rep.reflect(Wordy(), _ctx("uav"))) == NOTE_CHARS
    assert len(rep.reflections[0].note) == NOTE_CHARS and len(rep.exchanges) == 1


class _Down:
    def insert_many(self, records):
        raise ConnectionError("store down")

    def query_many(self, requests, inserts=None):
        raise TimeoutError("past memory_timeout_s")


def _rec() -> MemoryRecord:
    return MemoryRecord(embedding=[0.0, 1.0], observation="o", action="a", reward=[1.0], episode_id="e", tick=0)


def test_advisory_memory_counts_what_it_stores_and_what_fails():
    mem, totals = InProcessMemory(), Counter()
    advisory.insert(mem, {"p": [_rec(), _rec()]}, totals, LOG)
    hits = advisory.query_many(
        mem, [("p", np.zeros(2), 1), ("q", np.zeros(2), 1)], totals, LOG, inserts={"q": [_rec()]}
    )
    assert [len(h) for h in hits] == [1, 1] and totals == Counter(memory_inserts=3)
    down = Counter()
    advisory.insert(_Down(), {"p": [_rec()]}, down, LOG)
    assert advisory.query_many(_Down(), [("p", [0.0, 0.0], 1)] * 3, down, LOG) is None
    assert down == Counter(memory_errors=2, memory_unavailable=3)
