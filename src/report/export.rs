//! Exports next to index.html, in the formats the field loads: `objects.csv` (one row per
//! object), VIAME CSV (`tracks.viame.csv`, loadable in DIVE) and Darwin Core occurrences
//! (`occurrences.csv`, objects with a position).

use std::path::Path;

use super::html::{ObjectView, ReportData};
use super::{write_atomic, ReportError};
use crate::store::ReportStore;
use crate::timefmt::format_hms;

/// A CSV table in memory: fields quoted where they hold a comma, a quote or a line break,
/// lines ended by `\n`; rows may differ in length (VIAME's class/score pairs).
fn table() -> csv::Writer<Vec<u8>> {
    csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).flexible(true).from_writer(Vec::new())
}

/// Appends one row, each cell [`super::spreadsheet_safe`] (writing to memory cannot fail but for
/// a bug).
fn row<I: IntoIterator<Item = T>, T: AsRef<[u8]>>(w: &mut csv::Writer<Vec<u8>>, fields: I) {
    super::write_safe_record(w, fields).expect("a CSV row written to memory");
}

fn text(w: csv::Writer<Vec<u8>>) -> String {
    String::from_utf8(w.into_inner().expect("a CSV table in memory")).expect("CSV of UTF-8 fields")
}

fn opt(x: Option<f64>, decimals: usize) -> String {
    x.map_or(String::new(), |v| format!("{v:.decimals$}"))
}

/// objects.csv and occurrences.csv over all videos, and the VIAME file of each video `which`
/// names or whose file is missing (the others' are as written when they were reviewed).
pub fn write_all(out: &Path, data: &ReportData, store: &ReportStore, which: &super::html::Pages) -> Result<(), ReportError> {
    write_atomic(&out.join("objects.csv"), objects_csv(data).as_bytes())?;
    write_atomic(&out.join("occurrences.csv"), occurrences_csv(data).as_bytes())?;
    let videos: Vec<i64> = data.videos.iter().filter(|v| v.row.status != "failed").map(|v| v.row.id).collect();
    let mut written = Vec::new();
    for v in &data.videos {
        if v.row.status == "failed" {
            continue;
        }
        // One VIAME file a video (DIVE loads one a video): tracks.viame.csv when there is one.
        let name = if videos.len() == 1 { "tracks.viame.csv".to_string() } else { format!("tracks-{}.viame.csv", v.slug) };
        let wanted = match which {
            super::html::Pages::All => true,
            super::html::Pages::Of(ids) => ids.contains(&v.row.id),
        };
        if wanted || !out.join(&name).is_file() {
            write_atomic(&out.join(&name), viame_csv(data, store, v.row.id, v.row.fps.unwrap_or(25.0))?.as_bytes())?;
        }
        written.push(name);
    }
    // Those of videos the report no longer holds (redone, or a batch's files when there is one
    // video now) go.
    let listing = std::fs::read_dir(out).map_err(|source| ReportError::Write { path: out.to_owned(), source })?;
    for entry in listing.flatten() {
        let Some(name) = entry.file_name().to_str().map(str::to_string) else { continue };
        let viame = name == "tracks.viame.csv" || (name.starts_with("tracks-") && name.ends_with(".viame.csv"));
        if viame && !written.contains(&name) && !entry.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_file(entry.path()).map_err(|source| ReportError::Write { path: entry.path(), source })?;
        }
    }
    Ok(())
}

/// One row per object.
pub fn objects_csv(data: &ReportData) -> String {
    let mut w = table();
    row(
        &mut w,
        "object_id,video,start_s,end_s,start_hms,end_hms,start_utc,end_utc,first_frame,last_frame,latitude,longitude,depth_m,position,folder,class,is_new,probability,confidence,entropy,crops_used,decided_by,best_view_frame,best_view_time_s,best_view_utc"
            .split(','),
    );
    for o in &data.objects {
        let r = &o.row;
        row(
            &mut w,
            [
                r.id.to_string(),
                o.video.clone(),
                format!("{:.6}", r.start_s),
                format!("{:.6}", r.end_s),
                format_hms(r.start_s, 3),
                format_hms(r.end_s, 3),
                o.start_utc.clone().unwrap_or_default(),
                o.end_utc.clone().unwrap_or_default(),
                r.first_frame.to_string(),
                r.last_frame.to_string(),
                opt(r.latitude, 8),
                opt(r.longitude, 8),
                opt(r.depth_m, 2),
                o.position_text.clone(),
                format!("{}/", r.folder),
                r.class.clone().unwrap_or_default(),
                r.is_new.map_or("", |n| if n { "true" } else { "false" }).to_string(),
                opt(r.probability, 4),
                opt(r.confidence, 4),
                opt(r.entropy, 4),
                r.crops_used.map_or(String::new(), |n| n.to_string()),
                r.decided_by.clone().unwrap_or_default(),
                r.best_view_frame.map_or(String::new(), |n| n.to_string()),
                opt(r.best_view_time_s, 6),
                o.best_utc.clone().unwrap_or_default(),
            ],
        );
    }
    text(w)
}

/// The class/score pairs of an object, best first: a known object's most likely classes; a new
/// one's own class (score 1: it is the only member) and then the known classes it resembles;
/// an object nobody judged is "unclassified".
pub fn class_pairs(o: &ObjectView) -> Vec<(String, f64)> {
    match (&o.row.class, o.row.is_new) {
        (Some(c), Some(true)) => std::iter::once((c.clone(), 1.0)).chain(o.ranked.iter().cloned()).collect(),
        (Some(c), _) if !o.ranked.is_empty() => {
            let mut pairs = o.ranked.clone();
            if pairs[0].0 != *c {
                pairs.insert(0, (c.clone(), o.row.probability.unwrap_or(0.0)));
            }
            pairs
        }
        (Some(c), _) if !c.is_empty() => vec![(c.clone(), o.row.probability.unwrap_or(1.0))],
        _ => vec![("unclassified".into(), 1.0)],
    }
}

/// VIAME CSV (DIVE's import format) of one video: per detection its track, video time,
/// 0-based frame index, box, detection confidence, -1 for the length, class/score pairs and
/// `(trk-atr) is_new`. Each object's boxes are read from `store` in turn.
pub fn viame_csv(data: &ReportData, store: &ReportStore, video: i64, fps: f64) -> Result<String, ReportError> {
    let mut s = String::new();
    s.push_str("# 1: Detection or Track-id,2: Video or Image Identifier,3: Unique Frame Identifier,4-7: Img-bbox(TL_x,TL_y,BR_x,BR_y),8: Detection or Length Confidence,9: Target Length (0 or -1 if invalid),10-11+: Repeated Species,Confidence Pairs or Attributes\n");
    s.push_str(&format!("# metadata,fps: {},exported_by: vip-review {}\n", trim_float(fps), env!("CARGO_PKG_VERSION")));
    let mut w = table();
    for o in data.objects.iter().filter(|o| o.row.video_id == video) {
        let pairs: Vec<String> = class_pairs(o).into_iter().flat_map(|(c, p)| [c, format!("{p:.4}")]).collect();
        let is_new = match o.row.is_new {
            Some(true) => Some("(trk-atr) is_new true"),
            Some(false) => Some("(trk-atr) is_new false"),
            None => None,
        };
        for d in &store.detections(o.row.id)? {
            // Boxes in whole pixels (DIVE rounds them); x1/y1 are exclusive here, BR inclusive there.
            let (x0, y0) = (d.x0.round() as i64, d.y0.round() as i64);
            let fields = [
                o.row.id.to_string(),
                format_hms(d.time_s, 6),
                d.frame_index.to_string(),
                x0.to_string(),
                y0.to_string(),
                (d.x1.round() as i64 - 1).max(x0).to_string(),
                (d.y1.round() as i64 - 1).max(y0).to_string(),
                format!("{:.4}", (d.score / 255.0).clamp(0.0, 1.0)),
                "-1".to_string(),
            ];
            row(&mut w, fields.into_iter().chain(pairs.iter().cloned()).chain(is_new.map(str::to_string)));
        }
    }
    s.push_str(&text(w));
    Ok(s)
}

fn trim_float(x: f64) -> String {
    let s = format!("{x:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Darwin Core occurrences of the objects with a position (others have no place to record).
pub fn occurrences_csv(data: &ReportData) -> String {
    let mut w = table();
    row(
        &mut w,
        "occurrenceID,basisOfRecord,eventDate,eventTime,decimalLatitude,decimalLongitude,geodeticDatum,minimumDepthInMeters,maximumDepthInMeters,scientificName,verbatimIdentification,identificationRemarks,associatedMedia,occurrenceRemarks"
            .split(','),
    );
    for o in data.objects.iter().filter(|o| o.row.latitude.is_some() && o.row.longitude.is_some()) {
        let r = &o.row;
        let class = r.class.clone().unwrap_or_else(|| "unclassified".into());
        // A class still called unknown-NNNN is no taxon: scientificName stays empty until a
        // biologist names it (vip-review classes rename).
        let named = !(class.starts_with("unknown-") || class == "unclassified");
        let remarks = match r.is_new {
            Some(true) => "new class made by vip-review from this object",
            Some(false) => "known class, vip-review",
            None => "not classified",
        };
        let prob = r.probability.map_or(String::new(), |p| format!(" (probability {p:.2})"));
        let event = o.best_utc.clone().or_else(|| o.start_utc.clone()).unwrap_or_default();
        let time = event.split_once('T').map_or(String::new(), |(_, t)| t.to_string());
        let depth = |x: Option<f64>| x.or(r.depth_m).map_or(String::new(), |d| format!("{d:.1}"));
        row(
            &mut w,
            [
                format!("vip-review:{}:{}", data.run.started_at, r.id),
                "MachineObservation".to_string(),
                event.clone(),
                time,
                format!("{:.8}", r.latitude.unwrap_or_default()),
                format!("{:.8}", r.longitude.unwrap_or_default()),
                "WGS84".to_string(),
                depth(r.min_depth_m),
                depth(r.max_depth_m),
                if named { class.clone() } else { String::new() },
                class.clone(),
                format!("{remarks}{prob}"),
                format!("{}/best.png|{}/frame.jpg", r.folder, r.folder),
                format!(
                    "{} at {} (frame {})",
                    o.video,
                    format_hms(r.best_view_time_s.unwrap_or(r.start_s), 3),
                    r.best_view_frame.unwrap_or(r.first_frame)
                ),
            ],
        );
    }
    text(w)
}
