//! A small deterministic random generator (splitmix64) for layouts, shuffles and splits.

/// A small deterministic generator (not for per-pixel work: see `synth::noise`).
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x853c_49e6_748f_ea9b)
    }

    pub fn next_u64(&mut self) -> u64 {
        // splitmix64
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    pub fn below(&mut self, n: usize) -> usize {
        (self.f64() * n as f64) as usize % n.max(1)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    pub fn sign(&mut self) -> f64 {
        if self.chance(0.5) {
            1.0
        } else {
            -1.0
        }
    }

    pub fn u32(&mut self) -> u32 {
        self.next_u64() as u32
    }

    /// Shuffles `v` in place (Fisher–Yates from the end, one draw per position).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.below(i + 1));
        }
    }
}

/// Sets every variable of `vars` from `seed`, with the spread of candle's default
/// initialisation: weights (out × in, or out × in × k × k for a convolution, in × out × k × k
/// for a transposed one, as candle reckons fan-in from the second dimension and the kernel)
/// uniform in ±√(6 / fan-in) (its Kaiming uniform, and the variance of the Kaiming normal it
/// gives linear and convolution weights), a layer's `*.bias` uniform in ±1/√fan-in, other
/// vectors (the LSTM's biases) zero. Variables are visited by name, so the same seed gives the
/// same net (candle's own initialisation is not seeded).
pub fn seed_vars(vars: &candle_nn::VarMap, seed: u64) -> candle_core::Result<()> {
    let data = vars.data().lock().expect("the variable map's lock is not poisoned");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = Rng::new(seed);
    let fan_in = |dims: &[usize]| dims.get(1).map(|d| d * dims[2..].iter().product::<usize>());
    for name in names {
        let var = &data[name];
        let layer_in = name.strip_suffix(".bias").and_then(|layer| data.get(&format!("{layer}.weight"))).and_then(|w| fan_in(w.dims()));
        let bound = match (fan_in(var.dims()), layer_in) {
            (Some(f), _) => (6.0 / f as f64).sqrt(),
            (None, Some(f)) => 1.0 / (f as f64).sqrt(),
            _ => 0.0,
        };
        let values: Vec<f32> = (0..var.elem_count()).map(|_| if bound > 0.0 { rng.range(-bound, bound) as f32 } else { 0.0 }).collect();
        var.set(&candle_core::Tensor::from_vec(values, var.shape(), var.device())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic() {
        let (mut a, mut b) = (Rng::new(5), Rng::new(5));
        for _ in 0..10 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(Rng::new(5).next_u64(), Rng::new(6).next_u64());
    }

    #[test]
    fn shuffle_is_a_seeded_permutation() {
        let mut v: Vec<usize> = (0..50).collect();
        Rng::new(3).shuffle(&mut v);
        let mut w: Vec<usize> = (0..50).collect();
        Rng::new(3).shuffle(&mut w);
        assert_eq!(v, w);
        assert_ne!(v, (0..50).collect::<Vec<_>>());
        w.sort();
        assert_eq!(w, (0..50).collect::<Vec<_>>());
    }
}
