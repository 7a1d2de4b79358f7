//! The true world's costs: the collision shape of a stone (its convex
//! decomposition) and a release onto a pile.
//!
//! `cargo bench -p cairn-sim --bench world -- --warm-up-time 1 --measurement-time 5`

use std::hint::black_box;

use cairn_core::model::DEFAULT_DENSITY;
use cairn_core::stone::real;
use cairn_sim::world::{World, shape};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3};

fn bench(c: &mut Criterion) {
    let files = real::list(&real::shipped_dir()).expect("the shipped stones");
    let meshes: Vec<_> = files.iter().map(|f| real::load_rested(f, real::DATASET_UNIT_M).expect("a shipped stone")).collect();

    // The decomposition of three shipped stones (the first, the middle and
    // the last by file name), uncached.
    let mut g = c.benchmark_group("shape");
    g.sample_size(10);
    for i in [0, meshes.len() / 2, meshes.len() - 1] {
        let name = files[i].file_stem().unwrap().to_string_lossy().to_string();
        g.bench_function(format!("decompose {name}"), |b| b.iter(|| black_box(shape::compute(&meshes[i]))));
    }
    g.finish();

    // A release of one stone onto a pile of 20 on flat ground: the
    // settling of the released stone and of every stone it disturbs.
    let mut g = c.benchmark_group("release");
    g.sample_size(10);
    let ground = cairn_core::geom::HeightMap::flat(80, 80, 0.006, 0.0);
    let mut world = World::new(ground.clone());
    let pile: Vec<_> = meshes.iter().cycle().take(20).collect();
    for (k, m) in pile.iter().enumerate() {
        let (ix, iy) = (k % 5, k / 5);
        let at = Isometry3::from_parts(Translation3::new(0.12 + 0.05 * ix as f64, 0.12 + 0.05 * iy as f64, 0.05), Default::default());
        let at = world.lower_to_contact(&World::shape(m).unwrap(), &at);
        world.release(&format!("pile-{k}"), m, DEFAULT_DENSITY, &at);
    }
    let rested: Vec<_> = (0..pile.len()).filter_map(|k| world.pose(&format!("pile-{k}")).map(|p| (k, p))).collect();
    let top = Isometry3::from_parts(Translation3::new(0.22, 0.19, 0.2), Default::default());
    let m = &meshes[meshes.len() / 2];
    let shape = World::shape(m).unwrap();
    g.bench_function("onto a pile of 20", |b| {
        b.iter_batched(
            || {
                let mut w = World::new(ground.clone());
                for (k, p) in &rested {
                    w.insert_at_rest(&format!("pile-{k}"), pile[*k], DEFAULT_DENSITY, p);
                }
                w
            },
            |mut w| {
                let at = w.lower_to_contact(&shape, &top);
                black_box(w.release("new", m, DEFAULT_DENSITY, &at))
            },
            criterion::BatchSize::PerIteration,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
