//! `HingeJoint`: the binding of `jointsom_core::hinge::HingeConstraint`
//! (a knee or an elbow: one axis, a range of hinge angles).

use jointsom_core::batch;
use jointsom_core::hinge::HingeConstraint;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::{correct_rows, detach, is_valid_rows, quats, signed_distance_rows, to_py, Floats, Quats};

/// A hinge: rotations about `axis` by an angle in `[lo, hi]`, at most
/// `off_axis_tol` off the axis (radians; `jointsom_core::hinge`).
#[pyclass(module = "jointsom._core", frozen)]
pub(crate) struct HingeJoint {
    inner: HingeConstraint,
}

#[pymethods]
impl HingeJoint {
    #[new]
    fn new(axis: [f64; 3], lo: f64, hi: f64, off_axis_tol: f64) -> PyResult<Self> {
        Ok(HingeJoint { inner: HingeConstraint::new(axis, lo, hi, off_axis_tol).map_err(to_py)? })
    }

    /// The hinge axis, unit length.
    #[getter]
    fn axis(&self) -> (f64, f64, f64) {
        let a = self.inner.axis();
        (a.x, a.y, a.z)
    }

    #[getter]
    fn lo(&self) -> f64 {
        self.inner.lo()
    }

    #[getter]
    fn hi(&self) -> f64 {
        self.inner.hi()
    }

    #[getter]
    fn off_axis_tol(&self) -> f64 {
        self.inner.off_axis_tol()
    }

    /// (off-axis angle in [0, pi], hinge angle in (-pi, pi]) per row, radians.
    fn angles<'py>(&self, py: Python<'py>, q: PyReadonlyArray2<'py, f64>) -> PyResult<(Floats<'py>, Floats<'py>)> {
        let q = quats(&q, "q")?;
        let c = &self.inner;
        let (off, hinge): (Vec<f64>, Vec<f64>) = detach(py, || batch::map(q, |q| c.angles(*q))).into_iter().unzip();
        Ok((off.into_pyarray(py), hinge.into_pyarray(py)))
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
