//! A memory bank of the footage's own local descriptors (PatchCore, Roth et al. 2022, built per
//! input): each 8×8-pixel cell of the model's input is described by ImageNet-trained
//! EfficientNet-Lite0's stride-8 and stride-16 maps ([`super::effnet`]), averaged over the
//! cell and then over its 3×3 neighbourhood of cells; the bank keeps cells of frames spread
//! over the footage, and a cell's novelty is its distance to the nearest bank cell seen more
//! than [`EXCLUDE_S`] away in time and, where the camera's motion between the spread frames
//! was measured ([`Ground`]), not showing the cell's own ground (within [`SAME_GROUND_PX`] of
//! where that motion puts it). What recurs along a survey (pipe, joints, fouling, sand,
//! boulders, particles) has near neighbours elsewhere; an object is seen during one pass only,
//! so its cells have none. Footage that dwells on one place (a debris field filmed for a whole
//! clip) shows the same can in every frame: by time alone it would be its own neighbour, by
//! ground it is compared with the seabed around it.

use super::effnet::{EfficientNetLite0, Level};
use super::gemm::matmul;
use super::mask::Map;
use super::TrainImage;

/// Pixels (of the model's input) on a cell's side.
pub const CELL: usize = 8;

/// Bank cells within this many seconds of a frame are not its neighbours: the same object seen
/// a moment earlier or later must not make it normal.
pub const EXCLUDE_S: f64 = 3.0;

/// Bank cells whose ground lies within this many pixels (of the model's input, in x and in y)
/// of a cell's own place, by the measured camera motion, are not its neighbours: an object's
/// other parts and the same part seen again at another time (a cell's descriptor pools its
/// 3×3 neighbours, 24 pixels; the rest is room for the motion estimate's error).
pub const SAME_GROUND_PX: f32 = 32.0;

/// Cells a bank keeps at most (a fixed-seed sample of the spread frames' cells when they are
/// more).
pub const CAPACITY: usize = 4096;

/// Scale from a descriptor distance (dimensions in units of their spread over the bank) to the
/// map's values, so that the map lies in the range the thresholding and health figures expect
/// of a difference map (tens).
pub const MAP_SCALE: f32 = 10.0;

/// The cells of one image: `cols`×`rows` cells of `dims` values each, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Cells {
    pub cols: usize,
    pub rows: usize,
    pub dims: usize,
    pub data: Vec<f32>,
}

/// Describes `image`'s cells by `net`'s levels, each averaged over each cell (a level coarser
/// than the cells gives a cell the value of the position it falls in), then over the 3×3
/// neighbourhood of cells (fewer at the picture's edge).
pub fn describe(net: &EfficientNetLite0, image: &TrainImage) -> Cells {
    let x: Vec<f32> = image.to_unit().collect();
    pool(&net.levels(&x, image.width, image.height), image.width / CELL, image.height / CELL)
}

/// `levels` pooled onto `cols`×`rows` cells as [`describe`] pools them.
pub fn pool(levels: &[Level], cols: usize, rows: usize) -> Cells {
    let dims: usize = levels.iter().map(|l| l.channels).sum();
    let mut cells = vec![0f32; cols * rows * dims];
    let mut off = 0;
    for l in levels {
        for cy in 0..rows {
            let (y0, y1) = (cy * l.height / rows, ((cy + 1) * l.height / rows).max(cy * l.height / rows + 1));
            for cx in 0..cols {
                let (x0, x1) = (cx * l.width / cols, ((cx + 1) * l.width / cols).max(cx * l.width / cols + 1));
                let n = ((y1 - y0) * (x1 - x0)) as f32;
                let cell = &mut cells[(cy * cols + cx) * dims + off..][..l.channels];
                for (k, v) in cell.iter_mut().enumerate() {
                    let plane = &l.data[k * l.height * l.width..];
                    let mut sum = 0f32;
                    for y in y0..y1 {
                        sum += plane[y * l.width + x0..y * l.width + x1].iter().sum::<f32>();
                    }
                    *v = sum / n;
                }
            }
        }
        off += l.channels;
    }
    let mut data = vec![0f32; cols * rows * dims];
    for cy in 0..rows {
        for cx in 0..cols {
            let dst = &mut data[(cy * cols + cx) * dims..][..dims];
            let mut count = 0.0f32;
            for y in cy.saturating_sub(1)..(cy + 2).min(rows) {
                for x in cx.saturating_sub(1)..(cx + 2).min(cols) {
                    dst.iter_mut().zip(&cells[(y * cols + x) * dims..][..dims]).for_each(|(a, b)| *a += b);
                    count += 1.0;
                }
            }
            dst.iter_mut().for_each(|v| *v /= count);
        }
    }
    Cells { cols, rows, dims, data }
}

/// Where each of the frames spread over the footage looked, as far as the camera's motion
/// between consecutive ones could be measured: frames linked by measured shifts form a run,
/// placed in it by the sum of the shifts (in the pixels of the pictures compared, `width` ×
/// `height`). Frames of different runs are taken to show different ground.
#[derive(Clone, Debug, PartialEq)]
pub struct Ground {
    pub width: f64,
    pub height: f64,
    /// One per spread frame, in time order.
    pub views: Vec<View>,
}

/// One spread frame's view: its time, its run and its place in the run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub time_s: f64,
    pub run: usize,
    pub x: f64,
    pub y: f64,
}

impl Ground {
    /// Whether views `a` and `b` share any ground.
    pub fn overlap(&self, a: usize, b: usize) -> bool {
        let (a, b) = (&self.views[a], &self.views[b]);
        a.run == b.run && (a.x - b.x).abs() < self.width && (a.y - b.y).abs() < self.height
    }

    /// The views before and after time `t` (the first or last twice outside their span).
    fn around(&self, t: f64) -> (usize, usize) {
        let n = self.views.len();
        let after = self.views.partition_point(|v| v.time_s <= t);
        (after.saturating_sub(1), after.min(n - 1))
    }

    /// Share of the views that share ground with every other view: footage that dwells.
    pub fn dwelling(&self) -> f64 {
        let n = self.views.len();
        if n == 0 {
            return 0.0;
        }
        (0..n).filter(|&a| (0..n).all(|b| self.overlap(a, b))).count() as f64 / n as f64
    }
}

/// The bank: cells of frames spread over one input, each dimension divided by its spread over
/// them, ordered by the time their frame was seen.
#[derive(Clone, Debug)]
pub struct MemoryBank {
    dims: usize,
    inv_sd: Vec<f32>,
    times: Vec<f64>,
    /// The spread frame (its index in the frames the bank was built from) of each cell.
    frames: Vec<usize>,
    /// The centre of each cell in its frame (pixels of the model's input).
    places: Vec<(f32, f32)>,
    /// Those frames' views, when known (one per frame).
    ground: Option<Ground>,
    /// `times.len()` × `dims`, scaled.
    entries: Vec<f32>,
    sq_norms: Vec<f32>,
    /// Share of the cells offered that were left out (see [`MemoryBank::learn`]).
    left_out: f64,
}

impl MemoryBank {
    /// A bank of the cells of `frames` (each with the time its frame was seen): all of them when
    /// they are at most [`CAPACITY`], else a fixed-seed sample of that many. None without cells.
    pub fn build(frames: &[(f64, &Cells)], ground: Option<Ground>) -> Option<Self> {
        let first = frames.first()?.1;
        let mut b = BankBuilder::new(frames.iter().map(|(_, c)| c.cols * c.rows).sum(), first.dims);
        for (t, c) in frames {
            b.add(*t, c, None);
        }
        b.finish(ground)
    }

    /// The bank of `images` (the model's input size, each with its time) described by `net`, a
    /// few at a time in parallel: the cells of hundreds of frames are not all held at once.
    /// `ground`, the images' views (one per image, in their order), is used when it fits them.
    /// `leave_out`, when given, has one flag per cell of each image (row-major): a flagged cell
    /// still counts for each dimension's spread but is not kept ([`cells_above`]).
    pub fn learn(net: &EfficientNetLite0, images: &[&TrainImage], ground: Option<Ground>, leave_out: Option<&[Vec<bool>]>) -> Option<Self> {
        use rayon::prelude::*;
        let first = images.first()?;
        let per = (first.width / CELL) * (first.height / CELL);
        let dims = super::effnet::LEVEL_CHANNELS.iter().sum();
        let mut b = BankBuilder::new(per * images.len(), dims);
        const AT_ONCE: usize = 16;
        for (k, chunk) in images.chunks(AT_ONCE).enumerate() {
            let cells: Vec<Cells> = chunk.par_iter().map(|i| describe(net, i)).collect();
            for (j, (i, c)) in chunk.iter().zip(&cells).enumerate() {
                b.add(i.time_s.unwrap_or(0.0), c, leave_out.and_then(|l| l.get(k * AT_ONCE + j)).map(Vec::as_slice));
            }
        }
        b.finish(ground)
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Share of the cells offered to the bank that were left out by the flags it was learnt with.
    pub fn left_out(&self) -> f64 {
        self.left_out
    }

    /// Each cell's distance to its nearest bank cell seen more than [`EXCLUDE_S`] from `time_s`
    /// (any bank cell when `time_s` is None: a still), × [`MAP_SCALE`], as a cols×rows map.
    /// With the views known, a cell does not count bank cells whose ground lies within
    /// [`SAME_GROUND_PX`] of its own, by the views either side of `time_s`. None when a cell
    /// has nothing left to compare with (footage shorter than the window).
    pub fn distances(&self, cells: &Cells, time_s: Option<f64>) -> Option<Map> {
        assert_eq!(cells.dims, self.dims, "descriptor size");
        let q: Vec<f32> = cells.data.chunks_exact(self.dims).flat_map(|c| c.iter().zip(&self.inv_sd).map(|(v, s)| v * s)).collect();
        let m = cells.cols * cells.rows;
        let q_norms: Vec<f32> = q.chunks_exact(self.dims).map(|e| e.iter().map(|v| v * v).sum()).collect();
        // Bank cells allowed: those before and after the window around the frame's time.
        let (lo, hi) = match time_s {
            Some(t) => (self.times.partition_point(|&b| b < t - EXCLUDE_S), self.times.partition_point(|&b| b <= t + EXCLUDE_S)),
            None => (0, 0),
        };
        // Where each bank cell's ground lies in this frame's picture, by the views either side
        // of its time (None: other ground, or views unknown): a bank cell within
        // [`SAME_GROUND_PX`] of a cell's own place there shows that cell's ground and is never
        // its neighbour, the rest of its frame still is.
        let seen: Vec<[Option<(f32, f32)>; 2]> = match (&self.ground, time_s) {
            (Some(g), Some(t)) => {
                let (a, b) = g.around(t);
                let at = |v: usize, f: usize, (px, py): (f32, f32)| {
                    let (here, there) = (&g.views[v], &g.views[f]);
                    (here.run == there.run).then_some((px + (there.x - here.x) as f32, py + (there.y - here.y) as f32))
                };
                self.frames.iter().zip(&self.places).map(|(&f, &p)| [at(a, f, p), at(b, f, p)]).collect()
            }
            _ => Vec::new(),
        };
        let own = |i: usize, j: usize| -> bool {
            let Some(places) = seen.get(j) else { return false };
            let (cx, cy) = (((i % cells.cols) as f32 + 0.5) * CELL as f32, ((i / cells.cols) as f32 + 0.5) * CELL as f32);
            places.iter().flatten().any(|&(x, y)| (x - cx).abs() < SAME_GROUND_PX && (y - cy).abs() < SAME_GROUND_PX)
        };
        let norms = &self.sq_norms;
        if lo == 0 && hi == self.len() {
            return None;
        }
        let mut best = vec![f32::INFINITY; m];
        const BLOCK: usize = 512;
        let mut dots = vec![0f32; m * BLOCK];
        for range in [0..lo, hi..self.len()] {
            let mut start = range.start;
            while start < range.end {
                let n = BLOCK.min(range.end - start);
                // dots (m × n) = q (m × dims) · bankᵀ (dims × n)
                let bank = &self.entries[start * self.dims..(start + n) * self.dims];
                matmul(m, n, self.dims, &mut dots, &q, 1, self.dims as isize, bank, self.dims as isize, 1);
                for (i, b) in best.iter_mut().enumerate() {
                    let row = &dots[i * n..(i + 1) * n];
                    for (j, &d) in row.iter().enumerate() {
                        let s = q_norms[i] + norms[start + j] - 2.0 * d;
                        if s < *b && !own(i, start + j) {
                            *b = s;
                        }
                    }
                }
                start += n;
            }
        }
        // A cell with nothing left to compare with: no distance for the frame.
        if best.iter().any(|s| !s.is_finite()) {
            return None;
        }
        let data = best.into_iter().map(|s| s.max(0.0).sqrt() * MAP_SCALE).collect();
        Some(Map { width: cells.cols, height: cells.rows, data })
    }
}

/// A cell kept for the bank: its frame's time, the frame, the cell's centre in it (pixels), the
/// cell.
type Kept = (f64, usize, (f32, f32), Vec<f32>);

/// A bank filled a frame at a time: the spread of every dimension over all cells offered, and
/// the cells of a fixed-seed sample of their positions (all when they fit).
struct BankBuilder {
    dims: usize,
    total: usize,
    keep: Vec<bool>,
    next: usize,
    sum: Vec<f64>,
    sq: Vec<f64>,
    kept: Vec<Kept>,
    frames: usize,
    left_out: usize,
}

impl BankBuilder {
    fn new(total: usize, dims: usize) -> Self {
        let keep = if total <= CAPACITY {
            vec![true; total]
        } else {
            let mut order: Vec<usize> = (0..total).collect();
            crate::rng::Rng::new(0xBA4C).shuffle(&mut order);
            let mut keep = vec![false; total];
            order[..CAPACITY].iter().for_each(|&i| keep[i] = true);
            keep
        };
        BankBuilder { dims, total, keep, next: 0, sum: vec![0.0; dims], sq: vec![0.0; dims], kept: Vec::new(), frames: 0, left_out: 0 }
    }

    fn add(&mut self, time_s: f64, cells: &Cells, leave_out: Option<&[bool]>) {
        let frame = self.frames;
        self.frames += 1;
        if cells.dims != self.dims {
            return;
        }
        for (k, cell) in cells.data.chunks_exact(self.dims).enumerate() {
            if self.next >= self.total {
                return;
            }
            for (k, &v) in cell.iter().enumerate() {
                self.sum[k] += v as f64;
                self.sq[k] += (v as f64) * (v as f64);
            }
            let out = leave_out.is_some_and(|l| l.get(k).copied().unwrap_or(false));
            self.left_out += out as usize;
            if self.keep[self.next] && !out {
                let place = (((k % cells.cols) as f32 + 0.5) * CELL as f32, ((k / cells.cols) as f32 + 0.5) * CELL as f32);
                self.kept.push((time_s, frame, place, cell.to_vec()));
            }
            self.next += 1;
        }
    }

    fn finish(mut self, ground: Option<Ground>) -> Option<MemoryBank> {
        if self.next == 0 {
            return None;
        }
        let n = self.next as f64;
        let inv_sd: Vec<f32> =
            (0..self.dims).map(|k| 1.0 / ((self.sq[k] / n - (self.sum[k] / n).powi(2)).max(1e-6).sqrt() as f32)).collect();
        // Stable: cells of one time keep the order they came in.
        self.kept.sort_by(|a, b| a.0.total_cmp(&b.0));
        let times = self.kept.iter().map(|c| c.0).collect();
        let frames = self.kept.iter().map(|c| c.1).collect();
        let places = self.kept.iter().map(|c| c.2).collect();
        let entries: Vec<f32> = self.kept.iter().flat_map(|(_, _, _, cell)| cell.iter().zip(&inv_sd).map(|(v, s)| v * s)).collect();
        let sq_norms = entries.chunks_exact(self.dims).map(|e| e.iter().map(|v| v * v).sum()).collect();
        let ground = ground.filter(|g| {
            g.views.len() == self.frames && g.width > 0.0 && g.height > 0.0 && g.views.windows(2).all(|w| w[0].time_s <= w[1].time_s)
        });
        let left_out = self.left_out as f64 / n;
        Some(MemoryBank { dims: self.dims, inv_sd, times, frames, places, ground, entries, sq_norms, left_out })
    }
}

/// Which [`CELL`]-pixel cells of `map` (at the model's input size) hold a value of at least
/// `level`, with the 8 cells around each (a cell's descriptor pools its neighbours): one flag
/// per cell, row-major.
pub fn cells_above(map: &Map, level: f32) -> Vec<bool> {
    let (cols, rows) = (map.width / CELL, map.height / CELL);
    let mut hot = vec![false; cols * rows];
    for cy in 0..rows {
        for cx in 0..cols {
            hot[cy * cols + cx] = (cy * CELL..(cy + 1) * CELL)
                .any(|y| map.data[y * map.width + cx * CELL..y * map.width + (cx + 1) * CELL].iter().any(|&v| v >= level));
        }
    }
    let mut out = vec![false; cols * rows];
    for cy in 0..rows {
        for cx in 0..cols {
            out[cy * cols + cx] =
                (cy.saturating_sub(1)..(cy + 2).min(rows)).any(|y| (cx.saturating_sub(1)..(cx + 2).min(cols)).any(|x| hot[y * cols + x]));
        }
    }
    out
}

/// A cell map brought to `width`×`height` pixels by bilinear interpolation between cell centres
/// (clamped at the edges).
pub fn upsample(cells: &Map, width: usize, height: usize) -> Map {
    let coord = |i: usize, out: usize, n: usize| -> (usize, usize, f32) {
        let f = ((i as f32 + 0.5) * n as f32 / out as f32 - 0.5).clamp(0.0, (n - 1) as f32);
        let a = f.floor() as usize;
        (a, (a + 1).min(n - 1), f - a as f32)
    };
    let xs: Vec<_> = (0..width).map(|x| coord(x, width, cells.width)).collect();
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        let (y0, y1, fy) = coord(y, height, cells.height);
        for &(x0, x1, fx) in &xs {
            let top = cells.at(x0, y0) * (1.0 - fx) + cells.at(x1, y0) * fx;
            let bottom = cells.at(x0, y1) * (1.0 - fx) + cells.at(x1, y1) * fx;
            data.push(top * (1.0 - fy) + bottom * fy);
        }
    }
    Map { width, height, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(values: &[[f32; 2]]) -> Cells {
        Cells { cols: values.len(), rows: 1, dims: 2, data: values.iter().flatten().copied().collect() }
    }

    /// A cell's distance is to the nearest bank cell outside the frame's time window, found by
    /// brute force the same way.
    #[test]
    fn a_cell_s_novelty_is_its_distance_to_the_nearest_cell_seen_at_another_time() {
        let a = cells(&[[0.0, 0.0], [1.0, 0.0]]);
        let b = cells(&[[5.0, 5.0], [1.0, 1.0]]);
        let bank = MemoryBank::build(&[(0.0, &a), (10.0, &b)], None).unwrap();
        assert_eq!(bank.len(), 4);
        let q = cells(&[[5.0, 5.0], [0.0, 0.0]]);
        // At t = 10, b's cells are excluded: [5,5] is far from a's cells, [0,0] is one of them.
        let near_b = bank.distances(&q, Some(10.0)).unwrap();
        let inv: Vec<f32> = bank.inv_sd.clone();
        let d = |p: [f32; 2], r: [f32; 2]| (((p[0] - r[0]) * inv[0]).powi(2) + ((p[1] - r[1]) * inv[1]).powi(2)).sqrt() * MAP_SCALE;
        assert!((near_b.data[0] - d([5.0, 5.0], [1.0, 0.0])).abs() < 1e-3, "{:?}", near_b.data);
        assert!(near_b.data[1].abs() < 1e-3);
        // At t = 0, a's are excluded: [5,5] is in b, [0,0] nearest b's [1,1].
        let near_a = bank.distances(&q, Some(0.0)).unwrap();
        assert!(near_a.data[0].abs() < 1e-3);
        assert!((near_a.data[1] - d([0.0, 0.0], [1.0, 1.0])).abs() < 1e-3, "{:?}", near_a.data);
        // A still has every cell as a neighbour; a window covering the whole bank leaves nothing
        // to compare with.
        assert!(bank.distances(&q, None).unwrap().data.iter().all(|v| v.abs() < 1e-3));
        let short = MemoryBank::build(&[(0.0, &a), (1.0, &b)], None).unwrap();
        assert_eq!(short.distances(&q, Some(0.5)), None);
    }

    /// With the views known, a cell is not compared with the bank cells that showed its own
    /// ground: an object the camera passed 20 s before, seen again at the place the motion
    /// puts it, stays novel, while the seabed around it still has the rest of that frame to be
    /// normal by; with every cell's ground seen only there, there is no distance at all.
    #[test]
    fn a_cell_is_not_compared_with_bank_cells_that_showed_its_ground() {
        // 20 cells in a row (160 px): seabed [1, 1] with the object [9, 9] at column 10 in the
        // frame at 0 s, at column 2 in the frame at 20 s: the camera moved 64 px on.
        let row =
            |object: usize| -> Cells { cells(&(0..20).map(|c| if c == object { [9.0, 9.0] } else { [1.0, 1.0] }).collect::<Vec<_>>()) };
        let (then, elsewhere, now) = (row(10), cells(&[[4.0, 0.0]; 20]), row(2));
        let frames = [(0.0, &then), (10.0, &elsewhere), (20.0, &now)];
        let view = |time_s: f64, run: usize, x: f64| View { time_s, run, x, y: 0.0 };
        let by_time = MemoryBank::build(&frames, None).unwrap().distances(&now, Some(20.0)).unwrap();
        assert!(by_time.data.iter().all(|d| d.abs() < 1e-3), "by time alone the object is its own neighbour");
        // Content moved 64 px left from 0 s to 20 s: the camera 64 px right; 10 s far away.
        let ground = Ground { width: 160.0, height: 8.0, views: vec![view(0.0, 0, 0.0), view(10.0, 0, 1000.0), view(20.0, 0, 64.0)] };
        let by_ground = MemoryBank::build(&frames, Some(ground.clone())).unwrap().distances(&now, Some(20.0)).unwrap();
        assert!(by_ground.data[2] > 1.0, "{:?}", by_ground.data);
        for c in (0..20).filter(|&c| c != 2) {
            assert!(by_ground.data[c].abs() < 1e-3, "seabed cell {c}: {:?}", by_ground.data);
        }
        // A run broken (no measured motion between them): other ground, as by time.
        let broken = Ground { views: vec![view(0.0, 0, 0.0), view(10.0, 1, 0.0), view(20.0, 2, 0.0)], ..ground.clone() };
        assert_eq!(MemoryBank::build(&frames, Some(broken)).unwrap().distances(&now, Some(20.0)).unwrap(), by_time);
        // Every frame on one ground, two cells each: no cell has anything to compare with.
        let (a, b, q) = (cells(&[[0.0, 0.0], [1.0, 0.0]]), cells(&[[5.0, 5.0], [1.0, 1.0]]), cells(&[[5.0, 5.0], [0.0, 0.0]]));
        let small = [(0.0, &a), (10.0, &b), (20.0, &q)];
        let dwelling = Ground { width: 16.0, height: 8.0, views: vec![view(0.0, 0, 0.0), view(10.0, 0, 4.0), view(20.0, 0, 8.0)] };
        assert_eq!(MemoryBank::build(&small, Some(dwelling.clone())).unwrap().distances(&q, Some(20.0)), None);
        assert_eq!(dwelling.dwelling(), 1.0);
        // Views that do not fit the frames (another count) are not used.
        let short = Ground { width: 160.0, height: 8.0, views: vec![view(0.0, 0, 0.0)] };
        assert_eq!(MemoryBank::build(&frames, Some(short)).unwrap().distances(&now, Some(20.0)).unwrap(), by_time);
    }

    /// More cells than the capacity: the same sample every time.
    #[test]
    fn a_full_bank_keeps_the_same_cells_every_time() {
        let many: Vec<Cells> = (0..10)
            .map(|k| Cells { cols: 30, rows: 20, dims: 2, data: (0..1200).map(|i| ((i * 7 + k * 13) % 97) as f32).collect() })
            .collect();
        let frames: Vec<(f64, &Cells)> = many.iter().enumerate().map(|(k, c)| (k as f64 * 4.0, c)).collect();
        let a = MemoryBank::build(&frames, None).unwrap();
        let b = MemoryBank::build(&frames, None).unwrap();
        assert_eq!(a.len(), CAPACITY);
        assert_eq!((a.times.clone(), a.entries.clone()), (b.times, b.entries));
    }

    /// A cell is flagged when any of its pixels reaches the level, and so are the cells around
    /// it; a map below the level everywhere flags nothing.
    #[test]
    fn the_cells_above_a_level_are_found_with_the_cells_around_them() {
        let mut m = Map { width: 5 * CELL, height: 4 * CELL, data: vec![1.0; 5 * CELL * 4 * CELL] };
        assert!(cells_above(&m, 2.0).iter().all(|&f| !f));
        // One pixel in cell (3, 2).
        m.data[(2 * CELL + 5) * m.width + 3 * CELL + 7] = 2.0;
        let flags = cells_above(&m, 2.0);
        for cy in 0..4 {
            for cx in 0..5 {
                let near = (2..=4).contains(&cx) && (1..=3).contains(&cy);
                assert_eq!(flags[cy * 5 + cx], near, "cell ({cx}, {cy})");
            }
        }
    }

    /// Cells left out of a bank are never a query's neighbours, though they count for the
    /// dimensions' spread: an object seen in two frames far apart is its own neighbour in a bank
    /// that keeps both, not in one that leaves its cells out.
    #[test]
    fn a_cell_left_out_of_the_bank_is_nobody_s_neighbour() {
        let frame =
            |object: bool| cells(&(0..6).map(|c| if object && c == 2 { [9.0, 9.0] } else { [1.0, c as f32 * 0.1] }).collect::<Vec<_>>());
        let (then, now) = (frame(true), frame(true));
        let frames = [(0.0, &then), (20.0, &now)];
        let kept = MemoryBank::build(&frames, None).unwrap();
        assert!(kept.distances(&now, Some(20.0)).unwrap().data[2].abs() < 1e-3, "the object's twin 20 s before");
        let mut b = BankBuilder::new(12, 2);
        b.add(0.0, &then, Some(&[false, false, true, false, false, false]));
        b.add(20.0, &now, None);
        let left_out = b.finish(None).unwrap();
        assert_eq!(left_out.len(), 11);
        assert!((left_out.left_out() - 1.0 / 12.0).abs() < 1e-9);
        assert_eq!(left_out.inv_sd, kept.inv_sd, "the spread is over every cell offered");
        let d = left_out.distances(&now, Some(20.0)).unwrap();
        assert!(d.data[2] > 10.0, "{:?}", d.data);
        assert!(d.data.iter().enumerate().filter(|&(c, _)| c != 2).all(|(_, v)| v.abs() < 1e-3), "{:?}", d.data);
    }

    #[test]
    fn upsampling_keeps_a_flat_map_flat_and_puts_cells_where_they_were() {
        let m = Map { width: 2, height: 1, data: vec![0.0, 8.0] };
        let u = upsample(&m, 8, 4);
        assert_eq!((u.width, u.height), (8, 4));
        assert_eq!(u.at(0, 0), 0.0);
        assert_eq!(u.at(7, 3), 8.0);
        assert!(u.at(3, 0) < u.at(4, 0));
        let flat = upsample(&Map { width: 3, height: 3, data: vec![2.0; 9] }, 24, 24);
        assert!(flat.data.iter().all(|&v| (v - 2.0).abs() < 1e-6));
    }

    /// Seabed that drifts past the camera, and in one frame a can-red disc: its cells are far
    /// from everything seen at other times, the seabed's are not.
    #[test]
    fn what_is_seen_at_one_time_only_stands_out_and_what_recurs_does_not() {
        let net = EfficientNetLite0::shipped().unwrap();
        let (w, h) = (64usize, 64usize);
        let frame = |t: usize, disc: bool| -> TrainImage {
            TrainImage::painted(w, h, t as f64, |x, y| {
                let sand = 90.0 + 25.0 * (((x + 3 * t) as f32 * 0.7).sin() * (y as f32 * 0.5).cos());
                if disc && (x as f32 - 40.0).powi(2) + (y as f32 - 24.0).powi(2) < 64.0 {
                    [200.0, 30.0, 30.0]
                } else {
                    [sand * 0.8, sand, sand * 0.7]
                }
            })
        };
        let spread: Vec<TrainImage> = (0..20).map(|t| frame(t, false)).collect();
        let refs: Vec<&TrainImage> = spread.iter().collect();
        let bank = MemoryBank::learn(&net, &refs, None, None).unwrap();
        assert_eq!(bank.len(), 20 * 8 * 8);
        let with = bank.distances(&describe(&net, &frame(10, true)), Some(10.0)).unwrap();
        let without = bank.distances(&describe(&net, &frame(10, false)), Some(10.0)).unwrap();
        // The disc's cell (x 40, y 24 → cell 5, 3) against the same frame's far corner and the
        // same place without the disc.
        let (disc, corner) = (with.at(5, 3), with.at(0, 7));
        assert!(disc > 2.0 * corner && disc > 2.0 * without.at(5, 3), "disc {disc}, corner {corner}, no disc {}", without.at(5, 3));
    }
}
