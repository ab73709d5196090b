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
}

/// Everything in a report database, ready for the pages and exports.
#[derive(Clone, Debug, Serialize)]
pub struct ReportData {
    pub run: RunRow,
    pub videos: Vec<VideoView>,
    pub objects: Vec<ObjectView>,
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

impl ReportData {
    /// Everything in `store`, a report written into `out`.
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
        /// A class's objects, new objects, and per video the (start, end) of each object.
        #[derive(Default)]
        struct Tally {
            objects: usize,
            new: usize,
            spans: BTreeMap<i64, Vec<(f64, f64)>>,
        }
        let mut classes: BTreeMap<String, Tally> = BTreeMap::new();
        for o in &objects {
            let name = o.row.class.clone().unwrap_or_else(|| "unclassified".into());
            let e = classes.entry(name).or_default();
            e.objects += 1;
            e.new += o.row.is_new.unwrap_or(false) as usize;
            e.spans.entry(o.row.video_id).or_default().push((o.row.start_s, o.row.end_s));
        }
        let classes = classes
            .into_iter()
            .map(|(name, Tally { objects, new, spans })| ClassCount {
                name,
                objects,
                new,
                max_n: spans.into_values().map(max_overlap).max().unwrap_or(0),
            })
            .collect();
        let mut videos = Vec::new();
        for v in videos_rows {
            let frames = store.frames(v.id)?;
            let mine: Vec<&ObjectView> = objects.iter().filter(|o| o.row.video_id == v.id).collect();
            let stem = Path::new(&v.path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let slug: String = format!("{}-{stem}", v.id)
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
                .collect();
            videos.push(VideoView {
                name: file_name(&v.path),
                slug,
                duration_hms: v.duration_s.map_or("unknown".into(), |d| format_hms(d, 3)),
                objects: mine.len(),
                frames_anomalous: frames.iter().filter(|f| f.anomalous).count(),
                timeline: timeline(&v, &frames, &mine),
                map: map(&v, &store.navigation(v.id)?, &mine),
                health: v
                    .health
                    .as_deref()
                    .and_then(|j| serde_json::from_str::<Vec<ConditionsRow>>(j).ok())
                    .unwrap_or_default()
                    .iter()
                    .map(HealthView::of)
                    .collect(),
                row: v,
            });
        }
        let secs: f64 = videos.iter().filter_map(|v| v.row.seconds).sum();
        Ok(ReportData {
            objects_new: objects.iter().filter(|o| o.row.is_new == Some(true)).count(),
            objects_known: objects.iter().filter(|o| o.row.is_new == Some(false)).count(),
            frames_analysed: videos.iter().filter_map(|v| v.row.frames_analysed).sum(),
            processing_hms: format_hms(secs, 1),
            library: store.classes(run.id)?.into_iter().map(|c| c.name).collect(),
            generated_at: crate::timefmt::now_iso8601(),
            tool: run.tool.clone(),
            run,
            videos,
            objects,
            classes,
        })
    }
}

const TL_WIDTH: f64 = 1000.0;
const TL_HEIGHT: f64 = 120.0;
/// Height of the score plot; the object lanes are below it.
const TL_PLOT: f64 = 80.0;

fn timeline(v: &VideoRow, frames: &[FrameRow], objects: &[&ObjectView]) -> Option<Timeline> {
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
                href: format!("{}/index.html", o.row.folder),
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

fn map(v: &VideoRow, nav: &[NavRow], objects: &[&ObjectView]) -> Option<MapView> {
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
                href: format!("{}/index.html", o.row.folder),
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
pub fn write_all(out: &Path, data: &ReportData, store: &ReportStore) -> Result<(), ReportError> {
    let tera = templates().map_err(|e| template_error(Path::new("templates"), e))?;
    let ctx = tera::Context::from_serialize(data).map_err(|e| template_error(out, e))?;
    let index = out.join("index.html");
    let html = tera.render("index.html", &ctx).map_err(|e| template_error(&index, e))?;
    write_atomic(&index, html.as_bytes())?;
    for (i, o) in data.objects.iter().enumerate() {
        let page = out.join(&o.row.folder).join("index.html");
        // Each page gets its object only (the whole report per page would be quadratic).
        let mut ctx = tera::Context::new();
        ctx.insert("tool", &data.tool);
        ctx.insert("o", &ObjectPage::load(store, o)?);
        ctx.insert("prev", &i.checked_sub(1).map(|k| data.objects[k].label.clone()));
        ctx.insert("next", &data.objects.get(i + 1).map(|n| n.label.clone()));
        let html = tera.render("object.html", &ctx).map_err(|e| template_error(&page, e))?;
        write_atomic(&page, html.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_n_counts_objects_seen_at_once() {
        assert_eq!(max_overlap(vec![]), 0);
        assert_eq!(max_overlap(vec![(0.0, 1.0), (2.0, 3.0)]), 1);
        assert_eq!(max_overlap(vec![(0.0, 5.0), (1.0, 2.0), (1.5, 6.0), (5.5, 7.0)]), 3);
        assert_eq!(max_overlap(vec![(0.0, 1.0), (1.0, 2.0)]), 2);
    }
}
