"""A scenario: everything needed to reproduce an episode from (config, seed)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import yaml
from pydantic import Field, model_validator

from .agent_config import AgentConfig, HapsConfig, RewardConfig
from .base import Model
from .channel_config import ChannelConfig
from .sim_config import SimConfig


class EpisodeMode(str, Enum):
    lockstep = "lockstep"
    realtime = "realtime"


class ScenarioConfig(Model):
    name: str = Field(default="default", pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    description: str = ""
    n_uavs: int = Field(default=10, ge=1, le=1000, description="M.")
    seed: int = 0
    duration_s: float = Field(
        default=60.0, gt=0, le=1e7, description="Simulated flight time, s (at most 1e7 s, about 116 days)."
    )
    mode: EpisodeMode = EpisodeMode.lockstep
    speed_factor: float = Field(default=1.0, gt=0, description="Real-time mode: simulated seconds per wall second.")
    sim: SimConfig = Field(default_factory=SimConfig)
    channel: ChannelConfig = Field(default_factory=ChannelConfig)
    agents: AgentConfig = Field(default_factory=AgentConfig)
    haps: HapsConfig = Field(default_factory=HapsConfig)
    rewards: RewardConfig = Field(default_factory=RewardConfig)

    @model_validator(mode="after")
    def _duration_whole_ticks(self) -> ScenarioConfig:
        ticks = self.duration_s * self.sim.decision_hz
        if abs(ticks - round(ticks)) > 1e-6:
            near = max(1, round(ticks)) / self.sim.decision_hz
            raise ValueError(
                f"duration_s ({self.duration_s:g}) must be a whole number of ticks of {self.sim.tick_s:g} s "
                f"(nearest: {near:g})"
            )
        return self

    @model_validator(mode="after")
    def _missions_match(self) -> ScenarioConfig:
        if self.sim.missions is not None and len(self.sim.missions) != self.n_uavs:
            raise ValueError(f"sim.missions lists {len(self.sim.missions)} missions for n_uavs = {self.n_uavs}")
        return self

    def episode_channel(self) -> ChannelConfig:
        """The channel settings an episode of this scenario runs with.

        One world: the channel's area is the sim's airspace. The paper's ablation "w/o meta-controller"
        (``haps.enabled: false``) means greedy association, and nobody guards C_max; with the
        meta-controller, ``haps_admission_control: null`` means its capacity policy is enforced at the
        HAPS node between its decisions (docs/channel-model.md).
        """
        from .channel_config import AssociationMode

        update: dict = {"area_m": self.sim.airspace_m[:2], "airspace_height_m": self.sim.airspace_m[2]}
        if not self.haps.enabled:
            update["association_mode"] = AssociationMode.greedy
        if self.channel.haps_admission_control is None:
            update["haps_admission_control"] = self.haps.enabled
        return self.channel.model_copy(update=update)

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s * self.sim.decision_hz)

    @classmethod
    def from_yaml(cls, path: str | Path) -> ScenarioConfig:
        data = yaml.safe_load(Path(path).read_text()) or {}
        return cls.model_validate(data)
