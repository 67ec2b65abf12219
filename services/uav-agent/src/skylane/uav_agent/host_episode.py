"""What an agent host holds for one episode: its scenario, its UAVs' rows and directive epochs, the policies
and selectors they fly with, and the motion decoder G of all its rows.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import fields

import numpy as np

from skylane.cognition.policy import UavPolicy
from skylane.cognition.rule import RuleUavPolicy
from skylane.schemas import ActionBatch, AgentAssignment, EpisodeMode
from skylane.schemas.channel_config import AssociationMode
from skylane.schemas.joint_config import MotionSelector

from .ddqn import DdqnPool
from .decoder import DecoderGains
from .epochs import Epochs
from .host_kernel import warm_up
from .joint import JointPolicy
from .rows import Rows
from .selection import joint_policy, tele_selector
from .tele import ExternalSelector
from .tele_state import action_table

#: ``(drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=..., [gains=...])`` → a motion decoder for that many
#: rows (``gains`` only when the scenario overrides any).
DecoderFactory = Callable[..., object]


def decoder_gains(overrides: Mapping[str, float]) -> DecoderGains | None:
    """The decoder gains of ``agents.decoder_gains`` (None: no overrides, the defaults). ValueError naming an
    unknown gain."""
    if not overrides:
        return None
    known = {f.name for f in fields(DecoderGains)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"agents.decoder_gains: no decoder gain {unknown} (DecoderGains has {sorted(known)})")
    return DecoderGains(**overrides)


class HostEpisode:
    """One episode on a host. Guarded by ``lock``: one act at a time per episode."""

    def __init__(
        self,
        a: AgentAssignment,
        *,
        policy_factory: Callable[..., UavPolicy],
        ddqn: DdqnPool | None,
        joint: JointPolicy | None,
        external: ExternalSelector | None,
    ) -> None:
        """``ddqn`` / ``joint``: the host's learners that persist across episodes (None: loaded from the
        scenario's checkpoints); ``external``: the RL environment's selector attached to the host."""
        self.id = a.episode_id
        self.sc = a.scenario
        self.drone = a.drone
        self.n_bs = a.n_bs
        self.gains = decoder_gains(self.sc.agents.decoder_gains)  # first: a bad name refuses before set-up work
        self.lock = threading.Lock()
        self.rows = Rows(self.n_bs)
        self.epochs = Epochs()
        self.decoder = None
        self.rule = RuleUavPolicy()
        is_joint = self.sc.agents.motion_selector is MotionSelector.joint
        # under a joint policy the edge policy is never asked: no model client, no server check
        self.policy: UavPolicy = self.rule if is_joint else policy_factory(self.sc)
        self.joint: JointPolicy | None = None
        self.selector, self.ddqn = None, None
        if is_joint:
            self.joint = joint_policy(self.sc, self.n_bs, joint, external)
            self.period = self.sc.agents.joint.period_ticks or self.sc.agents.llm_period_ticks
        else:
            self.selector, self.ddqn = tele_selector(self.sc, self.n_bs, ddqn, external)
        #: The channel associates greedily (the w/o-meta-controller ablation) and ignores every tele action, so
        #: the host's own selector is not asked and its UAVs send 'stay'. An external selector still is (its
        #: environment expects every tick), and so is a DDQN that learns (its transitions need the actions).
        self.tele_ignored = (
            self.selector is not None
            and self.sc.channel.association_mode is AssociationMode.greedy
            and not isinstance(self.selector, ExternalSelector)
            and not self.sc.agents.ddqn_train
        )
        warm_up(self.n_bs)
        self.table = action_table(self.n_bs)
        self.w = np.asarray(self.sc.rewards.weights, dtype=np.float64)  # reflection's w (w·R < ρ_thresh)
        #: the DDQN's w_tele (what its checkpoint was trained with; a fresh one's: rewards.tele_weights)
        self.w_tele = None if self.ddqn is None else np.asarray(self.ddqn.cfg.reward_weights, dtype=np.float64)
        #: the edge policy's directives in flight (real time, LLM backends): (contexts, outcomes) when done
        self.future: Future | None = None
        self.counts: Counter = Counter()

    @property
    def uav_ids(self) -> list[int]:
        return self.rows.uav_ids

    def is_async(self) -> bool:
        """Directives are asked for off the tick (real time, a model backend) instead of within it."""
        return self.sc.mode == EpisodeMode.realtime and self.policy.label != "rule"

    def add_uavs(self, a: AgentAssignment, decoder_factory: DecoderFactory) -> None:
        """Rows for the assignment's UAVs not here yet; the decoder is rebuilt for the grown set."""
        new = [u for u in a.uav_ids if u not in self.rows.row]
        if not new:
            return
        tmap = dict(zip(a.uav_ids, a.targets_m, strict=True))
        self.rows.grow(new, np.asarray([tmap[u] for u in new], dtype=np.float64))
        self.epochs.grow(len(new))
        # The decoder is sized at construction: rebuild it for the grown set and replay the directives.
        sim = self.sc.sim
        zones = [(*z.center_xy_m, z.radius_m, z.height_m) for z in sim.no_fly_zones]  # the geofence map
        gains = {} if self.gains is None else {"gains": self.gains}
        self.decoder = decoder_factory(
            self.drone, len(self.rows), sim.tick_s, sim.altitude_band_m, no_fly_zones=zones, **gains
        )
        r = self.rows
        for i, d in enumerate(r.directive):
            if d is not None:
                self.decoder.set_directive(i, d, tuple(r.kin[i, 0:3]), tuple(r.targets[i]))


def no_actions(episode_id: str, tick: int, t0: float, reflections=(), exchanges=()) -> ActionBatch:
    """The reply to a tick with no flying UAV of this host (only final rewards): no rows, the reports the
    tick produced, and the decision latency since ``t0`` (``time.perf_counter()``)."""
    return ActionBatch(
        episode_id=episode_id,
        tick=tick,
        uav_ids=[],
        rpm=[],
        tele_kind=[],
        tele_target=[],
        reflections=list(reflections),
        exchanges=list(exchanges),
        decision_latency_s=time.perf_counter() - t0,
    )
