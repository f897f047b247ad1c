//! The scalar f64 search, the reference every kernel matches bit for bit,
//! and the exact per-node distance the vector kernels verify candidates
//! with.

use super::Weights;

/// Scalar search over `start..n`, continuing from `best` (ties keep the
/// earlier, i.e. lower, index because the comparison is strict).
#[inline(always)]
pub(crate) fn scalar(w: Weights<'_>, q: [f64; 4], start: usize, mut best: (usize, f64)) -> (usize, f64) {
    for i in start..w.x.len() {
        let dx = w.x[i] - q[0];
        let dy = w.y[i] - q[1];
        let dz = w.z[i] - q[2];
        let dw = w.w[i] - q[3];
        let d = dx * dx + dy * dy + dz * dz + dw * dw;
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// The exact f64 distance of node `i`, in the scalar kernel's order.
///
/// # Safety
/// `i <` the length of each of the four arrays of `w`.
#[inline(always)]
pub(crate) unsafe fn exact_at(w: &Weights<'_>, q: [f64; 4], i: usize) -> f64 {
    let dx = *w.x.get_unchecked(i) - q[0];
    let dy = *w.y.get_unchecked(i) - q[1];
    let dz = *w.z.get_unchecked(i) - q[2];
    let dw = *w.w.get_unchecked(i) - q[3];
    dx * dx + dy * dy + dz * dz + dw * dw
}

/// Lane minima to one answer: smallest distance, then lowest index.
#[inline(always)]
pub(crate) fn reduce_lanes(d: &[f64], idx: &[i64]) -> (usize, f64) {
    let mut best = (usize::MAX, f64::INFINITY);
    for (&dl, &il) in d.iter().zip(idx) {
        let il = il as usize;
        if dl < best.1 || (dl == best.1 && il < best.0) {
            best = (il, dl);
        }
    }
    if best.0 == usize::MAX {
        best.0 = 0;
    }
    best
}
