//! `vip-review synth`: deterministic ROV pipeline-survey footage with exact ground truth.
//!
//! From a seed, a route (pipeline with bends), an ROV trajectory along it, a seabed look, a
//! water type and a set of objects are drawn; every frame is then rendered independently
//! (in parallel) and encoded to H.264. Boxes and masks come from the same render pass as the
//! pixels, so they agree with them by construction.

mod font;
pub mod noise;
pub mod objects;
pub mod render;
pub mod route;
pub mod truth;
pub mod water;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use rayon::prelude::*;

use crate::encode::{fps_rational, EncodeError, H264Writer};
use crate::progress::Progress;
use crate::timefmt::format_timestamp;
use noise::Rng;
use objects::{Instance, CLASSES};
use render::{Camera, Scene};
use route::{Route, Trajectory};
use truth::{FrameBox, Position, Truth, TruthObject, TRUTH_FORMAT};
use water::WaterType;

/// What to render.
#[derive(Clone, Debug)]
pub struct SynthConfig {
    pub seconds: f64,
    pub seed: u64,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
    pub water: WaterType,
    /// Particles suspended in the water.
    pub particles: render::Particles,
    /// Number of objects; ignored with `normal_only`.
    pub objects: usize,
    /// Indices into [`CLASSES`] objects are drawn from (empty = all).
    pub classes: Vec<usize>,
    pub normal_only: bool,
    pub overlay: bool,
    pub mask_every: u64,
    pub nav_rate_hz: f64,
    /// Unix time of frame 0.
    pub start_unix_s: f64,
    pub crf: u32,
    /// Camera and exposure conditions beyond the water (what `--randomise` draws).
    pub conditions: Conditions,
}

/// Conditions of a dive that vary as real footage does (recorded in `truth.json`; absent in
/// older truth files: all as the renderer draws them).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Conditions {
    /// Nominal altitude above the seabed (m; the route varies about it), or the renderer's
    /// own draw (2.3–2.9 m).
    pub altitude_m: Option<f64>,
    /// Forward tilt of the camera from straight down (degrees), or the renderer's own (8–16°).
    pub tilt_deg: Option<f64>,
    /// Exposure against the automatic one (1 = as metered).
    pub exposure: f32,
    /// The camera's colour balance: gains on R, G, B (1, 1, 1 = neutral), a cast beyond what
    /// the water gives (absent in older truth files: neutral).
    #[serde(default = "neutral_cast")]
    pub cast: [f32; 3],
    /// Focus blur: a blur radius in pixels at 640 pixels wide, scaled with the frame's width (0 =
    /// in focus).
    #[serde(default)]
    pub focus_blur_px: f32,
    /// Motion blur: a smear along the picture's vertical, the way the seabed moves past a camera
    /// going forward, in pixels at 480 pixels high, scaled with the frame's height (0 = none).
    #[serde(default)]
    pub motion_blur_px: f32,
    /// The pipeline's look (absent in older truth files: as drawn).
    #[serde(default)]
    pub pipe: render::PipeLook,
    /// Boulders, rocks and shells on the seabed (absent: as drawn).
    #[serde(default)]
    pub clutter: render::Clutter,
    /// Backscatter (veiling light) as a multiple of the water type's own (absent: 1).
    #[serde(default = "one")]
    pub haze: f32,
    /// Strength of a lamp hotspot off the picture's centre, relative to the beam's peak (0 =
    /// none); the beam falls off faster towards the edges with it.
    #[serde(default)]
    pub hotspot: f32,
    /// Particles nearer the camera than this many metres are out of focus: faint discs (0 =
    /// none).
    #[serde(default)]
    pub defocus_near_m: f32,
    /// Whether `--randomise` drew the dive's conditions (water, particles, overlay, size, CRF
    /// and the fields above) from its seed.
    pub randomised: bool,
}

impl Default for Conditions {
    fn default() -> Self {
        Conditions {
            altitude_m: None,
            tilt_deg: None,
            exposure: 1.0,
            cast: neutral_cast(),
            focus_blur_px: 0.0,
            motion_blur_px: 0.0,
            pipe: render::PipeLook::Drawn,
            clutter: render::Clutter::Drawn,
            haze: 1.0,
            hotspot: 0.0,
            defocus_near_m: 0.0,
            randomised: false,
        }
    }
}

fn neutral_cast() -> [f32; 3] {
    [1.0; 3]
}

fn one() -> f32 {
    1.0
}

/// Frame sizes `--randomise` draws from.
pub const RANDOM_SIZES: [(u32, u32); 6] = [(480, 360), (640, 480), (720, 576), (960, 540), (1280, 720), (1920, 1080)];

impl SynthConfig {
    /// This config with its conditions drawn from its seed (domain randomisation): water type,
    /// particles (none, natural, light, heavy), overlay or not, frame size ([`RANDOM_SIZES`]),
    /// CRF 18–35, nominal altitude 1–4 m, camera tilt 5–35°, exposure 0.6–1.6 × the metered,
    /// a colour cast (each gain 0.8–1.25, their mean 1), on half the dives each focus blur
    /// (0.5–2.5 px) and motion blur (1–8 px), a pipe look and seabed clutter (each of
    /// [`render::PipeLook`] and [`render::Clutter`] alike likely), and on half the dives each
    /// haze (1.5–4 × the water's backscatter), a lamp hotspot (0.3–1.5) and out-of-focus
    /// particles nearer than 0.3–0.8 m. The draw uses a stream of its own, so the route, objects
    /// and seabed of a seed are those of the same seed without it; each new condition is drawn
    /// after the older ones, so a seed's older conditions do not move.
    pub fn randomised(mut self) -> Self {
        let mut r = Rng::new(self.seed ^ 0x7a11_d0e5_0c0d_1710);
        let names = water::WaterType::names();
        self.water = water::WaterType::by_name(names[r.below(names.len())]).expect("a listed water type");
        self.particles =
            [render::Particles::None, render::Particles::Natural, render::Particles::Light, render::Particles::Heavy][r.below(4)];
        self.overlay = r.chance(0.5);
        (self.width, self.height) = RANDOM_SIZES[r.below(RANDOM_SIZES.len())];
        self.crf = 18 + r.below(18) as u32;
        let (altitude_m, tilt_deg, exposure) = (Some(r.range(1.0, 4.0)), Some(r.range(5.0, 35.0)), r.range(0.6, 1.6) as f32);
        let gains = [r.range(0.8, 1.25), r.range(0.8, 1.25), r.range(0.8, 1.25)];
        let mean = gains.iter().sum::<f64>() / 3.0;
        let focus_blur_px = if r.chance(0.5) { r.range(0.5, 2.5) as f32 } else { 0.0 };
        let motion_blur_px = if r.chance(0.5) { r.range(1.0, 8.0) as f32 } else { 0.0 };
        use render::{Clutter, PipeLook};
        let pipe = [PipeLook::Drawn, PipeLook::Bare, PipeLook::Coated, PipeLook::Fouled, PipeLook::Buried][r.below(5)];
        let clutter = [Clutter::Drawn, Clutter::None, Clutter::Dense][r.below(3)];
        let haze = if r.chance(0.5) { r.range(1.5, 4.0) as f32 } else { 1.0 };
        let hotspot = if r.chance(0.5) { r.range(0.3, 1.5) as f32 } else { 0.0 };
        let defocus_near_m = if r.chance(0.5) { r.range(0.3, 0.8) as f32 } else { 0.0 };
        self.conditions = Conditions {
            altitude_m,
            tilt_deg,
            exposure,
            cast: gains.map(|g| (g / mean) as f32),
            focus_blur_px,
            motion_blur_px,
            pipe,
            clutter,
            haze,
            hotspot,
            defocus_near_m,
            randomised: true,
        };
        self
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seconds: 20.0,
            seed: 1,
            fps: 25.0,
            width: 640,
            height: 480,
            water: WaterType::by_name("II").expect("type II exists"),
            particles: render::Particles::Natural,
            objects: 12,
            classes: Vec::new(),
            normal_only: false,
            overlay: false,
            mask_every: 5,
            nav_rate_hz: 5.0,
            // 2026-06-01T08:00:00Z
            start_unix_s: 1_780_300_800.0,
            crf: 23,
            conditions: Conditions::default(),
        }
    }
}

/// Errors of `synth`, each naming the file or setting at fault.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{0}")]
    Invalid(String),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot write mask: {reason}")]
    Mask { path: PathBuf, reason: String },
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

/// What `synth` produced.
#[derive(Clone, Debug)]
pub struct SynthSummary {
    pub dir: PathBuf,
    pub frames: u64,
    pub objects: usize,
    pub render_fps: f64,
    pub seconds_taken: f64,
}

impl SynthConfig {
    pub fn frame_count(&self) -> u64 {
        (self.seconds * self.fps).round() as u64
    }

    fn validate(&self) -> Result<(), SynthError> {
        let bad = |m: String| Err(SynthError::Invalid(m));
        if !(self.seconds > 0.0 && self.seconds <= 48.0 * 3600.0) {
            return bad(format!("--seconds {} must be in (0, 172800]", self.seconds));
        }
        if !(self.fps >= 1.0 && self.fps <= 120.0) {
            return bad(format!("--fps {} must be between 1 and 120", self.fps));
        }
        if self.frame_count() == 0 {
            return bad("the clip would have no frames".into());
        }
        if self.mask_every == 0 {
            return bad("--mask-every must be at least 1".into());
        }
        if !(self.nav_rate_hz > 0.0) {
            return bad("--nav-rate must be positive".into());
        }
        if !self.width.is_multiple_of(2) || !self.height.is_multiple_of(2) || self.width < 64 || self.height < 64 {
            return bad(format!("--size {}x{} must be even and at least 64x64", self.width, self.height));
        }
        let c = &self.conditions;
        if let Some(a) = c.altitude_m.filter(|a| !(0.5..=10.0).contains(a)) {
            return bad(format!("--altitude {a} must be between 0.5 and 10 m"));
        }
        if let Some(t) = c.tilt_deg.filter(|t| !(0.0..=60.0).contains(t)) {
            return bad(format!("--tilt {t} must be between 0 and 60 degrees"));
        }
        if !(0.1..=10.0).contains(&c.exposure) {
            return bad(format!("--exposure {} must be between 0.1 and 10", c.exposure));
        }
        if !c.cast.iter().all(|g| (0.2..=5.0).contains(g)) {
            return bad(format!("--cast {:?}: each gain must be between 0.2 and 5", c.cast));
        }
        if !(0.0..=50.0).contains(&c.focus_blur_px) || !(0.0..=100.0).contains(&c.motion_blur_px) {
            return bad(format!(
                "--focus-blur {} must be between 0 and 50 px, --motion-blur {} between 0 and 100 px",
                c.focus_blur_px, c.motion_blur_px
            ));
        }
        if !(0.0..=20.0).contains(&c.haze) || !(0.0..=10.0).contains(&c.hotspot) || !(0.0..=5.0).contains(&c.defocus_near_m) {
            return bad(format!(
                "--haze {} must be between 0 and 20, --hotspot {} between 0 and 10, --defocus-near {} between 0 and 5 m",
                c.haze, c.hotspot, c.defocus_near_m
            ));
        }
        if !(0..=51).contains(&self.crf) {
            return bad(format!("--crf {} must be between 0 and 51", self.crf));
        }
        if self.objects > u16::MAX as usize - 1 {
            return bad(format!("--objects {} is more than {}", self.objects, u16::MAX - 1));
        }
        Ok(())
    }
}

/// Builds the scene of a config (used by `run` and by tests that render single frames).
pub fn build_scene(cfg: &SynthConfig) -> Result<Scene, SynthError> {
    cfg.validate()?;
    let mut rng = Rng::new(cfg.seed);
    let mut layout = Rng::new(cfg.seed ^ 0xa5a5_0f0f);
    let trajectory = Trajectory::new(&mut rng).with_nominal(cfg.conditions.altitude_m, cfg.conditions.tilt_deg);
    let length = trajectory.s_at(cfg.seconds);
    let route = Route::new(&mut rng, length);
    let objects = if cfg.normal_only { Vec::new() } else { place_objects(cfg, &trajectory, length, &mut layout)? };
    let camera = Camera::new(cfg.width, cfg.height);
    Ok(Scene::new(&mut rng, route, trajectory, cfg.water, camera, cfg.fps, objects, cfg.overlay, cfg.start_unix_s)
        .with_particles(cfg.particles)
        .with_exposure(cfg.conditions.exposure)
        .with_optics(cfg.conditions.cast, cfg.conditions.focus_blur_px, cfg.conditions.motion_blur_px)
        .with_ground(cfg.conditions.pipe, cfg.conditions.clutter)
        .with_lighting(cfg.conditions.haze, cfg.conditions.hotspot, cfg.conditions.defocus_near_m))
}

/// The scene a synth folder's `truth.json` was rendered from, rebuilt from the settings it
/// records (seed, size, frame rate, length, water, overlay, start time, objects), so that any of
/// its frames can be rendered again — with or without its objects. Truth files written before
/// `class_pool` was recorded do not say `--classes`: the whole class list is tried, then the
/// classes its objects have in list order; the rebuilt objects must be the truth's (id, class,
/// pass time), or this is an error.
pub fn scene_of_truth(truth: &Truth) -> Result<Scene, SynthError> {
    let water =
        water::WaterType::by_name(&truth.water).ok_or_else(|| SynthError::Invalid(format!("unknown water type '{}'", truth.water)))?;
    let start_unix_s = crate::timefmt::parse_iso8601(&truth.start_time)
        .map_err(|e| SynthError::Invalid(format!("start_time '{}': {e}", truth.start_time)))?;
    let base = SynthConfig {
        seconds: truth.frames as f64 / truth.fps,
        seed: truth.seed,
        fps: truth.fps,
        width: truth.width,
        height: truth.height,
        water,
        particles: truth.particles,
        objects: truth.objects.len(),
        classes: Vec::new(),
        normal_only: truth.normal_only,
        overlay: truth.overlay,
        mask_every: truth.mask_every.max(1),
        start_unix_s,
        crf: truth.crf.unwrap_or(SynthConfig::default().crf),
        conditions: truth.conditions.unwrap_or_default(),
        ..SynthConfig::default()
    };
    if base.frame_count() != truth.frames {
        return Err(SynthError::Invalid(format!(
            "{} frames at {} fps is not a whole number of the renderer's frames",
            truth.frames, truth.fps
        )));
    }
    // The pool recorded, or for older truth files: all classes, then the classes present in
    // their list order (`--classes` given in that order).
    let pools: Vec<Vec<usize>> = if truth.class_pool.is_empty() {
        let mut present: Vec<usize> = truth.objects.iter().filter_map(|o| objects::class_index(&o.class)).collect();
        present.sort_unstable();
        present.dedup();
        vec![Vec::new(), present]
    } else {
        let pool: Option<Vec<usize>> = truth.class_pool.iter().map(|c| objects::class_index(c)).collect();
        vec![pool.ok_or_else(|| SynthError::Invalid(format!("class_pool {:?} names a class this version does not have", truth.class_pool)))?]
    };
    let same = |scene: &Scene| {
        scene.objects.len() == truth.objects.len()
            && scene
                .objects
                .iter()
                .zip(&truth.objects)
                .all(|(a, b)| a.id == b.id && a.spec().name == b.class && (a.t0 - b.pass_time_s).abs() < 1e-6)
    };
    for classes in pools {
        let cfg = SynthConfig { classes, ..base.clone() };
        let scene = build_scene(&cfg)?;
        if same(&scene) {
            return Ok(scene);
        }
    }
    Err(SynthError::Invalid("the scene cannot be rebuilt from the truth's settings (another generator version, or objects drawn from a class list the truth does not record)".into()))
}

fn place_objects(cfg: &SynthConfig, tr: &Trajectory, length: f64, rng: &mut Rng) -> Result<Vec<Instance>, SynthError> {
    let k = cfg.objects;
    if k == 0 {
        return Ok(Vec::new());
    }
    let pool: Vec<usize> = if cfg.classes.is_empty() { (0..CLASSES.len()).collect() } else { cfg.classes.clone() };
    // The camera sees from about half a metre behind to two metres ahead of itself, so objects
    // from just after the start to a metre past the end pass through the view.
    let usable = length + 0.7;
    let slot = usable / k as f64;
    if slot < 0.5 {
        let most = (usable / 0.5).floor().max(0.0) as usize;
        return Err(SynthError::Invalid(format!(
            "--objects {k} do not fit in {} s of survey ({length:.1} m of pipeline): at most {most}",
            cfg.seconds
        )));
    }
    // Each class once per round, in a shuffled order, so every class shows when k >= classes.
    let mut order = Vec::with_capacity(k);
    while order.len() < k {
        let mut round = pool.clone();
        rng.shuffle(&mut round);
        order.extend(round);
    }
    let mut out = Vec::with_capacity(k);
    for (i, &class) in order.iter().take(k).enumerate() {
        let s0 = 0.3 + slot * (i as f64 + 0.2 + 0.6 * rng.f64());
        let n0 = rng.sign() * rng.range(0.15, 1.2);
        let t0 = tr.time_at(s0);
        out.push(Instance::new(i as u32 + 1, class, s0, n0, t0, rng));
    }
    Ok(out)
}

/// Renders the clip into `dir`: `video.mp4`, `truth.json`, `masks/`, `nav.csv`.
pub fn run(cfg: &SynthConfig, dir: &Path, progress: &Progress) -> Result<SynthSummary, SynthError> {
    let scene = build_scene(cfg)?;
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| SynthError::Io { path, source }
    };
    let masks_dir = dir.join("masks");
    std::fs::create_dir_all(&masks_dir).map_err(io(&masks_dir))?;
    let video_path = dir.join("video.mp4");
    let frames = cfg.frame_count();
    let mask_bits: u8 = if scene.objects.len() < 256 { 8 } else { 16 };
    progress.set_length(frames);
    let started = Instant::now();

    // Encode on its own thread while the next batch renders.
    let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(48);
    let mut writer = H264Writer::create(
        &video_path,
        cfg.width,
        cfg.height,
        fps_rational(cfg.fps),
        cfg.crf,
        "veryfast",
        Some(&format_timestamp(cfg.start_unix_s, 6)),
    )?;
    let encoder = std::thread::spawn(move || -> Result<u64, EncodeError> {
        for rgb in rx {
            writer.push(&rgb)?;
        }
        writer.finish()
    });

    let mut boxes: Vec<Vec<FrameBox>> = vec![Vec::new(); scene.objects.len() + 1];
    let batch = (rayon::current_num_threads() * 16).max(16) as u64;
    let mut failure: Option<SynthError> = None;
    let mut start = 0;
    while start < frames && failure.is_none() {
        let end = (start + batch).min(frames);
        // The camera never looks back more than a few metres.
        scene.forget_ground_before(scene.pose_at(start).s - 4.0);
        let rendered: Vec<Result<render::Rendered, SynthError>> = (start..end)
            .into_par_iter()
            .map(|i| {
                let r = scene.render(i, true);
                if i % cfg.mask_every == 0 {
                    write_mask(&masks_dir.join(format!("{i:06}.png")), &r.ids, cfg.width, cfg.height, mask_bits)?;
                }
                Ok(r)
            })
            .collect();
        for r in rendered {
            match r {
                Ok(r) => {
                    for b in &r.boxes {
                        boxes[b.id as usize].push(FrameBox { frame: r.index, x0: b.x0, y0: b.y0, x1: b.x1, y1: b.y1, area: b.area });
                    }
                    if tx.send(r.rgb).is_err() {
                        break; // the encoder failed; its error is collected below
                    }
                    progress.inc(1);
                }
                Err(e) => {
                    failure.get_or_insert(e);
                }
            }
        }
        start = end;
    }
    drop(tx);
    let encoded = encoder.join().map_err(|_| SynthError::Invalid("the encoder thread panicked".into()))?;
    if let Some(e) = failure {
        return Err(e);
    }
    let encoded = encoded?;
    let elapsed = started.elapsed().as_secs_f64();

    write_nav(cfg, &scene, &dir.join("nav.csv"))?;
    let truth = make_truth(cfg, &scene, boxes, frames, mask_bits);
    let truth_path = dir.join("truth.json");
    let json = serde_json::to_string_pretty(&truth).map_err(|e| SynthError::Invalid(e.to_string()))?;
    std::fs::write(&truth_path, json).map_err(io(&truth_path))?;
    progress.finish();
    Ok(SynthSummary {
        dir: dir.to_owned(),
        frames: encoded,
        objects: scene.objects.len(),
        render_fps: frames as f64 / elapsed,
        seconds_taken: elapsed,
    })
}

fn write_mask(path: &Path, ids: &[u16], w: u32, h: u32, bits: u8) -> Result<(), SynthError> {
    let err = |e: image::ImageError| SynthError::Mask { path: path.to_owned(), reason: e.to_string() };
    if bits == 8 {
        let raw: Vec<u8> = ids.iter().map(|&v| v as u8).collect();
        image::GrayImage::from_raw(w, h, raw).expect("buffer size").save(path).map_err(err)
    } else {
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, ids.to_vec()).expect("buffer size").save(path).map_err(err)
    }
}

fn write_nav(cfg: &SynthConfig, scene: &Scene, path: &Path) -> Result<(), SynthError> {
    let io = |source| SynthError::Io { path: path.to_owned(), source };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    writeln!(out, "time_s,timestamp,latitude,longitude,depth_m,altitude_m,heading_deg,kp_km").map_err(io)?;
    let n = (cfg.seconds * cfg.nav_rate_hz).floor() as u64;
    for k in 0..=n {
        let t = k as f64 / cfg.nav_rate_hz;
        let tel = scene.telemetry(t, &scene.trajectory.pose(t));
        writeln!(
            out,
            "{:.3},{},{:.8},{:.8},{:.3},{:.3},{:.2},{:.5}",
            t,
            format_timestamp(cfg.start_unix_s + t, 3),
            tel.latitude,
            tel.longitude,
            tel.depth_m,
            tel.altitude_m,
            tel.heading_deg,
            tel.kp_km
        )
        .map_err(io)?;
    }
    out.flush().map_err(io)
}

fn make_truth(cfg: &SynthConfig, scene: &Scene, mut boxes: Vec<Vec<FrameBox>>, frames: u64, mask_bits: u8) -> Truth {
    let objects = scene
        .objects
        .iter()
        .map(|o| {
            let b = std::mem::take(&mut boxes[o.id as usize]);
            let p = o.at(o.t0);
            let (x, y) = scene.route.to_xy(p.s, p.n);
            let (lat, lon) = scene.route.lat_lon(x, y);
            TruthObject {
                id: o.id,
                class: o.spec().name.to_string(),
                biological: o.spec().biological,
                moving: o.speed > 0.0,
                size_m: o.size as f64,
                first_frame: b.first().map(|b| b.frame),
                last_frame: b.last().map(|b| b.frame),
                visible_frames: b.len() as u64,
                pass_time_s: o.t0,
                position: Position {
                    latitude: lat,
                    longitude: lon,
                    depth_m: scene.route.seabed_depth(p.s),
                    x_m: x,
                    y_m: y,
                    kp_km: scene.route.kp0_km + p.s / 1000.0,
                    offset_m: p.n,
                },
                boxes: b,
            }
        })
        .collect();
    let overlay_regions = if cfg.overlay { render::overlay_regions(cfg.width, cfg.height) } else { Vec::new() };
    Truth {
        format: TRUTH_FORMAT.into(),
        generator: format!("vip-review {}", env!("CARGO_PKG_VERSION")),
        seed: cfg.seed,
        fps: cfg.fps,
        width: cfg.width,
        height: cfg.height,
        frames,
        water: cfg.water.name.into(),
        particles: cfg.particles,
        overlay: cfg.overlay,
        crf: Some(cfg.crf),
        conditions: Some(cfg.conditions),
        normal_only: cfg.normal_only,
        mask_every: cfg.mask_every,
        mask_bits,
        start_time: format_timestamp(cfg.start_unix_s, 3),
        overlay_regions,
        pipe_radius_m: scene.look.pipe_radius as f64,
        rov_speed_m_s: scene.trajectory.speed,
        classes: CLASSES.iter().map(|c| c.name.to_string()).collect(),
        class_pool: cfg.classes.iter().map(|&i| CLASSES[i].name.to_string()).collect(),
        objects,
    }
}
