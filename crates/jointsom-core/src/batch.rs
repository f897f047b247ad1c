//! Slice versions of the rotation kernels, run in parallel on the current
//! rayon pool. Results never depend on the thread count: each output row is
//! computed from its input row alone.

use crate::quat::{Quat, Vec3};
use rayon::prelude::*;

const MIN_CHUNK: usize = 2048;

/// Rows per task in [`scan`]: a row costs about a nanosecond, far less
/// than waking a sleeping pool thread, so only big inputs are split (the
/// measurements: `docs/design/performance.md`, "Calls from Python").
const SCAN_MIN_CHUNK: usize = 1 << 16;

/// Applies `f` to every element of `a`, in parallel, keeping order.
pub fn map<T: Sync, U: Send>(a: &[T], f: impl Fn(&T) -> U + Sync + Send) -> Vec<U> {
    a.par_iter().with_min_len(MIN_CHUNK).map(f).collect()
}

/// Applies `f` to every pair `(a[i], b[i])`, in parallel, keeping order.
///
/// # Panics
/// If the slices differ in length (callers check first).
pub fn zip_map<T: Sync, S: Sync, U: Send>(a: &[T], b: &[S], f: impl Fn(&T, &S) -> U + Sync + Send) -> Vec<U> {
    assert_eq!(a.len(), b.len(), "zip_map needs equal lengths");
    a.par_iter().zip(b.par_iter()).with_min_len(MIN_CHUNK).map(|(x, y)| f(x, y)).collect()
}

/// Batches below this many rows are mapped in their own order by
/// [`map_coherent`] (sorting pays for itself only once neighbouring rows
/// come close enough to share the data they read).
const COHERENT_MIN: usize = 4096;

/// Bits of [`morton_key`] that [`map_coherent`] orders rows by, in two
/// counting passes of half as many: 256^3 cells, each 1/128 wide in every
/// coordinate, and histograms that fit in L1.
const COHERENT_BITS: u32 = 24;

/// The most rows [`map_coherent`] orders together (8 MB of quaternions).
/// The denser a block, the nearer its neighbouring rows and the more of
/// the model they share, so blocks are as large as the memory bound allows
/// (`docs/design/performance.md`, "Batches in Morton order").
const COHERENT_BLOCK: usize = 1 << 18;

/// `v`'s low 10 bits moved to every third bit (bits 0, 3, ..., 27).
fn spread3(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | x << 16) & 0x0300_00ff;
    x = (x | x << 8) & 0x0300_f00f;
    x = (x | x << 4) & 0x030c_30c3;
    x = (x | x << 2) & 0x0924_9249;
    x
}

/// A Morton (Z-order) key of the rotation `q`: the vector part of `q`
/// with the sign that makes `w >= 0` (so `q` and `-q` share a key), each
/// coordinate cut into 1024 cells of `[-1, 1]`, the three cell numbers'
/// bits interleaved. Rotations with close keys are close.
pub fn morton_key(q: &Quat) -> u32 {
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    // `as` saturates (and sends NaN to 0): any input gives some key.
    let cell = |c: f64| (((s * c + 1.0) * 512.0) as u32).min(1023);
    spread3(cell(q.x)) | spread3(cell(q.y)) << 1 | spread3(cell(q.z)) << 2
}

/// [`map`] over rotations, computed in the order of their [`morton_key`]
/// and returned in the input order: for a function whose cost is mostly
/// reading a large model (the learned constraint's samples, lists and
/// nodes), neighbouring queries then read the same parts of it, which
/// stay in cache. Each row's result still depends on its row alone, so
/// the output is exactly [`map`]'s (for any thread count).
///
/// The rows are ordered within blocks of up to `COHERENT_BLOCK` rows,
/// one after another, each gathered in order, mapped in parallel and put
/// back in place. Rows that are already in order (`already_coherent`:
/// consecutive rows mostly close, as a recording's frames are) are mapped
/// as they come.
pub fn map_coherent<U: Send + Sync + Copy + Default>(q: &[Quat], f: impl Fn(&Quat) -> U + Sync + Send) -> Vec<U> {
    map_coherent_with(q, |_: &mut (), r| f(r))
}

/// [`map_coherent`] with a state per parallel task (`S::default()` at its
/// start), passed to `f` with each row in the order the task maps them:
/// what one row leaves for the next (a hint), for `f` whose results do
/// not depend on the state.
pub fn map_coherent_with<S: Default, U: Send + Sync + Copy + Default>(q: &[Quat], f: impl Fn(&mut S, &Quat) -> U + Sync + Send) -> Vec<U> {
    let n = q.len();
    if n < COHERENT_MIN || already_coherent(q) {
        return map_with(q, &f);
    }
    let mut out = vec![U::default(); n];
    for (o, c) in out.chunks_mut(COHERENT_BLOCK).zip(q.chunks(COHERENT_BLOCK)) {
        coherent_block(c, &f, o);
    }
    out
}

/// [`map`] with a state per parallel task, as [`map_coherent_with`].
fn map_with<T: Sync, S: Default, U: Send>(a: &[T], f: &(impl Fn(&mut S, &T) -> U + Sync + Send)) -> Vec<U> {
    a.par_iter().with_min_len(MIN_CHUNK).map_init(S::default, |s, x| f(s, x)).collect()
}

/// Whether the rows are already in a cache-friendly order (a recording's
/// frames, say), so that sorting them would only cost time: at least half of the consecutive pairs in 64 runs of 64 rows,
/// spread over the batch, lie in the same cell of 16^3 (the top 12 bits
/// of [`morton_key`]).
fn already_coherent(q: &[Quat]) -> bool {
    const RUNS: usize = 64;
    const RUN: usize = 64;
    let cell = |r: &Quat| morton_key(r) >> 18;
    let step = (q.len() / RUNS).max(RUN);
    let (mut same, mut pairs) = (0, 0);
    for run in q.chunks(step).map(|c| &c[..c.len().min(RUN)]) {
        for w in run.windows(2) {
            same += usize::from(cell(&w[0]) == cell(&w[1]));
            pairs += 1;
        }
    }
    2 * same >= pairs
}

/// One block of [`map_coherent`] into `out`: the rows sorted by the top
/// [`COHERENT_BITS`] of their keys (two stable counting passes, least
/// significant half first; rows of one cell stay in input order),
/// gathered in that order, `f` on them in parallel, the results put back
/// in place. (`f` reads and writes in sequence: reading the block at
/// random while `f` ran evicted the model from cache.)
fn coherent_block<S: Default, U: Send + Sync + Copy>(q: &[Quat], f: &(impl Fn(&mut S, &Quat) -> U + Sync + Send), out: &mut [U]) {
    const HALF: u32 = COHERENT_BITS / 2;
    let keys: Vec<u32> = q.par_iter().with_min_len(MIN_CHUNK).map(|r| morton_key(r) >> (30 - COHERENT_BITS)).collect();
    let pass = |from: &mut dyn Iterator<Item = u32>, digit: &dyn Fn(u32) -> usize, order: &mut [u32]| {
        let mut start = vec![0u32; (1 << HALF) + 1];
        for &k in &keys {
            start[digit(k) + 1] += 1;
        }
        for b in 0..1 << HALF {
            start[b + 1] += start[b];
        }
        for i in from {
            let s = &mut start[digit(keys[i as usize])];
            order[*s as usize] = i;
            *s += 1;
        }
    };
    let mask = (1u32 << HALF) - 1;
    let mut low = vec![0u32; q.len()];
    pass(&mut (0..q.len() as u32), &|k| (k & mask) as usize, &mut low);
    let mut order = vec![0u32; q.len()];
    pass(&mut low.iter().copied(), &|k| (k >> HALF) as usize, &mut order);
    drop(low);
    let sorted: Vec<Quat> = order.par_iter().with_min_len(MIN_CHUNK).map(|&i| q[i as usize]).collect();
    let res: Vec<U> = map_with(&sorted, f);
    for (&i, r) in order.iter().zip(&res) {
        out[i as usize] = *r;
    }
}

/// Hamilton products `a[i] * b[i]`.
pub fn multiply(a: &[Quat], b: &[Quat]) -> Vec<Quat> {
    zip_map(a, b, |x, y| *x * *y)
}

/// `q[i]` applied to `v[i]` (active rotation).
pub fn rotate(q: &[Quat], v: &[Vec3]) -> Vec<Vec3> {
    zip_map(q, v, |q, v| q.rotate(*v))
}

/// The limb direction of each orientation: `axis` rotated by `q[i]`.
pub fn limbs(q: &[Quat], axis: Vec3) -> Vec<Vec3> {
    map(q, |q| q.rotate(axis))
}

/// Shortest-arc quaternions from `axis` to each unit limb direction.
pub fn from_limbs(v: &[Vec3], axis: Vec3) -> Vec<Quat> {
    map(v, |v| Quat::shortest_arc(axis, *v))
}

/// Rotation angles between `a[i]` and `b[i]`, radians in `[0, pi]`.
pub fn angle_between(a: &[Quat], b: &[Quat]) -> Vec<f64> {
    zip_map(a, b, |x, y| x.angle_to(*y))
}

/// Swing-twist splits about `axis`: `(swing, twist)` per row.
pub fn swing_twist(q: &[Quat], axis: Vec3) -> (Vec<Quat>, Vec<Quat>) {
    map(q, |q| q.swing_twist(axis)).into_iter().unzip()
}

/// What [`scan`] found in a set of quaternions: the first row with a NaN
/// or infinite component, the first all-zero row, and how many rows may be
/// non-unit (`|norm - 1|` above `unit_tol`, counted slightly generously so
/// that a caller re-checking with its own rounding never misses one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scan {
    /// The first row with a NaN or infinite component.
    pub first_non_finite: Option<usize>,
    /// The first row whose four components are all zero.
    pub first_zero: Option<usize>,
    /// How many rows may be non-unit (counted generously, see above).
    pub maybe_non_unit: usize,
}

impl Scan {
    /// Every row finite, non-zero and unit.
    pub fn clean(&self) -> bool {
        self.first_non_finite.is_none() && self.first_zero.is_none() && self.maybe_non_unit == 0
    }
}

/// Checks every row in one pass (the input validation of the Python
/// layer, so that clean batches are not copied or re-read); parallel only
/// above `SCAN_MIN_CHUNK` rows.
pub fn scan(q: &[Quat], unit_tol: f64) -> Scan {
    let tol = unit_tol * (1.0 - 1e-9);
    let min_opt = |a: Option<usize>, b: Option<usize>| match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    };
    let (non_finite, zero, maybe_non_unit) = q
        .par_iter()
        .enumerate()
        .with_min_len(SCAN_MIN_CHUNK)
        .fold(
            || (None, None, 0usize),
            |(nf, z, c), (i, r)| {
                let n2 = r.x * r.x + r.y * r.y + r.z * r.z + r.w * r.w;
                let bad = !r.is_finite();
                let zero = r.x == 0.0 && r.y == 0.0 && r.z == 0.0 && r.w == 0.0;
                (
                    if bad && nf.is_none() { Some(i) } else { nf },
                    if zero && z.is_none() { Some(i) } else { z },
                    c + usize::from(!(n2.sqrt() - 1.0).abs().le(&tol)),
                )
            },
        )
        .reduce(|| (None, None, 0), |a, b| (min_opt(a.0, b.0), min_opt(a.1, b.1), a.2 + b.2));
    Scan { first_non_finite: non_finite, first_zero: zero, maybe_non_unit }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain definition, row by row.
    fn scan_reference(q: &[Quat], unit_tol: f64) -> Scan {
        let tol = unit_tol * (1.0 - 1e-9);
        Scan {
            first_non_finite: q.iter().position(|r| !r.is_finite()),
            first_zero: q.iter().position(|r| r.x == 0.0 && r.y == 0.0 && r.z == 0.0 && r.w == 0.0),
            maybe_non_unit: q.iter().filter(|r| !(r.dot(**r).sqrt() - 1.0).abs().le(&tol)).count(),
        }
    }

    #[test]
    fn morton_keys_interleave_cells_and_ignore_the_sign() {
        let q = |x: f64, y: f64, z: f64| {
            let w = (1.0 - x * x - y * y - z * z).sqrt();
            Quat::from_xyzw(x, y, z, w)
        };
        // Cell of -1 is 0, of 1 - 1/512 is 1023 (and 1 clamps there).
        assert_eq!(morton_key(&q(-1.0, 0.0, 0.0)) & 0x0924_9249, 0);
        let top = q(1.0, 0.0, 0.0);
        assert_eq!(morton_key(&top) & 0x0924_9249, 0x0924_9249);
        // x cell 1 (bit 0), y cell 1 (bit 1), z cell 2 (bit 5): y, z at
        // cell 512 + ... would set high bits, so build from exact cells.
        let c = |cell: f64| cell / 512.0 - 1.0 + 1e-6;
        let k = morton_key(&Quat::from_xyzw(c(1.0), c(1.0), c(2.0), 0.5));
        assert_eq!(k, 0b10_0011);
        for r in [q(0.3, -0.2, 0.5), q(-0.7, 0.1, 0.1), Quat::from_xyzw(0.5, 0.5, 0.5, -0.5)] {
            assert_eq!(morton_key(&r), morton_key(&-r));
        }
        // Non-finite input still gets a key.
        let _ = morton_key(&Quat::from_xyzw(f64::NAN, f64::INFINITY, -f64::INFINITY, 1.0));
    }

    #[test]
    fn recordings_count_as_ordered_and_random_rows_do_not() {
        // A slow turn (0.01 rad a frame, about a 120 Hz recording of a
        // brisk motion) against the same frames shuffled.
        let axis = crate::quat::Vec3::new(0.3, -0.5, 0.8).try_normalize().unwrap();
        let frames: Vec<Quat> = (0..20_000).map(|i| Quat::from_axis_angle(axis, 0.01 * i as f64)).collect();
        assert!(already_coherent(&frames));
        let mut shuffled = frames.clone();
        let mut s = 0x2545_f491_4f6c_dd1d_u64;
        for i in (1..shuffled.len()).rev() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            shuffled.swap(i, (s % (i as u64 + 1)) as usize);
        }
        assert!(!already_coherent(&shuffled));
        let f = |r: &Quat| r.x.to_bits() ^ r.y.to_bits().rotate_left(7);
        assert_eq!(map_coherent(&frames, f), map(&frames, f));
        assert_eq!(map_coherent(&shuffled, f), map(&shuffled, f));
    }

    /// A xorshift stream of numbers uniform in `[-1, 1)`.
    fn uniform(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    #[test]
    fn map_coherent_is_map_for_any_size_and_thread_count() {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        for n in [0, 5, COHERENT_MIN - 1, COHERENT_MIN, 3 * COHERENT_MIN + 5, COHERENT_BLOCK + 17] {
            let q: Vec<Quat> = (0..n).map(|_| Quat::from_xyzw(next(), next(), next(), next())).collect();
            let f = |r: &Quat| (r.x * 3.0 + r.y * r.z - r.w, r.x.to_bits() ^ r.w.to_bits());
            let want = map(&q, f);
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let got = pool.install(|| map_coherent(&q, f));
                assert_eq!(got.len(), n);
                assert!(got.iter().zip(&want).all(|(a, b)| a.0.to_bits() == b.0.to_bits() && a.1 == b.1), "n = {n}, {threads} threads");
            }
        }
    }

    #[test]
    fn map_coherent_visits_rows_by_key_within_each_block() {
        // On one thread, the order `f` sees the rows in: ascending by the
        // top COHERENT_BITS of the key within each block, rows of one cell
        // in input order, blocks one after the other.
        use std::sync::atomic::{AtomicUsize, Ordering};
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let n = COHERENT_BLOCK + 5000;
        // Few distinct cells as well as many: a coarse grid of rows.
        let q: Vec<Quat> = (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    Quat::from_xyzw((next() * 4.0).round() / 4.0, 0.25, -0.5, 0.5)
                } else {
                    Quat::from_xyzw(next(), next(), next(), next())
                }
            })
            .collect();
        let clock = AtomicUsize::new(0);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let seen = pool.install(|| map_coherent(&q, |_| clock.fetch_add(1, Ordering::Relaxed)));
        let mut visit = vec![0usize; n];
        for (i, &t) in seen.iter().enumerate() {
            visit[t] = i;
        }
        let key = |i: usize| morton_key(&q[i]) >> (30 - COHERENT_BITS);
        for w in visit.windows(2) {
            let (a, b) = (w[0], w[1]);
            if a / COHERENT_BLOCK == b / COHERENT_BLOCK {
                assert!(key(a) < key(b) || (key(a) == key(b) && a < b), "rows {a} then {b}");
            } else {
                assert!(a / COHERENT_BLOCK < b / COHERENT_BLOCK);
            }
        }
    }

    #[test]
    fn scan_finds_the_first_bad_rows_serial_and_parallel() {
        // Below, at and well above the serial limit, so that both paths and
        // the merge of parallel chunks are checked; the bad rows sit late,
        // past the first chunk, with a second one earlier in some cases.
        for n in [10, SCAN_MIN_CHUNK, 3 * SCAN_MIN_CHUNK + 17] {
            let mut q = vec![Quat::from_xyzw(0.0, 0.6, 0.0, 0.8); n];
            assert!(scan(&q, 1e-9).clean());
            let (a, b) = (n - 3, n / 2 + 1);
            q[a] = Quat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0);
            q[n - 1] = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
            q[b] = Quat::from_xyzw(0.0, 0.0, 0.0, 1.5);
            q[1] = Quat::from_xyzw(0.0, 0.0, 0.0, 1.0 + 1e-6);
            let want = scan_reference(&q, 1e-9);
            assert_eq!(want.first_non_finite, Some(a));
            assert_eq!(want.first_zero, Some(n - 1));
            assert_eq!(scan(&q, 1e-9), want, "n = {n}");
            q[b] = Quat::from_xyzw(f64::INFINITY, 0.0, 0.0, 1.0);
            assert_eq!(scan(&q, 1e-9).first_non_finite, Some(b), "n = {n}");
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                assert_eq!(pool.install(|| scan(&q, 1e-9)), scan_reference(&q, 1e-9), "n = {n}, {threads} threads");
            }
        }
    }
}
