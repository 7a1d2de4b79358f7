//! The store: sites, structure versions, stones, plans and placement
//! reports, on SQLite (one machine, the default) or PostgreSQL (several
//! planner replicas sharing one state), chosen by `--database`
//! ([`Location`]).
//!
//! Everything the service persists goes through [`Store`]. Values are
//! stored as their `cairn.v1` protobuf encoding beside the columns that
//! queries filter and order by, so a client gets back exactly what it sent.
//! Both backends run the same SQL (`$N` parameters, which SQLite reads
//! too); only the schema's types differ (`migrations/sqlite`,
//! `migrations/postgres`).
//!
//! Durability: SQLite runs a WAL journal with `synchronous = FULL`;
//! PostgreSQL commits are durable by its defaults (`synchronous_commit =
//! on`). A write that returned has reached the disk before the RPC is
//! acknowledged.
//!
//! Atomicity of each check-then-write (expected versions, idempotency
//! keys, placement sequences, a stone placed once) comes from the
//! database, not from this process: every write that touches a site's
//! versions or placements first locks the site's row (`SELECT ... FOR
//! UPDATE` on PostgreSQL), so concurrent writers to one site, in this
//! process or another replica, run one after another, and the unique keys
//! stand behind that. SQLite has one writer at a time anyway; its writes
//! also take one lock in this process, so they queue here rather than on
//! SQLite's busy timeout.

use cairn_proto::v1 as pb;
use prost::Message;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;
use tokio::sync::Mutex;

/// Where the state lives: `--database` as a SQLite file (`cairn.db`,
/// `sqlite://cairn.db`) or a PostgreSQL URL (`postgres://user@host/db`).
#[derive(Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file, created if missing.
    Sqlite(PathBuf),
    /// A PostgreSQL connection URL.
    Postgres(String),
}

impl FromStr for Location {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let s = s.trim();
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            PgConnectOptions::from_str(s).map_err(|e| format!("not a PostgreSQL URL: {e}"))?;
            return Ok(Self::Postgres(s.to_string()));
        }
        let path = s.strip_prefix("sqlite://").or_else(|| s.strip_prefix("sqlite:")).unwrap_or(s);
        if path.is_empty() {
            return Err("give a SQLite file (cairn.db) or a postgres:// URL".into());
        }
        if path.contains("://") {
            return Err(format!("'{s}': only sqlite:// and postgres:// databases are supported"));
        }
        Ok(Self::Sqlite(PathBuf::from(path)))
    }
}

impl From<PathBuf> for Location {
    fn from(p: PathBuf) -> Self {
        Self::Sqlite(p)
    }
}

impl std::fmt::Display for Location {
    /// The file, or the URL with any password hidden.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sqlite(p) => write!(f, "{}", p.display()),
            Self::Postgres(url) => match (url.find("://"), url.rfind('@')) {
                (Some(i), Some(at)) if at > i + 3 && url[i + 3..at].contains(':') => {
                    let user_end = i + 3 + url[i + 3..at].find(':').unwrap_or(0);
                    write!(f, "{}:***{}", &url[..user_end], &url[at..])
                }
                _ => f.write_str(url),
            },
        }
    }
}

impl std::fmt::Debug for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Location({self})")
    }
}

/// What can go wrong in the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The named thing does not exist.
    #[error("{0} not found")]
    NotFound(String),
    /// A precondition the caller stated does not hold (stale version).
    #[error("{0}")]
    Conflict(String),
    /// The database cannot be reached now (connection refused or lost, no
    /// free connection in time); retrying later may work.
    #[error("the database is unavailable: {0}")]
    Unavailable(sqlx::Error),
    /// The database failed; the detail is logged, never shown to clients.
    #[error("database error: {0}")]
    Database(sqlx::Error),
    /// A stored value no longer decodes.
    #[error("corrupt stored value: {0}")]
    Corrupt(#[from] prost::DecodeError),
    /// Migrations failed at start.
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The database's schema is newer than this server's migrations.
    #[error("the database's schema has migration {0}, which this cairn-server does not know: it was written by a newer version; upgrade cairn-server (or use another database)")]
    NewerSchema(i64),
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        if is_unavailable(&e) { Self::Unavailable(e) } else { Self::Database(e) }
    }
}

/// Whether an error means the database could not be reached, rather than
/// that it refused the statement: the connection failed or dropped, the
/// pool had no connection in time, or the server is shutting down or not
/// accepting connections (PostgreSQL SQLSTATE classes 08 and 57P).
fn is_unavailable(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::Tls(_) | sqlx::Error::WorkerCrashed => true,
        sqlx::Error::Database(d) => d.code().is_some_and(|c| c.starts_with("08") || c.starts_with("57P")),
        _ => false,
    }
}

type Result<T> = std::result::Result<T, StoreError>;

/// The connection pool of one backend.
#[derive(Debug)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Runs `$body` with `$p` bound to the backend's pool: the same code,
/// compiled once for each backend's types.
macro_rules! on_pool {
    ($pool:expr, $p:ident => $body:expr) => {
        match $pool {
            Pool::Sqlite($p) => $body,
            Pool::Postgres($p) => $body,
        }
    };
}

/// Reads a site's latest structure version and, on PostgreSQL, locks its
/// row until the transaction ends; NOT_FOUND for an unknown site.
macro_rules! lock_site {
    ($self:expr, $tx:expr, $site_id:expr) => {{
        let v: Option<i64> = sqlx::query_scalar($self.lock_sql).bind($site_id).fetch_optional(&mut *$tx).await?;
        v.map(|v| v as u64).ok_or_else(|| StoreError::NotFound(format!("site '{}'", $site_id)))?
    }};
}

/// The persistent state of every site.
#[derive(Debug)]
pub struct Store {
    pool: Pool,
    /// SQLite only: writes queue here (one writer at a time).
    write: Option<Mutex<()>>,
    lock_sql: &'static str,
}

fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

/// A new time-ordered id with a readable prefix, e.g. `site-0190...`.
pub fn new_id(prefix: &str) -> String {
    format!("{prefix}-{}", uuid::Uuid::now_v7().simple())
}

fn decode<M: Message + Default>(bytes: &[u8]) -> Result<M> {
    Ok(M::decode(bytes)?)
}

/// A `sites` row, in [`SITE_COLUMNS`] order.
type SiteRow = (String, String, i64, i64, i64, f64, f64, f64, Vec<u8>, Vec<u8>, Vec<u8>, Vec<u8>, i64, String);
const SITE_COLUMNS: &str = "id, name, created_at_ms, nx, ny, cell, origin_x, origin_y, robot, start, target, parameters, structure_version, created_by";

/// A `structures` row, in [`STRUCTURE_COLUMNS`] order.
type StructureRow = (String, i64, i64, String, i64, Vec<u8>, String);
const STRUCTURE_COLUMNS: &str = "site_id, version, cause, placement_id, created_at_ms, height_map, created_by";

fn site_from_row(r: SiteRow) -> Result<pb::Site> {
    let (id, name, created_at_unix_ms, nx, ny, cell, origin_x, origin_y, robot, start, target, parameters, version, created_by) = r;
    Ok(pb::Site {
        id,
        name,
        robot: Some(decode(&robot)?),
        start: Some(decode(&start)?),
        target: Some(decode(&target)?),
        parameters: Some(decode(&parameters)?),
        structure_version: version as u64,
        created_at_unix_ms,
        nx: nx as u32,
        ny: ny as u32,
        cell,
        origin_x,
        origin_y,
        created_by,
    })
}

fn structure_from_row(r: StructureRow) -> Result<pb::Structure> {
    let (site_id, version, cause, placement_id, created_at_unix_ms, height_map, created_by) = r;
    Ok(pb::Structure { site_id, version: version as u64, height_map: Some(decode(&height_map)?), cause: cause as i32, placement_id, created_at_unix_ms, created_by })
}

fn stone_from_row((bytes, placed): (Vec<u8>, i64)) -> Result<pb::Stone> {
    let mut s: pb::Stone = decode(&bytes)?;
    s.placed = placed != 0;
    Ok(s)
}

fn check_expected(latest: u64, expected: Option<u64>) -> Result<()> {
    match expected {
        Some(e) if e != latest => Err(StoreError::Conflict(format!("structure version {e} is stale: the latest version is {latest}"))),
        _ => Ok(()),
    }
}

/// The newest migration a database has applied that `migrator` does not
/// know, if any.
fn unknown_migration(applied: &[i64], migrator: &sqlx::migrate::Migrator) -> Option<i64> {
    applied.iter().copied().filter(|v| !migrator.iter().any(|m| m.version == *v)).max()
}

static SQLITE_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/sqlite");
static POSTGRES_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");

impl Store {
    /// Opens the database (creating a SQLite file if needed) and applies
    /// the migrations. A database whose schema is newer than this
    /// server's is refused ([`StoreError::NewerSchema`]).
    pub async fn open(location: &Location) -> Result<Self> {
        match location {
            Location::Sqlite(path) => {
                let opts = SqliteConnectOptions::new()
                    .filename(path)
                    .create_if_missing(true)
                    .journal_mode(SqliteJournalMode::Wal)
                    .synchronous(SqliteSynchronous::Full)
                    .foreign_keys(true)
                    .busy_timeout(Duration::from_secs(10));
                let pool = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await?;
                let store = Self { pool: Pool::Sqlite(pool), write: Some(Mutex::new(())), lock_sql: "SELECT structure_version FROM sites WHERE id = $1" };
                store.migrate().await?;
                Ok(store)
            }
            Location::Postgres(url) => {
                let opts = PgConnectOptions::from_str(url)?.application_name("cairn-server");
                let pool = PgPoolOptions::new()
                    .max_connections(16)
                    // A request waits at most this long for a connection
                    // (UNAVAILABLE after), so an outage fails fast.
                    .acquire_timeout(Duration::from_secs(5))
                    .connect_with(opts)
                    .await?;
                let store = Self { pool: Pool::Postgres(pool), write: None, lock_sql: "SELECT structure_version FROM sites WHERE id = $1 FOR UPDATE" };
                store.migrate().await?;
                Ok(store)
            }
        }
    }

    /// Applies the backend's migrations, after checking that the database
    /// has none this server does not know.
    async fn migrate(&self) -> Result<()> {
        on_pool!(&self.pool, p => {
            let migrator = match &self.pool { Pool::Sqlite(_) => &SQLITE_MIGRATIONS, Pool::Postgres(_) => &POSTGRES_MIGRATIONS };
            let table: Option<String> = match &self.pool {
                Pool::Sqlite(_) => sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'").fetch_optional(p).await?,
                Pool::Postgres(_) => sqlx::query_scalar("SELECT to_regclass('_sqlx_migrations')::text").fetch_one(p).await?,
            };
            if table.is_some() {
                let applied: Vec<i64> = sqlx::query_scalar("SELECT version FROM _sqlx_migrations").fetch_all(p).await?;
                if let Some(v) = unknown_migration(&applied, migrator) {
                    return Err(StoreError::NewerSchema(v));
                }
            }
            migrator.run(p).await?;
            Ok(())
        })
    }

    /// Which backend: `"sqlite"` or `"postgres"`.
    pub fn backend(&self) -> &'static str {
        match self.pool {
            Pool::Sqlite(_) => "sqlite",
            Pool::Postgres(_) => "postgres",
        }
    }

    /// One round trip to the database (for the health status).
    pub async fn ping(&self) -> Result<()> {
        on_pool!(&self.pool, p => {
            let _: i64 = sqlx::query_scalar("SELECT CAST(1 AS BIGINT)").fetch_one(p).await?;
            Ok(())
        })
    }

    /// Closes every connection (checkpointing SQLite's WAL).
    pub async fn close(&self) {
        on_pool!(&self.pool, p => p.close().await)
    }

    async fn write_lock(&self) -> Option<tokio::sync::MutexGuard<'_, ()>> {
        match &self.write {
            Some(m) => Some(m.lock().await),
            None => None,
        }
    }

    /// Stores a new site with its first structure version, both written by
    /// `by`. `site.id`, `site.created_at_unix_ms` and `site.created_by`
    /// are filled in.
    pub async fn create_site(&self, mut site: pb::Site, height_map: &pb::HeightMap, by: &str) -> Result<pb::Site> {
        let _timer = OpTimer::start("create_site");
        site.id = new_id("site");
        site.created_by = by.to_string();
        site.created_at_unix_ms = now_ms();
        site.structure_version = 1;
        let _w = self.write_lock().await;
        on_pool!(&self.pool, p => {
            let mut tx = p.begin().await?;
            sqlx::query(
                "INSERT INTO sites (id, name, created_at_ms, nx, ny, cell, origin_x, origin_y, robot, start, target, parameters, structure_version, created_by) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, 1, $13)",
            )
            .bind(&site.id)
            .bind(&site.name)
            .bind(site.created_at_unix_ms)
            .bind(site.nx as i64)
            .bind(site.ny as i64)
            .bind(site.cell)
            .bind(site.origin_x)
            .bind(site.origin_y)
            .bind(site.robot.as_ref().map(Message::encode_to_vec).unwrap_or_default())
            .bind(site.start.as_ref().map(Message::encode_to_vec).unwrap_or_default())
            .bind(site.target.as_ref().map(Message::encode_to_vec).unwrap_or_default())
            .bind(site.parameters.as_ref().map(Message::encode_to_vec).unwrap_or_default())
            .bind(by)
            .execute(&mut *tx)
            .await?;
            sqlx::query(INSERT_STRUCTURE)
                .bind(&site.id)
                .bind(1i64)
                .bind(pb::StructureCause::InitialScan as i32 as i64)
                .bind("")
                .bind(site.created_at_unix_ms)
                .bind(height_map.encode_to_vec())
                .bind(by)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
        });
        Ok(site)
    }

    /// One site.
    pub async fn get_site(&self, id: &str) -> Result<pb::Site> {
        let _timer = OpTimer::start("get_site");
        let sql = format!("SELECT {SITE_COLUMNS} FROM sites WHERE id = $1");
        let row: Option<SiteRow> = on_pool!(&self.pool, p => sqlx::query_as(&sql).bind(id).fetch_optional(p).await?);
        site_from_row(row.ok_or_else(|| StoreError::NotFound(format!("site '{id}'")))?)
    }

    /// Sites in creation order after `after` (an id), at most `limit`.
    pub async fn list_sites(&self, after: &str, limit: u32) -> Result<Vec<pb::Site>> {
        let _timer = OpTimer::start("list_sites");
        let sql = format!("SELECT {SITE_COLUMNS} FROM sites WHERE id > $1 ORDER BY id LIMIT $2");
        let rows: Vec<SiteRow> = on_pool!(&self.pool, p => sqlx::query_as(&sql).bind(after).bind(limit as i64).fetch_all(p).await?);
        rows.into_iter().map(site_from_row).collect()
    }

    /// Deletes a site and everything recorded for it.
    pub async fn delete_site(&self, id: &str) -> Result<()> {
        let _timer = OpTimer::start("delete_site");
        let _w = self.write_lock().await;
        let n = on_pool!(&self.pool, p => sqlx::query("DELETE FROM sites WHERE id = $1").bind(id).execute(p).await?.rows_affected());
        if n == 0 {
            return Err(StoreError::NotFound(format!("site '{id}'")));
        }
        Ok(())
    }

    /// Appends a structure version written by `by`. With `expected`, it
    /// applies only when the latest version is that one.
    pub async fn add_structure(
        &self,
        site_id: &str,
        height_map: &pb::HeightMap,
        cause: pb::StructureCause,
        expected: Option<u64>,
        by: &str,
    ) -> Result<pb::Structure> {
        let _timer = OpTimer::start("add_structure");
        let _w = self.write_lock().await;
        let at = now_ms();
        let version = on_pool!(&self.pool, p => {
            let mut tx = p.begin().await?;
            let latest = lock_site!(self, tx, site_id);
            check_expected(latest, expected)?;
            let version = latest + 1;
            sqlx::query(INSERT_STRUCTURE)
                .bind(site_id)
                .bind(version as i64)
                .bind(cause as i32 as i64)
                .bind("")
                .bind(at)
                .bind(height_map.encode_to_vec())
                .bind(by)
                .execute(&mut *tx)
                .await?;
            sqlx::query("UPDATE sites SET structure_version = $1 WHERE id = $2").bind(version as i64).bind(site_id).execute(&mut *tx).await?;
            tx.commit().await?;
            version
        });
        Ok(pb::Structure {
            site_id: site_id.to_string(),
            version,
            height_map: Some(height_map.clone()),
            cause: cause as i32,
            placement_id: String::new(),
            created_at_unix_ms: at,
            created_by: by.to_string(),
        })
    }

    /// One structure version, or the latest.
    pub async fn get_structure(&self, site_id: &str, version: Option<u64>) -> Result<pb::Structure> {
        let _timer = OpTimer::start("get_structure");
        let row: Option<StructureRow> = match version {
            Some(v) => {
                let sql = format!("SELECT {STRUCTURE_COLUMNS} FROM structures WHERE site_id = $1 AND version = $2");
                on_pool!(&self.pool, p => sqlx::query_as(&sql).bind(site_id).bind(v as i64).fetch_optional(p).await?)
            }
            None => {
                let sql = format!("SELECT {STRUCTURE_COLUMNS} FROM structures WHERE site_id = $1 ORDER BY version DESC LIMIT 1");
                on_pool!(&self.pool, p => sqlx::query_as(&sql).bind(site_id).fetch_optional(p).await?)
            }
        };
        let Some(row) = row else {
            // Tell an unknown site from an unknown version.
            self.get_site(site_id).await?;
            return Err(StoreError::NotFound(format!("structure version {} of site '{site_id}'", version.unwrap_or_default())));
        };
        structure_from_row(row)
    }

    /// Stores a stone registered by `by`; `id`, `created_at_unix_ms` and
    /// `created_by` are filled in.
    pub async fn insert_stone(&self, mut stone: pb::Stone, by: &str) -> Result<pb::Stone> {
        let _timer = OpTimer::start("insert_stone");
        stone.id = new_id("stone");
        stone.created_by = by.to_string();
        stone.created_at_unix_ms = now_ms();
        stone.placed = false;
        let _w = self.write_lock().await;
        let n = on_pool!(&self.pool, p => sqlx::query(
            "INSERT INTO stones (id, site_id, created_at_ms, volume, mass, placed, stone, created_by) \
             SELECT $1, id, $2, $3, $4, 0, $5, $6 FROM sites WHERE id = $7",
        )
        .bind(&stone.id)
        .bind(stone.created_at_unix_ms)
        .bind(stone.volume)
        .bind(stone.mass)
        .bind(stone.encode_to_vec())
        .bind(by)
        .bind(&stone.site_id)
        .execute(p)
        .await?
        .rows_affected());
        if n == 0 {
            return Err(StoreError::NotFound(format!("site '{}'", stone.site_id)));
        }
        Ok(stone)
    }

    /// One stone.
    pub async fn get_stone(&self, id: &str) -> Result<pb::Stone> {
        let _timer = OpTimer::start("get_stone");
        let row: Option<(Vec<u8>, i64)> = on_pool!(&self.pool, p => sqlx::query_as("SELECT stone, placed FROM stones WHERE id = $1").bind(id).fetch_optional(p).await?);
        stone_from_row(row.ok_or_else(|| StoreError::NotFound(format!("stone '{id}'")))?)
    }

    /// A site's stones in registration order after `after`, at most `limit`.
    pub async fn list_stones(&self, site_id: &str, after: &str, limit: u32, unplaced_only: bool) -> Result<Vec<pb::Stone>> {
        let _timer = OpTimer::start("list_stones");
        self.get_site(site_id).await?;
        let rows: Vec<(Vec<u8>, i64)> = on_pool!(&self.pool, p => sqlx::query_as(
            "SELECT stone, placed FROM stones WHERE site_id = $1 AND id > $2 AND ($3 = 0 OR placed = 0) ORDER BY id LIMIT $4",
        )
        .bind(site_id)
        .bind(after)
        .bind(unplaced_only as i64)
        .bind(limit as i64)
        .fetch_all(p)
        .await?);
        rows.into_iter().map(stone_from_row).collect()
    }

    /// Mean volume of a site's registered stones, if it has any.
    pub async fn mean_stone_volume(&self, site_id: &str) -> Result<Option<f64>> {
        let _timer = OpTimer::start("mean_stone_volume");
        Ok(on_pool!(&self.pool, p => sqlx::query_scalar("SELECT AVG(volume) FROM stones WHERE site_id = $1").bind(site_id).fetch_one(p).await?))
    }

    /// Stores a plan made for `by` with the request that produced it;
    /// `plan.id`, `plan.created_at_unix_ms` and `plan.created_by` are
    /// filled in.
    pub async fn insert_plan(&self, mut plan: pb::DepositionPlan, request: &pb::PlanDepositionRequest, by: &str) -> Result<pb::DepositionPlan> {
        let _timer = OpTimer::start("insert_plan");
        plan.id = new_id("plan");
        plan.created_by = by.to_string();
        plan.created_at_unix_ms = now_ms();
        let _w = self.write_lock().await;
        on_pool!(&self.pool, p => sqlx::query("INSERT INTO plans (id, site_id, structure_version, stone_id, created_at_ms, request, plan, created_by) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)")
            .bind(&plan.id)
            .bind(&plan.site_id)
            .bind(plan.structure_version as i64)
            .bind(&plan.stone_id)
            .bind(plan.created_at_unix_ms)
            .bind(request.encode_to_vec())
            .bind(plan.encode_to_vec())
            .bind(by)
            .execute(p)
            .await
            .map(|_| ())?);
        Ok(plan)
    }

    /// One stored plan.
    pub async fn get_plan(&self, id: &str) -> Result<pb::DepositionPlan> {
        let _timer = OpTimer::start("get_plan");
        let bytes: Option<Vec<u8>> = on_pool!(&self.pool, p => sqlx::query_scalar("SELECT plan FROM plans WHERE id = $1").bind(id).fetch_optional(p).await?);
        decode(&bytes.ok_or_else(|| StoreError::NotFound(format!("plan '{id}'")))?)
    }

    /// Records a placement report by `by`, and the rescan it carries as a
    /// new structure version, in one transaction. A report whose non-empty
    /// `request_id` was seen before returns the first report unchanged.
    pub async fn report_placement(
        &self,
        mut report: pb::PlacementReport,
        structure: Option<&pb::HeightMap>,
        expected: Option<u64>,
        by: &str,
    ) -> Result<pb::PlacementReport> {
        let _timer = OpTimer::start("report_placement");
        let _w = self.write_lock().await;
        on_pool!(&self.pool, p => {
            let mut tx = p.begin().await?;
            // The site's row first: concurrent reports to one site (from
            // any replica) wait here, so each sees the one before it.
            let latest = lock_site!(self, tx, &report.site_id);
            if !report.request_id.is_empty() {
                let seen: Option<Vec<u8>> = sqlx::query_scalar("SELECT report FROM placements WHERE site_id = $1 AND request_id = $2")
                    .bind(&report.site_id)
                    .bind(&report.request_id)
                    .fetch_optional(&mut *tx)
                    .await?;
                if let Some(bytes) = seen {
                    return decode(&bytes);
                }
            }
            check_expected(latest, expected)?;
            let stone_site: Option<(String, i64)> = sqlx::query_as("SELECT site_id, placed FROM stones WHERE id = $1")
                .bind(&report.stone_id)
                .fetch_optional(&mut *tx)
                .await?;
            match stone_site {
                None => return Err(StoreError::NotFound(format!("stone '{}'", report.stone_id))),
                Some((site, _)) if site != report.site_id => {
                    return Err(StoreError::NotFound(format!("stone '{}' in site '{}'", report.stone_id, report.site_id)));
                }
                Some((_, placed)) if placed != 0 && report.outcome == pb::PlacementOutcome::Placed as i32 => {
                    return Err(StoreError::Conflict(format!("stone '{}' was already placed", report.stone_id)));
                }
                Some(_) => {}
            }
            if !report.plan_id.is_empty() {
                let plan_site: Option<String> = sqlx::query_scalar("SELECT site_id FROM plans WHERE id = $1").bind(&report.plan_id).fetch_optional(&mut *tx).await?;
                if plan_site.as_deref() != Some(report.site_id.as_str()) {
                    return Err(StoreError::NotFound(format!("plan '{}' in site '{}'", report.plan_id, report.site_id)));
                }
            }
            let sequence: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(sequence), 0) + 1 FROM placements WHERE site_id = $1")
                .bind(&report.site_id)
                .fetch_one(&mut *tx)
                .await?;
            report.id = new_id("placement");
            report.sequence = sequence as u64;
            report.created_at_unix_ms = now_ms();
            report.created_by = by.to_string();
            report.structure_version = latest;
            if let Some(hm) = structure {
                let version = latest + 1;
                sqlx::query(INSERT_STRUCTURE)
                    .bind(&report.site_id)
                    .bind(version as i64)
                    .bind(pb::StructureCause::Placement as i32 as i64)
                    .bind(&report.id)
                    .bind(report.created_at_unix_ms)
                    .bind(hm.encode_to_vec())
                    .bind(by)
                    .execute(&mut *tx)
                    .await?;
                sqlx::query("UPDATE sites SET structure_version = $1 WHERE id = $2").bind(version as i64).bind(&report.site_id).execute(&mut *tx).await?;
                report.structure_version = version;
            }
            if report.outcome == pb::PlacementOutcome::Placed as i32 {
                sqlx::query("UPDATE stones SET placed = 1 WHERE id = $1").bind(&report.stone_id).execute(&mut *tx).await?;
            }
            sqlx::query(
                "INSERT INTO placements (id, site_id, sequence, stone_id, outcome, request_id, structure_version, created_at_ms, report, created_by) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
            )
            .bind(&report.id)
            .bind(&report.site_id)
            .bind(sequence)
            .bind(&report.stone_id)
            .bind(report.outcome as i64)
            .bind((!report.request_id.is_empty()).then_some(&report.request_id))
            .bind(report.structure_version as i64)
            .bind(report.created_at_unix_ms)
            .bind(report.encode_to_vec())
            .bind(by)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(report)
        })
    }

    /// A site's placement reports in order after sequence `after`.
    pub async fn list_placements(&self, site_id: &str, after: u64, limit: u32) -> Result<Vec<pb::PlacementReport>> {
        let _timer = OpTimer::start("list_placements");
        self.get_site(site_id).await?;
        let rows: Vec<Vec<u8>> = on_pool!(&self.pool, p => sqlx::query_scalar("SELECT report FROM placements WHERE site_id = $1 AND sequence > $2 ORDER BY sequence LIMIT $3")
            .bind(site_id)
            .bind(after as i64)
            .bind(limit as i64)
            .fetch_all(p)
            .await?);
        rows.iter().map(|b| decode(b)).collect()
    }
}

const INSERT_STRUCTURE: &str = "INSERT INTO structures (site_id, version, cause, placement_id, created_at_ms, height_map, created_by) VALUES ($1, $2, $3, $4, $5, $6, $7)";

/// Records a store operation's latency ([`crate::metrics::STORE`]) when
/// dropped, whatever way the operation ends.
struct OpTimer {
    op: &'static str,
    t0: std::time::Instant,
}

impl OpTimer {
    fn start(op: &'static str) -> Self {
        Self { op, t0: std::time::Instant::now() }
    }
}

impl Drop for OpTimer {
    fn drop(&mut self) {
        metrics::histogram!(crate::metrics::STORE, "operation" => self.op).record(self.t0.elapsed().as_secs_f64());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations_are_files_or_postgres_urls() {
        assert_eq!("cairn.db".parse::<Location>(), Ok(Location::Sqlite("cairn.db".into())));
        assert_eq!("sqlite:///var/lib/cairn.db".parse::<Location>(), Ok(Location::Sqlite("/var/lib/cairn.db".into())));
        assert_eq!("sqlite:x.db".parse::<Location>(), Ok(Location::Sqlite("x.db".into())));
        let pg: Location = "postgres://cairn:secret@db.yard:5432/cairn".parse().unwrap();
        assert_eq!(pg, Location::Postgres("postgres://cairn:secret@db.yard:5432/cairn".into()));
        assert_eq!(pg.to_string(), "postgres://cairn:***@db.yard:5432/cairn", "the password is never shown");
        assert_eq!("postgresql://u@h/d".parse::<Location>().unwrap().to_string(), "postgresql://u@h/d");
        assert!("mysql://h/d".parse::<Location>().unwrap_err().contains("only sqlite:// and postgres://"));
        assert!("".parse::<Location>().is_err());
    }

    /// A SQLite database a newer server migrated (a migration this one
    /// does not know) is refused, naming the migration, and left as it was.
    #[tokio::test]
    async fn a_newer_sqlite_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let at = Location::Sqlite(dir.path().join("c.db"));
        let store = Store::open(&at).await.unwrap();
        let Pool::Sqlite(p) = &store.pool else { unreachable!() };
        sqlx::query("INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) VALUES (9999, 'future', 1, x'00', 0)")
            .execute(p)
            .await
            .unwrap();
        store.close().await;
        let e = Store::open(&at).await.unwrap_err();
        assert!(matches!(e, StoreError::NewerSchema(9999)), "{e:?}");
        assert!(e.to_string().contains("upgrade cairn-server"), "{e}");
    }

    #[test]
    fn lost_connections_are_unavailable_and_refused_statements_are_not() {
        assert!(matches!(StoreError::from(sqlx::Error::PoolTimedOut), StoreError::Unavailable(_)));
        assert!(matches!(StoreError::from(sqlx::Error::Io(std::io::Error::from(std::io::ErrorKind::ConnectionRefused))), StoreError::Unavailable(_)));
        assert!(matches!(StoreError::from(sqlx::Error::RowNotFound), StoreError::Database(_)));
    }
}
