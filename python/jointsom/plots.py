"""Figures (matplotlib, headless Agg backend)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

__all__ = ["figure2_panel", "PANELS"]

#: Per panel: x field, x label, series field (or None), log-x, title.
PANELS = {
    "fig2a": ("range_deg", "constraint range R (degrees)", "nodes", False, "(a) error against constraint range"),
    "fig2b": ("patterns", "training patterns", "nodes", False, "(b) error against training patterns"),
    "fig2c": ("nodes", "output nodes", None, False, "(c) error against output nodes"),
    "fig2d": ("boundary_ratio", "boundary : central pattern ratio", None, True, "(d) error against boundary density"),
}

METRICS = (("e3_mean", "3D error, mean tip distance (unit limb)"), ("mse", "quaternion MSE"))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def aggregate(rows, x, series, metric):
    """{series value: (xs, means, sds, counts)} over repetitions."""
    groups = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[r[series] if series else None][r[x]].append(r[metric])
    out = {}
    for s, by_x in sorted(groups.items(), key=lambda kv: (kv[0] is None, kv[0])):
        xs = sorted(by_x)
        vals = [np.asarray(by_x[v]) for v in xs]
        out[s] = (
            np.asarray(xs, dtype=float),
            np.array([v.mean() for v in vals]),
            np.array([v.std(ddof=1) if len(v) > 1 else 0.0 for v in vals]),
            np.array([len(v) for v in vals]),
        )
    return out


def figure2_panel(rows, panel, png_path, svg_path):
    """Draw one panel (mean with standard-deviation bars, one series per
    node count where the paper has one) to PNG and SVG."""
    from .io import atomic_write

    plt = _pyplot()
    x, xlabel, series, logx, title = PANELS[panel]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    reps = 0
    for ax, (metric, ylabel) in zip(axes, METRICS):
        for s, (xs, mean, sd, n) in aggregate(rows, x, series, metric).items():
            reps = max(reps, int(n.max()))
            label = f"{int(s)} nodes" if s is not None else None
            ax.errorbar(xs, mean, yerr=sd, marker="o", ms=4, capsize=3, label=label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if logx:
            ax.set_xscale("log", base=2)
        ax.grid(True, alpha=0.3)
        if series:
            ax.legend()
    fig.suptitle(f"Figure 2{title}: mean and sd over {reps} runs per point")
    for path, fmt in ((png_path, "png"), (svg_path, "svg")):
        with atomic_write(path, "wb") as f:
            fig.savefig(f, format=fmt, dpi=110)
    plt.close(fig)
