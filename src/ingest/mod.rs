//! Ingest: turns a video file or a set of still images into a stream of RGB frames.
//!
//! Every source implements [`FrameSource`], a pull interface: the caller asks for the next
//! sampled frame and memory stays bounded whatever the length of the footage. Damage found on
//! the way (bad packets, corrupt or missing frames, a truncated file) does not stop decoding;
//! it is counted in a [`DamageReport`] that the source keeps and the report shows.

pub mod archive;
mod sampling;
mod stills;
mod video;

use std::path::{Path, PathBuf};

use serde::Serialize;

pub use sampling::{Sampler, Sampling};
pub use stills::{collect_stills, StillsSource, IMAGE_EXTENSIONS};
pub(crate) use video::Sws;
pub use video::{init_ffmpeg, spread_frames, spread_frames_within, spread_frames_within_map, VideoSource};

/// One decoded frame, converted to packed RGB (3 bytes a pixel, rows without padding).
#[derive(Clone, Debug)]
pub struct Frame {
    /// 0-based index of the frame in presentation order in its source (not among sampled frames).
    pub index: u64,
    /// Presentation time in seconds from the start of the stream.
    pub time_s: f64,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Frame {
    /// The RGB triple at (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// What kind of source a [`SourceInfo`] describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    Video,
    Stills,
}

/// What is known about a source before decoding it.
#[derive(Clone, Debug, Serialize)]
pub struct SourceInfo {
    #[serde(serialize_with = "crate::files::lossy_path")]
    pub path: PathBuf,
    pub kind: SourceKind,
    /// Native size of the pictures (of the first image, for stills).
    pub width: u32,
    pub height: u32,
    /// Size of the frames the source delivers.
    pub out_width: u32,
    pub out_height: u32,
    /// Nominal frame rate (average rate for variable-rate video; 1/interval for stills).
    pub fps: Option<f64>,
    pub duration_s: Option<f64>,
    /// Frame count from the container or the number of images; an estimate for some formats.
    pub frames_expected: Option<u64>,
    /// Codec name, or "images".
    pub codec: String,
    /// Wall-clock start of the recording, from the container's `creation_time`, if present.
    pub creation_time: Option<String>,
}

/// One place where the input was damaged.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct DamageEvent {
    /// Where in the stream (seconds), when known.
    pub time_s: Option<f64>,
    /// Byte offset in the file, when known.
    pub byte_pos: Option<i64>,
    pub what: String,
}

/// Damage counted while decoding. A clean input has all counts zero.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct DamageReport {
    /// Packets the demuxer or decoder rejected.
    pub bad_packets: u64,
    /// Frames the decoder delivered with concealed errors (picture partly wrong).
    pub corrupt_frames: u64,
    /// Frames that should have been there (gaps in timestamps or images that failed to load).
    pub missing_frames: u64,
    /// Set when the file ended before the container said it would.
    pub truncated: Option<String>,
    /// The first events in detail (at most [`DamageReport::MAX_EVENTS`]).
    pub events: Vec<DamageEvent>,
    /// Events beyond the ones kept in `events`.
    pub events_not_listed: u64,
}

impl DamageReport {
    pub const MAX_EVENTS: usize = 200;

    pub fn is_clean(&self) -> bool {
        self.bad_packets == 0 && self.corrupt_frames == 0 && self.missing_frames == 0 && self.truncated.is_none()
    }

    pub(crate) fn record(&mut self, time_s: Option<f64>, byte_pos: Option<i64>, what: String) {
        if self.events.len() < Self::MAX_EVENTS {
            self.events.push(DamageEvent { time_s, byte_pos, what });
        } else {
            self.events_not_listed += 1;
        }
    }

    /// One line for a person: what was lost and where it started.
    pub fn summary(&self) -> String {
        if self.is_clean() {
            return "no damage".into();
        }
        let mut parts = Vec::new();
        if self.bad_packets > 0 {
            parts.push(format!("{} bad packets", self.bad_packets));
        }
        if self.corrupt_frames > 0 {
            parts.push(format!("{} frames with concealed errors", self.corrupt_frames));
        }
        if self.missing_frames > 0 {
            parts.push(format!("{} frames missing", self.missing_frames));
        }
        if let Some(t) = &self.truncated {
            parts.push(format!("truncated: {t}"));
        }
        if let Some(first) = self.events.iter().find_map(|e| e.time_s) {
            parts.push(format!("first at {first:.3} s"));
        }
        parts.join(", ")
    }
}

/// Errors of the ingest stage. Each names the file it is about.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{path}: no such file or folder")]
    NotFound { path: PathBuf },
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a video FFmpeg can read ({reason})")]
    NotMedia { path: PathBuf, reason: String },
    #[error("{path}: has no video stream (streams: {streams})")]
    NoVideoStream { path: PathBuf, streams: String },
    #[error("{path}: cannot decode its video ({codec}): {reason}")]
    Decoder { path: PathBuf, codec: String, reason: String },
    #[error("{path}: contains no decodable frames{detail}")]
    NoFrames { path: PathBuf, detail: String },
    #[error("{path}: no images found (looked for {})", IMAGE_EXTENSIONS.join(", "))]
    NoImages { path: PathBuf },
    #[error("{path}: not a readable image: {reason}")]
    BadImage { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// How sources deliver frames.
#[derive(Clone, Debug)]
pub struct IngestOptions {
    pub sampling: Sampling,
    /// Deliver frames at this size (width, height); `None` keeps the native size.
    pub size: Option<(u32, u32)>,
    /// Decoder threads; 0 = one a core.
    pub threads: usize,
    /// Seconds between two still images (their "frame rate" is its inverse).
    pub stills_interval_s: f64,
    /// Decode every frame. By default a video sampled at a rate (`Sampling::Fps`) or every Nth
    /// frame (`Sampling::Every`) leaves undecoded the non-reference frames (no other frame is
    /// predicted from them) that the sampling will not take: the frames delivered are the
    /// same, for less decoding.
    pub decode_all: bool,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions { sampling: Sampling::All, size: None, threads: 0, stills_interval_s: 1.0, decode_all: false }
    }
}

/// A stream of frames, pulled one at a time.
pub trait FrameSource: Send {
    fn info(&self) -> &SourceInfo;
    /// The next sampled frame, `Ok(None)` at the end. Damage does not end the stream; it is
    /// counted in [`FrameSource::damage`]. An error here is final for this source.
    fn next_frame(&mut self) -> Result<Option<Frame>, IngestError>;
    /// Damage counted so far (complete once `next_frame` returned `Ok(None)`).
    fn damage(&self) -> &DamageReport;
    /// Frames of the stream read so far, sampled or not: decoded, or left undecoded as
    /// non-reference frames the sampling does not take (see [`FrameSource::frames_skipped`]).
    fn frames_decoded(&self) -> u64;
    /// Of those, frames left undecoded ([`IngestOptions::decode_all`]).
    fn frames_skipped(&self) -> u64 {
        0
    }
}

/// Opens `path` as the right kind of source: a folder of images, a text file listing images
/// (`.txt`, `.lst`, one path a line, relative to the list), a single image, or a video.
pub fn open(path: &Path, opts: &IngestOptions) -> Result<Box<dyn FrameSource>, IngestError> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => IngestError::NotFound { path: path.to_owned() },
        _ => IngestError::Io { path: path.to_owned(), source: e },
    })?;
    if meta.is_dir() || is_list_file(path) || is_image_file(path) {
        let images = collect_stills(path)?;
        return Ok(Box::new(StillsSource::new(path.to_owned(), images, opts)?));
    }
    Ok(Box::new(VideoSource::open(path, opts)?))
}

/// `count` images spread evenly over a still-image source (all of them when there are fewer),
/// keeping of each only `keep(k, frame)` (`k` its place among them).
pub fn spread_stills_map<T>(
    path: &Path,
    count: usize,
    opts: &IngestOptions,
    mut keep: impl FnMut(usize, Frame) -> T,
) -> Result<Vec<T>, IngestError> {
    let n = collect_stills(path)?.len();
    let every = (n / count.max(1)).max(1) as u64;
    let mut src = open(path, &IngestOptions { sampling: Sampling::Every(every), ..opts.clone() })?;
    let mut out = Vec::new();
    while let Some(f) = src.next_frame()? {
        out.push(keep(out.len(), f));
    }
    Ok(out)
}

/// The frames of a source at the given (index, time) pairs, as the review saw them: by index
/// for stills, by seeking to the time for video (see [`video::frames_at_times_each`]); `None`
/// where the source could not deliver one. (Holds every frame at once: for many, see
/// [`frames_at_each`].)
pub fn frames_at(path: &Path, wanted: &[(u64, f64)], opts: &IngestOptions) -> Result<Vec<Option<Frame>>, IngestError> {
    let mut out: Vec<Option<Frame>> = vec![None; wanted.len()];
    frames_at_each(path, wanted, opts, &mut |k, f| out[k] = Some(f))?;
    Ok(out)
}

/// [`frames_at`] one frame at a time: `visit(k, frame)` for `wanted[k]`, in time order for
/// video, as soon as it is read; memory holds one frame whatever the number asked for (a long
/// video's report asks for one per object). What cannot be delivered is not visited.
pub fn frames_at_each(
    path: &Path,
    wanted: &[(u64, f64)],
    opts: &IngestOptions,
    visit: &mut dyn FnMut(usize, Frame),
) -> Result<(), IngestError> {
    let meta = std::fs::metadata(path).map_err(|e| IngestError::Io { path: path.to_owned(), source: e })?;
    if meta.is_dir() || is_list_file(path) || is_image_file(path) {
        let mut src = StillsSource::new(path.to_owned(), collect_stills(path)?, opts)?;
        for (k, &(i, _)) in wanted.iter().enumerate() {
            if let Some(f) = src.frame(i) {
                visit(k, f);
            }
        }
        return Ok(());
    }
    let times: Vec<f64> = wanted.iter().map(|w| w.1).collect();
    video::frames_at_times_each(path, &times, opts, visit)
}

/// Whether a path names an image by its extension.
pub fn is_image_file(path: &Path) -> bool {
    has_extension(path, IMAGE_EXTENSIONS)
}

/// A `.txt`/`.lst` file: a list of images (or, named as an input, possibly a manifest of videos).
pub fn is_list_file(path: &Path) -> bool {
    has_extension(path, &["txt", "lst"])
}

fn has_extension(path: &Path, exts: &[&str]) -> bool {
    path.extension().and_then(|e| e.to_str()).map(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e))).unwrap_or(false)
}

/// Parses "WxH" (e.g. "640x480").
/// The most pixels a frame is analysed at: 3840×2160 (4K UHD). A review holds a few dozen
/// frames at their analysis size at once (the decoder's queue, a batch, the views it cuts):
/// about 260 bytes a pixel at the peak, 4.4 GB at 4096×4096, so larger frames are refused with
/// the figure rather than let run out of memory.
pub const MAX_PIXELS: u64 = 3840 * 2160;

/// Why frames of `w`×`h` are too large to analyse, if they are.
pub fn too_large(w: u32, h: u32) -> Option<String> {
    let px = w as u64 * h as u64;
    (px > MAX_PIXELS).then(|| {
        format!(
            "{w}x{h} is {:.1} million pixels a frame, which would need about {:.1} GB of memory; at most {:.1} million (3840x2160): give a smaller --size",
            px as f64 / 1e6,
            px as f64 * 260.0 / 1e9,
            MAX_PIXELS as f64 / 1e6
        )
    })
}

pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("size '{s}' is not WIDTHxHEIGHT"))?;
    let w: u32 = w.trim().parse().map_err(|_| format!("width in '{s}' is not a number"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("height in '{s}' is not a number"))?;
    if w < 16 || h < 16 || w > 8192 || h > 8192 {
        return Err(format!("size '{s}' is out of range (16 to 8192 each)"));
    }
    if !w.is_multiple_of(2) || !h.is_multiple_of(2) {
        return Err(format!("size '{s}' must have even width and height"));
    }
    if let Some(why) = too_large(w, h) {
        return Err(format!("size '{s}': {why}"));
    }
    Ok((w, h))
}

pub(crate) fn default_threads(requested: usize) -> usize {
    if requested > 0 {
        requested
    } else {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_size_accepts_and_rejects() {
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert_eq!(parse_size("320X256"), Ok((320, 256)));
        assert!(parse_size("640").is_err());
        assert!(parse_size("641x480").is_err());
        assert!(parse_size("axb").is_err());
        assert!(parse_size("8x8").is_err());
        assert_eq!(parse_size("3840x2160"), Ok((3840, 2160)));
        let e = parse_size("4096x4096").unwrap_err();
        assert!(e.contains("16.8 million pixels") && e.contains("GB"), "{e}");
    }

    #[test]
    fn damage_summary_names_what_was_lost() {
        let mut d = DamageReport::default();
        assert!(d.is_clean());
        d.bad_packets = 3;
        d.missing_frames = 12;
        d.record(Some(4.2), Some(1000), "bad packet".into());
        let s = d.summary();
        assert!(s.contains("3 bad packets") && s.contains("12 frames missing") && s.contains("4.200 s"), "{s}");
    }
}
