//! The winner search on AVX-512F: the f64 kernel (8 lanes), the keyed and
//! blocked f32 screens (16 lanes), the dot-product screens for tied maps and
//! for one-pass queries of both signs.

use super::scalar::{exact_at, scalar};
use super::{key_bits, key_threshold, slack32, threshold, KeyScratch, Scratch, Weights, Weights32, BLOCK, KEY_BITS_MAX, SCRATCH_KEYS};
use std::mem::MaybeUninit;

/// # Safety
/// The CPU supports AVX-512F. The four arrays of `w` have one length.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn avx512(w: &Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let (qx, qy, qz, qw) = (_mm512_set1_pd(q[0]), _mm512_set1_pd(q[1]), _mm512_set1_pd(q[2]), _mm512_set1_pd(q[3]));
    // Squared distances of the 8 weights at offset o, in the common order.
    let dist = |o: usize| {
        // SAFETY: callers keep o + 8 <= n; loads are unaligned.
        let dx = _mm512_sub_pd(_mm512_loadu_pd(w.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_pd(_mm512_loadu_pd(w.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_pd(_mm512_loadu_pd(w.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_pd(_mm512_loadu_pd(w.w.as_ptr().add(o)), qw);
        _mm512_add_pd(
            _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)),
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
    let eq =
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b1, b0) & _mm512_cmplt_epi64_mask(i1, i0) & _mm512_cmpge_epi64_mask(i1, _mm512_setzero_si512());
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
    scalar(*w, q, done, head)
}

/// Blocked f32 screen (16 lanes) plus exact f64 verification, as
/// [`avx2_f32_blocked`].
///
/// # Safety
/// The CPU supports AVX-512F. The arrays of `w` and `s` all have one length.
#[target_feature(enable = "avx512f")]
#[inline(never)]
unsafe fn avx512_f32_blocked(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    let (qx, qy, qz, qw) =
        (_mm512_set1_ps(q[0] as f32), _mm512_set1_ps(q[1] as f32), _mm512_set1_ps(q[2] as f32), _mm512_set1_ps(q[3] as f32));
    let dist = |o: usize| {
        // SAFETY: callers keep o + 16 <= body <= n = s.*.len().
        let dx = _mm512_sub_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_ps(_mm512_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw);
        _mm512_add_ps(
            _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)), _mm512_mul_ps(dz, dz)),
            _mm512_mul_ps(dw, dw),
        )
    };
    let mut scratch = MaybeUninit::<Scratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let inf = _mm512_set1_ps(f32::INFINITY);
    let mut m32 = f32::INFINITY;
    let mut best = (0usize, f64::INFINITY);
    let mut start = 0;
    while start < body {
        let end = (start + BLOCK).min(body);
        // Pass 1: f32 distances to the scratch, and their minimum (NaN-safe
        // operand order as in the AVX2 version).
        let (mut a0, mut a1) = (inf, inf);
        let mut o = start;
        while o + 32 <= end {
            let d0 = dist(o);
            let d1 = dist(o + 16);
            _mm512_storeu_ps(sp.add(o - start), d0);
            _mm512_storeu_ps(sp.add(o - start + 16), d1);
            a0 = _mm512_min_ps(d0, a0);
            a1 = _mm512_min_ps(d1, a1);
            o += 32;
        }
        if o < end {
            let d0 = dist(o);
            _mm512_storeu_ps(sp.add(o - start), d0);
            a0 = _mm512_min_ps(d0, a0);
        }
        let bm = _mm512_reduce_min_ps(_mm512_min_ps(a0, a1));
        if bm < m32 {
            m32 = bm;
        }
        // Pass 2: exact f64 distances of the candidates, in index order.
        let t = _mm512_set1_ps(threshold(m32, slack));
        let mut o = start;
        while o < end {
            let d = _mm512_loadu_ps(sp.add(o - start));
            let mut k = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(d, t) as u32;
            while k != 0 {
                let i = o + k.trailing_zeros() as usize;
                let e = exact_at(w, q, i);
                if e < best.1 {
                    best = (i, e);
                }
                k &= k - 1;
            }
            o += 16;
        }
        start = end;
    }
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// f32 screen (16 lanes of keys) plus exact f64 verification, as
/// [`avx2_f32`]; the slow path verifies candidates 8 at a time in f64.
///
/// # Safety
/// The CPU supports AVX-512F. The arrays of `w` and `s` all have one length
/// `n`; with `TIES`, also `16 <= n - n % 16 <= SCRATCH_KEYS`.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn avx512_f32<const TIES: bool>(w: &Weights<'_>, s: &Weights32<'_>, q: [f64; 4], slack: f64) -> (usize, f64) {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    if body == 0 {
        return scalar(*w, q, 0, (0, f64::INFINITY));
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return avx512_f32_blocked(w, s, q, slack);
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let (qx, qy, qz, qw) =
        (_mm512_set1_ps(q[0] as f32), _mm512_set1_ps(q[1] as f32), _mm512_set1_ps(q[2] as f32), _mm512_set1_ps(q[3] as f32));
    let keep = _mm512_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m512i| {
        // SAFETY: callers keep o + 16 <= body <= n = s.*.len().
        let dx = _mm512_sub_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), qx);
        let dy = _mm512_sub_ps(_mm512_loadu_ps(s.y.as_ptr().add(o)), qy);
        let dz = _mm512_sub_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz);
        let dw = _mm512_sub_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw);
        // Fused: each square is added with one rounding instead of two,
        // so the error stays inside the bound of `screen_slack`.
        let d = _mm512_fmadd_ps(dw, dw, _mm512_fmadd_ps(dz, dz, _mm512_fmadd_ps(dy, dy, _mm512_mul_ps(dx, dx))));
        if TIES {
            // Keys are the bare f32 bits (ordered like the values, d >= 0):
            // the candidate list below finds the indices.
            _mm512_castps_si512(d)
        } else {
            // (d & keep) | idx
            _mm512_ternarylogic_epi32::<0xEA>(_mm512_castps_si512(d), keep, idx)
        }
    };
    let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = _mm512_set1_epi32(16);
    let mut idx = iota;
    let mut m1 = _mm512_set1_epi32(-1);
    let mut m2 = m1;
    // Keys go to the scratch too (if they fit) for the slow path.
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    // The bare keys of TIES need the scratch (the caller checks).
    debug_assert!(!TIES || keep_keys);
    let mut o = 0;
    // Two copies of the loop, so the scratch test is not in the loop.
    if keep_keys {
        while o < body {
            let k = key(o, idx);
            _mm512_store_si512(sp.add(o).cast(), k);
            if !TIES {
                m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            }
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    } else {
        while o < body {
            let k = key(o, idx);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    // Smallest key, broadcast by a butterfly of 1-cycle integer minima.
    let v = _mm512_min_epu32(m1, _mm512_shuffle_i32x4::<0x4E>(m1, m1));
    let v = _mm512_min_epu32(v, _mm512_shuffle_i32x4::<0xB1>(v, v));
    let v = _mm512_min_epu32(v, _mm512_shuffle_epi32::<0x4E>(v));
    let v = _mm512_min_epu32(v, _mm512_shuffle_epi32::<0xB1>(v));
    let k_min = _mm_cvtsi128_si32(_mm512_castsi512_si128(v)) as u32;
    let tk = if TIES {
        // Candidates: d32 <= m32 + T, the sum rounded and moved one ulp up.
        if k_min >= f32::INFINITY.to_bits() {
            None
        } else {
            Some((f32::from_bits(k_min) + t32).to_bits() + 1)
        }
    } else {
        key_threshold(k_min, bits, t32)
    };
    let Some(tk) = tk else {
        return avx512(w, q);
    };
    let tkv = _mm512_set1_epi32(tk as i32);
    // With TIES (and the scratch in use) m2 was not kept: the candidate
    // list below decides, one candidate or many.
    let single =
        if TIES && keep_keys { false } else { _mm512_cmple_epu32_mask(m2, tkv) == 0 && _mm512_cmple_epu32_mask(m1, tkv).count_ones() == 1 };
    let best = if single {
        let j = (k_min & mask) as usize;
        (j, exact_at(w, q, j))
    } else {
        // Exact f64 distances of the candidates, 8 lanes at a time, as the
        // f64 kernel keeps them (lane-wise best, then lowest index).
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q[0]), _mm512_set1_pd(q[1]), _mm512_set1_pd(q[2]), _mm512_set1_pd(q[3]));
        let qv = [qx, qy, qz, qw];
        let inf = _mm512_set1_pd(f64::INFINITY);
        let none = _mm512_set1_epi64(-1);
        let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
        if keep_keys {
            // Each block's candidate lanes, one mask store per block
            // (which blocks hold candidates is data-dependent and
            // mispredicted often, ties spanning lattice patches), then the
            // exact distances of the candidate halves only.
            let mut masks = MaybeUninit::<BlockMasks>::uninit();
            let mp = masks.as_mut_ptr().cast::<u16>();
            let blocks = body / 16;
            if blocks > 0 {
                // SAFETY: the last group of 16 masks lies inside the
                // struct (blocks <= SCRATCH_KEYS / 16), 32-byte aligned.
                _mm256_store_si256(mp.add((blocks - 1) / 16 * 16).cast(), _mm256_setzero_si256());
            }
            let mut o = 0;
            while o < body {
                // SAFETY: o / 16 < blocks.
                mp.add(o / 16).write(_mm512_cmple_epu32_mask(_mm512_load_si512(sp.add(o).cast()), tkv));
                o += 16;
            }
            // SAFETY: masks 0..blocks written, the rest of their group
            // zeroed; 16 * blocks = body <= n.
            return verify_masked(w, q, &*masks.as_ptr(), blocks);
        }
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = key(o, idx);
            let c = _mm512_cmple_epu32_mask(k, tkv);
            if c != 0 {
                let (lo, hi) = (c as u8, (c >> 8) as u8);
                // SAFETY: o + 16 <= body <= n.
                if lo != 0 {
                    fold8(&mut b0, &mut i0, exact8(w, qv, o), lo, o);
                }
                if hi != 0 {
                    fold8(&mut b1, &mut i1, exact8(w, qv, o + 8), hi, o + 8);
                }
            }
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
        merge_two_avx512(b0, b1, i0, i1)
    };
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    scalar(*w, q, body, best)
}

/// The body of [`argmin_sq_dist_ties_dot`]; `None` when no key is finite.
///
/// # Safety
/// The CPU supports AVX-512F. The arrays of `w` and `s` and `norms` have one
/// length `n`, with `16 <= n - n % 16 <= SCRATCH_KEYS`.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn avx512_ties_dot(w: &Weights<'_>, s: &Weights32<'_>, norms: &[f32], q: [f64; 4], slack: f64) -> Option<(usize, f64)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    debug_assert!((16..=SCRATCH_KEYS).contains(&body));
    // -2 q, rounded to f32 (the doubling is exact).
    let m2q = q.map(|c| _mm512_set1_ps(-2.0 * c as f32));
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<f32>();
    let key = |o: usize| {
        // SAFETY: callers keep o + 16 <= body <= n, every array's length;
        // the scratch holds SCRATCH_KEYS >= body keys.
        let k = _mm512_fmadd_ps(
            _mm512_loadu_ps(s.w.as_ptr().add(o)),
            m2q[3],
            _mm512_fmadd_ps(
                _mm512_loadu_ps(s.z.as_ptr().add(o)),
                m2q[2],
                _mm512_fmadd_ps(
                    _mm512_loadu_ps(s.y.as_ptr().add(o)),
                    m2q[1],
                    _mm512_fmadd_ps(_mm512_loadu_ps(s.x.as_ptr().add(o)), m2q[0], _mm512_loadu_ps(norms.as_ptr().add(o))),
                ),
            ),
        );
        _mm512_store_ps(sp.add(o), k);
        k
    };
    // min_ps gives its second operand when either is NaN: NaN keys
    // (padding) never lower a minimum. Four running minima, because
    // min_ps takes four cycles and one chain would be the loop's bound.
    let mut m = [_mm512_set1_ps(f32::INFINITY); 4];
    let mut o = 0;
    while o + 64 <= body {
        for (j, mj) in m.iter_mut().enumerate() {
            *mj = _mm512_min_ps(key(o + 16 * j), *mj);
        }
        o += 64;
    }
    while o < body {
        m[0] = _mm512_min_ps(key(o), m[0]);
        o += 16;
    }
    let m1 = _mm512_min_ps(_mm512_min_ps(m[0], m[1]), _mm512_min_ps(m[2], m[3]));
    let k_min = _mm512_reduce_min_ps(m1);
    if !k_min.is_finite() {
        return None;
    }
    // Candidates: key <= k_min + T, the sum in f64 rounded up to f32.
    let t = k_min as f64 + slack;
    let mut t32 = t as f32;
    if (t32 as f64) < t {
        t32 = t32.next_up();
    }
    let tv = _mm512_set1_ps(t32);
    // Each block's candidate lanes, one mask store per block (no branch,
    // no count), the last group of 16 masks zeroed first so that it can be
    // read whole; then the exact distances of the candidate halves only.
    let mut masks = MaybeUninit::<BlockMasks>::uninit();
    let mp = masks.as_mut_ptr().cast::<u16>();
    let blocks = body / 16;
    // SAFETY: blocks <= SCRATCH_KEYS / 16, a multiple of 16, so the last
    // group starts at or below SCRATCH_KEYS / 16 - 16.
    _mm256_store_si256(mp.add((blocks - 1) / 16 * 16).cast(), _mm256_setzero_si256());
    let mut o = 0;
    while o < body {
        let c = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(_mm512_load_ps(sp.add(o)), tv);
        // SAFETY: o / 16 < blocks.
        mp.add(o / 16).write(c);
        o += 16;
    }
    // SAFETY: masks 0..blocks were written above, the rest of their group
    // zeroed; body = 16 * blocks <= n.
    Some(verify_masked(w, q, &*masks.as_ptr(), blocks))
}

/// Per block of 16 nodes, the lanes a screen kept as candidates.
#[repr(C, align(64))]
struct BlockMasks([u16; SCRATCH_KEYS / 16]);

/// The exact winner among the candidate lanes of `masks` (blocks
/// `0..blocks`; the rest of the last group of 16 masks zero), kept as the
/// f64 kernel keeps them (lane-wise best, then lowest index), then the
/// scalar tail from `16 * blocks`. Only the halves of a block (8 nodes,
/// one f64 vector) that hold a candidate are measured: about 8 halves per
/// presentation in training with learning rate 1, against 14 for whole
/// blocks. The halves are found from bitmaps (one bit per block for its
/// low and for its high half) built 16 blocks at a time, so there is no
/// branch per block.
///
/// # Safety
/// The CPU supports AVX-512F. `16 * blocks <=` the length of `w`'s arrays,
/// `blocks <= SCRATCH_KEYS / 16`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn verify_masked(w: &Weights<'_>, q: [f64; 4], masks: &BlockMasks, blocks: usize) -> (usize, f64) {
    use std::arch::x86_64::*;
    const WORDS: usize = SCRATCH_KEYS / 16 / 64;
    let (mut lo, mut hi) = ([0u64; WORDS], [0u64; WORDS]);
    let groups = blocks.div_ceil(16);
    let (low8, high8) = (_mm512_set1_epi32(0x00FF), _mm512_set1_epi32(0xFF00));
    for g in 0..groups {
        // SAFETY: group g < groups lies inside the masks (written or
        // zeroed by the caller); 32-byte aligned (64-byte struct, 32-byte
        // groups).
        let v = _mm512_cvtepu16_epi32(_mm256_load_si256(masks.0.as_ptr().add(16 * g).cast()));
        lo[g / 4] |= u64::from(_mm512_test_epi32_mask(v, low8)) << (16 * (g % 4));
        hi[g / 4] |= u64::from(_mm512_test_epi32_mask(v, high8)) << (16 * (g % 4));
    }
    let qv = q.map(|c| _mm512_set1_pd(c));
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(-1);
    // Low halves into (b0, i0), high halves into (b1, i1), each in
    // increasing node order: lane-wise the smallest distance, then the
    // lowest index.
    let (mut b0, mut b1, mut i0, mut i1) = (inf, inf, none, none);
    for word in 0..groups.div_ceil(4) {
        let mut bits = lo[word];
        while bits != 0 {
            let b = 64 * word + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let o = 16 * b;
            // SAFETY: o + 8 <= 16 * blocks <= n (the caller's promise).
            fold8(&mut b0, &mut i0, exact8(w, qv, o), masks.0[b] as u8, o);
        }
        let mut bits = hi[word];
        while bits != 0 {
            let b = 64 * word + bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let o = 16 * b + 8;
            // SAFETY: as above.
            fold8(&mut b1, &mut i1, exact8(w, qv, o), (masks.0[b] >> 8) as u8, o);
        }
    }
    scalar(*w, q, 16 * blocks, merge_two_avx512(b0, b1, i0, i1))
}

/// Exact f64 squared distances from `q` (broadcast in `qv`) to nodes
/// `o..o + 8`, in the scalar loop's order of operations (no fused
/// multiply-add), so bit for bit its distances.
///
/// # Safety
/// The CPU supports AVX-512F. `o + 8 <=` the length of every array of `w`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn exact8(w: &Weights<'_>, qv: [std::arch::x86_64::__m512d; 4], o: usize) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::*;
    let dx = _mm512_sub_pd(_mm512_loadu_pd(w.x.as_ptr().add(o)), qv[0]);
    let dy = _mm512_sub_pd(_mm512_loadu_pd(w.y.as_ptr().add(o)), qv[1]);
    let dz = _mm512_sub_pd(_mm512_loadu_pd(w.z.as_ptr().add(o)), qv[2]);
    let dw = _mm512_sub_pd(_mm512_loadu_pd(w.w.as_ptr().add(o)), qv[3]);
    _mm512_add_pd(_mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)), _mm512_mul_pd(dw, dw))
}

/// Folds the lanes `mask` of `d` (nodes `o..o + 8`) into a lane-wise
/// `(best, index)` accumulator: only a strictly smaller distance replaces,
/// so with nodes folded in increasing order ties keep the lower index.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn fold8(
    best: &mut std::arch::x86_64::__m512d,
    index: &mut std::arch::x86_64::__m512i,
    d: std::arch::x86_64::__m512d,
    mask: u8,
    o: usize,
) {
    use std::arch::x86_64::*;
    let lt = _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(mask, d, *best);
    *best = _mm512_mask_blend_pd(lt, *best, d);
    *index = _mm512_mask_blend_epi64(lt, *index, _mm512_add_epi64(_mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0), _mm512_set1_epi64(o as i64)));
}

/// Two lane-wise (distance, index) accumulators to one answer: the
/// smallest distance, then the lowest index; `(0, inf)` if none is set.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_two_avx512(
    b0: std::arch::x86_64::__m512d,
    b1: std::arch::x86_64::__m512d,
    i0: std::arch::x86_64::__m512i,
    i1: std::arch::x86_64::__m512i,
) -> (usize, f64) {
    use std::arch::x86_64::*;
    // Lane by lane: smaller distance, then lower index (-1: unset).
    let lt = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(b1, b0);
    let eq =
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b1, b0) & _mm512_cmplt_epi64_mask(i1, i0) & _mm512_cmpge_epi64_mask(i1, _mm512_setzero_si512());
    let take1 = lt | eq;
    let b = _mm512_mask_blend_pd(take1, b0, b1);
    let i = _mm512_mask_blend_epi64(take1, i0, i1);
    // Across lanes: the minimum, then the lowest index holding it.
    let min = _mm512_reduce_min_pd(b);
    if min < f64::INFINITY {
        let at = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(b, _mm512_set1_pd(min));
        (_mm512_mask_reduce_min_epi64(at, i) as usize, min)
    } else {
        (0, f64::INFINITY)
    }
}

/// The body of [`winner_dot_screened`] on AVX-512: `None` when the map is
/// too large for the keys or every key is infinite/NaN (the caller then
/// searches without the screen).
///
/// # Safety
/// The CPU supports AVX-512F. The arrays of `w` and `s` and `norms` have one
/// length `n`, with `n - n % 16 <= SCRATCH_KEYS`.
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn avx512_dot(
    w: &Weights<'_>,
    s: &Weights32<'_>,
    norms: &[f32],
    q: [f64; 4],
    slack: f64,
    nearest: bool,
) -> Option<(usize, f64, bool)> {
    use std::arch::x86_64::*;
    let n = w.x.len();
    let body = n - n % 16;
    if body == 0 {
        return None;
    }
    let bits = key_bits(body);
    if bits > KEY_BITS_MAX {
        return None;
    }
    let mask = (1u32 << bits) - 1;
    let t32 = slack32(slack);
    let q32 = [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32];
    let qq = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) as f32;
    let (qx, qy, qz, qw) = (_mm512_set1_ps(q32[0]), _mm512_set1_ps(q32[1]), _mm512_set1_ps(q32[2]), _mm512_set1_ps(q32[3]));
    let qqv = _mm512_set1_ps(qq);
    let minus2 = _mm512_set1_ps(-2.0);
    let zero = _mm512_setzero_ps();
    let abs_mask = _mm512_set1_epi32(0x7FFF_FFFF);
    let keep = _mm512_set1_epi32(!mask as i32);
    let key = |o: usize, idx: __m512i| {
        // SAFETY: callers keep o + 16 <= body <= n = every array's length.
        let dot = _mm512_fmadd_ps(
            _mm512_loadu_ps(s.x.as_ptr().add(o)),
            qx,
            _mm512_fmadd_ps(
                _mm512_loadu_ps(s.y.as_ptr().add(o)),
                qy,
                _mm512_fmadd_ps(_mm512_loadu_ps(s.z.as_ptr().add(o)), qz, _mm512_mul_ps(_mm512_loadu_ps(s.w.as_ptr().add(o)), qw)),
            ),
        );
        let dot = if nearest { _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(dot), abs_mask)) } else { dot };
        let nq = _mm512_add_ps(_mm512_loadu_ps(norms.as_ptr().add(o)), qqv);
        // max(0, v): NaN (padding) stays NaN, negatives become +0.
        let v = _mm512_max_ps(zero, _mm512_fmadd_ps(minus2, dot, nq));
        _mm512_ternarylogic_epi32::<0xEA>(_mm512_castps_si512(v), keep, idx)
    };
    let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = _mm512_set1_epi32(16);
    let mut idx = iota;
    let mut m1 = _mm512_set1_epi32(-1);
    let mut m2 = m1;
    let mut scratch = MaybeUninit::<KeyScratch>::uninit();
    let sp = scratch.as_mut_ptr().cast::<u32>();
    let keep_keys = body <= SCRATCH_KEYS;
    let mut o = 0;
    // Two copies of the loop, so the scratch test is not in the loop.
    if keep_keys {
        while o < body {
            let k = key(o, idx);
            _mm512_store_si512(sp.add(o).cast(), k);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    } else {
        while o < body {
            let k = key(o, idx);
            m2 = _mm512_min_epu32(m2, _mm512_max_epu32(m1, k));
            m1 = _mm512_min_epu32(m1, k);
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    let k_min = _mm512_reduce_min_epu32(m1);
    let tk = key_threshold(k_min, bits, t32)?;
    let tkv = _mm512_set1_epi32(tk as i32);
    let neg = [-q[0], -q[1], -q[2], -q[3]];
    // Best (distance, index) per sign over the candidates, in index order.
    let mut best_p = (0usize, f64::INFINITY);
    let mut best_n = (0usize, f64::INFINITY);
    let mut visit = |i: usize| {
        let d = exact_at(w, q, i);
        if d < best_p.1 {
            best_p = (i, d);
        }
        if nearest {
            let e = exact_at(w, neg, i);
            if e < best_n.1 {
                best_n = (i, e);
            }
        }
    };
    if _mm512_cmple_epu32_mask(m2, tkv) == 0 && _mm512_cmple_epu32_mask(m1, tkv).count_ones() == 1 {
        visit((k_min & mask) as usize);
    } else {
        let mut idx = iota;
        let mut o = 0;
        while o < body {
            let k = if keep_keys { _mm512_load_si512(sp.add(o).cast()) } else { key(o, idx) };
            let mut c = _mm512_cmple_epu32_mask(k, tkv) as u32;
            while c != 0 {
                visit(o + c.trailing_zeros() as usize);
                c &= c - 1;
            }
            idx = _mm512_add_epi32(idx, step);
            o += 16;
        }
    }
    // The unscreened tail (fewer than 16 nodes, higher indices) exactly.
    best_p = scalar(*w, q, body, best_p);
    if nearest {
        best_n = scalar(*w, neg, body, best_n);
        if best_n.1 < best_p.1 {
            return Some((best_n.0, best_n.1, true));
        }
    }
    Some((best_p.0, best_p.1, false))
}
