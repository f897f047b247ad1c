//! Deterministic synthetic orientations for examples, benches and tests
//! (the Python package has the seeded random samplers).

use crate::quat::{Quat, Vec3};

/// `n` shortest-arc orientations from +x whose limbs spread evenly over the
/// cap of half-angle `max_angle` (radians) about +x: a golden-angle spiral,
/// equal area per point. No RNG, so results are the same everywhere.
pub fn spiral_cap(n: usize, max_angle: f64) -> Vec<Quat> {
    let cos_max = max_angle.cos();
    (0..n)
        .map(|i| {
            let u = (i as f64 + 0.5) / n as f64;
            let cx = 1.0 - u * (1.0 - cos_max);
            let s = (1.0 - cx * cx).max(0.0).sqrt();
            let phi = i as f64 * 2.399_963_229_728_653;
            Quat::shortest_arc(Vec3::X, Vec3::new(cx, s * phi.cos(), s * phi.sin()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spiral_cap_stays_inside_and_fills_the_cap() {
        let q = spiral_cap(1000, 1.0);
        let angles: Vec<f64> = q.iter().map(|q| Vec3::X.angle_to(q.rotate(Vec3::X))).collect();
        assert!(angles.iter().all(|&a| a <= 1.0 + 1e-12));
        assert!(angles.iter().cloned().fold(0.0, f64::max) > 0.99);
        assert!(q.iter().all(|q| q.x == 0.0 && q.w >= 0.0));
    }
}
