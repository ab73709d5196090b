//! An archive of synthetic clips (20 by default, 640×480 25 fps, 8 s each, as `archive`'s)
//! reviewed by workers through PostgreSQL (a throwaway cluster of Debian's `postgresql`, as the
//! tests start): one worker, then two on a fresh database (ratio printed), and what the queue
//! adds to each video — claiming, waiting for the archive's lock, bringing the class library up
//! to date, copying the result, committing — against its review, as each worker reports it.
//!
//! Run: `cargo bench --bench workers` (`-- --clips 30 --seconds 12` for another archive).

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::{Command, Output};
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

fn vip(args: &[&str], cache: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vip-review"));
    c.args(args).env("XDG_CACHE_HOME", cache);
    c
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// The queue's overhead and the review time a worker's last line reports.
fn overhead(text: &str) -> (f64, f64) {
    let line = text.lines().find(|l| l.contains("queue overhead")).expect("the worker's summary");
    let after = line.split("queue overhead ").nth(1).unwrap();
    let queue: f64 = after.split(" s").next().unwrap().parse().unwrap();
    let review: f64 = after.split("against ").nth(1).unwrap().split(" s").next().unwrap().parse().unwrap();
    (queue, review)
}

/// Runs `workers` worker processes over a fresh database holding `archive`: wall time, queue
/// overhead and review time summed over the workers.
fn run(archive: &Path, cache: &Path, workers: usize) -> (f64, f64, f64) {
    let pg = common::PgCluster::start();
    let url = pg.url();
    ok(vip(&["enqueue", "--db", &url, archive.to_str().unwrap()], cache).output().unwrap());
    let t0 = Instant::now();
    let children: Vec<_> =
        (0..workers).map(|_| vip(&["worker", "--db", &url, "-q"], cache).stdout(std::process::Stdio::piped()).spawn().unwrap()).collect();
    let outputs: Vec<String> = children.into_iter().map(|c| ok(c.wait_with_output().unwrap())).collect();
    let wall = t0.elapsed().as_secs_f64();
    assert_eq!(pg.psql("SELECT count(*) FROM queue WHERE state = 'done'").trim(), archive_len(archive).to_string());
    let (q, r) = outputs.iter().map(|o| overhead(o)).fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    (wall, q, r)
}

fn archive_len(archive: &Path) -> usize {
    std::fs::read_dir(archive).unwrap().count()
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    for k in 0..args.clips {
        let cfg = SynthConfig { seconds: args.seconds, seed: 100 + k as u64, objects: 3, ..SynthConfig::default() };
        let d = dir.path().join(format!("synth{k:03}"));
        synth::run(&cfg, &d, &Progress::hidden()).unwrap();
        std::fs::create_dir_all(&archive).unwrap();
        std::fs::rename(d.join("video.mp4"), archive.join(format!("dive{k:03}.mp4"))).unwrap();
    }
    let cache = dir.path().join("cache");
    println!("archive: {} clips of {:.0} s, 640x480 25 fps, reviewed by workers with the defaults", args.clips, args.seconds);
    let (one, q1, r1) = run(&archive, &cache, 1);
    println!(
        "1 worker:  {one:.1} s; queue {q1:.2} s against {r1:.1} s reviewing: {:.2} s a video, {:.2} % of its review",
        q1 / args.clips as f64,
        100.0 * q1 / r1
    );
    let (two, q2, r2) = run(&archive, &cache, 2);
    println!(
        "2 workers: {two:.1} s; queue {q2:.2} s against {r2:.1} s reviewing: {:.2} s a video, {:.2} % of its review",
        q2 / args.clips as f64,
        100.0 * q2 / r2
    );
    println!("ratio (1 worker / 2 workers): {:.2}", one / two);
}
