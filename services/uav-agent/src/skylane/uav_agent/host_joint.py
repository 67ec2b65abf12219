"""The agent host's tick under a joint policy (``agents.motion_selector: joint``, :mod:`.joint`).

Every ``agents.joint.period_ticks`` (and for a UAV without an intent yet) the policy picks each UAV's intent (a
catalogue directive for G) and tele action together; the reward vectors booked in between are the open
decision step's reward. No edge policy, no memory and no reflection run (the joint policy is not a reasoner).
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from skylane.cognition.discretize import batch_kinematics
from skylane.schemas import ActionBatch, DirectiveChange, ObservationBatch
from skylane.schemas.base import TICK_SCHEMA_VERSION
from skylane.schemas.intents import intent

from .host_episode import HostEpisode, no_actions
from .joint import arrived_mask
from .joint_state import joint_inputs


def act_joint(ep: HostEpisode, batch: ObservationBatch, rows: np.ndarray, t0: float, host_id: str) -> ActionBatch:
    """One tick under a joint policy: book the rewards into the open decision steps; every
    ``ep.period`` ticks (and for a UAV without an intent yet) close the steps with the new state, ask the
    policy for intent × tele, hand changed intents to G; every tick G gives the RPMs. No edge policy, no
    memory and no reflection run (the joint policy is not a reasoner)."""
    r = ep.rows
    k, n = batch.tick, batch.n
    if batch.final_uav_ids:
        _finals(ep, batch, host_id)
    if n == 0:
        hook = getattr(ep.joint, "finals", None)  # the env's hand-off reports the last rewards outward
        if hook is not None and batch.final_uav_ids:
            hook(batch)
        return no_actions(ep.id, k, t0)
    kin = batch_kinematics(batch)
    r.set_kinematics(rows, kin)
    r.note_haps_directives(batch, rows)
    if batch.last_reward is not None:
        r.jp_r[rows] += np.asarray(batch.last_reward, dtype=np.float64).reshape(n, -1)[:, :4]
        r.jp_n[rows] += 1
    full = rows is r.all_rows
    cur = r.intent[rows]
    decide = np.arange(n) if k % ep.period == 0 else np.flatnonzero(cur < 0)
    tele = np.zeros(n, dtype=np.int64)
    directives: list[DirectiveChange] = []
    outcomes: Counter = Counter()
    if len(decide):
        t_dec = time.perf_counter()
        states, mask = joint_inputs(
            batch,
            r.last_rpm[rows],
            r.offloaded[rows],
            cur,
            n_bs=ep.n_bs,
            rpm_max=ep.drone.rpm_max,
            sim=ep.sc.sim,
            quota_per_node=ep.sc.channel.quota_per_node,
            kinematics=kin,
        )
        if len(decide) < n:
            states, mask = states[decide], mask[decide]
        rr = rows[decide]
        ids = [batch.uav_ids[j] for j in decide.tolist()]
        op = np.flatnonzero(r.jp_open[rr])
        if len(op):  # the previous decision step of these UAVs ends in this state
            ro = rr[op]
            r_mean = r.jp_r[ro] / np.maximum(r.jp_n[ro], 1)[:, None]
            ep.joint.observe(
                [ids[j] for j in op.tolist()], r.jp_s[ro], r.jp_a[ro], r_mean, states[op],
                np.zeros(len(op), dtype=np.float32),
            )  # fmt: skip
        fresh = [ids[j] for j in np.flatnonzero(cur[decide] < 0).tolist()]
        if fresh:
            ep.joint.start(fresh)
        actions = np.asarray(ep.joint.act(ids, states, mask, batch), dtype=np.int64)
        intents, tele[decide] = np.divmod(actions, ep.n_bs + 2)
        r.jp_s[rr], r.jp_a[rr], r.jp_r[rr], r.jp_n[rr], r.jp_open[rr] = states, actions, 0.0, 0, True
        latency = time.perf_counter() - t_dec
        for j, i, it in zip(decide.tolist(), rr.tolist(), intents.tolist(), strict=True):
            if r.intent[i] == it:  # an intent chosen again is held, not restarted (docs/agents.md)
                continue
            d = intent(it)
            r.intent[i], r.directive[i] = it, d
            ep.decoder.set_directive(i, d, r.kin[i, 0:3], r.targets[i])
            change = DirectiveChange(
                uav_id=batch.uav_ids[j], directive=d, source=ep.joint.label, decision_latency_s=latency
            )
            directives.append(change)
        outcomes[ep.joint.label] += len(decide)
    rpm_all = np.asarray(ep.decoder.act(r.kin[:, 0:3], r.kin[:, 3:6], r.kin[:, 6:9], r.kin[:, 9:12]), dtype=np.float64)
    r.last_rpm[:] = rpm_all
    rpm = rpm_all if full else rpm_all[rows]
    return ActionBatch.build(
        schema_version=TICK_SCHEMA_VERSION,
        episode_id=ep.id,
        tick=k,
        uav_ids=list(batch.uav_ids),
        rpm=rpm,
        tele_kind=ep.table.kind[tele],
        tele_target=ep.table.target[tele],
        directives=directives,
        reflections=[],
        exchanges=[],
        outcomes=dict(outcomes),
        decision_latency_s=time.perf_counter() - t0,
    )


def _finals(ep: HostEpisode, batch: ObservationBatch, host_id: str) -> None:
    """UAVs that stopped flying: their last reward closes their open decision step. Before the episode's
    last tick the stop is the UAV's own end (crash, mission done, out of the airspace): a terminal
    transition; at the episode's end it is a truncation and the step is dropped unfinished."""
    r = ep.rows
    try:
        fr = np.asarray([r.row[u] for u in batch.final_uav_ids], dtype=np.int64)
    except KeyError as exc:
        raise ValueError(f"final UAV {exc.args[0]} is not assigned to host {host_id!r}") from None
    r_f = np.asarray(batch.final_rewards, dtype=np.float64).reshape(len(fr), -1)[:, :4]
    r.jp_r[fr] += r_f
    r.jp_n[fr] += 1
    op = np.flatnonzero(r.jp_open[fr])
    if len(op) and batch.tick < ep.sc.n_ticks:
        ro = fr[op]
        r_mean = r.jp_r[ro] / np.maximum(r.jp_n[ro], 1)[:, None]
        ep.joint.observe(
            [batch.final_uav_ids[j] for j in op.tolist()], r.jp_s[ro], r.jp_a[ro], r_mean, r.jp_s[ro],
            np.ones(len(op), dtype=np.float32), arrived=arrived_mask(r.kin[ro], r.targets[ro], ep.sc.sim),
        )  # fmt: skip
    r.jp_open[fr] = False
