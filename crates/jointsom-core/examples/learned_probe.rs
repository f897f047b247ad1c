//! Times the learned constraint's queries and prints a checksum of their answers.
//!
//! The set-up is the benchmark's (30 x 30 map, 5000 cone samples of 90
//! degrees, limb directions over the whole sphere): `cargo run --release
//! --example learned_probe -- [REPEATS]`. The checksum shows that a speed
//! change did not change the answers.
//! `-- REPEATS valid|invalid|correct` times one kind of query alone (for
//! profiling); `JOINTSOM_PROBE_DATA=train.bin,queries.bin` reads raw
//! little-endian f64 `(x, y, z, w)` rows instead of the built-in spiral and
//! sphere; `JOINTSOM_PROBE_REACH` sets the reach, `JOINTSOM_PROBE_K` the
//! neighbours per hull. `-- REPEATS batch`
//! times 1,000,000 (`JOINTSOM_PROBE_BATCH`) limb directions uniform over
//! the sphere on all cores, row by row
//! (`batch::map`) against the Morton-ordered batch (`correct_all`), on
//! `JOINTSOM_PROBE_THREADS` threads (default: one per core). `-- REPEATS
//! split` times the valid and the invalid queries of the query set apart,
//! each as one Morton-ordered batch (on one thread unless
//! `JOINTSOM_PROBE_THREADS` says otherwise; `JOINTSOM_PROBE_ONLY=valid` or
//! `invalid` times one of them).
//! `JOINTSOM_PROBE_SORT=BITS` with `valid` or `correct`: 200,000 such
//! directions instead of the built-in set, sorted by the top `BITS` of
//! their Morton keys (0: unsorted).
use jointsom_core::learned::{LearnedConstraint, LearnedParams};
use jointsom_core::quat::{Quat, Vec3};
use jointsom_core::som::{train, SignMode, SomParams};
use jointsom_core::synthetic::spiral_cap;
use std::time::Instant;

fn main() {
    // JOINTSOM_PROBE_DATA=train.bin,queries.bin: raw little-endian f64
    // (x, y, z, w) rows instead of the built-in spiral and sphere.
    let files = std::env::var("JOINTSOM_PROBE_DATA").ok();
    let read = |p: &str| -> Vec<Quat> {
        let b = std::fs::read(p).expect("readable file");
        b.chunks_exact(32)
            .map(|c| {
                let f = |i: usize| f64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap());
                Quat::from_xyzw(f(0), f(1), f(2), f(3))
            })
            .collect()
    };
    let data = match &files {
        Some(f) => read(f.split(',').next().unwrap()),
        None => spiral_cap(5000, 90f64.to_radians()),
    };
    let reach = std::env::var("JOINTSOM_PROBE_REACH").ok().and_then(|r| r.parse().ok()).unwrap_or(4);
    let k = std::env::var("JOINTSOM_PROBE_K").ok().and_then(|r| r.parse().ok()).unwrap_or(16);
    // JOINTSOM_PROBE_MODEL=protos.bin,owners.bin,rows,cols,layers,margin: a
    // map and owners dumped from Python (f64 rows, u32 owners).
    let lc = if let Ok(m) = std::env::var("JOINTSOM_PROBE_MODEL") {
        let f: Vec<&str> = m.split(',').collect();
        let protos = read(f[0]);
        let owners: Vec<u32> = std::fs::read(f[1]).unwrap().chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        let n = |i: usize| f[i].parse::<usize>().unwrap();
        let lattice = jointsom_core::som::Lattice { rows: n(2), cols: n(3), layers: n(4) };
        let som = jointsom_core::som::Som::from_prototypes(lattice, &protos).unwrap();
        let margin: f64 = f[5].parse().unwrap();
        LearnedConstraint::new(som, data.clone(), &owners, LearnedParams { k, reach, margin, ..LearnedParams::default() }).unwrap()
    } else {
        let (som, _) = train(&SomParams::default(), &data, 0, &mut |_| true).unwrap();
        let owners: Vec<u32> = data.iter().map(|&q| som.winner(q, SignMode::Nearest).index).collect();
        LearnedConstraint::new(som, data.clone(), &owners, LearnedParams { k, reach, ..LearnedParams::default() }).unwrap()
    };
    let n = 20_000;
    let mut sphere: Vec<Quat> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let phi = i as f64 * 2.399_963_229_728_653;
            let r = (1.0 - z * z).sqrt();
            Quat::shortest_arc(Vec3::X, Vec3::new(z, r * phi.cos(), r * phi.sin()))
        })
        .collect();
    if let Some(f) = &files {
        sphere = read(f.split(',').nth(1).unwrap());
    }
    let n = sphere.len();
    let reps = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(5usize);
    if std::env::args().nth(2).as_deref() == Some("batch") {
        if let Some(t) = std::env::var("JOINTSOM_PROBE_THREADS").ok().and_then(|v| v.parse().ok()) {
            jointsom_core::parallel::set_num_threads(t).unwrap();
        }
        // Shortest arcs to uniform limb directions (normalised Gaussian
        // 3-vectors, Box-Muller on a fixed xorshift stream), as the
        // benchmark's `sample_sphere`.
        let mut s = 0x9e37_79b9_7f4a_7c15_u64;
        let mut u = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let mut g = || (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos();
        let n: usize = std::env::var("JOINTSOM_PROBE_BATCH").ok().and_then(|v| v.parse().ok()).unwrap_or(1_000_000);
        let q: Vec<Quat> = (0..n).map(|_| Quat::shortest_arc(Vec3::X, Vec3::new(g(), g(), g()).try_normalize().unwrap())).collect();
        let valid = lc.is_valid_all(&q).iter().filter(|&&v| v).count();
        println!("{valid} of {} valid", q.len());
        let mut t = vec![Vec::new(); 4];
        for _ in 0..reps {
            let mut time = |k: usize, f: &dyn Fn()| {
                let s = Instant::now();
                f();
                t[k].push(q.len() as f64 / s.elapsed().as_secs_f64() / 1e6);
            };
            use jointsom_core::parallel::install;
            time(0, &|| drop(std::hint::black_box(install(|| jointsom_core::batch::map(&q, |r| lc.is_valid(*r))))));
            time(1, &|| drop(std::hint::black_box(install(|| lc.is_valid_all(&q)))));
            time(2, &|| drop(std::hint::black_box(install(|| jointsom_core::batch::map(&q, |r| lc.correct(*r))))));
            time(3, &|| drop(std::hint::black_box(install(|| lc.correct_all(&q)))));
        }
        for (name, v) in
            ["is_valid, row order", "is_valid_all (Morton order)", "correct, row order", "correct_all (Morton order)"].iter().zip(&mut t)
        {
            v.sort_by(f64::total_cmp);
            println!("{name}: max {:.2} median {:.2} M/s", v[v.len() - 1], v[v.len() / 2]);
        }
        return;
    }
    if std::env::args().nth(2).as_deref() == Some("split") {
        // Morton-ordered batches (`is_valid_all`, `correct_all`) of the
        // valid and of the invalid queries of the query set, timed apart,
        // on JOINTSOM_PROBE_THREADS threads (default 1);
        // JOINTSOM_PROBE_ONLY=valid|invalid times one of them.
        jointsom_core::parallel::set_num_threads(std::env::var("JOINTSOM_PROBE_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(1))
            .unwrap();
        let (ins, outs): (Vec<Quat>, Vec<Quat>) = sphere.iter().partition(|&&q| lc.is_valid(q));
        let only = std::env::var("JOINTSOM_PROBE_ONLY").ok();
        for (name, set) in [("valid", &ins), ("invalid", &outs)] {
            if only.as_deref().is_some_and(|o| o != name) {
                continue;
            }
            let mut b = (f64::INFINITY, f64::INFINITY);
            for _ in 0..reps {
                let t = Instant::now();
                std::hint::black_box(jointsom_core::parallel::install(|| lc.is_valid_all(set)));
                b.0 = b.0.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                std::hint::black_box(jointsom_core::parallel::install(|| lc.correct_all(set)));
                b.1 = b.1.min(t.elapsed().as_secs_f64());
            }
            let mut e = f64::INFINITY;
            for _ in 0..reps {
                let t = Instant::now();
                std::hint::black_box(jointsom_core::parallel::install(|| jointsom_core::batch::map_coherent(set, |r| r.w)));
                e = e.min(t.elapsed().as_secs_f64());
            }
            println!("  map_coherent of nothing: {:.0} ns per query", e / set.len() as f64 * 1e9);
            // A checksum of the batch's answers (hints passed from query
            // to query), position-weighted so that repeated queries do not
            // cancel, to compare builds.
            let mut hash = 0u64;
            for (i, c) in jointsom_core::parallel::install(|| lc.correct_all(set)).iter().enumerate() {
                for v in c.to_array() {
                    hash = hash.rotate_left(7) ^ v.to_bits().wrapping_mul(2 * i as u64 + 1);
                }
            }
            println!("  {name}: correct_all answers {hash:016x}");
            println!(
                "  {name}: is_valid_all {:.0} ns, correct_all {:.0} ns per query, {} thread(s)",
                b.0 / set.len() as f64 * 1e9,
                b.1 / set.len() as f64 * 1e9,
                jointsom_core::parallel::num_threads()
            );
        }
        return;
    }
    if let Some(mode) = std::env::args().nth(2) {
        let mut set: Vec<Quat> = sphere.iter().copied().filter(|&q| lc.is_valid(q) == (mode == "valid")).collect();
        if let Ok(bits) = std::env::var("JOINTSOM_PROBE_SORT") {
            let bits: u32 = bits.parse().unwrap();
            let mut s = 0x9e37_79b9_7f4a_7c15_u64;
            let mut u = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let mut g = || (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos();
            let q: Vec<Quat> =
                (0..200_000).map(|_| Quat::shortest_arc(Vec3::X, Vec3::new(g(), g(), g()).try_normalize().unwrap())).collect();
            set = q.into_iter().filter(|&q| lc.is_valid(q) == (mode == "valid")).collect();
            if bits > 0 {
                set.sort_by_key(|q| jointsom_core::batch::morton_key(q) >> (30 - bits));
            }
        }
        let t = Instant::now();
        let mut c = 0;
        for _ in 0..reps {
            if mode == "correct" {
                for &q in &set {
                    std::hint::black_box(lc.correct(q));
                }
            } else {
                c += set.iter().filter(|&&q| lc.is_valid(q)).count();
            }
        }
        println!("{mode}: {:.0} ns per query ({c})", t.elapsed().as_secs_f64() / (reps * set.len()) as f64 * 1e9);
        return;
    }
    let mut best = (f64::INFINITY, f64::INFINITY);
    let (mut valid, mut hash) = (0usize, 0u64);
    for _ in 0..reps {
        let t = Instant::now();
        valid = sphere.iter().filter(|&&q| lc.is_valid(q)).count();
        best.0 = best.0.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        hash = 0;
        for &q in &sphere {
            let c = lc.correct(q);
            for v in c.to_array() {
                hash = hash.rotate_left(5) ^ v.to_bits();
            }
        }
        best.1 = best.1.min(t.elapsed().as_secs_f64());
    }
    // JOINTSOM_PROBE_DUMP=file: each query's validity and correction as
    // five little-endian f64 (valid as 0/1, then x, y, z, w), to compare
    // two builds' answers beyond the checksum.
    if let Ok(f) = std::env::var("JOINTSOM_PROBE_DUMP") {
        let mut b = Vec::with_capacity(40 * n);
        for &q in &sphere {
            let c = lc.correct(q);
            for v in [f64::from(u8::from(lc.is_valid(q))), c.x, c.y, c.z, c.w] {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        std::fs::write(f, b).expect("writable dump file");
    }
    let (ins, outs): (Vec<Quat>, Vec<Quat>) = sphere.iter().partition(|&&q| lc.is_valid(q));
    for (name, set) in [("valid", &ins), ("invalid", &outs)] {
        let som = lc.som();
        let t = Instant::now();
        for &q in set.iter() {
            std::hint::black_box(som.winner(q, SignMode::Nearest));
        }
        let a = t.elapsed().as_secs_f64() / set.len() as f64 * 1e9;
        let t = Instant::now();
        for &q in set.iter() {
            std::hint::black_box(som.winner_screened(q, SignMode::Nearest));
        }
        let b = t.elapsed().as_secs_f64() / set.len() as f64 * 1e9;
        println!("  {name}: winner {a:.0} ns with tiles, {b:.0} ns screened");
    }
    for (name, set) in [("valid", &ins), ("invalid", &outs)] {
        let mut b = (f64::INFINITY, f64::INFINITY);
        for _ in 0..reps {
            let t = Instant::now();
            std::hint::black_box(set.iter().filter(|&&q| lc.is_valid(q)).count());
            b.0 = b.0.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            for &q in set.iter() {
                std::hint::black_box(lc.correct(q));
            }
            b.1 = b.1.min(t.elapsed().as_secs_f64());
        }
        println!("  {name} queries: is_valid {:.0} ns, correct {:.0} ns", b.0 / set.len() as f64 * 1e9, b.1 / set.len() as f64 * 1e9);
    }
    println!(
        "is_valid {:.0} ns ({:.2} M/s one core), correct {:.0} ns ({:.2} M/s); {valid} of {n} valid, answers {hash:016x}",
        best.0 / n as f64 * 1e9,
        n as f64 / best.0 / 1e6,
        best.1 / n as f64 * 1e9,
        n as f64 / best.1 / 1e6
    );
}
