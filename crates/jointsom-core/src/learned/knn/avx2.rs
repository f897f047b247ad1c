//! The neighbour scans on AVX2 and FMA (4 lanes of f64): the same keys,
//! masks and order as the portable scan.

use super::{mask_radius, offer, FarSeed, Nearest, Running, FAR_MAX, SEED, TILE_REACH};
use crate::learned::build::{NodeBounds, BY_NODE_PAD};
use crate::learned::{LearnedConstraint, K_MAX};
use crate::quat::Quat;
use crate::simd::avx2::tail_mask;

/// The running nearest of the AVX2 scans: runs offered lane by lane
/// ([`LearnedConstraint::scan_run_avx2`]).
struct Avx2Run<'a>(&'a mut Nearest);

impl Running for Avx2Run<'_> {
    /// # Safety
    /// As [`Running::run`]: the CPU supports AVX2 and FMA. `o <= end <=` the
    /// sample count (a run of `by_node`, whose columns are padded past the
    /// last sample).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        c.scan_run_avx2(q, o, end, k, skip, self.0);
    }

    /// # Safety
    /// None (the trait's contract; this one needs no CPU feature).
    unsafe fn worst(&self, k: usize) -> f64 {
        self.0.worst(k)
    }
}

/// [`ball_mask_avx512`] on AVX2 (4 balls at a time, the same operations:
/// fused where that one fuses, so the same bits).
///
/// # Safety
/// The CPU supports AVX2 and FMA. (The range `first..first + count` is
/// checked.)
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn ball_mask_avx2(nb: &NodeBounds, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
    use std::arch::x86_64::*;
    assert!(first + count <= nb.x.len() && count <= 64);
    let (qx, qy, qz, qw) = (_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w));
    let (qqv, tv) = (_mm256_set1_pd(qq), _mm256_set1_pd(t));
    let (grow, abs_room) = (_mm256_set1_pd(1.0 + 1e-12), _mm256_set1_pd(1e-12));
    let minus2 = _mm256_set1_pd(-2.0);
    let sign = _mm256_set1_pd(-0.0);
    let mut m = 0u64;
    let mut o = 0;
    while o < count {
        let full = count - o >= 4;
        let lanes = if full { _mm256_set1_epi64x(-1) } else { tail_mask(count - o) };
        // SAFETY: masked-off lanes are not read; first + count <= len.
        let ld = |c: &[f64]| _mm256_maskload_pd(c.as_ptr().add(first + o), lanes);
        let dot =
            _mm256_fmadd_pd(qx, ld(&nb.x), _mm256_fmadd_pd(qy, ld(&nb.y), _mm256_fmadd_pd(qz, ld(&nb.z), _mm256_mul_pd(qw, ld(&nb.w)))));
        let dot = _mm256_andnot_pd(sign, dot);
        let d2 = _mm256_fmadd_pd(minus2, dot, _mm256_add_pd(ld(&nb.norm2), qqv));
        let lim = _mm256_add_pd(ld(&nb.radius), tv);
        let lim2 = _mm256_fmadd_pd(_mm256_mul_pd(lim, lim), grow, abs_room);
        let keep = _mm256_movemask_pd(_mm256_and_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(d2, lim2), _mm256_castsi256_pd(lanes))) as u64;
        m |= keep << o;
        o += 4;
    }
    m
}

impl LearnedConstraint {
    /// [`Self::scan_run`] on AVX2, 4 samples at a time (the same products
    /// and sums, no fused multiply-add); only lanes at or below the current
    /// `k`-th key are offered.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. `o <= end <=` the sample count (a run
    /// of `by_node`, whose columns are padded past the last sample).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn scan_run_avx2(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w));
        let sign = _mm256_set1_pd(-0.0);
        let mut t = o;
        while t < end {
            // SAFETY: t < end <= the samples' count, and the columns hold
            // BY_NODE_PAD >= 3 slots past it (lanes past `end` masked
            // below).
            let ld = |c: &[f64]| _mm256_loadu_pd(c.as_ptr().add(t));
            let d = _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(qx, ld(&b.x)), _mm256_mul_pd(qy, ld(&b.y))), _mm256_mul_pd(qz, ld(&b.z))),
                _mm256_mul_pd(qw, ld(&b.w)),
            );
            // -|d|: set the sign bit.
            let key = _mm256_or_pd(d, sign);
            let live = if end - t >= 4 { 0xF } else { (1u32 << (end - t)) - 1 };
            let mut m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(key, _mm256_set1_pd(out.worst(k)))) as u32 & live;
            if m != 0 {
                let mut ks = [0.0f64; 4];
                _mm256_storeu_pd(ks.as_mut_ptr(), key);
                while m != 0 {
                    let lane = m.trailing_zeros() as usize;
                    offer(out, k, ks[lane], *b.index.get_unchecked(t + lane), skip);
                    m &= m - 1;
                }
            }
            t += 4;
        }
    }

    /// [`Self::nearest_into`]'s box scan on AVX2: node masks from
    /// [`ball_mask_avx2`] (recomputed only when the `k`-th key changes)
    /// and runs from [`Self::scan_run_avx2`].
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn scan_box_avx2(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        if self.nodes.prune && self.params.reach >= TILE_REACH && self.tiles.layers > 1 {
            return self.scan_box_tiled_avx2(q, win, skip, out);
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
                    // SAFETY: AVX2 and FMA (this function's); first + count
                    // <= nodes.
                    unsafe { ball_mask_avx2(&self.nodes, q, qq, first, count, cache.1) }
                } else {
                    all
                }
            };
            while m != 0 {
                let a = m.trailing_zeros() as usize;
                let len = (!(m >> a)).trailing_zeros() as usize;
                let (o, end) = (self.by_node.start[first + a], self.by_node.start[first + a + len]);
                // SAFETY: AVX2 (this function's).
                unsafe { self.scan_run_avx2(q, o, end, k, skip, out) };
                m = if a + len >= 64 { 0 } else { m & !(((1u64 << len) - 1) << a) };
            }
        });
    }

    /// [`Self::far_seed_avx512`] on AVX2 for `k <= 16`: the four largest
    /// `|q.s|` per lane (4 lanes, so sixteen distinct candidates), the same
    /// key arithmetic and placeholders.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn far_seed_avx2(&self, q: Quat, win: usize, out: &mut Nearest) {
        use crate::simd::avx2::reduce_min;
        use std::arch::x86_64::*;
        let k = self.params.k.min(K_MAX);
        if k > 16 || k == 0 {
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
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let none = _mm256_set1_pd(-1.0);
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        for li in la..=lb {
            for ri in ra..=rb {
                let base = (li * l.rows + ri) * l.cols;
                let (o, end) = (b.start[base + ca], b.start[base + cb + 1]);
                let mut t = o;
                while t < end {
                    let a = self.abs_dots_avx2(qv, t, end);
                    // Lanes past the run: -1.
                    let a = if end - t >= 4 { a } else { _mm256_blendv_pd(none, a, _mm256_castsi256_pd(tail_mask(end - t))) };
                    t4 = _mm256_max_pd(t4, _mm256_min_pd(t3, a));
                    t3 = _mm256_max_pd(t3, _mm256_min_pd(t2, a));
                    t2 = _mm256_max_pd(t2, _mm256_min_pd(t1, a));
                    t1 = _mm256_max_pd(t1, a);
                    t += 4;
                }
            }
        }
        let floor = reduce_min(if k <= 4 {
            t1
        } else if k <= 8 {
            t2
        } else if k <= 12 {
            t3
        } else {
            t4
        });
        // (-1: a lane saw too few candidates.)
        if floor >= 0.0 {
            out.keys[..k].fill(-floor);
            out.index[..k].fill(SEED);
            out.len = k;
        }
    }

    /// `|q.s|` of samples `o..o + 4` (by node), with the box scan's key
    /// arithmetic; lanes at or past `end` hold whatever follows (the next
    /// node's samples or NaN padding): callers mask them.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. `o < end <=` the sample count.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(crate) unsafe fn abs_dots_avx2(&self, q: [std::arch::x86_64::__m256d; 4], o: usize, end: usize) -> std::arch::x86_64::__m256d {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        debug_assert!(o < end && end + BY_NODE_PAD <= b.x.len());
        // SAFETY: o < end <= the samples' count, and the columns hold
        // BY_NODE_PAD >= 3 slots past it.
        let ld = |c: &[f64]| _mm256_loadu_pd(c.as_ptr().add(o));
        let d = _mm256_add_pd(
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(q[0], ld(&b.x)), _mm256_mul_pd(q[1], ld(&b.y))), _mm256_mul_pd(q[2], ld(&b.z))),
            _mm256_mul_pd(q[3], ld(&b.w)),
        );
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), d)
    }

    /// [`Self::nearest_far_seeded_avx512`] on AVX2: the same floor, node
    /// test and keys; the samples at or above the floor are offered one by
    /// one ([`offer`]) instead of merged in blocks. The same `k` nearest in
    /// the same order; `false` (nothing done) where that one declines.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn nearest_far_seeded_avx2(&self, q: Quat, win: usize, seed: &[u32], out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let Some(FarSeed { floor, qq, t, rows: (ra, rb), cols: (ca, cb) }) = self.far_seed_floor(q, win, seed) else {
            return false;
        };
        let (k, l, b) = (self.params.k.min(K_MAX), self.som.lattice(), &self.by_node);
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let (floor_v, zero) = (_mm256_set1_pd(floor), _mm256_setzero_pd());
        for r in ra..=rb {
            let first = r * l.cols + ca;
            let mut nodes = ball_mask_avx2(&self.nodes, q, qq, first, cb - ca + 1, t);
            while nodes != 0 {
                let nd = first + nodes.trailing_zeros() as usize;
                nodes &= nodes - 1;
                let (mut o, end) = (b.start[nd], b.start[nd + 1]);
                while o < end {
                    let a = self.abs_dots_avx2(qv, o, end);
                    let live = if end - o >= 4 { 0xF } else { (1u32 << (end - o)) - 1 };
                    let ge = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(a, floor_v), _mm256_cmp_pd::<_CMP_GE_OQ>(a, zero));
                    let mut pass = _mm256_movemask_pd(ge) as u32 & live;
                    if pass != 0 {
                        let mut av = [0.0f64; 4];
                        _mm256_storeu_pd(av.as_mut_ptr(), a);
                        while pass != 0 {
                            let lane = pass.trailing_zeros() as usize;
                            offer(out, k, -av[lane], b.index[o + lane], None);
                            pass &= pass - 1;
                        }
                    }
                    o += 4;
                }
            }
        }
        true
    }

    /// [`Self::nearest_far_avx512`] on AVX2: pass 1 keeps the four largest
    /// `|q.s|` per lane (sixteen distinct candidates, so their smallest is
    /// a floor on the `k`-th largest for `k <= 16`), pass 2 offers the
    /// candidates at or above it ([`offer`]). The same `k` nearest in the same order;
    /// `false` (`out` untouched) when the box holds more than [`FAR_MAX`]
    /// slots.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked. (The box is checked to fit the
    /// stack buffers.)
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn nearest_far_avx2(&self, q: Quat, win: usize, out: &mut Nearest) -> bool {
        use crate::simd::avx2::reduce_min;
        use std::arch::x86_64::*;
        let l = self.som.lattice();
        let (r0, c0, _) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let (ra, rb) = (r0.saturating_sub(reach), (r0 + reach).min(l.rows - 1));
        let b = &self.by_node;
        let total: usize = (ra..=rb).map(|r| b.start[r * l.cols + cb + 1] - b.start[r * l.cols + ca]).sum();
        if total + 4 * (rb - ra + 1) > FAR_MAX {
            return false;
        }
        let k = self.params.k.min(K_MAX);
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let none = _mm256_set1_pd(-1.0);
        let mut dots = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut idx = std::mem::MaybeUninit::<[u32; FAR_MAX]>::uninit();
        let (dp, ip) = (dots.as_mut_ptr().cast::<f64>(), idx.as_mut_ptr().cast::<u32>());
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        let mut n = 0;
        for r in ra..=rb {
            let (o, end) = (b.start[r * l.cols + ca], b.start[r * l.cols + cb + 1]);
            let mut t = o;
            while t < end {
                let live = end - t;
                let a = self.abs_dots_avx2(qv, t, end);
                // Lanes past the run: -1.
                let a = if live >= 4 { a } else { _mm256_blendv_pd(none, a, _mm256_castsi256_pd(tail_mask(live))) };
                // n + 4 <= FAR_MAX (checked above: each row adds at most
                // its run and 3 lanes of padding).
                _mm256_storeu_pd(dp.add(n), a);
                for lane in 0..4 {
                    // Padding lanes (|q.s| = -1, never offered) get any index.
                    *ip.add(n + lane) = if lane < live { b.index[t + lane] } else { u32::MAX };
                }
                t4 = _mm256_max_pd(t4, _mm256_min_pd(t3, a));
                t3 = _mm256_max_pd(t3, _mm256_min_pd(t2, a));
                t2 = _mm256_max_pd(t2, _mm256_min_pd(t1, a));
                t1 = _mm256_max_pd(t1, a);
                n += 4;
                t += 4;
            }
        }
        // L: the smallest of the sixteen (-1 when a lane saw fewer than
        // four: then every candidate passes).
        let floor = reduce_min(t4);
        for t in 0..n {
            // SAFETY: slots below n were written in pass 1.
            let a = *dp.add(t);
            if a >= floor && a >= 0.0 {
                offer(out, k, -a, *ip.add(t), None);
            }
        }
        true
    }

    /// [`Self::scan_box_tiled_avx512`] on AVX2: the same blocks, masks
    /// ([`ball_mask_avx2`]) and nodes, runs offered by
    /// [`Self::scan_run_avx2`].
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn scan_box_tiled_avx2(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        let mut run = Avx2Run(out);
        // SAFETY: AVX2 and FMA (this function's).
        self.scan_box_tiled_by(q, win, skip, &mut run, |nb, q, qq, first, count, t| unsafe { ball_mask_avx2(nb, q, qq, first, count, t) });
    }
}
