//! Reconstruction quality on real stones: every mesh of a folder is scaled
//! (`stone::real::DATASET_UNIT_M`), laid at rest, scanned by the paper's
//! virtual camera with 1 mm range noise, registered with `from_scan`, and
//! compared with the truth; so is the naive baseline (the convex hull of
//! the observed points extruded straight down).
//!
//! ```text
//! cargo run --release -p cairn-core --example stone_quality -- [DIR] [--max-faces N] [--settle]
//! ```
//! DIR defaults to the shipped `data/stones`. Each stone lies as
//! `real::rest` lays it (its shortest principal axis vertical, on its
//! lowest vertex), or with `--settle` as it would come to rest from there
//! (`real::settle`: on its stable hull face, as the simulated quarry's
//! stones lie). Prints one row per stone, then the medians and 90th
//! percentiles, how many were registered as concave (the planner
//! simulates those as convex parts with `search.compound_parts` >= 2), and
//! what their first sample's decomposition costs.

use cairn_core::stone::{compare, real};
use std::path::PathBuf;

mod common;
use common::quantile;

fn main() {
    let mut dir = real::shipped_dir();
    let mut max_faces = 250usize;
    let mut settle = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--settle" {
            settle = true;
        } else if a == "--max-faces" {
            max_faces = args.next().and_then(|s| s.parse().ok()).expect("--max-faces N");
        } else {
            dir = PathBuf::from(a);
        }
    }
    let files = real::list(&dir).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "stones in {}: {}, max_faces {max_faces}, noise 1 mm, scale {:.4e} m/unit, {}",
        dir.display(),
        files.len(),
        real::DATASET_UNIT_M,
        if settle { "settled on a stable face" } else { "on the lowest vertex" }
    );
    println!(
        "{:<14} {:>5} {:>6} | {:>7} {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7} {:>7} | {:>6} notes",
        "stone", "pts", "L cm", "vol", "ext", "haus", "mean", "b.vol", "b.ext", "b.haus", "b.mean", "ms"
    );
    let mut full: Vec<compare::Comparison> = Vec::new();
    let mut base: Vec<compare::Comparison> = Vec::new();
    let (mut lengths, mut points, mut times) = (Vec::new(), Vec::new(), Vec::new());
    let mut fallbacks = 0;
    let mut concavities = Vec::new();
    let mut decomposed = 0;
    let (mut decompose_ms, mut part_counts) = (Vec::new(), Vec::new());
    let mut failures = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let name = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let truth = match real::load_rested(f, real::DATASET_UNIT_M).and_then(|m| if settle { real::settle(&m) } else { Ok(m) }) {
            Ok(t) => t,
            Err(e) => {
                failures.push(format!("{name}: {e}"));
                continue;
            }
        };
        match compare::evaluate(&truth, 0.001, max_faces, i as u64) {
            Ok(ev) => {
                let (a, b) = (ev.full, ev.baseline);
                println!(
                    "{:<14} {:>5} {:>6.2} | {:>7.3} {:>7.3} {:>7.3} {:>7.3} | {:>7.3} {:>7.3} {:>7.3} {:>7.3} | {:>6.0} {}",
                    name,
                    ev.points,
                    truth.extents().x * 100.0,
                    a.volume_error,
                    a.extents_error,
                    a.hausdorff,
                    a.mean_distance,
                    b.volume_error,
                    b.extents_error,
                    b.hausdorff,
                    b.mean_distance,
                    ev.seconds * 1e3,
                    if ev.hull_fallback { ev.model.notes.join("; ") } else { String::new() }
                );
                fallbacks += ev.hull_fallback as usize;
                concavities.push(ev.model.concavity);
                if ev.model.collision == cairn_core::stone::CollisionKind::ConvexDecomposition {
                    decomposed += 1;
                    // What the planner's first plan of this stone pays for
                    // its sample (uncached), and the parts it simulates.
                    let t = std::time::Instant::now();
                    let parts = cairn_core::physics::compound::decompose(&ev.model.samples[0], 8);
                    decompose_ms.push(t.elapsed().as_secs_f64() * 1e3);
                    part_counts.push(parts.map_or(1, |p| p.len()) as f64);
                }
                lengths.push(truth.extents().x);
                points.push(ev.points as f64);
                times.push(ev.seconds * 1e3);
                full.push(a);
                base.push(b);
            }
            Err(e) => failures.push(format!("{name}: {e}")),
        }
    }
    let n = full.len();
    println!();
    println!("evaluated {n}, hull fallbacks {fallbacks}, failures {}", failures.len());
    for f in &failures {
        println!("  failed: {f}");
    }
    let mean_len = lengths.iter().sum::<f64>() / lengths.len().max(1) as f64;
    println!("mean longest extent {:.3} cm; points per scan median {:.0}, p90 {:.0}, max {:.0}", mean_len * 100.0, quantile(&points, 0.5), quantile(&points, 0.9), quantile(&points, 1.0));
    println!(
        "registered as concave (concavity > {}: convex parts with search.compound_parts >= 2): {decomposed} of {n}; seed concavity median {:.3}, p90 {:.3}",
        cairn_core::stone::reconstruct::CONCAVITY_THRESHOLD,
        quantile(&concavities, 0.5),
        quantile(&concavities, 0.9)
    );
    println!(
        "their first sample's decomposition (search.compound_parts 8): median {:.0} ms, p90 {:.0} ms; parts median {:.0}, max {:.0}",
        quantile(&decompose_ms, 0.5),
        quantile(&decompose_ms, 0.9),
        quantile(&part_counts, 0.5),
        quantile(&part_counts, 1.0)
    );
    println!("from_scan time per stone (1 sample): median {:.0} ms, p90 {:.0} ms", quantile(&times, 0.5), quantile(&times, 0.9));
    println!();
    println!("{:<28} {:>10} {:>10} {:>10} {:>10}", "metric", "full p50", "full p90", "naive p50", "naive p90");
    type Metric = (&'static str, fn(&compare::Comparison) -> f64);
    let metrics: [Metric; 6] = [
        ("volume error", |c| c.volume_error),
        ("volume / true volume", |c| c.volume_ratio),
        ("convex hull volume error", |c| c.hull_error),
        ("extents error", |c| c.extents_error),
        ("Hausdorff / L", |c| c.hausdorff),
        ("mean surface distance / L", |c| c.mean_distance),
    ];
    for (label, get) in metrics {
        let a: Vec<f64> = full.iter().map(get).collect();
        let b: Vec<f64> = base.iter().map(get).collect();
        println!("{:<28} {:>10.3} {:>10.3} {:>10.3} {:>10.3}", label, quantile(&a, 0.5), quantile(&a, 0.9), quantile(&b, 0.5), quantile(&b, 0.9));
    }
    let wins = full.iter().zip(&base).filter(|(a, b)| a.mean_distance < b.mean_distance).count();
    println!("full method beats the baseline on mean surface distance for {wins} of {n} stones");
}
