//! GetMarsGap and CheckNavigability end to end, on sites whose answers are
//! known: a raised target platform the robot cannot climb, and flat ground.

use cairn_proto::v1 as pb;
use cairn_tests::{platform_site, TestServer};


#[tokio::test]
async fn a_raised_target_has_a_gap_and_is_not_reachable() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let step = 0.04;
    let site = c.create_site(platform_site("platform", step)).await.unwrap().into_inner();
    let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.id.clone(), structure_version: None, overrides: None }).await.unwrap().into_inner();
    let h = platform_site("platform", step).height_map.unwrap();
    let u = gap.mars.clone().unwrap().heights;
    let g = gap.gap.clone().unwrap().heights;
    let corridor = gap.corridor.clone().unwrap();
    let inside: std::collections::HashSet<u32> = corridor.cells.iter().copied().collect();
    for i in 0..h.heights.len() {
        assert!(u[i] >= h.heights[i] - 1e-12, "u >= h at {i}");
        assert!((g[i] - (u[i] - h.heights[i])).abs() < 1e-12, "gap = u - h at {i}");
        if !inside.contains(&(i as u32)) {
            assert_eq!(g[i], 0.0, "no gap outside the corridor at {i}");
        }
    }
    let volume: f64 = g.iter().sum::<f64>() * 0.01 * 0.01;
    assert!((gap.gap_volume - volume).abs() < 1e-12);
    // The ramp in front of a 4 cm step with slope tan 20 deg is about
    // 4 / 0.364 = 11 cm long and as wide as the corridor: a wedge.
    let slope = 20f64.to_radians().tan();
    assert!((gap.slope - slope).abs() < 1e-12);
    let width = 2.0 * corridor.half_width;
    let wedge = 0.5 * step * (step / slope) * width;
    assert!(gap.gap_volume > 0.5 * wedge && gap.gap_volume < 1.5 * wedge, "gap {} vs wedge {}", gap.gap_volume, wedge);
    assert!(!gap.empty);
    assert!((gap.stone_lower_bound - gap.gap_volume / (gap.mean_stone_volume * gap.packing_density)).abs() < 1e-9);
    let t = gap.target.unwrap();
    assert!(t.x >= 0.495 && t.x <= 0.565, "t* on the platform: {t:?}");

    let nav = c.check_navigability(pb::CheckNavigabilityRequest { site_id: site.id.clone(), structure_version: None, from: None }).await.unwrap().into_inner();
    assert!(!nav.reachable);
    assert!(!nav.reason.is_empty());
    assert!((nav.highest_step - step).abs() < 0.005, "highest step {} vs {}", nav.highest_step, step);
    let b = nav.blocked_at.unwrap();
    assert!((b.x - 0.45).abs() < 0.03, "blocked at the platform edge: {b:?}");
}

#[tokio::test]
async fn flat_ground_is_reachable_with_an_empty_gap() {
    let server = TestServer::start();
    let mut c = server.client().await;
    let site = c.create_site(platform_site("flat", 0.0)).await.unwrap().into_inner();
    let gap = c.get_mars_gap(pb::GetMarsGapRequest { site_id: site.id.clone(), structure_version: None, overrides: None }).await.unwrap().into_inner();
    assert!(gap.empty);
    assert_eq!(gap.gap_volume, 0.0);
    let nav = c.check_navigability(pb::CheckNavigabilityRequest { site_id: site.id.clone(), structure_version: None, from: None }).await.unwrap().into_inner();
    assert!(nav.reachable, "{}", nav.reason);
    let path = nav.path.unwrap();
    let last = path.poses.last().unwrap();
    assert!(last.x >= 0.495 && last.x <= 0.565 && last.y >= 0.095 && last.y <= 0.205, "ends over the target: {last:?}");
    assert!(path.length >= 0.37, "at least the straight-line distance: {}", path.length);
    // A start off the map is refused.
    let e = c
        .check_navigability(pb::CheckNavigabilityRequest { site_id: site.id.clone(), structure_version: None, from: Some(pb::Pose2D { x: 9.0, y: 0.0, yaw: 0.0 }) })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().starts_with("from"), "{}", e.message());
}
