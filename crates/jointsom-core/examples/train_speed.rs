//! Times training on the paper's data: `cargo run --release --example
//! train_speed -- SIDE EPOCHS` prints nanoseconds per pattern presentation.

use jointsom_core::quat::{Quat, Vec3};
use jointsom_core::som::{train, Lattice, SomParams};
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("integer")).collect();
    let (side, epochs) = (args.first().copied().unwrap_or(10), args.get(1).copied().unwrap_or(1000));
    let n = 5000;
    let cos_max = 0.0f64;
    let data: Vec<Quat> = (0..n)
        .map(|i| {
            let u = (i as f64 + 0.5) / n as f64;
            let cx = 1.0 - u * (1.0 - cos_max);
            let s = (1.0 - cx * cx).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()))
        })
        .collect();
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
