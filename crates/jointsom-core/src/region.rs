//! The swing-region family: exact valid regions of the limb direction,
//! each with its exact validity test and nearest valid orientation (the
//! ideals that learned constraints are measured against), and the
//! swing-twist constraint.
//!
//! A *swing region* restricts only the limb direction `v = q.rotate(axis)`
//! to a region of the unit sphere; twist about the limb is free. For such a
//! region the nearest valid orientation to `q` by rotation angle is
//! `shortest_arc(v, p) * q`, with `p` the nearest point of the region to `v`
//! on the sphere: any rotation taking `q` to an orientation whose limb is
//! `p'` turns `v` onto `p'` and so has an angle of at least the arc from `v`
//! to `p'`, and this one has exactly the arc to the nearest `p`. So each
//! region needs only `contains(v)` and `nearest(v)` on the sphere; a region
//! with a closed form for the whole rotation gives it instead
//! ([`SwingRegion::nearest_rotation`]).
//!
//! Regions here:
//! * [`Cap`]: a circular cap; centred on the rest axis it is Lee's conic
//!   constraint, [`crate::constraint::ConeConstraint`], corrected by Lee's
//!   clamp of the swing (twist kept);
//! * [`EllipticCap`]: two half-angles about perpendicular tangent axes,
//!   measured as swing angles (the log map at the rest axis);
//! * [`CapMinusCap`]: a cap with a smaller offset cap removed (a kidney,
//!   non-convex).

use crate::constraint::{Constraint, SignedDistance};
use crate::error::{invalid, Result};
use crate::quat::{Quat, Vec3};
use std::f64::consts::PI;

/// A region of limb directions on the unit sphere.
pub trait SwingRegion: Sync + Send {
    /// Whether the unit vector `v` lies in the (closed) region, within
    /// [`crate::constraint::BOUNDARY_TOL`] radians.
    fn contains(&self, v: Vec3) -> bool;

    /// The nearest point of the region's boundary to the unit vector `v`
    /// and its geodesic distance (radians).
    fn nearest_on_boundary(&self, v: Vec3) -> (Vec3, f64);

    /// The nearest point of the region to `v`: `v` itself when inside.
    fn nearest(&self, v: Vec3) -> Vec3 {
        if self.contains(v) {
            v
        } else {
            self.nearest_on_boundary(v).0
        }
    }

    /// Geodesic distance (radians) from `v` to the region's boundary:
    /// negative inside, positive outside.
    fn signed_distance(&self, v: Vec3) -> f64 {
        let d = self.nearest_on_boundary(v).1;
        if self.contains(v) {
            -d
        } else {
            d
        }
    }

    /// The nearest orientation by rotation angle to `q` whose limb (`axis`
    /// rotated by it) lies in the region: `q` itself, bit for bit, when its
    /// limb does. By default the shortest arc from the limb to
    /// [`SwingRegion::nearest`], applied after `q` (see the module docs).
    ///
    /// # Preconditions
    /// `axis` and `q` have unit length.
    fn nearest_rotation(&self, axis: Vec3, q: Quat) -> Quat {
        arc_to_nearest(self, axis, q)
    }
}

/// The default [`SwingRegion::nearest_rotation`]: `q` when its limb is in
/// `region`, else the shortest arc from the limb to the region's nearest
/// point, applied after `q`.
fn arc_to_nearest<R: SwingRegion + ?Sized>(region: &R, axis: Vec3, q: Quat) -> Quat {
    let v = q.rotate(axis);
    if region.contains(v) {
        return q;
    }
    let p = region.nearest(v);
    (Quat::shortest_arc(v, p) * q).try_normalize().unwrap_or(q)
}

fn unit(v: Vec3, name: &'static str) -> Result<Vec3> {
    v.try_normalize().map_err(|_| invalid(name, "a finite non-zero 3-vector", format!("{v:?}")))
}

fn angle_param(name: &'static str, a: f64, lo: f64, hi: f64) -> Result<f64> {
    if a.is_finite() && a >= lo && a <= hi {
        Ok(a)
    } else {
        Err(invalid(name, format!("radians in [{lo}, {hi}]"), a))
    }
}

/// The point at angle `theta` from `c` on the great circle from `c`
/// through `v`; when `v` is `c` or its antipode the direction is undefined
/// and [`Vec3::any_perpendicular`] of `c` is used.
fn toward(c: Vec3, v: Vec3, theta: f64) -> Vec3 {
    let perp = v - c.scale(c.dot(v));
    let n = perp.norm();
    let u = if n > 1e-300 { perp.scale(1.0 / n) } else { c.any_perpendicular() };
    c.scale(theta.cos()) + u.scale(theta.sin())
}

/// A circular cap: directions within `radius` of `center`.
///
/// Centred on the rest axis of a [`SwingConstraint`] it is Lee's cone
/// ([`crate::constraint::ConeConstraint`]) and its nearest rotation is
/// Lee's clamp of the swing; centred elsewhere, the default shortest arc
/// ([`SwingRegion::nearest_rotation`]). Against a 50-digit search for the
/// nearest valid rotation, the clamp's answers for random cones and
/// queries are off by a median 2e-16 radians (99th percentile 6e-16); the
/// largest errors seen, up to 4.3e-14, are for limbs within 8 degrees of
/// the antipode of the axis, where the nearest point is ill-conditioned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cap {
    center: Vec3,
    radius: f64,
}

impl Cap {
    /// # Errors
    /// A zero or non-finite center, or a radius outside `[0, pi]`.
    pub fn new(center: Vec3, radius: f64) -> Result<Cap> {
        Ok(Cap { center: unit(center, "center")?, radius: angle_param("radius", radius, 0.0, PI)? })
    }

    /// The centre direction (unit).
    pub fn center(&self) -> Vec3 {
        self.center
    }

    /// The angular radius, radians.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The nearest point of the boundary circle to `v`.
    pub fn nearest_on_circle(&self, v: Vec3) -> Vec3 {
        toward(self.center, v, self.radius)
    }

    /// The nearest rotation to `q` (unit) whose limb lies in the cap, for
    /// the rest axis at the centre (Lee's cone): `q` itself when its limb
    /// does; else Lee's clamp, see [`SwingRegion::nearest_rotation`].
    pub(crate) fn clamp_centred(&self, q: Quat) -> Quat {
        let axis = self.center;
        if self.contains(q.rotate(axis)) {
            return q;
        }
        let (swing, twist) = q.swing_twist(axis);
        let v = swing.vector();
        // |v| > 0: the swing angle exceeds the radius, which is >= 0.
        Quat::from_axis_angle(v.scale(1.0 / v.norm()), self.radius) * twist
    }
}

impl SwingRegion for Cap {
    #[inline]
    fn contains(&self, v: Vec3) -> bool {
        self.center.angle_to(v) <= self.radius + crate::constraint::BOUNDARY_TOL
    }

    fn nearest_on_boundary(&self, v: Vec3) -> (Vec3, f64) {
        let p = self.nearest_on_circle(v);
        (p, p.angle_to(v))
    }

    #[inline]
    fn signed_distance(&self, v: Vec3) -> f64 {
        self.center.angle_to(v) - self.radius
    }

    /// Centred on `axis` (Lee's cone): Lee's clamp. An invalid `q` has its
    /// swing (the swing-twist split about `axis`) turned to `radius` about
    /// the same swing axis, keeping its twist, and stays in the hemisphere
    /// of `q` (`dot(result, q) > 0`). A limb exactly opposite the axis has
    /// no defined swing axis; the swing part of the split supplies one: the
    /// axis of the half turn, with the sign [`Quat::canonical`] gives it, so
    /// that `q` and `-q` are corrected to the same rotation.
    ///
    /// Centred elsewhere (`center != axis`, compared component by
    /// component): the default shortest arc to [`Cap::nearest_on_circle`].
    fn nearest_rotation(&self, axis: Vec3, q: Quat) -> Quat {
        // Both ways give the same rotation in exact arithmetic. About the
        // axis the clamp is the nearer to it in floating point and the
        // faster; for an offset cap it would need a change of frame, which
        // costs more accuracy than the shortest arc loses.
        if self.center == axis {
            self.clamp_centred(q)
        } else {
            arc_to_nearest(self, axis, q)
        }
    }
}

/// An elliptic cap about `axis`: in swing coordinates (the log map at the
/// axis, `theta * (cos phi e1 + sin phi e2)`), the region
/// `(theta cos phi / a)^2 + (theta sin phi / b)^2 <= 1`, with `a` the swing
/// half-angle towards `e1` and `b` towards `e2 = axis x e1`. Both half-angles
/// are below pi, so the region never reaches the antipode.
///
/// The nearest point from outside has no closed form; it is found by a
/// dense scan of the boundary (`SCAN` azimuths) refined by golden-section
/// search in the best bracket: the distance is found to about 1e-12
/// radians and the point to about 1e-8 (the distance is flat at its
/// minimum). Tested against a dense brute force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EllipticCap {
    axis: Vec3,
    e1: Vec3,
    e2: Vec3,
    a: f64,
    b: f64,
}

const SCAN: usize = 720;

impl EllipticCap {
    /// `axis`: the rest direction; `toward`: any vector not parallel to it,
    /// whose component perpendicular to `axis` is `e1`; `a`, `b`: half-angles
    /// (radians, in `(0, pi)`) towards `e1` and `e2`.
    ///
    /// # Errors
    /// Zero, non-finite or parallel directions; half-angles out of range.
    pub fn new(axis: Vec3, toward: Vec3, a: f64, b: f64) -> Result<EllipticCap> {
        let axis = unit(axis, "axis")?;
        let t = unit(toward, "toward")?;
        let perp = t - axis.scale(axis.dot(t));
        if perp.norm() < 1e-9 {
            return Err(invalid("toward", "a direction not parallel to the axis", format!("{toward:?}")));
        }
        let e1 = perp.scale(1.0 / perp.norm());
        let e2 = axis.cross(e1);
        let a = angle_param("a", a, 1e-9, PI - 1e-9)?;
        let b = angle_param("b", b, 1e-9, PI - 1e-9)?;
        Ok(EllipticCap { axis, e1, e2, a, b })
    }

    /// Swing coordinates of `v`: (angle from the axis, azimuth from e1).
    fn polar(&self, v: Vec3) -> (f64, f64) {
        let theta = self.axis.angle_to(v);
        let phi = v.dot(self.e2).atan2(v.dot(self.e1));
        (theta, phi)
    }

    /// The boundary's angle from the axis at azimuth `phi`.
    pub fn boundary_angle(&self, phi: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        1.0 / ((c / self.a).powi(2) + (s / self.b).powi(2)).sqrt()
    }

    /// The boundary point at azimuth `phi`.
    pub fn boundary_point(&self, phi: f64) -> Vec3 {
        let (s, c) = phi.sin_cos();
        let theta = self.boundary_angle(phi);
        self.axis.scale(theta.cos()) + (self.e1.scale(c) + self.e2.scale(s)).scale(theta.sin())
    }

    /// The nearest boundary point to `v` and its distance.
    fn boundary_nearest(&self, v: Vec3) -> (Vec3, f64) {
        let dist = |phi: f64| self.boundary_point(phi).angle_to(v);
        let step = 2.0 * PI / SCAN as f64;
        let (mut best_i, mut best_d) = (0usize, f64::INFINITY);
        for i in 0..SCAN {
            let d = dist(i as f64 * step);
            if d < best_d {
                best_i = i;
                best_d = d;
            }
        }
        // Golden-section search in the bracket around the best sample.
        let (mut lo, mut hi) = ((best_i as f64 - 1.0) * step, (best_i as f64 + 1.0) * step);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        let (mut f1, mut f2) = (dist(x1), dist(x2));
        for _ in 0..80 {
            if f1 < f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - g * (hi - lo);
                f1 = dist(x1);
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + g * (hi - lo);
                f2 = dist(x2);
            }
        }
        let phi = 0.5 * (lo + hi);
        let p = self.boundary_point(phi);
        let d = p.angle_to(v);
        if d <= best_d {
            (p, d)
        } else {
            (self.boundary_point(best_i as f64 * step), best_d)
        }
    }
}

impl SwingRegion for EllipticCap {
    fn contains(&self, v: Vec3) -> bool {
        let (theta, phi) = self.polar(v);
        theta <= self.boundary_angle(phi) + crate::constraint::BOUNDARY_TOL
    }

    fn nearest_on_boundary(&self, v: Vec3) -> (Vec3, f64) {
        self.boundary_nearest(v)
    }
}

/// A cap with a smaller cap removed: `outer` minus the open interior of
/// `hole` (a kidney shape when the hole bites into the outer cap's edge).
/// Non-convex. The nearest point from outside is exact: it lies on one of
/// the boundary arcs (the outer circle outside the hole, the hole's circle
/// inside the outer cap), at the arc's nearest point or at an endpoint
/// where the two circles cross.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CapMinusCap {
    outer: Cap,
    hole: Cap,
}

impl CapMinusCap {
    /// # Errors
    /// Bad caps, or a hole that swallows the whole outer cap.
    pub fn new(outer: Cap, hole: Cap) -> Result<CapMinusCap> {
        let gap = outer.center.angle_to(hole.center);
        if hole.radius >= gap + outer.radius {
            return Err(invalid("hole", "a cap that leaves part of the outer cap", "one covering all of it"));
        }
        Ok(CapMinusCap { outer, hole })
    }

    /// The cap the hole is cut from.
    pub fn outer(&self) -> Cap {
        self.outer
    }

    /// The cap removed.
    pub fn hole(&self) -> Cap {
        self.hole
    }

    fn in_hole_open(&self, v: Vec3) -> bool {
        self.hole.center.angle_to(v) < self.hole.radius - crate::constraint::BOUNDARY_TOL
    }

    /// Where the two boundary circles cross (0 or 2 points).
    fn crossings(&self) -> Vec<Vec3> {
        // Points p with p.c1 = cos r1 and p.c2 = cos r2 on the unit sphere.
        let (c1, c2) = (self.outer.center, self.hole.center);
        let (h1, h2) = (self.outer.radius.cos(), self.hole.radius.cos());
        let d = c1.dot(c2);
        let det = 1.0 - d * d;
        if det < 1e-15 {
            return Vec::new();
        }
        let alpha = (h1 - h2 * d) / det;
        let beta = (h2 - h1 * d) / det;
        let base = c1.scale(alpha) + c2.scale(beta);
        let rest = 1.0 - base.norm_squared();
        if rest < 0.0 {
            return Vec::new();
        }
        let n = c1.cross(c2);
        let n = n.scale(1.0 / n.norm());
        let t = rest.sqrt();
        vec![base + n.scale(t), base - n.scale(t)]
    }

    /// The nearest boundary point to `v` and its distance.
    fn boundary_nearest(&self, v: Vec3) -> (Vec3, f64) {
        let mut cands: Vec<Vec3> = self.crossings();
        let p1 = self.outer.nearest_on_circle(v);
        if !self.in_hole_open(p1) {
            cands.push(p1);
        }
        let p2 = self.hole.nearest_on_circle(v);
        if self.outer.contains(p2) {
            cands.push(p2);
        }
        // The nearest point of a circle arc is its projection or an
        // endpoint; the farthest-point branch of each circle is never the
        // answer, but if a projection was cut away the endpoints cover it.
        cands.into_iter().map(|p| (p, p.angle_to(v))).fold((v, f64::INFINITY), |best, c| if c.1 < best.1 { c } else { best })
    }
}

impl SwingRegion for CapMinusCap {
    fn contains(&self, v: Vec3) -> bool {
        self.outer.contains(v) && !self.in_hole_open(v)
    }

    fn nearest_on_boundary(&self, v: Vec3) -> (Vec3, f64) {
        self.boundary_nearest(v)
    }
}

/// A swing region as a joint constraint: the limb (`axis` rotated by `q`)
/// must lie in the region; twist is free. With a [`Cap`] centred on the
/// axis it is Lee's cone, [`crate::constraint::ConeConstraint`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingConstraint<R: SwingRegion> {
    axis: Vec3,
    region: R,
}

impl<R: SwingRegion> SwingConstraint<R> {
    /// # Errors
    /// A zero or non-finite axis.
    pub fn new(axis: Vec3, region: R) -> Result<Self> {
        Ok(SwingConstraint { axis: unit(axis, "axis")?, region })
    }

    /// The rest axis of the limb (unit).
    pub fn axis(&self) -> Vec3 {
        self.axis
    }

    /// The region of limb directions.
    pub fn region(&self) -> &R {
        &self.region
    }

    /// # Preconditions
    /// `q` has unit length (likewise below).
    #[inline]
    pub fn is_valid(&self, q: Quat) -> bool {
        self.region.contains(q.rotate(self.axis))
    }

    /// The nearest valid orientation by rotation angle: `q` itself (bit for
    /// bit) when valid, else the region's
    /// [`SwingRegion::nearest_rotation`].
    #[inline]
    pub fn correct(&self, q: Quat) -> Quat {
        self.region.nearest_rotation(self.axis, q)
    }

    /// Signed rotation-angle distance to the boundary (negative inside).
    #[inline]
    pub fn signed_distance(&self, q: Quat) -> f64 {
        self.region.signed_distance(q.rotate(self.axis))
    }
}

impl<R: SwingRegion> Constraint for SwingConstraint<R> {
    fn is_valid(&self, q: Quat) -> bool {
        SwingConstraint::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        SwingConstraint::correct(self, q)
    }
}

impl<R: SwingRegion> SignedDistance for SwingConstraint<R> {
    fn signed_distance(&self, q: Quat) -> f64 {
        SwingConstraint::signed_distance(self, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(theta: f64, phi: f64) -> Vec3 {
        Vec3::new(theta.cos(), theta.sin() * phi.cos(), theta.sin() * phi.sin())
    }

    fn brute_nearest<R: SwingRegion>(r: &R, v: Vec3, n: usize) -> f64 {
        // Dense scan of a fine spherical grid of region points.
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in 0..n {
                let p = dir(PI * (i as f64 + 0.5) / n as f64, 2.0 * PI * j as f64 / n as f64);
                if r.contains(p) {
                    best = best.min(p.angle_to(v));
                }
            }
        }
        best
    }

    #[test]
    fn elliptic_cap_with_equal_axes_is_the_circular_cap() {
        let e = EllipticCap::new(Vec3::X, Vec3::Y, 1.0, 1.0).unwrap();
        let c = Cap::new(Vec3::X, 1.0).unwrap();
        for k in 0..200 {
            let v = dir(0.013 * k as f64 + 0.2, 0.7 * k as f64);
            assert_eq!(e.contains(v), c.contains(v));
            // The distance is flat at the optimum, so the point is found to
            // ~1e-8 while its distance agrees to ~1e-15.
            assert!((e.nearest(v) - c.nearest(v)).norm() < 1e-7, "k {k}");
            assert!((e.nearest(v).angle_to(v) - c.nearest(v).angle_to(v)).abs() < 1e-12, "k {k}");
        }
    }

    #[test]
    fn elliptic_cap_nearest_matches_brute_force() {
        let e = EllipticCap::new(Vec3::X, Vec3::new(0.0, 1.0, 0.3), 1.2, 0.5).unwrap();
        for k in 0..12 {
            let v = dir(0.3 + 0.22 * k as f64, 1.1 * k as f64);
            if e.contains(v) {
                continue;
            }
            let got = e.nearest(v).angle_to(v);
            let want = brute_nearest(&e, v, 500);
            assert!(got <= want + 1e-9 && want - got < 0.02, "k {k}: {got} vs {want}");
            assert!(e.contains(e.nearest(v)));
        }
    }

    #[test]
    fn kidney_nearest_matches_brute_force_and_is_valid() {
        let outer = Cap::new(Vec3::X, 1.4).unwrap();
        let hole = Cap::new(dir(1.3, 0.0), 0.6).unwrap();
        let k = CapMinusCap::new(outer, hole).unwrap();
        assert!(!k.contains(dir(1.2, 0.0)) && k.contains(dir(0.3, 0.0)) && k.contains(dir(1.2, PI)));
        for i in 0..16 {
            let v = dir(0.2 + 0.18 * i as f64, 0.4 * i as f64 - 1.0);
            let n = k.nearest(v);
            assert!(k.contains(n), "i {i}");
            if !k.contains(v) {
                let got = n.angle_to(v);
                let want = brute_nearest(&k, v, 500);
                assert!(got <= want + 1e-9 && want - got < 0.02, "i {i}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn swing_constraint_corrects_by_the_limb_arc_and_keeps_valid_bits() {
        let c = SwingConstraint::new(Vec3::X, Cap::new(Vec3::X, 0.8).unwrap()).unwrap();
        let q = Quat::from_axis_angle(Vec3::new(0.0, 0.6, 0.8), 2.0) * Quat::from_axis_angle(Vec3::X, 0.5);
        let r = c.correct(q);
        assert!(c.is_valid(r));
        assert!((q.angle_to(r) - (2.0 - 0.8)).abs() < 1e-12);
        // The cone's correction, bit for bit: the cone is this constraint.
        let lee = crate::constraint::ConeConstraint::new(Vec3::X, 0.8).unwrap().correct(q);
        assert_eq!(r.to_array().map(f64::to_bits), lee.to_array().map(f64::to_bits));
        let inside = Quat::from_axis_angle(Vec3::Z, 0.3);
        assert_eq!(c.correct(inside).to_array(), inside.to_array());
        assert!(c.signed_distance(inside) < 0.0 && c.signed_distance(q) > 0.0);
    }

    #[test]
    fn an_offset_cap_moves_the_limb_along_the_arc_to_its_nearest_boundary_point() {
        // Caps centred away from the rest axis (x): the limb v moves to the
        // point of the circle on the great circle from the centre through
        // v, by a rotation of exactly that arc (angle(v, centre) - radius).
        let mut s = 5u64;
        let mut u = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut n_moved = 0;
        for k in 0..400 {
            let center = dir(PI * u(), 2.0 * PI * u());
            let radius = 0.1 + 2.5 * u();
            let c = SwingConstraint::new(Vec3::X, Cap::new(center, radius).unwrap()).unwrap();
            let q = Quat::from_axis_angle(dir(PI * u(), 2.0 * PI * u()), 2.0 * PI * u());
            let v = q.rotate(Vec3::X);
            let r = c.correct(q);
            assert!(c.is_valid(r), "k {k}");
            if c.is_valid(q) {
                assert_eq!(r.to_array(), q.to_array());
                continue;
            }
            n_moved += 1;
            let theta = center.angle_to(v);
            let on_circle = center.scale(radius.cos()) + (v - center.scale(center.dot(v))).scale(radius.sin() / theta.sin());
            assert!((r.rotate(Vec3::X) - on_circle).norm() < 1e-9, "k {k}: limb {:?} vs {on_circle:?}", r.rotate(Vec3::X));
            assert!((q.angle_to(r) - (theta - radius)).abs() < 1e-12, "k {k}: moved {} for an arc of {}", q.angle_to(r), theta - radius);
        }
        assert!(n_moved > 100, "{n_moved} corrections checked");
    }
}

/// Swing plus twist (Lee's conic and axial constraints together): the
/// limb within `max_swing` of `axis`, and the twist about the limb (the
/// twist part of the swing-twist split about `axis`) within
/// `[twist_min, twist_max]`. The valid set is three-dimensional.
///
/// The nearest valid orientation by rotation angle has no closed form. It
/// maximises `|<q, s(theta, phi) t(tau)>|` over swings `s` of angle
/// `theta <= max_swing` at azimuth `phi` and twists `t(tau)` in range. For a
/// fixed swing the best twist is closed form (the dot product is
/// `A cos(tau/2) + B sin(tau/2)`), so the search runs over the swing only:
/// a grid of `GRID_THETA x GRID_PHI` swings, then a pattern search refining
/// the best few to about 1e-10 radians. Tests check it against a dense
/// brute force over all three parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingTwist {
    axis: Vec3,
    e1: Vec3,
    e2: Vec3,
    max_swing: f64,
    twist_min: f64,
    twist_max: f64,
}

const GRID_THETA: usize = 16;
const GRID_PHI: usize = 32;

impl SwingTwist {
    /// # Errors
    /// A bad axis, a swing outside `[0, pi]`, or a twist range not within
    /// `[-pi, pi]` with `twist_min <= twist_max`.
    pub fn new(axis: Vec3, max_swing: f64, twist_min: f64, twist_max: f64) -> Result<SwingTwist> {
        let axis = unit(axis, "axis")?;
        let max_swing = angle_param("max_swing", max_swing, 0.0, PI)?;
        let twist_min = angle_param("twist_min", twist_min, -PI, PI)?;
        let twist_max = angle_param("twist_max", twist_max, -PI, PI)?;
        if twist_min > twist_max {
            return Err(invalid("twist_min", format!("at most twist_max ({twist_max})"), twist_min));
        }
        let e1 = axis.any_perpendicular();
        let e2 = axis.cross(e1);
        Ok(SwingTwist { axis, e1, e2, max_swing, twist_min, twist_max })
    }

    /// The swing angle (radians, `[0, pi]`) and twist angle (`(-pi, pi]`).
    pub fn angles(&self, q: Quat) -> (f64, f64) {
        (self.axis.angle_to(q.rotate(self.axis)), q.twist_angle(self.axis))
    }

    /// # Preconditions
    /// `q` has unit length (likewise below).
    pub fn is_valid(&self, q: Quat) -> bool {
        let (s, t) = self.angles(q);
        let tol = crate::constraint::BOUNDARY_TOL;
        s <= self.max_swing + tol && t >= self.twist_min - tol && t <= self.twist_max + tol
    }

    /// Clamps swing and twist separately (the engine-style correction: what
    /// a PhysX/Unity/Unreal joint limit does). Valid input unchanged.
    pub fn clamp_separately(&self, q: Quat) -> Quat {
        if self.is_valid(q) {
            return q;
        }
        let (swing, _) = q.swing_twist(self.axis);
        let (theta, tw) = self.angles(q);
        let v = swing.vector();
        let s =
            if theta > self.max_swing && v.norm() > 0.0 { Quat::from_axis_angle(v.scale(1.0 / v.norm()), self.max_swing) } else { swing };
        let t = Quat::from_axis_angle(self.axis, tw.clamp(self.twist_min, self.twist_max));
        let r = s * t;
        if r.dot(q) < 0.0 {
            -r
        } else {
            r
        }
    }

    fn swing_quat(&self, theta: f64, phi: f64) -> Quat {
        let (sp, cp) = phi.sin_cos();
        let u = self.e1.scale(cp) + self.e2.scale(sp);
        // The swing axis is perpendicular to both the rest axis and the limb
        // direction (cos theta a + sin theta u): a x u.
        Quat::from_axis_angle(self.axis.cross(u), theta)
    }

    /// Best `|<q, s t(tau)>|` over the twist range, for the swing `s`.
    fn best_twist(&self, q: Quat, s: Quat) -> (f64, f64) {
        let a = Quat::from_xyzw(self.axis.x, self.axis.y, self.axis.z, 0.0);
        let (ca, cb) = (q.dot(s), q.dot(s * a));
        // f(tau) = A cos(tau/2) + B sin(tau/2) = R cos(tau/2 - psi); |f| peaks
        // at tau = 2 psi (mod 2 pi for |f|); otherwise at an end of the range.
        let psi = cb.atan2(ca);
        let f = |tau: f64| (ca * (0.5 * tau).cos() + cb * (0.5 * tau).sin()).abs();
        let mut best = (self.twist_min, f(self.twist_min));
        for tau in [self.twist_max, 2.0 * psi, 2.0 * psi - 2.0 * PI, 2.0 * psi + 2.0 * PI, 2.0 * psi - 4.0 * PI] {
            if tau >= self.twist_min && tau <= self.twist_max {
                let v = f(tau);
                if v > best.1 {
                    best = (tau, v);
                }
            }
        }
        best
    }

    fn objective(&self, q: Quat, theta: f64, phi: f64) -> f64 {
        self.best_twist(q, self.swing_quat(theta.clamp(0.0, self.max_swing), phi)).1
    }

    /// The nearest valid orientation by rotation angle (valid `q` unchanged,
    /// bit for bit), in the hemisphere of `q`.
    pub fn correct(&self, q: Quat) -> Quat {
        if self.is_valid(q) {
            return q;
        }
        let r = self.max_swing;
        let mut seeds: Vec<(f64, f64, f64)> = Vec::with_capacity(GRID_THETA * GRID_PHI + 2);
        for i in 0..=GRID_THETA {
            let theta = r * i as f64 / GRID_THETA as f64;
            let nphi = if i == 0 { 1 } else { GRID_PHI };
            for j in 0..nphi {
                let phi = 2.0 * PI * j as f64 / GRID_PHI as f64;
                seeds.push((self.objective(q, theta, phi), theta, phi));
            }
        }
        // The separate clamp's swing is a good seed too.
        let (cs, _) = self.clamp_separately(q).swing_twist(self.axis);
        let lv = cs.rotate(self.axis);
        let th = self.axis.angle_to(lv).min(r);
        let ph = lv.dot(self.e2).atan2(lv.dot(self.e1));
        seeds.push((self.objective(q, th, ph), th, ph));
        seeds.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal));
        let mut best = seeds[0];
        for &(f0, t0, p0) in seeds.iter().take(4) {
            let (mut f, mut t, mut p) = (f0, t0, p0);
            let (mut dt, mut dp) = (r / GRID_THETA as f64, 2.0 * PI / GRID_PHI as f64);
            while dt > 1e-12 || dp > 1e-12 {
                let mut moved = false;
                for (nt, np) in [(t + dt, p), (t - dt, p), (t, p + dp), (t, p - dp)] {
                    let nt = nt.clamp(0.0, r);
                    let v = self.objective(q, nt, np);
                    if v > f {
                        (f, t, p) = (v, nt, np);
                        moved = true;
                        break;
                    }
                }
                if !moved {
                    dt *= 0.5;
                    dp *= 0.5;
                }
            }
            if f > best.0 {
                best = (f, t, p);
            }
        }
        let s = self.swing_quat(best.1, best.2);
        let (tau, _) = self.best_twist(q, s);
        let out = s * Quat::from_axis_angle(self.axis, tau);
        if out.dot(q) < 0.0 {
            -out
        } else {
            out
        }
    }
}

impl Constraint for SwingTwist {
    fn is_valid(&self, q: Quat) -> bool {
        SwingTwist::is_valid(self, q)
    }

    fn correct(&self, q: Quat) -> Quat {
        SwingTwist::correct(self, q)
    }
}

#[cfg(test)]
mod swing_twist_tests {
    use super::*;

    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*s >> 11) as f64) / ((1u64 << 53) as f64)
    }

    fn random_quat(s: &mut u64) -> Quat {
        Quat::from_xyzw(lcg(s) - 0.5, lcg(s) - 0.5, lcg(s) - 0.5, lcg(s) - 0.5).try_normalize().unwrap()
    }

    #[test]
    fn correct_is_valid_nearest_and_keeps_valid_bits() {
        let c = SwingTwist::new(Vec3::X, 1.0, -0.5, 0.8).unwrap();
        let mut seed = 3u64;
        let (mut n_invalid, mut n_better_than_clamp) = (0, 0);
        for _ in 0..60 {
            let q = random_quat(&mut seed);
            let r = c.correct(q);
            assert!(c.is_valid(r));
            if c.is_valid(q) {
                assert_eq!(r.to_array(), q.to_array());
                continue;
            }
            n_invalid += 1;
            // Never farther than the separate clamp, nor than a brute force.
            let clamp = c.clamp_separately(q);
            assert!(c.is_valid(clamp));
            assert!(q.angle_to(r) <= q.angle_to(clamp) + 1e-12);
            if q.angle_to(r) < q.angle_to(clamp) - 1e-6 {
                n_better_than_clamp += 1;
            }
            let mut brute = f64::INFINITY;
            let steps = 40;
            for i in 0..=steps {
                for j in 0..(2 * steps) {
                    for k in 0..=steps {
                        let s = c.swing_quat(1.0 * i as f64 / steps as f64, PI * j as f64 / steps as f64);
                        let tau = -0.5 + 1.3 * k as f64 / steps as f64;
                        brute = brute.min(q.angle_to(s * Quat::from_axis_angle(Vec3::X, tau)));
                    }
                }
            }
            assert!(q.angle_to(r) <= brute + 1e-9, "{} vs brute {}", q.angle_to(r), brute);
            assert!(brute - q.angle_to(r) < 0.05);
        }
        assert!(n_invalid > 20);
        assert!(n_better_than_clamp > 0, "the separate clamp is sometimes not the nearest");
    }

    #[test]
    fn full_twist_range_reduces_to_the_cone() {
        let c = SwingTwist::new(Vec3::X, 0.9, -PI, PI).unwrap();
        let cone = crate::constraint::ConeConstraint::new(Vec3::X, 0.9).unwrap();
        let mut seed = 9u64;
        for _ in 0..50 {
            let q = random_quat(&mut seed);
            assert_eq!(c.is_valid(q), cone.is_valid(q));
            assert!(c.correct(q).angle_to(cone.correct(q)) < 1e-7);
        }
    }

    #[test]
    fn bad_parameters() {
        assert!(SwingTwist::new(Vec3::X, 1.0, 0.5, -0.5).is_err());
        assert!(SwingTwist::new(Vec3::X, 4.0, -0.5, 0.5).is_err());
        assert!(SwingTwist::new(Vec3::new(0.0, 0.0, 0.0), 1.0, -0.5, 0.5).is_err());
    }
}
