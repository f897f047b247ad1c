"""Exception and warning types raised by jointsom.

Every error says what was expected, what came, and how to fix it. All are
subclasses of ``ValueError`` or ``TypeError``, so generic handlers still
work, but each rule has a type of its own to catch.
"""

from ._core import InvalidParameterError, InvalidQuaternionError

__all__ = [
    "InvalidQuaternionError",
    "InvalidParameterError",
    "QuaternionTypeError",
    "DataFileError",
    "ModelFileError",
    "NotFittedError",
    "NonUnitQuaternionWarning",
]

# InvalidQuaternionError(ValueError): NaN/inf, zero norm, wrong shape, empty.
# InvalidParameterError(ValueError): a parameter outside its range.
# Both are defined in the Rust extension so that its errors map onto them.


class QuaternionTypeError(TypeError):
    """Quaternion input of a type or dtype that cannot hold real numbers."""


class DataFileError(ValueError):
    """A data file (CSV, NPY) that cannot be read as quaternions."""


class ModelFileError(ValueError):
    """A model file that is not a valid jointsom model of a version we read."""


class NotFittedError(ValueError, AttributeError):
    """A model used before ``fit`` (scikit-learn's convention)."""


class NonUnitQuaternionWarning(UserWarning):
    """Some input quaternions were not unit length and were normalised."""
