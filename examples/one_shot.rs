//! Development aid: how well the review's crop features can tell "another individual of a kind
//! the library holds" from "a kind it does not hold" when each library class is one
//! individual — the question the known/new decision faces early in a series — whatever the
//! classifier and stop rule do with them.
//!
//! Each trial draws a query object and a library of K kinds, one individual each, taken from
//! other folders than the query's; half the trials hold the query's kind (known), half do not
//! (new). The query's first 5 crops are averaged (standardised features) and scored by the
//! distance to the nearest library individual's mean. Prints the score's AUROC for known against
//! new, the best balanced accuracy any distance threshold reaches (an upper bound for a rule
//! that thresholds this evidence), and how often the nearest individual is of the right kind on
//! known trials.
//!
//! The features are the review's ([`object_features`]: appearance and box size), the size's two
//! numbers weighted by `--size W` (default [`SIZE_WEIGHT`], the classifier's; 0 leaves them
//! out, appearance alone).
//!
//! `cargo run --release --example one_shot -- [--k K] [--trials N] [--dims A..B,…] [--size W] DIRS…`
use vip_review::judge::features::{object_features, FEATURES, SIZE_WEIGHT};
use vip_review::lab::classifier_eval::CropSet;
use vip_review::rng::Rng;

/// How much one crop of an individual tells of others of its kind.
#[derive(clap::Parser)]
struct Args {
    /// Neighbours.
    #[arg(long, default_value_t = 5)]
    k: usize,
    #[arg(long, default_value_t = 4000)]
    trials: usize,
    /// Only these features, `A..B,C..D` (to see which groups carry a kind).
    #[arg(long)]
    dims: Option<String>,
    /// The weight of the box size's two numbers (0: left out).
    #[arg(long, default_value_t = SIZE_WEIGHT)]
    size: f64,
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<std::path::PathBuf>,
}

fn main() {
    let Args { k, trials, dims, size: size_w, dirs } = <Args as clap::Parser>::parse();
    let keep: Option<Vec<usize>> = dims.map(|v| {
        v.split(',')
            .flat_map(|r| {
                let (a, b) = r.split_once("..").expect("ranges A..B");
                a.parse::<usize>().expect("a number")..b.parse::<usize>().expect("a number")
            })
            .collect()
    });
    let set = CropSet::collect(&dirs, 5.0, 20).expect("crops");

    // Per object: its folder, kind and features (standardised over every crop of the set).
    // Appearance dimensions kept (`--dims`), then the two size numbers unless weighted 0.
    let select = |f: Vec<f64>| -> Vec<f64> {
        let mut out: Vec<f64> = match &keep {
            Some(k) => k.iter().map(|&d| f[d]).collect(),
            None => f[..FEATURES].to_vec(),
        };
        if size_w > 0.0 {
            out.extend_from_slice(&f[FEATURES..]);
        }
        out
    };
    let feats: Vec<Vec<Vec<f64>>> =
        set.objects.iter().map(|o| o.crops.iter().zip(&o.sizes).map(|(c, &size)| select(object_features(c, size))).collect()).collect();
    let all: Vec<&Vec<f64>> = feats.iter().flatten().collect();
    let dims = all[0].len();
    let n = all.len() as f64;
    let mean: Vec<f64> = (0..dims).map(|d| all.iter().map(|v| v[d]).sum::<f64>() / n).collect();
    let mut sd: Vec<f64> = (0..dims).map(|d| (all.iter().map(|v| (v[d] - mean[d]).powi(2)).sum::<f64>() / n).sqrt().max(1e-6)).collect();
    if size_w > 0.0 {
        // As the classifier weighs them: a standardised size number counts `size_w` times.
        for s in &mut sd[dims - 2..] {
            *s /= size_w;
        }
    }
    let centre = |vs: &[Vec<f64>]| -> Vec<f64> {
        (0..dims).map(|d| vs.iter().map(|v| (v[d] - mean[d]) / sd[d]).sum::<f64>() / vs.len() as f64).collect()
    };
    let objects: Vec<(u64, usize, Vec<f64>, Vec<f64>)> = set
        .objects
        .iter()
        .zip(&feats)
        .filter(|(_, f)| !f.is_empty())
        .map(|(o, f)| (o.key / 10_000, o.class, centre(&f[..f.len().min(5)]), centre(f)))
        .collect();
    let kinds = set.classes.len();
    assert!(kinds > k, "needs more than K = {k} kinds, the folders hold {kinds}");

    let mut rng = Rng::new(1);
    let (mut scores, mut nearest_right, mut known_trials) = (Vec::new(), 0usize, 0usize);
    while scores.len() < trials {
        let q = rng.below(objects.len());
        let (qd, qc) = (objects[q].0, objects[q].1);
        let known = rng.chance(0.5);
        let mut lib_kinds: Vec<usize> = (0..kinds).filter(|&c| c != qc).collect();
        for i in 0..lib_kinds.len() {
            let j = i + rng.below(lib_kinds.len() - i);
            lib_kinds.swap(i, j);
        }
        lib_kinds.truncate(if known { k - 1 } else { k });
        if known {
            lib_kinds.push(qc);
        }
        let mut lib = Vec::new();
        for &c in &lib_kinds {
            let cands: Vec<usize> = (0..objects.len()).filter(|&i| i != q && objects[i].1 == c && objects[i].0 != qd).collect();
            if cands.is_empty() {
                break;
            }
            lib.push(cands[rng.below(cands.len())]);
        }
        if lib.len() < lib_kinds.len() {
            continue;
        }
        let dist = |i: usize| objects[q].2.iter().zip(&objects[i].3).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        let best = lib.iter().copied().min_by(|&a, &b| dist(a).total_cmp(&dist(b))).expect("a library");
        if known {
            known_trials += 1;
            nearest_right += (objects[best].1 == qc) as usize;
        }
        scores.push((-dist(best), known));
    }

    // AUROC (rank statistic) and the best balanced accuracy over thresholds.
    scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    let pos = scores.iter().filter(|s| s.1).count() as f64;
    let neg = scores.len() as f64 - pos;
    let (mut rank_sum, mut below_neg, mut below_pos, mut best_bacc) = (0.0, 0.0, 0.0, 0.0f64);
    for (i, s) in scores.iter().enumerate() {
        if s.1 {
            rank_sum += (i + 1) as f64;
            below_pos += 1.0;
        } else {
            below_neg += 1.0;
        }
        // Threshold above this score: known if the score is higher.
        best_bacc = best_bacc.max(0.5 * (below_neg / neg + (pos - below_pos) / pos));
    }
    let auroc = (rank_sum - pos * (pos + 1.0) / 2.0) / (pos * neg);
    println!(
        "{} objects of {kinds} kinds in {} folders; {trials} trials, libraries of {k} kinds, one individual each",
        objects.len(),
        dirs.len()
    );
    println!("known/new AUROC of the nearest-individual distance: {auroc:.3}");
    println!("best balanced accuracy of a distance threshold: {:.1} %", 100.0 * best_bacc);
    println!("nearest individual of the right kind on known trials: {:.1} %", 100.0 * nearest_right as f64 / known_trials as f64);
}
