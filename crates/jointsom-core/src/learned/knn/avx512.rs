//! The neighbour scans on AVX-512F (8 lanes of f64), with the running
//! nearest held in registers and merged by bitonic networks: the same keys,
//! masks and order as the portable scan.

use super::{mask_radius, offer, FarSeed, Nearest, Running, FAR_MAX, SEED, TILE_REACH};
use crate::learned::build::NodeBounds;
use crate::learned::{LearnedConstraint, K_MAX};
use crate::quat::Quat;
use crate::simd::avx512::{bitonic8, exchange, lex_lt, min_max, wants_max};

/// One block of 8 `(key, index)` pairs into the ascending 16 nearest held
/// as `(lo, ilo)`, `(hi, ihi)`: a bitonic network sorts the block, then the
/// smallest 16 of the 24 are taken by a bitonic merge (the high half
/// against the block reversed, a bitonic sequence of 16). Lanes not
/// offered come as `(+inf, u32::MAX)`.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_block(
    lo: std::arch::x86_64::__m512d,
    ilo: std::arch::x86_64::__m512i,
    hi: std::arch::x86_64::__m512d,
    ihi: std::arch::x86_64::__m512i,
    kv: std::arch::x86_64::__m512d,
    iv: std::arch::x86_64::__m512i,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    // Partners at lane distance 1, 2 and 4, and the reversal.
    let p1 = _mm512_set_epi64(6, 7, 4, 5, 2, 3, 0, 1);
    let p2 = _mm512_set_epi64(5, 4, 7, 6, 1, 0, 3, 2);
    let p4 = _mm512_set_epi64(3, 2, 1, 0, 7, 6, 5, 4);
    let rev = _mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    // Sort the 8: bitonic network, ascending.
    let (kv, iv) = exchange(kv, iv, p1, wants_max(2, 1));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(4, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(4, 1));
    let (kv, iv) = exchange(kv, iv, p4, wants_max(8, 4));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(8, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(8, 1));
    let (rk, ri) = (_mm512_permutexvar_pd(rev, kv), _mm512_permutexvar_epi64(rev, iv));
    let take = lex_lt(rk, ri, hi, ihi);
    let (hk, hx) = (_mm512_mask_blend_pd(take, hi, rk), _mm512_mask_blend_epi64(take, ihi, ri));
    let keep = lex_lt(lo, ilo, hk, hx);
    let (l, li) = (_mm512_mask_blend_pd(keep, hk, lo), _mm512_mask_blend_epi64(keep, hx, ilo));
    let (h, hix) = (_mm512_mask_blend_pd(keep, lo, hk), _mm512_mask_blend_epi64(keep, ilo, hx));
    let (l, li) = exchange(l, li, p4, 0xF0);
    let (h, hix) = exchange(h, hix, p4, 0xF0);
    let (l, li) = exchange(l, li, p2, 0xCC);
    let (h, hix) = exchange(h, hix, p2, 0xCC);
    let (lo, ilo) = exchange(l, li, p1, 0xAA);
    let (hi, ihi) = exchange(h, hix, p1, 0xAA);
    (lo, ilo, hi, ihi)
}

/// The `k <= 16` nearest of `m` packed `(key, index)` pairs (in any
/// order) into `out` (fresh), merged 8 at a time ([`merge_block`]).
///
/// # Safety
/// The CPU supports AVX-512F. `keys` and `index` point to at least `m`
/// readable values each.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_packed16(keys: *const f64, index: *const u64, m: usize, k: usize, out: &mut Nearest) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let nonei = _mm512_set1_epi64(i64::from(u32::MAX));
    let (mut lo, mut ilo, mut hi, mut ihi) = (inf, nonei, inf, nonei);
    let mut t = 0;
    while t < m {
        let lanes: u8 = if m - t >= 8 { 0xFF } else { (1u8 << (m - t)) - 1 };
        // SAFETY: lanes below m - t hold pairs (caller).
        let (kv, iv) =
            unsafe { (_mm512_mask_loadu_pd(inf, lanes, keys.add(t)), _mm512_mask_loadu_epi64(nonei, lanes, index.add(t).cast())) };
        (lo, ilo, hi, ihi) = merge_block(lo, ilo, hi, ihi, kv, iv);
        t += 8;
    }
    store_top16(out, k, lo, ilo, hi, ihi);
}

/// The first 16 slots of `out` as two vectors of keys and two of indices.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn load_top16(
    out: &Nearest,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let (kp, ip) = (out.keys.as_ptr(), out.index.as_ptr());
    (
        _mm512_loadu_pd(kp),
        _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.cast())),
        _mm512_loadu_pd(kp.add(8)),
        _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(8).cast())),
    )
}

/// [`load_top16`] back: slots from `k` on are left empty, and `len`
/// counts the real entries (finite keys) among the first `k`.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_top16(
    out: &mut Nearest,
    k: usize,
    lo: std::arch::x86_64::__m512d,
    ilo: std::arch::x86_64::__m512i,
    hi: std::arch::x86_64::__m512d,
    ihi: std::arch::x86_64::__m512i,
) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(i64::from(u32::MAX));
    let dead = !(((1u32 << k) - 1) as u16);
    let lo = _mm512_mask_blend_pd(dead as u8, lo, inf);
    let hi = _mm512_mask_blend_pd((dead >> 8) as u8, hi, inf);
    let ilo = _mm512_mask_blend_epi64(dead as u8, ilo, none);
    let ihi = _mm512_mask_blend_epi64((dead >> 8) as u8, ihi, none);
    let (kp, ip) = (out.keys.as_mut_ptr(), out.index.as_mut_ptr());
    _mm512_storeu_pd(kp, lo);
    _mm512_storeu_pd(kp.add(8), hi);
    _mm256_storeu_si256(ip.cast(), _mm512_cvtepi64_epi32(ilo));
    _mm256_storeu_si256(ip.add(8).cast(), _mm512_cvtepi64_epi32(ihi));
    let real = u32::from(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(lo, inf)) | (u32::from(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(hi, inf)) << 8);
    out.len = real.count_ones() as usize;
}

/// The running 32 nearest in registers: four vectors of 8 keys and four
/// of 8 indices, ascending by `(key, index)` across them.
type Top32 = ([std::arch::x86_64::__m512d; 4], [std::arch::x86_64::__m512i; 4]);

/// [`merge_block`] for the running 32 nearest: the block sorted, the
/// smallest 8 of it and the last vector (an elementwise minimum against the
/// block reversed, a bitonic sequence) sorted, then merged with the first
/// 24 by a bitonic merge of 32 (the first 24 ascending, then those 8
/// descending). The 8 largest of the 40 are dropped: none of the first 24
/// can be among them (each has the last vector's 8 above it).
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_block32(top: Top32, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Top32 {
    use std::arch::x86_64::*;
    let p1 = _mm512_set_epi64(6, 7, 4, 5, 2, 3, 0, 1);
    let p2 = _mm512_set_epi64(5, 4, 7, 6, 1, 0, 3, 2);
    let p4 = _mm512_set_epi64(3, 2, 1, 0, 7, 6, 5, 4);
    let rev = _mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    let (kv, iv) = exchange(kv, iv, p1, wants_max(2, 1));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(4, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(4, 1));
    let (kv, iv) = exchange(kv, iv, p4, wants_max(8, 4));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(8, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(8, 1));
    let (rk, ri) = (_mm512_permutexvar_pd(rev, kv), _mm512_permutexvar_epi64(rev, iv));
    let ([k0, k1, k2, k3], [i0, i1, i2, i3]) = top;
    let [(mk, mi), _] = min_max(k3, i3, rk, ri);
    let (mk, mi) = bitonic8(mk, mi);
    let (mk, mi) = (_mm512_permutexvar_pd(rev, mk), _mm512_permutexvar_epi64(rev, mi));
    let [(a0, j0), (a2, j2)] = min_max(k0, i0, k2, i2);
    let [(a1, j1), (a3, j3)] = min_max(k1, i1, mk, mi);
    let [(b0, h0), (b1, h1)] = min_max(a0, j0, a1, j1);
    let [(b2, h2), (b3, h3)] = min_max(a2, j2, a3, j3);
    let (c0, g0) = bitonic8(b0, h0);
    let (c1, g1) = bitonic8(b1, h1);
    let (c2, g2) = bitonic8(b2, h2);
    let (c3, g3) = bitonic8(b3, h3);
    ([c0, c1, c2, c3], [g0, g1, g2, g3])
}

/// The first 32 slots of `out` in registers.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn load_top32(out: &Nearest) -> Top32 {
    use std::arch::x86_64::*;
    let (kp, ip) = (out.keys.as_ptr(), out.index.as_ptr());
    let k = |v: usize| _mm512_loadu_pd(kp.add(8 * v));
    let i = |v: usize| _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(8 * v).cast()));
    ([k(0), k(1), k(2), k(3)], [i(0), i(1), i(2), i(3)])
}

/// [`load_top32`] back, as [`store_top16`] does (`k <= 32`).
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_top32(out: &mut Nearest, k: usize, top: Top32) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(i64::from(u32::MAX));
    let dead = !((1u64 << k) - 1);
    let (kp, ip) = (out.keys.as_mut_ptr(), out.index.as_mut_ptr());
    let mut real = 0;
    for v in 0..4 {
        let d = (dead >> (8 * v)) as u8;
        let kv = _mm512_mask_blend_pd(d, top.0[v], inf);
        let iv = _mm512_mask_blend_epi64(d, top.1[v], none);
        _mm512_storeu_pd(kp.add(8 * v), kv);
        _mm256_storeu_si256(ip.add(8 * v).cast(), _mm512_cvtepi64_epi32(iv));
        real += _mm512_cmp_pd_mask::<_CMP_LT_OQ>(kv, inf).count_ones() as usize;
    }
    out.len = real;
}

/// The running 16 or 32 nearest held in registers (ascending by `(key,
/// index)`), for the scans that merge blocks of 8 into them.
pub(crate) trait RegTop: Copy {
    /// The most entries held.
    const LEN: usize;
    /// The first `LEN` slots of `out`.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    unsafe fn load(out: &Nearest) -> Self;
    /// A block of 8 pairs merged in (lanes not offered: `(+inf, u32::MAX)`).
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self;
    /// The `k`-th key (+inf until `k` are held) in every lane.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d;
    /// Back into `out`: the first `k` kept, `len` set.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    unsafe fn store(self, out: &mut Nearest, k: usize);
}

/// Two vectors of keys and two of indices: [`merge_block`].
#[derive(Clone, Copy)]
pub(crate) struct Top16(std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i);

impl RegTop for Top16 {
    const LEN: usize = 16;

    /// # Safety
    /// As [`RegTop::load`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn load(out: &Nearest) -> Self {
        let (lo, ilo, hi, ihi) = load_top16(out);
        Top16(lo, ilo, hi, ihi)
    }

    /// # Safety
    /// As [`RegTop::merge`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self {
        let (lo, ilo, hi, ihi) = merge_block(self.0, self.1, self.2, self.3, kv, iv);
        Top16(lo, ilo, hi, ihi)
    }

    /// # Safety
    /// As [`RegTop::kth`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_permutexvar_pd(_mm512_set1_epi64(((k - 1) % 8) as i64), if k > 8 { self.2 } else { self.0 })
    }

    /// # Safety
    /// As [`RegTop::store`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn store(self, out: &mut Nearest, k: usize) {
        store_top16(out, k, self.0, self.1, self.2, self.3);
    }
}

/// Four vectors of keys and four of indices: [`merge_block32`].
#[derive(Clone, Copy)]
pub(crate) struct Regs32(Top32);

impl RegTop for Regs32 {
    const LEN: usize = 32;

    /// # Safety
    /// As [`RegTop::load`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn load(out: &Nearest) -> Self {
        Regs32(load_top32(out))
    }

    /// # Safety
    /// As [`RegTop::merge`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self {
        Regs32(merge_block32(self.0, kv, iv))
    }

    /// # Safety
    /// As [`RegTop::kth`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_permutexvar_pd(_mm512_set1_epi64(((k - 1) % 8) as i64), self.0 .0[(k - 1) / 8])
    }

    /// # Safety
    /// As [`RegTop::store`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn store(self, out: &mut Nearest, k: usize) {
        store_top32(out, k, self.0);
    }
}

impl Running for Nearest {
    /// # Safety
    /// As [`Running::run`]: the CPU supports AVX-512F. `o <= end <=` the
    /// sample count (a run of `by_node`, whose columns are padded past the
    /// last sample).
    #[target_feature(enable = "avx512f")]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        if k <= 16 {
            c.scan_run_reg_avx512::<Top16>(q, o, end, k, skip, self);
        } else if k <= 32 {
            c.scan_run_reg_avx512::<Regs32>(q, o, end, k, skip, self);
        } else {
            c.scan_run_avx512(q, o, end, k, skip, self);
        }
    }

    /// # Safety
    /// None (the trait's contract; this one needs no CPU feature).
    unsafe fn worst(&self, k: usize) -> f64 {
        Nearest::worst(self, k)
    }
}

/// The running nearest in registers ([`RegTop`]) for a scan of many short
/// runs (a 3-D box's nodes hold a few samples each): the keys of each
/// run's samples at or below the current `k`-th are packed into a buffer
/// and merged 8 at a time (one merge per 8 entries instead of per node;
/// the registers are loaded and stored once per scan). The same set and
/// order: the merges keep the smallest `(key, index)` pairs whatever their
/// order, and the filter's bound (the merged entries' `k`-th) is at least
/// the final one.
struct Packed<T: RegTop> {
    top: T,
    keys: [f64; 16],
    index: [u64; 16],
    pending: usize,
}

impl<T: RegTop> Packed<T> {
    /// # Safety
    /// The CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    unsafe fn new(out: &Nearest) -> Self {
        Packed { top: T::load(out), keys: [f64::INFINITY; 16], index: [u64::from(u32::MAX); 16], pending: 0 }
    }

    /// Merges what is pending and writes the `k` nearest to `out`.
    ///
    /// # Safety
    /// The CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    unsafe fn finish(mut self, out: &mut Nearest, k: usize) {
        use std::arch::x86_64::*;
        if self.pending > 0 {
            let real = ((1u32 << self.pending) - 1) as u8;
            let kv = _mm512_mask_blend_pd(real, _mm512_set1_pd(f64::INFINITY), _mm512_loadu_pd(self.keys.as_ptr()));
            let iv = _mm512_mask_blend_epi64(real, _mm512_set1_epi64(i64::from(u32::MAX)), _mm512_loadu_si512(self.index.as_ptr().cast()));
            self.top = self.top.merge(kv, iv);
        }
        self.top.store(out, k);
    }
}

impl<T: RegTop> Running for Packed<T> {
    /// # Safety
    /// As [`Running::run`]: the CPU supports AVX-512F. `o <= end <=` the
    /// sample count (a run of `by_node`, whose columns are padded past the
    /// last sample).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        use std::arch::x86_64::*;
        debug_assert!(k <= T::LEN);
        let b = &c.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut t = o;
        while t < end {
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |v: &[f64]| _mm512_maskz_loadu_pd(lanes, v.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            let mut m = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, self.top.kth(k));
            if m != 0 {
                // SAFETY: as for the loads above (8 lanes of u32).
                let iv = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(_mm512_maskz_loadu_epi32(
                    u16::from(lanes),
                    b.index.as_ptr().add(t).cast(),
                )));
                if let Some(j) = skip {
                    m &= !_mm512_cmpeq_epi64_mask(iv, _mm512_set1_epi64(i64::from(j)));
                }
                // SAFETY: pending <= 7 before the stores, so at most 15
                // slots of 16 are written.
                _mm512_mask_compressstoreu_pd(self.keys.as_mut_ptr().add(self.pending).cast(), m, key);
                _mm512_mask_compressstoreu_epi64(self.index.as_mut_ptr().add(self.pending).cast(), m, iv);
                self.pending += m.count_ones() as usize;
                if self.pending >= 8 {
                    let kv = _mm512_loadu_pd(self.keys.as_ptr());
                    let iv = _mm512_loadu_si512(self.index.as_ptr().cast());
                    self.top = self.top.merge(kv, iv);
                    _mm512_storeu_pd(self.keys.as_mut_ptr(), _mm512_loadu_pd(self.keys.as_ptr().add(8)));
                    _mm512_storeu_si512(self.index.as_mut_ptr().cast(), _mm512_loadu_si512(self.index.as_ptr().add(8).cast()));
                    self.pending -= 8;
                }
            }
            t += 8;
        }
    }

    /// # Safety
    /// As [`Running::worst`]: the CPU supports AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn worst(&self, k: usize) -> f64 {
        use std::arch::x86_64::*;
        _mm_cvtsd_f64(_mm512_castpd512_pd128(self.top.kth(k)))
    }
}

impl LearnedConstraint {
    /// # Safety
    /// The CPU supports AVX-512F. (The range `first..first + count` is
    /// checked.)
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_mask_avx512(&self, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
        ball_mask_avx512(&self.nodes, q, qq, first, count, t)
    }
}

/// Which of the balls `first..first + count` (at most 64) of `nb` come
/// within chord `t` of `q`, as bits (see `scan_mask`).
///
/// # Safety
/// The CPU supports AVX-512F. (The range `first..first + count` is checked.)
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn ball_mask_avx512(nb: &NodeBounds, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
    {
        use std::arch::x86_64::*;
        assert!(first + count <= nb.x.len());
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let (qqv, tv) = (_mm512_set1_pd(qq), _mm512_set1_pd(t));
        let (grow, abs_room) = (_mm512_set1_pd(1.0 + 1e-12), _mm512_set1_pd(1e-12));
        let minus2 = _mm512_set1_pd(-2.0);
        let abs = _mm512_set1_epi64(i64::MAX);
        let mut m = 0u64;
        let mut o = 0;
        while o < count {
            let lanes: u8 = if count - o >= 8 { 0xFF } else { (1u8 << (count - o)) - 1 };
            // SAFETY: masked-off lanes are not read; first + count <= len.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(first + o));
            let dot = _mm512_fmadd_pd(
                qx,
                ld(&nb.x),
                _mm512_fmadd_pd(qy, ld(&nb.y), _mm512_fmadd_pd(qz, ld(&nb.z), _mm512_mul_pd(qw, ld(&nb.w)))),
            );
            let dot = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(dot), abs));
            let d2 = _mm512_fmadd_pd(minus2, dot, _mm512_add_pd(ld(&nb.norm2), qqv));
            let lim = _mm512_add_pd(ld(&nb.radius), tv);
            let lim2 = _mm512_fmadd_pd(_mm512_mul_pd(lim, lim), grow, abs_room);
            let keep = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, d2, lim2);
            m |= u64::from(keep) << o;
            o += 8;
        }
        m
    }
}

impl LearnedConstraint {
    /// [`Self::scan_run`], 8 samples at a time (same products and sums,
    /// no fused multiply-add); only lanes that beat the current `k`-th
    /// key are offered.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. `o <= end <=` the sample count (a run of
    /// `by_node`, whose columns are padded past the last sample).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_run_avx512(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut t = o;
        while t < end {
            // The last block of a run loads only its real lanes.
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            // -|d|: set the sign bit.
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            let mut m = u32::from(_mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, _mm512_set1_pd(out.worst(k))));
            if m != 0 {
                let mut ks = [0.0f64; 8];
                _mm512_storeu_pd(ks.as_mut_ptr(), key);
                while m != 0 {
                    let lane = m.trailing_zeros() as usize;
                    offer(out, k, ks[lane], *b.index.get_unchecked(t + lane), skip);
                    m &= m - 1;
                }
            }
            t += 8;
        }
    }

    /// [`Self::scan_run_avx512`] for `k <= T::LEN` (16 or 32), with the
    /// running nearest held in registers for the whole run ([`RegTop`]:
    /// two or four vectors of keys and as many of indices, ascending by
    /// `(key, index)`). Each block of 8
    /// samples with a lane at or below the current `k`-th key is sorted by
    /// a bitonic network and merged into them (the smallest `LEN` of `LEN + 8`),
    /// without branches per sample: the same set and order as [`offer`]
    /// one at a time, since both keep the exact smallest `(key, index)`
    /// pairs (tested against the plain definition). Lanes not offered
    /// enter as `(+inf, u32::MAX)`, behind any real entry; entries past
    /// the `k`-th can never return to the first `k`, and are cleared at the
    /// end. (A per-sample insertion, which this replaces, formed a
    /// dependency chain of about 30 cycles per sample.)
    ///
    /// # Safety
    /// The CPU supports AVX-512F. `o <= end <=` the sample count (a run of
    /// `by_node`, whose columns are padded past the last sample).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_run_reg_avx512<T: RegTop>(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        debug_assert!((1..=T::LEN).contains(&k));
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut top = T::load(out);
        let inf = _mm512_set1_pd(f64::INFINITY);
        let none = _mm512_set1_epi64(i64::from(u32::MAX));
        let skipv = skip.map(|j| _mm512_set1_epi64(i64::from(j)));
        let mut t = o;
        while t < end {
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            // The k-th key (+inf until k are held), broadcast.
            let worst = top.kth(k);
            let mut m = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, worst);
            if m != 0 {
                // SAFETY: as for the loads above (8 lanes of u32).
                let iv = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(_mm512_maskz_loadu_epi32(
                    u16::from(lanes),
                    b.index.as_ptr().add(t).cast(),
                )));
                if let Some(sv) = skipv {
                    m &= !_mm512_cmpeq_epi64_mask(iv, sv);
                }
                if m != 0 {
                    let (kv, iv) = (_mm512_mask_blend_pd(m, inf, key), _mm512_mask_blend_epi64(m, none, iv));
                    top = top.merge(kv, iv);
                }
            }
            t += 8;
        }
        top.store(out, k);
    }

    /// Seeds `out` (fresh) for a far query's box scan: `k` placeholder
    /// entries (index [`SEED`]) at the key of a floor `L` on the `k`-th
    /// largest `|q.s|` of the candidates, from the winner's immediate
    /// neighbourhood (nodes within one lattice step, all in the reach box):
    /// per lane the largest (`k <= 8`), two largest (`k <= 16`) or four
    /// largest (`k <= 32`) `|q.s|`, with the box scan's key arithmetic, so
    /// that at least `k` distinct candidates are at or above their smallest.
    /// The scan then prunes nodes and merges blocks against that key from
    /// its start (far from the data every candidate is about as far, so
    /// its own `k`-th key tightens slowly, and most blocks it reads are
    /// merged), and the placeholders leave: each candidate at the floor
    /// ranks before them (lower index), and at least `k` are at or below
    /// it. The same `k` nearest in the same order. `out` is left fresh
    /// when the neighbourhood holds too few candidates for a floor.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn far_seed_avx512(&self, q: Quat, win: usize, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let k = self.params.k.min(K_MAX);
        if k > 32 || k == 0 {
            return;
        }
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let near = self.params.reach.min(1);
        let span = |c: usize, n: usize| (c.saturating_sub(near), (c + near).min(n - 1));
        let (ca, cb) = span(c0, l.cols);
        let (ra, rb) = span(r0, l.rows);
        let (la, lb) = span(l0, l.layers);
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let none = _mm512_set1_pd(-1.0);
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        for li in la..=lb {
            for ri in ra..=rb {
                let base = (li * l.rows + ri) * l.cols;
                let (o, end) = (b.start[base + ca], b.start[base + cb + 1]);
                let mut t = o;
                while t < end {
                    let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
                    // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
                    let (x, y, z, w) = (
                        _mm512_maskz_loadu_pd(lanes, b.x.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.y.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.z.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.w.as_ptr().add(t)),
                    );
                    // The box scan's key arithmetic (`scan_run_reg_avx512`),
                    // as |q.s| (lanes past the run: -1).
                    let d = _mm512_add_pd(
                        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, x), _mm512_mul_pd(qy, y)), _mm512_mul_pd(qz, z)),
                        _mm512_mul_pd(qw, w),
                    );
                    let a = _mm512_mask_blend_pd(lanes, none, _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs)));
                    t4 = _mm512_max_pd(t4, _mm512_min_pd(t3, a));
                    t3 = _mm512_max_pd(t3, _mm512_min_pd(t2, a));
                    t2 = _mm512_max_pd(t2, _mm512_min_pd(t1, a));
                    t1 = _mm512_max_pd(t1, a);
                    t += 8;
                }
            }
        }
        let floor = _mm512_reduce_min_pd(if k <= 8 {
            t1
        } else if k <= 16 {
            t2
        } else {
            t4
        });
        // (-1: a lane saw too few candidates.)
        if floor >= 0.0 {
            let key = -floor;
            out.keys[..k].fill(key);
            out.index[..k].fill(SEED);
            out.len = k;
        }
    }

    /// [`Self::nearest_far`] with AVX-512, into `out` (fresh, from
    /// `Nearest::new`); `false` (and `out` untouched) when the box holds
    /// more than [`FAR_MAX`] slots.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked. (The box is checked to fit the stack
    /// buffers.)
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn nearest_far_avx512(&self, q: Quat, win: usize, out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let l = self.som.lattice();
        let (r0, c0, _) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let (ra, rb) = (r0.saturating_sub(reach), (r0 + reach).min(l.rows - 1));
        let b = &self.by_node;
        let total: usize = (ra..=rb).map(|r| b.start[r * l.cols + cb + 1] - b.start[r * l.cols + ca]).sum();
        if total + 8 * (rb - ra + 1) > FAR_MAX {
            return false;
        }
        let k = self.params.k.min(K_MAX);
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let none = _mm512_set1_pd(-1.0);
        // Pass 1: |q.s| of every candidate (lanes past a row's run: -1),
        // stored in blocks of 8 with the indices, and the two largest per
        // lane.
        let mut dots = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut idx = std::mem::MaybeUninit::<[u32; FAR_MAX]>::uninit();
        let (dp, ip) = (dots.as_mut_ptr().cast::<f64>(), idx.as_mut_ptr().cast::<u32>());
        let (mut top1, mut top2) = (_mm512_set1_pd(-1.0), _mm512_set1_pd(-1.0));
        let mut n = 0;
        for r in ra..=rb {
            let (o, end) = (b.start[r * l.cols + ca], b.start[r * l.cols + cb + 1]);
            let mut t = o;
            while t < end {
                let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
                // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
                let ld = |c: &[f64]| unsafe { _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t)) };
                // The box scan's key arithmetic (`scan_run_reg_avx512`).
                let d = _mm512_add_pd(
                    _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                    _mm512_mul_pd(qw, ld(&b.w)),
                );
                let a = _mm512_mask_blend_pd(lanes, none, _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs)));
                // SAFETY: n + 8 <= FAR_MAX (checked above: each row adds
                // at most its run and 7 lanes of padding).
                unsafe {
                    _mm512_storeu_pd(dp.add(n), a);
                    _mm256_storeu_si256(
                        ip.add(n).cast(),
                        _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(u16::from(lanes), b.index.as_ptr().add(t).cast())),
                    );
                }
                top2 = _mm512_max_pd(top2, _mm512_min_pd(top1, a));
                top1 = _mm512_max_pd(top1, a);
                n += 8;
                t += 8;
            }
        }
        // L: the smallest of the sixteen (-1 when a lane saw fewer than
        // two candidates: then every candidate passes).
        let floor = _mm512_set1_pd(_mm512_reduce_min_pd(top2));
        // Pass 2: the candidates at or above L, packed, then merged.
        let mut keys = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut kidx = std::mem::MaybeUninit::<[u64; FAR_MAX]>::uninit();
        let (kp, kip) = (keys.as_mut_ptr().cast::<f64>(), kidx.as_mut_ptr().cast::<u64>());
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut m = 0;
        let mut t = 0;
        while t < n {
            // SAFETY: t + 8 <= n <= FAR_MAX, all written in pass 1.
            let a = unsafe { _mm512_loadu_pd(dp.add(t)) };
            let pass = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, floor) & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, _mm512_setzero_pd());
            if pass != 0 {
                let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(a), sign));
                // SAFETY: as above; m + popcount(pass) <= t + 8 <= FAR_MAX.
                unsafe {
                    let iv = _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(t).cast()));
                    _mm512_mask_compressstoreu_pd(kp.add(m).cast(), pass, key);
                    _mm512_mask_compressstoreu_epi64(kip.add(m).cast(), pass, iv);
                }
                m += pass.count_ones() as usize;
            }
            t += 8;
        }
        // SAFETY: the first m pairs were written above.
        unsafe { merge_packed16(kp, kip, m, k, out) };
        true
    }

    /// [`Self::nearest_far_avx512`] from `seed`, any `k` distinct
    /// candidates of `q` (in practice the `k` nearest of the previous far
    /// query of a Morton-ordered batch, which are usually `q`'s too): the
    /// smallest `|q.s|` among them, `L`, bounds the `k`-th largest of all
    /// candidates from below, so only the nodes whose balls come within
    /// the chord of `L` (the box scan's node test, `ball_mask_avx512`) can
    /// hold one of the `k` nearest, and of their samples only those at or
    /// above `L` are merged (the same keys). About 5 of the box's 40-80
    /// nodes pass on the benchmark's far cone queries. The same `k` nearest
    /// in the same order. `false` (nothing done) when `seed` is not `k`
    /// candidates or the box is too large.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn nearest_far_seeded_avx512(&self, q: Quat, win: usize, seed: &[u32], out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let Some(FarSeed { floor, qq, t, rows: (ra, rb), cols: (ca, cb) }) = self.far_seed_floor(q, win, seed) else {
            return false;
        };
        let (k, l, b) = (self.params.k.min(K_MAX), self.som.lattice(), &self.by_node);
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let sign = _mm512_set1_epi64(i64::MIN);
        let (floor_v, zero) = (_mm512_set1_pd(floor), _mm512_setzero_pd());
        let mut keys = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut kidx = std::mem::MaybeUninit::<[u64; FAR_MAX]>::uninit();
        let (kp, kip) = (keys.as_mut_ptr().cast::<f64>(), kidx.as_mut_ptr().cast::<u64>());
        let mut m = 0;
        for r in ra..=rb {
            let first = r * l.cols + ca;
            let mut nodes = ball_mask_avx512(&self.nodes, q, qq, first, cb - ca + 1, t);
            while nodes != 0 {
                let nd = first + nodes.trailing_zeros() as usize;
                nodes &= nodes - 1;
                let (mut o, end) = (b.start[nd], b.start[nd + 1]);
                while o < end {
                    let lanes: u8 = if end - o >= 8 { 0xFF } else { (1u8 << (end - o)) - 1 };
                    // SAFETY: masked-off lanes are not read; o + popcount(lanes) <= end.
                    let ld = |c: &[f64]| unsafe { _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(o)) };
                    let d = _mm512_add_pd(
                        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                        _mm512_mul_pd(qw, ld(&b.w)),
                    );
                    let a = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs));
                    let pass = lanes & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, floor_v) & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, zero);
                    if pass != 0 {
                        let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(a), sign));
                        // SAFETY: masked lanes only; m + popcount(pass) <=
                        // the box's samples <= FAR_MAX (checked above).
                        unsafe {
                            let iv = _mm512_cvtepu32_epi64(_mm256_maskz_loadu_epi32(lanes, b.index.as_ptr().add(o).cast()));
                            _mm512_mask_compressstoreu_pd(kp.add(m).cast(), pass, key);
                            _mm512_mask_compressstoreu_epi64(kip.add(m).cast(), pass, iv);
                        }
                        m += pass.count_ones() as usize;
                    }
                    o += 8;
                }
            }
        }
        // SAFETY: the first m pairs were written above.
        unsafe { merge_packed16(kp, kip, m, k, out) };
        true
    }

    /// [`Self::nearest_from`] with AVX-512 throughout, so that the node
    /// masks and the sample scans inline into one loop over the rows; the
    /// mask radius `T` is recomputed only when the `k`-th key changes.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn scan_box_avx512(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        if self.nodes.prune && self.params.reach >= TILE_REACH && self.tiles.layers > 1 {
            return self.scan_box_tiled_avx512(q, win, skip, out);
        }
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        let prune = self.nodes.prune;
        let mut cache = (f64::NAN, f64::NAN);
        self.visit_box(win, out, |out, base, c_lo, c_hi| {
            let first = base + c_lo;
            let count = c_hi - c_lo + 1;
            let all = if count >= 64 { u64::MAX } else { (1u64 << count) - 1 };
            let mut m = if out.len < k || count > 64 || !prune {
                all
            } else {
                let key = out.keys[k - 1];
                if key.to_bits() != cache.0.to_bits() {
                    cache = (key, mask_radius(qq, key));
                }
                if cache.1.is_finite() {
                    // SAFETY: AVX-512F (this function's); first + count <=
                    // nodes.
                    unsafe { self.scan_mask_avx512(q, qq, first, count, cache.1) }
                } else {
                    all
                }
            };
            while m != 0 {
                let a = m.trailing_zeros() as usize;
                let len = (!(m >> a)).trailing_zeros() as usize;
                let (o, end) = (self.by_node.start[first + a], self.by_node.start[first + a + len]);
                // SAFETY: AVX-512F (this function's).
                unsafe {
                    if k <= 16 {
                        self.scan_run_reg_avx512::<Top16>(q, o, end, k, skip, out);
                    } else if k <= 32 {
                        self.scan_run_reg_avx512::<Regs32>(q, o, end, k, skip, out);
                    } else {
                        self.scan_run_avx512(q, o, end, k, skip, out);
                    }
                }
                m = if a + len >= 64 { 0 } else { m & !(((1u64 << len) - 1) << a) };
            }
        });
    }

    /// [`Self::scan_box_avx512`] through the [`Tiles`]: the winner's
    /// immediate neighbourhood first (rows, no pruning needed), then each
    /// layer of blocks overlapping the reach box is tested at once against
    /// the running `k`-th chord, and only the nodes of the blocks that pass
    /// (within the box, outside the neighbourhood already seen) are tested
    /// and scanned. A block's ball covers its nodes' balls, so the set
    /// found is the same.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    unsafe fn scan_box_tiled_avx512(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        let k = self.params.k.min(K_MAX);
        if k <= 16 {
            let mut acc = Packed::<Top16>::new(out);
            self.scan_box_tiled_with(q, win, skip, &mut acc);
            acc.finish(out, k);
        } else if k <= 32 {
            let mut acc = Packed::<Regs32>::new(out);
            self.scan_box_tiled_with(q, win, skip, &mut acc);
            acc.finish(out, k);
        } else {
            self.scan_box_tiled_with(q, win, skip, out);
        }
    }

    /// [`Self::scan_box_tiled_avx512`] into any [`Running`] nearest.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. `out` is the running nearest of an AVX-512
    /// scan (`Nearest` or `Packed`). Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    unsafe fn scan_box_tiled_with<A: Running>(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut A) {
        // SAFETY: AVX-512F (this function's).
        self.scan_box_tiled_by(q, win, skip, out, |nb, q, qq, first, count, t| unsafe { ball_mask_avx512(nb, q, qq, first, count, t) });
    }
}
