//! The paper's training protocol: the schedule, the parameters, the
//! seeded random stream and the epoch loop (see the [`crate::som`] module
//! docs for the protocol).

use super::copies;
use super::nudge::nudge_box;
use super::winner::{argmin_sq_dist_ties_dot, norm32, Kernel, Norms32, Weights, Weights32};
use super::Som;
use crate::error::{invalid, Error, Result};
use crate::lattice::Lattice;
use crate::quat::{check_all, Quat};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The stepped learning-rate and neighbourhood schedule of the paper's
/// Table 1: at epoch `t`,
/// `lr = max(lr_min, lr_initial * lr_factor^floor(t / lr_period))` and
/// `radius = max(radius_min, radius_initial * radius_factor^floor(t / radius_period))`.
/// The neighbourhood used is `floor(radius)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// The learning rate of the first epochs.
    pub lr_initial: f64,
    /// The floor of the learning rate.
    pub lr_min: f64,
    /// The factor applied to the learning rate every `lr_period` epochs.
    pub lr_factor: f64,
    /// Epochs between two learning-rate steps.
    pub lr_period: usize,
    /// The neighbourhood radius of the first epochs (lattice steps).
    pub radius_initial: f64,
    /// The floor of the radius.
    pub radius_min: f64,
    /// The factor applied to the radius every `radius_period` epochs.
    pub radius_factor: f64,
    /// Epochs between two radius steps.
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
    /// The shape of the map.
    pub lattice: Lattice,
    /// The learning-rate and neighbourhood schedule.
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

/// What the progress callback sees after each epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochReport {
    /// The epoch just finished, from 0.
    pub epoch: usize,
    /// The epoch limit of the run.
    pub max_epochs: usize,
    /// The learning rate of the epoch.
    pub learning_rate: f64,
    /// The neighbourhood (Chebyshev lattice radius) of the epoch.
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
    /// The stream of the run seeded with `seed`.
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

impl Som {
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
        // packing of `Kernel::AVX2_F32`'s screen; docs/design/performance.md,
        // "Training"). The same winner either way.
        let dot = (lr == 1.0 && !boxes.is_empty()) || self.kernel == Kernel::AVX2_F32;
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
pub(crate) struct NodeBox {
    pub(crate) start: u32,
    pub(crate) rows: u32,
    pub(crate) cols: u32,
    pub(crate) layers: u32,
}

/// Every node's neighbourhood box for `radius` (empty for radius 0).
pub(crate) fn node_boxes(l: Lattice, radius: usize) -> Vec<NodeBox> {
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
