//! Choosing the mask threshold without ground truth, from the footage's own reconstruction
//! errors (in the spirit of BIIGLE's MAIA, which thresholds at a percentile of the error of the
//! very volume it reviews).
//!
//! Inspection footage is mostly normal, in two senses that objects break differently:
//! - *at each place in the picture*: objects pass through the frame with the moving camera, so
//!   any one pixel position shows an object in few of the frames spread over a dive, even where
//!   every frame shows one somewhere (dense footage: the shipped sample, a colonised stretch of
//!   pipe). Per position, the level its error exceeds in a tenth of the frames (90th percentile
//!   over time); the 99.9th percentile of that over positions.
//! - *in most frames*: where the ROV holds station on an object, the object stays at one place
//!   in many frames, but fewer than half of them. The median over frames of each frame's
//!   99.9th-percentile error.
//!
//! - *in most of the picture*: real footage often shows an object in every frame of a stretch,
//!   large and at much the same place (a bag filling a third of the picture while the ROV
//!   hovers over it, a field of cans), and then both estimates above are the object's own
//!   error. Per frame, the picture is cut into a grid of cells and each cell's 99.9th
//!   percentile taken; the upper quartile over the cells is a level reached in a quarter of
//!   the picture, which objects covering fewer cells cannot set; scaled by a factor (the
//!   hardest normal places are worse than a quarter of the picture), median over frames.
//!
//! All three estimate how badly *normal* pixels are reconstructed where the seabed or pipe is
//! hardest (on clean footage the first two agree: measured with the truth, their ratio to the
//! normal pixels' level averages 0.96 and 1 by definition), and objects can only raise each,
//! so the normal level is the lowest; the threshold is that times a margin.
//!
//! (The first rule used only the per-frame estimate, ×1.5: it took the objects' own error for
//! the normal level as soon as more than half the frames showed one — on the shipped sample it
//! set 61.8 where the normal pixels' level, measured with the truth, is 15.3, and found 2 of the
//! 12 objects. `examples/threshold_rules` compares the rules; the README has the figures.)

use rayon::prelude::*;

use super::mask::Map;

/// The share of frames in which a position's normal error may exceed the level.
pub const TIME_QUANTILE: f64 = 0.9;
/// Quantile over positions of the per-position level.
pub const SPACE_QUANTILE: f64 = 0.999;
/// Quantile of each frame's errors in the per-frame estimate.
pub const FRAME_PERCENTILE: f64 = 0.999;
/// Cells per side of the grid in the per-cell estimate.
pub const CELL_GRID: usize = 8;
/// Quantile of each cell's errors, and the quantile over a frame's cells.
pub const CELL_QUANTILE: f64 = 0.999;
pub const OVER_CELLS: f64 = 0.75;
/// From the per-cell level to the hardest normal places' (chosen on Trash-ICRA19's train/
/// frames and the synth validation dives together: docs/results/2026-12-18-threshold-cells.md).
pub const CELL_FACTOR: f32 = 2.0;
/// From a frame's median cell to a normal level ([`Levels::median_cell`]): on seabed whose cells
/// are alike the upper quartile over the cells is about 1.7 × the median cell, so there this
/// is above the per-cell estimate (2 × the upper quartile); where objects fill more than a
/// quarter of the cells (a debris field) the upper quartile is the objects' own level, far
/// above the median cell. Chosen on a third of J-EDI's `train/` against 3.0
/// (docs/results/2026-12-24-union-cap.md).
pub const MEDIAN_CELL_FACTOR: f32 = 3.4;
/// The fewest maps the median cell's level is taken from: as many as a fit needs. From a
/// handful of frames the overlay is not learnt, and a lower threshold let its text through.
pub const MEDIAN_CELL_MIN_FRAMES: usize = 8;
/// Margin above the normal level (chosen on the validation dives, where it keeps the frame
/// false-positive rate near the first rule's; docs/method/novelty.md).
pub const MARGIN: f32 = 1.75;

/// The `q`-quantile of the values (0 ≤ q ≤ 1), by sorting a copy.
pub fn quantile(values: &[f32], q: f64) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    // The k-th smallest, as sorting would give it (a selection, not a sort).
    *v.select_nth_unstable_by(k, f32::total_cmp).1
}

/// Per position, the `q`-quantile of the maps' values over the maps (all of one size).
pub fn quantile_over_time(maps: &[Map], q: f64) -> Vec<f32> {
    let Some(first) = maps.first() else { return Vec::new() };
    let n = first.data.len();
    let k = ((maps.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    (0..n)
        .into_par_iter()
        .with_min_len(1024)
        .map_init(
            || Vec::with_capacity(maps.len()),
            |col: &mut Vec<f32>, i| {
                col.clear();
                col.extend(maps.iter().map(|m| m.data.get(i).copied().unwrap_or(0.0)));
                *col.select_nth_unstable_by(k, f32::total_cmp).1
            },
        )
        .collect()
}

/// The percentile rule's threshold and normal level on a set of difference maps, and the
/// median cell's normal level ([`levels`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Levels {
    pub threshold: f32,
    pub normal: f32,
    /// [`MEDIAN_CELL_FACTOR`] times the median over the maps of each map's median cell (the 0.5
    /// quantile over its cells of each cell's [`CELL_QUANTILE`]): a normal level that objects
    /// filling more than a quarter of the picture cannot set. None from fewer than
    /// [`MEDIAN_CELL_MIN_FRAMES`] maps. (Used where the model redraws the footage badly: where
    /// it fits it, its maps less their baseline are near zero in most cells.)
    pub median_cell: Option<f32>,
}

/// The unsupervised threshold of a set of difference maps (0–255 scale, one size), and the
/// normal level it was derived from.
pub fn unsupervised_threshold(maps: &[Map]) -> (f32, f32) {
    let l = levels(maps);
    (l.threshold, l.normal)
}

/// The percentile rule's levels and the median cell's on a set of difference maps (0–255
/// scale, one size), from one pass over each map's cells.
pub fn levels(maps: &[Map]) -> Levels {
    let by_place = quantile(&quantile_over_time(maps, TIME_QUANTILE), SPACE_QUANTILE);
    // Each frame's 99.9th percentile, its per-cell level and its median cell.
    let per_map: Vec<(f32, [f32; 2])> =
        maps.par_iter().map(|m| (quantile(&m.data, FRAME_PERCENTILE), cell_levels_at(m, [OVER_CELLS, 0.5]))).collect();
    let of = |f: fn(&(f32, [f32; 2])) -> f32| quantile(&per_map.iter().map(f).collect::<Vec<_>>(), 0.5);
    let by_frame = of(|p| p.0);
    let by_cells = CELL_FACTOR * of(|p| p.1[0]);
    let normal = by_place.min(by_frame).min(by_cells);
    let median_cell = (maps.len() >= MEDIAN_CELL_MIN_FRAMES).then(|| MEDIAN_CELL_FACTOR * of(|p| p.1[1]));
    Levels { threshold: threshold_of(normal), normal, median_cell }
}

/// The threshold of a normal level: the margin above it, within 5–200.
pub fn threshold_of(normal: f32) -> f32 {
    (normal * MARGIN).clamp(5.0, 200.0)
}

/// A frame's per-cell level: the [`OVER_CELLS`] quantile over a [`CELL_GRID`]² grid of each
/// cell's [`CELL_QUANTILE`] (cells as even as the map's size allows; an empty one is skipped).
pub fn cell_level(m: &Map) -> f32 {
    cell_levels_at(m, [OVER_CELLS])[0]
}

/// A frame's quantiles `over` over the cells' [`CELL_QUANTILE`] (as [`cell_level`]), the
/// cells' levels computed once for all of them.
fn cell_levels_at<const N: usize>(m: &Map, over: [f64; N]) -> [f32; N] {
    let g = CELL_GRID;
    let mut levels = Vec::with_capacity(g * g);
    let mut cell = Vec::new();
    for cy in 0..g {
        let (y0, y1) = (cy * m.height / g, (cy + 1) * m.height / g);
        for cx in 0..g {
            let (x0, x1) = (cx * m.width / g, (cx + 1) * m.width / g);
            cell.clear();
            for y in y0..y1 {
                cell.extend_from_slice(&m.data[y * m.width + x0..y * m.width + x1]);
            }
            if !cell.is_empty() {
                levels.push(quantile(&cell, CELL_QUANTILE));
            }
        }
    }
    over.map(|q| quantile(&levels, q))
}

/// Pixelwise median of maps of one size.
pub fn median_map(maps: &[Map]) -> Option<Map> {
    let first = maps.first()?;
    // The middle value at each position (the upper one of an even count): the 0.5-quantile over
    // time, whose rank round((n − 1) / 2) is n / 2.
    Some(Map { width: first.width, height: first.height, data: quantile_over_time(maps, 0.5) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_map_is_each_position_s_middle_value() {
        let mut c = Map::new(3, 3);
        c.data[0] = 4.0;
        let base = median_map(&[c.clone(), Map::new(3, 3), Map::new(3, 3)]).unwrap();
        assert_eq!(base.at(0, 0), 0.0);
        // Of an even count, the upper middle value (as sorting and taking n / 2 gave it).
        let four: Vec<Map> = [4.0, 1.0, 3.0, 2.0].iter().map(|&v| Map { width: 2, height: 1, data: vec![v, -v] }).collect();
        assert_eq!(median_map(&four).unwrap().data, vec![3.0, -2.0]);
        assert!(median_map(&[]).is_none());
    }

    /// Normal error 0..19 at every position (position-dependent), so the normal level is 19.
    fn normal_frame() -> Map {
        let mut m = Map::new(100, 100);
        for (i, v) in m.data.iter_mut().enumerate() {
            *v = ((i + i / 100) % 20) as f32;
        }
        m
    }

    fn put_object(m: &mut Map, x0: usize, y0: usize, side: usize) {
        for y in y0..y0 + side {
            for x in x0..x0 + side {
                m.data[y * 100 + x] = 150.0;
            }
        }
    }

    /// Ten normal frames, the first three with a 20×20 object (4 % of the frame) at `place(i)`.
    fn three_of_ten_with_an_object(place: impl Fn(usize) -> (usize, usize)) -> Vec<Map> {
        (0..10)
            .map(|i| {
                let mut m = normal_frame();
                if i < 3 {
                    let (x, y) = place(i);
                    put_object(&mut m, x, y, 20);
                }
                m
            })
            .collect()
    }

    #[test]
    fn a_minority_of_frames_with_objects_does_not_move_the_threshold() {
        let maps = three_of_ten_with_an_object(|i| (30 * i, 20 * i)); // a new place each time
        let (t, normal) = unsupervised_threshold(&maps);
        assert_eq!(normal, 19.0);
        assert!((t - 19.0 * MARGIN).abs() < 1e-4, "{t}");
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
    }

    #[test]
    fn an_object_held_at_one_place_in_a_minority_of_frames_does_not_set_the_threshold() {
        // Station keeping: the same place shows an object in 3 of 10 frames (above a tenth, so
        // the per-place estimate alone would take it for normal).
        let maps = three_of_ten_with_an_object(|_| (40, 40));
        assert_eq!(quantile(&quantile_over_time(&maps, TIME_QUANTILE), SPACE_QUANTILE), 150.0);
        let (t, normal) = unsupervised_threshold(&maps);
        assert_eq!(normal, 19.0, "threshold {t}");
    }

    #[test]
    fn objects_in_every_frame_at_moving_places_do_not_set_the_threshold() {
        // Dense footage: each of 40 frames shows an object (1 % of the frame, error 150), at a
        // place that moves with the camera, so that no position shows one in more than a tenth
        // of the frames. The first rule (median over frames of each frame's 99.9th percentile)
        // took 150 for the normal level.
        let mut cover = vec![0u32; 100 * 100];
        let maps: Vec<Map> = (0..40)
            .map(|f| {
                let mut m = normal_frame();
                put_object(&mut m, (f * 23) % 90, (f * 37) % 90, 10);
                for (c, v) in cover.iter_mut().zip(&m.data) {
                    *c += (*v == 150.0) as u32;
                }
                m
            })
            .collect();
        assert!(cover.iter().all(|&c| c <= 4), "objects must move: {}", cover.iter().max().unwrap());
        let (t, normal) = unsupervised_threshold(&maps);
        assert_eq!(normal, 19.0, "threshold {t}");
        let old: Vec<f32> = maps.iter().map(|m| quantile(&m.data, 0.999)).collect();
        assert_eq!(quantile(&old, 0.5), 150.0, "the case the first rule got wrong");
    }

    #[test]
    fn a_large_object_held_in_every_frame_does_not_set_the_threshold() {
        // A hovering ROV: a 24×24 object (6 % of the picture, 4 of the 64 cells) at one place
        // in every frame. Per place and per frame it is the 99.9th percentile; per cell it is
        // not, and the threshold stays below its error.
        let maps: Vec<Map> = (0..20)
            .map(|_| {
                let mut m = normal_frame();
                put_object(&mut m, 38, 38, 24);
                m
            })
            .collect();
        assert_eq!(quantile(&quantile_over_time(&maps, TIME_QUANTILE), SPACE_QUANTILE), 150.0);
        assert_eq!(cell_level(&maps[0]), 19.0);
        let (t, normal) = unsupervised_threshold(&maps);
        assert_eq!(normal, CELL_FACTOR * 19.0);
        assert!(t < 150.0, "threshold {t} above the object");
    }

    #[test]
    fn cells_cover_a_map_whose_size_the_grid_does_not_divide() {
        // 10×3: for a height under 8 some rows of the grid are empty (skipped); the cells that
        // exist hold every pixel, and one hot pixel in one of 24 cells stays below the quartile.
        let mut m = Map::new(10, 3);
        m.data[29] = 99.0;
        assert_eq!(cell_level(&m), 0.0);
        let all_hot = Map { width: 10, height: 3, data: vec![7.0; 30] };
        assert_eq!(cell_level(&all_hot), 7.0);
        assert_eq!(cell_level(&Map::new(0, 0)), 0.0);
    }

    #[test]
    fn quantile_over_time_is_per_position() {
        let mut a = Map::new(2, 1);
        a.data = vec![1.0, 10.0];
        let mut b = Map::new(2, 1);
        b.data = vec![3.0, 20.0];
        let mut c = Map::new(2, 1);
        c.data = vec![2.0, 30.0];
        assert_eq!(quantile_over_time(&[a.clone(), b.clone(), c.clone()], 0.5), vec![2.0, 20.0]);
        assert_eq!(quantile_over_time(&[a, b, c], 1.0), vec![3.0, 30.0]);
        assert!(quantile_over_time(&[], 0.9).is_empty());
    }
}
