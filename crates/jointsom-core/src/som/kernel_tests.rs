//! Unit tests of the map's kernels, the winner search and the training
//! update: every kernel against the scalar reference, bit for bit, on
//! sizes, ties and values that stress the screens and the box shapes.

use super::column::Column;
use super::nudge::nudge_box;
use super::winner::scalar::scalar;
use super::winner::{
    argmin_sq_dist, argmin_sq_dist_screened, argmin_sq_dist_screened_ties, argmin_sq_dist_ties_dot, key_bits, key_threshold,
    max_abs_finite, norm32, norms32, screen_slack, slack32, winner_dot_screened, Kernel, Norms32, Weights, Weights32, BLOCK, KEY_BITS_MAX,
    SCREEN_LIMIT, SCREEN_M_FLOOR, SCREEN_ROUND_UP, SCREEN_T_PER_M2,
};

/// Four owned columns as the mutable slices `nudge_box` takes.
fn cols<T>(w: &mut [Vec<T>; 4]) -> [&mut [T]; 4] {
    let [a, b, c, d] = w;
    [a.as_mut_slice(), b.as_mut_slice(), c.as_mut_slice(), d.as_mut_slice()]
}

/// Every `Kernel` value, those this CPU cannot run included.
fn every_kernel() -> Vec<Kernel> {
    #[allow(unused_mut)]
    let mut v = vec![Kernel::SCALAR];
    #[cfg(target_arch = "x86_64")]
    v.extend([Kernel::AVX2, Kernel::AVX2_F32, Kernel::AVX512, Kernel::AVX512_F32]);
    v
}

#[test]
fn a_kernel_is_a_level_and_a_screen_choice() {
    use crate::simd::Level;
    // A level and a screen choice name one kernel; the portable level has
    // no screen, so asking for one gives the scalar loop.
    let levels = [Level::Portable, Level::Avx2, Level::Avx512];
    let made = levels.map(|l| [false, true].map(|screen| Kernel::new(l, screen)));
    assert_eq!(made, [[Kernel::SCALAR; 2], [Kernel::AVX2, Kernel::AVX2_F32], [Kernel::AVX512, Kernel::AVX512_F32]]);
    for (l, pair) in levels.iter().zip(made) {
        assert_eq!(pair.map(Kernel::level), [*l; 2]);
        assert_eq!(pair.map(Kernel::screen), [false, *l != Level::Portable]);
    }
    // A level's default is its f32 screen, and the process's default is
    // that of its level (what `JOINTSOM_SIMD` chooses, for everything).
    assert_eq!(levels.map(Kernel::at), [Kernel::SCALAR, Kernel::AVX2_F32, Kernel::AVX512_F32]);
    assert_eq!(Kernel::detect(), Kernel::at(Level::best()));
    assert_eq!(Kernel::detect().level(), Level::best());
    // The names `simd_info()` and the test messages show.
    let names: Vec<&str> = [Kernel::SCALAR, Kernel::AVX2, Kernel::AVX2_F32, Kernel::AVX512, Kernel::AVX512_F32].map(Kernel::name).to_vec();
    assert_eq!(names, ["scalar", "avx2", "avx2-f32", "avx512", "avx512-f32"]);
    // Every level this CPU has, lowest first, its f64 kernel before its
    // screen, and nothing else.
    let mut want = Vec::new();
    for level in Level::available() {
        want.push(Kernel::new(level, false));
        if level != Level::Portable {
            want.push(Kernel::new(level, true));
        }
    }
    assert_eq!(Kernel::available(), want);
    // A kernel runs as itself where its level runs, else as the scalar loop.
    for k in every_kernel() {
        let runs = if k.level().supported() { k } else { Kernel::SCALAR };
        assert_eq!(k.runnable(), runs, "{}", k.name());
        assert_eq!(k.level().runnable(), if k.level().supported() { k.level() } else { Level::Portable });
    }
}

#[test]
fn a_kernel_this_cpu_lacks_runs_as_scalar_with_the_same_answers() {
    // A caller can build any `Kernel`; one this CPU lacks must not run
    // its instructions (undefined behaviour, SIGILL in practice) but
    // fall back to the scalar loops. On a CPU with every feature this
    // checks that `runnable` keeps them all.
    let n = 203;
    let mut seed = 11u64;
    let f = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f64>>());
    let c = Cols::new(f);
    let norms = norms32(c.w());
    let avail = Kernel::available();
    for k in every_kernel() {
        assert_eq!(k.runnable() == k, avail.contains(&k), "{}", k.name());
        for t in 0..20 {
            let q = [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)];
            let want = argmin_sq_dist(Kernel::SCALAR, c.w(), q);
            let bits = |r: (usize, f64)| (r.0, r.1.to_bits());
            assert_eq!(bits(argmin_sq_dist_screened(k, c.w(), Some(c.s()), q)), bits(want), "{} {t}", k.name());
            assert_eq!(bits(argmin_sq_dist_screened_ties(k, c.w(), Some(c.s()), q)), bits(want), "{} {t}", k.name());
            assert_eq!(bits(argmin_sq_dist_ties_dot(k, c.w(), c.s(), Norms32(&norms), q)), bits(want), "{} {t}", k.name());
            let (i, d, _) = winner_dot_screened(k, c.w(), c.s(), &norms, q, false);
            assert_eq!((i, d.to_bits()), bits(want), "{} {t}", k.name());
        }
        // The box update moves the same weights, bit for bit.
        let (mut w0, mut w1) = (c.f.clone(), c.f.clone());
        let (mut s0, mut s1) = (c.s.clone(), c.s.clone());
        let (mut n0, mut n1) = (norms.clone(), norms.clone());
        nudge_box(Kernel::SCALAR, cols(&mut w0), cols(&mut s0), &mut n0, [0.1, -0.2, 0.3, 0.9], 0.25, 3, 20, 9, 11);
        nudge_box(k, cols(&mut w1), cols(&mut s1), &mut n1, [0.1, -0.2, 0.3, 0.9], 0.25, 3, 20, 9, 11);
        assert!(w0.iter().zip(&w1).all(|(a, b)| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())), "{}", k.name());
        assert_eq!(s0, s1, "{}", k.name());
    }
}

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
}

/// Owned f64 columns and their f32 copies, as `Som` keeps them.
struct Cols {
    f: [Vec<f64>; 4],
    s: [Vec<f32>; 4],
    max_abs: f64,
}

impl Cols {
    fn new(f: [Vec<f64>; 4]) -> Cols {
        let s = [0, 1, 2, 3].map(|k| f[k].iter().map(|&v| v as f32).collect());
        let max_abs = f.iter().map(|c| max_abs_finite(c)).fold(0.0, f64::max);
        Cols { f, s, max_abs }
    }
    fn w(&self) -> Weights<'_> {
        Weights { x: &self.f[0], y: &self.f[1], z: &self.f[2], w: &self.f[3] }
    }
    fn s(&self) -> Weights32<'_> {
        Weights32 { x: &self.s[0], y: &self.s[1], z: &self.s[2], w: &self.s[3], max_abs: self.max_abs }
    }
    /// Every kernel, with and without f32 copies, against the scalar one.
    fn check(&self, q: [f64; 4], what: &str) {
        let want = argmin_sq_dist(Kernel::SCALAR, self.w(), q);
        for k in Kernel::available() {
            let got = argmin_sq_dist_screened(k, self.w(), Some(self.s()), q);
            assert_eq!((got.0, got.1.to_bits()), (want.0, want.1.to_bits()), "kernel {} n {} {what} q {q:?}", k.name(), self.f[0].len());
            assert_eq!(argmin_sq_dist(k, self.w(), q).1.to_bits(), want.1.to_bits());
            assert_eq!(argmin_sq_dist(k, self.w(), q).0, want.0);
            let tied = argmin_sq_dist_screened_ties(k, self.w(), Some(self.s()), q);
            assert_eq!((tied.0, tied.1.to_bits()), (want.0, want.1.to_bits()), "ties variant, kernel {} {what}", k.name());
            // The dot-product screen, with the norms as the training
            // keeps them and, as another value within the bound of
            // `Norms32`, the f64 norm rounded.
            let n = self.f[0].len();
            let plain: Vec<f32> = (0..n).map(|i| norm32([0, 1, 2, 3].map(|c| self.s[c][i]))).collect();
            let rounded: Vec<f32> = (0..n).map(|i| [0, 1, 2, 3].iter().map(|&c| self.f[c][i] * self.f[c][i]).sum::<f64>() as f32).collect();
            for norms in [&plain, &rounded] {
                let dot = argmin_sq_dist_ties_dot(k, self.w(), self.s(), Norms32(norms), q);
                assert_eq!((dot.0, dot.1.to_bits()), (want.0, want.1.to_bits()), "dot ties variant, kernel {} {what}", k.name());
            }
        }
    }
}

const SIZES: [usize; 22] = [0, 1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 100, 900, 1001, 1024, 1040, 2100, 10000];

#[test]
fn screen_constants_are_what_they_say() {
    assert_eq!(SCREEN_LIMIT, 2f64.powi(60));
    assert_eq!(SCREEN_M_FLOOR, 2f64.powi(-40));
    assert_eq!(SCREEN_T_PER_M2, 2048.0 * 2f64.powi(-24));
    assert_eq!(SCREEN_ROUND_UP, 1.0 + 2f64.powi(-20));
    assert_eq!(BLOCK % 16, 0);
}

#[test]
fn every_kernel_gives_the_same_answer() {
    let mut s = 7u64;
    for scale in [1.0, 1e-3, 10.0] {
        for n in SIZES {
            let reps = if n >= 2000 { 10 } else { 50 };
            let c = Cols::new([0, 1, 2, 3].map(|_| (0..n).map(|_| scale * lcg(&mut s)).collect()));
            for _ in 0..reps {
                let q = [0, 1, 2, 3].map(|_| scale * lcg(&mut s));
                c.check(q, "random");
                // A query on a weight: distance exactly 0 there.
                if n > 0 {
                    let i = ((lcg(&mut s) + 0.5) * n as f64) as usize % n;
                    c.check([c.f[0][i], c.f[1][i], c.f[2][i], c.f[3][i]], "on a weight");
                }
            }
        }
    }
}

#[test]
fn near_ties_are_resolved_exactly() {
    // Many weights at almost the same distance from q, differing in the
    // last bits, so that f32 cannot tell them apart: the f64 answer must
    // still come out, index and distance.
    let mut s = 11u64;
    for scale in [1.0, 1e-3, 10.0] {
        for n in SIZES {
            let reps = if n >= 2000 { 4 } else { 20 };
            for _ in 0..reps {
                let q = [0, 1, 2, 3].map(|_| scale * lcg(&mut s));
                // Radii far below |q| make the f32 error (~u |q|^2)
                // swamp the differences between the distances.
                let r = scale * [1e-1, 1e-2, 1e-3, 1e-4][(s >> 40) as usize % 4] * (1.0 + lcg(&mut s).abs());
                let base = [0, 1, 2, 3].map(|_| lcg(&mut s));
                let norm = base.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
                let mut f: [Vec<f64>; 4] = Default::default();
                for i in 0..n {
                    let mode = i % 4;
                    for k in 0..4 {
                        let v = match mode {
                            // The same point, nudged by a few ulps.
                            0 | 1 => {
                                let p = q[k] + r * base[k] / norm;
                                let ulps = (lcg(&mut s) * 8.0) as i64;
                                f64::from_bits((p.to_bits() as i64 + ulps) as u64)
                            }
                            // Another point on the sphere of radius r.
                            2 => q[k] + r * if k == i % 4 { 1.0 } else { 0.0 },
                            // Farther away, by a hair.
                            _ => q[k] + r * (1.0 + 1e-12) * base[k] / norm,
                        };
                        f[k].push(v);
                    }
                }
                c_check_with_duplicates(f, q, &mut s);
            }
        }
    }
}

/// Checks `f` as given and with exact duplicates of a random subset.
fn c_check_with_duplicates(mut f: [Vec<f64>; 4], q: [f64; 4], s: &mut u64) {
    Cols::new(f.clone()).check(q, "near ties");
    let n = f[0].len();
    if n >= 2 {
        for _ in 0..n / 3 + 1 {
            let a = ((lcg(s) + 0.5) * n as f64) as usize % n;
            let b = ((lcg(s) + 0.5) * n as f64) as usize % n;
            for c in f.iter_mut() {
                c[b] = c[a];
            }
        }
        Cols::new(f).check(q, "duplicated near ties");
    }
}

#[test]
fn maps_beyond_the_key_range_use_the_blocked_screen() {
    // 2^16 + a bit nodes: more index bits than a key holds, so the f32
    // kernels take their blocked path; random, near-tied and duplicated.
    let mut s = 13u64;
    let n = (1 << 16) + 37;
    let mut f: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
    let q = [0.1, -0.2, 0.05, 0.3];
    for i in (0..n).step_by(97) {
        for k in 0..4 {
            f[k][i] = q[k] + 1e-3 * if k == i % 4 { 1.0 } else { 0.0 };
        }
    }
    for col in f.iter_mut() {
        col[n - 1] = col[5000];
    }
    let c = Cols::new(f);
    assert!(key_bits(n - n % 16) > KEY_BITS_MAX);
    c.check(q, "blocked near ties");
    for _ in 0..10 {
        c.check([0, 1, 2, 3].map(|_| lcg(&mut s)), "blocked random");
    }
}

#[test]
fn twins_that_f32_cannot_tell_apart() {
    // Two weights with the same f32 copy, the later one a few f64 ulps
    // nearer to q, everything else far: the f32 minimum points at the
    // earlier twin, the answer is the later one. Twins in the same SIMD
    // lane (indices 8 or 16 apart, or more) and in different lanes.
    let mut s = 19u64;
    for n in [24usize, 32, 48, 100, 1000, 5000] {
        for gap in [1usize, 8, 16, 32, 48, 13] {
            for first in [0usize, 3, 7, 15] {
                let (a, b) = (first, first + gap);
                if b >= n {
                    continue;
                }
                // q on a 2^-20 grid, offsets exact: the twins' f64
                // differences and f32 roundings are exact or known.
                let q = [0, 1, 2, 3].map(|_| (lcg(&mut s) * 1048576.0).round() / 1048576.0);
                let mut f: [Vec<f64>; 4] = [0, 1, 2, 3].map(|k| (0..n).map(|_| q[k] + 3.0 + lcg(&mut s)).collect());
                for k in 0..4 {
                    let delta = 0.25 * (k as f64 - 1.5);
                    f[k][a] = q[k] + delta;
                    f[k][b] = q[k] + delta * (1.0 - 2f64.powi(-45));
                }
                let c = Cols::new(f);
                assert_eq!(c.s[0][a], c.s[0][b]);
                let want = argmin_sq_dist(Kernel::SCALAR, c.w(), q);
                assert_eq!(want.0, b, "the later twin is nearer");
                c.check(q, "twins");
                // And the mirror: the earlier twin nearer wins on its own.
                let mut f = c.f.clone();
                for col in f.iter_mut() {
                    col.swap(a, b);
                }
                Cols::new(f).check(q, "twins swapped");
            }
        }
    }
}

#[test]
fn keys_order_like_distances() {
    // The key threshold covers every f32 distance within T of the
    // smallest, whatever the index bits and magnitudes.
    let mut s = 17u64;
    for bits in 1..=KEY_BITS_MAX {
        let mask = (1u32 << bits) - 1;
        for _ in 0..3000 {
            let m32 = ((lcg(&mut s) + 0.5) * 10f64.powi((lcg(&mut s) * 70.0) as i32)) as f32;
            let slack = (lcg(&mut s) + 0.5) * 10f64.powi((lcg(&mut s) * 60.0) as i32) + 2f64.powi(-93);
            let idx = ((lcg(&mut s) + 0.5) * mask as f64) as u32 & mask;
            let k_min = (m32.to_bits() & !mask) | idx;
            let tk = key_threshold(k_min, bits, slack32(slack)).unwrap();
            let top = (m32 as f64 + slack) as f32;
            for d in [m32, top, top.next_down(), top.next_up(), m32.next_up()] {
                if d >= m32 && (d as f64) <= m32 as f64 + slack {
                    assert!((d.to_bits() & !mask) | mask <= tk, "bits {bits} m {m32} slack {slack}");
                }
            }
            assert!(k_min <= tk);
        }
    }
    assert_eq!(key_threshold(f32::INFINITY.to_bits(), 4, 1.0), None);
    assert_eq!(key_threshold(f32::NAN.to_bits(), 4, 1.0), None);
}

#[test]
fn ties_go_to_the_lowest_index_in_every_kernel() {
    // Duplicated weights in different lanes and in the scalar tail.
    for n in [5usize, 12, 19, 40, 100, 1030] {
        let x: Vec<f64> = (0..n).map(|i| if i % 3 == 1 { 0.0 } else { 1.0 }).collect();
        let zeros = vec![0.0; n];
        let c = Cols::new([x, zeros.clone(), zeros.clone(), zeros]);
        for k in Kernel::available() {
            let got = argmin_sq_dist_screened(k, c.w(), Some(c.s()), [0.0; 4]);
            assert_eq!(got, (1, 0.0), "kernel {}", k.name());
        }
        c.check([0.3, 0.0, 0.0, 0.0], "ties off the weights");
    }
}

#[test]
fn padding_huge_tiny_and_non_finite_values() {
    let mut s = 3u64;
    for n in [1usize, 16, 33, 112, 1100] {
        let base: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
        // Padded like `Som` does: +inf past the real nodes.
        let padded = base.clone().map(|mut c| {
            c.resize(n.div_ceil(16) * 16 + 16, f64::INFINITY);
            c
        });
        let scaled = |k: f64| base.clone().map(|c| c.into_iter().map(|v| v * k).collect::<Vec<_>>());
        let sets = [padded, scaled(1e18), scaled(1e30), scaled(1e200), scaled(1e-20), scaled(1e-39), scaled(1e-300), scaled(1e-310)];
        let queries = [
            [0.1, -0.2, 0.3, 0.05],
            [f64::NAN, 0.0, 0.0, 0.0],
            [0.0, f64::INFINITY, 0.0, 0.0],
            [0.0, 0.0, f64::NEG_INFINITY, 0.0],
            [1e30, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 2e18],
            [1e-20, -1e-20, 0.0, 1e-39],
            [1e-310, 0.0, -1e-310, 0.0],
            [0.0; 4],
        ];
        for f in sets {
            let c = Cols::new(f);
            for q in queries {
                c.check(q, "extreme");
            }
            for _ in 0..20 {
                let i = ((lcg(&mut s) + 0.5) * n as f64) as usize % n;
                c.check([c.f[0][i], c.f[1][i], c.f[2][i], c.f[3][i]], "extreme, on a weight");
            }
        }
        // All weights infinite, or NaN: nothing wins, (0, inf).
        for v in [f64::INFINITY, f64::NAN] {
            let c = Cols::new([0, 1, 2, 3].map(|_| vec![v; n]));
            c.check([0.0; 4], "all non-finite");
        }
    }
}

#[test]
fn the_error_bound_holds_with_room_to_spare() {
    // The bound E = 129 u M^2 of `screen_slack`, checked on the worst
    // random cases: observed |d32 - d64| stays well inside it.
    let mut s = 5u64;
    let u = 2f64.powi(-24);
    let mut worst = 0.0f64;
    for scale in [1.0, 1e-3, 10.0, 1e12] {
        for _ in 0..200_000 {
            let w = [0, 1, 2, 3].map(|_| 2.0 * scale * lcg(&mut s));
            let q = [0, 1, 2, 3].map(|_| 2.0 * scale * lcg(&mut s));
            let m = w.iter().chain(&q).fold(0.0f64, |a, v| a.max(v.abs()));
            let d64 = scalar(Weights { x: &[w[0]], y: &[w[1]], z: &[w[2]], w: &[w[3]] }, q, 0, (0, f64::INFINITY)).1;
            let t = [0, 1, 2, 3].map(|k| (w[k] as f32) - (q[k] as f32));
            let d32 = t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3];
            worst = worst.max((d32 as f64 - d64).abs() / (u * m * m));
            assert!(screen_slack(m, q).unwrap() >= 2.0 * 129.0 * u * m * m);
        }
    }
    eprintln!("worst observed |d32 - d64| = {worst:.2} u M^2 (bound 129)");
    assert!(worst < 129.0, "observed error {worst} u M^2");
    assert!(worst > 0.5, "the test should see some error ({worst})");
}

#[test]
fn every_kernel_nudges_every_box_shape_as_the_scalar_loop() {
    // Rows of every length around the vector width (the AVX2 update
    // writes a row's last nodes as a block overlapping the one before),
    // strides below the row length and 0 (rows overlapping: each row's
    // update sees the rows before), several start offsets and rates.
    let n = 80;
    let mut seed = 3u64;
    let f = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f64>>());
    let c = Cols::new(f);
    let norms = norms32(c.w());
    for k in Kernel::available() {
        for len in 1..=13 {
            for stride in 0..=14 {
                for rows in 1..=4 {
                    for start in [0, 1, 3, 5] {
                        for lr in [0.25, 1.0] {
                            let run = |k: Kernel| {
                                let (mut w, mut s, mut nm) = (c.f.clone(), c.s.clone(), norms.clone());
                                nudge_box(k, cols(&mut w), cols(&mut s), &mut nm, [0.1, -0.2, 0.3, 0.9], lr, start, stride, rows, len);
                                (
                                    w.map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()),
                                    s,
                                    nm.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                                )
                            };
                            assert!(
                                run(k) == run(Kernel::SCALAR),
                                "{} len {len} stride {stride} rows {rows} start {start} lr {lr}",
                                k.name()
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn nudge_box_moves_exactly_the_box_in_every_kernel() {
    // Boxes of every width (1 to 37, across 16-lane blocks) at every
    // offset; lanes outside the box must keep their bits and the f32
    // copies must be the rounded f64 values.
    let mut s = 11u64;
    let n = 64;
    for len in 1..=37usize {
        for rows in [1usize, 2, 3] {
            let stride = len + (len % 5);
            for start in 0..n {
                if start + (rows - 1) * stride + len > n {
                    break;
                }
                let init: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..n).map(|_| lcg(&mut s)).collect());
                let x = [0, 1, 2, 3].map(|_| lcg(&mut s));
                let lr = [1.0, 0.5, 0.02, 0.37][len % 4];
                let mut want = init.clone();
                for (c, col) in want.iter_mut().enumerate() {
                    for r in 0..rows {
                        for v in &mut col[start + r * stride..start + r * stride + len] {
                            *v = if lr == 1.0 { x[c] } else { *v + lr * (x[c] - *v) };
                        }
                    }
                }
                for k in Kernel::available() {
                    let mut w: [Column<f64>; 4] = init.clone().map(|v| Column::padded(v, n, 0.0));
                    let mut f: [Column<f32>; 4] = init.clone().map(|v| Column::padded(v.iter().map(|&c| c as f32), n, 0.0));
                    let [w0, w1, w2, w3] = &mut w;
                    let [f0, f1, f2, f3] = &mut f;
                    let mut norms = vec![-1.0f32; n];
                    nudge_box(
                        k,
                        [&mut w0[..], &mut w1[..], &mut w2[..], &mut w3[..]],
                        [&mut f0[..], &mut f1[..], &mut f2[..], &mut f3[..]],
                        &mut norms,
                        x,
                        lr,
                        start,
                        stride,
                        rows,
                        len,
                    );
                    for c in 0..4 {
                        let got: Vec<u64> = w[c].iter().map(|v| v.to_bits()).collect();
                        let exp: Vec<u64> = want[c].iter().map(|v| v.to_bits()).collect();
                        assert_eq!(got, exp, "kernel {} len {len} rows {rows} start {start}", k.name());
                        assert!(w[c].iter().zip(f[c].iter()).all(|(a, b)| (*a as f32).to_bits() == b.to_bits()));
                    }
                    // Norms: inside the box, within `Norms32`'s bound
                    // of the f64 norm (M = 1 here); untouched outside.
                    for (i, &v) in norms.iter().enumerate() {
                        let inside = i >= start && (i - start) % stride < len && (i - start) / stride < rows;
                        if inside {
                            let exact: f64 = (0..4).map(|c| w[c][i] * w[c][i]).sum();
                            assert!((v as f64 - exact).abs() <= 24.0 * 2f64.powi(-24), "kernel {} node {i}: {v} vs {exact}", k.name());
                        } else {
                            assert_eq!(v, -1.0, "kernel {} node {i} outside the box", k.name());
                        }
                    }
                }
            }
        }
    }
}

#[test]
#[should_panic(expected = "reaches past")]
fn nudge_box_outside_the_columns_panics() {
    let mut w = [0, 1, 2, 3].map(|_| vec![0.0f64; 16]);
    let mut f = [0, 1, 2, 3].map(|_| vec![0.0f32; 16]);
    let [w0, w1, w2, w3] = &mut w;
    let [f0, f1, f2, f3] = &mut f;
    nudge_box(Kernel::SCALAR, [w0, w1, w2, w3], [f0, f1, f2, f3], &mut [0.0; 16], [0.0; 4], 0.5, 10, 4, 2, 3);
}
