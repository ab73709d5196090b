//! The stop rule's training environment (the thesis's §3.1.4.1): an episode is the crop
//! sequence of one object judged by one randomly drawn classifier, trained on a random subset
//! of classes that holds the object's class (a known object) or not (a new one), so that the
//! rule learns to read the classifier's answers, not one classifier.
//!
//! Objects of each class are dealt in key order to three roles: objects the random classifiers
//! are trained on, objects whose sequences train the rule, and objects whose sequences test
//! it. A known episode's object is therefore never one its classifier was trained on, as in a
//! real inspection (another individual of a class seen before).

use rayon::prelude::*;
use serde::Serialize;

use super::classifier_eval::CropSet;
use crate::judge::features::{object_feature_weights, object_features};
use crate::judge::stop_rule::{trace_of, Trace};
use crate::judge::svm::{Classifier, Sample, SvmError, SvmSettings};
use crate::rng::Rng;

/// One object's crops as feature vectors, in the order the camera saw them.
#[derive(Clone, Debug)]
pub struct ObjectSequence {
    pub key: u64,
    pub class: usize,
    pub features: Vec<Vec<f64>>,
}

/// Which part of the data an object serves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Role {
    /// Trains the random classifiers.
    Classifier,
    /// Its sequences train the stop rule.
    Train,
    /// Its sequences test the stop rule.
    Test,
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("the environment needs objects of at least 3 classes with 3 objects each; got {0}")]
    TooFewClasses(usize),
    #[error(transparent)]
    Svm(#[from] SvmError),
}

/// The environment's data: sequences and their roles.
pub struct Environment {
    pub classes: Vec<String>,
    pub objects: Vec<ObjectSequence>,
    pub roles: Vec<Role>,
    pub settings: SvmSettings,
    /// Crops per object used to train a random classifier (evenly spread).
    pub classifier_crops: usize,
}

impl Environment {
    /// Feature sequences of a crop set (objects with at least two crops), roles dealt per class
    /// in key order: classifier, train, test, classifier, train, test, …
    pub fn new(set: &CropSet, settings: SvmSettings) -> Result<Self, EnvError> {
        let mut objects: Vec<ObjectSequence> = set
            .objects
            .par_iter()
            .filter(|o| o.crops.len() >= 2)
            .map(|o| ObjectSequence {
                key: o.key,
                class: o.class,
                features: o.crops.iter().zip(&o.sizes).map(|(c, &size)| object_features(c, size)).collect(),
            })
            .collect();
        objects.sort_by_key(|o| (o.class, o.key));
        let mut roles = Vec::with_capacity(objects.len());
        let mut seen = vec![0usize; set.classes.len()];
        for o in &objects {
            roles.push([Role::Classifier, Role::Train, Role::Test][seen[o.class] % 3]);
            seen[o.class] += 1;
        }
        let usable = seen.iter().filter(|&&n| n >= 3).count();
        if usable < 3 {
            return Err(EnvError::TooFewClasses(usable));
        }
        Ok(Environment { classes: set.classes.clone(), objects, roles, settings, classifier_crops: 8 })
    }

    fn usable_classes(&self) -> Vec<usize> {
        (0..self.classes.len()).filter(|&c| self.roles.iter().zip(&self.objects).filter(|(_, o)| o.class == c).count() >= 3).collect()
    }

    /// A classifier trained on a random subset of 2 … n−1 classes (the classifier role's
    /// objects), and that subset.
    pub fn random_classifier(&self, rng: &mut Rng) -> Result<(Classifier, Vec<usize>), EnvError> {
        let mut pool = self.usable_classes();
        rng.shuffle(&mut pool);
        let k = 2 + rng.below(pool.len() - 2);
        pool.truncate(k);
        pool.sort_unstable();
        let mut samples = Vec::new();
        for (o, role) in self.objects.iter().zip(&self.roles) {
            let Some(c) = pool.iter().position(|&p| p == o.class) else { continue };
            if *role != Role::Classifier {
                continue;
            }
            let n = o.features.len();
            let take = n.min(self.classifier_crops);
            for i in 0..take {
                samples.push(Sample { x: o.features[i * n / take].clone(), class: c, group: o.key });
            }
        }
        let names: Vec<String> = pool.iter().map(|&c| self.classes[c].clone()).collect();
        Ok((Classifier::train_weighted(&names, &samples, self.settings, &object_feature_weights())?, pool))
    }

    /// `classifiers` random classifiers, each judging `per_classifier` objects of `role`, the
    /// share `known_share` of them known and the rest new (as far as the role's objects allow;
    /// 0.5 alternates, known first), in a shuffled order.
    pub fn traces(
        &self,
        role: Role,
        classifiers: usize,
        per_classifier: usize,
        known_share: f64,
        seed: u64,
    ) -> Result<Vec<Trace>, EnvError> {
        let mut rng = Rng::new(seed);
        let plans: Vec<(u64, u64)> = (0..classifiers).map(|i| (rng.next_u64(), i as u64)).collect();
        let per: Result<Vec<Vec<Trace>>, EnvError> = plans
            .into_par_iter()
            .map(|(s, ci)| {
                let mut rng = Rng::new(s);
                let (clf, known) = self.random_classifier(&mut rng)?;
                let candidates: Vec<&ObjectSequence> =
                    self.objects.iter().zip(&self.roles).filter(|(_, r)| **r == role).map(|(o, _)| o).collect();
                let (kn, nw): (Vec<&ObjectSequence>, Vec<&ObjectSequence>) = candidates.into_iter().partition(|o| known.contains(&o.class));
                let mut out = Vec::with_capacity(per_classifier);
                for i in 0..per_classifier {
                    // Known when the running count of known objects due steps up here.
                    let due_known = ((i + 1) as f64 * known_share).ceil() > (i as f64 * known_share).ceil();
                    let from = if (due_known && !kn.is_empty()) || nw.is_empty() { &kn } else { &nw };
                    if from.is_empty() {
                        break;
                    }
                    let o = from[rng.below(from.len())];
                    out.push(trace_of(&clf, &o.features, known.contains(&o.class), ci as usize, o.key));
                }
                Ok(out)
            })
            .collect();
        let mut all: Vec<Trace> = per?.into_iter().flatten().collect();
        rng.shuffle(&mut all);
        Ok(all)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::judge::stop_rule::state;
    use crate::judge::svm::Judgement;
    use crate::lab::classifier_eval::ObjectCrops;
    use crate::track::CROP_SIZE;

    fn judgement(p: &[f64], confidence: f64) -> Judgement {
        let entropy = -p.iter().filter(|&&v| v > 0.0).map(|v| v * v.ln()).sum::<f64>();
        Judgement { class: 0, probabilities: p.to_vec(), entropy, confidence }
    }

    #[test]
    fn states_carry_the_changes_since_the_previous_crop() {
        let js = vec![judgement(&[0.5, 0.5], 0.2), judgement(&[0.9, 0.1], 1.5)];
        let s0 = state(&js, 0);
        assert_eq!([s0[1], s0[3]], [0.0, 0.0]);
        assert!((s0[2] - 1.0).abs() < 1e-6, "uniform over two classes is entropy 1: {s0:?}");
        let s1 = state(&js, 1);
        assert!((s1[0] - 1.5).abs() < 1e-6 && (s1[1] - 1.3).abs() < 1e-6);
        assert!(s1[3] < 0.0 && (s1[4] - 0.2).abs() < 1e-6, "{s1:?}");
    }

    /// Four kinds of discs (one colour each), three individuals a kind: one per role.
    fn crop_set() -> CropSet {
        let colours = [[200u8, 60, 50], [60, 200, 80], [70, 80, 210], [220, 210, 60]];
        let mut rng = Rng::new(7);
        let mut objects = Vec::new();
        for (class, col) in colours.iter().enumerate() {
            for individual in 0..3u64 {
                let crops = (0..4)
                    .map(|_| {
                        let r = 14.0 + 6.0 * rng.f64();
                        let mut v = Vec::with_capacity(CROP_SIZE * CROP_SIZE * 3);
                        for y in 0..CROP_SIZE {
                            for x in 0..CROP_SIZE {
                                let inside = (x as f64 - 32.0).hypot(y as f64 - 32.0) < r;
                                let p = if inside { *col } else { [90, 110, 100] };
                                v.extend(p.map(|c| c.saturating_add(rng.below(12) as u8)));
                            }
                        }
                        v
                    })
                    .collect();
                objects.push(ObjectCrops {
                    key: class as u64 * 100 + individual,
                    class,
                    crops,
                    times: vec![(0, 0.0); 4],
                    sizes: vec![[0.1, 0.1]; 4],
                });
            }
        }
        CropSet { classes: ["red", "green", "blue", "yellow"].map(String::from).to_vec(), objects }
    }

    /// `train-stop-rule --known-share`: the share of known episodes is the one asked for (and
    /// 0.5 still alternates, as every earlier rule was trained).
    #[test]
    fn episodes_hold_the_asked_share_of_known_objects() {
        let env = Environment::new(&crop_set(), SvmSettings::default()).unwrap();
        for (share, known) in [(0.5, 8), (0.75, 12), (1.0, 16)] {
            let traces = env.traces(Role::Train, 2, 8, share, 3).unwrap();
            assert_eq!(traces.len(), 16);
            assert_eq!(traces.iter().filter(|t| t.known).count(), known, "share {share}");
        }
    }
}
