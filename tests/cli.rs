//! The real `vip-review` binary on tiny fixtures: exit codes, messages, files written.

mod common;

use std::process::Command;

/// Runs `vip-review` with its default class library in a folder of this test process, never
/// the user's own data folder.
fn run(args: &[&str]) -> (i32, String, String) {
    run_binary(&common::bin(), args)
}

/// Runs `vip-lab` the same way.
fn lab(args: &[&str]) -> (i32, String, String) {
    run_binary(&common::lab(), args)
}

fn run_binary(bin: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    static DATA: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    let data = DATA.get_or_init(|| tempfile::tempdir().unwrap());
    let out = Command::new(bin).args(args).env("XDG_DATA_HOME", data.path()).output().expect("binary runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

/// The subcommands `--help` lists (the lines of its "Commands:" section).
fn commands_in_help(help: &str) -> Vec<String> {
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter(|l| !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

#[test]
fn help_lists_only_the_user_s_commands_and_the_lab_has_the_rest() {
    let (code, out, _) = run(&["--help"]);
    assert_eq!(code, 0);
    assert!(out.contains("--out") && out.contains("--every") && out.contains("--fps"), "{out}");
    assert_eq!(commands_in_help(&out), ["classes", "render", "enqueue", "worker", "help"], "{out}");
    let (code, out, _) = lab(&["--help"]);
    assert_eq!(code, 0);
    let lab_commands = commands_in_help(&out);
    for c in [
        "synth",
        "train-detector",
        "eval-detector",
        "eval-objects",
        "eval-classifier",
        "train-stop-rule",
        "eval-stop-rule",
        "eval-knowledge",
    ] {
        assert!(lab_commands.iter().any(|l| l == c), "{c} missing from vip-lab --help: {out}");
    }
    let (code, out, _) = lab(&["synth", "--help"]);
    assert_eq!(code, 0);
    assert!(out.contains("--normal-only") && out.contains("--water"), "{out}");
    // `synth` is no command of vip-review: it is taken as an input that does not exist.
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = run(&["synth", "--out", dir.path().join("r").to_str().unwrap(), "-q"]);
    assert_eq!(code, 3, "synth is not a vip-review command: {err}");
    assert!(err.contains("synth"), "{err}");
}

#[test]
fn synth_then_review_records_frames_at_the_default_rate() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, out, err) =
        lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "2", "--size", "160x128", "--objects", "2", "--seed", "5", "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("50 frames"), "{out}");
    let report = dir.path().join("report");
    let (code, out, err) = run(&[clip.join("video.mp4").to_str().unwrap(), "--out", report.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let input = &summary["inputs"][0];
    assert_eq!(input["frames_decoded"], 50);
    assert_eq!(input["frames_analysed"], 10, "5 frames/s of 25 fps video by default");
    assert_eq!(input["info"]["width"], 160);
    assert!(input["error"].is_null());
    assert!(err.is_empty(), "-q prints no progress: {err}");
    let tracks = std::fs::read_to_string(report.join("tracks.csv")).unwrap();
    assert!(tracks.starts_with("video,object,frame_index,time_s,x0,y0,x1,y1,score\n"), "{tracks}");
    assert_eq!(input["objects"].as_u64().unwrap() as usize, {
        let mut ids: Vec<&str> = tracks.lines().skip(1).map(|l| l.split(',').nth(1).unwrap()).collect();
        ids.dedup();
        ids.len()
    });
}

#[test]
fn eval_objects_maps_every_object_to_one_track_when_fed_the_truth_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, out, err) =
        lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "16", "--size", "320x240", "--objects", "3", "--seed", "11", "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    let json = dir.path().join("objects.json");
    let (code, out, err) =
        lab(&["eval-objects", "--truth", clip.to_str().unwrap(), "--truth-boxes", "--json", json.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("one track"), "{out}");
    let dives: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let s = &dives[0]["scores"];
    assert!(s["trackable_objects"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["one_track"], s["trackable_objects"], "{s}");
    assert_eq!(s["false_tracks"], 0, "{s}");
}

#[test]
fn unreadable_input_is_named_and_the_others_are_still_reviewed() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, ..) = lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "1", "--size", "96x64", "--objects", "1", "-q"]);
    assert_eq!(code, 0);
    let report = dir.path().join("report");
    let missing = dir.path().join("lost-dive.mp4");
    let (code, _, err) = run(&[
        missing.to_str().unwrap(),
        clip.join("video.mp4").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--every",
        "1",
        "-q",
    ]);
    assert_eq!(code, 3, "some inputs unreadable");
    assert!(err.contains("lost-dive.mp4") && err.contains("no such file"), "{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    assert_eq!(summary["inputs"].as_array().unwrap().len(), 2);
    assert_eq!(summary["inputs"][1]["frames_analysed"], 25);
}

#[test]
fn synth_names_the_water_types_when_given_an_unknown_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["synth", "--out", out, "--water", "muddy"]);
    assert_eq!(code, 1);
    assert!(err.contains("muddy") && err.contains("3C"), "{err}");
}

#[test]
fn synth_names_the_classes_when_given_an_unknown_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["synth", "--out", out, "--classes", "crab,unicorn"]);
    assert_eq!(code, 1);
    assert!(err.contains("unicorn") && err.contains("starfish"), "{err}");
}

#[test]
fn synth_says_when_the_objects_do_not_fit_the_dive() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["synth", "--out", out, "--seconds", "2", "--objects", "40"]);
    assert_eq!(code, 1);
    assert!(err.contains("do not fit"), "{err}");
}

#[test]
fn a_review_without_out_is_a_usage_error() {
    let (code, _, _) = run(&["footage.mp4"]);
    assert_eq!(code, 2, "--out is required (usage error)");
}

#[test]
fn every_zero_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = run(&["footage.mp4", "--out", out, "--every", "0"]);
    assert_eq!(code, 1);
    assert!(err.contains("--every"), "{err}");
}

#[test]
fn a_stretch_of_zero_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = run(&["footage.mp4", "--out", out, "--stretch", "0"]);
    assert_eq!(code, 1);
    assert!(err.contains("--stretch"), "{err}");
}

#[test]
fn a_known_share_outside_zero_to_one_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["train-stop-rule", "--truth", out, "--out", "rule.safetensors", "--known-share", "1.5"]);
    assert_eq!(code, 2, "a share out of 0..1 is a usage error");
    assert!(err.contains("--known-share") && err.contains("between 0 and 1"), "{err}");
}

#[test]
fn a_critic_needs_an_autoencoder_to_train_behind() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["train-detector", "--normal", out, "--out", "m.safetensors", "--critic"]);
    assert_eq!(code, 1);
    assert!(err.contains("--critic") && err.contains("--init"), "{err}");
}

/// `train-detector --inpaint` writes a model that says it inpaints, and a review with it
/// scores each frame by inpainting (its description names it); a split into one part is refused
/// as a usage error naming the flag.
#[test]
fn an_inpainting_model_trains_and_reviews_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, out, err) =
        lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "2", "--size", "160x128", "--normal-only", "--seed", "9", "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    let video = clip.join("video.mp4");
    let model = dir.path().join("inpaint.safetensors");
    let train = |inpaint: &str| {
        lab(&[
            "train-detector",
            "--normal",
            video.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
            "--model",
            "cae1+norm@160x128",
            "--inpaint",
            inpaint,
            "--epochs",
            "1",
            "-q",
        ])
    };
    let (code, _, err) = train("16,1");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--inpaint") && err.contains("2 to 8 parts"), "{err}");
    let (code, out, err) = train("16,3");
    assert_eq!(code, 0, "{out}{err}");
    let report = dir.path().join("report");
    let (code, out, err) = run(&[video.to_str().unwrap(), "--model", model.to_str().unwrap(), "--out", report.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    let summary = std::fs::read_to_string(report.join("review.json")).unwrap();
    assert!(summary.contains("inpainting 16-pixel blocks in 3 parts"), "{summary}");
}

#[test]
fn a_critic_trim_of_one_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["train-detector", "--normal", out, "--out", "m.safetensors", "--critic", "--critic-trim", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("--critic-trim") && err.contains("not including"), "{err}");
}

#[test]
fn fewer_than_three_individuals_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["eval-stop-rule", "--truth", out, "--individuals", "2"]);
    assert_eq!(code, 2);
    assert!(err.contains("--individuals") && err.contains("3 or more"), "{err}");
}

#[test]
fn a_negative_min_contrast_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["eval-detector", "--truth", out, "--self-fit", "--min-contrast=-1"]);
    assert_eq!(code, 1);
    assert!(err.contains("--min-contrast") && err.contains("0 or more"), "{err}");
}

#[test]
fn a_clean_render_with_a_self_fit_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = lab(&["eval-detector", "--truth", out, "--self-fit", "--clean-render"]);
    assert_eq!(code, 2, "a fitted detector has no clean render to compare: usage error");
    assert!(err.contains("--clean-render"), "{err}");
}

/// `--voc` reviews each sequence with the detector's own settings but for its colour terms;
/// until 2026-12-25 the flags that change the others for synth folders were taken with it and
/// silently did nothing, so a run "with --smooth 3" printed the default's figures.
#[test]
fn detector_setting_flags_the_voc_evaluation_does_not_apply_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().to_str().unwrap();
    for flag in [&["--smooth", "3"][..], &["--chroma", "1"], &["--low", "0.5"], &["--grow", "0.5"], &["--no-overlay-exclusion"]] {
        let mut a = vec!["eval-detector", "--voc", voc];
        a.extend_from_slice(flag);
        let (code, _, err) = lab(&a);
        assert_eq!(code, 2, "{flag:?} with --voc: usage error");
        assert!(err.contains(flag[0]) && err.contains("--voc"), "{flag:?}: {err}");
    }
}

/// A colour term's weight is `off` or WEIGHT,OVER: anything else is a usage error naming the
/// flag and the value, before any footage is read; so is a threshold cap of 0.
#[test]
fn a_colour_term_flag_takes_off_or_a_weight_and_a_level() {
    let dir = tempfile::tempdir().unwrap();
    let voc = dir.path().to_str().unwrap();
    for (flag, value) in
        [("--surround", "10"), ("--surround", "ten,3"), ("--place-colour", "-1,3"), ("--surround", "5,inf"), ("--place-colour", "on")]
    {
        let (code, _, err) = lab(&["eval-detector", "--voc", voc, &format!("{flag}={value}")]);
        assert_eq!(code, 2, "{flag} {value}: usage error");
        assert!(err.contains(flag) && err.contains(value) && err.contains("WEIGHT,OVER"), "{flag} {value}: {err}");
    }
    let (code, _, err) = lab(&["eval-detector", "--voc", voc, "--threshold-cap", "0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--threshold-cap must be above 0"), "{err}");
}

#[test]
fn what_a_review_learns_is_known_in_the_next_review_and_classes_can_be_renamed() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, out, err) =
        lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "24", "--size", "320x240", "--objects", "6", "--seed", "11", "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    let kb = dir.path().join("kb.sqlite");
    let video = clip.join("video.mp4");
    let review = |name: &str| {
        let report = dir.path().join(name);
        // A fixed detector: the self-fit's time budget makes its boxes differ from run to run.
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
        let (code, out, err) =
            run(&[video.to_str().unwrap(), "--out", report.to_str().unwrap(), "--knowledge", kb.to_str().unwrap(), "--model", model, "-q"]);
        assert_eq!(code, 0, "{out}{err}");
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
        let objects = std::fs::read_to_string(report.join("objects.csv")).unwrap();
        (report, summary, objects)
    };
    let (report, first, objects) = review("r1");
    let k = &first["knowledge"];
    let learned = k["classes"].as_array().unwrap().len();
    assert_eq!(k["classes_at_start"], 0);
    assert!(learned >= 1, "{k}");
    let rows = common::csv_records(&objects);
    assert_eq!(rows.len() as u64, first["inputs"][0]["objects"].as_u64().unwrap());
    // Every object has a class, a decision and a best view on disk; the new ones are the classes.
    for r in &rows {
        assert!(!r["class"].is_empty() && (r["is_new"] == "true" || r["is_new"] == "false"), "{r:?}");
        assert!(report.join(&r["folder"]).join("best.png").is_file(), "best view {r:?}");
        assert!(report.join(&r["folder"]).join("index.html").is_file(), "object page {r:?}");
    }
    assert_eq!(rows.iter().filter(|r| r["is_new"] == "true").count(), learned);
    // The second inspection starts from the library and adds no class for the same objects
    // seen again.
    let (_, second, objects) = review("r2");
    assert_eq!(second["knowledge"]["classes_at_start"].as_u64().unwrap() as usize, learned);
    let rows = common::csv_records(&objects);
    let known = rows.iter().filter(|r| r["is_new"] == "false").count();
    assert!(known * 10 >= rows.len() * 9, "objects seen before are known: {objects}");
    // The human in the loop.
    let (code, out, err) = run(&["classes", "--knowledge", kb.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("unknown-0001"), "{out}");
    let (code, _, err) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "rename", "unknown-0001", "crab"]);
    assert_eq!(code, 0, "{err}");
    let (_, out, _) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "list"]);
    assert!(out.contains("crab") && !out.contains("unknown-0001 "), "{out}");
    let (code, out, err) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "delete", "crab"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("crab deleted"), "{out}");
    let (_, out, _) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "list"]);
    assert!(!out.contains("crab"), "{out}");
    let (code, _, err) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "delete", "crab"]);
    assert_eq!(code, 1);
    assert!(err.contains("no class named 'crab'"), "{err}");
    let (code, _, err) = run(&["classes", "--knowledge", dir.path().join("none.sqlite").to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("none.sqlite"), "{err}");
}

/// Two dives one after the other in one file — clear water, then turbid water with a burned-in
/// overlay — reviewed in stretches the length of each: each stretch learns its own overlay
/// and threshold, the same as that dive reviewed alone. Before stretches (2026-12-16) one
/// threshold came from frames of both, and the overlay, present in half the frames, was not
/// excluded; on 600 s made of seven dives that found 11 objects instead of 128.
#[test]
fn a_long_video_learns_each_stretch_s_overlay_and_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let clip = |name: &str, water: &str, overlay: bool| {
        let out = dir.path().join(name);
        let mut args = vec![
            "synth",
            "--out",
            out.to_str().unwrap(),
            "--seconds",
            "20",
            "--size",
            "320x240",
            "--objects",
            "3",
            "--seed",
            "21",
            "--water",
            water,
            "-q",
        ];
        if overlay {
            args.push("--overlay");
        }
        let (code, _, err) = lab(&args);
        assert_eq!(code, 0, "{err}");
        out.join("video.mp4")
    };
    let (clear, turbid) = (clip("clear", "II", false), clip("turbid", "5C", true));
    let list = dir.path().join("list.txt");
    std::fs::write(&list, format!("file '{}'\nfile '{}'\n", clear.display(), turbid.display())).unwrap();
    let both = dir.path().join("both.mp4");
    let ok = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-f", "concat", "-safe", "0", "-i"])
        .arg(&list)
        .args(["-c", "copy"])
        .arg(&both)
        .status()
        .unwrap()
        .success();
    assert!(ok, "ffmpeg concatenates the two dives");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let review = |video: &std::path::Path, out: &str, stretch: &str| -> serde_json::Value {
        let out = dir.path().join(out);
        let (code, stdout, err) =
            run(&[video.to_str().unwrap(), "--out", out.to_str().unwrap(), "--model", model, "--no-knowledge", "--stretch", stretch, "-q"]);
        assert_eq!(code, 0, "{err}");
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("review.json")).unwrap()).unwrap();
        let input = v["inputs"][0].clone();
        if input["stretches"].as_array().is_some_and(|s| !s.is_empty()) {
            assert!(stdout.contains("stretches of about"), "{stdout}");
        }
        input
    };
    let alone: Vec<serde_json::Value> = [(&clear, "r-clear"), (&turbid, "r-turbid")].iter().map(|(v, o)| review(v, o, "20")).collect();
    let whole = review(&both, "r-whole", "1000");
    let split = review(&both, "r-split", "20");
    assert!(whole["stretches"].as_array().unwrap().is_empty());
    let stretches = split["stretches"].as_array().unwrap();
    assert_eq!(stretches.len(), 2, "{split}");
    // The overlay is excluded in the turbid stretch only, as in that dive alone; the whole
    // file's conditions (from frames of both) do not exclude it.
    assert_eq!(stretches[0]["overlay_excluded"].as_f64().unwrap(), 0.0);
    assert!(stretches[1]["overlay_excluded"].as_f64().unwrap() > 0.0, "{stretches:?}");
    assert!(alone[1]["overlay_excluded"].as_f64().unwrap() > 0.0);
    for (s, a) in stretches.iter().zip(&alone) {
        let (t, ta) = (s["threshold"].as_f64().unwrap(), a["threshold"].as_f64().unwrap());
        assert!((t - ta).abs() <= 0.05 * ta, "stretch threshold {t} against the dive alone {ta}");
    }
    // The first stretch's conditions are learnt before the pass in place of the whole file's
    // (which it replaced at once when both were learnt): the summary reports the ones used.
    assert_eq!(split["threshold"].as_f64().unwrap(), stretches[0]["threshold"].as_f64().unwrap(), "{split}");
    assert_eq!(split["overlay_excluded"].as_f64().unwrap(), stretches[0]["overlay_excluded"].as_f64().unwrap());
    // Each stretch's health: its own frames, flags and specks, in review.json and as a row of
    // the report's health table.
    let analysed: u64 = stretches.iter().map(|s| s["analysed"].as_u64().unwrap()).sum();
    assert_eq!(analysed, split["frames_analysed"].as_u64().unwrap(), "{stretches:?}");
    let flagged: u64 = stretches.iter().map(|s| s["flagged"].as_u64().unwrap()).sum();
    assert_eq!(flagged, split["frames_anomalous"].as_u64().unwrap());
    assert!(stretches.iter().all(|s| s["particles"]["specks_per_frame"].is_number() && s["above_threshold"].as_f64().unwrap() > 0.0));
    // Every analysed frame reaches frames.csv once, in order, and each with its own stretch's
    // conditions: a batch is scored while the one before it is tracked, and the batches before
    // a stretch are scored and taken before its conditions are learnt (a flagged frame has
    // pixels above its threshold, so a score above it).
    let rows = common::csv_records(&std::fs::read_to_string(dir.path().join("r-split/frames.csv")).unwrap());
    assert_eq!(rows.len() as u64, split["frames_analysed"].as_u64().unwrap());
    let index = |r: &std::collections::HashMap<String, String>| r["frame_index"].parse::<u64>().unwrap();
    assert!(rows.windows(2).all(|w| index(&w[0]) < index(&w[1])), "frames.csv in frame order");
    for r in rows.iter().filter(|r| r["anomalous"] == "1") {
        let t = r["time_s"].parse::<f64>().unwrap();
        let s = stretches.iter().rev().find(|s| s["from_s"].as_f64().unwrap() <= t + 1e-6).expect("a stretch");
        let (score, threshold) = (r["score"].parse::<f64>().unwrap(), s["threshold"].as_f64().unwrap());
        assert!(score > threshold - 0.01, "a frame at {t} s flagged with score {score}, its stretch's threshold {threshold}");
    }
    let page = std::fs::read_to_string(dir.path().join("r-split/index.html")).unwrap();
    let health = &page[page.find("Detector health").expect("a health table")..];
    let health = &health[..health.find("</table>").unwrap()];
    for span in ["00:00:00 – 00:00:20", "00:00:20 – 00:00:40"] {
        assert!(health.contains(&format!("<tr><td>{span}</td>")), "{health}");
    }
    let tw = whole["threshold"].as_f64().unwrap();
    let clear_t = alone[0]["threshold"].as_f64().unwrap();
    assert!(tw > 1.2 * clear_t, "the whole file's one threshold {tw} is not the clear dive's {clear_t}");
    // And the objects: as many as in the two dives alone (one may be lost or joined at the
    // cut).
    let objects = |v: &serde_json::Value| v["objects"].as_u64().unwrap();
    let apart = objects(&alone[0]) + objects(&alone[1]);
    assert!(objects(&split) + 1 >= apart, "{} objects in stretches, {apart} in the dives alone", objects(&split));
    // The whole file's one set of conditions leaves the turbid dive's overlay in: its text
    // lines are detected frame after frame (when written, its one threshold, 83 against 20
    // and 24, missed most objects instead; since the per-cell estimate of the normal level
    // the threshold stays low and the text is what it finds), and in stretches they are not.
    let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("turbid/truth.json")).unwrap()).unwrap();
    let regions: Vec<Vec<f64>> = serde_json::from_value(truth["overlay_regions"].clone()).unwrap();
    let on_overlay = |out: &str| {
        let rows = common::csv_records(&std::fs::read_to_string(dir.path().join(out).join("detections.csv")).unwrap());
        rows.iter()
            .filter(|r| {
                let v = |name: &str| r[name].parse::<f64>().unwrap();
                v("time_s") >= 20.0 && regions.iter().any(|g| v("x0") < g[2] && g[0] < v("x1") && v("y0") < g[3] && g[1] < v("y1"))
            })
            .count()
    };
    let (whole_text, split_text) = (on_overlay("r-whole"), on_overlay("r-split"));
    assert!(
        whole_text >= 100 && split_text * 10 < whole_text,
        "detections on the overlay: {whole_text} with one set of conditions, {split_text} in stretches"
    );
}

#[test]
fn eval_objects_counts_only_objects_that_show_when_asked() {
    let (clip, _) = common::synth_clip(6.0, 41, 4, (160, 128), true);
    let dir = clip.path().to_str().unwrap();
    let json = clip.path().join("objects.json");
    let trackable = |min: &str| {
        let (code, out, err) =
            lab(&["eval-objects", "--truth", dir, "--truth-boxes", "--min-contrast", min, "--json", json.to_str().unwrap(), "-q"]);
        assert_eq!(code, 0, "{out}{err}");
        let dives: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let s = &dives[0]["scores"];
        (s["trackable_objects"].as_u64().unwrap(), s["false_tracks"].as_u64().unwrap())
    };
    let (all, false_tracks) = trackable("0");
    assert!(all > 0 && false_tracks == 0, "{all} {false_tracks}");
    let (code, out, _) = lab(&["eval-objects", "--truth", dir, "--truth-boxes", "--json", json.to_str().unwrap(), "-q"]);
    assert_eq!(code, 0);
    assert!(out.contains(&format!("{all:>7}")), "the same objects without --min-contrast: {out}");
    // No object changes its pixels by 256 on average: none to find, and the tracks on them
    // are not false ones.
    assert_eq!(trackable("256"), (0, 0));
    let (code, _, err) = lab(&["eval-objects", "--truth", dir, "--truth-boxes", "--min-contrast=-2"]);
    assert_eq!(code, 1);
    assert!(err.contains("--min-contrast"), "{err}");
}

#[test]
fn a_series_on_objects_that_show_keeps_their_crops_from_frames_where_they_show() {
    use vip_review::lab::knowledge_eval::truth_objects;
    let (clip, _) = common::synth_clip(6.0, 43, 4, (160, 128), false);
    let dirs = vec![clip.path().to_path_buf()];
    let all = truth_objects(&dirs, 5.0, 20, None).unwrap();
    let shown = truth_objects(&dirs, 5.0, 20, Some(0.0)).unwrap();
    assert!(!all[0].is_empty());
    // Contrast 0: every crop of every object with two of them, in the same order.
    let with_two: Vec<(&String, usize)> = all[0].iter().filter(|(_, t)| t.crops.len() >= 2).map(|(c, t)| (c, t.crops.len())).collect();
    assert_eq!(shown[0].iter().map(|(c, t)| (c, t.crops.len())).collect::<Vec<_>>(), with_two);
    // A contrast no object has: no object left.
    assert!(truth_objects(&dirs, 5.0, 20, Some(256.0)).unwrap()[0].is_empty());
    // Some middle level keeps fewer crops, never more.
    let some = truth_objects(&dirs, 5.0, 20, Some(10.0)).unwrap();
    let crops = |d: &Vec<Vec<(String, vip_review::track::Track)>>| d[0].iter().map(|(_, t)| t.crops.len()).sum::<usize>();
    assert!(crops(&some) <= crops(&shown));
}

/// Same input, same binary, same report, whatever the machine's load (issue 25): the default
/// review fits the shipped detector to the footage for a number of steps chosen from the
/// footage, not for a time budget (with the budget, a busy machine trained fewer steps and the
/// detections differed). One run here competes with busy threads for the cores.
#[test]
fn the_default_review_gives_the_same_report_on_a_busy_machine() {
    let dir = tempfile::tempdir().unwrap();
    let video = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4");
    let review = |name: &str| {
        let report = dir.path().join(name);
        let (code, out, err) = run(&[video, "--out", report.to_str().unwrap(), "--no-knowledge", "-q"]);
        assert_eq!(code, 0, "{out}{err}");
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
        let fit = &summary["inputs"][0]["fit"];
        assert!(fit["steps"].as_u64().unwrap() >= 1 && fit["planned_steps"].as_u64().unwrap() >= fit["steps"].as_u64().unwrap(), "{fit}");
        report
    };
    let quiet = review("quiet");
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let burners: Vec<_> = (0..2)
        .map(|i| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = i as u64 + 1;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    for _ in 0..100_000 {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    }
                }
                x
            })
        })
        .collect();
    let busy = review("busy");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for b in burners {
        b.join().unwrap();
    }
    for f in ["frames.csv", "detections.csv", "tracks.csv", "objects.csv"] {
        let (a, b) = (std::fs::read_to_string(quiet.join(f)).unwrap(), std::fs::read_to_string(busy.join(f)).unwrap());
        assert!(a.lines().count() > 1, "{f} is empty");
        assert!(a == b, "{f} differs between a quiet and a busy machine");
    }
}

/// `--with-bank` (issue 25): the fitted autoencoder's difference with the memory bank's
/// distances added. The review says so, the bank changes what is flagged, and the same input gives the same report again.
#[test]
fn a_review_with_the_memory_bank_says_so_and_gives_the_same_report_twice() {
    let dir = tempfile::tempdir().unwrap();
    let video = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4");
    let review = |name: &str, extra: &[&str]| {
        let report = dir.path().join(name);
        let mut a = vec![video, "--out", report.to_str().unwrap(), "--no-knowledge", "-q"];
        a.extend_from_slice(extra);
        let (code, out, err) = run(&a);
        assert_eq!(code, 0, "{out}{err}");
        report
    };
    let plain = review("plain", &[]);
    let bank = review("bank", &["--with-bank"]);
    let again = review("again", &["--with-bank"]);
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(bank.join("review.json")).unwrap()).unwrap();
    assert!(summary["detector"].as_str().unwrap().contains("memory bank"), "{}", summary["detector"]);
    for f in ["frames.csv", "detections.csv", "tracks.csv", "objects.csv"] {
        let (a, b) = (std::fs::read_to_string(bank.join(f)).unwrap(), std::fs::read_to_string(again.join(f)).unwrap());
        assert!(a.lines().count() > 1, "{f} is empty");
        assert!(a == b, "{f} differs between two reviews with the bank");
    }
    assert_ne!(
        std::fs::read_to_string(plain.join("frames.csv")).unwrap(),
        std::fs::read_to_string(bank.join("frames.csv")).unwrap(),
        "the bank changes the frames' scores"
    );
    let (code, _, err) = run(&[video, "--out", dir.path().join("x").to_str().unwrap(), "--with-bank", "--no-detector"]);
    assert_eq!(code, 2, "{err}");
}

/// The lab's bank options say what they need instead of being ignored: the bank is learnt from
/// each video by the fit, and the threshold factors scale each video's own threshold.
#[test]
fn eval_detector_refuses_bank_options_it_would_ignore() {
    let truth = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001");
    let (code, _, err) = lab(&["eval-detector", "--model", "models/default.safetensors", "--truth", truth, "--normal", "fused"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--normal bank|fused"), "{err}");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let dir = tempfile::tempdir().unwrap();
    let swept = dir.path().join("swept.safetensors");
    let mut det = vip_review::novelty::infer::Detector::load(std::path::Path::new(model)).unwrap();
    det.settings.threshold_rule = vip_review::novelty::infer::ThresholdOrigin::DiceSweep;
    det.save(&swept, true).unwrap();
    let (code, _, err) = lab(&["eval-detector", "--model", swept.to_str().unwrap(), "--truth", truth, "--threshold-scales", "2"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--threshold-scales"), "{err}");
}

/// A short readable input — five stills, too few to fit the detector on — is reviewed with the
/// shipped weights as they are and says so (issue 26, item 8: it was refused, "cannot fit the
/// detector: 5 frames to fit on", nothing analysed).
#[test]
fn an_input_too_short_to_fit_on_is_reviewed_with_the_shipped_weights_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip");
    let (code, _, err) =
        lab(&["synth", "--out", clip.to_str().unwrap(), "--seconds", "1", "--size", "160x128", "--objects", "1", "--seed", "8", "-q"]);
    assert_eq!(code, 0, "{err}");
    let stills = dir.path().join("stills");
    std::fs::create_dir(&stills).unwrap();
    let mut source = vip_review::ingest::open(&clip.join("video.mp4"), &vip_review::ingest::IngestOptions::default()).unwrap();
    for k in 0..5 {
        let f = source.next_frame().unwrap().unwrap();
        image::RgbImage::from_raw(f.width, f.height, f.rgb).unwrap().save(stills.join(format!("p{k}.png"))).unwrap();
    }
    let report = dir.path().join("report");
    let (code, out, err) = run(&[stills.to_str().unwrap(), "--out", report.to_str().unwrap(), "--no-knowledge", "-q"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(err.contains("only 5 frames to fit the detector on"), "{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let input = &summary["inputs"][0];
    assert_eq!(input["frames_analysed"], 5);
    assert!(input["error"].is_null() && input["fit"].is_null(), "{input}");
    assert_eq!(input["not_fitted"], 5);
    assert_eq!(input["threshold_rule"], "percentile", "the input's own threshold");
    assert!(std::fs::read_to_string(report.join("index.html")).unwrap().contains("not fitted to this footage"));
}

/// Issue 26 item 1: a file name that is not UTF-8, or that FFmpeg would read as a protocol
/// (`concat:`), reaches FFmpeg as the file it names — reviewed, not a panic inside ffmpeg-next's
/// `format::input`, and the inputs after it are reviewed too.
#[test]
fn a_file_name_that_is_not_utf8_or_looks_like_a_protocol_is_reviewed_as_a_file() {
    use std::ffi::OsStr;
    use std::os::unix::ffi::OsStrExt;
    let (dir, _) = common::synth_clip(1.0, 1, 1, (96, 64), false);
    let clip = dir.path().to_path_buf();
    // Three videos of different content (one content is reviewed once, whatever its names).
    let (a, _) = common::synth_clip(1.0, 2, 1, (96, 64), false);
    let (b, _) = common::synth_clip(1.0, 3, 1, (96, 64), false);
    let odd = dir.path().join(OsStr::from_bytes(b"bad-\xff\xfe.mp4"));
    std::fs::copy(a.path().join("video.mp4"), &odd).unwrap();
    let proto = dir.path().join("concat:x.mp4");
    std::fs::copy(b.path().join("video.mp4"), &proto).unwrap();
    let report = dir.path().join("report");
    let data = tempfile::tempdir().unwrap();
    let out = Command::new(common::bin())
        .arg(&odd)
        .arg(&proto)
        .arg(clip.join("video.mp4"))
        .args(["--out".as_ref(), report.as_os_str(), "--every".as_ref(), "1".as_ref(), "-q".as_ref()] as [&OsStr; 5])
        .env("XDG_DATA_HOME", data.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let inputs = summary["inputs"].as_array().unwrap();
    assert_eq!(inputs.len(), 3, "{summary}");
    for i in inputs {
        assert_eq!(i["frames_analysed"], 25, "{i}");
        assert!(i["error"].is_null(), "{i}");
    }
    assert!(inputs[0]["path"].as_str().unwrap().contains("bad-"), "the odd name is kept, lossily: {}", inputs[0]["path"]);
}

/// Issue 26 item 3: a second run into a report folder another run is writing fails at once,
/// naming the other run's pid, instead of mixing its files with the first's; once the first
/// ends (however it ends: the lock is the system's), the folder is free again.
#[test]
fn a_second_run_into_a_report_folder_in_use_fails_at_once_naming_the_other_run() {
    let (dir, _) = common::synth_clip(1.0, 1, 1, (96, 64), false);
    let clip = dir.path().to_path_buf();
    let report = dir.path().join("report");
    std::fs::create_dir_all(&report).unwrap();
    let video = clip.join("video.mp4");
    let review = || run(&[video.to_str().unwrap(), "--out", report.to_str().unwrap(), "--every", "1", "-q"]);
    // This test process stands for the first run.
    let held = vip_review::files::FolderLock::acquire(&report).unwrap();
    let (code, _, err) = review();
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("another vip-review run") && err.contains(&format!("pid {}", std::process::id())), "{err}");
    assert!(!report.join("review.json").exists() && !report.join("frames.csv").exists(), "nothing written by the refused run");
    drop(held);
    let (code, _, err) = review();
    assert_eq!(code, 0, "{err}");
    let held = vip_review::files::FolderLock::acquire(&report).unwrap();
    let (code, _, err) = run(&["render", report.to_str().unwrap()]);
    assert_eq!(code, 1, "render waits its turn too: {err}");
    drop(held);
    let (code, _, err) = run(&["render", report.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
}

/// Issue 26 item 5: symlinks planted in a report folder (to someone else's files and folder)
/// are replaced, never written through: the victims keep their bytes, the report its own files.
#[test]
fn symlinks_in_the_report_folder_are_replaced_never_written_through() {
    use std::os::unix::fs::symlink;
    let (dir, _) = common::synth_clip(4.0, 1, 2, (160, 128), false);
    let clip = dir.path().to_path_buf();
    let victim = dir.path().join("victim");
    std::fs::create_dir_all(victim.join("folder")).unwrap();
    let report = dir.path().join("report");
    std::fs::create_dir_all(&report).unwrap();
    let names = ["frames.csv", "detections.csv", "tracks.csv", "review.json", "objects.csv", "index.html", "report.sqlite"];
    for n in names {
        std::fs::write(victim.join(n), b"precious").unwrap();
        symlink(victim.join(n), report.join(n)).unwrap();
    }
    symlink(victim.join("folder"), report.join("objects")).unwrap();
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let (code, _, err) = run(&[
        clip.join("video.mp4").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--every",
        "1",
        "--model",
        model,
        "--no-knowledge",
        "-q",
    ]);
    assert_eq!(code, 0, "{err}");
    for n in names {
        assert_eq!(std::fs::read(victim.join(n)).unwrap(), b"precious", "{n} written through its link");
        let m = std::fs::symlink_metadata(report.join(n)).unwrap();
        assert!(m.is_file(), "{n} is the report's own file now");
    }
    assert_eq!(std::fs::read_dir(victim.join("folder")).unwrap().count(), 0, "nothing written into the linked folder");
    assert!(std::fs::symlink_metadata(report.join("objects")).unwrap().is_dir());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    assert!(summary["inputs"][0]["objects"].as_u64().unwrap() > 0, "objects written, into the report's own objects/: {summary}");
}

/// Issue 26 item 12: bad settings exit 1 however they are written, a thousandfold thread count
/// is refused instead of exhausting memory, text from input files reaches the terminal with its
/// control characters escaped, and an OS error is printed once.
#[test]
fn messages_are_safe_for_a_terminal_and_bad_settings_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let video = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4");
    let out = dir.path().join("r");
    let o = out.to_str().unwrap();
    for args in [&["--threads", "100000"][..], &["--fps", "-1"], &["--fps=-1"], &["--stretch", "-5"]] {
        let (code, _, err) = run(&[&[video, "--out", o, "-q"][..], args].concat());
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.starts_with("error: --"), "{args:?}: {err}");
    }
    let nav = dir.path().join("nav.csv");
    std::fs::write(&nav, "time_s,lat,lon,depth\n0,\u{1b}[31mred,1,2\n").unwrap();
    let (code, _, err) = run(&[video, "--out", o, "--nav", nav.to_str().unwrap(), "-q"]);
    assert_eq!(code, 1, "{err}");
    assert!(!err.contains('\u{1b}') && err.contains("\\u{1b}[31mred"), "escaped, not sent to the terminal: {err:?}");
    let junk = dir.path().join("junk.csv");
    std::fs::write(&junk, format!("time_s,lat,lon,depth\n0,{},1,2\n", "x".repeat(50_000))).unwrap();
    let (code, _, err) = run(&[video, "--out", o, "--nav", junk.to_str().unwrap(), "-q"]);
    assert_eq!(code, 1);
    assert!(err.len() < 3000 && err.contains("more characters)"), "long junk cut: {} bytes", err.len());
    let busy = dir.path().join("busy");
    std::fs::create_dir_all(busy.join("objects.csv").join("x")).unwrap();
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let (code, _, err) = run(&[video, "--out", busy.to_str().unwrap(), "--model", model, "--no-knowledge", "-q"]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(err.matches("os error 21").count(), 1, "the OS error once: {err}");
}

/// Issue 26 item 10: frame sizes that would need gigabytes are refused with the figure — asked
/// for (`--size 4096x4096`, which peaked at 4.4 GB) or an input's own (a 4000×2200 still) —
/// the input named, instead of running out of memory.
#[test]
fn frames_too_large_for_memory_are_refused_with_the_figure() {
    let dir = tempfile::tempdir().unwrap();
    let video = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4");
    let out = dir.path().join("r");
    let (code, _, err) = run(&[video, "--out", out.to_str().unwrap(), "--size", "4096x4096", "-q"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("16.8 million pixels") && err.contains("GB"), "{err}");
    let stills = dir.path().join("stills");
    std::fs::create_dir_all(&stills).unwrap();
    image::RgbImage::new(4000, 2200).save(stills.join("big-000.png")).unwrap();
    let (code, _, err) = run(&[stills.to_str().unwrap(), "--out", out.to_str().unwrap(), "--no-knowledge", "-q"]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("stills") && err.contains("8.8 million pixels") && err.contains("--size"), "{err}");
}

/// Issue 27 item 1 (its first part): a folder of inspection videos stands for its videos at any
/// depth, in natural order (dive2 before dive10), hidden folders and images beside them left out
/// and said so; a manifest stands for the videos it lists; a file named twice is reviewed once.
#[test]
fn a_folder_of_videos_and_a_manifest_are_reviewed_video_by_video() {
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    // Videos of different content (one content is reviewed once, whatever its paths).
    let place = |rel: &str, seed: u64| common::synth_video_at(&archive.join(rel), 1.0, seed, 1, (96, 64));
    let dive10 = place("2019/dive10/video.mp4", 21);
    let dive2 = place("2019/dive2/video.mp4", 22);
    let d2020 = place("2020/a.MP4", 23);
    place(".cache/old.mp4", 24);
    std::fs::create_dir_all(archive.join("2020/grabs")).unwrap();
    image::RgbImage::new(8, 8).save(archive.join("2020/grabs/g1.png")).unwrap();
    let report = dir.path().join("report");
    let (code, out, err) = run(&[
        archive.to_str().unwrap(),
        dive2.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--every",
        "5",
        "--no-knowledge",
        "-q",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let paths: Vec<&str> = summary["inputs"].as_array().unwrap().iter().map(|i| i["path"].as_str().unwrap()).collect();
    assert_eq!(paths, [dive2.to_str().unwrap(), dive10.to_str().unwrap(), d2020.to_str().unwrap()]);
    assert!(summary["inputs"].as_array().unwrap().iter().all(|i| i["frames_analysed"] == 5 && i["error"].is_null()), "{summary}");
    assert!(err.contains("1 images in 1 folders") && err.contains("grabs"), "{err}");
    assert!(err.contains("1 hidden") && err.contains("reviewed once"), "{err}");

    // A manifest, relative to its own folder; an image list stays an image list.
    let manifest = archive.join("survey.txt");
    std::fs::write(&manifest, "# 2019 survey\n2020/a.MP4\n2019/dive10/video.mp4\n").unwrap();
    let (code, out, err) =
        run(&[manifest.to_str().unwrap(), "--out", report.to_str().unwrap(), "--every", "5", "--no-knowledge", "-q", "--force"]);
    assert_eq!(code, 0, "{out}{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let paths: Vec<String> = summary["inputs"].as_array().unwrap().iter().map(|i| i["path"].as_str().unwrap().to_string()).collect();
    assert_eq!(paths, [archive.join("2020/a.MP4").display().to_string(), archive.join("2019/dive10/video.mp4").display().to_string()]);
}

/// Issue 27 item 1: a run over an archive already in the report skips each video done with the
/// same settings (known by its content, whatever its path), reviews what changed, what failed
/// (keeping the earlier error) and, with other settings or `--force`, everything again — each
/// new result replacing the old, never beside it.
#[test]
fn a_re_run_skips_what_is_done_and_reviews_what_changed_failed_or_has_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    let place = |rel: &str, seed: u64| common::synth_video_at(&archive.join(rel), 1.0, seed, 1, (96, 64));
    let dive1 = place("a/dive1.mp4", 31);
    let dive2 = place("a/dive2.mp4", 32);
    let broken = archive.join("b/broken.mp4");
    std::fs::create_dir_all(broken.parent().unwrap()).unwrap();
    common::truncate_copy(&dive1, &broken, 0.2);
    let report = dir.path().join("report");
    let review = |inputs: &[&std::path::Path], more: &[&str]| {
        let mut args: Vec<&str> = inputs.iter().map(|p| p.to_str().unwrap()).collect();
        args.extend(["--out", report.to_str().unwrap(), "--no-knowledge"]);
        if !more.contains(&"--every") {
            args.extend(["--every", "5"]);
        }
        args.extend_from_slice(more);
        run(&args)
    };
    let videos = || vip_review::store::ReportStore::open(&report.join("report.sqlite")).unwrap().videos().unwrap();
    let (code, out, err) = review(&[&archive], &["-q"]);
    assert_eq!(code, 3, "the broken video is named: {out}{err}");
    assert!(err.contains("broken.mp4"), "{err}");
    let first = videos();
    assert_eq!(first.iter().map(|v| v.status.as_str()).collect::<Vec<_>>(), ["done", "done", "failed"], "{first:?}");
    // Again: the two done are skipped, the broken one tried again, its first error kept.
    let (code, out, err) = review(&[&archive], &["-q"]);
    assert_eq!(code, 3, "{out}{err}");
    assert!(out.contains("2 of 3 inputs already reviewed with these settings, skipped"), "{out}");
    let second = videos();
    assert_eq!(second.len(), 3, "{second:?}");
    assert_eq!(second[..2], first[..2], "the done videos are untouched");
    let retried = &second[2];
    assert!(retried.status == "failed" && retried.attempts == 2, "{retried:?}");
    assert_eq!(retried.earlier_errors, first[2].error, "the first attempt's error is kept");
    // The same content under another path: skipped, and said where it was reviewed.
    let copy = archive.join("c/copy.mp4");
    std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
    std::fs::copy(&dive1, &copy).unwrap();
    let (code, out, err) = review(&[&copy], &[]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("1 of 1 inputs already reviewed") && err.contains(dive1.to_str().unwrap()), "{out}{err}");
    // A video whose file changed is reviewed again; the others are not.
    std::fs::remove_file(&dive2).unwrap();
    let (other, _) = common::synth_clip(1.0, 33, 1, (96, 64), false);
    std::fs::copy(other.path().join("video.mp4"), &dive2).unwrap();
    std::fs::remove_file(&broken).unwrap();
    let (code, out, err) = review(&[&dive1, &dive2, &copy], &["-q"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("1 of 3 inputs already reviewed"), "{out}");
    assert!(err.contains("the same content as"), "the copy named beside its original: {err}");
    let third = videos();
    assert_eq!(third.len(), 3, "dive1, the new dive2, and the broken one's record: {third:?}");
    assert_eq!(third[0], first[0]);
    assert!(third.iter().any(|v| v.path == dive2.display().to_string() && v.id != first[1].id), "{third:?}");
    // Other settings, or --force: reviewed again, each result replacing its earlier one.
    for more in [&["-q", "--every", "4"][..], &["-q", "--every", "4", "--force"][..]] {
        let before = videos();
        let (code, out, err) = review(&[&dive1, &dive2], more);
        assert_eq!(code, 0, "{out}{err}");
        assert!(!out.contains("already reviewed"), "{more:?}: {out}");
        let after = videos();
        assert_eq!(after.len(), before.len(), "{more:?}: one result a video: {after:?}");
        assert!(after.iter().filter(|v| v.status == "done").all(|v| !before.iter().any(|b| b.id == v.id)), "{more:?}: new results");
    }
}

/// Issue 27 item 1: `--jobs N` reviews N inputs at once and gives the report one job gives —
/// the same frames, boxes, tracks and objects, judged against the class library in input
/// order (each run with a library of its own, new at the start) — and `--jobs 0` is refused.
#[test]
fn several_jobs_give_the_report_of_one() {
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    for (k, seed) in [(1, 51u64), (2, 52), (3, 53)] {
        common::synth_video_at(&archive.join(format!("dive{k}.mp4")), 2.0, seed, 2, (160, 128));
    }
    let review = |name: &str, jobs: &str| {
        let report = dir.path().join(name);
        let library = dir.path().join(format!("{name}.sqlite"));
        let (code, out, err) = run(&[
            archive.to_str().unwrap(),
            "--out",
            report.to_str().unwrap(),
            "--knowledge",
            library.to_str().unwrap(),
            "--jobs",
            jobs,
            "-q",
        ]);
        assert_eq!(code, 0, "{out}{err}");
        report
    };
    let (one, three) = (review("one", "1"), review("three", "3"));
    for f in ["frames.csv", "detections.csv", "tracks.csv", "objects.csv"] {
        let (a, b) = (std::fs::read_to_string(one.join(f)).unwrap(), std::fs::read_to_string(three.join(f)).unwrap());
        assert!(a.lines().count() > 1, "{f} has rows");
        assert_eq!(a, b, "{f}");
    }
    let (code, _, err) = run(&[archive.to_str().unwrap(), "--out", dir.path().join("zero").to_str().unwrap(), "--jobs", "0"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--jobs must be at least 1"), "{err}");
}
