//! What can lie on or swim over the seabed: a catalogue of classes and, per instance, its pose
//! over time and its look (shape, colour, pattern) as a function of object-local coordinates.

use std::f32::consts::{PI, TAU};

use super::noise::{angular, hash2, unit, value2, Rng};

/// How a class moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    Still,
    /// Swims along its heading (m/s), meandering.
    Swim(f32, f32),
    /// Walks sideways (m/s).
    Crawl(f32, f32),
    /// Drifts slowly with the current (m/s).
    Drift(f32, f32),
}

/// The geometric family of a class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    Roundfish,
    Flatfish,
    Crab,
    Starfish,
    Urchin,
    Sponge,
    Can,
    Bottle,
    Tyre,
    Rope,
    Bag,
    Debris,
}

/// One class of object.
#[derive(Clone, Copy, Debug)]
pub struct ClassSpec {
    pub name: &'static str,
    pub shape: Shape,
    /// Length of the object's longest extent (m), min and max.
    pub size_m: (f32, f32),
    /// Base colours (linear reflectance) one of which an instance takes.
    pub palette: &'static [[f32; 3]],
    pub motion: Motion,
    /// Whether it is an animal (a biologist's concern) rather than debris.
    pub biological: bool,
}

/// The catalogue.
pub const CLASSES: &[ClassSpec] = &[
    ClassSpec {
        name: "roundfish",
        shape: Shape::Roundfish,
        size_m: (0.30, 0.65),
        palette: &[[0.42, 0.44, 0.36], [0.52, 0.50, 0.44], [0.36, 0.40, 0.42]],
        motion: Motion::Swim(0.15, 0.45),
        biological: true,
    },
    ClassSpec {
        name: "flatfish",
        shape: Shape::Flatfish,
        size_m: (0.25, 0.45),
        palette: &[[0.48, 0.40, 0.28], [0.42, 0.38, 0.30]],
        motion: Motion::Swim(0.0, 0.08),
        biological: true,
    },
    ClassSpec {
        name: "crab",
        shape: Shape::Crab,
        size_m: (0.22, 0.42),
        palette: &[[0.62, 0.28, 0.14], [0.55, 0.22, 0.12], [0.66, 0.40, 0.20]],
        motion: Motion::Crawl(0.02, 0.10),
        biological: true,
    },
    ClassSpec {
        name: "starfish",
        shape: Shape::Starfish,
        size_m: (0.18, 0.36),
        palette: &[[0.88, 0.40, 0.14], [0.80, 0.22, 0.16], [0.55, 0.24, 0.45]],
        motion: Motion::Still,
        biological: true,
    },
    ClassSpec {
        name: "sea-urchin",
        shape: Shape::Urchin,
        size_m: (0.10, 0.18),
        palette: &[[0.30, 0.12, 0.26], [0.22, 0.16, 0.12], [0.55, 0.30, 0.40]],
        motion: Motion::Still,
        biological: true,
    },
    ClassSpec {
        name: "sponge",
        shape: Shape::Sponge,
        size_m: (0.18, 0.45),
        palette: &[[0.90, 0.76, 0.30], [0.92, 0.55, 0.25], [0.85, 0.50, 0.55]],
        motion: Motion::Still,
        biological: true,
    },
    ClassSpec {
        name: "soda-can",
        shape: Shape::Can,
        size_m: (0.115, 0.125),
        palette: &[[0.80, 0.08, 0.08], [0.15, 0.30, 0.75], [0.75, 0.75, 0.78]],
        motion: Motion::Still,
        biological: false,
    },
    ClassSpec {
        name: "glass-bottle",
        shape: Shape::Bottle,
        size_m: (0.22, 0.32),
        palette: &[[0.18, 0.48, 0.22], [0.45, 0.28, 0.10], [0.70, 0.78, 0.75]],
        motion: Motion::Still,
        biological: false,
    },
    ClassSpec {
        name: "tyre",
        shape: Shape::Tyre,
        size_m: (0.45, 0.75),
        palette: &[[0.07, 0.07, 0.075], [0.10, 0.09, 0.09]],
        motion: Motion::Still,
        biological: false,
    },
    ClassSpec {
        name: "rope",
        shape: Shape::Rope,
        size_m: (0.8, 1.6),
        palette: &[[0.90, 0.72, 0.15], [0.20, 0.35, 0.80], [0.85, 0.35, 0.10]],
        motion: Motion::Still,
        biological: false,
    },
    ClassSpec {
        name: "plastic-bag",
        shape: Shape::Bag,
        size_m: (0.25, 0.45),
        palette: &[[0.86, 0.86, 0.82], [0.35, 0.55, 0.75], [0.25, 0.25, 0.28]],
        motion: Motion::Drift(0.01, 0.05),
        biological: false,
    },
    ClassSpec {
        name: "metal-debris",
        shape: Shape::Debris,
        size_m: (0.25, 0.7),
        palette: &[[0.50, 0.26, 0.10], [0.40, 0.36, 0.32]],
        motion: Motion::Still,
        biological: false,
    },
];

/// Index of a class by name.
pub fn class_index(name: &str) -> Option<usize> {
    CLASSES.iter().position(|c| c.name.eq_ignore_ascii_case(name))
}

/// One object placed in the scene.
#[derive(Clone, Debug)]
pub struct Instance {
    /// 1-based id (0 is background in masks).
    pub id: u32,
    pub class: usize,
    /// Where it is at `t0` (curvilinear, m).
    pub s0: f64,
    pub n0: f64,
    /// The time the camera passes over it.
    pub t0: f64,
    /// Longest extent (m).
    pub size: f32,
    /// Orientation at t0 (radians in the s-n frame).
    pub heading0: f32,
    pub colour: [f32; 3],
    pub seed: u32,
    /// Speed (m/s), 0 for still objects.
    pub speed: f32,
    pub meander: (f32, f32),
}

/// An instance's state at one moment.
#[derive(Clone, Copy, Debug)]
pub struct Placed {
    pub s: f64,
    pub n: f64,
    pub cos: f32,
    pub sin: f32,
    /// Animation phase (radians).
    pub phase: f32,
    /// Radius (m) outside of which the object has no pixels.
    pub radius: f32,
}

impl Instance {
    pub fn new(id: u32, class: usize, s0: f64, n0: f64, t0: f64, rng: &mut Rng) -> Self {
        let spec = &CLASSES[class];
        let size = rng.range(spec.size_m.0 as f64, spec.size_m.1 as f64) as f32;
        let base = spec.palette[rng.below(spec.palette.len())];
        let bright = rng.range(0.85, 1.12) as f32;
        let colour = base.map(|c| (c * bright * rng.range(0.93, 1.07) as f32).clamp(0.02, 0.98));
        let speed = match spec.motion {
            Motion::Still => 0.0,
            Motion::Swim(a, b) | Motion::Crawl(a, b) | Motion::Drift(a, b) => rng.range(a as f64, b as f64) as f32,
        };
        Instance {
            id,
            class,
            s0,
            n0,
            t0,
            size,
            heading0: rng.range(0.0, TAU as f64) as f32,
            colour,
            seed: rng.u32(),
            speed,
            meander: (rng.range(0.05, 0.25) as f32, rng.range(0.3, 0.9) as f32),
        }
    }

    pub fn spec(&self) -> &'static ClassSpec {
        &CLASSES[self.class]
    }

    /// Pose at time t.
    pub fn at(&self, t: f64) -> Placed {
        let dt = (t - self.t0) as f32;
        let (mut s, mut n, mut heading) = (self.s0, self.n0, self.heading0);
        if self.speed > 0.0 {
            let (amp, w) = self.meander;
            // Direction of travel: along the body for swimmers, sideways for crabs.
            let travel = match self.spec().motion {
                Motion::Crawl(..) => self.heading0 + PI / 2.0,
                _ => self.heading0,
            };
            let (c, sn) = (travel.cos(), travel.sin());
            let along = self.speed * dt;
            let side = amp * (w * dt).sin();
            s += (along * c - side * sn) as f64;
            n += (along * sn + side * c) as f64;
            if matches!(self.spec().motion, Motion::Swim(..)) {
                heading += (amp * w * (w * dt).cos() / self.speed.max(0.05)).atan();
            }
        }
        let phase = match self.spec().motion {
            Motion::Swim(..) => dt * (6.0 + 10.0 * self.speed),
            Motion::Crawl(..) => dt * 5.0,
            _ => 0.0,
        };
        Placed { s, n, cos: heading.cos(), sin: heading.sin(), phase, radius: self.size * 0.62 }
    }

    /// The object's look at local coordinates (a along its axis, b across, both in units of its
    /// size, so it spans about -0.5..0.5): reflectance and coverage (alpha, 0..1).
    #[inline]
    pub fn sample(&self, a: f32, b: f32, phase: f32) -> Option<([f32; 3], f32)> {
        let col = self.colour;
        let seed = self.seed;
        match self.spec().shape {
            Shape::Roundfish => roundfish(a, b, phase, col, seed),
            Shape::Flatfish => flatfish(a, b, col, seed),
            Shape::Crab => crab(a, b, phase, col),
            Shape::Starfish => starfish(a, b, col, seed),
            Shape::Urchin => urchin(a, b, col, seed),
            Shape::Sponge => sponge(a, b, col, seed),
            Shape::Can => can(a, b, col),
            Shape::Bottle => bottle(a, b, col),
            Shape::Tyre => tyre(a, b, col),
            Shape::Rope => rope(a, b, col, seed),
            Shape::Bag => bag(a, b, col, seed),
            Shape::Debris => debris(a, b, col, seed),
        }
    }
}

#[inline]
fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

#[inline]
fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// Distance from p to the segment a–b.
#[inline]
fn seg_dist(px: f32, py: f32, ax: f32, ay: f32, bx: f32, by: f32) -> f32 {
    let (dx, dy) = (bx - ax, by - ay);
    let t = (((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    (px - ax - t * dx).hypot(py - ay - t * dy)
}

fn roundfish(a: f32, b: f32, phase: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    // Body bends in a travelling wave, stronger toward the tail (head at +a).
    let b = b - 0.035 * (6.0 * a - phase).sin() * (0.55 - a);
    let half = if a > -0.38 && a < 0.5 {
        let u = (a - 0.06) / 0.44;
        0.105 * (1.0 - u * u).max(0.0).sqrt()
    } else {
        0.0
    };
    if b.abs() < half {
        let side = b.abs() / half;
        let back = scale(col, 0.7);
        let flank = mix(col, [0.75, 0.75, 0.7], 0.35);
        let mut c = mix(back, flank, side);
        // Speckles and a lateral line.
        if value2(a * 40.0, b * 40.0, seed) > 0.78 {
            c = scale(c, 0.75);
        }
        if (side - 0.55).abs() < 0.05 && a < 0.3 {
            c = scale(c, 1.15);
        }
        if a > 0.38 && side > 0.25 && side < 0.6 && (a - 0.43).abs() < 0.025 {
            c = [0.05, 0.05, 0.05]; // eyes
        }
        return Some((scale(c, 0.8 + 0.2 * (1.0 - side * side).sqrt()), 1.0));
    }
    // Pectoral fins.
    let fin = ((a - 0.18) / 0.07).powi(2) + ((b.abs() - 0.12) / 0.05).powi(2);
    if fin < 1.0 {
        return Some((mix(col, [0.8, 0.8, 0.78], 0.3), 0.65));
    }
    // Forked tail.
    if (-0.52..=-0.36).contains(&a) {
        let w = 0.02 + (-0.36 - a) * 0.9;
        let notch = if a < -0.45 { (-0.45 - a) * 0.8 } else { 0.0 };
        if b.abs() < w && b.abs() > notch {
            return Some((scale(col, 0.75), 0.85));
        }
    }
    None
}

fn flatfish(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let body = (a / 0.42).powi(2) + (b / 0.24).powi(2);
    let fringe = (a / 0.48).powi(2) + (b / 0.3).powi(2);
    let tail = a < -0.4 && a > -0.52 && b.abs() < 0.06 + (-0.4 - a) * 0.6;
    if body < 1.0 {
        let mut c = scale(col, 0.85 + 0.3 * value2(a * 9.0, b * 9.0, seed));
        // Orange spots of a plaice.
        let (cx, cy) = ((a * 9.0).floor() as i32, (b * 9.0).floor() as i32);
        let h = hash2(cx, cy, seed ^ 0x55);
        if unit(h) < 0.35 {
            let (ox, oy) = (cx as f32 + 0.5, cy as f32 + 0.5);
            if (a * 9.0 - ox).hypot(b * 9.0 - oy) < 0.3 {
                c = [0.85, 0.42, 0.12];
            }
        }
        if a > 0.25 && a < 0.33 && (b - 0.05).abs() < 0.09 && ((b - 0.05).abs() - 0.05).abs() < 0.025 {
            c = [0.08, 0.07, 0.06];
        }
        return Some((c, 1.0));
    }
    if fringe < 1.0 || tail {
        return Some((mix(col, [0.7, 0.65, 0.55], 0.25), 0.8));
    }
    None
}

fn crab(a: f32, b: f32, phase: f32, col: [f32; 3]) -> Option<([f32; 3], f32)> {
    // Carapace wider than long; front toward +a.
    let body = (a / 0.2).powi(2) + (b / 0.27).powi(2);
    if body < 1.0 {
        let shade = 0.7 + 0.3 * (1.0 - body).sqrt();
        let rim = if body > 0.8 { 0.8 } else { 1.0 };
        return Some((scale(col, shade * rim), 1.0));
    }
    // Claws.
    for side in [-1.0f32, 1.0] {
        let cl = ((a - 0.3) / 0.09).powi(2) + ((b - side * 0.16) / 0.06).powi(2);
        if cl < 1.0 {
            let tip = if a > 0.36 { [0.12, 0.08, 0.06] } else { scale(col, 0.95) };
            return Some((tip, 1.0));
        }
        if seg_dist(a, b, 0.12, side * 0.12, 0.26, side * 0.16) < 0.03 {
            return Some((scale(col, 0.85), 1.0));
        }
    }
    // Four walking legs a side, two segments each, stepping with the phase.
    let bs = b.abs();
    let side = if b >= 0.0 { 1.0 } else { -1.0 };
    for k in 0..4 {
        let step = 0.03 * (phase + k as f32 * 1.6 + if side > 0.0 { 0.0 } else { PI }).sin();
        let ax = 0.08 - k as f32 * 0.07;
        let kx = ax + 0.02 - k as f32 * 0.03 + step;
        let (ky, fy) = (0.38, 0.47);
        let fx = kx - 0.05 - k as f32 * 0.025;
        if seg_dist(a, bs, ax, 0.22, kx, ky) < 0.022 || seg_dist(a, bs, kx, ky, fx, fy) < 0.016 {
            return Some((scale(col, 0.8), 1.0));
        }
    }
    None
}

fn starfish(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if r > 0.5 {
        return None;
    }
    let th = b.atan2(a) + 0.4 * r * (unit(seed) - 0.5);
    let arm = (0.5 + 0.5 * (5.0 * th).cos()).powf(1.8);
    let edge = 0.5 * (0.2 + 0.8 * arm) * (0.9 + 0.1 * angular(th, 5, seed));
    if r < edge {
        let mut c = scale(col, 0.75 + 0.25 * (1.0 - r / edge));
        if value2(a * 60.0, b * 60.0, seed) > 0.72 {
            c = mix(c, [0.95, 0.9, 0.8], 0.4);
        }
        return Some((c, 1.0));
    }
    None
}

fn urchin(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if r > 0.5 {
        return None;
    }
    if r < 0.3 {
        let c = scale(col, 0.6 + 0.5 * (1.0 - r / 0.3));
        return Some((c, 1.0));
    }
    let th = b.atan2(a);
    let spike = (0.5 + 0.5 * (36.0 * th + 3.0 * angular(th, 9, seed)).cos()).powi(6);
    if r < 0.3 + 0.2 * spike {
        return Some((scale(col, 1.2), 0.9));
    }
    None
}

fn sponge(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if r > 0.5 {
        return None;
    }
    let th = b.atan2(a);
    let edge = 0.5 * (0.62 + 0.38 * angular(th, 7, seed));
    if r < edge {
        let mut c = scale(col, 0.75 + 0.3 * value2(a * 14.0, b * 14.0, seed));
        // Oscula: dark pores.
        let (cx, cy) = ((a * 12.0).floor() as i32, (b * 12.0).floor() as i32);
        if unit(hash2(cx, cy, seed)) < 0.3 && (a * 12.0 - cx as f32 - 0.5).hypot(b * 12.0 - cy as f32 - 0.5) < 0.25 {
            c = scale(col, 0.35);
        }
        return Some((c, 1.0));
    }
    None
}

fn can(a: f32, b: f32, col: [f32; 3]) -> Option<([f32; 3], f32)> {
    let hb = 0.27;
    if a.abs() > 0.5 || b.abs() > hb {
        return None;
    }
    let across = b / hb;
    let shade = 0.55 + 0.45 * (1.0 - across * across).sqrt();
    let mut c = if a.abs() > 0.43 { [0.78, 0.78, 0.8] } else { col };
    if (a * 6.0 + across).sin().abs() < 0.12 && a.abs() < 0.4 {
        c = [0.92, 0.92, 0.92];
    }
    let spec = (-((across - 0.35) / 0.12).powi(2)).exp() * 0.5;
    let c = scale(c, shade);
    Some(([c[0] + spec, c[1] + spec, c[2] + spec], 1.0))
}

fn bottle(a: f32, b: f32, col: [f32; 3]) -> Option<([f32; 3], f32)> {
    // Base at -a, neck toward +a.
    let half = if !(-0.5..=0.5).contains(&a) {
        return None;
    } else if a < 0.18 {
        0.16
    } else if a < 0.3 {
        0.16 - (a - 0.18) / 0.12 * 0.1
    } else {
        0.06
    };
    let end = if a < -0.45 { ((a + 0.45) / 0.05).powi(2) } else { 0.0 };
    let across = b / half;
    if across.abs() > 1.0 || across * across + end > 1.0 {
        return None;
    }
    let spec = (-((across + 0.4) / 0.1).powi(2)).exp() * 0.6;
    let c = scale(col, 0.7 + 0.3 * (1.0 - across * across).sqrt());
    Some(([c[0] + spec, c[1] + spec, c[2] + spec], 0.68 + 0.3 * spec))
}

fn tyre(a: f32, b: f32, col: [f32; 3]) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if !(0.29..=0.5).contains(&r) {
        return None;
    }
    let u = (r - 0.395) / 0.105;
    let shade = 0.6 + 0.6 * (1.0 - u * u).max(0.0).sqrt();
    let th = b.atan2(a);
    let tread = if r > 0.44 && (48.0 * th).sin() > 0.3 { 0.55 } else { 1.0 };
    Some((scale([col[0] + 0.05, col[1] + 0.05, col[2] + 0.05], shade * tread), 1.0))
}

fn rope(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    if a.abs() > 0.5 {
        return None;
    }
    let p = unit(seed) * TAU;
    let centre = 0.14 * (TAU * 1.3 * a + p).sin() + 0.05 * (TAU * 3.1 * a + 2.0 * p).sin();
    let d = (b - centre).abs() / 0.022;
    if d > 1.0 {
        return None;
    }
    let strand = 0.75 + 0.25 * (TAU * (a * 55.0 + (b - centre) * 25.0)).sin();
    let shade = 0.55 + 0.45 * (1.0 - d * d).sqrt();
    Some((scale(col, shade * strand), 1.0))
}

fn bag(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if r > 0.5 {
        return None;
    }
    let th = b.atan2(a);
    let edge = 0.5 * (0.55 + 0.45 * angular(th, 6, seed));
    if r > edge {
        return None;
    }
    let crease = 1.0 - (value2(a * 7.0, b * 7.0, seed) - 0.5).abs() * 2.0;
    let c = scale(col, 0.75 + 0.35 * crease.powi(4));
    Some((c, 0.72))
}

fn debris(a: f32, b: f32, col: [f32; 3], seed: u32) -> Option<([f32; 3], f32)> {
    let r = a.hypot(b);
    if r > 0.5 {
        return None;
    }
    // A polygon: radius interpolated linearly between 7 random vertices.
    let th = b.atan2(a);
    let x = (th / TAU).rem_euclid(1.0) * 7.0;
    let i = x.floor() as i32;
    let f = x - i as f32;
    let ra = 0.25 + 0.25 * unit(hash2(i.rem_euclid(7), 1, seed));
    let rb = 0.25 + 0.25 * unit(hash2((i + 1).rem_euclid(7), 1, seed));
    let edge = ra + (rb - ra) * f;
    if r > edge {
        return None;
    }
    let rust = value2(a * 10.0, b * 10.0, seed);
    let mut c = if rust > 0.55 { col } else { mix(col, [0.18, 0.14, 0.1], 0.6) };
    if r > edge - 0.03 {
        c = scale(c, 1.35);
    }
    Some((c, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every class covers a reasonable part of its unit square and has pixels near the centre.
    #[test]
    fn every_class_has_a_visible_shape() {
        let mut rng = Rng::new(1);
        for (k, spec) in CLASSES.iter().enumerate() {
            let inst = Instance::new(1, k, 0.0, 0.0, 0.0, &mut rng);
            let mut covered = 0;
            let n = 100;
            for i in 0..n {
                for j in 0..n {
                    let (a, b) = (i as f32 / n as f32 - 0.5, j as f32 / n as f32 - 0.5);
                    if let Some((_, alpha)) = inst.sample(a, b, 0.0) {
                        assert!(a.hypot(b) <= 0.62, "{} outside its radius", spec.name);
                        if alpha >= 0.5 {
                            covered += 1;
                        }
                    }
                }
            }
            let frac = covered as f32 / (n * n) as f32;
            assert!(frac > 0.02 && frac < 0.9, "{}: coverage {frac}", spec.name);
        }
        assert!(CLASSES.len() >= 12);
    }
}
