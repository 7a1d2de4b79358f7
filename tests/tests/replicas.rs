//! Two `cairn-server` replicas on one PostgreSQL keep every promise one
//! process keeps: optimistic structure versions (exactly one of two racing
//! writers wins, versions stay contiguous), idempotent placement reports
//! (one write for a `request_id` sent to both at once), contiguous
//! placement sequences and a stone placed once; a newer schema is refused;
//! a database outage is UNAVAILABLE and NOT_SERVING, and the replicas serve
//! again when it returns, with nothing acknowledged lost.
//!
//! The cluster is `CAIRN_TEST_POSTGRES` (`tests/run.sh` starts one), except
//! for the outage test, which starts and crashes a cluster of its own.

use cairn_proto::v1 as pb;
use cairn_tests::{binary, box_stone, postgres_database, small_site_request, TestServer};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use tonic::Code;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

const RACES: usize = 50;

/// Two replicas on one new database.
fn two_replicas(name: &str) -> (tempfile::TempDir, TestServer, TestServer) {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres_database(&format!("{name}_{}", std::process::id()));
    let a = TestServer::start_with_database(&dir.path().join("a"), &url, &[]);
    let b = TestServer::start_with_database(&dir.path().join("b"), &url, &[]);
    (dir, a, b)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn racing_structure_writes_on_two_replicas_have_one_winner_each() {
    let (_dir, ra, rb) = two_replicas("versions");
    let (mut a, mut b) = (ra.client().await, rb.client().await);
    let site = a.create_site(small_site_request("race", 8)).await.unwrap().into_inner();
    let hm = small_site_request("x", 8).height_map;
    for race in 0..RACES {
        let expected = 1 + race as u64;
        let req = |cause| pb::UpdateStructureRequest { site_id: site.id.clone(), height_map: hm.clone(), cause, expected_version: Some(expected) };
        let (ra_, rb_) = tokio::join!(a.update_structure(req(pb::StructureCause::Rescan as i32)), b.update_structure(req(pb::StructureCause::Rescan as i32)));
        let outcomes = [ra_.map(|r| r.into_inner().version), rb_.map(|r| r.into_inner().version)];
        let wins: Vec<u64> = outcomes.iter().filter_map(|r| r.as_ref().ok().copied()).collect();
        assert_eq!(wins, vec![expected + 1], "race {race}: {outcomes:?}");
        let loser = outcomes.iter().find_map(|r| r.as_ref().err()).expect("one loser");
        assert_eq!(loser.code(), Code::FailedPrecondition, "race {race}: {loser:?}");
    }
    // Contiguous: every version from 1 to 1 + RACES exists, on either
    // replica, and the site says the last.
    for v in 1..=1 + RACES as u64 {
        b.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(v) }).await.unwrap_or_else(|e| panic!("version {v}: {e:?}"));
    }
    let e = a.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(2 + RACES as u64) }).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert_eq!(a.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap().into_inner().structure_version, 1 + RACES as u64);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn racing_placement_reports_on_two_replicas_are_written_once() {
    let (_dir, ra, rb) = two_replicas("reports");
    let (mut a, mut b) = (ra.client().await, rb.client().await);
    let site = a.create_site(small_site_request("reports", 8)).await.unwrap().into_inner();
    let mut stones = Vec::new();
    for i in 0..RACES {
        stones.push(b.register_stone(box_stone(&site.id, &format!("s{i}"), 0.01, 0.01, 0.01)).await.unwrap().into_inner().id);
    }
    let report = |stone: &str, request_id: String| pb::ReportPlacementRequest {
        site_id: site.id.clone(),
        stone_id: stone.to_string(),
        outcome: pb::PlacementOutcome::Placed as i32,
        intended: Some(pb::Pose { position: Some(pb::Vec3 { x: 0.03, y: 0.03, z: 0.01 }), orientation: Some(pb::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) }),
        request_id,
        ..Default::default()
    };
    for (race, stone) in stones.iter().enumerate() {
        // The same request_id at both replicas at once: one report, both
        // answers that one.
        let key = format!("place-{race}");
        let (x, y) = tokio::join!(a.report_placement(report(stone, key.clone())), b.report_placement(report(stone, key.clone())));
        let (x, y) = (x.unwrap().into_inner(), y.unwrap().into_inner());
        assert_eq!(x.id, y.id, "race {race}: two reports for one request_id");
        assert_eq!(x.sequence, race as u64 + 1);
        // A second report placing the same stone under another key, at
        // both replicas at once: the stone was placed once already.
        let (x2, y2) = tokio::join!(a.report_placement(report(stone, format!("again-a-{race}"))), b.report_placement(report(stone, format!("again-b-{race}"))));
        for r in [x2, y2] {
            assert_eq!(r.unwrap_err().code(), Code::FailedPrecondition, "race {race}: a stone placed twice");
        }
    }
    let listed = a.list_placements(pb::ListPlacementsRequest { site_id: site.id.clone(), page_size: 1000, page_token: String::new() }).await.unwrap().into_inner();
    let seqs: Vec<u64> = listed.placements.iter().map(|p| p.sequence).collect();
    assert_eq!(seqs, (1..=RACES as u64).collect::<Vec<_>>(), "sequences contiguous, no duplicate");
    let unplaced = b.list_stones(pb::ListStonesRequest { site_id: site.id.clone(), page_size: 1000, page_token: String::new(), unplaced_only: true, include_meshes: false }).await.unwrap().into_inner();
    assert!(unplaced.stones.is_empty());
}

#[tokio::test]
async fn a_database_with_a_newer_schema_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres_database(&format!("newer_{}", std::process::id()));
    drop(TestServer::start_with_database(&dir.path().join("a"), &url, &[]));
    let out = Command::new("psql")
        .args([&url, "-c", "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) VALUES (9999, 'from the future', true, '\\x00', 0)"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = Command::new(binary("cairn-server")).args(["--listen", "127.0.0.1:0", "--database", &url]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("9999") && err.contains("newer"), "{err}");
}

/// A cluster of this test's own, to crash and bring back.
struct OwnCluster {
    dir: tempfile::TempDir,
    url: String,
}

impl OwnCluster {
    fn start() -> Self {
        let dir = tempfile::tempdir().unwrap();
        // The cluster may run as the postgres user: let it through.
        Command::new("chmod").arg("755").arg(dir.path()).status().unwrap();
        let out = Command::new(script()).arg("start").arg(dir.path().join("pg")).output().unwrap();
        assert!(out.status.success(), "tests/postgres.sh start: {}", String::from_utf8_lossy(&out.stderr));
        let url = String::from_utf8_lossy(&out.stdout).trim().to_string();
        Self { dir, url }
    }

    fn run(&self, what: &str) {
        let out = Command::new(script()).arg(what).arg(self.dir.path().join("pg")).output().unwrap();
        assert!(out.status.success(), "tests/postgres.sh {what}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

impl Drop for OwnCluster {
    fn drop(&mut self) {
        let _ = Command::new(script()).arg("stop").arg(self.dir.path().join("pg")).output();
    }
}

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("postgres.sh")
}

async fn health(h: &mut HealthClient<tonic::transport::Channel>) -> i32 {
    h.check(HealthCheckRequest { service: "cairn.v1.Planner".into() }).await.expect("health answers").into_inner().status
}

async fn wait_for(h: &mut HealthClient<tonic::transport::Channel>, want: ServingStatus, within: Duration) {
    let t0 = Instant::now();
    while health(h).await != want as i32 {
        assert!(t0.elapsed() < within, "not {want:?} within {within:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_outage_is_unavailable_and_not_serving_then_heals() {
    let cluster = OwnCluster::start();
    let dir = tempfile::tempdir().unwrap();
    let (ra, rb) = (TestServer::start_with_database(&dir.path().join("a"), &cluster.url, &[]), TestServer::start_with_database(&dir.path().join("b"), &cluster.url, &[]));
    let (mut a, mut b) = (ra.client().await, rb.client().await);
    let (mut ha, mut hb) = (HealthClient::new(ra.channel().await), HealthClient::new(rb.channel().await));
    let site = a.create_site(small_site_request("outage", 8)).await.unwrap().into_inner();
    let hm = small_site_request("x", 8).height_map;
    let update = |v: u64| pb::UpdateStructureRequest { site_id: site.id.clone(), height_map: hm.clone(), cause: pb::StructureCause::Rescan as i32, expected_version: Some(v) };
    // Acknowledged writes before the crash, alternating replicas.
    let mut acked = 1;
    for i in 0..10 {
        let c = if i % 2 == 0 { &mut a } else { &mut b };
        acked = c.update_structure(update(acked)).await.unwrap().into_inner().version;
    }

    let mut balanced = cairn_client::Connection::new(format!("{},{}", ra.url, rb.url)).connect().await.unwrap();
    balanced.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap();
    cluster.run("crash");
    // Writes and reads fail with UNAVAILABLE (never a crash, never a hang
    // past the pool's 5 s wait), and health turns NOT_SERVING.
    for c in [&mut a, &mut b] {
        let t0 = Instant::now();
        let e = c.update_structure(update(acked)).await.unwrap_err();
        assert_eq!(e.code(), Code::Unavailable, "{e:?}");
        assert!(e.message().contains("database"), "{}", e.message());
        assert!(t0.elapsed() < Duration::from_secs(15), "took {:?}", t0.elapsed());
        let e = c.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap_err();
        assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    }
    wait_for(&mut ha, ServingStatus::NotServing, Duration::from_secs(10)).await;
    wait_for(&mut hb, ServingStatus::NotServing, Duration::from_secs(10)).await;
    // A client balanced over both, with neither SERVING, gets their
    // UNAVAILABLE at once rather than waiting for one to come back.
    tokio::time::sleep(cairn_client::HEALTH_EVERY * 2).await;
    let t0 = Instant::now();
    let e = balanced.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    assert!(t0.elapsed() < Duration::from_secs(10), "took {:?}", t0.elapsed());

    cluster.run("resume");
    wait_for(&mut ha, ServingStatus::Serving, Duration::from_secs(20)).await;
    wait_for(&mut hb, ServingStatus::Serving, Duration::from_secs(20)).await;
    // Both replicas serve again without a restart, and every acknowledged
    // version is there.
    let t0 = Instant::now();
    let next = loop {
        match b.update_structure(update(acked)).await {
            Ok(r) => break r.into_inner().version,
            Err(e) if e.code() == Code::Unavailable && t0.elapsed() < Duration::from_secs(20) => tokio::time::sleep(Duration::from_millis(200)).await,
            Err(e) => panic!("after the database returned: {e:?}"),
        }
    };
    assert_eq!(next, acked + 1);
    // The balanced client serves again too.
    let t0 = Instant::now();
    while let Err(e) = balanced.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await {
        assert!(t0.elapsed() < Duration::from_secs(10), "the balanced client still fails: {e:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for v in 1..=next {
        a.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(v) }).await.unwrap_or_else(|e| panic!("version {v} lost: {e:?}"));
    }
    assert!(ra.stop().await.success() && rb.stop().await.success());
}

/// `cairn loadtest --server A,B` spreads its requests over both replicas (each
/// replica's own metrics count about half), and a balanced client keeps
/// working on the other replica when one stops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_balance_over_replicas_that_are_serving() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres_database(&format!("balance_{}", std::process::id()));
    let (pa, pb_) = (cairn_tests::free_port(), cairn_tests::free_port());
    let ra = TestServer::start_with_database(&dir.path().join("a"), &url, &["--metrics-listen", &format!("127.0.0.1:{pa}")]);
    let rb = TestServer::start_with_database(&dir.path().join("b"), &url, &["--metrics-listen", &format!("127.0.0.1:{pb_}")]);
    let both = format!("{},{}", ra.url, rb.url);
    let out = Command::new(binary("cairn"))
        .args(["--server", &both, "--json", "loadtest", "--clients", "4", "--duration", "8s", "--probe", "0s", "--timeout", "30s", "--mix", "plan=1,site=40"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Each request goes to a replica drawn afresh (one request in flight
    // per client, so the two choices tie): the GetSites, hundreds of them,
    // split about evenly (a binomial share of 0.5 with a spread of about
    // 0.04 at this count; the plans are too few to test the split on).
    let handled = |port, method: &str| {
        let method = format!("grpc_method=\"{method}\"");
        cairn_tests::sample(&cairn_tests::scrape(port), "grpc_server_handled_total", &[method.as_str(), "grpc_code=\"OK\""]).unwrap_or(0.0)
    };
    let (sa, sb) = (handled(pa, "GetSite"), handled(pb_, "GetSite"));
    let share = sa / (sa + sb);
    assert!(sa + sb >= 100.0 && (0.3..=0.7).contains(&share), "GetSite on A {sa}, on B {sb}");
    let (na, nb) = (handled(pa, "PlanDeposition"), handled(pb_, "PlanDeposition"));
    eprintln!("GetSite on A {sa}, on B {sb}; PlanDeposition on A {na}, on B {nb}");
    assert!(na + nb >= 2.0, "plans on A {na}, on B {nb}");

    // A balanced client, then B goes away: calls keep succeeding on A.
    let conn = cairn_client::Connection::new(both.clone());
    let mut c = conn.connect().await.unwrap();
    for _ in 0..4 {
        c.list_sites(pb::ListSitesRequest::default()).await.unwrap();
    }
    assert!(rb.stop().await.success());
    let t0 = Instant::now();
    let mut ok_in_a_row = 0;
    while ok_in_a_row < 10 {
        match c.list_sites(pb::ListSitesRequest::default()).await {
            Ok(_) => ok_in_a_row += 1,
            Err(e) => {
                ok_in_a_row = 0;
                assert!(t0.elapsed() < Duration::from_secs(10), "still failing 10 s after B stopped: {e:?}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
    // A new balanced connection starts with only the replica that serves.
    let mut fresh = conn.connect().await.unwrap();
    fresh.list_sites(pb::ListSitesRequest::default()).await.unwrap();
    drop(ra);
}
