//! `jointsom._core`: PyO3 wrappers over `jointsom-core`, and the mapping of
//! its errors to Python exceptions. No numerics live here.
//!
//! Every array argument is a C-contiguous float64 array; quaternions are
//! `(n, 4)` scalar-last `(x, y, z, w)`, vectors `(n, 3)`. The Python layer
//! (`jointsom._validation`) converts user input into that form first.

use jointsom_core::constraint::{ConeConstraint, Constraint, SignedDistance};
use jointsom_core::learned::{LearnedConstraint, LearnedParams};
use jointsom_core::quat::{quats_from_flat, vec3s_from_flat, Quat, Vec3};
use jointsom_core::region::{Cap, CapMinusCap, EllipticCap, SwingConstraint, SwingTwist};
use jointsom_core::som::{self, Lattice, Schedule, SignMode, Som, SomParams, TrainingRng};
use jointsom_core::{batch, Error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod hinge;

create_exception!(
    jointsom,
    InvalidQuaternionError,
    PyValueError,
    "A quaternion input that is not a usable rotation (NaN, infinity, zero norm, wrong shape)."
);
create_exception!(jointsom, InvalidParameterError, PyValueError, "A parameter outside its allowed range.");

pub(crate) type Quats<'py> = Bound<'py, PyArray2<f64>>;
pub(crate) type Floats<'py> = Bound<'py, PyArray1<f64>>;

pub(crate) fn to_py(e: Error) -> PyErr {
    match e {
        Error::ZeroNorm { .. } | Error::NonFinite { .. } | Error::Empty { .. } => InvalidQuaternionError::new_err(e.to_string()),
        Error::LengthMismatch { .. } | Error::InvalidParameter { .. } => InvalidParameterError::new_err(e.to_string()),
        Error::Cancelled => PyKeyboardInterrupt::new_err(e.to_string()),
    }
}

pub(crate) fn quats<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<&'a [Quat]> {
    if a.shape()[1] != 4 {
        return Err(InvalidQuaternionError::new_err(format!("{name}: expected shape (n, 4), got {:?}", a.shape())));
    }
    let flat = a.as_slice().map_err(|_| InvalidQuaternionError::new_err(format!("{name}: expected a C-contiguous array")))?;
    Ok(quats_from_flat(flat).expect("shape (n, 4)"))
}

/// One quaternion (a C-contiguous (4,) array, scalar-last) if it is what
/// the array path would use unchanged: finite, non-zero and within
/// `unit_tol` of unit length by [`batch::scan`] (`None` otherwise, for the
/// Python wrapper's full path, which names the problem or normalises).
fn one_quat(a: &numpy::PyReadonlyArray1<'_, f64>, unit_tol: f64) -> Option<Quat> {
    let flat = a.as_slice().ok()?;
    let q = *quats_from_flat(flat).filter(|_| flat.len() == 4)?.first()?;
    let s = batch::scan(std::slice::from_ref(&q), unit_tol);
    (s.first_non_finite.is_none() && s.first_zero.is_none() && s.maybe_non_unit == 0).then_some(q)
}

fn vecs<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<&'a [Vec3]> {
    if a.shape()[1] != 3 {
        return Err(InvalidQuaternionError::new_err(format!("{name}: expected shape (n, 3), got {:?}", a.shape())));
    }
    let flat = a.as_slice().map_err(|_| InvalidQuaternionError::new_err(format!("{name}: expected a C-contiguous array")))?;
    Ok(vec3s_from_flat(flat).expect("shape (n, 3)"))
}

fn same_len(a: usize, b: usize) -> PyResult<()> {
    if a == b {
        Ok(())
    } else {
        Err(to_py(Error::LengthMismatch { what: "paired inputs", left: a, right: b }))
    }
}

/// Releases the GIL and runs `f` on the configured thread pool.
pub(crate) fn detach<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> T {
    py.detach(|| jointsom_core::parallel::install(f))
}

/// Threads for batch calls (0: one per core). Results do not depend on it.
#[pyfunction]
fn set_num_threads(n: usize) -> PyResult<()> {
    jointsom_core::parallel::set_num_threads(n).map_err(to_py)
}

/// Threads batch calls use now.
#[pyfunction]
fn get_num_threads() -> usize {
    jointsom_core::parallel::num_threads()
}

fn quat_array(py: Python<'_>, q: Vec<Quat>) -> Bound<'_, PyArray2<f64>> {
    let n = q.len();
    let flat: Vec<f64> = bytemuck::allocation::cast_vec(q);
    Array2::from_shape_vec((n, 4), flat).expect("n x 4").into_pyarray(py)
}

fn vec_array(py: Python<'_>, v: Vec<Vec3>) -> Bound<'_, PyArray2<f64>> {
    let n = v.len();
    let flat: Vec<f64> = bytemuck::allocation::cast_vec(v);
    Array2::from_shape_vec((n, 3), flat).expect("n x 3").into_pyarray(py)
}

fn axis3(axis: [f64; 3]) -> PyResult<Vec3> {
    Vec3::new(axis[0], axis[1], axis[2])
        .try_normalize()
        .map_err(|_| InvalidParameterError::new_err(format!("axis: expected a finite non-zero 3-vector, got {axis:?}")))
}

fn sign_mode(strict: bool) -> SignMode {
    if strict {
        SignMode::Strict
    } else {
        SignMode::Nearest
    }
}

/// Hamilton products a[i] * b[i] of (n, 4) scalar-last arrays.
#[pyfunction]
fn quat_multiply<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (a, b) = (quats(&a, "a")?, quats(&b, "b")?);
    same_len(a.len(), b.len())?;
    let r = detach(py, || batch::multiply(a, b));
    Ok(quat_array(py, r))
}

/// Conjugates of (n, 4) scalar-last quaternions.
#[pyfunction]
fn quat_conjugate<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let q = quats(&q, "q")?;
    let r = detach(py, || batch::map(q, |q| q.conjugate()));
    Ok(quat_array(py, r))
}

/// One parallel pass over `q`: `(first non-finite row or -1, first zero
/// row or -1, rows that may be non-unit)`.
#[pyfunction]
fn quat_scan(py: Python<'_>, q: PyReadonlyArray2<'_, f64>, unit_tol: f64) -> PyResult<(i64, i64, usize)> {
    let q = quats(&q, "q")?;
    let s = detach(py, || batch::scan(q, unit_tol));
    let idx = |o: Option<usize>| o.map_or(-1, |i| i as i64);
    Ok((idx(s.first_non_finite), idx(s.first_zero), s.maybe_non_unit))
}

/// Unit quaternions along each row; zero-norm or non-finite rows raise.
#[pyfunction]
fn quat_normalize<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let mut r = quats(&q, "q")?.to_vec();
    jointsom_core::quat::normalize_all(&mut r).map_err(to_py)?;
    Ok(quat_array(py, r))
}

/// Canonical representatives (w > 0, scipy's rule when w == 0).
#[pyfunction]
fn quat_canonical<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let q = quats(&q, "q")?;
    let r = detach(py, || batch::map(q, |q| q.canonical()));
    Ok(quat_array(py, r))
}

/// q[i] applied to v[i] (active rotation).
#[pyfunction]
fn quat_rotate<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>, v: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (q, v) = (quats(&q, "q")?, vecs(&v, "v")?);
    same_len(q.len(), v.len())?;
    let r = detach(py, || batch::rotate(q, v));
    Ok(vec_array(py, r))
}

/// Rotation angles (radians, [0, pi]) between a[i] and b[i].
#[pyfunction]
fn quat_angle_between<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (a, b) = (quats(&a, "a")?, quats(&b, "b")?);
    same_len(a.len(), b.len())?;
    let r = detach(py, || batch::angle_between(a, b));
    Ok(r.into_pyarray(py))
}

/// Limb directions: `axis` rotated by each quaternion.
#[pyfunction]
fn quat_to_limbs<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>, axis: [f64; 3]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (q, axis) = (quats(&q, "q")?, axis3(axis)?);
    let r = detach(py, || batch::limbs(q, axis));
    Ok(vec_array(py, r))
}

/// Shortest-arc quaternions from `axis` to each unit limb direction.
#[pyfunction]
fn limbs_to_quat<'py>(py: Python<'py>, v: PyReadonlyArray2<'py, f64>, axis: [f64; 3]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (v, axis) = (vecs(&v, "v")?, axis3(axis)?);
    let r = detach(py, || batch::from_limbs(v, axis));
    Ok(quat_array(py, r))
}

/// Swing-twist split about `axis`: (swing, twist), q = swing * twist.
#[pyfunction]
fn quat_swing_twist<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>, axis: [f64; 3]) -> PyResult<(Quats<'py>, Quats<'py>)> {
    let (q, axis) = (quats(&q, "q")?, axis3(axis)?);
    let (s, t) = detach(py, || batch::swing_twist(q, axis));
    Ok((quat_array(py, s), quat_array(py, t)))
}

/// Signed twist angles (radians, (-pi, pi]) about `axis`.
#[pyfunction]
fn quat_twist_angle<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>, axis: [f64; 3]) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (q, axis) = (quats(&q, "q")?, axis3(axis)?);
    let r = detach(py, || batch::map(q, |q| q.twist_angle(axis)));
    Ok(r.into_pyarray(py))
}

/// The log map at `p` of each row of `q`: the rotation vector (axis times
/// angle, radians) of `p* q`, `q`'s sign taken nearest `p`
/// (`jointsom_core::learned::tangent`).
#[pyfunction]
fn quat_log_at<'py>(py: Python<'py>, p: [f64; 4], q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = unit_quat(p, "p")?;
    let q = quats(&q, "q")?;
    let r = detach(py, || batch::map(q, |x| jointsom_core::learned::tangent(p, *x)));
    Ok(vec_array(py, r))
}

/// The exp map at `p` of each rotation vector of `t`: `p` turned by it
/// (`jointsom_core::learned::exp_at`).
#[pyfunction]
fn quat_exp_at<'py>(py: Python<'py>, p: [f64; 4], t: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
    let p = unit_quat(p, "p")?;
    let t = vecs(&t, "t")?;
    let r = detach(py, || batch::map(t, |v| jointsom_core::learned::exp_at(p, *v)));
    Ok(quat_array(py, r))
}

/// `p` as a unit quaternion (x, y, z, w), or an error naming it.
fn unit_quat(p: [f64; 4], name: &str) -> PyResult<Quat> {
    let q = Quat::from_xyzw(p[0], p[1], p[2], p[3]);
    if !p.iter().all(|v| v.is_finite()) || (q.norm_squared() - 1.0).abs() > 1e-9 {
        return Err(InvalidQuaternionError::new_err(format!("{name}: expected a unit quaternion (x, y, z, w), got {p:?}")));
    }
    Ok(q)
}

/// Lee's conic constraint; the ideal the paper measures against.
#[pyclass(module = "jointsom._core", frozen)]
struct Cone {
    inner: ConeConstraint,
}

#[pymethods]
impl Cone {
    #[new]
    fn new(axis: [f64; 3], max_angle: f64) -> PyResult<Self> {
        let inner = ConeConstraint::new(Vec3::new(axis[0], axis[1], axis[2]), max_angle).map_err(to_py)?;
        Ok(Cone { inner })
    }

    fn swing_angle<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = quats(&q, "q")?;
        let c = self.inner;
        let r = detach(py, || batch::map(q, |q| c.swing_angle(*q)));
        Ok(r.into_pyarray(py))
    }

    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }
}

fn vec3(v: [f64; 3]) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

/// `c.is_valid` of every row of `q` ((n, 4) scalar-last), off the GIL:
/// the `is_valid` method of every constraint class.
pub(crate) fn is_valid_rows<'py>(
    py: Python<'py>,
    c: &impl Constraint,
    q: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let q = quats(&q, "q")?;
    let r = detach(py, || c.is_valid_all(q));
    Ok(r.into_pyarray(py))
}

/// `c.correct` of every row, likewise.
pub(crate) fn correct_rows<'py>(py: Python<'py>, c: &impl Constraint, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
    let q = quats(&q, "q")?;
    let r = detach(py, || c.correct_all(q));
    Ok(quat_array(py, r))
}

/// `c.signed_distance` of every row, likewise.
pub(crate) fn signed_distance_rows<'py>(py: Python<'py>, c: &impl SignedDistance, q: PyReadonlyArray2<'py, f64>) -> PyResult<Floats<'py>> {
    let q = quats(&q, "q")?;
    let r = detach(py, || c.signed_distance_all(q));
    Ok(r.into_pyarray(py))
}

/// A joint that does not move: valid within `tol` radians of a recorded
/// rotation (`jointsom_core::fixed::StaticConstraint`).
#[pyclass(module = "jointsom._core", frozen)]
struct StaticJoint {
    inner: jointsom_core::fixed::StaticConstraint,
}

#[pymethods]
impl StaticJoint {
    #[new]
    fn new(samples: PyReadonlyArray2<'_, f64>, tol: f64) -> PyResult<Self> {
        let s = quats(&samples, "samples")?;
        Ok(StaticJoint { inner: jointsom_core::fixed::StaticConstraint::new(s, tol).map_err(to_py)? })
    }

    /// The kept reference rotations (n, 4), scalar-last.
    fn refs<'py>(&self, py: Python<'py>) -> Quats<'py> {
        quat_array(py, self.inner.refs().to_vec())
    }

    #[getter]
    fn tol(&self) -> f64 {
        self.inner.tol()
    }

    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }

    fn signed_distance<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Floats<'py>> {
        signed_distance_rows(py, &self.inner, q)
    }
}

/// Indices (ascending) of `q` thinned so that no two kept rotations are
/// within `min_angle` radians (`jointsom_core::fixed::thin`).
#[pyfunction]
fn quat_thin<'py>(py: Python<'py>, q: PyReadonlyArray2<'py, f64>, min_angle: f64) -> PyResult<Bound<'py, PyArray1<usize>>> {
    let q = quats(&q, "q")?;
    let r = py.detach(|| jointsom_core::fixed::thin(q, min_angle)).map_err(to_py)?;
    Ok(r.into_pyarray(py))
}

/// The largest rotation angle (radians) from the mean rotation of `q`
/// (`jointsom_core::fixed::spread`).
#[pyfunction]
fn quat_spread(q: PyReadonlyArray2<'_, f64>) -> PyResult<f64> {
    jointsom_core::fixed::spread(quats(&q, "q")?).map_err(to_py)
}

/// An elliptic swing cone (two half-angles); twist free.
#[pyclass(module = "jointsom._core", frozen)]
struct EllipticCone {
    inner: SwingConstraint<EllipticCap>,
}

#[pymethods]
impl EllipticCone {
    #[new]
    fn new(axis: [f64; 3], toward: [f64; 3], a: f64, b: f64) -> PyResult<Self> {
        let region = EllipticCap::new(vec3(axis), vec3(toward), a, b).map_err(to_py)?;
        Ok(EllipticCone { inner: SwingConstraint::new(vec3(axis), region).map_err(to_py)? })
    }

    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }

    fn signed_distance<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Floats<'py>> {
        signed_distance_rows(py, &self.inner, q)
    }
}

/// A swing cone with an offset cone removed (non-convex); twist free.
#[pyclass(module = "jointsom._core", frozen)]
struct ConeMinusCone {
    inner: SwingConstraint<CapMinusCap>,
}

#[pymethods]
impl ConeMinusCone {
    #[new]
    fn new(axis: [f64; 3], radius: f64, hole_center: [f64; 3], hole_radius: f64) -> PyResult<Self> {
        let outer = Cap::new(vec3(axis), radius).map_err(to_py)?;
        let hole = Cap::new(vec3(hole_center), hole_radius).map_err(to_py)?;
        let region = CapMinusCap::new(outer, hole).map_err(to_py)?;
        Ok(ConeMinusCone { inner: SwingConstraint::new(vec3(axis), region).map_err(to_py)? })
    }

    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }

    fn signed_distance<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Floats<'py>> {
        signed_distance_rows(py, &self.inner, q)
    }
}

/// Swing cone plus twist range (Lee's conic and axial constraints).
#[pyclass(module = "jointsom._core", frozen, name = "SwingTwist")]
struct PySwingTwist {
    inner: SwingTwist,
}

#[pymethods]
impl PySwingTwist {
    #[new]
    fn new(axis: [f64; 3], max_swing: f64, twist_min: f64, twist_max: f64) -> PyResult<Self> {
        Ok(PySwingTwist { inner: SwingTwist::new(vec3(axis), max_swing, twist_min, twist_max).map_err(to_py)? })
    }

    /// (swing angle, twist angle) per row, radians.
    fn angles<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<(Floats<'py>, Floats<'py>)> {
        let q = quats(&q, "q")?;
        let c = &self.inner;
        let (s, t): (Vec<f64>, Vec<f64>) = detach(py, || batch::map(q, |q| c.angles(*q))).into_iter().unzip();
        Ok((s.into_pyarray(py), t.into_pyarray(py)))
    }

    /// The engine-style correction: swing and twist clamped separately.
    fn clamp_separately<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = quats(&q, "q")?;
        let c = &self.inner;
        let r = detach(py, || batch::map(q, |q| c.clamp_separately(*q)));
        Ok(quat_array(py, r))
    }

    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }
}

/// A Kohonen map over quaternions (see `jointsom_core::som`).
#[pyclass(module = "jointsom._core", frozen, name = "Som")]
struct PySom {
    inner: Som,
}

fn lattice(shape: (usize, usize, usize)) -> Lattice {
    Lattice::cube(shape.0, shape.1, shape.2)
}

#[pymethods]
impl PySom {
    /// A map with given weights: shape (rows, cols, layers), prototypes (n, 4).
    #[new]
    fn new(shape: (usize, usize, usize), prototypes: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let p = quats(&prototypes, "prototypes")?;
        let inner = Som::from_prototypes(lattice(shape), p).map_err(to_py)?;
        Ok(PySom { inner })
    }

    /// Trains a map. `schedule` holds the eight Schedule fields; `progress`
    /// is None or a callable taking (epoch, max_epochs, lr, radius, changed)
    /// and returning a truthy value to go on; `tol` the convergence
    /// tolerance (`SomParams::tol`). Returns (Som, summary dict).
    #[staticmethod]
    #[pyo3(signature = (shape, schedule, max_epochs, init_range, data, seed, progress=None, tol=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn train<'py>(
        py: Python<'py>,
        shape: (usize, usize, usize),
        schedule: &Bound<'py, PyDict>,
        max_epochs: usize,
        init_range: f64,
        data: PyReadonlyArray2<'py, f64>,
        seed: u64,
        progress: Option<Py<PyAny>>,
        tol: f64,
    ) -> PyResult<(PySom, Bound<'py, PyDict>)> {
        let get_f = |k: &str| -> PyResult<f64> {
            schedule.get_item(k)?.ok_or_else(|| InvalidParameterError::new_err(format!("schedule: missing field `{k}`")))?.extract()
        };
        let get_u = |k: &str| -> PyResult<usize> {
            schedule.get_item(k)?.ok_or_else(|| InvalidParameterError::new_err(format!("schedule: missing field `{k}`")))?.extract()
        };
        let params = SomParams {
            lattice: lattice(shape),
            schedule: Schedule {
                lr_initial: get_f("lr_initial")?,
                lr_min: get_f("lr_min")?,
                lr_factor: get_f("lr_factor")?,
                lr_period: get_u("lr_period")?,
                radius_initial: get_f("radius_initial")?,
                radius_min: get_f("radius_min")?,
                radius_factor: get_f("radius_factor")?,
                radius_period: get_u("radius_period")?,
            },
            max_epochs,
            init_range,
            tol,
        };
        let data = quats(&data, "data")?;
        let mut py_err: Option<PyErr> = None;
        let result = detach(py, || {
            som::train(&params, data, seed, &mut |r| {
                Python::attach(|py| {
                    let step = || -> PyResult<bool> {
                        py.check_signals()?;
                        match &progress {
                            None => Ok(true),
                            Some(cb) => cb.call1(py, (r.epoch, r.max_epochs, r.learning_rate, r.neighbourhood, r.changed))?.is_truthy(py),
                        }
                    };
                    match step() {
                        Ok(go_on) => go_on,
                        Err(e) => {
                            py_err = Some(e);
                            false
                        }
                    }
                })
            })
        });
        if let Some(e) = py_err {
            return Err(e);
        }
        let (som, summary) = result.map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("n_epochs", summary.n_epochs)?;
        d.set_item("converged", summary.converged)?;
        d.set_item("changed_last", summary.changed_last)?;
        d.set_item("winners", summary.winners.into_pyarray(py))?;
        Ok((PySom { inner: som }, d))
    }

    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let l = self.inner.lattice();
        (l.rows, l.cols, l.layers)
    }

    fn prototypes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        quat_array(py, self.inner.prototypes())
    }

    /// (index uint32, squared distance, flipped bool) per query row.
    #[allow(clippy::type_complexity)]
    fn winners<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        strict: bool,
    ) -> PyResult<(Bound<'py, PyArray1<u32>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>)> {
        let q = quats(&q, "q")?;
        let (mut idx, mut d, mut f) = (vec![0u32; q.len()], vec![0.0f64; q.len()], vec![false; q.len()]);
        detach(py, || self.inner.winners_into(q, sign_mode(strict), &mut idx, &mut d, &mut f));
        Ok((idx.into_pyarray(py), d.into_pyarray(py), f.into_pyarray(py)))
    }

    /// Winner indices only, as NumPy `intp` (what `QuaternionSOM.winner`
    /// returns), without the distance and flip columns.
    fn winner_indices<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>, strict: bool) -> PyResult<Bound<'py, PyArray1<isize>>> {
        let q = quats(&q, "q")?;
        let mut idx = vec![0isize; q.len()];
        detach(py, || self.inner.winners_map_into(q, sign_mode(strict), &mut idx, |w| w.index as isize));
        Ok(idx.into_pyarray(py))
    }

    /// [`Self::winner_indices`] of one quaternion ([`one_quat`]; `None`
    /// when it needs the full path): a single call's fast path.
    fn winner_one(&self, q: numpy::PyReadonlyArray1<'_, f64>, strict: bool, unit_tol: f64) -> Option<isize> {
        one_quat(&q, unit_tol).map(|q| self.inner.winner(q, sign_mode(strict)).index as isize)
    }

    /// [`Self::correct`] of one quaternion, as [`Self::winner_one`].
    fn correct_one<'py>(
        &self,
        py: Python<'py>,
        q: numpy::PyReadonlyArray1<'py, f64>,
        strict: bool,
        unit_tol: f64,
    ) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let Some(q) = one_quat(&q, unit_tol) else { return Ok(None) };
        let r = self.inner.correct(q, sign_mode(strict)).map_err(to_py)?;
        Ok(Some(r.to_array().to_vec().into_pyarray(py)))
    }

    /// The paper's correction: each query's winning prototype, normalised.
    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>, strict: bool) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = quats(&q, "q")?;
        let s = &self.inner;
        let r = detach(py, || s.correct_all(q, sign_mode(strict)));
        Ok(quat_array(py, r.map_err(to_py)?))
    }

    fn quantization_error(&self, py: Python<'_>, q: PyReadonlyArray2<'_, f64>, strict: bool) -> PyResult<f64> {
        let q = quats(&q, "q")?;
        detach(py, || self.inner.quantization_error(q, sign_mode(strict))).map_err(to_py)
    }

    fn topographic_error(&self, py: Python<'_>, q: PyReadonlyArray2<'_, f64>, strict: bool) -> PyResult<f64> {
        let q = quats(&q, "q")?;
        detach(py, || self.inner.topographic_error(q, sign_mode(strict))).map_err(to_py)
    }
}

/// The learned constraint (local tangent-space hulls, the map as index).
#[pyclass(module = "jointsom._core")]
struct Learned {
    inner: LearnedConstraint,
}

#[pymethods]
impl Learned {
    #[new]
    #[pyo3(signature = (som, samples, owners, k, margin, reach, max_iter))]
    fn new(
        som: &PySom,
        samples: PyReadonlyArray2<'_, f64>,
        owners: numpy::PyReadonlyArray1<'_, u32>,
        k: usize,
        margin: f64,
        reach: usize,
        max_iter: usize,
    ) -> PyResult<Self> {
        let samples = quats(&samples, "samples")?.to_vec();
        let owners = owners.as_slice().map_err(|_| InvalidParameterError::new_err("owners: expected a C-contiguous uint32 array"))?;
        let params = LearnedParams { k, margin, reach, max_iter };
        let inner = LearnedConstraint::new(som.inner.clone(), samples, owners, params).map_err(to_py)?;
        Ok(Learned { inner })
    }

    /// Median nearest-neighbour angle of the training samples (radians).
    #[getter]
    fn h(&self) -> f64 {
        self.inner.h()
    }

    /// How far beyond its nearest sample a hull may reach (radians).
    #[getter]
    fn locality(&self) -> f64 {
        self.inner.locality()
    }

    /// The margin in units of `h`.
    #[getter]
    fn margin(&self) -> f64 {
        self.inner.params().margin
    }

    fn set_margin(&mut self, margin: f64) -> PyResult<()> {
        self.inner.set_margin(margin).map_err(to_py)
    }

    /// The samples marked as lying on the learned boundary, (n, 4) scalar-last.
    fn boundary_samples<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        quat_array(py, self.inner.boundary_samples().to_vec())
    }

    fn hull_distance<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = quats(&q, "q")?;
        let c = &self.inner;
        let r = detach(py, || batch::map_coherent(q, |q| c.hull_distance(*q)));
        Ok(r.into_pyarray(py))
    }

    /// `is_valid` of one quaternion ([`one_quat`]; `None` when it needs
    /// the full path): a single call's fast path.
    fn is_valid_one(&self, q: numpy::PyReadonlyArray1<'_, f64>, unit_tol: f64) -> Option<bool> {
        one_quat(&q, unit_tol).map(|q| self.inner.is_valid(q))
    }

    /// `correct` of one quaternion, as [`Self::is_valid_one`].
    fn correct_one<'py>(&self, py: Python<'py>, q: numpy::PyReadonlyArray1<'py, f64>, unit_tol: f64) -> Option<Bound<'py, PyArray1<f64>>> {
        one_quat(&q, unit_tol).map(|q| self.inner.correct(q).to_array().to_vec().into_pyarray(py))
    }

    // The learned constraint reads a large model per query: its batches
    // run in Morton order, each query leaving a hint for the next (its
    // `Constraint` batch methods), returned in the input order.
    fn is_valid<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        is_valid_rows(py, &self.inner, q)
    }

    fn correct<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Quats<'py>> {
        correct_rows(py, &self.inner, q)
    }

    fn signed_distance<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<Floats<'py>> {
        signed_distance_rows(py, &self.inner, q)
    }
}

/// The random stream of a training run, for replaying it independently:
/// (initial weights (n_nodes, 4), orders (n_epochs, n_patterns) uint32).
#[pyfunction]
fn training_plan<'py>(
    py: Python<'py>,
    n_nodes: usize,
    init_range: f64,
    n_patterns: usize,
    n_epochs: usize,
    seed: u64,
) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<u32>>) {
    let mut rng = TrainingRng::new(seed);
    let init = rng.initial_weights(n_nodes, init_range);
    let mut orders = Array2::<u32>::zeros((n_epochs, n_patterns));
    let mut buf = vec![0u32; n_patterns];
    for mut row in orders.rows_mut() {
        rng.next_order(&mut buf);
        row.assign(&numpy::ndarray::ArrayView1::from(&buf[..]));
    }
    (quat_array(py, init), orders.into_pyarray(py))
}

/// The vector code in use and every level this CPU can run:
/// `{"level": ..., "kernel": ..., "levels": [...], "kernels": [...]}`
/// (levels `portable`/`avx2`/`avx512`; winner-search kernels
/// `scalar`/`avx2`/`avx2-f32`/`avx512`/`avx512-f32`, the f32 screen being
/// the default within a level). Every choice gives the same answers;
/// `JOINTSOM_SIMD` picks a lower level for everything, for measurements.
#[pyfunction]
fn simd_info(py: Python<'_>) -> PyResult<Bound<'_, pyo3::types::PyDict>> {
    use jointsom_core::simd::Level;
    use jointsom_core::som::winner::Kernel;
    let d = pyo3::types::PyDict::new(py);
    d.set_item("level", Level::best().name())?;
    d.set_item("kernel", Kernel::detect().name())?;
    d.set_item("levels", Level::available().into_iter().map(Level::name).collect::<Vec<_>>())?;
    d.set_item("kernels", Kernel::available().into_iter().map(Kernel::name).collect::<Vec<_>>())?;
    Ok(d)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InvalidQuaternionError", m.py().get_type::<InvalidQuaternionError>())?;
    m.add("InvalidParameterError", m.py().get_type::<InvalidParameterError>())?;
    m.add("BOUNDARY_TOL", jointsom_core::constraint::BOUNDARY_TOL)?;
    m.add_function(wrap_pyfunction!(quat_multiply, m)?)?;
    m.add_function(wrap_pyfunction!(quat_conjugate, m)?)?;
    m.add_function(wrap_pyfunction!(quat_normalize, m)?)?;
    m.add_function(wrap_pyfunction!(quat_scan, m)?)?;
    m.add_function(wrap_pyfunction!(set_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(get_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(quat_canonical, m)?)?;
    m.add_function(wrap_pyfunction!(quat_rotate, m)?)?;
    m.add_function(wrap_pyfunction!(quat_angle_between, m)?)?;
    m.add_function(wrap_pyfunction!(quat_to_limbs, m)?)?;
    m.add_function(wrap_pyfunction!(limbs_to_quat, m)?)?;
    m.add_function(wrap_pyfunction!(quat_swing_twist, m)?)?;
    m.add_function(wrap_pyfunction!(quat_twist_angle, m)?)?;
    m.add_function(wrap_pyfunction!(quat_log_at, m)?)?;
    m.add_function(wrap_pyfunction!(quat_exp_at, m)?)?;
    m.add_function(wrap_pyfunction!(training_plan, m)?)?;
    m.add_function(wrap_pyfunction!(simd_info, m)?)?;
    m.add_function(wrap_pyfunction!(quat_thin, m)?)?;
    m.add_function(wrap_pyfunction!(quat_spread, m)?)?;
    m.add_class::<StaticJoint>()?;
    m.add_class::<hinge::HingeJoint>()?;
    m.add_class::<Cone>()?;
    m.add_class::<EllipticCone>()?;
    m.add_class::<ConeMinusCone>()?;
    m.add_class::<PySwingTwist>()?;
    m.add_class::<Learned>()?;
    m.add_class::<PySom>()?;
    Ok(())
}
