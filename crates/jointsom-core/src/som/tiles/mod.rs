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
//! [`crate::som::winner::argmin_sq_dist`].
//!
//! Pruning is conservative: a tile is skipped only if `dc > r + sqrt(B)`
//! holds with relative and absolute margins of 1e-9 (f64 rounding of `dc`,
//! `r` and the exact distances is below 1e-14 of `M^2`, `M` bounding every
//! component), `B` being the best distance of either sign so far. When
//! more than a third of the tiles stay in reach (half with AVX2, whose
//! visits also skip the blocks of 8 members out of reach; an untrained,
//! disordered map), [`TileIndex::winner`] returns `None` and the caller
//! runs the full screened scan instead.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod portable;

use super::winner::Weights;
use crate::lattice::Lattice;
use crate::simd::Level;

/// Lanes per block of the vectorised loops (tile centres and members are
/// padded to whole blocks with +inf weights, which are never candidates).
const LANES: usize = 8;
/// Relative and absolute (in units of `M^2`) margins of the pruning test.
const MARGIN: f64 = 1e-9;
/// Largest (padded) tile count searched on the stack; larger indexes fall
/// back to the full scan.
const MAX_TILES: usize = 1024;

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

    /// `(index, exact distance, flipped)` as [`crate::som::winner::winner_dot_screened`]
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
}
