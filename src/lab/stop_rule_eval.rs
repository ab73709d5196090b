//! `vip-review train-stop-rule` and `eval-stop-rule`: episodes from synth dives, DRQN variants
//! against the thesis's baselines (Table 5.6 on our data).

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;

use super::classifier_eval::{CropSet, EvalError};
use super::episodes::{EnvError, Environment, Role};
use crate::judge::stop_rule::Trace;
use crate::judge::stop_rule::{self, decide, outcome, DenseBaseline, DrqnSettings, Outcome, StopRule, StopRuleError, ThresholdRule};
use crate::judge::svm::SvmSettings;

#[derive(Debug, thiserror::Error)]
pub enum StopEvalError {
    #[error(transparent)]
    Crops(#[from] EvalError),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Rule(#[from] StopRuleError),
    #[error("stop rule: {0}")]
    Candle(#[from] candle_core::Error),
}

/// How many episodes to draw.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct EpisodePlan {
    /// Random classifiers, and objects judged by each.
    pub classifiers: usize,
    pub per_classifier: usize,
    /// The share of episodes whose object's kind the classifier holds (0.5: half and half).
    pub known_share: f64,
    pub seed: u64,
}

/// Training and test episodes of some dives.
pub struct Episodes {
    pub classes: usize,
    pub objects: usize,
    pub train: Vec<Trace>,
    pub test: Vec<Trace>,
    pub seconds: f64,
}

impl Episodes {
    /// Crops at `fps` (at most `max_crops` an object), training episodes by `train` and test
    /// episodes by `test` (other classifiers, other objects). With `individuals: Some(n)`, the
    /// thesis's setting: `n` objects drawn at random are the classes, each object's crops dealt
    /// to three sequences of it (one trains the random classifiers, one the rule's episodes,
    /// one the test episodes), so that a known object is one its classifier has seen.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        dirs: &[PathBuf],
        fps: f64,
        max_crops: usize,
        svm: SvmSettings,
        train: EpisodePlan,
        test: Option<EpisodePlan>,
        individuals: Option<usize>,
    ) -> Result<Self, StopEvalError> {
        let started = Instant::now();
        let mut set = CropSet::collect(dirs, fps, max_crops)?;
        if let Some(n) = individuals {
            set = set.individuals(3).0.with_classes(n, train.seed);
        }
        let env = Environment::new(&set, svm)?;
        let tr = env.traces(Role::Train, train.classifiers, train.per_classifier, train.known_share, train.seed)?;
        let te = match test {
            Some(p) => env.traces(Role::Test, p.classifiers, p.per_classifier, p.known_share, p.seed)?,
            None => Vec::new(),
        };
        Ok(Episodes {
            classes: set.classes.len(),
            objects: env.objects.len(),
            train: tr,
            test: te,
            seconds: started.elapsed().as_secs_f64(),
        })
    }
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub name: String,
    pub outcome: Outcome,
    pub train_seconds: f64,
}

/// The variants the table trains: (gamma, step reward).
pub const VARIANTS: &[(f32, f32)] = &[(0.0, 0.0), (0.99, -0.1), (0.99, -0.05), (0.99, -0.01), (0.99, 0.0), (1.0, 0.0)];

/// Trains every DRQN variant and baseline on `ep.train`, scores them on `ep.test`; `extra`
/// (e.g. the shipped rule) is scored as it is. `repeats` trainings per variant (seeds 1…),
/// test episodes pooled over them.
pub fn table(
    ep: &Episodes,
    base: &DrqnSettings,
    repeats: usize,
    variants: &[(f32, f32)],
    extra: &[(String, &StopRule)],
    mut progress: impl FnMut(&str),
) -> Result<Vec<Row>, StopEvalError> {
    let mut rows = Vec::new();
    let max_len = ep.train.iter().map(|t| t.len()).max().unwrap_or(1);
    let timed = |name: String, f: &mut dyn FnMut() -> Result<Outcome, StopEvalError>| -> Result<Row, StopEvalError> {
        let t = Instant::now();
        let outcome = f()?;
        Ok(Row { name, outcome, train_seconds: t.elapsed().as_secs_f64() })
    };
    progress("baseline: dense net on the first crop");
    rows.push(timed("baseline: first crop".into(), &mut || {
        let outs: Result<Vec<Outcome>, StopEvalError> = (0..repeats)
            .map(|_| {
                let net = DenseBaseline::train(&ep.train, |_| 0)?;
                Ok(outcome(&ep.test, |t| (net.is_known(&t.states[0]).unwrap_or(false), 1)))
            })
            .collect();
        Ok(pool(&outs?))
    })?);
    progress("baseline: dense net on the last crop");
    rows.push(timed("baseline: last crop".into(), &mut || {
        let outs: Result<Vec<Outcome>, StopEvalError> = (0..repeats)
            .map(|_| {
                let net = DenseBaseline::train(&ep.train, |t| t.len() - 1)?;
                Ok(outcome(&ep.test, |t| (net.is_known(&t.states[t.len() - 1]).unwrap_or(false), t.len())))
            })
            .collect();
        Ok(pool(&outs?))
    })?);
    for limit in [5, max_len] {
        progress(&format!("baseline: threshold rule (≤ {limit} crops)"));
        let rule = ThresholdRule::tune(&ep.train, limit);
        rows.push(timed(
            format!("threshold rule: {} crops, conf > {:.1}, entropy < {:.2}", rule.crops, rule.confidence, rule.entropy),
            &mut || Ok(outcome(&ep.test, |t| rule.decide(t))),
        )?);
    }
    for &(gamma, step_reward) in variants {
        let name = format!("DRQN gamma {gamma}, step reward {step_reward}");
        progress(&name);
        rows.push(timed(name, &mut || {
            let outs: Result<Vec<Outcome>, StopEvalError> = (0..repeats)
                .map(|r| {
                    let s = DrqnSettings { gamma, step_reward, seed: base.seed + r as u64, ..*base };
                    let (rule, _, _) = stop_rule::train(&ep.train, &s)?;
                    Ok(outcome(&ep.test, |t| decide(&rule, t).unwrap_or((false, t.len()))))
                })
                .collect();
            Ok(pool(&outs?))
        })?);
    }
    for (name, rule) in extra {
        rows.push(Row {
            name: name.clone(),
            outcome: outcome(&ep.test, |t| decide(rule, t).unwrap_or((false, t.len()))),
            train_seconds: 0.0,
        });
    }
    Ok(rows)
}

/// Outcomes of repeated trainings on the same test episodes, pooled.
fn pool(outs: &[Outcome]) -> Outcome {
    let n = outs.len().max(1) as f64;
    Outcome {
        episodes: outs.iter().map(|o| o.episodes).sum(),
        correct: outs.iter().map(|o| o.correct).sum(),
        crops_used: outs.iter().map(|o| o.crops_used).sum(),
        known_accuracy: outs.iter().map(|o| o.known_accuracy).sum::<f64>() / n,
        new_accuracy: outs.iter().map(|o| o.new_accuracy).sum::<f64>() / n,
    }
}
