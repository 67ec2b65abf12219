"""The compiled formulas, link, finalize, quota-grant, tele and greedy kernels against the numpy implementation they
replaced (numpy_reference.py).

Random geometries over the whole airspace — heights below, inside and above each scenario's aerial band
and its thresholds exactly — every scenario, LoS drawn and averaged, shadowing on and off, per-BS and
all-sector interference, reuse, array sizes and tilts. Equal to 1e-9 relative.
"""

from __future__ import annotations

import numpy as np
import pytest

from skylane.channel import antenna, pathloss
from skylane.channel.association import grant_by_quota
from skylane.channel.links import LinkCalculator
from skylane.channel.model import ChannelModel
from skylane.schemas import HapsDirective
from skylane.schemas.channel_config import (
    AerialScenario,
    AssociationMode,
    ChannelConfig,
    FullNodePolicy,
    HapsBandwidthSplit,
    InitialAssociation,
    InterferenceModel,
    LosMode,
)
from skylane.schemas.haps import HapsActionKind
from skylane.schemas.network import DenialReason

from . import numpy_reference as ref

SCENARIOS = list(AerialScenario)
# The band edges and thresholds of Tables B-1/B-2 and TR 38.901 (1.5, 10, 13, 22.5, 40, 100, 300 m) and around.
EDGE_HEIGHTS = [0.0, 1.0, 1.5, 5.0, 9.99, 10.0, 10.01, 13.0, 13.5, 22.5, 22.51, 39.9, 40.0, 40.1, 99.9, 100.0, 100.1]
RTOL = 1e-9


def _close(got, want, name):
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=1e-12, err_msg=name)


def _heights(rng, n):
    h = rng.uniform(0.0, 300.0, n)
    k = n // 3
    h[:k] = rng.choice([*EDGE_HEIGHTS, 150.0, 300.0], k)
    return h


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_pathloss_ufuncs_equal_numpy(scenario):
    rng = np.random.default_rng(list(AerialScenario).index(scenario))
    n = 20_000
    h = _heights(rng, n)
    d2d = np.concatenate([rng.uniform(0.0, 30.0, n // 4), rng.uniform(0.0, 5000.0, n - n // 4)])
    d3d = np.hypot(d2d, h - 25.0)
    for fc, h_bs in ((2.1, 25.0), (3.5, 10.0), (0.8, 35.0)):
        got_los, got_nlos = pathloss.path_loss_db(d2d, d3d, h, fc, h_bs, scenario)
        want_los, want_nlos = ref.path_loss_db(d2d, d3d, h, fc, h_bs, scenario)
        _close(got_los, want_los, "PL LoS")
        _close(got_nlos, want_nlos, "PL NLoS")
    _close(pathloss.los_probability(d2d, h, scenario), ref.los_probability(d2d, h, scenario), "P_LoS")
    # broadcast (M, 1) heights against (M, B) distances, as the callers use it
    _close(
        pathloss.los_probability(d2d.reshape(-1, 4), h[::4, None], scenario),
        ref.los_probability(d2d.reshape(-1, 4), h[::4, None], scenario),
        "P_LoS broadcast",
    )
    for got, want in zip(pathloss.shadow_sigma_db(h, scenario), ref.shadow_sigma_db(h, scenario), strict=True):
        _close(got, want, "sigma")
    _close(pathloss.fspl_db(d3d, 2.0), ref.fspl_db(d3d, 2.0), "FSPL")


def test_antenna_ufuncs_equal_numpy():
    rng = np.random.default_rng(7)
    elev = np.concatenate([rng.uniform(-90.0, 90.0, 20_000), [-10.0, 0.0, 90.0, -90.0]])
    az = np.concatenate([rng.uniform(-400.0, 400.0, 20_000), [-180.0, 180.0, 0.0, 540.0]])
    _close(antenna.wrap_deg(az), ref.wrap_deg(az), "wrap")
    for peak, bw, cap, sla in ((8.0, 65.0, 30.0, 30.0), (5.0, 90.0, 25.0, 20.0)):
        _close(
            antenna.element_gain_db(elev, az, peak, bw, cap, sla),
            ref.element_gain_db(elev, az, peak, bw, cap, sla),
            "element",
        )
    for n, spacing, tilt, null in (
        (8, 0.5, 10.0, 30.0),
        (1, 0.5, 0.0, 30.0),
        (16, 0.7, -5.0, 40.0),
        (4, 1.0, 6.0, 20.0),
    ):
        _close(
            antenna.array_gain_db(elev, n, spacing, tilt, null),
            ref.array_gain_db(elev, n, spacing, tilt, null),
            "array",
        )


def _configs():
    """Every scenario × LoS mode × shadowing × interference model, with varied networks."""
    rng = np.random.default_rng(11)
    out = []
    for scenario in SCENARIOS:
        for los_mode in LosMode:
            for shadow in (False, True):
                for interference in InterferenceModel:
                    n_bs = int(rng.integers(1, 7))
                    n_sec = int(rng.integers(1, 5))
                    out.append(
                        ChannelConfig(
                            scenario=scenario,
                            los_mode=los_mode,
                            shadow_fading=shadow,
                            interference=interference,
                            n_bs=n_bs,
                            bs_positions_xy_m=[tuple(p) for p in rng.uniform(0.0, 1000.0, (n_bs, 2)).tolist()],
                            sector_azimuths_deg=tuple(rng.uniform(-180.0, 360.0, n_sec).tolist()),
                            bs_reuse_factor=int(rng.integers(1, 4)),
                            n_vertical_elements=int(rng.choice([1, 4, 8, 16])),
                            downtilt_deg=float(rng.uniform(-10.0, 20.0)),
                            bs_height_m=float(rng.uniform(10.0, 35.0)),
                            carrier_ghz=float(rng.uniform(0.7, 3.5)),
                        )
                    )
    return out


CONFIGS = _configs()


def _close_sinr(got, want, sinr, name):
    """1e-9 relative, plus the numpy path's own rounding: its interference p·C − p (all co-channel BSs, then
    minus the serving one) loses ~eps·p_serving, i.e. a relative error ~eps·SINR that shows at 60–80 dB
    SINR next to a BS; the kernel sums the other BSs directly."""
    eps = np.finfo(float).eps
    tol = RTOL + 8.0 * eps * np.maximum(sinr, 1.0)
    np.testing.assert_array_less(np.abs(got - want), tol * np.abs(want) + 1e-12, err_msg=name)


def _assert_links_equal(got, want):
    for name in ("d3d_bs_m", "d_haps_m", "haps_snr_per_hz"):
        _close(getattr(got, name), getattr(want, name), name)
    _close_sinr(got.sinr_bs, want.sinr_bs, want.sinr_bs, "sinr_bs")
    _close_sinr(got.rate_bs_bps, want.rate_bs_bps, want.sinr_bs, "rate_bs_bps")
    # in dB: an absolute error of 10·log10(1 + rel), scaled to the value's own magnitude as above
    _close_sinr(got.sinr_bs_db, want.sinr_bs_db, want.sinr_bs * 10.0 / np.maximum(np.abs(want.sinr_bs_db), 1.0), "dB")
    np.testing.assert_array_equal(got.best_sector, want.best_sector)
    np.testing.assert_array_equal(got.los, want.los)


@pytest.mark.parametrize(
    "cfg",
    CONFIGS,
    ids=lambda c: f"{c.scenario.value}-{c.los_mode.value}-{'sh' if c.shadow_fading else 'nosh'}-{c.interference.value}",
)
def test_link_kernel_equals_numpy(cfg):
    rng = np.random.default_rng(cfg.n_bs * 1000 + len(cfg.sector_azimuths_deg))
    fast, slow = LinkCalculator(cfg), ref.NumpyLinkCalculator(cfg)
    for trial in range(40):
        m = int(rng.integers(1, 60))
        xy = rng.uniform(-10.0, 1010.0, (m, 2))
        # every fourth trial the corridor only: the numpy path's certain-LoS shortcut
        h = rng.uniform(100.5, 300.0, m) if trial % 4 == 0 else _heights(rng, m)
        pos = np.column_stack([xy, h])
        fading = rng.exponential(1.0, m)
        los_u = rng.random((m, cfg.n_bs))
        shadow = rng.standard_normal((m, cfg.n_bs)) if cfg.shadow_fading else None
        _assert_links_equal(fast.compute(pos, fading, los_u, shadow), slow.compute(pos, fading, los_u, shadow))


@pytest.mark.parametrize("cfg", CONFIGS[::5], ids=lambda c: f"{c.scenario.value}-{c.los_mode.value}")
def test_episode_equal_with_numpy_links(cfg):
    """A whole seeded episode (associations, HOs, WR) is the same whichever path computes the links."""
    m = 30
    fast, slow = ChannelModel(cfg, m, seed=3), ChannelModel(cfg, m, seed=3)
    slow.links_calc.compute = ref.NumpyLinkCalculator(cfg).compute
    rng = np.random.default_rng(5)
    pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(0, 300, m)])
    for _ in range(60):
        pos = np.clip(pos + rng.normal(0, 3.0, pos.shape), 0.0, [1000.0, 1000.0, 300.0])
        kind = np.where(rng.random(m) < 0.1, rng.integers(1, 3, m), 0).astype(np.int8)
        target = rng.integers(0, cfg.n_bs, m)
        a, b = fast.step_arrays(pos, kind, target), slow.step_arrays(pos, kind, target)
        np.testing.assert_array_equal(a.serving, b.serving)
        for name in ("rate_bps", "weighted_rate_bps", "sinr_db", "best_sinr_db_per_bs", "haps_sinr_db"):
            _close(getattr(a, name), getattr(b, name), name)


FINALIZE_CONFIGS = [
    ChannelConfig(),
    ChannelConfig(full_node_policy=FullNodePolicy.outage),
    ChannelConfig(haps_bandwidth_split=HapsBandwidthSplit.equal_share, haps_weighted_share=False),
    ChannelConfig(initial_association=InitialAssociation.best_bs, handover_penalty_gamma=0.2, quota_per_node=3),
    ChannelConfig(association_mode=AssociationMode.greedy, haps_bandwidth_split=HapsBandwidthSplit.equal_share),
]


def _assert_state_equal(got, want):
    names = ("serving", "node_ids", "serving_sector", "handover", "handover_count", "loads", "offloaded", "outage")
    for name in names:  # node_ids: the kernel's codes against to_codes of the reference's slots
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
    for name in ("serving_distance_m", "sinr_db", "rate_bps", "weighted_rate_bps", "haps_sinr_db"):
        _close(getattr(got, name), getattr(want, name), name)
    assert got.haps_load_bps == pytest.approx(want.haps_load_bps, rel=RTOL)
    assert got.over_quota == want.over_quota
    assert got.denials == want.denials


@pytest.mark.parametrize("m", [4, 7, 30, 40])
@pytest.mark.parametrize("cfg", FINALIZE_CONFIGS, ids=range(len(FINALIZE_CONFIGS)))
def test_finalize_kernel_equals_numpy(cfg, m):
    """Tick by tick through seeded episodes with tele requests, HAPS directives and UAVs dropping out."""
    model = ChannelModel(cfg, m, seed=m)
    rng = np.random.default_rng(m)
    pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(0, 300, m)])
    active = np.ones(m, dtype=bool)
    for tick in range(80):
        pos = np.clip(pos + rng.normal(0, 5.0, pos.shape), 0.0, [1000.0, 1000.0, 300.0])
        if tick % 20 == 19:
            active[rng.integers(0, m)] = False
        kind = np.where(rng.random(m) < 0.2, rng.integers(1, 3, m), 0).astype(np.int8)
        got = model.step_arrays(pos, kind, rng.integers(0, cfg.n_bs, m), active)
        _assert_state_equal(got, ref.numpy_finalize(model))
        if tick % 10 == 5 and cfg.association_mode is not AssociationMode.greedy:
            action = HapsActionKind.offload if tick % 20 == 5 else HapsActionKind.recall
            ids = rng.choice(m, size=min(m, 3), replace=False).tolist()
            got = model.apply_haps(HapsDirective(episode_id="e", tick=tick, action=action, uav_ids=ids))
            _assert_state_equal(got, ref.numpy_finalize(model))


def test_grant_by_quota_kernel_equals_numpy():
    """Random requests over up to 6 nodes, with tied priorities (drawn from a few values) and full nodes."""
    rng = np.random.default_rng(21)
    for trial in range(3000):
        k, c = int(rng.integers(0, 40)), int(rng.integers(1, 7))
        targets = rng.integers(0, c, k)
        priority = rng.choice([-1.5, 0.0, 0.25, 3.0], k) if trial % 2 else rng.random(k)
        free = rng.integers(0, 5, c)
        np.testing.assert_array_equal(
            grant_by_quota(targets, priority, free), ref.grant_by_quota(targets, priority, free)
        )


class _NumpyTeleModel(ChannelModel):
    """The model with the tele step as it was before the kernel (numpy_reference.numpy_apply_tele)."""

    def step_arrays(self, positions_m, tele_kind, tele_target, active=None):
        self._tele_in = (np.asarray(tele_kind), np.asarray(tele_target))
        return super().step_arrays(positions_m, tele_kind, tele_target, active)

    def _apply_tele(self, req, n_move, n_cand):
        ref.numpy_apply_tele(self, *self._tele_in)


TELE_CONFIGS = [
    ChannelConfig(haps_admission_control=True),
    ChannelConfig(haps_admission_control=True, haps_capacity_bps=45e6, quota_per_node=4),
    ChannelConfig(haps_admission_control=True, haps_bandwidth_split=HapsBandwidthSplit.equal_share),
    ChannelConfig(haps_admission_control=False, full_node_policy=FullNodePolicy.outage, quota_per_node=3),
    ChannelConfig(haps_admission_control=True, initial_association=InitialAssociation.best_bs, n_bs=2),
]


@pytest.mark.parametrize("m", [6, 12, 30])
@pytest.mark.parametrize("cfg", TELE_CONFIGS, ids=range(len(TELE_CONFIGS)))
def test_tele_kernel_equals_numpy(cfg, m):
    """Tick by tick, the compiled tele step grants, denies (each reason) and draws priorities as the numpy one:
    seeded episodes with handovers, HAPS requests (many, so that the HAPS fills and ℓ nears C_max), offloads
    that gate later requests, recalls, and UAVs that drop out and come back."""
    fast, slow = ChannelModel(cfg, m, seed=m), _NumpyTeleModel(cfg, m, seed=m)
    rng = np.random.default_rng(m + 100 * cfg.quota_per_node)
    pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])
    reasons, gating = set(), False
    for tick in range(120):
        pos = np.clip(pos + rng.normal(0, 8.0, pos.shape), [0.0, 0.0, 100.0], [1000.0, 1000.0, 300.0])
        active = rng.random(m) > 0.05
        p_act = (0.0, 0.2, 0.6)[tick % 3]
        kind = np.where(rng.random(m) < p_act, rng.choice([1, 2, 2], m), 0).astype(np.int8)
        target = rng.integers(0, cfg.n_bs, m)
        a, b = fast.step_arrays(pos, kind, target, active), slow.step_arrays(pos, kind, target, active)
        np.testing.assert_array_equal(a.serving, b.serving)
        assert a.denials == b.denials
        assert fast._prio_rng.bit_generator.state == slow._prio_rng.bit_generator.state
        reasons |= {r for _, _, r in a.denials}
        if tick % 7 == 3:
            action = HapsActionKind.offload if tick % 14 == 3 else HapsActionKind.recall
            ids = rng.choice(m, size=max(m // 3, 1), replace=False).tolist()
            d = HapsDirective(episode_id="e", tick=tick, action=action, uav_ids=ids)
            a, b = fast.apply_haps(d), slow.apply_haps(d)
            np.testing.assert_array_equal(a.serving, b.serving)
            gating |= bool(fast.offloaded.any())
    want = {DenialReason.quota_full}
    if gating:  # (under the outage policy with every BS full an Offload leaves its UAVs on the HAPS)
        want.add(DenialReason.haps_offloaded)
    if cfg.haps_admission_control and m > cfg.quota_per_node:
        want.add(DenialReason.haps_capacity)
    assert want <= reasons


class _NumpyGreedyModel(ChannelModel):
    """The model with the greedy step as it was before the kernel (numpy_reference.numpy_greedy)."""

    def _greedy(self) -> None:
        ref.numpy_greedy(self)


GREEDY_CONFIGS = [
    ChannelConfig(association_mode=AssociationMode.greedy),
    ChannelConfig(association_mode=AssociationMode.greedy, quota_per_node=2, greedy_switch_margin=0.0),
    ChannelConfig(association_mode=AssociationMode.greedy, haps_bandwidth_split=HapsBandwidthSplit.equal_share),
    ChannelConfig(association_mode=AssociationMode.greedy, n_bs=2, quota_per_node=3, greedy_switch_margin=0.5),
]


@pytest.mark.parametrize("m", [3, 12, 30])
@pytest.mark.parametrize("cfg", GREEDY_CONFIGS, ids=range(len(GREEDY_CONFIGS)))
def test_greedy_kernel_equals_numpy(cfg, m):
    """Tick by tick, the compiled greedy step moves the same UAVs to the same nodes as the numpy one: seeded
    episodes where nodes fill (quotas of 2–3 against up to 30 UAVs), rates tie (margin 0) and UAVs drop out and
    come back."""
    fast, slow = ChannelModel(cfg, m, seed=m), _NumpyGreedyModel(cfg, m, seed=m)
    rng = np.random.default_rng(m + 10 * cfg.quota_per_node)
    pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])
    moved = 0
    for _ in range(150):
        pos = np.clip(pos + rng.normal(0, 15.0, pos.shape), [0.0, 0.0, 100.0], [1000.0, 1000.0, 300.0])
        active = rng.random(m) > 0.05
        before = fast.serving.copy()
        a, b = fast.step_arrays(pos, None, None, active), slow.step_arrays(pos, None, None, active)
        np.testing.assert_array_equal(a.serving, b.serving)
        np.testing.assert_array_equal(a.loads, b.loads)
        moved += int(np.count_nonzero((before >= 0) & (fast.serving != before) & active))
    assert moved > 0  # the greedy step did move UAVs


def test_greedy_kernel_equals_numpy_on_ties_and_full_nodes():
    """Random rate tables drawn from a few values (ties everywhere), NaN rates, loads at and over the quota, and
    UAVs without a node."""
    from types import SimpleNamespace

    from skylane.channel import compiled as kc
    from skylane.channel.association import node_loads

    rng = np.random.default_rng(23)
    for trial in range(2000):
        m, b, quota = int(rng.integers(1, 12)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
        rates = rng.choice([0.0, 1.0, 2.5, 4.0], (m, b + 1)) if trial % 2 else rng.random((m, b + 1))
        if trial % 5 == 0:
            rates[rng.random((m, b + 1)) < 0.1] = np.nan
        serving = rng.integers(-1, b + 1, m)
        active = rng.random(m) > 0.2
        margin = float(rng.choice([0.0, 0.1]))
        cfg = SimpleNamespace(quota_per_node=quota, greedy_switch_margin=margin)
        want = serving.copy()
        model = SimpleNamespace(
            config=cfg, serving=want, n_uavs=m, n_bs=b, active=active,
            _node_rates=lambda r=rates: r, _loads=lambda s=want, n=b + 1: node_loads(s, n),
        )  # fmt: skip
        ref.numpy_greedy(model)
        got = serving.copy()
        kc.greedy_kernel(got, active, np.ascontiguousarray(rates[:, :b]), rates[:, b].copy(), quota, 1.0 + margin)
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
