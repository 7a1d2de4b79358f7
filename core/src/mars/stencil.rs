//! The 16-neighbour grid stencil shared by MARS, its oracles and the
//! navigation lattice.
//!
//! The stencil's edges are the offsets `(±1, 0), (0, ±1)` (length 1 cell),
//! `(±1, ±1)` (sqrt 2) and the knight moves `(±2, ±1), (±1, ±2)` (sqrt 5).
//! The graph shortest path between two cells over-estimates their Euclidean
//! distance by at most [`STENCIL_MAX_RELATIVE_ERROR`].
//!
//! An edge may be used inside a region only when both end cells and every
//! cell its segment passes through are in the region: a diagonal move needs
//! both cells beside it, a knight move the two cells it crosses. So no move
//! cuts a corner or jumps over a cell outside the region, and a one-cell gap
//! in a region disconnects it.

/// The 16 offsets `(dx, dy)` in cells, in counter-clockwise order of their
/// angle starting at +x, so that neighbouring headings are neighbouring
/// indices.
pub const OFFSETS: [(i32, i32); 16] = [
    (1, 0),
    (2, 1),
    (1, 1),
    (1, 2),
    (0, 1),
    (-1, 2),
    (-1, 1),
    (-2, 1),
    (-1, 0),
    (-2, -1),
    (-1, -1),
    (-1, -2),
    (0, -1),
    (1, -2),
    (1, -1),
    (2, -1),
];

/// Worst-case relative over-estimate of the Euclidean distance by the
/// 16-neighbour stencil's shortest path: `sqrt(10 - 4 sqrt 5) - 1`, about
/// 2.749 %.
///
/// Derivation: within the cone between the edges (1, 0) and (2, 1), the
/// shortest path to (a, b) costs `(a - 2b) + b sqrt 5 = c . (a, b)` with
/// `c = (1, sqrt 5 - 2)`; the ratio `c . v / |v|` peaks at `|c| =
/// sqrt(1 + (sqrt 5 - 2)^2) = sqrt(10 - 4 sqrt 5) = 1.027 49` along `c`
/// (13.3 deg, inside the cone). Between (2, 1) and (1, 1) the same argument
/// gives `c = (sqrt 5 - sqrt 2, 2 sqrt 2 - sqrt 5)`, `|c| = 1.013 08` (35.8
/// deg): 1.3 %, the figure sometimes quoted for the whole stencil. By
/// symmetry these two cones cover every direction, so the worst case is
/// 2.749 %, reached near the direction (1, 0.236).
pub const STENCIL_MAX_RELATIVE_ERROR: f64 = 0.027_486_296_746_015_437;

/// Length of stencil edge `k`, in cells.
#[inline]
pub fn edge_length(k: usize) -> f64 {
    let (dx, dy) = OFFSETS[k];
    ((dx * dx + dy * dy) as f64).sqrt()
}

/// The cells, as offsets from the edge's start, that edge `k`'s segment
/// passes through besides its two ends (none for the four axis moves).
#[inline]
pub fn side_cells(k: usize) -> [(i32, i32); 2] {
    let (dx, dy) = OFFSETS[k];
    if dx.abs() == 2 {
        [(dx / 2, 0), (dx / 2, dy)]
    } else if dy.abs() == 2 {
        [(0, dy / 2), (dx, dy / 2)]
    } else if dx != 0 && dy != 0 {
        [(dx, 0), (0, dy)]
    } else {
        [(0, 0), (0, 0)]
    }
}

/// A region on an `nx` by `ny` grid: `mask[iy * nx + ix]` is true inside.
#[derive(Clone, Copy)]
pub struct Grid<'a> {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Grid-shaped membership.
    pub mask: &'a [bool],
}

impl Grid<'_> {
    #[inline]
    fn inside(&self, ix: i64, iy: i64) -> bool {
        ix >= 0 && iy >= 0 && (ix as usize) < self.nx && (iy as usize) < self.ny && self.mask[iy as usize * self.nx + ix as usize]
    }

    /// The end cell of edge `k` from cell `i` when the edge lies in the
    /// region (see the module docs), else `None`. `i` itself is assumed
    /// inside.
    #[inline]
    pub fn neighbour(&self, i: usize, k: usize) -> Option<usize> {
        let ix = (i % self.nx) as i64;
        let iy = (i / self.nx) as i64;
        let (dx, dy) = OFFSETS[k];
        let (jx, jy) = (ix + dx as i64, iy + dy as i64);
        if !self.inside(jx, jy) {
            return None;
        }
        if dx != 0 && dy != 0 {
            for (sx, sy) in side_cells(k) {
                if !self.inside(ix + sx as i64, iy + sy as i64) {
                    return None;
                }
            }
        }
        Some(jy as usize * self.nx + jx as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_constant_matches_its_closed_form() {
        let closed = (10.0 - 4.0 * 5f64.sqrt()).sqrt() - 1.0;
        assert!((closed - STENCIL_MAX_RELATIVE_ERROR).abs() < 1e-15);
    }

    #[test]
    fn offsets_are_sorted_by_angle_and_symmetric() {
        let angles: Vec<f64> = OFFSETS.iter().map(|&(x, y)| (y as f64).atan2(x as f64).rem_euclid(std::f64::consts::TAU)).collect();
        assert!(angles.windows(2).all(|w| w[0] < w[1]));
        for k in 0..16 {
            let (dx, dy) = OFFSETS[k];
            assert_eq!(OFFSETS[(k + 8) % 16], (-dx, -dy));
        }
    }

    #[test]
    fn a_one_cell_gap_blocks_every_edge() {
        // Column 2 of a 5 x 3 grid is outside: no edge may cross it.
        let (nx, ny) = (5, 3);
        let mask: Vec<bool> = (0..nx * ny).map(|i| i % nx != 2).collect();
        let g = Grid { nx, ny, mask: &mask };
        for i in (0..nx * ny).filter(|&i| mask[i]) {
            for k in 0..16 {
                if let Some(j) = g.neighbour(i, k) {
                    assert_eq!(i % nx < 2, j % nx < 2, "edge {k} from {i} crosses the gap");
                }
            }
        }
    }
}
