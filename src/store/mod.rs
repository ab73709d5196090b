//! The SQLite files vip-review keeps (sqlx): the class library (`--knowledge`, [`KnowledgeStore`])
//! and the report database (`report/report.sqlite`, [`ReportStore`]). Every SQL statement of the
//! crate is in this module, so that another backend (PostgreSQL for bulk re-processing) can be
//! added here without touching the pipeline. sqlx is asynchronous; each store runs its own
//! single-thread runtime and offers a blocking interface, so the pipeline stays synchronous.
//! Queries are checked at run time (no `DATABASE_URL` at build time); the schemas are sqlx
//! migrations embedded from `migrations/` (build.rs reruns the build when they change).

mod knowledge;
mod report;

use std::path::{Path, PathBuf};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};

pub use knowledge::{KnowledgeStore, StoredClass, StoredCrop};
pub use report::{
    object_folder, ClassRow, ConditionsRow, CropRow, DetectionRow, FrameRow, NavRow, ObjectRow, ReportStore, RunRow, StepRow, VideoRow,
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
}

/// Opens (creating if missing) the SQLite file at `path` in WAL mode and runs `migrations`;
/// `what` names the kind of file in the error when it is something else.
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

fn open_sqlite(path: &Path, migrations: &sqlx::migrate::Migrator, what: &str) -> Result<(tokio::runtime::Runtime, SqlitePool), StoreError> {
    let db = |e: std::io::Error| StoreError::Db { path: path.to_owned(), cause: Box::new(e) };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(db)?;
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(db)?;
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
        .map_err(|e| StoreError::Invalid { path: path.to_owned(), reason: format!("not {what}, or a newer one ({e})") })?;
    Ok((rt, pool))
}
