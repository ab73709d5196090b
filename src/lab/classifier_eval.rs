//! `vip-review eval-classifier`: the classifier on crops of synth objects (truth boxes at the
//! analysed frames, cut as the review cuts them), split by object so that no object has crops on
//! both sides: feature choice, a grid search of C and gamma by cross-validation, held-out
//! accuracy, and accuracy against the number of classes (the thesis's Figure 5.5).

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;

use super::objects_eval::visible_boxes_where;
use crate::ingest::{IngestError, IngestOptions, Sampling};
use crate::judge::features::{features, features_with, object_feature_weights, object_features, Gradients};
use crate::judge::svm::{Classifier, Sample, SvmError, SvmSettings};
use crate::rng::Rng;
use crate::synth::truth::Truth;
use crate::track::{box_size, crop, TrackBox, CROP_SIZE};

/// Crops of one object.
#[derive(Clone, Debug)]
pub struct ObjectCrops {
    /// Unique over the set (folder index × 10 000 + object id).
    pub key: u64,
    pub class: usize,
    pub crops: Vec<Vec<u8>>,
    /// Frame index and time of each crop.
    pub times: Vec<(u64, f64)>,
    /// Each crop's box size ([`crate::track::box_size`]).
    pub sizes: Vec<[f64; 2]>,
}

/// Crops of every object of some synth folders.
#[derive(Clone, Debug)]
pub struct CropSet {
    pub classes: Vec<String>,
    pub objects: Vec<ObjectCrops>,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Truth(String),
    #[error(transparent)]
    Ingest(#[from] IngestError),
    #[error(transparent)]
    Svm(#[from] SvmError),
    #[error("{0}")]
    Data(String),
}

/// A truth object's crop as it is gathered: RGB, (frame, time), box size.
type TruthCrop = (Vec<u8>, (u64, f64), [f64; 2]);

/// How crops become vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
pub enum FeatureKind {
    /// [`features`] with a 4×4 grid of gradient-orientation cells (167; the review's features
    /// until the rotation-invariant ones measured better).
    Compact,
    /// The crop's pixels at 16×16 (768): the raw-pixel baseline, shrunk to be trainable.
    Pixels16,
    /// [`features`]: rotation-invariant gradients (71), appearance alone.
    Radial,
    /// [`object_features`], the review's: [`FeatureKind::Radial`] and the box's size (73).
    Sized,
}

impl std::fmt::Display for FeatureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use clap::ValueEnum;
        f.write_str(self.to_possible_value().expect("no variant is skipped").get_name())
    }
}

impl FeatureKind {
    /// The classifier's per-feature weights for this kind (empty: all 1).
    pub fn weights(self) -> Vec<f64> {
        match self {
            FeatureKind::Sized => object_feature_weights(),
            _ => Vec::new(),
        }
    }

    pub fn vector(self, rgb: &[u8], box_size: [f64; 2]) -> Vec<f64> {
        match self {
            FeatureKind::Compact => features_with(rgb, Gradients::Cells),
            FeatureKind::Radial => features(rgb),
            FeatureKind::Sized => object_features(rgb, box_size),
            FeatureKind::Pixels16 => {
                let k = CROP_SIZE / 16;
                let mut v = Vec::with_capacity(16 * 16 * 3);
                for y in 0..16 {
                    for x in 0..16 {
                        for c in 0..3 {
                            let mut s = 0.0;
                            for yy in 0..k {
                                for xx in 0..k {
                                    s += rgb[((y * k + yy) * CROP_SIZE + x * k + xx) * 3 + c] as f64;
                                }
                            }
                            v.push(s / (k * k) as f64 / 255.0);
                        }
                    }
                }
                v
            }
        }
    }
}

impl CropSet {
    /// Crops of every object showing at least `MIN_VISIBLE_PX` pixels, at `fps` analysed frames
    /// per second, at most `max_per_object` per object (evenly spread over its frames). Views
    /// cut by the picture's edge (an object entering or leaving) or touching a burned-in
    /// overlay's region are left out: they show a sliver of the object, or text.
    pub fn collect(dirs: &[PathBuf], fps: f64, max_per_object: usize) -> Result<Self, EvalError> {
        let mut classes: Vec<String> = Vec::new();
        let mut objects = Vec::new();
        for (d, dir) in dirs.iter().enumerate() {
            let truth = Truth::load(&dir.join("truth.json")).map_err(EvalError::Truth)?;
            let boxes = visible_boxes_where(&truth, |b| {
                let cut = b.x0 == 0 || b.y0 == 0 || b.x1 >= truth.width || b.y1 >= truth.height;
                let under = truth.overlay_regions.iter().any(|r| b.x0 < r[2] && r[0] < b.x1 && b.y0 < r[3] && r[1] < b.y1);
                !cut && !under
            });
            let mut crops: HashMap<u32, Vec<TruthCrop>> = HashMap::new();
            let ingest = IngestOptions { sampling: Sampling::Fps(fps), ..IngestOptions::default() };
            let mut source = crate::ingest::open(&dir.join("video.mp4"), &ingest)?;
            while let Some(f) = source.next_frame()? {
                for (id, b) in boxes.get(&f.index).into_iter().flatten() {
                    let tb = TrackBox {
                        frame_index: b.frame,
                        time_s: f.time_s,
                        x0: b.x0 as f64,
                        y0: b.y0 as f64,
                        x1: b.x1 as f64,
                        y1: b.y1 as f64,
                        score: 0.0,
                    };
                    crops.entry(*id).or_default().push((crop(&f, &tb, (1.0, 1.0)), (f.index, f.time_s), box_size(&tb, truth.width as f64)));
                }
            }
            for o in &truth.objects {
                let Some(mut c) = crops.remove(&o.id) else { continue };
                if c.len() > max_per_object {
                    let step = c.len() as f64 / max_per_object as f64;
                    c = (0..max_per_object).map(|i| c[(i as f64 * step) as usize].clone()).collect();
                }
                let class = match classes.iter().position(|k| k == &o.class) {
                    Some(i) => i,
                    None => {
                        classes.push(o.class.clone());
                        classes.len() - 1
                    }
                };
                let (mut crops, mut times, mut sizes) = (Vec::new(), Vec::new(), Vec::new());
                for (rgb, t, size) in c {
                    crops.push(rgb);
                    times.push(t);
                    sizes.push(size);
                }
                objects.push(ObjectCrops { key: d as u64 * 10_000 + o.id as u64, class, crops, times, sizes });
            }
        }
        Ok(CropSet { classes, objects })
    }

    /// Objects split into (train, test): per class every third object (in key order) is a
    /// test object.
    pub fn split(&self) -> (Vec<&ObjectCrops>, Vec<&ObjectCrops>) {
        let mut by_class: HashMap<usize, Vec<&ObjectCrops>> = HashMap::new();
        for o in &self.objects {
            by_class.entry(o.class).or_default().push(o);
        }
        let (mut train, mut test) = (Vec::new(), Vec::new());
        let mut keys: Vec<usize> = by_class.keys().copied().collect();
        keys.sort_unstable();
        for k in keys {
            let mut objs = by_class.remove(&k).unwrap_or_default();
            objs.sort_by_key(|o| o.key);
            for (i, o) in objs.into_iter().enumerate() {
                if i % 3 == 2 {
                    test.push(o);
                } else {
                    train.push(o);
                }
            }
        }
        (train, test)
    }

    /// The thesis's setting, where a class was one object: every object with at least
    /// `parts` crops becomes a class of its own (named after its kind and key), its crops in
    /// time order dealt in turn to `parts` sequences of it (the thesis had several sequences of
    /// each object). Returns that set, its objects (the sequences: a class's in part order,
    /// keys `key × 10 + part`) and each one's part. `parts` is 1 to 10.
    pub fn individuals(&self, parts: usize) -> (CropSet, Vec<usize>) {
        assert!((1..=10).contains(&parts), "1 to 10 parts");
        let mut classes = Vec::new();
        let (mut objects, mut part_of) = (Vec::new(), Vec::new());
        let mut sources: Vec<&ObjectCrops> = self.objects.iter().filter(|o| o.crops.len() >= parts).collect();
        sources.sort_by_key(|o| o.key);
        for o in sources {
            let class = classes.len();
            classes.push(format!("{}#{}", self.classes[o.class], o.key));
            for part in 0..parts {
                let mine: Vec<usize> = (part..o.crops.len()).step_by(parts).collect();
                let crops = mine.iter().map(|&i| o.crops[i].clone()).collect();
                let times = mine.iter().map(|&i| o.times[i]).collect();
                let sizes = mine.iter().map(|&i| o.sizes[i]).collect();
                objects.push(ObjectCrops { key: o.key * 10 + part as u64, class, crops, times, sizes });
                part_of.push(part);
            }
        }
        (CropSet { classes, objects }, part_of)
    }

    /// The same set with only `n` of its classes (drawn with `seed`; all when it has no more),
    /// renumbered in their order.
    pub fn with_classes(&self, n: usize, seed: u64) -> CropSet {
        let mut pick: Vec<usize> = (0..self.classes.len()).collect();
        Rng::new(seed).shuffle(&mut pick);
        pick.truncate(n);
        pick.sort_unstable();
        let classes = pick.iter().map(|&k| self.classes[k].clone()).collect();
        let objects = self
            .objects
            .iter()
            .filter_map(|o| pick.iter().position(|&k| k == o.class).map(|c| ObjectCrops { class: c, ..o.clone() }))
            .collect();
        CropSet { classes, objects }
    }
}

/// Samples of `objects` restricted to `classes` (indices into the set's classes), renumbered.
fn samples(objects: &[&ObjectCrops], classes: &[usize], kind: FeatureKind) -> Vec<Sample> {
    let mut out = Vec::new();
    for o in objects {
        let Some(c) = classes.iter().position(|&k| k == o.class) else { continue };
        for (rgb, &size) in o.crops.iter().zip(&o.sizes) {
            out.push(Sample { x: kind.vector(rgb, size), class: c, group: o.key });
        }
    }
    out
}

/// Accuracy of a classifier trained on `train` over `test` (per crop, and per object by the
/// mean of its crops' probabilities).
#[derive(Clone, Debug, Serialize)]
pub struct Accuracy {
    pub crops: f64,
    pub objects: f64,
    pub train_samples: usize,
    pub test_samples: usize,
    pub train_s: f64,
    /// Per crop, features excluded.
    pub predict_ms: f64,
    pub support_vectors: usize,
}

pub fn accuracy(
    set: &CropSet,
    train: &[&ObjectCrops],
    test: &[&ObjectCrops],
    classes: &[usize],
    kind: FeatureKind,
    s: SvmSettings,
) -> Result<Accuracy, EvalError> {
    let tr = samples(train, classes, kind);
    let names: Vec<String> = classes.iter().map(|&k| set.classes[k].clone()).collect();
    let t = Instant::now();
    let clf = Classifier::train_weighted(&names, &tr, s, &kind.weights())?;
    let train_s = t.elapsed().as_secs_f64();
    let (mut right, mut n, mut obj_right, mut obj_n) = (0usize, 0usize, 0usize, 0usize);
    let t = Instant::now();
    for o in test {
        let Some(c) = classes.iter().position(|&k| k == o.class) else { continue };
        let mut mean = vec![0.0; classes.len()];
        for (rgb, &size) in o.crops.iter().zip(&o.sizes) {
            let j = clf.judge(&kind.vector(rgb, size));
            right += (j.class == c) as usize;
            n += 1;
            for (m, p) in mean.iter_mut().zip(&j.probabilities) {
                *m += p;
            }
        }
        let top = mean.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i);
        obj_right += (top == Some(c)) as usize;
        obj_n += 1;
    }
    if n == 0 {
        return Err(EvalError::Data("no test crops".into()));
    }
    Ok(Accuracy {
        crops: right as f64 / n as f64,
        objects: obj_right as f64 / obj_n.max(1) as f64,
        train_samples: tr.len(),
        test_samples: n,
        train_s,
        predict_ms: t.elapsed().as_secs_f64() * 1e3 / n as f64,
        support_vectors: clf.support_vectors(),
    })
}

/// Mean crop accuracy of `s` by `folds`-fold cross-validation over the objects of `train`.
pub fn cross_validate(set: &CropSet, train: &[&ObjectCrops], kind: FeatureKind, s: SvmSettings, folds: usize) -> Result<f64, EvalError> {
    let all: Vec<usize> = (0..set.classes.len()).collect();
    let mut sum = 0.0;
    for f in 0..folds {
        let (fit, held): (Vec<&ObjectCrops>, Vec<&ObjectCrops>) = {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for (i, o) in train.iter().enumerate() {
                if i % folds == f {
                    b.push(*o);
                } else {
                    a.push(*o);
                }
            }
            (a, b)
        };
        sum += accuracy(set, &fit, &held, &all, kind, s)?.crops;
    }
    Ok(sum / folds as f64)
}

/// Accuracy against the number of classes: for each count of `counts` (those the set has), `reps`
/// random class subsets.
#[allow(clippy::too_many_arguments)]
pub fn accuracy_by_classes(
    set: &CropSet,
    train: &[&ObjectCrops],
    test: &[&ObjectCrops],
    kind: FeatureKind,
    s: SvmSettings,
    counts: &[usize],
    reps: usize,
    seed: u64,
) -> Result<Vec<(usize, f64, f64)>, EvalError> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for &k in counts.iter().filter(|&&k| (2..=set.classes.len()).contains(&k)) {
        let mut accs = Vec::new();
        for _ in 0..reps {
            let mut order: Vec<usize> = (0..set.classes.len()).collect();
            rng.shuffle(&mut order);
            order.truncate(k);
            accs.push(accuracy(set, train, test, &order, kind, s)?.crops);
        }
        let mean = accs.iter().sum::<f64>() / accs.len() as f64;
        let sd = (accs.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / accs.len() as f64).sqrt();
        out.push((k, mean, sd));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn individuals_make_each_object_a_class_with_its_crops_dealt_in_turn() {
        let obj = |key: u64, class: usize, n: usize| ObjectCrops {
            key,
            class,
            crops: (0..n).map(|i| vec![i as u8; 3]).collect(),
            times: (0..n).map(|i| (i as u64, i as f64)).collect(),
            sizes: (0..n).map(|i| [i as f64, 0.0]).collect(),
        };
        let kinds =
            CropSet { classes: vec!["crab".into(), "tyre".into()], objects: vec![obj(7, 0, 5), obj(3, 1, 4), obj(9, 0, 1), obj(5, 0, 2)] };
        let (set, part) = kinds.individuals(2);
        // The one-crop object is left out; classes in key order, each with its two sequences.
        assert_eq!(set.classes, vec!["tyre#3", "crab#5", "crab#7"]);
        assert_eq!(
            set.objects.iter().map(|o| (o.class, o.key)).collect::<Vec<_>>(),
            vec![(0, 30), (0, 31), (1, 50), (1, 51), (2, 70), (2, 71)]
        );
        assert_eq!(part, vec![0, 1, 0, 1, 0, 1]);
        // Object 7's five crops: 0, 2, 4 in the first sequence, 1, 3 in the second, with their times.
        assert_eq!(set.objects[4].crops, vec![vec![0u8; 3], vec![2; 3], vec![4; 3]]);
        assert_eq!(set.objects[5].crops, vec![vec![1u8; 3], vec![3; 3]]);
        assert_eq!(set.objects[5].times, vec![(1, 1.0), (3, 3.0)]);
        assert_eq!(set.objects[5].sizes, vec![[1.0, 0.0], [3.0, 0.0]]);
        // Three sequences need three crops: object 5 (two) is left out.
        assert_eq!(kinds.individuals(3).0.classes, vec!["tyre#3", "crab#7"]);
        // Two of the three classes, renumbered, their objects kept.
        let two = set.with_classes(2, 1);
        assert_eq!(two.classes.len(), 2);
        assert_eq!(two.objects.len(), 4);
        for o in &two.objects {
            let before = set.objects.iter().find(|x| x.key == o.key).unwrap();
            assert_eq!(two.classes[o.class], set.classes[before.class]);
            assert_eq!(o.crops, before.crops);
        }
        assert_eq!(set.with_classes(10, 1).classes, set.classes);
    }
}
