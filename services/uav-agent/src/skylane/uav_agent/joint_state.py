"""The learned baselines' input: the joint state of all UAVs of a host at once, and the joint action mask.

The joint policies (``agents.motion_selector: joint``, docs/agents.md) choose an intent × tele action per
UAV, so their state is the UAV's partial observation for both jobs: the tele state the tele DDQN sees
(:mod:`.tele_state`), plus what motion needs — φ(o) of :mod:`skylane.cognition.discretize` (target offset
and distance, velocity, altitude in the band, the closest neighbour's offset and closing speed, the
neighbour count, link and HAPS-directive flags, attitude) — and the intent the UAV is flying now.

Layout of one row (``joint_state_dim(B) = tele_state_dim(B) + UAV_EMBED_DIM + N_INTENTS``; 69 for B = 4):

=================  ==================  ==============================================================
tele state         25 + 3·B            :mod:`.tele_state`, with a_mot = the RPMs G gave on the previous
                                       tick (the action being flown when the policy decides)
φ(o)               22                  ``UAV_EMBED_NAMES``, each roughly in [−1, 1]
current intent     N_INTENTS (10)      one-hot of the catalogue intent being flown; all 0 before the first
=================  ==================  ==============================================================

Joint actions follow :func:`skylane.schemas.intents.split_joint_action`: a = intent · (B + 2) + tele.
The mask allows every intent with each tele action the tele mask allows.
"""

from __future__ import annotations

import numpy as np

from skylane.cognition.discretize import UAV_EMBED_DIM, UavArrays, batch_kinematics, uav_embeddings
from skylane.schemas import ObservationBatch
from skylane.schemas.intents import N_INTENTS, joint_action_count
from skylane.schemas.sim_config import SimConfig

from .tele_state import tele_inputs, tele_state_dim

#: Bumped when the layout above changes; stored with every joint checkpoint and checked at load.
JOINT_STATE_VERSION = "1"


def joint_state_dim(n_bs: int) -> int:
    return tele_state_dim(n_bs) + UAV_EMBED_DIM + N_INTENTS


def joint_inputs(
    batch: ObservationBatch,
    rpm: np.ndarray,
    offloaded: np.ndarray,
    intent_now: np.ndarray,
    *,
    n_bs: int,
    rpm_max: float,
    sim: SimConfig,
    quota_per_node: int,
    kinematics: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(states (n, joint_state_dim(B)) float32, joint mask (n, N_INTENTS·(B+2)) bool) for the n UAVs of the
    batch. ``rpm`` (n, 4): the RPMs being flown; ``offloaded`` (n,) bool; ``intent_now`` (n,) int, the
    intent index each UAV flies (−1: none yet). ``kinematics``: the batch's (n, 12), when converted already."""
    n = batch.n
    tele_dim = tele_state_dim(n_bs)
    if kinematics is None and n:
        kinematics = batch_kinematics(batch)
    states = np.zeros((n, joint_state_dim(n_bs)), dtype=np.float32)
    tele, tele_mask = tele_inputs(
        batch,
        rpm,
        offloaded,
        n_bs=n_bs,
        rpm_max=rpm_max,
        airspace_m=sim.airspace_m,
        quota_per_node=quota_per_node,
        kinematics=kinematics,
    )
    if n == 0:
        return states, np.zeros((0, joint_action_count(n_bs)), dtype=bool)
    states[:, :tele_dim] = tele
    arrays = UavArrays.of_batch(batch, list(range(n)), kinematics)
    states[:, tele_dim : tele_dim + UAV_EMBED_DIM] = uav_embeddings(arrays, sim)
    cur = np.asarray(intent_now, dtype=np.int64)
    has = cur >= 0
    states[np.flatnonzero(has), tele_dim + UAV_EMBED_DIM + cur[has]] = 1.0
    return states, joint_mask(tele_mask)


def joint_mask(tele_mask: np.ndarray) -> np.ndarray:
    """(n, N_INTENTS·(B+2)) bool: every intent, with the tele actions ``tele_mask`` (n, B+2) allows."""
    m = np.asarray(tele_mask, dtype=bool)
    return np.broadcast_to(m[:, None, :], (m.shape[0], N_INTENTS, m.shape[1])).reshape(m.shape[0], -1).copy()
