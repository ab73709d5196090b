//! Development aid: time and peak memory of a full training of the one-vs-rest classifier
//! on a library of K synthetic classes (24 crops of 71 numbers each, three objects a class),
//! for `MAX_NEGATIVES` in `src/judge/svm.rs`, and the time to judge one crop (the review judges
//! every crop of every object it looks at). Run under `/usr/bin/time -f "%M KB %e s"`.
//!
//! `cargo run --release --example svm_memory -- K`
use vip_review::judge::svm::{Classifier, Sample, SvmSettings};

/// Time and peak memory of a full training on K synthetic classes.
#[derive(clap::Parser)]
struct Args {
    /// Classes (K).
    classes: usize,
}

fn main() {
    let classes = <Args as clap::Parser>::parse().classes;
    let mut rng = vip_review::rng::Rng::new(1);
    let mut samples = Vec::new();
    for k in 0..classes {
        let centre: Vec<f64> = (0..71).map(|_| rng.range(-1.0, 1.0)).collect();
        for g in 0..3u64 {
            for _ in 0..8 {
                let x = centre.iter().map(|c| c + rng.range(-1.0, 1.0)).collect();
                samples.push(Sample { x, class: k, group: k as u64 * 10 + g });
            }
        }
    }
    let names: Vec<String> = (0..classes).map(|k| format!("c{k}")).collect();
    let t = std::time::Instant::now();
    let clf = Classifier::train(&names, &samples, SvmSettings::default()).expect("training");
    println!(
        "{classes} classes, {} samples: trained in {:.1} s, {} support vectors ({} distinct)",
        samples.len(),
        t.elapsed().as_secs_f64(),
        clf.support_vectors(),
        clf.pooled_rows()
    );
    let hwm =
        std::fs::read_to_string("/proc/self/status").unwrap_or_default().lines().find(|l| l.starts_with("VmHWM")).unwrap_or("").to_string();
    println!("after training: {hwm}");
    let t = std::time::Instant::now();
    let n = 200;
    let mut sure = 0.0;
    for s in samples.iter().step_by(samples.len().div_ceil(n)).take(n) {
        sure += clf.judge(&s.x).confidence;
    }
    println!("judging a crop: {:.2} ms (mean confidence {:.2})", t.elapsed().as_secs_f64() * 1000.0 / n as f64, sure / n as f64);
}
