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
        assert!(p.success_probability >= 0.0 && p.success_probability <= 1.0);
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
