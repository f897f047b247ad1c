//! The portable pieces of the neighbour scan.

use super::{offer, Nearest};
use crate::learned::LearnedConstraint;
use crate::quat::Quat;

impl LearnedConstraint {
    /// Which of the nodes `first..first + count` (at most 64) have balls
    /// within chord `t` of `q` (`scan_mask`'s test), as bits.
    pub(crate) fn ball_mask(&self, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
        let nb = &self.nodes;
        let mut m = 0u64;
        for i in 0..count {
            let n = first + i;
            let dot = q.x * nb.x[n] + q.y * nb.y[n] + q.z * nb.z[n] + q.w * nb.w[n];
            let d2 = nb.norm2[n] + qq - 2.0 * dot.abs();
            let lim = nb.radius[n] + t;
            if d2 <= lim * lim * (1.0 + 1e-12) + 1e-12 {
                m |= 1 << i;
            }
        }
        m
    }

    /// Offers samples `o..end` (by node) to the running `k` nearest.
    pub(crate) fn scan_run(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        let b = &self.by_node;
        for t in o..end {
            // The same arithmetic as `Quat::dot`.
            let d = q.x * b.x[t] + q.y * b.y[t] + q.z * b.z[t] + q.w * b.w[t];
            offer(out, k, -d.abs(), b.index[t], skip);
        }
    }
}
