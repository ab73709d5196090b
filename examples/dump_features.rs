//! Development aid: the review's crop features of every truth object of some synth folders, as
//! CSV on stdout (dive, object key, class, crop index, then the features), for looking at the
//! feature space outside the tool. `cargo run --release --example dump_features -- DIRS…`
use vip_review::judge::features::features;
use vip_review::lab::classifier_eval::CropSet;

/// The review's crop features of every truth object, as CSV on stdout.
#[derive(clap::Parser)]
struct Args {
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<std::path::PathBuf>,
}

fn main() {
    let dirs = <Args as clap::Parser>::parse().dirs;
    let set = CropSet::collect(&dirs, 5.0, 20).expect("crops");
    for o in &set.objects {
        for (i, c) in o.crops.iter().enumerate() {
            let f = features(c);
            let cols: Vec<String> = f.iter().map(|v| format!("{v:.6}")).collect();
            println!("{},{},{},{},{}", o.key / 10_000, o.key, set.classes[o.class], i, cols.join(","));
        }
    }
}
