//! Development aid: where annotated objects of real frames (Pascal VOC boxes, e.g. Trash-ICRA19)
//! sit in the anomaly map against the seabed around them and against the threshold the review
//! picks. Per sequence: the threshold and normal level, quantiles of the map over pixels in no
//! box, and the median over objects of the 90th percentile of the map inside each object box.
//! `cargo run --release --example voc_probe -- MODEL DIR [--every K]`
use vip_review::ingest::{FrameSource, IngestOptions, StillsSource};
use vip_review::lab::voc_eval::{read_sequences, OVERLAY_CLASS};
use vip_review::novelty::infer::Detector;
use vip_review::novelty::selffit::learn_baseline_and_threshold;
use vip_review::novelty::threshold::quantile;
use vip_review::novelty::TrainImage;

#[derive(clap::Parser)]
struct Args {
    model: std::path::PathBuf,
    dir: std::path::PathBuf,
    /// Every K-th sequence.
    #[arg(long, default_value_t = 1)]
    every: usize,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let seqs = read_sequences(&args.dir).unwrap();
    println!(
        "{:<10} {:>4} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>4}",
        "seq", "n", "thr", "normal", "bg50", "bg99", "bg99.9", "bgmax", "obj50", "obj10", "objs"
    );
    for (name, frames) in seqs.iter().step_by(args.every) {
        let images: Vec<_> = frames.iter().map(|f| f.image.clone()).collect();
        let mut src = StillsSource::new(name.into(), images, &IngestOptions::default()).unwrap();
        let mut fs = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            fs.push(f);
        }
        let mut det = Detector::load(&args.model).unwrap();
        det.learn_overlay(&fs);
        let (thr, normal) = learn_baseline_and_threshold(&mut det, &fs).unwrap();
        let cfg = det.config().clone();
        let (w, h) = (cfg.width, cfg.height);
        let (mut ov_in, mut ov_all) = (0usize, 0usize);
        if let Some(vf) = frames.first() {
            let f = &fs[0];
            let (sx, sy) = (w as f64 / f.width as f64, h as f64 / f.height as f64);
            for b in vf.boxes.iter().filter(|b| b.class == OVERLAY_CLASS) {
                for y in ((b.y0 * sy) as usize)..((b.y1 * sy) as usize).min(h) {
                    for x in ((b.x0 * sx) as usize)..((b.x1 * sx) as usize).min(w) {
                        ov_all += 1;
                        ov_in += det.exclude.as_ref().is_some_and(|e| e.data[y * w + x]) as usize;
                    }
                }
            }
        }
        print!("overlay {:>5.1}% of its boxes excluded; ", 100.0 * ov_in as f64 / ov_all.max(1) as f64);
        let mut bg = Vec::new();
        let mut obj = Vec::new();
        for (f, vf) in fs.iter().zip(frames) {
            let img = TrainImage::from_frame(f, w, h);
            let d = det.difference_maps(&[&img]).unwrap().remove(0);
            let m = det.anomaly_map(&d).without(det.exclude.as_ref());
            let (sx, sy) = (w as f64 / f.width as f64, h as f64 / f.height as f64);
            let mut inbox = vec![false; w * h];
            for b in &vf.boxes {
                let (x0, x1) = ((b.x0 * sx) as usize, ((b.x1 * sx).ceil() as usize).min(w));
                let (y0, y1) = ((b.y0 * sy) as usize, ((b.y1 * sy).ceil() as usize).min(h));
                let mut vals = Vec::new();
                for y in y0..y1 {
                    for x in x0..x1 {
                        inbox[y * w + x] = true;
                        vals.push(m.data[y * w + x]);
                    }
                }
                if b.class != OVERLAY_CLASS && !vals.is_empty() {
                    obj.push(quantile(&vals, 0.9));
                }
            }
            for (i, &v) in m.data.iter().enumerate() {
                if !inbox[i] && i % 7 == 0 {
                    bg.push(v);
                }
            }
        }
        println!(
            "{:<10} {:>4} {:>6.1} {:>6.1} | {:>6.1} {:>6.1} {:>6.1} {:>6.1} | {:>6.1} {:>6.1} {:>4}",
            name,
            fs.len(),
            thr,
            normal,
            quantile(&bg, 0.5),
            quantile(&bg, 0.99),
            quantile(&bg, 0.999),
            quantile(&bg, 1.0),
            quantile(&obj, 0.5),
            quantile(&obj, 0.1),
            obj.len()
        );
    }
}
