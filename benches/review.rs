//! End-to-end review speed with a given model (`--model`, no fitting; objects judged against a
//! fresh in-memory class library, `--no-knowledge`): a 640×480 25 fps
//! synthetic dive analysed at the default 5 frames/s, against `ffmpeg -i clip -f null -`
//! decoding the same file in the same run, before and after each review (target: the review
//! consumes video at ≥ 70 % of ffmpeg's rate). (Where the time goes: `perf record` of the same
//! command; see the README.)
//!
//! Run: `cargo bench --bench review` (`-- --seconds 120` for a longer clip). Also prints the
//! review with `--decode-all` (non-reference frames the sampling does not take decoded too).
//! `-- --defaults --seconds 600` reviews with the defaults instead (the shipped weights fitted
//! to the clip, as a user's first run does: issue 25's cost check on a 10-minute clip), and
//! every run prints the reviews' peak resident memory (each review's own, `wait4`);
//! `-- --defaults --with-bank` adds the memory bank.

use std::process::Command;
use std::time::Instant;

use vip_review::novelty::infer::Detector;
use vip_review::progress::Progress;
use vip_review::synth::{self, SynthConfig};

/// The whole review against ffmpeg decode-only on a synthetic clip.
#[derive(clap::Parser)]
struct Args {
    /// Length of the clip made for the run.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Review with the defaults (fit to the clip) instead of `--model`.
    #[arg(long)]
    defaults: bool,
    /// With the defaults, add the memory bank (`--with-bank`).
    #[arg(long, requires = "defaults")]
    with_bank: bool,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

/// Runs `cmd` to its end; its exit success and its own peak resident memory (MiB, from
/// `wait4`'s rusage).
// (waited for with wait4, which Child::wait cannot replace: it gives no rusage)
#[allow(clippy::zombie_processes)]
fn run_measured(cmd: &mut Command) -> (bool, String, f64) {
    let child = cmd.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let pid = child.id() as libc::pid_t;
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr {
        use std::io::Read;
        let _ = e.read_to_string(&mut stderr);
    }
    let mut status = 0;
    // SAFETY: wait4 writes the status and the rusage into the locals it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut u) };
    let ok = r == pid && libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0;
    (ok, stderr, u.ru_maxrss as f64 / 1024.0)
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let seconds = args.seconds;
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { seconds, seed: 5, objects: (seconds / 6.0) as usize, overlay: true, ..SynthConfig::default() };
    synth::run(&cfg, dir.path(), &Progress::hidden()).unwrap();
    let clip = dir.path().join("video.mp4");
    let model = dir.path().join("model.safetensors");
    Detector::shipped().unwrap().save(&model, false).unwrap();
    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        t.elapsed().as_secs_f64()
    };
    let mut ffmpeg = || {
        let ok =
            Command::new("ffmpeg").args(["-v", "error", "-nostdin", "-i"]).arg(&clip).args(["-f", "null", "-"]).status().unwrap().success();
        assert!(ok);
    };
    let bin = env!("CARGO_BIN_EXE_vip-review");
    let report = dir.path().join("report");
    let model_args: Vec<&str> = match (args.defaults, args.with_bank) {
        (true, true) => vec!["--with-bank"],
        (true, false) => vec![],
        (false, _) => vec!["--model", model.to_str().unwrap()],
    };
    let peak = std::cell::Cell::new(0.0f64);
    let review = |extra: &[&str]| {
        let (ok, err, mib) = run_measured(
            Command::new(bin).arg(&clip).args(["--out", report.to_str().unwrap(), "--no-knowledge", "-q"]).args(&model_args).args(extra),
        );
        assert!(ok, "{err}");
        peak.set(peak.get().max(mib));
    };
    // ffmpeg before and after each review, so that a shared machine's drift over the minutes
    // the reviews take falls on both sides of the ratio: each side its fastest run.
    let mut ffs = vec![time(&mut ffmpeg)];
    let (mut ours, mut all) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..2 {
        ours = ours.min(time(&mut || review(&[])));
        ffs.push(time(&mut ffmpeg));
        all = all.min(time(&mut || review(&["--decode-all"])));
        ffs.push(time(&mut ffmpeg));
    }
    let ff = ffs.iter().copied().fold(f64::INFINITY, f64::min);
    let slowest = ffs.iter().copied().fold(0.0, f64::max);
    let frames = cfg.frame_count() as f64;
    let ratio = ff / ours;
    println!(
        "review  {:.0} s of 640x480 video, 5 analysed frames/s: {:.0} video frames/s ({:.0} analysed/s); ffmpeg -f null {:.0} frames/s; ratio {:.2} (target >= 0.70) {}",
        seconds,
        frames / ours,
        frames / ours / 5.0,
        frames / ff,
        ratio,
        if ratio >= 0.7 { "PASS" } else { "FAIL" }
    );
    println!("        decoding every frame (--decode-all): {:.0} video frames/s, ratio {:.2}", frames / all, ff / all);
    println!("        ffmpeg's {} runs, between the reviews: {:.0}–{:.0} frames/s", ffs.len(), frames / slowest, frames / ff);
    // The content key's cost (issue 27: the SHA-256 an archive keys each video by), the file
    // read from the page cache as the review just left it: the hash against the review.
    let hashed = (0..3).map(|_| time(&mut || assert!(vip_review::files::sha256_file(&clip).is_some()))).fold(f64::INFINITY, f64::min);
    let bytes = std::fs::metadata(&clip).map(|m| m.len()).unwrap_or(0) as f64;
    println!(
        "        SHA-256 of the file ({:.1} MB): {:.3} s, {:.0} MB/s, {:.2} % of the review's time",
        bytes / 1e6,
        hashed,
        bytes / 1e6 / hashed,
        100.0 * hashed / ours
    );
    println!(
        "        detector: {}; peak resident memory of a review {:.0} MiB",
        match (args.defaults, args.with_bank) {
            (true, true) => "the defaults with --with-bank (the fitted weights and the memory bank)",
            (true, false) => "the defaults (shipped weights fitted to the clip)",
            (false, _) => "--model, the shipped weights as they are",
        },
        peak.get()
    );
}
