"""jointsom: learn the range of motion of an anatomical joint from recorded
orientations with quaternion self-organizing maps (Jenkins & Dacey), tell
whether an orientation is valid, and correct it.

Quaternion convention, everywhere: **scalar-last** ``(x, y, z, w)`` as in
``scipy.spatial.transform.Rotation``; pass ``scalar_first=True`` for
``(w, x, y, z)``; ``Rotation`` objects are accepted. Hamilton product,
active rotations. The limb's rest axis is +x unless an ``axis`` is given.
"""

__version__ = "0.1.0"

from .constraint import (
    BOUNDARY_TOL,
    ConeConstraint,
    ConeMinusConeConstraint,
    EllipticConeConstraint,
    SwingTwistConstraint,
)
from .errors import (
    DataFileError,
    InvalidParameterError,
    InvalidQuaternionError,
    ModelFileError,
    NonUnitQuaternionWarning,
    NotFittedError,
    QuaternionTypeError,
)
from .io import load_model, read_quaternions, save_model, write_quaternions_csv
from .learned import LearnedConstraint
from .threads import get_num_threads, num_threads, set_num_threads
from .metrics import evaluate
from .motion import BvhMotion, MotionFileError, read_bvh, read_deepmimic
from .quat import (
    X_AXIS,
    align_hemisphere,
    angle_between,
    canonical,
    conjugate,
    from_limb,
    limb,
    multiply,
    normalize,
    rotate,
    swing_twist,
    twist_angle,
)
from .sampling import sample_cone, sample_cone_directions, sample_sphere, sample_sphere_directions
from .som import QuaternionSOM

__all__ = [
    "set_num_threads",
    "get_num_threads",
    "num_threads",
    "__version__",
    "QuaternionSOM",
    "LearnedConstraint",
    "ConeConstraint",
    "EllipticConeConstraint",
    "ConeMinusConeConstraint",
    "SwingTwistConstraint",
    "BOUNDARY_TOL",
    "evaluate",
    "sample_cone",
    "sample_cone_directions",
    "sample_sphere",
    "sample_sphere_directions",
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
    "read_bvh",
    "read_deepmimic",
    "BvhMotion",
    "MotionFileError",
    "load_model",
    "save_model",
    "read_quaternions",
    "write_quaternions_csv",
    "InvalidQuaternionError",
    "InvalidParameterError",
    "QuaternionTypeError",
    "DataFileError",
    "ModelFileError",
    "NotFittedError",
    "NonUnitQuaternionWarning",
]
