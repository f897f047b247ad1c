"""Rotation math on unit quaternions, vectorised.

Convention: quaternions are **scalar-last** ``(x, y, z, w)``, as in
``scipy.spatial.transform.Rotation``; every function also takes
``scalar_first=True`` for ``(w, x, y, z)`` and accepts ``Rotation`` objects.
Products are Hamilton's, rotations active (``rotate(q, v)`` turns ``v``).
Inputs of shape ``(4,)`` give outputs without the leading axis. The math
itself runs in the Rust core (``jointsom._core``).
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_axis, as_quats, as_vectors, output_quats, output_rows

__all__ = [
    "multiply",
    "conjugate",
    "normalize",
    "canonical",
    "rotate",
    "angle_between",
    "limb",
    "from_limb",
    "swing_twist",
    "twist_angle",
    "align_hemisphere",
    "X_AXIS",
]

#: The paper's rest axis of the limb.
X_AXIS = (1.0, 0.0, 0.0)


def _pair(a, b, scalar_first):
    qa, sa = as_quats(a, scalar_first=scalar_first, name="a")
    qb, sb = as_quats(b, scalar_first=scalar_first, name="b")
    if len(qa) != len(qb):
        if len(qa) == 1:
            qa = np.ascontiguousarray(np.broadcast_to(qa, qb.shape))
        elif len(qb) == 1:
            qb = np.ascontiguousarray(np.broadcast_to(qb, qa.shape))
        else:
            raise _core.InvalidParameterError(
                f"Expected a and b with the same number of rows (or one row), got {len(qa)} and {len(qb)}."
            )
    return qa, qb, sa and sb


def multiply(a, b, *, scalar_first: bool = False) -> np.ndarray:
    """Hamilton product ``a * b``: the rotation ``b`` followed by ``a``.

    Parameters
    ----------
    a, b : array_like, shape (n, 4) or (4,), or Rotation
        Quaternions, scalar-last ``(x, y, z, w)`` unless ``scalar_first``.
        One row broadcasts against many.
    scalar_first : bool, default False
        Read and return ``(w, x, y, z)``.

    Returns
    -------
    ndarray, shape (n, 4) or (4,)
        Agrees with ``(Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()``
        up to sign.
    """
    qa, qb, single = _pair(a, b, scalar_first)
    return output_quats(_core.quat_multiply(qa, qb), single, scalar_first)


def conjugate(q, *, scalar_first: bool = False) -> np.ndarray:
    """The conjugate ``(-x, -y, -z, w)``: the inverse rotation.

    ``q`` is scalar-last ``(x, y, z, w)`` unless ``scalar_first``.
    """
    arr, single = as_quats(q, scalar_first=scalar_first)
    return output_quats(_core.quat_conjugate(arr), single, scalar_first)


def normalize(q, *, scalar_first: bool = False) -> np.ndarray:
    """Unit quaternions along each row (scalar-last unless ``scalar_first``).

    Raises
    ------
    InvalidQuaternionError
        For zero-norm or non-finite rows; nothing is returned then.
    """
    arr, single = as_quats(q, scalar_first=scalar_first, normalize=False)
    return output_quats(_core.quat_normalize(arr), single, scalar_first)


def canonical(q, *, scalar_first: bool = False) -> np.ndarray:
    """The representative of ``{q, -q}`` with ``w > 0`` (scipy's
    ``as_quat(canonical=True)`` rule when ``w == 0``). Scalar-last unless
    ``scalar_first``."""
    arr, single = as_quats(q, scalar_first=scalar_first)
    return output_quats(_core.quat_canonical(arr), single, scalar_first)


def rotate(q, v, *, scalar_first: bool = False) -> np.ndarray:
    """Rotate vectors ``v`` (shape (n, 3) or (3,)) by quaternions ``q``
    (scalar-last unless ``scalar_first``); one of either broadcasts.
    Agrees with ``Rotation.from_quat(q).apply(v)``."""
    arr, sq = as_quats(q, scalar_first=scalar_first)
    vec, sv = as_vectors(v, normalize=False)
    if len(arr) != len(vec):
        if len(arr) == 1:
            arr = np.ascontiguousarray(np.broadcast_to(arr, (len(vec), 4)))
        elif len(vec) == 1:
            vec = np.ascontiguousarray(np.broadcast_to(vec, (len(arr), 3)))
        else:
            raise _core.InvalidParameterError(
                f"Expected q and v with the same number of rows (or one row), got {len(arr)} and {len(vec)}."
            )
    return output_rows(_core.quat_rotate(arr, vec), sq and sv)


def angle_between(a, b, *, degrees: bool = False, scalar_first: bool = False):
    """The rotation angle taking ``a`` to ``b``, in ``[0, pi]`` (or degrees).

    Sign-invariant: ``angle_between(q, -q) == 0``. Equals
    ``(Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()``.
    Quaternions are scalar-last unless ``scalar_first``.
    """
    qa, qb, single = _pair(a, b, scalar_first)
    ang = _core.quat_angle_between(qa, qb)
    if degrees:
        ang = np.degrees(ang)
    return output_rows(ang, single)


def limb(q, axis=X_AXIS, *, scalar_first: bool = False) -> np.ndarray:
    """The limb direction: the rest ``axis`` (default +x) rotated by ``q``.

    ``q`` is scalar-last unless ``scalar_first``. Returns unit vectors,
    shape (n, 3) or (3,).
    """
    arr, single = as_quats(q, scalar_first=scalar_first)
    return output_rows(_core.quat_to_limbs(arr, as_axis(axis)), single)


def from_limb(v, axis=X_AXIS, *, scalar_first: bool = False) -> np.ndarray:
    """The shortest-arc quaternion from the rest ``axis`` to each direction.

    Its axis is ``axis x v`` and its angle the angle between them, so
    ``w >= 0``; with the default +x axis its ``x`` is exactly 0 (the
    paper's one-hemisphere training data). A direction opposite ``axis``
    has no unique shortest arc; a half turn about a perpendicular is picked.
    Returned scalar-last unless ``scalar_first``.
    """
    vec, single = as_vectors(v, name="v")
    return output_quats(_core.limbs_to_quat(vec, as_axis(axis)), single, scalar_first)


def swing_twist(q, axis=X_AXIS, *, scalar_first: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Split ``q = swing * twist`` about the limb ``axis`` (default +x).

    ``twist`` rotates about ``axis``; ``swing`` about an axis perpendicular
    to it, with ``w >= 0``. The sign of ``q`` is carried by ``twist``. A
    half-turn swing with no twist part leaves the twist undefined; the
    identity is picked. Scalar-last unless ``scalar_first``.

    Returns
    -------
    swing, twist : ndarray, shape like ``q``
    """
    arr, single = as_quats(q, scalar_first=scalar_first)
    s, t = _core.quat_swing_twist(arr, as_axis(axis))
    return output_quats(s, single, scalar_first), output_quats(t, single, scalar_first)


def twist_angle(q, axis=X_AXIS, *, degrees: bool = False, scalar_first: bool = False):
    """The signed twist about ``axis`` in ``(-pi, pi]`` (or degrees).
    ``q`` is scalar-last unless ``scalar_first``."""
    arr, single = as_quats(q, scalar_first=scalar_first)
    ang = _core.quat_twist_angle(arr, as_axis(axis))
    return output_rows(np.degrees(ang) if degrees else ang, single)


def align_hemisphere(q, *, scalar_first: bool = False) -> np.ndarray:
    """Flip rows so that all lie in one hemisphere of the quaternion sphere.

    ``q`` and ``-q`` are the same rotation, but the SOM compares 4-vectors,
    so training data must not straddle the sphere (the paper keeps every
    valid pattern on one side). The hemisphere is the one around the
    principal eigenvector of ``sum(q q^T)`` (the rotation mean of Markley et
    al.), oriented so that ``w >= 0`` where possible. Rows already in it are
    returned unchanged. Scalar-last unless ``scalar_first``.
    """
    arr, single = as_quats(q, scalar_first=scalar_first)
    m = arr.T @ arr
    _, vecs = np.linalg.eigh(m)
    centre = vecs[:, -1]
    if centre[3] < 0 or (centre[3] == 0 and centre[np.flatnonzero(centre)[0]] < 0):
        centre = -centre
    flip = arr @ centre < 0
    out = arr.copy()
    out[flip] = -out[flip]
    return output_quats(out, single, scalar_first)
