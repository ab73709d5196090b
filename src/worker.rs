//! A worker of an archive shared through PostgreSQL (`vip-review worker --db …`): claims a
//! video from the queue with a lease, renews the lease from a heartbeat thread while it reviews
//! the video without the class library (the expensive part, in parallel with other workers),
//! then hands the result over in one transaction under the archive's advisory lock: the class
//! library brought up to the database's version, the video's objects judged against it into a
//! scratch report.sqlite whose ids follow the database's, rows and files copied, the library
//! stored back if it changed, the queue row closed. Judging under the lock is what keeps
//! known/new consistent between workers: a video's objects are judged against every class the
//! videos committed before it made, and a class exists only if the result that made it was
//! committed — an attempt killed midway made none, so no object gets two classes made for it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::report::{NavChoice, ReportError, ReportFolder, ReportSink, DB_NAME};
use crate::review::{self, KnowledgeChoice, ReviewConfig, ReviewError};
use crate::store::pg::{Claim, Outcome, PgStore, QueueJob, MOST_ATTEMPTS};
use crate::store::{KnowledgeStore, ReportStore, StoreError};

#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Review(#[from] ReviewError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("{path}: {source}")]
    Scratch { path: PathBuf, source: std::io::Error },
    /// The review failed for a reason of the worker's own (its video was given back).
    #[error("{0}")]
    Stopped(String),
}

/// How a worker works.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// The shared database's URL.
    pub db: String,
    /// The review's settings (its inputs are not used; `out` is the scratch folder, where each
    /// video's result is put together before it is handed over; `knowledge` is off or any
    /// file: the library is the database's).
    pub review: ReviewConfig,
    /// How long a claim lasts without renewal (seconds of the database's clock); renewed every
    /// third of it.
    pub lease_s: f64,
    pub nav_tolerance_s: f64,
    /// Who holds a lease: host, process and worker thread.
    pub owner: String,
}

/// What a worker reports as it goes.
#[derive(Debug)]
pub enum WorkerEvent<'a> {
    Claimed(&'a QueueJob),
    /// Handed over (done, or failed on its last attempt); `review_s` reviewing it (judging and
    /// writing its result included), `queue_s` what the queue adds: claiming, waiting for the
    /// lock, bringing the class library up to date, copying the result, committing.
    Finished {
        job: &'a QueueJob,
        video: i64,
        outcome: Outcome,
        objects: u64,
        review_s: f64,
        queue_s: f64,
    },
    /// Failed, given back for another attempt.
    Retry {
        job: &'a QueueJob,
        why: &'a str,
    },
    /// The lease was lost (it ran out): the video is another worker's now, this result dropped.
    Lost(&'a QueueJob),
}

/// What a worker did, until the queue had nothing left.
#[derive(Clone, Debug, Default)]
pub struct WorkerSummary {
    pub done: usize,
    pub failed: usize,
    pub retried: usize,
    pub lost: usize,
    pub review_s: f64,
    pub queue_s: f64,
}

/// Who this process is, for leases: the host's name and the process id.
pub fn process_owner() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_default();
    format!("{}/{}", if host.is_empty() { "host" } else { &host }, std::process::id())
}

/// Works the queue until every video is done or failed (waiting while others hold leases that
/// may come back), calling `on` at each step.
pub fn run_worker(cfg: &WorkerConfig, on: &mut dyn FnMut(WorkerEvent)) -> Result<WorkerSummary, WorkerError> {
    let db = PgStore::connect(&cfg.db)?;
    let beat = PgStore::connect(&cfg.db)?;
    let mut library =
        Library { version: -1, path: cfg.review.out.join(format!("library-{}.sqlite", sanitize(&cfg.owner))), knowledge: None };
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", library.path.display()));
    }
    let mut summary = WorkerSummary::default();
    let poll = Duration::from_secs_f64((cfg.lease_s / 4.0).clamp(0.2, 5.0));
    loop {
        let claimed = Instant::now();
        let job = match db.claim(&cfg.owner, cfg.lease_s)? {
            Claim::Job(j) => j,
            Claim::Wait => {
                std::thread::sleep(poll);
                continue;
            }
            Claim::Empty => return Ok(summary),
        };
        on(WorkerEvent::Claimed(&job));
        let claim_s = claimed.elapsed().as_secs_f64();
        let stop = AtomicBool::new(false);
        let result = std::thread::scope(|s| {
            s.spawn(|| heartbeat(&beat, &job, cfg, &stop));
            let r = work_on(&db, &job, cfg, &mut library);
            stop.store(true, Ordering::Relaxed);
            r
        });
        match result? {
            Worked::Finished { video, outcome, objects, review_s, queue_s } => {
                match outcome {
                    Outcome::Done => summary.done += 1,
                    Outcome::Failed => summary.failed += 1,
                }
                summary.review_s += review_s;
                summary.queue_s += queue_s + claim_s;
                on(WorkerEvent::Finished { job: &job, video, outcome, objects, review_s, queue_s: queue_s + claim_s });
            }
            Worked::Retry(why) => {
                summary.retried += 1;
                on(WorkerEvent::Retry { job: &job, why: &why });
            }
            Worked::Lost => {
                summary.lost += 1;
                on(WorkerEvent::Lost(&job));
            }
        }
    }
}

/// The worker's copy of the class library: the database's version it holds (-1: changed here
/// by a result not handed over, or unknown: copied afresh), and the library open on it, kept
/// between videos while no other worker changes it.
struct Library {
    version: i64,
    path: PathBuf,
    knowledge: Option<crate::judge::knowledge::Knowledge>,
}

enum Worked {
    Finished { video: i64, outcome: Outcome, objects: u64, review_s: f64, queue_s: f64 },
    Retry(String),
    Lost,
}

fn sanitize(owner: &str) -> String {
    owner.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// Renews `job`'s lease every third of its length until `stop` (checked every 50 ms). A
/// database error is tried again at the next beat; a lease found gone ends it (the hand-over
/// checks the lease itself).
fn heartbeat(db: &PgStore, job: &QueueJob, cfg: &WorkerConfig, stop: &AtomicBool) {
    let every = Duration::from_secs_f64(cfg.lease_s / 3.0);
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        if last.elapsed() >= every {
            last = Instant::now();
            if let Ok(false) = db.heartbeat(job, &cfg.owner, cfg.lease_s) {
                return;
            }
        }
    }
}

fn work_on(db: &PgStore, job: &QueueJob, cfg: &WorkerConfig, library: &mut Library) -> Result<Worked, WorkerError> {
    let path = PathBuf::from(&job.path);
    let started = Instant::now();
    let reviewed = review::review_unjudged(&path, &cfg.review);
    let review_s = started.elapsed().as_secs_f64();
    if let Some(e) = reviewed.error() {
        // Not the video's fault (the detector, the scratch folder): given back, and the worker stops.
        let why = format!("the worker {} failed: {e}", cfg.owner);
        db.retry_later(job, &cfg.owner, &why)?;
        return Err(WorkerError::Stopped(why));
    }
    let failed = reviewed.failed().map(|s| s.error.clone().unwrap_or_default());
    if let Some(why) = &failed {
        if job.attempt < MOST_ATTEMPTS {
            return Ok(if db.retry_later(job, &cfg.owner, why)? { Worked::Retry(why.clone()) } else { Worked::Lost });
        }
    }
    let handing = Instant::now();
    let Some(mut commit) = db.begin_commit(job, &cfg.owner)? else { return Ok(Worked::Lost) };
    // The class library as the database has it now (read only when it changed).
    let judged_with_library = cfg.review.knowledge != KnowledgeChoice::Off;
    let mut mark = None;
    if judged_with_library {
        let db_version = commit.library_version()?;
        if db_version != library.version || library.knowledge.is_none() {
            // A copy that mirrors an earlier version gets what was added since, and the
            // library open on it takes that in; any other is copied afresh and opened again.
            let mirrors = library.version >= 0;
            if !mirrors {
                library.knowledge = None;
            }
            if db_version != library.version {
                commit.pull_library(&KnowledgeStore::open(&library.path)?, mirrors)?;
            }
            library.version = db_version;
            let absorbed = match library.knowledge.as_mut() {
                Some(k) => k.absorb().map_err(ReviewError::from)?,
                None => false,
            };
            if !absorbed {
                library.knowledge = None;
                let choice = ReviewConfig { knowledge: KnowledgeChoice::File(library.path.clone()), ..cfg.review.clone() };
                library.knowledge = review::open_knowledge(&choice)?;
            }
        }
        let local = KnowledgeStore::open(&library.path)?;
        mark = Some((commit.library_mark(&local)?, local, db_version));
        // (Changed here until handed over: copied afresh if the hand-over does not happen.)
        library.version = -1;
    }
    // The result, put together in a scratch report whose ids follow the database's: the
    // judging and the report's writing, which a review on one machine does too.
    let judging = Instant::now();
    let dir = cfg.review.out.join(format!("video-{}-{}", job.id, job.attempt));
    let scratch_err = |source| WorkerError::Scratch { path: dir.clone(), source };
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(scratch_err)?;
    }
    std::fs::create_dir_all(&dir).map_err(scratch_err)?;
    let review_cfg = ReviewConfig {
        knowledge: if judged_with_library { KnowledgeChoice::File(library.path.clone()) } else { KnowledgeChoice::Off },
        ..cfg.review.clone()
    };
    let nav_file = job.nav_file.as_ref().map(PathBuf::from);
    let models = review_cfg.models();
    let settings = review_cfg.settings_key(&models, nav_file.as_deref(), cfg.nav_tolerance_s, None);
    let folder = ReportFolder::open(&dir)?;
    let [run, video, object] = commit.floors;
    folder.store().seed_ids(run, video, object)?;
    let planned = folder.plan(std::slice::from_ref(&path), &|_| settings.clone(), true)?;
    let mut parameters = review_cfg.parameters();
    parameters["worker"] = serde_json::json!(cfg.owner);
    parameters["attempt"] = serde_json::json!(job.attempt);
    parameters["nav"] = serde_json::json!(job.nav_file.iter().collect::<Vec<_>>());
    parameters["nav_tolerance_s"] = serde_json::json!(cfg.nav_tolerance_s);
    let nav = NavChoice { files: nav_file.into_iter().collect(), tolerance_s: cfg.nav_tolerance_s, start_time: None };
    let with_scores = review_cfg.detector != review::DetectorChoice::None;
    let sink = ReportSink::start(folder, &parameters, &models, review_cfg.ingest.clone(), nav, &planned, with_scores)?;
    let mut sink = sink.without_pages();
    let knowledge = if judged_with_library { library.knowledge.as_mut() } else { None };
    let judged = review::judge_unjudged(&path, reviewed, knowledge, &mut sink);
    if judged.is_err() {
        library.knowledge = None;
    }
    let input = judged?;
    if let Some(k) = library.knowledge.as_mut() {
        k.settle().map_err(ReviewError::from)?;
    }
    drop(sink);
    let judge_s = judging.elapsed().as_secs_f64();
    let scratch = ReportStore::open(&dir.join(DB_NAME))?;
    let files = result_files(&dir).map_err(scratch_err)?;
    let new_version = match &mark {
        Some((mark, local, db_version)) => Some(commit.push_library(local, mark)?.unwrap_or(*db_version)),
        None => None,
    };
    let outcome = if failed.is_some() { Outcome::Failed } else { Outcome::Done };
    let video = commit.add_result(&scratch, &files, job, outcome, failed.as_deref())?;
    commit.commit()?;
    drop(scratch);
    if let Some(v) = new_version {
        library.version = v;
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Worked::Finished {
        video,
        outcome,
        objects: input.objects,
        review_s: review_s + judge_s,
        queue_s: handing.elapsed().as_secs_f64() - judge_s,
    })
}

/// The files of the result in a scratch report `dir`: everything in its object and video
/// folders but the pages, by path in the report.
fn result_files(dir: &Path) -> std::io::Result<Vec<(String, Vec<u8>)>> {
    let mut out = Vec::new();
    for top in ["objects", "videos"] {
        let Ok(entries) = std::fs::read_dir(dir.join(top)) else { continue };
        let mut folders: Vec<_> = entries.collect::<Result<_, _>>()?;
        folders.sort_by_key(|e| e.file_name());
        for folder in folders {
            if !folder.file_type()?.is_dir() {
                continue;
            }
            let mut files: Vec<_> = std::fs::read_dir(folder.path())?.collect::<Result<_, _>>()?;
            files.sort_by_key(|e| e.file_name());
            for f in files {
                let name = f.file_name().to_string_lossy().into_owned();
                if f.file_type()?.is_file() && name != "index.html" {
                    out.push((format!("{top}/{}/{name}", folder.file_name().to_string_lossy()), std::fs::read(f.path())?));
                }
            }
        }
    }
    Ok(out)
}
