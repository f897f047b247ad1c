//! Deterministic edge cases: identity, half turns, cone boundaries,
//! opposite limbs, extreme magnitudes, sign of q, degenerate maps and every
//! error variant.

use jointsom_core::batch;
use jointsom_core::constraint::{ConeConstraint, BOUNDARY_TOL};
use jointsom_core::quat::{check_all, normalize_all, quats_from_flat, vec3s_from_flat, wrap_angle, Quat, Vec3};
use jointsom_core::som::{train, Lattice, SignMode, Som, SomParams};
use jointsom_core::Error;
use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

const BASIS: [Vec3; 3] = [Vec3::X, Vec3::Y, Vec3::Z];

fn bits(q: Quat) -> [u64; 4] {
    q.to_array().map(f64::to_bits)
}

fn qdiff(a: Quat, b: Quat) -> f64 {
    (a.x - b.x).abs().max((a.y - b.y).abs()).max((a.z - b.z).abs()).max((a.w - b.w).abs())
}

fn vdiff(a: Vec3, b: Vec3) -> f64 {
    (a.x - b.x).abs().max((a.y - b.y).abs()).max((a.z - b.z).abs())
}

fn unit(x: f64, y: f64, z: f64) -> Vec3 {
    Vec3::new(x, y, z).try_normalize().unwrap()
}

/// A half turn about the unit vector `a`: `(a, 0)`.
fn half_turn(a: Vec3) -> Quat {
    Quat::from_xyzw(a.x, a.y, a.z, 0.0)
}

/// Deterministic, well spread unit quaternions (no RNG needed).
fn spread_quats(n: usize) -> Vec<Quat> {
    (0..n)
        .map(|i| {
            let t = i as f64 + 0.5;
            Quat::from_xyzw((0.9 * t).sin(), (1.7 * t).cos(), (2.3 * t).sin(), (0.4 * t).cos()).try_normalize().unwrap()
        })
        .collect()
}

// ---------------------------------------------------------------------------
// Conventions and the identity
// ---------------------------------------------------------------------------

#[test]
fn hamilton_basis_products() {
    let i = Quat::from_xyzw(1.0, 0.0, 0.0, 0.0);
    let j = Quat::from_xyzw(0.0, 1.0, 0.0, 0.0);
    let k = Quat::from_xyzw(0.0, 0.0, 1.0, 0.0);
    let minus_one = Quat::from_xyzw(0.0, 0.0, 0.0, -1.0);
    assert_eq!(i * j, k);
    assert_eq!(j * k, i);
    assert_eq!(k * i, j);
    assert_eq!(j * i, -k);
    assert_eq!(i * i, minus_one);
    assert_eq!(j * j, minus_one);
    assert_eq!(k * k, minus_one);
    assert_eq!(i * j * k, minus_one);
    // Storage order: scalar last, named constructors.
    assert_eq!(Quat::from_wxyz(4.0, 1.0, 2.0, 3.0), Quat::from_xyzw(1.0, 2.0, 3.0, 4.0));
    assert_eq!(Quat::from_xyzw(1.0, 2.0, 3.0, 4.0).to_array(), [1.0, 2.0, 3.0, 4.0]);
}

#[test]
fn rotation_is_active_and_right_handed() {
    // 90 degrees about +z turns +x to +y and +y to -x.
    let q = Quat::from_xyzw(0.0, 0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    assert!(vdiff(q.rotate(Vec3::X), Vec3::Y) < 1e-15);
    assert!(vdiff(q.rotate(Vec3::Y), -Vec3::X) < 1e-15);
    assert!(vdiff(q.rotate(Vec3::Z), Vec3::Z) < 1e-15);
    assert!(qdiff(Quat::from_axis_angle(Vec3::Z, FRAC_PI_2), q) < 1e-15);
    // Composition: first b (90 about z), then a (90 about x): +x -> +y -> +z.
    let a = Quat::from_axis_angle(Vec3::X, FRAC_PI_2);
    assert!(vdiff((a * q).rotate(Vec3::X), Vec3::Z) < 1e-15);
    assert!(vdiff((q * a).rotate(Vec3::X), Vec3::Y) < 1e-15);
}

#[test]
fn identity_is_neutral() {
    let id = Quat::IDENTITY;
    assert_eq!(Quat::default(), id);
    assert_eq!(id.to_array(), [0.0, 0.0, 0.0, 1.0]);
    for v in [Vec3::X, Vec3::new(-3.0, 0.25, 1e10), Vec3::new(0.0, 0.0, 0.0)] {
        assert_eq!(id.rotate(v), v);
    }
    for q in spread_quats(20) {
        assert_eq!(id * q, q);
        assert_eq!(q * id, q);
    }
    assert_eq!(id.angle(), 0.0);
    assert_eq!(id.angle_to(id), 0.0);
    assert_eq!(id.angle_to(-id), 0.0);
    assert_eq!(id.canonical(), id);
    assert_eq!((-id).canonical(), id);
    assert_eq!(id.try_normalize(), Ok(id));
    for a in [Vec3::X, Vec3::Y, Vec3::Z, unit(1.0, -2.0, 0.5)] {
        assert_eq!(id.swing_twist(a), (id, id));
        assert_eq!(id.twist_angle(a), 0.0);
        assert_eq!(Quat::shortest_arc(a, a), id);
        for m in [0.0, 0.5, PI] {
            let cone = ConeConstraint::new(a, m).unwrap();
            assert!(cone.is_valid(id));
            assert_eq!(cone.swing_angle(id), 0.0);
            assert_eq!(bits(cone.correct(id)), bits(id));
        }
    }
}

// ---------------------------------------------------------------------------
// Half turns
// ---------------------------------------------------------------------------

#[test]
fn half_turns_about_each_axis() {
    for (n, &e) in BASIS.iter().enumerate() {
        let q = half_turn(e);
        // Fixes its axis, negates the other two, exactly.
        for (m, &f) in BASIS.iter().enumerate() {
            let want = if m == n { f } else { -f };
            assert_eq!(q.rotate(f), want, "half turn about {e:?} applied to {f:?}");
        }
        assert_eq!(q.angle(), PI);
        assert_eq!(Quat::IDENTITY.angle_to(q), PI);
        assert_eq!(q.angle_to(-q), 0.0);
        assert_eq!(q * q, Quat::from_xyzw(0.0, 0.0, 0.0, -1.0));
        assert!(qdiff(Quat::from_axis_angle(e, PI), q) < 1e-16);
        // w == 0: the first non-zero component decides the sign.
        assert_eq!((-q).canonical(), q);
        assert_eq!(q.canonical(), q);
        // About its own axis: all twist.
        assert_eq!(q.swing_twist(e), (Quat::IDENTITY, q));
        assert_eq!(q.twist_angle(e), PI);
        assert_eq!((-q).twist_angle(e), PI);
        // About a perpendicular axis: a pure half swing; the twist is
        // undefined and documented to be the identity.
        for (m, &f) in BASIS.iter().enumerate() {
            if m != n {
                assert_eq!(q.swing_twist(f), (q, Quat::IDENTITY));
                assert_eq!(q.twist_angle(f), 0.0);
            }
        }
        // The opposite of a basis vector: a half turn that maps it exactly.
        let arc = Quat::shortest_arc(e, -e);
        assert_eq!(arc.w, 0.0);
        assert_eq!(arc.rotate(e), -e);
        assert_eq!(arc.vector().dot(e), 0.0);
    }
}

#[test]
fn shortest_arc_from_x_near_the_antipode_stays_exact() {
    // With from = +x the axis is exactly perpendicular, so even limbs a hair
    // away from -x are reached to rounding.
    for eps in [1e-3, 1e-8, 1e-12, 1e-15] {
        let to = unit(-1.0, eps, -0.5 * eps);
        let q = Quat::shortest_arc(Vec3::X, to);
        assert_eq!(q.x, 0.0);
        assert!(q.w >= 0.0);
        assert!(vdiff(q.rotate(Vec3::X), to) < 1e-15, "eps {eps}: {:?} vs {to:?}", q.rotate(Vec3::X));
        assert!((q.angle() - Vec3::X.angle_to(to)).abs() < 1e-15);
    }
}

// ---------------------------------------------------------------------------
// Cone boundaries and opposite limbs
// ---------------------------------------------------------------------------

#[test]
fn limbs_exactly_on_the_cone_boundary_are_valid_and_unchanged() {
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, unit(1.0, 2.0, 3.0), unit(-0.3, 0.1, -0.9)];
    let twists = [0.0, 0.9, -2.5, PI];
    for &a in &axes {
        let p = a.any_perpendicular();
        for m in [0.0, 1e-9, 0.3, FRAC_PI_2, 2.0, PI - 1e-9, PI] {
            let cone = ConeConstraint::new(a, m).unwrap();
            for &t in &twists {
                // Swing by exactly m about a perpendicular axis, then twist.
                let q = Quat::from_axis_angle(p, m) * Quat::from_axis_angle(a, t);
                assert!((cone.swing_angle(q) - m).abs() <= BOUNDARY_TOL, "axis {a:?}, max {m}: swing {}", cone.swing_angle(q));
                assert!(cone.is_valid(q), "boundary limb rejected: axis {a:?}, max {m}, twist {t}");
                assert_eq!(bits(cone.correct(q)), bits(q));
                assert!(cone.is_valid(-q));
                assert_eq!(bits(cone.correct(-q)), bits(-q));
            }
            // The same through a shortest arc onto the boundary direction.
            let limb = a.scale(m.cos()) + p.scale(m.sin());
            let q = Quat::shortest_arc(a, limb);
            assert!(cone.is_valid(q));
            assert_eq!(bits(cone.correct(q)), bits(q));
        }
    }
    // Just outside the tolerance: corrected onto the boundary.
    let cone = ConeConstraint::new(Vec3::X, 1.0).unwrap();
    let q = Quat::from_axis_angle(Vec3::Z, 1.0 + 1e-9);
    assert!(!cone.is_valid(q));
    let c = cone.correct(q);
    assert!((cone.swing_angle(c) - 1.0).abs() < 1e-12);
    assert!(qdiff(c, Quat::from_axis_angle(Vec3::Z, 1.0)) < 1e-12);
}

#[test]
fn limb_exactly_opposite_the_rest_axis_is_corrected_onto_the_boundary() {
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, unit(1.0, -2.0, 0.5)];
    for &a in &axes {
        let p = a.any_perpendicular();
        let p2 = a.cross(p);
        let opposite = [
            Quat::shortest_arc(a, -a),
            half_turn(p),
            half_turn(p2),
            half_turn(unit(p.x + p2.x, p.y + p2.y, p.z + p2.z)),
            Quat::shortest_arc(a, -a) * Quat::from_axis_angle(a, 0.7),
            Quat::from_axis_angle(a, -2.0) * half_turn(p2),
        ];
        for q in opposite {
            assert!(vdiff(q.rotate(a), -a) < 1e-15, "not opposite: {q:?} about {a:?}");
            for m in [0.0, 0.5, FRAC_PI_2, 3.0] {
                let cone = ConeConstraint::new(a, m).unwrap();
                assert!(!cone.is_valid(q));
                assert!((cone.swing_angle(q) - PI).abs() < 1e-7);
                let c = cone.correct(q);
                assert!(c.is_finite());
                assert!((c.norm() - 1.0).abs() < 1e-15);
                assert!(cone.is_valid(c), "axis {a:?}, max {m}: swing {}", cone.swing_angle(c));
                assert!((cone.swing_angle(c) - m).abs() < 1e-12);
                // Twist about the rest axis is kept.
                assert!(wrap_angle(c.twist_angle(a) - q.twist_angle(a)).abs() < 1e-12);
                // Hemisphere: dot = cos((pi - m) / 2), which is 0 for m = 0
                // (the docs' "dot > 0" cannot hold there: q and -q are
                // equally far from the answer).
                let want = (0.5 * (PI - m)).cos();
                assert!((c.dot(q) - want).abs() < 1e-12, "dot {} vs {want}", c.dot(q));
                if m > 0.0 {
                    assert!(c.dot(q) > 0.0);
                }
                // Same rotation for -q (the half turn's axis is taken with
                // its canonical sign, so -q is not swung the other way).
                assert_eq!(cone.correct(-q), -c, "axis {a:?}, max {m}, q {q:?}");
                assert!(cone.correct(-q).angle_to(c) < 1e-15);
            }
        }
    }
}

#[test]
fn q_and_minus_q_are_treated_alike_by_the_cone() {
    let cones = [
        ConeConstraint::new(Vec3::X, FRAC_PI_2).unwrap(),
        ConeConstraint::new(Vec3::new(0.0, 3.0, -4.0), 0.4).unwrap(),
        ConeConstraint::new(Vec3::Z, 0.0).unwrap(),
    ];
    let mut n_valid = 0;
    let mut n_invalid = 0;
    for cone in cones {
        for q in spread_quats(200) {
            assert_eq!(cone.is_valid(q), cone.is_valid(-q));
            assert_eq!(cone.swing_angle(q).to_bits(), cone.swing_angle(-q).to_bits());
            let (c, d) = (cone.correct(q), cone.correct(-q));
            assert_eq!(d, -c);
            assert!(c.angle_to(d) < 1e-15);
            if cone.is_valid(q) {
                n_valid += 1;
                assert_eq!(bits(d), bits(-q));
            } else {
                n_invalid += 1;
            }
        }
    }
    // The set exercises both branches.
    assert!(n_valid > 50 && n_invalid > 50, "{n_valid} valid, {n_invalid} invalid");
}

// ---------------------------------------------------------------------------
// Extreme magnitudes
// ---------------------------------------------------------------------------

#[test]
fn denormal_and_huge_components_normalise() {
    let cases: [(Quat, Quat); 6] = [
        (Quat::from_xyzw(5e-324, 0.0, 0.0, 0.0), Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)),
        (Quat::from_xyzw(0.0, 0.0, 0.0, -5e-324), Quat::from_xyzw(0.0, 0.0, 0.0, -1.0)),
        (Quat::from_xyzw(1e-310, -1e-310, 1e-310, 1e-310), Quat::from_xyzw(0.5, -0.5, 0.5, 0.5)),
        (Quat::from_xyzw(f64::MAX, f64::MAX, -f64::MAX, f64::MAX), Quat::from_xyzw(0.5, 0.5, -0.5, 0.5)),
        (Quat::from_xyzw(1e308, 0.0, 0.0, 1e308), Quat::from_xyzw(FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2)),
        // 1e-300 / 1e300 underflows: the direction is +x.
        (Quat::from_xyzw(1e300, 1e-300, 0.0, 0.0), Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)),
    ];
    for (q, want) in cases {
        // The naive normalisation fails on every one of these.
        let naive = q.scale(1.0 / q.norm());
        assert!(!naive.is_finite() || qdiff(naive, want) > 1e-3, "naive works for {q:?}");
        let got = q.try_normalize().unwrap();
        assert!(qdiff(got, want) < 1e-15, "{q:?}: {got:?} vs {want:?}");
        assert!((got.norm() - 1.0).abs() < 1e-15);
    }
    // Mixed subnormal scales keep their ratios.
    let q = Quat::from_xyzw(3e-320, 4e-320, 0.0, 0.0).try_normalize().unwrap();
    assert!(qdiff(q, Quat::from_xyzw(0.6, 0.8, 0.0, 0.0)) < 1e-3);
    assert!((q.norm() - 1.0).abs() < 1e-15);

    // Vectors and cone axes too.
    assert_eq!(Vec3::new(0.0, 5e-324, 0.0).try_normalize(), Ok(Vec3::Y));
    let v = Vec3::new(f64::MAX, -f64::MAX, 0.0).try_normalize().unwrap();
    assert!(vdiff(v, Vec3::new(FRAC_1_SQRT_2, -FRAC_1_SQRT_2, 0.0)) < 1e-15);
    assert_eq!(ConeConstraint::new(Vec3::new(0.0, 0.0, -1e-320), 1.0).unwrap().axis(), -Vec3::Z);
    let cone = ConeConstraint::new(Vec3::new(1e308, 1e308, 0.0), 1.0).unwrap();
    assert!(vdiff(cone.axis(), Vec3::new(FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0)) < 1e-15);

    // normalize_all and check_all work on the same rows.
    let mut rows = vec![Quat::from_xyzw(1e-310, 0.0, 0.0, 0.0), Quat::from_xyzw(0.0, f64::MAX, 0.0, f64::MAX)];
    assert_eq!(check_all(&rows), Ok(()));
    normalize_all(&mut rows).unwrap();
    assert_eq!(rows[0], Quat::from_xyzw(1.0, 0.0, 0.0, 0.0));
    assert!(qdiff(rows[1], Quat::from_xyzw(0.0, FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2)) < 1e-15);
}

#[test]
fn zero_and_non_finite_components_are_errors() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for slot in 0..4 {
            let mut a = [0.0, 0.0, 0.0, 1.0];
            a[slot] = bad;
            let q = Quat::from_xyzw(a[0], a[1], a[2], a[3]);
            assert_eq!(q.try_normalize(), Err(Error::NonFinite { what: "quaternion", index: 0 }));
            if slot < 3 {
                assert_eq!(q.vector().try_normalize(), Err(Error::NonFinite { what: "vector", index: 0 }));
            }
        }
    }
    assert_eq!(Quat::from_xyzw(-0.0, 0.0, -0.0, 0.0).try_normalize(), Err(Error::ZeroNorm { what: "quaternion", index: 0 }));
    assert_eq!(Vec3::new(-0.0, 0.0, 0.0).try_normalize(), Err(Error::ZeroNorm { what: "vector", index: 0 }));
}

#[test]
fn tiny_rotations_and_near_degenerate_splits_stay_finite() {
    // A subnormal vector part: a rotation by ~1e-323 radians.
    let q = Quat::from_xyzw(5e-324, 0.0, 0.0, 1.0);
    // (|v|^2 underflows, so the angle reads as 0: harmless, never NaN.)
    assert!(q.angle() >= 0.0 && q.angle() < 1e-300);
    assert!(vdiff(q.rotate(Vec3::Y), Vec3::Y) < 1e-300);
    let (s, t) = q.swing_twist(Vec3::X);
    assert_eq!((s, t), (Quat::IDENTITY, q));
    assert!(ConeConstraint::new(Vec3::Y, 0.0).unwrap().is_valid(q));

    // A half swing with a tiny w, on either side of the degenerate cut-off
    // (f64::MIN_POSITIVE): both give a valid split.
    for w in [1e-300, f64::MIN_POSITIVE, 1e-310, 0.0, -1e-310, -1e-300] {
        let q = Quat::from_xyzw(0.0, 0.6, 0.8, w);
        let (s, t) = q.swing_twist(Vec3::X);
        assert!(s.is_finite() && t.is_finite(), "w = {w}");
        assert!(qdiff(s * t, q) < 1e-15, "w = {w}");
        assert!(s.w >= 0.0);
        assert_eq!(t.vector().cross(Vec3::X), Vec3::new(0.0, 0.0, 0.0));
        let cone = ConeConstraint::new(Vec3::X, 0.25).unwrap();
        let c = cone.correct(q);
        assert!(c.is_finite() && cone.is_valid(c));
        assert!((cone.swing_angle(c) - 0.25).abs() < 1e-12);
    }
}

// ---------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------

#[test]
fn wrap_angle_edges() {
    assert_eq!(wrap_angle(0.0), 0.0);
    assert_eq!(wrap_angle(PI), PI);
    assert_eq!(wrap_angle(-PI), PI);
    assert_eq!(wrap_angle(-0.5), -0.5);
    assert_eq!(wrap_angle(2.0 * PI), 0.0);
    assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-15);
    assert!((wrap_angle(-3.0 * PI) - PI).abs() < 1e-15 || (wrap_angle(-3.0 * PI) + PI).abs() < 1e-15);
    assert!((wrap_angle(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-15);
    for k in -50..50 {
        let a = k as f64 * 0.37;
        let r = wrap_angle(a);
        assert!(r > -PI && r <= PI, "{a} -> {r}");
        assert!((((a - r) / (2.0 * PI)).round() * 2.0 * PI - (a - r)).abs() < 1e-12);
    }
}

#[test]
fn flat_buffers_are_viewed_scalar_last() {
    let flat = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
    let qs = quats_from_flat(&flat).unwrap();
    assert_eq!(qs, &[Quat::from_xyzw(0.0, 1.0, 2.0, 3.0), Quat::from_xyzw(4.0, 5.0, 6.0, 7.0)]);
    assert!(quats_from_flat(&flat[..7]).is_none());
    assert_eq!(quats_from_flat(&[]).unwrap().len(), 0);
    let vs = vec3s_from_flat(&flat[..6]).unwrap();
    assert_eq!(vs, &[Vec3::new(0.0, 1.0, 2.0), Vec3::new(3.0, 4.0, 5.0)]);
    assert!(vec3s_from_flat(&flat[..5]).is_none());
}

#[test]
fn batch_kernels_match_the_scalar_ones_above_the_chunk_size() {
    // 5000 rows: more than the parallel chunk (2048), so rayon splits them.
    let a = spread_quats(5000);
    let b: Vec<Quat> = spread_quats(5003)[3..].to_vec();
    let v: Vec<Vec3> = a.iter().map(|q| q.rotate(unit(0.2, -0.7, 0.4))).collect();
    let axis = unit(0.0, 1.0, 1.0);
    let n = a.len();
    assert_eq!(batch::multiply(&a, &b), (0..n).map(|i| a[i] * b[i]).collect::<Vec<_>>());
    assert_eq!(batch::rotate(&a, &v), (0..n).map(|i| a[i].rotate(v[i])).collect::<Vec<_>>());
    assert_eq!(batch::limbs(&a, axis), a.iter().map(|q| q.rotate(axis)).collect::<Vec<_>>());
    assert_eq!(batch::from_limbs(&v, axis), v.iter().map(|&x| Quat::shortest_arc(axis, x)).collect::<Vec<_>>());
    assert_eq!(batch::angle_between(&a, &b), (0..n).map(|i| a[i].angle_to(b[i])).collect::<Vec<_>>());
    let (s, t) = batch::swing_twist(&a, axis);
    let (s2, t2): (Vec<Quat>, Vec<Quat>) = a.iter().map(|q| q.swing_twist(axis)).unzip();
    assert_eq!((s, t), (s2, t2));
}

#[test]
#[should_panic(expected = "equal lengths")]
fn batch_zip_map_rejects_unequal_lengths() {
    batch::multiply(&[Quat::IDENTITY; 2], &[Quat::IDENTITY; 3]);
}

// ---------------------------------------------------------------------------
// Degenerate maps and data
// ---------------------------------------------------------------------------

#[test]
fn lattice_of_one_node() {
    for lattice in [Lattice::grid(1, 1), Lattice::cube(1, 1, 1)] {
        assert_eq!(lattice.len(), 1);
        assert_eq!(lattice.coords(0), (0, 0, 0));
        assert_eq!(lattice.chebyshev(0, 0), 0);
        let params = SomParams { lattice, max_epochs: 50, ..SomParams::default() };
        let data = spread_quats(40);
        let (som, summary) = train(&params, &data, 5, &mut |_| true).unwrap();
        assert_eq!(som.len(), 1);
        // The only node always wins, so nothing changes after epoch 0.
        assert_eq!(summary.winners, vec![0; data.len()]);
        assert!(summary.converged);
        assert_eq!(summary.n_epochs, 2);
        assert_eq!(summary.changed_last, 0);
        let p = som.prototype(0);
        assert!(p.is_finite() && p.norm() <= 1.0 + 1e-12);
        for mode in [SignMode::Strict, SignMode::Nearest] {
            assert!(som.winners(&data, mode).iter().all(|w| w.index == 0));
            assert_eq!(som.best_two(data[3], mode), (0, 0));
            assert_eq!(som.topographic_error(&data, mode), Ok(0.0));
            let qe = som.quantization_error(&data, mode).unwrap();
            assert!(qe.is_finite() && (0.0..=2.0).contains(&qe));
        }
    }
}

#[test]
fn data_of_one_quaternion() {
    let q = Quat::from_axis_angle(unit(1.0, 1.0, 0.0), 0.8);
    for lattice in [Lattice::grid(4, 5), Lattice::cube(3, 3, 2), Lattice::grid(1, 1)] {
        let params = SomParams { lattice, max_epochs: 100, ..SomParams::default() };
        let (som, summary) = train(&params, &[q], 11, &mut |_| true).unwrap();
        assert!(summary.converged, "{lattice:?}: {summary:?}");
        // Every node is on q after epoch 0 (lr = 1), but convergence
        // counts only from the final neighbourhood (radius 0 at epoch 30;
        // at once for one node).
        let first = if lattice.len() == 1 { 2 } else { 31 };
        assert_eq!(summary.n_epochs, first, "{lattice:?}");
        assert_eq!(summary.winners.len(), 1);
        let w = som.winner(q, SignMode::Strict);
        assert!(w.dist2 < 1e-24, "{lattice:?}: dist2 {}", w.dist2);
        assert!(qdiff(som.prototype(w.index as usize), q) < 1e-12);
        assert!(som.quantization_error(&[q], SignMode::Strict).unwrap() < 1e-12);
        // The antipode is the same rotation: Nearest finds it, Strict does not.
        let n = som.winner(-q, SignMode::Nearest);
        assert!(n.flipped && n.dist2 < 1e-24);
        assert!(som.winner(-q, SignMode::Strict).dist2 > 3.9);
        let te = som.topographic_error(&[q], SignMode::Nearest).unwrap();
        assert!(te == 0.0 || te == 1.0);
    }
}

#[test]
fn nearest_mode_breaks_sign_ties_towards_q_as_given() {
    // q is orthogonal (in 4-D) to the single prototype: |q - w| == |q + w|.
    let som = Som::from_prototypes(Lattice::grid(1, 1), &[Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)]).unwrap();
    let w = som.winner(Quat::IDENTITY, SignMode::Nearest);
    assert_eq!((w.index, w.dist2, w.flipped), (0, 2.0, false));
}

// ---------------------------------------------------------------------------
// Every error variant, with a message that names the problem
// ---------------------------------------------------------------------------

fn message(e: &Error) -> String {
    e.to_string()
}

#[test]
fn single_paper_correction_is_the_batch_one_and_names_a_zero_prototype() {
    // A map with a zero-norm node: the correction of a query it wins is an
    // error naming the node, one at a time as in a batch; other queries
    // get their winner's unit weights, the same bits as the batch.
    let p = [Quat::from_xyzw(0.0, 0.0, 0.0, 0.0), Quat::IDENTITY, Quat::from_xyzw(2.0, 0.0, 0.0, 0.0)];
    let som = Som::from_prototypes(Lattice::grid(1, 3), &p).unwrap();
    let far = Quat::from_xyzw(0.0, 0.0, 1.0, 0.0);
    assert!(som.correct(far, SignMode::Nearest).is_err() && som.correct_all(&[far], SignMode::Nearest).is_err());
    for q in spread_quats(200) {
        match (som.correct(q, SignMode::Nearest), som.correct_all(&[q], SignMode::Nearest)) {
            (Ok(a), Ok(b)) => assert_eq!(bits(a), bits(b[0])),
            (Err(a), Err(b)) => assert_eq!(a, b),
            (a, b) => panic!("{q:?}: {a:?} against {b:?}"),
        }
    }
}

#[test]
fn error_zero_norm() {
    let params = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    let data = [Quat::IDENTITY, Quat::IDENTITY, Quat::from_xyzw(0.0, 0.0, 0.0, 0.0)];
    let e = train(&params, &data, 0, &mut |_| true).unwrap_err();
    assert_eq!(e, Error::ZeroNorm { what: "quaternion", index: 2 });
    let m = message(&e);
    assert!(m.contains("quaternion 2 has zero norm"), "{m}");
    assert!(m.contains("non-zero"), "{m}");
}

#[test]
fn error_non_finite() {
    let protos = [Quat::IDENTITY, Quat::from_xyzw(0.0, f64::NAN, 0.0, 1.0)];
    let e = Som::from_prototypes(Lattice::grid(1, 2), &protos).unwrap_err();
    assert_eq!(e, Error::NonFinite { what: "prototype", index: 1 });
    let m = message(&e);
    assert!(m.contains("prototype 1 has a non-finite component"), "{m}");
    assert!(m.contains("NaN or infinity"), "{m}");

    let mut rows = vec![Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY, Quat::from_xyzw(f64::INFINITY, 0.0, 0.0, 1.0)];
    let before = rows.clone();
    let e = normalize_all(&mut rows).unwrap_err();
    assert_eq!(e, Error::NonFinite { what: "quaternion", index: 3 });
    assert!(message(&e).contains("quaternion 3"));
    assert_eq!(rows, before);
}

#[test]
fn error_empty() {
    let params = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    let e = train(&params, &[], 0, &mut |_| true).unwrap_err();
    assert_eq!(e, Error::Empty { what: "training quaternions" });
    assert_eq!(message(&e), "training quaternions is empty; expected at least one row");

    let som = Som::from_prototypes(Lattice::grid(1, 1), &[Quat::IDENTITY]).unwrap();
    for e in [som.quantization_error(&[], SignMode::Nearest).unwrap_err(), som.topographic_error(&[], SignMode::Strict).unwrap_err()] {
        assert_eq!(e, Error::Empty { what: "quaternions" });
        assert!(message(&e).contains("quaternions is empty"));
    }
}

#[test]
fn error_length_mismatch() {
    let e = Som::from_prototypes(Lattice::grid(2, 2), &[Quat::IDENTITY; 3]).unwrap_err();
    assert_eq!(e, Error::LengthMismatch { what: "prototypes against lattice nodes", left: 3, right: 4 });
    let m = message(&e);
    assert!(m.contains("prototypes against lattice nodes"), "{m}");
    assert!(m.contains("expected equal lengths, got 3 and 4"), "{m}");
}

#[test]
fn error_invalid_parameter() {
    let e = ConeConstraint::new(Vec3::X, 4.0).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "max_angle", .. }), "{e:?}");
    let m = message(&e);
    assert!(m.contains("`max_angle`") && m.contains("[0, pi]") && m.contains("got 4"), "{m}");

    let e = ConeConstraint::new(Vec3::new(0.0, 0.0, 0.0), 1.0).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "axis", .. }), "{e:?}");
    assert!(message(&e).contains("`axis`") && message(&e).contains("non-zero"));
    let e = ConeConstraint::new(Vec3::new(f64::NAN, 1.0, 0.0), 1.0).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "axis", .. }), "{e:?}");
    assert!(ConeConstraint::new(Vec3::X, -1e-300).is_err());
    assert!(ConeConstraint::new(Vec3::X, f64::INFINITY).is_err());
    assert!(ConeConstraint::new(Vec3::X, 0.0).is_ok());
    assert!(ConeConstraint::new(Vec3::X, PI).is_ok());

    // A lattice too large for u32 node indices.
    let params = SomParams { lattice: Lattice::cube(1 << 11, 1 << 11, 1 << 11), ..SomParams::default() };
    let e = train(&params, &[Quat::IDENTITY], 0, &mut |_| true).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "rows * cols * layers", .. }), "{e:?}");
    assert!(message(&e).contains("2048 x 2048 x 2048"), "{}", message(&e));

    let params = SomParams { lattice: Lattice::grid(3, 0), ..SomParams::default() };
    let e = train(&params, &[Quat::IDENTITY], 0, &mut |_| true).unwrap_err();
    assert_eq!(message(&e), "invalid parameter `cols`: expected an integer >= 1, got 0");

    let mut params = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    params.schedule.lr_min = 0.5;
    params.schedule.lr_initial = 0.25;
    let e = train(&params, &[Quat::IDENTITY], 0, &mut |_| true).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "lr_min", .. }), "{e:?}");
    assert!(message(&e).contains("at most lr_initial (0.25)"), "{}", message(&e));
}

#[test]
fn error_cancelled() {
    let params = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    let mut calls = 0;
    let e = train(&params, &spread_quats(10), 0, &mut |r| {
        calls += 1;
        r.epoch < 1
    })
    .unwrap_err();
    assert_eq!(e, Error::Cancelled);
    assert_eq!(calls, 2, "training should stop at the first `false`");
    assert!(message(&e).contains("cancelled"));
}

/// Found by tests/fuzz.rs: a swing within rounding of a half turn, with a
/// subnormal projection on the axis, gave a non-unit twist (precision lost
/// to subnormal squares) and, with the axis quantised, a twist off the
/// axis; both broke `swing * twist == q`.
#[test]
fn swing_twist_near_a_half_turn_with_subnormal_parts() {
    let cases = [
        (Quat::from_xyzw(0.0, -0.015709250059348413, -5.526781450484904e155, -0.0), Vec3::new(0.0, -1.0, 0.0)),
        (
            Quat::from_xyzw(0.0, 2.839525588639045e171, -0.0, 2.2250738585072014e-308),
            Vec3::new(0.5550003218668175, 5e-324, -0.7861428941687265),
        ),
        (Quat::from_xyzw(0.0, -1.1613669823518846e156, 0.0, -0.5546621194176956), Vec3::new(-1.0, 0.0, 0.0)),
    ];
    for (q, axis) in cases {
        let q = q.try_normalize().unwrap();
        let axis = axis.try_normalize().unwrap();
        let (s, t) = q.swing_twist(axis);
        assert!((t.norm() - 1.0).abs() < 1e-15 && (s.norm() - 1.0).abs() < 1e-12, "{s:?} {t:?}");
        assert!(((s * t).dot(q).abs() - 1.0).abs() < 1e-15);
        // The twist turns about the axis only.
        assert!(vdiff(t.vector().cross(axis), Vec3::default()) < 1e-15);
        let cone = ConeConstraint::new(axis, 0.7591414368590141).unwrap();
        let c = cone.correct(q);
        assert!(cone.is_valid(c) && (c.norm() - 1.0).abs() < 1e-15, "{c:?}");
    }
}
