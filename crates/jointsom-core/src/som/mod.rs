//! The paper's Kohonen self-organizing map over 4-vectors (quaternions).
//!
//! Protocol (Jenkins & Dacey, Table 1, as read in the project README):
//!
//! * a lattice of `rows x cols` (x `layers`, 1 for the paper's 2-D grid)
//!   nodes, each with a 4-D weight vector drawn uniformly from
//!   `(-init_range, init_range)`, not normalised;
//! * one epoch presents every pattern once, in an order shuffled by the
//!   seeded RNG;
//! * the winner is the node with the smallest squared Euclidean distance
//!   (ties: the lowest index);
//! * every node whose Chebyshev lattice distance to the winner is at most
//!   `floor(radius)` moves `w += lr * (x - w)`; at `lr = 1` it becomes `x`
//!   exactly (the formula's rounding can miss `x` by an ulp; see the
//!   `copies` module for how such epochs run);
//! * `lr` and `radius` follow the stepped [`Schedule`];
//! * training stops after an epoch `t >= 1` in which no pattern's winner
//!   differs from the previous epoch (converged; at most `tol * n` of them
//!   with a tolerance [`SomParams::tol`], 0 in the paper), or after
//!   `max_epochs`;
//!   only once the neighbourhood has shrunk to its final size
//!   ([`Schedule::final_neighbourhood`]). Before that, a map whose every
//!   neighbourhood covers it (sides up to 5 at radius 4) moves as one
//!   point (at `lr = 1`, exactly onto each pattern): its winners, all
//!   tied, stay the lowest index although the map has not settled.
//!
//! The map compares raw 4-vectors, so `q` and `-q` are different points to
//! it. Queries choose with [`SignMode`] how to treat that.

use crate::error::{invalid, Error, Result};
use crate::quat::Quat;
use column::Column;
use rayon::prelude::*;
use winner::{argmin_sq_dist_screened, norm32, Kernel, Weights, Weights32};

pub use crate::lattice::Lattice;
pub use training::{train, train_with_kernel, EpochReport, Schedule, SomParams, TrainSummary, TrainingRng};

pub mod column;
mod copies;
#[cfg(test)]
mod kernel_tests;
pub mod nudge;
#[cfg(test)]
mod tests;
pub mod tiles;
mod training;
pub mod winner;

/// How a query treats the sign of a quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SignMode {
    /// The paper's behaviour: the query is compared as given, so `-q` of a
    /// valid `q` lands far from the map.
    Strict,
    /// Compare both `q` and `-q` (the same rotation) and keep the closer:
    /// the distance is `min(|q - w|^2, |q + w|^2)`.
    #[default]
    Nearest,
}

/// The answer of a winner query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Winner {
    /// Index of the winning node.
    pub index: u32,
    /// Squared Euclidean distance to its weight vector.
    pub dist2: f64,
    /// Whether `-q` rather than `q` was the closer (only in `Nearest`).
    pub flipped: bool,
}

/// Weight arrays are padded to a multiple of this (two AVX-512 blocks).
const PAD: usize = 16;

/// A trained (or loaded) map: a lattice and one 4-D weight per node.
///
/// Weights are stored as four component arrays (structure of arrays) so the
/// winner search runs over contiguous memory, with the fastest
/// [`Kernel`] this CPU supports (all kernels give identical answers).
/// f32 copies of the arrays, kept in sync, serve the screening kernels.
#[derive(Clone, Debug)]
pub struct Som {
    lattice: Lattice,
    kernel: Kernel,
    /// Real node count; the component arrays are padded past it.
    n: usize,
    wx: Column<f64>,
    wy: Column<f64>,
    wz: Column<f64>,
    ww: Column<f64>,
    /// `w? as f32`, element for element (padding: +inf too).
    fx: Column<f32>,
    fy: Column<f32>,
    fz: Column<f32>,
    fw: Column<f32>,
    /// The f32 copies' squared norms ([`crate::som::winner::Norms32`]; padding
    /// +inf), kept with them for the training screen.
    sq32: Column<f32>,
    /// An upper bound on `|component|` of every real node's weights: exact
    /// at construction, raised (never lowered) as nodes move.
    max_abs: f64,
    /// f32 squared norms for the one-pass query screen
    /// ([`crate::som::winner::winner_dot_screened`]), computed on first use and
    /// dropped whenever a node moves.
    norms: std::sync::OnceLock<Vec<f32>>,
    /// The exact tile index of [`crate::som::tiles`], likewise.
    tiles: std::sync::OnceLock<Option<crate::som::tiles::TileIndex>>,
    use_tiles: bool,
    /// Each prototype normalised, for [`Som::correct_all`]; likewise.
    units: std::sync::OnceLock<Vec<Result<Quat>>>,
}

/// Equal lattice, kernel and weights; the f32 copies and `max_abs` are
/// derived caches and do not take part.
impl PartialEq for Som {
    fn eq(&self, other: &Som) -> bool {
        self.lattice == other.lattice
            && self.kernel == other.kernel
            && self.n == other.n
            && self.wx == other.wx
            && self.wy == other.wy
            && self.wz == other.wz
            && self.ww == other.ww
    }
}

impl Som {
    /// A map with the given weights, one per node in index order.
    ///
    /// # Errors
    /// A bad lattice, a count that does not match it, or a non-finite weight.
    pub fn from_prototypes(lattice: Lattice, prototypes: &[Quat]) -> Result<Som> {
        lattice.check()?;
        if prototypes.len() != lattice.len() {
            return Err(Error::LengthMismatch { what: "prototypes against lattice nodes", left: prototypes.len(), right: lattice.len() });
        }
        if let Some(i) = prototypes.iter().position(|p| !p.is_finite()) {
            return Err(Error::NonFinite { what: "prototype", index: i });
        }
        // Pad to a whole number of SIMD blocks with +inf weights: their
        // distance is +inf, so they never win and the kernels need no tail.
        let padded = prototypes.len().div_ceil(PAD) * PAD;
        let column = |f: fn(&Quat) -> f64| Column::padded(prototypes.iter().map(f), padded, f64::INFINITY);
        let (wx, wy, wz, ww) = (column(|p| p.x), column(|p| p.y), column(|p| p.z), column(|p| p.w));
        let single = |v: &Column<f64>| Column::padded(v.iter().map(|&c| c as f32), padded, f32::INFINITY);
        let (fx, fy, fz, fw) = (single(&wx), single(&wy), single(&wz), single(&ww));
        let sq32 = Column::padded((0..prototypes.len()).map(|i| norm32([fx[i], fy[i], fz[i], fw[i]])), padded, f32::INFINITY);
        let max_abs = prototypes.iter().fold(0.0f64, |m, p| m.max(p.x.abs()).max(p.y.abs()).max(p.z.abs()).max(p.w.abs()));
        Ok(Som {
            lattice,
            kernel: Kernel::detect(),
            n: prototypes.len(),
            fx,
            fy,
            fz,
            fw,
            sq32,
            wx,
            wy,
            wz,
            ww,
            max_abs,
            norms: std::sync::OnceLock::new(),
            tiles: std::sync::OnceLock::new(),
            use_tiles: true,
            units: std::sync::OnceLock::new(),
        })
    }

    /// The shape of the map.
    pub fn lattice(&self) -> Lattice {
        self.lattice
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the map has no nodes (never true: a lattice has at least one).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The weight vector of node `i`.
    #[inline]
    pub fn prototype(&self, i: usize) -> Quat {
        Quat::from_xyzw(self.wx[i], self.wy[i], self.wz[i], self.ww[i])
    }

    /// All weight vectors, in node order.
    pub fn prototypes(&self) -> Vec<Quat> {
        (0..self.len()).map(|i| self.prototype(i)).collect()
    }

    /// The strict winner: smallest squared distance, ties to the lowest index.
    #[inline]
    pub fn winner_strict(&self, q: Quat) -> (usize, f64) {
        let w = Weights { x: &self.wx, y: &self.wy, z: &self.wz, w: &self.ww };
        let s = Weights32 { x: &self.fx, y: &self.fy, z: &self.fz, w: &self.fw, max_abs: self.max_abs };
        argmin_sq_dist_screened(self.kernel, w, Some(s), q.to_array())
    }

    /// The winner-search kernel in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Uses another kernel (for tests and benchmarks; answers are the same).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Result<()> {
        if !Kernel::available().contains(&kernel) {
            return Err(invalid("kernel", "a kernel this CPU supports", kernel.name()));
        }
        self.kernel = kernel;
        Ok(())
    }

    /// The winner of `q` under `mode`.
    #[inline]
    pub fn winner(&self, q: Quat, mode: SignMode) -> Winner {
        if self.use_tiles {
            let tiles = self.tiles.get_or_init(|| {
                let w = Weights { x: &self.wx, y: &self.wy, z: &self.wz, w: &self.ww };
                crate::som::tiles::TileIndex::build(self.lattice, w, self.n)
            });
            if let Some((i, d, flipped)) = tiles.as_ref().and_then(|t| t.winner(q.to_array(), mode == SignMode::Nearest)) {
                return Winner { index: i as u32, dist2: d, flipped };
            }
        }
        self.winner_screened(q, mode)
    }

    /// Queries use the tile index (default true; answers are the same).
    pub fn set_use_tiles(&mut self, on: bool) {
        self.use_tiles = on;
    }

    /// [`Som::winner`] without the tile index: the one-pass screen where
    /// the kernel has one, else one search per sign.
    pub fn winner_screened(&self, q: Quat, mode: SignMode) -> Winner {
        if self.kernel == Kernel::AVX512_F32 {
            let w = Weights { x: &self.wx, y: &self.wy, z: &self.wz, w: &self.ww };
            let s = Weights32 { x: &self.fx, y: &self.fy, z: &self.fz, w: &self.fw, max_abs: self.max_abs };
            let norms = self.norms.get_or_init(|| crate::som::winner::norms32(w));
            let (i, d, flipped) =
                crate::som::winner::winner_dot_screened(self.kernel, w, s, norms, q.to_array(), mode == SignMode::Nearest);
            return Winner { index: i as u32, dist2: d, flipped };
        }
        self.winner_two_pass(q, mode)
    }

    /// [`Som::winner`] by one search per sign (the reference the one-pass
    /// screen is tested against).
    pub fn winner_two_pass(&self, q: Quat, mode: SignMode) -> Winner {
        let (i, d) = self.winner_strict(q);
        if mode == SignMode::Strict {
            return Winner { index: i as u32, dist2: d, flipped: false };
        }
        let (j, e) = self.winner_strict(-q);
        // Ties between the signs keep q as given.
        if e < d {
            Winner { index: j as u32, dist2: e, flipped: true }
        } else {
            Winner { index: i as u32, dist2: d, flipped: false }
        }
    }

    /// The winners of many queries, in parallel on the current rayon pool.
    /// The answer for each query does not depend on the thread count.
    pub fn winners(&self, qs: &[Quat], mode: SignMode) -> Vec<Winner> {
        qs.par_iter().with_min_len(512).map(|&q| self.winner(q, mode)).collect()
    }

    /// [`Som::winners`] written straight into three output columns (index,
    /// squared distance, flipped), in parallel.
    ///
    /// # Panics
    /// If an output's length differs from `qs`.
    pub fn winners_into(&self, qs: &[Quat], mode: SignMode, index: &mut [u32], dist2: &mut [f64], flipped: &mut [bool]) {
        assert!(index.len() == qs.len() && dist2.len() == qs.len() && flipped.len() == qs.len(), "output lengths");
        const CHUNK: usize = 2048;
        qs.par_chunks(CHUNK).zip(index.par_chunks_mut(CHUNK)).zip(dist2.par_chunks_mut(CHUNK)).zip(flipped.par_chunks_mut(CHUNK)).for_each(
            |(((q, i), d), f)| {
                for k in 0..q.len() {
                    let w = self.winner(q[k], mode);
                    (i[k], d[k], f[k]) = (w.index, w.dist2, w.flipped);
                }
            },
        );
    }

    /// `f` of each query's winner, written into `out` in parallel (for
    /// callers that keep one column, such as NumPy's `intp` indices,
    /// without a second pass).
    ///
    /// # Panics
    /// If `out`'s length differs from `qs`.
    pub fn winners_map_into<T: Send>(&self, qs: &[Quat], mode: SignMode, out: &mut [T], f: impl Fn(Winner) -> T + Sync) {
        assert_eq!(out.len(), qs.len(), "output length");
        const CHUNK: usize = 2048;
        qs.par_chunks(CHUNK).zip(out.par_chunks_mut(CHUNK)).for_each(|(q, o)| {
            for (q, o) in q.iter().zip(o.iter_mut()) {
                *o = f(self.winner(*q, mode));
            }
        });
    }

    /// Each prototype normalised (computed once, on first use).
    fn unit_prototypes(&self) -> &[Result<Quat>] {
        self.units.get_or_init(|| (0..self.len()).map(|i| self.prototype(i).try_normalize()).collect())
    }

    /// The paper's correction of one query (as [`Self::correct_all`]).
    ///
    /// # Errors
    /// A winning prototype of zero norm.
    pub fn correct(&self, q: Quat, mode: SignMode) -> Result<Quat> {
        let i = self.winner(q, mode).index as usize;
        self.unit_prototypes()[i].clone().map_err(|e| crate::quat::with_index(e, i))
    }

    /// The paper's correction of each query: its winner's weights,
    /// normalised (each prototype once), in parallel.
    ///
    /// # Errors
    /// A winning prototype of zero norm.
    pub fn correct_all(&self, qs: &[Quat], mode: SignMode) -> Result<Vec<Quat>> {
        let unit = self.unit_prototypes();
        if unit.iter().all(|u| u.is_ok()) {
            // Every prototype has a direction (the usual case): an indexed
            // collect, written in place, with no error to carry.
            let mut out = Vec::with_capacity(qs.len());
            qs.par_iter()
                .with_min_len(2048)
                .map(|&q| match unit[self.winner(q, mode).index as usize] {
                    Ok(u) => u,
                    Err(_) => unreachable!("checked above"),
                })
                .collect_into_vec(&mut out);
            return Ok(out);
        }
        qs.par_iter()
            .with_min_len(2048)
            .map(|&q| {
                let i = self.winner(q, mode).index as usize;
                unit[i].clone().map_err(|e| crate::quat::with_index(e, i))
            })
            .collect()
    }

    /// The best and second-best nodes of `q` (distinct; a 1-node map gives
    /// the same node twice).
    pub fn best_two(&self, q: Quat, mode: SignMode) -> (usize, usize) {
        let q = if mode == SignMode::Nearest && self.winner(q, mode).flipped { -q } else { q };
        let mut b = (f64::INFINITY, 0usize);
        let mut s = (f64::INFINITY, 0usize);
        for i in 0..self.len() {
            let d = {
                let p = self.prototype(i);
                let (dx, dy, dz, dw) = (p.x - q.x, p.y - q.y, p.z - q.z, p.w - q.w);
                dx * dx + dy * dy + dz * dz + dw * dw
            };
            if d < b.0 {
                s = b;
                b = (d, i);
            } else if d < s.0 {
                s = (d, i);
            }
        }
        if self.len() == 1 {
            s.1 = b.1;
        }
        (b.1, s.1)
    }

    /// The mean Euclidean distance from each query to its winner's weights.
    ///
    /// # Errors
    /// [`Error::Empty`] for no queries.
    pub fn quantization_error(&self, qs: &[Quat], mode: SignMode) -> Result<f64> {
        if qs.is_empty() {
            return Err(Error::Empty { what: "quaternions" });
        }
        let s: f64 = self.winners(qs, mode).iter().map(|w| w.dist2.sqrt()).sum();
        Ok(s / qs.len() as f64)
    }

    /// The fraction of queries whose best and second-best nodes are not
    /// lattice neighbours (Chebyshev distance > 1, so diagonals count as
    /// neighbours, matching the square neighbourhood used in training).
    ///
    /// # Errors
    /// [`Error::Empty`] for no queries.
    pub fn topographic_error(&self, qs: &[Quat], mode: SignMode) -> Result<f64> {
        if qs.is_empty() {
            return Err(Error::Empty { what: "quaternions" });
        }
        let bad: usize = qs
            .par_iter()
            .with_min_len(256)
            .map(|&q| {
                let (a, b) = self.best_two(q, mode);
                usize::from(self.lattice.chebyshev(a, b) > 1)
            })
            .sum();
        Ok(bad as f64 / qs.len() as f64)
    }
}
