//! Plane geometry for top-view silhouettes: convex hull, smallest enclosing
//! circle, largest inscribed circle, principal axes and corner radius.

use nalgebra::{Matrix2, Point2, Vector2};

/// Convex hull of points, counter-clockwise, without collinear points
/// (Andrew's monotone chain). Fewer than three distinct points give them
/// back as they are.
pub fn convex_hull(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p: Vec<Point2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| (a - o).perp(&(b - o));
    let mut hull: Vec<Point2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point2<f64>>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for q in iter {
            while hull.len() >= start + 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

/// The smallest cross product (b - a) x (q - a) over the edges a -> b of
/// a counter-clockwise convex polygon: at least 0 exactly when `q` lies
/// inside it or on its boundary. Minus infinity for fewer than three
/// vertices.
pub fn convex_side(poly: &[Point2<f64>], q: &Point2<f64>) -> f64 {
    let k = poly.len();
    if k < 3 {
        return f64::NEG_INFINITY;
    }
    (0..k).map(|i| (poly[(i + 1) % k] - poly[i]).perp(&(q - poly[i]))).fold(f64::INFINITY, f64::min)
}

/// Area of a simple polygon (positive counter-clockwise).
pub fn polygon_area(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| poly[i].coords.perp(&poly[(i + 1) % n].coords)).sum::<f64>() * 0.5
}

/// Perimeter of a closed polygon.
pub fn perimeter(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| (poly[(i + 1) % n] - poly[i]).norm()).sum()
}

/// Principal axes of a polygon's area (second moments about its centroid):
/// the major axis first, as unit vectors.
pub fn principal_axes(poly: &[Point2<f64>]) -> [Vector2<f64>; 2] {
    let n = poly.len();
    let area = polygon_area(poly);
    let (mut cx, mut cy) = (0.0, 0.0);
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let w = a.coords.perp(&b.coords);
        cx += (a.x + b.x) * w;
        cy += (a.y + b.y) * w;
    }
    let c = Vector2::new(cx, cy) / (6.0 * area);
    let (mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (a, b) = (poly[i].coords - c, poly[(i + 1) % n].coords - c);
        let w = a.perp(&b);
        ixx += (a.x * a.x + a.x * b.x + b.x * b.x) * w;
        iyy += (a.y * a.y + a.y * b.y + b.y * b.y) * w;
        ixy += (a.x * b.y + 2.0 * a.x * a.y + 2.0 * b.x * b.y + b.x * a.y) * w;
    }
    // Covariance of the area: E[x^2], E[y^2], E[xy] up to a common factor.
    let cov = Matrix2::new(ixx / 12.0, ixy / 24.0, ixy / 24.0, iyy / 12.0);
    let eig = cov.symmetric_eigen();
    let (i0, i1) = if eig.eigenvalues[0] >= eig.eigenvalues[1] { (0, 1) } else { (1, 0) };
    [eig.eigenvectors.column(i0).normalize(), eig.eigenvectors.column(i1).normalize()]
}

/// Width of a point set along a direction.
pub fn width_along(points: &[Point2<f64>], dir: &Vector2<f64>) -> f64 {
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        let t = p.coords.dot(dir);
        (lo.min(t), hi.max(t))
    });
    hi - lo
}

fn circle_from_two(a: &Point2<f64>, b: &Point2<f64>) -> (Point2<f64>, f64) {
    let c = nalgebra::center(a, b);
    (c, (a - c).norm())
}

fn circle_from_three(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> Option<(Point2<f64>, f64)> {
    let (ab, ac) = (b - a, c - a);
    let d = 2.0 * ab.perp(&ac);
    if d.abs() < 1e-300 {
        return None;
    }
    let (b2, c2) = (ab.norm_squared(), ac.norm_squared());
    let ux = (ac.y * b2 - ab.y * c2) / d;
    let uy = (ab.x * c2 - ac.x * b2) / d;
    let centre = a + Vector2::new(ux, uy);
    Some((centre, Vector2::new(ux, uy).norm()))
}

/// Smallest circle enclosing the points (Welzl's incremental algorithm),
/// as (centre, radius). Pass the convex hull to keep it fast; the order is
/// scrambled deterministically, so the result does not depend on a seed.
pub fn min_enclosing_circle(points: &[Point2<f64>]) -> (Point2<f64>, f64) {
    let mut p = points.to_vec();
    // A fixed pseudo-random permutation (multiplicative stride) gives the
    // expected linear time of a shuffled input without an RNG.
    let n = p.len();
    if n > 2 {
        let stride = (0..n).map(|k| (n / 2 + 1 + k) % n).find(|&s| s > 0 && gcd(s, n) == 1).unwrap_or(1);
        p = (0..n).map(|i| points[(i * stride) % n]).collect();
    }
    let eps = 1e-12;
    let inside = |c: &(Point2<f64>, f64), q: &Point2<f64>| (q - c.0).norm() <= c.1 * (1.0 + eps) + 1e-15;
    let mut c = (p.first().copied().unwrap_or(Point2::origin()), 0.0);
    for i in 0..n {
        if inside(&c, &p[i]) {
            continue;
        }
        c = (p[i], 0.0);
        for j in 0..i {
            if inside(&c, &p[j]) {
                continue;
            }
            c = circle_from_two(&p[i], &p[j]);
            for k in 0..j {
                if !inside(&c, &p[k]) {
                    c = circle_from_three(&p[i], &p[j], &p[k]).unwrap_or(c);
                }
            }
        }
    }
    c
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Largest circle inscribed in a convex counter-clockwise polygon, as
/// (centre, radius). The distance to the nearest edge line is concave
/// inside a convex polygon, so a nested ternary search finds its maximum.
pub fn max_inscribed_circle(poly: &[Point2<f64>]) -> (Point2<f64>, f64) {
    let n = poly.len();
    if n < 3 {
        return (poly.first().copied().unwrap_or(Point2::origin()), 0.0);
    }
    // Edge half-planes n . p <= d with outward unit normals.
    let planes: Vec<(Vector2<f64>, f64)> = (0..n)
        .filter_map(|i| {
            let e = poly[(i + 1) % n] - poly[i];
            let len = e.norm();
            (len > 0.0).then(|| {
                let nrm = Vector2::new(e.y, -e.x) / len;
                (nrm, nrm.dot(&poly[i].coords))
            })
        })
        .collect();
    let clearance = |p: &Point2<f64>| planes.iter().map(|(nrm, d)| d - nrm.dot(&p.coords)).fold(f64::INFINITY, f64::min);
    let (xlo, xhi) = poly.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
    let (ylo, yhi) = poly.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
    let best_y = |x: f64| -> (f64, f64) {
        let (mut a, mut b) = (ylo, yhi);
        for _ in 0..80 {
            let m1 = a + (b - a) / 3.0;
            let m2 = b - (b - a) / 3.0;
            if clearance(&Point2::new(x, m1)) < clearance(&Point2::new(x, m2)) {
                a = m1;
            } else {
                b = m2;
            }
        }
        let y = 0.5 * (a + b);
        (y, clearance(&Point2::new(x, y)))
    };
    let (mut a, mut b) = (xlo, xhi);
    for _ in 0..80 {
        let m1 = a + (b - a) / 3.0;
        let m2 = b - (b - a) / 3.0;
        if best_y(m1).1 < best_y(m2).1 {
            a = m1;
        } else {
            b = m2;
        }
    }
    let x = 0.5 * (a + b);
    let (y, r) = best_y(x);
    (Point2::new(x, y), r.max(0.0))
}

/// The closed polygon resampled at `count` points evenly spaced along its
/// perimeter.
pub fn resample(poly: &[Point2<f64>], count: usize) -> Vec<Point2<f64>> {
    let n = poly.len();
    let total = perimeter(poly);
    if n == 0 || total <= 0.0 {
        return poly.to_vec();
    }
    let step = total / count as f64;
    let mut out = Vec::with_capacity(count);
    let (mut edge, mut along) = (0usize, 0.0f64);
    for k in 0..count {
        let target = k as f64 * step;
        loop {
            let len = (poly[(edge + 1) % n] - poly[edge]).norm();
            if target <= along + len || edge == n - 1 {
                let t = if len > 0.0 { ((target - along) / len).clamp(0.0, 1.0) } else { 0.0 };
                out.push(poly[edge] + (poly[(edge + 1) % n] - poly[edge]) * t);
                break;
            }
            along += len;
            edge += 1;
        }
    }
    out
}

/// Least-squares circle through points (Kasa fit), as its radius; `None`
/// for collinear points.
fn fit_circle_radius(points: &[Point2<f64>]) -> Option<f64> {
    let m = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / m;
    let (mut suu, mut suv, mut svv, mut suuu, mut svvv, mut suvv, mut svuu) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (u, v) = (p.x - c.x, p.y - c.y);
        suu += u * u;
        suv += u * v;
        svv += v * v;
        suuu += u * u * u;
        svvv += v * v * v;
        suvv += u * v * v;
        svuu += v * u * u;
    }
    let a = Matrix2::new(suu, suv, suv, svv);
    let rhs = Vector2::new(suuu + suvv, svvv + svuu) * 0.5;
    let centre = a.try_inverse()? * rhs;
    Some((centre.norm_squared() + (suu + svv) / m).sqrt())
}

/// Share of the perimeter on each side of a contour point that the corner
/// fit uses: 2.5 % (5 % in all) spans several facets of a 1000-face mesh's
/// silhouette yet stays below the corners of a pebble.
pub const CORNER_WINDOW: f64 = 0.025;

/// Radius of the sharpest corner of a convex polygon: the smallest radius
/// of least-squares circles fitted to windows of [`CORNER_WINDOW`] of the
/// perimeter on each side of 240 evenly spaced contour points.
pub fn smallest_corner_radius(poly: &[Point2<f64>]) -> f64 {
    const SAMPLES: usize = 240;
    let ring = resample(poly, SAMPLES);
    if ring.len() < SAMPLES {
        return 0.0;
    }
    let half = ((CORNER_WINDOW * SAMPLES as f64).round() as usize).max(1);
    let mut best = f64::INFINITY;
    let mut window = Vec::with_capacity(2 * half + 1);
    for i in 0..SAMPLES {
        window.clear();
        for k in 0..=2 * half {
            window.push(ring[(i + SAMPLES + k - half) % SAMPLES]);
        }
        if let Some(r) = fit_circle_radius(&window) {
            best = best.min(r);
        }
    }
    if best.is_finite() { best } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(r: f64, n: usize) -> Vec<Point2<f64>> {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                Point2::new(1.0 + r * a.cos(), -2.0 + r * a.sin())
            })
            .collect()
    }

    #[test]
    fn hull_of_square_with_interior_points() {
        let mut pts = vec![Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(1.0, 1.0), Point2::new(0.0, 1.0)];
        pts.push(Point2::new(0.5, 0.5));
        pts.push(Point2::new(0.5, 0.0));
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert!((polygon_area(&h) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn circles_of_a_rectangle_are_analytic() {
        let rect = vec![Point2::new(0.0, 0.0), Point2::new(4.0, 0.0), Point2::new(4.0, 2.0), Point2::new(0.0, 2.0)];
        let (c, r) = min_enclosing_circle(&rect);
        assert!((r - 5f64.sqrt()).abs() < 1e-9 && (c - Point2::new(2.0, 1.0)).norm() < 1e-9);
        let (_, ri) = max_inscribed_circle(&rect);
        assert!((ri - 1.0).abs() < 1e-6, "{ri}");
        let axes = principal_axes(&rect);
        assert!(axes[0].x.abs() > 0.999_999);
        assert!((width_along(&rect, &axes[0]) - 4.0).abs() < 1e-9);
    }

    #[test]
    fn min_enclosing_circle_matches_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let pts: Vec<Point2<f64>> = (0..25).map(|_| Point2::new(rng.random::<f64>(), rng.random::<f64>() * 2.0)).collect();
            let (c, r) = min_enclosing_circle(&pts);
            assert!(pts.iter().all(|p| (p - c).norm() <= r + 1e-9));
            // Brute force: the smallest of all two- and three-point circles
            // that contain every point.
            let mut best = f64::INFINITY;
            for i in 0..pts.len() {
                for j in i + 1..pts.len() {
                    let mut cands = vec![circle_from_two(&pts[i], &pts[j])];
                    for k in j + 1..pts.len() {
                        cands.extend(circle_from_three(&pts[i], &pts[j], &pts[k]));
                    }
                    for (cc, rr) in cands {
                        if rr < best && pts.iter().all(|p| (p - cc).norm() <= rr + 1e-9) {
                            best = rr;
                        }
                    }
                }
            }
            assert!((r - best).abs() < 1e-9, "{r} vs {best}");
        }
    }

    #[test]
    fn circle_corner_radius_is_its_radius() {
        let c = circle(0.7, 200);
        assert!((smallest_corner_radius(&c) - 0.7).abs() < 0.007, "{}", smallest_corner_radius(&c));
        let (_, ri) = max_inscribed_circle(&c);
        assert!((ri - 0.7).abs() < 1e-3);
        let (_, rc) = min_enclosing_circle(&c);
        assert!((rc - 0.7).abs() < 1e-9);
    }

    #[test]
    fn square_corners_are_sharp() {
        let sq = vec![Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(1.0, 1.0), Point2::new(0.0, 1.0)];
        // A window of 2.5 % of the perimeter (0.1) on each side of a right
        // angle fits a circle of about 0.05.
        let r = smallest_corner_radius(&sq);
        assert!(r < 0.1, "{r}");
    }
}
