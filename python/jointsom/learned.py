"""A joint constraint learned from recorded orientations alone.

It trains the paper's :class:`QuaternionSOM` and keeps the training
samples; the map is the index and local tangent-space hulls of the nearest
samples decide validity and give the correction (see
``jointsom_core::learned`` and ``docs/design/learned-constraint.md`` for
the design and the alternatives measured). Quaternions are scalar-last
``(x, y, z, w)`` unless ``scalar_first=True``; ``Rotation`` objects are
accepted.
"""

from __future__ import annotations

import math

import numpy as np

from . import _core
from ._schema import MODEL_SCHEMA_VERSION
from ._schema import array as _array
from ._schema import field as _field
from ._schema import typed as _typed
from ._validation import UNIT_TOL, as_axis, as_quats, check_choice, check_float, check_int, one_quat, output_quats, output_rows
from .base import BaseEstimator
from .errors import InvalidParameterError, ModelFileError
from .io import SavedModel, register_model, save_model
from .quat import X_AXIS, align_hemisphere
from .som import QuaternionSOM

__all__ = ["LearnedConstraint"]


@register_model
class LearnedConstraint(SavedModel, BaseEstimator):
    """Valid orientations learned from samples: ``is_valid``, ``correct``
    onto the learned boundary, ``signed_distance``.

    Quaternions are scalar-last ``(x, y, z, w)`` (scipy's order) in every
    method unless ``scalar_first=True``; ``Rotation`` objects are accepted.

    Parameters
    ----------
    rows, cols : int, default=30
    layers : int, default=1
        The map (the paper's 30 x 30; ``layers > 1`` for a 3-D lattice,
        e.g. swing-plus-twist data).
    k : int, default=16
        Samples per local hull (16 suits 2-D swing data; try 32 for 3-D sets).
    margin : float, default=0.5
        Tolerance outside the local hulls, in units of ``h_`` (the median
        nearest-neighbour angle of the samples). 0 accepts only the hulls
        (tighter); the default 0.5 makes up for the samples lying about
        ``h_ / 2`` inside the true boundary; larger is looser. It may be
        changed after ``fit`` (the index does not depend on it), and
        :meth:`calibrate` chooses it from held-out parts of the data, which
        recorded motion needs (frames along a trajectory sample the range
        of motion far more densely along it than across it).
    reach : int, default=4
        Lattice radius of the candidate search around the winning node.
    max_iter : int, default=16
        Correction steps onto the boundary.
    mode : {"learned", "paper"}, default="learned"
        ``"paper"``: ``correct`` returns the winning prototype (the paper's
        behaviour, unchanged); validity is still the learned one.
    axis : array_like of shape (3,) or None, default=X_AXIS
        The limb's rest axis in the joint frame (+x, the paper's).
        Validity and correction work on whole rotations and do not use it;
        it is kept for the limb-direction views (:meth:`limbs`, plots), the
        swing/twist split and model files. For BVH joints it is the child
        bone's direction (:meth:`jointsom.motion.BvhMotion.rest_axis`).
        None for a joint without one (a leaf such as an eye): everything
        but :meth:`limbs` and the plots works.
    min_spacing : float, default=0.01
        Degrees. Training samples closer than this to an earlier one (as
        rotations) are dropped before anything is learned
        (:func:`jointsom_core::fixed::thin`): repeated and near-repeated
        frames (a joint held still, noise in a file's last digits) say
        nothing about the range of motion, but would collapse ``h_`` and
        fill the local hulls with copies. 0 keeps every sample.
    static_tol : float, default=1.0
        Degrees. When every training rotation lies within this angle of
        their mean, the joint does not move in the data and the model is
        *static* (``status_ == "static"``): a rotation is valid within
        ``static_tol`` of a recorded one, ``correct`` moves it onto that
        ball, and no map is trained.
    tol : float, default=0.02
        The map's convergence tolerance (see :class:`QuaternionSOM`): the
        map stops once at most this share of the samples changes node in
        an epoch. 0 is the paper's rule, which rarely holds with about 20
        or more samples per node (18,000+ on 30 x 30: about 0.1% of 19,000
        cone samples and 1.4% of 60,000 keep changing node at the final
        learning rate), so the map trains all 10,000 epochs. The default
        stops a 60,000-sample fit at 62 epochs (about 3 s instead of
        about 90 s) with ``is_valid`` agreeing with the 10,000-epoch fit on
        all of 100,000 random orientations (``benchmarks/bench_recorded_fit.py``);
        on small sets it changes a few corrections. Pass ``tol=0`` for the
        paper's experiments.
    random_state : None, int or numpy.random.Generator, default=None
        Seeds the map (see :class:`QuaternionSOM`) and, through it, the
        refits of :meth:`calibrate`.
    progress : bool or "auto", default=False
        A progress bar while the map trains (see :class:`QuaternionSOM`).

    Attributes
    ----------
    status_ : {"learned", "static"}
        ``"static"``: see ``static_tol``; then ``som_``, ``owners_`` and
        ``locality_`` are None, ``h_`` is 0 and ``margin`` is not used.
    spread_ : float
        Largest angle (radians) from the mean training rotation to a
        training rotation.
    n_input_ : int
        Rotations passed to ``fit`` (before thinning).
    kept_ : ndarray of int or None
        Which of them are ``samples_`` (ascending row indices); None for a
        static model.
    som_ : QuaternionSOM
        The map (the index of the samples).
    h_ : float
        Median nearest-neighbour angle of the training samples (radians).
    locality_ : float
        How far beyond its nearest sample a query's local hull may reach
        (radians): the 95th percentile of the samples' angle to their
        ``k``-th nearest neighbour. A query farther than this from every
        sample is outside.
    axis_ : ndarray of shape (3,) or None
        The rest axis, unit length.
    owners_ : ndarray of uint32 or None
        Each sample's node of the map.
    n_features_in_ : int
        4.
    samples_ : ndarray (n, 4)
        The training orientations (unit, signs aligned to one hemisphere,
        thinned to ``min_spacing``), scalar-last. Static: the recorded
        rotations thinned to ``static_tol / 10``.
    calibration_ : dict or None
        What :meth:`calibrate` measured.

    See Also
    --------
    QuaternionSOM : the paper's map, which this trains as its index.

    Examples
    --------
    >>> import jointsom as js
    >>> train = js.sample_cone(2000, 60, rng=0)     # limbs within 60 degrees of +x
    >>> lc = js.LearnedConstraint(10, 10, random_state=0).fit(train)
    >>> inside = js.from_limb([0.8, 0.6, 0.0])      # 37 degrees from +x
    >>> outside = js.from_limb([0.0, 1.0, 0.0])     # 90 degrees from +x
    >>> lc.is_valid([inside, outside]).tolist()
    [True, False]
    >>> fixed = lc.correct(outside)                 # moved onto the learned boundary
    >>> bool(lc.is_valid(fixed)), round(float(js.ConeConstraint(60).swing_angle(fixed)))
    (True, 60)
    """

    def __init__(self, rows=30, cols=30, layers=1, *, k=16, margin=0.5, reach=4, max_iter=16,
                 mode="learned", axis=X_AXIS, tol=0.02, min_spacing=0.01, static_tol=1.0, random_state=None,
                 progress=False):
        self.rows, self.cols, self.layers = rows, cols, layers
        self.min_spacing, self.static_tol = min_spacing, static_tol
        self.tol = tol
        self.k, self.margin, self.reach, self.max_iter = k, margin, reach, max_iter
        self.mode = mode
        self.axis = axis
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
        min_spacing = check_float(self.min_spacing, "min_spacing", 0.0, 90.0)
        static_tol = check_float(self.static_tol, "static_tol", 0.0, 90.0, lo_open=True)
        self.axis_ = None if self.axis is None else np.asarray(as_axis(self.axis))
        data, _ = as_quats(q, scalar_first=scalar_first)
        data = np.ascontiguousarray(align_hemisphere(data))
        self.n_input_ = len(data)
        self.spread_ = _core.quat_spread(data)
        self.calibration_ = None
        if self.spread_ <= np.radians(static_tol):
            self._set_static(_core.StaticJoint(data, float(np.radians(static_tol))))
            self.kept_ = None
            return self
        self.kept_ = _core.quat_thin(data, float(np.radians(min_spacing))).astype(np.intp)
        data = np.ascontiguousarray(data[self.kept_])
        som = QuaternionSOM(self.rows, self.cols, self.layers, tol=self.tol, random_state=self.random_state,
                            progress=self.progress).fit(data)
        owners = np.ascontiguousarray(som.training_winners_, dtype=np.uint32)
        self._build(som, data, owners)
        self.calibration_ = None
        return self

    def _set_static(self, inner):
        """The state of a static model (see ``static_tol``)."""
        self._inner = inner
        self.status_ = "static"
        self.som_ = None
        self.samples_ = inner.refs()
        self.owners_ = None
        self.h_ = 0.0
        self.locality_ = None
        self.n_features_in_ = 4

    def _build(self, som, data, owners):
        """The Rust index from a trained map, the samples and their nodes."""
        self.status_ = "learned"
        self._inner = _core.Learned(som._som, np.ascontiguousarray(data), owners, int(self.k), float(self.margin),
                                    int(self.reach), int(self.max_iter))
        self.som_ = som
        self.samples_ = data
        self.owners_ = owners
        self.h_ = self._inner.h
        self.locality_ = self._inner.locality
        self.n_features_in_ = 4

    def _fitted(self):
        inner = self._check_fitted("_inner")
        if self.status_ == "learned" and inner.margin != self.margin:
            inner.set_margin(check_float(self.margin, "margin", 0.0, None))
        return inner

    def hull_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Rotation angle from each orientation to the convex hull of its
        nearest training samples (0 inside). ``is_valid`` is ``hull_distance
        <= margin * h_``, so one call gives validity for every margin."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        if self.status_ == "static":  # the angle to the nearest recorded rotation
            d = np.maximum(inner.signed_distance(arr) + inner.tol, 0.0)
        else:
            d = inner.hull_distance(arr)
        return output_rows(np.degrees(d) if degrees else d, single)

    def limbs(self, q=None, *, scalar_first: bool = False):
        """Limb directions (the rest axis rotated) of ``q``, or of the
        training samples when ``q`` is None."""
        self._fitted()
        if self.axis_ is None:
            raise InvalidParameterError("This LearnedConstraint has no rest axis (axis=None, e.g. a leaf joint); limb "
                                        "directions need one: refit with axis=(x, y, z), or pass --axis X,Y,Z.")
        arr, single = (self.samples_, False) if q is None else as_quats(q, scalar_first=scalar_first)
        limbs = _core.quat_to_limbs(np.ascontiguousarray(arr), tuple(self.axis_))
        return limbs[0] if single else limbs

    def calibrate(self, recall=0.99, *, groups=None, folds=5):
        """Choose ``margin`` so that a fraction ``recall`` of held-out
        training orientations is accepted, and return ``self``.

        The samples are split into ``groups`` (one label per sample, for
        example the file or clip each frame came from; at least two
        distinct labels), or else into ``folds`` contiguous blocks in the
        order given (recorded frames: neighbouring frames must not be both
        trained on and held out, or the estimate is far too optimistic).
        Each part is held out in turn from a map refitted with the same
        parameters on the rest; its ``hull_distance / h`` values are pooled
        and ``margin`` is their ``recall`` quantile. Held-out rows farther
        than ``locality_`` from every sample of the refit are outside at any
        margin; when more than ``1 - recall`` of them are, the margin is
        the one that accepts all the rest, and ``calibration_`` records the
        share accepted as ``"recall_reached"``. The refits use seeds
        derived from ``random_state``. Results are in ``calibration_``.
        """
        self._fitted()
        recall = check_float(recall, "recall", 0.0, 1.0, lo_open=True)
        if self.status_ == "static":
            # Nothing to calibrate: validity is within static_tol.
            self.calibration_ = {"recall": recall, "parts": 0, "split": "static joint", "margin": self.margin,
                                 "margin_deg": float(self.static_tol), "held_out": 0}
            return self
        n = len(self.samples_)
        if groups is None:
            folds = check_int(folds, "folds", 2, n)
            labels = np.arange(n) * folds // n
        else:
            labels = np.asarray(groups)
            if labels.shape == (self.n_input_,) and self.n_input_ != n and self.kept_ is not None:
                labels = labels[self.kept_]  # one label per row given to fit: keep the kept rows'
            if labels.shape != (n,):
                raise InvalidParameterError(
                    f"groups has shape {labels.shape}; expected one label per row given to fit ({self.n_input_},) "
                    f"or per kept training sample ({n},)."
                )
            if len(np.unique(labels)) < 2:
                raise InvalidParameterError("groups holds one label; calibration needs at least two parts to hold out.")
        scores = []
        base = int(np.random.SeedSequence(self.som_.seed_).generate_state(1)[0])
        for i, g in enumerate(np.unique(labels)):
            held = labels == g
            if held.all() or not held.any():
                continue
            part = LearnedConstraint(**{**self.get_params(), "random_state": base + 1 + i, "progress": False})
            part.fit(self.samples_[~held])
            # A part that is static on its own (or has no spacing) is
            # measured in the whole model's h.
            h = part.h_ if part.status_ == "learned" and part.h_ > 0 else self.h_
            if not h > 0:
                raise InvalidParameterError("the training samples have no spacing (h = 0), so a margin in units of h "
                                            "is undefined; fit with min_spacing > 0 (the default drops repeats).")
            scores.append(part.hull_distance(self.samples_[held]) / h)
        s = np.concatenate(scores)
        margin = float(np.quantile(s, recall, method="higher"))
        beyond = None
        if not np.isfinite(margin):
            # Held-out rows beyond every local hull's reach (``locality_``)
            # are outside at any margin: take the margin that accepts all
            # the others, and record the share it does accept.
            finite = s[np.isfinite(s)]
            margin = float(finite.max()) if len(finite) else 0.0
            beyond = float(np.mean(s <= margin))
        self.margin = margin
        self.calibration_ = {
            "recall": recall,
            "parts": len(scores),
            "split": "groups" if groups is not None else f"{folds} contiguous blocks",
            "margin": self.margin,
            "margin_deg": float(np.degrees(self.margin * self.h_)),
            "held_out": int(len(s)),
        }
        if beyond is not None:
            self.calibration_["recall_reached"] = beyond
        self._fitted()
        return self

    # -- files -----------------------------------------------------------------------

    def save_with_source(self, path, source: dict) -> None:
        """:meth:`save` with metadata on where the data came from (files,
        joint), read back as ``source_``."""
        save_model(self, path, metadata=source)
        self.source_ = source


    def to_dict(self) -> dict:
        """The fitted constraint as a JSON-able dict: status, parameters,
        the samples and what was learned from them (the map's own dict,
        ``h``, each sample's node, which input rows were kept) and the
        calibration; a static model has no map. The body of its model file,
        which :func:`jointsom.io.save_model` writes after the file's head;
        :meth:`from_dict` reads it back exactly."""
        self._fitted()
        p = self.get_params()
        doc = {
            "status": self.status_,
            "params": {"k": p["k"], "margin": float(p["margin"]), "reach": p["reach"], "max_iter": p["max_iter"],
                       "mode": p["mode"], "axis": None if self.axis_ is None else [float(v) for v in self.axis_],
                       "min_spacing": float(p["min_spacing"]), "static_tol": float(p["static_tol"])},
            "n_input": int(self.n_input_),
            "spread": float(self.spread_),
        }
        if self.status_ == "static":
            doc["params"].update(shape=[p["rows"], p["cols"], p["layers"]], tol=float(p["tol"]),
                                 random_state=p["random_state"] if isinstance(p["random_state"], int) else None)
        else:
            doc.update(som=self.som_.to_dict(), h=self.h_, owners=self.owners_.tolist(),
                       kept=None if self.kept_ is None else self.kept_.tolist())
        doc.update(samples=self.samples_.tolist(), calibration=self.calibration_)
        return doc

    @classmethod
    def from_dict(cls, doc, *, schema_version=MODEL_SCHEMA_VERSION, path="model") -> "LearnedConstraint":
        """The fitted constraint that :meth:`to_dict` gave ``doc``; every
        field is checked, and the index is rebuilt from the stored map,
        samples and owners (its ``h`` must agree with the stored one).

        Parameters
        ----------
        doc : dict
            A learned model's document (other keys, such as a file's head,
            are ignored).
        schema_version : int, default=MODEL_SCHEMA_VERSION
            The document's version: 2 (no ``status``, ``min_spacing``,
            ``static_tol``, ``n_input``, ``spread``; every sample kept) or 3.
        path : str or path, default="model"
            What errors call the document (the file, when read from one).

        Raises
        ------
        ModelFileError
            A missing field, or one of the wrong type, shape or range, or
            samples, owners or map changed after the document was written.
        """
        status = _field(doc, "status", path) if schema_version >= 3 else "learned"
        if status not in ("learned", "static"):
            raise ModelFileError(f"{path}: field `status` is {status!r}; expected 'learned' or 'static'.")
        params = _typed(_field(doc, "params", path), (dict,), "params", path, "an object")
        if schema_version >= 3:
            extra = {k: _typed(_field(params, k, path, "params."), (int, float), f"params.{k}", path, "a number (degrees)")
                     for k in ("min_spacing", "static_tol")}
            n_input = _typed(_field(doc, "n_input", path), (int,), "n_input", path, "an integer")
            spread = _typed(_field(doc, "spread", path), (int, float), "spread", path, "a number (radians)")
        else:  # schema 2 kept every sample and knew no static joints
            extra, n_input, spread = {"min_spacing": 0.0}, None, None
        if status == "static":
            return cls._static_from_dict(doc, path, params, extra, n_input, spread)
        som = QuaternionSOM.from_dict(_typed(_field(doc, "som", path), (dict,), "som", path, "an object"),
                                      schema_version=schema_version, path=path, where="som.")
        kw = _query_params(params, path)
        axis = _axis_field(params, path)
        samples = _samples_field(doc, path)
        owners = _field(doc, "owners", path)
        if not isinstance(owners, list) or len(owners) != len(samples) or not all(
            isinstance(o, int) and not isinstance(o, bool) and 0 <= o < len(som.prototypes_) for o in owners
        ):
            raise ModelFileError(f"{path}: field `owners` must list one node index (0 to {len(som.prototypes_) - 1}) "
                                 f"per sample ({len(samples)}).")
        h = _typed(_field(doc, "h", path), (int, float), "h", path, "a number")
        cal = doc.get("calibration")
        try:
            model = cls(*som.shape_, **kw, **extra, axis=axis, tol=som.tol, random_state=som.seed_)
            model.axis_ = None if axis is None else np.asarray(as_axis(axis, "params.axis"))
            model._build(som, np.ascontiguousarray(samples), np.asarray(owners, dtype=np.uint32))
            model.n_input_ = len(samples) if n_input is None else n_input
            model.spread_ = _core.quat_spread(np.ascontiguousarray(samples)) if spread is None else float(spread)
            model.kept_ = np.arange(len(samples)) if n_input is None else _kept_field(doc, path, len(samples), n_input)
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        if not math.isclose(model.h_, h, rel_tol=1e-9, abs_tol=1e-15):
            raise ModelFileError(f"{path}: field `h` is {h!r} but the stored samples give {model.h_!r}; "
                                 "the samples, owners or map were changed after the file was written.")
        model.calibration_ = cal if isinstance(cal, dict) else None
        return model

    @classmethod
    def _static_from_dict(cls, doc, path, params, extra, n_input, spread):
        """A static joint's model: its parameters and reference rotations."""
        kw = _query_params(params, path)
        kw["tol"] = _typed(_field(params, "tol", path, "params."), (int, float), "params.tol", path, "a number >= 0")
        shape = _field(params, "shape", path, "params.")
        if not (isinstance(shape, list) and len(shape) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in shape)):
            raise ModelFileError(f"{path}: field `params.shape` is {shape!r}; expected [rows, cols, layers].")
        seed = params.get("random_state")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ModelFileError(f"{path}: field `params.random_state` is {seed!r}; expected an integer or null.")
        axis = _axis_field(params, path)
        samples = _samples_field(doc, path)
        try:
            model = cls(*shape, **kw, **extra, axis=axis, random_state=seed)
            model.axis_ = None if axis is None else np.asarray(as_axis(axis, "params.axis"))
            tol = float(np.radians(model.static_tol))
            model._set_static(_core.StaticJoint(np.ascontiguousarray(samples), tol))
        except ValueError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        if len(model.samples_) != len(samples):
            raise ModelFileError(f"{path}: field `samples` holds rotations within static_tol / 10 of each other; "
                                 "the file was changed after it was written.")
        model.n_input_, model.spread_, model.kept_ = n_input, float(spread), None
        cal = doc.get("calibration")
        model.calibration_ = cal if isinstance(cal, dict) else None
        return model

    def is_valid(self, q, *, scalar_first: bool = False):
        """Whether each orientation is inside the learned region."""
        inner = self._fitted()
        if self.status_ == "learned" and (one := one_quat(q, scalar_first)) is not None:
            r = inner.is_valid_one(one, UNIT_TOL)
            if r is not None:
                return np.bool_(r)
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_rows(inner.is_valid(arr), single)

    def correct(self, q, *, scalar_first: bool = False):
        """Valid orientations unchanged (bit for bit); invalid ones moved to
        the nearest point of the learned region, on its boundary (to within
        ``1e-3 * h_`` inside it; ``mode="paper"``: the winning prototype
        instead). Scalar-last ``(x, y, z, w)`` in and out unless
        ``scalar_first``.

        Known limits (pinned by strict-xfail tests in
        ``tests/unit/test_learned_properties.py``): a long step can land past
        a boundary that its path crossed earlier, up to about ``0.7 * h_``
        deeper (0 to 4 of about 2000 invalid cone queries per 2-D map; about
        3% of invalid queries within ``8 * h_`` of a 3-D swing-and-twist set
        at ``margin=0``); and a query far from the data can end up to about
        ``1.4 * h_`` farther away than its nearest training sample. The
        answer is always valid, but then not the nearest valid point."""
        inner = self._fitted()
        if self.mode == "paper" and self.status_ == "learned":
            return self.som_.correct(q, scalar_first=scalar_first)
        if self.status_ == "learned" and (one := one_quat(q, scalar_first)) is not None:
            r = inner.correct_one(one, UNIT_TOL)
            if r is not None:
                return r
        arr, single = as_quats(q, scalar_first=scalar_first)
        return output_quats(inner.correct(arr), single, scalar_first)

    def signed_distance(self, q, *, degrees: bool = False, scalar_first: bool = False):
        """Signed rotation angle to the learned boundary, negative inside:
        outside, the distance to the margin-inflated local hull; inside,
        minus the margin and the angle to the nearest boundary sample (so it
        falls with depth and serves as a soft penalty). Accurate to about
        ``h_``. Static: the angle to the nearest recorded rotation minus
        ``static_tol``."""
        inner = self._fitted()
        arr, single = as_quats(q, scalar_first=scalar_first)
        d = inner.signed_distance(arr)
        return output_rows(np.degrees(d) if degrees else d, single)


# -- fields of a learned model's document ----------------------------------------------


def _query_params(params, path):
    """``k``, ``reach``, ``max_iter``, ``margin`` and ``mode`` from a model
    document's ``params`` (learned and static models alike)."""
    kw = {k: _typed(_field(params, k, path, "params."), (int,), f"params.{k}", path, "an integer")
          for k in ("k", "reach", "max_iter")}
    for k, lo in (("k", 1), ("reach", 0), ("max_iter", 1)):
        if not lo <= kw[k] < 2**31:
            raise ModelFileError(f"{path}: field `params.{k}` is {kw[k]}; expected an integer >= {lo}.")
    kw["margin"] = _typed(_field(params, "margin", path, "params."), (int, float), "params.margin", path, "a number >= 0")
    kw["mode"] = _typed(_field(params, "mode", path, "params."), (str,), "params.mode", path, "'learned' or 'paper'")
    if kw["mode"] not in ("learned", "paper"):
        raise ModelFileError(f"{path}: field `params.mode` is {kw['mode']!r}; expected 'learned' or 'paper'.")
    return kw


def _axis_field(params, path):
    axis = _field(params, "axis", path, "params.")
    return None if axis is None else _array(axis, (3,), "params.axis", path, "3 numbers (the rest axis) or null")


def _samples_field(doc, path):
    samples = _array(_field(doc, "samples", path), (None, 4), "samples", path, "an (n, 4) array of unit quaternions")
    if len(samples) == 0:
        raise ModelFileError(f"{path}: field `samples` is empty; expected the training orientations.")
    with np.errstate(over="ignore", invalid="ignore"):  # huge rows: norm inf, reported below
        norms = np.linalg.norm(samples, axis=1)
    if not (np.abs(norms - 1) <= UNIT_TOL).all():
        i = int(np.argmax(np.abs(norms - 1)))
        raise ModelFileError(f"{path}: field `samples` row {i} has norm {float(norms[i])!r}; expected unit quaternions "
                             f"(|norm - 1| <= {UNIT_TOL:g}).")
    return samples


def _kept_field(doc, path, n, n_input):
    kept = doc.get("kept")
    if kept is None:
        return None
    if not (isinstance(kept, list) and len(kept) == n and all(isinstance(k, int) and not isinstance(k, bool) for k in kept)
            and all(0 <= a < b for a, b in zip(kept, kept[1:])) and (not kept or 0 <= kept[0] and kept[-1] < n_input)):
        raise ModelFileError(f"{path}: field `kept` must list, ascending, which of the {n_input} input rows are the "
                             f"{n} samples.")
    return np.asarray(kept, dtype=np.intp)
