//! Times training on the paper's data, in nanoseconds per pattern presentation.
//!
//! `cargo run --release --example train_speed -- SIDE EPOCHS [REPEATS]`
//! prints the median of REPEATS fits (default 1).
//! `JOINTSOM_PROBE_DATA=train.bin` reads raw little-endian f64 `(x, y, z,
//! w)` rows instead of the built-in spiral (for example the Python
//! benchmark's `sample_cone(5000, 90, rng=0)`, written with `tofile`).

use jointsom_core::quat::Quat;
use jointsom_core::som::{train, Lattice, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer")).collect();
    let (side, epochs) = (args.first().copied().unwrap_or(10), args.get(1).copied().unwrap_or(1000));
    let data: Vec<Quat> = match std::env::var("JOINTSOM_PROBE_DATA") {
        Ok(p) => std::fs::read(p)
            .expect("readable file")
            .chunks_exact(32)
            .map(|c| {
                let f = |i: usize| f64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap());
                Quat::from_xyzw(f(0), f(1), f(2), f(3))
            })
            .collect(),
        Err(_) => spiral_cap(5000, std::f64::consts::FRAC_PI_2),
    };
    let n = data.len();
    let params = SomParams { lattice: Lattice::grid(side, side), max_epochs: epochs, ..SomParams::default() };
    let repeats = args.get(2).copied().unwrap_or(1).max(1);
    let mut times = Vec::with_capacity(repeats);
    let mut summary = None;
    for _ in 0..repeats {
        let t = Instant::now();
        summary = Some(train(&params, &data, 0, &mut |_| true).unwrap().1);
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let (dt, summary) = (times[repeats / 2], summary.unwrap());
    println!(
        "{side}x{side}: {} epochs, converged {}, {:.1} ns per presentation",
        summary.n_epochs,
        summary.converged,
        dt / (summary.n_epochs * n) as f64 * 1e9
    );
}
