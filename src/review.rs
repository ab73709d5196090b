//! The review pipeline: inputs → frames → detector → (tracker, judge: later stages) → report.
//!
//! A decode thread pulls frames from each source into a bounded channel, so memory stays
//! bounded whatever the length of the footage; the detector scores them in batches (frames of
//! a batch in parallel, results in order). Per analysed frame the score, the anomaly flag and
//! the boxes are appended to `report/frames.csv` and `report/detections.csv` batch by batch, so
//! an interrupted run keeps what it computed; `report/review.json` sums up each input.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use serde::Serialize;

use std::io::Write;

use crate::ingest::{self, DamageReport, Frame, IngestError, IngestOptions, SourceInfo};
use crate::novelty::infer::{grey_of, Detector, ScoredFrame, OVERLAY_SAMPLE_FRAMES};
use crate::novelty::mask::Grey;
use crate::novelty::selffit::{fit_to_footage, learn_baseline_and_threshold, learn_baseline_and_threshold_images, FitBudget, FitReport};
use crate::novelty::{NoveltyError, TrainImage};
use crate::progress::Progress;
use crate::judge::knowledge::{Decision, Knowledge, KnowledgeError, KnowledgeSettings, Policy};
use crate::judge::stop_rule::{StopRule, SHIPPED_STOP_RULE};
use crate::report::export::csv_field;
use crate::report::{sha256_file, sha256_hex, write_atomic, NavChoice, ReportError, ReportSink};
use crate::track::{Track, TrackerParams, Tracker, TrackerStats};

/// Frames scored together.
const BATCH: usize = 16;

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
    /// Navigation logs and the video's wall-clock start, for positions and times.
    pub nav: NavChoice,
    /// Write the report (database, object folders, pages, exports); evaluations that only
    /// collect tracks leave it out.
    pub report: bool,
    /// Seconds of video after which the detector's view of the footage (overlay, usual error,
    /// threshold) is learnt anew: see [`stretches`].
    pub stretch_s: f64,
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
    if info.kind == ingest::SourceKind::Video && det.settings.threshold_rule == "percentile" {
        stretches(info.duration_s.unwrap_or(0.0), stretch_s)
    } else {
        vec![0.0]
    }
}

/// What the detector learnt of one stretch of a video.
#[derive(Clone, Debug, Serialize)]
pub struct StretchConditions {
    pub from_s: f64,
    pub to_s: f64,
    /// Frames it was learnt from.
    pub frames: usize,
    pub threshold: f32,
    /// The usual error of the stretch's normal pixels the threshold comes from.
    pub normal_error: f32,
    pub overlay_excluded: f64,
    /// Wall time spent learning them (reading the frames by seeking, scoring them).
    pub seconds: f64,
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
    directories::ProjectDirs::from("", "", "vip-review").map(|d| d.data_dir().join("knowledge.sqlite")).unwrap_or_else(|| out.join("knowledge.sqlite"))
}

/// Where the review's detector comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum DetectorChoice {
    /// The shipped weights fitted to each input (the default).
    SelfFit,
    /// A trained model file, used as it is.
    Model(PathBuf),
    /// No detector: decode and sample only.
    None,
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
    Report(#[from] ReportError),
}

/// The outcome for one input.
#[derive(Clone, Debug, Serialize)]
pub struct InputSummary {
    pub path: PathBuf,
    pub info: Option<SourceInfo>,
    /// Frames of the stream read (decoded, or left undecoded: `frames_skipped`).
    pub frames_decoded: u64,
    /// Non-reference frames the sampling (rate or every Nth) does not take, left undecoded.
    pub frames_skipped: u64,
    pub frames_analysed: u64,
    /// Analysed frames the detector flagged.
    pub frames_anomalous: u64,
    pub detections: u64,
    /// Objects (tracks kept) and what the tracker did.
    pub objects: u64,
    /// Of those, objects judged new (they became classes) and known.
    pub objects_new: u64,
    pub objects_known: u64,
    pub tracker: Option<TrackerStats>,
    /// Fraction of the picture excluded as a burned-in overlay.
    pub overlay_excluded: f64,
    /// What fitting the detector to this input did (self-fit only).
    pub fit: Option<FitReport>,
    /// The mask threshold used for this input and how it was chosen (with stretches: the first
    /// stretch's, or after a self-fit the whole input's, which the stretches' replace).
    pub threshold: Option<f32>,
    pub threshold_rule: Option<String>,
    /// Conditions learnt per stretch of a long video (empty: one set for the whole input).
    pub stretches: Vec<StretchConditions>,
    /// Presentation time of the first and last analysed frame.
    pub first_time_s: Option<f64>,
    pub last_time_s: Option<f64>,
    pub damage: DamageReport,
    /// Wall time before the main pass: frames spread over the input read by seeking, overlay
    /// and baseline learnt, the detector fitted (self-fit).
    pub prepare_seconds: f64,
    pub seconds: f64,
    /// Decoded frames per second of wall time.
    pub decode_fps: f64,
    /// Why the input could not be (fully) read, if so.
    pub error: Option<String>,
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

/// Where the review's results go, as they are computed (an interrupted run keeps what each
/// sink already wrote).
pub trait Sink {
    /// A video (or set of stills) opened for review, before its first frame.
    fn begin(&mut self, _video: &Path, _info: &SourceInfo) -> Result<(), ReviewError> {
        Ok(())
    }
    /// Scored frames of `video`, in order, a batch at a time.
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), ReviewError>;
    /// An object of `video` whose track closed, and what the class library made of it (none
    /// when the review runs without one).
    fn object(&mut self, video: &Path, track: &Track, decision: Option<&Decision>) -> Result<(), ReviewError>;
    /// The input is done (or could not be read: `summary.error`).
    fn end(&mut self, _summary: &InputSummary) -> Result<(), ReviewError> {
        Ok(())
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

struct NoSink;

impl Sink for NoSink {
    fn frames(&mut self, _: &Path, _: &[ScoredFrame]) -> Result<(), ReviewError> {
        Ok(())
    }
    fn object(&mut self, _: &Path, _: &Track, _: Option<&Decision>) -> Result<(), ReviewError> {
        Ok(())
    }
}

/// [`review`], also handing every result to `extra` (besides the report's own files).
pub fn review_with(cfg: &ReviewConfig, extra: &mut dyn Sink) -> Result<ReviewSummary, ReviewError> {
    std::fs::create_dir_all(&cfg.out).map_err(|source| ReviewError::OutDir { path: cfg.out.clone(), source })?;
    let started = Instant::now();
    let summary_path = cfg.out.join("review.json");
    let mut detector = match &cfg.detector {
        DetectorChoice::Model(p) => Some(Detector::load(p)?),
        DetectorChoice::SelfFit => Some(Detector::shipped()?),
        DetectorChoice::None => None,
    };
    let mut sink = CsvSink::create(&cfg.out, detector.is_some())?;
    let mut knowledge = match (&cfg.knowledge, &cfg.detector) {
        (_, DetectorChoice::None) | (KnowledgeChoice::Off, _) => None,
        (choice, _) => {
            let path = match choice {
                KnowledgeChoice::File(p) => Some(p.as_path()),
                _ => None,
            };
            Some(Knowledge::open(path, Policy::Drqn(StopRule::shipped().map_err(KnowledgeError::from)?), KnowledgeSettings::default())?)
        }
    };
    let classes_at_start = knowledge.as_ref().map_or(0, |k| k.class_names().len());
    let mut report = match cfg.report {
        true => Some(ReportSink::create(&cfg.out, &run_parameters(cfg), &run_models(cfg), cfg.ingest.clone(), cfg.nav.clone(), cfg.inputs.len(), detector.is_some())?),
        false => None,
    };
    let mut summary = ReviewSummary {
        tool: format!("vip-review {}", env!("CARGO_PKG_VERSION")),
        out: cfg.out.clone(),
        inputs: Vec::new(),
        seconds: 0.0,
        detector: match (&cfg.detector, &detector) {
            (DetectorChoice::Model(p), Some(d)) => format!("{} ({})", p.display(), d.config().describe()),
            (DetectorChoice::SelfFit, Some(d)) => format!("shipped weights fitted to each input ({})", d.config().describe()),
            _ => "none".into(),
        },
        knowledge: None,
    };
    for path in &cfg.inputs {
        // Each input is fitted afresh from the shipped weights: the first takes the copy loaded
        // above, later ones load their own.
        let mut fitted = match cfg.detector {
            DetectorChoice::SelfFit => Some(match detector.take() {
                Some(d) => d,
                None => Detector::shipped()?,
            }),
            _ => None,
        };
        let det = if fitted.is_some() { fitted.as_mut() } else { detector.as_mut() };
        let mut no_report = NoSink;
        let report_sink: &mut dyn Sink = match report.as_mut() {
            Some(r) => r,
            None => &mut no_report,
        };
        let done = review_input(path, cfg, det, knowledge.as_mut(), &mut Both(&mut sink, &mut Both(report_sink, extra)));
        let input = match done {
            Ok(i) => i,
            Err(e) => {
                // What was committed stays; the run is marked failed and the pages rendered.
                let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
                if let Some(r) = report.as_mut() {
                    let _ = r.finish(Some(&e.to_string()), &classes);
                }
                return Err(e);
            }
        };
        summary.inputs.push(input);
        summary.seconds = started.elapsed().as_secs_f64();
        summary.knowledge = knowledge.as_ref().map(|k| KnowledgeSummary {
            path: k.path().map(Path::to_owned),
            classes_at_start,
            classes: k.class_names(),
            retrainings: k.retrainings,
            extensions: k.extensions,
            wait_seconds: k.retrain_seconds,
        });
        // Written after every input, so that an interrupted batch keeps what was done.
        write_json(&summary_path, &summary)?;
    }
    let classes = knowledge.as_ref().map(|k| k.class_names()).unwrap_or_default();
    if let Some(r) = report.as_mut() {
        r.finish(None, &classes)?;
    }
    Ok(summary)
}

/// The run's parameters as the report database records them.
fn run_parameters(cfg: &ReviewConfig) -> serde_json::Value {
    serde_json::json!({
        "inputs": cfg.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "out": cfg.out.display().to_string(),
        "sampling": format!("{:?}", cfg.ingest.sampling),
        "size": cfg.ingest.size,
        "detector": match &cfg.detector {
            DetectorChoice::SelfFit => "self-fit".to_string(),
            DetectorChoice::Model(p) => p.display().to_string(),
            DetectorChoice::None => "none".to_string(),
        },
        "knowledge": match &cfg.knowledge {
            KnowledgeChoice::File(p) => p.display().to_string(),
            KnowledgeChoice::InMemory => "in memory".to_string(),
            KnowledgeChoice::Off => "off".to_string(),
        },
        "nav": cfg.nav.files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "nav_tolerance_s": cfg.nav.tolerance_s,
        "start_time": cfg.nav.start_time.map(|t| crate::timefmt::format_timestamp(t, 3)),
    })
}

/// The model files a run used, with their SHA-256.
fn run_models(cfg: &ReviewConfig) -> serde_json::Value {
    let mut models = Vec::new();
    match &cfg.detector {
        DetectorChoice::Model(p) => models.push(serde_json::json!({
            "role": "detector",
            "path": p.display().to_string(),
            "sha256": sha256_file(p).map(|(_, h)| h),
        })),
        DetectorChoice::SelfFit => models.push(serde_json::json!({
            "role": "detector (shipped, fitted to each input)",
            "path": crate::novelty::infer::SHIPPED_NAME,
            "sha256": sha256_hex(crate::novelty::infer::SHIPPED),
        })),
        DetectorChoice::None => {}
    }
    if cfg.knowledge != KnowledgeChoice::Off && cfg.detector != DetectorChoice::None {
        models.push(serde_json::json!({ "role": "stop rule (shipped)", "path": "models/stop-rule.safetensors", "sha256": sha256_hex(SHIPPED_STOP_RULE) }));
    }
    serde_json::Value::Array(models)
}

/// Two sinks as one.
struct Both<'a>(&'a mut dyn Sink, &'a mut dyn Sink);

impl Sink for Both<'_> {
    fn begin(&mut self, video: &Path, info: &SourceInfo) -> Result<(), ReviewError> {
        self.0.begin(video, info)?;
        self.1.begin(video, info)
    }
    fn end(&mut self, summary: &InputSummary) -> Result<(), ReviewError> {
        self.0.end(summary)?;
        self.1.end(summary)
    }
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), ReviewError> {
        self.0.frames(video, scored)?;
        self.1.frames(video, scored)
    }
    fn object(&mut self, video: &Path, track: &Track, decision: Option<&Decision>) -> Result<(), ReviewError> {
        self.0.object(video, track, decision)?;
        self.1.object(video, track, decision)
    }
}

fn review_input(path: &Path, cfg: &ReviewConfig, detector: Option<&mut Detector>, knowledge: Option<&mut Knowledge>, sink: &mut dyn Sink) -> Result<InputSummary, ReviewError> {
    let summary = review_input_frames(path, cfg, detector, knowledge, sink)?;
    sink.end(&summary)?;
    Ok(summary)
}

fn review_input_frames(path: &Path, cfg: &ReviewConfig, mut detector: Option<&mut Detector>, mut knowledge: Option<&mut Knowledge>, sink: &mut dyn Sink) -> Result<InputSummary, ReviewError> {
    let started = Instant::now();
    let mut summary = InputSummary {
        path: path.to_owned(),
        info: None,
        frames_decoded: 0,
        frames_skipped: 0,
        frames_analysed: 0,
        frames_anomalous: 0,
        detections: 0,
        objects: 0,
        objects_new: 0,
        objects_known: 0,
        tracker: None,
        overlay_excluded: 0.0,
        fit: None,
        threshold: None,
        threshold_rule: None,
        stretches: Vec::new(),
        first_time_s: None,
        last_time_s: None,
        damage: DamageReport::default(),
        prepare_seconds: 0.0,
        seconds: 0.0,
        decode_fps: 0.0,
        error: None,
    };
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
    if let Some(det) = detector.as_deref_mut().filter(|d| cfg.detector != DetectorChoice::SelfFit && d.settings.threshold_rule == "percentile") {
        let starts = stretch_starts(det, source.info(), cfg.stretch_s);
        if starts.len() > 1 {
            if let Some(c) = learn_stretch(det, path, (starts[0], starts[1]), &cfg.ingest) {
                summary.overlay_excluded = c.overlay_excluded;
                summary.threshold = Some(c.threshold);
                summary.threshold_rule = Some(det.settings.threshold_rule.clone());
                summary.stretches.push(c);
                first_stretch_learnt = true;
            }
        }
    }
    if let Some(det) = detector.as_deref_mut().filter(|_| !first_stretch_learnt) {
        let self_fit = cfg.detector == DetectorChoice::SelfFit;
        let info = source.info().clone();
        let budget = if self_fit { Some(FitBudget::measure(det, estimated_analysed(&info, &cfg.ingest.sampling))?) } else { None };
        // Frames spread over this input (seeking, not a pass): for the overlay and the fit.
        let count = budget.as_ref().map_or(OVERLAY_SAMPLE_FRAMES, |b| b.frames_to_read(info.duration_s.unwrap_or(0.0)));
        let spread = if info.kind == ingest::SourceKind::Video {
            ingest::spread_frames(path, count, &cfg.ingest, false).unwrap_or_default()
        } else {
            ingest::spread_stills(path, count, &cfg.ingest).unwrap_or_default()
        };
        summary.overlay_excluded = det.learn_overlay(&spread);
        match &budget {
            // (The fit learns the baseline itself, after fitting.)
            // A model whose threshold is the percentile rule's gets this input's own.
            None if det.settings.threshold_rule == "percentile" && !spread.is_empty() => {
                if let Err(e) = learn_baseline_and_threshold(det, &spread) {
                    summary.error = Some(format!("{}: cannot set the detector's threshold: {e}", path.display()));
                    return Ok(summary);
                }
            }
            None => det.learn_baseline(&spread)?,
            Some(budget) => {
                let progress = Progress::new(None, "fit", "steps", cfg.quiet);
                match fit_to_footage(det, &spread, budget, &progress) {
                    Ok(fit) => summary.fit = Some(fit),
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
        summary.threshold_rule = Some(det.settings.threshold_rule.clone());
    }
    summary.prepare_seconds = started.elapsed().as_secs_f64();
    let info = source.info().clone();
    sink.begin(path, &info)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let progress = Progress::new(info.frames_expected, &name, "frames", cfg.quiet);
    summary.info = Some(info);

    let (tx, rx) = mpsc::sync_channel::<Msg>(32);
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
        let _ = tx.send(Msg::Done { decoded: source.frames_decoded(), skipped: source.frames_skipped(), damage: source.damage().clone(), error });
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
    let mut batch: Vec<Frame> = Vec::with_capacity(BATCH);
    let mut failure = None;
    // A closed track: judged against the library, then handed to the sinks.
    let close = |t: &Track, summary: &mut InputSummary, knowledge: Option<&mut Knowledge>, sink: &mut dyn Sink| -> Result<(), ReviewError> {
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
        sink.object(path, t, decision.as_ref())
    };
    let flush = |batch: &mut Vec<Frame>, detector: Option<&Detector>, summary: &mut InputSummary, tracker: &mut Tracker, knowledge: Option<&mut Knowledge>, sink: &mut dyn Sink| -> Result<(), ReviewError> {
        let mut knowledge = knowledge;
        if batch.is_empty() {
            return Ok(());
        }
        let scored = match detector {
            Some(det) => det.score(batch)?,
            None => batch.iter().map(|f| ScoredFrame { index: f.index, time_s: f.time_s, score: 0.0, anomalous: false, boxes: Vec::new() }).collect(),
        };
        for s in &scored {
            summary.frames_anomalous += s.anomalous as u64;
            summary.detections += s.boxes.len() as u64;
        }
        sink.frames(path, &scored)?;
        let motions = tracker.motions(batch);
        for ((f, s), m) in batch.iter().zip(&scored).zip(motions) {
            for t in tracker.push_moved(f, s, None, m) {
                close(&t, summary, knowledge.as_deref_mut(), sink)?;
            }
        }
        batch.clear();
        Ok(())
    };
    for msg in rx {
        match msg {
            Msg::Frame(f) => {
                // Entering a stretch: the frames before it are scored with the last one's
                // conditions, then this one's are learnt.
                if next_stretch < starts.len() && f.time_s + 1e-6 >= starts[next_stretch] && failure.is_none() {
                    if let Err(e) = flush(&mut batch, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink) {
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
                if batch.len() == BATCH && failure.is_none() {
                    if let Err(e) = flush(&mut batch, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink) {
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
        if let Err(e) = flush(&mut batch, detector.as_deref(), &mut summary, &mut tracker, knowledge.as_deref_mut(), sink) {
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
    progress.finish();
    summary.seconds = started.elapsed().as_secs_f64();
    summary.decode_fps = summary.frames_decoded as f64 / summary.seconds.max(1e-9);
    match failure {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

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
    let kept = ingest::spread_frames_within_map(path, Some((from_s, to_s)), STRETCH_FRAMES, opts, false, |f| (grey_of(&f), TrainImage::from_frame(&f, w, h))).ok()?;
    let (greys, images): (Vec<Grey>, Vec<TrainImage>) = kept.into_iter().unzip();
    if images.len() < 8 {
        return None;
    }
    let before = (det.exclude.clone(), det.baseline_map.clone(), det.settings.mask.threshold, det.rarity.clone());
    let overlay_excluded = det.learn_overlay_from(&greys);
    drop(greys);
    match learn_baseline_and_threshold_images(det, &images) {
        Ok((threshold, normal_error)) => Some(StretchConditions { from_s, to_s, frames: images.len(), threshold, normal_error, overlay_excluded, seconds: started.elapsed().as_secs_f64() }),
        Err(_) => {
            (det.exclude, det.baseline_map, det.settings.mask.threshold, det.rarity) = before;
            None
        }
    }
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

/// Per-frame scores, per-frame boxes and objects' tracks as CSV, appended as they come (the
/// objects themselves are in the report database and its exports).
struct CsvSink {
    /// False without a detector: the score column stays empty.
    with_scores: bool,
    frames: Csv,
    detections: Csv,
    tracks: Csv,
}

struct Csv {
    w: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl Csv {
    fn create(dir: &Path, name: &str, header: &str) -> Result<Self, ReviewError> {
        let path = dir.join(name);
        let file = std::fs::File::create(&path).map_err(|source| ReviewError::Write { path: path.clone(), source })?;
        let mut csv = Csv { w: std::io::BufWriter::new(file), path };
        csv.line(format_args!("{header}"))?;
        Ok(csv)
    }

    fn line(&mut self, args: std::fmt::Arguments) -> Result<(), ReviewError> {
        writeln!(self.w, "{args}").map_err(|source| ReviewError::Write { path: self.path.clone(), source })
    }

    fn flush(&mut self) -> Result<(), ReviewError> {
        self.w.flush().map_err(|source| ReviewError::Write { path: self.path.clone(), source })
    }
}

impl CsvSink {
    fn create(dir: &Path, with_scores: bool) -> Result<Self, ReviewError> {
        Ok(CsvSink {
            with_scores,
            frames: Csv::create(dir, "frames.csv", "video,frame_index,time_s,score,anomalous,boxes")?,
            detections: Csv::create(dir, "detections.csv", "video,frame_index,time_s,x0,y0,x1,y1,max_error,mean_error,area_model_px")?,
            tracks: Csv::create(dir, "tracks.csv", "video,object,frame_index,time_s,x0,y0,x1,y1,score")?,
        })
    }
}

impl Sink for CsvSink {
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), ReviewError> {
        let v = csv_field(&video.display().to_string());
        for s in scored {
            let score = if self.with_scores { format!("{:.2}", s.score) } else { String::new() };
            self.frames.line(format_args!("{v},{},{:.6},{score},{},{}", s.index, s.time_s, s.anomalous as u8, s.boxes.len()))?;
        }
        self.frames.flush()?;
        for s in scored {
            for b in &s.boxes {
                self.detections.line(format_args!("{v},{},{:.6},{},{},{},{},{:.1},{:.1},{}", s.index, s.time_s, b.x0, b.y0, b.x1, b.y1, b.max_error, b.mean_error, b.area))?;
            }
        }
        self.detections.flush()
    }

    fn object(&mut self, video: &Path, track: &Track, _: Option<&Decision>) -> Result<(), ReviewError> {
        let v = csv_field(&video.display().to_string());
        for b in &track.boxes {
            self.tracks.line(format_args!("{v},{},{},{:.6},{:.0},{:.0},{:.0},{:.0},{:.1}", track.id, b.frame_index, b.time_s, b.x0, b.y0, b.x1, b.y1, b.score))?;
        }
        self.tracks.flush()
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReviewError> {
    let text = serde_json::to_string_pretty(value).expect("summary serialises");
    Ok(write_atomic(path, text.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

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
