//! Per synth folder, each object's contrast in its masked frames (the mean absolute RGB change
//! it makes to the pixels it covers outside the overlay, from the frame rendered with and
//! without its objects; see `eval-detector --min-contrast`): how faded the water leaves it.
//!
//! `cargo run --release --example object_contrast -- DIR…`

use std::path::Path;

use vip_review::lab::detector_eval::{contrasts_of, MIN_VISIBLE_PX};
use vip_review::synth::truth::Truth;

/// Each object's contrast in its masked frames, per synth folder.
#[derive(clap::Parser)]
struct Args {
    /// Synth folders.
    #[arg(required = true)]
    dirs: Vec<String>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dirs = <Args as clap::Parser>::parse().dirs;
    println!("{:<16} {:>3} {:<13} {:>7} {:>8} {:>8} {:>9}", "dive", "id", "class", "frames", "median", "max", "≥8 frames");
    for dir in &dirs {
        let dir = Path::new(dir);
        let truth = Truth::load(&dir.join("truth.json"))?;
        let frames: Vec<u64> = truth.mask_frames().collect();
        let contrast = contrasts_of(&truth, dir, &frames)?;
        let name = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        for o in &truth.objects {
            // Frames where it shows at least MIN_VISIBLE_PX pixels, as the evaluations count them.
            let mut v: Vec<f32> =
                o.boxes.iter().filter(|b| b.area >= MIN_VISIBLE_PX).filter_map(|b| contrast.get(&(o.id, b.frame)).copied()).collect();
            if v.is_empty() {
                continue;
            }
            v.sort_by(f32::total_cmp);
            let n8 = v.iter().filter(|&&c| c >= 8.0).count();
            println!("{:<16} {:>3} {:<13} {:>7} {:>8.1} {:>8.1} {:>9}", name, o.id, o.class, v.len(), v[v.len() / 2], v[v.len() - 1], n8);
        }
    }
    Ok(())
}
