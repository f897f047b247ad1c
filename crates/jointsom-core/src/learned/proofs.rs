//! The validity test: its shortcuts (angle thresholds), the proofs that
//! settle a query from a sample's list or from the previous query's
//! samples without a winner search, and the full test through the local
//! hull.

use super::build::{sign_free_dist2, RIVALS};
use super::knn::{FarPick, Nearest};
use super::{LearnedConstraint, K_MAX};
use crate::hull::{min_norm_corral, within, within_corral, CORRAL};
use crate::quat::{Quat, Vec3};
use crate::som::SignMode;

/// Tangent-hull limits above which the vector-part inside test (within
/// 1e-12 of the origin) is implied by the tangent test itself (see
/// `list_proves_valid`), with room for rounding.
const INSIDE_IMPLIED: f64 = 1e-10;

/// Hull distances below `INSIDE * h` count as inside (flat hulls of 2-D
/// data leave rounding-level residues).
pub(crate) const INSIDE: f64 = 1e-3;

/// List entries (the samples nearest the winner's own sample nearest a
/// query) that [`LearnedConstraint::list_proves_valid`] tries.
const LIST_PROOF: usize = 10;

/// An angle threshold `theta` as the tests `angle <= theta` need it
/// without log maps: the angle of `r` (sign-aligned, `w >= 0`) is
/// `2 atan2(|v|, w)`, so `angle <= theta` is `|v|^2 <= w^2 tan^2(theta/2)`
/// for `theta` in `[0, pi)`.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) enum Threshold {
    #[default]
    Never,
    Always,
    Tan2(f64),
}

impl Threshold {
    pub(crate) fn new(theta: f64) -> Self {
        if theta.is_nan() || theta < 0.0 {
            Threshold::Never
        } else if theta >= std::f64::consts::PI {
            Threshold::Always
        } else {
            let t = (theta / 2.0).tan();
            Threshold::Tan2(t * t)
        }
    }

    /// Whether the rotation angle from `q` to `s` is at most the threshold
    /// (to rounding, about 1e-16 relative; callers keep a margin).
    #[inline]
    pub(crate) fn admits(self, q: Quat, s: Quat) -> bool {
        match self {
            Threshold::Never => false,
            Threshold::Always => true,
            Threshold::Tan2(t2) => {
                let r = q.conjugate() * s;
                let v2 = r.x * r.x + r.y * r.y + r.z * r.z;
                v2 <= r.w * r.w * t2
            }
        }
    }
}

/// The thresholds of the validity test's shortcuts, from `lim = margin_h +
/// BOUNDARY_TOL` and `SAFE`: accept when a candidate is within `lim -
/// SAFE`; reject when the nearest is beyond `lim + SAFE + locality`, or
/// when the winner's chord bound exceeds that angle's chord `2 sin(theta
/// / 4)` (`None`: never).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Shortcuts {
    pub(crate) accept: Threshold,
    pub(crate) reject: Threshold,
    pub(crate) reject_chord: Option<f64>,
}

/// The rounding room of the shortcuts: they only fire where the full test
/// is at least this far from the margin, so they agree with it.
const SAFE: f64 = 1e-12;

/// What one query of a batch leaves for the next (see
/// [`LearnedConstraint::test`]): a sample near it when it was valid, and
/// the samples whose hull proved it valid, when a list proof did.
/// Any value gives the same answers; a good one saves the winner search.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hint {
    pub(crate) sample: u32,
    pub(crate) corral: [u32; CORRAL],
    pub(crate) corral_len: usize,
    /// The `k` nearest (`k <= 16`) of the last far query that `correct`
    /// searched (see [`LearnedConstraint::nearest_far`]), kept whatever the
    /// later queries are; `far_len` 0 when there is none.
    pub(crate) far: [u32; 16],
    pub(crate) far_len: usize,
    /// Which floor the 3-D far scans start from ([`FarPick`]).
    pub(crate) far_pick: FarPick,
}

impl Default for Hint {
    fn default() -> Self {
        Hint { sample: u32::MAX, corral: [0; CORRAL], corral_len: 0, far: [0; 16], far_len: 0, far_pick: FarPick::default() }
    }
}

/// What [`LearnedConstraint::test`] found. (The invalid variant carries a
/// `Nearest`, under 1 KiB, by value: one per query, no allocation.)
#[allow(clippy::large_enum_variant)]
pub(crate) enum Test {
    Valid,
    /// Invalid; the winner, and the k nearest and the hull offset when
    /// they were computed.
    Invalid {
        win: usize,
        near: Option<Nearest>,
        offset: Option<Option<Vec3>>,
    },
}

impl LearnedConstraint {
    /// [`Shortcuts`] for the current margin, `h` and locality.
    pub(crate) fn shortcuts(&self) -> Shortcuts {
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL;
        let far = lim + SAFE + self.locality;
        Shortcuts {
            accept: Threshold::new(lim - SAFE),
            reject: Threshold::new(far),
            reject_chord: (far < std::f64::consts::PI).then(|| 2.0 * (far / 4.0).sin()),
        }
    }

    /// Whether the winner of `y` is certainly within `reach` of node `o`
    /// (so that `o`'s samples are candidates of `y`), without searching:
    /// when `y` is within `winner_ball[o]` of `o`'s weight (either sign),
    /// every node `u` beyond reach has `|y -+ w_u| >= |w_u -+ w_o| - |y -+
    /// w_o| > |y -+ w_o|` (triangle inequality), so it cannot win, nor tie.
    pub(crate) fn winner_near(&self, y: Quat, o: usize) -> bool {
        sign_free_dist2(y, self.som.prototype(o)).sqrt() < self.winner_ball[o]
    }

    /// Whether the winner of `y` is certainly `o` or one of its lattice
    /// neighbours, without searching: within `winner_ball1[o]` of `o`'s
    /// weight; or else, at distance `d` from it, when every node beyond
    /// radius 1 that could be within `d` of `y` (its weight within `2 d`
    /// of `o`'s, by the triangle inequality) is among `o`'s
    /// [`Self::rivals`] and measured farther than `d` (with room for
    /// rounding: no ties).
    pub(crate) fn winner_within1(&self, y: Quat, o: usize) -> bool {
        let d = sign_free_dist2(y, self.som.prototype(o)).sqrt();
        if d < self.winner_ball1[o] {
            return true;
        }
        let Some(list) = self.rivals.get(o * RIVALS..(o + 1) * RIVALS) else {
            return false;
        };
        let reach = 2.0 * d * (1.0 + 1e-9) + 1e-12;
        if list[RIVALS - 1].1 <= reach {
            return false;
        }
        let far = d * (1.0 + 1e-9) + 1e-12;
        list.iter().take_while(|r| r.1 <= reach).all(|&(u, _)| sign_free_dist2(y, self.som.prototype(u as usize)).sqrt() > far)
    }

    /// The tangent-space offset from `q` to its local hull (zero inside).
    /// It is at least `nearest - locality` long (then pointing at the
    /// nearest sample): a query farther than the data's local scale from
    /// every sample is outside, whatever the hull of distant samples says.
    pub(crate) fn hull_offset(&self, q: Quat) -> Option<Vec3> {
        self.hull_offset_of(q, &self.nearest(q, None))
    }

    fn hull_offset_of(&self, q: Quat, near: &Nearest) -> Option<Vec3> {
        self.hull_offset_corral(q, near).map(|r| r.0)
    }

    /// [`Self::hull_offset_of`] and the samples that give it: the corral
    /// of the nearest hull point (sample indices, the first `m`), or the
    /// nearest sample alone when the floor decides.
    pub(crate) fn hull_offset_corral(&self, q: Quat, near: &Nearest) -> Option<(Vec3, [u32; CORRAL], usize)> {
        let mut idx = [0u32; K_MAX];
        let mut n = 0;
        for j in self.local(near) {
            idx[n] = j;
            n += 1;
        }
        let mut buf = [Vec3::default(); K_MAX];
        let mut norms = [0.0f64; K_MAX];
        self.tangents_norms(q, &idx[..n], &mut buf, &mut norms);
        let t = &buf[..n];
        let (p, corral, m) = min_norm_corral(t)?;
        // The shortest tangent (the first of equal norms).
        let (mut at, mut nn) = (0, norms[0]);
        for (i, &v) in norms[..n].iter().enumerate().skip(1) {
            if v.total_cmp(&nn) == std::cmp::Ordering::Less {
                (at, nn) = (i, v);
            }
        }
        let floor = nn - self.locality;
        let mut out = [0u32; CORRAL];
        Some(if floor > p.norm() {
            out[0] = idx[at];
            (t[at].scale(floor / nn), out, 1)
        } else {
            for (o, &c) in out.iter_mut().zip(&corral[..m]) {
                *o = idx[c];
            }
            (p, out, m)
        })
    }

    /// Whether `y`, with its `k` nearest `near`, is within `margin_h +
    /// BOUNDARY_TOL - SAFE` of its local hull as far as the samples
    /// `corral` alone show: when they are all local to `y`, their hull is
    /// part of the local hull, so its distance bounds the full one from
    /// above; the floor (see `hull_offset`) is bounded by the nearest
    /// sample's angle less the locality. A `true` is what the full test
    /// would answer, at a few log maps' cost.
    pub(crate) fn corral_proves_valid(&self, y: Quat, near: &Nearest, corral: &[u32]) -> bool {
        if corral.is_empty() || near.len == 0 {
            return false;
        }
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL - SAFE;
        if !corral.iter().all(|&j| self.local(near).any(|x| x == j)) {
            return false;
        }
        // The corral's tangents and, last, the nearest sample's.
        let mut idx = [0u32; CORRAL + 1];
        idx[..corral.len()].copy_from_slice(corral);
        idx[corral.len()] = near.index[0];
        let (mut t, mut norms) = ([Vec3::default(); CORRAL + 1], [0.0f64; CORRAL + 1]);
        self.tangents_norms(y, &idx[..=corral.len()], &mut t, &mut norms);
        let floor = norms[corral.len()] - self.locality;
        floor <= lim && within(&t[..corral.len()], lim)
    }

    /// A squared chord from `y` within which every sample is among `y`'s
    /// `k` nearest (of any candidate set holding it), by sample `p`'s list
    /// (see [`Self::corral_alone_proves_valid`]): a sample `c` at chord
    /// `d_c` from `y` has every sample at least as near `y` within `d_p +
    /// d_c` of `p`, and fewer than `k` besides `c` are there when the
    /// list's `k`-th chord is beyond it. 0 without lists.
    pub(crate) fn nearest_within(&self, y: Quat, p: u32) -> f64 {
        let len = self.lists.len;
        if len == 0 {
            return 0.0;
        }
        let kth = f64::from(self.lists.chord[p as usize * len + self.params.k.min(len) - 1]);
        let dp = sign_free_dist2(y, self.samples[p as usize]).sqrt();
        // d_c < (kth - 1e-9) / (1 + 1e-9) - d_p, with room for rounding.
        let r = (kth - 1e-9) / (1.0 + 1e-9) - dp;
        if r > 0.0 {
            r * r
        } else {
            0.0
        }
    }

    /// [`Self::corral_proves_valid`] without the neighbour search at `y`:
    /// what the search would have shown is bounded instead, through a
    /// sample `p` near `y` (chord `d_p`) and its list. Each sample `c` of
    /// `corral` (chord `d_c`) must be
    /// - a candidate of `y` (its node within reach of `y`'s winner,
    ///   [`Self::winner_near`]);
    /// - among `y`'s `k` nearest: a sample at least as near `y` as `c` is
    ///   within `d_p + d_c` of `p` (triangle inequality), so it is `p` or
    ///   in `p`'s list there, and fewer than `k` samples besides `c` are
    ///   when the list's `k`-th chord (chords rounded down; every sample
    ///   off the list at least its last chord away) is beyond `d_p + d_c`
    ///   (with room for rounding; [`Self::nearest_within`]);
    /// - local whoever is nearest: `|y.c| >= cos(locality / 2)`, the
    ///   least the locality test asks (see [`Self::local`]).
    ///
    /// The floor is at most the shortest corral tangent less the locality.
    /// A `true` is then what the full test would answer at `y`.
    ///
    /// `Some(true)`: valid. `Some(false)`: the corral's hull is too far,
    /// so [`Self::corral_proves_valid`] (the same hull) would fail too.
    /// `None`: nothing shown.
    pub(crate) fn corral_alone_proves_valid(&self, y: Quat, p: u32, corral: &[u32]) -> Option<bool> {
        let len = self.lists.len;
        if corral.is_empty() || len == 0 {
            return None;
        }
        let inside = self.nearest_within(y, p);
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL - SAFE;
        // Samples outside the bound `inside`, to be counted below.
        let mut counted = 0u8;
        for (i, &j) in corral.iter().enumerate() {
            let c = self.samples[j as usize];
            if !self.winner_near(y, self.owner[j as usize] as usize) || self.half_locality.is_some_and(|(cl, _)| y.dot(c).abs() < cl + 1e-9)
            {
                return None;
            }
            if sign_free_dist2(y, c) >= inside {
                counted |= 1 << i;
            }
        }
        let (mut t, mut norms) = ([Vec3::default(); CORRAL], [0.0f64; CORRAL]);
        self.tangents_norms(y, corral, &mut t, &mut norms);
        let nn = norms[..corral.len()].iter().copied().fold(f64::INFINITY, f64::min);
        // The hull test as `corral_proves_valid` makes it (the same
        // tangents and limit; that test fails too when the corral is not
        // local); its floor comes from the true nearest, at most `nn`
        // away, so a floor too high here decides nothing.
        if !within(&t[..corral.len()], lim) {
            return Some(false);
        }
        if nn - self.locality > lim {
            return None;
        }
        let among = |i: usize, &j: &u32| counted >> i & 1 == 0 || self.among_nearest_counted(y, p, j);
        corral.iter().enumerate().all(|(i, j)| among(i, j)).then_some(true)
    }

    /// Whether sample `j` is among `y`'s `k` nearest (of any candidate set
    /// holding it), shown by counting through sample `p`'s list: a sample
    /// at least as near `y` as `j` (chord `d_j`) is within `d_p + d_j` of
    /// `p` (triangle inequality), so it is `p` or in `p`'s list up to that
    /// chord when the list's last chord is beyond it (chords rounded down;
    /// every sample off the list at least its last chord away). Those are
    /// measured from `y`, near-ties counted too, and fewer than `k` of them
    /// besides `j` prove it. The bound of [`Self::nearest_within`] replaces
    /// the count by the list's `k`-th chord: cheaper, but at the boundary
    /// a hull's corral is often 2-8 h from `y`, beyond it.
    pub(crate) fn among_nearest_counted(&self, y: Quat, p: u32, j: u32) -> bool {
        let len = self.lists.len;
        let k = self.params.k;
        if len == 0 || k == 0 {
            return false;
        }
        let dj = sign_free_dist2(y, self.samples[j as usize]).sqrt();
        let dp = sign_free_dist2(y, self.samples[p as usize]).sqrt();
        let base = p as usize * len;
        let last = f64::from(self.lists.chord[base + len - 1]);
        if dp + dj >= (last - 1e-9) / (1.0 + 1e-9) {
            return false;
        }
        let reach = (dp + dj) * (1.0 + 1e-9) + 1e-9;
        // At least as near: |y.s| >= |y.j|, less room for rounding.
        let key = |s: u32| {
            let x = self.samples[s as usize];
            (((y.x * x.x + y.y * x.y) + y.z * x.z) + y.w * x.w).abs()
        };
        let kj = key(j) - 1e-12 * (1.0 + y.dot(y));
        let mut count = usize::from(p != j && key(p) >= kj);
        for e in base..base + len {
            if f64::from(self.lists.chord[e]) > reach {
                break;
            }
            let s = self.lists.index[e];
            if s != j && key(s) >= kj {
                count += 1;
                if count >= k {
                    return false;
                }
            }
        }
        count < k
    }

    /// Whether `q` is valid by the hull of sample `p` (near `q`; in
    /// `test`, the winner's own sample nearest it) and the first
    /// [`LIST_PROOF`] samples of `p`'s list, those of them that are
    /// provably among `q`'s `k` nearest candidates and local to it, with
    /// the bounds of [`Self::corral_alone_proves_valid`]: each one within
    /// [`Self::nearest_within`] of `q`, owned by a node in `win`'s reach
    /// box, and within the locality of `q` (local whoever is nearest).
    /// Their hull is then part of the local hull, so its distance bounds
    /// the full one from above, and the floor is below 0.
    /// A `true` is what the full test would answer, without `q`'s
    /// neighbour search (most valid queries are within the hull of the
    /// samples around their nearest own sample).
    pub(crate) fn list_proves_valid(&self, q: Quat, win: Option<usize>, p: u32, hint: &mut Hint) -> bool {
        let len = self.lists.len;
        if len == 0 || self.coord.is_empty() {
            return false;
        }
        let inside = self.nearest_within(q, p);
        if inside == 0.0 {
            return false;
        }
        // Candidates: in the winner's reach box; without a winner, owned
        // by a node that is provably in it (`winner_near`).
        let wc = win.map(|win| {
            let (r, c, y) = self.som.lattice().coords(win);
            (r | c << 10 | y << 20) as u32
        });
        let candidate = |j: u32| match wc {
            Some(wc) => self.in_box(j, wc),
            None => self.winner_near(q, self.owner[j as usize] as usize),
        };
        let local = |j: u32| self.half_locality.is_none_or(|(cl, _)| q.dot(self.samples[j as usize]).abs() >= cl + 1e-9);
        let base = p as usize * len;
        let mut idx = [0u32; LIST_PROOF + 1];
        let mut n = 0;
        // (The nearest of them is the next query's hint.)
        let mut nearest = (f64::INFINITY, p, 0);
        for &j in std::iter::once(&p).chain(&self.lists.index[base..base + LIST_PROOF.min(len)]) {
            let d = sign_free_dist2(q, self.samples[j as usize]);
            if d < inside && local(j) && candidate(j) {
                if d < nearest.0 {
                    nearest = (d, j, n);
                }
                idx[n] = j;
                n += 1;
            }
        }
        hint.sample = nearest.1;
        hint.corral_len = 0;
        // The test's accept shortcut: a candidate within `lim - SAFE`
        // bounds the hull distance below that.
        if n > 0 && self.cuts.accept.admits(q, self.samples[nearest.1 as usize]) {
            (hint.corral[0], hint.corral_len) = (nearest.1, 1);
            return true;
        }
        // At least a triangle (a hull of fewer points rarely reaches q).
        if n < 3 {
            return false;
        }
        // The nearest first: where the hull tests below start.
        idx.swap(0, nearest.2);
        // (The floor needs no test: each of them is within the locality of
        // q, so the nearest sample is too, the floor `nearest - locality`
        // is below 0 and the test's reject shortcut, at `lim + SAFE +
        // locality`, does not fire.)
        // Within the inflated hull of their tangents (the local hull holds
        // theirs, so its minimum norm is no larger). With a margin of
        // rounding size or none, first (or only) inside their hull: the
        // test's scale-free check on vector parts (each tangent is its
        // vector part times at most pi, so a vector-part hull within
        // 1e-12 of the origin puts the tangent hull within 4e-12: the
        // tangent test below, stopped at the first point within `lim`,
        // answers the same whenever `lim` is larger, and it is cheaper).
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL - SAFE;
        if lim <= INSIDE_IMPLIED {
            let mut v = [Vec3::default(); LIST_PROOF + 1];
            self.vector_parts(q, &idx[..n], &mut v[..n]);
            if within(&v[..n], 1e-12) {
                return true;
            }
            if lim <= 0.0 {
                return false;
            }
        }
        let (mut t, mut norms) = ([Vec3::default(); LIST_PROOF + 1], [0.0f64; LIST_PROOF + 1]);
        self.tangents_norms(q, &idx[..n], &mut t[..n], &mut norms[..n]);
        let Some((c, m)) = within_corral(&t[..n], lim) else {
            return false;
        };
        // (Kept for the next query of a batch: see `test`.)
        for (h, &i) in hint.corral.iter_mut().zip(&c[..m]) {
            *h = idx[i];
        }
        hint.corral_len = m;
        true
    }

    pub(crate) fn margin_h(&self) -> f64 {
        self.params.margin * self.h
    }

    /// [`Self::is_valid`], keeping for an invalid `q` what the test
    /// computed on the way (its k nearest, its hull offset) for
    /// [`Self::correct`] to reuse. With a `hint` (a sample near the
    /// previous query of a batch, left when that one was valid), first the
    /// list proof from it, which needs no winner search (its candidates
    /// are proved by [`Self::winner_near`]); then the search. The hint
    /// becomes a sample near `q` if `q` is valid, none otherwise (so that
    /// a run of invalid queries does not try it). The answer is the same
    /// whatever the hint.
    pub(crate) fn test(&self, q: Quat, hint: &mut Hint) -> Test {
        // First the previous query's proving samples alone (a neighbour
        // in a Morton-ordered batch usually lies in the same triangle of
        // samples), with the bounds of `corral_alone_proves_valid`
        // through the hint's sample; the hint stays as it is.
        if hint.corral_len > 0
            && (hint.sample as usize) < self.samples.len()
            && self.corral_alone_proves_valid(q, hint.sample, &hint.corral[..hint.corral_len]) == Some(true)
        {
            return Test::Valid;
        }
        if (hint.sample as usize) < self.samples.len() && self.list_proves_valid(q, None, hint.sample, hint) {
            return Test::Valid;
        }
        let mut next = Hint::default();
        let t = self.test_searched(q, &mut next);
        // What the test leaves (the far fields are `correct`'s and stay).
        (hint.sample, hint.corral_len) = if matches!(t, Test::Valid) { (next.sample, next.corral_len) } else { (u32::MAX, 0) };
        hint.corral = next.corral;
        t
    }

    /// [`Self::test`] from the winner search on, leaving in `next` a
    /// sample near `q` (its winner's own nearest, or its nearest).
    fn test_searched(&self, q: Quat, next: &mut Hint) -> Test {
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL;
        // Shortcuts that the full test would confirm: the hull distance is
        // at most the nearest sample's angle `d1` (a vertex of the hull)
        // and at least `d1 - locality` (the floor). `SAFE` keeps rounding
        // (near-ties of the nearest, the min-norm solver) out of both; the
        // band between them takes the full test. The angles are compared
        // without log maps (`Threshold`).
        let cuts = self.cuts;
        // Before any scan of the samples: every candidate is at least the
        // winner's bound away, so `d1` is too; and any one candidate's
        // angle bounds `d1` from above (the winner's own samples are
        // candidates, and usually hold the nearest).
        let win = self.som.winner(q, SignMode::Nearest);
        if cuts.reject_chord.is_some_and(|c| self.chord_floor(q, &win) > c) {
            return Test::Invalid { win: win.index as usize, near: None, offset: None };
        }
        let own = self.nearest_own(q, win.index as usize);
        if let Some(j) = own {
            next.sample = j;
            if cuts.accept.admits(q, self.samples[j as usize]) || self.list_proves_valid(q, Some(win.index as usize), j, next) {
                return Test::Valid;
            }
        }
        let mut near = Nearest::new();
        if !own.is_some_and(|j| self.nearest_by_list(q, Some(win.index as usize), j, &mut near)) {
            self.nearest_into(q, win.index as usize, None, &mut near);
        }
        if near.len == 0 {
            return Test::Invalid { win: win.index as usize, near: Some(near), offset: None };
        }
        next.sample = near.index[0];
        let nearest = self.samples[near.index[0] as usize];
        if cuts.accept.admits(q, nearest) {
            return Test::Valid;
        }
        if !cuts.reject.admits(q, nearest) {
            return Test::Invalid { win: win.index as usize, near: Some(near), offset: None };
        }
        // Inside the hull (distance 0) needs no log maps: whether the
        // origin lies in the convex hull does not change when each point
        // is scaled by a positive factor, and the tangent of a sample is
        // its vector part of `q* s` (sign-aligned) times `angle / sin`,
        // at least 2. A min-norm point below 1e-12 therefore puts the
        // tangent hull within ~1e-12 of the origin, far inside `lim`.
        let mut idx = [0u32; K_MAX];
        let mut n = 0;
        for j in self.local(&near) {
            idx[n] = j;
            n += 1;
        }
        let mut v = [Vec3::default(); K_MAX];
        self.vector_parts(q, &idx[..n], &mut v);
        if within(&v[..n], 1e-12) {
            return Test::Valid;
        }
        let offset = self.hull_offset_of(q, &near);
        if offset.map_or(f64::INFINITY, |x| x.norm()) <= lim {
            Test::Valid
        } else {
            Test::Invalid { win: win.index as usize, near: Some(near), offset: Some(offset) }
        }
    }
}
