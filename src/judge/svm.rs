//! One-vs-rest RBF SVM over crop features (linfa-svm is binary; one model per class, fitted in
//! parallel), with Platt probabilities calibrated on held-out samples, the entropy of the
//! normalised probabilities and the confidence (the top class's decision value, the signed
//! distance to its hyperplane in the kernel space), as the thesis's stop rule needs them.
//!
//! Parameters follow scikit-learn's convention (`gamma` in exp(−gamma·|x − y|²)); linfa's
//! Gaussian kernel takes eps = 1/gamma.

use linfa::composing::platt_scaling::{platt_newton_method, platt_predict, PlattParams};
use linfa::prelude::*;
use linfa_kernel::{Kernel, KernelInner, KernelMethod};
use linfa_svm::{SolverParams, Svm};
use ndarray::{Array1, Array2, ArrayView1};
use std::sync::Arc;

use rayon::prelude::*;
use serde::Serialize;

/// The SVM's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SvmSettings {
    pub c: f64,
    pub gamma: f64,
}

impl Default for SvmSettings {
    /// C = 1, gamma = 0.01: chosen by `vip-lab eval-classifier --grid` (3-fold cross-validation
    /// over the training objects); the grid is flat around it and the thesis's C = 10,
    /// gamma = 0.001 does as well (docs/method/judge.md).
    fn default() -> Self {
        SvmSettings { c: 1.0, gamma: 0.01 }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SvmError {
    #[error("a classifier needs samples of at least two classes, got {0}")]
    TooFewClasses(usize),
    #[error("class {0} has no samples")]
    EmptyClass(String),
    #[error("training the SVM of class {class}: {reason}")]
    Fit { class: String, reason: String },
    #[error("samples of {0} and of {1} features cannot train one classifier")]
    MixedLengths(usize, usize),
    #[error("{1} feature weights for samples of {0} features")]
    WeightLengths(usize, usize),
}

/// A labelled sample: features and class index.
#[derive(Clone, Debug)]
pub struct Sample {
    pub x: Vec<f64>,
    pub class: usize,
    /// Samples of one group (the crops of one object) stay on one side of a held-out split.
    pub group: u64,
}

struct Binary {
    /// Support vectors (rows of the classifier's [`Pool`]) and their weights, as linfa-svm
    /// fitted them: the decision value is Σ coef·K(sv, x) − rho.
    sv: Vec<u32>,
    coef: Vec<f64>,
    rho: f64,
    /// Platt's sigmoid: P(class | x) = 1 / (1 + exp(a·f + b)).
    a: f64,
    b: f64,
}

/// The support vectors of all of a classifier's models, each row once: one-vs-rest models are
/// fitted on nearly the same samples, so most rows are support vectors of many of them (each
/// linfa model kept its own copy). A crop's kernel values against the pool are computed once
/// and every model sums its own.
#[derive(Clone, Debug, Default)]
struct Pool {
    dims: usize,
    rows: Vec<f64>,
    /// Rows by a hash of their bits.
    index: std::collections::HashMap<u64, Vec<u32>>,
}

impl Pool {
    fn len(&self) -> usize {
        self.rows.len().checked_div(self.dims).unwrap_or(0)
    }

    fn row(&self, r: u32) -> &[f64] {
        &self.rows[r as usize * self.dims..(r as usize + 1) * self.dims]
    }

    /// The row's index, added when it is not there yet.
    fn intern(&mut self, row: &[f64]) -> u32 {
        self.dims = row.len();
        let h = row.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| (h ^ v.to_bits()).wrapping_mul(0x100_0000_01b3));
        if let Some(found) = self.index.get(&h).and_then(|c| c.iter().copied().find(|&r| self.row(r) == row)) {
            return found;
        }
        let r = self.len() as u32;
        self.rows.extend_from_slice(row);
        self.index.entry(h).or_default().push(r);
        r
    }
}

/// A fitted model before its support vectors join a pool: linfa's model and the samples it was
/// fitted on. (Pooled once all models are fitted: small allocations made between the parallel
/// fits' n² kernel matrices kept the allocator from reusing their memory.)
struct Fitted {
    svm: Svm<f64, f64>,
    idx: Vec<usize>,
    a: f64,
    b: f64,
}

impl Fitted {
    fn pooled(self, z: &[Vec<f64>], pool: &mut Pool) -> Binary {
        let (sv, coef) = support_of(&self.svm, &self.idx);
        Binary { sv: sv.iter().map(|&i| pool.intern(&z[i])).collect(), coef, rho: self.svm.rho, a: self.a, b: self.b }
    }
}

/// What the classifier says of one crop.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Judgement {
    /// Most probable class.
    pub class: usize,
    /// Platt probability of each class, normalised to sum to 1.
    pub probabilities: Vec<f64>,
    /// Entropy (nats) of the normalised probabilities.
    pub entropy: f64,
    /// Decision value of the top class's model (distance to its hyperplane).
    pub confidence: f64,
}

/// One-vs-rest RBF SVM.
pub struct Classifier {
    pub classes: Vec<String>,
    pub settings: SvmSettings,
    mean: Vec<f64>,
    sd: Vec<f64>,
    pool: Arc<Pool>,
    models: Vec<Arc<Binary>>,
}

impl Classifier {
    /// Trains on `samples` (class indices into `classes`): a fifth of the groups of each class
    /// is held out to calibrate Platt's sigmoids (on training decision values they come out
    /// overconfident), then the SVMs are refitted on everything.
    pub fn train(classes: &[String], samples: &[Sample], settings: SvmSettings) -> Result<Self, SvmError> {
        Self::train_weighted(classes, samples, settings, &[])
    }

    /// [`Classifier::train`] with each feature's standardised value multiplied by its weight
    /// (`weights` empty: all 1), so that some features count more in the kernel's distance.
    pub fn train_weighted(classes: &[String], samples: &[Sample], settings: SvmSettings, weights: &[f64]) -> Result<Self, SvmError> {
        if classes.len() < 2 {
            return Err(SvmError::TooFewClasses(classes.len()));
        }
        for (i, c) in classes.iter().enumerate() {
            if !samples.iter().any(|s| s.class == i) {
                return Err(SvmError::EmptyClass(c.clone()));
            }
        }
        let dims = samples[0].x.len();
        if let Some(s) = samples.iter().find(|s| s.x.len() != dims) {
            return Err(SvmError::MixedLengths(dims, s.x.len()));
        }
        if !weights.is_empty() && weights.len() != dims {
            return Err(SvmError::WeightLengths(dims, weights.len()));
        }
        let n = samples.len() as f64;
        let mut mean = vec![0.0; dims];
        let mut sd = vec![0.0; dims];
        for s in samples {
            for (m, v) in mean.iter_mut().zip(&s.x) {
                *m += v / n;
            }
        }
        for s in samples {
            for ((d, v), m) in sd.iter_mut().zip(&s.x).zip(&mean) {
                *d += (v - m).powi(2) / n;
            }
        }
        for (i, d) in sd.iter_mut().enumerate() {
            *d = d.sqrt().max(1e-6) / weights.get(i).copied().unwrap_or(1.0);
        }
        let z: Vec<Vec<f64>> = samples.iter().map(|s| standardise(&s.x, &mean, &sd)).collect();
        let held = held_out(classes.len(), samples);
        // Every class's model is fitted (twice) on nearly the same samples: their kernel
        // matrix is computed once.
        let gram = Gram::shared(&z, settings.gamma);
        let fitted: Result<Vec<Fitted>, SvmError> =
            (0..classes.len()).into_par_iter().map(|k| fit_class(&gram, samples, &held, k, &classes[k], settings)).collect();
        drop(gram);
        let mut pool = Pool::default();
        let models = fitted?.into_iter().map(|f| Arc::new(f.pooled(&z, &mut pool))).collect();
        Ok(Classifier { classes: classes.to_vec(), settings, mean, sd, pool: Arc::new(pool), models })
    }

    /// This classifier with one class more (the last index of `samples`' classes): only the new
    /// class's model is fitted (against every sample), the others are kept as they are and the
    /// standardisation stays. The incremental step between two full trainings: the kept models
    /// have not seen the new class among their negatives.
    pub fn with_new_class(&self, name: &str, samples: &[Sample]) -> Result<Classifier, SvmError> {
        let k = self.classes.len();
        if !samples.iter().any(|s| s.class == k) {
            return Err(SvmError::EmptyClass(name.to_string()));
        }
        if let Some(s) = samples.iter().find(|s| s.x.len() != self.mean.len()) {
            return Err(SvmError::MixedLengths(self.mean.len(), s.x.len()));
        }
        let z: Vec<Vec<f64>> = samples.iter().map(|s| standardise(&s.x, &self.mean, &self.sd)).collect();
        let held = held_out(k + 1, samples);
        let fitted = fit_class(&Gram::direct(&z, self.settings.gamma), samples, &held, k, name, self.settings)?;
        let mut pool = (*self.pool).clone();
        let model = fitted.pooled(&z, &mut pool);
        let mut classes = self.classes.clone();
        classes.push(name.to_string());
        let mut models = self.models.clone();
        models.push(Arc::new(model));
        Ok(Classifier { classes, settings: self.settings, mean: self.mean.clone(), sd: self.sd.clone(), pool: Arc::new(pool), models })
    }

    /// Probabilities, entropy and confidence for one feature vector.
    pub fn judge(&self, x: &[f64]) -> Judgement {
        self.judgement(self.judge_decisions(x))
    }

    /// Each class model's raw decision value for one feature vector.
    pub fn judge_decisions(&self, x: &[f64]) -> Vec<f64> {
        let z = standardise(x, &self.mean, &self.sd);
        // Against each pooled row once.
        let eps = 1.0 / self.settings.gamma;
        let kernel: Vec<f64> = (0..self.pool.len() as u32).map(|r| gaussian(self.pool.row(r), &z, eps)).collect();
        self.models.iter().map(|m| m.sv.iter().zip(&m.coef).map(|(&r, a)| kernel[r as usize] * *a).sum::<f64>() - m.rho).collect()
    }

    fn judgement(&self, decisions: Vec<f64>) -> Judgement {
        let raw: Vec<f64> = self.models.iter().zip(&decisions).map(|(m, &f)| *platt_predict(f, m.a, m.b) as f64).collect();
        let sum: f64 = raw.iter().sum::<f64>().max(1e-12);
        let probabilities: Vec<f64> = raw.iter().map(|p| p / sum).collect();
        let entropy = -probabilities.iter().filter(|&&p| p > 0.0).map(|p| p * p.ln()).sum::<f64>();
        let class = probabilities.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).unwrap_or(0);
        Judgement { class, confidence: decisions[class], probabilities, entropy }
    }

    /// Support vectors over all the class models (a size measure; rows shared by several
    /// models count once for each).
    pub fn support_vectors(&self) -> usize {
        self.models.iter().map(|m| m.sv.len()).sum()
    }

    /// Distinct support vectors (the rows a crop's kernel values are computed against).
    pub fn pooled_rows(&self) -> usize {
        self.pool.len()
    }
}

/// Held out for calibration: every fifth group of each class (by group id), for classes with
/// at least three groups (the last of classes with three or four).
fn held_out(classes: usize, samples: &[Sample]) -> Vec<bool> {
    let mut by_class: Vec<Vec<u64>> = vec![Vec::new(); classes];
    for s in samples {
        by_class[s.class].push(s.group);
    }
    for g in &mut by_class {
        g.sort_unstable();
        g.dedup();
    }
    samples
        .iter()
        .map(|s| {
            let groups = &by_class[s.class];
            groups.len() >= 3
                && groups.binary_search(&s.group).is_ok_and(|rank| rank % 5 == 4 || (groups.len() < 5 && rank == groups.len() - 1))
        })
        .collect()
}

/// Class `k`'s model: Platt's sigmoid from held-out decision values when both labels are
/// there (else from the training values), the SVM refitted on everything.
fn fit_class(gram: &Gram, samples: &[Sample], held: &[bool], k: usize, name: &str, settings: SvmSettings) -> Result<Fitted, SvmError> {
    let fit =
        |idx: &[usize]| fit_binary(gram, samples, idx, k, settings).map_err(|reason| SvmError::Fit { class: name.to_string(), reason });
    let fitted = |(svm, idx): (Svm<f64, f64>, Vec<usize>), (a, b): (f64, f64)| -> Result<Fitted, SvmError> {
        if svm.alpha.len() != idx.len() {
            return Err(SvmError::Fit {
                class: name.to_string(),
                reason: format!("{} weights for {} samples", svm.alpha.len(), idx.len()),
            });
        }
        Ok(Fitted { svm, idx, a, b })
    };
    let train: Vec<usize> = (0..samples.len()).filter(|&i| !held[i]).collect();
    let cal: Vec<usize> = (0..samples.len()).filter(|&i| held[i]).collect();
    let has_both = |idx: &[usize]| idx.iter().any(|&i| samples[i].class == k) && idx.iter().any(|&i| samples[i].class != k);
    let all: Vec<usize> = (0..samples.len()).collect();
    if has_both(&cal) && has_both(&train) {
        // Calibrated on held-out objects, then refitted on everything.
        let (a, b) = platt(gram, &fit(&train)?, samples, &cal, k);
        fitted(fit(&all)?, (a, b))
    } else {
        // Nothing held out to calibrate on (a class of one object): one fit serves both (it
        // was fitted twice on the same samples).
        let one = fit(&all)?;
        let ab = platt(gram, &one, samples, &all, k);
        fitted(one, ab)
    }
}

fn standardise(x: &[f64], mean: &[f64], sd: &[f64]) -> Vec<f64> {
    x.iter().zip(mean).zip(sd).map(|((v, m), s)| (v - m) / s).collect()
}

/// The Gaussian kernel exactly as linfa-kernel computes it: exp(−|a − b|² / eps), eps = 1/gamma,
/// the squared differences summed in order (so that a model fitted on these values is the one
/// linfa-svm's own `fit` gives, bit for bit; a test checks it).
fn gaussian(a: &[f64], b: &[f64], eps: f64) -> f64 {
    let d = a.iter().zip(b).map(|(x, y)| (*x - *y) * (*x - *y)).sum::<f64>();
    (-d / eps).exp()
}

/// Kernel values between a training's samples (standardised, `z`). linfa-svm's `fit` computes
/// the n × n matrix from the records on every call, so a one-vs-rest training of N classes
/// computed the same matrix 2N times (a calibration fit and a final fit a class): half of a
/// 10-minute review's CPU on object-rich footage went there (`perf record`). A full training
/// computes it once ([`Gram::shared`]) and each fit takes its rows; one model alone (a class
/// added incrementally) computes its own ([`Gram::direct`]).
struct Gram<'a> {
    z: &'a [Vec<f64>],
    eps: f64,
    /// The upper triangle, row by row, when computed once for all.
    shared: Option<Vec<f64>>,
}

/// Samples a training shares one kernel matrix for, at most (its upper triangle, n²/2 f64: 2048
/// rows take 16 MiB; a larger library's models are each fitted on a thinned set of their own,
/// see [`MAX_NEGATIVES`], and compute their own matrices as linfa did).
pub const SHARED_GRAM_MAX: usize = 2048;

impl<'a> Gram<'a> {
    fn direct(z: &'a [Vec<f64>], gamma: f64) -> Self {
        Gram { z, eps: 1.0 / gamma, shared: None }
    }

    fn shared(z: &'a [Vec<f64>], gamma: f64) -> Self {
        let mut g = Gram::direct(z, gamma);
        let n = z.len();
        if n <= SHARED_GRAM_MAX {
            // Row i holds columns i..n (the matrix is symmetric bit for bit).
            let mut k = vec![0.0; n * (n + 1) / 2];
            let mut rows: Vec<(usize, &mut [f64])> = Vec::with_capacity(n);
            let mut rest = k.as_mut_slice();
            for i in 0..n {
                let (row, tail) = rest.split_at_mut(n - i);
                rows.push((i, row));
                rest = tail;
            }
            rows.into_par_iter().for_each(|(i, row)| {
                for (v, j) in row.iter_mut().zip(i..n) {
                    *v = gaussian(&z[i], &z[j], g.eps);
                }
            });
            g.shared = Some(k);
        }
        g
    }

    /// Where row `i` (columns i..n) of the shared triangle starts: rows 0..i hold
    /// n + (n − 1) + … + (n − i + 1) = i·n − i(i − 1)/2 values.
    fn row_start(&self, i: usize) -> usize {
        i * self.z.len() - i * i.saturating_sub(1) / 2
    }

    fn at(&self, i: usize, j: usize) -> f64 {
        match &self.shared {
            Some(k) => {
                // (a − b)² = (b − a)² exactly, so K(i, j) = K(j, i) bit for bit.
                let (i, j) = if i <= j { (i, j) } else { (j, i) };
                k[self.row_start(i) + (j - i)]
            }
            None => gaussian(&self.z[i], &self.z[j], self.eps),
        }
    }

    /// The kernel matrix of the samples `idx` (ascending), as linfa-kernel builds it.
    fn of(&self, idx: &[usize]) -> Kernel<f64> {
        debug_assert!(idx.windows(2).all(|w| w[0] < w[1]));
        let m = idx.len();
        let n = self.z.len();
        let mut k = Array2::<f64>::zeros((m, m));
        // The upper triangle row by row (for c ≥ r, idx[c] ≥ idx[r]: row idx[r] of the
        // shared triangle), then mirrored in tiles.
        for (r, &i) in idx.iter().enumerate() {
            let row = k.row_mut(r).into_slice().expect("a new array is contiguous");
            match &self.shared {
                Some(tri) => {
                    let from = &tri[self.row_start(i)..][..n - i];
                    for (v, &j) in row[r..].iter_mut().zip(&idx[r..]) {
                        *v = from[j - i];
                    }
                }
                None => {
                    for (v, &j) in row[r..].iter_mut().zip(&idx[r..]) {
                        *v = gaussian(&self.z[i], &self.z[j], self.eps);
                    }
                }
            }
        }
        const TILE: usize = 64;
        for r0 in (0..m).step_by(TILE) {
            for c0 in (0..=r0).step_by(TILE) {
                for r in r0..(r0 + TILE).min(m) {
                    for c in c0..(c0 + TILE).min(r) {
                        k[(r, c)] = k[(c, r)];
                    }
                }
            }
        }
        Kernel { inner: KernelInner::Dense(k), method: KernelMethod::Gaussian(self.eps) }
    }
}

/// The support vectors of `svm` fitted on the samples `idx` (in order): the samples whose
/// weight linfa-svm counts (|alpha| > 100 ε, as its `weighted_sum` filters them), with it.
/// (`idx` and the weights have one entry a sample: checked when the model is fitted.)
fn support_of(svm: &Svm<f64, f64>, idx: &[usize]) -> (Vec<usize>, Vec<f64>) {
    idx.iter().zip(&svm.alpha).filter(|(_, a)| a.abs() > 100.0 * f64::EPSILON).map(|(&i, &a)| (i, a)).unzip()
}

/// The fitted SVM and the samples it was fitted on (`idx` with negatives thinned): linfa-svm's
/// C-SVC solver with its defaults (`Svm::params()`: eps 1e-7, no shrinking) on the kernel
/// matrix of those samples.
fn fit_binary(gram: &Gram, samples: &[Sample], idx: &[usize], k: usize, s: SvmSettings) -> Result<(Svm<f64, f64>, Vec<usize>), String> {
    let kept = thin_negatives(idx, samples, k, MAX_NEGATIVES);
    let idx = &kept;
    let dims = gram.z[0].len();
    let mut records = Array2::<f64>::zeros((idx.len(), dims));
    for (r, &i) in idx.iter().enumerate() {
        records.row_mut(r).assign(&ArrayView1::from(&gram.z[i]));
    }
    let targets: Vec<bool> = idx.iter().map(|&i| samples[i].class == k).collect();
    if !(targets.contains(&true) && targets.contains(&false)) {
        return Err("a binary model needs samples of both labels".into());
    }
    let params = SolverParams { eps: 1e-7, shrinking: false };
    let svm = match &gram.shared {
        Some(_) => linfa_svm::fit_c_with(params, records.view(), SharedColumns::new(gram, idx, &targets), &targets, s.c, s.c),
        None => linfa_svm::fit_c(params, records.view(), gram.of(idx), &targets, s.c, s.c),
    };
    Ok((svm, kept))
}

/// The kernel matrix of the samples `idx` as linfa-svm's solver reads it — a column at a time,
/// through its permutation of the samples, signed by the targets, as its `PermutableKernel`
/// gives them — straight from the training's shared triangle, instead of an m × m copy for
/// each model: the fits running at the same time each held one, which set the review's peak
/// memory on long footage.
struct SharedColumns<'g> {
    gram: &'g Gram<'g>,
    idx: &'g [usize],
    targets: Vec<bool>,
    /// The solver's order of the samples (positions in `idx`).
    order: Vec<usize>,
    /// The kernel's method for the solver (an empty matrix: the values come from `gram`).
    method: Kernel<f64>,
}

impl<'g> SharedColumns<'g> {
    fn new(gram: &'g Gram<'g>, idx: &'g [usize], targets: &[bool]) -> Self {
        let method = Kernel { inner: KernelInner::Dense(Array2::zeros((0, 0))), method: KernelMethod::Gaussian(gram.eps) };
        SharedColumns { gram, idx, targets: targets.to_vec(), order: (0..idx.len()).collect(), method }
    }
}

impl linfa_svm::Permutable<f64> for SharedColumns<'_> {
    fn swap_indices(&mut self, i: usize, j: usize) {
        self.order.swap(i, j);
    }

    fn distances(&self, i: usize, length: usize) -> Vec<f64> {
        let a = self.order[i];
        let (row, ta) = (self.idx[a], self.targets[a]);
        self.order[..length]
            .iter()
            .map(|&b| {
                let v = self.gram.at(row, self.idx[b]);
                if self.targets[b] != ta {
                    -v
                } else {
                    v
                }
            })
            .collect()
    }

    fn self_distance(&self, i: usize) -> f64 {
        let r = self.idx[self.order[i]];
        self.gram.at(r, r)
    }

    fn inner(&self) -> &Kernel<f64> {
        &self.method
    }

    fn into_inner(self) -> Kernel<f64> {
        self.method
    }
}

/// Negatives one binary model is fitted on, at most. linfa-svm holds the whole kernel matrix
/// (n² f64), so a library's memory and training time grew with the square of its size (see
/// `examples/svm_memory`). Each class's model keeps all of its own samples and at most this
/// many of the others', spread over them; a library of up to 83 full classes is below it.
pub const MAX_NEGATIVES: usize = 2000;

/// `idx` with at most `max` of its samples of classes other than `k`, taken at an even stride
/// (the samples come class by class, so each class keeps its share); all of class `k`'s stay.
fn thin_negatives(idx: &[usize], samples: &[Sample], k: usize, max: usize) -> Vec<usize> {
    let negatives = idx.iter().filter(|&&i| samples[i].class != k).count();
    if negatives <= max {
        return idx.to_vec();
    }
    let mut seen = 0usize;
    idx.iter()
        .copied()
        .filter(|&i| {
            if samples[i].class == k {
                return true;
            }
            // The j-th negative is kept when it moves floor(j * max / negatives) on.
            let keep = (seen + 1) * max / negatives > seen * max / negatives;
            seen += 1;
            keep
        })
        .collect()
}

/// Platt's (a, b) from the decision values of `idx` under `fit` (the SVM and the samples it
/// was fitted on), taken from the training's kernel values: the same sum, in the same order, as
/// linfa-svm's `weighted_sum` over the support vectors.
fn platt(gram: &Gram, (svm, fitted_on): &(Svm<f64, f64>, Vec<usize>), samples: &[Sample], idx: &[usize], k: usize) -> (f64, f64) {
    let (sv, coef) = support_of(svm, fitted_on);
    let values: Array1<f64> = idx.iter().map(|&i| sv.iter().zip(&coef).map(|(&j, a)| gram.at(j, i) * *a).sum::<f64>() - svm.rho).collect();
    let labels: Array1<bool> = idx.iter().map(|&i| samples[i].class == k).collect();
    let params = PlattParams::<f64, ()>::default().check().expect("default Platt parameters are valid");
    // If Newton's method fails (separable values), a steep sigmoid through zero.
    platt_newton_method(values.view(), labels.view(), &params).unwrap_or((-5.0, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    const CENTRES: [[f64; 2]; 3] = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];

    /// Three clusters of 10 groups × 4 samples around `CENTRES`.
    fn three_clusters(seed: u64) -> Vec<Sample> {
        let mut rng = crate::rng::Rng::new(seed);
        let mut samples = Vec::new();
        for (k, c) in CENTRES.iter().enumerate() {
            for g in 0..10u64 {
                for _ in 0..4 {
                    samples.push(Sample {
                        x: vec![c[0] + rng.range(-0.8, 0.8), c[1] + rng.range(-0.8, 0.8)],
                        class: k,
                        group: k as u64 * 100 + g,
                    });
                }
            }
        }
        samples
    }

    /// linfa-svm's own model of class `k` on the samples `idx` (its `fit` computes the kernel
    /// from the records).
    fn linfa_fit(z: &[Vec<f64>], samples: &[Sample], idx: &[usize], k: usize, s: SvmSettings) -> Svm<f64, bool> {
        let mut records = Array2::<f64>::zeros((idx.len(), z[0].len()));
        for (r, &i) in idx.iter().enumerate() {
            records.row_mut(r).assign(&ArrayView1::from(&z[i]));
        }
        let targets: Array1<bool> = idx.iter().map(|&i| samples[i].class == k).collect();
        Svm::<f64, bool>::params().pos_neg_weights(s.c, s.c).gaussian_kernel(1.0 / s.gamma).fit(&Dataset::new(records, targets)).unwrap()
    }

    /// The raw decision value of linfa's model: its weighted kernel sum less rho.
    fn decision<T>(svm: &Svm<f64, T>, x: ArrayView1<f64>) -> f64 {
        svm.weighted_sum(&x) - svm.rho
    }

    /// Fitting on kernel values computed once per training (read column by column from the
    /// shared triangle, [`SharedColumns`]) or once for a model alone (a matrix of its own)
    /// gives linfa-svm's own models bit for bit: the same weights and rho, on all samples and on
    /// a subset (the calibration fit's), and the same Platt inputs.
    #[test]
    fn a_kernel_computed_once_gives_linfa_svms_own_models() {
        let samples = three_clusters(6);
        let s = SvmSettings { c: 10.0, gamma: 0.5 };
        let z: Vec<Vec<f64>> = samples.iter().map(|x| x.x.clone()).collect();
        let all: Vec<usize> = (0..samples.len()).collect();
        let some: Vec<usize> = (0..samples.len()).filter(|i| i % 3 != 1).collect();
        let (shared, direct) = (Gram::shared(&z, s.gamma), Gram::direct(&z, s.gamma));
        assert!(shared.shared.is_some() && direct.shared.is_none());
        for k in 0..3 {
            for idx in [&all, &some] {
                let want = linfa_fit(&z, &samples, idx, k, s);
                for gram in [&shared, &direct] {
                    let got = fit_binary(gram, &samples, idx, k, s).unwrap();
                    assert_eq!(got.1, *idx);
                    let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&got.0.alpha), bits(&want.alpha), "class {k}, {} samples", idx.len());
                    assert_eq!(got.0.rho.to_bits(), want.rho.to_bits());
                    // Platt's inputs from the kernel values are linfa's decision values.
                    let held: Vec<usize> = (0..samples.len()).filter(|i| i % 3 == 1).collect();
                    let values: Vec<f64> = held.iter().map(|&i| decision(&want, ArrayView1::from(&z[i]))).collect();
                    let labels: Array1<bool> = held.iter().map(|&i| samples[i].class == k).collect();
                    let params = PlattParams::<f64, ()>::default().check().unwrap();
                    let ab = platt_newton_method(Array1::from(values).view(), labels.view(), &params).unwrap_or((-5.0, 0.0));
                    let got_ab = platt(gram, &got, &samples, &held, k);
                    assert_eq!((got_ab.0.to_bits(), got_ab.1.to_bits()), (ab.0.to_bits(), ab.1.to_bits()));
                }
            }
        }
    }

    #[test]
    fn separates_three_clusters_and_is_unsure_between_them() {
        let (centres, samples) = (CENTRES, three_clusters(3));
        let classes: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let clf = Classifier::train(&classes, &samples, SvmSettings { c: 10.0, gamma: 0.5 }).unwrap();
        for (k, c) in centres.iter().enumerate() {
            let j = clf.judge(&[c[0], c[1]]);
            assert_eq!(j.class, k);
            assert!(j.probabilities[k] > 0.6 && j.confidence > 0.0, "{j:?}");
            assert!((j.probabilities.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
        // Between all three: higher entropy than at a centre.
        let mid = clf.judge(&[1.4, 1.4]);
        let sure = clf.judge(&[4.0, 0.0]);
        assert!(mid.entropy > sure.entropy, "{mid:?} vs {sure:?}");
    }

    #[test]
    fn a_class_added_incrementally_is_recognised_and_the_others_still_are() {
        let (centres, samples) = (CENTRES, three_clusters(4));
        let two: Vec<Sample> = samples.iter().filter(|s| s.class < 2).cloned().collect();
        let s = SvmSettings { c: 10.0, gamma: 0.5 };
        let clf = Classifier::train(&["a".into(), "b".into()], &two, s).unwrap();
        let three = clf.with_new_class("c", &samples).unwrap();
        assert_eq!(three.classes, ["a", "b", "c"]);
        for (k, c) in centres.iter().enumerate() {
            assert_eq!(three.judge(&[c[0], c[1]]).class, k, "centre {k}");
        }
        assert!(matches!(clf.with_new_class("d", &two), Err(SvmError::EmptyClass(_))));
    }

    #[test]
    fn samples_of_two_feature_lengths_are_an_error_not_a_panic() {
        let mut samples = three_clusters(1);
        samples[3].x.push(0.0);
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        assert!(matches!(Classifier::train(&names, &samples, SvmSettings::default()), Err(SvmError::MixedLengths(..))));
        // Weights for another number of features, likewise.
        let same = three_clusters(1);
        assert!(matches!(Classifier::train_weighted(&names, &same, SvmSettings::default(), &[1.0; 7]), Err(SvmError::WeightLengths(..))));
    }

    /// The pooled support vectors give exactly linfa-svm's decision values (its own
    /// `weighted_sum − rho` over the support vectors each model kept), and rows shared by the
    /// one-vs-rest models are stored once.
    #[test]
    fn pooled_support_vectors_give_linfas_decision_values() {
        let samples = three_clusters(5);
        let s = SvmSettings { c: 10.0, gamma: 0.5 };
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let clf = Classifier::train(&names, &samples, s).unwrap();
        let z: Vec<Vec<f64>> = samples.iter().map(|x| standardise(&x.x, &clf.mean, &clf.sd)).collect();
        let all: Vec<usize> = (0..samples.len()).collect();
        let mut rng = crate::rng::Rng::new(9);
        for k in 0..3 {
            let svm = linfa_fit(&z, &samples, &all, k, s);
            assert_eq!(svm.nsupport(), clf.models[k].sv.len(), "class {k}");
            for _ in 0..20 {
                let x = [rng.range(-2.0, 6.0), rng.range(-2.0, 6.0)];
                let zx = Array1::from(standardise(&x, &clf.mean, &clf.sd));
                let want = decision(&svm, zx.view());
                let j = clf.judge(&x);
                let got = clf.judge_decisions(&x)[k];
                assert_eq!(got.to_bits(), want.to_bits(), "class {k} at {x:?}: {got} vs linfa's {want}");
                assert!(j.probabilities.iter().all(|p| p.is_finite()));
            }
        }
        assert!(
            clf.pooled_rows() < clf.support_vectors(),
            "{} pooled rows for {} support vectors",
            clf.pooled_rows(),
            clf.support_vectors()
        );
    }

    #[test]
    fn one_class_is_not_a_classifier() {
        let s = vec![Sample { x: vec![0.0], class: 0, group: 0 }];
        assert!(matches!(Classifier::train(&["a".into()], &s, SvmSettings::default()), Err(SvmError::TooFewClasses(1))));
    }

    /// A binary model's training set stays bounded however large the library grows (its
    /// kernel matrix is n²): all of its class, at most `max` others, every other class
    /// represented in proportion.
    #[test]
    fn a_large_library_fits_each_model_on_at_most_max_negatives() {
        let samples: Vec<Sample> =
            (0..40).flat_map(|k| (0..24).map(move |j| Sample { x: vec![k as f64, j as f64], class: k, group: k as u64 })).collect();
        let idx: Vec<usize> = (0..samples.len()).collect();
        let kept = thin_negatives(&idx, &samples, 7, 300);
        let of = |k: usize| kept.iter().filter(|&&i| samples[i].class == k).count();
        assert_eq!(of(7), 24, "all of the model's own class");
        assert_eq!(kept.len() - 24, 300);
        assert!((0..40).filter(|&k| k != 7).all(|k| (7..=8).contains(&of(k))), "{:?}", (0..40).map(of).collect::<Vec<_>>());
        // Below the cap nothing changes (every figure measured so far).
        assert_eq!(thin_negatives(&idx, &samples, 7, 2000), idx);
    }
}
