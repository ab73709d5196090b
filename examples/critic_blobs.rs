//! Development aid: writes normal frames with the critic's random blobs pasted in, and their
//! masks, as PPM/PGM, to see what the critic is trained on.
//! `cargo run --release --example critic_blobs -- VIDEO OUTDIR N`
use std::io::Write;
use vip_review::ingest::{self, IngestOptions};
use vip_review::novelty::{learned_difference::paste_blobs, TrainImage};

/// Normal frames with the learned difference's random blobs pasted in, and their masks.
#[derive(clap::Parser)]
struct Args {
    video: std::path::PathBuf,
    /// Folder the PPM/PGM files go to.
    out: std::path::PathBuf,
    /// How many frames.
    #[arg(default_value_t = 6)]
    n: usize,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let (video, out, n) = (args.video.as_path(), args.out.as_path(), args.n);
    let frames = ingest::spread_frames(video, n + 1, &IngestOptions::default(), false).unwrap();
    let imgs: Vec<TrainImage> = frames.iter().map(|f| TrainImage::from_frame(f, 224, 224)).collect();
    let mut rng = vip_review::rng::Rng::new(5);
    for k in 0..n {
        let (img, mask) = paste_blobs(&imgs[k], &imgs[k + 1], &mut rng);
        let (w, h) = (img.width, img.height);
        let p = w * h;
        let mut f = std::fs::File::create(out.join(format!("{k}-blobs.ppm"))).unwrap();
        writeln!(f, "P6 {w} {h} 255").unwrap();
        let buf: Vec<u8> = (0..p).flat_map(|i| (0..3).map(move |c| (c, i))).map(|(c, i)| img.planar[c * p + i]).collect();
        f.write_all(&buf).unwrap();
        let mut f = std::fs::File::create(out.join(format!("{k}-mask.pgm"))).unwrap();
        writeln!(f, "P5 {w} {h} 255").unwrap();
        f.write_all(&mask.iter().map(|&m| (m * 255.0) as u8).collect::<Vec<_>>()).unwrap();
    }
}
