//! Suspended particles (marine snow, sediment stirred up by the ROV) in the footage: how many
//! small bright specks a frame holds. Lit by the lamps they are the brightest small things in
//! the picture, the autoencoder redraws none of them, and where they are many the threshold is
//! set by them and objects hide among them — so the review measures them and says so.
//!
//! A speck is a connected group of pixels (8-connected) at least [`SPECK_CONTRAST`] grey levels
//! brighter than the mean of the [`BACKGROUND_RADIUS`] window around it, of at most
//! [`SPECK_MAX_AREA`] pixels and [`SPECK_MAX_SIDE`] on a side, counted on the grey image
//! reduced to about [`WORK_WIDTH`] pixels wide (so a speck is the same size whatever the
//! camera's resolution), outside the burned-in overlay (text strokes are small and bright too).

use serde::Serialize;

use super::mask::{box_blur, labelled, Grey, Map, Mask};

/// Width (pixels) frames are reduced to before counting: by a whole factor, averaging blocks.
pub const WORK_WIDTH: usize = 640;
/// Half-width of the window the background is the mean of.
pub const BACKGROUND_RADIUS: usize = 4;
/// Grey levels above the background a speck's pixels are.
pub const SPECK_CONTRAST: f32 = 12.0;
/// Largest speck, pixels (at the working size).
pub const SPECK_MAX_AREA: usize = 36;
/// Largest side of a speck's box, pixels (at the working size).
pub const SPECK_MAX_SIDE: usize = 9;
/// Frames an estimate counts the specks of, at most.
pub const SAMPLE_FRAMES: usize = 48;
/// Cells a side of the grid specks are counted in.
pub const GRID: usize = 6;

/// Median specks a frame above which the particles are heavy, and above which light.
pub const HEAVY_SPECKS: f32 = 15.0;
pub const LIGHT_SPECKS: f32 = 4.0;

/// How thick the particles are, from [`ParticleEstimate::specks_per_frame`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ParticleLevel {
    None,
    Light,
    Heavy,
}

impl std::fmt::Display for ParticleLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ParticleLevel::None => "none",
            ParticleLevel::Light => "light",
            ParticleLevel::Heavy => "heavy",
        })
    }
}

/// The particles of a set of frames spread over some footage.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ParticleEstimate {
    /// Specks a frame, the median over the frames.
    pub specks_per_frame: f32,
    pub level: ParticleLevel,
}

impl ParticleEstimate {
    /// The estimate from frames' grey images (any sizes; at most [`SAMPLE_FRAMES`] of them,
    /// evenly chosen, are counted), overlay pixels (`exclude`, at any size: it is scaled to each
    /// frame) left out; `None` without frames.
    pub fn of(greys: &[Grey], exclude: Option<&Mask>) -> Option<Self> {
        use rayon::prelude::*;
        let step = greys.len().div_ceil(SAMPLE_FRAMES).max(1);
        let mut counts: Vec<f32> = greys.par_iter().step_by(step).map(|g| specks_in(g, exclude)).collect();
        if counts.is_empty() {
            return None;
        }
        let m = median(&mut counts);
        Some(ParticleEstimate { specks_per_frame: m, level: level_of(m) })
    }
}

/// The level of `specks_per_frame`.
pub fn level_of(specks_per_frame: f32) -> ParticleLevel {
    if specks_per_frame > HEAVY_SPECKS {
        ParticleLevel::Heavy
    } else if specks_per_frame > LIGHT_SPECKS {
        ParticleLevel::Light
    } else {
        ParticleLevel::None
    }
}

/// The specks of one frame's grey image spread over the whole picture: the lower middle of the
/// counts in a [`GRID`]×[`GRID`] grid of cells ([`lower_middle_mean`]), times the cells. Specks packed in one place —
/// the bright spots of a fouled stretch of pipe, a shell bed, glints on an object — are
/// not suspended particles, which fill the water in front of the whole picture. Cells mostly
/// under the overlay are left out.
pub fn specks_in(grey: &Grey, exclude: Option<&Mask>) -> f32 {
    if grey.width == 0 || grey.height == 0 {
        return 0.0;
    }
    let work = reduced(grey);
    let (w, h) = (work.width, work.height);
    let background = box_blur(&work, BACKGROUND_RADIUS);
    let excluded = exclude.map(|m| m.resize(w, h));
    let is_excluded = |i: usize| excluded.as_ref().is_some_and(|m| m.data[i]);
    let mut bright = Mask::new(w, h);
    for (i, b) in bright.data.iter_mut().enumerate() {
        *b = work.data[i] - background.data[i] >= SPECK_CONTRAST && !is_excluded(i);
    }
    let (label, spans) = labelled(&bright);
    let mut area = vec![0usize; spans.len()];
    for &l in label.iter().filter(|&&l| l != 0) {
        area[l as usize - 1] += 1;
    }
    let cell = |x: usize, y: usize| (y * GRID / h) * GRID + x * GRID / w;
    let mut counts = vec![0usize; GRID * GRID];
    for (&(x0, y0, x1, y1), &a) in spans.iter().zip(&area) {
        if a <= SPECK_MAX_AREA && x1 - x0 <= SPECK_MAX_SIDE && y1 - y0 <= SPECK_MAX_SIDE {
            counts[cell((x0 + x1) / 2, (y0 + y1) / 2)] += 1;
        }
    }
    // Pixels of each cell outside the overlay (row by row: a cell's columns are runs).
    let mut open = vec![0usize; GRID * GRID];
    let col_of: Vec<usize> = (0..w).map(|x| x * GRID / w).collect();
    let mut widths = [0usize; GRID];
    col_of.iter().for_each(|&k| widths[k] += 1);
    for y in 0..h {
        let row = (y * GRID / h) * GRID;
        match &excluded {
            None => {
                for c in 0..GRID {
                    open[row + c] += widths[c];
                }
            }
            Some(m) => {
                for (x, &k) in col_of.iter().enumerate() {
                    open[row + k] += !m.data[y * w + x] as usize;
                }
            }
        }
    }
    let per_cell = (w * h) / (GRID * GRID);
    let mut kept: Vec<f32> = counts.iter().zip(&open).filter(|&(_, &o)| 2 * o >= per_cell).map(|(&c, _)| c as f32).collect();
    if kept.is_empty() {
        return 0.0;
    }
    (GRID * GRID) as f32 * lower_middle_mean(&mut kept)
}

/// The mean of the lower middle of `v`: from its 10th to its 50th percentile (all of it when it
/// has fewer than three values). Suspended particles fill every cell alike, clutter and glints
/// some cells, which this leaves out even when they are nearly half.
fn lower_middle_mean(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    let n = v.len();
    let mid = if n < 3 { &v[..] } else { &v[n / 10..n.div_ceil(2)] };
    mid.iter().sum::<f32>() / mid.len() as f32
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The grey image as a map, reduced by the whole factor that brings its width nearest
/// [`WORK_WIDTH`] without going below it by more than half (block means).
fn reduced(grey: &Grey) -> Map {
    let k = ((grey.width as f32 / WORK_WIDTH as f32).round() as usize).max(1);
    if k == 1 {
        return Map { width: grey.width, height: grey.height, data: grey.data.iter().map(|&v| v as f32).collect() };
    }
    let (w, h) = ((grey.width / k).max(1), (grey.height / k).max(1));
    let mut m = Map::new(w, h);
    let norm = 1.0 / (k * k) as f32;
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0u32;
            for yy in y * k..((y + 1) * k).min(grey.height) {
                let row = &grey.data[yy * grey.width..(yy + 1) * grey.width];
                sum += row[x * k..((x + 1) * k).min(grey.width)].iter().map(|&v| v as u32).sum::<u32>();
            }
            m.data[y * w + x] = sum as f32 * norm;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seabed(w: usize, h: usize) -> Grey {
        // A smooth gradient with a gentle ripple: no speck of its own.
        let data = (0..w * h).map(|i| (60.0 + 30.0 * (i % w) as f32 / w as f32 + 3.0 * ((i / w) as f32 * 0.3).sin()) as u8).collect();
        Grey { width: w, height: h, data }
    }

    fn speckle(g: &mut Grey, at: &[(usize, usize)], side: usize, level: u8) {
        for &(x, y) in at {
            for yy in y..(y + side).min(g.height) {
                for xx in x..(x + side).min(g.width) {
                    g.data[yy * g.width + xx] = level;
                }
            }
        }
    }

    /// `per_cell` dots in each cell of the grid, on a `w`×`h` picture.
    fn lattice(w: usize, h: usize, per_cell: usize) -> Vec<(usize, usize)> {
        let (cw, ch) = (w / GRID, h / GRID);
        let mut dots = Vec::new();
        for cy in 0..GRID {
            for cx in 0..GRID {
                for k in 0..per_cell {
                    dots.push((cx * cw + 5 + (k % 4) * (cw / 5), cy * ch + 20 + (k / 4) * (ch / 5)));
                }
            }
        }
        dots
    }

    /// Small bright dots all over the picture are counted, at any resolution alike; a large
    /// bright patch (an object, a lamp's glare), dots packed in one place (a fouled stretch of
    /// pipe) and the overlay's text are not suspended particles.
    #[test]
    fn specks_all_over_are_counted_and_objects_clusters_and_the_overlay_are_not() {
        let cells = (GRID * GRID) as f32;
        let mut g = seabed(640, 480);
        speckle(&mut g, &lattice(640, 480, 3), 2, 200);
        speckle(&mut g, &[(300, 400)], 60, 220);
        assert_eq!(specks_in(&g, None), 3.0 * cells);
        // The same scene at 1920×1440: the same count.
        let mut big = seabed(1920, 1440);
        let dots3: Vec<(usize, usize)> = lattice(640, 480, 3).iter().map(|&(x, y)| (3 * x, 3 * y)).collect();
        speckle(&mut big, &dots3, 6, 200);
        speckle(&mut big, &[(900, 1200)], 180, 220);
        assert_eq!(specks_in(&big, None), 3.0 * cells);
        // A hundred dots in one place.
        let mut fouled = seabed(640, 480);
        let patch: Vec<(usize, usize)> = (0..100).map(|i| (200 + (i % 10) * 5, 150 + (i / 10) * 5)).collect();
        speckle(&mut fouled, &patch, 2, 200);
        assert_eq!(specks_in(&fouled, None), 0.0);
        // A text line's strokes along the top, where the overlay mask (at another size) is.
        let mut text = seabed(640, 480);
        speckle(&mut text, &lattice(640, 480, 2), 2, 200);
        let glyphs: Vec<(usize, usize)> = (0..70).map(|i| (4 + i * 9, 4)).collect();
        speckle(&mut text, &glyphs, 3, 250);
        let mut overlay = Mask::new(160, 120);
        for y in 0..3 {
            for x in 0..160 {
                overlay.data[y * 160 + x] = true;
            }
        }
        assert_eq!(specks_in(&text, Some(&overlay)), 2.0 * cells);
    }

    /// The estimate is the median over frames, and its level follows it.
    #[test]
    fn the_estimate_is_the_median_over_frames() {
        let frames: Vec<Grey> = [0usize, 1, 3]
            .iter()
            .map(|&n| {
                let mut g = seabed(640, 480);
                speckle(&mut g, &lattice(640, 480, n), 2, 200);
                g
            })
            .collect();
        let cells = (GRID * GRID) as f32;
        let e = ParticleEstimate::of(&frames, None).unwrap();
        assert_eq!(e.specks_per_frame, cells);
        assert_eq!(e.level, level_of(cells));
        assert_eq!(ParticleEstimate::of(&frames[2..], None).unwrap().level, ParticleLevel::Heavy);
        assert_eq!(ParticleEstimate::of(&frames[..1], None).unwrap().level, ParticleLevel::None);
        assert!(ParticleEstimate::of(&[], None).is_none());
    }
}
