//! Distances to segments and polylines in the ground plane, metres: the
//! corridor's membership test, level 3's distance to the centre line.

/// Distance from `p` to the segment `a`-`b`.
pub fn point_segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

/// Distance from `p` to a polyline: to the point itself for a one-point
/// line, infinity for an empty one.
pub fn distance_to_polyline(p: (f64, f64), line: &[(f64, f64)]) -> f64 {
    match line {
        [] => f64::INFINITY,
        [a] => (p.0 - a.0).hypot(p.1 - a.1),
        _ => line.windows(2).map(|w| point_segment_distance(p, w[0], w[1])).fold(f64::INFINITY, f64::min),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn polyline_distance_matches_brute_force() {
        let line = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let p: (f64, f64) = (rng.random_range(-1.0..2.0), rng.random_range(-1.0..2.0));
            // Brute force: dense points along the line.
            let brute = (0..=2000)
                .map(|i| {
                    let t = i as f64 / 1000.0;
                    let q = if t <= 1.0 { (t, 0.0) } else { (1.0, t - 1.0) };
                    (p.0 - q.0).hypot(p.1 - q.1)
                })
                .fold(f64::INFINITY, f64::min);
            assert!((distance_to_polyline(p, &line) - brute).abs() < 1e-3);
        }
        assert_eq!(distance_to_polyline((3.0, 4.0), &[(0.0, 0.0)]), 5.0);
    }
}
