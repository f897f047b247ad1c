//! The thread pool batch calls run on.
//!
//! By default batch functions use rayon's global pool (one thread per
//! core). [`set_num_threads`] gives them a dedicated pool of any size
//! instead (0 goes back to the default). Results never depend on the
//! thread count: every output row is computed from its input row alone,
//! and reductions (counts, first positions) are order-independent.

use crate::error::{invalid, Result};
use rayon::{ThreadPool, ThreadPoolBuilder};
use std::sync::{Arc, RwLock};

static POOL: RwLock<Option<Arc<ThreadPool>>> = RwLock::new(None);

/// Uses `n` threads for batch calls from now on (0: one per core, rayon's
/// global pool).
///
/// # Errors
/// The pool could not be started.
pub fn set_num_threads(n: usize) -> Result<()> {
    let pool = if n == 0 {
        None
    } else {
        let p = ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("jointsom-{i}"))
            .build()
            .map_err(|e| invalid("threads", "a thread pool the system can start", e))?;
        Some(Arc::new(p))
    };
    *POOL.write().unwrap_or_else(|e| e.into_inner()) = pool;
    Ok(())
}

/// Threads batch calls use now.
pub fn num_threads() -> usize {
    match &*POOL.read().unwrap_or_else(|e| e.into_inner()) {
        Some(p) => p.current_num_threads(),
        None => rayon::current_num_threads(),
    }
}

/// Runs `f` on the configured pool (its parallel iterators use that pool).
pub fn install<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = POOL.read().unwrap_or_else(|e| e.into_inner()).clone();
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}
