//! Times one training step of an autoencoder per loss (development aid).
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use vip_review::novelty::loss::{Loss, LossKind};
use vip_review::novelty::model::{AeConfig, Autoencoder};

/// Times one training step per loss.
#[derive(clap::Parser)]
struct Args {
    /// The architecture preset.
    #[arg(default_value = "dae2")]
    preset: String,
}

fn main() {
    let dev = Device::Cpu;
    let preset = <Args as clap::Parser>::parse().preset;
    let cfg = AeConfig::preset(&preset).unwrap();
    for kind in [LossKind::Mse, LossKind::Ssim, LossKind::SsimMse] {
        let vm = VarMap::new();
        let ae = Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let mut opt = AdamW::new(vm.all_vars(), ParamsAdamW { lr: 1e-4, weight_decay: 0.0, ..Default::default() }).unwrap();
        let mut loss = Loss::new(kind, &dev).unwrap();
        let x = Tensor::rand(0f32, 1f32, (4, 3, cfg.height, cfg.width), &dev).unwrap();
        let mut times = Vec::new();
        for _ in 0..4 {
            let t = Instant::now();
            let y = ae.forward(&x).unwrap();
            let l = loss.per_sample(&x, &y).unwrap().mean_all().unwrap();
            opt.backward_step(&l).unwrap();
            times.push(t.elapsed().as_secs_f64());
        }
        let t = Instant::now();
        let y = ae.forward(&x).unwrap();
        let fwd = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = loss.per_sample(&x, &y).unwrap();
        let lt = t.elapsed().as_secs_f64();
        println!(
            "{:?}: step {:.0} ms (forward {:.0} ms, loss forward {:.0} ms)",
            kind,
            1000.0 * times[1..].iter().sum::<f64>() / 3.0,
            fwd * 1000.0,
            lt * 1000.0
        );
    }
}
