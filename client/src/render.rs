//! PNG pictures of a site: the height map, the MARS gap, the corridor, t*,
//! the path and ranked poses; histograms of stone morphology (plotters,
//! with an embedded DejaVu Sans font so no system font is needed).

use anyhow::{anyhow, Result};
use cairn_proto::v1 as pb;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use std::path::Path;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// What to draw over the maps.
#[derive(Debug, Default, Clone, Copy)]
pub struct Overlays<'a> {
    /// The MARS gap, its corridor and t*.
    pub gap: Option<&'a pb::MarsGap>,
    /// The path (or best partial path).
    pub nav: Option<&'a pb::Navigability>,
    /// The robot's start.
    pub start: Option<&'a pb::Pose2D>,
    /// Ranked deposition poses, drawn on the gap panel.
    pub poses: &'a [pb::RankedPose],
}

fn range(v: &[f64]) -> (f64, f64) {
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    if !lo.is_finite() { (0.0, 1.0) } else if hi - lo < 1e-12 { (lo, lo + 1e-3) } else { (lo, hi) }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>, title: &str, grid: &pb::HeightMap, values: &[f64], ov: &Overlays, draw_poses: bool) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (x0, y0) = (grid.origin_x - grid.cell / 2.0, grid.origin_y - grid.cell / 2.0);
    let (x1, y1) = (x0 + grid.nx as f64 * grid.cell, y0 + grid.ny as f64 * grid.cell);
    let (lo, hi) = range(values);
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{title}  [{:.1} .. {:.1} mm]", lo * 1e3, hi * 1e3), ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(44)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow!("{e}"))?;
    chart.configure_mesh().disable_mesh().x_desc("x (m)").y_desc("y (m)").label_style(("sans-serif", 12)).draw().map_err(|e| anyhow!("{e}"))?;
    let nx = grid.nx as usize;
    chart
        .draw_series(values.iter().enumerate().map(|(i, &v)| {
            let (ix, iy) = ((i % nx) as f64, (i / nx) as f64);
            let cx = grid.origin_x + ix * grid.cell;
            let cy = grid.origin_y + iy * grid.cell;
            let c = ViridisRGB::get_color_normalized(v, lo, hi);
            Rectangle::new([(cx - grid.cell / 2.0, cy - grid.cell / 2.0), (cx + grid.cell / 2.0, cy + grid.cell / 2.0)], c.filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
    if let Some(gap) = ov.gap {
        if let Some(c) = &gap.corridor {
            let pts: Vec<(f64, f64)> = c.centerline.iter().map(|p| (p.x, p.y)).collect();
            chart.draw_series(LineSeries::new(pts, WHITE.stroke_width(1))).map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(c.cells.iter().map(|&i| {
                    let (ix, iy) = ((i as usize % nx) as f64, (i as usize / nx) as f64);
                    Circle::new((grid.origin_x + ix * grid.cell, grid.origin_y + iy * grid.cell), 1, WHITE.mix(0.35).filled())
                }))
                .map_err(|e| anyhow!("{e}"))?;
        }
        if let Some(t) = &gap.target {
            chart.draw_series([Cross::new((t.x, t.y), 7, RED.stroke_width(3))]).map_err(|e| anyhow!("{e}"))?;
        }
    }
    if let Some(nav) = ov.nav
        && let Some(p) = &nav.path
    {
        let pts: Vec<(f64, f64)> = p.poses.iter().map(|q| (q.x, q.y)).collect();
        let color = if nav.reachable { GREEN } else { MAGENTA };
        chart.draw_series(LineSeries::new(pts, color.stroke_width(2))).map_err(|e| anyhow!("{e}"))?;
    }
    if let Some(s) = ov.start {
        chart.draw_series([TriangleMarker::new((s.x, s.y), 7, WHITE.filled())]).map_err(|e| anyhow!("{e}"))?;
    }
    if draw_poses {
        for p in ov.poses.iter().rev() {
            let Some(pos) = p.rest_pose.as_ref().and_then(|q| q.position.as_ref()) else { continue };
            let color = if p.rank == 1 { RED } else { WHITE };
            chart.draw_series([Circle::new((pos.x, pos.y), 4, color.stroke_width(2))]).map_err(|e| anyhow!("{e}"))?;
            if p.rank <= 5 {
                chart
                    .draw_series([Text::new(p.rank.to_string(), (pos.x + grid.cell * 0.8, pos.y), ("sans-serif", 12).into_font().color(&color))])
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
    }
    Ok(())
}

/// Draws the height map (with the corridor, t*, the start and the path) and,
/// when a gap is given, the MARS gap (with the ranked poses) side by side.
pub fn site_picture(path: &Path, height_map: &pb::HeightMap, ov: &Overlays) -> Result<()> {
    register_font();
    let panels = if ov.gap.is_some() { 2 } else { 1 };
    let root = BitMapBackend::new(path, (560 * panels, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((1, panels as usize));
    draw_panel(&areas[0], "height map h", height_map, &height_map.heights, ov, ov.gap.is_none())?;
    if let Some(gap) = ov.gap {
        let g = gap.gap.as_ref().ok_or_else(|| anyhow!("the MARS gap has no gap grid"))?;
        draw_panel(&areas[1], "MARS gap u - h", g, &g.heights, ov, true)?;
    }
    root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// Histograms of named series in a row, like the paper's Fig. 5.
pub fn histograms(path: &Path, series: &[(&str, Vec<f64>)], bins: usize) -> Result<()> {
    register_font();
    let n = series.len().max(1);
    let root = BitMapBackend::new(path, (360 * n as u32, 320)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    for (area, (name, values)) in root.split_evenly((1, n)).iter().zip(series) {
        let (lo, hi) = range(values);
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![0u32; bins];
        for &v in values {
            counts[(((v - lo) / width) as usize).min(bins - 1)] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(area)
            .caption(*name, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(28)
            .y_label_area_size(36)
            .build_cartesian_2d(lo..hi, 0u32..top + 1)
            .map_err(|e| anyhow!("{e}"))?;
        chart.configure_mesh().disable_x_mesh().y_desc("stones").label_style(("sans-serif", 12)).draw().map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let a = lo + i as f64 * width;
                Rectangle::new([(a, 0), (a + width, c)], BLUE.mix(0.6).filled())
            }))
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// A load test's picture: latency over time (one dot per answer at the
/// time it was due, log scale; refused or failed answers in red) above
/// the answers per second.
pub fn load_picture(path: &Path, points: &[(f64, f64, bool)], per_second: &[u32]) -> Result<()> {
    register_font();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (top, bottom) = root.split_vertically(380);
    let t_max = (per_second.len() as f64).max(1.0);
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).clamp(0.01, 1e6);
    let hi = points.iter().map(|p| p.1).fold(0.0f64, f64::max).max(lo * 10.0);
    let mut chart = ChartBuilder::on(&top)
        .caption("latency (ms) over time (s)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(28)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_max, (lo..hi).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    chart.configure_mesh().label_style(("sans-serif", 12)).draw().map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(points.iter().map(|&(t, ms, ok)| Circle::new((t, ms.max(lo)), 2, if ok { BLUE.mix(0.5).filled() } else { RED.mix(0.7).filled() })))
        .map_err(|e| anyhow!("{e}"))?;
    let top_count = per_second.iter().copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&bottom)
        .caption("answers per second", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(28)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_max, 0u32..top_count + 1)
        .map_err(|e| anyhow!("{e}"))?;
    chart.configure_mesh().label_style(("sans-serif", 12)).draw().map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(per_second.iter().enumerate().map(|(i, &c)| Rectangle::new([(i as f64, 0), (i as f64 + 1.0, c)], GREEN.mix(0.6).filled())))
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// A reliability diagram: for each bin of predicted probability (`(lo,
/// hi, mean predicted, observed share, count)`), a bar of the observed
/// share over the bin, a dot at the mean predicted probability, and the
/// diagonal a calibrated predictor lies on; `caption` above.
pub fn reliability_picture(path: &Path, bins: &[(f64, f64, f64, f64, usize)], caption: &str) -> Result<()> {
    register_font();
    let root = BitMapBackend::new(path, (640, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("predicted success probability")
        .y_desc("observed success share")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.5))).map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(bins.iter().map(|&(lo, hi, _, observed, _)| Rectangle::new([(lo + 0.005, 0.0), (hi - 0.005, observed)], BLUE.mix(0.35).filled())))
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(bins.iter().map(|&(_, _, predicted, observed, _)| Circle::new((predicted, observed), 5, RED.filled())))
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(bins.iter().map(|&(lo, _, _, observed, n)| {
            Text::new(format!("n={n}"), (lo + 0.01, (observed + 0.03).min(0.97)), ("sans-serif", 12).into_font())
        }))
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pictures_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let hm = pb::HeightMap { nx: 8, ny: 6, cell: 0.01, origin_x: 0.0, origin_y: 0.0, heights: (0..48).map(|i| i as f64 * 1e-3).collect() };
        let p = dir.path().join("site.png");
        site_picture(&p, &hm, &Overlays { start: Some(&pb::Pose2D { x: 0.01, y: 0.01, yaw: 0.0 }), ..Default::default() }).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        let h = dir.path().join("hist.png");
        histograms(&h, &[("elongation", vec![0.5, 0.6, 0.7, 0.7]), ("sphericity", vec![0.8, 0.9])], 10).unwrap();
        assert!(std::fs::metadata(&h).unwrap().len() > 1000);
        let r = dir.path().join("reliability.png");
        reliability_picture(&r, &[(0.2, 0.3, 0.25, 0.3, 13), (0.9, 1.0, 1.0, 0.8, 10)], "calibration").unwrap();
        assert!(std::fs::metadata(&r).unwrap().len() > 1000);
    }
}
