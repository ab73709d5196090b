//! The ground truth `synth` writes beside the video: `truth.json` (objects, per-frame boxes),
//! object-id masks (`masks/NNNNNN.png`) and `nav.csv`.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Format tag of `truth.json`.
pub const TRUTH_FORMAT: &str = "vip-review-synth-truth/1";

/// Contents of `truth.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Truth {
    pub format: String,
    pub generator: String,
    pub seed: u64,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
    /// Frames in `video.mp4`; frame i is shown at i / fps seconds.
    pub frames: u64,
    pub water: String,
    /// Particles suspended in the water (older truth files: the renderer's own).
    #[serde(default)]
    pub particles: crate::synth::render::Particles,
    pub overlay: bool,
    /// The x264 CRF the video was encoded with (older truth files: not recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crf: Option<u32>,
    /// Camera and exposure conditions (older truth files: the renderer's own draws).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<crate::synth::Conditions>,
    pub normal_only: bool,
    /// A mask PNG is written for every frame whose index is a multiple of this.
    pub mask_every: u64,
    /// Bit depth of the mask PNGs (8, or 16 when there are 256 objects or more).
    pub mask_bits: u8,
    /// Wall-clock time of frame 0 (ISO 8601, UTC).
    pub start_time: String,
    /// Pixel rectangles [x0, y0, x1, y1) that the telemetry overlay may draw into.
    pub overlay_regions: Vec<[u32; 4]>,
    pub pipe_radius_m: f64,
    pub rov_speed_m_s: f64,
    pub classes: Vec<String>,
    /// The classes objects were drawn from (`synth --classes`), in the order given; empty when
    /// all were (and in truth files written before it was recorded).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub class_pool: Vec<String>,
    pub objects: Vec<TruthObject>,
}

/// One object: what it is, where it lies, and where it shows in each frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TruthObject {
    /// The value of its pixels in the masks.
    pub id: u32,
    pub class: String,
    pub biological: bool,
    pub moving: bool,
    pub size_m: f64,
    pub first_frame: Option<u64>,
    pub last_frame: Option<u64>,
    pub visible_frames: u64,
    /// The moment the camera passes over it, and where it is then.
    pub pass_time_s: f64,
    pub position: Position,
    /// Box in every frame it is visible in: x0, y0 inclusive, x1, y1 exclusive (pixels).
    pub boxes: Vec<FrameBox>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Position {
    pub latitude: f64,
    pub longitude: f64,
    pub depth_m: f64,
    /// Survey frame: metres east and north of the route's origin.
    pub x_m: f64,
    pub y_m: f64,
    /// Along the pipeline and offset to its left (m).
    pub kp_km: f64,
    pub offset_m: f64,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct FrameBox {
    pub frame: u64,
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    pub area: u32,
}

impl Truth {
    pub fn load(path: &Path) -> Result<Truth, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let truth: Truth = serde_json::from_str(&text).map_err(|e| format!("{}: not a truth file: {e}", path.display()))?;
        if truth.format != TRUTH_FORMAT {
            return Err(format!("{}: format '{}', expected '{TRUTH_FORMAT}'", path.display(), truth.format));
        }
        Ok(truth)
    }

    /// Frames that have a mask PNG.
    pub fn mask_frames(&self) -> impl Iterator<Item = u64> + '_ {
        (0..self.frames).step_by(self.mask_every.max(1) as usize)
    }

    /// Name of the mask file of a frame, relative to the synth folder.
    pub fn mask_name(frame: u64) -> String {
        format!("masks/{frame:06}.png")
    }
}

/// Reads a mask PNG (8 or 16 bit) as object ids.
pub fn read_mask(path: &Path) -> Result<(u32, u32, Vec<u16>), String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let (w, h) = (img.width(), img.height());
    // Values are ids, not intensities: no rescaling between bit depths.
    let ids = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw().into_iter().map(u16::from).collect(),
        image::DynamicImage::ImageLuma16(g) => g.into_raw(),
        other => return Err(format!("{}: a mask must be 8- or 16-bit grey, not {:?}", path.display(), other.color())),
    };
    Ok((w, h, ids))
}
