//! The winner search: the hot loop of training and of every query.
//!
//! `argmin_sq_dist` returns the index of the weight vector nearest to `q`
//! (squared Euclidean distance over four component arrays) and that
//! distance, ties going to the lowest index. The reference is plain scalar
//! f64 code computing `((dx*dx + dy*dy) + dz*dz) + dw*dw` with no fused
//! multiply-add. Every other kernel returns bit-identical `(index, distance)`
//! pairs: the choice of kernel changes speed, never answers.
//!
//! * `Avx512`, `Avx2`: the same f64 arithmetic, 8 or 4 lanes at a time.
//! * `Avx512F32`, `Avx2F32` (the default where available): an f32
//!   *screening* pass over f32 copies of the weights ([`Weights32`], 16 or
//!   8 lanes). Every node whose f32 distance is within a rigorous bound `T`
//!   of the smallest f32 distance `m32` is a candidate (see [`screen_slack`]
//!   for the bound); candidates are re-measured with the exact scalar f64
//!   formula and the smallest (lowest index on ties) is the answer.
//!
//!   The screen packs each f32 distance and its node index into one `u32`
//!   key (see `key_threshold` in the source) and keeps, per lane, the two smallest keys
//!   with one-cycle integer min/max. The smallest key names the f32 winner
//!   at once; when no other key lies under the threshold (nearly always,
//!   once a map has spread out) that node is the answer and only its f64
//!   distance is computed. Otherwise the keys (kept on the stack) are
//!   scanned again and all candidates measured in f64, 8 or 4 at a time.
//!   Training is latency-bound (each search waits for the previous
//!   update), so this short dependency chain is what makes the screen pay
//!   off even for 100-node maps.
//!
//!   Queries or weights too large for f32, or a non-finite query, take the
//!   f64 kernel of the same instruction set instead; maps of more than 2^16
//!   nodes (too many for the index bits of a key) take a blocked variant
//!   that stores the f32 distances and scans them against `m32 + T`.

use crate::simd::Level;
#[cfg(target_arch = "x86_64")]
use avx2::{avx2, avx2_f32, avx2_ties_dot};
#[cfg(target_arch = "x86_64")]
use avx512::{avx512, avx512_dot, avx512_f32, avx512_ties_dot};
use scalar::scalar;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
pub(crate) mod scalar;

/// Which implementation of the winner search to run: an instruction-set
/// [`Level`] and, within it, whether to screen in f32 first.
///
/// The screen is an algorithm choice, not an instruction set: at
/// [`Level::Avx2`] and [`Level::Avx512`] the search runs either the exact
/// f64 kernel alone or the f32 screen with exact f64 verification (the
/// default); [`Level::Portable`] has only the scalar f64 loop. Every kernel
/// gives the same answers, bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernel(Id);

/// The kernels, one value each (the portable level has no screen).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Id {
    Scalar,
    Avx2,
    Avx512,
    Avx2F32,
    Avx512F32,
}

impl Kernel {
    /// The scalar f64 loop (any CPU): the reference.
    pub const SCALAR: Kernel = Kernel(Id::Scalar);
    /// The f64 kernel on AVX2 and FMA (4 lanes).
    pub const AVX2: Kernel = Kernel(Id::Avx2);
    /// The f32 screen on AVX2 (8 lanes) plus exact f64 verification.
    pub const AVX2_F32: Kernel = Kernel(Id::Avx2F32);
    /// The f64 kernel on AVX-512F (8 lanes).
    pub const AVX512: Kernel = Kernel(Id::Avx512);
    /// The f32 screen on AVX-512F (16 lanes) plus exact f64 verification.
    pub const AVX512_F32: Kernel = Kernel(Id::Avx512F32);

    /// The kernel of `level` and `screen` (`screen` is ignored at
    /// [`Level::Portable`], which has no screen).
    pub const fn new(level: Level, screen: bool) -> Kernel {
        Kernel(match (level, screen) {
            (Level::Portable, _) => Id::Scalar,
            (Level::Avx2, false) => Id::Avx2,
            (Level::Avx2, true) => Id::Avx2F32,
            (Level::Avx512, false) => Id::Avx512,
            (Level::Avx512, true) => Id::Avx512F32,
        })
    }

    /// The default kernel of `level`: the f32 screen where the level has
    /// one.
    pub const fn at(level: Level) -> Kernel {
        Kernel::new(level, true)
    }

    /// The default kernel of the process's level ([`Level::best`], which
    /// the environment variable `JOINTSOM_SIMD` can lower).
    pub fn detect() -> Kernel {
        Kernel::at(Level::best())
    }

    /// Every kernel this CPU can run (for tests that compare them), lowest
    /// level first, the f64 kernel of a level before its screen.
    pub fn available() -> Vec<Kernel> {
        let mut v = Vec::new();
        for level in Level::available() {
            v.push(Kernel::new(level, false));
            if level != Level::Portable {
                v.push(Kernel::new(level, true));
            }
        }
        v
    }

    /// The instruction-set level.
    pub const fn level(self) -> Level {
        match self.0 {
            Id::Scalar => Level::Portable,
            Id::Avx2 | Id::Avx2F32 => Level::Avx2,
            Id::Avx512 | Id::Avx512F32 => Level::Avx512,
        }
    }

    /// Whether the search screens in f32 first.
    pub const fn screen(self) -> bool {
        matches!(self.0, Id::Avx2F32 | Id::Avx512F32)
    }

    /// This kernel if this CPU can run it, else [`Kernel::SCALAR`] (the
    /// same answers, bit for bit). Every public kernel function starts
    /// with it: a `Kernel` value can be built by any caller, on any CPU,
    /// and running a vector kernel the CPU lacks would be undefined
    /// behaviour. The detection is cached by the standard library.
    #[inline]
    pub fn runnable(self) -> Kernel {
        let ok = match self.0 {
            Id::Scalar => true,
            Id::Avx2 | Id::Avx2F32 => Level::Avx2.supported(),
            Id::Avx512 | Id::Avx512F32 => Level::Avx512.supported(),
        };
        if ok {
            self
        } else {
            Kernel::SCALAR
        }
    }

    /// `scalar`, `avx2`, `avx2-f32`, `avx512` or `avx512-f32`.
    pub fn name(self) -> &'static str {
        match self.0 {
            Id::Scalar => "scalar",
            Id::Avx2 => "avx2",
            Id::Avx2F32 => "avx2-f32",
            Id::Avx512 => "avx512",
            Id::Avx512F32 => "avx512-f32",
        }
    }
}

/// Component arrays of the weights; all four have the same length.
#[derive(Clone, Copy)]
pub struct Weights<'a> {
    /// The x components, one per node.
    pub x: &'a [f64],
    /// The y components.
    pub y: &'a [f64],
    /// The z components.
    pub z: &'a [f64],
    /// The w components.
    pub w: &'a [f64],
}

/// f32 copies of [`Weights`] for the screening kernels.
///
/// Contract (the screening kernels rely on it for exactness): each array
/// has the length of the f64 one and holds its values rounded to nearest
/// (`v as f32`), and `max_abs >= |c|` for every *finite* f64 component `c`
/// (infinite padding need not be counted; NaN never wins either way). A
/// `max_abs` above 2^60, infinite or NaN makes the kernels use f64 code.
#[derive(Clone, Copy)]
pub struct Weights32<'a> {
    /// The x components rounded to f32.
    pub x: &'a [f32],
    /// The y components rounded to f32.
    pub y: &'a [f32],
    /// The z components rounded to f32.
    pub z: &'a [f32],
    /// The w components rounded to f32.
    pub w: &'a [f32],
    /// A bound on every finite f64 component (see above).
    pub max_abs: f64,
}

/// The largest `|component|` of the finite values in `v` (0 for none).
pub fn max_abs_finite(v: &[f64]) -> f64 {
    v.iter().filter(|c| c.is_finite()).fold(0.0f64, |m, c| m.max(c.abs()))
}

/// Index and squared distance of the weight nearest to `q = (qx, qy, qz, qw)`.
/// An empty weight set gives `(0, inf)`. The screening kernels have no f32
/// copies here and run their f64 counterparts; see [`argmin_sq_dist_screened`].
///
/// # Panics
/// If the four arrays differ in length.
#[inline]
pub fn argmin_sq_dist(kernel: Kernel, w: Weights<'_>, q: [f64; 4]) -> (usize, f64) {
    argmin_sq_dist_screened(kernel, w, None, q)
}

/// [`argmin_sq_dist`] with the f32 copies the screening kernels use
/// (ignored by the others). Same answer, bit for bit, for every kernel.
///
/// # Panics
/// If the arrays (f64 and, when given, f32) differ in length.
#[inline]
pub fn argmin_sq_dist_screened(kernel: Kernel, w: Weights<'_>, s: Option<Weights32<'_>>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    let n = w.x.len();
    assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
    if let Some(s) = &s {
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n,
            "f32 weight arrays differ in length from the f64 ones"
        );
    }
    match kernel.0 {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runnable()` above keeps a vector kernel only where this
        // CPU has its features (AVX2 and FMA here).
        Id::Avx2 => unsafe { avx2(&w, q) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX-512F.
        Id::Avx512 => unsafe { avx512(&w, q) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above; lengths checked just above.
        Id::Avx2F32 => match s.and_then(|s| screen_slack(s.max_abs, q).map(|t| (s, t))) {
            // SAFETY: AVX2 (`runnable()`); lengths checked above.
            Some((s, t)) => unsafe { avx2_f32(&w, &s, q, t) },
            // SAFETY: AVX2 (`runnable()`).
            None => unsafe { avx2(&w, q) },
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX-512F.
        Id::Avx512F32 => match s.and_then(|s| screen_slack(s.max_abs, q).map(|t| (s, t))) {
            // SAFETY: AVX-512F (`runnable()`); lengths checked above.
            Some((s, t)) => unsafe { avx512_f32::<false>(&w, &s, q, t) },
            // SAFETY: AVX-512F (`runnable()`).
            None => unsafe { avx512(&w, q) },
        },
        _ => scalar(w, q, 0, (0, f64::INFINITY)),
    }
}

/// [`argmin_sq_dist_screened`] tuned for maps where many nodes share one
/// weight (training with learning rate 1 copies the pattern into a whole
/// neighbourhood, so the nearest nodes tie exactly): the screen skips the
/// bookkeeping of its single-candidate shortcut, which such maps rarely
/// take. The same answer, bit for bit.
#[inline]
pub fn argmin_sq_dist_screened_ties(kernel: Kernel, w: Weights<'_>, s: Option<Weights32<'_>>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::AVX512_F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        if let Some(s) = s {
            assert!(
                s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n,
                "f32 weight arrays differ in length from the f64 ones"
            );
            let body = n - n % 16;
            if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (16..=SCRATCH_KEYS).contains(&body)) {
                // SAFETY: AVX-512F is present (`runnable()` above); lengths
                // checked above; the keys fit the scratch.
                return unsafe { avx512_f32::<true>(&w, &s, q, t) };
            }
        }
    }
    argmin_sq_dist_screened(kernel, w, s, q)
}

/// The squared norm of an f32 copy, in f32: `((x^2 + y^2) + z^2) + w^2`,
/// each product and sum rounded (no fused multiply-add). Every kernel of
/// the training update (`nudge_box`) writes exactly these bits, so the f32
/// norms, like the weights, do not depend on the CPU.
#[inline]
pub fn norm32(f: [f32; 4]) -> f32 {
    f[0] * f[0] + f[1] * f[1] + f[2] * f[2] + f[3] * f[3]
}

/// Per node, the squared norm of its f32 copy computed in f32 as
/// [`norm32`] does, `+inf` or NaN for padding: within `24 u M^2` of the
/// f64 weights' squared norm (`u = 2^-24`, `M` bounding the components;
/// the copies change each square by at most `(2u + u^2) M^2`, four f32
/// roundings of partial sums at most `4 M^2` add `16 u M^2`). Used by
/// [`argmin_sq_dist_ties_dot`].
#[derive(Clone, Copy)]
pub struct Norms32<'a>(pub &'a [f32]);

/// Largest weight or query magnitude the f32 screen accepts: 2^60, so every
/// f32 intermediate stays below 16 * 2^120 = 2^124 < f32::MAX.
pub(crate) const SCREEN_LIMIT: f64 = 1_152_921_504_606_846_976.0;

/// `M` is never taken below 2^-40, so that `u M^2 >= 2^-104` dwarfs the
/// absolute (underflow) error of f32 arithmetic, at most 2^-126 per
/// operation even with flush-to-zero / denormals-are-zero set.
pub(crate) const SCREEN_M_FLOOR: f64 = 9.094_947_017_729_282e-13;

/// `T / M^2 = 2^-13 = 2048 u` with `u = 2^-24`.
pub(crate) const SCREEN_T_PER_M2: f64 = 1.220_703_125e-4;

/// `1 + 2^-20`: rounds the threshold up past its own f64/f32 rounding.
pub(crate) const SCREEN_ROUND_UP: f64 = 1.000_000_953_674_316_4;

/// The slack `T` of the f32 screen for weights bounded by `max_abs` and the
/// query `q`, or `None` if the screen cannot be trusted (a non-finite or
/// huge query, huge or NaN `max_abs`); the caller then runs f64 code.
///
/// Derivation. Let `u = 2^-24`, `v = 2^-53`, and `M >= |w_k|, |q_k|` for
/// the four components (floored at 2^-40, see above). For one component,
/// with `t = w - q` (exact, `|t| <= 2M`):
///
/// * `w' = fl32(w)`, `q' = fl32(q)`: `|(w' - q') - t| <= 2uM`;
/// * `a = fl32(w' - q')`: `|a - t| <= 2uM + u|w' - q'| <= 4uM + 2u^2 M =: A`;
/// * `|a^2 - t^2| = |a - t| |a + t| <= A (4M + A)`, and rounding the
///   square adds `u a^2 <= u (2M + A)^2`: in all `<= 20 uM^2 + O(u^2 M^2)`.
///
/// The four squares are non-negative, sum to at most `16 M^2 (1 + O(u))`,
/// and three f32 additions add at most `((1+u)^3 - 1)` times that, `48 uM^2`.
/// So `|d32 - D| <= 4 * 20 uM^2 + 48 uM^2 = 128 uM^2` (plus `O(u^2 M^2)`),
/// `D` the exact real distance. The same argument in f64 (the inputs are
/// exact there) gives `|d64 - D| <= 96 vM^2 < 2^-22 uM^2`. Hence
/// `|d32 - d64| <= E := 129 uM^2` for every node.
///
/// If `i*` is the f64 winner and `j` any node with `d32(j) = m32`, then
/// `d32(i*) <= d64(i*) + E <= d64(j) + E <= d32(j) + 2E = m32 + 2E`, so the
/// candidates `{i : d32(i) <= m32 + T}` contain `i*` whenever `T >= 2E =
/// 258 uM^2`. We take `T = 2048 uM^2 = 2^-13 M^2`, a safety factor of ~7.9
/// that also covers the `O(u^2)` terms, the rounding of `M^2` and the
/// underflow terms. (The AVX-512 keyed screen adds the squares with fused
/// multiply-adds: one rounding of `a^2 + s` instead of two, which can only
/// shrink the error, so the same bound holds.) (The blocked kernels form `m32 + T` in f64 and round
/// it up by `1 + 2^-20` before its conversion to f32; the keyed ones see
/// `key_threshold`.) Re-measuring every candidate exactly and keeping the
/// smallest (lowest index on ties) gives `i*` and `d64(i*)`, as the scalar
/// kernel does.
#[inline(always)]
pub fn screen_slack(max_abs: f64, q: [f64; 4]) -> Option<f64> {
    let ok = max_abs <= SCREEN_LIMIT
        && q[0].abs() <= SCREEN_LIMIT
        && q[1].abs() <= SCREEN_LIMIT
        && q[2].abs() <= SCREEN_LIMIT
        && q[3].abs() <= SCREEN_LIMIT;
    if !ok {
        return None;
    }
    let m = max_abs.max(q[0].abs()).max(q[1].abs()).max(q[2].abs()).max(q[3].abs()).max(SCREEN_M_FLOOR);
    Some(m * m * SCREEN_T_PER_M2)
}

/// The f32 candidate threshold `m32 + T`, rounded up (infinite for an
/// infinite `m32`).
#[inline(always)]
fn threshold(m32: f32, slack: f64) -> f32 {
    ((m32 as f64 + slack) * SCREEN_ROUND_UP) as f32
}

/// Nodes screened per block; the f32 distances of one block live on the
/// stack (4 KiB). Larger maps run block after block, each screened against
/// the running minimum (never below the final one, so still a superset).
pub(crate) const BLOCK: usize = 1024;

/// The f32 distances of one block, aligned so that each 64-byte store and
/// the load that reads it back stay within one cache line.
#[repr(C, align(64))]
struct Scratch([f32; BLOCK]);

/// Keys the keyed screens keep on the stack (16 KiB) for their slow path;
/// larger maps recompute them.
const SCRATCH_KEYS: usize = 4096;

#[repr(C, align(64))]
struct KeyScratch([u32; SCRATCH_KEYS]);

/// Index bits a screening key may carry (maps of up to 2^16 nodes; larger
/// ones take the blocked kernels).
pub(crate) const KEY_BITS_MAX: u32 = 16;

/// The number of low key bits that hold a node index below `body`, where
/// `body >= 1`.
#[inline(always)]
pub(crate) fn key_bits(body: usize) -> u32 {
    (usize::BITS - (body - 1).leading_zeros()).max(1)
}

/// The key threshold of the keyed screens, or `None` when the smallest key
/// is not finite (every distance infinite or NaN; the caller then searches
/// exactly). `t32 >= T` is the slack of [`screen_slack`] as an f32.
///
/// A key is `(bits(d32) & !mask) | index` with `mask = 2^b - 1`, `b <= 16`.
/// For `d32 >= 0` the f32 bit pattern is monotone in the value, so keys
/// order by truncated distance `f = from_bits(bits(d32) & !mask) <= d32`,
/// then index, and `bits(d32) < bits(f) + 2^b`. Let `K` be the smallest
/// key, `j` its index and `f_min` its truncated distance. Then
/// `m32 <= d32(j) < from_bits(bits(f_min) + 2^b) <= up`, where
/// `up := from_bits(bits(f_min) + 2^(b+2))`, and every f32 candidate `i` (`d32(i) <= m32 + T`) has
/// `f(i) <= d32(i) <= up + T <= thr`, `thr` being `up + t32` rounded to f32
/// and then moved one ulp up (round-to-nearest errs by at most half an ulp;
/// the sum is at least `T >= 2^-93`, so no flush-to-zero either). That is,
/// `key(i) <= TK := (bits(thr) & !mask) | mask`. So the keys `<= TK` cover
/// the f64 winner; if `K` is the only one, `j` *is* the winner. All integer
/// steps but one f32 addition, to keep the search's critical path short.
#[inline(always)]
pub(crate) fn key_threshold(k_min: u32, bits: u32, t32: f32) -> Option<u32> {
    let mask = (1u32 << bits) - 1;
    let f_bits = k_min & !mask;
    if f_bits >= f32::INFINITY.to_bits() {
        return None;
    }
    let up = f32::from_bits(f_bits + (4 << bits));
    let thr = (up + t32).to_bits() + 1;
    Some((thr & !mask) | mask)
}

/// `T` of [`screen_slack`] as an f32 no smaller than it.
#[inline(always)]
pub(crate) fn slack32(slack: f64) -> f32 {
    (slack * SCREEN_ROUND_UP) as f32
}

/// [`argmin_sq_dist_screened_ties`] with a cheaper screen: the key of a
/// node is `|w|^2 - 2 w.q` in f32 (`norms` from [`Norms32`]), four fused
/// multiply-adds per 16 nodes instead of eight operations; it differs from
/// the squared distance by `|q|^2`, the same for every node, so the same
/// nodes are near the smallest. The same answer, bit for bit.
///
/// Error bound (as in [`screen_slack`], `u = 2^-24`): the norms are within
/// `24 u M^2`; the f32 copies of `w` and `q` change each product `w_c q_c`
/// by at most `(2u + u^2) M^2`, so `2 w.q` by `16 u M^2`; the four fused
/// steps round partial sums of at most `4 M^2 + 8 M^2` by `48 u M^2`: in
/// all `E = 88 u M^2 + O(u^2 M^2)`, and candidates within `T = 2048 u M^2
/// > 2E` of the smallest key contain the winner. Padding (infinite copies)
/// gives NaN or `+inf` keys, never candidates.
///
/// # Panics
/// If the arrays differ in length.
#[inline]
pub fn argmin_sq_dist_ties_dot(kernel: Kernel, w: Weights<'_>, s: Weights32<'_>, norms: Norms32<'_>, q: [f64; 4]) -> (usize, f64) {
    let kernel = kernel.runnable();
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::AVX512_F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n && norms.0.len() == n,
            "f32 weight arrays or norms differ in length from the f64 ones"
        );
        let body = n - n % 16;
        if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (16..=SCRATCH_KEYS).contains(&body)) {
            // SAFETY: AVX-512F is present (`runnable()` above); lengths
            // checked above; the keys fit the scratch.
            if let Some(r) = unsafe { avx512_ties_dot(&w, &s, norms.0, q, t) } {
                return r;
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::AVX2_F32 {
        let n = w.x.len();
        assert!(w.y.len() == n && w.z.len() == n && w.w.len() == n, "weight arrays differ in length");
        assert!(
            s.x.len() == n && s.y.len() == n && s.z.len() == n && s.w.len() == n && norms.0.len() == n,
            "f32 weight arrays or norms differ in length from the f64 ones"
        );
        let body = n - n % 8;
        if let Some(t) = screen_slack(s.max_abs, q).filter(|_| (8..=SCRATCH_KEYS).contains(&body)) {
            // SAFETY: AVX2 and FMA are present (`runnable()` above);
            // lengths checked above; the keys fit the scratch.
            if let Some(r) = unsafe { avx2_ties_dot(&w, &s, norms.0, q, t) } {
                return r;
            }
        }
    }
    argmin_sq_dist_screened_ties(kernel, w, Some(s), q)
}

/// The squared norms of the weights rounded to f32
/// (`fl32(x^2 + y^2 + z^2 + w^2)`, the sum in f64), for
/// [`winner_dot_screened`]; padding (any non-finite node) gets +inf.
pub fn norms32(w: Weights<'_>) -> Vec<f32> {
    (0..w.x.len())
        .map(|i| {
            let n = w.x[i] * w.x[i] + w.y[i] * w.y[i] + w.z[i] * w.z[i] + w.w[i] * w.w[i];
            if n.is_finite() {
                n as f32
            } else {
                f32::INFINITY
            }
        })
        .collect()
}

/// The winner of `q` (or, with `nearest`, of whichever of `q` and `-q` is
/// nearer; ties keep `q`) as `(index, exact f64 distance, flipped)`, bit
/// for bit what [`argmin_sq_dist`] gives for `q` and then for `-q`, in
/// **one** screening pass.
///
/// The screen uses `|w|^2 + |q|^2 - 2 w.q` (with `|w.q|` for `nearest`,
/// which is the smaller of both signs' distances) in f32 instead of the
/// sum of squared differences: four fused multiply-adds per node instead
/// of eight operations per sign. Error bound, as in [`screen_slack`] (`u =
/// 2^-24`, `M` bounding every component): `norms` are within `4uM^2`,
/// `fl32(|q|^2)` within `4uM^2`, the rounded inputs change each product
/// by at most `(2u + u^2) M^2` and the fused chain rounds three times on
/// partial sums of at most `4M^2` (so `2 w.q` is within `2 * 24 uM^2`),
/// the addition `|w|^2 + |q|^2` rounds by at most `8uM^2` and the last
/// fused step by `16uM^2`: in all `80 uM^2 + O(u^2 M^2)`, so the slack `T =
/// 2048 uM^2` of [`screen_slack`] still exceeds twice the error more than
/// twelvefold. Values below 0 are raised to 0 (the exact distance is never
/// negative, so this only shrinks the error) and NaN (padding) stays NaN,
/// above every key. Candidates are measured exactly for both signs and
/// chosen as the two separate searches would.
///
/// Falls back to two [`argmin_sq_dist_screened`] calls where the screen
/// cannot be trusted or this kernel has no such code (`kernel` other than
/// [`Kernel::AVX512_F32`]).
///
/// # Panics
/// If the arrays differ in length.
pub fn winner_dot_screened(
    kernel: Kernel,
    w: Weights<'_>,
    s: Weights32<'_>,
    norms: &[f32],
    q: [f64; 4],
    nearest: bool,
) -> (usize, f64, bool) {
    let kernel = kernel.runnable();
    let n = w.x.len();
    assert!(norms.len() == n && s.x.len() == n, "norms or f32 weights differ in length from the weights");
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::AVX512_F32 {
        if let Some(slack) = screen_slack(s.max_abs, q) {
            // SAFETY: AVX-512F is present (`runnable()` above); lengths
            // checked above.
            if let Some(r) = unsafe { avx512_dot(&w, &s, norms, q, slack, nearest) } {
                return r;
            }
        }
    }
    let (i, d) = argmin_sq_dist_screened(kernel, w, Some(s), q);
    if !nearest {
        return (i, d, false);
    }
    let (j, e) = argmin_sq_dist_screened(kernel, w, Some(s), [-q[0], -q[1], -q[2], -q[3]]);
    if e < d {
        (j, e, true)
    } else {
        (i, d, false)
    }
}
