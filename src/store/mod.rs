//! The SQLite files vip-review keeps (sqlx): the class library (`--knowledge`, [`KnowledgeStore`])
//! and the report database (`report/report.sqlite`, [`ReportStore`]). Every SQL statement of the
//! crate is in this module, so that another backend (PostgreSQL for bulk re-processing) can be
//! added here without touching the pipeline. sqlx is asynchronous; each store runs its own
//! single-thread runtime and offers a blocking interface, so the pipeline stays synchronous.
//! Queries are checked at run time (no `DATABASE_URL` at build time); the schemas are sqlx
//! migrations embedded from `migrations/` (build.rs reruns the build when they change).

mod copy;
mod knowledge;
pub mod pg;
mod report;

use std::path::{Path, PathBuf};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};

pub use knowledge::{KnowledgeStore, StoredClass, StoredCrop};
pub use report::{
    object_folder, ClassRow, ConditionsRow, CropRow, DetectionRow, FileStat, FrameRow, NavRow, ObjectRow, ReportStore, ResultKey, RunRow,
    Settled, StepRow, VideoRow,
};

/// The error a database operation failed with: SQLite's (through sqlx), the file system's, or
/// the migrations'. Kept whole; its message is shown once, in the variant's.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {cause}")]
    Db { path: PathBuf, cause: Cause },
    /// The file is not an SQLite database this tool can open.
    #[error("{path}: not an SQLite database we can open ({cause})")]
    NotSqlite { path: PathBuf, cause: Cause },
    /// A previous report's file could not be removed.
    #[error("{path}: cannot replace the previous report: {cause}")]
    Replace { path: PathBuf, cause: std::io::Error },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    /// The shared PostgreSQL database (`db`: its URL without the password).
    #[error("{db}: {cause}")]
    Pg { db: String, cause: Cause },
}

/// Closes a database at the end of its use (a run's end, an error, a panic unwinding): a passive
/// checkpoint copies what the write-ahead log holds into the database file (without waiting
/// for another process reading it), then the connection closes, which also removes the log when
/// no one else has the file open. Without this, dropping the pool left a small database wholly
/// in `-wal`, the main file alone an empty shell.
fn close_sqlite(rt: &tokio::runtime::Runtime, pool: &SqlitePool) {
    rt.block_on(async {
        let _ = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(pool).await;
        pool.close().await;
    });
}

/// What a kind of database file of ours is: its `PRAGMA application_id` stamp (so that no
/// other program's SQLite file is taken for ours and changed), a table only it has (files
/// written before the stamp are recognised by it), and its name in messages.
pub(crate) struct Kind {
    pub app_id: i32,
    pub table: &'static str,
    pub what: &'static str,
}

/// Opens (creating if missing) the SQLite file at `path` in WAL mode and runs `migrations`.
/// An existing file must be `kind`'s — stamped with its application id, empty, or (written
/// before the stamp) holding its migrations and its table — or it is refused untouched (looked
/// at read-only first: even switching a file to WAL changes it).
fn open_sqlite(
    path: &Path,
    migrations: &sqlx::migrate::Migrator,
    kind: &Kind,
) -> Result<(tokio::runtime::Runtime, SqlitePool), StoreError> {
    let db = |e: std::io::Error| StoreError::Db { path: path.to_owned(), cause: Box::new(e) };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(db)?;
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(db)?;
    if std::fs::metadata(path).is_ok_and(|m| m.len() > 0) {
        rt.block_on(check_kind(path, kind))?;
    }
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        // WAL + NORMAL: a committed transaction survives the process being killed (not a power
        // cut before the next checkpoint), at a fraction of FULL's fsyncs.
        .synchronous(SqliteSynchronous::Normal)
        .foreign_keys(true)
        .busy_timeout(std::time::Duration::from_secs(60));
    let pool = rt
        .block_on(SqlitePoolOptions::new().max_connections(1).connect_with(opts))
        .map_err(|e| StoreError::NotSqlite { path: path.to_owned(), cause: Box::new(e) })?;
    rt.block_on(migrations.run(&pool))
        .map_err(|e| StoreError::Invalid { path: path.to_owned(), reason: format!("not {}, or a newer one ({e})", kind.what) })?;
    // (A PRAGMA takes no bound parameter; the id is our own constant.)
    rt.block_on(sqlx::query(sqlx::AssertSqlSafe(format!("PRAGMA application_id = {}", kind.app_id))).execute(&pool))
        .map_err(|e| StoreError::Db { path: path.to_owned(), cause: Box::new(e) })?;
    Ok((rt, pool))
}

/// Whether the existing file at `path` is `kind`'s (read-only: nothing in it changes).
pub(crate) async fn check_kind(path: &Path, kind: &Kind) -> Result<(), StoreError> {
    let not_sqlite = |e: sqlx::Error| StoreError::NotSqlite { path: path.to_owned(), cause: Box::new(e) };
    let opts = SqliteConnectOptions::new().filename(path).read_only(true);
    let mut conn = sqlx::ConnectOptions::connect(&opts).await.map_err(not_sqlite)?;
    let id: i32 = sqlx::query_scalar("PRAGMA application_id").fetch_one(&mut conn).await.map_err(not_sqlite)?;
    let tables: Vec<String> = sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
        .fetch_all(&mut conn)
        .await
        .map_err(not_sqlite)?;
    let _ = sqlx::Connection::close(conn).await;
    let has = |t: &str| tables.iter().any(|n| n == t);
    let ours = id == kind.app_id || (id == 0 && (tables.is_empty() || (has("_sqlx_migrations") && has(kind.table))));
    if ours {
        return Ok(());
    }
    let mut listed: Vec<&str> = tables.iter().map(String::as_str).take(8).collect();
    if tables.len() > 8 {
        listed.push("…");
    }
    Err(StoreError::Invalid {
        path: path.to_owned(),
        reason: format!(
            "not {}: another program's SQLite database (application id {id:#x}, tables {}); refusing to change it — give another file",
            kind.what,
            if listed.is_empty() { "none".to_string() } else { listed.join(", ") }
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `sql` on the SQLite file at `path` (created if missing) and returns what `query`
    /// gives, with a plain connection of its own.
    fn sql(path: &Path, statements: &[&str], query: &str) -> i64 {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let opts = SqliteConnectOptions::new().filename(path).create_if_missing(true);
            let mut c = sqlx::ConnectOptions::connect(&opts).await.unwrap();
            for s in statements {
                sqlx::query(sqlx::AssertSqlSafe(s.to_string())).execute(&mut c).await.unwrap();
            }
            let v: i64 = sqlx::query_scalar(sqlx::AssertSqlSafe(query.to_string())).fetch_one(&mut c).await.unwrap();
            sqlx::Connection::close(c).await.unwrap();
            v
        })
    }

    /// Issue 26 item 9: someone else's SQLite file given as a class library or a report is
    /// refused, naming it, and left byte for byte as it was; our own files are stamped and
    /// reopen, and one written before the stamp is still ours.
    #[test]
    fn another_program_s_database_is_refused_untouched_and_ours_are_stamped() {
        let dir = tempfile::tempdir().unwrap();
        let theirs = dir.path().join("customers.sqlite");
        sql(
            &theirs,
            &["CREATE TABLE customers (id INTEGER PRIMARY KEY, name TEXT)", "INSERT INTO customers(name) VALUES ('Ada')"],
            "SELECT 1",
        );
        let before = std::fs::read(&theirs).unwrap();
        for e in [
            KnowledgeStore::open(&theirs).err().expect("a library refuses it"),
            ReportStore::open(&theirs).err().expect("so does a report"),
        ] {
            let m = e.to_string();
            assert!(m.contains("customers.sqlite") && m.contains("another program") && m.contains("customers"), "{m}");
        }
        let e = ReportStore::create(&theirs).err().expect("a new report does not replace it");
        assert!(e.to_string().contains("another program"), "{e}");
        assert_eq!(std::fs::read(&theirs).unwrap(), before, "not a byte changed");
        assert!(!dir.path().join("customers.sqlite-wal").exists());
        // Ours: stamped, reopened; a library is not a report.
        let lib = dir.path().join("kb.sqlite");
        drop(KnowledgeStore::open(&lib).unwrap());
        assert_eq!(sql(&lib, &[], "PRAGMA application_id"), 0x5649_504b);
        drop(KnowledgeStore::open(&lib).unwrap());
        assert!(ReportStore::open(&lib).is_err(), "a class library is not a report database");
        // A library written before the stamp (application id 0) is still ours, and gets it.
        sql(&lib, &["PRAGMA application_id = 0"], "SELECT 1");
        drop(KnowledgeStore::open(&lib).unwrap());
        assert_eq!(sql(&lib, &[], "PRAGMA application_id"), 0x5649_504b);
    }
}
