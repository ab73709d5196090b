//! Development aid: how burned-in text of VOC-annotated stills (`timestamp` boxes) differs from
//! the scene in the overlay search's two tests (temporal stability, edge of the median image).
//! Per sequence and tolerance T: in-box / out-of-box pixels passing "stable within ±T in 60 % of
//! the frames" and a 3×3 (/ 5×5) range of 40 (/ 25) grey levels on the median image; with
//! `--write OUT`, the overlay mask found, in red over the middle frame, the VOC boxes' edges in
//! green (PPM).
//! `cargo run --release --example overlay_probe -- DIR [--every K] [--write OUT]`
use vip_review::ingest::{FrameSource, IngestOptions, StillsSource};
use vip_review::lab::voc_eval::{read_sequences, OVERLAY_CLASS};
use vip_review::novelty::infer::grey_of;

#[derive(clap::Parser)]
struct Args {
    dir: std::path::PathBuf,
    #[arg(long, default_value_t = 1)]
    every: usize,
    #[arg(long)]
    write: Option<std::path::PathBuf>,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let seqs = read_sequences(&args.dir).unwrap();
    let ts = [2u8, 4, 6, 8, 12];
    for (name, frames) in seqs.iter().step_by(args.every) {
        let images: Vec<_> = frames.iter().map(|f| f.image.clone()).collect();
        let mut src = StillsSource::new(name.into(), images, &IngestOptions::default()).unwrap();
        let mut gs = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            gs.push(grey_of(&f));
        }
        let (w, h) = (gs[0].width, gs[0].height);
        gs.retain(|g| (g.width, g.height) == (w, h));
        let n = gs.len();
        if n < 8 {
            continue;
        }
        let mut inbox = vec![false; w * h];
        for b in frames[0].boxes.iter().filter(|b| b.class == OVERLAY_CLASS) {
            for y in (b.y0 as usize)..(b.y1 as usize).min(h) {
                for x in (b.x0 as usize)..(b.x1 as usize).min(w) {
                    inbox[y * w + x] = true;
                }
            }
        }
        let mut med = vec![0u8; w * h];
        let mut near = vec![[0usize; 5]; w * h];
        for i in 0..w * h {
            let mut v: Vec<u8> = gs.iter().map(|g| g.data[i]).collect();
            let m = *v.select_nth_unstable(n / 2).1;
            med[i] = m;
            for (k, &t) in ts.iter().enumerate() {
                near[i][k] = v.iter().filter(|&&x| x.abs_diff(m) <= t).count();
            }
        }
        let range = |i: usize, r: usize| {
            let (x, y) = (i % w, i / w);
            let (mut lo, mut hi) = (255u8, 0u8);
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    lo = lo.min(med[yy * w + xx]);
                    hi = hi.max(med[yy * w + xx]);
                }
            }
            hi - lo
        };
        // share of in-box / out-box pixels passing stable(T) && range3>=40, and stable(T) && range5>=25
        let mut line = format!("{name:<9} n {n:>3} box {:>5}", inbox.iter().filter(|&&b| b).count());
        for (k, &t) in ts.iter().enumerate() {
            let (mut ib, mut ob, mut ib2, mut ob2) = (0, 0, 0, 0);
            for i in 0..w * h {
                let st = near[i][k] * 10 >= n * 6;
                if !st {
                    continue;
                }
                let e3 = range(i, 1) >= 40;
                let e5 = range(i, 2) >= 25;
                if inbox[i] {
                    ib += e3 as usize;
                    ib2 += e5 as usize;
                } else {
                    ob += e3 as usize;
                    ob2 += e5 as usize;
                }
            }
            line += &format!(" | T{t}: in {ib:>4}/{ib2:>4} out {ob:>5}/{ob2:>5}");
        }
        println!("{line}");
        if let (Some(out), Some(m)) = (&args.write, vip_review::novelty::mask::static_regions(&gs)) {
            let mut ppm = format!("P6 {w} {h} 255\n").into_bytes();
            for i in 0..w * h {
                let g = gs[n / 2].data[i];
                let box_edge = inbox[i] && (i % w == 0 || !inbox[i - 1] || i < w || !inbox[i - w]);
                ppm.extend_from_slice(&if m.data[i] {
                    [255, g / 2, g / 2]
                } else if box_edge {
                    [0, 255, 0]
                } else {
                    [g, g, g]
                });
            }
            std::fs::write(out.join(format!("{name}.ppm")), ppm).unwrap();
        }
    }
}
