//! The simulated robot end to end: the real server binary, the real
//! `cairn-sim` binary running `cairn-sim demo` on a small scenario (a 0.6 x
//! 0.3 m map, a 4 cm platform), to the goal; killed and restarted; and the
//! client crate holds no physics and no SQL (the sim crate does).

use cairn_proto::v1 as pb;
use cairn_tests::{binary, TestServer};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SMALL: &[&str] = &["demo", "--small", "0.04", "--stone-scale", "0.7", "--no-step-pictures", "--max-steps", "80", "--seed", "3"];

fn demo(server: &TestServer, out: &Path, site: &str) -> Command {
    let mut c = Command::new(binary("cairn-sim"));
    c.args(["--server", &server.url]).args(SMALL).args(["--site-name", site, "--out"]).arg(out);
    c
}

fn outcome(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("outcome.json")).expect("outcome.json written");
    serde_json::from_str(&text).expect("outcome.json parses")
}

async fn stored(server: &TestServer, site_name: &str) -> (String, Vec<pb::PlacementReport>) {
    let mut c = server.client().await;
    let sites = c.list_sites(pb::ListSitesRequest { page_size: 100, page_token: String::new() }).await.unwrap().into_inner().sites;
    let site = sites.into_iter().find(|s| s.name == site_name).expect("the demo's site is stored");
    let p = cairn_client::construct::placements(&mut c, &site.id).await.unwrap();
    (site.id, p)
}

#[tokio::test]
async fn small_scenario_reaches_the_goal_and_the_server_holds_the_clients_log() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let run = demo(&server, &out, "small").output().expect("run cairn-sim demo");
    assert!(run.status.success(), "cairn-sim demo failed: {}\n{}", String::from_utf8_lossy(&run.stderr), String::from_utf8_lossy(&run.stdout));
    let o = outcome(&out);
    assert_eq!(o["goal_reached"], true, "{}", String::from_utf8_lossy(&run.stdout));
    assert_eq!(o["stop"], "GoalReached");
    for f in ["summary.md", "before.png", "after.png", "before-true.png", "after-true.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let (site_id, placements) = stored(&server, "small").await;
    assert_eq!(o["site_id"], site_id.as_str());
    let steps = o["steps"].as_array().unwrap();
    assert!(!steps.is_empty());
    assert_eq!(placements.len(), steps.len(), "every step the client logged is stored, and nothing else");
    for (p, s) in placements.iter().zip(steps) {
        assert_eq!(p.sequence, s["step"].as_u64().unwrap());
        assert_eq!(p.stone_id, s["stone_id"].as_str().unwrap());
        let outcome = match p.outcome() {
            pb::PlacementOutcome::Placed => "placed",
            pb::PlacementOutcome::FailedPickup => "failed pickup",
            pb::PlacementOutcome::FailedDeposition => "failed deposition",
            _ => "unknown",
        };
        assert_eq!(outcome, s["outcome"].as_str().unwrap());
        let i = p.intended.unwrap().position.unwrap();
        let logged: Vec<f64> = s["intended"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!((i.x - logged[0]).abs() < 1e-12 && (i.y - logged[1]).abs() < 1e-12 && (i.z - logged[2]).abs() < 1e-12);
        // A deposition carries what the robot saw; a failed pickup does not.
        match outcome {
            "placed" => assert!(p.observed.is_some()),
            "failed pickup" => assert!(p.observed.is_none()),
            _ => {}
        }
    }
    // The last structure version is the robot's last rescan: one per
    // deposition, and one after each drive that did not arrive.
    let deposited = steps.iter().filter(|s| s["outcome"] != "failed pickup").count() as u64 + o["failed_drives"].as_u64().unwrap();
    let mut c = server.client().await;
    let st = c.get_structure(pb::GetStructureRequest { site_id, version: None }).await.unwrap().into_inner();
    assert_eq!(st.version, 1 + deposited);
}

fn wait_for_steps(state: &Path, child: &mut Child, steps: u64, limit: Duration) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(text) = std::fs::read_to_string(state)
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
            && v["step"].as_u64().unwrap_or(0) >= steps
        {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

#[tokio::test]
async fn a_killed_client_resumes_the_same_site() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let mut first = demo(&server, &out, "resume").stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("start cairn-sim demo");
    assert!(wait_for_steps(&out.join("robot-state.json"), &mut first, 2, Duration::from_secs(300)), "the first run never reported 2 steps");
    first.kill().unwrap();
    first.wait().unwrap();
    let (site_before, before) = stored(&server, "resume").await;
    assert!(before.len() >= 2);

    let run = demo(&server, &out, "resume").output().expect("rerun cairn-sim demo");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let o = outcome(&out);
    let (site_after, after) = stored(&server, "resume").await;
    assert_eq!(site_before, site_after, "the rerun carried on with the same site");
    assert_eq!(o["site_id"], site_after.as_str());
    // The earlier reports are kept as they were, and the rerun's steps
    // continue the sequence.
    assert_eq!(&after[..before.len()], &before[..]);
    for (i, p) in after.iter().enumerate() {
        assert_eq!(p.sequence, i as u64 + 1);
    }
    let steps = o["steps"].as_array().unwrap();
    assert_eq!(before.len() + steps.len(), after.len());
    if let Some(first_new) = steps.first() {
        assert_eq!(first_new["step"].as_u64().unwrap(), before.len() as u64 + 1);
    }
    // No stone was deposited twice.
    let mut deposited: Vec<&str> = after.iter().filter(|p| p.outcome() != pb::PlacementOutcome::FailedPickup).map(|p| p.stone_id.as_str()).collect();
    let n = deposited.len();
    deposited.sort();
    deposited.dedup();
    assert_eq!(deposited.len(), n);
    assert_eq!(o["goal_reached"], true);
}

/// `cargo tree` of a workspace package: its normal dependencies, one a line.
fn tree(package: &str) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "-p", package, "-e", "normal", "--prefix", "none", "--offline"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo tree");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_client_holds_no_physics_and_no_sql() {
    let client = tree("cairn-client");
    assert!(client.contains("cairn-client") && client.contains("tonic"), "{client}");
    for banned in ["rapier", "parry", "sqlx", "cairn-server", "cairn-core"] {
        assert!(!client.lines().any(|l| l.starts_with(banned)), "{banned} in the client:\n{client}");
    }
    // The sim crate does hold them (the check can fail).
    assert!(tree("cairn-sim").lines().any(|l| l.starts_with("rapier3d")));
}
