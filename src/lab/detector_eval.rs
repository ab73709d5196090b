//! Evaluating a detector against synthetic ground truth: mask Dice, frame-level false positive
//! and false negative rates, pixel AUROC and object recall; and choosing the mask threshold by
//! a Dice sweep (the thesis's thresholds 0, 5, 10, 20, …, 90 on 0–255 differences).

use std::collections::HashMap;
use std::path::PathBuf;

use serde::Serialize;

use crate::ingest::{self, IngestOptions, Sampling};
use crate::novelty::infer::{overlay_and_lines, Detector, ThresholdOrigin, OVERLAY_SAMPLE_FRAMES};
use crate::novelty::mask::{box_blur, detect, dice, residual, Map, Mask, MaskParams};
use crate::novelty::selffit::{fit_to_footage_images, FitPlan, FitReport};
use crate::novelty::threshold::median_map;
use crate::novelty::{NoveltyError, TrainImage};
use crate::progress::Progress;
use crate::synth::truth::{read_mask, Truth};

/// The thesis's threshold sweep.
pub const SWEEP: &[f32] = &[0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0];

/// An object must show this many pixels (at the truth's size) for its frame to count as a
/// frame with an object; frames whose objects all show less are left out of the frame rates
/// (an object half a fin inside the picture is not a miss nor a false alarm).
pub const MIN_VISIBLE_PX: u32 = 64;

/// One evaluated frame: the difference map (model size) and the truth.
struct EvalFrame {
    dir: usize,
    frame: u64,
    diff: Map,
    truth: Vec<u16>,
    /// Object ids with at least MIN_VISIBLE_PX pixels.
    visible: Vec<u32>,
    /// Any object pixel at all.
    any: bool,
}

/// Everything needed to score thresholds: difference maps of every masked frame.
pub struct EvalSet {
    frames: Vec<EvalFrame>,
    /// Each folder's frame size (its truth's), by folder: folders may differ.
    truth_sizes: Vec<(u32, u32)>,
    excludes: Vec<Option<Mask>>,
    /// (dir, object id) → class, for every object visible with MIN_VISIBLE_PX somewhere.
    objects: HashMap<(usize, u32), String>,
    pub dirs: Vec<PathBuf>,
    /// A threshold of each folder's own, used by [`EvalSet::evaluate_own`]: the percentile
    /// rule's on the maps of the frames spread over its video, as a review with a model as it
    /// is sets one (with [`BaselineFrom::SpreadFrames`]), or the fit's (set by the caller).
    pub own_thresholds: Vec<Option<f32>>,
}

/// The figures `eval-detector` prints.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub threshold: f32,
    pub frames: usize,
    pub frames_with_objects: usize,
    pub frames_without_objects: usize,
    pub frames_left_out: usize,
    pub dice_mean: f64,
    pub dice_sd: f64,
    /// Mean Dice over all frames (an empty prediction on an empty frame scores 1). Not the
    /// sweep's criterion: dominated by the many frames without objects, it favours thresholds
    /// that find nothing (on the val dives it chose 60, which found 2 of 16 held-out objects).
    pub dice_all_frames: f64,
    pub false_positive_rate: f64,
    pub false_negative_rate: f64,
    pub pixel_auroc: f64,
    pub objects: usize,
    pub objects_detected: usize,
    pub object_recall: f64,
    /// Classes of the objects never detected.
    pub missed: Vec<String>,
    /// Frames with objects and those of them with no detection (the false negatives), by the
    /// visible area of the frame's largest object (pixels at the truth's size): up to each of
    /// [`SIZE_BUCKETS`], and above the last.
    pub misses_by_size: Vec<SizeBucket>,
}

/// Upper ends (pixels at the truth's size, 640×480 for synth) of the object sizes
/// [`EvalReport::misses_by_size`] counts: 16², 32², 64².
pub const SIZE_BUCKETS: [u32; 3] = [256, 1024, 4096];

/// One size class of frames with objects.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SizeBucket {
    /// Largest object up to this many pixels (`None`: above the last bucket).
    pub up_to_px: Option<u32>,
    pub frames: usize,
    pub missed: usize,
}

/// What a frame's difference is taken against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reference {
    /// The detector's reconstruction of it (the detector under evaluation).
    Model,
    /// The same frame rendered again without its objects (synth's renderer, from the settings
    /// `truth.json` records): what a perfect reconstruction would be, so the figures are the
    /// ceiling of reconstruction-based detection with the detector's difference, smoothing and
    /// thresholds on this footage (the decoded video's compression error is all that is left
    /// on normal pixels).
    CleanRender,
}

/// How [`EvalSet::build_with`] evaluates.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub reference: Reference,
    /// Count an object in a frame only when its contrast there is at least this: the mean
    /// absolute change (0–255, over the three channels) it makes to the pixels it covers outside
    /// the truth's overlay regions, from the frame rendered with and without it. An object the
    /// water has faded into the background, or one wholly under the burned-in text, is then
    /// left out like a sliver (its frame counts neither as a miss nor as a false alarm). Needs
    /// the scene rebuilt from `truth.json`.
    pub min_contrast: Option<f32>,
    /// Where the usual error at each position, taken off before thresholding, comes from.
    pub baseline: BaselineFrom,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions { reference: Reference::Model, min_contrast: None, baseline: BaselineFrom::SpreadFrames }
    }
}

/// Where an evaluation's usual error at each position comes from, with the model's
/// reconstruction as the reference: as a review gets it, so that the maps scored are the ones
/// a review thresholds ([`Detector::anomaly_map`]). (Against clean renders, each folder's
/// median over all its frames: the detector's baseline is of its reconstructions.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaselineFrom {
    /// Learnt from the frames spread over each video, as a review with a model as it is
    /// (`--model`) learns it.
    SpreadFrames,
    /// The detector's own as it stands, and its overlay: one fitted to the (single) video
    /// learnt them from the frames its fit read, as the review's default does.
    Detector,
}

/// The pixels (row-major, at the truth's size) inside the truth's overlay regions.
fn overlay_pixels(truth: &Truth) -> Vec<bool> {
    let (w, h) = (truth.width as usize, truth.height as usize);
    let mut m = vec![false; w * h];
    for &[x0, y0, x1, y1] in &truth.overlay_regions {
        for y in (y0 as usize).min(h)..(y1 as usize).min(h) {
            for x in (x0 as usize).min(w)..(x1 as usize).min(w) {
                m[y * w + x] = true;
            }
        }
    }
    m
}

/// Each object's contrast in a frame: the mean absolute change over the three channels that it
/// makes to the pixels it covers outside `overlay` (`with`: the frame rendered with its
/// objects, `clean`: without); 0 for an object wholly under the overlay.
pub fn object_contrast(with: &crate::synth::render::Rendered, clean: &[u8], overlay: &[bool]) -> HashMap<u32, f32> {
    let mut sums: HashMap<u32, (f64, usize)> = HashMap::new();
    for (i, &id) in with.ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let e = sums.entry(id as u32).or_default();
        if overlay.get(i).copied().unwrap_or(false) {
            continue;
        }
        let d: i32 = (0..3).map(|c| (with.rgb[i * 3 + c] as i32 - clean[i * 3 + c] as i32).abs()).sum();
        e.0 += d as f64 / 3.0;
        e.1 += 1;
    }
    sums.into_iter().map(|(id, (s, n))| (id, if n == 0 { 0.0 } else { (s / n as f64) as f32 })).collect()
}

/// The contrast of every object in each of `frames` (see [`object_contrast`]), by (object id,
/// frame index), from the folder's scene rebuilt from its truth.
pub fn contrasts_of(truth: &Truth, dir: &std::path::Path, frames: &[u64]) -> Result<HashMap<(u32, u64), f32>, NoveltyError> {
    use rayon::prelude::*;
    let scene = clean_scene(truth, dir)?;
    let overlay = overlay_pixels(truth);
    let mut frames = frames.to_vec();
    frames.sort_unstable();
    let mut out = HashMap::new();
    for chunk in frames.chunks(64) {
        scene.forget_ground_before(scene.pose_at(chunk[0]).s - 4.0);
        let each: Vec<(u64, HashMap<u32, f32>)> =
            chunk.par_iter().map(|&i| (i, object_contrast(&scene.render(i, true), &scene.render(i, false).rgb, &overlay))).collect();
        for (i, c) in each {
            out.extend(c.into_iter().map(|(id, v)| ((id, i), v)));
        }
    }
    Ok(out)
}

/// Where the objects of a synth folder show at least a contrast (`--min-contrast`): their
/// [`contrasts_of`] the frames asked for, held against it.
pub struct ContrastFilter {
    contrast: HashMap<(u32, u64), f32>,
    min: f32,
}

impl ContrastFilter {
    pub fn of(truth: &Truth, dir: &std::path::Path, frames: &[u64], min: f32) -> Result<Self, NoveltyError> {
        Ok(ContrastFilter { contrast: contrasts_of(truth, dir, frames)?, min })
    }

    /// Whether object `id` shows at least the contrast in frame `frame` (one of those asked for).
    pub fn shows(&self, id: u32, frame: u64) -> bool {
        self.contrast.get(&(id, frame)).is_some_and(|&c| c >= self.min)
    }
}

/// The scene of a synth folder, checked to reproduce its first mask exactly.
fn clean_scene(truth: &Truth, dir: &std::path::Path) -> Result<crate::synth::render::Scene, NoveltyError> {
    let data = |e: String| NoveltyError::Data(format!("{}: {e}", dir.display()));
    let scene = crate::synth::scene_of_truth(truth).map_err(|e| data(e.to_string()))?;
    let first = truth.mask_frames().next().ok_or_else(|| data("no masked frames".into()))?;
    let (_, _, ids) = read_mask(&dir.join(Truth::mask_name(first))).map_err(data)?;
    if scene.render(first, true).ids != ids {
        return Err(data(format!("frame {first} rendered again does not match its mask: the scene cannot be rebuilt from truth.json")));
    }
    Ok(scene)
}

impl EvalSet {
    /// Runs the detector over every masked frame of the synth folders `dirs`. A detector
    /// whose settings weigh in a colour term (rarity, each place's usual colour, its surround)
    /// and that has none learnt yet learns each video's from frames spread over it, as a review
    /// does (one fitted to a video keeps its own); it is left as it came.
    pub fn build(det: &mut Detector, dirs: &[PathBuf], exclude_overlay: bool, progress: &Progress) -> Result<Self, NoveltyError> {
        Self::build_with(det, dirs, exclude_overlay, &EvalOptions::default(), progress)
    }

    /// [`EvalSet::build`] with the difference taken against `opts.reference`, counting the
    /// objects `opts.min_contrast` leaves.
    pub fn build_with(
        det: &mut Detector,
        dirs: &[PathBuf],
        exclude_overlay: bool,
        opts: &EvalOptions,
        progress: &Progress,
    ) -> Result<Self, NoveltyError> {
        if let Some(c) = opts.min_contrast {
            if !(c >= 0.0) {
                return Err(NoveltyError::Data(format!("the least contrast must be 0 or more, not {c}")));
            }
        }
        let given = det.learnt();
        let out = Self::build_each(det, !given.has_colours(), dirs, exclude_overlay, opts, progress);
        det.restore(given);
        out
    }

    fn build_each(
        det: &mut Detector,
        learn_colours: bool,
        dirs: &[PathBuf],
        exclude_overlay: bool,
        opts: &EvalOptions,
        progress: &Progress,
    ) -> Result<Self, NoveltyError> {
        let cfg = det.config().clone();
        let mut frames = Vec::new();
        let mut excludes = Vec::new();
        let mut objects = HashMap::new();
        let mut truth_sizes = Vec::new();
        let mut own_thresholds = Vec::new();
        let data = |e: String| NoveltyError::Data(e);
        for (k, dir) in dirs.iter().enumerate() {
            let truth = Truth::load(&dir.join("truth.json")).map_err(data)?;
            let truth_size = (truth.width, truth.height);
            truth_sizes.push(truth_size);
            let video = dir.join("video.mp4");
            // Frames spread over the video, as a review reads them: for the overlay, the colour
            // terms and the baseline.
            let colours =
                learn_colours && (det.settings.rarity.is_some() || det.settings.place_colour.is_some() || det.settings.surround.is_some());
            let learn_baseline = opts.reference == Reference::Model && opts.baseline == BaselineFrom::SpreadFrames && !det.uses_bank();
            let spread = if exclude_overlay || colours || learn_baseline {
                ingest::spread_frames(&video, OVERLAY_SAMPLE_FRAMES, &IngestOptions::default(), false).map_err(|e| data(e.to_string()))?
            } else {
                Vec::new()
            };
            let images: Vec<TrainImage> = spread.iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
            let refs: Vec<&TrainImage> = images.iter().collect();
            if colours {
                det.learn_colours(&refs);
            }
            let (exclude, lines) = match (exclude_overlay, opts.baseline) {
                (false, _) => (None, None),
                // (the fit learnt them from the frames it read)
                (true, BaselineFrom::Detector) => (det.exclude.clone(), det.overlay_lines.clone()),
                (true, BaselineFrom::SpreadFrames) => overlay_and_lines(&spread, cfg.width, cfg.height),
            };
            drop(spread);
            // As a review with a model as it is: the baseline, and the percentile rule's
            // threshold (held at the model's cap), from the maps of the frames spread over the
            // video, overlay left out. (The previous folder's baseline is not this one's, whether
            // or not one is learnt.)
            own_thresholds.push(None);
            if learn_baseline {
                det.baseline_map = None;
                det.exclude = exclude.clone();
                det.overlay_lines = lines;
                let diffs = det.difference_maps(&refs)?;
                det.learn_baseline_from(&diffs);
                own_thresholds[k] = (!diffs.is_empty()).then(|| det.learn_held_levels(&diffs).0);
            }
            drop(refs);
            drop(images);
            excludes.push(exclude);
            let class_of: HashMap<u32, String> = truth.objects.iter().map(|o| (o.id, o.class.clone())).collect();
            let area: HashMap<(u32, u64), u32> =
                truth.objects.iter().flat_map(|o| o.boxes.iter().map(move |b| ((o.id, b.frame), b.area))).collect();
            let first_of_dir = frames.len();
            let scene = if opts.reference == Reference::CleanRender { Some(clean_scene(&truth, dir)?) } else { None };
            let showing =
                opts.min_contrast.map(|min| ContrastFilter::of(&truth, dir, &truth.mask_frames().collect::<Vec<_>>(), min)).transpose()?;
            // Against renders, frames are decoded at full size and both scaled alike.
            let size = scene.is_none().then_some((cfg.width as u32, cfg.height as u32));
            let ingest_opts = IngestOptions { sampling: Sampling::Every(truth.mask_every), size, ..Default::default() };
            let mut src = ingest::open(&video, &ingest_opts).map_err(|e| data(e.to_string()))?;
            let mut batch = Vec::new();
            loop {
                let next = src.next_frame().map_err(|e| data(e.to_string()))?;
                if let Some(f) = &next {
                    batch.push(f.clone());
                }
                if batch.len() == 16 || (next.is_none() && !batch.is_empty()) {
                    let imgs: Vec<TrainImage> = batch.iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
                    let refs: Vec<&TrainImage> = imgs.iter().collect();
                    let maps = match &scene {
                        None => det.difference_maps(&refs)?,
                        Some(scene) => {
                            // Each frame rendered again without its objects.
                            use rayon::prelude::*;
                            scene.forget_ground_before(scene.pose_at(batch[0].index).s - 4.0);
                            let cleans: Vec<TrainImage> = batch
                                .par_iter()
                                .map(|f| {
                                    let clean = crate::ingest::Frame {
                                        index: f.index,
                                        time_s: f.time_s,
                                        width: f.width,
                                        height: f.height,
                                        rgb: scene.render(f.index, false).rgb,
                                    };
                                    TrainImage::from_frame(&clean, cfg.width, cfg.height)
                                })
                                .collect();
                            imgs.iter().zip(&cleans).map(|(i, c)| det.difference_between(i, c)).collect::<Result<Vec<Map>, _>>()?
                        }
                    };
                    for (f, diff) in batch.drain(..).zip(maps) {
                        let (tw, th, ids) = read_mask(&dir.join(Truth::mask_name(f.index))).map_err(data)?;
                        if (tw, th) != truth_size {
                            return Err(data(format!(
                                "{}: mask size {tw}x{th}, truth says {}x{}",
                                dir.display(),
                                truth_size.0,
                                truth_size.1
                            )));
                        }
                        let mut present: Vec<u32> = ids.iter().filter(|&&v| v != 0).map(|&v| v as u32).collect();
                        present.sort_unstable();
                        present.dedup();
                        let shows = |id: u32| showing.as_ref().is_none_or(|s| s.shows(id, f.index));
                        let visible: Vec<u32> = present
                            .iter()
                            .copied()
                            .filter(|&id| area.get(&(id, f.index)).copied().unwrap_or(0) >= MIN_VISIBLE_PX && shows(id))
                            .collect();
                        for &id in &visible {
                            objects.insert((k, id), class_of.get(&id).cloned().unwrap_or_default());
                        }
                        frames.push(EvalFrame { dir: k, frame: f.index, diff, truth: ids, visible, any: !present.is_empty() });
                        progress.inc(1);
                    }
                }
                if next.is_none() {
                    break;
                }
            }
            // The map the detector thresholds.
            let maps = &mut frames[first_of_dir..];
            match opts.reference {
                Reference::Model => maps.iter_mut().for_each(|f| f.diff = det.anomaly_map(&f.diff)),
                Reference::CleanRender => {
                    let smoothed: Vec<Map> = maps.iter().map(|f| box_blur(&f.diff, det.settings.smooth)).collect();
                    let baseline = if det.settings.baseline { median_map(&smoothed) } else { None };
                    for (f, s) in maps.iter_mut().zip(smoothed) {
                        f.diff = match &baseline {
                            Some(b) => residual(&s, b),
                            None => s,
                        };
                    }
                }
            }
        }
        Ok(EvalSet { frames, truth_sizes, excludes, objects, dirs: dirs.to_vec(), own_thresholds })
    }

    /// Adds the folders of `other` (evaluated with another detector, e.g. one fitted to each
    /// video) to this set.
    pub fn append(&mut self, other: EvalSet) -> Result<(), NoveltyError> {
        let offset = self.dirs.len();
        self.truth_sizes.extend(other.truth_sizes);
        self.frames.extend(other.frames.into_iter().map(|f| EvalFrame { dir: f.dir + offset, ..f }));
        self.excludes.extend(other.excludes);
        self.objects.extend(other.objects.into_iter().map(|((d, id), c)| ((d + offset, id), c)));
        self.dirs.extend(other.dirs);
        self.own_thresholds.extend(other.own_thresholds);
        Ok(())
    }

    /// Folder `dir`'s frame size (its truth's), as (width, height).
    fn truth_size(&self, dir: usize) -> (usize, usize) {
        let (w, h) = self.truth_sizes[dir];
        (w as usize, h as usize)
    }

    /// An empty set to [`EvalSet::append`] to.
    pub fn empty() -> Self {
        EvalSet {
            frames: Vec::new(),
            truth_sizes: Vec::new(),
            excludes: Vec::new(),
            objects: HashMap::new(),
            dirs: Vec::new(),
            own_thresholds: Vec::new(),
        }
    }

    /// Development aid (other threshold rules): gives each folder its own threshold from `rule`
    /// applied to all its evaluated maps (overlay pixels zeroed); returns them.
    pub fn set_own_thresholds(&mut self, rule: impl Fn(&[Map]) -> f32) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.dirs.len());
        for k in 0..self.dirs.len() {
            let maps: Vec<Map> =
                self.frames.iter().filter(|f| f.dir == k).map(|f| f.diff.clone().without(self.excludes[k].as_ref())).collect();
            let t = rule(&maps);
            self.own_thresholds[k] = Some(t);
            out.push(t);
        }
        out
    }

    /// The figures at one set of mask parameters.
    pub fn evaluate(&self, p: &MaskParams) -> EvalReport {
        self.evaluate_with(p, false)
    }

    /// The figures with each folder's own threshold where it has one (`p`'s elsewhere); the
    /// report's threshold is their mean.
    pub fn evaluate_own(&self, p: &MaskParams) -> EvalReport {
        let mut r = self.evaluate_with(p, true);
        let own: Vec<f32> = self.own_thresholds.iter().map(|t| t.unwrap_or(p.threshold)).collect();
        r.threshold = own.iter().sum::<f32>() / own.len().max(1) as f32;
        r
    }

    /// Each folder's mask parameters: `p`, with the folder's own threshold when `own` and it
    /// has one.
    fn params_of(&self, p: &MaskParams, own: bool) -> Vec<MaskParams> {
        self.own_thresholds
            .iter()
            .map(|t| match (own, t) {
                (true, Some(t)) => MaskParams { threshold: *t, ..p.clone() },
                _ => p.clone(),
            })
            .collect()
    }

    /// Whether each frame (in [`EvalSet::frame_ids`]' order) gets a box, at its folder's own
    /// threshold where it has one (`p`'s elsewhere): the frames a review flags.
    pub fn flagged_own(&self, p: &MaskParams) -> Vec<bool> {
        let per_dir = self.params_of(p, true);
        self.frames
            .iter()
            .map(|f| {
                let (tw, th) = self.truth_sizes[f.dir];
                !detect(&f.diff, self.excludes[f.dir].as_ref(), &per_dir[f.dir], tw, th).1.is_empty()
            })
            .collect()
    }

    fn evaluate_with(&self, p: &MaskParams, own: bool) -> EvalReport {
        let per_dir = self.params_of(p, own);
        let mut dices = Vec::new();
        let mut dice_all = Vec::new();
        let (mut pos, mut neg, mut fp, mut fn_, mut left_out) = (0, 0, 0, 0, 0);
        let mut detected: std::collections::HashSet<(usize, u32)> = Default::default();
        let mut by_size: Vec<SizeBucket> =
            SIZE_BUCKETS.iter().map(|&b| Some(b)).chain([None]).map(|up_to_px| SizeBucket { up_to_px, ..Default::default() }).collect();
        for f in &self.frames {
            let (tw, th) = self.truth_sizes[f.dir];
            let (mask, boxes) = detect(&f.diff, self.excludes[f.dir].as_ref(), &per_dir[f.dir], tw, th);
            let pred = mask.resize(tw as usize, th as usize);
            let mut gt = Mask::new(tw as usize, th as usize);
            for (g, &id) in gt.data.iter_mut().zip(&f.truth) {
                *g = id != 0;
            }
            let d = dice(&pred, &gt);
            dice_all.push(d);
            if !f.visible.is_empty() {
                dices.push(d);
                pos += 1;
                let largest = f.visible.iter().map(|&id| f.truth.iter().filter(|&&t| t as u32 == id).count()).max().unwrap_or(0) as u32;
                let bucket = SIZE_BUCKETS.iter().position(|&b| largest <= b).unwrap_or(SIZE_BUCKETS.len());
                by_size[bucket].frames += 1;
                if boxes.is_empty() {
                    fn_ += 1;
                    by_size[bucket].missed += 1;
                }
            } else if !f.any {
                neg += 1;
                if !boxes.is_empty() {
                    fp += 1;
                }
            } else {
                left_out += 1;
            }
            // An object counts as detected in this frame when the predicted mask covers at
            // least a fifth of its pixels or 20 of them.
            for &id in &f.visible {
                let (mut n, mut hit) = (0usize, 0usize);
                for (i, &t) in f.truth.iter().enumerate() {
                    if t as u32 == id {
                        n += 1;
                        hit += pred.data[i] as usize;
                    }
                }
                if hit * 5 >= n || hit >= 20 {
                    detected.insert((f.dir, id));
                }
            }
        }
        let mean = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
        let dm = mean(&dices);
        let sd =
            if dices.len() > 1 { (dices.iter().map(|d| (d - dm).powi(2)).sum::<f64>() / (dices.len() - 1) as f64).sqrt() } else { 0.0 };
        let mut missed: Vec<String> = self.objects.iter().filter(|(k, _)| !detected.contains(k)).map(|(_, c)| c.clone()).collect();
        missed.sort();
        EvalReport {
            threshold: p.threshold,
            frames: self.frames.len(),
            frames_with_objects: pos,
            frames_without_objects: neg,
            frames_left_out: left_out,
            dice_mean: dm,
            dice_sd: sd,
            dice_all_frames: mean(&dice_all),
            false_positive_rate: if neg > 0 { fp as f64 / neg as f64 } else { 0.0 },
            false_negative_rate: if pos > 0 { fn_ as f64 / pos as f64 } else { 0.0 },
            pixel_auroc: self.pixel_auroc(),
            objects: self.objects.len(),
            objects_detected: detected.len(),
            object_recall: if self.objects.is_empty() { 1.0 } else { detected.len() as f64 / self.objects.len() as f64 },
            missed,
            misses_by_size: by_size,
        }
    }

    /// Development aid (threshold rules): per folder, each frame's anomaly-map values at
    /// pixels at least `margin` map pixels away from any object of the truth (overlay pixels
    /// left out), i.e. what a rule that knew the truth would call the normal pixels.
    pub fn normal_pixels(&self, margin: usize) -> Vec<Vec<Vec<f32>>> {
        let mut out = vec![Vec::new(); self.dirs.len()];
        for f in &self.frames {
            let (tw, th) = self.truth_size(f.dir);
            let (w, h) = (f.diff.width, f.diff.height);
            let mut obj = vec![false; w * h];
            for y in 0..h {
                for x in 0..w {
                    if f.truth[(y * th / h) * tw + x * tw / w] != 0 {
                        let (y0, y1) = (y.saturating_sub(margin), (y + margin + 1).min(h));
                        let (x0, x1) = (x.saturating_sub(margin), (x + margin + 1).min(w));
                        for yy in y0..y1 {
                            obj[yy * w + x0..yy * w + x1].iter_mut().for_each(|o| *o = true);
                        }
                    }
                }
            }
            let ex = self.excludes[f.dir].as_ref();
            let v: Vec<f32> = (0..w * h).filter(|&i| !obj[i] && !ex.is_some_and(|e| e.data[i])).map(|i| f.diff.data[i]).collect();
            out[f.dir].push(v);
        }
        out
    }

    /// Area under the ROC curve of the per-pixel difference (model size; truth resized by
    /// nearest neighbour), by a 1024-bin histogram; overlay pixels left out.
    pub fn pixel_auroc(&self) -> f64 {
        let bins = 1024usize;
        let mut pos = vec![0u64; bins];
        let mut neg = vec![0u64; bins];
        for f in &self.frames {
            let (tw, th) = self.truth_size(f.dir);
            let (w, h) = (f.diff.width, f.diff.height);
            for y in 0..h {
                let ty = y * th / h;
                for x in 0..w {
                    if self.excludes[f.dir].as_ref().is_some_and(|e| e.data[y * w + x]) {
                        continue;
                    }
                    let tx = x * tw / w;
                    let b = ((f.diff.data[y * w + x] / 255.0 * (bins - 1) as f32) as usize).min(bins - 1);
                    if f.truth[ty * tw + tx] != 0 {
                        pos[b] += 1;
                    } else {
                        neg[b] += 1;
                    }
                }
            }
        }
        let (np, nn) = (pos.iter().sum::<u64>() as f64, neg.iter().sum::<u64>() as f64);
        if np == 0.0 || nn == 0.0 {
            return f64::NAN;
        }
        // P(score_pos > score_neg) + ½ P(equal).
        let mut below = 0.0;
        let mut auc = 0.0;
        for b in 0..bins {
            auc += pos[b] as f64 * (below + 0.5 * neg[b] as f64);
            below += neg[b] as f64;
        }
        auc / (np * nn)
    }

    /// Sweeps thresholds and returns the reports, best first: the highest mean Dice on frames
    /// with objects (the thesis's figure), ties to the lower false-positive rate.
    pub fn sweep(&self, base: &MaskParams, thresholds: &[f32]) -> Vec<EvalReport> {
        let mut out: Vec<EvalReport> = thresholds.iter().map(|&t| self.evaluate(&MaskParams { threshold: t, ..base.clone() })).collect();
        out.sort_by(|a, b| b.dice_mean.total_cmp(&a.dice_mean).then(a.false_positive_rate.total_cmp(&b.false_positive_rate)));
        out
    }

    /// Development aid: each frame's map (smoothed, less the baseline) with its folder and
    /// frame index, to replace or combine with another map before scoring.
    pub fn maps_mut(&mut self) -> impl Iterator<Item = (usize, u64, &mut Map)> {
        self.frames.iter_mut().map(|f| (f.dir, f.frame, &mut f.diff))
    }

    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// Frames listed by (dir, frame index), for reports.
    pub fn frame_ids(&self) -> Vec<(usize, u64)> {
        self.frames.iter().map(|f| (f.dir, f.frame)).collect()
    }
}

/// Fits `det` to a synth folder's video as the review fits an input of its length (the same
/// budget, frames spread over it, overlay exclusion, trimmed fine-tune, percentile threshold);
/// returns what the fit did and the threshold it set.
pub fn self_fit(
    det: &mut Detector,
    dir: &std::path::Path,
    exclude_overlay: bool,
    progress: &Progress,
) -> Result<(FitReport, f32), NoveltyError> {
    let video = dir.join("video.mp4");
    let truth = Truth::load(&dir.join("truth.json")).map_err(|e| NoveltyError::Data(format!("{}: {e}", dir.display())))?;
    let duration = truth.frames as f64 / truth.fps;
    let plan = FitPlan::for_footage((duration * crate::review::DEFAULT_ANALYSIS_FPS).ceil() as u64);
    let spread = ingest::spread_frames(&video, plan.frames_to_read(duration), &IngestOptions::default(), false)
        .map_err(|e| NoveltyError::Data(e.to_string()))?;
    if exclude_overlay {
        det.learn_overlay(&spread);
    }
    let (w, h) = (det.config().width, det.config().height);
    let images: Vec<crate::novelty::TrainImage> = spread.iter().map(|f| crate::novelty::TrainImage::from_frame(f, w, h)).collect();
    crate::review::learn_ground(det, &images);
    let fit = fit_to_footage_images(det, &images, &plan, progress)?;
    Ok((fit, det.settings.mask.threshold))
}

/// Whether an evaluation scores each video at its own percentile threshold: when asked
/// (`--own-threshold`), or when the model keeps the percentile rule and nothing else sets the
/// threshold (`fixed`: a self-fit, a sweep or a threshold given) — as a review with that model
/// would.
pub fn scores_own_threshold(rule: ThresholdOrigin, asked: bool, fixed: bool) -> bool {
    asked || (!fixed && rule == ThresholdOrigin::Percentile)
}

/// The threshold rule a model file written by `eval-detector --write-model` keeps: with
/// `--own-threshold` the percentile rule (a review with the file then sets each input's own),
/// after `--sweep` the swept number, else whatever the model had.
pub fn rule_written(current: ThresholdOrigin, own_threshold: bool, sweep: bool) -> ThresholdOrigin {
    if own_threshold {
        ThresholdOrigin::Percentile
    } else if sweep {
        ThresholdOrigin::DiceSweep
    } else {
        current
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::render::Rendered;

    #[test]
    fn object_contrast_is_the_mean_change_an_object_makes_outside_the_overlay() {
        // 4×1 picture: object 1 on pixels 0 and 1 (pixel 1 under the overlay), object 2 on
        // pixel 3 only, under the overlay; pixel 2 background.
        let with = Rendered { index: 0, rgb: vec![10, 20, 30, 200, 200, 200, 0, 0, 0, 9, 9, 9], ids: vec![1, 1, 0, 2], boxes: Vec::new() };
        let clean = vec![16, 20, 24, 0, 0, 0, 50, 50, 50, 0, 0, 0];
        let overlay = vec![false, true, false, true];
        let c = object_contrast(&with, &clean, &overlay);
        assert_eq!(c.len(), 2);
        assert!((c[&1] - 4.0).abs() < 1e-6, "(6 + 0 + 6) / 3 on pixel 0 alone: {}", c[&1]);
        assert_eq!(c[&2], 0.0, "wholly under the overlay: does not show");
    }
}
