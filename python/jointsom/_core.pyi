# Type stubs of the private extension module built from crates/jointsom-py
# (src/lib.rs). Every quaternion array is C-contiguous float64 of shape
# (n, 4), scalar-last (x, y, z, w); every vector array (n, 3); every angle in
# radians. Use the public `jointsom` API, which converts and checks input,
# rather than calling these directly.
#
# tests/unit/test_stubs.py checks this file against the built module with
# `python -m mypy.stubtest jointsom._core`: after changing the bindings,
# rebuild and run that test.
#
# The classes are declared @final because PyO3 classes without `subclass`
# cannot be subclassed; constructors are written as `__new__`, which is what
# PyO3's `#[new]` defines. Every parameter can be passed by keyword.

from collections.abc import Callable
from typing import Final, TypedDict, final, type_check_only

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]
_Vec3 = tuple[float, float, float]

__all__ = [
    "InvalidQuaternionError",
    "InvalidParameterError",
    "BOUNDARY_TOL",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_scan",
    "set_num_threads",
    "get_num_threads",
    "quat_canonical",
    "quat_rotate",
    "quat_angle_between",
    "quat_to_limbs",
    "limbs_to_quat",
    "quat_swing_twist",
    "quat_twist_angle",
    "quat_log_at",
    "quat_exp_at",
    "training_plan",
    "simd_info",
    "quat_thin",
    "quat_spread",
    "StaticJoint",
    "HingeJoint",
    "Cone",
    "EllipticCone",
    "ConeMinusCone",
    "SwingTwist",
    "Learned",
    "Som",
]

class InvalidQuaternionError(ValueError):
    """A quaternion input that is not a usable rotation (NaN, infinity, zero
    norm, wrong shape)."""

class InvalidParameterError(ValueError):
    """A parameter outside its allowed range."""

BOUNDARY_TOL: Final[float]

# -- threads -------------------------------------------------------------------

def set_num_threads(n: int) -> None:
    """Threads for batch calls (0: one per core). Results do not depend on it."""

def get_num_threads() -> int:
    """Threads batch calls use now."""

# -- quaternion batches --------------------------------------------------------

def quat_multiply(a: _F64, b: _F64) -> _F64:
    """Hamilton products a[i] * b[i]."""

def quat_conjugate(q: _F64) -> _F64: ...
def quat_scan(q: _F64, unit_tol: float) -> tuple[int, int, int]:
    """One pass over `q`: (first non-finite row or -1, first zero row or -1,
    rows that may be non-unit)."""

def quat_normalize(q: _F64) -> _F64:
    """Unit quaternions along each row; zero-norm or non-finite rows raise."""

def quat_canonical(q: _F64) -> _F64:
    """Canonical representatives (w > 0, scipy's rule when w == 0)."""

def quat_rotate(q: _F64, v: _F64) -> _F64:
    """q[i] applied to v[i] (active rotation), shape (n, 3)."""

def quat_angle_between(a: _F64, b: _F64) -> _F64:
    """Rotation angles in [0, pi] between a[i] and b[i], shape (n,)."""

def quat_to_limbs(q: _F64, axis: _Vec3) -> _F64:
    """Limb directions: `axis` rotated by each quaternion, shape (n, 3)."""

def limbs_to_quat(v: _F64, axis: _Vec3) -> _F64:
    """Shortest-arc quaternions from `axis` to each unit limb direction."""

def quat_swing_twist(q: _F64, axis: _Vec3) -> tuple[_F64, _F64]:
    """Swing-twist split about `axis`: (swing, twist), q = swing * twist."""

def quat_twist_angle(q: _F64, axis: _Vec3) -> _F64:
    """Signed twist angles in (-pi, pi] about `axis`, shape (n,)."""

def quat_log_at(p: tuple[float, float, float, float], q: _F64) -> _F64:
    """Rotation vectors (n, 3), radians, of p* q with q's sign nearest p: the log map at p."""

def quat_exp_at(p: tuple[float, float, float, float], t: _F64) -> _F64:
    """p turned by each rotation vector of t (n, 3): the exp map at p, (n, 4)."""

def quat_thin(q: _F64, min_angle: float) -> npt.NDArray[np.uintp]:
    """Indices (ascending) of `q` thinned so that no two kept rotations are
    within `min_angle`."""

def quat_spread(q: _F64) -> float:
    """The largest rotation angle from the mean rotation of `q`."""

# -- SOM training stream and vector code ---------------------------------------

def training_plan(
    n_nodes: int, init_range: float, n_patterns: int, n_epochs: int, seed: int
) -> tuple[_F64, npt.NDArray[np.uint32]]:
    """The random stream of a training run: (initial weights (n_nodes, 4),
    orders (n_epochs, n_patterns))."""

@type_check_only
class _SimdInfo(TypedDict):
    level: str
    kernel: str
    levels: list[str]
    kernels: list[str]

def simd_info() -> _SimdInfo:
    """The vector code in use (`level`, `kernel`) and every query level and
    winner-search kernel this CPU can run (`levels`, `kernels`)."""

# -- exact constraints ---------------------------------------------------------

@final
class Cone:
    """Lee's conic constraint; the ideal the paper measures against."""

    def __new__(cls, axis: _Vec3, max_angle: float) -> Cone: ...
    def swing_angle(self, q: _F64) -> _F64: ...
    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...

@final
class StaticJoint:
    """A joint that does not move: valid within `tol` of a recorded rotation."""

    def __new__(cls, samples: _F64, tol: float) -> StaticJoint: ...
    def refs(self) -> _F64:
        """The kept reference rotations (n, 4), scalar-last."""

    @property
    def tol(self) -> float: ...
    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...
    def signed_distance(self, q: _F64) -> _F64: ...

@final
class HingeJoint:
    """A hinge (knee, elbow): rotations about `axis` by a hinge angle in
    [lo, hi] (an arc of the circle; lo, hi in [-2 pi, 2 pi], hi - lo at most
    2 pi), at most `off_axis_tol` off the axis."""

    def __new__(cls, axis: _Vec3, lo: float, hi: float, off_axis_tol: float) -> HingeJoint: ...
    @property
    def axis(self) -> _Vec3:
        """The hinge axis, unit length."""

    @property
    def lo(self) -> float: ...
    @property
    def hi(self) -> float: ...
    @property
    def off_axis_tol(self) -> float: ...
    def angles(self, q: _F64) -> tuple[_F64, _F64]:
        """(off-axis angle in [0, pi], hinge angle in (-pi, pi]) per row."""

    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...
    def signed_distance(self, q: _F64) -> _F64: ...

@final
class EllipticCone:
    """An elliptic swing cone (two half-angles); twist free."""

    def __new__(cls, axis: _Vec3, toward: _Vec3, a: float, b: float) -> EllipticCone: ...
    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...
    def signed_distance(self, q: _F64) -> _F64: ...

@final
class ConeMinusCone:
    """A swing cone with an offset cone removed (non-convex); twist free."""

    def __new__(cls, axis: _Vec3, radius: float, hole_center: _Vec3, hole_radius: float) -> ConeMinusCone: ...
    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...
    def signed_distance(self, q: _F64) -> _F64: ...

@final
class SwingTwist:
    """Swing cone plus twist range (Lee's conic and axial constraints)."""

    def __new__(cls, axis: _Vec3, max_swing: float, twist_min: float, twist_max: float) -> SwingTwist: ...
    def angles(self, q: _F64) -> tuple[_F64, _F64]:
        """(swing angle, twist angle) per row."""

    def clamp_separately(self, q: _F64) -> _F64:
        """The engine-style correction: swing and twist clamped separately."""

    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...

# -- the SOM and the learned constraint ----------------------------------------

@type_check_only
class _TrainSummary(TypedDict):
    n_epochs: int
    converged: bool
    changed_last: int
    winners: npt.NDArray[np.uint32]

@final
class Som:
    """A Kohonen map over quaternions."""

    def __new__(cls, shape: tuple[int, int, int], prototypes: _F64) -> Som:
        """A map with given weights: shape (rows, cols, layers), prototypes (n, 4)."""

    @staticmethod
    def train(
        shape: tuple[int, int, int],
        schedule: dict[str, float],
        max_epochs: int,
        init_range: float,
        data: _F64,
        seed: int,
        progress: Callable[[int, int, float, int, int], object] | None = None,
        tol: float = 0.0,
    ) -> tuple[Som, _TrainSummary]:
        """Trains a map. `schedule` holds the eight Schedule fields
        (`lr_initial`, `lr_min`, `lr_factor`, `lr_period`, `radius_initial`,
        `radius_min`, `radius_factor`, `radius_period`); `progress` is None or
        a callable taking (epoch, max_epochs, lr, radius, changed) and
        returning a truthy value to go on."""

    @property
    def shape(self) -> tuple[int, int, int]: ...
    def prototypes(self) -> _F64: ...
    def winners(
        self, q: _F64, strict: bool
    ) -> tuple[npt.NDArray[np.uint32], _F64, npt.NDArray[np.bool_]]:
        """(index, squared distance, flipped) per query row."""

    def winner_indices(self, q: _F64, strict: bool) -> npt.NDArray[np.intp]: ...
    def winner_one(self, q: _F64, strict: bool, unit_tol: float) -> int | None:
        """`winner_indices` of one (4,) quaternion; None when it needs the
        full path (non-finite, zero or non-unit)."""

    def correct_one(self, q: _F64, strict: bool, unit_tol: float) -> _F64 | None:
        """`correct` of one (4,) quaternion, as `winner_one`."""

    def correct(self, q: _F64, strict: bool) -> _F64:
        """The paper's correction: each query's winning prototype, normalised."""

    def quantization_error(self, q: _F64, strict: bool) -> float: ...
    def topographic_error(self, q: _F64, strict: bool) -> float: ...

@final
class Learned:
    """The learned constraint (local tangent-space hulls, the map as index)."""

    def __new__(
        cls,
        som: Som,
        samples: _F64,
        owners: npt.NDArray[np.uint32],
        k: int,
        margin: float,
        reach: int,
        max_iter: int,
    ) -> Learned: ...
    @property
    def h(self) -> float:
        """Median nearest-neighbour angle of the training samples."""

    @property
    def locality(self) -> float:
        """How far beyond its nearest sample a hull may reach."""

    @property
    def margin(self) -> float:
        """The margin in units of `h`."""

    def set_margin(self, margin: float) -> None: ...
    def boundary_samples(self) -> _F64:
        """The samples marked as lying on the learned boundary, (n, 4)."""

    def hull_distance(self, q: _F64) -> _F64: ...
    def is_valid_one(self, q: _F64, unit_tol: float) -> bool | None:
        """`is_valid` of one (4,) quaternion; None when it needs the full path."""

    def correct_one(self, q: _F64, unit_tol: float) -> _F64 | None:
        """`correct` of one (4,) quaternion, as `is_valid_one`."""

    def is_valid(self, q: _F64) -> npt.NDArray[np.bool_]: ...
    def correct(self, q: _F64) -> _F64: ...
    def signed_distance(self, q: _F64) -> _F64: ...
