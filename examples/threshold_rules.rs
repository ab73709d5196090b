//! Compares unsupervised threshold rules (development aid): each synth folder is scored with
//! the threshold a rule picks from that folder's own maps, as the review picks one.
//!
//! `cargo run --release --example threshold_rules -- MODEL DIR…`
use vip_review::novelty::eval::EvalSet;
use vip_review::novelty::infer::Detector;
use vip_review::novelty::mask::Map;
use vip_review::novelty::threshold::{quantile, unsupervised_threshold};
use vip_review::progress::Progress;

fn pooled(maps: &[Map], q: f64) -> f32 {
    let all: Vec<f32> = maps.iter().flat_map(|m| m.data.iter().copied()).collect();
    quantile(&all, q)
}

fn per_frame(maps: &[Map], q: f64, over: f64) -> f32 {
    let v: Vec<f32> = maps.iter().map(|m| quantile(&m.data, q)).collect();
    quantile(&v, over)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let det = Detector::load(std::path::Path::new(&args[0])).unwrap();
    let dirs: Vec<std::path::PathBuf> = args[1..].iter().map(Into::into).collect();
    let progress = Progress::new(None, "eval", "frames", true);
    let mut set = EvalSet::build(&det, &dirs, true, &progress).unwrap();
    type Rule = Box<dyn Fn(&[Map]) -> f32>;
    let rules: Vec<(&str, Rule)> = vec![
        ("shipped: median frame q99.9 x1.5", Box::new(|m: &[Map]| unsupervised_threshold(m).0)),
        ("median frame q99.9 x1.0", Box::new(|m: &[Map]| per_frame(m, 0.999, 0.5))),
        ("median frame q99 x1.5", Box::new(|m: &[Map]| 1.5 * per_frame(m, 0.99, 0.5))),
        ("median frame q99 x2", Box::new(|m: &[Map]| 2.0 * per_frame(m, 0.99, 0.5))),
        ("q25 of frames q99.9 x1.5", Box::new(|m: &[Map]| 1.5 * per_frame(m, 0.999, 0.25))),
        ("pooled q99 x1.5", Box::new(|m: &[Map]| 1.5 * pooled(m, 0.99))),
        ("pooled q99 x2", Box::new(|m: &[Map]| 2.0 * pooled(m, 0.99))),
        ("pooled q99 x3", Box::new(|m: &[Map]| 3.0 * pooled(m, 0.99))),
        ("pooled q99.5 x1.5", Box::new(|m: &[Map]| 1.5 * pooled(m, 0.995))),
        ("pooled q99.9 x1", Box::new(|m: &[Map]| pooled(m, 0.999))),
        ("pooled q95 x3", Box::new(|m: &[Map]| 3.0 * pooled(m, 0.95))),
        ("pooled q95 x4", Box::new(|m: &[Map]| 4.0 * pooled(m, 0.95))),
    ];
    println!("{:<36} {:>16} {:>15} {:>7} {:>7} {:>7}", "rule", "thresholds", "dice(objects)", "FPR", "FNR", "recall");
    for (name, rule) in &rules {
        let ts = set.set_own_thresholds(rule);
        let r = set.evaluate_own(&det.settings.mask);
        let ts: Vec<String> = ts.iter().map(|t| format!("{t:.1}")).collect();
        println!("{:<36} {:>16} {:>8.3} ± {:.3} {:>6.1}% {:>6.1}% {:>4}/{}", name, ts.join(" "), r.dice_mean, r.dice_sd, 100.0 * r.false_positive_rate, 100.0 * r.false_negative_rate, r.objects_detected, r.objects);
    }
}
