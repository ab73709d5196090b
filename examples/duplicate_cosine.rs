//! Development aid: how the duplicate check's cosine separates objects of one class from
//! objects of different classes, on synth folders given as arguments (5 fps, 20 crops an object).
use vip_review::judge::features::features;
use vip_review::judge::knowledge::added_features;
use vip_review::lab::classifier_eval::CropSet;

/// How the duplicate check's cosine separates objects of one class from others.
#[derive(clap::Parser)]
struct Args {
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<std::path::PathBuf>,
}

fn main() {
    let dirs = <Args as clap::Parser>::parse().dirs;
    let set = CropSet::collect(&dirs, 5.0, 20).expect("crops");
    let added: Vec<(usize, Vec<Vec<f64>>)> =
        set.objects.iter().map(|o| (o.class, o.crops.iter().map(|c| added_features(c, &features(c))).collect())).collect();
    let dims = added[0].1[0].len();
    let all: Vec<&Vec<f64>> = added.iter().flat_map(|(_, v)| v.iter()).collect();
    let n = all.len() as f64;
    let sd: Vec<f64> = (0..dims)
        .map(|d| {
            let m = all.iter().map(|v| v[d]).sum::<f64>() / n;
            (all.iter().map(|v| (v[d] - m).powi(2)).sum::<f64>() / n).sqrt().max(1e-6)
        })
        .collect();
    // Centred and scaled over all objects, as the review's check does.
    let gm: Vec<f64> = (0..dims).map(|d| all.iter().map(|v| v[d]).sum::<f64>() / n).collect();
    let mean = |vs: &[Vec<f64>]| -> Vec<f64> {
        (0..dims).map(|d| vs.iter().map(|v| (v[d] - gm[d]) / sd[d]).sum::<f64>() / vs.len() as f64).collect()
    };
    let means: Vec<(usize, Vec<f64>)> = added.iter().map(|(c, v)| (*c, mean(v))).collect();
    let cos = |a: &[f64], b: &[f64]| {
        let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        dot / (a.iter().map(|x| x * x).sum::<f64>().sqrt() * b.iter().map(|x| x * x).sum::<f64>().sqrt()).max(1e-12)
    };
    let (mut same, mut diff) = (Vec::new(), Vec::new());
    for i in 0..means.len() {
        for j in i + 1..means.len() {
            let c = cos(&means[i].1, &means[j].1);
            if means[i].0 == means[j].0 {
                same.push(c)
            } else {
                diff.push(c)
            }
        }
    }
    for t in [0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95] {
        let s = same.iter().filter(|&&c| c >= t).count() as f64 / same.len() as f64;
        let d = diff.iter().filter(|&&c| c >= t).count() as f64 / diff.len() as f64;
        println!(
            "cosine >= {t}: same class {:.1}% of {} pairs, different classes {:.2}% of {} pairs",
            100.0 * s,
            same.len(),
            100.0 * d,
            diff.len()
        );
    }
}
