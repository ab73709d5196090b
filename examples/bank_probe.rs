//! Development aid (issue 25, item 2 candidate): a memory bank of the footage's own local
//! descriptors, scored by nearest-neighbour distance to patches seen at *other* times of the
//! same video (more than `--exclude-s` away), so that what recurs along the pipeline (joints,
//! fouling, boulders, texture) is normal and what is seen only during one pass is novel.
//! Scores synth dives against their truth boxes like the review's detections.
//! `cargo run --release --example bank_probe -- DIVE... [--exclude-s 3] [--bank 16384] [--k 1.75]`
use std::collections::{HashMap, HashSet};

use vip_review::ingest::{self, IngestOptions, Sampling};
use vip_review::novelty::effnet::Level;
use vip_review::novelty::mask::{detect, Map, MaskParams};
use vip_review::novelty::threshold::unsupervised_threshold;
use vip_review::rng::Rng;

const SIDE: usize = 224;
const CELL: usize = 8;
const G: usize = SIDE / CELL;

/// A cell's descriptor: the hand-made one, or the encoder's levels pooled over the cell.
type Desc = Vec<f32>;

#[derive(clap::Parser)]
struct Args {
    dives: Vec<std::path::PathBuf>,
    #[arg(long, default_value_t = 3.0)]
    exclude_s: f64,
    #[arg(long, default_value_t = 16384)]
    bank: usize,
    /// Multiplier on the percentile rule's normal level (its margin).
    #[arg(long, default_value_t = 1.75)]
    k: f32,
    #[arg(long, default_value_t = 10.0)]
    scale: f32,
    /// Score the shipped autoencoder's boxes instead (the review's percentile rule), each kept
    /// only where the bank's distance inside it reaches `--gate` × the bank's normal level
    /// (0: every box).
    #[arg(long)]
    ae: Option<std::path::PathBuf>,
    #[arg(long, default_value_t = 0.0)]
    gate: f32,
    /// Describe cells by this autoencoder's encoder instead (each stride-2 level's map averaged
    /// over the cell, then over its 3×3 neighbourhood of cells, as PatchCore aggregates).
    #[arg(long)]
    encoder: Option<std::path::PathBuf>,
    /// Describe cells by ImageNet-trained EfficientNet-Lite0 (`novelty::effnet`, weights from
    /// this safetensors file, e.g. models/efficientnet-lite0-b10.safetensors): its stride-8
    /// and stride-16 maps, pooled as `--encoder`'s levels.
    #[arg(long)]
    effnet: Option<std::path::PathBuf>,
}

/// The library's EfficientNet-Lite0 levels of an interleaved RGB frame at SIDE×SIDE.
fn effnet_descriptors(net: &vip_review::novelty::effnet::EfficientNetLite0, rgb: &[u8]) -> Vec<Desc> {
    let x: Vec<f32> = (0..3).flat_map(|c| (0..SIDE * SIDE).map(move |i| (c, i))).map(|(c, i)| rgb[i * 3 + c] as f32 / 255.0).collect();
    pooled(&net.levels(&x, SIDE, SIDE))
}

/// Each level's channels averaged over each 8×8-pixel cell (a level coarser than the cells
/// gives each cell the value of the position it falls in), then over the 3×3 neighbourhood.
fn encoder_descriptors(ae: &vip_review::novelty::fast::FastAe, rgb: &[u8]) -> Vec<Desc> {
    let x: Vec<f32> = (0..3).flat_map(|c| (0..SIDE * SIDE).map(move |i| (c, i))).map(|(c, i)| rgb[i * 3 + c] as f32 / 255.0).collect();
    let levels: Vec<Level> =
        ae.encoder_levels(&x).into_iter().map(|(channels, height, width, data)| Level { channels, height, width, data }).collect();
    pooled(&levels)
}

/// Each level's channels averaged over each cell, then over the cell's 3×3 neighbourhood.
fn pooled(levels: &[Level]) -> Vec<Desc> {
    let cells = vip_review::novelty::bank::pool(levels, G, G);
    cells.data.chunks_exact(cells.dims).map(|c| c.to_vec()).collect()
}

fn descriptors(rgb: &[u8]) -> Vec<Desc> {
    let px = |x: usize, y: usize, c: usize| rgb[(y * SIDE + x) * 3 + c] as f32;
    let grey = |x: usize, y: usize| 0.299 * px(x, y, 0) + 0.587 * px(x, y, 1) + 0.114 * px(x, y, 2);
    // Per cell: mean RGB, grey mean, grey mean of squares, mean |dx|, |dy|.
    let mut cells = vec![[0f32; 7]; G * G];
    for cy in 0..G {
        for cx in 0..G {
            let mut a = [0f32; 7];
            for y in cy * CELL..(cy + 1) * CELL {
                for x in cx * CELL..(cx + 1) * CELL {
                    let g = grey(x, y);
                    for c in 0..3 {
                        a[c] += px(x, y, c);
                    }
                    a[3] += g;
                    a[4] += g * g;
                    if x + 1 < SIDE {
                        a[5] += (grey(x + 1, y) - g).abs();
                    }
                    if y + 1 < SIDE {
                        a[6] += (grey(x, y + 1) - g).abs();
                    }
                }
            }
            let n = (CELL * CELL) as f32;
            cells[cy * G + cx] = a.map(|v| v / n);
        }
    }
    let mut out = Vec::with_capacity(G * G);
    for cy in 0..G {
        for cx in 0..G {
            let c = cells[cy * G + cx];
            let (mut nb, mut cnt) = ([0f32; 5], 0.0);
            for yy in cy.saturating_sub(1)..(cy + 2).min(G) {
                for xx in cx.saturating_sub(1)..(cx + 2).min(G) {
                    let d = cells[yy * G + xx];
                    for k in 0..5 {
                        nb[k] += d[k];
                    }
                    cnt += 1.0;
                }
            }
            let nb = nb.map(|v| v / cnt);
            let sd = (c[4] - c[3] * c[3]).max(0.0).sqrt();
            let nsd = (nb[4] - nb[3] * nb[3]).max(0.0).sqrt();
            out.push(vec![c[0], c[1], c[2], nb[0], nb[1], nb[2], sd, nsd, c[5], c[6], cy as f32]);
        }
    }
    out
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let encoder = args.encoder.as_ref().map(|p| {
        let file = vip_review::novelty::model::load_model(p, &candle_core::Device::Cpu).unwrap();
        vip_review::novelty::fast::FastAe::new(&file.config, &file.tensors).unwrap()
    });
    let effnet =
        args.effnet.as_ref().map(|p| vip_review::novelty::effnet::EfficientNetLite0::from_bytes(&std::fs::read(p).unwrap(), p).unwrap());
    let (mut neg, mut fp, mut pos, mut tp, mut objs, mut found) = (0, 0, 0, 0, 0, 0);
    for dive in &args.dives {
        let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(dive.join("truth.json")).unwrap()).unwrap();
        let (tw, th) = (truth["width"].as_u64().unwrap() as u32, truth["height"].as_u64().unwrap() as u32);
        // frame → truth boxes (area ≥ 64) and frames where any object pixel is
        let mut boxes: HashMap<u64, Vec<(u64, [u32; 4])>> = HashMap::new();
        let mut any: HashSet<u64> = HashSet::new();
        for o in truth["objects"].as_array().unwrap() {
            for b in o["boxes"].as_array().unwrap() {
                let f = b["frame"].as_u64().unwrap();
                any.insert(f);
                if b["area"].as_u64().unwrap() >= 64 {
                    let v = |k: &str| b[k].as_u64().unwrap() as u32;
                    boxes.entry(f).or_default().push((o["id"].as_u64().unwrap(), [v("x0"), v("y0"), v("x1"), v("y1")]));
                }
            }
        }
        let opts = IngestOptions { sampling: Sampling::Every(5), size: Some((SIDE as u32, SIDE as u32)), ..IngestOptions::default() };
        let mut src = ingest::open(&dive.join("video.mp4"), &opts).unwrap();
        let mut frames = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            let d = match (&encoder, &effnet) {
                (_, Some(e)) => effnet_descriptors(e, &f.rgb),
                (Some(ae), None) => encoder_descriptors(ae, &f.rgb),
                (None, None) => descriptors(&f.rgb),
            };
            frames.push((f.index, f.time_s, d));
        }
        // The autoencoder's boxes per analysed frame, as a review with --model makes them.
        let ae_boxes: Option<HashMap<u64, Vec<vip_review::novelty::mask::Detection>>> = args.ae.as_ref().map(|model| {
            let mut det = vip_review::novelty::infer::Detector::load(model).unwrap();
            let native = IngestOptions::default();
            let spread = ingest::spread_frames(&dive.join("video.mp4"), 48, &native, false).unwrap();
            det.learn_overlay(&spread);
            vip_review::novelty::selffit::learn_baseline_and_threshold(&mut det, &spread).unwrap();
            let mut src = ingest::open(&dive.join("video.mp4"), &IngestOptions { sampling: Sampling::Every(5), ..native }).unwrap();
            let mut out = HashMap::new();
            let mut batch = Vec::new();
            loop {
                let f = src.next_frame().unwrap();
                let done = f.is_none();
                batch.extend(f);
                if batch.len() == 16 || (done && !batch.is_empty()) {
                    for s in det.score(&batch).unwrap() {
                        out.insert(s.index, s.boxes);
                    }
                    batch.clear();
                }
                if done {
                    break;
                }
            }
            out
        });
        // Normalise each dimension by its spread over the dive.
        let dims = frames[0].2[0].len();
        let n = (frames.len() * G * G) as f32;
        let mut mean = vec![0f32; dims];
        let mut sq = vec![0f32; dims];
        for (_, _, d) in &frames {
            for v in d {
                for k in 0..dims {
                    mean[k] += v[k];
                    sq[k] += v[k] * v[k];
                }
            }
        }
        let sd: Vec<f32> = (0..dims).map(|k| ((sq[k] / n - (mean[k] / n).powi(2)).max(1e-6)).sqrt()).collect();
        let norm = |v: &Desc| -> Desc { v.iter().zip(&sd).map(|(a, s)| a / s).collect() };
        let mut rng = Rng::new(7);
        let mut bank: Vec<(f64, Desc)> = Vec::new();
        let keep = (args.bank as f64 / n as f64).min(1.0);
        for (_, t, d) in &frames {
            for v in d {
                if rng.f64() < keep {
                    bank.push((*t, norm(v)));
                }
            }
        }
        use rayon::prelude::*;
        let maps: Vec<Map> = frames
            .par_iter()
            .map(|(_, t, d)| {
                let mut m = Map::new(G, G);
                for (i, v) in d.iter().enumerate() {
                    let q = norm(v);
                    let mut best = f32::MAX;
                    for (bt, b) in &bank {
                        if (bt - t).abs() <= args.exclude_s {
                            continue;
                        }
                        let s: f32 = q.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
                        best = best.min(s);
                    }
                    m.data[i] = best.sqrt() * args.scale;
                }
                m
            })
            .collect();
        let (_, normal) = unsupervised_threshold(&maps);
        let threshold = normal * args.k;
        let p = MaskParams { threshold, open: false, dilate: 0, min_area: 1, ..MaskParams::default() };
        let (mut dneg, mut dfp, mut dpos, mut dtp) = (0, 0, 0, 0);
        let mut seen = HashSet::new();
        let mut all = HashSet::new();
        for ((idx, _, _), m) in frames.iter().zip(&maps) {
            let dets = match &ae_boxes {
                None => detect(m, None, &p, tw, th).1,
                Some(ae) => {
                    let mut d = ae.get(idx).cloned().unwrap_or_default();
                    // The bank's highest distance over the cells a box covers.
                    d.retain(|b| {
                        let (cx0, cy0) = (b.x0 as usize * G / tw as usize, b.y0 as usize * G / th as usize);
                        let (cx1, cy1) =
                            ((b.x1 as usize * G).div_ceil(tw as usize).min(G), (b.y1 as usize * G).div_ceil(th as usize).min(G));
                        let mut top = 0f32;
                        for y in cy0..cy1.max(cy0 + 1).min(G) {
                            for x in cx0..cx1.max(cx0 + 1).min(G) {
                                top = top.max(m.data[y * G + x]);
                            }
                        }
                        top >= args.gate * normal
                    });
                    d
                }
            };
            let inter = |a: [u32; 4], d: &vip_review::novelty::mask::Detection| a[0] < d.x1 && d.x0 < a[2] && a[1] < d.y1 && d.y0 < a[3];
            match boxes.get(idx) {
                Some(bs) => {
                    dpos += 1;
                    dtp += !dets.is_empty() as usize;
                    for (id, b) in bs {
                        all.insert(*id);
                        if dets.iter().any(|d| inter(*b, d)) {
                            seen.insert(*id);
                        }
                    }
                }
                None if !any.contains(idx) => {
                    dneg += 1;
                    dfp += !dets.is_empty() as usize;
                }
                None => {}
            }
        }
        println!(
            "{}: threshold {threshold:.1} (normal {normal:.1}); FPR {dfp}/{dneg}, frames with objects flagged {dtp}/{dpos}, objects {}/{}",
            dive.display(),
            seen.len(),
            all.len()
        );
        (neg, fp, pos, tp, objs, found) = (neg + dneg, fp + dfp, pos + dpos, tp + dtp, objs + all.len(), found + seen.len());
    }
    println!(
        "all: FPR {:.1} % ({fp}/{neg}), frames with objects flagged {:.1} % ({tp}/{pos}), objects {found}/{objs}",
        100.0 * fp as f64 / neg.max(1) as f64,
        100.0 * tp as f64 / pos.max(1) as f64
    );
}
