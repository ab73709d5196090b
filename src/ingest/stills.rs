//! Still images (photo transects): a folder, a list file, or image paths, read in name order.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use super::{is_image_file, DamageReport, Frame, FrameSource, IngestError, IngestOptions, Sampler, SourceInfo, SourceKind};

/// File extensions read as still images.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "tif", "tiff", "bmp"];

/// The images `path` stands for, in natural name order (`img2` before `img10`): the images in a
/// folder (not recursive), the paths listed in a `.txt`/`.lst` file (one a line, `#` comments,
/// relative to the list's folder, kept in the list's order), or the image itself.
pub fn collect_stills(path: &Path) -> Result<Vec<PathBuf>, IngestError> {
    let io = |e| IngestError::Io { path: path.to_owned(), source: e };
    let images = if path.is_dir() {
        let mut v: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image_file(p))
            .collect();
        v.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
        v
    } else if is_image_file(path) {
        vec![path.to_owned()]
    } else {
        let text = std::fs::read_to_string(path).map_err(io)?;
        let base = path.parent().unwrap_or(Path::new("."));
        text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(|l| base.join(l)).collect()
    };
    if images.is_empty() {
        return Err(IngestError::NoImages { path: path.to_owned() });
    }
    Ok(images)
}

/// Compares names so that runs of digits compare by value (`img2` before `img10`); names
/// that compare alike so (`img2`, `img02`) fall back to their bytes, so that the order never
/// depends on the order a folder lists them in.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    alphanumeric_sort::compare_str(a, b).then_with(|| a.cmp(b))
}

/// A sequence of still images delivered as frames, one every `stills_interval_s` seconds.
pub struct StillsSource {
    info: SourceInfo,
    images: Vec<PathBuf>,
    next: usize,
    interval_s: f64,
    sampler: Sampler,
    damage: DamageReport,
    decoded: u64,
}

impl StillsSource {
    /// `label` names the source (the folder or list); `images` are read in the given order.
    pub fn new(label: PathBuf, images: Vec<PathBuf>, opts: &IngestOptions) -> Result<Self, IngestError> {
        if images.is_empty() {
            return Err(IngestError::NoImages { path: label });
        }
        if !(opts.stills_interval_s > 0.0) {
            return Err(IngestError::Invalid { path: label, reason: "the interval between stills must be positive".into() });
        }
        // The first image that can be read sets the native size.
        let mut first_err = None;
        let dims = images.iter().find_map(|p| match image::image_dimensions(p) {
            Ok(d) => Some(d),
            Err(e) => {
                first_err.get_or_insert_with(|| IngestError::BadImage { path: p.clone(), reason: e.to_string() });
                None
            }
        });
        let Some((width, height)) = dims else {
            return Err(first_err.unwrap_or(IngestError::NoImages { path: label }));
        };
        let (out_width, out_height) = opts.size.unwrap_or((width, height));
        if let Some(why) = super::too_large(out_width, out_height) {
            return Err(IngestError::Invalid { path: label, reason: why });
        }
        let n = images.len() as u64;
        let info = SourceInfo {
            path: label,
            kind: SourceKind::Stills,
            width,
            height,
            out_width,
            out_height,
            fps: Some(1.0 / opts.stills_interval_s),
            duration_s: Some(n as f64 * opts.stills_interval_s),
            frames_expected: Some(n),
            codec: "images".into(),
            creation_time: None,
        };
        Ok(StillsSource {
            info,
            images,
            next: 0,
            interval_s: opts.stills_interval_s,
            sampler: Sampler::new(opts.sampling),
            damage: DamageReport::default(),
            decoded: 0,
        })
    }

    /// The image at `index` in delivery order (at the delivered size), if it can be read.
    pub fn frame(&mut self, index: u64) -> Option<Frame> {
        self.next = usize::try_from(index).ok()?;
        self.sampler = Sampler::new(super::Sampling::All);
        self.next_frame().ok().flatten().filter(|f| f.index == index)
    }

    /// The image files in delivery order.
    pub fn images(&self) -> &[PathBuf] {
        &self.images
    }
}

impl FrameSource for StillsSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, IngestError> {
        while self.next < self.images.len() {
            let index = self.next as u64;
            let time_s = index as f64 * self.interval_s;
            let path = self.images[self.next].clone();
            self.next += 1;
            if !self.sampler.take(index, time_s) {
                continue;
            }
            let img = match image::open(&path) {
                Ok(img) => img.into_rgb8(), // (no copy when it is RGB already)
                Err(e) => {
                    self.damage.missing_frames += 1;
                    self.damage.record(Some(time_s), None, format!("{}: not a readable image: {e}", path.display()));
                    continue;
                }
            };
            self.decoded += 1;
            let (w, h) = (self.info.out_width, self.info.out_height);
            let img =
                if img.dimensions() == (w, h) { img } else { image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle) };
            return Ok(Some(Frame { index, time_s, width: w, height: h, rgb: img.into_raw() }));
        }
        if self.decoded == 0 {
            return Err(IngestError::NoFrames { path: self.info.path.clone(), detail: format!(" ({})", self.damage.summary()) });
        }
        Ok(None)
    }

    fn damage(&self) -> &DamageReport {
        &self.damage
    }

    fn frames_decoded(&self) -> u64 {
        self.decoded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_puts_numbers_by_value() {
        let mut v = vec!["img10.png", "img2.png", "img1.png", "img02.png", "a.png"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, vec!["a.png", "img1.png", "img2.png", "img02.png", "img10.png"]);
        let mut v = vec!["frame010.jpg", "frame9.jpg", "frame_b.jpg", "frame_a.jpg", "frame0100.jpg"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, vec!["frame9.jpg", "frame010.jpg", "frame0100.jpg", "frame_a.jpg", "frame_b.jpg"]);
    }
}
