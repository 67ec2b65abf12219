"""Both tiers' reports reach the bus by one route, the sim: a HAPS reflection travels in its HapsDirective,
the sim counts it (metrics.json reflections.haps) and publishes it on events/reflection, as a host's."""

from __future__ import annotations

import threading

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, HapsDirective, Reflection, ScenarioConfig, keys, scenarios


def test_a_haps_reflection_is_counted_and_published_by_the_sim(tmp_path):
    data = scenarios.load("default").model_dump()
    # 12 s: HAPS decisions at ticks 0, 100, 200; the last two score the one before and, with a threshold no
    # R_HAPS reaches, both reflect
    data.update(n_uavs=4, duration_s=12.0, name="haps-reports")
    data["haps"]["reflection_threshold"] = 1e12
    data["agents"]["memory_fresh"] = True
    sc = ScenarioConfig.model_validate(data)
    over = {"memory-store": {"db_path": str(tmp_path / "mem.sqlite")}}
    got: dict[str, list] = {"reflection": [], "haps": []}
    lock = threading.Lock()

    def keep(kind):
        def on(msg, _key):
            with lock:
                got[kind].append(msg)

        return on

    with InProcessStack(settings_overrides=over) as stack:
        stack.bus.subscribe(keys.events("ep-hr", "reflection"), Reflection, keep("reflection"))
        stack.bus.subscribe(keys.events("ep-hr", "haps"), HapsDirective, keep("haps"))
        st = run_over_bus(stack.bus, EpisodeStart(episode_id="ep-hr", scenario=sc, runs_dir=str(tmp_path)), False)
    m = st.metrics
    assert m["state"] == "completed" and m["haps_actions"] and sum(m["haps_actions"].values()) == 3
    assert m["reflections"].get("haps") == 2
    haps_refl = [r for r in got["reflection"] if r.tier == "haps"]
    assert [r.tick for r in haps_refl] == [0, 100] and all(r.agent_id == "haps" for r in haps_refl)
    assert len(got["haps"]) == 3 and all(d.reflections == [] and d.exchanges == [] for d in got["haps"])
