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
use crate::kernels::{argmin_sq_dist_screened, argmin_sq_dist_ties_dot, norm32, nudge_box, Column, Kernel, Norms32, Weights, Weights32};
use crate::quat::{check_all, Quat};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

mod copies;

/// The shape of the map: `rows x cols x layers` nodes (layers = 1: 2-D).
///
/// Node `(r, c, l)` has index `(l * rows + r) * cols + c`, so a 2-D map is
/// row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lattice {
    pub rows: usize,
    pub cols: usize,
    pub layers: usize,
}

impl Lattice {
    /// A 2-D lattice of `rows x cols` nodes.
    pub const fn grid(rows: usize, cols: usize) -> Self {
        Lattice { rows, cols, layers: 1 }
    }

    /// A 3-D lattice.
    pub const fn cube(rows: usize, cols: usize, layers: usize) -> Self {
        Lattice { rows, cols, layers }
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.rows * self.cols * self.layers
    }

    /// Whether the lattice has no nodes (never true once checked).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The lattice coordinates `(row, col, layer)` of node `i`.
    #[inline]
    pub fn coords(&self, i: usize) -> (usize, usize, usize) {
        let c = i % self.cols;
        let rl = i / self.cols;
        (rl % self.rows, c, rl / self.rows)
    }

    /// The Chebyshev (chessboard) distance between two nodes.
    pub fn chebyshev(&self, a: usize, b: usize) -> usize {
        let (ra, ca, la) = self.coords(a);
        let (rb, cb, lb) = self.coords(b);
        ra.abs_diff(rb).max(ca.abs_diff(cb)).max(la.abs_diff(lb))
    }

    /// Checks that every side is at least 1 and the node count fits `u32`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the side.
    pub fn check(&self) -> Result<()> {
        for (name, v) in [("rows", self.rows), ("cols", self.cols), ("layers", self.layers)] {
            if v == 0 {
                return Err(invalid(name, "an integer >= 1", v));
            }
        }
        let n = self.rows.checked_mul(self.cols).and_then(|v| v.checked_mul(self.layers));
        match n {
            Some(n) if n <= u32::MAX as usize => Ok(()),
            _ => Err(invalid(
                "rows * cols * layers",
                format!("at most {} nodes", u32::MAX),
                format!("{} x {} x {}", self.rows, self.cols, self.layers),
            )),
        }
    }
}

/// The stepped learning-rate and neighbourhood schedule of the paper's
/// Table 1: at epoch `t`,
/// `lr = max(lr_min, lr_initial * lr_factor^floor(t / lr_period))` and
/// `radius = max(radius_min, radius_initial * radius_factor^floor(t / radius_period))`.
/// The neighbourhood used is `floor(radius)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    pub lr_initial: f64,
    pub lr_min: f64,
    pub lr_factor: f64,
    pub lr_period: usize,
    pub radius_initial: f64,
    pub radius_min: f64,
    pub radius_factor: f64,
    pub radius_period: usize,
}

impl Default for Schedule {
    /// The paper's values: lr 1.0 halving every 10 epochs down to 0.02;
    /// radius 4.0 halving every 10 epochs down to 0 (4, 2, 1, then the
    /// winner only).
    fn default() -> Self {
        Schedule {
            lr_initial: 1.0,
            lr_min: 0.02,
            lr_factor: 0.5,
            lr_period: 10,
            radius_initial: 4.0,
            radius_min: 0.0,
            radius_factor: 0.5,
            radius_period: 10,
        }
    }
}

impl Schedule {
    /// The learning rate at epoch `t`.
    pub fn learning_rate(&self, t: usize) -> f64 {
        stepped(self.lr_initial, self.lr_factor, self.lr_period, self.lr_min, t)
    }

    /// The (real) neighbourhood radius at epoch `t`.
    pub fn radius(&self, t: usize) -> f64 {
        stepped(self.radius_initial, self.radius_factor, self.radius_period, self.radius_min, t)
    }

    /// The integer neighbourhood used at epoch `t`: `floor(radius(t))`.
    pub fn neighbourhood(&self, t: usize) -> usize {
        self.radius(t).floor() as usize
    }

    /// The neighbourhood the schedule ends at: `floor(radius_min)` when
    /// the radius shrinks (`radius_factor < 1`), else `floor(radius_initial)`.
    /// Training counts as converged only in an epoch with this
    /// neighbourhood.
    pub fn final_neighbourhood(&self) -> usize {
        let r = if self.radius_factor < 1.0 { self.radius_min } else { self.radius_initial.max(self.radius_min) };
        r.floor() as usize
    }

    /// Checks every field's range.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad field.
    pub fn check(&self) -> Result<()> {
        let unit = |name: &'static str, v: f64, lo_open: bool| -> Result<()> {
            let ok = v.is_finite() && v <= 1.0 && if lo_open { v > 0.0 } else { v >= 0.0 };
            if ok {
                Ok(())
            } else {
                let range = if lo_open { "a number in (0, 1]" } else { "a number in [0, 1]" };
                Err(invalid(name, range, v))
            }
        };
        unit("lr_initial", self.lr_initial, true)?;
        unit("lr_min", self.lr_min, false)?;
        unit("lr_factor", self.lr_factor, true)?;
        if self.lr_min > self.lr_initial {
            return Err(invalid("lr_min", format!("at most lr_initial ({})", self.lr_initial), self.lr_min));
        }
        let nonneg = |name: &'static str, v: f64| -> Result<()> {
            if v.is_finite() && (0.0..1e6).contains(&v) {
                Ok(())
            } else {
                Err(invalid(name, "a finite number in [0, 1e6)", v))
            }
        };
        nonneg("radius_initial", self.radius_initial)?;
        nonneg("radius_min", self.radius_min)?;
        unit("radius_factor", self.radius_factor, true)?;
        if self.radius_min > self.radius_initial {
            return Err(invalid("radius_min", format!("at most radius_initial ({})", self.radius_initial), self.radius_min));
        }
        for (name, v) in [("lr_period", self.lr_period), ("radius_period", self.radius_period)] {
            if v == 0 {
                return Err(invalid(name, "an integer >= 1", v));
            }
        }
        Ok(())
    }
}

fn stepped(initial: f64, factor: f64, period: usize, min: f64, t: usize) -> f64 {
    let k = (t / period).min(i32::MAX as usize) as i32;
    (initial * factor.powi(k)).max(min)
}

/// Everything that defines one training run, apart from the data and seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SomParams {
    pub lattice: Lattice,
    pub schedule: Schedule,
    /// Stop after this many epochs if not converged (paper: 10,000).
    pub max_epochs: usize,
    /// Initial weights are uniform in `(-init_range, init_range)` (paper: 0.1).
    pub init_range: f64,
    /// Convergence tolerance: an epoch at the final neighbourhood counts
    /// as converged when at most `tol * n` of the `n` patterns changed
    /// winner (paper: 0, no pattern). With many patterns per node (about
    /// 20 and more) a few patterns on the borders between nodes keep
    /// changing at the final learning rate, so the paper's rule never
    /// holds and training runs to `max_epochs`; a tolerance of about 1e-3
    /// to 2e-2 (the share that keeps changing) stops it once settled.
    pub tol: f64,
}

impl Default for SomParams {
    /// The paper's 900-node (30 x 30) configuration.
    fn default() -> Self {
        SomParams { lattice: Lattice::grid(30, 30), schedule: Schedule::default(), max_epochs: 10_000, init_range: 0.1, tol: 0.0 }
    }
}

impl SomParams {
    /// Whether epoch `t`'s neighbourhood reaches on the lattice what the
    /// schedule's final one does ([`Schedule::final_neighbourhood`], both
    /// capped at the lattice's longest side less one, beyond which a
    /// neighbourhood covers the same nodes): the epochs that may count as
    /// converged.
    pub fn at_final_neighbourhood(&self, t: usize) -> bool {
        let l = self.lattice;
        let span = l.rows.max(l.cols).max(l.layers).saturating_sub(1);
        self.schedule.neighbourhood(t).min(span) == self.schedule.final_neighbourhood().min(span)
    }

    /// Checks every parameter (linfa's `ParamGuard` habit).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad one.
    pub fn check(&self) -> Result<()> {
        self.lattice.check()?;
        self.schedule.check()?;
        if self.max_epochs == 0 {
            return Err(invalid("max_epochs", "an integer >= 1", self.max_epochs));
        }
        if !(self.init_range.is_finite() && self.init_range > 0.0) {
            return Err(invalid("init_range", "a finite number > 0", self.init_range));
        }
        if !(self.tol.is_finite() && (0.0..1.0).contains(&self.tol)) {
            return Err(invalid("tol", "a number in [0, 1) (0: the paper's rule, no winner changes)", self.tol));
        }
        Ok(())
    }
}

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

/// What the progress callback sees after each epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochReport {
    /// The epoch just finished, from 0.
    pub epoch: usize,
    pub max_epochs: usize,
    pub learning_rate: f64,
    pub neighbourhood: usize,
    /// Patterns whose winner differs from the previous epoch (all, at 0).
    pub changed: usize,
}

/// The outcome of training.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSummary {
    /// Epochs run.
    pub n_epochs: usize,
    /// Whether training stopped because no winner changed (at most
    /// `tol * n`).
    pub converged: bool,
    /// Winners that changed in the last epoch.
    pub changed_last: usize,
    /// Each pattern's winner in the last epoch.
    pub winners: Vec<u32>,
}

/// The random stream of a training run: the initial weights, then one
/// shuffled order per epoch, all from `Pcg64Mcg::seed_from_u64(seed)`.
///
/// Public so that an independent implementation can replay a run exactly.
pub struct TrainingRng {
    rng: Pcg64Mcg,
}

impl TrainingRng {
    pub fn new(seed: u64) -> Self {
        TrainingRng { rng: Pcg64Mcg::seed_from_u64(seed) }
    }

    /// `n_nodes` weight vectors, components uniform in `(-range, range)`,
    /// drawn node by node in `x, y, z, w` order.
    pub fn initial_weights(&mut self, n_nodes: usize, range: f64) -> Vec<Quat> {
        (0..n_nodes)
            .map(|_| {
                let mut c = [0.0; 4];
                for v in c.iter_mut() {
                    *v = self.rng.random_range(-range..range);
                }
                Quat::from_xyzw(c[0], c[1], c[2], c[3])
            })
            .collect()
    }

    /// Fills `order` with a fresh permutation of `0..order.len()`.
    pub fn next_order(&mut self, order: &mut [u32]) {
        for (i, o) in order.iter_mut().enumerate() {
            *o = i as u32;
        }
        order.shuffle(&mut self.rng);
    }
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
    /// The f32 copies' squared norms ([`crate::kernels::Norms32`]; padding
    /// +inf), kept with them for the training screen.
    sq32: Column<f32>,
    /// An upper bound on `|component|` of every real node's weights: exact
    /// at construction, raised (never lowered) as nodes move.
    max_abs: f64,
    /// f32 squared norms for the one-pass query screen
    /// ([`crate::kernels::winner_dot_screened`]), computed on first use and
    /// dropped whenever a node moves.
    norms: std::sync::OnceLock<Vec<f32>>,
    /// The exact tile index of [`crate::index`], likewise.
    tiles: std::sync::OnceLock<Option<crate::index::TileIndex>>,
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

    pub fn lattice(&self) -> Lattice {
        self.lattice
    }

    pub fn len(&self) -> usize {
        self.n
    }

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
                crate::index::TileIndex::build(self.lattice, w, self.n)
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
        if self.kernel == Kernel::Avx512F32 {
            let w = Weights { x: &self.wx, y: &self.wy, z: &self.wz, w: &self.ww };
            let s = Weights32 { x: &self.fx, y: &self.fy, z: &self.fz, w: &self.fw, max_abs: self.max_abs };
            let norms = self.norms.get_or_init(|| crate::kernels::norms32(w));
            let (i, d, flipped) = crate::kernels::winner_dot_screened(self.kernel, w, s, norms, q.to_array(), mode == SignMode::Nearest);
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

    /// One pattern presentation: find the winner, move its neighbourhood
    /// (`boxes[winner]`, or only the winner when `boxes` is empty).
    /// Returns the winner.
    #[inline]
    fn present(&mut self, x: Quat, lr: f64, boxes: &[NodeBox]) -> usize {
        if self.norms.get().is_some() || self.tiles.get().is_some() || self.units.get().is_some() {
            self.norms = std::sync::OnceLock::new();
            self.tiles = std::sync::OnceLock::new();
            self.units = std::sync::OnceLock::new();
        }
        // Learning rate 1 copies x into whole neighbourhoods: ties, for
        // which the dot-product screen (`|w|^2 - 2 w.q`, see
        // `argmin_sq_dist_ties_dot`) suits better than the kernel's own.
        // On AVX2 it is also faster in every other phase (four fused
        // multiply-adds a block against twelve operations and the key
        // packing of `Kernel::Avx2F32`'s screen; the winner-only phase of
        // `examples/train_speed.rs` 284 -> 208 ns per presentation on an
        // AMD EPYC). The same winner either way.
        let dot = (lr == 1.0 && !boxes.is_empty()) || self.kernel == Kernel::Avx2F32;
        let (win, _) = if dot {
            let w = Weights { x: &self.wx, y: &self.wy, z: &self.wz, w: &self.ww };
            let s = Weights32 { x: &self.fx, y: &self.fy, z: &self.fz, w: &self.fw, max_abs: self.max_abs };
            argmin_sq_dist_ties_dot(self.kernel, w, s, Norms32(&self.sq32), x.to_array())
        } else {
            self.winner_strict(x)
        };
        // Keep `max_abs` a bound for the f32 screen without looking at the
        // moved weights: for `lr` in [0, 1] each new component is the convex
        // mix `(1 - lr) w + lr x` plus rounding, and three f64 roundings
        // (v = 2^-53) give `|w'| <= max(|w|, |x|) (1 + 5v + O(v^2))`, below
        // `max(max_abs, |x|) (1 + 2^-50)` even after that product rounds.
        // (Underflow only adds errors far below the screen's 2^-40 floor.)
        // The bound grows by a factor 1 + 2^-50 per presentation, 1e-7 over
        // 1e9 presentations; it does not depend on the winner, so it stays
        // off the search's critical path.
        debug_assert!((0.0..=1.0).contains(&lr));
        self.raise_max_abs(x);
        let Some(b) = boxes.get(win) else {
            // Winner only (most epochs). At lr = 1 the node becomes x
            // exactly (`w + (x - w)` can miss it by an ulp).
            if lr == 1.0 {
                (self.wx[win], self.wy[win], self.wz[win], self.ww[win]) = (x.x, x.y, x.z, x.w);
            } else {
                self.wx[win] += lr * (x.x - self.wx[win]);
                self.wy[win] += lr * (x.y - self.wy[win]);
                self.wz[win] += lr * (x.z - self.wz[win]);
                self.ww[win] += lr * (x.w - self.ww[win]);
            }
            (self.fx[win], self.fy[win]) = (self.wx[win] as f32, self.wy[win] as f32);
            (self.fz[win], self.fw[win]) = (self.wz[win] as f32, self.ww[win] as f32);
            self.sq32[win] = norm32([self.fx[win], self.fy[win], self.fz[win], self.fw[win]]);
            return win;
        };
        let layer = self.lattice.rows * self.lattice.cols;
        for li in 0..b.layers as usize {
            let w = [&mut self.wx[..], &mut self.wy[..], &mut self.wz[..], &mut self.ww[..]];
            let f = [&mut self.fx[..], &mut self.fy[..], &mut self.fz[..], &mut self.fw[..]];
            let start = b.start as usize + li * layer;
            nudge_box(self.kernel, w, f, &mut self.sq32, x.to_array(), lr, start, self.lattice.cols, b.rows as usize, b.cols as usize);
        }
        win
    }

    /// Keeps `max_abs` a bound after a presentation of `x` (see `present`).
    #[inline]
    fn raise_max_abs(&mut self, x: Quat) {
        let xm = x.x.abs().max(x.y.abs()).max(x.z.abs().max(x.w.abs()));
        self.max_abs = self.max_abs.max(xm) * (1.0 + 4.0 * f64::EPSILON);
    }

    /// The map as slots of copies, for epochs at learning rate 1
    /// ([`copies`]).
    fn copies(&self) -> copies::Copies {
        let n = self.n;
        copies::Copies::new(self.lattice, [&self.wx[..n], &self.wy[..n], &self.wz[..n], &self.ww[..n]], self.kernel)
    }

    /// Writes the weights back from `c` (with their f32 copies and norms).
    fn set_from_copies(&mut self, c: &copies::Copies) {
        self.norms = std::sync::OnceLock::new();
        self.tiles = std::sync::OnceLock::new();
        self.units = std::sync::OnceLock::new();
        for i in 0..self.n {
            let [x, y, z, w] = c.weights(i);
            (self.wx[i], self.wy[i], self.wz[i], self.ww[i]) = (x, y, z, w);
            (self.fx[i], self.fy[i], self.fz[i], self.fw[i]) = (x as f32, y as f32, z as f32, w as f32);
            self.sq32[i] = norm32([self.fx[i], self.fy[i], self.fz[i], self.fw[i]]);
        }
    }
}

/// The lattice neighbourhood of one node within some radius, clipped to
/// the lattice: `layers` layers of `rows` runs of `cols` nodes, the first
/// starting at node `start`. Tabulated per node for each radius in use, so
/// a presentation does no integer division on its critical path.
#[derive(Clone, Copy, Debug)]
struct NodeBox {
    start: u32,
    rows: u32,
    cols: u32,
    layers: u32,
}

/// Every node's neighbourhood box for `radius` (empty for radius 0).
fn node_boxes(l: Lattice, radius: usize) -> Vec<NodeBox> {
    if radius == 0 {
        return Vec::new();
    }
    (0..l.len())
        .map(|i| {
            let (r0, c0, l0) = l.coords(i);
            let (r1, c1, k1) = (r0.saturating_sub(radius), c0.saturating_sub(radius), l0.saturating_sub(radius));
            let (r2, c2, k2) = ((r0 + radius).min(l.rows - 1), (c0 + radius).min(l.cols - 1), (l0 + radius).min(l.layers - 1));
            // Node counts fit u32 (checked by `Lattice::check`).
            NodeBox {
                start: ((k1 * l.rows + r1) * l.cols + c1) as u32,
                rows: (r2 - r1 + 1) as u32,
                cols: (c2 - c1 + 1) as u32,
                layers: (k2 - k1 + 1) as u32,
            }
        })
        .collect()
}

/// Trains a map on `data` with the paper's protocol (see the module docs).
///
/// `progress` is called after every epoch; returning `false` stops training
/// with [`Error::Cancelled`]. The same `params`, `data` and `seed` give
/// bit-identical weights.
///
/// # Errors
/// Bad parameters, empty data, more than `u32::MAX` patterns, a non-finite
/// or zero row, or cancellation.
///
/// # Examples
/// ```
/// use jointsom_core::quat::Quat;
/// use jointsom_core::som::{train, Lattice, SomParams};
/// let data: Vec<Quat> = (0..50)
///     .map(|i| Quat::from_axis_angle(jointsom_core::quat::Vec3::Z, i as f64 * 0.02))
///     .collect();
/// let params = SomParams { lattice: Lattice::grid(4, 4), ..SomParams::default() };
/// let (som, summary) = train(&params, &data, 7, &mut |_| true).unwrap();
/// assert_eq!(som.len(), 16);
/// assert!(summary.n_epochs >= 2);
/// ```
pub fn train(params: &SomParams, data: &[Quat], seed: u64, progress: &mut dyn FnMut(&EpochReport) -> bool) -> Result<(Som, TrainSummary)> {
    train_with_kernel(params, data, seed, Kernel::detect(), progress)
}

/// [`train`] with a chosen winner-search kernel. Every kernel gives
/// bit-identical results; this exists to test and measure that.
///
/// # Errors
/// As [`train`], and [`Error::InvalidParameter`] for a kernel this CPU
/// cannot run.
pub fn train_with_kernel(
    params: &SomParams,
    data: &[Quat],
    seed: u64,
    kernel: Kernel,
    progress: &mut dyn FnMut(&EpochReport) -> bool,
) -> Result<(Som, TrainSummary)> {
    params.check()?;
    if data.is_empty() {
        return Err(Error::Empty { what: "training quaternions" });
    }
    if data.len() > u32::MAX as usize {
        return Err(invalid("training quaternions", format!("at most {} rows", u32::MAX), data.len()));
    }
    check_all(data)?;

    let mut rng = TrainingRng::new(seed);
    let init = rng.initial_weights(params.lattice.len(), params.init_range);
    let mut som = Som::from_prototypes(params.lattice, &init)?;
    som.set_kernel(kernel)?;
    let n = data.len();
    let mut order = vec![0u32; n];
    let mut winners = vec![u32::MAX; n];
    let mut summary = TrainSummary { n_epochs: 0, converged: false, changed_last: n, winners: Vec::new() };

    let mut boxes: (usize, Vec<NodeBox>) = (0, Vec::new());
    // The map as copies, kept across consecutive epochs at lr = 1.
    let mut kept: Option<copies::Copies> = None;
    for t in 0..params.max_epochs {
        let lr = params.schedule.learning_rate(t);
        let radius = params.schedule.neighbourhood(t);
        if radius != boxes.0 {
            boxes = (radius, node_boxes(params.lattice, radius));
        }
        rng.next_order(&mut order);
        let mut changed = 0usize;
        // Each pattern is read one presentation ahead: the shuffled order
        // reads the data at random (from L2 or memory), and a load issued
        // at the start of a presentation is there when the next begins.
        let mut next = data[order[0] as usize];
        if lr == 1.0 && radius > 0 {
            // Whole boxes become copies of the patterns: the map is kept as
            // its few distinct vectors for the epoch (same winners and
            // weights, see `copies`). The weights are written back after
            // every epoch, and the copies kept for the next.
            let c = kept.get_or_insert_with(|| som.copies());
            for (k, &p) in order.iter().enumerate() {
                let p = p as usize;
                let x = next;
                next = data[order[(k + 1).min(n - 1)] as usize];
                som.raise_max_abs(x);
                let win = c.present(x.to_array(), &boxes.1) as u32;
                changed += usize::from(winners[p] != win);
                winners[p] = win;
            }
            som.set_from_copies(c);
        } else {
            kept = None;
            for (k, &p) in order.iter().enumerate() {
                let p = p as usize;
                let x = next;
                next = data[order[(k + 1).min(n - 1)] as usize];
                let win = som.present(x, lr, &boxes.1) as u32;
                changed += usize::from(winners[p] != win);
                winners[p] = win;
            }
        }
        summary.n_epochs = t + 1;
        summary.changed_last = changed;
        let report = EpochReport { epoch: t, max_epochs: params.max_epochs, learning_rate: lr, neighbourhood: radius, changed };
        if !progress(&report) {
            return Err(Error::Cancelled);
        }
        if t >= 1 && changed as f64 <= params.tol * n as f64 && params.at_final_neighbourhood(t) {
            summary.converged = true;
            break;
        }
    }
    summary.winners = winners;
    Ok((som, summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tolerance_stops_training_that_the_paper_rule_never_stops() {
        // 50 patterns per node: at the final learning rate some patterns on
        // the borders between nodes change winner in every epoch.
        let data = crate::synthetic::spiral_cap(5000, 1.2);
        let strict = SomParams { lattice: Lattice::grid(10, 10), max_epochs: 150, ..SomParams::default() };
        let (_, s) = train(&strict, &data, 4, &mut |_| true).unwrap();
        assert!(!s.converged && s.n_epochs == 150 && s.changed_last > 0, "{:?}", (s.converged, s.changed_last));
        let tol = 0.02;
        let loose = SomParams { tol, ..strict };
        let mut changes = Vec::new();
        let (som, s) = train(&loose, &data, 4, &mut |r| {
            changes.push(r.changed);
            true
        })
        .unwrap();
        assert!(s.converged && s.n_epochs < 150, "{} epochs", s.n_epochs);
        // It stops at the first epoch at the final neighbourhood within
        // the tolerance, and is the strict run cut there, bit for bit.
        let first = (1..changes.len()).find(|&t| changes[t] as f64 <= tol * 5000.0 && loose.at_final_neighbourhood(t)).unwrap();
        assert_eq!((first + 1, s.changed_last), (s.n_epochs, changes[first]));
        let (cut, _) = train(&SomParams { max_epochs: s.n_epochs, ..strict }, &data, 4, &mut |_| true).unwrap();
        assert_eq!(som.prototypes(), cut.prototypes());
        for bad in [-0.1, 1.0, f64::NAN] {
            let e = SomParams { tol: bad, ..strict }.check().unwrap_err().to_string();
            assert!(e.contains("tol"), "{e}");
        }
    }

    #[test]
    fn small_maps_do_not_stop_while_one_neighbourhood_covers_them() {
        // A 4 x 4 map is inside every radius-4 neighbourhood: at lr = 1
        // each presentation puts all nodes on the pattern, the winners
        // (all tied) stay node 0, and the map would count as converged at
        // epoch 2 as a single point. It must go on to the final
        // neighbourhood and spread over the data.
        let data = crate::synthetic::spiral_cap(1500, 1.2);
        for lattice in [Lattice::grid(4, 4), Lattice::grid(5, 5), Lattice::cube(3, 3, 3)] {
            let params = SomParams { lattice, max_epochs: 400, ..SomParams::default() };
            let (som, summary) = train(&params, &data, 3, &mut |_| true).unwrap();
            assert!(summary.n_epochs > 30, "{lattice:?}: stopped at {}", summary.n_epochs);
            let p = som.prototypes();
            let spread = p.iter().map(|w| (w.dot(*w) - 2.0 * w.dot(p[0]) + p[0].dot(p[0])).max(0.0).sqrt()).fold(0.0, f64::max);
            assert!(spread > 0.3, "{lattice:?}: prototypes within {spread} of each other");
            let distinct = summary.winners.iter().collect::<std::collections::HashSet<_>>().len();
            assert!(distinct > lattice.len() / 2, "{lattice:?}: {distinct} nodes win");
        }
        let s = Schedule::default();
        assert_eq!(s.final_neighbourhood(), 0);
        assert_eq!(Schedule { radius_min: 1.5, ..s }.final_neighbourhood(), 1);
        assert_eq!(Schedule { radius_factor: 1.0, radius_initial: 2.5, ..s }.final_neighbourhood(), 2);
        let at = |lattice, t| SomParams { lattice, ..SomParams::default() }.at_final_neighbourhood(t);
        assert!(!at(Lattice::grid(30, 30), 29) && at(Lattice::grid(30, 30), 30));
        assert!(at(Lattice::grid(1, 1), 0) && !at(Lattice::grid(2, 2), 29) && at(Lattice::grid(2, 2), 30));
        // Radius 4 on a 2 x 2 map covers what the final radius 1 does.
        let wide = SomParams { lattice: Lattice::grid(2, 2), schedule: Schedule { radius_min: 1.0, ..s }, ..SomParams::default() };
        assert!(wide.at_final_neighbourhood(0) && !SomParams { lattice: Lattice::grid(3, 3), ..wide }.at_final_neighbourhood(0));
    }

    #[test]
    fn schedule_matches_table_one() {
        let s = Schedule::default();
        let got: Vec<(f64, usize)> =
            [0, 9, 10, 19, 20, 30, 39, 40, 59, 60, 1000].iter().map(|&t| (s.learning_rate(t), s.neighbourhood(t))).collect();
        assert_eq!(
            got,
            vec![
                (1.0, 4),
                (1.0, 4),
                (0.5, 2),
                (0.5, 2),
                (0.25, 1),
                (0.125, 0),
                (0.125, 0),
                (0.0625, 0),
                (0.03125, 0),
                (0.02, 0),
                (0.02, 0)
            ]
        );
    }

    #[test]
    fn lattice_coords_round_trip() {
        let l = Lattice::cube(3, 4, 2);
        for i in 0..l.len() {
            let (r, c, la) = l.coords(i);
            assert_eq!((la * l.rows + r) * l.cols + c, i);
        }
        assert_eq!(l.chebyshev(0, l.len() - 1), 3);
    }

    #[test]
    fn bad_params_name_the_field() {
        let mut p = SomParams::default();
        p.lattice.rows = 0;
        assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "rows", .. })));
        let mut p = SomParams::default();
        p.schedule.lr_factor = 1.5;
        assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "lr_factor", .. })));
        let p = SomParams { max_epochs: 0, ..SomParams::default() };
        assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "max_epochs", .. })));
        let p = SomParams { init_range: f64::NAN, ..SomParams::default() };
        assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "init_range", .. })));
    }

    #[test]
    fn winners_map_into_matches_winners_for_any_thread_count() {
        let data = spiral(3000);
        let params = SomParams { lattice: Lattice::grid(12, 12), max_epochs: 5, ..SomParams::default() };
        let (som, _) = train(&params, &data, 4, &mut |_| true).unwrap();
        let qs: Vec<Quat> = (0..5000)
            .map(|i| {
                let t = i as f64 * 0.37;
                Quat::from_xyzw(t.sin(), (1.3 * t).cos(), (0.7 * t).sin(), 0.5 + t.cos()).try_normalize().unwrap()
            })
            .collect();
        for mode in [SignMode::Strict, SignMode::Nearest] {
            let want: Vec<isize> = som.winners(&qs, mode).iter().map(|w| w.index as isize).collect();
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut got = vec![-1isize; qs.len()];
                pool.install(|| som.winners_map_into(&qs, mode, &mut got, |w| w.index as isize));
                assert_eq!(got, want, "{mode:?}, {threads} threads");
            }
        }
    }

    #[test]
    fn winner_ties_go_to_lowest_index() {
        let p = [Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY];
        let som = Som::from_prototypes(Lattice::grid(1, 3), &p).unwrap();
        assert_eq!(som.winner_strict(Quat::IDENTITY).0, 0);
    }

    #[test]
    fn nearest_sign_mode_finds_the_antipode() {
        let p = [Quat::IDENTITY, Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)];
        let som = Som::from_prototypes(Lattice::grid(1, 2), &p).unwrap();
        let q = Quat::from_xyzw(0.0, 0.0, 0.0, -1.0);
        assert_eq!(som.winner(q, SignMode::Strict).index, 1);
        let w = som.winner(q, SignMode::Nearest);
        assert_eq!((w.index, w.dist2, w.flipped), (0, 0.0, true));
    }

    #[test]
    fn empty_or_bad_data_is_rejected() {
        let p = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
        assert_eq!(train(&p, &[], 0, &mut |_| true).unwrap_err(), Error::Empty { what: "training quaternions" });
        let bad = [Quat::IDENTITY, Quat::from_xyzw(0.0, f64::INFINITY, 0.0, 1.0)];
        assert_eq!(train(&p, &bad, 0, &mut |_| true).unwrap_err(), Error::NonFinite { what: "quaternion", index: 1 });
    }

    #[test]
    fn every_kernel_trains_bit_identical_maps() {
        let circle: Vec<Quat> = (0..400)
            .map(|i| {
                let a = i as f64 * 0.37;
                Quat::from_xyzw(0.0, 0.5 * a.sin(), 0.5 * a.cos(), 1.0).try_normalize().unwrap()
            })
            .collect();
        let spiral = spiral(600);
        // Small, padded, 3-D and larger maps; the larger ones stop early
        // (many near-duplicate nodes, so the f32 screens' slow paths run).
        let runs = [
            (Lattice::grid(7, 9), 10_000, &circle),
            (Lattice::cube(3, 3, 3), 10_000, &circle),
            (Lattice::grid(1, 1), 50, &spiral),
            (Lattice::grid(7, 9), 300, &spiral),
            (Lattice::cube(3, 3, 3), 300, &spiral),
            (Lattice::grid(17, 19), 60, &spiral),
            (Lattice::grid(30, 30), 25, &spiral),
        ];
        for (lattice, max_epochs, data) in runs {
            let p = SomParams { lattice, max_epochs, ..SomParams::default() };
            let (want, ws) = train_with_kernel(&p, data, 5, Kernel::Scalar, &mut |_| true).unwrap();
            if lattice.len() >= 300 {
                let mut distinct = ws.winners.clone();
                distinct.sort_unstable();
                distinct.dedup();
                assert!(distinct.len() >= lattice.len() / 3, "{lattice:?}: {} winners", distinct.len());
            }
            let bits = |som: &Som| -> Vec<[u64; 4]> { som.prototypes().iter().map(|q| q.to_array().map(f64::to_bits)).collect() };
            for k in Kernel::available() {
                let (got, gs) = train_with_kernel(&p, data, 5, k, &mut |_| true).unwrap();
                assert_eq!(bits(&got), bits(&want), "kernel {} lattice {lattice:?}", k.name());
                assert_eq!(gs, ws, "kernel {} lattice {lattice:?}", k.name());
                got.check_f32_copies();
                // Queries, both sign modes, agree too (index and distance bits).
                for q in data.iter().step_by(7) {
                    for mode in [SignMode::Strict, SignMode::Nearest] {
                        let (a, b) = (got.winner(*q, mode), want.winner(*q, mode));
                        assert_eq!((a.index, a.dist2.to_bits(), a.flipped), (b.index, b.dist2.to_bits(), b.flipped));
                    }
                }
            }
        }
    }

    /// A spiral over a hemisphere of limb directions, as in the benches.
    fn spiral(n: usize) -> Vec<Quat> {
        use crate::quat::Vec3;
        (0..n)
            .map(|i| {
                let cx = 1.0 - (i as f64 + 0.5) / n as f64;
                let (s, phi) = ((1.0 - cx * cx).sqrt(), i as f64 * 2.399_963_229_728_653);
                Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()))
            })
            .collect()
    }

    impl Som {
        /// The f32 copies are the f64 weights rounded, and `max_abs` bounds
        /// every real node's components.
        fn check_f32_copies(&self) {
            let cols = [(&self.wx, &self.fx), (&self.wy, &self.fy), (&self.wz, &self.fz), (&self.ww, &self.fw)];
            for (w, f) in cols {
                assert_eq!(w.len(), f.len());
                for (a, b) in w.iter().zip(f.iter()) {
                    assert_eq!((*a as f32).to_bits(), b.to_bits());
                }
                assert!(w[..self.n].iter().all(|c| c.abs() <= self.max_abs));
                assert!(w[self.n..].iter().all(|c| *c == f64::INFINITY));
            }
            // The norms: within Norms32's bound of the f64 weights' squared
            // norm (24 u M^2, M = max_abs), padding +inf.
            assert_eq!(self.sq32.len(), self.wx.len());
            let bound = 24.0 * 2f64.powi(-24) * self.max_abs * self.max_abs;
            for i in 0..self.n {
                let exact = self.wx[i] * self.wx[i] + self.wy[i] * self.wy[i] + self.wz[i] * self.wz[i] + self.ww[i] * self.ww[i];
                assert!((self.sq32[i] as f64 - exact).abs() <= bound, "node {i}: {} vs {exact}", self.sq32[i]);
            }
            assert!(self.sq32[self.n..].iter().all(|c| *c == f32::INFINITY));
        }
    }

    #[test]
    fn f32_copies_follow_every_update() {
        let data = spiral(500);
        let p = SomParams { lattice: Lattice::cube(6, 7, 2), max_epochs: 40, ..SomParams::default() };
        let (som, summary) = train(&p, &data, 3, &mut |_| true).unwrap();
        assert!(summary.n_epochs > 10, "{summary:?}");
        som.check_f32_copies();
        let from = Som::from_prototypes(som.lattice(), &som.prototypes()).unwrap();
        from.check_f32_copies();
        assert_eq!(from, som);
    }

    #[test]
    fn cancel_stops_training() {
        let p = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
        let data = [Quat::IDENTITY, Quat::from_xyzw(0.0, 0.0, 1.0, 0.0)];
        assert_eq!(train(&p, &data, 0, &mut |_| false).unwrap_err(), Error::Cancelled);
    }
}
