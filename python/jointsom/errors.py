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
    "MotionFileError",
    "UnknownJointError",
    "ModelFileError",
    "NotAModelError",
    "OutputFormatError",
    "NumericalError",
    "NotFittedError",
    "MissingDependencyError",
    "RigMismatchError",
    "NonUnitQuaternionWarning",
]

# InvalidQuaternionError(ValueError): NaN/inf, zero norm, wrong shape, empty.
# InvalidParameterError(ValueError): a parameter outside its range.
# Both are defined in the Rust extension so that its errors map onto them.


class QuaternionTypeError(TypeError):
    """Quaternion input of a type or dtype that cannot hold real numbers."""


class DataFileError(ValueError):
    """A data file (CSV, NPY) that cannot be read as quaternions."""


class MotionFileError(DataFileError):
    """A motion file that does not follow its format (with the line number)."""


class UnknownJointError(MotionFileError):
    """A joint name the motion file does not have.

    ``joint`` is the name asked for, ``available`` the file's joint names
    in file order, ``suggestions`` the close names offered in the message
    (a match that differs only in case first).
    """

    def __init__(self, message, *, joint, available, suggestions):
        super().__init__(message)
        self.joint = joint
        self.available = list(available)
        self.suggestions = list(suggestions)


class ModelFileError(ValueError):
    """A model file that is not a valid jointsom model of a version we read."""


class NotAModelError(ModelFileError):
    """A file given as a model that is something else, typically a motion
    file passed in the model's place. ``kind`` says what it looks like
    (``"BVH motion file"``, ``"DeepMimic motion clip"``, ...)."""

    def __init__(self, message, *, kind):
        super().__init__(message)
        self.kind = kind


class OutputFormatError(ValueError):
    """An output file name whose suffix asks for a format the command does
    not write (``correct -o out.bvh``: ``correct`` writes CSV)."""


class NumericalError(ValueError):
    """A computation on the input produced NaN or infinity (one of NumPy's
    floating-point warnings, which the command line raises as this error
    instead of printing NumPy's text)."""


class NotFittedError(ValueError, AttributeError):
    """A model used before ``fit`` (scikit-learn's convention)."""


class MissingDependencyError(ImportError):
    """An optional dependency that a feature needs is not installed; the
    message names the extra that installs it (``pip install jointsom[plot]``).
    ``extra`` is that extra's name, ``name`` the module that failed to import."""

    def __init__(self, message, *, name, extra):
        super().__init__(message, name=name)
        self.extra = extra


class NonUnitQuaternionWarning(UserWarning):
    """Some input quaternions were not unit length and were normalised."""


class RestAxisWarning(UserWarning):
    """A BVH joint's rest axis was chosen among several child bones that
    point different ways (a hand's fingers, a spine's neck and clavicles):
    the message names the child used and how to override it (``--axis``)."""


class JointMismatchError(ValueError):
    """A model fitted on one joint applied to another (``check MODEL FILE
    --joint OTHER``): ``model_joint`` and ``joint`` name both; the command
    line's ``--any-joint`` allows it on purpose."""

    def __init__(self, message, *, model_joint, joint):
        super().__init__(message)
        self.model_joint = model_joint
        self.joint = joint


class RigMismatchError(ValueError):
    """A take whose rig (joint names and order, parents, channels, offsets)
    differs from the skeleton model's, or takes of different rigs fitted
    together: the message names the first difference."""
