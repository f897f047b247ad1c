//! The one-pass query screen (`Som::winner` on AVX-512) against one exact
//! search per sign (`Som::winner_two_pass`): bit-identical index, distance
//! and sign on random, trained, tied, scaled and sign-symmetric maps.

use jointsom_core::quat::Quat;
use jointsom_core::simd::Level;
use jointsom_core::som::tiles::TileIndex;
use jointsom_core::som::winner::{Kernel, Weights};
use jointsom_core::som::{train, Lattice, SignMode, Som, SomParams};
use jointsom_core::synthetic::spiral_cap;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn rand_quat(rng: &mut Pcg64Mcg, scale: f64) -> Quat {
    Quat::from_xyzw(
        rng.random_range(-1.0..1.0) * scale,
        rng.random_range(-1.0..1.0) * scale,
        rng.random_range(-1.0..1.0) * scale,
        rng.random_range(-1.0..1.0) * scale,
    )
}

fn check(som: &Som, queries: &[Quat]) {
    for &q in queries {
        for mode in [SignMode::Strict, SignMode::Nearest] {
            let a = som.winner(q, mode);
            let b = som.winner_two_pass(q, mode);
            assert_eq!((a.index, a.dist2.to_bits(), a.flipped), (b.index, b.dist2.to_bits(), b.flipped), "query {q:?} mode {mode:?}");
        }
    }
}

fn queries(rng: &mut Pcg64Mcg, protos: &[Quat]) -> Vec<Quat> {
    let mut qs: Vec<Quat> = (0..3000).map(|_| rand_quat(rng, 1.0)).collect();
    // Exactly on prototypes, on their negatives, halfway between two.
    for (i, &p) in protos.iter().enumerate().take(200) {
        qs.push(p);
        qs.push(-p);
        let o = protos[(i * 7 + 3) % protos.len()];
        qs.push(Quat::from_xyzw((p.x + o.x) / 2.0, (p.y + o.y) / 2.0, (p.z + o.z) / 2.0, (p.w + o.w) / 2.0));
    }
    qs.push(Quat::from_xyzw(0.0, 0.0, 0.0, 1.0));
    qs.push(Quat::from_xyzw(0.0, 0.0, 0.0, 0.0));
    qs.push(Quat::from_xyzw(1e-30, 0.0, 0.0, 0.0));
    qs
}

fn maps() -> Vec<Som> {
    let mut rng = Pcg64Mcg::seed_from_u64(11);
    let mut out = Vec::new();
    for (n, scale) in [(900, 1.0), (100, 0.1), (37, 1.0), (16, 3.0), (1000, 1e-6), (256, 1e6)] {
        let protos: Vec<Quat> = (0..n).map(|_| rand_quat(&mut rng, scale)).collect();
        let side = (n as f64).sqrt() as usize;
        let lattice = if side * side == n { Lattice::grid(side, side) } else { Lattice::grid(1, n) };
        out.push(Som::from_prototypes(lattice, &protos).unwrap());
    }
    // Ties: every prototype twice, and each with its negative (sign ties).
    let base: Vec<Quat> = (0..50).map(|_| rand_quat(&mut rng, 1.0)).collect();
    let dup: Vec<Quat> = base.iter().flat_map(|&p| [p, p]).collect();
    out.push(Som::from_prototypes(Lattice::grid(10, 10), &dup).unwrap());
    let sym: Vec<Quat> = base.iter().flat_map(|&p| [p, -p]).collect();
    out.push(Som::from_prototypes(Lattice::grid(10, 10), &sym).unwrap());
    // A trained map (the paper's headline set-up, fewer patterns).
    let data = spiral_cap(1500, 90f64.to_radians());
    let (fitted, _) = train(&SomParams { max_epochs: 300, ..SomParams::default() }, &data, 3, &mut |_| true).unwrap();
    out.push(fitted);
    // Trained 3-D and large maps: the tile index answers most queries.
    for lattice in [Lattice::cube(10, 10, 9), Lattice::grid(60, 60), Lattice::grid(12, 12)] {
        let p = SomParams { lattice, max_epochs: 200, ..SomParams::default() };
        out.push(train(&p, &data, 4, &mut |_| true).unwrap().0);
    }
    out
}

/// The tile index of `som` at every SIMD level against one exact search
/// per sign: every answer bit for bit, and more than `1 / min_share` of
/// the queries answered (the others fall back to the full search).
fn check_index_levels(som: &Som, qs: &[Quat], min_share: usize, what: &str) {
    let w = som.prototypes();
    let col = |f: fn(&Quat) -> f64| w.iter().map(f).collect::<Vec<f64>>();
    let (x, y, z, ww) = (col(|q| q.x), col(|q| q.y), col(|q| q.z), col(|q| q.w));
    let ix = TileIndex::build(som.lattice(), Weights { x: &x, y: &y, z: &z, w: &ww }, som.len()).unwrap();
    for nearest in [false, true] {
        let mode = if nearest { SignMode::Nearest } else { SignMode::Strict };
        let want: Vec<_> = qs.iter().map(|&q| som.winner_two_pass(q, mode)).collect();
        for level in Level::available() {
            let mut answered = 0;
            for (q, b) in qs.iter().zip(&want) {
                if let Some((i, d, f)) = ix.winner_at(level, q.to_array(), nearest) {
                    answered += 1;
                    assert_eq!(
                        (i as u32, d.to_bits(), f),
                        (b.index, b.dist2.to_bits(), b.flipped),
                        "{what} {level:?} nearest {nearest} q {q:?}"
                    );
                }
            }
            assert!(answered * min_share > qs.len(), "{what} {level:?} {nearest}: {answered} of {}", qs.len());
        }
    }
}

#[test]
fn one_pass_equals_two_searches_on_every_map() {
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    for som in maps() {
        let qs = queries(&mut rng, &som.prototypes());
        check(&som, &qs);
    }
}

#[test]
fn the_tile_index_answers_trained_maps_and_agrees() {
    let data = spiral_cap(3000, 90f64.to_radians());
    let (som, _) = train(&SomParams::default(), &data, 1, &mut |_| true).unwrap();
    let p = som.prototypes();
    let (x, y, z, w): (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) = (
        p.iter().map(|q| q.x).collect(),
        p.iter().map(|q| q.y).collect(),
        p.iter().map(|q| q.z).collect(),
        p.iter().map(|q| q.w).collect(),
    );
    let ix = TileIndex::build(som.lattice(), Weights { x: &x, y: &y, z: &z, w: &w }, som.len()).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let mut answered = 0;
    for q in queries(&mut rng, &p) {
        for nearest in [false, true] {
            if let Some((i, d, f)) = ix.winner(q.to_array(), nearest) {
                answered += 1;
                let b = som.winner_two_pass(q, if nearest { SignMode::Nearest } else { SignMode::Strict });
                assert_eq!((i as u32, d.to_bits(), f), (b.index, b.dist2.to_bits(), b.flipped));
            }
        }
    }
    // Most queries are answered by the index (not the fallback).
    assert!(answered > 5000, "{answered}");
}

#[test]
fn the_tile_index_answers_maps_with_padded_tiles() {
    // 50 x 50 gives 13 x 13 = 169 tiles, padded to 176: padding must not
    // poison the nearest-sign pass (it once made every query fall back).
    let data = spiral_cap(3000, 90f64.to_radians());
    let p = SomParams { lattice: Lattice::grid(50, 50), max_epochs: 60, ..SomParams::default() };
    let (som, _) = train(&p, &data, 1, &mut |_| true).unwrap();
    let w = som.prototypes();
    let col = |f: fn(&Quat) -> f64| w.iter().map(f).collect::<Vec<f64>>();
    let (x, y, z, ww) = (col(|q| q.x), col(|q| q.y), col(|q| q.z), col(|q| q.w));
    let ix = TileIndex::build(som.lattice(), Weights { x: &x, y: &y, z: &z, w: &ww }, som.len()).unwrap();
    assert!(!ix.tiles().is_multiple_of(8));
    let answered = data.iter().filter(|q| ix.winner(q.to_array(), true).is_some()).count();
    assert!(answered * 10 > data.len() * 9, "{answered} of {}", data.len());
    for q in &data[..500] {
        if let Some((i, d, f)) = ix.winner(q.to_array(), true) {
            let b = som.winner_two_pass(*q, SignMode::Nearest);
            assert_eq!((i as u32, d.to_bits(), f), (b.index, b.dist2.to_bits(), b.flipped));
        }
    }
}

#[test]
fn every_simd_level_of_the_tile_index_gives_the_same_answers() {
    let mut rng = Pcg64Mcg::seed_from_u64(13);
    // Trained maps: 30 x 30, 50 x 50 (169 tiles, padded) and 3-D.
    for (lattice, epochs) in [(Lattice::grid(30, 30), 40), (Lattice::grid(50, 50), 60), (Lattice::cube(10, 10, 9), 40)] {
        let data = spiral_cap(3000, 90f64.to_radians());
        let p = SomParams { lattice, max_epochs: epochs, ..SomParams::default() };
        let (som, _) = train(&p, &data, 2, &mut |_| true).unwrap();
        let qs = queries(&mut rng, &som.prototypes());
        check_index_levels(&som, &qs, 2, &format!("{lattice:?}"));
    }
}

#[test]
fn every_kernel_gives_the_same_winners() {
    let mut rng = Pcg64Mcg::seed_from_u64(6);
    for mut som in maps() {
        let qs = queries(&mut rng, &som.prototypes());
        let want: Vec<_> = qs.iter().map(|&q| som.winner(q, SignMode::Nearest)).collect();
        for k in Kernel::available() {
            som.set_kernel(k).unwrap();
            for (q, w) in qs.iter().zip(&want) {
                let got = som.winner(*q, SignMode::Nearest);
                assert_eq!((got.index, got.dist2.to_bits(), got.flipped), (w.index, w.dist2.to_bits(), w.flipped));
            }
        }
    }
}

#[test]
fn the_tile_index_keeps_the_lowest_index_of_exact_ties_on_3d_maps() {
    // Training with learning rate 1 copies a pattern into whole
    // neighbourhoods, so trained maps have exact ties; the winner is then
    // the lowest node index. On 3-D lattices the index orders a tile's
    // members in 2 x 2 x 2 cubes, so each block of 8 must still ascend by
    // index where cubes are cut by the tile's edges (odd sides, one-layer
    // tiles). Nodes copy a near node's weight (along one axis, at random,
    // or across cubes), and the queries sit exactly on the copied weights.
    let data = spiral_cap(3000, 90f64.to_radians());
    let mut rng = Pcg64Mcg::seed_from_u64(17);
    for lattice in [Lattice::cube(10, 10, 9), Lattice::cube(12, 12, 12), Lattice::cube(7, 9, 5)] {
        let p = SomParams { lattice, max_epochs: 60, ..SomParams::default() };
        let (trained, _) = train(&p, &data, 2, &mut |_| true).unwrap();
        for axis in 0..5 {
            let mut w = trained.prototypes();
            for i in 0..lattice.len() {
                let (r, c, l) = lattice.coords(i);
                let from = match axis {
                    0 if r % 2 == 1 => Some(i - lattice.cols),
                    1 if c % 2 == 1 => Some(i - 1),
                    2 if l % 2 == 1 => Some(i - lattice.rows * lattice.cols),
                    // A random node at most 2 steps away along each axis
                    // (ties across the cubes of a tile, in either order).
                    3 if rng.random_range(0.0..1.0) < 0.3 => {
                        let near = |v: usize, n: usize, rng: &mut Pcg64Mcg| {
                            (v as i64 + rng.random_range(-2i64..=2)).clamp(0, n as i64 - 1) as usize
                        };
                        let (r2, c2, l2) =
                            (near(r, lattice.rows, &mut rng), near(c, lattice.cols, &mut rng), near(l, lattice.layers, &mut rng));
                        Some((l2 * lattice.rows + r2) * lattice.cols + c2)
                    }
                    // The next cube's node one row up: where a tile's
                    // cubes are cut (a one-layer tile), the two share a
                    // block with the higher index first.
                    4 if r % 2 == 1 && c + 2 < lattice.cols => Some(i - lattice.cols + 2),
                    _ => None,
                };
                if let Some(f) = from {
                    w[i] = w[f];
                }
            }
            let som = Som::from_prototypes(lattice, &w).unwrap();
            let mut qs: Vec<Quat> = w.iter().step_by(3).copied().collect();
            qs.extend(w.iter().step_by(7).map(|q| Quat::from_xyzw(q.x + 1e-3 * rng.random_range(-0.5..0.5), q.y, q.z, q.w)));
            check_index_levels(&som, &qs, 4, &format!("{lattice:?} axis {axis}"));
        }
    }
}
