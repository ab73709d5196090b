//! How tracks map to the ground-truth objects of synth footage (`vip-review eval-objects`).
//!
//! A track box and a truth box of the same frame *overlap* when their IoU is at least 0.1 or
//! either's centre lies inside the other. Each track belongs to the truth object it overlaps in
//! most frames (none: a false track); it is a *merge* when it also overlaps another object in
//! at least two frames. An object is trackable when it shows at least [`MIN_VISIBLE_PX`] pixels
//! in at least two analysed frames; a trackable object is *one track* when exactly one track
//! belongs to it, *fragmented* with more, *missed* with none.

use std::collections::{BTreeMap, HashMap, HashSet};

use serde::Serialize;

use std::path::{Path, PathBuf};

use super::detector_eval::{ContrastFilter, MIN_VISIBLE_PX};
use crate::ingest::{IngestError, IngestOptions, Sampling};
use crate::novelty::infer::ScoredFrame;
use crate::novelty::mask::Detection;
use crate::review::{review_with, DetectorChoice, ReviewConfig, ReviewError};
use crate::sink::{Sink, SinkError};
use crate::synth::truth::{FrameBox, Truth};
use crate::track::{Track, TrackBox, Tracker, TrackerParams};

/// The figures of one dive (or of several, summed).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ObjectScores {
    pub trackable_objects: usize,
    pub one_track: usize,
    pub fragmented: usize,
    pub missed: usize,
    pub tracks: usize,
    /// Tracks that overlap no object.
    pub false_tracks: usize,
    /// Tracks that overlap two or more objects.
    pub merged_tracks: usize,
    /// How fragmented objects came apart, over each pair of one object's tracks in order of
    /// their start: the next began while the previous still ran, and both had a box on the
    /// object in some frame (two boxes on one object)...
    pub fragment_splits_overlapping: usize,
    /// ...or it began while the previous still ran, never on the object in the same frame (the
    /// object passed from one track to the other, e.g. the first strayed to something else)...
    pub fragment_splits_taken_over: usize,
    /// ...or after it ended, this many analysed frames later (lost, then found again).
    pub fragment_gaps: Vec<usize>,
}

impl ObjectScores {
    pub fn add(&mut self, o: &ObjectScores) {
        self.trackable_objects += o.trackable_objects;
        self.one_track += o.one_track;
        self.fragmented += o.fragmented;
        self.missed += o.missed;
        self.tracks += o.tracks;
        self.false_tracks += o.false_tracks;
        self.merged_tracks += o.merged_tracks;
        self.fragment_splits_overlapping += o.fragment_splits_overlapping;
        self.fragment_splits_taken_over += o.fragment_splits_taken_over;
        self.fragment_gaps.extend_from_slice(&o.fragment_gaps);
    }

    fn rate(n: usize, d: usize) -> f64 {
        if d == 0 {
            0.0
        } else {
            n as f64 / d as f64
        }
    }

    /// Fraction of trackable objects that map to exactly one track.
    pub fn one_track_rate(&self) -> f64 {
        Self::rate(self.one_track, self.trackable_objects)
    }
    pub fn fragmentation_rate(&self) -> f64 {
        Self::rate(self.fragmented, self.trackable_objects)
    }
    pub fn miss_rate(&self) -> f64 {
        Self::rate(self.missed, self.trackable_objects)
    }
    pub fn merge_rate(&self) -> f64 {
        Self::rate(self.merged_tracks, self.tracks)
    }
}

fn overlaps(t: &TrackBox, g: &FrameBox) -> bool {
    let g = TrackBox { x0: g.x0 as f64, y0: g.y0 as f64, x1: g.x1 as f64, y1: g.y1 as f64, ..*t };
    let inside = |b: &TrackBox, (x, y): (f64, f64)| x >= b.x0 && x < b.x1 && y >= b.y0 && y < b.y1;
    t.iou(&g) >= 0.1 || inside(&g, t.centre()) || inside(t, g.centre())
}

/// Truth boxes of every analysed frame: frame index → (object id, box), for objects showing at
/// least `MIN_VISIBLE_PX` pixels there.
pub fn visible_boxes(truth: &Truth, analysed: &HashSet<u64>) -> HashMap<u64, Vec<(u32, FrameBox)>> {
    visible_boxes_where(truth, |b| analysed.contains(&b.frame))
}

/// Truth boxes by frame index, (object id, box), of objects showing at least
/// `MIN_VISIBLE_PX` pixels there, for the boxes `keep` accepts.
pub fn visible_boxes_where(truth: &Truth, keep: impl Fn(&FrameBox) -> bool) -> HashMap<u64, Vec<(u32, FrameBox)>> {
    let mut by_frame: HashMap<u64, Vec<(u32, FrameBox)>> = HashMap::new();
    for o in &truth.objects {
        for b in o.boxes.iter().filter(|b| b.area >= MIN_VISIBLE_PX && keep(b)) {
            by_frame.entry(b.frame).or_default().push((o.id, *b));
        }
    }
    by_frame
}

/// Scores `tracks` of one dive against its truth; `analysed` are the frames the review analysed.
pub fn score_tracks(truth: &Truth, analysed: &HashSet<u64>, tracks: &[Track]) -> ObjectScores {
    score_tracks_where(truth, analysed, tracks, |_, _| true)
}

/// [`score_tracks`] counting an object in a frame only where `shows(object id, frame index)`
/// (e.g. where it has the least contrast asked for): an object must show in two analysed frames
/// to be one to find; tracks still belong to the object they lie on.
pub fn score_tracks_where(truth: &Truth, analysed: &HashSet<u64>, tracks: &[Track], shows: impl Fn(u32, u64) -> bool) -> ObjectScores {
    let visible = visible_boxes(truth, analysed);
    // Objects count where they show; a track on one where it does not is still its track (not
    // a false one), as for an object seen in one analysed frame only.
    let mut frames_visible: BTreeMap<u32, usize> = BTreeMap::new();
    for (frame, boxes) in &visible {
        for (id, _) in boxes.iter().filter(|(id, _)| shows(*id, *frame)) {
            *frames_visible.entry(*id).or_default() += 1;
        }
    }
    let trackable: Vec<u32> = frames_visible.iter().filter(|(_, &n)| n >= 2).map(|(&id, _)| id).collect();
    let mut s = ObjectScores { trackable_objects: trackable.len(), tracks: tracks.len(), ..Default::default() };
    // The tracks that belong to each object.
    let mut own: HashMap<u32, Vec<&Track>> = HashMap::new();
    for t in tracks {
        let mut hits: HashMap<u32, usize> = HashMap::new();
        for b in &t.boxes {
            for (id, g) in visible.get(&b.frame_index).into_iter().flatten() {
                if overlaps(b, g) {
                    *hits.entry(*id).or_default() += 1;
                }
            }
        }
        match hits.iter().max_by_key(|(&id, &n)| (n, std::cmp::Reverse(id))) {
            None => s.false_tracks += 1,
            Some((&id, _)) => {
                own.entry(id).or_default().push(t);
                if hits.iter().filter(|(&other, &n)| other != id && n >= 2).count() > 0 {
                    s.merged_tracks += 1;
                }
            }
        }
    }
    let mut order: Vec<u64> = analysed.iter().copied().collect();
    order.sort_unstable();
    for id in &trackable {
        match own.get(id).map_or(0, |v| v.len()) {
            0 => s.missed += 1,
            1 => s.one_track += 1,
            _ => {
                s.fragmented += 1;
                let mut mine_in_order = own[id].clone();
                mine_in_order.sort_by_key(|t| (t.first().frame_index, t.last().frame_index));
                // the frames where the track's box is on this object
                let frames_of = |t: &Track| -> HashSet<u64> {
                    let on = |b: &TrackBox| visible.get(&b.frame_index).into_iter().flatten().any(|(o, g)| o == id && overlaps(b, g));
                    t.boxes.iter().filter(|b| on(b)).map(|b| b.frame_index).collect()
                };
                let mut end = mine_in_order[0].last().frame_index;
                let mut seen: HashSet<u64> = frames_of(mine_in_order[0]);
                for t in &mine_in_order[1..] {
                    let (first, last) = (t.first().frame_index, t.last().frame_index);
                    let mine = frames_of(t);
                    if first <= end && !mine.is_disjoint(&seen) {
                        s.fragment_splits_overlapping += 1;
                    } else if first <= end {
                        s.fragment_splits_taken_over += 1;
                    } else {
                        // analysed frames strictly between the end of one and the start of the next
                        s.fragment_gaps.push(order.partition_point(|&f| f < first) - order.partition_point(|&f| f <= end));
                    }
                    end = end.max(last);
                    seen.extend(mine);
                }
            }
        }
    }
    s
}

/// Where eval-objects' boxes come from.
#[derive(Clone, Debug)]
pub enum BoxSource {
    /// The review's own detector (self-fit or a model file): the whole pipeline.
    Review(DetectorChoice),
    /// The truth boxes themselves (objects with at least `MIN_VISIBLE_PX` pixels): measures the
    /// tracker alone, without the detector's misses and false alarms.
    Truth,
}

/// One dive's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct DiveObjects {
    pub dir: PathBuf,
    pub analysed_frames: usize,
    pub scores: ObjectScores,
}

/// Runs the tracker (and, for [`BoxSource::Review`], the detector) over each synth folder's
/// video at `sampling` and scores the tracks against its truth. `work` holds each review's
/// report files.
/// With `min_contrast`, an object counts in a frame only where its contrast is at least that
/// ([`super::detector_eval::EvalOptions::min_contrast`]; the scene is rebuilt from the truth).
pub fn eval_objects(
    dirs: &[PathBuf],
    source: &BoxSource,
    sampling: Sampling,
    min_contrast: Option<f32>,
    work: &Path,
    quiet: bool,
) -> Result<Vec<DiveObjects>, EvalError> {
    let mut out = Vec::new();
    for dir in dirs {
        let truth = Truth::load(&dir.join("truth.json")).map_err(EvalError::Truth)?;
        let video = dir.join("video.mp4");
        let ingest = IngestOptions { sampling, ..IngestOptions::default() };
        let (analysed, tracks) = match source {
            BoxSource::Truth => truth_tracks(&truth, &video, &ingest)?,
            BoxSource::Review(choice) => {
                let cfg = ReviewConfig {
                    inputs: vec![video.clone()],
                    out: work.join(dir.file_name().unwrap_or_default()),
                    ingest,
                    quiet,
                    detector: choice.clone(),
                    knowledge: crate::review::KnowledgeChoice::Off,
                    stretch_s: crate::review::DEFAULT_STRETCH_S,
                    jobs: 1,
                    tuning: Default::default(),
                };
                let mut c = Collect::default();
                let summary = review_with(&cfg, &mut c)?;
                if let Some(e) = summary.inputs.iter().find_map(|i| i.error.clone()) {
                    return Err(EvalError::Input(e));
                }
                (c.analysed, c.tracks)
            }
        };
        let scores = match min_contrast {
            None => score_tracks(&truth, &analysed, &tracks),
            Some(min) => {
                let frames: Vec<u64> = analysed.iter().copied().collect();
                let showing = ContrastFilter::of(&truth, dir, &frames, min).map_err(|e| EvalError::Truth(e.to_string()))?;
                score_tracks_where(&truth, &analysed, &tracks, |id, frame| showing.shows(id, frame))
            }
        };
        out.push(DiveObjects { dir: dir.clone(), analysed_frames: analysed.len(), scores });
    }
    Ok(out)
}

/// Errors of eval-objects.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Truth(String),
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Ingest(#[from] IngestError),
    #[error(transparent)]
    Review(#[from] ReviewError),
}

#[derive(Default)]
struct Collect {
    analysed: HashSet<u64>,
    tracks: Vec<Track>,
}

impl Sink for Collect {
    fn frames(&mut self, _: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        self.analysed.extend(scored.iter().map(|s| s.index));
        Ok(())
    }
    fn object(&mut self, _: &Path, track: &Track, _: Option<&crate::judge::knowledge::Decision>) -> Result<(), SinkError> {
        self.tracks.push(track.clone());
        Ok(())
    }
}

/// The tracker fed with the truth's boxes at the analysed frames.
fn truth_tracks(truth: &Truth, video: &Path, ingest: &IngestOptions) -> Result<(HashSet<u64>, Vec<Track>), EvalError> {
    let mut source = crate::ingest::open(video, ingest)?;
    let mut analysed = HashSet::new();
    let mut all = Vec::new();
    let mut tracker = Tracker::new(TrackerParams::default());
    // Overlays found as the review finds them (at its detector's size).
    let spread = crate::ingest::spread_frames(video, crate::novelty::infer::OVERLAY_SAMPLE_FRAMES, ingest, false).unwrap_or_default();
    tracker.exclude(crate::novelty::infer::overlay_exclusion(&spread, 224, 224));
    let by_frame = visible_boxes_where(truth, |_| true);
    while let Some(f) = source.next_frame()? {
        analysed.insert(f.index);
        let boxes = by_frame
            .get(&f.index)
            .into_iter()
            .flatten()
            .map(|(_, b)| Detection { x0: b.x0, y0: b.y0, x1: b.x1, y1: b.y1, max_error: 255.0, mean_error: 255.0, area: b.area })
            .collect::<Vec<_>>();
        let scored =
            ScoredFrame { index: f.index, time_s: f.time_s, score: 0.0, anomalous: !boxes.is_empty(), boxes, above_threshold: 0.0 };
        all.extend(tracker.push(&f, &scored, None));
    }
    all.extend(tracker.finish());
    Ok((analysed, all))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::truth::{Position, TruthObject};

    fn truth(objects: Vec<(u32, Vec<FrameBox>)>) -> Truth {
        Truth {
            format: crate::synth::truth::TRUTH_FORMAT.into(),
            generator: "test".into(),
            seed: 0,
            fps: 25.0,
            width: 640,
            height: 480,
            frames: 100,
            water: "II".into(),
            particles: Default::default(),
            overlay: false,
            crf: None,
            conditions: None,
            normal_only: false,
            mask_every: 5,
            mask_bits: 8,
            start_time: "2026-01-01T00:00:00.000Z".into(),
            overlay_regions: vec![],
            pipe_radius_m: 0.5,
            rov_speed_m_s: 0.3,
            classes: vec!["crab".into()],
            class_pool: Vec::new(),
            objects: objects
                .into_iter()
                .map(|(id, boxes)| TruthObject {
                    id,
                    class: "crab".into(),
                    biological: true,
                    moving: false,
                    size_m: 0.2,
                    first_frame: boxes.first().map(|b| b.frame),
                    last_frame: boxes.last().map(|b| b.frame),
                    visible_frames: boxes.len() as u64,
                    pass_time_s: 1.0,
                    position: Position { latitude: 0.0, longitude: 0.0, depth_m: 100.0, x_m: 0.0, y_m: 0.0, kp_km: 0.0, offset_m: 0.0 },
                    boxes,
                })
                .collect(),
        }
    }

    fn gbox(frame: u64, x0: u32, y0: u32) -> FrameBox {
        FrameBox { frame, x0, y0, x1: x0 + 20, y1: y0 + 20, area: 300 }
    }

    fn track(id: u64, boxes: &[(u64, f64, f64)]) -> Track {
        Track {
            id,
            boxes: boxes
                .iter()
                .map(|&(f, x, y)| TrackBox {
                    frame_index: f,
                    time_s: f as f64 / 25.0,
                    x0: x,
                    y0: y,
                    x1: x + 20.0,
                    y1: y + 20.0,
                    score: 1.0,
                })
                .collect(),
            crops: vec![],
        }
    }

    #[test]
    fn counts_one_track_fragmented_missed_false_and_merged() {
        let t = truth(vec![
            (1, vec![gbox(0, 10, 10), gbox(5, 10, 30), gbox(10, 10, 50)]),
            (2, vec![gbox(0, 200, 10), gbox(5, 200, 30), gbox(10, 200, 50)]),
            (3, vec![gbox(0, 400, 10), gbox(5, 400, 30)]),
            // Never visible enough: not trackable.
            (4, vec![FrameBox { area: 10, ..gbox(0, 500, 300) }]),
        ]);
        let analysed: HashSet<u64> = [0, 5, 10].into_iter().collect();
        let tracks = vec![
            track(1, &[(0, 10.0, 10.0), (5, 12.0, 30.0), (10, 10.0, 52.0)]),
            // Object 2 in two pieces.
            track(2, &[(0, 200.0, 10.0)]),
            track(3, &[(5, 200.0, 30.0), (10, 200.0, 50.0)]),
            // Nothing there.
            track(4, &[(0, 300.0, 300.0), (5, 300.0, 320.0)]),
        ];
        let s = score_tracks(&t, &analysed, &tracks);
        let expected = ObjectScores {
            trackable_objects: 3,
            one_track: 1,
            fragmented: 1,
            missed: 1,
            tracks: 4,
            false_tracks: 1,
            merged_tracks: 0,
            fragment_splits_overlapping: 0,
            fragment_splits_taken_over: 0,
            fragment_gaps: vec![0],
        };
        assert_eq!(s, expected, "object 2 lost after frame 0, found again at the next analysed frame");
        // Object 2 with a second box on it at frames 5 and 10, and lost over frame 5.
        let split =
            vec![track(2, &[(0, 200.0, 10.0), (5, 200.0, 30.0), (10, 200.0, 50.0)]), track(3, &[(5, 205.0, 30.0), (10, 205.0, 50.0)])];
        let s = score_tracks(&t, &analysed, &split);
        assert_eq!((s.fragmented, s.fragment_splits_overlapping, s.fragment_splits_taken_over, s.fragment_gaps.len()), (1, 1, 0, 0));
        // Lost at frame 5 while still live, and picked up at 10 by a new track.
        let taken = vec![track(2, &[(0, 200.0, 10.0), (10, 230.0, 80.0)]), track(3, &[(10, 200.0, 50.0)])];
        let s = score_tracks(&t, &analysed, &taken);
        assert_eq!((s.fragment_splits_overlapping, s.fragment_splits_taken_over), (0, 1));
        let lost = vec![track(2, &[(0, 200.0, 10.0)]), track(3, &[(10, 200.0, 50.0)])];
        assert_eq!(score_tracks(&t, &analysed, &lost).fragment_gaps, vec![1], "frame 5 between them");
        // One track running over objects 1 and 2: a merge.
        let merged = vec![track(1, &[(0, 10.0, 10.0), (5, 10.0, 30.0), (0, 200.0, 10.0), (5, 200.0, 30.0), (10, 200.0, 50.0)])];
        let s = score_tracks(&t, &analysed, &merged);
        assert_eq!((s.merged_tracks, s.one_track, s.missed), (1, 1, 2));
    }

    #[test]
    fn objects_that_do_not_show_are_neither_missed_nor_found() {
        let t = truth(vec![(1, vec![gbox(0, 10, 10), gbox(5, 10, 30), gbox(10, 10, 50)]), (3, vec![gbox(0, 400, 10), gbox(5, 400, 30)])]);
        let analysed: HashSet<u64> = [0, 5, 10].into_iter().collect();
        let tracks = vec![track(1, &[(0, 10.0, 10.0), (5, 12.0, 30.0), (10, 10.0, 52.0)])];
        let all = score_tracks(&t, &analysed, &tracks);
        assert_eq!((all.trackable_objects, all.one_track, all.missed), (2, 1, 1));
        assert_eq!(score_tracks_where(&t, &analysed, &tracks, |_, _| true), all);
        // Object 3 never shows: not trackable, so not missed.
        let s = score_tracks_where(&t, &analysed, &tracks, |id, _| id != 3);
        assert_eq!((s.trackable_objects, s.one_track, s.missed, s.false_tracks), (1, 1, 0, 0));
        // Object 1 shows in frame 0 alone: not trackable (one frame); its track is still its.
        let s = score_tracks_where(&t, &analysed, &tracks, |id, f| id == 1 && f == 0);
        assert_eq!((s.trackable_objects, s.false_tracks), (0, 0));
        // Shown nowhere: nothing to find, and its track is not a false one.
        let s = score_tracks_where(&t, &analysed, &tracks, |_, _| false);
        assert_eq!((s.trackable_objects, s.false_tracks, s.missed), (0, 0, 0));
    }
}
