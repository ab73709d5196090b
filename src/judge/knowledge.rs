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

use super::features::{features, object_feature_weights, object_features, FEATURES, OBJECT_FEATURES};
use super::stop_rule::{greedy, state, Action, DenseBaseline, StopRule, ThresholdRule};
use super::svm::{Classifier, Judgement, Sample, SvmError, SvmSettings};
use crate::store::{KnowledgeStore, StoreError, StoredClass, StoredCrop};
use crate::track::{Track, CROP_SIZE};

/// Bumped when [`features`] changes: stored features of another version are recomputed.
pub const FEATURES_VERSION: &str = "4";

/// The box size given to crops stored before the library recorded it (features version 3 and
/// earlier): about the median of the synth objects' boxes at 640×480 (√(w·h) 0.08 and the
/// longer side 0.10 of the picture's width). Such a class judges by appearance as before, with
/// a middling size; its kind's next objects add crops with their own.
pub const UNRECORDED_BOX_SIZE: [f64; 2] = [0.08, 0.10];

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
    /// Objects judged known add their crops to their class too: the class learns more
    /// individuals of its kind (a wrong "known" teaches it wrong; measured worth it with
    /// `vip-lab eval-knowledge --no-learn-known`, docs/method/judge.md).
    pub learn_known: bool,
    /// Library changes (classes added, known objects' crops) between two full trainings.
    pub refresh_after: u32,
    /// Wait for a background training before each object, so that which classifier judges
    /// an object does not depend on thread timing (for evaluations; off in the review).
    pub wait_for_refresh: bool,
}

impl Default for KnowledgeSettings {
    /// Duplicate cosine 0.5: a lower bound merges more new kinds into a class they resemble, a
    /// higher one makes more known kinds into duplicate classes; 0.5 was the best trade on the
    /// three-dive series it was chosen on and on a third made to confirm it (`vip-lab
    /// eval-knowledge --duplicate-cosine C`, `examples/duplicate_cosine`; docs/method/judge.md).
    fn default() -> Self {
        KnowledgeSettings {
            svm: SvmSettings::default(),
            duplicate_cosine: 0.5,
            crops_per_class: 24,
            learn_known: true,
            refresh_after: 8,
            wait_for_refresh: false,
        }
    }
}

/// Classes the library needs before the duplicate check runs (its standardisation needs a
/// spread of kinds).
pub const MIN_CLASSES_FOR_DUPLICATES: usize = 3;

struct LibClass {
    id: i64,
    name: String,
    features: Vec<Vec<f64>>,
    /// What each crop adds to its background: its features less those of a plain crop of its
    /// border's colour (for the duplicate check).
    added: Vec<Vec<f64>>,
    groups: Vec<u64>,
}

impl LibClass {
    /// A class as the library's file holds it.
    fn from_stored(c: StoredClass) -> Self {
        let features: Vec<Vec<f64>> = c.crops.iter().map(|k| k.features.clone()).collect();
        let added = c.crops.iter().zip(&features).map(|(k, f)| added_features(&k.rgb, f)).collect();
        LibClass { id: c.id, name: c.name, groups: c.crops.iter().map(|k| group_of(&k.object_key)).collect(), features, added }
    }
}

/// A crop's features less those of a plain crop the mean colour of its outer ring: what the
/// object adds to the seabed around it, comparable between objects seen on different ground.
/// Appearance only: of [`object_features`] the first [`FEATURES`] (the box's
/// size has no plain-crop counterpart).
pub fn added_features(rgb: &[u8], feats: &[f64]) -> Vec<f64> {
    let n = CROP_SIZE;
    let ring = 4;
    let mut sum = [0f64; 3];
    let mut count = 0f64;
    for y in 0..n {
        for x in 0..n {
            if x < ring || y < ring || x >= n - ring || y >= n - ring {
                for c in 0..3 {
                    sum[c] += rgb[(y * n + x) * 3 + c] as f64;
                }
                count += 1.0;
            }
        }
    }
    let plain: Vec<u8> = (0..n * n).flat_map(|_| (0..3).map(|c| (sum[c] / count).round() as u8).collect::<Vec<_>>()).collect();
    feats.iter().zip(features(&plain)).map(|(a, b)| a - b).collect()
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
    /// How it was decided.
    pub how: DecidedBy,
    /// Seconds this object waited for a retraining classifier.
    pub waited_s: f64,
    /// What the classifier said of each crop looked at, and what the rule did then.
    pub trace: Vec<TraceStep>,
    /// The known classes most like the object (up to three, best first) with their mean
    /// probability over the crops used: for a new object, what it resembles.
    pub ranked: Vec<(String, f64)>,
}

/// One crop looked at while deciding.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TraceStep {
    /// Index into the track's crops.
    pub crop: usize,
    /// The most probable class for this crop and its normalised probability.
    pub class: String,
    pub probability: f64,
    pub confidence: f64,
    /// Entropy in units of ln(number of classes) (0–1).
    pub entropy: f64,
    /// What the rule did after this crop.
    pub action: Action,
}

/// How a known/new decision came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum DecidedBy {
    /// The track had no crop to judge (it is new).
    #[serde(rename = "no views")]
    NoViews,
    /// Fewer than two classes: no classifier yet, so the object is new.
    #[serde(rename = "first classes")]
    FirstClasses,
    /// The stop rule said known or new.
    #[serde(rename = "stop rule")]
    StopRule,
    /// The stop rule said new, but the crops are ones the library holds.
    #[serde(rename = "seen before")]
    SeenBefore,
    /// The stop rule said new, but the object duplicates a class (the cosine of added features).
    #[serde(rename = "duplicate check")]
    DuplicateCheck,
}

impl DecidedBy {
    /// The words the report and its exports show.
    pub fn as_str(self) -> &'static str {
        match self {
            DecidedBy::NoViews => "no views",
            DecidedBy::FirstClasses => "first classes",
            DecidedBy::StopRule => "stop rule",
            DecidedBy::SeenBefore => "seen before",
            DecidedBy::DuplicateCheck => "duplicate check",
        }
    }
}

impl std::fmt::Display for DecidedBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

struct Pending {
    handle: JoinHandle<Result<Classifier, SvmError>>,
    /// Objects decided when it started: it is taken up at object `started_at + ADOPT_AFTER`.
    started_at: u64,
}

/// Objects decided between the start of a background retraining and the object that takes it
/// up, waiting for it if it has not finished. The review's outcomes then do not depend on how
/// fast the machine is or how busy (taken up by the first object after it finished, the same
/// video gave other known/new decisions when training got faster). Eight objects is
/// `refresh_after`'s default, the changes between two full trainings.
pub const ADOPT_AFTER: u64 = 8;

/// How a decision came about, before the class is known.
struct Verdict {
    /// Mean probability of the top class, last confidence, last normalised entropy.
    summary: Option<(f64, f64, f64)>,
    used: usize,
    best_view: usize,
    how: DecidedBy,
    waited_s: f64,
    trace: Vec<TraceStep>,
    ranked: Vec<(String, f64)>,
}

impl Verdict {
    fn decision(self, class: String, is_new: bool) -> Decision {
        Decision {
            class,
            is_new,
            probability: self.summary.map(|s| s.0),
            confidence: self.summary.map(|s| s.1),
            entropy: self.summary.map(|s| s.2),
            crops_used: self.used,
            best_view: self.best_view,
            how: self.how,
            waited_s: self.waited_s,
            trace: self.trace,
            ranked: self.ranked,
        }
    }
}

/// An object's views, as the library stores them.
struct Lesson<'a> {
    video: &'a Path,
    track: &'a Track,
    views: &'a [usize],
    feats: &'a [Vec<f64>],
    added: &'a [Vec<f64>],
    key: &'a str,
}

/// The same crop: the appearance part of two feature vectors ([`FEATURES`], a function of the
/// crop's pixels) bit for bit. The box size after it is left out: a crop stored before sizes
/// were recorded has the middling [`UNRECORDED_BOX_SIZE`] in place of its own.
fn same_features(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.len() >= FEATURES && a[..FEATURES].iter().zip(&b[..FEATURES]).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn stored_crops(l: &Lesson) -> Vec<StoredCrop> {
    l.views
        .iter()
        .zip(l.feats)
        .map(|(&i, f)| {
            let c = &l.track.crops[i];
            StoredCrop {
                object_key: l.key.to_owned(),
                width: CROP_SIZE as u32,
                height: CROP_SIZE as u32,
                rgb: c.rgb.clone(),
                features: f.clone(),
                video: Some(l.video.display().to_string()),
                frame_index: Some(c.frame_index),
                time_s: Some(c.time_s),
                box_size: Some(c.box_size),
            }
        })
        .collect()
}

/// What decides when to stop looking and whether the object is known.
pub enum Policy {
    /// The learned stop rule.
    Drqn(StopRule),
    /// Baselines: a confidence/entropy threshold rule, a dense net on the first or last crop.
    Threshold(ThresholdRule),
    Dense(DenseBaseline, DenseAt),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DenseAt {
    First,
    Last,
}

/// The library in memory, its store, the current classifier and the one being trained.
pub struct Knowledge {
    store: Option<KnowledgeStore>,
    classes: Vec<LibClass>,
    /// Next number for an in-memory library's `unknown-NNNN` (a stored one numbers in SQL).
    next_unknown: u32,
    classifier: Option<Arc<Classifier>>,
    /// A retraining in progress, and whether another was asked for meanwhile.
    pending: Option<Pending>,
    dirty: bool,
    /// Changes to the library since the last full training started.
    changes: u32,
    policy: Policy,
    pub settings: KnowledgeSettings,
    /// Objects decided so far (a retraining is taken up a fixed number of objects after it
    /// started).
    decisions: u64,
    /// Held back in each background training (tests: a slow machine).
    #[cfg(test)]
    train_delay: std::time::Duration,
    /// Full trainings taken, classes added by fitting their model alone, and the seconds
    /// objects spent waiting for the classifier or adding a class.
    pub retrainings: u32,
    pub extensions: u32,
    pub retrain_seconds: f64,
}

/// Refuses a library whose crops are not the size crops are taken at, or whose features are
/// not finite numbers (a damaged or hand-edited file): what is read from it is computed on.
fn check_crops(path: &Path, classes: &[StoredClass]) -> Result<(), KnowledgeError> {
    let bad = |reason: String| KnowledgeError::Store(StoreError::Invalid { path: path.to_owned(), reason });
    for c in classes {
        for k in &c.crops {
            if (k.width as usize, k.height as usize) != (CROP_SIZE, CROP_SIZE) {
                return Err(bad(format!("class '{}': a crop is {}×{}, not {CROP_SIZE}×{CROP_SIZE}", c.name, k.width, k.height)));
            }
            if !k.features.iter().all(|v| v.is_finite()) || k.box_size.is_some_and(|b| !b.iter().all(|v| v.is_finite())) {
                return Err(bad(format!("class '{}': a crop's features are not finite numbers", c.name)));
            }
        }
    }
    Ok(())
}

fn group_of(key: &str) -> u64 {
    // FNV-1a: stable over runs (std's hasher is seeded per process).
    key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

impl Knowledge {
    /// Opens the library at `path` (created if missing); `None` keeps it in memory only.
    pub fn open(path: Option<&Path>, policy: Policy, settings: KnowledgeSettings) -> Result<Self, KnowledgeError> {
        let store = path.map(KnowledgeStore::open).transpose()?;
        let mut classes = Vec::new();
        if let Some(s) = &store {
            // Features of another version (or of the wrong length: a library written while
            // the version was set but the stored vectors were not) are computed again and
            // written back, so that the file never mixes two kinds.
            let mut stored = s.classes()?;
            check_crops(s.path(), &stored)?;
            let stale = s.meta("features_version")?.as_deref() != Some(FEATURES_VERSION)
                || stored.iter().flat_map(|c| &c.crops).any(|k| k.features.len() != OBJECT_FEATURES);
            if stale && stored.iter().any(|c| !c.crops.is_empty()) {
                s.recompute_features(|rgb, size| object_features(rgb, size.unwrap_or(UNRECORDED_BOX_SIZE)), FEATURES_VERSION)?;
                stored = s.classes()?;
                check_crops(s.path(), &stored)?;
            } else {
                s.set_meta("features_version", FEATURES_VERSION)?;
            }
            classes.extend(stored.into_iter().map(LibClass::from_stored));
        }
        let mut k = Knowledge {
            store,
            classes,
            next_unknown: 1,
            classifier: None,
            pending: None,
            dirty: false,
            changes: 0,
            policy,
            settings,
            decisions: 0,
            #[cfg(test)]
            train_delay: std::time::Duration::ZERO,
            retrainings: 0,
            extensions: 0,
            retrain_seconds: 0.0,
        };
        k.retrain();
        Ok(k)
    }

    /// Takes in what other reviews added to the library's file since it was opened here — new
    /// classes, and crops added to classes it knows, which is all a review adds — as if this
    /// review had added them: crops appended, new classes by the incremental step, the
    /// classifier retrained as after its own changes; no full reading and training of the
    /// whole library, which reopening costs. False (nothing changed here) when the file holds
    /// something else — a class gone, renamed or with fewer crops: an edit by hand; then open
    /// it again.
    pub fn absorb(&mut self) -> Result<bool, KnowledgeError> {
        self.settle()?;
        let Some(store) = &self.store else { return Ok(false) };
        let stored = store.classes()?;
        check_crops(store.path(), &stored)?;
        let same = stored.len() >= self.classes.len()
            && self
                .classes
                .iter()
                .zip(&stored)
                .all(|(mine, theirs)| mine.id == theirs.id && mine.name == theirs.name && theirs.crops.len() >= mine.features.len())
            && stored.iter().flat_map(|c| &c.crops).all(|k| k.features.len() == OBJECT_FEATURES);
        if !same {
            return Ok(false);
        }
        let known = self.classes.len();
        let mut grown = false;
        for (c, theirs) in self.classes.iter_mut().zip(&stored) {
            for k in &theirs.crops[c.features.len()..] {
                c.added.push(added_features(&k.rgb, &k.features));
                c.features.push(k.features.clone());
                c.groups.push(group_of(&k.object_key));
                grown = true;
            }
        }
        self.classes.extend(stored.into_iter().skip(known).map(LibClass::from_stored));
        if self.classes.len() > known {
            match self.classifier.clone() {
                Some(clf) if clf.classes.len() == known => {
                    let t = Instant::now();
                    self.classifier = Some(Arc::new(self.extended(&clf)?));
                    self.retrain_seconds += t.elapsed().as_secs_f64();
                    self.retrain();
                }
                _ => self.retrain(),
            }
        } else if grown {
            self.retrain();
        }
        Ok(true)
    }

    pub fn class_names(&self) -> Vec<String> {
        self.classes.iter().map(|c| c.name.clone()).collect()
    }

    pub fn path(&self) -> Option<&Path> {
        self.store.as_ref().map(|s| s.path())
    }

    /// Asks for the classifier to be retrained on the library as it is now (nothing with fewer
    /// than two classes). One retraining runs at a time, on its own thread; a request while one
    /// runs is remembered and started when it ends.
    fn retrain(&mut self) {
        if self.classes.len() < 2 {
            self.classifier = None;
            return;
        }
        // Between full trainings the classifier is extended class by class; a full one every
        // `refresh_after` changes (classes added, known objects' crops) keeps the cores for
        // the review.
        self.changes += 1;
        if self.classifier.is_some() && self.changes < self.settings.refresh_after {
            return;
        }
        if self.pending.is_some() {
            self.dirty = true;
        } else {
            self.start_retrain();
        }
    }

    /// The library's training samples: at most `crops_per_class` crops a class, evenly spread.
    fn samples(&self) -> Vec<Sample> {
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
        samples
    }

    fn start_retrain(&mut self) {
        let names = self.class_names();
        let samples = self.samples();
        let settings = self.settings.svm;
        self.dirty = false;
        self.changes = 0;
        #[cfg(test)]
        let delay = self.train_delay;
        let handle = std::thread::spawn(move || {
            #[cfg(test)]
            std::thread::sleep(delay);
            Classifier::train_weighted(&names, &samples, settings, &object_feature_weights())
        });
        self.pending = Some(Pending { handle, started_at: self.decisions });
    }

    /// Takes up the retraining when `wait` or when its object has come ([`ADOPT_AFTER`]),
    /// waiting for it to finish, and starts the next if asked.
    fn collect(&mut self, wait: bool) -> Result<(), KnowledgeError> {
        let Some(p) = self.pending.take() else {
            if self.dirty {
                self.start_retrain();
            }
            return Ok(());
        };
        if !wait && self.decisions < p.started_at + ADOPT_AFTER {
            self.pending = Some(p);
            return Ok(());
        }
        let mut clf = p.handle.join().map_err(|_| KnowledgeError::Panicked)??;
        // Classes added since it started get their models fitted alone, as when they were
        // added (the current classifier has them so). (Until 2026-12-17 such a training was
        // dropped; taken up eight objects on, nearly every one would be.)
        if clf.classes.len() < self.classes.len() {
            clf = self.extended(&clf)?;
        }
        if clf.classes.len() == self.classes.len() {
            self.classifier = Some(Arc::new(clf));
            self.retrainings += 1;
        }
        if self.dirty {
            self.start_retrain();
        }
        Ok(())
    }

    /// The classifier, and the seconds waited for it. An object waits when the library has a
    /// class the current classifier lacks (it must be able to say "known" of it); a retraining
    /// that only refines the classes (crops of known objects) finishes in the background while
    /// objects go on with the current one.
    fn classifier(&mut self) -> Result<(Option<Arc<Classifier>>, f64), KnowledgeError> {
        let t = Instant::now();
        loop {
            let behind = self.classes.len() >= 2 && self.classifier.as_ref().is_none_or(|c| c.classes.len() < self.classes.len());
            if (behind || self.settings.wait_for_refresh) && (self.pending.is_some() || self.dirty) {
                self.collect(true)?;
            } else {
                self.collect(false)?;
                break;
            }
        }
        let waited = t.elapsed().as_secs_f64();
        self.retrain_seconds += waited;
        Ok((self.classifier.clone(), waited))
    }

    /// Waits for every requested retraining (at the end of a review).
    pub fn settle(&mut self) -> Result<(), KnowledgeError> {
        while self.pending.is_some() || self.dirty {
            self.collect(true)?;
        }
        Ok(())
    }

    /// Decides whether the object of `track` (from `video`) is known or new, learning it if new.
    pub fn decide(&mut self, video: &Path, track: &Track) -> Result<Decision, KnowledgeError> {
        // Whole views first, in time order; cut views only when there is nothing else.
        let mut views: Vec<usize> = (0..track.crops.len()).filter(|&i| !track.crops[i].partial).collect();
        if views.is_empty() {
            views = (0..track.crops.len()).collect();
        }
        let feats: Vec<Vec<f64>> = views.iter().map(|&i| object_features(&track.crops[i].rgb, track.crops[i].box_size)).collect();
        let added: Vec<Vec<f64>> = views.iter().zip(&feats).map(|(&i, f)| added_features(&track.crops[i].rgb, f)).collect();
        let key = format!("{}#{}", video.display(), track.id);
        self.decisions += 1;
        let (clf, waited) = self.classifier()?;
        let lesson = Lesson { video, track, views: &views, feats: &feats, added: &added, key: &key };
        let middle = views.get(views.len() / 2).copied().unwrap_or(0);
        if feats.is_empty() {
            // A track without crops (none is made so; kept safe): nothing to judge or learn.
            return Ok(Verdict {
                summary: None,
                used: 0,
                best_view: 0,
                how: DecidedBy::NoViews,
                waited_s: waited,
                trace: Vec::new(),
                ranked: Vec::new(),
            }
            .decision(String::new(), false));
        }
        let Some(clf) = clf else {
            // Fewer than two classes: no classifier yet, so the object is a class of its own.
            return self.learn(
                lesson,
                Verdict {
                    summary: None,
                    used: views.len(),
                    best_view: middle,
                    how: DecidedBy::FirstClasses,
                    waited_s: waited,
                    trace: Vec::new(),
                    ranked: Vec::new(),
                },
            );
        };
        let mut judged: Vec<Judgement> = Vec::new();
        let mut states = Vec::new();
        let mut ep = match &self.policy {
            Policy::Drqn(rule) => Some(rule.begin()),
            _ => None,
        };
        let mut action = Action::New;
        for (i, x) in feats.iter().enumerate() {
            judged.push(clf.judge(x));
            states.push(state(&judged, i));
            let last = i + 1 == feats.len();
            action = match (&self.policy, ep.as_mut()) {
                (Policy::Drqn(rule), Some(ep)) => greedy(&rule.step(ep, &states[i])?, last),
                (Policy::Threshold(r), _) if i + 1 >= r.crops || last => {
                    let t = super::stop_rule::Trace { known: false, states: states.clone(), classifier: 0, object: 0 };
                    if r.decide(&t).0 {
                        Action::Known
                    } else {
                        Action::New
                    }
                }
                (Policy::Dense(net, at), _) => match at {
                    DenseAt::First => {
                        if net.is_known(&states[0])? {
                            Action::Known
                        } else {
                            Action::New
                        }
                    }
                    DenseAt::Last if last => {
                        if net.is_known(&states[i])? {
                            Action::Known
                        } else {
                            Action::New
                        }
                    }
                    DenseAt::Last => Action::Look,
                },
                _ => Action::Look,
            };
            if action != Action::Look {
                break;
            }
        }
        let used = judged.len();
        let trace: Vec<TraceStep> = judged
            .iter()
            .enumerate()
            .map(|(i, j)| TraceStep {
                crop: views[i],
                class: self.classes.get(j.class).map_or_else(String::new, |c| c.name.clone()),
                probability: j.probabilities[j.class],
                confidence: j.confidence,
                entropy: super::stop_rule::normalised_entropy(j),
                action: match (i + 1 == used, action) {
                    (false, _) => Action::Look,
                    (true, Action::Known) => Action::Known,
                    (true, _) => Action::New,
                },
            })
            .collect();
        let best = (0..used)
            .min_by(|&a, &b| judged[a].entropy.total_cmp(&judged[b].entropy).then(judged[b].confidence.total_cmp(&judged[a].confidence)))
            .unwrap_or(0);
        let best_view = views[best];
        let last = &judged[used - 1];
        // The class: the highest mean probability over the crops used.
        let mean: Vec<f64> = (0..clf.classes.len()).map(|k| judged.iter().map(|j| j.probabilities[k]).sum::<f64>() / used as f64).collect();
        let top = mean.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(k, _)| k).unwrap_or(0);
        let mut order: Vec<usize> = (0..mean.len()).collect();
        order.sort_by(|&a, &b| mean[b].total_cmp(&mean[a]));
        let ranked = order.iter().take(3).filter_map(|&k| self.classes.get(k).map(|c| (c.name.clone(), mean[k]))).collect();
        let verdict = Verdict {
            summary: Some((mean[top], last.confidence, super::stop_rule::normalised_entropy(last))),
            used,
            best_view,
            how: DecidedBy::StopRule,
            waited_s: waited,
            trace,
            ranked,
        };
        if action == Action::Known {
            // Classes are appended in order, so the classifier's index is the library's.
            return self.known(top, lesson, Verdict { how: DecidedBy::StopRule, ..verdict });
        }
        if let Some(i) = self.seen_before(&feats) {
            return self.known(i, lesson, Verdict { how: DecidedBy::SeenBefore, ..verdict });
        }
        if let Some(i) = self.duplicate_of(&added) {
            return self.known(i, lesson, Verdict { how: DecidedBy::DuplicateCheck, ..verdict });
        }
        self.learn(lesson, verdict)
    }

    /// The class that already holds at least half of these crops, feature for feature: the same
    /// footage reviewed again (an archive re-processed with its library) finds its own crops,
    /// which the classifier may not have been trained on (it takes at most
    /// `crops_per_class` a class) and, among overlapping classes, may doubt.
    fn seen_before(&self, feats: &[Vec<f64>]) -> Option<usize> {
        (0..self.classes.len())
            .map(|i| (i, self.held_by(i, feats).iter().filter(|&&h| h).count()))
            .filter(|&(_, n)| n > 0 && 2 * n >= feats.len())
            .max_by_key(|&(_, n)| n)
            .map(|(i, _)| i)
    }

    /// For each crop (by its features), whether class `i` holds it already.
    fn held_by(&self, i: usize, feats: &[Vec<f64>]) -> Vec<bool> {
        feats.iter().map(|f| self.classes[i].features.iter().any(|g| same_features(f, g))).collect()
    }

    fn known(&mut self, i: usize, lesson: Lesson, verdict: Verdict) -> Result<Decision, KnowledgeError> {
        // Crops the class holds already (the same footage seen again) are not stored twice.
        let fresh: Vec<bool> = self.held_by(i, lesson.feats).iter().map(|&h| !h).collect();
        if self.settings.learn_known && fresh.contains(&true) {
            let crops: Vec<StoredCrop> = stored_crops(&lesson).into_iter().zip(&fresh).filter(|(_, &f)| f).map(|(c, _)| c).collect();
            if let Some(s) = &self.store {
                s.add_object(self.classes[i].id, &crops)?;
            }
            let c = &mut self.classes[i];
            for ((f, a), _) in lesson.feats.iter().zip(lesson.added).zip(&fresh).filter(|(_, &f)| f) {
                c.features.push(f.clone());
                c.added.push(a.clone());
                c.groups.push(group_of(lesson.key));
            }
            self.retrain();
        } else if let Some(s) = &self.store {
            s.count_object(self.classes[i].id)?;
        }
        Ok(verdict.decision(self.classes[i].name.clone(), false))
    }

    fn learn(&mut self, lesson: Lesson, verdict: Verdict) -> Result<Decision, KnowledgeError> {
        let (id, name) = match &self.store {
            Some(s) => {
                let video = lesson.video.display().to_string();
                s.add_numbered_class(
                    "unknown",
                    &crate::timefmt::now_iso8601(),
                    Some(&video),
                    Some(lesson.track.first().time_s),
                    &stored_crops(&lesson),
                )?
            }
            None => loop {
                let n = format!("unknown-{:04}", self.next_unknown);
                self.next_unknown += 1;
                if !self.classes.iter().any(|c| c.name == n) {
                    break (self.classes.len() as i64 + 1, n);
                }
            },
        };
        let groups = vec![group_of(lesson.key); lesson.feats.len()];
        self.classes.push(LibClass { id, name: name.clone(), groups, features: lesson.feats.to_vec(), added: lesson.added.to_vec() });
        match self.classifier.clone() {
            // The incremental step: the new class's model alone, now (the next object can know
            // it), and a full training in the background.
            Some(clf) if clf.classes.len() + 1 == self.classes.len() => {
                let t = Instant::now();
                self.classifier = Some(Arc::new(self.extended(&clf)?));
                self.retrain_seconds += t.elapsed().as_secs_f64();
                self.retrain();
            }
            // The first classifier (two classes): a full training the next object waits for.
            _ => self.retrain(),
        }
        Ok(verdict.decision(name, true))
    }

    /// `clf` with a model for each library class it lacks (at least one), fitted alone against
    /// the library's samples of the classes before it: the incremental step.
    fn extended(&mut self, clf: &Classifier) -> Result<Classifier, KnowledgeError> {
        let samples = self.samples();
        let of = |k: usize| samples.iter().filter(|s| s.class <= k).cloned().collect::<Vec<Sample>>();
        let from = clf.classes.len();
        let mut out = clf.with_new_class(&self.classes[from].name, &of(from))?;
        for k in from + 1..self.classes.len() {
            out = out.with_new_class(&self.classes[k].name, &of(k))?;
        }
        self.extensions += (self.classes.len() - from) as u32;
        Ok(out)
    }

    /// The class whose mean added features, standardised over the library and the object,
    /// point the same way as the object's, if the cosine of the angle is at least
    /// `duplicate_cosine`. Standardising needs a spread of classes: below
    /// [`MIN_CLASSES_FOR_DUPLICATES`] there is no check.
    fn duplicate_of(&self, added: &[Vec<f64>]) -> Option<usize> {
        if self.classes.len() < MIN_CLASSES_FOR_DUPLICATES || added.is_empty() {
            return None;
        }
        let all: Vec<&Vec<f64>> = self.classes.iter().flat_map(|c| c.added.iter()).chain(added.iter()).collect();
        let dims = added[0].len();
        let n = all.len() as f64;
        let mean: Vec<f64> = (0..dims).map(|d| all.iter().map(|v| v[d]).sum::<f64>() / n).collect();
        let sd: Vec<f64> = (0..dims).map(|d| (all.iter().map(|v| (v[d] - mean[d]).powi(2)).sum::<f64>() / n).sqrt().max(1e-6)).collect();
        let centre = |vs: &[Vec<f64>]| -> Vec<f64> {
            (0..dims).map(|d| vs.iter().map(|v| (v[d] - mean[d]) / sd[d]).sum::<f64>() / vs.len() as f64).collect()
        };
        let o = centre(added);
        let cos = |a: &[f64], b: &[f64]| {
            let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            dot / (a.iter().map(|x| x * x).sum::<f64>().sqrt() * b.iter().map(|x| x * x).sum::<f64>().sqrt()).max(1e-12)
        };
        self.classes
            .iter()
            .enumerate()
            .map(|(i, c)| (i, cos(&o, &centre(&c.added))))
            .filter(|&(_, s)| s >= self.settings.duplicate_cosine)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::track::Crop;

    /// A track of `n` noisy crops drawn by `f`.
    fn track(id: u64, n: usize, seed: u64, f: impl Fn(usize, usize) -> [u8; 3]) -> Track {
        let mut rng = Rng::new(seed);
        let crops = (0..n)
            .map(|i| {
                let mut rgb = Vec::with_capacity(CROP_SIZE * CROP_SIZE * 3);
                for y in 0..CROP_SIZE {
                    for x in 0..CROP_SIZE {
                        for v in f(x, y) {
                            rgb.push((v as f64 + rng.range(-12.0, 12.0)).clamp(0.0, 255.0) as u8);
                        }
                    }
                }
                Crop { frame_index: i as u64 * 5, time_s: i as f64 * 0.2, rgb, partial: false, box_size: [0.1, 0.12] }
            })
            .collect();
        let b = crate::track::TrackBox { frame_index: 0, time_s: 0.0, x0: 0.0, y0: 0.0, x1: 10.0, y1: 10.0, score: 1.0 };
        Track { id, boxes: vec![b], crops }
    }

    const SEABED: [u8; 3] = [40, 110, 100];
    fn disc(x: usize, y: usize) -> [u8; 3] {
        if (x as f64 - 32.0).hypot(y as f64 - 32.0) < 18.0 {
            [200, 60, 50]
        } else {
            SEABED
        }
    }
    fn stripes(x: usize, y: usize) -> [u8; 3] {
        if (16..48).contains(&x) && (16..48).contains(&y) && (x / 4).is_multiple_of(2) {
            [120, 120, 120]
        } else {
            SEABED
        }
    }
    fn ring(x: usize, y: usize) -> [u8; 3] {
        let r = (x as f64 - 32.0).hypot(y as f64 - 32.0);
        if (10.0..20.0).contains(&r) {
            [230, 220, 90]
        } else {
            SEABED
        }
    }

    fn knowledge(path: Option<&Path>) -> Knowledge {
        Knowledge::open(path, Policy::Drqn(StopRule::shipped().unwrap()), KnowledgeSettings::default()).unwrap()
    }

    #[test]
    fn new_kinds_become_classes_that_the_next_inspection_knows() {
        let dir = tempfile::tempdir().unwrap();
        let kb = dir.path().join("kb.sqlite");
        let video = Path::new("dive.mp4");
        {
            let mut k = knowledge(Some(&kb));
            let a = k.decide(video, &track(1, 8, 1, disc)).unwrap();
            assert!(a.is_new && a.class == "unknown-0001" && a.how == DecidedBy::FirstClasses, "{a:?}");
            let b = k.decide(video, &track(2, 8, 2, stripes)).unwrap();
            assert!(b.is_new && b.class == "unknown-0002", "{b:?}");
            let c = k.decide(video, &track(3, 8, 3, ring)).unwrap();
            assert!(c.is_new, "a third kind is new: {c:?}");
            assert!(c.probability.is_some() && c.crops_used >= 1 && c.best_view < 8, "{c:?}");
            // Another individual of the first kind: known (by the rule or the duplicate check).
            let d = k.decide(video, &track(4, 8, 4, disc)).unwrap();
            assert!(!d.is_new && d.class == "unknown-0001", "{d:?}");
            k.settle().unwrap();
            assert!(k.retrainings >= 1);
        }
        // The known object taught its class: its crops are the class's too.
        let stored = KnowledgeStore::open(&kb).unwrap().classes().unwrap();
        assert_eq!((stored[0].objects, stored[0].crops.len()), (2, 16));
        let mut k = knowledge(Some(&kb));
        assert_eq!(k.class_names(), ["unknown-0001", "unknown-0002", "unknown-0003"]);
        let e = k.decide(video, &track(5, 8, 5, stripes)).unwrap();
        assert!(!e.is_new && e.class == "unknown-0002", "{e:?}");
        // Numbering goes on where it stopped.
        let f = k.decide(video, &track(6, 8, 6, |x, y| if x < 32 && y < 32 { [20, 20, 20] } else { [230, 230, 230] })).unwrap();
        if f.is_new {
            assert_eq!(f.class, "unknown-0004");
        }
    }

    /// A review's decisions do not depend on how fast background trainings finish: the same
    /// objects judged on a "fast machine" (trainings done before the next object comes) and a
    /// "slow" one (each training held back 150 ms, objects coming at once) meet the same
    /// classifiers and are decided the same.
    #[test]
    fn decisions_do_not_depend_on_how_fast_the_library_retrains() {
        let video = Path::new("dive.mp4");
        let kinds: [fn(usize, usize) -> [u8; 3]; 3] = [disc, stripes, ring];
        let tracks: Vec<Track> = (0..30u64).map(|i| track(i + 1, 6, 100 + i, kinds[(i % 3) as usize])).collect();
        let run = |delay_ms: u64, pause_ms: u64| {
            let mut k = knowledge(None);
            k.train_delay = std::time::Duration::from_millis(delay_ms);
            let mut out = Vec::new();
            for t in &tracks {
                let mut d = k.decide(video, t).unwrap();
                d.waited_s = 0.0;
                out.push((d, k.retrainings));
                std::thread::sleep(std::time::Duration::from_millis(pause_ms));
            }
            k.settle().unwrap();
            (out, k.retrainings)
        };
        let (fast, fast_total) = run(0, 40);
        let (slow, slow_total) = run(150, 0);
        assert!(fast_total >= 3, "the series takes several full trainings ({fast_total})");
        assert_eq!(fast_total, slow_total);
        for (i, (f, s)) in fast.iter().zip(&slow).enumerate() {
            assert_eq!(f, s, "object {i}");
        }
    }

    /// Two reviews on one library file (workers of an archive): what one adds, the other takes
    /// in without opening the file again, and then knows; an edit by hand makes it decline.
    #[test]
    fn a_library_takes_in_what_another_review_added_to_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let kb = dir.path().join("kb.sqlite");
        let video = Path::new("dive.mp4");
        let mut a = knowledge(Some(&kb));
        let mut b = knowledge(Some(&kb));
        assert!(a.decide(video, &track(1, 8, 1, disc)).unwrap().is_new);
        assert!(a.decide(video, &track(2, 8, 2, stripes)).unwrap().is_new);
        let known = a.decide(video, &track(3, 8, 3, disc)).unwrap();
        assert!(!known.is_new, "{known:?}");
        a.settle().unwrap();
        assert!(b.absorb().unwrap());
        assert_eq!(b.class_names(), a.class_names());
        assert_eq!(b.classes[0].features.len(), a.classes[0].features.len(), "the known object's crops too");
        let d = b.decide(video, &track(4, 8, 4, stripes)).unwrap();
        assert!(!d.is_new && d.class == "unknown-0002", "{d:?}");
        // A third kind learnt by b, taken in by a (by the incremental step).
        assert!(b.decide(video, &track(5, 8, 5, ring)).unwrap().is_new);
        b.settle().unwrap();
        assert!(a.absorb().unwrap());
        let e = a.decide(video, &track(6, 8, 6, ring)).unwrap();
        assert!(!e.is_new && e.class == "unknown-0003", "{e:?}");
        // Renamed by hand: declined, the library here unchanged.
        KnowledgeStore::open(&kb).unwrap().rename("unknown-0001", "crab").unwrap();
        assert!(!a.absorb().unwrap());
        assert_eq!(a.class_names()[0], "unknown-0001");
    }

    #[test]
    fn a_track_without_crops_is_recorded_and_teaches_nothing() {
        let mut k = knowledge(None);
        let mut t = track(1, 1, 1, disc);
        t.crops.clear();
        let d = k.decide(Path::new("dive.mp4"), &t).unwrap();
        assert_eq!((d.how, d.crops_used, d.is_new), (DecidedBy::NoViews, 0, false));
        assert!(k.class_names().is_empty());
    }

    /// The same footage reviewed again with its library (an archive re-processed): every object
    /// is known, as the class it became, and the library gains no class and no crop.
    #[test]
    fn footage_reviewed_again_finds_its_own_objects_known() {
        let dir = tempfile::tempdir().unwrap();
        let kb = dir.path().join("kb.sqlite");
        let video = Path::new("dive.mp4");
        // Look-alike seabed patches: the classifier cannot tell them apart with confidence.
        let patch = |shade: u8| {
            move |x: usize, y: usize| if (x / 8 + y / 8).is_multiple_of(2) { [40 + shade, 110, 100] } else { [44 + shade, 108, 102] }
        };
        let tracks: Vec<Track> = (0..6).map(|i| track(i + 1, 6, 40 + i, patch(i as u8))).collect();
        let first: Vec<String> = {
            let mut k = knowledge(Some(&kb));
            let d: Vec<String> = tracks.iter().map(|t| k.decide(video, t).unwrap().class).collect();
            k.settle().unwrap();
            d
        };
        let before = KnowledgeStore::open(&kb).unwrap().classes().unwrap();
        let mut k = knowledge(Some(&kb));
        for (t, class) in tracks.iter().zip(&first) {
            let d = k.decide(video, t).unwrap();
            assert!(!d.is_new && &d.class == class, "{d:?} (first: {class})");
        }
        k.settle().unwrap();
        let after = KnowledgeStore::open(&kb).unwrap().classes().unwrap();
        assert_eq!(before.len(), after.len());
        assert_eq!(before.iter().map(|c| c.crops.len()).sum::<usize>(), after.iter().map(|c| c.crops.len()).sum::<usize>());
    }

    /// An archive reviewed again with a library written before box sizes were recorded
    /// (features version 3: 71 numbers a crop, no size) finds its objects known as the crops
    /// it already holds ("seen before"). Comparing whole vectors, the stored crops' middling
    /// size made them differ from the same crops seen again with their own, so only the
    /// classifier could still call them known. (The sample reviewed with a d7ebba6 build and
    /// again with this one, `--model models/default.safetensors`: 9 of 9 known either way.)
    #[test]
    fn crops_stored_before_box_sizes_are_still_the_same_crops() {
        let dir = tempfile::tempdir().unwrap();
        let kb = dir.path().join("kb.sqlite");
        let shapes = [disc as fn(usize, usize) -> [u8; 3], stripes, ring];
        {
            let store = KnowledgeStore::open(&kb).unwrap();
            for (i, f) in shapes.into_iter().enumerate() {
                let t = track(i as u64 + 1, 6, i as u64, f);
                let crops: Vec<StoredCrop> = t
                    .crops
                    .iter()
                    .map(|c| StoredCrop {
                        object_key: format!("old.mp4#{i}"),
                        width: CROP_SIZE as u32,
                        height: CROP_SIZE as u32,
                        rgb: c.rgb.clone(),
                        features: features(&c.rgb),
                        video: None,
                        frame_index: None,
                        time_s: None,
                        box_size: None,
                    })
                    .collect();
                store.add_numbered_class("unknown", "2026-01-01T00:00:00Z", None, None, &crops).unwrap();
            }
            store.set_meta("features_version", "3").unwrap();
        }
        let mut k = knowledge(Some(&kb));
        let names: Vec<String> = KnowledgeStore::open(&kb).unwrap().classes().unwrap().into_iter().map(|c| c.name).collect();
        for (i, f) in shapes.into_iter().enumerate() {
            // The same crops again (same seed), their boxes now with a size of their own.
            let d = k.decide(Path::new("old.mp4"), &track(i as u64 + 1, 6, i as u64, f)).unwrap();
            assert!(!d.is_new, "object {i}: {d:?}");
            assert_eq!((d.class.as_str(), d.how), (names[i].as_str(), DecidedBy::SeenBefore), "object {i}");
        }
    }

    /// A library written with other features (version 1: 167 numbers a crop) is brought to this
    /// version on open — its stored vectors too, so that the next open does not find the
    /// version set and the old vectors left (which made the SVM panic on mismatched lengths) —
    /// and so is one already in that broken state.
    #[test]
    fn a_library_with_features_of_another_version_is_brought_up_to_date() {
        let dir = tempfile::tempdir().unwrap();
        let kb = dir.path().join("kb.sqlite");
        let video = Path::new("dive.mp4");
        for broken_version in ["1", FEATURES_VERSION] {
            let _ = std::fs::remove_file(&kb);
            {
                let store = KnowledgeStore::open(&kb).unwrap();
                for (i, f) in [disc as fn(usize, usize) -> [u8; 3], stripes, ring].into_iter().enumerate() {
                    let t = track(i as u64 + 1, 4, i as u64, f);
                    let crops: Vec<StoredCrop> = t
                        .crops
                        .iter()
                        .map(|c| StoredCrop {
                            object_key: format!("old#{i}"),
                            width: CROP_SIZE as u32,
                            height: CROP_SIZE as u32,
                            rgb: c.rgb.clone(),
                            features: vec![0.5; 167],
                            video: None,
                            frame_index: None,
                            time_s: None,
                            box_size: None,
                        })
                        .collect();
                    store.add_numbered_class("unknown", "2026-01-01T00:00:00Z", None, None, &crops).unwrap();
                }
                store.set_meta("features_version", broken_version).unwrap();
            }
            for _ in 0..2 {
                let mut k = knowledge(Some(&kb));
                let d = k.decide(video, &track(9, 6, 9, disc)).unwrap();
                assert!(!d.class.is_empty(), "{d:?}");
                k.settle().unwrap();
            }
            let store = KnowledgeStore::open(&kb).unwrap();
            assert_eq!(store.meta("features_version").unwrap().as_deref(), Some(FEATURES_VERSION));
            for c in store.classes().unwrap() {
                for k in &c.crops {
                    // Crops stored before box sizes were recorded get the middling size.
                    assert_eq!(
                        k.features,
                        object_features(&k.rgb, k.box_size.unwrap_or(UNRECORDED_BOX_SIZE)),
                        "class {} (written as version {broken_version})",
                        c.name
                    );
                }
            }
        }
    }
}
