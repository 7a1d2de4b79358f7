//! Where the reconstruction's volume error comes from (issue 17): every
//! mesh of a folder is scaled, laid on its lowest vertex and scanned as in
//! `stone_quality` (the same azimuths and noise seeds), and the seed mesh's
//! volume is split into factors against the truth:
//!
//! - footprint: plan-view convex hull area, of the observed points, of the
//!   extruded point set and of the seed mesh, over the true footprint's;
//! - height: the seed's over the true height;
//! - fill: volume / (footprint x height), the seed's over the truth's;
//! - the volume above and below the true mid-height plane, the seed's over
//!   the truth's;
//! - the convex hull of the extruded point set, and the seed, over the
//!   true volume (the gap between the two is what the implicit surface
//!   adds).
//!
//! ```text
//! cargo run --release -p cairn-core --example volume_budget -- [DIR] [--as-scanned]
//! ```
//! `--as-scanned` extrudes the points as scanned instead of the denoised
//! ones (the mirror plane at half their highest point), a variant measured
//! in docs/STONES.md. Prints one row per stone, then p10 / p50 / p90 of
//! each ratio and the median absolute volume error.

use cairn_core::geom::TriMesh;
use cairn_core::stone::{compare, extrude, geom2d, real, reconstruct};
use nalgebra::{Point2, Point3, Vector3};
use rand::SeedableRng;

fn footprint(points: &[Point3<f64>]) -> f64 {
    let xy: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p.x, p.y)).collect();
    geom2d::polygon_area(&geom2d::convex_hull(&xy))
}

/// Volume of the part of a closed mesh above the plane z = c: the signed
/// tetrahedra of its faces clipped to z >= c, from an apex on the plane
/// (so that the cap the plane cuts adds nothing).
fn volume_above(m: &TriMesh, c: f64) -> f64 {
    let apex = Vector3::new(0.0, 0.0, c);
    let mut v = 0.0;
    for t in &m.triangles {
        let corners = m.corners(t).map(|p| p.coords - apex);
        let mut poly: Vec<Vector3<f64>> = Vec::with_capacity(4);
        for i in 0..3 {
            let (p, q) = (corners[i], corners[(i + 1) % 3]);
            if p.z >= 0.0 {
                poly.push(p);
            }
            if (p.z >= 0.0) != (q.z >= 0.0) {
                poly.push(p + (q - p) * (p.z / (p.z - q.z)));
            }
        }
        for i in 1..poly.len().saturating_sub(1) {
            v += poly[0].dot(&poly[i].cross(&poly[i + 1])) / 6.0;
        }
    }
    v
}

mod common;
use common::quantile;

const COLUMNS: [&str; 9] =
    ["V/Vt", "A_obs/At", "A_ext/At", "A/At", "H/Ht", "fill/fill_t", "upper/upper_t", "lower/lower_t", "hull(ext)/Vt"];

fn main() {
    let mut dir = real::shipped_dir();
    let mut as_scanned = false;
    for a in std::env::args().skip(1) {
        if a == "--as-scanned" {
            as_scanned = true;
        } else {
            dir = std::path::PathBuf::from(a);
        }
    }
    let files = real::list(&dir).unwrap_or_else(|e| panic!("{e}"));
    println!("stones in {}: {}, {}", dir.display(), files.len(), if as_scanned { "extruded as scanned" } else { "extruded denoised (the pipeline's)" });
    println!("{:<12} {}", "stone", COLUMNS.map(|c| format!("{c:>13}")).join(""));
    let mut rows: Vec<[f64; 9]> = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let name = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let Ok(truth) = real::load_rested(f, real::DATASET_UNIT_M) else { continue };
        // The scan of `compare::evaluate` for the same seed.
        let scan = compare::paper_scan(&truth, 0.001, &mut rand_chacha::ChaCha8Rng::seed_from_u64(i as u64));
        let (lo, hi) = truth.aabb();
        if scan.points.len() < cairn_core::stone::limits::MIN_POINTS {
            continue;
        }
        let points: Vec<Point3<f64>> = scan.points.iter().map(|p| Point3::new(p.x, p.y, p.z.max(0.0))).collect();
        let mut analysis = extrude::analyse(&points, scan.sensor_origin);
        if as_scanned {
            analysis.points = points.clone();
        }
        let ones = vec![1.0; analysis.contour.len()];
        let extruded = extrude::extrude(&analysis, &analysis.points, &ones);
        let Some(seed) = reconstruct::implicit_surface(&extruded.points, &extruded.normals, &Default::default()) else { continue };
        let Some(ext_hull) = reconstruct::convex_hull(&extruded.points) else { continue };
        let (vt, v) = (truth.signed_volume(), seed.signed_volume());
        let (at, a) = (footprint(&truth.vertices), footprint(&seed.vertices));
        let (ht, h) = (hi.z - lo.z, seed.aabb().1.z - seed.aabb().0.z);
        let half = lo.z + 0.5 * ht;
        let (upper_t, upper) = (volume_above(&truth, half), volume_above(&seed, half));
        let row = [
            v / vt,
            footprint(&points) / at,
            footprint(&extruded.points) / at,
            a / at,
            h / ht,
            (v / (a * h)) / (vt / (at * ht)),
            upper / upper_t,
            (v - upper) / (vt - upper_t),
            ext_hull.signed_volume() / vt,
        ];
        println!("{:<12} {}", name, row.map(|x| format!("{x:>13.3}")).join(""));
        rows.push(row);
    }
    println!();
    println!("{} stones; p10 / p50 / p90:", rows.len());
    for (k, c) in COLUMNS.iter().enumerate() {
        let v: Vec<f64> = rows.iter().map(|r| r[k]).collect();
        println!("{c:<14} {:.3} / {:.3} / {:.3}", quantile(&v, 0.1), quantile(&v, 0.5), quantile(&v, 0.9));
    }
    let err: Vec<f64> = rows.iter().map(|r| (r[0] - 1.0).abs()).collect();
    println!("volume error, median {:.3}", quantile(&err, 0.5));
}
