"""The estimator base class: parameters, ``repr`` and the fitted check,
written once (scikit-learn's ``BaseEstimator`` contract).

A subclass's ``__init__`` only stores each of its arguments under the same
name; the parameters are read from its signature, in signature order.
Learned state ends in ``_`` and is set by ``fit`` (or ``from_dict``).
"""

from __future__ import annotations

import inspect

import numpy as np

from .errors import InvalidParameterError, NotFittedError

__all__ = ["BaseEstimator"]


class BaseEstimator:
    """``get_params``, ``set_params``, ``__repr__`` and ``_check_fitted``
    for the estimators (:class:`~jointsom.QuaternionSOM`,
    :class:`~jointsom.LearnedConstraint`).

    Examples
    --------
    >>> import jointsom as js
    >>> som = js.QuaternionSOM(10, 10, random_state=0)
    >>> som
    QuaternionSOM(rows=10, cols=10, random_state=0)
    >>> som.set_params(rows=12).get_params()["rows"]
    12
    """

    @classmethod
    def _get_param_names(cls) -> tuple[str, ...]:
        """The parameters of ``__init__``, in signature order."""
        names = []
        for p in inspect.signature(cls.__init__).parameters.values():
            if p.name == "self":
                continue
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{cls.__name__}.__init__ must name every parameter (no *args or **kwargs), "
                                f"found {p}.")
            names.append(p.name)
        return tuple(names)

    @classmethod
    def _param_defaults(cls) -> dict:
        return {p.name: p.default for p in inspect.signature(cls.__init__).parameters.values() if p.name != "self"}

    def get_params(self, deep: bool = True) -> dict:
        """The parameters, ``{name: value}`` in ``__init__``'s order.

        Parameters
        ----------
        deep : bool, default=True
            Accepted for scikit-learn compatibility; no parameter is itself
            an estimator, so it changes nothing.
        """
        return {k: getattr(self, k) for k in self._get_param_names()}

    def set_params(self, **params):
        """Set parameters by name and return ``self``; checked by the next
        ``fit`` (or, for ``margin``, the next query).

        Raises
        ------
        InvalidParameterError
            A name that is not a parameter (nothing is set then).
        """
        names = self._get_param_names()
        unknown = [k for k in params if k not in names]
        if unknown:
            raise InvalidParameterError(f"Unknown parameter {unknown[0]!r} of {type(self).__name__}; expected one "
                                        f"of {', '.join(names)}.")
        for k, v in params.items():
            setattr(self, k, v)
        return self

    def __repr__(self):
        defaults = self._param_defaults()
        changed = [f"{k}={v!r}" for k, v in self.get_params().items() if _differs(v, defaults[k])]
        return f"{type(self).__name__}({', '.join(changed)})"

    def _check_fitted(self, attr: str):
        """The fitted attribute ``attr``, or a :class:`NotFittedError`."""
        value = getattr(self, attr, None)
        if value is None:
            name = type(self).__name__
            raise NotFittedError(f"This {name} is not fitted yet; call fit(q) or {name}.load(path) first.")
        return value


def _differs(value, default) -> bool:
    """Whether a parameter differs from its default (arrays and tuples by
    value: an axis given as an array equal to the default tuple does not)."""
    if value is default:
        return False
    if isinstance(value, (np.ndarray, tuple, list)) or isinstance(default, (np.ndarray, tuple, list)):
        try:
            return not (np.shape(value) == np.shape(default) and np.array_equal(value, default))
        except (TypeError, ValueError):
            return True
    try:
        return bool(value != default)
    except (TypeError, ValueError):
        return True
