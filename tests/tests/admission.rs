//! Admission in front of the planner pool, end to end against the real
//! server: fair across clients, a bounded queue, deadlines that cannot be
//! met refused at once with a retry pushback.

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use cairn_tests::{box_stone, free_port, platform_site, sample, scrape, TestServer};
use std::time::{Duration, Instant};
use cairn_client::Conn;
use tonic::Code;

/// A site with cheap plans (a coarse search) and one box stone.
async fn site_with_stone(c: &mut PlannerClient<Conn>) -> (String, String) {
    let mut req = platform_site("admission", 0.04);
    req.parameters = Some(pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.03), pose_inits: Some(1), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(1), ..Default::default() }),
        ..Default::default()
    });
    let site = c.create_site(req).await.unwrap().into_inner();
    let stone = c.register_stone(box_stone(&site.id, "box", 0.015, 0.012, 0.01)).await.unwrap().into_inner();
    (site.id, stone.id)
}

fn plan(site: &str, stone: &str, client: &str, timeout: Option<Duration>) -> tonic::Request<pb::PlanDepositionRequest> {
    let mut r = tonic::Request::new(pb::PlanDepositionRequest {
        site_id: site.into(),
        stone_ids: vec![stone.into()],
        overrides: None,
        seed: 1,
        max_results: 1,
        expected_structure_version: None,
        robot_pose: None,
        include_candidates: false,
    });
    r.metadata_mut().insert("x-cairn-client", client.parse().unwrap());
    if let Some(t) = timeout {
        r.set_timeout(t);
    }
    r
}

fn pushback_ms(s: &tonic::Status) -> u64 {
    let v = s.metadata().get("grpc-retry-pushback-ms").unwrap_or_else(|| panic!("no grpc-retry-pushback-ms trailer on {s:?}"));
    v.to_str().unwrap().parse().unwrap()
}

/// Plans heavy enough (a 1 cm stride, 8 level-5 samples) that the pool job,
/// not the handler's own work around it, is most of a plan: admission
/// orders pool jobs, so only then does its order show in finish times.
fn heavy(site: &str, stone: &str, client: &str, timeout: Option<Duration>) -> tonic::Request<pb::PlanDepositionRequest> {
    let mut r = plan(site, stone, client, timeout);
    r.get_mut().overrides = Some(pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.01), pose_inits: Some(2), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(8), ..Default::default() }),
        ..Default::default()
    });
    r
}

/// Polls the admission queue's depth on the metrics endpoint until it is
/// at least `depth`.
async fn wait_for_queue(port: u16, depth: f64) {
    let t = Instant::now();
    loop {
        let text = tokio::task::spawn_blocking(move || scrape(port)).await.unwrap();
        let now = sample(&text, "cairn_admission_queue_depth", &[]).unwrap_or(0.0);
        if now >= depth {
            return;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "the admission queue never reached {depth} (now {now})");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// One job at a time: robot A sends a burst of 8 plans, then robot B one,
/// once A's plans are queued (read from the queue-depth gauge, not guessed
/// with a sleep). B's plan runs next (round robin across clients), so it
/// finishes before most of A's; without fair admission it would wait
/// behind all seven queued.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_single_plan_is_not_starved_by_another_robots_burst() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let metrics = format!("127.0.0.1:{port}");
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--max-running", "1", "--max-queued", "16", "--metrics-listen", &metrics]);
    let mut c = server.client().await;
    let (site, stone) = site_with_stone(&mut c).await;
    c.plan_deposition(heavy(&site, &stone, "robot-a", None)).await.unwrap();
    let t0 = Instant::now();
    let mut burst = Vec::new();
    for _ in 0..8 {
        let (mut c, r) = (c.clone(), heavy(&site, &stone, "robot-a", None));
        burst.push(tokio::spawn(async move {
            c.plan_deposition(r).await.unwrap();
            t0.elapsed()
        }));
    }
    // B arrives while A's first plan runs and the others wait (at least
    // six, in case the first has already finished).
    wait_for_queue(port, 6.0).await;
    let single = {
        let (mut c, r) = (c.clone(), heavy(&site, &stone, "robot-b", None));
        tokio::spawn(async move {
            c.plan_deposition(r).await.unwrap();
            t0.elapsed()
        })
    };
    let mut done = Vec::new();
    for b in burst {
        done.push(b.await.unwrap());
    }
    let b = single.await.unwrap();
    done.sort();
    let after_b = done.iter().filter(|&&t| t > b).count();
    assert!(after_b >= 5, "robot B's plan finished at {b:?}, after all but {after_b} of robot A's: {done:?}");
}

/// A full queue refuses at once with a pushback trailer; so does a plan
/// whose deadline the queue's wait would overrun.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_queue_and_an_unmeetable_deadline_are_resource_exhausted() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--max-running", "1", "--max-queued", "1"]);
    let mut c = server.client().await;
    let (site, stone) = site_with_stone(&mut c).await;
    // Heavier plans than the other tests' (a 1 cm stride, 8 level-5
    // samples) teach the estimate, so that the pool job, not the handler's
    // own work, is most of a plan: half of one is then far below the
    // estimated finish and far above the time a refusal takes on a loaded
    // machine, and the plans below are still running when the next comes.
    let heavy = |client: &str, timeout| heavy(&site, &stone, client, timeout);
    let mut took = Duration::ZERO;
    for _ in 0..4 {
        let t = Instant::now();
        c.plan_deposition(heavy("a", None)).await.unwrap();
        took = t.elapsed();
    }

    // One running, one queued: the third is refused at once.
    let running: Vec<_> = (0..2)
        .map(|_| {
            let (mut c, r) = (c.clone(), heavy("a", None));
            tokio::spawn(async move { c.plan_deposition(r).await.map(|_| ()) })
        })
        .collect();
    tokio::time::sleep(took / 4).await;
    let t = Instant::now();
    let e = c.plan_deposition(heavy("b", None)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("queued"), "{}", e.message());
    assert!(pushback_ms(&e) >= 50);
    assert!(t.elapsed() < Duration::from_millis(500), "refused after {:?}", t.elapsed());
    for r in running {
        r.await.unwrap().unwrap();
    }

    // One running: a deadline shorter than the estimated finish (the
    // running plan's remainder, then this one's run: about two plans) is
    // refused at once.
    let busy = {
        let (mut c, r) = (c.clone(), heavy("a", None));
        tokio::spawn(async move { c.plan_deposition(r).await.map(|_| ()) })
    };
    tokio::time::sleep(took / 4).await;
    let t = Instant::now();
    let e = c.plan_deposition(heavy("b", Some(took / 2))).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?} after {:?} (a plan takes {took:?})", t.elapsed());
    assert!(e.message().contains("deadline"), "{}", e.message());
    assert!(pushback_ms(&e) >= 50);
    busy.await.unwrap().unwrap();
    // Cheap RPCs never wait behind planning.
    c.get_site(pb::GetSiteRequest { site_id: site }).await.unwrap();
}

/// `--metrics-listen` serves the documented names in the Prometheus text
/// format, and the counters move when RPCs run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_metrics_endpoint_serves_the_documented_names_and_they_move() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--metrics-listen", &format!("127.0.0.1:{port}")]);
    let mut c = server.client().await;
    let (site, stone) = site_with_stone(&mut c).await;
    c.plan_deposition(plan(&site, &stone, "a", None)).await.unwrap();
    let e = c.get_site(pb::GetSiteRequest { site_id: String::new() }).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let text = scrape(port);
    let ok_plans = sample(&text, "grpc_server_handled_total", &["grpc_method=\"PlanDeposition\"", "grpc_code=\"OK\"", "grpc_service=\"cairn.v1.Planner\""]);
    assert_eq!(ok_plans, Some(1.0), "{text}");
    assert_eq!(sample(&text, "grpc_server_handled_total", &["grpc_method=\"GetSite\"", "grpc_code=\"InvalidArgument\""]), Some(1.0), "{text}");
    assert_eq!(sample(&text, "grpc_server_started_total", &["grpc_method=\"CreateSite\"", "grpc_type=\"unary\""]), Some(1.0), "{text}");
    assert_eq!(sample(&text, "grpc_server_handling_seconds_count", &["grpc_method=\"PlanDeposition\""]), Some(1.0), "{text}");
    assert!(sample(&text, "cairn_planner_candidates_total", &[]).unwrap_or(0.0) > 0.0, "{text}");
    assert!(sample(&text, "cairn_planner_physics_steps_total", &[]).unwrap_or(0.0) > 0.0, "{text}");
    // Plan + stone registration went through admission.
    assert_eq!(sample(&text, "cairn_admission_wait_seconds_count", &[]), Some(2.0), "{text}");
    assert_eq!(sample(&text, "cairn_pool_job_seconds_count", &[]), Some(2.0), "{text}");
    assert_eq!(sample(&text, "cairn_admission_queue_depth", &[]), Some(0.0), "{text}");
    assert_eq!(sample(&text, "cairn_plans_running", &[]), Some(0.0), "{text}");
    assert!(sample(&text, "cairn_store_operation_seconds_count", &["operation=\"insert_plan\""]).is_some(), "{text}");
    for help in ["# HELP grpc_server_handled_total", "# TYPE grpc_server_handling_seconds histogram", "# HELP cairn_admission_wait_seconds"] {
        assert!(text.contains(help), "{help} missing:\n{text}");
    }
}

/// `cairn loadtest` runs a few seconds of closed-loop and of open-loop
/// load against the real server, and its JSON has every field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cairn_loadtest_reports_latency_codes_and_fairness() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("load.png");
    for extra in [vec!["--clients", "3", "--duration", "2s", "--mix", "plan=2,mars=1,nav=1,register=1,report=1,health=1,site=1"], vec!["--clients", "2", "--duration", "2s", "--rate", "3"]] {
        let out = std::process::Command::new(cairn_tests::binary("cairn"))
            .args(["--server", &server.url, "--json", "loadtest", "--png", png.to_str().unwrap()])
            .args(&extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let open = extra.contains(&"--rate");
        assert_eq!(r["mode"], if open { "open" } else { "closed" });
        assert!(r["site_id"].as_str().unwrap().starts_with("site-"));
        let rpcs = r["rpcs"].as_array().unwrap();
        assert_eq!(rpcs.len(), if open { 1 } else { 7 }, "{r}");
        // The probe (every 100 ms by default): about 10 health checks and
        // 10 GetSites in 2 s, all OK, apart from the mix.
        let probe = r["probe"].as_array().unwrap();
        assert_eq!(probe.iter().map(|o| o["rpc"].as_str().unwrap()).collect::<Vec<_>>(), ["health", "site"], "{r}");
        for o in probe {
            let n = o["count"].as_u64().unwrap();
            assert!((8..=11).contains(&n), "{o}");
            assert_eq!(o["codes"]["Ok"].as_u64(), Some(n), "{o}");
        }
        let answered: u64 = rpcs.iter().map(|o| o["count"].as_u64().unwrap()).sum();
        assert!(answered >= 2, "{r}");
        for o in rpcs.iter().chain(probe) {
            for k in ["rpc", "count", "throughput", "p50_ms", "p90_ms", "p99_ms", "max_ms", "codes"] {
                assert!(!o[k].is_null(), "{k} missing: {o}");
            }
            let n = o["count"].as_u64().unwrap();
            if n > 0 {
                assert!(o["p50_ms"].as_f64().unwrap() > 0.0 && o["p50_ms"].as_f64() <= o["max_ms"].as_f64(), "{o}");
                assert_eq!(o["codes"]["Ok"].as_u64(), Some(n), "every answer OK on an idle server: {o}");
            }
        }
        // Throughput counts to the last answer, after the 2 s of sending.
        let (sent, answered_in) = (r["duration_s"].as_f64().unwrap(), r["elapsed_s"].as_f64().unwrap());
        assert!(sent == 2.0 && answered_in >= sent, "{r}");
        for o in rpcs {
            let per_s = o["count"].as_f64().unwrap() / answered_in;
            assert!((o["throughput"].as_f64().unwrap() - per_s).abs() < 1e-9, "{o}");
        }
        let f = &r["fairness"];
        assert!(f["jain"].as_f64().unwrap() > 0.0 && f["jain"].as_f64().unwrap() <= 1.0 + 1e-9, "{f}");
        assert!(f["min"].as_u64().unwrap() <= f["max"].as_u64().unwrap());
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    }
}

/// `--max-plan-steps` refuses a plan whose worst case is over it before
/// any search, with RESOURCE_EXHAUSTED naming the flag and the bound; the
/// same plan under a budget of exactly that bound runs; `--max-per-client`
/// refuses a client's job beyond its share, naming the flag.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_step_budget_and_the_per_client_share_refuse_naming_their_flags() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--max-plan-steps", "1000", "--max-per-client", "1", "--max-running", "1"]);
    let mut c = server.client().await;
    let (site, stone) = site_with_stone(&mut c).await;
    let t = Instant::now();
    let e = c.plan_deposition(plan(&site, &stone, "a", None)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("--max-plan-steps") && e.message().contains("1 stone(s)"), "{}", e.message());
    assert!(t.elapsed() < Duration::from_secs(2), "refused before any search, after {:?}", t.elapsed());
    let bound: u64 = e.message().split("up to ").nth(1).and_then(|r| r.split(' ').next()).unwrap().parse().unwrap();
    assert!(bound > 1000);
    drop(c);
    drop(server);

    let dir = tempfile::tempdir().unwrap();
    let limit = bound.to_string();
    let server = TestServer::start_with_args(&dir.path().join("c.db"), &["--max-plan-steps", &limit, "--max-per-client", "1", "--max-running", "1"]);
    let mut c = server.client().await;
    let (site, stone) = site_with_stone(&mut c).await;
    c.plan_deposition(plan(&site, &stone, "a", None)).await.unwrap();
    // Six of a's at once: beyond the one running, a's are over its share
    // and refused; b's plan alongside is not.
    let burst: Vec<_> = (0..6)
        .map(|_| {
            let (mut c, r) = (c.clone(), plan(&site, &stone, "a", None));
            tokio::spawn(async move { c.plan_deposition(r).await.map(|_| ()) })
        })
        .collect();
    c.plan_deposition(plan(&site, &stone, "b", None)).await.unwrap();
    let mut refused = 0;
    for r in burst {
        if let Err(e) = r.await.unwrap() {
            assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
            assert!(e.message().contains("--max-per-client 1"), "{}", e.message());
            refused += 1;
        }
    }
    assert!((1..=5).contains(&refused), "{refused} of a's six refused");
}
