//! The hinge: a joint that turns about one axis (a knee, an elbow).
//!
//! A rotation `q` is split about the hinge `axis` into `swing * twist`
//! ([`Quat::swing_twist`]): the *hinge angle* is the twist angle, in
//! `(-pi, pi]`, and the *off-axis angle* the swing angle, in `[0, pi]`
//! (how far the limb's axis has left the hinge axis). An exact hinge
//! rotation has an off-axis angle of 0; `off_axis_tol` allows for
//! rotations recorded or computed slightly off the axis.
//!
//! The range `[lo, hi]` is an arc of the circle of hinge angles: `q` and
//! `-q` give the same angle, and a range may cross the half turn (`lo =
//! 3.0, hi = 3.5` holds 3.2 and -3.0, which is 3.28 on the circle).

use std::f64::consts::{PI, TAU};

use crate::constraint::{Constraint, SignedDistance, BOUNDARY_TOL};
use crate::error::{invalid, Result};
use crate::quat::{wrap_angle, Quat, Vec3};

/// A hinge joint: valid rotations turn about `axis` by an angle in
/// `[lo, hi]` (radians), at most `off_axis_tol` off the axis.
///
/// * [`is_valid`](Self::is_valid): off-axis angle `<= off_axis_tol` and
///   hinge angle in `[lo, hi]` on the circle, both within
///   [`BOUNDARY_TOL`].
/// * [`correct`](Self::correct): a valid `q` unchanged, bit for bit. An
///   invalid one farther off the axis than `off_axis_tol` becomes the
///   rotation about the axis by its hinge angle clamped into `[lo, hi]`
///   (to the end nearer on the circle; an angle in range is kept): the
///   nearest hinge rotation of the range (exact: see below). An invalid
///   one within the tolerance keeps its off-axis part (the swing) and only
///   its hinge angle is clamped. The result is in `q`'s hemisphere
///   (`dot >= 0`) and valid: its hinge angle lands on the end to within
///   rounding, far inside the [`BOUNDARY_TOL`] slack.
/// * [`signed_distance`](Self::signed_distance), radians: within the
///   off-axis tolerance, the hinge angle's signed distance to the range on
///   the circle (minus the angle to the nearer end inside, the angle past
///   the nearer end outside: the off-axis part ignored), so it is
///   continuous across both ends of the range; beyond the off-axis
///   tolerance, the rotation angle from `q` to the nearest hinge rotation
///   of the range. Outside, it is the rotation angle from `q` to
///   [`correct`](Self::correct)`(q)` (to rounding; but for an off-axis
///   angle within rounding of the tolerance plus its slack, where the
///   correction falls back to the pure hinge rotation). Crossing the
///   off-axis limit (not an end of the range) it jumps, from the inside
///   value to about `off_axis_tol`.
///
/// Why the nearest hinge rotation is at the clamped angle: write
/// `q = s t(a)`, with `t(b)` the turn by `b` about the axis and `s` a swing
/// about an axis perpendicular to it. Then `|<q, t(b)>| = s_w |cos((b -
/// a) / 2)|`, largest (the rotation angle smallest) for the `b` of the
/// range nearest to `a` on the circle, and the angle from `q` to it is
/// `2 acos(s_w cos(d / 2))` for that circular distance `d`.
///
/// # Examples
/// ```
/// use jointsom_core::hinge::HingeConstraint;
/// use jointsom_core::quat::{Quat, Vec3};
/// // A knee bending about +z from 0 down to -150 degrees.
/// let knee = HingeConstraint::new([0.0, 0.0, 1.0], -150f64.to_radians(), 0.0, 1f64.to_radians()).unwrap();
/// let bent = Quat::from_axis_angle(Vec3::Z, -90f64.to_radians());
/// assert!(knee.is_valid(bent));
/// let over = Quat::from_axis_angle(Vec3::Z, 20f64.to_radians());
/// assert!(!knee.is_valid(over));
/// assert!((knee.signed_distance(over) - 20f64.to_radians()).abs() < 1e-12);
/// let fixed = knee.correct(over);
/// assert!(knee.is_valid(fixed) && fixed.angle_to(Quat::IDENTITY) < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HingeConstraint {
    axis: Vec3,
    lo: f64,
    hi: f64,
    off_axis_tol: f64,
}

impl HingeConstraint {
    /// A hinge about `axis` (`(x, y, z)`, any finite non-zero vector; it
    /// is normalised) with the range `[lo, hi]` of hinge angles and the
    /// off-axis tolerance `off_axis_tol`, all in radians.
    ///
    /// `lo` and `hi` lie in `[-2 pi, 2 pi]` with `lo <= hi <= lo + 2 pi`,
    /// so that a range across the half turn can be given without a jump
    /// (`[3.0, 3.5]`); `hi - lo == 2 pi` is the whole circle. `off_axis_tol`
    /// lies in `[0, pi]`.
    ///
    /// # Errors
    /// A zero or non-finite axis, a non-finite `lo` or `hi` or one outside
    /// `[-2 pi, 2 pi]`, `lo > hi`, `hi > lo + 2 pi`, or an `off_axis_tol`
    /// outside `[0, pi]`.
    pub fn new(axis: [f64; 3], lo: f64, hi: f64, off_axis_tol: f64) -> Result<Self> {
        let v = Vec3::new(axis[0], axis[1], axis[2]);
        let axis = v.try_normalize().map_err(|_| invalid("axis", "a finite non-zero 3-vector", format!("{v:?}")))?;
        for (name, a) in [("lo", lo), ("hi", hi)] {
            if !(a.is_finite() && a.abs() <= TAU) {
                return Err(invalid(name, "radians in [-2 pi, 2 pi] (-360 to 360 degrees)", a));
            }
        }
        if lo > hi {
            return Err(invalid("lo", format!("at most hi ({hi})"), lo));
        }
        if hi - lo > TAU {
            return Err(invalid("hi", format!("at most lo + 2 pi ({}), the whole circle", lo + TAU), hi));
        }
        if !(off_axis_tol.is_finite() && (0.0..=PI).contains(&off_axis_tol)) {
            return Err(invalid("off_axis_tol", "radians in [0, pi] (0 to 180 degrees)", off_axis_tol));
        }
        Ok(HingeConstraint { axis, lo, hi, off_axis_tol })
    }

    /// The hinge axis (unit).
    pub fn axis(&self) -> Vec3 {
        self.axis
    }

    /// The low end of the range, radians.
    pub fn lo(&self) -> f64 {
        self.lo
    }

    /// The high end of the range, radians.
    pub fn hi(&self) -> f64 {
        self.hi
    }

    /// The off-axis tolerance, radians.
    pub fn off_axis_tol(&self) -> f64 {
        self.off_axis_tol
    }

    /// The rotation about the axis by `angle` radians.
    pub fn hinge_rotation(&self, angle: f64) -> Quat {
        Quat::from_axis_angle(self.axis, angle)
    }

    /// The off-axis angle (`[0, pi]`) and the hinge angle (`(-pi, pi]`,
    /// bit for bit [`Quat::twist_angle`] about the axis) of `q`, radians.
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn angles(&self, q: Quat) -> (f64, f64) {
        let (swing, twist) = q.swing_twist(self.axis);
        (swing.angle(), wrap_angle(2.0 * twist.vector().dot(self.axis).atan2(twist.w)))
    }

    /// The signed distance of the hinge angle `a` to the range on the
    /// circle (negative inside) and the angle the range clamps it to: `a`
    /// itself inside, else the nearer end.
    fn clamp(&self, a: f64) -> (f64, f64) {
        let width = self.hi - self.lo;
        // How far past `lo` the angle lies going up, in [0, 2 pi] (the
        // remainder can round up to 2 pi itself).
        let u = (a - self.lo).rem_euclid(TAU);
        if u <= width {
            return (-u.min(width - u), a);
        }
        let (above, below) = (u - width, TAU - u);
        if above <= below {
            (above, self.hi)
        } else {
            (below, self.lo)
        }
    }

    /// Whether `q` is a valid rotation of the hinge.
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn is_valid(&self, q: Quat) -> bool {
        let (off, a) = self.angles(q);
        off <= self.off_axis_tol + BOUNDARY_TOL && self.clamp(a).0 <= BOUNDARY_TOL
    }

    /// `q` if valid, else its hinge angle clamped into the range (see the
    /// type's documentation).
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn correct(&self, q: Quat) -> Quat {
        let (off, a) = self.angles(q);
        let (d, end) = self.clamp(a);
        let within = off <= self.off_axis_tol + BOUNDARY_TOL;
        if within && d <= BOUNDARY_TOL {
            return q;
        }
        let hinge = self.hinge_rotation(end);
        let mut fixed = hinge;
        if within {
            // Keep the off-axis part: only the hinge angle moves.
            let (swing, _) = q.swing_twist(self.axis);
            fixed = swing * hinge;
            // Rounding could lift an off-axis angle a hair under the slack
            // above it; the pure hinge rotation is valid whatever happens.
            if !self.is_valid(fixed) {
                fixed = hinge;
            }
        }
        if fixed.dot(q) < 0.0 {
            -fixed
        } else {
            fixed
        }
    }

    /// The signed distance of `q` to the boundary, radians (see the type's
    /// documentation: negative inside, positive outside).
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn signed_distance(&self, q: Quat) -> f64 {
        let (off, a) = self.angles(q);
        let (d, end) = self.clamp(a);
        if off <= self.off_axis_tol + BOUNDARY_TOL {
            d
        } else {
            q.angle_to(self.hinge_rotation(end))
        }
    }
}

impl Constraint for HingeConstraint {
    fn is_valid(&self, q: Quat) -> bool {
        HingeConstraint::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        HingeConstraint::correct(self, q)
    }
}

impl SignedDistance for HingeConstraint {
    fn signed_distance(&self, q: Quat) -> f64 {
        HingeConstraint::signed_distance(self, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A xorshift stream of numbers uniform in `[0, 1)`.
    fn uniform(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn random_unit(next: &mut impl FnMut() -> f64) -> Vec3 {
        loop {
            let v = Vec3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 2.0 * next() - 1.0);
            if v.norm() > 0.1 && v.norm() <= 1.0 {
                return v.try_normalize().unwrap();
            }
        }
    }

    /// Rotations of every kind for a hinge about `axis`: uniform ones, exact
    /// hinge rotations over the whole circle, and hinge rotations swung off
    /// the axis by up to `max_off` radians; some negated.
    fn rotations(axis: Vec3, max_off: f64, n: usize, seed: u64) -> Vec<Quat> {
        let mut next = uniform(seed);
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let hinge = Quat::from_axis_angle(axis, (2.0 * next() - 1.0) * PI);
            let q = match i % 3 {
                0 => {
                    let q = Quat::from_xyzw(next() - 0.5, next() - 0.5, next() - 0.5, next() - 0.5);
                    q.try_normalize().unwrap_or(Quat::IDENTITY)
                }
                1 => hinge,
                _ => {
                    let perp = axis.cross(random_unit(&mut next)).try_normalize().unwrap_or(axis.any_perpendicular());
                    Quat::from_axis_angle(perp, max_off * next()) * hinge
                }
            };
            out.push(if next() < 0.3 { -q } else { q });
        }
        out
    }

    /// The ranges the tests use: ordinary, across the half turn, near the
    /// ends of the allowed span, one point, the whole circle.
    fn hinges(axis: [f64; 3], off_axis_tol: f64) -> Vec<HingeConstraint> {
        [(-2.6, 0.0), (0.3, 2.9), (2.5, 4.0), (-4.2, -2.0), (5.0, 6.0), (-1.0, -1.0), (-PI, PI), (-0.5, TAU - 0.5)]
            .into_iter()
            .map(|(lo, hi)| HingeConstraint::new(axis, lo, hi, off_axis_tol).unwrap())
            .collect()
    }

    /// Whether `b` lies in `[lo, hi]` on the circle (a plain test of the
    /// definition, independent of `clamp`).
    fn in_range(c: &HingeConstraint, b: f64) -> bool {
        (-3..=3).any(|k| {
            let v = b + k as f64 * TAU;
            v >= c.lo - 1e-9 && v <= c.hi + 1e-9
        })
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let z = [0.0, 0.0, 1.0];
        assert!(HingeConstraint::new([0.0, 0.0, 0.0], -1.0, 1.0, 0.01).is_err());
        assert!(HingeConstraint::new([f64::NAN, 0.0, 1.0], -1.0, 1.0, 0.01).is_err());
        assert!(HingeConstraint::new([f64::INFINITY, 0.0, 1.0], -1.0, 1.0, 0.01).is_err());
        assert!(HingeConstraint::new(z, 1.0, -1.0, 0.01).is_err());
        assert!(HingeConstraint::new(z, f64::NAN, 1.0, 0.01).is_err());
        assert!(HingeConstraint::new(z, -1.0, f64::INFINITY, 0.01).is_err());
        assert!(HingeConstraint::new(z, -7.0, -6.5, 0.01).is_err());
        assert!(HingeConstraint::new(z, 6.0, 6.5, 0.01).is_err());
        assert!(HingeConstraint::new(z, -3.0, 3.3, 0.01).is_err());
        assert!(HingeConstraint::new(z, -1.0, 1.0, -0.01).is_err());
        assert!(HingeConstraint::new(z, -1.0, 1.0, 3.2).is_err());
        assert!(HingeConstraint::new(z, -1.0, 1.0, f64::NAN).is_err());
        // The limits themselves are allowed; the axis is normalised.
        let c = HingeConstraint::new([0.0, 0.0, 2.0], -TAU, 0.0, PI).unwrap();
        assert_eq!(c.axis(), Vec3::Z);
        assert!(HingeConstraint::new(z, -PI, PI, 0.0).is_ok());
        assert!(HingeConstraint::new(z, 0.0, TAU, 0.0).is_ok());
    }

    #[test]
    fn hand_computed_knee() {
        // Range [-1, 0.5] about +z, exact hinge rotations.
        let c = HingeConstraint::new([0.0, 0.0, 1.0], -1.0, 0.5, 0.0).unwrap();
        let turn = |a: f64| Quat::from_axis_angle(Vec3::Z, a);
        for (a, valid, dist, end) in [
            (0.0, true, -0.5, 0.0),
            (-0.8, true, -0.2, -0.8),
            (1.0, false, 0.5, 0.5),
            (-2.0, false, 1.0, -1.0),
            // 3.0 is 2.5 past hi but 2 pi - 4 = 2.283 below lo: lo is nearer.
            (3.0, false, TAU - 4.0, -1.0),
            // 2.0 is 1.5 past hi, 2 pi - 3 = 3.28 below lo: hi.
            (2.0, false, 1.5, 0.5),
        ] {
            for q in [turn(a), -turn(a)] {
                assert_eq!(c.is_valid(q), valid, "{a}");
                assert!((c.signed_distance(q) - dist).abs() < 1e-12, "{a}: {}", c.signed_distance(q));
                let fixed = c.correct(q);
                assert!(fixed.angle_to(turn(end)) < 1e-12, "{a}");
                assert!(fixed.dot(q) >= 0.0, "{a}");
            }
        }
        // Off the axis beyond the tolerance: the distance is the angle to
        // the nearest hinge rotation, 2 acos(cos(s / 2) cos(d / 2)).
        let swung = Quat::from_axis_angle(Vec3::X, 0.3) * turn(1.0);
        let want = 2.0 * ((0.15f64).cos() * (0.25f64).cos()).acos();
        assert!((c.signed_distance(swung) - want).abs() < 1e-12);
        assert!(c.correct(swung).angle_to(turn(0.5)) < 1e-12);
        // In range but off the axis: moved onto the axis, the angle kept.
        let swung = Quat::from_axis_angle(Vec3::Y, 0.2) * turn(-0.4);
        assert!(!c.is_valid(swung));
        assert!((c.signed_distance(swung) - 0.2).abs() < 1e-12);
        assert!(c.correct(swung).angle_to(turn(-0.4)) < 1e-12);
    }

    #[test]
    fn the_distance_and_correction_are_the_brute_force_nearest_hinge_rotation() {
        // Beyond the off-axis tolerance every invalid rotation's distance
        // is the smallest angle to a rotation of the range, and its
        // correction that rotation, over a grid of hinge angles 1e-5 rad
        // apart (the angle moves by at most the step between grid points).
        let mut next = uniform(0x5eed_1234_abcd_0001);
        for round in 0..4 {
            let axis = random_unit(&mut next);
            let tol = [0.0, 0.01, 0.05, 0.2][round];
            for c in hinges([axis.x, axis.y, axis.z], tol) {
                let steps = ((c.hi - c.lo) / 1e-5).ceil().max(1.0) as usize;
                let grid: Vec<Quat> = (0..=steps).map(|i| c.hinge_rotation(c.lo + (c.hi - c.lo) * i as f64 / steps as f64)).collect();
                for q in rotations(axis, 3.0 * tol + 0.05, 60, round as u64 * 17 + 3) {
                    let (off, _) = c.angles(q);
                    if c.is_valid(q) || off <= tol + BOUNDARY_TOL {
                        continue;
                    }
                    let (best, angle) =
                        grid.iter()
                            .map(|&g| (g, q.angle_to(g)))
                            .fold((Quat::IDENTITY, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
                    let d = c.signed_distance(q);
                    assert!((d - angle).abs() < 1e-5, "{c:?} {q:?}: {d} against {angle}");
                    let fixed = c.correct(q);
                    assert!(fixed.angle_to(best) < 2e-5, "{c:?} {q:?}");
                    assert!((fixed.angle_to(q) - d).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn within_the_off_axis_tolerance_only_the_hinge_angle_moves() {
        // The brute force over the rotations s t(b) that keep the swing s,
        // for b on a grid of the circle 1.3e-4 rad apart (the step bounds
        // the grid's error): the distance is
        // the smallest angle to one whose b is in range, and inside, minus
        // the smallest angle to one whose b is not.
        let step = TAU / 50_000.0;
        let grid: Vec<f64> = (0..=50_000).map(|i| -PI + step * i as f64).collect();
        let mut next = uniform(0x00ff_a715);
        for round in 0..3 {
            let axis = random_unit(&mut next);
            let tol = [0.02, 0.1, 0.5][round];
            for c in hinges([axis.x, axis.y, axis.z], tol) {
                let full = (c.hi - c.lo - TAU).abs() < 1e-12;
                // The ends too, so that a one-point range has a point.
                let grid: Vec<f64> = grid.iter().copied().chain([c.lo, c.hi]).collect();
                for q in rotations(axis, tol, 45, 100 + round as u64) {
                    let (off, a) = c.angles(q);
                    if off > tol {
                        continue;
                    }
                    let (swing, _) = q.swing_twist(axis);
                    let nearest = |want_inside: bool| {
                        grid.iter()
                            .filter(|&&b| in_range(&c, b) == want_inside)
                            .map(|&b| (b, q.angle_to(swing * c.hinge_rotation(b))))
                            .fold((0.0, f64::INFINITY), |m, x| if x.1 < m.1 { x } else { m })
                    };
                    let d = c.signed_distance(q);
                    if c.is_valid(q) {
                        assert_eq!(c.correct(q).to_array().map(f64::to_bits), q.to_array().map(f64::to_bits));
                        if !full {
                            let (_, angle) = nearest(false);
                            assert!((d + angle).abs() <= step + 1e-8, "{c:?} hinge angle {a}: {d} against -{angle}");
                        }
                    } else {
                        let (b, angle) = nearest(true);
                        assert!((d - angle).abs() <= step + 1e-8, "{c:?} hinge angle {a}: {d} against {angle}");
                        let fixed = c.correct(q);
                        assert!(fixed.angle_to(swing * c.hinge_rotation(b)) <= step + 1e-8);
                        assert!((c.angles(fixed).0 - off).abs() < 1e-12, "the off-axis part is kept");
                        assert!((fixed.angle_to(q) - d).abs() < 1e-12);
                    }
                }
            }
        }
    }

    #[test]
    fn corrections_are_valid_and_valid_rows_unchanged_in_batches() {
        let mut next = uniform(0x0ba7_c4e5);
        for tol in [0.0, 0.03, 0.3] {
            let axis = random_unit(&mut next);
            for c in hinges([axis.x, axis.y, axis.z], tol) {
                // More rows than one parallel chunk.
                let qs = rotations(axis, 2.0 * tol + 0.01, 5000, tol.to_bits() ^ 0x9e37_79b9_7f4a_7c15);
                let (valid, fixed, dist) = (c.is_valid_all(&qs), c.correct_all(&qs), c.signed_distance_all(&qs));
                for (i, &q) in qs.iter().enumerate() {
                    assert_eq!(valid[i], c.is_valid(q));
                    assert_eq!(fixed[i].to_array().map(f64::to_bits), c.correct(q).to_array().map(f64::to_bits));
                    assert_eq!(dist[i].to_bits(), c.signed_distance(q).to_bits());
                    assert!(c.is_valid(fixed[i]), "{c:?}: correction of {q:?} is {:?}", fixed[i]);
                    assert!(fixed[i].dot(q) >= 0.0);
                    assert!((fixed[i].norm() - 1.0).abs() < 1e-12);
                    if valid[i] {
                        assert_eq!(fixed[i].to_array().map(f64::to_bits), q.to_array().map(f64::to_bits));
                        assert!(dist[i] <= BOUNDARY_TOL);
                    } else {
                        assert!(dist[i] > 0.0);
                    }
                    // q and -q are the same rotation.
                    assert_eq!(c.is_valid(-q), valid[i]);
                    assert!((c.signed_distance(-q) - dist[i]).abs() < 1e-12);
                    assert!(c.correct(-q).angle_to(fixed[i]) < 1e-12);
                }
                if c.hi > c.lo && c.hi - c.lo < TAU - 1e-9 {
                    assert!(valid.iter().any(|&v| v) && valid.iter().any(|&v| !v), "{c:?}: the rows test both answers");
                }
            }
        }
    }

    #[test]
    fn the_signed_distance_is_continuous_across_the_ends_and_exact_on_the_hinge() {
        let axis = Vec3::new(0.3, -0.4, 0.866).try_normalize().unwrap();
        for c in hinges([axis.x, axis.y, axis.z], 0.02) {
            if (c.hi - c.lo - TAU).abs() < 1e-12 {
                continue;
            }
            for end in [c.lo, c.hi] {
                for eps in [1e-3, 1e-6, 1e-9] {
                    for sign in [-1.0, 1.0] {
                        // Exactly on the hinge: the hinge-angle distance.
                        let q = c.hinge_rotation(end + sign * eps);
                        let d = c.signed_distance(q);
                        let outside = if end == c.hi { sign > 0.0 } else { sign < 0.0 };
                        let want = if outside { eps } else { -eps };
                        // (One-point ranges: both sides are outside.)
                        if c.hi > c.lo {
                            assert!((d - want).abs() < 1e-11, "{c:?} at {end} {sign} {eps}: {d}");
                        }
                        // Slightly off the axis (within the tolerance), the same.
                        let swung = Quat::from_axis_angle(axis.any_perpendicular(), 0.015) * q;
                        assert!((c.signed_distance(swung) - d).abs() < 1e-11);
                    }
                }
            }
        }
    }
}
