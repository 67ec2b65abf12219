"""The report's figures (matplotlib, Agg): Fig. 9a/9b (a metric vs M per method, CI error bars), Table I
as a table, Fig. 5 (one episode's per-UAV series) and Fig. 7 (association snapshots). Each function takes
the numbers it draws (computed by :mod:`skylane.lab.report`) and writes one PNG."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_rgba

from skylane.schemas.nodes import HAPS

from .stats import Estimate

DPI = 100
MARKERS = "osD^v<>ph*"


def _save(fig, path: Path, dpi: int = DPI) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def metric_vs_m(
    path: Path,
    series: Sequence[tuple[str, dict[int, Estimate], int, str]],
    *,
    title: str,
    ylabel: str,
) -> Path:
    """One line per (legend label, M → estimate, method index, linestyle): colour and marker by method,
    line style by metric; error bars are the 95 % CIs, each method's points shifted a little along M so
    the bars do not hide each other; the legend gives each line's episode count (range when it varies)."""
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n_methods = max((k for _, _, k, _ in series), default=0) + 1
    all_m = sorted({m for _, by_m, _, _ in series for m in by_m})
    step = min(np.diff(all_m)) if len(all_m) > 1 else 1.0
    for label, by_m, k, style in series:
        ms = [m for m in sorted(by_m) if by_m[m].mean is not None]
        if not ms:
            continue
        y = np.array([by_m[m].mean for m in ms], dtype=float)
        lo = np.array([by_m[m].lo if by_m[m].lo is not None else by_m[m].mean for m in ms], dtype=float)
        hi = np.array([by_m[m].hi if by_m[m].hi is not None else by_m[m].mean for m in ms], dtype=float)
        ns = sorted({by_m[m].n for m in ms})
        n_txt = f"n={ns[0]}" if len(ns) == 1 else f"n={ns[0]}–{ns[-1]}"
        x = np.asarray(ms, dtype=float) + (k - (n_methods - 1) / 2) * 0.06 * step
        ax.errorbar(
            x,
            y,
            yerr=[y - lo, hi - y],
            marker=MARKERS[k % len(MARKERS)],
            color=colours[k % len(colours)],
            linestyle=style,
            markerfacecolor="none" if style != "-" else None,
            capsize=3,
            label=f"{label} ({n_txt})",
        )
    ax.set_xticks(all_m)
    ax.set_xlabel("number of UAVs M")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _save(fig, path)


def _wrap(text: str, width: int) -> str:
    """Wrap each line of ``text`` at ``width`` characters (explicit line breaks kept)."""
    return "\n".join("\n".join(textwrap.wrap(part, width, break_long_words=False)) or part for part in text.split("\n"))


def table(path: Path, header: Sequence[str], rows: Sequence[Sequence[str]], *, title: str) -> Path:
    """A table as a PNG (Table I); long headers and cells are wrapped."""
    wrap = 16
    head = ["\n".join(textwrap.wrap(h, wrap)) or h for h in header]
    body = [[_wrap(str(c), 18) for c in r] for r in rows]
    lines_per_row = [max(str(c).count("\n") + 1 for c in r) for r in body] or [1]
    head_lines = max(h.count("\n") + 1 for h in head)
    height = 0.6 + 0.2 * (head_lines + sum(lines_per_row)) + 0.1 * len(body)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.45 * len(header)), height))
    ax.axis("off")
    t = ax.table(cellText=body, colLabels=head, loc="center", cellLoc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(7)
    unit = 1.0 / (head_lines + sum(lines_per_row) + len(body) + 1)
    for (r, _c), cell in t.get_celld().items():
        n_lines = head_lines if r == 0 else lines_per_row[r - 1]
        cell.set_height(unit * (n_lines + 0.8))
        if r == 0:
            cell.set_facecolor("#dde6f5")
            cell.set_text_props(weight="bold")
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def case_study(path: Path, series: dict[int, dict[str, np.ndarray]], *, title: str, distance_label: str) -> Path:
    """Fig. 5: per UAV (``series[uav]`` with arrays t, roll, pitch, p, q, r, x, y, z, distance, rate_mbps):
    attitude, body rates, 3D trajectories, distance and data rate over time."""
    fig = plt.figure(figsize=(12.0, 8.5))
    ax_att = fig.add_subplot(2, 2, 1)
    ax_w = fig.add_subplot(2, 2, 2)
    ax_3d = fig.add_subplot(2, 2, 3, projection="3d")
    ax_d = fig.add_subplot(2, 2, 4)
    ax_r = ax_d.twinx()
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (uav, s) in enumerate(sorted(series.items())):
        c = colours[i % len(colours)]
        ax_att.plot(s["t"], np.degrees(s["roll"]), color=c, label=f"UAV {uav} roll")
        ax_att.plot(s["t"], np.degrees(s["pitch"]), color=c, linestyle="--", label=f"UAV {uav} pitch")
        for comp, ls in (("p", "-"), ("q", "--"), ("r", ":")):
            ax_w.plot(s["t"], s[comp], color=c, linestyle=ls, label=f"UAV {uav} ω_{comp}")
        ax_3d.plot(s["x"], s["y"], s["z"], color=c, label=f"UAV {uav}")
        ax_3d.scatter([s["x"][0]], [s["y"][0]], [s["z"][0]], color=c, marker="o")
        ax_3d.scatter([s["x"][-1]], [s["y"][-1]], [s["z"][-1]], color=c, marker="x")
        ax_d.plot(s["t"], s["distance"], color=c, label=f"UAV {uav} distance")
        ax_r.plot(s["t"], s["rate_mbps"], color=c, linestyle="--", label=f"UAV {uav} rate")
    ax_att.axhline(15, color="grey", lw=0.8, ls=":")
    ax_att.axhline(-15, color="grey", lw=0.8, ls=":")
    ax_att.set(xlabel="time (s)", ylabel="angle (deg)", title="attitude (roll —, pitch - -; ±15° dotted)")
    ax_w.set(xlabel="time (s)", ylabel="body rate (rad/s)", title="body rates ω (p —, q - -, r ···)")
    ax_3d.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="3D trajectories (o start, x end)")
    ax_d.set(xlabel="time (s)", ylabel=distance_label, title="distance (—) vs data rate (- -)")
    ax_r.set_ylabel("data rate (Mb/s)")
    d_all = np.concatenate([np.asarray(s["distance"], dtype=float) for s in series.values()] or [np.zeros(1)])
    d_all = d_all[np.isfinite(d_all) & (d_all > 0)]
    if d_all.size and d_all.max() > 20 * d_all.min():  # BS links (100s of m) and the HAPS (20 km) together
        ax_d.set_yscale("log")
    for ax in (ax_att, ax_w, ax_d):
        ax.grid(alpha=0.3)
    ax_att.legend(fontsize=6, ncol=2)
    ax_w.legend(fontsize=6, ncol=3)
    ax_3d.legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def topologies(path: Path, grid: Sequence[Sequence[dict]], *, title: str) -> Path:
    """Fig. 7: one row per M, one 3D panel per snapshot (dict with m, seed, tick, t_s, pos (n,3), serving (n,)
    with −1 = HAPS and NaN = none, bs (B,3) or None, haps (3,) or None): UAVs coloured by serving node,
    TBS and HAPS markers (the HAPS drawn above the corridor, not at its 20 km)."""
    if grid and all(len(r) == 1 for r in grid):  # one snapshot per M: the densities side by side
        grid = [[r[0] for r in grid]]
    nrows = max(len(grid), 1)
    ncols = max((len(r) for r in grid), default=1)
    fig = plt.figure(figsize=(4.8 * ncols, 4.4 * nrows))
    cmap = plt.get_cmap("tab10")
    for r, row in enumerate(grid):
        for c, p in enumerate(row):
            ax = fig.add_subplot(nrows, ncols, r * ncols + c + 1, projection="3d")
            _topology_panel(ax, p, cmap)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path, dpi=75)  # up to 3 × 3 panels of 3D scatter: keep the file small


def _topology_panel(ax, p: dict, cmap) -> None:
    pos, srv = np.asarray(p["pos"], dtype=float).reshape(-1, 3), np.asarray(p["serving"], dtype=float)
    on_haps = srv == HAPS
    none = np.isnan(srv)
    on_bs = ~on_haps & ~none
    top = float(pos[:, 2].max()) if pos.size else 100.0
    haps_z = top * 1.6 + 20.0
    if p.get("bs") is not None:
        bs = np.asarray(p["bs"], dtype=float)
        for b, xyz in enumerate(bs):
            ax.scatter(*xyz, marker="^", s=80, color=cmap(b % 10), edgecolor="k")
            ax.text(xyz[0], xyz[1], xyz[2], f" TBS{b}", fontsize=6)
        for j in np.flatnonzero(on_bs):
            b = int(srv[j])
            ax.plot(*zip(pos[j], bs[b], strict=True), color=cmap(b % 10), lw=0.6, alpha=0.6)
    if p.get("haps") is not None:
        hx, hy = float(p["haps"][0]), float(p["haps"][1])
        ax.scatter(hx, hy, haps_z, marker="*", s=160, color="gold", edgecolor="k")
        ax.text(hx, hy, haps_z, " HAPS (not to scale)", fontsize=6)
        for j in np.flatnonzero(on_haps):
            ax.plot([pos[j, 0], hx], [pos[j, 1], hy], [pos[j, 2], haps_z], color="goldenrod", lw=0.6, ls="--")
    colours = [
        to_rgba("gold") if h else (to_rgba("lightgrey") if nn else cmap(int(s) % 10))
        for h, nn, s in zip(on_haps, none, np.nan_to_num(srv), strict=True)
    ]
    ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], c=colours, s=30, edgecolor="k", depthshade=False)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    t = p.get("t_s")
    when = f"t = {t:.2f} s" if t is not None and np.isfinite(t) else f"tick {p['tick']}"
    ax.set_title(
        f"M = {p['m']} (seed {p['seed']}, {when}): HAPS {int(on_haps.sum())}, TBS {int(on_bs.sum())}"
        + (f", none {int(none.sum())}" if none.any() else ""),
        fontsize=8,
    )
