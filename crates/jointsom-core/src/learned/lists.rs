//! Each sample's list of its nearest samples ([`SampleLists`]), and the
//! neighbour search that reads a query's `k` nearest from the list of a
//! sample near it.

pub(crate) use super::knn::avx512::RegTop;
#[cfg(target_arch = "x86_64")]
use super::knn::avx512::{Regs32, Top16};
use super::knn::{mask_radius, offer, Nearest};
use super::{LearnedConstraint, K_MAX};
use crate::quat::Quat;
#[cfg(target_arch = "x86_64")]
use crate::simd::avx2::{load_quat, transpose4};
use crate::simd::Level;

/// The `len` nearest other samples of every sample, by the sign-free chord
/// `min(|s - x|, |s + x|)`: sample `i`'s are `index[i * len..(i + 1) *
/// len]`, ascending by chord (ties by index), with the chords rounded down
/// (f32). Every sample not in the list is at least the last chord away.
#[derive(Clone, Debug, Default)]
pub(crate) struct SampleLists {
    pub(crate) len: usize,
    pub(crate) index: Vec<u32>,
    pub(crate) chord: Vec<f32>,
    /// Per sample and block of 8 entries (`len.div_ceil(8)` each), the
    /// largest lattice (Chebyshev) distance from its node to the nodes of
    /// its list's samples up to the end of that block: when its node is
    /// within `reach - span` of a winner, that much of the list is of the
    /// winner's candidates.
    pub(crate) span: Vec<usize>,
}

/// Most samples for which [`SampleLists`] are built (node by node, pruned
/// by the node balls, so that the build grows about linearly with the
/// samples; `docs/design/learned-constraint.md`, "Large training sets").
/// The lists take 8 bytes per entry, [`list_len`] entries per sample
/// (100 MB at most); larger sets search every query's reach box.
pub(crate) const LIST_SAMPLES: usize = 200_000;

/// Entries per sample in [`SampleLists`] for `k <= 16` (the fastest
/// corrections of the lengths measured; `docs/design/performance.md`).
/// Larger `k` take `4 k` ([`list_len`]).
pub(crate) const LIST_LEN: usize = 64;

/// Entries per sample of the lists for `k` neighbours and `n` samples:
/// `max(64, 4 k)`, so that the list of a sample near a query usually
/// holds the query's `k` nearest (on 3-D data the `k`-th neighbour is
/// `(k / len)^(1/3)` of the list's radius away, so 64 entries rarely
/// proved `k = 32`, and 128 saved most of its box scans; more were no
/// faster). No more than `LIST_SAMPLES * LIST_LEN` entries in all
/// (100 MB), never fewer than 64 each, and at most `n - 1`.
pub(crate) fn list_len(k: usize, n: usize) -> usize {
    let want = LIST_LEN.max(4 * k);
    let cap = (LIST_SAMPLES * LIST_LEN / n.max(1)).max(LIST_LEN);
    want.min(cap).min(n.saturating_sub(1))
}

/// [`LearnedConstraint::nearest_by_list`] is tried only for queries within
/// this fraction of the list's last chord from the list's sample.
const LIST_REACH: f64 = 0.3;

impl LearnedConstraint {
    /// [`SampleLists`] in parallel ([`Self::list_of`]); none (`len` 0)
    /// above [`LIST_SAMPLES`] samples or for non-unit samples.
    pub(crate) fn sample_lists(&self) -> SampleLists {
        use rayon::prelude::*;
        let n = self.samples.len();
        let len = list_len(self.params.k, n);
        if n > LIST_SAMPLES || len == 0 || !self.nodes.prune {
            return SampleLists::default();
        }
        let rows: Vec<(Vec<u32>, Vec<f32>)> = crate::parallel::install(|| {
            (0..n)
                .into_par_iter()
                .map(|i| {
                    #[cfg(target_arch = "x86_64")]
                    if self.simd == Level::Avx512 {
                        // SAFETY: AVX-512F was detected (`simd`).
                        return unsafe { self.list_of_avx512(i, len) };
                    }
                    #[cfg(target_arch = "x86_64")]
                    if self.simd == Level::Avx2 {
                        // SAFETY: AVX2 and FMA were detected (`simd`).
                        return unsafe { self.list_of_avx2(i, len) };
                    }
                    self.list_of_plain(i, len)
                })
                .collect()
        });
        let mut out = SampleLists { len, index: Vec::with_capacity(n * len), chord: Vec::with_capacity(n * len), span: Vec::new() };
        let l = self.som.lattice();
        for (p, (i, c)) in rows.into_iter().enumerate() {
            let o = self.owner[p] as usize;
            let mut m = 0;
            for block in i.chunks(8) {
                m = block.iter().map(|&j| l.chebyshev(o, self.owner[j as usize] as usize)).fold(m, usize::max);
                out.span.push(m);
            }
            out.index.extend(i);
            out.chord.extend(c);
        }
        out
    }

    /// Sample `i`'s list: its `len` smallest keys `-|s_i.x|` over the
    /// other samples (ties by index), ascending, as indices and chords
    /// rounded down. A running threshold keeps the candidates at or below
    /// it, cut back to `len` whenever `4 len` have gathered; `block(o, end,
    /// thr)` gives the keys of samples `o..min(o + 8, end)` (by node) and
    /// the lanes at or below `thr`. Only the nodes that can hold a list
    /// entry are read (see below).
    #[inline(always)]
    fn list_of(&self, i: usize, len: usize, block: impl Fn(usize, usize, f64) -> ([f64; 8], u8)) -> (Vec<u32>, Vec<f32>) {
        let b = &self.by_node;
        let by = |a: &(f64, u32), b: &(f64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        let mut keys: Vec<(f64, u32)> = Vec::with_capacity(4 * len + 1);
        let mut thr = f64::INFINITY;
        // (A function inlined, not a closure, so that an AVX-512 `block`
        // stays in its caller's code.)
        #[inline(always)]
        fn scan(
            block: &impl Fn(usize, usize, f64) -> ([f64; 8], u8),
            index: &[u32],
            (i, len): (usize, usize),
            keys: &mut Vec<(f64, u32)>,
            thr: &mut f64,
            (start, end): (usize, usize),
        ) {
            let by = |a: &(f64, u32), b: &(f64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
            for o in (start..end).step_by(8) {
                let (kb, mut hit) = block(o, end, *thr);
                while hit != 0 {
                    let l = hit.trailing_zeros() as usize;
                    hit &= hit - 1;
                    let j = index[o + l];
                    if kb[l] <= *thr && j as usize != i {
                        keys.push((kb[l], j));
                        if keys.len() >= 4 * len {
                            keys.select_nth_unstable_by(len - 1, by);
                            keys.truncate(len);
                            *thr = keys[len - 1].0;
                        }
                    }
                }
            }
        }
        // The nodes nearest sample i's on the lattice, in growing boxes
        // until they hold more than `len` samples; then, with the `len`-th
        // key found so far as the bound, every other node whose ball comes
        // within it (`ball_mask`: a node left out holds only samples whose
        // key is above the bound, see `scan_mask`). The same list as a scan
        // of every sample.
        let l = self.som.lattice();
        let (r0, c0, y0) = l.coords(self.owner[i] as usize);
        let span = l.rows.max(l.cols).max(l.layers);
        let mut radius = 0;
        let boxed = |radius: usize| {
            let lo = |v: usize| v.saturating_sub(radius);
            let (ra, rb, ca, cb, ya, yb) =
                (lo(r0), (r0 + radius).min(l.rows - 1), lo(c0), (c0 + radius).min(l.cols - 1), lo(y0), (y0 + radius).min(l.layers - 1));
            (ya..=yb).flat_map(move |y| (ra..=rb).map(move |r| ((y * l.rows + r) * l.cols + ca, (y * l.rows + r) * l.cols + cb + 1)))
        };
        while radius + 1 < span && boxed(radius).map(|(a, e)| b.start[e] - b.start[a]).sum::<usize>() <= len {
            radius += 1;
        }
        for (a, e) in boxed(radius) {
            scan(&block, &b.index, (i, len), &mut keys, &mut thr, (b.start[a], b.start[e]));
        }
        if radius + 1 < span {
            if len < keys.len() {
                keys.select_nth_unstable_by(len - 1, by);
                keys.truncate(len);
                thr = keys[len - 1].0;
            }
            let p = self.samples[i];
            let qq = p.norm_squared();
            let t = mask_radius(qq, thr);
            let nodes = l.len();
            let within = |u: usize| {
                let (r, c, y) = l.coords(u);
                r.abs_diff(r0) <= radius && c.abs_diff(c0) <= radius && y.abs_diff(y0) <= radius
            };
            for first in (0..nodes).step_by(64) {
                let mut m = if t.is_finite() {
                    self.ball_mask(p, qq, first, (nodes - first).min(64), t)
                } else {
                    u64::MAX >> (64 - (nodes - first).min(64))
                };
                while m != 0 {
                    let u = first + m.trailing_zeros() as usize;
                    m &= m - 1;
                    if !within(u) {
                        scan(&block, &b.index, (i, len), &mut keys, &mut thr, (b.start[u], b.start[u + 1]));
                    }
                }
            }
        }
        if len < keys.len() {
            keys.select_nth_unstable_by(len - 1, by);
            keys.truncate(len);
        }
        keys.sort_unstable_by(by);
        let chords = keys
            .iter()
            .map(|&(key, _)| {
                // chord^2 = 2 - 2 |p.x| for unit p, x; rounded down with
                // room for the rounding of the key.
                let c = (2.0 + 2.0 * key - 1e-14).max(0.0).sqrt();
                let f = c as f32;
                if f64::from(f) > c {
                    f.next_down().max(0.0)
                } else {
                    f
                }
            })
            .collect();
        (keys.into_iter().map(|k| k.1).collect(), chords)
    }

    /// [`Self::list_of`] with the keys computed one at a time.
    pub(crate) fn list_of_plain(&self, i: usize, len: usize) -> (Vec<u32>, Vec<f32>) {
        let b = &self.by_node;
        let p = self.samples[i];
        self.list_of(i, len, |o, end, thr| {
            let mut kb = [f64::INFINITY; 8];
            let mut hit = 0u8;
            for (l, key) in kb.iter_mut().enumerate().take(end - o) {
                let t = o + l;
                *key = -(p.x * b.x[t] + p.y * b.y[t] + p.z * b.z[t] + p.w * b.w[t]).abs();
                hit |= u8::from(*key <= thr) << l;
            }
            (kb, hit)
        })
    }

    /// [`Self::list_of`] with AVX-512 keys (the same keys: no fused
    /// operations).
    ///
    /// # Safety
    /// The CPU supports AVX-512F. `i <` the sample count (checked).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn list_of_avx512(&self, i: usize, len: usize) -> (Vec<u32>, Vec<f32>) {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        let p = self.samples[i];
        let (px, py, pz, pw) = (_mm512_set1_pd(p.x), _mm512_set1_pd(p.y), _mm512_set1_pd(p.z), _mm512_set1_pd(p.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        self.list_of(
            i,
            len,
            #[inline(always)]
            |o, end, thr| {
                let lanes: u8 = if end - o >= 8 { 0xFF } else { (1u8 << (end - o)) - 1 };
                // SAFETY: AVX-512F (this function's); masked-off lanes are not
                // read.
                unsafe {
                    let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(o));
                    let d = _mm512_add_pd(
                        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(px, ld(&b.x)), _mm512_mul_pd(py, ld(&b.y))), _mm512_mul_pd(pz, ld(&b.z))),
                        _mm512_mul_pd(pw, ld(&b.w)),
                    );
                    let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
                    let hit = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, _mm512_set1_pd(thr));
                    let mut kb = [0.0f64; 8];
                    if hit != 0 {
                        _mm512_storeu_pd(kb.as_mut_ptr(), key);
                    }
                    (kb, hit)
                }
            },
        )
    }

    /// [`Self::list_of`] with AVX2 keys (blocks of 8 as two halves; the
    /// same keys: no fused operations).
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. `i <` the sample count (checked).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn list_of_avx2(&self, i: usize, len: usize) -> (Vec<u32>, Vec<f32>) {
        use std::arch::x86_64::*;
        let p = self.samples[i];
        let pv = [_mm256_set1_pd(p.x), _mm256_set1_pd(p.y), _mm256_set1_pd(p.z), _mm256_set1_pd(p.w)];
        let sign = _mm256_set1_pd(-0.0);
        self.list_of(
            i,
            len,
            #[inline(always)]
            |o, end, thr| {
                // SAFETY: AVX2 (this function's); lanes past `end` are read
                // from the columns' padding or the next node and masked off
                // (`live`).
                unsafe {
                    let t = _mm256_set1_pd(thr);
                    let mut kb = [0.0f64; 8];
                    let mut hit = 0u8;
                    for h in 0..2 {
                        let a = o + 4 * h;
                        if a >= end {
                            break;
                        }
                        let key = _mm256_or_pd(self.abs_dots_avx2(pv, a, end), sign);
                        let live = (end - a).min(4);
                        hit |= ((_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(key, t)) as u8) & ((1u8 << live) - 1)) << (4 * h);
                        _mm256_storeu_pd(kb.as_mut_ptr().add(4 * h), key);
                    }
                    (kb, hit)
                }
            },
        )
    }

    /// Whether sample `j` is a candidate of a query whose winner has packed
    /// coordinates `w` (see `coord`).
    #[inline(always)]
    pub(crate) fn in_box(&self, j: u32, w: u32) -> bool {
        let c = self.coord[j as usize];
        let r = self.params.reach as u32;
        let d = |s: u32| ((c >> s) & 1023).abs_diff((w >> s) & 1023) <= r;
        d(0) && d(10) && d(20)
    }

    /// [`Self::nearest_from`]`(q, win, None)` found from sample `p` (any
    /// sample, best one near `q`) through its list: with `d = chord(q, p)`
    /// and `T` the chord of the running `k`-th key, a sample `x` with
    /// `chord(p, x) > d + T` is farther than `T` from `q` (triangle
    /// inequality for the sign-free chord), so the list, ascending by that
    /// chord, is read only until its chords pass `d + T`; the samples it
    /// offers are those of the candidates (the winner's reach box), so the
    /// set and order are those of the box scan. `false` when the list ends
    /// before that proof (then the caller scans the box). `win: None`
    /// stands for a winner not searched but known to have every sample of
    /// `p`'s list among its candidates (see `correct`).
    pub(crate) fn nearest_by_list(&self, q: Quat, win: Option<usize>, p: u32, out: &mut Nearest) -> bool {
        let len = self.lists.len;
        if len == 0 || self.coord.is_empty() {
            return false;
        }
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        let wc = win.map(|win| {
            let (r, c, y) = self.som.lattice().coords(win);
            (r | c << 10 | y << 20) as u32
        });
        let in_box = |j: u32| wc.is_none_or(|wc| self.in_box(j, wc));
        // Squared chords from keys: `|q -+ x|^2 = |q|^2 + 1 - 2 |q.x|`
        // for unit x, computed to about 1e-15 (unit scale); `d` is rounded
        // up by more than that, the lists' chords down (the same `room` in
        // `list_scan_reg_avx512`).
        let room = 1e-14 * qq.max(1.0);
        let d = (qq + 1.0 - 2.0 * q.dot(self.samples[p as usize]).abs() + room).max(0.0).sqrt();
        // x cannot enter when `chord(p, x) - d`, a lower bound on its chord
        // from q, squared, passes the k-th key's squared chord by more
        // than the rounding of either key.
        let beyond = |r: f32, out: &Nearest| {
            let lo = f64::from(r) - d;
            out.len == k && lo > 0.0 && lo * lo > (qq + 1.0 + 2.0 * out.keys[k - 1]).max(0.0) + 1e3 * room
        };
        // The list rarely proves the set when q is not close to p (an
        // attempt that fails costs a scan of the whole list).
        if d > LIST_REACH * f64::from(self.lists.chord[p as usize * len + len - 1]) {
            return false;
        }
        *out = Nearest::new();
        if in_box(p) {
            offer(out, k, -q.dot(self.samples[p as usize]).abs(), p, None);
        }
        // How far (lattice) from p's node the list may reach and still be
        // of the candidates: `None` when p's node is outside the box.
        let reach = self.params.reach;
        let allowed = match win {
            None => reach.checked_sub(1),
            Some(win) => reach.checked_sub(self.som.lattice().chebyshev(win, self.owner[p as usize] as usize)),
        };
        let nb = len.div_ceil(8);
        let spans = &self.lists.span[p as usize * nb..(p as usize + 1) * nb];
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 && k <= 32 {
            if let Some(a) = allowed.filter(|&a| spans[0] <= a) {
                // SAFETY: AVX-512F was detected (`simd`).
                return unsafe {
                    if k <= 16 {
                        self.list_scan_reg_avx512::<Top16>(q, qq, d, p, a, out)
                    } else {
                        self.list_scan_reg_avx512::<Regs32>(q, qq, d, p, a, out)
                    }
                };
            }
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 {
            if let Some(a) = allowed.filter(|&a| spans[0] <= a) {
                // SAFETY: AVX2 and FMA were detected (`simd`).
                return unsafe { self.list_scan_avx2(q, qq, d, p, a, out) };
            }
        }
        let base = p as usize * len;
        let (idx, rad) = (&self.lists.index[base..base + len], &self.lists.chord[base..base + len]);
        for (t, (&j, &r)) in idx.iter().zip(rad).enumerate() {
            if beyond(r, out) {
                return true;
            }
            if win.is_none() && allowed.is_none_or(|a| spans[t / 8] > a) {
                // Not provably a candidate without the winner.
                return false;
            }
            if in_box(j) {
                offer(out, k, -q.dot(self.samples[j as usize]).abs(), j, None);
            }
        }
        // Every sample past the list is at least its last chord away; a
        // list of all the other samples is complete whatever the bound.
        len + 1 == self.samples.len() || beyond(rad[len - 1], out)
    }

    /// The list part of [`Self::nearest_by_list`] with AVX-512, when every
    /// sample of `p`'s list is a candidate: blocks of 8 (gathered from the
    /// samples, the keys computed as in the box scan) merged into the
    /// running nearest held in registers ([`RegTop`]), as in
    /// `scan_run_reg_avx512`;
    /// the bound is tested at the start of each block (a block read past it
    /// only offers samples that cannot enter).
    ///
    /// # Safety
    /// The CPU supports AVX-512F. Every index it reads comes from `self`'s
    /// own tables or is checked.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn list_scan_reg_avx512<T: RegTop>(&self, q: Quat, qq: f64, d: f64, p: u32, allowed: usize, out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let room = 1e-14 * qq.max(1.0);
        let k = self.params.k.min(K_MAX);
        debug_assert!((1..=T::LEN).contains(&k));
        let len = self.lists.len;
        let base = p as usize * len;
        let idx = &self.lists.index[base..base + len];
        let rad = &self.lists.chord[base..base + len];
        let nb = len.div_ceil(8);
        let spans = &self.lists.span[p as usize * nb..(p as usize + 1) * nb];
        let sp = self.samples.as_ptr().cast::<f64>();
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut top = T::load(out);
        let inf = _mm512_set1_pd(f64::INFINITY);
        let none = _mm512_set1_epi64(i64::from(u32::MAX));
        let four = _mm256_set1_epi32(4);
        let beyond = |r: f32, worst: f64| {
            let lo = f64::from(r) - d;
            worst.is_finite() && lo > 0.0 && lo * lo > (qq + 1.0 + 2.0 * worst).max(0.0) + 1e3 * room
        };
        let (mut done, mut partial) = (false, false);
        let mut t = 0;
        while t < len {
            let worst = top.kth(k);
            if beyond(rad[t], _mm_cvtsd_f64(_mm512_castpd512_pd128(worst))) {
                done = true;
                break;
            }
            if spans[t / 8] > allowed {
                // This block may hold samples that are not candidates.
                partial = true;
                break;
            }
            let lanes: u8 = if len - t >= 8 { 0xFF } else { (1u8 << (len - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= len.
            let ij = _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(u16::from(lanes), idx.as_ptr().add(t).cast()));
            let at = _mm256_mullo_epi32(ij, four);
            let zero = _mm512_setzero_pd();
            // SAFETY: indices are below the sample count (rows of 4 f64).
            let g = |c: usize| _mm512_mask_i32gather_pd::<8>(zero, lanes, at, sp.add(c));
            let dd = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, g(0)), _mm512_mul_pd(qy, g(1))), _mm512_mul_pd(qz, g(2))),
                _mm512_mul_pd(qw, g(3)),
            );
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(dd), sign));
            let m = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, worst);
            if m != 0 {
                let iv = _mm512_cvtepu32_epi64(ij);
                let (kv, iv) = (_mm512_mask_blend_pd(m, inf, key), _mm512_mask_blend_epi64(m, none, iv));
                top = top.merge(kv, iv);
            }
            t += 8;
        }
        top.store(out, k);
        done || !partial && (len + 1 == self.samples.len() || (out.len == k && beyond(rad[len - 1], out.keys[k - 1])))
    }

    /// [`Self::list_scan_reg_avx512`] on AVX2: blocks of 4 (gathered, the
    /// box scan's key arithmetic), the lanes at or below the running `k`-th
    /// key offered one by one ([`offer`]); the bound is tested at the start
    /// of each block, and a block of 8 whose span leaves the candidates
    /// ends the scan undecided, as there.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA. Every index it reads comes from
    /// `self`'s own tables or is checked.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn list_scan_avx2(&self, q: Quat, qq: f64, d: f64, p: u32, allowed: usize, out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let room = 1e-14 * qq.max(1.0);
        let k = self.params.k.min(K_MAX);
        let len = self.lists.len;
        let base = p as usize * len;
        let idx = &self.lists.index[base..base + len];
        let rad = &self.lists.chord[base..base + len];
        let nb = len.div_ceil(8);
        let spans = &self.lists.span[p as usize * nb..(p as usize + 1) * nb];
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w));
        let sign = _mm256_set1_pd(-0.0);
        let beyond = |r: f32, worst: f64| {
            let lo = f64::from(r) - d;
            worst.is_finite() && lo > 0.0 && lo * lo > (qq + 1.0 + 2.0 * worst).max(0.0) + 1e3 * room
        };
        let (mut done, mut partial) = (false, false);
        let mut t = 0;
        while t < len {
            let worst = out.worst(k);
            if beyond(rad[t], worst) {
                done = true;
                break;
            }
            if spans[t / 8] > allowed {
                // This block of 8 may hold samples that are not candidates.
                partial = true;
                break;
            }
            let live = (len - t).min(4);
            // Lanes past the list read sample idx[t] and are not offered.
            let row = |l: usize| load_quat(&self.samples[idx[if l < live { t + l } else { t }] as usize]);
            let (bx, by, bz, bw) = transpose4(row(0), row(1), row(2), row(3));
            let dd = _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(qx, bx), _mm256_mul_pd(qy, by)), _mm256_mul_pd(qz, bz)),
                _mm256_mul_pd(qw, bw),
            );
            let key = _mm256_or_pd(dd, sign);
            let mut m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(key, _mm256_set1_pd(worst))) as u32 & ((1u32 << live) - 1);
            if m != 0 {
                let mut ks = [0.0f64; 4];
                _mm256_storeu_pd(ks.as_mut_ptr(), key);
                while m != 0 {
                    let lane = m.trailing_zeros() as usize;
                    offer(out, k, ks[lane], idx[t + lane], None);
                    m &= m - 1;
                }
            }
            t += 4;
        }
        done || !partial && (len + 1 == self.samples.len() || (out.len == k && beyond(rad[len - 1], out.keys[k - 1])))
    }
}
