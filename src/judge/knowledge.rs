//! The class library and the known/new decision: each closed track's crops go through the
//! classifier one at a time while the stop rule decides whether to look at another, or to call
//! the object known (labelled with its class) or new (it becomes a class, `unknown-0007` until a
//! biologist names it, and the classifier is retrained in a background thread while the review
//! goes on; the next object that needs the classifier waits for it). Before a class is added it
//! is checked against the existing ones (cosine similarity of mean standardised features).
//! The library persists in SQLite ([`crate::store`]) so the next inspection starts from it.

use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use serde::Serialize;

use super::env::state;
use super::features::features;
use super::stop_rule::{greedy, StopRule, KNOWN, LOOK};
use super::svm::{Classifier, Judgement, Sample, SvmError, SvmSettings};
use crate::store::{KnowledgeStore, StoreError, StoredCrop};
use crate::track::{Track, CROP_SIZE};

/// Bumped when [`features`] changes: stored features of another version are recomputed.
pub const FEATURES_VERSION: &str = "1";

#[derive(Debug, thiserror::Error)]
pub enum KnowledgeError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("retraining the classifier: {0}")]
    Svm(#[from] SvmError),
    #[error("stop rule: {0}")]
    Rule(#[from] candle_core::Error),
    #[error(transparent)]
    StopRule(#[from] super::stop_rule::StopRuleError),
    #[error("the classifier's retraining thread panicked")]
    Panicked,
}

/// Settings of the decision.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct KnowledgeSettings {
    pub svm: SvmSettings,
    /// A new object whose mean standardised features have at least this cosine similarity with
    /// a class's is that class (a duplicate), not a new one.
    pub duplicate_cosine: f64,
    /// Crops of a class used to train the classifier, at most (evenly spread).
    pub crops_per_class: usize,
}

impl Default for KnowledgeSettings {
    fn default() -> Self {
        KnowledgeSettings { svm: SvmSettings::default(), duplicate_cosine: 0.9, crops_per_class: 48 }
    }
}

struct LibClass {
    id: i64,
    name: String,
    features: Vec<Vec<f64>>,
    groups: Vec<u64>,
}

/// The decision on one object.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Decision {
    /// The class (for a new object, the class made from it).
    pub class: String,
    pub is_new: bool,
    /// Mean probability of the class over the crops used (none when no classifier judged).
    pub probability: Option<f64>,
    /// Confidence and normalised entropy at the last crop used.
    pub confidence: Option<f64>,
    pub entropy: Option<f64>,
    pub crops_used: usize,
    /// Index into the track's crops of the clearest view: lowest entropy, then farthest from
    /// the hyperplane.
    pub best_view: usize,
    /// How it was decided: "stop rule", "duplicate check", or "first classes" (fewer than two
    /// classes: no classifier yet).
    pub how: &'static str,
    /// Seconds this object waited for a retraining classifier.
    pub waited_s: f64,
}

/// The library in memory, its store, the current classifier and the one being trained.
pub struct Knowledge {
    store: Option<KnowledgeStore>,
    classes: Vec<LibClass>,
    next_unknown: u32,
    classifier: Option<Arc<Classifier>>,
    /// A retraining in progress: the thread and the class count it was started for.
    pending: Option<JoinHandle<Result<Classifier, SvmError>>>,
    rule: StopRule,
    pub settings: KnowledgeSettings,
    pub retrainings: u32,
    pub retrain_seconds: f64,
}

fn group_of(key: &str) -> u64 {
    // FNV-1a: stable over runs (std's hasher is seeded per process).
    key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

impl Knowledge {
    /// Opens the library at `path` (created if missing); `None` keeps it in memory only.
    pub fn open(path: Option<&Path>, rule: StopRule, settings: KnowledgeSettings) -> Result<Self, KnowledgeError> {
        let store = path.map(KnowledgeStore::open).transpose()?;
        let mut classes = Vec::new();
        let mut next_unknown = 1;
        if let Some(s) = &store {
            let recompute = s.meta("features_version")?.as_deref().is_some_and(|v| v != FEATURES_VERSION);
            for c in s.classes()? {
                let feats = c.crops.iter().map(|k| if recompute || k.features.is_empty() { features(&k.rgb) } else { k.features.clone() }).collect();
                classes.push(LibClass { id: c.id, name: c.name, groups: c.crops.iter().map(|k| group_of(&k.object_key)).collect(), features: feats });
            }
            s.set_meta("features_version", FEATURES_VERSION)?;
            next_unknown = s.meta("next_unknown")?.and_then(|v| v.parse().ok()).unwrap_or(1);
        }
        let mut k = Knowledge { store, classes, next_unknown, classifier: None, pending: None, rule, settings, retrainings: 0, retrain_seconds: 0.0 };
        k.retrain();
        Ok(k)
    }

    pub fn class_names(&self) -> Vec<String> {
        self.classes.iter().map(|c| c.name.clone()).collect()
    }

    pub fn path(&self) -> Option<&Path> {
        self.store.as_ref().map(|s| s.path())
    }

    /// Starts retraining on the library as it is now (nothing with fewer than two classes).
    fn retrain(&mut self) {
        if self.classes.len() < 2 {
            self.classifier = None;
            return;
        }
        let names = self.class_names();
        let cap = self.settings.crops_per_class;
        let mut samples = Vec::new();
        for (i, c) in self.classes.iter().enumerate() {
            let n = c.features.len();
            let take = n.min(cap);
            for j in 0..take {
                let k = j * n / take;
                samples.push(Sample { x: c.features[k].clone(), class: i, group: c.groups[k] });
            }
        }
        let settings = self.settings.svm;
        // A retraining still running is superseded: it is joined (not used) first so that two
        // never run at once.
        if let Some(h) = self.pending.take() {
            let _ = h.join();
        }
        self.pending = Some(std::thread::spawn(move || Classifier::train(&names, &samples, settings)));
    }

    /// The classifier, waiting for a retraining to finish; the seconds waited.
    fn classifier(&mut self) -> Result<(Option<Arc<Classifier>>, f64), KnowledgeError> {
        let t = Instant::now();
        if let Some(h) = self.pending.take() {
            let clf = h.join().map_err(|_| KnowledgeError::Panicked)??;
            self.classifier = Some(Arc::new(clf));
            self.retrainings += 1;
        }
        let waited = t.elapsed().as_secs_f64();
        self.retrain_seconds += waited;
        Ok((self.classifier.clone(), waited))
    }

    /// Waits for a retraining in progress (at the end of a review).
    pub fn settle(&mut self) -> Result<(), KnowledgeError> {
        self.classifier().map(|_| ())
    }

    /// Decides whether the object of `track` (from `video`) is known or new, learning it if new.
    pub fn decide(&mut self, video: &Path, track: &Track) -> Result<Decision, KnowledgeError> {
        // Whole views first, in time order; cut views only when there is nothing else.
        let mut views: Vec<usize> = (0..track.crops.len()).filter(|&i| !track.crops[i].partial).collect();
        if views.is_empty() {
            views = (0..track.crops.len()).collect();
        }
        let feats: Vec<Vec<f64>> = views.iter().map(|&i| features(&track.crops[i].rgb)).collect();
        let key = format!("{}#{}", video.display(), track.id);
        let (clf, waited) = self.classifier()?;
        let middle = views.get(views.len() / 2).copied().unwrap_or(0);
        let Some(clf) = clf.filter(|_| !feats.is_empty()) else {
            // No classifier yet: the first class is new; with one class, the duplicate check.
            if let Some(i) = self.duplicate_of(&feats) {
                return self.known(i, None, &[], views.len(), middle, "duplicate check", waited);
            }
            return self.learn(video, track, &views, feats, &key, None, &[], views.len(), middle, "first classes", waited);
        };
        let mut judged: Vec<Judgement> = Vec::new();
        let mut ep = self.rule.begin();
        let mut action = super::stop_rule::NEW;
        for (i, x) in feats.iter().enumerate() {
            judged.push(clf.judge(x));
            let q = self.rule.step(&mut ep, &state(&judged, i))?;
            action = greedy(&q, i + 1 == feats.len());
            if action != LOOK {
                break;
            }
        }
        let used = judged.len();
        let best = (0..used)
            .min_by(|&a, &b| judged[a].entropy.total_cmp(&judged[b].entropy).then(judged[b].confidence.total_cmp(&judged[a].confidence)))
            .unwrap_or(0);
        let best_view = views[best];
        let last = &judged[used - 1];
        // The class: the highest mean probability over the crops used.
        let mean: Vec<f64> = (0..clf.classes.len()).map(|k| judged.iter().map(|j| j.probabilities[k]).sum::<f64>() / used as f64).collect();
        let top = mean.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(k, _)| k).unwrap_or(0);
        let summary = (mean[top], last.confidence, super::env::normalised_entropy(last));
        if action == KNOWN {
            // Classes are appended in order, so the classifier's index is the library's.
            return self.known(top, Some(summary), &judged, used, best_view, "stop rule", waited);
        }
        if let Some(i) = self.duplicate_of(&feats) {
            return self.known(i, Some(summary), &judged, used, best_view, "duplicate check", waited);
        }
        self.learn(video, track, &views, feats, &key, Some(summary), &judged, used, best_view, "stop rule", waited)
    }

    #[allow(clippy::too_many_arguments)]
    fn known(&mut self, i: usize, summary: Option<(f64, f64, f64)>, _judged: &[Judgement], used: usize, best_view: usize, how: &'static str, waited_s: f64) -> Result<Decision, KnowledgeError> {
        if let Some(s) = &self.store {
            s.count_object(self.classes[i].id)?;
        }
        Ok(Decision {
            class: self.classes[i].name.clone(),
            is_new: false,
            probability: summary.map(|s| s.0),
            confidence: summary.map(|s| s.1),
            entropy: summary.map(|s| s.2),
            crops_used: used,
            best_view,
            how,
            waited_s,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn learn(&mut self, video: &Path, track: &Track, views: &[usize], feats: Vec<Vec<f64>>, key: &str, summary: Option<(f64, f64, f64)>, _judged: &[Judgement], used: usize, best_view: usize, how: &'static str, waited_s: f64) -> Result<Decision, KnowledgeError> {
        let name = loop {
            let n = format!("unknown-{:04}", self.next_unknown);
            self.next_unknown += 1;
            if !self.classes.iter().any(|c| c.name == n) {
                break n;
            }
        };
        let group = group_of(key);
        let mut id = self.classes.len() as i64 + 1;
        if let Some(s) = &self.store {
            let crops: Vec<StoredCrop> = views
                .iter()
                .zip(&feats)
                .map(|(&i, f)| {
                    let c = &track.crops[i];
                    StoredCrop {
                        object_key: key.to_owned(),
                        width: CROP_SIZE as u32,
                        height: CROP_SIZE as u32,
                        rgb: c.rgb.clone(),
                        features: f.clone(),
                        video: Some(video.display().to_string()),
                        frame_index: Some(c.frame_index),
                        time_s: Some(c.time_s),
                    }
                })
                .collect();
            id = s.add_class(&name, &crate::timefmt::now_iso8601(), Some(&video.display().to_string()), Some(track.first().time_s), &crops)?;
            s.set_meta("next_unknown", &self.next_unknown.to_string())?;
        }
        self.classes.push(LibClass { id, name: name.clone(), groups: vec![group; feats.len()], features: feats });
        self.retrain();
        Ok(Decision {
            class: name,
            is_new: true,
            probability: summary.map(|s| s.0),
            confidence: summary.map(|s| s.1),
            entropy: summary.map(|s| s.2),
            crops_used: used,
            best_view,
            how,
            waited_s,
        })
    }

    /// The class whose mean standardised features are closest (cosine) to the object's, if
    /// at least `duplicate_cosine`.
    fn duplicate_of(&self, feats: &[Vec<f64>]) -> Option<usize> {
        if self.classes.is_empty() || feats.is_empty() {
            return None;
        }
        let all: Vec<&Vec<f64>> = self.classes.iter().flat_map(|c| c.features.iter()).chain(feats.iter()).collect();
        let dims = feats[0].len();
        let n = all.len() as f64;
        let mean: Vec<f64> = (0..dims).map(|d| all.iter().map(|v| v[d]).sum::<f64>() / n).collect();
        let sd: Vec<f64> = (0..dims).map(|d| (all.iter().map(|v| (v[d] - mean[d]).powi(2)).sum::<f64>() / n).sqrt().max(1e-6)).collect();
        let centre = |vs: &[Vec<f64>]| -> Vec<f64> { (0..dims).map(|d| vs.iter().map(|v| (v[d] - mean[d]) / sd[d]).sum::<f64>() / vs.len() as f64).collect() };
        let o = centre(feats);
        let cos = |a: &[f64], b: &[f64]| {
            let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            dot / (a.iter().map(|x| x * x).sum::<f64>().sqrt() * b.iter().map(|x| x * x).sum::<f64>().sqrt()).max(1e-12)
        };
        self.classes
            .iter()
            .enumerate()
            .map(|(i, c)| (i, cos(&o, &centre(&c.features))))
            .filter(|&(_, s)| s >= self.settings.duplicate_cosine)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }
}
