//! The autoencoder's output layer refitted to the footage under review, in closed form.
//!
//! The decoder maps the bottleneck to a `filters[0]`-channel map, and a 3×3 convolution maps
//! that to RGB. What the bottleneck cannot hold (an object's outline and colour) no output
//! layer can draw back; much of what a footage's look changes — how the lamps light the pipe
//! against the sand, the water's cast on each — is that last mapping. The output layer is
//! linear in its weights, so fitting it to frames spread over the footage is a least-squares
//! problem: solved exactly, in a fixed amount of arithmetic (same frames, same layer), rather
//! than approached by a few gradient steps through the whole network.
//!
//! Robustness: the first solve takes every sample; the second leaves out each image's
//! worst-reconstructed [`TRIM`] of samples under the first solution (where objects are, as the
//! network fit's trimmed loss leaves out the worst images). A ridge term pulls the solution
//! toward the layer's current weights, so a footage that constrains some weights poorly (a
//! channel that is nearly constant) keeps them.

use rayon::prelude::*;
use serde::Serialize;

use super::fast::FastAe;
use super::TrainImage;

/// Samples are taken every this many pixels in each direction (offset per image, so the
/// images together cover other pixels).
pub const SAMPLE_STRIDE: usize = 8;
/// Share of each image's samples left out of the second solve.
pub const TRIM: f64 = 0.1;
/// Ridge weight, relative to the mean of the normal matrix's diagonal.
pub const RIDGE: f64 = 1e-3;
/// Images accumulated at once (bounds the memory of the per-image sums).
const CHUNK: usize = 16;
/// Targets of a sigmoid output are taken through the logit of the pixel clamped to this margin.
const LOGIT_MARGIN: f32 = 0.02;

/// What a refit did.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct HeadFit {
    pub images: usize,
    /// Samples in the second (trimmed) solve.
    pub samples: usize,
    /// Mean squared error of the kept samples (in the layer's output units) with the layer's
    /// weights before, and after.
    pub error_before: f64,
    pub error_after: f64,
}

/// Sums of one or more images: the normal matrix (n × n), the right-hand sides (3 × n), the
/// sample count and the squared error under the weights given.
struct Sums {
    a: Vec<f64>,
    b: Vec<f64>,
    n: usize,
    sse: f64,
    /// Σ of the squared targets.
    tt: f64,
}

impl Sums {
    fn zero(taps: usize) -> Self {
        Sums { a: vec![0.0; taps * taps], b: vec![0.0; 3 * taps], n: 0, sse: 0.0, tt: 0.0 }
    }

    fn add(&mut self, o: &Sums) {
        self.a.iter_mut().zip(&o.a).for_each(|(x, y)| *x += y);
        self.b.iter_mut().zip(&o.b).for_each(|(x, y)| *x += y);
        self.n += o.n;
        self.sse += o.sse;
        self.tt += o.tt;
    }
}

/// Refits `fast`'s output layer on `images` (model size, spread over the footage). Returns the
/// new weights ((3, c·9) row-major) and biases, or `None` when there are no images or the
/// system cannot be solved.
pub fn refit(fast: &FastAe, images: &[&TrainImage]) -> Option<(Vec<f32>, Vec<f32>, HeadFit)> {
    if images.is_empty() {
        return None;
    }
    let (w0, b0) = fast.head();
    let taps = w0.len() / 3 + 1;
    let current: Vec<f64> = pack(w0, b0);
    // First solve: every sample (the error reported is the layer's before).
    let first = accumulate(fast, images, &current, 0.0);
    let w1 = solve(&first, &current, taps)?;
    let second = accumulate(fast, images, &w1, TRIM);
    let w2 = solve(&second, &current, taps)?;
    let after = sse_of(&second, &w2, taps) / second.n.max(1) as f64;
    let (w, b) = unpack(&w2, taps);
    let before = first.sse / first.n.max(1) as f64;
    Some((w, b, HeadFit { images: images.len(), samples: second.n, error_before: before, error_after: after }))
}

/// Weights as (3, taps) with the bias last in each row, f64.
fn pack(w: &[f32], b: &[f32]) -> Vec<f64> {
    let k = w.len() / 3;
    let mut out = Vec::with_capacity(3 * (k + 1));
    for co in 0..3 {
        out.extend(w[co * k..(co + 1) * k].iter().map(|&v| v as f64));
        out.push(b[co] as f64);
    }
    out
}

fn unpack(p: &[f64], taps: usize) -> (Vec<f32>, Vec<f32>) {
    let mut w = Vec::with_capacity(3 * (taps - 1));
    let mut b = Vec::with_capacity(3);
    for co in 0..3 {
        w.extend(p[co * taps..co * taps + taps - 1].iter().map(|&v| v as f32));
        b.push(p[co * taps + taps - 1] as f32);
    }
    (w, b)
}

/// The sums over all images, in order (the same total whatever the threads).
fn accumulate(fast: &FastAe, images: &[&TrainImage], weights: &[f64], trim: f64) -> Sums {
    let taps = weights.len() / 3;
    let mut total = Sums::zero(taps);
    for (c, chunk) in images.chunks(CHUNK).enumerate() {
        let parts: Vec<Sums> =
            chunk.par_iter().enumerate().map(|(i, img)| image_sums(fast, img, c * CHUNK + i, weights, trim)).collect();
        for p in &parts {
            total.add(p);
        }
    }
    total
}

/// One image's sums: samples on a grid, the worst `trim` of them (by squared error under
/// `weights`) left out.
fn image_sums(fast: &FastAe, img: &TrainImage, k: usize, weights: &[f64], trim: f64) -> Sums {
    let taps = weights.len() / 3;
    let (w, h) = (img.width, img.height);
    let plane = w * h;
    let x: Vec<f32> = img.to_unit().collect();
    let (feat, stats) = fast.head_inputs(&x);
    let c_in = feat.len() / plane;
    debug_assert_eq!(c_in * 9 + 1, taps);
    let target = |co: usize, p: usize| -> f64 {
        let v = x[co * plane + p];
        match &stats {
            Some(st) => ((v - st[co].0) / st[co].1) as f64,
            None => {
                let v = v.clamp(LOGIT_MARGIN, 1.0 - LOGIT_MARGIN);
                (v / (1.0 - v)).ln() as f64
            }
        }
    };
    let (ox, oy) = ((k * 3) % SAMPLE_STRIDE, (k * 5) % SAMPLE_STRIDE);
    let mut rows: Vec<(Vec<f64>, [f64; 3], f64)> = Vec::new();
    for y in (oy..h).step_by(SAMPLE_STRIDE) {
        for xx in (ox..w).step_by(SAMPLE_STRIDE) {
            let mut f = vec![0.0f64; taps];
            for ci in 0..c_in {
                for kh in 0..3 {
                    let iy = y as isize + kh as isize - 1;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    for kw in 0..3 {
                        let ix = xx as isize + kw as isize - 1;
                        if ix < 0 || ix >= w as isize {
                            continue;
                        }
                        f[ci * 9 + kh * 3 + kw] = feat[ci * plane + iy as usize * w + ix as usize] as f64;
                    }
                }
            }
            f[taps - 1] = 1.0;
            let p = y * w + xx;
            let t = [target(0, p), target(1, p), target(2, p)];
            let mut e = 0.0;
            for (co, &tc) in t.iter().enumerate() {
                let pred: f64 = weights[co * taps..(co + 1) * taps].iter().zip(&f).map(|(a, b)| a * b).sum();
                e += (tc - pred) * (tc - pred);
            }
            rows.push((f, t, e));
        }
    }
    if trim > 0.0 && !rows.is_empty() {
        let keep = rows.len() - ((rows.len() as f64 * trim) as usize).min(rows.len() - 1);
        // Stable order: by error, ties by position.
        let mut order: Vec<usize> = (0..rows.len()).collect();
        order.sort_by(|&i, &j| rows[i].2.total_cmp(&rows[j].2).then(i.cmp(&j)));
        let mut kept = vec![false; rows.len()];
        order[..keep].iter().for_each(|&i| kept[i] = true);
        rows = rows.into_iter().zip(kept).filter(|(_, k)| *k).map(|(r, _)| r).collect();
    }
    let mut s = Sums::zero(taps);
    for (f, t, e) in &rows {
        for i in 0..taps {
            let fi = f[i];
            if fi == 0.0 {
                continue;
            }
            let row = &mut s.a[i * taps..(i + 1) * taps];
            for j in i..taps {
                row[j] += fi * f[j];
            }
            for co in 0..3 {
                s.b[co * taps + i] += fi * t[co];
            }
        }
        s.sse += e;
        s.tt += t.iter().map(|v| v * v).sum::<f64>();
    }
    s.n = rows.len();
    // The upper triangle mirrored.
    for i in 0..taps {
        for j in 0..i {
            s.a[i * taps + j] = s.a[j * taps + i];
        }
    }
    s
}

/// The squared error of the sums' samples under `p`: Σ(t − wᵀf)² = Σt² − 2wᵀb + wᵀAw per
/// output channel.
fn sse_of(s: &Sums, p: &[f64], taps: usize) -> f64 {
    let mut e = s.tt;
    for co in 0..3 {
        let w = &p[co * taps..(co + 1) * taps];
        let b = &s.b[co * taps..(co + 1) * taps];
        let mut waw = 0.0;
        for i in 0..taps {
            let r: f64 = s.a[i * taps..(i + 1) * taps].iter().zip(w).map(|(a, x)| a * x).sum();
            waw += w[i] * r;
        }
        e += waw - 2.0 * w.iter().zip(b).map(|(a, x)| a * x).sum::<f64>();
    }
    e
}

/// Solves (A + λ I) w = b + λ w₀ for each output channel by Cholesky; `None` if A is not
/// positive definite even with the ridge.
fn solve(s: &Sums, prior: &[f64], taps: usize) -> Option<Vec<f64>> {
    let mean_diag = (0..taps).map(|i| s.a[i * taps + i]).sum::<f64>() / taps as f64;
    let lambda = RIDGE * mean_diag.max(1e-12);
    let mut m = s.a.clone();
    for i in 0..taps {
        m[i * taps + i] += lambda;
    }
    // Cholesky: m = L Lᵀ, L in the lower triangle.
    for j in 0..taps {
        let mut d = m[j * taps + j];
        for k in 0..j {
            d -= m[j * taps + k] * m[j * taps + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        m[j * taps + j] = d;
        for i in j + 1..taps {
            let mut v = m[i * taps + j];
            for k in 0..j {
                v -= m[i * taps + k] * m[j * taps + k];
            }
            m[i * taps + j] = v / d;
        }
    }
    let mut out = vec![0.0; 3 * taps];
    for co in 0..3 {
        let mut y: Vec<f64> = (0..taps).map(|i| s.b[co * taps + i] + lambda * prior[co * taps + i]).collect();
        for i in 0..taps {
            let mut v = y[i];
            for k in 0..i {
                v -= m[i * taps + k] * y[k];
            }
            y[i] = v / m[i * taps + i];
        }
        for i in (0..taps).rev() {
            let mut v = y[i];
            for k in i + 1..taps {
                v -= m[k * taps + i] * y[k];
            }
            y[i] = v / m[i * taps + i];
        }
        out[co * taps..(co + 1) * taps].copy_from_slice(&y);
    }
    Some(out)
}
