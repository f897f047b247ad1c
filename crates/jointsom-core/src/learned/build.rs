//! Building a [`LearnedConstraint`](super::LearnedConstraint): the samples
//! grouped by node, the node and block balls that prune the neighbour
//! scans, the winner balls and rival lists that prove a winner without a
//! search.

use super::lists::SampleLists;
use super::proofs::{Shortcuts, INSIDE};
use super::{LearnedConstraint, LearnedParams};
use crate::error::{invalid, Error, Result};
use crate::hull::min_norm_point;
use crate::quat::Quat;
use crate::simd::Level;
use crate::som::Som;

#[derive(Clone, Debug, Default)]
pub(crate) struct NodeBounds {
    pub(crate) x: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) z: Vec<f64>,
    pub(crate) w: Vec<f64>,
    pub(crate) norm2: Vec<f64>,
    pub(crate) radius: Vec<f64>,
    pub(crate) prune: bool,
}

/// Balls (as columns, like [`NodeBounds`]) over the nodes of each 2 x 2 x 2
/// block of the lattice (2 x 2 on a 2-D one; smaller at odd edges), in
/// block-lattice order, each covering its nodes' balls: for a sample `x`
/// of a member node, `min(|C -+ x|) <= R`. The box scan tests a layer of
/// blocks at once and looks at the nodes of the blocks that pass.
#[derive(Clone, Debug, Default)]
pub(crate) struct Tiles {
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) layers: usize,
    pub(crate) balls: NodeBounds,
}

/// Samples grouped by their node, as four columns plus original indices.
#[derive(Clone, Debug, Default)]
pub(crate) struct ByNode {
    pub(crate) x: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) z: Vec<f64>,
    pub(crate) w: Vec<f64>,
    pub(crate) index: Vec<u32>,
    /// `start[i]..start[i + 1]` are node `i`'s samples.
    pub(crate) start: Vec<usize>,
}

/// NaN slots after the last sample in each [`ByNode`] column, so that the
/// vector scans read whole vectors of 4 from any sample (plain loads;
/// masked loads take twice the load slots on AVX2 CPUs) and mask the lanes
/// past their run afterwards.
pub(crate) const BY_NODE_PAD: usize = 4;

/// Largest map for which [`LearnedConstraint::winner_ball`] is computed
/// (the pass is O(nodes^2)); larger maps find every winner by search.
const WINNER_BALL_NODES: usize = 4096;

/// Nodes per [`LearnedConstraint::rivals`] list.
pub(crate) const RIVALS: usize = 12;

/// `min(|a - b|^2, |a + b|^2)`, componentwise (no cancellation).
pub(crate) fn sign_free_dist2(a: Quat, b: Quat) -> f64 {
    let (a, b) = (a.to_array(), b.to_array());
    let (mut d, mut e) = (0.0, 0.0);
    for i in 0..4 {
        d += (a[i] - b[i]) * (a[i] - b[i]);
        e += (a[i] + b[i]) * (a[i] + b[i]);
    }
    d.min(e)
}

impl LearnedConstraint {
    /// The build of [`LearnedConstraint::new_at_level`].
    pub(super) fn build(som: Som, samples: Vec<Quat>, owners: &[u32], params: LearnedParams, level: Level) -> Result<Self> {
        params.check()?;
        if samples.is_empty() {
            return Err(Error::Empty { what: "training quaternions" });
        }
        if owners.len() != samples.len() {
            return Err(Error::LengthMismatch { what: "owners against samples", left: owners.len(), right: samples.len() });
        }
        let mut owned = vec![Vec::new(); som.len()];
        for (i, &o) in owners.iter().enumerate() {
            let o = o as usize;
            if o >= som.len() {
                return Err(invalid("owners", format!("node indices below {}", som.len()), o));
            }
            owned[o].push(i as u32);
        }
        let mut by_node = ByNode { start: Vec::with_capacity(owned.len() + 1), ..ByNode::default() };
        for list in &owned {
            by_node.start.push(by_node.x.len());
            for &j in list {
                let q = samples[j as usize];
                by_node.x.push(q.x);
                by_node.y.push(q.y);
                by_node.z.push(q.z);
                by_node.w.push(q.w);
                by_node.index.push(j);
            }
        }
        by_node.start.push(by_node.x.len());
        // Room for whole vectors of 4 past the last sample (see ByNode).
        for v in [&mut by_node.x, &mut by_node.y, &mut by_node.z, &mut by_node.w] {
            v.extend([f64::NAN; BY_NODE_PAD]);
        }
        let mut c = LearnedConstraint {
            som,
            samples,
            owned,
            owner: owners.to_vec(),
            simd: level.runnable(),
            winner_ball: Vec::new(),
            winner_ball1: Vec::new(),
            rivals: Vec::new(),
            params,
            h: 0.0,
            boundary: Vec::new(),
            locality: f64::INFINITY,
            half_locality: None,
            by_node,
            reach_radius: Vec::new(),
            nodes: NodeBounds::default(),
            cuts: Shortcuts::default(),
            lists: SampleLists::default(),
            coord: Vec::new(),
            tiles: Tiles::default(),
        };
        let l = c.som.lattice();
        if l.rows <= 1024 && l.cols <= 1024 && l.layers <= 1024 {
            c.coord = c
                .owner
                .iter()
                .map(|&o| {
                    let (r, col, y) = l.coords(o as usize);
                    (r | col << 10 | y << 20) as u32
                })
                .collect();
        }
        c.reach_radius = c.reach_radii();
        (c.winner_ball, c.winner_ball1) = c.winner_balls();
        c.rivals = c.rival_lists();
        c.tiles = c.tile_balls();
        c.lists = c.sample_lists();
        // h: median angle from each sample to its nearest other sample;
        // locality: 95th percentile of the angle to the k-th nearest.
        // The k nearest other candidates come from the pruned neighbour
        // scan (by key, the same order as by angle up to rounding), in
        // parallel; their angles as before.
        let (mut nn, mut kth): (Vec<f64>, Vec<f64>) = {
            use rayon::prelude::*;
            let c = &c;
            crate::parallel::install(|| {
                (0..c.samples.len())
                    .into_par_iter()
                    .map(|i| {
                        let x = c.samples[i];
                        let near = c.nearest(x, Some(i as u32));
                        let d: Vec<f64> = near.index[..near.len].iter().map(|&j| x.angle_to(c.samples[j as usize])).collect();
                        if d.is_empty() {
                            return (f64::INFINITY, f64::INFINITY);
                        }
                        let first = d.iter().copied().fold(f64::INFINITY, f64::min);
                        let kd = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        (first, kd)
                    })
                    .unzip()
            })
        };
        nn.retain(|d| d.is_finite());
        kth.retain(|d| d.is_finite());
        if nn.is_empty() && c.samples.len() >= 2 {
            // A handful of samples on nodes farther apart than the
            // neighbour scan reaches (a joint that moved in a few frames):
            // no sample found another, so measure them pair by pair (the
            // set is tiny) rather than leave h at 0.
            (nn, kth) = c.brute_force_spacing();
            nn.sort_by(f64::total_cmp);
            kth.sort_by(f64::total_cmp);
        }
        nn.sort_by(f64::total_cmp);
        kth.sort_by(f64::total_cmp);
        c.h = if nn.is_empty() { 0.0 } else { nn[nn.len() / 2] };
        c.locality = if kth.is_empty() { f64::INFINITY } else { kth[(kth.len() * 95 / 100).min(kth.len() - 1)] };
        let half = c.locality / 2.0;
        c.half_locality = (half < std::f64::consts::FRAC_PI_2).then(|| (half.cos(), half.sin()));
        c.cuts = c.shortcuts();
        c.boundary = {
            use rayon::prelude::*;
            let c = &c;
            // (In parallel; the order stays the samples'.)
            crate::parallel::install(|| {
                (0..c.samples.len())
                    .into_par_iter()
                    .filter(|&i| {
                        let x = c.samples[i];
                        let t = c.local_tangents_excluding(x, Some(i as u32));
                        min_norm_point(&t).is_none_or(|(p, _)| p.norm() > INSIDE * c.h)
                    })
                    .map(|i| c.samples[i])
                    .collect()
            })
        };
        Ok(c)
    }

    /// [`Self::reach_radius`]: each node's own radius, then the largest
    /// over its lattice box of `reach`.
    /// [`LearnedConstraint::winner_ball`] for every node: O(nodes^2), in
    /// parallel; 0 (the certificate off) above [`WINNER_BALL_NODES`].
    fn winner_balls(&self) -> (Vec<f64>, Vec<f64>) {
        use rayon::prelude::*;
        let l = self.som.lattice();
        let w = self.som.prototypes();
        if w.len() > WINNER_BALL_NODES {
            return (vec![0.0; w.len()], vec![0.0; w.len()]);
        }
        let at: Vec<(usize, usize, usize)> = (0..w.len()).map(|i| l.coords(i)).collect();
        let reach = self.params.reach;
        crate::parallel::install(|| {
            (0..w.len())
                .into_par_iter()
                .map(|o| {
                    let (r, c, y) = at[o];
                    let wo = w[o];
                    // Branch-free (it vectorizes): nodes within reach count
                    // as infinitely far.
                    let (m2, m1) = w.iter().zip(&at).fold((f64::INFINITY, f64::INFINITY), |(m2, m1), (wu, &(ru, cu, yu))| {
                        let cheb = r.abs_diff(ru).max(c.abs_diff(cu)).max(y.abs_diff(yu));
                        let d = sign_free_dist2(*wu, wo);
                        (m2.min(if cheb <= reach { f64::INFINITY } else { d }), m1.min(if cheb <= 1 { f64::INFINITY } else { d }))
                    });
                    // Half the distance, less room for the rounding of the
                    // query-side distances (about 1e-16 at unit scale).
                    let ball = |m: f64| (0.5 * m.sqrt() * (1.0 - 1e-9) - 1e-12).max(0.0);
                    (ball(m2), ball(m1))
                })
                .unzip()
        })
    }

    /// [`Self::rivals`] for every node (empty above [`WINNER_BALL_NODES`]
    /// nodes, as the balls): O(nodes^2), in parallel.
    fn rival_lists(&self) -> Vec<(u32, f64)> {
        use rayon::prelude::*;
        let l = self.som.lattice();
        let w = self.som.prototypes();
        if w.len() > WINNER_BALL_NODES {
            return Vec::new();
        }
        crate::parallel::install(|| {
            (0..w.len())
                .into_par_iter()
                .flat_map_iter(|o| {
                    let mut d: Vec<(f64, u32)> =
                        (0..w.len()).filter(|&u| l.chebyshev(o, u) > 1).map(|u| (sign_free_dist2(w[u], w[o]).sqrt(), u as u32)).collect();
                    if d.len() > RIVALS {
                        d.select_nth_unstable_by(RIVALS - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                        d.truncate(RIVALS);
                    }
                    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    // Rounded down, for the bound below; a short list holds
                    // every node beyond radius 1, so its padding is
                    // infinitely far.
                    let pad = RIVALS - d.len();
                    d.into_iter()
                        .map(|(x, u)| (u, (x * (1.0 - 1e-9) - 1e-12).max(0.0)))
                        .chain(std::iter::repeat_n((u32::MAX, f64::INFINITY), pad))
                })
                .collect()
        })
    }

    /// [`Tiles`] from the node balls: each block's centre is the
    /// (sign-aligned, normalised) mean of its nodes' centres, its radius the
    /// largest `min(|C -+ c|) + r` over them (rounded up); empty nodes
    /// (radius 0, no samples) are left out.
    fn tile_balls(&self) -> Tiles {
        let l = self.som.lattice();
        let nb = &self.nodes;
        let (tr, tc, tl) = (l.rows.div_ceil(2), l.cols.div_ceil(2), l.layers.div_ceil(2));
        let mut t = Tiles { rows: tr, cols: tc, layers: tl, ..Tiles::default() };
        for li in 0..tl {
            for ri in 0..tr {
                for ci in 0..tc {
                    let members: Vec<usize> = (2 * li..(2 * li + 2).min(l.layers))
                        .flat_map(|a| {
                            (2 * ri..(2 * ri + 2).min(l.rows))
                                .flat_map(move |b| (2 * ci..(2 * ci + 2).min(l.cols)).map(move |c| (a * l.rows + b) * l.cols + c))
                        })
                        .filter(|&u| self.by_node.start[u + 1] > self.by_node.start[u])
                        .collect();
                    let at = |u: usize| [nb.x[u], nb.y[u], nb.z[u], nb.w[u]];
                    let (centre, radius) = if let Some(&u0) = members.first() {
                        let first = at(u0);
                        let mut sum = [0.0f64; 4];
                        for &u in &members {
                            let c = at(u);
                            let sg = if (0..4).map(|i| c[i] * first[i]).sum::<f64>() < 0.0 { -1.0 } else { 1.0 };
                            (0..4).for_each(|i| sum[i] += sg * c[i]);
                        }
                        let norm = sum.iter().map(|v| v * v).sum::<f64>().sqrt();
                        let centre = if norm > 0.0 { sum.map(|v| v / norm) } else { first };
                        let cq = Quat::from_xyzw(centre[0], centre[1], centre[2], centre[3]);
                        let r = members
                            .iter()
                            .map(|&u| sign_free_dist2(cq, Quat::from_xyzw(nb.x[u], nb.y[u], nb.z[u], nb.w[u])).sqrt() + nb.radius[u])
                            .fold(0.0f64, f64::max);
                        (centre, r * (1.0 + 1e-12) + 1e-12)
                    } else {
                        // No samples: a NaN radius fails every test.
                        ([0.0; 4], f64::NAN)
                    };
                    let b = &mut t.balls;
                    b.x.push(centre[0]);
                    b.y.push(centre[1]);
                    b.z.push(centre[2]);
                    b.w.push(centre[3]);
                    b.norm2.push(centre.iter().map(|v| v * v).sum());
                    b.radius.push(radius);
                }
            }
        }
        t
    }

    /// Each sample's angle to its nearest other sample and to its `k`-th
    /// nearest (or farthest, with fewer than `k` others), by comparing
    /// every pair: for sets too sparse for the neighbour scan.
    fn brute_force_spacing(&self) -> (Vec<f64>, Vec<f64>) {
        let k = self.params.k.max(1);
        self.samples
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let mut d: Vec<f64> = self.samples.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, y)| x.angle_to(*y)).collect();
                d.sort_by(f64::total_cmp);
                (d[0], d[k.min(d.len()) - 1])
            })
            .unzip()
    }

    fn reach_radii(&mut self) -> Vec<f64> {
        let own: Vec<f64> = (0..self.som.len())
            .map(|i| {
                let w = self.som.prototype(i);
                self.owned[i]
                    .iter()
                    .map(|&j| {
                        let (a, b) = (w.to_array(), self.samples[j as usize].to_array());
                        let minus: f64 = (0..4).map(|k| (a[k] - b[k]) * (a[k] - b[k])).sum();
                        let plus: f64 = (0..4).map(|k| (a[k] + b[k]) * (a[k] + b[k])).sum();
                        minus.min(plus).sqrt()
                    })
                    .fold(0.0f64, f64::max)
            })
            .collect();
        // The scan's node balls: centred on the (sign-aligned) mean of the
        // node's own samples, which is tighter than the weight; any centre
        // gives a valid bound.
        let chord = |a: [f64; 4], b: [f64; 4]| {
            let minus: f64 = (0..4).map(|k| (a[k] - b[k]) * (a[k] - b[k])).sum();
            let plus: f64 = (0..4).map(|k| (a[k] + b[k]) * (a[k] + b[k])).sum();
            minus.min(plus).sqrt()
        };
        let (centres, radii): (Vec<[f64; 4]>, Vec<f64>) = (0..self.som.len())
            .map(|i| {
                let w = self.som.prototype(i);
                let mut sum = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
                for &j in &self.owned[i] {
                    let s = self.samples[j as usize];
                    let s = if s.dot(w) < 0.0 { -s } else { s };
                    sum = Quat::from_xyzw(sum.x + s.x, sum.y + s.y, sum.z + s.z, sum.w + s.w);
                }
                let c = sum.try_normalize().unwrap_or(w).to_array();
                let r = self.owned[i].iter().map(|&j| chord(c, self.samples[j as usize].to_array())).fold(0.0f64, f64::max);
                (c, r * (1.0 + 1e-12) + 1e-12)
            })
            .unzip();
        self.nodes = NodeBounds {
            x: centres.iter().map(|p| p[0]).collect(),
            y: centres.iter().map(|p| p[1]).collect(),
            z: centres.iter().map(|p| p[2]).collect(),
            w: centres.iter().map(|p| p[3]).collect(),
            norm2: centres.iter().map(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]).collect(),
            radius: radii,
            prune: self.samples.iter().all(|s| (s.norm_squared() - 1.0).abs() <= 1e-12),
        };
        let l = self.som.lattice();
        let reach = self.params.reach;
        (0..self.som.len())
            .map(|i| {
                let (r0, c0, l0) = l.coords(i);
                let mut m = 0.0f64;
                for li in l0.saturating_sub(reach)..=(l0 + reach).min(l.layers - 1) {
                    for ri in r0.saturating_sub(reach)..=(r0 + reach).min(l.rows - 1) {
                        for ci in c0.saturating_sub(reach)..=(c0 + reach).min(l.cols - 1) {
                            m = m.max(own[(li * l.rows + ri) * l.cols + ci]);
                        }
                    }
                }
                // Room for the rounding of the norms here and of the
                // winner's distance at query time.
                m * (1.0 + 1e-12) + 1e-12
            })
            .collect()
    }
}
