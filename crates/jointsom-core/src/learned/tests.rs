//! Unit tests of the learned constraint's internals (the public behaviour
//! is also tested in `tests/` and from Python).

use super::build::sign_free_dist2;
use super::correct::OVERSHOOT;
use super::knn::{FarPick, Nearest};
use super::lists::{list_len, LIST_LEN, LIST_SAMPLES};
#[cfg(target_arch = "x86_64")]
use super::logmap::atan2_pos_avx2;
use super::proofs::{Hint, Threshold};
use super::*;
use crate::constraint::ConeConstraint;
use crate::quat::Vec3;
use crate::som::{train, Lattice, SignMode, SomParams};

/// `c` at every vector level this CPU has, lowest (portable) first.
fn at_every_level(c: &LearnedConstraint) -> Vec<LearnedConstraint> {
    Level::available()
        .into_iter()
        .map(|l| {
            let mut v = c.clone();
            v.simd = l;
            v
        })
        .collect()
}

fn cone_data(n: usize, max: f64) -> Vec<Quat> {
    crate::synthetic::spiral_cap(n, max)
}

#[test]
fn atan2_pos_matches_libm() {
    // Every argument range (the three reductions and their borders),
    // tiny and huge ratios, the axes; within 2 ulps of libm's atan2.
    let mut worst = 0.0f64;
    let mut seed = 5u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut pairs: Vec<(f64, f64)> = (0..200_000)
        .map(|i| {
            let t = (next() * 4.0 - 2.0) * [1.0, 3.0, 8.0, 16.0][i % 4];
            (10f64.powf(t), 1.0)
        })
        .collect();
    for r in [0.66f64, 2.414_213_562_373_095, 1.0, 1e-300, 1e300] {
        for d in -3i64..=3 {
            pairs.push((f64::from_bits(r.to_bits().wrapping_add(d as u64)), 1.0));
        }
    }
    pairs.extend([(0.0, 1.0), (1.0, 0.0), (3.0, 0.0), (0.0, 2.0), (1e-320, 1.0), (1.0, 1e-320)]);
    for &(y, x) in &pairs {
        let (got, want) = (atan2_pos(y, x), y.atan2(x));
        let ulps = (got - want).abs() / (want.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
        worst = worst.max(ulps);
        assert!(ulps <= 2.0, "atan2_pos({y:e}, {x:e}) = {got:e}, libm {want:e}");
    }
    // (Measured: 1.0 ulp at worst.)
    assert!(worst > 0.0);
    // The AVX2 version, lane by lane, bit for bit (the pairs also with
    // x != 1, four lanes of different pairs at once).
    #[cfg(target_arch = "x86_64")]
    if Level::Avx2.supported() {
        use std::arch::x86_64::*;
        let scaled: Vec<(f64, f64)> = pairs.iter().map(|&(y, x)| (y * 0.37, x * 0.37 + 0.25)).collect();
        for chunk in pairs.chunks(4).chain(scaled.chunks(4)) {
            let mut ys = [1.0f64; 4];
            let mut xs = [1.0f64; 4];
            for (l, &(y, x)) in chunk.iter().enumerate() {
                (ys[l], xs[l]) = (y, x);
            }
            let mut got = [0.0f64; 4];
            // SAFETY: AVX2 was detected just above.
            unsafe { _mm256_storeu_pd(got.as_mut_ptr(), atan2_pos_avx2(_mm256_loadu_pd(ys.as_ptr()), _mm256_loadu_pd(xs.as_ptr()))) };
            for l in 0..4 {
                assert_eq!(got[l].to_bits(), atan2_pos(ys[l], xs[l]).to_bits(), "lane {l}: atan2_pos_avx2({:e}, {:e})", ys[l], xs[l]);
            }
        }
    }
}

#[test]
fn batched_tangents_are_the_tangent_bit_for_bit() {
    // The vector (gathered) and the portable batch, for 1 to 40
    // neighbours (tails of the 8-lane blocks), tangents and norms.
    let data = cone_data(1500, 1.0);
    let mut seen = 0;
    for k in [16, 3, 40] {
        let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(12, 12));
        let variants = at_every_level(&c);
        for q in random_quats(300, 17).into_iter().chain(data.iter().step_by(37).copied()) {
            let near = c.nearest(q, None);
            let want: Vec<Vec3> = c.local(&near).map(|j| tangent(q, c.samples[j as usize])).collect();
            for c in &variants {
                let mut buf = [Vec3::default(); K_MAX];
                let n = c.tangents_into(q, &near, &mut buf);
                assert_eq!(n, want.len());
                let idx: Vec<u32> = c.local(&near).collect();
                let (mut t, mut norms) = ([Vec3::default(); K_MAX], [0.0; K_MAX]);
                c.tangents_norms(q, &idx, &mut t, &mut norms);
                for ((a, b), (t, &m)) in buf[..n].iter().zip(&want).zip(t.iter().zip(&norms)) {
                    assert_eq!([a.x, a.y, a.z].map(f64::to_bits), [b.x, b.y, b.z].map(f64::to_bits), "simd {:?}", c.simd);
                    assert_eq!([t.x, t.y, t.z, m].map(f64::to_bits), [b.x, b.y, b.z, b.norm()].map(f64::to_bits));
                }
                // The inside test's vector parts, as the product gives them.
                let mut parts = [Vec3::default(); K_MAX];
                c.vector_parts(q, &idx, &mut parts);
                for (v, &j) in parts.iter().zip(&idx) {
                    let r = q.conjugate() * c.samples[j as usize];
                    let want = if r.w < 0.0 { -r.vector() } else { r.vector() };
                    assert_eq!([v.x, v.y, v.z].map(f64::to_bits), [want.x, want.y, want.z].map(f64::to_bits), "simd {:?}", c.simd);
                }
                seen += n;
            }
        }
    }
    let c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
    // A query on a sample: its own tangent is exactly zero.
    let q = data[10];
    let near = c.nearest(q, None);
    let mut buf = [Vec3::default(); K_MAX];
    let n = c.tangents_into(q, &near, &mut buf);
    assert!(buf[..n].iter().any(|v| [v.x, v.y, v.z].map(f64::to_bits) == [0; 3]));
    assert!(seen > 3000, "{seen}");
}

#[test]
fn local_samples_are_those_within_locality_of_the_nearest() {
    let data = cone_data(1500, 1.0);
    let mut c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
    assert!(c.half_locality.is_some() && c.locality > 0.0);
    let (mut kept, mut dropped) = (0, 0);
    // The fitted locality, and smaller ones that leave more out.
    let fitted_locality = c.locality;
    for (q, scale) in
        random_quats(400, 23).into_iter().chain(data.iter().step_by(29).copied()).flat_map(|q| [(q, 1.0), (q, 0.25), (q, 0.05)])
    {
        c.locality = fitted_locality * scale;
        let half = c.locality / 2.0;
        c.half_locality = Some((half.cos(), half.sin()));
        let near = c.nearest(q, None);
        let local: Vec<u32> = c.local(&near).collect();
        let first = q.angle_to(c.samples[near.index[0] as usize]);
        for &j in &near.index[..near.len] {
            let a = q.angle_to(c.samples[j as usize]);
            if (a - (first + c.locality)).abs() > 1e-9 {
                assert_eq!(local.contains(&j), a <= first + c.locality, "angle {a} nearest {first}");
                if local.contains(&j) {
                    kept += 1
                } else {
                    dropped += 1
                }
            }
        }
    }
    assert!(kept > 1000 && dropped > 100, "{kept} {dropped}");
}

#[test]
fn tangent_and_exp_are_inverse() {
    let p = Quat::from_axis_angle(Vec3::new(0.0, 0.6, 0.8), 0.7);
    let x = Quat::from_axis_angle(Vec3::new(0.3, -0.2, 0.9).try_normalize().unwrap(), 1.1);
    let t = tangent(p, x);
    assert!((t.norm() - p.angle_to(x)).abs() < 1e-12);
    assert!(exp_at(p, t).angle_to(x) < 1e-12);
    assert!((tangent(p, -x).norm() - t.norm()).abs() < 1e-12);
}

#[test]
fn learned_cone_is_close_to_the_true_cone() {
    let data = cone_data(3000, 1.2);
    let params = SomParams { lattice: Lattice::grid(20, 20), ..SomParams::default() };
    let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
    let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
    assert!(c.h() > 0.0 && c.h() < 0.1);
    let cone = ConeConstraint::new(Vec3::X, 1.2).unwrap();
    let (mut wrong, mut n, mut err) = (0, 0, 0.0);
    for i in 0..400 {
        // Shortest arcs to directions over the sphere (a spiral).
        let u = (i as f64 + 0.5) / 400.0;
        let cx = 1.0 - 2.0 * u;
        let s = (1.0 - cx * cx).sqrt();
        let phi = i as f64 * 2.399_963_229_728_653;
        let q = Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()));
        let got = c.correct(q);
        assert!(c.is_valid(got));
        if c.is_valid(q) {
            assert_eq!(got.to_array(), q.to_array());
        }
        wrong += usize::from(c.is_valid(q) != cone.is_valid(q));
        let ideal = cone.correct(q);
        err += (got.rotate(Vec3::X) - ideal.rotate(Vec3::X)).norm();
        n += 1;
    }
    assert!(wrong <= 8, "{wrong} of {n} classified differently from the true cone");
    assert!(err / (n as f64) < 0.02, "mean 3D error {}", err / n as f64);
    // Boundary samples sit near the true boundary; depth grows inward.
    assert!(!c.boundary_samples().is_empty() && c.boundary_samples().len() < 600);
    for b in c.boundary_samples() {
        assert!(Vec3::X.angle_to(b.rotate(Vec3::X)) > 1.2 - 0.15);
    }
    let centre = Quat::IDENTITY;
    let mid = Quat::from_axis_angle(Vec3::Z, 0.6);
    assert!(c.signed_distance(centre) < c.signed_distance(mid));
    assert!((c.signed_distance(centre) + 1.2).abs() < 0.1, "centre {} boundary {}", c.signed_distance(centre), c.boundary_samples().len());
}

/// Random unit quaternions (normalised 4-D points from an LCG).
fn random_quats(n: usize, seed: u64) -> Vec<Quat> {
    let mut s = seed;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    };
    (0..n).filter_map(|_| Quat::from_xyzw(next(), next(), next(), next()).try_normalize().ok()).collect()
}

fn fitted(params: LearnedParams, data: &[Quat], lattice: Lattice) -> LearnedConstraint {
    let sp = SomParams { lattice, ..SomParams::default() };
    let (som, summary) = train(&sp, data, 3, &mut |_| true).unwrap();
    LearnedConstraint::new(som, data.to_vec(), &summary.winners, params).unwrap()
}

/// The plain definition of the k nearest: every candidate's key, sorted
/// by (key, index), the first k.
fn nearest_reference(c: &LearnedConstraint, q: Quat, skip: Option<u32>) -> Vec<(u64, u32)> {
    let mut all: Vec<(f64, u32)> =
        c.candidates(q).into_iter().filter(|&j| Some(j) != skip).map(|j| (-q.dot(c.samples[j as usize]).abs(), j)).collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    all.truncate(c.params.k);
    all.into_iter().map(|(k, j)| (k.to_bits(), j)).collect()
}

#[test]
fn every_level_builds_the_same_constraint() {
    // The whole built state (lists, tiles, balls, h, locality, the
    // boundary samples), bit for bit: `{:?}` prints every f64 exactly.
    let flat = cone_data(1200, 1.1);
    let twisted: Vec<Quat> = cone_data(1200, 1.0)
        .into_iter()
        .enumerate()
        .map(|(i, q)| q * Quat::from_axis_angle(Vec3::X, 1.2 * ((i as f64 * 0.618_033_988_749_895).fract() - 0.5)))
        .collect();
    for (data, lattice, k) in [(flat, Lattice::grid(12, 12), 16), (twisted, Lattice::cube(6, 6, 4), 32)] {
        let sp = SomParams { lattice, ..SomParams::default() };
        let (som, summary) = train(&sp, &data, 3, &mut |_| true).unwrap();
        let params = LearnedParams { k, ..LearnedParams::default() };
        let build = |l: Level| {
            let c = LearnedConstraint::new_at_level(som.clone(), data.clone(), &summary.winners, params, l).unwrap();
            assert_eq!(c.simd_level(), l);
            format!("{:?}", c.with_simd_level(Level::Portable))
        };
        let want = build(Level::Portable);
        for l in Level::available() {
            assert!(build(l) == want, "{lattice:?}: the {} build differs from the portable one", l.name());
        }
    }
}

#[test]
fn h_and_locality_follow_their_definitions() {
    // The plain definitions over every candidate's angle: h is the
    // median nearest-other angle, locality the 95th percentile of the
    // k-th; on 2-D and 3-D lattices, with duplicated samples.
    let mut data = cone_data(900, 1.1);
    data.extend_from_within(0..40);
    for (lattice, k) in [(Lattice::grid(9, 9), 16), (Lattice::cube(4, 4, 3), 24)] {
        let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, lattice);
        let (mut nn, mut kth) = (Vec::new(), Vec::new());
        for (i, &x) in data.iter().enumerate() {
            let mut d: Vec<f64> = c.candidates(x).into_iter().filter(|&j| j as usize != i).map(|j| x.angle_to(data[j as usize])).collect();
            d.sort_by(f64::total_cmp);
            nn.push(d[0]);
            kth.push(d[k.min(d.len()) - 1]);
        }
        nn.sort_by(f64::total_cmp);
        kth.sort_by(f64::total_cmp);
        let (h, loc) = (nn[nn.len() / 2], kth[kth.len() * 95 / 100]);
        assert!((c.h() - h).abs() <= 1e-12 * h, "{lattice:?}: h {} against {h}", c.h());
        assert!((c.locality() - loc).abs() <= 1e-12 * loc, "{lattice:?}: locality {} against {loc}", c.locality());
    }
}

#[test]
fn batches_answer_as_single_queries_whatever_the_hints() {
    // 12,000 queries (Morton-ordered in batches, each task's hint passed
    // from query to query), in random order and already in order (the
    // hint then follows the input), near the data and anywhere: the
    // same validity and corrections, bit for bit, as one at a time
    // (which use no hint).
    // On a 2-D lattice (twist-free data) and a 3-D one (data with
    // twist: the tiled box scan, whose far queries are seeded by the
    // previous far query's nearest), at every vector level.
    let flat = cone_data(3000, 1.0);
    let twisted: Vec<Quat> = cone_data(3000, 1.0)
        .into_iter()
        .enumerate()
        .map(|(i, q)| q * Quat::from_axis_angle(Vec3::X, 1.2 * ((i as f64 * 0.618_033_988_749_895).fract() - 0.5)))
        .collect();
    for (data, lattice) in [(flat, Lattice::grid(16, 16)), (twisted, Lattice::cube(8, 8, 6))] {
        let fit = fitted(LearnedParams::default(), &data, lattice);
        let mut qs = random_quats(6000, 61);
        qs.extend(random_quats(6000, 62).iter().zip(data.iter().cycle()).map(|(r, &s)| {
            let d = s.rotate(Vec3::X);
            let swing = Quat::shortest_arc(Vec3::X, (d + Vec3::new(r.x, r.y, r.z).scale(2.0 * fit.h)).try_normalize().unwrap());
            // (The sample's twist kept: near the data.)
            swing * Quat::shortest_arc(Vec3::X, d).conjugate() * s
        }));
        let mut sorted = qs.clone();
        sorted.sort_by_key(crate::batch::morton_key);
        for c in at_every_level(&fit) {
            for set in [&qs, &sorted] {
                let valid: Vec<bool> = set.iter().map(|&q| c.is_valid(q)).collect();
                assert!(valid.iter().filter(|&&v| v).count() > 2000, "{lattice:?}");
                assert_eq!(c.is_valid_all(set), valid);
                let bits = |q: Quat| q.to_array().map(f64::to_bits);
                let fixed: Vec<[u64; 4]> = set.iter().map(|&q| bits(c.correct(q))).collect();
                assert_eq!(c.correct_all(set).into_iter().map(bits).collect::<Vec<_>>(), fixed, "{lattice:?} {:?}", c.simd);
            }
        }
    }
}

#[test]
fn lists_are_built_for_large_sets_and_hold_the_nearest() {
    // 30,000 samples (past the brute-force build's old limit of 20,000)
    // on a 12 x 12 map, about 200 per node: the first box is the
    // sample's own node, the rest comes through the node balls.
    let data = cone_data(30_000, 1.2);
    let sp = SomParams { lattice: Lattice::grid(12, 12), max_epochs: 40, ..SomParams::default() };
    let (som, summary) = train(&sp, &data, 3, &mut |_| true).unwrap();
    let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
    let len = c.lists.len;
    assert_eq!(len, LIST_LEN);
    assert_eq!(len, list_len(16, data.len()));
    for i in (0..data.len()).step_by(997) {
        let mut all: Vec<(f64, u32)> = (0..data.len()).filter(|&j| j != i).map(|j| (-data[i].dot(data[j]).abs(), j as u32)).collect();
        all.select_nth_unstable_by(len, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut want: Vec<(f64, u32)> = all[..len].to_vec();
        want.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let want: Vec<u32> = want.iter().map(|p| p.1).collect();
        assert_eq!(&c.lists.index[i * len..(i + 1) * len], &want[..], "sample {i}");
    }
}

#[test]
fn list_length_follows_k_within_the_memory_bound() {
    assert_eq!(list_len(16, 5000), 64);
    assert_eq!(list_len(8, 5000), 64);
    assert_eq!(list_len(32, 5000), 128);
    assert_eq!(list_len(64, 5000), 256);
    assert_eq!(list_len(32, 100), 99);
    assert_eq!(list_len(32, 1), 0);
    // At most LIST_SAMPLES * LIST_LEN entries, never under 64 each.
    assert_eq!(list_len(32, LIST_SAMPLES), 64);
    assert_eq!(list_len(32, LIST_SAMPLES / 2), 128);
    let n = LIST_SAMPLES * 2 / 3;
    assert_eq!(list_len(32, n), LIST_SAMPLES * LIST_LEN / n);
    assert!(n * list_len(32, n) <= LIST_SAMPLES * LIST_LEN);
}

#[test]
fn lists_hold_each_samples_nearest_with_chords_rounded_down() {
    // (Lists are built node by node, pruned by the node balls: on a 2-D
    // and a 3-D lattice, with duplicate samples (ties), and on a map
    // whose first box is the whole lattice.)
    let mut cone = cone_data(700, 1.1);
    cone.extend_from_within(0..50);
    let mut twist = random_quats(900, 5);
    for q in &mut twist {
        if q.w < 0.0 {
            *q = -*q;
        }
    }
    // (k = 32: lists of 4 k = 128 entries.)
    for (data, lattice, k) in [
        (cone.clone(), Lattice::grid(8, 8), 16),
        (twist.clone(), Lattice::cube(4, 4, 4), 16),
        (twist, Lattice::cube(4, 4, 4), 32),
        (cone[..100].to_vec(), Lattice::grid(2, 2), 16),
    ] {
        let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, lattice);
        let len = c.lists.len;
        assert_eq!(len, LIST_LEN.max(4 * k).min(data.len() - 1));
        for i in 0..data.len() {
            let (idx, rad) = (&c.lists.index[i * len..(i + 1) * len], &c.lists.chord[i * len..(i + 1) * len]);
            // The plain definition: every other sample by (key, index).
            let mut all: Vec<(f64, u32)> = (0..data.len()).filter(|&j| j != i).map(|j| (-data[i].dot(data[j]).abs(), j as u32)).collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want: Vec<u32> = all[..len].iter().map(|p| p.1).collect();
            assert_eq!(idx, &want[..], "sample {i}");
            // The portable construction agrees.
            assert_eq!(c.list_of_plain(i, len), (idx.to_vec(), rad.to_vec()));
            // Chords are lower bounds, ascending; the rest lie beyond the last.
            for (t, &j) in idx.iter().enumerate() {
                let x = data[j as usize];
                let exact = sign_free_dist2(data[i], x).sqrt();
                assert!(f64::from(rad[t]) <= exact && exact - f64::from(rad[t]) < 1e-6, "sample {i} entry {t}");
                assert!(t == 0 || rad[t - 1] <= rad[t]);
            }
            let beyond = all[len..].iter().map(|p| sign_free_dist2(data[i], data[p.1 as usize]).sqrt());
            assert!(beyond.fold(f64::INFINITY, f64::min) >= f64::from(rad[len - 1]));
        }
    }
}

#[test]
fn list_search_matches_the_box_scan_or_declines() {
    // Duplicated samples (ties), 2-D and 3-D lattices, k on both sides
    // of the register version, reaches that keep lists inside the box
    // and that do not (the per-sample candidate test), queries near a
    // sample (either sign) with that sample and others as the pivot.
    let mut data = cone_data(1500, 1.1);
    data.extend_from_within(0..200);
    let mut proved = 0;
    let mut tried = 0;
    for (lattice, ks) in [(Lattice::grid(12, 12), [1usize, 5, 16, 17, 40]), (Lattice::cube(5, 5, 4), [3, 8, 16, 24, 32])] {
        for (t, k) in ks.into_iter().enumerate() {
            let reach = if lattice.layers == 1 { [1, 1, 1, 3, 4][t] } else { [1, 2, 4, 3, 4][t] };
            let c = fitted(LearnedParams { k, reach, ..LearnedParams::default() }, &data, lattice);
            assert_eq!(c.lists.len, LIST_LEN.max(4 * k));
            let variants = at_every_level(&c);
            let noise = random_quats(400, 11 + k as u64);
            for (i, z) in noise.iter().enumerate() {
                let p = (i * 13 % data.len()) as u32;
                // q: sample p turned by up to about 3 h, either sign.
                let e = [0.1, 0.5, 1.0, 3.0][i % 4] * c.h();
                let turn = exp_at(Quat::IDENTITY, z.vector().scale(e / z.vector().norm().max(1e-12)));
                let q = data[p as usize] * turn;
                let q = if i % 5 == 0 { -q } else { q };
                let win = c.som.winner(q, SignMode::Nearest).index as usize;
                let want = nearest_reference(&c, q, None);
                for pivot in [p, (p + 1) % data.len() as u32] {
                    for c in &variants {
                        tried += 1;
                        // With the winner, and without it where it is
                        // known to be the pivot's node or a neighbour.
                        let near = c.som.lattice().chebyshev(win, c.owner[pivot as usize] as usize) <= 1;
                        let ws: &[Option<usize>] = if near { &[Some(win), None] } else { &[Some(win)] };
                        for &w in ws {
                            let mut got = Nearest::new();
                            if c.nearest_by_list(q, w, pivot, &mut got) {
                                proved += 1;
                                let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                                assert_eq!(
                                    got, want,
                                    "k {k} reach {reach} {lattice:?} query {i} pivot {pivot} simd {:?} winner {w:?}",
                                    c.simd
                                );
                            }
                        }
                    }
                }
            }
            // A good share proved in every set-up (queries within h / 2
            // of the pivot, mostly), so each path is exercised.
            assert!(proved * 10 > tried, "k {k} reach {reach}: {proved} of {tried}");
            (proved, tried) = (0, 0);
        }
    }
}

#[test]
fn pruned_vector_neighbour_scan_matches_the_plain_definition() {
    // Samples with exact duplicates (ties on the key, broken by index),
    // a 2-D and a 3-D lattice, k on both sides of the 16-slot register
    // version, queries near the data and far from it, with and without
    // a skipped sample.
    let mut data = cone_data(1500, 1.1);
    data.extend_from_within(0..200);
    // Odd lattice sides leave partial blocks of nodes (the 3-D box scan
    // goes through them); reaches 2 and 3 clip boxes differently.
    for (lattice, ks, reach) in [
        (Lattice::grid(12, 12), [1usize, 5, 16, 32, 40], 4),
        (Lattice::cube(5, 5, 4), [3, 8, 16, 24, 64], 4),
        (Lattice::cube(5, 3, 7), [1, 7, 16, 20, 33], 2),
        (Lattice::cube(4, 7, 3), [2, 9, 16, 18, 30], 3),
        // 2-D with reach 2; and a box of every sample (more than the
        // far scan keys on the stack: it falls back).
        (Lattice::grid(9, 13), [1, 4, 16, 17, 20], 2),
        (Lattice::grid(4, 4), [1, 3, 16, 16, 30], 4),
        // A box of about 200 samples: the seeded far scan runs.
        (Lattice::grid(20, 20), [1, 9, 16, 24, 40], 3),
    ] {
        for k in ks {
            let (mut seeded, mut prev_far) = (0, Vec::new());
            let c = fitted(LearnedParams { k, reach, ..LearnedParams::default() }, &data, lattice);
            assert!(c.nodes.prune);
            let mut queries = random_quats(300, 7 + k as u64);
            queries.extend(data.iter().step_by(37).copied());
            // Off unit length too (outside the documented precondition,
            // but the scan should still be the plain definition).
            let scaled: Vec<Quat> = queries
                .iter()
                .step_by(3)
                .zip([0.5, 3.0].iter().cycle())
                .map(|(q, &f)| Quat::from_xyzw(q.x * f, q.y * f, q.z * f, q.w * f))
                .collect();
            queries.extend(scaled);
            // Every vector level the CPU has, and the portable one.
            let variants = at_every_level(&c);
            for (i, &q) in queries.iter().enumerate() {
                let skip = (i % 3 == 0).then_some((i * 7 % data.len()) as u32);
                let want = nearest_reference(&c, q, skip);
                for c in &variants {
                    let got = c.nearest(q, skip);
                    let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                    assert_eq!(got, want, "k {k} lattice {lattice:?} query {i} simd {:?}", c.simd);
                    // The far-query scan (any query: it is exact): the
                    // stored two-pass scan on small 2-D boxes, the box
                    // scan seeded with a floor for larger boxes (12 x 12
                    // holds about 1,000 samples per box) and on the 3-D
                    // lattices, the plain box scan for k > 32.
                    if skip.is_none() {
                        let win = c.som.winner(q, SignMode::Nearest).index as usize;
                        // Seeded (the AVX-512 2-D path for k <= 16)
                        // by: nothing; the previous query's result
                        // (often not candidates here: then unseeded);
                        // the k nearest themselves (the tightest
                        // floor); the last k candidates (a loose one).
                        let cand = c.candidates(q);
                        let own: Vec<u32> = want.iter().rev().map(|p| p.1).collect();
                        let loose: Vec<u32> = cand[cand.len().saturating_sub(k)..].to_vec();
                        // Each floor alone and both (`FarPick`).
                        for seed in [&[][..], &prev_far[..], &own[..], &loose[..]] {
                            for (seed_higher, since) in [(false, 0), (true, 1), (false, 1)] {
                                let got = c.nearest_far(q, win, seed, &mut FarPick { seed_higher, since });
                                let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                                assert_eq!(got, want, "far: k {k} lattice {lattice:?} query {i} simd {:?} seed {seed:?}", c.simd);
                            }
                        }
                        #[cfg(target_arch = "x86_64")]
                        if c.simd != Level::Portable {
                            for seed in [&own, &loose] {
                                let mut out = Nearest::new();
                                // SAFETY: the level was detected (`simd`).
                                let ran = unsafe {
                                    if c.simd == Level::Avx512 {
                                        c.nearest_far_seeded_avx512(q, win, seed, &mut out)
                                    } else {
                                        c.nearest_far_seeded_avx2(q, win, seed, &mut out)
                                    }
                                };
                                if ran {
                                    seeded += 1;
                                    let got: Vec<(u64, u32)> = (0..out.len).map(|t| (out.keys[t].to_bits(), out.index[t])).collect();
                                    assert_eq!(got, want, "seeded far: k {k} lattice {lattice:?} query {i}");
                                }
                            }
                        }
                        prev_far = want.iter().map(|p| p.1).collect();
                    }
                }
            }
            // The seeded scan ran wherever it applies (2-D boxes of at
            // most FAR_MAX samples, k <= 16).
            let applies =
                Level::best() != Level::Portable && k <= 16 && lattice.layers == 1 && lattice.rows * lattice.cols > 16 && reach < 4;
            assert!(!applies || seeded > 300, "k {k} lattice {lattice:?}: seeded {seeded}");
        }
    }
}

#[test]
fn shortcuts_give_the_full_test_answer() {
    // is_valid (winner bound, own-sample accept, scan shortcuts, the
    // origin-in-hull test) against the hull distance alone.
    let data = cone_data(2000, 1.0);
    for margin in [0.0, 0.5, 3.0] {
        let c = fitted(LearnedParams { margin, ..LearnedParams::default() }, &data, Lattice::grid(15, 15));
        let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
        let mut queries = random_quats(1500, 11);
        // On the data's sheet too: limb directions in and around the cap.
        queries.extend((0..1500).map(|i| {
            let u = (i as f64 + 0.5) / 1500.0;
            let cx = (1.0 - 2.0 * u * 0.5).clamp(-1.0, 1.0);
            let r = (1.0 - cx * cx).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            Quat::shortest_arc(Vec3::X, Vec3::new(cx, r * phi.cos(), r * phi.sin()))
        }));
        let (mut inside, mut outside) = (0, 0);
        for &q in &queries {
            let full = c.hull_distance(q) <= lim;
            assert_eq!(c.is_valid(q), full, "margin {margin} q {q:?}");
            if full {
                inside += 1
            } else {
                outside += 1
            }
        }
        assert!(inside > 300 && outside > 300, "{inside} inside, {outside} outside");
        // A margin changed after the fit moves the shortcuts with it.
        let mut c = c;
        c.set_margin(if margin > 0.0 { margin * 0.2 } else { 1.5 }).unwrap();
        let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
        for &q in queries.iter().step_by(5) {
            assert_eq!(c.is_valid(q), c.hull_distance(q) <= lim, "after set_margin, q {q:?}");
        }
    }
}

#[test]
fn the_winner_bound_holds_for_every_candidate() {
    let data = cone_data(1500, 1.2);
    let c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
    let mut tight = 0;
    for q in random_quats(2000, 5) {
        let win = c.som.winner(q, SignMode::Nearest);
        let floor = c.angle_floor(q, &win);
        let nearest = c.candidates(q).iter().map(|&j| q.angle_to(c.samples[j as usize])).fold(f64::INFINITY, f64::min);
        assert!(floor <= nearest + 1e-12, "floor {floor} above the nearest candidate {nearest}");
        tight += usize::from(floor > 0.5 * nearest);
    }
    // It is a useful bound, not just 0.
    assert!(tight > 500, "{tight}");
}

#[test]
fn winner_near_proves_the_winner_within_reach() {
    // On 2-D and 3-D lattices and reaches 1 and 4: whenever it holds,
    // the true winner is within reach of the node; and it holds often
    // near the nodes (it is a usable certificate).
    let data = cone_data(1500, 1.2);
    for (lattice, reach) in [(Lattice::grid(12, 12), 4), (Lattice::grid(12, 12), 1), (Lattice::cube(6, 6, 5), 2)] {
        let c = fitted(LearnedParams { reach, ..LearnedParams::default() }, &data, lattice);
        let (mut held, mut tried) = (0, 0);
        for (i, q) in random_quats(3000, 9).into_iter().enumerate() {
            // Points near a node (either sign), and anywhere.
            let o = i % c.som.len();
            let w = c.som.prototype(o).try_normalize().unwrap();
            let t = 0.02 * (i % 5) as f64;
            let mut near = Quat::from_xyzw(w.x + t * q.x, w.y + t * q.y, w.z + t * q.z, w.w + t * q.w).try_normalize().unwrap();
            if i % 2 == 1 {
                near = -near;
            }
            for y in [near, q] {
                tried += 1;
                if c.winner_near(y, o) {
                    held += 1;
                    let win = c.som.winner(y, SignMode::Nearest).index as usize;
                    assert!(lattice.chebyshev(win, o) <= reach, "{lattice:?} reach {reach}: winner {win}, node {o}");
                }
            }
        }
        assert!(held > tried / 5, "{lattice:?} reach {reach}: held {held} of {tried}");
    }
}

#[test]
fn winner_within1_proves_the_winner_next_to_the_node() {
    // Points near nodes at several offsets (either sign), and anywhere:
    // whenever it holds, the true winner is the node or a lattice
    // neighbour; it holds more often than the ball alone.
    let data = cone_data(1500, 1.2);
    for lattice in [Lattice::grid(12, 12), Lattice::cube(6, 6, 5), Lattice::grid(4, 4)] {
        let c = fitted(LearnedParams::default(), &data, lattice);
        let (mut held, mut ball, mut tried) = (0, 0, 0);
        for (i, q) in random_quats(4000, 13).into_iter().enumerate() {
            let o = i % c.som.len();
            let w = c.som.prototype(o).try_normalize().unwrap();
            let t = 0.015 * (i % 7) as f64;
            let mut near = Quat::from_xyzw(w.x + t * q.x, w.y + t * q.y, w.z + t * q.z, w.w + t * q.w).try_normalize().unwrap();
            if i % 2 == 1 {
                near = -near;
            }
            for y in [near, q] {
                tried += 1;
                ball += usize::from(sign_free_dist2(y, c.som.prototype(o)).sqrt() < c.winner_ball1[o]);
                if c.winner_within1(y, o) {
                    held += 1;
                    let win = c.som.winner(y, SignMode::Nearest).index as usize;
                    assert!(lattice.chebyshev(win, o) <= 1, "{lattice:?}: winner {win}, node {o}");
                }
            }
        }
        // (The 4 x 4 map too, since training no longer stops it as a
        // single point: measured 4556 held, 4003 by the ball, of 8000.)
        assert!(held > ball + tried / 50 && ball > tried / 10, "{lattice:?}: held {held}, by the ball {ball}, of {tried}");
    }
}

/// `correct` as first written: test, then step to the hull from
/// scratch each time, then test again.
fn correct_reference(c: &LearnedConstraint, q: Quat) -> Quat {
    if c.hull_distance(q) <= c.margin_h() + crate::constraint::BOUNDARY_TOL {
        return q;
    }
    let m = c.margin_h();
    let mut y = q;
    for _ in 0..c.params.max_iter {
        let Some(x) = c.hull_offset(y) else { break };
        let d = x.norm();
        if d <= m + crate::constraint::BOUNDARY_TOL {
            break;
        }
        let over = (d - m).min(OVERSHOOT * c.h);
        y = exp_at(y, x.scale((d - m + over) / d * (1.0 + 1e-9)));
    }
    let out = if c.hull_distance(y) <= m + crate::constraint::BOUNDARY_TOL {
        y
    } else {
        let mut best = (f64::INFINITY, q);
        for j in c.candidates(y) {
            let s = c.samples[j as usize];
            if q.angle_to(s) < best.0 {
                best = (q.angle_to(s), s);
            }
        }
        best.1
    };
    if out.dot(q) < 0.0 {
        -out
    } else {
        out
    }
}

#[test]
fn correct_reuses_the_test_without_changing_answers() {
    let data = cone_data(1500, 1.0);
    // Margin 30: the later points are accepted by the shortcut.
    for (margin, max_iter) in [(0.5, 16), (2.0, 16), (0.5, 1), (30.0, 16)] {
        let p = LearnedParams { margin, max_iter, ..LearnedParams::default() };
        let c = fitted(p, &data, Lattice::grid(12, 12));
        let mut moved = 0;
        for q in random_quats(600, 21) {
            let got = c.correct(q);
            assert_eq!(got.to_array().map(f64::to_bits), correct_reference(&c, q).to_array().map(f64::to_bits), "{q:?}");
            moved += usize::from(got != q);
        }
        assert!(moved > 300, "{moved}");
    }
}

#[test]
fn samples_within_the_list_bound_are_among_the_k_nearest() {
    // The lemmas behind `nearest_within` and `among_nearest_counted`,
    // against the plain k nearest:
    // for points near the data and any pivot among their neighbours,
    // every candidate inside the bound is one of the k nearest; and
    // the bound admits some (k = 16 and 3).
    let data = cone_data(2000, 1.0);
    for k in [16, 3] {
        let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(14, 14));
        let (mut admitted, mut counted, mut beyond) = (0, 0, 0);
        for (i, q) in random_quats(1500, 43).into_iter().enumerate() {
            // Near the data: a sample moved by up to about 2 h (and
            // some by 4 and 8 h, where the lists' ends matter).
            let s = c.samples[i * 7 % c.samples.len()];
            let by = [0.0, 0.5, 1.0, 1.5, 2.0, 4.0, 8.0][i % 7];
            let y = exp_at(s, tangent(s, q).scale(by * c.h / tangent(s, q).norm().max(1e-300)));
            let reference: Vec<u32> = nearest_reference(&c, y, None).iter().map(|p| p.1).collect();
            for &p in reference.iter().take(4) {
                let within = c.nearest_within(y, p);
                for &j in &c.candidates(y) {
                    if sign_free_dist2(y, c.samples[j as usize]) < within {
                        admitted += 1;
                        assert!(reference.contains(&j), "k {k}: sample {j} within the bound of pivot {p} but not among the nearest");
                    }
                    // The counted proof, which also reaches past it.
                    if c.among_nearest_counted(y, p, j) {
                        counted += 1;
                        assert!(reference.contains(&j), "k {k}: sample {j} counted through pivot {p} but not among the nearest");
                        beyond += usize::from(sign_free_dist2(y, c.samples[j as usize]) >= within);
                    }
                }
            }
        }
        assert!(admitted > 1000, "k {k}: {admitted}");
        assert!(counted > admitted && beyond > 500, "k {k}: counted {counted} ({beyond} beyond the bound), bound {admitted}");
    }
}

#[test]
fn the_corral_alone_proves_only_valid_points() {
    // Points one correction step past a hull (and some short of it),
    // with that hull's corral and the nearest previous neighbour as
    // the pivot: whenever the bounds prove the point valid, the full
    // test agrees; and they prove it often. Few neighbours (k = 3, 4)
    // make membership of the k nearest the deciding bound.
    let data = cone_data(3000, 1.0);
    for k in [16, 4, 3] {
        let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(16, 16));
        let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
        let (mut proved, mut refused, mut tried) = (0, 0, 0);
        for (i, q) in random_quats(3000, 41).into_iter().enumerate() {
            let near = c.nearest(q, None);
            let Some((x, corral, m)) = c.hull_offset_corral(q, &near) else { continue };
            let d = x.norm();
            if d <= lim {
                continue;
            }
            // Past the inflated hull by 1e-3 h, or short of it.
            let past = [1e-3, 1e-3, -0.05, -0.3][i % 4] * c.h;
            let y = exp_at(q, x.scale((d - c.margin_h() + past) / d));
            let dot = |j: u32| y.dot(c.samples[j as usize]).abs();
            let p = near.index[..near.len].iter().copied().max_by(|&a, &b| dot(a).total_cmp(&dot(b))).unwrap();
            tried += 1;
            match c.corral_alone_proves_valid(y, p, &corral[..m]) {
                Some(true) => {
                    proved += 1;
                    let h = c.hull_distance(y);
                    assert!(c.is_valid(y) && h <= lim, "k {k}, {y:?}: hull distance {h} against {lim}");
                }
                // Too far by the corral: so says the proof with y's
                // true neighbours.
                Some(false) => {
                    refused += 1;
                    assert!(!c.corral_proves_valid(y, &c.nearest(y, None), &corral[..m]), "k {k}, {y:?}");
                }
                None => {}
            }
        }
        assert!(proved > tried / 10 && refused > tried / 20, "k {k}: proved {proved}, refused {refused} of {tried}");
    }
}

#[test]
fn the_list_alone_proves_only_valid_points() {
    // Queries on the data's sheet (in and around the cap) and anywhere,
    // with the winner's own sample nearest each: whenever the list
    // proof holds, the full hull distance agrees; it holds for most
    // valid sheet queries at k = 16. Few neighbours (k = 3, 4) make
    // membership of the k nearest the deciding bound, a wide margin
    // the hull limit, no margin the floor.
    let data = cone_data(3000, 1.0);
    for (k, margin) in [(16, 0.5), (4, 0.5), (3, 0.5), (16, 0.0), (16, 3.0)] {
        let c = fitted(LearnedParams { k, margin, ..LearnedParams::default() }, &data, Lattice::grid(16, 16));
        let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
        let mut queries = random_quats(1000, 43);
        queries.extend((0..3000).map(|i| {
            let u = (i as f64 + 0.5) / 3000.0;
            let cx = 1.0 - u * 0.8;
            let r = (1.0 - cx * cx).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            Quat::shortest_arc(Vec3::X, Vec3::new(cx, r * phi.cos(), r * phi.sin()))
        }));
        let (mut proved, mut valid, mut hinted) = (0, 0, 0);
        for q in queries {
            let win = c.som.winner(q, SignMode::Nearest).index as usize;
            let Some(p) = c.nearest_own(q, win) else { continue };
            let full = c.hull_distance(q) <= lim;
            valid += usize::from(full);
            if c.list_proves_valid(q, Some(win), p, &mut Hint::default()) {
                proved += 1;
                assert!(full, "k {k} margin {margin}, {q:?}: hull distance {} against {lim}", c.hull_distance(q));
            }
            // Without the winner (a batch's hint: any pivot near q,
            // candidates proved by `winner_near`).
            for pivot in [p, c.lists.index[p as usize * c.lists.len + 2]] {
                if c.list_proves_valid(q, None, pivot, &mut Hint::default()) {
                    hinted += 1;
                    assert!(full, "k {k} margin {margin}, {q:?} (no winner): hull distance {} against {lim}", c.hull_distance(q));
                }
            }
        }
        assert!(valid > 1000, "k {k} margin {margin}: {valid} valid");
        if k == 16 {
            assert!(hinted > valid / 2, "k {k} margin {margin}: {hinted} proved without the winner, of {valid} valid");
            assert!(proved > valid / 2, "k {k} margin {margin}: proved {proved} of {valid} valid");
        }
    }
    // Where the bounds decide: holes in the data (a ring of samples
    // round each centre holds it in its hull, a centre's own 3 nearest
    // do not), and reach 0 (only the winner's own samples count, the
    // list holds others). No margin, so any sample wrongly let in
    // shows.
    let full = cone_data(3000, 1.0);
    let centres: Vec<Quat> = full.iter().step_by(75).copied().collect();
    let c0 = fitted(LearnedParams::default(), &full, Lattice::grid(16, 16));
    let hole = 1.3 * c0.h;
    let holed: Vec<Quat> = full.iter().copied().filter(|s| centres.iter().all(|c| c.angle_to(*s) > hole)).collect();
    // (And a locality cut to a third: then it decides which samples
    // are local.)
    for (k, reach, data, scale) in
        [(3, 4, &holed, 1.0), (4, 4, &holed, 1.0), (16, 0, &full, 1.0), (16, 1, &holed, 1.0), (16, 4, &holed, 0.3)]
    {
        let mut c = fitted(LearnedParams { k, reach, margin: 0.0, ..LearnedParams::default() }, data, Lattice::grid(16, 16));
        if scale != 1.0 {
            c.locality *= scale;
            let half = c.locality / 2.0;
            c.half_locality = Some((half.cos(), half.sin()));
            c.cuts = c.shortcuts();
        }
        let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
        let mut queries: Vec<Quat> = centres.clone();
        // On the sheet, about a sample spacing from the samples.
        queries.extend(random_quats(3000, 47).iter().zip(data.iter().cycle()).map(|(r, &s)| {
            let d = s.rotate(Vec3::X);
            Quat::shortest_arc(Vec3::X, (d + Vec3::new(r.x, r.y, r.z).scale(c.h)).try_normalize().unwrap())
        }));
        let (mut proved, mut valid) = (0, 0);
        for q in queries {
            let win = c.som.winner(q, SignMode::Nearest).index as usize;
            let Some(p) = c.nearest_own(q, win) else { continue };
            let full = c.hull_distance(q) <= lim;
            valid += usize::from(full);
            if c.list_proves_valid(q, Some(win), p, &mut Hint::default()) {
                proved += 1;
                assert!(full, "k {k} reach {reach}, {q:?}: hull distance {} against {lim}", c.hull_distance(q));
            }
            for pivot in [p, c.lists.index[p as usize * c.lists.len + 2]] {
                if c.list_proves_valid(q, None, pivot, &mut Hint::default()) {
                    assert!(full, "k {k} reach {reach}, {q:?} (no winner): hull distance {} against {lim}", c.hull_distance(q));
                }
            }
        }
        assert!(proved > 20, "k {k} reach {reach}: proved {proved} of {valid} valid");
    }
}

#[test]
fn angle_thresholds_match_the_log_map() {
    // `Threshold::admits` against the tangent norm, away from the
    // threshold by more than rounding; and the edge cases.
    let qs = random_quats(400, 31);
    let mut checked = 0;
    for theta in [0.0, 1e-6, 0.01, 0.3, 1.0, 2.0, 3.0, 3.1] {
        let t = Threshold::new(theta);
        for (a, b) in qs.iter().zip(qs.iter().rev()) {
            // Pairs at every distance, including tiny ones.
            for s in [*b, exp_at(*a, Vec3::new(1e-7, -2e-7, 3e-7)), exp_at(*a, Vec3::new(0.2, 0.1, -0.05)), -*a] {
                let angle = tangent(*a, s).norm();
                if (angle - theta).abs() > 1e-12 {
                    assert_eq!(t.admits(*a, s), angle <= theta, "theta {theta} angle {angle}");
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 10_000);
    let (q, s) = (Quat::IDENTITY, Quat::from_axis_angle(Vec3::X, std::f64::consts::PI));
    assert!(Threshold::new(std::f64::consts::PI).admits(q, s));
    assert!(!Threshold::new(-1e-9).admits(q, q));
    assert!(!Threshold::new(f64::NAN).admits(q, q));
    assert!(Threshold::new(0.0).admits(q, -q));
}

#[test]
fn non_unit_samples_turn_pruning_off() {
    let mut data = cone_data(400, 1.0);
    data[3] = Quat::from_xyzw(data[3].x * 1.01, data[3].y * 1.01, data[3].z * 1.01, data[3].w * 1.01);
    let c = fitted(LearnedParams::default(), &data, Lattice::grid(6, 6));
    assert!(!c.nodes.prune);
    for q in random_quats(200, 9) {
        let got = c.nearest(q, None);
        let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
        assert_eq!(got, nearest_reference(&c, q, None));
    }
}

#[test]
fn bad_parameters_and_inputs() {
    let data = cone_data(50, 1.0);
    let params = SomParams { lattice: Lattice::grid(3, 3), ..SomParams::default() };
    let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
    let bad = LearnedParams { k: 0, ..LearnedParams::default() };
    assert!(LearnedConstraint::new(som.clone(), data.clone(), &summary.winners, bad).is_err());
    assert!(LearnedConstraint::new(som.clone(), data.clone(), &summary.winners[1..], LearnedParams::default()).is_err());
    assert!(LearnedConstraint::new(som, Vec::new(), &[], LearnedParams::default()).is_err());
}

/// A handful of samples on a large map (a joint that moved in a few
/// frames): most nodes own no sample, so the neighbour scan finds none
/// near the others and far queries have no candidates at all.
#[test]
fn a_few_samples_on_a_large_map_have_a_spacing_and_corrections_onto_them() {
    let data: Vec<Quat> = (0..6).map(|i| Quat::from_axis_angle(Vec3::Z, 0.02 * f64::from(i))).collect();
    for seed in 0..8u64 {
        let sp = SomParams { lattice: Lattice::grid(30, 30), ..SomParams::default() };
        let (som, summary) = train(&sp, &data, seed, &mut |_| true).unwrap();
        let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
        // The nearest other sample is 0.02 rad away for every sample; the
        // scan may miss it on a node out of reach, never report less.
        assert!(c.h() >= 0.02 - 1e-9 && c.h() <= 0.1 + 1e-9, "seed {seed}: h = {}", c.h());
        for level in at_every_level(&c) {
            for q in random_quats(300, seed) {
                let r = level.correct(q);
                assert!(level.is_valid(r), "seed {seed}: correct({q:?}) = {r:?} is not valid");
            }
        }
    }
}

/// Two samples whose nodes lie farther apart than the neighbour scan
/// reaches find no neighbour by it: the spacing is then measured pair by
/// pair, so h is their angle, not 0.
#[test]
fn two_samples_out_of_each_others_reach_are_spaced_by_their_angle() {
    let data = vec![Quat::IDENTITY, Quat::from_axis_angle(Vec3::X, 0.12)];
    let mut apart = 0;
    for seed in 0..40u64 {
        let sp = SomParams { lattice: Lattice::grid(30, 30), ..SomParams::default() };
        let (som, summary) = train(&sp, &data, seed, &mut |_| true).unwrap();
        let lattice = som.lattice();
        let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
        if lattice.chebyshev(summary.winners[0] as usize, summary.winners[1] as usize) > c.params.reach {
            apart += 1;
        }
        assert!((c.h() - 0.12).abs() < 1e-12, "seed {seed}: h = {}", c.h());
    }
    assert!(apart > 0, "no seed put the two samples out of reach: the case is not exercised");
}
