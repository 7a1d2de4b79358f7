//! The extrusion of paper III-B: from the visible top of a stone to a
//! crude closed point set with normals.
//!
//! Works in the ground frame (ground z = 0, z up). The observed contour is
//! the convex hull of the points seen from above. Each contour point takes
//! the height z0, the surface normal and the curvature of the observed
//! points nearest to it, and the unseen side is modelled as a circular arc
//! of that curvature continuing the surface outward and down until it is
//! vertical (or reaches the ground), then a vertical wall down to the
//! widest line. The arc's horizontal run is the contour's expansion: nil
//! where the camera saw the side down past the widest line or where the
//! surface was already vertical (the sensor's grazing rays bound the tilt
//! at the silhouette), more where the top was still flat at the contour.
//! The arc and the wall are sampled ("contour points along the vertical
//! boundary"); below the widest line the point set mirrors the part above
//! it (see [`extrude`] for why not a straight wall to the ground).

use super::{cloud, geom2d};
use nalgebra::{Point2, Point3, Vector2, Vector3};

/// Oriented points for reconstruction.
#[derive(Debug, Clone, Default)]
pub struct Oriented {
    /// Positions, m.
    pub points: Vec<Point3<f64>>,
    /// Outward unit normals.
    pub normals: Vec<Vector3<f64>>,
}

impl Oriented {
    fn push(&mut self, p: Point3<f64>, n: Vector3<f64>) {
        self.points.push(p);
        self.normals.push(n);
    }
}

/// What the extrusion found out about the observed surface, reused by the
/// Monte Carlo samples.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// Observed points (ground frame, z >= 0), denoised.
    pub points: Vec<Point3<f64>>,
    /// Their outward normals.
    pub normals: Vec<Vector3<f64>>,
    /// Contour samples: ground position, outward unit direction, height z0,
    /// normal tilt theta from the vertical (rad), curvature (1/m).
    pub contour: Vec<ContourPoint>,
    /// Sampling step of the added points, m.
    pub step: f64,
}

/// One sample of the observed contour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContourPoint {
    /// Position on the ground, m.
    pub at: Point2<f64>,
    /// Outward unit direction.
    pub out: Vector2<f64>,
    /// Height of the observed surface there, m.
    pub z0: f64,
    /// Tilt of the surface normal from the vertical towards `out`, rad.
    pub theta: f64,
    /// Curvature of the observed surface there, 1/m.
    pub kappa: f64,
}

/// Neighbours for normals and curvature.
const NEIGHBOURS: usize = 10;
/// Contour samples.
const CONTOUR_SAMPLES: usize = 48;
/// Largest expansion as a share of the footprint's equivalent radius.
pub const MAX_EXPANSION_SHARE: f64 = 0.5;

/// Analyses observed points (ground frame, at least 10, not coplanar).
/// `sensor` is the sensor position in the ground frame if known: normals
/// face it; otherwise they face away from the footprint's centre.
pub fn analyse(points: &[Point3<f64>], sensor: Option<Point3<f64>>) -> Analysis {
    let n = points.len();
    let nb = cloud::knn(points, NEIGHBOURS.min(n - 1));
    let centroid = cloud::principal(points).centroid;
    let foot = Point3::new(centroid.x, centroid.y, 0.0);
    let normals = cloud::normals(points, &nb, |p| match sensor {
        Some(s) => s - p,
        None => p - foot,
    });
    let curv = cloud::curvature(points, &normals, &nb);
    // Denoise: each point moves onto the plane fitted to its neighbourhood
    // (along its normal only), which removes most of the range noise of a
    // smooth stone surface.
    let points: Vec<Point3<f64>> = (0..n)
        .map(|i| {
            let c = nb[i].iter().fold(points[i].coords, |a, &j| a + points[j].coords) / (nb[i].len() + 1) as f64;
            let p = points[i];
            let mut q = p - normals[i] * normals[i].dot(&(p.coords - c));
            q.z = q.z.max(0.0);
            q
        })
        .collect();
    let points = &points[..];
    let xy: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p.x, p.y)).collect();
    let hull = geom2d::convex_hull(&xy);
    let area = geom2d::polygon_area(&hull).max(0.0);
    let radius = (area / std::f64::consts::PI).sqrt().max(1e-4);
    // Curvature bounds: no flatter than a sphere as wide as the footprint,
    // no sharper than a tenth of its radius.
    let (kmin, kmax) = (1.0 / (2.0 * radius), 10.0 / radius);
    let smoothed: Vec<f64> = (0..n)
        .map(|i| {
            let mut v: Vec<f64> = nb[i].iter().map(|&j| curv[j]).chain(std::iter::once(curv[i])).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2].clamp(kmin, kmax)
        })
        .collect();
    // Spacing of the observed points: median nearest-neighbour distance.
    let mut nn: Vec<f64> = (0..n).map(|i| nb[i].first().map_or(0.0, |&j| (points[j] - points[i]).norm())).collect();
    nn.sort_by(f64::total_cmp);
    let step = nn[n / 2].clamp(radius / 12.0, radius / 3.0);
    let ring = geom2d::resample(&hull, CONTOUR_SAMPLES);
    let m = ring.len();
    let contour = (0..m)
        .map(|k| {
            let (prev, next) = (ring[(k + m - 1) % m], ring[(k + 1) % m]);
            let t = next - prev;
            let out = if t.norm() > 0.0 { Vector2::new(t.y, -t.x).normalize() } else { Vector2::x() };
            let at = ring[k];
            // The three observed points nearest in plan view.
            let mut d: Vec<(f64, usize)> = xy.iter().enumerate().map(|(i, q)| ((q - at).norm_squared(), i)).collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let near: Vec<usize> = d.iter().take(3).map(|&(_, i)| i).collect();
            let w = near.len() as f64;
            let z0 = near.iter().map(|&i| points[i].z).sum::<f64>() / w;
            let kappa = near.iter().map(|&i| smoothed[i]).sum::<f64>() / w;
            let nrm = near.iter().fold(Vector3::zeros(), |a, &i| a + normals[i]);
            let horizontal = nrm.x * out.x + nrm.y * out.y;
            let mut theta = horizontal.max(0.0).atan2(nrm.z.max(0.0)).clamp(0.0, std::f64::consts::FRAC_PI_2);
            // Where the sensor looks outward across the contour, the
            // contour is its silhouette: the surface there is tangent to
            // the view ray, at least as steep as the ray's grazing tilt.
            // Neighbourhood normals, which average the flatter top, miss it.
            if let Some(s) = sensor {
                let d = (Point3::new(at.x, at.y, z0) - s).normalize();
                let across = d.x * out.x + d.y * out.y;
                if across > 0.0 {
                    theta = theta.max((-d.z).atan2(across).clamp(0.0, std::f64::consts::FRAC_PI_2));
                }
            }
            ContourPoint { at, out, z0, theta, kappa }
        })
        .collect();
    Analysis { points: points.to_vec(), normals, contour, step }
}

/// Expansion, wall top and arc end angle of one contour point scaled by
/// `factor` and bounded by `cap`. The unseen side is an arc from tilt
/// theta to vertical whose radius is the smaller of the observed
/// curvature's 1/kappa and the radius that turns vertical at `mid`, the
/// height where a stone resting on its flat side is widest (half its
/// observed height): a flat top must still bend down within the stone's
/// height. A contour point at or below `mid` was seen past the widest
/// line, and gets a wall only.
fn arc(c: &ContourPoint, factor: f64, cap: f64, mid: f64) -> (f64, f64, f64, f64) {
    let (s, co) = c.theta.sin_cos();
    let drop = c.z0 - mid;
    if drop <= 0.0 || co <= 1e-9 {
        return (0.0, c.z0, c.theta, 0.0);
    }
    let r = (1.0 / c.kappa).min(drop / co);
    let run = r * (1.0 - s);
    ((run * factor).clamp(0.0, cap), c.z0 - r * co, std::f64::consts::FRAC_PI_2, r)
}

/// The oriented point set of one extrusion: the observed points, the arcs
/// and walls outside the contour down to the widest line, expanded by
/// `factors[k]` times their modelled run (1 for the seed mesh), and below
/// the widest line the mirror image of everything above it.
///
/// The paper's vertical boundary runs straight down to the ground. On the
/// real stones it overestimates the volume by the whole rounded lower
/// edge: a pebble at rest on its broad side is nearly symmetric about its
/// widest section, so Cairn mirrors the visible profile about that height
/// (half the observed height) instead. The straight wall is what the naive
/// baseline does; docs/STONES.md compares the two.
pub fn extrude(a: &Analysis, observed: &[Point3<f64>], factors: &[f64]) -> Oriented {
    let mut upper = Oriented::default();
    for (p, n) in observed.iter().zip(&a.normals) {
        upper.push(*p, *n);
    }
    let xy: Vec<Point2<f64>> = a.contour.iter().map(|c| c.at).collect();
    let area = geom2d::polygon_area(&xy).max(0.0);
    let cap = MAX_EXPANSION_SHARE * (area / std::f64::consts::PI).sqrt();
    let step = a.step;
    let mid = 0.5 * a.points.iter().map(|p| p.z).fold(0.0, f64::max);
    for (k, c) in a.contour.iter().enumerate() {
        let f = factors.get(k).copied().unwrap_or(1.0);
        let (run, wall_top, phi_end, r) = arc(c, f, cap, mid);
        if run <= 0.0 {
            continue;
        }
        let scale = run / (r * (phi_end.sin() - c.theta.sin())).max(1e-12);
        let out3 = Vector3::new(c.out.x, c.out.y, 0.0);
        // Arc points between the observed rim and the wall.
        let arc_len = (phi_end - c.theta).max(0.0) * r;
        let arc_steps = (arc_len / step).ceil() as usize;
        for i in 1..=arc_steps {
            let phi = c.theta + (phi_end - c.theta) * i as f64 / arc_steps as f64;
            let h = r * (phi.sin() - c.theta.sin()) * scale;
            let z = c.z0 - r * (c.theta.cos() - phi.cos());
            let p = Point3::new(c.at.x, c.at.y, z.max(mid)) + out3 * h;
            upper.push(p, (out3 * phi.sin() + Vector3::z() * phi.cos()).normalize());
        }
        // The vertical boundary from the arc's end down to the widest line.
        let base = Point3::new(c.at.x, c.at.y, mid) + out3 * run;
        let wall_steps = ((wall_top - mid) / step).ceil() as usize;
        for i in 0..wall_steps {
            upper.push(base + Vector3::z() * ((wall_top - mid) * i as f64 / wall_steps as f64), out3);
        }
    }
    // Below the widest line: the mirror image of the upper part.
    let mut out = upper.clone();
    for (p, n) in upper.points.iter().zip(&upper.normals) {
        if p.z > mid {
            out.push(Point3::new(p.x, p.y, 2.0 * mid - p.z), Vector3::new(n.x, n.y, -n.z));
        }
    }
    out
}

/// The naive baseline: the observed points and their projections straight
/// down onto the ground (their convex hull is the baseline shape).
pub fn straight_down(points: &[Point3<f64>]) -> Vec<Point3<f64>> {
    points.iter().flat_map(|p| [*p, Point3::new(p.x, p.y, 0.0)]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_of_a_sphere_seen_at_its_rim() {
        // A sphere of radius R resting on the ground: at a rim point with
        // the normal 60 deg from the vertical (height 1.5 R), the
        // silhouette lies R (1 - sin 60) further out and the surface turns
        // vertical at the equator, R lower, at mid-height.
        let r = 0.02;
        let c = ContourPoint { at: Point2::origin(), out: Vector2::x(), z0: 1.5 * r, theta: 60f64.to_radians(), kappa: 1.0 / r };
        let (run, wall_top, phi, radius) = arc(&c, 1.0, 1.0, r);
        assert!((run - r * (1.0 - 60f64.to_radians().sin())).abs() < 1e-12);
        assert!((wall_top - r).abs() < 1e-12 && (radius - r).abs() < 1e-12);
        assert!((phi - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // A flatter observed curvature still turns vertical by mid-height.
        let flat = ContourPoint { kappa: 0.1 / r, ..c };
        let (_, wall_top, _, radius) = arc(&flat, 1.0, 1.0, r);
        assert!((wall_top - r).abs() < 1e-12 && (radius - r).abs() < 1e-12);
        // Seen at or below the widest line: a wall only.
        let low = ContourPoint { z0: 0.5 * r, ..c };
        assert_eq!(arc(&low, 1.0, 1.0, r).0, 0.0);
        // The factor scales the run, the cap bounds it.
        assert!((arc(&c, 2.0, 1.0, r).0 - 2.0 * run).abs() < 1e-12);
        assert!((arc(&c, 2.0, 0.001, r).0 - 0.001).abs() < 1e-12);
    }
}
