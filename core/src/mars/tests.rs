//! MARS against its oracles, its defining properties, and target selection
//! against the plain exhaustive search.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::stencil::{Grid, edge_length};
use super::*;
use crate::geom::HeightMap;

const SLOPE: f64 = 0.364; // tan 20 deg
const EPS: f64 = 1e-12;

/// Rough random terrain: uniform noise plus a few tall spikes, 1 cm cells.
fn random_map(rng: &mut ChaCha8Rng, nx: usize, ny: usize) -> HeightMap {
    let mut h = HeightMap::flat(nx, ny, 0.01, 0.0);
    h.origin_x = rng.random_range(-1.0..1.0);
    h.origin_y = rng.random_range(-1.0..1.0);
    for z in &mut h.heights {
        *z = rng.random_range(0.0..0.02);
        if rng.random_bool(0.05) {
            *z += rng.random_range(0.0..0.15);
        }
    }
    h
}

fn random_region(rng: &mut ChaCha8Rng, n: usize) -> Vec<bool> {
    (0..n).map(|_| rng.random_bool(0.8)).collect()
}

fn full(h: &HeightMap) -> Vec<bool> {
    vec![true; h.len()]
}

#[test]
fn matches_geodesic_oracle_on_random_regions() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for case in 0..12 {
        let h = random_map(&mut rng, 14, 11);
        let region = match case % 3 {
            0 => full(&h),
            1 => random_region(&mut rng, h.len()),
            _ => Corridor::from_polyline(&h, &[(h.origin_x, h.origin_y), (h.origin_x + 0.1, h.origin_y + 0.09), (h.origin_x + 0.13, h.origin_y)], 0.025).mask,
        };
        let u = mars(&h, &region, SLOPE);
        let oracle = brute_force_geodesic(&h, &region, SLOPE);
        for i in 0..h.len() {
            assert!((u[i] - oracle[i]).abs() < EPS, "case {case} cell {i}: {} vs {}", u[i], oracle[i]);
        }
    }
}

/// On a full rectangle (convex, and stencil paths stay in the bounding box
/// of their ends) the pass lies below the Euclidean MARS by at most the
/// documented stencil error times the distance to the deciding cell.
#[test]
fn within_stencil_error_of_euclidean_oracle_on_rectangles() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut worst: f64 = 0.0;
    for _ in 0..6 {
        let h = random_map(&mut rng, 24, 19);
        let region = full(&h);
        let u = mars(&h, &region, SLOPE);
        let exact = brute_force_euclidean(&h, &region, SLOPE);
        for x in 0..h.len() {
            let (xx, xy) = h.coords(x);
            // The cell deciding exact(x), and its distance.
            let d_star = (0..h.len())
                .filter(|&y| {
                    let (yx, yy) = h.coords(y);
                    let d = (xx as f64 - yx as f64).hypot(xy as f64 - yy as f64) * h.cell;
                    (h.heights[y] - SLOPE * d - exact[x]).abs() < EPS
                })
                .map(|y| {
                    let (yx, yy) = h.coords(y);
                    (xx as f64 - yx as f64).hypot(xy as f64 - yy as f64) * h.cell
                })
                .fold(f64::INFINITY, f64::min);
            assert!(u[x] <= exact[x] + EPS, "stencil above Euclidean at {x}");
            let allowed = SLOPE * STENCIL_MAX_RELATIVE_ERROR * d_star;
            assert!(exact[x] - u[x] <= allowed + EPS, "cell {x}: error {} > {}", exact[x] - u[x], allowed);
            if d_star > 0.0 {
                worst = worst.max((exact[x] - u[x]) / (SLOPE * d_star));
            }
        }
    }
    assert!(worst > 0.0, "the stencil error never showed: the test would not catch an exact oracle swap");
}

/// On a straight corridor (convex, but with a staircase border) only the
/// one-sided bound u <= u_exact is guaranteed; the geodesic oracle checks
/// the exact values.
#[test]
fn below_euclidean_oracle_on_straight_corridors() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..4 {
        let h = random_map(&mut rng, 30, 20);
        let c = Corridor::straight(&h, h.cell_center(1, 2), h.cell_center(28, 17), 0.03);
        let u = mars(&h, &c.mask, SLOPE);
        let exact = brute_force_euclidean(&h, &c.mask, SLOPE);
        let geo = brute_force_geodesic(&h, &c.mask, SLOPE);
        for i in 0..h.len() {
            assert!(u[i] <= exact[i] + EPS);
            assert!((u[i] - geo[i]).abs() < EPS);
        }
    }
}

#[test]
fn stencil_distance_error_is_the_documented_worst_case() {
    let n = 61;
    let mask = vec![true; n * n];
    let d = stencil_distances(n, n, &mask, 0);
    let mut worst: f64 = 0.0;
    for (i, di) in d.iter().enumerate().skip(1) {
        let (x, y) = ((i % n) as f64, (i / n) as f64);
        let ratio = di / x.hypot(y);
        assert!((1.0 - EPS..=1.0 + STENCIL_MAX_RELATIVE_ERROR + EPS).contains(&ratio), "({x}, {y}): {ratio}");
        worst = worst.max(ratio - 1.0);
    }
    // Lattice directions come close to the irrational worst direction.
    assert!(worst > STENCIL_MAX_RELATIVE_ERROR - 1e-4, "worst {worst}");
}

/// A plateau of height H from column x0 on: along the axis the stencil is
/// exact, so u is the analytic ramp max(0, H - s (x0 - x)).
#[test]
fn analytic_ramp_before_a_plateau() {
    let (nx, ny, x0, top) = (40, 6, 30, 0.13);
    let h = HeightMap::from_fn(nx, ny, 0.01, |x, _| if x >= x0 as f64 * 0.01 - 1e-9 { top } else { 0.0 });
    let u = mars(&h, &full(&h), SLOPE);
    let mut volume = 0.0;
    for iy in 0..ny {
        for ix in 0..nx {
            let expect = if ix >= x0 { top } else { (top - SLOPE * (x0 - ix) as f64 * 0.01).max(0.0) };
            assert!((u[h.index(ix, iy)] - expect).abs() < EPS, "({ix}, {iy})");
            volume += (expect - h.at(ix, iy)) * 1e-4;
        }
    }
    let c = Corridor::from_polyline(&h, &[(0.0, 0.025)], 10.0); // every cell
    assert_eq!(c.cells.len(), h.len());
    assert!((restricted_mars(&h, &c, SLOPE).gap_volume - volume).abs() < 1e-15);
}

#[test]
fn properties_bound_slope_minimality() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for case in 0..8 {
        let h = random_map(&mut rng, 25, 20);
        let region = if case % 2 == 0 { full(&h) } else { random_region(&mut rng, h.len()) };
        let u = mars(&h, &region, SLOPE);
        let grid = Grid { nx: h.nx, ny: h.ny, mask: &region };
        for i in 0..h.len() {
            if !region[i] {
                assert_eq!(u[i], h.heights[i], "u = h outside the region");
                continue;
            }
            assert!(u[i] >= h.heights[i], "u >= h");
            let mut tight = u[i] == h.heights[i];
            for k in 0..16 {
                if let Some(j) = grid.neighbour(i, k) {
                    let w = SLOPE * edge_length(k) * h.cell;
                    assert!((u[i] - u[j]).abs() <= w + EPS, "slope bound on edge {i}-{j}");
                    tight |= u[j] - w >= u[i] - EPS;
                }
            }
            // Lowering u[i] by any amount breaks u >= h or the bound to the
            // neighbour that supports it.
            assert!(tight, "cell {i} could be lowered");
        }
    }
}

#[test]
fn monotone_in_h_and_idempotent() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..6 {
        let h1 = random_map(&mut rng, 30, 25);
        let mut h2 = h1.clone();
        for z in &mut h2.heights {
            *z += rng.random_range(0.0..0.03) * f64::from(rng.random_bool(0.3));
        }
        let region = random_region(&mut rng, h1.len());
        let u1 = mars(&h1, &region, SLOPE);
        let u2 = mars(&h2, &region, SLOPE);
        assert!(u1.iter().zip(&u2).all(|(a, b)| a <= b));
        let hu = HeightMap { heights: u1.clone(), ..h1.clone() };
        let uu = mars(&hu, &region, SLOPE);
        assert!(uu.iter().zip(&u1).all(|(a, b)| (a - b).abs() < EPS), "MARS of a MARS is itself");
    }
}

#[test]
fn unchanged_where_h_already_satisfies_the_bound() {
    // A plane and a cone whose slopes are at most s satisfy the bound on
    // every stencil edge (|g . v| <= |g| |v|).
    let g = SLOPE / 2f64.sqrt();
    let plane = HeightMap::from_fn(30, 30, 0.01, |x, y| 0.1 + g * x - g * y);
    let cone = HeightMap::from_fn(30, 30, 0.01, |x, y| 0.2 - SLOPE * (x - 0.13).hypot(y - 0.17));
    for h in [plane, cone] {
        let u = mars(&h, &full(&h), SLOPE);
        assert!(u.iter().zip(&h.heights).all(|(a, b)| (a - b).abs() < EPS));
    }
}

#[test]
fn target_selection_matches_plain_exhaustive_search() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let pool1 = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let pool2 = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let mut pruned_any = false;
    for case in 0..4 {
        let mut h = random_map(&mut rng, 48, 40);
        // A raised target area on the right, higher in some places.
        let targets: Vec<usize> = (0..h.len()).filter(|&i| h.coords(i).0 >= 40).collect();
        for &t in &targets {
            h.heights[t] += 0.08 + rng.random_range(0.0..0.05);
        }
        let start = (h.origin_x + 0.03, h.origin_y + 0.2);
        let half = 0.03 + 0.01 * case as f64;
        let plain = select_target_exhaustive(&h, start, &targets, half, SLOPE).unwrap();
        let a = select_target(&h, start, &targets, half, SLOPE, Some(&pool1)).unwrap();
        let b = select_target(&h, start, &targets, half, SLOPE, Some(&pool2)).unwrap();
        assert_eq!(plain.pruned, 0);
        assert_eq!(plain.evaluated, targets.len());
        assert_eq!(a.target_cell, plain.target_cell);
        assert_eq!(a.gap_volume, plain.gap_volume);
        assert_eq!(a.u, plain.u);
        assert_eq!(a.gap, plain.gap);
        assert_eq!(a.corridor, plain.corridor);
        assert_eq!(a.evaluated + a.pruned, targets.len());
        assert_eq!(a, b, "thread count changed the answer");
        pruned_any |= a.pruned > 0;
        // The gap is u - h on the corridor and zero elsewhere.
        for i in 0..h.len() {
            let expect = if a.corridor.mask[i] { a.u[i] - h.heights[i] } else { 0.0 };
            assert_eq!(a.gap[i], expect);
        }
    }
    assert!(pruned_any, "pruning never fired");
}

#[test]
fn target_selection_ties_and_edge_cases() {
    // Flat ground: every target needs no material; the lowest index wins.
    let h = HeightMap::flat(20, 10, 0.01, 0.05);
    let targets = vec![150, 37, 199, 37, 10_000];
    let s = select_target(&h, (0.0, 0.05), &targets, 0.02, SLOPE, None).unwrap();
    assert_eq!((s.target_cell, s.gap_volume, s.evaluated + s.pruned), (37, 0.0, 3));
    assert!(select_target(&h, (0.0, 0.05), &[10_000], 0.02, SLOPE, None).is_none());
    assert!(select_target_exhaustive(&h, (0.0, 0.05), &[], 0.02, SLOPE).is_none());
}

#[test]
fn stone_lower_bound_is_volume_over_packed_stone() {
    let v = crate::model::PAPER_MEAN_STONE_VOLUME;
    assert!((stone_lower_bound(30.0 * v * 0.6, v, 0.6) - 30.0).abs() < 1e-9);
    assert_eq!(stone_lower_bound(1.0, 0.0, 0.6), 0.0);
}

/// A serpentine of 16 one-cell lanes: each lane reverses the direction the
/// raster sweeps propagate in, so the sweeps cannot converge within
/// `MAX_SWEEPS` and the Dijkstra fallback has to finish.
#[test]
fn serpentine_region_exercises_the_dijkstra_fallback() {
    let (nx, lanes) = (20, 16);
    let ny = 2 * lanes - 1;
    let mut h = HeightMap::flat(nx, ny, 0.01, 0.0);
    let mut region = vec![false; h.len()];
    for lane in 0..lanes {
        for ix in 0..nx {
            region[h.index(ix, 2 * lane)] = true;
        }
        if lane + 1 < lanes {
            let ix = if lane % 2 == 0 { nx - 1 } else { 0 };
            region[h.index(ix, 2 * lane + 1)] = true;
        }
    }
    // The spike sits at the serpentine's far end; a gentle slope lets it
    // reach all the way back.
    let spike = h.index(if lanes % 2 == 0 { 0 } else { nx - 1 }, ny - 1);
    h.heights[spike] = 1.0;
    assert!(super::dijkstra::MAX_SWEEPS < lanes);
    let slope = 0.05;
    let u = mars(&h, &region, slope);
    let oracle = brute_force_geodesic(&h, &region, slope);
    for i in 0..h.len() {
        assert!((u[i] - oracle[i]).abs() < EPS, "cell {i}: {} vs {}", u[i], oracle[i]);
    }
    assert!(u[h.index(0, 0)] > 0.0, "the spike's influence reaches the start");
}

/// Restricted MARS sweeps corridors from their target end first; the fixed
/// point is the same as the plain pass's, for corridors in every direction.
#[test]
fn restricted_mars_is_mars_on_the_corridor_in_every_direction() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let h = random_map(&mut rng, 40, 40);
    let c = h.cell_center(20, 20);
    for k in 0..12 {
        let a = k as f64 * std::f64::consts::TAU / 12.0;
        let end = (c.0 + 0.18 * a.cos(), c.1 + 0.18 * a.sin());
        let corridor = Corridor::straight(&h, c, end, 0.03);
        let r = restricted_mars(&h, &corridor, SLOPE);
        let u = mars(&h, &corridor.mask, SLOPE);
        assert!(r.u.iter().zip(&u).all(|(a, b)| (a - b).abs() < EPS), "direction {k}");
        let vol: f64 = corridor.cells.iter().map(|&i| u[i as usize] - h.heights[i as usize]).sum::<f64>() * 1e-4;
        assert!((r.gap_volume - vol).abs() < 1e-15);
    }
}
