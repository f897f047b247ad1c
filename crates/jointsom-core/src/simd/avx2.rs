//! AVX2 helpers shared by the vector code of several modules.

use crate::quat::Quat;
use std::arch::x86_64::*;

/// The smallest of the 4 lanes (no NaN lanes).
///
/// # Safety
/// The CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub unsafe fn reduce_min(v: __m256d) -> f64 {
    let m = _mm256_min_pd(v, _mm256_permute2f128_pd::<1>(v, v));
    let m = _mm_min_pd(_mm256_castpd256_pd128(m), _mm_unpackhi_pd(_mm256_castpd256_pd128(m), _mm256_castpd256_pd128(m)));
    _mm_cvtsd_f64(m)
}

/// Lane bits of a comparison result (bit `i` for lane `i`).
///
/// # Safety
/// The CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub unsafe fn bits(v: __m256d) -> u8 {
    _mm256_movemask_pd(v) as u8
}

/// The lanes below `n` (`n < 4`) as an AVX2 load mask.
///
/// # Safety
/// The CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) unsafe fn tail_mask(n: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    let n = n as i64;
    _mm256_set_epi64x(-i64::from(n > 3), -i64::from(n > 2), -i64::from(n > 1), -i64::from(n > 0))
}

/// A quaternion's `(x, y, z, w)` in one vector.
///
/// # Safety
/// The CPU supports AVX.
#[target_feature(enable = "avx")]
#[inline]
pub(crate) unsafe fn load_quat(q: &Quat) -> std::arch::x86_64::__m256d {
    // SAFETY: `Quat` is `repr(C)`, four f64 in the order x, y, z, w.
    std::arch::x86_64::_mm256_loadu_pd((q as *const Quat).cast::<f64>())
}

/// Four rows `(x, y, z, w)` as four columns.
///
/// # Safety
/// The CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) unsafe fn transpose4(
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
