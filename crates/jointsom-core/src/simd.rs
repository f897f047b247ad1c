//! Which hand-written vector code the queries run: AVX-512F (8 lanes of
//! f64), AVX2 with FMA (4 lanes), or portable Rust. Every level gives
//! bit-identical answers (each kernel repeats the portable arithmetic lane
//! by lane, and tests compare every level this CPU has); only the speed
//! differs.

/// An instruction-set level of the query kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// Plain Rust (any CPU).
    Portable,
    /// AVX2 and FMA (x86-64 since about 2013; AMD Zen, Intel Haswell on).
    Avx2,
    /// AVX-512F (Intel Skylake-SP on, AMD Zen 4 on).
    Avx512,
}

impl Level {
    /// The fastest level this CPU supports, unless the environment variable
    /// `JOINTSOM_SIMD` names a lower available one (`portable`, `avx2`,
    /// `avx512`), for measurements. Read once per process.
    pub fn best() -> Level {
        static BEST: std::sync::OnceLock<Level> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| {
            let available = Level::available();
            let top = *available.last().expect("portable is always available");
            match std::env::var("JOINTSOM_SIMD") {
                Ok(want) => available.into_iter().find(|l| l.name() == want).unwrap_or(top),
                Err(_) => top,
            }
        })
    }

    /// Every level this CPU can run, lowest first (for tests that compare
    /// them).
    pub fn available() -> Vec<Level> {
        [Level::Portable, Level::Avx2, Level::Avx512].into_iter().filter(|l| l.supported()).collect()
    }

    /// Whether this CPU can run the level.
    #[inline]
    pub fn supported(self) -> bool {
        match self {
            Level::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// `portable`, `avx2` or `avx512`.
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }
}

/// AVX2 helpers shared by the kernels.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use std::arch::x86_64::*;

    /// The smallest of the 4 lanes (no NaN lanes).
    ///
    /// # Safety
    /// AVX2.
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
    /// AVX2.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn bits(v: __m256d) -> u8 {
        _mm256_movemask_pd(v) as u8
    }
}
