//! `frames.csv`, `detections.csv` and `tracks.csv`: every analysed frame's score and flag,
//! every detector box and every tracked box (the objects themselves are in the report database
//! and its exports). Each video's are appended as it is reviewed to its own folder,
//! `videos/<id>/`, so an interrupted run keeps them; the report's tables are those of all its
//! videos joined ([`join`]), written when the pages are.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::ReportError;
use crate::judge::knowledge::Decision;
use crate::novelty::infer::ScoredFrame;
use crate::sink::{Sink, SinkError};
use crate::track::Track;

/// The three tables, each flushed after every batch so that an interrupted run keeps them.
pub struct CsvTables {
    /// False without a detector: the score column stays empty.
    with_scores: bool,
    frames: Table,
    detections: Table,
    tracks: Table,
}

struct Table {
    w: csv::Writer<BufWriter<File>>,
    path: PathBuf,
}

impl Table {
    fn create(dir: &Path, name: &str, header: &[&str]) -> Result<Self, ReportError> {
        let path = dir.join(name);
        let file = crate::files::create_file_nofollow(&path).map_err(|source| ReportError::Write { path: path.clone(), source })?;
        let w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(BufWriter::new(file));
        let mut t = Table { w, path };
        t.row(header)?;
        Ok(t)
    }

    fn row<I, T>(&mut self, fields: I) -> Result<(), ReportError>
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        super::write_safe_record(&mut self.w, fields).map_err(|e| self.error(e.into()))
    }

    fn flush(&mut self) -> Result<(), ReportError> {
        self.w.flush().map_err(|e| self.error(e))
    }

    fn error(&self, source: std::io::Error) -> ReportError {
        ReportError::Write { path: self.path.clone(), source }
    }
}

/// The tables' file names and headers.
pub const TABLES: [(&str, &[&str]); 3] = [
    ("frames.csv", &["video", "frame_index", "time_s", "score", "anomalous", "boxes"]),
    ("detections.csv", &["video", "frame_index", "time_s", "x0", "y0", "x1", "y1", "max_error", "mean_error", "area_model_px"]),
    ("tracks.csv", &["video", "object", "frame_index", "time_s", "x0", "y0", "x1", "y1", "score"]),
];

impl CsvTables {
    /// The three files in `dir`, replacing earlier ones.
    pub fn create(dir: &Path, with_scores: bool) -> Result<Self, ReportError> {
        let [f, d, t] = TABLES;
        Ok(CsvTables {
            with_scores,
            frames: Table::create(dir, f.0, f.1)?,
            detections: Table::create(dir, d.0, d.1)?,
            tracks: Table::create(dir, t.0, t.1)?,
        })
    }
}

/// A report written before videos had their own tables (one run's, in `out`'s top-level
/// tables only): each video of `videos` (id and path as recorded) that has no folder of tables
/// gets its rows of each top-level table, matched by the `video` column, so that joining the
/// parts loses none of them. A video already with its folder, or a table missing, is left.
pub fn split_legacy(out: &Path, videos: &[(i64, String)]) -> Result<(), ReportError> {
    let missing: Vec<&(i64, String)> = videos.iter().filter(|(id, _)| !out.join(super::video_folder(*id)).is_dir()).collect();
    if missing.is_empty() {
        return Ok(());
    }
    let err = |p: &Path| {
        let p = p.to_owned();
        move |e: csv::Error| ReportError::Write { path: p, source: std::io::Error::other(e) }
    };
    for (name, _) in TABLES {
        let path = out.join(name);
        let Ok(file) = std::fs::File::open(&path) else { continue };
        let mut r = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(std::io::BufReader::new(file));
        let mut rows = r.byte_records();
        let Some(header) = rows.next().transpose().map_err(err(&path))? else { continue };
        let mut writers: std::collections::HashMap<&str, csv::Writer<BufWriter<File>>> = std::collections::HashMap::new();
        for (id, video) in &missing {
            let dir = out.join(super::video_folder(*id));
            for d in [out.join("videos"), dir.clone()] {
                crate::files::create_dir_nofollow(&d).map_err(|source| ReportError::Write { path: d, source })?;
            }
            let part = dir.join(name);
            let f = crate::files::create_file_nofollow(&part).map_err(|source| ReportError::Write { path: part.clone(), source })?;
            let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(BufWriter::new(f));
            w.write_byte_record(&header).map_err(err(&part))?;
            writers.insert(video.as_str(), w);
        }
        for row in rows {
            let row = row.map_err(err(&path))?;
            let Some(w) = row.get(0).and_then(|v| std::str::from_utf8(v).ok()).and_then(|v| writers.get_mut(v)) else { continue };
            w.write_byte_record(&row).map_err(err(&path))?;
        }
        for (_, mut w) in writers {
            w.flush().map_err(|source| ReportError::Write { path: path.clone(), source })?;
        }
    }
    Ok(())
}

/// Writes each table into `out` as the tables in `parts` (folders, in order) joined: one
/// header, then every part's rows. A part missing a table adds nothing; each file is replaced
/// whole (written beside it, then renamed), so a reader never sees half of one.
pub fn join(out: &Path, parts: &[PathBuf]) -> Result<(), ReportError> {
    use std::io::{BufRead, Write};
    for (name, header) in TABLES {
        let path = out.join(name);
        let tmp = out.join(format!(".{name}.tmp"));
        let err = |p: &Path| {
            let p = p.to_owned();
            move |source| ReportError::Write { path: p, source }
        };
        let _ = std::fs::remove_file(&tmp);
        let file = crate::files::create_file_nofollow(&tmp).map_err(err(&tmp))?;
        let mut w = std::io::BufWriter::new(file);
        w.write_all(header.join(",").as_bytes()).and_then(|()| w.write_all(b"\n")).map_err(err(&tmp))?;
        for dir in parts {
            let part = dir.join(name);
            let Ok(f) = std::fs::File::open(&part) else { continue };
            let mut r = std::io::BufReader::new(f);
            let mut first = Vec::new();
            r.read_until(b'\n', &mut first).map_err(err(&part))?;
            std::io::copy(&mut r, &mut w).map_err(err(&part))?;
        }
        w.into_inner().map_err(|e| e.into_error()).and_then(|f| f.sync_all()).map_err(err(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(err(&path))?;
    }
    Ok(())
}

impl Sink for CsvTables {
    fn frames(&mut self, video: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        let v = video.display().to_string();
        for s in scored {
            let score = if self.with_scores { format!("{:.2}", s.score) } else { String::new() };
            self.frames.row([
                v.clone(),
                s.index.to_string(),
                format!("{:.6}", s.time_s),
                score,
                (s.anomalous as u8).to_string(),
                s.boxes.len().to_string(),
            ])?;
        }
        self.frames.flush()?;
        for s in scored {
            for b in &s.boxes {
                let (i, t) = (s.index.to_string(), format!("{:.6}", s.time_s));
                let fields = [
                    v.clone(),
                    i,
                    t,
                    b.x0.to_string(),
                    b.y0.to_string(),
                    b.x1.to_string(),
                    b.y1.to_string(),
                    format!("{:.1}", b.max_error),
                    format!("{:.1}", b.mean_error),
                    b.area.to_string(),
                ];
                self.detections.row(fields)?;
            }
        }
        Ok(self.detections.flush()?)
    }

    fn object(&mut self, video: &Path, track: &Track, _: Option<&Decision>) -> Result<(), SinkError> {
        let v = video.display().to_string();
        for b in &track.boxes {
            let fields = [
                v.clone(),
                track.id.to_string(),
                b.frame_index.to_string(),
                format!("{:.6}", b.time_s),
                format!("{:.0}", b.x0),
                format!("{:.0}", b.y0),
                format!("{:.0}", b.x1),
                format!("{:.0}", b.y1),
                format!("{:.1}", b.score),
            ];
            self.tracks.row(fields)?;
        }
        Ok(self.tracks.flush()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::novelty::mask::Detection;

    /// The tables quote what needs quoting (a video named with a comma and a quote) and end
    /// lines with `\n`, as spreadsheets and `csv` readers expect.
    #[test]
    fn frames_and_boxes_are_one_quoted_row_each() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = CsvTables::create(dir.path(), true).unwrap();
        let video = Path::new("dive \"7\", leg 2.mp4");
        let boxes = vec![Detection { x0: 1, y0: 2, x1: 30, y1: 40, max_error: 91.26, mean_error: 40.04, area: 77 }];
        t.frames(video, &[ScoredFrame { index: 5, time_s: 0.2, score: 12.344, anomalous: true, boxes, above_threshold: 0.0 }]).unwrap();
        let frames = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
        assert_eq!(frames, "video,frame_index,time_s,score,anomalous,boxes\n\"dive \"\"7\"\", leg 2.mp4\",5,0.200000,12.34,1,1\n");
        let det = std::fs::read_to_string(dir.path().join("detections.csv")).unwrap();
        assert_eq!(det.lines().nth(1).unwrap(), "\"dive \"\"7\"\", leg 2.mp4\",5,0.200000,1,2,30,40,91.3,40.0,77");
    }
}
