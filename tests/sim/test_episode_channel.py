"""What the channel of an episode is, derived from the scenario (one world, the paper's ablation)."""

from __future__ import annotations

from skylane.schemas import ScenarioConfig
from skylane.schemas.channel_config import AssociationMode


def test_meta_controller_on_guards_capacity_and_the_area_follows_the_airspace() -> None:
    sc = ScenarioConfig.model_validate({"sim": {"airspace_m": [1200.0, 800.0, 250.0]}})
    ch = sc.episode_channel()
    assert ch.area_m == (1200.0, 800.0) and ch.airspace_height_m == 250.0
    assert ch.association_mode is AssociationMode.controlled and ch.haps_admission_control is True


def test_meta_controller_off_is_greedy_and_unguarded_unless_told_otherwise() -> None:
    ch = ScenarioConfig.model_validate({"haps": {"enabled": False}}).episode_channel()
    assert ch.association_mode is AssociationMode.greedy and ch.haps_admission_control is False
    told = ScenarioConfig.model_validate({"haps": {"enabled": False}, "channel": {"haps_admission_control": True}})
    assert told.episode_channel().haps_admission_control is True
