//! Times the review's preparation of one input with a model that keeps the percentile rule:
//! frames spread over it (seeking), the overlay, and the baseline and threshold.
//! `cargo run --release --example prepare_time -- VIDEO [MODEL]`
use std::path::PathBuf;
use std::time::Instant;

use vip_review::ingest::{self, IngestOptions};
use vip_review::novelty::infer::{Detector, OVERLAY_SAMPLE_FRAMES};

/// Times the review's preparation of one input.
#[derive(clap::Parser)]
struct Args {
    video: PathBuf,
    /// A model that keeps the percentile rule (default: the shipped one).
    model: Option<PathBuf>,
}

fn main() {
    let Args { video, model } = <Args as clap::Parser>::parse();
    let mut det = match model {
        Some(m) => Detector::load(&m).expect("model"),
        None => Detector::shipped().expect("shipped"),
    };
    for threads in [0usize, 1] {
        let opts = IngestOptions { threads, ..IngestOptions::default() };
        let t = Instant::now();
        let spread = ingest::spread_frames(&video, OVERLAY_SAMPLE_FRAMES, &opts, false).expect("frames");
        let read = t.elapsed().as_secs_f64();
        let t = Instant::now();
        det.learn_overlay(&spread);
        let overlay = t.elapsed().as_secs_f64();
        let t = Instant::now();
        vip_review::novelty::selffit::learn_baseline_and_threshold(&mut det, &spread).expect("threshold");
        let thr = t.elapsed().as_secs_f64();
        println!(
            "threads {threads}: {} frames read in {read:.3} s, overlay {overlay:.3} s, baseline and threshold {thr:.3} s",
            spread.len()
        );
    }
}
