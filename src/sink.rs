//! Where the review's results go: the [`Sink`] interface and what it is handed.
//!
//! The review calls a sink as it goes (an input begins, batches of scored frames, each object
//! whose track closed with its decision, the input ends, the run ends); the report
//! (`crate::report`), the lab's evaluations and tests are sinks. The binary composes the sinks
//! it wants with [`Both`]; the review knows none of them.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::ingest::{DamageReport, SourceInfo};
use crate::judge::knowledge::Decision;
use crate::novelty::infer::ScoredFrame;
use crate::novelty::infer::ThresholdOrigin;
use crate::novelty::particles::ParticleEstimate;
use crate::novelty::selffit::FitReport;
use crate::track::{Track, TrackerStats};

/// A sink's failure, with its cause kept (its message is the cause's).
#[derive(Debug)]
pub struct SinkError(Box<dyn std::error::Error + Send + Sync + 'static>);

impl SinkError {
    pub fn new(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        SinkError(Box::new(e))
    }
    /// The error the sink failed with.
    pub fn cause(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        self.0.as_ref()
    }
}

impl std::fmt::Display for SinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for SinkError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// Where the review's results go, as they are computed (an interrupted run keeps what each
/// sink already wrote).
pub trait Sink {
    /// A video (or set of stills) opened for review, before its first frame.
    fn begin(&mut self, _video: &Path, _info: &SourceInfo) -> Result<(), SinkError> {
        Ok(())
    }
    /// Scored frames of `video`, in order, a batch at a time.
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError>;
    /// An object of `video` whose track closed, and what the class library made of it (none
    /// when the review runs without one).
    fn object(&mut self, video: &Path, track: &Track, decision: Option<&Decision>) -> Result<(), SinkError>;
    /// The input is done (or could not be read: `summary.error`).
    fn end(&mut self, _summary: &InputSummary) -> Result<(), SinkError> {
        Ok(())
    }
    /// The run is over: `error` says why it stopped early (none: every input was reviewed);
    /// `classes` are the class library's names at the end.
    fn finish(&mut self, _error: Option<&str>, _classes: &[String]) -> Result<(), SinkError> {
        Ok(())
    }
}

/// A sink that keeps nothing.
pub struct NoSink;

impl Sink for NoSink {
    fn frames(&mut self, _: &Path, _: &[ScoredFrame]) -> Result<(), SinkError> {
        Ok(())
    }
    fn object(&mut self, _: &Path, _: &Track, _: Option<&Decision>) -> Result<(), SinkError> {
        Ok(())
    }
}

/// Two sinks as one: each call goes to the first, then the second.
pub struct Both<'a>(pub &'a mut dyn Sink, pub &'a mut dyn Sink);

impl Sink for Both<'_> {
    fn begin(&mut self, video: &Path, info: &SourceInfo) -> Result<(), SinkError> {
        self.0.begin(video, info)?;
        self.1.begin(video, info)
    }
    fn end(&mut self, summary: &InputSummary) -> Result<(), SinkError> {
        self.0.end(summary)?;
        self.1.end(summary)
    }
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        self.0.frames(video, scored)?;
        self.1.frames(video, scored)
    }
    fn object(&mut self, video: &Path, track: &Track, decision: Option<&Decision>) -> Result<(), SinkError> {
        self.0.object(video, track, decision)?;
        self.1.object(video, track, decision)
    }
    fn finish(&mut self, error: Option<&str>, classes: &[String]) -> Result<(), SinkError> {
        // Both are told, even when the first fails.
        let first = self.0.finish(error, classes);
        self.1.finish(error, classes)?;
        first
    }
}

/// The outcome for one input.
#[derive(Clone, Debug, Serialize)]
pub struct InputSummary {
    #[serde(serialize_with = "crate::files::lossy_path")]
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
    /// The self-fit was left out: the input had only this many frames to fit on.
    pub not_fitted: Option<usize>,
    /// The mask threshold used for this input and how it was chosen (with stretches: the first
    /// stretch's, or after a self-fit the whole input's, which the stretches' replace).
    pub threshold: Option<f32>,
    pub threshold_rule: Option<ThresholdOrigin>,
    /// The footage's usual error the percentile threshold came from (the first stretch's, or
    /// the fit's): how well the model redraws this footage's normal seabed.
    pub normal_error: Option<f32>,
    /// How far the detector can be trusted here, and what the review warns of.
    pub health: Option<Health>,
    /// Suspended particles in frames spread over the input (the first stretch's with
    /// stretches).
    pub particles: Option<ParticleEstimate>,
    /// The picture's contrast in the same frames ([`crate::novelty::picture::contrast_of`]).
    pub picture_contrast: Option<f32>,
    /// With the memory bank (`--with-bank`): the share of the frames spread over the input
    /// whose view shared ground with every other's (the camera dwelt on one place), where the
    /// bank compares each place only with other places of the same ground.
    pub bank_dwelling: Option<f64>,
    /// With the memory bank: the share of those frames' cells left out of it as what the
    /// autoencoder already finds there (a large share: the two disagree about most of the
    /// picture, and the bank has little of the footage to compare with).
    pub bank_left_out: Option<f64>,
    /// Mean over analysed frames of the share of the picture above the threshold.
    pub above_threshold: f64,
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

impl InputSummary {
    /// An input before anything is known of it.
    pub fn new(path: &Path) -> Self {
        InputSummary {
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
            not_fitted: None,
            threshold: None,
            threshold_rule: None,
            normal_error: None,
            health: None,
            particles: None,
            picture_contrast: None,
            bank_dwelling: None,
            bank_left_out: None,
            above_threshold: 0.0,
            stretches: Vec::new(),
            first_time_s: None,
            last_time_s: None,
            damage: DamageReport::default(),
            prepare_seconds: 0.0,
            seconds: 0.0,
            decode_fps: 0.0,
            error: None,
        }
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
    /// Suspended particles in the frames it was learnt from, and the picture's contrast.
    pub particles: Option<ParticleEstimate>,
    pub picture_contrast: Option<f32>,
    /// Frames of the stretch analysed with these conditions, those flagged, and the mean share
    /// of the picture above the threshold in them.
    pub analysed: u64,
    pub flagged: u64,
    pub above_threshold: f64,
    /// Wall time spent learning them (reading the frames by seeking, scoring them).
    pub seconds: f64,
}

/// How far the detector can be trusted on an input: figures and what the review warns of.
#[derive(Clone, Debug, Serialize)]
pub struct Health {
    /// The footage's usual error ([`InputSummary::normal_error`]) and the largest the model had
    /// on the footage it was validated on, and their ratio (none when the model records no
    /// reference).
    pub normal_error: Option<f32>,
    pub reference_normal_error: Option<f32>,
    pub error_ratio: Option<f32>,
    /// Analysed frames flagged.
    pub flagged_share: f64,
    /// Mean share of the picture above the threshold ([`InputSummary::above_threshold`]).
    pub above_threshold: f64,
    /// Suspended particles ([`InputSummary::particles`]).
    pub particles: Option<ParticleEstimate>,
    /// The picture's contrast ([`InputSummary::picture_contrast`]).
    pub picture_contrast: Option<f32>,
    /// Share of the picture excluded as a burned-in overlay.
    pub overlay_excluded: f64,
    /// What the review warns of: for the whole input, and for each stretch of a long video its
    /// own ([`HealthWarning::InStretch`]).
    pub warnings: Vec<HealthWarning>,
}

/// A usual error's ratio to the model's reference (none without either, or with a reference
/// that is not positive).
pub fn error_ratio(normal_error: Option<f32>, reference: Option<f32>) -> Option<f32> {
    normal_error.zip(reference).filter(|&(_, r)| r > 0.0).map(|(n, r)| n / r)
}

/// What the review warns a biologist of.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum HealthWarning {
    /// The model redraws this footage's normal seabed much worse than the footage it was
    /// validated on: its errors are large everywhere, so objects are likely missed, and where
    /// the threshold is held at [`crate::novelty::infer::THRESHOLD_CAP_REFERENCES`] times the
    /// reference some detections may be seabed.
    UnlikeTraining { normal_error: f32, reference: f32 },
    /// Not one analysed frame was flagged.
    NothingFlagged { analysed: u64 },
    /// Too few frames to fit the detector to the footage: the shipped weights were used as they
    /// are.
    NotFitted { frames: usize },
    /// Bright specks fill the picture (suspended particles, or fine bright texture the count
    /// cannot tell from them) and many frames are flagged: many detections are likely specks,
    /// and small objects among them may be missed.
    ManySpecks { specks_per_frame: f32, flagged_share: f64 },
    /// The picture shows almost nothing (its contrast below
    /// [`crate::novelty::picture::LOW_CONTRAST`]): washed out by haze and light, or too dark.
    /// Objects may not be told from the water, and detections may be noise.
    LowContrast { picture_contrast: f32 },
    /// A warning for one stretch of a long video (seconds from its start).
    InStretch { from_s: f64, to_s: f64, warning: Box<HealthWarning> },
}

impl std::fmt::Display for HealthWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HealthWarning::UnlikeTraining { normal_error, reference } => write!(
                f,
                "footage unlike the detector's training: its usual error is {normal_error:.1}, {:.1}× the {reference:.1} of the footage it was validated on, so objects are likely missed and some detections may be seabed (check the video by eye, or train a detector on this site's normal footage)",
                normal_error / reference
            ),
            HealthWarning::NotFitted { frames } => write!(
                f,
                "only {frames} frames to fit the detector on ({} needed): the shipped weights were used as they are, not fitted to this footage",
                crate::novelty::selffit::MIN_FIT_FRAMES
            ),
            HealthWarning::NothingFlagged { analysed } => {
                write!(f, "no frame flagged in {analysed} analysed: the footage may hold nothing, or the detector cannot see here")
            }
            HealthWarning::ManySpecks { specks_per_frame, flagged_share } => write!(
                f,
                "bright specks all over the picture ({specks_per_frame:.0} a frame: suspended particles or fine bright texture) and {:.0} % of analysed frames flagged: many detections are likely specks, not objects, and small objects among them may be missed",
                100.0 * flagged_share
            ),
            HealthWarning::LowContrast { picture_contrast } => write!(
                f,
                "the picture shows almost nothing: the middle 80 % of its pixels span {picture_contrast:.0} grey levels (washed out by haze or the lamps, or too dark), so objects may not be told from the water and detections may be noise"
            ),
            HealthWarning::InStretch { from_s, to_s, warning } => write!(
                f,
                "from {} to {}: {warning}",
                crate::timefmt::format_hms(*from_s, 0),
                crate::timefmt::format_hms(*to_s, 0)
            ),
        }
    }
}
