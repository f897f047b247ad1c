//! Exact (analytic) joint constraints, the ideals learned models are
//! measured against.

use crate::error::{invalid, Result};
use crate::quat::{Quat, Vec3};
use rayon::prelude::*;

/// Slack, in radians, allowed on the boundary: an orientation whose swing
/// exceeds the range by no more than this is valid. It makes the output of
/// [`ConeConstraint::correct`] pass [`ConeConstraint::is_valid`] despite
/// rounding, and is far below any joint-angle accuracy that matters.
pub const BOUNDARY_TOL: f64 = 1e-12;

/// Lee's conic constraint: the limb (the rest `axis` rotated by `q`) may be
/// at most `max_angle` radians from the rest axis. Twist about the limb is
/// free.
///
/// # Examples
/// ```
/// use jointsom_core::constraint::ConeConstraint;
/// use jointsom_core::quat::{Quat, Vec3};
/// let cone = ConeConstraint::new(Vec3::X, 90f64.to_radians()).unwrap();
/// let q = Quat::from_axis_angle(Vec3::Z, 120f64.to_radians());
/// assert!(!cone.is_valid(q));
/// let c = cone.correct(q);
/// assert!((cone.swing_angle(c) - 90f64.to_radians()).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeConstraint {
    axis: Vec3,
    max_angle: f64,
}

impl ConeConstraint {
    /// A cone of half-angle `max_angle` (radians, in `[0, pi]`) about `axis`
    /// (any non-zero vector; it is normalised).
    ///
    /// # Errors
    /// A zero or non-finite axis, or an angle outside `[0, pi]`.
    pub fn new(axis: Vec3, max_angle: f64) -> Result<Self> {
        let axis = axis.try_normalize().map_err(|_| invalid("axis", "a finite non-zero 3-vector", format!("{axis:?}")))?;
        if !(max_angle.is_finite() && (0.0..=std::f64::consts::PI).contains(&max_angle)) {
            return Err(invalid("max_angle", "radians in [0, pi] (0 to 180 degrees)", max_angle));
        }
        Ok(ConeConstraint { axis, max_angle })
    }

    pub fn axis(&self) -> Vec3 {
        self.axis
    }

    pub fn max_angle(&self) -> f64 {
        self.max_angle
    }

    /// The angle in radians between the rest axis and the limb, in `[0, pi]`.
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn swing_angle(&self, q: Quat) -> f64 {
        self.axis.angle_to(q.rotate(self.axis))
    }

    /// Whether the limb lies inside the cone (within [`BOUNDARY_TOL`]).
    #[inline]
    pub fn is_valid(&self, q: Quat) -> bool {
        self.swing_angle(q) <= self.max_angle + BOUNDARY_TOL
    }

    /// The nearest valid orientation: a valid `q` is returned unchanged
    /// (bit for bit); an invalid one has its swing angle clamped to the
    /// range about the same swing axis, keeping its twist, and stays in the
    /// hemisphere of `q` (`dot(result, q) > 0`).
    ///
    /// A limb exactly opposite the rest axis has no defined swing axis; the
    /// swing part of the swing-twist split supplies one: the axis of the
    /// half turn, with the sign [`Quat::canonical`] gives it, so that `q`
    /// and `-q` are corrected to the same rotation (for a shortest arc from
    /// +x, its own axis).
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn correct(&self, q: Quat) -> Quat {
        if self.is_valid(q) {
            return q;
        }
        let (swing, twist) = q.swing_twist(self.axis);
        let v = swing.vector();
        let s = v.norm();
        // s > 0: the swing angle exceeds max_angle >= 0.
        let clamped = Quat::from_axis_angle(v.scale(1.0 / s), self.max_angle);
        clamped * twist
    }

    /// [`Self::is_valid`] over many quaternions, in parallel.
    pub fn is_valid_all(&self, qs: &[Quat]) -> Vec<bool> {
        qs.par_iter().with_min_len(1024).map(|&q| self.is_valid(q)).collect()
    }

    /// [`Self::correct`] over many quaternions, in parallel.
    pub fn correct_all(&self, qs: &[Quat]) -> Vec<Quat> {
        qs.par_iter().with_min_len(1024).map(|&q| self.correct(q)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(ConeConstraint::new(Vec3::new(0.0, 0.0, 0.0), 1.0).is_err());
        assert!(ConeConstraint::new(Vec3::X, -0.1).is_err());
        assert!(ConeConstraint::new(Vec3::X, 4.0).is_err());
        assert!(ConeConstraint::new(Vec3::X, f64::NAN).is_err());
    }

    #[test]
    fn valid_input_is_returned_bit_identical() {
        let cone = ConeConstraint::new(Vec3::X, 1.0).unwrap();
        let q = Quat::from_xyzw(0.1, 0.2, 0.3, 0.9).try_normalize().unwrap();
        assert!(cone.is_valid(q));
        assert_eq!(cone.correct(q).to_array(), q.to_array());
    }

    #[test]
    fn correction_keeps_twist_and_swing_axis() {
        let cone = ConeConstraint::new(Vec3::X, 0.5).unwrap();
        let swing = Quat::from_axis_angle(Vec3::new(0.0, 0.6, 0.8), 2.0);
        let twist = Quat::from_axis_angle(Vec3::X, 0.7);
        let c = cone.correct(swing * twist);
        let (cs, ct) = c.swing_twist(Vec3::X);
        assert!((cone.swing_angle(c) - 0.5).abs() < 1e-12);
        assert!((ct.angle_to(twist)).abs() < 1e-12);
        let axis = cs.vector().scale(1.0 / cs.vector().norm());
        assert!((axis - Vec3::new(0.0, 0.6, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn opposite_limb_is_corrected_onto_the_boundary() {
        let cone = ConeConstraint::new(Vec3::X, 1.2).unwrap();
        let q = Quat::shortest_arc(Vec3::X, -Vec3::X);
        let c = cone.correct(q);
        assert!((cone.swing_angle(c) - 1.2).abs() < 1e-12);
        assert!(cone.is_valid(c));
    }
}
