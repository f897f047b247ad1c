"""Whole-rig limits on takes they never saw: false flags, detection of
impossible poses and their correction, against the limits engines and DCC
tools use (``jointsom evaluate-skeleton``).

Protocol, per rig of the shared data (``mocap/iclone-cmu``: 5 takes of a
Character Creator rig; ``mocap/cmu/01_01.bvh``: one take; DeepMimic
``humanoid3d_*.txt``: 12 clips of one rig; ``mocap/bvh-python``: two files
of two rigs, one take each):

- **Held-out parts.** Each take is held out in turn; a rig with one take is
  cut into 5 contiguous blocks, each held out in turn. A
  :class:`~jointsom.skeleton.SkeletonConstraint` is fitted on the other
  parts (:func:`fit_rig`: recall 0.99, margins calibrated by holding out
  whole training parts, min_spacing 0.5 degrees, static_tol 1 degree).
- **False flags.** Per joint with a limit (status ``learned`` or
  ``static``), the share of the held-out part's frames it flags, pooled
  over the held-out parts; the median over a rig's joints.
- **Detection.** On the upper arms, forearms, thighs and calves
  (:data:`JOINT_ROLES` finds them by name) the joint's rotation on random
  held-out frames is replaced by (a) ``random``: uniform random rotations
  whose smallest angle to the joint's training rotations lies in 45-90
  degrees (:func:`sample_far_rotations`); (b) ``hyperextension`` (forearms
  and calves: elbows and knees): the least-flexed training rotation turned
  30 degrees further in extension about the flexion axis
  (:func:`hyperextended`; sign conventions there), and ``head turn`` (the
  head, DeepMimic's neck): a training rotation turned 120 degrees about the
  joint's vertical axis (:func:`turned`). The share flagged, and after
  ``correct`` (what ``jointsom clean`` does to an invalid frame) the angle
  from the corrected rotation to the original recorded one, against the
  injected angle (the injected rotation's angle from the original).
- **Baselines.** The same for a swing cone plus twist range centred on the
  data's mean rotation (:class:`~jointsom.limits.SwingTwistLimit`,
  ``shape="cone"``) and Blender's per-channel Euler box
  (:class:`~jointsom.limits.EulerBoxLimit` in the joint's channel order),
  each calibrated to the same held-out recall on the same training parts.
- **Curves.** Detection against false flags as one threshold in degrees is
  swept for every joint: the learned limits' ``hull_distance`` (degrees; a
  hinge joint's degrees outside its range), the baselines'
  ``margin_needed`` (the margin in degrees at which a rotation becomes
  valid: at least ``outside_deg`` at margin 0, and exactly the sweep of
  their margin).
- **Recall sweep.** Every limit recalibrated at other recalls, so that a
  missed target is reported with the recall that meets it; and **one
  margin** in degrees for every joint instead of each one's calibrated
  margin (:data:`MARGIN_SWEEP_DEG`), with the correction at that margin.

Quaternions are scalar-last ``(x, y, z, w)`` throughout; every rotation is
a joint's local rotation relative to its parent, as
:meth:`SkeletonConstraint.rotations` gives it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from ..errors import DataFileError
from ..io import atomic_write
from ..learned import LearnedConstraint
from ..skeleton import MAX_MARGIN, SkeletonConstraint, _cap_margin, fold_labels, read_take

__all__ = [
    "evaluate_skeleton", "fit_rig", "sample_far_rotations", "smallest_angle_deg", "flexion_axis", "hyperextended",
    "turned", "find_roles", "write_skeleton_report", "skeleton_markdown", "format_skeleton_summary", "JOINT_ROLES",
    "DATASETS", "TARGETS", "METHODS",
]

#: The protocol's fit (:func:`fit_rig`): recall, at most this many
#: held-out parts in each joint's calibration, min_spacing and static_tol
#: (degrees).
RECALL = 0.99
FOLDS = 5
MIN_SPACING = 0.5
STATIC_TOL = 1.0
#: Contiguous blocks a rig with one take is held out in.
BLOCKS = 5
#: Degrees: the band of smallest angles to the training rotations of the
#: ``random`` injections, the hyperextension and the head turn.
FAR_BAND_DEG = (45.0, 90.0)
HYPEREXTENSION_DEG = 30.0
HEAD_TURN_DEG = 120.0
#: The targets, at the default margin (recall 0.99).
TARGETS = {"false_flag_max": 0.02, "detected_min": 0.99, "correction_ratio_max": 0.5}
RECALL_SWEEP = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 1.0)
#: One margin in degrees for every joint (a learned joint's hull-distance
#: threshold, a hinge's or baseline's margin), instead of each joint's
#: calibrated one: where a target missed at the calibrated margins holds.
MARGIN_SWEEP_DEG = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 45.0)
QUICK_RECALL_SWEEP = (0.95, 0.99)
#: Injected frames per joint, injection kind and held-out part.
N_INJECT = 200
QUICK_N_INJECT = 30
#: Held-out parts per rig in a quick run (the first ones; all in a full run).
QUICK_HELD_OUT = 2
#: Thresholds (degrees) of the curves.
THRESHOLDS_DEG = np.concatenate([[0.0], np.geomspace(0.05, 180.0, 72)])
METHODS = ("learned", "swing-twist cone", "Euler box")
INJECTIONS = ("random", "hyperextension", "head turn")

#: (label, folder under the data folder, file pattern, one rig per file,
#: in a quick run). DeepMimic's ``humanoid3d_character.txt`` is the
#: character, not a clip, and is left out.
DATASETS = (
    ("Character Creator (iclone-cmu)", "mocap/iclone-cmu", "*.bvh", False, True),
    ("CMU 01_01", "mocap/cmu", "01_01.bvh", False, False),
    ("DeepMimic humanoid3d", "mocap/deepmimic", "humanoid3d_*.txt", False, True),
    ("bvh-python", "mocap/bvh-python", "*.bvh", True, False),
)

#: The joints detection is measured on, per rig (the table with the most
#: of its names in the rig; see :func:`find_roles`): role -> joints.
#: Forearms and calves bend like hinges (elbows and knees: the
#: hyperextension injection); the head gets the head turn about
#: ``head_axis``, the head frame's vertical in every one of these rigs
#: (BVH rigs are Y-up; the Character Creator rig's bone frames run along
#: +y, up the neck into the head; DeepMimic is Y-up and its neck joint
#: carries the head).
JOINT_ROLES = (
    {"rig": "Character Creator", "head_axis": (0.0, 1.0, 0.0), "roles": {
        "upper arm": ("CC_Base_L_Upperarm", "CC_Base_R_Upperarm"),
        "forearm": ("CC_Base_L_Forearm", "CC_Base_R_Forearm"),
        "thigh": ("CC_Base_L_Thigh", "CC_Base_R_Thigh"),
        "calf": ("CC_Base_L_Calf", "CC_Base_R_Calf"),
        "head": ("CC_Base_Head",)}},
    {"rig": "CMU", "head_axis": (0.0, 1.0, 0.0), "roles": {
        "upper arm": ("LeftArm", "RightArm"), "forearm": ("LeftForeArm", "RightForeArm"),
        "thigh": ("LeftUpLeg", "RightUpLeg"), "calf": ("LeftLeg", "RightLeg"), "head": ("Head",)}},
    {"rig": "Mixamo", "head_axis": (0.0, 1.0, 0.0), "roles": {
        "upper arm": ("mixamorig:LeftArm", "mixamorig:RightArm"),
        "forearm": ("mixamorig:LeftForeArm", "mixamorig:RightForeArm"),
        "thigh": ("mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"),
        "calf": ("mixamorig:LeftLeg", "mixamorig:RightLeg"), "head": ("mixamorig:Head",)}},
    {"rig": "MocapBank", "head_axis": (0.0, 1.0, 0.0), "roles": {
        "upper arm": ("LeftShoulder", "RightShoulder"), "forearm": ("LeftElbow", "RightElbow"),
        "thigh": ("LeftHip", "RightHip"), "calf": ("LeftKnee", "RightKnee"), "head": ("Head",)}},
    {"rig": "DeepMimic humanoid3d", "head_axis": (0.0, 1.0, 0.0), "roles": {
        "upper arm": ("left_shoulder", "right_shoulder"), "forearm": ("left_elbow", "right_elbow"),
        "thigh": ("left_hip", "right_hip"), "calf": ("left_knee", "right_knee"), "head": ("neck",)}},
)
HINGE_ROLES = ("forearm", "calf")


# -- the fit ------------------------------------------------------------------------------


def fit_rig(takes, *, seed=0, recall=RECALL):
    """The protocol's limits for ``takes`` (training parts of one rig): a
    :class:`~jointsom.skeleton.SkeletonConstraint` with recall 0.99,
    margins calibrated by holding out whole takes (at most 5 parts),
    ``min_spacing`` 0.5 degrees and ``static_tol`` 1 degree."""
    return SkeletonConstraint(recall=recall, folds=FOLDS, min_spacing=MIN_SPACING, static_tol=STATIC_TOL,
                              random_state=seed, progress=False).fit(takes)


class _Part:
    """Frames ``[start, stop)`` of a take, offered as a take of its own
    (a one-take rig's contiguous blocks; a whole take when it spans every
    frame). Everything but the frames is the take's."""

    def __init__(self, take, start=0, stop=None, path=None):
        self._take = take
        n = _n_frames(take)
        self.start, self.stop = start, n if stop is None else stop
        self.path = str(take.path) if path is None else path

    @property
    def n_frames(self) -> int:
        return self.stop - self.start

    def local_quaternions(self, name):
        q = self._take.local_quaternions(name)
        return q if (self.start, self.stop) == (0, len(q)) else q[self.start:self.stop]

    def __getattr__(self, attr):
        if attr == "_take":  # not yet set (unpickling, copying)
            raise AttributeError(attr)
        return getattr(self._take, attr)


def _n_frames(take) -> int:
    n = getattr(take, "n_frames", None)
    return int(n) if n is not None else len(take.frames)


def _parts(takes):
    """The held-out parts of a rig and how they were made."""
    if len(takes) > 1:
        return [_Part(t) for t in takes], f"one of {len(takes)} takes held out at a time"
    t = takes[0]
    n = _n_frames(t)
    if n < 2 * BLOCKS:
        raise DataFileError(f"{t.path}: {n} frames are too few to cut into {BLOCKS} blocks of at least 2 frames.")
    edges = np.arange(BLOCKS + 1) * n // BLOCKS
    parts = [_Part(t, int(a), int(b), f"{t.path} (frames {a} to {b - 1})") for a, b in zip(edges[:-1], edges[1:])]
    return parts, f"one of {BLOCKS} contiguous blocks of one take held out at a time"


def find_roles(joint_names):
    """``(rig label, head axis, {joint: role})`` from the :data:`JOINT_ROLES`
    table with the most of its joints in the rig (a rig may lack some,
    such as a head), or ``(None, None, {})`` when none has any."""
    names = set(joint_names)
    best, hits = None, 0
    for table in JOINT_ROLES:
        n = sum(j in names for js in table["roles"].values() for j in js)
        if n > hits:
            best, hits = table, n
    if best is None:
        return None, None, {}
    roles = {j: r for r, js in best["roles"].items() for j in js if j in names}
    return best["rig"], np.asarray(best["head_axis"], dtype=float), roles


# -- injections ----------------------------------------------------------------------------


def _unit(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.ascontiguousarray(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _angle_deg(a, b) -> np.ndarray:
    """Rotation angle between rows of ``a`` and ``b`` (degrees; q = -q)."""
    return np.degrees(_core.quat_angle_between(np.ascontiguousarray(a), np.ascontiguousarray(b)))


def smallest_angle_deg(q, train, *, chunk=2048) -> np.ndarray:
    """Each rotation's smallest rotation angle (degrees) to any row of
    ``train``: ``2 arccos max |q . t|``, over chunks of ``train`` so that
    memory stays at ``len(q) * chunk`` numbers."""
    q, train = _unit(np.atleast_2d(q)), _unit(np.atleast_2d(train))
    best = np.zeros(len(q))
    for s in range(0, len(train), chunk):
        np.maximum(best, np.abs(q @ train[s:s + chunk].T).max(axis=1), out=best)
    return np.degrees(2.0 * np.arccos(np.clip(best, 0.0, 1.0)))


def sample_far_rotations(train, n, rng, *, band_deg=FAR_BAND_DEG, batch=2048, max_draws=400_000):
    """Up to ``n`` uniform random rotations whose smallest angle to every
    training rotation lies in ``band_deg`` (degrees, both ends included), by
    rejection: normalised 4-D Gaussians (uniform on the rotations) are
    drawn in batches and kept when :func:`smallest_angle_deg` falls in the
    band, until ``n`` are kept or ``max_draws`` were drawn.

    Returns
    -------
    q : ndarray, shape (k, 4), k <= n
        Scalar-last; ``k < n`` (even 0) when the band holds so little of
        the rotations that ``max_draws`` ran out.
    drawn : int
        Candidates drawn.
    """
    lo, hi = band_deg
    kept, got, drawn = [], 0, 0
    while got < n and drawn < max_draws:
        m = min(batch, max_draws - drawn)
        c = rng.standard_normal((m, 4))
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        drawn += m
        a = smallest_angle_deg(c, train)
        ok = (a >= lo) & (a <= hi)
        kept.append(c[ok])
        got += int(ok.sum())
    q = np.concatenate(kept)[:n] if kept else np.empty((0, 4))
    return np.ascontiguousarray(q), drawn


def _about(axis, deg) -> np.ndarray:
    """Rotations by ``deg`` (array) degrees about the unit ``axis``."""
    half = np.radians(np.asarray(deg, dtype=float)) / 2
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.ascontiguousarray(np.column_stack([np.outer(np.sin(half), a), np.cos(half)]))


def turned(q, axis, deg) -> np.ndarray:
    """``q * R(axis, deg)``: each rotation turned ``deg`` degrees (scalar or
    per row) about ``axis`` in the joint's own frame (applied before ``q``,
    so the twist about ``axis`` grows by exactly ``deg``). Scalar-last."""
    q = _unit(np.atleast_2d(q))
    deg = np.broadcast_to(np.asarray(deg, dtype=float), (len(q),))
    return _core.quat_multiply(q, _about(axis, deg))


def flexion_axis(train):
    """The principal flexion axis of a hinge-like joint and each training
    rotation's flexion angle about it.

    The axis is the first principal axis of the rotations' rotation
    vectors (scipy's, angle in [0, 180] degrees; centred before the SVD).
    Sign convention: it is oriented so that the mean flexion angle is
    positive, i.e. flexion bends away from the rig's zero pose (straight
    limbs, in these rigs) and extension is the negative direction. The
    flexion angle of a rotation is its signed twist about the axis
    (swing-twist split, degrees in (-180, 180]).

    Returns
    -------
    axis : ndarray, shape (3,)
    flexion_deg : ndarray, shape (n,)
    """
    q = _unit(train)
    rv = Rotation.from_quat(q).as_rotvec()
    _, _, vt = np.linalg.svd(rv - rv.mean(axis=0), full_matrices=False)
    axis = vt[0] / np.linalg.norm(vt[0])
    flex = np.degrees(_core.quat_twist_angle(q, tuple(axis)))
    if flex.mean() < 0:
        axis, flex = -axis, -flex
    return axis, flex


def hyperextended(train, beyond_deg=HYPEREXTENSION_DEG):
    """The least-flexed training rotation turned ``beyond_deg`` further in
    extension about the flexion axis (:func:`flexion_axis`): a knee or
    elbow bent the wrong way.

    Returns
    -------
    q : ndarray, shape (4,)
        ``least * R(axis, -beyond_deg)`` (scalar-last): its flexion angle is
        the least flexed one's minus ``beyond_deg``, its swing off the axis
        unchanged.
    info : dict
        ``axis``, ``least_flexed_deg`` and ``injected_flexion_deg``.
    """
    axis, flex = flexion_axis(train)
    k = int(np.argmin(flex))
    q = turned(_unit(train)[k], axis, -beyond_deg)[0]
    return q, {"axis": [float(v) for v in axis], "least_flexed_deg": float(flex[k]),
               "injected_flexion_deg": float(flex[k] - beyond_deg)}


def _injections(train, test, role, head_axis, rng, n):
    """The injected frames of one joint in one held-out part: a list of
    ``{"kind", "frames", "original", "injected", "note"}``."""
    out = []
    n = min(n, len(test))
    if n == 0:
        return out
    far, drawn = sample_far_rotations(train, n, rng)
    note = None
    if len(far) < n:
        band = f"{FAR_BAND_DEG[0]:g}-{FAR_BAND_DEG[1]:g} degrees from every training rotation"
        note = (f"only {len(far)} of the {n} random injections wanted lie {band} ({drawn} uniform random rotations "
                "drawn)" if len(far) else f"no rotation lies {band} ({drawn} uniform random rotations drawn)")
    frames = rng.choice(len(test), size=len(far), replace=False)
    out.append({"kind": "random", "frames": frames, "original": test[frames], "injected": far, "note": note})
    if role in HINGE_ROLES:
        q, info = hyperextended(train)
        frames = rng.choice(len(test), size=n, replace=False)
        out.append({"kind": "hyperextension", "frames": frames, "original": test[frames],
                    "injected": np.repeat(q[None], n, axis=0), "note": None, "info": info})
    elif role == "head":
        frames = rng.choice(len(test), size=n, replace=False)
        base = _unit(train)[rng.integers(len(train), size=n)]
        # Either way round, at random: a head turned too far left or right.
        sign = rng.choice([-1.0, 1.0], size=n)
        out.append({"kind": "head turn", "frames": frames, "original": test[frames],
                    "injected": turned(base, head_axis, sign * HEAD_TURN_DEG), "note": None,
                    "info": {"axis": [float(v) for v in head_axis], "turn_deg": HEAD_TURN_DEG}})
    return out


# -- the limits compared ---------------------------------------------------------------------


class _Learned:
    """A skeleton joint's own limit (LearnedConstraint, or HingeConstraint
    for a hinge joint)."""

    def __init__(self, limit, train):
        self.limit = limit
        self.train = train  # () -> the joint's training rotations

    def is_valid(self, q):
        return np.asarray(self.limit.is_valid(q))

    def correct(self, q):
        return np.asarray(self.limit.correct(q))

    def score(self, q):
        """Degrees from the limit's region before any margin: a learned
        joint's ``hull_distance`` (a static one's: the angle to the nearest
        recorded rotation), a hinge's degrees outside its range."""
        if isinstance(self.limit, LearnedConstraint):
            return np.asarray(self.limit.hull_distance(q, degrees=True))
        return _outside_at_zero_margin(self.limit, q)

    def correct_at(self, q, margin_deg):
        """``correct`` with the margin set to ``margin_deg`` degrees (a
        learned joint's: ``margin_deg / h_``; a static joint keeps its
        ``static_tol``)."""
        limit = self.limit
        if isinstance(limit, LearnedConstraint):
            if limit.status_ == "static":
                return self.correct(q)
            margin = margin_deg / np.degrees(limit.h_)
        else:
            margin = margin_deg
        return _correct_with_margin(limit, q, margin)

    def recalibrate(self, recall, groups):
        """Calibrate again at ``recall`` on the parts the skeleton's fit
        held out (its groups, or the contiguous blocks it fell back to)."""
        cal = getattr(self.limit, "calibration_", None)
        if not cal or cal.get("split") == "static joint":
            return  # a static joint: valid within static_tol, nothing to calibrate
        limit = self.limit
        if getattr(limit, "angles_", True) is None:
            # A hinge rebuilt from the skeleton's document keeps its range,
            # not its angles: refit the same range on the same rotations.
            limit = type(limit)(**{**limit.get_params(), "margin": 0.0}).fit(self.train())
        if cal.get("split") == "groups":
            limit.calibrate(recall, groups=groups)
        else:
            limit.calibrate(recall, folds=int(cal["parts"]))
        # The skeleton's cap on margins (SkeletonConstraint.max_margin) applies to every recall.
        _cap_margin(limit, MAX_MARGIN)
        self.limit.margin = limit.margin


class _Baseline:
    """A conventional limit fitted to the same training rotations."""

    def __init__(self, limit):
        self.limit = limit

    def is_valid(self, q):
        return np.asarray(self.limit.is_valid(q))

    def correct(self, q):
        return np.asarray(self.limit.correct(q))

    def score(self, q):
        return _outside_at_zero_margin(self.limit, q)

    def correct_at(self, q, margin_deg):
        return _correct_with_margin(self.limit, q, margin_deg)

    def recalibrate(self, recall, groups):
        self.limit.calibrate(recall, groups=groups)


def _correct_with_margin(limit, q, margin):
    """``limit.correct(q)`` at ``margin`` (the limit's own units), the
    margin restored after."""
    saved = limit.margin
    limit.margin = margin
    try:
        return np.asarray(limit.correct(q))
    finally:
        limit.margin = saved


def _outside_at_zero_margin(limit, q):
    """The margin (degrees) each rotation needs to be valid: the limit's
    ``margin_needed`` where it has one (valid at margin ``t`` exactly when
    it is at most ``t``), else its degrees outside with the margin set to 0."""
    if hasattr(limit, "margin_needed"):
        return np.asarray(limit.margin_needed(q), dtype=float)
    saved = limit.margin
    limit.margin = 0.0
    try:
        if hasattr(limit, "outside_deg"):
            return np.asarray(limit.outside_deg(q), dtype=float)
        return np.maximum(np.asarray(limit.signed_distance(q, degrees=True), dtype=float), 0.0)
    finally:
        limit.margin = saved


def _rotation_order(take, name) -> str:
    """The joint's rotation channels in file order ("ZYX"); "ZYX" for a
    DeepMimic joint, whose rotations are stored as quaternions (the BVH
    rigs' order)."""
    joint = next(j for j in take.joints if j.name == name)
    order = "".join(c[0] for c in joint.channels if c.endswith("rotation") and c[0] in "XYZ")
    return order if len(order) == 3 else "ZYX"


def _baseline_axis(model, name):
    """The swing-twist baseline's axis: the one the joint's own limit uses
    (a ball joint's rest axis, the bone's direction; a hinge's axis), else
    +x (a leaf joint without a bone)."""
    axis = getattr(model.limits_[name], "axis_", None)
    return (1.0, 0.0, 0.0) if axis is None else tuple(float(v) for v in np.asarray(axis))


def _fit_baselines(q, model, train, name, groups, recall):
    """The swing-twist cone and the Euler box of one joint, fitted to its
    training rotations ``q`` and calibrated on the training parts; ``{}``
    when :mod:`jointsom.limits` is missing."""
    try:
        from ..limits import EulerBoxLimit, SwingTwistLimit
    except ImportError:
        return {}
    cone = SwingTwistLimit(axis=_baseline_axis(model, name), shape="cone").fit(q)
    box = EulerBoxLimit(order=_rotation_order(train[0], name)).fit(q)
    return {"swing-twist cone": _Baseline(cone.calibrate(recall, groups=groups)),
            "Euler box": _Baseline(box.calibrate(recall, groups=groups))}


# -- one rig ---------------------------------------------------------------------------------


def _say(progress, msg):
    if callable(progress):
        progress(msg)
    elif progress:
        print(msg, file=sys.stderr, flush=True)


def _new_acc():
    return {m: {"ff": {}, "inj": {}} for m in METHODS}


def _add_injection(acc_m, name, rec, flagged, fixed):
    d = acc_m["inj"].setdefault((name, rec["kind"]), {"flagged": [], "corrected": [], "injected": []})
    d["flagged"].append(np.asarray(flagged, dtype=bool))
    d["corrected"].append(_angle_deg(fixed, rec["original"]))
    d["injected"].append(rec["angle"])


def _evaluate_rig(label, takes, *, quick, seed, n_inject, recalls, progress):
    parts, split = _parts(takes)
    rig, head_axis, roles = find_roles(parts[0].joint_names)
    held = range(min(QUICK_HELD_OUT, len(parts))) if quick else range(len(parts))
    # by_recall[r][method] and by_margin[t][method]: "ff" per joint [flagged,
    # frames]; "inj" per (joint, kind) lists of arrays, over the held-out parts.
    by_recall = {r: _new_acc() for r in recalls}
    by_margin = {t: _new_acc() for t in MARGIN_SWEEP_DEG}
    scores = {m: {"held": {}, "inj": []} for m in METHODS}
    status_counts, notes, injected_info, moving = [], [], {}, set()
    for i in held:
        train = [p for k, p in enumerate(parts) if k != i]
        test = parts[i]
        _say(progress, f"{label}: fitting on {len(train)} parts, holding out part {i + 1} of {len(parts)}")
        model = fit_rig(train, seed=seed + i)
        groups = fold_labels(train, FOLDS)
        counts = {}
        for n in model.joint_names_:
            counts[model.status_[n]] = counts.get(model.status_[n], 0) + 1
        status_counts.append(counts)
        moving |= {n for n in model.joint_names_ if model.status_[n] == "learned"}
        limited = [n for n in model.joint_names_ if model.limits_[n] is not None]
        def rotations(name, train=train, model=model):
            return np.concatenate([model.rotations(t, name) for t in train])

        methods = {name: {"learned": _Learned(model.limits_[name], lambda name=name: rotations(name)),
                          **_fit_baselines(rotations(name), model, train, name, groups, RECALL)}
                   for name in limited}
        rng = np.random.default_rng([seed, i])
        held_q = {name: model.rotations(test, name) for name in limited}
        inj = {}
        for name in limited:
            if name not in roles:
                continue
            recs = _injections(rotations(name), held_q[name], roles[name], head_axis, rng, n_inject)
            for rec in recs:
                if rec["note"]:
                    notes.append(f"{label}, {name}, held-out part {i + 1}: {rec['note']}")
            inj[name] = [rec for rec in recs if len(rec["injected"])]
            for rec in inj[name]:
                rec["angle"] = _angle_deg(rec["injected"], rec["original"])
                if "info" in rec:
                    injected_info.setdefault(name, []).append({"part": i, "kind": rec["kind"], **rec["info"]})
        # Scores do not depend on the margin: once, for the curves and the
        # margin sweep (valid at margin t where the score is at most t).
        for name in limited:
            for m, lim in methods[name].items():
                s_held = lim.score(held_q[name])
                scores[m]["held"].setdefault(name, []).append(s_held)
                for t, acc in by_margin.items():
                    ff = acc[m]["ff"].setdefault(name, [0, 0])
                    ff[0] += int((s_held > t).sum())
                    ff[1] += len(s_held)
                for rec in inj.get(name, []):
                    s_inj = lim.score(rec["injected"])
                    scores[m]["inj"].append(s_inj)
                    for t, acc in by_margin.items():
                        _add_injection(acc[m], name, rec, s_inj > t, lim.correct_at(rec["injected"], t))
        # The default recall first: the skeleton's own margins.
        for recall in sorted(recalls, key=lambda r: r != RECALL):
            if recall != RECALL:
                for name in limited:
                    for lim in methods[name].values():
                        lim.recalibrate(recall, groups)
            for name in limited:
                for m, lim in methods[name].items():
                    ff = by_recall[recall][m]["ff"].setdefault(name, [0, 0])
                    ff[0] += int((~lim.is_valid(held_q[name])).sum())
                    ff[1] += len(held_q[name])
                    for rec in inj.get(name, []):
                        _add_injection(by_recall[recall][m], name, rec, ~lim.is_valid(rec["injected"]),
                                       lim.correct(rec["injected"]))
    result = {
        "name": label, "rig": rig, "files": [Path(str(t.path)).name for t in takes],
        "frames": int(sum(p.n_frames for p in parts)), "split": split, "parts": len(parts),
        "held_out_parts": len(held), "status_counts": status_counts[0], "status_counts_per_fit": status_counts,
        "roles": dict(roles), "methods": [m for m in METHODS if by_recall[RECALL][m]["ff"]],
        "injected": injected_info, "notes": notes,
    }
    result["by_recall"] = {f"{r:g}": _summaries(by_recall[r], roles, moving) for r in recalls}
    result["default"] = result["by_recall"][f"{RECALL:g}"]
    result["by_margin_deg"] = {f"{t:g}": _summaries(by_margin[t], roles, moving, per_joint=False)
                               for t in MARGIN_SWEEP_DEG}
    result["curves"] = {m: _curve(scores[m], moving) for m in METHODS if scores[m]["held"]}
    result["_pooled"] = {"by_recall": by_recall, "by_margin": by_margin, "scores": scores, "moving": moving}
    return result


def _summaries(acc_r, roles, moving, per_joint=True):
    """Per method: the summary numbers, and (``per_joint``) the false-flag
    share of each joint and the detection per joint and kind."""
    out = {}
    for m, a in acc_r.items():
        if not a["ff"]:
            continue
        shares = {n: f / t if t else 0.0 for n, (f, t) in a["ff"].items()}
        out[m] = _headline(shares, a["inj"].values(), moving)
        if per_joint:
            det = {}
            for (name, kind), d in a["inj"].items():
                fl = np.concatenate(d["flagged"])
                c, i = np.concatenate(d["corrected"]), np.concatenate(d["injected"])
                det.setdefault(name, {"role": roles.get(name)})[kind] = {
                    "frames": int(len(fl)), "flagged": float(fl.mean()) if len(fl) else None,
                    "median_injected_deg": _median(i), "median_corrected_deg": _median(c)}
            out[m] = {"false_flags": shares, "detection": det, **out[m]}
    return out


def _median(x):
    return float(np.median(x)) if len(x) else None


def _headline(per_joint, injections, moving):
    """The target numbers from per-joint false-flag shares and injection
    records (lists of arrays); ``moving``: the joints learned (not static)
    in some fit, whose median is given too (static joints, often half a
    rig, are rarely flagged and pull the median over all joints to 0)."""
    inj = list(injections)
    fl = np.concatenate([np.concatenate(d["flagged"]) for d in inj]) if inj else np.zeros(0, bool)
    c = np.concatenate([np.concatenate(d["corrected"]) for d in inj]) if inj else np.zeros(0)
    i = np.concatenate([np.concatenate(d["injected"]) for d in inj]) if inj else np.zeros(0)
    mi, mc = _median(i), _median(c)
    return {
        "median_false_flag": float(np.median(list(per_joint.values()))) if per_joint else None,
        "joints": len(per_joint),
        "median_false_flag_learned_joints": _median([v for n, v in per_joint.items() if n in moving]),
        "learned_joints": sum(n in moving for n in per_joint),
        "injected_frames": int(len(fl)),
        "detected": float(fl.mean()) if len(fl) else None,
        "median_injected_deg": mi,
        "median_corrected_deg": mc,
        "correction_ratio": mc / mi if mi else None,
        "median_frame_ratio": _median(c / np.maximum(i, 1e-12)) if len(i) else None,
    }


def _curve(s, moving):
    """Against one degree threshold for every joint: the median false-flag
    share over all joints and over the learned ones (``moving``), and the
    share of injected frames flagged."""
    t = THRESHOLDS_DEG
    shares = {n: (np.concatenate(v)[:, None] > t).mean(axis=0) for n, v in s["held"].items()}
    learned = [v for n, v in shares.items() if n in moving]
    inj = np.concatenate(s["inj"]) if s["inj"] else np.zeros(0)

    def listed(x):
        return None if x is None else [float(v) for v in x]

    return {"threshold_deg": listed(t),
            "median_false_flag": listed(np.median(list(shares.values()), axis=0) if shares else None),
            "median_false_flag_learned_joints": listed(np.median(learned, axis=0) if learned else None),
            "detected": listed((inj[:, None] > t).mean(axis=0) if len(inj) else None)}


# -- all rigs ------------------------------------------------------------------------------


def _rig_sets(data, quick):
    """``(label, [paths])`` per rig found, and notes on what is missing."""
    sets, notes = [], []
    for label, folder, pattern, per_file, in_quick in DATASETS:
        if quick and not in_quick:
            continue
        found = sorted(p for p in (data / folder).glob(pattern) if p.name != "humanoid3d_character.txt")
        if not found:
            notes.append(f"{label}: skipped, no {folder}/{pattern} under {data}")
            continue
        if per_file:
            sets += [(f"{label} {p.stem}", [p]) for p in found]
        else:
            sets.append((label, found))
    if not sets:
        expected = ", ".join(f"{folder}/{pattern}" for _, folder, pattern, _, q in DATASETS if q or not quick)
        raise DataFileError(f"{data}: no motion files found (looked for {expected}); pass --data pointing at the "
                            "shared data folder (the one holding mocap/).")
    return sets, notes


def evaluate_skeleton(data_dir, out_dir=None, *, quick=False, seed=0, progress=False) -> dict:
    """Run the held-out evaluation of whole-rig limits on the shared takes
    and write ``skeleton-eval.json``, ``skeleton-eval.md``,
    ``skeleton-eval-curves.png`` and ``skeleton-eval-false-flags.png`` into
    ``out_dir`` (when given; atomically).

    Parameters
    ----------
    data_dir : path
        The folder holding ``mocap/`` (``iclone-cmu``, ``cmu``,
        ``deepmimic``, ``bvh-python``; missing ones are skipped with a
        note, none at all is an error).
    out_dir : path or None
        Where the report goes (created if needed).
    quick : bool, default=False
        The Character Creator rig and DeepMimic only, the first 2 held-out
        parts of each, 30 injected frames per joint and kind, recalls 0.95,
        0.99 and 0.999 (the same code paths; stated in the output).
    seed : int, default=0
        Seeds the fits (part ``i`` fits with ``seed + i``) and the
        injections.
    progress : bool or callable, default=False
        Progress lines on stderr (or passed to the callable).

    Returns
    -------
    dict
        The ``skeleton-eval.json`` document: ``config``; ``targets`` (per
        method: ``at_default`` pass or miss of ``false_flag``,
        ``detected``, ``correction`` and ``all``, the ``numbers``, and the
        ``recalls_meeting`` / ``margins_deg_meeting`` each target);
        ``rigs`` (per rig: ``name``, ``files``, ``split``, ``parts``,
        ``held_out_parts``, ``status_counts``, ``roles``, ``injected``
        (hyperextension and head-turn details), ``default`` (recall 0.99)
        and ``by_recall`` (per method: ``false_flags`` per joint,
        ``detection`` per joint and kind, ``median_false_flag``,
        ``median_false_flag_learned_joints``, ``detected``,
        ``median_injected_deg``, ``median_corrected_deg``,
        ``correction_ratio``, ``median_frame_ratio``), ``by_margin_deg``
        (the same numbers without the per-joint ones) and ``curves``
        (per method: ``threshold_deg``, ``median_false_flag``,
        ``detected``)); ``overall`` (``default``, ``by_recall``,
        ``by_margin_deg`` and ``curves`` over every rig's joints and
        injections); ``notes`` (skipped folders, too few far rotations).

    Raises
    ------
    DataFileError
        No recordings under ``data_dir``.
    """
    data = Path(data_dir)
    t0 = time.perf_counter()
    sets, notes = _rig_sets(data, quick)
    recalls = QUICK_RECALL_SWEEP if quick else RECALL_SWEEP
    n_inject = QUICK_N_INJECT if quick else N_INJECT
    try:
        from .. import limits  # noqa: F401
    except ImportError:
        notes.append("jointsom.limits is missing: the swing-twist and Euler-box baselines were not run")
    rigs = []
    for label, paths in sets:
        takes = [read_take(p) for p in paths]
        rigs.append(_evaluate_rig(label, takes, quick=quick, seed=seed, n_inject=n_inject, recalls=recalls,
                                  progress=progress))
        _say(progress, f"{label}: done")
    for r in rigs:
        notes.extend(r["notes"])
    pooled = [r.pop("_pooled") for r in rigs]
    overall = _overall(rigs, pooled, recalls)
    result = {
        "config": {
            "quick": bool(quick), "seed": seed, "recall": RECALL, "folds": FOLDS, "min_spacing_deg": MIN_SPACING,
            "static_tol_deg": STATIC_TOL, "blocks_of_one_take": BLOCKS, "injected_per_joint_kind_part": n_inject,
            "far_band_deg": list(FAR_BAND_DEG), "hyperextension_deg": HYPEREXTENSION_DEG,
            "head_turn_deg": HEAD_TURN_DEG, "recall_sweep": list(recalls),
            "held_out_parts": f"the first {QUICK_HELD_OUT} of each rig" if quick else "all",
            "rigs_run": [r["name"] for r in rigs], "seconds": None,
        },
        "targets": _targets(overall, rigs, recalls),
        "overall": overall,
        "rigs": rigs,
        "notes": notes,
    }
    result["config"]["seconds"] = round(time.perf_counter() - t0, 1)
    if out_dir is not None:
        write_skeleton_report(out_dir, result)
    return result


def _pool(rigs, pooled, sweep, key):
    """One sweep point's numbers over every rig: joints named by rig."""
    out = {}
    for m in METHODS:
        per_joint, inj, moving = {}, [], set()
        for rig, p in zip(rigs, pooled):
            a = p[sweep][key][m]
            per_joint.update({f"{rig['name']}: {n}": f / t if t else 0.0 for n, (f, t) in a["ff"].items()})
            inj.extend(a["inj"].values())
            moving |= {f"{rig['name']}: {n}" for n in p["moving"]}
        if per_joint:
            out[m] = _headline(per_joint, inj, moving)
    return out


def _overall(rigs, pooled, recalls):
    """The summary numbers over every rig's joints and injections."""
    out = {"by_recall": {f"{r:g}": _pool(rigs, pooled, "by_recall", r) for r in recalls},
           "by_margin_deg": {f"{t:g}": _pool(rigs, pooled, "by_margin", t) for t in MARGIN_SWEEP_DEG},
           "curves": {}}
    out["default"] = out["by_recall"][f"{RECALL:g}"]
    moving = {f"{rig['name']}: {n}" for rig, p in zip(rigs, pooled) for n in p["moving"]}
    for m in METHODS:
        held, inj = {}, []
        for rig, p in zip(rigs, pooled):
            held.update({f"{rig['name']}: {n}": v for n, v in p["scores"][m]["held"].items()})
            inj.extend(p["scores"][m]["inj"])
        if held:
            out["curves"][m] = _curve({"held": held, "inj": inj}, moving)
    return out


def _verdicts(h):
    t = TARGETS
    return {
        "false_flag": h["median_false_flag"] is not None and h["median_false_flag"] <= t["false_flag_max"],
        "detected": h["detected"] is not None and h["detected"] >= t["detected_min"],
        "correction": h["correction_ratio"] is not None and h["correction_ratio"] <= t["correction_ratio_max"],
    }


def _targets(overall, rigs, recalls):
    """Pass or miss of each target per method (over every rig), and the
    recalls, common margins (degrees) and curve thresholds that meet each."""
    out = {"definition": {
        "false_flag": f"median over joints of the share of held-out frames flagged <= {TARGETS['false_flag_max']:g}",
        "detected": f"share of injected frames flagged >= {TARGETS['detected_min']:g}",
        "correction": ("median angle from the corrected to the original rotation <= "
                       f"{TARGETS['correction_ratio_max']:g} x the median injected angle"),
    }, "methods": {}}
    for m, h in overall["default"].items():
        v = _verdicts(h)
        entry = {"at_default": {**v, "all": all(v.values())}, "numbers": h}
        meets = {k: [] for k in v}
        for r in recalls:
            hr = overall["by_recall"][f"{r:g}"].get(m)
            if hr is None:
                continue
            for k, ok in _verdicts(hr).items():
                if ok:
                    meets[k].append(r)
        entry["recalls_meeting"] = meets
        margins = {k: [] for k in v}
        for t in MARGIN_SWEEP_DEG:
            ht = overall["by_margin_deg"][f"{t:g}"].get(m)
            for k, ok in (_verdicts(ht).items() if ht else ()):
                if ok:
                    margins[k].append(t)
        entry["margins_deg_meeting"] = margins
        entry["margins_deg_meeting_all"] = [t for t in MARGIN_SWEEP_DEG if all(t in ts for ts in margins.values())]
        c = overall["curves"].get(m)
        if c is not None and c["median_false_flag"] is not None and c["detected"] is not None:
            t, ff, det = (np.asarray(c[k]) for k in ("threshold_deg", "median_false_flag", "detected"))
            ok_ff, ok_det = t[ff <= TARGETS["false_flag_max"]], t[det >= TARGETS["detected_min"]]
            entry["curve"] = {"least_threshold_deg_false_flag": float(ok_ff.min()) if len(ok_ff) else None,
                              "largest_threshold_deg_detected": float(ok_det.max()) if len(ok_det) else None}
        out["methods"][m] = entry
    out["per_rig"] = {r["name"]: {m: _verdicts(h) for m, h in r["default"].items()} for r in rigs}
    return out


# -- the report ----------------------------------------------------------------------------


def _pct(x):
    return "n/a" if x is None else f"{100 * x:.2f}%" if x < 0.9995 or x == 1 else f"{100 * x:.3f}%"


def _deg(x):
    return "n/a" if x is None else f"{x:.1f}"


def _mark(ok):
    return "**met**" if ok else "**missed**"


def skeleton_markdown(result) -> str:
    """The Markdown report of :func:`evaluate_skeleton`'s result."""
    cfg, tg, ov = result["config"], result["targets"], result["overall"]
    md = ["# jointsom: whole-rig limits on held-out takes", ""]
    if cfg["quick"]:
        md += [f"**Quick run** (a smoke test, not the evaluation): rigs {', '.join(cfg['rigs_run'])}; "
               f"{cfg['held_out_parts']} held-out parts; {cfg['injected_per_joint_kind_part']} injected frames per "
               f"joint, kind and part; recalls {', '.join(f'{r:g}' for r in cfg['recall_sweep'])}.", ""]
    md += [f"Rigs: {', '.join(cfg['rigs_run'])}. Each take (a one-take rig: each of {cfg['blocks_of_one_take']} "
           "contiguous blocks) is held out in turn from a SkeletonConstraint fitted on the rest (recall "
           f"{cfg['recall']:g}, margins calibrated by holding out whole training parts and capped at "
           f"{MAX_MARGIN:g} degrees, min_spacing "
           f"{cfg['min_spacing_deg']:g} degrees, static_tol {cfg['static_tol_deg']:g} degree). False flags: held-out "
           "frames flagged, per joint with a limit (learned or static). Detection on upper arms, forearms, thighs, "
           f"calves and the head: random rotations {cfg['far_band_deg'][0]:g}-{cfg['far_band_deg'][1]:g} degrees "
           f"from every training rotation; knees and elbows {cfg['hyperextension_deg']:g} degrees beyond the "
           f"least-flexed training rotation; the head a training rotation turned {cfg['head_turn_deg']:g} degrees "
           "about its vertical. Correction: the angle from the corrected rotation to the original recorded one, "
           "against the injected rotation's. Baselines: a swing cone plus twist range centred on the data's mean "
           "rotation, and Blender's per-channel Euler box in the joint's channel order, each calibrated to the same "
           f"recall. {cfg['seconds']} s.", ""]
    md += [f"## Targets at the default margin (recall {cfg['recall']:g}), over every rig", "",
           "| target | " + " | ".join(tg["methods"]) + " |", "| --- |" + " ---: |" * len(tg["methods"])]
    rows = (("false_flag", f"median false-flag share <= {_pct(TARGETS['false_flag_max'])}",
             lambda h: _pct(h["median_false_flag"])),
            ("detected", f"injected frames flagged >= {_pct(TARGETS['detected_min'])}", lambda h: _pct(h["detected"])),
            ("correction", f"median corrected-to-original angle <= {TARGETS['correction_ratio_max']:g} x injected",
             lambda h: (f"{_deg(h['median_corrected_deg'])} of {_deg(h['median_injected_deg'])} deg "
                        f"(x{h['correction_ratio']:.2f})" if h["correction_ratio"] is not None else "n/a")))
    for key, text, fmt in rows:
        md.append(f"| {text} | " + " | ".join(f"{fmt(e['numbers'])} {_mark(e['at_default'][key])}"
                                              for e in tg["methods"].values()) + " |")
    md.append("| (not a target) median false-flag share over the learned joints only | "
              + " | ".join(_pct(e["numbers"]["median_false_flag_learned_joints"]) for e in tg["methods"].values())
              + " |")
    md.append("")
    for m, e in tg["methods"].items():
        if e["at_default"]["all"]:
            md += [f"{m}: all three targets met at the default margin.", ""]
            continue
        missed = [k.replace("_", " ") for k, ok in e["at_default"].items() if k != "all" and not ok]
        md += [f"{m}: misses {', '.join(missed)} at the default margin. What meets each target:", "",
               "| target | recalls (each joint recalibrated) | one margin for every joint (degrees) |",
               "| --- | --- | --- |"]
        for k in ("false_flag", "detected", "correction"):
            rs, ts = e["recalls_meeting"][k], e["margins_deg_meeting"][k]
            md.append(f"| {k.replace('_', ' ')} | {', '.join(f'{r:g}' for r in rs) or 'none of those tried'} | "
                      f"{', '.join(f'{t:g}' for t in ts) or 'none of those tried'} |")
        both = ", ".join(f"{t:g}" for t in e["margins_deg_meeting_all"])
        md += ["", f"All three at once: {f'one margin of {both} degrees' if both else 'no margin tried'}."]
        cv = e.get("curve")
        if cv:
            lo, hi = cv["least_threshold_deg_false_flag"], cv["largest_threshold_deg_detected"]
            md[-1] += (f" On the curve, false flags <= {_pct(TARGETS['false_flag_max'])} from {_deg(lo)} degrees and "
                       f"detection >= {_pct(TARGETS['detected_min'])} up to {_deg(hi)} degrees"
                       + (": both between them." if lo is not None and hi is not None and lo <= hi
                          else ": never both."))
        md.append("")
    md += ["## Recall sweep, over every rig", "",
           "Each joint's margin recalibrated to hold the recall on held-out training parts.", "",
           "| method | recall | median false flags | (learned joints) | injected flagged | median injected (deg) "
           "| median corrected (deg) | ratio |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    md += _sweep_rows(ov["by_recall"])
    md += ["", "## One margin for every joint, over every rig", "",
           "The margin in degrees every joint gets instead of its calibrated one: a learned joint's hull-distance "
           "threshold, a hinge's or baseline's margin (a static joint's threshold on the angle to its nearest "
           "recorded rotation; its correction keeps static_tol).", "",
           "| method | margin (deg) | median false flags | (learned joints) | injected flagged | median injected (deg) "
           "| median corrected (deg) | ratio |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    md += _sweep_rows(ov["by_margin_deg"])
    md.append("")
    for rig in result["rigs"]:
        md += _rig_markdown(rig)
    if result["notes"]:
        md += ["## Notes", ""] + [f"- {n}" for n in result["notes"]] + [""]
    md += ["Detection against false flags as one threshold (degrees) is swept for every joint; x: the median "
           "false-flag share over the learned joints (over all joints, static ones included, it stays near 0); "
           "dots: the calibrated margins.", "",
           "![detection against false flags](skeleton-eval-curves.png)", "",
           "False flags per joint at the calibrated margins (bars: medians).", "",
           "![false flags per joint](skeleton-eval-false-flags.png)", ""]
    return "\n".join(md)


def _sweep_rows(by):
    rows = []
    for m in METHODS:
        for key, point in by.items():
            h = point.get(m)
            if h is None:
                continue
            ratio = "n/a" if h["correction_ratio"] is None else format(h["correction_ratio"], ".2f")
            rows.append(f"| {m} | {key} | {_pct(h['median_false_flag'])} | "
                        f"{_pct(h['median_false_flag_learned_joints'])} | {_pct(h['detected'])} | "
                        f"{_deg(h['median_injected_deg'])} | {_deg(h['median_corrected_deg'])} | {ratio} |")
    return rows


def _rig_markdown(rig):
    counts = ", ".join(f"{v} {k}" for k, v in rig["status_counts"].items())
    table = f"the {rig['rig']} table" if rig["rig"] else "no table matches, so no detection"
    md = [f"## {rig['name']}", "",
          f"{len(rig['files'])} file(s), {rig['frames']} frames; {rig['split']} ({rig['held_out_parts']} of "
          f"{rig['parts']} held out); joints of the first fit: {counts}. Detection joints: {table}.", "",
          "| method | median false flags | injected flagged | median injected (deg) | median corrected (deg) "
          "| ratio |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for m, h in rig["default"].items():
        ratio = "n/a" if h["correction_ratio"] is None else format(h["correction_ratio"], ".2f")
        md.append(f"| {m} | {_pct(h['median_false_flag'])} | {_pct(h['detected'])} | "
                  f"{_deg(h['median_injected_deg'])} | {_deg(h['median_corrected_deg'])} | {ratio} |")
    methods = list(rig["default"])
    md += ["", "On this rig: " + "; ".join(
        f"{m} " + ", ".join(f"{k.replace('_', ' ')} {'met' if ok else 'missed'}" for k, ok in _verdicts(h).items())
        for m, h in rig["default"].items()) + "."]
    learned = rig["default"].get("learned")
    if learned and learned["detection"]:
        md += ["", "Per joint and injection: share flagged / median corrected-to-original angle (degrees).", "",
               "| joint | role | injection | frames | median injected (deg) | " + " | ".join(methods) + " |",
               "| --- | --- | --- | ---: | ---: |" + " ---: |" * len(methods)]
        for name, d in learned["detection"].items():
            for kind in INJECTIONS:
                if kind not in d:
                    continue
                cells = []
                for m in methods:
                    e = rig["default"][m]["detection"].get(name, {}).get(kind, {})
                    cells.append(f"{_pct(e.get('flagged'))} / {_deg(e.get('median_corrected_deg'))}")
                md.append(f"| {name} | {d['role']} | {kind} | {d[kind]['frames']} | "
                          f"{_deg(d[kind]['median_injected_deg'])} | " + " | ".join(cells) + " |")
    if learned:
        worst = sorted(learned["false_flags"].items(), key=lambda kv: -kv[1])[:10]
        md += ["", "The joints the learned limits flag most on held-out frames (share flagged):", "",
               "| joint | " + " | ".join(methods) + " |", "| --- |" + " ---: |" * len(methods)]
        for name, _ in worst:
            cells = [_pct(rig["default"][m]["false_flags"].get(name)) for m in methods]
            md.append(f"| {name} | " + " | ".join(cells) + " |")
    md.append("")
    return md


def format_skeleton_summary(result) -> str:
    """A few lines for the terminal: each method's numbers against the
    targets over every rig, and where the report went."""
    lines = []
    for m, e in result["targets"]["methods"].items():
        h, v = e["numbers"], e["at_default"]
        ratio = "n/a" if h["correction_ratio"] is None else f"{h['correction_ratio']:.2f}"
        lines.append(f"{m:<17} median false flags {_pct(h['median_false_flag']):>8} "
                     f"({'met' if v['false_flag'] else 'MISSED'}), injected flagged {_pct(h['detected']):>8} "
                     f"({'met' if v['detected'] else 'MISSED'}), corrected/injected {ratio} "
                     f"({'met' if v['correction'] else 'MISSED'})")
    cfg = result["config"]
    lines.append(f"{'quick run, ' if cfg['quick'] else ''}rigs: {', '.join(cfg['rigs_run'])}; {cfg['seconds']} s")
    return "\n".join(lines)


def write_skeleton_report(out_dir, result) -> None:
    """Write ``skeleton-eval.json``, ``skeleton-eval.md`` and the two
    figures into ``out_dir`` (created if needed), each atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _curves_figure(out / "skeleton-eval-curves.png", result)
    _false_flags_figure(out / "skeleton-eval-false-flags.png", result)
    with atomic_write(out / "skeleton-eval.json", "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1, allow_nan=False)
        f.write("\n")
    with atomic_write(out / "skeleton-eval.md", "w", encoding="utf-8") as f:
        f.write(skeleton_markdown(result) + "\n")


_COLOURS = {"learned": "tab:red", "swing-twist cone": "tab:blue", "Euler box": "tab:green"}


def _save_figure(fig, path, plt):
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def _curves_figure(path, result):
    from ..plots import _pyplot

    plt = _pyplot("paper", "Drawing the skeleton evaluation (jointsom evaluate-skeleton)")
    panels = [("all rigs", result["overall"]["curves"], result["overall"]["default"])]
    panels += [(r["name"], r["curves"], r["default"]) for r in result["rigs"]]
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.4 * rows), squeeze=False, constrained_layout=True)
    key = "median_false_flag_learned_joints"
    for ax, (title, curves, default) in zip(axes.flat, panels):
        low = 100.0
        for m, c in curves.items():
            if c[key] is None or c["detected"] is None:
                continue
            ff, det = 100 * np.asarray(c[key]), 100 * np.asarray(c["detected"])
            ax.plot(ff, det, "-", lw=1.4, c=_COLOURS[m], label=f"{m}, one threshold swept")
            # The curve's far end (huge thresholds: nothing flagged) sits on
            # the y axis; the view is where it has false flags.
            if (ff > 0).any():
                low = min(low, float(det[ff > 0].min()))
            h = default.get(m)
            if h and h[key] is not None and h["detected"] is not None:
                ax.plot(100 * h[key], 100 * h["detected"], "o", ms=7, c=_COLOURS[m], mec="k",
                        label=f"{m}, calibrated margins (recall {RECALL:g})")
                low = min(low, 100 * h["detected"])
        ax.axhline(100 * TARGETS["detected_min"], c="0.5", ls="--", lw=0.8)
        ax.axvline(100 * TARGETS["false_flag_max"], c="0.5", ls=":", lw=0.8)
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlim(0, 100)
        ax.set_ylim(max(-2.0, low - 5.0), 101)
        ax.set_xlabel("median false-flag share over the learned joints (%)")
        ax.set_ylabel("injected frames flagged (%)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7, loc="best")
    _save_figure(fig, path, plt)


def _false_flags_figure(path, result):
    from ..plots import _pyplot

    plt = _pyplot("paper", "Drawing the skeleton evaluation (jointsom evaluate-skeleton)")
    rigs = result["rigs"]
    fig, ax = plt.subplots(figsize=(max(6.0, 2.2 * len(rigs) + 2), 4.6), constrained_layout=True)
    width = 0.8 / len(METHODS)
    rng = np.random.default_rng(0)  # jitter only
    for k, m in enumerate(METHODS):
        for i, r in enumerate(rigs):
            h = r["default"].get(m)
            if h is None:
                continue
            v = 100 * np.asarray(list(h["false_flags"].values()))
            x = i + (k - (len(METHODS) - 1) / 2) * width
            ax.scatter(x + rng.uniform(-width / 3, width / 3, len(v)), v, s=8, c=_COLOURS[m], alpha=0.6,
                       label=m if i == 0 else None)
            ax.plot([x - width / 2, x + width / 2], [100 * h["median_false_flag"]] * 2, c="k", lw=2)
    ax.axhline(100 * TARGETS["false_flag_max"], c="0.5", ls="--", lw=0.8, label="target (median)")
    ax.set_yscale("symlog", linthresh=1)
    ax.set_ylim(0, 100)
    ax.set_xticks(range(len(rigs)), [r["name"] for r in rigs], rotation=15, fontsize=8)
    ax.set_ylabel("held-out frames flagged, per joint (%); bar: median")
    ax.set_title(f"False flags at the calibrated margin (recall {RECALL:g})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    _save_figure(fig, path, plt)
