//! Times training on the paper's data: `cargo run --release --example
//! train_speed -- SIDE EPOCHS` prints nanoseconds per pattern presentation.

use jointsom_core::som::{train, Lattice, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer")).collect();
    let (side, epochs) = (args.first().copied().unwrap_or(10), args.get(1).copied().unwrap_or(1000));
    let n = 5000;
    let data = spiral_cap(n, std::f64::consts::FRAC_PI_2);
    let params = SomParams { lattice: Lattice::grid(side, side), max_epochs: epochs, ..SomParams::default() };
    let t = Instant::now();
    let (_, summary) = train(&params, &data, 0, &mut |_| true).unwrap();
    let dt = t.elapsed().as_secs_f64();
    println!(
        "{side}x{side}: {} epochs, converged {}, {:.1} ns per presentation",
        summary.n_epochs,
        summary.converged,
        dt / (summary.n_epochs * n) as f64 * 1e9
    );
}
