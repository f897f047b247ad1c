//! A joint constraint learned from training orientations alone: the local
//! tangent-space hull design measured in `docs/design/learned-constraint.md`.
//!
//! The trained SOM is the index: each training sample belongs to the node it
//! won, and a query's candidates are the samples of its winner and of the
//! lattice neighbours within `reach`. Of those, the `k` nearest (by rotation
//! angle) are mapped to the tangent space at the query (rotation vectors of
//! `q* x`, so lengths are rotation angles). The query is valid when the
//! origin is within `margin_h` of their convex hull: inside the data, the
//! query is surrounded by samples; outside, it is not. `margin` is in units
//! of `h`, the median nearest-neighbour angle of the training samples, so
//! one setting fits any sampling density: 0 accepts only the hulls, 0.5 (the
//! default) makes up for the samples lying about h / 2 inside the true
//! boundary, larger accepts more.
//!
//! Correction moves an invalid query onto the learned boundary: to the
//! nearest point of the (margin-inflated) local hull, repeated with the new
//! neighbourhood until valid. Valid queries come back bit for bit.
//!
//! Locality: a hull only counts samples that are near the query, within
//! `nearest + locality` where `nearest` is the angle to the nearest
//! candidate and `locality` the 95th percentile of the training samples'
//! angle to their own `k`-th nearest neighbour (the data's local scale).
//! Without it, a query far from the data could see distant samples on all
//! sides (an arc of limb directions around it, or samples near 180 degrees
//! away, where rotation vectors wrap) and find itself inside their hull.
//! For the same reason the hull distance is never taken below
//! `nearest - locality`.
//!
//! Neighbour search: the `k` nearest candidates are found by scanning the
//! reach box node by node, each node skipped when its ball of samples is
//! farther than the running `k`-th; or, for a query close to a sample,
//! from that sample's precomputed list of nearest samples, read only as
//! far as the triangle inequality requires (same set, same order; see
//! `nearest_by_list`).
//!
//! The test works in 3-D tangent space, so it serves both swing-only data
//! (samples on a 2-D sheet, whose hull is flat: a query off the sheet, with
//! unseen twist, is invalid) and swing-plus-twist data (a 3-D valid set).
//!
//! Layout: this file holds the public API ([`LearnedConstraint`] and
//! [`LearnedParams`]); `build.rs` builds the index, `lists.rs` the
//! per-sample neighbour lists, `knn/` finds a query's `k` nearest
//! (portable, AVX2 and AVX-512 code, the same answers), `logmap.rs` maps
//! them to the query's tangent space, `proofs.rs` holds the validity test
//! and `correct.rs` the correction loop.

use crate::constraint::{Constraint, SignedDistance};
use crate::error::{invalid, Result};
use crate::quat::Quat;
use crate::simd::Level;
use crate::som::Som;
use build::{ByNode, NodeBounds, Tiles};
use lists::SampleLists;
use proofs::{Hint, Shortcuts, Test, INSIDE};

mod build;
mod correct;
mod knn;
mod lists;
mod logmap;
mod proofs;
#[cfg(test)]
mod tests;

pub use logmap::{atan2_pos, exp_at, tangent};

/// Settings of a [`LearnedConstraint`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnedParams {
    /// Neighbours per local hull (16 for swing-only data; more for 3-D sets).
    pub k: usize,
    /// Tolerance outside the local hulls, in units of `h`.
    pub margin: f64,
    /// Lattice (Chebyshev) radius of the candidate search around the winner.
    pub reach: usize,
    /// Correction steps before giving up on reaching the boundary.
    pub max_iter: usize,
}

impl Default for LearnedParams {
    fn default() -> Self {
        LearnedParams { k: 16, margin: 0.5, reach: 4, max_iter: 16 }
    }
}

impl LearnedParams {
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the bad field.
    pub fn check(&self) -> Result<()> {
        if self.k < 1 {
            return Err(invalid("k", "an integer >= 1", self.k));
        }
        if self.k > K_MAX {
            return Err(invalid("k", format!("an integer from 1 to {K_MAX}"), self.k));
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return Err(invalid("margin", "a finite number >= 0 (units of h)", self.margin));
        }
        if self.max_iter < 1 {
            return Err(invalid("max_iter", "an integer >= 1", self.max_iter));
        }
        Ok(())
    }
}

/// A valid region learned from samples with a trained map as the index.
#[derive(Clone, Debug)]
pub struct LearnedConstraint {
    som: Som,
    samples: Vec<Quat>,
    /// Sample indices owned by each node.
    owned: Vec<Vec<u32>>,
    /// Each sample's node.
    owner: Vec<u32>,
    /// The vector kernels the queries use ([`Level::best`]; tests set
    /// each level this CPU has and compare them).
    simd: Level,
    /// Per node `o`, a distance below which `o`'s weight proves the winner
    /// within `reach` of `o` (see [`Self::winner_near`]): half the
    /// smallest sign-free distance from `o`'s weight to a node beyond
    /// `reach` on the lattice, rounded down (`+inf` when there is none).
    winner_ball: Vec<f64>,
    /// The same for lattice radius 1: within `winner_ball1[o]` of `o`'s
    /// weight, the winner is `o` or one of its immediate neighbours.
    winner_ball1: Vec<f64>,
    /// Per node `o`, the [`RIVALS`] nodes beyond lattice radius 1 nearest
    /// `o`'s weight (sign-free), ascending by that distance, as `(node,
    /// distance rounded down)`: [`Self::winner_within1`] checks those a
    /// query could prefer to `o` when it lies outside `winner_ball1[o]`.
    rivals: Vec<(u32, f64)>,
    params: LearnedParams,
    /// Median nearest-neighbour angle of the samples (radians).
    h: f64,
    /// Samples on the learned boundary: outside the hull of their own
    /// neighbours (by more than `INSIDE * h`). The inner distance is
    /// measured to these.
    boundary: Vec<Quat>,
    /// 95th percentile of each sample's angle to its `k`-th nearest
    /// neighbour: how far a hull's samples may lie beyond the nearest one.
    locality: f64,
    /// `(cos, sin)` of `locality / 2`, or `None` when that is at least
    /// `pi / 2` (or infinite): then every candidate is local.
    half_locality: Option<(f64, f64)>,
    /// The samples again, grouped by node (node order, then sample index),
    /// as columns, so that a lattice row of nodes is one contiguous run.
    by_node: ByNode,
    /// Per node, the largest chord `min(|w - s|, |w + s|)` from its weight
    /// `w` to one of the samples of the nodes within `reach` of it (0 if
    /// none), rounded up: with the winner's distance `D`, every candidate
    /// sample of a query is at least `D - reach_radius[winner]` away.
    reach_radius: Vec<f64>,
    /// Node weights as columns, their squared norms and each node's own
    /// chord radius (rounded up; see `reach_radius`), for pruning nodes
    /// in the neighbour scan; `prune` is false when a sample is not unit
    /// to 1e-12 (the bound assumes unit samples).
    nodes: NodeBounds,
    /// The validity test's shortcut thresholds for the current margin
    /// (see [`Shortcuts`]).
    cuts: Shortcuts,
    /// Balls over 2 x 2 (x 2) blocks of nodes, so that the box scan skips
    /// whole blocks (see [`Tiles`]).
    tiles: Tiles,
    /// Each sample's nearest other samples, for the neighbour search from
    /// a sample near the query (see [`Self::nearest_by_list`]).
    lists: SampleLists,
    /// Each sample's node as packed lattice coordinates (`row | col << 10
    /// | layer << 20`; empty when a side exceeds 1024), for the test that a
    /// sample is a candidate of a winner.
    coord: Vec<u32>,
}

/// Most samples a local hull may use (`k` is capped here).
pub const K_MAX: usize = 64;

impl LearnedConstraint {
    /// Builds the constraint from the map, the (sign-aligned, unit) training
    /// samples and each sample's node.
    ///
    /// # Errors
    /// Bad parameters, no samples, or owners that do not match.
    pub fn new(som: Som, samples: Vec<Quat>, owners: &[u32], params: LearnedParams) -> Result<Self> {
        Self::new_at_level(som, samples, owners, params, Level::best())
    }

    /// [`LearnedConstraint::new`] with the build and the queries on `level`
    /// (portable code where this CPU cannot run it). Every level builds the
    /// same constraint, bit for bit; tests use this to show it.
    ///
    /// # Errors
    /// As [`LearnedConstraint::new`].
    pub fn new_at_level(som: Som, samples: Vec<Quat>, owners: &[u32], params: LearnedParams, level: Level) -> Result<Self> {
        Self::build(som, samples, owners, params, level)
    }

    /// The settings the constraint was built with (the margin as last set).
    pub fn params(&self) -> LearnedParams {
        self.params
    }

    /// The vector level the queries run ([`Level::best`] after
    /// [`LearnedConstraint::new`]).
    pub fn simd_level(&self) -> Level {
        self.simd
    }

    /// This constraint with its queries on `level`, or on portable code
    /// when this CPU cannot run `level`. Every level gives bit-identical
    /// answers; tests use this to compare them (the environment variable
    /// `JOINTSOM_SIMD` is read once per process).
    pub fn with_simd_level(mut self, level: Level) -> Self {
        self.simd = level.runnable();
        self
    }

    /// Changes the margin (units of `h`) without refitting: the index, the
    /// samples and `h` do not depend on it.
    ///
    /// # Errors
    /// A margin that is negative or not finite.
    pub fn set_margin(&mut self, margin: f64) -> Result<()> {
        LearnedParams { margin, ..self.params }.check()?;
        self.params.margin = margin;
        self.cuts = self.shortcuts();
        Ok(())
    }

    /// The median nearest-neighbour angle of the samples, radians.
    pub fn h(&self) -> f64 {
        self.h
    }

    /// How far beyond its nearest sample a query's hull may reach
    /// (radians): the 95th percentile of the samples' `k`-th
    /// nearest-neighbour angle.
    pub fn locality(&self) -> f64 {
        self.locality
    }

    /// The map that indexes the samples.
    pub fn som(&self) -> &Som {
        &self.som
    }

    /// The training samples, in the order given.
    pub fn samples(&self) -> &[Quat] {
        &self.samples
    }

    /// Rotation angle from `q` to its local hull (0 inside it).
    ///
    /// # Preconditions
    /// `q` has unit length (likewise below).
    pub fn hull_distance(&self, q: Quat) -> f64 {
        self.hull_offset(q).map_or(f64::INFINITY, |x| x.norm())
    }

    /// Whether `q` is within the margin of its local hull (the learned region).
    pub fn is_valid(&self, q: Quat) -> bool {
        matches!(self.test(q, &mut Hint::default()), Test::Valid)
    }

    /// [`Self::is_valid`] over many quaternions, in parallel (in Morton
    /// order, see [`crate::batch::map_coherent`]; results in input order).
    pub fn is_valid_all(&self, qs: &[Quat]) -> Vec<bool> {
        crate::batch::map_coherent_with(qs, |h, q| matches!(self.test(*q, h), Test::Valid))
    }

    /// [`Self::correct`] over many quaternions, likewise.
    pub fn correct_all(&self, qs: &[Quat]) -> Vec<Quat> {
        crate::batch::map_coherent_with(qs, |h, q| self.correct_hinted(*q, h))
    }

    /// The samples marked as lying on the learned boundary.
    pub fn boundary_samples(&self) -> &[Quat] {
        &self.boundary
    }

    /// Signed rotation-angle distance to the learned boundary (radians):
    /// outside the local hulls, the distance to the margin-inflated hull
    /// (negative within the margin band); inside them, minus the margin and
    /// the angle to the nearest boundary sample, so it keeps falling with
    /// depth and is usable as a soft penalty. Approximate to about `h`.
    pub fn signed_distance(&self, q: Quat) -> f64 {
        let d = self.hull_distance(q);
        if d > INSIDE * self.h {
            return d - self.margin_h();
        }
        let depth = self.boundary.iter().map(|b| q.angle_to(*b)).fold(f64::INFINITY, f64::min);
        -self.margin_h() - if depth.is_finite() { depth } else { 0.0 }
    }

    /// The nearest point of the learned region: valid `q` unchanged (bit for
    /// bit); otherwise moved onto the inflated local hull (to within
    /// `OVERSHOOT * h = 1e-3 h` inside it), repeatedly, in the hemisphere of
    /// `q`. If the steps do not reach the region, the
    /// nearest training sample is returned (always valid data). A known
    /// limit: rarely (0 to 4 of about 2000 invalid cone queries per trained
    /// map) a long step lands past a boundary its path crossed earlier, up
    /// to about `0.7 h` deeper: valid, but not the nearest point.
    pub fn correct(&self, q: Quat) -> Quat {
        self.correct_hinted(q, &mut Hint::default())
    }
}

/// Batches in Morton order with hints, as the inherent batch methods.
impl Constraint for LearnedConstraint {
    fn is_valid(&self, q: Quat) -> bool {
        LearnedConstraint::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        LearnedConstraint::correct(self, q)
    }

    fn is_valid_all(&self, qs: &[Quat]) -> Vec<bool> {
        LearnedConstraint::is_valid_all(self, qs)
    }

    fn correct_all(&self, qs: &[Quat]) -> Vec<Quat> {
        LearnedConstraint::correct_all(self, qs)
    }
}

/// The rows in Morton order ([`crate::batch::map_coherent`]): neighbouring
/// queries read the same part of the model.
impl SignedDistance for LearnedConstraint {
    fn signed_distance(&self, q: Quat) -> f64 {
        LearnedConstraint::signed_distance(self, q)
    }

    fn signed_distance_all(&self, qs: &[Quat]) -> Vec<f64> {
        crate::batch::map_coherent(qs, |q| LearnedConstraint::signed_distance(self, *q))
    }
}
