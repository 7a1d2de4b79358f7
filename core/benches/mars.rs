//! MARS, target selection and navigation benchmarks.
//!
//! `cargo bench -p cairn-core --bench mars -- --warm-up-time 1 --measurement-time 5`

use std::hint::black_box;

use cairn_core::geom::HeightMap;
use cairn_core::mars::{mars, select_target};
use cairn_core::model::{Pose2D, RobotModel};
use cairn_core::nav::{NavOptions, find_path};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Rough 1 cm terrain: 0-2 cm noise plus sparse 0-10 cm stones.
fn terrain(nx: usize, ny: usize, seed: u64) -> HeightMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut h = HeightMap::flat(nx, ny, 0.01, 0.0);
    for z in &mut h.heights {
        *z = rng.random_range(0.0..0.02) + if rng.random_bool(0.02) { rng.random_range(0.0..0.1) } else { 0.0 };
    }
    h
}

fn bench(c: &mut Criterion) {
    let slope = 20f64.to_radians().tan();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();

    let h = terrain(256, 256, 1);
    let region = vec![true; h.len()];
    c.bench_function("mars 256x256 full grid", |b| b.iter(|| black_box(mars(&h, &region, slope))));

    // A 13-18 cm target platform of 40 x 25 = 1000 cells at the far side,
    // the robot 2 m away; corridor half-width 8 + 2 cm.
    let mut site = terrain(256, 256, 2);
    let mut targets = Vec::new();
    for iy in 110..135 {
        for ix in 210..250 {
            let i = site.index(ix, iy);
            site.heights[i] += 0.13 + 0.05 * (ix - 210) as f64 / 40.0;
            targets.push(i);
        }
    }
    let robot = RobotModel::default();
    let half = robot.half_width() + 0.02;
    let sel = select_target(&site, (0.1, 1.2), &targets, half, slope, Some(&pool)).unwrap();
    eprintln!(
        "select_target: t* cell {}, gap {:.6} m^3, corridor {} cells, {} evaluated, {} pruned",
        sel.target_cell,
        sel.gap_volume,
        sel.corridor.cells.len(),
        sel.evaluated,
        sel.pruned
    );
    c.bench_function("select_target 1000 cells, 256x256, 2 threads", |b| {
        b.iter(|| black_box(select_target(&site, (0.1, 1.2), &targets, half, slope, Some(&pool))))
    });

    // Navigation on 128 x 128 cells, 16 headings: a reachable path over
    // flat ground, and a 13 cm wall that makes the search explore every
    // pose it can reach.
    let flat = HeightMap::flat(128, 128, 0.01, 0.0);
    let goal: Vec<usize> = (0..flat.len()).filter(|&i| flat.coords(i).0 >= 105).collect();
    let start = Pose2D { x: 0.2, y: 0.3, yaw: 0.0 };
    let opts = NavOptions::default();
    c.bench_function("find_path 128x128x16 reachable", |b| b.iter(|| black_box(find_path(&flat, &robot, start, &goal, &opts))));
    let wall = HeightMap::from_fn(128, 128, 0.01, |x, _| if x > 0.8 { 0.13 } else { 0.0 });
    c.bench_function("find_path 128x128x16 blocked by a 13 cm step", |b| b.iter(|| black_box(find_path(&wall, &robot, start, &goal, &opts))));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
