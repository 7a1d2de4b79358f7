//! Stone registration timings: a virtual scan of a shipped stone, its
//! registration from the scan (one mesh sample, 250 faces, as the paper's
//! fast setting), and a registration from the full mesh.

use cairn_core::stone::{self, real, scanner};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let path = real::shipped_dir().join("stone_003.obj");
    let truth = real::load_rested(&path, real::DATASET_UNIT_M).expect("shipped stone");
    let (lo, hi) = truth.aabb();
    let camera = scanner::Camera::paper(nalgebra::center(&lo, &hi), 0.5);
    let scan = scanner::scan(&truth, &camera, 0.001, 7);
    let mut g = c.benchmark_group("stone");
    g.sample_size(10);
    g.bench_function("scan_stone_003", |b| b.iter(|| scanner::scan(black_box(&truth), &camera, 0.001, 7)));
    g.bench_function(format!("from_scan_stone_003_{}pts_1sample", scan.points.len()), |b| {
        b.iter(|| stone::from_scan(black_box(&scan), 2300.0, 1, 250, 1).expect("registers"))
    });
    g.bench_function("from_scan_stone_003_4samples", |b| {
        b.iter(|| stone::from_scan(black_box(&scan), 2300.0, 4, 250, 1).expect("registers"))
    });
    g.bench_function("from_mesh_stone_003_1000faces", |b| b.iter(|| stone::from_mesh(black_box(&truth), 2300.0, 250).expect("registers")));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
