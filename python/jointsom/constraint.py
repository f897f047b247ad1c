"""Exact joint constraints: the ideals that learned models are measured
against. Quaternions are scalar-last ``(x, y, z, w)`` unless
``scalar_first=True``; ``Rotation`` objects are accepted."""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_axis, as_quats, check_float, output_quats, output_rows
from .quat import X_AXIS

__all__ = [
    "ConeConstraint",
    "EllipticConeConstraint",
    "ConeMinusConeConstraint",
    "SwingTwistConstraint",
    "BOUNDARY_TOL",
]

#: Slack in radians on the boundary (see ``jointsom_core::constraint``).
BOUNDARY_TOL = _core.BOUNDARY_TOL


class ConeConstraint:
    """Lee's conic constraint: the limb (``axis`` rotated by ``q``) may be
    at most ``max_angle_deg`` from the rest ``axis``; twist is free.

    Parameters
    ----------
    max_angle_deg : float
        Half-angle of the cone in degrees, in [0, 180].
    axis : array_like of shape (3,), default=X_AXIS
        The rest direction of the limb (+x, the paper's).

    Examples
    --------
    >>> import jointsom as js
    >>> cone = js.ConeConstraint(90)
    >>> q = js.from_limb([-0.6, 0.8, 0.0])        # 127 degrees from +x
    >>> bool(cone.is_valid(q))
    False
    >>> round(float(cone.swing_angle(cone.correct(q))), 6)
    90.0
    """

    def __init__(self, max_angle_deg, axis=X_AXIS):
        self.max_angle_deg = max_angle_deg
        self.axis = axis
        self._cone = _core.Cone(
            as_axis(axis), np.radians(check_float(max_angle_deg, "max_angle_deg", 0.0, 180.0))
        )

    def __repr__(self):
        return f"ConeConstraint(max_angle_deg={self.max_angle_deg!r}, axis={tuple(self.axis)!r})"

    def swing_angle(self, q, *, degrees: bool = True, scalar_first: bool = False):
        """Angle between the rest axis and the limb (degrees by default)."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        a = self._cone.swing_angle(arr)
        return output_rows(np.degrees(a) if degrees else a, single)

    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each limb is inside the cone (within ``BOUNDARY_TOL``)."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_rows(self._cone.is_valid(arr), single)

    def correct(self, q, *, scalar_first: bool = False):
        """The nearest valid orientation: valid rows come back unchanged;
        invalid ones have their swing clamped to the range about the same
        swing axis, keeping their twist and their hemisphere."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(self._cone.correct(arr), single, scalar_first)


class _ExactConstraint:
    """Shared array plumbing of the exact constraints below."""

    _inner = None

    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each orientation is valid (scalar-last ``q`` unless
        ``scalar_first``)."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_rows(self._inner.is_valid(arr), single)

    def correct(self, q, *, scalar_first: bool = False):
        """The nearest valid orientation by rotation angle; valid rows come
        back unchanged (bit for bit). Scalar-last unless ``scalar_first``."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(self._inner.correct(arr), single, scalar_first)

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.__dict__.items() if not k.startswith("_"))
        return f"{type(self).__name__}({args})"


class _SwingRegionConstraint(_ExactConstraint):
    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Rotation-angle distance to the region's boundary (radians, or
        degrees), negative inside: the angle the limb must swing to reach
        the boundary."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        d = self._inner.signed_distance(arr)
        return output_rows(np.degrees(d) if degrees else d, single)


class EllipticConeConstraint(_SwingRegionConstraint):
    """An elliptic swing cone: half-angle ``a_deg`` towards ``toward`` and
    ``b_deg`` towards ``axis x toward``, measured as swing angles from the
    rest ``axis``; twist free. The nearest valid orientation moves the limb
    along the shortest arc to the nearest point of the region (found by a
    dense scan refined by golden-section search).

    Parameters
    ----------
    a_deg, b_deg : float
        Half-angles in degrees, in (0, 180).
    axis : array_like of shape (3,), default=X_AXIS
        Rest direction of the limb (+x).
    toward : array_like of shape (3,), default=(0.0, 1.0, 0.0)
        Any direction not parallel to ``axis``; its perpendicular part is
        the direction of ``a_deg`` (+y).

    Examples
    --------
    >>> import jointsom as js
    >>> ellipse = js.EllipticConeConstraint(90, 45)     # wide towards +y, narrow towards +z
    >>> toward_y = js.from_limb([0.6, 0.8, 0.0])        # 53 degrees towards +y
    >>> toward_z = js.from_limb([0.6, 0.0, 0.8])        # 53 degrees towards +z
    >>> ellipse.is_valid([toward_y, toward_z]).tolist()
    [True, False]
    >>> bool(ellipse.is_valid(ellipse.correct(toward_z)))
    True
    """

    def __init__(self, a_deg, b_deg, axis=X_AXIS, toward=(0.0, 1.0, 0.0)):
        self.a_deg, self.b_deg, self.axis, self.toward = a_deg, b_deg, axis, toward
        a = np.radians(check_float(a_deg, "a_deg", 0.0, 180.0, lo_open=True, hi_open=True))
        b = np.radians(check_float(b_deg, "b_deg", 0.0, 180.0, lo_open=True, hi_open=True))
        self._inner = _core.EllipticCone(as_axis(axis), as_axis(toward, "toward"), a, b)


class ConeMinusConeConstraint(_SwingRegionConstraint):
    """A non-convex swing region: limbs within ``max_angle_deg`` of the rest
    ``axis``, minus those strictly within ``hole_angle_deg`` of
    ``hole_center`` (a kidney shape when the hole bites into the edge);
    twist free. The nearest valid orientation is exact (closest point on the
    boundary arcs, or a corner where the circles cross).

    Parameters
    ----------
    max_angle_deg : float
        Half-angle of the outer cone in degrees, in [0, 180].
    hole_center : array_like of shape (3,)
        Direction of the hole's centre.
    hole_angle_deg : float
        Half-angle of the hole in degrees, in [0, 180].
    axis : array_like of shape (3,), default=X_AXIS
        Rest direction of the limb (+x).

    Examples
    --------
    >>> import jointsom as js
    >>> kidney = js.ConeMinusConeConstraint.kidney()    # 80 degrees about +x, a bite towards +y
    >>> kidney.is_valid(js.from_limb([[0.6, 0.0, 0.8], [0.28, 0.96, 0.0]])).tolist()
    [True, False]
    >>> round(float(kidney.signed_distance(js.from_limb([1.0, 0.0, 0.0]), degrees=True)))
    -35
    """

    def __init__(self, max_angle_deg, hole_center, hole_angle_deg, axis=X_AXIS):
        self.max_angle_deg, self.hole_center, self.hole_angle_deg, self.axis = (
            max_angle_deg, hole_center, hole_angle_deg, axis)
        r = np.radians(check_float(max_angle_deg, "max_angle_deg", 0.0, 180.0))
        h = np.radians(check_float(hole_angle_deg, "hole_angle_deg", 0.0, 180.0))
        self._inner = _core.ConeMinusCone(as_axis(axis), r, as_axis(hole_center, "hole_center"), h)

    @classmethod
    def kidney(cls, axis=X_AXIS):
        """The project's standard kidney: an 80-degree cone about +x minus
        the 35-degree cone about the direction 70 degrees towards +y."""
        c = (float(np.cos(np.radians(70))), float(np.sin(np.radians(70))), 0.0)
        return cls(80.0, c, 35.0, axis=axis)


class SwingTwistConstraint(_ExactConstraint):
    """Swing plus twist (Lee's conic and axial constraints): the limb within
    ``max_swing_deg`` of ``axis`` and the twist about it (swing-twist split
    about ``axis``) within ``[twist_min_deg, twist_max_deg]``. The valid set
    is three-dimensional. ``correct`` finds the nearest valid orientation by
    rotation angle numerically (closed-form best twist per swing, searched
    over swings); :meth:`clamp_separately` is the engine-style clamp.

    Parameters
    ----------
    max_swing_deg : float
        Largest swing of the limb from ``axis``, degrees in [0, 180].
    twist_min_deg, twist_max_deg : float
        The twist range about ``axis``, degrees in [-180, 180].
    axis : array_like of shape (3,), default=X_AXIS
        Rest direction of the limb (+x).

    Examples
    --------
    >>> import jointsom as js
    >>> limit = js.SwingTwistConstraint(80, -40, 40)
    >>> twist = [0.5, 0.0, 0.0, 0.75 ** 0.5]                  # 60 degrees about +x
    >>> q = js.multiply(js.from_limb([0.6, 0.8, 0.0]), twist)  # swing 53, then the twist
    >>> [round(float(a)) for a in limit.angles(q)], bool(limit.is_valid(q))
    ([53, 60], False)
    >>> fixed = limit.correct(q)                               # the nearest valid rotation
    >>> bool(limit.is_valid(fixed)), round(float(limit.angles(fixed)[1]))
    (True, 40)
    """

    def __init__(self, max_swing_deg, twist_min_deg, twist_max_deg, axis=X_AXIS):
        self.max_swing_deg, self.twist_min_deg, self.twist_max_deg, self.axis = (
            max_swing_deg, twist_min_deg, twist_max_deg, axis)
        s = np.radians(check_float(max_swing_deg, "max_swing_deg", 0.0, 180.0))
        t0 = np.radians(check_float(twist_min_deg, "twist_min_deg", -180.0, 180.0))
        t1 = np.radians(check_float(twist_max_deg, "twist_max_deg", -180.0, 180.0))
        self._inner = _core.SwingTwist(as_axis(axis), s, t0, t1)

    def angles(self, q, *, degrees: bool = True, scalar_first: bool = False):
        """(swing angle, twist angle) per orientation, degrees by default."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        s, t = self._inner.angles(arr)
        if degrees:
            s, t = np.degrees(s), np.degrees(t)
        return output_rows(s, single), output_rows(t, single)

    def clamp_separately(self, q, *, scalar_first: bool = False):
        """Clamp swing and twist independently (what engine joint limits
        do); not always the nearest valid orientation."""
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(self._inner.clamp_separately(arr), single, scalar_first)
