//! The arguments of `vip-lab`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use vip_review::ingest::parse_size;
use vip_review::lab::classifier_eval::FeatureKind;
use vip_review::novelty::infer::TermChoice;
use vip_review::novelty::loss::LossKind;
use vip_review::novelty::place_colour::ExcessWeight;
use vip_review::synth::render::{Clutter, Particles, PipeLook};

/// The lab of vip-review: synthetic footage with exact ground truth, training, and evaluations
/// of each stage against that truth. The review itself is `vip-review`.
#[derive(Parser, Debug)]
#[command(name = "vip-lab", version)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// No progress bars (errors and the final summary are still printed).
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
    /// Known/new accuracy over a series of synth dives reviewed in order with one class library
    /// carried between them (starting empty): the learned stop rule against the baselines, each
    /// given the same series. Objects come from the truth (one track each), so this measures the
    /// classifier, the stop rule and the library, not the detector.
    EvalKnowledge(EvalKnowledgeArgs),
}

#[derive(Args, Debug)]
pub struct EvalKnowledgeArgs {
    /// The series, in review order.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub truth: Vec<PathBuf>,
    /// Dives whose episodes train the baselines (dense nets, threshold rule); not the series.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub train_truth: Vec<PathBuf>,
    /// Stop-rule weights, one row each (default: the shipped ones).
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The share of known objects in the baselines' training episodes (give the same as the
    /// DRQN's `train-stop-rule --known-share`).
    #[arg(long, default_value_t = 0.5, value_parser = parse_share)]
    pub known_share: f64,
    /// Analysed frames per second, crops per object at most.
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 20)]
    pub max_crops: usize,
    /// Cosine similarity above which a "new" object is a duplicate of a class.
    #[arg(long)]
    pub duplicate_cosine: Option<f64>,
    /// Objects judged known do not add their crops to their class (the review's default is
    /// that they do).
    #[arg(long)]
    pub no_learn_known: bool,
    /// Only the series' objects' crops from frames where they show at least this contrast (as
    /// `eval-detector --min-contrast`), and only objects with two such crops.
    #[arg(long, value_name = "C")]
    pub min_contrast: Option<f32>,
    /// Library changes between two full trainings of the classifier (1: after every change).
    #[arg(long)]
    pub refresh_after: Option<u32>,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EpisodeArgs {
    /// Synth output folders with ground truth (objects of at least three classes).
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub truth: Vec<PathBuf>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    /// Crops per object sequence, at most (evenly spread over the frames it shows in).
    #[arg(long, default_value_t = 20)]
    pub max_crops: usize,
    /// Random classifiers for the training episodes, and objects each judges.
    #[arg(long, default_value_t = 30)]
    pub classifiers: usize,
    #[arg(long, default_value_t = 40)]
    pub per_classifier: usize,
    /// Training episodes (the thesis's 1200) and how many of them act at random (200).
    #[arg(long, default_value_t = 1200)]
    pub episodes: usize,
    #[arg(long, default_value_t = 200)]
    pub random_episodes: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The share of training episodes whose object's kind the episode's classifier holds
    /// (known); the rest are new. In a survey most objects are of kinds seen before.
    #[arg(long, default_value_t = 0.5, value_parser = parse_share)]
    pub known_share: f64,
    /// The thesis's setting: N objects drawn at random are the classes, each object's crops
    /// dealt to three sequences of it (classifiers, training episodes, test episodes), so that
    /// "known" means the very object was seen before (give --max-crops 30 or so: a third each).
    #[arg(long, value_name = "N", value_parser = parse_individuals)]
    pub individuals: Option<usize>,
    /// The random classifiers' SVM C and gamma (default: the classifier's own settings).
    #[arg(long)]
    pub svm_c: Option<f64>,
    #[arg(long)]
    pub svm_gamma: Option<f64>,
}

#[derive(Args, Debug)]
pub struct TrainStopArgs {
    #[command(flatten)]
    pub episodes: EpisodeArgs,
    /// Discount and reward per extra crop (the thesis's best: 0.99 and 0).
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f32,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub step_reward: f32,
    /// Where the weights go (safetensors).
    #[arg(long, required = true, value_name = "FILE")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct EvalStopArgs {
    #[command(flatten)]
    pub episodes: EpisodeArgs,
    /// Random classifiers for the test episodes, and objects each judges.
    #[arg(long, default_value_t = 12)]
    pub test_classifiers: usize,
    #[arg(long, default_value_t = 50)]
    pub test_per_classifier: usize,
    /// Trainings per variant (test episodes pooled over them).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Stop-rule weights to score as well (e.g. the shipped models/stop-rule.safetensors).
    #[arg(long, value_name = "FILE")]
    pub model: Vec<PathBuf>,
    /// Also write the table as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Only the baselines (no DRQN trainings): a quick look at how separable the episodes are.
    #[arg(long)]
    pub baselines_only: bool,
}

#[derive(Args, Debug)]
pub struct EvalClassifierArgs {
    /// Synth output folders with ground truth.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub truth: Vec<PathBuf>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    /// Crops kept per object (evenly spread over the frames it shows in).
    #[arg(long, default_value_t = 8)]
    pub max_crops: usize,
    /// SVM C and gamma (scikit-learn's convention) when not grid-searched.
    #[arg(long, default_value_t = 1.0)]
    pub c: f64,
    #[arg(long, default_value_t = 0.01)]
    pub gamma: f64,
    /// Features the grid search and the accuracy-against-classes curve use: compact (167, the
    /// cell-grid HOG), radial (71, rotation-invariant gradients), sized (73, radial and the
    /// box's size; the review's) or pixels16.
    #[arg(long, value_enum, default_value_t = FeatureKind::Sized)]
    pub features: FeatureKind,
    /// Grid-search C and gamma by 3-fold cross-validation over the training objects.
    #[arg(long)]
    pub grid: bool,
    /// Accuracy against the number of classes, with this many random class subsets each.
    #[arg(long, value_name = "REPS")]
    pub by_classes: Option<usize>,
    /// Classes are single objects, as in the thesis (each object's crops dealt alternately to
    /// training and test), so that the curve of --by-classes reaches 50 classes and more.
    #[arg(long, conflicts_with = "grid")]
    pub individuals: bool,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EvalObjectsArgs {
    /// Synth output folders with ground truth.
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    pub truth: Vec<PathBuf>,
    /// The detector (default: the shipped weights fitted to each video).
    #[arg(long, value_name = "FILE", conflicts_with = "truth_boxes")]
    pub model: Option<PathBuf>,
    /// Feed the tracker the truth's boxes instead of the detector's.
    #[arg(long)]
    pub truth_boxes: bool,
    /// Count an object in an analysed frame only where its contrast is at least C (as
    /// `eval-detector --min-contrast`: the mean absolute change it makes to its pixels outside
    /// the overlay, from the frame rendered again with and without it).
    #[arg(long, value_name = "C")]
    pub min_contrast: Option<f32>,
    /// Analysed frames per second of video.
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    /// Keep each review's report files here (default: a temporary folder, removed).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The detector (from train-detector); with --self-fit, the weights fitted (default: the
    /// shipped ones).
    #[arg(long, value_name = "FILE", required_unless_present_any = ["self_fit", "voc"])]
    pub model: Option<PathBuf>,
    /// Score the review's boxes on real frames annotated with Pascal VOC boxes (e.g.
    /// Trash-ICRA19's val/): each `<seq>_frame<n>` sequence is reviewed as an image list, with
    /// --model or else the review's default fit; prints box recall of the objects, the share of
    /// frames with a detection on the burned-in overlay (`timestamp` boxes) and false boxes per
    /// frame. The sequences are reviewed with the detector's own settings but for its colour
    /// terms (--rarity, --place-colour, --surround): the flags that change the others for
    /// synth folders (--smooth, --chroma, ...) are refused with it.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with_all = [
            "truth", "sweep", "threshold", "write_model", "clean_render", "own_threshold", "self_fit", "smooth", "baseline",
            "chroma", "rgb_mean", "low", "grow", "min_contrast", "no_overlay_exclusion", "half",
        ]
    )]
    pub voc: Option<PathBuf>,
    /// Evaluate the review's default: the detector fitted to each video as the review fits it
    /// (same budget), its threshold from that video's own errors (the percentile rule).
    #[arg(long, conflicts_with_all = ["sweep", "threshold", "write_model"])]
    pub self_fit: bool,
    /// Score each video at its own threshold from the percentile rule (as the review picks one
    /// without ground truth), with the model as it is (no fit). With --write-model the file
    /// keeps the rule: reviews with it set each input's threshold the same way. (A model file
    /// that keeps the rule is scored so without this flag too.)
    #[arg(long, conflicts_with_all = ["self_fit", "sweep", "threshold"])]
    pub own_threshold: bool,
    /// Take each frame's difference against the same frame rendered again without its objects
    /// (synth's renderer, from the settings truth.json records) instead of the model's
    /// reconstruction: what a perfect reconstruction would score with this difference,
    /// smoothing and threshold — the ceiling of the approach on this footage. The model still
    /// gives the input size and the settings.
    #[arg(long, conflicts_with_all = ["self_fit", "write_model"])]
    pub clean_render: bool,
    /// Count an object in a frame only where its contrast is at least C: the mean absolute
    /// change (0–255, over R, G, B) it makes to the pixels it covers outside the burned-in
    /// overlay, from the frame rendered again with and without it (synth's renderer). Objects
    /// the water has faded out, or wholly under the overlay's text, are left out like slivers.
    #[arg(long, value_name = "C")]
    pub min_contrast: Option<f32>,
    /// What normal looks like: the autoencoder's reconstruction, or a memory bank of each
    /// video's own EfficientNet descriptors (with --self-fit: learnt from the frames the fit reads).
    #[arg(long, value_enum, default_value = "autoencoder")]
    pub normal: Normal,
    /// With --self-fit or each video's own threshold: also score at each video's threshold
    /// times each of these factors (a row each), to see the percentile rule's margin against
    /// the trade-off it sits on; tune on validation dives only. With --voc: each sequence is
    /// reviewed again at each factor, with a row each and the best factor per sequence (an
    /// oracle knowing the boxes).
    #[arg(long, value_delimiter = ',', value_name = "K,K,...")]
    pub threshold_scales: Vec<f32>,
    /// Synth output folders with ground truth.
    #[arg(long, required_unless_present = "voc", num_args = 1.., value_name = "DIR")]
    pub truth: Vec<PathBuf>,
    /// Sweep the thesis's thresholds (0, 5, 10, 20, ..., 90) and keep the best by mean Dice.
    #[arg(long)]
    pub sweep: bool,
    /// Use this threshold instead of the model's.
    #[arg(long)]
    pub threshold: Option<f32>,
    /// Box-blur radius applied to the difference map (instead of the model's).
    #[arg(long)]
    pub smooth: Option<usize>,
    /// Subtract each dive's usual error at each position (median over the frames spread over it, as
    /// a review learns it; with --clean-render, over all its frames).
    #[arg(long)]
    pub baseline: bool,
    /// Weight of colour against brightness in the difference (0 = brightness only; instead of
    /// the model's).
    #[arg(long, value_name = "K", conflicts_with = "rgb_mean")]
    pub chroma: Option<f32>,
    /// Use the plain mean RGB difference (older models' setting).
    #[arg(long)]
    pub rgb_mean: bool,
    /// Weight of each video's colour rarity added to the difference (0 = none; instead of the
    /// model's; each video's learnt from frames spread over it).
    #[arg(long, value_name = "W")]
    pub rarity: Option<f32>,
    /// Hold each threshold the percentile rule learns at most K times the model's reference
    /// usual error (instead of 2.75, THRESHOLD_CAP_REFERENCES). With --self-fit, an own threshold
    /// or --voc.
    #[arg(long, value_name = "K")]
    pub threshold_cap: Option<f32>,
    /// Each place's usual colour (novelty::place_colour) with this weight, adding WEIGHT × the
    /// excess of a pixel's score over OVER (e.g. 5,3), or `off`; instead of the model's. With
    /// --voc too.
    #[arg(long, value_name = "WEIGHT,OVER|off", value_parser = parse_term)]
    pub place_colour: Option<TermChoice>,
    /// Each pixel's contrast with its surround (novelty::surround) with this weight (e.g.
    /// 10,3), or `off`; instead of the model's. With --voc too.
    #[arg(long, value_name = "WEIGHT,OVER|off", value_parser = parse_term)]
    pub surround: Option<TermChoice>,
    /// Keep a detection only where its highest difference also reaches this many grey levels
    /// (0–255; 0 = no floor), instead of the model's. With --voc too.
    #[arg(long, value_name = "GREY_LEVELS")]
    pub min_peak: Option<f32>,
    /// Hysteresis: grow each detection over pixels above this fraction of the threshold (0–1;
    /// 1 = one threshold; instead of the model's).
    #[arg(long, value_name = "FRACTION")]
    pub low: Option<f32>,
    /// Grow each detection's box over the connected pixels above this fraction of the
    /// threshold (0–1; 1 = the thresholded component's box; instead of the model's). Which
    /// detections there are stays the same.
    #[arg(long, value_name = "FRACTION")]
    pub grow: Option<f32>,
    /// Write the model with the chosen threshold here.
    #[arg(long, value_name = "FILE")]
    pub write_model: Option<PathBuf>,
    /// Do not exclude burned-in overlays found in each video.
    #[arg(long)]
    pub no_overlay_exclusion: bool,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Store the written model's weights as f16 (half the size).
    #[arg(long)]
    pub half: bool,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Normal footage: videos, image folders, image lists.
    #[arg(long, required = true, num_args = 1.., value_name = "INPUT")]
    pub normal: Vec<PathBuf>,
    /// Where to write the model (safetensors; architecture and settings inside).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Architecture: dae1, dae2, dae2-512, cae1, cae2, optionally +norm (each frame standardised
    /// per channel; the shipped model is cae1+norm) and @WxH (e.g. cae1+norm@320x256).
    #[arg(long, default_value = "cae1+norm")]
    pub model: String,
    /// Train the model to inpaint (RIAD): blocks of BLOCK model pixels, split into PARTS sets,
    /// each hidden in turn and predicted from the rest of the frame (PARTS passes a frame when
    /// scoring). For the convolutional models. E.g. 16,3.
    #[arg(long, value_name = "BLOCK,PARTS")]
    pub inpaint: Option<vip_review::novelty::config::Inpaint>,
    /// The training loss.
    #[arg(long, value_enum, default_value_t = LossKind::SsimMse)]
    pub loss: LossKind,
    /// Frames per second of video taken for training.
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub sample_fps: f64,
    #[arg(long, default_value_t = 200)]
    pub epochs: usize,
    /// Early stopping patience (epochs) and minimum improvement.
    #[arg(long, default_value_t = 20)]
    pub patience: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub min_delta: f64,
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Stop after this many minutes, keeping the best weights so far.
    #[arg(long, value_name = "MIN")]
    pub budget_minutes: Option<f64>,
    /// Start from these weights (same architecture).
    #[arg(long, value_name = "FILE")]
    pub init: Option<PathBuf>,
    /// Fraction of each batch (the worst reconstructed) left out of the gradient.
    #[arg(long, default_value_t = 0.0)]
    pub trim: f64,
    /// Mask threshold (0–255 difference) stored with the model until eval-detector picks one.
    #[arg(long, default_value_t = 40.0)]
    pub threshold: f32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Train a learned difference (a critic) behind the autoencoder of `--init`, which stays as
    /// it is: normal frames get random blobs pasted in and the critic learns to mark them from
    /// the frame and its reconstruction. Its filters, e.g. 12,24,32,48.
    #[arg(long, value_name = "FILTERS", num_args = 0..=1, default_missing_value = "12,24,32,48")]
    pub critic: Option<String>,
    /// With --critic: train on the frames as they are (not mirrored or recoloured).
    #[arg(long, requires = "critic")]
    pub no_augment: bool,
    /// With --critic: share of each frame's pixels outside its pasted blobs, those the critic
    /// marks most, left out of the loss (for footage that may hold real objects)
    #[arg(long, requires = "critic", default_value_t = 0.0, value_parser = parse_trim)]
    pub critic_trim: f64,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Length of the clip in seconds.
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    pub seconds: f64,
    /// Seed: the same seed and settings give the same footage, bit for bit.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Frame rate.
    #[arg(long, value_name = "F", default_value_t = 25.0)]
    pub fps: f64,
    /// Frame size WIDTHxHEIGHT.
    #[arg(long, value_name = "WxH", default_value = "640x480", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Jerlov water type: I, IA, IB, II, III (oceanic) or 1C, 3C, 5C, 7C, 9C (coastal, murkier).
    #[arg(long, value_name = "TYPE", default_value = "II")]
    pub water: String,
    /// Particles suspended in the water: natural (as much as the water type makes), none,
    /// light (twice that) or heavy (forty times: dense marine snow lit by the lamps).
    #[arg(long, value_enum, default_value_t = Particles::Natural)]
    pub particles: Particles,
    /// Number of objects along the route.
    #[arg(long, value_name = "K", default_value_t = 12)]
    pub objects: usize,
    /// Classes objects are drawn from, comma-separated (default: all; see --list-classes).
    #[arg(long, value_name = "A,B,..", value_delimiter = ',')]
    pub classes: Vec<String>,
    /// No objects at all: normal seabed and pipeline only (training data for the detector).
    #[arg(long)]
    pub normal_only: bool,
    /// Burn in a telemetry text overlay (time, depth, heading, KP) as real ROV video has.
    #[arg(long)]
    pub overlay: bool,
    /// Write an object-id mask PNG every N frames.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub mask_every: u64,
    /// Navigation samples per second in nav.csv.
    #[arg(long, value_name = "HZ", default_value_t = 5.0)]
    pub nav_rate: f64,
    /// Wall-clock time of the first frame (ISO 8601).
    #[arg(long, value_name = "TIME", default_value = "2026-06-01T08:00:00Z")]
    pub start_time: String,
    /// x264 constant rate factor (lower = better quality, bigger file).
    #[arg(long, value_name = "CRF", default_value_t = 23)]
    pub crf: u32,
    /// Nominal altitude of the camera above the seabed in metres (default: drawn, 2.3–2.9).
    #[arg(long, value_name = "M")]
    pub altitude: Option<f64>,
    /// Forward tilt of the camera from straight down in degrees (default: drawn, 8–16).
    #[arg(long, value_name = "DEG")]
    pub tilt: Option<f64>,
    /// Exposure against the automatic one (1 = as metered; below 1 darker).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub exposure: f32,
    /// The camera's colour balance, gains on red, green and blue (1,1,1 = neutral; 1.2,1,0.8
    /// a warm cast).
    #[arg(long, value_name = "R,G,B", value_parser = parse_cast, default_value = "1,1,1")]
    pub cast: [f32; 3],
    /// Out of focus: blur radius in pixels at 640 pixels wide (scaled with the size; 0 = sharp).
    #[arg(long, value_name = "PX", default_value_t = 0.0)]
    pub focus_blur: f32,
    /// Motion blur: a vertical smear in pixels at 480 pixels high (scaled with the size).
    #[arg(long, value_name = "PX", default_value_t = 0.0)]
    pub motion_blur: f32,
    /// The pipeline's look: drawn (from the seed), bare, coated (concrete), fouled (covered in
    /// growth) or buried (half-buried in sand).
    #[arg(long, value_enum, default_value_t = PipeLook::Drawn)]
    pub pipe: PipeLook,
    /// Boulders, rocks and shells on the seabed: drawn (from the seed), none, or dense (a
    /// boulder field with a shell bed).
    #[arg(long, value_enum, default_value_t = Clutter::Drawn)]
    pub clutter: Clutter,
    /// Backscatter haze as a multiple of the water type's own (1 = as the water makes it).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub haze: f32,
    /// A lamp hotspot off the picture's centre, its strength against the beam's peak (0 = none;
    /// 1 a bright hotspot with darker edges).
    #[arg(long, value_name = "F", default_value_t = 0.0)]
    pub hotspot: f32,
    /// Particles nearer the camera than M metres are out of focus: faint wide discs (0 = none).
    #[arg(long, value_name = "M", default_value_t = 0.0)]
    pub defocus_near: f32,
    /// Draw the dive's conditions from its seed instead of the flags above (domain
    /// randomisation): water type, particles, overlay, size (480x360 to 1920x1080), CRF 18–35,
    /// altitude 1–4 m, tilt 5–35°, exposure 0.6–1.6, a colour cast, a pipe look, clutter, and
    /// on half the dives each focus blur, motion blur, haze, a lamp hotspot and out-of-focus
    /// particles near the camera. truth.json records what was drawn.
    #[arg(long)]
    pub randomise: bool,
    /// Print the object classes and exit.
    #[arg(long)]
    pub list_classes: bool,
}

pub fn parse_trim(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share from 0 up to (not including) 1")),
    }
}

/// A colour term's weight (`--place-colour`, `--surround`): `off`, or WEIGHT,OVER, both 0 or
/// more.
pub fn parse_term(s: &str) -> Result<TermChoice, String> {
    if s == "off" {
        return Ok(TermChoice::Off);
    }
    let bad = || format!("{s:?} is not `off` or WEIGHT,OVER (two numbers of 0 or more, e.g. 10,3)");
    let (w, o) = s.split_once(',').ok_or_else(bad)?;
    match (w.trim().parse::<f32>(), o.trim().parse::<f32>()) {
        (Ok(weight), Ok(over)) if weight >= 0.0 && over >= 0.0 && weight.is_finite() && over.is_finite() => {
            Ok(TermChoice::Weight(ExcessWeight { weight, over }))
        }
        _ => Err(bad()),
    }
}

/// Objects as classes (`--individuals`): the environment needs three at least.
pub fn parse_individuals(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(v) if v >= 3 => Ok(v),
        _ => Err(format!("{s:?} is not a number of objects of 3 or more")),
    }
}

/// A share between 0 and 1 (`--known-share`).
pub fn parse_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share between 0 and 1")),
    }
}

/// `--cast R,G,B`: three gains.
fn parse_cast(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s.split(',').map(|p| p.trim().parse::<f32>().map_err(|e| format!("{p:?}: {e}"))).collect::<Result<_, _>>()?;
    <[f32; 3]>::try_from(v).map_err(|v| format!("three gains (R,G,B) are needed, not {}", v.len()))
}

/// The detector's normal model (`--normal`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Normal {
    Autoencoder,
    Bank,
    /// The review's `--with-bank`: where either `fused-mean` or the autoencoder alone is above
    /// its own threshold.
    Fused,
    /// The mean of the autoencoder's difference and the bank's distance, weighted to one
    /// normal level (the review's `--with-bank` until 2026-12-24).
    FusedMean,
    /// The larger of the two at each pixel, weighted as `fused-mean`.
    FusedMax,
}

impl Normal {
    /// How the bank enters the map, for the bank's choices (None: the autoencoder alone).
    pub fn fusion(self) -> Option<vip_review::novelty::infer::Fusion> {
        use vip_review::novelty::infer::Fusion;
        match self {
            Normal::Autoencoder => None,
            Normal::Bank => Some(Fusion::BankAlone),
            Normal::Fused => Some(Fusion::Union),
            Normal::FusedMean => Some(Fusion::Mean),
            Normal::FusedMax => Some(Fusion::Max),
        }
    }
}
