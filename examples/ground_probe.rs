//! Development aid: where the frames spread over an input looked ([`vip_review::track::motion::ground_of`],
//! what the memory bank compares by): runs, the share of views that share ground with every
//! other, and how many of the other views a view may be compared with, for videos (64 frames
//! spread over each) and Trash-ICRA19-style VOC folders (one line per `<seq>_frame<n>`
//! sequence, as `eval-detector --voc` reads them). `cargo run --release --example ground_probe -- PATH...`
use vip_review::ingest::{self, Frame, FrameSource, IngestOptions, StillsSource};
use vip_review::novelty::bank::Ground;
use vip_review::novelty::TrainImage;

fn report(label: &str, frames: &[Frame]) {
    let images: Vec<TrainImage> = frames.iter().map(|f| TrainImage::from_frame(f, 224, 224)).collect();
    let (w, h) = (frames[0].width as usize, frames[0].height as usize);
    let overlay = vip_review::novelty::infer::overlay_exclusion(frames, 224, 224).filter(|_| w > 0 && h > 0);
    let refs: Vec<&TrainImage> = images.iter().collect();
    let g: Ground = vip_review::track::motion::ground_of(&refs, overlay.as_ref());
    let n = g.views.len();
    let runs = g.views.last().map_or(0, |v| v.run + 1);
    let apart: usize = (0..n).map(|a| (0..n).filter(|&b| !g.overlap(a, b)).count()).sum();
    let span = |f: fn(&vip_review::novelty::bank::View) -> f64| {
        g.views.iter().map(f).fold(f64::NEG_INFINITY, f64::max) - g.views.iter().map(f).fold(f64::INFINITY, f64::min)
    };
    println!(
        "{label}: {n} frames, {runs} runs, dwelling {:.2}, views apart {:.1} a view, span {:.0}×{:.0} px of 224",
        g.dwelling(),
        apart as f64 / n.max(1) as f64,
        span(|v| v.x),
        span(|v| v.y)
    );
}

fn main() {
    for arg in std::env::args().skip(1) {
        let path = std::path::PathBuf::from(&arg);
        if path.is_dir() {
            for (seq, frames) in vip_review::lab::voc_eval::read_sequences(&path).unwrap() {
                let images = frames.into_iter().map(|f| f.image).collect();
                let mut src = StillsSource::new(seq.clone().into(), images, &IngestOptions::default()).unwrap();
                let frames: Vec<Frame> = std::iter::from_fn(|| src.next_frame().unwrap()).collect();
                report(&seq, &frames);
            }
        } else {
            let frames = ingest::spread_frames(&path, 64, &IngestOptions::default(), false).unwrap();
            report(&arg, &frames);
            // What the synth's truth says the camera covered (vertical, nadir, tilt ignored).
            if let Ok(t) = std::fs::read_to_string(path.with_file_name("truth.json")) {
                let t: serde_json::Value = serde_json::from_str(&t).unwrap();
                let (w, h) = (t["width"].as_f64().unwrap(), t["height"].as_f64().unwrap());
                let dur = t["frames"].as_f64().unwrap() / t["fps"].as_f64().unwrap();
                let alt = t["conditions"]["altitude_m"].as_f64().unwrap();
                let focal = (w / 2.0) / 32.5f64.to_radians().tan();
                let ground_h = 2.0 * alt * (h / 2.0) / focal;
                println!(
                    "  truth: speed {:.2} m/s over {dur:.0} s, view {ground_h:.2} m high -> {:.0} px of 224",
                    t["rov_speed_m_s"],
                    t["rov_speed_m_s"].as_f64().unwrap() * dur / ground_h * 224.0
                );
            }
        }
    }
}
