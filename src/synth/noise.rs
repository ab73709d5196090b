//! Deterministic hashing and value noise: every pixel of every frame is a pure function of the
//! seed and world coordinates, so frames can be rendered in any order on any thread.

/// A well-mixed 32-bit hash of two integers and a seed.
#[inline]
pub fn hash2(x: i32, y: i32, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343) ^ (y as u32).wrapping_mul(0xd816_3841) ^ seed.wrapping_mul(0xcb1a_b31f).rotate_left(7);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

/// A hash of three integers (e.g. pixel x, y and frame index).
#[inline]
pub fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    hash2(x, y ^ z.wrapping_mul(0x1b87_3593_u32 as i32), seed ^ (z as u32).wrapping_mul(0x9e37_79b9))
}

/// Maps a hash to [0, 1).
#[inline]
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// A second, independent unit value from the same hash.
#[inline]
pub fn unit_b(h: u32) -> f32 {
    unit(h.wrapping_mul(0x9e37_79b9) ^ (h >> 16))
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [0, 1), smooth, with features about one unit apart.
#[inline]
pub fn value2(x: f32, y: f32, seed: u32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let a = unit(hash2(ix, iy, seed));
    let b = unit(hash2(ix + 1, iy, seed));
    let c = unit(hash2(ix, iy + 1, seed));
    let d = unit(hash2(ix + 1, iy + 1, seed));
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// floor() as an integer without a libm call (baseline x86-64 has no SSE4.1 round).
#[inline]
pub fn floor_i(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i - 1
    } else {
        i
    }
}

/// floor() of an f32 without a libm call.
#[inline]
pub fn floor_f(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x {
        i - 1.0
    } else {
        i
    }
}

/// sin(2π·p) to within 6 % by two parabolas; for texture only.
#[inline]
pub fn sin_turns(p: f32) -> f32 {
    let t = p - floor_f(p);
    if t < 0.5 {
        16.0 * t * (0.5 - t)
    } else {
        -16.0 * (t - 0.5) * (1.0 - t)
    }
}

/// Per-cell white noise in [0, 1): one hash, constant over each unit cell.
#[inline]
pub fn cell2d(x: f64, y: f64, seed: u32) -> f32 {
    unit(hash2(floor_i(x) as i32, floor_i(y) as i32, seed))
}

/// Two independent value noises on the same lattice, from the same four hashes.
#[inline]
pub fn value2d_pair(x: f64, y: f64, seed: u32) -> (f32, f32) {
    let (ix, iy) = (floor_i(x), floor_i(y));
    let (tx, ty) = (smooth((x - ix as f64) as f32), smooth((y - iy as f64) as f32));
    let (ix, iy) = (ix as i32, iy as i32);
    let ha = hash2(ix, iy, seed);
    let hb = hash2(ix.wrapping_add(1), iy, seed);
    let hc = hash2(ix, iy.wrapping_add(1), seed);
    let hd = hash2(ix.wrapping_add(1), iy.wrapping_add(1), seed);
    let lerp = |a: f32, b: f32, c: f32, d: f32| {
        let top = a + (b - a) * tx;
        let bottom = c + (d - c) * tx;
        top + (bottom - top) * ty
    };
    (lerp(unit(ha), unit(hb), unit(hc), unit(hd)), lerp(unit_b(ha), unit_b(hb), unit_b(hc), unit_b(hd)))
}

/// [`value2`] for large coordinates (kilometres of seabed at centimetre scale): the lattice cell
/// is found in f64, the interpolation done in f32.
#[inline]
pub fn value2d(x: f64, y: f64, seed: u32) -> f32 {
    let (fx, fy) = (floor_i(x), floor_i(y));
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (smooth((x - fx as f64) as f32), smooth((y - fy as f64) as f32));
    let a = unit(hash2(ix, iy, seed));
    let b = unit(hash2(ix.wrapping_add(1), iy, seed));
    let c = unit(hash2(ix, iy.wrapping_add(1), seed));
    let d = unit(hash2(ix.wrapping_add(1), iy.wrapping_add(1), seed));
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// Fractal sum of `octaves` layers of value noise, normalised to [0, 1).
#[inline]
pub fn fbm2(x: f32, y: f32, seed: u32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value2(x * f + o as f32 * 17.3, y * f - o as f32 * 9.1, seed.wrapping_add(o * 101));
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    sum / norm
}

/// Periodic 1-D value noise over an angle: `period` features around the circle, in [0, 1).
#[inline]
pub fn angular(theta: f32, period: u32, seed: u32) -> f32 {
    let turns = theta / std::f32::consts::TAU;
    let x = (turns - floor_f(turns)) * period as f32;
    let i = floor_f(x) as i32;
    let t = smooth(x - i as f32);
    let a = unit(hash2(i.rem_euclid(period as i32), 7, seed));
    let b = unit(hash2((i + 1).rem_euclid(period as i32), 7, seed));
    a + (b - a) * t
}

pub use crate::rng::Rng;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_helpers_match_their_slow_forms() {
        for x in [-2.5, -1.0, -0.2, 0.0, 0.7, 3.0, 1e6 + 0.5, -1e6 - 0.5] {
            assert_eq!(floor_i(x), x.floor() as i64, "{x}");
        }
        for i in 0..100 {
            let p = i as f32 / 37.0 - 1.0;
            assert!((sin_turns(p) - (std::f32::consts::TAU * p).sin()).abs() < 0.06, "{p}");
        }
        let (a, b) = value2d_pair(3.3, 4.4, 1);
        assert!((0.0..1.0).contains(&a) && (0.0..1.0).contains(&b) && a != b);
    }

    #[test]
    fn noise_is_bounded_and_continuous() {
        let mut prev = value2(0.0, 0.3, 9);
        for i in 1..2000 {
            let x = i as f32 * 0.01;
            let v = value2(x, 0.3, 9);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "jump at {x}");
            prev = v;
        }
        let a = angular(0.001, 12, 3);
        let b = angular(std::f32::consts::TAU - 0.001, 12, 3);
        assert!((a - b).abs() < 0.01, "angular noise must wrap around");
    }
}
