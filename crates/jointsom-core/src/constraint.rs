//! The constraint interface, and Lee's cone.
//!
//! Every joint constraint of the crate answers the same questions: is an
//! orientation valid, and which valid orientation is nearest
//! ([`Constraint`]); most also give the signed rotation-angle distance to
//! their boundary ([`SignedDistance`]). Each has both as inherent methods
//! too, so a caller that knows the type needs no import. The exact
//! (analytic) constraints, the ideals learned models are measured against,
//! are the swing regions and swing-twist constraint of [`crate::region`],
//! with Lee's cone, [`ConeConstraint`] here, the region family's centred
//! cap; [`crate::fixed::StaticConstraint`]
//! holds a joint that does not move, and
//! [`crate::learned::LearnedConstraint`] a region learned from samples.

use crate::error::{invalid, Result};
use crate::quat::{Quat, Vec3};
use crate::region::{Cap, SwingConstraint, SwingRegion};

/// Slack, in radians, allowed on the boundary: an orientation whose swing
/// exceeds the range by no more than this is valid. It makes the output of
/// [`ConeConstraint::correct`] pass [`ConeConstraint::is_valid`] despite
/// rounding, and is far below any joint-angle accuracy that matters.
pub const BOUNDARY_TOL: f64 = 1e-12;

/// A joint constraint: which unit quaternions (orientations, scalar-last
/// `(x, y, z, w)`) are valid, and the nearest valid one.
///
/// The batch methods answer row by row, as the single ones do, bit for
/// bit, whatever the thread count; their defaults map the rows in
/// parallel ([`crate::batch::map`]).
///
/// # Examples
/// ```
/// use jointsom_core::constraint::{ConeConstraint, Constraint};
/// use jointsom_core::quat::{Quat, Vec3};
/// fn clamp_all(c: &impl Constraint, qs: &[Quat]) -> Vec<Quat> {
///     c.correct_all(qs)
/// }
/// let cone = ConeConstraint::new(Vec3::X, 1.0).unwrap();
/// let qs = [Quat::IDENTITY, Quat::from_axis_angle(Vec3::Z, 2.0)];
/// let fixed = clamp_all(&cone, &qs);
/// assert_eq!(fixed[0], qs[0]);
/// assert!(cone.is_valid_all(&fixed).iter().all(|&v| v));
/// ```
pub trait Constraint: Sync {
    /// Whether `q` (unit length) is valid.
    fn is_valid(&self, q: Quat) -> bool;

    /// The nearest valid orientation to `q` (unit length): `q` itself, bit
    /// for bit, when it is valid.
    fn correct(&self, q: Quat) -> Quat;

    /// [`Constraint::is_valid`] of every row.
    fn is_valid_all(&self, qs: &[Quat]) -> Vec<bool> {
        crate::batch::map(qs, |q| self.is_valid(*q))
    }

    /// [`Constraint::correct`] of every row.
    fn correct_all(&self, qs: &[Quat]) -> Vec<Quat> {
        crate::batch::map(qs, |q| self.correct(*q))
    }
}

/// A [`Constraint`] with a signed rotation-angle distance to its boundary
/// (radians): negative inside, positive outside. (Not every constraint has
/// one: [`crate::region::SwingTwist`], whose nearest valid orientation is
/// found numerically, does not.)
pub trait SignedDistance: Constraint {
    /// The signed distance of `q` (unit length) to the boundary, radians.
    fn signed_distance(&self, q: Quat) -> f64;

    /// [`SignedDistance::signed_distance`] of every row.
    fn signed_distance_all(&self, qs: &[Quat]) -> Vec<f64> {
        crate::batch::map(qs, |q| self.signed_distance(*q))
    }
}

/// Lee's conic constraint: the limb (the rest `axis` rotated by `q`) may be
/// at most `max_angle` radians from the rest axis. Twist about the limb is
/// free.
///
/// It is the swing region [`SwingConstraint`] with a [`Cap`] of radius
/// `max_angle` centred on the axis (see [`ConeConstraint::as_swing`]): the
/// same validity, signed distance and correction, bit for bit, from the
/// same code.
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
pub struct ConeConstraint(SwingConstraint<Cap>);

impl ConeConstraint {
    /// A cone of half-angle `max_angle` (radians, in `[0, pi]`) about `axis`
    /// (any non-zero vector; it is normalised).
    ///
    /// # Errors
    /// A zero or non-finite axis, or an angle outside `[0, pi]`.
    pub fn new(axis: Vec3, max_angle: f64) -> Result<Self> {
        axis.try_normalize().map_err(|_| invalid("axis", "a finite non-zero 3-vector", format!("{axis:?}")))?;
        if !(max_angle.is_finite() && (0.0..=std::f64::consts::PI).contains(&max_angle)) {
            return Err(invalid("max_angle", "radians in [0, pi] (0 to 180 degrees)", max_angle));
        }
        // Both normalise `axis` the same way, so the cap is centred on the
        // constraint's axis exactly.
        Ok(ConeConstraint(SwingConstraint::new(axis, Cap::new(axis, max_angle)?)?))
    }

    /// The rest axis of the limb (unit).
    pub fn axis(&self) -> Vec3 {
        self.0.axis()
    }

    /// The half-angle of the cone, radians.
    pub fn max_angle(&self) -> f64 {
        self.0.region().radius()
    }

    /// The swing region this cone is: a cap of radius
    /// [`ConeConstraint::max_angle`] centred on [`ConeConstraint::axis`].
    pub fn as_swing(&self) -> &SwingConstraint<Cap> {
        &self.0
    }

    /// The angle in radians between the rest axis and the limb, in `[0, pi]`.
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn swing_angle(&self, q: Quat) -> f64 {
        let axis = self.0.axis();
        axis.angle_to(q.rotate(axis))
    }

    /// Whether the limb lies inside the cone (within [`BOUNDARY_TOL`]).
    #[inline]
    pub fn is_valid(&self, q: Quat) -> bool {
        // The swing constraint's test; the centre is the axis, bit for bit.
        let cap = self.0.region();
        cap.contains(q.rotate(cap.center()))
    }

    /// The nearest valid orientation: a valid `q` is returned unchanged
    /// (bit for bit); an invalid one has its swing angle clamped to the
    /// range about the same swing axis, keeping its twist, and stays in the
    /// hemisphere of `q` (`dot(result, q) > 0`): Lee's clamp, the [`Cap`]'s
    /// [`SwingRegion::nearest_rotation`].
    ///
    /// A limb exactly opposite the rest axis has no defined swing axis; the
    /// swing part of the swing-twist split supplies one: the axis of the
    /// half turn, with the sign [`Quat::canonical`] gives it, so that `q`
    /// and `-q` are corrected to the same rotation (for a shortest arc from
    /// +x, its own axis).
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn correct(&self, q: Quat) -> Quat {
        // The cap's nearest rotation, whose test for a centred cap always
        // holds here: the cap is centred on the axis by construction.
        self.0.region().clamp_centred(q)
    }

    /// The signed angle from the limb to the cone's boundary, radians
    /// (`swing_angle(q) - max_angle`: negative inside).
    ///
    /// # Preconditions
    /// `q` has unit length.
    #[inline]
    pub fn signed_distance(&self, q: Quat) -> f64 {
        self.0.signed_distance(q)
    }
}

impl Constraint for ConeConstraint {
    fn is_valid(&self, q: Quat) -> bool {
        ConeConstraint::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        ConeConstraint::correct(self, q)
    }
}

impl SignedDistance for ConeConstraint {
    fn signed_distance(&self, q: Quat) -> f64 {
        ConeConstraint::signed_distance(self, q)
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

    /// Seeded unit quaternions, uniform on the 3-sphere (normalised
    /// 4-vectors of a 64-bit LCG's uniforms, rejected outside the ball).
    fn random_quats(n: usize, seed: u64) -> Vec<Quat> {
        let mut s = seed;
        let mut u = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let q = Quat::from_xyzw(u(), u(), u(), u());
            if q.norm_squared() <= 1.0 {
                if let Ok(q) = q.try_normalize() {
                    out.push(q);
                }
            }
        }
        out
    }

    #[test]
    fn the_cone_is_the_centred_cap_bit_for_bit() {
        // By hand: the limb of a turn by `a` about z, from the rest axis x,
        // is `a` from x, so the signed distance to a cone of 1 rad is a - 1.
        let cone = ConeConstraint::new(Vec3::X, 1.0).unwrap();
        for a in [0.0, 0.3, 1.0, 2.0, 3.0] {
            let q = Quat::from_axis_angle(Vec3::Z, a);
            assert!((cone.signed_distance(q) - (a - 1.0)).abs() < 1e-15, "{a}");
        }
        // Against the swing region with a cap centred on the axis, built
        // from the same (unnormalised) axis, on random cones and
        // orientations: the same constraint, and the same valid set, signed
        // distance and correction bit for bit.
        let axes = random_quats(40, 11);
        let qs = random_quats(500, 12);
        let mut n_corrected = 0;
        for (i, a) in axes.iter().enumerate() {
            let axis = a.vector();
            let max = std::f64::consts::PI * (i as f64 + 0.5) / axes.len() as f64;
            let cone = ConeConstraint::new(axis, max).unwrap();
            let cap = SwingConstraint::new(axis, Cap::new(axis, max).unwrap()).unwrap();
            assert_eq!(*cone.as_swing(), cap, "cone {i}");
            assert_eq!((cone.axis(), cone.max_angle()), (cap.axis(), cap.region().radius()), "cone {i}");
            for &q in &qs {
                assert_eq!(cone.is_valid(q), cap.is_valid(q), "cone {i}, q {q:?}");
                assert_eq!(cone.signed_distance(q).to_bits(), cap.signed_distance(q).to_bits(), "cone {i}, q {q:?}");
                let (c, d) = (cone.correct(q), cap.correct(q));
                assert_eq!(c.to_array().map(f64::to_bits), d.to_array().map(f64::to_bits), "cone {i}, q {q:?}");
                n_corrected += usize::from(!cone.is_valid(q));
            }
        }
        assert!(n_corrected > 5000, "{n_corrected} corrections compared");
    }

    /// Seeded random cones (axis, half-angle in [0, pi]) with an invalid
    /// orientation each.
    fn random_invalid_cases(n: usize, seed: u64) -> Vec<(ConeConstraint, Quat)> {
        // About half of the cases are invalid: three times as many as needed.
        let qs = random_quats(9 * n, seed);
        let mut out = Vec::with_capacity(n);
        for w in qs.chunks_exact(3) {
            let max = std::f64::consts::PI * ((w[1].w + 1.0) * 0.5);
            let cone = ConeConstraint::new(w[0].vector(), max).unwrap();
            if !cone.is_valid(w[2]) {
                out.push((cone, w[2]));
            }
            if out.len() == n {
                return out;
            }
        }
        panic!("only {} invalid cases", out.len())
    }

    #[test]
    fn cone_corrections_land_on_the_boundary_to_a_few_ulps() {
        // Lee's clamp sets the swing angle directly, so the corrected limb
        // is `max_angle` from the axis, and the rotation moved is the swing
        // removed, to rounding: over these cases at most 1.4e-15 radians
        // (the shortest arc through the nearest boundary point, the other
        // way to the same rotation, strays up to 2.5e-14).
        let (mut worst_swing, mut worst_moved) = (0.0f64, 0.0f64);
        for (cone, q) in random_invalid_cases(100_000, 21) {
            let c = cone.correct(q);
            worst_swing = worst_swing.max((cone.swing_angle(c) - cone.max_angle()).abs());
            worst_moved = worst_moved.max((q.angle_to(c) - (cone.swing_angle(q) - cone.max_angle())).abs());
        }
        assert!(worst_swing < 3e-15, "limb off the boundary by {worst_swing:e} rad");
        assert!(worst_moved < 3e-15, "rotation moved {worst_moved:e} rad more or less than the swing removed");
    }

    /// The nearest rotation to `q` on the boundary of `cone`, by search: every
    /// such rotation is a swing by `max_angle` about a direction `n(phi)`
    /// perpendicular to the axis, then a twist `tau` about it; for fixed
    /// `phi` the best twist has `|<q, r>| = sqrt(A^2 + B^2)` with `A`, `B`
    /// the products with the swing and with the swing times the axis, and
    /// `phi` is scanned densely, then refined by golden-section search.
    fn brute_nearest(cone: &ConeConstraint, q: Quat) -> Quat {
        let a = cone.axis();
        let e1 = a.any_perpendicular();
        let e2 = a.cross(e1);
        let pure_axis = Quat::from_xyzw(a.x, a.y, a.z, 0.0);
        let best = |phi: f64| {
            let swing = Quat::from_axis_angle(e1.scale(phi.cos()) + e2.scale(phi.sin()), cone.max_angle());
            let (ca, cb) = (q.dot(swing), q.dot(swing * pure_axis));
            (ca * ca + cb * cb, swing, ca, cb)
        };
        let n = 3600;
        let step = 2.0 * std::f64::consts::PI / n as f64;
        let i = (0..n).max_by(|&i, &j| best(i as f64 * step).0.total_cmp(&best(j as f64 * step).0)).unwrap();
        let (mut lo, mut hi) = ((i as f64 - 1.0) * step, (i as f64 + 1.0) * step);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..100 {
            let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if best(x1).0 > best(x2).0 {
                hi = x2;
            } else {
                lo = x1;
            }
        }
        let (_, swing, ca, cb) = best(0.5 * (lo + hi));
        swing * Quat::from_axis_angle(a, 2.0 * cb.atan2(ca))
    }

    #[test]
    fn cone_correction_is_the_brute_force_nearest_valid_rotation() {
        for (k, (cone, q)) in random_invalid_cases(300, 31).into_iter().enumerate() {
            let (c, b) = (cone.correct(q), brute_nearest(&cone, q));
            assert!(cone.is_valid(c) && (cone.swing_angle(b) - cone.max_angle()).abs() < 1e-12, "case {k}");
            // As near as the search's answer (whose distance is flat in
            // phi, so exact to rounding), and at the same rotation.
            assert!((q.angle_to(c) - q.angle_to(b)).abs() < 1e-12, "case {k}: {} vs {}", q.angle_to(c), q.angle_to(b));
            assert!(c.angle_to(b) < 1e-6, "case {k}: {} rad from the search's answer", c.angle_to(b));
        }
    }

    /// Every batch row as the single query gives it, bit for bit, through
    /// the trait and the type's own methods; the signed distance negative
    /// only on valid rows, positive beyond the boundary tolerance only on
    /// invalid ones (when `exact`).
    fn check_rows<C: SignedDistance + ?Sized>(c: &C, qs: &[Quat], exact: bool, what: &str) {
        let valid = c.is_valid_all(qs);
        let fixed = c.correct_all(qs);
        let dist = c.signed_distance_all(qs);
        assert_eq!(valid.len(), qs.len(), "{what}");
        for (i, &q) in qs.iter().enumerate() {
            assert_eq!(valid[i], c.is_valid(q), "{what}: row {i}");
            assert_eq!(fixed[i].to_array().map(f64::to_bits), c.correct(q).to_array().map(f64::to_bits), "{what}: row {i}");
            assert_eq!(dist[i].to_bits(), c.signed_distance(q).to_bits(), "{what}: row {i}");
            if valid[i] {
                assert_eq!(fixed[i].to_array(), q.to_array(), "{what}: valid row {i} moved");
            }
            if exact && dist[i] < 0.0 {
                assert!(valid[i], "{what}: row {i} inside but invalid");
            }
            if exact && dist[i] > 1e-9 {
                assert!(!valid[i], "{what}: row {i} outside but valid");
            }
        }
        assert!(valid.iter().any(|&v| v) && valid.iter().any(|&v| !v), "{what}: the rows test both answers");
    }

    #[test]
    fn every_constraint_answers_its_batches_row_by_row() {
        use crate::fixed::StaticConstraint;
        use crate::region::{Cap, CapMinusCap, EllipticCap, SwingConstraint, SwingTwist};
        // More rows than one parallel chunk, so that several tasks answer.
        let qs = random_quats(5000, 3);
        let cone = ConeConstraint::new(Vec3::X, 1.2).unwrap();
        check_rows(&cone, &qs, true, "cone");
        // The trait's answers are the inherent methods'.
        for &q in &qs[..200] {
            assert_eq!(Constraint::is_valid(&cone, q), cone.is_valid(q));
            assert_eq!(Constraint::correct(&cone, q).to_array(), cone.correct(q).to_array());
            assert_eq!(SignedDistance::signed_distance(&cone, q).to_bits(), cone.signed_distance(q).to_bits());
        }
        check_rows(&SwingConstraint::new(Vec3::X, Cap::new(Vec3::new(1.0, 0.3, 0.0), 1.0).unwrap()).unwrap(), &qs, true, "cap");
        let ellipse = EllipticCap::new(Vec3::X, Vec3::Y, 1.3, 0.6).unwrap();
        check_rows(&SwingConstraint::new(Vec3::X, ellipse).unwrap(), &qs, true, "elliptic cap");
        let kidney = CapMinusCap::new(Cap::new(Vec3::X, 1.4).unwrap(), Cap::new(Vec3::new(0.3, 1.0, 0.0), 0.6).unwrap()).unwrap();
        check_rows(&SwingConstraint::new(Vec3::X, kidney).unwrap(), &qs, true, "kidney");
        let near = |q: &Quat| Quat::from_xyzw(0.05 * q.x, 0.05 * q.y, 0.05 * q.z, 1.0).try_normalize().unwrap();
        let recorded: Vec<Quat> = qs[..300].iter().map(near).collect();
        let fixed = StaticConstraint::new(&recorded, 0.05).unwrap();
        let mut mixed: Vec<Quat> = qs[300..2800].iter().map(near).collect();
        mixed.extend_from_slice(&qs[2800..]);
        check_rows(&fixed, &mixed, true, "static");
        // SwingTwist has no signed distance: its batches alone (a slower
        // correction, so fewer rows, still several tasks' worth).
        let st = SwingTwist::new(Vec3::X, 1.0, -0.5, 0.8).unwrap();
        let few = &qs[..2100];
        let (valid, out) = (st.is_valid_all(few), st.correct_all(few));
        for (i, &q) in few.iter().enumerate() {
            assert_eq!(valid[i], st.is_valid(q), "swing-twist row {i}");
            assert_eq!(out[i].to_array().map(f64::to_bits), st.correct(q).to_array().map(f64::to_bits), "swing-twist row {i}");
        }
        assert!(valid.iter().any(|&v| v) && valid.iter().any(|&v| !v));
    }

    #[test]
    fn the_learned_constraint_answers_its_batches_row_by_row() {
        use crate::learned::{LearnedConstraint, LearnedParams};
        use crate::som::{train, Lattice, SignMode, SomParams};
        let data = crate::synthetic::spiral_cap(800, 1.2);
        let params = SomParams { lattice: Lattice::grid(8, 8), ..SomParams::default() };
        let (som, _) = train(&params, &data, 1, &mut |_| true).unwrap();
        let owners: Vec<u32> = data.iter().map(|&q| som.winner(q, SignMode::Nearest).index).collect();
        let c = LearnedConstraint::new(som, data.clone(), &owners, LearnedParams::default()).unwrap();
        // Limb directions over the sphere (about half inside the cap) and
        // the samples themselves.
        let mut qs: Vec<Quat> = random_quats(2500, 5).iter().map(|q| Quat::shortest_arc(Vec3::X, q.rotate(Vec3::X))).collect();
        qs.extend_from_slice(&data);
        check_rows(&c, &qs, false, "learned");
    }
}
