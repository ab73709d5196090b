//! Global image motion between two analysed frames: the camera moves with the ROV, so an object
//! lying still on the seabed moves across the picture. Estimated as the integer shift that
//! minimises the mean absolute difference of grey thumbnails, coarse to fine: a wide search on
//! a 40-pixel wide thumbnail, then ±2 pixels on each finer level up to 320 pixels wide. The
//! thumbnails are high-passed (less their local mean) so that what the camera carries along —
//! its light cone and the veiling of the water, brighter in the middle and fading with range —
//! does not pull the estimate to zero; what is left is the texture of the seabed.

use crate::ingest::Frame;
use crate::novelty::bank::{Ground, View};
use crate::novelty::mask::Mask;
use crate::novelty::TrainImage;

/// A high-passed grey image of a frame, at several scales (finest first).
#[derive(Clone, Debug)]
pub struct Thumb {
    levels: Vec<Grey>,
    /// Source pixels per finest-level pixel (x, y).
    scale: (f64, f64),
}

#[derive(Clone, Debug)]
struct Grey {
    w: usize,
    h: usize,
    data: Vec<f32>,
    /// Weight of each pixel, 1 or 0 (None: all count): burned-in overlays stay put while the
    /// seabed moves and would pull the estimate to zero.
    weight: Option<Vec<f32>>,
    /// Sum of the weights.
    counted: f32,
}

/// The thumbnail pixels an exclusion mask leaves out, for frames of one size (computed once).
#[derive(Clone, Debug)]
pub struct ThumbExclusion {
    frame: (u32, u32),
    weight: Vec<f32>,
}

impl ThumbExclusion {
    /// For `frame_w`×`frame_h` frames, from a mask of the picture at any size. A thumbnail
    /// pixel is left out when the mask is set near it (the local mean taken away around the
    /// overlay carries it too). None when the mask is empty.
    pub fn new(m: &Mask, frame_w: u32, frame_h: u32) -> Option<Self> {
        if m.count() == 0 {
            return None;
        }
        let (fine_w, fine_h) = fine_size(frame_w as usize, frame_h as usize);
        let near = HIGH_PASS_R as isize + 1;
        let mut weight = vec![1.0f32; fine_w * fine_h];
        for my in 0..m.height {
            for mx in 0..m.width {
                if !m.data[my * m.width + mx] {
                    continue;
                }
                let (tx0, tx1) = (mx * fine_w / m.width, ((mx + 1) * fine_w).div_ceil(m.width));
                let (ty0, ty1) = (my * fine_h / m.height, ((my + 1) * fine_h).div_ceil(m.height));
                for ty in (ty0 as isize - near).max(0)..(ty1 as isize + near).min(fine_h as isize) {
                    for tx in (tx0 as isize - near).max(0)..(tx1 as isize + near).min(fine_w as isize) {
                        weight[ty as usize * fine_w + tx as usize] = 0.0;
                    }
                }
            }
        }
        Some(ThumbExclusion { frame: (frame_w, frame_h), weight })
    }

    /// Whether it was made for frames of this size.
    pub fn fits(&self, f: &Frame) -> bool {
        self.frame == (f.width, f.height)
    }
}

/// Size of the finest level for a `fw`×`fh` frame.
fn fine_size(fw: usize, fh: usize) -> (usize, usize) {
    let fine_w = FINE_W.min(fw.max(1));
    (fine_w, ((fh as f64 * fine_w as f64 / fw.max(1) as f64).round() as usize).max(1))
}

/// Sum of |a − b| and of the weights wa·wb over four rows, eight lanes at a time.
fn weighted_sad(a: &[f32], b: &[f32], wa: &[f32], wb: &[f32]) -> (f32, f32) {
    let (mut s, mut n) = ([0.0f32; 8], [0.0f32; 8]);
    let chunks = a.chunks_exact(8).zip(b.chunks_exact(8)).zip(wa.chunks_exact(8)).zip(wb.chunks_exact(8));
    for (((p, q), u), v) in chunks {
        for k in 0..8 {
            let m = u[k] * v[k];
            s[k] += (p[k] - q[k]).abs() * m;
            n[k] += m;
        }
    }
    let r = a.len() / 8 * 8;
    let (mut ts, mut tn): (f32, f32) = (s.iter().sum(), n.iter().sum());
    for k in r..a.len() {
        let m = wa[k] * wb[k];
        ts += (a[k] - b[k]).abs() * m;
        tn += m;
    }
    (ts, tn)
}

/// Sum of |a − b|, eight lanes at a time.
fn sad(a: &[f32], b: &[f32]) -> f32 {
    let mut s = [0.0f32; 8];
    for (p, q) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            s[k] += (p[k] - q[k]).abs();
        }
    }
    let r = a.len() / 8 * 8;
    s.iter().sum::<f32>() + a[r..].iter().zip(&b[r..]).map(|(p, q)| (p - q).abs()).sum::<f32>()
}

/// Width of the coarsest level and of the finest: 160 pixels finds the shift as well as 320 did
/// for a fraction of the CPU (docs/results/).
const COARSE_W: usize = 40;
const FINE_W: usize = 160;
/// Radius (finest-level pixels) of the local mean taken away.
const HIGH_PASS_R: usize = 6;
/// Coarse search radius as a fraction of the thumbnail's size (a quarter of the picture
/// between two analysed frames is already a fast pass).
const SEARCH_FRACTION: f64 = 0.25;
/// The best coarse shift must beat the mean over the search window by this fraction, or the
/// picture has too little texture to tell (turbid water, bare sand) and there is no estimate.
const MIN_CONTRAST: f32 = 0.08;
/// A shift between frames spread over the footage (seconds apart, where the bank asks whether
/// two saw the same ground) counts only when the best coarse shift beats the window's mean by
/// this fraction, the picture has this much texture (the window's mean difference, grey
/// levels: murky water's thumbnails are nearly flat and every shift matches), and the shift is
/// inside the search window; otherwise the frames are taken to show different ground.
const GROUND_MIN_CONTRAST: f32 = 0.3;
const GROUND_MIN_TEXTURE: f32 = 1.0;
/// Spread frames either side of a pair whose mean is taken as what stays in the picture.
const PATTERN_REACH: usize = 8;
/// Frames whose difference once the picture they share is taken away is below this share of
/// their own are taken to show the same ground from the same place.
const STILL_SHARE: f32 = 0.45;
/// At least this fraction of the thumbnail must overlap for a shift to count.
const MIN_OVERLAP: f64 = 0.4;

/// Motion from one frame to the next: content at (x, y) moved to (x + dx, y + dy), in source
/// pixels, with the residual mean absolute grey difference at that shift (0–255).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shift {
    pub dx: f64,
    pub dy: f64,
    pub residual: f32,
}

impl Thumb {
    pub fn from_frame(f: &Frame) -> Self {
        Self::from_frame_excluding(f, None)
    }

    /// The thumbnail with the pixels of `exclude` left out.
    pub fn from_frame_excluding(f: &Frame, exclude: Option<&ThumbExclusion>) -> Self {
        let (fw, fh) = (f.width as usize, f.height as usize);
        let (fine_w, fine_h) = fine_size(fw, fh);
        let mut fine = Grey::from_rgb(&f.rgb, fw, fh, fine_w, fine_h).high_pass(HIGH_PASS_R);
        if let Some(e) = exclude.filter(|e| e.fits(f)) {
            fine.counted = e.weight.iter().sum();
            fine.weight = Some(e.weight.clone());
        }
        let mut levels = vec![fine];
        while levels.last().is_some_and(|l| l.w / 2 >= COARSE_W && l.h >= 8) {
            let next = levels.last().expect("a level").half();
            levels.push(next);
        }
        Thumb { levels, scale: (fw as f64 / fine_w as f64, fh as f64 / fine_h as f64) }
    }

    /// The thumbnail less `pattern` (a finest-level image of its size), levels rebuilt.
    fn less(&self, pattern: &[f32]) -> Thumb {
        let fine = &self.levels[0];
        let data = fine.data.iter().zip(pattern).map(|(v, p)| v - p).collect();
        let mut levels = vec![Grey { data, ..fine.clone() }];
        while levels.len() < self.levels.len() {
            let next = levels.last().expect("a level").half();
            levels.push(next);
        }
        Thumb { levels, scale: self.scale }
    }
}

impl Grey {
    /// Box-averaged grey image of an RGB frame.
    fn from_rgb(rgb: &[u8], fw: usize, fh: usize, w: usize, h: usize) -> Self {
        let mut data = vec![0.0f32; w * h];
        let mut count = vec![0u32; w * h];
        // The source columns of each thumbnail column: a run, as x·w/fw does not decrease.
        let mut runs: Vec<(usize, usize)> = vec![(0, 0); w];
        for x in 0..fw {
            let tx = (x * w / fw.max(1)).min(w - 1);
            if runs[tx].1 == runs[tx].0 {
                runs[tx].0 = x;
            }
            runs[tx].1 = x + 1;
        }
        for y in 0..fh {
            let ty = (y * h / fh.max(1)).min(h - 1);
            let (row, counts) = (&mut data[ty * w..(ty + 1) * w], &mut count[ty * w..(ty + 1) * w]);
            let src = &rgb[y * fw * 3..(y + 1) * fw * 3];
            // Each run's pixels added in order onto the cell, as pixel by pixel (the same sums).
            for ((cell, n), &(a, b)) in row.iter_mut().zip(counts.iter_mut()).zip(&runs) {
                let mut s = *cell;
                for p in src[a * 3..b * 3].chunks_exact(3) {
                    s += 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                }
                *cell = s;
                *n += (b - a) as u32;
            }
        }
        for (d, &c) in data.iter_mut().zip(&count) {
            *d /= c.max(1) as f32;
        }
        Grey { w, h, data, weight: None, counted: (w * h) as f32 }
    }

    /// The image less its (2r+1)² box mean.
    fn high_pass(&self, r: usize) -> Grey {
        let (w, h) = (self.w, self.h);
        // Summed-area table.
        let mut sat = vec![0.0f64; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += self.data[y * w + x] as f64;
                sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
            }
        }
        let mut data = vec![0.0f32; w * h];
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let sum = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0] + sat[y0 * (w + 1) + x0];
                let mean = sum / ((y1 - y0) * (x1 - x0)) as f64;
                data[y * w + x] = self.data[y * w + x] - mean as f32;
            }
        }
        Grey { w, h, data, weight: self.weight.clone(), counted: self.counted }
    }

    fn half(&self) -> Grey {
        let (w, h) = ((self.w / 2).max(1), (self.h / 2).max(1));
        let mut data = vec![0.0f32; w * h];
        let mut weight = self.weight.as_ref().map(|_| vec![1.0f32; w * h]);
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                let mut n = 0.0;
                for yy in 2 * y..(2 * y + 2).min(self.h) {
                    for xx in 2 * x..(2 * x + 2).min(self.w) {
                        s += self.data[yy * self.w + xx];
                        n += 1.0;
                        if let (Some(v), Some(src)) = (weight.as_mut(), self.weight.as_ref()) {
                            v[y * w + x] = v[y * w + x].min(src[yy * self.w + xx]);
                        }
                    }
                }
                data[y * w + x] = s / n;
            }
        }
        let counted = weight.as_ref().map_or((w * h) as f32, |v| v.iter().sum());
        Grey { w, h, data, weight, counted }
    }

    /// Mean absolute difference between `self` at (x, y) and `next` at (x + dx, y + dy) over
    /// their overlap, or None when the overlap is too small.
    fn mad(&self, next: &Grey, dx: isize, dy: isize) -> Option<f32> {
        let (w, h) = (self.w as isize, self.h as isize);
        let (x0, x1) = (0.max(-dx), w.min(w - dx));
        let (y0, y1) = (0.max(-dy), h.min(h - dy));
        if x1 <= x0 || y1 <= y0 {
            return None;
        }
        let n = ((x1 - x0) * (y1 - y0)) as usize;
        if (n as f64) < MIN_OVERLAP * (self.w * self.h) as f64 {
            return None;
        }
        let rows =
            |y: isize| ((y * w + x0) as usize..(y * w + x1) as usize, ((y + dy) * w + x0 + dx) as usize..((y + dy) * w + x1 + dx) as usize);
        match (&self.weight, &next.weight) {
            (Some(wa), Some(wb)) => {
                let (mut s, mut n) = (0.0f32, 0.0f32);
                for y in y0..y1 {
                    let (ra, rb) = rows(y);
                    let (ds, dn) = weighted_sad(&self.data[ra.clone()], &next.data[rb.clone()], &wa[ra], &wb[rb]);
                    s += ds;
                    n += dn;
                }
                if n < MIN_OVERLAP as f32 * self.counted.min(next.counted) || n == 0.0 {
                    return None;
                }
                Some(s / n)
            }
            _ => {
                let mut s = 0.0f32;
                for y in y0..y1 {
                    let (ra, rb) = rows(y);
                    s += sad(&self.data[ra], &next.data[rb]);
                }
                Some(s / n as f32)
            }
        }
    }

    /// The best shift within the window, its residual, how much better it is than the
    /// window's mean (0: a flat surface, nothing to go by; 1: a sharp minimum), and that mean.
    fn best_shift(&self, next: &Grey, cx: isize, cy: isize, rx: isize, ry: isize) -> Option<(isize, isize, f32, f32, f32)> {
        let mut best: Option<(isize, isize, f32)> = None;
        let (mut sum, mut n) = (0.0f64, 0usize);
        for dy in cy - ry..=cy + ry {
            for dx in cx - rx..=cx + rx {
                if let Some(v) = self.mad(next, dx, dy) {
                    sum += v as f64;
                    n += 1;
                    // Ties go to the smaller shift (flat, textureless water).
                    let better = match best {
                        None => true,
                        Some((bx, by, bv)) => v < bv - 1e-6 || ((v - bv).abs() <= 1e-6 && dx.abs() + dy.abs() < bx.abs() + by.abs()),
                    };
                    if better {
                        best = Some((dx, dy, v));
                    }
                }
            }
        }
        let (x, y, v) = best?;
        let mean = (sum / n as f64) as f32;
        Some((x, y, v, if mean > 0.0 { (mean - v) / mean } else { 0.0 }, mean))
    }
}

/// The global shift from `prev` to `next` (thumbnails of frames of the same size), or None
/// when no shift leaves enough of the picture to compare or the picture is too flat to tell.
pub fn estimate_shift(prev: &Thumb, next: &Thumb) -> Option<Shift> {
    best_match(prev, next).filter(|m| m.contrast >= MIN_CONTRAST).map(|m| m.shift)
}

/// The best shift between two thumbnails and how far it can be trusted.
#[derive(Clone, Copy, Debug)]
struct Match {
    shift: Shift,
    /// How far the best coarse shift's difference lies below the mean over the search window.
    contrast: f32,
    /// That mean (grey levels): what the picture's texture makes of a wrong shift.
    window_mean: f32,
    /// The best coarse shift lies on the search window's border: the true one may lie beyond.
    at_border: bool,
}

fn best_match(prev: &Thumb, next: &Thumb) -> Option<Match> {
    if prev.levels.len() != next.levels.len() || prev.levels[0].w != next.levels[0].w || prev.levels[0].h != next.levels[0].h {
        return None;
    }
    let coarsest = prev.levels.len() - 1;
    let c = &prev.levels[coarsest];
    let rx = ((c.w as f64 * SEARCH_FRACTION) as isize).max(1);
    let ry = ((c.h as f64 * SEARCH_FRACTION) as isize).max(1);
    let (mut x, mut y, mut residual, contrast, window_mean) = c.best_shift(&next.levels[coarsest], 0, 0, rx, ry)?;
    let at_border = x.abs() == rx || y.abs() == ry;
    // (Below the tracker's contrast the finer levels are not searched: no estimate anyway.)
    if contrast >= MIN_CONTRAST {
        for l in (0..coarsest).rev() {
            (x, y, residual, _, _) = prev.levels[l].best_shift(&next.levels[l], 2 * x, 2 * y, 2, 2)?;
        }
    }
    Some(Match { shift: Shift { dx: x as f64 * prev.scale.0, dy: y as f64 * prev.scale.1, residual }, contrast, window_mean, at_border })
}

/// For each pair of consecutive `thumbs`, the mean of the finest levels of the frames within
/// [`PATTERN_REACH`] of it (those present, all of one size), or None where fewer than three
/// are: with two, taking it away leaves each frame half of the other.
fn fixed_patterns(thumbs: &[Option<Thumb>]) -> Vec<Option<Vec<f32>>> {
    let size = thumbs.iter().flatten().map(|t| (t.levels[0].w, t.levels[0].h)).next();
    let Some((w, h)) = size else {
        return vec![None; thumbs.len().saturating_sub(1)];
    };
    (1..thumbs.len())
        .map(|k| {
            let around: Vec<&Grey> = thumbs[k.saturating_sub(PATTERN_REACH + 1)..(k + PATTERN_REACH + 1).min(thumbs.len())]
                .iter()
                .filter_map(|t| t.as_ref().map(|t| &t.levels[0]).filter(|g| (g.w, g.h) == (w, h)))
                .collect();
            if around.len() < 3 {
                return None;
            }
            let mut mean = vec![0.0f32; w * h];
            for g in &around {
                for (m, v) in mean.iter_mut().zip(&g.data) {
                    *m += v;
                }
            }
            let n = around.len() as f32;
            mean.iter_mut().for_each(|m| *m /= n);
            Some(mean)
        })
        .collect()
}

/// Where each of `images` (frames spread over the footage, of one size, in time order) looked,
/// for the memory bank ([`crate::novelty::bank`]): the camera motion between consecutive ones
/// measured as between analysed frames (`exclude`, the overlay, left out), a run broken where
/// it cannot be measured (too far apart, too flat to tell).
pub fn ground_of(images: &[&TrainImage], exclude: Option<&Mask>) -> Ground {
    let Some(first) = images.first() else {
        return Ground { width: 0.0, height: 0.0, views: Vec::new() };
    };
    let (w, h) = (first.width, first.height);
    let thumbs: Vec<Option<Thumb>> = {
        use rayon::prelude::*;
        let skip = exclude.and_then(|m| ThumbExclusion::new(m, w as u32, h as u32));
        images
            .par_iter()
            .map(|img| {
                ((img.width, img.height) == (w, h)).then(|| {
                    let plane = w * h;
                    let rgb = (0..plane).flat_map(|i| [img.planar[i], img.planar[plane + i], img.planar[2 * plane + i]]).collect();
                    let f = Frame { index: 0, time_s: img.time_s.unwrap_or(0.0), width: w as u32, height: h as u32, rgb };
                    Thumb::from_frame_excluding(&f, skip.as_ref())
                })
            })
            .collect()
    };
    // What stays at one place in the picture (the lamps' hotspot and falloff, haze, lit
    // particles near the lens, a pipe followed along its length) beats a faint seabed at zero
    // shift. It is in the mean of the high-passed thumbnails around each pair, where the
    // seabed is blurred if the camera moved; matched less that mean, a passing camera's seabed
    // is what is left, and a still camera's frames leave little (noise, fauna moving).
    let patterns = fixed_patterns(&thumbs);
    let gated = |m: &Match| m.contrast >= GROUND_MIN_CONTRAST && m.window_mean >= GROUND_MIN_TEXTURE && !m.at_border;
    let mut views = Vec::with_capacity(images.len());
    let (mut run, mut x, mut y) = (0usize, 0.0f64, 0.0f64);
    for (k, img) in images.iter().enumerate() {
        if k > 0 {
            let pair = thumbs[k - 1].as_ref().zip(thumbs[k].as_ref());
            let raw = pair.and_then(|(a, b)| best_match(a, b));
            let less = pair.zip(patterns[k - 1].as_ref()).and_then(|((a, b), p)| best_match(&a.less(p), &b.less(p)));
            let shift = match (raw, less) {
                // Little left once the picture the frames share is taken away: the camera
                // stayed (what is left to match is fauna moving, noise), as the frames say.
                (Some(r), Some(l)) if gated(&r) && l.window_mean < STILL_SHARE * r.window_mean => Some(r.shift),
                (_, Some(l)) if gated(&l) => Some(l.shift),
                // Nothing to go by once it is taken away: the frames as they are.
                (Some(r), _) if gated(&r) => Some(r.shift),
                _ => None,
            };
            match shift {
                // Content moved by the shift: the camera the other way.
                Some(s) => (x, y) = (x - s.dx, y - s.dy),
                None => (run, x, y) = (run + 1, 0.0, 0.0),
            }
        }
        views.push(View { time_s: img.time_s.unwrap_or(k as f64), run, x, y });
    }
    Ground { width: w as f64, height: h as f64, views }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thumbnail's cells, summed a run of source columns at a time, hold exactly the sums
    /// pixel by pixel gave (the tracker's shifts, and so every track, depend on them).
    #[test]
    fn thumbnails_add_each_run_of_columns_as_pixel_by_pixel() {
        let reference = |rgb: &[u8], fw: usize, fh: usize, w: usize, h: usize| -> Vec<f32> {
            let mut data = vec![0.0f32; w * h];
            let mut count = vec![0u32; w * h];
            let xmap: Vec<usize> = (0..fw).map(|x| (x * w / fw.max(1)).min(w - 1)).collect();
            for y in 0..fh {
                let ty = (y * h / fh.max(1)).min(h - 1);
                for (p, &tx) in rgb[y * fw * 3..(y + 1) * fw * 3].chunks_exact(3).zip(&xmap) {
                    data[ty * w + tx] += 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                    count[ty * w + tx] += 1;
                }
            }
            data.iter().zip(&count).map(|(d, &c)| d / c.max(1) as f32).collect()
        };
        for (fw, fh) in [(640usize, 480usize), (643, 481), (1920, 1080), (161, 7)] {
            let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| (i.wrapping_mul(2_654_435_761) >> 7) as u8).collect();
            let (w, h) = fine_size(fw, fh);
            let ours = Grey::from_rgb(&rgb, fw, fh, w, h);
            assert_eq!(ours.data, reference(&rgb, fw, fh, w, h), "{fw}x{fh}");
        }
    }

    /// Value noise: a hash of the integer lattice, interpolated bilinearly (seabed-like texture).
    fn noise(u: f64, v: f64) -> f64 {
        let h = |x: i64, y: i64| {
            let mut z = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
            z ^= z >> 29;
            z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            (z >> 40) as f64 / (1u64 << 24) as f64
        };
        let (x0, y0) = (u.floor(), v.floor());
        let (tx, ty) = (u - x0, v - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        (h(x0, y0) * (1.0 - tx) + h(x0 + 1, y0) * tx) * (1.0 - ty) + (h(x0, y0 + 1) * (1.0 - tx) + h(x0 + 1, y0 + 1) * tx) * ty
    }

    /// A textured frame whose content is offset by (ox, oy) pixels, under a light cone that
    /// stays with the camera.
    pub(crate) fn textured(w: u32, h: u32, ox: i64, oy: i64) -> Frame {
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let (u, v) = ((x - ox) as f64, (y - oy) as f64);
                let light = 1.0 - 0.5 * (((x as f64 / w as f64) - 0.5).powi(2) + ((y as f64 / h as f64) - 0.5).powi(2));
                let g = light * (60.0 + 120.0 * noise(u / 7.0, v / 7.0) + 40.0 * noise(u / 31.0, v / 31.0));
                let i = ((y * w as i64 + x) * 3) as usize;
                rgb[i..i + 3].fill(g.clamp(0.0, 255.0) as u8);
            }
        }
        Frame { index: 0, time_s: 0.0, width: w, height: h, rgb }
    }

    /// The model-size image of a frame, at a time.
    fn image(f: &Frame, time_s: f64) -> TrainImage {
        TrainImage { time_s: Some(time_s), ..TrainImage::from_frame(f, f.width as usize, f.height as usize) }
    }

    /// Spread frames of a camera moving steadily are one run placed by their shifts; a jump
    /// beyond the search and a frame with nothing to go by (flat, murky water: every shift
    /// matches) break the run, so the frames either side count as other ground.
    #[test]
    fn the_ground_of_spread_frames_follows_the_camera_and_breaks_where_it_cannot() {
        let moving: Vec<TrainImage> = (0..5).map(|k| image(&textured(224, 224, 0, 12 * k), k as f64)).collect();
        let refs: Vec<&TrainImage> = moving.iter().collect();
        let g = ground_of(&refs, None);
        assert_eq!((g.width, g.height, g.views.len()), (224.0, 224.0, 5));
        assert!(g.views.iter().all(|v| v.run == 0), "{:?}", g.views);
        for (k, v) in g.views.iter().enumerate() {
            // Content moved down: the camera up.
            assert!(v.x.abs() <= 2.0 && (v.y + 12.0 * k as f64).abs() <= 2.0 * k as f64 + 2.0, "{k}: {v:?}");
            assert_eq!(v.time_s, k as f64);
        }
        let flat = TrainImage { width: 224, height: 224, planar: vec![90; 3 * 224 * 224], time_s: Some(5.0) };
        let far = image(&textured(224, 224, 200, 48), 6.0);
        let mut broken: Vec<&TrainImage> = refs.clone();
        broken.extend([&far, &flat]);
        let runs: Vec<usize> = ground_of(&broken, None).views.iter().map(|v| v.run).collect();
        assert_eq!(runs, vec![0, 0, 0, 0, 0, 1, 2]);
    }

    /// A faint seabed offset by (ox, oy) under a strong texture that stays in the picture (lit
    /// particles near the lens, a pipe along the track), with the camera's noise (`seed`), plus
    /// `blob` (a bright square that moves on its own, at its top-left corner) when given.
    fn under_fixed_texture(ox: i64, oy: i64, blob: Option<(i64, i64)>, seed: u64) -> Frame {
        let mut rng = crate::rng::Rng::new(seed);
        let (w, h) = (224i64, 224i64);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h {
            for x in 0..w {
                let seabed = 25.0 * noise((x - ox) as f64 / 7.0, (y - oy) as f64 / 7.0);
                let fixed = 40.0 * noise(x as f64 / 3.0 + 1000.0, y as f64 / 3.0 + 1000.0);
                let inside = blob.is_some_and(|(bx, by)| (bx..bx + 20).contains(&x) && (by..by + 12).contains(&y));
                let g = if inside { 230.0 } else { 80.0 + seabed + fixed } + rng.range(-6.0, 6.0);
                let i = ((y * w + x) * 3) as usize;
                rgb[i..i + 3].fill(g.clamp(0.0, 255.0) as u8);
            }
        }
        Frame { index: 0, time_s: 0.0, width: w as u32, height: h as u32, rgb }
    }

    /// A texture that stays in the picture while the seabed passes beneath it wins the frames'
    /// match at zero shift; the ground is measured on what is left once the picture the frames
    /// share is taken away, so the passing camera does not look as if it dwelt. A still camera
    /// with an animal crossing stays still (the animal is what the difference holds then).
    #[test]
    fn a_texture_that_stays_in_the_picture_does_not_make_a_passing_camera_dwell() {
        let frames: Vec<Frame> = (0..12).map(|k| under_fixed_texture(0, 24 * k, None, k as u64)).collect();
        let raw = estimate_shift(&Thumb::from_frame(&frames[0]), &Thumb::from_frame(&frames[1])).expect("a shift");
        assert_eq!((raw.dx, raw.dy), (0.0, 0.0), "the fixed texture should win the plain match: {raw:?}");
        let images: Vec<TrainImage> = frames.iter().enumerate().map(|(k, f)| image(f, k as f64)).collect();
        let g = ground_of(&images.iter().collect::<Vec<_>>(), None);
        assert!(g.views.iter().all(|v| v.run == 0), "{:?}", g.views);
        let last = g.views.last().expect("views");
        assert!(last.x.abs() <= 4.0 && (last.y + 264.0).abs() <= 12.0, "the camera moved 264 px up, measured {last:?}");
        assert!(g.dwelling() < 1.0, "the first and last views share no ground");

        let still: Vec<TrainImage> =
            (0..12).map(|k| image(&under_fixed_texture(0, 0, Some((20 + 12 * k, 100)), 100 + k as u64), k as f64)).collect();
        let g = ground_of(&still.iter().collect::<Vec<_>>(), None);
        assert_eq!(g.dwelling(), 1.0, "{:?}", g.views);
        assert!(g.views.iter().all(|v| v.x.abs() <= 2.0 && v.y.abs() <= 2.0), "{:?}", g.views);
    }

    #[test]
    fn recovers_a_known_camera_shift() {
        let a = Thumb::from_frame(&textured(640, 480, 0, 0));
        for (ox, oy) in [(0i64, 0i64), (0, 40), (24, -32), (-60, 80)] {
            let b = Thumb::from_frame(&textured(640, 480, ox, oy));
            let s = estimate_shift(&a, &b).expect("a shift");
            assert!((s.dx - ox as f64).abs() <= 2.0 && (s.dy - oy as f64).abs() <= 2.0, "({ox}, {oy}) estimated as {s:?}");
        }
    }

    #[test]
    fn a_burned_in_overlay_does_not_pin_the_estimate_to_zero() {
        // A bright static text band over the top and bottom of a faint (turbid) moving seabed.
        let overlay = |mut f: Frame| {
            for v in f.rgb.iter_mut() {
                *v = (100.0 + (*v as f64 - 100.0) * 0.1) as u8;
            }
            for y in (0..40).chain(440..480) {
                for x in 0..640 {
                    if (x / 6 + y / 9) % 3 == 0 {
                        let i = (y * 640 + x) * 3;
                        f.rgb[i..i + 3].fill(250);
                    }
                }
            }
            f
        };
        let mut mask = Mask::new(64, 48);
        for y in (0..4).chain(44..48) {
            for x in 0..64 {
                mask.data[y * 64 + x] = true;
            }
        }
        let ex = ThumbExclusion::new(&mask, 640, 480).expect("a mask");
        let a = Thumb::from_frame_excluding(&overlay(textured(640, 480, 0, 0)), Some(&ex));
        let b = Thumb::from_frame_excluding(&overlay(textured(640, 480, 0, 36)), Some(&ex));
        let s = estimate_shift(&a, &b).expect("a shift");
        assert!(s.dx.abs() <= 2.0 && (s.dy - 36.0).abs() <= 2.0, "estimated as {s:?}");
    }

    #[test]
    fn a_featureless_picture_gives_no_estimate() {
        let flat = Frame { index: 0, time_s: 0.0, width: 320, height: 240, rgb: vec![90; 320 * 240 * 3] };
        let t = Thumb::from_frame(&flat);
        assert_eq!(estimate_shift(&t, &t), None);
    }
}
