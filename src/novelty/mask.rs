//! From reconstruction error to objects: a per-pixel difference map, a threshold, a
//! morphological clean-up, connected components and boxes in the source video's pixels.

use serde::{Deserialize, Serialize};

/// A grey image of f32 values (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// A grey image (0–255), a quarter of a [`Map`]'s memory: the overlay search holds dozens of
/// full-resolution frames at once.
#[derive(Clone, Debug, PartialEq)]
pub struct Grey {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Map {
    pub fn new(width: usize, height: usize) -> Self {
        Map { width, height, data: vec![0.0; width * height] }
    }

    /// This map with the `exclude`d (overlay) pixels zeroed, so they set no threshold.
    pub fn without(mut self, exclude: Option<&Mask>) -> Map {
        if let Some(ex) = exclude {
            for (v, &e) in self.data.iter_mut().zip(&ex.data) {
                if e {
                    *v = 0.0;
                }
            }
        }
        self
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// The pixels above `level`, leaving out the `exclude`d (overlay) ones.
    pub fn above(&self, level: f32, exclude: Option<&Mask>) -> Mask {
        let data = self.data.iter().enumerate().map(|(i, &v)| v > level && !exclude.is_some_and(|e| e.data[i])).collect();
        Mask { width: self.width, height: self.height, data }
    }
}

/// A binary image.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn new(width: usize, height: usize) -> Self {
        Mask { width, height, data: vec![false; width * height] }
    }

    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Nearest-neighbour resize (to compare with masks at another size).
    pub fn resize(&self, width: usize, height: usize) -> Mask {
        let mut out = Mask::new(width, height);
        for y in 0..height {
            let sy = (y * self.height) / height;
            for x in 0..width {
                let sx = (x * self.width) / width;
                out.data[y * width + x] = self.data[sy * self.width + sx];
            }
        }
        out
    }

    /// Reduces to `width`×`height`: a pixel is set when any source pixel it covers is set.
    pub fn shrink_any(&self, width: usize, height: usize) -> Mask {
        let mut out = Mask::new(width, height);
        for y in 0..self.height {
            let oy = (y * height / self.height).min(height - 1);
            for x in 0..self.width {
                if self.data[y * self.width + x] {
                    let ox = (x * width / self.width).min(width - 1);
                    out.data[oy * width + ox] = true;
                }
            }
        }
        out
    }

    fn erode(&self) -> Mask {
        self.morph(true)
    }

    pub(crate) fn dilate(&self) -> Mask {
        self.morph(false)
    }

    /// The mask with each sliver between it and the picture's edge no wider than `gap` taken in:
    /// in each column, from its lowest pixel within `gap` rows of the bottom edge down to the
    /// edge (and from its highest within `gap` of the top up to it); in each row, the same
    /// towards the left and right edges.
    pub(crate) fn to_edges_within(&self, gap: usize) -> Mask {
        let (w, h) = (self.width, self.height);
        let mut out = self.clone();
        let at = |x: usize, y: usize| self.data[y * w + x];
        for x in 0..w {
            if let Some(y) = (0..gap.min(h)).find(|&y| at(x, y)) {
                (0..y).for_each(|y| out.data[y * w + x] = true);
            }
            if let Some(y) = (h.saturating_sub(gap)..h).rev().find(|&y| at(x, y)) {
                (y..h).for_each(|y| out.data[y * w + x] = true);
            }
        }
        for y in 0..h {
            if let Some(x) = (0..gap.min(w)).find(|&x| at(x, y)) {
                (0..x).for_each(|x| out.data[y * w + x] = true);
            }
            if let Some(x) = (w.saturating_sub(gap)..w).rev().find(|&x| at(x, y)) {
                (x..w).for_each(|x| out.data[y * w + x] = true);
            }
        }
        out
    }

    /// 3×3 erosion (`all`) or dilation (any) over the neighbours inside the picture, as a
    /// horizontal then a vertical 3-tap pass over shifted rows.
    fn morph(&self, all: bool) -> Mask {
        let (w, h) = (self.width, self.height);
        let mut out = Mask::new(w, h);
        if w == 0 || h == 0 {
            return out;
        }
        let op = |a: bool, b: bool| if all { a & b } else { a | b };
        // Three taps over a line; the missing neighbour at either end counts as the pixel itself.
        let pass3 = |l: &[bool], c: &[bool], r: &[bool], o: &mut [bool]| {
            for (((o, &l), &c), &r) in o.iter_mut().zip(l).zip(c).zip(r) {
                *o = op(op(l, c), r);
            }
        };
        let mut hz = vec![false; w * h];
        for (src, dst) in self.data.chunks_exact(w).zip(hz.chunks_exact_mut(w)) {
            if w == 1 {
                dst[0] = src[0];
                continue;
            }
            dst[0] = op(src[0], src[1]);
            dst[w - 1] = op(src[w - 2], src[w - 1]);
            pass3(&src[..w - 2], &src[1..w - 1], &src[2..], &mut dst[1..w - 1]);
        }
        for y in 0..h {
            let up = &hz[y.saturating_sub(1) * w..][..w];
            let mid = &hz[y * w..][..w];
            let down = &hz[(y + 1).min(h - 1) * w..][..w];
            pass3(up, mid, down, &mut out.data[y * w..(y + 1) * w]);
        }
        out
    }
}

/// Per-pixel reconstruction error on the 0–255 scale between two planar RGB images in [0, 1]
/// (as the model sees them). With `chroma` None: the mean absolute difference over the three
/// channels. With `Some(k)`: |ΔY| + k·(|ΔCb| + |ΔCr|) (BT.601), which weighs colour against
/// brightness: in green-blue water the seabed's errors are mostly brightness (texture, specks,
/// light), while animals and debris differ from it in colour as much as in brightness.
pub fn difference(input: &[f32], recon: &[f32], width: usize, height: usize, chroma: Option<f32>) -> Map {
    let n = width * height;
    let mut m = Map::new(width, height);
    match chroma {
        None => {
            for i in 0..n {
                let d = (input[i] - recon[i]).abs() + (input[n + i] - recon[n + i]).abs() + (input[2 * n + i] - recon[2 * n + i]).abs();
                m.data[i] = d * (255.0 / 3.0);
            }
        }
        Some(k) => {
            for i in 0..n {
                let (r, g, b) = (input[i] - recon[i], input[n + i] - recon[n + i], input[2 * n + i] - recon[2 * n + i]);
                let y = 0.299 * r + 0.587 * g + 0.114 * b;
                let cb = -0.168_736 * r - 0.331_264 * g + 0.5 * b;
                let cr = 0.5 * r - 0.418_688 * g - 0.081_312 * b;
                m.data[i] = (y.abs() + k * (cb.abs() + cr.abs())) * 255.0;
            }
        }
    }
    m
}

/// The horizontal pass of [`box_blur`]: each value the mean of the values within `r` of it on
/// its row. Eight rows go along together, each with its own running sum (the operations of one
/// row walked alone, in its order), so that the sums' chains of additions overlap.
fn row_means(src: &[f32], r: usize, w: usize, h: usize) -> Vec<f32> {
    const LANES: usize = 8;
    let mut out = vec![0.0f32; src.len()];
    let mut y0 = 0;
    while y0 < h {
        let lanes = LANES.min(h - y0);
        let rows = &src[y0 * w..(y0 + lanes) * w];
        let dst = &mut out[y0 * w..(y0 + lanes) * w];
        let mut acc = [0.0f32; LANES];
        let mut n = 0usize;
        for k in 0..r.min(w) {
            for (l, a) in acc[..lanes].iter_mut().enumerate() {
                *a += rows[l * w + k];
            }
            n += 1;
        }
        for i in 0..w {
            if i + r < w {
                for (l, a) in acc[..lanes].iter_mut().enumerate() {
                    *a += rows[l * w + i + r];
                }
                n += 1;
            }
            if i > r {
                for (l, a) in acc[..lanes].iter_mut().enumerate() {
                    *a -= rows[l * w + i - r - 1];
                }
                n -= 1;
            }
            let nf = n as f32;
            for (l, a) in acc[..lanes].iter().enumerate() {
                dst[l * w + i] = a / nf;
            }
        }
        y0 += lanes;
    }
    out
}

/// One pass of a box blur along `count` lines of `len` values (`stride` apart, lines `step`
/// apart): each value the mean of the values within `r` of it on its line (the reference the
/// passes [`box_blur`] makes are tested against).
#[cfg(test)]
fn window_means(src: &[f32], r: usize, len: usize, stride: usize, count: usize, step: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; src.len()];
    for line in 0..count {
        let base = line * step;
        let mut acc = 0.0f32;
        let mut n = 0usize;
        for k in 0..r.min(len) {
            acc += src[base + k * stride];
            n += 1;
        }
        for i in 0..len {
            if i + r < len {
                acc += src[base + (i + r) * stride];
                n += 1;
            }
            if i > r {
                acc -= src[base + (i - r - 1) * stride];
                n -= 1;
            }
            out[base + i * stride] = acc / n as f32;
        }
    }
    out
}

/// Mean over a (2r+1)×(2r+1) window (borders use the part inside the image): smooths the
/// difference map so that pixel-scale texture and noise errors fall below object-scale ones.
pub fn box_blur(m: &Map, r: usize) -> Map {
    if r == 0 {
        return m.clone();
    }
    let (w, h) = (m.width, m.height);
    let rows = row_means(&m.data, r, w, h);
    // The vertical pass a whole row at a time: each column's sums are the same operations in
    // the same order as walking down it (so the same values), on contiguous memory.
    let mut data = vec![0.0f32; rows.len()];
    let mut acc = vec![0.0f32; w];
    let row = |y: usize| &rows[y * w..(y + 1) * w];
    let mut n = 0usize;
    for k in 0..r.min(h) {
        acc.iter_mut().zip(row(k)).for_each(|(a, &v)| *a += v);
        n += 1;
    }
    for i in 0..h {
        if i + r < h {
            acc.iter_mut().zip(row(i + r)).for_each(|(a, &v)| *a += v);
            n += 1;
        }
        if i > r {
            acc.iter_mut().zip(row(i - r - 1)).for_each(|(a, &v)| *a -= v);
            n -= 1;
        }
        let nf = n as f32;
        data[i * w..(i + 1) * w].iter_mut().zip(&acc).for_each(|(o, &a)| *o = a / nf);
    }
    Map { width: w, height: h, data }
}

/// Frame `k` of a texture drifting 3 pixels a frame (`w`×`h`), for tests of what stays still.
#[cfg(test)]
fn moving_texture(w: usize, h: usize, k: usize) -> Grey {
    let mut g = Grey { width: w, height: h, data: vec![0; w * h] };
    for y in 0..h {
        for x in 0..w {
            g.data[y * w + x] = ((((x + 3 * k) * 37 + y * 91) % 97) * 2) as u8;
        }
    }
    g
}

/// Twelve frames of [`moving_texture`] with static text burned in: in each `(rows, columns)`
/// line a glyph stroke every third column, of grey `glyph(frame, column)`.
#[cfg(test)]
pub(crate) fn lines_over_texture(
    w: usize,
    h: usize,
    lines: &[(std::ops::Range<usize>, std::ops::Range<usize>)],
    mut glyph: impl FnMut(usize, usize) -> u8,
) -> Vec<Grey> {
    (0..12)
        .map(|k| {
            let mut g = moving_texture(w, h, k);
            for (rows, cols) in lines {
                for y in rows.clone() {
                    for x in cols.clone().step_by(3) {
                        g.data[y * w + x] = glyph(k, x);
                    }
                }
            }
            g
        })
        .collect()
}

/// What exceeds the usual error at each position: max(0, map − baseline).
pub fn residual(map: &Map, baseline: &Map) -> Map {
    let data = map.data.iter().zip(&baseline.data).map(|(a, b)| (a - b).max(0.0)).collect();
    Map { width: map.width, height: map.height, data }
}

/// How a difference map becomes boxes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaskParams {
    /// Difference (0–255) above which a pixel is anomalous.
    pub threshold: f32,
    /// Remove specks with a 3×3 opening before grouping.
    pub open: bool,
    /// Dilations after the opening, to join fragments of one object.
    pub dilate: usize,
    /// Smallest component kept, in model pixels.
    pub min_area: usize,
    /// Hysteresis: a component is grown over pixels above `low × threshold` and kept when some
    /// pixel in it is above `threshold` (1 = a single threshold; absent in older model files).
    #[serde(default = "one")]
    pub low: f32,
    /// A detection's box is grown over the connected pixels above `grow × threshold` around it
    /// (pieces of one object joined into one box), so that its crop shows the whole object;
    /// which detections there are, and the mask, stay as the threshold made them (1 = boxes
    /// of the thresholded components; absent in older model files: [`DEFAULT_GROW`]).
    #[serde(default = "default_grow")]
    pub grow: f32,
    /// A component is kept only where its highest difference also reaches this many grey levels
    /// (0–255), whatever the threshold: on flat, washed-out footage the percentile rule's
    /// threshold sinks to the compression noise and the lit specks. 0 = no floor: the shipped
    /// detector's, and older model files' (a critic's map is a probability and has none); an
    /// evaluation sets it to measure one (`eval-detector --min-peak`): faint objects in such
    /// water peak under any floor that takes the specks away (docs/results/2026-12-25-peak-floor.md).
    #[serde(default)]
    pub min_peak: f32,
}

fn one() -> f32 {
    1.0
}

/// The level boxes grow to, as a fraction of the threshold.
pub const DEFAULT_GROW: f32 = 0.5;
/// A box grows to at most this many times its thresholded area (past it, the low level is
/// spreading over the seabed, not the object, and the box stays as it was).
pub const MAX_GROWTH: u64 = 16;

fn default_grow() -> f32 {
    DEFAULT_GROW
}

impl Default for MaskParams {
    fn default() -> Self {
        MaskParams { threshold: 40.0, open: true, dilate: 1, min_area: 6, low: 1.0, grow: DEFAULT_GROW, min_peak: 0.0 }
    }
}

impl MaskParams {
    /// The level a pixel must pass to belong to a component (hysteresis's low level).
    pub fn component_level(&self) -> f32 {
        self.threshold * self.low.clamp(0.0, 1.0)
    }

    /// The level a component's highest difference must pass to be kept: the threshold, or the
    /// floor above it ([`MaskParams::min_peak`]).
    pub fn peak_level(&self) -> f32 {
        self.threshold.max(self.min_peak)
    }
}

/// A detection: box in source pixels (x0, y0 inclusive; x1, y1 exclusive) and its scores.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    /// Highest difference inside the component (0–255).
    pub max_error: f32,
    pub mean_error: f32,
    /// Area in model pixels.
    pub area: u32,
}

/// Thresholds `diff` (ignoring `exclude`), cleans up, and returns the mask and the boxes scaled
/// to a `src_w`×`src_h` frame.
pub fn detect(diff: &Map, exclude: Option<&Mask>, p: &MaskParams, src_w: u32, src_h: u32) -> (Mask, Vec<Detection>) {
    let (w, h) = (diff.width, diff.height);
    let mut m = diff.above(p.component_level(), exclude);
    if p.open {
        m = m.erode().dilate();
    }
    for _ in 0..p.dilate {
        m = m.dilate();
    }
    let mut boxes = components(&m, diff, p.min_area, src_w, src_h);
    let (sx, sy) = (src_w as f32 / w as f32, src_h as f32 / h as f32);
    // Hysteresis: only components reaching the threshold (and the floor) somewhere; and no edge
    // slivers.
    boxes.retain(|d| d.max_error > p.peak_level() && !edge_sliver(d, sx, sy, src_w, src_h));
    // The mask keeps only the components that became detections.
    let mut kept = Mask::new(w, h);
    for d in &boxes {
        let (x0, y0, x1, y1) = model_span(d, sx, sy, w, h);
        for y in y0..y1 {
            for x in x0..x1 {
                if m.data[y * w + x] {
                    kept.data[y * w + x] = true;
                }
            }
        }
    }
    if p.grow < 1.0 && !boxes.is_empty() {
        boxes = grown(boxes, diff, exclude, p, src_w, src_h);
    }
    (kept, boxes)
}

/// The model pixels (a `w`×`h` map, `sx`, `sy` source pixels each) that a detection's box
/// covers.
fn model_span(d: &Detection, sx: f32, sy: f32, w: usize, h: usize) -> Span {
    let (x0, x1) = ((d.x0 as f32 / sx) as usize, ((d.x1 as f32 / sx).ceil() as usize).min(w));
    let (y0, y1) = ((d.y0 as f32 / sy) as usize, ((d.y1 as f32 / sy).ceil() as usize).min(h));
    (x0, y0, x1, y1)
}

/// A span of model pixels as a box in the pixels of a `src_w`×`src_h` source (`sx`, `sy` source
/// pixels a model pixel): the box holding every source pixel the span's pixels cover.
fn source_box((x0, y0, x1, y1): Span, sx: f64, sy: f64, src_w: u32, src_h: u32) -> (u32, u32, u32, u32) {
    (
        (x0 as f64 * sx).floor() as u32,
        (y0 as f64 * sy).floor() as u32,
        ((x1 as f64 * sx).ceil() as u32).min(src_w),
        ((y1 as f64 * sy).ceil() as u32).min(src_h),
    )
}

/// [`MaskParams::grow`]: each detection's box (source pixels) grown to the boxes of the
/// components above the grow level (model pixels) that it touches — by at most
/// [`MAX_GROWTH`] times its area — and detections whose grown boxes overlap merged into one
/// (the highest error and the areas combined).
fn grown(boxes: Vec<Detection>, diff: &Map, exclude: Option<&Mask>, p: &MaskParams, src_w: u32, src_h: u32) -> Vec<Detection> {
    let (w, h) = (diff.width, diff.height);
    let (labels, spans) = labelled(&diff.above(p.threshold * p.grow.clamp(0.0, 1.0), exclude));
    let (sx, sy) = (src_w as f64 / w as f64, src_h as f64 / h as f64);
    let area = |d: &Detection| (d.x1 - d.x0) as u64 * (d.y1 - d.y0) as u64;
    let mut out: Vec<Detection> = boxes
        .into_iter()
        .map(|d| {
            let (mx0, my0, mx1, my1) = model_span(&d, sx as f32, sy as f32, w, h);
            let mut g = d;
            for y in my0..my1 {
                for x in mx0..mx1 {
                    let l = labels[y * w + x];
                    // Only where the detection's own pixels are (its box holds seabed too).
                    if l == 0 || diff.data[y * w + x] <= p.threshold {
                        continue;
                    }
                    let (x0, y0, x1, y1) = source_box(spans[l as usize - 1], sx, sy, src_w, src_h);
                    (g.x0, g.y0, g.x1, g.y1) = (g.x0.min(x0), g.y0.min(y0), g.x1.max(x1), g.y1.max(y1));
                }
            }
            if area(&g) > MAX_GROWTH * area(&d) {
                d
            } else {
                g
            }
        })
        .collect();
    // Pieces of one object grown into overlapping boxes become one detection.
    let overlap = |a: &Detection, b: &Detection| a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
    let mut merged = true;
    while merged {
        merged = false;
        'outer: for i in 0..out.len() {
            for j in i + 1..out.len() {
                if overlap(&out[i], &out[j]) {
                    let b = out.remove(j);
                    let a = &mut out[i];
                    let total = a.area + b.area;
                    a.mean_error = (a.mean_error * a.area as f32 + b.mean_error * b.area as f32) / total.max(1) as f32;
                    (a.x0, a.y0, a.x1, a.y1) = (a.x0.min(b.x0), a.y0.min(b.y0), a.x1.max(b.x1), a.y1.max(b.y1));
                    a.max_error = a.max_error.max(b.max_error);
                    a.area = total;
                    merged = true;
                    break 'outer;
                }
            }
        }
    }
    out
}

/// A component's span in a mask's pixels: x0, y0, x1, y1 (exclusive ends).
type Span = (usize, usize, usize, usize);

/// 8-connected components of `m`: each pixel's label (0 = not set; 1-based) and each label's
/// span.
pub(crate) fn labelled(m: &Mask) -> (Vec<u32>, Vec<Span>) {
    let (w, h) = (m.width, m.height);
    let mut label = vec![0u32; w * h];
    let mut spans = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !m.data[start] || label[start] != 0 {
            continue;
        }
        let id = spans.len() as u32 + 1;
        label[start] = id;
        stack.push(start);
        let mut span = (usize::MAX, usize::MAX, 0, 0);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            span = (span.0.min(x), span.1.min(y), span.2.max(x + 1), span.3.max(y + 1));
            for yy in y.saturating_sub(1)..(y + 2).min(h) {
                for xx in x.saturating_sub(1)..(x + 2).min(w) {
                    let j = yy * w + xx;
                    if m.data[j] && label[j] == 0 {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        spans.push(span);
    }
    (label, spans)
}

/// Depth (model pixels) up to which a detection lying along the picture's edge is a sliver.
pub const EDGE_SLIVER_PX: f32 = 4.0;

/// Whether `d` (source pixels) touches the picture's edge and reaches at most
/// [`EDGE_SLIVER_PX`] model pixels into it: the reconstruction's border artefacts (a good share
/// of the false tracks on the synth dives, mostly along the bottom), not objects. An object
/// coming into the picture is found once it shows more.
fn edge_sliver(d: &Detection, sx: f32, sy: f32, src_w: u32, src_h: u32) -> bool {
    let (dw, dh) = ((d.x1 - d.x0) as f32 / sx, (d.y1 - d.y0) as f32 / sy);
    ((d.x0 == 0 || d.x1 >= src_w) && dw <= EDGE_SLIVER_PX) || ((d.y0 == 0 || d.y1 >= src_h) && dh <= EDGE_SLIVER_PX)
}

/// 8-connected components of `m` with at least `min_area` pixels, as boxes in source pixels.
fn components(m: &Mask, diff: &Map, min_area: usize, src_w: u32, src_h: u32) -> Vec<Detection> {
    let (labels, spans) = labelled(m);
    // Per component: area, sum and highest value of `diff` over its pixels (raster order).
    let mut stats = vec![(0usize, 0.0f32, 0.0f32); spans.len()];
    for (&l, &v) in labels.iter().zip(&diff.data) {
        if l > 0 {
            let s = &mut stats[l as usize - 1];
            s.0 += 1;
            s.1 += v;
            s.2 = s.2.max(v);
        }
    }
    let (sx, sy) = (src_w as f64 / m.width as f64, src_h as f64 / m.height as f64);
    spans
        .iter()
        .zip(&stats)
        .filter(|(_, s)| s.0 >= min_area)
        .map(|(&span, &(area, sum, max))| {
            let (x0, y0, x1, y1) = source_box(span, sx, sy, src_w, src_h);
            Detection { x0, y0, x1, y1, max_error: max, mean_error: sum / area as f32, area: area as u32 }
        })
        .collect()
}

/// Dice coefficient of two masks of one size (1 when both are empty).
pub fn dice(a: &Mask, b: &Mask) -> f64 {
    let (mut inter, mut na, mut nb) = (0usize, 0usize, 0usize);
    for (&x, &y) in a.data.iter().zip(&b.data) {
        na += x as usize;
        nb += y as usize;
        inter += (x && y) as usize;
    }
    if na + nb == 0 {
        1.0
    } else {
        2.0 * inter as f64 / (na + nb) as f64
    }
}

/// Grey levels within which a burned-in overlay's pixel stays over frames: analogue video and
/// JPEG stills (JAMSTEC's J-EDI frames) add a few levels of noise even to fixed text.
pub const STILL_TOLERANCE: u8 = 6;

/// The fewest frames an overlay is learnt from ([`static_edges`]). A handful of stills or a
/// clip of a few frames has its text too: with the two frames' scene moved under it, the text
/// is what stays put on a sharp edge. (Until 2026-12-25 it was 8, and inputs of 2–7 frames had
/// no overlay left out: J-EDI's five-frame pieces had detections on the overlay in 6.5 % of
/// their frames, 0.9 % with it: docs/results/2026-12-25-short-inputs.md.)
pub const OVERLAY_MIN_FRAMES: usize = 2;

/// Finds burned-in overlays (telemetry text, logos): pixels that keep the same value over frames
/// of a moving camera (at least 60 % of the frames within [`STILL_TOLERANCE`] grey levels of the
/// pixel's median)
/// *and* sit on a sharp edge of the median image (a 3×3 range of 40 grey levels or more: glyph
/// strokes against their outline), grown along rows into whole text lines so that changing
/// digits inside a line are covered too. The edge condition keeps out the far, veiled part of
/// the picture, which backscatter makes nearly constant but flat. `frames` are grey images
/// (0–255) of one size, spread over the footage; at least [`OVERLAY_MIN_FRAMES`].
pub fn static_regions(frames: &[Grey]) -> Option<Mask> {
    static_edges(frames).map(|stat| text_lines(&stat, 0))
}

/// The static edge pixels of [`static_regions`], before they are grown into text lines.
pub fn static_edges(frames: &[Grey]) -> Option<Mask> {
    if frames.len() < OVERLAY_MIN_FRAMES {
        return None;
    }
    let (w, h) = (frames[0].width, frames[0].height);
    let n = frames.len();
    let mut stat = Mask::new(w, h);
    let mut median = Map::new(w, h);
    // Rows in parallel: per pixel the median over frames and how many frames lie within 2 of it.
    use rayon::prelude::*;
    stat.data.par_chunks_mut(w).zip(median.data.par_chunks_mut(w)).enumerate().for_each(|(y, (srow, mrow))| {
        let mut v = vec![0u8; n];
        for x in 0..w {
            let i = y * w + x;
            for (k, f) in frames.iter().enumerate() {
                v[k] = f.data[i];
            }
            let m = *v.select_nth_unstable(n / 2).1;
            mrow[x] = m as f32;
            let near = v.iter().filter(|&&x| x.abs_diff(m) <= STILL_TOLERANCE).count();
            srow[x] = near * 10 >= n * 6;
        }
    });
    for y in 0..h {
        for x in 0..w {
            if !stat.data[y * w + x] {
                continue;
            }
            let (mut lo, mut hi) = (f32::MAX, f32::MIN);
            for yy in y.saturating_sub(1)..(y + 2).min(h) {
                for xx in x.saturating_sub(1)..(x + 2).min(w) {
                    lo = lo.min(median.data[yy * w + xx]);
                    hi = hi.max(median.data[yy * w + xx]);
                }
            }
            stat.data[y * w + x] = hi - lo >= 40.0;
        }
    }
    Some(stat)
}

/// The text lines of static edge pixels ([`static_edges`]): each row whose edge pixels, taken
/// over the rows within `band` of it, spread over at least a twelfth of the width is filled
/// from the first to the last, then grown a little. `band` 0 is [`static_regions`]' own; a
/// wider band takes in lines whose fixed labels are short and whose figures change (J-EDI's
/// bottom lines), and covers more beside the text.
pub fn text_lines(stat: &Mask, band: usize) -> Mask {
    let (w, h) = (stat.width, stat.height);
    let banded: Vec<bool> = (0..h * w)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            (y.saturating_sub(band)..(y + band + 1).min(h)).any(|yy| stat.data[yy * w + x])
        })
        .collect();
    // A text line: a row with static edge pixels spread over at least a twelfth of the width
    // is filled from its first to its last one, which covers the changing characters between
    // (a clock's seconds, a depth's decimals). Then grown a little in every direction for
    // outlines and compression ringing.
    let mut out = Mask::new(w, h);
    let min_span = (w / 12).max(8);
    for y in 0..h {
        let row = &banded[y * w..(y + 1) * w];
        let seeds = row.iter().filter(|&&b| b).count();
        let (Some(first), Some(last)) = (row.iter().position(|&b| b), row.iter().rposition(|&b| b)) else { continue };
        if last - first >= min_span && seeds >= min_span / 4 {
            for x in first..=last {
                out.data[y * w + x] = true;
            }
        }
    }
    let mut grown = out;
    for _ in 0..2 {
        grown = grown.dilate();
    }
    grown
}

#[cfg(test)]
mod tests {

    /// The neighbourhood rule the fast morphology must keep.
    fn morph_reference(m: &Mask, all: bool) -> Mask {
        let (w, h) = (m.width, m.height);
        let mut out = Mask::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let mut v = all;
                for yy in y.saturating_sub(1)..(y + 2).min(h) {
                    for xx in x.saturating_sub(1)..(x + 2).min(w) {
                        let p = m.data[yy * w + xx];
                        v = if all { v && p } else { v || p };
                    }
                }
                out.data[y * w + x] = v;
            }
        }
        out
    }

    #[test]
    fn the_colour_weighted_difference_sees_a_colour_change_of_equal_brightness() {
        // One pixel, planar RGB: a green-blue seabed and a reddish object of the same luma.
        let seabed = [0.2f32, 0.5, 0.5];
        let luma = |p: [f32; 3]| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
        let r = 0.6f32;
        let g = (luma(seabed) - 0.299 * r - 0.114 * 0.3) / 0.587;
        let object = [r, g, 0.3];
        assert!((luma(object) - luma(seabed)).abs() < 1e-6);
        let plain = difference(&object, &seabed, 1, 1, None).data[0];
        assert!((plain - 255.0 / 3.0 * (0.4 + (g - 0.5).abs() + 0.2)).abs() < 1e-3);
        assert!(difference(&object, &seabed, 1, 1, Some(0.0)).data[0] < 1e-3, "brightness only: no difference");
        let k4 = difference(&object, &seabed, 1, 1, Some(4.0)).data[0];
        assert!(k4 > 2.0 * plain, "colour weighted {k4} vs plain {plain}");
    }

    #[test]
    fn a_sliver_between_a_mask_and_the_picture_s_edge_is_taken_in_only_when_narrow() {
        let (w, h) = (40, 30);
        let mut m = Mask::new(w, h);
        // A line 3 rows above the bottom edge over columns 5..15, one 10 rows above it over
        // 20..30; a column 2 from the right edge over rows 5..10, a pixel in the middle.
        (5..15).for_each(|x| m.data[(h - 4) * w + x] = true);
        (20..30).for_each(|x| m.data[(h - 11) * w + x] = true);
        (5..10).for_each(|y| m.data[y * w + w - 3] = true);
        m.data[15 * w + 20] = true;
        let f = m.to_edges_within(5);
        let at = |x: usize, y: usize| f.data[y * w + x];
        assert!((5..15).all(|x| (h - 4..h).all(|y| at(x, y))), "the narrow sliver under the first line");
        assert!((20..30).all(|x| (h - 10..h).all(|y| !at(x, y))), "not under the line further up");
        assert!((5..10).all(|y| at(w - 2, y) && at(w - 1, y)), "the narrow sliver right of the column");
        assert!(!at(4, h - 1) && !at(15, h - 1) && !at(w - 1, 4) && !at(w - 1, 10), "only beside the mask");
        assert!(at(20, 15) && !at(20, 16) && !at(21, 15), "the middle untouched");
        assert_eq!(f.count(), m.count() + 10 * 3 + 5 * 2, "nothing else");
        assert_eq!(Mask::new(w, h).to_edges_within(5).count(), 0);
    }

    #[test]
    fn erosion_and_dilation_match_the_neighbourhood_rule() {
        let mut rng = crate::rng::Rng::new(7);
        for (w, h) in [(1, 1), (1, 5), (5, 1), (2, 2), (17, 9), (64, 48)] {
            for density in [0.2, 0.5, 0.9] {
                let mut m = Mask::new(w, h);
                for v in m.data.iter_mut() {
                    *v = rng.f64() < density;
                }
                assert_eq!(m.erode().data, morph_reference(&m, true).data, "erode {w}x{h}");
                assert_eq!(m.dilate().data, morph_reference(&m, false).data, "dilate {w}x{h}");
            }
        }
    }
    use super::*;

    /// The box blur as first written: the vertical pass too walking each column with a stride.
    fn box_blur_reference(m: &Map, r: usize) -> Map {
        let (w, h) = (m.width, m.height);
        let rows = window_means(&m.data, r, w, 1, h, w);
        Map { width: w, height: h, data: window_means(&rows, r, h, w, w, 1) }
    }

    #[test]
    fn box_blur_by_rows_gives_the_column_walk_s_values() {
        let mut rng = crate::rng::Rng::new(7);
        for (w, h, r) in [(224, 224, 24), (224, 224, 2), (37, 5, 3), (5, 37, 9), (8, 8, 20), (1, 9, 2)] {
            let m = Map { width: w, height: h, data: (0..w * h).map(|_| (rng.below(256) as f32) * 0.37).collect() };
            assert!(box_blur(&m, r).data == box_blur_reference(&m, r).data, "{w}x{h} radius {r}");
        }
    }

    #[test]
    fn box_blur_is_a_window_mean() {
        let mut m = Map::new(5, 4);
        m.data[2 * 5 + 2] = 9.0;
        let b = box_blur(&m, 1);
        assert!((b.at(2, 2) - 1.0).abs() < 1e-6 && (b.at(1, 1) - 1.0).abs() < 1e-6 && b.at(4, 0) == 0.0);
        // At a corner the window is 2×2.
        let mut c = Map::new(3, 3);
        c.data[0] = 4.0;
        assert!((box_blur(&c, 1).at(0, 0) - 1.0).abs() < 1e-6);
        let mut base = Map::new(3, 3);
        base.data[0] = 1.5;
        assert_eq!(residual(&c, &base).at(0, 0), 2.5);
        assert_eq!(residual(&base, &c).at(0, 0), 0.0, "never below zero");
    }

    /// Sets `d` to `v` over columns `xs` and rows `ys`.
    fn fill(d: &mut Map, xs: std::ops::Range<usize>, ys: std::ops::Range<usize>, v: f32) {
        for y in ys {
            d.data[y * d.width..][xs.clone()].fill(v);
        }
    }

    /// A 40×30 difference map holding an object: a 4×4 core at `core` (columns and rows 6–9) in
    /// an 8×8 shoulder at `shoulder` (4–11).
    fn peak_over_shoulder(core: f32, shoulder: f32) -> Map {
        let mut d = Map::new(40, 30);
        fill(&mut d, 4..12, 4..12, shoulder);
        fill(&mut d, 6..10, 6..10, core);
        d
    }

    #[test]
    fn hysteresis_grows_a_peak_over_its_shoulder_and_drops_blobs_without_a_peak() {
        // An object: a 4×4 core at 60 in an 8×8 shoulder at 30.
        let mut d = peak_over_shoulder(60.0, 30.0);
        // Texture: a 6×6 patch at 30 with no peak.
        fill(&mut d, 25..31, 20..26, 30.0);
        let single = MaskParams { threshold: 40.0, dilate: 0, ..MaskParams::default() };
        let (m1, b1) = detect(&d, None, &single, 40, 30);
        assert_eq!((b1.len(), m1.count()), (1, 16), "one threshold keeps the core only");
        let grown = MaskParams { low: 0.5, ..single };
        let (m2, b2) = detect(&d, None, &grown, 40, 30);
        assert_eq!(b2.len(), 1, "the patch without a peak is dropped: {b2:?}");
        assert_eq!((b2[0].x0, b2[0].y0, b2[0].x1, b2[0].y1), (4, 4, 12, 12));
        assert_eq!(m2.count(), 64);
        // Older model files have no `low`: one threshold.
        let old: MaskParams = serde_json::from_str(r#"{"threshold":40.0,"open":true,"dilate":0,"min_area":6}"#).unwrap();
        assert_eq!(old, single);
    }

    #[test]
    fn a_low_threshold_keeps_only_components_whose_peak_reaches_the_floor() {
        // Washed-out footage: the threshold learnt from it is 9. A speck peaking at 14 and an
        // object peaking at 40 (over a shoulder at 12) both pass it.
        let mut d = peak_over_shoulder(40.0, 12.0);
        fill(&mut d, 25..29, 20..24, 14.0);
        let p = MaskParams { threshold: 9.0, dilate: 0, ..MaskParams::default() };
        assert_eq!(detect(&d, None, &p, 40, 30).1.len(), 2, "no floor: both");
        let floored = MaskParams { min_peak: 24.0, ..p.clone() };
        let (mask, boxes) = detect(&d, None, &floored, 40, 30);
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        // The object keeps all of its component at the threshold, not only what is above 24.
        assert_eq!((boxes[0].x0, boxes[0].y0, boxes[0].x1, boxes[0].y1, boxes[0].max_error), (4, 4, 12, 12, 40.0));
        assert_eq!(mask.count(), 64);
        // A floor under the threshold changes nothing.
        assert_eq!(detect(&d, None, &MaskParams { min_peak: 5.0, ..p.clone() }, 40, 30).1.len(), 2);
        // Older model files have no floor.
        let old: MaskParams = serde_json::from_str(r#"{"threshold":9.0,"open":true,"dilate":0,"min_area":6}"#).unwrap();
        assert_eq!(old.min_peak, 0.0);
    }

    #[test]
    fn a_box_covers_the_whole_object_and_its_pieces_become_one_box() {
        // An object whose error peaks in two places (a bag's two bright folds, each 4×4 at 60)
        // over a body at 30 (12×8): at threshold 40 the thresholded boxes are the folds.
        let mut d = Map::new(60, 40);
        let mut fill = |x0: usize, y0: usize, x1: usize, y1: usize, v: f32| {
            for y in y0..y1 {
                for x in x0..x1 {
                    d.data[y * 60 + x] = v;
                }
            }
        };
        fill(4, 4, 16, 12, 30.0);
        fill(5, 6, 9, 10, 60.0);
        fill(11, 6, 15, 10, 60.0);
        // Seabed texture at 30 nearby but not touching: not part of the box.
        fill(30, 4, 40, 12, 30.0);
        let at = |grow: f32| detect(&d, None, &MaskParams { threshold: 40.0, dilate: 0, grow, ..MaskParams::default() }, 60, 40);
        let (m1, b1) = at(1.0);
        assert_eq!(b1.iter().map(|b| (b.x0, b.x1)).collect::<Vec<_>>(), vec![(5, 9), (11, 15)], "the folds alone");
        let (m2, b2) = at(0.5);
        assert_eq!(b2.len(), 1, "{b2:?}");
        assert_eq!((b2[0].x0, b2[0].y0, b2[0].x1, b2[0].y1), (4, 4, 16, 12));
        assert_eq!((b2[0].area, b2[0].max_error), (32, 60.0));
        assert_eq!(m1, m2, "the mask is the thresholded one");
        // A detection inside a plateau spread over the picture keeps its own box.
        let mut flat = Map { width: 60, height: 40, data: vec![25.0; 2400] };
        for y in 10..14 {
            for x in 10..14 {
                flat.data[y * 60 + x] = 60.0;
            }
        }
        let (_, b3) = detect(&flat, None, &MaskParams { threshold: 40.0, dilate: 0, ..MaskParams::default() }, 60, 40);
        assert_eq!(b3.iter().map(|b| (b.x0, b.y0, b.x1, b.y1)).collect::<Vec<_>>(), vec![(10, 10, 14, 14)]);
        // Older model files have no `grow`: boxes grow as new ones do.
        let old: MaskParams = serde_json::from_str(r#"{"threshold":40.0,"open":true,"dilate":0,"min_area":6,"low":1.0}"#).unwrap();
        assert_eq!(old.grow, DEFAULT_GROW);
    }

    #[test]
    fn a_blob_becomes_one_box_in_source_pixels_and_specks_vanish() {
        let mut d = Map::new(40, 30);
        for y in 10..16 {
            for x in 20..28 {
                d.data[y * 40 + x] = 90.0;
            }
        }
        d.data[2 * 40 + 2] = 200.0; // a single noisy pixel
        let (mask, boxes) = detect(&d, None, &MaskParams { dilate: 0, ..MaskParams::default() }, 400, 300);
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        let b = boxes[0];
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (200, 100, 280, 160));
        assert_eq!(b.max_error, 90.0);
        assert_eq!(mask.count(), 48);
        assert!(!mask.data[2 * 40 + 2]);
    }

    #[test]
    fn slivers_along_the_edge_are_not_detections_but_objects_at_the_edge_are() {
        // 100×80 map of a 200×160 picture: a 3-pixel band along the bottom (border artefact),
        // a 3-pixel band down the left edge, an object 12 pixels deep at the right edge and one
        // in the middle.
        let mut d = Map::new(100, 80);
        let mut hot = |x0: usize, y0: usize, x1: usize, y1: usize| {
            for y in y0..y1 {
                for x in x0..x1 {
                    d.data[y * 100 + x] = 100.0;
                }
            }
        };
        hot(20, 77, 60, 80);
        hot(0, 10, 3, 40);
        hot(88, 30, 100, 42);
        hot(45, 30, 55, 40);
        let (mask, boxes) = detect(&d, None, &MaskParams { dilate: 0, ..MaskParams::default() }, 200, 160);
        let mut found: Vec<(u32, u32, u32, u32)> = boxes.iter().map(|b| (b.x0, b.y0, b.x1, b.y1)).collect();
        found.sort_unstable();
        assert_eq!(found, vec![(90, 60, 110, 80), (176, 60, 200, 84)]);
        assert!(!mask.data[78 * 100 + 30] && !mask.data[20 * 100 + 1], "the slivers are not in the mask");
    }

    #[test]
    fn excluded_pixels_never_detect() {
        let mut d = Map::new(20, 20);
        d.data.iter_mut().for_each(|v| *v = 100.0);
        let mut ex = Mask::new(20, 20);
        ex.data.iter_mut().for_each(|v| *v = true);
        let (_, boxes) = detect(&d, Some(&ex), &MaskParams::default(), 20, 20);
        assert!(boxes.is_empty());
    }

    #[test]
    fn dice_of_known_overlaps() {
        let mut a = Mask::new(4, 1);
        let mut b = Mask::new(4, 1);
        a.data = vec![true, true, false, false];
        b.data = vec![false, true, true, false];
        assert!((dice(&a, &b) - 0.5).abs() < 1e-12);
        assert_eq!(dice(&Mask::new(3, 3), &Mask::new(3, 3)), 1.0);
    }

    /// 12 frames of 160×40 moving texture with a line of "glyphs" (rows 2–6, every third
    /// column of 4–59) of the value `glyph(frame, column)`.
    fn text_over_texture(glyph: impl FnMut(usize, usize) -> u8) -> Vec<Grey> {
        lines_over_texture(160, 40, &[(2..7, 4..60)], glyph)
    }

    /// Burned-in text of analogue video or JPEG stills is not constant: a few grey levels of
    /// noise each frame (J-EDI's clock and telemetry). With ±2 as the tolerance (until
    /// 2026-12-18) most of such a line was not excluded.
    #[test]
    fn noisy_burned_in_text_is_found() {
        let mut rng = crate::rng::Rng::new(3);
        let s = static_regions(&text_over_texture(|_, _| 245 + rng.below(11) as u8)).unwrap();
        assert!((4..60).all(|x| s.data[4 * 160 + x]), "the whole line is excluded");
    }

    /// A handful of frames is enough to find the text (a short sequence of stills); one frame
    /// tells nothing.
    #[test]
    fn an_overlay_is_found_in_a_handful_of_frames() {
        let frames = text_over_texture(|_, _| 250);
        for n in [OVERLAY_MIN_FRAMES, 3, 5] {
            let s = static_regions(&frames[..n]).unwrap_or_else(|| panic!("{n} frames"));
            assert!((4..60).all(|x| s.data[4 * 160 + x]), "{n} frames: the whole line");
            let below: usize = (15..40).map(|y| (0..160).filter(|&x| s.data[y * 160 + x]).count()).sum();
            assert_eq!(below, 0, "{n} frames: moving texture is not static");
        }
        assert!(static_regions(&frames[..1]).is_none());
    }

    #[test]
    fn static_text_lines_are_found_and_moving_texture_is_not() {
        let (w, h) = (160, 40);
        // A changing digit at columns 30–34.
        let frames = text_over_texture(|k, x| if (30..35).contains(&x) { (k * 40 % 255) as u8 } else { 250 });
        let s = static_regions(&frames).unwrap();
        assert!(s.data[4 * w + 31], "the changing digit inside the line is covered");
        assert!(s.data[4 * w + 10]);
        let below: usize = (15..h).map(|y| (0..w).filter(|&x| s.data[y * w + x]).count()).sum();
        assert_eq!(below, 0, "moving texture is not static");
    }

    /// A line whose fixed labels are short (J-EDI's bottom lines: a few static characters
    /// among changing figures) leaves its static edges scattered over the line's rows, too few in
    /// any one row to make a text line; over a band of rows they make one, filled from the first
    /// to the last and grown, while a lone static speck elsewhere stays out either way.
    #[test]
    fn a_text_line_whose_static_edges_are_scattered_over_its_rows_is_found_over_a_band() {
        let (w, h) = (160, 40);
        let mut stat = Mask::new(w, h);
        // Two edge pixels a row in rows 10–14, each row's at other columns between 20 and 100.
        for (k, y) in (10..15).enumerate() {
            for x in [20 + 16 * k, 100 - 2 * k] {
                stat.data[y * w + x] = true;
            }
        }
        stat.data[30 * w + 80] = true;
        let row_count = |m: &Mask, y: usize| (0..w).filter(|&x| m.data[y * w + x]).count();
        let alone = text_lines(&stat, 0);
        assert_eq!(alone.count(), 0, "no row alone makes a text line (else the test shows nothing)");
        let banded = text_lines(&stat, 2);
        assert!((10..15).all(|y| (20..=100).all(|x| banded.data[y * w + x])), "the line's rows are filled from its first edge to its last");
        assert!((0..6).chain(19..h).all(|y| row_count(&banded, y) == 0), "nothing far from the line: {}", banded.count());
    }
}
