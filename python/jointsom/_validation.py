"""Input checking and conversion, in one place.

Every public function that takes quaternions passes them through
:func:`as_quats`: it accepts array-likes of shape ``(n, 4)`` or ``(4,)`` in
**scalar-last** ``(x, y, z, w)`` order (scipy's ``Rotation`` order), or in
scalar-first ``(w, x, y, z)`` order with ``scalar_first=True``, or a
``scipy.spatial.transform.Rotation``. It returns a C-contiguous float64
``(n, 4)`` scalar-last array, which is what ``jointsom._core`` takes.
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from . import _core
from .errors import (
    InvalidParameterError,
    InvalidQuaternionError,
    NonUnitQuaternionWarning,
    QuaternionTypeError,
)

#: Rows whose norm differs from 1 by more than this are normalised (with a
#: warning that counts them); closer ones are left as they are.
UNIT_TOL = 1e-6

_ORDER_HINT = (
    "Quaternions are scalar-last (x, y, z, w) as in scipy.spatial.transform."
    "Rotation; pass scalar_first=True for (w, x, y, z)."
)


def _as_real_array(a, name: str, hint: str) -> np.ndarray:
    if isinstance(a, (str, bytes)):
        raise QuaternionTypeError(f"Expected {name} as a numeric array, got a {type(a).__name__}. {hint}")
    try:
        arr = np.asarray(a)
    except Exception as exc:  # ragged lists and the like
        raise InvalidQuaternionError(f"Could not read {name} as an array: {exc}. {hint}") from None
    if arr.dtype == object:
        raise InvalidQuaternionError(
            f"Expected {name} as a rectangular numeric array, got ragged or object data. {hint}"
        )
    if arr.dtype.kind not in "iuf":
        raise QuaternionTypeError(
            f"Expected {name} with a real numeric dtype (float or int), got dtype {arr.dtype}. {hint}"
        )
    return arr


def _check_rows(arr: np.ndarray, name: str, width: int, what: str, hint: str, allow_zero: bool = False) -> np.ndarray:
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise InvalidQuaternionError(
            f"{name} row {i} is {arr[i].tolist()}: it contains NaN or infinity; expected finite numbers. "
            f"Remove or repair that row ({int((~finite).sum())} such row(s) in all)."
        )
    zero = ~(arr != 0).any(axis=1)
    if zero.any() and not allow_zero:
        i = int(np.flatnonzero(zero)[0])
        raise InvalidQuaternionError(
            f"{name} row {i} is all zeros: a zero-norm {what} is not a rotation or direction. "
            f"Remove or repair that row ({int(zero.sum())} such row(s) in all)."
        )
    return arr


def one_quat(q, scalar_first: bool):
    """``q`` itself when it is one scalar-last quaternion as a contiguous
    float64 array of shape (4,), or as such an array when it is a list or
    tuple of four Python floats or ints: a single call's fast path, whose
    binding checks it as :func:`as_quats` would and answers ``None`` (take
    the full path) unless it is clean. ``None`` for anything else."""
    if scalar_first:
        return None
    t = type(q)
    if t is np.ndarray:
        if q.shape == (4,) and q.dtype == np.float64 and q.flags.c_contiguous:
            return q
    elif (t is list or t is tuple) and len(q) == 4 and all(type(v) is float or type(v) is int for v in q):
        # (`type(v) is int` leaves out bools; ints too large for a float
        # take the full path and its error.)
        try:
            return np.array(q, dtype=np.float64)
        except OverflowError:
            return None
    return None


def as_quats(q, *, scalar_first: bool = False, name: str = "q", normalize: bool = True) -> tuple[np.ndarray, bool]:
    """Return ``(array (n, 4) scalar-last float64, was_single)``.

    Raises
    ------
    InvalidQuaternionError
        Wrong shape, empty, NaN/inf or zero-norm rows.
    QuaternionTypeError
        Strings, complex or other non-real data.
    """
    if type(q) is np.ndarray and q.dtype == np.float64 and q.flags.c_contiguous and not scalar_first:
        # Fast path: one pass in Rust; clean input is used as is (a view).
        shape = q.shape
        if (len(shape) == 2 and shape[1] == 4 and shape[0] > 0) or shape == (4,):
            arr = q.reshape(-1, 4)
            bad, zero, non_unit = _core.quat_scan(arr, UNIT_TOL)
            if bad < 0 and zero < 0 and (non_unit == 0 or not normalize):
                return arr, len(shape) == 1
    if isinstance(q, Rotation):
        arr = np.atleast_2d(q.as_quat())  # scipy: scalar-last
        single = bool(q.single)
        scalar_first = False
    else:
        arr = _as_real_array(q, name, _ORDER_HINT)
        if arr.size == 0:
            raise InvalidQuaternionError(
                f"Expected at least one quaternion in {name}, got an empty array of shape {arr.shape}."
            )
        single = arr.ndim == 1
        if not ((arr.ndim == 2 and arr.shape[1] == 4) or arr.shape == (4,)):
            raise InvalidQuaternionError(
                f"Expected {name} of shape (n, 4) or (4,), got shape {arr.shape}. {_ORDER_HINT}"
            )
        arr = np.atleast_2d(arr)
    arr = _check_rows(arr, name, 4, "quaternion", _ORDER_HINT)
    if scalar_first:
        arr = np.ascontiguousarray(arr[:, [1, 2, 3, 0]])
    if normalize:
        arr = _normalized(arr, name, "quaternion", _core.quat_normalize)
    return arr, single


def as_vectors(v, *, name: str = "v", normalize: bool = True) -> tuple[np.ndarray, bool]:
    """Return ``(array (n, 3) float64, was_single)`` of finite non-zero vectors."""
    hint = "Vectors are (x, y, z)."
    arr = _as_real_array(v, name, hint)
    if arr.size == 0:
        raise InvalidQuaternionError(f"Expected at least one vector in {name}, got an empty array of shape {arr.shape}.")
    single = arr.ndim == 1
    if not ((arr.ndim == 2 and arr.shape[1] == 3) or arr.shape == (3,)):
        raise InvalidQuaternionError(f"Expected {name} of shape (n, 3) or (3,), got shape {arr.shape}. {hint}")
    # A zero vector can be rotated, but it has no direction to normalise.
    arr = _check_rows(np.atleast_2d(arr), name, 3, "vector", hint, allow_zero=not normalize)
    if normalize:
        arr = _normalized(arr, name, "vector", _normalize_vectors)
    return arr, single


def _normalize_vectors(v: np.ndarray) -> np.ndarray:
    m = np.abs(v).max(axis=1, keepdims=True)
    s = v / m
    return s / np.linalg.norm(s, axis=1, keepdims=True)


def _normalized(arr: np.ndarray, name: str, what: str, kernel) -> np.ndarray:
    with np.errstate(over="ignore", under="ignore"):
        norms = np.sqrt((arr * arr).sum(axis=1))
    off = ~(np.abs(norms - 1.0) <= UNIT_TOL)
    if not off.any():
        return arr
    warnings.warn(
        f"{int(off.sum())} of {len(arr)} {what}s in {name} were not unit length "
        f"(|norm - 1| > {UNIT_TOL:g}, worst norm {float(norms[off][np.argmax(np.abs(norms[off] - 1))]):.6g}) "
        "and were normalised.",
        NonUnitQuaternionWarning,
        stacklevel=4,
    )
    out = arr.copy()
    out[off] = kernel(np.ascontiguousarray(arr[off]))
    return out


def output_quats(arr: np.ndarray, single: bool, scalar_first: bool) -> np.ndarray:
    """Undo :func:`as_quats`: same order and rank as the input came in."""
    if scalar_first:
        arr = arr[:, [3, 0, 1, 2]]
    return arr[0] if single else arr


def output_rows(arr: np.ndarray, single: bool):
    """Per-row results: a scalar (or row) for a single input."""
    return arr[0] if single else arr


def as_axis(axis, name: str = "axis") -> tuple[float, float, float]:
    """A finite non-zero 3-vector, normalised (silently: an axis is a
    direction, its length carries nothing), as a tuple."""
    v, single = as_vectors(axis, name=name, normalize=False)
    if not (v != 0).any():
        raise InvalidQuaternionError(f"{name} is all zeros: expected a non-zero 3-vector (x, y, z).")
    v = _normalize_vectors(v)
    if not single:
        raise InvalidParameterError(f"Expected {name} as one 3-vector (x, y, z), got shape {np.shape(axis)}.")
    return tuple(float(c) for c in v[0])


def check_int(value, name: str, minimum: int = 0, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidParameterError(f"Expected {name} as an integer, got {value!r} ({type(value).__name__}).")
    value = int(value)
    if value < minimum or (maximum is not None and value > maximum):
        rng = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise InvalidParameterError(f"Expected {name} {rng}, got {value}.")
    return value


def check_float(value, name: str, lo: float | None = None, hi: float | None = None, *, lo_open=False, hi_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidParameterError(f"Expected {name} as a real number, got {value!r} ({type(value).__name__}).")
    value = float(value)
    bad = not np.isfinite(value)
    if lo is not None:
        bad |= value <= lo if lo_open else value < lo
    if hi is not None:
        bad |= value >= hi if hi_open else value > hi
    if bad:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        interval = ("(" if lo_open or lo is None else "[") + f"{lo_s}, {hi_s}" + (")" if hi_open or hi is None else "]")
        raise InvalidParameterError(f"Expected {name} as a finite number in {interval}, got {value!r}.")
    return value


def check_choice(value, name: str, choices) -> str:
    if value not in choices:
        raise InvalidParameterError(f"Expected {name} to be one of {sorted(choices)}, got {value!r}.")
    return value


def seed_from(random_state) -> int:
    """A 63-bit seed from None (fresh entropy), an int, or a numpy Generator."""
    if random_state is None:
        return int(np.random.default_rng().integers(0, 2**63))
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(0, 2**63))
    if isinstance(random_state, bool) or not isinstance(random_state, numbers.Integral):
        raise InvalidParameterError(
            f"Expected random_state as None, an int or a numpy.random.Generator, got {random_state!r}."
        )
    if not 0 <= int(random_state) < 2**64:
        raise InvalidParameterError(f"Expected random_state in [0, 2**64), got {random_state}.")
    return int(random_state)


def rng_from(rng) -> np.random.Generator:
    """``numpy.random.default_rng`` of None, an int, a SeedSequence or a Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is not None and not isinstance(rng, (numbers.Integral, np.random.SeedSequence)) or isinstance(rng, bool):
        raise InvalidParameterError(f"Expected rng as None, an int, a SeedSequence or a Generator, got {rng!r}.")
    return np.random.default_rng(rng)
