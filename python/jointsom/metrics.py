"""Accuracy of a correction against the ideal one (the paper's measures)."""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_axis, as_quats
from .quat import X_AXIS

__all__ = ["evaluate"]


def _block(dq2, e3, mask):
    n = int(mask.sum())
    if n == 0:
        return {"n": 0, "mse": float("nan"), "mse_per_component": float("nan"), "e3_mean": float("nan"), "e3_rms": float("nan")}
    return {
        "n": n,
        "mse": float(dq2[mask].mean()),
        "mse_per_component": float(dq2[mask].mean() / 4.0),
        "e3_mean": float(e3[mask].mean()),
        "e3_rms": float(np.sqrt((e3[mask] ** 2).mean())),
    }


def evaluate(model, test_q, ideal, *, axis=None, scalar_first: bool = False) -> dict:
    """Compare ``model``'s corrections of ``test_q`` with the ideal ones.

    Parameters
    ----------
    model : object with ``correct(q)``, or a callable ``q -> corrected q``
        For example a fitted :class:`QuaternionSOM` (paper mode).
    test_q : array_like, shape (n, 4), or Rotation
        Test orientations, scalar-last ``(x, y, z, w)`` unless
        ``scalar_first``.
    ideal : object with ``correct(q)`` and ``is_valid(q)``
        The exact constraint, for example :class:`ConeConstraint`.
    axis : array_like, shape (3,), optional
        The rest axis of the limb for the 3D error; default ``ideal.axis``
        if it has one, else +x.

    Returns
    -------
    dict
        ``mse``: mean ``||q_model - q_ideal||^2`` with signs aligned first
        (``q`` and ``-q`` are one rotation; for one-hemisphere data this
        changes nothing); ``mse_per_component``: the same / 4;
        ``e3_mean`` and ``e3_rms``: mean and RMS distance between the unit
        limb tips (``axis`` rotated by each); ``valid`` and ``invalid``:
        the same over the inputs the ideal finds valid / invalid; ``n``.
    """
    q, _ = as_quats(test_q, scalar_first=scalar_first, name="test_q")
    if axis is None:
        axis = getattr(ideal, "axis", X_AXIS)
    axis = as_axis(axis)
    correct = model if callable(model) and not hasattr(model, "correct") else model.correct
    got, _ = as_quats(correct(q), name="model correction")
    want, _ = as_quats(ideal.correct(q), name="ideal correction")
    valid = np.asarray(ideal.is_valid(q), dtype=bool)
    if got.shape != want.shape:
        raise _core.InvalidParameterError(
            f"The model returned {got.shape[0]} corrections for {q.shape[0]} test orientations; expected one per row."
        )
    dq2 = np.minimum(((got - want) ** 2).sum(axis=1), ((got + want) ** 2).sum(axis=1))
    e3 = np.linalg.norm(_core.quat_to_limbs(got, axis) - _core.quat_to_limbs(want, axis), axis=1)
    everything = np.ones(len(q), dtype=bool)
    out = _block(dq2, e3, everything)
    out["valid"] = _block(dq2, e3, valid)
    out["invalid"] = _block(dq2, e3, ~valid)
    return out
