//! Development aid: writes the model-size input, reconstruction, difference and anomaly map of
//! the frames at the given times (seconds) as PPM/PGM (maps ×3 so that 85 is white), with the
//! overlay exclusion and baseline learnt as the review learns them.
//! `cargo run --release --example dump_maps -- MODEL VIDEO OUTDIR T1 T2 ...`
use std::io::Write;
use vip_review::ingest::{self, IngestOptions};
use vip_review::novelty::infer::Detector;
use vip_review::novelty::TrainImage;

/// Input, reconstruction, difference and anomaly map of frames at the given times.
#[derive(clap::Parser)]
struct Args {
    model: std::path::PathBuf,
    video: std::path::PathBuf,
    /// Folder the PPM/PGM files go to.
    out: std::path::PathBuf,
    /// Times in seconds.
    #[arg(required = true)]
    times: Vec<f64>,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let mut det = Detector::load(&args.model).unwrap();
    let (video, out, times) = (args.video.as_path(), args.out.as_path(), args.times);
    let opts = IngestOptions::default();
    let spread = ingest::spread_frames(video, 48, &opts, false).unwrap();
    det.learn_overlay(&spread);
    det.learn_baseline(&spread).unwrap();
    let wanted: Vec<(u64, f64)> = times.iter().map(|&t| ((t * 25.0) as u64, t)).collect();
    let frames = ingest::frames_at(video, &wanted, &opts).unwrap();
    let cfg = det.config().clone();
    for (k, f) in frames.iter().enumerate() {
        let f = f.as_ref().unwrap();
        let img = TrainImage::from_frame(f, cfg.width, cfg.height);
        let x: Vec<f32> = img.to_unit().collect();
        let y = det.fast.reconstruct_batch(&[&x])[0].clone();
        let d = det.difference_maps(&[&img]).unwrap().remove(0);
        let m = det.anomaly_map(&d);
        let (w, h) = (cfg.width, cfg.height);
        let n = w * h;
        for (name, v) in [("in", &x), ("rec", &y)] {
            let mut file = std::fs::File::create(out.join(format!("{k}-{name}.ppm"))).unwrap();
            writeln!(file, "P6 {w} {h} 255").unwrap();
            let mut buf = Vec::with_capacity(3 * n);
            for i in 0..n {
                for c in 0..3 {
                    buf.push((v[c * n + i].clamp(0.0, 1.0) * 255.0) as u8);
                }
            }
            file.write_all(&buf).unwrap();
        }
        for (name, mm) in [("diff", &d), ("anom", &m)] {
            let mut file = std::fs::File::create(out.join(format!("{k}-{name}.pgm"))).unwrap();
            writeln!(file, "P5 {w} {h} 255").unwrap();
            let buf: Vec<u8> = mm.data.iter().map(|&v| (v * 3.0).clamp(0.0, 255.0) as u8).collect();
            file.write_all(&buf).unwrap();
        }
        let mut s = m.data.clone();
        s.sort_by(f32::total_cmp);
        println!("frame {k} t={} anomaly p50 {:.1} p99 {:.1} max {:.1}", times[k], s[s.len() / 2], s[s.len() * 99 / 100], s[s.len() - 1]);
    }
}
