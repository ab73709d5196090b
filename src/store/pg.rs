//! The shared database of an archive reviewed on many machines (PostgreSQL, `--db
//! postgres://…`): the report's tables (as report.sqlite's), the work queue with leases on the
//! database's clock, each result's files and the class library. A worker reviews a video on its
//! own into a scratch report.sqlite and hands the result over whole ([`Commit`]): one
//! transaction that holds the archive's advisory lock, checks the lease is still its own,
//! copies the rows (ids following the database's) and files, and marks the queue row. A worker
//! killed before that leaves nothing; its lease runs out and another takes the video.

use std::path::{Component, Path};

use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::{Postgres, Row, Transaction};

use super::copy::{self, Cell, Column, TableRows, Under, TABLES};
use super::{KnowledgeStore, ReportStore, StoreError};

static PG_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// The advisory lock under which results are committed and the class library changes.
const ARCHIVE_LOCK: i64 = 0x5649_5052_4556;

/// The queue row of a claim (`$1` its id, `$2` the owner, `$3` the attempt) while its lease
/// is still that owner's.
const HELD: &str = "id = $1 AND lease_owner = $2 AND attempts = $3 AND state = 'leased'";

/// Bumps the class library's version (the first is 1) and returns it.
const NEXT_LIBRARY_VERSION: &str =
    "INSERT INTO library(id, version) VALUES (1, 1) ON CONFLICT (id) DO UPDATE SET version = library.version + 1 RETURNING version";

/// Claims of one video before it is marked failed for good.
pub const MOST_ATTEMPTS: i32 = 3;

pub struct PgStore {
    /// The URL without its password, for messages.
    shown: String,
    rt: tokio::runtime::Runtime,
    pool: PgPool,
}

/// A claimed queue row: the video, and which attempt this is.
#[derive(Clone, Debug)]
pub struct QueueJob {
    pub id: i64,
    pub path: String,
    pub content_sha256: String,
    pub nav_file: Option<String>,
    pub attempt: i32,
    /// Why earlier attempts failed, one a line.
    pub errors: Option<String>,
}

/// What a worker asking for work gets.
#[derive(Debug)]
pub enum Claim {
    Job(QueueJob),
    /// Nothing to claim now, but videos are leased by other workers (and may come back).
    Wait,
    /// Every video is done or failed.
    Empty,
}

/// What `enqueue` did.
#[derive(Debug, Default, PartialEq)]
pub struct Enqueued {
    pub added: usize,
    /// Already in the queue (waiting, under review, done or failed), left as they were.
    pub present: usize,
    /// Done or failed before and queued again (`--force`).
    pub requeued: usize,
}

#[derive(Debug, Default, PartialEq)]
pub struct QueueCounts {
    pub queued: i64,
    pub leased: i64,
    pub done: i64,
    pub failed: i64,
}

/// How a committed result leaves its queue row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    Done,
    /// Failed on its last attempt.
    Failed,
}

/// Shows a connection URL without its password.
pub fn shown_url(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let user = &url[s + 3..at];
            match user.find(':') {
                Some(c) => format!("{}{}:***{}", &url[..s + 3], &user[..c], &url[at..]),
                None => url.to_string(),
            }
        }
        _ => url.to_string(),
    }
}

impl PgStore {
    /// Connects to the database at `url` (`postgres://user@host/db`, `?host=/socket/dir` for a
    /// local socket) and brings its schema up to date (sqlx's migrator holds an advisory lock
    /// while it does, so workers starting together migrate once).
    pub fn connect(url: &str) -> Result<Self, StoreError> {
        let shown = shown_url(url);
        let err = |e: Box<dyn std::error::Error + Send + Sync>| StoreError::Pg { db: shown.clone(), cause: e };
        let opts: PgConnectOptions = url.parse().map_err(|e: sqlx::Error| err(Box::new(e)))?;
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| err(Box::new(e)))?;
        let pool = rt
            .block_on(PgPoolOptions::new().max_connections(2).acquire_timeout(std::time::Duration::from_secs(30)).connect_with(opts))
            .map_err(|e| err(Box::new(e)))?;
        rt.block_on(PG_MIGRATIONS.run(&pool)).map_err(|e| err(Box::new(e)))?;
        Ok(PgStore { shown, rt, pool })
    }

    pub fn shown(&self) -> &str {
        &self.shown
    }

    fn err(&self, e: impl std::error::Error + Send + Sync + 'static) -> StoreError {
        StoreError::Pg { db: self.shown.clone(), cause: Box::new(e) }
    }

    /// Adds videos (path, content key, navigation log) to the queue. One already there is left
    /// as it is, unless `force` and it is done or failed: then it waits again, attempts reset.
    pub fn enqueue(&self, items: &[(String, String, Option<String>)], force: bool) -> Result<Enqueued, StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                let mut done = Enqueued::default();
                for (path, content, nav) in items {
                    let added = sqlx::query(
                        "INSERT INTO queue(path, content_sha256, nav_file) VALUES ($1, $2, $3) ON CONFLICT (content_sha256) DO NOTHING",
                    )
                    .bind(path)
                    .bind(content)
                    .bind(nav)
                    .execute(&mut *tx)
                    .await?
                    .rows_affected();
                    if added == 1 {
                        done.added += 1;
                        continue;
                    }
                    let again = if force {
                        sqlx::query(
                            "UPDATE queue SET state = 'queued', attempts = 0, errors = NULL, lease_owner = NULL, lease_until = NULL, \
                             finished_at = NULL, path = $2, nav_file = $3 WHERE content_sha256 = $1 AND state IN ('done', 'failed')",
                        )
                        .bind(content)
                        .bind(path)
                        .bind(nav)
                        .execute(&mut *tx)
                        .await?
                        .rows_affected()
                    } else {
                        0
                    };
                    if again == 1 {
                        done.requeued += 1;
                    } else {
                        done.present += 1;
                    }
                }
                tx.commit().await?;
                Ok(done)
            })
            .map_err(|e: sqlx::Error| self.err(e))
    }

    /// Leases the next waiting video to `owner` for `lease_s` seconds (of the database's
    /// clock). Leases that ran out first go back to the queue, or to failed after the last
    /// attempt, with a line saying so in their errors.
    pub fn claim(&self, owner: &str, lease_s: f64) -> Result<Claim, StoreError> {
        self.rt
            .block_on(async {
                sqlx::query(
                    "UPDATE queue SET state = CASE WHEN attempts >= $1 THEN 'failed' ELSE 'queued' END, \
                     errors = concat_ws(E'\\n', errors, 'attempt ' || attempts || ': its worker ' || lease_owner || \
                       ' stopped renewing its lease (killed, or cut off from the database)'), \
                     video_id = NULL, lease_owner = NULL, lease_until = NULL, \
                     finished_at = CASE WHEN attempts >= $1 THEN now() END \
                     WHERE state = 'leased' AND lease_until < now()",
                )
                .bind(MOST_ATTEMPTS)
                .execute(&self.pool)
                .await?;
                let row = sqlx::query(
                    "UPDATE queue SET state = 'leased', attempts = attempts + 1, lease_owner = $1, claimed_at = now(), \
                     lease_until = now() + make_interval(secs => $2) \
                     WHERE id = (SELECT id FROM queue WHERE state = 'queued' ORDER BY id FOR UPDATE SKIP LOCKED LIMIT 1) \
                     RETURNING id, path, content_sha256, nav_file, attempts, errors",
                )
                .bind(owner)
                .bind(lease_s)
                .fetch_optional(&self.pool)
                .await?;
                if let Some(r) = row {
                    return Ok(Claim::Job(QueueJob {
                        id: r.try_get(0)?,
                        path: r.try_get(1)?,
                        content_sha256: r.try_get(2)?,
                        nav_file: r.try_get(3)?,
                        attempt: r.try_get(4)?,
                        errors: r.try_get(5)?,
                    }));
                }
                let open: i64 =
                    sqlx::query_scalar("SELECT count(*) FROM queue WHERE state IN ('queued', 'leased')").fetch_one(&self.pool).await?;
                Ok(if open > 0 { Claim::Wait } else { Claim::Empty })
            })
            .map_err(|e: sqlx::Error| self.err(e))
    }

    /// Renews `job`'s lease; false when it is no longer `owner`'s.
    pub fn heartbeat(&self, job: &QueueJob, owner: &str, lease_s: f64) -> Result<bool, StoreError> {
        self.update_held(job, owner, "lease_until = now() + make_interval(secs => $4)", lease_s)
    }

    /// Gives `job` back to the queue after a failed attempt that was not its last, with `why`
    /// added to its errors; false when the lease was no longer `owner`'s.
    pub fn retry_later(&self, job: &QueueJob, owner: &str, why: &str) -> Result<bool, StoreError> {
        let line = format!("attempt {}: {why}", job.attempt);
        self.update_held(
            job,
            owner,
            "state = 'queued', errors = concat_ws(E'\\n', errors, $4), lease_owner = NULL, lease_until = NULL",
            line,
        )
    }

    /// Gives `job` back without counting the attempt: its worker was asked to stop (a
    /// scheduler's pre-emption or time limit, Ctrl-C), which says nothing of the video. False
    /// when the lease was no longer `owner`'s (its result was handed over, or it ran out).
    pub fn release(&self, job: &QueueJob, owner: &str, why: &str) -> Result<bool, StoreError> {
        let line = format!("attempt {} (not counted): {why}", job.attempt);
        self.update_held(
            job,
            owner,
            "state = 'queued', attempts = attempts - 1, errors = concat_ws(E'\\n', errors, $4), lease_owner = NULL, lease_until = NULL",
            line,
        )
    }

    /// `UPDATE queue SET {set}` on `job`'s row if its lease is still `owner`'s, with `value`
    /// bound as `$4`; whether it was.
    fn update_held<T>(&self, job: &QueueJob, owner: &str, set: &str, value: T) -> Result<bool, StoreError>
    where
        T: for<'q> sqlx::Encode<'q, Postgres> + sqlx::Type<Postgres> + Send + 'static,
    {
        let sql = format!("UPDATE queue SET {set} WHERE {HELD}");
        self.rt
            .block_on(sqlx::query(sqlx::AssertSqlSafe(sql)).bind(job.id).bind(owner).bind(job.attempt).bind(value).execute(&self.pool))
            .map(|r| r.rows_affected() == 1)
            .map_err(|e| self.err(e))
    }

    pub fn counts(&self) -> Result<QueueCounts, StoreError> {
        let rows: Vec<(String, i64)> = self
            .rt
            .block_on(sqlx::query_as("SELECT state, count(*) FROM queue GROUP BY state").fetch_all(&self.pool))
            .map_err(|e| self.err(e))?;
        let mut c = QueueCounts::default();
        for (state, n) in rows {
            match state.as_str() {
                "queued" => c.queued = n,
                "leased" => c.leased = n,
                "done" => c.done = n,
                _ => c.failed = n,
            }
        }
        Ok(c)
    }

    /// Starts handing over `job`'s result: waits for the archive's lock, then checks the lease
    /// is still `owner`'s (None if not: the video went to another worker). The lock is held, and
    /// the queue row locked, until the [`Commit`] is committed or dropped.
    pub fn begin_commit(&self, job: &QueueJob, owner: &str) -> Result<Option<Commit<'_>>, StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(ARCHIVE_LOCK).execute(&mut *tx).await?;
                let held =
                    sqlx::query("SELECT 1 FROM queue WHERE id = $1 AND lease_owner = $2 AND attempts = $3 AND state = 'leased' FOR UPDATE")
                        .bind(job.id)
                        .bind(owner)
                        .bind(job.attempt)
                        .fetch_optional(&mut *tx)
                        .await?;
                if held.is_none() {
                    return Ok(None);
                }
                let mut floors = [0i64; 3];
                for (f, table) in floors.iter_mut().zip(["runs", "videos", "objects"]) {
                    *f = sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COALESCE(max(id), 0) FROM {table}")))
                        .fetch_one(&mut *tx)
                        .await?;
                }
                Ok(Some(Commit { store: self, tx: Some(tx), floors }))
            })
            .map_err(|e: sqlx::Error| self.err(e))
    }

    /// Starts a change of the class library by hand (`classes --db`): the archive's lock is
    /// held until the [`Commit`] is committed, so no worker judges meanwhile.
    pub fn begin_library_edit(&self) -> Result<Commit<'_>, StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(ARCHIVE_LOCK).execute(&mut *tx).await?;
                Ok(Commit { store: self, tx: Some(tx), floors: [0; 3] })
            })
            .map_err(|e: sqlx::Error| self.err(e))
    }

    /// The columns of `table` as this database declares them.
    pub fn columns(&self, table: &str) -> Result<Vec<Column>, StoreError> {
        let rows: Vec<(String, String)> = self
            .rt
            .block_on(
                sqlx::query_as(
                    "SELECT column_name::text, data_type::text FROM information_schema.columns \
                     WHERE table_schema = current_schema() AND table_name = $1 ORDER BY ordinal_position",
                )
                .bind(table)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        copy::columns_of(Path::new(&self.shown), table, rows)
    }

    /// Where the report's tables here differ from `sqlite`'s (none: rows copy either way).
    pub fn schema_differences(&self, sqlite: &ReportStore) -> Result<Vec<String>, StoreError> {
        let mut out = Vec::new();
        for (table, _) in TABLES {
            let (ours, theirs) = (self.columns(table)?, sqlite.columns(table)?);
            if ours != theirs {
                out.push(format!("{table}: PostgreSQL {ours:?}, SQLite {theirs:?}"));
            }
        }
        Ok(out)
    }

    /// Writes everything this database holds into the empty report database `store` and its
    /// folder `out` (files of each result; the pages are then rendered from `store`). Videos
    /// that failed for good without a result of their own (their workers died) get a failed
    /// video row naming their errors.
    pub fn export_to(&self, store: &ReportStore, out: &Path) -> Result<(), StoreError> {
        let differences = self.schema_differences(store)?;
        if !differences.is_empty() {
            return Err(StoreError::Invalid {
                path: self.shown.clone().into(),
                reason: format!("its tables are not this version's report tables: {}", differences.join("; ")),
            });
        }
        let cols = |t: &str| store.columns(t);
        let all = |t: &'static str| -> Result<TableRows, StoreError> {
            let c = cols(t)?;
            let rows = self.rows_where(t, &c, None)?;
            Ok((t, c, rows))
        };
        let runs = all("runs")?;
        let videos = all("videos")?;
        let ids: Vec<i64> = videos.2.iter().filter_map(|r| if let Cell::Integer(Some(id)) = r[0] { Some(id) } else { None }).collect();
        store.insert_rows(&[runs, videos])?;
        for &video in &ids {
            let mut parts = Vec::new();
            for (table, under) in TABLES {
                let c = cols(table)?;
                let rows = match under {
                    Under::Video(col) if table != "videos" => self.rows_where(table, &c, Some((col, "= $1", video)))?,
                    Under::Object(col) => {
                        self.rows_where(table, &c, Some((col, "IN (SELECT id FROM objects WHERE video_id = $1)", video)))?
                    }
                    _ => continue,
                };
                parts.push((table, c, rows));
            }
            store.insert_rows(&parts)?;
            let files: Vec<(String, Vec<u8>)> = self
                .rt
                .block_on(
                    sqlx::query_as("SELECT path, data FROM files WHERE video_id = $1 ORDER BY path").bind(video).fetch_all(&self.pool),
                )
                .map_err(|e| self.err(e))?;
            for (path, data) in files {
                let safe = Path::new(&path).components().all(|c| matches!(c, Component::Normal(_)));
                if !safe {
                    return Err(StoreError::Invalid {
                        path: self.shown.clone().into(),
                        reason: format!("a file named {path:?}, outside a report folder"),
                    });
                }
                let to = out.join(&path);
                let io = |e: std::io::Error| StoreError::Db { path: to.clone(), cause: Box::new(e) };
                if let Some(dir) = to.parent() {
                    std::fs::create_dir_all(dir).map_err(io)?;
                }
                crate::files::write_atomic(&to, &data).map_err(io)?;
            }
        }
        store.insert_rows(&[all("classes")?])?;
        // Failed for good with no result of their own: shown as failed videos.
        let lost: Vec<(String, String, i32, Option<String>)> = self
            .rt
            .block_on(
                sqlx::query_as(
                    "SELECT path, content_sha256, attempts, errors FROM queue WHERE state = 'failed' AND video_id IS NULL ORDER BY id",
                )
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        if !lost.is_empty() {
            let run = store.begin_run(&format!("vip-review {}", env!("CARGO_PKG_VERSION")), "", "{\"workers\": true}", "[]")?;
            store.finish_run(run, "", "failed", Some("workers stopped before these videos' results were handed over"))?;
            for (path, content, attempts, errors) in lost {
                let row = super::VideoRow {
                    run_id: run,
                    path,
                    content_sha256: Some(content),
                    status: "failed".into(),
                    attempts: attempts as i64,
                    error: errors.as_deref().and_then(|e| e.lines().last()).map(str::to_owned),
                    earlier_errors: errors,
                    ..Default::default()
                };
                store.add_video(&row)?;
            }
        }
        Ok(())
    }

    /// Rows of `table`, all or those whose `column` meets `test` with the id bound as `$1`.
    fn rows_where(&self, table: &str, cols: &[Column], filter: Option<(&str, &str, i64)>) -> Result<Vec<Vec<Cell>>, StoreError> {
        let list = copy::column_list(cols);
        let rows = match filter {
            None => self.rt.block_on(sqlx::query(sqlx::AssertSqlSafe(format!("SELECT {list} FROM {table}"))).fetch_all(&self.pool)),
            Some((column, test, id)) => self.rt.block_on(
                sqlx::query(sqlx::AssertSqlSafe(format!("SELECT {list} FROM {table} WHERE {column} {test}")))
                    .bind(id)
                    .fetch_all(&self.pool),
            ),
        }
        .map_err(|e| self.err(e))?;
        rows.iter().map(|r| copy::read_row(r, cols).map_err(|e| self.err(e))).collect()
    }
}

/// The class library's tables: in the SQLite library, in the shared database, and the key
/// rows are matched by.
const LIBRARY_TABLES: [(&str, &str, &str); 3] =
    [("classes", "library_classes", "id"), ("crops", "library_crops", "id"), ("meta", "library_meta", "key")];

/// A library as it stood before a review (see [`Commit::library_mark`]).
pub struct LibraryMark {
    crops: i64,
    classes: Vec<Vec<Cell>>,
}

fn local_max_crop(local: &KnowledgeStore) -> Result<i64, StoreError> {
    local
        .rt
        .block_on(sqlx::query_scalar("SELECT COALESCE(max(id), 0) FROM crops").fetch_one(&local.pool))
        .map_err(|e| StoreError::Db { path: local.path.clone(), cause: Box::new(e) })
}

/// A result being handed over (see [`PgStore::begin_commit`]): nothing of it is seen by others
/// until [`Commit::commit`]; dropped, it is rolled back.
pub struct Commit<'s> {
    store: &'s PgStore,
    /// (Taken by `commit`; a transaction dropped unfinished rolls back in [`Drop`].)
    tx: Option<Transaction<'static, Postgres>>,
    /// The highest run, video and object ids the database holds: the result's ids follow
    /// them ([`ReportStore::seed_ids`]).
    pub floors: [i64; 3],
}

impl Commit<'_> {
    fn run<T>(&mut self, f: impl AsyncFnOnce(&mut Transaction<'static, Postgres>) -> Result<T, sqlx::Error>) -> Result<T, StoreError> {
        let store = self.store;
        let tx = self.tx.as_mut().expect("a transaction until committed");
        store.rt.block_on(f(tx)).map_err(|e| store.err(e))
    }

    /// The class library's version (0: there is none yet).
    pub fn library_version(&mut self) -> Result<i64, StoreError> {
        self.run(async |tx| sqlx::query_scalar("SELECT COALESCE(max(version), 0) FROM library").fetch_one(&mut **tx).await)
    }

    /// Brings the SQLite library `local` to the database's: when `mirrors` (it held an
    /// earlier version, unchanged since), the crops added since appended and the classes and
    /// meta rows upserted — what workers change; else, or if the counts then differ (the
    /// library was edited otherwise), emptied and copied whole.
    pub fn pull_library(&mut self, local: &KnowledgeStore, mirrors: bool) -> Result<(), StoreError> {
        // (An edit by hand can make the appending copy fail, e.g. two classes' names swapped:
        // then it is copied whole.)
        if mirrors && matches!(self.pull_library_rows(local, true), Ok(true)) {
            return Ok(());
        }
        local
            .rt
            .block_on(async {
                let mut tx = local.pool.begin().await?;
                for (sqlite, _, _) in LIBRARY_TABLES.iter().rev() {
                    sqlx::query(sqlx::AssertSqlSafe(format!("DELETE FROM {sqlite}"))).execute(&mut *tx).await?;
                }
                tx.commit().await
            })
            .map_err(|e| StoreError::Db { path: local.path.clone(), cause: Box::new(e) })?;
        if self.pull_library_rows(local, false)? {
            Ok(())
        } else {
            Err(StoreError::Invalid {
                path: local.path.clone(),
                reason: "the class library copied from the shared database differs from it".into(),
            })
        }
    }

    /// Copies the database's library rows into `local` (only crops above its highest when
    /// `appending`); whether the two then hold as many classes and crops.
    fn pull_library_rows(&mut self, local: &KnowledgeStore, appending: bool) -> Result<bool, StoreError> {
        let floor = if appending { local_max_crop(local)? } else { 0 };
        let mut parts = Vec::new();
        for (sqlite, pg, _) in LIBRARY_TABLES {
            let cols = copy::sqlite_columns(&local.rt, &local.pool, &local.path, sqlite)?;
            let list = copy::column_list(&cols);
            let sql = if sqlite == "crops" {
                format!("SELECT {list} FROM {pg} WHERE id > $1 ORDER BY id")
            } else {
                format!("SELECT {list} FROM {pg} WHERE $1 = $1")
            };
            let rows = self.run(async |tx| sqlx::query(sqlx::AssertSqlSafe(sql)).bind(floor).fetch_all(&mut **tx).await)?;
            let rows = rows.iter().map(|r| copy::read_row(r, &cols)).collect::<Result<Vec<_>, _>>().map_err(|e| self.store.err(e))?;
            parts.push((sqlite, cols, rows));
        }
        copy::sqlite_insert(&local.rt, &local.pool, &local.path, &parts, &|t| {
            LIBRARY_TABLES.iter().find(|(s, _, _)| *s == t).map(|(_, _, k)| *k)
        })?;
        for (sqlite, pg, _) in [LIBRARY_TABLES[0], LIBRARY_TABLES[1]] {
            let theirs: i64 = self
                .run(async |tx| sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT count(*) FROM {pg}"))).fetch_one(&mut **tx).await)?;
            let ours: i64 = local
                .rt
                .block_on(sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT count(*) FROM {sqlite}"))).fetch_one(&local.pool))
                .map_err(|e| StoreError::Db { path: local.path.clone(), cause: Box::new(e) })?;
            if theirs != ours {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// What in `local` a review may change: its highest crop id and its classes' rows.
    pub fn library_mark(&mut self, local: &KnowledgeStore) -> Result<LibraryMark, StoreError> {
        let cols = copy::sqlite_columns(&local.rt, &local.pool, &local.path, "classes")?;
        Ok(LibraryMark {
            crops: local_max_crop(local)?,
            classes: copy::sqlite_rows_above(&local.rt, &local.pool, &local.path, ("classes", &cols), "id", i64::MIN)?,
        })
    }

    /// Stores what a review added to `local` since `mark` (crops above it; classes and meta
    /// whole, being small) as the library's next version, returned; none if nothing changed.
    pub fn push_library(&mut self, local: &KnowledgeStore, mark: &LibraryMark) -> Result<Option<i64>, StoreError> {
        let now = self.library_mark(local)?;
        if now.crops == mark.crops && now.classes == mark.classes {
            return Ok(None);
        }
        let mut parts = Vec::new();
        for (sqlite, pg, key) in LIBRARY_TABLES {
            let cols = copy::sqlite_columns(&local.rt, &local.pool, &local.path, sqlite)?;
            let (column, floor) = if sqlite == "crops" { ("id", mark.crops) } else { (key, i64::MIN) };
            // (meta's key is text: its rows are taken by rowid.)
            let column = if sqlite == "meta" { "rowid" } else { column };
            let rows = copy::sqlite_rows_above(&local.rt, &local.pool, &local.path, (sqlite, &cols), column, floor)?;
            parts.push((pg, key, cols, rows));
        }
        self.run(async |tx| {
            for (pg, key, cols, rows) in &parts {
                let upsert = if *pg == "library_crops" { None } else { Some(*key) };
                for mut q in copy::inserts::<Postgres>(pg, cols, rows, upsert) {
                    q.build().execute(&mut **tx).await?;
                }
            }
            sqlx::query_scalar(NEXT_LIBRARY_VERSION).fetch_one(&mut **tx).await.map(Some)
        })
    }

    /// Replaces the database's library with `local` whole (after an edit by hand: renamed,
    /// merged or deleted classes), as its next version, returned. Workers holding an earlier
    /// version find the counts changed and copy it whole.
    pub fn replace_library(&mut self, local: &KnowledgeStore) -> Result<i64, StoreError> {
        let mut parts = Vec::new();
        for (sqlite, pg, _) in LIBRARY_TABLES {
            let cols = copy::sqlite_columns(&local.rt, &local.pool, &local.path, sqlite)?;
            let rows = copy::sqlite_rows_above(&local.rt, &local.pool, &local.path, (sqlite, &cols), "rowid", i64::MIN)?;
            parts.push((pg, cols, rows));
        }
        self.run(async |tx| {
            for (_, pg, _) in LIBRARY_TABLES.iter().rev() {
                sqlx::query(sqlx::AssertSqlSafe(format!("DELETE FROM {pg}"))).execute(&mut **tx).await?;
            }
            for (pg, cols, rows) in &parts {
                for mut q in copy::inserts::<Postgres>(pg, cols, rows, None) {
                    q.build().execute(&mut **tx).await?;
                }
            }
            sqlx::query_scalar(NEXT_LIBRARY_VERSION).fetch_one(&mut **tx).await
        })
    }

    /// Copies the result in `scratch` (its rows above the floors: the placeholders at the
    /// floors are not copied) with its `files` (path in the report folder, bytes), removes the
    /// earlier results of the same content, and closes `job`'s queue row. Returns the video id.
    pub fn add_result(
        &mut self,
        scratch: &ReportStore,
        files: &[(String, Vec<u8>)],
        job: &QueueJob,
        outcome: Outcome,
        why: Option<&str>,
    ) -> Result<i64, StoreError> {
        let [run_floor, video_floor, object_floor] = self.floors;
        let mut parts = Vec::new();
        for (table, under) in TABLES {
            let floor = match under {
                Under::Run(_) => run_floor,
                Under::Video(_) => video_floor,
                Under::Object(_) => object_floor,
            };
            let cols: Vec<Column> = scratch.columns(table)?.into_iter().filter(|c| !copy::numbered_by_database(table, &c.name)).collect();
            let rows = scratch.rows_above(table, &cols, under.column(), floor)?;
            parts.push((table, cols, rows));
        }
        let video = parts[1].2.first().and_then(|r| if let Cell::Integer(Some(id)) = r[0] { Some(id) } else { None });
        let Some(video) = video else {
            return Err(StoreError::Invalid { path: scratch.path().to_owned(), reason: "no video recorded to hand over".into() });
        };
        let content = job.content_sha256.clone();
        let error_line = why.map(|w| format!("attempt {}: {w}", job.attempt));
        self.run(async |tx| {
            let earlier: Vec<i64> = sqlx::query_scalar("SELECT id FROM videos WHERE content_sha256 = $1 AND id <> $2")
                .bind(&content)
                .bind(video)
                .fetch_all(&mut **tx)
                .await?;
            delete_videos(tx, &earlier).await?;
            for (table, cols, rows) in &parts {
                for mut q in copy::inserts::<Postgres>(table, cols, rows, None) {
                    q.build().execute(&mut **tx).await?;
                }
            }
            sqlx::query("UPDATE videos SET attempts = $2, earlier_errors = $3 WHERE id = $1")
                .bind(video)
                .bind(job.attempt as i64)
                .bind(&job.errors)
                .execute(&mut **tx)
                .await?;
            for (path, data) in files {
                sqlx::query("INSERT INTO files(path, video_id, data) VALUES ($1, $2, $3)")
                    .bind(path)
                    .bind(video)
                    .bind(data)
                    .execute(&mut **tx)
                    .await?;
            }
            sqlx::query(
                "UPDATE queue SET state = $2, video_id = $3, finished_at = now(), lease_owner = NULL, lease_until = NULL, \
                 errors = concat_ws(E'\\n', errors, $4) WHERE id = $1",
            )
            .bind(job.id)
            .bind(match outcome {
                Outcome::Done => "done",
                Outcome::Failed => "failed",
            })
            .bind(video)
            .bind(&error_line)
            .execute(&mut **tx)
            .await?;
            Ok(video)
        })
    }

    pub fn commit(mut self) -> Result<(), StoreError> {
        let store = self.store;
        let tx = self.tx.take().expect("a transaction until committed");
        store.rt.block_on(tx.commit()).map_err(|e| store.err(e))
    }
}

impl Drop for Commit<'_> {
    /// Rolls back on the store's runtime (sqlx's own rollback on drop needs one running, and
    /// the callers are synchronous: without this, an early return panicked in the destructor).
    fn drop(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = self.store.rt.block_on(tx.rollback());
        }
    }
}

/// Deletes videos' results: their files, objects with what hangs from them, frames,
/// navigation, and the runs (with their classes) no video refers to any more.
async fn delete_videos(tx: &mut Transaction<'static, Postgres>, ids: &[i64]) -> Result<(), sqlx::Error> {
    if ids.is_empty() {
        return Ok(());
    }
    for sql in [
        "DELETE FROM files WHERE video_id = ANY($1)",
        "DELETE FROM steps WHERE object_id IN (SELECT id FROM objects WHERE video_id = ANY($1))",
        "DELETE FROM crops WHERE object_id IN (SELECT id FROM objects WHERE video_id = ANY($1))",
        "DELETE FROM detections WHERE object_id IN (SELECT id FROM objects WHERE video_id = ANY($1))",
        "DELETE FROM objects WHERE video_id = ANY($1)",
        "DELETE FROM frames WHERE video_id = ANY($1)",
        "DELETE FROM navigation WHERE video_id = ANY($1)",
        "DELETE FROM videos WHERE id = ANY($1)",
    ] {
        sqlx::query(sql).bind(ids).execute(&mut **tx).await?;
    }
    for sql in [
        "DELETE FROM classes WHERE run_id NOT IN (SELECT run_id FROM videos)",
        "DELETE FROM runs WHERE id NOT IN (SELECT run_id FROM videos)",
    ] {
        sqlx::query(sql).execute(&mut **tx).await?;
    }
    Ok(())
}
