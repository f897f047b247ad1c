//! The nearest point of a convex hull to the origin (Wolfe's min-norm-point
//! algorithm), in 3-D: the geometric core of the learned constraint's local
//! hull test.
//!
//! Wolfe (1976) keeps a corral `S` of affinely independent points with
//! convex weights; each major step adds the point most opposed to the
//! current iterate, and minor steps move to the min-norm point of the
//! affine hull of `S`, dropping points whose weight would go negative. It
//! ends in finitely many steps with the exact answer up to rounding.

use crate::quat::Vec3;

/// Relative tolerance of the optimality test.
const EPS: f64 = 1e-12;

/// Largest corral: in 3-D at most four affinely independent points, and
/// one more while a new point is being tried.
pub const CORRAL: usize = 5;

/// The point of `conv(points)` nearest the origin, and its weights as
/// `(index, weight)` pairs (weights sum to 1). `None` for no points.
pub fn min_norm_point(points: &[Vec3]) -> Option<(Vec3, Vec<(usize, f64)>)> {
    let (x, corral, lambda, m) = wolfe(points)?;
    Some((x, corral[..m].iter().copied().zip(lambda[..m].iter().copied()).collect()))
}

/// [`min_norm_point`] without the weights, allocating nothing (the same
/// arithmetic, so the same point bit for bit).
pub fn min_norm(points: &[Vec3]) -> Option<Vec3> {
    wolfe(points).map(|r| r.0)
}

/// [`min_norm`] and the points whose convex combination it is (indices
/// into `points`, the first `m` of the array): the same point bit for bit.
pub fn min_norm_corral(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], usize)> {
    wolfe(points).map(|(x, c, _, m)| (x, c, m))
}

/// Wolfe's algorithm on fixed-size corrals: the point, the corral's point
/// indices and weights, and the corral's size.
fn wolfe(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], [f64; CORRAL], usize)> {
    if points.is_empty() {
        return None;
    }
    let scale = points.iter().map(|p| p.norm_squared()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let first = (0..points.len())
        .min_by(|&a, &b| points[a].norm_squared().total_cmp(&points[b].norm_squared()))
        .expect("non-empty");
    let mut corral = [0usize; CORRAL];
    let mut lambda = [0.0f64; CORRAL];
    corral[0] = first;
    lambda[0] = 1.0;
    let mut m = 1;
    let mut x = points[first];
    for _major in 0..(10 * points.len() + 10) {
        // The point most opposed to x; stop when none improves.
        // The first minimum under `total_cmp`, through its integer keys
        // (`f64::total_cmp` compares exactly these), so that the dots are
        // independent and the search is one integer compare per point.
        let key = |d: f64| {
            let b = d.to_bits() as i64;
            b ^ (((b >> 63) as u64) >> 1) as i64
        };
        let (mut j, mut best) = (0, i64::MAX);
        for (i, p) in points.iter().enumerate() {
            let kd = key(x.dot(*p));
            if kd < best {
                (j, best) = (i, kd);
            }
        }
        let xj = x.dot(points[j]);
        if xj >= x.norm_squared() - EPS * scale || corral[..m].contains(&j) || m == CORRAL {
            break;
        }
        corral[m] = j;
        lambda[m] = 0.0;
        m += 1;
        for _minor in 0..8 {
            let Some(alpha) = affine_min(points, &corral[..m]) else {
                // Numerically dependent corral: drop the newest point.
                m -= 1;
                break;
            };
            if alpha[..m].iter().all(|&a| a > EPS) {
                lambda = alpha;
                break;
            }
            // Move from lambda towards alpha until a weight hits zero.
            let mut theta = 1.0f64;
            for (l, a) in lambda[..m].iter().zip(&alpha[..m]) {
                if *a <= EPS && l - a > 0.0 {
                    theta = theta.min(l / (l - a));
                }
            }
            for (l, a) in lambda[..m].iter_mut().zip(&alpha[..m]) {
                *l = theta * a + (1.0 - theta) * *l;
            }
            let mut k = 0;
            while k < m {
                if lambda[k] <= EPS {
                    corral.copy_within(k + 1..m, k);
                    lambda.copy_within(k + 1..m, k);
                    m -= 1;
                } else {
                    k += 1;
                }
            }
            let total: f64 = lambda[..m].iter().sum();
            lambda[..m].iter_mut().for_each(|l| *l /= total);
        }
        x = combine(points, &corral[..m], &lambda[..m]);
    }
    Some((x, corral, lambda, m))
}

fn combine(points: &[Vec3], idx: &[usize], w: &[f64]) -> Vec3 {
    idx.iter().zip(w).fold(Vec3::default(), |acc, (&i, &l)| acc + points[i].scale(l))
}

/// Weights (summing to 1) of the min-norm point of the affine hull of the
/// corral; `None` when the corral is numerically dependent (or has more
/// than four points, which in 3-D it always is).
fn affine_min(points: &[Vec3], corral: &[usize]) -> Option<[f64; CORRAL]> {
    let m = corral.len();
    let mut out = [0.0f64; CORRAL];
    if m == 1 {
        out[0] = 1.0;
        return Some(out);
    }
    if m > 4 {
        return None;
    }
    // Minimise |sum a_i p_i|^2 with sum a_i = 1: with p_i = p_0 + d_i,
    // solve the Gram system G b = -D^T p_0 for the m - 1 offsets.
    let p0 = points[corral[0]];
    let mut d = [Vec3::default(); 3];
    for (slot, &i) in d.iter_mut().zip(&corral[1..]) {
        *slot = points[i] - p0;
    }
    let n = m - 1;
    let mut a = [[0.0f64; 4]; 3];
    for r in 0..n {
        for c in 0..n {
            a[r][c] = d[r].dot(d[c]);
        }
        a[r][n] = -d[r].dot(p0);
    }
    let diag_scale = (0..n).map(|r| a[r][r]).fold(0.0, f64::max);
    // Gaussian elimination with partial pivoting (n <= 3).
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))?;
        if a[piv][col].abs() <= 1e-13 * diag_scale.max(f64::MIN_POSITIVE) {
            return None;
        }
        a.swap(col, piv);
        let pivot = a[col];
        for (r, row) in a.iter_mut().enumerate().take(n) {
            if r != col {
                let f = row[col] / pivot[col];
                for (x, p) in row.iter_mut().zip(pivot.iter()).skip(col).take(n + 1 - col) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut b = [0.0f64; 3];
    for r in 0..n {
        b[r] = a[r][n] / a[r][r];
    }
    out[0] = 1.0 - b[..n].iter().sum::<f64>();
    out[1..m].copy_from_slice(&b[..n]);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    /// Brute force: the nearest point over all vertices, edges and triangles.
    fn brute(points: &[Vec3]) -> f64 {
        let seg = |a: Vec3, b: Vec3| {
            let d = b - a;
            let t = if d.norm_squared() > 0.0 { (-a.dot(d) / d.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
            (a + d.scale(t)).norm()
        };
        let tri = |a: Vec3, b: Vec3, c: Vec3| {
            let (e0, e1) = (b - a, c - a);
            let n = e0.cross(e1);
            let mut best = seg(a, b).min(seg(b, c)).min(seg(a, c));
            if n.norm_squared() > 1e-30 {
                let p = n.scale(a.dot(n) / n.norm_squared());
                // Barycentric test of the projection of the origin.
                let (v0, v1, v2) = (e0, e1, p - a);
                let (d00, d01, d11, d20, d21) = (v0.dot(v0), v0.dot(v1), v1.dot(v1), v2.dot(v0), v2.dot(v1));
                let den = d00 * d11 - d01 * d01;
                let v = (d11 * d20 - d01 * d21) / den;
                let w = (d00 * d21 - d01 * d20) / den;
                if v >= 0.0 && w >= 0.0 && v + w <= 1.0 {
                    best = best.min(p.norm());
                }
            }
            best
        };
        let n = points.len();
        let mut best = f64::INFINITY;
        for i in 0..n {
            best = best.min(points[i].norm());
            for j in i + 1..n {
                best = best.min(seg(points[i], points[j]));
                for k in j + 1..n {
                    best = best.min(tri(points[i], points[j], points[k]));
                }
            }
        }
        best
    }

    #[test]
    fn matches_brute_force_in_3d_and_on_flat_sets() {
        let mut s = 11u64;
        for case in 0..400 {
            let n = 1 + case % 16;
            let shift = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)).scale(1.5);
            let flat = case % 3 == 0;
            let pts: Vec<Vec3> = (0..n)
                .map(|_| {
                    let z = if flat { 0.0 } else { lcg(&mut s) };
                    Vec3::new(lcg(&mut s), lcg(&mut s), z) + shift
                })
                .collect();
            let (x, w) = min_norm_point(&pts).unwrap();
            // x is in the hull: non-negative weights summing to 1 rebuild it.
            let total: f64 = w.iter().map(|p| p.1).sum();
            assert!((total - 1.0).abs() < 1e-9 && w.iter().all(|p| p.1 >= 0.0));
            let recon = w.iter().fold(Vec3::default(), |a, &(i, l)| a + pts[i].scale(l));
            assert!((recon - x).norm() < 1e-9);
            // And it is the nearest: no point lies beyond the plane through x
            // normal to x (Wolfe's optimality certificate).
            for p in &pts {
                assert!(x.dot(*p) >= x.norm_squared() - 1e-9, "case {case}");
            }
            if x.norm() > 1e-9 {
                // Origin outside: the nearest point is on the boundary, which
                // the brute force over faces, edges and vertices covers.
                assert!((x.norm() - brute(&pts)).abs() < 1e-9, "case {case}: {} vs {}", x.norm(), brute(&pts));
            }
        }
    }

    #[test]
    fn empty_and_single() {
        assert!(min_norm_point(&[]).is_none());
        let p = Vec3::new(1.0, 2.0, 3.0);
        assert_eq!(min_norm_point(&[p]).unwrap().0, p);
    }
}
