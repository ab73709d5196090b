//! Per synth folder, each object's contrast in its masked frames (the mean absolute RGB change
//! it makes to the pixels it covers outside the overlay, from the frame rendered with and
//! without its objects; see `eval-detector --min-contrast`): how faded the water leaves it.
//!
//! `cargo run --release --example object_contrast -- DIR…`

use std::collections::HashMap;

use vip_review::novelty::eval::{object_contrast, MIN_VISIBLE_PX};
use vip_review::synth::{scene_of_truth, truth::Truth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    if dirs.is_empty() {
        return Err("usage: object_contrast DIR…".into());
    }
    println!("{:<16} {:>3} {:<13} {:>7} {:>8} {:>8} {:>8}", "dive", "id", "class", "frames", "median", "max", "≥8 frames");
    for dir in &dirs {
        let truth = Truth::load(&std::path::Path::new(dir).join("truth.json"))?;
        let scene = scene_of_truth(&truth)?;
        let (w, h) = (truth.width as usize, truth.height as usize);
        let mut overlay = vec![false; w * h];
        for &[x0, y0, x1, y1] in &truth.overlay_regions {
            for y in y0 as usize..(y1 as usize).min(h) {
                for x in x0 as usize..(x1 as usize).min(w) {
                    overlay[y * w + x] = true;
                }
            }
        }
        let area: HashMap<(u32, u64), u32> = truth.objects.iter().flat_map(|o| o.boxes.iter().map(move |b| ((o.id, b.frame), b.area))).collect();
        let mut per: HashMap<u32, Vec<f32>> = HashMap::new();
        let frames: Vec<u64> = truth.mask_frames().collect();
        for chunk in frames.chunks(64) {
            use rayon::prelude::*;
            scene.forget_ground_before(scene.pose_at(chunk[0]).s - 4.0);
            let cs: Vec<(u64, HashMap<u32, f32>)> = chunk.par_iter().map(|&i| (i, object_contrast(&scene.render(i, true), &scene.render(i, false).rgb, &overlay))).collect();
            for (i, c) in cs {
                for (id, v) in c {
                    if area.get(&(id, i)).copied().unwrap_or(0) >= MIN_VISIBLE_PX {
                        per.entry(id).or_default().push(v);
                    }
                }
            }
        }
        let name = std::path::Path::new(dir).file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        for o in &truth.objects {
            let Some(v) = per.get_mut(&o.id) else { continue };
            v.sort_by(f32::total_cmp);
            let n8 = v.iter().filter(|&&c| c >= 8.0).count();
            println!("{:<16} {:>3} {:<13} {:>7} {:>8.1} {:>8.1} {:>8}", name, o.id, o.class, v.len(), v[v.len() / 2], v[v.len() - 1], n8);
        }
    }
    Ok(())
}
