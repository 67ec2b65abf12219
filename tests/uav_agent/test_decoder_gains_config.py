"""The motion decoder's gains are reachable from the scenario: agents.decoder_gains overrides DecoderGains fields
by name (the real decoder gets them), and a name DecoderGains does not have refuses the episode, naming it."""

from __future__ import annotations

from dataclasses import fields

from skylane.cognition.memory import InProcessMemory
from skylane.schemas import AgentAssignment, ScenarioConfig
from skylane.sim.drone import load_drone_model
from skylane.uav_agent.decoder import DecoderGains
from skylane.uav_agent.host import AgentHost


def _assign(host: AgentHost, gains: dict):
    sc = ScenarioConfig.model_validate(
        {"n_uavs": 1, "agents": {"tele_selector": "stay", "ddqn_checkpoint": None, "decoder_gains": gains}}
    )
    return host.assign(
        AgentAssignment(
            episode_id="ep1", tick=0, host_id="h1", uav_ids=[0], drone=load_drone_model(),
            targets_m=[(900.0, 100.0, 150.0)], n_bs=4, scenario=sc,
        )
    )  # fmt: skip


def test_overrides_reach_the_decoder_and_the_rest_keep_their_defaults():
    host = AgentHost("h1", InProcessMemory())
    assert _assign(host, {"lookahead_m": 55.0, "att_zeta": 0.7}).accepted
    g = host._episodes["ep1"].decoder.gains
    assert (g.lookahead_m, g.att_zeta) == (55.0, 0.7)
    default = DecoderGains()
    assert all(
        getattr(g, f.name) == getattr(default, f.name) for f in fields(g) if f.name not in {"lookahead_m", "att_zeta"}
    )


def test_no_overrides_is_the_tuned_default_and_a_bad_name_is_refused():
    host = AgentHost("h1", InProcessMemory())
    assert _assign(host, {}).accepted and host._episodes["ep1"].decoder.gains == DecoderGains()
    ack = _assign(AgentHost("h1", InProcessMemory()), {"lookahead": 55.0})
    assert not ack.accepted and "agents.decoder_gains" in ack.detail and "'lookahead'" in ack.detail
