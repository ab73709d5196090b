//! The learned stop rule (the thesis's DRQN, Table 4.5): LSTM(32) → Dense(16) → Dense(3) over
//! the per-crop states [confidence, Δconfidence, entropy, Δentropy, image number], giving the Q
//! value of each action: 0 look at another crop, 1 new object, 2 known object.
//!
//! Trained by deep recurrent Q-learning on [`Trace`]s: ε-greedy episodes (the first ones all
//! random), a replay memory of whole sequences, a target network. Stopping ends an episode with
//! +1 if right and −1 if wrong; looking again earns the per-step reward. The crop sequence does
//! not depend on the action, so every state the agent saw also tells what stopping there would
//! have earned: each replayed step updates both stop actions, and "look again" wherever the
//! next state was seen.

use crate::rng::seed_vars;
use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, IndexOp, Tensor, D};
use candle_nn::rnn::{LSTMConfig, LSTMState, LSTM, RNN};
use candle_nn::{linear, AdamW, Linear, Module, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use serde::Serialize;

use super::svm::{Classifier, Judgement};
use crate::rng::Rng;

/// Inputs of the rule per crop: [confidence, Δconfidence, entropy, Δentropy, image number].
pub const STATE_DIM: usize = 5;

/// The state of step `i` (0-based) from the judgements of crops 0..=i.
pub fn state(judgements: &[Judgement], i: usize) -> [f32; STATE_DIM] {
    let j = &judgements[i];
    let (conf, ent) = (j.confidence, normalised_entropy(j));
    let (dc, de) = if i == 0 {
        (0.0, 0.0)
    } else {
        let p = &judgements[i - 1];
        (conf - p.confidence, ent - normalised_entropy(p))
    };
    [conf as f32, dc as f32, ent as f32, de as f32, (i + 1) as f32 / 10.0]
}

/// Entropy in units of ln(classes), so that it reads the same whatever the library's size
/// (0: sure of one class, 1: no idea).
pub fn normalised_entropy(j: &Judgement) -> f64 {
    let k = j.probabilities.len().max(2) as f64;
    j.entropy / k.ln()
}

/// One episode: the states of an object's crops under one classifier and the right answer.
#[derive(Clone, Debug, Serialize)]
pub struct Trace {
    pub known: bool,
    pub states: Vec<[f32; STATE_DIM]>,
    /// Which classifier of the run judged it, and the object.
    pub classifier: usize,
    pub object: u64,
}

impl Trace {
    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// Traces of `objects` judged by `clf`; `known(class)` says whether a class is in it.
pub fn trace_of(clf: &Classifier, features: &[Vec<f64>], known: bool, classifier: usize, object: u64) -> Trace {
    let judgements: Vec<Judgement> = features.iter().map(|x| clf.judge(x)).collect();
    Trace { known, states: (0..judgements.len()).map(|i| state(&judgements, i)).collect(), classifier, object }
}

/// What the rule does after a crop: its network's three outputs are the Q values of these, in
/// this order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// Look at another crop.
    Look,
    /// Stop: the object is of a kind not in the library.
    New,
    /// Stop: the object is of a known kind.
    Known,
}

impl Action {
    /// In the order of the network's outputs.
    pub const ALL: [Action; 3] = [Action::Look, Action::New, Action::Known];

    /// The network output that is this action's Q value.
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Action::Look => "look",
            Action::New => "new",
            Action::Known => "known",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StopRuleError {
    #[error("stop rule model: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
    #[error("no traces to train on")]
    NoTraces,
}

/// The network.
pub struct StopRule {
    lstm: LSTM,
    fc1: Linear,
    fc2: Linear,
    device: Device,
}

/// Hidden state while an object's crops come in one at a time.
#[derive(Clone)]
pub struct Episode {
    state: Option<LSTMState>,
    pub steps: usize,
}

impl StopRule {
    pub fn new(vb: VarBuilder) -> candle_core::Result<Self> {
        let device = vb.device().clone();
        Ok(StopRule {
            lstm: candle_nn::rnn::lstm(STATE_DIM, 32, LSTMConfig::default(), vb.pp("lstm"))?,
            fc1: linear(32, 16, vb.pp("fc1"))?,
            fc2: linear(16, 3, vb.pp("fc2"))?,
            device,
        })
    }

    /// Q values for every step of a batch of sequences, (batch, steps, features) → (batch, steps, 3).
    pub fn q_seq(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let states = self.lstm.seq(x)?;
        let h = self.lstm.states_to_tensor(&states)?;
        self.head(&h)
    }

    fn head(&self, h: &Tensor) -> candle_core::Result<Tensor> {
        self.fc2.forward(&self.fc1.forward(h)?.relu()?)
    }

    pub fn begin(&self) -> Episode {
        Episode { state: None, steps: 0 }
    }

    /// Q values after one more crop's state.
    pub fn step(&self, ep: &mut Episode, s: &[f32; STATE_DIM]) -> candle_core::Result<[f32; 3]> {
        let x = Tensor::from_slice(s, (1, STATE_DIM), &self.device)?;
        let prev = match &ep.state {
            Some(st) => st.clone(),
            None => self.lstm.zero_state(1)?,
        };
        let next = self.lstm.step(&x, &prev)?;
        let q = self.head(next.h())?.squeeze(0)?.to_vec1::<f32>()?;
        ep.state = Some(next);
        ep.steps += 1;
        Ok([q[0], q[1], q[2]])
    }

    /// Loads weights written by [`train`].
    pub fn load(path: &Path) -> Result<Self, StopRuleError> {
        let file = |reason: String| StopRuleError::File { path: path.display().to_string(), reason };
        let bytes = std::fs::read(path).map_err(|e| file(e.to_string()))?;
        let tensors =
            candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| file(format!("not a safetensors file ({e})")))?;
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
        StopRule::new(vb).map_err(|e| file(format!("not stop-rule weights ({e})")))
    }

    /// The weights in the repository, trained by the command in `models/README.md`.
    pub fn shipped() -> Result<Self, StopRuleError> {
        let tensors = candle_core::safetensors::load_buffer(SHIPPED_STOP_RULE, &Device::Cpu)?;
        Ok(StopRule::new(VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu))?)
    }
}

/// The shipped weights (`models/stop-rule.safetensors`), built into the binary.
pub static SHIPPED_STOP_RULE: &[u8] = include_bytes!("../../models/stop-rule.safetensors");

/// The action a greedy rule takes given Q values; at the last crop it must stop.
pub fn greedy(q: &[f32; 3], last: bool) -> Action {
    let mut best = if last { Action::New } else { Action::Look };
    for a in Action::ALL {
        if (a != Action::Look || !last) && q[a.index()] > q[best.index()] {
            best = a;
        }
    }
    best
}

/// Training settings (the thesis's: gamma 0.99, step reward 0, 1200 episodes of which 200 random).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DrqnSettings {
    pub gamma: f32,
    pub step_reward: f32,
    pub episodes: usize,
    pub random_episodes: usize,
    /// Sequences per replayed batch, and batches per episode.
    pub batch: usize,
    pub updates_per_episode: usize,
    /// Episodes between copies of the online network to the target network.
    pub target_every: usize,
    pub lr: f64,
    /// Exploration after the random episodes falls linearly from 1 to this.
    pub final_epsilon: f64,
    pub seed: u64,
}

impl Default for DrqnSettings {
    fn default() -> Self {
        DrqnSettings {
            gamma: 0.99,
            step_reward: 0.0,
            episodes: 1200,
            random_episodes: 200,
            batch: 32,
            updates_per_episode: 4,
            target_every: 25,
            lr: 1e-3,
            final_epsilon: 0.05,
            seed: 1,
        }
    }
}

/// What training did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    pub settings: DrqnSettings,
    pub episodes: usize,
    pub updates: usize,
    pub seconds: f64,
    /// Mean reward of the last 200 episodes.
    pub final_mean_reward: f64,
}

fn batch_tensor(traces: &[&Trace], device: &Device) -> candle_core::Result<(Tensor, usize)> {
    let t = traces.iter().map(|t| t.len()).max().unwrap_or(1);
    let mut x = vec![0f32; traces.len() * t * STATE_DIM];
    for (b, tr) in traces.iter().enumerate() {
        for (i, s) in tr.states.iter().enumerate() {
            x[(b * t + i) * STATE_DIM..(b * t + i + 1) * STATE_DIM].copy_from_slice(s);
        }
    }
    Ok((Tensor::from_vec(x, (traces.len(), t, STATE_DIM), device)?, t))
}

/// Trains a rule on `traces` (one episode each, cycling if there are fewer than episodes).
pub fn train(traces: &[Trace], s: &DrqnSettings) -> Result<(StopRule, VarMap, TrainReport), StopRuleError> {
    if traces.is_empty() {
        return Err(StopRuleError::NoTraces);
    }
    let started = std::time::Instant::now();
    let device = Device::Cpu;
    let online_vars = VarMap::new();
    let online = StopRule::new(VarBuilder::from_varmap(&online_vars, DType::F32, &device))?;
    // Seeded (until 2026-12-17 candle's unseeded initialisation: the seed drove only the
    // episodes, so a training could not be repeated).
    seed_vars(&online_vars, s.seed)?;
    let target_vars = VarMap::new();
    let target = StopRule::new(VarBuilder::from_varmap(&target_vars, DType::F32, &device))?;
    copy_vars(&online_vars, &target_vars)?;
    let mut opt = AdamW::new(online_vars.all_vars(), ParamsAdamW { lr: s.lr, weight_decay: 0.0, ..ParamsAdamW::default() })?;
    let mut rng = Rng::new(s.seed);
    let mut order: Vec<usize> = (0..traces.len()).collect();
    // Replay: (trace, states seen).
    let mut replay: Vec<(usize, usize)> = Vec::new();
    let mut rewards = Vec::new();
    let mut updates = 0;
    for e in 0..s.episodes {
        if e % traces.len() == 0 {
            rng.shuffle(&mut order);
        }
        let tr = &traces[order[e % traces.len()]];
        let epsilon = if e < s.random_episodes {
            1.0
        } else {
            let span = (s.episodes - s.random_episodes).max(1) as f64 * 0.6;
            (1.0 - (e - s.random_episodes) as f64 / span).max(s.final_epsilon)
        };
        let mut ep = online.begin();
        let mut seen = 0;
        let mut reward = 0.0;
        for (i, st) in tr.states.iter().enumerate() {
            let last = i + 1 == tr.len();
            let q = online.step(&mut ep, st)?;
            seen = i + 1;
            let a = if rng.chance(epsilon) { Action::ALL[if last { 1 + rng.below(2) } else { rng.below(3) }] } else { greedy(&q, last) };
            if a == Action::Look {
                reward += s.step_reward as f64;
                continue;
            }
            reward += if (a == Action::Known) == tr.known { 1.0 } else { -1.0 };
            break;
        }
        rewards.push(reward);
        replay.push((order[e % traces.len()], seen));
        if replay.len() >= s.batch {
            for _ in 0..s.updates_per_episode {
                let picks: Vec<(usize, usize)> = (0..s.batch).map(|_| replay[rng.below(replay.len())]).collect();
                update(&online, &target, &mut opt, traces, &picks, s, &device)?;
                updates += 1;
            }
        }
        if (e + 1) % s.target_every == 0 {
            copy_vars(&online_vars, &target_vars)?;
        }
    }
    let tail = &rewards[rewards.len().saturating_sub(200)..];
    let report = TrainReport {
        settings: *s,
        episodes: s.episodes,
        updates,
        seconds: started.elapsed().as_secs_f64(),
        final_mean_reward: tail.iter().sum::<f64>() / tail.len().max(1) as f64,
    };
    Ok((online, online_vars, report))
}

fn copy_vars(from: &VarMap, to: &VarMap) -> candle_core::Result<()> {
    let src = from.data().lock().expect("varmap lock");
    let dst = to.data().lock().expect("varmap lock");
    for (name, v) in src.iter() {
        if let Some(d) = dst.get(name) {
            d.set(v.as_tensor())?;
        }
    }
    Ok(())
}

fn update(
    online: &StopRule,
    target: &StopRule,
    opt: &mut AdamW,
    traces: &[Trace],
    picks: &[(usize, usize)],
    s: &DrqnSettings,
    device: &Device,
) -> candle_core::Result<()> {
    let batch: Vec<&Trace> = picks.iter().map(|&(i, _)| &traces[i]).collect();
    let (x, t) = batch_tensor(&batch, device)?;
    let q = online.q_seq(&x)?; // (B, T, 3)
    let qt = target.q_seq(&x)?.detach().max(D::Minus1)?.to_vec2::<f32>()?; // (B, T)
    let b = batch.len();
    let mut y = vec![0f32; b * t * 3];
    let mut m = vec![0f32; b * t * 3];
    for (k, (&(_, seen), tr)) in picks.iter().zip(&batch).enumerate() {
        let (r_new, r_known) = if tr.known { (-1.0, 1.0) } else { (1.0, -1.0) };
        for i in 0..seen {
            let o = (k * t + i) * 3;
            let (new, known, look) = (o + Action::New.index(), o + Action::Known.index(), o + Action::Look.index());
            y[new] = r_new;
            y[known] = r_known;
            m[new] = 1.0;
            m[known] = 1.0;
            if i + 1 < seen {
                y[look] = s.step_reward + s.gamma * qt[k][i + 1];
                m[look] = 1.0;
            }
        }
    }
    let y = Tensor::from_vec(y, (b, t, 3), device)?;
    let m = Tensor::from_vec(m, (b, t, 3), device)?;
    let n = m.sum_all()?;
    let loss = (((q - y)?.sqr()? * &m)?.sum_all()? / n)?;
    opt.backward_step(&loss)
}

/// Saves a trained rule's weights with its settings in the metadata.
pub fn save(vars: &VarMap, report: &TrainReport, path: &Path) -> Result<(), StopRuleError> {
    let data = vars.data().lock().expect("varmap lock");
    let tensors: HashMap<String, Tensor> = data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    let meta: HashMap<String, String> =
        [("vip-review".to_string(), "stop-rule".to_string()), ("training".to_string(), serde_json::to_string(report).unwrap_or_default())]
            .into();
    let file = |reason: String| StopRuleError::File { path: path.display().to_string(), reason };
    let views: Vec<(String, Tensor)> = tensors.into_iter().collect();
    safetensors::serialize_to_file(views.iter().map(|(k, t)| (k.clone(), TensorView(t))), Some(meta), path).map_err(|e| file(e.to_string()))
}

struct TensorView<'a>(&'a Tensor);

impl safetensors::View for TensorView<'_> {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        self.0.dims()
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        let v: Vec<f32> = self.0.flatten_all().and_then(|t| t.to_vec1()).unwrap_or_default();
        std::borrow::Cow::Owned(v.iter().flat_map(|f| f.to_le_bytes()).collect())
    }
    fn data_len(&self) -> usize {
        self.0.elem_count() * 4
    }
}

/// A rule's decisions on test traces.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub episodes: usize,
    pub correct: usize,
    pub crops_used: usize,
    /// Accuracy on known and on new objects.
    pub known_accuracy: f64,
    pub new_accuracy: f64,
}

impl Outcome {
    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.episodes.max(1) as f64
    }
    pub fn mean_crops(&self) -> f64 {
        self.crops_used as f64 / self.episodes.max(1) as f64
    }
    pub fn ci95(&self) -> f64 {
        ci95(self.correct, self.episodes)
    }
}

/// Half-width of the 95 % normal-approximation confidence interval of `correct` of `n`.
pub fn ci95(correct: usize, n: usize) -> f64 {
    let p = correct as f64 / n.max(1) as f64;
    1.96 * (p * (1.0 - p) / n.max(1) as f64).sqrt()
}

/// Scores a decision function: for each trace, (is-known decision, crops used).
pub fn outcome(traces: &[Trace], mut decide: impl FnMut(&Trace) -> (bool, usize)) -> Outcome {
    let (mut correct, mut crops, mut kc, mut kn, mut nc, mut nn) = (0, 0, 0, 0, 0, 0);
    for t in traces {
        let (known, used) = decide(t);
        let right = known == t.known;
        correct += right as usize;
        crops += used;
        if t.known {
            kn += 1;
            kc += right as usize;
        } else {
            nn += 1;
            nc += right as usize;
        }
    }
    Outcome {
        episodes: traces.len(),
        correct,
        crops_used: crops,
        known_accuracy: kc as f64 / kn.max(1) as f64,
        new_accuracy: nc as f64 / nn.max(1) as f64,
    }
}

/// A rule's greedy decision on one trace.
pub fn decide(rule: &StopRule, t: &Trace) -> candle_core::Result<(bool, usize)> {
    let mut ep = rule.begin();
    for (i, s) in t.states.iter().enumerate() {
        let last = i + 1 == t.len();
        let q = rule.step(&mut ep, s)?;
        match greedy(&q, last) {
            Action::Look => continue,
            a => return Ok((a == Action::Known, i + 1)),
        }
    }
    Ok((false, t.len()))
}

/// The thesis's baseline (Table 4.4): Dense(32) → Dense(16) → Dense(2) on one crop's state,
/// trained as a known/new classifier.
pub struct DenseBaseline {
    fc1: Linear,
    fc2: Linear,
    fc3: Linear,
}

impl DenseBaseline {
    fn new(vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(DenseBaseline {
            fc1: linear(STATE_DIM, 32, vb.pp("fc1"))?,
            fc2: linear(32, 16, vb.pp("fc2"))?,
            fc3: linear(16, 2, vb.pp("fc3"))?,
        })
    }
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.fc3.forward(&self.fc2.forward(&self.fc1.forward(x)?.relu()?)?.relu()?)
    }

    /// Trains on the state at `pick(trace)` of each trace: 300 epochs of full-batch Adam from
    /// a seeded initialisation, so that the same evaluation run twice gives the same baseline.
    pub fn train(traces: &[Trace], pick: impl Fn(&Trace) -> usize) -> candle_core::Result<Self> {
        let device = Device::Cpu;
        let vars = VarMap::new();
        let net = DenseBaseline::new(VarBuilder::from_varmap(&vars, DType::F32, &device))?;
        seed_vars(&vars, BASELINE_SEED)?;
        let x: Vec<f32> = traces.iter().flat_map(|t| t.states[pick(t)]).collect();
        let y: Vec<u32> = traces.iter().map(|t| t.known as u32).collect();
        let x = Tensor::from_vec(x, (traces.len(), STATE_DIM), &device)?;
        let y = Tensor::from_vec(y, traces.len(), &device)?;
        let mut opt = AdamW::new(vars.all_vars(), ParamsAdamW { lr: 1e-2, weight_decay: 0.0, ..ParamsAdamW::default() })?;
        for _ in 0..300 {
            let loss = candle_nn::loss::cross_entropy(&net.forward(&x)?, &y)?;
            opt.backward_step(&loss)?;
        }
        Ok(net)
    }

    pub fn is_known(&self, s: &[f32; STATE_DIM]) -> candle_core::Result<bool> {
        let x = Tensor::from_slice(s, (1, STATE_DIM), &Device::Cpu)?;
        let o = self.forward(&x)?.i(0)?.to_vec1::<f32>()?;
        Ok(o[1] > o[0])
    }
}

/// The dense baselines' initial weights come from this seed.
const BASELINE_SEED: u64 = 17;

/// A hand rule: after `crops` crops (or all, if fewer), known when the mean confidence is above
/// `confidence` and the mean normalised entropy below `entropy`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ThresholdRule {
    pub crops: usize,
    pub confidence: f32,
    pub entropy: f32,
}

impl ThresholdRule {
    pub fn decide(&self, t: &Trace) -> (bool, usize) {
        let n = self.crops.min(t.len());
        let (c, e) = t.states[..n].iter().fold((0.0, 0.0), |(c, e), s| (c + s[0], e + s[2]));
        ((c / n as f32) > self.confidence && (e / n as f32) < self.entropy, n)
    }

    /// The best rule on `traces` over crops 1…`max_crops` and a grid of thresholds.
    pub fn tune(traces: &[Trace], max_crops: usize) -> ThresholdRule {
        let mut best = (0usize, ThresholdRule { crops: 1, confidence: 0.0, entropy: 1.0 });
        for crops in 1..=max_crops {
            for ci in 0..=40 {
                let confidence = -2.0 + ci as f32 * 0.1;
                for ei in 0..=20 {
                    let entropy = 0.05 * ei as f32 + 0.001;
                    let r = ThresholdRule { crops, confidence, entropy };
                    let right = traces.iter().filter(|t| r.decide(t).0 == t.known).count();
                    if right > best.0 {
                        best = (right, r);
                    }
                }
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known objects show confidence rising from −0.5 to 1.5 over their crops, new ones stay at
    /// −0.5; the first crop alone cannot tell them apart.
    fn toy(n: usize, seed: u64) -> Vec<Trace> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|i| {
                let known = i % 2 == 0;
                let states = (0..8)
                    .map(|k| {
                        let c = if known { -0.5 + 0.4 * k as f32 } else { -0.5 } + rng.range(-0.1, 0.1) as f32;
                        [c, 0.0, 0.5, 0.0, (k + 1) as f32 / 10.0]
                    })
                    .collect();
                Trace { known, states, classifier: 0, object: i as u64 }
            })
            .collect()
    }

    #[test]
    fn greedy_never_looks_past_the_last_crop() {
        assert_eq!(greedy(&[5.0, 0.1, 0.2], false), Action::Look);
        assert_eq!(greedy(&[5.0, 0.1, 0.2], true), Action::Known);
        assert_eq!(greedy(&[5.0, 0.3, 0.2], true), Action::New);
    }

    #[test]
    fn the_rule_learns_to_look_until_the_evidence_separates() {
        let train_set = toy(200, 1);
        let test_set = toy(100, 2);
        let s = DrqnSettings { episodes: 600, random_episodes: 100, ..DrqnSettings::default() };
        let (rule, _, report) = train(&train_set, &s).unwrap();
        let o = outcome(&test_set, |t| decide(&rule, t).unwrap());
        assert!(o.accuracy() > 0.9, "{o:?} {report:?}");
        assert!(o.mean_crops() > 1.5, "it must look past the first crop: {o:?}");
        // The first crop alone is a coin toss.
        let first = DenseBaseline::train(&train_set, |_| 0).unwrap();
        let f = outcome(&test_set, |t| (first.is_known(&t.states[0]).unwrap(), 1));
        assert!(f.accuracy() < 0.7, "{f:?}");
    }

    /// A dense baseline trained twice on the same traces is the same net (the evaluation
    /// tables' baseline rows are reproducible), and its weights start in candle's spread.
    #[test]
    fn dense_baselines_trained_twice_are_the_same_net() {
        let traces = toy(120, 4);
        let (a, b) = (DenseBaseline::train(&traces, |t| t.len() - 1).unwrap(), DenseBaseline::train(&traces, |t| t.len() - 1).unwrap());
        let weights = |n: &DenseBaseline| n.fc1.weight().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(weights(&a), weights(&b));
        for t in &traces {
            let s = t.states.last().unwrap();
            assert_eq!(
                a.forward(&Tensor::from_slice(s, (1, STATE_DIM), &Device::Cpu).unwrap()).unwrap().to_vec2::<f32>().unwrap(),
                b.forward(&Tensor::from_slice(s, (1, STATE_DIM), &Device::Cpu).unwrap()).unwrap().to_vec2::<f32>().unwrap()
            );
        }
        let vars = VarMap::new();
        let _ = DenseBaseline::new(VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu)).unwrap();
        seed_vars(&vars, 1).unwrap();
        let data = vars.data().lock().unwrap();
        let w = data["fc1.weight"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let bound = (6.0f32 / STATE_DIM as f32).sqrt();
        assert!(w.iter().all(|v| v.abs() <= bound) && w.iter().any(|v| v.abs() > bound / 2.0));
        let bias = data["fc3.bias"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(bias.iter().all(|v| v.abs() <= 0.25), "fc3 takes 16 inputs: ±1/4 ({bias:?})");
    }

    /// Training the stop rule twice with one seed gives the same rule; another seed another.
    #[test]
    fn a_stop_rule_trained_twice_with_one_seed_is_the_same_rule() {
        let traces = toy(40, 5);
        let s = DrqnSettings { episodes: 60, random_episodes: 10, ..DrqnSettings::default() };
        let outputs = |s: &DrqnSettings| {
            let (rule, _, _) = train(&traces, s).unwrap();
            let mut ep = rule.begin();
            traces[0].states.iter().map(|st| rule.step(&mut ep, st).unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(outputs(&s), outputs(&s));
        assert_ne!(outputs(&s), outputs(&DrqnSettings { seed: s.seed + 1, ..s }));
    }

    #[test]
    fn weights_round_trip_through_safetensors() {
        let (rule, vars, report) =
            train(&toy(40, 3), &DrqnSettings { episodes: 40, random_episodes: 10, ..DrqnSettings::default() }).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.safetensors");
        save(&vars, &report, &p).unwrap();
        let back = StopRule::load(&p).unwrap();
        let s = [0.3, 0.1, 0.4, -0.1, 0.2];
        let (a, b) = (rule.step(&mut rule.begin(), &s).unwrap(), back.step(&mut back.begin(), &s).unwrap());
        assert_eq!(a, b);
        assert!(StopRule::load(&dir.path().join("missing")).is_err());
    }
}
