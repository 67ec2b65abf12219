"""The discrete motion-intent catalogue: a fixed, ordered list of semantic directives.

One catalogue for everything that picks motion from a finite set: the learned baselines' joint action
space (intent × tele action, ``skylane.lab``), the RL environment's joint action option, and the LLMs'
compact answers (an intent index instead of a free-form directive). Each intent is a complete
:class:`~skylane.schemas.agent.SemanticDirective`, executed by the same motion decoder G as any other
directive, so comparisons between decision makers isolate the decision.

The order is part of the contract (a trained policy's action index means the intent at that index):
append new intents at the end and bump :data:`CATALOGUE_VERSION` when changing an existing one.
"""

from __future__ import annotations

from .agent import Maneuver, SemanticDirective

#: Bumped whenever an existing intent changes meaning; stored with every checkpoint that acts on intents.
CATALOGUE_VERSION = "1"


def _d(maneuver: Maneuver, speed: float, alt: float = 0.0, lane: float = 0.0, why: str = "") -> SemanticDirective:
    return SemanticDirective(
        maneuver=maneuver, speed_mps=speed, altitude_change_m=alt, lane_offset_m=lane, rationale=why
    )


#: name → directive; the index of a name in this mapping is its action index.
INTENTS: dict[str, SemanticDirective] = {
    "hold": _d(Maneuver.hold, 0.0, why="intent: hold position"),
    "cruise_slow": _d(Maneuver.cruise, 5.0, why="intent: cruise to target at 5 m/s"),
    "cruise": _d(Maneuver.cruise, 10.0, why="intent: cruise to target at 10 m/s"),
    "cruise_fast": _d(Maneuver.cruise, 15.0, why="intent: cruise to target at 15 m/s"),
    "climb_10": _d(Maneuver.climb, 5.0, alt=10.0, why="intent: climb 10 m"),
    "climb_20": _d(Maneuver.climb, 5.0, alt=20.0, why="intent: climb 20 m"),
    "descend_10": _d(Maneuver.descend, 5.0, alt=-10.0, why="intent: descend 10 m"),
    "descend_20": _d(Maneuver.descend, 5.0, alt=-20.0, why="intent: descend 20 m"),
    "lane_left": _d(Maneuver.lane_change_left, 8.0, lane=10.0, why="intent: lane change left 10 m"),
    "lane_right": _d(Maneuver.lane_change_right, 8.0, lane=10.0, why="intent: lane change right 10 m"),
}

INTENT_NAMES: tuple[str, ...] = tuple(INTENTS)
N_INTENTS: int = len(INTENTS)
_BY_INDEX: tuple[SemanticDirective, ...] = tuple(INTENTS.values())


def intent(index_or_name: int | str) -> SemanticDirective:
    """The directive of an intent, by action index or name (IndexError / KeyError name the valid range)."""
    if isinstance(index_or_name, str):
        try:
            return INTENTS[index_or_name]
        except KeyError:
            raise KeyError(f"unknown intent {index_or_name!r}; known: {', '.join(INTENT_NAMES)}") from None
    i = int(index_or_name)
    if not 0 <= i < N_INTENTS:
        raise IndexError(f"intent index {i} outside 0..{N_INTENTS - 1}")
    return _BY_INDEX[i]


def intent_index(name: str) -> int:
    """The action index of an intent name."""
    try:
        return INTENT_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown intent {name!r}; known: {', '.join(INTENT_NAMES)}") from None


def joint_action_count(n_bs: int) -> int:
    """|intents × tele actions| for B base stations: tele actions are stay, hand over to b, request HAPS."""
    return N_INTENTS * (n_bs + 2)


def split_joint_action(action: int, n_bs: int) -> tuple[int, int]:
    """(intent index, tele action index) of a joint action; the tele index follows the tele DDQN's table
    (0 = stay, 1..B = hand over to BS b−1, B+1 = request HAPS)."""
    n_tele = n_bs + 2
    a = int(action)
    if not 0 <= a < N_INTENTS * n_tele:
        raise IndexError(f"joint action {a} outside 0..{N_INTENTS * n_tele - 1} for B = {n_bs}")
    return divmod(a, n_tele)


def joint_action(intent_idx: int, tele_idx: int, n_bs: int) -> int:
    """The joint action of (intent index, tele action index); the inverse of :func:`split_joint_action`."""
    n_tele = n_bs + 2
    if not (0 <= intent_idx < N_INTENTS and 0 <= tele_idx < n_tele):
        raise IndexError(f"(intent {intent_idx}, tele {tele_idx}) outside {N_INTENTS} × {n_tele}")
    return intent_idx * n_tele + tele_idx
