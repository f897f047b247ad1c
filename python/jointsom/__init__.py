"""jointsom: learn the range of motion of an anatomical joint from recorded
orientations with quaternion self-organizing maps (Jenkins & Dacey), tell
whether an orientation is valid, and correct it.

Quaternion convention, everywhere: **scalar-last** ``(x, y, z, w)`` as in
``scipy.spatial.transform.Rotation``; pass ``scalar_first=True`` for
``(w, x, y, z)``; ``Rotation`` objects are accepted. Hamilton product,
active rotations. The limb's rest axis is +x unless an ``axis`` is given.

This namespace is the product: the estimators (:class:`QuaternionSOM`,
:class:`LearnedConstraint`, :class:`SkeletonConstraint` for a whole rig,
:class:`HingeConstraint` for one-angle joints,
and the engine-style limits :class:`SwingTwistLimit` and
:class:`EulerBoxLimit`), the exact constraints, quaternion math,
sampling, motion readers and files. Further modules: :mod:`jointsom.plots`
(figures of a learned region, ``pip install jointsom[plot]``),
:mod:`jointsom.executors` (local and ``dask://`` runs) and
:mod:`jointsom.cli`. The paper's experiments and benchmarks (Figure 2
sweeps, report, baselines, compare, recorded-motion evaluation) are the
subpackage :mod:`jointsom.paper` (``pip install jointsom[paper]``), which
``import jointsom`` does not import.
"""

from ._version import __version__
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
    MissingDependencyError,
    ModelFileError,
    NonUnitQuaternionWarning,
    NotFittedError,
    QuaternionTypeError,
)
from .io import load_model, read_quaternions, save_model, write_quaternions_csv
from .hinge import HingeConstraint
from .learned import LearnedConstraint
from .limits import EulerBoxLimit, SwingTwistLimit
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
from .skeleton import SkeletonConstraint, read_take
from .som import QuaternionSOM

__all__ = [
    "set_num_threads",
    "get_num_threads",
    "num_threads",
    "__version__",
    "QuaternionSOM",
    "LearnedConstraint",
    "SkeletonConstraint",
    "HingeConstraint",
    "SwingTwistLimit",
    "EulerBoxLimit",
    "read_take",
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
    "MissingDependencyError",
    "NotFittedError",
    "NonUnitQuaternionWarning",
]
