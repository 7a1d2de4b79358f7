//! The construction loop (Algorithm 2) end to end against the real server,
//! with an exact robot: it places box stones exactly where asked, and its
//! rescan is the true height map with the boxes drawn in. The simulated
//! world with physics and noise, and building all the way to the goal, are
//! the job of `cairn-sim`'s robot; this checks the loop's steps, its
//! reports, its budget and resuming.

use cairn_client::construct::{build, build_observed, Budget, Deposition, Event, Pickup, Placement, QuarryStone, Robot, Stop};
use cairn_proto::v1 as pb;
use cairn_tests::{box_mesh, platform_site, TestServer};

/// Boxes of half extents (hx, hy, hz) placed exactly at the planned pose.
struct ExactRobot {
    world: pb::HeightMap,
    half: (f64, f64, f64),
    quarry: Vec<String>,
    held: Option<String>,
    placed: Vec<(String, pb::Pose)>,
    fail_first_pickup: bool,
    drove: bool,
}


impl ExactRobot {
    fn new(world: pb::HeightMap, stones: usize, half: (f64, f64, f64)) -> Self {
        Self { world, half, quarry: (0..stones).map(|i| format!("box-{i:02}")).collect(), held: None, placed: Vec::new(), fail_first_pickup: true, drove: false }
    }

    /// Raises every cell whose centre lies under the box to the box's top.
    fn draw(&mut self, pose: &pb::Pose) {
        let q = pose.orientation.unwrap();
        let p = pose.position.unwrap();
        let (hx, hy, hz) = self.half;
        let rot = |v: [f64; 3]| -> [f64; 3] {
            // v' = q v q*, unit quaternion (x, y, z, w).
            let (qx, qy, qz, qw) = (q.x, q.y, q.z, q.w);
            let t = [2.0 * (qy * v[2] - qz * v[1]), 2.0 * (qz * v[0] - qx * v[2]), 2.0 * (qx * v[1] - qy * v[0])];
            [
                v[0] + qw * t[0] + (qy * t[2] - qz * t[1]),
                v[1] + qw * t[1] + (qz * t[0] - qx * t[2]),
                v[2] + qw * t[2] + (qx * t[1] - qy * t[0]),
            ]
        };
        let corners: Vec<[f64; 3]> = (0..8)
            .map(|i| {
                let c = rot([if i & 1 == 0 { -hx } else { hx }, if i & 2 == 0 { -hy } else { hy }, if i & 4 == 0 { -hz } else { hz }]);
                [c[0] + p.x, c[1] + p.y, c[2] + p.z]
            })
            .collect();
        let top = corners.iter().map(|c| c[2]).fold(f64::NEG_INFINITY, f64::max);
        // The footprint: the convex hull of the corners seen from above.
        let mut pts: Vec<(f64, f64)> = corners.iter().map(|c| (c[0], c[1])).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
        let mut hull: Vec<(f64, f64)> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            let it: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
            for &pt in it {
                while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], pt) <= 0.0 {
                    hull.pop();
                }
                hull.push(pt);
            }
            hull.pop();
        }
        let m = &mut self.world;
        for i in 0..m.heights.len() {
            let (ix, iy) = (i % m.nx as usize, i / m.nx as usize);
            let c = (m.origin_x + ix as f64 * m.cell, m.origin_y + iy as f64 * m.cell);
            let inside = (0..hull.len()).all(|k| cross(hull[k], hull[(k + 1) % hull.len()], c) >= 0.0);
            if inside {
                m.heights[i] = m.heights[i].max(top);
            }
        }
    }
}

impl Robot for ExactRobot {
    async fn scan_quarry(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        let (hx, hy, hz) = self.half;
        Ok(self
            .quarry
            .iter()
            .map(|h| QuarryStone { handle: h.clone(), shape: pb::register_stone_request::Shape::Mesh(box_mesh(hx, hy, hz)) })
            .collect())
    }
    async fn more_stones(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        Ok(Vec::new())
    }
    async fn scan_structure(&mut self) -> anyhow::Result<pb::HeightMap> {
        Ok(self.world.clone())
    }
    async fn pick(&mut self, handle: &str) -> anyhow::Result<Pickup> {
        if std::mem::take(&mut self.fail_first_pickup) {
            return Ok(Pickup::Failed);
        }
        self.held = Some(handle.to_string());
        Ok(Pickup::Picked)
    }
    /// Puts the stone exactly at its predicted rest pose: this robot
    /// checks the loop, not the physics.
    async fn place(&mut self, _stone: &pb::Stone, plan: &pb::RankedPose) -> anyhow::Result<Placement> {
        let handle = self.held.take().expect("place without a stone in the gripper");
        let pose = plan.rest_pose.expect("a plan with a rest pose");
        assert!(plan.stand_pose.is_some() && plan.release_pose.is_some(), "the plan says what to do");
        self.draw(&pose);
        self.placed.push((handle, pose));
        Ok(Placement::Released(Deposition { observed: Some(pose), outcome: pb::PlacementOutcome::Placed }))
    }
    async fn drive(&mut self, path: &pb::Path) -> anyhow::Result<bool> {
        self.drove = !path.poses.is_empty();
        Ok(self.drove)
    }
}

fn site(step: f64) -> pb::CreateSiteRequest {
    let mut s = platform_site("construct", step);
    s.parameters = Some(pb::Parameters {
        search: Some(pb::SearchParameters { point_stride: Some(0.012), pose_inits: Some(2), ..Default::default() }),
        filter: Some(pb::FilterParameters { dyn_samples: Some(2), ..Default::default() }),
        ..Default::default()
    });
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_loop_places_reports_and_resumes_where_it_stopped() {
    let server = TestServer::start();
    let mut c = server.client().await;
    // A 4 cm ledge the default rover (2 cm steps) cannot climb.
    let req = site(0.04);
    let world = req.height_map.clone().unwrap();
    let s = c.create_site(req).await.unwrap().into_inner();
    let mut robot = ExactRobot::new(world, 12, (0.015, 0.012, 0.01));

    // A first run with a budget of two steps: the first pickup fails, the
    // second stone is placed, and the run stops on the budget ...
    let first = build(&mut c, &s.id, &mut robot, &Budget { max_steps: 2, ..Default::default() }, 11).await.unwrap();
    assert_eq!(first.stop, Stop::StepBudget, "{:?}", first.steps);
    assert_eq!(first.steps.len(), 2);
    assert_eq!(first.steps[0].outcome, pb::PlacementOutcome::FailedPickup);
    assert_eq!(first.steps[1].outcome, pb::PlacementOutcome::Placed);
    assert!(first.initial_stone_lower_bound > 0.0);
    let gap_before = c.get_mars_gap(pb::GetMarsGapRequest { site_id: s.id.clone(), structure_version: Some(1), overrides: None }).await.unwrap().into_inner();

    // ... and a second run on the same site (a restarted client: nothing
    // carried over but the robot's world) continues the sequence.
    let second = build(&mut c, &s.id, &mut robot, &Budget { max_steps: 1, ..Default::default() }, 11).await.unwrap();
    assert_eq!(second.stop, Stop::StepBudget, "{:?}", second.steps);
    assert_eq!(second.steps.iter().map(|l| l.step).collect::<Vec<_>>(), vec![3]);
    let stones = c
        .list_stones(pb::ListStonesRequest { site_id: s.id.clone(), page_size: 0, page_token: String::new(), unplaced_only: false, include_meshes: false })
        .await
        .unwrap()
        .into_inner()
        .stones;
    assert_eq!(stones.len(), 12, "the quarry is registered once");

    // The server's placements match the robot's log, in order.
    let placements = c.list_placements(pb::ListPlacementsRequest { site_id: s.id.clone(), page_size: 0, page_token: String::new() }).await.unwrap().into_inner().placements;
    let logged: Vec<_> = first.steps.iter().chain(&second.steps).collect();
    assert_eq!(placements.len(), logged.len());
    for (p, l) in placements.iter().zip(&logged) {
        assert_eq!(p.sequence, l.step);
        assert_eq!(p.stone_id, l.stone_id);
        assert_eq!(p.plan_id, l.plan_id);
        assert_eq!(p.outcome, l.outcome as i32);
        assert_eq!(p.intended, Some(l.intended));
        assert_eq!(p.structure_version, l.structure_version);
    }
    let placed = placements.iter().filter(|p| p.outcome == pb::PlacementOutcome::Placed as i32).count();
    assert_eq!(placed, robot.placed.len());
    assert_eq!(placed, 2);
    // Every placement's rescan is a structure version, and the stones
    // placed shrink the gap.
    let latest = c.get_site(pb::GetSiteRequest { site_id: s.id.clone() }).await.unwrap().into_inner().structure_version;
    assert_eq!(latest, 1 + placed as u64);
    let gap_after = c.get_mars_gap(pb::GetMarsGapRequest { site_id: s.id.clone(), structure_version: None, overrides: None }).await.unwrap().into_inner();
    assert!(gap_after.gap_volume < gap_before.gap_volume, "{} -> {}", gap_before.gap_volume, gap_after.gap_volume);
}

/// Boxes too tall to fit under u anywhere: every plan finds no pose. More
/// stones come once.
struct TallBoxRobot {
    world: pb::HeightMap,
    quarry: Vec<String>,
    more: Vec<String>,
}

impl Robot for TallBoxRobot {
    async fn scan_quarry(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        Ok(self.quarry.iter().map(|h| QuarryStone { handle: h.clone(), shape: pb::register_stone_request::Shape::Mesh(box_mesh(0.02, 0.02, 0.035)) }).collect())
    }
    async fn more_stones(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        let more: Vec<String> = std::mem::take(&mut self.more);
        self.quarry.extend(more.iter().cloned());
        Ok(more.into_iter().map(|h| QuarryStone { handle: h, shape: pb::register_stone_request::Shape::Mesh(box_mesh(0.02, 0.02, 0.035)) }).collect())
    }
    async fn scan_structure(&mut self) -> anyhow::Result<pb::HeightMap> {
        Ok(self.world.clone())
    }
    async fn pick(&mut self, _handle: &str) -> anyhow::Result<Pickup> {
        panic!("no plan has a pose, so nothing is picked");
    }
    async fn place(&mut self, _stone: &pb::Stone, _plan: &pb::RankedPose) -> anyhow::Result<Placement> {
        panic!("no plan has a pose, so nothing is placed");
    }
    async fn drive(&mut self, _path: &pb::Path) -> anyhow::Result<bool> {
        Ok(false)
    }
}

/// A plan without a pose is tried once more with the budget's fallback
/// overrides; stones that found no pose are not sent again on the same
/// structure (the next plan takes the next stones, the paper's "next
/// largest"), and with no stones left to try the run stops with NoPose.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stones_without_a_pose_are_not_sent_again_on_the_same_structure() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let req = site(0.04);
    let world = req.height_map.clone().unwrap();
    let s = c.create_site(req).await.unwrap().into_inner();
    let mut robot = TallBoxRobot { world, quarry: vec!["a".into(), "b".into(), "c".into()], more: vec!["d".into()] };
    let fallback = pb::Parameters { search: Some(pb::SearchParameters { point_stride: Some(0.009), ..Default::default() }), ..Default::default() };
    let budget = Budget { candidates_per_plan: 2, max_fruitless_plans: 10, fallback: Some(fallback), ..Default::default() };
    let mut plans: Vec<(Vec<String>, bool, f64)> = Vec::new();
    let report = build_observed(&mut c, &s.id, &mut robot, &budget, 5, &mut |e| {
        if let Event::Planned { plan, second_try } = e {
            assert!(plan.poses.is_empty(), "a {:.0} mm box fits: {:?}", 70.0, plan.poses.first());
            let stride = plan.parameters.as_ref().and_then(|p| p.search.as_ref()).and_then(|s| s.point_stride).unwrap_or(f64::NAN);
            plans.push((plan.attempts.iter().map(|a| a.stone_id.clone()).collect(), second_try, stride));
        }
    })
    .await
    .unwrap();
    assert_eq!(report.stop, Stop::NoPose);
    assert!(report.steps.is_empty());
    let stones = c
        .list_stones(pb::ListStonesRequest { site_id: s.id.clone(), page_size: 0, page_token: String::new(), unplaced_only: false, include_meshes: false })
        .await
        .unwrap()
        .into_inner()
        .stones;
    let id = |name: &str| stones.iter().find(|s| s.name == name).unwrap().id.clone();
    let (ab, cd) = (vec![id("a"), id("b")], vec![id("c"), id("d")]);
    let tried: Vec<(&Vec<String>, bool)> = plans.iter().map(|(ids, second, _)| (ids, *second)).collect();
    assert_eq!(tried, vec![(&ab, false), (&ab, true), (&cd, false), (&cd, true)], "{plans:?}");
    for (_, second, stride) in &plans {
        assert_eq!(*stride, if *second { 0.009 } else { 0.012 });
    }
}

/// A robot whose pose the planner cannot start from (its body over the
/// platform's 4 cm edge, more than its clearance): the plan is refused
/// with FAILED_PRECONDITION naming `robot_pose`, and the loop stops the run
/// as stranded instead of failing.
struct StuckRobot {
    world: pb::HeightMap,
}

impl Robot for StuckRobot {
    async fn scan_quarry(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        Ok(vec![QuarryStone { handle: "a".into(), shape: pb::register_stone_request::Shape::Mesh(box_mesh(0.015, 0.012, 0.01)) }])
    }
    async fn more_stones(&mut self) -> anyhow::Result<Vec<QuarryStone>> {
        Ok(Vec::new())
    }
    async fn scan_structure(&mut self) -> anyhow::Result<pb::HeightMap> {
        Ok(self.world.clone())
    }
    async fn pick(&mut self, _handle: &str) -> anyhow::Result<Pickup> {
        panic!("the plan is refused, so nothing is picked");
    }
    async fn place(&mut self, _stone: &pb::Stone, _plan: &pb::RankedPose) -> anyhow::Result<Placement> {
        panic!("the plan is refused, so nothing is placed");
    }
    async fn drive(&mut self, _path: &pb::Path) -> anyhow::Result<bool> {
        Ok(false)
    }
    async fn pose(&mut self) -> anyhow::Result<Option<pb::Pose2D>> {
        Ok(Some(pb::Pose2D { x: 0.35, y: 0.15, yaw: 0.0 }))
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_the_planner_cannot_start_from_stops_the_run_as_stranded() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let req = site(0.04);
    let world = req.height_map.clone().unwrap();
    let s = c.create_site(req).await.unwrap().into_inner();
    let report = build(&mut c, &s.id, &mut StuckRobot { world }, &Budget::default(), 5).await.unwrap();
    let Stop::Stranded(why) = &report.stop else { panic!("{:?}", report.stop) };
    assert!(why.starts_with("the planner cannot start from where the robot is: robot_pose"), "{why}");
    assert!(report.steps.is_empty());
}
