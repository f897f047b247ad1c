//! Times the tile index against the screened winner search.
//!
//! `cargo run --release --example tiles_probe -- [SIDE [LAYERS [EPOCHS]]]`
//! (default a 30 x 30 map trained to convergence on the paper's spiral
//! data).
use jointsom_core::som::tiles::TileIndex;
use jointsom_core::som::winner::Weights;
use jointsom_core::som::{train, SignMode, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;
fn main() {
    let data = spiral_cap(5000, 90f64.to_radians());
    let side: usize = std::env::args().nth(1).and_then(|v| v.parse().ok()).unwrap_or(30);
    let layers: usize = std::env::args().nth(2).and_then(|v| v.parse().ok()).unwrap_or(1);
    let epochs: usize = std::env::args().nth(3).and_then(|v| v.parse().ok()).unwrap_or(1000);
    let params =
        SomParams { lattice: jointsom_core::som::Lattice { rows: side, cols: side, layers }, max_epochs: epochs, ..SomParams::default() };
    let (som, _) = train(&params, &data, 0, &mut |_| true).unwrap();
    let p = som.prototypes();
    let (x, y, z, w): (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) = (
        p.iter().map(|q| q.x).collect(),
        p.iter().map(|q| q.y).collect(),
        p.iter().map(|q| q.z).collect(),
        p.iter().map(|q| q.w).collect(),
    );
    let ix = TileIndex::build(som.lattice(), Weights { x: &x, y: &y, z: &z, w: &w }, som.len()).unwrap();
    println!("tiles {}", ix.tiles());
    let mut some = 0;
    let t = Instant::now();
    for q in &data {
        if ix.winner(q.to_array(), false).is_some() {
            some += 1;
        }
    }
    println!("answered {some}/{} in {:?} per query", data.len(), t.elapsed() / data.len() as u32);
    let t = Instant::now();
    for q in &data {
        std::hint::black_box(som.winner_screened(*q, SignMode::Strict));
    }
    println!("screen {:?}", t.elapsed() / data.len() as u32);
    // Limb directions over the whole sphere (the benchmark's queries).
    let sphere: Vec<_> = (0..20000)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 20000.0;
            let phi = i as f64 * 2.399963;
            let r = (1.0 - z * z).sqrt();
            jointsom_core::quat::Quat::shortest_arc(
                jointsom_core::quat::Vec3::X,
                jointsom_core::quat::Vec3::new(z, r * phi.cos(), r * phi.sin()),
            )
        })
        .collect();
    for nearest in [false, true] {
        let mut some = 0;
        let t = Instant::now();
        for q in &sphere {
            if ix.winner(q.to_array(), nearest).is_some() {
                some += 1;
            }
        }
        println!("sphere nearest={nearest}: answered {some}/{} in {:?}", sphere.len(), t.elapsed() / sphere.len() as u32);
    }
}
