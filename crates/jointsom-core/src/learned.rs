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

use crate::error::{invalid, Error, Result};
use crate::hull::{min_norm_corral, min_norm_point, within, within_corral, CORRAL};
use crate::quat::{Quat, Vec3};
use crate::simd::Level;
use crate::som::{SignMode, Som};

/// Rotation vector (axis * angle, radians) of `p* x`, with `x`'s sign taken
/// nearest `p`: the log map at `p`. The half-angle is [`atan2_pos`]
/// (within a few ulps of libm's `atan2`).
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
    v.scale(log_factor(s, r.w))
}

/// `2 atan2(s, w) / s`, the log map's scale of a vector part of norm `s`.
#[inline(always)]
fn log_factor(s: f64, w: f64) -> f64 {
    2.0 * atan2_pos(s, w) / s
}

/// `atan2(y, x)` for `y, x >= 0`, not both 0: Cephes' `atan` (arguments
/// reduced to `|t| <= 0.66` by `tan(pi/4)` and `tan(pi/2)` offsets, then
/// `t + t z P(z) / Q(z)` with `z = t^2`; relative error about 2e-16),
/// written with selects instead of branches so that loops of it vectorize.
/// (libm's `atan2` was a fifth of a learned correction's time.)
#[inline(always)]
#[allow(clippy::excessive_precision)] // Cephes' published digits
pub fn atan2_pos(y: f64, x: f64) -> f64 {
    const T3P8: f64 = 2.414_213_562_373_095_048_80; // tan(3 pi / 8)
    const MOREBITS: f64 = 6.123_233_995_736_766e-17; // pi/2 - fl(pi/2)
    const P: [f64; 5] = [
        -8.750_608_600_031_904_122_785e-1,
        -1.615_753_718_733_365_076_637e1,
        -7.500_855_792_314_704_667_340e1,
        -1.228_866_684_490_136_173_410e2,
        -6.485_021_904_942_025_371_773e1,
    ];
    const Q: [f64; 5] = [
        2.485_846_490_142_306_297_962e1,
        1.650_270_098_316_988_542_046e2,
        4.328_810_604_912_902_668_951e2,
        4.853_903_996_359_136_964_868e2,
        1.945_506_571_482_613_964_425e2,
    ];
    let big = y > T3P8 * x;
    let mid = y > 0.66 * x;
    let (num, den) = if big {
        (-x, y)
    } else if mid {
        (y - x, y + x)
    } else {
        (y, x)
    };
    let (base, more) = if big {
        (std::f64::consts::FRAC_PI_2, MOREBITS)
    } else if mid {
        (std::f64::consts::FRAC_PI_4, 0.5 * MOREBITS)
    } else {
        (0.0, 0.0)
    };
    let t = num / den;
    let z = t * t;
    let p = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4];
    let q = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4];
    let r = t * (z * p / q) + t;
    base + (r + more)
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

/// `out[i] = log_factor(s[i], w[i])` (anything where `s[i] == 0`): a loop
/// that vectorizes where it is inlined into AVX-512 code (the same bits
/// either way: no fused operations).
#[inline(always)]
fn log_factors_plain(s: &[f64], w: &[f64], out: &mut [f64]) {
    for ((o, &s), &w) in out.iter_mut().zip(s).zip(w) {
        *o = log_factor(s, w);
    }
}

/// Tangent-hull limits above which the vector-part inside test (within
/// 1e-12 of the origin) is implied by the tangent test itself (see
/// `list_proves_valid`), with room for rounding.
const INSIDE_IMPLIED: f64 = 1e-10;

/// Hull distances below `INSIDE * h` count as inside (flat hulls of 2-D
/// data leave rounding-level residues).
const INSIDE: f64 = 1e-3;

/// How far past the inflated hull a correction step goes, at most, in
/// units of `h`: `min(d - m, OVERSHOOT * h)` for a query `d - m` outside.
/// A step that stops exactly on the hull leaves a residue of about 1e-3
/// of its length (the hull of the new point's neighbours is not the old
/// one), so exact landings converged only linearly: five hull evaluations
/// for most invalid queries, the last ones chasing residues of 1e-6 to
/// 1e-12 rad. Going this little further ends most corrections one or two
/// evaluations earlier; corrected rows then lie up to `OVERSHOOT * h`
/// (about 1.6e-5 rad on the benchmark's cone) inside the boundary instead
/// of on it. Measured with `jointsom compare --reps 5`: 3D error mean
/// 0.008470 -> 0.008471 (cone), 0.017475 -> 0.017476 (kidney), 0.065137 ->
/// 0.065140 (swing + twist); time per query 2.02 -> 1.49 us, 2.10 -> 1.55
/// us, 13.4 -> 6.5 us. (`1e-2` was no faster and cost 0.1% in error.)
const OVERSHOOT: f64 = 1e-3;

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

/// The `len` nearest other samples of every sample, by the sign-free chord
/// `min(|s - x|, |s + x|)`: sample `i`'s are `index[i * len..(i + 1) *
/// len]`, ascending by chord (ties by index), with the chords rounded down
/// (f32). Every sample not in the list is at least the last chord away.
#[derive(Clone, Debug, Default)]
struct SampleLists {
    len: usize,
    index: Vec<u32>,
    chord: Vec<f32>,
    /// Per sample and block of 8 entries (`len.div_ceil(8)` each), the
    /// largest lattice (Chebyshev) distance from its node to the nodes of
    /// its list's samples up to the end of that block: when its node is
    /// within `reach - span` of a winner, that much of the list is of the
    /// winner's candidates.
    span: Vec<usize>,
}

/// Smallest reach at which the box scan goes through the [`Tiles`] (on 3-D
/// lattices: there a reach box has up to 81 rows of nodes, and the blocks
/// save most of the node tests; on the benchmark's CMU arm model, 10 x 10 x
/// 9 nodes at reach 4, a correction took 942 -> 765 ns. On a 30 x 30 map,
/// whose box has 9 rows, blocks were 2% slower than rows, so 2-D maps scan
/// rows).
const TILE_REACH: usize = 2;

/// Most samples for which [`SampleLists`] are built (node by node, pruned
/// by the node balls; the whole constraint's construction takes 36 ms at
/// 5,000 samples, 0.13 s at 20,000, 0.58 s at 60,000 and 2.5 s at 200,000
/// on the benchmark machine's 2 cores, where the brute-force lists alone
/// took 0.37 s at 20,000). The lists take 8 bytes per entry, [`list_len`]
/// entries per sample (100 MB at most); larger sets search every query's reach box.
const LIST_SAMPLES: usize = 200_000;

/// Entries per sample in [`SampleLists`] for `k <= 16` (64 against 48:
/// 1-2% faster corrections on the benchmark's cone; 32: 7% slower). Larger
/// `k` take `4 k` ([`list_len`]).
const LIST_LEN: usize = 64;

/// Entries per sample of the lists for `k` neighbours and `n` samples:
/// `max(64, 4 k)`, so that the list of a sample near a query usually
/// holds the query's `k` nearest (on 3-D data, where the `k`-th neighbour
/// is `(k / len)^(1/3)` of the list's radius away, 64 entries rarely
/// proved `k = 32`: on the swing + twist probe, 10 x 10 x 9 nodes, 5,000
/// samples, `k = 32`, 1.55 box scans per correction fell to 0.58 with 128
/// entries, and a correction from about 10.8 to 8.2 us, best of 5; 192
/// entries were no faster, and `k = 16` gained nothing from 128). No more
/// than `LIST_SAMPLES * LIST_LEN` entries in all (100 MB), never fewer
/// than 64 each, and at most `n - 1`.
fn list_len(k: usize, n: usize) -> usize {
    let want = LIST_LEN.max(4 * k);
    let cap = (LIST_SAMPLES * LIST_LEN / n.max(1)).max(LIST_LEN);
    want.min(cap).min(n.saturating_sub(1))
}

/// [`LearnedConstraint::nearest_by_list`] is tried only for queries within
/// this fraction of the list's last chord from the list's sample.
const LIST_REACH: f64 = 0.3;

/// List entries (the samples nearest the winner's own sample nearest a
/// query) that [`LearnedConstraint::list_proves_valid`] tries.
const LIST_PROOF: usize = 10;

/// Most candidate slots (samples plus padding) of a reach box that
/// [`LearnedConstraint::nearest_far`] keys on the stack (14 KiB in all).
const FAR_MAX: usize = 512;

/// The placeholder index of [`LearnedConstraint::far_seed_avx512`]'s
/// entries (above every sample index: ties rank real samples first).
const SEED: u32 = u32::MAX - 1;

/// An angle threshold `theta` as the tests `angle <= theta` need it
/// without log maps: the angle of `r` (sign-aligned, `w >= 0`) is
/// `2 atan2(|v|, w)`, so `angle <= theta` is `|v|^2 <= w^2 tan^2(theta/2)`
/// for `theta` in `[0, pi)`.
#[derive(Clone, Copy, Debug, Default)]
enum Threshold {
    #[default]
    Never,
    Always,
    Tan2(f64),
}

impl Threshold {
    fn new(theta: f64) -> Self {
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
    fn admits(self, q: Quat, s: Quat) -> bool {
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
struct Shortcuts {
    accept: Threshold,
    reject: Threshold,
    reject_chord: Option<f64>,
}

/// The rounding room of the shortcuts: they only fire where the full test
/// is at least this far from the margin, so they agree with it.
const SAFE: f64 = 1e-12;

#[derive(Clone, Debug, Default)]
struct NodeBounds {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    w: Vec<f64>,
    norm2: Vec<f64>,
    radius: Vec<f64>,
    prune: bool,
}

/// Balls (as columns, like [`NodeBounds`]) over the nodes of each 2 x 2 x 2
/// block of the lattice (2 x 2 on a 2-D one; smaller at odd edges), in
/// block-lattice order, each covering its nodes' balls: for a sample `x`
/// of a member node, `min(|C -+ x|) <= R`. The box scan tests a layer of
/// blocks at once and looks at the nodes of the blocks that pass.
#[derive(Clone, Debug, Default)]
struct Tiles {
    rows: usize,
    cols: usize,
    layers: usize,
    balls: NodeBounds,
}

/// Samples grouped by their node, as four columns plus original indices.
#[derive(Clone, Debug, Default)]
struct ByNode {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    w: Vec<f64>,
    index: Vec<u32>,
    /// `start[i]..start[i + 1]` are node `i`'s samples.
    start: Vec<usize>,
}

/// NaN slots after the last sample in each [`ByNode`] column, so that the
/// vector scans read whole vectors of 4 from any sample (plain loads;
/// masked loads take twice the load slots on AVX2 CPUs) and mask the lanes
/// past their run afterwards.
const BY_NODE_PAD: usize = 4;

/// Largest map for which [`LearnedConstraint::winner_ball`] is computed:
/// the O(nodes^2) pass takes about 0.03 s on 2 cores at 4096 nodes (0.17 s
/// at 10,000); larger maps find every winner by search.
const WINNER_BALL_NODES: usize = 4096;

/// Nodes per [`LearnedConstraint::rivals`] list.
const RIVALS: usize = 12;

/// The chord `T` of the node masks for the running `k`-th key `-|q.s_k|`
/// (see `scan_mask`): `T^2 = |q|^2 + 1 - 2 |q.s_k| + 2e-12` (relative for
/// large `q`); +inf (no pruning) while the key is +inf.
#[inline]
fn mask_radius(qq: f64, key: f64) -> f64 {
    (qq + 1.0 + 2.0 * key + 2e-12 * qq.max(1.0)).max(2e-12).sqrt()
}

/// `min(|a - b|^2, |a + b|^2)`, componentwise (no cancellation).
fn sign_free_dist2(a: Quat, b: Quat) -> f64 {
    let (a, b) = (a.to_array(), b.to_array());
    let (mut d, mut e) = (0.0, 0.0);
    for i in 0..4 {
        d += (a[i] - b[i]) * (a[i] - b[i]);
        e += (a[i] + b[i]) * (a[i] + b[i]);
    }
    d.min(e)
}

/// Lanes where `(ka, ia)` comes before `(kb, ib)`: smaller key, or equal
/// key and smaller index.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn lex_lt(
    ka: std::arch::x86_64::__m512d,
    ia: std::arch::x86_64::__m512i,
    kb: std::arch::x86_64::__m512d,
    ib: std::arch::x86_64::__m512i,
) -> u8 {
    use std::arch::x86_64::*;
    _mm512_cmp_pd_mask::<_CMP_LT_OQ>(ka, kb) | (_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(ka, kb) & _mm512_cmplt_epu64_mask(ia, ib))
}

/// One compare-exchange stage of a sorting network within a vector of 8
/// `(key, index)` pairs: each lane meets the lane `perm` names and keeps
/// the earlier pair of the two, or the later where `wmax` has its bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn exchange(
    k: std::arch::x86_64::__m512d,
    i: std::arch::x86_64::__m512i,
    perm: std::arch::x86_64::__m512i,
    wmax: u8,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let (pk, pi) = (_mm512_permutexvar_pd(perm, k), _mm512_permutexvar_epi64(perm, i));
    // Own pair first: keep it in a min lane, give it up in a max lane
    // (for distinct pairs; equal pairs are interchangeable).
    let own = lex_lt(k, i, pk, pi) ^ wmax;
    (_mm512_mask_blend_pd(own, pk, k), _mm512_mask_blend_epi64(own, pi, i))
}

/// The lanes that keep the later pair at stage `(k, j)` of an ascending
/// bitonic sort of 8: lane `l` meets `l ^ j`, blocks of `k` alternate
/// direction.
const fn wants_max(k: usize, j: usize) -> u8 {
    let mut m = 0u8;
    let mut l = 0;
    while l < 8 {
        let ascending = l & k == 0;
        let low = l & j == 0;
        if low != ascending {
            m |= 1 << l;
        }
        l += 1;
    }
    m
}

/// One block of 8 `(key, index)` pairs into the ascending 16 nearest held
/// as `(lo, ilo)`, `(hi, ihi)`: a bitonic network sorts the block, then the
/// smallest 16 of the 24 are taken by a bitonic merge (the high half
/// against the block reversed, a bitonic sequence of 16). Lanes not
/// offered come as `(+inf, u32::MAX)`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_block(
    lo: std::arch::x86_64::__m512d,
    ilo: std::arch::x86_64::__m512i,
    hi: std::arch::x86_64::__m512d,
    ihi: std::arch::x86_64::__m512i,
    kv: std::arch::x86_64::__m512d,
    iv: std::arch::x86_64::__m512i,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    // Partners at lane distance 1, 2 and 4, and the reversal.
    let p1 = _mm512_set_epi64(6, 7, 4, 5, 2, 3, 0, 1);
    let p2 = _mm512_set_epi64(5, 4, 7, 6, 1, 0, 3, 2);
    let p4 = _mm512_set_epi64(3, 2, 1, 0, 7, 6, 5, 4);
    let rev = _mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    // Sort the 8: bitonic network, ascending.
    let (kv, iv) = exchange(kv, iv, p1, wants_max(2, 1));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(4, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(4, 1));
    let (kv, iv) = exchange(kv, iv, p4, wants_max(8, 4));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(8, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(8, 1));
    let (rk, ri) = (_mm512_permutexvar_pd(rev, kv), _mm512_permutexvar_epi64(rev, iv));
    let take = lex_lt(rk, ri, hi, ihi);
    let (hk, hx) = (_mm512_mask_blend_pd(take, hi, rk), _mm512_mask_blend_epi64(take, ihi, ri));
    let keep = lex_lt(lo, ilo, hk, hx);
    let (l, li) = (_mm512_mask_blend_pd(keep, hk, lo), _mm512_mask_blend_epi64(keep, hx, ilo));
    let (h, hix) = (_mm512_mask_blend_pd(keep, lo, hk), _mm512_mask_blend_epi64(keep, ilo, hx));
    let (l, li) = exchange(l, li, p4, 0xF0);
    let (h, hix) = exchange(h, hix, p4, 0xF0);
    let (l, li) = exchange(l, li, p2, 0xCC);
    let (h, hix) = exchange(h, hix, p2, 0xCC);
    let (lo, ilo) = exchange(l, li, p1, 0xAA);
    let (hi, ihi) = exchange(h, hix, p1, 0xAA);
    (lo, ilo, hi, ihi)
}

/// The `k <= 16` nearest of `m` packed `(key, index)` pairs (in any
/// order) into `out` (fresh), merged 8 at a time ([`merge_block`]).
///
/// # Safety
/// AVX-512F; `keys` and `index` hold at least `m` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_packed16(keys: *const f64, index: *const u64, m: usize, k: usize, out: &mut Nearest) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let nonei = _mm512_set1_epi64(i64::from(u32::MAX));
    let (mut lo, mut ilo, mut hi, mut ihi) = (inf, nonei, inf, nonei);
    let mut t = 0;
    while t < m {
        let lanes: u8 = if m - t >= 8 { 0xFF } else { (1u8 << (m - t)) - 1 };
        // SAFETY: lanes below m - t hold pairs (caller).
        let (kv, iv) =
            unsafe { (_mm512_mask_loadu_pd(inf, lanes, keys.add(t)), _mm512_mask_loadu_epi64(nonei, lanes, index.add(t).cast())) };
        (lo, ilo, hi, ihi) = merge_block(lo, ilo, hi, ihi, kv, iv);
        t += 8;
    }
    store_top16(out, k, lo, ilo, hi, ihi);
}

/// The first 16 slots of `out` as two vectors of keys and two of indices.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn load_top16(
    out: &Nearest,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let (kp, ip) = (out.keys.as_ptr(), out.index.as_ptr());
    (
        _mm512_loadu_pd(kp),
        _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.cast())),
        _mm512_loadu_pd(kp.add(8)),
        _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(8).cast())),
    )
}

/// [`load_top16`] back: slots from `k` on are left empty, and `len`
/// counts the real entries (finite keys) among the first `k`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_top16(
    out: &mut Nearest,
    k: usize,
    lo: std::arch::x86_64::__m512d,
    ilo: std::arch::x86_64::__m512i,
    hi: std::arch::x86_64::__m512d,
    ihi: std::arch::x86_64::__m512i,
) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(i64::from(u32::MAX));
    let dead = !(((1u32 << k) - 1) as u16);
    let lo = _mm512_mask_blend_pd(dead as u8, lo, inf);
    let hi = _mm512_mask_blend_pd((dead >> 8) as u8, hi, inf);
    let ilo = _mm512_mask_blend_epi64(dead as u8, ilo, none);
    let ihi = _mm512_mask_blend_epi64((dead >> 8) as u8, ihi, none);
    let (kp, ip) = (out.keys.as_mut_ptr(), out.index.as_mut_ptr());
    _mm512_storeu_pd(kp, lo);
    _mm512_storeu_pd(kp.add(8), hi);
    _mm256_storeu_si256(ip.cast(), _mm512_cvtepi64_epi32(ilo));
    _mm256_storeu_si256(ip.add(8).cast(), _mm512_cvtepi64_epi32(ihi));
    let real = u32::from(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(lo, inf)) | (u32::from(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(hi, inf)) << 8);
    out.len = real.count_ones() as usize;
}

/// The running 32 nearest in registers: four vectors of 8 keys and four
/// of 8 indices, ascending by `(key, index)` across them.
#[cfg(target_arch = "x86_64")]
type Top32 = ([std::arch::x86_64::__m512d; 4], [std::arch::x86_64::__m512i; 4]);

/// The earlier and the later pair of `(a, ia)` and `(b, ib)`, per lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn min_max(
    a: std::arch::x86_64::__m512d,
    ia: std::arch::x86_64::__m512i,
    b: std::arch::x86_64::__m512d,
    ib: std::arch::x86_64::__m512i,
) -> [(std::arch::x86_64::__m512d, std::arch::x86_64::__m512i); 2] {
    use std::arch::x86_64::*;
    let lt = lex_lt(a, ia, b, ib);
    [
        (_mm512_mask_blend_pd(lt, b, a), _mm512_mask_blend_epi64(lt, ib, ia)),
        (_mm512_mask_blend_pd(lt, a, b), _mm512_mask_blend_epi64(lt, ia, ib)),
    ]
}

/// A bitonic sequence of 8 pairs in one vector, sorted ascending (the
/// last three stages of a bitonic sort).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn bitonic8(
    k: std::arch::x86_64::__m512d,
    i: std::arch::x86_64::__m512i,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512i) {
    use std::arch::x86_64::*;
    let p1 = _mm512_set_epi64(6, 7, 4, 5, 2, 3, 0, 1);
    let p2 = _mm512_set_epi64(5, 4, 7, 6, 1, 0, 3, 2);
    let p4 = _mm512_set_epi64(3, 2, 1, 0, 7, 6, 5, 4);
    let (k, i) = exchange(k, i, p4, 0xF0);
    let (k, i) = exchange(k, i, p2, 0xCC);
    exchange(k, i, p1, 0xAA)
}

/// [`merge_block`] for the running 32 nearest: the block sorted, the
/// smallest 8 of it and the last vector (an elementwise minimum against the
/// block reversed, a bitonic sequence) sorted, then merged with the first
/// 24 by a bitonic merge of 32 (the first 24 ascending, then those 8
/// descending). The 8 largest of the 40 are dropped: none of the first 24
/// can be among them (each has the last vector's 8 above it).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn merge_block32(top: Top32, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Top32 {
    use std::arch::x86_64::*;
    let p1 = _mm512_set_epi64(6, 7, 4, 5, 2, 3, 0, 1);
    let p2 = _mm512_set_epi64(5, 4, 7, 6, 1, 0, 3, 2);
    let p4 = _mm512_set_epi64(3, 2, 1, 0, 7, 6, 5, 4);
    let rev = _mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    let (kv, iv) = exchange(kv, iv, p1, wants_max(2, 1));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(4, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(4, 1));
    let (kv, iv) = exchange(kv, iv, p4, wants_max(8, 4));
    let (kv, iv) = exchange(kv, iv, p2, wants_max(8, 2));
    let (kv, iv) = exchange(kv, iv, p1, wants_max(8, 1));
    let (rk, ri) = (_mm512_permutexvar_pd(rev, kv), _mm512_permutexvar_epi64(rev, iv));
    let ([k0, k1, k2, k3], [i0, i1, i2, i3]) = top;
    let [(mk, mi), _] = min_max(k3, i3, rk, ri);
    let (mk, mi) = bitonic8(mk, mi);
    let (mk, mi) = (_mm512_permutexvar_pd(rev, mk), _mm512_permutexvar_epi64(rev, mi));
    let [(a0, j0), (a2, j2)] = min_max(k0, i0, k2, i2);
    let [(a1, j1), (a3, j3)] = min_max(k1, i1, mk, mi);
    let [(b0, h0), (b1, h1)] = min_max(a0, j0, a1, j1);
    let [(b2, h2), (b3, h3)] = min_max(a2, j2, a3, j3);
    let (c0, g0) = bitonic8(b0, h0);
    let (c1, g1) = bitonic8(b1, h1);
    let (c2, g2) = bitonic8(b2, h2);
    let (c3, g3) = bitonic8(b3, h3);
    ([c0, c1, c2, c3], [g0, g1, g2, g3])
}

/// The first 32 slots of `out` in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn load_top32(out: &Nearest) -> Top32 {
    use std::arch::x86_64::*;
    let (kp, ip) = (out.keys.as_ptr(), out.index.as_ptr());
    let k = |v: usize| _mm512_loadu_pd(kp.add(8 * v));
    let i = |v: usize| _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(8 * v).cast()));
    ([k(0), k(1), k(2), k(3)], [i(0), i(1), i(2), i(3)])
}

/// [`load_top32`] back, as [`store_top16`] does (`k <= 32`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_top32(out: &mut Nearest, k: usize, top: Top32) {
    use std::arch::x86_64::*;
    let inf = _mm512_set1_pd(f64::INFINITY);
    let none = _mm512_set1_epi64(i64::from(u32::MAX));
    let dead = !((1u64 << k) - 1);
    let (kp, ip) = (out.keys.as_mut_ptr(), out.index.as_mut_ptr());
    let mut real = 0;
    for v in 0..4 {
        let d = (dead >> (8 * v)) as u8;
        let kv = _mm512_mask_blend_pd(d, top.0[v], inf);
        let iv = _mm512_mask_blend_epi64(d, top.1[v], none);
        _mm512_storeu_pd(kp.add(8 * v), kv);
        _mm256_storeu_si256(ip.add(8 * v).cast(), _mm512_cvtepi64_epi32(iv));
        real += _mm512_cmp_pd_mask::<_CMP_LT_OQ>(kv, inf).count_ones() as usize;
    }
    out.len = real;
}

/// The running 16 or 32 nearest held in registers (ascending by `(key,
/// index)`), for the scans that merge blocks of 8 into them.
#[cfg(target_arch = "x86_64")]
trait RegTop: Copy {
    /// The most entries held.
    const LEN: usize;
    /// The first `LEN` slots of `out`.
    ///
    /// # Safety
    /// AVX-512F.
    unsafe fn load(out: &Nearest) -> Self;
    /// A block of 8 pairs merged in (lanes not offered: `(+inf, u32::MAX)`).
    ///
    /// # Safety
    /// AVX-512F.
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self;
    /// The `k`-th key (+inf until `k` are held) in every lane.
    ///
    /// # Safety
    /// AVX-512F.
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d;
    /// Back into `out`: the first `k` kept, `len` set.
    ///
    /// # Safety
    /// AVX-512F.
    unsafe fn store(self, out: &mut Nearest, k: usize);
}

/// Two vectors of keys and two of indices: [`merge_block`].
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Top16(std::arch::x86_64::__m512d, std::arch::x86_64::__m512i, std::arch::x86_64::__m512d, std::arch::x86_64::__m512i);

#[cfg(target_arch = "x86_64")]
impl RegTop for Top16 {
    const LEN: usize = 16;

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn load(out: &Nearest) -> Self {
        let (lo, ilo, hi, ihi) = load_top16(out);
        Top16(lo, ilo, hi, ihi)
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self {
        let (lo, ilo, hi, ihi) = merge_block(self.0, self.1, self.2, self.3, kv, iv);
        Top16(lo, ilo, hi, ihi)
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_permutexvar_pd(_mm512_set1_epi64(((k - 1) % 8) as i64), if k > 8 { self.2 } else { self.0 })
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn store(self, out: &mut Nearest, k: usize) {
        store_top16(out, k, self.0, self.1, self.2, self.3);
    }
}

/// Four vectors of keys and four of indices: [`merge_block32`].
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Regs32(Top32);

#[cfg(target_arch = "x86_64")]
impl RegTop for Regs32 {
    const LEN: usize = 32;

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn load(out: &Nearest) -> Self {
        Regs32(load_top32(out))
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn merge(self, kv: std::arch::x86_64::__m512d, iv: std::arch::x86_64::__m512i) -> Self {
        Regs32(merge_block32(self.0, kv, iv))
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn kth(&self, k: usize) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_permutexvar_pd(_mm512_set1_epi64(((k - 1) % 8) as i64), self.0 .0[(k - 1) / 8])
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn store(self, out: &mut Nearest, k: usize) {
        store_top32(out, k, self.0);
    }
}

/// The running `k` nearest of a neighbour scan: offered runs of samples
/// (by node), asked for the current `k`-th key (a bound that only falls).
#[cfg(target_arch = "x86_64")]
trait Running {
    /// Offers samples `o..end` (by node).
    ///
    /// # Safety
    /// The implementation's instruction set (AVX-512F; AVX2 for [`Avx2Run`]).
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>);
    /// At least the final `k`-th key (+inf while fewer are held).
    ///
    /// # Safety
    /// The implementation's instruction set.
    unsafe fn worst(&self, k: usize) -> f64;
}

#[cfg(target_arch = "x86_64")]
impl Running for Nearest {
    #[target_feature(enable = "avx512f")]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        if k <= 16 {
            c.scan_run_reg_avx512::<Top16>(q, o, end, k, skip, self);
        } else if k <= 32 {
            c.scan_run_reg_avx512::<Regs32>(q, o, end, k, skip, self);
        } else {
            c.scan_run_avx512(q, o, end, k, skip, self);
        }
    }

    unsafe fn worst(&self, k: usize) -> f64 {
        Nearest::worst(self, k)
    }
}

/// The running nearest in registers ([`RegTop`]) for a scan of many short
/// runs (a 3-D box's nodes hold a few samples each): the keys of each
/// run's samples at or below the current `k`-th are packed into a buffer
/// and merged 8 at a time (one merge per 8 entries instead of per node;
/// the registers are loaded and stored once per scan). The same set and
/// order: the merges keep the smallest `(key, index)` pairs whatever their
/// order, and the filter's bound (the merged entries' `k`-th) is at least
/// the final one.
#[cfg(target_arch = "x86_64")]
struct Packed<T: RegTop> {
    top: T,
    keys: [f64; 16],
    index: [u64; 16],
    pending: usize,
}

#[cfg(target_arch = "x86_64")]
impl<T: RegTop> Packed<T> {
    #[target_feature(enable = "avx512f")]
    unsafe fn new(out: &Nearest) -> Self {
        Packed { top: T::load(out), keys: [f64::INFINITY; 16], index: [u64::from(u32::MAX); 16], pending: 0 }
    }

    /// Merges what is pending and writes the `k` nearest to `out`.
    #[target_feature(enable = "avx512f")]
    unsafe fn finish(mut self, out: &mut Nearest, k: usize) {
        use std::arch::x86_64::*;
        if self.pending > 0 {
            let real = ((1u32 << self.pending) - 1) as u8;
            let kv = _mm512_mask_blend_pd(real, _mm512_set1_pd(f64::INFINITY), _mm512_loadu_pd(self.keys.as_ptr()));
            let iv = _mm512_mask_blend_epi64(real, _mm512_set1_epi64(i64::from(u32::MAX)), _mm512_loadu_si512(self.index.as_ptr().cast()));
            self.top = self.top.merge(kv, iv);
        }
        self.top.store(out, k);
    }
}

#[cfg(target_arch = "x86_64")]
impl<T: RegTop> Running for Packed<T> {
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        use std::arch::x86_64::*;
        debug_assert!(k <= T::LEN);
        let b = &c.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut t = o;
        while t < end {
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |v: &[f64]| _mm512_maskz_loadu_pd(lanes, v.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            let mut m = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, self.top.kth(k));
            if m != 0 {
                // SAFETY: as for the loads above (8 lanes of u32).
                let iv = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(_mm512_maskz_loadu_epi32(
                    u16::from(lanes),
                    b.index.as_ptr().add(t).cast(),
                )));
                if let Some(j) = skip {
                    m &= !_mm512_cmpeq_epi64_mask(iv, _mm512_set1_epi64(i64::from(j)));
                }
                // SAFETY: pending <= 7 before the stores, so at most 15
                // slots of 16 are written.
                _mm512_mask_compressstoreu_pd(self.keys.as_mut_ptr().add(self.pending).cast(), m, key);
                _mm512_mask_compressstoreu_epi64(self.index.as_mut_ptr().add(self.pending).cast(), m, iv);
                self.pending += m.count_ones() as usize;
                if self.pending >= 8 {
                    let kv = _mm512_loadu_pd(self.keys.as_ptr());
                    let iv = _mm512_loadu_si512(self.index.as_ptr().cast());
                    self.top = self.top.merge(kv, iv);
                    _mm512_storeu_pd(self.keys.as_mut_ptr(), _mm512_loadu_pd(self.keys.as_ptr().add(8)));
                    _mm512_storeu_si512(self.index.as_mut_ptr().cast(), _mm512_loadu_si512(self.index.as_ptr().add(8).cast()));
                    self.pending -= 8;
                }
            }
            t += 8;
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn worst(&self, k: usize) -> f64 {
        use std::arch::x86_64::*;
        _mm_cvtsd_f64(_mm512_castpd512_pd128(self.top.kth(k)))
    }
}

/// The running nearest of the AVX2 scans: runs offered lane by lane
/// ([`LearnedConstraint::scan_run_avx2`]).
#[cfg(target_arch = "x86_64")]
struct Avx2Run<'a>(&'a mut Nearest);

#[cfg(target_arch = "x86_64")]
impl Running for Avx2Run<'_> {
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn run(&mut self, c: &LearnedConstraint, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>) {
        c.scan_run_avx2(q, o, end, k, skip, self.0);
    }

    unsafe fn worst(&self, k: usize) -> f64 {
        self.0.worst(k)
    }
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
fn offer(out: &mut Nearest, k: usize, key: f64, j: u32, skip: Option<u32>) {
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

/// What one query of a batch leaves for the next (see
/// [`LearnedConstraint::test`]): a sample near it when it was valid, and
/// the samples whose hull proved it valid, when a list proof did.
/// Any value gives the same answers; a good one saves the winner search.
#[derive(Clone, Copy, Debug)]
struct Hint {
    sample: u32,
    corral: [u32; CORRAL],
    corral_len: usize,
    /// The `k` nearest (`k <= 16`) of the last far query that `correct`
    /// searched (see [`LearnedConstraint::nearest_far`]), kept whatever the
    /// later queries are; `far_len` 0 when there is none.
    far: [u32; 16],
    far_len: usize,
    /// Which floor the 3-D far scans start from ([`FarPick`]).
    far_pick: FarPick,
}

impl Default for Hint {
    fn default() -> Self {
        Hint { sample: u32::MAX, corral: [0; CORRAL], corral_len: 0, far: [0; 16], far_len: 0, far_pick: FarPick::default() }
    }
}

/// How a far query's box scan on a 3-D lattice gets its first floor (speed
/// only: either floor gives the same `k` nearest). Every
/// [`FarPick::PERIOD`]-th far query computes both floors, that of the
/// winner's neighbourhood ([`LearnedConstraint::far_seed_avx2`]) and that
/// of the previous far query's nearest
/// ([`LearnedConstraint::raise_far_floor`]), and notes which was higher;
/// the queries in between compute only that one (the other when it does
/// not apply). Which is higher depends on the map: on the benchmark's CMU
/// arm map the neighbourhood's, in 96% of the far frames; on another seed's
/// map the seed's, in all of them, where the neighbourhood floor left the
/// scan keying most of the box.
#[derive(Clone, Copy, Debug, Default)]
struct FarPick {
    seed_higher: bool,
    since: u8,
}

impl FarPick {
    const PERIOD: u8 = 32;
}

/// What [`LearnedConstraint::test`] found. (The invalid variant carries a
/// `Nearest`, under 1 KiB, by value: one per query, no allocation.)
#[allow(clippy::large_enum_variant)]
enum Test {
    Valid,
    /// Invalid; the winner, and the k nearest and the hull offset when
    /// they were computed.
    Invalid {
        win: usize,
        near: Option<Nearest>,
        offset: Option<Option<Vec3>>,
    },
}

/// Most samples a local hull may use (`k` is capped here).
pub const K_MAX: usize = 64;

/// The `k` nearest candidates as keys `-|q.s|` and sample indices,
/// ascending by `(key, index)`; slots past `len` hold `(+inf, u32::MAX)`.
struct Nearest {
    keys: [f64; K_MAX],
    index: [u32; K_MAX],
    len: usize,
}

impl Nearest {
    fn new() -> Self {
        Nearest { keys: [f64::INFINITY; K_MAX], index: [u32::MAX; K_MAX], len: 0 }
    }

    /// The `k`-th key, or +inf while fewer are held.
    #[inline(always)]
    fn worst(&self, k: usize) -> f64 {
        if self.len < k {
            f64::INFINITY
        } else {
            self.keys[k - 1]
        }
    }
}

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
            simd: if level.supported() { level } else { Level::Portable },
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
        self.simd = if level.supported() { level } else { Level::Portable };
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

    /// [`Shortcuts`] for the current margin, `h` and locality.
    fn shortcuts(&self) -> Shortcuts {
        let lim = self.margin_h() + crate::constraint::BOUNDARY_TOL;
        let far = lim + SAFE + self.locality;
        Shortcuts {
            accept: Threshold::new(lim - SAFE),
            reject: Threshold::new(far),
            reject_chord: (far < std::f64::consts::PI).then(|| 2.0 * (far / 4.0).sin()),
        }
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

    /// Whether the winner of `y` is certainly within `reach` of node `o`
    /// (so that `o`'s samples are candidates of `y`), without searching:
    /// when `y` is within `winner_ball[o]` of `o`'s weight (either sign),
    /// every node `u` beyond reach has `|y -+ w_u| >= |w_u -+ w_o| - |y -+
    /// w_o| > |y -+ w_o|` (triangle inequality), so it cannot win, nor tie.
    fn winner_near(&self, y: Quat, o: usize) -> bool {
        sign_free_dist2(y, self.som.prototype(o)).sqrt() < self.winner_ball[o]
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

    /// Whether the winner of `y` is certainly `o` or one of its lattice
    /// neighbours, without searching: within `winner_ball1[o]` of `o`'s
    /// weight; or else, at distance `d` from it, when every node beyond
    /// radius 1 that could be within `d` of `y` (its weight within `2 d`
    /// of `o`'s, by the triangle inequality) is among `o`'s
    /// [`Self::rivals`] and measured farther than `d` (with room for
    /// rounding: no ties).
    fn winner_within1(&self, y: Quat, o: usize) -> bool {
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

    /// [`SampleLists`] in parallel ([`Self::list_of`]); none (`len` 0)
    /// above [`LIST_SAMPLES`] samples or for non-unit samples.
    fn sample_lists(&self) -> SampleLists {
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
    fn list_of_plain(&self, i: usize, len: usize) -> (Vec<u32>, Vec<f32>) {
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
    /// AVX-512F.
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
    /// AVX2 and FMA.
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
    fn in_box(&self, j: u32, w: u32) -> bool {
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
    fn nearest_by_list(&self, q: Quat, win: Option<usize>, p: u32, out: &mut Nearest) -> bool {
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
    /// AVX-512F.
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
    /// AVX2 and FMA.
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

    /// A lower bound on the rotation angle from unit `q` to every sample
    /// of its candidate set, from the winner alone (see `reach_radius`):
    /// the chord bound `c = D - R`, as an angle `4 asin(c / 2)`.
    #[cfg(test)]
    fn angle_floor(&self, q: Quat, win: &crate::som::Winner) -> f64 {
        4.0 * (self.chord_floor(q, win) / 2.0).min(1.0).asin()
    }

    /// The chord form of [`Self::angle_floor`] (0 when there is no bound).
    #[inline]
    fn chord_floor(&self, q: Quat, win: &crate::som::Winner) -> f64 {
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
    fn nearest_own(&self, q: Quat, win: usize) -> Option<u32> {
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

    fn local_tangents_excluding(&self, q: Quat, skip: Option<u32>) -> Vec<Vec3> {
        self.tangents_of(q, &self.nearest(q, skip))
    }

    /// Tangent vectors at `q` of the nearest candidates within locality.
    fn tangents_of(&self, q: Quat, near: &Nearest) -> Vec<Vec3> {
        let mut buf = [Vec3::default(); K_MAX];
        let n = self.tangents_into(q, near, &mut buf);
        buf[..n].to_vec()
    }

    /// [`Self::tangents_of`] into `buf`, returning how many.
    /// Each is `tangent(q, sample)`, bit for bit: the vector parts first,
    /// then their scales in one loop that vectorizes.
    fn tangents_into(&self, q: Quat, near: &Nearest, buf: &mut [Vec3; K_MAX]) -> usize {
        if near.len == 0 {
            return 0;
        }
        let mut idx = [0u32; K_MAX];
        let mut n = 0;
        for j in self.local(near) {
            idx[n] = j;
            n += 1;
        }
        let mut norms = [0.0f64; K_MAX];
        self.tangents_norms(q, &idx[..n], buf, &mut norms);
        n
    }

    /// `buf[i] = tangent(q, samples[idx[i]])` and `norms[i] = buf[i].norm()`,
    /// bit for bit (AVX-512 where detected: the same operations in the
    /// same order, no fused multiply-adds).
    fn tangents_norms(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], norms: &mut [f64]) {
        // (Gathers cost more than they save below 4 samples.)
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 && idx.len() >= 4 {
            // SAFETY: AVX-512F was detected (`simd`).
            unsafe { self.tangents_avx512(q, idx, buf, norms) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 && idx.len() >= 2 {
            // SAFETY: AVX2 and FMA were detected (`simd`).
            unsafe { self.parts_avx2(q, idx, buf, Some(norms)) };
            return;
        }
        for ((t, n), &j) in buf.iter_mut().zip(norms.iter_mut()).zip(idx) {
            *t = tangent(q, self.samples[j as usize]);
            *n = t.norm();
        }
    }

    /// [`Self::tangents_norms`] on vectors of 8 samples (gathered).
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn tangents_avx512(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], norms: &mut [f64]) {
        self.parts_avx512(q, idx, buf, Some(norms));
    }

    /// The sign-aligned vector parts of `q* s` for the samples `idx` into
    /// `buf`, bit for bit as the scalar product gives them (for the
    /// inside test, which needs no log maps).
    fn vector_parts(&self, q: Quat, idx: &[u32], buf: &mut [Vec3]) {
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx512 && idx.len() >= 4 {
            // SAFETY: AVX-512F was detected (`simd`).
            unsafe { self.parts_avx512(q, idx, buf, None) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd == Level::Avx2 && idx.len() >= 2 {
            // SAFETY: AVX2 and FMA were detected (`simd`).
            unsafe { self.parts_avx2(q, idx, buf, None) };
            return;
        }
        let qc = q.conjugate();
        for (v, &j) in buf.iter_mut().zip(idx) {
            let r = qc * self.samples[j as usize];
            *v = if r.w < 0.0 { -r.vector() } else { r.vector() };
        }
    }

    /// [`Self::tangents_avx512`] (with `norms`) or the vector parts alone
    /// (without).
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn parts_avx512(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], norms: Option<&mut [f64]>) {
        use std::arch::x86_64::*;
        let n = idx.len();
        assert!(
            n <= K_MAX
                && buf.len() >= n
                && norms.as_ref().is_none_or(|m| m.len() >= n)
                && idx.iter().all(|&j| (j as usize) < self.samples.len())
        );
        let qc = q.conjugate();
        let (ax, ay, az, aw) = (_mm512_set1_pd(qc.x), _mm512_set1_pd(qc.y), _mm512_set1_pd(qc.z), _mm512_set1_pd(qc.w));
        let sp = self.samples.as_ptr().cast::<f64>();
        let four = _mm256_set1_epi32(4);
        let zero = _mm512_setzero_pd();
        let (mut s, mut w) = ([0.0f64; K_MAX], [0.0f64; K_MAX]);
        let (mut vx, mut vy, mut vz) = ([0.0f64; K_MAX], [0.0f64; K_MAX], [0.0f64; K_MAX]);
        let mut t = 0;
        while t < n {
            let lanes: u8 = if n - t >= 8 { 0xFF } else { (1u8 << (n - t)) - 1 };
            // SAFETY: masked-off lanes are not read; every index is below
            // the sample count (asserted), rows of 4 f64.
            let ij = unsafe { _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(u16::from(lanes), idx.as_ptr().add(t).cast())) };
            let at = _mm256_mullo_epi32(ij, four);
            let g = |c: usize| unsafe { _mm512_mask_i32gather_pd::<8>(zero, lanes, at, sp.add(c)) };
            let (bx, by, bz, bw) = (g(0), g(1), g(2), g(3));
            let (add, sub, mul) = (_mm512_add_pd, _mm512_sub_pd, _mm512_mul_pd);
            // The Hamilton product `qc * b` as `Quat::mul` writes it.
            let rx = sub(add(add(mul(aw, bx), mul(ax, bw)), mul(ay, bz)), mul(az, by));
            let ry = add(add(sub(mul(aw, by), mul(ax, bz)), mul(ay, bw)), mul(az, bx));
            let rz = add(sub(add(mul(aw, bz), mul(ax, by)), mul(ay, bx)), mul(az, bw));
            let rw = sub(sub(sub(mul(aw, bw), mul(ax, bx)), mul(ay, by)), mul(az, bz));
            // Sign-aligned (w >= 0): negated where w < 0.
            let neg = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(rw, zero);
            let sign = _mm512_set1_epi64(i64::MIN);
            let flip = |v: __m512d| _mm512_castsi512_pd(_mm512_mask_xor_epi64(_mm512_castpd_si512(v), neg, _mm512_castpd_si512(v), sign));
            let (rx, ry, rz, rw) = (flip(rx), flip(ry), flip(rz), flip(rw));
            let sn = _mm512_sqrt_pd(add(add(mul(rx, rx), mul(ry, ry)), mul(rz, rz)));
            // SAFETY: t + 8 <= K_MAX: the arrays hold K_MAX (a multiple of
            // 8) and t < n <= K_MAX, t a multiple of 8.
            unsafe {
                _mm512_storeu_pd(vx.as_mut_ptr().add(t), rx);
                _mm512_storeu_pd(vy.as_mut_ptr().add(t), ry);
                _mm512_storeu_pd(vz.as_mut_ptr().add(t), rz);
                _mm512_storeu_pd(s.as_mut_ptr().add(t), sn);
                _mm512_storeu_pd(w.as_mut_ptr().add(t), rw);
            }
            t += 8;
        }
        let Some(norms) = norms else {
            for i in 0..n {
                buf[i] = Vec3::new(vx[i], vy[i], vz[i]);
            }
            return;
        };
        let mut f = [0.0f64; K_MAX];
        log_factors_plain(&s[..n], &w[..n], &mut f[..n]);
        for i in 0..n {
            buf[i] = if s[i] == 0.0 { Vec3::default() } else { Vec3::new(vx[i], vy[i], vz[i]).scale(f[i]) };
            norms[i] = buf[i].norm();
        }
    }

    /// [`Self::parts_avx512`] on AVX2, 4 samples at a time (rows loaded and
    /// transposed; gathers are slow on AVX2 CPUs), the log factors by
    /// [`atan2_pos_avx2`] in registers: the same operations in the same
    /// order, no fused multiply-adds, so the same bits.
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn parts_avx2(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], mut norms: Option<&mut [f64]>) {
        use std::arch::x86_64::*;
        let n = idx.len();
        assert!(n <= K_MAX && buf.len() >= n && norms.as_ref().is_none_or(|m| m.len() >= n));
        let qc = q.conjugate();
        let (ax, ay, az, aw) = (_mm256_set1_pd(qc.x), _mm256_set1_pd(qc.y), _mm256_set1_pd(qc.z), _mm256_set1_pd(qc.w));
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let two = _mm256_set1_pd(2.0);
        let mut t = 0;
        while t < n {
            let live = (n - t).min(4);
            // Lanes past n repeat sample idx[t] and are not stored.
            let row = |l: usize| load_quat(&self.samples[idx[if l < live { t + l } else { t }] as usize]);
            let (bx, by, bz, bw) = transpose4(row(0), row(1), row(2), row(3));
            let (add, sub, mul) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd);
            // The Hamilton product `qc * b` as `Quat::mul` writes it.
            let rx = sub(add(add(mul(aw, bx), mul(ax, bw)), mul(ay, bz)), mul(az, by));
            let ry = add(add(sub(mul(aw, by), mul(ax, bz)), mul(ay, bw)), mul(az, bx));
            let rz = add(sub(add(mul(aw, bz), mul(ax, by)), mul(ay, bx)), mul(az, bw));
            let rw = sub(sub(sub(mul(aw, bw), mul(ax, bx)), mul(ay, by)), mul(az, bz));
            // Sign-aligned (w >= 0): negated where w < 0.
            let flip = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(rw, zero), sign);
            let (rx, ry, rz, rw) = (_mm256_xor_pd(rx, flip), _mm256_xor_pd(ry, flip), _mm256_xor_pd(rz, flip), _mm256_xor_pd(rw, flip));
            let (mut vx, mut vy, mut vz) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
            let mut nv = [0.0f64; 4];
            if norms.is_some() {
                let sn = _mm256_sqrt_pd(add(add(mul(rx, rx), mul(ry, ry)), mul(rz, rz)));
                // `log_factor(s, w)`; the zero vector where s == 0.
                let f = _mm256_div_pd(mul(two, atan2_pos_avx2(sn, rw)), sn);
                let nonzero = _mm256_cmp_pd::<_CMP_NEQ_UQ>(sn, zero);
                let (tx, ty, tz) =
                    (_mm256_and_pd(mul(rx, f), nonzero), _mm256_and_pd(mul(ry, f), nonzero), _mm256_and_pd(mul(rz, f), nonzero));
                _mm256_storeu_pd(nv.as_mut_ptr(), _mm256_sqrt_pd(add(add(mul(tx, tx), mul(ty, ty)), mul(tz, tz))));
                _mm256_storeu_pd(vx.as_mut_ptr(), tx);
                _mm256_storeu_pd(vy.as_mut_ptr(), ty);
                _mm256_storeu_pd(vz.as_mut_ptr(), tz);
            } else {
                _mm256_storeu_pd(vx.as_mut_ptr(), rx);
                _mm256_storeu_pd(vy.as_mut_ptr(), ry);
                _mm256_storeu_pd(vz.as_mut_ptr(), rz);
            }
            for l in 0..live {
                buf[t + l] = Vec3::new(vx[l], vy[l], vz[l]);
            }
            if let Some(m) = norms.as_deref_mut() {
                m[t..t + live].copy_from_slice(&nv[..live]);
            }
            t += 4;
        }
    }

    /// The nearest candidates within locality of the nearest one: rotation
    /// angle at most `angle(nearest) + locality`, tested as `|q.s| >=
    /// cos(limit / 2)` (the keys are `-|q.s|`; angle = 2 acos |q.s|).
    fn local<'a>(&self, near: &'a Nearest) -> impl Iterator<Item = u32> + 'a {
        let (keys, index) = (&near.keys[..near.len], &near.index[..near.len]);
        // cos(a + L) with cos a = |q.s_1| (a: half the nearest angle) and
        // L = locality / 2, without trigonometry per call; at or past pi / 2
        // it is <= 0 and admits every candidate, as it should.
        let min_dot = match self.half_locality {
            Some((cl, sl)) => {
                let c = (-keys[0]).min(1.0);
                c * cl - (1.0 - c * c).max(0.0).sqrt() * sl
            }
            None => f64::NEG_INFINITY,
        };
        keys.iter().zip(index).enumerate().filter(move |(i, (key, _))| *i == 0 || -**key >= min_dot).map(|(_, (_, &j))| j)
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

    /// Which of the nodes `first..first + count` (at most 64) have balls
    /// within chord `t` of `q` (`scan_mask`'s test), as bits.
    fn ball_mask(&self, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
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

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_mask_avx512(&self, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
        ball_mask_avx512(&self.nodes, q, qq, first, count, t)
    }
}

/// Which of the balls `first..first + count` (at most 64) of `nb` come
/// within chord `t` of `q`, as bits (see `scan_mask`).
///
/// # Safety
/// AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn ball_mask_avx512(nb: &NodeBounds, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
    {
        use std::arch::x86_64::*;
        assert!(first + count <= nb.x.len());
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let (qqv, tv) = (_mm512_set1_pd(qq), _mm512_set1_pd(t));
        let (grow, abs_room) = (_mm512_set1_pd(1.0 + 1e-12), _mm512_set1_pd(1e-12));
        let minus2 = _mm512_set1_pd(-2.0);
        let abs = _mm512_set1_epi64(i64::MAX);
        let mut m = 0u64;
        let mut o = 0;
        while o < count {
            let lanes: u8 = if count - o >= 8 { 0xFF } else { (1u8 << (count - o)) - 1 };
            // SAFETY: masked-off lanes are not read; first + count <= len.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(first + o));
            let dot = _mm512_fmadd_pd(
                qx,
                ld(&nb.x),
                _mm512_fmadd_pd(qy, ld(&nb.y), _mm512_fmadd_pd(qz, ld(&nb.z), _mm512_mul_pd(qw, ld(&nb.w)))),
            );
            let dot = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(dot), abs));
            let d2 = _mm512_fmadd_pd(minus2, dot, _mm512_add_pd(ld(&nb.norm2), qqv));
            let lim = _mm512_add_pd(ld(&nb.radius), tv);
            let lim2 = _mm512_fmadd_pd(_mm512_mul_pd(lim, lim), grow, abs_room);
            let keep = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, d2, lim2);
            m |= u64::from(keep) << o;
            o += 8;
        }
        m
    }
}

/// The lanes below `n` (`n < 4`) as an AVX2 load mask.
///
/// # Safety
/// AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tail_mask(n: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    let n = n as i64;
    _mm256_set_epi64x(-i64::from(n > 3), -i64::from(n > 2), -i64::from(n > 1), -i64::from(n > 0))
}

/// A quaternion's `(x, y, z, w)` in one vector.
///
/// # Safety
/// AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn load_quat(q: &Quat) -> std::arch::x86_64::__m256d {
    // SAFETY: `Quat` is `repr(C)`, four f64 in the order x, y, z, w.
    std::arch::x86_64::_mm256_loadu_pd((q as *const Quat).cast::<f64>())
}

/// Four rows `(x, y, z, w)` as four columns.
///
/// # Safety
/// AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn transpose4(
    r0: std::arch::x86_64::__m256d,
    r1: std::arch::x86_64::__m256d,
    r2: std::arch::x86_64::__m256d,
    r3: std::arch::x86_64::__m256d,
) -> (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d, std::arch::x86_64::__m256d, std::arch::x86_64::__m256d) {
    use std::arch::x86_64::*;
    let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
    let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
    (
        _mm256_permute2f128_pd::<0x20>(t0, t2),
        _mm256_permute2f128_pd::<0x20>(t1, t3),
        _mm256_permute2f128_pd::<0x31>(t0, t2),
        _mm256_permute2f128_pd::<0x31>(t1, t3),
    )
}

/// [`atan2_pos`] on 4 lanes: the same selects, products, sums and
/// quotients in the same order (no fused operations), so the same bits.
///
/// # Safety
/// AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(clippy::excessive_precision)] // Cephes' published digits, as in atan2_pos
unsafe fn atan2_pos_avx2(y: std::arch::x86_64::__m256d, x: std::arch::x86_64::__m256d) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    const T3P8: f64 = 2.414_213_562_373_095_048_80;
    const MOREBITS: f64 = 6.123_233_995_736_766e-17;
    const P: [f64; 5] = [
        -8.750_608_600_031_904_122_785e-1,
        -1.615_753_718_733_365_076_637e1,
        -7.500_855_792_314_704_667_340e1,
        -1.228_866_684_490_136_173_410e2,
        -6.485_021_904_942_025_371_773e1,
    ];
    const Q: [f64; 5] = [
        2.485_846_490_142_306_297_962e1,
        1.650_270_098_316_988_542_046e2,
        4.328_810_604_912_902_668_951e2,
        4.853_903_996_359_136_964_868e2,
        1.945_506_571_482_613_964_425e2,
    ];
    let c = _mm256_set1_pd;
    let (add, sub, mul) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd);
    let big = _mm256_cmp_pd::<_CMP_GT_OQ>(y, mul(c(T3P8), x));
    let mid = _mm256_cmp_pd::<_CMP_GT_OQ>(y, mul(c(0.66), x));
    let neg_x = _mm256_xor_pd(x, c(-0.0));
    let num = _mm256_blendv_pd(_mm256_blendv_pd(y, sub(y, x), mid), neg_x, big);
    let den = _mm256_blendv_pd(_mm256_blendv_pd(x, add(y, x), mid), y, big);
    let base = _mm256_blendv_pd(_mm256_blendv_pd(c(0.0), c(std::f64::consts::FRAC_PI_4), mid), c(std::f64::consts::FRAC_PI_2), big);
    let more = _mm256_blendv_pd(_mm256_blendv_pd(c(0.0), c(0.5 * MOREBITS), mid), c(MOREBITS), big);
    let t = _mm256_div_pd(num, den);
    let z = mul(t, t);
    let p = add(mul(add(mul(add(mul(add(mul(c(P[0]), z), c(P[1])), z), c(P[2])), z), c(P[3])), z), c(P[4]));
    let q = add(mul(add(mul(add(mul(add(mul(add(z, c(Q[0])), z), c(Q[1])), z), c(Q[2])), z), c(Q[3])), z), c(Q[4]));
    let r = add(mul(t, _mm256_div_pd(mul(z, p), q)), t);
    add(base, add(r, more))
}

/// [`ball_mask_avx512`] on AVX2 (4 balls at a time, the same operations:
/// fused where that one fuses, so the same bits).
///
/// # Safety
/// AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn ball_mask_avx2(nb: &NodeBounds, q: Quat, qq: f64, first: usize, count: usize, t: f64) -> u64 {
    use std::arch::x86_64::*;
    assert!(first + count <= nb.x.len() && count <= 64);
    let (qx, qy, qz, qw) = (_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w));
    let (qqv, tv) = (_mm256_set1_pd(qq), _mm256_set1_pd(t));
    let (grow, abs_room) = (_mm256_set1_pd(1.0 + 1e-12), _mm256_set1_pd(1e-12));
    let minus2 = _mm256_set1_pd(-2.0);
    let sign = _mm256_set1_pd(-0.0);
    let mut m = 0u64;
    let mut o = 0;
    while o < count {
        let full = count - o >= 4;
        let lanes = if full { _mm256_set1_epi64x(-1) } else { tail_mask(count - o) };
        // SAFETY: masked-off lanes are not read; first + count <= len.
        let ld = |c: &[f64]| _mm256_maskload_pd(c.as_ptr().add(first + o), lanes);
        let dot =
            _mm256_fmadd_pd(qx, ld(&nb.x), _mm256_fmadd_pd(qy, ld(&nb.y), _mm256_fmadd_pd(qz, ld(&nb.z), _mm256_mul_pd(qw, ld(&nb.w)))));
        let dot = _mm256_andnot_pd(sign, dot);
        let d2 = _mm256_fmadd_pd(minus2, dot, _mm256_add_pd(ld(&nb.norm2), qqv));
        let lim = _mm256_add_pd(ld(&nb.radius), tv);
        let lim2 = _mm256_fmadd_pd(_mm256_mul_pd(lim, lim), grow, abs_room);
        let keep = _mm256_movemask_pd(_mm256_and_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(d2, lim2), _mm256_castsi256_pd(lanes))) as u64;
        m |= keep << o;
        o += 4;
    }
    m
}

impl LearnedConstraint {
    /// Offers samples `o..end` (by node) to the running `k` nearest.
    fn scan_run(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        let b = &self.by_node;
        for t in o..end {
            // The same arithmetic as `Quat::dot`.
            let d = q.x * b.x[t] + q.y * b.y[t] + q.z * b.z[t] + q.w * b.w[t];
            offer(out, k, -d.abs(), b.index[t], skip);
        }
    }

    /// [`Self::scan_run`], 8 samples at a time (same products and sums,
    /// no fused multiply-add); only lanes that beat the current `k`-th
    /// key are offered.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_run_avx512(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut t = o;
        while t < end {
            // The last block of a run loads only its real lanes.
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            // -|d|: set the sign bit.
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            let mut m = u32::from(_mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, _mm512_set1_pd(out.worst(k))));
            if m != 0 {
                let mut ks = [0.0f64; 8];
                _mm512_storeu_pd(ks.as_mut_ptr(), key);
                while m != 0 {
                    let lane = m.trailing_zeros() as usize;
                    offer(out, k, ks[lane], *b.index.get_unchecked(t + lane), skip);
                    m &= m - 1;
                }
            }
            t += 8;
        }
    }

    /// [`Self::scan_run_avx512`] for `k <= T::LEN` (16 or 32), with the
    /// running nearest held in registers for the whole run ([`RegTop`]:
    /// two or four vectors of keys and as many of indices, ascending by
    /// `(key, index)`). Each block of 8
    /// samples with a lane at or below the current `k`-th key is sorted by
    /// a bitonic network and merged into them (the smallest `LEN` of `LEN + 8`),
    /// without branches per sample: the same set and order as [`offer`]
    /// one at a time, since both keep the exact smallest `(key, index)`
    /// pairs (tested against the plain definition). Lanes not offered
    /// enter as `(+inf, u32::MAX)`, behind any real entry; entries past
    /// the `k`-th can never return to the first `k`, and are cleared at the
    /// end. (A per-sample insertion, which this replaces, formed a
    /// dependency chain of about 30 cycles per sample.)
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn scan_run_reg_avx512<T: RegTop>(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        debug_assert!((1..=T::LEN).contains(&k));
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut top = T::load(out);
        let inf = _mm512_set1_pd(f64::INFINITY);
        let none = _mm512_set1_epi64(i64::from(u32::MAX));
        let skipv = skip.map(|j| _mm512_set1_epi64(i64::from(j)));
        let mut t = o;
        while t < end {
            let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
            // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
            let ld = |c: &[f64]| _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t));
            let d = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                _mm512_mul_pd(qw, ld(&b.w)),
            );
            let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(d), sign));
            // The k-th key (+inf until k are held), broadcast.
            let worst = top.kth(k);
            let mut m = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(lanes, key, worst);
            if m != 0 {
                // SAFETY: as for the loads above (8 lanes of u32).
                let iv = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(_mm512_maskz_loadu_epi32(
                    u16::from(lanes),
                    b.index.as_ptr().add(t).cast(),
                )));
                if let Some(sv) = skipv {
                    m &= !_mm512_cmpeq_epi64_mask(iv, sv);
                }
                if m != 0 {
                    let (kv, iv) = (_mm512_mask_blend_pd(m, inf, key), _mm512_mask_blend_epi64(m, none, iv));
                    top = top.merge(kv, iv);
                }
            }
            t += 8;
        }
        top.store(out, k);
    }

    /// [`Self::scan_run`] on AVX2, 4 samples at a time (the same products
    /// and sums, no fused multiply-add); only lanes at or below the current
    /// `k`-th key are offered.
    ///
    /// # Safety
    /// AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn scan_run_avx2(&self, q: Quat, o: usize, end: usize, k: usize, skip: Option<u32>, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w));
        let sign = _mm256_set1_pd(-0.0);
        let mut t = o;
        while t < end {
            // SAFETY: t < end <= the samples' count, and the columns hold
            // BY_NODE_PAD >= 3 slots past it (lanes past `end` masked
            // below).
            let ld = |c: &[f64]| _mm256_loadu_pd(c.as_ptr().add(t));
            let d = _mm256_add_pd(
                _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(qx, ld(&b.x)), _mm256_mul_pd(qy, ld(&b.y))), _mm256_mul_pd(qz, ld(&b.z))),
                _mm256_mul_pd(qw, ld(&b.w)),
            );
            // -|d|: set the sign bit.
            let key = _mm256_or_pd(d, sign);
            let live = if end - t >= 4 { 0xF } else { (1u32 << (end - t)) - 1 };
            let mut m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(key, _mm256_set1_pd(out.worst(k)))) as u32 & live;
            if m != 0 {
                let mut ks = [0.0f64; 4];
                _mm256_storeu_pd(ks.as_mut_ptr(), key);
                while m != 0 {
                    let lane = m.trailing_zeros() as usize;
                    offer(out, k, ks[lane], *b.index.get_unchecked(t + lane), skip);
                    m &= m - 1;
                }
            }
            t += 4;
        }
    }

    /// [`Self::nearest_into`]'s box scan on AVX2: node masks from
    /// [`ball_mask_avx2`] (recomputed only when the `k`-th key changes)
    /// and runs from [`Self::scan_run_avx2`].
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn scan_box_avx2(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        if self.nodes.prune && self.params.reach >= TILE_REACH && self.tiles.layers > 1 {
            return self.scan_box_tiled_avx2(q, win, skip, out);
        }
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        let prune = self.nodes.prune;
        let mut cache = (f64::NAN, f64::NAN);
        self.visit_box(win, out, |out, base, c_lo, c_hi| {
            let first = base + c_lo;
            let count = c_hi - c_lo + 1;
            let all = if count >= 64 { u64::MAX } else { (1u64 << count) - 1 };
            let mut m = if out.len < k || count > 64 || !prune {
                all
            } else {
                let key = out.keys[k - 1];
                if key.to_bits() != cache.0.to_bits() {
                    cache = (key, mask_radius(qq, key));
                }
                // SAFETY: AVX2 (this function's); first + count <= nodes.
                if cache.1.is_finite() {
                    unsafe { ball_mask_avx2(&self.nodes, q, qq, first, count, cache.1) }
                } else {
                    all
                }
            };
            while m != 0 {
                let a = m.trailing_zeros() as usize;
                let len = (!(m >> a)).trailing_zeros() as usize;
                let (o, end) = (self.by_node.start[first + a], self.by_node.start[first + a + len]);
                // SAFETY: AVX2 (this function's).
                unsafe { self.scan_run_avx2(q, o, end, k, skip, out) };
                m = if a + len >= 64 { 0 } else { m & !(((1u64 << len) - 1) << a) };
            }
        });
    }

    /// The `k` candidates (samples of the winner's lattice neighbourhood)
    /// with the largest `|q.s|`, ties to the lower sample index, ascending
    /// by `(-|q.s|, index)`.
    fn nearest(&self, q: Quat, skip: Option<u32>) -> Nearest {
        self.nearest_from(q, self.som.winner(q, SignMode::Nearest).index as usize, skip)
    }

    /// [`Self::nearest`] with the winner of `q` known.
    fn nearest_from(&self, q: Quat, win: usize, skip: Option<u32>) -> Nearest {
        let mut out = Nearest::new();
        self.nearest_into(q, win, skip, &mut out);
        out
    }

    /// [`Self::nearest_from`] into `out` (reset first).
    fn nearest_into(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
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
    /// [`Self::far_seed_avx512`] for `k <= 32` (the far scan alone, hot,
    /// alternating in one process: 4.2 -> 3.2 us at 200,000 cone samples on
    /// 30 x 30, 1.1 -> 0.99 us at 20,000, 2.7 -> 2.2 us on the swing + twist
    /// probe with `k = 32`; about the same on the CMU arm model).
    fn nearest_far(&self, q: Quat, win: usize, seed: &[u32], pick: &mut FarPick) -> Nearest {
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

    /// Seeds `out` (fresh) for a far query's box scan: `k` placeholder
    /// entries (index [`SEED`]) at the key of a floor `L` on the `k`-th
    /// largest `|q.s|` of the candidates, from the winner's immediate
    /// neighbourhood (nodes within one lattice step, all in the reach box):
    /// per lane the largest (`k <= 8`), two largest (`k <= 16`) or four
    /// largest (`k <= 32`) `|q.s|`, with the box scan's key arithmetic, so
    /// that at least `k` distinct candidates are at or above their smallest.
    /// The scan then prunes nodes and merges blocks against that key from
    /// its start (far from the data every candidate is about as far, so
    /// its own `k`-th key tightens slowly, and most blocks it reads are
    /// merged), and the placeholders leave: each candidate at the floor
    /// ranks before them (lower index), and at least `k` are at or below
    /// it. The same `k` nearest in the same order. `out` is left fresh
    /// when the neighbourhood holds too few candidates for a floor.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn far_seed_avx512(&self, q: Quat, win: usize, out: &mut Nearest) {
        use std::arch::x86_64::*;
        let k = self.params.k.min(K_MAX);
        if k > 32 || k == 0 {
            return;
        }
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let near = self.params.reach.min(1);
        let span = |c: usize, n: usize| (c.saturating_sub(near), (c + near).min(n - 1));
        let (ca, cb) = span(c0, l.cols);
        let (ra, rb) = span(r0, l.rows);
        let (la, lb) = span(l0, l.layers);
        let b = &self.by_node;
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let none = _mm512_set1_pd(-1.0);
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        for li in la..=lb {
            for ri in ra..=rb {
                let base = (li * l.rows + ri) * l.cols;
                let (o, end) = (b.start[base + ca], b.start[base + cb + 1]);
                let mut t = o;
                while t < end {
                    let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
                    // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
                    let (x, y, z, w) = (
                        _mm512_maskz_loadu_pd(lanes, b.x.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.y.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.z.as_ptr().add(t)),
                        _mm512_maskz_loadu_pd(lanes, b.w.as_ptr().add(t)),
                    );
                    // The box scan's key arithmetic (`scan_run_reg_avx512`),
                    // as |q.s| (lanes past the run: -1).
                    let d = _mm512_add_pd(
                        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, x), _mm512_mul_pd(qy, y)), _mm512_mul_pd(qz, z)),
                        _mm512_mul_pd(qw, w),
                    );
                    let a = _mm512_mask_blend_pd(lanes, none, _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs)));
                    t4 = _mm512_max_pd(t4, _mm512_min_pd(t3, a));
                    t3 = _mm512_max_pd(t3, _mm512_min_pd(t2, a));
                    t2 = _mm512_max_pd(t2, _mm512_min_pd(t1, a));
                    t1 = _mm512_max_pd(t1, a);
                    t += 8;
                }
            }
        }
        let floor = _mm512_reduce_min_pd(if k <= 8 {
            t1
        } else if k <= 16 {
            t2
        } else {
            t4
        });
        // (-1: a lane saw too few candidates.)
        if floor >= 0.0 {
            let key = -floor;
            out.keys[..k].fill(key);
            out.index[..k].fill(SEED);
            out.len = k;
        }
    }

    /// [`Self::far_seed_avx512`] on AVX2 for `k <= 16`: the four largest
    /// `|q.s|` per lane (4 lanes, so sixteen distinct candidates), the same
    /// key arithmetic and placeholders.
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn far_seed_avx2(&self, q: Quat, win: usize, out: &mut Nearest) {
        use crate::simd::avx2::reduce_min;
        use std::arch::x86_64::*;
        let k = self.params.k.min(K_MAX);
        if k > 16 || k == 0 {
            return;
        }
        let l = self.som.lattice();
        let (r0, c0, l0) = l.coords(win);
        let near = self.params.reach.min(1);
        let span = |c: usize, n: usize| (c.saturating_sub(near), (c + near).min(n - 1));
        let (ca, cb) = span(c0, l.cols);
        let (ra, rb) = span(r0, l.rows);
        let (la, lb) = span(l0, l.layers);
        let b = &self.by_node;
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let none = _mm256_set1_pd(-1.0);
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        for li in la..=lb {
            for ri in ra..=rb {
                let base = (li * l.rows + ri) * l.cols;
                let (o, end) = (b.start[base + ca], b.start[base + cb + 1]);
                let mut t = o;
                while t < end {
                    let a = self.abs_dots_avx2(qv, t, end);
                    // Lanes past the run: -1.
                    let a = if end - t >= 4 { a } else { _mm256_blendv_pd(none, a, _mm256_castsi256_pd(tail_mask(end - t))) };
                    t4 = _mm256_max_pd(t4, _mm256_min_pd(t3, a));
                    t3 = _mm256_max_pd(t3, _mm256_min_pd(t2, a));
                    t2 = _mm256_max_pd(t2, _mm256_min_pd(t1, a));
                    t1 = _mm256_max_pd(t1, a);
                    t += 4;
                }
            }
        }
        let floor = reduce_min(if k <= 4 {
            t1
        } else if k <= 8 {
            t2
        } else if k <= 12 {
            t3
        } else {
            t4
        });
        // (-1: a lane saw too few candidates.)
        if floor >= 0.0 {
            out.keys[..k].fill(-floor);
            out.index[..k].fill(SEED);
            out.len = k;
        }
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
    /// The first floor of a far query's box scan into `out` (fresh): the
    /// neighbourhood's (`near`), the seed's, or the higher of the two, as
    /// `pick` says (and updates).
    ///
    /// # Safety
    /// `near`'s instruction set.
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

    /// [`Self::nearest_far`] with AVX-512, into `out` (fresh, from
    /// `Nearest::new`); `false` (and `out` untouched) when the box holds
    /// more than [`FAR_MAX`] slots.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn nearest_far_avx512(&self, q: Quat, win: usize, out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let l = self.som.lattice();
        let (r0, c0, _) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let (ra, rb) = (r0.saturating_sub(reach), (r0 + reach).min(l.rows - 1));
        let b = &self.by_node;
        let total: usize = (ra..=rb).map(|r| b.start[r * l.cols + cb + 1] - b.start[r * l.cols + ca]).sum();
        if total + 8 * (rb - ra + 1) > FAR_MAX {
            return false;
        }
        let k = self.params.k.min(K_MAX);
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let none = _mm512_set1_pd(-1.0);
        // Pass 1: |q.s| of every candidate (lanes past a row's run: -1),
        // stored in blocks of 8 with the indices, and the two largest per
        // lane.
        let mut dots = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut idx = std::mem::MaybeUninit::<[u32; FAR_MAX]>::uninit();
        let (dp, ip) = (dots.as_mut_ptr().cast::<f64>(), idx.as_mut_ptr().cast::<u32>());
        let (mut top1, mut top2) = (_mm512_set1_pd(-1.0), _mm512_set1_pd(-1.0));
        let mut n = 0;
        for r in ra..=rb {
            let (o, end) = (b.start[r * l.cols + ca], b.start[r * l.cols + cb + 1]);
            let mut t = o;
            while t < end {
                let lanes: u8 = if end - t >= 8 { 0xFF } else { (1u8 << (end - t)) - 1 };
                // SAFETY: masked-off lanes are not read; t + popcount(lanes) <= end.
                let ld = |c: &[f64]| unsafe { _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(t)) };
                // The box scan's key arithmetic (`scan_run_reg_avx512`).
                let d = _mm512_add_pd(
                    _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                    _mm512_mul_pd(qw, ld(&b.w)),
                );
                let a = _mm512_mask_blend_pd(lanes, none, _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs)));
                // SAFETY: n + 8 <= FAR_MAX (checked above: each row adds
                // at most its run and 7 lanes of padding).
                unsafe {
                    _mm512_storeu_pd(dp.add(n), a);
                    _mm256_storeu_si256(
                        ip.add(n).cast(),
                        _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(u16::from(lanes), b.index.as_ptr().add(t).cast())),
                    );
                }
                top2 = _mm512_max_pd(top2, _mm512_min_pd(top1, a));
                top1 = _mm512_max_pd(top1, a);
                n += 8;
                t += 8;
            }
        }
        // L: the smallest of the sixteen (-1 when a lane saw fewer than
        // two candidates: then every candidate passes).
        let floor = _mm512_set1_pd(_mm512_reduce_min_pd(top2));
        // Pass 2: the candidates at or above L, packed, then merged.
        let mut keys = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut kidx = std::mem::MaybeUninit::<[u64; FAR_MAX]>::uninit();
        let (kp, kip) = (keys.as_mut_ptr().cast::<f64>(), kidx.as_mut_ptr().cast::<u64>());
        let sign = _mm512_set1_epi64(i64::MIN);
        let mut m = 0;
        let mut t = 0;
        while t < n {
            // SAFETY: t + 8 <= n <= FAR_MAX, all written in pass 1.
            let a = unsafe { _mm512_loadu_pd(dp.add(t)) };
            let pass = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, floor) & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, _mm512_setzero_pd());
            if pass != 0 {
                let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(a), sign));
                // SAFETY: as above; m + popcount(pass) <= t + 8 <= FAR_MAX.
                unsafe {
                    let iv = _mm512_cvtepu32_epi64(_mm256_loadu_si256(ip.add(t).cast()));
                    _mm512_mask_compressstoreu_pd(kp.add(m).cast(), pass, key);
                    _mm512_mask_compressstoreu_epi64(kip.add(m).cast(), pass, iv);
                }
                m += pass.count_ones() as usize;
            }
            t += 8;
        }
        // SAFETY: the first m pairs were written above.
        unsafe { merge_packed16(kp, kip, m, k, out) };
        true
    }

    /// [`Self::nearest_far_avx512`] from `seed`, any `k` distinct
    /// candidates of `q` (in practice the `k` nearest of the previous far
    /// query of a Morton-ordered batch, which are usually `q`'s too): the
    /// smallest `|q.s|` among them, `L`, bounds the `k`-th largest of all
    /// candidates from below, so only the nodes whose balls come within
    /// the chord of `L` (the box scan's node test, `ball_mask_avx512`) can
    /// hold one of the `k` nearest, and of their samples only those at or
    /// above `L` are merged (the same keys). About 5 of the box's 40-80
    /// nodes pass on the benchmark's far cone queries. The same `k` nearest
    /// in the same order. `false` (nothing done) when `seed` is not `k`
    /// candidates or the box is too large.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn nearest_far_seeded_avx512(&self, q: Quat, win: usize, seed: &[u32], out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let Some(FarSeed { floor, qq, t, rows: (ra, rb), cols: (ca, cb) }) = self.far_seed_floor(q, win, seed) else {
            return false;
        };
        let (k, l, b) = (self.params.k.min(K_MAX), self.som.lattice(), &self.by_node);
        let (qx, qy, qz, qw) = (_mm512_set1_pd(q.x), _mm512_set1_pd(q.y), _mm512_set1_pd(q.z), _mm512_set1_pd(q.w));
        let abs = _mm512_set1_epi64(i64::MAX);
        let sign = _mm512_set1_epi64(i64::MIN);
        let (floor_v, zero) = (_mm512_set1_pd(floor), _mm512_setzero_pd());
        let mut keys = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut kidx = std::mem::MaybeUninit::<[u64; FAR_MAX]>::uninit();
        let (kp, kip) = (keys.as_mut_ptr().cast::<f64>(), kidx.as_mut_ptr().cast::<u64>());
        let mut m = 0;
        for r in ra..=rb {
            let first = r * l.cols + ca;
            let mut nodes = ball_mask_avx512(&self.nodes, q, qq, first, cb - ca + 1, t);
            while nodes != 0 {
                let nd = first + nodes.trailing_zeros() as usize;
                nodes &= nodes - 1;
                let (mut o, end) = (b.start[nd], b.start[nd + 1]);
                while o < end {
                    let lanes: u8 = if end - o >= 8 { 0xFF } else { (1u8 << (end - o)) - 1 };
                    // SAFETY: masked-off lanes are not read; o + popcount(lanes) <= end.
                    let ld = |c: &[f64]| unsafe { _mm512_maskz_loadu_pd(lanes, c.as_ptr().add(o)) };
                    let d = _mm512_add_pd(
                        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(qx, ld(&b.x)), _mm512_mul_pd(qy, ld(&b.y))), _mm512_mul_pd(qz, ld(&b.z))),
                        _mm512_mul_pd(qw, ld(&b.w)),
                    );
                    let a = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(d), abs));
                    let pass = lanes & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, floor_v) & _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, zero);
                    if pass != 0 {
                        let key = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(a), sign));
                        // SAFETY: masked lanes only; m + popcount(pass) <=
                        // the box's samples <= FAR_MAX (checked above).
                        unsafe {
                            let iv = _mm512_cvtepu32_epi64(_mm256_maskz_loadu_epi32(lanes, b.index.as_ptr().add(o).cast()));
                            _mm512_mask_compressstoreu_pd(kp.add(m).cast(), pass, key);
                            _mm512_mask_compressstoreu_epi64(kip.add(m).cast(), pass, iv);
                        }
                        m += pass.count_ones() as usize;
                    }
                    o += 8;
                }
            }
        }
        // SAFETY: the first m pairs were written above.
        unsafe { merge_packed16(kp, kip, m, k, out) };
        true
    }

    /// `|q.s|` of samples `o..o + 4` (by node), with the box scan's key
    /// arithmetic; lanes at or past `end` hold whatever follows (the next
    /// node's samples or NaN padding): callers mask them.
    ///
    /// # Safety
    /// AVX2; `o < end <=` the samples' count.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn abs_dots_avx2(&self, q: [std::arch::x86_64::__m256d; 4], o: usize, end: usize) -> std::arch::x86_64::__m256d {
        use std::arch::x86_64::*;
        let b = &self.by_node;
        debug_assert!(o < end && end + BY_NODE_PAD <= b.x.len());
        // SAFETY: o < end <= the samples' count, and the columns hold
        // BY_NODE_PAD >= 3 slots past it.
        let ld = |c: &[f64]| _mm256_loadu_pd(c.as_ptr().add(o));
        let d = _mm256_add_pd(
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(q[0], ld(&b.x)), _mm256_mul_pd(q[1], ld(&b.y))), _mm256_mul_pd(q[2], ld(&b.z))),
            _mm256_mul_pd(q[3], ld(&b.w)),
        );
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), d)
    }

    /// [`Self::nearest_far_seeded_avx512`] on AVX2: the same floor, node
    /// test and keys; the samples at or above the floor are offered one by
    /// one ([`offer`]) instead of merged in blocks. The same `k` nearest in
    /// the same order; `false` (nothing done) where that one declines.
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn nearest_far_seeded_avx2(&self, q: Quat, win: usize, seed: &[u32], out: &mut Nearest) -> bool {
        use std::arch::x86_64::*;
        let Some(FarSeed { floor, qq, t, rows: (ra, rb), cols: (ca, cb) }) = self.far_seed_floor(q, win, seed) else {
            return false;
        };
        let (k, l, b) = (self.params.k.min(K_MAX), self.som.lattice(), &self.by_node);
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let (floor_v, zero) = (_mm256_set1_pd(floor), _mm256_setzero_pd());
        for r in ra..=rb {
            let first = r * l.cols + ca;
            let mut nodes = ball_mask_avx2(&self.nodes, q, qq, first, cb - ca + 1, t);
            while nodes != 0 {
                let nd = first + nodes.trailing_zeros() as usize;
                nodes &= nodes - 1;
                let (mut o, end) = (b.start[nd], b.start[nd + 1]);
                while o < end {
                    let a = self.abs_dots_avx2(qv, o, end);
                    let live = if end - o >= 4 { 0xF } else { (1u32 << (end - o)) - 1 };
                    let ge = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(a, floor_v), _mm256_cmp_pd::<_CMP_GE_OQ>(a, zero));
                    let mut pass = _mm256_movemask_pd(ge) as u32 & live;
                    if pass != 0 {
                        let mut av = [0.0f64; 4];
                        _mm256_storeu_pd(av.as_mut_ptr(), a);
                        while pass != 0 {
                            let lane = pass.trailing_zeros() as usize;
                            offer(out, k, -av[lane], b.index[o + lane], None);
                            pass &= pass - 1;
                        }
                    }
                    o += 4;
                }
            }
        }
        true
    }

    /// [`Self::nearest_far_avx512`] on AVX2: pass 1 keeps the four largest
    /// `|q.s|` per lane (sixteen distinct candidates, so their smallest is
    /// a floor on the `k`-th largest for `k <= 16`), pass 2 offers the
    /// candidates at or above it ([`offer`]). The same `k` nearest in the same order;
    /// `false` (`out` untouched) when the box holds more than [`FAR_MAX`]
    /// slots.
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn nearest_far_avx2(&self, q: Quat, win: usize, out: &mut Nearest) -> bool {
        use crate::simd::avx2::reduce_min;
        use std::arch::x86_64::*;
        let l = self.som.lattice();
        let (r0, c0, _) = l.coords(win);
        let reach = self.params.reach;
        let (ca, cb) = (c0.saturating_sub(reach), (c0 + reach).min(l.cols - 1));
        let (ra, rb) = (r0.saturating_sub(reach), (r0 + reach).min(l.rows - 1));
        let b = &self.by_node;
        let total: usize = (ra..=rb).map(|r| b.start[r * l.cols + cb + 1] - b.start[r * l.cols + ca]).sum();
        if total + 4 * (rb - ra + 1) > FAR_MAX {
            return false;
        }
        let k = self.params.k.min(K_MAX);
        let qv = [_mm256_set1_pd(q.x), _mm256_set1_pd(q.y), _mm256_set1_pd(q.z), _mm256_set1_pd(q.w)];
        let none = _mm256_set1_pd(-1.0);
        let mut dots = std::mem::MaybeUninit::<[f64; FAR_MAX]>::uninit();
        let mut idx = std::mem::MaybeUninit::<[u32; FAR_MAX]>::uninit();
        let (dp, ip) = (dots.as_mut_ptr().cast::<f64>(), idx.as_mut_ptr().cast::<u32>());
        let (mut t1, mut t2, mut t3, mut t4) = (none, none, none, none);
        let mut n = 0;
        for r in ra..=rb {
            let (o, end) = (b.start[r * l.cols + ca], b.start[r * l.cols + cb + 1]);
            let mut t = o;
            while t < end {
                let live = end - t;
                let a = self.abs_dots_avx2(qv, t, end);
                // Lanes past the run: -1.
                let a = if live >= 4 { a } else { _mm256_blendv_pd(none, a, _mm256_castsi256_pd(tail_mask(live))) };
                // n + 4 <= FAR_MAX (checked above: each row adds at most
                // its run and 3 lanes of padding).
                _mm256_storeu_pd(dp.add(n), a);
                for lane in 0..4 {
                    // Padding lanes (|q.s| = -1, never offered) get any index.
                    *ip.add(n + lane) = if lane < live { b.index[t + lane] } else { u32::MAX };
                }
                t4 = _mm256_max_pd(t4, _mm256_min_pd(t3, a));
                t3 = _mm256_max_pd(t3, _mm256_min_pd(t2, a));
                t2 = _mm256_max_pd(t2, _mm256_min_pd(t1, a));
                t1 = _mm256_max_pd(t1, a);
                n += 4;
                t += 4;
            }
        }
        // L: the smallest of the sixteen (-1 when a lane saw fewer than
        // four: then every candidate passes).
        let floor = reduce_min(t4);
        for t in 0..n {
            // SAFETY: slots below n were written in pass 1.
            let a = *dp.add(t);
            if a >= floor && a >= 0.0 {
                offer(out, k, -a, *ip.add(t), None);
            }
        }
        true
    }

    /// [`Self::nearest_from`] with AVX-512 throughout, so that the node
    /// masks and the sample scans inline into one loop over the rows; the
    /// mask radius `T` is recomputed only when the `k`-th key changes.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn scan_box_avx512(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        if self.nodes.prune && self.params.reach >= TILE_REACH && self.tiles.layers > 1 {
            return self.scan_box_tiled_avx512(q, win, skip, out);
        }
        let k = self.params.k.min(K_MAX);
        let qq = q.norm_squared();
        let prune = self.nodes.prune;
        let mut cache = (f64::NAN, f64::NAN);
        self.visit_box(win, out, |out, base, c_lo, c_hi| {
            let first = base + c_lo;
            let count = c_hi - c_lo + 1;
            let all = if count >= 64 { u64::MAX } else { (1u64 << count) - 1 };
            let mut m = if out.len < k || count > 64 || !prune {
                all
            } else {
                let key = out.keys[k - 1];
                if key.to_bits() != cache.0.to_bits() {
                    cache = (key, mask_radius(qq, key));
                }
                // SAFETY: AVX-512F (this function's); first + count <= nodes.
                if cache.1.is_finite() {
                    unsafe { self.scan_mask_avx512(q, qq, first, count, cache.1) }
                } else {
                    all
                }
            };
            while m != 0 {
                let a = m.trailing_zeros() as usize;
                let len = (!(m >> a)).trailing_zeros() as usize;
                let (o, end) = (self.by_node.start[first + a], self.by_node.start[first + a + len]);
                // SAFETY: AVX-512F (this function's).
                unsafe {
                    if k <= 16 {
                        self.scan_run_reg_avx512::<Top16>(q, o, end, k, skip, out);
                    } else if k <= 32 {
                        self.scan_run_reg_avx512::<Regs32>(q, o, end, k, skip, out);
                    } else {
                        self.scan_run_avx512(q, o, end, k, skip, out);
                    }
                }
                m = if a + len >= 64 { 0 } else { m & !(((1u64 << len) - 1) << a) };
            }
        });
    }

    /// [`Self::scan_box_avx512`] through the [`Tiles`]: the winner's
    /// immediate neighbourhood first (rows, no pruning needed), then each
    /// layer of blocks overlapping the reach box is tested at once against
    /// the running `k`-th chord, and only the nodes of the blocks that pass
    /// (within the box, outside the neighbourhood already seen) are tested
    /// and scanned. A block's ball covers its nodes' balls, so the set
    /// found is the same.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn scan_box_tiled_avx512(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        let k = self.params.k.min(K_MAX);
        if k <= 16 {
            let mut acc = Packed::<Top16>::new(out);
            self.scan_box_tiled_with(q, win, skip, &mut acc);
            acc.finish(out, k);
        } else if k <= 32 {
            let mut acc = Packed::<Regs32>::new(out);
            self.scan_box_tiled_with(q, win, skip, &mut acc);
            acc.finish(out, k);
        } else {
            self.scan_box_tiled_with(q, win, skip, out);
        }
    }

    /// [`Self::scan_box_tiled_avx512`] into any [`Running`] nearest.
    ///
    /// # Safety
    /// AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn scan_box_tiled_with<A: Running>(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut A) {
        // SAFETY: AVX-512F (this function's).
        self.scan_box_tiled_by(q, win, skip, out, |nb, q, qq, first, count, t| unsafe { ball_mask_avx512(nb, q, qq, first, count, t) });
    }

    /// [`Self::scan_box_tiled_avx512`] on AVX2: the same blocks, masks
    /// ([`ball_mask_avx2`]) and nodes, runs offered by
    /// [`Self::scan_run_avx2`].
    ///
    /// # Safety
    /// AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn scan_box_tiled_avx2(&self, q: Quat, win: usize, skip: Option<u32>, out: &mut Nearest) {
        let mut run = Avx2Run(out);
        // SAFETY: AVX2 and FMA (this function's).
        self.scan_box_tiled_by(q, win, skip, &mut run, |nb, q, qq, first, count, t| unsafe { ball_mask_avx2(nb, q, qq, first, count, t) });
    }

    /// The tiled box scan with the block masks of `mask` (inlined into
    /// the callers above, so compiled for their instruction sets).
    ///
    /// # Safety
    /// The instruction set of `A` and of `mask`.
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

    /// The tangent-space offset from `q` to its local hull (zero inside).
    /// It is at least `nearest - locality` long (then pointing at the
    /// nearest sample): a query farther than the data's local scale from
    /// every sample is outside, whatever the hull of distant samples says.
    fn hull_offset(&self, q: Quat) -> Option<Vec3> {
        self.hull_offset_of(q, &self.nearest(q, None))
    }

    fn hull_offset_of(&self, q: Quat, near: &Nearest) -> Option<Vec3> {
        self.hull_offset_corral(q, near).map(|r| r.0)
    }

    /// [`Self::hull_offset_of`] and the samples that give it: the corral
    /// of the nearest hull point (sample indices, the first `m`), or the
    /// nearest sample alone when the floor decides.
    fn hull_offset_corral(&self, q: Quat, near: &Nearest) -> Option<(Vec3, [u32; CORRAL], usize)> {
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
    fn corral_proves_valid(&self, y: Quat, near: &Nearest, corral: &[u32]) -> bool {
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
    fn nearest_within(&self, y: Quat, p: u32) -> f64 {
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
    fn corral_alone_proves_valid(&self, y: Quat, p: u32, corral: &[u32]) -> Option<bool> {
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
    fn among_nearest_counted(&self, y: Quat, p: u32, j: u32) -> bool {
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
    fn list_proves_valid(&self, q: Quat, win: Option<usize>, p: u32, hint: &mut Hint) -> bool {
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
        matches!(self.test(q, &mut Hint::default()), Test::Valid)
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
    fn test(&self, q: Quat, hint: &mut Hint) -> Test {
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

    /// [`Self::correct`] with a [`Self::test`] hint.
    fn correct_hinted(&self, q: Quat, hint: &mut Hint) -> Quat {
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

    /// `c` at every vector level this CPU has, lowest (portable) first.
    fn at_every_level(c: &LearnedConstraint) -> Vec<LearnedConstraint> {
        Level::available()
            .into_iter()
            .map(|l| {
                let mut v = c.clone();
                v.simd = l;
                v
            })
            .collect()
    }

    fn cone_data(n: usize, max: f64) -> Vec<Quat> {
        crate::synthetic::spiral_cap(n, max)
    }

    #[test]
    fn atan2_pos_matches_libm() {
        // Every argument range (the three reductions and their borders),
        // tiny and huge ratios, the axes; within 2 ulps of libm's atan2.
        let mut worst = 0.0f64;
        let mut seed = 5u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pairs: Vec<(f64, f64)> = (0..200_000)
            .map(|i| {
                let t = (next() * 4.0 - 2.0) * [1.0, 3.0, 8.0, 16.0][i % 4];
                (10f64.powf(t), 1.0)
            })
            .collect();
        for r in [0.66f64, 2.414_213_562_373_095, 1.0, 1e-300, 1e300] {
            for d in -3i64..=3 {
                pairs.push((f64::from_bits(r.to_bits().wrapping_add(d as u64)), 1.0));
            }
        }
        pairs.extend([(0.0, 1.0), (1.0, 0.0), (3.0, 0.0), (0.0, 2.0), (1e-320, 1.0), (1.0, 1e-320)]);
        for &(y, x) in &pairs {
            let (got, want) = (atan2_pos(y, x), y.atan2(x));
            let ulps = (got - want).abs() / (want.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
            worst = worst.max(ulps);
            assert!(ulps <= 2.0, "atan2_pos({y:e}, {x:e}) = {got:e}, libm {want:e}");
        }
        // (Measured: 1.0 ulp at worst.)
        assert!(worst > 0.0);
        // The AVX2 version, lane by lane, bit for bit (the pairs also with
        // x != 1, four lanes of different pairs at once).
        #[cfg(target_arch = "x86_64")]
        if Level::Avx2.supported() {
            use std::arch::x86_64::*;
            let scaled: Vec<(f64, f64)> = pairs.iter().map(|&(y, x)| (y * 0.37, x * 0.37 + 0.25)).collect();
            for chunk in pairs.chunks(4).chain(scaled.chunks(4)) {
                let mut ys = [1.0f64; 4];
                let mut xs = [1.0f64; 4];
                for (l, &(y, x)) in chunk.iter().enumerate() {
                    (ys[l], xs[l]) = (y, x);
                }
                let mut got = [0.0f64; 4];
                // SAFETY: AVX2 was detected just above.
                unsafe { _mm256_storeu_pd(got.as_mut_ptr(), atan2_pos_avx2(_mm256_loadu_pd(ys.as_ptr()), _mm256_loadu_pd(xs.as_ptr()))) };
                for l in 0..4 {
                    assert_eq!(got[l].to_bits(), atan2_pos(ys[l], xs[l]).to_bits(), "lane {l}: atan2_pos_avx2({:e}, {:e})", ys[l], xs[l]);
                }
            }
        }
    }

    #[test]
    fn batched_tangents_are_the_tangent_bit_for_bit() {
        // The vector (gathered) and the portable batch, for 1 to 40
        // neighbours (tails of the 8-lane blocks), tangents and norms.
        let data = cone_data(1500, 1.0);
        let mut seen = 0;
        for k in [16, 3, 40] {
            let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(12, 12));
            let variants = at_every_level(&c);
            for q in random_quats(300, 17).into_iter().chain(data.iter().step_by(37).copied()) {
                let near = c.nearest(q, None);
                let want: Vec<Vec3> = c.local(&near).map(|j| tangent(q, c.samples[j as usize])).collect();
                for c in &variants {
                    let mut buf = [Vec3::default(); K_MAX];
                    let n = c.tangents_into(q, &near, &mut buf);
                    assert_eq!(n, want.len());
                    let idx: Vec<u32> = c.local(&near).collect();
                    let (mut t, mut norms) = ([Vec3::default(); K_MAX], [0.0; K_MAX]);
                    c.tangents_norms(q, &idx, &mut t, &mut norms);
                    for ((a, b), (t, &m)) in buf[..n].iter().zip(&want).zip(t.iter().zip(&norms)) {
                        assert_eq!([a.x, a.y, a.z].map(f64::to_bits), [b.x, b.y, b.z].map(f64::to_bits), "simd {:?}", c.simd);
                        assert_eq!([t.x, t.y, t.z, m].map(f64::to_bits), [b.x, b.y, b.z, b.norm()].map(f64::to_bits));
                    }
                    // The inside test's vector parts, as the product gives them.
                    let mut parts = [Vec3::default(); K_MAX];
                    c.vector_parts(q, &idx, &mut parts);
                    for (v, &j) in parts.iter().zip(&idx) {
                        let r = q.conjugate() * c.samples[j as usize];
                        let want = if r.w < 0.0 { -r.vector() } else { r.vector() };
                        assert_eq!([v.x, v.y, v.z].map(f64::to_bits), [want.x, want.y, want.z].map(f64::to_bits), "simd {:?}", c.simd);
                    }
                    seen += n;
                }
            }
        }
        let c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
        // A query on a sample: its own tangent is exactly zero.
        let q = data[10];
        let near = c.nearest(q, None);
        let mut buf = [Vec3::default(); K_MAX];
        let n = c.tangents_into(q, &near, &mut buf);
        assert!(buf[..n].iter().any(|v| [v.x, v.y, v.z].map(f64::to_bits) == [0; 3]));
        assert!(seen > 3000, "{seen}");
    }

    #[test]
    fn local_samples_are_those_within_locality_of_the_nearest() {
        let data = cone_data(1500, 1.0);
        let mut c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
        assert!(c.half_locality.is_some() && c.locality > 0.0);
        let (mut kept, mut dropped) = (0, 0);
        // The fitted locality, and smaller ones that leave more out.
        let fitted_locality = c.locality;
        for (q, scale) in
            random_quats(400, 23).into_iter().chain(data.iter().step_by(29).copied()).flat_map(|q| [(q, 1.0), (q, 0.25), (q, 0.05)])
        {
            c.locality = fitted_locality * scale;
            let half = c.locality / 2.0;
            c.half_locality = Some((half.cos(), half.sin()));
            let near = c.nearest(q, None);
            let local: Vec<u32> = c.local(&near).collect();
            let first = q.angle_to(c.samples[near.index[0] as usize]);
            for &j in &near.index[..near.len] {
                let a = q.angle_to(c.samples[j as usize]);
                if (a - (first + c.locality)).abs() > 1e-9 {
                    assert_eq!(local.contains(&j), a <= first + c.locality, "angle {a} nearest {first}");
                    if local.contains(&j) {
                        kept += 1
                    } else {
                        dropped += 1
                    }
                }
            }
        }
        assert!(kept > 1000 && dropped > 100, "{kept} {dropped}");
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
        assert!(
            (c.signed_distance(centre) + 1.2).abs() < 0.1,
            "centre {} boundary {}",
            c.signed_distance(centre),
            c.boundary_samples().len()
        );
    }

    /// Random unit quaternions (normalised 4-D points from an LCG).
    fn random_quats(n: usize, seed: u64) -> Vec<Quat> {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        (0..n).filter_map(|_| Quat::from_xyzw(next(), next(), next(), next()).try_normalize().ok()).collect()
    }

    fn fitted(params: LearnedParams, data: &[Quat], lattice: Lattice) -> LearnedConstraint {
        let sp = SomParams { lattice, ..SomParams::default() };
        let (som, summary) = train(&sp, data, 3, &mut |_| true).unwrap();
        LearnedConstraint::new(som, data.to_vec(), &summary.winners, params).unwrap()
    }

    /// The plain definition of the k nearest: every candidate's key, sorted
    /// by (key, index), the first k.
    fn nearest_reference(c: &LearnedConstraint, q: Quat, skip: Option<u32>) -> Vec<(u64, u32)> {
        let mut all: Vec<(f64, u32)> =
            c.candidates(q).into_iter().filter(|&j| Some(j) != skip).map(|j| (-q.dot(c.samples[j as usize]).abs(), j)).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(c.params.k);
        all.into_iter().map(|(k, j)| (k.to_bits(), j)).collect()
    }

    #[test]
    fn every_level_builds_the_same_constraint() {
        // The whole built state (lists, tiles, balls, h, locality, the
        // boundary samples), bit for bit: `{:?}` prints every f64 exactly.
        let flat = cone_data(1200, 1.1);
        let twisted: Vec<Quat> = cone_data(1200, 1.0)
            .into_iter()
            .enumerate()
            .map(|(i, q)| q * Quat::from_axis_angle(Vec3::X, 1.2 * ((i as f64 * 0.618_033_988_749_895).fract() - 0.5)))
            .collect();
        for (data, lattice, k) in [(flat, Lattice::grid(12, 12), 16), (twisted, Lattice::cube(6, 6, 4), 32)] {
            let sp = SomParams { lattice, ..SomParams::default() };
            let (som, summary) = train(&sp, &data, 3, &mut |_| true).unwrap();
            let params = LearnedParams { k, ..LearnedParams::default() };
            let build = |l: Level| {
                let c = LearnedConstraint::new_at_level(som.clone(), data.clone(), &summary.winners, params, l).unwrap();
                assert_eq!(c.simd_level(), l);
                format!("{:?}", c.with_simd_level(Level::Portable))
            };
            let want = build(Level::Portable);
            for l in Level::available() {
                assert!(build(l) == want, "{lattice:?}: the {} build differs from the portable one", l.name());
            }
        }
    }

    #[test]
    fn h_and_locality_follow_their_definitions() {
        // The plain definitions over every candidate's angle: h is the
        // median nearest-other angle, locality the 95th percentile of the
        // k-th; on 2-D and 3-D lattices, with duplicated samples.
        let mut data = cone_data(900, 1.1);
        data.extend_from_within(0..40);
        for (lattice, k) in [(Lattice::grid(9, 9), 16), (Lattice::cube(4, 4, 3), 24)] {
            let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, lattice);
            let (mut nn, mut kth) = (Vec::new(), Vec::new());
            for (i, &x) in data.iter().enumerate() {
                let mut d: Vec<f64> =
                    c.candidates(x).into_iter().filter(|&j| j as usize != i).map(|j| x.angle_to(data[j as usize])).collect();
                d.sort_by(f64::total_cmp);
                nn.push(d[0]);
                kth.push(d[k.min(d.len()) - 1]);
            }
            nn.sort_by(f64::total_cmp);
            kth.sort_by(f64::total_cmp);
            let (h, loc) = (nn[nn.len() / 2], kth[kth.len() * 95 / 100]);
            assert!((c.h() - h).abs() <= 1e-12 * h, "{lattice:?}: h {} against {h}", c.h());
            assert!((c.locality() - loc).abs() <= 1e-12 * loc, "{lattice:?}: locality {} against {loc}", c.locality());
        }
    }

    #[test]
    fn batches_answer_as_single_queries_whatever_the_hints() {
        // 12,000 queries (Morton-ordered in batches, each task's hint passed
        // from query to query), in random order and already in order (the
        // hint then follows the input), near the data and anywhere: the
        // same validity and corrections, bit for bit, as one at a time
        // (which use no hint).
        // On a 2-D lattice (twist-free data) and a 3-D one (data with
        // twist: the tiled box scan, whose far queries are seeded by the
        // previous far query's nearest), at every vector level.
        let flat = cone_data(3000, 1.0);
        let twisted: Vec<Quat> = cone_data(3000, 1.0)
            .into_iter()
            .enumerate()
            .map(|(i, q)| q * Quat::from_axis_angle(Vec3::X, 1.2 * ((i as f64 * 0.618_033_988_749_895).fract() - 0.5)))
            .collect();
        for (data, lattice) in [(flat, Lattice::grid(16, 16)), (twisted, Lattice::cube(8, 8, 6))] {
            let fit = fitted(LearnedParams::default(), &data, lattice);
            let mut qs = random_quats(6000, 61);
            qs.extend(random_quats(6000, 62).iter().zip(data.iter().cycle()).map(|(r, &s)| {
                let d = s.rotate(Vec3::X);
                let swing = Quat::shortest_arc(Vec3::X, (d + Vec3::new(r.x, r.y, r.z).scale(2.0 * fit.h)).try_normalize().unwrap());
                // (The sample's twist kept: near the data.)
                swing * Quat::shortest_arc(Vec3::X, d).conjugate() * s
            }));
            let mut sorted = qs.clone();
            sorted.sort_by_key(crate::batch::morton_key);
            for c in at_every_level(&fit) {
                for set in [&qs, &sorted] {
                    let valid: Vec<bool> = set.iter().map(|&q| c.is_valid(q)).collect();
                    assert!(valid.iter().filter(|&&v| v).count() > 2000, "{lattice:?}");
                    assert_eq!(c.is_valid_all(set), valid);
                    let bits = |q: Quat| q.to_array().map(f64::to_bits);
                    let fixed: Vec<[u64; 4]> = set.iter().map(|&q| bits(c.correct(q))).collect();
                    assert_eq!(c.correct_all(set).into_iter().map(bits).collect::<Vec<_>>(), fixed, "{lattice:?} {:?}", c.simd);
                }
            }
        }
    }

    #[test]
    fn lists_are_built_for_large_sets_and_hold_the_nearest() {
        // 30,000 samples (past the brute-force build's old limit of 20,000)
        // on a 12 x 12 map, about 200 per node: the first box is the
        // sample's own node, the rest comes through the node balls.
        let data = cone_data(30_000, 1.2);
        let sp = SomParams { lattice: Lattice::grid(12, 12), max_epochs: 40, ..SomParams::default() };
        let (som, summary) = train(&sp, &data, 3, &mut |_| true).unwrap();
        let c = LearnedConstraint::new(som, data.clone(), &summary.winners, LearnedParams::default()).unwrap();
        let len = c.lists.len;
        assert_eq!(len, LIST_LEN);
        assert_eq!(len, list_len(16, data.len()));
        for i in (0..data.len()).step_by(997) {
            let mut all: Vec<(f64, u32)> = (0..data.len()).filter(|&j| j != i).map(|j| (-data[i].dot(data[j]).abs(), j as u32)).collect();
            all.select_nth_unstable_by(len, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let mut want: Vec<(f64, u32)> = all[..len].to_vec();
            want.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want: Vec<u32> = want.iter().map(|p| p.1).collect();
            assert_eq!(&c.lists.index[i * len..(i + 1) * len], &want[..], "sample {i}");
        }
    }

    #[test]
    fn list_length_follows_k_within_the_memory_bound() {
        assert_eq!(list_len(16, 5000), 64);
        assert_eq!(list_len(8, 5000), 64);
        assert_eq!(list_len(32, 5000), 128);
        assert_eq!(list_len(64, 5000), 256);
        assert_eq!(list_len(32, 100), 99);
        assert_eq!(list_len(32, 1), 0);
        // At most LIST_SAMPLES * LIST_LEN entries, never under 64 each.
        assert_eq!(list_len(32, LIST_SAMPLES), 64);
        assert_eq!(list_len(32, LIST_SAMPLES / 2), 128);
        let n = LIST_SAMPLES * 2 / 3;
        assert_eq!(list_len(32, n), LIST_SAMPLES * LIST_LEN / n);
        assert!(n * list_len(32, n) <= LIST_SAMPLES * LIST_LEN);
    }

    #[test]
    fn lists_hold_each_samples_nearest_with_chords_rounded_down() {
        // (Lists are built node by node, pruned by the node balls: on a 2-D
        // and a 3-D lattice, with duplicate samples (ties), and on a map
        // whose first box is the whole lattice.)
        let mut cone = cone_data(700, 1.1);
        cone.extend_from_within(0..50);
        let mut twist = random_quats(900, 5);
        for q in &mut twist {
            if q.w < 0.0 {
                *q = -*q;
            }
        }
        // (k = 32: lists of 4 k = 128 entries.)
        for (data, lattice, k) in [
            (cone.clone(), Lattice::grid(8, 8), 16),
            (twist.clone(), Lattice::cube(4, 4, 4), 16),
            (twist, Lattice::cube(4, 4, 4), 32),
            (cone[..100].to_vec(), Lattice::grid(2, 2), 16),
        ] {
            let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, lattice);
            let len = c.lists.len;
            assert_eq!(len, LIST_LEN.max(4 * k).min(data.len() - 1));
            for i in 0..data.len() {
                let (idx, rad) = (&c.lists.index[i * len..(i + 1) * len], &c.lists.chord[i * len..(i + 1) * len]);
                // The plain definition: every other sample by (key, index).
                let mut all: Vec<(f64, u32)> =
                    (0..data.len()).filter(|&j| j != i).map(|j| (-data[i].dot(data[j]).abs(), j as u32)).collect();
                all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let want: Vec<u32> = all[..len].iter().map(|p| p.1).collect();
                assert_eq!(idx, &want[..], "sample {i}");
                // The portable construction agrees.
                assert_eq!(c.list_of_plain(i, len), (idx.to_vec(), rad.to_vec()));
                // Chords are lower bounds, ascending; the rest lie beyond the last.
                for (t, &j) in idx.iter().enumerate() {
                    let x = data[j as usize];
                    let exact = sign_free_dist2(data[i], x).sqrt();
                    assert!(f64::from(rad[t]) <= exact && exact - f64::from(rad[t]) < 1e-6, "sample {i} entry {t}");
                    assert!(t == 0 || rad[t - 1] <= rad[t]);
                }
                let beyond = all[len..].iter().map(|p| sign_free_dist2(data[i], data[p.1 as usize]).sqrt());
                assert!(beyond.fold(f64::INFINITY, f64::min) >= f64::from(rad[len - 1]));
            }
        }
    }

    #[test]
    fn list_search_matches_the_box_scan_or_declines() {
        // Duplicated samples (ties), 2-D and 3-D lattices, k on both sides
        // of the register version, reaches that keep lists inside the box
        // and that do not (the per-sample candidate test), queries near a
        // sample (either sign) with that sample and others as the pivot.
        let mut data = cone_data(1500, 1.1);
        data.extend_from_within(0..200);
        let mut proved = 0;
        let mut tried = 0;
        for (lattice, ks) in [(Lattice::grid(12, 12), [1usize, 5, 16, 17, 40]), (Lattice::cube(5, 5, 4), [3, 8, 16, 24, 32])] {
            for (t, k) in ks.into_iter().enumerate() {
                let reach = if lattice.layers == 1 { [1, 1, 1, 3, 4][t] } else { [1, 2, 4, 3, 4][t] };
                let c = fitted(LearnedParams { k, reach, ..LearnedParams::default() }, &data, lattice);
                assert_eq!(c.lists.len, LIST_LEN.max(4 * k));
                let variants = at_every_level(&c);
                let noise = random_quats(400, 11 + k as u64);
                for (i, z) in noise.iter().enumerate() {
                    let p = (i * 13 % data.len()) as u32;
                    // q: sample p turned by up to about 3 h, either sign.
                    let e = [0.1, 0.5, 1.0, 3.0][i % 4] * c.h();
                    let turn = exp_at(Quat::IDENTITY, z.vector().scale(e / z.vector().norm().max(1e-12)));
                    let q = data[p as usize] * turn;
                    let q = if i % 5 == 0 { -q } else { q };
                    let win = c.som.winner(q, SignMode::Nearest).index as usize;
                    let want = nearest_reference(&c, q, None);
                    for pivot in [p, (p + 1) % data.len() as u32] {
                        for c in &variants {
                            tried += 1;
                            // With the winner, and without it where it is
                            // known to be the pivot's node or a neighbour.
                            let near = c.som.lattice().chebyshev(win, c.owner[pivot as usize] as usize) <= 1;
                            let ws: &[Option<usize>] = if near { &[Some(win), None] } else { &[Some(win)] };
                            for &w in ws {
                                let mut got = Nearest::new();
                                if c.nearest_by_list(q, w, pivot, &mut got) {
                                    proved += 1;
                                    let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                                    assert_eq!(
                                        got, want,
                                        "k {k} reach {reach} {lattice:?} query {i} pivot {pivot} simd {:?} winner {w:?}",
                                        c.simd
                                    );
                                }
                            }
                        }
                    }
                }
                // A good share proved in every set-up (queries within h / 2
                // of the pivot, mostly), so each path is exercised.
                assert!(proved * 10 > tried, "k {k} reach {reach}: {proved} of {tried}");
                (proved, tried) = (0, 0);
            }
        }
    }

    #[test]
    fn pruned_vector_neighbour_scan_matches_the_plain_definition() {
        // Samples with exact duplicates (ties on the key, broken by index),
        // a 2-D and a 3-D lattice, k on both sides of the 16-slot register
        // version, queries near the data and far from it, with and without
        // a skipped sample.
        let mut data = cone_data(1500, 1.1);
        data.extend_from_within(0..200);
        // Odd lattice sides leave partial blocks of nodes (the 3-D box scan
        // goes through them); reaches 2 and 3 clip boxes differently.
        for (lattice, ks, reach) in [
            (Lattice::grid(12, 12), [1usize, 5, 16, 32, 40], 4),
            (Lattice::cube(5, 5, 4), [3, 8, 16, 24, 64], 4),
            (Lattice::cube(5, 3, 7), [1, 7, 16, 20, 33], 2),
            (Lattice::cube(4, 7, 3), [2, 9, 16, 18, 30], 3),
            // 2-D with reach 2; and a box of every sample (more than the
            // far scan keys on the stack: it falls back).
            (Lattice::grid(9, 13), [1, 4, 16, 17, 20], 2),
            (Lattice::grid(4, 4), [1, 3, 16, 16, 30], 4),
            // A box of about 200 samples: the seeded far scan runs.
            (Lattice::grid(20, 20), [1, 9, 16, 24, 40], 3),
        ] {
            for k in ks {
                let (mut seeded, mut prev_far) = (0, Vec::new());
                let c = fitted(LearnedParams { k, reach, ..LearnedParams::default() }, &data, lattice);
                assert!(c.nodes.prune);
                let mut queries = random_quats(300, 7 + k as u64);
                queries.extend(data.iter().step_by(37).copied());
                // Off unit length too (outside the documented precondition,
                // but the scan should still be the plain definition).
                let scaled: Vec<Quat> = queries
                    .iter()
                    .step_by(3)
                    .zip([0.5, 3.0].iter().cycle())
                    .map(|(q, &f)| Quat::from_xyzw(q.x * f, q.y * f, q.z * f, q.w * f))
                    .collect();
                queries.extend(scaled);
                // Every vector level the CPU has, and the portable one.
                let variants = at_every_level(&c);
                for (i, &q) in queries.iter().enumerate() {
                    let skip = (i % 3 == 0).then_some((i * 7 % data.len()) as u32);
                    let want = nearest_reference(&c, q, skip);
                    for c in &variants {
                        let got = c.nearest(q, skip);
                        let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                        assert_eq!(got, want, "k {k} lattice {lattice:?} query {i} simd {:?}", c.simd);
                        // The far-query scan (any query: it is exact): the
                        // stored two-pass scan on small 2-D boxes, the box
                        // scan seeded with a floor for larger boxes (12 x 12
                        // holds about 1,000 samples per box) and on the 3-D
                        // lattices, the plain box scan for k > 32.
                        if skip.is_none() {
                            let win = c.som.winner(q, SignMode::Nearest).index as usize;
                            // Seeded (the AVX-512 2-D path for k <= 16)
                            // by: nothing; the previous query's result
                            // (often not candidates here: then unseeded);
                            // the k nearest themselves (the tightest
                            // floor); the last k candidates (a loose one).
                            let cand = c.candidates(q);
                            let own: Vec<u32> = want.iter().rev().map(|p| p.1).collect();
                            let loose: Vec<u32> = cand[cand.len().saturating_sub(k)..].to_vec();
                            // Each floor alone and both (`FarPick`).
                            for seed in [&[][..], &prev_far[..], &own[..], &loose[..]] {
                                for (seed_higher, since) in [(false, 0), (true, 1), (false, 1)] {
                                    let got = c.nearest_far(q, win, seed, &mut FarPick { seed_higher, since });
                                    let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
                                    assert_eq!(got, want, "far: k {k} lattice {lattice:?} query {i} simd {:?} seed {seed:?}", c.simd);
                                }
                            }
                            #[cfg(target_arch = "x86_64")]
                            if c.simd != Level::Portable {
                                for seed in [&own, &loose] {
                                    let mut out = Nearest::new();
                                    // SAFETY: the level was detected (`simd`).
                                    let ran = unsafe {
                                        if c.simd == Level::Avx512 {
                                            c.nearest_far_seeded_avx512(q, win, seed, &mut out)
                                        } else {
                                            c.nearest_far_seeded_avx2(q, win, seed, &mut out)
                                        }
                                    };
                                    if ran {
                                        seeded += 1;
                                        let got: Vec<(u64, u32)> = (0..out.len).map(|t| (out.keys[t].to_bits(), out.index[t])).collect();
                                        assert_eq!(got, want, "seeded far: k {k} lattice {lattice:?} query {i}");
                                    }
                                }
                            }
                            prev_far = want.iter().map(|p| p.1).collect();
                        }
                    }
                }
                // The seeded scan ran wherever it applies (2-D boxes of at
                // most FAR_MAX samples, k <= 16).
                let applies =
                    Level::best() != Level::Portable && k <= 16 && lattice.layers == 1 && lattice.rows * lattice.cols > 16 && reach < 4;
                assert!(!applies || seeded > 300, "k {k} lattice {lattice:?}: seeded {seeded}");
            }
        }
    }

    #[test]
    fn shortcuts_give_the_full_test_answer() {
        // is_valid (winner bound, own-sample accept, scan shortcuts, the
        // origin-in-hull test) against the hull distance alone.
        let data = cone_data(2000, 1.0);
        for margin in [0.0, 0.5, 3.0] {
            let c = fitted(LearnedParams { margin, ..LearnedParams::default() }, &data, Lattice::grid(15, 15));
            let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
            let mut queries = random_quats(1500, 11);
            // On the data's sheet too: limb directions in and around the cap.
            queries.extend((0..1500).map(|i| {
                let u = (i as f64 + 0.5) / 1500.0;
                let cx = (1.0 - 2.0 * u * 0.5).clamp(-1.0, 1.0);
                let r = (1.0 - cx * cx).sqrt();
                let phi = i as f64 * 2.399_963_229_728_653;
                Quat::shortest_arc(Vec3::X, Vec3::new(cx, r * phi.cos(), r * phi.sin()))
            }));
            let (mut inside, mut outside) = (0, 0);
            for &q in &queries {
                let full = c.hull_distance(q) <= lim;
                assert_eq!(c.is_valid(q), full, "margin {margin} q {q:?}");
                if full {
                    inside += 1
                } else {
                    outside += 1
                }
            }
            assert!(inside > 300 && outside > 300, "{inside} inside, {outside} outside");
            // A margin changed after the fit moves the shortcuts with it.
            let mut c = c;
            c.set_margin(if margin > 0.0 { margin * 0.2 } else { 1.5 }).unwrap();
            let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
            for &q in queries.iter().step_by(5) {
                assert_eq!(c.is_valid(q), c.hull_distance(q) <= lim, "after set_margin, q {q:?}");
            }
        }
    }

    #[test]
    fn the_winner_bound_holds_for_every_candidate() {
        let data = cone_data(1500, 1.2);
        let c = fitted(LearnedParams::default(), &data, Lattice::grid(12, 12));
        let mut tight = 0;
        for q in random_quats(2000, 5) {
            let win = c.som.winner(q, SignMode::Nearest);
            let floor = c.angle_floor(q, &win);
            let nearest = c.candidates(q).iter().map(|&j| q.angle_to(c.samples[j as usize])).fold(f64::INFINITY, f64::min);
            assert!(floor <= nearest + 1e-12, "floor {floor} above the nearest candidate {nearest}");
            tight += usize::from(floor > 0.5 * nearest);
        }
        // It is a useful bound, not just 0.
        assert!(tight > 500, "{tight}");
    }

    #[test]
    fn winner_near_proves_the_winner_within_reach() {
        // On 2-D and 3-D lattices and reaches 1 and 4: whenever it holds,
        // the true winner is within reach of the node; and it holds often
        // near the nodes (it is a usable certificate).
        let data = cone_data(1500, 1.2);
        for (lattice, reach) in [(Lattice::grid(12, 12), 4), (Lattice::grid(12, 12), 1), (Lattice::cube(6, 6, 5), 2)] {
            let c = fitted(LearnedParams { reach, ..LearnedParams::default() }, &data, lattice);
            let (mut held, mut tried) = (0, 0);
            for (i, q) in random_quats(3000, 9).into_iter().enumerate() {
                // Points near a node (either sign), and anywhere.
                let o = i % c.som.len();
                let w = c.som.prototype(o).try_normalize().unwrap();
                let t = 0.02 * (i % 5) as f64;
                let mut near = Quat::from_xyzw(w.x + t * q.x, w.y + t * q.y, w.z + t * q.z, w.w + t * q.w).try_normalize().unwrap();
                if i % 2 == 1 {
                    near = -near;
                }
                for y in [near, q] {
                    tried += 1;
                    if c.winner_near(y, o) {
                        held += 1;
                        let win = c.som.winner(y, SignMode::Nearest).index as usize;
                        assert!(lattice.chebyshev(win, o) <= reach, "{lattice:?} reach {reach}: winner {win}, node {o}");
                    }
                }
            }
            assert!(held > tried / 5, "{lattice:?} reach {reach}: held {held} of {tried}");
        }
    }

    #[test]
    fn winner_within1_proves_the_winner_next_to_the_node() {
        // Points near nodes at several offsets (either sign), and anywhere:
        // whenever it holds, the true winner is the node or a lattice
        // neighbour; it holds more often than the ball alone.
        let data = cone_data(1500, 1.2);
        for lattice in [Lattice::grid(12, 12), Lattice::cube(6, 6, 5), Lattice::grid(4, 4)] {
            let c = fitted(LearnedParams::default(), &data, lattice);
            let (mut held, mut ball, mut tried) = (0, 0, 0);
            for (i, q) in random_quats(4000, 13).into_iter().enumerate() {
                let o = i % c.som.len();
                let w = c.som.prototype(o).try_normalize().unwrap();
                let t = 0.015 * (i % 7) as f64;
                let mut near = Quat::from_xyzw(w.x + t * q.x, w.y + t * q.y, w.z + t * q.z, w.w + t * q.w).try_normalize().unwrap();
                if i % 2 == 1 {
                    near = -near;
                }
                for y in [near, q] {
                    tried += 1;
                    ball += usize::from(sign_free_dist2(y, c.som.prototype(o)).sqrt() < c.winner_ball1[o]);
                    if c.winner_within1(y, o) {
                        held += 1;
                        let win = c.som.winner(y, SignMode::Nearest).index as usize;
                        assert!(lattice.chebyshev(win, o) <= 1, "{lattice:?}: winner {win}, node {o}");
                    }
                }
            }
            // (The 4 x 4 map too, since training no longer stops it as a
            // single point: measured 4556 held, 4003 by the ball, of 8000.)
            assert!(held > ball + tried / 50 && ball > tried / 10, "{lattice:?}: held {held}, by the ball {ball}, of {tried}");
        }
    }

    /// `correct` as first written: test, then step to the hull from
    /// scratch each time, then test again.
    fn correct_reference(c: &LearnedConstraint, q: Quat) -> Quat {
        if c.hull_distance(q) <= c.margin_h() + crate::constraint::BOUNDARY_TOL {
            return q;
        }
        let m = c.margin_h();
        let mut y = q;
        for _ in 0..c.params.max_iter {
            let Some(x) = c.hull_offset(y) else { break };
            let d = x.norm();
            if d <= m + crate::constraint::BOUNDARY_TOL {
                break;
            }
            let over = (d - m).min(OVERSHOOT * c.h);
            y = exp_at(y, x.scale((d - m + over) / d * (1.0 + 1e-9)));
        }
        let out = if c.hull_distance(y) <= m + crate::constraint::BOUNDARY_TOL {
            y
        } else {
            let mut best = (f64::INFINITY, q);
            for j in c.candidates(y) {
                let s = c.samples[j as usize];
                if q.angle_to(s) < best.0 {
                    best = (q.angle_to(s), s);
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

    #[test]
    fn correct_reuses_the_test_without_changing_answers() {
        let data = cone_data(1500, 1.0);
        // Margin 30: the later points are accepted by the shortcut.
        for (margin, max_iter) in [(0.5, 16), (2.0, 16), (0.5, 1), (30.0, 16)] {
            let p = LearnedParams { margin, max_iter, ..LearnedParams::default() };
            let c = fitted(p, &data, Lattice::grid(12, 12));
            let mut moved = 0;
            for q in random_quats(600, 21) {
                let got = c.correct(q);
                assert_eq!(got.to_array().map(f64::to_bits), correct_reference(&c, q).to_array().map(f64::to_bits), "{q:?}");
                moved += usize::from(got != q);
            }
            assert!(moved > 300, "{moved}");
        }
    }

    #[test]
    fn samples_within_the_list_bound_are_among_the_k_nearest() {
        // The lemmas behind `nearest_within` and `among_nearest_counted`,
        // against the plain k nearest:
        // for points near the data and any pivot among their neighbours,
        // every candidate inside the bound is one of the k nearest; and
        // the bound admits some (k = 16 and 3).
        let data = cone_data(2000, 1.0);
        for k in [16, 3] {
            let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(14, 14));
            let (mut admitted, mut counted, mut beyond) = (0, 0, 0);
            for (i, q) in random_quats(1500, 43).into_iter().enumerate() {
                // Near the data: a sample moved by up to about 2 h (and
                // some by 4 and 8 h, where the lists' ends matter).
                let s = c.samples[i * 7 % c.samples.len()];
                let by = [0.0, 0.5, 1.0, 1.5, 2.0, 4.0, 8.0][i % 7];
                let y = exp_at(s, tangent(s, q).scale(by * c.h / tangent(s, q).norm().max(1e-300)));
                let reference: Vec<u32> = nearest_reference(&c, y, None).iter().map(|p| p.1).collect();
                for &p in reference.iter().take(4) {
                    let within = c.nearest_within(y, p);
                    for &j in &c.candidates(y) {
                        if sign_free_dist2(y, c.samples[j as usize]) < within {
                            admitted += 1;
                            assert!(reference.contains(&j), "k {k}: sample {j} within the bound of pivot {p} but not among the nearest");
                        }
                        // The counted proof, which also reaches past it.
                        if c.among_nearest_counted(y, p, j) {
                            counted += 1;
                            assert!(reference.contains(&j), "k {k}: sample {j} counted through pivot {p} but not among the nearest");
                            beyond += usize::from(sign_free_dist2(y, c.samples[j as usize]) >= within);
                        }
                    }
                }
            }
            assert!(admitted > 1000, "k {k}: {admitted}");
            assert!(counted > admitted && beyond > 500, "k {k}: counted {counted} ({beyond} beyond the bound), bound {admitted}");
        }
    }

    #[test]
    fn the_corral_alone_proves_only_valid_points() {
        // Points one correction step past a hull (and some short of it),
        // with that hull's corral and the nearest previous neighbour as
        // the pivot: whenever the bounds prove the point valid, the full
        // test agrees; and they prove it often. Few neighbours (k = 3, 4)
        // make membership of the k nearest the deciding bound.
        let data = cone_data(3000, 1.0);
        for k in [16, 4, 3] {
            let c = fitted(LearnedParams { k, ..LearnedParams::default() }, &data, Lattice::grid(16, 16));
            let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
            let (mut proved, mut refused, mut tried) = (0, 0, 0);
            for (i, q) in random_quats(3000, 41).into_iter().enumerate() {
                let near = c.nearest(q, None);
                let Some((x, corral, m)) = c.hull_offset_corral(q, &near) else { continue };
                let d = x.norm();
                if d <= lim {
                    continue;
                }
                // Past the inflated hull by 1e-3 h, or short of it.
                let past = [1e-3, 1e-3, -0.05, -0.3][i % 4] * c.h;
                let y = exp_at(q, x.scale((d - c.margin_h() + past) / d));
                let dot = |j: u32| y.dot(c.samples[j as usize]).abs();
                let p = near.index[..near.len].iter().copied().max_by(|&a, &b| dot(a).total_cmp(&dot(b))).unwrap();
                tried += 1;
                match c.corral_alone_proves_valid(y, p, &corral[..m]) {
                    Some(true) => {
                        proved += 1;
                        let h = c.hull_distance(y);
                        assert!(c.is_valid(y) && h <= lim, "k {k}, {y:?}: hull distance {h} against {lim}");
                    }
                    // Too far by the corral: so says the proof with y's
                    // true neighbours.
                    Some(false) => {
                        refused += 1;
                        assert!(!c.corral_proves_valid(y, &c.nearest(y, None), &corral[..m]), "k {k}, {y:?}");
                    }
                    None => {}
                }
            }
            assert!(proved > tried / 10 && refused > tried / 20, "k {k}: proved {proved}, refused {refused} of {tried}");
        }
    }

    #[test]
    fn the_list_alone_proves_only_valid_points() {
        // Queries on the data's sheet (in and around the cap) and anywhere,
        // with the winner's own sample nearest each: whenever the list
        // proof holds, the full hull distance agrees; it holds for most
        // valid sheet queries at k = 16. Few neighbours (k = 3, 4) make
        // membership of the k nearest the deciding bound, a wide margin
        // the hull limit, no margin the floor.
        let data = cone_data(3000, 1.0);
        for (k, margin) in [(16, 0.5), (4, 0.5), (3, 0.5), (16, 0.0), (16, 3.0)] {
            let c = fitted(LearnedParams { k, margin, ..LearnedParams::default() }, &data, Lattice::grid(16, 16));
            let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
            let mut queries = random_quats(1000, 43);
            queries.extend((0..3000).map(|i| {
                let u = (i as f64 + 0.5) / 3000.0;
                let cx = 1.0 - u * 0.8;
                let r = (1.0 - cx * cx).sqrt();
                let phi = i as f64 * 2.399_963_229_728_653;
                Quat::shortest_arc(Vec3::X, Vec3::new(cx, r * phi.cos(), r * phi.sin()))
            }));
            let (mut proved, mut valid, mut hinted) = (0, 0, 0);
            for q in queries {
                let win = c.som.winner(q, SignMode::Nearest).index as usize;
                let Some(p) = c.nearest_own(q, win) else { continue };
                let full = c.hull_distance(q) <= lim;
                valid += usize::from(full);
                if c.list_proves_valid(q, Some(win), p, &mut Hint::default()) {
                    proved += 1;
                    assert!(full, "k {k} margin {margin}, {q:?}: hull distance {} against {lim}", c.hull_distance(q));
                }
                // Without the winner (a batch's hint: any pivot near q,
                // candidates proved by `winner_near`).
                for pivot in [p, c.lists.index[p as usize * c.lists.len + 2]] {
                    if c.list_proves_valid(q, None, pivot, &mut Hint::default()) {
                        hinted += 1;
                        assert!(full, "k {k} margin {margin}, {q:?} (no winner): hull distance {} against {lim}", c.hull_distance(q));
                    }
                }
            }
            assert!(valid > 1000, "k {k} margin {margin}: {valid} valid");
            if k == 16 {
                assert!(hinted > valid / 2, "k {k} margin {margin}: {hinted} proved without the winner, of {valid} valid");
                assert!(proved > valid / 2, "k {k} margin {margin}: proved {proved} of {valid} valid");
            }
        }
        // Where the bounds decide: holes in the data (a ring of samples
        // round each centre holds it in its hull, a centre's own 3 nearest
        // do not), and reach 0 (only the winner's own samples count, the
        // list holds others). No margin, so any sample wrongly let in
        // shows.
        let full = cone_data(3000, 1.0);
        let centres: Vec<Quat> = full.iter().step_by(75).copied().collect();
        let c0 = fitted(LearnedParams::default(), &full, Lattice::grid(16, 16));
        let hole = 1.3 * c0.h;
        let holed: Vec<Quat> = full.iter().copied().filter(|s| centres.iter().all(|c| c.angle_to(*s) > hole)).collect();
        // (And a locality cut to a third: then it decides which samples
        // are local.)
        for (k, reach, data, scale) in
            [(3, 4, &holed, 1.0), (4, 4, &holed, 1.0), (16, 0, &full, 1.0), (16, 1, &holed, 1.0), (16, 4, &holed, 0.3)]
        {
            let mut c = fitted(LearnedParams { k, reach, margin: 0.0, ..LearnedParams::default() }, data, Lattice::grid(16, 16));
            if scale != 1.0 {
                c.locality *= scale;
                let half = c.locality / 2.0;
                c.half_locality = Some((half.cos(), half.sin()));
                c.cuts = c.shortcuts();
            }
            let lim = c.margin_h() + crate::constraint::BOUNDARY_TOL;
            let mut queries: Vec<Quat> = centres.clone();
            // On the sheet, about a sample spacing from the samples.
            queries.extend(random_quats(3000, 47).iter().zip(data.iter().cycle()).map(|(r, &s)| {
                let d = s.rotate(Vec3::X);
                Quat::shortest_arc(Vec3::X, (d + Vec3::new(r.x, r.y, r.z).scale(c.h)).try_normalize().unwrap())
            }));
            let (mut proved, mut valid) = (0, 0);
            for q in queries {
                let win = c.som.winner(q, SignMode::Nearest).index as usize;
                let Some(p) = c.nearest_own(q, win) else { continue };
                let full = c.hull_distance(q) <= lim;
                valid += usize::from(full);
                if c.list_proves_valid(q, Some(win), p, &mut Hint::default()) {
                    proved += 1;
                    assert!(full, "k {k} reach {reach}, {q:?}: hull distance {} against {lim}", c.hull_distance(q));
                }
                for pivot in [p, c.lists.index[p as usize * c.lists.len + 2]] {
                    if c.list_proves_valid(q, None, pivot, &mut Hint::default()) {
                        assert!(full, "k {k} reach {reach}, {q:?} (no winner): hull distance {} against {lim}", c.hull_distance(q));
                    }
                }
            }
            assert!(proved > 20, "k {k} reach {reach}: proved {proved} of {valid} valid");
        }
    }

    #[test]
    fn angle_thresholds_match_the_log_map() {
        // `Threshold::admits` against the tangent norm, away from the
        // threshold by more than rounding; and the edge cases.
        let qs = random_quats(400, 31);
        let mut checked = 0;
        for theta in [0.0, 1e-6, 0.01, 0.3, 1.0, 2.0, 3.0, 3.1] {
            let t = Threshold::new(theta);
            for (a, b) in qs.iter().zip(qs.iter().rev()) {
                // Pairs at every distance, including tiny ones.
                for s in [*b, exp_at(*a, Vec3::new(1e-7, -2e-7, 3e-7)), exp_at(*a, Vec3::new(0.2, 0.1, -0.05)), -*a] {
                    let angle = tangent(*a, s).norm();
                    if (angle - theta).abs() > 1e-12 {
                        assert_eq!(t.admits(*a, s), angle <= theta, "theta {theta} angle {angle}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 10_000);
        let (q, s) = (Quat::IDENTITY, Quat::from_axis_angle(Vec3::X, std::f64::consts::PI));
        assert!(Threshold::new(std::f64::consts::PI).admits(q, s));
        assert!(!Threshold::new(-1e-9).admits(q, q));
        assert!(!Threshold::new(f64::NAN).admits(q, q));
        assert!(Threshold::new(0.0).admits(q, -q));
    }

    #[test]
    fn non_unit_samples_turn_pruning_off() {
        let mut data = cone_data(400, 1.0);
        data[3] = Quat::from_xyzw(data[3].x * 1.01, data[3].y * 1.01, data[3].z * 1.01, data[3].w * 1.01);
        let c = fitted(LearnedParams::default(), &data, Lattice::grid(6, 6));
        assert!(!c.nodes.prune);
        for q in random_quats(200, 9) {
            let got = c.nearest(q, None);
            let got: Vec<(u64, u32)> = (0..got.len).map(|t| (got.keys[t].to_bits(), got.index[t])).collect();
            assert_eq!(got, nearest_reference(&c, q, None));
        }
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
