//! Property tests (proptest) for the rotation math, the cone constraint, the
//! SOM and the learned constraint (at every SIMD level this CPU has).
//!
//! Conventions under test: `Quat {x, y, z, w}` scalar-last, Hamilton
//! product, active rotation `q.rotate(v) = q v q*`.
//!
//! Failure persistence is switched off so a failing run does not write a
//! `proptest-regressions/` file into the source tree; proptest still prints
//! the minimal failing input.

use jointsom_core::constraint::{ConeConstraint, Constraint};
use jointsom_core::quat::{wrap_angle, Quat, Vec3};
use jointsom_core::som::{train, EpochReport, Lattice, Schedule, SignMode, Som, SomParams, TrainingRng, Winner};
use jointsom_core::Error;
use proptest::prelude::*;
use std::f64::consts::PI;

const TOL: f64 = 1e-12;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------
// Strategies
// ---------------------------------------------------------------------------

/// A component that is usually uniform in (-1, 1) but sometimes exactly
/// 0, -0 or +-1, so that the degenerate branches (w == 0, vector part
/// perpendicular to an axis, axis-aligned inputs) are exercised.
fn sparse_component() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -1.0..1.0f64,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(1.0),
        1 => Just(-1.0),
    ]
}

fn normalise4(x: f64, y: f64, z: f64, w: f64) -> Option<Quat> {
    let n = (x * x + y * y + z * z + w * w).sqrt();
    if n < 1e-3 {
        None
    } else {
        Some(Quat::from_xyzw(x / n, y / n, z / n, w / n))
    }
}

fn normalise3(x: f64, y: f64, z: f64) -> Option<Vec3> {
    let n = (x * x + y * y + z * z).sqrt();
    if n < 1e-3 {
        None
    } else {
        Some(Vec3::new(x / n, y / n, z / n))
    }
}

/// Unit quaternions from four uniform(-1, 1) components (tiny norms rejected).
fn uniform_quat() -> impl Strategy<Value = Quat> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_filter_map("tiny norm", |(x, y, z, w)| normalise4(x, y, z, w))
}

/// Unit quaternions, three quarters uniform, one quarter with exact zeros
/// and ones in the components.
fn unit_quat() -> impl Strategy<Value = Quat> {
    let sparse = (sparse_component(), sparse_component(), sparse_component(), sparse_component())
        .prop_filter_map("tiny norm", |(x, y, z, w)| normalise4(x, y, z, w));
    prop_oneof![3 => uniform_quat(), 1 => sparse]
}

fn uniform_vec() -> impl Strategy<Value = Vec3> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_filter_map("tiny norm", |(x, y, z)| normalise3(x, y, z))
}

/// Unit 3-vectors, including axis-aligned ones and exact zeros.
fn unit_vec() -> impl Strategy<Value = Vec3> {
    let sparse = (sparse_component(), sparse_component(), sparse_component()).prop_filter_map("tiny norm", |(x, y, z)| normalise3(x, y, z));
    prop_oneof![3 => uniform_vec(), 1 => sparse]
}

/// Arbitrary (not unit) 3-vectors in the cube (-1, 1)^3.
fn any_vec() -> impl Strategy<Value = Vec3> {
    (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

/// Any finite f64 of either sign: normal, subnormal, zero, huge.
fn finite_f64() -> impl Strategy<Value = f64> {
    use proptest::num::f64::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
}

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

fn qdiff(a: Quat, b: Quat) -> f64 {
    (a.x - b.x).abs().max((a.y - b.y).abs()).max((a.z - b.z).abs()).max((a.w - b.w).abs())
}

fn vdiff(a: Vec3, b: Vec3) -> f64 {
    (a.x - b.x).abs().max((a.y - b.y).abs()).max((a.z - b.z).abs())
}

fn bits(q: Quat) -> [u64; 4] {
    q.to_array().map(f64::to_bits)
}

fn proto_bits(som: &Som) -> Vec<[u64; 4]> {
    som.prototypes().into_iter().map(bits).collect()
}

/// Parameters for the small test maps.
///
/// Not the paper's schedule: its initial lr 1.0 with radius 4 (then 2)
/// covers the whole of a 4 x 5 or 3 x 3 x 2 lattice, so every node is set
/// to each presented pattern, all prototypes become identical and training
/// "converges" after 3 epochs with a one-point map. Radius 1 and lr 0.5
/// keep the small maps spread out, so the queries below are not trivial.
fn som_params(lattice: Lattice) -> SomParams {
    let schedule = Schedule {
        lr_initial: 0.5,
        lr_min: 0.02,
        lr_factor: 0.5,
        lr_period: 5,
        radius_initial: 1.0,
        radius_min: 0.0,
        radius_factor: 0.5,
        radius_period: 5,
    };
    SomParams { lattice, schedule, max_epochs: 80, init_range: 0.1, tol: 0.0 }
}

/// The number of distinct prototypes (bitwise).
fn distinct(som: &Som) -> usize {
    let mut b = proto_bits(som);
    b.sort_unstable();
    b.dedup();
    b.len()
}

fn lattice() -> impl Strategy<Value = Lattice> {
    prop_oneof![Just(Lattice::grid(4, 5)), Just(Lattice::cube(3, 3, 2))]
}

/// Squared 4-D Euclidean distance (Quat has no `Sub`).
fn dist2(a: Quat, b: Quat) -> f64 {
    let d = Quat::from_xyzw(a.x - b.x, a.y - b.y, a.z - b.z, a.w - b.w);
    d.norm_squared()
}

/// Reference winner: plain argmin of the squared distance, lowest index on ties.
fn brute_winner(protos: &[Quat], q: Quat) -> (usize, f64) {
    let mut best = (0usize, f64::INFINITY);
    for (i, p) in protos.iter().enumerate() {
        let d = dist2(*p, q);
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// Reference best-two: sort by (distance, index).
fn brute_best_two(protos: &[Quat], q: Quat) -> (usize, usize) {
    let mut d: Vec<(f64, usize)> = protos.iter().enumerate().map(|(i, p)| (dist2(*p, q), i)).collect();
    d.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
    (d[0].1, d.get(1).map_or(d[0].1, |x| x.1))
}

/// The documented post-conditions of `swing_twist`.
fn check_swing_twist(q: Quat, axis: Vec3) -> Result<(), TestCaseError> {
    let (swing, twist) = q.swing_twist(axis);
    prop_assert!(qdiff(swing * twist, q) < TOL, "{:?} vs {q:?}", swing * twist);
    prop_assert!((swing.norm() - 1.0).abs() < TOL);
    prop_assert!((twist.norm() - 1.0).abs() < TOL);
    prop_assert!(twist.vector().cross(axis).norm() < TOL, "twist {twist:?} not about {axis:?}");
    prop_assert!(swing.vector().dot(axis).abs() < TOL, "swing {swing:?} not perpendicular to {axis:?}");
    prop_assert!(swing.w >= 0.0, "swing.w = {:e} for q = {q:?}, axis = {axis:?}", swing.w);
    prop_assert!(vdiff(swing.rotate(axis), q.rotate(axis)) < TOL);
    let ta = q.twist_angle(axis);
    prop_assert!(ta > -PI && ta <= PI);
    // The twist angle is a property of the rotation, not of the sign.
    prop_assert!(wrap_angle(ta - (-q).twist_angle(axis)).abs() < 1e-9);
    Ok(())
}

// ---------------------------------------------------------------------------
// Quaternion algebra
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(512))]

    /// q and -q are the same rotation (nalgebra's
    /// `unit_quaternion_double_covering`): identical rotated vectors, and a
    /// rotation distance of exactly zero.
    #[test]
    fn double_covering(q in unit_quat(), v in any_vec()) {
        prop_assert_eq!((-q).rotate(v), q.rotate(v));
        // Not exactly 0: q* q has a rounding residue of ~1e-17 in its vector.
        prop_assert!(q.angle_to(-q) < 1e-15, "{}", q.angle_to(-q));
        prop_assert!((-q).angle_to(q) < 1e-15);
        prop_assert_eq!(q.angle_to(-q), q.angle_to(q));
    }

    /// The Hamilton product composes active rotations left after right.
    #[test]
    fn product_composes_rotations(a in unit_quat(), b in unit_quat(), v in any_vec()) {
        let lhs = (a * b).rotate(v);
        let rhs = a.rotate(b.rotate(v));
        prop_assert!(vdiff(lhs, rhs) < TOL, "{lhs:?} vs {rhs:?}");
    }

    /// rotate(v) is the sandwich q (v, 0) q* computed with the product.
    #[test]
    fn rotate_is_the_sandwich_product(q in unit_quat(), v in any_vec()) {
        let r = q * Quat::from_xyzw(v.x, v.y, v.z, 0.0) * q.conjugate();
        prop_assert!(vdiff(r.vector(), q.rotate(v)) < TOL);
        prop_assert!(r.w.abs() < TOL);
    }

    /// from_axis_angle is a right-handed rotation: it fixes the axis and
    /// turns a perpendicular p to cos(t) p + sin(t) (axis x p).
    #[test]
    fn axis_angle_is_right_handed(axis in uniform_vec(), t in -2.0 * PI..2.0 * PI, v in uniform_vec()) {
        let q = Quat::from_axis_angle(axis, t);
        prop_assert!((q.norm() - 1.0).abs() < TOL);
        prop_assert!(vdiff(q.rotate(axis), axis) < TOL);
        let p = v - axis.scale(v.dot(axis));
        prop_assume!(p.norm() > 1e-3);
        let p = p.scale(1.0 / p.norm());
        let want = p.scale(t.cos()) + axis.cross(p).scale(t.sin());
        prop_assert!(vdiff(q.rotate(p), want) < TOL);
        // Its rotation angle is |t| folded into [0, pi].
        let folded = wrap_angle(t).abs();
        prop_assert!((q.angle() - folded).abs() < 1e-9, "{} vs {}", q.angle(), folded);
        prop_assert!((Quat::IDENTITY.angle_to(q) - folded).abs() < 1e-9);
    }

    #[test]
    fn product_is_associative(a in unit_quat(), b in unit_quat(), c in unit_quat()) {
        prop_assert!(qdiff((a * b) * c, a * (b * c)) < TOL);
    }

    #[test]
    fn conjugate_is_the_inverse(q in unit_quat()) {
        prop_assert!(qdiff(q * q.conjugate(), Quat::IDENTITY) < TOL);
        prop_assert!(qdiff(q.conjugate() * q, Quat::IDENTITY) < TOL);
        prop_assert_eq!(q.conjugate().conjugate(), q);
    }

    /// |a b| = |a| |b|, for unit and non-unit factors.
    #[test]
    fn product_preserves_norm(a in unit_quat(), b in unit_quat(), sa in 0.25..4.0f64, sb in 0.25..4.0f64) {
        prop_assert!(((a * b).norm() - 1.0).abs() < TOL);
        let (a, b) = (a.scale(sa), b.scale(sb));
        let rel = (a * b).norm() / (a.norm() * b.norm()) - 1.0;
        prop_assert!(rel.abs() < TOL);
    }

    #[test]
    fn rotate_preserves_length_and_angles(q in unit_quat(), u in any_vec(), v in any_vec()) {
        prop_assert!((q.rotate(v).norm() - v.norm()).abs() < TOL);
        prop_assert!((q.rotate(u).dot(q.rotate(v)) - u.dot(v)).abs() < TOL);
        // Orientation is preserved too (a rotation, not a reflection).
        let c = q.rotate(u.cross(v));
        prop_assert!(vdiff(c, q.rotate(u).cross(q.rotate(v))) < TOL);
    }
}

// ---------------------------------------------------------------------------
// Normalisation and canonical form
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(512))]

    /// Any finite non-zero input normalises to norm 1, whatever its scale
    /// (components may be huge, subnormal or zero), keeping each sign.
    #[test]
    fn try_normalize_any_finite_input(x in finite_f64(), y in finite_f64(), z in finite_f64(), w in finite_f64()) {
        let q = Quat::from_xyzw(x, y, z, w);
        let r = q.try_normalize();
        if x == 0.0 && y == 0.0 && z == 0.0 && w == 0.0 {
            prop_assert!(r.is_err());
        } else {
            let r = r.unwrap();
            prop_assert!(r.is_finite());
            prop_assert!((r.norm() - 1.0).abs() < 1e-15, "norm {} for {q:?}", r.norm());
            for (a, b) in q.to_array().into_iter().zip(r.to_array()) {
                // Same sign (or underflow to zero); never a flipped sign.
                prop_assert!(a * b >= 0.0 || b == 0.0, "{q:?} -> {r:?}");
            }
        }
        let v = Vec3::new(x, y, z);
        match v.try_normalize() {
            Ok(u) => prop_assert!((u.norm() - 1.0).abs() < 1e-15, "norm {} for {v:?}", u.norm()),
            Err(_) => prop_assert!(x == 0.0 && y == 0.0 && z == 0.0),
        }
    }

    /// Scaling the input by 1e300 or 1e-310 (subnormal) does not change the
    /// direction beyond the precision the subnormal scale leaves.
    #[test]
    fn try_normalize_is_scale_invariant(
        base in (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
        scale in prop_oneof![Just(1.0), Just(1e300), Just(1e308), Just(1e-300), Just(1e-310), Just(3e-320)],
    ) {
        let (x, y, z, w) = base;
        prop_assume!(x.abs().max(y.abs()).max(z.abs()).max(w.abs()) > 0.1);
        let q = Quat::from_xyzw(x, y, z, w);
        let want = q.scale(1.0 / q.norm());
        let got = q.scale(scale).try_normalize().unwrap();
        prop_assert!((got.norm() - 1.0).abs() < 1e-15);
        // 3e-320 keeps ~ 16 bits of the largest component: 1e-4 relative.
        let tol = if scale < 1e-315 { 1e-3 } else if scale < 1e-305 { 1e-11 } else { 1e-15 };
        prop_assert!(qdiff(got, want) < tol, "{got:?} vs {want:?}");
        let v = Vec3::new(x, y, z).scale(scale);
        if let Ok(u) = v.try_normalize() {
            prop_assert!((u.norm() - 1.0).abs() < 1e-15);
        }
    }

    /// Zero and non-finite inputs are errors, never NaN output.
    #[test]
    fn try_normalize_rejects_zero_and_non_finite(
        signs in (any::<bool>(), any::<bool>(), any::<bool>(), any::<bool>()),
        slot in 0usize..4,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        q in unit_quat(),
    ) {
        let z = |neg: bool| if neg { -0.0 } else { 0.0 };
        let zero = Quat::from_xyzw(z(signs.0), z(signs.1), z(signs.2), z(signs.3));
        prop_assert_eq!(zero.try_normalize(), Err(Error::ZeroNorm { what: "quaternion", index: 0 }));
        prop_assert_eq!(zero.vector().try_normalize(), Err(Error::ZeroNorm { what: "vector", index: 0 }));
        let mut a = q.to_array();
        a[slot] = bad;
        let q = Quat::from_xyzw(a[0], a[1], a[2], a[3]);
        prop_assert_eq!(q.try_normalize(), Err(Error::NonFinite { what: "quaternion", index: 0 }));
        if slot < 3 {
            prop_assert_eq!(q.vector().try_normalize(), Err(Error::NonFinite { what: "vector", index: 0 }));
        }
    }

    /// canonical picks w > 0, or for w == 0 the first non-zero of x, y, z
    /// positive; it returns q or -q and is the same for both.
    #[test]
    fn canonical_representative(q in unit_quat()) {
        let c = q.canonical();
        prop_assert!(bits(c) == bits(q) || bits(c) == bits(-q), "{q:?} -> {c:?}");
        let first = [c.x, c.y, c.z].into_iter().find(|v| *v != 0.0).unwrap_or(0.0);
        prop_assert!(c.w > 0.0 || (c.w == 0.0 && first > 0.0), "{q:?} -> {c:?}");
        prop_assert_eq!((-q).canonical(), c);
        prop_assert_eq!(c.canonical(), c);
    }
}

// ---------------------------------------------------------------------------
// Shortest arc, swing-twist, angle_to
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn shortest_arc_maps_from_to_to(from in unit_vec(), to in unit_vec()) {
        let q = Quat::shortest_arc(from, to);
        prop_assert!((q.norm() - 1.0).abs() < TOL);
        prop_assert!(q.w >= 0.0);
        prop_assert!(vdiff(q.rotate(from), to) < 1e-11, "{:?} vs {to:?}", q.rotate(from));
        prop_assert!((q.angle() - from.angle_to(to)).abs() < TOL);
        let v = q.vector();
        if v.norm() > 1e-6 {
            let axis = v.scale(1.0 / v.norm());
            prop_assert!(axis.dot(from).abs() < TOL);
            prop_assert!(axis.dot(to).abs() < TOL);
        }
    }

    /// With from = +x (the rest axis) the x component is exactly zero.
    #[test]
    fn shortest_arc_from_x_has_zero_x(to in unit_vec()) {
        let q = Quat::shortest_arc(Vec3::X, to);
        prop_assert_eq!(q.x, 0.0);
        prop_assert!(q.w >= 0.0);
        prop_assert!(vdiff(q.rotate(Vec3::X), to) < 1e-11);
        prop_assert!((q.angle() - Vec3::X.angle_to(to)).abs() < TOL);
    }

    /// Exactly opposite vectors: a half turn about some perpendicular axis.
    #[test]
    fn shortest_arc_of_opposite_vectors(a in unit_vec()) {
        let q = Quat::shortest_arc(a, -a);
        prop_assert!(q.is_finite());
        prop_assert!((q.norm() - 1.0).abs() < TOL);
        prop_assert!(q.w >= 0.0);
        prop_assert!(q.w.abs() < TOL);
        prop_assert!(vdiff(q.rotate(a), -a) < TOL);
        prop_assert!(q.vector().dot(a).abs() < TOL);
        prop_assert!((q.angle() - PI).abs() < TOL);
        // And the same vector twice is the identity.
        prop_assert_eq!(Quat::shortest_arc(a, a), Quat::IDENTITY);
    }

    #[test]
    fn swing_twist_decomposes(q in unit_quat(), axis in unit_vec()) {
        check_swing_twist(q, axis)?;
    }

    /// Half-turn swings: w == 0 and the vector part perpendicular to the
    /// axis up to rounding, so the projection on the axis is a rounding
    /// residue of either sign. The nearly degenerate case of the split.
    #[test]
    fn swing_twist_of_half_turn_swings(axis in unit_vec(), r in uniform_vec()) {
        let p = axis.cross(r);
        prop_assume!(p.norm() > 1e-3);
        let p = p.scale(1.0 / p.norm());
        check_swing_twist(Quat::from_xyzw(p.x, p.y, p.z, 0.0), axis)?;
        check_swing_twist(Quat::from_xyzw(p.x, p.y, p.z, -0.0), axis)?;
    }

    /// Building q from a known swing and twist recovers them.
    #[test]
    fn swing_twist_recovers_its_factors(
        axis in uniform_vec(),
        dir in uniform_vec(),
        s_angle in 0.0..3.1f64,
        t_angle in -3.1..3.1f64,
    ) {
        let p = dir - axis.scale(dir.dot(axis));
        prop_assume!(p.norm() > 1e-3);
        let sw = Quat::from_axis_angle(p.scale(1.0 / p.norm()), s_angle);
        let tw = Quat::from_axis_angle(axis, t_angle);
        let (s, t) = (sw * tw).swing_twist(axis);
        prop_assert!(qdiff(s, sw) < 1e-11, "{s:?} vs {sw:?}");
        prop_assert!(qdiff(t, tw) < 1e-11, "{t:?} vs {tw:?}");
        prop_assert!(((sw * tw).twist_angle(axis) - t_angle).abs() < 1e-11);
    }

    #[test]
    fn angle_to_is_a_metric(a in unit_quat(), b in unit_quat(), c in unit_quat(), v in uniform_vec()) {
        let ab = a.angle_to(b);
        prop_assert!((0.0..=PI).contains(&ab), "{ab}");
        prop_assert!((ab - b.angle_to(a)).abs() < TOL);
        prop_assert_eq!(a.angle_to(-b), ab);
        prop_assert_eq!((-a).angle_to(b), ab);
        prop_assert_eq!((-a).angle_to(-b), ab);
        prop_assert!(a.angle_to(c) <= ab + b.angle_to(c) + 1e-12);
        // Left- and right-invariant (a bi-invariant metric on SO(3)).
        prop_assert!(((c * a).angle_to(c * b) - ab).abs() < 1e-11);
        prop_assert!(((a * c).angle_to(b * c) - ab).abs() < 1e-11);
        // It is the angle of the relative rotation a* b ...
        prop_assert!(((a.conjugate() * b).angle() - ab).abs() < TOL);
        // ... so no vector is turned further apart by a and b than that,
        // and the relative rotation's own axis is turned by exactly it.
        prop_assert!(a.rotate(v).angle_to(b.rotate(v)) <= ab + 1e-12);
        let r = a.conjugate() * b;
        if r.vector().norm() > 1e-3 && r.w.abs() > 1e-3 {
            let axis = r.vector().scale(1.0 / r.vector().norm());
            let p = axis.any_perpendicular();
            prop_assert!((p.angle_to(r.rotate(p)) - ab).abs() < 1e-9);
        }
    }
}

// ---------------------------------------------------------------------------
// Cone constraint
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(1024))]

    #[test]
    fn cone_correct(q in unit_quat(), axis in unit_vec(), max_angle in 0.0..=PI) {
        let cone = ConeConstraint::new(axis, max_angle).unwrap();
        let a = cone.axis();
        let c = cone.correct(q);
        prop_assert!(c.is_finite());
        prop_assert!((c.norm() - 1.0).abs() < TOL);
        prop_assert!(cone.is_valid(c), "corrected {c:?} swing {} > {max_angle}", cone.swing_angle(c));
        if cone.is_valid(q) {
            prop_assert_eq!(bits(c), bits(q));
        } else {
            // On the boundary.
            prop_assert!((cone.swing_angle(c) - max_angle).abs() < 1e-9,
                "swing {} vs max {max_angle}", cone.swing_angle(c));
            // Same twist about the rest axis.
            let dt = wrap_angle(c.twist_angle(a) - q.twist_angle(a));
            prop_assert!(dt.abs() < 1e-9, "twist {} vs {}", c.twist_angle(a), q.twist_angle(a));
            // Same hemisphere as q: the 4-D angle between them is half the
            // swing removed, so dot = cos((swing - max) / 2), > 0 except when
            // a limb exactly opposite the axis meets max_angle = 0 (then 0:
            // q and -q are equally far, and no answer can do better).
            let removed = cone.swing_angle(q) - max_angle;
            prop_assert!((c.dot(q) - (0.5 * removed).cos()).abs() < 1e-9,
                "dot {} vs cos({removed} / 2)", c.dot(q));
            if removed < PI - 1e-6 {
                prop_assert!(c.dot(q) > 0.0, "dot {}", c.dot(q));
            }
            // The limb moved straight towards the rest axis: the nearest
            // point of the cone, swing - max_angle away.
            let moved = c.rotate(a).angle_to(q.rotate(a));
            prop_assert!((moved - (cone.swing_angle(q) - max_angle)).abs() < 1e-9,
                "moved {moved}, swing {}, max {max_angle}", cone.swing_angle(q));
        }
        // q and -q: same validity, same corrected rotation.
        prop_assert_eq!(cone.is_valid(-q), cone.is_valid(q));
        prop_assert_eq!(-cone.correct(-q), c);
        // Correcting twice changes nothing.
        prop_assert_eq!(bits(cone.correct(c)), bits(c));
    }

    /// Limbs opposite the rest axis (half-turn swings, exactly or up to
    /// rounding, optionally twisted): corrected onto the boundary, to the
    /// same rotation for q and -q.
    #[test]
    fn cone_correct_opposite_limbs(
        axis in unit_vec(),
        r in uniform_vec(),
        twist in prop_oneof![Just(0.0), -PI..PI],
        max_angle in 0.0..3.1f64,
    ) {
        let cone = ConeConstraint::new(axis, max_angle).unwrap();
        let a = cone.axis();
        let p = a.cross(r);
        prop_assume!(p.norm() > 1e-3);
        let p = p.scale(1.0 / p.norm());
        let q = Quat::from_xyzw(p.x, p.y, p.z, 0.0) * Quat::from_axis_angle(a, twist);
        prop_assert!(vdiff(q.rotate(a), -a) < 1e-12);
        prop_assert!(!cone.is_valid(q));
        let c = cone.correct(q);
        prop_assert!(cone.is_valid(c));
        prop_assert!((cone.swing_angle(c) - max_angle).abs() < 1e-9);
        prop_assert!(wrap_angle(c.twist_angle(a) - q.twist_angle(a)).abs() < 1e-9);
        let d = cone.correct(-q);
        prop_assert!(d.angle_to(c) < 1e-12, "correct(-q) is {} rad from correct(q)", d.angle_to(c));
        prop_assert!(c.dot(q) >= -1e-15);
    }

    /// The parallel slice versions agree with the scalar ones.
    #[test]
    fn cone_slices_match_scalar(qs in prop::collection::vec(uniform_quat(), 0..40), max_angle in 0.0..=PI) {
        let cone = ConeConstraint::new(Vec3::new(0.3, -0.4, 0.5), max_angle).unwrap();
        let valid: Vec<bool> = qs.iter().map(|&q| cone.is_valid(q)).collect();
        let fixed: Vec<[u64; 4]> = qs.iter().map(|&q| bits(cone.correct(q))).collect();
        prop_assert_eq!(cone.is_valid_all(&qs), valid);
        prop_assert_eq!(cone.correct_all(&qs).into_iter().map(bits).collect::<Vec<_>>(), fixed);
    }
}

// ---------------------------------------------------------------------------
// SOM
// ---------------------------------------------------------------------------

proptest! {
    #![proptest_config(config(12))]

    /// Same seed: bit-identical prototypes and summary; another seed: a
    /// different map. The progress reports follow the schedule.
    #[test]
    fn som_training_is_seeded(
        data in prop::collection::vec(uniform_quat(), 50..200),
        lattice in lattice(),
        seed in any::<u64>(),
        other in any::<u64>(),
    ) {
        prop_assume!(seed != other);
        let params = som_params(lattice);
        let mut reports: Vec<EpochReport> = Vec::new();
        let (a, sa) = train(&params, &data, seed, &mut |r| { reports.push(*r); true }).unwrap();
        let (b, sb) = train(&params, &data, seed, &mut |_| true).unwrap();
        let (c, _) = train(&params, &data, other, &mut |_| true).unwrap();
        prop_assert_eq!(a.len(), lattice.len());
        prop_assert_eq!(proto_bits(&a), proto_bits(&b));
        prop_assert_eq!(&sa, &sb);
        prop_assert_ne!(proto_bits(&a), proto_bits(&c));
        // The map is spread out, not collapsed onto one point.
        prop_assert!(distinct(&a) > lattice.len() / 2, "{} distinct prototypes", distinct(&a));

        // Summary and reports are consistent with each other and the schedule.
        prop_assert_eq!(reports.len(), sa.n_epochs);
        prop_assert!(sa.n_epochs >= 1 && sa.n_epochs <= params.max_epochs);
        prop_assert_eq!(reports[0].changed, data.len());
        for (t, r) in reports.iter().enumerate() {
            prop_assert_eq!(r.epoch, t);
            prop_assert_eq!(r.learning_rate, params.schedule.learning_rate(t));
            prop_assert_eq!(r.neighbourhood, params.schedule.neighbourhood(t));
        }
        let last = reports.last().unwrap();
        prop_assert_eq!(last.changed, sa.changed_last);
        prop_assert_eq!(sa.converged, sa.changed_last == 0 && sa.n_epochs >= 2);
        prop_assert_eq!(sa.winners.len(), data.len());
        prop_assert!(sa.winners.iter().all(|&w| (w as usize) < lattice.len()));
        // Weights are convex mixtures of the init (|c| < 0.1) and unit data.
        for p in a.prototypes() {
            prop_assert!(p.is_finite() && p.norm() <= 1.0 + 0.2);
        }
    }

    /// Winner queries: parallel == sequential == brute force; Nearest is
    /// never farther than Strict and does not see the sign.
    #[test]
    fn som_winner_queries(
        data in prop::collection::vec(uniform_quat(), 50..120),
        queries in prop::collection::vec(unit_quat(), 600..1500),
        lattice in lattice(),
        seed in any::<u64>(),
    ) {
        let (som, _) = train(&som_params(lattice), &data, seed, &mut |_| true).unwrap();
        let protos = som.prototypes();
        for mode in [SignMode::Strict, SignMode::Nearest] {
            let par = som.winners(&queries, mode);
            let seq: Vec<Winner> = queries.iter().map(|&q| som.winner(q, mode)).collect();
            prop_assert_eq!(&par, &seq);
        }
        for &q in &queries {
            let s = som.winner(q, SignMode::Strict);
            let n = som.winner(q, SignMode::Nearest);
            let m = som.winner(-q, SignMode::Nearest);
            let (bi, bd) = brute_winner(&protos, q);
            prop_assert_eq!(s.index as usize, bi);
            prop_assert!((s.dist2 - bd).abs() < TOL);
            prop_assert!(!s.flipped);
            prop_assert!(n.dist2 <= s.dist2);
            prop_assert_eq!(n.dist2.to_bits(), m.dist2.to_bits());
            let (fi, fd) = brute_winner(&protos, -q);
            if fd != bd {
                prop_assert_eq!(n.index, m.index);
                prop_assert_eq!(n.flipped, !m.flipped);
                prop_assert_eq!(n.flipped, fd < bd);
                prop_assert_eq!(n.index as usize, if fd < bd { fi } else { bi });
            }
        }
    }

    /// Quantization and topographic errors: in range, and equal to a
    /// reference computation.
    #[test]
    fn som_error_measures(
        data in prop::collection::vec(uniform_quat(), 50..200),
        lattice in lattice(),
        seed in any::<u64>(),
    ) {
        let (som, _) = train(&som_params(lattice), &data, seed, &mut |_| true).unwrap();
        let protos = som.prototypes();
        let n = data.len() as f64;
        let mut qe_ref = [0.0f64; 2];
        let mut te_ref = [0usize; 2];
        for (k, mode) in [SignMode::Strict, SignMode::Nearest].into_iter().enumerate() {
            for &q in &data {
                qe_ref[k] += som.winner(q, mode).dist2.sqrt();
                let q2 = if mode == SignMode::Nearest && som.winner(q, mode).flipped { -q } else { q };
                let (a, b) = brute_best_two(&protos, q2);
                prop_assert_eq!(som.best_two(q, mode), (a, b));
                prop_assert_ne!(a, b);
                te_ref[k] += usize::from(lattice.chebyshev(a, b) > 1);
            }
            let qe = som.quantization_error(&data, mode).unwrap();
            let te = som.topographic_error(&data, mode).unwrap();
            prop_assert!((0.0..=2.0).contains(&qe), "qe {qe}");
            prop_assert!((0.0..=1.0).contains(&te), "te {te}");
            prop_assert!((qe - qe_ref[k] / n).abs() < TOL, "qe {qe} vs {}", qe_ref[k] / n);
            prop_assert_eq!(te, te_ref[k] as f64 / n);
        }
        let qs = som.quantization_error(&data, SignMode::Strict).unwrap();
        let qn = som.quantization_error(&data, SignMode::Nearest).unwrap();
        prop_assert!(qn <= qs + TOL);
        // Trained on the data, the map is much closer to it than a random
        // 4-vector is (sqrt(2) for independent unit quaternions).
        prop_assert!(qs < 1.0, "qe {qs}");
    }
}

/// An independent, plain (array-of-structs) implementation of the training
/// protocol in the module docs, replaying the documented random stream.
/// Returns the prototypes, epochs run, converged flag and last winners.
fn reference_train(params: &SomParams, data: &[Quat], seed: u64) -> (Vec<Quat>, usize, bool, Vec<u32>) {
    let l = params.lattice;
    let s = params.schedule;
    let mut rng = TrainingRng::new(seed);
    let mut w = rng.initial_weights(l.len(), params.init_range);
    let mut order = vec![0u32; data.len()];
    let mut winners = vec![u32::MAX; data.len()];
    let (mut epochs, mut converged) = (0, false);
    for t in 0..params.max_epochs {
        let lr = (s.lr_initial * s.lr_factor.powi((t / s.lr_period) as i32)).max(s.lr_min);
        let radius = (s.radius_initial * s.radius_factor.powi((t / s.radius_period) as i32)).max(s.radius_min);
        let radius = radius.floor() as usize;
        rng.next_order(&mut order);
        let mut changed = 0;
        for &p in &order {
            let x = data[p as usize];
            let mut win = 0;
            let mut best = f64::INFINITY;
            for (i, wi) in w.iter().enumerate() {
                let (dx, dy, dz, dw) = (wi.x - x.x, wi.y - x.y, wi.z - x.z, wi.w - x.w);
                let d = dx * dx + dy * dy + dz * dz + dw * dw;
                if d < best {
                    best = d;
                    win = i;
                }
            }
            for (i, wi) in w.iter_mut().enumerate() {
                if l.chebyshev(i, win) <= radius {
                    if lr == 1.0 {
                        // The documented exact copy at lr = 1.
                        *wi = x;
                    } else {
                        wi.x += lr * (x.x - wi.x);
                        wi.y += lr * (x.y - wi.y);
                        wi.z += lr * (x.z - wi.z);
                        wi.w += lr * (x.w - wi.w);
                    }
                }
            }
            changed += usize::from(winners[p as usize] != win as u32);
            winners[p as usize] = win as u32;
        }
        epochs = t + 1;
        // Converged: no winner changed, with the neighbourhood at its
        // final size (the radius schedule's floor, or its constant value),
        // both capped where they cover the whole lattice.
        let last = if s.radius_factor < 1.0 { s.radius_min } else { s.radius_initial };
        let span = l.rows.max(l.cols).max(l.layers) - 1;
        if t >= 1 && changed == 0 && radius.min(span) == (last.floor() as usize).min(span) {
            converged = true;
            break;
        }
    }
    (w, epochs, converged, winners)
}

proptest! {
    #![proptest_config(config(12))]

    /// `train` is bit-identical to the reference replay of the protocol,
    /// with the small-map schedule and with the paper's own.
    #[test]
    fn som_training_matches_the_reference_protocol(
        data in prop::collection::vec(uniform_quat(), 50..150),
        lattice in lattice(),
        seed in any::<u64>(),
        paper in any::<bool>(),
    ) {
        let mut params = som_params(lattice);
        if paper {
            params.schedule = Schedule::default();
        }
        let (som, summary) = train(&params, &data, seed, &mut |_| true).unwrap();
        let (w, epochs, converged, winners) = reference_train(&params, &data, seed);
        prop_assert_eq!(proto_bits(&som), w.into_iter().map(bits).collect::<Vec<_>>());
        prop_assert_eq!(summary.n_epochs, epochs);
        prop_assert_eq!(summary.converged, converged);
        prop_assert_eq!(summary.winners, winners);
    }

    /// The documented random stream: initial weights uniform in
    /// (-range, range), node by node; each order a permutation.
    #[test]
    fn training_rng_stream(seed in any::<u64>(), range in 1e-3..10.0f64, n in 1usize..40) {
        let a = TrainingRng::new(seed).initial_weights(n, range);
        let b = TrainingRng::new(seed).initial_weights(n, range);
        prop_assert_eq!(a.iter().map(|q| bits(*q)).collect::<Vec<_>>(), b.iter().map(|q| bits(*q)).collect::<Vec<_>>());
        prop_assert_eq!(a.len(), n);
        for q in &a {
            for c in q.to_array() {
                prop_assert!(c > -range && c < range, "{c} outside +-{range}");
            }
        }
        // Not degenerate: the components are spread (4n draws).
        let mut all: Vec<u64> = a.iter().flat_map(|q| q.to_array().map(f64::to_bits)).collect();
        all.sort_unstable();
        all.dedup();
        prop_assert_eq!(all.len(), 4 * n);
        let mut rng = TrainingRng::new(seed);
        let mut order = vec![0u32; n];
        rng.next_order(&mut order);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        prop_assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>());
    }
}

/// Training and queries give the same answers on 1, 2 and 4 rayon threads.
#[test]
fn som_results_do_not_depend_on_thread_count() {
    // Deterministic data: a golden-angle spiral of 300 rotations.
    let data: Vec<Quat> = (0..300)
        .map(|i| {
            let t = i as f64;
            let axis = Vec3::new((t * 2.399_963).cos(), (t * 2.399_963).sin(), 0.3);
            let axis = axis.scale(1.0 / axis.norm());
            Quat::from_axis_angle(axis, (t * 0.618_034).fract() * 2.5)
        })
        .collect();
    let queries: Vec<Quat> = (0..5000)
        .map(|i| {
            let t = i as f64 * 0.37;
            Quat::from_xyzw(t.sin(), (1.3 * t).cos(), (0.7 * t).sin(), (2.1 * t).cos()).try_normalize().unwrap()
        })
        .collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            assert_eq!(rayon::current_num_threads(), threads);
            let (som, summary) = train(&som_params(Lattice::cube(3, 3, 2)), &data, 42, &mut |_| true).unwrap();
            let ws = som.winners(&queries, SignMode::Strict);
            let wn = som.winners(&queries, SignMode::Nearest);
            let qe = som.quantization_error(&queries, SignMode::Nearest).unwrap().to_bits();
            let te = som.topographic_error(&queries, SignMode::Nearest).unwrap().to_bits();
            (proto_bits(&som), summary, ws, wn, qe, te)
        })
    };
    let one = run(1);
    for threads in [2, 4] {
        let other = run(threads);
        assert_eq!(one.0, other.0, "prototypes differ with {threads} threads");
        assert_eq!(one.1, other.1, "summary differs with {threads} threads");
        assert_eq!(one.2, other.2, "strict winners differ with {threads} threads");
        assert_eq!(one.3, other.3, "nearest winners differ with {threads} threads");
        assert_eq!(one.4, other.4, "quantization error differs with {threads} threads");
        assert_eq!(one.5, other.5, "topographic error differs with {threads} threads");
    }
}

/// Epochs at learning rate 1 with a neighbourhood run on the map's distinct
/// vectors (`som::copies`): bit-identical to the reference replay, for every
/// kernel (the scalar one runs that module's plain loops), on 2-D and 3-D
/// lattices whose box rows are shorter than 4, 4 to 7, 8 to 16 and longer,
/// over enough presentations for the sweeps (every 32) and the compaction
/// of the random initial vectors, with data full of exact duplicates (so
/// that distinct slots tie exactly and the lowest node must win), and
/// through the switch to `lr < 1` (the weights written back).
#[test]
fn learning_rate_one_epochs_match_the_reference_protocol() {
    use jointsom_core::som::train_with_kernel;
    use jointsom_core::som::winner::Kernel;
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut unit = || {
        let mut c = [0.0; 4];
        for v in &mut c {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            *v = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        Quat::from_xyzw(c[0], c[1], c[2], c[3]).try_normalize().unwrap()
    };
    let distinct: Vec<Quat> = (0..120).map(|_| unit()).collect();
    // 400 patterns drawn from 120 distinct ones.
    let data: Vec<Quat> = (0..400).map(|i| distinct[(i * 37 + i / 7) % distinct.len()]).collect();
    for (lattice, radius) in [
        (Lattice::grid(30, 30), 4.0),
        (Lattice::grid(12, 15), 2.0),
        (Lattice::grid(20, 40), 9.0),
        (Lattice::grid(9, 3), 1.0),
        (Lattice::cube(7, 6, 5), 1.0),
        (Lattice::cube(10, 10, 9), 3.0),
        (Lattice::grid(1, 1), 2.0),
        (Lattice::grid(1, 7), 1.0),
        (Lattice::cube(2, 1, 3), 1.0),
    ] {
        for lr_epochs in [3usize, 1] {
            let schedule = Schedule {
                lr_initial: 1.0,
                lr_min: 0.02,
                lr_factor: 0.5,
                lr_period: lr_epochs,
                radius_initial: radius,
                radius_min: 0.0,
                radius_factor: 0.5,
                radius_period: lr_epochs,
            };
            let params = SomParams { lattice, schedule, max_epochs: lr_epochs + 1, init_range: 0.1, tol: 0.0 };
            let (w, epochs, converged, winners) = reference_train(&params, &data, 5);
            let w: Vec<[u64; 4]> = w.into_iter().map(bits).collect();
            for kernel in Kernel::available() {
                let what = format!("{lattice:?}, radius {radius}, {lr_epochs} epochs at lr 1, kernel {}", kernel.name());
                let (som, summary) = train_with_kernel(&params, &data, 5, kernel, &mut |_| true).unwrap();
                assert_eq!(proto_bits(&som), w, "{what}: prototypes");
                assert_eq!((summary.n_epochs, summary.converged), (epochs, converged), "{what}");
                assert_eq!(summary.winners, winners, "{what}: winners");
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The learned constraint: properties of its corrections that hold whatever
// the algorithm, at every SIMD level this CPU has
// ---------------------------------------------------------------------------

mod learned {
    use super::{unit_quat, unit_vec};
    use jointsom_core::learned::{LearnedConstraint, LearnedParams};
    use jointsom_core::quat::{Quat, Vec3};
    use jointsom_core::region::{Cap, CapMinusCap, SwingConstraint};
    use jointsom_core::simd::Level;
    use jointsom_core::som::{train, Lattice, SomParams};
    use jointsom_core::synthetic::spiral_cap;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    use std::sync::OnceLock;

    /// A fitted constraint at each vector level (see [`levels`]) and its
    /// samples. For the "no farther than the nearest sample" property,
    /// queries up to [`NEAREST_WITHIN`] from their nearest sample are
    /// checked: there it held in every one of 40,000 measured queries per
    /// model (half in the plane of the swing-only data), up to [`slack`].
    /// Farther out, some corrections end on a boundary point farther than
    /// the nearest sample (the Python suite pins such a case:
    /// tests/unit/test_learned_properties.py).
    struct Model {
        name: &'static str,
        at: Vec<LearnedConstraint>,
        samples: Vec<Quat>,
    }

    /// The levels the properties run at: every one this CPU has, or only
    /// the one `JOINTSOM_SIMD` names (`make test` reruns this file so at
    /// each lower level).
    fn levels() -> Vec<Level> {
        if std::env::var_os("JOINTSOM_SIMD").is_some() {
            vec![Level::best()]
        } else {
            Level::available()
        }
    }

    /// Queries checked by the nearest-sample property: within this many `h`
    /// of their nearest sample.
    const NEAREST_WITHIN: f64 = 8.0;

    /// How far (in `h`) a correction may lie beyond the nearest valid
    /// point: the documented overshoot past the boundary
    /// (`learned::OVERSHOOT`, 1e-3, with a relative 1e-9 and rounding on
    /// top); at margin 0 the documented known limit of `correct` (a long
    /// step landing up to about 0.7 `h` deeper). There the hulls of
    /// swing-only data are flat, and queries in their plane landed up to
    /// 0.06 `h` deeper than the nearest sample.
    fn slack(c: &LearnedConstraint) -> f64 {
        if c.params().margin == 0.0 {
            0.7
        } else {
            1.000_01e-3
        }
    }

    fn fit(name: &'static str, data: Vec<Quat>, lattice: Lattice, k: usize, margin: f64) -> Model {
        let params = SomParams { lattice, max_epochs: 300, ..SomParams::default() };
        let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
        let p = LearnedParams { k, margin, ..LearnedParams::default() };
        let at = levels()
            .into_iter()
            .map(|l| {
                let c = LearnedConstraint::new_at_level(som.clone(), data.clone(), &summary.winners, p, l).unwrap();
                assert_eq!(c.simd_level(), l);
                c
            })
            .collect();
        Model { name, at, samples: data }
    }

    /// Swing-only data (a cap; a cap minus a hole, non-convex) and
    /// swing-plus-twist data (a 3-D set), at several margins.
    fn models() -> &'static [Model] {
        static MODELS: OnceLock<Vec<Model>> = OnceLock::new();
        MODELS.get_or_init(|| {
            let cap = spiral_cap(400, 1.0);
            let hole = Vec3::new(70f64.to_radians().cos(), 70f64.to_radians().sin(), 0.0);
            let kidney = SwingConstraint::new(
                Vec3::X,
                CapMinusCap::new(Cap::new(Vec3::X, 80f64.to_radians()).unwrap(), Cap::new(hole, 35f64.to_radians()).unwrap()).unwrap(),
            )
            .unwrap();
            let kidney_data: Vec<Quat> = spiral_cap(700, 80f64.to_radians()).into_iter().filter(|&q| kidney.is_valid(q)).collect();
            // Twists spread over [-0.6, 0.6] rad by the golden ratio.
            let twisted: Vec<Quat> = spiral_cap(900, 0.9)
                .into_iter()
                .enumerate()
                .map(|(i, s)| s * Quat::from_axis_angle(Vec3::X, ((i as f64 * 0.618_033_988_749_895).fract() - 0.5) * 1.2))
                .collect();
            let grid = Lattice::grid(8, 8);
            vec![
                fit("cap, margin 0", cap.clone(), grid, 16, 0.0),
                fit("cap, margin 0.5", cap.clone(), grid, 16, 0.5),
                fit("cap, margin 2", cap, grid, 16, 2.0),
                fit("kidney, margin 0.5", kidney_data, grid, 16, 0.5),
                fit("swing-twist, margin 0.5", twisted.clone(), Lattice::cube(6, 6, 4), 32, 0.5),
                fit("swing-twist, margin 2", twisted, Lattice::cube(6, 6, 4), 32, 2.0),
            ]
        })
    }

    /// A model and a unit query: anywhere (uniform or with exact zeros and
    /// ones), or near one of its samples (up to 12 `h`, either sign).
    fn query() -> impl Strategy<Value = (usize, Quat)> {
        let n = models().len();
        (0..n, any::<bool>(), unit_quat(), any::<proptest::sample::Index>(), unit_vec(), 0.0..12.0f64, any::<bool>()).prop_map(
            |(m, anywhere, u, at, dir, r, neg)| {
                if anywhere {
                    return (m, u);
                }
                let model = &models()[m];
                let s = model.samples[at.index(model.samples.len())];
                let q = (s * Quat::from_axis_angle(dir, r * model.at[0].h())).try_normalize().unwrap();
                (m, if neg { -q } else { q })
            },
        )
    }

    fn nearest_angle(samples: &[Quat], q: Quat) -> f64 {
        samples.iter().map(|s| q.angle_to(*s)).fold(f64::INFINITY, f64::min)
    }

    fn bits(q: Quat) -> [u64; 4] {
        q.to_array().map(f64::to_bits)
    }

    /// `cases` seeded cases (the same on every run).
    fn run<S: Strategy>(name: &str, cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>)
    where
        S::Value: std::fmt::Debug,
    {
        let mut seed = [7u8; 32];
        for (s, b) in seed.iter_mut().zip(name.bytes()) {
            *s ^= b;
        }
        let config = Config { cases, failure_persistence: None, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed));
        if let Err(e) = runner.run(&strategy, test) {
            panic!("{name}: {e}");
        }
    }

    /// `is_valid(correct(q))`; `correct(q) == q` bit for bit when `q` is
    /// valid; `dot(correct(q), q) >= 0`; a valid answer is its own
    /// correction; and every level answers alike, bit for bit.
    #[test]
    fn learned_corrections_are_valid_unchanged_when_valid_and_in_the_query_hemisphere() {
        run("valid", 600, query(), |(m, q)| {
            let model = &models()[m];
            let first = model.at[0].correct(q);
            for c in &model.at {
                let what = format!("{} at level {}", model.name, c.simd_level().name());
                let out = c.correct(q);
                prop_assert!(out.is_finite() && (out.norm() - 1.0).abs() < 1e-12, "{what}: {out:?}");
                prop_assert!(c.is_valid(out), "{what}: correct({q:?}) = {out:?} is not valid");
                if c.is_valid(q) {
                    prop_assert_eq!(bits(out), bits(q), "{}: valid input changed", what);
                }
                prop_assert!(out.dot(q) >= 0.0, "{what}: {out:?} not in the hemisphere of {q:?}");
                prop_assert_eq!(bits(c.correct(out)), bits(out), "{}: the correction moved again", what);
                prop_assert_eq!(bits(out), bits(first), "{}: differs from level {}", what, model.at[0].simd_level().name());
            }
            Ok(())
        });
    }

    /// The nearest training sample is valid, so the correction (the nearest
    /// valid point, up to `slack`) is no farther from `q` than that sample,
    /// for queries within `NEAREST_WITHIN` of the data. (At margin 0 the
    /// nearest sample is often a vertex of the hull, the nearest valid
    /// point itself.)
    #[test]
    fn learned_correction_is_no_farther_than_the_nearest_sample() {
        run("nearest", 600, query(), |(m, q)| {
            let model = &models()[m];
            let near = nearest_angle(&model.samples, q);
            for c in &model.at {
                if near <= NEAREST_WITHIN * c.h() {
                    let moved = q.angle_to(c.correct(q));
                    prop_assert!(
                        moved <= near + slack(c) * c.h(),
                        "{} at level {}: moved {} h, nearest sample {} h",
                        model.name,
                        c.simd_level().name(),
                        moved / c.h(),
                        near / c.h()
                    );
                }
            }
            Ok(())
        });
    }

    /// A batch: scattered queries, or a walk of steps up to `h` long from a
    /// query (a recorded motion: neighbouring frames close together, as
    /// the batch hints expect), through the boundary and back.
    fn batch() -> impl Strategy<Value = Vec<Quat>> {
        let scattered = prop::collection::vec(query(), 1..64).prop_map(|qs| qs.into_iter().map(|(_, q)| q).collect());
        let walk = (query(), prop::collection::vec((unit_vec(), 0.0..1.0f64), 1..200)).prop_map(|((m, start), steps)| {
            let h = models()[m].at[0].h();
            let mut q = start;
            let mut out = vec![q];
            for (axis, t) in steps {
                q = (q * Quat::from_axis_angle(axis, t * h)).try_normalize().unwrap();
                out.push(q);
            }
            out
        });
        prop_oneof![scattered, walk]
    }

    /// Batches (in Morton order, with hints carried between queries) give
    /// the single-query answers bit for bit.
    #[test]
    fn learned_batches_answer_as_single_queries() {
        run("batch", 200, (0..models().len(), batch()), |(m, qs)| {
            for c in &models()[m].at {
                let all = c.correct_all(&qs);
                let valid = c.is_valid_all(&qs);
                for (i, &q) in qs.iter().enumerate() {
                    let level = c.simd_level().name();
                    prop_assert_eq!(bits(all[i]), bits(c.correct(q)), "row {} of {} at level {}", i, qs.len(), level);
                    prop_assert_eq!(valid[i], c.is_valid(q), "row {} of {} at level {}", i, qs.len(), level);
                }
            }
            Ok(())
        });
    }
}
