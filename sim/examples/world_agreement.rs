//! How well the planner's physics predicts the simulated world's: the
//! accuracy study's initial poses on the benchmark scenario
//! ("ramp-0.4m-64"), each settled by the planner (Valid Pose Search's
//! `settle`, with the settings of a row) and, from the planner's release
//! pose, dropped into the sim crate's [`World`] (10 ms steps, its own
//! damping and rest test), the stand-in for the real world that the
//! experiments judge depositions in. The stone is the benchmark's convex
//! one, so both simulate the same shape and only the physics settings
//! differ; or with `STONE=stone_012` a shipped stone (`data/stones`), its
//! true mesh on both sides: the world collides with its convex parts, and
//! the planner with its parts too when the mesh's concavity makes it a
//! concave stone (`CollisionKind::ConvexDecomposition`) and `parts` (the
//! row key below) is at least 2, else with its hull.
//!
//! Per row, over the candidates the planner found valid: how far the
//! world's rest is from the planner's predicted rest (median, p90), and the
//! share within 1 and 2 cm (the experiments' failed deposition is one
//! further than 2 cm from its predicted rest).
//!
//! `cargo run --release -p cairn-sim --example world_agreement -- [points]`
//! (default 120 sample points x 2 inits). Rows from the environment:
//! `ROWS="dt=0.03,ang=0.5;calm=0.3"`: key=value rows over the planner's
//! settings (dt, ang, lin, calm s, slin m/s, iters, pred m, roll m: the
//! rolling resistance, parts: `search.compound_parts`) and the world's
//! (wroll m: its rolling resistance).
//! `PLAN_TIMES=3` times whole plans of two settings (`PLAN_VS=rolling`:
//! rolling resistance off and on; else level 5's fine pass off and on),
//! `LEVEL5=8` scores level 5 against the world (below).

use cairn_core::physics::sim::SimSettings;
use cairn_core::planner::planner_pool;
use cairn_core::search::CancelToken;
use cairn_core::search::scenario::{self, BENCHMARK_SEED};
use cairn_core::search::vps::{Outcome, SearchContext, initial_pose, pose_init_rotation, sample_points};
use cairn_sim::world::World;
use rayon::prelude::*;

fn main() {
    let n_points: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(120);
    // A row: `key=value` pairs over the planner's defaults (dt, ang, lin,
    // calm in s, slin in m/s, iters, pred in m).
    let rows: Vec<Vec<(String, f64)>> = std::env::var("ROWS")
        .unwrap_or_else(|_| "dt=0.09;ang=0.5,lin=0.05;dt=0.03;dt=0.03,ang=0.5,lin=0.05".to_string())
        .split(';')
        .map(|r| r.split(',').filter_map(|kv| kv.split_once('=')).filter_map(|(k, v)| Some((k.trim().to_string(), v.trim().parse().ok()?))).collect())
        .collect();
    let pool = planner_pool(2).expect("pool");
    let s = scenario::benchmark();
    let all = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
    let step = (all.len() / n_points.max(1)).max(1);
    let points: Vec<_> = all.iter().step_by(step).take(n_points).copied().collect();
    let inits = 2u32;
    let stone = std::env::var("STONE").map_or_else(|_| scenario::stone(BENCHMARK_SEED, 80), |name| shipped_stone(&name));
    let mesh = &stone.samples[0];
    let density = stone.mass / mesh.mass_properties(1.0).mass;
    let concavity = cairn_core::stone::reconstruct::concavity(mesh);
    println!("stone: {} vertices, {:.1} g, concavity {concavity:.3}, simulated by the planner as {:?}", mesh.vertices.len(), stone.mass * 1e3, stone.collision);
    println!("world agreement: {} initial poses ({} points x {inits} inits), world at 10 ms steps", points.len() * inits as usize, points.len());
    println!("| planner setting | valid | world rest off the map | median (mm) | p90 (mm) | within 1 cm | within 2 cm | planner CPU per candidate (ms) | wall (s) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for row in &rows {
        let get = |k: &str| row.iter().find(|(n, _)| n == k).map(|(_, v)| *v);
        let mut params = s.params.clone();
        let sp = &mut params.search;
        sp.sim_time_step = get("dt").unwrap_or(sp.sim_time_step);
        sp.settle_steps = ((get("calm").unwrap_or(0.18) / sp.sim_time_step).round() as u32).max(1);
        sp.angular_damping = get("ang").unwrap_or(sp.angular_damping);
        sp.linear_damping = get("lin").unwrap_or(sp.linear_damping);
        sp.settle_linear_speed = get("slin").unwrap_or(sp.settle_linear_speed);
        sp.solver_iterations = get("iters").map_or(sp.solver_iterations, |v| v as u32);
        sp.rolling_resistance = get("roll").unwrap_or(sp.rolling_resistance);
        sp.compound_parts = get("parts").map_or(sp.compound_parts, |v| v as u32);
        let mut ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &stone, &params).expect("context");
        ctx.settings = SimSettings::from(&params.search);
        if let Some(p) = get("pred") {
            ctx.settings.prediction_distance = p;
        }
        let world_rolling = get("wroll").unwrap_or(cairn_sim::world::ROLLING_RESISTANCE);
        let name = row.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ");
        let t = std::time::Instant::now();
        let cancel = CancelToken::new();
        let out: Vec<(Option<Option<f64>>, f64)> = pool.install(|| {
            (0..points.len() * inits as usize)
                .into_par_iter()
                .with_max_len(1)
                .map(|k| {
                    let (pi, init) = (k / inits as usize, (k % inits as usize) as u32);
                    let p = &points[pi];
                    let rot = pose_init_rotation(BENCHMARK_SEED, pi as u32, init, &p.normal, cairn_core::model::Wrist::default());
                    let start = initial_pose(p, rot, ctx.stones[0].radius, params.search.init_offset);
                    let t = std::time::Instant::now();
                    let r = ctx.settle(&ctx.stones[0], &start, &-p.normal, 4.0 * ctx.stones[0].radius, 0.0, (p.t.x, p.t.y), &cancel);
                    let cpu = t.elapsed().as_secs_f64();
                    let Outcome::Valid { release, pose, .. } = r.outcome else { return (None, cpu) };
                    let mut world = World::new(s.h.clone());
                    world.rolling_resistance = world_rolling;
                    let rest = world.release("stone", mesh, density, &release).rest;
                    (Some(rest.map(|q| (q.translation.vector - pose.translation.vector).norm())), cpu)
                })
                .collect()
        });
        let cpu = out.iter().map(|o| o.1).sum::<f64>() / out.len().max(1) as f64;
        let valid: Vec<Option<f64>> = out.into_iter().filter_map(|o| o.0).collect();
        let mut d: Vec<f64> = valid.iter().flatten().copied().collect();
        d.sort_by(f64::total_cmp);
        let off = valid.len() - d.len();
        let q = |f: f64| d.get(((d.len() as f64 * f).ceil() as usize).saturating_sub(1)).map_or(f64::NAN, |v| v * 1e3);
        let within = |m: f64| d.iter().filter(|&&v| v <= m).count() as f64 / valid.len().max(1) as f64;
        println!(
            "| {} | {} | {off} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.1} |",
            if name.is_empty() { "default".to_string() } else { name },
            valid.len(),
            q(0.5),
            q(0.9),
            within(0.01),
            within(0.02),
            cpu * 1e3,
            t.elapsed().as_secs_f64()
        );
    }
    if let Some(runs) = std::env::var("PLAN_TIMES").ok().and_then(|v| v.parse::<usize>().ok()) {
        plan_times(runs, &pool);
    }
    if let Ok(n) = std::env::var("LEVEL5").map(|v| v.parse::<u32>().unwrap_or(8)) {
        level5_against_the_world(n, &pool);
    }
}

/// The whole plan of the benchmark scenario (1.25 cm stride, level 5's 8
/// samples) on the pool, `runs` times for each of two settings,
/// alternating: the median wall time of each and their ratio. The settings
/// are level 5's fine pass off (`refine_poses` 0) and on (4), or with
/// `PLAN_VS=rolling` no rolling resistance (`search.rolling_resistance` 0)
/// and the default.
fn plan_times(runs: usize, pool: &rayon::ThreadPool) {
    use cairn_core::search::scenario::stand_anywhere;
    let rolling = std::env::var("PLAN_VS").is_ok_and(|v| v == "rolling");
    let s = scenario::benchmark();
    let default_rolling = s.params.search.rolling_resistance;
    let names = if rolling { ["no rolling resistance", "rolling resistance (default)"] } else { ["fine pass off", "fine pass on (4 poses)"] };
    let mut times = [Vec::new(), Vec::new()];
    let mut fine_ms = Vec::new();
    let mut counts = [String::new(), String::new()];
    for _ in 0..runs {
        for i in 0..2 {
            let mut s = s.clone();
            if rolling {
                s.params.search.rolling_resistance = if i == 0 { 0.0 } else { default_rolling };
            } else {
                s.params.filter.refine_poses = 4 * i as u32;
            }
            let t = std::time::Instant::now();
            let out = cairn_core::planner::plan(&s.input(&stand_anywhere, 10), pool, &CancelToken::new()).expect("plan");
            times[i].push(t.elapsed().as_secs_f64());
            let f = out.filter;
            counts[i] = format!(
                "{} valid, {} ranked by level 5, fine pass {} of {} in {} simulations, {} physics steps",
                out.search.valid, f.after_dynamics, f.after_fine, f.fine_tried, f.fine_simulations, out.search.physics_steps
            );
            if s.params.filter.refine_poses > 0 {
                fine_ms.push(out.timings.fine_ms);
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let (a, b) = (median(&mut times[0]), median(&mut times[1]));
    println!();
    println!("whole plans of the benchmark scenario, {runs} runs each, {} threads: {} {a:.2} s, {} {b:.2} s (ratio {:.2})", pool.current_num_threads(), names[0], names[1], b / a);
    if !fine_ms.is_empty() {
        println!("  the fine pass {:.2} s of it", median(&mut fine_ms) / 1e3);
    }
    println!("  {}: {}\n  {}: {}", names[0], counts[0], names[1], counts[1]);
}

/// Level 5 against the world: every pose a whole plan of the scenario ranks
/// (stride `STRIDE`, default 2 cm), with level 5's fine pass off and on
/// (`refine_poses` 64: every ranked pose) and `dyn_tolerance` 1 and 2 cm, each released `n` times in the world with the same
/// noise model the planner samples (`s.params.noise`, drawn by
/// `noisy_stand_and_release`, lowered to contact from above as the sim
/// robot does), and a release counted a success when the stone rests within
/// 2 cm of the plan's predicted rest. Prints, per pass, the poses, their
/// mean predicted and observed success, the share of failures among the
/// poses at or above the sim sites' `accept_success` and among each
/// plan's rank 1, and the expected calibration error over 0.25-wide bins.
fn level5_against_the_world(n: u32, pool: &rayon::ThreadPool) {
    use cairn_core::filter::noisy_stand_and_release;
    use cairn_core::physics::frame::isometry;
    use cairn_core::search::scenario::stand_anywhere;
    use rand::SeedableRng;
    let mut s = scenario::benchmark();
    s.params.search.point_stride = std::env::var("STRIDE").ok().and_then(|v| v.parse().ok()).unwrap_or(0.02);
    let stone = s.stone.clone();
    let mesh = &stone.samples[0];
    let density = stone.mass / mesh.mass_properties(1.0).mass;
    println!();
    println!("level 5 against the world: {n} noisy releases per ranked pose, success within 2 cm of the predicted rest");
    println!("| level 5 | ranked poses | mean predicted | mean observed | failed releases at p >= accept_success | failed releases of rank 1 | expected calibration error | plan wall (s) |");
    println!("|---|---|---|---|---|---|---|---|");
    for (refine, tolerance) in [(0u32, 0.01), (64, 0.01), (0, 0.02), (64, 0.02)] {
        s.params.filter.refine_poses = refine;
        s.params.filter.dyn_tolerance = tolerance;
        let t = std::time::Instant::now();
        let out = cairn_core::planner::plan(&s.input(&stand_anywhere, 10_000), pool, &CancelToken::new()).expect("plan");
        let secs = t.elapsed().as_secs_f64();
        let noise = s.params.noise.clone();
        let observed: Vec<f64> = pool.install(|| {
            out.poses
                .par_iter()
                .with_max_len(1)
                .map(|r| {
                    let v = &r.pose;
                    let release = isometry(v.release_position, v.release_rotation);
                    let stand = v.stand.map(|st| st.pose);
                    let ok = (0..n)
                        .filter(|&k| {
                            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(((v.index as u64) << 16) ^ k as u64);
                            let (_, target) = noisy_stand_and_release(&mut rng, &release, stand.as_ref(), &noise);
                            let mut world = World::new(s.h.clone());
                            let Some(shape) = World::shape(mesh) else { return false };
                            let contact = world.lower_to_contact(&shape, &target);
                            let opened = if contact.translation.vector.z > target.translation.vector.z { contact } else { target };
                            world.release("stone", mesh, density, &opened).rest.is_some_and(|q| (q.translation.vector - v.position).norm() <= 0.02)
                        })
                        .count();
                    ok as f64 / n as f64
                })
                .collect()
        });
        let m = out.poses.len().max(1) as f64;
        let predicted: Vec<f64> = out.poses.iter().map(|r| r.success_probability).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let high: Vec<f64> = predicted.iter().zip(&observed).filter(|(p, _)| **p >= cairn_sim::experiment::ACCEPT_SUCCESS).map(|(_, o)| 1.0 - o).collect();
        let mut ece = 0.0;
        for b in 0..4 {
            let (lo, hi) = (b as f64 * 0.25, (b + 1) as f64 * 0.25);
            let bin: Vec<(f64, f64)> =
                predicted.iter().zip(&observed).filter(|(p, _)| **p > lo && (**p <= hi)).map(|(p, o)| (*p, *o)).collect();
            if !bin.is_empty() {
                let k = bin.len() as f64;
                ece += k / m * (bin.iter().map(|b| b.0).sum::<f64>() / k - bin.iter().map(|b| b.1).sum::<f64>() / k).abs();
            }
        }
        println!(
            "| {}, `dyn_tolerance` {tolerance} m | {} | {:.3} | {:.3} | {:.3} ({} poses) | {} | {ece:.3} | {secs:.1} |",
            if refine == 0 { "first pass only (0.09 s)" } else { "with the fine pass (0.01 s)" },
            out.poses.len(),
            mean(&predicted),
            mean(&observed),
            mean(&high),
            high.len(),
            observed.first().map_or("-".to_string(), |o| format!("{:.3}", 1.0 - o)),
        );
    }
}

/// The shipped stone `name` (`data/stones/<name>.obj`) in the body frame
/// (centre of mass at the origin), at the dataset's scale and the default
/// density, with the collision kind its registration would give it.
fn shipped_stone(name: &str) -> cairn_core::search::StoneShapes {
    use cairn_core::model::DEFAULT_DENSITY;
    use cairn_core::stone::{real, reconstruct};
    let path = real::shipped_dir().join(format!("{name}.obj"));
    let mesh = real::load_rested(&path, real::DATASET_UNIT_M).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let collision = reconstruct::collision_kind(reconstruct::concavity(&mesh));
    cairn_core::search::StoneShapes::solid(&mesh, DEFAULT_DENSITY, collision)
}
