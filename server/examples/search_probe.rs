//! Probe of the search's CPU cost per candidate on the benchmark scenario
//! under engine variants; CPU time (from /proc/self/stat) rather than wall
//! time, so a shared machine distorts it less.
//!
//! `cargo run --release -p cairn-server --example search_probe -- [points]`
//! Env: PRED (m), ITERS, DT, SETTLE (steps), CCD (0/1).
use cairn_server::search::vps::{SearchContext, collect_valid, run_search, sample_points};
use cairn_server::search::{CancelToken, planner_pool, scenario};

fn env<T: std::str::FromStr>(k: &str) -> Option<T> {
    std::env::var(k).ok().and_then(|v| v.parse().ok())
}

/// Process CPU time (user + system), s.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(80);
    let s = scenario::benchmark();
    let mut ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).expect("context");
    if let Some(p) = env("PRED") {
        ctx.settings.prediction_distance = p;
    }
    if let Some(i) = env("ITERS") {
        ctx.settings.search.solver_iterations = i;
    }
    if let Some(d) = env("DT") {
        ctx.settings.search.sim_time_step = d;
    }
    if let Some(k) = env("SETTLE") {
        ctx.settings.search.settle_steps = k;
    }
    if let Some(c) = env::<u8>("CCD") {
        ctx.settings.ccd = c == 1;
    }
    let all = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
    let step = (all.len() / n).max(1);
    let pts: Vec<_> = all.iter().step_by(step).take(n).copied().collect();
    let pool = planner_pool(1).expect("pool");
    let c0 = cpu_seconds();
    let t = std::time::Instant::now();
    let r = pool.install(|| run_search(&ctx, &pts, 3, 1, s.seed, &CancelToken::new())).expect("search");
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c0);
    let (_, c) = collect_valid(&r, &pts);
    println!(
        "{:.2} ms CPU/candidate ({:.2} wall), {:.3} ms CPU/step, {:.1} steps/cand; valid {} fell {} off {} unsettled {}",
        cpu * 1e3 / c.candidates as f64,
        wall * 1e3 / c.candidates as f64,
        cpu * 1e3 / c.physics_steps as f64,
        c.physics_steps as f64 / c.candidates as f64,
        c.valid,
        c.rejected_fell_through,
        c.rejected_off_map,
        c.rejected_unsettled
    );
}
