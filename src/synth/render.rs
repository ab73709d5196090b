//! Renders one frame of the scene: camera rays onto the seabed, pipeline and objects, then the
//! water (attenuation, backscatter, light falloff), marine snow, blur, sensor noise and the
//! telemetry overlay. A frame is a pure function of the scene and its index.

use super::font::{draw_text, text_size};
use super::noise::{cell2d, floor_i, hash2, hash3, sin_turns, unit, unit_b, value2d, value2d_pair, Rng};
use super::objects::{Instance, Placed};
use super::route::{Pose, Route, Trajectory};
use super::water::{form, WaterType};
use crate::timefmt::format_timestamp;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Parameters of the look of one dive (seabed, pipe, lights), drawn from the seed.
#[derive(Clone, Debug)]
pub struct Look {
    sand_a: [f32; 3],
    sand_b: [f32; 3],
    ripple_dir: (f32, f32),
    ripple_len: f32,
    ripple_amp: f32,
    pebble_density: f32,
    rock_density: f32,
    rock_colour: [f32; 3],
    pub pipe_radius: f32,
    pipe_colour: [f32; 3],
    growth_colour: [f32; 3],
    growth_level: f32,
    /// Growth above which hydroids and small anemones show as pale dots.
    hydroid_level: f32,
    /// A concrete weight coat: rougher, blotchier texture.
    coated: bool,
    pub joint_spacing: f32,
    joint_offset: f32,
    burial: f32,
    /// Sand over the pipe that is always there (in pipe radii; 0 = none), for half-buried pipe.
    burial_floor: f32,
    /// The side of the pipe (sign of n) its shadow falls on, opposite the lamps.
    shadow_side: f32,
    seed: u32,
}

impl Look {
    pub fn new(rng: &mut Rng) -> Self {
        let warm = rng.range(0.0, 1.0) as f32;
        let sand = [0.60 + 0.08 * warm, 0.55 + 0.03 * warm, 0.42 - 0.04 * warm];
        let v = |rng: &mut Rng, c: [f32; 3], k: f64| c.map(|x| (x * rng.range(1.0 - k, 1.0 + k) as f32).min(0.95));
        let ang = rng.range(0.0, std::f64::consts::PI) as f32;
        Look {
            sand_a: v(rng, sand, 0.06),
            sand_b: v(rng, [sand[0] * 0.8, sand[1] * 0.8, sand[2] * 0.78], 0.08),
            ripple_dir: (ang.cos(), ang.sin()),
            ripple_len: rng.range(0.08, 0.2) as f32,
            ripple_amp: rng.range(0.03, 0.12) as f32,
            pebble_density: rng.range(0.05, 0.3) as f32,
            rock_density: rng.range(0.02, 0.12) as f32,
            rock_colour: v(rng, [0.30, 0.28, 0.25], 0.15),
            pipe_radius: rng.range(0.3, 0.5) as f32,
            pipe_colour: v(rng, [0.40, 0.40, 0.38], 0.08),
            growth_colour: v(rng, [0.30, 0.22, 0.14], 0.2),
            growth_level: rng.range(0.35, 0.75) as f32,
            hydroid_level: 0.86,
            coated: false,
            joint_spacing: 12.2,
            joint_offset: rng.range(0.0, 12.2) as f32,
            burial: rng.range(0.0, 0.9) as f32,
            burial_floor: 0.0,
            shadow_side: -rng.sign() as f32,
            seed: rng.u32(),
        }
    }
}

/// Camera intrinsics for one output size.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub focal: f32,
}

impl Camera {
    /// A camera with a 65° horizontal field of view.
    pub fn new(width: u32, height: u32) -> Self {
        Camera { width, height, focal: (width as f32 / 2.0) / (32.5f32).to_radians().tan() }
    }
}

/// How much is suspended in the water between the camera and the seabed (`synth --particles`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Particles {
    /// As much as the water type makes (murkier water, more): the renderer's own.
    #[default]
    Natural,
    /// None at all.
    None,
    /// Twice the water's own.
    Light,
    /// Forty times the water's own: dense marine snow, lit by the lamps, many near the camera.
    Heavy,
}

impl Particles {
    fn density_factor(self) -> f32 {
        match self {
            Particles::Natural => 1.0,
            Particles::None => 0.0,
            Particles::Light => 2.0,
            Particles::Heavy => 40.0,
        }
    }
}

/// How the pipeline looks (`synth --pipe`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PipeLook {
    /// As the seed draws it: some growth, some burial (the renderer's own).
    #[default]
    Drawn,
    /// Clean steel grey: no growth, nowhere buried.
    Bare,
    /// Concrete weight coat: pale, rough, a little growth.
    Coated,
    /// Heavily fouled: covered in growth, hydroids and anemones all over.
    Fouled,
    /// Half-buried: sand over the pipe all along, only its crown showing in places.
    Buried,
}

/// Boulders, rocks, pebbles and shells on the seabed: normal clutter (`synth --clutter`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Clutter {
    /// As many as the seed draws (the renderer's own).
    #[default]
    Drawn,
    /// Bare sand.
    None,
    /// A boulder field with a shell bed: many large rocks, pebbles and shells everywhere.
    Dense,
}

/// Everything a frame needs.
#[derive(Debug)]
pub struct Scene {
    pub route: Route,
    pub trajectory: Trajectory,
    pub look: Look,
    pub water: WaterType,
    pub camera: Camera,
    pub fps: f64,
    /// Sorted by `t0`.
    pub objects: Vec<Instance>,
    pub overlay: bool,
    pub start_unix_s: f64,
    exposure: f32,
    /// Colour gains, and the focus and motion blur radii in this frame size's pixels.
    cast: [f32; 3],
    focus_radius: usize,
    motion_radius: usize,
    snow_density: f32,
    /// Particles nearer the camera than this (m) are drawn out of focus, as large faint discs
    /// (0 = all in focus).
    defocus_near_m: f32,
    /// Backscatter (veiling light) as a multiple of the water's own.
    haze: f32,
    noise_sigma: f32,
    seed: u32,
    gamma_lut: Vec<u8>,
    /// Relative irradiance of the lamps' beam for each pixel direction.
    beam: Vec<f32>,
    /// exp(ln τ · 2d) per channel for d = k · TRANS_STEP.
    trans: Vec<[f32; 3]>,
    ground: GroundCache,
}

/// The static ground (seabed and pipe: reflectance and height) as texture tiles in (s, n),
/// computed once and shared by all frames that see them. Tiles are a pure function of their
/// position, so which thread makes one, and when, does not change a pixel.
struct GroundCache {
    texel: f64,
    tiles: Mutex<HashMap<(i32, i32), Arc<Tile>>>,
}

/// TILE × TILE texels plus one row and column of apron (the neighbours' first texels), so that
/// bilinear lookups never cross tiles.
struct Tile {
    texels: Vec<[f32; 4]>,
}

const TILE: usize = 128;

impl std::fmt::Debug for GroundCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.tiles.lock().map(|t| t.len()).unwrap_or(0);
        write!(f, "GroundCache {{ texel: {}, tiles: {n} }}", self.texel)
    }
}

const TRANS_STEP: f32 = 0.002;

const TRANS_MAX_M: f32 = 24.0;

/// A rendered frame: RGB pixels, the id of the object that covers each pixel (0 = none), and
/// the box of each visible object.
pub struct Rendered {
    pub index: u64,
    pub rgb: Vec<u8>,
    pub ids: Vec<u16>,
    pub boxes: Vec<VisibleBox>,
}

/// Where an object is visible in one frame: pixel box (x0, y0 inclusive; x1, y1 exclusive)
/// and the number of pixels it covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct VisibleBox {
    pub id: u32,
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    pub area: u32,
}

const LUT_SIZE: usize = 4096;

impl Scene {
    /// The same scene with `p` particles in its water (nothing else drawn from the seed moves).
    pub fn with_particles(mut self, p: Particles) -> Self {
        self.snow_density *= p.density_factor();
        self
    }

    /// The same scene exposed `factor` times brighter (or darker) than its automatic exposure.
    pub fn with_exposure(mut self, factor: f32) -> Self {
        self.exposure *= factor;
        self
    }

    /// The same scene through other optics: colour gains `cast` on R, G, B, a focus blur of
    /// radius `focus_px` at 640 pixels wide and a vertical motion blur of `motion_px` at 480 high
    /// (both scaled to the frame). The truth's masks stay the objects' own pixels.
    pub fn with_optics(mut self, cast: [f32; 3], focus_px: f32, motion_px: f32) -> Self {
        self.cast = cast;
        self.focus_radius = (focus_px * self.camera.width as f32 / 640.0).round() as usize;
        self.motion_radius = (0.5 * motion_px * self.camera.height as f32 / 480.0).round() as usize;
        self
    }

    /// The same scene with another pipe look and seabed clutter (the route, objects and the
    /// rest of the seabed stay the seed's).
    pub fn with_ground(mut self, pipe: PipeLook, clutter: Clutter) -> Self {
        let lk = &mut self.look;
        match pipe {
            PipeLook::Drawn => {}
            PipeLook::Bare => {
                lk.growth_level = 2.0;
                lk.burial = 0.0;
                lk.pipe_colour = [0.46, 0.47, 0.47];
            }
            PipeLook::Coated => {
                lk.growth_level = lk.growth_level.max(0.8);
                lk.pipe_colour = [0.62, 0.60, 0.55];
                lk.coated = true;
            }
            PipeLook::Fouled => {
                lk.growth_level = 0.12;
                lk.hydroid_level = 0.72;
            }
            PipeLook::Buried => {
                lk.burial = 0.5;
                lk.burial_floor = 1.0;
            }
        }
        match clutter {
            Clutter::Drawn => {}
            Clutter::None => {
                lk.pebble_density = 0.0;
                lk.rock_density = 0.0;
            }
            Clutter::Dense => {
                lk.pebble_density = 0.6;
                lk.rock_density = 0.8;
            }
        }
        self.ground.tiles.lock().unwrap_or_else(|e| e.into_inner()).clear();
        self
    }

    /// The same scene under other lighting: backscatter `haze` times the water's own, a lamp
    /// hotspot of relative strength `hotspot` off the picture's centre (0 = none; the beam's
    /// falloff towards the edges steepens with it), and particles nearer than `defocus_near_m`
    /// drawn out of focus.
    pub fn with_lighting(mut self, haze: f32, hotspot: f32, defocus_near_m: f32) -> Self {
        self.haze = haze;
        self.defocus_near_m = defocus_near_m;
        if hotspot > 0.0 {
            let (w, h) = (self.camera.width as usize, self.camera.height as usize);
            let f = self.camera.focal;
            for y in 0..h {
                for x in 0..w {
                    let u = (x as f32 + 0.5 - w as f32 / 2.0) / f;
                    let v = (y as f32 + 0.5 - h as f32 / 2.0) / f;
                    let (du, dv) = (u - 0.12, v + 0.06);
                    let spot = hotspot * (-(du * du + dv * dv) / 0.025).exp();
                    let edge = (-(u * u + v * v) * hotspot / 0.6).exp();
                    self.beam[y * w + x] = self.beam[y * w + x] * edge + spot;
                }
            }
        }
        self
    }

    #[allow(clippy::too_many_arguments)]
    pub fn new(
        rng: &mut Rng,
        route: Route,
        trajectory: Trajectory,
        water: WaterType,
        camera: Camera,
        fps: f64,
        mut objects: Vec<Instance>,
        overlay: bool,
        start_unix_s: f64,
    ) -> Self {
        objects.sort_by(|a, b| a.t0.total_cmp(&b.t0));
        let look = Look::new(rng);
        // Expose so that sand under the beam at the nominal altitude comes out mid-grey.
        let probe = form(look.sand_a, 1.0, trajectory.pose(0.0).altitude as f32, &water.ln_tau(), &water.backscatter, 1.0);
        let lum = 0.3 * probe[0] + 0.55 * probe[1] + 0.15 * probe[2];
        let exposure = (0.30 / lum.max(1e-3)).clamp(0.8, 6.0);
        let murk = 1.0 - water.tau[1];
        let gamma_lut = (0..LUT_SIZE).map(|i| ((i as f32 / (LUT_SIZE - 1) as f32).powf(1.0 / 2.2) * 255.0 + 0.5) as u8).collect();
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut beam = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let u = (x as f32 + 0.5 - w as f32 / 2.0) / camera.focal;
                let v = (y as f32 + 0.5 - h as f32 / 2.0) / camera.focal;
                beam.push(0.3 + 0.7 * (-(u * u + 1.3 * v * v) / 0.32).exp());
            }
        }
        let ln_tau = water.ln_tau();
        let trans = (0..=(TRANS_MAX_M / TRANS_STEP) as usize).map(|k| ln_tau.map(|l| (l * 2.0 * k as f32 * TRANS_STEP).exp())).collect();
        // Texels a little finer than a pixel's footprint on the seabed at the nominal altitude.
        let texel = 0.8 * trajectory.pose(0.0).altitude / camera.focal as f64;
        let ground = GroundCache { texel, tiles: Mutex::new(HashMap::new()) };
        Scene {
            ground,
            beam,
            trans,
            route,
            trajectory,
            look,
            water,
            camera,
            fps,
            objects,
            overlay,
            start_unix_s,
            exposure,
            cast: [1.0; 3],
            focus_radius: 0,
            motion_radius: 0,
            snow_density: (0.6 + 6.0 * murk) * rng.range(0.6, 1.4) as f32,
            defocus_near_m: 0.0,
            haze: 1.0,
            noise_sigma: rng.range(0.008, 0.02) as f32,
            seed: rng.u32(),
            gamma_lut,
        }
    }

    pub fn time_of(&self, index: u64) -> f64 {
        index as f64 / self.fps
    }

    pub fn pose_at(&self, index: u64) -> Pose {
        self.trajectory.pose(self.time_of(index))
    }

    /// Ground offset (along, left) in the camera's heading frame of the ray through pixel
    /// centre (x, y), and its range, for a flat seabed at the camera's altitude.
    #[inline]
    fn ray(&self, pose: &Pose, x: f32, y: f32) -> Option<(f32, f32, f32)> {
        let f = self.camera.focal;
        let u = (x - self.camera.width as f32 / 2.0) / f;
        let v = (y - self.camera.height as f32 / 2.0) / f;
        let (st, ct) = (pose.tilt as f32).sin_cos();
        let denom = v * st + ct;
        if denom <= 0.05 {
            return None;
        }
        let t = pose.altitude as f32 / denom;
        Some((t * (st - v * ct), -t * u, t * (u * u + v * v + 1.0).sqrt()))
    }

    /// Bounds (s_min, s_max, n_min, n_max) of the seabed the camera sees, with the centreline's
    /// curvature taken into account.
    fn footprint(&self, pose: &Pose, kappa: f64) -> (f64, f64, f64, f64) {
        let (w, h) = (self.camera.width as f32, self.camera.height as f32);
        let (cy, sy) = (pose.yaw.cos(), pose.yaw.sin());
        let (mut smin, mut smax, mut nmin, mut nmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in [(0.0, 0.0), (w / 2.0, 0.0), (w, 0.0), (0.0, h), (w / 2.0, h), (w, h), (0.0, h / 2.0), (w, h / 2.0)] {
            let (df, dl, _) = self.ray(pose, x, y).unwrap_or((6.0, 0.0, 6.0));
            let ds = df as f64 * cy - dl as f64 * sy;
            let dn = df as f64 * sy + dl as f64 * cy - 0.5 * kappa * ds * ds;
            smin = smin.min(pose.s + ds);
            smax = smax.max(pose.s + ds);
            nmin = nmin.min(pose.n + dn);
            nmax = nmax.max(pose.n + dn);
        }
        (smin, smax, nmin, nmax)
    }

    /// The objects that may show in a frame, placed at the frame's time.
    fn visible_objects(&self, t: f64, bounds: (f64, f64, f64, f64)) -> Vec<(&Instance, Placed)> {
        let (smin, smax, nmin, nmax) = bounds;
        let lo = self.objects.partition_point(|o| o.t0 < t - 90.0);
        let hi = self.objects.partition_point(|o| o.t0 <= t + 90.0);
        let margin = 0.3;
        self.objects[lo..hi]
            .iter()
            .map(|o| (o, o.at(t)))
            .filter(|(_, p)| {
                let r = p.radius as f64 + margin;
                p.s + r >= smin && p.s - r <= smax && p.n + r >= nmin - 0.5 && p.n - r <= nmax + 0.5
            })
            .collect()
    }

    /// Reflectance of the seabed at (s, n) and how much the pipe shadows it.
    #[inline]
    fn seabed(&self, s: f64, n: f64, pipe_half: f32) -> [f32; 3] {
        let lk = &self.look;
        let seed = lk.seed;
        let [large, warp, mid] = self.seabed_low(s, n);
        let grain = 0.5 * value2d(s * 90.0, n * 90.0, seed ^ 2) + 0.5 * cell2d(s * 220.0, n * 220.0, seed ^ 7);
        let phase = (s as f32 * lk.ripple_dir.0 + n as f32 * lk.ripple_dir.1) / lk.ripple_len + 3.0 * warp;
        let ripple = 1.0 + lk.ripple_amp * (0.5 + large) * sin_turns(phase);
        let k = (0.88 + 0.24 * mid) * (0.92 + 0.16 * grain) * ripple;
        let mut c = [
            (lk.sand_a[0] + (lk.sand_b[0] - lk.sand_a[0]) * large) * k,
            (lk.sand_a[1] + (lk.sand_b[1] - lk.sand_a[1]) * large) * k,
            (lk.sand_a[2] + (lk.sand_b[2] - lk.sand_a[2]) * large) * k,
        ];
        // Pebbles and shells: at most one per 10 cm cell.
        let (ci, cj) = (floor_i(s * 10.0) as f64, floor_i(n * 10.0) as f64);
        let h = hash2(ci as i32, cj as i32, seed ^ 4);
        if unit(h) < lk.pebble_density {
            let r = 0.12 + 0.3 * unit_b(h);
            let ox = r + (1.0 - 2.0 * r) * unit(h ^ 0x5bd1_e995);
            let oy = r + (1.0 - 2.0 * r) * unit_b(h ^ 0x5bd1_e995);
            let dx = (s * 10.0 - ci) as f32 - ox;
            let dy = (n * 10.0 - cj) as f32 - oy;
            let d2 = (dx * dx + dy * dy) / (r * r);
            if d2 < 1.0 {
                let tone = unit(h ^ 0x68e3_1da4);
                let pc = if tone < 0.2 { [0.85, 0.82, 0.76] } else { [0.35 + 0.3 * tone, 0.32 + 0.26 * tone, 0.27 + 0.2 * tone] };
                let shade = 0.65 + 0.35 * (1.0 - d2).sqrt();
                c = [pc[0] * shade, pc[1] * shade, pc[2] * shade];
            }
        }
        // Rocks: at most one per 1.6 m cell, partly sunk in the sand.
        let (ri, rj) = (floor_i(s / 1.6) as f64, floor_i(n / 1.6) as f64);
        let h = hash2(ri as i32, rj as i32, seed ^ 5);
        if unit(h) < lk.rock_density {
            let rad = 0.1 + 0.17 * unit_b(h);
            let ox = rad * 1.3 + (1.0 - 2.6 * rad) * unit(h ^ 0x2f7a);
            let oy = rad * 1.3 + (1.0 - 2.6 * rad) * unit_b(h ^ 0x2f7a);
            let dx = (s / 1.6 - ri) as f32 - ox;
            let dy = (n / 1.6 - rj) as f32 - oy;
            let d = dx.hypot(dy);
            if d < rad * 1.3 {
                let th = dy.atan2(dx);
                let edge = rad * (0.8 + 0.45 * super::noise::angular(th, 6, h));
                if d < edge {
                    let q = d / edge;
                    let tex = 0.8 + 0.4 * value2d(s * 25.0, n * 25.0, seed ^ 6);
                    let shade = (0.55 + 0.45 * (1.0 - q * q).sqrt()) * tex;
                    c = lk.rock_colour.map(|x| x * shade);
                }
            }
        }
        // Shadow and occlusion beside the pipe.
        let gap = n.abs() as f32 - pipe_half;
        if gap < 1.0 {
            let occl = 1.0 - 0.35 * (-gap / 0.07).exp();
            let shadow = if n as f32 * lk.shadow_side < 0.0 { 1.0 - 0.45 * (-gap / 0.22).exp() } else { 1.0 };
            c = c.map(|x| x * occl * shadow);
        }
        c
    }

    /// The seabed's low-frequency noises at (s, n): patchiness, ripple warp, mid-scale tone.
    /// They vary over tens of centimetres, so the renderer samples them every few pixels.
    #[inline]
    fn seabed_low(&self, s: f64, n: f64) -> [f32; 3] {
        let seed = self.look.seed;
        let (large, warp) = value2d_pair(s / 2.5, n / 2.5, seed);
        [large, warp, value2d(s * 2.2, n * 2.2, seed ^ 1)]
    }

    /// Reflectance of the pipe at (s, offset n) and the height of its surface above the seabed.
    #[inline]
    fn pipe(&self, s: f64, n: f32) -> ([f32; 3], f32) {
        let lk = &self.look;
        let r = lk.pipe_radius;
        let q = (n / r).clamp(-1.0, 1.0);
        let nz = (1.0 - q * q).sqrt();
        // Position around the circumference (texture coordinate; q ≈ asin q is close enough).
        let phi = (q * (1.0 + 0.17 * q * q)) as f64;
        let (tex, coarse) = value2d_pair(s * 0.8, phi * 1.5, lk.seed ^ 10);
        let tex = if lk.coated { 0.8 + 0.25 * tex + 0.2 * (value2d(s * 12.0, phi * 10.0, lk.seed ^ 11) - 0.5) } else { 0.85 + 0.3 * tex };
        let mut c = lk.pipe_colour.map(|x| x * tex);
        let g = 0.65 * coarse + 0.35 * value2d(s * 4.0, phi * 6.0, lk.seed ^ 12);
        if g > lk.growth_level {
            let amt = ((g - lk.growth_level) * 6.0).min(1.0);
            c = [
                c[0] + (lk.growth_colour[0] - c[0]) * amt,
                c[1] + (lk.growth_colour[1] - c[1]) * amt,
                c[2] + (lk.growth_colour[2] - c[2]) * amt,
            ];
            if amt > 0.6 && value2d(s * 45.0, phi * 45.0, lk.seed ^ 13) > lk.hydroid_level {
                c = [0.82, 0.80, 0.74]; // hydroids, small anemones
            }
        }
        let along = ((s as f32 - lk.joint_offset).rem_euclid(lk.joint_spacing)) - lk.joint_spacing / 2.0;
        if along.abs() < 0.2 {
            let edge = if along.abs() > 0.17 { 0.6 } else { 1.0 };
            c = [0.16 * edge, 0.15 * edge, 0.13 * edge];
        }
        let shade = 0.3 + 0.7 * nz;
        (c.map(|x| x * shade), r * (1.0 + nz))
    }

    /// Half-width of the pipe's visible top at s (less where it is partly buried).
    #[inline]
    fn pipe_half(&self, s: f64) -> f32 {
        let lk = &self.look;
        let r = lk.pipe_radius;
        let sand = (lk.burial_floor + lk.burial * value2d(s / 15.0, 3.5, lk.seed ^ 14) * 1.9) * r;
        if sand <= r {
            r
        } else {
            (r * r - (sand - r) * (sand - r)).max(0.0).sqrt()
        }
    }

    /// Reflectance and height of the static ground (pipe or seabed) at (s, n).
    fn ground_at(&self, s: f64, n: f64) -> [f32; 4] {
        let half = self.pipe_half(s);
        if (n.abs() as f32) < half {
            let (c, h) = self.pipe(s, n as f32);
            [c[0], c[1], c[2], h]
        } else {
            let c = self.seabed(s, n, half);
            [c[0], c[1], c[2], 0.0]
        }
    }

    fn make_tile(&self, ti: i32, tj: i32) -> Tile {
        let texel = self.ground.texel;
        let mut texels = Vec::with_capacity((TILE + 1) * (TILE + 1));
        for a in 0..=TILE {
            let s = (ti as f64 * TILE as f64 + a as f64) * texel;
            for b in 0..=TILE {
                let n = (tj as f64 * TILE as f64 + b as f64) * texel;
                texels.push(self.ground_at(s, n));
            }
        }
        Tile { texels }
    }

    fn tile(&self, ti: i32, tj: i32) -> Arc<Tile> {
        if let Some(t) = self.ground.tiles.lock().expect("tile cache").get(&(ti, tj)) {
            return t.clone();
        }
        // Made outside the lock; a race makes the same tile twice, identically.
        let tile = Arc::new(self.make_tile(ti, tj));
        self.ground.tiles.lock().expect("tile cache").entry((ti, tj)).or_insert(tile).clone()
    }

    /// Drops cached ground behind `s` (metres along the route), keeping memory bounded over a
    /// long dive. Frames behind it can still be rendered; their tiles are made again.
    pub fn forget_ground_before(&self, s: f64) {
        let limit = (s / (self.ground.texel * TILE as f64)).floor() as i32 - 1;
        self.ground.tiles.lock().expect("tile cache").retain(|&(ti, _), _| ti >= limit);
    }

    /// Renders frame `index`. With `with_objects` false the same frame is drawn without any
    /// object (everything else identical), which tests use to check masks against pixels.
    pub fn render(&self, index: u64, with_objects: bool) -> Rendered {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let t = self.time_of(index);
        let pose = self.trajectory.pose(t);
        let kappa = self.route.curvature(pose.s);
        let bounds = self.footprint(&pose, kappa);
        let objects = if with_objects { self.visible_objects(t, bounds) } else { Vec::new() };
        let (cyaw, syaw) = (pose.yaw.cos() as f32, pose.yaw.sin() as f32);
        let back = self.water.backscatter.map(|b| b * self.haze);
        let alt0 = self.trajectory.pose(0.0).altitude as f32;
        // The ground tiles this frame needs, as a small grid.
        let texel = self.ground.texel;
        let tile_m = texel * TILE as f64;
        let (ti0, ti1) = ((bounds.0 / tile_m).floor() as i32, (bounds.1 / tile_m).floor() as i32);
        let (tj0, tj1) = ((bounds.2 / tile_m).floor() as i32, (bounds.3 / tile_m).floor() as i32);
        let cols = (tj1 - tj0 + 1) as usize;
        let rows = (ti1 - ti0 + 1) as usize;
        let grid: Vec<Arc<Tile>> =
            (ti0..=ti1).flat_map(|ti| (tj0..=tj1).map(move |tj| (ti, tj))).map(|(ti, tj)| self.tile(ti, tj)).collect();
        let (gs0, gn0) = (ti0 as f64 * tile_m, tj0 as f64 * tile_m);
        let max_a = (rows * TILE) as f32 - 1.001;
        let max_b = (cols * TILE) as f32 - 1.001;
        let inv_texel = (1.0 / texel) as f32;
        let mut lin = vec![0.0f32; w * h * 3];
        let mut ids = vec![0u16; w * h];
        let f = self.camera.focal;
        let (st, ct) = (pose.tilt as f32).sin_cos();
        let alt = pose.altitude as f32;
        let back_exposed = back.map(|b| b * self.exposure);
        let last_trans = self.trans.len() - 1;
        // Camera position relative to the grid origin, in metres (small: f32 is exact enough).
        let (cs, cn) = ((pose.s - gs0) as f32, (pose.n - gn0) as f32);
        let kap = kappa as f32;
        for y in 0..h {
            let v = (y as f32 + 0.5 - h as f32 / 2.0) / f;
            let denom = v * st + ct;
            let row = &mut lin[y * w * 3..(y + 1) * w * 3];
            if denom <= 0.05 {
                for px in row.chunks_exact_mut(3) {
                    px.copy_from_slice(&back_exposed);
                }
                continue;
            }
            let tt = alt / denom;
            let df = tt * (st - v * ct);
            for x in 0..w {
                let i = y * w + x;
                let u = (x as f32 + 0.5 - w as f32 / 2.0) / f;
                let dl = -tt * u;
                let range = tt * (u * u + v * v + 1.0).sqrt();
                let ds = df * cyaw - dl * syaw;
                let dn = df * syaw + dl * cyaw - 0.5 * kap * ds * ds;
                // Bilinear lookup of the ground texture.
                let ga = ((cs + ds) * inv_texel).clamp(0.0, max_a);
                let gb = ((cn + dn) * inv_texel).clamp(0.0, max_b);
                let (ia, ib) = (ga as usize, gb as usize);
                let (fa, fb) = (ga - ia as f32, gb - ib as f32);
                let tile = &grid[(ia / TILE) * cols + ib / TILE].texels;
                let k = (ia % TILE) * (TILE + 1) + ib % TILE;
                let (t00, t01, t10, t11) = (tile[k], tile[k + 1], tile[k + TILE + 1], tile[k + TILE + 2]);
                let mut g = [0.0f32; 4];
                for c in 0..4 {
                    let top = t00[c] + (t01[c] - t00[c]) * fb;
                    let bottom = t10[c] + (t11[c] - t10[c]) * fb;
                    g[c] = top + (bottom - top) * fa;
                }
                let mut albedo = [g[0], g[1], g[2]];
                let height = g[3];
                if !objects.is_empty() {
                    let (s, n) = (pose.s + ds as f64, pose.n + dn as f64);
                    for (o, p) in &objects {
                        let (du, dv) = ((s - p.s) as f32, (n - p.n) as f32);
                        if du * du + dv * dv > p.radius * p.radius {
                            continue;
                        }
                        let a = (du * p.cos + dv * p.sin) / o.size;
                        let b = (-du * p.sin + dv * p.cos) / o.size;
                        if let Some((c, alpha)) = o.sample(a, b, p.phase) {
                            for k in 0..3 {
                                albedo[k] += (c[k] - albedo[k]) * alpha;
                            }
                            if alpha >= 0.5 {
                                ids[i] = o.id as u16;
                            }
                        }
                    }
                }
                let d = range * ((alt - height) / alt).max(0.1);
                let light = self.beam[i] * (alt0 / d.max(0.3)).min(1.6);
                let tr = &self.trans[((d / TRANS_STEP) as usize).min(last_trans)];
                let px = &mut row[x * 3..x * 3 + 3];
                for c in 0..3 {
                    px[c] = self.exposure * (albedo[c] * light * tr[c] + back[c] * (1.0 - tr[c]));
                }
            }
        }
        self.marine_snow(&mut lin, index, &pose, t);
        if self.cast != [1.0; 3] {
            for px in lin.chunks_exact_mut(3) {
                for c in 0..3 {
                    px[c] *= self.cast[c];
                }
            }
        }
        blur3(&mut lin, w, h);
        // Out of focus: two box passes (close to a Gaussian); moving: one vertical smear.
        for _ in 0..2 * (self.focus_radius > 0) as usize {
            box_blur_lin(&mut lin, w, h, self.focus_radius, self.focus_radius);
        }
        if self.motion_radius > 0 {
            box_blur_lin(&mut lin, w, h, 0, self.motion_radius);
        }
        let mut rgb = vec![0u8; w * h * 3];
        let sigma = self.noise_sigma;
        let top = (LUT_SIZE - 1) as f32;
        for (i, (o, l)) in rgb.chunks_exact_mut(3).zip(lin.chunks_exact(3)).enumerate() {
            // One hash a pixel gives three roughly Gaussian values (sums of two 5-bit uniforms).
            let hsh = hash3(i as i32, 0, index as i32, self.seed);
            for c in 0..3 {
                let bits = hsh >> (c * 10);
                let g = ((bits & 31) as f32 + ((bits >> 5) & 31) as f32 - 31.0) * (2.45 / 31.0);
                let v = (l[c] + g * sigma * (0.6 + l[c])).clamp(0.0, 1.0);
                o[c] = self.gamma_lut[(v * top) as usize];
            }
        }
        if self.overlay {
            self.draw_overlay(&mut rgb, t, &pose);
        }
        let boxes = boxes_of(&ids, w as u32, h as u32);
        Rendered { index, rgb, ids, boxes }
    }

    /// Particles in the water between the camera and the seabed, lit by the ROV's lamps.
    fn marine_snow(&self, lin: &mut [f32], index: u64, pose: &Pose, t: f64) {
        let (w, h) = (self.camera.width as i32, self.camera.height as i32);
        let f = self.camera.focal;
        let (st, ct) = (pose.tilt as f32).sin_cos();
        let (cy, sy) = (pose.yaw.cos() as f32, pose.yaw.sin() as f32);
        let alt = pose.altitude as f32;
        let cell = 0.5f64;
        let c0 = ((pose.s - 2.0) / cell).floor() as i64;
        let c1 = ((pose.s + 5.0) / cell).ceil() as i64;
        let per_cell = self.snow_density;
        for c in c0..c1 {
            let hc = hash2(c as i32, 99, self.seed ^ 0x51);
            let count = (per_cell * (0.5 + unit(hc))) as u32;
            for k in 0..count {
                let hp = hash2(c as i32, k as i32, self.seed ^ 0x52);
                let hq = hash2(k as i32, c as i32, self.seed ^ 0x53);
                // Slow sinking and drift with the current.
                let height = (unit(hp) * (alt - 0.25) - 0.03 * t as f32).rem_euclid(alt - 0.25) + 0.1;
                let ps = c as f64 * cell + unit_b(hp) as f64 * cell + 0.04 * t;
                let pn = -3.0 + 6.0 * unit(hq) as f64;
                let ds = (ps - pose.s) as f32;
                let dn = (pn - pose.n) as f32;
                let pf = ds * cy + dn * sy;
                let pl = -ds * sy + dn * cy;
                let pu = height - alt;
                let (xc, yc, zc) = (-pl, -(ct * pf + st * pu), -ct * pu + st * pf);
                if zc < 0.15 {
                    continue;
                }
                let px = w as f32 / 2.0 + f * xc / zc;
                let py = h as f32 / 2.0 + f * yc / zc;
                let near = zc < self.defocus_near_m;
                let size = if near {
                    // Out of focus: a faint disc much wider than the particle.
                    (f * 0.012 / zc).clamp(3.0, 40.0)
                } else {
                    (f * (0.002 + 0.004 * unit_b(hq)) / zc).clamp(0.6, 6.0)
                };
                let bright = (0.25 + 0.6 * unit(hq ^ 0x77)) * self.exposure * (1.2 / zc).min(1.5) * if near { 0.12 } else { 1.0 };
                let r = if near { size.ceil() as i32 } else { (size * 2.0).ceil() as i32 };
                let (ix, iy) = (px as i32, py as i32);
                if ix + r < 0 || iy + r < 0 || ix - r >= w || iy - r >= h {
                    continue;
                }
                for yy in (iy - r).max(0)..(iy + r + 1).min(h) {
                    for xx in (ix - r).max(0)..(ix + r + 1).min(w) {
                        let d2 = ((xx as f32 - px).powi(2) + (yy as f32 - py).powi(2)) / (size * size);
                        let a = if near {
                            if d2 > 1.0 {
                                continue;
                            }
                            bright * (1.0 - d2 * d2)
                        } else {
                            if d2 > 4.0 {
                                continue;
                            }
                            bright * (-d2).exp()
                        };
                        let i = (yy as usize * w as usize + xx as usize) * 3;
                        lin[i] += a * 0.85;
                        lin[i + 1] += a * 0.95;
                        lin[i + 2] += a * 0.9;
                    }
                }
            }
        }
        let _ = index;
    }

    /// Burned-in telemetry as survey ROVs record it: date and time, depth, heading, KP.
    fn draw_overlay(&self, rgb: &mut [u8], t: f64, pose: &Pose) {
        let (w, h) = (self.camera.width, self.camera.height);
        let tel = self.telemetry(t, pose);
        let (line1, line2) = overlay_lines(&tel);
        let scale = overlay_scale(w);
        draw_text(rgb, w, h, 8, 8, scale, &line1, [240, 240, 230]);
        draw_text(rgb, w, h, 8, h.saturating_sub(8 + 7 * scale), scale, &line2, [240, 240, 120]);
    }

    /// What the ROV's sensors say at time t.
    pub fn telemetry(&self, t: f64, pose: &Pose) -> Telemetry {
        let (x, y) = self.route.to_xy(pose.s, pose.n);
        let (lat, lon) = self.route.lat_lon(x, y);
        let heading = Route::compass(self.route.heading_at(pose.s) + pose.yaw);
        let seabed = self.route.seabed_depth(pose.s);
        Telemetry {
            time_s: t,
            timestamp: format_timestamp(self.start_unix_s + t, 2),
            latitude: lat,
            longitude: lon,
            depth_m: seabed - pose.altitude,
            altitude_m: pose.altitude,
            heading_deg: heading,
            kp_km: self.route.kp0_km + pose.s / 1000.0,
        }
    }
}

fn overlay_scale(width: u32) -> u32 {
    if width >= 600 {
        2
    } else {
        1
    }
}

fn overlay_lines(tel: &Telemetry) -> (String, String) {
    (
        format!("{}  ROV-1 PIPELINE SURVEY", tel.timestamp),
        format!("DEPTH {:7.2} M  ALT {:4.2} M  HDG {:05.1}°  KP {:8.3}", tel.depth_m, tel.altitude_m, tel.heading_deg, tel.kp_km),
    )
}

/// Rectangles [x0, y0, x1, y1) that hold the overlay's two lines (with their outline).
pub fn overlay_regions(width: u32, height: u32) -> Vec<[u32; 4]> {
    let scale = overlay_scale(width);
    let sample = Telemetry {
        time_s: 0.0,
        timestamp: "2026-06-01T08:00:00.00Z".into(),
        latitude: 0.0,
        longitude: 0.0,
        depth_m: -1000.0,
        altitude_m: 10.0,
        heading_deg: 359.9,
        kp_km: -1000.0,
    };
    let (l1, l2) = overlay_lines(&sample);
    let (w1, th) = text_size(&l1, scale);
    let (w2, _) = text_size(&l2, scale);
    let y2 = height.saturating_sub(8 + 7 * scale);
    vec![[7, 7, (9 + w1).min(width), (9 + th).min(height)], [7, y2 - 1, (9 + w2).min(width), (y2 + th + 1).min(height)]]
}

/// ROV navigation at one instant.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Telemetry {
    pub time_s: f64,
    pub timestamp: String,
    pub latitude: f64,
    pub longitude: f64,
    pub depth_m: f64,
    pub altitude_m: f64,
    pub heading_deg: f64,
    pub kp_km: f64,
}

/// Boxes of all ids present in an id image.
pub fn boxes_of(ids: &[u16], w: u32, h: u32) -> Vec<VisibleBox> {
    let mut map: std::collections::BTreeMap<u16, VisibleBox> = Default::default();
    for y in 0..h {
        let row = &ids[(y * w) as usize..((y + 1) * w) as usize];
        for (x, &id) in row.iter().enumerate() {
            if id == 0 {
                continue;
            }
            let x = x as u32;
            let b = map.entry(id).or_insert(VisibleBox { id: id as u32, x0: x, y0: y, x1: x + 1, y1: y + 1, area: 0 });
            b.x0 = b.x0.min(x);
            b.x1 = b.x1.max(x + 1);
            b.y0 = b.y0.min(y);
            b.y1 = b.y1.max(y + 1);
            b.area += 1;
        }
    }
    map.into_values().collect()
}

/// Mean over a (2rx+1)×(2ry+1) window of a packed linear RGB image (the part inside the picture
/// at its borders), by running sums.
fn box_blur_lin(img: &mut [f32], w: usize, h: usize, rx: usize, ry: usize) {
    let pass = |img: &mut [f32], len: usize, count: usize, stride: usize, step: usize, r: usize| {
        if r == 0 {
            return;
        }
        let mut line = vec![0.0f32; len * 3];
        for k in 0..count {
            let at = |i: usize| k * step + i * stride;
            for i in 0..len {
                line[i * 3..i * 3 + 3].copy_from_slice(&img[at(i) * 3..at(i) * 3 + 3]);
            }
            let mut sum = [0.0f32; 3];
            for i in 0..r.min(len) {
                for c in 0..3 {
                    sum[c] += line[i * 3 + c];
                }
            }
            for i in 0..len {
                if i + r < len {
                    for c in 0..3 {
                        sum[c] += line[(i + r) * 3 + c];
                    }
                }
                if i > r {
                    for c in 0..3 {
                        sum[c] -= line[(i - r - 1) * 3 + c];
                    }
                }
                let n = ((i + r).min(len - 1) - i.saturating_sub(r) + 1) as f32;
                for c in 0..3 {
                    img[at(i) * 3 + c] = sum[c] / n;
                }
            }
        }
    };
    pass(img, w, h, 1, w, rx);
    pass(img, h, w, w, 1, ry);
}

/// 3×3 binomial blur of a packed linear RGB image (the optics' slight softness).
fn blur3(img: &mut [f32], w: usize, h: usize) {
    let mut tmp = vec![0.0f32; img.len()];
    for y in 0..h {
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            for c in 0..3 {
                let at = |xx: usize| img[(y * w + xx) * 3 + c];
                tmp[(y * w + x) * 3 + c] = 0.25 * at(l) + 0.5 * at(x) + 0.25 * at(r);
            }
        }
    }
    for y in 0..h {
        let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            for c in 0..3 {
                let at = |yy: usize| tmp[(yy * w + x) * 3 + c];
                img[(y * w + x) * 3 + c] = 0.25 * at(u) + 0.5 * at(y) + 0.25 * at(d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The optics' blurs: a flat picture stays flat, a bright point spreads over the window (its
    /// light kept), and motion blur smears it along the vertical only.
    #[test]
    fn box_blur_spreads_a_point_over_its_window_and_motion_blur_only_vertically() {
        let (w, h) = (21usize, 17usize);
        let mut flat = vec![0.4f32; w * h * 3];
        box_blur_lin(&mut flat, w, h, 3, 2);
        assert!(flat.iter().all(|&v| (v - 0.4).abs() < 1e-6));
        let point = |x: usize, y: usize| {
            let mut img = vec![0.0f32; w * h * 3];
            img[(y * w + x) * 3 + 1] = 1.0;
            img
        };
        let mut img = point(10, 8);
        box_blur_lin(&mut img, w, h, 2, 1);
        let g = |img: &[f32], x: usize, y: usize| img[(y * w + x) * 3 + 1];
        assert!((g(&img, 8, 7) - 1.0 / 15.0).abs() < 1e-6 && g(&img, 7, 8) == 0.0 && g(&img, 10, 10) == 0.0);
        assert!((img.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let mut img = point(10, 8);
        box_blur_lin(&mut img, w, h, 0, 3);
        assert!((g(&img, 10, 5) - 1.0 / 7.0).abs() < 1e-6 && g(&img, 10, 4) == 0.0 && g(&img, 9, 8) == 0.0 && g(&img, 11, 8) == 0.0);
    }

    #[test]
    fn boxes_cover_each_id() {
        let mut ids = vec![0u16; 10 * 8];
        ids[2 * 10 + 3] = 4;
        ids[5 * 10 + 7] = 4;
        ids[10 + 1] = 2;
        let b = boxes_of(&ids, 10, 8);
        assert_eq!(b.len(), 2);
        assert_eq!(b[0], VisibleBox { id: 2, x0: 1, y0: 1, x1: 2, y1: 2, area: 1 });
        assert_eq!(b[1], VisibleBox { id: 4, x0: 3, y0: 2, x1: 8, y1: 6, area: 2 });
    }
}
