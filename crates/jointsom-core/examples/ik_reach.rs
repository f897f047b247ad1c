//! Reaching with an arm under learned joint limits: the CCD loop of
//! `examples/ik_reach.py`, on the limits [`Skeleton::load`] reads.
//!
//! ```text
//! python examples/ik_reach.py --data ../shared/data --write-targets /tmp/ik
//! cargo run --release -p jointsom-core --example ik_reach -- /tmp/ik/cc-targets.json [--model SKELETON.json]
//! ```
//!
//! The targets file (`jointsom-ik-targets`, written by the Python script)
//! holds the chain's joint names, the iteration cap and tolerances, and per
//! target set the base pose (the rig above the chain), the start rotations
//! and the targets, with the Python script's answers. The model is the
//! skeleton file it names (next to it) unless `--model` says otherwise;
//! the chain's offsets are read from the model's rig.
//!
//! For each set, unconstrained and with the learned limits, every target is
//! solved alone and the example prints the share of final poses valid under
//! the learned model (every chain joint valid), the share reached, the
//! median and 90th-percentile reach error (rig units and share of the arm's
//! length), the median time of one solve and the median iterations, in the
//! Python script's table; then how many solves give Python's final
//! rotations, errors and iteration counts bit for bit. The loop is the
//! Python one operation for operation (the core's quaternion product,
//! rotation and normalisation, IEEE arithmetic in the same order, the
//! limits' `correct`, which [`Skeleton`] answers as Python does), so every
//! solve should match; the example exits with status 1 if one does not.
//!
//! Quaternions are scalar-last `(x, y, z, w)`, Hamilton product, active
//! rotations.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use jointsom_core::quat::{Quat, Vec3};
use jointsom_core::skeleton::Skeleton;
use serde_json::Value;

/// The chain: its joints in the model (root to tip) and the offsets of
/// each joint and of the effector from their parents (`offsets[0]`: the
/// first joint's from the posed base).
struct Chain {
    joints: Vec<usize>,
    offsets: Vec<Vec3>,
}

/// One reach problem.
struct Problem {
    base_p: Vec3,
    base_q: Quat,
    start: Vec<Quat>,
    target: Vec3,
}

/// What one solve ends with.
#[derive(Clone)]
struct Solve {
    local: Vec<Quat>,
    error: f64,
    iterations: usize,
}

struct Settings {
    iterations: usize,
    tol: f64,
    stall: f64,
    eps: f64,
}

fn norm3(v: Vec3) -> f64 {
    (v.x * v.x + v.y * v.y + v.z * v.z).sqrt()
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    Vec3::new(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)
}

fn div(v: Vec3, s: f64) -> Vec3 {
    Vec3::new(v.x / s, v.y / s, v.z / s)
}

/// World positions of the joints and the effector (`k + 1`) and world
/// rotations of the joints (`k`).
fn forward(chain: &Chain, base_p: Vec3, base_q: Quat, local: &[Quat]) -> (Vec<Vec3>, Vec<Quat>) {
    let k = local.len();
    let (mut p, mut q) = (base_p, base_q);
    let mut pos = Vec::with_capacity(k + 1);
    let mut rot = Vec::with_capacity(k);
    for (i, off) in chain.offsets.iter().enumerate() {
        p = p + q.rotate(*off);
        pos.push(p);
        if i < k {
            q = q * local[i];
            rot.push(q);
        }
    }
    (pos, rot)
}

/// The rotation taking the direction of `a` onto that of `b`, as
/// `shortest_arc` in the Python script: `(u x v, 1 + u . v)` normalised;
/// the identity when either is shorter than `eps`. Opposite directions:
/// the axis is undefined; this picks `u` crossed with the coordinate axis
/// least along it (the first on ties).
fn shortest_arc(a: Vec3, b: Vec3, eps: f64) -> Quat {
    let (na, nb) = (norm3(a), norm3(b));
    if !(na > eps && nb > eps) {
        return Quat::IDENTITY;
    }
    let (u, v) = (div(a, na), div(b, nb));
    let d = u.x * v.x + u.y * v.y + u.z * v.z;
    let w = 1.0 + d;
    let q = if w <= 1e-12 {
        let m = [u.x.abs(), u.y.abs(), u.z.abs()];
        let mut axis = 0;
        for i in 1..3 {
            if m[i] < m[axis] {
                axis = i;
            }
        }
        let mut e = [0.0; 3];
        e[axis] = 1.0;
        let c = cross(u, Vec3::new(e[0], e[1], e[2]));
        Quat::from_xyzw(c.x, c.y, c.z, 0.0)
    } else {
        let c = cross(u, v);
        Quat::from_xyzw(c.x, c.y, c.z, w)
    };
    q.try_normalize().expect("a finite, non-zero quaternion")
}

/// CCD of the effector onto `p.target`, projecting each local rotation
/// with the learned limit after every update when `skel` is given.
fn ccd(chain: &Chain, p: &Problem, skel: Option<&Skeleton>, s: &Settings) -> Solve {
    let k = chain.joints.len();
    let project = |i: usize, q: Quat| -> Quat {
        match skel {
            Some(m) => m.correct(chain.joints[i], q).expect("a unit quaternion"),
            None => q,
        }
    };
    let mut local: Vec<Quat> = (0..k).map(|i| project(i, p.start[i])).collect();
    let effector = |local: &[Quat]| *forward(chain, p.base_p, p.base_q, local).0.last().unwrap();
    let mut hand = effector(&local);
    let mut error = norm3(hand - p.target);
    let mut iterations = 0;
    if error > s.tol {
        for it in 1..=s.iterations {
            for i in (0..k).rev() {
                let (pos, rot) = forward(chain, p.base_p, p.base_q, &local);
                let turn = shortest_arc(pos[k] - pos[i], p.target - pos[i], s.eps);
                let parent = if i == 0 { p.base_q } else { rot[i - 1] };
                let world = turn * rot[i];
                let new = (parent.conjugate() * world).try_normalize().expect("a unit quaternion");
                local[i] = project(i, new);
            }
            let now = effector(&local);
            let moved = norm3(now - hand);
            hand = now;
            error = norm3(now - p.target);
            iterations = it;
            if !(error > s.tol && moved > s.stall) {
                break;
            }
        }
    }
    Solve { local, error, iterations }
}

/// NumPy's `percentile(v, q)` (method `linear`), for `v` sorted.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    let q = q / 100.0;
    // NumPy's virtual index n q + (alpha + q (1 - alpha - beta)) - 1, alpha = beta = 1.
    let vi = n as f64 * q + (1.0 - q) - 1.0;
    let prev = (vi.floor().max(0.0) as usize).min(n - 1);
    let next = (prev + 1).min(n - 1);
    let t = vi - prev as f64;
    let (a, b) = (sorted[prev], sorted[next]);
    let diff = b - a;
    if t >= 0.5 {
        b - diff * (1.0 - t)
    } else {
        a + diff * t
    }
}

/// NumPy's `median`.
fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("targets file: `{what}` must be a number"))
}

fn vec3(v: &Value, what: &str) -> Vec3 {
    let a = v.as_array().filter(|a| a.len() == 3).unwrap_or_else(|| panic!("targets file: `{what}` must be 3 numbers"));
    Vec3::new(num(&a[0], what), num(&a[1], what), num(&a[2], what))
}

fn quat(v: &Value, what: &str) -> Quat {
    let a = v.as_array().filter(|a| a.len() == 4).unwrap_or_else(|| panic!("targets file: `{what}` must be 4 numbers (x, y, z, w)"));
    Quat::from_xyzw(num(&a[0], what), num(&a[1], what), num(&a[2], what), num(&a[3], what))
}

fn list<'a>(v: &'a Value, what: &str) -> &'a Vec<Value> {
    v.as_array().unwrap_or_else(|| panic!("targets file: `{what}` must be a list"))
}

fn same_quat(a: Quat, b: Quat) -> bool {
    a.to_array().iter().zip(b.to_array()).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut targets_path = None;
    let mut model_path = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--model" => model_path = it.next().map(PathBuf::from),
            "-h" | "--help" => {
                println!("usage: ik_reach TARGETS.json [--model SKELETON.json]  (TARGETS.json: examples/ik_reach.py --write-targets DIR)");
                return ExitCode::SUCCESS;
            }
            _ => targets_path = Some(PathBuf::from(a)),
        }
    }
    let Some(targets_path) = targets_path else {
        eprintln!("usage: ik_reach TARGETS.json [--model SKELETON.json]; write the file with examples/ik_reach.py --write-targets DIR");
        return ExitCode::from(2);
    };
    let text = std::fs::read_to_string(&targets_path).unwrap_or_else(|e| panic!("{}: {e}", targets_path.display()));
    let doc: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not JSON: {e}", targets_path.display()));
    assert_eq!(doc["format"], "jointsom-ik-targets", "{}: not a targets file of examples/ik_reach.py", targets_path.display());
    let model_path = model_path.unwrap_or_else(|| {
        let name = doc["model"].as_str().expect("targets file: `model` must be a file name");
        targets_path.parent().unwrap_or(Path::new(".")).join(name)
    });
    let skel = match Skeleton::load(&model_path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };

    // The chain and its offsets, from the model's rig.
    let names: Vec<&str> = list(&doc["chain"], "chain").iter().map(|v| v.as_str().expect("chain: joint names")).collect();
    let index = |n: &str| skel.joint_index(n).unwrap_or_else(|| panic!("{}: no joint {n:?}", model_path.display()));
    let joints: Vec<usize> = names.iter().map(|n| index(n)).collect();
    let effector = index(doc["effector"].as_str().expect("targets file: `effector` must be a joint name"));
    for w in joints.windows(2).chain(std::iter::once(&[joints[joints.len() - 1], effector][..])) {
        assert_eq!(skel.joint(w[1]).unwrap().parent(), Some(w[0]), "the chain must follow the rig's parents");
    }
    let offsets: Vec<Vec3> = joints
        .iter()
        .chain(std::iter::once(&effector))
        .map(|&j| {
            let o = skel.joint(j).unwrap().offset();
            Vec3::new(o[0], o[1], o[2])
        })
        .collect();
    for (i, (o, f)) in offsets.iter().zip(list(&doc["offsets"], "offsets")).enumerate() {
        let f = vec3(f, "offsets");
        assert!([o.x, o.y, o.z] == [f.x, f.y, f.z], "offset {i}: the model's rig has {o:?}, the targets file {f:?}");
    }
    let length = num(&doc["arm_length"], "arm_length");
    let chain = Chain { joints, offsets };
    let settings = Settings {
        iterations: doc["iterations"].as_u64().expect("targets file: `iterations`") as usize,
        tol: num(&doc["tol"], "tol"),
        stall: num(&doc["stall"], "stall"),
        eps: 1e-12 * length,
    };
    println!(
        "{}: chain {} -> {}, arm length {:.3}; CCD: at most {} iterations, stopping within {:.4} (or on a move of at most {:.2e}); \
         ms/solve = median wall time of one target solved alone (Rust, one thread)",
        model_path.display(),
        names.join(" -> "),
        skel.joint(effector).unwrap().name(),
        length,
        settings.iterations,
        settings.tol,
        settings.stall
    );
    println!(
        "{:<24} {:<14} {:>4} {:>7} {:>8} {:>11} {:>9} {:>11} {:>8} {:>9} {:>6}",
        "targets", "variant", "n", "valid", "reached", "median err", "p90 err", "median/arm", "p90/arm", "ms/solve", "iters"
    );
    let mut mismatches = 0usize;
    let mut report = Vec::new();
    for set in list(&doc["sets"], "sets") {
        let name = set["name"].as_str().unwrap_or("targets");
        let bp = list(&set["base_position"], "base_position");
        let bq = list(&set["base_rotation"], "base_rotation");
        let st = list(&set["start"], "start");
        let tg = list(&set["target"], "target");
        let problems: Vec<Problem> = (0..tg.len())
            .map(|i| Problem {
                base_p: vec3(&bp[i], "base_position"),
                base_q: quat(&bq[i], "base_rotation"),
                start: list(&st[i], "start").iter().map(|q| quat(q, "start")).collect(),
                target: vec3(&tg[i], "target"),
            })
            .collect();
        for (variant, limits) in [("unconstrained", None), ("learned", Some(&skel))] {
            let mut solves = Vec::with_capacity(problems.len());
            let mut ms = Vec::with_capacity(problems.len());
            for p in &problems {
                let t0 = Instant::now();
                let s = ccd(&chain, p, limits, &settings);
                ms.push(t0.elapsed().as_secs_f64() * 1e3);
                solves.push(s);
            }
            let n = solves.len() as f64;
            let valid = solves.iter().filter(|s| s.local.iter().zip(&chain.joints).all(|(q, &j)| skel.is_valid(j, *q).unwrap())).count();
            let reached = solves.iter().filter(|s| s.error <= settings.tol).count();
            let err = sorted(solves.iter().map(|s| s.error).collect());
            let its = sorted(solves.iter().map(|s| s.iterations as f64).collect());
            let (med, p90) = (median(&err), percentile(&err, 90.0));
            println!(
                "{:<24} {:<14} {:>4} {:>6.1}% {:>7.1}% {:>11.4} {:>9.4} {:>10.2}% {:>7.2}% {:>9.3} {:>6.0}",
                name,
                variant,
                solves.len(),
                100.0 * valid as f64 / n,
                100.0 * reached as f64 / n,
                med,
                p90,
                100.0 * med / length,
                100.0 * p90 / length,
                median(&sorted(ms)),
                median(&its)
            );
            // Python's answers, solve by solve.
            let py = &set["python"][variant];
            let (finals, errors, iters) = (list(&py["final"], "final"), list(&py["error"], "error"), list(&py["iterations"], "iterations"));
            let same = solves
                .iter()
                .enumerate()
                .filter(|(i, s)| {
                    let f = list(&finals[*i], "final");
                    s.local.iter().zip(f).all(|(q, f)| same_quat(*q, quat(f, "final")))
                        && s.error.to_bits() == num(&errors[*i], "error").to_bits()
                        && iters[*i].as_u64() == Some(s.iterations as u64)
                })
                .count();
            mismatches += solves.len() - same;
            report.push(format!("{name}, {variant}: {same} of {} solves as Python's, bit for bit", solves.len()));
        }
    }
    for line in &report {
        println!("{line}");
    }
    if mismatches > 0 {
        eprintln!("{mismatches} solves differ from the Python script's");
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
