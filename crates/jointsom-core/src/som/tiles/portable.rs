//! The portable tile search.

use super::{TileIndex, LANES, MARGIN, MAX_TILES};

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

impl TileIndex {
    #[inline(always)]
    pub(crate) fn winner_portable(&self, q: [f64; 4], nearest: bool) -> Option<(usize, f64, bool)> {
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
        // SAFETY: as for `dp`.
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
