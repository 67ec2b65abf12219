"""Who picks a UAV's motion: the edge policy's directives (the framework) or a learned joint policy (the
learned baselines), and how the joint policy is configured (part of the scenario, ``agents``).

A joint policy chooses one action per UAV from intents × tele actions (:mod:`skylane.schemas.intents`:
intent index × (stay, hand over to BS b, request HAPS)); the intent is a catalogue directive that the same
motion decoder G flies, so a comparison with the framework isolates the decision-maker (docs/agents.md).
"""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from .base import Model


class MotionSelector(str, Enum):
    directive = "directive"  # the edge policy (rule / LLM) sets directives on LLM and HAPS ticks (the framework)
    joint = "joint"  # a learned joint policy picks intent × tele action per UAV (agents.joint)


class JointAlgorithm(str, Enum):
    ddqn = "ddqn"  # 'ddqn-joint': Double DQN over the joint space, parameters shared by the UAVs of a host
    envelope = "envelope"  # 'envelope-morl': Envelope Q-learning (Yang et al. 2019), at a preference vector
    # the actions come from an RL environment's step() (skylane.lab.env, action_space 'joint'); only an
    # in-process host with an environment attached accepts it
    external = "external"


class JointPolicyConfig(Model):
    """The joint policy of ``agents.motion_selector: joint`` (ignored otherwise)."""

    algorithm: JointAlgorithm = Field(default=JointAlgorithm.ddqn, description="Which learned policy decides.")
    checkpoint: str | None = Field(
        default="default",
        description="'default' = the shipped checkpoint of the algorithm (uav_agent/data, training seed 0); "
        "'seed<S>' = its shipped checkpoint of training seed S; a path; None = untrained.",
    )
    period_ticks: int | None = Field(
        default=None,
        ge=1,
        description="Ticks between decisions (intent and tele action together); None = agents.llm_period_ticks "
        "(T_LLM, the framework's directive cadence). Between decisions G flies the intent and the tele action "
        "is 'stay'.",
    )
    preference: tuple[float, ...] | None = Field(
        default=None,
        description="Envelope: the preference vector w over its objectives that it acts on (non-negative, "
        "summing to 1); None = the checkpoint's evaluation preference. Ignored by the other algorithms.",
    )
