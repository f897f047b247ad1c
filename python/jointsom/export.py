"""A skeleton's learned limits exported as the limit shapes engines and DCC
tools take, with how much of the learned region each shape keeps.

For every joint with a ``learned`` or ``static`` limit (see
:mod:`jointsom.skeleton`), :func:`export_skeleton` fits the conventional
shape that best matches it to the joint's training rotations:

``engine-json`` and ``usd``
    A swing ellipse about a fitted frame plus a twist range
    (:class:`~jointsom.limits.SwingTwistLimit`): PhysX's D6 joint, Jolt's
    ``SwingTwistConstraint``, a UsdPhysics joint.
``blender``
    A minimum and maximum per Euler channel in the bone's local space
    (:class:`~jointsom.limits.EulerBoxLimit`): Blender's *Limit Rotation*
    constraint, written as a script to run in Blender.

Each shape is shrunk from the training extremes until it keeps ``keep`` of
the training rotations and no fewer (one trimming step further would keep
fewer), so that a few stray frames do not set the limit. Each joint's export
says how well the shape matches the learned region:

``recall.training``
    Share of the training rotations the shape accepts (at least ``keep``).
``recall.learned``
    Share of the rotations the learned model accepts (uniformly spread
    over its region) that the shape accepts.
``volume.shape``, ``volume.learned``
    Share of uniformly random rotations the shape accepts, and the learned
    model accepts.
``volume.shape_not_learned``
    Share of uniformly random rotations the shape accepts and the learned
    model rejects: what the shape admits beyond the learned region.

The shares of uniform rotations are estimated by importance sampling:
half the samples uniform, half uniform in balls about the training
rotations (where the learned region and the shapes are), each weighted by
the inverse of the mixture's density; unbiased like plain uniform
sampling, with far more samples in the (often tiny) regions.
``sampling`` in each joint's entry says how many. Seeds come from
``random_state`` and the joint's name, so a joint's numbers do not depend
on the other joints.

The static joints' shapes are widened by the skeleton's ``static_tol`` on
every side, as their learned limit is. For the Blender box the training
rotations are first taken into the bone's local space
(:func:`blender_rest_rotations`), the box is fitted to the Euler angles as
Blender decomposes them (:func:`blender_euler`), in the Euler order of
least box volume (:func:`euler_box_volume`), and ``keep`` holds as
Blender's constraint reads the box (:func:`blender_box_accepts`).

Skeleton models keep the limits, not the training rotations, so the export
takes the model and the takes it was fitted on (checked to be the model's
rig; the export records whether they are the takes the model names). The
BVH takes also give what the Blender export needs and the model file does
not hold: the End Sites, which set the bones Blender's BVH importer builds.

Joints without a limit (``root``, ``skipped``, ``excluded``) are listed as
free. Quaternions are scalar-last ``(x, y, z, w)`` (scipy's order) in every
file written here except where a format fixes another order (USD's
``quatf`` is written ``(w, x, y, z)``, as USD's text format defines it), and
each file says so. Angles are degrees in the files; the Blender script
converts them to the radians Blender's Python API takes.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import _core
from ._validation import check_choice, check_float, check_int, seed_from
from ._version import __version__
from .errors import InvalidParameterError, OutputFormatError, RigMismatchError
from .io import atomic_write
from .limits import LIMIT_TOL, EulerBoxLimit, SwingTwistLimit
from .quat import X_AXIS
from .skeleton import ROTATION_FRAME, Rig, SkeletonConstraint, _joint_seed, _takes

__all__ = ["export_skeleton", "export_shapes", "summary_table", "JointExport", "FORMATS", "SHAPE_OF_FORMAT",
           "EXPORT_FORMAT",
           "EXPORT_SCHEMA_VERSION", "DEFAULT_KEEP", "DEFAULT_SAMPLES", "BLENDER_ORDERS", "blender_euler",
           "blender_box_accepts", "blender_rest_rotations", "euler_box_volume", "usd_name"]

#: Export formats and the suffix each output file must carry.
FORMATS = {"engine-json": ".json", "usd": ".usda", "blender": ".py"}
#: The ``format`` field of an engine-json file.
EXPORT_FORMAT = "jointsom-joint-limits"
#: Version of the engine-json layout.
EXPORT_SCHEMA_VERSION = 1
DEFAULT_KEEP = 0.99
#: Uniform random rotations behind each joint's volume and recall numbers (and as many again in
#: balls about its training rotations).
DEFAULT_SAMPLES = 20_000
#: Blender's Euler orders; each joint's box is in the one of least volume (the first on ties).
BLENDER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

#: The limit shape each format takes.
SHAPE_OF_FORMAT = {"engine-json": "swing-twist", "usd": "swing-twist", "blender": "euler-box"}


@dataclass
class JointExport:
    """One joint of an export: its place in the rig, the fitted shape (None
    for a free joint) and the numbers that say how well it matches."""

    name: str
    parent: str | None
    status: str
    kind: str
    offset: tuple[float, float, float]
    #: ``"swing-twist"``, ``"euler-box"`` or ``"free"``.
    limit: str
    #: A :class:`SwingTwistLimit` (in the joint's frame) or an
    #: :class:`EulerBoxLimit` (in the Blender bone's local space); None when free.
    shape: object = None
    #: Blender's Euler order of the box (``"XYZ"`` ...); None otherwise.
    blender_order: str | None = None
    #: The Blender bone's rest rotation in the rig's frame (3x3), for ``blender``.
    rest: np.ndarray | None = None
    frames: int = 0
    recall: dict = field(default_factory=dict)
    volume: dict = field(default_factory=dict)
    sampling: dict = field(default_factory=dict)

    def numbers(self) -> dict:
        """The format-independent entry: name, parent, status, limit, recall, volume."""
        return {"name": self.name, "parent": self.parent, "status": self.status, "kind": self.kind,
                "limit": self.limit, "frames": self.frames, "recall": dict(self.recall), "volume": dict(self.volume),
                "sampling": dict(self.sampling)}


# -- the export ---------------------------------------------------------------------


def export_skeleton(model, takes, fmt, path, *, keep=DEFAULT_KEEP, samples=DEFAULT_SAMPLES, random_state=0) -> dict:
    """Write a skeleton's limits as conventional limit shapes, and return
    the summary (the per-joint numbers the file holds too).

    Parameters
    ----------
    model : SkeletonConstraint or path
        A fitted skeleton, or the file :meth:`SkeletonConstraint.save` wrote.
    takes : list of paths or parsed takes
        The takes the model was fitted on (the file keeps the limits, not
        the training rotations); they must have the model's rig.
    fmt : {"engine-json", "usd", "blender"}
        ``engine-json`` (``.json``), ``usd`` (``.usda``) or ``blender``
        (``.py``, a BVH rig only); see the module docstring.
    path : path
        The file to write; its suffix must be the format's.
    keep : float, default=0.99
        Share of each joint's training rotations its shape must accept.
    samples : int, default=20000
        Uniform random rotations behind each joint's volume and recall
        numbers, and as many again in balls about its training rotations.
    random_state : int, default=0
        Seeds the sampling (each joint's seed comes from this and its name).

    Returns
    -------
    dict
        ``{"format", "path", "keep", "takes", "same_takes_as_fit", "joints":
        [per joint: name, parent, status, kind, limit, frames, recall,
        volume, sampling], "summary"}``.
    """
    if fmt not in FORMATS:
        raise InvalidParameterError(f"Expected fmt to be one of {', '.join(FORMATS)}, got {fmt!r}.")
    path = Path(path)
    if path.suffix.lower() != FORMATS[fmt]:
        has = f"the suffix {path.suffix!r}" if path.suffix else "no suffix"
        raise OutputFormatError(f"{path}: the {fmt} export is a {FORMATS[fmt]} file, but the output name has {has}; "
                                f"name it with {FORMATS[fmt]}, for example {path.with_suffix(FORMATS[fmt])}.")
    if not isinstance(model, SkeletonConstraint):
        model = SkeletonConstraint.load(model)
    model._check_fitted("limits_")
    if takes is None or (not isinstance(takes, (str, Path)) and not hasattr(takes, "joints") and not len(takes)):
        names = ", ".join(t["file"] for t in model.takes_)
        raise InvalidParameterError(f"the export needs the takes the model was fitted on ({names}): the model keeps its "
                                    "limits but not the training rotations the shapes are fitted to. Pass them "
                                    "(--takes TAKE...).")
    takes = _takes(takes)
    joints = export_shapes(model, takes, SHAPE_OF_FORMAT[fmt], keep=keep, samples=samples, random_state=random_state)
    summary = _summary(model, takes, fmt, path, keep, joints)
    writer = {"engine-json": _write_engine_json, "usd": _write_usd, "blender": _write_blender}[fmt]
    writer(path, model, joints, summary)
    return summary


def export_shapes(model, takes, shape, *, keep=DEFAULT_KEEP, samples=DEFAULT_SAMPLES, random_state=0) -> list[JointExport]:
    """Every joint of ``model`` with its fitted ``shape`` (``"swing-twist"``
    or ``"euler-box"``) and numbers, in the rig's order; see
    :func:`export_skeleton` (which writes them)."""
    shape = check_choice(shape, "shape", {"swing-twist", "euler-box"})
    keep = check_float(keep, "keep", 0.0, 1.0, lo_open=True)
    samples = check_int(samples, "samples", 1)
    seed = seed_from(random_state)
    takes = _takes(takes)
    for t in takes:
        diff = model.rig_.difference(Rig.of(t), "the model", str(t.path))
        if diff:
            raise RigMismatchError(f"{t.path}: not the model's rig: {diff}. Export with the takes the model was fitted on.")
    rests = None
    if shape == "euler-box":
        if model.rig_.format != "bvh":
            raise InvalidParameterError("the blender export needs a BVH rig (Blender builds its bones with its BVH "
                                        f"importer), but the model's rig is {model.rig_.format}; export engine-json or "
                                        "usd instead.")
        rests = blender_rest_rotations(takes[0])
    names = model.joint_names_
    out = []
    for j in model.rig_.joints:
        e = JointExport(name=j.name, parent=None if j.parent is None else names[j.parent], status=model.status_[j.name],
                        kind=j.kind, offset=tuple(float(v) for v in j.offset), limit="free",
                        frames=int(model.frames_[j.name]))
        if rests is not None:
            e.rest = rests[j.name]
        limit = model.limits_[j.name]
        if limit is not None:
            q = np.concatenate([model.rotations(t, j.name) for t in takes])
            e.frames = int(len(q))
            rng = np.random.default_rng(_joint_seed(seed, j.name))
            margin = float(model.margin_deg_[j.name] or 0.0) if e.status == "static" else 0.0
            # Balls about the training rotations as wide as the learned margin reaches (5 to 60 degrees).
            ball = min(60.0, max(5.0, float(model.margin_deg_[j.name] or 0.0) + 5.0))
            fit = _fit_swing_twist_joint if shape == "swing-twist" else _fit_euler_box_joint
            fit(e, limit, q, keep, margin, samples, rng, ball)
        out.append(e)
    return out


# -- fitting the shapes to keep a share of the rotations -------------------------------


def _largest_trim(n, keep, share):
    """The largest ``k`` in ``[0, n // 2]`` with ``share(k) >= keep``, for a
    ``share`` that does not grow with ``k`` (each step trims one more row
    from every end); ``share(0)`` must reach ``keep``. Bisection."""
    lo, hi = 0, max(0, (n - 1) // 2)
    if share(hi) >= keep:
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if share(mid) >= keep:
            lo = mid
        else:
            hi = mid
    return lo


def _fit_swing_twist_joint(e, learned, q, keep, margin, samples, rng, ball_deg):
    """The swing ellipse and twist range kept to ``keep`` of ``q``: the
    smallest-area ellipse about the chordal mean that holds every training
    swing (:class:`SwingTwistLimit`'s fit), scaled down, and the twist
    range, both trimmed by the same number ``k`` of rows (``k`` from each
    end of the sorted twist angles, ``2 k`` from the largest swings by
    their ellipse radius), ``k`` as large as keeps ``keep``."""
    axis = getattr(learned, "axis_", None)
    base = SwingTwistLimit(X_AXIS if axis is None else tuple(float(v) for v in axis), shape="ellipse").fit(q)
    _, _, _, _, pc, tw, _ = base._query(q, False)
    a, b = (math.radians(float(v)) for v in base.swing_limits_)
    lo, hi = (math.radians(float(v)) for v in base.twist_range_)
    mid = (lo + hi) / 2
    n = len(q)
    rho = np.zeros(n) if a == b == 0 else np.hypot(pc[:, 0] / a, pc[:, 1] / b)
    dt = mid + _wrap(tw - mid)
    r, d = np.sort(rho), np.sort(dt)

    def bounds(k):
        return r[max(n - 1 - 2 * k, 0)], d[k], d[n - 1 - k]

    def share(k):
        s, t0, t1 = bounds(k)
        return float(np.mean((rho <= s) & (dt >= t0) & (dt <= t1)))

    s, t0, t1 = bounds(_largest_trim(n, keep, share))
    doc = base.to_dict()
    doc["swing_limits_deg"] = [math.degrees(a * s), math.degrees(b * s)]
    doc["twist_range_deg"] = [math.degrees(t0), math.degrees(t1)]
    doc["params"]["margin"] = float(margin)
    doc["calibration"] = None
    shape = SwingTwistLimit.from_dict(doc, path=f"joint {e.name!r}")
    e.limit, e.shape = "swing-twist", shape
    e.recall["training"] = float(np.mean(shape.is_valid(q)))
    sample = _sample(q, ball_deg, samples, rng)
    _measure(e, learned, q, sample, np.asarray(shape.is_valid(sample[0])))


def _fit_euler_box_joint(e, learned, q, keep, margin, samples, rng, ball_deg):
    """The Euler box in the Blender bone's local space kept to ``keep`` of
    ``q``, in the Blender Euler order whose box has the least volume
    (:func:`euler_box_volume`; the first of ``BLENDER_ORDERS`` on ties).
    For each order, each axis's angles as Blender decomposes the training
    rotations (:func:`blender_euler`), unwrapped around their circular
    mean, are trimmed by the same number ``k`` of rows from each end, ``k``
    as large as keeps ``keep`` of the rotations as Blender reads the box
    (:func:`blender_box_accepts`)."""
    r = Rotation.from_matrix(e.rest).as_quat()
    qb = _conjugate_by(q, r)
    n = len(q)
    best = None
    for order in BLENDER_ORDERS:
        seq = order[::-1]  # Blender's XYZ (X applied first) is EulerBoxLimit's intrinsic Z, Y, X
        e_train = blender_euler(qb, order)
        mean = np.arctan2(np.sin(e_train).mean(axis=0), np.cos(e_train).mean(axis=0))
        ang = np.sort(mean + _wrap(e_train - mean), axis=0)
        cols = ["XYZ".index(c) for c in seq]

        def box(k, ang=ang, mean=mean, cols=cols, seq=seq):
            doc = {"params": {"order": seq, "margin": float(margin)},
                   "mean_deg": [math.degrees(float(mean[c])) for c in cols],
                   "low_deg": [math.degrees(float(ang[k, c])) for c in cols],
                   "high_deg": [math.degrees(float(ang[n - 1 - k, c])) for c in cols],
                   "n_input": n, "calibration": None}
            return EulerBoxLimit.from_dict(doc, path=f"joint {e.name!r}")

        def share(k, box=box, e_train=e_train):
            return float(np.mean(_box_inside(box(k), e_train)))

        shape = box(_largest_trim(n, keep, share))
        vol = euler_box_volume(shape)
        if best is None or vol < best[0]:
            best = (vol, order, shape)
    _, order, shape = best
    e.limit, e.shape, e.blender_order = "euler-box", shape, order
    e.recall["training"] = float(np.mean(blender_box_accepts(shape, order, qb)))
    sample = _sample(q, ball_deg, samples, rng)
    inside = blender_box_accepts(shape, order, _conjugate_by(sample[0], r))
    _measure(e, learned, q, sample, inside)


# -- recall and volume -------------------------------------------------------------------


def _measure(e, learned, q, sample, shape_in):
    """Fill ``e.recall["learned"]``, ``e.volume`` and ``e.sampling`` from
    the weighted random rotations of :func:`_sample` (``shape_in``: which of
    them the shape accepts)."""
    s, w, info = sample
    shape_in = np.asarray(shape_in, dtype=bool)
    learned_in = np.asarray(learned.is_valid(s), dtype=bool)
    vol_learned = float(w[learned_in].sum())
    e.recall["learned_training"] = float(np.mean(learned.is_valid(q)))
    e.recall["learned"] = float(w[shape_in & learned_in].sum()) / vol_learned if vol_learned > 0 else None
    e.volume = {"shape": float(w[shape_in].sum()), "learned": vol_learned,
                "shape_not_learned": float(w[shape_in & ~learned_in].sum())}
    e.sampling = {**info, "learned_hits": int(learned_in.sum())}


def _ball_share(rho):
    """Share of all rotations within angle ``rho`` (radians) of a given one:
    the rotation angle of a uniform rotation has density ``(1 - cos t) / pi``."""
    return (rho - math.sin(rho)) / math.pi


def _sample(q, ball_deg, samples, rng):
    """Random rotations and the importance weights that make ``weights @
    inside`` an unbiased estimate of the share of all rotations inside a
    region: ``samples`` uniform rotations and ``samples`` uniform in balls of
    radius ``ball_deg`` about centres spread over ``q`` (``q`` thinned to
    half that spacing, so the balls hold every rotation within half the
    radius of a training one), a defensive mixture whose density (relative
    to the uniform one) is ``1/2 + (1/2) c(x) / (m V)`` for a rotation in
    ``c(x)`` of the ``m`` balls of share ``V`` each. The uniform half keeps
    the weights at most 2 wherever the region lies; the balls put half the
    samples where the learned region and the shapes are.

    Returns ``(rotations (2 samples, 4), weights, info)``."""
    rho = math.radians(ball_deg)
    centres = np.ascontiguousarray(q[_core.quat_thin(np.ascontiguousarray(q), rho / 2).astype(np.intp)])
    m, share = len(centres), _ball_share(rho)
    u = rng.standard_normal((samples, 4))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    angle = _angle_quantile(rng.uniform(0.0, share, samples))
    axis = rng.standard_normal((samples, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    rel = np.column_stack([axis * np.sin(angle / 2)[:, None], np.cos(angle / 2)])
    balls = _core.quat_multiply(centres[rng.integers(0, m, samples)], np.ascontiguousarray(rel))
    x = np.ascontiguousarray(np.concatenate([u, balls]))
    count = np.zeros(len(x))
    cos_half = math.cos(rho / 2)
    for i in range(0, len(x), 4096):
        count[i:i + 4096] = (np.abs(x[i:i + 4096] @ centres.T) >= cos_half).sum(axis=1)
    density = 0.5 + 0.5 * count / (m * share)
    w = 1.0 / (len(x) * density)
    info = {"uniform": int(samples), "in_balls": int(samples), "ball_deg": float(ball_deg), "balls": int(m)}
    return x, w, info


def _angle_quantile(u):
    """The rotation angle ``t`` in [0, pi] with ``(t - sin t) / pi = u``
    (the inverse of the angle's distribution function): Newton's method
    from the small-angle root ``(6 pi u)^(1/3)``, kept inside a bisection
    bracket, to within a few ulps."""
    target = np.asarray(u, dtype=float) * math.pi
    lo, hi = np.zeros_like(target), np.full_like(target, math.pi)
    t = np.minimum(np.cbrt(6.0 * target), math.pi)
    for _ in range(60):
        f = t - np.sin(t) - target
        lo, hi = np.where(f < 0, t, lo), np.where(f > 0, t, hi)
        slope = 1.0 - np.cos(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = t - f / slope
        nxt = np.where(f == 0, t, np.where((step > lo) & (step < hi), step, (lo + hi) / 2))
        if np.all(np.abs(nxt - t) <= 4e-16 * np.maximum(t, 1e-300)):
            return nxt
        t = nxt
    return t


def _conjugate_by(q, r):
    """``conj(r) * q * r`` rowwise: rotations ``q`` of a frame seen in the
    frame rotated by ``r`` (for a bone with rest rotation ``R``, the
    matrix ``R^T M R``)."""
    n = len(q)
    rr = np.ascontiguousarray(np.broadcast_to(r, (n, 4)))
    left = _core.quat_multiply(_core.quat_conjugate(rr), np.ascontiguousarray(q))
    return _core.quat_multiply(left, rr)


def _wrap(a):
    return a - 2 * math.pi * np.round(a / (2 * math.pi))


# -- Blender: its importer's bones and its Limit Rotation ------------------------------------


def blender_rest_rotations(take) -> dict:
    """Each BVH joint's bone rest rotation (3x3) in the BVH file's frame, as
    Blender's BVH importer (``io_anim_bvh/import_bvh.py``) builds the bone.

    The importer puts a bone's head at the joint and its tail at the End
    Site, at the only child's head, or at the mean of its children's heads
    (a joint without any stays at its head); a bone shorter than 0.001 gets
    0.1 added to its tail's y. The rest rotation is then the one Blender's
    ``vec_roll_to_mat3`` gives with roll 0: the smallest rotation taking +y
    onto the bone (+y onto -y: the turn about z). A pose bone's local
    rotation is ``R^T M R`` for the joint's BVH rotation ``M``; the
    importer's axis conversion (``global_matrix``, applied to the armature
    afterwards) turns the bones with the object and leaves these local
    rotations as they are."""
    joints = take.joints
    heads = []
    for j in joints:
        off = np.asarray(j.offset, dtype=float)
        heads.append(off if j.parent is None else heads[j.parent] + off)
    out = {}
    for i, j in enumerate(joints):
        head = heads[i]
        if getattr(j, "end_site", None) is not None:
            tail = head + np.asarray(j.end_site, dtype=float)
        elif not j.children:
            tail = head.copy()
        elif len(j.children) == 1:
            tail = heads[j.children[0]].copy()
        else:
            tail = np.mean([heads[c] for c in j.children], axis=0)
        if np.linalg.norm(tail - head) <= 0.001:
            tail = tail + np.array([0.0, 0.1, 0.0])
        d = tail - head
        out[j.name] = _vec_roll_to_mat3(d / np.linalg.norm(d))
    return out


def _vec_roll_to_mat3(nor):
    """Blender's ``vec_roll_to_mat3_normalized`` with roll 0: columns x, y,
    z of the bone's rest frame, y along ``nor``."""
    x, y, z = (float(v) for v in nor)
    theta = 1.0 + y
    alt = x * x + z * z
    if theta > 6.1e-3 or alt > 2.5e-4 ** 2:
        if theta <= 6.1e-3:
            theta = alt * 0.5 + alt * alt * 0.125  # near -y: Blender's series for 1 + y
        cols = [(1 - x * x / theta, -x, -x * z / theta), (x, y, z), (-x * z / theta, -z, 1 - z * z / theta)]
        return np.array(cols).T
    return np.diag([-1.0, -1.0, 1.0])  # along -y: the half turn about z


def blender_euler(q, order) -> np.ndarray:
    """Euler angles (radians, columns x, y, z) of rotations ``q`` as
    Blender's ``mat3_normalized_to_eulO`` decomposes them in Blender's
    ``order`` (``"XYZ"``: X applied first, so ``Rz Ry Rx``, scipy's
    extrinsic ``"xyz"``): of the two solutions, each angle in [-pi, pi], the
    one with the smaller sum of absolute angles (the first on ties)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy's split, as Blender's
        e1 = Rotation.from_quat(q).as_euler(order.lower())
    e2 = _wrap(np.column_stack([e1[:, 0] + math.pi, math.pi - e1[:, 1], e1[:, 2] + math.pi]))
    pick = np.abs(e1).sum(axis=1) > np.abs(e2).sum(axis=1)
    e = np.where(pick[:, None], e2, e1)
    out = np.empty_like(e)
    for k, axis in enumerate(order):
        out[:, "XYZ".index(axis)] = e[:, k]
    return out


def blender_box_accepts(box, order, q) -> np.ndarray:
    """Which rotations ``q`` (in the bone's local space) Blender's Limit
    Rotation with ``box``'s limits in Blender's ``order`` leaves unchanged:
    each angle of :func:`blender_euler` within its axis's range on the
    circle (a range of 360 degrees or more is not limited), with
    ``LIMIT_TOL``'s slack as :class:`EulerBoxLimit` has."""
    return _box_inside(box, blender_euler(q, order))


def _box_inside(box, angles):
    """:func:`blender_box_accepts` of Euler angles (radians, columns x, y, z)."""
    lim = box.limits_deg()
    ok = np.ones(len(angles), dtype=bool)
    for k, axis in enumerate(box.order_):
        lo, hi = math.radians(lim["low"][k]), math.radians(lim["high"][k])
        if hi - lo >= 2 * math.pi:
            continue
        # The angle's place on the arc from lo, counter-clockwise: inside up to the arc's length.
        t = np.mod(angles[:, "XYZ".index(axis)] - lo, 2 * math.pi)
        ok &= (t <= hi - lo + LIMIT_TOL) | (t >= 2 * math.pi - LIMIT_TOL)
    return ok


def euler_box_volume(box) -> float:
    """The share of all rotations in an Euler box, from the Haar measure in
    Tait-Bryan angles, ``|cos b| da db dc / (8 pi^2)`` (``b`` the middle
    angle): ``width_1 * width_3 * (integral of |cos b| over the middle
    range) / (8 pi^2)``, each width at most a full turn, at most 1. Exact
    for a box whose triples are each the one solution counted of their
    rotation (middle range within [-90, 90] degrees); an upper bound
    otherwise. Used to choose the Euler order, so that the choice does not
    depend on random samples."""
    lim = box.limits_deg()
    lo, hi = (np.radians(lim["low"]), np.radians(lim["high"]))
    w1, w3 = (min(float(hi[i] - lo[i]), 2 * math.pi) for i in (0, 2))
    return min(1.0, w1 * w3 * min(_abs_cos_integral(float(lo[1]), float(hi[1])), 4.0) / (8 * math.pi**2))


def _abs_cos_integral(a, b):
    """The integral of ``|cos t|`` from ``a`` to ``b`` (``a <= b``): the
    antiderivative ``2 k + (-1)^k sin t`` on ``[k pi - pi/2, k pi + pi/2)``."""
    def g(t):
        k = math.floor((t + math.pi / 2) / math.pi)
        return 2 * k + (-1) ** k * math.sin(t)
    return g(b) - g(a)


def _blender_channels(e: JointExport) -> dict:
    """The box as Blender's constraint takes it: per axis x, y, z the range
    in degrees and whether it is limited."""
    lim = e.shape.limits_deg()
    out = {}
    for k, axis in enumerate(e.shape.order_):
        lo, hi = float(lim["low"][k]), float(lim["high"][k])
        out[axis.lower()] = (lo, hi, hi - lo < 360.0)
    return out


# -- the summary ---------------------------------------------------------------------------


def _summary(model, takes, fmt, path, keep, joints) -> dict:
    fitted = [(t["file"], int(t["frames"])) for t in model.takes_]
    given = [(Path(str(t.path)).name, int(t.n_frames)) for t in takes]
    limited = [e for e in joints if e.limit != "free"]

    def stat(get, fn):
        vals = [v for v in (get(e) for e in limited) if v is not None]
        return fn(vals) if vals else None

    return {
        "format": fmt, "path": str(path), "keep": keep,
        "takes": [{"file": f, "frames": n} for f, n in given],
        "same_takes_as_fit": sorted(fitted) == sorted(given),
        "joints": [e.numbers() for e in joints],
        "summary": {
            "limited": len(limited), "free": len(joints) - len(limited),
            "free_joints": {e.name: e.status for e in joints if e.limit == "free"},
            "min_training_recall": stat(lambda e: e.recall["training"], min),
            "mean_learned_recall": stat(lambda e: e.recall["learned"], lambda v: float(np.mean(v))),
            "max_shape_not_learned": stat(lambda e: e.volume["shape_not_learned"], max),
        },
    }


def summary_table(summary, *, top=None) -> str:
    """The per-joint numbers of an export as a text table (limited joints;
    the free ones counted on the last line)."""
    rows = [j for j in summary["joints"] if j["limit"] != "free"]
    if top is not None:
        rows = rows[:top]
    width = max([len("joint")] + [len(j["name"]) for j in rows])
    lines = [f"{'joint':<{width}}  {'status':<7} {'shape':<11} {'recall_train':>12} {'recall_learned':>14} "
             f"{'vol_shape':>10} {'vol_learned':>11} {'vol_extra':>10}"]

    def pct(v):
        return "" if v is None else f"{100 * v:.2f}%"

    for j in rows:
        r, v = j["recall"], j["volume"]
        lines.append(f"{j['name']:<{width}}  {j['status']:<7} {j['limit']:<11} {pct(r['training']):>12} "
                     f"{pct(r['learned']):>14} {pct(v['shape']):>10} {pct(v['learned']):>11} "
                     f"{pct(v['shape_not_learned']):>10}")
    s = summary["summary"]
    lines.append(f"{s['limited']} joints limited, {s['free']} free "
                 f"({', '.join(sorted(set(s['free_joints'].values())))})" if s["free"] else
                 f"{s['limited']} joints limited, none free")
    return "\n".join(lines)


# -- engine-json ------------------------------------------------------------------------------

ENGINE_CONVENTION = {
    "handedness": "right-handed, as the rig's file (BVH, DeepMimic)",
    "quaternion_order": "x, y, z, w (scalar last)",
    "angles": "degrees",
    "rotation_frame": ROTATION_FRAME,
    "joint_frames": ("frame_parent is the joint frame's rotation in the parent's frame (PhysX's localPose0, "
                     "UsdPhysics' localRot0), frame_child the same frame in the joint's own frame (localPose1, "
                     "localRot1): frame_parent = centre * frame_child, where centre is the fitted mean local "
                     "rotation. The relative rotation checked is r = conj(frame_parent) * q * frame_child for a "
                     "local rotation q."),
    "twist_axis": ("+x of the joint frame (PhysX D6's twist axis; Jolt's TwistAxis); twist_axis gives it in the "
                   "joint's own frame. r = swing * twist, twist about +x, swing about an axis in the y-z plane."),
    "swing": ("an ellipse in the swing's rotation vector (angle times unit axis) (0, sy, sz): (sy / swing_y)^2 + "
              "(sz / swing_z)^2 <= 1, with swing_y the half-angle of rotation about the frame's +y (PhysX's "
              "swing1 / PxJointLimitCone yAngle; Jolt's PlaneHalfConeAngle with PlaneAxis = the frame's +z) and "
              "swing_z about +z (PhysX's swing2 / zAngle; Jolt's NormalHalfConeAngle). Along the two axes this "
              "is every engine's ellipse; between them PhysX tests tan(angle / 4) and Jolt sin(angle / 2), so "
              "their boundary differs from this one by swing_boundary_gap_deg at most."),
    "twist": "twist angle of r about +x in (-180, 180], limited to [twist_min, twist_max] (either end may lie "
             "beyond +-180 when the range crosses the half turn)",
}


def _swing_twist_entry(e: JointExport) -> dict:
    st = e.shape
    lim = st.limits_deg()
    basis = np.column_stack([st.axis_, st.swing_frame_[0], st.swing_frame_[1]])  # +x, +y, +z of the joint frame
    child = Rotation.from_matrix(basis).as_quat()
    parent = _core.quat_multiply(np.ascontiguousarray(st.centre_[None]), np.ascontiguousarray(child[None]))[0]
    a, b = (float(v) for v in lim["swing"])
    return {"centre": [float(v) for v in st.centre_], "frame_parent": [float(v) for v in _canonical(parent)],
            "frame_child": [float(v) for v in _canonical(child)], "twist_axis": [float(v) for v in st.axis_],
            "swing_axes": [[float(v) for v in st.swing_frame_[0]], [float(v) for v in st.swing_frame_[1]]],
            "swing_y_deg": a, "swing_z_deg": b, "twist_min_deg": float(lim["twist"][0]),
            "twist_max_deg": float(lim["twist"][1]), "swing_boundary_gap_deg": _boundary_gaps(a, b)}


def _canonical(q):
    q = np.asarray(q, dtype=float)
    return -q if q[3] < 0 else q


def _boundary_gaps(a_deg, b_deg) -> dict:
    """The largest difference in swing angle, over directions in the swing
    plane, between this ellipse (in the rotation vector) and the ellipse
    with the same half-angles that PhysX (in ``tan(angle / 4)``) and Jolt
    (in ``sin(angle / 2)``) test."""
    a, b = math.radians(a_deg), math.radians(b_deg)
    if a <= 0 or b <= 0:
        return {"physx": 0.0, "jolt": 0.0}
    phi = np.linspace(0.0, math.pi / 2, 2001)
    c2, s2 = np.cos(phi) ** 2, np.sin(phi) ** 2
    ours = 1.0 / np.sqrt(c2 / a**2 + s2 / b**2)
    physx = 4.0 * np.arctan(1.0 / np.sqrt(c2 / math.tan(a / 4) ** 2 + s2 / math.tan(b / 4) ** 2))
    out = {"physx": float(np.degrees(np.abs(physx - ours).max()))}
    sa, sb = math.sin(min(a, math.pi) / 2), math.sin(min(b, math.pi) / 2)
    jolt = 2.0 * np.arcsin(np.clip(1.0 / np.sqrt(c2 / sa**2 + s2 / sb**2), 0.0, 1.0))
    out["jolt"] = float(np.degrees(np.abs(jolt - ours).max()))
    return out


def _write_engine_json(path, model, joints, summary):
    doc = {"format": EXPORT_FORMAT, "schema_version": EXPORT_SCHEMA_VERSION, "written_by": f"jointsom {__version__}",
           "convention": ENGINE_CONVENTION, "rig_format": model.rig_.format, "keep": summary["keep"],
           "takes": summary["takes"], "same_takes_as_fit": summary["same_takes_as_fit"], "joints": []}
    for e, nums in zip(joints, summary["joints"]):
        entry = {**nums, "offset": list(e.offset)}
        if e.limit == "swing-twist":
            entry.update(_swing_twist_entry(e))
        doc["joints"].append(entry)
    doc["summary"] = summary["summary"]
    text = json.dumps(doc, indent=1, allow_nan=False)
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text + "\n")


# -- USD (usda text, UsdPhysics) -------------------------------------------------------------


def usd_name(name: str) -> str:
    """A valid USD prim name for a joint name (every character outside
    ``[A-Za-z0-9_]`` becomes ``_``, a leading digit gets ``_`` before it);
    the joint's own name is kept in ``jointsom:joint``."""
    out = re.sub(r"[^A-Za-z0-9_]", "_", name) or "_"
    return "_" + out if out[0].isdigit() else out


def _usd_names(joints) -> list[str]:
    seen, out = set(), []
    for e in joints:
        base = n = usd_name(e.name)
        i = 1
        while n in seen:
            n = f"{base}_{i}"
            i += 1
        seen.add(n)
        out.append(n)
    return out


def _f(v) -> str:
    return repr(float(v))


def _quat_usd(q) -> str:
    x, y, z, w = (float(v) for v in q)
    return f"({_f(w)}, {_f(x)}, {_f(y)}, {_f(z)})"


def _usd_string(s: str) -> str:
    return json.dumps(s)


USD_DOC = ("jointsom joint limits, in the rig's right-handed frame (BVH: Y up). One body per rig joint (an Xform at "
           "its rest position; rest orientations are the identity, as in BVH) and one PhysicsJoint per joint with a "
           "parent: body0 the parent, body1 the joint, localPos0 the joint's offset in the parent, localRot0 / "
           "localRot1 the joint frame (the fitted centre times the basis whose +x is the twist axis) in the parent "
           "and in the joint, written (w, x, y, z) as USD's quatf. Limits in degrees: limit:rotX the twist range "
           "about the frame's +x; limit:rotY and limit:rotZ the swing ellipse's half-angles about +y and +z, "
           "symmetric about 0; translation locked (low > high). Lost in USD: UsdPhysics does not say how rotY and "
           "rotZ combine into one swing limit (PhysX's D6 has for it a swing cone with half-angles about y and z, "
           "an ellipse in tan(angle / 4)), nor that jointsom's ellipse is in the swing's rotation vector; the "
           "jointsom:* attributes keep the shape, its numbers in double precision (jointsom:frameParent and "
           "frameChild scalar-last, x, y, z, w), and its recall and volume. Lengths are the rig's, unscaled. Joints "
           "without a limit (root, skipped, excluded) have no rotation limits.")


def _write_usd(path, model, joints, summary):
    names = _usd_names(joints)
    index = {e.name: i for i, e in enumerate(joints)}
    heads = []
    for e in joints:
        off = np.asarray(e.offset)
        heads.append(off if e.parent is None else heads[index[e.parent]] + off)
    lines = ["#usda 1.0", "(", "    defaultPrim = \"Skeleton\"", "    upAxis = \"Y\"",
             f"    doc = {_usd_string(USD_DOC)}", ")", "", "def Xform \"Skeleton\" (",
             "    customData = {",
             f"        string jointsomFormat = {_usd_string(EXPORT_FORMAT)}",
             f"        int jointsomSchemaVersion = {EXPORT_SCHEMA_VERSION}",
             f"        string writtenBy = {_usd_string('jointsom ' + __version__)}",
             f"        double keep = {_f(summary['keep'])}",
             f"        string summary = {_usd_string(json.dumps(summary['summary']))}",
             "    }", ")", "{", "    def Xform \"Bodies\"", "    {"]
    for e, n, h in zip(joints, names, heads):
        lines += [f"        def Xform \"{n}\"", "        {",
                  f"            double3 xformOp:translate = ({_f(h[0])}, {_f(h[1])}, {_f(h[2])})",
                  "            uniform token[] xformOpOrder = [\"xformOp:translate\"]",
                  f"            custom string jointsom:joint = {_usd_string(e.name)}",
                  f"            custom string jointsom:status = {_usd_string(e.status)}",
                  f"            custom string jointsom:limit = {_usd_string(e.limit)}", "        }"]
    lines += ["    }", "", "    def Scope \"Joints\"", "    {"]
    for e, n in zip(joints, names):
        if e.parent is None:
            continue
        schemas = [f"PhysicsLimitAPI:{a}" for a in ("transX", "transY", "transZ")]
        if e.limit == "swing-twist":
            schemas += [f"PhysicsLimitAPI:{a}" for a in ("rotX", "rotY", "rotZ")]
        lines += [f"        def PhysicsJoint \"{n}\" (",
                  f"            prepend apiSchemas = [{', '.join(_usd_string(s) for s in schemas)}]", "        )",
                  "        {",
                  f"            rel physics:body0 = </Skeleton/Bodies/{names[index[e.parent]]}>",
                  f"            rel physics:body1 = </Skeleton/Bodies/{n}>",
                  f"            point3f physics:localPos0 = ({_f(e.offset[0])}, {_f(e.offset[1])}, {_f(e.offset[2])})",
                  "            point3f physics:localPos1 = (0, 0, 0)"]
        for a in ("transX", "transY", "transZ"):
            lines += [f"            float limit:{a}:physics:low = 1", f"            float limit:{a}:physics:high = -1"]
        lines += [f"            custom string jointsom:joint = {_usd_string(e.name)}",
                  f"            custom string jointsom:status = {_usd_string(e.status)}",
                  f"            custom string jointsom:limit = {_usd_string(e.limit)}"]
        if e.limit == "swing-twist":
            st = _swing_twist_entry(e)
            lines += [f"            quatf physics:localRot0 = {_quat_usd(st['frame_parent'])}",
                      f"            quatf physics:localRot1 = {_quat_usd(st['frame_child'])}",
                      f"            float limit:rotX:physics:low = {_f(st['twist_min_deg'])}",
                      f"            float limit:rotX:physics:high = {_f(st['twist_max_deg'])}",
                      f"            float limit:rotY:physics:low = {_f(-st['swing_y_deg'])}",
                      f"            float limit:rotY:physics:high = {_f(st['swing_y_deg'])}",
                      f"            float limit:rotZ:physics:low = {_f(-st['swing_z_deg'])}",
                      f"            float limit:rotZ:physics:high = {_f(st['swing_z_deg'])}",
                      "            custom string jointsom:swingShape = \"ellipse in the swing's rotation vector\"",
                      f"            custom double4 jointsom:frameParent = ({', '.join(_f(v) for v in st['frame_parent'])})",
                      f"            custom double4 jointsom:frameChild = ({', '.join(_f(v) for v in st['frame_child'])})",
                      f"            custom double jointsom:swingYDeg = {_f(st['swing_y_deg'])}",
                      f"            custom double jointsom:swingZDeg = {_f(st['swing_z_deg'])}",
                      f"            custom double jointsom:twistMinDeg = {_f(st['twist_min_deg'])}",
                      f"            custom double jointsom:twistMaxDeg = {_f(st['twist_max_deg'])}"]
            for key, val in (("recallTraining", e.recall["training"]), ("recallLearned", e.recall["learned"]),
                             ("volumeShape", e.volume["shape"]), ("volumeLearned", e.volume["learned"]),
                             ("volumeShapeNotLearned", e.volume["shape_not_learned"])):
                if val is not None:
                    lines.append(f"            custom double jointsom:{key} = {_f(val)}")
        lines.append("        }")
    lines += ["    }", "}", ""]
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines))


# -- Blender (a script) --------------------------------------------------------------------------

BLENDER_SCRIPT = '''"""Limit Rotation constraints learned by jointsom, for the armature Blender's
BVH importer (File > Import > Motion Capture (.bvh)) builds from the rig's
BVH file.

Run it in Blender with the armature active (Scripting workspace, or
``blender --python THIS_FILE``), or import it and call ``apply(armature)``.
Each limited bone gets one Limit Rotation constraint named {name!r}
(replaced when the script runs again): owner space Local, the Euler order
given per bone (the one in which the box is smallest), per-axis minimum and
maximum. Angles below are degrees in the bone's local space, right-handed:
the importer's bone frame (+y along the bone towards its tail, roll 0), in
which a pose bone's rotation is R^T M R for the joint's BVH rotation M (its
channels composed in file order, in the BVH file's axes) and the bone's
rest rotation R (the importer's axis conversion turns the whole armature
and leaves these local rotations as they are). An order such as "YZX" is
Blender's (Y applied first). Each bone's rest rotation relative to its
parent is checked against the one the limits were fitted in (an armature
whose bones were re-rolled or rebuilt would turn the limits onto other
axes); ``check_rest=False`` skips the check.

recall_training: share of the training frames the box keeps;
recall_learned: share of the rotations jointsom's learned model accepts that
the box keeps; volume_box / volume_learned: share of all rotations each
accepts; volume_box_not_learned: share of all rotations the box accepts and
the learned model does not. Written by {written_by} (keep {keep}).
"""

import math

CONSTRAINT_NAME = {name!r}

#: bone: Euler order, per-axis (min, max) in degrees or None (not limited),
#: the rest rotation relative to the parent bone (rows of a 3x3, None for a
#: root) and the export's numbers.
LIMITS = {limits}

#: Bones jointsom leaves free, and why (root, skipped, excluded).
FREE = {free}

SUMMARY = {summary}


def _rest_in_parent(bone):
    m, p = bone.matrix_local, bone.parent.matrix_local
    return [[sum(p[k][i] * m[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _find_armature(bpy):
    ob = bpy.context.active_object
    if ob is not None and ob.type == "ARMATURE":
        return ob
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(arms) == 1:
        return arms[0]
    raise RuntimeError(f"Expected one armature (make it active), found {{len(arms)}} in the scene.")


def apply(armature=None, *, check_rest=True, tol=1e-3):
    """Add the constraints to ``armature`` (default: the active armature, or
    the scene's only one); returns how many were added."""
    import bpy

    arm = _find_armature(bpy) if armature is None else armature
    bones = arm.data.bones
    missing = [n for n in LIMITS if n not in bones]
    if missing:
        raise RuntimeError(f"{{arm.name}} has no bones {{', '.join(missing[:8])}}: not the armature of the rig "
                           "these limits were fitted on.")
    if check_rest:
        off = []
        for n, lim in LIMITS.items():
            b = bones[n]
            if lim["rest_in_parent"] is None or b.parent is None:
                continue
            got = _rest_in_parent(b)
            if max(abs(got[i][j] - lim["rest_in_parent"][i][j]) for i in range(3) for j in range(3)) > tol:
                off.append(n)
        if off:
            raise RuntimeError(f"bones {{', '.join(off[:8])}} of {{arm.name}} do not rest as Blender's BVH importer "
                               "builds them, so the limits would act on other axes; import the rig's BVH file "
                               "afresh, or pass check_rest=False.")
    added = 0
    for n, lim in LIMITS.items():
        pb = arm.pose.bones[n]
        for c in [c for c in pb.constraints if c.name == CONSTRAINT_NAME]:
            pb.constraints.remove(c)
        c = pb.constraints.new("LIMIT_ROTATION")
        c.name = CONSTRAINT_NAME
        c.owner_space = "LOCAL"
        c.euler_order = lim["euler_order"]
        if hasattr(c, "use_legacy_behavior"):
            c.use_legacy_behavior = False
        for axis in "xyz":
            rng = lim[axis]
            setattr(c, f"use_limit_{{axis}}", rng is not None)
            if rng is not None:
                setattr(c, f"min_{{axis}}", math.radians(rng[0]))
                setattr(c, f"max_{{axis}}", math.radians(rng[1]))
        added += 1
    return added


if __name__ == "__main__":
    print(f"jointsom: added {{apply()}} Limit Rotation constraints")
'''


def _py(obj, indent=1) -> str:
    """A Python literal of ``obj``: dicts laid out one key a line, anything
    else by ``repr`` (floats print their shortest exact form, so every
    number reads back as written)."""
    if not isinstance(obj, dict) or not obj:
        return repr(obj)
    pad = "    " * indent
    items = [f"{pad}{k!r}: {_py(v, indent + 1)}," for k, v in obj.items()]
    return "{\n" + "\n".join(items) + "\n" + "    " * (indent - 1) + "}"


def _write_blender(path, model, joints, summary):
    index = {e.name: e for e in joints}
    limits, free = {}, {}
    for e in joints:
        if e.limit == "free":
            free[e.name] = e.status
            continue
        ch = _blender_channels(e)
        rest = None
        if e.parent is not None:
            rel = index[e.parent].rest.T @ e.rest
            rest = tuple(tuple(float(v) for v in row) for row in rel)
        limits[e.name] = {"euler_order": e.blender_order,
                          **{a: ((ch[a][0], ch[a][1]) if ch[a][2] else None) for a in "xyz"},
                          "rest_in_parent": rest, "status": e.status,
                          "recall_training": e.recall["training"], "recall_learned": e.recall["learned"],
                          "volume_box": e.volume["shape"], "volume_learned": e.volume["learned"],
                          "volume_box_not_learned": e.volume["shape_not_learned"]}
    text = BLENDER_SCRIPT.format(name="jointsom limit", written_by=f"jointsom {__version__}", keep=summary["keep"],
                                 limits=_py(limits), free=_py(free), summary=_py(summary["summary"]))
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)
