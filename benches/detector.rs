//! Detector forward speed: candle's model against the fast path (im2col/col2im + gemm), same
//! weights, same inputs, in one run. Prints images/s and the ratio.
//!
//! Run: `cargo bench --bench detector` (`-- --model dae2@320x256` for another architecture,
//! `-- --fast-only` to time the fast path alone, `-- --critic` to time a learned difference
//! of the default filters behind the model as well, candle against its fast path).

use std::collections::HashMap;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use vip_review::novelty::fast::FastAe;
use vip_review::novelty::model::{AeConfig, Autoencoder};

/// The detector's forward passes: the fast path against candle's.
#[derive(clap::Parser)]
struct Args {
    /// The architecture preset.
    #[arg(long, default_value = "dae2")]
    model: String,
    /// Only the fast path.
    #[arg(long)]
    fast_only: bool,
    /// The learned difference behind the autoencoder too.
    #[arg(long)]
    critic: bool,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let preset = args.model;
    let cfg = AeConfig::preset(&preset).expect("model preset");
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let ae = Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
    let tensors: HashMap<String, Tensor> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    let fast = FastAe::new(&cfg, &tensors).unwrap();
    let batch = 16;
    let x = Tensor::rand(0f32, 1f32, (batch, 3, cfg.height, cfg.width), &dev).unwrap();
    let xs = x.flatten_from(1).unwrap().to_vec2::<f32>().unwrap();
    let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
    let fast_only = args.fast_only;
    if args.critic {
        critic(&cfg, &fast, &refs, fast_only);
    }
    // Warm up both.
    if !fast_only {
        let _ = ae.forward(&x).unwrap();
    }
    let _ = fast.forward_batch(&refs);
    let rounds = 4;
    let t = Instant::now();
    for _ in 0..if fast_only { 0 } else { rounds } {
        std::hint::black_box(ae.forward(&x).unwrap());
    }
    let candle = (rounds * batch) as f64 / t.elapsed().as_secs_f64();
    let t = Instant::now();
    let fast_rounds = if fast_only { rounds * 8 } else { rounds * 2 };
    for _ in 0..fast_rounds {
        std::hint::black_box(fast.forward_batch(&refs));
    }
    let ours = (fast_rounds * batch) as f64 / t.elapsed().as_secs_f64();
    if fast_only {
        println!("detector {}: fast path {ours:.1} images/s (batch {batch}, {} threads)", cfg.describe(), rayon::current_num_threads());
        return;
    }
    println!(
        "detector {}: candle {:.1} images/s, fast path {:.1} images/s (batch {batch}, {} threads): {:.2}x",
        cfg.describe(),
        candle,
        ours,
        rayon::current_num_threads(),
        ours / candle
    );
}

/// The critic of the default filters behind `fast`'s reconstructions of `xs`: candle's
/// probabilities against the fast path's, same weights, same inputs.
fn critic(cfg: &AeConfig, fast: &FastAe, xs: &[&[f32]], fast_only: bool) {
    use vip_review::novelty::fast::FastCritic;
    use vip_review::novelty::learned_difference::{critic_planes, Critic, CriticConfig, CRITIC_PREFIX};
    let dev = Device::Cpu;
    let cc = CriticConfig::default();
    let vm = VarMap::new();
    let critic = Critic::new(cc.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
    let tensors: HashMap<String, Tensor> =
        vm.data().lock().unwrap().iter().map(|(k, v)| (format!("{CRITIC_PREFIX}.{k}"), v.as_tensor().clone())).collect();
    let quick = FastCritic::new(&cc.filters, &tensors, CRITIC_PREFIX).unwrap();
    let ys = fast.forward_batch(xs);
    let yr: Vec<&[f32]> = ys.iter().map(|v| v.as_slice()).collect();
    let (w, h) = (cfg.width, cfg.height);
    let rounds = 2;
    let candle = if fast_only {
        None
    } else {
        let _ = critic.probabilities(xs, &yr, w, h, &dev).unwrap();
        let t = Instant::now();
        for _ in 0..rounds {
            std::hint::black_box(critic.probabilities(xs, &yr, w, h, &dev).unwrap());
        }
        Some((rounds * xs.len()) as f64 / t.elapsed().as_secs_f64())
    };
    let run = || {
        let inputs: Vec<Vec<f32>> = xs.iter().zip(&yr).map(|(x, y)| critic_planes(x, y, w * h)).collect();
        quick.probabilities_batch(&inputs, w, h)
    };
    let _ = run();
    let t = Instant::now();
    for _ in 0..rounds * 4 {
        std::hint::black_box(run());
    }
    let ours = (rounds * 4 * xs.len()) as f64 / t.elapsed().as_secs_f64();
    match candle {
        Some(c) => println!(
            "critic {:?} at {w}x{h}: candle {c:.1} images/s, fast path {ours:.1} images/s (input included): {:.2}x",
            cc.filters,
            ours / c
        ),
        None => println!("critic {:?} at {w}x{h}: fast path {ours:.1} images/s (input included)", cc.filters),
    }
}
