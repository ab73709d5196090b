//! Development aid: how rare each pixel's colour is within its own video, as a novelty map
//! beside (or combined with) the autoencoder's difference. Colour is taken relative to the
//! pixel's surroundings (each channel over its box-blurred frame), so the water's cast and
//! the lamps' falloff cancel; a 3-D histogram of those relative colours over the video's
//! analysed frames gives each pixel's rarity −ln p.
//!
//! `cargo run --release --example colour_rarity -- MODEL DIR…`; settings by environment:
//! `MIX` (< 0: the rarity alone; else the detector's map + MIX × this rarity), `RADIUS`,
//! `SCALE`, `SMOOTH`, `LIGHT` (weight of the lightness axis); `ZQ` > 0 scales each position's
//! map by how much it usually varies (its ZQ quantile over the video's frames; `ZC` the floor as
//! a fraction of the median position's); `FACTOR` multiplies the percentile rule's thresholds.
use std::path::PathBuf;

use vip_review::ingest::{self, IngestOptions, Sampling};
use vip_review::lab::detector_eval::{EvalSet, SWEEP};
use vip_review::novelty::infer::Detector;
use vip_review::novelty::mask::{box_blur, Map};
use vip_review::novelty::threshold::unsupervised_threshold;
use vip_review::progress::Progress;
use vip_review::synth::truth::Truth;

const BINS: usize = 32;
const RANGE: f32 = 1.0; // relative log-colour in [-RANGE, RANGE]

fn env(name: &str, default: f32) -> f32 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Relative log colour (lightness, two chroma axes) of every pixel, binned.
fn bins_of(rgb: &[u8], w: usize, h: usize, radius: usize, light: f32) -> Vec<u32> {
    let mut ch = Vec::new();
    for c in 0..3 {
        let m = Map { width: w, height: h, data: (0..w * h).map(|i| rgb[i * 3 + c] as f32).collect() };
        let b = box_blur(&m, radius);
        ch.push((m, b));
    }
    let q = |v: f32| (((v + RANGE) / (2.0 * RANGE) * BINS as f32) as isize).clamp(0, BINS as isize - 1) as usize;
    (0..w * h)
        .map(|i| {
            let r: Vec<f32> = ch.iter().map(|(m, b)| ((m.data[i] + 4.0) / (b.data[i] + 4.0)).ln()).collect();
            let l = light * (r[0] + r[1] + r[2]) / 3.0;
            let u = r[0] - r[1];
            let v = r[2] - r[1];
            (q(l) * BINS * BINS + q(u) * BINS + q(v)) as u32
        })
        .collect()
}

/// How rare each pixel's colour is within its own video (settings by environment, see above).
#[derive(clap::Parser)]
struct Args {
    /// The detector.
    model: PathBuf,
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let mut det = Detector::load(&args.model)?;
    let dirs = args.dirs;
    let (w, h) = (det.config().width, det.config().height);
    let radius = env("RADIUS", 12.0) as usize;
    let scale = env("SCALE", 12.0);
    let mix = env("MIX", -1.0); // < 0: rarity alone; else AE map + MIX × rarity
    let smooth = env("SMOOTH", 2.0) as usize;
    let light = env("LIGHT", 1.0);
    let progress = Progress::new(None, "eval", "frames", true);
    let mut set = EvalSet::build(&mut det, &dirs, true, &progress)?;
    // Rarity maps, per folder.
    let mut rarity: std::collections::HashMap<(usize, u64), Map> = Default::default();
    for (k, dir) in dirs.iter().enumerate() {
        let truth = Truth::load(&dir.join("truth.json")).map_err(anyhow::Error::msg)?;
        let opts = IngestOptions { sampling: Sampling::Every(truth.mask_every), size: Some((w as u32, h as u32)), ..Default::default() };
        let mut src = ingest::open(&dir.join("video.mp4"), &opts)?;
        let mut frames = Vec::new();
        while let Some(f) = src.next_frame()? {
            frames.push((f.index, bins_of(&f.rgb, w, h, radius, light)));
        }
        let mut hist = vec![0u64; BINS * BINS * BINS];
        for (_, b) in &frames {
            for &x in b {
                hist[x as usize] += 1;
            }
        }
        let total = hist.iter().sum::<u64>() as f32;
        for (index, b) in frames {
            let m = Map {
                width: w,
                height: h,
                data: b
                    .iter()
                    .map(|&x| (-((hist[x as usize] as f32 + 1.0) / total).ln() * scale - 6.0 * scale).clamp(0.0, 255.0))
                    .collect(),
            };
            rarity.insert((k, index), box_blur(&m, smooth));
        }
    }
    let ae_auroc = set.pixel_auroc();
    for (k, index, map) in set.maps_mut() {
        let r = &rarity[&(k, index)];
        if mix < 0.0 {
            map.data.copy_from_slice(&r.data);
        } else {
            for (a, &b) in map.data.iter_mut().zip(&r.data) {
                *a = (*a + mix * b).min(255.0);
            }
        }
    }
    // Development: each position's map scaled by how much it usually varies (ZQ: the quantile
    // over time taken as that spread; ZC: the floor, as a fraction of the median spread).
    let zq = env("ZQ", 0.0);
    if zq > 0.0 {
        let zc = env("ZC", 0.5);
        for k in 0..dirs.len() {
            let maps: Vec<Map> = set.maps_mut().filter(|(d, _, _)| *d == k).map(|(_, _, m)| m.clone()).collect();
            let spread = vip_review::novelty::threshold::quantile_over_time(&maps, zq as f64);
            let global = vip_review::novelty::threshold::quantile(&spread, 0.5).max(1.0);
            for (_, _, m) in set.maps_mut().filter(|(d, _, _)| *d == k) {
                for (v, &sp) in m.data.iter_mut().zip(&spread) {
                    *v = (*v * (global * (1.0 + zc)) / (sp + zc * global)).min(255.0);
                }
            }
        }
    }
    println!("pixel AUROC: autoencoder {ae_auroc:.3}, now {:.3} (mix {mix}, radius {radius}, scale {scale})", set.pixel_auroc());
    let factor = env("FACTOR", 1.0);
    let ts = set.set_own_thresholds(|maps| unsupervised_threshold(maps).0 * factor);
    let base = det.settings.mask.clone();
    let r = set.evaluate_own(&base);
    println!(
        "own thresholds {ts:?}: dice {:.3} ± {:.3}, FPR {:.1} %, FNR {:.1} %, recall {}/{}",
        r.dice_mean,
        r.dice_sd,
        100.0 * r.false_positive_rate,
        100.0 * r.false_negative_rate,
        r.objects_detected,
        r.objects
    );
    for r in set.sweep(&base, SWEEP).iter().take(4) {
        println!(
            "swept {:>4.0}: dice {:.3} ± {:.3}, FPR {:.1} %, FNR {:.1} %, recall {}/{}",
            r.threshold,
            r.dice_mean,
            r.dice_sd,
            100.0 * r.false_positive_rate,
            100.0 * r.false_negative_rate,
            r.objects_detected,
            r.objects
        );
    }
    Ok(())
}
