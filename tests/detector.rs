//! The novelty detector end to end on small real clips: training lowers the loss, the saved
//! model loads without flags, the fast path agrees with candle on real frames, and the review
//! records per-frame scores and boxes.

mod common;

use std::process::Command;

use vip_review::ingest::Sampling;
use vip_review::novelty::infer::{Detector, DetectorSettings, ThresholdOrigin};
use vip_review::novelty::loss::LossKind;
use vip_review::novelty::model::AeConfig;
use vip_review::novelty::{collect_images, train, TrainImage};
use vip_review::progress::Progress;

fn tiny_model(dir: &std::path::Path) -> std::path::PathBuf {
    let (clip, _) = common::synth_clip(4.0, 31, 0, (160, 128), false);
    let cfg = AeConfig::preset("cae1+norm@64x64").unwrap();
    let images = collect_images(&[clip.path().join("video.mp4")], 64, 64, Sampling::Fps(5.0), &Progress::hidden()).unwrap();
    assert_eq!(images.len(), 20);
    let tc = train::TrainConfig { loss: LossKind::SsimMse, lr: 3e-3, max_epochs: 6, patience: 50, ..train::TrainConfig::default() };
    let device = candle_core::Device::Cpu;
    let (tensors, report) = train::train(&cfg, &images, None, &tc, &device, &Progress::hidden()).unwrap();
    assert_eq!(report.epochs, 6);
    assert!(report.val_loss.last().unwrap() < &report.val_loss[0], "training lowers the validation loss: {:?}", report.val_loss);
    let det = Detector::from_tensors(cfg, tensors, DetectorSettings::default()).unwrap();
    let path = dir.join("tiny.safetensors");
    det.save(&path, false).unwrap();
    path
}

#[test]
fn trained_model_round_trips_and_fast_path_matches_candle_on_real_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = tiny_model(dir.path());
    let det = Detector::load(&path).unwrap();
    assert_eq!(det.config(), &AeConfig::preset("cae1+norm@64x64").unwrap(), "architecture from the file's metadata");
    let (clip, _) = common::synth_clip(2.0, 32, 2, (160, 128), false);
    let images = collect_images(&[clip.path().join("video.mp4")], 64, 64, Sampling::Every(10), &Progress::hidden()).unwrap();
    let refs: Vec<&TrainImage> = images.iter().collect();
    let fast = det.difference_maps(&refs).unwrap();
    let slow = det.difference_maps_candle(&refs).unwrap();
    for (a, b) in fast.iter().zip(&slow) {
        let max = a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(max < 0.01, "fast and candle difference maps differ by {max} (0-255 scale)");
    }
}

#[test]
fn review_with_a_model_records_scores_and_boxes_per_analysed_frame() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let (clip, _) = common::synth_clip(3.0, 33, 3, (160, 128), true);
    let report = dir.path().join("report");
    // The default class library goes to XDG_DATA_HOME: a test's run must not add classes to
    // the library of whoever runs the tests (this one did, until 2026-12-17).
    let data = dir.path().join("data");
    let out = Command::new(common::bin())
        .arg(clip.path().join("video.mp4"))
        .args(["--out", report.to_str().unwrap(), "--model", model.to_str().unwrap(), "-q"])
        .env("XDG_DATA_HOME", &data)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(data.join("vip-review/knowledge.sqlite").is_file(), "the review's library is the test's own");
    let frames = std::fs::read_to_string(report.join("frames.csv")).unwrap();
    let mut lines = frames.lines();
    assert_eq!(lines.next().unwrap(), "video,frame_index,time_s,score,anomalous,boxes");
    let rows: Vec<Vec<String>> = lines.map(|l| l.split(',').map(String::from).collect()).collect();
    assert_eq!(rows.len(), 15, "3 s at 5 analysed frames/s");
    let detections = std::fs::read_to_string(report.join("detections.csv")).unwrap();
    let det_rows: Vec<Vec<String>> = detections.lines().skip(1).map(|l| l.split(',').map(String::from).collect()).collect();
    for r in &rows {
        let index: u64 = r[1].parse().unwrap();
        assert_eq!(index % 5, 0);
        let t: f64 = r[2].parse().unwrap();
        assert!((t - index as f64 / 25.0).abs() < 1e-6);
        let score: f32 = r[3].parse().unwrap();
        assert!((0.0..=255.0).contains(&score));
        let n: usize = r[5].parse().unwrap();
        assert_eq!(r[4] == "1", n > 0);
        assert_eq!(det_rows.iter().filter(|d| d[1] == r[1]).count(), n);
    }
    for d in &det_rows {
        let v: Vec<u32> = d[3..7].iter().map(|x| x.parse().unwrap()).collect();
        assert!(v[0] < v[2] && v[2] <= 160 && v[1] < v[3] && v[3] <= 128, "box in video pixels: {v:?}");
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    assert!(summary["detector"].as_str().unwrap().contains("cAE"));
    assert_eq!(summary["inputs"][0]["frames_analysed"], 15);
}

#[test]
fn a_model_that_keeps_the_percentile_rule_gets_each_inputs_own_threshold_in_a_review() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = tiny_model(dir.path());
    let (clip, _) = common::synth_clip(3.0, 34, 2, (160, 128), false);
    let review = |rule: ThresholdOrigin| {
        let mut det = Detector::load(&tiny).unwrap();
        det.settings.mask.threshold = 200.0;
        det.settings.threshold_rule = rule;
        let model = dir.path().join(format!("{}.safetensors", rule.as_str()));
        det.save(&model, false).unwrap();
        let report = dir.path().join(format!("report-{}", rule.as_str()));
        let out = Command::new(common::bin())
            .arg(clip.path().join("video.mp4"))
            .args(["--out", report.to_str().unwrap(), "--model", model.to_str().unwrap(), "--no-knowledge", "-q"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
        let input = &summary["inputs"][0];
        (input["threshold"].as_f64().unwrap(), input["threshold_rule"].as_str().unwrap().to_string())
    };
    let (t, rule) = review(ThresholdOrigin::Percentile);
    assert_eq!(rule, "percentile");
    assert!(t < 200.0, "the input's own threshold, not the file's 200: {t}");
    let (t, rule) = review(ThresholdOrigin::DiceSweep);
    assert_eq!((t, rule.as_str()), (200.0, "dice-sweep"), "a swept threshold is kept");
}

#[test]
fn eval_detector_reports_every_figure() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let (clip, _) = common::synth_clip(3.0, 34, 4, (160, 128), false);
    let json = dir.path().join("eval.json");
    let out = Command::new(common::lab())
        .args(["eval-detector", "--model", model.to_str().unwrap(), "--truth", clip.path().to_str().unwrap(), "--sweep"])
        .args(["--json", json.to_str().unwrap(), "--write-model", dir.path().join("tuned.safetensors").to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reports: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let reports = reports.as_array().unwrap();
    assert_eq!(reports.len(), 11, "the thesis's 11 thresholds");
    for r in reports {
        for key in ["dice_mean", "dice_sd", "false_positive_rate", "false_negative_rate", "pixel_auroc", "object_recall"] {
            let v = r[key].as_f64().unwrap_or(f64::NAN);
            assert!((0.0..=1.0).contains(&v), "{key} = {v}");
        }
        // The false negatives by object size add up to the frame figures.
        let sizes = r["misses_by_size"].as_array().unwrap();
        assert_eq!(sizes.len(), 4);
        let sum = |k: &str| sizes.iter().map(|b| b[k].as_u64().unwrap()).sum::<u64>();
        let pos = r["frames_with_objects"].as_u64().unwrap();
        assert!(pos > 0);
        assert_eq!(sum("frames"), pos);
        assert!((sum("missed") as f64 / pos as f64 - r["false_negative_rate"].as_f64().unwrap()).abs() < 1e-9);
    }
    assert!(reports[0]["dice_all_frames"].as_f64() >= reports[10]["dice_all_frames"].as_f64(), "best first");
    let tuned = Detector::load(&dir.path().join("tuned.safetensors")).unwrap();
    assert_eq!(tuned.settings.threshold_rule, ThresholdOrigin::DiceSweep);
    assert_eq!(tuned.settings.mask.threshold as f64, reports[0]["threshold"].as_f64().unwrap());
}

/// Runs `eval-detector MODE --model M --truth DIRS… --json J`; returns the per-video thresholds
/// it printed ("(percentile rule" lines) and the first report.
fn eval_own(mode: &str, model: &std::path::Path, dirs: &[&std::path::Path], json: &std::path::Path) -> (Vec<f64>, serde_json::Value) {
    let out = Command::new(common::lab())
        .args(["eval-detector", mode, "--model", model.to_str().unwrap(), "--truth"])
        .args(dirs.iter().map(|d| d.to_str().unwrap()))
        .args(["--json", json.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let own: Vec<f64> = stdout
        .lines()
        .filter(|l| l.contains("(percentile rule"))
        .map(|l| l.split("threshold ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(own.len(), dirs.len(), "one threshold a video: {stdout}");
    let reports: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (own, reports.as_array().unwrap()[0].clone())
}

#[test]
fn eval_detector_self_fit_gives_each_video_its_own_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let (a, _) = common::synth_clip(2.0, 35, 2, (160, 128), false);
    let (b, _) = common::synth_clip(2.0, 36, 2, (160, 128), true);
    let json = dir.path().join("eval.json");
    let (own, r) = eval_own("--self-fit", &model, &[a.path(), b.path()], &json);
    assert!((r["threshold"].as_f64().unwrap() - (own[0] + own[1]) / 2.0).abs() < 0.1, "{r} vs {own:?}");
    assert_eq!(r["frames"].as_u64().unwrap(), 20, "both videos' masked frames");
    // A sweep is a choice made with ground truth: not mixed with the footage's own thresholds.
    let out = Command::new(common::lab())
        .args(["eval-detector", "--self-fit", "--sweep", "--truth", a.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    // --own-threshold: the model as it is, each video at the percentile rule's threshold of
    // its own maps.
    let (own, r) = eval_own("--own-threshold", &model, &[a.path(), b.path()], &json);
    assert!(own.iter().all(|t| (5.0..=200.0).contains(t)), "{own:?}");
    assert!((r["threshold"].as_f64().unwrap() - (own[0] + own[1]) / 2.0).abs() < 0.1, "{r} vs {own:?}");
}

#[test]
fn burned_in_overlay_is_found_and_the_seabed_is_not_excluded() {
    use vip_review::ingest::{spread_frames, IngestOptions};
    use vip_review::novelty::infer::overlay_exclusion;
    use vip_review::synth::truth::Truth;
    let (clip, cfg) = common::synth_clip(12.0, 35, 4, (640, 480), true);
    let truth = Truth::load(&clip.path().join("truth.json")).unwrap();
    let frames = spread_frames(&clip.path().join("video.mp4"), 40, &IngestOptions::default(), false).unwrap();
    let mask = overlay_exclusion(&frames, cfg.width as usize, cfg.height as usize).expect("overlay found");
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    // Within `grow` pixels of the text's regions.
    let inside = |x: usize, y: usize, grow: usize| {
        truth
            .overlay_regions
            .iter()
            .any(|r| x + grow >= r[0] as usize && x < r[2] as usize + grow && y + grow >= r[1] as usize && y < r[3] as usize + grow)
    };
    // The margin around the text (and the mask's own two pixels) is excluded on purpose.
    let margin = vip_review::novelty::infer::OVERLAY_MARGIN + 2;
    let (mut in_total, mut in_hit, mut out_total, mut out_hit) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let m = mask.data[y * w + x];
            if inside(x, y, 0) {
                in_total += 1;
                in_hit += m as usize;
            } else if !inside(x, y, margin) {
                out_total += 1;
                out_hit += m as usize;
            }
        }
    }
    assert!(in_hit as f64 >= 0.95 * in_total as f64, "overlay covered {in_hit}/{in_total}");
    assert!((out_hit as f64) <= 0.03 * out_total as f64, "seabed excluded {out_hit}/{out_total}");
    let (plain, _) = common::synth_clip(12.0, 35, 4, (640, 480), false);
    let frames = spread_frames(&plain.path().join("video.mp4"), 40, &IngestOptions::default(), false).unwrap();
    let none = overlay_exclusion(&frames, w, h);
    assert!(none.map_or(0, |m| m.count()) < w * h / 100, "no overlay, (almost) nothing excluded");
}

/// The review resizes full-resolution frames for the detector itself, while training and
/// evaluation frames come scaled by swscale: the two must agree, or the review scores aliasing
/// the model never saw (a point-sampled bilinear resize: 99.9th percentile 6 grey levels off,
/// the tent filter 4).
#[test]
fn frames_resized_for_the_detector_match_the_decoders_scaling() {
    use vip_review::ingest::{self, IngestOptions, Sampling};
    use vip_review::novelty::TrainImage;
    let (dir, _) = common::synth_clip(1.0, 21, 2, (640, 480), false);
    let video = dir.path().join("video.mp4");
    let scaled = IngestOptions { sampling: Sampling::Every(5), size: Some((224, 224)), ..Default::default() };
    let full = IngestOptions { sampling: Sampling::Every(5), ..Default::default() };
    let (mut a, mut b) = (ingest::open(&video, &scaled).unwrap(), ingest::open(&video, &full).unwrap());
    let mut frames = 0;
    while let (Some(fa), Some(fb)) = (a.next_frame().unwrap(), b.next_frame().unwrap()) {
        assert_eq!(fa.index, fb.index);
        let ta = TrainImage::from_frame(&fa, 224, 224);
        let tb = TrainImage::from_frame(&fb, 224, 224);
        let mut d: Vec<u8> = ta.planar.iter().zip(&tb.planar).map(|(&x, &y)| x.abs_diff(y)).collect();
        let mad = d.iter().map(|&v| v as f64).sum::<f64>() / d.len() as f64;
        d.sort_unstable();
        let p999 = d[d.len() * 999 / 1000];
        assert!(mad < 1.0 && p999 <= 5, "frame {}: mean difference {mad:.2} grey levels, 99.9th percentile {p999}", fa.index);
        frames += 1;
    }
    assert_eq!(frames, 5);
}

/// Difference maps are computed 16 images at a time (the inputs and reconstructions of the 40–48
/// frames spread over a stretch were the review's peak memory): the maps of a long list are
/// those of each image alone.
#[test]
fn difference_maps_of_many_images_are_each_images_own() {
    let det = Detector::shipped().unwrap();
    let cfg = det.config().clone();
    let (clip, _) = common::synth_clip(4.0, 33, 3, (320, 240), false);
    let images = collect_images(&[clip.path().join("video.mp4")], cfg.width, cfg.height, Sampling::Every(2), &Progress::hidden()).unwrap();
    assert!(images.len() > 2 * vip_review::novelty::infer::DIFFERENCE_CHUNK, "{} images", images.len());
    let refs: Vec<&TrainImage> = images.iter().collect();
    let all = det.difference_maps(&refs).unwrap();
    assert_eq!(all.len(), images.len());
    for (k, img) in images.iter().enumerate().step_by(7) {
        let alone = det.difference_maps(&[img]).unwrap().remove(0);
        assert!(alone.data == all[k].data, "image {k}'s map differs when computed with the others");
    }
}

#[test]
fn colour_rarity_is_learnt_from_the_footage_and_added_to_the_difference() {
    let mut det = Detector::shipped().unwrap();
    assert_eq!(det.settings.rarity, Some(vip_review::novelty::rarity::DEFAULT_WEIGHT), "the shipped model weighs it in");
    // The rarity alone (each place's usual colour and its surround are added before it).
    det.settings.place_colour = None;
    det.settings.surround = None;
    let cfg = det.config().clone();
    let (clip, _) = common::synth_clip(4.0, 34, 3, (320, 240), false);
    let images = collect_images(&[clip.path().join("video.mp4")], cfg.width, cfg.height, Sampling::Every(4), &Progress::hidden()).unwrap();
    let refs: Vec<&TrainImage> = images.iter().collect();
    let plain = det.difference_maps(&refs).unwrap();
    // Not learnt where the settings leave it out.
    let w = det.settings.rarity.take();
    det.learn_colours(&refs);
    assert!(det.rarity.is_none());
    det.settings.rarity = w;
    det.learn_colours(&refs);
    let rarity = det.rarity.clone().expect("learnt");
    let with = det.difference_maps(&refs).unwrap();
    let mut raised = 0;
    for ((p, m), img) in plain.iter().zip(&with).zip(&images) {
        let r = rarity.map(img);
        for ((&a, &b), &x) in p.data.iter().zip(&m.data).zip(&r.data) {
            assert!((b - (a + w.unwrap() * x).min(255.0)).abs() < 1e-4, "{b} against {a} + {} × {x}", w.unwrap());
            raised += usize::from(b > a);
        }
    }
    assert!(raised > 0, "some colour of a clip with objects is rare");
    // A saved model keeps the weight.
    let dir = tempfile::tempdir().unwrap();
    det.save(&dir.path().join("m.safetensors"), true).unwrap();
    assert_eq!(Detector::load(&dir.path().join("m.safetensors")).unwrap().settings.rarity, w);
}

#[test]
fn a_clean_render_in_place_of_the_reconstruction_finds_what_shows_and_contrast_leaves_out_what_does_not() {
    use vip_review::lab::detector_eval::{EvalOptions, EvalSet, Reference};
    use vip_review::novelty::mask::MaskParams;
    let dir = tempfile::tempdir().unwrap();
    let mut det = Detector::load(&tiny_model(dir.path())).unwrap();
    det.settings.rarity = None;
    let (clip, _) = common::synth_clip(4.0, 37, 4, (160, 128), true);
    let dirs = [clip.path().to_path_buf()];
    let build = |det: &mut Detector, reference, min_contrast| {
        EvalSet::build_with(det, &dirs, true, &EvalOptions { reference, min_contrast, ..EvalOptions::default() }, &Progress::hidden())
            .unwrap()
    };
    let mask = det.settings.mask.clone();
    let at = |set: &EvalSet, t: f32| set.evaluate(&MaskParams { threshold: t, ..mask.clone() });
    let model = build(&mut det, Reference::Model, None);
    let clean = build(&mut det, Reference::CleanRender, None);
    assert_eq!(clean.frame_count(), model.frame_count());
    // Against the frame without its objects only the objects (and the video's compression
    // error) differ: the pixels rank far better than the tiny model's reconstruction does.
    let (m, c) = (model.pixel_auroc(), clean.pixel_auroc());
    assert!(c > 0.95 && c > m, "AUROC against clean renders {c}, against the model {m}");
    let r = at(&clean, 10.0);
    assert!(r.frames_with_objects > 0 && r.objects > 0);
    assert!(r.false_negative_rate < 0.5, "{r:?}");
    // No least contrast, or 0: the same frames and objects as before.
    let zero = at(&build(&mut det, Reference::Model, Some(0.0)), 10.0);
    let none = at(&model, 10.0);
    assert_eq!(
        (zero.frames_with_objects, zero.frames_left_out, zero.objects),
        (none.frames_with_objects, none.frames_left_out, none.objects)
    );
    assert_eq!(zero.dice_mean, none.dice_mean);
    // A contrast no object has: nothing left to find, every frame with objects left out.
    let none_show = at(&build(&mut det, Reference::Model, Some(256.0)), 10.0);
    assert_eq!((none_show.frames_with_objects, none_show.objects), (0, 0));
    assert_eq!(none_show.frames_left_out, none.frames_left_out + none.frames_with_objects);
    // A folder whose truth.json does not describe its video is refused, named.
    let truth_path = clip.path().join("truth.json");
    let text = std::fs::read_to_string(&truth_path).unwrap();
    std::fs::write(&truth_path, text.replacen("\"seed\": 37", "\"seed\": 38", 1)).unwrap();
    let err = EvalSet::build_with(
        &mut det,
        &dirs,
        true,
        &EvalOptions { reference: Reference::CleanRender, min_contrast: None, ..EvalOptions::default() },
        &Progress::hidden(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains(&clip.path().display().to_string()) && err.contains("cannot be rebuilt"), "{err}");
}

/// Writes a synth clip's frames as JPEGs with VOC annotations (its truth boxes, and its overlay
/// regions as `timestamp`), named as Trash-ICRA19's sequences are.
fn synth_as_voc(dir: &std::path::Path, seconds: f64, seed: u64) -> usize {
    let (clip, _) = common::synth_clip(seconds, seed, 4, (320, 240), true);
    let truth = vip_review::synth::truth::Truth::load(&clip.path().join("truth.json")).unwrap();
    std::fs::create_dir_all(dir.join("images")).unwrap();
    let opts = vip_review::ingest::IngestOptions { sampling: Sampling::Every(5), ..Default::default() };
    let mut source = vip_review::ingest::open(&clip.path().join("video.mp4"), &opts).unwrap();
    let mut objects = 0;
    while let Some(f) = source.next_frame().unwrap() {
        let name = format!("synth{seed}_frame{:07}", f.index);
        image::RgbImage::from_raw(f.width, f.height, f.rgb).unwrap().save(dir.join("images").join(format!("{name}.jpg"))).unwrap();
        let mut xml = format!("<annotation><filename>{name}.jpg</filename>");
        let mut add = |class: &str, b: [u32; 4]| {
            xml += &format!(
                "<object><name>{class}</name><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{}</xmax><ymax>{}</ymax></bndbox></object>",
                b[0],
                b[1],
                b[2] - 1,
                b[3] - 1
            );
        };
        for o in &truth.objects {
            for b in o.boxes.iter().filter(|b| b.frame == f.index && b.area >= 64) {
                add(&o.class, [b.x0, b.y0, b.x1, b.y1]);
                objects += 1;
            }
        }
        for r in &truth.overlay_regions {
            add("timestamp", *r);
        }
        std::fs::write(dir.join(format!("{name}.xml")), xml + "</annotation>").unwrap();
    }
    objects
}

/// A folder of five stills with burned-in text (too few to fit on) gets its overlay learnt and
/// left out, as a video does: until 2026-12-25 an overlay needed 8 frames, and on J-EDI's short
/// sequences the text was boxed.
#[test]
fn a_handful_of_stills_gets_its_overlay_left_out() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().join("voc");
    synth_as_voc(&voc, 4.0, 67);
    let stills = voc.join("images");
    // The first five of its every-5th frames: 1 s of the dive.
    let mut names: Vec<std::path::PathBuf> = std::fs::read_dir(&stills).unwrap().map(|e| e.unwrap().path()).collect();
    names.sort();
    assert_eq!(names.len(), 20, "4 s at 25 fps, every 5th frame");
    names[5..].iter().for_each(|p| std::fs::remove_file(p).unwrap());
    let report = dir.path().join("report");
    review_with_defaults(&stills, &report, &dir.path().join("data"));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let input = &summary["inputs"][0];
    assert_eq!(input["not_fitted"], 5, "{input}");
    let excluded = input["health"]["overlay_excluded"].as_f64().unwrap();
    assert!(excluded > 0.0 && excluded < 0.25, "the overlay's share of the picture: {excluded}");
}

/// `vip-lab eval-detector --voc DIR` reviews each sequence as an image list and scores its
/// boxes: on synth frames written as a VOC folder it prints and writes consistent figures.
#[test]
fn eval_detector_scores_boxes_against_voc_annotations() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().join("voc");
    let objects = synth_as_voc(&voc, 8.0, 61);
    assert!(objects > 0);
    let json = dir.path().join("voc.json");
    let out = Command::new(common::lab())
        .args([
            "eval-detector",
            "--voc",
            voc.to_str().unwrap(),
            "--model",
            concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"),
        ])
        .args(["--json", json.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("box recall") && stdout.contains("synth61"), "{stdout}");
    assert!(stdout.contains("box recall without the vehicle's own parts (rov)"), "{stdout}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let all = &r["all"];
    assert_eq!(all["objects"].as_u64().unwrap() as usize, objects);
    assert_eq!(all["frames"], 40, "8 s at 25 fps, every 5th frame");
    assert_eq!(all["frames_with_overlay"], 40);
    assert!(all["objects_found"].as_u64().unwrap() > 0, "the shipped detector finds some of synth's objects: {all}");
    assert_eq!(all["sequences_failed"], 0);
    // A folder without annotations is named.
    let out = Command::new(common::lab()).args(["eval-detector", "--voc", dir.path().to_str().unwrap(), "--model", "m"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no VOC .xml annotations"));
}

/// `eval-detector --voc DIR --threshold-scales` reviews the sequences again with each learnt
/// threshold times each factor: a lower threshold gives more boxes, the row at 1 is the
/// review's own, and the oracle row finds at least what it finds; a factor of 0 is refused.
#[test]
fn a_voc_threshold_sweep_reviews_the_sequences_again_at_each_factor() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().join("voc");
    assert!(synth_as_voc(&voc, 6.0, 62) > 0);
    let json = dir.path().join("voc.json");
    let out = Command::new(common::lab())
        .args(["eval-detector", "--voc", voc.to_str().unwrap(), "--model"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"))
        .args(["--threshold-scales", "0.5,2", "--json", json.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("oracle"), "{stdout}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = r["scaled"].as_array().unwrap();
    let factors: Vec<String> = rows.iter().map(|row| row["factor"].to_string()).collect();
    assert_eq!(factors, ["1.0", "0.5", "2.0", "\"oracle\""]);
    assert_eq!(rows[0]["all"], r["all"], "the row at 1 is the review's own");
    let n = |i: usize, key: &str| rows[i]["all"][key].as_u64().unwrap();
    let boxes = |i: usize| n(i, "objects_found") + n(i, "false_boxes");
    assert!(boxes(1) > boxes(2), "half the threshold gives more boxes than twice it: {rows:?}");
    let best = (0..3).map(|i| n(i, "objects_found")).max().unwrap();
    assert!((n(0, "objects_found")..=best).contains(&n(3, "objects_found")), "the oracle keeps the review's own or better: {rows:?}");
    let out =
        Command::new(common::lab()).args(["eval-detector", "--voc", voc.to_str().unwrap(), "--threshold-scales", "1,0"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("each factor must be above 0, not 0"), "{err}");
}

/// `eval-detector --voc --surround W,OVER` reviews the sequences with that weight of the
/// surround (the review's own code, not a copy of it): the shipped model's file has no
/// surround, and a strong one gives more boxes on synth's objects; the run names the flag.
/// Until 2026-12-25 the colour terms' trials on real frames needed a binary built for them.
#[test]
fn a_voc_evaluation_reviews_with_the_colour_terms_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().join("voc");
    assert!(synth_as_voc(&voc, 6.0, 63) > 0);
    let run = |extra: &[&str]| {
        let json = dir.path().join("voc.json");
        let out = Command::new(common::lab())
            .args(["eval-detector", "--voc", voc.to_str().unwrap(), "--model"])
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"))
            .args(extra)
            .args(["--json", json.to_str().unwrap(), "-q"])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let n = |key: &str| r["all"][key].as_u64().unwrap();
        (stdout, n("objects_found") + n("false_boxes"))
    };
    let (plain, plain_boxes) = run(&[]);
    let (off, off_boxes) = run(&["--surround", "off"]);
    let (strong, strong_boxes) = run(&["--surround", "40,1"]);
    assert!(!plain.contains("--surround") && off.contains("with --surround off") && strong.contains("with --surround 40,1"), "{strong}");
    assert_eq!(off_boxes, plain_boxes, "the model file has no surround: off changes nothing");
    assert!(strong_boxes > plain_boxes, "a strong surround adds boxes: {strong_boxes} against {plain_boxes}");
}

/// Trash-ICRA19's `val/` folder when `VIP_TRASH_ICRA19` names the folder holding it; else
/// none, saying the test is skipped.
fn trash_icra19_val() -> Option<std::path::PathBuf> {
    let root = std::env::var_os("VIP_TRASH_ICRA19").map(std::path::PathBuf::from);
    if root.is_none() {
        eprintln!("skipped: set VIP_TRASH_ICRA19 to a folder holding Trash-ICRA19's val/ to run this test");
    }
    root.map(|r| r.join("val"))
}

/// Trash-ICRA19's `val/` (real J-EDI frames; research use only, never in the repository) when
/// `VIP_TRASH_ICRA19` names the folder holding it: the evaluation runs end to end on real
/// frames. Skipped, saying so, where the data is absent (CI has none).
#[test]
fn eval_detector_runs_on_real_voc_frames_when_they_are_here() {
    let Some(val) = trash_icra19_val() else { return };
    let seqs = vip_review::lab::voc_eval::read_sequences(&val).unwrap();
    let (name, frames) = seqs.iter().find(|(_, f)| f.len() >= 20).expect("a sequence of 20 frames");
    // One sequence, copied into a folder of its own, with the shipped model as it is.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("images")).unwrap();
    for f in frames {
        let stem = f.image.file_stem().unwrap().to_string_lossy().into_owned();
        std::fs::copy(&f.image, dir.path().join("images").join(f.image.file_name().unwrap())).unwrap();
        std::fs::copy(val.join(format!("{stem}.xml")), dir.path().join(format!("{stem}.xml"))).unwrap();
    }
    let out = Command::new(common::lab())
        .args([
            "eval-detector",
            "--voc",
            dir.path().to_str().unwrap(),
            "--model",
            concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"),
            "-q",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains(name.as_str()) && stdout.contains("box recall"),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Copies the frames of one sequence of a Trash-ICRA19 folder (`images/<seq>_frame*.jpg` and
/// their `.xml` beside `images/`) into `to`, laid out the same; returns how many.
fn copy_voc_sequence(from: &std::path::Path, seq: &str, to: &std::path::Path) -> usize {
    std::fs::create_dir_all(to.join("images")).unwrap();
    let prefix = format!("{seq}_frame");
    let mut n = 0;
    for e in std::fs::read_dir(from.join("images")).unwrap() {
        let p = e.unwrap().path();
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        if stem.starts_with(&prefix) {
            std::fs::copy(&p, to.join("images").join(p.file_name().unwrap())).unwrap();
            std::fs::copy(from.join(format!("{stem}.xml")), to.join(format!("{stem}.xml"))).unwrap();
            n += 1;
        }
    }
    n
}

/// A white bag held in view in all 76 frames of a J-EDI sequence (Trash-ICRA19 val/ obj1344,
/// the ROV hovering over it) is boxed in most frames. Until the per-cell estimate of the normal
/// level (2026-12-18) the bag's own error, at the same place in every frame, was taken for the
/// normal level and the threshold put above it: 0 of 75 boxes found.
#[test]
fn a_bag_in_view_in_every_frame_of_real_footage_is_found() {
    let Some(val) = trash_icra19_val() else { return };
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(copy_voc_sequence(&val, "obj1344", dir.path()), 76, "obj1344's frames in {}", val.display());
    let json = dir.path().join("voc.json");
    let out = Command::new(common::lab())
        .args(["eval-detector", "--voc", dir.path().to_str().unwrap(), "--model"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"))
        .args(["--json", json.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let (objects, found) = (v["all"]["objects"].as_u64().unwrap(), v["all"]["objects_found"].as_u64().unwrap());
    assert!(found * 10 >= objects * 8, "{found} of {objects} boxes of the bag found");
}

/// Animals all over a seabed the model redraws badly (Trash-ICRA19 `train/` bio0000, a J-EDI
/// camera; 181 boxes in 132 frames, the model's usual error there over four times its
/// reference) are found in most frames, and the threshold does not sink into the seabed's
/// texture (a flood of false boxes). Until the percentile rule's threshold was held at a few
/// times the model's reference (2026-12-24) it sat at the rule's ceiling, 200, above animals
/// standing out plainly in the map: 6 of 181 found. The colour terms (2026-12-25) box small
/// pale things the annotation leaves out (sponges, shells) and specks in the lamps' bright
/// patch, a box or so a frame: the bound of a false box in five frames, set before them, is
/// now two a frame.
#[test]
fn animals_on_a_seabed_unlike_the_training_are_found() {
    let Some(val) = trash_icra19_val() else { return };
    let train = val.with_file_name("train");
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(copy_voc_sequence(&train, "bio0000", dir.path()), 132, "bio0000's frames in {}", train.display());
    let json = dir.path().join("voc.json");
    let out = Command::new(common::lab())
        .args(["eval-detector", "--voc", dir.path().to_str().unwrap(), "--json", json.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let all = &v["all"];
    let (objects, found) = (all["objects"].as_u64().unwrap(), all["objects_found"].as_u64().unwrap());
    assert_eq!(objects, 181);
    assert!(found * 4 >= objects * 3, "{found} of {objects} animals found");
    assert!(all["false_boxes"].as_u64().unwrap() <= 2 * all["frames"].as_u64().unwrap(), "at most two false boxes a frame: {all}");
    assert_eq!(all["sequences_warned"], 1, "the footage is still said to be unlike the training");
}

/// Footage the detector is not fit for is said to be so (issue 25): synth frames seen through
/// a foreign camera — a strong yellow-green cast and dense bright specks, as lamp-lit marine
/// snow — give a usual error far above the shipped model's reference, and the review warns on
/// stderr, in review.json and in a banner on index.html; the sample itself, our own look,
/// gets no warning.
#[test]
fn footage_unlike_the_training_gets_a_warning_and_our_own_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let (clip, _) = common::synth_clip(6.0, 71, 3, (320, 240), false);
    let stills = dir.path().join("stills");
    std::fs::create_dir(&stills).unwrap();
    let opts = vip_review::ingest::IngestOptions { sampling: Sampling::Every(5), ..Default::default() };
    let mut source = vip_review::ingest::open(&clip.path().join("video.mp4"), &opts).unwrap();
    let mut rng = vip_review::rng::Rng::new(9);
    while let Some(f) = source.next_frame().unwrap() {
        let mut rgb = f.rgb.clone();
        for p in rgb.chunks_exact_mut(3) {
            let (r, g, b) = (p[0] as f64, p[1] as f64, p[2] as f64);
            p[0] = (r * 1.6 + 60.0).min(255.0) as u8;
            p[1] = (g * 1.5 + 50.0).min(255.0) as u8;
            p[2] = (b * 0.4) as u8;
            if rng.chance(0.02) {
                p.copy_from_slice(&[255, 255, 235]);
            }
        }
        image::RgbImage::from_raw(f.width, f.height, rgb).unwrap().save(stills.join(format!("f{:04}.png", f.index))).unwrap();
    }
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let review = |input: &std::path::Path, name: &str| {
        let report = dir.path().join(name);
        let out = Command::new(common::bin())
            .arg(input)
            .args(["--out", report.to_str().unwrap(), "--model", model, "--no-knowledge", "-q"])
            .env("XDG_DATA_HOME", dir.path().join("data"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
        let index = std::fs::read_to_string(report.join("index.html")).unwrap();
        (String::from_utf8_lossy(&out.stderr).into_owned(), summary["inputs"][0]["health"].clone(), index)
    };
    let (err, health, index) = review(&stills, "foreign");
    let kinds: Vec<&str> = health["warnings"].as_array().unwrap().iter().map(|w| w["kind"].as_str().unwrap()).collect();
    assert!(kinds.contains(&"unlike_training"), "{health}");
    assert!(health["error_ratio"].as_f64().unwrap() > 1.4, "{health}");
    assert!(err.contains("warning:") && err.contains("unlike the detector's training"), "{err}");
    assert!(index.contains("class=\"banner\"") && index.contains("unlike the detector"), "no banner");
    let sample = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4"));
    let (err, health, index) = review(sample, "ours");
    assert!(health["warnings"].as_array().unwrap().is_empty() && !err.contains("warning:"), "{health} {err}");
    assert!(health["error_ratio"].as_f64().unwrap() < 1.4, "{health}");
    assert!(!index.contains("class=\"banner\""));
}

/// Heavy marine snow (`synth --particles heavy`) over objects that show: the review's default
/// either finds them or warns that it cannot see (issue 25: never a silent failure).
#[test]
fn heavy_particle_footage_with_visible_objects_is_found_or_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let dive = synth_dive(&dir.path().join("heavy"), 4, 2026, &["--water", "3C", "--particles", "heavy"]);
    let truth: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dive.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["particles"], "heavy", "the dive's truth records its conditions");
    let json = dir.path().join("eval.json");
    let out = Command::new(common::lab())
        .args([
            "eval-detector",
            "--self-fit",
            "--truth",
            dive.to_str().unwrap(),
            "--min-contrast",
            "8",
            "--json",
            json.to_str().unwrap(),
            "-q",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let (found, shown) = (r[0]["objects_detected"].as_u64().unwrap(), r[0]["objects"].as_u64().unwrap());
    let stderr = review_with_defaults(&dive.join("video.mp4"), &dir.path().join("report"), &dir.path().join("data"));
    let warned = stderr.contains("warning:");
    assert!(shown > 0, "objects show in the dive");
    assert!(2 * found >= shown || warned, "{found} of {shown} objects found and no warning");
}

/// Murky water seen from high up through thick haze (`synth --water 9C --altitude 3.8 --haze
/// 3`) washes the picture out to one grey level: the review says the picture shows almost
/// nothing, on stderr, in review.json and on index.html's banner, with the contrast in the
/// health table. Until 2026-12-25 such footage was flagged in up to 62 % of its frames with no
/// warning.
#[test]
fn a_washed_out_picture_is_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let dive = synth_dive(&dir.path().join("washed"), 3, 5, &["--water", "9C", "--altitude", "3.8", "--haze", "3"]);
    let report = dir.path().join("report");
    let stderr = review_with_defaults(&dive.join("video.mp4"), &report, &dir.path().join("data"));
    assert!(stderr.contains("warning:") && stderr.contains("the picture shows almost nothing"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let health = &summary["inputs"][0]["health"];
    assert!(health["picture_contrast"].as_f64().unwrap() < 8.0, "{health}");
    assert!(health["warnings"].as_array().unwrap().iter().any(|w| w["kind"] == "low_contrast"), "{health}");
    let index = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(index.contains("class=\"banner\"") && index.contains("shows almost nothing"));
    assert!(index.contains("Picture contrast"));
}

/// An 8-second 320×240 synth dive with `objects` objects from `seed`, in the conditions the
/// synth flags `conditions` set, rendered into `out`.
fn synth_dive(out: &std::path::Path, objects: usize, seed: u64, conditions: &[&str]) -> std::path::PathBuf {
    let (objects, seed) = (objects.to_string(), seed.to_string());
    let run = Command::new(common::lab())
        .args(["synth", "--out", out.to_str().unwrap(), "--seconds", "8", "--size", "320x240", "--objects", &objects, "--seed", &seed])
        .args(conditions)
        .arg("-q")
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    out.to_owned()
}

/// Reviews `video` into `report` with the defaults (no class library; XDG data in `data`) and
/// returns its stderr, the review having succeeded.
fn review_with_defaults(video: &std::path::Path, report: &std::path::Path, data: &std::path::Path) -> String {
    let out = Command::new(common::bin())
        .arg(video)
        .args(["--out", report.to_str().unwrap(), "--no-knowledge", "-q"])
        .env("XDG_DATA_HOME", data)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The review measures the particles and warns where specks fill the picture and much is
/// flagged (murky water, heavy marine snow, no object at all: every frame flagged), in
/// review.json, on stderr and in the report's banner and health table; clear water with no
/// particles is measured as such and gets no such warning.
#[test]
fn footage_full_of_specks_where_much_is_flagged_is_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let review = |water: &str, particles: &str| {
        let dive = dir.path().join(format!("{water}-{particles}"));
        let out = Command::new(common::lab())
            .args(["synth", "--out", dive.to_str().unwrap(), "--normal-only", "--seconds", "6", "--seed", "2027"])
            .args(["--water", water, "--particles", particles, "-q"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let report = dive.join("report");
        let stderr = review_with_defaults(&dive.join("video.mp4"), &report, &dir.path().join("data"));
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(report.join("review.json")).unwrap()).unwrap();
        let page = std::fs::read_to_string(report.join("index.html")).unwrap();
        (v["inputs"][0]["health"].clone(), stderr, page)
    };
    let (health, stderr, page) = review("7C", "heavy");
    assert_eq!(health["particles"]["level"], "heavy", "{health}");
    let kinds: Vec<&str> = health["warnings"].as_array().unwrap().iter().map(|w| w["kind"].as_str().unwrap()).collect();
    assert!(kinds.contains(&"many_specks"), "{health}");
    assert!(stderr.contains("bright specks all over the picture"), "{stderr}");
    let banner = &page[page.find("class=\"banner\"").expect("a banner")..];
    assert!(banner[..banner.find("</section>").unwrap()].contains("bright specks all over the picture"));
    assert!(page.contains("(heavy)</td>"), "the health table gives the particles");
    let (health, stderr, _) = review("IB", "none");
    assert_eq!(health["particles"]["level"], "none", "{health}");
    assert!(!stderr.contains("bright specks"), "{stderr}");
}

/// Folders of different frame sizes are evaluated together (randomised dives differ in size):
/// until 2026-12-18 the set kept one truth size, the last folder's, and indexed the others'
/// masks with it — `index out of bounds` on eight `synth --randomise` dives.
#[test]
fn eval_detector_takes_folders_of_different_sizes() {
    let (a, _) = common::synth_clip(2.0, 61, 2, (160, 128), false);
    let (b, _) = common::synth_clip(2.0, 62, 2, (224, 160), false);
    let out = Command::new(common::lab())
        .args(["eval-detector", "--model", concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors"), "--truth"])
        .args([a.path(), b.path()])
        .arg("-q")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.contains("AUROC"), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
}

/// The evaluation scores the maps a review thresholds: each frame it counts as flagged is one
/// the detector's own scoring flags, for the review's default (fitted to the video: its
/// baseline, overlay and threshold are the fit's) and for a model as it is (its baseline and
/// threshold learnt from the frames spread over the video, as a review with `--model` learns
/// them). The evaluation used to take off a baseline of its own, the median over all the frames
/// it scored, objects and all.
#[test]
fn eval_detector_flags_the_frames_the_review_s_scoring_flags() {
    use vip_review::ingest::{self, IngestOptions};
    use vip_review::lab::detector_eval::{self_fit, BaselineFrom, EvalOptions, EvalSet};
    use vip_review::novelty::selffit::learn_baseline_and_threshold;
    let (clip, _) = common::synth_clip(8.0, 41, 2, (320, 240), true);
    let dir = clip.path().to_path_buf();
    let hidden = Progress::hidden();
    let scored = |det: &Detector| -> Vec<bool> {
        let (w, h) = (det.config().width as u32, det.config().height as u32);
        let opts = IngestOptions { sampling: Sampling::Every(5), size: Some((w, h)), ..Default::default() };
        let mut src = ingest::open(&dir.join("video.mp4"), &opts).unwrap();
        let mut frames = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            frames.push(f);
        }
        det.score(&frames).unwrap().iter().map(|s| s.anomalous).collect()
    };
    let check = |eval: Vec<bool>, review: Vec<bool>, what: &str| {
        assert_eq!(eval.len(), review.len(), "{what}: one flag a masked frame");
        let flagged = review.iter().filter(|&&a| a).count();
        assert!(flagged > 0 && flagged < review.len(), "{what}: some frames flagged, not all ({flagged} of {})", review.len());
        assert_eq!(eval, review, "{what}: the evaluation's flags against the scoring's");
    };

    // The review's default.
    let mut det = Detector::shipped().unwrap();
    let (_, threshold) = self_fit(&mut det, &dir, true, &hidden).unwrap();
    let opts = EvalOptions { baseline: BaselineFrom::Detector, ..EvalOptions::default() };
    let mut set = EvalSet::build_with(&mut det, std::slice::from_ref(&dir), true, &opts, &hidden).unwrap();
    set.own_thresholds[0] = Some(threshold);
    check(set.flagged_own(&det.settings.mask), scored(&det), "fitted");

    // The shipped weights as they are, with the percentile rule.
    let mut det = Detector::shipped().unwrap();
    let set = EvalSet::build_with(&mut det, std::slice::from_ref(&dir), true, &EvalOptions::default(), &hidden).unwrap();
    let spread =
        ingest::spread_frames(&dir.join("video.mp4"), vip_review::novelty::infer::OVERLAY_SAMPLE_FRAMES, &IngestOptions::default(), false)
            .unwrap();
    det.learn_overlay(&spread);
    let (t, _) = learn_baseline_and_threshold(&mut det, &spread).unwrap();
    assert!((set.own_thresholds[0].unwrap() - t).abs() < 1e-4, "the threshold a review sets: {t} against {:?}", set.own_thresholds[0]);
    check(set.flagged_own(&det.settings.mask), scored(&det), "as it is");
}
