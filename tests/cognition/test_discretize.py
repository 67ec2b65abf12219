"""T(·) and φ(·): bands at their edges, fixed embedding dimension, text helpers."""

from __future__ import annotations

import numpy as np
import pytest
from uav_builders import meta, nb, obs

from skylane.cognition.discretize import (
    HAPS_EMBED_DIM,
    UAV_EMBED_DIM,
    describe_haps_action,
    describe_uav_action,
    features_text,
    haps_embedding,
    haps_features,
    risk_level,
    signal_band,
    uav_embedding,
    uav_features,
)
from skylane.schemas import (
    HapsActionKind,
    HapsDirective,
    Maneuver,
    SemanticDirective,
    SimConfig,
    TeleAction,
    TeleKind,
)


@pytest.mark.parametrize(
    ("sinr", "band"), [(None, "outage"), (-0.1, "weak"), (0.0, "fair"), (4.9, "fair"), (5.0, "good"), (15.0, "strong")]
)
def test_signal_bands(sinr, band):
    assert signal_band(sinr) == band


def test_risk_levels_by_distance_and_closing_speed():
    d_safe = 5.0
    assert risk_level(None, 0.0, d_safe) == "none"
    assert risk_level(7.0, 0.0, d_safe) == "imminent"  # < 1.5 d_safe
    assert risk_level(14.0, 0.0, d_safe) == "high"
    assert risk_level(19.0, 0.0, d_safe) == "medium"  # < 4 d_safe, whatever the motion
    assert risk_level(29.0, 0.0, d_safe) == "low"  # flying alongside at 29 m: ordinary corridor traffic
    assert risk_level(29.0, 1.0, d_safe) == "medium"  # < 6 d_safe and closing
    assert risk_level(50.0, 0.0, d_safe) == "low"
    assert risk_level(50.0, 50.0, d_safe) == "imminent"  # ttc = 0.9 s
    assert risk_level(50.0, 20.0, d_safe) == "high"  # ttc = 2.25 s
    assert risk_level(50.0, -20.0, d_safe) == "low"  # opening


def test_uav_features_free_corridor():
    f = uav_features(obs())
    assert f == {
        "signal": "good",
        "risk": "none",
        "threat": "none",
        "traffic": "sparse",
        "progress": "far",
        "heading": "on_track",
        "altitude": "low",
        "serving": "bs2",
        "haps_directive": "none",
    }


def test_threat_bearing_relative_to_track():
    # Track heads +x; a neighbour at +y is on the left, at -y on the right, ahead at +x, above at +z.
    cases = {(10.0, 0.0, 0.0): "ahead", (-10.0, 0, 0): "behind", (0, 10.0, 0): "left", (0, -10.0, 0): "right"}
    cases |= {(0, 0, 10.0): "above", (1.0, 0, -10.0): "below"}
    for rel, want in cases.items():
        assert uav_features(obs(neighbours=[nb(rel)]))["threat"] == want, rel
    # Heading −x flips left/right.
    f = uav_features(obs(target_m=(0.0, 100.0, 150.0), neighbours=[nb((0, 10.0, 0))]))
    assert f["threat"] == "right"


def test_progress_altitude_serving_directive():
    sim = SimConfig()
    assert uav_features(obs(target_m=(105.0, 100.0, 150.0)), sim)["progress"] == "arrived"
    assert uav_features(obs(target_m=(150.0, 100.0, 150.0)), sim)["progress"] == "near"
    assert uav_features(obs(position_m=(100.0, 100.0, 90.0)))["altitude"] == "below_band"
    assert uav_features(obs(position_m=(100.0, 100.0, 290.0)))["altitude"] == "high"
    assert uav_features(obs(serving_node=-1))["serving"] == "haps"
    assert uav_features(obs(serving_node=None, sinr_db=None))["serving"] == "none"
    assert uav_features(obs(haps_directive="offload"))["haps_directive"] == "offload"
    assert uav_features(obs(velocity_mps=(0.0, 5.0, 0.0)))["heading"] == "off_track"
    four = [nb((20.0 + i, 30.0, 0.0), uid=i + 1) for i in range(4)]
    assert uav_features(obs(neighbours=four))["traffic"] == "dense"


def test_uav_embedding_fixed_dim_and_distance_tracks_similarity():
    a = uav_embedding(obs())
    assert a.shape == (UAV_EMBED_DIM,) and a.dtype == np.float32
    assert uav_embedding(obs(serving_node=None, sinr_db=None, neighbours=[nb((5, 0, 0))])).shape == (UAV_EMBED_DIM,)
    near = uav_embedding(obs(position_m=(105.0, 100.0, 150.0)))
    far = uav_embedding(obs(position_m=(600.0, 700.0, 280.0), neighbours=[nb((5.0, 0, 0))]))
    assert np.linalg.norm(a - near) < np.linalg.norm(a - far)
    assert np.all(np.abs(far) <= 2.0)


def test_haps_features_and_embedding():
    f = haps_features(meta())
    assert f["load"] == "violated" and f["haps_users"] == "3" and f["bs_congestion"] == "full"
    assert f["weakest_user"] == "good" and f["headroom_mbps"] == "-20"
    assert haps_features(meta(load=40e6))["load"] == "low"
    e = haps_embedding(meta(offloaded=(4,), cand=[0, 0, 0, 0, 20e6, 0]))
    assert e.shape == (HAPS_EMBED_DIM,) and e.dtype == np.float32
    assert e[0] == pytest.approx(1.2) and e[6] == pytest.approx(0.2)


def test_text_helpers():
    d = SemanticDirective(maneuver=Maneuver.climb, speed_mps=6.0, altitude_change_m=10.0)
    assert (
        describe_uav_action(d, TeleAction(kind=TeleKind.handover, target_bs=3))
        == "climb +10 m at 6 m/s; tele handover bs3"
    )
    assert describe_uav_action(None, TeleAction()) == "tele stay"
    assert describe_haps_action(
        HapsDirective(episode_id="e", tick=0, action=HapsActionKind.offload, uav_ids=[7, 3])
    ) == ("offload [3, 7]")
    assert features_text({"a": "x", "b": "y"}) == "a=x; b=y"


def test_a_batch_of_uavs_discretizes_as_each_uav_alone():
    """T(·) and φ(·) of several UAVs at once (rows of an ObservationBatch, any order) equal each UAV's own."""
    from skylane.cognition.discretize import UavArrays, closest_neighbour, uav_embeddings, uav_features_many
    from skylane.schemas import ObservationBatch

    os_ = [
        obs(uav_id=0),
        obs(uav_id=1, neighbours=[nb((30.0, 5.0, 0.0), (-3.0, 0, 0), 2), nb((8.0, 0, 1.0), (0, 0, 0), 3)]),
        obs(uav_id=2, serving_node=None, sinr_db=None, haps_directive="offload", position_m=(50.0, 60.0, 90.0)),
        obs(uav_id=3, serving_node=-1, velocity_mps=(0.2, 0, 0), neighbours=[nb((0, 0, -12.0), uid=4)] * 2),
        obs(uav_id=4, target_m=(100.0, 100.0, 150.0), haps_directive="recall", euler_rad=(0.1, -0.2, 3.0)),
    ]
    batch = ObservationBatch.of(os_, None)
    for rows in ([0, 1, 2, 3, 4], [3, 1], [4]):
        a = UavArrays.of_batch(batch, rows)
        assert uav_features_many(a) == [uav_features(os_[j]) for j in rows]
        np.testing.assert_array_equal(uav_embeddings(a), np.stack([uav_embedding(os_[j]) for j in rows]))
    # the closest of two neighbours, and the first of two at the same distance
    rel, d, _ = closest_neighbour(os_[1])
    assert tuple(rel) == (8.0, 0.0, 1.0) and abs(d - np.hypot(8.0, 1.0)) < 1e-12
    assert closest_neighbour(os_[0]) is None
