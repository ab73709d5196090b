//! The report database, `report/report.sqlite`: runs, videos, every analysed frame, objects with
//! their detections, crops and stop-rule trace, and the classes at the end of the run. Written
//! as the review goes, one transaction per batch of frames and one per object.

use std::path::{Path, PathBuf};

use serde::Serialize;
use sqlx::sqlite::SqlitePool;

use super::copy::{self, Cell, Column};
use super::{open_sqlite, StoreError};

static REPORT_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/report");

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct RunRow {
    pub id: i64,
    pub tool: String,
    pub started_at: String,
    pub finished_at: Option<String>,
    pub status: String,
    pub parameters: String,
    pub models: String,
    pub error: Option<String>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct VideoRow {
    pub id: i64,
    pub run_id: i64,
    pub path: String,
    pub bytes: Option<i64>,
    pub content_sha256: Option<String>,
    pub kind: Option<String>,
    pub codec: Option<String>,
    pub width: Option<i64>,
    pub height: Option<i64>,
    pub fps: Option<f64>,
    pub duration_s: Option<f64>,
    pub frames_expected: Option<i64>,
    pub start_utc: Option<String>,
    pub start_utc_source: Option<String>,
    pub nav_file: Option<String>,
    pub nav_samples: Option<i64>,
    pub status: String,
    pub frames_decoded: Option<i64>,
    pub frames_analysed: Option<i64>,
    pub seconds: Option<f64>,
    pub error: Option<String>,
    pub damage: Option<String>,
    /// What the review warns of (one message a line).
    pub warnings: Option<String>,
    /// The detector's health figures: a JSON array of [`ConditionsRow`]s.
    pub health: Option<String>,
    /// SHA-256 of the settings that change results (see `report::archive`): with
    /// `content_sha256`, what a re-run compares to skip a video already done.
    pub settings_key: Option<String>,
    /// Reviews of this content under these settings, this one included.
    pub attempts: i64,
    /// Why the earlier attempts failed, one a line.
    pub earlier_errors: Option<String>,
}

/// The detector's health figures for the whole of a video, or for one stretch of a long one
/// (kept as JSON in `videos.health`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ConditionsRow {
    /// Seconds from the video's start the figures hold for (the whole video: its first and
    /// last analysed frame).
    pub from_s: f64,
    pub to_s: f64,
    /// The usual error, and its ratio to the largest the model had on its validation footage.
    pub normal_error: Option<f32>,
    pub error_ratio: Option<f32>,
    pub threshold: Option<f32>,
    pub analysed: u64,
    pub flagged: u64,
    /// Mean share of the picture above the threshold.
    pub above_threshold: f64,
    /// Bright specks a frame and their level (none, light, heavy).
    pub specks_per_frame: Option<f32>,
    pub particles: Option<String>,
    pub overlay_excluded: f64,
    /// The picture's contrast (grey levels between its 10th and 90th percentile; absent in
    /// rows written before it was measured).
    #[serde(default)]
    pub picture_contrast: Option<f32>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct FrameRow {
    pub frame_index: i64,
    pub time_s: f64,
    pub score: Option<f64>,
    pub anomalous: bool,
    pub boxes: i64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct ObjectRow {
    pub id: i64,
    pub video_id: i64,
    pub track: i64,
    pub first_frame: i64,
    pub last_frame: i64,
    pub start_s: f64,
    pub end_s: f64,
    pub class: Option<String>,
    pub is_new: Option<bool>,
    pub probability: Option<f64>,
    pub ranked: Option<String>,
    pub confidence: Option<f64>,
    pub entropy: Option<f64>,
    pub crops_used: Option<i64>,
    pub decided_by: Option<String>,
    pub best_view_crop: Option<i64>,
    pub best_view_frame: Option<i64>,
    pub best_view_time_s: Option<f64>,
    pub latitude: Option<f64>,
    pub longitude: Option<f64>,
    pub depth_m: Option<f64>,
    pub heading_deg: Option<f64>,
    pub min_depth_m: Option<f64>,
    pub max_depth_m: Option<f64>,
    pub position_method: Option<String>,
    pub position_note: Option<String>,
    pub folder: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct DetectionRow {
    pub frame_index: i64,
    pub time_s: f64,
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
    pub score: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct CropRow {
    pub idx: i64,
    pub frame_index: i64,
    pub time_s: f64,
    pub partial: bool,
    pub file: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct StepRow {
    pub step: i64,
    pub crop: i64,
    pub class: String,
    pub probability: f64,
    pub confidence: f64,
    pub entropy: f64,
    pub action: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct NavRow {
    pub time_s: f64,
    pub latitude: f64,
    pub longitude: f64,
    pub depth_m: Option<f64>,
    pub heading_deg: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, sqlx::FromRow)]
pub struct ClassRow {
    pub name: String,
}

/// What a file's cached content key was computed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileStat {
    pub device: i64,
    pub inode: i64,
    pub bytes: i64,
    pub mtime_ns: i64,
}

/// What a video's result is filed under: its content key, or, for an input that could not be
/// read, its path.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum ResultKey {
    Content(String),
    Path(String),
}

/// What [`ReportStore::settle`] deleted: videos (by id) and the folders of their objects.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Settled {
    pub videos: Vec<i64>,
    pub object_folders: Vec<String>,
}

/// Report databases: stamped 'VIPR'.
const REPORT_KIND: super::Kind = super::Kind { app_id: 0x5649_5052, table: "runs", what: "a vip-review report database" };

/// The report database.
pub struct ReportStore {
    path: PathBuf,
    rt: tokio::runtime::Runtime,
    pool: SqlitePool,
}

/// The folder of an object, relative to the report.
pub fn object_folder(id: i64) -> String {
    format!("objects/{id:05}")
}

impl Drop for ReportStore {
    fn drop(&mut self) {
        super::close_sqlite(&self.rt, &self.pool);
    }
}

impl ReportStore {
    /// A new, empty database at `path` (a previous report's file there is replaced; a file
    /// that is not one of ours is refused, not removed).
    pub fn create(path: &Path) -> Result<Self, StoreError> {
        // (A symlink in its place is removed below as a link: what it points to is not looked at.)
        if std::fs::symlink_metadata(path).is_ok_and(|m| m.is_file() && m.len() > 0) {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| StoreError::Db { path: path.to_owned(), cause: Box::new(e) })?;
            rt.block_on(super::check_kind(path, &REPORT_KIND))?;
        }
        for suffix in ["", "-wal", "-shm"] {
            let mut p = path.as_os_str().to_owned();
            p.push(suffix);
            let p = PathBuf::from(p);
            match std::fs::remove_file(&p) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(StoreError::Replace { path: p, cause: e }),
            }
        }
        Self::open(path)
    }

    /// Opens an existing report database (or creates one).
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let (rt, pool) = open_sqlite(path, &REPORT_MIGRATIONS, &REPORT_KIND)?;
        Ok(ReportStore { path: path.to_owned(), rt, pool })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, e: impl std::error::Error + Send + Sync + 'static) -> StoreError {
        StoreError::Db { path: self.path.clone(), cause: Box::new(e) }
    }

    pub fn begin_run(&self, tool: &str, started_at: &str, parameters: &str, models: &str) -> Result<i64, StoreError> {
        self.rt
            .block_on(
                sqlx::query_scalar(
                    "INSERT INTO runs(tool, started_at, status, parameters, models) VALUES (?, ?, 'running', ?, ?) RETURNING id",
                )
                .bind(tool)
                .bind(started_at)
                .bind(parameters)
                .bind(models)
                .fetch_one(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn finish_run(&self, run: i64, finished_at: &str, status: &str, error: Option<&str>) -> Result<(), StoreError> {
        self.rt
            .block_on(
                sqlx::query("UPDATE runs SET finished_at = ?, status = ?, error = ? WHERE id = ?")
                    .bind(finished_at)
                    .bind(status)
                    .bind(error)
                    .bind(run)
                    .execute(&self.pool),
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// Records every run still `running` (and its videos still `reviewing`) as failed with the
    /// error "interrupted: …", returning those runs. Called by whoever holds the report folder's lock, so no run can
    /// still be writing: a `running` run found then died (killed, or the machine stopped).
    pub fn mark_interrupted(&self) -> Result<Vec<RunRow>, StoreError> {
        const WHY: &str = "interrupted: the process ended before the run finished (killed, or the machine stopped)";
        let dead = self
            .rt
            .block_on(sqlx::query_as::<_, RunRow>("SELECT * FROM runs WHERE status = 'running' ORDER BY id").fetch_all(&self.pool))
            .map_err(|e| self.err(e))?;
        for r in &dead {
            // (No finished_at: when it died is not known.)
            self.rt
                .block_on(
                    sqlx::query("UPDATE runs SET status = 'failed', error = COALESCE(error, ?) WHERE id = ?")
                        .bind(WHY)
                        .bind(r.id)
                        .execute(&self.pool),
                )
                .map_err(|e| self.err(e))?;
            self.fail_videos_reviewing(r.id, WHY)?;
        }
        Ok(dead)
    }

    /// Marks this run's videos still `reviewing` as failed with `why` (a run that stopped early).
    pub fn fail_videos_reviewing(&self, run: i64, why: &str) -> Result<(), StoreError> {
        self.rt
            .block_on(
                sqlx::query("UPDATE videos SET status = 'failed', error = COALESCE(error, ?) WHERE run_id = ? AND status = 'reviewing'")
                    .bind(why)
                    .bind(run)
                    .execute(&self.pool),
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// Inserts a video (its `id` is ignored) and returns its id.
    pub fn add_video(&self, v: &VideoRow) -> Result<i64, StoreError> {
        self.rt
            .block_on(
                bind_video(sqlx::query_scalar(
                    "INSERT INTO videos(run_id, path, bytes, content_sha256, kind, codec, width, height, fps, duration_s, frames_expected, start_utc, start_utc_source, nav_file, nav_samples, status, frames_decoded, frames_analysed, seconds, error, damage, warnings, health, settings_key, attempts, earlier_errors)
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
                ), v)
                .fetch_one(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    /// Rewrites a video's row (by `v.id`).
    pub fn update_video(&self, v: &VideoRow) -> Result<(), StoreError> {
        self.rt
            .block_on(
                bind_video(sqlx::query_scalar::<_, i64>(
                    "UPDATE videos SET run_id = ?, path = ?, bytes = ?, content_sha256 = ?, kind = ?, codec = ?, width = ?, height = ?, fps = ?, duration_s = ?, frames_expected = ?, start_utc = ?, start_utc_source = ?, nav_file = ?, nav_samples = ?, status = ?, frames_decoded = ?, frames_analysed = ?, seconds = ?, error = ?, damage = ?, warnings = ?, health = ?, settings_key = ?, attempts = ?, earlier_errors = ?
                     WHERE id = ? RETURNING id",
                ), v)
                .bind(v.id)
                .fetch_optional(&self.pool),
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// Every frame of a batch, in one transaction.
    pub fn add_frames(&self, video: i64, frames: &[FrameRow]) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await.map_err(|e| self.err(e))?;
            for f in frames {
                sqlx::query(
                    "INSERT OR REPLACE INTO frames(video_id, frame_index, time_s, score, anomalous, boxes) VALUES (?, ?, ?, ?, ?, ?)",
                )
                .bind(video)
                .bind(f.frame_index)
                .bind(f.time_s)
                .bind(f.score)
                .bind(f.anomalous)
                .bind(f.boxes)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    /// The id the next object will get.
    pub fn next_object_id(&self) -> Result<i64, StoreError> {
        self.rt.block_on(sqlx::query_scalar("SELECT COALESCE(MAX(id), 0) + 1 FROM objects").fetch_one(&self.pool)).map_err(|e| self.err(e))
    }

    /// An object (with its id, see [`ReportStore::next_object_id`]) with its detections, crops
    /// and trace, in one transaction.
    pub fn add_object(&self, o: &ObjectRow, detections: &[DetectionRow], crops: &[CropRow], steps: &[StepRow]) -> Result<(), StoreError> {
        let (id, folder) = (o.id, &o.folder);
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await.map_err(|e| self.err(e))?;
            sqlx::query(
                "INSERT INTO objects(id, video_id, track, first_frame, last_frame, start_s, end_s, class, is_new, probability, ranked, confidence, entropy, crops_used, decided_by,
                 best_view_crop, best_view_frame, best_view_time_s, latitude, longitude, depth_m, heading_deg, min_depth_m, max_depth_m, position_method, position_note, folder)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(o.video_id)
            .bind(o.track)
            .bind(o.first_frame)
            .bind(o.last_frame)
            .bind(o.start_s)
            .bind(o.end_s)
            .bind(&o.class)
            .bind(o.is_new)
            .bind(o.probability)
            .bind(&o.ranked)
            .bind(o.confidence)
            .bind(o.entropy)
            .bind(o.crops_used)
            .bind(&o.decided_by)
            .bind(o.best_view_crop)
            .bind(o.best_view_frame)
            .bind(o.best_view_time_s)
            .bind(o.latitude)
            .bind(o.longitude)
            .bind(o.depth_m)
            .bind(o.heading_deg)
            .bind(o.min_depth_m)
            .bind(o.max_depth_m)
            .bind(&o.position_method)
            .bind(&o.position_note)
            .bind(folder)
            .execute(&mut *tx)
            .await
            .map_err(|e| self.err(e))?;
            for d in detections {
                sqlx::query("INSERT INTO detections(object_id, frame_index, time_s, x0, y0, x1, y1, score) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
                    .bind(id)
                    .bind(d.frame_index)
                    .bind(d.time_s)
                    .bind(d.x0)
                    .bind(d.y0)
                    .bind(d.x1)
                    .bind(d.y1)
                    .bind(d.score)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            for c in crops {
                sqlx::query("INSERT INTO crops(object_id, idx, frame_index, time_s, partial, file) VALUES (?, ?, ?, ?, ?, ?)")
                    .bind(id)
                    .bind(c.idx)
                    .bind(c.frame_index)
                    .bind(c.time_s)
                    .bind(c.partial)
                    .bind(&c.file)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            for s in steps {
                sqlx::query("INSERT INTO steps(object_id, step, crop, class, probability, confidence, entropy, action) VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
                    .bind(id)
                    .bind(s.step)
                    .bind(s.crop)
                    .bind(&s.class)
                    .bind(s.probability)
                    .bind(s.confidence)
                    .bind(s.entropy)
                    .bind(&s.action)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    /// The navigation samples used for a video, in one transaction.
    pub fn add_navigation(&self, video: i64, samples: &[NavRow]) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await.map_err(|e| self.err(e))?;
            for n in samples {
                sqlx::query(
                    "INSERT INTO navigation(video_id, time_s, latitude, longitude, depth_m, heading_deg) VALUES (?, ?, ?, ?, ?, ?)",
                )
                .bind(video)
                .bind(n.time_s)
                .bind(n.latitude)
                .bind(n.longitude)
                .bind(n.depth_m)
                .bind(n.heading_deg)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    pub fn navigation(&self, video: i64) -> Result<Vec<NavRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as(
                    "SELECT time_s, latitude, longitude, depth_m, heading_deg FROM navigation WHERE video_id = ? ORDER BY time_s",
                )
                .bind(video)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    /// The class library's names at the end of a run (replacing what was recorded before).
    pub fn set_classes(&self, run: i64, names: &[String]) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await.map_err(|e| self.err(e))?;
            sqlx::query("DELETE FROM classes WHERE run_id = ?").bind(run).execute(&mut *tx).await.map_err(|e| self.err(e))?;
            for n in names {
                sqlx::query("INSERT OR IGNORE INTO classes(run_id, name) VALUES (?, ?)")
                    .bind(run)
                    .bind(n)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    /// The content key cached for the file at `path` (canonical path's bytes), if it was
    /// computed from this very file: same device, inode, size and modification time.
    pub fn file_key(&self, path: &[u8], stat: &FileStat) -> Result<Option<String>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_scalar(
                    "SELECT sha256 FROM file_keys WHERE path = ? AND device = ? AND inode = ? AND bytes = ? AND mtime_ns = ?",
                )
                .bind(path)
                .bind(stat.device)
                .bind(stat.inode)
                .bind(stat.bytes)
                .bind(stat.mtime_ns)
                .fetch_optional(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    /// Caches the content key of the file at `path` as computed from `stat`.
    pub fn put_file_key(&self, path: &[u8], stat: &FileStat, sha256: &str) -> Result<(), StoreError> {
        self.rt
            .block_on(
                sqlx::query("INSERT OR REPLACE INTO file_keys(path, device, inode, bytes, mtime_ns, sha256) VALUES (?, ?, ?, ?, ?, ?)")
                    .bind(path)
                    .bind(stat.device)
                    .bind(stat.inode)
                    .bind(stat.bytes)
                    .bind(stat.mtime_ns)
                    .bind(sha256)
                    .execute(&self.pool),
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// The videos holding a result for `key`: those with this content key, or, for an input
    /// that had none (it could not be read), those recorded under this path without one.
    pub fn videos_keyed(&self, key: &ResultKey) -> Result<Vec<VideoRow>, StoreError> {
        let q = match key {
            ResultKey::Content(c) => sqlx::query_as("SELECT * FROM videos WHERE content_sha256 = ? ORDER BY id").bind(c.as_str()),
            ResultKey::Path(p) => {
                sqlx::query_as("SELECT * FROM videos WHERE content_sha256 IS NULL AND path = ? ORDER BY id").bind(p.as_str())
            }
        };
        self.rt.block_on(q.fetch_all(&self.pool)).map_err(|e| self.err(e))
    }

    /// Leaves one result for `key`, in one transaction: the latest video `done` (else the
    /// latest attempt) stays, every other video of the key is deleted with its frames, objects
    /// and navigation, their errors kept in its `earlier_errors`. Returns what was deleted, for
    /// the caller to remove their files. Called with the report folder's lock held and no
    /// video of `key` under review.
    pub fn settle(&self, key: &ResultKey) -> Result<Settled, StoreError> {
        let rows = self.videos_keyed(key)?;
        let Some(keep) = rows.iter().rev().find(|v| v.status == "done").or(rows.last()).cloned() else {
            return Ok(Settled::default());
        };
        let gone: Vec<&VideoRow> = rows.iter().filter(|v| v.id != keep.id).collect();
        if gone.is_empty() {
            return Ok(Settled::default());
        }
        let mut errors: Vec<String> = Vec::new();
        for v in &gone {
            errors.extend(v.earlier_errors.iter().flat_map(|e| e.lines().map(str::to_string)));
            if let (Some(e), true) = (&v.error, v.status != "done") {
                errors.push(e.lines().collect::<Vec<_>>().join(" "));
            }
        }
        errors.extend(keep.earlier_errors.iter().flat_map(|e| e.lines().map(str::to_string)));
        errors.dedup();
        self.delete_videos(&gone, Some((keep.id, &errors)))
    }

    /// After the video `keep` (reviewed at `path`) is recorded: results recorded at the same
    /// path for other content — the file there has changed since — are deleted (returned as
    /// by [`ReportStore::settle`]).
    pub fn replace_at_path(&self, keep: &VideoRow) -> Result<Settled, StoreError> {
        let rows: Vec<VideoRow> = self
            .rt
            .block_on(
                sqlx::query_as("SELECT * FROM videos WHERE path = ? AND id != ? AND content_sha256 IS NOT ? ORDER BY id")
                    .bind(&keep.path)
                    .bind(keep.id)
                    .bind(&keep.content_sha256)
                    .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        self.delete_videos(&rows.iter().collect::<Vec<_>>(), None)
    }

    /// Deletes `gone` with their frames, objects and navigation in one transaction, and sets
    /// `earlier_errors` of the video kept (`keep`: its id and the errors).
    fn delete_videos(&self, gone: &[&VideoRow], keep: Option<(i64, &[String])>) -> Result<Settled, StoreError> {
        if gone.is_empty() {
            return Ok(Settled::default());
        }
        let mut settled = Settled { videos: gone.iter().map(|v| v.id).collect(), object_folders: Vec::new() };
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await.map_err(|e| self.err(e))?;
            for v in gone {
                let folders: Vec<String> = sqlx::query_scalar("SELECT folder FROM objects WHERE video_id = ? ORDER BY id")
                    .bind(v.id)
                    .fetch_all(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
                settled.object_folders.extend(folders);
                for sql in [
                    "DELETE FROM detections WHERE object_id IN (SELECT id FROM objects WHERE video_id = ?)",
                    "DELETE FROM crops WHERE object_id IN (SELECT id FROM objects WHERE video_id = ?)",
                    "DELETE FROM steps WHERE object_id IN (SELECT id FROM objects WHERE video_id = ?)",
                    "DELETE FROM objects WHERE video_id = ?",
                    "DELETE FROM frames WHERE video_id = ?",
                    "DELETE FROM navigation WHERE video_id = ?",
                    "DELETE FROM videos WHERE id = ?",
                ] {
                    sqlx::query(sql).bind(v.id).execute(&mut *tx).await.map_err(|e| self.err(e))?;
                }
            }
            if let Some((id, errors)) = keep {
                sqlx::query("UPDATE videos SET earlier_errors = ? WHERE id = ?")
                    .bind((!errors.is_empty()).then(|| errors.join("\n")))
                    .bind(id)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })?;
        Ok(settled)
    }

    /// The result keys that more than one video holds a result for (see
    /// [`ReportStore::settle`]).
    pub fn unsettled_keys(&self) -> Result<Vec<ResultKey>, StoreError> {
        let content: Vec<String> = self
            .rt
            .block_on(
                sqlx::query_scalar(
                    "SELECT content_sha256 FROM videos WHERE content_sha256 IS NOT NULL GROUP BY content_sha256 HAVING count(*) > 1 ORDER BY min(id)",
                )
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        let paths: Vec<String> = self
            .rt
            .block_on(
                sqlx::query_scalar(
                    "SELECT path FROM videos WHERE content_sha256 IS NULL GROUP BY path HAVING count(*) > 1 ORDER BY min(id)",
                )
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        Ok(content.into_iter().map(ResultKey::Content).chain(paths.into_iter().map(ResultKey::Path)).collect())
    }

    /// Each video's count of frames flagged anomalous (videos without any left out).
    pub fn anomalous_frames(&self) -> Result<std::collections::BTreeMap<i64, i64>, StoreError> {
        let rows: Vec<(i64, i64)> = self
            .rt
            .block_on(sqlx::query_as("SELECT video_id, count(*) FROM frames WHERE anomalous GROUP BY video_id").fetch_all(&self.pool))
            .map_err(|e| self.err(e))?;
        Ok(rows.into_iter().collect())
    }

    /// The object ids in the database (for removing files of objects it no longer holds).
    pub fn object_ids(&self) -> Result<Vec<i64>, StoreError> {
        self.rt.block_on(sqlx::query_scalar("SELECT id FROM objects ORDER BY id").fetch_all(&self.pool)).map_err(|e| self.err(e))
    }

    /// SQLite's `PRAGMA integrity_check`: "ok", or what is wrong.
    pub fn integrity_check(&self) -> Result<String, StoreError> {
        let rows: Vec<String> =
            self.rt.block_on(sqlx::query_scalar("PRAGMA integrity_check").fetch_all(&self.pool)).map_err(|e| self.err(e))?;
        Ok(rows.join("; "))
    }

    pub fn runs(&self) -> Result<Vec<RunRow>, StoreError> {
        self.rt.block_on(sqlx::query_as("SELECT * FROM runs ORDER BY id").fetch_all(&self.pool)).map_err(|e| self.err(e))
    }

    pub fn videos(&self) -> Result<Vec<VideoRow>, StoreError> {
        self.rt.block_on(sqlx::query_as("SELECT * FROM videos ORDER BY id").fetch_all(&self.pool)).map_err(|e| self.err(e))
    }

    pub fn frames(&self, video: i64) -> Result<Vec<FrameRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as("SELECT frame_index, time_s, score, anomalous, boxes FROM frames WHERE video_id = ? ORDER BY frame_index")
                    .bind(video)
                    .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn objects(&self) -> Result<Vec<ObjectRow>, StoreError> {
        self.rt.block_on(sqlx::query_as("SELECT * FROM objects ORDER BY id").fetch_all(&self.pool)).map_err(|e| self.err(e))
    }

    pub fn detections(&self, object: i64) -> Result<Vec<DetectionRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as(
                    "SELECT frame_index, time_s, x0, y0, x1, y1, score FROM detections WHERE object_id = ? ORDER BY frame_index, id",
                )
                .bind(object)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn crops(&self, object: i64) -> Result<Vec<CropRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as("SELECT idx, frame_index, time_s, partial, file FROM crops WHERE object_id = ? ORDER BY idx")
                    .bind(object)
                    .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn steps(&self, object: i64) -> Result<Vec<StepRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as(
                    "SELECT step, crop, class, probability, confidence, entropy, action FROM steps WHERE object_id = ? ORDER BY step",
                )
                .bind(object)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn classes(&self, run: i64) -> Result<Vec<ClassRow>, StoreError> {
        self.rt
            .block_on(sqlx::query_as("SELECT name FROM classes WHERE run_id = ? ORDER BY name").bind(run).fetch_all(&self.pool))
            .map_err(|e| self.err(e))
    }
}

fn bind_video<'q, O>(
    q: sqlx::query::QueryScalar<'q, sqlx::Sqlite, O, sqlx::sqlite::SqliteArguments>,
    v: &'q VideoRow,
) -> sqlx::query::QueryScalar<'q, sqlx::Sqlite, O, sqlx::sqlite::SqliteArguments> {
    q.bind(v.run_id)
        .bind(&v.path)
        .bind(v.bytes)
        .bind(&v.content_sha256)
        .bind(&v.kind)
        .bind(&v.codec)
        .bind(v.width)
        .bind(v.height)
        .bind(v.fps)
        .bind(v.duration_s)
        .bind(v.frames_expected)
        .bind(&v.start_utc)
        .bind(&v.start_utc_source)
        .bind(&v.nav_file)
        .bind(v.nav_samples)
        .bind(&v.status)
        .bind(v.frames_decoded)
        .bind(v.frames_analysed)
        .bind(v.seconds)
        .bind(&v.error)
        .bind(&v.damage)
        .bind(&v.warnings)
        .bind(&v.health)
        .bind(&v.settings_key)
        .bind(v.attempts)
        .bind(&v.earlier_errors)
}

/// Rows moved to and from the shared database (`super::pg`), column by column.
impl ReportStore {
    /// The columns of `table` as this database declares them.
    pub(super) fn columns(&self, table: &str) -> Result<Vec<Column>, StoreError> {
        copy::sqlite_columns(&self.rt, &self.pool, &self.path, table)
    }

    /// The rows of `table` whose `column` is above `floor`.
    pub(super) fn rows_above(&self, table: &str, cols: &[Column], column: &str, floor: i64) -> Result<Vec<Vec<Cell>>, StoreError> {
        copy::sqlite_rows_above(&self.rt, &self.pool, &self.path, (table, cols), column, floor)
    }

    /// Inserts every part's rows, in one transaction.
    pub(super) fn insert_rows(&self, parts: &[copy::TableRows]) -> Result<(), StoreError> {
        copy::sqlite_insert(&self.rt, &self.pool, &self.path, parts, &|_| None)
    }

    /// Makes the ids this database gives next follow `run`, `video` and `object` (those of a
    /// shared database, so that a worker's result keeps its ids there): a placeholder row at
    /// each (SQLite numbers a row one above the highest), left out when the result is copied.
    pub fn seed_ids(&self, run: i64, video: i64, object: i64) -> Result<(), StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                if run > 0 {
                    sqlx::query("INSERT INTO runs(id, tool, started_at, status, parameters, models) VALUES (?, 'id floor', '', 'finished', '{}', '{}')")
                        .bind(run)
                        .execute(&mut *tx)
                        .await?;
                }
                if video > 0 {
                    sqlx::query("INSERT INTO videos(id, run_id, path, status) VALUES (?, ?, '', 'failed')").bind(video).bind(run).execute(&mut *tx).await?;
                }
                if object > 0 {
                    sqlx::query("INSERT INTO objects(id, video_id, track, first_frame, last_frame, start_s, end_s, folder) VALUES (?, ?, 0, 0, 0, 0, 0, '')")
                        .bind(object)
                        .bind(video)
                        .execute(&mut *tx)
                        .await?;
                }
                tx.commit().await
            })
            .map_err(|e| self.err(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_round_trips_and_objects_get_their_folders() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("report.sqlite");
        let s = ReportStore::create(&p).unwrap();
        let run = s.begin_run("vip-review test", "2026-12-15T00:00:00Z", "{}", "[]").unwrap();
        let mut v =
            VideoRow { run_id: run, path: "a, \"b\".mp4".into(), status: "reviewing".into(), fps: Some(25.0), ..Default::default() };
        v.id = s.add_video(&v).unwrap();
        s.add_frames(
            v.id,
            &[
                FrameRow { frame_index: 0, time_s: 0.0, score: Some(3.5), anomalous: false, boxes: 0 },
                FrameRow { frame_index: 5, time_s: 0.2, score: None, anomalous: true, boxes: 2 },
            ],
        )
        .unwrap();
        let o = ObjectRow {
            video_id: v.id,
            track: 7,
            first_frame: 5,
            last_frame: 10,
            start_s: 0.2,
            end_s: 0.4,
            class: Some("crab".into()),
            is_new: Some(true),
            ..Default::default()
        };
        let d = DetectionRow { frame_index: 5, time_s: 0.2, x0: 1.0, y0: 2.0, x1: 30.0, y1: 40.0, score: 99.0 };
        let step =
            StepRow { step: 0, crop: 0, class: "crab".into(), probability: 0.7, confidence: 1.5, entropy: 0.3, action: "new".into() };
        let id = s.next_object_id().unwrap();
        assert_eq!(id, 1);
        s.add_object(&ObjectRow { id, folder: object_folder(id), ..o.clone() }, std::slice::from_ref(&d), &[], std::slice::from_ref(&step))
            .unwrap();
        assert_eq!(s.next_object_id().unwrap(), 2);
        s.add_object(&ObjectRow { id: 2, track: 8, folder: object_folder(2), ..o.clone() }, &[], &[], &[]).unwrap();
        // An object with a taken id is refused and leaves nothing behind.
        assert!(s.add_object(&ObjectRow { id: 2, track: 9, folder: object_folder(2), ..o }, &[DetectionRow::default()], &[], &[]).is_err());
        assert!(s.detections(2).unwrap().is_empty());
        v.status = "done".into();
        v.frames_analysed = Some(2);
        s.update_video(&v).unwrap();
        s.set_classes(run, &["crab".into(), "crab".into(), "unknown-0001".into()]).unwrap();
        s.finish_run(run, "2026-12-15T00:01:00Z", "finished", None).unwrap();
        drop(s);
        let s = ReportStore::open(&p).unwrap();
        assert_eq!(s.runs().unwrap()[0].status, "finished");
        assert_eq!(s.videos().unwrap(), vec![v.clone()]);
        assert_eq!(s.frames(v.id).unwrap().len(), 2);
        let objs = s.objects().unwrap();
        assert_eq!(objs[0].folder, "objects/00001");
        assert_eq!(objs[0].class.as_deref(), Some("crab"));
        assert_eq!(s.detections(id).unwrap(), vec![d]);
        assert_eq!(s.steps(id).unwrap(), vec![step]);
        assert_eq!(s.classes(run).unwrap().len(), 2);
        // A new report replaces the previous one.
        drop(s);
        assert!(ReportStore::create(&p).unwrap().objects().unwrap().is_empty());
    }
}
