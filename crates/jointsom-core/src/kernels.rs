//! The winner search: the hot loop of training and of every query.
//!
//! `argmin_sq_dist` returns the index of the weight vector nearest to `q`
//! (squared Euclidean distance over four component arrays) and that
//! distance, ties going to the lowest index. It is written three times, for
//! AVX-512, AVX2 and plain scalar code, chosen once at run time by CPU
//! feature detection ([`Kernel::detect`]). All three compute each distance
//! with the same operations in the same order, `((dx*dx + dy*dy) + dz*dz) +
//! dw*dw` with no fused multiply-add, so they return bit-identical results:
//! the choice of kernel changes speed, never answers.

/// Which implementation of the winner search to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Kernel {
    /// The fastest kernel this CPU supports, unless the environment variable
    /// `JOINTSOM_KERNEL` names another available one (`scalar`, `avx2`,
    /// `avx512`), for measurements. Answers are the same either way.
    pub fn detect() -> Kernel {
        let available = Kernel::available();
        if let Some(want) = std::env::var_os("JOINTSOM_KERNEL") {
            if let Some(k) = available.iter().find(|k| std::ffi::OsStr::new(k.name()) == want) {
                return *k;
            }
        }
        *available.last().expect("scalar is always available")
    }

    /// Every kernel this CPU can run (for tests that compare them).
    pub fn available() -> Vec<Kernel> {
        #[allow(unused_mut)]
        let mut v = vec![Kernel::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") {
                v.push(Kernel::Avx2);
            }
            if is_x86_feature_detected!("avx512f") {
                v.push(Kernel::Avx512);
            }
        }
        v
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => "avx512",
        }
    }
}

/// Component arrays of the weights; all four have the same length.
#[derive(Clone, Copy)]
pub struct Weights<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub z: &'a [f64],
    pub w: &'a [f64],
}

/// Index and squared distance of the weight nearest to `q = (qx, qy, qz, qw)`.
/// An empty weight set gives `(0, inf)`.
///
/// # Panics
/// If the four arrays differ in length.
#[inline]
pub fn argmin_sq_dist(kernel: Kernel, w: Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    let n = w.x.len();
    assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
    match kernel {
        Kernel::Scalar => scalar(w, q, 0, (0, f64::INFINITY)),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Kernel::Avx2` is only built when detection found AVX2
        // (or by a caller of `available()`, which checks the same).
        Kernel::Avx2 => unsafe { avx2(w, q) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX-512F.
        Kernel::Avx512 => unsafe { avx512(w, q) },
    }
}

/// Scalar search over `start..n`, continuing from `best` (ties keep the
/// earlier, i.e. lower, index because the comparison is strict).
#[inline(always)]
fn scalar(w: Weights<'_>, q: [f64; 4], start: usize, mut best: (usize, f64)) -> (usize, f64) {
    for i in start..w.x.len() {
        let dx = w.x[i] - q[0];
        let dy = w.y[i] - q[1];
        let dz = w.z[i] - q[2];
        let dw = w.w[i] - q[3];
        let d = dx * dx + dy * dy + dz * dz + dw * dw;
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// Lane minima to one answer: smallest distance, then lowest index.
#[inline(always)]
fn reduce_lanes(d: &[f64], idx: &[i64]) -> (usize, f64) {
    let mut best = (usize::MAX, f64::INFINITY);
    for (&dl, &il) in d.iter().zip(idx) {
        let il = il as usize;
        if dl < best.1 || (dl == best.1 && il < best.0) {
            best = (il, dl);
        }
    }
    if best.0 == usize::MAX {
        best.0 = 0;
    }
    best
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn avx2(w: Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let chunks = n / 4;
    let (qx, qy, qz, qw) = (
        _mm256_set1_pd(q[0]),
        _mm256_set1_pd(q[1]),
        _mm256_set1_pd(q[2]),
        _mm256_set1_pd(q[3]),
    );
    let mut best = _mm256_set1_pd(f64::INFINITY);
    let mut best_idx = _mm256_set1_epi64x(-1);
    let mut idx = _mm256_set_epi64x(3, 2, 1, 0);
    let step = _mm256_set1_epi64x(4);
    for c in 0..chunks {
        let o = c * 4;
        // SAFETY: o + 4 <= n for every chunk; loads are unaligned.
        let dx = _mm256_sub_pd(_mm256_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_pd(_mm256_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_pd(_mm256_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_pd(_mm256_loadu_pd(w.w.as_ptr().add(o)), qw);
        let d = _mm256_add_pd(
            _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                _mm256_mul_pd(dz, dz),
            ),
            _mm256_mul_pd(dw, dw),
        );
        let lt = _mm256_cmp_pd::<_CMP_LT_OQ>(d, best);
        best = _mm256_blendv_pd(best, d, lt);
        best_idx = _mm256_castpd_si256(_mm256_blendv_pd(
            _mm256_castsi256_pd(best_idx),
            _mm256_castsi256_pd(idx),
            lt,
        ));
        idx = _mm256_add_epi64(idx, step);
    }
    let mut d = [0.0f64; 4];
    let mut i = [0i64; 4];
    _mm256_storeu_pd(d.as_mut_ptr(), best);
    _mm256_storeu_si256(i.as_mut_ptr() as *mut __m256i, best_idx);
    let head = reduce_lanes(&d, &i);
    scalar(w, q, chunks * 4, head)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512(w: Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let (qx, qy, qz, qw) = (
        _mm512_set1_pd(q[0]),
        _mm512_set1_pd(q[1]),
        _mm512_set1_pd(q[2]),
        _mm512_set1_pd(q[3]),
    );
    // Squared distances of the 8 weights at offset o, in the common order.
    let dist = |o: usize| {
        // SAFETY: callers keep o + 8 <= n; loads are unaligned.
        let dx = _mm512_sub_pd(_mm512_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_pd(_mm512_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_pd(_mm512_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_pd(_mm512_loadu_pd(w.w.as_ptr().add(o)), qw);
        _mm512_add_pd(
            _mm512_add_pd(
                _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                _mm512_mul_pd(dz, dz),
            ),
            _mm512_mul_pd(dw, dw),
        )
    };
    // Two independent accumulators (even and odd blocks of 8) halve the
    // compare-and-blend dependency chain that bounds this loop.
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(-1);
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    let mut idx0 = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
    let mut idx1 = _mm512_add_epi64(idx0, _mm512_set1_epi64(8));
    let step = _mm512_set1_epi64(16);
    let pairs = n / 16;
    for c in 0..pairs {
        let o = c * 16;
        let d0 = dist(o);
        let d1 = dist(o + 8);
        let m0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d0, b0);
        let m1 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d1, b1);
        b0 = _mm512_mask_blend_pd(m0, b0, d0);
        i0 = _mm512_mask_blend_epi64(m0, i0, idx0);
        b1 = _mm512_mask_blend_pd(m1, b1, d1);
        i1 = _mm512_mask_blend_epi64(m1, i1, idx1);
        idx0 = _mm512_add_epi64(idx0, step);
        idx1 = _mm512_add_epi64(idx1, step);
    }
    let mut done = pairs * 16;
    if n - done >= 8 {
        let d0 = dist(done);
        let m0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d0, b0);
        b0 = _mm512_mask_blend_pd(m0, b0, d0);
        i0 = _mm512_mask_blend_epi64(m0, i0, idx0);
        done += 8;
    }
    // Merge lane by lane: smaller distance, then lower index (-1: unset).
    let lt = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(b1, b0);
    let eq = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b1, b0)
        & _mm512_cmplt_epi64_mask(i1, i0)
        & _mm512_cmpge_epi64_mask(i1, _mm512_setzero_si512());
    let take1 = lt | eq;
    let b = _mm512_mask_blend_pd(take1, b0, b1);
    let i = _mm512_mask_blend_epi64(take1, i0, i1);
    // Across lanes: the minimum, then the lowest index holding it.
    let min = _mm512_reduce_min_pd(b);
    let head = if min < f64::INFINITY {
        let at = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b, _mm512_set1_pd(min));
        (_mm512_mask_reduce_min_epi64(at, i) as usize, min)
    } else {
        (0, f64::INFINITY)
    };
    scalar(w, q, done, head)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    #[test]
    fn every_kernel_gives_the_same_answer() {
        let mut s = 7u64;
        for n in [0usize, 1, 3, 4, 5, 7, 8, 9, 15, 16, 17, 100, 900, 1001] {
            let cols: Vec<Vec<f64>> = (0..4).map(|_| (0..n).map(|_| lcg(&mut s)).collect()).collect();
            let w = Weights { x: &cols[0], y: &cols[1], z: &cols[2], w: &cols[3] };
            for _ in 0..50 {
                let q = [lcg(&mut s), lcg(&mut s), lcg(&mut s), lcg(&mut s)];
                let want = argmin_sq_dist(Kernel::Scalar, w, q);
                for k in Kernel::available() {
                    assert_eq!(argmin_sq_dist(k, w, q), want, "kernel {} n {}", k.name(), n);
                }
            }
        }
    }

    #[test]
    fn ties_go_to_the_lowest_index_in_every_kernel() {
        // Duplicated weights in different lanes and in the scalar tail.
        for n in [5usize, 12, 19, 40] {
            let x: Vec<f64> = (0..n).map(|i| if i % 3 == 1 { 0.0 } else { 1.0 }).collect();
            let zeros = vec![0.0; n];
            let w = Weights { x: &x, y: &zeros, z: &zeros, w: &zeros };
            for k in Kernel::available() {
                assert_eq!(argmin_sq_dist(k, w, [0.0; 4]), (1, 0.0), "kernel {}", k.name());
            }
        }
    }
}
