//! The accuracy study of paper IV-A on the benchmark scenario
//! ("ramp-0.4m-64"): the same initial poses settled with fast settings and
//! with the reference (dt 0.004 s, 2000 iterations, a 1500-face stone),
//! giving the mean and variance of the position and orientation error of
//! each setting against the reference, and the run times.
//!
//! `cargo run --release -p cairn-core --example accuracy_study -- [points] [threads]`
//! (defaults: 40 sample points, spread over the scenario's ~440, x 3 inits;
//! 2 threads).

use std::time::Instant;

use cairn_core::physics::sim::{PREDICTION_SPEED_FACTOR, SimSettings};
use cairn_core::search::scenario::{self, BENCHMARK_SEED};
use cairn_core::search::vps::{Outcome, SearchContext, initial_pose, pose_init_rotation, sample_points};
use cairn_core::planner::planner_pool;
use cairn_core::search::CancelToken;
use nalgebra::Isometry3;
use rayon::prelude::*;

struct Setting {
    name: &'static str,
    dt: f64,
    iters: u32,
    vertices: usize,
    prediction: Option<f64>,
    /// Calm time before "settled", s (2 steps of 0.09 s by default).
    calm: f64,
    /// Solver iterations (substeps) x PGS iterations per substep.
    solver: (u32, usize),
    /// `SimSettings::prediction_speed_factor` (0: a fixed prediction).
    adapt: f64,
    /// `search.rolling_resistance`, m (`None`: the default, or `ROLLING`).
    rolling: Option<f64>,
    /// `SimSettings::stabilization_iterations`.
    stabilization: usize,
}

impl Setting {
    const fn fast(name: &'static str) -> Self {
        Self { name, dt: 0.09, iters: 300, vertices: 80, prediction: None, calm: 0.18, solver: (16, 1), adapt: PREDICTION_SPEED_FACTOR, rolling: None, stabilization: 1 }
    }
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n_points = args.first().copied().unwrap_or(40);
    let threads = args.get(1).copied().unwrap_or(2);
    let pool = planner_pool(threads).expect("pool");
    let s = scenario::benchmark();
    let all = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
    let step = (all.len() / n_points.max(1)).max(1);
    let points: Vec<_> = all.iter().step_by(step).take(n_points).copied().collect();
    let inits = s.params.search.pose_inits;
    // 1500 faces: a convex hull of V points has 2V - 4 faces.
    let f = Setting::fast;
    let settings = [
        Setting { dt: 0.004, iters: 2000, vertices: 752, calm: 0.27, ..f("reference (0.004 s, 2000, 1500 faces)") },
        f("fast default (0.09 s, 300, 80 vertices, 4 mm prediction, 16 x 1 solver, 2 calm steps)"),
        Setting { calm: 0.27, ..f("fast, 3 calm steps (the default before issue 14)") },
        Setting { dt: 0.03, calm: 0.27, ..f("dt 0.03 s, 300 steps, 0.27 s calm") },
        Setting { prediction: Some(0.002), ..f("fast, 2 mm prediction") },
        Setting { prediction: Some(0.01), ..f("fast, 1 cm prediction") },
        Setting { solver: (8, 2), ..f("fast, 8 x 2 solver") },
        Setting { solver: (4, 4), ..f("fast, 4 x 4 solver") },
        Setting { solver: (8, 1), ..f("fast, 8 x 1 solver") },
        Setting { adapt: 0.5, ..f("fast, prediction 0.5 x the step's travel, 4 mm at least") },
        Setting { rolling: Some(0.0), ..f("fast, no rolling resistance (the default before issue 17)") },
        Setting { rolling: Some(0.0), dt: 0.03, calm: 0.27, ..f("dt 0.03 s, no rolling resistance") },
        Setting { stabilization: 0, ..f("fast, no stabilization solve") },
        Setting { stabilization: 0, solver: (8, 1), ..f("fast, 8 x 1 solver, no stabilization solve") },
        Setting { stabilization: 0, solver: (12, 1), ..f("fast, 12 x 1 solver, no stabilization solve") },
        Setting { stabilization: 0, dt: 0.03, calm: 0.27, ..f("dt 0.03 s, no stabilization solve") },
    ];
    // `ROWS=1,5` keeps the reference and those rows.
    let rows: Option<Vec<usize>> = std::env::var("ROWS").ok().map(|v| v.split(',').filter_map(|r| r.trim().parse().ok()).collect());
    let settings: Vec<Setting> =
        settings.into_iter().enumerate().filter(|(i, _)| *i == 0 || rows.as_ref().is_none_or(|r| r.contains(i))).map(|(_, s)| s).collect();
    // `ROLLING=0.002` sets the rolling resistance (m) and `DAMPING=0.5` the
    // angular damping (1/s) of every row but those that set their own, the
    // reference's too.
    let rolling: Option<f64> = std::env::var("ROLLING").ok().and_then(|v| v.parse().ok());
    let damping: Option<f64> = std::env::var("DAMPING").ok().and_then(|v| v.parse().ok());
    // Per setting: the settled poses, the valid flags, the wall time (s)
    // and the steps.
    type Run = (Vec<Option<Isometry3<f64>>>, Vec<bool>, f64, u64);
    let mut runs: Vec<Run> = Vec::new();
    for st in &settings {
        let mut params = s.params.clone();
        params.search.sim_time_step = st.dt;
        params.search.sim_iters = st.iters;
        // The setting's calm time before "settled", in its own steps.
        params.search.settle_steps = ((st.calm / st.dt).round() as u32).max(1);
        params.search.solver_iterations = st.solver.0;
        if let Some(d) = damping {
            params.search.angular_damping = d;
        }
        if let Some(r) = st.rolling.or(rolling) {
            params.search.rolling_resistance = r;
        }
        let stone = scenario::stone(BENCHMARK_SEED, st.vertices);
        let mut ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &stone, &params).expect("context");
        let mut sim = SimSettings::from(&params.search);
        if let Some(p) = st.prediction {
            sim.prediction_distance = p;
        }
        sim.pgs_iterations = st.solver.1;
        sim.stabilization_iterations = st.stabilization;
        sim.prediction_speed_factor = st.adapt;
        ctx.settings = sim;
        // The same starting pose for every setting: offset by the larger
        // radius of the two meshes.
        let radius = 0.025;
        let cancel = CancelToken::new();
        let t = Instant::now();
        let out: Vec<(Option<Isometry3<f64>>, bool, u32)> = pool.install(|| {
            (0..points.len() * inits as usize)
                .into_par_iter()
                .with_max_len(1)
                .map(|k| {
                    let (pi, init) = (k / inits as usize, (k % inits as usize) as u32);
                    let p = &points[pi];
                    let rot = pose_init_rotation(BENCHMARK_SEED, pi as u32, init, &p.normal, cairn_core::model::Wrist::default());
                    let start = initial_pose(p, rot, radius, params.search.init_offset);
                    let r = ctx.settle(&ctx.stones[0], &start, &-p.normal, 4.0 * radius, 0.0, (p.t.x, p.t.y), &cancel);
                    let settled = match r.outcome {
                        Outcome::Valid { pose, .. } => Some(pose),
                        Outcome::AboveMars | Outcome::OutsideCorridor => r.pose,
                        _ => None,
                    };
                    (settled, matches!(r.outcome, Outcome::Valid { .. }), r.steps)
                })
                .collect()
        });
        let secs = t.elapsed().as_secs_f64();
        let steps = out.iter().map(|o| o.2 as u64).sum();
        runs.push((out.iter().map(|o| o.0).collect(), out.iter().map(|o| o.1).collect(), secs, steps));
    }
    let n = points.len() * inits as usize;
    println!("accuracy study: {} initial poses ({} points x {inits} inits), {threads} threads", n, points.len());
    println!(
        "| setting | settled | both settled | position error mean (mm) | var (mm^2) | orientation error mean (rad) | var (rad^2) | valid flag as the reference's | wall time (s) | steps |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let (reference, reference_valid) = (&runs[0].0, &runs[0].1);
    for (st, (poses, valid, secs, steps)) in settings.iter().zip(&runs) {
        let pairs: Vec<(f64, f64)> = poses
            .iter()
            .zip(reference)
            .filter_map(|(a, r)| {
                let (a, r) = (a.as_ref()?, r.as_ref()?);
                Some(((a.translation.vector - r.translation.vector).norm() * 1e3, a.rotation.angle_to(&r.rotation)))
            })
            .collect();
        let stats = |v: Vec<f64>| {
            let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
            let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64;
            (m, var)
        };
        let (pm, pv) = stats(pairs.iter().map(|p| p.0).collect());
        let (om, ov) = stats(pairs.iter().map(|p| p.1).collect());
        let settled = poses.iter().filter(|p| p.is_some()).count();
        let agree = valid.iter().zip(reference_valid).filter(|(a, b)| a == b).count();
        println!(
            "| {} | {settled}/{n} | {} | {pm:.2} | {pv:.2} | {om:.3} | {ov:.3} | {agree}/{n} | {secs:.2} | {steps} |",
            st.name,
            pairs.len()
        );
    }
}
