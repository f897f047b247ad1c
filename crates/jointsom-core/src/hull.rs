//! The nearest point of a convex hull to the origin, in 3-D: the geometric
//! core of the learned constraint's local hull test.
//!
//! The answers come from GJK (Gilbert, Johnson and Keerthi 1988) on the
//! point set: each step adds the point most opposed to the current nearest
//! point to a simplex of at most four points, whose own nearest point
//! (closed forms: Ericson, Real-Time Collision Detection, 5.1) and carrying
//! face replace them. Wolfe's (1976) min-norm-point algorithm, which keeps
//! a corral of affinely independent points and moves by affine solves, is
//! kept as the reference the tests check GJK against (and the same
//! optimality test ends both). Both end with the exact answer up to
//! rounding; GJK faster on the learned constraint's small hulls.

use crate::quat::Vec3;

/// Relative tolerance of the optimality test.
const EPS: f64 = 1e-12;

/// Largest corral: in 3-D at most four affinely independent points, and
/// one more while a new point is being tried.
pub const CORRAL: usize = 5;

/// The point of `conv(points)` nearest the origin, and its weights as
/// `(index, weight)` pairs (weights sum to 1). `None` for no points.
pub fn min_norm_point(points: &[Vec3]) -> Option<(Vec3, Vec<(usize, f64)>)> {
    let (x, corral, lambda, m) = gjk(points)?;
    Some((x, corral[..m].iter().copied().zip(lambda[..m].iter().copied()).collect()))
}

/// [`min_norm_point`] without the weights, allocating nothing (the same
/// arithmetic, so the same point bit for bit). `points[0]` is where the
/// search starts (any point gives the same answer up to rounding).
pub fn min_norm(points: &[Vec3]) -> Option<Vec3> {
    gjk(points).map(|r| r.0)
}

/// [`min_norm`] and the points whose convex combination it is (indices
/// into `points`, the first `m` of the array): the same point bit for bit.
pub fn min_norm_corral(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], usize)> {
    gjk(points).map(|(x, c, _, m)| (x, c, m))
}

/// Whether the hull of `points` comes within `r` of the origin: [`min_norm`]
/// compared with `r` (`|x| <= r`), stopped as soon as the answer is
/// certain: the current point within `r` (the nearest is nearer still), or
/// every point beyond the plane normal to the current point `x` at more
/// than `r` from the origin (`p.x > r |x|` for the most opposed `p`). The
/// same answer as the full comparison, except within rounding (about
/// 1e-16 relative) of `r`. `false` for no points.
pub fn within(points: &[Vec3], r: f64) -> bool {
    gjk_core(points, |xx, support| xx.sqrt() <= r || support > r * xx.sqrt()).is_some_and(|(x, ..)| x.norm() <= r)
}

/// [`within`] and, when the hull comes within `r`, the points that show
/// it: the simplex carrying the point found (indices into `points`, the
/// first `m`), whose own hull is then within `r` too. The same answer as
/// [`within`] (the same computation).
pub fn within_corral(points: &[Vec3], r: f64) -> Option<([usize; CORRAL], usize)> {
    gjk_core(points, |xx, support| xx.sqrt() <= r || support > r * xx.sqrt()).and_then(|(x, c, _, m)| (x.norm() <= r).then_some((c, m)))
}

/// Wolfe's algorithm as first written (the reference the faster `gjk`
/// is checked against).
pub fn min_norm_wolfe(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], usize)> {
    wolfe(points).map(|(x, c, _, m)| (x, c, m))
}

/// The nearest point of a simplex of 1 to 4 points to the origin: the
/// point, the simplex's points that carry it (positions in `s`), their
/// weights and their count.
type Sub = (Vec3, [usize; 4], [f64; 4], usize);

fn vertex(s: &[Vec3], i: usize) -> Sub {
    (s[i], [i, 0, 0, 0], [1.0, 0.0, 0.0, 0.0], 1)
}

/// Segment `s[i]`-`s[j]`.
fn segment(s: &[Vec3], i: usize, j: usize) -> Sub {
    let (a, b) = (s[i], s[j]);
    let t = b - a;
    let tt = t.norm_squared();
    let u = -a.dot(t);
    if u <= 0.0 || tt.is_nan() || tt <= 0.0 {
        return vertex(s, i);
    }
    if u >= tt {
        return vertex(s, j);
    }
    let v = u / tt;
    (a + t.scale(v), [i, j, 0, 0], [1.0 - v, v, 0.0, 0.0], 2)
}

/// Triangle `s[i]`, `s[j]`, `s[k]` by its Voronoi regions (Ericson,
/// Real-Time Collision Detection, 5.1.5), with the origin as the point.
fn triangle(s: &[Vec3], i: usize, j: usize, k: usize) -> Sub {
    let (a, b, c) = (s[i], s[j], s[k]);
    let (ab, ac) = (b - a, c - a);
    let (d1, d2) = (-ab.dot(a), -ac.dot(a));
    if d1 <= 0.0 && d2 <= 0.0 {
        return vertex(s, i);
    }
    let (d3, d4) = (-ab.dot(b), -ac.dot(b));
    if d3 >= 0.0 && d4 <= d3 {
        return vertex(s, j);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return segment(s, i, j);
    }
    let (d5, d6) = (-ab.dot(c), -ac.dot(c));
    if d6 >= 0.0 && d5 <= d6 {
        return vertex(s, k);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return segment(s, i, k);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return segment(s, j, k);
    }
    let den = va + vb + vc;
    if den.is_nan() || den <= 0.0 {
        // Degenerate (collinear) triangle: the best of its edges.
        return best([segment(s, i, j), segment(s, i, k), segment(s, j, k)]);
    }
    let (v, w) = (vb / den, vc / den);
    (a + ab.scale(v) + ac.scale(w), [i, j, k, 0], [1.0 - v - w, v, w, 0.0], 3)
}

/// The candidate nearest the origin (the first of equal norms).
fn best<const N: usize>(c: [Sub; N]) -> Sub {
    let mut out = c[0];
    for x in &c[1..] {
        if x.0.norm_squared() < out.0.norm_squared() {
            out = *x;
        }
    }
    out
}

/// Tetrahedron `s[0..4]`: the origin itself when it lies inside (by the
/// signed volumes), else the nearest of the faces that face it (all four
/// when the tetrahedron is too flat to tell).
fn tetrahedron(s: &[Vec3]) -> Sub {
    let a = s[0];
    let (ab, ac, ad) = (s[1] - a, s[2] - a, s[3] - a);
    let vol = ab.dot(ac.cross(ad));
    let size = ab.norm() * ac.norm() * ad.norm();
    let p = -a;
    let lb = p.dot(ac.cross(ad));
    let lc = ab.dot(p.cross(ad));
    let ld = ab.dot(ac.cross(p));
    let flat = vol.is_nan() || vol.abs() <= 1e-12 * size;
    if !flat {
        let (lb, lc, ld) = (lb / vol, lc / vol, ld / vol);
        let la = 1.0 - lb - lc - ld;
        if la >= 0.0 && lb >= 0.0 && lc >= 0.0 && ld >= 0.0 {
            let x = a.scale(la) + s[1].scale(lb) + s[2].scale(lc) + s[3].scale(ld);
            return (x, [0, 1, 2, 3], [la, lb, lc, ld], 4);
        }
        // A face is a candidate when the origin is beyond it (the weight
        // of the opposite vertex is negative).
        let w = [la, lb, lc, ld];
        let faces = [(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)];
        let mut out: Option<Sub> = None;
        for (f, &(i, j, k)) in faces.iter().enumerate() {
            if w[f] < 0.0 {
                let t = triangle(s, i, j, k);
                if out.is_none_or(|o| t.0.norm_squared() < o.0.norm_squared()) {
                    out = Some(t);
                }
            }
        }
        if let Some(o) = out {
            return o;
        }
    }
    best([triangle(s, 1, 2, 3), triangle(s, 0, 2, 3), triangle(s, 0, 1, 3), triangle(s, 0, 1, 2)])
}

/// The support search: the first point with the smallest `d.p`.
#[inline(always)]
fn most_opposed(points: &[Vec3], d: Vec3) -> usize {
    // Two independent chains (even and odd points), then the earlier of
    // equal minima.
    let (mut ja, mut ba, mut jb, mut bb) = (0, f64::INFINITY, 0, f64::INFINITY);
    let mut pairs = points.chunks_exact(2);
    for (i, pr) in pairs.by_ref().enumerate() {
        let (va, vb) = (d.dot(pr[0]), d.dot(pr[1]));
        if va < ba {
            (ja, ba) = (2 * i, va);
        }
        if vb < bb {
            (jb, bb) = (2 * i + 1, vb);
        }
    }
    if let [p] = pairs.remainder() {
        let v = d.dot(*p);
        if v < ba {
            (ja, ba) = (points.len() - 1, v);
        }
    }
    if bb < ba || (bb == ba && jb < ja) {
        jb
    } else {
        ja
    }
}

/// Gilbert-Johnson-Keerthi on a point set: the support point most opposed
/// to the current nearest point joins the simplex, whose own nearest point
/// (closed forms for segments, triangles and tetrahedra) and carrying face
/// replace them, until no point is more opposed than `EPS` times the
/// larger squared norm of the two (the optimality test of [`wolfe`]), the
/// origin is inside a tetrahedron of the points, or the distance stops
/// falling (rounding). Starts from the first point. On the learned
/// constraint's 16-point hulls it is faster than Wolfe's algorithm, with
/// answers within 1e-15 of it (`docs/design/performance.md`).
fn gjk(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], [f64; CORRAL], usize)> {
    gjk_core(points, |_, _| false)
}

/// [`gjk`], ending early (with the current point) when `stop(|x|^2, p.x)`
/// holds for the current point `x` and the point `p` most opposed to it.
#[inline(always)]
fn gjk_core(points: &[Vec3], mut stop: impl FnMut(f64, f64) -> bool) -> Option<(Vec3, [usize; CORRAL], [f64; CORRAL], usize)> {
    if points.is_empty() {
        return None;
    }
    // From the first point (callers pass the nearest sample first); the
    // optimality tolerance is relative to the larger of the current and
    // the support point's squared norm (the data's scale where it matters).
    let mut corral = [0usize; CORRAL];
    let mut lambda = [0.0f64; CORRAL];
    lambda[0] = 1.0;
    let mut m = 1;
    let mut x = points[0];
    let mut xx = x.norm_squared();
    for _ in 0..(4 * points.len() + 16) {
        let j = most_opposed(points, x);
        let pj = points[j];
        let scale = xx.max(pj.norm_squared()).max(f64::MIN_POSITIVE);
        let support = x.dot(pj);
        if stop(xx, support) || support >= xx - EPS * scale || corral[..m].contains(&j) || m >= 4 {
            break;
        }
        corral[m] = j;
        m += 1;
        let mut s = [Vec3::default(); 4];
        for (slot, &c) in s.iter_mut().zip(&corral[..m]) {
            *slot = points[c];
        }
        let (y, idx, w, n) = match m {
            2 => segment(&s, 0, 1),
            3 => triangle(&s, 0, 1, 2),
            _ => tetrahedron(&s),
        };
        let yy = y.norm_squared();
        if yy.is_nan() || yy >= xx {
            m -= 1;
            break;
        }
        let old = corral;
        for t in 0..n {
            corral[t] = old[idx[t]];
            lambda[t] = w[t];
        }
        m = n;
        (x, xx) = (y, yy);
        if m == 4 {
            // Inside a tetrahedron of the points: the origin itself.
            break;
        }
    }
    Some((x, corral, lambda, m))
}

/// Wolfe's algorithm on fixed-size corrals: the point, the corral's point
/// indices and weights, and the corral's size.
fn wolfe(points: &[Vec3]) -> Option<(Vec3, [usize; CORRAL], [f64; CORRAL], usize)> {
    if points.is_empty() {
        return None;
    }
    let scale = points.iter().map(|p| p.norm_squared()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let first = (0..points.len()).min_by(|&a, &b| points[a].norm_squared().total_cmp(&points[b].norm_squared())).expect("non-empty");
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

    /// The hull point of `(point, weights)`: weights non-negative summing
    /// to 1 over distinct indices, rebuilding the point.
    fn assert_carried(pts: &[Vec3], x: Vec3, w: &[(usize, f64)], what: &str) {
        let total: f64 = w.iter().map(|p| p.1).sum();
        assert!((total - 1.0).abs() < 1e-9 && w.iter().all(|p| p.1 >= 0.0), "{what}: weights {w:?}");
        let mut idx: Vec<usize> = w.iter().map(|p| p.0).collect();
        idx.sort_unstable();
        idx.dedup();
        assert!(idx.len() == w.len() && idx.iter().all(|&i| i < pts.len()) && w.len() <= 4, "{what}: {w:?}");
        let scale = pts.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let recon = w.iter().fold(Vec3::default(), |a, &(i, l)| a + pts[i].scale(l));
        assert!((recon - x).norm() <= 1e-9 * scale, "{what}: {recon:?} vs {x:?}");
    }

    #[test]
    fn gjk_agrees_with_wolfe_on_hard_sets() {
        // Random clouds and the awkward ones: duplicates, collinear and
        // coplanar sets (through the origin or not), the origin inside,
        // and the scales of near and far queries.
        let mut s = 5u64;
        let mut inside = 0;
        for case in 0..3000 {
            let n = 1 + case % 24;
            let scale = [1e-6, 1e-3, 1.0, 30.0][case % 4];
            let shift = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)).scale([0.0, 0.3, 1.5][case / 4 % 3]);
            let kind = case / 12 % 5;
            let dir = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s));
            let mut pts: Vec<Vec3> = (0..n)
                .map(|_| {
                    let r = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s));
                    match kind {
                        0 => r + shift,
                        1 => dir.scale(lcg(&mut s)) + shift,
                        2 => Vec3::new(r.x, r.y, 0.0) + shift,
                        3 => Vec3::new(r.x, r.y, 1e-9 * r.z),
                        _ => r,
                    }
                })
                .collect();
            if case % 7 == 0 && n > 2 {
                pts[n - 1] = pts[0];
                pts[1] = pts[0];
            }
            let pts: Vec<Vec3> = pts.iter().map(|p| p.scale(scale)).collect();
            let (x, w) = min_norm_point(&pts).unwrap();
            let (y, _, _) = min_norm_wolfe(&pts).unwrap();
            let size = pts.iter().map(|p| p.norm()).fold(0.0, f64::max);
            assert_carried(&pts, x, &w, &format!("case {case}"));
            assert!((x.norm() - y.norm()).abs() <= 1e-9 * size, "case {case}: gjk {} wolfe {}", x.norm(), y.norm());
            // Wolfe's optimality certificate, to rounding.
            for p in &pts {
                assert!(x.dot(*p) >= x.norm_squared() - 1e-9 * size * size, "case {case}");
            }
            let (z, c, m) = min_norm_corral(&pts).unwrap();
            let bits = |v: Vec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
            assert_eq!((bits(z), &c[..m]), (bits(x), &w.iter().map(|p| p.0).collect::<Vec<_>>()[..]));
            inside += usize::from(x.norm() <= 1e-12 * size);
        }
        assert!(inside > 200, "the origin-inside cases are covered ({inside})");
    }

    #[test]
    fn within_answers_as_the_nearest_point_does() {
        // Against the full solve on random, flat and origin-containing
        // sets, at radii around each set's distance (away from it by more
        // than rounding); both answers occur.
        let mut s = 17u64;
        let (mut yes, mut no) = (0, 0);
        for case in 0..2000 {
            let n = 1 + case % 20;
            let shift = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)).scale([0.0, 0.4, 1.5][case % 3]);
            let flat = case % 5 == 0;
            let pts: Vec<Vec3> =
                (0..n).map(|_| Vec3::new(lcg(&mut s), lcg(&mut s), if flat { 0.0 } else { lcg(&mut s) }) + shift).collect();
            let d = min_norm(&pts).unwrap().norm();
            for f in [0.0, 0.5, 0.99, 1.01, 2.0] {
                let r = if d < 1e-12 { f * 1e-9 } else { d * f };
                if (r - d).abs() <= 1e-9 * d.max(1e-9) && f != 0.0 {
                    continue;
                }
                let want = d <= r;
                assert_eq!(within(&pts, r), want, "case {case}: distance {d}, radius {r}");
                // The corral answers the same, and its own hull is within
                // r (to rounding) when the answer is yes.
                let corral = within_corral(&pts, r);
                assert_eq!(corral.is_some(), want, "case {case}: corral");
                if let Some((c, m)) = corral {
                    assert!((1..=4).contains(&m) && c[..m].iter().all(|&i| i < n), "case {case}: corral {c:?} of {m}");
                    let sub: Vec<Vec3> = c[..m].iter().map(|&i| pts[i]).collect();
                    // (Four points: the origin inside them, which the
                    // brute force over faces does not see.)
                    let got = if m < 4 { brute(&sub) } else { min_norm(&sub).unwrap().norm() };
                    assert!(got <= r * (1.0 + 1e-9) + 1e-12, "case {case}: corral hull {got} > {r}");
                }
                if want {
                    yes += 1;
                } else {
                    no += 1;
                }
            }
        }
        assert!(yes > 1000 && no > 1000, "{yes} {no}");
        assert!(!within(&[], 1.0));
    }

    #[test]
    fn empty_and_single() {
        assert!(min_norm_point(&[]).is_none());
        let p = Vec3::new(1.0, 2.0, 3.0);
        assert_eq!(min_norm_point(&[p]).unwrap().0, p);
    }
}
