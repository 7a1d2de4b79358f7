//! The SQLite store: sites, structure versions, stones, plans and placement
//! reports.
//!
//! Everything the service persists goes through [`Store`], so that moving
//! the state to PostgreSQL (DESIGN.md "Distribution") stays inside this
//! module. Values are stored as their `cairn.v1` protobuf encoding beside
//! the columns that queries filter and order by, so a client gets back
//! exactly what it sent.
//!
//! Durability: WAL journal with `synchronous = FULL`, so a write that
//! returned has reached the disk before the RPC is acknowledged. Writes are
//! serialised by one lock (SQLite allows one writer anyway), which also
//! makes each check-then-write (expected versions, idempotency keys) atomic.

use cairn_proto::v1 as pb;
use prost::Message;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;
use tokio::sync::Mutex;

/// What can go wrong in the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The named thing does not exist.
    #[error("{0} not found")]
    NotFound(String),
    /// A precondition the caller stated does not hold (stale version).
    #[error("{0}")]
    Conflict(String),
    /// The database failed; the detail is logged, never shown to clients.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// A stored value no longer decodes.
    #[error("corrupt stored value: {0}")]
    Corrupt(#[from] prost::DecodeError),
    /// Migrations failed at start.
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
}

type Result<T> = std::result::Result<T, StoreError>;

/// The persistent state of every site.
#[derive(Debug)]
pub struct Store {
    pool: SqlitePool,
    write: Mutex<()>,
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

impl Store {
    /// Opens (creating if needed) the database file and applies the
    /// migrations.
    pub async fn open(path: &Path) -> Result<Self> {
        let opts = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Self { pool, write: Mutex::new(()) })
    }

    /// Closes every connection, checkpointing the WAL.
    pub async fn close(&self) {
        self.pool.close().await;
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
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO sites (id, name, created_at_ms, nx, ny, cell, origin_x, origin_y, robot, start, target, parameters, structure_version, created_by) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 1, ?)",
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
        sqlx::query("INSERT INTO structures (site_id, version, cause, created_at_ms, height_map, created_by) VALUES (?, 1, ?, ?, ?, ?)")
            .bind(&site.id)
            .bind(pb::StructureCause::InitialScan as i32)
            .bind(site.created_at_unix_ms)
            .bind(height_map.encode_to_vec())
            .bind(by)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(site)
    }

    fn site_from_row(row: &sqlx::sqlite::SqliteRow) -> Result<pb::Site> {
        Ok(pb::Site {
            id: row.try_get("id")?,
            name: row.try_get("name")?,
            robot: Some(decode(&row.try_get::<Vec<u8>, _>("robot")?)?),
            start: Some(decode(&row.try_get::<Vec<u8>, _>("start")?)?),
            target: Some(decode(&row.try_get::<Vec<u8>, _>("target")?)?),
            parameters: Some(decode(&row.try_get::<Vec<u8>, _>("parameters")?)?),
            structure_version: row.try_get::<i64, _>("structure_version")? as u64,
            created_at_unix_ms: row.try_get("created_at_ms")?,
            nx: row.try_get::<i64, _>("nx")? as u32,
            ny: row.try_get::<i64, _>("ny")? as u32,
            cell: row.try_get("cell")?,
            origin_x: row.try_get("origin_x")?,
            origin_y: row.try_get("origin_y")?,
            created_by: row.try_get("created_by")?,
        })
    }

    /// One site.
    pub async fn get_site(&self, id: &str) -> Result<pb::Site> {
        let _timer = OpTimer::start("get_site");
        let row = sqlx::query("SELECT * FROM sites WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("site '{id}'")))?;
        Self::site_from_row(&row)
    }

    /// Sites in creation order after `after` (an id), at most `limit`.
    pub async fn list_sites(&self, after: &str, limit: u32) -> Result<Vec<pb::Site>> {
        let _timer = OpTimer::start("list_sites");
        let rows = sqlx::query("SELECT * FROM sites WHERE id > ? ORDER BY id LIMIT ?")
            .bind(after)
            .bind(limit as i64)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(Self::site_from_row).collect()
    }

    /// Deletes a site and everything recorded for it.
    pub async fn delete_site(&self, id: &str) -> Result<()> {
        let _timer = OpTimer::start("delete_site");
        let _w = self.write.lock().await;
        let done = sqlx::query("DELETE FROM sites WHERE id = ?").bind(id).execute(&self.pool).await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound(format!("site '{id}'")));
        }
        Ok(())
    }

    async fn latest_version(tx: &mut sqlx::SqliteConnection, site_id: &str) -> Result<u64> {
        let v: Option<i64> = sqlx::query_scalar("SELECT structure_version FROM sites WHERE id = ?")
            .bind(site_id)
            .fetch_optional(&mut *tx)
            .await?;
        v.map(|v| v as u64).ok_or_else(|| StoreError::NotFound(format!("site '{site_id}'")))
    }

    fn check_expected(latest: u64, expected: Option<u64>) -> Result<()> {
        match expected {
            Some(e) if e != latest => Err(StoreError::Conflict(format!(
                "structure version {e} is stale: the latest version is {latest}"
            ))),
            _ => Ok(()),
        }
    }

    async fn insert_structure(
        tx: &mut sqlx::SqliteConnection,
        site_id: &str,
        version: u64,
        height_map: &pb::HeightMap,
        cause: pb::StructureCause,
        placement_id: &str,
        (at, by): (i64, &str),
    ) -> Result<pb::Structure> {
        sqlx::query("INSERT INTO structures (site_id, version, cause, placement_id, created_at_ms, height_map, created_by) VALUES (?, ?, ?, ?, ?, ?, ?)")
            .bind(site_id)
            .bind(version as i64)
            .bind(cause as i32)
            .bind(placement_id)
            .bind(at)
            .bind(height_map.encode_to_vec())
            .bind(by)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE sites SET structure_version = ? WHERE id = ?").bind(version as i64).bind(site_id).execute(&mut *tx).await?;
        Ok(pb::Structure {
            site_id: site_id.to_string(),
            version,
            height_map: Some(height_map.clone()),
            cause: cause as i32,
            placement_id: placement_id.to_string(),
            created_at_unix_ms: at,
            created_by: by.to_string(),
        })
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
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        let latest = Self::latest_version(&mut tx, site_id).await?;
        Self::check_expected(latest, expected)?;
        let s = Self::insert_structure(&mut tx, site_id, latest + 1, height_map, cause, "", (now_ms(), by)).await?;
        tx.commit().await?;
        Ok(s)
    }

    /// One structure version, or the latest.
    pub async fn get_structure(&self, site_id: &str, version: Option<u64>) -> Result<pb::Structure> {
        let _timer = OpTimer::start("get_structure");
        let row = match version {
            Some(v) => sqlx::query("SELECT * FROM structures WHERE site_id = ? AND version = ?")
                .bind(site_id)
                .bind(v as i64)
                .fetch_optional(&self.pool)
                .await?,
            None => sqlx::query("SELECT * FROM structures WHERE site_id = ? ORDER BY version DESC LIMIT 1")
                .bind(site_id)
                .fetch_optional(&self.pool)
                .await?,
        };
        let Some(row) = row else {
            // Tell an unknown site from an unknown version.
            self.get_site(site_id).await?;
            return Err(StoreError::NotFound(format!(
                "structure version {} of site '{site_id}'",
                version.unwrap_or_default()
            )));
        };
        Ok(pb::Structure {
            site_id: row.try_get("site_id")?,
            version: row.try_get::<i64, _>("version")? as u64,
            height_map: Some(decode(&row.try_get::<Vec<u8>, _>("height_map")?)?),
            cause: row.try_get("cause")?,
            placement_id: row.try_get("placement_id")?,
            created_at_unix_ms: row.try_get("created_at_ms")?,
            created_by: row.try_get("created_by")?,
        })
    }

    /// Stores a stone registered by `by`; `id`, `created_at_unix_ms` and
    /// `created_by` are filled in.
    pub async fn insert_stone(&self, mut stone: pb::Stone, by: &str) -> Result<pb::Stone> {
        let _timer = OpTimer::start("insert_stone");
        stone.id = new_id("stone");
        stone.created_by = by.to_string();
        stone.created_at_unix_ms = now_ms();
        stone.placed = false;
        let _w = self.write.lock().await;
        let done = sqlx::query(
            "INSERT INTO stones (id, site_id, created_at_ms, volume, mass, placed, stone, created_by) \
             SELECT ?, id, ?, ?, ?, 0, ?, ? FROM sites WHERE id = ?",
        )
        .bind(&stone.id)
        .bind(stone.created_at_unix_ms)
        .bind(stone.volume)
        .bind(stone.mass)
        .bind(stone.encode_to_vec())
        .bind(by)
        .bind(&stone.site_id)
        .execute(&self.pool)
        .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound(format!("site '{}'", stone.site_id)));
        }
        Ok(stone)
    }

    fn stone_from_row(row: &sqlx::sqlite::SqliteRow) -> Result<pb::Stone> {
        let mut s: pb::Stone = decode(&row.try_get::<Vec<u8>, _>("stone")?)?;
        s.placed = row.try_get::<i64, _>("placed")? != 0;
        Ok(s)
    }

    /// One stone.
    pub async fn get_stone(&self, id: &str) -> Result<pb::Stone> {
        let _timer = OpTimer::start("get_stone");
        let row = sqlx::query("SELECT stone, placed FROM stones WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("stone '{id}'")))?;
        Self::stone_from_row(&row)
    }

    /// A site's stones in registration order after `after`, at most `limit`.
    pub async fn list_stones(&self, site_id: &str, after: &str, limit: u32, unplaced_only: bool) -> Result<Vec<pb::Stone>> {
        let _timer = OpTimer::start("list_stones");
        self.get_site(site_id).await?;
        let rows = sqlx::query(
            "SELECT stone, placed FROM stones WHERE site_id = ? AND id > ? AND (? = 0 OR placed = 0) ORDER BY id LIMIT ?",
        )
        .bind(site_id)
        .bind(after)
        .bind(unplaced_only as i64)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(Self::stone_from_row).collect()
    }

    /// Mean volume of a site's registered stones, if it has any.
    pub async fn mean_stone_volume(&self, site_id: &str) -> Result<Option<f64>> {
        let _timer = OpTimer::start("mean_stone_volume");
        Ok(sqlx::query_scalar("SELECT AVG(volume) FROM stones WHERE site_id = ?").bind(site_id).fetch_one(&self.pool).await?)
    }

    /// Stores a plan made for `by` with the request that produced it;
    /// `plan.id`, `plan.created_at_unix_ms` and `plan.created_by` are
    /// filled in.
    pub async fn insert_plan(&self, mut plan: pb::DepositionPlan, request: &pb::PlanDepositionRequest, by: &str) -> Result<pb::DepositionPlan> {
        let _timer = OpTimer::start("insert_plan");
        plan.id = new_id("plan");
        plan.created_by = by.to_string();
        plan.created_at_unix_ms = now_ms();
        let _w = self.write.lock().await;
        sqlx::query("INSERT INTO plans (id, site_id, structure_version, stone_id, created_at_ms, request, plan, created_by) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
            .bind(&plan.id)
            .bind(&plan.site_id)
            .bind(plan.structure_version as i64)
            .bind(&plan.stone_id)
            .bind(plan.created_at_unix_ms)
            .bind(request.encode_to_vec())
            .bind(plan.encode_to_vec())
            .bind(by)
            .execute(&self.pool)
            .await?;
        Ok(plan)
    }

    /// One stored plan.
    pub async fn get_plan(&self, id: &str) -> Result<pb::DepositionPlan> {
        let _timer = OpTimer::start("get_plan");
        let bytes: Vec<u8> = sqlx::query_scalar("SELECT plan FROM plans WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("plan '{id}'")))?;
        decode(&bytes)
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
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        if !report.request_id.is_empty() {
            let seen: Option<Vec<u8>> = sqlx::query_scalar("SELECT report FROM placements WHERE site_id = ? AND request_id = ?")
                .bind(&report.site_id)
                .bind(&report.request_id)
                .fetch_optional(&mut *tx)
                .await?;
            if let Some(bytes) = seen {
                return decode(&bytes);
            }
        }
        let latest = Self::latest_version(&mut tx, &report.site_id).await?;
        Self::check_expected(latest, expected)?;
        let stone_site: Option<(String, i64)> = sqlx::query_as("SELECT site_id, placed FROM stones WHERE id = ?")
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
            let plan_site: Option<String> =
                sqlx::query_scalar("SELECT site_id FROM plans WHERE id = ?").bind(&report.plan_id).fetch_optional(&mut *tx).await?;
            if plan_site.as_deref() != Some(report.site_id.as_str()) {
                return Err(StoreError::NotFound(format!("plan '{}' in site '{}'", report.plan_id, report.site_id)));
            }
        }
        let sequence: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(sequence), 0) + 1 FROM placements WHERE site_id = ?")
            .bind(&report.site_id)
            .fetch_one(&mut *tx)
            .await?;
        report.id = new_id("placement");
        report.sequence = sequence as u64;
        report.created_at_unix_ms = now_ms();
        report.created_by = by.to_string();
        report.structure_version = latest;
        if let Some(hm) = structure {
            let s = Self::insert_structure(&mut tx, &report.site_id, latest + 1, hm, pb::StructureCause::Placement, &report.id, (report.created_at_unix_ms, by))
                .await?;
            report.structure_version = s.version;
        }
        if report.outcome == pb::PlacementOutcome::Placed as i32 {
            sqlx::query("UPDATE stones SET placed = 1 WHERE id = ?").bind(&report.stone_id).execute(&mut *tx).await?;
        }
        sqlx::query(
            "INSERT INTO placements (id, site_id, sequence, stone_id, outcome, request_id, structure_version, created_at_ms, report, created_by) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&report.id)
        .bind(&report.site_id)
        .bind(sequence)
        .bind(&report.stone_id)
        .bind(report.outcome)
        .bind((!report.request_id.is_empty()).then_some(&report.request_id))
        .bind(report.structure_version as i64)
        .bind(report.created_at_unix_ms)
        .bind(report.encode_to_vec())
        .bind(by)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(report)
    }

    /// A site's placement reports in order after sequence `after`.
    pub async fn list_placements(&self, site_id: &str, after: u64, limit: u32) -> Result<Vec<pb::PlacementReport>> {
        let _timer = OpTimer::start("list_placements");
        self.get_site(site_id).await?;
        let rows: Vec<Vec<u8>> = sqlx::query_scalar("SELECT report FROM placements WHERE site_id = ? AND sequence > ? ORDER BY sequence LIMIT ?")
            .bind(site_id)
            .bind(after as i64)
            .bind(limit as i64)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(|b| decode(b)).collect()
    }
}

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
