//! Valid Pose Search throughput and plan latency on the benchmark scenario
//! "ramp-0.4m-64" (`cairn_core::search::scenario::benchmark`).
//!
//! `cargo bench -p cairn-core --bench search -- --warm-up-time 1 --measurement-time 5`
//!
//! - `vps_throughput/threads/{1,2}`: the search alone over a fixed slice of
//!   the scenario's candidates (criterion reports candidates per second).
//! - then, outside criterion, the CPU time (from /proc/self/stat, which a
//!   shared machine distorts less than wall time) per candidate of the
//!   search on one thread over `CPU_POINTS` (default 150) x 3 candidates,
//!   with engine variants from the environment: `PRED` (contact prediction,
//!   m), `ITERS` (solver iterations), `PGS` (PGS iterations within each),
//!   `DT` (s), `SETTLE` (calm steps), `MAXSTEPS`, `CCD` (0/1);
//! - then `PLAN_RUNS` (default 5) whole plans (about 1320 candidates and
//!   level 5) on 2 threads, printing the p50 and p90 latency and the
//!   counts (`SETTLE` applies here too; `MAX_RESULTS`, default 10, is the
//!   plan's: level 5 races to that many, and 10000 samples every pose to
//!   the end). `SKIP_LATENCY` skips them.

use std::time::{Duration, Instant};

use cairn_core::search::scenario::{self, stand_anywhere};
use cairn_core::search::vps::{SearchContext, SamplePoint, collect_valid, run_search, sample_points};
use cairn_core::planner::{plan, planner_pool};
use cairn_core::search::CancelToken;
use criterion::{BenchmarkId, Criterion, Throughput};

/// Sample points in the throughput slice (x 3 inits = candidates).
const SLICE_POINTS: usize = 80;

/// Every k-th sample point of the scenario, `n` of them, so that a slice
/// covers the whole scenario.
fn slice(s: &scenario::Scenario, n: usize) -> Vec<SamplePoint> {
    let all = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
    let step = (all.len() / n.max(1)).max(1);
    all.iter().step_by(step).take(n).copied().collect()
}

fn throughput(c: &mut Criterion) {
    let s = scenario::benchmark();
    let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).expect("context");
    let points = slice(&s, SLICE_POINTS);
    let inits = s.params.search.pose_inits;
    let mut g = c.benchmark_group("vps_throughput");
    g.sample_size(10);
    g.throughput(Throughput::Elements((points.len() * inits as usize) as u64));
    for threads in [1usize, 2] {
        let pool = planner_pool(threads).expect("pool");
        g.bench_with_input(BenchmarkId::new("threads", threads), &threads, |b, _| {
            b.iter(|| pool.install(|| run_search(&ctx, &points, inits, 1, s.seed, &CancelToken::new())).expect("search"))
        });
    }
    g.finish();
}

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

fn cpu_per_candidate() {
    let s = scenario::benchmark();
    let mut ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).expect("context");
    let st = &mut ctx.settings;
    if let Some(p) = env("PRED") {
        st.prediction_distance = p;
    }
    if let Some(i) = env("STAB") {
        st.stabilization_iterations = i;
    }
    if let Some(i) = env("ITERS") {
        st.search.solver_iterations = i;
    }
    if let Some(d) = env("DT") {
        st.search.sim_time_step = d;
    }
    if let Some(m) = env("MAXSTEPS") {
        st.search.sim_iters = m;
    }
    if let Some(k) = env("SETTLE") {
        st.search.settle_steps = k;
    }
    if let Some(k) = env("PGS") {
        st.pgs_iterations = k;
    }
    if let Some(c) = env::<u8>("CCD") {
        st.ccd = c == 1;
    }
    let points = slice(&s, env("CPU_POINTS").unwrap_or(150));
    let pool = planner_pool(1).expect("pool");
    let c0 = cpu_seconds();
    let t = Instant::now();
    let r = pool.install(|| run_search(&ctx, &points, s.params.search.pose_inits, 1, s.seed, &CancelToken::new())).expect("search");
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c0);
    let (_, c) = collect_valid(&r, &points);
    let n = c.candidates as f64;
    println!(
        "cpu_per_candidate (1 thread, {} candidates): {:.2} ms CPU ({:.2} ms wall), {:.3} ms CPU per step, {:.1} steps; \
         valid {} fell through {} left its patch {} off map {} unsettled {}",
        c.candidates,
        cpu * 1e3 / n,
        wall * 1e3 / n,
        cpu * 1e3 / c.physics_steps.max(1) as f64,
        c.physics_steps as f64 / n,
        c.valid,
        c.rejected_fell_through,
        c.rejected_left_patch,
        c.rejected_off_map,
        c.rejected_unsettled
    );
}

fn latency() {
    let runs: usize = std::env::var("PLAN_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let mut s = scenario::benchmark();
    // The whole plan takes the calm-step count from the environment too,
    // so that the old default (3) can be timed beside the new one (2).
    if let Some(k) = env("SETTLE") {
        s.params.search.settle_steps = k;
    }
    let input = s.input(&stand_anywhere, env("MAX_RESULTS").unwrap_or(10));
    let pool = planner_pool(2).expect("pool");
    let mut times = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let out = plan(&input, &pool, &CancelToken::new()).expect("plan");
        times.push(t.elapsed());
        last = Some(out);
    }
    times.sort();
    let pct = |p: f64| times[((p * (times.len() - 1) as f64).round() as usize).min(times.len() - 1)];
    let out = last.expect("at least one run");
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!("plan_latency (2 threads, {runs} runs): p50 {:.0} ms, p90 {:.0} ms", ms(pct(0.5)), ms(pct(0.9)));
    println!("  search {:?}", out.search);
    println!("  filter {:?}", out.filter);
    println!("  timings of the last run {:?}", out.timings);
    let cand = out.search.candidates as f64;
    println!(
        "  last run: {:.0} candidates/s in the search phase, {:.2} steps/candidate",
        cand / (out.timings.search_ms / 1e3),
        out.search.physics_steps as f64 / cand
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    throughput(&mut c);
    c.final_summary();
    cpu_per_candidate();
    if std::env::var("SKIP_LATENCY").is_err() {
        latency();
    }
}
