"""A hinge joint learned from recorded rotations: a knee or an elbow that
turns about one axis, limited to the range of hinge angles seen.

The hinge angle of a rotation is its twist angle about the hinge axis (the
swing-twist split, :func:`jointsom.quat.swing_twist`), in ``(-pi, pi]``;
its off-axis angle is the swing's. The math runs in the Rust core
(``jointsom_core::hinge``, exposed as ``jointsom._core.HingeJoint``).
Quaternions are **scalar-last** ``(x, y, z, w)`` as in
``scipy.spatial.transform.Rotation`` unless ``scalar_first=True``;
``Rotation`` objects are accepted.
"""

from __future__ import annotations

import math

import numpy as np

from . import _core
from ._schema import MODEL_SCHEMA_VERSION
from ._schema import array as _array
from ._schema import field as _field
from ._schema import typed as _typed
from ._validation import as_axis, as_quats, check_float, check_int, output_quats, output_rows
from .base import BaseEstimator
from .errors import InvalidParameterError, InvalidQuaternionError, ModelFileError, NotFittedError
from .io import SavedModel, register_model

__all__ = ["HingeConstraint", "Z_AXIS"]

#: DeepMimic's hinge axis: its revolute joints turn about their local z.
Z_AXIS = (0.0, 0.0, 1.0)

_TAU = 2.0 * math.pi


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped into ``[-pi, pi)``; those already there are
    kept as they are (the wrapping rounds)."""
    a = np.asarray(a, dtype=np.float64)
    return np.where((a >= -math.pi) & (a < math.pi), a, (a + math.pi) % _TAU - math.pi)


def _smallest_arc(angles: np.ndarray) -> tuple[float, float]:
    """``(lo, hi)`` in radians: the smallest arc of the circle holding every
    angle, the complement of the largest gap between neighbouring angles
    (on ties the arc that does not cross the half turn, then the first).
    ``lo`` is one of the angles and ``hi`` another plus ``0`` or ``2 pi``,
    shifted together by a whole turn when needed so that the arc's middle
    lies in ``(-pi, pi]``: a range across +-180 degrees is one interval
    (``lo`` may be below ``-pi``, ``hi`` above ``pi``)."""
    a = np.sort(_wrap(angles))
    # The gap from the last angle round to the first, then the inner gaps.
    gaps = np.concatenate([[a[0] + _TAU - a[-1]], np.diff(a)])
    j = int(np.argmax(gaps))
    if j == 0:
        lo, hi = float(a[0]), float(a[-1])
    else:
        lo, hi = float(a[j]), float(a[j - 1]) + _TAU
    if (lo + hi) / 2 > math.pi:
        lo, hi = lo - _TAU, hi - _TAU
    return lo, hi


def _hinge_rotations(axis, angles) -> np.ndarray:
    """The rotations about the unit ``axis`` by ``angles`` (radians), (n, 4)
    scalar-last."""
    half = np.asarray(angles, dtype=np.float64) / 2
    s = np.sin(half)
    return np.ascontiguousarray(np.column_stack([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(half)]))


@register_model
class HingeConstraint(SavedModel, BaseEstimator):
    """A hinge joint (knee, elbow) learned from its rotations: the range of
    hinge angles about ``axis``; ``is_valid``, ``correct``,
    ``signed_distance``.

    A rotation is valid when it lies at most ``off_axis_tol`` off the axis
    and its hinge angle (the twist about the axis) is in
    ``[lo_ - margin, hi_ + margin]`` on the circle.

    Quaternions are scalar-last ``(x, y, z, w)`` (scipy's order) in every
    method unless ``scalar_first=True``; ``Rotation`` objects are accepted.

    Parameters
    ----------
    axis : array_like of shape (3,), default=(0, 0, 1)
        The hinge axis in the joint's frame (normalised). DeepMimic's
        revolute joints turn about their local z (its ``cKinTree``:
        ``RotateMat(tVector(0, 0, 1, 0), theta)``).
    margin : float, default=0.0
        Degrees added at both ends of the learned range; :meth:`calibrate`
        chooses it from held-out parts of the data.
    off_axis_tol : float, default=1.0
        Degrees. How far off the axis a valid rotation may be (recorded or
        computed hinge rotations are not always exactly on it). Training
        rotations beyond it are invalid; ``off_axis_max_`` says how far off
        the training data was.

    Attributes
    ----------
    status_ : str
        ``"learned"``.
    axis_ : ndarray of shape (3,)
        The unit hinge axis the angles are measured about.
    lo_, hi_ : float
        The learned range in degrees, before the margin: the smallest arc
        of the circle holding every training angle (the complement of the
        largest gap between them), so a range across +-180 degrees is one
        interval: ``lo_`` may be below -180 or ``hi_`` above 180, the
        range's middle is in (-180, 180].
    n_input_ : int
        Training rotations (or angles).
    off_axis_max_ : float
        Largest off-axis angle of the training rotations, degrees (0 when
        fitted from angles).
    angles_ : ndarray or None
        The training hinge angles (radians), which :meth:`calibrate` holds
        out; not stored in model files (None after loading one).
    n_features_in_ : int
        4.
    calibration_ : dict or None
        What :meth:`calibrate` measured.

    Examples
    --------
    >>> import numpy as np
    >>> from jointsom.hinge import HingeConstraint
    >>> knee = HingeConstraint().fit(angles=np.radians([-120.0, -60.0, -5.0]))
    >>> round(knee.lo_, 9), round(knee.hi_, 9)          # degrees
    (-120.0, -5.0)
    >>> half = np.radians([-90.0, 10.0]) / 2               # two turns about +z
    >>> q = np.column_stack([0 * half, 0 * half, np.sin(half), np.cos(half)])
    >>> knee.is_valid(q).tolist()
    [True, False]
    >>> np.round(knee.signed_distance(q, degrees=True), 6).tolist()
    [-30.0, 15.0]
    >>> np.round(knee.hinge_angle(knee.correct(q), degrees=True), 6).tolist()
    [-90.0, -5.0]
    """

    def __init__(self, axis=Z_AXIS, *, margin=0.0, off_axis_tol=1.0):
        self.axis = axis
        self.margin = margin
        self.off_axis_tol = off_axis_tol

    # -- fitting ---------------------------------------------------------------------
    def fit(self, q=None, *, angles=None, scalar_first: bool = False):
        """Learn the range from rotations ``q`` (scalar-last unless
        ``scalar_first``; their hinge angles about ``axis``) or from hinge
        ``angles`` (radians; exactly one of the two). Returns ``self``.

        Raises
        ------
        InvalidParameterError
            Both or neither of ``q`` and ``angles``, bad parameters.
        InvalidQuaternionError
            Bad rotations, or angles that are not a non-empty 1-D array of
            finite numbers.
        """
        check_float(self.margin, "margin", 0.0, None)
        check_float(self.off_axis_tol, "off_axis_tol", 0.0, 180.0)
        if (q is None) == (angles is None):
            raise InvalidParameterError("HingeConstraint.fit takes either rotations q or hinge angles (angles=, "
                                        "radians), exactly one of the two.")
        axis = np.asarray(as_axis(self.axis))
        if q is not None:
            arr, _ = as_quats(q, scalar_first=scalar_first)
            off, a = _core.HingeJoint(tuple(axis), -math.pi, math.pi, math.pi).angles(arr)
            off_max = float(np.degrees(off.max()))
        else:
            a = _angles(angles)
            off_max = 0.0
        lo, hi = _smallest_arc(a)
        self.axis_ = axis
        self.angles_ = np.ascontiguousarray(a, dtype=np.float64)
        self.lo_, self.hi_ = float(np.degrees(lo)), float(np.degrees(hi))
        self.n_input_ = int(len(a))
        self.off_axis_max_ = off_max
        self.status_ = "learned"
        self.n_features_in_ = 4
        self.calibration_ = None
        self._inner = None
        return self

    def calibrate(self, recall=0.99, *, groups=None, folds=5):
        """Choose ``margin`` so that a fraction ``recall`` of held-out
        training angles is accepted, and return ``self``.

        As :meth:`jointsom.LearnedConstraint.calibrate`: the training
        angles are split into ``groups`` (one label per training row, for
        example the clip each frame came from; at least two labels) or else
        ``folds`` contiguous blocks in the order given; each part is held
        out in turn, the range learned from the rest, and the degrees each
        held-out angle lies outside that range (0 inside, measured on the
        circle by the core's hinge distance) are pooled. ``margin`` is
        their ``recall`` quantile (the next higher sample). Results are in
        ``calibration_``.

        Raises
        ------
        NotFittedError
            Not fitted, or loaded from a file (which keeps the range, not
            the training angles): refit to calibrate.
        """
        self._check_fitted("status_")
        if self.angles_ is None:
            raise NotFittedError("This HingeConstraint was loaded from a file, which keeps the learned range but not "
                                 "the training angles; calibrate needs them: fit it again on the data.")
        recall = check_float(recall, "recall", 0.0, 1.0, lo_open=True)
        n = len(self.angles_)
        if groups is None:
            folds = check_int(folds, "folds", 2, max(2, n))
            labels = np.arange(n) * folds // n
            split = f"{folds} contiguous blocks"
        else:
            labels = np.asarray(groups)
            if labels.shape != (n,):
                raise InvalidParameterError(f"groups has shape {labels.shape}; expected one label per row given to "
                                            f"fit ({n},).")
            if len(np.unique(labels)) < 2:
                raise InvalidParameterError("groups holds one label; calibration needs at least two parts to hold out.")
            split = "groups"
        axis = tuple(self.axis_)
        scores = []
        for g in np.unique(labels):
            held = labels == g
            if held.all() or not held.any():
                continue
            lo, hi = _smallest_arc(self.angles_[~held])
            part = _core.HingeJoint(axis, lo, hi, math.pi)
            d = part.signed_distance(_hinge_rotations(self.axis_, self.angles_[held]))
            scores.append(np.degrees(np.maximum(d, 0.0)))
        if not scores:
            raise InvalidParameterError("calibration needs at least two rows to hold out in turn.")
        s = np.concatenate(scores)
        self.margin = float(np.quantile(s, recall, method="higher"))
        self.calibration_ = {"recall": recall, "parts": len(scores), "split": split, "margin": self.margin,
                             "margin_deg": self.margin, "held_out": int(len(s))}
        self._inner = None
        return self

    # -- queries ---------------------------------------------------------------------
    def _fitted(self):
        """The core's hinge for the current margin and off-axis tolerance
        (rebuilt when either was changed after fitting)."""
        self._check_fitted("status_")
        key = (self.margin, self.off_axis_tol)
        if self._inner is None or self._inner_key != key:
            tol = check_float(self.off_axis_tol, "off_axis_tol", 0.0, 180.0)
            lo, hi = self.limits_deg()
            self._inner = _core.HingeJoint(tuple(self.axis_), math.radians(lo), math.radians(hi), math.radians(tol))
            self._inner_key = key
        return self._inner

    def limits_deg(self) -> tuple[float, float]:
        """The valid range of hinge angles, degrees, margin included:
        ``(lo_ - margin, hi_ + margin)``, or ``(-180, 180)`` when that
        covers the whole circle."""
        self._check_fitted("status_")
        margin = check_float(self.margin, "margin", 0.0, None)
        lo, hi = self.lo_ - margin, self.hi_ + margin
        if hi - lo >= 360.0:
            return -180.0, 180.0
        return lo, hi

    def hinge_angle(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """The hinge angle (the twist about ``axis_``) of each rotation, in
        ``(-pi, pi]`` (radians, or degrees with ``degrees=True``)."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        a = inner.angles(arr)[1]
        return output_rows(np.degrees(a) if degrees else a, single)

    def off_axis_angle(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """How far off the hinge axis each rotation is (the swing angle),
        in ``[0, pi]`` (radians, or degrees with ``degrees=True``)."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        a = inner.angles(arr)[0]
        return output_rows(np.degrees(a) if degrees else a, single)

    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each rotation is within ``off_axis_tol`` of the axis with
        its hinge angle in range (within the core's ``BOUNDARY_TOL``)."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_rows(inner.is_valid(arr), single)

    def correct(self, q, *, scalar_first: bool = False):
        """Valid rotations unchanged (bit for bit); an invalid one with its
        hinge angle clamped to the nearer end of the range (on the circle;
        one in range keeps it): the rotation about the axis by that angle,
        the nearest hinge rotation. A rotation within ``off_axis_tol`` of
        the axis keeps its off-axis part, so only its hinge angle moves.
        Results are in the input's hemisphere. Scalar-last ``(x, y, z, w)``
        in and out unless ``scalar_first``."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(inner.correct(arr), single, scalar_first)

    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Signed angle to the limit, negative inside (radians, or degrees
        with ``degrees=True``). Within ``off_axis_tol`` of the axis: the
        hinge angle's distance to the range on the circle (minus the angle
        to the nearer end inside, the angle past it outside), continuous
        across both ends. Farther off the axis: the rotation angle to the
        nearest hinge rotation of the range. Outside, it is always the
        angle from ``q`` to ``correct(q)``."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        d = inner.signed_distance(arr)
        return output_rows(np.degrees(d) if degrees else d, single)

    def outside_deg(self, q, *, scalar_first: bool = False):
        """Degrees outside the limit: 0 where :meth:`is_valid`, else
        ``signed_distance(q, degrees=True)`` (positive)."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        d = np.degrees(inner.signed_distance(arr))
        return output_rows(np.where(inner.is_valid(arr), 0.0, np.maximum(d, 0.0)), single)

    # -- files -----------------------------------------------------------------------


    def to_dict(self) -> dict:
        """The fitted hinge as a JSON-able dict: status, parameters (axis,
        margin and off-axis tolerance in degrees), the learned range
        (degrees), the number of training rows, how far off the axis they
        were, and the calibration. :meth:`from_dict` reads it back exactly
        (the training angles are not kept)."""
        self._check_fitted("status_")
        return {
            "status": self.status_,
            "params": {"axis": [float(v) for v in self.axis_], "margin": float(self.margin),
                       "off_axis_tol": float(self.off_axis_tol)},
            "lo": float(self.lo_),
            "hi": float(self.hi_),
            "n_input": int(self.n_input_),
            "off_axis_max": float(self.off_axis_max_),
            "calibration": self.calibration_,
        }

    @classmethod
    def from_dict(cls, doc, *, schema_version=MODEL_SCHEMA_VERSION, path="model") -> "HingeConstraint":
        """The fitted hinge that :meth:`to_dict` gave ``doc``; every field is
        checked.

        Raises
        ------
        ModelFileError
            A missing field, or one of the wrong type or range.
        """
        status = _field(doc, "status", path)
        if status != "learned":
            raise ModelFileError(f"{path}: field `status` is {status!r}; expected 'learned'.")
        params = _typed(_field(doc, "params", path), (dict,), "params", path, "an object")
        axis = _array(_field(params, "axis", path, "params."), (3,), "params.axis", path, "3 numbers (the hinge axis)")
        num = {}
        for where, d, k in (("params.", params, "margin"), ("params.", params, "off_axis_tol"), ("", doc, "lo"),
                            ("", doc, "hi"), ("", doc, "off_axis_max")):
            v = _typed(_field(d, k, path, where), (int, float), f"{where}{k}", path, "a number (degrees)")
            if not math.isfinite(v):
                raise ModelFileError(f"{path}: field `{where}{k}` is {v!r}; expected a finite number (degrees).")
            num[k] = float(v)
        n_input = _typed(_field(doc, "n_input", path), (int,), "n_input", path, "an integer")
        if n_input < 1:
            raise ModelFileError(f"{path}: field `n_input` is {n_input}; expected at least 1 training row.")
        lo, hi = num["lo"], num["hi"]
        # (The middle is in (-180, 180] up to the rounding of the conversion to degrees.)
        if not (-360.0 <= lo <= hi <= 360.0 and hi - lo <= 360.0 and abs(lo + hi) / 2 <= 180.0 + 1e-9):
            raise ModelFileError(f"{path}: fields `lo` and `hi` are {lo!r} and {hi!r}; expected a range of hinge "
                                 "angles in degrees, lo <= hi <= lo + 360, its middle in (-180, 180].")
        try:
            model = cls(axis=tuple(float(v) for v in axis), margin=num["margin"], off_axis_tol=num["off_axis_tol"])
            as_axis(model.axis, "params.axis")
            if abs(float(np.linalg.norm(axis)) - 1.0) > 1e-9:
                raise ModelFileError(f"{path}: field `params.axis` is {axis.tolist()!r}; expected a unit vector (the "
                                     "file stores the normalised axis).")
            # The stored unit axis itself (normalising it again could change its last bits).
            model.axis_ = axis
            model.lo_, model.hi_ = lo, hi
            model.n_input_ = n_input
            model.off_axis_max_ = num["off_axis_max"]
            model.status_ = "learned"
            model.n_features_in_ = 4
            model.angles_ = None
            cal = doc.get("calibration")
            model.calibration_ = cal if isinstance(cal, dict) else None
            model._inner = None
            model._fitted()
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        return model


def _angles(angles) -> np.ndarray:
    """Hinge angles given to ``fit``: a non-empty 1-D array of finite
    numbers (radians)."""
    if isinstance(angles, (str, bytes)):
        raise InvalidQuaternionError(f"Expected angles as numbers (radians), got a {type(angles).__name__}.")
    try:
        a = np.asarray(angles, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidQuaternionError("Expected angles as a 1-D array of numbers (radians).") from None
    if a.ndim != 1 or len(a) == 0:
        raise InvalidQuaternionError(f"Expected angles as a non-empty 1-D array (radians), got shape {a.shape}.")
    if not np.isfinite(a).all():
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise InvalidQuaternionError(f"angles[{i}] is {a[i]!r}; expected finite numbers (radians).")
    return a
