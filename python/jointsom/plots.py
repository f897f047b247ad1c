"""Figures of a learned constraint (matplotlib, headless Agg backend):
``pip install jointsom[plot]``. The paper's figures (Figure 2 panels,
region and recorded-motion plots) are in :mod:`jointsom.paper.figures`.
Quaternions are scalar-last ``(x, y, z, w)``."""

from __future__ import annotations

import numpy as np

from . import _core
from ._optional import import_optional
from .io import atomic_write

__all__ = ["model_plot", "reachable_directions"]


def _pyplot(extra="plot", purpose="jointsom.plots"):
    """matplotlib.pyplot on the Agg backend, or a MissingDependencyError
    naming ``extra``."""
    matplotlib = import_optional("matplotlib", extra=extra, purpose=purpose)
    matplotlib.use("Agg")
    return import_optional("matplotlib.pyplot", extra=extra, purpose=purpose)


def _frame(axis):
    """An orthonormal frame (axis, u, v) about a rest axis."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, a)
    u /= np.linalg.norm(u)
    return a, u, np.cross(a, u)


def _azimuthal_about(v, axis):
    """Azimuthal equidistant projection about ``axis`` (degrees)."""
    a, u, w = _frame(axis)
    theta = np.degrees(np.arctan2(np.linalg.norm(np.cross(v, a), axis=1), v @ a))
    phi = np.arctan2(v @ w, v @ u)
    return theta * np.cos(phi), theta * np.sin(phi)


def _save(fig, path, plt):
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def reachable_directions(model, axis, *, grid=91, twists=24):
    """On a polar grid of limb directions about ``axis``: whether some
    twist (of ``twists`` tried) makes the orientation valid. Returns
    ``(x, y, ok)`` in azimuthal-equidistant degrees."""
    a, u, w = _frame(axis)
    th, ph = np.meshgrid(np.linspace(0.0, 179.0, grid), np.linspace(-np.pi, np.pi, 2 * grid - 1))
    d = (np.cos(np.radians(th))[..., None] * a
         + np.sin(np.radians(th))[..., None] * (np.cos(ph)[..., None] * u + np.sin(ph)[..., None] * w)).reshape(-1, 3)
    swing = _core.limbs_to_quat(np.ascontiguousarray(d), tuple(a))
    ok = np.zeros(len(d), dtype=bool)
    for t in np.linspace(-np.pi, np.pi, twists, endpoint=False):
        tw = np.broadcast_to(np.r_[a * np.sin(t / 2), np.cos(t / 2)], swing.shape)
        q = _core.quat_multiply(swing, np.ascontiguousarray(tw))
        ok |= np.asarray(model.is_valid(q))
    deg = th
    return deg * np.cos(ph), deg * np.sin(ph), ok.reshape(th.shape)


def model_plot(path, model, *, title="learned region", twists=24, grid=91):
    """A learned constraint's region as limb directions on the sphere:
    left, an azimuthal equidistant map about the rest axis; right, the
    sphere itself. Training limbs, the map's prototypes (lattice lines on
    layer 0) and the boundary of the directions some twist makes valid."""
    plt = _pyplot(purpose="Drawing a learned region (jointsom plot)")
    axis = model.axis_
    fig = plt.figure(figsize=(12, 6), constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1)
    limbs = model.limbs()
    tx, ty = _azimuthal_about(limbs, axis)
    ax.scatter(tx, ty, s=2, c="0.55", label=f"training limbs ({len(limbs)})")
    som = model.som_
    rows, cols, layers = som.shape_
    p = som.prototypes_ / np.linalg.norm(som.prototypes_, axis=1, keepdims=True)
    pl = model.limbs(p)
    px, py = _azimuthal_about(pl, axis)
    idx = np.arange(rows * cols * layers).reshape(layers, rows, cols)[0]
    for line in list(idx) + list(idx.T):
        ax.plot(px[line], py[line], lw=0.4, c="tab:blue", alpha=0.5)
    ax.scatter(px, py, s=3, c="tab:blue", label="prototypes")
    gx, gy, ok = reachable_directions(model, axis, grid=grid, twists=twists)
    ax.contourf(gx, gy, ok.astype(float), levels=[0.5, 1.5], colors=["#fcd5ce"], alpha=0.7, zorder=0)
    ax.fill([], [], c="#fcd5ce", label="valid limb directions")
    cs = ax.contour(gx, gy, ok.astype(float), levels=[0.5], colors="tab:red", linewidths=1.3)
    ax.plot([], [], c="tab:red", label=f"learned boundary (some of {twists} twists valid)")
    ring = np.linspace(0, 2 * np.pi, 200)
    for r in (45, 90, 135, 180):
        ax.plot(r * np.cos(ring), r * np.sin(ring), c="0.85", lw=0.6, zorder=0)
    ax.set_aspect("equal")
    ax.set_xlim(-185, 185)
    ax.set_ylim(-185, 185)
    a = np.round(axis, 3).tolist()
    ax.set_xlabel(f"degrees from the rest axis {a} (rings every 45)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)

    a3, u, w = _frame(axis)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, np.pi, 20))
    ax3.plot_wireframe(np.cos(uu) * np.sin(vv), np.sin(uu) * np.sin(vv), np.cos(vv), color="0.9", lw=0.4)
    ax3.scatter(*limbs.T, s=2, c="0.45")
    ax3.scatter(*pl.T, s=3, c="tab:blue")
    for seg in cs.allsegs[0]:
        if len(seg) < 2:
            continue
        th = np.radians(np.hypot(seg[:, 0], seg[:, 1]))
        phi = np.arctan2(seg[:, 1], seg[:, 0])
        d = np.cos(th)[:, None] * a3 + np.sin(th)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)
        ax3.plot(*d.T, c="tab:red", lw=1.3)
    ax3.quiver(0, 0, 0, *a3, color="k", lw=1.5, arrow_length_ratio=0.1)
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_title("limb directions on the sphere (black: rest axis)")
    _save(fig, path, plt)
