//! Bearer tokens and TLS against the real server binary (docs/SECURITY.md):
//! no token, a wrong one and a revoked one get UNAUTHENTICATED, health
//! always answers, the token's name is recorded on every write; a TLS
//! server refuses plaintext and untrusted clients and serves the CLI with
//! the right CA; mutual TLS refuses a client without a certificate.

use cairn_client::Connection;
use cairn_proto::v1 as pb;
use cairn_tests::{binary, box_stone, certs, platform_site, TestServer};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use tonic::Code;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

const ROBOT_A: &str = "a3f1c9e07b524d68a3f1c9e07b524d68";
const ROBOT_B: &str = "5be2d7f4016c4a9b5be2d7f4016c4a9b";

fn write_tokens(path: &Path, lines: &str) {
    std::fs::write(path, lines).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
}

fn with_token(server: &TestServer, token: Option<&str>) -> Connection {
    Connection { token: token.map(str::to_string), ..Connection::new(&server.url) }
}

async fn list_sites(conn: &Connection) -> Result<pb::ListSitesResponse, tonic::Status> {
    let mut c = conn.connect().await.expect("connect");
    c.list_sites(pb::ListSitesRequest { page_size: 10, page_token: String::new() }).await.map(|r| r.into_inner())
}

async fn health(conn: &Connection) -> i32 {
    let mut h = HealthClient::new(conn.channel().await.expect("connect"));
    h.check(HealthCheckRequest { service: String::new() }).await.expect("health must always answer").into_inner().status
}

fn fast_plan(site: &str, stone: &str) -> pb::PlanDepositionRequest {
    pb::PlanDepositionRequest {
        site_id: site.into(),
        stone_ids: vec![stone.into()],
        overrides: Some(pb::Parameters {
            search: Some(pb::SearchParameters { point_stride: Some(0.02), pose_inits: Some(1), ..Default::default() }),
            filter: Some(pb::FilterParameters { dyn_samples: Some(2), ..Default::default() }),
            ..Default::default()
        }),
        seed: 3,
        max_results: 2,
        expected_structure_version: None,
        robot_pose: None,
        include_candidates: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_are_required_named_on_writes_and_revoked_on_sighup() {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    write_tokens(&tokens, &format!("# test robots\n{ROBOT_A} robot-a\n{ROBOT_B} robot-b\n"));
    let server = TestServer::start_with_args(&dir.path().join("cairn.db"), &["--auth-tokens", tokens.to_str().unwrap()]);
    let serving = tonic_health::pb::health_check_response::ServingStatus::Serving as i32;

    // No token, a wrong one, a malformed header: UNAUTHENTICATED, before
    // any handler (a bad request would otherwise be INVALID_ARGUMENT).
    for token in [None, Some("0000000000000000000000000000000000")] {
        let e = list_sites(&with_token(&server, token)).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{token:?}: {e:?}");
        assert!(e.message().contains("token"), "{}", e.message());
        assert_eq!(health(&with_token(&server, token)).await, serving);
    }
    let mut raw = server.client().await;
    let mut req = tonic::Request::new(pb::GetSiteRequest { site_id: String::new() });
    req.metadata_mut().insert("authorization", format!("Basic {ROBOT_A}").parse().unwrap());
    let e = raw.get_site(req).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    assert!(e.message().contains("Bearer"), "{}", e.message());
    // Reflection is closed too without --open-reflection.
    let mut refl = tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient::new(server.channel().await);
    let list = tonic_reflection::pb::v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(tonic_reflection::pb::v1::server_reflection_request::MessageRequest::ListServices(String::new())),
    };
    let e = refl.server_reflection_info(tokio_stream::iter([list])).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);

    // The right tokens: every write records the token's name.
    let (a, b) = (with_token(&server, Some(ROBOT_A)), with_token(&server, Some(ROBOT_B)));
    let mut ca = a.connect().await.unwrap();
    let site = ca.create_site(platform_site("auth", 0.04)).await.unwrap().into_inner();
    assert_eq!(site.created_by, "robot-a");
    let mut cb = b.connect().await.unwrap();
    let stone = cb.register_stone(box_stone(&site.id, "box", 0.015, 0.012, 0.01)).await.unwrap().into_inner();
    assert_eq!(stone.created_by, "robot-b");
    let plan = cb.plan_deposition(fast_plan(&site.id, &stone.id)).await.unwrap().into_inner();
    assert_eq!(plan.created_by, "robot-b");
    let first = ca.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: None }).await.unwrap().into_inner();
    assert_eq!(first.created_by, "robot-a");
    let hm = first.height_map.clone().unwrap();
    let v2 = cb
        .update_structure(pb::UpdateStructureRequest { site_id: site.id.clone(), height_map: Some(hm.clone()), cause: pb::StructureCause::Rescan as i32, expected_version: Some(1) })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(v2.created_by, "robot-b");
    let report = ca
        .report_placement(pb::ReportPlacementRequest {
            site_id: site.id.clone(),
            stone_id: stone.id.clone(),
            plan_id: plan.id.clone(),
            outcome: pb::PlacementOutcome::Placed as i32,
            intended: plan.poses.first().and_then(|p| p.rest_pose),
            structure: Some(hm),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(report.created_by, "robot-a");
    // ... and it is stored: read back by the other client.
    assert_eq!(cb.get_site(pb::GetSiteRequest { site_id: site.id.clone() }).await.unwrap().into_inner().created_by, "robot-a");
    assert_eq!(cb.get_stone(pb::GetStoneRequest { stone_id: stone.id.clone(), summary_only: true }).await.unwrap().into_inner().created_by, "robot-b");
    assert_eq!(ca.get_plan(pb::GetPlanRequest { plan_id: plan.id.clone() }).await.unwrap().into_inner().created_by, "robot-b");
    let v3 = ca.get_structure(pb::GetStructureRequest { site_id: site.id.clone(), version: Some(3) }).await.unwrap().into_inner();
    assert_eq!(v3.created_by, "robot-a", "the placement's rescan is robot-a's");
    let listed = cb.list_placements(pb::ListPlacementsRequest { site_id: site.id.clone(), page_size: 10, page_token: String::new() }).await.unwrap().into_inner();
    assert_eq!(listed.placements[0].created_by, "robot-a");

    // The CLI takes the token from CAIRN_TOKEN.
    let cli = |token: Option<&str>| {
        let mut cmd = Command::new(binary("cairn"));
        cmd.args(["--server", &server.url, "--json", "site", "list"]).env_remove("CAIRN_TOKEN");
        if let Some(t) = token {
            cmd.env("CAIRN_TOKEN", t);
        }
        cmd.output().expect("run cairn")
    };
    let ok = cli(Some(ROBOT_A));
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(String::from_utf8_lossy(&ok.stdout).contains(&site.id));
    let refused = cli(None);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("Unauthenticated"), "{}", String::from_utf8_lossy(&refused.stderr));

    // A file that no longer parses leaves the tokens in force.
    write_tokens(&tokens, "too-short\n");
    server.hangup();
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(list_sites(&b).await.is_ok(), "a bad reload must keep the previous tokens");

    // Revoke robot-b: after SIGHUP its token is refused, robot-a's is not,
    // even on connections opened before the reload.
    write_tokens(&tokens, &format!("{ROBOT_A} robot-a\n"));
    server.hangup();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match cb.list_sites(pb::ListSitesRequest::default()).await {
            Err(e) if e.code() == Code::Unauthenticated => break,
            r => assert!(Instant::now() < deadline, "robot-b still answered 20 s after SIGHUP: {r:?}"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ca.list_sites(pb::ListSitesRequest::default()).await.is_ok());
    assert_eq!(list_sites(&b).await.unwrap_err().code(), Code::Unauthenticated);
    assert_eq!(health(&b).await, serving);
}

#[tokio::test]
async fn reflection_can_be_opened_without_opening_the_planner() {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    write_tokens(&tokens, &format!("{ROBOT_A}\n"));
    let server = TestServer::start_with_args(&dir.path().join("cairn.db"), &["--auth-tokens", tokens.to_str().unwrap(), "--open-reflection"]);
    let mut refl = tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient::new(server.channel().await);
    let list = tonic_reflection::pb::v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(tonic_reflection::pb::v1::server_reflection_request::MessageRequest::ListServices(String::new())),
    };
    let mut stream = refl.server_reflection_info(tokio_stream::iter([list])).await.expect("open reflection").into_inner();
    assert!(stream.message().await.unwrap().is_some());
    assert_eq!(list_sites(&with_token(&server, None)).await.unwrap_err().code(), Code::Unauthenticated);
    // An unnamed token works, named by its digest on what it writes.
    let mut c = with_token(&server, Some(ROBOT_A)).connect().await.unwrap();
    let site = c.create_site(platform_site("unnamed", 0.02)).await.unwrap().into_inner();
    assert!(site.created_by.starts_with("token-") && !ROBOT_A.contains(&site.created_by[6..]), "{}", site.created_by);
}

#[tokio::test]
async fn a_bad_token_file_stops_the_start_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    write_tokens(&tokens, &format!("{ROBOT_A} a\n{ROBOT_A} b\n"));
    let out = Command::new(binary("cairn-server"))
        .args(["--listen", "127.0.0.1:0", "--database"])
        .arg(dir.path().join("cairn.db"))
        .arg("--auth-tokens")
        .arg(&tokens)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 2") && err.contains("--auth-tokens"), "{err}");
    assert!(!err.contains(ROBOT_A), "the error must not print the token: {err}");
    assert!(!dir.path().join("cairn.db").exists(), "nothing is created before the settings are checked");
}

fn https(server: &TestServer) -> String {
    format!("https://localhost:{}", server.port())
}

#[tokio::test]
async fn tls_refuses_plaintext_and_untrusted_clients_and_serves_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let pki = certs::write(dir.path(), "", "Cairn test CA").unwrap();
    let other = certs::write(dir.path(), "other-", "Someone else's CA").unwrap();
    let server = TestServer::start_with_args(
        &dir.path().join("cairn.db"),
        &["--tls-cert", pki.server_cert.to_str().unwrap(), "--tls-key", pki.server_key.to_str().unwrap()],
    );
    // Plaintext to a TLS port: no answer.
    let plain = Connection::new(format!("http://127.0.0.1:{}", server.port()));
    match plain.connect().await {
        Err(_) => {}
        Ok(mut c) => assert!(c.list_sites(pb::ListSitesRequest::default()).await.is_err(), "a plaintext client must not be served"),
    }
    // A CA that did not sign the server's certificate.
    let untrusted = Connection { tls_ca: Some(other.ca.clone()), ..Connection::new(https(&server)) };
    let e = untrusted.connect().await.expect_err("an untrusted server certificate must fail the handshake");
    assert!(format!("{e:#}").to_lowercase().contains("certificate"), "{e:#}");
    // The right CA, by name and by address.
    for addr in [https(&server), format!("https://127.0.0.1:{}", server.port())] {
        let good = Connection { tls_ca: Some(pki.ca.clone()), ..Connection::new(addr.clone()) };
        let mut c = good.connect().await.unwrap_or_else(|e| panic!("{addr}: {e:#}"));
        c.list_sites(pb::ListSitesRequest::default()).await.unwrap();
    }
    // The CLI with --tls-ca.
    let out = Command::new(binary("cairn"))
        .args(["--server", &https(&server), "--tls-ca", pki.ca.to_str().unwrap(), "--json", "site", "list"])
        .env_remove("CAIRN_TOKEN")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // TLS flags with an http:// address are a mistake, said so.
    let e = Connection { tls_ca: Some(pki.ca.clone()), ..Connection::new(&server.url) }.connect().await.unwrap_err();
    assert!(e.to_string().contains("https://"), "{e}");
}

#[tokio::test]
async fn mutual_tls_refuses_a_client_without_a_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let pki = certs::write(dir.path(), "", "Cairn test CA").unwrap();
    let other = certs::write(dir.path(), "other-", "Someone else's CA").unwrap();
    let server = TestServer::start_with_args(
        &dir.path().join("cairn.db"),
        &[
            "--tls-cert",
            pki.server_cert.to_str().unwrap(),
            "--tls-key",
            pki.server_key.to_str().unwrap(),
            "--tls-client-ca",
            pki.ca.to_str().unwrap(),
        ],
    );
    let base = Connection { tls_ca: Some(pki.ca.clone()), ..Connection::new(https(&server)) };
    // Without a certificate, and with one from another CA: refused (at the
    // handshake or at the first call, as TLS 1.3 allows).
    for (what, cert, key) in [("no certificate", None, None), ("another CA's certificate", Some(other.client_cert.clone()), Some(other.client_key.clone()))] {
        let conn = Connection { client_cert: cert, client_key: key, ..base.clone() };
        match conn.connect().await {
            Err(_) => {}
            Ok(mut c) => assert!(c.list_sites(pb::ListSitesRequest::default()).await.is_err(), "{what}: must be refused"),
        }
    }
    let with_cert = Connection { client_cert: Some(pki.client_cert.clone()), client_key: Some(pki.client_key.clone()), ..base.clone() };
    let mut c = with_cert.connect().await.unwrap();
    c.list_sites(pb::ListSitesRequest::default()).await.unwrap();
    let out = Command::new(binary("cairn"))
        .args(["--server", &https(&server), "--tls-ca", pki.ca.to_str().unwrap()])
        .args(["--client-cert", pki.client_cert.to_str().unwrap(), "--client-key", pki.client_key.to_str().unwrap(), "--json", "site", "list"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[tokio::test]
async fn bad_tls_files_stop_the_start_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let pki = certs::write(dir.path(), "", "Cairn test CA").unwrap();
    let missing = dir.path().join("nope.pem");
    for (args, flag) in [
        (vec!["--tls-cert", missing.to_str().unwrap(), "--tls-key", pki.server_key.to_str().unwrap()], "--tls-cert"),
        (vec!["--tls-cert", pki.server_cert.to_str().unwrap(), "--tls-key", pki.server_cert.to_str().unwrap()], "--tls-key"),
        (vec!["--tls-cert", pki.server_cert.to_str().unwrap()], "--tls-key"),
    ] {
        let out = Command::new(binary("cairn-server")).args(["--listen", "127.0.0.1:0", "--database"]).arg(dir.path().join("x.db")).args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(flag), "{args:?}: {err}");
    }
}
