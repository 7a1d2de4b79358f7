//! Valid Pose Search throughput and plan latency on the benchmark scenario
//! "ramp-0.4m-64" (`cairn_server::search::scenario::benchmark`).
//!
//! `cargo bench -p cairn-server --bench search -- --warm-up-time 1 --measurement-time 5`
//!
//! - `vps_throughput/threads/{1,2}`: the search alone over a fixed slice of
//!   the scenario's candidates (criterion reports candidates per second).
//! - then, outside criterion, `PLAN_RUNS` (default 5) whole plans
//!   (about 1320 candidates and level 5) on 2 threads, printing the p50 and
//!   p90 latency and the counts.

use std::time::{Duration, Instant};

use cairn_server::search::scenario::{self, stand_anywhere};
use cairn_server::search::vps::{SearchContext, run_search, sample_points};
use cairn_server::search::{CancelToken, plan, planner_pool};
use criterion::{BenchmarkId, Criterion, Throughput};

/// Sample points in the throughput slice (x 3 inits = candidates).
const SLICE_POINTS: usize = 80;

fn throughput(c: &mut Criterion) {
    let s = scenario::benchmark();
    let ctx = SearchContext::new(&s.h, &s.u, &s.corridor, &s.stone, &s.params).expect("context");
    let all = sample_points(&s.h, &s.u, &s.corridor, s.params.search.point_stride, s.params.mars.gap_tolerance);
    // Every k-th point, so the slice covers the whole scenario.
    let step = (all.len() / SLICE_POINTS).max(1);
    let points: Vec<_> = all.iter().step_by(step).take(SLICE_POINTS).copied().collect();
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

fn latency() {
    let runs: usize = std::env::var("PLAN_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let s = scenario::benchmark();
    let input = s.input(&stand_anywhere, 10);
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
    if std::env::var("SKIP_LATENCY").is_err() {
        latency();
    }
}
