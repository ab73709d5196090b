//! The shapes of the detector's networks, as a model file's metadata records them: the
//! autoencoder's ([`AeConfig`]) and the learned difference's ([`CriticConfig`]). A leaf: the
//! models, the fast paths and training all read these.

use serde::{Deserialize, Serialize};

/// Dense or fully convolutional.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    Dense,
    Conv,
}

/// Everything needed to rebuild a model: stored in the weights file's metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AeConfig {
    pub family: Family,
    /// Encoder filters, one stride-2 layer each.
    pub filters: Vec<usize>,
    /// Size of the dense latent (dAE only).
    pub latent: usize,
    /// Input size (pixels); both must be divisible by 2^layers.
    pub width: usize,
    pub height: usize,
    /// Each frame is standardised per channel (its own mean and standard deviation) before the
    /// encoder, and the output layer's linear result is mapped back with the same statistics
    /// (no sigmoid): the network learns the picture's structure, not the water's colour and
    /// contrast. Files written before the option have it off.
    #[serde(default)]
    pub normalise: bool,
    /// Reconstruction by inpainting ([`super::inpaint`]): the network sees each block of the
    /// picture hidden and must predict it from its context. Files without it copy the picture.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inpaint: Option<Inpaint>,
}

/// Inpainting's layout: square blocks of `block` model pixels, split into `parts` disjoint
/// sets, each hidden in one pass (RIAD, Zavrtanik et al. 2021, at one block size).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Inpaint {
    pub block: usize,
    pub parts: usize,
}

impl std::str::FromStr for Inpaint {
    type Err = String;

    /// `BLOCK,PARTS`, e.g. `16,3`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}': expected BLOCK,PARTS (model pixels, 2 to {MAX_INPAINT_PARTS} parts), e.g. 16,3");
        let (b, p) = s.split_once(',').ok_or_else(bad)?;
        let inp = Inpaint { block: b.trim().parse().map_err(|_| bad())?, parts: p.trim().parse().map_err(|_| bad())? };
        inp.validate().map_err(|e| format!("'{s}': {e}"))?;
        Ok(inp)
    }
}

/// Most passes an inpainting model may take a frame.
pub const MAX_INPAINT_PARTS: usize = 8;

impl Inpaint {
    pub fn validate(&self) -> Result<(), String> {
        if self.block == 0 {
            return Err("inpainting blocks need at least one pixel".into());
        }
        if !(2..=MAX_INPAINT_PARTS).contains(&self.parts) {
            return Err(format!("inpainting takes 2 to {MAX_INPAINT_PARTS} parts, not {}", self.parts));
        }
        Ok(())
    }
}

/// Floor of a channel's standard deviation (0–1 scale) in [`AeConfig::normalise`]: a flat
/// picture is not blown up into its noise.
pub const NORM_MIN_SD: f32 = 0.02;

impl AeConfig {
    /// The thesis's "dAE Model 2" (filters 16, 32, 32, 64, 64; latent 256) at 224×224.
    pub fn dae_model2() -> Self {
        AeConfig {
            family: Family::Dense,
            filters: vec![16, 32, 32, 64, 64],
            latent: 256,
            width: 224,
            height: 224,
            normalise: false,
            inpaint: None,
        }
    }

    /// The thesis's "cAE Model 1" (filters 16, 8, 8, 8) at 224×224.
    pub fn cae_model1() -> Self {
        AeConfig { family: Family::Conv, filters: vec![16, 8, 8, 8], latent: 0, width: 224, height: 224, normalise: false, inpaint: None }
    }

    /// A named preset: `dae2`, `dae2-512`, `cae1`, each optionally with `+norm` (per-frame
    /// standardisation, [`AeConfig::normalise`]) and `@WxH` (e.g. `dae2+norm@320x256`).
    pub fn preset(name: &str) -> Result<Self, String> {
        let (base, size) = match name.split_once('@') {
            Some((b, s)) => (b, Some(s)),
            None => (name, None),
        };
        let (base, normalise) = match base.strip_suffix("+norm") {
            Some(b) => (b, true),
            None => (base, false),
        };
        let mut cfg = match base {
            "dae2" => Self::dae_model2(),
            "dae2-512" => AeConfig { latent: 512, ..Self::dae_model2() },
            "dae1" => AeConfig {
                family: Family::Dense,
                filters: vec![32, 64, 64],
                latent: 256,
                width: 224,
                height: 224,
                normalise: false,
                inpaint: None,
            },
            "cae1" => Self::cae_model1(),
            "cae2" => AeConfig {
                family: Family::Conv,
                filters: vec![16, 8, 8, 8, 8],
                latent: 0,
                width: 224,
                height: 224,
                normalise: false,
                inpaint: None,
            },
            other => return Err(format!("unknown model '{other}' (dae1, dae2, dae2-512, cae1, cae2, optionally +norm and @WxH)")),
        };
        cfg.normalise = normalise;
        if let Some(s) = size {
            let (w, h) = crate::ingest::parse_size(s)?;
            cfg.width = w as usize;
            cfg.height = h as usize;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.filters.is_empty() || self.filters.contains(&0) {
            return Err("the encoder needs at least one layer with filters > 0".into());
        }
        let k = 1usize << self.filters.len();
        if !self.width.is_multiple_of(k) || !self.height.is_multiple_of(k) {
            return Err(format!(
                "input {}x{} must be divisible by {k} for {} stride-2 layers",
                self.width,
                self.height,
                self.filters.len()
            ));
        }
        if self.family == Family::Dense && self.latent == 0 {
            return Err("a dense autoencoder needs a latent size".into());
        }
        if let Some(inp) = &self.inpaint {
            inp.validate()?;
            if self.family != Family::Conv {
                return Err("inpainting is for the fully convolutional models (cae1, cae2)".into());
            }
        }
        Ok(())
    }

    /// Size of the last encoder map (channels, height, width).
    pub fn bottleneck(&self) -> (usize, usize, usize) {
        self.bottleneck_at(self.height, self.width)
    }

    /// The same for an input of `height`×`width` (a fully convolutional model redraws any size
    /// divisible by 2^layers: the picture reflected beyond its edges, for one).
    pub fn bottleneck_at(&self, height: usize, width: usize) -> (usize, usize, usize) {
        let k = 1usize << self.filters.len();
        (*self.filters.last().expect("validated"), height / k, width / k)
    }

    /// (input, output) channels of each encoder layer.
    pub fn encoder_channels(&self) -> Vec<(usize, usize)> {
        let ins = std::iter::once(3).chain(self.filters.iter().copied());
        ins.zip(self.filters.iter().copied()).collect()
    }

    /// (input, output) channels of each decoder layer: the encoder mirrored, the last layer
    /// keeping the first encoder layer's width (the 3×3 conv to RGB follows).
    pub fn decoder_channels(&self) -> Vec<(usize, usize)> {
        let rev: Vec<usize> = self.filters.iter().rev().copied().collect();
        (0..rev.len()).map(|i| (rev[i], *rev.get(i + 1).unwrap_or(&rev[i]))).collect()
    }

    /// Whether weights trained for `other` fit this model: the same architecture (inpainting or
    /// not: the layers are the same), and for the dAE the same input size (its dense layers
    /// depend on it). A fully convolutional model's weights fit any input size, so a model for
    /// 640×480 footage (e.g. `cae1+norm@320x256`) can start from the 224×224 one.
    pub fn takes_weights_of(&self, other: &AeConfig) -> bool {
        let same_size = self.width == other.width && self.height == other.height;
        self.family == other.family
            && self.filters == other.filters
            && self.latent == other.latent
            && self.normalise == other.normalise
            && (same_size || self.family == Family::Conv)
    }

    pub fn describe(&self) -> String {
        let f: Vec<String> = self.filters.iter().map(|f| f.to_string()).collect();
        let mut norm = if self.normalise { ", per-frame standardised".to_string() } else { String::new() };
        if let Some(inp) = &self.inpaint {
            norm.push_str(&format!(", inpainting {}-pixel blocks in {} parts", inp.block, inp.parts));
        }
        match self.family {
            Family::Dense => format!("dAE [{}] latent {} at {}x{}{norm}", f.join(","), self.latent, self.width, self.height),
            Family::Conv => format!("cAE [{}] at {}x{}{norm}", f.join(","), self.width, self.height),
        }
    }
}

/// The critic's shape: channels of its full-resolution layer and of each stride-2 level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticConfig {
    pub filters: Vec<usize>,
}

impl CriticConfig {
    /// Whether the critic's levels fit a `width`×`height` picture (each halves it).
    pub fn check_size(&self, width: usize, height: usize) -> Result<(), String> {
        let levels = self.filters.len().saturating_sub(1) as u32;
        let step = 1usize
            .checked_shl(levels)
            .filter(|&s| s <= width.min(height))
            .ok_or_else(|| format!("{levels} stride-2 levels do not fit {width}x{height}"))?;
        if !width.is_multiple_of(step) || !height.is_multiple_of(step) {
            return Err(format!("{levels} stride-2 levels need a picture size divisible by {step}; the model's is {width}x{height}"));
        }
        Ok(())
    }
}

impl Default for CriticConfig {
    fn default() -> Self {
        CriticConfig { filters: vec![12, 24, 32, 48] }
    }
}

/// Channels of the critic's input: the frame and its reconstruction, both standardised with
/// the frame's own per-channel statistics, and their signed difference.
pub const CRITIC_INPUT: usize = 9;

/// Tensor names of the critic in a model file start with this.
pub const CRITIC_PREFIX: &str = "critic";

#[cfg(test)]
mod tests {
    use super::*;

    /// A model file says whether its model inpaints; files of models that copy (all written
    /// before the option) read and write as they did.
    #[test]
    fn a_model_file_records_inpainting_and_older_files_read_as_copying() {
        let old = r#"{"family":"conv","filters":[16,8,8,8],"latent":0,"width":224,"height":224,"normalise":true}"#;
        let cfg: AeConfig = serde_json::from_str(old).unwrap();
        assert_eq!(cfg.inpaint, None);
        assert_eq!(serde_json::to_string(&cfg).unwrap(), old);
        let inp = AeConfig { inpaint: Some("16,3".parse().unwrap()), ..cfg };
        let back: AeConfig = serde_json::from_str(&serde_json::to_string(&inp).unwrap()).unwrap();
        assert_eq!(back.inpaint, Some(Inpaint { block: 16, parts: 3 }));
        assert!(back.describe().contains("inpainting 16-pixel blocks in 3 parts"), "{}", back.describe());
    }

    #[test]
    fn inpainting_settings_out_of_range_are_refused_by_name() {
        for bad in ["16", "0,3", "16,1", "16,9", "x,3"] {
            let err = bad.parse::<Inpaint>().unwrap_err();
            assert!(err.contains(bad), "{bad}: {err}");
        }
        let dense = AeConfig { inpaint: Some(Inpaint { block: 16, parts: 3 }), ..AeConfig::dae_model2() };
        assert!(dense.validate().unwrap_err().contains("fully convolutional"));
    }
}
