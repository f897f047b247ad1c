"""The paper's quaternion self-organizing map as a scikit-learn-style
estimator over the Rust ``Som``.

Quaternions are scalar-last ``(x, y, z, w)`` (scipy's order) unless
``scalar_first=True``; ``Rotation`` objects are accepted everywhere.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from . import _core
from ._schema import MODEL_SCHEMA_VERSION
from ._schema import array as _array
from ._schema import field as _field
from ._schema import typed as _typed
from ._validation import (
    UNIT_TOL,
    as_quats,
    check_choice,
    check_float,
    check_int,
    one_quat,
    output_quats,
    output_rows,
    seed_from,
)
from .base import BaseEstimator
from .errors import ModelFileError
from .io import SavedModel, register_model
from .quat import align_hemisphere

__all__ = ["QuaternionSOM", "SCHEDULE_FIELDS"]

SCHEDULE_FIELDS = (
    "lr_initial",
    "lr_min",
    "lr_factor",
    "lr_period",
    "radius_initial",
    "radius_min",
    "radius_factor",
    "radius_period",
)


class _Progress:
    """A tqdm bar over epochs on stderr (silent when stderr is no terminal)."""

    def __init__(self, enabled, max_epochs, desc):
        self.bar = None
        if enabled == "auto":
            enabled = sys.stderr.isatty()
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=max_epochs, desc=desc, unit="epoch", file=sys.stderr, leave=False)

    def __call__(self, epoch, max_epochs, lr, radius, changed):
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(lr=f"{lr:.3g}", radius=radius, changed=changed, refresh=False)
        return True

    def close(self):
        if self.bar is not None:
            self.bar.close()


@register_model
class QuaternionSOM(SavedModel, BaseEstimator):
    """A Kohonen map trained on valid orientations; its winning prototype
    answers "nearest valid orientation" (Jenkins & Dacey).

    Quaternions are scalar-last ``(x, y, z, w)`` (scipy's order) in every
    method unless ``scalar_first=True``; ``Rotation`` objects are accepted.

    Parameters
    ----------
    rows, cols : int, default=30
        The grid (900 nodes = 30 x 30, the paper's largest map).
    layers : int, default=1
        1 for the paper's 2-D grid; more for a 3-D lattice.
    lr_initial : float, default=1.0
    lr_min : float, default=0.02
    lr_factor : float, default=0.5
    lr_period : int, default=10
        Learning rate ``max(lr_min, lr_initial * lr_factor ** (t // lr_period))``
        at epoch ``t`` (the paper's Table 1).
    radius_initial : float, default=4.0
    radius_min : float, default=0.0
    radius_factor : float, default=0.5
    radius_period : int, default=10
        Neighbourhood radius, same form; nodes within Chebyshev lattice
        distance ``floor(radius)`` of the winner move ``w += lr * (x - w)``
        (the paper's 4, 2, 1, then the winner only); at ``lr = 1`` they
        become ``x`` exactly.
    max_epochs : int, default=10000
        Stop here if not converged (the paper's 10,000).
    tol : float, default=0.0
        Convergence tolerance: an epoch at the final neighbourhood counts as
        converged when at most ``tol * n`` of the ``n`` training rows changed
        winner (0: none, the paper's rule). With about 20 or more rows per
        node a few rows on the borders between nodes keep changing at the
        final learning rate, the paper's rule never holds and training runs
        all ``max_epochs`` (minutes for 20,000+ rows on 900 nodes); ``tol``
        of about 1e-3 to 2e-2 stops it once settled (see ``n_epochs_``,
        ``converged_``).
    init_range : float, default=0.1
        Initial weights uniform in ``(-init_range, init_range)`` (the paper's).
    sign : {"nearest", "strict"}, default="nearest"
        How queries treat ``q`` versus ``-q`` (the same rotation): "nearest"
        uses whichever sign is closer to the map; "strict" is the paper's
        one-hemisphere behaviour, comparing the 4-vector as given.
    align_signs : bool, default=True
        Flip training rows into one hemisphere before training (see
        :func:`jointsom.align_hemisphere`); a no-op for the paper's data.
    random_state : None, int or numpy.random.Generator, default=None
        Seeds the initial weights and the per-epoch shuffles. The same int
        gives bit-identical prototypes.
    progress : bool or "auto", default=False
        Show a progress bar on stderr while fitting ("auto": only when
        stderr is a terminal).

    Attributes
    ----------
    prototypes_ : ndarray, shape (rows * cols * layers, 4)
        Node weights, scalar-last, in node order (row-major), not normalised.
    shape_ : tuple of int
        ``(rows, cols, layers)`` of the fitted map.
    n_epochs_ : int
        Epochs trained.
    converged_ : bool
        Whether training stopped because no pattern's winner changed in an
        epoch (at most ``tol * n``), counted only from the final neighbourhood of the schedule
        (radius 0: epoch 30 on), so that a small map covered by one
        neighbourhood does not stop as a single point.
    changed_last_ : int
        Training rows whose winner changed in the last epoch (after
        :meth:`fit`; not stored in model files). When training ran all
        ``max_epochs``, ``changed_last_ / n_train_`` is about the share that
        keeps changing, a ``tol`` to stop at instead.
    seed_ : int
        The seed actually used.
    n_train_ : int
        Training rows.
    fit_seconds_ : float
        Wall time of the fit.
    training_winners_ : ndarray of uint32
        Each training row's winner in the last epoch (None for a model
        read from a file).

    See Also
    --------
    LearnedConstraint : validity and correction learned from the samples,
        with this map as its index.

    Examples
    --------
    >>> import jointsom as js
    >>> train = js.sample_cone(500, 60, rng=0)     # limbs within 60 degrees of +x
    >>> som = js.QuaternionSOM(8, 8, max_epochs=100, random_state=0).fit(train)
    >>> som.prototypes_.shape
    (64, 4)
    >>> q = js.from_limb([-1.0, 0.0, 0.0])          # the limb pointing backwards
    >>> fixed = som.correct(q)                      # a prototype, near the cone
    >>> bool(js.ConeConstraint(70).is_valid(fixed))
    True
    """

    def __init__(
        self,
        rows=30,
        cols=30,
        layers=1,
        *,
        lr_initial=1.0,
        lr_min=0.02,
        lr_factor=0.5,
        lr_period=10,
        radius_initial=4.0,
        radius_min=0.0,
        radius_factor=0.5,
        radius_period=10,
        max_epochs=10_000,
        tol=0.0,
        init_range=0.1,
        sign="nearest",
        align_signs=True,
        random_state=None,
        progress=False,
    ):
        self.rows = rows
        self.cols = cols
        self.layers = layers
        self.lr_initial = lr_initial
        self.lr_min = lr_min
        self.lr_factor = lr_factor
        self.lr_period = lr_period
        self.radius_initial = radius_initial
        self.radius_min = radius_min
        self.radius_factor = radius_factor
        self.radius_period = radius_period
        self.max_epochs = max_epochs
        self.tol = tol
        self.init_range = init_range
        self.sign = sign
        self.align_signs = align_signs
        self.random_state = random_state
        self.progress = progress

    def _checked_params(self):
        shape = (check_int(self.rows, "rows", 1), check_int(self.cols, "cols", 1), check_int(self.layers, "layers", 1))
        schedule = {
            "lr_initial": check_float(self.lr_initial, "lr_initial", 0.0, 1.0, lo_open=True),
            "lr_min": check_float(self.lr_min, "lr_min", 0.0, 1.0),
            "lr_factor": check_float(self.lr_factor, "lr_factor", 0.0, 1.0, lo_open=True),
            "lr_period": check_int(self.lr_period, "lr_period", 1),
            "radius_initial": check_float(self.radius_initial, "radius_initial", 0.0, 1e6, hi_open=True),
            "radius_min": check_float(self.radius_min, "radius_min", 0.0, 1e6, hi_open=True),
            "radius_factor": check_float(self.radius_factor, "radius_factor", 0.0, 1.0, lo_open=True),
            "radius_period": check_int(self.radius_period, "radius_period", 1),
        }
        max_epochs = check_int(self.max_epochs, "max_epochs", 1)
        init_range = check_float(self.init_range, "init_range", 0.0, None, lo_open=True)
        check_float(self.tol, "tol", 0.0, 1.0, hi_open=True)
        check_choice(self.sign, "sign", {"nearest", "strict"})
        return shape, schedule, max_epochs, init_range

    def fit(self, q, y=None, *, scalar_first: bool = False):
        """Train on valid orientations.

        Parameters
        ----------
        q : array_like, shape (n, 4), or Rotation
            Training orientations, scalar-last ``(x, y, z, w)`` unless
            ``scalar_first``. Non-unit rows are normalised (with a warning).
        y : ignored

        Returns
        -------
        self
        """
        shape, schedule, max_epochs, init_range = self._checked_params()
        data, _ = as_quats(q, scalar_first=scalar_first, name="q")
        if self.align_signs:
            data = align_hemisphere(data)
        seed = seed_from(self.random_state)
        bar = _Progress(self.progress, max_epochs, f"SOM {shape[0]}x{shape[1]}" + (f"x{shape[2]}" if shape[2] > 1 else ""))
        t0 = time.perf_counter()
        try:
            som, summary = _core.Som.train(shape, schedule, max_epochs, init_range, data, seed, bar, float(self.tol))
        finally:
            bar.close()
        self.fit_seconds_ = time.perf_counter() - t0
        self._som = som
        self.seed_ = seed
        self.n_epochs_ = int(summary["n_epochs"])
        self.converged_ = bool(summary["converged"])
        self.changed_last_ = int(summary["changed_last"])
        self.training_winners_ = summary["winners"]
        self.n_train_ = len(data)
        self.n_features_in_ = 4
        return self

    # -- queries -----------------------------------------------------------------
    def _fitted(self):
        return self._check_fitted("_som")

    @property
    def prototypes_(self) -> np.ndarray:
        return self._fitted().prototypes()

    @property
    def shape_(self) -> tuple:
        return self._fitted().shape

    def _query(self, q, scalar_first):
        som = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        return som, arr, single, self.sign == "strict"

    def winner(self, q, *, scalar_first: bool = False):
        """Index of the winning node for each orientation (scalar-last ``q``
        unless ``scalar_first``); an int for a single quaternion."""
        if (one := one_quat(q, scalar_first)) is not None:
            r = self._fitted().winner_one(one, self.sign == "strict", UNIT_TOL)
            if r is not None:
                return np.intp(r)
        som, arr, single, strict = self._query(q, scalar_first)
        return output_rows(som.winner_indices(arr, strict), single)

    def distance(self, q, *, scalar_first: bool = False):
        """Euclidean 4-D distance from each orientation (sign chosen per
        ``sign``) to its winner's weights."""
        som, arr, single, strict = self._query(q, scalar_first)
        _, d2, _ = som.winners(arr, strict)
        return output_rows(np.sqrt(d2), single)

    def correct(self, q, *, scalar_first: bool = False):
        """The paper's correction: each orientation's winning prototype,
        normalised to a unit quaternion, in the training data's hemisphere.
        Returned scalar-last unless ``scalar_first``."""
        if (one := one_quat(q, scalar_first)) is not None:
            r = self._fitted().correct_one(one, self.sign == "strict", UNIT_TOL)
            if r is not None:
                return r
        som, arr, single, strict = self._query(q, scalar_first)
        return output_quats(som.correct(arr, strict), single, scalar_first)

    def quantization_error(self, q, *, scalar_first: bool = False) -> float:
        """Mean Euclidean distance from each orientation to its winner."""
        som, arr, _, strict = self._query(q, scalar_first)
        return som.quantization_error(arr, strict)

    def topographic_error(self, q, *, scalar_first: bool = False) -> float:
        """Fraction of orientations whose two nearest nodes are not lattice
        neighbours (Chebyshev distance > 1)."""
        som, arr, _, strict = self._query(q, scalar_first)
        return som.topographic_error(arr, strict)

    # -- files -----------------------------------------------------------------------


    def to_dict(self) -> dict:
        """The fitted map as a JSON-able dict: its parameters (without
        ``progress`` and ``random_state``; the seed used is in
        ``training``), lattice, prototypes and training summary. The body
        of its model file, which :func:`jointsom.io.save_model` writes
        after the file's head; :meth:`from_dict` reads it back exactly."""
        som = self._fitted()
        params = self.get_params()
        params.pop("progress")
        params.pop("random_state")
        rows, cols, layers = som.shape
        return {
            "params": params,
            "lattice": {"rows": rows, "cols": cols, "layers": layers},
            "prototypes": som.prototypes().tolist(),
            "training": {
                "seed": self.seed_,
                "n_epochs": self.n_epochs_,
                "converged": self.converged_,
                "n_train": self.n_train_,
                "fit_seconds": self.fit_seconds_,
            },
        }

    @classmethod
    def from_dict(cls, doc, *, schema_version=MODEL_SCHEMA_VERSION, path="model", where="") -> "QuaternionSOM":
        """The fitted map that :meth:`to_dict` gave ``doc``; every field is
        checked.

        Parameters
        ----------
        doc : dict
            A map's document (other keys, such as a file's head, are ignored).
        schema_version : int, default=MODEL_SCHEMA_VERSION
            The document's version; every version stores maps alike (a
            document without ``params.tol``, from before it was stored,
            reads as 0, the paper's rule).
        path : str or path, default="model"
            What errors call the document (the file, when read from one).
        where : str, default=""
            The prefix of these fields in the document, for errors
            (``"som."`` for the map inside a learned model).

        Raises
        ------
        ModelFileError
            A missing field, or one of the wrong type, shape or range; the
            message names it.
        """
        params = _typed(_field(doc, "params", path, where), (dict,), f"{where}params", path, "an object")
        kwargs = {}
        for k in (*SCHEDULE_FIELDS, "max_epochs", "init_range"):
            v = _field(params, k, path, f"{where}params.")
            kind_ = (int,) if k.endswith("period") or k == "max_epochs" else (int, float)
            kwargs[k] = _typed(v, kind_, f"{where}params.{k}", path, "an integer" if kind_ == (int,) else "a number")
        # (`tol` came after schema version 2's first files, which lack it: 0, the paper's rule.)
        kwargs["tol"] = _typed(params.get("tol", 0.0), (int, float), f"{where}params.tol", path, "a number in [0, 1)")
        kwargs["sign"] = _typed(_field(params, "sign", path, f"{where}params."), (str,), f"{where}params.sign", path,
                                "'nearest' or 'strict'")
        kwargs["align_signs"] = _typed(_field(params, "align_signs", path, f"{where}params."), (bool,),
                                       f"{where}params.align_signs", path, "true or false")

        lattice = _typed(_field(doc, "lattice", path, where), (dict,), f"{where}lattice", path, "an object")
        shape = []
        for k in ("rows", "cols", "layers"):
            v = _typed(_field(lattice, k, path, f"{where}lattice."), (int,), f"{where}lattice.{k}", path,
                       "an integer >= 1")
            if v < 1:
                raise ModelFileError(f"{path}: field `{where}lattice.{k}` is {v}; expected an integer >= 1.")
            shape.append(v)
        n_nodes = math.prod(shape)
        arr = _array(_field(doc, "prototypes", path, where), (n_nodes, 4), f"{where}prototypes", path,
                     f"({n_nodes}, 4) for a {shape[0]} x {shape[1]} x {shape[2]} lattice")

        training = _typed(_field(doc, "training", path, where), (dict,), f"{where}training", path, "an object")
        t = f"{where}training."
        seed = _typed(_field(training, "seed", path, t), (int,), f"{t}seed", path, "an integer")
        n_epochs = _typed(_field(training, "n_epochs", path, t), (int,), f"{t}n_epochs", path, "an integer")
        converged = _typed(_field(training, "converged", path, t), (bool,), f"{t}converged", path, "true or false")
        n_train = _typed(_field(training, "n_train", path, t), (int,), f"{t}n_train", path, "an integer")
        seconds = _typed(_field(training, "fit_seconds", path, t), (int, float), f"{t}fit_seconds", path, "a number")

        try:
            model = cls(shape[0], shape[1], shape[2], **kwargs, random_state=seed)
            model._checked_params()
            model._som = _core.Som(tuple(shape), np.ascontiguousarray(arr))
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        model.seed_ = seed
        model.n_epochs_ = n_epochs
        model.converged_ = converged
        model.n_train_ = n_train
        model.fit_seconds_ = float(seconds)
        model.n_features_in_ = 4
        model.training_winners_ = None
        return model
