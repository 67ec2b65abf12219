"""The shipped checkpoints of the joint policies (the learned baselines) and how ``agents.joint.checkpoint``
names one: ``default`` (training seed 0, what the methods fly), ``seed<S>`` (the slot of training seed S), a
path, or None (untrained). No torch here: the lab checks an experiment's checkpoints before a sweep starts."""

from __future__ import annotations

import re
from pathlib import Path

from skylane.schemas.joint_config import JointAlgorithm, JointPolicyConfig

DATA = Path(__file__).parent / "data"
#: The shipped checkpoints behind ``agents.joint.checkpoint: default``, by algorithm; the JSON beside each
#: (same stem) records how it was trained (the command, budget, seeds, B, action space, versions).
DEFAULT_CHECKPOINTS: dict[JointAlgorithm, Path] = {
    JointAlgorithm.ddqn: DATA / "ddqn_joint_default.pt",
    JointAlgorithm.envelope: DATA / "envelope_default.pt",
}
#: ``agents.joint.checkpoint: seed<S>``: the shipped checkpoint of training seed S of the algorithm ('default' is
#: training seed 0, the one the methods fly; ``seed0`` names it too).
SEED_SLOT = re.compile(r"^seed(\d{1,3})$")


def seed_slot(default: Path, seed: int) -> Path:
    """The slot of training seed ``seed`` beside the shipped ``default`` checkpoint: ``default`` itself for
    seed 0, else its name with ``_s<seed>`` for ``_default`` (``ddqn_joint_default.pt`` → ``ddqn_joint_s2.pt``)."""
    return default if seed == 0 else default.with_name(default.name.replace("_default.pt", f"_s{seed}.pt"))


def shipped_checkpoint(algorithm: JointAlgorithm, seed: int = 0) -> Path:
    """The shipped checkpoint of ``algorithm`` trained with training seed ``seed`` (:func:`seed_slot`;
    ``skylane lab train ship RUN --slot seed`` installs it, with its record beside it)."""
    return seed_slot(DEFAULT_CHECKPOINTS[algorithm], seed)


LABELS = {
    JointAlgorithm.ddqn: "ddqn-joint",
    JointAlgorithm.envelope: "envelope-morl",
    JointAlgorithm.external: "external",
}


def resolve_joint_checkpoint(cfg: JointPolicyConfig) -> Path | None:
    """agents.joint.checkpoint → a file: 'default' = the shipped one of the algorithm, 'seed<S>' = its shipped
    checkpoint of training seed S, None = untrained, else a path."""
    if cfg.checkpoint is None:
        return None
    slot = SEED_SLOT.match(cfg.checkpoint)
    if cfg.checkpoint == "default" or slot:
        path = shipped_checkpoint(cfg.algorithm, int(slot.group(1)) if slot else 0)
        if not path.is_file():
            raise ValueError(
                f"no shipped checkpoint {path.name} of {LABELS[cfg.algorithm]} (agents.joint.checkpoint="
                f"{cfg.checkpoint!r}); train one with 'skylane lab train {LABELS[cfg.algorithm]} --seed S' and "
                "install it with 'skylane lab train ship RUN --slot seed', or give a path"
            )
        return path
    path = Path(cfg.checkpoint)
    if not path.is_file():
        raise ValueError(
            f"joint checkpoint {str(path)!r} not found (agents.joint.checkpoint={cfg.checkpoint!r}, algorithm "
            f"{cfg.algorithm.value}); train one with 'skylane lab train {LABELS[cfg.algorithm]}' or set it to null"
        )
    return path
