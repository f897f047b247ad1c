//! The winner search on AVX2 and FMA: the f64 kernel (4 lanes), the keyed
//! and blocked f32 screens (8 lanes) and the dot-product screen for tied
//! maps.

use super::scalar::{exact_at, reduce_lanes, scalar};
use super::{key_bits, key_threshold, slack32, threshold, KeyScratch, Scratch, Weights, Weights32, BLOCK, KEY_BITS_MAX, SCRATCH_KEYS};
use std::mem::MaybeUninit;

/// # Safety
/// The CPU supports AVX2. The four arrays of `w` have one length.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn avx2(w: &Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let (qx, qy, qz, qw) = (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(q[3]));
    // Squared distances of the 4 weights at offset o, in the common order.
    let dist = |o: usize| {
        // SAFETY: callers keep o + 4 <= n; loads are unaligned.
        let dx = _mm256_sub_pd(_mm256_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_pd(_mm256_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_pd(_mm256_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_pd(_mm256_loadu_pd(w.w.as_ptr().add(o)), qw);
        _mm256_add_pd(
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
            _mm256_mul_pd(dw, dw),
        )
    };
    // Two independent accumulators (even and odd blocks of 4), as in the
    // AVX-512 kernel.
    let inf = _mm256_set1_pd(f64::INFINITY);
    let none = _mm256_set1_epi64x(-1);
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    let mut idx0 = _mm256_set_epi64x(3, 2, 1, 0);
    let mut idx1 = _mm256_set_epi64x(7, 6, 5, 4);
    let step = _mm256_set1_epi64x(8);
    let pairs = n / 8;
    for c in 0..pairs {
        let o = c * 8;
        let d0 = dist(o);
        let d1 = dist(o + 4);
        let lt0 = _mm256_cmp_pd::<_CMP_LT_OQ>(d0, b0);
        let lt1 = _mm256_cmp_pd::<_CMP_LT_OQ>(d1, b1);
        b0 = _mm256_blendv_pd(b0, d0, lt0);
        b1 = _mm256_blendv_pd(b1, d1, lt1);
        i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(idx0), lt0));
        i1 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i1), _mm256_castsi256_pd(idx1), lt1));
        idx0 = _mm256_add_epi64(idx0, step);
        idx1 = _mm256_add_epi64(idx1, step);
    }
    let mut done = pairs * 8;
    if n - done >= 4 {
        let d0 = dist(done);
        let lt0 = _mm256_cmp_pd::<_CMP_LT_OQ>(d0, b0);
        b0 = _mm256_blendv_pd(b0, d0, lt0);
        i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(idx0), lt0));
        done += 4;
    }
    let mut d = [0.0f64; 8];
    let mut i = [0i64; 8];
    _mm256_storeu_pd(d.as_mut_ptr(), b0);
    _mm256_storeu_pd(d.as_mut_ptr().add(4), b1);
    _mm256_storeu_si256(i.as_mut_ptr() as *mut __m256i, i0);
    _mm256_storeu_si256(i.as_mut_ptr().add(4) as *mut __m256i, i1);
    let head = reduce_lanes(&d, &i);
    scalar(*w, q, done, head)
}

/// Blocked f32 screen (8 lanes) plus exact f64 verification, for maps too
/// large for keys; `slack` from [`screen_slack`]. Pass 1 stores a block's
/// f32 distances and their minimum, pass 2 measures exactly every node of
/// the block within `slack` of the running minimum.
///
/// # Safety
/// The CPU supports AVX2. The arrays of `w` and `s` all have one length.
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn avx2_f32_blocked(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    let (qx, qy, qz, qw) =
        (_mm256_set1_ps(q[0] as f32), _mm256_set1_ps(q[1] as f32), _mm256_set1_ps(q[2] as f32), _mm256_set1_ps(q[3] as f32));
    let dist = |o: usize| {
        // SAFETY: callers keep o + 8 <= body <= n = s.*.len().
        let dx = _mm256_sub_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_ps(_mm256_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_ps(_mm256_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_ps(_mm256_loadu_ps(s.w.as_ptr().add(o)), qw);
        _mm256_add_ps(
            _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz)),
            _mm256_mul_ps(dw, dw),
        )
    };
    let mut scratch = MaybeUninit::<Scratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let inf = _mm256_set1_ps(f32::INFINITY);
    let mut m32 = f32::INFINITY;
    let mut best = (0usize, f64::INFINITY);
    let mut start = 0;
    while start < body {
        let end = (start + BLOCK).min(body);
        // Pass 1: f32 distances to the scratch, and their minimum. `min_ps`
        // returns its second operand when either is NaN, so the running
        // minimum never becomes NaN.
        let (mut a0, mut a1) = (inf, inf);
        let mut o = start;
        while o + 16 <= end {
            let d0 = dist(o);
            let d1 = dist(o + 8);
            _mm256_storeu_ps(sp.add(o - start), d0);
            _mm256_storeu_ps(sp.add(o - start + 8), d1);
            a0 = _mm256_min_ps(d0, a0);
            a1 = _mm256_min_ps(d1, a1);
            o += 16;
        }
        if o < end {
            let d0 = dist(o);
            _mm256_storeu_ps(sp.add(o - start), d0);
            a0 = _mm256_min_ps(d0, a0);
        }
        let a = _mm256_min_ps(a0, a1);
        let h = _mm_min_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps::<1>(a));
        let h = _mm_min_ps(h, _mm_movehl_ps(h, h));
        let h = _mm_min_ss(h, _mm_shuffle_ps::<1>(h, h));
        let bm = _mm_cvtss_f32(h);
        if bm < m32 {
            m32 = bm;
        }
        // Pass 2: exact f64 distances of the candidates, in index order.
        let t = _mm256_set1_ps(threshold(m32, slack));
        let mut o = start;
        while o < end {
            let d = _mm256_loadu_ps(sp.add(o - start));
            let mut k = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(d, t)) as u32;
            while k != 0 {
                let i = o + k.trailing_zeros() as usize;
                let e = exact_at(w, q, i);
                if e < best.1 {
                    best = (i, e);
                }
                k &= k - 1;
            }
            o += 8;
        }
        start = end;
    }
    // The unscreened tail (fewer than 8 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// f32 screen (8 lanes of keys) plus exact f64 verification; `slack` from
/// [`screen_slack`]. One pass keeps, per lane, the two smallest keys (see
/// [`key_threshold`]): when only one key in all lanes is under the
/// threshold, its index is the answer without a second pass. Otherwise the
/// keys are recomputed and every node under the threshold is measured
/// exactly.
///
/// # Safety
/// The CPU supports AVX2. The arrays of `w` and `s` all have one length.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn avx2_f32(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    if body == 0 {
        return scalar(*w, q, 0, (0, f64::INFINITY));
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return avx2_f32_blocked(w, s, q, slack);
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let (qx, qy, qz, qw) =
        (_mm256_set1_ps(q[0] as f32), _mm256_set1_ps(q[1] as f32), _mm256_set1_ps(q[2] as f32), _mm256_set1_ps(q[3] as f32));
    let keep = _mm256_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m256i| {
        // SAFETY: callers keep o + 8 <= body <= n = s.*.len().
        let dx = _mm256_sub_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm256_sub_ps(_mm256_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm256_sub_ps(_mm256_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm256_sub_ps(_mm256_loadu_ps(s.w.as_ptr().add(o)), qw);
        let d = _mm256_add_ps(
            _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz)),
            _mm256_mul_ps(dw, dw),
        );
        _mm256_or_si256(_mm256_and_si256(_mm256_castps_si256(d), keep), idx)
    };
    let iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let step = _mm256_set1_epi32(8);
    let mut idx = iota;
    let mut m1 = _mm256_set1_epi32(-1);
    let mut m2 = m1;
    // Keys go to the scratch too (if they fit) for the slow path.
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    let mut o = 0;
    while o < body {
        let k = key(o, idx);
        if keep_keys {
            _mm256_store_si256(sp.add(o).cast(), k);
        }
        m2 = _mm256_min_epu32(m2, _mm256_max_epu32(m1, k));
        m1 = _mm256_min_epu32(m1, k);
        idx = _mm256_add_epi32(idx, step);
        o += 8;
    }
    let v = _mm_min_epu32(_mm256_castsi256_si128(m1), _mm256_extracti128_si256::<1>(m1));
    let v = _mm_min_epu32(v, _mm_shuffle_epi32::<0x4E>(v));
    let v = _mm_min_epu32(v, _mm_shuffle_epi32::<0xB1>(v));
    let k_min = _mm_cvtsi128_si32(v) as u32;
    let Some(tk) = key_threshold(k_min, bits, t32) else {
        return avx2(w, q);
    };
    let tkv = _mm256_set1_epi32(tk as i32);
    // Unsigned a <= t as min(a, t) == a.
    let le = |a: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_min_epu32(a, tkv), a))) as u32;
    let best = if le(m2) == 0 && le(m1).count_ones() == 1 {
        let j = (k_min & mask) as usize;
        (j, exact_at(w, q, j))
    } else {
        // Exact f64 distances of the candidates, 4 lanes at a time, as the
        // f64 kernel keeps them (lane-wise best, then lowest index).
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(q[3]));
        let dist = |o: usize| {
            // SAFETY: o + 4 <= body <= n.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(w.x.as_ptr().add(o)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(w.y.as_ptr().add(o)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(w.z.as_ptr().add(o)), qz);
            let dw = _mm256_sub_pd(_mm256_loadu_pd(w.w.as_ptr().add(o)), qw);
            _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
                _mm256_mul_pd(dw, dw),
            )
        };
        let lane_bits = _mm256_setr_epi64x(1, 2, 4, 8);
        // Lanes whose bit is set in `c` (low 4 bits), as an f64 mask.
        let lanes = |c: u32| {
            let b = _mm256_and_si256(_mm256_set1_epi64x(c as i64), lane_bits);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(b, lane_bits))
        };
        let inf = _mm256_set1_pd(f64::INFINITY);
        let none = _mm256_set1_epi64x(-1);
        let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
        let iota4 = _mm256_setr_epi64x(0, 1, 2, 3);
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = if keep_keys { _mm256_load_si256(sp.add(o).cast()) } else { key(o, idx) };
            let c = le(k);
            if c & 0xF != 0 {
                let d = dist(o);
                let lt = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, b0), lanes(c));
                b0 = _mm256_blendv_pd(b0, d, lt);
                let at = _mm256_add_epi64(iota4, _mm256_set1_epi64x(o as i64));
                i0 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i0), _mm256_castsi256_pd(at), lt));
            }
            if c >> 4 != 0 {
                let d = dist(o + 4);
                let lt = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d, b1), lanes(c >> 4));
                b1 = _mm256_blendv_pd(b1, d, lt);
                let at = _mm256_add_epi64(iota4, _mm256_set1_epi64x(o as i64 + 4));
                i1 = _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(i1), _mm256_castsi256_pd(at), lt));
            }
            idx = _mm256_add_epi32(idx, step);
            o += 8;
        }
        let mut d = [0.0f64; 8];
        let mut i = [0i64; 8];
        _mm256_storeu_pd(d.as_mut_ptr(), b0);
        _mm256_storeu_pd(d.as_mut_ptr().add(4), b1);
        _mm256_storeu_si256(i.as_mut_ptr() as *mut __m256i, i0);
        _mm256_storeu_si256(i.as_mut_ptr().add(4) as *mut __m256i, i1);
        reduce_lanes(&d, &i)
    };
    // The unscreened tail (fewer than 8 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// [`avx512_ties_dot`] on AVX2 (8 lanes of f32 keys, the same fused
/// multiply-adds, so the same error bound); the candidates' exact f64
/// distances in index order, then the tail (`n % 8` nodes) exactly.
///
/// # Safety
/// The CPU supports AVX2 and FMA. The arrays of `w` and `s` and `norms` have
/// one length `n`, with `8 <= n - n % 8 <= SCRATCH_KEYS`.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn avx2_ties_dot(w: &Weights<'_>, s: &Weights32<'_>, norms: &[f32], q: [f64; 4], slack: f64) -> Option<(usize, f64)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 8;
    debug_assert!((8..=SCRATCH_KEYS).contains(&body));
    let m2q = q.map(|c| _mm256_set1_ps(-2.0 * c as f32));
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let key = |o: usize| {
        // SAFETY: callers keep o + 8 <= body <= n, every array's length;
        // the scratch holds SCRATCH_KEYS >= body keys.
        let k = _mm256_fmadd_ps(
            _mm256_loadu_ps(s.w.as_ptr().add(o)),
            m2q[3],
            _mm256_fmadd_ps(
                _mm256_loadu_ps(s.z.as_ptr().add(o)),
                m2q[2],
                _mm256_fmadd_ps(
                    _mm256_loadu_ps(s.y.as_ptr().add(o)),
                    m2q[1],
                    _mm256_fmadd_ps(_mm256_loadu_ps(s.x.as_ptr().add(o)), m2q[0], _mm256_loadu_ps(norms.as_ptr().add(o))),
                ),
            ),
        );
        _mm256_store_ps(sp.add(o), k);
        k
    };
    // NaN keys (padding) never lower a minimum (min_ps gives its second
    // operand); four running minima for throughput.
    let mut m = [_mm256_set1_ps(f32::INFINITY); 4];
    let mut o = 0;
    while o + 32 <= body {
        for (j, mj) in m.iter_mut().enumerate() {
            *mj = _mm256_min_ps(key(o + 8 * j), *mj);
        }
        o += 32;
    }
    while o < body {
        m[0] = _mm256_min_ps(key(o), m[0]);
        o += 8;
    }
    let m1 = _mm256_min_ps(_mm256_min_ps(m[0], m[1]), _mm256_min_ps(m[2], m[3]));
    let m1 = _mm_min_ps(_mm256_castps256_ps128(m1), _mm256_extractf128_ps::<1>(m1));
    let m1 = _mm_min_ps(m1, _mm_movehl_ps(m1, m1));
    let k_min = _mm_cvtss_f32(_mm_min_ss(m1, _mm_shuffle_ps::<1>(m1, m1)));
    if !k_min.is_finite() {
        return None;
    }
    // Candidates: key <= k_min + T, the sum in f64 rounded up to f32.
    let t = k_min as f64 + slack;
    let mut t32 = t as f32;
    if (t32 as f64) < t {
        t32 = t32.next_up();
    }
    let tv = _mm256_set1_ps(t32);
    let mut best = (0usize, f64::INFINITY);
    let mut o = 0;
    while o < body {
        // SAFETY: keys 0..body were stored above (aligned: the scratch is
        // 64-byte aligned, o a multiple of 8).
        let mut c = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_load_ps(sp.add(o)), tv)) as u32;
        while c != 0 {
            let i = o + c.trailing_zeros() as usize;
            let e = exact_at(w, q, i);
            if e < best.1 {
                best = (i, e);
            }
            c &= c - 1;
        }
        o += 8;
    }
    Some(scalar(*w, q, body, best))
}
