//! A regular height grid over the construction area Q.

/// Heights on a regular grid, row-major: the height of cell `(ix, iy)` is
/// `heights[iy * nx + ix]`, in metres, and its centre is at
/// `(origin_x + ix * cell, origin_y + iy * cell)`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cell edge length, metres.
    pub cell: f64,
    /// x of cell (0, 0)'s centre, metres.
    pub origin_x: f64,
    /// y of cell (0, 0)'s centre, metres.
    pub origin_y: f64,
    /// Heights, metres, `nx * ny` of them.
    pub heights: Vec<f64>,
}

impl HeightMap {
    /// A flat map at height `z`.
    pub fn flat(nx: usize, ny: usize, cell: f64, z: f64) -> Self {
        Self { nx, ny, cell, origin_x: 0.0, origin_y: 0.0, heights: vec![z; nx * ny] }
    }

    /// A map whose heights are `f(x, y)` at the cell centres.
    pub fn from_fn(nx: usize, ny: usize, cell: f64, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        let mut m = Self::flat(nx, ny, cell, 0.0);
        for iy in 0..ny {
            for ix in 0..nx {
                let (x, y) = m.cell_center(ix, iy);
                m.heights[iy * nx + ix] = f(x, y);
            }
        }
        m
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// True when the map has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat index of cell `(ix, iy)`.
    #[inline]
    pub fn index(&self, ix: usize, iy: usize) -> usize {
        iy * self.nx + ix
    }

    /// `(ix, iy)` of a flat index.
    #[inline]
    pub fn coords(&self, index: usize) -> (usize, usize) {
        (index % self.nx, index / self.nx)
    }

    /// Height of cell `(ix, iy)`.
    #[inline]
    pub fn at(&self, ix: usize, iy: usize) -> f64 {
        self.heights[self.index(ix, iy)]
    }

    /// World position of a cell's centre.
    #[inline]
    pub fn cell_center(&self, ix: usize, iy: usize) -> (f64, f64) {
        (self.origin_x + ix as f64 * self.cell, self.origin_y + iy as f64 * self.cell)
    }

    /// The cell whose square contains `(x, y)`, or `None` off the map.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fx = ((x - self.origin_x) / self.cell + 0.5).floor();
        let fy = ((y - self.origin_y) / self.cell + 0.5).floor();
        if fx < 0.0 || fy < 0.0 || fx >= self.nx as f64 || fy >= self.ny as f64 || !fx.is_finite() || !fy.is_finite() {
            return None;
        }
        Some((fx as usize, fy as usize))
    }

    /// The map's extent as `(min_x, min_y, max_x, max_y)`: the outer edges
    /// of the border cells.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let h = self.cell * 0.5;
        (
            self.origin_x - h,
            self.origin_y - h,
            self.origin_x + (self.nx as f64 - 1.0) * self.cell + h,
            self.origin_y + (self.ny as f64 - 1.0) * self.cell + h,
        )
    }

    /// True when `(x, y)` lies on the map.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y).is_some()
    }

    /// Bilinear interpolation between cell centres, clamped at the border.
    pub fn sample(&self, x: f64, y: f64) -> f64 {
        let gx = ((x - self.origin_x) / self.cell).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.origin_y) / self.cell).clamp(0.0, (self.ny - 1) as f64);
        let ix = (gx.floor() as usize).min(self.nx.saturating_sub(2));
        let iy = (gy.floor() as usize).min(self.ny.saturating_sub(2));
        if self.nx < 2 || self.ny < 2 {
            return self.at(ix.min(self.nx - 1), iy.min(self.ny - 1));
        }
        let tx = gx - ix as f64;
        let ty = gy - iy as f64;
        let h00 = self.at(ix, iy);
        let h10 = self.at(ix + 1, iy);
        let h01 = self.at(ix, iy + 1);
        let h11 = self.at(ix + 1, iy + 1);
        (h00 * (1.0 - tx) + h10 * tx) * (1.0 - ty) + (h01 * (1.0 - tx) + h11 * tx) * ty
    }

    /// The lowest of the four cell centres around `(x, y)` (the ones
    /// [`sample`](Self::sample) interpolates), clamped at the border: no
    /// surface through those heights, bilinear or triangulated either way,
    /// passes below it at `(x, y)`.
    pub fn lowest_corner(&self, x: f64, y: f64) -> f64 {
        let gx = ((x - self.origin_x) / self.cell).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.origin_y) / self.cell).clamp(0.0, (self.ny - 1) as f64);
        let (ix, iy) = (gx.floor() as usize, gy.floor() as usize);
        let (jx, jy) = ((ix + 1).min(self.nx - 1), (iy + 1).min(self.ny - 1));
        self.at(ix, iy).min(self.at(jx, iy)).min(self.at(ix, jy)).min(self.at(jx, jy))
    }

    /// Unit surface normal at a cell from central differences.
    pub fn normal(&self, ix: usize, iy: usize) -> [f64; 3] {
        let x0 = ix.saturating_sub(1);
        let x1 = (ix + 1).min(self.nx - 1);
        let y0 = iy.saturating_sub(1);
        let y1 = (iy + 1).min(self.ny - 1);
        let dx = if x1 > x0 { (self.at(x1, iy) - self.at(x0, iy)) / ((x1 - x0) as f64 * self.cell) } else { 0.0 };
        let dy = if y1 > y0 { (self.at(ix, y1) - self.at(ix, y0)) / ((y1 - y0) as f64 * self.cell) } else { 0.0 };
        let n = [-dx, -dy, 1.0];
        let l = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
        [n[0] / l, n[1] / l, n[2] / l]
    }

    /// Volume above `z = 0`, metres^3 (cell area times the sum of heights).
    pub fn volume(&self) -> f64 {
        self.heights.iter().sum::<f64>() * self.cell * self.cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_lookup_round_trips_centres() {
        let mut m = HeightMap::flat(5, 4, 0.1, 0.0);
        m.origin_x = -0.2;
        m.origin_y = 1.0;
        for iy in 0..4 {
            for ix in 0..5 {
                let (x, y) = m.cell_center(ix, iy);
                assert_eq!(m.cell_of(x, y), Some((ix, iy)));
                assert_eq!(m.cell_of(x + 0.049, y - 0.049), Some((ix, iy)));
            }
        }
        assert_eq!(m.cell_of(-0.26, 1.0), None);
        assert_eq!(m.cell_of(0.0, 1.36), None);
    }

    #[test]
    fn bilinear_sample_is_exact_on_planes() {
        let m = HeightMap::from_fn(6, 7, 0.05, |x, y| 0.3 * x - 0.2 * y + 0.1);
        for &(x, y) in &[(0.01, 0.02), (0.2, 0.27), (0.13, 0.3)] {
            assert!((m.sample(x, y) - (0.3 * x - 0.2 * y + 0.1)).abs() < 1e-12);
        }
        let n = m.normal(2, 3);
        let l = (0.3f64 * 0.3 + 0.2 * 0.2 + 1.0).sqrt();
        assert!((n[0] + 0.3 / l).abs() < 1e-9 && (n[1] - 0.2 / l).abs() < 1e-9);
    }
}
