//! The `vip-lab` command line: synthetic footage, training and evaluations on synth's ground
//! truth. Exit codes: 0 success, 1 failure, 2 usage error (clap).

mod args;
#[path = "../shared/mod.rs"]
mod shared;

use std::process::ExitCode;

use anyhow::{bail, Context, Result};

use args::*;
use vip_review::ingest::Sampling;
use vip_review::novelty::infer::{DetectorTuning, TermChoice, ThresholdOrigin};
use vip_review::progress::Progress;
use vip_review::review::DetectorChoice;
use vip_review::synth::objects::{class_index, CLASSES};
use vip_review::synth::water::WaterType;
use vip_review::synth::{self, SynthConfig};
use vip_review::timefmt::parse_iso8601;

fn main() -> ExitCode {
    shared::start(run)
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Synth(args) => run_synth(args, cli.quiet),
        Command::TrainDetector(args) => run_train(args, cli.quiet),
        Command::EvalDetector(args) => run_eval(args, cli.quiet),
        Command::EvalObjects(args) => run_eval_objects(args, cli.quiet),
        Command::EvalClassifier(args) => run_eval_classifier(args),
        Command::TrainStopRule(args) => run_train_stop(args),
        Command::EvalStopRule(args) => run_eval_stop(args),
        Command::EvalKnowledge(args) => run_eval_knowledge(args),
    }
}

fn run_train(args: TrainArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::novelty::{
        collect_images,
        infer::{Detector, DetectorSettings},
        mask::MaskParams,
        model::{load_model, AeConfig},
        train,
    };
    let mut config = AeConfig::preset(&args.model).map_err(anyhow::Error::msg).context("--model")?;
    config.inpaint = args.inpaint;
    config.validate().map_err(anyhow::Error::msg).context("--inpaint")?;
    let loss = args.loss;
    if !(args.sample_fps > 0.0) {
        bail!("--sample-fps must be positive");
    }
    let device = candle_core::Device::Cpu;
    let init = match &args.init {
        Some(p) => Some(load_model(p, &device)?),
        None => None,
    };
    let config = match (&args.critic, &init) {
        (Some(_), Some(_)) if args.inpaint.is_some() => bail!("--critic trains behind the autoencoder of --init as it is: no --inpaint"),
        (Some(_), Some(init)) => init.config.clone(),
        (Some(_), None) => bail!("--critic trains behind an autoencoder: give it with --init"),
        _ => config,
    };
    let collecting = Progress::new(None, "frames", "frames", quiet);
    let images = collect_images(&args.normal, config.width, config.height, Sampling::Fps(args.sample_fps), &collecting)?;
    collecting.finish();
    if let Some(filters) = &args.critic {
        let init = init.expect("checked above");
        return run_train_critic(&args, filters, init, &images, quiet);
    }
    eprintln!("training {} on {} frames from {} inputs", config.describe(), images.len(), args.normal.len());
    let tc = train::TrainConfig {
        loss,
        lr: args.lr,
        batch: args.batch.max(1),
        max_epochs: args.epochs,
        patience: args.patience,
        min_delta: args.min_delta,
        trim: args.trim,
        budget: args.budget_minutes.map(|m| std::time::Duration::from_secs_f64(m * 60.0)),
        seed: args.seed,
        ..train::TrainConfig::default()
    };
    let progress = Progress::new(Some(1), "train", "steps", quiet);
    let (tensors, report) = train::train(&config, &images, init.as_ref(), &tc, &device, &progress)?;
    progress.finish();
    let settings =
        DetectorSettings { mask: MaskParams { threshold: args.threshold, ..MaskParams::default() }, ..DetectorSettings::default() };
    let det = Detector::from_tensors(config, tensors, settings)?;
    det.save(&args.out, false)?;
    let report_path = args.out.with_extension("train.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?).with_context(|| format!("{}", report_path.display()))?;
    println!(
        "{}: {} epochs ({}), {} steps in {:.0} s; best validation loss {:.5} at epoch {}; report {}",
        args.out.display(),
        report.epochs,
        report.stopped_by,
        report.steps,
        report.seconds,
        report.best_val_loss,
        report.best_epoch,
        report_path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `train-detector --critic`: the learned difference behind a frozen autoencoder.
fn run_train_critic(
    args: &TrainArgs,
    filters: &str,
    init: vip_review::novelty::model::ModelFile,
    images: &[vip_review::novelty::TrainImage],
    quiet: bool,
) -> Result<ExitCode> {
    use vip_review::novelty::{
        fast::FastAe,
        infer::{Detector, DetectorSettings},
        learned_difference::{train_critic, CriticConfig, CriticTrainConfig, CRITIC_PREFIX},
        mask::MaskParams,
    };
    let filters: Vec<usize> = filters
        .split(',')
        .map(|f| f.trim().parse())
        .collect::<Result<_, _>>()
        .context("--critic: filters are numbers separated by commas")?;
    if filters.is_empty() || filters.contains(&0) {
        bail!("--critic: filters must be positive");
    }
    let cc = CriticConfig { filters };
    cc.check_size(init.config.width, init.config.height).map_err(anyhow::Error::msg).context("--critic")?;
    let device = candle_core::Device::Cpu;
    let fast = FastAe::new(&init.config, &init.tensors)?;
    let tc = CriticTrainConfig {
        lr: args.lr,
        batch: args.batch.max(1),
        budget: std::time::Duration::from_secs_f64(args.budget_minutes.unwrap_or(10.0) * 60.0),
        seed: args.seed,
        augment: !args.no_augment,
        trim: args.critic_trim,
        ..CriticTrainConfig::default()
    };
    eprintln!("training a critic {:?} behind {} on {} frames", cc.filters, init.config.describe(), images.len());
    let progress = Progress::new(None, "train", "steps", quiet);
    let prior = init.critic.as_ref().filter(|c| **c == cc).map(|_| &init.tensors);
    let (tensors, report) = train_critic(&fast, &cc, images, prior, &tc, &device, &progress)?;
    progress.finish();
    let mut all: std::collections::HashMap<String, candle_core::Tensor> =
        init.tensors.iter().filter(|(k, _)| !k.starts_with(CRITIC_PREFIX)).map(|(k, v)| (k.clone(), v.clone())).collect();
    all.extend(tensors);
    // The critic's map is a probability × 100: half is its own boundary, no baseline to remove.
    let settings = DetectorSettings {
        mask: MaskParams { threshold: 50.0, ..MaskParams::default() },
        smooth: 0,
        baseline: false,
        threshold_rule: ThresholdOrigin::Critic,
        ..DetectorSettings::default()
    };
    let file = vip_review::novelty::model::ModelFile {
        config: init.config.clone(),
        detector: Some(serde_json::to_string(&settings)?),
        critic: Some(cc),
        tensors: all,
    };
    vip_review::novelty::model::save_model(&args.out, &file, false)?;
    Detector::load(&args.out)?; // the file written loads as any model file does
    let report_path = args.out.with_extension("train.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?).with_context(|| format!("{}", report_path.display()))?;
    println!(
        "{}: critic trained {} steps in {:.0} s; loss by tenths {:?}; held-out blob Dice {:.3}; report {}",
        args.out.display(),
        report.steps,
        report.seconds,
        report.loss.iter().map(|l| (l * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
        report.held_out_dice,
        report_path.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_eval(args: EvalArgs, quiet: bool) -> Result<ExitCode> {
    if args.normal.fusion().is_some() && (args.model.is_some() || (!args.self_fit && args.voc.is_none())) {
        bail!("--normal bank|fused is learnt from each video by the fit: it needs --self-fit or --voc, and no --model");
    }
    if let Some(k) = args.threshold_scales.iter().find(|k| !(**k > 0.0)) {
        bail!("--threshold-scales: each factor must be above 0, not {k}");
    }
    if let Some(dir) = &args.voc {
        return run_eval_voc(dir, &args, quiet);
    }
    use vip_review::lab::detector_eval::{BaselineFrom, EvalOptions, EvalSet, Reference, SWEEP};
    use vip_review::novelty::infer::Detector;
    let load = || -> Result<Detector> {
        Ok(match &args.model {
            Some(m) => Detector::load(m)?,
            None => Detector::shipped()?,
        })
    };
    let mut det = load()?;
    let model_name = args.model.as_ref().map_or_else(|| "shipped weights".to_string(), |m| m.display().to_string());
    if let Some(t) = args.threshold {
        det.settings.mask.threshold = t;
    }
    if let Some(r) = args.smooth {
        det.settings.smooth = r;
    }
    det.settings.baseline |= args.baseline;
    if let Some(k) = args.chroma {
        if !(k >= 0.0) {
            bail!("--chroma must be 0 or more");
        }
        det.settings.chroma = Some(k);
    }
    if args.rgb_mean {
        det.settings.chroma = None;
    }
    let tuning = tuning_of(&args)?;
    tuning.apply(&mut det);
    check_min_contrast(args.min_contrast)?;
    if let Some(low) = args.low {
        if !(0.0..=1.0).contains(&low) {
            bail!("--low must be between 0 and 1");
        }
        det.settings.mask.low = low;
    }
    if let Some(grow) = args.grow {
        if !(0.0..=1.0).contains(&grow) {
            bail!("--grow must be between 0 and 1");
        }
        det.settings.mask.grow = grow;
    }
    let progress = Progress::new(None, "eval", "frames", quiet);
    let own = vip_review::lab::detector_eval::scores_own_threshold(
        det.settings.threshold_rule,
        args.own_threshold,
        args.self_fit || args.sweep || args.threshold.is_some(),
    );
    if !(args.threshold_scales.is_empty() || args.self_fit || own) {
        bail!("--threshold-scales scales each video's own threshold: it needs --self-fit or --own-threshold");
    }
    let mut set = if args.self_fit {
        let mut set = EvalSet::empty();
        for dir in &args.truth {
            let mut fitted = load()?;
            fitted.settings = det.settings.clone();
            fitted.threshold_cap = det.threshold_cap;
            if let Some(fusion) = args.normal.fusion() {
                fitted.normal = vip_review::novelty::infer::NormalModel::shipped_bank(fusion)?;
            }
            let progress = Progress::new(None, "fit", "steps", quiet);
            let (fit, threshold) = vip_review::lab::detector_eval::self_fit(&mut fitted, dir, !args.no_overlay_exclusion, &progress)?;
            progress.finish();
            println!(
                "{}: fitted in {:.1} s ({} steps on {} frames), threshold {:.1} (percentile rule)",
                dir.display(),
                fit.seconds,
                fit.steps,
                fit.frames,
                threshold
            );
            let opts = EvalOptions { min_contrast: args.min_contrast, baseline: BaselineFrom::Detector, ..EvalOptions::default() };
            let mut one = EvalSet::build_with(&mut fitted, std::slice::from_ref(dir), !args.no_overlay_exclusion, &opts, &progress)?;
            one.own_thresholds[0] = Some(threshold);
            set.append(one)?;
        }
        set
    } else {
        let opts = EvalOptions {
            reference: if args.clean_render { Reference::CleanRender } else { Reference::Model },
            min_contrast: args.min_contrast,
            ..EvalOptions::default()
        };
        let mut set = EvalSet::build_with(&mut det, &args.truth, !args.no_overlay_exclusion, &opts, &progress)?;
        if own {
            // With the model's reconstruction, each video's threshold is learnt as a review
            // learns it; clean renders of the spread frames are not made, so against them it
            // is the rule's on all the frames evaluated.
            let (ts, on) = if args.clean_render {
                (set.set_own_thresholds(|maps| vip_review::novelty::threshold::unsupervised_threshold(maps).0), "all its frames")
            } else {
                (
                    set.own_thresholds.iter().map(|t| t.context("no threshold of its own")).collect::<Result<Vec<f32>>>()?,
                    "the frames spread over it",
                )
            };
            for (dir, t) in args.truth.iter().zip(ts) {
                println!("{}: threshold {t:.1} (percentile rule, on {on})", dir.display());
            }
        }
        set
    };
    progress.finish();
    let reports = if args.sweep {
        set.sweep(&det.settings.mask, SWEEP)
    } else if args.self_fit || own {
        // Each video's own threshold, then that threshold × each factor asked for.
        let own_thresholds = set.own_thresholds.clone();
        let mut rows = vec![set.evaluate_own(&det.settings.mask)];
        for &k in &args.threshold_scales {
            set.own_thresholds = own_thresholds.iter().map(|t| t.map(|t| t * k)).collect();
            rows.push(set.evaluate_own(&det.settings.mask));
        }
        set.own_thresholds = own_thresholds;
        rows
    } else {
        vec![set.evaluate(&det.settings.mask)]
    };
    let how = match (args.self_fit, own) {
        (true, _) => ", fitted to each video (threshold column: the mean of theirs)",
        (_, true) => ", each video at its own threshold (threshold column: the mean of theirs)",
        _ => "",
    };
    let mut against = if args.clean_render {
        ", differences against each frame rendered without its objects (not the model's reconstruction)".to_string()
    } else {
        String::new()
    };
    if let Some(c) = args.min_contrast {
        against += &format!(", objects counted where their contrast is at least {c}");
    }
    println!(
        "model {model_name} ({}){}{how}{against}, {} frames from {} folders",
        det.config().describe(),
        describe_tuning(&tuning),
        set.frame_count(),
        args.truth.len()
    );
    println!("{:>9} {:>15} {:>10} {:>7} {:>7} {:>7} {:>8}", "threshold", "dice(objects)", "dice(all)", "FPR", "FNR", "AUROC", "recall");
    for r in &reports {
        println!(
            "{:>9.0} {:>8.3} ± {:.3} {:>10.3} {:>6.1}% {:>6.1}% {:>7.3} {:>5}/{}",
            r.threshold,
            r.dice_mean,
            r.dice_sd,
            r.dice_all_frames,
            100.0 * r.false_positive_rate,
            100.0 * r.false_negative_rate,
            r.pixel_auroc,
            r.objects_detected,
            r.objects
        );
    }
    let best = &reports[0];
    println!(
        "frames with objects {}, without {}, left out (only slivers visible) {}; missed objects: {}",
        best.frames_with_objects,
        best.frames_without_objects,
        best.frames_left_out,
        if best.missed.is_empty() { "none".to_string() } else { best.missed.join(", ") }
    );
    let sizes: Vec<String> = best
        .misses_by_size
        .iter()
        .filter(|b| b.frames > 0)
        .map(|b| {
            let what =
                b.up_to_px.map_or_else(|| format!("> {} px", vip_review::lab::detector_eval::SIZE_BUCKETS[2]), |n| format!("≤ {n} px"));
            format!("{what}: {} of {} missed ({:.1} %)", b.missed, b.frames, 100.0 * b.missed as f64 / b.frames as f64)
        })
        .collect();
    println!(
        "frames with objects by their largest object's visible area: {}",
        if sizes.is_empty() { "none".to_string() } else { sizes.join("; ") }
    );
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&reports)?).with_context(|| format!("{}", path.display()))?;
    }
    if let Some(out) = &args.write_model {
        // (clap rules out --write-model with --self-fit)
        det.settings.mask.threshold = best.threshold;
        // With --own-threshold the file keeps the percentile rule: a review with it sets each
        // input's threshold from that input's own errors.
        det.settings.threshold_rule = vip_review::lab::detector_eval::rule_written(det.settings.threshold_rule, own, args.sweep);
        det.save(out, args.half)?;
        println!("wrote {} with threshold {}", out.display(), best.threshold);
    }
    Ok(ExitCode::SUCCESS)
}

/// What `eval-detector`'s flags change in the detector: its threshold cap (--threshold-cap) and
/// colour terms (--rarity, --place-colour, --surround), with thresholds as the percentile rule
/// learns them.
fn tuning_of(args: &EvalArgs) -> Result<DetectorTuning> {
    if let Some(w) = args.rarity {
        if !(w >= 0.0) {
            bail!("--rarity must be 0 or more");
        }
    }
    if let Some(k) = args.threshold_cap {
        if !(k > 0.0) {
            bail!("--threshold-cap must be above 0, not {k}");
        }
    }
    if let Some(f) = args.min_peak {
        if !(f >= 0.0) {
            bail!("--min-peak must be 0 or more, not {f}");
        }
    }
    Ok(DetectorTuning {
        threshold_cap: args.threshold_cap,
        min_peak: args.min_peak,
        rarity: args.rarity,
        place_colour: args.place_colour.unwrap_or_default(),
        surround: args.surround.unwrap_or_default(),
        ..DetectorTuning::default()
    })
}

/// What `tuning_of` took from the flags, as ", with --surround 20,3 ..." (empty if nothing;
/// the threshold scales are printed with their rows).
fn describe_tuning(tuning: &DetectorTuning) -> String {
    let term = |flag: &str, t: TermChoice| match t {
        TermChoice::Own => None,
        TermChoice::Off => Some(format!("{flag} off")),
        TermChoice::Weight(w) => Some(format!("{flag} {},{}", w.weight, w.over)),
    };
    let given: Vec<String> = [
        tuning.threshold_cap.map(|k| format!("--threshold-cap {k}")),
        tuning.rarity.map(|w| format!("--rarity {w}")),
        term("--place-colour", tuning.place_colour),
        term("--surround", tuning.surround),
        tuning.min_peak.map(|f| format!("--min-peak {f}")),
    ]
    .into_iter()
    .flatten()
    .collect();
    if given.is_empty() {
        String::new()
    } else {
        format!(", with {}", given.join(" "))
    }
}

/// `eval-detector --voc DIR`: the review's boxes against VOC boxes of real frames.
fn run_eval_voc(dir: &std::path::Path, args: &EvalArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::lab::voc_eval::eval_voc;
    let detector = match (&args.model, args.normal) {
        (Some(m), _) => DetectorChoice::Model(m.clone()),
        (None, Normal::Autoencoder) => DetectorChoice::SelfFit,
        (None, Normal::Fused) => DetectorChoice::SelfFitWithBank,
        (None, _) => bail!("--voc reviews with the autoencoder, alone or --normal fused"),
    };
    if let (DetectorChoice::Model(m), false) = (&detector, args.threshold_scales.is_empty()) {
        let rule = vip_review::novelty::infer::Detector::load(m)?.settings.threshold_rule;
        if rule != vip_review::novelty::infer::ThresholdOrigin::Percentile {
            bail!(
                "--threshold-scales scales the thresholds the percentile rule learns for each sequence; {} keeps its own ({})",
                m.display(),
                rule.as_str()
            );
        }
    }
    let tuning = tuning_of(args)?;
    let work = tempfile::tempdir().context("a work folder")?;
    // The review's own (factor 1), then the same sequences at each factor asked for.
    let runs = std::iter::once(1.0)
        .chain(args.threshold_scales.iter().copied())
        .map(|k| eval_voc(dir, &detector, DetectorTuning { threshold_scale: k, ..tuning }, work.path(), quiet).map(|(p, a)| (k, p, a)))
        .collect::<Result<Vec<_>, _>>()?;
    let (_, per, all) = &runs[0];
    println!(
        "{}: {} sequences, {} frames, detector {}{}",
        dir.display(),
        all.sequences,
        all.frames,
        detector.describe(),
        describe_tuning(&tuning)
    );
    println!("{:<16} {:>7} {:>8} {:>8} {:>10} {:>12}", "sequence", "frames", "objects", "recall", "on overlay", "false/frame");
    for (name, s) in per {
        println!(
            "{:<16} {:>7} {:>8} {:>7.1}% {:>9.1}% {:>12.2}",
            name,
            s.frames,
            s.objects,
            100.0 * s.recall(),
            100.0 * s.overlay_detection_share(),
            s.false_boxes_per_frame()
        );
    }
    println!(
        "all: box recall {:.1} % ({} of {} objects; found ones {:.0} % covered), frames with a detection on the overlay {:.1} % ({} of {}), false boxes {:.2} a frame",
        100.0 * all.recall(),
        all.objects_found,
        all.objects,
        100.0 * all.mean_coverage(),
        100.0 * all.overlay_detection_share(),
        all.frames_with_overlay_detection,
        all.frames_with_overlay,
        all.false_boxes_per_frame()
    );
    let (r, n, found) = all.recall_without(vip_review::lab::voc_eval::VEHICLE_CLASS);
    println!(
        "box recall without the vehicle's own parts ({}): {:.1} % ({found} of {n})",
        vip_review::lab::voc_eval::VEHICLE_CLASS,
        100.0 * r
    );
    println!("sequences with a health warning: {} of {}", all.sequences_warned, all.sequences);
    let classes: Vec<String> = all.by_class.iter().map(|(c, (n, f))| format!("{c} {f}/{n}")).collect();
    println!("found by class: {}", classes.join(", "));
    if all.sequences_failed > 0 || !all.errors.is_empty() {
        println!("{} sequences not analysed; errors: {}", all.sequences_failed, all.errors.join("; "));
    }
    let mut scaled = Vec::new();
    if runs.len() > 1 {
        println!("each sequence's threshold times a factor (the table above is 1):");
        println!("{:>6} {:>8} {:>9} {:>11} {:>12} {:>7}", "factor", "recall", "covered", "on overlay", "false/frame", "warned");
        let row = |name: &str, a: &vip_review::lab::voc_eval::VocScores| {
            println!(
                "{:>6} {:>7.1}% {:>8.0}% {:>10.1}% {:>12.2} {:>7}",
                name,
                100.0 * a.recall(),
                100.0 * a.mean_coverage(),
                100.0 * a.overlay_detection_share(),
                a.false_boxes_per_frame(),
                a.sequences_warned
            );
        };
        for (k, _, a) in &runs {
            row(&format!("{k}"), a);
            scaled.push(serde_json::json!({ "factor": k, "all": a }));
        }
        let per_runs: Vec<_> = runs.iter().map(|(_, p, _)| p).collect();
        let budget = all.false_boxes_per_frame();
        let best = vip_review::lab::voc_eval::best_per_sequence(&per_runs, budget);
        row("oracle", &best);
        println!(
            "(oracle: each sequence at the factor that found most of its objects, chosen knowing the boxes, of those with at most {budget:.2} false boxes a frame, the review's, and detections on the overlay in at most {:.0} % of frames)",
            100.0 * vip_review::lab::voc_eval::ORACLE_OVERLAY_SHARE
        );
        scaled.push(serde_json::json!({ "factor": "oracle", "all": best }));
    }
    if let Some(path) = &args.json {
        let sequences_by_factor: Vec<_> = runs.iter().map(|(k, p, _)| serde_json::json!({ "factor": k, "sequences": p })).collect();
        let json = serde_json::json!({ "all": all, "sequences": per, "scaled": scaled, "sequences_by_factor": sequences_by_factor });
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_eval_objects(args: EvalObjectsArgs, quiet: bool) -> Result<ExitCode> {
    use vip_review::lab::objects_eval::{eval_objects, BoxSource, ObjectScores};
    if !(args.fps > 0.0) {
        bail!("--fps must be positive");
    }
    let source = match (&args.model, args.truth_boxes) {
        (_, true) => BoxSource::Truth,
        (Some(m), false) => BoxSource::Review(DetectorChoice::Model(m.clone())),
        (None, false) => BoxSource::Review(DetectorChoice::SelfFit),
    };
    let temp = std::env::temp_dir().join(format!("vip-review-eval-objects-{}", std::process::id()));
    let work = args.out.clone().unwrap_or_else(|| temp.clone());
    check_min_contrast(args.min_contrast)?;
    let result = eval_objects(&args.truth, &source, Sampling::Fps(args.fps), args.min_contrast, &work, quiet);
    if args.out.is_none() {
        let _ = std::fs::remove_dir_all(&temp);
    }
    let dives = result?;
    let what = match &source {
        BoxSource::Truth => "truth boxes".to_string(),
        BoxSource::Review(DetectorChoice::Model(m)) => format!("detector {}", m.display()),
        BoxSource::Review(_) => "detector: shipped weights fitted to each video".to_string(),
    };
    println!("tracks from {what}, {} analysed frames/s", args.fps);
    println!(
        "{:<28} {:>7} {:>10} {:>10} {:>7} {:>7} {:>7} {:>7}",
        "dive", "objects", "one track", "fragment.", "missed", "tracks", "false", "merged"
    );
    let mut total = ObjectScores::default();
    let row = |name: &str, s: &ObjectScores| {
        println!(
            "{:<28} {:>7} {:>9.1}% {:>9.1}% {:>6.1}% {:>7} {:>7} {:>7}",
            name,
            s.trackable_objects,
            100.0 * s.one_track_rate(),
            100.0 * s.fragmentation_rate(),
            100.0 * s.miss_rate(),
            s.tracks,
            s.false_tracks,
            s.merged_tracks
        )
    };
    for d in &dives {
        row(&d.dir.display().to_string(), &d.scores);
        total.add(&d.scores);
    }
    if dives.len() > 1 {
        row("all", &total);
    }
    if total.fragmented > 0 {
        let mut gaps = total.fragment_gaps.clone();
        gaps.sort_unstable();
        let within = |n: usize| gaps.iter().filter(|&&g| g <= n).count();
        println!(
            "fragmented objects came apart {} times: {} with two tracks on the object in one frame, {} passed from one running track to another, {} lost and found again after a gap (gap in analysed frames: median {}, {} within 10, {} within 25)",
            total.fragment_splits_overlapping + total.fragment_splits_taken_over + gaps.len(),
            total.fragment_splits_overlapping,
            total.fragment_splits_taken_over,
            gaps.len(),
            gaps.get(gaps.len() / 2).map_or("-".to_string(), |g| g.to_string()),
            within(10),
            within(25)
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&dives)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_eval_classifier(args: EvalClassifierArgs) -> Result<ExitCode> {
    use vip_review::judge::svm::SvmSettings;
    use vip_review::lab::classifier_eval::{accuracy, accuracy_by_classes, cross_validate, CropSet, FeatureKind};
    if !(args.fps > 0.0) || args.max_crops == 0 {
        bail!("--fps and --max-crops must be positive");
    }
    let kinds = CropSet::collect(&args.truth, args.fps, args.max_crops)?;
    let individuals = args.individuals.then(|| kinds.individuals(2));
    let (set, train, test) = match &individuals {
        Some((set, part)) => {
            let of = |p: usize| set.objects.iter().zip(part).filter(|(_, &q)| q == p).map(|(o, _)| o).collect();
            (set, of(0), of(1))
        }
        None => {
            let (train, test) = kinds.split();
            (&kinds, train, test)
        }
    };
    let crops = |v: &[&vip_review::lab::classifier_eval::ObjectCrops]| v.iter().map(|o| o.crops.len()).sum::<usize>();
    println!(
        "{} classes{}, {} objects ({} train, {} test), {} crops ({} train, {} test)",
        set.classes.len(),
        if args.individuals { " (one an object; each object's crops alternately train and test)" } else { "" },
        kinds.objects.len(),
        train.len(),
        test.len(),
        crops(&train) + crops(&test),
        crops(&train),
        crops(&test)
    );
    if set.classes.len() < 2 {
        bail!("the folders hold objects of {} class(es); at least 2 are needed", set.classes.len());
    }
    let all: Vec<usize> = (0..set.classes.len()).collect();
    let mut settings = SvmSettings { c: args.c, gamma: args.gamma };
    let chosen = args.features;
    let mut json = serde_json::Map::new();
    let mut grid_rows = Vec::new();
    if args.grid {
        println!("grid search (3-fold cross-validation over training objects, crop accuracy, {} features):", args.features);
        let mut best = (f64::MIN, settings);
        for c in [1.0, 10.0, 100.0] {
            for gamma in [0.001, 0.003, 0.01, 0.03, 0.1] {
                let s = SvmSettings { c, gamma };
                let a = cross_validate(set, &train, chosen, s, 3)?;
                println!("  C {c:>5} gamma {gamma:<6} {:.1}%", 100.0 * a);
                grid_rows.push(serde_json::json!({"c": c, "gamma": gamma, "cv_accuracy": a}));
                if a > best.0 {
                    best = (a, s);
                }
            }
        }
        settings = best.1;
        println!("chosen: C {} gamma {} (cross-validated {:.1}%)", settings.c, settings.gamma, 100.0 * best.0);
        json.insert("grid".into(), serde_json::Value::Array(grid_rows));
    }
    println!("{:<34} {:>9} {:>9} {:>8} {:>10} {:>6}", "features (held-out objects)", "crops", "objects", "train s", "ms/crop", "SVs");
    let mut rows = Vec::new();
    for (kind, name) in [
        (FeatureKind::Compact, "compact (167: colour, HOG, shape)"),
        (FeatureKind::Radial, "radial (71: colour, turn-free HOG, shape)"),
        (FeatureKind::Sized, "sized (73: radial and box size)"),
        (FeatureKind::Pixels16, "pixels 16x16 (768)"),
    ] {
        let a = accuracy(set, &train, &test, &all, kind, settings)?;
        println!(
            "{:<34} {:>8.1}% {:>8.1}% {:>8.2} {:>10.3} {:>6}",
            name,
            100.0 * a.crops,
            100.0 * a.objects,
            a.train_s,
            a.predict_ms,
            a.support_vectors
        );
        rows.push(serde_json::json!({"features": format!("{kind:?}"), "accuracy": a}));
    }
    json.insert("settings".into(), serde_json::json!(settings));
    json.insert("features".into(), serde_json::Value::Array(rows));
    if let Some(reps) = args.by_classes {
        println!("accuracy against the number of classes ({reps} random class subsets each, {} features):", args.features);
        // Every count up to the kinds synth has; for single objects the thesis's Figure 5.5 steps.
        let mut counts: Vec<usize> = if args.individuals {
            [2, 3, 5, 10, 15, 20, 25, 30, 40, 50, 75, 100].into_iter().chain([set.classes.len()]).collect()
        } else {
            (2..=set.classes.len()).collect()
        };
        counts.sort_unstable();
        counts.dedup();
        let curve = accuracy_by_classes(set, &train, &test, chosen, settings, &counts, reps.max(1), 7)?;
        for (k, mean, sd) in &curve {
            println!("  {k:>3} classes {:>5.1}% ± {:.1}", 100.0 * mean, 100.0 * sd);
        }
        json.insert("by_classes".into(), serde_json::json!(curve));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// A share from 0 up to, not including, 1 (`--critic-trim`: all of a frame left out leaves
/// nothing to learn from).
/// `--min-contrast` of the evaluations: 0 or more.
fn check_min_contrast(c: Option<f32>) -> Result<()> {
    if c.is_some_and(|c| !(c >= 0.0)) {
        bail!("--min-contrast must be 0 or more");
    }
    Ok(())
}

fn episodes(a: &EpisodeArgs, test: Option<(usize, usize)>) -> Result<vip_review::lab::stop_rule_eval::Episodes> {
    use vip_review::lab::stop_rule_eval::{EpisodePlan, Episodes};
    if !(a.fps > 0.0) || a.max_crops < 2 || a.classifiers == 0 || a.per_classifier == 0 {
        bail!("--fps, --classifiers and --per-classifier must be positive and --max-crops at least 2");
    }
    let train = EpisodePlan { classifiers: a.classifiers, per_classifier: a.per_classifier, known_share: a.known_share, seed: a.seed };
    // Held-out episodes stay half known, half new, so that every rule is scored alike.
    let test = test.map(|(c, p)| EpisodePlan { classifiers: c, per_classifier: p, known_share: 0.5, seed: a.seed + 1000 });
    let d = vip_review::judge::svm::SvmSettings::default();
    let svm = vip_review::judge::svm::SvmSettings { c: a.svm_c.unwrap_or(d.c), gamma: a.svm_gamma.unwrap_or(d.gamma) };
    let ep = Episodes::build(&a.truth, a.fps, a.max_crops, svm, train, test, a.individuals)?;
    let mean = |t: &[vip_review::judge::stop_rule::Trace]| t.iter().map(|t| t.len()).sum::<usize>() as f64 / t.len().max(1) as f64;
    println!(
        "{} classes, {} objects; {} training episodes ({:.1} crops each), {} test episodes ({:.1} crops each), built in {:.1} s",
        ep.classes,
        ep.objects,
        ep.train.len(),
        mean(&ep.train),
        ep.test.len(),
        mean(&ep.test),
        ep.seconds
    );
    Ok(ep)
}

fn drqn_settings(a: &EpisodeArgs) -> vip_review::judge::stop_rule::DrqnSettings {
    vip_review::judge::stop_rule::DrqnSettings {
        episodes: a.episodes,
        random_episodes: a.random_episodes,
        seed: a.seed,
        ..Default::default()
    }
}

fn run_train_stop(args: TrainStopArgs) -> Result<ExitCode> {
    use vip_review::judge::stop_rule::{decide, outcome, save, train, DrqnSettings};
    let ep = episodes(&args.episodes, None)?;
    let s = DrqnSettings { gamma: args.gamma, step_reward: args.step_reward, ..drqn_settings(&args.episodes) };
    let (rule, vars, report) = train(&ep.train, &s)?;
    let o = outcome(&ep.train, |t| decide(&rule, t).unwrap_or((false, t.len())));
    save(&vars, &report, &args.out)?;
    println!(
        "{}: {} episodes, {} updates in {:.1} s; on its training episodes {:.1}% right with {:.2} crops (mean reward of the last 200 episodes {:.2})",
        args.out.display(),
        report.episodes,
        report.updates,
        report.seconds,
        100.0 * o.accuracy(),
        o.mean_crops(),
        report.final_mean_reward
    );
    Ok(ExitCode::SUCCESS)
}

fn run_eval_stop(args: EvalStopArgs) -> Result<ExitCode> {
    use vip_review::judge::stop_rule::StopRule;
    use vip_review::lab::stop_rule_eval::table;
    let ep = episodes(&args.episodes, Some((args.test_classifiers, args.test_per_classifier)))?;
    if ep.test.is_empty() {
        bail!("no test episodes: the folders hold too few objects");
    }
    let models: Vec<(String, StopRule)> =
        args.model.iter().map(|p| Ok((p.display().to_string(), StopRule::load(p)?))).collect::<Result<_>>()?;
    let extra: Vec<(String, &StopRule)> = models.iter().map(|(n, r)| (n.clone(), r)).collect();
    let variants: &[(f32, f32)] = if args.baselines_only { &[] } else { vip_review::lab::stop_rule_eval::VARIANTS };
    let rows = table(&ep, &drqn_settings(&args.episodes), args.repeats.max(1), variants, &extra, |name| eprintln!("training {name}"))?;
    println!(
        "{:<52} {:>10} {:>16} {:>8} {:>8} {:>9}",
        "rule (held-out episodes)", "mean crops", "accuracy ± CI", "known", "new", "train s"
    );
    for r in &rows {
        let o = &r.outcome;
        println!(
            "{:<52} {:>10.2} {:>9.1} ± {:<4.1} {:>7.1}% {:>7.1}% {:>9.1}",
            r.name,
            o.mean_crops(),
            100.0 * o.accuracy(),
            100.0 * o.ci95(),
            100.0 * o.known_accuracy,
            100.0 * o.new_accuracy,
            r.train_seconds
        );
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_eval_knowledge(args: EvalKnowledgeArgs) -> Result<ExitCode> {
    use vip_review::judge::knowledge::{DenseAt, KnowledgeSettings, Policy};
    use vip_review::judge::stop_rule::{DenseBaseline, StopRule, ThresholdRule};
    use vip_review::lab::knowledge_eval::{run_series, truth_objects, SeriesScore};
    use vip_review::lab::stop_rule_eval::{EpisodePlan, Episodes};
    if !(args.fps > 0.0) || args.max_crops < 2 {
        bail!("--fps must be positive and --max-crops at least 2");
    }
    let mut settings = KnowledgeSettings::default();
    if let Some(c) = args.duplicate_cosine {
        settings.duplicate_cosine = c;
    }
    settings.learn_known = !args.no_learn_known;
    if let Some(n) = args.refresh_after {
        settings.refresh_after = n.max(1);
    }
    check_min_contrast(args.min_contrast)?;
    let dives = truth_objects(&args.truth, args.fps, args.max_crops, args.min_contrast)?;
    println!("series: {} dives, {} objects", dives.len(), dives.iter().map(|d| d.len()).sum::<usize>());
    let ep = Episodes::build(
        &args.train_truth,
        args.fps,
        args.max_crops,
        settings.svm,
        EpisodePlan { classifiers: 30, per_classifier: 40, known_share: args.known_share, seed: 1 },
        None,
        None,
    )?;
    println!("baselines trained on {} episodes of {} classes ({:.0} % known)", ep.train.len(), ep.classes, 100.0 * args.known_share);
    let threshold = ThresholdRule::tune(&ep.train, 5);
    let mut policies: Vec<(String, Policy)> = vec![
        ("baseline: first crop".into(), Policy::Dense(DenseBaseline::train(&ep.train, |_| 0)?, DenseAt::First)),
        ("baseline: last crop".into(), Policy::Dense(DenseBaseline::train(&ep.train, |t| t.len() - 1)?, DenseAt::Last)),
        (
            format!("threshold rule: {} crops, conf > {:.1}, entropy < {:.2}", threshold.crops, threshold.confidence, threshold.entropy),
            Policy::Threshold(threshold),
        ),
        (
            "reference: always known once there is a classifier".into(),
            Policy::Threshold(ThresholdRule { crops: 1, confidence: f32::MIN, entropy: f32::MAX }),
        ),
    ];
    if args.model.is_empty() {
        policies.push(("DRQN (shipped)".into(), Policy::Drqn(StopRule::shipped()?)));
    }
    for p in &args.model {
        policies.push((format!("DRQN ({})", p.display()), Policy::Drqn(StopRule::load(p)?)));
    }
    println!(
        "{:<50} {:>6} {:>10} {:>15} {:>8} {:>8} {:>9} {:>8}",
        "rule (series, library carried)", "dive", "mean crops", "accuracy ± CI", "known", "new", "labelled", "classes"
    );
    let mut json = Vec::new();
    for (name, policy) in policies {
        let t = std::time::Instant::now();
        let scores = run_series(&args.truth, &dives, policy, settings)?;
        eprintln!("{name}: series reviewed in {:.1} s", t.elapsed().as_secs_f64());
        let mut total = SeriesScore::default();
        let row = |dive: &str, s: &SeriesScore| {
            println!(
                "{:<50} {:>6} {:>10.2} {:>8.1} ± {:<4.1} {:>4}/{:<3} {:>4}/{:<3} {:>5}/{:<3} {:>8}",
                name,
                dive,
                s.mean_crops(),
                100.0 * s.accuracy(),
                100.0 * s.ci95(),
                s.known_right,
                s.truly_known,
                s.new_right,
                s.truly_new,
                s.labelled_right,
                s.truly_known,
                s.classes_after
            )
        };
        for (i, s) in scores.iter().enumerate() {
            row(&format!("{}", i + 1), s);
            total.add(s);
        }
        row("all", &total);
        json.push(serde_json::json!({"rule": name, "dives": scores, "all": total}));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("{}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_synth(args: SynthArgs, quiet: bool) -> Result<ExitCode> {
    if args.list_classes {
        for c in CLASSES {
            println!("{:<14} {:<10} {:.2}-{:.2} m", c.name, if c.biological { "animal" } else { "debris" }, c.size_m.0, c.size_m.1);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let water = WaterType::by_name(&args.water)
        .with_context(|| format!("--water '{}': unknown type (one of {})", args.water, WaterType::names().join(", ")))?;
    let classes = args
        .classes
        .iter()
        .map(|name| {
            class_index(name.trim()).with_context(|| {
                format!("--classes: unknown class '{name}' (one of {})", CLASSES.iter().map(|c| c.name).collect::<Vec<_>>().join(", "))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let cfg = SynthConfig {
        seconds: args.seconds,
        seed: args.seed,
        fps: args.fps,
        width: args.size.0,
        height: args.size.1,
        water,
        particles: args.particles,
        objects: args.objects,
        classes,
        normal_only: args.normal_only,
        overlay: args.overlay,
        mask_every: args.mask_every,
        nav_rate_hz: args.nav_rate,
        start_unix_s: parse_iso8601(&args.start_time).map_err(anyhow::Error::msg).context("--start-time")?,
        crf: args.crf,
        conditions: synth::Conditions {
            altitude_m: args.altitude,
            tilt_deg: args.tilt,
            exposure: args.exposure,
            cast: args.cast,
            focus_blur_px: args.focus_blur,
            motion_blur_px: args.motion_blur,
            pipe: args.pipe,
            clutter: args.clutter,
            haze: args.haze,
            hotspot: args.hotspot,
            defocus_near_m: args.defocus_near,
            randomised: false,
        },
    };
    let cfg = if args.randomise { cfg.randomised() } else { cfg };
    let progress = Progress::new(Some(cfg.frame_count()), "synth", "frames", quiet);
    let s = synth::run(&cfg, &args.out, &progress)?;
    println!(
        "{}: {} frames, {} objects, rendered at {:.1} frames/s ({:.1} s)",
        s.dir.display(),
        s.frames,
        s.objects,
        s.render_fps,
        s.seconds_taken
    );
    Ok(ExitCode::SUCCESS)
}
