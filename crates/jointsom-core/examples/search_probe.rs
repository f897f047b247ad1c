//! Times the strict winner search against the dot-product screen on partly trained maps.
//!
//! Maps after 5, 35 and 60 epochs of the paper's schedule on the spiral
//! data (35: mid-way through the radius-4 phase), with counts of the near
//! ties the screens meet: `cargo run --release --example search_probe`.
use jointsom_core::som::{train, Lattice, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;

fn main() {
    let data = spiral_cap(5000, std::f64::consts::FRAC_PI_2);
    for epochs in [5usize, 35, 60] {
        let params = SomParams { lattice: Lattice::grid(30, 30), max_epochs: epochs, ..SomParams::default() };
        let (som, _) = train(&params, &data, 0, &mut |_| true).unwrap();
        let mut best = f64::INFINITY;
        let mut acc = 0usize;
        for _ in 0..20 {
            let t = Instant::now();
            for k in 0..data.len() {
                let q = data[(k * 2654435761) % data.len()];
                acc += som.winner_strict(q).0;
            }
            best = best.min(t.elapsed().as_secs_f64());
        }
        let mut best2 = f64::INFINITY;
        let mut acc2 = 0usize;
        let mut som = som;
        som.set_use_tiles(false);
        for _ in 0..20 {
            let t = Instant::now();
            for k in 0..data.len() {
                let q = data[(k * 2654435761) % data.len()];
                acc2 += som.winner(q, jointsom_core::som::SignMode::Strict).index as usize;
            }
            best2 = best2.min(t.elapsed().as_secs_f64());
        }
        assert_eq!(acc, acc2);
        let protos = som.prototypes();
        let (mut exact, mut near, mut runs) = (0usize, 0usize, 0usize);
        let (mut one, mut two) = (0usize, 0usize);
        for q in data.iter().take(1000) {
            let d: Vec<f64> = protos
                .iter()
                .map(|p| {
                    let a = p.to_array();
                    let b = q.to_array();
                    (0..4).map(|k| (a[k] - b[k]) * (a[k] - b[k])).sum::<f64>()
                })
                .collect();
            let m = d.iter().cloned().fold(f64::INFINITY, f64::min);
            let within = |v: f64| v <= m + 1.2e-4;
            exact += d.iter().filter(|&&v| v == m).count();
            near += d.iter().filter(|&&v| within(v)).count();
            // Runs of candidates (in index order) with bit-identical weights.
            let mut r = 0;
            let mut last = [f64::NAN; 4];
            for (p, _) in protos.iter().zip(&d).filter(|(_, &v)| within(v)) {
                if p.to_array() != last {
                    r += 1;
                    last = p.to_array();
                }
            }
            runs += r;
            // Candidates per lane of a 16-lane screen block.
            let mut lanes = [0usize; 16];
            for (i, _) in d.iter().enumerate().filter(|(_, &v)| within(v)) {
                lanes[i % 16] += 1;
            }
            let mx = *lanes.iter().max().unwrap();
            if mx <= 1 {
                one += 1;
            } else if mx <= 2 {
                two += 1;
            }
        }
        println!(
            "  per query: {:.1} exact ties, {:.1} within T, {:.1} distinct-weight runs; max per lane 1: {one}, 2: {two} of 1000",
            exact as f64 / 1000.0,
            near as f64 / 1000.0,
            runs as f64 / 1000.0
        );
        println!(
            "after {epochs} epochs: {:.1} ns per strict search, {:.1} ns by the dot screen",
            best / data.len() as f64 * 1e9,
            best2 / data.len() as f64 * 1e9
        );
    }
}
