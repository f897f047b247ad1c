//! Sample thinning and the constraint of a joint that does not move.
//!
//! Recorded motion repeats itself: a joint held still for a second at 120
//! frames per second gives 120 copies of one rotation (plus noise in the
//! last digits of the file). Copies carry no information about the range
//! of motion, but they collapse the nearest-neighbour spacing `h` the
//! learned constraint measures its margin in, and fill each local hull
//! with one point. [`thin`] keeps one sample of each such cluster.
//!
//! A joint whose recorded rotations all lie within a small angle of each
//! other (a pelvis driven only through the root, a jaw, an eye) has no
//! range of motion to learn. [`StaticConstraint`] says what can be said:
//! a rotation is valid within `tol` of a recorded one.

use std::collections::HashMap;

use crate::constraint::{Constraint, SignedDistance, BOUNDARY_TOL};
use crate::error::{invalid, Error, Result};
use crate::learned::{exp_at, tangent};
use crate::quat::Quat;

/// Indices of a subset of `samples` in which no two are within `min_angle`
/// radians of each other (as rotations: `q` and `-q` are the same), taken
/// greedily in the order given: a sample is kept when it is farther than
/// `min_angle` from every sample kept before it. Every dropped sample is
/// within `min_angle` of a kept one. The same input gives the same indices
/// (ascending); repeating the input, in any order of copies, keeps the
/// first copy of each sample.
///
/// `min_angle <= 0` keeps every sample. Linear time: the samples go into
/// a grid of 4-D cells as wide as the chord of `min_angle`, so only the
/// 81 cells around a sample (and around its negation) are searched.
///
/// Samples need not be exactly unit: each is normalised for the test.
///
/// # Errors
/// A `min_angle` that is NaN or above pi/2, or a sample that is zero or
/// not finite.
pub fn thin(samples: &[Quat], min_angle: f64) -> Result<Vec<usize>> {
    if min_angle.is_nan() || min_angle > std::f64::consts::FRAC_PI_2 {
        return Err(invalid("min_angle", "radians in [0, pi/2]", min_angle));
    }
    let mut unit = Vec::with_capacity(samples.len());
    for (i, q) in samples.iter().enumerate() {
        if !q.is_finite() {
            return Err(Error::NonFinite { what: "quaternion", index: i });
        }
        unit.push(q.try_normalize().map_err(|_| Error::ZeroNorm { what: "quaternion", index: i })?);
    }
    if min_angle <= 0.0 {
        return Ok((0..samples.len()).collect());
    }
    let samples = &unit;
    // Rotation angle t between unit quaternions a, b: |a.b| = cos(t / 2);
    // with a.b >= 0 the chord |a - b| = 2 sin(t / 4).
    let chord = 2.0 * (min_angle / 4.0).sin();
    let cos_half = (min_angle / 2.0).cos();
    let cell = |q: Quat| q.to_array().map(|c| (c / chord).floor() as i64);
    let mut grid: HashMap<[i64; 4], Vec<usize>> = HashMap::new();
    let mut kept = Vec::new();
    for (i, &q) in samples.iter().enumerate() {
        let near = [q, -q].into_iter().any(|s| {
            let c = cell(s);
            (0..81).any(|n: i64| {
                let d = [n % 3 - 1, n / 3 % 3 - 1, n / 9 % 3 - 1, n / 27 - 1];
                let key = [c[0] + d[0], c[1] + d[1], c[2] + d[2], c[3] + d[3]];
                grid.get(&key).is_some_and(|v| v.iter().any(|&j| samples[j].dot(s) >= cos_half))
            })
        });
        if !near {
            grid.entry(cell(q)).or_default().push(i);
            kept.push(i);
        }
    }
    Ok(kept)
}

/// The largest rotation angle (radians) from the chordal mean of `samples`
/// (signs aligned to the first) to any of them: how far a joint moved.
/// 0 for one sample.
///
/// # Errors
/// No samples, or samples whose signed mean is zero (rotations spread over
/// the whole space, which no static joint is).
pub fn spread(samples: &[Quat]) -> Result<f64> {
    let first = *samples.first().ok_or(Error::Empty { what: "samples" })?;
    let mut m = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    for &q in samples {
        let q = if q.dot(first) < 0.0 { -q } else { q };
        m = Quat::from_xyzw(m.x + q.x, m.y + q.y, m.z + q.z, m.w + q.w);
    }
    let mean = m.try_normalize().map_err(|_| invalid("samples", "rotations with a mean", "samples whose mean is zero"))?;
    Ok(samples.iter().map(|&q| mean.angle_to(q)).fold(0.0, f64::max))
}

/// A joint that does not move: a rotation is valid when it is within `tol`
/// radians of one of the recorded rotations `refs`.
///
/// * [`is_valid`](Self::is_valid): `min angle(q, r) <= tol` (plus
///   [`BOUNDARY_TOL`]).
/// * [`correct`](Self::correct): a valid `q` unchanged, bit for bit; an
///   invalid one moved along the great circle from its nearest reference
///   `r` towards it, to angle `tol * (1 - 1e-9)` from `r`: inside, on the
///   boundary to within a nanoradian, in `q`'s hemisphere
///   (`dot(result, q) >= 0`).
/// * [`signed_distance`](Self::signed_distance): `min angle(q, r) - tol`.
///
/// The references are few (the recorded rotations thinned to `tol / 10`),
/// so queries scan them all.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticConstraint {
    refs: Vec<Quat>,
    tol: f64,
}

impl StaticConstraint {
    /// The recorded rotations `samples` (unit), thinned to `tol / 10`, and
    /// the tolerance `tol` in radians (in `(0, pi/2]`).
    ///
    /// # Errors
    /// No samples, a bad sample, or a tolerance out of range.
    pub fn new(samples: &[Quat], tol: f64) -> Result<Self> {
        if !(tol > 0.0 && tol <= std::f64::consts::FRAC_PI_2) {
            return Err(invalid("tol", "radians in (0, pi/2] (above 0 and at most 90 degrees)", tol));
        }
        if samples.is_empty() {
            return Err(Error::Empty { what: "samples" });
        }
        let keep = thin(samples, tol / 10.0)?;
        // (thin has checked that every sample normalises.)
        let refs = keep.into_iter().map(|i| samples[i].try_normalize().unwrap_or(Quat::IDENTITY)).collect();
        Ok(StaticConstraint { refs, tol })
    }

    /// The kept reference rotations.
    pub fn refs(&self) -> &[Quat] {
        &self.refs
    }

    /// The tolerance, radians.
    pub fn tol(&self) -> f64 {
        self.tol
    }

    /// The nearest reference (sign-aligned to `q`) and its angle to `q`.
    ///
    /// # Preconditions
    /// `q` has unit length.
    fn nearest(&self, q: Quat) -> (Quat, f64) {
        let mut best = (self.refs[0], -1.0);
        for &r in &self.refs {
            let d = r.dot(q).abs();
            if d > best.1 {
                best = (r, d);
            }
        }
        let r = if best.0.dot(q) < 0.0 { -best.0 } else { best.0 };
        (r, r.angle_to(q))
    }

    /// Whether `q` is within `tol` of a recorded rotation.
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn is_valid(&self, q: Quat) -> bool {
        self.nearest(q).1 <= self.tol + BOUNDARY_TOL
    }

    /// Signed angle to the boundary (radians, negative inside).
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn signed_distance(&self, q: Quat) -> f64 {
        self.nearest(q).1 - self.tol
    }

    /// `q` if valid, else the rotation `tol * (1 - 1e-9)` from its nearest
    /// reference towards `q`.
    ///
    /// # Preconditions
    /// `q` has unit length.
    pub fn correct(&self, q: Quat) -> Quat {
        let (r, angle) = self.nearest(q);
        if angle <= self.tol + BOUNDARY_TOL {
            return q;
        }
        // Along the log map at r (r is in q's hemisphere, so the result is
        // too).
        exp_at(r, tangent(r, q).scale(self.tol * (1.0 - 1e-9) / angle))
    }
}

impl Constraint for StaticConstraint {
    fn is_valid(&self, q: Quat) -> bool {
        StaticConstraint::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        StaticConstraint::correct(self, q)
    }
}

impl SignedDistance for StaticConstraint {
    fn signed_distance(&self, q: Quat) -> f64 {
        StaticConstraint::signed_distance(self, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quat::Vec3;

    fn turn(axis: Vec3, deg: f64) -> Quat {
        Quat::from_axis_angle(axis, deg.to_radians())
    }

    /// The plain definition: greedy over every kept sample.
    fn thin_reference(samples: &[Quat], min_angle: f64) -> Vec<usize> {
        let mut kept: Vec<usize> = Vec::new();
        for (i, &q) in samples.iter().enumerate() {
            if kept.iter().all(|&j| samples[j].angle_to(q) > min_angle) {
                kept.push(i);
            }
        }
        kept
    }

    fn cloud(n: usize, spread_deg: f64, seed: u64) -> Vec<Quat> {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|_| {
                let axis = Vec3::new(next(), next(), next()).try_normalize().unwrap_or(Vec3::X);
                let q = turn(axis, spread_deg * 2.0 * next().abs());
                // Some on the other side of the hemisphere.
                if next() > 0.3 {
                    -q
                } else {
                    q
                }
            })
            .collect()
    }

    #[test]
    fn thin_matches_the_greedy_definition() {
        for (n, spread, min) in [(2000, 10.0, 0.5), (1500, 40.0, 3.0), (800, 2.0, 0.01), (500, 170.0, 20.0)] {
            let data = cloud(n, spread, n as u64);
            let min = f64::to_radians(min);
            let got = thin(&data, min).unwrap();
            assert_eq!(got, thin_reference(&data, min), "spread {spread} min {min}");
            assert!(got.len() < n && got.len() > 1);
        }
    }

    #[test]
    fn thin_drops_repeats_and_jitter_and_keeps_first_copies() {
        let data = cloud(600, 30.0, 7);
        let once = thin(&data, 0.01f64.to_radians()).unwrap();
        // Every frame ten times in a row, and the whole set ten times over.
        let each: Vec<Quat> = data.iter().flat_map(|&q| std::iter::repeat_n(q, 10)).collect();
        let each_kept: Vec<usize> = thin(&each, 0.01f64.to_radians()).unwrap().into_iter().map(|i| i / 10).collect();
        assert_eq!(each_kept, once);
        let tiled: Vec<Quat> = (0..10).flat_map(|_| data.iter().copied()).collect();
        assert_eq!(thin(&tiled, 0.01f64.to_radians()).unwrap(), once);
        // 1e-4 degrees of jitter on copies (and -q for some): one per cluster.
        let jitter: Vec<Quat> = data
            .iter()
            .enumerate()
            .flat_map(|(i, &q)| {
                (0..5).map(move |c| {
                    let j = q * turn(Vec3::new(1.0, c as f64, i as f64 % 3.0).try_normalize().unwrap(), 1e-4);
                    if c % 2 == 1 {
                        -j
                    } else {
                        j
                    }
                })
            })
            .collect();
        assert_eq!(thin(&jitter, 0.01f64.to_radians()).unwrap().len(), once.len());
        assert_eq!(thin(&data, 0.0).unwrap().len(), data.len());
    }

    #[test]
    fn thin_refuses_bad_input() {
        assert!(thin(&[Quat::IDENTITY], f64::NAN).is_err());
        assert!(thin(&[Quat::IDENTITY], 2.0).is_err());
        assert!(thin(&[Quat::from_xyzw(0.0, 0.0, 0.0, 0.0)], 0.1).is_err());
        // Not quite unit is fine (it is normalised for the test).
        assert_eq!(thin(&[Quat::from_xyzw(0.0, 0.0, 0.0, 2.0), Quat::IDENTITY], 0.1).unwrap(), vec![0]);
        assert!(thin(&[Quat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0)], 0.1).is_err());
        assert!(thin(&[], 0.1).unwrap().is_empty());
    }

    #[test]
    fn spread_is_the_largest_angle_from_the_mean() {
        assert_eq!(spread(&[Quat::IDENTITY]).unwrap(), 0.0);
        let two = [turn(Vec3::Z, 10.0), -turn(Vec3::Z, -10.0)];
        assert!((spread(&two).unwrap() - 10f64.to_radians()).abs() < 1e-12);
        assert!(spread(&[]).is_err());
    }

    #[test]
    fn static_constraint_accepts_within_tol_and_corrects_onto_it() {
        let refs = [Quat::IDENTITY, turn(Vec3::Z, 1e-5), -turn(Vec3::Y, 0.3)];
        let c = StaticConstraint::new(&refs, 2f64.to_radians()).unwrap();
        assert!(c.refs().len() <= 3);
        for (axis, deg, valid) in [(Vec3::X, 1.9, true), (Vec3::X, 2.1, false), (Vec3::Y, 2.25, true), (Vec3::Y, -2.5, false)] {
            for q in [turn(axis, deg), -turn(axis, deg)] {
                assert_eq!(c.is_valid(q), valid, "{axis:?} {deg}");
                let nearest = refs.iter().map(|r| r.angle_to(q)).fold(f64::INFINITY, f64::min);
                assert!((c.signed_distance(q) - (nearest - 2f64.to_radians())).abs() < 1e-12);
                let fixed = c.correct(q);
                assert!(c.is_valid(fixed) && fixed.dot(q) >= 0.0);
                if valid {
                    assert_eq!(fixed.to_array().map(f64::to_bits), q.to_array().map(f64::to_bits));
                } else {
                    // On the boundary, on the way from the nearest reference.
                    assert!(c.signed_distance(fixed).abs() < 1e-8, "{}", c.signed_distance(fixed));
                    assert!((fixed.angle_to(q) - (nearest - 2f64.to_radians())).abs() < 1e-8);
                }
            }
        }
        // Far away (near the antipode of every reference) too.
        let far = turn(Vec3::X, 179.0);
        let fixed = c.correct(far);
        assert!(c.is_valid(fixed) && c.signed_distance(fixed).abs() < 1e-8);
        assert!(StaticConstraint::new(&refs, 0.0).is_err());
        assert!(StaticConstraint::new(&[], 0.1).is_err());
    }
}
