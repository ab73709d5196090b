//! Development aid: the particle estimate ([`vip_review::novelty::particles`]) and the picture's
//! contrast ([`vip_review::novelty::picture`]) of videos and of Trash-ICRA19-style VOC folders
//! (one line per `<seq>_frame<n>` sequence, its frames in order), for choosing their levels.
//! `cargo run --release --example particle_probe -- PATH...`
use vip_review::ingest::{self, IngestOptions};
use vip_review::novelty::infer::grey_of;
use vip_review::novelty::particles::ParticleEstimate;
use vip_review::novelty::picture::contrast_of;

fn main() {
    for arg in std::env::args().skip(1) {
        let path = std::path::PathBuf::from(&arg);
        if path.is_dir() {
            // Each sequence's frames in their order (the estimate compares frames with their
            // neighbours), as the VOC evaluation reads them.
            let seqs = match vip_review::lab::voc_eval::read_sequences(&path) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{arg}: {e}");
                    continue;
                }
            };
            for (seq, frames) in seqs {
                let greys: Vec<_> = frames
                    .iter()
                    .filter_map(|f| image::open(&f.image).ok())
                    .map(|i| {
                        let rgb = i.to_rgb8();
                        let f = ingest::Frame { index: 0, time_s: 0.0, width: rgb.width(), height: rgb.height(), rgb: rgb.into_raw() };
                        grey_of(&f)
                    })
                    .collect();
                let e = ParticleEstimate::of(&greys, None).unwrap();
                let overlay = vip_review::novelty::infer::overlay_from_greys(&greys, 224, 224);
                let c = contrast_of(&greys, overlay.as_ref()).unwrap_or(f32::NAN);
                println!("{seq} {} frames: {:.0} specks ({}), contrast {c:.0}", greys.len(), e.specks_per_frame, e.level);
            }
        } else {
            let frames = ingest::spread_frames(&path, 32, &IngestOptions::default(), false).unwrap();
            let greys: Vec<_> = frames.iter().map(grey_of).collect();
            let (w, h) = (frames[0].width as usize, frames[0].height as usize);
            let overlay = vip_review::novelty::infer::overlay_exclusion(&frames, w, h);
            let e = ParticleEstimate::of(&greys, overlay.as_ref()).unwrap();
            let c = contrast_of(&greys, overlay.as_ref()).unwrap_or(f32::NAN);
            println!("{arg}: {:.0} specks ({}), contrast {c:.0}", e.specks_per_frame, e.level);
        }
    }
}
