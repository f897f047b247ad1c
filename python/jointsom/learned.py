"""A joint constraint learned from recorded orientations alone.

It trains the paper's :class:`QuaternionSOM` and keeps the training
samples; the map is the index and local tangent-space hulls of the nearest
samples decide validity and give the correction (see
``jointsom_core::learned`` and ``docs/research/learned-constraint.md`` for
the design and the alternatives measured). Quaternions are scalar-last
``(x, y, z, w)`` unless ``scalar_first=True``; ``Rotation`` objects are
accepted.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._validation import as_quats, check_choice, check_float, check_int, output_quats, output_rows
from .errors import NotFittedError
from .quat import align_hemisphere
from .som import QuaternionSOM

__all__ = ["LearnedConstraint"]


class LearnedConstraint:
    """Valid orientations learned from samples: ``is_valid``, ``correct``
    onto the learned boundary, ``signed_distance``.

    Parameters
    ----------
    rows, cols, layers : int
        The map (the paper's 30 x 30 by default; ``layers > 1`` for a 3-D
        lattice, e.g. swing-plus-twist data).
    k : int
        Samples per local hull (16 suits 2-D swing data; try 32 for 3-D sets).
    margin : float
        Tolerance outside the local hulls, in units of ``h_`` (the median
        nearest-neighbour angle of the samples). 0 accepts only the hulls
        (tighter); the default 0.5 makes up for the samples lying about
        ``h_ / 2`` inside the true boundary; larger is looser.
    reach : int
        Lattice radius of the candidate search around the winning node.
    max_iter : int
        Correction steps onto the boundary.
    mode : {"learned", "paper"}
        ``"paper"``: ``correct`` returns the winning prototype (the paper's
        behaviour, unchanged); validity is still the learned one.
    random_state, progress
        As :class:`QuaternionSOM`.

    Attributes
    ----------
    som_ : QuaternionSOM
    h_ : float
        Median nearest-neighbour angle of the training samples (radians).
    """

    def __init__(self, rows=30, cols=30, layers=1, *, k=16, margin=0.5, reach=4, max_iter=16,
                 mode="learned", random_state=None, progress=False):
        self.rows, self.cols, self.layers = rows, cols, layers
        self.k, self.margin, self.reach, self.max_iter = k, margin, reach, max_iter
        self.mode = mode
        self.random_state = random_state
        self.progress = progress

    def fit(self, q, y=None, *, scalar_first: bool = False):
        """Learn the region from valid orientations ``q`` (scalar-last unless
        ``scalar_first``). Returns ``self``."""
        k = check_int(self.k, "k", 1)
        margin = check_float(self.margin, "margin", 0.0, None)
        reach = check_int(self.reach, "reach", 0)
        max_iter = check_int(self.max_iter, "max_iter", 1)
        check_choice(self.mode, "mode", {"learned", "paper"})
        data, _ = as_quats(q, scalar_first=scalar_first)
        data = align_hemisphere(data)
        som = QuaternionSOM(self.rows, self.cols, self.layers, random_state=self.random_state,
                            progress=self.progress).fit(data)
        owners = np.ascontiguousarray(som.training_winners_, dtype=np.uint32)
        self._inner = _core.Learned(som._som, data, owners, k, margin, reach, max_iter)
        self.som_ = som
        self.h_ = self._inner.h
        return self

    def _fitted(self):
        inner = getattr(self, "_inner", None)
        if inner is None:
            raise NotFittedError("This LearnedConstraint is not fitted yet; call fit(q) first.")
        return inner

    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each orientation is inside the learned region."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_rows(inner.is_valid(arr), single)

    def correct(self, q, *, scalar_first: bool = False):
        """Valid orientations unchanged (bit for bit); invalid ones moved to
        the nearest point of the learned region, on its boundary (``mode=
        "paper"``: the winning prototype instead)."""
        inner = self._fitted()
        if self.mode == "paper":
            return self.som_.correct(q, scalar_first=scalar_first)
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(inner.correct(arr), single, scalar_first)

    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Signed rotation angle to the learned boundary, negative inside:
        outside, the distance to the margin-inflated local hull; inside,
        minus the margin and the angle to the nearest boundary sample (so it
        falls with depth and serves as a soft penalty). Accurate to about
        ``h_``."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        d = inner.signed_distance(arr)
        return output_rows(np.degrees(d) if degrees else d, single)
