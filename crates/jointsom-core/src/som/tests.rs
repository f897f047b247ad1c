//! Unit tests of the map and its training (bit-identity across kernels,
//! the stopping rule, the schedule).

use super::winner::Kernel;
use super::*;

#[test]
fn a_tolerance_stops_training_that_the_paper_rule_never_stops() {
    // 50 patterns per node: at the final learning rate some patterns on
    // the borders between nodes change winner in every epoch.
    let data = crate::synthetic::spiral_cap(5000, 1.2);
    let strict = SomParams { lattice: Lattice::grid(10, 10), max_epochs: 150, ..SomParams::default() };
    let (_, s) = train(&strict, &data, 4, &mut |_| true).unwrap();
    assert!(!s.converged && s.n_epochs == 150 && s.changed_last > 0, "{:?}", (s.converged, s.changed_last));
    let tol = 0.02;
    let loose = SomParams { tol, ..strict };
    let mut changes = Vec::new();
    let (som, s) = train(&loose, &data, 4, &mut |r| {
        changes.push(r.changed);
        true
    })
    .unwrap();
    assert!(s.converged && s.n_epochs < 150, "{} epochs", s.n_epochs);
    // It stops at the first epoch at the final neighbourhood within
    // the tolerance, and is the strict run cut there, bit for bit.
    let first = (1..changes.len()).find(|&t| changes[t] as f64 <= tol * 5000.0 && loose.at_final_neighbourhood(t)).unwrap();
    assert_eq!((first + 1, s.changed_last), (s.n_epochs, changes[first]));
    let (cut, _) = train(&SomParams { max_epochs: s.n_epochs, ..strict }, &data, 4, &mut |_| true).unwrap();
    assert_eq!(som.prototypes(), cut.prototypes());
    for bad in [-0.1, 1.0, f64::NAN] {
        let e = SomParams { tol: bad, ..strict }.check().unwrap_err().to_string();
        assert!(e.contains("tol"), "{e}");
    }
}

#[test]
fn small_maps_do_not_stop_while_one_neighbourhood_covers_them() {
    // A 4 x 4 map is inside every radius-4 neighbourhood: at lr = 1
    // each presentation puts all nodes on the pattern, the winners
    // (all tied) stay node 0, and the map would count as converged at
    // epoch 2 as a single point. It must go on to the final
    // neighbourhood and spread over the data.
    let data = crate::synthetic::spiral_cap(1500, 1.2);
    for lattice in [Lattice::grid(4, 4), Lattice::grid(5, 5), Lattice::cube(3, 3, 3)] {
        let params = SomParams { lattice, max_epochs: 400, ..SomParams::default() };
        let (som, summary) = train(&params, &data, 3, &mut |_| true).unwrap();
        assert!(summary.n_epochs > 30, "{lattice:?}: stopped at {}", summary.n_epochs);
        let p = som.prototypes();
        let spread = p.iter().map(|w| (w.dot(*w) - 2.0 * w.dot(p[0]) + p[0].dot(p[0])).max(0.0).sqrt()).fold(0.0, f64::max);
        assert!(spread > 0.3, "{lattice:?}: prototypes within {spread} of each other");
        let distinct = summary.winners.iter().collect::<std::collections::HashSet<_>>().len();
        assert!(distinct > lattice.len() / 2, "{lattice:?}: {distinct} nodes win");
    }
    let s = Schedule::default();
    assert_eq!(s.final_neighbourhood(), 0);
    assert_eq!(Schedule { radius_min: 1.5, ..s }.final_neighbourhood(), 1);
    assert_eq!(Schedule { radius_factor: 1.0, radius_initial: 2.5, ..s }.final_neighbourhood(), 2);
    let at = |lattice, t| SomParams { lattice, ..SomParams::default() }.at_final_neighbourhood(t);
    assert!(!at(Lattice::grid(30, 30), 29) && at(Lattice::grid(30, 30), 30));
    assert!(at(Lattice::grid(1, 1), 0) && !at(Lattice::grid(2, 2), 29) && at(Lattice::grid(2, 2), 30));
    // Radius 4 on a 2 x 2 map covers what the final radius 1 does.
    let wide = SomParams { lattice: Lattice::grid(2, 2), schedule: Schedule { radius_min: 1.0, ..s }, ..SomParams::default() };
    assert!(wide.at_final_neighbourhood(0) && !SomParams { lattice: Lattice::grid(3, 3), ..wide }.at_final_neighbourhood(0));
}

#[test]
fn schedule_matches_table_one() {
    let s = Schedule::default();
    let got: Vec<(f64, usize)> =
        [0, 9, 10, 19, 20, 30, 39, 40, 59, 60, 1000].iter().map(|&t| (s.learning_rate(t), s.neighbourhood(t))).collect();
    assert_eq!(
        got,
        vec![(1.0, 4), (1.0, 4), (0.5, 2), (0.5, 2), (0.25, 1), (0.125, 0), (0.125, 0), (0.0625, 0), (0.03125, 0), (0.02, 0), (0.02, 0)]
    );
}

#[test]
fn lattice_coords_round_trip() {
    let l = Lattice::cube(3, 4, 2);
    for i in 0..l.len() {
        let (r, c, la) = l.coords(i);
        assert_eq!((la * l.rows + r) * l.cols + c, i);
    }
    assert_eq!(l.chebyshev(0, l.len() - 1), 3);
}

#[test]
fn bad_params_name_the_field() {
    let mut p = SomParams::default();
    p.lattice.rows = 0;
    assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "rows", .. })));
    let mut p = SomParams::default();
    p.schedule.lr_factor = 1.5;
    assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "lr_factor", .. })));
    let p = SomParams { max_epochs: 0, ..SomParams::default() };
    assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "max_epochs", .. })));
    let p = SomParams { init_range: f64::NAN, ..SomParams::default() };
    assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "init_range", .. })));
}

#[test]
fn winners_map_into_matches_winners_for_any_thread_count() {
    let data = spiral(3000);
    let params = SomParams { lattice: Lattice::grid(12, 12), max_epochs: 5, ..SomParams::default() };
    let (som, _) = train(&params, &data, 4, &mut |_| true).unwrap();
    let qs: Vec<Quat> = (0..5000)
        .map(|i| {
            let t = i as f64 * 0.37;
            Quat::from_xyzw(t.sin(), (1.3 * t).cos(), (0.7 * t).sin(), 0.5 + t.cos()).try_normalize().unwrap()
        })
        .collect();
    for mode in [SignMode::Strict, SignMode::Nearest] {
        let want: Vec<isize> = som.winners(&qs, mode).iter().map(|w| w.index as isize).collect();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut got = vec![-1isize; qs.len()];
            pool.install(|| som.winners_map_into(&qs, mode, &mut got, |w| w.index as isize));
            assert_eq!(got, want, "{mode:?}, {threads} threads");
        }
    }
}

#[test]
fn winner_ties_go_to_lowest_index() {
    let p = [Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY];
    let som = Som::from_prototypes(Lattice::grid(1, 3), &p).unwrap();
    assert_eq!(som.winner_strict(Quat::IDENTITY).0, 0);
}

#[test]
fn nearest_sign_mode_finds_the_antipode() {
    let p = [Quat::IDENTITY, Quat::from_xyzw(1.0, 0.0, 0.0, 0.0)];
    let som = Som::from_prototypes(Lattice::grid(1, 2), &p).unwrap();
    let q = Quat::from_xyzw(0.0, 0.0, 0.0, -1.0);
    assert_eq!(som.winner(q, SignMode::Strict).index, 1);
    let w = som.winner(q, SignMode::Nearest);
    assert_eq!((w.index, w.dist2, w.flipped), (0, 0.0, true));
}

#[test]
fn empty_or_bad_data_is_rejected() {
    let p = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    assert_eq!(train(&p, &[], 0, &mut |_| true).unwrap_err(), Error::Empty { what: "training quaternions" });
    let bad = [Quat::IDENTITY, Quat::from_xyzw(0.0, f64::INFINITY, 0.0, 1.0)];
    assert_eq!(train(&p, &bad, 0, &mut |_| true).unwrap_err(), Error::NonFinite { what: "quaternion", index: 1 });
}

#[test]
fn every_kernel_trains_bit_identical_maps() {
    let circle: Vec<Quat> = (0..400)
        .map(|i| {
            let a = i as f64 * 0.37;
            Quat::from_xyzw(0.0, 0.5 * a.sin(), 0.5 * a.cos(), 1.0).try_normalize().unwrap()
        })
        .collect();
    let spiral = spiral(600);
    // Small, padded, 3-D and larger maps; the larger ones stop early
    // (many near-duplicate nodes, so the f32 screens' slow paths run).
    let runs = [
        (Lattice::grid(7, 9), 10_000, &circle),
        (Lattice::cube(3, 3, 3), 10_000, &circle),
        (Lattice::grid(1, 1), 50, &spiral),
        (Lattice::grid(7, 9), 300, &spiral),
        (Lattice::cube(3, 3, 3), 300, &spiral),
        (Lattice::grid(17, 19), 60, &spiral),
        (Lattice::grid(30, 30), 25, &spiral),
    ];
    for (lattice, max_epochs, data) in runs {
        let p = SomParams { lattice, max_epochs, ..SomParams::default() };
        let (want, ws) = train_with_kernel(&p, data, 5, Kernel::SCALAR, &mut |_| true).unwrap();
        if lattice.len() >= 300 {
            let mut distinct = ws.winners.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert!(distinct.len() >= lattice.len() / 3, "{lattice:?}: {} winners", distinct.len());
        }
        let bits = |som: &Som| -> Vec<[u64; 4]> { som.prototypes().iter().map(|q| q.to_array().map(f64::to_bits)).collect() };
        for k in Kernel::available() {
            let (got, gs) = train_with_kernel(&p, data, 5, k, &mut |_| true).unwrap();
            assert_eq!(bits(&got), bits(&want), "kernel {} lattice {lattice:?}", k.name());
            assert_eq!(gs, ws, "kernel {} lattice {lattice:?}", k.name());
            got.check_f32_copies();
            // Queries, both sign modes, agree too (index and distance bits).
            for q in data.iter().step_by(7) {
                for mode in [SignMode::Strict, SignMode::Nearest] {
                    let (a, b) = (got.winner(*q, mode), want.winner(*q, mode));
                    assert_eq!((a.index, a.dist2.to_bits(), a.flipped), (b.index, b.dist2.to_bits(), b.flipped));
                }
            }
        }
    }
}

/// A spiral over a hemisphere of limb directions, as in the benches.
fn spiral(n: usize) -> Vec<Quat> {
    use crate::quat::Vec3;
    (0..n)
        .map(|i| {
            let cx = 1.0 - (i as f64 + 0.5) / n as f64;
            let (s, phi) = ((1.0 - cx * cx).sqrt(), i as f64 * 2.399_963_229_728_653);
            Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()))
        })
        .collect()
}

impl Som {
    /// The f32 copies are the f64 weights rounded, and `max_abs` bounds
    /// every real node's components.
    fn check_f32_copies(&self) {
        let cols = [(&self.wx, &self.fx), (&self.wy, &self.fy), (&self.wz, &self.fz), (&self.ww, &self.fw)];
        for (w, f) in cols {
            assert_eq!(w.len(), f.len());
            for (a, b) in w.iter().zip(f.iter()) {
                assert_eq!((*a as f32).to_bits(), b.to_bits());
            }
            assert!(w[..self.n].iter().all(|c| c.abs() <= self.max_abs));
            assert!(w[self.n..].iter().all(|c| *c == f64::INFINITY));
        }
        // The norms: within Norms32's bound of the f64 weights' squared
        // norm (24 u M^2, M = max_abs), padding +inf.
        assert_eq!(self.sq32.len(), self.wx.len());
        let bound = 24.0 * 2f64.powi(-24) * self.max_abs * self.max_abs;
        for i in 0..self.n {
            let exact = self.wx[i] * self.wx[i] + self.wy[i] * self.wy[i] + self.wz[i] * self.wz[i] + self.ww[i] * self.ww[i];
            assert!((self.sq32[i] as f64 - exact).abs() <= bound, "node {i}: {} vs {exact}", self.sq32[i]);
        }
        assert!(self.sq32[self.n..].iter().all(|c| *c == f32::INFINITY));
    }
}

#[test]
fn f32_copies_follow_every_update() {
    let data = spiral(500);
    let p = SomParams { lattice: Lattice::cube(6, 7, 2), max_epochs: 40, ..SomParams::default() };
    let (som, summary) = train(&p, &data, 3, &mut |_| true).unwrap();
    assert!(summary.n_epochs > 10, "{summary:?}");
    som.check_f32_copies();
    let from = Som::from_prototypes(som.lattice(), &som.prototypes()).unwrap();
    from.check_f32_copies();
    assert_eq!(from, som);
}

#[test]
fn cancel_stops_training() {
    let p = SomParams { lattice: Lattice::grid(2, 2), ..SomParams::default() };
    let data = [Quat::IDENTITY, Quat::from_xyzw(0.0, 0.0, 1.0, 0.0)];
    assert_eq!(train(&p, &data, 0, &mut |_| false).unwrap_err(), Error::Cancelled);
}
