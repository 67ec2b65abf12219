"""The paper-facing metric definitions on hand-built ticks: all vs vertical (BS ↔ HAPS) handovers, aggregate
data rate, close encounters (pairs entering 2·d_safe), and the per-UAV series layout."""

from __future__ import annotations

import csv
from types import SimpleNamespace

import numpy as np
import pytest

from skylane.schemas.nodes import HAPS, NO_NODE
from skylane.sim.metrics import SERIES_COLUMNS, TICK_COLUMNS, EpisodeMetrics, UavSeries

NONE = np.zeros(0, dtype=np.int64)
H, X = HAPS, NO_NODE  # the HAPS's node code, no node


def _tick(m: EpisodeMetrics, k: int, *, serving, rate, active=None, pos=None, handover=None) -> None:
    n = m.n_uavs
    m.record_tick(
        tick=k,
        rewards=np.zeros((n, 4)),
        active=np.ones(n, dtype=bool) if active is None else np.asarray(active),
        rate_bps=np.asarray(rate, dtype=float),
        wr_bps=np.asarray(rate, dtype=float),
        handover=np.zeros(n, dtype=bool) if handover is None else np.asarray(handover),
        pairs=np.zeros((0, 2), dtype=np.int64),
        haps_users=0,
        haps_load_bps=0.0,
        outage=0,
        denials=[],
        no_fly=NONE,
        out_of_airspace=NONE,
        ground=NONE,
        completed=NONE,
        fallback_actions=0,
        deadline_misses=0,
        serving=serving,
        positions_m=pos,
    )


def test_vertical_handovers_are_the_bs_haps_switches_among_all_handovers() -> None:
    m = EpisodeMetrics(4, 0.05, 1e8)
    r = [1e6] * 4
    _tick(m, 0, serving=[0, 1, H, X], rate=r)  # first tick: nothing to compare with
    _tick(m, 1, serving=[1, H, H, 0], rate=r)  # 0: BS→BS (horizontal), 1: BS→HAPS (vertical), 3: none→BS (no HO)
    _tick(m, 2, serving=[1, 0, 2, X], rate=r)  # 1: HAPS→BS, 2: HAPS→BS (both vertical), 3: lost its node (no HO)
    _tick(m, 3, serving=[1, 0, 2, 1], rate=r, active=[True, True, False, True])  # 3: none→BS again: no HO
    _tick(m, 4, serving=[0, 0, H, 1], rate=r, active=[True, True, False, True])  # 2 inactive: not counted
    rows = m.rows
    assert [x["all_handovers"] for x in rows] == [0, 2, 2, 0, 1]
    assert [x["vertical_handovers"] for x in rows] == [0, 1, 2, 0, 0]
    s = m.summary()
    ut = 4 + 4 + 4 + 3 + 3
    assert s["all_handovers"] == 5 and s["vertical_handovers"] == 3
    assert s["all_handover_probability"] == 5 / ut
    assert s["vertical_handover_probability"] == 3 / ut
    assert s["handovers"] == 0  # the channel's flags (none were given here) stay a separate count


def test_the_first_network_state_is_the_baseline_of_tick_0() -> None:
    """Tick 0's row holds the network state of tick 1; the HAPS's first Offload lands between the two."""
    m = EpisodeMetrics(2, 0.05, 1e8)
    m.on_network_state(0, None, SimpleNamespace(serving_node=[H, H]))
    m.on_network_state(1, None, SimpleNamespace(serving_node=[0, H]))  # later states are no baseline
    _tick(m, 0, serving=[0, H], rate=[1e6, 1e6])
    assert m.rows[0]["all_handovers"] == m.rows[0]["vertical_handovers"] == 1


def test_aggregate_rate_sums_the_uavs_and_averages_over_ticks() -> None:
    m = EpisodeMetrics(3, 0.05, 1e8)
    _tick(m, 0, serving=[0, 0, 0], rate=[100e6, 200e6, 300e6])  # 600 Mb/s
    _tick(m, 1, serving=[0, 0, 0], rate=[100e6, 200e6, 900e6], active=[True, True, False])  # 300 Mb/s
    assert [x["aggregate_rate_mbps"] for x in m.rows] == [600.0, 300.0]
    s = m.summary()
    assert s["aggregate_rate_gbps"] == pytest.approx(0.45, rel=1e-15)  # (0.6 + 0.3) / 2 ticks
    assert s["avg_data_rate_mbps"] == 900.0 / 5  # the per-UAV mean over UAV-ticks, as before


def test_close_encounters_count_pairs_entering_twice_d_safe() -> None:
    m = EpisodeMetrics(3, 0.05, 1e8, close_distance_m=10.0)
    srv, r = [0, 0, 0], [0.0] * 3

    def at(x1: float, x2: float) -> np.ndarray:
        return np.array([[0.0, 0.0, 150.0], [x1, 0.0, 150.0], [x2, 0.0, 150.0]])

    _tick(m, 0, serving=srv, rate=r, pos=at(30.0, 60.0))  # nobody close
    _tick(m, 1, serving=srv, rate=r, pos=at(9.0, 60.0))  # (0, 1) enters
    _tick(m, 2, serving=srv, rate=r, pos=at(8.0, 17.0))  # (0, 1) stays, (1, 2) enters; (0, 2) at 17 m is not close
    _tick(m, 3, serving=srv, rate=r, pos=at(12.0, 17.0))  # (0, 1) leaves, (1, 2) stays
    _tick(m, 4, serving=srv, rate=r, pos=at(9.5, 17.0))  # (0, 1) enters again: a second encounter
    _tick(m, 5, serving=srv, rate=r, pos=at(9.5, 10.0), active=[True, True, False])  # 2 retired: pairs with it go
    assert [x["close_pairs"] for x in m.rows] == [0, 1, 2, 1, 2, 1]
    assert [x["close_encounters"] for x in m.rows] == [0, 1, 1, 0, 1, 0]
    s = m.summary()
    assert s["close_encounters"] == 3 and s["close_pair_ticks"] == 7
    assert s["close_encounter_rate"] == 1.0  # each UAV had one
    assert s["collision_events"] == 0  # collisions (d_safe) are the world's pairs, none were given


def test_tick_columns_and_summary_keep_the_old_names() -> None:
    new = ("aggregate_rate_mbps", "all_handovers", "vertical_handovers", "close_pairs", "close_encounters")
    assert TICK_COLUMNS[-len(new) :] == new  # appended: the old columns keep their places
    assert TICK_COLUMNS[:4] == ("tick", "sim_time_s", "n_active", "mean_r_tran") and len(TICK_COLUMNS) == 22 + 5
    m = EpisodeMetrics(2, 0.05, 1e8)
    _tick(m, 0, serving=[0, H], rate=[1e6, 2e6])
    s = m.summary()
    for key in ("collision_rate", "handover_probability", "avg_data_rate_mbps", "haps_capacity_violation_pct"):
        assert key in s
    assert set(m.rows[0]) == set(TICK_COLUMNS)


def test_uav_series_rows_and_columns(tmp_path) -> None:
    targets = np.array([[100.0, 0.0, 150.0], [0.0, 0.0, 150.0]])
    series = UavSeries(2, 0.05, targets)
    for k in range(3):
        state = SimpleNamespace(
            active=np.array([True, k < 2]),
            positions_m=np.array([[10.0 * k, 0.0, 150.0], [3.0, 4.0, 150.0]]),
            velocities_mps=np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
            euler_rad=np.array([[0.01, -0.02, 0.0], [0.0, 0.0, 0.1]]),
            angular_velocity_radps=np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]]),
        )
        net = SimpleNamespace(
            serving_node=[H, 0 if k < 2 else X],
            sinr_db=[12.5, None if k == 2 else 3.0],
            rate_bps=[2e7, 0.0 if k == 2 else 5e6],
        )
        series.add(k, state, net)
    path = tmp_path / "uav_series.csv"
    series.write(path)
    rows = list(csv.DictReader(path.open()))
    assert tuple(rows[0]) == SERIES_COLUMNS and len(rows) == 3 * 2
    assert [(r["tick"], r["uav"]) for r in rows[:4]] == [("0", "0"), ("0", "1"), ("1", "0"), ("1", "1")]
    last = rows[-2]
    assert last["sim_time_s"] == "0.1" and last["serving_node"] == "-1" and float(last["x_m"]) == 20.0
    assert float(last["distance_to_target_m"]) == 80.0 and float(last["rate_mbps"]) == 20.0
    assert float(last["p_radps"]) == 0.1 and float(last["pitch_rad"]) == -0.02
    gone = rows[-1]
    assert gone["active"] == "0" and gone["serving_node"] == "" and gone["sinr_db"] == ""
    assert float(rows[1]["distance_to_target_m"]) == 5.0
