//! A joint constraint learned from training orientations alone: the local
//! tangent-space hull design measured in `docs/research/learned-constraint.md`.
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
//! The test works in 3-D tangent space, so it serves both swing-only data
//! (samples on a 2-D sheet, whose hull is flat: a query off the sheet, with
//! unseen twist, is invalid) and swing-plus-twist data (a 3-D valid set).

use crate::error::{invalid, Error, Result};
use crate::hull::min_norm_point;
use crate::quat::{Quat, Vec3};
use crate::som::{SignMode, Som};

/// Rotation vector (axis * angle, radians) of `p* x`, with `x`'s sign taken
/// nearest `p`: the log map at `p`.
#[inline]
pub fn tangent(p: Quat, x: Quat) -> Vec3 {
    let mut r = p.conjugate() * x;
    if r.w < 0.0 {
        r = -r;
    }
    let v = r.vector();
    let s = v.norm();
    if s == 0.0 {
        return Vec3::default();
    }
    v.scale(2.0 * s.atan2(r.w) / s)
}

/// The exp map at `p`: `p` turned by the rotation vector `t`.
#[inline]
pub fn exp_at(p: Quat, t: Vec3) -> Quat {
    let a = t.norm();
    if a == 0.0 {
        return p;
    }
    (p * Quat::from_axis_angle(t.scale(1.0 / a), a)).try_normalize().unwrap_or(p)
}

/// Hull distances below `INSIDE * h` count as inside (flat hulls of 2-D
/// data leave rounding-level residues).
const INSIDE: f64 = 1e-3;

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
    /// [`Error::InvalidParameter`] naming the bad field.
    pub fn check(&self) -> Result<()> {
        if self.k < 1 {
            return Err(invalid("k", "an integer >= 1", self.k));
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
}

impl LearnedConstraint {
    /// Builds the constraint from the map, the (sign-aligned, unit) training
    /// samples and each sample's node.
    ///
    /// # Errors
    /// Bad parameters, no samples, or owners that do not match.
    pub fn new(som: Som, samples: Vec<Quat>, owners: &[u32], params: LearnedParams) -> Result<Self> {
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
        let mut c = LearnedConstraint { som, samples, owned, params, h: 0.0, boundary: Vec::new(), locality: f64::INFINITY };
        // h: median angle from each sample to its nearest other sample;
        // locality: 95th percentile of the angle to the k-th nearest.
        let k = c.params.k;
        let (mut nn, mut kth): (Vec<f64>, Vec<f64>) = (0..c.samples.len())
            .map(|i| {
                let x = c.samples[i];
                let mut d: Vec<f64> = c
                    .candidates(x)
                    .into_iter()
                    .filter(|&j| j as usize != i)
                    .map(|j| x.angle_to(c.samples[j as usize]))
                    .collect();
                if d.is_empty() {
                    return (f64::INFINITY, f64::INFINITY);
                }
                let kk = k.min(d.len()) - 1;
                d.select_nth_unstable_by(kk, f64::total_cmp);
                let kd = d[kk];
                let first = d[..=kk].iter().copied().fold(f64::INFINITY, f64::min);
                (first, kd)
            })
            .unzip();
        nn.retain(|d| d.is_finite());
        kth.retain(|d| d.is_finite());
        nn.sort_by(f64::total_cmp);
        kth.sort_by(f64::total_cmp);
        c.h = if nn.is_empty() { 0.0 } else { nn[nn.len() / 2] };
        c.locality = if kth.is_empty() { f64::INFINITY } else { kth[(kth.len() * 95 / 100).min(kth.len() - 1)] };
        c.boundary = (0..c.samples.len())
            .filter(|&i| {
                let x = c.samples[i];
                let t = c.local_tangents_excluding(x, Some(i as u32));
                min_norm_point(&t).is_none_or(|(p, _)| p.norm() > INSIDE * c.h)
            })
            .map(|i| c.samples[i])
            .collect();
        Ok(c)
    }

    pub fn params(&self) -> LearnedParams {
        self.params
    }

    /// Changes the margin (units of `h`) without refitting: the index, the
    /// samples and `h` do not depend on it.
    ///
    /// # Errors
    /// A margin that is negative or not finite.
    pub fn set_margin(&mut self, margin: f64) -> Result<()> {
        LearnedParams { margin, ..self.params }.check()?;
        self.params.margin = margin;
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

    pub fn som(&self) -> &Som {
        &self.som
    }

    pub fn samples(&self) -> &[Quat] {
        &self.samples
    }

    /// Samples owned by the winner of `q` and its lattice neighbours.
    fn candidates(&self, q: Quat) -> Vec<u32> {
        let win = self.som.winner(q, SignMode::Nearest).index as usize;
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let reach = self.params.reach;
        let mut out = Vec::new();
        for li in l0.saturating_sub(reach)..=(l0 + reach).min(l.layers - 1) {
            for ri in r0.saturating_sub(reach)..=(r0 + reach).min(l.rows - 1) {
                for ci in c0.saturating_sub(reach)..=(c0 + reach).min(l.cols - 1) {
                    out.extend_from_slice(&self.owned[(li * l.rows + ri) * l.cols + ci]);
                }
            }
        }
        out
    }

    /// Tangent vectors at `q` of its `k` nearest candidate samples.
    fn local_tangents(&self, q: Quat) -> Vec<Vec3> {
        self.local_tangents_excluding(q, None)
    }

    fn local_tangents_excluding(&self, q: Quat, skip: Option<u32>) -> Vec<Vec3> {
        let mut cand: Vec<(f64, u32)> = self
            .candidates(q)
            .into_iter()
            .filter(|&j| Some(j) != skip)
            .map(|j| (-q.dot(self.samples[j as usize]).abs(), j))
            .collect();
        let k = self.params.k.min(cand.len());
        if k == 0 {
            return Vec::new();
        }
        cand.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let near = &cand[..k];
        // Angles from |dot| (the keys are -|dot|), kept within locality of the nearest.
        let angle = |key: f64| 2.0 * (-key).min(1.0).acos();
        let nearest = near.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
        let limit = angle(nearest) + self.locality;
        near.iter()
            .filter(|c| angle(c.0) <= limit)
            .map(|&(_, j)| tangent(q, self.samples[j as usize]))
            .collect()
    }

    /// The tangent-space offset from `q` to its local hull (zero inside).
    /// It is at least `nearest - locality` long (then pointing at the
    /// nearest sample): a query farther than the data's local scale from
    /// every sample is outside, whatever the hull of distant samples says.
    fn hull_offset(&self, q: Quat) -> Option<Vec3> {
        let t = self.local_tangents(q);
        let (p, _) = min_norm_point(&t)?;
        let near = t.iter().copied().min_by(|a, b| a.norm().total_cmp(&b.norm()))?;
        let floor = near.norm() - self.locality;
        Some(if floor > p.norm() { near.scale(floor / near.norm()) } else { p })
    }

    fn margin_h(&self) -> f64 {
        self.params.margin * self.h
    }

    /// Rotation angle from `q` to its local hull (0 inside it).
    ///
    /// # Preconditions
    /// `q` has unit length (likewise below).
    pub fn hull_distance(&self, q: Quat) -> f64 {
        self.hull_offset(q).map_or(f64::INFINITY, |x| x.norm())
    }

    pub fn is_valid(&self, q: Quat) -> bool {
        self.hull_distance(q) <= self.margin_h() + crate::constraint::BOUNDARY_TOL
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
    /// bit); otherwise moved onto the inflated local hull, repeatedly, in
    /// the hemisphere of `q`. If the steps do not reach the region, the
    /// nearest training sample is returned (always valid data).
    pub fn correct(&self, q: Quat) -> Quat {
        if self.is_valid(q) {
            return q;
        }
        let m = self.margin_h();
        let mut y = q;
        for _ in 0..self.params.max_iter {
            let Some(x) = self.hull_offset(y) else { break };
            let d = x.norm();
            if d <= m + crate::constraint::BOUNDARY_TOL {
                break;
            }
            // Stop just inside the inflated hull so that rounding keeps the
            // result valid.
            let step = x.scale((d - m) / d * (1.0 + 1e-9));
            y = exp_at(y, step);
        }
        let out = if self.is_valid(y) {
            y
        } else {
            let mut best = (f64::INFINITY, q);
            for j in self.candidates(y) {
                let s = self.samples[j as usize];
                let a = q.angle_to(s);
                if a < best.0 {
                    best = (a, s);
                }
            }
            best.1
        };
        if out.dot(q) < 0.0 {
            -out
        } else {
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::constraint::ConeConstraint;
    use crate::som::{train, Lattice, SomParams};

    fn cone_data(n: usize, max: f64) -> Vec<Quat> {
        crate::synthetic::spiral_cap(n, max)
    }

    #[test]
    fn tangent_and_exp_are_inverse() {
        let p = Quat::from_axis_angle(Vec3::new(0.0, 0.6, 0.8), 0.7);
        let x = Quat::from_axis_angle(Vec3::new(0.3, -0.2, 0.9).try_normalize().unwrap(), 1.1);
        let t = tangent(p, x);
        assert!((t.norm() - p.angle_to(x)).abs() < 1e-12);
        assert!(exp_at(p, t).angle_to(x) < 1e-12);
        assert!(tangent(p, -x).norm() - t.norm() < 1e-12);
    }

    #[test]
    fn learned_cone_is_close_to_the_true_cone() {
        let data = cone_data(3000, 1.2);
        let params = SomParams { lattice: Lattice::grid(20, 20), ..SomParams::default() };
        let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
        let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
        assert!(c.h() > 0.0 && c.h() < 0.1);
        let cone = ConeConstraint::new(Vec3::X, 1.2).unwrap();
        let (mut wrong, mut n, mut err) = (0, 0, 0.0);
        for i in 0..400 {
            // Shortest arcs to directions over the sphere (a spiral).
            let u = (i as f64 + 0.5) / 400.0;
            let cx = 1.0 - 2.0 * u;
            let s = (1.0 - cx * cx).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            let q = Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()));
            let got = c.correct(q);
            assert!(c.is_valid(got));
            if c.is_valid(q) {
                assert_eq!(got.to_array(), q.to_array());
            }
            wrong += usize::from(c.is_valid(q) != cone.is_valid(q));
            let ideal = cone.correct(q);
            err += (got.rotate(Vec3::X) - ideal.rotate(Vec3::X)).norm();
            n += 1;
        }
        assert!(wrong <= 8, "{wrong} of {n} classified differently from the true cone");
        assert!(err / (n as f64) < 0.02, "mean 3D error {}", err / n as f64);
        // Boundary samples sit near the true boundary; depth grows inward.
        assert!(!c.boundary_samples().is_empty() && c.boundary_samples().len() < 600);
        for b in c.boundary_samples() {
            assert!(Vec3::X.angle_to(b.rotate(Vec3::X)) > 1.2 - 0.15);
        }
        let centre = Quat::IDENTITY;
        let mid = Quat::from_axis_angle(Vec3::Z, 0.6);
        assert!(c.signed_distance(centre) < c.signed_distance(mid));
        assert!((c.signed_distance(centre) + 1.2).abs() < 0.1, "centre {} boundary {}", c.signed_distance(centre), c.boundary_samples().len());
    }

    #[test]
    fn bad_parameters_and_inputs() {
        let data = cone_data(50, 1.0);
        let params = SomParams { lattice: Lattice::grid(3, 3), ..SomParams::default() };
        let (som, summary) = train(&params, &data, 1, &mut |_| true).unwrap();
        let bad = LearnedParams { k: 0, ..LearnedParams::default() };
        assert!(LearnedConstraint::new(som.clone(), data.clone(), &summary.winners, bad).is_err());
        assert!(LearnedConstraint::new(som.clone(), data.clone(), &summary.winners[1..], LearnedParams::default()).is_err());
        assert!(LearnedConstraint::new(som, Vec::new(), &[], LearnedParams::default()).is_err());
    }
}
