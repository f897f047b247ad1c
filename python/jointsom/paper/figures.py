"""The paper's figures: Figure 2 panels, region plots of ``jointsom
compare`` and the recorded-motion curves (matplotlib, headless Agg
backend; ``pip install jointsom[paper]``). Quaternions are scalar-last."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..io import atomic_write
from ..plots import _pyplot, _save
from ..quat import from_limb, limb

__all__ = ["figure2_panel", "PANELS", "aggregate", "region_plot", "motion_curves_plot", "sparse_plot"]

#: Per panel: x field, x label, series field (or None), log-x, title.
PANELS = {
    "fig2a": ("range_deg", "constraint range R (degrees)", "nodes", False, "(a) error against constraint range"),
    "fig2b": ("patterns", "training patterns", "nodes", False, "(b) error against training patterns"),
    "fig2c": ("nodes", "output nodes", None, False, "(c) error against output nodes"),
    "fig2d": ("boundary_ratio", "boundary : central pattern ratio", None, True, "(d) error against boundary density"),
}

METRICS = (("e3_mean", "3D error, mean tip distance (unit limb)"), ("mse", "quaternion MSE"))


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
    plt = _pyplot("paper", "The Figure 2 panels (jointsom experiment)")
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


def _azimuthal(v):
    """Azimuthal equidistant projection about +x: (angle from +x) * unit
    direction in the y-z plane. The whole sphere maps into a disc of
    radius 180 degrees."""
    theta = np.degrees(np.arctan2(np.linalg.norm(v[:, 1:], axis=1), v[:, 0]))
    phi = np.arctan2(v[:, 2], v[:, 1])
    return theta * np.cos(phi), theta * np.sin(phi)


def region_plot(path, *, train, learned, ideal, test, title, n_arrows=60, grid=181):
    """Limb directions on the sphere (azimuthal equidistant about the rest
    axis +x): training limbs, the map's prototypes with lattice lines, the
    true and the learned boundaries, and arrows from invalid test inputs to
    the learned corrections. Written as PNG (and SVG next to it)."""
    plt = _pyplot("paper", "The region plot (jointsom compare --out)")
    fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
    tx, ty = _azimuthal(limb(train))
    ax.scatter(tx, ty, s=1, c="0.6", label="training limbs")
    som = learned.som_
    rows, cols, layers = som.shape_
    p = som.prototypes_
    p = p / np.linalg.norm(p, axis=1, keepdims=True)
    px, py = _azimuthal(limb(p))
    idx = np.arange(rows * cols * layers).reshape(layers, rows, cols)[0]
    for line in list(idx) + list(idx.T):
        ax.plot(px[line], py[line], lw=0.4, c="tab:blue", alpha=0.6)
    ax.scatter(px[idx.ravel()], py[idx.ravel()], s=3, c="tab:blue", label="prototypes (layer 0)")
    # Boundaries as contours of validity on a polar grid of limb directions.
    th, ph = np.meshgrid(np.linspace(0, 179.5, grid), np.linspace(-np.pi, np.pi, 2 * grid))
    v = np.column_stack([np.cos(np.radians(th.ravel())), np.sin(np.radians(th.ravel())) * np.cos(ph.ravel()),
                         np.sin(np.radians(th.ravel())) * np.sin(ph.ravel())])
    q = from_limb(v)
    gx, gy = th * np.cos(ph), th * np.sin(ph)
    for model, colour, label in ((ideal, "k", "true boundary"), (learned, "tab:red", "learned boundary")):
        ok = np.asarray(model.is_valid(q), dtype=float).reshape(th.shape)
        ax.contour(gx, gy, ok, levels=[0.5], colors=colour, linewidths=1.2)
        ax.plot([], [], c=colour, label=label)
    bad = ~np.asarray(ideal.is_valid(test))
    sel = np.flatnonzero(bad)[:n_arrows]
    if len(sel):
        ax0, ay0 = _azimuthal(limb(test[sel]))
        ax1, ay1 = _azimuthal(limb(learned.correct(test[sel])))
        ax.quiver(ax0, ay0, ax1 - ax0, ay1 - ay0, angles="xy", scale_units="xy", scale=1, width=0.002,
                  color="tab:green", label="invalid input -> correction")
    ax.set_aspect("equal")
    ax.set_xlabel("swing towards +y (degrees from the rest axis +x)")
    ax.set_ylabel("swing towards +z (degrees)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    for out, fmt in ((path, "png"), (str(path)[:-4] + ".svg", "svg")):
        with atomic_write(out, "wb") as f:
            fig.savefig(f, format=fmt, dpi=110)
    plt.close(fig)


_METHOD_COLOURS = {"learned": "tab:red", "analytic": "tab:blue", "nearest sample": "tab:orange", "tangent": "tab:green",
                   "paper": "tab:purple", "one-class SVM": "tab:brown"}


def motion_curves_plot(path, result):
    """Held-out recall against random-orientation volume, one panel per
    dataset, one curve per method (from :func:`jointsom.paper.motion_eval.evaluate_motion`)."""
    plt = _pyplot("paper", "The recorded-motion curves (jointsom evaluate-motion)")
    sets = result["datasets"]
    fig, axes = plt.subplots(1, len(sets), figsize=(4.6 * len(sets), 4.4), constrained_layout=True, squeeze=False)
    for ax, ds in zip(axes[0], sets):
        for name, m in ds["methods"].items():
            c = m["curve"]
            colour = _METHOD_COLOURS.get(name, "0.5")
            ax.plot(np.maximum(c["volume"], 1e-6), c["recall"], label=name, c=colour, lw=2.2 if name == "learned" else 1.0)
            if m.get("fitted") is not None:
                ax.plot(max(m["fitted"]["volume"], 1e-6), m["fitted"]["recall"], "o", ms=4, c=colour)
        ax.axhline(0.95, c="0.7", lw=0.6, ls="--")
        ax.set_xscale("log")
        ax.set_xlim(1e-4, 1.0)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel("random orientations accepted (volume)")
        ax.set_ylabel("held-out frames accepted (recall)")
        ax.set_title(f"{ds['name']} ({ds['frames']} frames, {ds['parts']} parts)", fontsize=10)
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Held-out recall against volume (dots: each method as fitted; learned curve over its margin)")
    _save(fig, path, plt)


def sparse_plot(path, result):
    """Learned and analytic curves for few training frames."""
    plt = _pyplot("paper", "The recorded-motion curves (jointsom evaluate-motion)")
    sets = result["datasets"]
    fig, axes = plt.subplots(1, len(sets), figsize=(4.6 * len(sets), 4.4), constrained_layout=True, squeeze=False)
    colours = ["tab:orange", "tab:green", "tab:red"]
    for ax, ds in zip(axes[0], sets):
        for col, sp in zip(colours, ds["sparse"]):
            lab = f"{sp['n_train']} frames"
            ax.plot(np.maximum(sp["learned"]["volume"], 1e-6), sp["learned"]["recall"], c=col, lw=1.6, label=f"learned, {lab}")
            ax.plot(np.maximum(sp["analytic"]["volume"], 1e-6), sp["analytic"]["recall"], c=col, lw=0.8, ls=":")
            cal = sp["calibrated"]
            ax.plot(max(cal["volume"], 1e-6), cal["recall"], "*", ms=9, c=col)
            ax.plot(max(sp["analytic_fitted"]["volume"], 1e-6), sp["analytic_fitted"]["recall"], "s", ms=4, c=col)
        ax.set_xscale("log")
        ax.set_xlim(1e-4, 1.0)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel("random orientations accepted (volume)")
        ax.set_ylabel("held-out frames accepted (recall)")
        ax.set_title(ds["name"], fontsize=10)
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Sparse recordings: learned (solid) and analytic (dotted); stars: margin calibrated to 99%; squares: analytic as fitted")
    _save(fig, path, plt)
