//! The correction loop: an invalid query moved onto the margin-inflated
//! local hull, step by step, until valid.

use super::knn::Nearest;
use super::logmap::exp_at;
use super::proofs::{Hint, Test};
use super::LearnedConstraint;
use crate::hull::CORRAL;
use crate::quat::Quat;
use crate::som::SignMode;

/// How far past the inflated hull a correction step goes, at most, in
/// units of `h`: `min(d - m, OVERSHOOT * h)` for a query `d - m` outside.
/// A step that stops exactly on the hull leaves a residue of about 1e-3
/// of its length (the hull of the new point's neighbours is not the old
/// one), so exact landings converged only linearly: five hull evaluations
/// for most invalid queries, the last ones chasing residues of 1e-6 to
/// 1e-12 rad. Going this little further ends most corrections one or two
/// evaluations earlier; corrected rows then lie up to `OVERSHOOT * h`
/// inside the boundary instead of on it, which moved the mean 3-D error by
/// about 1e-4 relative or less while saving a quarter to a half of the
/// time per correction; `1e-2` was no faster and cost more error
/// (`docs/design/learned-constraint.md`).
pub(crate) const OVERSHOOT: f64 = 1e-3;

impl LearnedConstraint {
    /// [`Self::correct`] with a [`Self::test`] hint.
    pub(crate) fn correct_hinted(&self, q: Quat, hint: &mut Hint) -> Quat {
        let Test::Invalid { win, near, offset } = self.test(q, hint) else {
            return q;
        };
        // The first step's neighbours and offset as the test left them (the
        // same values a fresh `hull_offset(q)` would give).
        // The samples that gave the last hull point, when known.
        let mut corral = ([0u32; CORRAL], 0);
        let mut with_corral = |n: &Nearest| {
            self.hull_offset_corral(q, n).map(|(o, c, k)| {
                corral = (c, k);
                o
            })
        };
        let (mut prev, first) = match (offset, near) {
            (Some(o), Some(n)) => (n, o),
            (_, Some(n)) => {
                let o = with_corral(&n);
                (n, o)
            }
            (_, None) => {
                let n = self.nearest_far(q, win, &hint.far[..hint.far_len], &mut hint.far_pick);
                hint.far_len = n.len.min(16);
                hint.far[..hint.far_len].copy_from_slice(&n.index[..hint.far_len]);
                let o = with_corral(&n);
                (n, o)
            }
        };
        let mut first = Some(first);
        let m = self.margin_h();
        let over_max = OVERSHOOT * self.h;
        let mut y = q;
        let mut reached = false;
        for _ in 0..self.params.max_iter {
            let x = match first.take() {
                Some(x) => x,
                None => {
                    // Any proof that y is valid ends the loop at y: the
                    // search and the hull below would reach the same end
                    // (`d <= m + BOUNDARY_TOL`) there. First the test's
                    // accept shortcut: a candidate sample within `lim -
                    // SAFE` bounds the hull distance below that (see
                    // `test`), without a winner search when the sample is
                    // provably a candidate (`winner_near`); tried on the
                    // nearest previous neighbour (wide margins: nearly
                    // always enough), then on the one nearest y (then on
                    // all, if that one is within the threshold but not
                    // provably a candidate). Then the previous hull
                    // point's samples alone, with bounds in place of a
                    // neighbour search (the usual end one step after a
                    // long one).
                    let accept = |j: u32| self.cuts.accept.admits(y, self.samples[j as usize]);
                    let candidate = |j: u32| self.winner_near(y, self.owner[j as usize] as usize);
                    if prev.len > 0 && accept(prev.index[0]) && candidate(prev.index[0]) {
                        reached = true;
                        break;
                    }
                    let dot = |j: u32| y.dot(self.samples[j as usize]).abs();
                    let near_prev = prev.index[..prev.len].iter().copied().max_by(|&a, &b| dot(a).total_cmp(&dot(b)));
                    // (`hull_ok`: what the corral's hull showed, when the
                    // bounds proved it local.)
                    let mut hull_ok = None;
                    if near_prev.is_some_and(|p| {
                        (accept(p) && (candidate(p) || prev.index[..prev.len].iter().any(|&j| accept(j) && candidate(j)))) || {
                            hull_ok = self.corral_alone_proves_valid(y, p, &corral.0[..corral.1]);
                            hull_ok == Some(true)
                        }
                    }) {
                        reached = true;
                        break;
                    }
                    // The neighbour search from the sample nearest y of
                    // the previous neighbours: without a winner search when
                    // y is close enough to that sample's node for the
                    // winner to be the node or a neighbour, and the list
                    // reaches at most `reach - 1` nodes further (so that
                    // all of it is of the winner's candidates).
                    let certified = near_prev.filter(|&p| {
                        let o = self.owner[p as usize] as usize;
                        self.lists.len > 0
                            && self.lists.span[p as usize * self.lists.len.div_ceil(8)] < self.params.reach
                            && self.winner_within1(y, o)
                    });
                    if !certified.is_some_and(|p| self.nearest_by_list(y, None, p, &mut prev)) {
                        let win = self.som.winner(y, SignMode::Nearest).index as usize;
                        let own = self.nearest_own(y, win);
                        if own.is_some_and(|j| self.cuts.accept.admits(y, self.samples[j as usize])) {
                            reached = true;
                            break;
                        }
                        let pivot = near_prev.into_iter().chain(own).max_by(|&a, &b| dot(a).total_cmp(&dot(b)));
                        if !pivot.is_some_and(|j| self.nearest_by_list(y, Some(win), j, &mut prev)) {
                            self.nearest_into(y, win, None, &mut prev);
                        }
                    }
                    // Valid by the previous hull point's samples alone
                    // (usually the case one short step after a long one),
                    // unless their hull was already found too far.
                    if hull_ok.is_none() && self.corral_proves_valid(y, &prev, &corral.0[..corral.1]) {
                        reached = true;
                        break;
                    }
                    self.hull_offset_corral(y, &prev).map(|(o, c, k)| {
                        corral = (c, k);
                        o
                    })
                }
            };
            let Some(x) = x else { break };
            let d = x.norm();
            if d <= m + crate::constraint::BOUNDARY_TOL {
                // Within `margin_h + BOUNDARY_TOL` of the hull: exactly the
                // full test of `is_valid`, so y is valid (its shortcuts
                // agree with that test) and need not be tested again.
                reached = true;
                break;
            }
            // Past the inflated hull by `min(d - m, OVERSHOOT * h)` (see
            // OVERSHOOT), and a little more so that rounding keeps the
            // result valid.
            let step = x.scale((d - m + (d - m).min(over_max)) / d * (1.0 + 1e-9));
            y = exp_at(y, step);
        }
        let out = if reached || self.is_valid(y) {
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
            if best.0 == f64::INFINITY {
                // No candidate near y (a far query of a sparse set, whose
                // map's nodes near y own no sample): the nearest sample.
                for &s in &self.samples {
                    let a = q.angle_to(s);
                    if a < best.0 {
                        best = (a, s);
                    }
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
