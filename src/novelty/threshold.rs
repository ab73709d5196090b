//! Choosing the mask threshold without ground truth, from the footage's own reconstruction
//! errors (in the spirit of BIIGLE's MAIA, which thresholds at a percentile of the error of the
//! very volume it reviews).
//!
//! Inspection footage is mostly normal: in frames spread over a dive, nearly every pixel is
//! seabed or pipe. Per frame we take a high percentile of the pixel errors; the median of that
//! over frames describes how well *normal* pixels are reconstructed, whatever the few frames
//! with objects do. The threshold is that level times a margin.

use super::mask::Map;

/// Percentile of a frame's pixel errors that stands for its normal pixels' worst.
pub const FRAME_PERCENTILE: f64 = 0.999;
/// Margin above the normal level.
pub const MARGIN: f32 = 1.5;

/// The `q`-quantile of the values (0 ≤ q ≤ 1), by sorting a copy.
pub fn quantile(values: &[f32], q: f64) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f32::total_cmp);
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v[k]
}

/// The unsupervised threshold of a set of difference maps (0–255 scale), and the normal level
/// it was derived from.
pub fn unsupervised_threshold(maps: &[Map]) -> (f32, f32) {
    let per_frame: Vec<f32> = maps.iter().map(|m| quantile(&m.data, FRAME_PERCENTILE)).collect();
    let normal = quantile(&per_frame, 0.5);
    ((normal * MARGIN).clamp(5.0, 200.0), normal)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minority_of_frames_with_objects_does_not_move_the_threshold() {
        let mk = |hot: bool| {
            let mut m = Map::new(100, 100);
            for (i, v) in m.data.iter_mut().enumerate() {
                *v = (i % 20) as f32; // normal error 0..19
            }
            if hot {
                for v in m.data.iter_mut().take(500) {
                    *v = 150.0; // an object: 5 % of the frame
                }
            }
            m
        };
        let maps: Vec<Map> = (0..10).map(|i| mk(i < 3)).collect();
        let (t, normal) = unsupervised_threshold(&maps);
        assert_eq!(normal, 19.0);
        assert!((t - 28.5).abs() < 1e-4, "{t}");
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
    }
}
