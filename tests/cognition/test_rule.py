"""The rule reasoners: the UAV rule table and Algorithm 1, each decision checked by hand."""

from __future__ import annotations

from uav_builders import meta, nb, obs

from skylane.cognition.discretize import haps_features, uav_features
from skylane.cognition.policy import HapsContext, OutcomeKind, ReflectionContext, UavContext
from skylane.cognition.rule import RuleHapsPolicy, RuleUavPolicy
from skylane.schemas import HapsActionKind, Maneuver


def decide(o):
    pol = RuleUavPolicy()
    out = pol.decide([UavContext(agent_id="uav-0", tick=o.tick, observation=o, features=uav_features(o))])
    assert len(out) == 1 and out[0].kind is OutcomeKind.rule and out[0].backend == "rule"
    return out[0].value


def test_free_corridor_cruises_at_cruise_speed():
    d = decide(obs())
    assert d.maneuver is Maneuver.cruise and d.speed_mps == 14.0


def test_evasion_by_bearing():
    assert decide(obs(neighbours=[nb((8.0, 0, 0))])).maneuver is Maneuver.lane_change_right
    assert decide(obs(neighbours=[nb((0, 8.0, 0))])).maneuver is Maneuver.lane_change_right
    assert decide(obs(neighbours=[nb((0, -8.0, 0))])).maneuver is Maneuver.lane_change_left
    up = decide(obs(position_m=(100.0, 100.0, 200.0), neighbours=[nb((0, 0, 8.0))]))
    assert up.maneuver is Maneuver.descend and up.altitude_change_m < 0
    down = decide(obs(neighbours=[nb((0, 0, -8.0))]))
    assert down.maneuver is Maneuver.climb and down.altitude_change_m > 0
    # at the corridor's top a neighbour below cannot be escaped upward
    top = decide(obs(position_m=(100.0, 100.0, 290.0), neighbours=[nb((0, 0, -8.0))]))
    assert top.maneuver is Maneuver.lane_change_right


def test_head_on_pair_turns_apart():
    a = obs(uav_id=0, position_m=(100.0, 100.0, 150.0), target_m=(900.0, 100.0, 150.0), neighbours=[nb((12, 0, 0))])
    b = obs(uav_id=1, position_m=(112.0, 100.0, 150.0), target_m=(0.0, 100.0, 150.0), neighbours=[nb((-12, 0, 0))])
    assert decide(a).maneuver is decide(b).maneuver is Maneuver.lane_change_right  # opposite world sides


def test_imminent_slower_than_high_and_dense_traffic_slows():
    assert decide(obs(neighbours=[nb((6.0, 0, 0))])).speed_mps < decide(obs(neighbours=[nb((12.0, 0, 0))])).speed_mps
    four = [nb((40.0, 30.0 + i, 0.0), uid=i + 1) for i in range(4)]
    d = decide(obs(neighbours=four))
    assert d.maneuver is Maneuver.cruise and 6.0 < d.speed_mps == 10.0 < 14.0  # slower than free, faster than risk


def test_arrived_holds_and_band_is_restored():
    assert decide(obs(target_m=(102.0, 100.0, 150.0))).maneuver is Maneuver.hold
    assert decide(obs(position_m=(100.0, 100.0, 80.0))).maneuver is Maneuver.climb
    assert decide(obs(position_m=(100.0, 100.0, 320.0))).maneuver is Maneuver.descend


def haps(m):
    out = RuleHapsPolicy().decide(HapsContext(tick=m.tick, observation=m, features=haps_features(m)))
    assert out.kind is OutcomeKind.rule and out.backend == "rule"
    return out.value


def test_algorithm1_offloads_lowest_rates_until_under_capacity():
    # load 120 Mb/s, C_max 100: dropping uav 1 (10) leaves 110, then uav 0 (30) leaves 80 ≤ 100.
    d = haps(meta(load=120e6))
    assert d.action is HapsActionKind.offload and d.uav_ids == [1, 0]
    assert haps(meta(load=105e6)).uav_ids == [1]


def test_algorithm1_recalls_while_room_else_idle():
    users = ((0, 30e6), (1, 20e6))
    cand = [0, 0, 0, 15e6, 40e6, 30e6]
    # load 50: best candidates first: uav 4 (40) → 90, uav 5 (30) would give 120 > 100: stop.
    d = haps(meta(load=50e6, users=users, offloaded=(3, 4, 5), cand=cand))
    assert d.action is HapsActionKind.recall and d.uav_ids == [4]
    assert haps(meta(load=95e6, users=users, offloaded=(3,), cand=cand)).action is HapsActionKind.idle
    assert haps(meta(load=50e6, users=users)).action is HapsActionKind.idle
    assert haps(meta(load=100e6)).action is HapsActionKind.idle  # ℓ == C_max: neither branch


def test_recall_respects_quota():
    users = tuple((i, 5e6) for i in range(4))
    d = haps(meta(load=20e6, users=users, offloaded=(4, 5), cand=[0, 0, 0, 0, 5e6, 5e6]))
    assert d.uav_ids == [4]  # quota 5, 4 users: room for one


def test_reflections_name_the_cause():
    pol = RuleUavPolicy()
    f = uav_features(obs(neighbours=[nb((4.0, 0, 0))]))
    ctx = ReflectionContext(
        tier="uav",
        agent_id="uav-0",
        tick=5,
        features=f,
        action="cruise",
        reward=[0.1, 1.0, -100.0, 0.0],
        scalar_reward=-98.9,
    )
    note = pol.reflect(ctx)
    assert note.kind is OutcomeKind.rule and "collision" in note.value and "ahead" in note.value
    ho = pol.reflect(ctx.model_copy(update={"reward": [0.1, 1.0, 0.0, -20.0]}))
    assert "handover" in ho.value and "collision" not in ho.value
    h = RuleHapsPolicy().reflect(
        ReflectionContext(
            tier="haps",
            agent_id="haps",
            tick=100,
            features=haps_features(meta()),
            action="idle",
            reward=[10.0, -50.0, 0.0],
            scalar_reward=-40.0,
        )
    )
    assert "capacity violated" in h.value


def test_memoised_directive_equals_the_table_for_every_feature_combination():
    from itertools import product

    p = RuleUavPolicy()
    values = {
        "progress": ("arrived", "near", "mid", "far"),
        "risk": ("none", "low", "medium", "high", "imminent"),
        "threat": ("none", "ahead", "behind", "left", "right", "above", "below"),
        "altitude": ("below_band", "low", "mid", "high", "above_band"),
        "traffic": ("sparse", "moderate", "dense"),
    }
    for combo in product(*values.values()):
        f = dict(zip(values, combo, strict=True)) | {"signal": "good"}  # a feature the table does not read
        first = p.directive(f)
        assert p.directive(dict(f, signal="weak")) is first  # built once, shared
        for unread in ({"signal": "weak"}, {"serving": "haps"}, {"haps_directive": "offload"}):
            # the memo keys only the table's five features: the table itself must ignore the others
            assert RuleUavPolicy()._table(dict(f, **unread)) == first
    assert len(p._memo) == len(list(product(*values.values())))
