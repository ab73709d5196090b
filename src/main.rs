//! The `vip-review` command line: parses arguments, calls the library, prints, sets the exit
//! code. Exit codes: 0 success, 1 failure, 2 usage error (clap), 3 some inputs unreadable.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use vip_review::ingest::{parse_size, IngestOptions, Sampling};
use vip_review::progress::Progress;
use vip_review::review::{review, ReviewConfig};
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
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render synthetic ROV pipeline-survey footage with exact ground truth: video.mp4,
    /// truth.json (objects and per-frame boxes), masks/NNNNNN.png (object ids, 0 = background)
    /// and nav.csv (ROV navigation).
    Synth(SynthArgs),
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
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Some(Command::Synth(args)) => run_synth(args, cli.quiet),
        None => run_review(cli.review, cli.quiet),
    }
}

fn run_review(args: ReviewArgs, quiet: bool) -> Result<ExitCode> {
    let out = args.out.context("--out is required")?;
    let sampling = match (args.every, args.fps) {
        (Some(0), _) => bail!("--every must be at least 1"),
        (Some(n), _) => Sampling::Every(n),
        (None, Some(f)) if !(f > 0.0) => bail!("--fps must be positive"),
        (None, Some(f)) => Sampling::Fps(f),
        (None, None) => Sampling::Fps(5.0),
    };
    if !(args.stills_interval > 0.0) {
        bail!("--stills-interval must be positive");
    }
    let cfg = ReviewConfig {
        inputs: args.inputs,
        out,
        ingest: IngestOptions { sampling, size: args.size, threads: args.threads, stills_interval_s: args.stills_interval },
        quiet,
    };
    let summary = review(&cfg)?;
    for input in &summary.inputs {
        match &input.error {
            Some(e) if input.frames_decoded == 0 => eprintln!("error: {e}"),
            Some(e) => eprintln!("error after {} frames: {e}", input.frames_decoded),
            None => {}
        }
        if let Some(info) = &input.info {
            println!(
                "{}: {} frames decoded, {} analysed ({}x{} {}, {:.1} s) in {:.1} s ({:.0} frames/s); damage: {}",
                input.path.display(),
                input.frames_decoded,
                input.frames_analysed,
                info.width,
                info.height,
                info.codec,
                info.duration_s.unwrap_or(0.0),
                input.seconds,
                input.decode_fps,
                input.damage.summary()
            );
        }
    }
    println!("report: {}", cfg.out.join("review.json").display());
    Ok(if summary.failed_inputs() > 0 { ExitCode::from(3) } else { ExitCode::SUCCESS })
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
