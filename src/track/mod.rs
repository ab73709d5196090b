//! Objects out of per-frame boxes: detections of analysed frames are associated over time into
//! tracks, one track per object, compensating the camera's motion (the ROV moves, so does the
//! whole picture) before boxes are matched.
//!
//! Per analysed frame the tracker gets the frame (for the global shift, [`motion`], and the
//! object crops) and its boxes. Every live track's last box is moved by the camera motion since
//! it was seen; boxes are matched to these predictions greedily by overlap (IoU, or centres
//! close for small boxes); further boxes overlapping a matched prediction are fragments of the
//! same object and merged into its box for that frame; the rest start tracks. A track not seen
//! for more than `max_gap` analysed frames, or whose prediction left the picture, is closed;
//! closed tracks shorter than `min_detections` are dropped (noise), the others are handed out.

pub mod motion;

use std::collections::BTreeMap;

use serde::Serialize;

use crate::ingest::Frame;
use crate::novelty::infer::ScoredFrame;
use crate::novelty::mask::Mask;
use motion::{estimate_shift, Shift, Thumb, ThumbExclusion};

/// Side of an object crop (RGB), as in the thesis.
pub const CROP_SIZE: usize = 64;

/// How the tracker associates.
#[derive(Clone, Debug, Serialize)]
pub struct TrackerParams {
    /// Analysed frames a track may go unseen and still be continued.
    pub max_gap: u32,
    /// Tracks with fewer detections are dropped.
    pub min_detections: usize,
    /// Least IoU between a prediction and a box to match them.
    pub min_iou: f64,
    /// Or: centres closer than this fraction of the larger box's diagonal.
    pub centre_fraction: f64,
    /// Crops kept per track (evenly thinned beyond).
    pub max_crops: usize,
}

impl Default for TrackerParams {
    fn default() -> Self {
        TrackerParams { max_gap: 10, min_detections: 2, min_iou: 0.1, centre_fraction: 0.5, max_crops: 24 }
    }
}

/// A box of a track in one analysed frame (source pixels, x1 and y1 exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrackBox {
    pub frame_index: u64,
    pub time_s: f64,
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
    /// The detection's score (highest error inside, 0–255).
    pub score: f32,
}

impl TrackBox {
    fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }

    pub fn iou(&self, o: &TrackBox) -> f64 {
        let iw = (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0);
        let ih = (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0);
        let inter = iw * ih;
        let union = self.area() + o.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }

    pub fn centre(&self) -> (f64, f64) {
        ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0)
    }

    fn diagonal(&self) -> f64 {
        (self.x1 - self.x0).hypot(self.y1 - self.y0)
    }

    fn shifted(&self, dx: f64, dy: f64) -> TrackBox {
        TrackBox { x0: self.x0 + dx, x1: self.x1 + dx, y0: self.y0 + dy, y1: self.y1 + dy, ..*self }
    }

    fn union(&self, o: &TrackBox) -> TrackBox {
        TrackBox {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
            score: self.score.max(o.score),
            ..*self
        }
    }

    /// This box enlarged by `f` of its size on every side, by at most `cap` pixels.
    fn grown(&self, f: f64, cap: f64) -> TrackBox {
        let (gx, gy) = (((self.x1 - self.x0) * f).min(cap), ((self.y1 - self.y0) * f).min(cap));
        TrackBox { x0: self.x0 - gx, x1: self.x1 + gx, y0: self.y0 - gy, y1: self.y1 + gy, ..*self }
    }

    /// Whether this box and `o` are near enough to be parts of one object in a picture whose
    /// larger side is `side` pixels ([`NEAR_GROW`]).
    fn near(&self, o: &TrackBox, side: f64) -> bool {
        let cap = NEAR_CAP * side;
        self.grown(NEAR_GROW, cap).iou(&o.grown(NEAR_GROW, cap)) > 0.0
    }
}

/// A crop of the object: `CROP_SIZE`² RGB around its box (square, with some context).
#[derive(Clone, Debug, PartialEq)]
pub struct Crop {
    pub frame_index: u64,
    pub time_s: f64,
    pub rgb: Vec<u8>,
    /// The box touched the picture's edge or a burned-in overlay: a partial view, kept only
    /// while the track has no clear one.
    pub partial: bool,
    /// How big the object looks: see [`box_size`].
    pub box_size: [f64; 2],
}

/// The size of box `b` in the picture: √(width × height) and its longer side, each as a
/// fraction of the picture's width (the crop is scaled to a fixed size, so this is the only
/// trace of how big the object is; at a survey's steady altitude it stands for metres).
pub fn box_size(b: &TrackBox, picture_width: f64) -> [f64; 2] {
    let (w, h) = ((b.x1 - b.x0).max(1.0), (b.y1 - b.y0).max(1.0));
    [(w * h).sqrt() / picture_width, w.max(h) / picture_width]
}

/// One object: its boxes over time and crops of it.
#[derive(Clone, Debug)]
pub struct Track {
    pub id: u64,
    pub boxes: Vec<TrackBox>,
    pub crops: Vec<Crop>,
}

impl Track {
    pub fn first(&self) -> &TrackBox {
        &self.boxes[0]
    }
    pub fn last(&self) -> &TrackBox {
        self.boxes.last().expect("a track has a box")
    }
}

/// The camera motion into one analysed frame: its thumbnail and the shift from the previous
/// one (None: not measurable, or the first frame).
pub struct Motion {
    thumb: Thumb,
    raw: Option<Shift>,
}

struct Live {
    track: Track,
    /// Last box moved by the camera motion since it was seen.
    predicted: TrackBox,
    /// Last box moved by the track's own velocity instead.
    predicted_moving: TrackBox,
    /// The track's motion in the picture per analysed frame, from its last boxes: the camera's
    /// motion for an object lying still, plus its own for a swimming fish. It carries the track
    /// where the picture is too flat — or, compressed, too static — to measure camera motion.
    velocity: (f64, f64),
    /// Analysed frames since it was last seen.
    unseen: u32,
}

/// What the tracker did, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TrackerStats {
    pub frames: u64,
    pub boxes: u64,
    pub tracks_started: u64,
    pub tracks_kept: u64,
    /// Closed with fewer than `min_detections` detections.
    pub tracks_dropped_short: u64,
    /// Boxes merged into another box of the same track in the same frame.
    pub fragments_merged: u64,
    /// Live tracks joined to an older one whose box they overlapped in a frame (two boxes on
    /// one object that had each begun a track).
    pub tracks_joined: u64,
}

/// How near two boxes of one frame must be to count as parts of one object: each is grown on
/// every side by [`NEAR_GROW`] of its own width (height), at most [`NEAR_CAP`] of the
/// picture's larger side, and the grown boxes overlap. The same rule joins a fragment to a
/// track's box, groups the boxes of a new object, and joins two live tracks on one object.
///
/// Pieces of one object (a tyre's arcs, a rope's ends) lie a gap apart about the smaller
/// piece's size, so each box is grown by its own size; the cap keeps a long object's growing
/// box from taking in a small neighbour. The values were chosen with `vip-lab eval-objects` on
/// the validation dives (docs/method/track.md, the sweep in docs/results/).
const NEAR_GROW: f64 = 1.0;
/// See [`NEAR_GROW`].
const NEAR_CAP: f64 = 0.025;

/// Associates boxes of analysed frames into tracks.
pub struct Tracker {
    params: TrackerParams,
    live: Vec<Live>,
    prev: Option<Thumb>,
    next_id: u64,
    size: (f64, f64),
    /// Left out of motion estimation (burned-in overlays), and its thumbnail form.
    exclude: Option<Mask>,
    thumb_exclusion: Option<ThumbExclusion>,
    last_shift: Shift,
    recent: Vec<Shift>,
    pub stats: TrackerStats,
}

impl Tracker {
    pub fn new(params: TrackerParams) -> Self {
        Tracker {
            params,
            live: Vec::new(),
            prev: None,
            next_id: 1,
            size: (0.0, 0.0),
            exclude: None,
            thumb_exclusion: None,
            last_shift: Shift::default(),
            recent: Vec::new(),
            stats: TrackerStats::default(),
        }
    }

    /// Pixels (a mask of the picture at any size) to leave out of the camera-motion estimate:
    /// burned-in overlays, which stay put while the seabed moves.
    pub fn exclude(&mut self, mask: Option<Mask>) {
        self.exclude = mask;
        self.thumb_exclusion = None;
    }

    /// Takes the next analysed frame (in order) and its boxes, which are in the frame's own
    /// pixels when `source` is None, else in a `source` (width, height) picture; returns the
    /// tracks that closed.
    pub fn push(&mut self, frame: &Frame, scored: &ScoredFrame, source: Option<(u32, u32)>) -> Vec<Track> {
        let motion = self.motions(std::slice::from_ref(frame)).pop().expect("one frame, one motion");
        self.push_moved(frame, scored, source, motion)
    }

    /// The camera motion into each of `frames` (the next analysed frames, in order), computed
    /// in parallel: hand each to [`Tracker::push_moved`] with its frame.
    pub fn motions(&mut self, frames: &[Frame]) -> Vec<Motion> {
        use rayon::prelude::*;
        if let (Some(m), Some(f)) = (&self.exclude, frames.first()) {
            if !self.thumb_exclusion.as_ref().is_some_and(|e| e.fits(f)) {
                self.thumb_exclusion = ThumbExclusion::new(m, f.width, f.height);
            }
        }
        let ex = self.thumb_exclusion.as_ref();
        let thumbs: Vec<Thumb> = frames.par_iter().map(|f| Thumb::from_frame_excluding(f, ex)).collect();
        let raw: Vec<Option<Shift>> = (0..thumbs.len())
            .into_par_iter()
            .map(|i| {
                let prev = if i == 0 { self.prev.as_ref() } else { Some(&thumbs[i - 1]) };
                prev.and_then(|p| estimate_shift(p, &thumbs[i]))
            })
            .collect();
        thumbs.into_iter().zip(raw).map(|(thumb, raw)| Motion { thumb, raw }).collect()
    }

    /// [`Tracker::push`] with the motion already computed by [`Tracker::motions`].
    pub fn push_moved(&mut self, frame: &Frame, scored: &ScoredFrame, source: Option<(u32, u32)>, motion: Motion) -> Vec<Track> {
        let (sw, sh) = source.unwrap_or((frame.width, frame.height));
        self.size = (sw as f64, sh as f64);
        let side = self.larger_side();
        let Motion { thumb, raw } = motion;
        // No estimate (too little of the picture to compare, or too flat): the camera is taken
        // to move as it did last. The ROV moves smoothly, so the shift used is the median of
        // the last three estimates: one bad estimate (turbid water, a textureless stretch) does
        // not count.
        let shift = match &self.prev {
            Some(_) => {
                let raw = raw.unwrap_or(self.last_shift);
                self.last_shift = raw;
                self.recent.push(raw);
                if self.recent.len() > 3 {
                    self.recent.remove(0);
                }
                let med = |f: fn(&Shift) -> f64| {
                    let mut v: Vec<f64> = self.recent.iter().map(f).collect();
                    v.sort_by(f64::total_cmp);
                    v[v.len() / 2]
                };
                Shift { dx: med(|s| s.dx), dy: med(|s| s.dy), residual: raw.residual }
            }
            None => Shift::default(),
        };
        self.prev = Some(thumb);
        // Shift estimated in the frame's pixels; boxes live in source pixels.
        let (kx, ky) = (sw as f64 / frame.width as f64, sh as f64 / frame.height as f64);
        let (dx, dy) = (shift.dx * kx, shift.dy * ky);
        self.stats.frames += 1;
        self.stats.boxes += scored.boxes.len() as u64;
        for l in &mut self.live {
            l.predicted = l.predicted.shifted(dx, dy);
            l.predicted_moving = l.predicted_moving.shifted(l.velocity.0, l.velocity.1);
            l.unseen += 1;
        }
        let boxes: Vec<TrackBox> = scored
            .boxes
            .iter()
            .map(|b| TrackBox {
                frame_index: scored.index,
                time_s: scored.time_s,
                x0: b.x0 as f64,
                y0: b.y0 as f64,
                x1: b.x1 as f64,
                y1: b.y1 as f64,
                score: b.max_error,
            })
            .collect();
        // Greedy association by match quality.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ti, l) in self.live.iter().enumerate() {
            for (bi, b) in boxes.iter().enumerate() {
                let q = self.match_quality(&l.predicted, b).into_iter().chain(self.match_quality(&l.predicted_moving, b)).reduce(f64::max);
                if let Some(q) = q {
                    pairs.push((q, ti, bi));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut track_box: Vec<Option<TrackBox>> = vec![None; self.live.len()];
        let mut used = vec![false; boxes.len()];
        for &(_, ti, bi) in &pairs {
            if track_box[ti].is_none() && !used[bi] {
                track_box[ti] = Some(boxes[bi]);
                used[bi] = true;
            }
        }
        // Fragments: unmatched boxes near a matched track's box, or overlapping the box it
        // was predicted at (the union of its last frame's boxes), join it.
        for (bi, b) in boxes.iter().enumerate() {
            if used[bi] {
                continue;
            }
            let live = &self.live;
            let on = |ti: usize, tb: &TrackBox| tb.near(b, side) || live[ti].predicted.iou(b) > 0.0;
            if let Some(tb) =
                track_box.iter_mut().enumerate().find(|(ti, tb)| tb.is_some_and(|tb| on(*ti, &tb))).and_then(|(_, tb)| tb.as_mut())
            {
                *tb = tb.union(b);
                used[bi] = true;
                self.stats.fragments_merged += 1;
            }
        }
        let partial: Vec<bool> = track_box.iter().map(|tb| tb.is_some_and(|b| self.partial(&b))).collect();
        for ((l, tb), partial) in self.live.iter_mut().zip(track_box).zip(partial) {
            if let Some(tb) = tb {
                l.track.boxes.push(tb);
                let steps = l.unseen.max(1) as f64;
                let last = l.track.boxes[l.track.boxes.len() - 2];
                let (mx, my) = displacement(&last, &tb, self.size);
                let v = (mx / steps, my / steps);
                l.velocity = if l.track.boxes.len() == 2 { v } else { ((l.velocity.0 + v.0) / 2.0, (l.velocity.1 + v.1) / 2.0) };
                l.predicted = tb;
                l.predicted_moving = tb;
                l.unseen = 0;
                add_crop(&mut l.track.crops, frame, &tb, (kx, ky), self.params.max_crops, partial);
            }
        }
        self.join_tracks_on_one_object();
        // New tracks; boxes of one new object near each other become one.
        let mut fresh: Vec<TrackBox> = Vec::new();
        for (bi, b) in boxes.iter().enumerate() {
            if used[bi] {
                continue;
            }
            match fresh.iter_mut().find(|f| f.near(b, side)) {
                Some(f) => {
                    *f = f.union(b);
                    self.stats.fragments_merged += 1;
                }
                None => fresh.push(*b),
            }
        }
        for b in fresh {
            let mut track = Track { id: self.next_id, boxes: vec![b], crops: Vec::new() };
            self.next_id += 1;
            self.stats.tracks_started += 1;
            let partial = self.partial(&b);
            add_crop(&mut track.crops, frame, &b, (kx, ky), self.params.max_crops, partial);
            self.live.push(Live { track, predicted: b, predicted_moving: b, velocity: (0.0, 0.0), unseen: 0 });
        }
        // Close what was not seen for too long or left the picture.
        let (w, h) = self.size;
        let max_gap = self.params.max_gap;
        let mut closed = Vec::new();
        let mut i = 0;
        while i < self.live.len() {
            let p = &self.live[i].predicted;
            let gone = p.x1 <= 0.0 || p.y1 <= 0.0 || p.x0 >= w || p.y0 >= h;
            if self.live[i].unseen > max_gap || (gone && self.live[i].unseen > 0) {
                let l = self.live.swap_remove(i);
                if let Some(t) = self.keep(l.track) {
                    closed.push(t);
                }
            } else {
                i += 1;
            }
        }
        closed.sort_by_key(|t| t.id);
        closed
    }

    /// Closes every live track (end of the input).
    pub fn finish(&mut self) -> Vec<Track> {
        let live = std::mem::take(&mut self.live);
        let mut out: Vec<Track> = live.into_iter().filter_map(|l| self.keep(l.track)).collect();
        out.sort_by_key(|t| t.id);
        self.prev = None;
        self.last_shift = Shift::default();
        self.recent.clear();
        out
    }

    /// The picture's larger side in pixels (what [`NEAR_CAP`] is a share of).
    fn larger_side(&self) -> f64 {
        self.size.0.max(self.size.1)
    }

    /// Two live tracks seen in this frame with boxes that are near ([`NEAR_GROW`]) are
    /// one object: a second box on it began a track of its own in a frame where it did not
    /// touch the first (or the first was not seen), and each has followed its own box since.
    /// The younger joins the older: boxes of the same frame united, crops pooled.
    fn join_tracks_on_one_object(&mut self) {
        let side = self.larger_side();
        loop {
            let mut pair = None;
            'find: for (a, la) in self.live.iter().enumerate() {
                for (b, lb) in self.live.iter().enumerate() {
                    if la.unseen == 0 && lb.unseen == 0 && la.track.id < lb.track.id && la.track.last().near(lb.track.last(), side) {
                        pair = Some((a, b));
                        break 'find;
                    }
                }
            }
            let Some((a, b)) = pair else { return };
            let young = self.live.remove(b);
            let old = &mut self.live[if b < a { a - 1 } else { a }];
            let mut by_frame: BTreeMap<u64, TrackBox> = old.track.boxes.iter().map(|x| (x.frame_index, *x)).collect();
            for x in young.track.boxes {
                by_frame.entry(x.frame_index).and_modify(|o| *o = o.union(&x)).or_insert(x);
            }
            old.track.boxes = by_frame.into_values().collect();
            let mut crops = std::mem::take(&mut old.track.crops);
            crops.extend(young.track.crops);
            if crops.iter().any(|c| !c.partial) {
                crops.retain(|c| !c.partial);
            }
            crops.sort_by_key(|c| c.frame_index);
            while crops.len() > self.params.max_crops.max(2) {
                halve(&mut crops);
            }
            old.track.crops = crops;
            old.predicted = *old.track.last();
            old.predicted_moving = old.predicted;
            self.stats.tracks_joined += 1;
        }
    }

    fn keep(&mut self, t: Track) -> Option<Track> {
        if t.boxes.len() < self.params.min_detections {
            self.stats.tracks_dropped_short += 1;
            None
        } else {
            self.stats.tracks_kept += 1;
            Some(t)
        }
    }

    /// Whether box `b` (source pixels) touches the picture's edge or an excluded overlay.
    fn partial(&self, b: &TrackBox) -> bool {
        let (w, h) = self.size;
        if b.x0 <= 0.5 || b.y0 <= 0.5 || b.x1 >= w - 0.5 || b.y1 >= h - 0.5 {
            return true;
        }
        let Some(m) = &self.exclude else { return false };
        let (sx, sy) = (m.width as f64 / w, m.height as f64 / h);
        let (x0, x1) = ((b.x0 * sx) as usize, ((b.x1 * sx).ceil() as usize).min(m.width));
        let (y0, y1) = ((b.y0 * sy) as usize, ((b.y1 * sy).ceil() as usize).min(m.height));
        (y0..y1).any(|y| (x0..x1).any(|x| m.data[y * m.width + x]))
    }

    /// How well box `b` continues a track predicted at `p` (higher is better), or None.
    fn match_quality(&self, p: &TrackBox, b: &TrackBox) -> Option<f64> {
        let iou = p.iou(b);
        if iou >= self.params.min_iou {
            return Some(1.0 + iou);
        }
        let ((px, py), (bx, by)) = (p.centre(), b.centre());
        let d = (px - bx).hypot(py - by);
        let limit = self.params.centre_fraction * p.diagonal().max(b.diagonal()).max(8.0);
        (d <= limit).then(|| 1.0 - d / limit)
    }
}

/// How far an object moved from box `a` to box `b` in a `size` picture: per axis, the centre's
/// motion, or for a box cut by the picture's edge (entering or leaving) the motion of its other
/// side, since the centre of a cut box lags the object; where the two sides moved in opposite
/// directions, the smaller of their motions.
fn displacement(a: &TrackBox, b: &TrackBox, size: (f64, f64)) -> (f64, f64) {
    let axis = |a0: f64, a1: f64, b0: f64, b1: f64, len: f64| {
        let (low, high) = (a0 <= 0.5 || b0 <= 0.5, a1 >= len - 0.5 || b1 >= len - 0.5);
        match (low, high) {
            (true, false) => b1 - a1,
            (false, true) => b0 - a0,
            _ => {
                // Sides moving apart or together: the box gained or lost a piece of the object
                // (a new object's pieces united in one frame, one of them not seen in the next),
                // and the centre moved with the piece; the side that moved least stayed on the
                // same part. Found on the sample: a piece 22 px beside the first box of metal
                // debris threw its velocity off and the debris became two tracks.
                let (d0, d1) = (b0 - a0, b1 - a1);
                if d0 * d1 < 0.0 {
                    if d0.abs() < d1.abs() {
                        d0
                    } else {
                        d1
                    }
                } else {
                    (d0 + d1) / 2.0
                }
            }
        }
    };
    (axis(a.x0, a.x1, b.x0, b.x1, size.0), axis(a.y0, a.y1, b.y0, b.y1, size.1))
}

/// Appends a crop of `frame` around `b` (source pixels, `k` source pixels per frame pixel),
/// thinning the crops to every other one when there are more than `max`. Partial views are
/// kept only until the first clear one, which replaces them.
fn add_crop(crops: &mut Vec<Crop>, frame: &Frame, b: &TrackBox, k: (f64, f64), max: usize, partial: bool) {
    let have_clear = crops.iter().any(|c| !c.partial);
    if partial && have_clear {
        return;
    }
    if !partial && !have_clear {
        crops.clear();
    }
    let size = box_size(b, frame.width as f64 * k.0);
    crops.push(Crop { frame_index: b.frame_index, time_s: b.time_s, rgb: crop(frame, b, k), partial, box_size: size });
    if crops.len() > max.max(2) {
        halve(crops);
    }
}

/// Keeps every other crop (the first, the third, …): crops stay spread over the track.
fn halve(crops: &mut Vec<Crop>) {
    let mut i = 0;
    crops.retain(|_| {
        i += 1;
        i % 2 == 1
    });
}

/// A `CROP_SIZE`² RGB crop: the square around the box's centre with side 1.25 × its larger
/// side (context around the object), bilinear, pixels outside the frame clamped to its edge.
pub fn crop(frame: &Frame, b: &TrackBox, k: (f64, f64)) -> Vec<u8> {
    crop_sized(frame, b, k, CROP_SIZE)
}

/// The side in the frame's pixels of the square [`crop`] cuts around box `b` (in the frame's
/// pixels): the box's longer side enlarged by 1.25, at least 5 pixels.
pub fn crop_side(b: &TrackBox) -> f64 {
    (b.x1 - b.x0).max(b.y1 - b.y0).max(4.0) * 1.25
}

/// [`crop`] at `size`×`size` pixels.
pub fn crop_sized(frame: &Frame, b: &TrackBox, k: (f64, f64), size: usize) -> Vec<u8> {
    let (cx, cy) = ((b.x0 + b.x1) / 2.0 / k.0, (b.y0 + b.y1) / 2.0 / k.1);
    let side = ((b.x1 - b.x0) / k.0).max((b.y1 - b.y0) / k.1).max(4.0) * 1.25;
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let mut out = vec![0u8; size * size * 3];
    for y in 0..size {
        let sy = (cy - side / 2.0 + (y as f64 + 0.5) * side / size as f64 - 0.5).clamp(0.0, (fh - 1) as f64);
        let (y0, ty) = (sy as usize, sy - sy.floor());
        let y1 = (y0 + 1).min(fh - 1);
        for x in 0..size {
            let sx = (cx - side / 2.0 + (x as f64 + 0.5) * side / size as f64 - 0.5).clamp(0.0, (fw - 1) as f64);
            let (x0, tx) = (sx as usize, sx - sx.floor());
            let x1 = (x0 + 1).min(fw - 1);
            for c in 0..3 {
                let p = |xx: usize, yy: usize| frame.rgb[(yy * fw + xx) * 3 + c] as f64;
                let v = (p(x0, y0) * (1.0 - tx) + p(x1, y0) * tx) * (1.0 - ty) + (p(x0, y1) * (1.0 - tx) + p(x1, y1) * tx) * ty;
                out[(y * size + x) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::novelty::mask::Detection;

    fn frame(index: u64, w: u32, h: u32, oy: i64) -> Frame {
        // Texture moving down by `oy` (camera moving forward).
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let v = (y - oy) as f64;
                let g = 128.0 + 50.0 * (x as f64 * 0.07).sin() * (v * 0.05).cos() + 40.0 * ((x as f64 * 0.013 + v * 0.021).sin());
                let i = ((y * w as i64 + x) * 3) as usize;
                rgb[i..i + 3].fill(g.clamp(0.0, 255.0) as u8);
            }
        }
        Frame { index, time_s: index as f64 / 25.0, width: w, height: h, rgb }
    }

    fn scored(index: u64, boxes: &[(u32, u32, u32, u32)]) -> ScoredFrame {
        ScoredFrame {
            index,
            time_s: index as f64 / 25.0,
            score: 50.0,
            anomalous: !boxes.is_empty(),
            boxes: boxes
                .iter()
                .map(|&(x0, y0, x1, y1)| Detection { x0, y0, x1, y1, max_error: 50.0, mean_error: 30.0, area: 10 })
                .collect(),
            above_threshold: 0.0,
        }
    }

    #[test]
    fn an_object_carried_by_camera_motion_is_one_track_despite_a_missed_frame() {
        // The picture moves down 60 px per analysed frame; a 24 px object rides along, so
        // consecutive boxes do not overlap at all without motion compensation.
        let mut t = Tracker::new(TrackerParams::default());
        let mut closed = Vec::new();
        for k in 0..6u64 {
            let oy = 60 * k as i64;
            let f = frame(k * 5, 640, 480, oy);
            let y = 40 + oy as u32;
            let boxes: Vec<(u32, u32, u32, u32)> = if k == 3 { vec![] } else { vec![(300, y, 324, y + 24)] };
            closed.extend(t.push(&f, &scored(k * 5, &boxes), None));
        }
        closed.extend(t.finish());
        assert_eq!(closed.len(), 1, "{closed:?}");
        assert_eq!(closed[0].boxes.len(), 5);
        // The first box touches no edge: every view is clear and kept.
        assert_eq!(closed[0].crops.len(), 5);
        assert!(closed[0].crops.iter().all(|c| !c.partial));
        assert!(closed[0].crops.iter().all(|c| c.rgb.len() == CROP_SIZE * CROP_SIZE * 3));
    }

    #[test]
    fn an_object_entering_at_the_edge_stays_one_track_where_camera_motion_cannot_be_measured() {
        // Flat frames (turbid water: no estimate); a 20 px object enters at the top and moves
        // 17 px per analysed frame, so consecutive boxes barely overlap and a box cut by the
        // edge has a lagging centre.
        let flat = Frame { index: 0, time_s: 0.0, width: 640, height: 480, rgb: vec![90; 640 * 480 * 3] };
        let mut t = Tracker::new(TrackerParams::default());
        let mut closed = Vec::new();
        for k in 0..12u32 {
            let y1 = 11 + 17 * k;
            let y0 = y1.saturating_sub(20);
            closed.extend(t.push(&flat, &scored(k as u64 * 5, &[(370, y0, 391, y1)]), None));
        }
        closed.extend(t.finish());
        assert_eq!(closed.len(), 1, "{:?}", closed.iter().map(|t| t.boxes.len()).collect::<Vec<_>>());
        assert_eq!(closed[0].boxes.len(), 12);
        // The views cut by the top edge gave way to clear ones.
        assert!(!closed[0].crops.is_empty() && closed[0].crops.iter().all(|c| !c.partial));
        assert!(closed[0].crops[0].frame_index >= 5);
    }

    #[test]
    fn motion_computed_for_a_batch_tracks_as_frame_by_frame() {
        let frames: Vec<Frame> = (0..6u64).map(|k| frame(k * 5, 640, 480, 30 * k as i64)).collect();
        let boxes: Vec<ScoredFrame> = (0..6u64).map(|k| scored(k * 5, &[(300, 40 + 30 * k as u32, 324, 64 + 30 * k as u32)])).collect();
        let mut one = Tracker::new(TrackerParams::default());
        let mut a: Vec<Track> = frames.iter().zip(&boxes).flat_map(|(f, s)| one.push(f, s, None)).collect();
        a.extend(one.finish());
        let mut batch = Tracker::new(TrackerParams::default());
        let mut b = Vec::new();
        for (fs, ss) in frames.chunks(4).zip(boxes.chunks(4)) {
            let motions = batch.motions(fs);
            for ((f, s), m) in fs.iter().zip(ss).zip(motions) {
                b.extend(batch.push_moved(f, s, None, m));
            }
        }
        b.extend(batch.finish());
        assert_eq!(a.len(), 1);
        assert_eq!(a.iter().map(|t| &t.boxes).collect::<Vec<_>>(), b.iter().map(|t| &t.boxes).collect::<Vec<_>>());
    }

    #[test]
    fn two_tracks_that_meet_on_one_object_become_one() {
        // A long object detected as two boxes 4 px apart: the lower first appears alone (the
        // upper one missed), so it begins a track of its own; once both are seen, each follows
        // its own box. Found by eval-objects: most fragmented objects were two tracks on the
        // object in the same frames.
        let mut t = Tracker::new(TrackerParams::default());
        let (upper, lower) = ((100, 100, 120, 110), (100, 114, 120, 124));
        let _ = t.push(&frame(0, 320, 240, 0), &scored(0, &[upper]), None);
        let _ = t.push(&frame(5, 320, 240, 0), &scored(5, &[lower]), None);
        let _ = t.push(&frame(10, 320, 240, 0), &scored(10, &[upper, lower]), None);
        let _ = t.push(&frame(15, 320, 240, 0), &scored(15, &[upper, lower]), None);
        let tracks = t.finish();
        assert_eq!(tracks.len(), 1, "{:?}", tracks.iter().map(|t| &t.boxes).collect::<Vec<_>>());
        assert_eq!(t.stats.tracks_joined, 1);
        let frames: Vec<u64> = tracks[0].boxes.iter().map(|b| b.frame_index).collect();
        assert_eq!(frames, vec![0, 5, 10, 15]);
        let b = tracks[0].last();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (100.0, 100.0, 120.0, 124.0), "the boxes of a frame united");
        // Two objects far apart stay two.
        let mut t = Tracker::new(TrackerParams::default());
        for f in [0u64, 5, 10] {
            let _ = t.push(&frame(f, 320, 240, 0), &scored(f, &[upper, (200, 150, 220, 160)]), None);
        }
        assert_eq!(t.finish().len(), 2);
    }

    #[test]
    fn fragments_of_one_object_in_a_frame_make_one_box() {
        let mut t = Tracker::new(TrackerParams::default());
        let f = frame(0, 320, 240, 0);
        let _ = t.push(&f, &scored(0, &[(100, 100, 120, 110), (104, 112, 122, 126)]), None);
        let f = frame(5, 320, 240, 0);
        let _ = t.push(&f, &scored(5, &[(100, 100, 122, 126)]), None);
        let tracks = t.finish();
        assert_eq!(tracks.len(), 1);
        assert_eq!(t.stats.fragments_merged, 1);
        let b = tracks[0].first();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (100.0, 100.0, 122.0, 126.0));
    }

    #[test]
    fn two_arcs_of_one_tyre_a_gap_apart_are_one_track() {
        // From eval-objects on val-3: a tyre (116 × 121 px) detected as two arcs 16 px apart,
        // each of which began a track of its own under the rule that grew one box by a quarter.
        let mut t = Tracker::new(TrackerParams::default());
        for k in 0..4u64 {
            let _ = t.push(&frame(k * 5, 640, 480, 0), &scored(k * 5, &[(325, 396, 352, 420), (342, 366, 360, 380)]), None);
        }
        let tracks = t.finish();
        assert_eq!(tracks.len(), 1, "{:?}", tracks.iter().map(|t| t.first()).collect::<Vec<_>>());
        let b = tracks[0].first();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (325.0, 366.0, 360.0, 420.0));
    }

    #[test]
    fn a_small_object_beside_a_long_one_stays_its_own_track() {
        // From eval-objects on test-1: a rope's box 120 × 200 px; a soda can 40 px to its left.
        // Growing boxes by their own size without a cap joined the can to the rope.
        let mut t = Tracker::new(TrackerParams::default());
        for k in 0..4u64 {
            let oy = 10 * k as i64;
            let y = oy as u32;
            let _ =
                t.push(&frame(k * 5, 640, 480, oy), &scored(k * 5, &[(400, 100 + y, 520, 300 + y), (336, 150 + y, 360, 168 + y)]), None);
        }
        let tracks = t.finish();
        assert_eq!(tracks.len(), 2);
        assert!(tracks.iter().all(|t| t.boxes.len() == 4));
        // Each crop records how big its box was in the picture (the crop itself is 64 × 64).
        let mut sizes: Vec<[f64; 2]> = tracks.iter().map(|t| t.crops[0].box_size).collect();
        sizes.sort_by(|a, b| a[1].total_cmp(&b[1]));
        let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9;
        assert!(near(sizes[0], [(24.0f64 * 18.0).sqrt() / 640.0, 24.0 / 640.0]), "{sizes:?}");
        assert!(near(sizes[1], [(120.0f64 * 200.0).sqrt() / 640.0, 200.0 / 640.0]), "{sizes:?}");
    }

    #[test]
    fn a_new_object_s_pieces_united_do_not_throw_its_velocity_off() {
        // From the sample (metal debris, frames 305–320): a new object's first box was two
        // pieces united; the next frame saw one. The velocity from the centres (+15 px across,
        // against the object's −8) put the prediction beside the third box, and the debris
        // became two tracks. The object moves on its own here (−8, +20 a step), so the camera's
        // shift (none) does not predict it either.
        let mut t = Tracker::new(TrackerParams::default());
        let steps: [&[(u32, u32, u32, u32)]; 4] =
            [&[(182, 25, 206, 41), (228, 27, 252, 48)], &[(220, 47, 244, 68)], &[(212, 67, 236, 88)], &[(204, 87, 228, 108)]];
        for (k, boxes) in steps.iter().enumerate() {
            let i = 305 + 5 * k as u64;
            let _ = t.push(&frame(i, 640, 480, 0), &scored(i, boxes), None);
        }
        let tracks = t.finish();
        assert_eq!(tracks.iter().map(|t| t.boxes.len()).collect::<Vec<_>>(), vec![4]);
    }

    #[test]
    fn a_single_detection_is_dropped_as_noise() {
        let mut t = Tracker::new(TrackerParams::default());
        let _ = t.push(&frame(0, 320, 240, 0), &scored(0, &[(10, 10, 20, 20)]), None);
        for k in 1..6 {
            let _ = t.push(&frame(k * 5, 320, 240, 0), &scored(k * 5, &[]), None);
        }
        assert!(t.finish().is_empty());
        assert_eq!(t.stats.tracks_dropped_short, 1);
    }

    #[test]
    fn two_objects_side_by_side_stay_two_tracks() {
        let mut t = Tracker::new(TrackerParams::default());
        for k in 0..4u64 {
            let oy = 20 * k as i64;
            let y = 50 + oy as u32;
            let _ = t.push(&frame(k * 5, 640, 480, oy), &scored(k * 5, &[(100, y, 130, y + 30), (400, y, 430, y + 30)]), None);
        }
        let tracks = t.finish();
        assert_eq!(tracks.len(), 2);
        assert!(tracks.iter().all(|t| t.boxes.len() == 4));
    }
}
