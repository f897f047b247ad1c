"""Figures of a learned constraint and of where recorded motion leaves
it (matplotlib, headless Agg backend): ``pip install jointsom[plot]``.
The paper's figures (Figure 2 panels, region and recorded-motion plots)
are in :mod:`jointsom.paper.figures`. Quaternions are scalar-last
``(x, y, z, w)``.

Every figure function takes ``path``: a file name (written atomically) or
a binary file object (``io.BytesIO``) that receives the PNG."""

from __future__ import annotations

from pathlib import PurePath

import numpy as np

from . import _core
from ._optional import import_optional
from .io import atomic_write

__all__ = ["downsample_max", "limb_directions_plot", "model_plot", "reachable_directions", "violation_timeline"]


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


def _save(fig, path, plt, dpi=110):
    try:
        if hasattr(path, "write"):
            fig.savefig(path, format="png", dpi=dpi)
        else:
            with atomic_write(path, "wb") as f:
                fig.savefig(f, format="png", dpi=dpi)
    finally:
        plt.close(fig)


def _plain(text):
    """``text`` drawn as written: matplotlib reads ``$...$`` as mathtext,
    and joint and file names come from user files."""
    return str(text).replace("$", r"\$")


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


def downsample_max(values, max_points=1500):
    """At most ``max_points`` samples of a series that keep its peaks.

    The frames are cut into equal bins of ``ceil(n / max_points)``
    consecutive frames (the last may be shorter) and each bin is
    represented by its maximum, at the frame where it occurs (the first
    such frame on ties). A single-frame spike therefore survives any
    amount of downsampling; a series of ``max_points`` frames or fewer is
    returned whole.

    Parameters
    ----------
    values : array_like, shape (n,)
        Finite values, one per frame.
    max_points : int, default=1500
        Most samples returned, >= 1.

    Returns
    -------
    frames : ndarray of int64, shape (k,)
        Increasing frame indices, ``k <= max_points``.
    peaks : ndarray of float64, shape (k,)
        ``values[frames]``: the maximum of each bin.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1:
        raise ValueError(f"Expected a series of shape (n,), got shape {v.shape}.")
    if int(max_points) < 1:
        raise ValueError(f"max_points must be at least 1, got {max_points}.")
    n = len(v)
    if n <= max_points:
        return np.arange(n, dtype=np.int64), v.copy()
    width = -(-n // int(max_points))
    bins = -(-n // width)
    padded = np.full(bins * width, -np.inf)
    padded[:n] = v
    at = np.argmax(padded.reshape(bins, width), axis=1)
    frames = np.arange(bins, dtype=np.int64) * width + at
    return frames, v[frames]


def _merge_spans(start, end, gap):
    """Sorted, merged ``[start, end)`` intervals: ones closer than ``gap``
    become one, so thousands of short runs draw as a few patches."""
    if len(start) == 0:
        return start, end
    order = np.argsort(start, kind="stable")
    start, end = start[order], end[order]
    reach = np.maximum.accumulate(end)
    new = np.r_[True, start[1:] > reach[:-1] + gap]
    group = np.cumsum(new) - 1
    merged_end = np.zeros(group[-1] + 1)
    np.maximum.at(merged_end, group, end)
    return start[new], merged_end


def violation_timeline(path, series, frame_times, *, runs=(), worst=None, files=None, title=None,
                       max_points=1500, size=(10.0, 2.3), dpi=100):
    """Degrees outside a joint's limit over time, the files end to end.

    Each file's series is downsampled by :func:`downsample_max` (the files
    share ``max_points`` in proportion to their lengths), so peaks are
    never lost however long the take. Runs of invalid frames are shaded,
    dotted lines separate the files and the worst frame is marked with
    its frame number.

    Parameters
    ----------
    path : str, path-like or binary file object
        Where the PNG goes.
    series : list of array_like, each shape (n_i,)
        Degrees outside the limit, one value per frame of file ``i``
        (0 where valid).
    frame_times : list of float
        Seconds per frame of each file.
    runs : sequence of (file_index, first_frame, last_frame), optional
        Runs of invalid frames to shade, ``last_frame`` inclusive.
    worst : (file_index, frame, degrees), optional
        The frame to mark.
    files : list of str, optional
        File names: their base names label the segments when there are
        at most four files (else the files' numbers, from 1).
    title : str, optional
    max_points : int, default=1500
        Most points drawn over all files.
    """
    plt = _pyplot(purpose="Drawing a violation timeline (jointsom report --html)")
    series = [np.asarray(s, dtype=float) for s in series]
    dt = np.asarray(frame_times, dtype=float)
    if len(series) != len(dt):
        raise ValueError(f"Expected one frame time per series, got {len(dt)} frame times for {len(series)} series.")
    lengths = np.array([len(s) for s in series])
    offsets = np.r_[0.0, np.cumsum(lengths * dt)]
    total = offsets[-1] if offsets[-1] > 0 else 1.0
    budget = np.maximum(1, np.floor(max_points * lengths / max(lengths.sum(), 1))).astype(int)

    fig, ax = plt.subplots(figsize=size, constrained_layout=True)
    peak = 0.0
    for i, s in enumerate(series):
        if len(s) == 0:
            continue
        frames, y = downsample_max(s, budget[i])
        t = offsets[i] + frames * dt[i]
        ax.fill_between(t, 0.0, y, color="#d62728", alpha=0.25, lw=0, zorder=2)
        ax.plot(t, y, color="#b2182b", lw=0.9, zorder=3)
        peak = max(peak, float(y.max()))
    if len(runs):
        r = np.asarray(runs, dtype=np.int64).reshape(-1, 3)
        start = offsets[r[:, 0]] + r[:, 1] * dt[r[:, 0]]
        end = offsets[r[:, 0]] + (r[:, 2] + 1) * dt[r[:, 0]]
        min_width = total / 800.0
        end = np.maximum(end, start + min_width)
        start, end = _merge_spans(start, end, min_width)
        ax.broken_barh(list(zip(start, end - start)), (0, 1), transform=ax.get_xaxis_transform(),
                       facecolors="#fde0dd", edgecolors="none", zorder=0)
    for b in offsets[1:-1]:
        ax.axvline(b, color="0.45", lw=0.8, ls=":", zorder=1)
    few = files is not None and len(series) <= 4
    for i in range(len(series)):
        if lengths[i] == 0:
            continue
        label = _plain(_short(PurePath(str(files[i])).name, 28)) if few else str(i + 1)
        ax.text((offsets[i] + offsets[i + 1]) / 2, 1.0, label, transform=ax.get_xaxis_transform(),
                ha="center", va="bottom", fontsize=7, color="0.3", clip_on=False)
    if worst is not None:
        fi, frame, deg = int(worst[0]), int(worst[1]), float(worst[2])
        tw = offsets[fi] + frame * dt[fi]
        ax.plot([tw], [deg], "o", ms=5, mfc="k", mec="w", zorder=4)
        where = "right" if tw > 0.7 * total else "left"
        ax.annotate(f"{deg:.1f}\N{DEGREE SIGN} at frame {frame}" + ("" if len(series) == 1 else f" of file {fi + 1}"),
                    (tw, deg), xytext=(-6 if where == "right" else 6, -2), textcoords="offset points",
                    ha=where, va="top", fontsize=8, zorder=5)
        peak = max(peak, deg)
    ax.set_xlim(0.0, total)
    ax.set_ylim(0.0, peak * 1.15 if peak > 0 else 1.0)
    ax.set_ylabel("degrees outside", fontsize=8)
    ax.set_xlabel("seconds" + (" (files end to end)" if len(series) > 1 else ""), fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(axis="y", color="0.9", lw=0.6, zorder=0)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    if title:
        ax.set_title(_plain(title), fontsize=9, loc="left", pad=12)
    _save(fig, path, plt, dpi=dpi)


def _short(text, n):
    text = str(text)
    return text if len(text) <= n else text[: n - 1] + "\N{HORIZONTAL ELLIPSIS}"


def _subsample(v, n, rng):
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    if len(v) <= n:
        return v
    return v[np.sort(rng.choice(len(v), n, replace=False))]


def limb_directions_plot(path, train, flagged, worst=None, *, title=None, max_train=2000, max_flagged=1000,
                         random_state=0, size=(9.0, 4.2), dpi=100):
    """Limb directions on the sphere: the training frames' as a light
    cloud, the flagged frames' in red, the worst frame's marked.

    Left, an azimuthal equidistant map about the mean training direction
    (the distance from the centre is the angle in degrees); right, the
    sphere seen from that direction. Clouds larger than ``max_train`` and
    ``max_flagged`` are subsampled (seeded by ``random_state``).

    Parameters
    ----------
    path : str, path-like or binary file object
        Where the PNG goes.
    train : array_like, shape (n, 3)
        Unit limb directions of the training rotations.
    flagged : array_like, shape (m, 3)
        Unit limb directions of the flagged frames.
    worst : array_like, shape (3,), optional
        The worst frame's limb direction.
    title : str, optional
    max_train, max_flagged : int
        Most points drawn of each cloud.
    random_state : int or numpy Generator, default=0
        Seeds the subsampling.
    """
    plt = _pyplot(purpose="Drawing limb directions (jointsom report --html)")
    rng = np.random.default_rng(random_state)
    n_train, n_flagged = len(np.reshape(train, (-1, 3))), len(np.reshape(flagged, (-1, 3)))
    tr = _subsample(train, max_train, rng)
    fl = _subsample(flagged, max_flagged, rng)
    wo = None if worst is None else np.asarray(worst, dtype=float).reshape(1, 3)
    everything = np.vstack([tr, fl] + ([] if wo is None else [wo]))
    centre = tr.mean(axis=0) if len(tr) else (everything.mean(axis=0) if len(everything) else np.zeros(3))
    if np.linalg.norm(centre) < 1e-6:
        # Directions all round the sphere (or none): any centre does.
        centre = everything[0] if len(everything) else np.array([0.0, 0.0, 1.0])
    centre = centre / np.linalg.norm(centre)

    fig = plt.figure(figsize=size, constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1)
    reach = 20.0
    for cloud, style in ((tr, dict(s=3, c="0.72", label=f"training ({n_train:,})", zorder=1)),
                         (fl, dict(s=5, c="#d62728", label=f"flagged ({n_flagged:,})", zorder=2))):
        if len(cloud):
            x, y = _azimuthal_about(cloud, centre)
            ax.scatter(x, y, lw=0, **style)
            reach = max(reach, float(np.hypot(x, y).max()))
    if wo is not None:
        x, y = _azimuthal_about(wo, centre)
        ax.scatter(x, y, s=140, marker="*", c="k", edgecolors="w", lw=0.8, label="worst frame", zorder=3)
        reach = max(reach, float(np.hypot(x, y).max()))
    lim = min(185.0, reach * 1.12 + 3.0)
    step = 45 if lim > 100 else (15 if lim > 35 else 5)
    ring = np.linspace(0, 2 * np.pi, 200)
    for r in range(step, int(lim) + 1, step):
        ax.plot(r * np.cos(ring), r * np.sin(ring), c="0.88", lw=0.6, zorder=0)
    ax.set_aspect("equal")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.tick_params(labelsize=7)
    ax.set_xlabel(f"degrees from the mean training direction (rings every {step})", fontsize=8)
    ax.legend(loc="lower left", fontsize=7, markerscale=1.5, framealpha=0.85)
    if title:
        ax.set_title(_plain(title), fontsize=9, loc="left")

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    ax3.plot_wireframe(np.cos(uu) * np.sin(vv), np.sin(uu) * np.sin(vv), np.cos(vv), color="0.9", lw=0.4)
    if len(tr):
        ax3.scatter(*tr.T, s=2, c="0.6", lw=0, depthshade=False)
    if len(fl):
        ax3.scatter(*fl.T, s=4, c="#d62728", lw=0, depthshade=False)
    if wo is not None:
        ax3.scatter(*wo.T, s=120, marker="*", c="k", depthshade=False)
    ax3.quiver(0, 0, 0, *centre, color="k", lw=1.2, arrow_length_ratio=0.12)
    # From 40 degrees round the mean direction, so the cloud's place on
    # the sphere shows; the map already gives the view from straight
    # above it.
    elev = float(np.degrees(np.arcsin(np.clip(centre[2], -1, 1))))
    ax3.view_init(elev=float(np.clip(elev + 15.0, -80.0, 80.0)),
                  azim=float(np.degrees(np.arctan2(centre[1], centre[0]))) + 40.0)
    ax3.set_box_aspect((1, 1, 1), zoom=1.3)
    ax3.set_xlim(-1, 1)
    ax3.set_ylim(-1, 1)
    ax3.set_zlim(-1, 1)
    ax3.set_axis_off()
    ax3.set_title("on the unit sphere (arrow: the mean training direction)", fontsize=8)
    _save(fig, path, plt, dpi=dpi)
