//! Which hand-written vector code runs: AVX-512F (8 lanes of f64), AVX2
//! with FMA (4 lanes), or portable Rust, chosen once per process for
//! everything (training, the winner search, the tile index and the learned
//! constraint) by [`Level::best`]. Every level gives bit-identical answers
//! (each kernel repeats the portable arithmetic lane by lane, and tests
//! compare every level this CPU has); only the speed differs.
//!
//! The environment variable `JOINTSOM_SIMD` (`portable`, `avx2`, `avx512`)
//! picks a lower level than the CPU's best, for measurements and for the
//! tests that rerun the suite at each level.
//!
//! Helpers shared by the vector code of several modules live in one file
//! per instruction set (`simd/avx2.rs`, `simd/avx512.rs`, crate-internal).

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;

/// An instruction-set level of the vector code.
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

    /// This level if this CPU can run it, else [`Level::Portable`] (the
    /// same answers, bit for bit): a `Level` value can be built by any
    /// caller, and running vector code the CPU lacks would be undefined
    /// behaviour.
    #[inline]
    pub fn runnable(self) -> Level {
        if self.supported() {
            self
        } else {
            Level::Portable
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
