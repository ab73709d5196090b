//! The review pipeline: inputs → frames → detector → tracker → judge → sinks.
//!
//! A decode thread pulls frames from each source into a bounded channel, so memory stays
//! bounded whatever the length of the footage; the detector scores them in batches (frames of
//! a batch in parallel, results in order), the tracker follows the boxes over time and each
//! closed track is judged against the class library. Every result goes to the [`Sink`] the
//! caller gives as it is computed, so an interrupted run keeps what the sinks wrote;
//! `review.json` in the output folder sums up each input, rewritten after every input.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use serde::Serialize;

use crate::files::{sha256_file, sha256_hex, write_atomic};
use crate::ingest::{self, DamageReport, Frame, IngestError, IngestOptions, SourceInfo};
use crate::judge::knowledge::{Decision, Knowledge, KnowledgeError, KnowledgeSettings, Policy};
use crate::judge::stop_rule::{StopRule, SHIPPED_STOP_RULE};
use crate::novelty::infer::{
    grey_of, Detector, DetectorTuning, ScoredFrame, ThresholdOrigin, OVERLAY_SAMPLE_FRAMES, UNLIKE_TRAINING_RATIO,
};
use crate::novelty::mask::Grey;
use crate::novelty::particles::{ParticleEstimate, ParticleLevel};
use crate::novelty::picture::{contrast_of, LOW_CONTRAST};
use crate::novelty::selffit::{fit_to_footage_images, learn_baseline_and_threshold_images, FitPlan, MIN_FIT_FRAMES};
use crate::novelty::{NoveltyError, TrainImage};
use crate::progress::Progress;
use crate::sink::error_ratio;
pub use crate::sink::{Health, HealthWarning, InputSummary, StretchConditions};
use crate::sink::{NoSink, Sink, SinkError};
use crate::track::{Track, Tracker, TrackerParams};

/// Frames scored together at 640×480 and below: [`batch_len`].
const BATCH: usize = 16;

/// Frames scored together: [`BATCH`] frames' worth of 640×480 pixels, at least 4 (two batches
/// are in hand at once: one scored, one tracked).
fn batch_len((width, height): (u32, u32)) -> usize {
    let frame = (3 * width as usize * height as usize).max(1);
    (BATCH * 3 * 640 * 480 / frame).clamp(4, BATCH)
}

/// A batch of frames and their scores.
struct Scored {
    frames: Vec<Frame>,
    scored: Vec<ScoredFrame>,
}

/// The batch's scores, or nothing found in it without a detector.
fn score_batch(detector: Option<&Detector>, batch: &[Frame]) -> Result<Vec<ScoredFrame>, NoveltyError> {
    match detector {
        Some(det) => det.score(batch),
        None => Ok(batch
            .iter()
            .map(|f| ScoredFrame {
                index: f.index,
                time_s: f.time_s,
                score: 0.0,
                anomalous: false,
                boxes: Vec::new(),
                above_threshold: 0.0,
            })
            .collect()),
    }
}

/// Decoded frames the decoder may be ahead of the detector: as many as fill [`QUEUE_BYTES`],
/// between 4 and 32 (32 at 640×480; at 1920×1080, 32 frames were 200 MB of a review's peak).
fn queue_len(width: u32, height: u32) -> usize {
    let frame = (3 * width as usize * height as usize).max(1);
    (QUEUE_BYTES / frame).clamp(4, 32)
}

/// Bytes of decoded frames the queue holds at most (beyond its 4-frame floor).
const QUEUE_BYTES: usize = 32 * 3 * 640 * 480;

/// What to review and how.
#[derive(Clone, Debug)]
pub struct ReviewConfig {
    pub inputs: Vec<PathBuf>,
    pub out: PathBuf,
    pub ingest: IngestOptions,
    pub quiet: bool,
    pub detector: DetectorChoice,
    /// The class library objects are judged against and new classes are added to.
    pub knowledge: KnowledgeChoice,
    /// Seconds of video after which the detector's view of the footage (overlay, usual error,
    /// threshold) is learnt anew: see [`stretches`].
    pub stretch_s: f64,
    /// Inputs reviewed at once (at least 1). Each job decodes, fits, scores and tracks its own
    /// input; objects are judged against the class library on one thread, in input order, so
    /// the results are those of one job.
    pub jobs: usize,
    /// What an evaluation changes in the detector (nothing in a review): its thresholds
    /// scaled (`eval-detector --voc --threshold-scales`) or capped otherwise
    /// (`--threshold-cap`), its colour terms' weights (`--surround`, `--place-colour`,
    /// `--rarity`).
    pub tuning: DetectorTuning,
}

/// Memory a job takes at most ([`ReviewConfig::jobs`]): a review's peak is 222 MiB at
/// 640×480 and 292 MiB at 1920×1080 (see docs/results/2026-12-18-spread-memory.md).
pub const JOB_MEMORY_BYTES: u64 = 300 << 20;

/// The most jobs the machine's available memory (`MemAvailable` of /proc/meminfo) holds at
/// [`JOB_MEMORY_BYTES`] each, at least 1; `None` where that is not known.
pub fn jobs_memory_allows() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib: u64 = text.lines().find_map(|l| l.strip_prefix("MemAvailable:"))?.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(((kib * 1024) / JOB_MEMORY_BYTES).max(1) as usize)
}

/// The default of [`ReviewConfig::stretch_s`]: ten minutes.
pub const DEFAULT_STRETCH_S: f64 = 600.0;

/// Frames spread over each stretch to learn its conditions from.
pub const STRETCH_FRAMES: usize = 40;

/// Where each stretch of a video of `duration_s` starts, with stretches of about `stretch_s`
/// (the nearest whole number of them, at least one). Water, seabed, lights and overlays change
/// over a long dive: one threshold from frames spread over hours would be the worst stretch's
/// (on 600 s made of seven dives one after the other it was 98 where the dives alone had
/// 13–49, and 11 objects were found instead of 128), so a video longer than one and a half
/// stretches learns its overlay, usual error and percentile threshold anew in each stretch,
/// from frames spread over that stretch.
pub fn stretches(duration_s: f64, stretch_s: f64) -> Vec<f64> {
    if !(duration_s > 0.0) || !(stretch_s > 0.0) {
        return vec![0.0];
    }
    let k = (duration_s / stretch_s).round().max(1.0) as usize;
    (0..k).map(|i| duration_s * i as f64 / k as f64).collect()
}

/// Where the stretches of an input start for `det`: a video's [`stretches`] when `det` keeps the
/// percentile rule (a model's swept threshold holds everywhere), else one from the start.
fn stretch_starts(det: &Detector, info: &SourceInfo, stretch_s: f64) -> Vec<f64> {
    if info.kind == ingest::SourceKind::Video && det.settings.threshold_rule == ThresholdOrigin::Percentile {
        stretches(info.duration_s.unwrap_or(0.0), stretch_s)
    } else {
        vec![0.0]
    }
}

/// Where the class library lives.
#[derive(Clone, Debug, PartialEq)]
pub enum KnowledgeChoice {
    /// This SQLite file (created if missing).
    File(PathBuf),
    /// A library for this run only, kept in memory.
    InMemory,
    /// No known/new decision at all (tracks only).
    Off,
}

/// The library file used when none is named: `$XDG_DATA_HOME/vip-review/knowledge.sqlite`
/// (`~/.local/share/vip-review/knowledge.sqlite` on Linux), or next to the report when there is
/// no home directory.
pub fn default_knowledge_path(out: &Path) -> PathBuf {
    directories::ProjectDirs::from("", "", "vip-review")
        .map(|d| d.data_dir().join("knowledge.sqlite"))
        .unwrap_or_else(|| out.join("knowledge.sqlite"))
}

/// Where the review's detector comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum DetectorChoice {
    /// The shipped weights fitted to each input (the default).
    SelfFit,
    /// The shipped weights fitted to each input, their difference joined with a memory bank's
    /// distances (EfficientNet-Lite0 descriptors of frames spread over the input: see
    /// [`crate::novelty::bank`]) as [`crate::novelty::infer::Fusion::Union`] joins them.
    SelfFitWithBank,
    /// A trained model file, used as it is.
    Model(PathBuf),
    /// No detector: decode and sample only.
    None,
}

impl DetectorChoice {
    /// The detector a review starts an input from (none without a detector).
    pub fn load(&self) -> Result<Option<Detector>, crate::novelty::NoveltyError> {
        Ok(match self {
            DetectorChoice::Model(p) => Some(Detector::load(p)?),
            DetectorChoice::SelfFit => Some(Detector::shipped()?),
            DetectorChoice::SelfFitWithBank => {
                let mut d = Detector::shipped()?;
                d.normal = crate::novelty::infer::NormalModel::shipped_bank(crate::novelty::infer::Fusion::Union)?;
                Some(d)
            }
            DetectorChoice::None => None,
        })
    }

    /// The choice in words, for the evaluation tools' headers.
    pub fn describe(&self) -> String {
        match self {
            DetectorChoice::SelfFit => "the review's default (shipped weights fitted to each input)".to_string(),
            DetectorChoice::SelfFitWithBank => {
                "the review's --with-bank (shipped weights fitted to each input, with the memory bank)".to_string()
            }
            DetectorChoice::Model(p) => p.display().to_string(),
            DetectorChoice::None => "none".to_string(),
        }
    }

    /// Whether each input gets a detector fitted to it afresh.
    pub fn fits_each_input(&self) -> bool {
        matches!(self, DetectorChoice::SelfFit | DetectorChoice::SelfFitWithBank)
    }
}

/// Errors that stop a review as a whole (an unreadable input does not: it is recorded).
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("{path}: cannot create the report folder: {source}")]
    OutDir { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot write: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Detector(#[from] NoveltyError),
    #[error(transparent)]
    Knowledge(#[from] KnowledgeError),
    #[error(transparent)]
    Sink(#[from] SinkError),
    #[error("{path}: the job reviewing it stopped without its result (an internal error; its message is on stderr)")]
    Job { path: PathBuf },
}

/// The outcome of a review.
#[derive(Clone, Debug, Serialize)]
pub struct ReviewSummary {
    pub tool: String,
    pub out: PathBuf,
    pub inputs: Vec<InputSummary>,
    pub seconds: f64,
    /// The detector used ("none": ingest only).
    pub detector: String,
    /// The class library used, its classes at the end, and the stop rule.
    pub knowledge: Option<KnowledgeSummary>,
}

#[derive(Clone, Debug, Serialize)]
pub struct KnowledgeSummary {
    /// The SQLite file (none: in memory).
    pub path: Option<PathBuf>,
    pub classes_at_start: usize,
    pub classes: Vec<String>,
    /// Full trainings of the classifier, and classes added by fitting their model alone.
    pub retrainings: u32,
    pub extensions: u32,
    /// Time objects spent waiting for the classifier or adding a class to it.
    pub wait_seconds: f64,
}

impl ReviewSummary {
    pub fn failed_inputs(&self) -> usize {
        self.inputs.iter().filter(|i| i.error.is_some()).count()
    }
}

enum Msg {
    Frame(Frame),
    Done { decoded: u64, skipped: u64, damage: DamageReport, error: Option<IngestError> },
}

/// Reviews every input in turn; an input that fails is recorded and the others go on.
pub fn review(cfg: &ReviewConfig) -> Result<ReviewSummary, ReviewError> {
    review_with(cfg, &mut NoSink)
}

/// [`review`], handing every result to `sink` as it is computed.
pub fn review_with(cfg: &ReviewConfig, sink: &mut dyn Sink) -> Result<ReviewSummary, ReviewError> {
    std::fs::create_dir_all(&cfg.out).map_err(|source| ReviewError::OutDir { path: cfg.out.clone(), source })?;
    let started = Instant::now();
    let summary_path = cfg.out.join("review.json");
    let mut detector = cfg.load_detector()?;
    let mut knowledge = open_knowledge(cfg)?;
    let classes_at_start = knowledge.as_ref().map_or(0, |k| k.class_names().len());
    let mut summary = ReviewSummary {
        tool: format!("vip-review {}", env!("CARGO_PKG_VERSION")),
        out: cfg.out.clone(),
        inputs: Vec::new(),
        seconds: 0.0,
        detector: match (&cfg.detector, &detector) {
            (DetectorChoice::Model(p), Some(d)) => format!("{} ({})", p.display(), d.config().describe()),
            (DetectorChoice::SelfFit, Some(d)) => format!("shipped weights fitted to each input ({})", d.config().describe()),
            (DetectorChoice::SelfFitWithBank, Some(d)) => {
                format!(
                    "shipped weights fitted to each input ({}) with a memory bank of its EfficientNet-Lite0 descriptors",
                    d.config().describe()
                )
            }
            _ => "none".into(),
        },
        knowledge: None,
    };
    if cfg.jobs > 1 && cfg.inputs.len() > 1 {
        let mut done = |input: InputSummary, knowledge: Option<&Knowledge>| -> Result<(), ReviewError> {
            summary.inputs.push(input);
            summary.seconds = started.elapsed().as_secs_f64();
            summary.knowledge = knowledge.map(|k| knowledge_summary(k, classes_at_start));
            write_json(&summary_path, &summary)
        };
        let outcome = review_in_jobs(cfg, knowledge.as_mut(), sink, &mut done);
        if let Err(e) = outcome {
            let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
            let _ = sink.finish(Some(&e.to_string()), &classes);
            return Err(e);
        }
        let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
        sink.finish(None, &classes)?;
        return Ok(summary);
    }
    for path in &cfg.inputs {
        // Each input is fitted afresh from the shipped weights: the first takes the copy loaded
        // above, later ones load their own.
        let mut fitted = if cfg.detector.fits_each_input() {
            match detector.take() {
                Some(d) => Some(d),
                None => cfg.load_detector()?,
            }
        } else {
            None
        };
        let det = if fitted.is_some() { fitted.as_mut() } else { detector.as_mut() };
        let done = review_input(path, cfg, det, knowledge.as_mut(), sink);
        let input = match done {
            Ok(i) => i,
            Err(e) => {
                // What was committed stays; the run is marked failed and the pages rendered.
                let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
                let _ = sink.finish(Some(&e.to_string()), &classes);
                return Err(e);
            }
        };
        summary.inputs.push(input);
        summary.seconds = started.elapsed().as_secs_f64();
        summary.knowledge = knowledge.as_ref().map(|k| knowledge_summary(k, classes_at_start));
        // Written after every input, so that an interrupted batch keeps what was done.
        write_json(&summary_path, &summary)?;
    }
    if cfg.inputs.is_empty() {
        // A run with nothing to review (an archive already done) says so too.
        summary.seconds = started.elapsed().as_secs_f64();
        write_json(&summary_path, &summary)?;
    }
    let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
    sink.finish(None, &classes)?;
    Ok(summary)
}

/// The settings of a review that change its results, in a fixed order (the key is the SHA-256
/// of their JSON). Paths are left out — of the report, the models (their SHA-256 counts), the
/// class library (whose contents change as an archive is reviewed) — and so are decoder
/// threads, which change no result.
#[derive(Serialize)]
pub struct ResultSettings<'a> {
    /// The tool's version: another version may find other objects.
    pub tool: &'a str,
    pub sampling: String,
    pub size: Option<(u32, u32)>,
    pub stills_interval_s: f64,
    pub decode_all: bool,
    /// self-fit, model or none, and the SHA-256 of each model file used.
    pub detector: &'a str,
    pub models: Vec<String>,
    /// file, in memory or off.
    pub knowledge: &'a str,
    pub stretch_s: f64,
    /// The navigation log for the input (SHA-256 of its bytes), the join's tolerance and the
    /// wall-clock start given on the command line.
    pub nav_sha256: Option<String>,
    pub nav_tolerance_s: f64,
    pub start_time: Option<f64>,
    /// [`ReviewConfig::tuning`], its fields at this level: each is left out where it changes
    /// nothing, so a review's key, and the keys of results filed before tunings existed, stay
    /// as they were.
    #[serde(flatten)]
    pub tuning: DetectorTuning,
}

fn knowledge_summary(k: &Knowledge, classes_at_start: usize) -> KnowledgeSummary {
    KnowledgeSummary {
        path: k.path().map(Path::to_owned),
        classes_at_start,
        classes: k.class_names(),
        retrainings: k.retrainings,
        extensions: k.extensions,
        wait_seconds: k.retrain_seconds,
    }
}

/// What [`review_in_jobs`] does with each input once it is recorded (given the library as it
/// then stands).
type InputDone<'a> = dyn FnMut(InputSummary, Option<&Knowledge>) -> Result<(), ReviewError> + 'a;

/// What a job hands on of its input, in order.
enum JobEvent {
    Begin(SourceInfo),
    Frames(Vec<ScoredFrame>),
    Object(Track),
    End(Box<Result<InputSummary, ReviewError>>),
}

/// The sink of a job: every call becomes an event for the thread that judges and records.
struct JobSink(mpsc::Sender<JobEvent>);

impl Sink for JobSink {
    fn begin(&mut self, _: &Path, info: &SourceInfo) -> Result<(), SinkError> {
        let _ = self.0.send(JobEvent::Begin(info.clone()));
        Ok(())
    }
    fn frames(&mut self, _: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        let _ = self.0.send(JobEvent::Frames(scored.to_vec()));
        Ok(())
    }
    fn object(&mut self, _: &Path, track: &Track, _: Option<&Decision>) -> Result<(), SinkError> {
        let _ = self.0.send(JobEvent::Object(track.clone()));
        Ok(())
    }
}

/// [`review_with`] with `cfg.jobs` inputs under review at once: each job reviews its input
/// without the class library, into a channel; this thread takes the inputs in order, judges
/// each object as it comes and hands everything to `sink`, then `done`. A job starts when
/// fewer than `cfg.jobs` inputs are between their start and the end of their recording, so at
/// most that many inputs' results wait in memory.
fn review_in_jobs(
    cfg: &ReviewConfig,
    mut knowledge: Option<&mut Knowledge>,
    sink: &mut dyn Sink,
    done: &mut InputDone,
) -> Result<(), ReviewError> {
    let job_cfg = ReviewConfig { quiet: true, ..cfg.clone() };
    std::thread::scope(|scope| {
        let start = |path: &Path| {
            let (tx, rx) = mpsc::channel();
            let (path, cfg) = (path.to_owned(), &job_cfg);
            scope.spawn(move || review_unjudged_into(&path, cfg, tx));
            rx
        };
        let mut waiting = std::collections::VecDeque::new();
        let mut next = 0;
        while next < cfg.inputs.len() && waiting.len() < cfg.jobs {
            waiting.push_back(start(&cfg.inputs[next]));
            next += 1;
        }
        for path in &cfg.inputs {
            let rx = waiting.pop_front().expect("a job for every input");
            let input = judge(path, rx, knowledge.as_deref_mut(), sink)?;
            if next < cfg.inputs.len() {
                waiting.push_back(start(&cfg.inputs[next]));
                next += 1;
            }
            done(input, knowledge.as_deref())?;
        }
        Ok(())
    })
}

/// Reviews the input at `path` without the class library, sending what the review finds
/// down `tx`, its end last.
fn review_unjudged_into(path: &Path, cfg: &ReviewConfig, tx: mpsc::Sender<JobEvent>) {
    let mut det = cfg.load_detector();
    let result = match &mut det {
        Ok(d) => review_input(path, cfg, d.as_mut(), None, &mut JobSink(tx.clone())),
        Err(_) => Err(ReviewError::Detector(det.err().expect("an error"))),
    };
    let _ = tx.send(JobEvent::End(Box::new(result)));
}

/// An input reviewed without the class library ([`review_unjudged`]): what it found, in
/// order, waiting to be judged ([`judge_unjudged`]).
pub struct Unjudged {
    events: Vec<JobEvent>,
}

impl Unjudged {
    /// The input's summary if it could not be reviewed (opened, or read to one analysed frame).
    pub fn failed(&self) -> Option<&InputSummary> {
        match self.events.last() {
            Some(JobEvent::End(r)) => match r.as_ref() {
                Ok(s) if s.error.is_some() && s.frames_analysed == 0 => Some(s),
                _ => None,
            },
            _ => None,
        }
    }

    /// The review's own error (a detector or sink that failed, not the input), if any.
    pub fn error(&self) -> Option<&ReviewError> {
        match self.events.last() {
            Some(JobEvent::End(r)) => r.as_ref().as_ref().err(),
            _ => None,
        }
    }
}

/// Reviews one input (`path`) with `cfg`'s detector and ingest options but no class library:
/// the expensive part of a review, which can run apart from the judging.
pub fn review_unjudged(path: &Path, cfg: &ReviewConfig) -> Unjudged {
    let (tx, rx) = mpsc::channel();
    review_unjudged_into(path, &ReviewConfig { quiet: true, ..cfg.clone() }, tx);
    Unjudged { events: rx.into_iter().collect() }
}

/// Judges each object of `reviewed` against `knowledge` and hands everything to `sink`, as
/// [`review_with`] would have; then the run's end (`finish`) with the library's classes.
pub fn judge_unjudged(
    path: &Path,
    reviewed: Unjudged,
    mut knowledge: Option<&mut Knowledge>,
    sink: &mut dyn Sink,
) -> Result<InputSummary, ReviewError> {
    let input = judge(path, reviewed.events, knowledge.as_deref_mut(), sink);
    let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
    match input {
        Ok(i) => {
            sink.finish(None, &classes)?;
            Ok(i)
        }
        Err(e) => {
            let _ = sink.finish(Some(&e.to_string()), &classes);
            Err(e)
        }
    }
}

/// Opens the class library `cfg` asks for (none without a detector or with the library off).
pub fn open_knowledge(cfg: &ReviewConfig) -> Result<Option<Knowledge>, ReviewError> {
    Ok(match (&cfg.knowledge, &cfg.detector) {
        (_, DetectorChoice::None) | (KnowledgeChoice::Off, _) => None,
        (choice, _) => {
            let path = match choice {
                KnowledgeChoice::File(p) => Some(p.as_path()),
                _ => None,
            };
            Some(Knowledge::open(path, Policy::Drqn(StopRule::shipped().map_err(KnowledgeError::from)?), KnowledgeSettings::default())?)
        }
    })
}

/// Takes one input's events in order, judges each object as it comes and hands everything to
/// `sink`, ending with the input's end.
fn judge(
    path: &Path,
    events: impl IntoIterator<Item = JobEvent>,
    mut knowledge: Option<&mut Knowledge>,
    sink: &mut dyn Sink,
) -> Result<InputSummary, ReviewError> {
    let (mut new, mut known) = (0, 0);
    let mut ended = None;
    for event in events {
        match event {
            JobEvent::Begin(info) => sink.begin(path, &info)?,
            JobEvent::Frames(scored) => sink.frames(path, &scored)?,
            JobEvent::Object(t) => {
                let decision = match knowledge.as_deref_mut() {
                    Some(k) => Some(k.decide(path, &t)?),
                    None => None,
                };
                match &decision {
                    Some(d) if d.is_new => new += 1,
                    Some(_) => known += 1,
                    None => {}
                }
                sink.object(path, &t, decision.as_ref())?;
            }
            JobEvent::End(result) => {
                ended = Some(*result);
                break;
            }
        }
    }
    let mut input = ended.unwrap_or_else(|| Err(ReviewError::Job { path: path.to_owned() }))?;
    input.objects_new = new;
    input.objects_known = known;
    sink.end(&input)?;
    Ok(input)
}

impl ReviewConfig {
    /// The detector an input is reviewed with ([`DetectorChoice::load`]), changed as
    /// [`ReviewConfig::tuning`] says.
    fn load_detector(&self) -> Result<Option<Detector>, crate::novelty::NoveltyError> {
        Ok(self.detector.load()?.map(|mut d| {
            self.tuning.apply(&mut d);
            d
        }))
    }

    /// The run's parameters as a report records them.
    pub fn parameters(&self) -> serde_json::Value {
        run_parameters(self)
    }

    /// The settings key of a review by these settings, with `models` its model files (as
    /// [`ReviewConfig::models`] lists them), of an input with `nav_file` as its navigation
    /// joined within `nav_tolerance_s`, and `start_time` given on the command line: the SHA-256
    /// of the JSON of its [`ResultSettings`]. With the input's content key, what a report files
    /// its result under (`report::archive`).
    pub fn settings_key(
        &self,
        models: &serde_json::Value,
        nav_file: Option<&Path>,
        nav_tolerance_s: f64,
        start_time: Option<f64>,
    ) -> String {
        let hashes = models.as_array().into_iter().flatten().map(|m| m["sha256"].as_str().unwrap_or("unreadable").to_string()).collect();
        let settings = ResultSettings {
            tool: env!("CARGO_PKG_VERSION"),
            sampling: format!("{:?}", self.ingest.sampling),
            size: self.ingest.size,
            stills_interval_s: self.ingest.stills_interval_s,
            decode_all: self.ingest.decode_all,
            detector: match self.detector {
                DetectorChoice::SelfFit => "self-fit",
                DetectorChoice::SelfFitWithBank => "self-fit with bank",
                DetectorChoice::Model(_) => "model",
                DetectorChoice::None => "none",
            },
            models: hashes,
            knowledge: match self.knowledge {
                KnowledgeChoice::File(_) => "file",
                KnowledgeChoice::InMemory => "in memory",
                KnowledgeChoice::Off => "off",
            },
            stretch_s: self.stretch_s,
            nav_sha256: nav_file.map(|p| crate::files::sha256_file(p).map_or_else(|| "unreadable".into(), |(_, h)| h)),
            nav_tolerance_s,
            start_time,
            tuning: self.tuning,
        };
        sha256_hex(serde_json::to_string(&settings).expect("settings serialise").as_bytes())
    }

    /// The model files the run uses, with their SHA-256.
    pub fn models(&self) -> serde_json::Value {
        run_models(self)
    }
}

fn run_parameters(cfg: &ReviewConfig) -> serde_json::Value {
    let mut params = serde_json::json!({
        "inputs": cfg.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "out": cfg.out.display().to_string(),
        "sampling": format!("{:?}", cfg.ingest.sampling),
        "size": cfg.ingest.size,
        "detector": match &cfg.detector {
            DetectorChoice::SelfFit => "self-fit".to_string(),
            DetectorChoice::SelfFitWithBank => "self-fit with bank".to_string(),
            DetectorChoice::Model(p) => p.display().to_string(),
            DetectorChoice::None => "none".to_string(),
        },
        "knowledge": match &cfg.knowledge {
            KnowledgeChoice::File(p) => p.display().to_string(),
            KnowledgeChoice::InMemory => "in memory".to_string(),
            KnowledgeChoice::Off => "off".to_string(),
        },
    });
    if !cfg.tuning.is_none() {
        params["tuning"] = serde_json::json!(cfg.tuning);
    }
    params
}

fn run_models(cfg: &ReviewConfig) -> serde_json::Value {
    let mut models = Vec::new();
    match &cfg.detector {
        DetectorChoice::Model(p) => models.push(serde_json::json!({
            "role": "detector",
            "path": p.display().to_string(),
            "sha256": sha256_file(p).map(|(_, h)| h),
        })),
        DetectorChoice::SelfFit | DetectorChoice::SelfFitWithBank => models.push(serde_json::json!({
            "role": "detector (shipped, fitted to each input)",
            "path": crate::novelty::infer::SHIPPED_NAME,
            "sha256": sha256_hex(crate::novelty::infer::SHIPPED),
        })),
        DetectorChoice::None => {}
    }
    if cfg.detector == DetectorChoice::SelfFitWithBank {
        models.push(serde_json::json!({
            "role": "descriptors of the memory bank (shipped, ImageNet-trained)",
            "path": "models/efficientnet-lite0-b10.safetensors",
            "sha256": sha256_hex(crate::novelty::effnet::SHIPPED),
        }));
    }
    if cfg.knowledge != KnowledgeChoice::Off && cfg.detector != DetectorChoice::None {
        models.push(serde_json::json!({ "role": "stop rule (shipped)", "path": "models/stop-rule.safetensors", "sha256": sha256_hex(SHIPPED_STOP_RULE) }));
    }
    serde_json::Value::Array(models)
}

fn review_input(
    path: &Path,
    cfg: &ReviewConfig,
    detector: Option<&mut Detector>,
    knowledge: Option<&mut Knowledge>,
    sink: &mut dyn Sink,
) -> Result<InputSummary, ReviewError> {
    let summary = review_input_frames(path, cfg, detector, knowledge, sink)?;
    sink.end(&summary)?;
    Ok(summary)
}

fn review_input_frames(
    path: &Path,
    cfg: &ReviewConfig,
    mut detector: Option<&mut Detector>,
    mut knowledge: Option<&mut Knowledge>,
    sink: &mut dyn Sink,
) -> Result<InputSummary, ReviewError> {
    let started = Instant::now();
    let mut summary = InputSummary::new(path);
    // Frames come at the video's size (or --size): the detector scales them to its input, and
    // object crops are cut from them.
    let mut source = match ingest::open(path, &cfg.ingest) {
        Ok(s) => s,
        Err(e) => {
            summary.error = Some(e.to_string());
            return Ok(summary);
        }
    };
    // A long video reviewed with a model that keeps the percentile rule learns its first
    // stretch's conditions here instead of the whole video's, which that stretch would replace
    // at once (the self-fit fits on the whole video first, and then its stretches take over).
    let mut first_stretch_learnt = false;
    if let Some(det) =
        detector.as_deref_mut().filter(|d| !cfg.detector.fits_each_input() && d.settings.threshold_rule == ThresholdOrigin::Percentile)
    {
        let starts = stretch_starts(det, source.info(), cfg.stretch_s);
        if starts.len() > 1 {
            if let Some(c) = learn_stretch(det, path, (starts[0], starts[1]), &cfg.ingest) {
                summary.overlay_excluded = c.overlay_excluded;
                summary.particles = c.particles;
                summary.picture_contrast = c.picture_contrast;
                summary.threshold = Some(c.threshold);
                summary.normal_error = Some(c.normal_error);
                summary.threshold_rule = Some(det.settings.threshold_rule);
                summary.stretches.push(c);
                first_stretch_learnt = true;
            }
        }
    }
    if let Some(det) = detector.as_deref_mut().filter(|_| !first_stretch_learnt) {
        let self_fit = cfg.detector.fits_each_input();
        let info = source.info().clone();
        let plan = self_fit.then(|| FitPlan::for_footage(estimated_analysed(&info, &cfg.ingest.sampling)));
        // Frames spread over this input (seeking, not a pass): for the overlay and the fit. Each
        // is kept only as the model's input (a sixth of a 640×480 frame, a 41st of a 1920×1080
        // one) and, for up to SPREAD_GREYS of them, its grey image for the overlay and the
        // particles: a fit reads up to 400 frames.
        let count = plan.as_ref().map_or(OVERLAY_SAMPLE_FRAMES, |b| b.frames_to_read(info.duration_s.unwrap_or(0.0)));
        let (w, h) = (det.config().width, det.config().height);
        let grey_every = count.div_ceil(SPREAD_GREYS).max(1);
        let keep = |k: usize, f: Frame| (k.is_multiple_of(grey_every).then(|| grey_of(&f)), TrainImage::from_frame(&f, w, h));
        let kept = if info.kind == ingest::SourceKind::Video {
            ingest::spread_frames_within_map(path, None, count, &cfg.ingest, false, keep).unwrap_or_default()
        } else {
            ingest::spread_stills_map(path, count, &cfg.ingest, keep).unwrap_or_default()
        };
        let (greys, spread): (Vec<Option<Grey>>, Vec<TrainImage>) = kept.into_iter().unzip();
        let greys: Vec<Grey> = greys.into_iter().flatten().collect();
        summary.overlay_excluded = det.learn_overlay_from(&greys);
        summary.particles = ParticleEstimate::of(&greys, det.exclude.as_ref());
        summary.picture_contrast = contrast_of(&greys, det.exclude.as_ref());
        drop(greys);
        // Too short to fit on (a handful of stills, a clip of a few seconds): the shipped weights
        // as they are, with this input's own threshold as any percentile-rule model gets, and
        // the review says so.
        summary.bank_dwelling = learn_ground(det, &spread);
        let fitting = plan.as_ref().filter(|_| spread.len() >= MIN_FIT_FRAMES);
        if plan.is_some() && fitting.is_none() {
            summary.not_fitted = Some(spread.len());
        }
        match fitting {
            // (The fit learns the baseline itself, after fitting.)
            // A model whose threshold is the percentile rule's gets this input's own.
            None if det.settings.threshold_rule == ThresholdOrigin::Percentile && !spread.is_empty() => {
                match learn_baseline_and_threshold_images(det, &spread) {
                    Ok((_, normal)) => summary.normal_error = Some(normal),
                    Err(e) => {
                        summary.error = Some(format!("{}: cannot set the detector's threshold: {e}", path.display()));
                        return Ok(summary);
                    }
                }
            }
            None => det.learn_baseline_images(&spread)?,
            Some(plan) => {
                let progress = Progress::new(None, "fit", "steps", cfg.quiet);
                match fit_to_footage_images(det, &spread, plan, &progress) {
                    Ok(fit) => {
                        summary.normal_error = Some(fit.normal_error);
                        summary.fit = Some(fit);
                    }
                    Err(e) => {
                        progress.finish();
                        summary.error = Some(format!("{}: cannot fit the detector: {e}", path.display()));
                        return Ok(summary);
                    }
                }
                progress.finish();
            }
        }
        summary.threshold = Some(det.settings.mask.threshold);
        summary.threshold_rule = Some(det.settings.threshold_rule);
        summary.bank_left_out = det.bank_left_out();
    }
    summary.prepare_seconds = started.elapsed().as_secs_f64();
    let info = source.info().clone();
    sink.begin(path, &info)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let progress = Progress::new(info.frames_expected, &name, "frames", cfg.quiet);
    let queue = queue_len(info.out_width, info.out_height);
    summary.info = Some(info);

    let (tx, rx) = mpsc::sync_channel::<Msg>(queue);
    let decoder = std::thread::spawn(move || {
        let error = loop {
            match source.next_frame() {
                Ok(Some(f)) => {
                    if tx.send(Msg::Frame(f)).is_err() {
                        break None;
                    }
                }
                Ok(None) => break None,
                Err(e) => break Some(e),
            }
        };
        let _ = tx.send(Msg::Done {
            decoded: source.frames_decoded(),
            skipped: source.frames_skipped(),
            damage: source.damage().clone(),
            error,
        });
    });
    let mut tracker = Tracker::new(TrackerParams::default());
    tracker.exclude(detector.as_deref().and_then(|d| d.exclude.clone()));
    // A long video's stretches, each with conditions of its own.
    let duration = summary.info.as_ref().and_then(|i| i.duration_s).unwrap_or(0.0);
    let starts = match (detector.as_deref(), summary.info.as_ref()) {
        (Some(det), Some(info)) => stretch_starts(det, info, cfg.stretch_s),
        _ => vec![0.0],
    };
    // With one stretch the conditions learnt before the pass hold throughout (and the first of
    // several may have been learnt before it).
    let mut next_stretch = if starts.len() > 1 { first_stretch_learnt as usize } else { starts.len() };
    let batch_len = batch_len(summary.info.as_ref().map_or((0, 0), |i| (i.out_width, i.out_height)));
    let mut batch: Vec<Frame> = Vec::with_capacity(batch_len);
    // The batch scored last, waiting for the tracker and the sinks: they take it while the next
    // batch is scored, so the detector's threads are not idle while objects are judged and
    // written (each part keeps its order, so the report is the one a batch at a time gives).
    let mut pending: Option<Scored> = None;
    let mut failure = None;
    // A closed track: judged against the library, then handed to the sinks.
    let close =
        |t: &Track, summary: &mut InputSummary, knowledge: Option<&mut Knowledge>, sink: &mut dyn Sink| -> Result<(), ReviewError> {
            let decision = match knowledge {
                Some(k) => Some(k.decide(path, t)?),
                None => None,
            };
            if let Some(d) = &decision {
                if d.is_new {
                    summary.objects_new += 1;
                } else {
                    summary.objects_known += 1;
                }
            }
            Ok(sink.object(path, t, decision.as_ref())?)
        };
    // A scored batch counted, handed to the sinks and tracked.
    let consume = |done: Scored,
                   summary: &mut InputSummary,
                   tracker: &mut Tracker,
                   knowledge: Option<&mut Knowledge>,
                   sink: &mut dyn Sink|
     -> Result<(), ReviewError> {
        let mut knowledge = knowledge;
        let Scored { frames, scored } = done;
        for s in &scored {
            summary.frames_anomalous += s.anomalous as u64;
            summary.detections += s.boxes.len() as u64;
            // (sums here; means once the pass is over)
            summary.above_threshold += s.above_threshold as f64;
            if let Some(c) = summary.stretches.last_mut() {
                c.analysed += 1;
                c.flagged += s.anomalous as u64;
                c.above_threshold += s.above_threshold as f64;
            }
        }
        sink.frames(path, &scored)?;
        let motions = tracker.motions(&frames);
        for ((f, s), m) in frames.iter().zip(&scored).zip(motions) {
            for t in tracker.push_moved(f, s, None, m) {
                close(&t, summary, knowledge.as_deref_mut(), sink)?;
            }
        }
        Ok(())
    };
    // Scores `batch` while the tracker and the sinks take the batch before it; the scored batch
    // is then the one pending. With `batch` empty, only what is pending is taken (before the
    // detector changes, and at the end).
    let flush = |batch: &mut Vec<Frame>,
                 pending: &mut Option<Scored>,
                 detector: Option<&Detector>,
                 summary: &mut InputSummary,
                 tracker: &mut Tracker,
                 knowledge: Option<&mut Knowledge>,
                 sink: &mut dyn Sink|
     -> Result<(), ReviewError> {
        let frames = std::mem::take(batch);
        let before = pending.take();
        let (scored, taken) = std::thread::scope(|scope| {
            let scoring = (!frames.is_empty()).then(|| scope.spawn(|| score_batch(detector, &frames)));
            let taken = before.map_or(Ok(()), |b| consume(b, summary, tracker, knowledge, sink));
            let scored = scoring.map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)));
            (scored, taken)
        });
        taken?;
        if let Some(scored) = scored {
            *pending = Some(Scored { frames, scored: scored? });
        }
        batch.reserve(batch_len);
        Ok(())
    };
    // Everything in hand scored and taken: before a stretch's conditions are learnt, and at the end.
    let drain = |batch: &mut Vec<Frame>,
                 pending: &mut Option<Scored>,
                 detector: Option<&Detector>,
                 summary: &mut InputSummary,
                 tracker: &mut Tracker,
                 mut knowledge: Option<&mut Knowledge>,
                 sink: &mut dyn Sink|
     -> Result<(), ReviewError> {
        flush(batch, pending, detector, summary, tracker, knowledge.as_deref_mut(), sink)?;
        flush(batch, pending, detector, summary, tracker, knowledge, sink)
    };
    for msg in rx {
        match msg {
            Msg::Frame(f) => {
                // Entering a stretch: the frames before it are scored with the last one's
                // conditions, then this one's are learnt.
                if next_stretch < starts.len() && f.time_s + 1e-6 >= starts[next_stretch] && failure.is_none() {
                    if let Err(e) =
                        drain(&mut batch, &mut pending, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink)
                    {
                        failure = Some(e);
                    }
                    while next_stretch + 1 < starts.len() && f.time_s + 1e-6 >= starts[next_stretch + 1] {
                        next_stretch += 1;
                    }
                    let to = starts.get(next_stretch + 1).copied().unwrap_or(duration);
                    if let Some(det) = detector.as_deref_mut() {
                        if let Some(c) = learn_stretch(det, path, (starts[next_stretch], to), &cfg.ingest) {
                            tracker.exclude(det.exclude.clone());
                            summary.stretches.push(c);
                        }
                    }
                    next_stretch += 1;
                }
                summary.frames_analysed += 1;
                summary.first_time_s.get_or_insert(f.time_s);
                summary.last_time_s = Some(f.time_s);
                progress.set_position(f.index + 1);
                let elapsed = started.elapsed().as_secs_f64().max(1e-3);
                progress.set_message(format!("{:.1}× real time", f.time_s / elapsed));
                batch.push(f);
                if batch.len() == batch_len && failure.is_none() {
                    if let Err(e) =
                        flush(&mut batch, &mut pending, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink)
                    {
                        failure = Some(e);
                    }
                }
            }
            Msg::Done { decoded, skipped, damage, error } => {
                summary.frames_decoded = decoded;
                summary.frames_skipped = skipped;
                summary.damage = damage;
                summary.error = error.map(|e| e.to_string());
            }
        }
    }
    let _ = decoder.join();
    if failure.is_none() {
        if let Err(e) = drain(&mut batch, &mut pending, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink) {
            failure = Some(e);
        }
    }
    if failure.is_none() {
        for t in tracker.finish() {
            if let Err(e) = close(&t, &mut summary, knowledge.as_deref_mut(), sink) {
                failure = Some(e);
                break;
            }
        }
    }
    summary.objects = tracker.stats.tracks_kept;
    summary.tracker = Some(tracker.stats.clone());
    summary.above_threshold /= summary.frames_analysed.max(1) as f64;
    for c in &mut summary.stretches {
        c.above_threshold /= c.analysed.max(1) as f64;
    }
    if let Some(det) = detector.as_deref() {
        summary.health = Some(health_of(&summary, det.settings.reference_normal_error));
    }
    progress.finish();
    summary.seconds = started.elapsed().as_secs_f64();
    summary.decode_fps = summary.frames_decoded as f64 / summary.seconds.max(1e-9);
    match failure {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// How far the detector can be trusted on an input. Each set of conditions — the whole input,
/// or each stretch of a long video — is checked on its own: its usual error against the model's
/// reference ([`UNLIKE_TRAINING_RATIO`] above it is footage unlike its training), and bright
/// specks all over the picture ([`ParticleLevel::Heavy`]) with at least [`MANY_FLAGGED`] of its
/// frames flagged. Over the whole input: whether the fit was left out, and whether anything
/// was flagged at all (over at least [`NOTHING_FLAGGED_MIN`] analysed frames: a short clip may
/// hold nothing). A stretch's warnings are given as [`HealthWarning::InStretch`].
pub fn health_of(summary: &InputSummary, reference: Option<f32>) -> Health {
    let ratio = error_ratio(summary.normal_error, reference);
    let flagged_share = summary.frames_anomalous as f64 / summary.frames_analysed.max(1) as f64;
    let mut warnings = Vec::new();
    if summary.stretches.is_empty() {
        warnings.extend(conditions_warnings(summary.normal_error, reference, summary.particles, summary.picture_contrast, flagged_share));
    }
    for c in &summary.stretches {
        let share = c.flagged as f64 / c.analysed.max(1) as f64;
        for w in conditions_warnings(Some(c.normal_error), reference, c.particles, c.picture_contrast, share) {
            warnings.push(HealthWarning::InStretch { from_s: c.from_s, to_s: c.to_s, warning: Box::new(w) });
        }
    }
    if let Some(frames) = summary.not_fitted {
        warnings.push(HealthWarning::NotFitted { frames });
    }
    if summary.frames_analysed >= NOTHING_FLAGGED_MIN && summary.frames_anomalous == 0 {
        warnings.push(HealthWarning::NothingFlagged { analysed: summary.frames_analysed });
    }
    Health {
        normal_error: summary.normal_error,
        reference_normal_error: reference,
        error_ratio: ratio,
        flagged_share,
        above_threshold: summary.above_threshold,
        particles: summary.particles,
        picture_contrast: summary.picture_contrast,
        overlay_excluded: summary.overlay_excluded,
        warnings,
    }
}

/// What one set of conditions (an input's, a stretch's) warns of.
fn conditions_warnings(
    normal_error: Option<f32>,
    reference: Option<f32>,
    particles: Option<ParticleEstimate>,
    picture_contrast: Option<f32>,
    flagged_share: f64,
) -> Vec<HealthWarning> {
    let mut warnings = Vec::new();
    if let (Some(n), Some(r), Some(k)) = (normal_error, reference, error_ratio(normal_error, reference)) {
        if k > UNLIKE_TRAINING_RATIO {
            warnings.push(HealthWarning::UnlikeTraining { normal_error: n, reference: r });
        }
    }
    if let Some(p) = particles.filter(|p| p.level == ParticleLevel::Heavy && flagged_share >= MANY_FLAGGED) {
        warnings.push(HealthWarning::ManySpecks { specks_per_frame: p.specks_per_frame, flagged_share });
    }
    if let Some(c) = picture_contrast.filter(|&c| c < LOW_CONTRAST) {
        warnings.push(HealthWarning::LowContrast { picture_contrast: c });
    }
    warnings
}

/// Share of analysed frames flagged which, with specks all over the picture, is a warning:
/// objects are rare in inspection video, specks are not.
pub const MANY_FLAGGED: f64 = 0.25;

/// Grey images of frames spread over an input kept for its overlay and particles (of up to 400
/// frames a fit reads; each is a third of a frame).
pub const SPREAD_GREYS: usize = 64;

/// Analysed frames below which "nothing flagged" is no warning.
pub const NOTHING_FLAGGED_MIN: u64 = 20;

/// Learns `det`'s overlay, usual error and threshold from frames spread over the stretch
/// `from_s..to_s` of the video; `None` (the previous conditions stay) when fewer than 8 frames
/// could be read there.
fn learn_stretch(det: &mut Detector, path: &Path, (from_s, to_s): (f64, f64), opts: &IngestOptions) -> Option<StretchConditions> {
    let started = Instant::now();
    // Each frame is kept only as what is learnt from it — its grey image for the overlay and its
    // model-size image for the threshold, a third of the frame — while the pass's decoder and
    // its queue of frames are alive: 40 whole frames held here were the review's peak memory
    // on long videos.
    let (w, h) = (det.config().width, det.config().height);
    // One decoding thread: a seek wants one frame, which frame threads only delay (each holds
    // frames of its own).
    let opts = &IngestOptions { threads: 1, ..opts.clone() };
    let kept = ingest::spread_frames_within_map(path, Some((from_s, to_s)), STRETCH_FRAMES, opts, false, |_, f| {
        (grey_of(&f), TrainImage::from_frame(&f, w, h))
    })
    .ok()?;
    let (greys, images): (Vec<Grey>, Vec<TrainImage>) = kept.into_iter().unzip();
    if images.len() < 8 {
        return None;
    }
    let before = (det.learnt(), det.settings.mask.threshold);
    let overlay_excluded = det.learn_overlay_from(&greys);
    let particles = ParticleEstimate::of(&greys, det.exclude.as_ref());
    let picture_contrast = contrast_of(&greys, det.exclude.as_ref());
    drop(greys);
    learn_ground(det, &images);
    match learn_baseline_and_threshold_images(det, &images) {
        Ok((threshold, normal_error)) => Some(StretchConditions {
            from_s,
            to_s,
            frames: images.len(),
            threshold,
            normal_error,
            overlay_excluded,
            particles,
            picture_contrast,
            analysed: 0,
            flagged: 0,
            above_threshold: 0.0,
            seconds: started.elapsed().as_secs_f64(),
        }),
        Err(_) => {
            det.restore(before.0);
            det.settings.mask.threshold = before.1;
            None
        }
    }
}

/// Hands a detector whose normal model is a memory bank the views of `images` (frames spread
/// over the footage, in time order; after the overlay is learnt, which the camera-motion
/// estimate leaves out), for the bank it learns from them next. Returns the share of them that
/// dwelt ([`crate::novelty::bank::Ground::dwelling`]); None without a bank.
pub fn learn_ground(det: &mut Detector, images: &[TrainImage]) -> Option<f64> {
    det.uses_bank().then(|| {
        let refs: Vec<&TrainImage> = images.iter().collect();
        let ground = crate::track::motion::ground_of(&refs, det.exclude.as_ref());
        let dwelling = ground.dwelling();
        det.learn_ground(ground);
        dwelling
    })
}

/// How many frames the sampling will analyse.
/// Frames analysed per second of video unless told otherwise (`--fps`, `--every`).
pub const DEFAULT_ANALYSIS_FPS: f64 = 5.0;

fn estimated_analysed(info: &SourceInfo, sampling: &ingest::Sampling) -> u64 {
    let frames = info.frames_expected.unwrap_or(0);
    match *sampling {
        ingest::Sampling::All => frames,
        ingest::Sampling::Every(n) => frames.div_ceil(n.max(1)),
        ingest::Sampling::Fps(f) => match (info.duration_s, info.fps) {
            (Some(d), Some(fps)) => ((d * f.min(fps)).ceil() as u64).min(frames.max(1)),
            _ => frames,
        },
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReviewError> {
    let text = serde_json::to_string_pretty(value).expect("summary serialises");
    write_atomic(path, text.as_bytes()).map_err(|source| ReviewError::Write { path: path.to_owned(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(analysed: u64, anomalous: u64, normal: Option<f32>) -> InputSummary {
        let mut s = InputSummary::new(Path::new("v.mp4"));
        s.frames_analysed = analysed;
        s.frames_anomalous = anomalous;
        s.normal_error = normal;
        s
    }

    /// A review by a tuned detector (an evaluation's) is filed under its own settings key, and a
    /// review's key stays what it was before tunings existed: the key of a review with the
    /// default tuning hashes JSON that names none of them.
    #[test]
    fn a_tuned_review_is_filed_under_its_own_settings_key() {
        let cfg = ReviewConfig {
            inputs: vec![],
            out: "r".into(),
            ingest: IngestOptions::default(),
            quiet: true,
            detector: DetectorChoice::SelfFit,
            knowledge: KnowledgeChoice::Off,
            stretch_s: DEFAULT_STRETCH_S,
            jobs: 1,
            tuning: DetectorTuning::default(),
        };
        let key = |tuning: DetectorTuning| ReviewConfig { tuning, ..cfg.clone() }.settings_key(&serde_json::json!([]), None, 1.0, None);
        use crate::novelty::infer::TermChoice;
        let weight = |w: f32| TermChoice::Weight(crate::novelty::place_colour::ExcessWeight { weight: w, over: 3.0 });
        let keys = [
            key(DetectorTuning::default()),
            key(DetectorTuning { threshold_scale: 0.7, ..DetectorTuning::default() }),
            key(DetectorTuning { threshold_cap: Some(2.5), ..DetectorTuning::default() }),
            key(DetectorTuning { surround: TermChoice::Off, ..DetectorTuning::default() }),
            key(DetectorTuning { surround: weight(20.0), ..DetectorTuning::default() }),
            key(DetectorTuning { surround: weight(10.0), ..DetectorTuning::default() }),
            key(DetectorTuning { place_colour: TermChoice::Off, ..DetectorTuning::default() }),
            key(DetectorTuning { rarity: Some(0.0), ..DetectorTuning::default() }),
        ];
        let distinct: std::collections::BTreeSet<&String> = keys.iter().collect();
        assert_eq!(distinct.len(), keys.len(), "{keys:?}");
        assert_eq!(key(DetectorTuning::default()), keys[0], "the same settings, the same key");
        let untuned = serde_json::to_string(&ResultSettings {
            tool: env!("CARGO_PKG_VERSION"),
            sampling: format!("{:?}", cfg.ingest.sampling),
            size: cfg.ingest.size,
            stills_interval_s: cfg.ingest.stills_interval_s,
            decode_all: cfg.ingest.decode_all,
            detector: "self-fit",
            models: vec![],
            knowledge: "off",
            stretch_s: DEFAULT_STRETCH_S,
            nav_sha256: None,
            nav_tolerance_s: 1.0,
            start_time: None,
            tuning: DetectorTuning::default(),
        })
        .unwrap();
        for name in ["threshold_scale", "threshold_cap", "rarity", "place_colour", "surround"] {
            assert!(!untuned.contains(name), "{untuned}");
        }
        assert_eq!(keys[0], sha256_hex(untuned.as_bytes()));
    }

    /// Each detector choice is named as itself: `eval-detector --voc --normal fused` printed
    /// "the review's default" over the memory bank's figures.
    #[test]
    fn each_detector_choice_is_described_as_itself() {
        let all =
            [DetectorChoice::SelfFit, DetectorChoice::SelfFitWithBank, DetectorChoice::Model("m.safetensors".into()), DetectorChoice::None];
        let words: Vec<String> = all.iter().map(DetectorChoice::describe).collect();
        assert!(words[0].contains("default") && !words[0].contains("bank"), "{}", words[0]);
        assert!(words[1].contains("--with-bank") && !words[1].contains("default"), "{}", words[1]);
        assert_eq!(words[2], "m.safetensors");
        let distinct: std::collections::BTreeSet<&String> = words.iter().collect();
        assert_eq!(distinct.len(), all.len());
    }

    /// The two warnings: a usual error far above the model's reference, and nothing flagged in
    /// a clip long enough to expect something; neither for our own look, nor without a
    /// reference, nor for a short clip.
    #[test]
    fn health_warns_of_footage_unlike_the_training_and_of_nothing_flagged() {
        let h = health_of(&summary(100, 30, Some(20.0)), Some(28.3));
        assert!(h.warnings.is_empty(), "{:?}", h.warnings);
        assert!((h.flagged_share - 0.3).abs() < 1e-12);
        let h = health_of(&summary(100, 30, Some(60.0)), Some(28.3));
        assert_eq!(h.warnings, vec![HealthWarning::UnlikeTraining { normal_error: 60.0, reference: 28.3 }]);
        assert!(h.warnings[0].to_string().contains("2.1×"), "{}", h.warnings[0]);
        assert!(health_of(&summary(100, 30, Some(60.0)), None).warnings.is_empty(), "no reference, no ratio");
        let h = health_of(&summary(NOTHING_FLAGGED_MIN, 0, Some(20.0)), Some(28.3));
        assert_eq!(h.warnings, vec![HealthWarning::NothingFlagged { analysed: NOTHING_FLAGGED_MIN }]);
        assert!(health_of(&summary(NOTHING_FLAGGED_MIN - 1, 0, Some(20.0)), Some(28.3)).warnings.is_empty());
    }

    /// Specks all over the picture are a warning only with many frames flagged (specks a
    /// detector sees past are no matter); and a long video's stretches are judged each on its
    /// own figures, a bad stretch named even when the first is fine.
    #[test]
    fn health_warns_of_specks_with_many_flags_and_of_each_bad_stretch() {
        use crate::novelty::particles::{level_of, HEAVY_SPECKS};
        let heavy = Some(ParticleEstimate { specks_per_frame: HEAVY_SPECKS + 10.0, level: level_of(HEAVY_SPECKS + 10.0) });
        let mut s = summary(100, 40, Some(20.0));
        s.particles = heavy;
        let h = health_of(&s, Some(28.3));
        assert_eq!(h.warnings, vec![HealthWarning::ManySpecks { specks_per_frame: HEAVY_SPECKS + 10.0, flagged_share: 0.4 }]);
        assert!(h.warnings[0].to_string().contains("40 % of analysed frames flagged"), "{}", h.warnings[0]);
        s.frames_anomalous = 10;
        assert!(health_of(&s, Some(28.3)).warnings.is_empty(), "specks, few flags");
        s.particles = Some(ParticleEstimate { specks_per_frame: HEAVY_SPECKS - 1.0, level: level_of(HEAVY_SPECKS - 1.0) });
        s.frames_anomalous = 60;
        assert!(health_of(&s, Some(28.3)).warnings.is_empty(), "many flags, few specks");

        let stretch = |from_s: f64, normal_error: f32, flagged: u64, particles| StretchConditions {
            from_s,
            to_s: from_s + 600.0,
            frames: 40,
            threshold: 2.0 * normal_error,
            normal_error,
            overlay_excluded: 0.0,
            particles,
            picture_contrast: Some(40.0),
            analysed: 100,
            flagged,
            above_threshold: 0.001,
            seconds: 1.0,
        };
        let mut s = summary(300, 45, Some(20.0));
        s.stretches = vec![stretch(0.0, 20.0, 5, None), stretch(600.0, 90.0, 0, None), stretch(1200.0, 20.0, 40, heavy)];
        let h = health_of(&s, Some(28.3));
        assert_eq!(
            h.warnings,
            vec![
                HealthWarning::InStretch {
                    from_s: 600.0,
                    to_s: 1200.0,
                    warning: Box::new(HealthWarning::UnlikeTraining { normal_error: 90.0, reference: 28.3 })
                },
                HealthWarning::InStretch {
                    from_s: 1200.0,
                    to_s: 1800.0,
                    warning: Box::new(HealthWarning::ManySpecks { specks_per_frame: HEAVY_SPECKS + 10.0, flagged_share: 0.4 })
                },
            ]
        );
        assert!(h.warnings[0].to_string().starts_with("from 00:10:00 to 00:20:00: footage unlike"), "{}", h.warnings[0]);
    }

    /// A picture that shows almost nothing (washed out, or too dark) is a warning, whatever is
    /// flagged: below the low contrast, not at it; a long video's washed-out stretch is named.
    #[test]
    fn health_warns_of_a_picture_that_shows_almost_nothing() {
        let mut s = summary(100, 60, Some(5.0));
        s.picture_contrast = Some(1.0);
        let h = health_of(&s, Some(28.3));
        assert_eq!(h.warnings, vec![HealthWarning::LowContrast { picture_contrast: 1.0 }]);
        assert_eq!(h.picture_contrast, Some(1.0));
        assert!(h.warnings[0].to_string().contains("shows almost nothing"), "{}", h.warnings[0]);
        s.frames_anomalous = 0;
        s.frames_analysed = 10;
        assert_eq!(health_of(&s, Some(28.3)).warnings.len(), 1, "with nothing flagged too");
        s.picture_contrast = Some(LOW_CONTRAST);
        assert!(health_of(&s, Some(28.3)).warnings.is_empty());
        s.picture_contrast = None;
        assert!(health_of(&s, Some(28.3)).warnings.is_empty(), "not measured, no warning");
        let stretch = |from_s: f64, picture_contrast| StretchConditions {
            from_s,
            to_s: from_s + 600.0,
            frames: 40,
            threshold: 20.0,
            normal_error: 10.0,
            overlay_excluded: 0.0,
            particles: None,
            picture_contrast,
            analysed: 100,
            flagged: 10,
            above_threshold: 0.001,
            seconds: 1.0,
        };
        s.stretches = vec![stretch(0.0, Some(40.0)), stretch(600.0, Some(2.0))];
        let h = health_of(&s, Some(28.3));
        assert_eq!(
            h.warnings,
            vec![HealthWarning::InStretch {
                from_s: 600.0,
                to_s: 1200.0,
                warning: Box::new(HealthWarning::LowContrast { picture_contrast: 2.0 })
            }]
        );
    }

    /// The decoder's queue holds about the same bytes whatever the frame size.
    #[test]
    fn the_decoders_queue_is_bounded_in_bytes() {
        assert_eq!(queue_len(640, 480), 32);
        assert_eq!(queue_len(320, 240), 32);
        assert_eq!(queue_len(1280, 720), 10);
        assert_eq!(queue_len(1920, 1080), 4);
        assert_eq!(queue_len(8192, 8192), 4);
        assert_eq!(queue_len(0, 0), 32);
    }

    /// Stretches: the nearest whole number of `stretch_s` (one below one and a half of it),
    /// evenly spread; nothing odd for unknown or zero lengths.
    #[test]
    fn stretches_cover_the_video_evenly_from_one_and_a_half_lengths() {
        assert_eq!(stretches(840.0, 600.0), vec![0.0]);
        assert_eq!(stretches(960.0, 600.0), vec![0.0, 480.0]);
        assert_eq!(stretches(3600.0, 600.0).len(), 6);
        assert_eq!(stretches(40.0, 20.0), vec![0.0, 20.0]);
        assert_eq!(stretches(0.0, 600.0), vec![0.0]);
        assert_eq!(stretches(f64::NAN, 600.0), vec![0.0]);
    }
}
