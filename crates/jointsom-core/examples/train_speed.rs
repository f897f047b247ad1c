//! Times training on the paper's data: `cargo run --release --example
//! train_speed -- SIDE EPOCHS [REPEATS]` prints nanoseconds per pattern
//! presentation (the median of REPEATS fits, default 1).

use jointsom_core::som::{train, Lattice, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer")).collect();
    let (side, epochs) = (args.first().copied().unwrap_or(10), args.get(1).copied().unwrap_or(1000));
    let n = 5000;
    let data = spiral_cap(n, std::f64::consts::FRAC_PI_2);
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
