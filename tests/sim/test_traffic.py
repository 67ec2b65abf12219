"""Traffic generators: 'corridor' is the original one bit for bit; 'mixed' missions are valid and, flown straight
with no avoidance, produce head-on and crossing close encounters (pairs closer than 2·d_safe)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from skylane.cognition.rule import RuleUavParams
from skylane.schemas import NoFlyZone, SimConfig
from skylane.schemas.intents import INTENTS
from skylane.sim.missions import generate_missions, mixed_boxes, validate_scenario

SEEDS = range(10)


def _missions(cfg: SimConfig, m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    validate_scenario(cfg, m)
    return generate_missions(cfg, m, np.random.default_rng(seed))


def test_corridor_traffic_is_the_original_generator_bit_for_bit() -> None:
    # digests of the generator before traffic modes existed (git c5a46d7), so old seeds fly the same missions
    cfg = SimConfig()
    assert cfg.traffic.value == "corridor"
    for seed, m, digest in ((0, 30, "3cf3a06c80fb1135"), (7, 10, "ef8d3035f4356dc1"), (30, 30, "d78767b7b6341e0c")):
        o, t = _missions(cfg, m, seed)
        assert hashlib.sha256(np.concatenate([o, t]).tobytes()).hexdigest()[:16] == digest


def _pairwise_min(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return float((d + np.eye(len(p)) * 1e9).min())


@pytest.mark.parametrize("m", [5, 10, 15, 20, 25, 30])
def test_mixed_missions_are_inside_the_airspace_outside_zones_and_separated(m: int) -> None:
    zone = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)
    cfg = SimConfig(traffic="mixed", no_fly_zones=[zone])
    lo_z, hi_z = cfg.altitude_band_m
    for seed in SEEDS:
        o, t = _missions(cfg, m, seed)
        for pts in (o, t):
            assert pts.shape == (m, 3)
            assert np.all(pts[:, :2] > 0) and np.all(pts[:, :2] < cfg.airspace_m[:2])
            assert np.all((pts[:, 2] > lo_z) & (pts[:, 2] < hi_z))
            assert np.all(np.hypot(pts[:, 0] - 500.0, pts[:, 1] - 500.0) > zone.radius_m)
            if m > 1:
                assert _pairwise_min(pts) > 2 * cfg.d_safe_m
        np.testing.assert_array_equal(o, _missions(cfg, m, seed)[0])  # seeded
        assert np.linalg.norm(t - o, axis=1).min() > 300.0  # every mission crosses the airspace


def test_mixed_missions_fly_four_directions_and_change_altitude() -> None:
    cfg = SimConfig(traffic="mixed")
    o, t = _missions(cfg, 30, 3)
    d = t - o
    heading = np.round(np.degrees(np.arctan2(d[:, 1], d[:, 0])) / 90.0).astype(int) % 4  # 0 E, 1 N, 2 W, 3 S
    assert sorted(np.bincount(heading, minlength=4).tolist()) == [7, 7, 8, 8]  # crossing_share 0.5, both ways
    climbs = np.abs(d[:, 2])
    assert (climbs > cfg.spawn_spacing_m / 2).mean() > 0.4  # lane changes between flight levels
    # every origin/target lies in the end box of its flow
    boxes = [b for _, b in mixed_boxes(cfg)]
    for pts in (o, t):
        inside = [np.all((pts >= b.lo) & (pts <= b.hi), axis=1) for b in boxes]
        assert np.all(np.sum(inside, axis=0) == 1)


def _straight_flights(o: np.ndarray, t: np.ndarray, speed_mps: float, cfg: SimConfig, duration_s: float = 60.0):
    """Every UAV flies straight to its target at ``speed_mps``, no avoidance; it leaves the airspace once within
    target_radius_m (as the world retires it). Returns positions (T, M, 3), active (T, M), unit directions (M, 3)."""
    n = round(duration_s * cfg.decision_hz)
    d = t - o
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    s = np.minimum(speed_mps * cfg.tick_s * np.arange(1, n + 1)[:, None], length[None])  # (T, M)
    pos = o[None] + s[..., None] * u[None]
    active = np.vstack([np.ones((1, len(o)), bool), (length[None] - s)[:-1] >= cfg.target_radius_m])
    return pos, active, u


def _close_encounters(pos: np.ndarray, active: np.ndarray, u: np.ndarray, d_close: float) -> dict[str, int]:
    """Pairs entering d_close (a pair staying close counts once), by geometry of their tracks."""
    i, j = np.triu_indices(pos.shape[1], 1)
    dist = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)  # (T, P)
    close = (dist < d_close) & active[:, i] & active[:, j]
    entered = close & ~np.vstack([np.zeros((1, close.shape[1]), bool), close[:-1]])
    per_pair = entered.sum(axis=0)
    cos = np.einsum("pk,pk->p", u[i], u[j])
    return {
        "head_on": int(per_pair[cos < -0.7].sum()),
        "crossing": int(per_pair[(cos >= -0.7) & (cos < 0.7)].sum()),
        "same_way": int(per_pair[cos >= 0.7].sum()),
    }


def test_close_encounter_counter_on_hand_built_tracks() -> None:
    cfg = SimConfig()
    o = np.array([[0.0, 0.0, 150.0], [200.0, 3.0, 150.0], [100.0, -100.0, 150.0], [0.0, 50.0, 150.0]])
    t = np.array([[200.0, 0.0, 150.0], [0.0, 3.0, 150.0], [100.0, 100.0, 150.0], [200.0, 50.0, 150.0]])
    pos, active, u = _straight_flights(o, t, 10.0, cfg, duration_s=20.0)
    # 0 and 1 meet head-on 3 m apart at x = 100 at t = 10 s, exactly where 2 crosses them; 3 stays 50 m away
    assert _close_encounters(pos, active, u, 2 * cfg.d_safe_m) == {"head_on": 1, "crossing": 2, "same_way": 0}


@pytest.mark.parametrize("speed_mps", [INTENTS["cruise"].speed_mps, RuleUavParams().cruise_speed_mps])
def test_mixed_traffic_at_m30_needs_avoiding(speed_mps: float) -> None:
    cfg = SimConfig(traffic="mixed")
    totals = {"head_on": 0, "crossing": 0, "same_way": 0}
    for seed in SEEDS:
        o, t = _missions(cfg, 30, seed)
        c = _close_encounters(*_straight_flights(o, t, speed_mps, cfg), 2 * cfg.d_safe_m)
        assert sum(c.values()) >= 5, (seed, c)
        assert c["head_on"] >= 1, (seed, c)
        totals = {k: totals[k] + v for k, v in c.items()}
    assert totals["crossing"] >= len(SEEDS)  # crossing encounters too, on average one or more per episode


def test_corridor_traffic_hardly_meets() -> None:
    # what mixed traffic fixes: in the corridor every UAV flies west → east, so no pair ever meets head-on
    cfg = SimConfig()
    for seed in SEEDS:
        o, t = _missions(cfg, 30, seed)
        assert _close_encounters(*_straight_flights(o, t, 14.0, cfg), 2 * cfg.d_safe_m)["head_on"] == 0


def test_mixed_traffic_refuses_what_does_not_fit() -> None:
    with pytest.raises(ValueError, match="lanes_per_corridor"):
        validate_scenario(SimConfig(traffic="mixed", lanes_per_corridor=1), 50)
    with pytest.raises(ValueError, match=r"lanes_per_corridor .* exceeds"):
        validate_scenario(SimConfig(traffic="mixed", lanes_per_corridor=30), 10)
    zone = NoFlyZone(center_xy_m=(500.0, 200.0), radius_m=40.0)
    with pytest.raises(ValueError, match="south-end"):
        validate_scenario(SimConfig(traffic="mixed", no_fly_zones=[zone]), 10)
    validate_scenario(SimConfig(no_fly_zones=[zone]), 10)  # the corridor's boxes are elsewhere
    with pytest.raises(ValueError, match="crossing of the two corridors"):
        validate_scenario(SimConfig(traffic="mixed", spawn_depth_m=250.0), 10)
