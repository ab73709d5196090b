//! The thesis's autoencoders, built from a `VarBuilder`: the dense autoencoder (dAE: stride-2
//! 3×3 conv encoder → flatten → dense latent → mirror decoder) and the fully convolutional one
//! (cAE: the latent is the last conv map). Decoders use transposed convolutions (as Keras's
//! Conv2DTranspose in the thesis) and end in a 3×3 conv to RGB with a sigmoid.
//!
//! Weight names: `enc.{i}.{weight,bias}`, `latent.{weight,bias}` and `expand.{weight,bias}`
//! (dAE only), `dec.{i}.{weight,bias}`, `out.{weight,bias}`.

use std::collections::HashMap;
use std::path::Path;

use super::convop;
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, Linear, VarBuilder};

use super::config::CriticConfig;
use super::NoveltyError;

pub use super::config::{AeConfig, Family, NORM_MIN_SD};

/// An autoencoder. `forward` takes NCHW RGB in [0, 1] and returns the reconstruction.
pub struct Autoencoder {
    pub config: AeConfig,
    enc: Vec<Conv2d>,
    latent: Option<(Linear, Linear)>,
    dec: Vec<ConvTranspose2d>,
    out: Conv2d,
}

impl Autoencoder {
    pub fn new(config: AeConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        config.validate().map_err(candle_core::Error::msg)?;
        let down = Conv2dConfig { padding: 1, stride: 2, ..Default::default() };
        let up = ConvTranspose2dConfig { padding: 1, output_padding: 1, stride: 2, ..Default::default() };
        let mut enc = Vec::new();
        for (i, (c_in, c_out)) in config.encoder_channels().into_iter().enumerate() {
            enc.push(candle_nn::conv2d(c_in, c_out, 3, down, vb.pp(format!("enc.{i}")))?);
        }
        let latent = match config.family {
            Family::Dense => {
                let (c, h, w) = config.bottleneck();
                let flat = c * h * w;
                Some((candle_nn::linear(flat, config.latent, vb.pp("latent"))?, candle_nn::linear(config.latent, flat, vb.pp("expand"))?))
            }
            Family::Conv => None,
        };
        let mut dec = Vec::new();
        for (i, (c_in, c_out)) in config.decoder_channels().into_iter().enumerate() {
            dec.push(candle_nn::conv_transpose2d(c_in, c_out, 3, up, vb.pp(format!("dec.{i}")))?);
        }
        let out = candle_nn::conv2d(config.filters[0], 3, 3, Conv2dConfig { padding: 1, ..Default::default() }, vb.pp("out"))?;
        Ok(Autoencoder { config, enc, latent, dec, out })
    }

    /// The encoder's input: `x` itself, or `x` standardised with its per-image statistics
    /// (returned too, for mapping the output back) when the model standardises.
    fn standardised(&self, x: &Tensor) -> candle_core::Result<(Tensor, Option<(Tensor, Tensor)>)> {
        if !self.config.normalise {
            return Ok((x.clone(), None));
        }
        let (mean, sd) = frame_stats(x)?;
        Ok((x.broadcast_sub(&mean)?.broadcast_div(&sd)?, Some((mean, sd))))
    }

    /// The encoder's output (the dense latent, or the last conv map flattened).
    pub fn encode(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (mut h, _) = self.standardised(x)?;
        for c in &self.enc {
            h = conv(c, &h)?.relu()?;
        }
        match &self.latent {
            Some((l, _)) => l.forward(&h.flatten_from(1)?),
            None => h.flatten_from(1),
        }
    }

    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (h, stats) = self.standardised(x)?;
        self.redraw(h, stats.as_ref())
    }

    /// [`Autoencoder::forward`] with each picture reflected by `p` pixels beyond its edges
    /// (standardised with the picture's own statistics) and the result cut back to the input's
    /// size: the candle reference of [`super::fast::FastAe::reconstruct_batch`].
    pub fn forward_reflected(&self, x: &Tensor, p: usize) -> candle_core::Result<Tensor> {
        if p == 0 {
            return self.forward(x);
        }
        let (_, _, h, w) = x.dims4()?;
        let (s, stats) = self.standardised(x)?;
        let index = |n: usize| -> candle_core::Result<Tensor> {
            let rows: Vec<u32> = (0..n + 2 * p).map(|i| super::fast::reflected(i, n, p) as u32).collect();
            Tensor::from_vec(rows, n + 2 * p, x.device())
        };
        let padded = s.index_select(&index(h)?, 2)?.index_select(&index(w)?, 3)?;
        self.redraw(padded, stats.as_ref())?.narrow(2, p, h)?.narrow(3, p, w)
    }

    /// The layers from the encoder's (standardised) input to the output.
    fn redraw(&self, mut h: Tensor, stats: Option<&(Tensor, Tensor)>) -> candle_core::Result<Tensor> {
        for c in &self.enc {
            h = conv(c, &h)?.relu()?;
        }
        if let Some((l, e)) = &self.latent {
            let (c, hh, ww) = self.config.bottleneck();
            let b = h.dim(0)?;
            h = e.forward(&l.forward(&h.flatten_from(1)?)?)?.relu()?.reshape((b, c, hh, ww))?;
        }
        for d in &self.dec {
            let k = d.config();
            let y = convop::conv_transpose2d(&h, d.weight(), k.padding, k.output_padding, k.stride)?;
            h = with_bias(y, d.bias())?.relu()?;
        }
        let y = conv(&self.out, &h)?;
        match stats {
            Some((mean, sd)) => y.broadcast_mul(sd)?.broadcast_add(mean),
            None => candle_nn::ops::sigmoid(&y),
        }
    }
}

/// Per-image, per-channel mean and standard deviation (floored at [`NORM_MIN_SD`]) of NCHW
/// images, each (N, C, 1, 1), held out of the gradient.
fn frame_stats(x: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
    let x = x.detach();
    let mean = x.mean_keepdim(3)?.mean_keepdim(2)?;
    let var = x.broadcast_sub(&mean)?.sqr()?.mean_keepdim(3)?.mean_keepdim(2)?;
    let sd = var.sqrt()?.maximum(NORM_MIN_SD as f64)?;
    Ok((mean, sd))
}

/// A convolution layer's forward pass through [`convop::conv2d`] with the layer's padding and
/// stride (same result as candle's, a faster backward pass).
fn conv(c: &Conv2d, x: &Tensor) -> candle_core::Result<Tensor> {
    with_bias(convop::conv2d(x, c.weight(), c.config().padding, c.config().stride)?, c.bias())
}

fn with_bias(y: Tensor, bias: Option<&Tensor>) -> candle_core::Result<Tensor> {
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?),
        None => Ok(y),
    }
}

/// Metadata key that holds the [`AeConfig`] as JSON.
pub const CONFIG_KEY: &str = "vip_review.autoencoder";
/// Metadata key that holds the detector settings (threshold etc.) as JSON, when known.
pub const DETECTOR_KEY: &str = "vip_review.detector";
/// Metadata key that holds the learned difference's [`CriticConfig`] as JSON, when the file has one.
pub const CRITIC_KEY: &str = "vip_review.critic";

/// Saves named tensors with the model's config (and optional detector settings) as metadata,
/// so that the file loads without flags.
/// With `half`, weights are stored as f16 (half the size; loading converts back to f32).
pub fn save_model(path: &Path, file: &ModelFile, half: bool) -> Result<(), NoveltyError> {
    let (tensors, config, detector) = (&file.tensors, &file.config, file.detector.as_deref());
    let mut meta = HashMap::new();
    meta.insert(CONFIG_KEY.to_string(), serde_json::to_string(config).expect("config serialises"));
    if let Some(c) = &file.critic {
        meta.insert(CRITIC_KEY.to_string(), serde_json::to_string(c).expect("critic config serialises"));
    }
    if let Some(d) = detector {
        meta.insert(DETECTOR_KEY.to_string(), d.to_string());
    }
    let dtype = if half { DType::F16 } else { DType::F32 };
    let mut items: Vec<(&String, Tensor)> =
        tensors.iter().map(|(k, v)| Ok((k, v.to_dtype(dtype)?))).collect::<candle_core::Result<_>>().map_err(NoveltyError::Candle)?;
    items.sort_by(|a, b| a.0.cmp(b.0));
    safetensors::serialize_to_file(items, Some(meta), path)
        .map_err(|e| NoveltyError::Model { path: path.to_owned(), reason: e.to_string() })
}

/// A model file's contents: config, optional detector settings, and its tensors.
pub struct ModelFile {
    pub config: AeConfig,
    pub detector: Option<String>,
    /// The learned difference behind the autoencoder, when the file has one (its tensors are
    /// among `tensors`, named `critic.…`).
    pub critic: Option<CriticConfig>,
    pub tensors: HashMap<String, Tensor>,
}

/// Reads a model file written by [`save_model`] (tensors converted to f32 on `device`).
pub fn load_model(path: &Path, device: &Device) -> Result<ModelFile, NoveltyError> {
    let bytes = std::fs::read(path).map_err(|e| NoveltyError::Model { path: path.to_owned(), reason: e.to_string() })?;
    load_model_bytes(&bytes, path, device)
}

/// [`load_model`] from bytes in memory; `path` names them in errors.
pub fn load_model_bytes(bytes: &[u8], path: &Path, device: &Device) -> Result<ModelFile, NoveltyError> {
    let err = |reason: String| NoveltyError::Model { path: path.to_owned(), reason };
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let config: AeConfig =
        serde_json::from_str(meta.get(CONFIG_KEY).ok_or_else(|| err(format!("no '{CONFIG_KEY}' metadata: not a vip-review model")))?)
            .map_err(|e| err(format!("bad model config: {e}")))?;
    config.validate().map_err(err)?;
    let tensors = candle_core::safetensors::load_buffer(bytes, device).map_err(|e| err(e.to_string()))?;
    let tensors = tensors
        .into_iter()
        .map(|(k, v)| Ok((k, v.to_dtype(DType::F32)?)))
        .collect::<candle_core::Result<HashMap<_, _>>>()
        .map_err(|e| err(e.to_string()))?;
    let critic = match meta.get(CRITIC_KEY) {
        Some(j) => Some(serde_json::from_str(j).map_err(|e| err(format!("bad critic config: {e}")))?),
        None => None,
    };
    Ok(ModelFile { config, detector: meta.get(DETECTOR_KEY).cloned(), critic, tensors })
}

impl ModelFile {
    /// The autoencoder with these weights.
    pub fn build(&self, device: &Device) -> Result<Autoencoder, NoveltyError> {
        let vb = VarBuilder::from_tensors(self.tensors.clone(), DType::F32, device);
        Autoencoder::new(self.config.clone(), vb).map_err(NoveltyError::Candle)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    #[test]
    fn shapes_round_trip_for_both_families() {
        let dev = Device::Cpu;
        for cfg in
            [AeConfig { width: 64, height: 32, ..AeConfig::dae_model2() }, AeConfig { width: 32, height: 48, ..AeConfig::cae_model1() }]
        {
            let vm = VarMap::new();
            let ae = Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
            let x = Tensor::rand(0f32, 1f32, (2, 3, cfg.height, cfg.width), &dev).unwrap();
            let y = ae.forward(&x).unwrap();
            assert_eq!(y.dims(), x.dims());
            let z = ae.encode(&x).unwrap();
            let (c, h, w) = cfg.bottleneck();
            let want = if cfg.family == Family::Dense { cfg.latent } else { c * h * w };
            assert_eq!(z.dims(), &[2, want]);
        }
    }

    #[test]
    fn presets_and_bad_sizes() {
        assert_eq!(AeConfig::preset("dae2").unwrap(), AeConfig::dae_model2());
        assert_eq!(AeConfig::preset("cae1@320x256").unwrap().width, 320);
        assert!(AeConfig::preset("dae2@100x100").is_err(), "100 is not divisible by 32");
        assert!(AeConfig::preset("vae").is_err());
        let n = AeConfig::preset("cae1+norm@320x256").unwrap();
        assert!(n.normalise && n.width == 320 && n.family == Family::Conv);
        assert!(!AeConfig::preset("cae1").unwrap().normalise);
    }

    #[test]
    fn only_a_fully_convolutional_model_takes_weights_trained_at_another_size() {
        let p = |n: &str| AeConfig::preset(n).unwrap();
        assert!(p("cae1+norm@320x256").takes_weights_of(&p("cae1+norm")));
        assert!(!p("dae2@320x256").takes_weights_of(&p("dae2")), "the dense layers depend on the size");
        assert!(p("dae2").takes_weights_of(&p("dae2")));
        assert!(!p("cae1+norm").takes_weights_of(&p("cae1")), "standardisation changes what the weights mean");
        assert!(!p("cae2").takes_weights_of(&p("cae1")));
        // And such weights do run at the new size, with every tensor the same shape.
        let dev = Device::Cpu;
        let (small, large) = (AeConfig { width: 32, height: 32, ..p("cae1+norm") }, AeConfig { width: 64, height: 48, ..p("cae1+norm") });
        let (vs, vl) = (VarMap::new(), VarMap::new());
        Autoencoder::new(small, VarBuilder::from_varmap(&vs, DType::F32, &dev)).unwrap();
        let ae = Autoencoder::new(large, VarBuilder::from_varmap(&vl, DType::F32, &dev)).unwrap();
        let shapes = |vm: &VarMap| -> Vec<(String, Vec<usize>)> {
            let mut v: Vec<_> = vm.data().lock().unwrap().iter().map(|(k, t)| (k.clone(), t.dims().to_vec())).collect();
            v.sort();
            v
        };
        assert_eq!(shapes(&vs), shapes(&vl));
        let y = ae.forward(&Tensor::rand(0f32, 1f32, (1, 3, 48, 64), &dev).unwrap()).unwrap();
        assert_eq!(y.dims(), &[1, 3, 48, 64]);
    }

    #[test]
    fn model_files_written_before_standardisation_load_with_it_off() {
        let old = r#"{"family":"dense","filters":[16,32,32,64,64],"latent":256,"width":224,"height":224}"#;
        let cfg: AeConfig = serde_json::from_str(old).unwrap();
        assert_eq!(cfg, AeConfig::dae_model2());
    }

    #[test]
    fn a_standardising_model_follows_a_colour_cast_of_its_input() {
        // Per-channel gain and offset (a water's cast, a dimmer lamp) move the reconstruction by
        // the same gain and offset: the network itself sees the same standardised picture.
        let dev = Device::Cpu;
        let cfg = AeConfig { width: 32, height: 32, normalise: true, ..AeConfig::cae_model1() };
        let vm = VarMap::new();
        let ae = Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let x = Tensor::rand(0.2f32, 0.6f32, (1, 3, 32, 32), &dev).unwrap();
        let gain = Tensor::new(&[0.5f32, 0.8, 1.2], &dev).unwrap().reshape((1, 3, 1, 1)).unwrap();
        let offset = Tensor::new(&[0.1f32, 0.05, -0.1], &dev).unwrap().reshape((1, 3, 1, 1)).unwrap();
        let cast = |t: &Tensor| t.broadcast_mul(&gain).unwrap().broadcast_add(&offset).unwrap();
        let y = ae.forward(&x).unwrap();
        let y_cast = ae.forward(&cast(&x)).unwrap();
        let diff = (cast(&y) - y_cast).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(diff < 1e-4, "reconstruction of the cast picture differs by {diff}");
        // Without the standardisation it does not.
        let plain = Autoencoder::new(AeConfig { normalise: false, ..cfg }, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let diff = (cast(&plain.forward(&x).unwrap()) - plain.forward(&cast(&x)).unwrap())
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff > 1e-3, "the plain model follows the cast too ({diff})");
    }
}
