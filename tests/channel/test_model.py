"""ChannelModel: associations, quotas, HAPS gating and capacity, weighted rates, determinism, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.channel.haps_link import rician_power
from skylane.channel.model import ChannelModel
from skylane.schemas import HapsDirective
from skylane.schemas.channel_config import AssociationMode, ChannelConfig, FullNodePolicy
from skylane.schemas.haps import HapsActionKind
from skylane.schemas.network import TELE_HANDOVER as HANDOVER
from skylane.schemas.network import TELE_REQUEST_HAPS as REQUEST_HAPS
from skylane.schemas.network import TELE_STAY as STAY
from skylane.schemas.network import Denial, DenialReason, TeleAction, TeleKind
from skylane.schemas.nodes import HAPS, NO_NODE, NO_SECTOR

CFG = ChannelConfig()
H = HAPS


def corridor(m: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])


def directive(action: HapsActionKind, ids: list[int], tick: int = 0) -> HapsDirective:
    return HapsDirective(episode_id="e", tick=tick, action=action, uav_ids=ids)


def test_rician_unit_mean_power():
    p = rician_power(np.random.default_rng(3), (100_000,), 15.0)
    assert abs(p.mean() - 1.0) < 0.01
    # K = 15 dB: var |h|² = (2K+1)/(K+1)² = 64.25/1062.9 = 0.0604
    assert p.var() == pytest.approx(64.246 / (32.623**2), rel=0.05)


@pytest.mark.parametrize(("m", "on_haps"), [(4, 4), (7, 5), (10, 5)])
def test_paper_association_scenarios(m, on_haps):
    st = ChannelModel(CFG, m, seed=m).step(corridor(m, m))
    ids = st.node_ids
    assert int(np.sum(ids == H)) == on_haps
    assert int(np.sum(ids >= 0)) == m - on_haps, "the HAPS quota Q = 5 forces the rest onto BSs"
    assert st.loads[:-1].max() <= CFG.quota_per_node
    assert not st.outage.any()


def test_capacity_design_four_fit_five_exceed():
    """Defaults: ℓ ≤ C_max with 4 HAPS users at every tick, ℓ > C_max with 5 at nearly every tick (fading)."""
    share_over = {}
    for m in (4, 5):
        model = ChannelModel(CFG, m, seed=11)
        pos = corridor(m, 5)
        loads = np.array([model.step(pos).haps_load_bps for _ in range(2000)])
        assert model.latest.loads[-1] == m
        share_over[m] = float(np.mean(loads > CFG.haps_capacity_bps))
    assert share_over[4] == 0.0
    assert share_over[5] > 0.95, share_over


def test_offload_then_gate_then_recall():
    model = ChannelModel(CFG, 7, seed=1)
    pos = corridor(7, 1)
    model.step(pos)
    st = model.step(pos)
    assert st.capacity_violated  # 5 on the HAPS
    haps_users = np.flatnonzero(st.node_ids == H)
    worst = int(haps_users[np.argmin(st.rate_bps[haps_users])])
    st = model.apply_haps(directive(HapsActionKind.offload, [worst], 1))
    assert st.node_ids[worst] >= 0 and st.offloaded[worst]
    assert st.handover[worst] and st.handover_count[worst] == 1
    assert not st.capacity_violated and st.loads[-1] == 4
    # an offloaded UAV's Request HAPS is denied until recalled, and its association is unchanged
    kind = np.zeros(7, dtype=np.int8)
    kind[worst] = REQUEST_HAPS
    before = st.node_ids[worst]
    st = model.step_arrays(pos, kind, np.full(7, -1))
    assert st.node_ids[worst] == before
    assert (worst, CFG.n_bs, DenialReason.haps_offloaded) in st.denials
    st = model.apply_haps(directive(HapsActionKind.recall, [worst], 1))
    assert st.node_ids[worst] == H and not st.offloaded[worst]


def test_denied_request_leaves_association_unchanged():
    cfg = ChannelConfig(initial_association="best_bs")
    model = ChannelModel(cfg, 12, seed=2)
    pos = corridor(12, 2)
    st = model.step(pos)
    assert not (st.node_ids == H).any()
    free0 = cfg.quota_per_node - int(st.loads[0])
    movers = np.flatnonzero(st.node_ids != 0)
    assert movers.size > free0 >= 0
    before = st.node_ids.copy()
    acts = [TeleAction(kind=TeleKind.handover, target_bs=0) if i in movers else TeleAction() for i in range(12)]
    st = model.step(pos, acts)
    assert st.loads[0] == cfg.quota_per_node
    denied = {d[0] for d in st.denials}
    granted = set(movers.tolist()) - denied
    assert len(granted) == free0 and all(r is DenialReason.quota_full for _, _, r in st.denials)
    for k in denied:
        assert st.node_ids[k] == before[k] and not st.handover[k]
    for k in granted:
        assert st.node_ids[k] == 0 and st.handover[k]


def test_handover_indicator_count_and_weighted_rate():
    model = ChannelModel(CFG, 3, seed=4)
    pos = corridor(3, 4)
    st = model.step(pos)
    assert (st.node_ids == H).all()
    kind, tgt = np.array([HANDOVER, STAY, STAY]), np.array([2, -1, -1])
    st = model.step_arrays(pos, kind, tgt)
    assert st.node_ids.tolist() == [2, H, H]
    assert st.handover.tolist() == [True, False, False] and st.handover_count.tolist() == [1, 0, 0]
    g = CFG.handover_penalty_gamma
    # WR = R / min(Q, n_c) · (1 − γ·I_HO): UAV 0 alone on BS 2 after a HO, UAVs 1, 2 share the HAPS
    assert st.weighted_rate_bps[0] == pytest.approx(st.rate_bps[0] * (1 - g))
    assert st.weighted_rate_bps[1] == pytest.approx(st.rate_bps[1] / 2)
    st = model.step_arrays(pos, np.zeros(3, dtype=np.int8), np.full(3, -1))
    assert not st.handover.any() and st.handover_count.tolist() == [1, 0, 0]
    assert st.weighted_rate_bps[0] == pytest.approx(st.rate_bps[0])


@pytest.mark.parametrize("policy", [FullNodePolicy.outage, FullNodePolicy.soft_quota])
def test_quotas_never_exceeded_under_random_actions(policy):
    m = 25 if policy is FullNodePolicy.soft_quota else 28
    model = ChannelModel(ChannelConfig(full_node_policy=policy), m, seed=9)
    rng = np.random.default_rng(9)
    pos = corridor(m, 9)
    model.step(pos)
    for k in range(200):
        pos = np.clip(pos + rng.normal(0, 5, pos.shape), [0, 0, 100], [1000, 1000, 300])
        kind = rng.integers(0, 3, m)
        st = model.step_arrays(pos, kind, rng.integers(0, CFG.n_bs, m), rng.random(m) > 0.05)
        if policy is FullNodePolicy.outage:
            assert st.loads.max() <= CFG.quota_per_node, (k, st.loads)
        else:  # soft quota: beyond Q_c only when every node this UAV may use is full, and always counted
            assert st.over_quota == np.maximum(st.loads - CFG.quota_per_node, 0).sum() and not st.outage.any()
        served = st.node_ids != NO_NODE
        assert (st.loads.sum() == served.sum()) and not (served & ~model.active).any()
        if k % 50 == 0:
            ids = np.flatnonzero(st.node_ids == H)[:2].tolist()
            if ids:
                model.apply_haps(directive(HapsActionKind.offload, ids, k + 1))
    if policy is FullNodePolicy.outage:
        assert st.outage.sum() >= model.active.sum() - 25  # 25 slots in all


def test_every_node_full():
    out = ChannelModel(ChannelConfig(full_node_policy="outage"), 30, seed=3).step(corridor(30))
    assert out.outage.sum() == 5 and out.over_quota == 0 and out.loads.max() == 5
    assert (out.rate_bps[out.outage] == 0).all()
    soft = ChannelModel(CFG, 30, seed=3).step(corridor(30))
    assert soft.outage.sum() == 0 and soft.over_quota == 5 and soft.loads.sum() == 30
    assert soft.loads[-1] == 5, "the HAPS has Q_H sub-bands: never beyond its quota"


def test_haps_weighted_share_knob():
    pos = corridor(3, 4)
    lit = ChannelModel(CFG, 3, seed=4).step(pos)
    off = ChannelModel(ChannelConfig(haps_weighted_share=False), 3, seed=4).step(pos)
    assert np.allclose(lit.weighted_rate_bps, lit.rate_bps / 3)  # eq. (11) literally: R / min(Q, n_H)
    assert np.allclose(off.weighted_rate_bps, off.rate_bps)


def test_greedy_mode():
    cfg = ChannelConfig(association_mode=AssociationMode.greedy)
    model = ChannelModel(cfg, 10, seed=5)
    pos = corridor(10, 5)
    for _ in range(50):
        st = model.step(pos)
        assert st.loads.max() <= cfg.quota_per_node
    # greedy: no UAV could gain > margin by moving to a node with room
    rates = np.column_stack([model.links.rate_bs_bps, model.candidate_haps_rates()])
    for m_i, node in enumerate(st.serving):
        room = st.loads < cfg.quota_per_node
        room[node] = True
        assert rates[m_i, node] * (1 + cfg.greedy_switch_margin) >= rates[m_i][room].max() - 1e-6
    with pytest.raises(ValueError, match="greedy"):
        model.apply_haps(directive(HapsActionKind.offload, [0]))


def test_inactive_uavs_hold_no_link():
    model = ChannelModel(CFG, 6, seed=1)
    active = np.array([True, True, False, True, True, True])
    pos = corridor(6)
    pos[2] = (np.nan, np.nan, np.nan)  # an inactive UAV's position is not looked at
    st = model.step(pos, None, active)
    assert st.node_ids[2] == NO_NODE and st.rate_bps[2] == 0 and not st.outage[2]
    assert st.loads.sum() == 5


def test_same_seed_same_sequence_and_different_seed_differs():
    def run(seed):
        model = ChannelModel(ChannelConfig(shadow_fading=True), 8, seed)
        return np.array([model.step(corridor(8, 1)).rate_bps for _ in range(20)])

    a, b, c = run(42), run(42), run(43)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reset_restarts_the_sequence():
    model = ChannelModel(CFG, 5, 7)
    first = [model.step(corridor(5)).haps_load_bps for _ in range(3)]
    model.reset(7)
    assert [model.step(corridor(5)).haps_load_bps for _ in range(3)] == first


def test_messages_validate():
    model = ChannelModel(CFG, 10, 3)
    model.step(corridor(10))
    msg = model.to_message("ep-1", 0)
    assert len(msg.serving_node) == 10 and len(msg.loads) == CFG.n_bs + 1
    assert int((msg.serving_node == H).sum()) == 5
    assert msg.best_sinr_db_per_bs is not None and len(msg.best_sinr_db_per_bs[0]) == CFG.n_bs
    obs = model.meta_observation("ep-1", 0)
    assert obs.load_bps == pytest.approx(msg.haps_load_bps)
    assert obs.capacity_remaining_bps == pytest.approx(CFG.haps_capacity_bps - msg.haps_load_bps)
    assert len(obs.haps_users) == 5 and len(obs.distances_m) == 10 and len(obs.candidate_rates_bps) == 10
    info = model.info("ep-1")
    assert len(info.bs_positions_m) == 4 and info.haps_position_m[2] == 20000.0


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda p: p.__setitem__((1, 0), np.nan), "not finite"),
        (lambda p: p.__setitem__((2, 2), 900.0), "outside the airspace"),
        (lambda p: p.__setitem__((0, 0), -200.0), "outside the airspace"),
    ],
)
def test_bad_positions_are_refused(mutate, match):
    model = ChannelModel(CFG, 4, 0)
    pos = corridor(4)
    mutate(pos)
    with pytest.raises(ValueError, match=match):
        model.step(pos)


def test_bad_counts_and_nodes_are_refused():
    model = ChannelModel(CFG, 4, 0)
    with pytest.raises(ValueError, match=r"expected \(4, 3\)"):
        model.step(corridor(5))
    model.step(corridor(4))
    with pytest.raises(ValueError, match="tele_actions has 3"):
        model.step(corridor(4), [TeleAction()] * 3)
    with pytest.raises(ValueError, match=r"BS ids are 0\.\.3"):
        model.step(corridor(4), [TeleAction(kind=TeleKind.handover, target_bs=7)] + [TeleAction()] * 3)
    with pytest.raises(ValueError, match=r"UAVs 0\.\.3"):
        model.apply_haps(directive(HapsActionKind.offload, [9]))
    model.step(corridor(4))  # still usable after every refusal


@pytest.mark.parametrize("scenario", ["uma_av", "umi_av", "rma_av"])
@pytest.mark.parametrize("los_mode", ["draw", "average"])
@pytest.mark.parametrize("interference", ["per_bs", "all_sectors"])
def test_every_mode_gives_finite_states_down_to_the_ground(scenario, los_mode, interference):
    cfg = ChannelConfig(scenario=scenario, los_mode=los_mode, interference=interference, shadow_fading=True)
    rng = np.random.default_rng(0)
    m = 40
    pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(0, 300, m)])
    pos[:5, 2] = [0.0, 1.5, 10.0, 22.5, 40.0]
    model = ChannelModel(cfg, m, seed=1)
    for _ in range(3):
        st = model.step(pos)
    served = st.serving >= 0
    assert np.isfinite(st.best_sinr_db_per_bs).all() and np.isfinite(st.sinr_db[served]).all()
    assert (st.rate_bps[served] > 0).all()
    model.to_message("e", 2)
    if los_mode == "draw" and scenario == "uma_av":
        low = pos[:, 2] < 60
        assert not model.links.los[low].all(), "low UAVs far from a BS must draw some NLoS links"
        assert model.links.los[pos[:, 2] > 100].all()


def test_low_uavs_lose_more_than_corridor_uavs_in_average_mode():
    cfg = ChannelConfig(n_bs=1, bs_positions_xy_m=[(0.0, 0.0)], los_mode="average")
    model = ChannelModel(cfg, 2, seed=0)
    st = model.step(np.array([[800.0, 0.0, 30.0], [800.0, 0.0, 150.0]]))
    assert st.best_sinr_db_per_bs[0, 0] < st.best_sinr_db_per_bs[1, 0]


def test_network_state_message_is_what_validation_gives():
    """to_message skips validation for speed: its message must equal the validated one, warning-free."""
    import warnings

    from skylane.schemas import NetworkState

    ch = ChannelModel(CFG, n_uavs=12, seed=4)
    pos = corridor(12, seed=4)
    ch.step(pos)
    # Every UAV asks for the HAPS (5 are on it): denials, built once per (UAV, node, reason) and shared.
    for tick in (1, 2):
        arrays = ch.step(pos, [TeleAction(kind=TeleKind.request_haps)] * 6 + [TeleAction()] * 6)
        msg = arrays.to_message("e", tick)
        assert msg.denials and (msg.serving_sector == NO_SECTOR).any()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a wrong type would warn while serializing
            raw = msg.model_dump_json()
        assert NetworkState.model_validate_json(raw) == NetworkState.model_validate(msg.model_dump())
        assert NetworkState.model_validate_json(raw).model_dump_json() == raw
        assert msg.denials == [
            Denial(uav_id=u, requested=HAPS if n == ch.haps else n, reason=r) for u, n, r in arrays.denials
        ]
