"""The model file's document: its format name and schema version, and
readers of its fields that name the broken field in their errors.

:mod:`jointsom.io` writes and reads the JSON text and checks the head
(``format``, ``schema_version``, ``model``, ``quaternion_order``); each
model class turns its own part of the document into a fitted model
(``to_dict`` / ``from_dict``) with the readers here. Every error is a
:class:`~jointsom.errors.ModelFileError` that starts with ``path`` (what
the document is called: the file's path when it comes from a file) and
names the field with its prefix ``where`` (``"som."`` for the map inside a
learned model).
"""

from __future__ import annotations

import numpy as np

from .errors import ModelFileError

__all__ = ["MODEL_FORMAT", "MODEL_SCHEMA_VERSION", "field", "typed", "array"]

MODEL_FORMAT = "jointsom-model"
#: 2 added LearnedConstraint models (with their samples); version 1 files (maps) are still read.
#: 3: learned models record ``status`` ("learned" or "static"),
#: ``min_spacing``, ``static_tol``, ``n_input`` and ``spread``; ``axis`` may
#: be null; a static model has no map.
MODEL_SCHEMA_VERSION = 3


def field(doc, key, path, where=""):
    """``doc[key]``, or an error naming the missing field ``where + key``."""
    if not isinstance(doc, dict) or key not in doc:
        raise ModelFileError(f"{path}: missing field `{where}{key}`; the file is not a complete jointsom model.")
    return doc[key]


def typed(value, types, name, path, what):
    """``value`` if it is one of ``types`` (a bool only where ``bool`` is
    listed), else an error saying field ``name`` should be ``what``."""
    if isinstance(value, bool) and bool not in types or not isinstance(value, types):
        raise ModelFileError(f"{path}: field `{name}` is {value!r}; expected {what}.")
    return value


def array(value, shape, name, path, what):
    """``value`` as a float64 array of ``shape`` (``None``: any length) of
    finite numbers, else an error naming field ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelFileError(f"{path}: field `{name}` is not a rectangular array of numbers; expected {what}.") from None
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise ModelFileError(f"{path}: field `{name}` has shape {arr.shape}; expected {what}.")
    if not np.isfinite(arr).all():
        raise ModelFileError(f"{path}: field `{name}` holds non-finite numbers; expected finite values.")
    return arr
