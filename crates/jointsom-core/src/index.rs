//! An exact spatial index for the winner search of a trained map.
//!
//! A trained map is topologically ordered: nodes that are neighbours on
//! the lattice have nearby weights. [`TileIndex`] cuts the lattice into
//! tiles (blocks of about `0.75 sqrt(side)` nodes per dimension) and keeps,
//! per tile, a centre and a radius that bounds every member's distance from
//! it. A query measures its distance `dc` to each centre; no member of a
//! tile can be nearer than `dc - r`. The search measures the members of the
//! nearest tile exactly, then only those tiles whose bound is within reach
//! of the best distance so far: a handful instead of the whole map. Member
//! distances use the scalar reference formula `((dx*dx + dy*dy) + dz*dz) +
//! dw*dw` in f64 (vectorised lane by lane, no fused multiply-add) and ties
//! go to the lowest node index, so answers are bit-identical to
//! [`crate::kernels::argmin_sq_dist`].
//!
//! Pruning is conservative: a tile is skipped only if `dc > r + sqrt(B)`
//! holds with relative and absolute margins of 1e-9 (f64 rounding of `dc`,
//! `r` and the exact distances is below 1e-14 of `M^2`, `M` bounding every
//! component), `B` being the best distance of either sign so far. When
//! more than a third of the tiles stay in reach (half with AVX2, whose
//! visits also skip the blocks of 8 members out of reach; an untrained,
//! disordered map), [`TileIndex::winner`] returns `None` and the caller
//! runs the full screened scan instead.

use crate::kernels::Weights;
use crate::simd::Level;
use crate::som::Lattice;

/// Lanes per block of the vectorised loops (tile centres and members are
/// padded to whole blocks with +inf weights, which are never candidates).
const LANES: usize = 8;
/// Relative and absolute (in units of `M^2`) margins of the pruning test.
const MARGIN: f64 = 1e-9;
/// Largest (padded) tile count searched on the stack; larger indexes fall
/// back to the full scan.
const MAX_TILES: usize = 1024;
/// Lanes `0..n` (`n < 4`) set, as a 64-bit mask for 4 f64 lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tail4(n: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    _mm256_cmpgt_epi64(_mm256_set1_epi64x(n as i64), _mm256_setr_epi64x(0, 1, 2, 3))
}

/// Tiles of at least this many blocks of `LANES` members, and at most
/// `MAX_BLOCKS`, have their blocks pruned by the AVX2 visit; the others
/// are measured whole (for a tile of two blocks the test costs more than
/// it saves).
const MIN_BLOCKS: usize = 4;
const MAX_BLOCKS: usize = 64;

/// Tiles of a lattice with centres and radii; see the module docs.
#[derive(Clone, Debug)]
pub struct TileIndex {
    tiles: usize,
    cx: Vec<f64>,
    cy: Vec<f64>,
    cz: Vec<f64>,
    cw: Vec<f64>,
    r: Vec<f64>,
    /// The largest radius.
    r_max: f64,
    /// `|c|^2` of each centre (padding: +inf).
    cn: Vec<f64>,
    /// Offsets of each tile's (padded) run of members.
    start: Vec<usize>,
    mx: Vec<f64>,
    my: Vec<f64>,
    mz: Vec<f64>,
    mw: Vec<f64>,
    /// Node index of each member slot (`u32::MAX` for padding).
    mi: Vec<u32>,
    /// A ball over each block of `LANES` member slots (centre and radius,
    /// like the tiles'), padded with 4 +inf blocks: the AVX2 visit measures
    /// only the blocks within reach of its best distance.
    bx: Vec<f64>,
    by: Vec<f64>,
    bz: Vec<f64>,
    bw: Vec<f64>,
    br: Vec<f64>,
    max_abs: f64,
}

/// Nodes per tile side along a lattice dimension of `n` nodes: about
/// `0.75 sqrt(n)` (so a 30 x 30 map has 64 tiles of 16 nodes). On 3-D
/// lattices without AVX-512, about `1.25 sqrt(n)` (a 10 x 10 x 9 map: 27
/// tiles of up to 64 nodes instead of 125 of up to 8), whose AVX2 visits
/// measure only the member blocks within reach: there the pass over the
/// tile centres was the search's largest cost (far queries visit one
/// tile). The AVX-512 code, tuned on the smaller tiles and not measured
/// with these, keeps them.
fn side(n: usize, solid: bool) -> usize {
    let c = if solid && Level::best() != Level::Avx512 { 1.25 } else { 0.75 };
    ((n as f64).sqrt() * c).round().max(1.0) as usize
}

impl TileIndex {
    /// The index of a map's `n` real nodes (`w` may be padded past `n`), or
    /// `None` for maps too small to gain from one (under 128 nodes) or
    /// with non-finite weights.
    pub fn build(lattice: Lattice, w: Weights<'_>, n: usize) -> Option<TileIndex> {
        if n < 128 || n != lattice.len() {
            return None;
        }
        let solid = lattice.layers > 1;
        let (sr, sc, sl) = (side(lattice.rows, solid), side(lattice.cols, solid), side(lattice.layers, solid));
        let (tr, tc, tl) = (lattice.rows.div_ceil(sr), lattice.cols.div_ceil(sc), lattice.layers.div_ceil(sl));
        let tiles = tr * tc * tl;
        let mut groups: Vec<Vec<u32>> = vec![Vec::new(); tiles];
        for i in 0..n {
            let (r, c, l) = lattice.coords(i);
            groups[((l / sl) * tr + r / sr) * tc + c / sc].push(i as u32);
        }
        groups.retain(|g| !g.is_empty());
        if lattice.layers > 1 {
            // On 3-D lattices each block of 8 members is a 2 x 2 x 2 cube
            // where the tile allows (the AVX2 visit prunes blocks by their
            // balls, tighter for cubes than for runs of rows). Then node
            // order within each block (of `LANES` slots: every tile's run
            // starts at a multiple of `LANES`), which the vector visits'
            // tie rule needs (the first lane holding the minimum is the
            // lowest index); at a tile's odd edges a block holds parts of
            // two cubes, which the first sort alone leaves out of order.
            for g in &mut groups {
                g.sort_by_key(|&i| {
                    let (r, c, l) = lattice.coords(i as usize);
                    (l / 2, r / 2, c / 2, i)
                });
                for block in g.chunks_mut(LANES) {
                    block.sort_unstable();
                }
            }
        }
        let tiles = groups.len();
        let padded = tiles.div_ceil(LANES) * LANES;
        let mut ix = TileIndex {
            tiles,
            cx: vec![f64::INFINITY; padded],
            cy: vec![f64::INFINITY; padded],
            cz: vec![f64::INFINITY; padded],
            cw: vec![f64::INFINITY; padded],
            r: vec![0.0; padded],
            r_max: 0.0,
            cn: vec![f64::INFINITY; padded],
            start: Vec::with_capacity(tiles + 1),
            mx: Vec::new(),
            my: Vec::new(),
            mz: Vec::new(),
            mw: Vec::new(),
            mi: Vec::new(),
            bx: Vec::new(),
            by: Vec::new(),
            bz: Vec::new(),
            bw: Vec::new(),
            br: Vec::new(),
            max_abs: 0.0,
        };
        for (t, g) in groups.iter().enumerate() {
            let k = g.len() as f64;
            let mean = |c: &[f64]| g.iter().map(|&i| c[i as usize]).sum::<f64>() / k;
            let (cx, cy, cz, cw) = (mean(w.x), mean(w.y), mean(w.z), mean(w.w));
            let mut r: f64 = 0.0;
            ix.start.push(ix.mx.len());
            for &i in g {
                let i = i as usize;
                let p = [w.x[i], w.y[i], w.z[i], w.w[i]];
                if p.iter().any(|v| !v.is_finite()) {
                    return None;
                }
                ix.max_abs = p.iter().fold(ix.max_abs, |m, v| m.max(v.abs()));
                let d = ((p[0] - cx).powi(2) + (p[1] - cy).powi(2) + (p[2] - cz).powi(2) + (p[3] - cw).powi(2)).sqrt();
                r = r.max(d);
                ix.mx.push(p[0]);
                ix.my.push(p[1]);
                ix.mz.push(p[2]);
                ix.mw.push(p[3]);
                ix.mi.push(i as u32);
            }
            while !ix.mx.len().is_multiple_of(LANES) {
                for v in [&mut ix.mx, &mut ix.my, &mut ix.mz, &mut ix.mw] {
                    v.push(f64::INFINITY);
                }
                ix.mi.push(u32::MAX);
            }
            (ix.cx[t], ix.cy[t], ix.cz[t], ix.cw[t]) = (cx, cy, cz, cw);
            ix.r[t] = r * (1.0 + MARGIN) + f64::MIN_POSITIVE;
            ix.r_max = ix.r_max.max(ix.r[t]);
            ix.cn[t] = cx * cx + cy * cy + cz * cz + cw * cw;
        }
        ix.start.push(ix.mx.len());
        for o in (0..ix.mx.len()).step_by(LANES) {
            let real: Vec<usize> = (o..o + LANES).filter(|&s| ix.mi[s] != u32::MAX).collect();
            let k = real.len() as f64;
            let mean = |c: &[f64]| real.iter().map(|&s| c[s]).sum::<f64>() / k;
            let c = [mean(&ix.mx), mean(&ix.my), mean(&ix.mz), mean(&ix.mw)];
            let r = real
                .iter()
                .map(|&s| {
                    ((ix.mx[s] - c[0]).powi(2) + (ix.my[s] - c[1]).powi(2) + (ix.mz[s] - c[2]).powi(2) + (ix.mw[s] - c[3]).powi(2)).sqrt()
                })
                .fold(0.0f64, f64::max);
            ix.bx.push(c[0]);
            ix.by.push(c[1]);
            ix.bz.push(c[2]);
            ix.bw.push(c[3]);
            ix.br.push(r * (1.0 + MARGIN) + f64::MIN_POSITIVE);
        }
        for v in [&mut ix.bx, &mut ix.by, &mut ix.bz, &mut ix.bw] {
            v.extend([f64::INFINITY; 4]);
        }
        ix.br.extend([0.0; 4]);
        Some(ix)
    }

    /// Tiles in the index.
    pub fn tiles(&self) -> usize {
        self.tiles
    }

    /// `(index, exact distance, flipped)` as [`crate::kernels::winner_dot_screened`]
    /// gives it, or `None` when the query reaches too many tiles (or is not
    /// finite, or too large): then run the full search.
    pub fn winner(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
        self.winner_at(Level::best(), q, nearest)
    }

    /// [`TileIndex::winner`] with the kernels of `level` (the portable
    /// ones when this CPU lacks it): the same answers at every level.
    pub fn winner_at(&self, level: Level, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
        if !q.iter().all(|v| v.is_finite() && v.abs() <= 1e150) || self.max_abs > 1e150 {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        match level {
            // SAFETY: AVX-512F is supported (checked).
            Level::Avx512 if level.supported() => return unsafe { self.winner_avx512(q, nearest) },
            // SAFETY: AVX2 and FMA are supported (checked).
            Level::Avx2 if level.supported() => return unsafe { self.winner_avx2(q, nearest) },
            _ => {}
        }
        self.winner_portable(q, nearest)
    }

    /// [`TileIndex::winner_avx512`] on AVX2 (two halves of 4 lanes per
    /// block of 8): the same operations in the same order, so the same
    /// bounds and answers; it gives up at half the tiles in reach (not a
    /// third), and its visits skip member blocks out of reach
    /// ([`TileIndex::visit_avx2`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn winner_avx2(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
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
    #[cfg(target_arch = "x86_64")]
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

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn winner_avx512(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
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
    #[cfg(target_arch = "x86_64")]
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

    #[inline(always)]
    fn winner_portable(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
        let neg = [-q[0], -q[1], -q[2], -q[3]];
        let padded = self.cx.len();
        if padded > MAX_TILES {
            return None;
        }
        // Squared distances to the centres, both signs (on the stack,
        // written before they are read).
        let mut bp = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        let mut bn = std::mem::MaybeUninit::<[f64; MAX_TILES]>::uninit();
        // SAFETY: `padded <= MAX_TILES`; `centre_dists` writes every slot of
        // the slices before anything reads them (f64 has no invalid bits).
        let dp = unsafe { std::slice::from_raw_parts_mut(bp.as_mut_ptr().cast::<f64>(), padded) };
        let dn = unsafe { std::slice::from_raw_parts_mut(bn.as_mut_ptr().cast::<f64>(), padded) };
        centre_dists(&self.cx, &self.cy, &self.cz, &self.cw, q, dp);
        if nearest {
            centre_dists(&self.cx, &self.cy, &self.cz, &self.cw, neg, dn);
        } else {
            dn.fill(f64::INFINITY);
        }
        let argmin = |d: &[f64]| {
            let mut b = (0usize, f64::INFINITY);
            for (i, &v) in d.iter().enumerate() {
                if v < b.1 {
                    b = (i, v);
                }
            }
            b.0
        };
        let mut best_p = (usize::MAX, f64::INFINITY);
        let mut best_n = (usize::MAX, f64::INFINITY);
        let tp = argmin(dp);
        self.visit(tp, q, &mut best_p);
        let tn = if nearest {
            let t = argmin(dn);
            self.visit(t, neg, &mut best_n);
            t
        } else {
            usize::MAX
        };
        let m = self.max_abs.max(q.iter().fold(0.0f64, |m, v| m.max(v.abs()))).max(1e-150);
        let slack = MARGIN * m * m;
        let reach = (best_p.1.min(best_n.1) + slack).sqrt() * (1.0 + MARGIN);
        // Tiles in reach: count first (too many: give up), then visit.
        let within = |d: &[f64], t: usize| {
            let lim = self.r[t] + reach;
            d[t] <= lim * lim * (1.0 + MARGIN)
        };
        let limit = self.tiles.div_ceil(3);
        let mut count = 0;
        for t in 0..self.tiles {
            count += usize::from(t != tp && within(dp, t)) + usize::from(nearest && t != tn && within(dn, t));
        }
        if count > limit {
            return None;
        }
        for t in 0..self.tiles {
            if t != tp && within(dp, t) {
                self.visit(t, q, &mut best_p);
            }
            if nearest && t != tn && within(dn, t) {
                self.visit(t, neg, &mut best_n);
            }
        }
        if nearest && best_n.1 < best_p.1 {
            return Some((best_n.0, best_n.1, true));
        }
        (best_p.0 != usize::MAX).then_some((best_p.0, best_p.1, false))
    }

    /// Exact distances of tile `t`'s members; keeps the smallest `(d, index)`.
    #[inline(always)]
    fn visit(&self, t: usize, q: [f64; 4], best: &mut (usize, f64)) {
        let (a, b) = (self.start[t], self.start[t + 1]);
        let mut o = a;
        while o < b {
            // One block of LANES members: distances, then the running best.
            let mut d = [0.0f64; LANES];
            for (k, dk) in d.iter_mut().enumerate() {
                let dx = self.mx[o + k] - q[0];
                let dy = self.my[o + k] - q[1];
                let dz = self.mz[o + k] - q[2];
                let dw = self.mw[o + k] - q[3];
                *dk = dx * dx + dy * dy + dz * dz + dw * dw;
            }
            for (k, &dk) in d.iter().enumerate() {
                let i = self.mi[o + k];
                if i != u32::MAX && (dk < best.1 || (dk == best.1 && (i as usize) < best.0)) {
                    *best = (i as usize, dk);
                }
            }
            o += LANES;
        }
    }
}

#[inline(always)]
fn centre_dists(cx: &[f64], cy: &[f64], cz: &[f64], cw: &[f64], q: [f64; 4], out: &mut [f64]) {
    for i in 0..out.len() {
        let dx = cx[i] - q[0];
        let dy = cy[i] - q[1];
        let dz = cz[i] - q[2];
        let dw = cw[i] - q[3];
        out[i] = dx * dx + dy * dy + dz * dz + dw * dw;
    }
}
