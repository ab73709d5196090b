//! The review pipeline: inputs → frames → (detector, tracker, judge: later stages) → report.
//!
//! A decode thread pulls frames from each source into a bounded channel, so memory stays
//! bounded whatever the length of the footage; the consumer side analyses them in order.
//! Today the pipeline ends after ingest: it records, per input, what was decoded and analysed
//! and any damage, in `report/review.json`.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use serde::Serialize;

use crate::ingest::{self, DamageReport, Frame, IngestError, IngestOptions, SourceInfo};
use crate::progress::Progress;

/// What to review and how.
#[derive(Clone, Debug)]
pub struct ReviewConfig {
    pub inputs: Vec<PathBuf>,
    pub out: PathBuf,
    pub ingest: IngestOptions,
    pub quiet: bool,
}

/// Errors that stop a review as a whole (an unreadable input does not: it is recorded).
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("{path}: cannot create the report folder: {source}")]
    OutDir { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot write: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

/// The outcome for one input.
#[derive(Clone, Debug, Serialize)]
pub struct InputSummary {
    pub path: PathBuf,
    pub info: Option<SourceInfo>,
    pub frames_decoded: u64,
    pub frames_analysed: u64,
    /// Presentation time of the first and last analysed frame.
    pub first_time_s: Option<f64>,
    pub last_time_s: Option<f64>,
    pub damage: DamageReport,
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
}

impl ReviewSummary {
    pub fn failed_inputs(&self) -> usize {
        self.inputs.iter().filter(|i| i.error.is_some()).count()
    }
}

enum Msg {
    Frame(Frame),
    Done { decoded: u64, damage: DamageReport, error: Option<IngestError> },
}

/// Reviews every input in turn; an input that fails is recorded and the others go on.
pub fn review(cfg: &ReviewConfig) -> Result<ReviewSummary, ReviewError> {
    std::fs::create_dir_all(&cfg.out).map_err(|source| ReviewError::OutDir { path: cfg.out.clone(), source })?;
    let started = Instant::now();
    let summary_path = cfg.out.join("review.json");
    let mut summary = ReviewSummary {
        tool: format!("vip-review {}", env!("CARGO_PKG_VERSION")),
        out: cfg.out.clone(),
        inputs: Vec::new(),
        seconds: 0.0,
    };
    for path in &cfg.inputs {
        summary.inputs.push(review_input(path, cfg));
        summary.seconds = started.elapsed().as_secs_f64();
        // Written after every input, so that an interrupted batch keeps what was done.
        write_json(&summary_path, &summary)?;
    }
    Ok(summary)
}

fn review_input(path: &Path, cfg: &ReviewConfig) -> InputSummary {
    let started = Instant::now();
    let mut summary = InputSummary {
        path: path.to_owned(),
        info: None,
        frames_decoded: 0,
        frames_analysed: 0,
        first_time_s: None,
        last_time_s: None,
        damage: DamageReport::default(),
        seconds: 0.0,
        decode_fps: 0.0,
        error: None,
    };
    let mut source = match ingest::open(path, &cfg.ingest) {
        Ok(s) => s,
        Err(e) => {
            summary.error = Some(e.to_string());
            return summary;
        }
    };
    let info = source.info().clone();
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
        let _ = tx.send(Msg::Done { decoded: source.frames_decoded(), damage: source.damage().clone(), error });
    });
    for msg in rx {
        match msg {
            Msg::Frame(f) => {
                summary.frames_analysed += 1;
                summary.first_time_s.get_or_insert(f.time_s);
                summary.last_time_s = Some(f.time_s);
                progress.set_position(f.index + 1);
                let elapsed = started.elapsed().as_secs_f64().max(1e-3);
                progress.set_message(format!("{:.1}× real time", f.time_s / elapsed));
            }
            Msg::Done { decoded, damage, error } => {
                summary.frames_decoded = decoded;
                summary.damage = damage;
                summary.error = error.map(|e| e.to_string());
            }
        }
    }
    let _ = decoder.join();
    progress.finish();
    summary.seconds = started.elapsed().as_secs_f64();
    summary.decode_fps = summary.frames_decoded as f64 / summary.seconds.max(1e-9);
    summary
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReviewError> {
    let text = serde_json::to_string_pretty(value).expect("summary serialises");
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text).map_err(|source| ReviewError::Write { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| ReviewError::Write { path: path.to_owned(), source })
}
