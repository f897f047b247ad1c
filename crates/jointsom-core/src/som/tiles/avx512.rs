//! The tile search on AVX-512F (8 lanes).

use super::{TileIndex, LANES, MARGIN, MAX_TILES};

impl TileIndex {
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn winner_avx512(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
        use std::arch::x86_64::*;
        let padded = self.cx.len();
        if padded > MAX_TILES {
            return None;
        }
        let neg = [-q[0], -q[1], -q[2], -q[3]];
        let mut bp = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        let mut bn = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        let (sp, sn) = (bp.as_mut_ptr().cast::<f64>(), bn.as_mut_ptr().cast::<f64>());
        // Pass 1: squared centre distances (stored) and the nearest tile.
        let dist8 = |o: usize, q: [f64; 4]| {
            // SAFETY: o + 8 <= padded = every centre array's length.
            let dx = _mm512_sub_pd(_mm512_loadu_pd(self.cx.as_ptr().add(o)), _mm512_set1_pd(q[0]));
            let dy = _mm512_sub_pd(_mm512_loadu_pd(self.cy.as_ptr().add(o)), _mm512_set1_pd(q[1]));
            let dz = _mm512_sub_pd(_mm512_loadu_pd(self.cz.as_ptr().add(o)), _mm512_set1_pd(q[2]));
            let dw = _mm512_sub_pd(_mm512_loadu_pd(self.cw.as_ptr().add(o)), _mm512_set1_pd(q[3]));
            _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)),
                _mm512_mul_pd(dw, dw),
            )
        };
        let nearest_tile = |q: [f64; 4], out: *mut f64| {
            let mut m = _mm512_set1_pd(f64::INFINITY);
            let mut o = 0;
            while o < padded {
                let d = dist8(o, q);
                _mm512_storeu_pd(out.add(o), d);
                m = _mm512_min_pd(m, d);
                o += LANES;
            }
            let mn = _mm512_reduce_min_pd(m);
            let mut o = 0;
            while o < padded {
                let k = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(_mm512_loadu_pd(out.add(o)), _mm512_set1_pd(mn));
                if k != 0 {
                    return (o + k.trailing_zeros() as usize, mn);
                }
                o += LANES;
            }
            (0, mn)
        };
        let mut best_p = (usize::MAX, f64::INFINITY);
        let mut best_n = (usize::MAX, f64::INFINITY);
        let ((tp, dmin_p), (tn, dmin_n)) = if nearest {
            // Both signs in one pass: |c -+ q|^2 = |c|^2 + |q|^2 -+ 2 c.q.
            // These only prune and order tiles; their rounding (about
            // 1e-15 M^2) is far below the margins.
            let qq = _mm512_set1_pd(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
            let two = _mm512_set1_pd(2.0);
            let inf = _mm512_set1_pd(f64::INFINITY);
            let (mut mp, mut mn) = (_mm512_set1_pd(f64::INFINITY), _mm512_set1_pd(f64::INFINITY));
            let mut o = 0;
            while o < padded {
                // SAFETY: o + 8 <= padded = every centre column's length.
                let dot = _mm512_fmadd_pd(
                    _mm512_loadu_pd(self.cx.as_ptr().add(o)),
                    _mm512_set1_pd(q[0]),
                    _mm512_fmadd_pd(
                        _mm512_loadu_pd(self.cy.as_ptr().add(o)),
                        _mm512_set1_pd(q[1]),
                        _mm512_fmadd_pd(
                            _mm512_loadu_pd(self.cz.as_ptr().add(o)),
                            _mm512_set1_pd(q[2]),
                            _mm512_mul_pd(_mm512_loadu_pd(self.cw.as_ptr().add(o)), _mm512_set1_pd(q[3])),
                        ),
                    ),
                );
                let a = _mm512_add_pd(_mm512_loadu_pd(self.cn.as_ptr().add(o)), qq);
                // Padding tiles (infinite centres; inf * 0 is NaN): +inf.
                let pad = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(a, inf);
                let dpv = _mm512_mask_blend_pd(pad, _mm512_fnmadd_pd(two, dot, a), inf);
                let dnv = _mm512_mask_blend_pd(pad, _mm512_fmadd_pd(two, dot, a), inf);
                _mm512_storeu_pd(sp.add(o), dpv);
                _mm512_storeu_pd(sn.add(o), dnv);
                mp = _mm512_min_pd(mp, dpv);
                mn = _mm512_min_pd(mn, dnv);
                o += LANES;
            }
            let first = |out: *const f64, mn: f64| {
                let mut o = 0;
                while o < padded {
                    let k = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(_mm512_loadu_pd(out.add(o)), _mm512_set1_pd(mn));
                    if k != 0 {
                        return (o + k.trailing_zeros() as usize, mn);
                    }
                    o += LANES;
                }
                (0, mn)
            };
            (first(sp, _mm512_reduce_min_pd(mp)), first(sn, _mm512_reduce_min_pd(mn)))
        } else {
            (nearest_tile(q, sp), (usize::MAX, f64::INFINITY))
        };
        let m = self.max_abs.max(q.iter().fold(0.0f64, |m, v| m.max(v.abs()))).max(1e-150);
        let reach_of = |b: f64| (b + MARGIN * m * m).sqrt() * (1.0 + MARGIN);
        // The sign whose nearest centre is nearer first; the other sign is
        // skipped when even its nearest centre is out of reach of every
        // tile radius (no member can beat the bound).
        let plus_first = dmin_p <= dmin_n;
        let out_of_reach = |dmin: f64, b: f64| {
            let lim = self.r_max + reach_of(b);
            dmin > lim * lim * (1.0 + MARGIN)
        };
        let (mut use_p, mut use_n) = (true, nearest);
        if plus_first {
            self.visit_avx512(tp, q, &mut best_p);
            if nearest {
                use_n = !out_of_reach(dmin_n, best_p.1);
                if use_n {
                    self.visit_avx512(tn, neg, &mut best_n);
                }
            }
        } else {
            self.visit_avx512(tn, neg, &mut best_n);
            use_p = !out_of_reach(dmin_p, best_n.1);
            if use_p {
                self.visit_avx512(tp, q, &mut best_p);
            }
        }
        let reach = reach_of(best_p.1.min(best_n.1));
        let reach_v = _mm512_set1_pd(reach);
        let grow = _mm512_set1_pd(1.0 + MARGIN);
        // Pass 2: tiles in reach (bit masks), counted before any is visited.
        let in_reach = |o: usize, d: *const f64| {
            let lim = _mm512_add_pd(_mm512_loadu_pd(self.r.as_ptr().add(o)), reach_v);
            let lim2 = _mm512_mul_pd(_mm512_mul_pd(lim, lim), grow);
            _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_loadu_pd(d.add(o)), lim2)
        };
        let limit = self.tiles.div_ceil(3) as u32 + 1 + u32::from(nearest);
        // The masks, kept for the visits (0 for a sign not searched).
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
            let (mp, mn) = masks[o / LANES];
            if mp != 0 {
                let mut k = mp;
                while k != 0 {
                    let t = o + k.trailing_zeros() as usize;
                    if t != tp {
                        self.visit_avx512(t, q, &mut best_p);
                    }
                    k &= k - 1;
                }
            }
            if mn != 0 {
                let mut k = mn;
                while k != 0 {
                    let t = o + k.trailing_zeros() as usize;
                    if t != tn {
                        self.visit_avx512(t, neg, &mut best_n);
                    }
                    k &= k - 1;
                }
            }
            o += LANES;
        }
        if nearest && best_n.1 < best_p.1 {
            return Some((best_n.0, best_n.1, true));
        }
        (best_p.0 != usize::MAX).then_some((best_p.0, best_p.1, false))
    }

    /// [`TileIndex::visit`] on AVX-512: the same f64 operations lane by
    /// lane (no fused multiply-add), members in ascending index order.
    ///
    /// # Safety
    /// The CPU supports AVX-512F. `t <` the tile count (checked).
    #[target_feature(enable = "avx512f")]
    unsafe fn visit_avx512(&self, t: usize, q: [f64; 4], best: &mut (usize, f64)) {
        use std::arch::x86_64::*;
        let (a, b) = (self.start[t], self.start[t + 1]);
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q[0]), _mm512_set1_pd(q[1]), _mm512_set1_pd(q[2]), _mm512_set1_pd(q[3]));
        let mut o = a;
        while o < b {
            // SAFETY: o + 8 <= b <= the member arrays' length.
            let dx = _mm512_sub_pd(_mm512_loadu_pd(self.mx.as_ptr().add(o)), qx);
            let dy = _mm512_sub_pd(_mm512_loadu_pd(self.my.as_ptr().add(o)), qy);
            let dz = _mm512_sub_pd(_mm512_loadu_pd(self.mz.as_ptr().add(o)), qz);
            let dw = _mm512_sub_pd(_mm512_loadu_pd(self.mw.as_ptr().add(o)), qw);
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz)),
                _mm512_mul_pd(dw, dw),
            );
            let mn = _mm512_reduce_min_pd(d);
            if mn <= best.1 {
                // Within a block members ascend by node index (padding,
                // +inf, last; see `build`): the first lane holding the
                // minimum has the block's lowest such index.
                let k = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(d, _mm512_set1_pd(mn));
                let i = *self.mi.get_unchecked(o + k.trailing_zeros() as usize) as usize;
                if mn < best.1 || i < best.0 {
                    *best = (i, mn);
                }
            }
            o += LANES;
        }
    }
}
