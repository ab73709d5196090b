//! ROV navigation: a log of positions over time (CSV, NMEA 0183 or an SRT telemetry sidecar),
//! put on the video's clock and joined to detections by time.
//!
//! Times in a log are either seconds from the start of the video, or wall-clock times, which
//! need the video's wall-clock start (its container's `creation_time`, or `--start-time`). A
//! detection at video time t gets the position interpolated between the samples around t when
//! both are within the tolerance of t; otherwise the nearest sample within the tolerance
//! (default 7.5 s, the window MBARI's VARS joins annotations to navigation with); otherwise no
//! position, and the report says why.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::timefmt::{days_from_civil, parse_iso8601};

/// VARS's default window for joining an annotation to navigation.
pub const DEFAULT_TOLERANCE_S: f64 = 7.5;

#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error("{path}: cannot read the navigation log: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: line {line}: {reason}")]
    Line { path: PathBuf, line: usize, reason: String },
}

/// One navigation sample, at `t` seconds of video time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NavSample {
    pub t: f64,
    pub latitude: f64,
    pub longitude: f64,
    pub depth_m: Option<f64>,
    pub heading_deg: Option<f64>,
}

/// How a log's times are written.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Clock {
    /// Seconds from the start of the video.
    Video,
    /// Unix seconds.
    Wall,
}

/// Samples as read, before they are put on the video's clock.
struct Raw {
    clock: Clock,
    samples: Vec<NavSample>,
    /// The video's wall-clock start implied by a log with both clocks (median of wall − video).
    implied_start: Option<f64>,
}

/// Which format a log was read as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum NavFormat {
    Csv,
    Nmea,
    Srt,
}

/// A navigation log on the video's clock, sorted by time.
#[derive(Clone, Debug)]
pub struct NavLog {
    pub path: PathBuf,
    pub format: NavFormat,
    pub samples: Vec<NavSample>,
    pub tolerance_s: f64,
    /// The video's wall-clock start (Unix seconds) as a log with both video and wall-clock
    /// times gives it.
    pub implied_start: Option<f64>,
}

/// A position for a time, and how it was found.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Fix {
    pub latitude: f64,
    pub longitude: f64,
    pub depth_m: Option<f64>,
    pub heading_deg: Option<f64>,
    pub method: Method,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Interpolated,
    Nearest,
}

impl Method {
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::Interpolated => "interpolated",
            Method::Nearest => "nearest",
        }
    }
}

impl NavLog {
    /// Reads `path` (the format is told by its content) and puts it on the clock of a video
    /// whose frame 0 was recorded at `video_start` (Unix seconds), if known.
    pub fn read(path: &Path, video_start: Option<f64>, tolerance_s: f64) -> Result<NavLog, NavError> {
        let bytes = std::fs::read(path).map_err(|source| NavError::Io { path: path.to_owned(), source })?;
        let text = String::from_utf8_lossy(&bytes);
        let text = text.trim_start_matches('\u{feff}');
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .ok_or_else(|| NavError::Format { path: path.to_owned(), reason: "the file is empty".into() })?;
        let (format, raw) = if first.starts_with('$') || first.starts_with('!') {
            (NavFormat::Nmea, parse_nmea(path, text, video_start)?)
        } else if text.contains("-->") {
            (NavFormat::Srt, parse_srt(path, text)?)
        } else {
            (NavFormat::Csv, parse_csv(path, text, video_start.is_some())?)
        };
        let raw_start = raw.implied_start;
        let mut samples = match raw.clock {
            Clock::Video => raw.samples,
            Clock::Wall => {
                let Some(start) = video_start else {
                    return Err(NavError::Format {
                        path: path.to_owned(),
                        reason: "its times are wall-clock times but the video's start time is unknown (the container has none): pass --start-time".into(),
                    });
                };
                raw.samples.into_iter().map(|s| NavSample { t: s.t - start, ..s }).collect()
            }
        };
        if samples.is_empty() {
            return Err(NavError::Format { path: path.to_owned(), reason: "no navigation sample with a time and a position".into() });
        }
        samples.sort_by(|a, b| a.t.total_cmp(&b.t));
        Ok(NavLog { path: path.to_owned(), format, samples, tolerance_s, implied_start: raw_start })
    }

    /// The position at video time `t`, or why there is none.
    pub fn at(&self, t: f64) -> Result<Fix, String> {
        let s = &self.samples;
        let i = s.partition_point(|x| x.t < t);
        let fix = |a: &NavSample, method| Fix {
            latitude: a.latitude,
            longitude: a.longitude,
            depth_m: a.depth_m,
            heading_deg: a.heading_deg,
            method,
        };
        if i < s.len() && s[i].t == t {
            return Ok(fix(&s[i], Method::Interpolated));
        }
        if i > 0 && i < s.len() {
            let (a, b) = (&s[i - 1], &s[i]);
            if t - a.t <= self.tolerance_s && b.t - t <= self.tolerance_s {
                let w = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 0.0 };
                let lerp = |x: f64, y: f64| x + (y - x) * w;
                let opt = |x: Option<f64>, y: Option<f64>| match (x, y) {
                    (Some(x), Some(y)) => Some(lerp(x, y)),
                    (x, y) => {
                        if w < 0.5 {
                            x.or(y)
                        } else {
                            y.or(x)
                        }
                    }
                };
                let heading = match (a.heading_deg, b.heading_deg) {
                    (Some(x), Some(y)) => {
                        let d = ((y - x + 540.0) % 360.0) - 180.0;
                        Some((x + d * w).rem_euclid(360.0))
                    }
                    (x, y) => x.or(y),
                };
                return Ok(Fix {
                    latitude: lerp(a.latitude, b.latitude),
                    longitude: lerp(a.longitude, b.longitude),
                    depth_m: opt(a.depth_m, b.depth_m),
                    heading_deg: heading,
                    method: Method::Interpolated,
                });
            }
        }
        let nearest = [i.checked_sub(1), (i < s.len()).then_some(i)]
            .into_iter()
            .flatten()
            .min_by(|&x, &y| (s[x].t - t).abs().total_cmp(&(s[y].t - t).abs()));
        match nearest {
            Some(k) if (s[k].t - t).abs() <= self.tolerance_s => Ok(fix(&s[k], Method::Nearest)),
            Some(k) => Err(format!("no navigation within {:.1} s (nearest sample {:.1} s away)", self.tolerance_s, (s[k].t - t).abs())),
            None => Err("no navigation".into()),
        }
    }
}

/// Header spellings, compared lower-case with spaces, dashes and units in brackets removed.
fn column(headers: &[String], names: &[&str]) -> Option<usize> {
    let norm = |h: &str| {
        let h = h.to_lowercase();
        let h = h.split(['(', '[']).next().unwrap_or("").trim().to_string();
        h.replace([' ', '-', '.'], "_")
    };
    let hs: Vec<String> = headers.iter().map(|h| norm(h)).collect();
    names.iter().find_map(|n| hs.iter().position(|h| h == n))
}

const VIDEO_TIME: &[&str] =
    &["time_s", "video_time_s", "video_time", "elapsed_s", "elapsed", "seconds", "secs", "t", "offset_s", "time_from_start"];
const WALL_TIME: &[&str] =
    &["timestamp", "datetime", "date_time", "utc", "time_utc", "utc_time", "iso_time", "recordedtimestamp", "recorded_timestamp", "time"];
const LATITUDE: &[&str] = &["latitude", "lat", "decimallatitude", "lat_deg", "latitude_deg", "rov_latitude", "rov_lat"];
const LONGITUDE: &[&str] = &["longitude", "lon", "long", "lng", "decimallongitude", "lon_deg", "longitude_deg", "rov_longitude", "rov_lon"];
const DEPTH: &[&str] = &["depth_m", "depth", "depth_meters", "rov_depth", "z"];
const HEADING: &[&str] = &["heading_deg", "heading", "hdg", "yaw", "rov_heading"];

fn parse_csv(path: &Path, text: &str, prefer_wall: bool) -> Result<Raw, NavError> {
    // The separator is the one of comma, semicolon and tab the header line has most of.
    let header = text
        .lines()
        .find(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .ok_or_else(|| NavError::Format { path: path.to_owned(), reason: "no header line".into() })?;
    let sep = [b',', b';', b'\t'].into_iter().max_by_key(|&c| header.matches(c as char).count()).unwrap_or(b',');
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(sep)
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.trim_start_matches(|c: char| c.is_whitespace()).as_bytes());
    let fmt = |reason: String| NavError::Format { path: path.to_owned(), reason };
    let headers: Vec<String> = reader.headers().map_err(|e| fmt(format!("header: {e}")))?.iter().map(str::to_string).collect();
    // Lines are counted from the file's first line (leading blank lines were cut for the reader).
    let skipped = text.len() - text.trim_start_matches(|c: char| c.is_whitespace()).len();
    let first_line = text[..skipped].matches('\n').count();
    let lat = column(&headers, LATITUDE).ok_or_else(|| fmt(format!("no latitude column (header: {header})")))?;
    let lon = column(&headers, LONGITUDE).ok_or_else(|| fmt(format!("no longitude column (header: {header})")))?;
    let video = column(&headers, VIDEO_TIME);
    let wall = column(&headers, WALL_TIME);
    let date = column(&headers, &["date", "utc_date"]);
    let depth = column(&headers, DEPTH);
    let heading = column(&headers, HEADING);
    // Wall-clock times when the video's start is known and the log has them; else video times.
    let clock = match (video, wall) {
        (_, Some(_)) if prefer_wall => Clock::Wall,
        (Some(_), _) => Clock::Video,
        (None, Some(_)) => Clock::Wall,
        (None, None) => {
            return Err(fmt(format!(
                "no time column (header: {header}); expected e.g. time_s (seconds from the video's start) or timestamp (ISO 8601)"
            )))
        }
    };
    let mut samples = Vec::new();
    let mut offsets = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize + first_line);
            NavError::Line { path: path.to_owned(), line, reason: e.to_string() }
        })?;
        let n = record.position().map_or(0, |p| p.line() as usize - 1 + first_line);
        let f: Vec<String> = record.iter().map(str::to_string).collect();
        let bad = |reason: String| NavError::Line { path: path.to_owned(), line: n + 1, reason };
        let num = |i: usize| -> Result<Option<f64>, NavError> {
            match f.get(i).map(String::as_str) {
                None | Some("") => Ok(None),
                Some(v) => finite(v).map(Some).ok_or_else(|| bad(format!("'{}' in column {} is not a number", v, headers[i]))),
            }
        };
        let wall_t = match wall.and_then(|i| f.get(i)).map(String::as_str) {
            None | Some("") => None,
            Some(v) => {
                let v = match date.and_then(|d| f.get(d)) {
                    Some(d) if !v.contains('-') => format!("{d}T{v}"),
                    _ => v.to_string(),
                };
                Some(parse_iso8601(&v).map_err(|e| bad(format!("time '{v}': {e}")))?)
            }
        };
        let video_t = match video {
            Some(i) => num(i)?,
            None => None,
        };
        if let (Some(w), Some(v)) = (wall_t, video_t) {
            offsets.push(w - v);
        }
        let t = match clock {
            Clock::Video => video_t,
            Clock::Wall => wall_t,
        };
        let (Some(t), Some(la), Some(lo)) = (t, num(lat)?, num(lon)?) else { continue };
        if !(-90.0..=90.0).contains(&la) || !(-180.0..=180.0).contains(&lo) {
            return Err(bad(format!("position {la}, {lo} is not a latitude/longitude in degrees")));
        }
        samples.push(NavSample {
            t,
            latitude: la,
            longitude: lo,
            depth_m: depth.map(num).transpose()?.flatten(),
            heading_deg: heading.map(num).transpose()?.flatten(),
        });
    }
    offsets.sort_by(f64::total_cmp);
    Ok(Raw { clock, samples, implied_start: offsets.get(offsets.len() / 2).copied() })
}

/// NMEA 0183: positions from GGA and RMC, the date from RMC or ZDA, depth from DPT/DBT (below
/// the transducer; for an ROV's own depth sensor use a CSV), heading from HDT/HDG.
fn parse_nmea(path: &Path, text: &str, video_start: Option<f64>) -> Result<Raw, NavError> {
    let mut date: Option<i64> = video_start.map(|s| (s / 86_400.0).floor() as i64);
    let mut samples: Vec<NavSample> = Vec::new();
    let (mut depth, mut heading): (Option<f64>, Option<f64>) = (None, None);
    let mut pending: Vec<(f64, f64, f64)> = Vec::new(); // time of day, lat, lon before any date
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        let Some(start) = line.find('$') else { continue };
        let body = &line[start + 1..];
        let (body, checksum) = match body.split_once('*') {
            Some((b, c)) => (b, Some(c)),
            None => (body, None),
        };
        if let Some(c) = checksum {
            let sum = body.bytes().fold(0u8, |a, b| a ^ b);
            if u8::from_str_radix(c.get(..2).unwrap_or(""), 16).ok() != Some(sum) {
                continue; // a damaged sentence: skipped, as receivers do
            }
        }
        let f: Vec<&str> = body.split(',').collect();
        let kind = f[0].get(f[0].len().saturating_sub(3)..).unwrap_or("");
        let bad = |reason: String| NavError::Line { path: path.to_owned(), line: n + 1, reason };
        let get = |i: usize| f.get(i).copied().unwrap_or("");
        match kind {
            "GGA" | "RMC" => {
                let (ti, la, ns, lo, ew) = if kind == "GGA" { (1, 2, 3, 4, 5) } else { (1, 3, 4, 5, 6) };
                if kind == "RMC" {
                    if get(2) == "V" {
                        continue;
                    }
                    if let Some(d) = nmea_date(get(9)) {
                        date = Some(d);
                    }
                }
                let (Some(tod), Some(lat), Some(lon)) = (nmea_time(get(ti)), nmea_angle(get(la), get(ns)), nmea_angle(get(lo), get(ew)))
                else {
                    continue;
                };
                if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
                    return Err(bad(format!("position {lat}, {lon} out of range")));
                }
                match date {
                    Some(d) => {
                        let t = d as f64 * 86_400.0 + tod;
                        if samples.last().is_some_and(|s| (s.t - t).abs() < 1e-6) {
                            continue; // GGA and RMC of one fix
                        }
                        samples.push(NavSample { t, latitude: lat, longitude: lon, depth_m: depth, heading_deg: heading });
                    }
                    None => pending.push((tod, lat, lon)),
                }
            }
            "ZDA" => {
                if let (Ok(d), Ok(m), Ok(y)) = (get(2).parse::<u32>(), get(3).parse::<u32>(), get(4).parse::<i64>()) {
                    date = days_from_civil(y, m, d).or(date);
                }
            }
            "DPT" | "DBT" => {
                let v = finite(get(if kind == "DPT" { 1 } else { 3 }));
                if v.is_some() {
                    depth = v;
                    if let Some(s) = samples.last_mut().filter(|s| s.depth_m.is_none()) {
                        s.depth_m = v;
                    }
                }
            }
            "HDT" | "HDG" => {
                if let Some(h) = finite(get(1)) {
                    heading = Some(h);
                }
            }
            _ => {}
        }
    }
    if let Some(d) = date {
        for (tod, lat, lon) in pending {
            samples.push(NavSample { t: d as f64 * 86_400.0 + tod, latitude: lat, longitude: lon, depth_m: None, heading_deg: None });
        }
    } else if !pending.is_empty() {
        return Err(NavError::Format {
            path: path.to_owned(),
            reason: "GGA times have no date (no RMC or ZDA sentence) and the video's start time is unknown: pass --start-time".into(),
        });
    }
    Ok(Raw { clock: Clock::Wall, samples, implied_start: None })
}

fn nmea_time(s: &str) -> Option<f64> {
    if s.len() < 6 {
        return None;
    }
    let h: f64 = finite(s.get(0..2)?)?;
    let m: f64 = finite(s.get(2..4)?)?;
    let sec: f64 = finite(s.get(4..)?)?;
    Some(h * 3600.0 + m * 60.0 + sec)
}

/// `s` as a finite number: Rust also reads `inf`, `NaN` and `1e999`, which no log means.
fn finite(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

fn nmea_date(s: &str) -> Option<i64> {
    if s.len() != 6 {
        return None;
    }
    let d: u32 = s.get(0..2)?.parse().ok()?;
    let m: u32 = s.get(2..4)?.parse().ok()?;
    let y: i64 = s.get(4..6)?.parse().ok()?;
    days_from_civil(if y < 80 { 2000 + y } else { 1900 + y }, m, d)
}

/// ddmm.mmmm / dddmm.mmmm with a hemisphere letter.
fn nmea_angle(v: &str, hemi: &str) -> Option<f64> {
    let x: f64 = finite(v)?;
    let deg = (x / 100.0).trunc();
    let a = deg + (x - deg * 100.0) / 60.0;
    match hemi {
        "N" | "E" => Some(a),
        "S" | "W" => Some(-a),
        _ => None,
    }
}

/// An SRT sidecar: each cue's start time (video time) and the telemetry in its text, written
/// as `key: value`, `key=value` or `[key: value]` (latitude/lat, longitude/lon/long, depth,
/// heading), or DJI's `GPS(lon, lat, alt)`.
fn parse_srt(path: &Path, text: &str) -> Result<Raw, NavError> {
    let mut samples = Vec::new();
    let mut lines = text.lines().enumerate().peekable();
    while let Some((n, line)) = lines.next() {
        let Some((a, _)) = line.split_once("-->") else { continue };
        let t = srt_time(a.trim()).ok_or_else(|| NavError::Line {
            path: path.to_owned(),
            line: n + 1,
            reason: format!("'{}' is not an SRT time", a.trim()),
        })?;
        let mut body = String::new();
        while let Some((_, l)) = lines.peek() {
            if l.trim().is_empty() {
                break;
            }
            body.push_str(l);
            body.push(' ');
            lines.next();
        }
        let lower = body.to_lowercase();
        let value = |keys: &[&str]| keys.iter().find_map(|k| number_after(&lower, k));
        let (mut lat, mut lon) = (value(&["latitude", "lat"]), value(&["longitude", "lon", "long", "lng"]));
        if let Some(i) = lower.find("gps(") {
            let nums: Vec<f64> = lower[i + 4..].split(')').next().unwrap_or("").split(',').filter_map(|x| finite(x.trim())).collect();
            if nums.len() >= 2 {
                (lon, lat) = (Some(nums[0]), Some(nums[1]));
            }
        }
        if let (Some(la), Some(lo)) = (lat, lon) {
            samples.push(NavSample {
                t,
                latitude: la,
                longitude: lo,
                depth_m: value(&["depth"]),
                heading_deg: value(&["heading", "hdg", "yaw"]),
            });
        }
    }
    Ok(Raw { clock: Clock::Video, samples, implied_start: None })
}

fn srt_time(s: &str) -> Option<f64> {
    let s = s.replace(',', ".");
    let mut parts = s.split(':');
    let h: f64 = finite(parts.next()?.trim())?;
    let m: f64 = finite(parts.next()?.trim())?;
    let sec: f64 = finite(parts.next()?.trim())?;
    Some(h * 3600.0 + m * 60.0 + sec)
}

/// The number following `key` as a whole word and a separator (`:`, `=` or a space).
fn number_after(text: &str, key: &str) -> Option<f64> {
    let mut from = 0;
    while let Some(i) = text[from..].find(key) {
        let at = from + i;
        from = at + key.len();
        let before_ok = at == 0 || !text.as_bytes()[at - 1].is_ascii_alphabetic();
        let rest = &text[from..];
        let after_ok = !rest.starts_with(|c: char| c.is_ascii_alphabetic());
        if !before_ok || !after_ok {
            continue;
        }
        let rest = rest.trim_start_matches([':', '=', ' ', '"']);
        let end = rest.find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+')).unwrap_or(rest.len());
        if let Some(v) = finite(&rest[..end]) {
            return Some(v);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const START: f64 = 1_780_300_800.0; // 2026-06-01T08:00:00Z

    #[test]
    fn csv_with_video_seconds_interpolates_and_respects_the_tolerance() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "nav.csv",
            "time_s,latitude,longitude,depth_m,heading_deg\n0,59.0,1.0,100,350\n2,59.0002,1.0004,102,10\n30,59.1,1.1,110,20\n",
        );
        let nav = NavLog::read(&p, None, DEFAULT_TOLERANCE_S).unwrap();
        let f = nav.at(1.0).unwrap();
        assert_eq!(f.method, Method::Interpolated);
        assert!((f.latitude - 59.0001).abs() < 1e-9 && (f.longitude - 1.0002).abs() < 1e-9);
        assert!((f.depth_m.unwrap() - 101.0).abs() < 1e-9);
        assert!((f.heading_deg.unwrap() - 0.0).abs() < 1e-9, "heading wraps through north: {:?}", f.heading_deg);
        // 9 s after the sample before and 19 s before the next: no position.
        let e = nav.at(11.0).unwrap_err();
        assert!(e.contains("7.5"), "{e}");
        let n = nav.at(-3.0).unwrap();
        assert_eq!(n.method, Method::Nearest);
        assert_eq!(n.latitude, 59.0);
        assert_eq!(nav.at(25.0).unwrap().method, Method::Nearest);
    }

    #[test]
    fn wall_clock_csv_needs_the_start_and_uses_it() {
        let dir = tempfile::tempdir().unwrap();
        let p =
            write(dir.path(), "nav.csv", "Date Time;Lat;Lon;Depth (m)\n2026-06-01T08:00:10Z;10;20;5\n2026-06-01T08:00:12Z;10.002;20;7\n");
        let e = NavLog::read(&p, None, 7.5).unwrap_err().to_string();
        assert!(e.contains("nav.csv") && e.contains("--start-time"), "{e}");
        let nav = NavLog::read(&p, Some(START), 7.5).unwrap();
        assert_eq!(nav.samples[0].t, 10.0);
        assert!((nav.at(11.0).unwrap().depth_m.unwrap() - 6.0).abs() < 1e-9);
    }

    #[test]
    fn a_log_with_both_clocks_gives_the_video_start() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "nav.csv", "time_s,timestamp,latitude,longitude\n0.000,2026-06-01T08:00:00.000Z,59,1\n0.200,2026-06-01T08:00:00.200Z,59,1\n0.400,2026-06-01T08:00:00.399Z,59,1\n");
        let nav = NavLog::read(&p, None, 7.5).unwrap();
        assert_eq!(nav.samples[2].t, 0.4, "video times are used when the start is unknown");
        assert!((nav.implied_start.unwrap() - START).abs() < 1e-3, "{:?}", nav.implied_start);
        // With the start known, the wall-clock column is used.
        let nav = NavLog::read(&p, Some(START + 1.0), 7.5).unwrap();
        assert!((nav.samples[0].t + 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_bad_number_names_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "log.csv", "time_s,lat,lon\n0,1,2\n1,north,2\n");
        let e = NavLog::read(&p, None, 7.5).unwrap_err().to_string();
        assert!(e.contains("log.csv") && e.contains("line 3") && e.contains("north"), "{e}");
        let p = write(dir.path(), "nolat.csv", "time_s,x,y\n0,1,2\n");
        assert!(NavLog::read(&p, None, 7.5).unwrap_err().to_string().contains("latitude"));
    }

    /// Rust reads `inf`, `NaN` and `1e999` as numbers: in a log they are damage, refused with
    /// the file and line (CSV) or skipped as a damaged field (NMEA, SRT), never a sample at an
    /// infinite time.
    #[test]
    fn infinite_and_nan_numbers_are_not_times_or_positions() {
        let dir = tempfile::tempdir().unwrap();
        for bad in ["inf", "NaN", "1e999", "-infinity"] {
            let p = write(dir.path(), "log.csv", &format!("time_s,lat,lon,depth\n0,1,2,3\n{bad},1,2,3\n"));
            let e = NavLog::read(&p, None, 7.5).unwrap_err().to_string();
            assert!(e.contains("log.csv") && e.contains("line 3") && e.contains("not a number"), "{bad}: {e}");
            let p = write(dir.path(), "depth.csv", &format!("time_s,lat,lon,depth\n0,1,2,{bad}\n"));
            assert!(NavLog::read(&p, None, 7.5).is_err(), "{bad} as a depth");
            let p = write(dir.path(), "log.srt", &format!("1\n00:00:{bad} --> 00:00:01,000\nlat: 1 lon: 2\n\n"));
            assert!(NavLog::read(&p, None, 7.5).unwrap_err().to_string().contains("not an SRT time"), "{bad} as an SRT time");
            let p = write(dir.path(), "pos.srt", &format!("1\n00:00:00,000 --> 00:00:01,000\nlat: 1 lon: 2 depth: {bad}\n\n"));
            let log = NavLog::read(&p, None, 7.5).unwrap();
            assert!(log.samples[0].depth_m.is_none_or(f64::is_finite), "{bad} as an SRT depth");
        }
        let p = write(
            dir.path(),
            "log.nmea",
            &format!("{}\n{}\n", nmea("GPGGA,0800inf,5706.000,N,00230.000,W,1,08,0.9,0.0,M,,,,"), nmea("GPZDA,080000.00,01,06,2026,00,00")),
        );
        let e = NavLog::read(&p, Some(1_780_300_800.0), 7.5).unwrap_err().to_string();
        assert!(e.contains("no navigation sample"), "{e}");
    }

    /// European spreadsheets write semicolons (and decimal points here), quote fields, and logs
    /// carry comment lines: the line numbers in messages are still the file's.
    #[test]
    fn semicolon_csv_with_comments_and_quotes_reads_and_counts_lines() {
        let dir = tempfile::tempdir().unwrap();
        let text = "\n# exported by the survey system\n\"time_s\"; Latitude ;\"Longitude\"; depth [m]\n0;59.5;1.5;100\n# pause\n2;\"59.6\";1.6;101\n4;59.7;x;102\n";
        let p = write(dir.path(), "semi.csv", text);
        let e = NavLog::read(&p, None, 7.5).unwrap_err().to_string();
        assert!(e.contains("semi.csv") && e.contains("line 7") && e.contains("'x'"), "{e}");
        let p = write(dir.path(), "semi-ok.csv", &text.replace(";x;", ";1.7;"));
        let log = NavLog::read(&p, None, 7.5).unwrap();
        let f = log.at(1.0).unwrap();
        assert!((f.latitude - 59.55).abs() < 1e-9 && (f.longitude - 1.55).abs() < 1e-9, "{f:?}");
        assert_eq!(f.depth_m, Some(100.5));
    }

    fn nmea(body: &str) -> String {
        let sum = body.bytes().fold(0u8, |a, b| a ^ b);
        format!("${body}*{sum:02X}")
    }

    #[test]
    fn nmea_positions_dates_and_depths() {
        let dir = tempfile::tempdir().unwrap();
        let text = [
            nmea("GPZDA,080000.00,01,06,2026,00,00"),
            nmea("GPGGA,080005.00,5955.5478,N,00136.1934,E,1,08,0.9,0.0,M,0.0,M,,"),
            nmea("SDDPT,100.5,0.0"),
            nmea("GPRMC,080006.00,A,5955.5490,N,00136.1940,E,0.8,208.8,010626,,,A"),
            "$GPGGA,080007.00,0000.0000,N,00000.0000,E,1,08,0.9,0.0,M,0.0,M,,*00".to_string(), // bad checksum
        ]
        .join("\r\n");
        let p = write(dir.path(), "dive.nmea", &text);
        let nav = NavLog::read(&p, Some(START), 7.5).unwrap();
        assert_eq!(nav.format, NavFormat::Nmea);
        assert_eq!(nav.samples.len(), 2);
        assert_eq!(nav.samples[0].t, 5.0);
        assert!((nav.samples[0].latitude - (59.0 + 55.5478 / 60.0)).abs() < 1e-9);
        assert!((nav.samples[0].longitude - (1.0 + 36.1934 / 60.0)).abs() < 1e-9);
        assert_eq!(nav.samples[0].depth_m, Some(100.5));
        assert_eq!(nav.samples[1].t, 6.0);
    }

    #[test]
    fn srt_sidecar_telemetry() {
        let dir = tempfile::tempdir().unwrap();
        let text = "1\n00:00:00,000 --> 00:00:01,000\n[latitude: 59.1] [longitude: 1.5] depth=101.2 hdg 90\n\n2\n00:00:01,000 --> 00:00:02,000\nGPS(1.6, 59.2, 0) depth: 102\n\n";
        let p = write(dir.path(), "video.srt", text);
        let nav = NavLog::read(&p, None, 7.5).unwrap();
        assert_eq!(nav.format, NavFormat::Srt);
        assert_eq!(nav.samples.len(), 2);
        assert_eq!(
            (nav.samples[0].latitude, nav.samples[0].longitude, nav.samples[0].depth_m, nav.samples[0].heading_deg),
            (59.1, 1.5, Some(101.2), Some(90.0))
        );
        assert_eq!((nav.samples[1].t, nav.samples[1].latitude, nav.samples[1].longitude), (1.0, 59.2, 1.6));
        let f = nav.at(0.5).unwrap();
        assert!((f.latitude - 59.15).abs() < 1e-9);
    }
}
