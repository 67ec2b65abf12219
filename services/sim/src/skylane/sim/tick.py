"""The sim's per-tick bookkeeping as pure functions over arrays: no bus, no clock, no world.

What the episode runner (:mod:`.episode`) does between its bus calls, each testable on hand-built arrays:

* :func:`fallback_actions` / :func:`merge_reply`: the actions one tick flies, every UAV on the safe fallback
  (stay; hover RPMs in lockstep, the last RPMs in real time) until its host's reply replaces its row, and only
  for the UAVs that host flies;
* :func:`miss_verdict`: what consecutive missed deadlines of a host mean (its UAVs fly the hold law; the
  host is dropped);
* :class:`Flown` / :func:`complete_reward` / :func:`tick_record`: a tick that has flown waits for the next
  network state, whose weighted rates and handover flags complete its reward (rewards.py's MDP timing) and
  its metrics row;
* :func:`host_plan` / :func:`stopped_uavs`: which host gets which rows and which final rewards.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from skylane.schemas import NetworkState, RewardConfig
from skylane.schemas.network import TELE_STAY
from skylane.schemas.nodes import NO_NODE

from .rewards import collided_mask, uav_rewards

#: Consecutive missed deadlines after which a host is treated as dead and its UAVs reassigned.
MAX_MISSES = 3
#: The same in real-time mode, where a tick's deadline is what is left of its wall-clock slot (20 = 1 s at
#: 0.05 s ticks and speed 1): a host that misses that long has stopped flying its UAVs.
MAX_MISSES_REALTIME = 20
#: Consecutive misses of a host after which its UAVs fly the hold-position law instead of the fallback RPMs.
HOLD_AFTER_MISSES = 2


@dataclass
class Actions:
    """What the M UAVs fly for one tick: rpm (M, 4), the tele columns kind (M,) int8 / target (M,) int64,
    and which rows a host answered (M,) bool."""

    rpm: np.ndarray
    kind: np.ndarray
    target: np.ndarray
    answered: np.ndarray

    @property
    def tele(self) -> tuple[np.ndarray, np.ndarray]:
        return self.kind, self.target


def fallback_actions(n: int, hover_rpm: float, last_rpm: np.ndarray | None = None) -> Actions:
    """Every UAV on the safe fallback: stay, and ``last_rpm`` (M, 4) (a copy) or hover RPMs if None."""
    rpm, kind, target, answered = _fallback(n, hover_rpm)
    return Actions(
        rpm.copy() if last_rpm is None else np.array(last_rpm, dtype=np.float64),
        kind.copy(),
        target.copy(),
        answered.copy(),
    )


@functools.lru_cache(maxsize=8)
def _identity(n: int) -> list[int]:
    """[0, …, n−1], built once per M (compared with, never handed out)."""
    return list(range(n))


@functools.lru_cache(maxsize=16)
def _fallback(n: int, hover_rpm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The fallback's columns for M = n, built once (read-only: :func:`fallback_actions` hands out copies)."""
    cols = (
        np.full((n, 4), hover_rpm),
        np.full(n, TELE_STAY, dtype=np.int8),
        np.full(n, NO_NODE, dtype=np.int64),
        np.zeros(n, dtype=bool),
    )
    for c in cols:
        c.flags.writeable = False
    return cols


def merge_reply(
    acts: Actions,
    uav_ids: list[int],
    rpm: np.ndarray,
    kind: np.ndarray,
    target: np.ndarray,
    allowed: set[int] | list[int],
) -> list[int]:
    """A host's answer (rows of ``uav_ids``) into ``acts``, for the UAVs in ``allowed`` (those it flies).
    Returns the UAVs it answered for but does not fly: their rows are ignored."""
    keep: slice | np.ndarray = slice(None)
    foreign: list[int] = []
    ids: list[int] | np.ndarray = uav_ids
    same = isinstance(uav_ids, list) and isinstance(allowed, list) and uav_ids == allowed
    if not same and not set(allowed).issuperset(ids):  # the usual answer is its own UAVs only, taken whole
        allowed = set(allowed)
        mask = np.array([u in allowed for u in ids], dtype=bool)
        foreign = [u for u, ok in zip(ids, mask.tolist(), strict=True) if not ok]
        ids, keep = [u for u, ok in zip(ids, mask.tolist(), strict=True) if ok], mask
    n = len(acts.answered)
    if same and len(ids) == n and ids == _identity(n):  # one host flies every UAV (in one process, the usual)
        acts.rpm[:], acts.kind[:], acts.target[:], acts.answered[:] = rpm, kind, target, True
    elif len(ids):
        ids = np.asarray(ids, dtype=np.int64)  # one conversion for the four assignments
        acts.rpm[ids] = rpm[keep]
        acts.kind[ids] = kind[keep]
        acts.target[ids] = target[keep]
        acts.answered[ids] = True
    return foreign


def fallback_count(acts: Actions, active: np.ndarray) -> int:
    """UAVs that flew this tick without an answer of their host (the fallback or the hold law)."""
    return int(np.count_nonzero(active)) - int(np.count_nonzero(acts.answered & active))


def miss_verdict(misses: int, realtime: bool) -> tuple[bool, bool]:
    """(its UAVs fly the hold law, the host is dropped) after ``misses`` consecutive missed deadlines."""
    return misses >= HOLD_AFTER_MISSES, misses >= (MAX_MISSES_REALTIME if realtime else MAX_MISSES)


def stopped_uavs(prev_active: np.ndarray | None, active: np.ndarray) -> np.ndarray:
    """(M,) bool: UAVs that flew the previous tick and fly no longer (their last reward is still owed)."""
    return np.zeros(active.shape, dtype=bool) if prev_active is None else prev_active & ~active


def host_plan(
    assignment: dict[str, list[int]], active: np.ndarray, stopped: np.ndarray
) -> list[tuple[str, list[int], list[int]]]:
    """Per host that has any: (host, its flying UAVs, its UAVs whose last reward is owed), in assignment order."""
    if np.count_nonzero(active) == active.size and not np.count_nonzero(stopped):  # every UAV flies: no filtering
        return [(h, list(u), []) for h, u in assignment.items() if u]
    act, stop = active.tolist(), stopped.tolist()
    plan = [(h, [i for i in u if act[i]], [i for i in u if stop[i]]) for h, u in assignment.items()]
    return [(h, u, f) for h, u, f in plan if u or f]


@dataclass(slots=True)
class Flown:
    """A tick that has flown, waiting for the next network state to complete its reward and metrics row.

    ``terms``: the world's transport terms after the physics of the tick (distance to target (M,), rpm (M, 4),
    euler (M, 3)); ``step``: its StepEvents (collisions (K, 2), no_fly_entries, ...)."""

    tick: int
    active: np.ndarray
    step: object
    terms: tuple
    fallbacks: int
    misses: int
    haps_action: str = ""


def complete_reward(
    flown: Flown, net: NetworkState, cfg: RewardConfig, mission_length_m: np.ndarray | None
) -> np.ndarray:
    """Reward vectors (M, 4) of ``flown``, completed with the network state of the next tick (its WR and
    handover flags are the consequence of the tick's tele actions)."""
    dist, rpm, euler = flown.terms
    collided = collided_mask(len(flown.active), flown.step.collisions)
    return uav_rewards(dist, rpm, euler, net.weighted_rate_bps, collided, net.handover, cfg, mission_length_m)


def tick_record(flown: Flown, reward: np.ndarray, net: NetworkState, positions_m: np.ndarray) -> dict:
    """The keyword arguments of :meth:`.metrics.EpisodeMetrics.record_tick` for ``flown``, with the network
    state that completed its reward and the positions at the end of the tick."""
    s = flown.step
    return {
        "tick": flown.tick,
        "rewards": reward,
        "active": flown.active,
        "rate_bps": net.rate_bps,
        "wr_bps": net.weighted_rate_bps,
        "handover": net.handover,
        "pairs": s.collisions,
        "haps_users": int(net.loads[-1]) if len(net.loads) else 0,
        "haps_load_bps": net.haps_load_bps,
        "outage": len(net.outage),
        "denials": net.denials,
        "no_fly": s.no_fly_entries,
        "out_of_airspace": s.out_of_airspace,
        "ground": s.ground_contacts,
        "completed": s.completed,
        "fallback_actions": flown.fallbacks,
        "deadline_misses": flown.misses,
        "haps_action": flown.haps_action,
        "serving": net.serving_node,
        "positions_m": positions_m,
    }
