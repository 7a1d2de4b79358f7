//! The corridor C(start, t) that restricted MARS works on.
//!
//! A corridor is the set of cells whose centres lie within `half_width` of a
//! polyline, the centre line. The paper's corridor, and Cairn's default, is
//! the straight segment from the robot's start to a target point t (the
//! two-point polyline). A bent corridor plugs in through the same type: a
//! path planner (for example the navigation A* of `crate::nav`, run on the
//! terrain with the ramp's slope limit) returns a polyline, and
//! [`Corridor::from_polyline`] turns it into the region; restricted MARS,
//! the gap and the target search take any `Corridor` and do not care how it
//! was bent. A bent corridor is not convex, so MARS on it uses geodesic
//! distances inside it, which the stencil pass handles as is.

use super::dijkstra::Window;
use crate::geom::HeightMap;
use crate::geom::polyline::distance_to_polyline;

/// Cells within `half_width` of a centre line, on a height map's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Corridor {
    /// The centre line, world (x, y) in metres; a straight corridor has two
    /// points.
    pub centerline: Vec<(f64, f64)>,
    /// Metres: the robot's half-width plus a margin.
    pub half_width: f64,
    /// Grid-shaped membership, `h.len()` flags.
    pub mask: Vec<bool>,
    /// The member cells' flat indices, ascending.
    pub cells: Vec<u32>,
}

impl Corridor {
    /// The straight corridor from `start` to `end`.
    pub fn straight(h: &HeightMap, start: (f64, f64), end: (f64, f64), half_width: f64) -> Self {
        Self::from_polyline(h, &[start, end], half_width)
    }

    /// The cells whose centres lie within `half_width` (inclusive, to 1e-12
    /// m) of the polyline. One point gives a disc; no points an empty
    /// corridor.
    pub fn from_polyline(h: &HeightMap, polyline: &[(f64, f64)], half_width: f64) -> Self {
        let win = Window::from_polyline(h, polyline, half_width);
        let mut mask = vec![false; h.len()];
        for &g in &win.global {
            mask[g as usize] = true;
        }
        Self { centerline: polyline.to_vec(), half_width, mask, cells: win.global }
    }

    /// Distance from a world point to the centre line, metres (infinity for
    /// an empty centre line). Filtering uses it to tell the corridor's sides
    /// from its middle.
    pub fn distance_to_centerline(&self, x: f64, y: f64) -> f64 {
        distance_to_polyline((x, y), &self.centerline)
    }

    /// True when the world point lies within the half-width of the centre
    /// line (the continuous corridor, not its cells).
    pub fn contains_point(&self, x: f64, y: f64) -> bool {
        self.distance_to_centerline(x, y) <= self.half_width + 1e-12
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::polyline::point_segment_distance;

    #[test]
    fn cells_match_a_brute_force_distance_test() {
        let mut h = HeightMap::flat(30, 20, 0.01, 0.0);
        h.origin_x = -0.05;
        for line in [vec![(0.0, 0.02), (0.2, 0.15)], vec![(0.0, 0.0), (0.1, 0.1), (0.2, 0.0)], vec![(0.1, 0.1)], vec![(-1.0, -1.0), (-0.5, -1.0)]] {
            let c = Corridor::from_polyline(&h, &line, 0.035);
            let expect: Vec<u32> = (0..h.len() as u32)
                .filter(|&i| {
                    let (ix, iy) = h.coords(i as usize);
                    let (x, y) = h.cell_center(ix, iy);
                    c.distance_to_centerline(x, y) <= 0.035 + 1e-12
                })
                .collect();
            assert_eq!(c.cells, expect, "polyline {line:?}");
            assert_eq!(c.mask.iter().filter(|&&m| m).count(), expect.len());
        }
    }

    #[test]
    fn random_segments_match_a_brute_force_distance_test() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let h = HeightMap::flat(37, 23, 0.01, 0.0);
        for _ in 0..200 {
            let mut p = || (rng.random_range(-0.1..0.47), rng.random_range(-0.1..0.33));
            let line = [p(), p()];
            let hw = rng.random_range(0.0..0.06);
            let c = Corridor::from_polyline(&h, &line, hw);
            let expect: Vec<u32> = (0..h.len() as u32)
                .filter(|&i| {
                    let (ix, iy) = h.coords(i as usize);
                    point_segment_distance(h.cell_center(ix, iy), line[0], line[1]) <= hw + 1e-12
                })
                .collect();
            assert_eq!(c.cells, expect, "{line:?} {hw}");
        }
    }

    #[test]
    fn straight_corridor_width_in_cells() {
        let h = HeightMap::flat(40, 21, 0.01, 0.0);
        let c = Corridor::straight(&h, (0.0, 0.1), (0.39, 0.1), 0.03);
        // Rows 7..=13 (centre row 10 +- 3 cells), all 40 columns.
        assert_eq!(c.cells.len(), 7 * 40);
        assert!(c.contains_point(0.2, 0.129) && !c.contains_point(0.2, 0.131));
    }
}
