//! Colour rarity: how seldom a pixel's colour occurs in the footage under review, added to the
//! autoencoder's difference. Normal seabed, pipe and fouling make up nearly every pixel of an
//! inspection video, so the colours they take are common in it, and a crab, a sponge or a
//! rope's colour is rare — even where the autoencoder reconstructs the object well (objects
//! the size of the seabed's own texture, turbid water).
//!
//! A pixel's colour is taken relative to its surroundings (each channel over the channel's box
//! mean around it, radius [`RADIUS_FRACTION`] of the picture's width), so that the water's cast
//! and the lamps' falloff cancel; its log lightness and two log chroma ratios are binned
//! ([`BINS`]³ bins over ±[`RANGE`]); a histogram of the bins over frames spread over the
//! footage gives each bin's rarity, −ln p, which above the common colours' level
//! ([`COMMON_NATS`]) becomes difference units ([`UNITS_PER_NAT`] a nat). The detector adds it,
//! times the settings' weight, to the difference map before smoothing and the baseline. Chosen
//! on the validation dives and checked on the test dives (docs/method/novelty.md).

use super::mask::{box_blur, Map};
use super::TrainImage;

/// Bins per axis (lightness, red over green, blue over green).
pub const BINS: usize = 32;
/// Relative log colour covered per axis: ±RANGE (beyond it, the end bins).
pub const RANGE: f32 = 1.0;
/// Radius of the surroundings, as a fraction of the picture's width (24 pixels at 224).
pub const RADIUS_FRACTION: f32 = 24.0 / 224.0;
/// Rarity at or below this many nats (p ≥ e⁻⁶ ≈ 0.25 %) counts as common: 0.
pub const COMMON_NATS: f32 = 6.0;
/// Difference units (0–255 scale) per nat above the common level.
pub const UNITS_PER_NAT: f32 = 12.0;
/// The weight the shipped model's settings give the rarity map (chosen on the validation dives).
pub const DEFAULT_WEIGHT: f32 = 0.3;

/// ln(v + 4) for the channel values 0…255.
fn ln_lut() -> [f32; 256] {
    std::array::from_fn(|v| (v as f32 + 4.0).ln())
}

/// The bin of every pixel of an image.
fn bins_of(img: &TrainImage) -> Vec<u16> {
    let (w, h) = (img.width, img.height);
    let plane = w * h;
    let radius = ((w as f32 * RADIUS_FRACTION).round() as usize).max(1);
    let lut = ln_lut();
    // ln of each channel and ln of its box mean around each pixel.
    let rel: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            let px = &img.planar[c * plane..(c + 1) * plane];
            let m = Map { width: w, height: h, data: px.iter().map(|&v| v as f32).collect() };
            let b = box_blur(&m, radius);
            px.iter().zip(&b.data).map(|(&v, &mean)| lut[v as usize] - (mean + 4.0).ln()).collect()
        })
        .collect();
    let q = |v: f32| (((v + RANGE) / (2.0 * RANGE) * BINS as f32) as isize).clamp(0, BINS as isize - 1) as usize;
    (0..plane)
        .map(|i| {
            let (r, g, b) = (rel[0][i], rel[1][i], rel[2][i]);
            (q((r + g + b) / 3.0) * BINS * BINS + q(r - g) * BINS + q(b - g)) as u16
        })
        .collect()
}

/// The mean count of each bin's 3×3×3 neighbourhood (within the cube).
fn smooth_bins(hist: &[u64]) -> Vec<f64> {
    let at = |l: usize, u: usize, v: usize| hist[l * BINS * BINS + u * BINS + v] as f64;
    let near = |i: usize| i.saturating_sub(1)..(i + 2).min(BINS);
    let mut out = vec![0.0; hist.len()];
    for l in 0..BINS {
        for u in 0..BINS {
            for v in 0..BINS {
                let (mut sum, mut n) = (0.0, 0.0);
                for a in near(l) {
                    for b in near(u) {
                        for c in near(v) {
                            sum += at(a, b, c);
                            n += 1.0;
                        }
                    }
                }
                out[l * BINS * BINS + u * BINS + v] = sum / n;
            }
        }
    }
    out
}

/// Each colour bin's rarity in difference units, learnt from frames spread over the footage.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourRarity {
    table: Vec<f32>,
}

impl ColourRarity {
    /// Learns the table from images of the footage (model size). `None` without images.
    pub fn learn(images: &[&TrainImage]) -> Option<Self> {
        use rayon::prelude::*;
        if images.is_empty() {
            return None;
        }
        let hist = images
            .par_iter()
            .map(|img| {
                let mut h = vec![0u64; BINS * BINS * BINS];
                for b in bins_of(img) {
                    h[b as usize] += 1;
                }
                h
            })
            .reduce(
                || vec![0u64; BINS * BINS * BINS],
                |mut a, b| {
                    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                    a
                },
            );
        // Each bin's count shared with its neighbours (±1 bin on each axis): from a few dozen
        // frames, normal colours between the ones seen would otherwise read as rare.
        let hist = smooth_bins(&hist);
        let total = hist.iter().sum::<f64>();
        let table = hist.iter().map(|&n| ((-((n + 1.0) / total).ln()) as f32 - COMMON_NATS).max(0.0) * UNITS_PER_NAT).collect();
        Some(ColourRarity { table })
    }

    /// The rarity map of an image (model size, difference units, not yet weighted).
    pub fn map(&self, img: &TrainImage) -> Map {
        let data = bins_of(img).into_iter().map(|b| self.table[b as usize].min(255.0)).collect();
        Map { width: img.width, height: img.height, data }
    }

    /// Adds `weight` × the rarity map of `img` to a difference map of the same size.
    pub fn add_to(&self, diff: &mut Map, img: &TrainImage, weight: f32) {
        for (d, r) in diff.data.iter_mut().zip(self.map(img).data) {
            *d = (*d + weight * r).min(255.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A greenish seabed with a mild brightness gradient (the lamps' falloff) and texture, and
    /// optionally a red square at (x, y).
    fn seabed(seed: u32, square: Option<(usize, usize)>) -> TrainImage {
        let (w, h) = (64, 48);
        let mut planar = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let t = ((x as u32 * 7 + y as u32 * 13 + seed * 31) % 17) as f32;
                let light = 0.7 + 0.3 * (1.0 - x as f32 / w as f32);
                let mut rgb = [60.0 + t, 110.0 + t, 100.0 + t].map(|v| v * light);
                if let Some((sx, sy)) = square {
                    if (sx..sx + 6).contains(&x) && (sy..sy + 6).contains(&y) {
                        rgb = [170.0, 50.0, 40.0];
                    }
                }
                for c in 0..3 {
                    planar[c * w * h + y * w + x] = rgb[c] as u8;
                }
            }
        }
        TrainImage { width: w, height: h, planar, time_s: None }
    }

    #[test]
    fn a_colour_rare_in_the_footage_stands_out_and_the_seabed_does_not() {
        // 200 frames of seabed, one with a red square: the square is rare, the seabed common,
        // whatever its brightness across the picture (away from the square's surroundings,
        // whose colour is taken relative to a mean the square is part of).
        let frames: Vec<TrainImage> = (0..200).map(|i| seabed(i, (i == 5).then_some((30, 20)))).collect();
        let refs: Vec<&TrainImage> = frames.iter().collect();
        let r = ColourRarity::learn(&refs).unwrap();
        let m = r.map(&frames[5]);
        let at = |x: usize, y: usize| m.data[y * m.width + x];
        assert!(at(32, 22) > 30.0, "square {}", at(32, 22));
        let seabed_max = (0..m.height)
            .flat_map(|y| (0..m.width).map(move |x| (x, y)))
            .filter(|&(x, y)| !(22..44).contains(&x) || !(12..34).contains(&y))
            .map(|(x, y)| at(x, y))
            .fold(0.0f32, f32::max);
        assert_eq!(seabed_max, 0.0, "the seabed is common");
        // In a frame without it, nothing is rare; adding keeps the map's size and caps at 255.
        let mut d = Map { width: 64, height: 48, data: vec![250.0; 64 * 48] };
        r.add_to(&mut d, &frames[5], 1.0);
        assert_eq!(d.data.len(), 64 * 48);
        assert!(d.data.iter().all(|&v| v <= 255.0) && d.data[22 * 64 + 32] == 255.0);
        assert!(r.map(&frames[6]).data.iter().all(|&v| v == 0.0));
        assert!(ColourRarity::learn(&[]).is_none());
    }
}
