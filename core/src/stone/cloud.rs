//! Point-cloud analysis: principal axes, k-nearest-neighbour normals and a
//! normal-variation curvature estimate.

use nalgebra::{Matrix3, Point3, Vector3};

/// Principal axes of a point set: the centroid, the standard deviations
/// along the axes (largest first) and the axes as matrix columns.
#[derive(Debug, Clone, Copy)]
pub struct Principal {
    /// Mean point.
    pub centroid: Point3<f64>,
    /// Standard deviations, decreasing, m.
    pub sigma: Vector3<f64>,
    /// Unit axes as columns, in the order of `sigma`.
    pub axes: Matrix3<f64>,
}

/// Principal component analysis of points (at least one).
pub fn principal(points: &[Point3<f64>]) -> Principal {
    let n = points.len().max(1) as f64;
    let centroid = Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n);
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    sorted_eigen(&cov, centroid)
}

fn sorted_eigen(cov: &Matrix3<f64>, centroid: Point3<f64>) -> Principal {
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let sigma = Vector3::from_fn(|i, _| eig.eigenvalues[order[i]].max(0.0).sqrt());
    let mut axes = Matrix3::from_columns(&[
        eig.eigenvectors.column(order[0]).into_owned(),
        eig.eigenvectors.column(order[1]).into_owned(),
        eig.eigenvectors.column(order[2]).into_owned(),
    ]);
    // Right-handed, so that the axes are a rotation.
    if axes.determinant() < 0.0 {
        let c = -axes.column(2);
        axes.set_column(2, &c);
    }
    Principal { centroid, sigma, axes }
}

/// Indices of the `k` nearest neighbours of every point (itself excluded),
/// by brute force: the clouds here hold at most a few thousand points.
pub fn knn(points: &[Point3<f64>], k: usize) -> Vec<Vec<usize>> {
    let k = k.min(points.len().saturating_sub(1));
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut d: Vec<(f64, usize)> =
                points.iter().enumerate().filter(|&(j, _)| j != i).map(|(j, q)| ((q - p).norm_squared(), j)).collect();
            if k < d.len() {
                d.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
                d.truncate(k);
            }
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d.into_iter().map(|(_, j)| j).collect()
        })
        .collect()
}

/// Unit normals from the plane through each point's neighbourhood, each
/// turned to face `viewpoint(point)` (the sensor, or away from the stone).
pub fn normals(points: &[Point3<f64>], neighbours: &[Vec<usize>], viewpoint: impl Fn(&Point3<f64>) -> Vector3<f64>) -> Vec<Vector3<f64>> {
    points
        .iter()
        .zip(neighbours)
        .map(|(p, nb)| {
            let mut local: Vec<Point3<f64>> = nb.iter().map(|&j| points[j]).collect();
            local.push(*p);
            let pr = principal(&local);
            let n = pr.axes.column(2).into_owned();
            if n.dot(&viewpoint(p)) < 0.0 { -n } else { n }
        })
        .collect()
}

/// Curvature at each point (1/m, positive where the surface is convex
/// towards its normals): the mean over its neighbours j of
/// (n_i - n_j) . (p_i - p_j) / |p_i - p_j|^2, which is 1/R on a sphere
/// of radius R.
pub fn curvature(points: &[Point3<f64>], normals: &[Vector3<f64>], neighbours: &[Vec<usize>]) -> Vec<f64> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let nb = &neighbours[i];
            let sum: f64 = nb
                .iter()
                .map(|&j| {
                    let d = p - points[j];
                    let l2 = d.norm_squared();
                    if l2 > 0.0 { (normals[i] - normals[j]).dot(&d) / l2 } else { 0.0 }
                })
                .sum();
            if nb.is_empty() { 0.0 } else { sum / nb.len() as f64 }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn sphere_normals_and_curvature() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let r = 0.02;
        let pts: Vec<Point3<f64>> = (0..300)
            .map(|_| {
                let v = Vector3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
                Point3::from(v.normalize() * r)
            })
            .collect();
        let nb = knn(&pts, 10);
        let n = normals(&pts, &nb, |p| p.coords);
        for (p, ni) in pts.iter().zip(&n) {
            assert!(ni.dot(&p.coords.normalize()) > 0.95);
        }
        let k = curvature(&pts, &n, &nb);
        let mean = k.iter().sum::<f64>() / k.len() as f64;
        assert!((mean - 1.0 / r).abs() < 0.1 / r, "{mean}");
    }

    #[test]
    fn principal_axes_of_a_line_are_degenerate() {
        let pts: Vec<Point3<f64>> = (0..20).map(|i| Point3::new(i as f64, 2.0 * i as f64, 0.0)).collect();
        let p = principal(&pts);
        assert!(p.sigma[1] < 1e-9 * p.sigma[0]);
        assert!((p.axes.column(0).dot(&Vector3::new(1.0, 2.0, 0.0).normalize())).abs() > 1.0 - 1e-12);
    }
}
