//! Development aid: peak memory of rendering a report (pages and exports) from a database of N
//! objects, each with 20 detections, 24 crops and 6 steps, over a video of 5 analysed frames a
//! second. `cargo run --release --example report_memory -- N [DIR]` prints the objects and the
//! process's peak resident memory (VmHWM) before and after rendering.
use vip_review::report::{render, DB_NAME};
use vip_review::store::{object_folder, CropRow, DetectionRow, FrameRow, ObjectRow, ReportStore, StepRow, VideoRow};

fn peak_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok()).unwrap_or(0)
}

/// Peak memory of rendering a report of N objects.
#[derive(clap::Parser)]
struct Args {
    /// Objects.
    n: i64,
    /// Where the report goes (default: a temporary folder).
    dir: Option<std::path::PathBuf>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = <Args as clap::Parser>::parse();
    let n = args.n;
    let tmp = tempfile::tempdir()?;
    let dir = args.dir.unwrap_or_else(|| tmp.path().to_path_buf());
    std::fs::create_dir_all(&dir)?;
    let store = ReportStore::create(&dir.join(DB_NAME))?;
    let run = store.begin_run("vip-review report_memory", "2026-12-16T00:00:00Z", "{}", "[]")?;
    let duration = n as f64 * 10.0;
    let v = VideoRow {
        run_id: run,
        path: "long.mp4".into(),
        status: "done".into(),
        fps: Some(25.0),
        duration_s: Some(duration),
        ..Default::default()
    };
    let vid = store.add_video(&v)?;
    let frames: Vec<FrameRow> = (0..(duration * 5.0) as i64)
        .map(|i| FrameRow {
            frame_index: i * 5,
            time_s: i as f64 * 0.2,
            score: Some((i % 97) as f64),
            anomalous: i % 13 == 0,
            ..Default::default()
        })
        .collect();
    store.add_frames(vid, &frames)?;
    for id in 1..=n {
        let t0 = id as f64 * 10.0 - 5.0;
        let o = ObjectRow {
            id,
            video_id: vid,
            track: id,
            first_frame: (t0 * 25.0) as i64,
            last_frame: (t0 * 25.0) as i64 + 100,
            start_s: t0,
            end_s: t0 + 4.0,
            class: Some(format!("unknown-{:04}", id % 300)),
            is_new: Some(id % 5 == 0),
            probability: Some(0.7),
            confidence: Some(1.5),
            entropy: Some(0.4),
            crops_used: Some(6),
            best_view_frame: Some((t0 * 25.0) as i64),
            best_view_time_s: Some(t0),
            folder: object_folder(id),
            ranked: Some(r#"[["a",0.5],["b",0.3]]"#.into()),
            ..Default::default()
        };
        let dets: Vec<DetectionRow> = (0..20)
            .map(|k| DetectionRow {
                frame_index: (t0 * 25.0) as i64 + 5 * k,
                time_s: t0 + 0.2 * k as f64,
                x0: 100.0,
                y0: 100.0,
                x1: 160.0,
                y1: 150.0,
                score: 80.0,
            })
            .collect();
        let crops: Vec<CropRow> = (0..24)
            .map(|k| CropRow {
                idx: k,
                frame_index: (t0 * 25.0) as i64 + 4 * k,
                time_s: t0 + 0.16 * k as f64,
                partial: false,
                file: format!("{}/crop-{k:02}.png", object_folder(id)),
            })
            .collect();
        let steps: Vec<StepRow> = (0..6)
            .map(|k| StepRow {
                step: k,
                crop: k,
                class: "a".into(),
                probability: 0.6,
                confidence: 1.2,
                entropy: 0.5,
                action: if k == 5 { "known".into() } else { "continue".into() },
            })
            .collect();
        store.add_object(&o, &dets, &crops, &steps)?;
    }
    store.finish_run(run, "2026-12-16T00:01:00Z", "finished", None)?;
    let before = peak_kb();
    let t = std::time::Instant::now();
    render(&dir, &store)?;
    println!(
        "{n} objects: peak {} MB before rendering, {} MB after; rendering took {:.1} s",
        before / 1024,
        peak_kb() / 1024,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
