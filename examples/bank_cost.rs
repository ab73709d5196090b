//! Development aid: time of the memory bank's two parts on one thread, per 224×224 image —
//! the descriptor network and the nearest-neighbour search over a full bank.
//! `cargo run --release --example bank_cost`
use std::time::Instant;

use vip_review::novelty::bank::{describe, Cells, MemoryBank};
use vip_review::novelty::effnet::EfficientNetLite0;
use vip_review::novelty::TrainImage;

fn main() {
    let net = EfficientNetLite0::shipped().unwrap();
    let mut rng = vip_review::rng::Rng::new(1);
    let images: Vec<TrainImage> = (0..24)
        .map(|k| TrainImage {
            width: 224,
            height: 224,
            planar: (0..3 * 224 * 224).map(|_| (rng.f64() * 255.0) as u8).collect(),
            time_s: Some(k as f64),
        })
        .collect();
    let t = Instant::now();
    let cells: Vec<Cells> = images.iter().map(|i| describe(&net, i)).collect();
    let per = t.elapsed().as_secs_f64() / images.len() as f64;
    println!("describe: {:.1} ms an image", per * 1e3);
    let timed: Vec<(f64, &Cells)> = images.iter().zip(&cells).map(|(i, c)| (i.time_s.unwrap() * 10.0, c)).collect();
    let bank = MemoryBank::build(&timed, None).unwrap();
    let t = Instant::now();
    for (i, c) in cells.iter().enumerate() {
        std::hint::black_box(bank.distances(c, Some(i as f64 * 10.0)));
    }
    println!("nearest of {} cells: {:.1} ms an image", bank.len(), t.elapsed().as_secs_f64() / cells.len() as f64 * 1e3);
}
