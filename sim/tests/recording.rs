//! `cairn-sim demo --rerun`: a short build on the small scenario, recorded
//! through the construction loop's events (only with `--features rerun`).
#![cfg(feature = "rerun")]

use cairn_client::construct::Event;
use cairn_client::recording::BuildRecorder;
use cairn_sim::EmbeddedServer;
use cairn_sim::experiment::{self, Spec};
use cairn_sim::terrain::{self, Kind};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_build_holds_every_version_plan_stone_and_placement() {
    let dir = tempfile::tempdir().unwrap();
    let server = EmbeddedServer::start(dir.path().join("cairn.db")).await.unwrap();
    let mut c = cairn_client::Connection::new(server.addr.clone()).connect().await.unwrap();
    let mut spec = Spec::experiment(Kind::FlatNoSupport, 1);
    spec.terrain = terrain::small(0.06);
    spec.site_name = "recorded".into();
    spec.budget.max_steps = 2;
    spec.budget.include_candidates = true;

    let path = dir.path().join("build.rrd");
    let recorder = BuildRecorder::start(c.clone(), &path).unwrap();
    let (mut plans, mut with_candidates, mut versions) = (0, 0, std::collections::BTreeSet::new());
    let outcome = experiment::run_observed(&mut c, &spec, &mut |_| {}, &mut |e| {
        match e {
            Event::Gap { gap, .. } => {
                versions.insert(gap.structure_version);
            }
            Event::Planned { plan, .. } => {
                plans += 1;
                with_candidates += usize::from(!plan.candidates.is_empty());
            }
            Event::Step { report, .. } => {
                versions.insert(report.structure_version);
            }
            _ => {}
        }
        recorder.observe(e);
    })
    .await
    .unwrap();
    let n = recorder.finish().await.unwrap();
    server.stop().await.unwrap();

    assert!(plans >= 1, "no plan in {} steps", outcome.steps.len());
    assert_eq!(with_candidates, plans, "include_candidates did not reach the plans");
    assert_eq!(n.plans, plans);
    assert_eq!(n.placements, outcome.steps.len());
    assert_eq!(n.versions, versions.len());
    assert!(n.gaps >= 1 && n.stones >= 1, "{n:?}");
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 10_000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2");
}
