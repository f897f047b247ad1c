//! Fuzzing of the core's public functions with proptest: arbitrary f64 bit
//! patterns (NaN, infinities, subnormals, huge and tiny values, signed
//! zeros) go into every constructor and query. Nothing may panic; errors
//! must be the documented ones; valid answers must be finite and, for the
//! winner search, equal to a brute-force scan; learned corrections must be
//! valid, leave valid input alone and stay in the query's hemisphere (at
//! every SIMD level this CPU has).
//!
//! Each target runs a fixed number of cases: its own base count (a second
//! or two on a 2-core machine) times `JOINTSOM_FUZZ_SCALE` (default 1; CI
//! runs more, long runs during development far more), in batches of 256, each
//! batch seeded from `JOINTSOM_FUZZ_SEED` (default 0) and its number: the
//! same cases on every machine, however fast.

use jointsom_core::constraint::ConeConstraint;
use jointsom_core::learned::{LearnedConstraint, LearnedParams};
use jointsom_core::quat::{normalize_all, quats_from_flat, Quat, Vec3};
use jointsom_core::simd::Level;
use jointsom_core::som::{train, Lattice, SignMode, Som, SomParams};
use jointsom_core::Error;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::time::Instant;

/// Batches of 256 for a target of `base_cases` cases at the scale asked for.
fn batches(base_cases: u64) -> u64 {
    let scale: f64 = std::env::var("JOINTSOM_FUZZ_SCALE").ok().and_then(|v| v.parse().ok()).unwrap_or(1.0);
    ((base_cases as f64 * scale) / 256.0).ceil().max(1.0) as u64
}

/// Runs `test` on values of `strategy`, `base_cases` of them (times the
/// scale, in whole batches of 256); panics with the minimal failing input
/// on a failure.
fn fuzz<S: Strategy>(name: &str, base_cases: u64, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>)
where
    S::Value: std::fmt::Debug,
{
    let base: u64 = std::env::var("JOINTSOM_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let start = Instant::now();
    let (mut batches, mut cases) = (0u64, 0u64);
    let total = self::batches(base_cases);
    while batches < total {
        let mut seed = [0u8; 32];
        seed[..8].copy_from_slice(&base.to_le_bytes());
        seed[8..16].copy_from_slice(&batches.to_le_bytes());
        seed[16..].copy_from_slice(&name.as_bytes().iter().chain([0u8; 16].iter()).take(16).copied().collect::<Vec<u8>>());
        let config = Config { cases: 256, failure_persistence: None, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed));
        if let Err(e) = runner.run(&strategy, &test) {
            panic!("{name}: batch {batches} (JOINTSOM_FUZZ_SEED={base}): {e}");
        }
        batches += 1;
        cases += 256;
    }
    eprintln!("fuzz {name}: {cases} cases in {:.1} s, no failure", start.elapsed().as_secs_f64());
}

/// Any f64, with the awkward ones over-represented.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0..1.0f64,
        2 => any::<u64>().prop_map(f64::from_bits),
        1 => prop_oneof![
            Just(0.0), Just(-0.0), Just(1.0), Just(-1.0), Just(f64::NAN), Just(f64::INFINITY),
            Just(f64::NEG_INFINITY), Just(f64::MIN_POSITIVE), Just(5e-324), Just(f64::MAX), Just(1e300),
            Just(1e-300), Just(1e154), Just(-1e154)
        ],
    ]
}

fn any_quat() -> impl Strategy<Value = Quat> {
    (any_f64(), any_f64(), any_f64(), any_f64()).prop_map(|(x, y, z, w)| Quat::from_xyzw(x, y, z, w))
}

fn unit_or_none(q: Quat) -> Option<Quat> {
    q.try_normalize().ok()
}

fn finite(q: Quat) -> bool {
    q.is_finite()
}

#[test]
fn fuzz_quaternion_math() {
    fuzz("quat", 200_000, (any_quat(), any_quat(), (any_f64(), any_f64(), any_f64())), |(a, b, (vx, vy, vz))| {
        match a.try_normalize() {
            Ok(u) => {
                prop_assert!(finite(u));
                prop_assert!((u.dot(u).sqrt() - 1.0).abs() < 1e-12, "{u:?}");
            }
            Err(e) => prop_assert!(matches!(e, Error::ZeroNorm { .. } | Error::NonFinite { .. }), "{e:?}"),
        }
        if let (Some(a), Some(b)) = (unit_or_none(a), unit_or_none(b)) {
            prop_assert!((a * b).is_finite());
            let ang = a.angle_to(b);
            prop_assert!((0.0..=std::f64::consts::PI + 1e-12).contains(&ang), "{ang}");
            if let Ok(axis) = Vec3::new(vx, vy, vz).try_normalize() {
                let (s, t) = a.swing_twist(axis);
                prop_assert!(s.is_finite() && t.is_finite());
                let back = s * t;
                let d = (back.dot(a).abs() - 1.0).abs();
                prop_assert!(d < 1e-9, "swing*twist != q: {d}");
                prop_assert!(a.twist_angle(axis).is_finite());
                let r = a.rotate(axis);
                prop_assert!((r.norm() - 1.0).abs() < 1e-9);
                let arc = Quat::shortest_arc(axis, r);
                prop_assert!(arc.is_finite());
            }
        }
        Ok(())
    });
}

#[test]
fn fuzz_flat_arrays_and_normalize_all() {
    fuzz("flat", 120_000, proptest::collection::vec(any_f64(), 0..41), |v| {
        match quats_from_flat(&v) {
            Some(q) => {
                prop_assert_eq!(v.len() % 4, 0);
                let mut q = q.to_vec();
                match normalize_all(&mut q) {
                    Ok(()) => prop_assert!(q.iter().all(|x| x.is_finite())),
                    Err(e) => prop_assert!(matches!(e, Error::ZeroNorm { .. } | Error::NonFinite { .. }), "{e:?}"),
                }
            }
            None => prop_assert!(v.len() % 4 != 0),
        }
        Ok(())
    });
}

fn brute_force(protos: &[Quat], q: Quat) -> (usize, f64) {
    let mut best = (0usize, f64::INFINITY);
    for (i, p) in protos.iter().enumerate() {
        let (dx, dy, dz, dw) = (p.x - q.x, p.y - q.y, p.z - q.z, p.w - q.w);
        let d = dx * dx + dy * dy + dz * dz + dw * dw;
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

#[test]
fn fuzz_som_construction_and_winners() {
    let strategy = (1usize..6, 1usize..6, proptest::collection::vec(any_quat(), 36), proptest::collection::vec(any_quat(), 8));
    fuzz("som", 15_000, strategy, |(rows, cols, protos, queries)| {
        let n = rows * cols;
        let protos = &protos[..n];
        match Som::from_prototypes(Lattice::grid(rows, cols), protos) {
            Ok(som) => {
                prop_assert!(protos.iter().all(|p| p.is_finite()));
                for &q in &queries {
                    let w = som.winner(q, SignMode::Strict);
                    prop_assert!((w.index as usize) < n);
                    if q.is_finite() {
                        let (i, d) = brute_force(protos, q);
                        if d.is_finite() {
                            prop_assert_eq!((w.index as usize, w.dist2.to_bits()), (i, d.to_bits()));
                        }
                    }
                    let v = som.winner(q, SignMode::Nearest);
                    prop_assert!((v.index as usize) < n);
                }
            }
            Err(e) => prop_assert!(matches!(e, Error::NonFinite { .. }), "{e:?}"),
        }
        Ok(())
    });
}

#[test]
fn fuzz_cone_constraint() {
    fuzz("cone", 250_000, ((any_f64(), any_f64(), any_f64()), any_f64(), any_quat()), |((x, y, z), angle, q)| {
        match ConeConstraint::new(Vec3::new(x, y, z), angle) {
            Ok(c) => {
                if let Some(u) = unit_or_none(q) {
                    let out = c.correct(u);
                    prop_assert!(out.is_finite(), "{out:?}");
                    prop_assert!(c.is_valid(out), "corrected {out:?} is not valid");
                }
            }
            Err(e) => prop_assert!(matches!(e, Error::InvalidParameter { .. } | Error::ZeroNorm { .. } | Error::NonFinite { .. }), "{e:?}"),
        }
        Ok(())
    });
}

fn bits(q: Quat) -> [u64; 4] {
    q.to_array().map(f64::to_bits)
}

#[test]
fn fuzz_learned_constraint() {
    // A small trained map once; samples and parameters vary per case, and
    // every case runs at each vector level this CPU has.
    let data: Vec<Quat> = jointsom_core::synthetic::spiral_cap(200, 1.2);
    let params = SomParams { lattice: Lattice::grid(5, 5), max_epochs: 60, ..SomParams::default() };
    let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
    let strategy = (1usize..40, 0usize..6, any_f64(), proptest::collection::vec(any_quat(), 6));
    fuzz("learned", 1_000, strategy, |(k, reach, margin, queries)| {
        let p = LearnedParams { k, margin, reach, max_iter: 8 };
        match LearnedConstraint::new(som.clone(), data.clone(), &summary.winners, p) {
            Ok(best) => {
                for c in Level::available().into_iter().map(|l| best.clone().with_simd_level(l)) {
                    let level = c.simd_level().name();
                    for q in queries.iter().filter_map(|&q| unit_or_none(q)) {
                        let v = c.is_valid(q);
                        let out = c.correct(q);
                        prop_assert!(out.is_finite());
                        prop_assert!(!v || bits(out) == bits(q), "{level}: valid input changed");
                        prop_assert!(c.is_valid(out), "{level}: correct({q:?}) = {out:?} is not valid");
                        prop_assert!(out.dot(q) >= 0.0, "{level}: correct({q:?}) = {out:?} is not in the hemisphere of the query");
                        prop_assert_eq!(bits(c.correct(out)), bits(out), "{}: a valid answer moved again", level);
                        prop_assert_eq!(bits(out), bits(best.correct(q)), "{}: differs from level {}", level, best.simd_level().name());
                        prop_assert!(!c.signed_distance(q).is_nan());
                    }
                }
            }
            Err(e) => prop_assert!(matches!(e, Error::InvalidParameter { .. }), "{e:?}"),
        }
        Ok(())
    });
}
