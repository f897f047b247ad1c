//! Criterion benches of training, winner search and the constraints on the paper's headline setting.
//!
//! 5000 cone quaternions (90 degrees about +x), a 30 x 30 map.

use criterion::{criterion_group, criterion_main, Criterion};
use jointsom_core::constraint::ConeConstraint;
use jointsom_core::learned::{LearnedConstraint, LearnedParams};
use jointsom_core::quat::{Quat, Vec3};
use jointsom_core::som::{train, SignMode, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let data = spiral_cap(5000, 90f64.to_radians());
    let params = SomParams::default();
    let (som, _) = train(&params, &data, 0, &mut |_| true).unwrap();

    c.bench_function("train_headline_to_convergence", |b| b.iter(|| train(&params, black_box(&data), 0, &mut |_| true).unwrap()));
    c.bench_function("winner_strict_900", |b| b.iter(|| som.winner(black_box(data[17]), SignMode::Strict)));
    c.bench_function("winner_nearest_900", |b| b.iter(|| som.winner(black_box(data[17]), SignMode::Nearest)));
    let owners: Vec<u32> = data.iter().map(|&q| som.winner(q, SignMode::Nearest).index).collect();
    let learned = LearnedConstraint::new(som.clone(), data.clone(), &owners, LearnedParams::default()).unwrap();
    let inside = Quat::from_axis_angle(Vec3::Z, 0.7);
    let outside = Quat::from_axis_angle(Vec3::Z, 2.0);
    c.bench_function("learned_is_valid_inside", |b| b.iter(|| learned.is_valid(black_box(inside))));
    c.bench_function("learned_is_valid_outside", |b| b.iter(|| learned.is_valid(black_box(outside))));
    c.bench_function("learned_correct_outside", |b| b.iter(|| learned.correct(black_box(outside))));
    let cone = ConeConstraint::new(Vec3::X, 90f64.to_radians()).unwrap();
    let far = Quat::from_axis_angle(Vec3::Z, 2.5);
    c.bench_function("cone_correct_one", |b| b.iter(|| cone.correct(black_box(far))));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
