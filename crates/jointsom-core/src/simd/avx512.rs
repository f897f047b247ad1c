//! AVX-512 helpers shared by the vector code of several modules: the
//! stages of sorting networks over vectors of 8 `(key, index)` pairs
//! (`key` an f64, `index` a u64 lane), ordered by key, then index.

/// Lanes where `(ka, ia)` comes before `(kb, ib)`: smaller key, or equal
/// key and smaller index.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn lex_lt(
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
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn exchange(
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
pub(crate) const fn wants_max(k: usize, j: usize) -> u8 {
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

/// The earlier and the later pair of `(a, ia)` and `(b, ib)`, per lane.
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn min_max(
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
///
/// # Safety
/// The CPU supports AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn bitonic8(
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
