//! The `vip-review` command line: parses arguments, calls the library, prints, sets the exit
//! code. Exit codes: 0 success, 1 failure, 2 usage error (clap), 3 some inputs unreadable.

mod args;
#[path = "../shared/mod.rs"]
mod shared;

use std::process::ExitCode;

use anyhow::{bail, Context, Result};

use args::{ClassAction, ClassesArgs, Cli, Command, EnqueueArgs, RenderArgs, ReviewArgs, ReviewOptions, WorkerArgs};
use vip_review::ingest::{IngestOptions, Sampling};
use vip_review::report::archive::{Action, Planned};
use vip_review::report::{NavChoice, ReportFolder, ReportSink};
use vip_review::review::{default_knowledge_path, review_with, DetectorChoice, KnowledgeChoice, ReviewConfig};

fn main() -> ExitCode {
    shared::start(run)
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Some(Command::Classes(args)) => run_classes(args),
        Some(Command::Render(args)) => run_render(args),
        Some(Command::Enqueue(args)) => run_enqueue(args),
        Some(Command::Worker(args)) => run_worker(args, cli.quiet),
        None => run_review(cli.review, cli.quiet),
    }
}

/// The most decoder threads asked for (each holds frames: a hundred thousand exhausted memory).
const MAX_THREADS: usize = 256;

/// The ingest options and detector the review options ask for, checked.
fn review_options(opts: &ReviewOptions) -> Result<(IngestOptions, DetectorChoice)> {
    let sampling = match (opts.every, opts.fps) {
        (Some(0), _) => bail!("--every must be at least 1"),
        (Some(n), _) => Sampling::Every(n),
        (None, Some(f)) if !(f > 0.0) => bail!("--fps must be positive"),
        (None, Some(f)) => Sampling::Fps(f),
        (None, None) => Sampling::Fps(vip_review::review::DEFAULT_ANALYSIS_FPS),
    };
    if opts.threads > MAX_THREADS {
        bail!("--threads {}: at most {MAX_THREADS}", opts.threads);
    }
    if !(opts.stills_interval > 0.0) {
        bail!("--stills-interval must be positive");
    }
    if !(opts.nav_tolerance >= 0.0) {
        bail!("--nav-tolerance must be zero or positive");
    }
    if !(opts.stretch > 0.0) {
        bail!("--stretch must be positive");
    }
    let ingest = IngestOptions {
        sampling,
        size: opts.size,
        threads: opts.threads,
        stills_interval_s: opts.stills_interval,
        decode_all: opts.decode_all,
    };
    let detector = match (&opts.model, opts.no_detector, opts.with_bank) {
        (Some(p), _, _) => DetectorChoice::Model(p.clone()),
        (None, true, _) => DetectorChoice::None,
        (None, false, true) => DetectorChoice::SelfFitWithBank,
        (None, false, false) => DetectorChoice::SelfFit,
    };
    Ok((ingest, detector))
}

fn run_review(args: ReviewArgs, quiet: bool) -> Result<ExitCode> {
    let out = args.out.context("--out is required")?;
    let (ingest, detector) = review_options(&args.opts)?;
    if args.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let mut jobs = args.jobs;
    if let Some(most) = vip_review::review::jobs_memory_allows().filter(|&m| m < jobs) {
        eprintln!("note: --jobs {jobs}: the memory available holds {most} (up to 300 MiB a job); reviewing {most} at once");
        jobs = most;
    }
    // Folders of videos and manifests stand for the videos in them.
    let expanded = vip_review::ingest::archive::expand(&args.inputs);
    for n in &expanded.notes {
        eprintln!("note: {}", shared::printable(n));
    }
    for e in &expanded.errors {
        eprintln!("error: {}", shared::printable(&e.to_string()));
    }
    let inputs = expanded.inputs;
    let nav_tolerance = args.opts.nav_tolerance;
    if args.nav.len() > 1 && args.nav.len() != inputs.len() {
        bail!("--nav: give one navigation log for all inputs or one per input ({} logs for {} inputs)", args.nav.len(), inputs.len());
    }
    let start_time = match &args.start_time {
        Some(t) => Some(vip_review::timefmt::parse_iso8601(t).map_err(|e| anyhow::anyhow!("--start-time '{t}': {e}"))?),
        None => None,
    };
    // A log that cannot be read at all stops the run before hours of review (a log whose
    // wall-clock times need a start the video lacks is reported per video instead).
    for p in &args.nav {
        if let Err(e) = vip_review::nav::NavLog::read(p, Some(start_time.unwrap_or(0.0)), nav_tolerance) {
            bail!("{e}");
        }
    }
    let mut cfg = ReviewConfig {
        inputs,
        out: out.clone(),
        ingest,
        quiet,
        knowledge: match (args.knowledge, args.no_knowledge) {
            (Some(p), _) => KnowledgeChoice::File(p),
            (None, true) => KnowledgeChoice::InMemory,
            (None, false) => KnowledgeChoice::File(default_knowledge_path(&out)),
        },
        detector,
        stretch_s: args.opts.stretch,
        jobs,
        tuning: Default::default(),
    };
    let mut nav = NavChoice { files: args.nav, tolerance_s: nav_tolerance, start_time };
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("{}: cannot create the report folder: {e}", out.display()))?;
    // One run writes a report folder at a time (held to the end of the run).
    let _lock = vip_review::files::FolderLock::acquire(&out)?;
    let folder = ReportFolder::open(&out)?;
    for r in &folder.interrupted {
        eprintln!(
            "note: {}: the run into this folder started {} was interrupted; what it had not finished is reviewed again",
            out.display(),
            r.started_at
        );
    }
    // What each input's result is keyed by, and which are done already.
    let planning = std::time::Instant::now();
    let models = cfg.models();
    let nav_of = |i: usize| vip_review::report::nav_for(&nav.files, i);
    let planned = folder.plan(&cfg.inputs, &|i| cfg.settings_key(&models, nav_of(i), nav.tolerance_s, nav.start_time), args.force)?;
    let mut skipped = Vec::new();
    for p in &planned {
        match &p.action {
            Action::Skip { path, .. } => {
                let same = if *path == p.path.display().to_string() { String::new() } else { format!(" (as {path})") };
                skipped.push(serde_json::json!({ "input": p.path.display().to_string(), "reviewed_as": path }));
                if !quiet {
                    eprintln!(
                        "skipped: {}: already in the report with these settings{}",
                        shared::printable(&p.path.display().to_string()),
                        shared::printable(&same)
                    );
                }
            }
            Action::Repeat { of } => {
                eprintln!(
                    "note: {}: the same content as {}, reviewed once",
                    shared::printable(&p.path.display().to_string()),
                    shared::printable(&of.display().to_string())
                );
            }
            Action::Review { .. } => {}
        }
    }
    let to_review: Vec<Planned> = planned.iter().filter(|p| matches!(p.action, Action::Review { .. })).cloned().collect();
    if !skipped.is_empty() {
        println!(
            "{}: {} of {} inputs already reviewed with these settings, skipped ({:.2} s to check); {} to review",
            out.display(),
            skipped.len(),
            planned.len(),
            planning.elapsed().as_secs_f64(),
            to_review.len()
        );
    }
    // The per-input logs and the first input's start go with the inputs that are reviewed.
    if nav.files.len() > 1 {
        nav.files =
            planned.iter().zip(&nav.files).filter(|(p, _)| matches!(p.action, Action::Review { .. })).map(|(_, f)| f.clone()).collect();
    }
    if planned.first().is_some_and(|p| !matches!(p.action, Action::Review { .. })) {
        nav.start_time = None;
    }
    cfg.inputs = to_review.iter().map(|p| p.path.clone()).collect();
    let with_scores = cfg.detector != DetectorChoice::None;
    let mut parameters = cfg.parameters();
    parameters["nav"] = serde_json::json!(nav.files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>());
    parameters["nav_tolerance_s"] = serde_json::json!(nav.tolerance_s);
    parameters["start_time"] = serde_json::json!(nav.start_time.map(|t| vip_review::timefmt::format_timestamp(t, 3)));
    parameters["force"] = serde_json::json!(args.force);
    parameters["skipped"] = serde_json::json!(skipped);
    let mut report = ReportSink::start(folder, &parameters, &models, cfg.ingest.clone(), nav, &to_review, with_scores)?;
    let summary = review_with(&cfg, &mut report)?;
    for input in &summary.inputs {
        match &input.error {
            Some(e) if input.frames_decoded == 0 => eprintln!("error: {}", shared::printable(e)),
            Some(e) => eprintln!("error after {} frames: {}", input.frames_decoded, shared::printable(e)),
            None => {}
        }
        for w in input.health.iter().flat_map(|h| &h.warnings) {
            eprintln!("warning: {}", shared::printable(&format!("{}: {w}", input.path.display())));
        }
        if let Some(fit) = &input.fit {
            println!(
                "{}: detector fitted to this footage: {} frames read, {} of {} training steps (one per {} of the {} frames to analyse, {}–{}) in {:.1} s, {:.1} s in all; threshold {:.1} (normal error {:.1})",
                input.path.display(),
                fit.frames,
                fit.steps,
                fit.planned_steps,
                vip_review::novelty::selffit::ANALYSED_FRAMES_PER_STEP,
                fit.frames_to_score,
                vip_review::novelty::selffit::MIN_FIT_STEPS,
                vip_review::novelty::selffit::MAX_FIT_STEPS,
                fit.train_seconds,
                fit.seconds,
                fit.threshold,
                fit.normal_error
            );
        }
        if !input.stretches.is_empty() {
            let t: Vec<f32> = input.stretches.iter().map(|c| c.threshold).collect();
            let lo = t.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = t.iter().copied().fold(0.0f32, f32::max);
            let overlays = input.stretches.iter().filter(|c| c.overlay_excluded > 0.0).count();
            println!(
                "{}: {} stretches of about {:.0} s, each with its own threshold ({:.1}–{:.1}); an overlay excluded in {} of them; learnt in {:.1} s",
                input.path.display(),
                input.stretches.len(),
                input.stretches[0].to_s - input.stretches[0].from_s,
                lo,
                hi,
                overlays,
                input.stretches.iter().map(|c| c.seconds).sum::<f64>()
            );
        }
        if let Some(info) = &input.info {
            println!(
                "{}: {} frames{}, {} analysed, {} anomalous, {} boxes, {} objects ({}x{} {}, {:.1} s) in {:.1} s ({:.0} frames/s); damage: {}",
                input.path.display(),
                input.frames_decoded,
                match input.frames_skipped {
                    0 => " decoded".to_string(),
                    n => format!(" read ({n} not decoded: non-reference frames the sampling does not take)"),
                },
                input.frames_analysed,
                input.frames_anomalous,
                input.detections,
                input.objects,
                info.width,
                info.height,
                info.codec,
                info.duration_s.unwrap_or(0.0),
                input.seconds,
                input.decode_fps,
                input.damage.summary()
            );
            if input.objects > 0 && summary.knowledge.is_some() {
                println!(
                    "{}: {} objects: {} known, {} new (now classes)",
                    input.path.display(),
                    input.objects,
                    input.objects_known,
                    input.objects_new
                );
            }
        }
    }
    if let Some(k) = &summary.knowledge {
        println!(
            "class library {}: {} classes ({} at start), {} full trainings, {} classes added incrementally, {:.1} s waited",
            k.path.as_ref().map_or("(in memory)".to_string(), |p| p.display().to_string()),
            k.classes.len(),
            k.classes_at_start,
            k.retrainings,
            k.extensions,
            k.wait_seconds
        );
    }
    println!(
        "report: {} (database {}, exports objects.csv, tracks.viame.csv, occurrences.csv; summary review.json)",
        cfg.out.join("index.html").display(),
        cfg.out.join(vip_review::report::DB_NAME).display()
    );
    Ok(if summary.failed_inputs() > 0 || !expanded.errors.is_empty() { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

fn run_render(args: RenderArgs) -> Result<ExitCode> {
    if let (Some(db), Some(out)) = (&args.db, &args.out) {
        return run_render_db(db, out);
    }
    let report = args.report.context("give the report folder, or --db and --out")?;
    let db = report.join(vip_review::report::DB_NAME);
    if !db.is_file() {
        bail!("{}: no report database here (expected {})", report.display(), db.display());
    }
    let _lock = vip_review::files::FolderLock::acquire(&report)?;
    let store = vip_review::store::ReportStore::open(&db)?;
    for r in store.mark_interrupted()? {
        eprintln!(
            "note: {}: run {} (started {}) was interrupted; the report shows what it committed",
            report.display(),
            r.id,
            r.started_at
        );
    }
    vip_review::report::render(&report, &store)?;
    let objects = store.objects()?.len();
    println!("{}: rendered index.html, {objects} object pages and the exports from {}", report.display(), db.display());
    Ok(ExitCode::SUCCESS)
}

/// `render --db URL --out DIR`: the archive's report from the shared database.
fn run_render_db(url: &str, out: &std::path::Path) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let pg = vip_review::store::pg::PgStore::connect(url)?;
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("{}: cannot create the report folder: {e}", out.display()))?;
    let _lock = vip_review::files::FolderLock::acquire(out)?;
    let written = vip_review::report::render_from_db(&pg, out)?;
    let counts = pg.counts()?;
    println!(
        "{}: the report of {} ({} videos: {} done, {} failed; {} objects) in {:.1} s",
        out.join("index.html").display(),
        pg.shown(),
        written.videos,
        counts.done,
        counts.failed,
        written.objects,
        started.elapsed().as_secs_f64()
    );
    if counts.queued + counts.leased > 0 {
        println!(
            "note: {} videos are still waiting or under review; render again when the workers are done",
            counts.queued + counts.leased
        );
    }
    Ok(if counts.failed > 0 { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

fn run_enqueue(args: EnqueueArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let expanded = vip_review::ingest::archive::expand(&args.inputs);
    for n in &expanded.notes {
        eprintln!("note: {}", shared::printable(n));
    }
    for e in &expanded.errors {
        eprintln!("error: {}", shared::printable(&e.to_string()));
    }
    if args.nav.len() > 1 && args.nav.len() != expanded.inputs.len() {
        bail!(
            "--nav: give one navigation log for all inputs or one per input ({} logs for {} inputs)",
            args.nav.len(),
            expanded.inputs.len()
        );
    }
    let pg = vip_review::store::pg::PgStore::connect(&args.db)?;
    let keys = vip_review::report::archive::KeyCache::open_default()?;
    let mut items = Vec::new();
    let mut unreadable = expanded.errors.len();
    for (i, input) in expanded.inputs.iter().enumerate() {
        let Some(content) = keys.content_key(input)? else {
            eprintln!("error: {}: cannot be read; not queued", shared::printable(&input.display().to_string()));
            unreadable += 1;
            continue;
        };
        // Workers find the video at this path: absolute, as they may start elsewhere.
        let path = std::path::absolute(input).unwrap_or_else(|_| input.clone());
        let nav = vip_review::report::nav_for(&args.nav, i)
            .map(|p| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string());
        items.push((path.display().to_string(), content, nav));
    }
    let done = pg.enqueue(&items, args.force)?;
    let counts = pg.counts()?;
    println!(
        "{}: {} videos queued, {} already there (waiting, under review, done or failed){}; the queue: {} waiting, {} under review, {} done, {} failed ({:.2} s)",
        pg.shown(),
        done.added,
        done.present,
        if done.requeued > 0 { format!(", {} queued again", done.requeued) } else { String::new() },
        counts.queued,
        counts.leased,
        counts.done,
        counts.failed,
        started.elapsed().as_secs_f64()
    );
    Ok(if unreadable > 0 { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

/// The video each worker thread holds a lease on, with the lease's owner.
type Held = std::sync::Arc<std::sync::Mutex<Vec<Option<(vip_review::store::pg::QueueJob, String)>>>>;

fn run_worker(args: WorkerArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::worker::{WorkerConfig, WorkerEvent};
    let (ingest, detector) = review_options(&args.opts)?;
    if args.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    if !(args.lease >= 1.0) {
        bail!("--lease must be at least 1 second");
    }
    let mut jobs = args.jobs;
    if let Some(most) = vip_review::review::jobs_memory_allows().filter(|&m| m < jobs) {
        eprintln!("note: --jobs {jobs}: the memory available holds {most} (up to 300 MiB a job); reviewing {most} at once");
        jobs = most;
    }
    let _temp;
    let scratch = match &args.scratch {
        Some(d) => {
            std::fs::create_dir_all(d).map_err(|e| anyhow::anyhow!("{}: cannot create the scratch folder: {e}", d.display()))?;
            d.clone()
        }
        None => {
            _temp = tempfile::Builder::new().prefix("vip-worker-").tempdir().context("cannot create a scratch folder")?;
            _temp.path().to_owned()
        }
    };
    let owner = vip_review::worker::process_owner();
    let configs: Vec<WorkerConfig> = (0..jobs)
        .map(|j| {
            let name = if jobs > 1 { format!("{owner}/{j}") } else { owner.clone() };
            let out = scratch.join(format!("job-{j}"));
            WorkerConfig {
                db: args.db.clone(),
                review: ReviewConfig {
                    inputs: Vec::new(),
                    out,
                    ingest: ingest.clone(),
                    quiet: true,
                    detector: detector.clone(),
                    knowledge: if args.no_knowledge { KnowledgeChoice::Off } else { KnowledgeChoice::InMemory },
                    stretch_s: args.opts.stretch,
                    jobs: 1,
                    tuning: Default::default(),
                },
                lease_s: args.lease,
                nav_tolerance_s: args.opts.nav_tolerance,
                owner: name,
            }
        })
        .collect();
    for c in &configs {
        std::fs::create_dir_all(&c.review.out).map_err(|e| anyhow::anyhow!("{}: {e}", c.review.out.display()))?;
    }
    // Asked to stop (SIGTERM from a scheduler's pre-emption or time limit, Ctrl-C): the videos
    // under review go back to the queue without counting the attempt, then the process exits.
    let held: Held = std::sync::Arc::new(std::sync::Mutex::new(vec![None; jobs]));
    {
        let (held, url, owner) = (held.clone(), args.db.clone(), owner.clone());
        let mut signals = signal_hook::iterator::Signals::new([signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT])?;
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                let jobs: Vec<_> = held.lock().map(|h| h.iter().flatten().cloned().collect()).unwrap_or_default();
                if !jobs.is_empty() {
                    eprintln!("{owner}: stopped by signal {sig}; giving back {} videos under review", jobs.len());
                    match vip_review::store::pg::PgStore::connect(&url) {
                        Ok(db) => {
                            for (job, who) in jobs {
                                let _ = db.release(&job, &who, &format!("its worker {who} was stopped (signal {sig})"));
                            }
                        }
                        Err(e) => eprintln!("error: {e}: the videos come back when their leases run out"),
                    }
                }
                std::process::exit(128 + sig);
            }
        });
    }
    let started = std::time::Instant::now();
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = configs
            .iter()
            .enumerate()
            .map(|(slot, c)| {
                let held = held.clone();
                let hold = move |job: Option<&vip_review::store::pg::QueueJob>| {
                    if let Ok(mut h) = held.lock() {
                        h[slot] = job.map(|j| (j.clone(), c.owner.clone()));
                    }
                };
                s.spawn(move || {
                    vip_review::worker::run_worker(c, &mut |e| match e {
                        WorkerEvent::Claimed(j) => {
                            hold(Some(j));
                            if !quiet {
                                eprintln!("{}: reviewing {} (attempt {})", c.owner, shared::printable(&j.path), j.attempt)
                            }
                        }
                        WorkerEvent::Finished { job, video, outcome, objects, review_s, queue_s } => {
                            hold(None);
                            println!(
                                "{}: {} {:?}: video {video}, {objects} objects; {review_s:.1} s reviewing, {queue_s:.2} s claiming and handing over",
                                c.owner,
                                shared::printable(&job.path),
                                outcome
                            )
                        }
                        WorkerEvent::Retry { job, why } => {
                            hold(None);
                            eprintln!("{}: {} failed (attempt {}), given back: {}", c.owner, shared::printable(&job.path), job.attempt, shared::printable(why))
                        }
                        WorkerEvent::Lost(job) => {
                            hold(None);
                            eprintln!("{}: {}: the lease ran out before the result was handed over; the video is another worker's now", c.owner, shared::printable(&job.path))
                        }
                    })
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a worker thread panicked")).collect()
    });
    let mut total = vip_review::worker::WorkerSummary::default();
    let mut failed_workers = 0;
    for r in results {
        match r {
            Ok(s) => {
                total.done += s.done;
                total.failed += s.failed;
                total.retried += s.retried;
                total.lost += s.lost;
                total.review_s += s.review_s;
                total.queue_s += s.queue_s;
            }
            Err(e) => {
                eprintln!("error: {}", shared::printable(&e.to_string()));
                failed_workers += 1;
            }
        }
    }
    println!(
        "worker {owner}: {} videos done, {} failed for good, {} attempts given back, {} leases lost, in {:.1} s; queue overhead {:.2} s against {:.1} s reviewing ({:.2} %)",
        total.done,
        total.failed,
        total.retried,
        total.lost,
        started.elapsed().as_secs_f64(),
        total.queue_s,
        total.review_s,
        if total.review_s > 0.0 { 100.0 * total.queue_s / total.review_s } else { 0.0 }
    );
    Ok(if failed_workers > 0 {
        ExitCode::FAILURE
    } else if total.failed > 0 {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn run_classes(args: ClassesArgs) -> Result<ExitCode> {
    use vip_review::store::KnowledgeStore;
    let action = args.action.unwrap_or(ClassAction::List);
    if let Some(url) = &args.db {
        // The shared library, copied into a file of its own under the archive's lock, changed
        // there and stored back whole.
        let pg = vip_review::store::pg::PgStore::connect(url)?;
        let temp = tempfile::tempdir().context("cannot create a temporary folder")?;
        let store = KnowledgeStore::open(&temp.path().join("library.sqlite"))?;
        let mut edit = pg.begin_library_edit()?;
        edit.pull_library(&store, false)?;
        let changed = class_action(&store, pg.shown(), action)?;
        if changed {
            let version = edit.replace_library(&store)?;
            edit.commit()?;
            println!("{}: the class library is now version {version}", pg.shown());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let path = args.knowledge.unwrap_or_else(|| default_knowledge_path(std::path::Path::new(".")));
    if !path.exists() {
        bail!("{}: no class library here (a review creates it; --knowledge names another)", path.display());
    }
    let store = KnowledgeStore::open(&path)?;
    class_action(&store, &path.display().to_string(), action)?;
    Ok(ExitCode::SUCCESS)
}

/// Carries out `action` on the library `store` (named `name` in what is printed); whether it
/// changed the library.
fn class_action(store: &vip_review::store::KnowledgeStore, name: &str, action: ClassAction) -> Result<bool> {
    match action {
        ClassAction::List => {
            let classes = store.classes()?;
            println!("{name}: {} classes", classes.len());
            println!("{:<24} {:>7} {:>6}  {:<20}  first seen", "class", "objects", "crops", "created");
            for c in classes {
                let first = match (&c.first_video, c.first_time_s) {
                    (Some(v), Some(t)) => format!("{v} at {}", vip_review::timefmt::format_hms(t, 1)),
                    (Some(v), None) => v.clone(),
                    _ => String::new(),
                };
                println!("{:<24} {:>7} {:>6}  {:<20}  {first}", c.name, c.objects, c.crops.len(), c.created_at);
            }
            return Ok(false);
        }
        ClassAction::Rename { from, to } => {
            if to.trim().is_empty() {
                bail!("the new name is empty");
            }
            store.rename(&from, to.trim())?;
            println!("{from} is now {}", to.trim());
        }
        ClassAction::Merge { from, into } => {
            store.merge(&from, &into)?;
            println!("{from} merged into {into}");
        }
        ClassAction::Delete { name } => {
            let crops = store.delete(&name)?;
            println!("{name} deleted ({crops} crops)");
        }
    }
    Ok(true)
}
