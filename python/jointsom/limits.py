"""The joint limits engines and DCC tools use, fitted to recorded rotations:
the baselines a learned constraint is measured against, and the shapes it
is exported to.

- :class:`SwingTwistLimit`: a swing cone or ellipse plus a twist range
  about the bone, around a fitted centre (PhysX's D6 joint, Jolt's
  ``SwingTwistConstraint``).
- :class:`EulerBoxLimit`: a minimum and maximum per Euler channel in the
  joint's own channel order (Blender's *Limit Rotation* constraint).

Both are estimators (``fit``, ``calibrate``, ``is_valid``, ``correct``,
``signed_distance``, ``outside_deg``) and model files
(:func:`jointsom.io.save_model` / :func:`jointsom.io.load_model`).
Quaternions are **scalar-last** ``(x, y, z, w)`` as in
``scipy.spatial.transform.Rotation`` unless ``scalar_first=True``;
``Rotation`` objects are accepted. Angles of the fitted limits are in
degrees.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from . import _core
from ._schema import MODEL_SCHEMA_VERSION
from ._schema import array as _array
from ._schema import field as _field
from ._schema import typed as _typed
from ._validation import as_axis, as_quats, check_choice, check_float, check_int, output_quats, output_rows
from .base import BaseEstimator
from .errors import InvalidParameterError, ModelFileError, NotFittedError
from .io import SavedModel, register_model
from .quat import X_AXIS

__all__ = ["SwingTwistLimit", "EulerBoxLimit", "LIMIT_TOL"]

#: Slack in radians on the boundary of both limits (swing, twist and Euler
#: channels): a rotation beyond a face by no more than this is valid. It
#: makes ``correct``'s output, and the rows a limit was fitted to, pass
#: ``is_valid`` despite rounding in the decompositions (about 1e-14 rad
#: near gimbal lock); it is far below any joint-angle accuracy that matters.
LIMIT_TOL = 1e-10

_TAU = 2.0 * np.pi


# -- shared helpers -------------------------------------------------------------------


def _wrap(a):
    """Angles (radians) wrapped into [-pi, pi]."""
    return a - _TAU * np.round(a / _TAU)


def _circular_range(angles):
    """``(mean, lo, hi)`` (radians) of angles on the circle: the circular
    mean, and the smallest and largest angle unwrapped around it (so that a
    range across +-pi stays one interval; ``lo`` may be below -pi and
    ``hi`` above pi). With no dominant direction (resultant 0) the mean is
    0 and the range still holds every angle."""
    mean = float(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))))
    d = _wrap(angles - mean)
    return mean, mean + float(d.min()), mean + float(d.max())


def _chordal_mean(q):
    """The chordal L2 mean rotation of unit quaternions (rows): the
    principal eigenvector of ``sum q q^T`` (Markley et al.; what
    ``Rotation.mean()`` computes), sign-invariant, ``w >= 0``."""
    _, vecs = np.linalg.eigh(q.T @ q)
    c = vecs[:, -1]
    if c[3] < 0 or (c[3] == 0 and c[np.flatnonzero(c)[0]] < 0):
        c = -c
    return np.ascontiguousarray(c / np.linalg.norm(c))


def _rows_like(c, n):
    return np.ascontiguousarray(np.broadcast_to(c, (n, 4)))


def _same_hemisphere(out, ref):
    """``out`` with each row's sign flipped to lie in ``ref``'s hemisphere
    (the same rotation; a caller's signs survive a correction)."""
    flip = np.einsum("ij,ij->i", out, ref) < 0
    out[flip] = -out[flip]
    return out


def _split_labels(n, groups, folds):
    """One label per row for the held-out parts of ``calibrate``."""
    if groups is None:
        folds = check_int(folds, "folds", 2, n)
        return np.arange(n) * folds // n, f"{folds} contiguous blocks"
    labels = np.asarray(groups)
    if labels.shape != (n,):
        raise InvalidParameterError(f"groups has shape {labels.shape}; expected one label per row given to fit "
                                    f"({n},), for example the take each frame came from.")
    if len(np.unique(labels)) < 2:
        raise InvalidParameterError("groups holds one label; calibration needs at least two parts to hold out.")
    return labels, "groups"


def _calibrate(model, recall, groups, folds, held_out_margins):
    """The held-out protocol of :meth:`LearnedConstraint.calibrate`, in
    degrees: each part held out in turn, the limit refitted on the rest at
    margin 0 and each held-out row's margin needed pooled
    (``held_out_margins(held)``, ``held`` a boolean mask over the rows given
    to ``fit``), and ``margin`` set to their ``recall`` quantile (one of
    them, so that at least that share of the pooled rows is valid at it)."""
    recall = check_float(recall, "recall", 0.0, 1.0, lo_open=True)
    if getattr(model, "_source", None) is None:
        raise NotFittedError(f"This {type(model).__name__} was read from a file, which keeps the limits but not the "
                             "training rotations; call fit(...) on the data before calibrate().")
    labels, split = _split_labels(model.n_input_, groups, folds)
    scores = []
    for g in np.unique(labels):
        held = labels == g
        if held.all() or not held.any():
            continue
        scores.append(held_out_margins(held))
    s = np.concatenate(scores)
    model.margin = float(np.quantile(s, recall, method="higher"))
    model.calibration_ = {"recall": recall, "parts": len(scores), "split": split, "margin": model.margin,
                          "margin_deg": model.margin, "held_out": int(len(s))}
    return model


def _check_margin(margin):
    return check_float(margin, "margin", 0.0, 360.0)


def _calibration_field(doc):
    cal = doc.get("calibration")
    return cal if isinstance(cal, dict) else None


def _degrees_pair(doc, key, path, what):
    lo, hi = _array(_field(doc, key, path), (2,), key, path, what)
    return float(lo), float(hi)


# -- swing and twist ----------------------------------------------------------------------


def _swing_log(s):
    """Log maps of swing quaternions (``w >= 0``): rotation vectors (n, 3),
    angle times unit axis; the identity gives 0."""
    v, w = s[:, :3], s[:, 3]
    n = np.linalg.norm(v, axis=1)
    safe = np.where(n > 0, n, 1.0)
    f = np.where(n > 0, 2.0 * np.arctan2(n, w) / safe, 2.0)
    return v * f[:, None]


def _swing_exp(log):
    """Quaternions (n, 4) of rotation vectors (n, 3)."""
    th = np.linalg.norm(log, axis=1)
    safe = np.where(th > 0, th, 1.0)
    f = np.where(th > 0, np.sin(th / 2) / safe, 0.5)
    return np.ascontiguousarray(np.column_stack([log * f[:, None], np.cos(th / 2)]))


def _twist_quat(angle, axis):
    return np.ascontiguousarray(np.column_stack([np.sin(angle / 2)[:, None] * axis, np.cos(angle / 2)]))


def _plane_basis(axis):
    """Two unit vectors ``e1, e2`` with ``(axis, e1, e2)`` right-handed:
    ``e1`` is the coordinate axis least along ``axis`` (the first on ties)
    made perpendicular to it, so +x gives +y, +z."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    e1 = helper - (helper @ axis) * axis
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _ellipse_nearest(e0, e1, y):
    """Nearest points on the ellipse ``(x0/e0)^2 + (x1/e1)^2 = 1`` (``e0 >=
    e1 > 0``) to the points ``y`` (n, 2), and their signed distances
    (negative inside). Eberly's method ("Distance from a point to an
    ellipse"): the root of a monotone function of one variable, bracketed
    and bisected to full double precision, vectorised over the rows."""
    y0, y1 = np.abs(y[:, 0]), np.abs(y[:, 1])
    x0, x1 = np.empty_like(y0), np.empty_like(y1)
    on_major = y1 == 0
    denom = e0 * e0 - e1 * e1
    numer = e0 * y0
    near = on_major & (numer < denom)  # inside the evolute: the nearest point is off the axis
    xde = numer[near] / denom
    x0[near], x1[near] = e0 * xde, e1 * np.sqrt(np.maximum(1 - xde * xde, 0.0))
    far = on_major & ~near
    x0[far], x1[far] = e0, 0.0
    on_minor = ~on_major & (y0 == 0)
    x0[on_minor], x1[on_minor] = 0.0, e1
    gen = ~on_major & ~on_minor
    if gen.any():
        g0, g1 = y0[gen], y1[gen]
        z0, z1 = g0 / e0, g1 / e1
        g = z0 * z0 + z1 * z1 - 1
        r0 = (e0 / e1) ** 2
        n0 = r0 * z0
        lo = z1 - 1
        hi = np.where(g < 0, 0.0, np.hypot(n0, z1) - 1)
        s = (lo + hi) / 2
        for _ in range(1100):  # bisection halves the bracket: doubles run out of bits long before this
            f = (n0 / (s + r0)) ** 2 + (z1 / (s + 1)) ** 2 - 1
            lo = np.where(f > 0, s, lo)
            hi = np.where(f < 0, s, hi)
            lo = np.where(f == 0, s, lo)
            hi = np.where(f == 0, s, hi)
            nxt = (lo + hi) / 2
            if ((nxt == lo) | (nxt == hi)).all():
                s = nxt
                break
            s = nxt
        p0, p1 = r0 * g0 / (s + r0), g1 / (s + 1)
        exact = g == 0
        x0[gen] = np.where(exact, g0, p0)
        x1[gen] = np.where(exact, g1, p1)
    dist = np.hypot(x0 - y0, x1 - y1)
    inside = (y0 / e0) ** 2 + (y1 / e1) ** 2 <= 1
    nearest = np.column_stack([np.copysign(x0, y[:, 0]), np.copysign(x1, y[:, 1])])
    return np.where(inside, -dist, dist), nearest


def _smallest_ellipse(p):
    """Half-axes ``(a, b)`` of the smallest-area ellipse ``(x/a)^2 +
    (y/b)^2 <= 1`` (axes along the coordinates) that contains the points
    ``p`` (n, 2).

    With ``u = 1/a^2`` and ``v = 1/b^2`` every point is a linear constraint
    ``x^2 u + y^2 v <= 1`` and the area is ``pi / sqrt(u v)``; for each
    ``u`` the largest feasible ``v`` is the minimum over the points, a
    concave function, so ``log u + log v`` is concave in ``u`` and a
    golden-section search finds its maximum. The answer contains every
    point by construction (``v`` is the minimum over them). The ratio of
    the axes is held to at most 1e6 (points on one line would give ``b =
    0``), which keeps the distance computations well conditioned."""
    c = p * p
    if not (c > 0).any():
        return 0.0, 0.0  # no swing at all
    cx, cy = c[:, 0], c[:, 1]
    if not (cx > 0).any():
        b = math.sqrt(float(cy.max()))
        return 1e-6 * b, b
    u_max = 1.0 / float(cx.max())
    ys = cy > 0
    if not ys.any():
        a = math.sqrt(float(cx.max()))
        return a, 1e-6 * a

    def v_of(u):
        return float(((1.0 - cx[ys] * u) / cy[ys]).min())

    def log_area_inv(u):
        v = v_of(u)
        return math.log(u) + math.log(v) if u > 0 and v > 0 else -math.inf

    lo, hi = 0.0, u_max
    gr = (math.sqrt(5) - 1) / 2
    x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
    f1, f2 = log_area_inv(x1), log_area_inv(x2)
    for _ in range(200):
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + gr * (hi - lo)
            f2 = log_area_inv(x2)
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - gr * (hi - lo)
            f1 = log_area_inv(x1)
        if hi - lo <= 1e-15 * hi:
            break
    u = (lo + hi) / 2
    a, b = 1.0 / math.sqrt(u), 1.0 / math.sqrt(v_of(u))
    return max(a, 1e-6 * b), max(b, 1e-6 * a)


@register_model
class SwingTwistLimit(SavedModel, BaseEstimator):
    """A swing cone or ellipse plus a twist range about the bone, around the
    mean recorded rotation: the limit of PhysX's D6 joint and Jolt's
    ``SwingTwistConstraint``, fitted to recorded orientations.

    Each rotation ``q`` is taken relative to the fitted centre, ``r =
    conj(centre_) * q``, and split ``r = swing * twist`` about ``axis``
    (:func:`jointsom.quat.swing_twist`). The swing is read as its rotation
    vector (the log map: angle times unit axis, a point of the plane
    perpendicular to ``axis``), in coordinates along the two axes of
    ``swing_frame_``; ``q`` is valid when that point lies in the ellipse
    with half-angles ``swing_limits_ + margin`` and the twist angle lies in
    ``twist_range_`` widened by ``margin`` at both ends. Quaternions are
    scalar-last ``(x, y, z, w)`` unless ``scalar_first=True``; ``Rotation``
    objects are accepted.

    Parameters
    ----------
    axis : array_like of shape (3,) or None, default=X_AXIS
        The bone's direction in the joint frame (for BVH joints
        :meth:`jointsom.motion.BvhMotion.rest_axis`): the twist axis. None,
        for a joint without a child bone, means +x.
    shape : {"ellipse", "cone"}, default="ellipse"
        ``"cone"``: one half-angle, the largest training swing angle.
        ``"ellipse"``: two half-angles along the principal directions of
        the training swings (the eigenvectors of the second moments of
        their rotation vectors about the centre): the smallest-area ellipse
        with those axes that contains every training swing.
    margin : float, default=0.0
        Degrees added to each swing half-angle and to both ends of the
        twist range. :meth:`calibrate` chooses it from held-out data.
    recall : float or None, default=None
        When a number, :meth:`fit` ends with ``calibrate(recall,
        groups=groups)``, which sets ``margin``.

    Attributes
    ----------
    centre_ : ndarray of shape (4,)
        The chordal mean of the training rotations (the principal
        eigenvector of ``sum q q^T``, as ``Rotation.mean()``), ``w >= 0``,
        scalar-last: the limit's frame. Not the rest pose.
    axis_ : ndarray of shape (3,)
        The twist axis used, unit length.
    swing_frame_ : ndarray of shape (2, 3)
        The ellipse's two axes (the widest first), unit vectors
        perpendicular to ``axis_`` in the centre's frame, with ``(axis_,
        swing_frame_[0], swing_frame_[1])`` right-handed.
    swing_limits_ : ndarray of shape (2,)
        The fitted half-angles along them, degrees, before ``margin``
        (equal for a cone).
    twist_range_ : ndarray of shape (2,)
        ``[min, max]`` of the training twist angles, degrees, unwrapped
        around their circular mean (either end may lie beyond +-180),
        before ``margin``.
    n_input_ : int
        Rotations passed to ``fit``.
    samples_ : ndarray of shape (n, 4) or None
        The training rotations, kept for :meth:`calibrate`; None for a
        model read from a file (files keep the limits only).
    calibration_ : dict or None
        What :meth:`calibrate` measured.

    See Also
    --------
    EulerBoxLimit : per-channel Euler limits (Blender's Limit Rotation).
    jointsom.LearnedConstraint : the limit learned from the samples.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from jointsom.limits import SwingTwistLimit
    >>> rng = np.random.default_rng(0)
    >>> swing = np.column_stack([np.zeros(500), rng.uniform(-40, 40, 500), rng.uniform(-20, 20, 500)])
    >>> q = Rotation.from_rotvec(np.radians(swing))      # swings about y (up to 40) and z (up to 20)
    >>> lim = SwingTwistLimit(shape="cone").fit(q)
    >>> bool(lim.is_valid(q).all())
    True
    >>> round(float(lim.swing_limits_[0]))                  # the widest training swing
    45
    >>> far = Rotation.from_rotvec(np.radians([0, 0, 60]))   # a 60 degree swing about z
    >>> bool(lim.is_valid(far)), round(float(lim.outside_deg(far)))
    (False, 15)
    >>> bool(lim.is_valid(lim.correct(far)))
    True
    """

    def __init__(self, axis=X_AXIS, *, shape="ellipse", margin=0.0, recall=None):
        self.axis = axis
        self.shape = shape
        self.margin = margin
        self.recall = recall

    # -- fitting ----------------------------------------------------------------------
    def fit(self, q, y=None, *, groups=None, scalar_first: bool = False):
        """Fit the centre, the swing cone or ellipse and the twist range to
        valid orientations ``q`` (scalar-last unless ``scalar_first``).

        Parameters
        ----------
        q : array_like of shape (n, 4), or Rotation
        y : None
            Ignored (scikit-learn's signature).
        groups : array_like of shape (n,), optional
            Passed to :meth:`calibrate` when ``recall`` is set.
        scalar_first : bool, default=False

        Returns
        -------
        self
        """
        shape = check_choice(self.shape, "shape", {"cone", "ellipse"})
        _check_margin(self.margin)
        recall = None if self.recall is None else check_float(self.recall, "recall", 0.0, 1.0, lo_open=True)
        axis = np.asarray(as_axis(X_AXIS if self.axis is None else self.axis))
        data, _ = as_quats(q, scalar_first=scalar_first)
        data = np.array(data)  # our own copy: calibrate refits from it
        centre = _chordal_mean(data)
        r = _core.quat_multiply(_rows_like(_core.quat_conjugate(centre[None])[0], len(data)), data)
        swing, _ = _core.quat_swing_twist(r, tuple(axis))
        log = _swing_log(swing)
        e1, e2 = _plane_basis(axis)
        p = log @ np.array([e1, e2]).T
        vals, vecs = np.linalg.eigh(p.T @ p / len(p))
        major = vecs[:, 1] * (1.0 if vecs[int(np.argmax(np.abs(vecs[:, 1]))), 1] > 0 else -1.0)
        u1 = major[0] * e1 + major[1] * e2
        u1 /= np.linalg.norm(u1)
        u2 = np.cross(axis, u1)
        frame = np.array([u1, u2])
        pc = log @ frame.T
        if shape == "cone":
            a = b = float(np.hypot(pc[:, 0], pc[:, 1]).max())
        else:
            a, b = _smallest_ellipse(pc)
            if b > a:  # keep the widest axis first, the frame right-handed
                a, b, frame = b, a, np.array([u2, -u1])
        _, lo, hi = _circular_range(_core.quat_twist_angle(r, tuple(axis)))
        self.axis_ = axis
        self.centre_ = centre
        self.swing_frame_ = frame
        self.swing_limits_ = np.degrees([a, b])
        self.twist_range_ = np.degrees([lo, hi])
        self.n_input_ = len(data)
        self.samples_ = self._source = data
        self.calibration_ = None
        if recall is not None:
            self.calibrate(recall, groups=groups)
        return self

    def calibrate(self, recall=0.99, *, groups=None, folds=5):
        """Choose ``margin`` (degrees) so that a fraction ``recall`` of
        held-out training orientations is accepted, and return ``self``.

        The protocol of :meth:`jointsom.LearnedConstraint.calibrate`: the
        rows are split into ``groups`` (one label per row given to ``fit``,
        for example the take each frame came from; at least two labels), or
        else into ``folds`` contiguous blocks in the order given (recorded
        frames: neighbours must not be both trained on and held out). Each
        part is held out in turn from a limit refitted on the rest with
        margin 0; the held-out rows' :meth:`margin_needed` are pooled and
        ``margin`` is their ``recall`` quantile (so at least that share of
        the pooled held-out rows is valid in its part's refit at the chosen
        margin). Results are in ``calibration_``.

        Raises
        ------
        NotFittedError
            Not fitted, or read from a file (which holds no training rows).
        """
        self._check_fitted("centre_")
        params = {**self.get_params(), "margin": 0.0, "recall": None}
        data = self.samples_

        def held_out_margins(held):
            return SwingTwistLimit(**params).fit(data[~held]).margin_needed(data[held])

        return _calibrate(self, recall, groups, folds, held_out_margins)

    # -- the geometry -----------------------------------------------------------------
    def _query(self, q, scalar_first):
        """Rows, the swing and twist of each relative to the centre, the
        swing's coordinates in ``swing_frame_`` (radians) and its twist
        angle; and ``margin`` checked."""
        centre = self._check_fitted("centre_")
        margin = _check_margin(self.margin)
        arr, single = as_quats(q, scalar_first=scalar_first)
        axis = tuple(float(v) for v in self.axis_)
        r = _core.quat_multiply(_rows_like(_core.quat_conjugate(centre[None])[0], len(arr)), arr)
        swing, twist = _core.quat_swing_twist(r, axis)
        pc = _swing_log(swing) @ self.swing_frame_.T
        return arr, single, swing, twist, pc, _core.quat_twist_angle(r, axis), margin

    def _twist_bounds(self, margin):
        """(middle, half-width) of the twist range widened by ``margin``, radians."""
        lo, hi = (float(v) for v in self.twist_range_)
        return math.radians((lo + hi) / 2), math.radians((hi - lo) / 2 + margin)

    def _half_angles(self, margin):
        a, b = (float(v) for v in self.swing_limits_)
        return math.radians(a + margin), math.radians(b + margin)

    @staticmethod
    def _swing_distance(pc, a, b):
        """Signed distance (radians) of swing coordinates ``pc`` to the
        ellipse with half-angles ``a, b`` in the log-swing plane, and the
        nearest points on it (a circle: radially)."""
        if a == b:
            rad = np.hypot(pc[:, 0], pc[:, 1])
            safe = np.where(rad > 0, rad, 1.0)
            near = np.where((rad > 0)[:, None], pc * (a / safe)[:, None], np.array([a, 0.0]))
            return rad - a, near
        if a > b:
            return _ellipse_nearest(a, b, pc)
        d, near = _ellipse_nearest(b, a, pc[:, ::-1])
        return d, near[:, ::-1]

    def _swing_outside(self, pc, a, b):
        """Which rows lie outside the ellipse by more than ``LIMIT_TOL``,
        computing the distance only for rows the plain inequality puts
        outside."""
        if a == b:
            return np.hypot(pc[:, 0], pc[:, 1]) > a + LIMIT_TOL
        with np.errstate(divide="ignore", invalid="ignore"):
            maybe = ~((pc[:, 0] / a) ** 2 + (pc[:, 1] / b) ** 2 <= 1)
        out = np.zeros(len(pc), dtype=bool)
        if maybe.any():
            out[maybe] = self._swing_distance(pc[maybe], a, b)[0] > LIMIT_TOL
        return out

    def _parts(self, q, scalar_first):
        arr, single, swing, twist, pc, tw, margin = self._query(q, scalar_first)
        mid, half = self._twist_bounds(margin)
        dt = np.abs(_wrap(tw - mid)) - half
        return arr, single, swing, twist, pc, tw, margin, mid, half, dt

    # -- queries ----------------------------------------------------------------------
    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each orientation's swing lies in the cone or ellipse and
        its twist in the range (both widened by ``margin``, and within
        ``LIMIT_TOL``)."""
        arr, single, _, _, pc, _, margin, _, _, dt = self._parts(q, scalar_first)
        a, b = self._half_angles(margin)
        return output_rows(~self._swing_outside(pc, a, b) & (dt <= LIMIT_TOL), single)

    def correct(self, q, *, scalar_first: bool = False):
        """Valid orientations unchanged (bit for bit); for the others, a
        swing outside is moved to the nearest point of the ellipse in the
        log-swing plane (radially, for a cone) and a twist outside clamped
        to the nearer end of the range, each keeping the other part, and
        the two recomposed about the centre (in the input's hemisphere).
        Scalar-last ``(x, y, z, w)`` in and out unless ``scalar_first``."""
        arr, single, swing, twist, pc, tw, margin, mid, half, dt = self._parts(q, scalar_first)
        a, b = self._half_angles(margin)
        bad_swing = self._swing_outside(pc, a, b)
        bad = bad_swing | (dt > LIMIT_TOL)
        out = arr.copy()
        if bad.any():
            s, t = swing[bad].copy(), twist[bad].copy()
            fix = bad_swing[bad]
            if fix.any():
                near = self._swing_distance(pc[bad][fix], a, b)[1]
                s[fix] = _swing_exp(near @ self.swing_frame_)
            fix = dt[bad] > LIMIT_TOL
            if fix.any():
                ang = mid + np.clip(_wrap(tw[bad][fix] - mid), -half, half)
                t[fix] = _twist_quat(ang, self.axis_)
            r = _core.quat_multiply(np.ascontiguousarray(s), np.ascontiguousarray(t))
            fixed = _core.quat_multiply(_rows_like(self.centre_, len(r)), r)
            out[bad] = _same_hemisphere(fixed, arr[bad])
        return output_quats(out, single, scalar_first)

    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """How far each orientation lies outside the limit (radians, or
        degrees), negative inside.

        The distance in the product of the log-swing plane and the twist
        angle: ``ds`` is the signed distance from the swing's rotation
        vector to the ellipse in that plane (exact, by Eberly's method),
        ``dt`` the twist angle's signed distance to the nearer end of the
        range; outside, ``hypot(max(ds, 0), max(dt, 0))``; inside, ``max(ds,
        dt)`` (minus the depth to the nearer boundary). As a rotation angle
        this is exact for a pure twist excess and for a swing excess along a
        radial line through the nearest boundary point (e.g. beyond a cone,
        or beyond an ellipse along one of its axes); elsewhere it
        approximates the angle to the nearest valid rotation: the log map
        stretches distances across rays by ``(theta/2) / sin(theta/2)`` at
        swing angle ``theta`` (1.11 at 90 degrees, 1.57 at 180), and a
        combined swing and twist excess is not exactly their ``hypot``."""
        _, single, _, _, pc, _, margin, _, _, dt = self._parts(q, scalar_first)
        a, b = self._half_angles(margin)
        ds = self._swing_distance(pc, a, b)[0]
        out = np.where((ds > 0) | (dt > 0), np.hypot(np.maximum(ds, 0), np.maximum(dt, 0)), np.maximum(ds, dt))
        return output_rows(np.degrees(out) if degrees else out, single)

    def outside_deg(self, q, *, scalar_first: bool = False):
        """Degrees outside the limit, 0 inside: ``max(signed_distance(q,
        degrees=True), 0)``, computed only where the swing or twist is
        outside."""
        _, single, _, _, pc, _, margin, _, _, dt = self._parts(q, scalar_first)
        a, b = self._half_angles(margin)
        out = np.zeros(len(pc))
        sw = self._swing_outside(pc, a, b)
        far = sw | (dt > 0)
        if far.any():
            ds = np.zeros(int(far.sum()))
            if sw.any():
                ds[sw[far]] = self._swing_distance(pc[sw], a, b)[0]
            out[far] = np.degrees(np.hypot(np.maximum(ds, 0), np.maximum(dt[far], 0)))
        return output_rows(out, single)

    def margin_needed(self, q, *, scalar_first: bool = False):
        """The smallest ``margin`` (degrees, >= 0) at which each orientation
        is valid, whatever ``margin`` is now: what :meth:`calibrate` pools.
        For the twist, its angle beyond the fitted range; for the swing,
        the ``m`` at which the ellipse with half-angles ``swing_limits_ +
        m`` reaches it (bisected; for a cone, its angle beyond the cone);
        the larger of the two. At least :meth:`outside_deg` at margin 0 on
        the swing, as widening both half-angles by ``m`` moves an ellipse's
        boundary out by at most ``m``."""
        _, single, _, _, pc, tw, _ = self._query(q, scalar_first)
        mid, half = self._twist_bounds(0.0)
        need = np.maximum(np.degrees(np.abs(_wrap(tw - mid))) - math.degrees(half), 0.0)
        a0, b0 = (float(v) for v in self.swing_limits_)
        rad = np.hypot(pc[:, 0], pc[:, 1])
        if a0 == b0:
            sw = np.maximum(np.degrees(rad) - a0, 0.0)
        else:
            sw = np.zeros(len(pc))
            a, b = math.radians(a0), math.radians(b0)
            with np.errstate(divide="ignore", invalid="ignore"):
                out = ~((pc[:, 0] / a) ** 2 + (pc[:, 1] / b) ** 2 <= 1)
            if out.any():
                p = pc[out]
                # At m = |p| in degrees both half-angles reach |p|: inside.
                lo = np.zeros(len(p))
                hi = np.degrees(rad[out]) * (1 + 1e-12) + 1e-12
                for _ in range(200):
                    m = (lo + hi) / 2
                    if ((m == lo) | (m == hi)).all():
                        break
                    inside = (p[:, 0] / np.radians(a0 + m)) ** 2 + (p[:, 1] / np.radians(b0 + m)) ** 2 <= 1
                    hi = np.where(inside, m, hi)
                    lo = np.where(inside, lo, m)
                sw[out] = hi
        return output_rows(np.maximum(need, sw), single)

    def limits_deg(self) -> dict:
        """The limit as an engine takes it, margin included: ``{"swing":
        (widest, narrowest) half-angles, "twist": (min, max)}`` in degrees,
        in the frame of ``centre_`` with the swing axes ``swing_frame_``."""
        self._check_fitted("centre_")
        m = _check_margin(self.margin)
        a, b = (float(v) + m for v in self.swing_limits_)
        lo, hi = (float(v) for v in self.twist_range_)
        return {"swing": (a, b), "twist": (lo - m, hi + m)}

    # -- files --------------------------------------------------------------------------


    def to_dict(self) -> dict:
        """The fitted limit as a JSON-able dict (parameters, centre, swing
        frame and half-angles, twist range, calibration); the body of its
        model file. :meth:`from_dict` reads it back to a limit that gives
        the same answers bit for bit."""
        self._check_fitted("centre_")
        return {
            "params": {"axis": [float(v) for v in self.axis_], "shape": self.shape,
                       "margin": float(_check_margin(self.margin)),
                       "recall": None if self.recall is None else float(self.recall)},
            "centre": [float(v) for v in self.centre_],
            "swing_frame": self.swing_frame_.tolist(),
            "swing_limits_deg": [float(v) for v in self.swing_limits_],
            "twist_range_deg": [float(v) for v in self.twist_range_],
            "n_input": int(self.n_input_),
            "calibration": self.calibration_,
        }

    @classmethod
    def from_dict(cls, doc, *, schema_version=MODEL_SCHEMA_VERSION, path="model") -> "SwingTwistLimit":
        """The fitted limit that :meth:`to_dict` gave ``doc``; every field
        is checked (``path`` names the document in errors).

        Raises
        ------
        ModelFileError
            A missing field, or one of the wrong type, shape or range.
        """
        params = _typed(_field(doc, "params", path), (dict,), "params", path, "an object")
        axis = _array(_field(params, "axis", path, "params."), (3,), "params.axis", path, "3 numbers (the twist axis)")
        shape = _field(params, "shape", path, "params.")
        if shape not in ("cone", "ellipse"):
            raise ModelFileError(f"{path}: field `params.shape` is {shape!r}; expected 'cone' or 'ellipse'.")
        margin = _typed(_field(params, "margin", path, "params."), (int, float), "params.margin", path,
                        "a number of degrees >= 0")
        recall = params.get("recall")
        if recall is not None:
            _typed(recall, (int, float), "params.recall", path, "a number in (0, 1] or null")
        centre = _array(_field(doc, "centre", path), (4,), "centre", path, "a unit quaternion (x, y, z, w)")
        frame = _array(_field(doc, "swing_frame", path), (2, 3), "swing_frame", path, "two 3-vectors")
        a, b = _degrees_pair(doc, "swing_limits_deg", path, "two half-angles in degrees")
        lo, hi = _degrees_pair(doc, "twist_range_deg", path, "[min, max] in degrees")
        n_input = _typed(_field(doc, "n_input", path), (int,), "n_input", path, "an integer")
        if abs(np.linalg.norm(axis) - 1) > 1e-9 or abs(np.linalg.norm(centre) - 1) > 1e-9:
            raise ModelFileError(f"{path}: fields `params.axis` and `centre` must have unit length (within 1e-9).")
        basis = np.vstack([axis, frame])
        if np.abs(basis @ basis.T - np.eye(3)).max() > 1e-9:
            raise ModelFileError(f"{path}: field `swing_frame` must hold two unit vectors perpendicular to each other "
                                 "and to `params.axis` (within 1e-9).")
        if not ((a > 0 and b > 0 or a == b == 0) and lo <= hi <= lo + 360):
            raise ModelFileError(f"{path}: fields `swing_limits_deg` {[a, b]} and `twist_range_deg` {[lo, hi]} must "
                                 "hold two half-angles > 0 (or both 0) and a twist range [min, max] no wider than 360 "
                                 "degrees.")
        try:
            model = cls(tuple(float(v) for v in axis), shape=shape, margin=float(margin), recall=recall)
            _check_margin(model.margin)
            if recall is not None:
                check_float(recall, "params.recall", 0.0, 1.0, lo_open=True)
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        model.axis_, model.centre_, model.swing_frame_ = axis, centre, frame
        model.swing_limits_ = np.array([a, b])
        model.twist_range_ = np.array([lo, hi])
        model.n_input_, model.samples_, model._source = n_input, None, None
        model.calibration_ = _calibration_field(doc)
        return model


# -- Euler channels ---------------------------------------------------------------------


def _check_order(order):
    if not (isinstance(order, str) and len(order) == 3 and sorted(order) == ["X", "Y", "Z"]):
        raise InvalidParameterError(
            f"Expected order as the three rotation axes in the joint's channel order, in upper case (intrinsic, "
            f"as BVH composes them: 'ZYX' for Zrotation Yrotation Xrotation), got {order!r}."
        )
    return order


def _euler(q, order):
    """Intrinsic Euler angles (radians, (n, 3), channels in ``order``) of
    unit quaternions: scipy's solution (middle angle in [-pi/2, pi/2])."""
    with warnings.catch_warnings():
        # At gimbal lock scipy sets the third angle to 0 and warns; that
        # split is used (see EulerBoxLimit's note on gimbal lock).
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_quat(q).as_euler(order)


def _twin(t):
    """The other Tait-Bryan solution of the same rotation: ``(a + pi, pi -
    b, c + pi)`` (any order of three distinct axes)."""
    return np.column_stack([t[:, 0] + np.pi, np.pi - t[:, 1], t[:, 2] + np.pi])


def _nearest_solution(t, target):
    """Of each row's two Euler solutions, each channel unwrapped to within
    pi of ``target``, the one nearer to it (sum of squared channel
    differences)."""
    a = target + _wrap(t - target)
    b = target + _wrap(_twin(t) - target)
    da = ((a - target) ** 2).sum(axis=1)
    db = ((b - target) ** 2).sum(axis=1)
    return np.where((db < da)[:, None], b, a)


def _as_angles(deg, order):
    try:
        arr = np.asarray(deg, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"Expected deg as an (n, 3) array of numbers (Euler angles in degrees, one column "
                                    f"per channel of order {order!r}), got {type(deg).__name__}.") from None
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise InvalidParameterError(f"Expected deg of shape (n, 3) with n >= 1 (Euler angles in degrees, one column "
                                    f"per channel of order {order!r}), got shape {arr.shape}.")
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise InvalidParameterError(f"deg row {i} is {arr[i].tolist()}: it contains NaN or infinity; expected finite "
                                    "angles in degrees. Remove or repair that row.")
    return arr


@register_model
class EulerBoxLimit(SavedModel, BaseEstimator):
    """A minimum and maximum per Euler channel, in the joint's own channel
    order: Blender's *Limit Rotation* constraint, fitted to recorded
    orientations.

    Angles are intrinsic in ``order``, as BVH composes its channels
    (``Zrotation Yrotation Xrotation`` is scipy's ``Rotation.from_euler(
    "ZYX", [z, y, x], degrees=True)``). A rotation has two Euler solutions
    (``(a, b, c)`` and ``(a + 180, 180 - b, c + 180)``) and every channel is
    periodic; a query is valid when either solution, each channel taken on
    the circle, lies in the box ``[low_deg_ - margin, high_deg_ + margin]``.
    Quaternions are scalar-last ``(x, y, z, w)`` unless
    ``scalar_first=True``; ``Rotation`` objects are accepted.

    Near gimbal lock (the middle channel at +-90 degrees) only the sum or
    difference of the first and third channels is set by the rotation;
    scipy's split is used, so a rotation there may be judged outside while
    another split of it lies inside, and ``correct``'s output may then fail
    ``is_valid``.

    Parameters
    ----------
    order : str, default="ZYX"
        The joint's rotation channels in file order, upper case: a
        permutation of ``"XYZ"``.
    margin : float, default=0.0
        Degrees added to both ends of every channel's range.
        :meth:`calibrate` chooses it from held-out data.

    Attributes
    ----------
    order_ : str
        The channel order the box was fitted in (``order`` at ``fit``).
    mean_deg_ : ndarray of shape (3,)
        Each channel's circular mean of the training angles, degrees, in
        the turn of the reference the solutions were chosen by (see
        :meth:`fit` and :meth:`fit_angles`).
    low_deg_, high_deg_ : ndarray of shape (3,)
        Each channel's smallest and largest training angle, unwrapped
        around its mean (so either may lie beyond +-180), before
        ``margin``. The training rows' solution is the one nearest to the
        mean.
    angles_ : ndarray of shape (n, 3) or None
        The training rows' angles as fitted (degrees); None for a model
        read from a file.
    n_input_ : int
        Rows passed to ``fit`` or ``fit_angles``.
    calibration_ : dict or None
        What :meth:`calibrate` measured.

    See Also
    --------
    SwingTwistLimit : a swing cone or ellipse plus a twist range.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from jointsom.limits import EulerBoxLimit
    >>> rng = np.random.default_rng(0)
    >>> deg = np.column_stack([rng.uniform(170, 200, 300), rng.uniform(-10, 30, 300), rng.uniform(-5, 5, 300)])
    >>> box = EulerBoxLimit("ZYX").fit_angles(deg)     # Z across 180 degrees
    >>> [round(float(v)) for v in box.low_deg_], [round(float(v)) for v in box.high_deg_]
    ([170, -10, -5], [200, 30, 5])
    >>> q = Rotation.from_euler("ZYX", [185, 45, 0], degrees=True)   # Y 15 degrees above its range
    >>> round(float(box.outside_deg(q)), 1)
    15.0
    >>> np.round(Rotation.from_quat(box.correct(q)).as_euler("ZYX", degrees=True)) % 360
    array([185.,  30.,   0.])
    """

    def __init__(self, order="ZYX", *, margin=0.0):
        self.order = order
        self.margin = margin

    # -- fitting ----------------------------------------------------------------------
    def fit(self, q, y=None, *, scalar_first: bool = False):
        """Fit the box to valid orientations ``q`` (scalar-last unless
        ``scalar_first``; or a ``Rotation``). Returns ``self``.

        Each row's Euler solution is the one nearest to the Euler angles of
        the mean rotation; then each channel's circular mean is taken, the
        solutions are chosen again nearest to it, and each channel's range
        is their minimum and maximum unwrapped around it."""
        order = _check_order(self.order)
        _check_margin(self.margin)
        data, _ = as_quats(q, scalar_first=scalar_first)
        data = np.array(data)
        ref = _euler(_chordal_mean(data)[None], order)[0]
        self._fit_triples(_euler(data, order), ref, ("q", data))
        return self

    def fit_angles(self, deg, y=None):
        """Fit the box to Euler angles in degrees, shape (n, 3), one column
        per channel of ``order`` (a BVH joint's rotation channels as
        recorded). Each row's solution is the one nearest to the channels'
        circular means of the angles as given, each mean taken in the turn
        (multiple of 360 degrees) nearest to the channel's median, so that
        the box reads like the recording (170 to 200, not -190 to -160);
        otherwise as :meth:`fit`. Returns ``self``."""
        order = _check_order(self.order)
        _check_margin(self.margin)
        angles = np.array(_as_angles(deg, order))
        rad = np.radians(angles)
        ref = np.arctan2(np.sin(rad).mean(axis=0), np.cos(rad).mean(axis=0))
        med = np.median(rad, axis=0)
        ref = med + _wrap(ref - med)
        self._fit_triples(rad, ref, ("angles", angles))
        return self

    def _fit_triples(self, t, ref, source):
        self.order_ = self.order
        chosen = _nearest_solution(t, ref)
        mean = np.arctan2(np.sin(chosen).mean(axis=0), np.cos(chosen).mean(axis=0))
        mean = ref + _wrap(mean - ref)  # in the reference's turn
        chosen = _nearest_solution(chosen, mean)
        self.mean_deg_ = np.degrees(mean)
        self.low_deg_ = np.degrees(chosen.min(axis=0))
        self.high_deg_ = np.degrees(chosen.max(axis=0))
        self.angles_ = np.degrees(chosen)
        self.n_input_ = len(t)
        self.calibration_ = None
        self._source = source

    def calibrate(self, recall=0.99, *, groups=None, folds=5):
        """Choose ``margin`` (degrees) so that a fraction ``recall`` of
        held-out training rows is accepted, and return ``self``: the
        protocol of :meth:`SwingTwistLimit.calibrate` (``groups``, one label
        per row given to ``fit``, or ``folds`` contiguous blocks; each part
        held out from a box refitted the same way on the rest; ``margin`` the
        ``recall`` quantile of the held-out rows' degrees outside). Results
        are in ``calibration_``."""
        self._check_fitted("low_deg_")
        kind, data = self._source or (None, None)
        params = {**self.get_params(), "margin": 0.0}

        def held_out_margins(held):
            box = EulerBoxLimit(**params)
            if kind == "q":
                return box.fit(data[~held]).margin_needed(data[held])
            # Angles as given: the held-out rows are measured as triples
            # (with their twin solution), not via a round trip to rotations.
            box.fit_angles(data[~held])
            return np.maximum(np.degrees(box._worst(np.radians(data[held]), 0.0)[1]), 0.0)

        return _calibrate(self, recall, groups, folds, held_out_margins)

    # -- the geometry -----------------------------------------------------------------
    def _box(self, margin):
        """(centre, half-width) of each channel's range widened by
        ``margin``, radians."""
        lo, hi = np.asarray(self.low_deg_, float), np.asarray(self.high_deg_, float)
        return np.radians((lo + hi) / 2), np.radians((hi - lo) / 2 + margin)

    def _worst(self, t, margin):
        """For Euler triples ``t`` (radians): of each row's two solutions,
        each channel taken on the circle, the one with the smaller worst
        channel excess over the box widened by ``margin``; that excess
        (radians, negative inside); the box's channel centres and
        half-widths."""
        centre, half = self._box(margin)
        best = worst = None
        for sol in (t, _twin(t)):
            sol = centre + _wrap(sol - centre)
            w = (np.abs(sol - centre) - half).max(axis=1)
            if best is None:
                best, worst = sol, w
            else:
                take = w < worst
                best = np.where(take[:, None], sol, best)
                worst = np.where(take, w, worst)
        return best, worst, centre, half

    def _excess(self, q, scalar_first, margin=None):
        """Rows, and :meth:`_worst` of their Euler angles."""
        self._check_fitted("low_deg_")
        margin = _check_margin(self.margin) if margin is None else margin
        arr, single = as_quats(q, scalar_first=scalar_first)
        return (arr, single, *self._worst(_euler(arr, self.order_), margin))

    # -- queries ----------------------------------------------------------------------
    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each orientation has an Euler solution inside the box
        (widened by ``margin``, within ``LIMIT_TOL``)."""
        _, single, _, worst, _, _ = self._excess(q, scalar_first)
        return output_rows(worst <= LIMIT_TOL, single)

    def correct(self, q, *, scalar_first: bool = False):
        """Valid orientations unchanged (bit for bit); the others with each
        channel of their solution nearest to the box clamped into its range
        (Blender's Limit Rotation) and recomposed, in the input's
        hemisphere. Scalar-last ``(x, y, z, w)`` in and out unless
        ``scalar_first``."""
        arr, single, best, worst, centre, half = self._excess(q, scalar_first)
        bad = worst > LIMIT_TOL
        out = arr.copy()
        if bad.any():
            clamped = centre + np.clip(best[bad] - centre, -half, half)
            fixed = Rotation.from_euler(self.order_, clamped).as_quat()
            out[bad] = _same_hemisphere(np.ascontiguousarray(fixed), arr[bad])
        return output_quats(out, single, scalar_first)

    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Euler-angle degrees (or radians) beyond the worst channel,
        negative inside: the distance to the nearest face of the box in
        channel space (Chebyshev), of the solution nearer to the box. An
        angle in channel space, not a rotation angle: near gimbal lock a
        small rotation can move the first and third channels far."""
        _, single, _, worst, _, _ = self._excess(q, scalar_first)
        return output_rows(np.degrees(worst) if degrees else worst, single)

    def outside_deg(self, q, *, scalar_first: bool = False):
        """Euler-angle degrees outside the box, 0 inside:
        ``max(signed_distance(q, degrees=True), 0)``."""
        _, single, _, worst, _, _ = self._excess(q, scalar_first)
        return output_rows(np.maximum(np.degrees(worst), 0.0), single)

    def margin_needed(self, q, *, scalar_first: bool = False):
        """The smallest ``margin`` (degrees, >= 0) at which each orientation
        is valid, whatever ``margin`` is now: :meth:`outside_deg` at margin
        0, what :meth:`calibrate` pools."""
        _, single, _, worst, _, _ = self._excess(q, scalar_first, margin=0.0)
        return output_rows(np.maximum(np.degrees(worst), 0.0), single)

    def limits_deg(self) -> dict:
        """The box as Blender's Limit Rotation takes it, margin included:
        ``{"order": order_, "low": (3 angles), "high": (3 angles)}`` in
        degrees, channels in ``order_``."""
        self._check_fitted("low_deg_")
        m = _check_margin(self.margin)
        return {"order": self.order_, "low": tuple(float(v) - m for v in self.low_deg_),
                "high": tuple(float(v) + m for v in self.high_deg_)}

    # -- files --------------------------------------------------------------------------


    def to_dict(self) -> dict:
        """The fitted box as a JSON-able dict (order, margin, each channel's
        mean, low and high, calibration); the body of its model file."""
        self._check_fitted("low_deg_")
        return {
            "params": {"order": self.order_, "margin": float(_check_margin(self.margin))},
            "mean_deg": [float(v) for v in self.mean_deg_],
            "low_deg": [float(v) for v in self.low_deg_],
            "high_deg": [float(v) for v in self.high_deg_],
            "n_input": int(self.n_input_),
            "calibration": self.calibration_,
        }

    @classmethod
    def from_dict(cls, doc, *, schema_version=MODEL_SCHEMA_VERSION, path="model") -> "EulerBoxLimit":
        """The fitted box that :meth:`to_dict` gave ``doc``; every field is
        checked (``path`` names the document in errors).

        Raises
        ------
        ModelFileError
            A missing field, or one of the wrong type, shape or range.
        """
        params = _typed(_field(doc, "params", path), (dict,), "params", path, "an object")
        order = _field(params, "order", path, "params.")
        margin = _typed(_field(params, "margin", path, "params."), (int, float), "params.margin", path,
                        "a number of degrees >= 0")
        mean, low, high = (_array(_field(doc, k, path), (3,), k, path, "3 angles in degrees, one per channel")
                           for k in ("mean_deg", "low_deg", "high_deg"))
        n_input = _typed(_field(doc, "n_input", path), (int,), "n_input", path, "an integer")
        if not ((low <= high).all() and (high - low <= 360).all()):
            raise ModelFileError(f"{path}: fields `low_deg` {low.tolist()} and `high_deg` {high.tolist()} must give "
                                 "each channel a range [low, high] no wider than 360 degrees.")
        try:
            model = cls(_check_order(order), margin=float(_check_margin(margin)))
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        model.order_ = model.order
        model.mean_deg_, model.low_deg_, model.high_deg_ = mean, low, high
        model.angles_, model.n_input_, model._source = None, n_input, None
        model.calibration_ = _calibration_field(doc)
        return model
