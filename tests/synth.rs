//! `synth` output checked against independent readers: ffprobe, the mask PNGs, the renderer
//! itself with objects left out, and the navigation log.

mod common;

use std::process::Command;

use vip_review::synth::render::boxes_of;
use vip_review::synth::truth::{read_mask, Truth};
use vip_review::synth::{build_scene, SynthConfig};

#[test]
fn ffprobe_sees_the_stated_frame_count_size_and_rate() {
    let (dir, cfg) = common::synth_clip(2.0, 21, 2, (320, 240), true);
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=codec_name,pix_fmt,width,height,r_frame_rate,nb_read_frames", "-of", "default=nw=1"])
        .arg(dir.path().join("video.mp4"))
        .output()
        .expect("ffprobe is installed by the setup script");
    let text = String::from_utf8_lossy(&out.stdout);
    for line in ["codec_name=h264", "pix_fmt=yuv420p", "width=320", "height=240", "r_frame_rate=25/1"] {
        assert!(text.lines().any(|l| l == line), "missing {line} in:\n{text}");
    }
    assert!(text.lines().any(|l| l == format!("nb_read_frames={}", cfg.frame_count())), "{text}");
}

#[test]
fn masks_and_boxes_match_the_rendered_pixels() {
    let cfg = SynthConfig { seconds: 8.0, seed: 5, width: 320, height: 240, objects: 7, ..SynthConfig::default() };
    let scene = build_scene(&cfg).unwrap();
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let mut objects_seen = std::collections::BTreeSet::new();
    for index in (0..cfg.frame_count()).step_by(15) {
        let with = scene.render(index, true);
        let without = scene.render(index, false);
        assert_eq!(with.boxes, boxes_of(&with.ids, cfg.width, cfg.height));
        // Dilate the mask by the blur's reach (1 px) plus one for rounding.
        let mut near = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                if with.ids[y * w + x] != 0 {
                    for yy in y.saturating_sub(2)..(y + 3).min(h) {
                        for xx in x.saturating_sub(2)..(x + 3).min(w) {
                            near[yy * w + xx] = true;
                        }
                    }
                }
            }
        }
        for p in 0..w * h {
            let differs = (0..3).any(|c| with.rgb[p * 3 + c] != without.rgb[p * 3 + c]);
            assert!(!differs || near[p], "frame {index}: pixel ({}, {}) changed outside every mask", p % w, p / w);
        }
        for b in &with.boxes {
            objects_seen.insert(b.id);
            let (mut inside, mut changed) = (0, 0);
            for p in 0..w * h {
                if with.ids[p] as u32 == b.id {
                    inside += 1;
                    let diff: i32 = (0..3).map(|c| (with.rgb[p * 3 + c] as i32 - without.rgb[p * 3 + c] as i32).abs()).sum();
                    if diff > 0 {
                        changed += 1;
                    }
                }
            }
            assert_eq!(inside, b.area);
            assert!(changed as f64 >= 0.7 * inside as f64, "frame {index} object {}: only {changed} of {inside} mask pixels differ", b.id);
        }
    }
    assert!(objects_seen.len() >= 6, "{objects_seen:?}");
}

#[test]
fn truth_boxes_agree_with_mask_files_and_every_class_appears() {
    let (dir, cfg) = common::synth_clip(12.0, 2, 12, (320, 240), false);
    let truth = Truth::load(&dir.path().join("truth.json")).unwrap();
    assert_eq!(truth.frames, cfg.frame_count());
    let mut classes: Vec<&str> = truth.objects.iter().map(|o| o.class.as_str()).collect();
    classes.sort();
    classes.dedup();
    assert_eq!(classes.len(), 12, "each of the 12 classes once: {classes:?}");
    let mut mask_files = 0;
    for frame in truth.mask_frames() {
        let (w, h, ids) = read_mask(&dir.path().join(Truth::mask_name(frame))).unwrap();
        assert_eq!((w, h), (cfg.width, cfg.height));
        let from_mask = boxes_of(&ids, w, h);
        let from_truth: Vec<_> =
            truth.objects.iter().filter_map(|o| o.boxes.iter().find(|b| b.frame == frame).map(|b| (o.id, b))).collect();
        assert_eq!(from_mask.len(), from_truth.len(), "frame {frame}");
        for (m, (id, t)) in from_mask.iter().zip(&from_truth) {
            assert_eq!((m.id, m.x0, m.y0, m.x1, m.y1, m.area), (*id, t.x0, t.y0, t.x1, t.y1, t.area));
        }
        mask_files += 1;
    }
    assert_eq!(mask_files, cfg.frame_count().div_ceil(5));
    for o in &truth.objects {
        assert!(o.visible_frames > 0, "object {} ({}) never visible", o.id, o.class);
        assert_eq!(o.first_frame, o.boxes.first().map(|b| b.frame));
    }
}

#[test]
fn same_seed_same_footage_other_seed_other_footage() {
    let cfg = SynthConfig { seconds: 4.0, seed: 9, width: 160, height: 128, objects: 3, ..SynthConfig::default() };
    let a = build_scene(&cfg).unwrap().render(40, true);
    let b = build_scene(&cfg).unwrap().render(40, true);
    assert!(a.rgb == b.rgb && a.ids == b.ids);
    let c = build_scene(&SynthConfig { seed: 10, ..cfg.clone() }).unwrap().render(40, true);
    assert!(a.rgb != c.rgb);
    // Rendering order does not matter (frames render in parallel).
    let scene = build_scene(&cfg).unwrap();
    let _ = scene.render(90, true);
    assert!(scene.render(40, true).rgb == a.rgb);
}

#[test]
fn nav_log_follows_the_rov_and_passes_over_each_object() {
    let (dir, cfg) = common::synth_clip(10.0, 4, 6, (320, 240), true);
    let truth = Truth::load(&dir.path().join("truth.json")).unwrap();
    let nav = std::fs::read_to_string(dir.path().join("nav.csv")).unwrap();
    let mut lines = nav.lines();
    assert_eq!(lines.next().unwrap(), "time_s,timestamp,latitude,longitude,depth_m,altitude_m,heading_deg,kp_km");
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').enumerate().filter(|(i, _)| *i != 1).map(|(_, v)| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), (cfg.seconds * cfg.nav_rate_hz) as usize + 1);
    assert!(nav.lines().nth(1).unwrap().contains("2026-06-01T08:00:00.000Z"));
    // Consecutive fixes are 0.2 s apart and a plausible survey speed apart.
    let metres = |a: &[f64], b: &[f64]| {
        let dlat = (b[1] - a[1]).to_radians() * 6_371_000.0;
        let dlon = (b[2] - a[2]).to_radians() * 6_371_000.0 * a[1].to_radians().cos();
        dlat.hypot(dlon)
    };
    for w in rows.windows(2) {
        assert!((w[1][0] - w[0][0] - 0.2).abs() < 1e-6);
        let v = metres(&w[0], &w[1]) / 0.2;
        assert!(v < 1.5, "ROV jumped at {} s: {v} m/s", w[0][0]);
        assert!(w[0][3] > 50.0, "depth {}", w[0][3]);
    }
    // At its pass time, each object lies within the camera's footprint of the ROV's position.
    for o in &truth.objects {
        let k = ((o.pass_time_s * cfg.nav_rate_hz).round() as usize).min(rows.len() - 1);
        let obj = [0.0, o.position.latitude, o.position.longitude];
        let d = metres(&rows[k], &obj);
        assert!(d < 2.5, "object {} is {d:.2} m from the ROV at its pass time", o.id);
        assert!((o.position.depth_m - (rows[k][3] + rows[k][4])).abs() < 0.3, "object on the seabed");
    }
}

#[test]
fn the_scene_rebuilt_from_truth_json_renders_the_clip_s_frames_again() {
    use vip_review::progress::Progress;
    use vip_review::synth::scene_of_truth;
    // With --classes too, which the truth does not record, and an overlay.
    let dir = tempfile::tempdir().unwrap();
    let classes = vec![objects_index("rope"), objects_index("crab"), objects_index("tyre")];
    let cfg = SynthConfig {
        seconds: 3.0,
        seed: 21,
        width: 160,
        height: 128,
        objects: 4,
        classes,
        overlay: true,
        water: vip_review::synth::water::WaterType::by_name("3C").unwrap(),
        ..SynthConfig::default()
    };
    vip_review::synth::run(&cfg, dir.path(), &Progress::hidden()).unwrap();
    let truth = Truth::load(&dir.path().join("truth.json")).unwrap();
    assert_eq!(truth.class_pool, ["rope", "crab", "tyre"], "--classes recorded in its order");
    let scene = scene_of_truth(&truth).unwrap();
    let original = build_scene(&cfg).unwrap();
    for frame in truth.mask_frames() {
        let (_, _, ids) = read_mask(&dir.path().join(Truth::mask_name(frame))).unwrap();
        let again = scene.render(frame, true);
        assert!(again.ids == ids, "frame {frame}: the mask again");
        assert!(again.rgb == original.render(frame, true).rgb, "frame {frame}: the pixels again");
    }
    // A truth that does not match what its settings make is refused, not rendered wrong.
    let mut other = truth.clone();
    other.objects[0].pass_time_s += 1.0;
    assert!(scene_of_truth(&other).is_err());
    // A truth file from before the pool was recorded: its order cannot be told, so it is refused
    // rather than rendered with another draw of objects.
    let mut other = truth.clone();
    other.class_pool.clear();
    assert!(scene_of_truth(&other).is_err());
    let mut other = truth.clone();
    other.water = "9X".into();
    assert!(scene_of_truth(&other).unwrap_err().to_string().contains("9X"));
}

fn objects_index(name: &str) -> usize {
    vip_review::synth::objects::class_index(name).unwrap()
}

/// `synth --randomise` draws the dive's conditions from its seed (water, particles, overlay,
/// size, CRF, altitude, tilt, exposure), records them in truth.json, gives the same dive for
/// the same seed and other conditions for other seeds, and the scene rebuilt from the truth
/// renders its frames again (what `eval-detector --clean-render` relies on).
#[test]
fn randomised_dives_record_their_conditions_and_render_again_from_the_truth() {
    use vip_review::synth::{scene_of_truth, Conditions};
    let dir = tempfile::tempdir().unwrap();
    let draws: Vec<Truth> = [5u64, 5, 6, 7, 8]
        .iter()
        .enumerate()
        .map(|(k, seed)| {
            let out = dir.path().join(format!("d{k}"));
            let out_dir = out.clone();
            let o = Command::new(common::lab())
                .args([
                    "synth",
                    "--out",
                    out.to_str().unwrap(),
                    "--seconds",
                    "0.4",
                    "--objects",
                    "1",
                    "--seed",
                    &seed.to_string(),
                    "--randomise",
                    "--mask-every",
                    "5",
                    "-q",
                ])
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            Truth::load(&out_dir.join("truth.json")).unwrap()
        })
        .collect();
    let c: Vec<Conditions> = draws.iter().map(|t| t.conditions.expect("conditions recorded")).collect();
    assert!(c.iter().all(|c| c.randomised));
    assert_eq!(c[0], c[1], "the same seed, the same draw");
    let key = |t: &Truth| (t.water.clone(), t.particles, t.overlay, t.width, t.height, t.crf);
    assert_eq!(key(&draws[0]), key(&draws[1]));
    assert!(draws[2..].iter().any(|t| key(t) != key(&draws[0])), "other seeds, other conditions");
    for (t, c) in draws.iter().zip(&c) {
        let (a, tilt, crf) = (c.altitude_m.unwrap(), c.tilt_deg.unwrap(), t.crf.unwrap());
        assert!((1.0..=4.0).contains(&a) && (5.0..=35.0).contains(&tilt) && (18..=35).contains(&crf), "{c:?} crf {crf}");
        assert!((0.6..=1.6).contains(&c.exposure));
        assert!(c.cast.iter().all(|g| (0.7..=1.3).contains(g)) && (c.cast.iter().sum::<f32>() / 3.0 - 1.0).abs() < 1e-4, "{c:?}");
        assert!(c.focus_blur_px == 0.0 || (0.5..=2.5).contains(&c.focus_blur_px));
        assert!(c.motion_blur_px == 0.0 || (1.0..=8.0).contains(&c.motion_blur_px));
        assert!(vip_review::synth::RANDOM_SIZES.contains(&(t.width, t.height)));
        assert!(c.haze == 1.0 || (1.5..=4.0).contains(&c.haze));
        assert!(c.hotspot == 0.0 || (0.3..=1.5).contains(&c.hotspot));
        assert!(c.defocus_near_m == 0.0 || (0.3..=0.8).contains(&c.defocus_near_m));
    }
    // The first dive's frames again from its truth, and a dive at another altitude differs.
    let scene = scene_of_truth(&draws[0]).unwrap();
    let (_, _, ids) = read_mask(&dir.path().join("d0").join(Truth::mask_name(5))).unwrap();
    assert!(scene.render(5, true).ids == ids, "the mask again");
    // The frames again too: the truth's optics (cast, blur) are applied as the dive had them.
    let cfg = SynthConfig { seconds: 0.4, objects: 1, seed: 5, mask_every: 5, ..SynthConfig::default() }.randomised();
    assert!(scene.render(3, true).rgb == build_scene(&cfg).unwrap().render(3, true).rgb, "{:?}", c[0]);
    let blurred: Vec<&Conditions> = c.iter().filter(|c| c.focus_blur_px > 0.0 || c.motion_blur_px > 0.0).collect();
    assert!(!blurred.is_empty(), "some of these seeds draw a blur: {c:?}");
    let mut sharp = draws.iter().zip(&c).find(|(_, c)| c.focus_blur_px > 0.0 || c.motion_blur_px > 0.0).unwrap().0.clone();
    let with_blur = scene_of_truth(&sharp).unwrap().render(2, true).rgb;
    sharp.conditions = sharp.conditions.map(|c| Conditions { focus_blur_px: 0.0, motion_blur_px: 0.0, ..c });
    assert!(scene_of_truth(&sharp).unwrap().render(2, true).rgb != with_blur, "the blur is the truth's");
    let mut cfg = SynthConfig { seconds: 0.4, seed: 5, width: 160, height: 128, objects: 0, ..SynthConfig::default() };
    let low = build_scene(&cfg).unwrap().render(0, true).rgb;
    cfg.conditions = Conditions { altitude_m: Some(1.2), tilt_deg: Some(30.0), exposure: 0.7, ..Conditions::default() };
    assert!(build_scene(&cfg).unwrap().render(0, true).rgb != low);
}

/// Each pipe look and clutter level renders a ground of its own, lighting changes the frame, and
/// the defaults leave a seed's frame exactly as it was before these conditions existed (older
/// truth files render again unchanged).
#[test]
fn pipe_looks_clutter_and_lighting_each_change_the_frame_and_the_defaults_change_nothing() {
    use vip_review::synth::render::{Clutter, PipeLook};
    use vip_review::synth::Conditions;
    let frame = |c: Conditions| {
        let cfg = SynthConfig { seconds: 0.4, seed: 5, width: 160, height: 128, objects: 0, conditions: c, ..SynthConfig::default() };
        build_scene(&cfg).unwrap().render(0, true).rgb
    };
    let base = frame(Conditions::default());
    let drawn = Conditions {
        pipe: PipeLook::Drawn,
        clutter: Clutter::Drawn,
        haze: 1.0,
        hotspot: 0.0,
        defocus_near_m: 0.0,
        ..Conditions::default()
    };
    assert!(frame(drawn) == base, "the defaults are the renderer's own look");
    let looks = [PipeLook::Bare, PipeLook::Coated, PipeLook::Fouled, PipeLook::Buried]
        .map(|pipe| frame(Conditions { pipe, ..Conditions::default() }));
    for (i, a) in looks.iter().enumerate() {
        assert!(*a != base, "look {i} changes the pipe");
        for b in &looks[i + 1..] {
            assert!(a != b, "each look its own");
        }
    }
    let none = frame(Conditions { clutter: Clutter::None, ..Conditions::default() });
    let dense = frame(Conditions { clutter: Clutter::Dense, ..Conditions::default() });
    assert!(none != base && dense != base && none != dense);
    let mean = |f: &[u8]| f.iter().map(|&v| v as f64).sum::<f64>() / f.len() as f64;
    let hazy = frame(Conditions { haze: 4.0, ..Conditions::default() });
    assert!(mean(&hazy) > mean(&base) + 2.0, "haze adds veiling light: {} vs {}", mean(&hazy), mean(&base));
    assert!(frame(Conditions { hotspot: 1.0, ..Conditions::default() }) != base);
    let snow = |d: f32| {
        let cfg = SynthConfig {
            seconds: 0.4,
            seed: 5,
            width: 160,
            height: 128,
            objects: 0,
            particles: vip_review::synth::render::Particles::Heavy,
            conditions: Conditions { defocus_near_m: d, ..Conditions::default() },
            ..SynthConfig::default()
        };
        build_scene(&cfg).unwrap().render(0, true).rgb
    };
    assert!(snow(0.8) != snow(0.0), "near particles drawn out of focus");
    let Err(e) = build_scene(&SynthConfig {
        seconds: 0.2,
        objects: 0,
        conditions: Conditions { haze: 30.0, ..Conditions::default() },
        ..SynthConfig::default()
    }) else {
        panic!("a haze of 30 is refused")
    };
    assert!(e.to_string().contains("--haze"), "{e}");
}

/// Optics out of range are refused with the flag named, not rendered black or forever.
#[test]
fn optics_out_of_range_are_refused_naming_the_flag() {
    use vip_review::synth::Conditions;
    let with = |c: Conditions| {
        build_scene(&SynthConfig { seconds: 0.2, width: 96, height: 64, objects: 0, conditions: c, ..SynthConfig::default() })
    };
    let Err(e) = with(Conditions { cast: [0.0, 1.0, 1.0], ..Conditions::default() }) else { panic!("a cast of 0 is refused") };
    assert!(e.to_string().contains("--cast"), "{e}");
    let Err(e) = with(Conditions { focus_blur_px: 60.0, ..Conditions::default() }) else { panic!("a 60 px blur is refused") };
    assert!(e.to_string().contains("--focus-blur"), "{e}");
    let ok = with(Conditions { cast: [1.2, 1.0, 0.8], focus_blur_px: 2.0, motion_blur_px: 8.0, ..Conditions::default() });
    assert!(ok.is_ok(), "{:?}", ok.err());
}
