//! Slice versions of the rotation kernels, run in parallel on the current
//! rayon pool. Results never depend on the thread count: each output row is
//! computed from its input row alone.

use crate::quat::{Quat, Vec3};
use rayon::prelude::*;

const MIN_CHUNK: usize = 2048;

/// Rows per task in [`scan`]: a row costs about a nanosecond, and waking
/// a sleeping pool thread costs 50-200 us on a shared VM (measured here:
/// a 5,000-row parallel scan took 24 us back to back but 216 us after
/// 15 ms idle), so only big inputs are split.
const SCAN_MIN_CHUNK: usize = 1 << 16;

/// Applies `f` to every element of `a`, in parallel, keeping order.
pub fn map<T: Sync, U: Send>(a: &[T], f: impl Fn(&T) -> U + Sync + Send) -> Vec<U> {
    a.par_iter().with_min_len(MIN_CHUNK).map(f).collect()
}

/// Applies `f` to every pair `(a[i], b[i])`, in parallel, keeping order.
///
/// # Panics
/// If the slices differ in length (callers check first).
pub fn zip_map<T: Sync, S: Sync, U: Send>(
    a: &[T],
    b: &[S],
    f: impl Fn(&T, &S) -> U + Sync + Send,
) -> Vec<U> {
    assert_eq!(a.len(), b.len(), "zip_map needs equal lengths");
    a.par_iter()
        .zip(b.par_iter())
        .with_min_len(MIN_CHUNK)
        .map(|(x, y)| f(x, y))
        .collect()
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
    pub first_non_finite: Option<usize>,
    pub first_zero: Option<usize>,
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
/// above [`SCAN_MIN_CHUNK`] rows.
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
