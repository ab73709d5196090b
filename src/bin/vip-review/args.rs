//! The arguments of `vip-review`: the review itself and the user's subcommands.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use vip_review::ingest::parse_size;

/// Reviews recorded ROV pipeline-inspection video: finds what is not seabed or pipe, follows
/// it over time, says whether it is a known kind of object or a new one, and writes a report.
///
/// Main job:  vip-review footage.mp4 --out report/
///
/// Research tools (synthetic footage, training, evaluation) are in `vip-lab`.
#[derive(Parser, Debug)]
#[command(name = "vip-review", version, args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub review: ReviewArgs,
    /// No progress bars (errors and the final summary are still printed).
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct ReviewArgs {
    /// Videos (any container/codec FFmpeg reads), folders of inspection videos (walked to any
    /// depth for their videos), manifests (.txt/.lst files listing videos, one a line), folders
    /// of still images, image files, or .txt/.lst files listing images. Each is reviewed in
    /// turn; a file named twice, once.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Folder the report is written to (created if missing). A report already there is added
    /// to: inputs it holds a whole result for, reviewed with the same settings, are skipped
    /// (known by their content, whatever their path); others are reviewed, and replace their
    /// earlier result.
    #[arg(long, required = true, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Review this many inputs at once (default 1). Each job takes up to 300 MiB, so the
    /// number is capped by the memory available; the results are those of one job.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub jobs: usize,
    /// Review every input again, even those the report holds a result for with the same
    /// settings (each new result replaces the earlier one).
    #[arg(long)]
    pub force: bool,
    /// The class library (SQLite) objects are judged against and new classes go to, carried
    /// from one inspection to the next. Default: $XDG_DATA_HOME/vip-review/knowledge.sqlite
    /// (~/.local/share/vip-review/knowledge.sqlite).
    #[arg(long, value_name = "FILE", conflicts_with = "no_knowledge")]
    pub knowledge: Option<PathBuf>,
    /// Judge objects against a library kept in memory for this run only (nothing read or kept).
    #[arg(long)]
    pub no_knowledge: bool,
    /// ROV navigation log for positions: CSV (a time column, seconds from the video's start
    /// such as time_s or wall-clock ISO 8601 such as timestamp; latitude, longitude, depth,
    /// heading in common spellings), NMEA 0183 (GGA/RMC/ZDA/DPT/HDT) or an SRT telemetry
    /// sidecar. Give one for all inputs or one per input, in order.
    #[arg(long, value_name = "FILE")]
    pub nav: Vec<PathBuf>,
    #[command(flatten)]
    pub opts: ReviewOptions,
    /// Wall-clock time of the (first) video's first frame, ISO 8601 (e.g.
    /// 2026-06-01T08:00:00Z), when its container has none or it is wrong.
    #[arg(long, value_name = "TIME")]
    pub start_time: Option<String>,
}

/// The settings of a review that a worker takes too.
#[derive(Args, Debug, Clone)]
pub struct ReviewOptions {
    /// Analyse every Nth frame (by frame index) instead of a fixed rate.
    #[arg(long, value_name = "N", conflicts_with = "fps")]
    pub every: Option<u64>,
    /// Analyse this many frames per second of video, chosen by timestamp (right for variable
    /// frame rates too). Default 5; use --every 1 for every frame.
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub fps: Option<f64>,
    /// Size frames are converted to for analysis, WIDTHxHEIGHT (default: the video's own).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Decoder threads (default: one per core).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub threads: usize,
    /// Seconds between two still images, for photo transects (sets their timestamps).
    #[arg(long, value_name = "S", default_value_t = 1.0, allow_negative_numbers = true)]
    pub stills_interval: f64,
    /// Decode every frame of a video (by default the non-reference frames the sampling, --fps
    /// or --every, does not take are left undecoded: the same frames are analysed, for less
    /// decoding).
    #[arg(long)]
    pub decode_all: bool,
    /// Novelty detector to use as it is (from train-detector / eval-detector). By default the
    /// shipped weights are fitted to each input first (a bounded fine-tune, reported).
    #[arg(long, value_name = "FILE", conflicts_with = "no_detector")]
    pub model: Option<PathBuf>,
    /// Decode and sample only: no novelty detection.
    #[arg(long)]
    pub no_detector: bool,
    /// Add to the fitted autoencoder's difference a memory bank of the input's own
    /// ImageNet-trained descriptors (EfficientNet-Lite0): each place's distance to the nearest
    /// place seen more than 3 s away. Keeps what the default keeps (its autoencoder part is
    /// learnt and thresholded as the default) and finds more objects, with more frames flagged
    /// that show none. At about three and a half times the review's time (see the README's
    /// limits).
    #[arg(long, conflicts_with_all = ["model", "no_detector"])]
    pub with_bank: bool,
    /// Seconds within which a navigation sample is joined to a detection (interpolated between
    /// samples on both sides, else the nearest); beyond, no position. VARS's window.
    #[arg(long, value_name = "S", default_value_t = vip_review::nav::DEFAULT_TOLERANCE_S, allow_negative_numbers = true)]
    pub nav_tolerance: f64,
    /// A video longer than one and a half of these (seconds) is taken in stretches of about
    /// this length, each with its own overlay, usual error and percentile threshold (learnt
    /// from frames spread over the stretch): water, seabed and lights change over a dive.
    #[arg(long, value_name = "S", default_value_t = vip_review::review::DEFAULT_STRETCH_S, allow_negative_numbers = true)]
    pub stretch: f64,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// The class library, for the human in the loop: list classes, rename one (unknown-0007 →
    /// a species name), merge two that are one kind, delete one made from a false detection.
    Classes(ClassesArgs),
    /// Render a report's pages and exports again from its database (report.sqlite), for
    /// example after an interrupted run (the pages are otherwise written after each input); or,
    /// with --db, write the report of an archive reviewed by workers from the shared database.
    Render(RenderArgs),
    /// Add videos (files, folders of videos, manifests) to the work queue of a shared
    /// PostgreSQL database, for `vip-review worker` on any number of machines. A video already
    /// queued, under review or done (known by its content) is left as it is.
    Enqueue(EnqueueArgs),
    /// Review videos from the work queue of a shared PostgreSQL database until none is left,
    /// each claimed with a lease renewed while it is reviewed; its result goes to the database
    /// whole, or not at all. Run as many as you like, on as many machines (each must see the
    /// videos at their enqueued paths).
    Worker(WorkerArgs),
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The report folder (holding report.sqlite).
    #[arg(value_name = "DIR", required_unless_present = "db", conflicts_with = "db")]
    pub report: Option<PathBuf>,
    /// The shared database (postgres://user@host/db; ?host=/dir for a local socket).
    #[arg(long, value_name = "URL", requires = "out")]
    pub db: Option<String>,
    /// With --db: the report folder to write (its earlier report.sqlite is replaced).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EnqueueArgs {
    /// Videos, folders of videos, manifests (as for a review), at paths every worker sees.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// The shared database (postgres://user@host/db; ?host=/dir for a local socket).
    #[arg(long, value_name = "URL")]
    pub db: String,
    /// Navigation logs: one for all inputs or one per input, in order (as for a review).
    #[arg(long, value_name = "FILE")]
    pub nav: Vec<PathBuf>,
    /// Queue again videos that are done or failed (their new result replaces the old).
    #[arg(long)]
    pub force: bool,
}

#[derive(Args, Debug)]
pub struct WorkerArgs {
    /// The shared database (postgres://user@host/db; ?host=/dir for a local socket).
    #[arg(long, value_name = "URL")]
    pub db: String,
    /// Review this many videos at once in this process (each up to 300 MiB).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub jobs: usize,
    /// Seconds a claim lasts unless renewed (renewed every third of it): how long a video of
    /// a worker that died waits before another worker takes it.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub lease: f64,
    /// Folder where each video's result is put together before it goes to the database
    /// (default: a new folder in the system's temporary folder, removed at the end).
    #[arg(long, value_name = "DIR")]
    pub scratch: Option<PathBuf>,
    /// Judge no objects (no class library): objects are recorded unjudged.
    #[arg(long)]
    pub no_knowledge: bool,
    #[command(flatten)]
    pub opts: ReviewOptions,
}

#[derive(Args, Debug)]
pub struct ClassesArgs {
    /// The library (default: the review's default, $XDG_DATA_HOME/vip-review/knowledge.sqlite).
    #[arg(long, value_name = "FILE", conflicts_with = "db")]
    pub knowledge: Option<PathBuf>,
    /// The class library of a shared database (the workers'), changed while no worker judges.
    #[arg(long, value_name = "URL")]
    pub db: Option<String>,
    #[command(subcommand)]
    pub action: Option<ClassAction>,
}

#[derive(Subcommand, Debug)]
pub enum ClassAction {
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
