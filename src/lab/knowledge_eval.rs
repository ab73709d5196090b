//! `vip-review eval-knowledge`: known/new accuracy over a series of synth dives reviewed in
//! order with one class library carried from dive to dive, starting empty. Each ground-truth
//! object becomes a track of its own (truth boxes, clear views at the analysed frames, in the
//! order objects first appear), so the figure measures the classifier, the stop rule and the
//! library, not the detector or the tracker.
//!
//! An object is truly known when the library already holds a class made from an object of the
//! same ground-truth class (whatever the system called it); a known decision also counts as
//! labelled right when the class it names was made from that ground-truth class.

use std::collections::HashMap;
use std::path::PathBuf;

use serde::Serialize;

use super::classifier_eval::{CropSet, EvalError};
use super::detector_eval::ContrastFilter;
use crate::judge::knowledge::{Knowledge, KnowledgeError, KnowledgeSettings, Policy};
use crate::track::{Crop, Track, TrackBox};

#[derive(Debug, thiserror::Error)]
pub enum SeriesError {
    #[error("{0}")]
    Data(String),
    #[error(transparent)]
    Crops(#[from] EvalError),
    #[error(transparent)]
    Knowledge(#[from] KnowledgeError),
}

/// Scores of one dive (or a sum of dives).
#[derive(Clone, Debug, Default, Serialize)]
pub struct SeriesScore {
    pub objects: usize,
    pub correct: usize,
    pub truly_known: usize,
    pub known_right: usize,
    pub truly_new: usize,
    pub new_right: usize,
    /// Known decisions on truly known objects that named the right class.
    pub labelled_right: usize,
    pub crops_used: usize,
    pub classes_after: usize,
}

impl SeriesScore {
    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.objects.max(1) as f64
    }
    pub fn mean_crops(&self) -> f64 {
        self.crops_used as f64 / self.objects.max(1) as f64
    }
    pub fn ci95(&self) -> f64 {
        crate::judge::stop_rule::ci95(self.correct, self.objects)
    }
    pub fn add(&mut self, o: &SeriesScore) {
        self.objects += o.objects;
        self.correct += o.correct;
        self.truly_known += o.truly_known;
        self.known_right += o.known_right;
        self.truly_new += o.truly_new;
        self.new_right += o.new_right;
        self.labelled_right += o.labelled_right;
        self.crops_used += o.crops_used;
        self.classes_after = o.classes_after;
    }
}

/// Every object of each dive as a track of its own, in order of first appearance. With
/// `min_contrast`, only its crops from frames where it shows that much contrast (see
/// `eval-detector --min-contrast`), and only objects with two such crops.
pub fn truth_objects(
    dirs: &[PathBuf],
    fps: f64,
    max_crops: usize,
    min_contrast: Option<f32>,
) -> Result<Vec<Vec<(String, Track)>>, SeriesError> {
    dirs.iter()
        .map(|d| {
            let set = CropSet::collect(std::slice::from_ref(d), fps, max_crops)?;
            let showing = match min_contrast {
                None => None,
                Some(min) => {
                    let truth = crate::synth::truth::Truth::load(&d.join("truth.json")).map_err(SeriesError::Data)?;
                    let frames: Vec<u64> = set.objects.iter().flat_map(|o| o.times.iter().map(|t| t.0)).collect();
                    Some(ContrastFilter::of(&truth, d, &frames, min).map_err(|e| SeriesError::Data(e.to_string()))?)
                }
            };
            let mut objs: Vec<(String, Track)> = set
                .objects
                .iter()
                .filter_map(|o| {
                    let key = o.key % 10_000;
                    let id = key as u32;
                    let keep = |frame: u64| showing.as_ref().is_none_or(|s| s.shows(id, frame));
                    let crops: Vec<Crop> = o
                        .crops
                        .iter()
                        .zip(&o.times)
                        .zip(&o.sizes)
                        .filter(|((_, t), _)| keep(t.0))
                        .map(|((rgb, &(frame_index, time_s)), &box_size)| Crop {
                            frame_index,
                            time_s,
                            rgb: rgb.clone(),
                            partial: false,
                            box_size,
                        })
                        .collect();
                    let enough = if showing.is_some() { 2 } else { 1 };
                    if crops.len() < enough {
                        return None;
                    }
                    let (frame_index, time_s) = (crops[0].frame_index, crops[0].time_s);
                    let b = TrackBox { frame_index, time_s, x0: 0.0, y0: 0.0, x1: 1.0, y1: 1.0, score: 0.0 };
                    Some((set.classes[o.class].clone(), Track { id: key, boxes: vec![b], crops }))
                })
                .collect();
            objs.sort_by(|a, b| a.1.first().time_s.total_cmp(&b.1.first().time_s));
            Ok(objs)
        })
        .collect()
}

/// Runs the series with `policy` and a library that starts empty (in memory).
pub fn run_series(
    dirs: &[PathBuf],
    dives: &[Vec<(String, Track)>],
    policy: Policy,
    settings: KnowledgeSettings,
) -> Result<Vec<SeriesScore>, SeriesError> {
    // Each object waits for a background training in progress: the figures do not depend on
    // thread timing.
    let mut k = Knowledge::open(None, policy, KnowledgeSettings { wait_for_refresh: true, ..settings })?;
    // Library class → the ground-truth class of the object it was made from.
    let mut made_from: HashMap<String, String> = HashMap::new();
    let mut out = Vec::new();
    for (dir, objects) in dirs.iter().zip(dives) {
        let video = dir.join("video.mp4");
        let mut s = SeriesScore::default();
        for (truth_class, track) in objects {
            let truly_known = made_from.values().any(|c| c == truth_class);
            let d = k.decide(&video, track)?;
            let right = d.is_new != truly_known;
            s.objects += 1;
            s.correct += right as usize;
            s.crops_used += d.crops_used;
            if truly_known {
                s.truly_known += 1;
                s.known_right += right as usize;
                s.labelled_right += (!d.is_new && made_from.get(&d.class) == Some(truth_class)) as usize;
            } else {
                s.truly_new += 1;
                s.new_right += right as usize;
            }
            if d.is_new {
                made_from.insert(d.class.clone(), truth_class.clone());
            }
        }
        k.settle()?;
        s.classes_after = k.class_names().len();
        out.push(s);
    }
    Ok(out)
}
