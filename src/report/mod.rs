//! The report a biologist opens: `report/report.sqlite` written as the review goes (through
//! [`crate::store::ReportStore`]), a folder per object (`objects/<id>/`: crops, best view, the
//! full frame with its box, an animated strip), and, rendered from the database after every
//! input, the HTML pages ([`html`]) and the exports ([`export`]: objects.csv, VIAME CSV,
//! Darwin Core occurrences). `vip-review render report/` renders them again from the database,
//! for example after an interrupted run.

pub mod archive;
pub mod export;
pub mod html;
pub mod tables;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::ingest::{self, Frame, IngestOptions, SourceInfo};
use crate::judge::knowledge::Decision;
use crate::nav::{Fix, NavLog};
use crate::novelty::infer::ScoredFrame;
use crate::sink::{error_ratio, Health, InputSummary, Sink, SinkError};
use crate::store::{
    object_folder, ConditionsRow, CropRow, DetectionRow, FrameRow, NavRow, ObjectRow, ReportStore, ResultKey, StepRow, StoreError, VideoRow,
};
use crate::timefmt::{format_timestamp, now_iso8601, parse_iso8601};
use crate::track::{crop_side, crop_sized, Track, TrackBox, CROP_SIZE};
use archive::{Action, Planned};
use tables::CsvTables;

/// The largest side of a best view cut from the full frame (`best.png`); a smaller object's
/// view keeps its own pixels (at least the classifier's crop size).
pub const VIEW_MAX: usize = 256;

/// The database's file name in the report folder.
pub const DB_NAME: &str = "report.sqlite";

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{path}: cannot write: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot write the image: {source}")]
    Image { path: PathBuf, source: image::ImageError },
    /// tera's own message is short; its causes (the template's line) are in the message too.
    #[error("{path}: {}", causes(cause))]
    Template { path: PathBuf, cause: tera::Error },
}

/// An error's message followed by its causes'.
fn causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut next = e.source();
    while let Some(s) = next {
        text.push_str(": ");
        text.push_str(&s.to_string());
        next = s.source();
    }
    text
}

impl From<ReportError> for SinkError {
    fn from(e: ReportError) -> Self {
        SinkError::new(e)
    }
}

/// Where positions come from.
#[derive(Clone, Debug, Default)]
pub struct NavChoice {
    /// One log for every input, or one per input (in order); empty: none.
    pub files: Vec<PathBuf>,
    pub tolerance_s: f64,
    /// Wall-clock start of the (first) video, Unix seconds, overriding the container's.
    pub start_time: Option<f64>,
}

/// The navigation log of input `i` given `files`: none, one for all inputs, or one per input.
pub fn nav_for(files: &[PathBuf], i: usize) -> Option<&Path> {
    match files.len() {
        0 => None,
        1 => Some(&files[0]),
        _ => files.get(i).map(PathBuf::as_path),
    }
}

/// The video being reviewed.
struct Current {
    row: VideoRow,
    path: PathBuf,
    nav: Result<NavLog, String>,
    /// Its frames, boxes and tracks, in `videos/<id>/`.
    tables: CsvTables,
    /// Best views whose full frame is written at the end of the input: (folder, frame, time,
    /// box).
    views: Vec<(PathBuf, u64, f64, [f64; 4])>,
}

/// A report folder opened for a run: its database, with what an interrupted run left settled
/// (see [`ReportFolder::open`]).
pub struct ReportFolder {
    out: PathBuf,
    store: ReportStore,
    /// Runs found interrupted when it was opened.
    pub interrupted: Vec<crate::store::RunRow>,
}

impl ReportFolder {
    /// The report in `out` (a new one if there is none), ready for a run: runs that died are
    /// recorded as interrupted, each content left with one result (an interrupted video's
    /// partial one goes once a whole one exists; see [`ReportStore::settle`]), and the files
    /// of objects and videos the database no longer holds are removed (only the tool's own
    /// files: a user's file in an object folder stays, with its folder). Call with the folder's
    /// lock held.
    pub fn open(out: &Path) -> Result<Self, ReportError> {
        // A symlink planted in the database's place (or its journal's) is removed as a link,
        // never followed: the report's database is its own file.
        for suffix in ["", "-wal", "-shm"] {
            let p = out.join(format!("{DB_NAME}{suffix}"));
            if std::fs::symlink_metadata(&p).is_ok_and(|m| m.file_type().is_symlink()) {
                std::fs::remove_file(&p).map_err(|source| ReportError::Write { path: p, source })?;
            }
        }
        let store = ReportStore::open(&out.join(DB_NAME))?;
        let interrupted = store.mark_interrupted()?;
        // (Before anything is settled: a report from before videos had their own tables holds
        // its rows in the top-level tables only.)
        let recorded: Vec<(i64, String)> = store.videos()?.into_iter().map(|v| (v.id, v.path)).collect();
        tables::split_legacy(out, &recorded)?;
        for key in store.unsettled_keys()? {
            store.settle(&key)?;
        }
        sweep(out, &store)?;
        Ok(ReportFolder { out: out.to_owned(), store, interrupted })
    }

    /// What a run with these inputs does with each ([`archive::plan`]).
    pub fn plan(&self, inputs: &[PathBuf], settings: &dyn Fn(usize) -> String, force: bool) -> Result<Vec<Planned>, ReportError> {
        Ok(archive::plan(&self.store, inputs, settings, force)?)
    }

    pub fn store(&self) -> &ReportStore {
        &self.store
    }
}

/// The review's sink for the report database, the object folders, each video's tables and
/// (after each input) the pages and exports.
pub struct ReportSink {
    out: PathBuf,
    store: ReportStore,
    run: i64,
    ingest: IngestOptions,
    nav: NavChoice,
    /// The inputs the run reviews, with their keys.
    planned: HashMap<PathBuf, Planned>,
    /// Inputs in the run, and inputs done.
    inputs: usize,
    seen: usize,
    /// The videos this run recorded, whose pages it writes.
    recorded: Vec<i64>,
    /// False without a detector: frames have no score.
    with_scores: bool,
    next_id: i64,
    current: Option<Current>,
    /// Whether [`Sink::finish`] recorded the run's end; if not when dropped (a panic, an early
    /// return), the run is recorded as failed rather than left `running`.
    finished: bool,
    /// False: no pages or joined tables are written (a worker's scratch report, whose rows and
    /// files go to the shared database; `render --db` writes the pages).
    pages: bool,
}

impl Drop for ReportSink {
    fn drop(&mut self) {
        if !self.finished {
            let why = if std::thread::panicking() {
                "the run stopped before its end: an internal error (a panic; its message is on stderr)"
            } else {
                "the run stopped before its end"
            };
            let _ = self.store.finish_run(self.run, &now_iso8601(), "failed", Some(why));
            let _ = self.store.fail_videos_reviewing(self.run, why);
        }
    }
}

/// Whether `name` is one of the files the report writes in an object folder.
fn ours_in_object_folder(name: &str) -> bool {
    matches!(name, "best.png" | "strip.png" | "frame.jpg" | "index.html")
        || name
            .strip_prefix("crop-")
            .and_then(|r| r.strip_suffix(".png"))
            .is_some_and(|n| n.len() == 2 && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Whether `name` is one of the files the report writes in a video's folder.
fn ours_in_video_folder(name: &str) -> bool {
    name == "index.html" || tables::TABLES.iter().any(|(t, _)| *t == name)
}

fn real_dir(p: &Path) -> bool {
    std::fs::symlink_metadata(p).is_ok_and(|m| m.is_dir())
}

/// Removes the report's own files from `folder` (a symlink as a link, never followed), and the
/// folder if nothing else is left in it.
fn remove_ours(folder: &Path, ours: fn(&str) -> bool) -> Result<(), ReportError> {
    if !real_dir(folder) {
        return Ok(());
    }
    let err = |path: &Path| {
        let path = path.to_owned();
        move |source| ReportError::Write { path, source }
    };
    for f in std::fs::read_dir(folder).map_err(err(folder))?.flatten() {
        if f.file_name().to_str().is_some_and(ours) && !f.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_file(f.path()).map_err(err(&f.path()))?;
        }
    }
    let _ = std::fs::remove_dir(folder); // only if nothing else is left in it
    Ok(())
}

/// The numbered folders (`NNNNN`) in `dir`, by number.
fn numbered_folders(dir: &Path) -> Result<Vec<(i64, PathBuf)>, ReportError> {
    if !real_dir(dir) {
        return Ok(Vec::new());
    }
    let rd = std::fs::read_dir(dir).map_err(|source| ReportError::Write { path: dir.to_owned(), source })?;
    Ok(rd
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_str().filter(|n| n.len() == 5 && n.bytes().all(|b| b.is_ascii_digit()))?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect())
}

/// Removes the files of objects and videos that `store` does not hold: left by an earlier
/// report's results since replaced, or by a run killed between writing an object's files and
/// committing it.
fn sweep(out: &Path, store: &ReportStore) -> Result<(), ReportError> {
    let objects: std::collections::HashSet<i64> = store.object_ids()?.into_iter().collect();
    for (id, folder) in numbered_folders(&out.join("objects"))? {
        if !objects.contains(&id) {
            remove_ours(&folder, ours_in_object_folder)?;
        }
    }
    let videos: std::collections::HashSet<i64> = store.videos()?.into_iter().map(|v| v.id).collect();
    for (id, folder) in numbered_folders(&out.join("videos"))? {
        if !videos.contains(&id) {
            remove_ours(&folder, ours_in_video_folder)?;
        }
    }
    Ok(())
}

/// A video's folder in the report (its tables), relative to the report.
pub fn video_folder(id: i64) -> String {
    format!("videos/{id:05}")
}

impl ReportSink {
    /// This run's record in the report `folder`, which will review `planned` (in order).
    pub fn start(
        folder: ReportFolder,
        parameters: &serde_json::Value,
        models: &serde_json::Value,
        ingest: IngestOptions,
        nav: NavChoice,
        planned: &[Planned],
        with_scores: bool,
    ) -> Result<Self, ReportError> {
        let ReportFolder { out, store, .. } = folder;
        let run = store.begin_run(
            &format!("vip-review {}", env!("CARGO_PKG_VERSION")),
            &now_iso8601(),
            &parameters.to_string(),
            &models.to_string(),
        )?;
        Ok(ReportSink {
            next_id: store.next_object_id()?,
            out,
            store,
            run,
            ingest,
            nav,
            inputs: planned.len(),
            planned: planned.iter().map(|p| (p.path.clone(), p.clone())).collect(),
            seen: 0,
            recorded: Vec::new(),
            with_scores,
            current: None,
            finished: false,
            pages: true,
        })
    }

    /// The same sink writing no pages (see `pages`).
    pub fn without_pages(mut self) -> Self {
        self.pages = false;
        self
    }

    /// The pages after an input that is not the last (the last is rendered by `finish`).
    fn render_between_inputs(&self) -> Result<(), SinkError> {
        if self.seen < self.inputs && self.pages {
            let last = self.recorded.last().map(|&id| vec![id]).unwrap_or_default();
            render_pages(&self.out, &self.store, html::Pages::Of(last))?;
        }
        Ok(())
    }

    fn nav_file(&self) -> Option<&Path> {
        nav_for(&self.nav.files, self.seen)
    }

    /// The keys and attempt count of the input at `path`.
    fn keys_of(&self, path: &Path) -> (Option<String>, Option<String>, i64) {
        match self.planned.get(path) {
            Some(p) => {
                let attempt = match p.action {
                    Action::Review { attempt } => attempt,
                    _ => 1,
                };
                (p.content.clone(), Some(p.settings.clone()), attempt)
            }
            None => (None, None, 1),
        }
    }

    /// After a video's result is recorded: the earlier results for its content, and those for
    /// what was at its path before, deleted with their files.
    fn settle(&self, row: &VideoRow) -> Result<(), ReportError> {
        let key = match &row.content_sha256 {
            Some(c) => ResultKey::Content(c.clone()),
            None => ResultKey::Path(row.path.clone()),
        };
        for gone in [self.store.settle(&key)?, self.store.replace_at_path(row)?] {
            for f in &gone.object_folders {
                remove_ours(&self.out.join(f), ours_in_object_folder)?;
            }
            for &v in &gone.videos {
                remove_ours(&self.out.join(video_folder(v)), ours_in_video_folder)?;
            }
        }
        Ok(())
    }
}

/// A video's wall-clock start: `--start-time` for the first input (later inputs of a batch
/// use their own containers'), else the container's `creation_time`.
fn start_of(info: &SourceInfo, given: Option<f64>, first: bool) -> Option<(f64, &'static str)> {
    match given {
        Some(t) if first => Some((t, "--start-time")),
        _ => info.creation_time.as_deref().and_then(|t| parse_iso8601(t).ok()).map(|t| (t, "container")),
    }
}

/// An RGB image as a PNG file at `path` ([`crate::files::write_replacing`]: never through a
/// symlink).
fn save_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), ReportError> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(image_err(path))?;
    crate::files::write_replacing(path, &png).map_err(|source| ReportError::Write { path: path.to_owned(), source })
}

fn image_err(path: &Path) -> impl FnOnce(image::ImageError) -> ReportError + '_ {
    move |source| ReportError::Image { path: path.to_owned(), source }
}

impl Sink for ReportSink {
    fn begin(&mut self, video: &Path, info: &SourceInfo) -> Result<(), SinkError> {
        let mut start = start_of(info, self.nav.start_time, self.seen == 0);
        let nav = match self.nav_file() {
            None => Err("no navigation given (--nav)".to_string()),
            Some(p) => NavLog::read(p, start.map(|s| s.0), self.nav.tolerance_s).map_err(|e| e.to_string()),
        };
        // No start from the container or the command line: a log with both clocks gives it.
        if start.is_none() {
            start = nav.as_ref().ok().and_then(|n| n.implied_start).map(|t| (t, "navigation log"));
        }
        let (content_sha256, settings_key, attempts) = self.keys_of(video);
        let mut row = VideoRow {
            run_id: self.run,
            path: video.display().to_string(),
            bytes: std::fs::metadata(video).ok().filter(|m| m.is_file()).map(|m| m.len() as i64),
            content_sha256,
            settings_key,
            attempts,
            kind: Some(format!("{:?}", info.kind).to_lowercase()),
            codec: Some(info.codec.clone()),
            width: Some(info.out_width as i64),
            height: Some(info.out_height as i64),
            fps: info.fps,
            duration_s: info.duration_s,
            frames_expected: info.frames_expected.map(|n| n as i64),
            start_utc: start.map(|s| format_timestamp(s.0, 3)),
            start_utc_source: start.map(|s| s.1.to_string()),
            nav_file: self.nav_file().map(|p| p.display().to_string()),
            nav_samples: nav.as_ref().ok().map(|n| n.samples.len() as i64),
            status: "reviewing".into(),
            error: nav.as_ref().err().filter(|_| self.nav_file().is_some()).map(|e| format!("navigation not used: {e}")),
            ..Default::default()
        };
        row.id = self.store.add_video(&row).map_err(ReportError::from)?;
        if let Ok(n) = &nav {
            let rows: Vec<NavRow> = n
                .samples
                .iter()
                .map(|s| NavRow {
                    time_s: s.t,
                    latitude: s.latitude,
                    longitude: s.longitude,
                    depth_m: s.depth_m,
                    heading_deg: s.heading_deg,
                })
                .collect();
            self.store.add_navigation(row.id, &rows).map_err(ReportError::from)?;
        }
        let dir = self.out.join(video_folder(row.id));
        for d in [self.out.join("videos"), dir.clone()] {
            crate::files::create_dir_nofollow(&d).map_err(|source| ReportError::Write { path: d, source })?;
        }
        let tables = CsvTables::create(&dir, self.with_scores)?;
        self.current = Some(Current { row, path: video.to_owned(), nav, tables, views: Vec::new() });
        Ok(())
    }

    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        let Some(cur) = self.current.as_mut() else { return Ok(()) };
        cur.tables.frames(video, scored)?;
        let rows: Vec<FrameRow> = scored
            .iter()
            .map(|s| FrameRow {
                frame_index: s.index as i64,
                time_s: s.time_s,
                score: Some(s.score as f64).filter(|v| self.with_scores && v.is_finite()),
                anomalous: s.anomalous,
                boxes: s.boxes.len() as i64,
            })
            .collect();
        self.store.add_frames(cur.row.id, &rows).map_err(ReportError::from)?;
        Ok(())
    }

    fn object(&mut self, video: &Path, track: &Track, decision: Option<&Decision>) -> Result<(), SinkError> {
        let Some(cur) = self.current.as_mut() else { return Ok(()) };
        cur.tables.object(video, track, decision)?;
        let id = self.next_id;
        let folder_rel = object_folder(id);
        let folder = self.out.join(&folder_rel);
        // Real folders, never a symlink planted in the report (objects/ or objects/NNNNN).
        for dir in [self.out.join("objects"), folder.clone()] {
            crate::files::create_dir_nofollow(&dir).map_err(|source| ReportError::Write { path: dir, source })?;
        }
        // The crops, the best view, and the crops side by side (the animated strip).
        let mut crops = Vec::with_capacity(track.crops.len());
        for (i, c) in track.crops.iter().enumerate() {
            let name = format!("crop-{i:02}.png");
            let p = folder.join(&name);
            save_png(&p, &c.rgb, CROP_SIZE as u32, CROP_SIZE as u32)?;
            crops.push(CropRow {
                idx: i as i64,
                frame_index: c.frame_index as i64,
                time_s: c.time_s,
                partial: c.partial,
                file: format!("{folder_rel}/{name}"),
            });
        }
        let best =
            decision.map(|d| d.best_view).filter(|&b| b < track.crops.len()).or((!track.crops.is_empty()).then_some(track.crops.len() / 2));
        if let Some(b) = best {
            let p = folder.join("best.png");
            save_png(&p, &track.crops[b].rgb, CROP_SIZE as u32, CROP_SIZE as u32)?;
        }
        if !track.crops.is_empty() {
            let n = track.crops.len();
            let mut strip = image::RgbImage::new((CROP_SIZE * n) as u32, CROP_SIZE as u32);
            for (i, c) in track.crops.iter().enumerate() {
                let tile = image::RgbImage::from_raw(CROP_SIZE as u32, CROP_SIZE as u32, c.rgb.clone()).expect("crop size");
                image::imageops::replace(&mut strip, &tile, (i * CROP_SIZE) as i64, 0);
            }
            let p = folder.join("strip.png");
            save_png(&p, strip.as_raw(), strip.width(), strip.height())?;
        }
        // Where and when the best view is: its crop's frame, else the track's strongest box.
        let strongest = track.boxes.iter().max_by(|a, b| a.score.total_cmp(&b.score)).expect("a track has a box");
        let (view_frame, view_time) = match best {
            Some(b) => (track.crops[b].frame_index, track.crops[b].time_s),
            None => (strongest.frame_index, strongest.time_s),
        };
        let view_box = track.boxes.iter().find(|b| b.frame_index == view_frame).unwrap_or(strongest);
        let fix: Result<Fix, String> = cur.nav.as_ref().map_err(Clone::clone).and_then(|n| n.at(view_time));
        let depths: Vec<f64> = match &cur.nav {
            Ok(n) => track.boxes.iter().filter_map(|b| n.at(b.time_s).ok().and_then(|f| f.depth_m)).collect(),
            Err(_) => Vec::new(),
        };
        let fold = |f: fn(f64, f64) -> f64| depths.iter().copied().reduce(f);
        let known = decision.filter(|d| !d.is_new);
        let row = ObjectRow {
            id,
            video_id: cur.row.id,
            track: track.id as i64,
            first_frame: track.first().frame_index as i64,
            last_frame: track.last().frame_index as i64,
            start_s: track.first().time_s,
            end_s: track.last().time_s,
            class: decision.map(|d| d.class.clone()),
            is_new: decision.map(|d| d.is_new),
            probability: known.and_then(|d| d.probability),
            ranked: decision.filter(|d| !d.ranked.is_empty()).map(|d| serde_json::to_string(&d.ranked).expect("ranked serialises")),
            confidence: decision.and_then(|d| d.confidence),
            entropy: decision.and_then(|d| d.entropy),
            crops_used: decision.map(|d| d.crops_used as i64),
            decided_by: decision.map(|d| d.how.to_string()),
            best_view_crop: best.map(|b| b as i64),
            best_view_frame: Some(view_frame as i64),
            best_view_time_s: Some(view_time),
            latitude: fix.as_ref().ok().map(|f| f.latitude),
            longitude: fix.as_ref().ok().map(|f| f.longitude),
            depth_m: fix.as_ref().ok().and_then(|f| f.depth_m),
            heading_deg: fix.as_ref().ok().and_then(|f| f.heading_deg),
            min_depth_m: fold(f64::min),
            max_depth_m: fold(f64::max),
            position_method: fix.as_ref().ok().map(|f| f.method.as_str().to_string()),
            position_note: fix.as_ref().err().cloned(),
            folder: folder_rel,
        };
        let detections: Vec<DetectionRow> = track
            .boxes
            .iter()
            .map(|b| DetectionRow {
                frame_index: b.frame_index as i64,
                time_s: b.time_s,
                x0: b.x0,
                y0: b.y0,
                x1: b.x1,
                y1: b.y1,
                score: b.score as f64,
            })
            .collect();
        let steps: Vec<StepRow> = decision
            .map(|d| {
                d.trace
                    .iter()
                    .enumerate()
                    .map(|(i, s)| StepRow {
                        step: i as i64,
                        crop: s.crop as i64,
                        class: s.class.clone(),
                        probability: s.probability,
                        confidence: s.confidence,
                        entropy: s.entropy,
                        action: s.action.as_str().to_string(),
                    })
                    .collect()
            })
            .unwrap_or_default();
        self.store.add_object(&row, &detections, &crops, &steps).map_err(ReportError::from)?;
        self.next_id += 1;
        cur.views.push((folder, view_frame, view_time, [view_box.x0, view_box.y0, view_box.x1, view_box.y1]));
        Ok(())
    }

    /// Records the end of the run (its status, the class library's names) and renders.
    fn finish(&mut self, error: Option<&str>, classes: &[String]) -> Result<(), SinkError> {
        // The end is recorded first (a class list that cannot be written leaves it failed).
        let status = if error.is_some() { "failed" } else { "finished" };
        self.store.finish_run(self.run, &now_iso8601(), status, error).map_err(ReportError::from)?;
        self.finished = true;
        if let Err(e) = self.store.set_classes(self.run, classes) {
            let _ = self.store.finish_run(self.run, &now_iso8601(), "failed", Some(&e.to_string()));
            return Err(ReportError::from(e).into());
        }
        // The videos recorded, the one under way when the run stopped too.
        if !self.pages {
            return Ok(());
        }
        let mut ids = self.recorded.clone();
        ids.extend(self.current.as_ref().map(|c| c.row.id));
        Ok(render_pages(&self.out, &self.store, html::Pages::Of(ids))?)
    }

    fn end(&mut self, summary: &InputSummary) -> Result<(), SinkError> {
        let cur = match self.current.take() {
            Some(c) => c,
            None => {
                // The input could not be opened: recorded as a failed video.
                let (content_sha256, settings_key, attempts) = self.keys_of(&summary.path);
                let path = match &content_sha256 {
                    Some(_) => summary.path.display().to_string(),
                    None => archive::path_text(&summary.path),
                };
                let row = VideoRow {
                    run_id: self.run,
                    path,
                    content_sha256,
                    settings_key,
                    attempts,
                    status: "failed".into(),
                    error: summary.error.clone(),
                    ..Default::default()
                };
                let id = self.store.add_video(&row).map_err(ReportError::from)?;
                self.settle(&VideoRow { id, ..row })?;
                self.recorded.push(id);
                self.seen += 1;
                return self.render_between_inputs();
            }
        };
        write_full_frames(&cur.path, &cur.views, &self.ingest)?;
        let mut row = cur.row;
        row.frames_decoded = Some(summary.frames_decoded as i64);
        row.frames_analysed = Some(summary.frames_analysed as i64);
        row.seconds = Some(summary.seconds);
        row.status = if summary.error.is_some() && summary.frames_analysed == 0 { "failed" } else { "done" }.into();
        let errors: Vec<String> = row.error.take().into_iter().chain(summary.error.clone()).collect();
        row.error = (!errors.is_empty()).then(|| errors.join("; "));
        row.damage = (!summary.damage.is_clean()).then(|| summary.damage.summary());
        let warnings: Vec<String> = summary.health.iter().flat_map(|h| h.warnings.iter().map(|w| w.to_string())).collect();
        row.warnings = (!warnings.is_empty()).then(|| warnings.join("\n"));
        row.health = summary.health.as_ref().map(|h| serde_json::to_string(&conditions_rows(summary, h)).unwrap_or_default());
        self.store.update_video(&row).map_err(ReportError::from)?;
        self.settle(&row)?;
        self.recorded.push(row.id);
        self.seen += 1;
        self.render_between_inputs()
    }
}

/// The health figures of an input as the report keeps them: one row for the whole input, or
/// one per stretch of a long video.
fn conditions_rows(summary: &InputSummary, h: &Health) -> Vec<ConditionsRow> {
    if summary.stretches.is_empty() {
        return vec![ConditionsRow {
            from_s: summary.first_time_s.unwrap_or(0.0),
            to_s: summary.last_time_s.unwrap_or(0.0),
            normal_error: h.normal_error,
            error_ratio: h.error_ratio,
            threshold: summary.threshold,
            analysed: summary.frames_analysed,
            flagged: summary.frames_anomalous,
            above_threshold: h.above_threshold,
            specks_per_frame: h.particles.map(|p| p.specks_per_frame),
            particles: h.particles.map(|p| p.level.to_string()),
            overlay_excluded: h.overlay_excluded,
            picture_contrast: h.picture_contrast,
        }];
    }
    summary
        .stretches
        .iter()
        .map(|c| ConditionsRow {
            from_s: c.from_s,
            to_s: c.to_s,
            normal_error: Some(c.normal_error),
            error_ratio: error_ratio(Some(c.normal_error), h.reference_normal_error),
            threshold: Some(c.threshold),
            analysed: c.analysed,
            flagged: c.flagged,
            above_threshold: c.above_threshold,
            specks_per_frame: c.particles.map(|p| p.specks_per_frame),
            particles: c.particles.map(|p| p.level.to_string()),
            overlay_excluded: c.overlay_excluded,
            picture_contrast: c.picture_contrast,
        })
        .collect()
}

/// The side of the best view of an object boxed by `b` (in the frame's pixels): the crop's
/// square at the frame's own resolution, between the classifier's crop size and [`VIEW_MAX`].
pub fn view_size(b: &TrackBox) -> usize {
    (crop_side(b).round() as usize).clamp(CROP_SIZE, VIEW_MAX)
}

/// For each best view, from its full frame: the view cut at the frame's own resolution as
/// `best.png` (in place of the classifier's 64×64 crop written when the object closed), and the
/// frame with the box drawn as `frame.jpg`. The frames are decoded again (seeking) on this
/// thread and encoded on another, so that seeking and encoding overlap; at most three frames
/// are alive at once (a long video has hundreds of objects: holding all their frames took
/// 285 MB for 368 objects). The first write error stops the writing.
fn write_full_frames(video: &Path, views: &[(PathBuf, u64, f64, [f64; 4])], opts: &IngestOptions) -> Result<(), ReportError> {
    if views.is_empty() {
        return Ok(());
    }
    let wanted: Vec<(u64, f64)> = views.iter().map(|v| (v.1, v.2)).collect();
    let failed = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, Frame)>(1);
        let writer = scope.spawn(|| {
            for (k, f) in rx {
                if let Err(e) = write_view(&views[k].0, views[k].3, f) {
                    failed.store(true, std::sync::atomic::Ordering::Relaxed);
                    return Err(e);
                }
            }
            Ok(())
        });
        let mut send = |k: usize, f: Frame| {
            if !failed.load(std::sync::atomic::Ordering::Relaxed) {
                // (A writer that stopped has dropped its end: nothing more is sent.)
                let _ = tx.send((k, f));
            }
        };
        // A video that cannot be read again leaves the pages without full frames, not the review.
        let _ = ingest::frames_at_each(video, &wanted, &IngestOptions { sampling: ingest::Sampling::All, ..opts.clone() }, &mut send);
        drop(tx);
        writer.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

/// One best view's files from its full frame: `best.png` and `frame.jpg` in `folder`.
fn write_view(folder: &Path, b: [f64; 4], f: Frame) -> Result<(), ReportError> {
    let tb = TrackBox { frame_index: f.index, time_s: f.time_s, x0: b[0], y0: b[1], x1: b[2], y1: b[3], score: 0.0 };
    let size = view_size(&tb);
    save_png(&folder.join("best.png"), &crop_sized(&f, &tb, (1.0, 1.0), size), size as u32, size as u32)?;
    let Some(mut img) = image::RgbImage::from_raw(f.width, f.height, f.rgb) else { return Ok(()) };
    draw_box(&mut img, b);
    let p = folder.join("frame.jpg");
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 88).encode_image(&img).map_err(image_err(&p))?;
    crate::files::write_replacing(&p, &jpeg).map_err(|source| ReportError::Write { path: p.clone(), source })
}

/// A 2-pixel yellow box just outside the object's box, edged in black so that it shows on any
/// water.
fn draw_box(img: &mut image::RgbImage, b: [f64; 4]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (x0, y0, x1, y1) = (b[0].floor() as i64 - 1, b[1].floor() as i64 - 1, b[2].ceil() as i64, b[3].ceil() as i64);
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && x < w && y < h {
            img.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    };
    for (e, c) in [(0i64, [0u8, 0, 0]), (1, [255, 220, 0]), (2, [255, 220, 0]), (3, [0, 0, 0])] {
        for x in (x0 - e)..=(x1 + e) {
            put(x, y0 - e, c);
            put(x, y1 + e, c);
        }
        for y in (y0 - e)..=(y1 + e) {
            put(x0 - e, y, c);
            put(x1 + e, y, c);
        }
    }
}

/// The file that marks a report folder written by [`render_from_db`] (whose report.sqlite may
/// be replaced by the next).
pub const FROM_DB_MARKER: &str = ".vip-review-from-db";

/// What [`render_from_db`] wrote.
pub struct Written {
    pub videos: usize,
    pub objects: usize,
}

/// The report of an archive reviewed by workers, from the shared database: `out`'s
/// report.sqlite replaced by the database's rows, each result's files written, files of
/// objects and videos no longer there removed, every page rendered.
pub fn render_from_db(db: &crate::store::pg::PgStore, out: &Path) -> Result<Written, ReportError> {
    let path = out.join(DB_NAME);
    // A report a review wrote here is not replaced: its results are in no other database.
    let marker = out.join(FROM_DB_MARKER);
    if std::fs::symlink_metadata(&path).is_ok() && !marker.is_file() {
        return Err(ReportError::Store(crate::store::StoreError::Invalid {
            path,
            reason: "a review's report is here (not one written from a shared database); give render --db another --out".into(),
        }));
    }
    for suffix in ["", "-wal", "-shm"] {
        let p = out.join(format!("{DB_NAME}{suffix}"));
        if std::fs::symlink_metadata(&p).is_ok_and(|m| m.file_type().is_symlink()) {
            std::fs::remove_file(&p).map_err(|source| ReportError::Write { path: p, source })?;
        }
    }
    write_atomic(&marker, format!("written from {}\n", db.shown()).as_bytes())?;
    let store = ReportStore::create(&path)?;
    db.export_to(&store, out)?;
    sweep(out, &store)?;
    render(out, &store)?;
    Ok(Written { videos: store.videos()?.len(), objects: store.objects()?.len() })
}

/// Renders the pages and exports from the report database in `out`.
pub fn render(out: &Path, store: &ReportStore) -> Result<(), ReportError> {
    render_pages(out, store, html::Pages::All)
}

/// Renders the index, the tables and exports over all videos, and the pages of the videos
/// `which` names with their objects' (the others' are those written when they were reviewed).
pub fn render_pages(out: &Path, store: &ReportStore, which: html::Pages) -> Result<(), ReportError> {
    let data = html::ReportData::load(store, out)?;
    let parts: Vec<PathBuf> = data.videos.iter().map(|v| out.join(video_folder(v.row.id))).collect();
    tables::join(out, &parts)?;
    export::write_all(out, &data, store, &which)?;
    html::write_all(out, &data, store, which)
}

/// A CSV cell as a spreadsheet may safely open it: text starting with `=`, `+`, `-`, `@`, a tab
/// or a carriage return (what Excel, LibreOffice and Sheets read as a formula) gets a leading
/// `'` (OWASP's advice against CSV injection: a class renamed `=HYPERLINK(…)`, a video called
/// `-2+3+cmd|…`); numbers such as `-1` or `-12.5e-3` stay numbers.
pub fn spreadsheet_safe(cell: &[u8]) -> std::borrow::Cow<'_, [u8]> {
    let risky = matches!(cell.first(), Some(b'=' | b'+' | b'-' | b'@' | b'\t' | b'\r'));
    let number = || {
        cell.iter().all(|b| b.is_ascii_digit() || b"+-.eE".contains(b)) && std::str::from_utf8(cell).is_ok_and(|t| t.parse::<f64>().is_ok())
    };
    if risky && !number() {
        let mut v = Vec::with_capacity(cell.len() + 1);
        v.push(b'\'');
        v.extend_from_slice(cell);
        std::borrow::Cow::Owned(v)
    } else {
        std::borrow::Cow::Borrowed(cell)
    }
}

/// Writes one CSV record with each cell [`spreadsheet_safe`] (cells that need no `'` are not
/// copied).
fn write_safe_record<W: std::io::Write, I: IntoIterator<Item = T>, T: AsRef<[u8]>>(w: &mut csv::Writer<W>, fields: I) -> csv::Result<()> {
    let fields: Vec<T> = fields.into_iter().collect();
    w.write_record(fields.iter().map(|f| spreadsheet_safe(f.as_ref())))
}

/// Writes `bytes` to `path` whole ([`crate::files::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    crate::files::write_atomic(path, bytes).map_err(|source| ReportError::Write { path: path.to_owned(), source })
}

#[cfg(test)]
mod tests {
    /// Issue 26 item 7: a run that ends without its end recorded — an early return, a panic
    /// unwinding — is left `failed` with the reason, never `running`.
    #[test]
    fn a_run_dropped_before_its_end_or_by_a_panic_is_recorded_failed() {
        let open = |dir: &std::path::Path| {
            let nav = super::NavChoice { files: Vec::new(), tolerance_s: 1.0, start_time: None };
            let folder = super::ReportFolder::open(dir).unwrap();
            super::ReportSink::start(folder, &serde_json::json!({}), &serde_json::json!([]), Default::default(), nav, &[], true).unwrap()
        };
        let status = |dir: &std::path::Path| {
            let r = crate::store::ReportStore::open(&dir.join(super::DB_NAME)).unwrap().runs().unwrap().remove(0);
            (r.status, r.error.unwrap_or_default())
        };
        let a = tempfile::tempdir().unwrap();
        drop(open(a.path()));
        let (s, e) = status(a.path());
        assert!(s == "failed" && e.contains("stopped before its end") && !e.contains("panic"), "{s} {e}");
        let b = tempfile::tempdir().unwrap();
        let path = b.path().to_owned();
        let caught = std::panic::catch_unwind(move || {
            let _sink = open(&path);
            panic!("a bug half-way through a run");
        });
        assert!(caught.is_err());
        let (s, e) = status(b.path());
        assert!(s == "failed" && e.contains("panic"), "{s} {e}");
    }

    #[test]
    fn formulas_are_neutralised_and_numbers_stay_numbers() {
        let safe = |c: &str| String::from_utf8(super::spreadsheet_safe(c.as_bytes()).into_owned()).unwrap();
        for bad in ["=1+1", "=HYPERLINK(\"http://x\",\"y\")", "@SUM(A1)", "+A1", "-2+3+cmd|' /C calc'!A0", "\tx", "\rx", "-inf", "-"] {
            assert_eq!(safe(bad), format!("'{bad}"));
        }
        for ok in ["-1", "-12.5e-3", "+3", "0.25", "crab", "", "2026-06-01T08:00:00Z", "00:00:01.000", "a=b"] {
            assert_eq!(safe(ok), ok);
        }
    }

    use super::*;
    use crate::store::{StepRow, VideoRow};

    /// A best view that cannot be written stops the writing with an error naming its file; the
    /// frames still being sought are dropped, not left waiting for the writer.
    #[test]
    fn a_best_view_that_cannot_be_written_is_an_error_naming_its_file() {
        let video = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/dive-0001/video.mp4");
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("no-such-folder");
        let views: Vec<_> = (0..6u64).map(|i| (missing.clone(), i * 25, i as f64, [10.0, 10.0, 60.0, 60.0])).collect();
        let err = write_full_frames(&video, &views, &IngestOptions::default()).unwrap_err();
        assert!(err.to_string().contains("no-such-folder"), "{err}");
        let ok = dir.path().join("there");
        std::fs::create_dir(&ok).unwrap();
        let views: Vec<_> = (0..3u64).map(|i| (ok.clone(), i * 25, i as f64, [10.0, 10.0, 60.0, 60.0])).collect();
        write_full_frames(&video, &views, &IngestOptions::default()).unwrap();
        assert!(ok.join("best.png").is_file() && ok.join("frame.jpg").is_file());
    }

    #[test]
    fn class_names_a_user_typed_are_escaped_in_every_page_and_quoted_in_the_csv() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::create(&dir.path().join(DB_NAME)).unwrap();
        let run = store.begin_run("vip-review test", "2026-12-15T00:00:00Z", "{}", "[]").unwrap();
        let v = VideoRow {
            run_id: run,
            path: "dive.mp4".into(),
            status: "done".into(),
            fps: Some(25.0),
            duration_s: Some(10.0),
            start_utc: Some("2026-06-01T08:00:00.000Z".into()),
            ..Default::default()
        };
        let vid = store.add_video(&v).unwrap();
        let evil = "<img src=x onerror=alert(1)>, \"Asterias\"";
        let o = ObjectRow {
            id: 1,
            video_id: vid,
            track: 1,
            first_frame: 25,
            last_frame: 50,
            start_s: 1.0,
            end_s: 2.0,
            class: Some(evil.into()),
            is_new: Some(false),
            probability: Some(0.8),
            best_view_frame: Some(30),
            best_view_time_s: Some(1.2),
            folder: object_folder(1),
            ..Default::default()
        };
        let step =
            StepRow { step: 0, crop: 0, class: evil.into(), probability: 0.8, confidence: 1.0, entropy: 0.2, action: "known".into() };
        store
            .add_object(
                &o,
                &[DetectionRow { frame_index: 30, time_s: 1.2, x0: 1.0, y0: 2.0, x1: 10.0, y1: 12.0, score: 80.0 }],
                &[],
                &[step],
            )
            .unwrap();
        store.set_classes(run, &[evil.into()]).unwrap();
        store.finish_run(run, "2026-12-15T00:01:00Z", "finished", None).unwrap();
        render(dir.path(), &store).unwrap();
        for page in ["index.html", "objects/00001/index.html"] {
            let html = std::fs::read_to_string(dir.path().join(page)).unwrap();
            assert!(!html.contains("<img src=x"), "{page} has the raw name");
            assert!(html.contains("&lt;img src=x onerror=alert(1)&gt;"), "{page}");
        }
        let csv = std::fs::read_to_string(dir.path().join("objects.csv")).unwrap();
        assert!(csv.contains("\"<img src=x onerror=alert(1)>, \"\"Asterias\"\"\""), "{csv}");
        // The wall-clock times are the video's start plus the presentation time.
        assert!(csv.contains("2026-06-01T08:00:01.200Z"), "{csv}");
    }

    /// A long survey's report holds thousands of objects: the data every page shares (index,
    /// exports) carries no object's per-frame boxes, crops or steps — each object's page reads
    /// its own from the database as it is written, so rendering stays small however many
    /// objects there are (`examples/report_memory` measures it).
    #[test]
    fn object_pages_read_their_own_details_and_the_shared_data_holds_none() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::create(&dir.path().join(DB_NAME)).unwrap();
        let run = store.begin_run("vip-review test", "2026-12-16T00:00:00Z", "{}", "[]").unwrap();
        let vid = store
            .add_video(&VideoRow {
                run_id: run,
                path: "dive.mp4".into(),
                status: "done".into(),
                fps: Some(25.0),
                duration_s: Some(60.0),
                ..Default::default()
            })
            .unwrap();
        for (id, boxes, action) in [(1i64, 3usize, "known"), (2, 7, "new")] {
            let o = ObjectRow {
                id,
                video_id: vid,
                track: id,
                first_frame: 25 * id,
                last_frame: 25 * id + 50,
                start_s: id as f64,
                end_s: id as f64 + 2.0,
                class: Some(format!("kind-{id}")),
                is_new: Some(action == "new"),
                best_view_frame: Some(25 * id + 5),
                folder: object_folder(id),
                ..Default::default()
            };
            let dets: Vec<DetectionRow> = (0..boxes)
                .map(|k| DetectionRow {
                    frame_index: 25 * id + 5 * k as i64,
                    time_s: id as f64 + 0.2 * k as f64,
                    x0: 10.0 * id as f64,
                    y0: 2.0,
                    x1: 40.0,
                    y1: 30.0,
                    score: 50.0,
                })
                .collect();
            let step = StepRow {
                step: 0,
                crop: 0,
                class: format!("kind-{id}"),
                probability: 0.5,
                confidence: 1.0,
                entropy: 0.3,
                action: action.into(),
            };
            store.add_object(&o, &dets, &[], &[step]).unwrap();
        }
        store.finish_run(run, "2026-12-16T00:01:00Z", "finished", None).unwrap();
        let data = html::ReportData::load(&store, dir.path()).unwrap();
        let shared = serde_json::to_string(&data).unwrap();
        for key in ["\"detections\"", "\"crops\"", "\"steps\"", "\"best_box\""] {
            assert!(!shared.contains(key), "the shared report data carries {key}");
        }
        render(dir.path(), &store).unwrap();
        for (id, boxes, action, x0) in [(1, 3, "known", 10), (2, 7, "new", 20)] {
            let page = std::fs::read_to_string(dir.path().join(object_folder(id)).join("index.html")).unwrap();
            assert!(page.contains(&format!("{boxes} analysed frames")), "object {id}: {page}");
            assert!(page.contains(&format!("<td>{action}</td>")), "object {id}'s step");
            assert!(page.contains(&format!("Box {x0}, 2 – 40, 30")), "object {id}'s best box");
        }
        let viame = std::fs::read_to_string(dir.path().join("tracks.viame.csv")).unwrap();
        assert_eq!(viame.lines().filter(|l| !l.starts_with('#')).count(), 10, "{viame}");
    }

    /// Issue 27 item 2: an archive's index stays light — past `GALLERY_MAX` objects it shows no
    /// gallery (each video's page has its own) and the objects are not in its page at all —
    /// while the counts, the video table and the class plot cover every video.
    #[test]
    fn an_index_over_more_objects_than_a_gallery_holds_leaves_them_to_the_video_pages() {
        use crate::store::{ObjectRow, ReportStore, VideoRow};
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::open(&dir.path().join(super::DB_NAME)).unwrap();
        let run = store.begin_run("vip-review test", "2026-12-19T00:00:00Z", "{}", "[]").unwrap();
        let per_video = html::GALLERY_MAX / 2 + 1;
        let mut id = 0;
        for k in 0..3 {
            let start = format!("2026-06-0{}T08:00:00.000Z", k + 1);
            let v = VideoRow {
                run_id: run,
                path: format!("/archive/dive{k}/video.mp4"),
                status: "done".into(),
                duration_s: Some(600.0),
                start_utc: Some(start),
                attempts: 1,
                ..Default::default()
            };
            let vid = store.add_video(&v).unwrap();
            for t in 0..per_video {
                id += 1;
                let o = ObjectRow {
                    id,
                    video_id: vid,
                    track: t as i64,
                    start_s: t as f64,
                    end_s: t as f64 + 0.5,
                    class: Some(if t % 3 == 0 { "crab".into() } else { "fish".into() }),
                    is_new: Some(false),
                    folder: object_folder(id),
                    ..Default::default()
                };
                store.add_object(&o, &[], &[], &[]).unwrap();
            }
        }
        store.finish_run(run, "2026-12-19T00:01:00Z", "finished", None).unwrap();
        render(dir.path(), &store).unwrap();
        let index = std::fs::read_to_string(dir.path().join("index.html")).unwrap();
        assert_eq!(index.matches("class=\"card\"").count(), 0, "no gallery on the index");
        assert!(index.contains("id=\"no-gallery\""), "and it says where the objects are");
        assert!(index.contains(&format!("id=\"count-objects\">{}<", 3 * per_video)), "the count covers every video");
        assert!(!index.contains("best.png"), "no object is in the index's page");
        assert_eq!(index.matches("class=\"video-row\"").count(), 3);
        for v in store.videos().unwrap() {
            assert!(index.contains(&format!("href=\"{}\"", html::video_page(v.id))), "a link to video {}'s page", v.id);
            let page = std::fs::read_to_string(dir.path().join(html::video_page(v.id))).unwrap();
            assert_eq!(page.matches("class=\"card\"").count(), per_video, "video {}'s page has its objects", v.id);
            assert!(page.contains("href=\"../../objects"), "links lead up to the report's folder");
        }
        assert!(index.contains("id=\"class-plot\"") && index.contains("2026-06-03"), "the plot over the archive");
        assert!(index.contains("dive0&#x2F;video.mp4") && index.contains("dive2&#x2F;video.mp4"), "videos told apart by their folders");
    }
}
