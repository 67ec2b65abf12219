"""Regression: two UAVs of the paper-m30 mixed traffic (seed 30, UAVs 26 and 27) that entered the central
no-fly zone with the rule reasoners. UAV 26 flies north on a track 91 m from the zone's centre; meeting UAV 27
(westbound) it changes lane left, toward the zone, twice. Before the fix the lane moved into the zone, the
decoder's safety net turned it onto the far tangent, and the episode counted 132 no-fly UAV-ticks with one of
the two missions completed; now the lane change stops at the zone's buffer and both arrive."""

from __future__ import annotations

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeState, Maneuver, ScenarioConfig, scenarios
from skylane.uav_agent.decoder import MotionDecoder

#: generate_missions(paper-m30 sim, 30 UAVs, default_rng(30))[26, 27], rounded to the centimetre
MISSIONS = [
    {"origin_m": (530.14, 149.73, 259.30), "target_m": (649.10, 819.60, 139.57)},
    {"origin_m": (834.46, 379.58, 259.34), "target_m": (225.38, 408.61, 139.70)},
]
LANE_CHANGES = (Maneuver.lane_change_left, Maneuver.lane_change_right)


def test_rule_lane_changes_in_mixed_traffic_stay_out_of_the_no_fly_zone(tmp_path, monkeypatch) -> None:
    clipped = []  # (UAV, offset asked, offset kept) of lane changes the decoder narrowed
    set_directive = MotionDecoder.set_directive

    def spy(self, i, directive, position_m, target_m):  # the real method, observed
        before = float(self.lane_offset_m[i])
        set_directive(self, i, directive, position_m, target_m)
        if directive.maneuver in LANE_CHANGES:
            side = 1.0 if directive.maneuver is Maneuver.lane_change_left else -1.0
            asked = before + side * directive.lane_offset_m
            if abs(float(self.lane_offset_m[i]) - asked) > 1e-9:
                clipped.append((i, asked, float(self.lane_offset_m[i])))

    monkeypatch.setattr(MotionDecoder, "set_directive", spy)
    data = scenarios.load("paper-m30").model_dump()
    data.update(n_uavs=2, duration_s=60)
    data["sim"]["missions"] = MISSIONS
    sc = ScenarioConfig.model_validate(data)
    memory = {"memory": "inprocess"}
    with InProcessStack(settings_overrides={"uav-agent": memory, "haps-meta": memory}) as stack:
        st = run_over_bus(stack.bus, EpisodeStart(episode_id="no-fly", scenario=sc, runs_dir=str(tmp_path)), False)
    assert st.state is EpisodeState.completed, st.reason
    assert st.metrics["no_fly_entries"] == 0
    assert st.metrics["mission_completion"] == 1.0
    assert clipped, "the scenario no longer asks for a lane change into the zone: it tests nothing"
