//! The log and exp maps at a point of the unit 3-sphere, and the tangent
//! vectors at a query of its nearest samples, batched (portable, AVX2 and
//! AVX-512 code giving the same bits).

use super::knn::Nearest;
use super::{LearnedConstraint, K_MAX};
use crate::quat::{Quat, Vec3};
#[cfg(target_arch = "x86_64")]
use crate::simd::avx2::{load_quat, transpose4};
use crate::simd::Level;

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

impl LearnedConstraint {
    pub(crate) fn local_tangents_excluding(&self, q: Quat, skip: Option<u32>) -> Vec<Vec3> {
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
    pub(crate) fn tangents_into(&self, q: Quat, near: &Nearest, buf: &mut [Vec3; K_MAX]) -> usize {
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
    pub(crate) fn tangents_norms(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], norms: &mut [f64]) {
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
    /// The CPU supports AVX-512F. (The sample indices in `idx` and the
    /// lengths of `idx`, `buf` and `norms` are checked.)
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn tangents_avx512(&self, q: Quat, idx: &[u32], buf: &mut [Vec3], norms: &mut [f64]) {
        self.parts_avx512(q, idx, buf, Some(norms));
    }

    /// The sign-aligned vector parts of `q* s` for the samples `idx` into
    /// `buf`, bit for bit as the scalar product gives them (for the
    /// inside test, which needs no log maps).
    pub(crate) fn vector_parts(&self, q: Quat, idx: &[u32], buf: &mut [Vec3]) {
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
    /// The CPU supports AVX-512F. (The sample indices in `idx` and the
    /// lengths of `idx`, `buf` and `norms` are checked.)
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
            // SAFETY: as above: lanes below n gather rows of the samples.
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
    /// The CPU supports AVX2 and FMA. (The sample indices in `idx` and the
    /// lengths of `idx`, `buf` and `norms` are checked.)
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
    pub(crate) fn local<'a>(&self, near: &'a Nearest) -> impl Iterator<Item = u32> + 'a {
        let (keys, index) = (&near.keys[..near.len], &near.index[..near.len]);
        // cos(a + L) with cos a = |q.s_1| (a: half the nearest angle) and
        // L = locality / 2, without trigonometry per call; at or past pi / 2
        // it is <= 0 and admits every candidate, as it should.
        let min_dot = match self.half_locality {
            // (No candidates at all, far from a sparse set: nothing to admit.)
            Some((cl, sl)) if !keys.is_empty() => {
                let c = (-keys[0]).min(1.0);
                c * cl - (1.0 - c * c).max(0.0).sqrt() * sl
            }
            _ => f64::NEG_INFINITY,
        };
        keys.iter().zip(index).enumerate().filter(move |(i, (key, _))| *i == 0 || -**key >= min_dot).map(|(_, (_, &j))| j)
    }
}

/// [`atan2_pos`] on 4 lanes: the same selects, products, sums and
/// quotients in the same order (no fused operations), so the same bits.
///
/// # Safety
/// The CPU supports AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
#[allow(clippy::excessive_precision)] // Cephes' published digits, as in atan2_pos
pub(crate) unsafe fn atan2_pos_avx2(y: std::arch::x86_64::__m256d, x: std::arch::x86_64::__m256d) -> std::arch::x86_64::__m256d {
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
