//! Development aid: the particle estimate ([`vip_review::novelty::particles`]) of videos and of
//! Trash-ICRA19-style image folders (one line per `<seq>_frame<n>` sequence), for choosing its
//! levels. `cargo run --release --example particle_probe -- PATH...`
use std::collections::BTreeMap;
use vip_review::ingest::{self, IngestOptions};
use vip_review::novelty::infer::grey_of;
use vip_review::novelty::particles::ParticleEstimate;

fn main() {
    for arg in std::env::args().skip(1) {
        let path = std::path::PathBuf::from(&arg);
        if path.is_dir() {
            let mut seqs: BTreeMap<String, Vec<std::path::PathBuf>> = BTreeMap::new();
            for e in std::fs::read_dir(&path).unwrap().flatten() {
                let p = e.path();
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                if let (Some(seq), true) = (name.split("_frame").next(), name.ends_with(".jpg")) {
                    seqs.entry(seq.to_owned()).or_default().push(p);
                }
            }
            for (seq, files) in seqs {
                let greys: Vec<_> = files
                    .iter()
                    .filter_map(|p| image::open(p).ok())
                    .map(|i| {
                        let rgb = i.to_rgb8();
                        let f = ingest::Frame { index: 0, time_s: 0.0, width: rgb.width(), height: rgb.height(), rgb: rgb.into_raw() };
                        grey_of(&f)
                    })
                    .collect();
                let e = ParticleEstimate::of(&greys, None).unwrap();
                println!("{seq} {} frames: {:.0} specks ({})", greys.len(), e.specks_per_frame, e.level);
            }
        } else {
            let frames = ingest::spread_frames(&path, 32, &IngestOptions::default(), false).unwrap();
            let greys: Vec<_> = frames.iter().map(grey_of).collect();
            let (w, h) = (frames[0].width as usize, frames[0].height as usize);
            let overlay = vip_review::novelty::infer::overlay_exclusion(&frames, w, h);
            let e = ParticleEstimate::of(&greys, overlay.as_ref()).unwrap();
            println!("{arg}: {:.0} specks ({})", e.specks_per_frame, e.level);
        }
    }
}
