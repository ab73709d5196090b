//! Reconstruction by inpainting (RIAD, Zavrtanik et al. 2021), experimental: the picture is cut
//! into square blocks, the blocks are split into `parts` disjoint sets, and each set in turn is
//! hidden (set to the frame's channel means) before the autoencoder sees the picture; each pixel's
//! reconstruction is taken from the pass that hid it. The network must predict a block from its
//! context, so it cannot copy an object through. The model file says whether a model inpaints
//! ([`super::config::AeConfig::inpaint`]); the fast path ([`super::fast`]) scores with it and the
//! hand-written training step ([`super::backprop`]) trains with it.

use super::config::Inpaint;

fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of the blocks' split when a review scores frames: one fixed split, so that every
/// frame is scored alike.
pub const SCORING_SEED: u64 = 0;

/// The part each pixel's block belongs to (a plane, row-major), the blocks assigned to parts by
/// a hash of `seed` and the block's index: at scoring one fixed split, in training a new one for
/// each image of each step.
pub fn parts_of(inp: &Inpaint, h: usize, w: usize, seed: u64) -> Vec<u8> {
    let bw = w.div_ceil(inp.block);
    let cells: Vec<u8> = (0..h.div_ceil(inp.block) * bw)
        .map(|i| (mix(seed.wrapping_mul(0x1_0000_0001).wrapping_add(i as u64)) % inp.parts as u64) as u8)
        .collect();
    let mut out = Vec::with_capacity(h * w);
    for y in 0..h {
        let row = &cells[(y / inp.block) * bw..];
        out.extend((0..w).map(|x| row[x / inp.block]));
    }
    out
}

/// Training's mask for image `index` of the batch at `step` (counted from 1): the seed of its
/// split, and the part hidden.
pub fn training_mask(inp: &Inpaint, step: u64, index: usize) -> (u64, u8) {
    let seed = step.wrapping_mul(1009).wrapping_add(index as u64 * 7919);
    (seed, (seed % inp.parts as u64) as u8)
}

/// `x` (planar RGB) with the pixels of `part` set to `fill` (per channel).
pub fn hide(x: &[f32], parts: &[u8], part: u8, fill: [f32; 3]) -> Vec<f32> {
    let plane = parts.len();
    let mut out = x.to_vec();
    for (c, p) in out.chunks_exact_mut(plane).enumerate() {
        for (v, &q) in p.iter_mut().zip(parts) {
            if q == part {
                *v = fill[c];
            }
        }
    }
    out
}

/// Each pixel from the pass that hid it (`passes[p]` hid part `p`).
pub fn compose(passes: &[Vec<f32>], parts: &[u8]) -> Vec<f32> {
    let plane = parts.len();
    let mut out = vec![0.0f32; passes[0].len()];
    for (c, o) in out.chunks_exact_mut(plane).enumerate() {
        for (i, v) in o.iter_mut().enumerate() {
            *v = passes[parts[i] as usize][c * plane + i];
        }
    }
    out
}

/// The fill of hidden pixels: the frame's mean per channel (after the model's standardisation,
/// zero), from its channel statistics ([`super::gemm::channel_stats`], which a standardising
/// model has already taken).
pub fn fill_of(stats: &[(f32, f32); 3]) -> [f32; 3] {
    [stats[0].0, stats[1].0, stats[2].0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every pixel of a block shares its part, every part is hidden once, and the composite
    /// takes each pixel from the pass that hid it.
    #[test]
    fn each_pixel_is_taken_from_the_pass_that_hid_it() {
        let inp = Inpaint { block: 4, parts: 3 };
        let (h, w) = (10, 13);
        let parts = parts_of(&inp, h, w, 7);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(parts[y * w + x], parts[(y / 4 * 4) * w + x / 4 * 4], "({x}, {y})");
            }
        }
        assert!((0..3u8).all(|p| parts.contains(&p)), "all three parts occur");
        let x: Vec<f32> = (0..3 * h * w).map(|i| i as f32).collect();
        let passes: Vec<Vec<f32>> = (0..3u8)
            .map(|p| {
                let hidden = hide(&x, &parts, p, [-1.0, -2.0, -3.0]);
                for (i, &v) in hidden.iter().enumerate() {
                    let hid = parts[i % (h * w)] == p;
                    assert_eq!(v, if hid { -1.0 - (i / (h * w)) as f32 } else { x[i] });
                }
                hidden.iter().map(|v| v + 1000.0 * p as f32).collect()
            })
            .collect();
        let out = compose(&passes, &parts);
        for (i, &v) in out.iter().enumerate() {
            let p = parts[i % (h * w)] as f32;
            assert_eq!(v, -1.0 - (i / (h * w)) as f32 + 1000.0 * p);
        }
    }
}
