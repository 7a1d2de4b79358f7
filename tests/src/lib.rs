//! Support for the end-to-end tests: start the real `cairn-server` binary
//! on a free port with a temporary database, talk to it with the real
//! client library, stop and restart it.
//!
//! The binaries are found next to the test executable (`target/<profile>/`);
//! the README's test command builds them first (`cargo build --bins`).
//!
//! The backend: SQLite files by default; with `CAIRN_TEST_BACKEND=postgres`
//! every server gets its own database on the PostgreSQL cluster at
//! `CAIRN_TEST_POSTGRES` (a `postgres://` URL; `tests/run.sh` starts a
//! throwaway one), so the same suite runs on both.

#![warn(missing_docs)]

pub mod certs;

use cairn_proto::v1 as pb;
use cairn_proto::v1::planner_client::PlannerClient;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

/// Path of a workspace binary built beside the tests.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe.parent().and_then(Path::parent).expect("target directory");
    let p = dir.join(name);
    assert!(p.exists(), "{} is missing: build the binaries first (cargo build --workspace --bins)", p.display());
    p
}

/// A running `cairn-server` process with its own database.
#[derive(Debug)]
pub struct TestServer {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    /// The database file (on PostgreSQL, the key its database is named
    /// after, so that a restart on the same path finds the same state).
    pub database: PathBuf,
    /// What `--database` was: the file, or the PostgreSQL URL.
    pub database_url: String,
    _dir: Option<tempfile::TempDir>,
}

impl TestServer {
    /// Starts a server on a free port with a fresh temporary database.
    pub fn start() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = dir.path().join("cairn.db");
        let mut s = Self::start_on(&db);
        s._dir = Some(dir);
        s
    }

    /// Starts a server on a free port over the database file `db`.
    pub fn start_on(db: &Path) -> Self {
        Self::start_with_args(db, &[])
    }

    /// Starts a server with extra flags.
    pub fn start_with_args(db: &Path, extra: &[&str]) -> Self {
        let database_url = if std::env::var("CAIRN_TEST_BACKEND").as_deref() == Ok("postgres") {
            postgres_database(&format!("t_{:016x}", path_key(db)))
        } else {
            db.display().to_string()
        };
        Self::start_with_database(db, &database_url, extra)
    }

    /// Starts a server on `--database database_url` with extra flags.
    pub fn start_with_database(db: &Path, database_url: &str, extra: &[&str]) -> Self {
        let mut child = Command::new(binary("cairn-server"))
            .args(["--listen", "127.0.0.1:0", "--log-json", "--log", "info", "--database", database_url])
            .args(extra)
            .env_remove("CAIRN_LISTEN")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn cairn-server");
        let stderr = child.stderr.take().expect("stderr");
        let (tx, rx) = std::sync::mpsc::channel();
        // Read the log until the server says where it listens; keep
        // draining afterwards so the pipe never fills.
        std::thread::spawn(move || {
            let mut tx = Some(tx);
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(t) = &tx
                    && let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
                    && v["fields"]["message"] == "cairn-server listening"
                {
                    let addr = v["fields"]["addr"].as_str().unwrap_or_default().to_string();
                    let _ = t.send(addr);
                    tx = None;
                }
                if std::env::var_os("CAIRN_TEST_SERVER_LOG").is_some() {
                    eprintln!("[server] {line}");
                }
            }
        });
        let addr = rx.recv_timeout(Duration::from_secs(30)).expect("cairn-server did not start listening within 30 s");
        Self { child, url: format!("http://{addr}"), database: db.to_path_buf(), database_url: database_url.to_string(), _dir: None }
    }

    /// A connected client.
    pub async fn client(&self) -> PlannerClient<cairn_client::Conn> {
        cairn_client::connect(&self.url).await.expect("connect")
    }

    /// A raw channel, for health and reflection clients.
    pub async fn channel(&self) -> Channel {
        Channel::from_shared(self.url.clone()).expect("url").connect().await.expect("connect")
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.url.rsplit(':').next().and_then(|p| p.parse().ok()).expect("port in the url")
    }

    /// Sends SIGHUP (reload the token file).
    pub fn hangup(&self) {
        let ok = Command::new("kill").args(["-HUP", &self.child.id().to_string()]).status().expect("run kill").success();
        assert!(ok, "kill -HUP failed");
    }

    /// Sends SIGTERM and waits for a clean exit; returns the exit status.
    /// Async, so the test's runtime keeps serving its client connections
    /// (which must answer the server's GOAWAY) meanwhile.
    pub async fn stop(mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                return status;
            }
            assert!(Instant::now() < deadline, "cairn-server did not exit within 20 s of SIGTERM");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Keeps the temporary directory alive past a stop, for a restart on
    /// the same database.
    pub fn take_dir(&mut self) -> Option<tempfile::TempDir> {
        self._dir.take()
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A free local port (bound, then released).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// GET /metrics over plain HTTP/1.1.
pub fn scrape(port: u16) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    assert!(out.starts_with("HTTP/1.1 200"), "{out}");
    out
}

/// The value of the first sample whose line starts with `name{` and
/// contains every label in `labels`.
pub fn sample(text: &str, name: &str, labels: &[&str]) -> Option<f64> {
    text.lines()
        .filter(|l| l.starts_with(&format!("{name}{{")) || l.starts_with(&format!("{name} ")))
        .find(|l| labels.iter().all(|p| l.contains(p)))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
}

fn path_key(p: &Path) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    p.hash(&mut h);
    h.finish()
}

/// The PostgreSQL cluster of the tests: `CAIRN_TEST_POSTGRES`, which
/// `tests/run.sh` (the README's test command) sets.
pub fn postgres_cluster() -> String {
    std::env::var("CAIRN_TEST_POSTGRES").unwrap_or_else(|_| {
        panic!("CAIRN_TEST_POSTGRES is not set: run the tests with tests/run.sh, which starts a throwaway PostgreSQL (tests/postgres.sh), or set it to a postgres:// URL of a cluster where the tests may create databases")
    })
}

/// The URL of database `name` on the test cluster, created if it does not
/// exist yet.
pub fn postgres_database(name: &str) -> String {
    let cluster = postgres_cluster();
    let exists = Command::new("psql")
        .args([&cluster, "-tAc", &format!("SELECT 1 FROM pg_database WHERE datname = '{name}'")])
        .output()
        .expect("run psql (Debian's postgresql-client)");
    assert!(exists.status.success(), "psql {cluster}: {}", String::from_utf8_lossy(&exists.stderr));
    if String::from_utf8_lossy(&exists.stdout).trim() != "1" {
        let out = Command::new("psql").args([&cluster, "-c", &format!("CREATE DATABASE {name}")]).output().expect("run psql");
        assert!(out.status.success(), "CREATE DATABASE {name}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let base = cluster.rsplit_once('/').map_or(cluster.as_str(), |(b, _)| b);
    format!("{base}/{name}")
}

/// A small sloped site: `n x n` cells of 1 cm, start at the low corner,
/// target a 3 x 3 cell patch at the high corner.
pub fn small_site_request(name: &str, n: u32) -> pb::CreateSiteRequest {
    let cell = 0.01;
    let heights = (0..n * n).map(|i| ((i % n) as f64) * cell * 0.1).collect();
    let hi = (n - 2) as f64 * cell;
    pb::CreateSiteRequest {
        name: name.into(),
        height_map: Some(pb::HeightMap { nx: n, ny: n, cell, origin_x: 0.0, origin_y: 0.0, heights }),
        robot: Some(small_robot()),
        start: Some(pb::Pose2D { x: 2.0 * cell, y: 2.0 * cell, yaw: 0.0 }),
        target: Some(pb::TargetArea {
            area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                vertices: vec![
                    pb::Vec2 { x: hi - 0.015, y: hi - 0.015 },
                    pb::Vec2 { x: hi + 0.005, y: hi - 0.015 },
                    pb::Vec2 { x: hi + 0.005, y: hi + 0.005 },
                    pb::Vec2 { x: hi - 0.015, y: hi + 0.005 },
                ],
            })),
        }),
        parameters: None,
    }
}

/// A 3 x 2 cm robot, small enough to stand on [`small_site_request`]'s
/// map (the default rover is 24 cm long): CreateSite refuses a start the
/// robot cannot stand at.
pub fn small_robot() -> pb::RobotModel {
    pb::RobotModel {
        length: 0.03,
        width: 0.02,
        wheel_contacts: [(0.01, 0.008), (0.01, -0.008), (-0.01, 0.008), (-0.01, -0.008)].iter().map(|&(x, y)| pb::Vec2 { x, y }).collect(),
        ground_clearance: 0.003,
        max_pitch: 0.3,
        max_roll: 0.25,
        max_step_height: 0.005,
        mass: 0.2,
        ..Default::default()
    }
}

/// 80 x 30 cells of 1 cm: ground at 0, a platform `step` high for
/// x >= 0.45 m; the robot starts at (0.12, 0.15), the target is a 6 x 10 cm
/// patch on the platform.
pub fn platform_site(name: &str, step: f64) -> pb::CreateSiteRequest {
    let (nx, ny, cell) = (80u32, 30u32, 0.01);
    let heights = (0..nx * ny).map(|i| if (i % nx) as f64 * cell >= 0.45 { step } else { 0.0 }).collect();
    pb::CreateSiteRequest {
        name: name.into(),
        height_map: Some(pb::HeightMap { nx, ny, cell, origin_x: 0.0, origin_y: 0.0, heights }),
        robot: None,
        start: Some(pb::Pose2D { x: 0.12, y: 0.15, yaw: 0.0 }),
        target: Some(pb::TargetArea {
            area: Some(pb::target_area::Area::Polygon(pb::Polygon {
                vertices: vec![pb::Vec2 { x: 0.50, y: 0.10 }, pb::Vec2 { x: 0.56, y: 0.10 }, pb::Vec2 { x: 0.56, y: 0.20 }, pb::Vec2 { x: 0.50, y: 0.20 }],
            })),
        }),
        parameters: None,
    }
}

/// A RegisterStone request for a box of half extents (m).
pub fn box_stone(site_id: &str, name: &str, hx: f64, hy: f64, hz: f64) -> pb::RegisterStoneRequest {
    pb::RegisterStoneRequest {
        site_id: site_id.into(),
        name: name.into(),
        shape: Some(pb::register_stone_request::Shape::Mesh(box_mesh(hx, hy, hz))),
        density: None,
        seed: 0,
        mesh_samples: None,
    }
}

/// A closed box mesh of half extents (m), outward winding, as a message.
pub fn box_mesh(hx: f64, hy: f64, hz: f64) -> pb::Mesh {
    let mut vertices = Vec::new();
    for i in 0..8 {
        vertices.extend([
            if i & 1 == 0 { -hx } else { hx },
            if i & 2 == 0 { -hy } else { hy },
            if i & 4 == 0 { -hz } else { hz },
        ]);
    }
    let triangles = vec![0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4, 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6, 1, 3, 5, 3, 7, 5];
    pb::Mesh { vertices, triangles }
}

/// The workspace's shipped data folder.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data")
}
