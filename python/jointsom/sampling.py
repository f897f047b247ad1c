"""Synthetic orientations: the paper's training and test data.

All samplers return quaternions **scalar-last** ``(x, y, z, w)`` (scipy's
order) and take ``rng``: None, an int seed, a ``SeedSequence`` or a
``numpy.random.Generator`` (``numpy.random.default_rng`` semantics).
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_axis, check_float, check_int, rng_from
from .quat import X_AXIS

__all__ = ["sample_cone", "sample_cone_directions", "sample_sphere_directions", "sample_sphere"]


def _frame(axis):
    """A rotation matrix whose first column is ``axis``."""
    a = np.asarray(axis, dtype=float)
    helper = np.eye(3)[np.argmin(np.abs(a))]
    b = np.cross(a, helper)
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    return np.column_stack([a, b, c])


def _band(n, cos_lo, cos_hi, rng):
    """n directions about +x, uniform by area with cos(angle) in [cos_lo, cos_hi]."""
    cx = rng.uniform(cos_lo, cos_hi, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    s = np.sqrt(np.clip(1.0 - cx * cx, 0.0, None))
    return np.column_stack([cx, s * np.cos(phi), s * np.sin(phi)])


def sample_cone_directions(n, max_angle_deg, rng=None, *, axis=X_AXIS, boundary_ratio=None, split=0.5):
    """Unit limb directions inside the cone of half-angle ``max_angle_deg``
    about ``axis``, uniform by area on the spherical cap.

    Parameters
    ----------
    n : int
        Number of directions (>= 1).
    max_angle_deg : float
        Cone half-angle in degrees, in [0, 180].
    rng : None, int, SeedSequence or Generator
    axis : array_like, shape (3,)
        The rest axis (default +x, the paper's).
    boundary_ratio : float or None
        The paper's Fig. 2(d) split: ``boundary_ratio`` patterns in the
        boundary band (angle in ``[split * R, R]``) per pattern in the
        central band (``[0, split * R]``), uniform by area within each band.
        ``None`` samples the whole cap uniformly.
    split : float
        Where the bands meet, as a fraction of the range (default 0.5).

    Returns
    -------
    ndarray, shape (n, 3)
        Shuffled, so any prefix has the same distribution.
    """
    n = check_int(n, "n", 1)
    r = np.radians(check_float(max_angle_deg, "max_angle_deg", 0.0, 180.0))
    gen = rng_from(rng)
    axis = as_axis(axis)
    if boundary_ratio is None:
        v = _band(n, np.cos(r), 1.0, gen)
    else:
        ratio = check_float(boundary_ratio, "boundary_ratio", 0.0, None)
        split = check_float(split, "split", 0.0, 1.0, lo_open=True, hi_open=True)
        n_boundary = int(round(n * ratio / (1.0 + ratio)))
        c_split = np.cos(split * r)
        v = np.concatenate([_band(n - n_boundary, c_split, 1.0, gen), _band(n_boundary, np.cos(r), c_split, gen)])
        v = v[gen.permutation(n)]
    return np.ascontiguousarray(v @ _frame(axis).T)


def sample_cone(n, max_angle_deg, rng=None, *, axis=X_AXIS, boundary_ratio=None, split=0.5):
    """The paper's training patterns: shortest-arc quaternions from ``axis``
    to limb directions drawn by :func:`sample_cone_directions` (same
    parameters). With the default +x axis every row has ``x == 0`` and
    ``w >= 0``: one hemisphere, as the paper requires.

    Returns
    -------
    ndarray, shape (n, 4)
        Scalar-last ``(x, y, z, w)``.
    """
    v = sample_cone_directions(n, max_angle_deg, rng, axis=axis, boundary_ratio=boundary_ratio, split=split)
    return _core.limbs_to_quat(v, as_axis(axis))


def sample_sphere_directions(n, rng=None, *, exclude=(-1.0, 0.0, 0.0), exclude_tol=1e-9):
    """Unit directions uniform over the whole sphere.

    Directions within ``exclude_tol`` of ``exclude`` (default the antipode of
    +x, where the shortest arc from +x is undefined) are redrawn; the set has
    measure zero, so the distribution is unchanged.
    """
    n = check_int(n, "n", 1)
    gen = rng_from(rng)
    ex = np.asarray(as_axis(exclude))
    out = np.empty((0, 3))
    while len(out) < n:
        v = gen.standard_normal((n - len(out), 3))
        norms = np.linalg.norm(v, axis=1)
        v = v[norms > 1e-12] / norms[norms > 1e-12, None]
        v = v[np.linalg.norm(v - ex, axis=1) > exclude_tol]
        out = np.concatenate([out, v])
    return np.ascontiguousarray(out)


def sample_sphere(n, rng=None, *, axis=X_AXIS):
    """The paper's test set: shortest-arc quaternions (scalar-last) from
    ``axis`` to directions uniform over the sphere, the antipode of
    ``axis`` excluded."""
    axis = as_axis(axis)
    v = sample_sphere_directions(n, rng, exclude=tuple(-c for c in axis))
    return _core.limbs_to_quat(v, axis)
