//! The tile search on AVX2 and FMA (two halves of 4 lanes per block of
//! 8 members).

use super::{TileIndex, LANES, MARGIN, MAX_BLOCKS, MAX_TILES, MIN_BLOCKS};

/// Lanes `0..n` (`n < 4`) set, as a 64-bit mask for 4 f64 lanes.
///
/// # Safety
/// The CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tail4(n: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    _mm256_cmpgt_epi64(_mm256_set1_epi64x(n as i64), _mm256_setr_epi64x(0, 1, 2, 3))
}

impl TileIndex {
    /// [`TileIndex::winner_avx512`] on AVX2 (two halves of 4 lanes per
    /// block of 8): the same operations in the same order, so the same
    /// bounds and answers; it gives up at half the tiles in reach (not a
    /// third), and its visits skip member blocks out of reach
    /// ([`TileIndex::visit_avx2`]).
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn winner_avx2(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
        use crate::simd::avx2::{bits, reduce_min};
        use std::arch::x86_64::*;
        let padded = self.cx.len();
        if padded > MAX_TILES {
            return None;
        }
        let neg = [-q[0], -q[1], -q[2], -q[3]];
        let mut bp = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        let mut bn = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        let (sp, sn) = (bp.as_mut_ptr().cast::<f64>(), bn.as_mut_ptr().cast::<f64>());
        let first = |out: *const f64, mn: f64| {
            let mut o = 0;
            while o < padded {
                // SAFETY: o + 4 <= padded, every slot written before.
                let k = bits(_mm256_cmp_pd::<_CMP_EQ_OQ>(_mm256_loadu_pd(out.add(o)), _mm256_set1_pd(mn)));
                if k != 0 {
                    return (o + k.trailing_zeros() as usize, mn);
                }
                o += 4;
            }
            (0, mn)
        };
        let ((tp, dmin_p), (tn, dmin_n)) = if nearest {
            let qq = _mm256_set1_pd(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
            let two = _mm256_set1_pd(2.0);
            let inf = _mm256_set1_pd(f64::INFINITY);
            let (mut mp, mut mn) = (inf, inf);
            let mut o = 0;
            while o < padded {
                // SAFETY: o + 4 <= padded = every centre column's length.
                let dot = _mm256_fmadd_pd(
                    _mm256_loadu_pd(self.cx.as_ptr().add(o)),
                    _mm256_set1_pd(q[0]),
                    _mm256_fmadd_pd(
                        _mm256_loadu_pd(self.cy.as_ptr().add(o)),
                        _mm256_set1_pd(q[1]),
                        _mm256_fmadd_pd(
                            _mm256_loadu_pd(self.cz.as_ptr().add(o)),
                            _mm256_set1_pd(q[2]),
                            _mm256_mul_pd(_mm256_loadu_pd(self.cw.as_ptr().add(o)), _mm256_set1_pd(q[3])),
                        ),
                    ),
                );
                let a = _mm256_add_pd(_mm256_loadu_pd(self.cn.as_ptr().add(o)), qq);
                let pad = _mm256_cmp_pd::<_CMP_EQ_OQ>(a, inf);
                let dpv = _mm256_blendv_pd(_mm256_fnmadd_pd(two, dot, a), inf, pad);
                let dnv = _mm256_blendv_pd(_mm256_fmadd_pd(two, dot, a), inf, pad);
                _mm256_storeu_pd(sp.add(o), dpv);
                _mm256_storeu_pd(sn.add(o), dnv);
                mp = _mm256_min_pd(mp, dpv);
                mn = _mm256_min_pd(mn, dnv);
                o += 4;
            }
            (first(sp, reduce_min(mp)), first(sn, reduce_min(mn)))
        } else {
            let mut m = _mm256_set1_pd(f64::INFINITY);
            let mut o = 0;
            while o < padded {
                // SAFETY: o + 4 <= padded = every centre array's length.
                let dx = _mm256_sub_pd(_mm256_loadu_pd(self.cx.as_ptr().add(o)), _mm256_set1_pd(q[0]));
                let dy = _mm256_sub_pd(_mm256_loadu_pd(self.cy.as_ptr().add(o)), _mm256_set1_pd(q[1]));
                let dz = _mm256_sub_pd(_mm256_loadu_pd(self.cz.as_ptr().add(o)), _mm256_set1_pd(q[2]));
                let dw = _mm256_sub_pd(_mm256_loadu_pd(self.cw.as_ptr().add(o)), _mm256_set1_pd(q[3]));
                let d = _mm256_add_pd(
                    _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
                    _mm256_mul_pd(dw, dw),
                );
                _mm256_storeu_pd(sp.add(o), d);
                m = _mm256_min_pd(m, d);
                o += 4;
            }
            (first(sp, reduce_min(m)), (usize::MAX, f64::INFINITY))
        };
        let m = self.max_abs.max(q.iter().fold(0.0f64, |m, v| m.max(v.abs()))).max(1e-150);
        let mut best_p = (usize::MAX, f64::INFINITY);
        let mut best_n = (usize::MAX, f64::INFINITY);
        let slack = MARGIN * m * m;
        let reach_of = |b: f64| (b + slack).sqrt() * (1.0 + MARGIN);
        let plus_first = dmin_p <= dmin_n;
        let out_of_reach = |dmin: f64, b: f64| {
            let lim = self.r_max + reach_of(b);
            dmin > lim * lim * (1.0 + MARGIN)
        };
        let (mut use_p, mut use_n) = (true, nearest);
        if plus_first {
            self.visit_avx2(tp, q, &mut best_p, None, slack);
            if nearest {
                use_n = !out_of_reach(dmin_n, best_p.1);
                if use_n {
                    self.visit_avx2(tn, neg, &mut best_n, None, slack);
                }
            }
        } else {
            self.visit_avx2(tn, neg, &mut best_n, None, slack);
            use_p = !out_of_reach(dmin_p, best_n.1);
            if use_p {
                self.visit_avx2(tp, q, &mut best_p, None, slack);
            }
        }
        let reach = reach_of(best_p.1.min(best_n.1));
        let reach_v = _mm256_set1_pd(reach);
        let grow = _mm256_set1_pd(1.0 + MARGIN);
        let in_reach = |o: usize, d: *const f64| {
            // SAFETY: o + 8 <= padded; every slot of d written above.
            let half = |o: usize| {
                let lim = _mm256_add_pd(_mm256_loadu_pd(self.r.as_ptr().add(o)), reach_v);
                let lim2 = _mm256_mul_pd(_mm256_mul_pd(lim, lim), grow);
                bits(_mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_loadu_pd(d.add(o)), lim2))
            };
            half(o) | half(o + 4) << 4
        };
        // (Half the tiles, where the other levels give up at a third: the
        // visits prune their blocks, so more tiles still cost less than
        // the full scan.)
        let limit = self.tiles.div_ceil(2) as u32 + 1 + u32::from(nearest);
        let mut masks = [(0u8, 0u8); MAX_TILES / LANES];
        let mut count = 0;
        let mut o = 0;
        while o < padded {
            let mp = if use_p { in_reach(o, sp) } else { 0 };
            let mn = if use_n { in_reach(o, sn) } else { 0 };
            count += mp.count_ones() + mn.count_ones();
            masks[o / LANES] = (mp, mn);
            o += LANES;
        }
        if count > limit {
            return None;
        }
        let mut o = 0;
        while o < padded {
            let (mut mp, mut mn) = masks[o / LANES];
            while mp != 0 {
                let t = o + mp.trailing_zeros() as usize;
                if t != tp {
                    self.visit_avx2(t, q, &mut best_p, Some(reach), slack);
                }
                mp &= mp - 1;
            }
            while mn != 0 {
                let t = o + mn.trailing_zeros() as usize;
                if t != tn {
                    self.visit_avx2(t, neg, &mut best_n, Some(reach), slack);
                }
                mn &= mn - 1;
            }
            o += LANES;
        }
        if nearest && best_n.1 < best_p.1 {
            return Some((best_n.0, best_n.1, true));
        }
        (best_p.0 != usize::MAX).then_some((best_p.0, best_p.1, false))
    }

    /// [`TileIndex::visit_avx512`] on AVX2: each block of 8 members as two
    /// halves, the same f64 operations lane by lane; but of a tile of more
    /// than one block, only the blocks whose ball comes within `reach` (a
    /// member at distance `B` or less lies within `r + sqrt(B)` of its
    /// block's centre; `reach` is at least `sqrt(B)` with the tiles'
    /// margins, `B` the best distance so far of either sign). Without a
    /// `reach` (a first visit), the block with the nearest centre first,
    /// then `reach` from its best (`slack`: the margin `MARGIN M^2`).
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. `t <` the tile count (checked).
    #[target_feature(enable = "avx2,fma")]
    unsafe fn visit_avx2(&self, t: usize, q: [f64; 4], best: &mut (usize, f64), reach: Option<f64>, slack: f64) {
        use crate::simd::avx2::{bits, reduce_min};
        use std::arch::x86_64::*;
        let (a, b) = (self.start[t], self.start[t + 1]);
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q[0]), _mm256_set1_pd(q[1]), _mm256_set1_pd(q[2]), _mm256_set1_pd(q[3]));
        let sq = |p: [*const f64; 4]| {
            // SAFETY: the callers keep 4 slots inside each array.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(p[0]), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(p[1]), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(p[2]), qz);
            let dw = _mm256_sub_pd(_mm256_loadu_pd(p[3]), qw);
            _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
                _mm256_mul_pd(dw, dw),
            )
        };
        // o + 4 <= b <= the member arrays' length.
        let dist = |o: usize| sq([self.mx.as_ptr().add(o), self.my.as_ptr().add(o), self.mz.as_ptr().add(o), self.mw.as_ptr().add(o)]);
        let block = |o: usize, best: &mut (usize, f64)| {
            let (lo, hi) = (dist(o), dist(o + 4));
            let mn = reduce_min(_mm256_min_pd(lo, hi));
            if mn <= best.1 {
                let v = _mm256_set1_pd(mn);
                let k = bits(_mm256_cmp_pd::<_CMP_EQ_OQ>(lo, v)) | bits(_mm256_cmp_pd::<_CMP_EQ_OQ>(hi, v)) << 4;
                let i = *self.mi.get_unchecked(o + k.trailing_zeros() as usize) as usize;
                if mn < best.1 || i < best.0 {
                    *best = (i, mn);
                }
            }
        };
        let (ga, gb) = (a / LANES, b / LANES);
        if gb - ga < MIN_BLOCKS || gb - ga > MAX_BLOCKS {
            for g in ga..gb {
                block(g * LANES, best);
            }
            return;
        }
        // Squared distances to the tile's block centres (every slot of
        // 0..gb - ga written before it is read; g + 4 <= the block arrays'
        // length, which have 4 padding balls).
        let mut dd = std::mem::MaybeUninit::<[f64; MAX_BLOCKS + 4]>::uninit();
        let dp = dd.as_mut_ptr().cast::<f64>();
        let inf = _mm256_set1_pd(f64::INFINITY);
        let mut mn = inf;
        let mut g = ga;
        while g < gb {
            let d = sq([self.bx.as_ptr().add(g), self.by.as_ptr().add(g), self.bz.as_ptr().add(g), self.bw.as_ptr().add(g)]);
            _mm256_storeu_pd(dp.add(g - ga), d);
            // Lanes past the tile (the next tile's blocks, or padding) do
            // not count for the nearest block.
            let d = if gb - g >= 4 { d } else { _mm256_blendv_pd(inf, d, _mm256_castsi256_pd(tail4(gb - g))) };
            mn = _mm256_min_pd(mn, d);
            g += 4;
        }
        let reach = match reach {
            Some(r) => r,
            None => {
                // The block nearest by centre (the first of equal
                // distances).
                let m = reduce_min(mn);
                let first = (0..gb - ga).find(|&j| *dp.add(j) == m).unwrap_or(0);
                block((ga + first) * LANES, best);
                *dp.add(first) = f64::INFINITY;
                (best.1 + slack).sqrt() * (1.0 + MARGIN)
            }
        };
        let (reach, grow) = (_mm256_set1_pd(reach), _mm256_set1_pd(1.0 + MARGIN));
        let mut g = ga;
        while g < gb {
            let lim = _mm256_add_pd(_mm256_loadu_pd(self.br.as_ptr().add(g)), reach);
            let lim2 = _mm256_mul_pd(_mm256_mul_pd(lim, lim), grow);
            let live = if gb - g >= 4 { 0xF } else { (1u32 << (gb - g)) - 1 };
            let mut near = u32::from(bits(_mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_loadu_pd(dp.add(g - ga)), lim2))) & live;
            while near != 0 {
                block((g + near.trailing_zeros() as usize) * LANES, best);
                near &= near - 1;
            }
            g += 4;
        }
    }
}
