//! The HTML pages (tera templates from `templates/`, built into the binary): `index.html` with
//! the inputs, counts, a timeline of each video (inline SVG) and a filterable, sortable gallery;
//! one page per object (`objects/<id>/index.html`). No network: styles and scripts are inline,
//! images are the report's own files. Every value from the outside world (file names, class
//! names) goes through tera's autoescaping (template names end in .html).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::{write_atomic, ReportError};
use crate::store::{ConditionsRow, CropRow, DetectionRow, FrameRow, NavRow, ObjectRow, ReportStore, RunRow, StepRow, VideoRow};
use crate::timefmt::{format_hms, format_timestamp, parse_iso8601};

/// An object as the index, the timelines, maps and exports show it: what its row says, without
/// its per-frame boxes, crops and decision steps (those are read for its own page only, one
/// object at a time: a long survey's report holds thousands of objects).
#[derive(Clone, Debug, Serialize)]
pub struct ObjectView {
    pub row: ObjectRow,
    pub video: String,
    pub video_name: String,
    pub ranked: Vec<(String, f64)>,
    pub start_hms: String,
    pub end_hms: String,
    pub best_hms: String,
    pub start_utc: Option<String>,
    pub end_utc: Option<String>,
    pub best_utc: Option<String>,
    /// "59.92579883 N, 1.60322400 E, 100.6 m (interpolated)" or why there is none.
    pub position_text: String,
    pub has_frame: bool,
    pub label: String,
}

/// An object's own page: its view and, read from the database for this page alone, its boxes,
/// crops and the stop rule's steps.
#[derive(Debug, Serialize)]
pub struct ObjectPage<'a> {
    #[serde(flatten)]
    pub view: &'a ObjectView,
    pub detections: Vec<DetectionRow>,
    pub crops: Vec<CropRow>,
    pub steps: Vec<StepRow>,
    /// The best view's box, for the page's description.
    pub best_box: Option<DetectionRow>,
}

impl<'a> ObjectPage<'a> {
    pub fn load(store: &ReportStore, view: &'a ObjectView) -> Result<Self, ReportError> {
        let detections = store.detections(view.row.id)?;
        let best_box = view.row.best_view_frame.and_then(|f| detections.iter().find(|d| d.frame_index == f).cloned());
        Ok(ObjectPage { view, crops: store.crops(view.row.id)?, steps: store.steps(view.row.id)?, best_box, detections })
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct VideoView {
    pub row: VideoRow,
    pub name: String,
    /// For file names: the id and the file stem.
    pub slug: String,
    pub duration_hms: String,
    pub objects: usize,
    pub frames_anomalous: usize,
    pub timeline: Option<Timeline>,
    pub map: Option<MapView>,
    /// The detector's health figures, a row for the video or each of its stretches.
    pub health: Vec<HealthView>,
    pub objects_new: usize,
    pub objects_known: usize,
    /// Wall time its review took.
    pub seconds_hms: String,
    /// Its own page, relative to the report.
    pub page: String,
}

/// One row of a video's health table, formatted.
#[derive(Clone, Debug, Serialize)]
pub struct HealthView {
    pub span: String,
    pub normal_error: String,
    pub threshold: String,
    pub flagged: String,
    pub above_threshold: String,
    pub specks: String,
    pub overlay: String,
    pub contrast: String,
}

impl HealthView {
    fn of(r: &ConditionsRow) -> Self {
        let or_dash = |v: Option<String>| v.unwrap_or_else(|| "–".into());
        HealthView {
            span: format!("{} – {}", format_hms(r.from_s, 0), format_hms(r.to_s, 0)),
            normal_error: or_dash(r.normal_error.map(|n| match r.error_ratio {
                Some(k) => format!("{n:.1} ({k:.1}× training)"),
                None => format!("{n:.1}"),
            })),
            threshold: or_dash(r.threshold.map(|t| format!("{t:.1}"))),
            flagged: format!("{} of {} ({:.0} %)", r.flagged, r.analysed, 100.0 * r.flagged as f64 / r.analysed.max(1) as f64),
            above_threshold: format!("{:.2} %", 100.0 * r.above_threshold),
            specks: or_dash(r.specks_per_frame.map(|s| format!("{s:.0} ({})", r.particles.as_deref().unwrap_or("?")))),
            overlay: format!("{:.1} %", 100.0 * r.overlay_excluded),
            contrast: or_dash(r.picture_contrast.map(|c| format!("{c:.0}"))),
        }
    }
}

/// The ROV's track during a video and the objects on it, laid out for an inline SVG (north up,
/// metres to scale).
#[derive(Clone, Debug, Serialize)]
pub struct MapView {
    pub width: f64,
    pub height: f64,
    pub path: String,
    pub dots: Vec<Marker>,
    pub scale_px: f64,
    pub scale_label: String,
    pub span_label: String,
}

/// A video's timeline, laid out for an inline SVG.
#[derive(Clone, Debug, Serialize)]
pub struct Timeline {
    pub width: f64,
    pub height: f64,
    /// The anomaly score polyline ("x,y x,y …").
    pub points: String,
    pub ticks: Vec<Tick>,
    pub markers: Vec<Marker>,
    pub max_score: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Tick {
    pub x: f64,
    pub label: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Marker {
    pub x: f64,
    pub w: f64,
    pub y: f64,
    pub id: i64,
    pub href: String,
    pub title: String,
    pub is_new: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct ClassCount {
    pub name: String,
    pub objects: usize,
    pub new: usize,
    /// Max-N: the most objects of the class seen at the same time in one video.
    pub max_n: usize,
    /// Videos it was seen in.
    pub videos: usize,
}

/// Objects of the main classes in each video over the archive, for an inline SVG: a line per
/// class, a point per video in order of its start (wall clock where known, else review order).
#[derive(Clone, Debug, Serialize)]
pub struct ClassPlot {
    pub width: f64,
    pub height: f64,
    pub max: usize,
    pub series: Vec<Series>,
    pub ticks: Vec<Tick>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Series {
    pub name: String,
    pub points: String,
    pub colour: usize,
}

/// Totals over the report's videos.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Totals {
    pub videos: usize,
    pub done: usize,
    pub failed: usize,
    pub with_warnings: usize,
    pub video_hms: String,
}

/// Everything in a report database, ready for the pages and exports.
#[derive(Clone, Debug, Serialize)]
pub struct ReportData {
    /// "index" (the whole report) or "video" (one video's page, `videos/<id>/index.html`).
    pub page: String,
    /// What links from the page start with to reach the report's folder ("" or "../../").
    pub base: String,
    /// Whether the page shows each video's health, timeline and map (a video's page, or an
    /// index of one video), and its gallery of objects (not on an index of more than
    /// [`GALLERY_MAX`] objects: each video's page has its own).
    pub detail: bool,
    pub gallery: bool,
    pub totals: Totals,
    pub class_plot: Option<ClassPlot>,
    pub run: RunRow,
    pub videos: Vec<VideoView>,
    /// The objects (given to the page's template only when it shows the gallery: thousands
    /// of them are the bulk of an archive's report).
    #[serde(skip)]
    pub objects: Vec<ObjectView>,
    pub objects_total: usize,
    pub classes: Vec<ClassCount>,
    pub library: Vec<String>,
    pub objects_new: usize,
    pub objects_known: usize,
    pub frames_analysed: i64,
    pub processing_hms: String,
    pub generated_at: String,
    pub tool: String,
}

fn utc(start: Option<f64>, t: f64) -> Option<String> {
    start.map(|s| format_timestamp(s + t, 3))
}

fn file_name(p: &str) -> String {
    Path::new(p).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| p.to_string())
}

/// Max-N of one class: the most intervals open at once.
fn max_overlap(mut spans: Vec<(f64, f64)>) -> usize {
    let mut events: Vec<(f64, i32)> = spans.drain(..).flat_map(|(a, b)| [(a, 1), (b, -1)]).collect();
    // At equal times an object starting counts with one ending there (both visible then).
    events.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
    let (mut open, mut best) = (0i32, 0i32);
    for (_, d) in events {
        open += d;
        best = best.max(open);
    }
    best as usize
}

/// The most objects the index's gallery shows; beyond, each video's page has its own.
pub const GALLERY_MAX: usize = 1000;

/// The page of video `id`, relative to the report.
pub fn video_page(id: i64) -> String {
    format!("{}/index.html", super::video_folder(id))
}

impl ReportData {
    /// The whole report in `store`, written into `out`, for its index (with the details of
    /// its video when it has one).
    pub fn load(store: &ReportStore, out: &Path) -> Result<Self, ReportError> {
        let run = store.runs()?.pop().unwrap_or_default();
        let videos_rows = store.videos()?;
        let starts: BTreeMap<i64, Option<f64>> =
            videos_rows.iter().map(|v| (v.id, v.start_utc.as_deref().and_then(|t| parse_iso8601(t).ok()))).collect();
        let paths: BTreeMap<i64, String> = videos_rows.iter().map(|v| (v.id, v.path.clone())).collect();
        let mut objects = Vec::new();
        for row in store.objects()? {
            let start = starts.get(&row.video_id).copied().flatten();
            let position_text = match (row.latitude, row.longitude) {
                (Some(la), Some(lo)) => format!(
                    "{:.6}° {}, {:.6}° {}{}{}",
                    la.abs(),
                    if la >= 0.0 { "N" } else { "S" },
                    lo.abs(),
                    if lo >= 0.0 { "E" } else { "W" },
                    row.depth_m.map_or(String::new(), |d| format!(", depth {d:.1} m")),
                    row.position_method.as_deref().map_or(String::new(), |m| format!(" ({m})"))
                ),
                _ => row.position_note.clone().unwrap_or_else(|| "no position".into()),
            };
            let best_t = row.best_view_time_s.unwrap_or(row.start_s);
            let video = paths.get(&row.video_id).cloned().unwrap_or_default();
            objects.push(ObjectView {
                video_name: file_name(&video),
                video,
                ranked: row.ranked.as_deref().and_then(|r| serde_json::from_str(r).ok()).unwrap_or_default(),
                start_hms: format_hms(row.start_s, 3),
                end_hms: format_hms(row.end_s, 3),
                best_hms: format_hms(best_t, 3),
                start_utc: utc(start, row.start_s),
                end_utc: utc(start, row.end_s),
                best_utc: utc(start, best_t),
                position_text,
                has_frame: out.join(&row.folder).join("frame.jpg").is_file(),
                label: format!("{:05}", row.id),
                row,
            });
        }
        let anomalous = store.anomalous_frames()?;
        let names = display_names(&videos_rows);
        let mut videos = Vec::new();
        for (v, name) in videos_rows.into_iter().zip(names) {
            let mine: Vec<&ObjectView> = objects.iter().filter(|o| o.row.video_id == v.id).collect();
            let stem = Path::new(&v.path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let slug: String = format!("{}-{stem}", v.id)
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
                .collect();
            videos.push(VideoView {
                name,
                slug,
                duration_hms: v.duration_s.map_or("unknown".into(), |d| format_hms(d, 3)),
                objects: mine.len(),
                objects_new: mine.iter().filter(|o| o.row.is_new == Some(true)).count(),
                objects_known: mine.iter().filter(|o| o.row.is_new == Some(false)).count(),
                frames_anomalous: anomalous.get(&v.id).copied().unwrap_or(0) as usize,
                timeline: None,
                map: None,
                health: v
                    .health
                    .as_deref()
                    .and_then(|j| serde_json::from_str::<Vec<ConditionsRow>>(j).ok())
                    .unwrap_or_default()
                    .iter()
                    .map(HealthView::of)
                    .collect(),
                seconds_hms: v.seconds.map_or("–".into(), |s| format_hms(s, 1)),
                page: video_page(v.id),
                row: v,
            });
        }
        let secs: f64 = videos.iter().filter_map(|v| v.row.seconds).sum();
        let totals = Totals {
            videos: videos.len(),
            done: videos.iter().filter(|v| v.row.status == "done").count(),
            failed: videos.iter().filter(|v| v.row.status == "failed").count(),
            with_warnings: videos.iter().filter(|v| v.row.warnings.is_some()).count(),
            video_hms: format_hms(videos.iter().filter_map(|v| v.row.duration_s).sum(), 0),
        };
        let mut data = ReportData {
            page: "index".into(),
            base: String::new(),
            detail: false,
            gallery: objects.len() <= GALLERY_MAX,
            class_plot: class_plot(&videos, &objects, &starts),
            totals,
            objects_new: objects.iter().filter(|o| o.row.is_new == Some(true)).count(),
            objects_known: objects.iter().filter(|o| o.row.is_new == Some(false)).count(),
            frames_analysed: videos.iter().filter_map(|v| v.row.frames_analysed).sum(),
            processing_hms: format_hms(secs, 1),
            library: store.classes(run.id)?.into_iter().map(|c| c.name).collect(),
            generated_at: crate::timefmt::now_iso8601(),
            tool: run.tool.clone(),
            classes: class_counts(&objects),
            objects_total: objects.len(),
            run,
            videos,
            objects,
        };
        if data.videos.len() == 1 {
            data.detail = true;
            data.gallery = true;
            let id = data.videos[0].row.id;
            add_details(&mut data.videos[0], &data.objects.iter().filter(|o| o.row.video_id == id).collect::<Vec<_>>(), store, "")?;
        }
        Ok(data)
    }

    /// The page of video `id` of the report `all` ([`ReportData::load`]): its details, its
    /// objects, its classes; links lead back up to the report's folder.
    pub fn for_video(all: &ReportData, store: &ReportStore, id: i64) -> Result<Option<Self>, ReportError> {
        let Some(video) = all.videos.iter().find(|v| v.row.id == id) else { return Ok(None) };
        let objects: Vec<ObjectView> = all.objects.iter().filter(|o| o.row.video_id == id).cloned().collect();
        let mut video = video.clone();
        let base = "../../";
        add_details(&mut video, &objects.iter().collect::<Vec<_>>(), store, base)?;
        Ok(Some(ReportData {
            page: "video".into(),
            base: base.into(),
            detail: true,
            gallery: true,
            totals: Totals::default(),
            class_plot: None,
            run: all.run.clone(),
            objects_new: video.objects_new,
            objects_known: video.objects_known,
            frames_analysed: video.row.frames_analysed.unwrap_or(0),
            processing_hms: video.seconds_hms.clone(),
            classes: class_counts(&objects),
            library: all.library.clone(),
            generated_at: all.generated_at.clone(),
            tool: all.tool.clone(),
            videos: vec![video],
            objects_total: objects.len(),
            objects,
        }))
    }
}

/// The names videos are shown by: their file names, or where two share one (`2019/dive1/video.mp4`
/// and `2019/dive2/video.mp4`), as many of their last path components as tell them apart.
fn display_names(videos: &[VideoRow]) -> Vec<String> {
    let parts: Vec<Vec<String>> = videos
        .iter()
        .map(|v| Path::new(&v.path).components().rev().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect())
        .collect();
    let tail = |p: &[String], k: usize| p.iter().take(k).rev().cloned().collect::<Vec<_>>().join("/");
    (0..videos.len())
        .map(|i| {
            let p = &parts[i];
            let k = (1..=p.len().max(1))
                .find(|&k| parts.iter().enumerate().all(|(j, q)| j == i || tail(q, k) != tail(p, k)))
                .unwrap_or(p.len());
            if p.is_empty() {
                videos[i].path.clone()
            } else {
                tail(p, k)
            }
        })
        .collect()
}

/// A video's timeline and map, from its frames and navigation (read for it alone).
fn add_details(v: &mut VideoView, objects: &[&ObjectView], store: &ReportStore, base: &str) -> Result<(), ReportError> {
    let frames = store.frames(v.row.id)?;
    v.timeline = timeline(&v.row, &frames, objects, base);
    v.map = map(&v.row, &store.navigation(v.row.id)?, objects, base);
    Ok(())
}

/// Each class's objects, new objects, Max-N and videos.
fn class_counts(objects: &[ObjectView]) -> Vec<ClassCount> {
    /// A class's objects, new objects, and per video the (start, end) of each object.
    #[derive(Default)]
    struct Tally {
        objects: usize,
        new: usize,
        spans: BTreeMap<i64, Vec<(f64, f64)>>,
    }
    let mut classes: BTreeMap<String, Tally> = BTreeMap::new();
    for o in objects {
        let name = o.row.class.clone().unwrap_or_else(|| "unclassified".into());
        let e = classes.entry(name).or_default();
        e.objects += 1;
        e.new += o.row.is_new.unwrap_or(false) as usize;
        e.spans.entry(o.row.video_id).or_default().push((o.row.start_s, o.row.end_s));
    }
    classes
        .into_iter()
        .map(|(name, Tally { objects, new, spans })| ClassCount {
            name,
            objects,
            new,
            videos: spans.len(),
            max_n: spans.into_values().map(max_overlap).max().unwrap_or(0),
        })
        .collect()
}

const PLOT_WIDTH: f64 = 1000.0;
const PLOT_HEIGHT: f64 = 160.0;
/// Classes drawn in the plot (the most frequent).
const PLOT_CLASSES: usize = 6;

/// Objects of the main classes per video over the archive (two videos or more).
fn class_plot(videos: &[VideoView], objects: &[ObjectView], starts: &BTreeMap<i64, Option<f64>>) -> Option<ClassPlot> {
    let mut order: Vec<&VideoView> = videos.iter().filter(|v| v.row.status == "done").collect();
    if order.len() < 2 || objects.is_empty() {
        return None;
    }
    let start = |v: &VideoView| starts.get(&v.row.id).copied().flatten();
    let all_dated = order.iter().all(|v| start(v).is_some());
    if all_dated {
        order.sort_by(|a, b| start(a).unwrap().total_cmp(&start(b).unwrap()).then(a.row.id.cmp(&b.row.id)));
    }
    let mut counts = class_counts(objects);
    counts.sort_by(|a, b| b.objects.cmp(&a.objects).then(a.name.cmp(&b.name)));
    counts.truncate(PLOT_CLASSES);
    let per: BTreeMap<(i64, String), usize> = objects.iter().fold(BTreeMap::new(), |mut m, o| {
        *m.entry((o.row.video_id, o.row.class.clone().unwrap_or_else(|| "unclassified".into()))).or_default() += 1;
        m
    });
    let max = counts
        .iter()
        .flat_map(|c| order.iter().map(|v| per.get(&(v.row.id, c.name.clone())).copied().unwrap_or(0)))
        .max()
        .unwrap_or(1)
        .max(1);
    let n = order.len();
    let x = |i: usize| 20.0 + (PLOT_WIDTH - 40.0) * i as f64 / (n - 1) as f64;
    let y = |k: usize| PLOT_HEIGHT - 4.0 - (PLOT_HEIGHT - 16.0) * k as f64 / max as f64;
    let series = counts
        .iter()
        .enumerate()
        .map(|(c, cls)| Series {
            name: cls.name.clone(),
            colour: c,
            points: order
                .iter()
                .enumerate()
                .map(|(i, v)| format!("{:.1},{:.1}", x(i), y(per.get(&(v.row.id, cls.name.clone())).copied().unwrap_or(0))))
                .collect::<Vec<_>>()
                .join(" "),
        })
        .collect();
    let every = n.div_ceil(8).max(1);
    let ticks = (0..n)
        .step_by(every)
        .map(|i| Tick {
            x: x(i),
            label: match start(order[i]) {
                Some(t) if all_dated => format_timestamp(t, 0).chars().take(10).collect(),
                _ => order[i].name.chars().take(16).collect(),
            },
        })
        .collect();
    Some(ClassPlot { width: PLOT_WIDTH, height: PLOT_HEIGHT, max, series, ticks })
}

const TL_WIDTH: f64 = 1000.0;
const TL_HEIGHT: f64 = 120.0;
/// Height of the score plot; the object lanes are below it.
const TL_PLOT: f64 = 80.0;

fn timeline(v: &VideoRow, frames: &[FrameRow], objects: &[&ObjectView], base: &str) -> Option<Timeline> {
    let end = v
        .duration_s
        .filter(|d| *d > 0.0)
        .or_else(|| frames.last().map(|f| f.time_s))
        .into_iter()
        .chain(objects.iter().map(|o| o.row.end_s))
        .fold(0.0f64, f64::max);
    if end <= 0.0 {
        return None;
    }
    let x = |t: f64| (t / end * TL_WIDTH).clamp(0.0, TL_WIDTH);
    let max = frames.iter().filter_map(|f| f.score).fold(0.0f64, f64::max).max(1e-9);
    // At most one point per SVG unit: the highest score in each.
    let mut bins: Vec<Option<f64>> = vec![None; TL_WIDTH as usize + 1];
    for f in frames {
        if let Some(s) = f.score {
            let b = &mut bins[x(f.time_s).round() as usize];
            *b = Some(b.map_or(s, |v| v.max(s)));
        }
    }
    let points = bins
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|s| format!("{i},{:.1}", TL_PLOT - s / max * (TL_PLOT - 4.0))))
        .collect::<Vec<_>>()
        .join(" ");
    let step = [1.0, 2.0, 5.0, 10.0, 15.0, 30.0, 60.0, 120.0, 300.0, 600.0, 900.0, 1800.0, 3600.0, 7200.0, 14400.0]
        .into_iter()
        .find(|s| end / s <= 10.0)
        .unwrap_or(28800.0);
    let ticks = (0..).map(|k| k as f64 * step).take_while(|t| *t <= end).map(|t| Tick { x: x(t), label: format_hms(t, 0) }).collect();
    // Object markers in lanes, so that overlapping objects stay clickable.
    let mut lanes: Vec<f64> = Vec::new();
    let markers = objects
        .iter()
        .map(|o| {
            let (a, b) = (x(o.row.start_s), x(o.row.end_s).max(x(o.row.start_s) + 3.0));
            let lane = lanes.iter().position(|&e| e < a).unwrap_or_else(|| {
                lanes.push(0.0);
                lanes.len() - 1
            });
            lanes[lane] = b + 1.0;
            Marker {
                x: a,
                w: b - a,
                y: TL_PLOT + 6.0 + (lane % 4) as f64 * 8.0,
                id: o.row.id,
                href: format!("{base}{}/index.html", o.row.folder),
                title: format!(
                    "{} {} at {} (frame {})",
                    o.label,
                    o.row.class.as_deref().unwrap_or("unclassified"),
                    o.start_hms,
                    o.row.first_frame
                ),
                is_new: o.row.is_new == Some(true),
            }
        })
        .collect();
    Some(Timeline { width: TL_WIDTH, height: TL_HEIGHT, points, ticks, markers, max_score: format!("{max:.0}") })
}

const MAP_WIDTH: f64 = 1000.0;

fn map(v: &VideoRow, nav: &[NavRow], objects: &[&ObjectView], base: &str) -> Option<MapView> {
    // The part of the log the video covers.
    let end = v.duration_s.unwrap_or(f64::INFINITY);
    let nav: Vec<&NavRow> = nav.iter().filter(|n| n.time_s >= -1.0 && n.time_s <= end + 1.0).collect();
    let placed: Vec<&&ObjectView> = objects.iter().filter(|o| o.row.latitude.is_some() && o.row.longitude.is_some()).collect();
    if nav.len() < 2 && placed.is_empty() {
        return None;
    }
    let pts: Vec<(f64, f64)> = nav
        .iter()
        .map(|n| (n.latitude, n.longitude))
        .chain(placed.iter().map(|o| (o.row.latitude.unwrap(), o.row.longitude.unwrap())))
        .collect();
    let lat0 = pts.iter().map(|p| p.0).sum::<f64>() / pts.len() as f64;
    let (mx, my) = (111_320.0 * lat0.to_radians().cos(), 110_540.0);
    let xs = pts.iter().map(|p| p.1 * mx);
    let ys = pts.iter().map(|p| -p.0 * my);
    let (x_min, x_max) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| (a.0.min(x), a.1.max(x)));
    let (y_min, y_max) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |a, y| (a.0.min(y), a.1.max(y)));
    let (span_x, span_y) = ((x_max - x_min).max(1.0), (y_max - y_min).max(1.0));
    let pad = 16.0;
    let height = ((MAP_WIDTH - 2.0 * pad) * span_y / span_x + 2.0 * pad).clamp(140.0, 420.0);
    let scale = ((MAP_WIDTH - 2.0 * pad) / span_x).min((height - 2.0 * pad) / span_y);
    // Centred in the box.
    let (ox, oy) = ((MAP_WIDTH - span_x * scale) / 2.0, (height - span_y * scale) / 2.0);
    let at = |lat: f64, lon: f64| (ox + (lon * mx - x_min) * scale, oy + (-lat * my - y_min) * scale);
    let step = nav.len().div_ceil(2000).max(1);
    let path =
        nav.iter().step_by(step).map(|n| at(n.latitude, n.longitude)).map(|(x, y)| format!("{x:.1},{y:.1}")).collect::<Vec<_>>().join(" ");
    let dots = placed
        .iter()
        .map(|o| {
            let (x, y) = at(o.row.latitude.unwrap(), o.row.longitude.unwrap());
            Marker {
                x,
                w: 0.0,
                y,
                id: o.row.id,
                href: format!("{base}{}/index.html", o.row.folder),
                title: format!("{} {} at {}, {}", o.label, o.row.class.as_deref().unwrap_or("unclassified"), o.start_hms, o.position_text),
                is_new: o.row.is_new == Some(true),
            }
        })
        .collect();
    let metres = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10_000.0, 20_000.0, 50_000.0]
        .into_iter()
        .rev()
        .find(|m| m * scale <= MAP_WIDTH / 4.0)
        .unwrap_or(1.0);
    let label = |m: f64| if m >= 1000.0 { format!("{:.0} km", m / 1000.0) } else { format!("{m:.0} m") };
    Some(MapView {
        width: MAP_WIDTH,
        height,
        path,
        dots,
        scale_px: metres * scale,
        scale_label: label(metres),
        span_label: format!("{} × {}", label(span_x.round()), label(span_y.round())),
    })
}

const INDEX: &str = include_str!("../../templates/index.html");
const OBJECT: &str = include_str!("../../templates/object.html");
const STYLE: &str = include_str!("../../templates/style.css");

/// Percent-encodes a value for a URL component (tera's own urlencode needs its builtins).
fn urlencode(value: &tera::Value, _: &std::collections::HashMap<String, tera::Value>) -> tera::Result<tera::Value> {
    let s = tera::try_get_value!("urlencode", "value", String, value);
    let out: String = s
        .bytes()
        .map(|b| if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) { (b as char).to_string() } else { format!("%{b:02X}") })
        .collect();
    Ok(tera::Value::String(out))
}

fn templates() -> Result<tera::Tera, tera::Error> {
    let mut t = tera::Tera::default();
    t.register_filter("urlencode", urlencode);
    t.add_raw_templates(vec![("style.css", STYLE), ("index.html", INDEX), ("object.html", OBJECT)])?;
    Ok(t)
}

fn template_error(path: &Path, e: tera::Error) -> ReportError {
    ReportError::Template { path: path.to_owned(), cause: e }
}

/// index.html and every object's page (each page's details read from `store` as it is written).
/// index.html, and the pages of the videos `which` names (all, or some: those a run has just
/// reviewed) with their objects' pages (each page's details read from `store` as it is written).
pub fn write_all(out: &Path, data: &ReportData, store: &ReportStore, which: Pages) -> Result<(), ReportError> {
    let tera = templates().map_err(|e| template_error(Path::new("templates"), e))?;
    let ctx = context(data).map_err(|e| template_error(out, e))?;
    let index = out.join("index.html");
    let html = tera.render("index.html", &ctx).map_err(|e| template_error(&index, e))?;
    write_atomic(&index, html.as_bytes())?;
    for v in &data.videos {
        if let Pages::Of(ids) = &which {
            if !ids.contains(&v.row.id) {
                continue;
            }
        }
        let Some(page_data) = ReportData::for_video(data, store, v.row.id)? else { continue };
        let dir = out.join(super::video_folder(v.row.id));
        for d in [out.join("videos"), dir.clone()] {
            crate::files::create_dir_nofollow(&d).map_err(|source| ReportError::Write { path: d, source })?;
        }
        let page = dir.join("index.html");
        let ctx = context(&page_data).map_err(|e| template_error(&page, e))?;
        let html = tera.render("index.html", &ctx).map_err(|e| template_error(&page, e))?;
        write_atomic(&page, html.as_bytes())?;
        // Each object's page gets its object only (the whole report per page would be
        // quadratic); previous and next are within its video.
        let objects = &page_data.objects;
        for (i, o) in objects.iter().enumerate() {
            let page = out.join(&o.row.folder).join("index.html");
            let mut ctx = tera::Context::new();
            ctx.insert("tool", &data.tool);
            ctx.insert("o", &ObjectPage::load(store, o)?);
            ctx.insert("video_page", &v.page);
            ctx.insert("prev", &i.checked_sub(1).map(|k| objects[k].label.clone()));
            ctx.insert("next", &objects.get(i + 1).map(|n| n.label.clone()));
            let html = tera.render("object.html", &ctx).map_err(|e| template_error(&page, e))?;
            write_atomic(&page, html.as_bytes())?;
        }
    }
    Ok(())
}

/// The template's context for a page of `data`: its objects only when it shows them.
fn context(data: &ReportData) -> Result<tera::Context, tera::Error> {
    let mut ctx = tera::Context::from_serialize(data)?;
    let none: &[ObjectView] = &[];
    ctx.insert("objects", if data.gallery { data.objects.as_slice() } else { none });
    Ok(ctx)
}

/// Which videos' pages (with their objects') a render writes.
#[derive(Clone, Debug, PartialEq)]
pub enum Pages {
    All,
    Of(Vec<i64>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn videos_sharing_a_file_name_are_told_apart_by_their_folders() {
        let v = |p: &str| VideoRow { path: p.into(), ..Default::default() };
        let rows = [v("/a/2019/dive1/video.mp4"), v("/a/2019/dive2/video.mp4"), v("/a/other.mp4"), v("/b/2020/dive1/video.mp4")];
        assert_eq!(display_names(&rows), ["2019/dive1/video.mp4", "dive2/video.mp4", "other.mp4", "2020/dive1/video.mp4"]);
    }

    #[test]
    fn max_n_counts_objects_seen_at_once() {
        assert_eq!(max_overlap(vec![]), 0);
        assert_eq!(max_overlap(vec![(0.0, 1.0), (2.0, 3.0)]), 1);
        assert_eq!(max_overlap(vec![(0.0, 5.0), (1.0, 2.0), (1.5, 6.0), (5.5, 7.0)]), 3);
        assert_eq!(max_overlap(vec![(0.0, 1.0), (1.0, 2.0)]), 2);
    }
}
