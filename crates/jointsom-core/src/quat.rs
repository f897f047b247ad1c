//! Unit quaternions and 3-vectors.
//!
//! Conventions, stated once for the whole crate:
//!
//! * Storage order is **scalar-last** `(x, y, z, w)`, as in
//!   `scipy.spatial.transform.Rotation`. `Quat` is `#[repr(C)]`, so a
//!   contiguous `(n, 4)` array of `f64` in that order *is* a `[Quat]`.
//! * The product is Hamilton's (`i j = k`), and rotations are **active**:
//!   `q.rotate(v)` turns the vector `v` by `q`, i.e. computes `q v q*`.
//!   `(a * b).rotate(v) == a.rotate(b.rotate(v))`.
//! * `q` and `-q` are the same rotation. Functions that compare rotations
//!   (`angle_to`) are sign-invariant; functions that compare 4-vectors
//!   (the SOM) are not, and say so.

use crate::error::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::ops::{Add, Mul, Neg, Sub};

/// A 3-vector with named fields.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Vec3 {
    /// The x component.
    pub x: f64,
    /// The y component.
    pub y: f64,
    /// The z component.
    pub z: f64,
}

impl Vec3 {
    /// The unit vector along +x, the paper's rest axis of the limb.
    pub const X: Vec3 = Vec3 { x: 1.0, y: 0.0, z: 0.0 };
    /// The unit vector along +y.
    pub const Y: Vec3 = Vec3 { x: 0.0, y: 1.0, z: 0.0 };
    /// The unit vector along +z.
    pub const Z: Vec3 = Vec3 { x: 0.0, y: 0.0, z: 1.0 };

    /// Builds a vector from its components in `(x, y, z)` order.
    #[inline]
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Vec3 { x, y, z }
    }

    /// The dot product.
    #[inline]
    pub fn dot(self, o: Vec3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// The cross product `self x o` (right-handed).
    #[inline]
    pub fn cross(self, o: Vec3) -> Vec3 {
        Vec3::new(self.y * o.z - self.z * o.y, self.z * o.x - self.x * o.z, self.x * o.y - self.y * o.x)
    }

    /// The squared Euclidean norm.
    #[inline]
    pub fn norm_squared(self) -> f64 {
        self.dot(self)
    }

    /// The Euclidean norm.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm_squared().sqrt()
    }

    /// Every component times `s`.
    #[inline]
    pub fn scale(self, s: f64) -> Vec3 {
        Vec3::new(self.x * s, self.y * s, self.z * s)
    }

    /// Whether every component is finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// The unit vector along `self`.
    ///
    /// Scales by the largest component first, so denormal and huge inputs
    /// (whose squared norm would underflow or overflow) still normalise.
    ///
    /// # Errors
    /// [`Error::NonFinite`] or [`Error::ZeroNorm`] (with `index` 0).
    pub fn try_normalize(self) -> Result<Vec3> {
        if !self.is_finite() {
            return Err(Error::NonFinite { what: "vector", index: 0 });
        }
        let m = self.x.abs().max(self.y.abs()).max(self.z.abs());
        if m == 0.0 {
            return Err(Error::ZeroNorm { what: "vector", index: 0 });
        }
        // Divide (not multiply by 1/m): 1/m overflows for denormal m.
        let s = Vec3::new(self.x / m, self.y / m, self.z / m);
        Ok(s.scale(1.0 / s.norm()))
    }

    /// Some unit vector perpendicular to `self` (which must be non-zero).
    ///
    /// Used where a direction is undefined (a 180-degree arc): it crosses
    /// `self` with the basis axis it is least aligned with, so the result is
    /// well conditioned and deterministic.
    pub fn any_perpendicular(self) -> Vec3 {
        let (ax, ay, az) = (self.x.abs(), self.y.abs(), self.z.abs());
        let basis = if ax <= ay && ax <= az {
            Vec3::X
        } else if ay <= az {
            Vec3::Y
        } else {
            Vec3::Z
        };
        let p = self.cross(basis);
        p.scale(1.0 / p.norm())
    }

    /// Angle in radians, in `[0, pi]`, between two non-zero vectors.
    ///
    /// Uses `atan2(|a x b|, a . b)`, which stays accurate near 0 and pi where
    /// `acos` of the dot product loses half its digits.
    #[inline]
    pub fn angle_to(self, o: Vec3) -> f64 {
        self.cross(o).norm().atan2(self.dot(o))
    }
}

impl Add for Vec3 {
    type Output = Vec3;
    #[inline]
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for Vec3 {
    type Output = Vec3;
    #[inline]
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Neg for Vec3 {
    type Output = Vec3;
    #[inline]
    fn neg(self) -> Vec3 {
        Vec3::new(-self.x, -self.y, -self.z)
    }
}

/// A quaternion stored scalar-last, `(x, y, z, w)`.
///
/// Most functions expect a unit quaternion (a rotation); those that need it
/// say so under *Preconditions*. Build one with [`Quat::from_xyzw`] (scalar
/// last) or [`Quat::from_wxyz`] (scalar first): the names carry the order.
///
/// # Examples
/// ```
/// use jointsom_core::quat::{Quat, Vec3};
/// // 90 degrees about +z, scalar-last.
/// let h = std::f64::consts::FRAC_1_SQRT_2;
/// let q = Quat::from_xyzw(0.0, 0.0, h, h);
/// let v = q.rotate(Vec3::X);
/// assert!((v.y - 1.0).abs() < 1e-15);
/// ```
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Quat {
    /// The x component of the vector part.
    pub x: f64,
    /// The y component of the vector part.
    pub y: f64,
    /// The z component of the vector part.
    pub z: f64,
    /// The scalar part.
    pub w: f64,
}

impl Default for Quat {
    fn default() -> Self {
        Quat::IDENTITY
    }
}

impl Quat {
    /// The identity rotation `(0, 0, 0, 1)`.
    pub const IDENTITY: Quat = Quat { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// Builds a quaternion from components in **scalar-last** order.
    #[inline]
    pub const fn from_xyzw(x: f64, y: f64, z: f64, w: f64) -> Self {
        Quat { x, y, z, w }
    }

    /// Builds a quaternion from components in **scalar-first** order.
    #[inline]
    pub const fn from_wxyz(w: f64, x: f64, y: f64, z: f64) -> Self {
        Quat { x, y, z, w }
    }

    /// The components in scalar-last order.
    #[inline]
    pub fn to_array(self) -> [f64; 4] {
        [self.x, self.y, self.z, self.w]
    }

    /// The vector (imaginary) part.
    #[inline]
    pub fn vector(self) -> Vec3 {
        Vec3::new(self.x, self.y, self.z)
    }

    /// The rotation by `angle` radians about the unit vector `axis`.
    ///
    /// # Preconditions
    /// `axis` has unit length.
    #[inline]
    pub fn from_axis_angle(axis: Vec3, angle: f64) -> Quat {
        let (s, c) = (0.5 * angle).sin_cos();
        Quat::from_xyzw(axis.x * s, axis.y * s, axis.z * s, c)
    }

    /// The 4-D dot product (not sign-invariant).
    #[inline]
    pub fn dot(self, o: Quat) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z + self.w * o.w
    }

    /// The squared Euclidean norm.
    #[inline]
    pub fn norm_squared(self) -> f64 {
        self.dot(self)
    }

    /// The Euclidean norm.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm_squared().sqrt()
    }

    /// Every component times `s`.
    #[inline]
    pub fn scale(self, s: f64) -> Quat {
        Quat::from_xyzw(self.x * s, self.y * s, self.z * s, self.w * s)
    }

    /// Whether every component is finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite() && self.w.is_finite()
    }

    /// The conjugate `(-x, -y, -z, w)`: the inverse of a unit quaternion.
    #[inline]
    pub fn conjugate(self) -> Quat {
        Quat::from_xyzw(-self.x, -self.y, -self.z, self.w)
    }

    /// The unit quaternion along `self`.
    ///
    /// Scales by the largest component first, so denormal and huge inputs
    /// normalise correctly.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for NaN or infinity, [`Error::ZeroNorm`] for the
    /// zero quaternion (both with `index` 0; batch callers fill it in).
    pub fn try_normalize(self) -> Result<Quat> {
        if !self.is_finite() {
            return Err(Error::NonFinite { what: "quaternion", index: 0 });
        }
        let m = self.x.abs().max(self.y.abs()).max(self.z.abs()).max(self.w.abs());
        if m == 0.0 {
            return Err(Error::ZeroNorm { what: "quaternion", index: 0 });
        }
        // Divide (not multiply by 1/m): 1/m overflows for denormal m.
        let s = Quat::from_xyzw(self.x / m, self.y / m, self.z / m, self.w / m);
        Ok(s.scale(1.0 / s.norm()))
    }

    /// The representative of `{q, -q}` with `w > 0`; when `w == 0`, the
    /// first non-zero of `x, y, z` is made positive (scipy's
    /// `as_quat(canonical=True)` rule).
    #[inline]
    pub fn canonical(self) -> Quat {
        let flip = if self.w != 0.0 {
            self.w < 0.0
        } else if self.x != 0.0 {
            self.x < 0.0
        } else if self.y != 0.0 {
            self.y < 0.0
        } else {
            self.z < 0.0
        };
        if flip {
            -self
        } else {
            self
        }
    }

    /// Rotates `v` by this quaternion (active rotation, `q v q*`).
    ///
    /// # Preconditions
    /// `self` has unit length; otherwise the result is also scaled by
    /// `|q|^2`.
    #[inline]
    pub fn rotate(self, v: Vec3) -> Vec3 {
        // v' = v + w t + u x t, with u the vector part and t = 2 u x v.
        let u = self.vector();
        let t = u.cross(v).scale(2.0);
        v + t.scale(self.w) + u.cross(t)
    }

    /// The rotation angle in radians, in `[0, pi]`, that takes `self` to
    /// `other`: the angle of `self* other`. Sign-invariant in both.
    ///
    /// # Preconditions
    /// Both have unit length.
    #[inline]
    pub fn angle_to(self, other: Quat) -> f64 {
        let r = self.conjugate() * other;
        2.0 * r.vector().norm().atan2(r.w.abs())
    }

    /// The rotation angle of `self` in radians, in `[0, pi]`.
    #[inline]
    pub fn angle(self) -> f64 {
        2.0 * self.vector().norm().atan2(self.w.abs())
    }

    /// The shortest-arc rotation taking the unit vector `from` to the unit
    /// vector `to`: its axis is `from x to` and its angle the angle between
    /// them, so its `w` is `cos(angle / 2) >= 0`.
    ///
    /// With `from = +x` the result has `x == 0` exactly.
    ///
    /// 180 degrees (`to == -from`): the axis is undefined; this picks
    /// [`Vec3::any_perpendicular`] of `from`.
    ///
    /// # Preconditions
    /// Both have unit length.
    pub fn shortest_arc(from: Vec3, to: Vec3) -> Quat {
        let c = from.cross(to);
        let s = c.norm();
        let d = from.dot(to);
        if s == 0.0 {
            if d >= 0.0 {
                return Quat::IDENTITY;
            }
            let axis = from.any_perpendicular();
            return Quat::from_xyzw(axis.x, axis.y, axis.z, 0.0);
        }
        let angle = s.atan2(d);
        Quat::from_axis_angle(c.scale(1.0 / s), angle)
    }

    /// Splits `self` into `swing * twist` about the unit vector `axis`.
    ///
    /// `twist` is a rotation about `axis`; `swing` is a rotation about an
    /// axis perpendicular to `axis`, with `w >= 0` (swing angle in
    /// `[0, pi]`). `swing * twist == self` exactly up to rounding, so the
    /// sign of `self` is carried by `twist`. Since `twist` leaves `axis`
    /// fixed, `self.rotate(axis) == swing.rotate(axis)`: the swing alone
    /// places the limb.
    ///
    /// 180-degree swing with no twist component (`w` and the projection on
    /// `axis` both zero): the twist is undefined; this picks the identity,
    /// with the swing `self.canonical()` (so the twist is `-identity` when
    /// that flipped the sign, keeping `swing * twist == self`).
    ///
    /// # Preconditions
    /// `self` and `axis` have unit length.
    pub fn swing_twist(self, axis: Vec3) -> (Quat, Quat) {
        let p = self.vector().dot(axis);
        // The twist is (p axis, w) normalised. Normalise the pair (p, w),
        // scaled by its larger magnitude first, so that a tiny pair (a
        // swing within rounding of a half turn, or subnormal values) keeps
        // full precision and the twist stays exactly about `axis`.
        let m = p.abs().max(self.w.abs());
        if m == 0.0 || !m.is_finite() {
            // A half-turn swing, which q and -q both are: take the canonical
            // sign as the swing (w >= 0, and the same swing for q and -q) and
            // let the twist, +-identity, carry the sign of self.
            let swing = self.canonical();
            let twist = if swing == self { Quat::IDENTITY } else { -Quat::IDENTITY };
            return (swing, twist);
        }
        let (ps, ws) = (p / m, self.w / m);
        let h = (ps * ps + ws * ws).sqrt();
        let (pn, wn) = (ps / h, ws / h);
        let twist = Quat::from_xyzw(axis.x * pn, axis.y * pn, axis.z * pn, wn);
        let mut swing = self * twist.conjugate();
        // swing.w == n > 0 in exact arithmetic; drop the rounding residue
        // along the axis, which must be zero by construction.
        let along = swing.vector().dot(axis);
        swing.x -= axis.x * along;
        swing.y -= axis.y * along;
        swing.z -= axis.z * along;
        // Likewise keep the documented w >= 0: for a half-turn swing (n a
        // rounding residue) the product can round to -1e-16.
        swing.w = swing.w.max(0.0);
        (swing, twist)
    }

    /// The signed twist angle of `self` about `axis`, in `(-pi, pi]`.
    ///
    /// # Preconditions
    /// `self` and `axis` have unit length.
    pub fn twist_angle(self, axis: Vec3) -> f64 {
        let (_, twist) = self.swing_twist(axis);
        let a = 2.0 * twist.vector().dot(axis).atan2(twist.w);
        wrap_angle(a)
    }
}

/// Wraps an angle in radians into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut r = a % (2.0 * PI);
    if r <= -PI {
        r += 2.0 * PI;
    } else if r > PI {
        r -= 2.0 * PI;
    }
    r
}

impl Mul for Quat {
    type Output = Quat;
    /// The Hamilton product: `(a * b).rotate(v) == a.rotate(b.rotate(v))`.
    #[inline]
    fn mul(self, b: Quat) -> Quat {
        let a = self;
        Quat::from_xyzw(
            a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
            a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
            a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
            a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        )
    }
}

impl Neg for Quat {
    type Output = Quat;
    #[inline]
    fn neg(self) -> Quat {
        Quat::from_xyzw(-self.x, -self.y, -self.z, -self.w)
    }
}

/// Normalises every quaternion in place.
///
/// # Errors
/// The first zero-norm or non-finite row, by index; nothing is changed
/// then (all rows are checked before any is written).
pub fn normalize_all(qs: &mut [Quat]) -> Result<()> {
    check_all(qs)?;
    for q in qs.iter_mut() {
        *q = q.try_normalize().expect("checked above");
    }
    Ok(())
}

/// Checks that every quaternion is finite and non-zero.
///
/// # Errors
/// The first offending row, by index.
pub fn check_all(qs: &[Quat]) -> Result<()> {
    for (i, q) in qs.iter().enumerate() {
        q.try_normalize().map_err(|e| with_index(e, i))?;
    }
    Ok(())
}

/// Puts a row index into a per-element error.
pub fn with_index(e: Error, index: usize) -> Error {
    match e {
        Error::ZeroNorm { what, .. } => Error::ZeroNorm { what, index },
        Error::NonFinite { what, .. } => Error::NonFinite { what, index },
        other => other,
    }
}

/// Views a flat scalar-last buffer `[x0, y0, z0, w0, x1, ...]` as quaternions
/// without copying; `None` if its length is not a multiple of 4.
pub fn quats_from_flat(flat: &[f64]) -> Option<&[Quat]> {
    bytemuck::try_cast_slice(flat).ok()
}

/// Views a flat `[x0, y0, z0, x1, ...]` buffer as 3-vectors without copying;
/// `None` if its length is not a multiple of 3.
pub fn vec3s_from_flat(flat: &[f64]) -> Option<&[Vec3]> {
    bytemuck::try_cast_slice(flat).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_quaternion_is_an_error() {
        assert_eq!(Quat::from_xyzw(0.0, 0.0, 0.0, 0.0).try_normalize(), Err(Error::ZeroNorm { what: "quaternion", index: 0 }));
    }

    #[test]
    fn nan_quaternion_is_an_error() {
        assert_eq!(Quat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0).try_normalize(), Err(Error::NonFinite { what: "quaternion", index: 0 }));
    }

    #[test]
    fn normalize_all_reports_first_bad_row_and_writes_nothing() {
        let mut qs = vec![Quat::from_xyzw(0.0, 0.0, 0.0, 2.0), Quat::from_xyzw(0.0, 0.0, 0.0, 0.0)];
        let before = qs.clone();
        assert_eq!(normalize_all(&mut qs), Err(Error::ZeroNorm { what: "quaternion", index: 1 }));
        assert_eq!(qs, before);
    }

    #[test]
    fn huge_and_denormal_quaternions_normalise() {
        let big = Quat::from_xyzw(1e300, 0.0, 0.0, 1e300).try_normalize().unwrap();
        assert!((big.norm() - 1.0).abs() < 1e-15);
        let tiny = Quat::from_xyzw(0.0, 5e-324, 0.0, 0.0).try_normalize().unwrap();
        assert_eq!(tiny, Quat::from_xyzw(0.0, 1.0, 0.0, 0.0));
    }

    #[test]
    fn shortest_arc_from_x_has_zero_x_and_nonnegative_w() {
        let v = Vec3::new(-0.3, 0.5, -0.8).try_normalize().unwrap();
        let q = Quat::shortest_arc(Vec3::X, v);
        assert_eq!(q.x, 0.0);
        assert!(q.w >= 0.0);
        let r = q.rotate(Vec3::X);
        assert!((r - v).norm() < 1e-15);
    }

    #[test]
    fn shortest_arc_of_opposite_vectors_is_a_half_turn() {
        let q = Quat::shortest_arc(Vec3::X, -Vec3::X);
        assert_eq!(q.w, 0.0);
        assert!((q.rotate(Vec3::X) + Vec3::X).norm() < 1e-15);
    }

    #[test]
    fn canonical_follows_scipy_rule() {
        assert_eq!(Quat::from_xyzw(0.0, -1.0, 0.0, 0.0).canonical(), Quat::from_xyzw(0.0, 1.0, 0.0, 0.0));
        assert_eq!(Quat::from_xyzw(1.0, 0.0, 0.0, -1.0).canonical(), Quat::from_xyzw(-1.0, 0.0, 0.0, 1.0));
    }

    #[test]
    fn swing_twist_of_pure_half_swing_has_identity_twist() {
        let q = Quat::from_xyzw(0.0, 1.0, 0.0, 0.0);
        let (s, t) = q.swing_twist(Vec3::X);
        assert_eq!(t, Quat::IDENTITY);
        assert_eq!(s, q);
    }
}
