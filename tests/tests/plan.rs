//! PlanDeposition and GetPlan end to end: ranked poses under u, stored
//! plans, determinism across thread counts, deadlines that stop the search.

use cairn_proto::v1 as pb;
use cairn_tests::{box_stone, platform_site, TestServer};
use prost::Message;


fn fast(threads: u32) -> pb::Parameters {
    pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.015), pose_inits: Some(2), threads: Some(threads), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(3), ..Default::default() }),
        ..Default::default()
    }
}

async fn setup(c: &mut cairn_proto::v1::planner_client::PlannerClient<cairn_client::Conn>) -> (String, String) {
    let s = c.create_site(platform_site("plan", 0.04)).await.unwrap().into_inner();
    let stone = c.register_stone(box_stone(&s.id, "box", 0.015, 0.012, 0.01)).await.unwrap().into_inner();
    (s.id, stone.id)
}

fn request(site: &str, stone: &str, threads: u32) -> pb::PlanDepositionRequest {
    pb::PlanDepositionRequest {
        site_id: site.into(),
        stone_ids: vec![stone.into()],
        overrides: Some(fast(threads)),
        seed: 7,
        max_results: 5,
        expected_structure_version: Some(1),
        robot_pose: None,
        include_candidates: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plans_are_ranked_under_mars_stored_and_deterministic() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let (site_id, stone_id) = setup(&mut c).await;
    let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site_id.clone(), structure_version: None, overrides: None }).await.unwrap().into_inner();
    let plan = c.plan_deposition(request(&site_id, &stone_id, 1)).await.unwrap().into_inner();
    assert_eq!(plan.stone_id, stone_id);
    assert!(!plan.poses.is_empty(), "{:?}", plan.attempts);
    for (i, p) in plan.poses.iter().enumerate() {
        assert_eq!(p.rank, i as u32 + 1);
        // Level 5's estimate from its samples, (valid + 1) / (samples + 2).
        assert!(p.samples > 0 && p.valid_samples > 0 && p.valid_samples <= p.samples, "pose {i}: {} of {}", p.valid_samples, p.samples);
        assert!((p.success_probability - (p.valid_samples + 1) as f64 / (p.samples + 2) as f64).abs() < 1e-12);
        assert!(p.mars_clearance >= -1e-3, "pose {i} rises above u by {}", -p.mars_clearance);
        // The centre of mass sits on the terrain side of the gap: inside
        // the corridor, in a cell the gap covers.
        let pos = p.rest_pose.as_ref().unwrap().position.unwrap();
        // What the robot must do: the default wrist releases the stone as
        // held, turned about the vertical; the drive ends at the stand pose.
        let q = p.release_pose.as_ref().unwrap().orientation.unwrap();
        assert!(q.x.hypot(q.y) < 1e-9, "pose {i} released tilted: {q:?}");
        let stand = p.stand_pose.unwrap();
        let drive = p.drive_path.as_ref().unwrap();
        assert_eq!(drive.poses.last(), Some(&stand));
        assert_eq!(drive.poses.first(), plan.robot_pose.as_ref());
        assert!((drive.length - p.drive_length).abs() < 1e-12);
        let (ix, iy) = ((pos.x / 0.01).round() as u32, (pos.y / 0.01).round() as u32);
        assert!(gap.corridor.as_ref().unwrap().cells.contains(&(iy * 80 + ix)), "pose {i} at {pos:?} outside the corridor");
    }
    // Ranked by success probability, then score.
    let keys: Vec<(f64, f64)> = plan.poses.iter().map(|p| (-p.success_probability, p.score)).collect();
    assert!(keys.windows(2).all(|w| w[0] <= w[1]), "ranked by (success desc, score): {keys:?}");
    let sc = plan.search.unwrap();
    assert_eq!(sc.candidates, sc.sample_points * 2);
    assert!(sc.valid > 0 && sc.valid <= sc.settled && sc.settled <= sc.candidates);
    let fc = plan.filter.unwrap();
    assert!(fc.after_dynamics <= fc.after_mars && fc.after_mars <= fc.after_functionality && fc.after_functionality <= fc.after_distance);

    let stored = c.get_plan(pb::GetPlanRequest { plan_id: plan.id.clone() }).await.unwrap().into_inner();
    assert_eq!(stored.encode_to_vec(), plan.encode_to_vec());

    // Two threads: the same poses and counts (ids, timings and the thread
    // count differ by nature).
    let two = c.plan_deposition(request(&site_id, &stone_id, 2)).await.unwrap().into_inner();
    assert_eq!(two.threads, 2);
    let strip = |p: &pb::DepositionPlan| {
        let mut p = p.clone();
        p.id.clear();
        p.created_at_unix_ms = 0;
        p.timings = None;
        p.threads = 0;
        p.parameters = None;
        p.encode_to_vec()
    };
    assert_eq!(strip(&two), strip(&plan), "identical for 1 and 2 threads");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deadline_stops_the_search_and_the_next_request_runs() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let (site_id, stone_id) = setup(&mut c).await;
    // A large search: fine stride, many inits.
    let mut big = request(&site_id, &stone_id, 0);
    big.overrides = Some(pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.004), pose_inits: Some(8), ..Default::default() }),
        ..Default::default()
    });
    let mut req = tonic::Request::new(big);
    req.set_timeout(std::time::Duration::from_millis(200));
    let t0 = std::time::Instant::now();
    let e = c.plan_deposition(req).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::DeadlineExceeded, "{e:?}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(2), "returned after {:?}", t0.elapsed());
    // The pool is free again: a normal request completes.
    let plan = c.plan_deposition(request(&site_id, &stone_id, 0)).await.unwrap().into_inner();
    assert!(!plan.poses.is_empty());
}

#[tokio::test]
async fn bad_plan_requests_are_refused() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let (site_id, stone_id) = setup(&mut c).await;
    let cases: Vec<(pb::PlanDepositionRequest, tonic::Code, &str)> = vec![
        (pb::PlanDepositionRequest { stone_ids: vec![], ..request(&site_id, &stone_id, 0) }, tonic::Code::InvalidArgument, "stone_ids"),
        (pb::PlanDepositionRequest { stone_ids: vec!["stone-nope".into()], ..request(&site_id, &stone_id, 0) }, tonic::Code::NotFound, "stone-nope"),
        (pb::PlanDepositionRequest { max_results: 1000, ..request(&site_id, &stone_id, 0) }, tonic::Code::InvalidArgument, "max_results"),
        (pb::PlanDepositionRequest { expected_structure_version: Some(3), ..request(&site_id, &stone_id, 0) }, tonic::Code::FailedPrecondition, "stale"),
        (
            pb::PlanDepositionRequest {
                overrides: Some(pb::Parameters { search: Some(pb::SearchParameters { point_stride: Some(0.0001), ..Default::default() }), ..Default::default() }),
                ..request(&site_id, &stone_id, 0)
            },
            tonic::Code::ResourceExhausted,
            "point_stride",
        ),
        (
            pb::PlanDepositionRequest {
                overrides: Some(pb::Parameters { filter: Some(pb::FilterParameters { keep_distance: Some(0.0), ..Default::default() }), ..Default::default() }),
                ..request(&site_id, &stone_id, 0)
            },
            tonic::Code::InvalidArgument,
            "overrides.filter.keep_distance",
        ),
    ];
    for (req, code, needle) in cases {
        let e = c.plan_deposition(req).await.unwrap_err();
        assert_eq!(e.code(), code, "{e:?}");
        assert!(e.message().contains(needle), "{e:?}");
    }
    let e = c.get_plan(pb::GetPlanRequest { plan_id: "plan-x".into() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
}

/// Normal draws for the test's made-up record: a fixed LCG and Box-Muller.
fn normals(seed: u64, n: usize) -> Vec<f64> {
    let mut state = seed;
    let mut uniform = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n).map(|_| (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos()).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_noise_is_learned_from_the_record_and_level_5_uses_it() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let (site, stone) = setup(&mut c).await;
    let empty = c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: site.clone() }).await.unwrap().into_inner();
    assert_eq!((empty.reports, empty.observed, empty.horizontal_sigma, empty.learned), (0, 0, None, None));

    // A made-up record: 40 stones set down with 4 mm per axis and 0.06
    // rad of yaw about a 1 mm bias in x, 4 that rolled 8 cm away, and one
    // failed pickup (no observed pose). No rescans: the structure stays
    // at version 1.
    let (sigma, yaw_sigma) = (0.004, 0.06);
    let g = normals(5, 3 * 44);
    let pose = |x: f64, y: f64, yaw: f64| pb::Pose {
        position: Some(pb::Vec3 { x, y, z: 0.01 }),
        orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: (0.5 * yaw).sin(), w: (0.5 * yaw).cos() }),
    };
    for k in 0..45 {
        let placed = c.register_stone(box_stone(&site, &format!("placed-{k}"), 0.01, 0.01, 0.01)).await.unwrap().into_inner();
        let (x, y) = (0.05 + 0.01 * (k % 10) as f64, 0.05 + 0.01 * (k / 10) as f64);
        let (observed, outcome) = match k {
            0..40 => (Some(pose(x + 0.001 + sigma * g[3 * k], y + sigma * g[3 * k + 1], 0.3 + yaw_sigma * g[3 * k + 2])), pb::PlacementOutcome::Placed),
            40..44 => (Some(pose(x + 0.08, y, 2.0)), pb::PlacementOutcome::FailedDeposition),
            _ => (None, pb::PlacementOutcome::FailedPickup),
        };
        c.report_placement(pb::ReportPlacementRequest {
            site_id: site.clone(),
            stone_id: placed.id,
            plan_id: String::new(),
            outcome: outcome as i32,
            intended: Some(pose(x, y, 0.3)),
            observed,
            structure: None,
            expected_structure_version: None,
            request_id: format!("report-{k}"),
        })
        .await
        .unwrap();
    }
    let e = c.estimate_placement_noise(pb::EstimatePlacementNoiseRequest { site_id: site.clone() }).await.unwrap().into_inner();
    assert_eq!((e.reports, e.observed, e.learn_min_reports, e.used_by_plans), (45, 44, 0, false), "{e:?}");
    assert!(e.outliers.unwrap() >= 4 && e.yaw_outliers.unwrap() >= 4, "the rolled stones are left out: {e:?}");
    // 40 draws: standard errors of about 8 % (horizontal) and 11 % (yaw).
    let (h, yaw) = (e.horizontal_sigma.unwrap(), e.yaw_sigma.unwrap());
    assert!((h / sigma - 1.0).abs() < 0.3 && (yaw / yaw_sigma - 1.0).abs() < 0.35, "{e:?}");
    let bias = e.bias.unwrap();
    eprintln!("{e:?}");
    assert!((bias.x - 0.001).abs() < 0.002 && bias.y.abs() < 0.002 && e.yaw_bias.unwrap().abs() < 0.03, "{e:?}");
    // Level 5's gripper gets the spread the default stand sigmas (3 mm,
    // 0.01 rad) leave, the bias counted as spread.
    let learned = e.learned.unwrap();
    let position = (h * h + 0.5 * (bias.x * bias.x + bias.y * bias.y) - 0.003f64.powi(2)).sqrt();
    assert!((learned.position_sigma.unwrap() - position).abs() < 1e-12, "{learned:?}");
    let turn = (yaw * yaw + e.yaw_bias.unwrap().powi(2) - 0.01f64.powi(2)).sqrt();
    assert!((learned.orientation_sigma.unwrap() - turn).abs() < 1e-12, "{learned:?}");
    assert_eq!((learned.height_sigma, learned.stand_position_sigma), (Some(0.002), Some(0.003)));

    // A plan learns once the site has as many observed reports as asked
    // for, and not before; its parameters show the noise level 5 used.
    let plan_with = |min: u32| {
        let mut r = request(&site, &stone, 2);
        r.overrides.as_mut().unwrap().noise = Some(pb::PlacementNoise { learn_min_reports: Some(min), ..Default::default() });
        r
    };
    let p = c.plan_deposition(plan_with(44)).await.unwrap().into_inner();
    assert_eq!(p.noise_learned_from, 44);
    let used = p.parameters.as_ref().unwrap().noise.as_ref().unwrap();
    assert_eq!((used.position_sigma, used.orientation_sigma, used.learn_min_reports), (learned.position_sigma, learned.orientation_sigma, Some(44)));
    assert!(!p.poses.is_empty());
    let stored = c.get_plan(pb::GetPlanRequest { plan_id: p.id.clone() }).await.unwrap().into_inner();
    assert_eq!(stored.noise_learned_from, 44);
    let fixed = c.plan_deposition(plan_with(45)).await.unwrap().into_inner();
    assert_eq!(fixed.noise_learned_from, 0);
    assert_eq!(fixed.parameters.unwrap().noise.unwrap().position_sigma, Some(0.003));
    // Out of its bounds.
    let bad = c.plan_deposition(plan_with(100_001)).await.unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument);
    assert!(bad.message().contains("noise.learn_min_reports"), "{bad:?}");
}

/// Placed stones as bodies through the real server: a stone reported at
/// rest where the rescan shows it is simulated as a body, one reported
/// where the rescan shows bare ground stays part of the map, and the
/// plan (and the stored plan) says so. Off (the default), neither counts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn placed_stones_the_scan_shows_are_simulated_as_bodies() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let (site, stone) = setup(&mut c).await;
    let pose = |x: f64, y: f64, z: f64| pb::Pose { position: Some(pb::Vec3 { x, y, z }), orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) };
    let mut map = c
        .get_structure(pb::GetStructureRequest { site_id: site.clone(), version: None })
        .await
        .unwrap()
        .into_inner()
        .height_map
        .unwrap();
    // A 4 x 4 x 2 cm box at rest on the ground before the platform: the
    // rescan shows it.
    let (bx, by) = (0.405, 0.155);
    for (i, z) in map.heights.iter_mut().enumerate() {
        let (x, y) = ((i as u32 % map.nx) as f64 * map.cell, (i as u32 / map.nx) as f64 * map.cell);
        if (x - bx).abs() < 0.02 && (y - by).abs() < 0.02 {
            *z = 0.02;
        }
    }
    let report = |name: &'static str, at: pb::Pose, structure: pb::HeightMap, version: u64| {
        let mut c = c.clone();
        let site = site.clone();
        async move {
            let s = c.register_stone(box_stone(&site, name, 0.02, 0.02, 0.01)).await.unwrap().into_inner();
            c.report_placement(pb::ReportPlacementRequest {
                site_id: site.clone(),
                stone_id: s.id,
                plan_id: String::new(),
                outcome: pb::PlacementOutcome::Placed as i32,
                intended: Some(at),
                observed: Some(at),
                structure: Some(structure),
                expected_structure_version: Some(version),
                request_id: format!("report-{name}"),
            })
            .await
            .unwrap()
            .into_inner()
        }
    };
    report("seen", pose(bx, by, 0.01), map.clone(), 1).await;
    // Reported at (0.3, 0.05), but the rescan shows bare ground there.
    report("gone", pose(0.305, 0.055, 0.01), map.clone(), 2).await;
    let plan = |tolerance: Option<f64>| {
        let mut r = request(&site, &stone, 2);
        r.expected_structure_version = Some(3);
        r.overrides.as_mut().unwrap().search.as_mut().unwrap().placed_move_tolerance = tolerance;
        r
    };
    let on = c.plan_deposition(plan(Some(0.01))).await.unwrap().into_inner();
    assert_eq!((on.placed_bodies, on.placed_not_seen, on.placed_covered, on.placed_unstable), (1, 1, 0, 0), "{:?}", on.search);
    assert!(!on.poses.is_empty(), "{:?}", on.search);
    assert_eq!(on.parameters.as_ref().unwrap().search.as_ref().unwrap().placed_move_tolerance, Some(0.01));
    let stored = c.get_plan(pb::GetPlanRequest { plan_id: on.id.clone() }).await.unwrap().into_inner();
    assert_eq!((stored.placed_bodies, stored.placed_not_seen), (1, 1));
    let off = c.plan_deposition(plan(None)).await.unwrap().into_inner();
    assert_eq!((off.placed_bodies, off.placed_not_seen, off.search.unwrap().rejected_moved_stone), (0, 0, 0));
    // Out of its bounds.
    let bad = c.plan_deposition(plan(Some(0.2))).await.unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument);
    assert!(bad.message().contains("search.placed_move_tolerance"), "{bad:?}");
}
