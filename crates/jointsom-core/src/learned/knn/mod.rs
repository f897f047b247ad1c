//! The `k` nearest candidates of a query (the samples of the nodes in its
//! winner's reach box, by the sign-free key `-|q.s|`, ties by index): the
//! box scan, pruned by node and block balls, and the scans for queries far
//! from the data. The vector scans (`avx2.rs`, `avx512.rs`) find the same
//! set in the same order as the portable one (`portable.rs`).

use super::build::NodeBounds;
use super::{LearnedConstraint, K_MAX};
use crate::quat::Quat;
use crate::simd::Level;
use crate::som::SignMode;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
mod portable;

/// Smallest reach at which the box scan goes through the block balls
/// (`Tiles`), on 3-D lattices: there a reach box has up to 81 rows of
/// nodes, and the blocks save most of the node tests. A 2-D map's box has
/// a few rows, where blocks were slower than rows, so 2-D maps scan rows
/// (`docs/design/performance.md`, "The learned constraint's queries").
const TILE_REACH: usize = 2;

/// Most candidate slots (samples plus padding) of a reach box that
/// [`LearnedConstraint::nearest_far`] keys on the stack (14 KiB in all).
const FAR_MAX: usize = 512;

/// The placeholder index of [`LearnedConstraint::far_seed_avx512`]'s
/// entries (above every sample index: ties rank real samples first).
const SEED: u32 = u32::MAX - 1;

/// The chord `T` of the node masks for the running `k`-th key `-|q.s_k|`
/// (see `scan_mask`): `T^2 = |q|^2 + 1 - 2 |q.s_k| + 2e-12` (relative for
/// large `q`); +inf (no pruning) while the key is +inf.
#[inline]
pub(crate) fn mask_radius(qq: f64, key: f64) -> f64 {
    (qq + 1.0 + 2.0 * key + 2e-12 * qq.max(1.0)).max(2e-12).sqrt()
}

/// The running `k` nearest of a neighbour scan: offered runs of samples
/// (by node), asked for the current `k`-th key (a bound that only falls).
#[cfg(target_arch = "x86_64")]
trait Running {
    /// Offers samples `o..end` (by node).
    ///
    /// # Safety
    /// The CPU supports the implementation's instruction set (AVX-512F; AVX2
    /// and FMA for `Avx2Run`), and `o <= end <=` the sample count (a run of
    /// `by_node`, whose columns are padded past the last sample).
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>);
    /// At least the final `k`-th key (+inf while fewer are held).
    ///
    /// # Safety
    /// The CPU supports the implementation's instruction set.
    unsafe fn worst(&self, k: usize) -> f64;
}

/// See [`LearnedConstraint::far_seed_floor`].
struct FarSeed {
    floor: f64,
    qq: f64,
    t: f64,
    rows: (usize, usize),
    cols: (usize, usize),
}

/// Inserts `(key, j)` into the ascending `k` nearest if it beats the last.
#[inline(always)]
pub(crate) fn offer(out: &mut Nearest, k: usize, key: f64, j: u32, skip: Option<u32>) {
    let worst = if out.len < k { (f64::INFINITY, u32::MAX) } else { (out.keys[k - 1], out.index[k - 1]) };
    if !(key < worst.0 || (key == worst.0 && j < worst.1)) || Some(j) == skip {
        return;
    }
    let mut p = out.len.min(k - 1);
    while p > 0 && (key < out.keys[p - 1] || (key == out.keys[p - 1] && j < out.index[p - 1])) {
        out.keys[p] = out.keys[p - 1];
        out.index[p] = out.index[p - 1];
        p -= 1;
    }
    out.keys[p] = key;
    out.index[p] = j;
    out.len = (out.len + 1).min(k);
}

/// How a far query's box scan on a 3-D lattice gets its first floor (speed
/// only: either floor gives the same `k` nearest). Every
/// [`FarPick::PERIOD`]-th far query computes both floors, that of the
/// winner's neighbourhood ([`LearnedConstraint::far_seed_avx2`]) and that
/// of the previous far query's nearest
/// ([`LearnedConstraint::raise_far_floor`]), and notes which was higher;
/// the queries in between compute only that one (the other when it does
/// not apply). Which is higher depends on the map (on one trained map
/// nearly always the neighbourhood's, on another always the seed's, where
/// the neighbourhood floor left the scan keying most of the box), so the
/// choice is measured as the batch goes.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct FarPick {
    pub(crate) seed_higher: bool,
    pub(crate) since: u8,
}

impl FarPick {
    const PERIOD: u8 = 32;
}

/// The `k` nearest candidates as keys `-|q.s|` and sample indices,
/// ascending by `(key, index)`; slots past `len` hold `(+inf, u32::MAX)`.
pub(crate) struct Nearest {
    pub(crate) keys: [f64; K_MAX],
    pub(crate) index: [u32; K_MAX],
    pub(crate) len: usize,
}

impl Nearest {
    pub(crate) fn new() -> Self {
        Nearest { keys: [f64::INFINITY; K_MAX], index: [u32::MAX; K_MAX], len: 0 }
    }

    /// The `k`-th key, or +inf while fewer are held.
    #[inline(always)]
    pub(crate) fn worst(&self, k: usize) -> f64 {
        if self.len < k {
            f64::INFINITY
        } else {
            self.keys[k - 1]
        }
    }
}

impl LearnedConstraint {
    /// A lower bound on the rotation angle from unit `q` to every sample
    /// of its candidate set, from the winner alone (see `reach_radius`):
    /// the chord bound `c = D - R`, as an angle `4 asin(c / 2)`.
    #[cfg(test)]
    pub(crate) fn angle_floor(&self, q: Quat, win: &crate::som::Winner) -> f64 {
        4.0 * (self.chord_floor(q, win) / 2.0).min(1.0).asin()
    }

    /// The chord form of [`Self::angle_floor`] (0 when there is no bound).
    #[inline]
    pub(crate) fn chord_floor(&self, q: Quat, win: &crate::som::Winner) -> f64 {
        let c = win.dist2.sqrt() - self.reach_radius[win.index as usize];
        if c <= 0.0 || !c.is_finite() {
            return 0.0;
        }
        // Unit samples and a unit q are at most 2 apart; keep the rounding
        // of |q| out of the bound.
        (c - 1e-12 - 4.0 * (q.norm() - 1.0).abs()).max(0.0)
    }

    /// The winner's own sample nearest to `q` (largest `|q.s|`, lowest
    /// index on ties), if it has any.
    pub(crate) fn nearest_own(&self, q: Quat, win: usize) -> Option<u32> {
        let b = &self.by_node;
        let mut best: Option<(f64, u32)> = None;
        for t in b.start[win]..b.start[win + 1] {
            let d = (q.x * b.x[t] + q.y * b.y[t] + q.z * b.z[t] + q.w * b.w[t]).abs();
            if best.is_none_or(|(bd, _)| d > bd) {
                best = Some((d, b.index[t]));
            }
        }
        best.map(|(_, j)| j)
    }

    /// Samples owned by the winner of `q` and its lattice neighbours.
    pub(crate) fn candidates(&self, q: Quat) -> Vec<u32> {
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

    /// Which of the nodes `first..first + count` (at most 64) may hold a
    /// sample that enters the running `k` nearest, as bits (bit `i` for
    /// node `first + i`): all of them until `k` are held. A node is left out
    /// when even the nearest point of its ball (centre `w`, chord radius
    /// `rho`) is too far: `|q -+ w| - rho > T`, where `T` is the chord of
    /// the current `k`-th key `-|q.s_k|`, less 1e-12: for a unit sample
    /// `s`, `|q.s| = (|q|^2 + 1 - chord^2) / 2`, so `T^2 = |q|^2 + 1 - 2
    /// |q.s_k| + 2e-12` (any `q`; `2 (1 - |q.s_k|)` when `q` is unit). The
    /// margins (1e-12 on the key, and relative and absolute 1e-12 on the
    /// squared test) dwarf the rounding of the keys and of `|q -+ w|^2 =
    /// |w|^2 + |q|^2 - 2 |q.w|` (about 1e-15 for unit-scale `q`), so a node
    /// left out holds only samples whose computed key is above the k-th:
    /// the set found is the same.
    #[inline]
    fn scan_mask(&self, q: Quat, qq: f64, first: usize, count: usize, k: usize, out: &Nearest) -> u64 {
        let all = if count >= 64 { u64::MAX } else { (1u64 << count) - 1 };
        if out.len < k || count > 64 || !self.nodes.prune {
            return all;
        }
        let t = mask_radius(qq, out.keys[k - 1]);
        if !t.is_finite() {
            return all;
        }
        self.ball_mask(q, qq, first, count, t)
    }

    /// The `k` candidates (samples of the winner's lattice neighbourhood)
    /// with the largest `|q.s|`, ties to the lower sample index, ascending
    /// by `(-|q.s|, index)`.
    pub(crate) fn nearest(&self, q: Quat, skip: Option<u32>) -> Nearest {
        self.nearest_from(q, self.som.winner(q, SignMode::Nearest).index as usize, skip)
    }

    /// [`Self::nearest`] with the winner of `q` known.
    fn nearest_from(&self, q: Quat, win: usize, skip: Option<u32>) -> Nearest {
        let mut out = Nearest::new();
        self.nearest_into(q, win, skip, &mut out);
        out
    }

    /// [`Self::nearest_from`] into `out` (reset first).
    pub(crate) fn nearest_into(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        *out = Nearest::new();
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 {
            // SAFETY: AVX-512F was detected (`simd`).
            unsafe { self.scan_box_avx512(q, win, skip, out) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 {
            // SAFETY: AVX2 and FMA were detected (`simd`).
            unsafe { self.scan_box_avx2(q, win, skip, out) };
            return;
        }
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        self.visit_box(win, out, |out, base, c_lo, c_hi| {
            let first = base + c_lo;
            let mut m = self.scan_mask(q, qq, first, c_hi - c_lo + 1, k, out);
            while m != 0 {
                let a = m.trailing_zeros() as usize;
                let len = (!(m >> a)).trailing_zeros() as usize;
                let (o, end) = (self.by_node.start[first + a], self.by_node.start[first + a + len]);
                self.scan_run(q, o, end, k, skip, out);
                m = if a + len >= 64 { 0 } else { m & !(((1u64 << len) - 1) << a) };
            }
        });
    }

    /// [`Self::nearest_from`]`(q, win, None)` for a query far from the
    /// data (the test's reject shortcut fired): there the running `k`-th
    /// key tightens slowly (every candidate is about as far), and the box
    /// scan merges most blocks it reads. Instead every candidate's key is
    /// computed once (as in the box scan, bit for bit) while keeping, per
    /// lane, the two largest `|q.s|`: sixteen distinct candidates, so the
    /// `k`-th largest (`k <= 16`) is at least their smallest, `L`. Only
    /// the candidates with `|q.s| >= L` are then packed and merged (a few
    /// blocks): the same `k` nearest, in the same order. On 3-D lattices
    /// (their boxes are large), for `k > 16`, or for boxes of more than
    /// [`FAR_MAX`] samples (dense data), the box scan instead, seeded by
    /// [`Self::far_seed_avx512`] for `k <= 32`, which starts it from a
    /// tight floor (`docs/design/performance.md`, "Far queries").
    pub(crate) fn nearest_far(&self, q: Quat, win: usize, seed: &[u32], pick: &mut FarPick) -> Nearest {
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 && self.params.k <= 16 && self.som.lattice().layers == 1 {
            let mut out = Nearest::new();
            // SAFETY: AVX-512F was detected (`simd`).
            if unsafe { self.nearest_far_seeded_avx512(q, win, seed, &mut out) } {
                return out;
            }
            // SAFETY: AVX-512F was detected (`simd`).
            if unsafe { self.nearest_far_avx512(q, win, &mut out) } {
                return out;
            }
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 && self.params.k <= 16 && self.som.lattice().layers == 1 {
            let mut out = Nearest::new();
            // SAFETY: AVX2 and FMA were detected (`simd`).
            if unsafe { self.nearest_far_seeded_avx2(q, win, seed, &mut out) } {
                return out;
            }
            // SAFETY: AVX2 and FMA were detected (`simd`).
            if unsafe { self.nearest_far_avx2(q, win, &mut out) } {
                return out;
            }
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 && self.params.k <= 16 {
            let mut out = Nearest::new();
            // SAFETY: AVX2 and FMA were detected (`simd`).
            unsafe {
                self.far_floors(q, win, seed, pick, &mut out, |c, q, win, out| c.far_seed_avx2(q, win, out));
                self.scan_box_avx2(q, win, None, &mut out);
            }
            debug_assert!(out.index[..out.len].iter().all(|&j| j != SEED));
            return out;
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 && self.params.k <= 32 {
            let mut out = Nearest::new();
            // SAFETY: AVX-512F was detected (`simd`).
            unsafe {
                self.far_floors(q, win, seed, pick, &mut out, |c, q, win, out| c.far_seed_avx512(q, win, out));
                self.scan_box_avx512(q, win, None, &mut out);
            }
            debug_assert!(out.index[..out.len].iter().all(|&j| j != SEED));
            return out;
        }
        self.nearest_from(q, win, None)
    }

    /// The first floor of a far query's box scan into `out` (fresh): the
    /// neighbourhood's (`near`), the seed's, or the higher of the two, as
    /// `pick` says (and updates).
    ///
    /// # Safety
    /// The CPU supports the instruction set `near` is compiled for (it is
    /// inlined into its callers, which enable it).
    #[inline(always)]
    unsafe fn far_floors(
        &self,
        q: Quat,
        win: usize,
        seed: &[u32],
        pick: &mut FarPick,
        out: &mut Nearest,
        near: impl Fn(&Self, Quat, usize, &mut Nearest),
    ) {
        if pick.since == 0 {
            near(self, q, win, out);
            pick.seed_higher = self.raise_far_floor(q, win, seed, out);
        } else if pick.seed_higher {
            if !self.raise_far_floor(q, win, seed, out) {
                near(self, q, win, out);
            }
        } else {
            near(self, q, win, out);
            if out.len == 0 {
                self.raise_far_floor(q, win, seed, out);
            }
        }
        pick.since = (pick.since + 1) % FarPick::PERIOD;
    }

    /// Raises the floor that [`Self::far_seed_avx2`] (or `_avx512`) left
    /// in `out` (fresh, or `k` placeholders) to the smallest `|q.s|` of
    /// `seed`, the previous far query's `k` nearest (distinct samples),
    /// when every one of them is a candidate of `q` (in `win`'s reach box)
    /// and that floor is higher: `k` distinct candidates are then at or
    /// above it, so it bounds the `k`-th largest `|q.s|` from below as the
    /// neighbourhood's floor does, and the scan finds the same `k` nearest
    /// in the same order (the placeholders leave in the same way). The
    /// keys' arithmetic is the scans' (`abs_dots_avx2`, and the AVX-512
    /// keys): a floor equal to a candidate's key keeps that candidate.
    /// Consecutive far queries of a Morton-ordered batch (a recording's
    /// frames outside another joint's range) share most of their nearest
    /// samples, and far from the data the neighbourhood's floor is loose:
    /// the 3-D box scan then keys most of its 700-odd nodes' samples.
    /// (`true` when it raised the floor or set one.)
    fn raise_far_floor(&self, q: Quat, win: usize, seed: &[u32], out: &mut Nearest) -> bool {
        let k = self.params.k.min(K_MAX);
        let placeholders = out.len == k && out.index[..k].iter().all(|&j| j == SEED);
        if k == 0 || seed.len() != k || self.coord.is_empty() || !(out.len == 0 || placeholders) {
            return false;
        }
        debug_assert!(seed.iter().enumerate().all(|(i, a)| !seed[..i].contains(a)), "seed samples repeat");
        let Some(floor) = self.seed_floor(q, win, seed) else {
            return false;
        };
        if placeholders && -floor >= out.keys[0] {
            return false;
        }
        out.keys[..k].fill(-floor);
        out.index[..k].fill(SEED);
        out.len = k;
        true
    }

    /// The smallest `|q.s|` of `seed` (with the scans' key arithmetic),
    /// or `None` unless every one of them is a candidate of `q` (a sample
    /// of `win`'s reach box).
    fn seed_floor(&self, q: Quat, win: usize, seed: &[u32]) -> Option<f64> {
        let (r0, c0, l0) = self.som.lattice().coords(win);
        let wc = (r0 | c0 << 10 | l0 << 20) as u32;
        let mut floor = f64::INFINITY;
        for &j in seed {
            if j as usize >= self.samples.len() || !self.in_box(j, wc) {
                return None;
            }
            let s = self.samples[j as usize];
            floor = floor.min((((q.x * s.x + q.y * s.y) + q.z * s.z) + q.w * s.w).abs());
        }
        Some(floor)
    }

    /// What the seeded far scans share: `None` unless `seed` is `k <= 16`
    /// candidates of `q` on a 2-D lattice whose reach box holds at most
    /// [`FAR_MAX`] samples in at most 64 columns; else the floor `L` (the
    /// smallest `|q.s|` of the seed, with the keys' arithmetic), `|q|^2`,
    /// the node-mask chord of `L` and the box's rows and columns.
    fn far_seed_floor(&self, q: Quat, win: usize, seed: &[u32]) -> Option<FarSeed> {
        let k = self.params.k.min(K_MAX);
        let l = self.som.lattice();
        if k == 0 || k > 16 || seed.len() != k || l.layers != 1 || !self.nodes.prune || self.coord.is_empty() {
            return None;
        }
        let floor = self.seed_floor(q, win, seed)?;
        let (r0, c0, _) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let (ra, rb) = (r0.saturating_sub(reach), (r0 + reach).min(l.rows - 1));
        let b = &self.by_node;
        let total: usize = (ra..=rb).map(|r| b.start[r * l.cols + cb + 1] - b.start[r * l.cols + ca]).sum();
        if total > FAR_MAX || cb - ca + 1 > 64 {
            return None;
        }
        let qq = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
        Some(FarSeed { floor, qq, t: mask_radius(qq, -floor), rows: (ra, rb), cols: (ca, cb) })
    }

    /// The tiled box scan with the block masks of `mask` (inlined into
    /// the callers above, so compiled for their instruction sets).
    ///
    /// # Safety
    /// The CPU supports the instruction sets of `A` and of `mask` (this
    /// function is inlined into callers that enable them). Every index it
    /// reads comes from `self`'s own tables or is checked.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn scan_box_tiled_by<A: Running>(
        &self,
        q: Quat,
        win: usize,
        skip: Option<u32>,
        out: &mut A,
        mask: impl Fn(&NodeBounds, Quat, f64, usize, usize, f64) -> u64,
    ) {
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let reach = self.params.reach;
        let span = |c: usize, r: usize, n: usize| (c.saturating_sub(r), (c + r).min(n - 1));
        // SAFETY: the caller's instruction set (`A`'s).
        let scan = |out: &mut A, o: usize, end: usize| unsafe { out.run(self, q, o, end, k, skip) };
        let (ia, ib) = span(c0, 1, l.cols);
        let (ra, rb) = span(r0, 1, l.rows);
        let (la, lb) = span(l0, 1, l.layers);
        for li in la..=lb {
            for ri in ra..=rb {
                let base = (li * l.rows + ri) * l.cols;
                scan(out, self.by_node.start[base + ia], self.by_node.start[base + ib + 1]);
            }
        }
        let t = &self.tiles;
        let (bra, brb) = span(r0, reach, l.rows);
        let (bca, bcb) = span(c0, reach, l.cols);
        let (bla, blb) = span(l0, reach, l.layers);
        let mut cache = (f64::NAN, f64::INFINITY);
        let mut radius = |out: &A| {
            // SAFETY: the caller's instruction set (`A`'s).
            let key = unsafe { out.worst(k) };
            if key.to_bits() != cache.0.to_bits() {
                cache = (key, mask_radius(qq, key));
            }
            cache.1
        };
        let nb = &self.nodes;
        for tl in bla / 2..=blb / 2 {
            let first = (tl * t.rows + bra / 2) * t.cols + bca / 2;
            let last = (tl * t.rows + brb / 2) * t.cols + bcb / 2;
            let mut chunk = first;
            while chunk <= last {
                let count = (last + 1 - chunk).min(64);
                let tr = radius(out);
                // SAFETY: the caller's instruction set (`A`'s and `mask`'s); chunk + count <= tiles.
                let mut m = if tr.is_finite() {
                    mask(&t.balls, q, qq, chunk, count, tr)
                } else if count == 64 {
                    u64::MAX
                } else {
                    (1u64 << count) - 1
                };
                while m != 0 {
                    let tile = chunk + m.trailing_zeros() as usize;
                    m &= m - 1;
                    let (tc, trow) = (tile % t.cols, tile / t.cols % t.rows);
                    // The flat run of blocks includes columns outside the box.
                    if tc < bca / 2 || tc > bcb / 2 || trow < bra / 2 || trow > brb / 2 {
                        continue;
                    }
                    for li in (2 * tl).max(bla)..=(2 * tl + 1).min(blb) {
                        for ri in (2 * trow).max(bra)..=(2 * trow + 1).min(brb) {
                            let inner_row = (la..=lb).contains(&li) && (ra..=rb).contains(&ri);
                            for ci in (2 * tc).max(bca)..=(2 * tc + 1).min(bcb) {
                                if inner_row && (ia..=ib).contains(&ci) {
                                    continue;
                                }
                                let u = (li * l.rows + ri) * l.cols + ci;
                                let (o, end) = (self.by_node.start[u], self.by_node.start[u + 1]);
                                if o == end {
                                    continue;
                                }
                                let tr = radius(out);
                                if tr.is_finite() {
                                    // The node test of `scan_mask`.
                                    let dot = q.x * nb.x[u] + q.y * nb.y[u] + q.z * nb.z[u] + q.w * nb.w[u];
                                    let d2 = nb.norm2[u] + qq - 2.0 * dot.abs();
                                    let lim = nb.radius[u] + tr;
                                    if d2 > lim * lim * (1.0 + 1e-12) + 1e-12 {
                                        continue;
                                    }
                                }
                                scan(out, o, end);
                            }
                        }
                    }
                }
                chunk += count;
            }
        }
    }

    /// The rows of nodes the neighbour scan visits, as `visit(out, base,
    /// c_lo, c_hi)` for nodes `base + c_lo ..= base + c_hi`: the winner's
    /// immediate neighbourhood first, so that the k-th key is tight before
    /// the wider scan (fewer insertions), then the rest of the reach box,
    /// skipping what was visited. The set found is the same in any order.
    #[inline(always)]
    fn visit_box(&self, win: usize, out: &mut Nearest, mut visit: impl FnMut(&mut Nearest, usize, usize, usize)) {
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let inner = reach.min(1);
        let span = |c: usize, r: usize, n: usize| (c.saturating_sub(r), (c + r).min(n - 1));
        let (ia, ib) = span(c0, inner, l.cols);
        let (ra, rb) = span(r0, inner, l.rows);
        let (la, lb) = span(l0, inner, l.layers);
        for li in la..=lb {
            for ri in ra..=rb {
                visit(out, (li * l.rows + ri) * l.cols, ia, ib);
            }
        }
        for li in l0.saturating_sub(reach)..=(l0 + reach).min(l.layers - 1) {
            for ri in r0.saturating_sub(reach)..=(r0 + reach).min(l.rows - 1) {
                let base = (li * l.rows + ri) * l.cols;
                if (la..=lb).contains(&li) && (ra..=rb).contains(&ri) {
                    if ca < ia {
                        visit(out, base, ca, ia - 1);
                    }
                    if ib < cb {
                        visit(out, base, ib + 1, cb);
                    }
                } else {
                    visit(out, base, ca, cb);
                }
            }
        }
    }
}
