//! Compares unsupervised threshold rules (development aid): each synth folder is scored with
//! the threshold a rule picks from that folder's own maps, as the review picks one.
//!
//! `cargo run --release --example threshold_rules -- MODEL DIR…`; with `STATS=1`, the ratio of
//! the truth's normal level (the 99.9th percentile of the pixels away from objects, median over
//! frames) to each candidate estimate, per folder, and its spread.
use vip_review::lab::detector_eval::EvalSet;
use vip_review::novelty::infer::Detector;
use vip_review::novelty::mask::Map;
use vip_review::novelty::threshold::{quantile, quantile_over_time, unsupervised_threshold};
use vip_review::progress::Progress;

fn pooled(maps: &[Map], q: f64) -> f32 {
    let all: Vec<f32> = maps.iter().flat_map(|m| m.data.iter().copied()).collect();
    quantile(&all, q)
}

fn per_frame(maps: &[Map], q: f64, over: f64) -> f32 {
    let v: Vec<f32> = maps.iter().map(|m| quantile(&m.data, q)).collect();
    quantile(&v, over)
}

/// Per frame: the `cell_q` quantile of each cell of a `g`×`g` grid, then the `over_cells`
/// quantile of those; the `over_frames` quantile over frames.
fn cells(maps: &[Map], g: usize, cell_q: f64, over_cells: f64, over_frames: f64) -> f32 {
    let v: Vec<f32> = maps
        .iter()
        .map(|m| {
            let mut cq = Vec::with_capacity(g * g);
            for cy in 0..g {
                for cx in 0..g {
                    let (x0, x1) = (cx * m.width / g, (cx + 1) * m.width / g);
                    let (y0, y1) = (cy * m.height / g, (cy + 1) * m.height / g);
                    let mut c = Vec::with_capacity((x1 - x0) * (y1 - y0));
                    for y in y0..y1 {
                        c.extend_from_slice(&m.data[y * m.width + x0..y * m.width + x1]);
                    }
                    cq.push(quantile(&c, cell_q));
                }
            }
            quantile(&cq, over_cells)
        })
        .collect();
    quantile(&v, over_frames)
}

/// Per position, the `qt` quantile over frames (the review's own helper); then the `qs`
/// quantile of that map.
fn temporal(maps: &[Map], qt: f64, qs: f64) -> f32 {
    quantile(&quantile_over_time(maps, qt), qs)
}

type Stat = Box<dyn Fn(&[Map]) -> f32>;

fn stats() -> Vec<(&'static str, Stat)> {
    vec![
        ("mf q99.9", Box::new(|m: &[Map]| per_frame(m, 0.999, 0.5))),
        ("pooled q95", Box::new(|m: &[Map]| pooled(m, 0.95))),
        ("t80 s99.9", Box::new(|m: &[Map]| temporal(m, 0.8, 0.999))),
        ("t85 s99.9", Box::new(|m: &[Map]| temporal(m, 0.85, 0.999))),
        ("t90 s99.9", Box::new(|m: &[Map]| temporal(m, 0.9, 0.999))),
        ("t90 s99.5", Box::new(|m: &[Map]| temporal(m, 0.9, 0.995))),
        ("t90 s99.99", Box::new(|m: &[Map]| temporal(m, 0.9, 0.9999))),
        ("t95 s99.9", Box::new(|m: &[Map]| temporal(m, 0.95, 0.999))),
        ("cells8 max c75", Box::new(|m: &[Map]| cells(m, 8, 1.0, 0.75, 0.5))),
        ("t90s99.9*pq95", Box::new(|m: &[Map]| (temporal(m, 0.9, 0.999) * 2.3 * pooled(m, 0.95)).sqrt())),
    ]
}

/// For each folder, the truth's normal level and the ratio of it to each statistic.
fn stats_table(set: &mut EvalSet, dirs: &[std::path::PathBuf]) {
    let normal: Vec<f32> =
        set.normal_pixels(3).iter().map(|frames| quantile(&frames.iter().map(|v| quantile(v, 0.999)).collect::<Vec<_>>(), 0.5)).collect();
    let st = stats();
    let mut ratios = vec![Vec::new(); st.len()];
    print!("{:<28} {:>7}", "folder", "normal");
    for (n, _) in &st {
        print!(" {:>9}", n);
    }
    println!();
    let values: Vec<Vec<f32>> = st.iter().map(|(_, f)| set.set_own_thresholds(|m| f(m))).collect();
    for (k, dir) in dirs.iter().enumerate() {
        print!("{:<28} {:>7.2}", dir.display().to_string(), normal[k]);
        for (j, v) in values.iter().enumerate() {
            let r = normal[k] / v[k];
            ratios[j].push(r as f64);
            print!(" {:>9.3}", r);
        }
        println!();
    }
    print!("{:<28} {:>7}", "ratio: cv %", "");
    for r in &ratios {
        let m = r.iter().sum::<f64>() / r.len() as f64;
        let sd = (r.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (r.len() - 1).max(1) as f64).sqrt();
        print!(" {:>9.1}", 100.0 * sd / m);
    }
    println!();
    print!("{:<28} {:>7}", "ratio: mean", "");
    for r in &ratios {
        print!(" {:>9.3}", r.iter().sum::<f64>() / r.len() as f64);
    }
    println!();
}

/// Unsupervised threshold rules compared on synth folders.
#[derive(clap::Parser)]
struct Args {
    model: std::path::PathBuf,
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<std::path::PathBuf>,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let mut det = Detector::load(&args.model).unwrap();
    let dirs = args.dirs;
    let progress = Progress::new(None, "eval", "frames", true);
    let mut set = EvalSet::build(&mut det, &dirs, true, &progress).unwrap();
    if std::env::var("STATS").is_ok() {
        stats_table(&mut set, &dirs);
        return;
    }
    type Rule = Box<dyn Fn(&[Map]) -> f32>;
    let rules: Vec<(&str, Rule)> = vec![
        ("first: median frame q99.9 x1.5", Box::new(|m: &[Map]| 1.5 * per_frame(m, 0.999, 0.5))),
        ("review: min(t90s99.9,mf q99.9) x1.75", Box::new(|m: &[Map]| unsupervised_threshold(m).0)),
        ("min(t90 s99.9, mf q99.9) x2", Box::new(|m: &[Map]| 2.0 * temporal(m, 0.9, 0.999).min(per_frame(m, 0.999, 0.5)))),
    ];
    // What the rules should find: the normal pixels' own level (truth-masked).
    for (k, frames) in set.normal_pixels(3).iter().enumerate() {
        let per: Vec<f32> = frames.iter().map(|v| quantile(v, 0.999)).collect();
        let all: Vec<f32> = frames.iter().flatten().copied().collect();
        let n_all: usize = frames.len() * det.config().width * det.config().height;
        println!(
            "{}: truth-normal median frame q99.9 {:.1} (x1.5 {:.1}); pooled normal q50 {:.2} q90 {:.2} q95 {:.2} q99 {:.2} q99.9 {:.2}; object+margin fraction {:.1}%",
            dirs[k].display(), quantile(&per, 0.5), 1.5 * quantile(&per, 0.5), quantile(&all, 0.5), quantile(&all, 0.9), quantile(&all, 0.95), quantile(&all, 0.99), quantile(&all, 0.999),
            100.0 * (1.0 - all.len() as f64 / n_all as f64)
        );
    }
    println!("{:<36} {:>16} {:>15} {:>7} {:>7} {:>7}", "rule", "thresholds", "dice(objects)", "FPR", "FNR", "recall");
    for (name, rule) in &rules {
        let ts = set.set_own_thresholds(rule);
        let r = set.evaluate_own(&det.settings.mask);
        let ts: Vec<String> = ts.iter().map(|t| format!("{t:.1}")).collect();
        println!(
            "{:<36} {:>16} {:>8.3} ± {:.3} {:>6.1}% {:>6.1}% {:>4}/{}",
            name,
            ts.join(" "),
            r.dice_mean,
            r.dice_sd,
            100.0 * r.false_positive_rate,
            100.0 * r.false_negative_rate,
            r.objects_detected,
            r.objects
        );
    }
}
