//! Scoring frames with a trained autoencoder: reconstruction, difference map, mask and boxes.

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::bank::{cells_above, describe, upsample, Ground, MemoryBank};
use super::effnet::EfficientNetLite0;
use super::fast::{FastAe, FastCritic};
use super::learned_difference::critic_planes;
use super::mask::{box_blur, detect, difference, residual, static_edges, text_lines, Detection, Grey, Map, Mask, MaskParams};
use super::model::{load_model_bytes, save_model, AeConfig, Autoencoder, ModelFile};
use super::place_colour::{ExcessWeight, PlaceColour};
use super::rarity::ColourRarity;
use super::surround::Surround;
use super::threshold::{levels, median_map, threshold_of, unsupervised_threshold, Levels};
use super::train::batch_tensor;
use super::{NoveltyError, TrainImage};
use crate::ingest::Frame;

/// How the threshold was chosen (kept with the model and in reports).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectorSettings {
    pub mask: MaskParams,
    /// Radius of the box blur applied to the difference map before thresholding (0 = none).
    #[serde(default)]
    pub smooth: usize,
    /// Subtract the footage's usual error at each position (median over frames spread over it).
    #[serde(default)]
    pub baseline: bool,
    /// Weight of colour against brightness in the difference (see [`difference`]); absent in
    /// older model files, which used the plain RGB mean.
    #[serde(default)]
    pub chroma: Option<f32>,
    /// Weight of the footage's colour rarity ([`super::rarity`]) added to the difference; absent
    /// (none) in older model files.
    #[serde(default)]
    pub rarity: Option<f32>,
    /// How far each place's smoothed colour is from its usual colour over the footage
    /// ([`super::place_colour`]) enters the difference; absent (none) in older model files.
    #[serde(default)]
    pub place_colour: Option<ExcessWeight>,
    /// How far each pixel's smoothed colour is from its surround's, against its place's usual
    /// ([`super::surround`]), enters the difference; absent (none) in older model files.
    #[serde(default)]
    pub surround: Option<ExcessWeight>,
    /// How `mask.threshold` was chosen, and so whether a review sets it anew per input.
    pub threshold_rule: ThresholdOrigin,
    /// The largest usual error (the percentile rule's normal level) the model had on the
    /// footage it was validated on: a review warns where the footage's is far above it.
    #[serde(default)]
    pub reference_normal_error: Option<f32>,
}

/// What an evaluation changes in a detector before it reviews: its percentile rule's
/// thresholds scaled or capped otherwise, and the weights of its colour terms (a review
/// changes nothing: [`DetectorTuning::default`]). Trials of them then run the review's own
/// code, on real footage too (`eval-detector --voc --surround W,OVER`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DetectorTuning {
    /// Each threshold the percentile rule learns, times this ([`Detector::threshold_scale`]).
    #[serde(skip_serializing_if = "is_one")]
    pub threshold_scale: f32,
    /// The cap on the percentile rule's threshold, in the model's references, instead of
    /// [`THRESHOLD_CAP_REFERENCES`] ([`Detector::threshold_cap`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threshold_cap: Option<f32>,
    /// The colour rarity's weight instead of the detector's (0: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rarity: Option<f32>,
    /// The place colour instead of the detector's.
    #[serde(skip_serializing_if = "TermChoice::is_own")]
    pub place_colour: TermChoice,
    /// The surround instead of the detector's.
    #[serde(skip_serializing_if = "TermChoice::is_own")]
    pub surround: TermChoice,
    /// The floor on a detection's peak instead of the detector's ([`MaskParams::min_peak`];
    /// 0: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_peak: Option<f32>,
}

/// What a [`DetectorTuning`] does with one term weighed by an [`ExcessWeight`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TermChoice {
    /// The detector's own setting.
    #[default]
    Own,
    /// Left out.
    Off,
    /// This weight.
    Weight(ExcessWeight),
}

/// Whether a scale is 1 (changes nothing).
fn is_one(k: &f32) -> bool {
    *k == 1.0
}

impl TermChoice {
    /// Whether it keeps the detector's own setting.
    fn is_own(&self) -> bool {
        *self == TermChoice::Own
    }

    fn apply(self, setting: &mut Option<ExcessWeight>) {
        match self {
            TermChoice::Own => {}
            TermChoice::Off => *setting = None,
            TermChoice::Weight(w) => *setting = Some(w),
        }
    }
}

impl Default for DetectorTuning {
    fn default() -> Self {
        DetectorTuning {
            threshold_scale: 1.0,
            threshold_cap: None,
            rarity: None,
            place_colour: TermChoice::Own,
            surround: TermChoice::Own,
            min_peak: None,
        }
    }
}

impl DetectorTuning {
    /// Whether it changes nothing (a review's).
    pub fn is_none(&self) -> bool {
        *self == DetectorTuning::default()
    }

    /// Changes the colour terms' weights in `settings` (before the terms are learnt).
    fn apply_to_settings(&self, settings: &mut DetectorSettings) {
        if let Some(w) = self.rarity {
            settings.rarity = (w > 0.0).then_some(w);
        }
        self.place_colour.apply(&mut settings.place_colour);
        self.surround.apply(&mut settings.surround);
        if let Some(f) = self.min_peak {
            settings.mask.min_peak = f;
        }
    }

    /// Changes `det` as the tuning says: its settings' colour terms and peak floor, its
    /// threshold scale and cap.
    pub fn apply(&self, det: &mut Detector) {
        self.apply_to_settings(&mut det.settings);
        det.threshold_scale = self.threshold_scale;
        det.threshold_cap = self.threshold_cap.unwrap_or(THRESHOLD_CAP_REFERENCES);
    }
}

/// How a detector's mask threshold was chosen (kept in the model file as its kebab-case name).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdOrigin {
    /// The mask settings' default, chosen by nobody.
    #[default]
    Default,
    /// Swept against ground-truth masks (`vip-lab eval-detector --sweep`): holds everywhere.
    DiceSweep,
    /// The percentile rule: each input (or stretch) gets its own from its own errors.
    Percentile,
    /// A learned difference's probability threshold.
    Critic,
}

impl ThresholdOrigin {
    pub fn as_str(self) -> &'static str {
        match self {
            ThresholdOrigin::Default => "default",
            ThresholdOrigin::DiceSweep => "dice-sweep",
            ThresholdOrigin::Percentile => "percentile",
            ThresholdOrigin::Critic => "critic",
        }
    }
}

impl Default for DetectorSettings {
    fn default() -> Self {
        DetectorSettings {
            mask: MaskParams::default(),
            smooth: 2,
            baseline: true,
            chroma: Some(DEFAULT_CHROMA),
            rarity: Some(super::rarity::DEFAULT_WEIGHT),
            place_colour: Some(super::place_colour::DEFAULT),
            surround: Some(super::surround::DEFAULT),
            threshold_rule: ThresholdOrigin::Default,
            reference_normal_error: None,
        }
    }
}

/// One analysed frame: its anomaly score, whether it is anomalous, and its boxes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScoredFrame {
    pub index: u64,
    pub time_s: f64,
    /// Highest 3×3-averaged reconstruction error outside excluded regions (0–255).
    pub score: f32,
    pub anomalous: bool,
    pub boxes: Vec<Detection>,
    /// Share of the picture (outside excluded regions) whose anomaly is above the threshold,
    /// before specks are cleaned away: how much of the footage the threshold lets through.
    #[serde(default)]
    pub above_threshold: f32,
}

/// A trained autoencoder with its mask settings. Inference runs on the fast path; the candle
/// model is kept for training and reference.
pub struct Detector {
    pub model: Autoencoder,
    pub fast: FastAe,
    pub file: ModelFile,
    pub settings: DetectorSettings,
    /// Pixels (at model size) never counted: burned-in overlays.
    pub exclude: Option<Mask>,
    /// The overlay's text lines found over bands of rows ([`TEXT_LINE_BAND`]), at model size:
    /// the rows where the baseline stays on footage unlike the training
    /// ([`Detector::learn_held_levels`]). Not excluded: they cover more beside the text.
    pub overlay_lines: Option<Mask>,
    /// The usual (smoothed) error at each position, when `settings.baseline`.
    pub baseline_map: Option<Map>,
    /// The learned difference ([`super::learned_difference`]) on the fast path, when the model file has
    /// one: the difference map is then its anomaly probability × 100 instead of the
    /// colour-weighted error. (Its candle model, for training and reference, is
    /// [`super::learned_difference::Critic::from_tensors`] of the file.)
    pub critic: Option<FastCritic>,
    /// This footage's colour rarity, when `settings.rarity` and learnt ([`Detector::learn_colours`]).
    pub rarity: Option<ColourRarity>,
    /// This footage's usual colour at each place, when `settings.place_colour` and learnt
    /// ([`Detector::learn_colours`]).
    pub place_colour: Option<PlaceColour>,
    /// This footage's usual contrast of each place with its surround, when `settings.surround`
    /// and learnt ([`Detector::learn_colours`]).
    pub surround: Option<Surround>,
    /// What normal looks like: the autoencoder's reconstruction, or a memory bank of the
    /// footage's own descriptors ([`NormalModel::Bank`]).
    pub normal: NormalModel,
    /// The views of the frames the next bank is learnt from ([`Detector::learn_ground`]).
    ground: Option<Ground>,
    /// Each threshold the percentile rule learns is this times the rule's (1; an evaluation
    /// sweeps it to see the trade-off the rule sits on: `eval-detector --voc
    /// --threshold-scales`). Not kept in the model file.
    pub threshold_scale: f32,
    /// The percentile rule's threshold is held at most this many times the model's reference
    /// ([`THRESHOLD_CAP_REFERENCES`]; an evaluation tries others: `eval-detector
    /// --threshold-cap`). Not kept in the model file.
    pub threshold_cap: f32,
    pub device: Device,
}

/// The detector's normal model.
pub enum NormalModel {
    /// The difference between a frame and the autoencoder's reconstruction of it.
    Autoencoder,
    /// Each cell's distance to the nearest cell of this footage seen at another time
    /// ([`super::bank`]); the bank is learnt from frames spread over each input
    /// ([`Detector::learn_bank`]).
    /// With the autoencoder (`fusion`), its difference and the bank's distance weighted to the
    /// same normal level on the footage (`weight`, learnt with the bank) are combined.
    /// With [`Fusion::Union`], `parts` is what the union learnt with the bank.
    Bank {
        net: std::sync::Arc<EfficientNetLite0>,
        memory: Option<Box<MemoryBank>>,
        fusion: Fusion,
        weight: f32,
        parts: Option<Box<UnionParts>>,
    },
}

/// What the union ([`Fusion::Union`]) learns with the bank: each map's own usual error and
/// threshold, learnt on its maps alone as the percentile rule learns them (the autoencoder's
/// held at its cap, [`THRESHOLD_CAP_REFERENCES`], as for the autoencoder alone), so that a pixel
/// is above the union's threshold exactly where either map is above its own.
#[derive(Clone, Debug)]
pub struct UnionParts {
    /// The autoencoder's usual (smoothed) error at each position (None without a baseline).
    ae_baseline: Option<Map>,
    /// The mean map's.
    mean_baseline: Option<Map>,
    /// The mean's threshold over the autoencoder's: the autoencoder's map is scaled by it.
    scale: f32,
    /// The mean's threshold and normal level: the union's.
    threshold: f32,
    normal: f32,
}

/// How the memory bank's distance enters the map thresholded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fusion {
    /// The bank's distance alone (with the colour rarity).
    BankAlone,
    /// The mean of the autoencoder's difference and the weighted distance: the autoencoder's
    /// scale, which the health check's reference is on.
    Mean,
    /// The larger of the two at each pixel: what either finds stays found.
    Max,
    /// Where either the mean ([`Fusion::Mean`]) or the autoencoder's difference alone is above
    /// its own threshold: the mean, smoothed and less its usual error, or the autoencoder's so
    /// processed and scaled to the mean's threshold, whichever is larger; thresholded at the
    /// mean's. (A union thresholded once on the larger of the raw maps would learn a higher
    /// threshold than either map's and keep less than either alone.)
    Union,
}

impl NormalModel {
    /// The memory bank with the shipped descriptor network, nothing learnt yet.
    pub fn shipped_bank(fusion: Fusion) -> Result<Self, NoveltyError> {
        Ok(NormalModel::Bank { net: std::sync::Arc::new(EfficientNetLite0::shipped()?), memory: None, fusion, weight: 1.0, parts: None })
    }
}

/// What a detector has learnt from the footage under review (the overlay, the baseline and
/// the colour terms), taken ([`Detector::learnt`]) to be put back ([`Detector::restore`])
/// where learning from other frames fails or an evaluation must leave a detector as it came.
#[derive(Clone)]
pub struct Learnt {
    exclude: Option<Mask>,
    overlay_lines: Option<Mask>,
    baseline_map: Option<Map>,
    rarity: Option<ColourRarity>,
    place_colour: Option<PlaceColour>,
    surround: Option<Surround>,
}

impl Learnt {
    /// Whether any colour term (rarity, place colour, surround) is learnt.
    pub fn has_colours(&self) -> bool {
        self.rarity.is_some() || self.place_colour.is_some() || self.surround.is_some()
    }
}

impl Detector {
    /// What it has learnt from the footage under review.
    pub fn learnt(&self) -> Learnt {
        Learnt {
            exclude: self.exclude.clone(),
            overlay_lines: self.overlay_lines.clone(),
            baseline_map: self.baseline_map.clone(),
            rarity: self.rarity.clone(),
            place_colour: self.place_colour.clone(),
            surround: self.surround.clone(),
        }
    }

    /// Puts back what [`Detector::learnt`] took.
    pub fn restore(&mut self, l: Learnt) {
        Learnt {
            exclude: self.exclude,
            overlay_lines: self.overlay_lines,
            baseline_map: self.baseline_map,
            rarity: self.rarity,
            place_colour: self.place_colour,
            surround: self.surround,
        } = l;
    }

    pub fn load(path: &Path) -> Result<Self, NoveltyError> {
        let bytes = std::fs::read(path).map_err(|e| NoveltyError::Model { path: path.to_owned(), reason: e.to_string() })?;
        let mut det = Self::from_file(load_model_bytes(&bytes, path, &Device::Cpu)?, path)?;
        // The shipped weights given as a file (`--model models/default.safetensors`) are the
        // shipped model, with its reference.
        if bytes == SHIPPED {
            det.settings.reference_normal_error.get_or_insert(SHIPPED_REFERENCE_NORMAL_ERROR);
        }
        Ok(det)
    }

    fn from_file(file: ModelFile, path: &Path) -> Result<Self, NoveltyError> {
        let settings = match &file.detector {
            Some(json) => serde_json::from_str(json)
                .map_err(|e| NoveltyError::Model { path: path.to_owned(), reason: format!("bad detector settings: {e}") })?,
            None => DetectorSettings::default(),
        };
        let critic = match &file.critic {
            Some(cc) => Some(
                cc.check_size(file.config.width, file.config.height)
                    .and_then(|()| {
                        FastCritic::new(&cc.filters, &file.tensors, super::learned_difference::CRITIC_PREFIX).map_err(|e| e.to_string())
                    })
                    .map_err(|reason| NoveltyError::Model { path: path.to_owned(), reason: format!("critic: {reason}") })?,
            ),
            None => None,
        };
        Self::assemble(file, settings, critic)
    }

    /// The detector of a model file's networks and these settings: nothing learnt of any
    /// footage yet, the autoencoder as the normal model.
    fn assemble(file: ModelFile, settings: DetectorSettings, critic: Option<FastCritic>) -> Result<Self, NoveltyError> {
        let device = Device::Cpu;
        let model = file.build(&device)?;
        let fast = FastAe::new(&file.config, &file.tensors)?;
        Ok(Detector {
            model,
            fast,
            file,
            settings,
            exclude: None,
            overlay_lines: None,
            baseline_map: None,
            critic,
            rarity: None,
            place_colour: None,
            surround: None,
            normal: NormalModel::Autoencoder,
            ground: None,
            threshold_scale: 1.0,
            threshold_cap: THRESHOLD_CAP_REFERENCES,
            device,
        })
    }

    pub fn from_tensors(
        config: AeConfig,
        tensors: std::collections::HashMap<String, Tensor>,
        settings: DetectorSettings,
    ) -> Result<Self, NoveltyError> {
        Self::assemble(ModelFile { config, detector: None, critic: None, tensors }, settings, None)
    }

    /// Puts fitted autoencoder weights in place of the current ones, keeping the settings, the
    /// overlay exclusion and the critic (a learnt baseline is dropped: it was the old model's).
    pub fn replace_autoencoder(&mut self, tensors: std::collections::HashMap<String, Tensor>) -> Result<(), NoveltyError> {
        let mut all = tensors;
        for (k, v) in &self.file.tensors {
            if k.starts_with(super::learned_difference::CRITIC_PREFIX) {
                all.insert(k.clone(), v.clone());
            }
        }
        self.file.tensors = all;
        self.model = self.file.build(&self.device)?;
        self.fast = FastAe::new(&self.file.config, &self.file.tensors)?;
        self.baseline_map = None;
        Ok(())
    }

    /// The weights shipped inside the binary (trained on `synth --normal-only` footage; see
    /// `models/README.md`).
    pub fn shipped() -> Result<Self, NoveltyError> {
        let label = Path::new(SHIPPED_NAME);
        let mut det = Self::from_file(load_model_bytes(SHIPPED, label, &Device::Cpu)?, label)?;
        det.settings.reference_normal_error.get_or_insert(SHIPPED_REFERENCE_NORMAL_ERROR);
        det.settings.place_colour.get_or_insert(super::place_colour::DEFAULT);
        det.settings.surround.get_or_insert(super::surround::DEFAULT);
        Ok(det)
    }

    pub fn save(&self, path: &Path, half: bool) -> Result<(), NoveltyError> {
        let settings = serde_json::to_string(&self.settings).expect("settings serialise");
        let file = ModelFile {
            config: self.file.config.clone(),
            detector: Some(settings),
            critic: self.file.critic.clone(),
            tensors: self.file.tensors.clone(),
        };
        save_model(path, &file, half)
    }

    pub fn config(&self) -> &AeConfig {
        &self.file.config
    }

    /// The map thresholding works on: the difference smoothed (`settings.smooth`) and, with a
    /// baseline, less the usual error at each position.
    /// The union's map ([`Fusion::Union`]) is that already, each part processed so.
    pub fn anomaly_map(&self, diff: &Map) -> Map {
        if self.union_parts().is_some() {
            return diff.clone();
        }
        self.smoothed_less(diff, self.baseline_map.as_ref())
    }

    /// `diff` smoothed and, with a baseline, less `baseline`.
    fn smoothed_less(&self, diff: &Map, baseline: Option<&Map>) -> Map {
        let s = box_blur(diff, self.settings.smooth);
        match (baseline, self.settings.baseline) {
            (Some(b), true) => residual(&s, b),
            _ => s,
        }
    }

    /// What the union learnt with the bank, once learnt.
    fn union_parts(&self) -> Option<&UnionParts> {
        match &self.normal {
            NormalModel::Bank { fusion: Fusion::Union, parts: Some(p), .. } => Some(p),
            _ => None,
        }
    }

    /// The model's reference usual error, where it has one and `frames` frames are enough to
    /// hold a threshold learnt from them to it ([`THRESHOLD_CAP_MIN_FRAMES`]).
    fn reference_for(&self, frames: usize) -> Option<f32> {
        self.settings.reference_normal_error.filter(|r| *r > 0.0 && frames >= THRESHOLD_CAP_MIN_FRAMES)
    }

    /// The union's threshold and normal level ([`Fusion::Union`]), once learnt: what the
    /// percentile rule sets for it, in place of a threshold learnt on its own maps.
    pub fn union_threshold(&self) -> Option<(f32, f32)> {
        self.union_parts().map(|p| (p.threshold, p.normal))
    }

    /// Learns the footage's colour rarity, each place's usual colour and its usual contrast with
    /// its surround from images spread over it (model size), when the settings weigh them in
    /// (not with a critic, whose map is a probability); before the baseline and the threshold,
    /// which are learnt on the maps they are part of.
    pub fn learn_colours(&mut self, images: &[&TrainImage]) {
        if self.critic.is_some() {
            return;
        }
        if self.settings.rarity.is_some_and(|w| w > 0.0) {
            self.rarity = ColourRarity::learn(images);
        }
        if self.settings.place_colour.is_some() || self.settings.surround.is_some() {
            let planes = super::place_colour::planes_of(images);
            let planes = planes.as_deref();
            self.place_colour = planes.filter(|_| self.settings.place_colour.is_some()).and_then(PlaceColour::learn);
            self.surround = planes.filter(|_| self.settings.surround.is_some()).and_then(Surround::learn);
        }
    }

    /// Where the frames the next memory bank is learnt from looked (one view per frame, in their
    /// order): the bank then leaves out of a cell's neighbours the bank cells on its own ground.
    /// Used by the next [`Detector::learn_bank`] alone; a bank learnt without it excludes by
    /// time only.
    pub fn learn_ground(&mut self, ground: Ground) {
        self.ground = Some(ground);
    }

    /// Share of the spread frames' cells the memory bank learnt last left out as what the
    /// autoencoder already finds ([`BANK_LEAVE_OUT`]); None without a bank learnt.
    pub fn bank_left_out(&self) -> Option<f64> {
        match &self.normal {
            NormalModel::Bank { memory: Some(m), .. } => Some(m.left_out()),
            _ => None,
        }
    }

    /// Whether the normal model is a memory bank (which wants [`Detector::learn_ground`]).
    pub fn uses_bank(&self) -> bool {
        matches!(self.normal, NormalModel::Bank { .. })
    }

    /// Learns the memory bank from images spread over the footage (model size, each with its
    /// time), when the normal model is the bank; before anything learnt on difference maps.
    /// Returns those images' difference maps with the bank learnt (None without a bank): the
    /// maps its weight is learnt from, which the caller's baseline and threshold need next.
    pub fn learn_bank(&mut self, images: &[&TrainImage]) -> Result<Option<Vec<Map>>, NoveltyError> {
        let NormalModel::Bank { fusion, .. } = &self.normal else {
            return Ok(None);
        };
        let fusion = *fusion;
        self.baseline_map = None;
        // What the autoencoder already finds is left out of the bank: cans of one debris field
        // would otherwise be one another's neighbours. (The bank alone has no autoencoder maps.)
        let ae = if fusion == Fusion::BankAlone { None } else { Some(self.autoencoder_maps(images)?) };
        let ae_levels = ae.as_deref().map(unsupervised_threshold);
        let leave_out: Option<Vec<Vec<bool>>> =
            ae.as_ref().zip(ae_levels).map(|(ae, (threshold, _))| ae.iter().map(|m| cells_above(m, BANK_LEAVE_OUT * threshold)).collect());
        let ground = self.ground.take();
        let NormalModel::Bank { net, memory, weight, parts, .. } = &mut self.normal else { unreachable!() };
        *weight = 1.0;
        *parts = None;
        *memory = MemoryBank::learn(net, images, ground, leave_out.as_deref()).map(Box::new);
        let (Some(ae), Some((_, ae_normal))) = (ae, ae_levels) else {
            return Ok(Some(bank_alone(self.bank_maps(images, true)?, self.config())));
        };
        let bank = self.bank_maps(images, false)?;
        // The weight from the frames the bank had something to compare with (moved out and
        // back: hundreds of maps are not copied).
        let has: Vec<bool> = bank.iter().map(Option::is_some).collect();
        let present: Vec<Map> = bank.into_iter().flatten().collect();
        let bank_normal = if present.is_empty() { 0.0 } else { unsupervised_threshold(&present).1 };
        let w = if bank_normal > 0.0 { ae_normal / bank_normal } else { 1.0 };
        if let NormalModel::Bank { weight, .. } = &mut self.normal {
            *weight = w;
        }
        let mut present = present.into_iter();
        let bank: Vec<Option<Map>> = has.into_iter().map(|h| if h { present.next() } else { None }).collect();
        if fusion != Fusion::Union {
            return Ok(Some(fuse(ae, bank, fusion, w)));
        }
        let mean = fuse(ae.clone(), bank, Fusion::Mean, w);
        let learnt = self.learn_union(&ae, &mean);
        let maps = self.union_of(ae, mean, &learnt);
        if let NormalModel::Bank { parts, .. } = &mut self.normal {
            *parts = Some(Box::new(learnt));
        }
        Ok(Some(maps))
    }

    /// Each of the union's maps' baseline and threshold, learnt from the spread frames' maps as
    /// [`Detector::learn_baseline_from`] and the percentile rule learn them.
    fn learn_union(&self, ae: &[Map], mean: &[Map]) -> UnionParts {
        // The autoencoder's part learnt and held as the autoencoder alone is: the union keeps
        // what it keeps.
        let (ae_baseline, ae_threshold, _) = self.hold_autoencoder(ae, self.baseline_of(ae));
        let mean_baseline = self.baseline_of(mean);
        let Levels { threshold, normal, .. } = self.rule_levels(mean, mean_baseline.as_ref());
        UnionParts { ae_baseline, mean_baseline, scale: threshold / ae_threshold.max(f32::EPSILON), threshold, normal }
    }

    /// The percentile rule's threshold and normal level ([`unsupervised_threshold`]) on
    /// difference maps smoothed less `baseline` as scoring processes them, overlay pixels zeroed
    /// (so they do not set it); a critic's map is a probability, and its threshold stays the
    /// model's own.
    pub fn percentile_levels(&self, diffs: &[Map], baseline: Option<&Map>) -> (f32, f32) {
        let levels = self.rule_levels(diffs, baseline);
        (levels.threshold, levels.normal)
    }

    /// [`Detector::percentile_levels`] on the maps less the learnt baseline, for the
    /// autoencoder's own maps the threshold held where the footage is unlike the training and at
    /// the cap ([`Detector::autoencoder_held`]); as it is for a memory bank's maps and a
    /// critic's. On footage unlike the training with overlay text lines learnt, the baseline is
    /// first kept only on the rows of those lines ([`Detector::baseline_on_text_lines`]) and the
    /// threshold learnt on the maps less what is left of it. The usual error returned is the one
    /// with the whole baseline, which the health figures compare with the model's reference.
    pub fn learn_held_levels(&mut self, diffs: &[Map]) -> (f32, f32) {
        if self.uses_bank() || self.critic.is_some() {
            return self.percentile_levels(diffs, self.baseline_map.as_ref());
        }
        let learnt = self.baseline_map.take();
        let (baseline, threshold, normal) = self.hold_autoencoder(diffs, learnt);
        self.baseline_map = baseline;
        (threshold, normal)
    }

    /// The autoencoder's maps' `baseline` (learnt from them), threshold and usual error, held as
    /// [`Detector::learn_held_levels`] holds them: on footage unlike the training with text
    /// lines learnt, the baseline kept only on their rows ([`Detector::baseline_on_text_lines`])
    /// and the threshold learnt less what is left of it, then held
    /// ([`Detector::autoencoder_held`]). The usual error is the one with the whole baseline. For
    /// the autoencoder alone and the union's autoencoder part.
    fn hold_autoencoder(&self, diffs: &[Map], baseline: Option<Map>) -> (Option<Map>, f32, f32) {
        let levels = self.rule_levels(diffs, baseline.as_ref());
        match self.baseline_on_text_lines(baseline.as_ref(), &levels, diffs.len()) {
            Some(kept) => {
                let on_lines = self.rule_levels(diffs, Some(&kept));
                (Some(kept), self.autoencoder_held(&on_lines, diffs.len()), levels.normal)
            }
            None => (baseline, self.autoencoder_held(&levels, diffs.len()), levels.normal),
        }
    }

    /// `baseline` kept only on the rows that the overlay's text lines
    /// ([`Detector::overlay_lines`], grown by [`TEXT_LINE_GROWTH`]) reach, where the footage is
    /// unlike the training (usual error `levels.normal` above [`UNLIKE_TRAINING_RATIO`] × the
    /// reference, from enough frames: [`Detector::reference_for`]); None elsewhere, and without
    /// a baseline or learnt text lines. A place's median error over the footage is the
    /// camera's own (its text, its lamp) but also that of whatever the camera holds in view over
    /// most of it: on footage the model redraws badly everywhere, a debris field under an ROV
    /// holding station or debris over most of the picture, whose objects the whole baseline
    /// took away. The text's error is the one the baseline must still take: the motion-learnt
    /// overlay misses a line's changing figures.
    fn baseline_on_text_lines(&self, baseline: Option<&Map>, levels: &Levels, frames: usize) -> Option<Map> {
        if !unlike_training(levels.normal, self.reference_for(frames)?) {
            return None;
        }
        let lines = self.overlay_lines.as_ref().filter(|m| m.count() > 0)?;
        let b = baseline?;
        if (lines.width, lines.height) != (b.width, b.height) {
            return None;
        }
        // The rows within TEXT_LINE_GROWTH of a row holding a pixel of the lines: the rows the
        // lines grown by as many 3×3 dilations reach.
        let holds: Vec<bool> = lines.data.chunks(b.width).map(|row| row.iter().any(|&v| v)).collect();
        let reached = |y: usize| holds[y.saturating_sub(TEXT_LINE_GROWTH)..(y + TEXT_LINE_GROWTH + 1).min(b.height)].contains(&true);
        let mut kept = b.clone();
        for (y, out) in kept.data.chunks_mut(b.width).enumerate() {
            if !reached(y) {
                out.fill(0.0);
            }
        }
        Some(kept)
    }

    /// The percentile rule's levels, and the median cell's ([`levels`]), on the maps as
    /// [`Detector::percentile_levels`] takes them.
    fn rule_levels(&self, diffs: &[Map], baseline: Option<&Map>) -> Levels {
        use rayon::prelude::*;
        let maps: Vec<Map> = diffs.par_iter().map(|m| self.smoothed_less(m, baseline).without(self.exclude.as_ref())).collect();
        let levels = levels(&maps);
        if self.critic.is_some() {
            return Levels { threshold: self.settings.mask.threshold, ..levels };
        }
        levels
    }

    /// The threshold the percentile rule learnt on the autoencoder's maps (`levels`, from
    /// `frames` frames), held where the model has a reference and the frames are enough
    /// ([`Detector::reference_for`]): on footage unlike the training (usual error above
    /// [`UNLIKE_TRAINING_RATIO`] × the reference) at most the median cell's threshold, and
    /// everywhere at most the cap ([`Detector::threshold_cap`] × the reference). Where the
    /// model fits the footage its maps, less their baseline, are near zero in most cells, and
    /// the median cell says nothing of the seabed; where it redraws the footage badly every
    /// cell carries the seabed's error, and a frame whose objects fill more than a quarter of
    /// the cells (a debris field) set the rule's per-cell estimate with their own error. For
    /// the autoencoder alone and the union's autoencoder part; a memory bank's distances have
    /// no reference, and their mean with the difference keeps its own threshold.
    fn autoencoder_held(&self, levels: &Levels, frames: usize) -> f32 {
        let Some(r) = self.reference_for(frames) else {
            return levels.threshold;
        };
        let threshold = match levels.median_cell {
            Some(m) if unlike_training(levels.normal, r) => levels.threshold.min(threshold_of(m)),
            _ => levels.threshold,
        };
        threshold.min(self.threshold_cap * r)
    }

    /// The union's maps of the autoencoder's maps and their means with the bank's distances.
    fn union_of(&self, ae: Vec<Map>, mean: Vec<Map>, parts: &UnionParts) -> Vec<Map> {
        use rayon::prelude::*;
        ae.into_par_iter()
            .zip(mean)
            .map(|(a, m)| {
                let a = self.smoothed_less(&a, parts.ae_baseline.as_ref());
                let mut u = self.smoothed_less(&m, parts.mean_baseline.as_ref());
                u.data.iter_mut().zip(&a.data).for_each(|(x, y)| *x = x.max(parts.scale * y));
                u
            })
            .collect()
    }

    /// Learns the colour terms ([`Detector::learn_colours`]) and the baseline from frames spread
    /// over the footage (nearly all normal).
    pub fn learn_baseline(&mut self, frames: &[Frame]) -> Result<(), NoveltyError> {
        let cfg = self.config();
        let images: Vec<TrainImage> = frames.iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
        self.learn_baseline_images(&images)
    }

    /// [`Detector::learn_baseline`] from frames already at the model's input size.
    pub fn learn_baseline_images(&mut self, images: &[TrainImage]) -> Result<(), NoveltyError> {
        let refs: Vec<&TrainImage> = images.iter().collect();
        self.learn_colours(&refs);
        let learnt = self.learn_bank(&refs)?;
        if !self.settings.baseline || images.len() < 8 {
            return Ok(());
        }
        let diffs = match learnt {
            Some(d) => d,
            None => self.difference_maps(&refs)?,
        };
        self.learn_baseline_from(&diffs);
        Ok(())
    }

    /// The same from the difference maps of such frames (already computed for other uses).
    /// (The union's maps are less their parts' own baselines already.)
    pub fn learn_baseline_from(&mut self, diffs: &[Map]) {
        if self.union_parts().is_some() {
            return;
        }
        if let Some(b) = self.baseline_of(diffs) {
            self.baseline_map = Some(b);
        }
    }

    /// The baseline of such maps: each position's median smoothed difference (None without a
    /// baseline in the settings or from fewer than 8 maps).
    fn baseline_of(&self, diffs: &[Map]) -> Option<Map> {
        if !self.settings.baseline || diffs.len() < 8 {
            return None;
        }
        use rayon::prelude::*;
        let maps: Vec<Map> = diffs.par_iter().map(|d| box_blur(d, self.settings.smooth)).collect();
        median_map(&maps)
    }

    /// Difference maps (model size, 0–255) of a batch of images at the model's input size,
    /// computed on the fast path, images in parallel.
    /// Taken 16 at a time: an input and its reconstruction as f32 are 8 times the image, and
    /// the 40–48 frames spread over a stretch or a video at once were the review's peak memory.
    pub fn difference_maps(&self, images: &[&TrainImage]) -> Result<Vec<Map>, NoveltyError> {
        match &self.normal {
            NormalModel::Autoencoder => self.autoencoder_maps(images),
            NormalModel::Bank { fusion: Fusion::BankAlone, .. } => Ok(bank_alone(self.bank_maps(images, true)?, self.config())),
            NormalModel::Bank { fusion: Fusion::Union, weight, parts, .. } => {
                let parts = parts.as_ref().ok_or_else(|| NoveltyError::Data("the union has not been learnt from the footage".into()))?;
                let ae = self.autoencoder_maps(images)?;
                let mean = fuse(ae.clone(), self.bank_maps(images, false)?, Fusion::Mean, *weight);
                Ok(self.union_of(ae, mean, parts))
            }
            NormalModel::Bank { fusion, weight, .. } => {
                Ok(fuse(self.autoencoder_maps(images)?, self.bank_maps(images, false)?, *fusion, *weight))
            }
        }
    }

    /// The memory bank's distance maps at the model's size, with the colour rarity when asked;
    /// None for a frame the bank has nothing to compare with ([`MemoryBank::distances`]).
    fn bank_maps(&self, images: &[&TrainImage], rarity: bool) -> Result<Vec<Option<Map>>, NoveltyError> {
        use rayon::prelude::*;
        let cfg = self.config();
        let NormalModel::Bank { net, memory, .. } = &self.normal else {
            return Err(NoveltyError::Data("no memory bank".into()));
        };
        let memory = memory.as_ref().ok_or_else(|| NoveltyError::Data("the memory bank has not been learnt from the footage".into()))?;
        Ok(images
            .par_iter()
            .map(|img| {
                let cells = memory.distances(&describe(net, img), img.time_s)?;
                let mut d = upsample(&cells, cfg.width, cfg.height);
                if let (true, Some(r), Some(w)) = (rarity, &self.rarity, self.settings.rarity) {
                    r.add_to(&mut d, img, w);
                }
                Some(d)
            })
            .collect())
    }

    /// The autoencoder's difference maps (or its critic's probabilities).
    fn autoencoder_maps(&self, images: &[&TrainImage]) -> Result<Vec<Map>, NoveltyError> {
        use rayon::prelude::*;
        let cfg = self.config();
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(DIFFERENCE_CHUNK) {
            let xs: Vec<Vec<f32>> = chunk.iter().map(|i| i.to_unit().collect()).collect();
            let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
            match &self.critic {
                Some(critic) => {
                    // The critic was trained on reconstructions at the model's size.
                    let ys = self.fast.forward_batch(&refs);
                    let inputs: Vec<Vec<f32>> = xs.par_iter().zip(&ys).map(|(x, y)| critic_planes(x, y, cfg.width * cfg.height)).collect();
                    let ps = critic.probabilities_batch(&inputs, cfg.width, cfg.height);
                    out.extend(ps.into_iter().map(|p| Map {
                        width: cfg.width,
                        height: cfg.height,
                        data: p.into_iter().map(|v| v * 100.0).collect(),
                    }));
                }
                None => {
                    let ys = self.fast.reconstruct_batch(&refs);
                    let maps: Vec<Map> = xs.par_iter().zip(&ys).zip(chunk).map(|((a, b), img)| self.difference_of(a, b, img)).collect();
                    out.extend(maps);
                }
            }
        }
        Ok(out)
    }

    /// The same through the candle model (reference; slower), the picture reflected beyond its
    /// edges as the fast path reflects it ([`FastAe::reconstruct_batch`]).
    pub fn difference_maps_candle(&self, images: &[&TrainImage]) -> Result<Vec<Map>, NoveltyError> {
        if self.config().inpaint.is_some() {
            return Err(NoveltyError::Data("the candle reference does not inpaint: use difference_maps".into()));
        }
        let c = NoveltyError::Candle;
        let x = batch_tensor(images, &self.device).map_err(c)?;
        let y = self.model.forward_reflected(&x, self.fast.border()).map_err(c)?;
        let xs = x.flatten_from(1).map_err(c)?.to_vec2::<f32>().map_err(c)?;
        let ys = y.flatten_from(1).map_err(c)?.to_vec2::<f32>().map_err(c)?;
        Ok(xs.iter().zip(&ys).zip(images).map(|((a, b), img)| self.difference_of(a, b, img)).collect())
    }

    /// The difference map of an image against a reference image of the same size in place of
    /// the model's reconstruction (e.g. the same frame rendered without its objects: what a
    /// perfect reconstruction would be), computed as [`Detector::difference_maps`] computes it
    /// from a reconstruction, colour rarity included when learnt.
    pub fn difference_between(&self, image: &TrainImage, reference: &TrainImage) -> Result<Map, NoveltyError> {
        let cfg = self.config();
        for (what, i) in [("image", image), ("reference", reference)] {
            if (i.width, i.height) != (cfg.width, cfg.height) {
                return Err(NoveltyError::Data(format!(
                    "{what} is {}x{}, the model takes {}x{}",
                    i.width, i.height, cfg.width, cfg.height
                )));
            }
        }
        let x: Vec<f32> = image.to_unit().collect();
        let y: Vec<f32> = reference.to_unit().collect();
        Ok(self.difference_of(&x, &y, image))
    }

    /// The difference map of an input (unit planar) and its reconstruction, with the image's
    /// distance from each place's usual colour, its contrast with its surround and its colour
    /// rarity added when learnt.
    fn difference_of(&self, input: &[f32], recon: &[f32], img: &TrainImage) -> Map {
        let cfg = self.config();
        let mut d = difference(input, recon, cfg.width, cfg.height, self.settings.chroma);
        let place = self.place_colour.as_ref().zip(self.settings.place_colour);
        let surround = self.surround.as_ref().zip(self.settings.surround);
        if place.is_some() || surround.is_some() {
            let planes = super::place_colour::smoothed(img);
            if let Some((p, w)) = place {
                p.add_to(&mut d, &planes, w);
            }
            if let Some((s, w)) = surround {
                s.add_to(&mut d, &planes, w);
            }
        }
        if let (Some(r), Some(w)) = (&self.rarity, self.settings.rarity) {
            r.add_to(&mut d, img, w);
        }
        d
    }

    /// Finds burned-in overlays in frames spread over the footage and excludes them from
    /// scoring (see [`overlay_exclusion`]). Returns the excluded fraction of the picture.
    pub fn learn_overlay(&mut self, frames: &[Frame]) -> f64 {
        self.learn_overlay_from(&greys_of(frames))
    }

    /// The same from the frames' grey images ([`grey_of`]), for callers that do not keep the
    /// frames themselves.
    pub fn learn_overlay_from(&mut self, greys: &[Grey]) -> f64 {
        let (w, h) = (self.config().width, self.config().height);
        (self.exclude, self.overlay_lines) = overlay_and_lines_from_greys(greys, w, h);
        self.exclude.as_ref().map_or(0.0, |m| m.count() as f64 / (w * h) as f64)
    }

    /// Scores frames (any size; resized to the model's input), boxes in the frames' pixels.
    pub fn score(&self, frames: &[Frame]) -> Result<Vec<ScoredFrame>, NoveltyError> {
        self.score_for(frames, None)
    }

    /// Scores frames with boxes in the pixels of a `source` size (width, height): for frames the
    /// decoder already scaled down to the model's input.
    pub fn score_for(&self, frames: &[Frame], source: Option<(u32, u32)>) -> Result<Vec<ScoredFrame>, NoveltyError> {
        if frames.is_empty() {
            return Ok(Vec::new());
        }
        use rayon::prelude::*;
        let cfg = self.config();
        let images: Vec<TrainImage> = frames.par_iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        let maps = self.difference_maps(&refs)?;
        // Post-processing (smoothing, baseline, morphology, components) per frame in parallel.
        Ok(frames
            .par_iter()
            .zip(maps.par_iter())
            .map(|(f, m)| {
                let (w, h) = source.unwrap_or((f.width, f.height));
                self.score_map(f.index, f.time_s, m, w, h)
            })
            .collect())
    }

    /// Boxes and score of one difference map for a `src_w`×`src_h` frame.
    pub fn score_map(&self, index: u64, time_s: f64, diff: &Map, src_w: u32, src_h: u32) -> ScoredFrame {
        let map = self.anomaly_map(diff);
        let (_, boxes) = detect(&map, self.exclude.as_ref(), &self.settings.mask, src_w, src_h);
        // A smoothed map needs no further averaging against single hot pixels.
        let score = if self.settings.smooth > 0 { plain_max(&map, self.exclude.as_ref()) } else { robust_max(&map, self.exclude.as_ref()) };
        let open = (map.width * map.height - self.exclude.as_ref().map_or(0, Mask::count)).max(1);
        let above_threshold = map.above(self.settings.mask.threshold, self.exclude.as_ref()).count() as f32 / open as f32;
        ScoredFrame { index, time_s, score, anomalous: !boxes.is_empty(), boxes, above_threshold }
    }
}

/// The autoencoder's maps combined with the bank's distances × `weight` as `fusion` says (the
/// mean or the larger; the union's is its mean part); a frame without a distance (nothing to
/// compare with) keeps the autoencoder's map.
fn fuse(mut ae: Vec<Map>, bank: Vec<Option<Map>>, fusion: Fusion, weight: f32) -> Vec<Map> {
    for (a, b) in ae.iter_mut().zip(&bank) {
        let Some(b) = b else { continue };
        match fusion {
            Fusion::Max => a.data.iter_mut().zip(&b.data).for_each(|(x, y)| *x = x.max(weight * y)),
            Fusion::Mean | Fusion::BankAlone | Fusion::Union => {
                a.data.iter_mut().zip(&b.data).for_each(|(x, y)| *x = 0.5 * (*x + weight * y))
            }
        }
    }
    ae
}

/// The bank's maps alone, a frame without a distance a zero map.
fn bank_alone(bank: Vec<Option<Map>>, cfg: &AeConfig) -> Vec<Map> {
    bank.into_iter()
        .map(|b| b.unwrap_or_else(|| Map { width: cfg.width, height: cfg.height, data: vec![0.0; cfg.width * cfg.height] }))
        .collect()
}

/// Burned-in overlays (text, logos) as a mask at `w`×`h`, from frames spread over the footage:
/// the static regions of their grey images, found at the frames' own resolution (thin glyph
/// strokes blur into the moving seabed once downscaled) and then reduced to `w`×`h`, a model
/// pixel excluded when any of its source pixels is, grown by [`OVERLAY_MARGIN`] and taken to
/// the picture's edge where it comes within [`OVERLAY_EDGE_SLIVER`] of it. More
/// than a quarter of the picture found static is not trusted (a camera that did not move makes
/// everything look static).
pub fn overlay_exclusion(frames: &[Frame], w: usize, h: usize) -> Option<Mask> {
    overlay_from_greys(&greys_of(frames), w, h)
}

/// [`overlay_exclusion`] and the overlay's text lines ([`Detector::overlay_lines`]).
pub fn overlay_and_lines(frames: &[Frame], w: usize, h: usize) -> (Option<Mask>, Option<Mask>) {
    overlay_and_lines_from_greys(&greys_of(frames), w, h)
}

/// The frames' grey images ([`grey_of`]), in parallel.
fn greys_of(frames: &[Frame]) -> Vec<Grey> {
    use rayon::prelude::*;
    frames.par_iter().map(grey_of).collect()
}

/// A frame's grey image (BT.601 luma, rounded), as the overlay search reads it.
pub fn grey_of(f: &Frame) -> Grey {
    Grey {
        width: f.width as usize,
        height: f.height as usize,
        data: f.rgb.chunks_exact(3).map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32).round() as u8).collect(),
    }
}

/// [`overlay_exclusion`] from grey images (those of the first one's size).
pub fn overlay_from_greys(greys: &[Grey], w: usize, h: usize) -> Option<Mask> {
    let (stat, size) = static_edges_of(greys)?;
    overlay_at_model_size(text_lines(&stat, 0), size, w, h)
}

/// The overlay's mask ([`overlay_from_greys`]) and its text lines found over bands of rows
/// ([`Detector::overlay_lines`]), from one search of the grey images for static edges.
pub fn overlay_and_lines_from_greys(greys: &[Grey], w: usize, h: usize) -> (Option<Mask>, Option<Mask>) {
    let Some((stat, size)) = static_edges_of(greys) else {
        return (None, None);
    };
    (overlay_at_model_size(text_lines(&stat, 0), size, w, h), overlay_at_model_size(text_lines(&stat, TEXT_LINE_BAND), size, w, h))
}

/// The static edges ([`static_edges`]) of the grey images of the first one's size, and that size.
fn static_edges_of(greys: &[Grey]) -> Option<(Mask, (usize, usize))> {
    let first = greys.first()?;
    let size = (first.width, first.height);
    if greys.iter().all(|g| (g.width, g.height) == size) {
        return static_edges(greys).map(|s| (s, size));
    }
    let same: Vec<Grey> = greys.iter().filter(|g| (g.width, g.height) == size).cloned().collect();
    static_edges(&same).map(|s| (s, size))
}

/// An overlay found at the frames' `size` taken to the model's `w`×`h` as
/// [`overlay_exclusion`] takes it; None when it is empty or covers more than a quarter of the
/// picture.
fn overlay_at_model_size(full: Mask, (fw, fh): (usize, usize), w: usize, h: usize) -> Option<Mask> {
    let frac = full.count() as f64 / (fw * fh) as f64;
    if frac == 0.0 || frac > 0.25 {
        return None;
    }
    let mut m = full.shrink_any(w, h);
    for _ in 0..OVERLAY_MARGIN {
        m = m.dilate();
    }
    Some(m.to_edges_within(OVERLAY_EDGE_SLIVER))
}

/// Rows on either side of a row whose static edge pixels count towards its text line, for
/// [`Detector::overlay_lines`]: J-EDI's bottom lines hold short fixed labels between changing
/// figures, too few static pixels in any one row. (As the overlay itself it covered objects
/// beside the text: docs/results/2026-12-24-baseline-trials.md.)
pub const TEXT_LINE_BAND: usize = 2;

/// How far (model pixels) [`Detector::overlay_lines`] is grown before the rows it reaches keep
/// the baseline: the smoothed error of a glyph reaches a few rows beyond it.
pub const TEXT_LINE_GROWTH: usize = 4;

/// Pixels (at the size the overlay is wanted, the model's) around burned-in text also left
/// out: the autoencoder smears a glyph's error over the rows between and under the text lines
/// (its bottleneck is a cell of 8 model pixels), where it was boxed as anomalous and, being
/// the largest error in the frame, raised the footage's percentile threshold.
pub const OVERLAY_MARGIN: usize = 8;

/// A sliver of picture at most this wide (model pixels) between the grown overlay mask and the
/// picture's edge is left out too: under text burned in near an edge the glyphs' smear and the
/// autoencoder's error at the edge meet, and the strip was boxed as anomalous (J-EDI frames:
/// the rows under the last line of text); a strip that narrow holds no object worth a box
/// that is not cut by the edge anyway. Two bottleneck cells (chosen against 12 and 24 on
/// J-EDI's train/ frames: docs/results/2026-12-24-overlay-edge.md).
pub const OVERLAY_EDGE_SLIVER: usize = 2 * OVERLAY_MARGIN;

/// The shipped model's [`DetectorSettings::reference_normal_error`]: the largest usual error
/// it has on the validation dives val-1…4 (reviewed with `--model models/default.safetensors`,
/// `review.json`'s `normal_error`; docs/results/2026-12-18-health.md), measured again when the
/// picture came to be reflected beyond its edges for scoring (docs/results/2026-12-25-reflected-edges.md).
pub const SHIPPED_REFERENCE_NORMAL_ERROR: f32 = 27.0;

/// The percentile rule's threshold is held at most this many times the model's reference
/// usual error ([`Detector::autoencoder_held`]). Where the model redraws the seabed badly (real
/// cameras, other water, fine bright texture) the rule's percentiles are set by specks and
/// texture all over the picture, which the mask's opening removes anyway, and its margin over
/// them put the threshold above objects standing out plainly in the map; an error this far
/// above the worst usual error of footage the model fits is nothing it knows as seabed.
/// Footage the model fits keeps the rule's own threshold, well below it. For the autoencoder's
/// difference, alone or as the union's part (not the memory bank's distances, which have no
/// reference; their mean with the difference keeps its own threshold). Chosen on J-EDI's `train/`
/// frames against 2.5, 3.5 and 4 (3: docs/results/2026-12-24-threshold-cap.md), and again
/// with the place colour and the surround in the difference, on the third of `train/` and
/// the synth validation dives against 2.5 and 3 (docs/results/2026-12-25-threshold-cap-again.md).
pub const THRESHOLD_CAP_REFERENCES: f32 = 2.75;

/// The fewest frames a threshold is held at the cap from ([`Detector::reference_for`]): as
/// many as a fit needs (`selffit::MIN_FIT_FRAMES`). A handful of frames is not fitted, and the
/// overlay learnt from them misses the text that changes (a depth's figures): a held threshold
/// let the text's error through (five-frame pieces of J-EDI's `train/`: 65.7 % of boxes found
/// against 25.2 %, but detections on the overlay in 11.8 % of frames against 0.9 %;
/// docs/results/2026-12-25-short-inputs.md).
pub const THRESHOLD_CAP_MIN_FRAMES: usize = 8;

/// A footage's usual error above this many times the model's reference is footage unlike its
/// training (chosen between our validation dives, at most 1.0×, and the real J-EDI frames of
/// Trash-ICRA19 val/, 1.5× and more).
pub const UNLIKE_TRAINING_RATIO: f32 = 1.4;

/// A usual error `normal` from footage unlike the training of a model whose reference is
/// `reference` ([`UNLIKE_TRAINING_RATIO`]), as the threshold's holds test it.
fn unlike_training(normal: f32, reference: f32) -> bool {
    normal > UNLIKE_TRAINING_RATIO * reference
}

/// Colour weight of new detectors' difference: objects differ from the seabed more in colour
/// than in brightness; 4 was chosen against the plain RGB mean and other weights on the
/// validation dives (docs/results/).
pub const DEFAULT_CHROMA: f32 = 4.0;

/// Images whose reconstructions [`Detector::difference_maps`] holds at once (the review's batch).
pub const DIFFERENCE_CHUNK: usize = 16;

/// The shipped default weights.
pub const SHIPPED_NAME: &str = "models/default.safetensors";
pub static SHIPPED: &[u8] = include_bytes!("../../models/default.safetensors");

/// Cells of the frames a memory bank is learnt from are left out of it (with the cells around
/// them) where the autoencoder's difference reaches this share of its own threshold on those
/// frames: what the autoencoder already finds there (an object, or a debris field's cans seen
/// again and again) must not become the neighbour that makes the same kind of object normal.
/// Below the threshold, to take in the object's fainter parts; not far below, where the
/// seabed's own texture starts to go.
pub const BANK_LEAVE_OUT: f32 = 0.75;

/// Frames to look for overlays in.
pub const OVERLAY_SAMPLE_FRAMES: usize = 40;

/// The highest value of the map outside `exclude`.
pub fn plain_max(map: &Map, exclude: Option<&Mask>) -> f32 {
    map.data.iter().enumerate().filter(|(i, _)| !exclude.is_some_and(|e| e.data[*i])).map(|(_, &v)| v).fold(0.0f32, f32::max)
}

/// The highest 3×3 mean of the map outside `exclude` (a single hot pixel does not count).
pub fn robust_max(map: &Map, exclude: Option<&Mask>) -> f32 {
    let (w, h) = (map.width, map.height);
    let mut best = 0.0f32;
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            if exclude.is_some_and(|e| e.data[y * w + x]) {
                continue;
            }
            let mut s = 0.0;
            for yy in y - 1..=y + 1 {
                for xx in x - 1..=x + 1 {
                    s += map.data[yy * w + xx];
                }
            }
            best = best.max(s / 9.0);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mean of a map over its outermost `band` rows and columns, over the mean of the rest.
    fn edge_over_middle(m: &Map, band: usize) -> f32 {
        let (mut edge, mut middle) = ((0.0f64, 0usize), (0.0f64, 0usize));
        for y in 0..m.height {
            for x in 0..m.width {
                let at_edge = x < band || y < band || x >= m.width - band || y >= m.height - band;
                let e = if at_edge { &mut edge } else { &mut middle };
                e.0 += m.at(x, y) as f64;
                e.1 += 1;
            }
        }
        ((edge.0 / edge.1 as f64) / (middle.0 / middle.1 as f64)) as f32
    }

    /// The shipped model redraws the picture's edge about as well as its middle once the picture
    /// is reflected beyond it: through the convolutions' zero padding alone, the outermost rows
    /// and columns of a plain seabed came back with several times the middle's difference, and
    /// objects were boxed along the picture's edge where there were none (a fouled pipe's ends
    /// in 38 of a normal-only dive's 39 boxes).
    #[test]
    fn the_pictures_edge_is_redrawn_as_well_as_its_middle() {
        let det = Detector::shipped().unwrap();
        let (w, h) = (det.config().width, det.config().height);
        let seabed: Vec<TrainImage> = (0..4)
            .map(|t| {
                TrainImage::painted(w, h, t as f64, |x, y| {
                    let v = 12.0 * (((x + 7 * t) as f32 * 0.21).sin() * ((y + 3 * t) as f32 * 0.17).cos())
                        + 6.0 * (((x * 3 + y * 5 + 11 * t) as f32) * 0.05).sin();
                    [60.0 + v, 110.0 + v, 105.0 + 0.8 * v]
                })
            })
            .collect();
        let refs: Vec<&TrainImage> = seabed.iter().collect();
        let xs: Vec<Vec<f32>> = seabed.iter().map(|i| i.to_unit().collect()).collect();
        let xr: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let zero_padded: Vec<Map> =
            det.fast.forward_batch(&xr).iter().zip(&xs).zip(&seabed).map(|((y, x), img)| det.difference_of(x, y, img)).collect();
        let reflected = det.difference_maps(&refs).unwrap();
        let mean = |maps: &[Map]| maps.iter().map(|m| edge_over_middle(m, 2)).sum::<f32>() / maps.len() as f32;
        let (zero, reflect) = (mean(&zero_padded), mean(&reflected));
        assert!(zero > 1.5, "zero padding redraws the edge worse (else the test shows nothing): {zero}");
        assert!(reflect < 1.4 && reflect < 0.8 * zero, "the reflected edge is redrawn nearly as the middle: {reflect} against {zero}");
    }

    /// A tuning changes only what it names: the default leaves the shipped detector's settings
    /// as they are; `off` takes a term out, a weight replaces it, a rarity of 0 is none.
    #[test]
    fn a_tuning_changes_the_terms_it_names_and_nothing_else() {
        let shipped = Detector::shipped().unwrap();
        let mut det = Detector::shipped().unwrap();
        DetectorTuning::default().apply(&mut det);
        assert_eq!(det.settings, shipped.settings);
        assert_eq!((det.threshold_scale, det.threshold_cap), (1.0, THRESHOLD_CAP_REFERENCES));
        let w = ExcessWeight { weight: 20.0, over: 2.5 };
        let tuning = DetectorTuning {
            threshold_scale: 0.8,
            threshold_cap: Some(2.5),
            rarity: Some(0.0),
            place_colour: TermChoice::Off,
            surround: TermChoice::Weight(w),
            min_peak: Some(24.0),
        };
        assert!(!tuning.is_none());
        tuning.apply(&mut det);
        let mut expected = shipped.settings.clone();
        (expected.rarity, expected.place_colour, expected.surround) = (None, None, Some(w));
        expected.mask.min_peak = 24.0;
        assert_eq!(det.settings, expected);
        assert_eq!((det.threshold_scale, det.threshold_cap), (0.8, 2.5));
        let mut again = Detector::shipped().unwrap();
        DetectorTuning { rarity: Some(2.0), ..DetectorTuning::default() }.apply(&mut again);
        assert_eq!(again.settings.rarity, Some(2.0));
        assert_eq!((again.settings.place_colour, again.settings.surround), (shipped.settings.place_colour, shipped.settings.surround));
    }

    /// What a detector learnt from one footage comes back whole after it learnt from another:
    /// a stretch whose learning fails keeps the previous stretch's overlay, baseline and colour
    /// terms (each place's usual colour and surround included, since 2026-12-25), and the same
    /// image then gets the same difference as before.
    #[test]
    fn restoring_what_was_learnt_gives_the_same_difference_as_before() {
        let mut det = Detector::shipped().unwrap();
        let cfg = det.config().clone();
        let frame = |t: usize, shade: f32, patch: bool| {
            TrainImage::painted(cfg.width, cfg.height, t as f64, |x, y| {
                if patch && (100..110).contains(&x) && (60..70).contains(&y) {
                    return [230.0, 225.0, 200.0];
                }
                let v = 8.0 * ((x + 5 * t) as f32 * 0.3).sin() + 6.0 * ((y + t) as f32 * 0.2).cos();
                [shade + v, shade + 20.0 + v, shade + 30.0 + v]
            })
        };
        let footage = |shade: f32| -> Vec<TrainImage> { (0..10).map(|t| frame(t, shade, false)).collect() };
        let (dark, pale) = (footage(40.0), footage(150.0));
        // A pale patch on the dark seabed: each colour term scores it.
        let probe = frame(3, 40.0, true);
        det.learn_baseline_images(&dark).unwrap();
        assert!(det.place_colour.is_some() && det.surround.is_some() && det.rarity.is_some(), "the colour terms are learnt");
        let before = det.difference_maps(&[&probe]).unwrap().remove(0);
        let kept = det.learnt();
        det.learn_baseline_images(&pale).unwrap();
        assert!(det.difference_maps(&[&probe]).unwrap()[0].data != before.data, "learning from other footage changes the map");
        for term in 0..3 {
            let mut part = kept.clone();
            match term {
                0 => part.rarity = None,
                1 => part.place_colour = None,
                _ => part.surround = None,
            }
            det.restore(part);
            assert!(det.difference_maps(&[&probe]).unwrap()[0].data != before.data, "colour term {term} counts in the map");
        }
        det.restore(kept);
        assert!(det.difference_maps(&[&probe]).unwrap()[0].data == before.data, "restored, the map is the one before");
    }

    /// On footage the model redraws badly everywhere, an object the camera holds in view in
    /// every frame is its place's usual error, and the whole baseline took it away. With the
    /// overlay's text lines learnt the baseline stays only on their rows: the object stands
    /// above the threshold and the text line, whose changing figures the overlay can miss,
    /// stays below it. Footage like the training, and footage without learnt text lines, keep
    /// the whole baseline; the usual error reported is the whole baseline's either way. Until
    /// 2026-12-25 J-EDI debris under an ROV holding station lost its boxes to the baseline
    /// (obj1626 of `train/`: 56.6 % found).
    #[test]
    fn objects_held_in_view_on_footage_unlike_the_training_are_not_taken_away_as_baseline() {
        let (w, h) = (224, 224);
        let (can, text) = (115 * w + 105, 7 * w + 100);
        // Seabed error that changes from frame to frame (a moving camera), an object at one
        // place in every frame, a line of text in rows 4–9.
        let maps: Vec<Map> = (0..12)
            .map(|t| {
                let mut m =
                    Map { width: w, height: h, data: (0..w * h).map(|i| 20.0 + ((i * 7 + t * 13 + i / w * 3) % 17) as f32).collect() };
                for y in 100..130 {
                    m.data[y * w + 90..y * w + 120].iter_mut().for_each(|v| *v = 200.0);
                }
                for y in 4..10 {
                    m.data[y * w + 20..y * w + 200].iter_mut().for_each(|v| *v = 180.0);
                }
                m
            })
            .collect();
        let mut lines = Mask::new(w, h);
        for y in 4..10 {
            lines.data[y * w + 20..y * w + 200].iter_mut().for_each(|v| *v = true);
        }
        let mut det = Detector::shipped().unwrap();
        det.exclude = None;
        // The threshold and what is above it at the object and on the text, as a review learns them.
        let learn = |det: &mut Detector| {
            det.learn_baseline_from(&maps);
            let (t, normal) = det.learn_held_levels(&maps);
            let a = det.anomaly_map(&maps[0]);
            (normal, a.data[can] > t, a.data[text] > t)
        };
        det.settings.reference_normal_error = None;
        let (normal, can_above, _) = learn(&mut det);
        assert!(!can_above, "the whole baseline takes the object away (else the test shows nothing)");
        det.settings.reference_normal_error = Some(normal / (UNLIKE_TRAINING_RATIO * 1.05));
        det.overlay_lines = Some(lines.clone());
        assert_eq!(learn(&mut det), (normal, true, false), "unlike the training: the object above, the text below");
        det.overlay_lines = None;
        assert_eq!(learn(&mut det), (normal, false, false), "without learnt text lines the whole baseline stays");
        det.overlay_lines = Some(lines);
        det.settings.reference_normal_error = Some(normal / (UNLIKE_TRAINING_RATIO * 0.95));
        assert_eq!(learn(&mut det), (normal, false, false), "like the training the whole baseline stays");
    }

    /// A debris field on footage the model redraws badly (real cameras): objects in 24 of the
    /// 64 cells, at the same places in every frame, so that per place, per frame and at the
    /// cells' upper quartile the percentile rule takes them for the normal level and the
    /// threshold sits above them. Unlike the training, the threshold is held at the median
    /// cell's; footage like the training, or too few frames, keep the rule's own; the usual error
    /// the health figures report is the rule's either way. Until 2026-12-24 J-EDI's debris
    /// fields were thresholded above their cans (obj1658: 271 of 345 boxes found).
    #[test]
    fn a_debris_field_on_footage_unlike_the_training_is_thresholded_below_its_objects() {
        use crate::novelty::threshold::{CELL_GRID, MEDIAN_CELL_MIN_FRAMES};
        let (w, h) = (224, 224);
        let field = |frames: usize| -> Vec<Map> {
            (0..frames)
                .map(|_| {
                    let mut m = Map { width: w, height: h, data: (0..w * h).map(|i| ((i + i / w) % 10) as f32).collect() };
                    for cy in 0..CELL_GRID {
                        for cx in (0..CELL_GRID).filter(|cx| (cx + 2 * cy) % 8 < 3) {
                            let (x0, y0) = (cx * w / CELL_GRID + 6, cy * h / CELL_GRID + 6);
                            for y in y0..y0 + 16 {
                                m.data[y * w + x0..y * w + x0 + 16].iter_mut().for_each(|v| *v = 150.0);
                            }
                        }
                    }
                    m
                })
                .collect()
        };
        let maps = field(MEDIAN_CELL_MIN_FRAMES);
        let mut det = Detector::shipped().unwrap();
        det.exclude = None;
        det.settings.reference_normal_error = None;
        let (own, normal) = det.learn_held_levels(&maps);
        assert!(own >= 150.0, "the rule alone thresholds above the objects (else the test shows nothing): {own}");
        let unlike = normal / (UNLIKE_TRAINING_RATIO * 1.05);
        assert!(THRESHOLD_CAP_REFERENCES * unlike > own, "the cap alone would not move it");
        det.settings.reference_normal_error = Some(unlike);
        let (held, normal_held) = det.learn_held_levels(&maps);
        assert!(held < 100.0, "held below the objects: {held}");
        assert_eq!(normal_held, normal, "the usual error reported is the rule's own");
        det.settings.reference_normal_error = Some(normal / (UNLIKE_TRAINING_RATIO * 0.95));
        assert_eq!(det.learn_held_levels(&maps).0, own, "footage like the training keeps the rule's threshold");
        det.settings.reference_normal_error = Some(unlike);
        let few = field(MEDIAN_CELL_MIN_FRAMES - 1);
        assert_eq!(det.learn_held_levels(&few).0, det.percentile_levels(&few, None).0, "too few frames keep it too");
    }

    /// The fused map stays on the autoencoder's scale: its normal level on the footage is the
    /// autoencoder's own, so the health check's comparison with the shipped model's reference
    /// holds. (Summed, it was twice that, and a review with the bank warned "footage unlike the
    /// detector's training" on 36 of 42 J-EDI sequences against 24 without it.)
    #[test]
    fn the_autoencoder_with_the_bank_keeps_the_autoencoder_s_normal_level() {
        let mut det = Detector::shipped().unwrap();
        let (w, h) = (det.config().width, det.config().height);
        let images: Vec<TrainImage> = (0..12)
            .map(|t| {
                TrainImage::painted(w, h, t as f64, |x, y| {
                    let v = 90.0 + 30.0 * (((x + 5 * t) as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
                    [v * 0.6, v * 0.9, v * 0.8]
                })
            })
            .collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        let ae = unsupervised_threshold(&det.difference_maps(&refs).unwrap()).1;
        det.normal = NormalModel::shipped_bank(Fusion::Mean).unwrap();
        let learnt = det.learn_bank(&refs).unwrap().expect("maps with the bank");
        let maps = det.difference_maps(&refs).unwrap();
        assert_eq!(learnt, maps, "the maps learning returns are the ones scoring gives");
        let fused = unsupervised_threshold(&maps).1;
        assert!((fused - ae).abs() <= 0.25 * ae, "autoencoder {ae}, fused {fused}");
    }

    /// A can seen twice 18 s apart (a debris field): a bank that keeps both makes each the
    /// other's nearest neighbour; the cells the autoencoder already finds are left out of the
    /// bank, and the can stays as far from everything as a can seen once.
    #[test]
    fn an_object_the_autoencoder_finds_is_not_made_normal_by_its_twin_in_the_bank() {
        let mut det = Detector::shipped().unwrap();
        let (w, h) = (det.config().width, det.config().height);
        let disc = |t: usize, x: usize, y: usize| match t {
            1 | 10 => (x as f32 - 152.0).powi(2) + (y as f32 - 128.0).powi(2) < 400.0,
            _ => false,
        };
        let images: Vec<TrainImage> = (0..12)
            .map(|t| {
                TrainImage::painted(w, h, 2.0 * t as f64, |x, y| {
                    let v = 90.0 + 30.0 * (((x + 7 * t) as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
                    if disc(t, x, y) {
                        [200.0, 40.0, 30.0]
                    } else {
                        [v * 0.6, v * 0.9, v * 0.8]
                    }
                })
            })
            .collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        det.learn_colours(&refs);
        det.normal = NormalModel::shipped_bank(Fusion::Mean).unwrap();
        let contrast = |m: &Map| {
            let (mut o, mut no, mut b, mut nb) = (0.0f64, 0usize, 0.0f64, 0usize);
            for y in 0..h {
                for x in 0..w {
                    if disc(10, x, y) {
                        (o, no) = (o + m.data[y * w + x] as f64, no + 1);
                    } else if (x as f32 - 152.0).abs() > 40.0 || (y as f32 - 128.0).abs() > 40.0 {
                        (b, nb) = (b + m.data[y * w + x] as f64, nb + 1);
                    }
                }
            }
            (o / no as f64, b / nb as f64)
        };
        det.learn_bank(&refs).unwrap().expect("maps");
        let (object, seabed) = contrast(det.bank_maps(&refs[10..11], false).unwrap()[0].as_ref().expect("a distance"));
        assert!(object > 8.0 * seabed, "twin left out: object {object}, seabed {seabed}");
        // The same bank keeping every cell: the twin is far nearer than anything else was.
        let NormalModel::Bank { net, memory, .. } = &mut det.normal else { unreachable!() };
        *memory = MemoryBank::learn(net, &refs, None, None).map(Box::new);
        let (kept, _) = contrast(det.bank_maps(&refs[10..11], false).unwrap()[0].as_ref().expect("a distance"));
        assert!(object > 2.5 * kept, "twin left out: object {object}; kept: {kept}");
    }

    /// Footage whose spread frames all saw one ground (a camera hovering over a debris field):
    /// by time alone the object in view is its own neighbour in every frame seen more than 3 s
    /// away and scores as the seabed does; with the views known, its own ground is left out and
    /// the seabed around it (other places of the same frames) is what it is compared with.
    #[test]
    fn an_object_a_hovering_camera_keeps_in_view_is_not_its_own_neighbour() {
        use crate::novelty::bank::View;
        let mut det = Detector::shipped().unwrap();
        let (w, h) = (det.config().width, det.config().height);
        let inside = |x: usize, y: usize| (96..128).contains(&x) && (96..128).contains(&y);
        // Five frames 2 s apart: every cell fits in the bank (no sample left out).
        let images: Vec<TrainImage> = (0..5)
            .map(|t| {
                TrainImage::painted(w, h, 2.0 * t as f64, |x, y| {
                    let v = 90.0 + 30.0 * ((x as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
                    // The object: a fine checker in the seabed's own colours (not rare by colour).
                    let v = if inside(x, y) {
                        if (x / 2 + y / 2) % 2 == 0 {
                            60.0
                        } else {
                            120.0
                        }
                    } else {
                        v
                    };
                    [v * 0.6, v * 0.9, v * 0.8]
                })
            })
            .collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        det.normal = NormalModel::shipped_bank(Fusion::BankAlone).unwrap();
        // The bank's distances alone (no colour rarity on them).
        det.settings.rarity = None;
        let contrast = |maps: &[Map]| {
            let m = &maps[4];
            let (mut o, mut no, mut b, mut nb) = (0.0f64, 0usize, 0.0f64, 0usize);
            for y in 0..h {
                for x in 0..w {
                    if inside(x, y) {
                        (o, no) = (o + m.data[y * w + x] as f64, no + 1);
                    } else if !(64..160).contains(&x) || !(64..160).contains(&y) {
                        (b, nb) = (b + m.data[y * w + x] as f64, nb + 1);
                    }
                }
            }
            (o / no as f64, b / nb as f64)
        };
        let maps = det.learn_bank(&refs).unwrap().expect("maps");
        let (object, seabed) = contrast(&maps);
        assert!(object < 2.0 * seabed + 1.0, "by time alone: object {object}, seabed {seabed}");
        // The camera stayed: one ground.
        let view = |t: usize| View { time_s: 2.0 * t as f64, run: 0, x: 0.0, y: 0.0 };
        det.learn_ground(Ground { width: w as f64, height: h as f64, views: (0..5).map(view).collect() });
        let (object, seabed) = contrast(&det.learn_bank(&refs).unwrap().expect("maps"));
        assert!(object > 3.0 * seabed + 1.0, "by ground: object {object}, seabed {seabed}");
        // The views are used by one bank only: the next is learnt by time alone.
        let (object, seabed) = contrast(&det.learn_bank(&refs).unwrap().expect("maps"));
        assert!(object < 2.0 * seabed + 1.0, "by time alone again: object {object}, seabed {seabed}");
    }

    /// The rows just under and over a line of burned-in text are left out with it: the
    /// autoencoder smears the glyphs' error there, and on J-EDI's telemetry those rows were
    /// boxed as anomalous and raised the footage's threshold.
    #[test]
    fn the_rows_around_burned_in_text_are_left_out_with_it() {
        let (w, h) = (224, 64);
        let greys = crate::novelty::mask::lines_over_texture(w, h, &[(10..15, 20..120)], |_, _| 250);
        let m = overlay_from_greys(&greys, w, h).expect("the line is found");
        let at = |y: usize| m.data[y * w + 60];
        assert!((10..15).all(at), "the line");
        // The line's own mask reaches 2 rows past it; the margin takes 8 more (the shipped
        // autoencoder's bottleneck cell).
        assert!((15..25).all(at) && (0..10).all(at), "the rows around it");
        assert!((26..h).all(|y| !at(y)), "not further");
        assert!(!m.data[30 * w + 180], "nor the seabed away from it");
    }

    /// Under text burned in near the picture's bottom edge, the rows between the margin and the
    /// edge were boxed as anomalous (J-EDI frames: the autoencoder's error at the edge and the
    /// glyphs' smear meet there); a sliver that narrow is left out with the text, one wider is not.
    #[test]
    fn the_sliver_between_burned_in_text_and_the_picture_s_edge_is_left_out_with_it() {
        let (w, h) = (224, 96);
        let greys = crate::novelty::mask::lines_over_texture(w, h, &[((h - 24)..(h - 19), 20..100), (40..45, 130..200)], |_, _| 250);
        let m = overlay_from_greys(&greys, w, h).expect("the lines are found");
        let at = |x: usize, y: usize| m.data[y * w + x];
        // The low line's mask and margin end 9 rows above the edge (rows 87…95 are the sliver).
        assert!(((h - 24)..h).all(|y| at(60, y)), "the low line, its margin and the sliver to the edge");
        assert!(!at(60, h - 36) && !at(150, h - 1), "not above the low line's margin, nor under the other line");
        assert!((32..55).all(|y| at(160, y)) && (56..h).all(|y| !at(160, y)), "the line in the middle keeps its margin alone");
    }
}
