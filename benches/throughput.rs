//! Throughput benchmarks with their references measured in the same run:
//!
//! * `synth`: frames/s rendering and encoding a 640×480 dive (target ≥ 50 on 2 cores);
//! * `ingest`: RGB frames/s the ingest stage delivers from that H.264 file, against
//!   `ffmpeg -i clip.mp4 -f null -` decoding the same file (target ≥ 80 %).
//!
//! * `memory`: peak resident memory of ingesting a clip and one three times as long, in this
//!   process (Linux: the peak is reset between them through /proc/self/clear_refs); it must not
//!   grow with the length of the footage.
//!
//! Run: `cargo bench --bench throughput` (add `-- --seconds 120` for a longer clip).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use vip_review::ingest::{self, IngestOptions, Sampling};
use vip_review::progress::Progress;
use vip_review::synth::{self, SynthConfig};

fn best_of<F: FnMut() -> f64>(runs: usize, mut f: F) -> f64 {
    (0..runs).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn ingest_seconds(path: &Path) -> (f64, u64) {
    let started = Instant::now();
    let mut src = ingest::open(path, &IngestOptions { sampling: Sampling::All, ..IngestOptions::default() }).expect("opens");
    let mut n = 0u64;
    let mut checksum = 0u64;
    while let Some(f) = src.next_frame().expect("decodes") {
        checksum = checksum.wrapping_add(f.rgb[f.rgb.len() / 2] as u64);
        n += 1;
    }
    std::hint::black_box(checksum);
    (started.elapsed().as_secs_f64(), n)
}

fn ffmpeg_seconds(path: &Path) -> f64 {
    let started = Instant::now();
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-f", "null", "-"])
        .status()
        .expect("ffmpeg is installed by the setup script");
    assert!(status.success());
    started.elapsed().as_secs_f64()
}

/// Peak resident set (kB) since the last reset, and a reset.
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status.lines().find_map(|l| l.strip_prefix("VmHWM:")).and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok())
}

fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Synth, ingest and their memory against ffmpeg decode-only.
#[derive(clap::Parser)]
struct Args {
    /// Length of the clip made for the run.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

fn main() {
    let seconds = <Args as clap::Parser>::parse().seconds;
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = SynthConfig { seconds, seed: 3, objects: (seconds / 3.0) as usize, overlay: true, ..SynthConfig::default() };
    let summary = synth::run(&cfg, dir.path(), &Progress::hidden()).expect("synth");
    println!(
        "synth   {}x{} {} frames: {:.1} frames/s rendered and encoded (target >= 50) {}",
        cfg.width,
        cfg.height,
        summary.frames,
        summary.render_fps,
        if summary.render_fps >= 50.0 { "PASS" } else { "FAIL" }
    );
    let clip = dir.path().join("video.mp4");
    let ff = best_of(3, || ffmpeg_seconds(&clip));
    let mut frames = 0;
    let ours = best_of(3, || {
        let (t, n) = ingest_seconds(&clip);
        frames = n;
        t
    });
    assert_eq!(frames, summary.frames);
    let ratio = ff / ours;
    println!(
        "ingest  {frames} RGB frames: {:.0} frames/s; ffmpeg -f null: {:.0} frames/s; ratio {:.2} (target >= 0.80) {}",
        frames as f64 / ours,
        frames as f64 / ff,
        ratio,
        if ratio >= 0.8 { "PASS" } else { "FAIL" }
    );

    let long_cfg = SynthConfig { seconds: seconds * 3.0, seed: 4, objects: 0, normal_only: true, ..SynthConfig::default() };
    let long_dir = tempfile::tempdir().expect("temp dir");
    synth::run(&long_cfg, long_dir.path(), &Progress::hidden()).expect("synth");
    let mut peaks = Vec::new();
    for path in [clip.clone(), long_dir.path().join("video.mp4")] {
        if !reset_peak_rss() {
            println!("memory  (peak RSS reset not supported here; skipped)");
            return;
        }
        let (_, n) = ingest_seconds(&path);
        peaks.push((n, peak_rss_kb().unwrap_or(0)));
    }
    let (short, long) = (peaks[0], peaks[1]);
    let growth = long.1 as f64 / short.1.max(1) as f64;
    println!(
        "memory  peak RSS ingesting {} frames: {} MB; {} frames: {} MB; ratio {:.2} (target <= 1.10) {}",
        short.0,
        short.1 / 1024,
        long.0,
        long.1 / 1024,
        growth,
        if growth <= 1.10 { "PASS" } else { "FAIL" }
    );
}
