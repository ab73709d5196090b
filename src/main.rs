//! The `vip-review` command line: parses arguments, calls the library, prints, sets the exit
//! code. Exit codes: 0 success, 1 failure, 2 usage error (clap), 3 some inputs unreadable.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use vip_review::ingest::{parse_size, IngestOptions, Sampling};
use vip_review::progress::Progress;
use vip_review::review::{default_knowledge_path, review, DetectorChoice, KnowledgeChoice, ReviewConfig};
use vip_review::synth::objects::{class_index, CLASSES};
use vip_review::synth::water::WaterType;
use vip_review::synth::{self, SynthConfig};
use vip_review::timefmt::parse_iso8601;

/// Reviews recorded ROV pipeline-inspection video: finds what is not seabed or pipe, follows
/// it over time, says whether it is a known kind of object or a new one, and writes a report.
///
/// Main job:  vip-review footage.mp4 --out report/
#[derive(Parser, Debug)]
#[command(name = "vip-review", version, args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    review: ReviewArgs,
    /// No progress bars (errors and the final summary are still printed).
    #[arg(short, long, global = true)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ReviewArgs {
    /// Videos (any container/codec FFmpeg reads), folders of still images, image files, or
    /// .txt/.lst files listing images. Each is reviewed in turn.
    #[arg(required = true, value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Folder the report is written to (created if missing).
    #[arg(long, required = true, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Analyse every Nth frame (by frame index) instead of a fixed rate.
    #[arg(long, value_name = "N", conflicts_with = "fps")]
    every: Option<u64>,
    /// Analyse this many frames per second of video, chosen by timestamp (right for variable
    /// frame rates too). Default 5; use --every 1 for every frame.
    #[arg(long, value_name = "F")]
    fps: Option<f64>,
    /// Size frames are converted to for analysis, WIDTHxHEIGHT (default: the video's own).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Decoder threads (default: one per core).
    #[arg(long, value_name = "N", default_value_t = 0)]
    threads: usize,
    /// Seconds between two still images, for photo transects (sets their timestamps).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    stills_interval: f64,
    /// Decode every frame of a video (by default the non-reference frames the sampling, --fps
    /// or --every, does not take are left undecoded: the same frames are analysed, for less
    /// decoding).
    #[arg(long)]
    decode_all: bool,
    /// Novelty detector to use as it is (from train-detector / eval-detector). By default the
    /// shipped weights are fitted to each input first (a bounded fine-tune, reported).
    #[arg(long, value_name = "FILE", conflicts_with = "no_detector")]
    model: Option<PathBuf>,
    /// Decode and sample only: no novelty detection.
    #[arg(long)]
    no_detector: bool,
    /// The class library (SQLite) objects are judged against and new classes go to, carried
    /// from one inspection to the next. Default: $XDG_DATA_HOME/vip-review/knowledge.sqlite
    /// (~/.local/share/vip-review/knowledge.sqlite).
    #[arg(long, value_name = "FILE", conflicts_with = "no_knowledge")]
    knowledge: Option<PathBuf>,
    /// Judge objects against a library kept in memory for this run only (nothing read or kept).
    #[arg(long)]
    no_knowledge: bool,
    /// ROV navigation log for positions: CSV (a time column, seconds from the video's start
    /// such as time_s or wall-clock ISO 8601 such as timestamp; latitude, longitude, depth,
    /// heading in common spellings), NMEA 0183 (GGA/RMC/ZDA/DPT/HDT) or an SRT telemetry
    /// sidecar. Give one for all inputs or one per input, in order.
    #[arg(long, value_name = "FILE")]
    nav: Vec<PathBuf>,
    /// Seconds within which a navigation sample is joined to a detection (interpolated between
    /// samples on both sides, else the nearest); beyond, no position. VARS's window.
    #[arg(long, value_name = "S", default_value_t = vip_review::nav::DEFAULT_TOLERANCE_S)]
    nav_tolerance: f64,
    /// A video longer than one and a half of these (seconds) is taken in stretches of about
    /// this length, each with its own overlay, usual error and percentile threshold (learnt
    /// from frames spread over the stretch): water, seabed and lights change over a dive.
    #[arg(long, value_name = "S", default_value_t = vip_review::review::DEFAULT_STRETCH_S)]
    stretch: f64,
    /// Wall-clock time of the (first) video's first frame, ISO 8601 (e.g.
    /// 2026-06-01T08:00:00Z), when its container has none or it is wrong.
    #[arg(long, value_name = "TIME")]
    start_time: Option<String>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render synthetic ROV pipeline-survey footage with exact ground truth: video.mp4,
    /// truth.json (objects and per-frame boxes), masks/NNNNNN.png (object ids, 0 = background)
    /// and nav.csv (ROV navigation).
    Synth(SynthArgs),
    /// Train a novelty detector (autoencoder) on curated normal footage — seabed and pipeline
    /// without objects — for reuse with `--model` on later dives at that site.
    TrainDetector(TrainArgs),
    /// Evaluate a detector on synth output folders (video.mp4 + truth.json + masks/): mask
    /// Dice, frame false-positive/negative rates, pixel AUROC, object recall. With --sweep,
    /// choose the mask threshold that maximises mean Dice (use validation dives, not test dives).
    EvalDetector(EvalArgs),
    /// Evaluate object tracking on synth output folders: how many ground-truth objects map to
    /// exactly one track, fragmentation, merges, misses and false tracks. Boxes come from the
    /// review's detector (self-fit, or --model) or, with --truth-boxes, from the truth itself
    /// (the tracker alone).
    EvalObjects(EvalObjectsArgs),
    /// Evaluate the object classifier (crop features + one-vs-rest RBF SVM with Platt
    /// probabilities) on crops of synth objects, split by object: feature choice, a grid search
    /// of C and gamma, held-out accuracy, and accuracy against the number of classes.
    EvalClassifier(EvalClassifierArgs),
    /// Train the learned stop rule (DRQN: LSTM(32) → Dense(16) → Dense(3)) on episodes drawn
    /// from synth dives: each episode is one object's crop sequence judged by a classifier
    /// trained on a random subset of classes that holds the object's class or not.
    TrainStopRule(TrainStopArgs),
    /// Compare stop rules on held-out episodes: DRQN variants (gamma, step reward) against the
    /// thesis's baselines (a dense net on the first crop, on the last crop) and a tuned
    /// confidence/entropy threshold rule; mean crops used and known/new accuracy ± 95 % CI.
    EvalStopRule(EvalStopArgs),
    /// The class library, for the human in the loop: list classes, rename one (unknown-0007 →
    /// a species name), merge two that are one kind.
    Classes(ClassesArgs),
    /// Known/new accuracy over a series of synth dives reviewed in order with one class library
    /// carried between them (starting empty): the learned stop rule against the baselines, each
    /// given the same series. Objects come from the truth (one track each), so this measures the
    /// classifier, the stop rule and the library, not the detector.
    EvalKnowledge(EvalKnowledgeArgs),
    /// Render a report's pages and exports again from its database (report.sqlite), for
    /// example after an interrupted run (the pages are otherwise written after each input).
    Render(RenderArgs),
}

#[derive(Args, Debug)]
struct RenderArgs {
    /// The report folder (holding report.sqlite).
    #[arg(value_name = "DIR")]
    report: PathBuf,
}

#[derive(Args, Debug)]
struct EvalKnowledgeArgs {
    /// The series, in review order.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    truth: Vec<PathBuf>,
    /// Dives whose episodes train the baselines (dense nets, threshold rule); not the series.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    train_truth: Vec<PathBuf>,
    /// Stop-rule weights, one row each (default: the shipped ones).
    #[arg(long, value_name = "FILE", num_args = 1..)]
    model: Vec<PathBuf>,
    /// The share of known objects in the baselines' training episodes (give the same as the
    /// DRQN's `train-stop-rule --known-share`).
    #[arg(long, default_value_t = 0.5, value_parser = parse_share)]
    known_share: f64,
    /// Analysed frames per second, crops per object at most.
    #[arg(long, default_value_t = 5.0)]
    fps: f64,
    #[arg(long, default_value_t = 20)]
    max_crops: usize,
    /// Cosine similarity above which a "new" object is a duplicate of a class.
    #[arg(long)]
    duplicate_cosine: Option<f64>,
    /// Objects judged known do not add their crops to their class (the review's default is
    /// that they do).
    #[arg(long)]
    no_learn_known: bool,
    /// Only the series' objects' crops from frames where they show at least this contrast (as
    /// `eval-detector --min-contrast`), and only objects with two such crops.
    #[arg(long, value_name = "C")]
    min_contrast: Option<f32>,
    /// Library changes between two full trainings of the classifier (1: after every change).
    #[arg(long)]
    refresh_after: Option<u32>,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct ClassesArgs {
    /// The library (default: the review's default, $XDG_DATA_HOME/vip-review/knowledge.sqlite).
    #[arg(long, value_name = "FILE")]
    knowledge: Option<PathBuf>,
    #[command(subcommand)]
    action: Option<ClassAction>,
}

#[derive(Subcommand, Debug)]
enum ClassAction {
    /// List classes with their objects and crops (the default).
    List,
    /// Rename a class.
    Rename { from: String, to: String },
    /// Merge class FROM into class INTO (its crops and objects move; FROM is deleted).
    Merge { from: String, into: String },
    /// Delete a class and its crops (e.g. one made from a false detection of seabed); objects
    /// like it will be new again.
    Delete { name: String },
}

#[derive(Args, Debug)]
struct EpisodeArgs {
    /// Synth output folders with ground truth (objects of at least three classes).
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    truth: Vec<PathBuf>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    fps: f64,
    /// Crops per object sequence, at most (evenly spread over the frames it shows in).
    #[arg(long, default_value_t = 20)]
    max_crops: usize,
    /// Random classifiers for the training episodes, and objects each judges.
    #[arg(long, default_value_t = 30)]
    classifiers: usize,
    #[arg(long, default_value_t = 40)]
    per_classifier: usize,
    /// Training episodes (the thesis's 1200) and how many of them act at random (200).
    #[arg(long, default_value_t = 1200)]
    episodes: usize,
    #[arg(long, default_value_t = 200)]
    random_episodes: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The share of training episodes whose object's kind the episode's classifier holds
    /// (known); the rest are new. In a survey most objects are of kinds seen before.
    #[arg(long, default_value_t = 0.5, value_parser = parse_share)]
    known_share: f64,
    /// The thesis's setting: N objects drawn at random are the classes, each object's crops
    /// dealt to three sequences of it (classifiers, training episodes, test episodes), so that
    /// "known" means the very object was seen before (give --max-crops 30 or so: a third each).
    #[arg(long, value_name = "N", value_parser = parse_individuals)]
    individuals: Option<usize>,
    /// The random classifiers' SVM C and gamma (default: the classifier's own settings).
    #[arg(long)]
    svm_c: Option<f64>,
    #[arg(long)]
    svm_gamma: Option<f64>,
}

#[derive(Args, Debug)]
struct TrainStopArgs {
    #[command(flatten)]
    episodes: EpisodeArgs,
    /// Discount and reward per extra crop (the thesis's best: 0.99 and 0).
    #[arg(long, default_value_t = 0.99)]
    gamma: f32,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    step_reward: f32,
    /// Where the weights go (safetensors).
    #[arg(long, required = true, value_name = "FILE")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct EvalStopArgs {
    #[command(flatten)]
    episodes: EpisodeArgs,
    /// Random classifiers for the test episodes, and objects each judges.
    #[arg(long, default_value_t = 12)]
    test_classifiers: usize,
    #[arg(long, default_value_t = 50)]
    test_per_classifier: usize,
    /// Trainings per variant (test episodes pooled over them).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Stop-rule weights to score as well (e.g. the shipped models/stop-rule.safetensors).
    #[arg(long, value_name = "FILE")]
    model: Vec<PathBuf>,
    /// Also write the table as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Only the baselines (no DRQN trainings): a quick look at how separable the episodes are.
    #[arg(long)]
    baselines_only: bool,
}

#[derive(Args, Debug)]
struct EvalClassifierArgs {
    /// Synth output folders with ground truth.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    truth: Vec<PathBuf>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    fps: f64,
    /// Crops kept per object (evenly spread over the frames it shows in).
    #[arg(long, default_value_t = 8)]
    max_crops: usize,
    /// SVM C and gamma (scikit-learn's convention) when not grid-searched.
    #[arg(long, default_value_t = 1.0)]
    c: f64,
    #[arg(long, default_value_t = 0.01)]
    gamma: f64,
    /// Features the grid search and the accuracy-against-classes curve use: compact (167, the
    /// cell-grid HOG), radial (71, rotation-invariant gradients), sized (73, radial and the
    /// box's size; the review's) or pixels16.
    #[arg(long, default_value = "sized", value_parser = ["compact", "radial", "sized", "pixels16"])]
    features: String,
    /// Grid-search C and gamma by 3-fold cross-validation over the training objects.
    #[arg(long)]
    grid: bool,
    /// Accuracy against the number of classes, with this many random class subsets each.
    #[arg(long, value_name = "REPS")]
    by_classes: Option<usize>,
    /// Classes are single objects, as in the thesis (each object's crops dealt alternately to
    /// training and test), so that the curve of --by-classes reaches 50 classes and more.
    #[arg(long, conflicts_with = "grid")]
    individuals: bool,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct EvalObjectsArgs {
    /// Synth output folders with ground truth.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    truth: Vec<PathBuf>,
    /// The detector (default: the shipped weights fitted to each video).
    #[arg(long, value_name = "FILE", conflicts_with = "truth_boxes")]
    model: Option<PathBuf>,
    /// Feed the tracker the truth's boxes instead of the detector's.
    #[arg(long)]
    truth_boxes: bool,
    /// Count an object in an analysed frame only where its contrast is at least C (as
    /// `eval-detector --min-contrast`: the mean absolute change it makes to its pixels outside
    /// the overlay, from the frame rendered again with and without it).
    #[arg(long, value_name = "C")]
    min_contrast: Option<f32>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    fps: f64,
    /// Keep each review's report files here (default: a temporary folder, removed).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// The detector (from train-detector); with --self-fit, the weights fitted (default: the
    /// shipped ones).
    #[arg(long, value_name = "FILE", required_unless_present = "self_fit")]
    model: Option<PathBuf>,
    /// Evaluate the review's default: the detector fitted to each video as the review fits it
    /// (same budget), its threshold from that video's own errors (the percentile rule).
    #[arg(long, conflicts_with_all = ["sweep", "threshold", "write_model"])]
    self_fit: bool,
    /// Score each video at its own threshold from the percentile rule (as the review picks one
    /// without ground truth), with the model as it is (no fit). With --write-model the file
    /// keeps the rule: reviews with it set each input's threshold the same way. (A model file
    /// that keeps the rule is scored so without this flag too.)
    #[arg(long, conflicts_with_all = ["self_fit", "sweep", "threshold"])]
    own_threshold: bool,
    /// Take each frame's difference against the same frame rendered again without its objects
    /// (synth's renderer, from the settings truth.json records) instead of the model's
    /// reconstruction: what a perfect reconstruction would score with this difference,
    /// smoothing and threshold — the ceiling of the approach on this footage. The model still
    /// gives the input size and the settings.
    #[arg(long, conflicts_with_all = ["self_fit", "write_model"])]
    clean_render: bool,
    /// Count an object in a frame only where its contrast is at least C: the mean absolute
    /// change (0–255, over R, G, B) it makes to the pixels it covers outside the burned-in
    /// overlay, from the frame rendered again with and without it (synth's renderer). Objects
    /// the water has faded out, or wholly under the overlay's text, are left out like slivers.
    #[arg(long, value_name = "C")]
    min_contrast: Option<f32>,
    /// Synth output folders with ground truth.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    truth: Vec<PathBuf>,
    /// Sweep the thesis's thresholds (0, 5, 10, 20, ..., 90) and keep the best by mean Dice.
    #[arg(long)]
    sweep: bool,
    /// Use this threshold instead of the model's.
    #[arg(long)]
    threshold: Option<f32>,
    /// Box-blur radius applied to the difference map (instead of the model's).
    #[arg(long)]
    smooth: Option<usize>,
    /// Subtract each dive's usual error at each position (median over its frames).
    #[arg(long)]
    baseline: bool,
    /// Weight of colour against brightness in the difference (0 = brightness only; instead of
    /// the model's).
    #[arg(long, value_name = "K", conflicts_with = "rgb_mean")]
    chroma: Option<f32>,
    /// Use the plain mean RGB difference (older models' setting).
    #[arg(long)]
    rgb_mean: bool,
    /// Weight of each video's colour rarity added to the difference (0 = none; instead of the
    /// model's; each video's learnt from frames spread over it).
    #[arg(long, value_name = "W")]
    rarity: Option<f32>,
    /// Hysteresis: grow each detection over pixels above this fraction of the threshold (0–1;
    /// 1 = one threshold; instead of the model's).
    #[arg(long, value_name = "FRACTION")]
    low: Option<f32>,
    /// Write the model with the chosen threshold here.
    #[arg(long, value_name = "FILE")]
    write_model: Option<PathBuf>,
    /// Do not exclude burned-in overlays found in each video.
    #[arg(long)]
    no_overlay_exclusion: bool,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Store the written model's weights as f16 (half the size).
    #[arg(long)]
    half: bool,
}

#[derive(Args, Debug)]
struct TrainArgs {
    /// Normal footage: videos, image folders, image lists.
    #[arg(long, required = true, num_args = 1.., value_name = "INPUT")]
    normal: Vec<PathBuf>,
    /// Where to write the model (safetensors; architecture and settings inside).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Architecture: dae1, dae2, dae2-512, cae1, cae2, optionally +norm (each frame standardised
    /// per channel; the shipped model is cae1+norm) and @WxH (e.g. cae1+norm@320x256).
    #[arg(long, default_value = "cae1+norm")]
    model: String,
    /// Loss: mse, ssim or ssim+mse.
    #[arg(long, default_value = "ssim+mse")]
    loss: String,
    /// Frames per second of video taken for training.
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    sample_fps: f64,
    #[arg(long, default_value_t = 200)]
    epochs: usize,
    /// Early stopping patience (epochs) and minimum improvement.
    #[arg(long, default_value_t = 20)]
    patience: usize,
    #[arg(long, default_value_t = 1e-4)]
    min_delta: f64,
    #[arg(long, default_value_t = 4)]
    batch: usize,
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Stop after this many minutes, keeping the best weights so far.
    #[arg(long, value_name = "MIN")]
    budget_minutes: Option<f64>,
    /// Start from these weights (same architecture).
    #[arg(long, value_name = "FILE")]
    init: Option<PathBuf>,
    /// Fraction of each batch (the worst reconstructed) left out of the gradient.
    #[arg(long, default_value_t = 0.0)]
    trim: f64,
    /// Mask threshold (0–255 difference) stored with the model until eval-detector picks one.
    #[arg(long, default_value_t = 40.0)]
    threshold: f32,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Train a learned difference (a critic) behind the autoencoder of `--init`, which stays as
    /// it is: normal frames get random blobs pasted in and the critic learns to mark them from
    /// the frame and its reconstruction. Its filters, e.g. 12,24,32,48.
    #[arg(long, value_name = "FILTERS", num_args = 0..=1, default_missing_value = "12,24,32,48")]
    critic: Option<String>,
    /// With --critic: train on the frames as they are (not mirrored or recoloured).
    #[arg(long, requires = "critic")]
    no_augment: bool,
    /// With --critic: share of each frame's pixels outside its pasted blobs, those the critic
    /// marks most, left out of the loss (for footage that may hold real objects)
    #[arg(long, requires = "critic", default_value_t = 0.0, value_parser = parse_trim)]
    critic_trim: f64,
}

#[derive(Args, Debug)]
struct SynthArgs {
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Length of the clip in seconds.
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    seconds: f64,
    /// Seed: the same seed and settings give the same footage, bit for bit.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    /// Frame rate.
    #[arg(long, value_name = "F", default_value_t = 25.0)]
    fps: f64,
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, value_name = "WxH", default_value = "640x480", value_parser = parse_size)]
    size: (u32, u32),
    /// Jerlov water type: I, IA, IB, II, III (oceanic) or 1C, 3C, 5C, 7C, 9C (coastal, murkier).
    #[arg(long, value_name = "TYPE", default_value = "II")]
    water: String,
    /// Number of objects along the route.
    #[arg(long, value_name = "K", default_value_t = 12)]
    objects: usize,
    /// Classes objects are drawn from, comma-separated (default: all; see --list-classes).
    #[arg(long, value_name = "A,B,..", value_delimiter = ',')]
    classes: Vec<String>,
    /// No objects at all: normal seabed and pipeline only (training data for the detector).
    #[arg(long)]
    normal_only: bool,
    /// Burn in a telemetry text overlay (time, depth, heading, KP) as real ROV video has.
    #[arg(long)]
    overlay: bool,
    /// Write an object-id mask PNG every N frames.
    #[arg(long, value_name = "N", default_value_t = 5)]
    mask_every: u64,
    /// Navigation samples per second in nav.csv.
    #[arg(long, value_name = "HZ", default_value_t = 5.0)]
    nav_rate: f64,
    /// Wall-clock time of the first frame (ISO 8601).
    #[arg(long, value_name = "TIME", default_value = "2026-06-01T08:00:00Z")]
    start_time: String,
    /// x264 constant rate factor (lower = better quality, bigger file).
    #[arg(long, value_name = "CRF", default_value_t = 23)]
    crf: u32,
    /// Print the object classes and exit.
    #[arg(long)]
    list_classes: bool,
}

fn main() -> ExitCode {
    one_malloc_arena();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// glibc's malloc gives each thread that allocates an arena of its own (up to eight per core):
/// frames pass from the decoder's thread to rayon's and the tracker's, and the review's peak
/// grew with the video's length much more than its heap (+11 MB over the hour: `heaptrack`).
/// One arena (`/usr/bin/time -v vip-review long.mp4 --out r --model models/default.safetensors
/// --no-knowledge`): peak RSS of the 10-minute clip 154.2, 156.6, 153.8 MB → 149.7, 149.5,
/// 149.7 MB; of the 60-minute clip 197.8, 196.7 MB (+27 %) → 168.6, 171.7, 172.6 MB (+14 %);
/// wall time within the runs' spread at 10 minutes, 2:10 → 2:13–2:18 for the hour; `cargo
/// bench --bench review` 571 video frames/s against 564 with glibc's default (README, *Speed
/// and memory*). A `MALLOC_ARENA_MAX` in the environment is left to glibc.
fn one_malloc_arena() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
        // SAFETY: mallopt only sets a malloc parameter; called before any other thread exists.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, 1);
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Some(Command::Synth(args)) => run_synth(args, cli.quiet),
        Some(Command::TrainDetector(args)) => run_train(args, cli.quiet),
        Some(Command::EvalDetector(args)) => run_eval(args, cli.quiet),
        Some(Command::EvalObjects(args)) => run_eval_objects(args, cli.quiet),
        Some(Command::EvalClassifier(args)) => run_eval_classifier(args),
        Some(Command::TrainStopRule(args)) => run_train_stop(args),
        Some(Command::EvalStopRule(args)) => run_eval_stop(args),
        Some(Command::Classes(args)) => run_classes(args),
        Some(Command::EvalKnowledge(args)) => run_eval_knowledge(args),
        Some(Command::Render(args)) => run_render(args),
        None => run_review(cli.review, cli.quiet),
    }
}

fn run_render(args: RenderArgs) -> Result<ExitCode> {
    let db = args.report.join(vip_review::report::DB_NAME);
    if !db.is_file() {
        bail!("{}: no report database here (expected {})", args.report.display(), db.display());
    }
    let store = vip_review::store::ReportStore::open(&db)?;
    vip_review::report::render(&args.report, &store)?;
    let objects = store.objects()?.len();
    println!("{}: rendered index.html, {objects} object pages and the exports from {}", args.report.display(), db.display());
    Ok(ExitCode::SUCCESS)
}

fn run_review(args: ReviewArgs, quiet: bool) -> Result<ExitCode> {
    let out = args.out.context("--out is required")?;
    let sampling = match (args.every, args.fps) {
        (Some(0), _) => bail!("--every must be at least 1"),
        (Some(n), _) => Sampling::Every(n),
        (None, Some(f)) if !(f > 0.0) => bail!("--fps must be positive"),
        (None, Some(f)) => Sampling::Fps(f),
        (None, None) => Sampling::Fps(vip_review::review::DEFAULT_ANALYSIS_FPS),
    };
    if !(args.stills_interval > 0.0) {
        bail!("--stills-interval must be positive");
    }
    if !(args.nav_tolerance >= 0.0) {
        bail!("--nav-tolerance must be zero or positive");
    }
    if !(args.stretch > 0.0) {
        bail!("--stretch must be positive");
    }
    if args.nav.len() > 1 && args.nav.len() != args.inputs.len() {
        bail!("--nav: give one navigation log for all inputs or one per input ({} logs for {} inputs)", args.nav.len(), args.inputs.len());
    }
    let start_time = match &args.start_time {
        Some(t) => Some(vip_review::timefmt::parse_iso8601(t).map_err(|e| anyhow::anyhow!("--start-time '{t}': {e}"))?),
        None => None,
    };
    // A log that cannot be read at all stops the run before hours of review (a log whose
    // wall-clock times need a start the video lacks is reported per video instead).
    for p in &args.nav {
        if let Err(e) = vip_review::nav::NavLog::read(p, Some(start_time.unwrap_or(0.0)), args.nav_tolerance) {
            bail!("{e}");
        }
    }
    let cfg = ReviewConfig {
        inputs: args.inputs,
        out: out.clone(),
        ingest: IngestOptions { sampling, size: args.size, threads: args.threads, stills_interval_s: args.stills_interval, decode_all: args.decode_all },
        quiet,
        detector: match (args.model, args.no_detector) {
            (Some(p), _) => DetectorChoice::Model(p),
            (None, true) => DetectorChoice::None,
            (None, false) => DetectorChoice::SelfFit,
        },
        knowledge: match (args.knowledge, args.no_knowledge) {
            (Some(p), _) => KnowledgeChoice::File(p),
            (None, true) => KnowledgeChoice::InMemory,
            (None, false) => KnowledgeChoice::File(default_knowledge_path(&out)),
        },
        nav: vip_review::report::NavChoice { files: args.nav, tolerance_s: args.nav_tolerance, start_time },
        report: true,
        stretch_s: args.stretch,
    };
    let summary = review(&cfg)?;
    for input in &summary.inputs {
        match &input.error {
            Some(e) if input.frames_decoded == 0 => eprintln!("error: {e}"),
            Some(e) => eprintln!("error after {} frames: {e}", input.frames_decoded),
            None => {}
        }
        if let Some(fit) = &input.fit {
            println!(
                "{}: detector fitted to this footage: {} frames read, {} training steps in {:.1} s, {:.1} s in all (budget {:.1} s = max(12 % of the {:.1} s estimated for scoring {} frames, 8 s)); threshold {:.1} (normal error {:.1})",
                input.path.display(),
                fit.frames,
                fit.steps,
                fit.train_seconds,
                fit.seconds,
                fit.budget_s,
                fit.estimated_scoring_s,
                fit.frames_to_score,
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
                println!("{}: {} objects: {} known, {} new (now classes)", input.path.display(), input.objects, input.objects_known, input.objects_new);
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
    println!("report: {} (database {}, exports objects.csv, tracks.viame.csv, occurrences.csv; summary review.json)", cfg.out.join("index.html").display(), cfg.out.join(vip_review::report::DB_NAME).display());
    Ok(if summary.failed_inputs() > 0 { ExitCode::from(3) } else { ExitCode::SUCCESS })
}

fn run_train(args: TrainArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::novelty::{collect_images, infer::{Detector, DetectorSettings}, loss::LossKind, mask::MaskParams, model::{load_model, AeConfig}, train};
    let config = AeConfig::preset(&args.model).map_err(anyhow::Error::msg).context("--model")?;
    let loss = LossKind::parse(&args.loss).map_err(anyhow::Error::msg).context("--loss")?;
    if !(args.sample_fps > 0.0) {
        bail!("--sample-fps must be positive");
    }
    let device = candle_core::Device::Cpu;
    let init = match &args.init {
        Some(p) => Some(load_model(p, &device)?),
        None => None,
    };
    let config = match (&args.critic, &init) {
        (Some(_), Some(init)) => init.config.clone(),
        (Some(_), None) => bail!("--critic trains behind an autoencoder: give it with --init"),
        _ => config,
    };
    let collecting = Progress::new(None, "frames", "frames", quiet);
    let images = collect_images(&args.normal, config.width, config.height, Sampling::Fps(args.sample_fps), &collecting)?;
    collecting.finish();
    if let Some(filters) = &args.critic {
        let init = init.expect("checked above");
        return run_train_critic(&args, filters, init, &images, quiet);
    }
    eprintln!("training {} on {} frames from {} inputs", config.describe(), images.len(), args.normal.len());
    let tc = train::TrainConfig {
        loss,
        lr: args.lr,
        batch: args.batch.max(1),
        max_epochs: args.epochs,
        patience: args.patience,
        min_delta: args.min_delta,
        trim: args.trim,
        budget: args.budget_minutes.map(|m| std::time::Duration::from_secs_f64(m * 60.0)),
        seed: args.seed,
        ..train::TrainConfig::default()
    };
    let progress = Progress::new(Some(1), "train", "steps", quiet);
    let (tensors, report) = train::train(&config, &images, init.as_ref(), &tc, &device, &progress)?;
    progress.finish();
    let settings = DetectorSettings { mask: MaskParams { threshold: args.threshold, ..MaskParams::default() }, ..DetectorSettings::default() };
    let det = Detector::from_tensors(config, tensors, settings)?;
    det.save(&args.out, false)?;
    let report_path = args.out.with_extension("train.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?).with_context(|| format!("{}", report_path.display()))?;
    println!(
        "{}: {} epochs ({}), {} steps in {:.0} s; best validation loss {:.5} at epoch {}; report {}",
        args.out.display(),
        report.epochs,
        report.stopped_by,
        report.steps,
        report.seconds,
        report.best_val_loss,
        report.best_epoch,
        report_path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `train-detector --critic`: the learned difference behind a frozen autoencoder.
fn run_train_critic(args: &TrainArgs, filters: &str, init: vip_review::novelty::model::ModelFile, images: &[vip_review::novelty::TrainImage], quiet: bool) -> Result<ExitCode> {
    use vip_review::novelty::{critic::{train_critic, CriticConfig, CriticTrainConfig, CRITIC_PREFIX}, fast::FastAe, infer::{Detector, DetectorSettings}, mask::MaskParams};
    let filters: Vec<usize> = filters.split(',').map(|f| f.trim().parse()).collect::<Result<_, _>>().context("--critic: filters are numbers separated by commas")?;
    if filters.is_empty() || filters.contains(&0) {
        bail!("--critic: filters must be positive");
    }
    let cc = CriticConfig { filters };
    cc.check_size(init.config.width, init.config.height).map_err(anyhow::Error::msg).context("--critic")?;
    let device = candle_core::Device::Cpu;
    let fast = FastAe::new(&init.config, &init.tensors)?;
    let tc = CriticTrainConfig {
        lr: args.lr,
        batch: args.batch.max(1),
        budget: std::time::Duration::from_secs_f64(args.budget_minutes.unwrap_or(10.0) * 60.0),
        seed: args.seed,
        augment: !args.no_augment,
        trim: args.critic_trim,
        ..CriticTrainConfig::default()
    };
    eprintln!("training a critic {:?} behind {} on {} frames", cc.filters, init.config.describe(), images.len());
    let progress = Progress::new(None, "train", "steps", quiet);
    let prior = init.critic.as_ref().filter(|c| **c == cc).map(|_| &init.tensors);
    let (tensors, report) = train_critic(&fast, &cc, images, prior, &tc, &device, &progress)?;
    progress.finish();
    let mut all: std::collections::HashMap<String, candle_core::Tensor> = init.tensors.iter().filter(|(k, _)| !k.starts_with(CRITIC_PREFIX)).map(|(k, v)| (k.clone(), v.clone())).collect();
    all.extend(tensors);
    // The critic's map is a probability × 100: half is its own boundary, no baseline to remove.
    let settings = DetectorSettings { mask: MaskParams { threshold: 50.0, ..MaskParams::default() }, smooth: 0, baseline: false, threshold_rule: "critic".into(), ..DetectorSettings::default() };
    let file = vip_review::novelty::model::ModelFile { config: init.config.clone(), detector: Some(serde_json::to_string(&settings)?), critic: Some(cc), tensors: all };
    vip_review::novelty::model::save_model(&args.out, &file, false)?;
    Detector::load(&args.out)?; // the file written loads as any model file does
    let report_path = args.out.with_extension("train.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?).with_context(|| format!("{}", report_path.display()))?;
    println!(
        "{}: critic trained {} steps in {:.0} s; loss by tenths {:?}; held-out blob Dice {:.3}; report {}",
        args.out.display(),
        report.steps,
        report.seconds,
        report.loss.iter().map(|l| (l * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
        report.held_out_dice,
        report_path.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_eval(args: EvalArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::novelty::{eval::{EvalOptions, EvalSet, Reference, SWEEP}, infer::Detector};
    let load = || -> Result<Detector> {
        Ok(match &args.model {
            Some(m) => Detector::load(m)?,
            None => Detector::shipped()?,
        })
    };
    let mut det = load()?;
    let model_name = args.model.as_ref().map_or_else(|| "shipped weights".to_string(), |m| m.display().to_string());
    if let Some(t) = args.threshold {
        det.settings.mask.threshold = t;
    }
    if let Some(r) = args.smooth {
        det.settings.smooth = r;
    }
    det.settings.baseline |= args.baseline;
    if let Some(k) = args.chroma {
        if !(k >= 0.0) {
            bail!("--chroma must be 0 or more");
        }
        det.settings.chroma = Some(k);
    }
    if args.rgb_mean {
        det.settings.chroma = None;
    }
    if let Some(w) = args.rarity {
        if !(w >= 0.0) {
            bail!("--rarity must be 0 or more");
        }
        det.settings.rarity = (w > 0.0).then_some(w);
    }
    check_min_contrast(args.min_contrast)?;
    if let Some(low) = args.low {
        if !(0.0..=1.0).contains(&low) {
            bail!("--low must be between 0 and 1");
        }
        det.settings.mask.low = low;
    }
    let progress = Progress::new(None, "eval", "frames", quiet);
    let own = args.own_threshold || (!args.self_fit && !args.sweep && args.threshold.is_none() && det.settings.threshold_rule == "percentile");
    let set = if args.self_fit {
        let mut set = EvalSet::empty();
        for dir in &args.truth {
            let mut fitted = load()?;
            fitted.settings = det.settings.clone();
            let (fit, threshold) = self_fit_for_eval(&mut fitted, dir, !args.no_overlay_exclusion, quiet)?;
            println!("{}: fitted in {:.1} s ({} steps on {} frames), threshold {:.1} (percentile rule)", dir.display(), fit.seconds, fit.steps, fit.frames, threshold);
            let opts = EvalOptions { min_contrast: args.min_contrast, ..EvalOptions::default() };
            let mut one = EvalSet::build_with(&mut fitted, std::slice::from_ref(dir), !args.no_overlay_exclusion, &opts, &progress)?;
            one.own_thresholds[0] = Some(threshold);
            set.append(one)?;
        }
        set
    } else {
        let opts = EvalOptions { reference: if args.clean_render { Reference::CleanRender } else { Reference::Model }, min_contrast: args.min_contrast };
        let mut set = EvalSet::build_with(&mut det, &args.truth, !args.no_overlay_exclusion, &opts, &progress)?;
        if own {
            let ts = set.set_own_thresholds(|maps| vip_review::novelty::threshold::unsupervised_threshold(maps).0);
            for (dir, t) in args.truth.iter().zip(ts) {
                println!("{}: threshold {t:.1} (percentile rule)", dir.display());
            }
        }
        set
    };
    progress.finish();
    let reports = if args.sweep {
        set.sweep(&det.settings.mask, SWEEP)
    } else if args.self_fit || own {
        vec![set.evaluate_own(&det.settings.mask)]
    } else {
        vec![set.evaluate(&det.settings.mask)]
    };
    let how = match (args.self_fit, own) {
        (true, _) => ", fitted to each video (threshold column: the mean of theirs)",
        (_, true) => ", each video at its own threshold (threshold column: the mean of theirs)",
        _ => "",
    };
    let mut against = if args.clean_render { ", differences against each frame rendered without its objects (not the model's reconstruction)".to_string() } else { String::new() };
    if let Some(c) = args.min_contrast {
        against += &format!(", objects counted where their contrast is at least {c}");
    }
    println!("model {model_name} ({}){how}{against}, {} frames from {} folders", det.config().describe(), set.frame_count(), args.truth.len());
    println!("{:>9} {:>15} {:>10} {:>7} {:>7} {:>7} {:>8}", "threshold", "dice(objects)", "dice(all)", "FPR", "FNR", "AUROC", "recall");
    for r in &reports {
        println!(
            "{:>9.0} {:>8.3} ± {:.3} {:>10.3} {:>6.1}% {:>6.1}% {:>7.3} {:>5}/{}",
            r.threshold,
            r.dice_mean,
            r.dice_sd,
            r.dice_all_frames,
            100.0 * r.false_positive_rate,
            100.0 * r.false_negative_rate,
            r.pixel_auroc,
            r.objects_detected,
            r.objects
        );
    }
    let best = &reports[0];
    println!(
        "frames with objects {}, without {}, left out (only slivers visible) {}; missed objects: {}",
        best.frames_with_objects,
        best.frames_without_objects,
        best.frames_left_out,
        if best.missed.is_empty() { "none".to_string() } else { best.missed.join(", ") }
    );
    let sizes: Vec<String> = best
        .misses_by_size
        .iter()
        .filter(|b| b.frames > 0)
        .map(|b| {
            let what = b.up_to_px.map_or_else(|| format!("> {} px", vip_review::novelty::eval::SIZE_BUCKETS[2]), |n| format!("≤ {n} px"));
            format!("{what}: {} of {} missed ({:.1} %)", b.missed, b.frames, 100.0 * b.missed as f64 / b.frames as f64)
        })
        .collect();
    println!("frames with objects by their largest object's visible area: {}", if sizes.is_empty() { "none".to_string() } else { sizes.join("; ") });
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&reports)?).with_context(|| format!("{}", path.display()))?;
    }
    if let Some(out) = &args.write_model {
        // (clap rules out --write-model with --self-fit)
        det.settings.mask.threshold = best.threshold;
        // With --own-threshold the file keeps the percentile rule: a review with it sets each
        // input's threshold from that input's own errors.
        det.settings.threshold_rule = if own {
            "percentile".into()
        } else if args.sweep {
            "dice-sweep".into()
        } else {
            det.settings.threshold_rule.clone()
        };
        det.save(out, args.half)?;
        println!("wrote {} with threshold {}", out.display(), best.threshold);
    }
    Ok(ExitCode::SUCCESS)
}

/// Fits `det` to a synth folder's video as the review does for an input of its length
/// (budget, frames spread over it, overlay exclusion, trimmed fine-tune, percentile threshold).
fn self_fit_for_eval(det: &mut vip_review::novelty::infer::Detector, dir: &std::path::Path, exclude_overlay: bool, quiet: bool) -> Result<(vip_review::novelty::selffit::FitReport, f32)> {
    use vip_review::novelty::selffit::{fit_to_footage, FitBudget};
    let video = dir.join("video.mp4");
    let truth = vip_review::synth::truth::Truth::load(&dir.join("truth.json")).map_err(|e| anyhow::anyhow!(e))?;
    let duration = truth.frames as f64 / truth.fps;
    let budget = FitBudget::measure(det, (duration * vip_review::review::DEFAULT_ANALYSIS_FPS).ceil() as u64)?;
    let spread = vip_review::ingest::spread_frames(&video, budget.frames_to_read(duration), &vip_review::ingest::IngestOptions::default(), false)?;
    if exclude_overlay {
        det.learn_overlay(&spread);
    }
    let progress = Progress::new(None, "fit", "steps", quiet);
    let fit = fit_to_footage(det, &spread, &budget, &progress)?;
    progress.finish();
    Ok((fit, det.settings.mask.threshold))
}

fn run_eval_objects(args: EvalObjectsArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::track::eval::{eval_objects, BoxSource, ObjectScores};
    if !(args.fps > 0.0) {
        bail!("--fps must be positive");
    }
    let source = match (&args.model, args.truth_boxes) {
        (_, true) => BoxSource::Truth,
        (Some(m), false) => BoxSource::Review(DetectorChoice::Model(m.clone())),
        (None, false) => BoxSource::Review(DetectorChoice::SelfFit),
    };
    let temp = std::env::temp_dir().join(format!("vip-review-eval-objects-{}", std::process::id()));
    let work = args.out.clone().unwrap_or_else(|| temp.clone());
    check_min_contrast(args.min_contrast)?;
    let result = eval_objects(&args.truth, &source, Sampling::Fps(args.fps), args.min_contrast, &work, quiet);
    if args.out.is_none() {
        let _ = std::fs::remove_dir_all(&temp);
    }
    let dives = result?;
    let what = match &source {
        BoxSource::Truth => "truth boxes".to_string(),
        BoxSource::Review(DetectorChoice::Model(m)) => format!("detector {}", m.display()),
        BoxSource::Review(_) => "detector: shipped weights fitted to each video".to_string(),
    };
    println!("tracks from {what}, {} analysed frames/s", args.fps);
    println!("{:<28} {:>7} {:>10} {:>10} {:>7} {:>7} {:>7} {:>7}", "dive", "objects", "one track", "fragment.", "missed", "tracks", "false", "merged");
    let mut total = ObjectScores::default();
    let row = |name: &str, s: &ObjectScores| {
        println!(
            "{:<28} {:>7} {:>9.1}% {:>9.1}% {:>6.1}% {:>7} {:>7} {:>7}",
            name,
            s.trackable_objects,
            100.0 * s.one_track_rate(),
            100.0 * s.fragmentation_rate(),
            100.0 * s.miss_rate(),
            s.tracks,
            s.false_tracks,
            s.merged_tracks
        )
    };
    for d in &dives {
        row(&d.dir.display().to_string(), &d.scores);
        total.add(&d.scores);
    }
    if dives.len() > 1 {
        row("all", &total);
    }
    if total.fragmented > 0 {
        let mut gaps = total.fragment_gaps.clone();
        gaps.sort_unstable();
        let within = |n: usize| gaps.iter().filter(|&&g| g <= n).count();
        println!(
            "fragmented objects came apart {} times: {} with two tracks on the object in one frame, {} passed from one running track to another, {} lost and found again after a gap (gap in analysed frames: median {}, {} within 10, {} within 25)",
            total.fragment_splits_overlapping + total.fragment_splits_taken_over + gaps.len(),
            total.fragment_splits_overlapping,
            total.fragment_splits_taken_over,
            gaps.len(),
            gaps.get(gaps.len() / 2).map_or("-".to_string(), |g| g.to_string()),
            within(10),
            within(25)
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&dives)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_eval_classifier(args: EvalClassifierArgs) -> Result<ExitCode> {
    use vip_review::judge::eval::{accuracy, accuracy_by_classes, cross_validate, CropSet, FeatureKind};
    use vip_review::judge::svm::SvmSettings;
    if !(args.fps > 0.0) || args.max_crops == 0 {
        bail!("--fps and --max-crops must be positive");
    }
    let kinds = CropSet::collect(&args.truth, args.fps, args.max_crops)?;
    let individuals = args.individuals.then(|| kinds.individuals(2));
    let (set, train, test) = match &individuals {
        Some((set, part)) => {
            let of = |p: usize| set.objects.iter().zip(part).filter(|(_, &q)| q == p).map(|(o, _)| o).collect();
            (set, of(0), of(1))
        }
        None => {
            let (train, test) = kinds.split();
            (&kinds, train, test)
        }
    };
    let crops = |v: &[&vip_review::judge::eval::ObjectCrops]| v.iter().map(|o| o.crops.len()).sum::<usize>();
    println!(
        "{} classes{}, {} objects ({} train, {} test), {} crops ({} train, {} test)",
        set.classes.len(),
        if args.individuals { " (one an object; each object's crops alternately train and test)" } else { "" },
        kinds.objects.len(),
        train.len(),
        test.len(),
        crops(&train) + crops(&test),
        crops(&train),
        crops(&test)
    );
    if set.classes.len() < 2 {
        bail!("the folders hold objects of {} class(es); at least 2 are needed", set.classes.len());
    }
    let all: Vec<usize> = (0..set.classes.len()).collect();
    let mut settings = SvmSettings { c: args.c, gamma: args.gamma };
    let chosen = match args.features.as_str() {
        "compact" => FeatureKind::Compact,
        "pixels16" => FeatureKind::Pixels16,
        "radial" => FeatureKind::Radial,
        _ => FeatureKind::Sized,
    };
    let mut json = serde_json::Map::new();
    let mut grid_rows = Vec::new();
    if args.grid {
        println!("grid search (3-fold cross-validation over training objects, crop accuracy, {} features):", args.features);
        let mut best = (f64::MIN, settings);
        for c in [1.0, 10.0, 100.0] {
            for gamma in [0.001, 0.003, 0.01, 0.03, 0.1] {
                let s = SvmSettings { c, gamma };
                let a = cross_validate(&set, &train, chosen, s, 3)?;
                println!("  C {c:>5} gamma {gamma:<6} {:.1}%", 100.0 * a);
                grid_rows.push(serde_json::json!({"c": c, "gamma": gamma, "cv_accuracy": a}));
                if a > best.0 {
                    best = (a, s);
                }
            }
        }
        settings = best.1;
        println!("chosen: C {} gamma {} (cross-validated {:.1}%)", settings.c, settings.gamma, 100.0 * best.0);
        json.insert("grid".into(), serde_json::Value::Array(grid_rows));
    }
    println!("{:<34} {:>9} {:>9} {:>8} {:>10} {:>6}", "features (held-out objects)", "crops", "objects", "train s", "ms/crop", "SVs");
    let mut rows = Vec::new();
    for (kind, name) in [(FeatureKind::Compact, "compact (167: colour, HOG, shape)"), (FeatureKind::Radial, "radial (71: colour, turn-free HOG, shape)"), (FeatureKind::Sized, "sized (73: radial and box size)"), (FeatureKind::Pixels16, "pixels 16x16 (768)")] {
        let a = accuracy(&set, &train, &test, &all, kind, settings)?;
        println!("{:<34} {:>8.1}% {:>8.1}% {:>8.2} {:>10.3} {:>6}", name, 100.0 * a.crops, 100.0 * a.objects, a.train_s, a.predict_ms, a.support_vectors);
        rows.push(serde_json::json!({"features": format!("{kind:?}"), "accuracy": a}));
    }
    json.insert("settings".into(), serde_json::json!(settings));
    json.insert("features".into(), serde_json::Value::Array(rows));
    if let Some(reps) = args.by_classes {
        println!("accuracy against the number of classes ({reps} random class subsets each, {} features):", args.features);
        // Every count up to the kinds synth has; for single objects the thesis's Figure 5.5 steps.
        let mut counts: Vec<usize> = if args.individuals { [2, 3, 5, 10, 15, 20, 25, 30, 40, 50, 75, 100].into_iter().chain([set.classes.len()]).collect() } else { (2..=set.classes.len()).collect() };
        counts.sort_unstable();
        counts.dedup();
        let curve = accuracy_by_classes(set, &train, &test, chosen, settings, &counts, reps.max(1), 7)?;
        for (k, mean, sd) in &curve {
            println!("  {k:>3} classes {:>5.1}% ± {:.1}", 100.0 * mean, 100.0 * sd);
        }
        json.insert("by_classes".into(), serde_json::json!(curve));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// A share from 0 up to, not including, 1 (`--critic-trim`: all of a frame left out leaves
/// nothing to learn from).
/// `--min-contrast` of the evaluations: 0 or more.
fn check_min_contrast(c: Option<f32>) -> Result<()> {
    if c.is_some_and(|c| !(c >= 0.0)) {
        bail!("--min-contrast must be 0 or more");
    }
    Ok(())
}

fn parse_trim(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share from 0 up to (not including) 1")),
    }
}

/// Objects as classes (`--individuals`): the environment needs three at least.
fn parse_individuals(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(v) if v >= 3 => Ok(v),
        _ => Err(format!("{s:?} is not a number of objects of 3 or more")),
    }
}

/// A share between 0 and 1 (`--known-share`).
fn parse_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share between 0 and 1")),
    }
}

fn episodes(a: &EpisodeArgs, test: Option<(usize, usize)>) -> Result<vip_review::judge::stop_eval::Episodes> {
    use vip_review::judge::stop_eval::{EpisodePlan, Episodes};
    if !(a.fps > 0.0) || a.max_crops < 2 || a.classifiers == 0 || a.per_classifier == 0 {
        bail!("--fps, --classifiers and --per-classifier must be positive and --max-crops at least 2");
    }
    let train = EpisodePlan { classifiers: a.classifiers, per_classifier: a.per_classifier, known_share: a.known_share, seed: a.seed };
    // Held-out episodes stay half known, half new, so that every rule is scored alike.
    let test = test.map(|(c, p)| EpisodePlan { classifiers: c, per_classifier: p, known_share: 0.5, seed: a.seed + 1000 });
    let d = vip_review::judge::svm::SvmSettings::default();
    let svm = vip_review::judge::svm::SvmSettings { c: a.svm_c.unwrap_or(d.c), gamma: a.svm_gamma.unwrap_or(d.gamma) };
    let ep = Episodes::build(&a.truth, a.fps, a.max_crops, svm, train, test, a.individuals)?;
    let mean = |t: &[vip_review::judge::env::Trace]| t.iter().map(|t| t.len()).sum::<usize>() as f64 / t.len().max(1) as f64;
    println!(
        "{} classes, {} objects; {} training episodes ({:.1} crops each), {} test episodes ({:.1} crops each), built in {:.1} s",
        ep.classes,
        ep.objects,
        ep.train.len(),
        mean(&ep.train),
        ep.test.len(),
        mean(&ep.test),
        ep.seconds
    );
    Ok(ep)
}

fn drqn_settings(a: &EpisodeArgs) -> vip_review::judge::stop_rule::DrqnSettings {
    vip_review::judge::stop_rule::DrqnSettings { episodes: a.episodes, random_episodes: a.random_episodes, seed: a.seed, ..Default::default() }
}

fn run_train_stop(args: TrainStopArgs) -> Result<ExitCode> {
    use vip_review::judge::stop_rule::{decide, outcome, save, train, DrqnSettings};
    let ep = episodes(&args.episodes, None)?;
    let s = DrqnSettings { gamma: args.gamma, step_reward: args.step_reward, ..drqn_settings(&args.episodes) };
    let (rule, vars, report) = train(&ep.train, &s)?;
    let o = outcome(&ep.train, |t| decide(&rule, t).unwrap_or((false, t.len())));
    save(&vars, &report, &args.out)?;
    println!(
        "{}: {} episodes, {} updates in {:.1} s; on its training episodes {:.1}% right with {:.2} crops (mean reward of the last 200 episodes {:.2})",
        args.out.display(),
        report.episodes,
        report.updates,
        report.seconds,
        100.0 * o.accuracy(),
        o.mean_crops(),
        report.final_mean_reward
    );
    Ok(ExitCode::SUCCESS)
}

fn run_eval_stop(args: EvalStopArgs) -> Result<ExitCode> {
    use vip_review::judge::stop_eval::table;
    use vip_review::judge::stop_rule::StopRule;
    let ep = episodes(&args.episodes, Some((args.test_classifiers, args.test_per_classifier)))?;
    if ep.test.is_empty() {
        bail!("no test episodes: the folders hold too few objects");
    }
    let models: Vec<(String, StopRule)> = args.model.iter().map(|p| Ok((p.display().to_string(), StopRule::load(p)?))).collect::<Result<_>>()?;
    let extra: Vec<(String, &StopRule)> = models.iter().map(|(n, r)| (n.clone(), r)).collect();
    let variants: &[(f32, f32)] = if args.baselines_only { &[] } else { vip_review::judge::stop_eval::VARIANTS };
    let rows = table(&ep, &drqn_settings(&args.episodes), args.repeats.max(1), variants, &extra, |name| eprintln!("training {name}"))?;
    println!("{:<52} {:>10} {:>16} {:>8} {:>8} {:>9}", "rule (held-out episodes)", "mean crops", "accuracy ± CI", "known", "new", "train s");
    for r in &rows {
        let o = &r.outcome;
        println!(
            "{:<52} {:>10.2} {:>9.1} ± {:<4.1} {:>7.1}% {:>7.1}% {:>9.1}",
            r.name,
            o.mean_crops(),
            100.0 * o.accuracy(),
            100.0 * o.ci95(),
            100.0 * o.known_accuracy,
            100.0 * o.new_accuracy,
            r.train_seconds
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_eval_knowledge(args: EvalKnowledgeArgs) -> Result<ExitCode> {
    use vip_review::judge::knowledge::{DenseAt, KnowledgeSettings, Policy};
    use vip_review::judge::knowledge_eval::{run_series, truth_objects, SeriesScore};
    use vip_review::judge::stop_eval::{EpisodePlan, Episodes};
    use vip_review::judge::stop_rule::{DenseBaseline, StopRule, ThresholdRule};
    if !(args.fps > 0.0) || args.max_crops < 2 {
        bail!("--fps must be positive and --max-crops at least 2");
    }
    let mut settings = KnowledgeSettings::default();
    if let Some(c) = args.duplicate_cosine {
        settings.duplicate_cosine = c;
    }
    settings.learn_known = !args.no_learn_known;
    if let Some(n) = args.refresh_after {
        settings.refresh_after = n.max(1);
    }
    check_min_contrast(args.min_contrast)?;
    let dives = truth_objects(&args.truth, args.fps, args.max_crops, args.min_contrast)?;
    println!("series: {} dives, {} objects", dives.len(), dives.iter().map(|d| d.len()).sum::<usize>());
    let ep = Episodes::build(&args.train_truth, args.fps, args.max_crops, settings.svm, EpisodePlan { classifiers: 30, per_classifier: 40, known_share: args.known_share, seed: 1 }, None, None)?;
    println!("baselines trained on {} episodes of {} classes ({:.0} % known)", ep.train.len(), ep.classes, 100.0 * args.known_share);
    let threshold = ThresholdRule::tune(&ep.train, 5);
    let mut policies: Vec<(String, Policy)> = vec![
        ("baseline: first crop".into(), Policy::Dense(DenseBaseline::train(&ep.train, |_| 0)?, DenseAt::First)),
        ("baseline: last crop".into(), Policy::Dense(DenseBaseline::train(&ep.train, |t| t.len() - 1)?, DenseAt::Last)),
        (format!("threshold rule: {} crops, conf > {:.1}, entropy < {:.2}", threshold.crops, threshold.confidence, threshold.entropy), Policy::Threshold(threshold)),
        ("reference: always known once there is a classifier".into(), Policy::Threshold(ThresholdRule { crops: 1, confidence: f32::MIN, entropy: f32::MAX })),
    ];
    if args.model.is_empty() {
        policies.push(("DRQN (shipped)".into(), Policy::Drqn(StopRule::shipped()?)));
    }
    for p in &args.model {
        policies.push((format!("DRQN ({})", p.display()), Policy::Drqn(StopRule::load(p)?)));
    }
    println!("{:<50} {:>6} {:>10} {:>15} {:>8} {:>8} {:>9} {:>8}", "rule (series, library carried)", "dive", "mean crops", "accuracy ± CI", "known", "new", "labelled", "classes");
    let mut json = Vec::new();
    for (name, policy) in policies {
        let t = std::time::Instant::now();
        let scores = run_series(&args.truth, &dives, policy, settings)?;
        eprintln!("{name}: series reviewed in {:.1} s", t.elapsed().as_secs_f64());
        let mut total = SeriesScore::default();
        let row = |dive: &str, s: &SeriesScore| {
            println!(
                "{:<50} {:>6} {:>10.2} {:>8.1} ± {:<4.1} {:>4}/{:<3} {:>4}/{:<3} {:>5}/{:<3} {:>8}",
                name,
                dive,
                s.mean_crops(),
                100.0 * s.accuracy(),
                100.0 * s.ci95(),
                s.known_right,
                s.truly_known,
                s.new_right,
                s.truly_new,
                s.labelled_right,
                s.truly_known,
                s.classes_after
            )
        };
        for (i, s) in scores.iter().enumerate() {
            row(&format!("{}", i + 1), s);
            total.add(s);
        }
        row("all", &total);
        json.push(serde_json::json!({"rule": name, "dives": scores, "all": total}));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_classes(args: ClassesArgs) -> Result<ExitCode> {
    use vip_review::store::KnowledgeStore;
    let path = args.knowledge.unwrap_or_else(|| default_knowledge_path(std::path::Path::new(".")));
    if !path.exists() {
        bail!("{}: no class library here (a review creates it; --knowledge names another)", path.display());
    }
    let store = KnowledgeStore::open(&path)?;
    match args.action.unwrap_or(ClassAction::List) {
        ClassAction::List => {
            let classes = store.classes()?;
            println!("{}: {} classes", path.display(), classes.len());
            println!("{:<24} {:>7} {:>6}  {:<20}  first seen", "class", "objects", "crops", "created");
            for c in classes {
                let first = match (&c.first_video, c.first_time_s) {
                    (Some(v), Some(t)) => format!("{v} at {}", vip_review::timefmt::format_hms(t, 1)),
                    (Some(v), None) => v.clone(),
                    _ => String::new(),
                };
                println!("{:<24} {:>7} {:>6}  {:<20}  {first}", c.name, c.objects, c.crops.len(), c.created_at);
            }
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
    Ok(ExitCode::SUCCESS)
}

fn run_synth(args: SynthArgs, quiet: bool) -> Result<ExitCode> {
    if args.list_classes {
        for c in CLASSES {
            println!("{:<14} {:<10} {:.2}-{:.2} m", c.name, if c.biological { "animal" } else { "debris" }, c.size_m.0, c.size_m.1);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let water = WaterType::by_name(&args.water)
        .with_context(|| format!("--water '{}': unknown type (one of {})", args.water, WaterType::names().join(", ")))?;
    let classes = args
        .classes
        .iter()
        .map(|name| {
            class_index(name.trim()).with_context(|| {
                format!("--classes: unknown class '{name}' (one of {})", CLASSES.iter().map(|c| c.name).collect::<Vec<_>>().join(", "))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let cfg = SynthConfig {
        seconds: args.seconds,
        seed: args.seed,
        fps: args.fps,
        width: args.size.0,
        height: args.size.1,
        water,
        objects: args.objects,
        classes,
        normal_only: args.normal_only,
        overlay: args.overlay,
        mask_every: args.mask_every,
        nav_rate_hz: args.nav_rate,
        start_unix_s: parse_iso8601(&args.start_time).map_err(anyhow::Error::msg).context("--start-time")?,
        crf: args.crf,
    };
    let progress = Progress::new(Some(cfg.frame_count()), "synth", "frames", quiet);
    let s = synth::run(&cfg, &args.out, &progress)?;
    println!(
        "{}: {} frames, {} objects, rendered at {:.1} frames/s ({:.1} s)",
        s.dir.display(),
        s.frames,
        s.objects,
        s.render_fps,
        s.seconds_taken
    );
    Ok(ExitCode::SUCCESS)
}
