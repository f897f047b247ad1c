//! Training at learning rate 1 on a map of copies.
//!
//! At `lr = 1` a presentation sets every node of the winner's box to the
//! pattern itself, so the map holds few distinct weight vectors: on the
//! paper's 30 x 30 map with radius-4 boxes of 81 nodes, about 33 of them
//! once the initial weights are overwritten. This module keeps the map in
//! that form during such epochs: a table of *slots* (one per distinct
//! vector) and, for every node, the slot it holds. A presentation
//!
//! * measures the pattern against the slots, not the nodes (the exact f64
//!   distance in the scalar kernel's order, so every node of a slot has
//!   that distance bit for bit), and takes the smallest `(distance, lowest
//!   node)`: the strict winner with its tie rule (the lowest node index);
//! * writes one new slot and the box's node entries.
//!
//! Each slot keeps `first`, a lower bound on its lowest node: exact when
//! set (a new slot's lowest node is its box's first node), and it only
//! becomes stale, never too high, because a slot only loses nodes (a
//! pattern gets a new slot). So the best slot by `(distance, first)` is the
//! winner as soon as its `first` node still holds it; otherwise the next
//! node holding it is looked for inside the box it was written with (its
//! nodes all lie there), and the search is repeated, or the slot is dead.
//! A slot that loses its last node stays in the search until the next
//! sweep: every `SWEEP_PERIOD` presentations the slots some node holds are
//! marked (one pass over the nodes) and the others freed for the next new
//! patterns, so the search length stays near the live count (about 33 live
//! and up to 32 dead here; the timings: `docs/design/performance.md`,
//! "Training"). When most slots are free, as after the
//! random initial weights are overwritten, the live ones are renumbered to
//! the front.
//!
//! The weights are written back (with their f32 copies and norms) at the
//! end of every epoch; the slots are kept for the next epoch at `lr = 1`. The result is the presentation-by-presentation
//! algorithm's, bit for bit, with `lr = 1` as an exact copy (see
//! [`super::Som::present`]).

use super::training::NodeBox;
use super::winner::Kernel;
use crate::lattice::Lattice;
use crate::simd::Level;

/// Whether `kernel` asks for vector code and this CPU runs
/// [`Level::Avx2`] (the scalar kernel runs the plain loops, so tests
/// compare both).
fn avx2(kernel: Kernel) -> bool {
    kernel.runnable().level() != Level::Portable && Level::Avx2.supported()
}

/// Presentations between two sweeps for dead slots. Between two, up to
/// this many dead slots lengthen the search.
const SWEEP_PERIOD: usize = 32;

/// `first` of a free slot (+inf components, so distance +inf).
const NO_NODE: f64 = u32::MAX as f64;

/// Slots are measured 4 at a time (`LANES`), two blocks of 4 per step: the
/// searches run to the next multiple of `STEP`, over free slots.
const LANES: usize = 4;
const STEP: usize = 2 * LANES;

pub(super) struct Copies {
    /// The slot each node holds.
    owner: Vec<u32>,
    /// The slots' vectors, component by component (free slots: +inf).
    v: [Vec<f64>; 4],
    /// A lower bound on each slot's lowest node (see the module docs), as
    /// f64 (node indices are below 2^32, exact) so that the vector search
    /// compares it with the distances' instructions; `NO_NODE` if free.
    first: Vec<f64>,
    /// The box each slot was written with: its nodes all lie inside.
    boxes: Vec<NodeBox>,
    /// Each slot's distance to the current pattern.
    dist: Vec<f64>,
    /// Free slots below `len`, for the next patterns.
    free_list: Vec<u32>,
    /// Scratch for compactions: each old slot's new number.
    renumber: Vec<u32>,
    /// Slots below this are live, dead (until the next sweep) or free.
    len: usize,
    /// The node count (`owner` has `LANES * 2` more entries, no slot's).
    n: usize,
    since_sweep: usize,
    /// Whether the last search found several slots at the smallest
    /// distance.
    tie: bool,
    /// Whether to run the AVX2 loops.
    avx2: bool,
    /// Node index steps: one row, one layer.
    cols: usize,
    layer: usize,
}

impl Copies {
    /// The map `w` (four component slices of the lattice's length) as slots:
    /// nodes with bit-identical weights share one. `kernel` chooses the
    /// vector loops (any but [`Kernel::SCALAR`], where the CPU has AVX2 and FMA) or
    /// the plain ones; the answers are the same.
    pub(super) fn new(lattice: Lattice, w: [&[f64]; 4], kernel: Kernel) -> Copies {
        let n = lattice.len();
        // Live slots hold a node each; at most SWEEP_PERIOD more are
        // written before a sweep frees the dead; searches read up to the
        // next multiple of 4.
        let cap = (n + SWEEP_PERIOD).div_ceil(STEP) * STEP;
        let mut by_bits = std::collections::HashMap::with_capacity(n);
        let mut c = Copies {
            owner: Vec::with_capacity(n + 2 * LANES),
            v: [0, 1, 2, 3].map(|_| vec![f64::INFINITY; cap]),
            first: vec![NO_NODE; cap],
            boxes: vec![NodeBox { start: 0, rows: 0, cols: 0, layers: 0 }; cap],
            dist: vec![f64::INFINITY; cap],
            free_list: Vec::new(),
            renumber: vec![0; cap],
            len: 0,
            n,
            since_sweep: 0,
            tie: false,
            avx2: avx2(kernel),
            cols: lattice.cols,
            layer: lattice.rows * lattice.cols,
        };
        // Per slot, the lattice bounds (row, col, layer) of its nodes.
        let mut bounds: Vec<[usize; 6]> = Vec::new();
        for i in 0..n {
            let wi = w.map(|c| c[i]);
            let key = wi.map(f64::to_bits);
            let (r, col, l) = lattice.coords(i);
            let next = bounds.len();
            let s = *by_bits.entry(key).or_insert(next);
            if s == next {
                for (v, wk) in c.v.iter_mut().zip(wi) {
                    v[s] = wk;
                }
                c.first[s] = i as f64;
                bounds.push([r, r, col, col, l, l]);
            } else {
                let b = &mut bounds[s];
                *b = [b[0].min(r), b[1].max(r), b[2].min(col), b[3].max(col), b[4].min(l), b[5].max(l)];
            }
            c.owner.push(s as u32);
        }
        for (s, b) in bounds.iter().enumerate() {
            c.boxes[s] = NodeBox {
                start: ((b[4] * lattice.rows + b[0]) * lattice.cols + b[2]) as u32,
                rows: (b[1] - b[0] + 1) as u32,
                cols: (b[3] - b[2] + 1) as u32,
                layers: (b[5] - b[4] + 1) as u32,
            };
        }
        c.len = bounds.len();
        // Padding for the vector scans (which mask it off).
        c.owner.resize(n + 2 * LANES, u32::MAX);
        c
    }

    /// The number of slots searched (live and not yet collected).
    #[cfg(test)]
    pub(super) fn slots(&self) -> usize {
        self.len
    }

    /// The searched length: `len` up to a multiple of `STEP`.
    #[inline]
    fn span(&self) -> usize {
        self.len.div_ceil(STEP) * STEP
    }

    /// One presentation of `x` at learning rate 1: the strict winner (ties to
    /// the lowest node), whose box (`boxes[winner]`) then holds `x`.
    pub(super) fn present(&mut self, x: [f64; 4], boxes: &[NodeBox]) -> usize {
        let mut best = self.measure(x);
        let win = loop {
            let f = self.first[best] as u32;
            if self.owner[f as usize] == best as u32 {
                break f as usize;
            }
            // The slot lost its lowest node since `first` was set: look for
            // the next one, or drop the slot, and choose again. (With no
            // other slot at the same distance the choice cannot change.)
            match self.find(best, f as usize + 1) {
                Some(g) => {
                    self.first[best] = g as f64;
                    if !self.tie {
                        break g as usize;
                    }
                }
                None => self.free(best),
            }
            best = self.choose();
        };
        let b = boxes[win];
        let s = match self.free_list.pop() {
            Some(s) => s as usize,
            None => {
                self.len += 1;
                self.len - 1
            }
        };
        for (k, v) in self.v.iter_mut().enumerate() {
            v[s] = x[k];
        }
        self.first[s] = b.start as f64;
        self.boxes[s] = b;
        for li in 0..b.layers as usize {
            for r in 0..b.rows as usize {
                let a = b.start as usize + li * self.layer + r * self.cols;
                self.fill(a, b.cols as usize, s as u32);
            }
        }
        self.since_sweep += 1;
        if self.since_sweep >= SWEEP_PERIOD {
            self.sweep();
        }
        win
    }

    /// Every slot's distance to `x` (into `dist`) and the best slot.
    #[inline]
    fn measure(&mut self, x: [f64; 4]) -> usize {
        let n = self.span();
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: AVX2 checked in `new`; every array has at least `n`
            // entries, a multiple of `STEP`.
            let m = unsafe { measure_avx2(&self.v, &mut self.dist, n, x) };
            return self.pick(m);
        }
        let [vx, vy, vz, vw] = &self.v;
        for (k, d) in self.dist[..n].iter_mut().enumerate() {
            let (dx, dy, dz, dw) = (vx[k] - x[0], vy[k] - x[1], vz[k] - x[2], vw[k] - x[3]);
            *d = dx * dx + dy * dy + dz * dz + dw * dw;
        }
        self.choose()
    }

    /// The slot with the smallest `(dist, first)`.
    #[inline]
    fn choose(&mut self) -> usize {
        let n = self.span();
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: as in `measure`.
            return self.pick(unsafe { min_avx2(&self.dist, n) });
        }
        self.pick(self.dist[..n].iter().fold(f64::INFINITY, |m, &d| if d < m { d } else { m }))
    }

    /// Among the slots at distance `m` (the smallest), the one with the
    /// lowest `first`; `tie` records whether there were several.
    #[inline]
    fn pick(&mut self, m: f64) -> usize {
        let n = self.span();
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: as in `measure`.
            let (best, tie) = unsafe { pick_avx2(&self.dist, &self.first, n, m) };
            self.tie = tie;
            return best;
        }
        let (mut best, mut bf, mut count) = (0, NO_NODE, 0);
        for (k, (&d, &f)) in self.dist[..n].iter().zip(&self.first[..n]).enumerate() {
            if d == m {
                count += 1;
                if f < bf {
                    (best, bf) = (k, f);
                }
            }
        }
        debug_assert!(bf != NO_NODE, "no slot holds a node");
        self.tie = count > 1;
        best
    }

    /// Sets `owner[a..a + len]` to `s`.
    #[inline]
    fn fill(&mut self, a: usize, len: usize, s: u32) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 && len >= 4 {
            // SAFETY: AVX2; the run lies inside `owner` (a box row).
            unsafe { fill_avx2(&mut self.owner[a..a + len], s) };
            return;
        }
        self.owner[a..a + len].fill(s);
    }

    /// The lowest node from `from` on that holds slot `s`, if any (all its
    /// nodes lie in its box).
    fn find(&self, s: usize, from: usize) -> Option<u32> {
        let b = self.boxes[s];
        // Start at the row of `from` (or the box's first row).
        let rel = from.saturating_sub(b.start as usize);
        let (l0, r0) = (rel / self.layer, rel % self.layer / self.cols);
        let (l0, r0) = if l0 >= b.layers as usize { return None } else { (l0, r0.min(b.rows as usize)) };
        for li in l0..b.layers as usize {
            let r1 = if li == l0 { r0 } else { 0 };
            for r in r1..b.rows as usize {
                let a = b.start as usize + li * self.layer + r * self.cols;
                let e = a + b.cols as usize;
                if e <= from {
                    continue;
                }
                let a = a.max(from);
                #[cfg(target_arch = "x86_64")]
                if self.avx2 {
                    // SAFETY: AVX2; `a < e <= n` and `owner` has 8 entries
                    // past `n`.
                    if let Some(j) = unsafe { find_avx2(&self.owner, a, e, s as u32) } {
                        return Some(j as u32);
                    }
                    continue;
                }
                if let Some(j) = self.owner[a..e].iter().position(|&o| o == s as u32) {
                    return Some((a + j) as u32);
                }
            }
        }
        None
    }

    /// Marks slot `s` as holding no node, for reuse.
    fn free(&mut self, s: usize) {
        for v in &mut self.v {
            v[s] = f64::INFINITY;
        }
        self.first[s] = NO_NODE;
        self.dist[s] = f64::INFINITY;
        self.free_list.push(s as u32);
    }

    /// Frees the slots no node holds (`renumber` marks the held ones);
    /// renumbers the live slots to the front when most are free.
    fn sweep(&mut self) {
        self.since_sweep = 0;
        let m = self.len;
        self.renumber[..m].fill(0);
        for &o in &self.owner[..self.n] {
            self.renumber[o as usize] = 1;
        }
        // Without branches: about half the slots die between two sweeps.
        let mut k = self.free_list.len();
        self.free_list.resize(k + m, 0);
        for s in 0..m {
            let f = self.first[s];
            let dead = self.renumber[s] == 0 && f != NO_NODE;
            self.first[s] = if dead { NO_NODE } else { f };
            for v in &mut self.v {
                v[s] = if dead { f64::INFINITY } else { v[s] };
            }
            self.free_list[k] = s as u32;
            k += usize::from(dead);
        }
        self.free_list.truncate(k);
        if self.free_list.len() * 2 > self.len && self.len > 16 * LANES {
            self.compact();
        }
    }

    /// Renumbers the live slots `0..live` in order.
    fn compact(&mut self) {
        let m = self.len;
        let mut live = 0;
        for s in 0..m {
            if self.first[s] != NO_NODE {
                self.renumber[s] = live as u32;
                for v in &mut self.v {
                    v[live] = v[s];
                }
                self.first[live] = self.first[s];
                self.boxes[live] = self.boxes[s];
                live += 1;
            }
        }
        for v in &mut self.v {
            v[live..m].fill(f64::INFINITY);
        }
        self.first[live..m].fill(NO_NODE);
        self.dist[live..m].fill(f64::INFINITY);
        self.len = live;
        self.free_list.clear();
        for o in &mut self.owner[..self.n] {
            *o = self.renumber[*o as usize];
        }
    }

    /// Node `i`'s weights.
    #[inline]
    pub(super) fn weights(&self, i: usize) -> [f64; 4] {
        let s = self.owner[i] as usize;
        [self.v[0][s], self.v[1][s], self.v[2][s], self.v[3][s]]
    }
}

/// `dist[k]` = the squared distance of slot `k < n` to `x`, in the scalar
/// order (`((dx^2 + dy^2) + dz^2) + dw^2`, no fused operations); returns
/// the smallest.
///
/// # Safety
/// The CPU supports AVX2. Every array has at least `n` entries, `n` a
/// multiple of `STEP`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn measure_avx2(v: &[Vec<f64>; 4], dist: &mut [f64], n: usize, x: [f64; 4]) -> f64 {
    use std::arch::x86_64::*;
    debug_assert!(n.is_multiple_of(STEP) && v.iter().all(|c| c.len() >= n) && dist.len() >= n);
    let q = x.map(|c| _mm256_set1_pd(c));
    let p = v.each_ref().map(|c| c.as_ptr());
    let out = dist.as_mut_ptr();
    let (mut m0, mut m1) = (_mm256_set1_pd(f64::INFINITY), _mm256_set1_pd(f64::INFINITY));
    let mut o = 0;
    while o < n {
        let dist4 = |o: usize| {
            let d = |c: usize| _mm256_sub_pd(_mm256_loadu_pd(p[c].add(o)), q[c]);
            let (dx, dy, dz, dw) = (d(0), d(1), d(2), d(3));
            _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz)),
                _mm256_mul_pd(dw, dw),
            )
        };
        let (s0, s1) = (dist4(o), dist4(o + LANES));
        _mm256_storeu_pd(out.add(o), s0);
        _mm256_storeu_pd(out.add(o + LANES), s1);
        (m0, m1) = (_mm256_min_pd(m0, s0), _mm256_min_pd(m1, s1));
        o += STEP;
    }
    crate::simd::avx2::reduce_min(_mm256_min_pd(m0, m1))
}

/// The smallest of `dist[..n]`.
///
/// # Safety
/// The CPU supports AVX2. `dist` has at least `n` entries, `n` a multiple of
/// `STEP`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn min_avx2(dist: &[f64], n: usize) -> f64 {
    use std::arch::x86_64::*;
    debug_assert!(n.is_multiple_of(STEP) && dist.len() >= n);
    let (mut m0, mut m1) = (_mm256_set1_pd(f64::INFINITY), _mm256_set1_pd(f64::INFINITY));
    let mut o = 0;
    while o < n {
        m0 = _mm256_min_pd(m0, _mm256_loadu_pd(dist.as_ptr().add(o)));
        m1 = _mm256_min_pd(m1, _mm256_loadu_pd(dist.as_ptr().add(o + LANES)));
        o += STEP;
    }
    crate::simd::avx2::reduce_min(_mm256_min_pd(m0, m1))
}

/// Among the slots `k < n` with `dist[k] == m`, the one with the lowest
/// `first`, and whether there were several.
///
/// # Safety
/// The CPU supports AVX2. `dist` and `first` have at least `n` entries, `n` a
/// multiple of `STEP`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pick_avx2(dist: &[f64], first: &[f64], n: usize, m: f64) -> (usize, bool) {
    use std::arch::x86_64::*;
    debug_assert!(n.is_multiple_of(STEP) && dist.len() >= n && first.len() >= n);
    let mv = _mm256_set1_pd(m);
    let (mut best, mut bf, mut count) = (0, NO_NODE, 0);
    let mut o = 0;
    while o < n {
        let e0 = _mm256_cmp_pd::<_CMP_EQ_OQ>(_mm256_loadu_pd(dist.as_ptr().add(o)), mv);
        let e1 = _mm256_cmp_pd::<_CMP_EQ_OQ>(_mm256_loadu_pd(dist.as_ptr().add(o + LANES)), mv);
        let mut hits = (_mm256_movemask_pd(e0) | (_mm256_movemask_pd(e1) << LANES)) as u32;
        count += hits.count_ones();
        while hits != 0 {
            let k = o + hits.trailing_zeros() as usize;
            hits &= hits - 1;
            let f = *first.get_unchecked(k);
            if f < bf {
                (best, bf) = (k, f);
            }
        }
        o += STEP;
    }
    debug_assert!(bf != NO_NODE, "no slot holds a node");
    (best, count > 1)
}

/// Sets every entry of `run` (at least 4 long) to `s`: 8 or 4 at a time,
/// the last block overlapping the one before.
///
/// # Safety
/// The CPU supports AVX2. `run` has at least 4 entries.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn fill_avx2(run: &mut [u32], s: u32) {
    use std::arch::x86_64::*;
    let len = run.len();
    debug_assert!(len >= 4);
    let p = run.as_mut_ptr();
    if len >= 8 {
        let v = _mm256_set1_epi32(s as i32);
        let mut o = 0;
        while o + 8 < len {
            _mm256_storeu_si256(p.add(o).cast(), v);
            o += 8;
        }
        _mm256_storeu_si256(p.add(len - 8).cast(), v);
    } else {
        let v = _mm_set1_epi32(s as i32);
        _mm_storeu_si128(p.cast(), v);
        _mm_storeu_si128(p.add(len - 4).cast(), v);
    }
}

/// The lowest `j` in `a..e` with `owner[j] == s`, 8 entries at a time.
///
/// # Safety
/// The CPU supports AVX2. `a < e <= owner.len() - 7`, so every 8-entry load
/// from `a` in steps of 8 below `e` stays inside `owner`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn find_avx2(owner: &[u32], a: usize, e: usize, s: u32) -> Option<usize> {
    use std::arch::x86_64::*;
    debug_assert!(a < e && e + 7 <= owner.len());
    let v = _mm256_set1_epi32(s as i32);
    let mut o = a;
    while o < e {
        let hit = _mm256_cmpeq_epi32(_mm256_loadu_si256(owner.as_ptr().add(o).cast()), v);
        let mut bits = _mm256_movemask_ps(_mm256_castsi256_ps(hit)) as u32;
        if e - o < 8 {
            bits &= (1 << (e - o)) - 1;
        }
        if bits != 0 {
            return Some(o + bits.trailing_zeros() as usize);
        }
        o += 8;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::super::training::node_boxes;
    use super::*;

    /// The search stays short: once the random initial vectors are
    /// overwritten and compacted away, the slots searched are the live ones
    /// (about 33 on 30 x 30 at radius 4) plus at most `SWEEP_PERIOD` dead.
    #[test]
    fn the_search_stays_near_the_live_slots() {
        let l = Lattice::grid(30, 30);
        let mut s = 3u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let w: [Vec<f64>; 4] = [0, 1, 2, 3].map(|_| (0..l.len()).map(|_| next()).collect());
        let boxes = node_boxes(l, 4);
        for kernel in Kernel::available() {
            let mut c = Copies::new(l, [&w[0], &w[1], &w[2], &w[3]], kernel);
            assert_eq!(c.slots(), l.len(), "distinct initial vectors, one slot each");
            let mut most = 0;
            for k in 0..3000 {
                let x = [next(), next(), next(), next()];
                let win = c.present(x, &boxes);
                assert_eq!(c.weights(win), x, "the winner holds the pattern");
                if k >= 500 {
                    most = most.max(c.slots());
                }
            }
            let live = {
                let mut o: Vec<u32> = c.owner[..c.n].to_vec();
                o.sort_unstable();
                o.dedup();
                o.len()
            };
            assert!(most <= 100, "{}: up to {most} slots searched ({live} live at the end)", kernel.name());
            assert!(c.slots() <= live + SWEEP_PERIOD, "{}: {} slots, {live} live", kernel.name(), c.slots());
        }
    }
}
