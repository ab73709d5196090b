//! An archive of synthetic clips (20 by default, 640×480 25 fps, 8 s each) reviewed with the
//! defaults into a fresh report: with one job, then with two (`--jobs 2`, ratio printed), then
//! the same command again over the finished archive (every video skipped: its time, and per
//! video). Also what archive use adds to each video's review: the run's wall time against the
//! sum of the videos' own review times (`review.json`), i.e. keying, recording, settling and
//! the pages written after each video, per video and as a share of its review.
//!
//! Run: `cargo bench --bench archive` (`-- --clips 30 --seconds 12` for another archive).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use vip_review::progress::Progress;
use vip_review::synth::{self, SynthConfig};

#[derive(clap::Parser)]
struct Args {
    /// Clips in the archive.
    #[arg(long, default_value_t = 20)]
    clips: usize,
    /// Length of each clip.
    #[arg(long, default_value_t = 8.0)]
    seconds: f64,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

/// Reviews `archive` into `out` with `more` flags; the wall time, and the sum of the videos'
/// own review times from review.json.
fn review(archive: &Path, out: &Path, home: &Path, more: &[&str]) -> (f64, f64) {
    let t0 = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_vip-review"))
        .arg(archive)
        .args(["--out", out.to_str().unwrap(), "-q"])
        .args(more)
        .env("XDG_DATA_HOME", home)
        .output()
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("review.json")).unwrap()).unwrap();
    let own: f64 = summary["inputs"].as_array().unwrap().iter().map(|i| i["seconds"].as_f64().unwrap_or(0.0)).sum();
    (wall, own)
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    for k in 0..args.clips {
        let cfg = SynthConfig { seconds: args.seconds, seed: 100 + k as u64, objects: 3, ..SynthConfig::default() };
        let d = archive.join(format!("dive{k:03}"));
        synth::run(&cfg, &d, &Progress::hidden()).unwrap();
        // The video alone (the masks are images beside it, which the archive leaves out).
        let _ = std::fs::remove_dir_all(d.join("masks"));
    }
    let n = args.clips as f64;
    println!("archive: {} clips of {:.0} s, 640x480 25 fps, reviewed with the defaults", args.clips, args.seconds);
    let (one, own1) =
        review(&archive, &dir.path().join("r1"), dir.path(), &["--knowledge", dir.path().join("k1.sqlite").to_str().unwrap()]);
    println!("1 job:  {one:.1} s ({:.2} s a video)", one / n);
    let (two, _) = review(
        &archive,
        &dir.path().join("r2"),
        dir.path(),
        &["--jobs", "2", "--knowledge", dir.path().join("k2.sqlite").to_str().unwrap()],
    );
    println!("2 jobs: {two:.1} s ({:.2} s a video); ratio one/two {:.2}", two / n, one / two);
    let same = ["frames.csv", "detections.csv", "tracks.csv", "objects.csv"]
        .iter()
        .all(|f| std::fs::read(dir.path().join("r1").join(f)).unwrap() == std::fs::read(dir.path().join("r2").join(f)).unwrap());
    println!("reports of 1 and 2 jobs identical: {same}");
    let overhead = (one - own1) / n;
    println!(
        "archive use a video (1 job; the process's start and model load included): {overhead:.2} s = {:.1} % of its review ({:.2} s)",
        100.0 * overhead / (own1 / n),
        own1 / n
    );
    let (again, _) = review(&archive, &dir.path().join("r1"), dir.path(), &["--knowledge", dir.path().join("k1.sqlite").to_str().unwrap()]);
    println!("the same command over the finished archive: {again:.2} s, every video skipped ({:.1} ms a video)", 1000.0 * again / n);
}
