"""What a channel configuration gives over the corridor: SINR / SNR / rate ranges and HAPS load per user count.

``python -m skylane.channel.survey [--json-config FILE] [--greedy]`` prints JSON; docs/channel-model.md quotes it.
Grid: x, y every 25 m over the area, heights 100, 150, 200, 250, 300 m; HAPS figures over 20 000 fading
draws; aggregate figures over 50 seeded episodes of M UAVs placed uniformly in the corridor.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from skylane.schemas.channel_config import AssociationMode, ChannelConfig

from .model import ChannelModel


def _pct(x: np.ndarray, scale: float = 1.0, nd: int = 1) -> dict:
    q = np.percentile(np.asarray(x) / scale, [0, 10, 50, 90, 100])
    return dict(zip(("min", "p10", "median", "p90", "max"), (round(float(v), nd) for v in q), strict=True))


def corridor_grid(cfg: ChannelConfig, step_m: float = 25.0) -> np.ndarray:
    xs = np.arange(0.0, cfg.area_m[0] + 1e-9, step_m)
    ys = np.arange(0.0, cfg.area_m[1] + 1e-9, step_m)
    zs = np.array([100.0, 150.0, 200.0, 250.0, 300.0])
    gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])


def survey(cfg: ChannelConfig) -> dict:
    grid = corridor_grid(cfg)
    model = ChannelModel(cfg, grid.shape[0], seed=0)
    lk = model.links_calc.compute(grid, np.ones(grid.shape[0]), np.zeros((grid.shape[0], cfg.n_bs)), None)
    best = lk.sinr_bs_db.max(axis=1)
    by_height = {f"{int(z)}m": _pct(best[grid[:, 2] == z]) for z in (100.0, 150.0, 200.0, 250.0, 300.0)}
    out: dict = {
        "config": {
            "bs_bandwidth_hz": cfg.bs_bandwidth_hz,
            "haps_antenna_gain_dbi": cfg.haps_antenna_gain_dbi,
            "downtilt_deg": cfg.downtilt_deg,
            "n_vertical_elements": cfg.n_vertical_elements,
            "interference": cfg.interference.value,
            "bs_reuse_factor": cfg.bs_reuse_factor,
        },
        "corridor_points": int(grid.shape[0]),
        "best_bs_sinr_db": _pct(best),
        "best_bs_sinr_db_by_height": by_height,
        "best_bs_rate_mbps": _pct(lk.rate_bs_bps.max(axis=1), 1e6),
        "all_bs_sinr_db": _pct(lk.sinr_bs_db),
    }
    calc = model.links_calc
    snr1 = lk.haps_snr_per_hz  # |h|² = 1
    q = cfg.quota_per_node
    out["haps_snr_db_full_band_no_fading"] = _pct(10 * np.log10(snr1 / cfg.haps_bandwidth_hz), nd=2)
    out["haps_rate_mbps_alone_full_band"] = _pct(calc.haps_rates(snr1, 1.0), 1e6, 2)
    out["haps_rate_mbps_one_slot"] = _pct(calc.haps_rates(snr1, 1.0 / q), 1e6, 2)
    out["haps_load_mbps_by_users"] = _haps_load_by_users(cfg)
    out["aggregate_mbps"] = {f"M={m}": _aggregate(cfg, m) for m in (5, 10, 30)}
    return out


def _haps_load_by_users(cfg: ChannelConfig, draws: int = 20000) -> dict:
    out = {}
    for n in range(1, cfg.quota_per_node + 1):
        model = ChannelModel(cfg, n, seed=n)
        rng = np.random.default_rng(n)
        pos = np.column_stack([rng.uniform(0, 1000, n), rng.uniform(0, 1000, n), rng.uniform(100, 300, n)])
        loads = np.array([model.step(pos).haps_load_bps for _ in range(draws)])
        assert model.latest.loads[-1] == n
        out[f"n={n}"] = {**_pct(loads, 1e6), "share_over_cmax": round(float(np.mean(loads > cfg.haps_capacity_bps)), 4)}
    return out


def _aggregate(cfg: ChannelConfig, m: int, episodes: int = 50) -> dict:
    """Σ R and Σ WR over the UAVs at the first tick (default association), over seeded random placements."""
    sum_r, sum_wr = [], []
    for s in range(episodes):
        rng = np.random.default_rng(1000 + s)
        pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])
        st = ChannelModel(cfg, m, seed=s).step(pos)
        sum_r.append(st.rate_bps.sum())
        sum_wr.append(st.weighted_rate_bps.sum())
    return {"sum_rate": _pct(sum_r, 1e6, 0), "sum_weighted_rate": _pct(sum_wr, 1e6, 0)}


def greedy_ablation(cfg: ChannelConfig, m: int = 10, seeds: int = 5, ticks: int = 1200) -> dict:
    """Share of ticks with ℓ > C_max when every UAV associates greedily (no meta-controller).

    Mobility here is only a stand-in (constant horizontal velocity ~N(0, 10 m/s), reflected at the area
    edges, altitude fixed in the corridor), not the project's flight stack.
    """
    greedy = cfg.model_copy(update={"association_mode": AssociationMode.greedy})
    per_seed = []
    for s in range(seeds):
        rng = np.random.default_rng(s)
        pos = np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])
        vel = np.column_stack([rng.normal(0, 10, (m, 2)), np.zeros(m)])
        model = ChannelModel(greedy, m, seed=s)
        viol, n_h = 0, 0
        for _ in range(ticks):
            pos = pos + vel * 0.05
            for d in (0, 1):
                out = (pos[:, d] < 0) | (pos[:, d] > cfg.area_m[d])
                vel[out, d] *= -1
                pos[:, d] = np.clip(pos[:, d], 0, cfg.area_m[d])
            st = model.step(pos)
            viol += st.capacity_violated
            n_h += int(st.loads[-1])
        per_seed.append({"violation_share": round(viol / ticks, 3), "mean_haps_users": round(n_h / ticks, 2)})
    return {"M": m, "ticks": ticks, "per_seed": per_seed}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json-config", type=Path, help="ChannelConfig as JSON (default: the shipped defaults)")
    ap.add_argument("--greedy", action="store_true", help="only the greedy-association ablation at M = 10")
    args = ap.parse_args(argv)
    cfg = ChannelConfig.model_validate_json(args.json_config.read_text()) if args.json_config else ChannelConfig()
    print(json.dumps(greedy_ablation(cfg) if args.greedy else survey(cfg), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
