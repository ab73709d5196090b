//! How much the picture shows: the spread of its grey levels. Water washed out by haze and the
//! lamps' light, or footage too dark, leaves a picture whose pixels nearly all share one grey
//! level; nothing can be told from the water there, and whatever the detector boxes is
//! compression noise and structure too faint to see. The review measures it and says so
//! ([`LOW_CONTRAST`]).
//!
//! A frame's contrast is the range between the 10th and the 90th percentile of its grey levels
//! outside the burned-in overlay (the text is the sharpest thing in a washed-out picture); the
//! footage's is the median over frames spread over it.

use super::mask::{Grey, Mask};

/// A picture whose middle 80 % of pixels span fewer grey levels than this shows almost
/// nothing: an object counts as showing from a mean change of 8 levels over its pixels
/// (`eval-detector --min-contrast 8`), and a whole picture within that range holds no such
/// change anywhere but in small things.
pub const LOW_CONTRAST: f32 = 8.0;

/// Frames an estimate looks at, at most (evenly chosen).
pub const SAMPLE_FRAMES: usize = 48;

/// The footage's contrast from the grey images of frames spread over it (any sizes), overlay
/// pixels (`exclude`, at any size: scaled to each frame) left out; `None` without frames.
pub fn contrast_of(greys: &[Grey], exclude: Option<&Mask>) -> Option<f32> {
    use rayon::prelude::*;
    let step = greys.len().div_ceil(SAMPLE_FRAMES).max(1);
    let mut each: Vec<f32> = greys.par_iter().step_by(step).filter_map(|g| frame_contrast(g, exclude)).collect();
    if each.is_empty() {
        return None;
    }
    each.sort_by(f32::total_cmp);
    Some(each[each.len() / 2])
}

/// One grey image's contrast (10th to 90th percentile outside `exclude`); `None` when no pixel
/// is left.
pub fn frame_contrast(grey: &Grey, exclude: Option<&Mask>) -> Option<f32> {
    let excluded = exclude.map(|m| m.resize(grey.width, grey.height));
    let mut histogram = [0usize; 256];
    for (i, &v) in grey.data.iter().enumerate() {
        if !excluded.as_ref().is_some_and(|m| m.data[i]) {
            histogram[v as usize] += 1;
        }
    }
    let n: usize = histogram.iter().sum();
    if n == 0 {
        return None;
    }
    let level_at = |share: f64| {
        let rank = ((share * n as f64) as usize).min(n - 1);
        let mut seen = 0;
        histogram.iter().position(|&c| {
            seen += c;
            seen > rank
        })
    };
    Some(level_at(0.9)? as f32 - level_at(0.1)? as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(w: usize, h: usize, f: impl Fn(usize, usize) -> u8) -> Grey {
        Grey { width: w, height: h, data: (0..w * h).map(|i| f(i % w, i / w)).collect() }
    }

    /// A seabed's grey levels spread widely; a washed-out picture's sit within a level or two,
    /// and the burned-in text, the sharpest thing in it, is left out when the overlay is known.
    #[test]
    fn a_washed_out_picture_has_almost_no_contrast_and_a_seabed_has_plenty() {
        let seabed = grey(64, 48, |x, y| (60 + (x * 7 + y * 13) % 90) as u8);
        assert!(contrast_of(&[seabed.clone(), seabed], None).unwrap() > 50.0);
        // Pale water, a level of noise, and white text over its top quarter.
        let washed = grey(64, 48, |x, y| if y < 12 && x % 2 == 0 { 255 } else { 218 + ((x + y) % 2) as u8 });
        let mut text = Mask::new(64, 48);
        text.data[..64 * 12].iter_mut().for_each(|v| *v = true);
        let frames = vec![washed; 5];
        assert!(contrast_of(&frames, None).unwrap() > 30.0, "the text alone spans the levels");
        assert!(contrast_of(&frames, Some(&text)).unwrap() < 2.0);
        // The overlay found at another size is scaled to the frame's.
        let mut small = Mask::new(32, 24);
        small.data[..32 * 6].iter_mut().for_each(|v| *v = true);
        assert!(contrast_of(&frames, Some(&small)).unwrap() < 2.0);
        assert_eq!(contrast_of(&[], None), None);
    }
}
