"""Exact joint constraints: the ideals that learned models are measured
against. Quaternions are scalar-last ``(x, y, z, w)`` unless
``scalar_first=True``; ``Rotation`` objects are accepted."""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_axis, as_quats, check_float, output_quats, output_rows
from .quat import X_AXIS

__all__ = ["ConeConstraint", "BOUNDARY_TOL"]

#: Slack in radians on the boundary (see ``jointsom_core::constraint``).
BOUNDARY_TOL = _core.BOUNDARY_TOL


class ConeConstraint:
    """Lee's conic constraint: the limb (``axis`` rotated by ``q``) may be
    at most ``max_angle_deg`` from the rest ``axis``; twist is free.

    Parameters
    ----------
    max_angle_deg : float
        Half-angle of the cone in degrees, in [0, 180].
    axis : array_like, shape (3,)
        The rest direction of the limb (default +x, the paper's).

    Examples
    --------
    >>> import jointsom as js
    >>> cone = js.ConeConstraint(90)
    >>> q = js.from_limb([-1.0, 1.0, 0.0])        # 135 degrees from +x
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
