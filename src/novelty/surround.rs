//! Each pixel's contrast with its surround: how far its smoothed colour is from the mean colour
//! of the picture around it, in units of how far it usually is at that place over the footage,
//! added to the autoencoder's difference. An object differs from the seabed right around it (a
//! pale skate on dark sand, a can on rubble), which the autoencoder, copying its low
//! frequencies, hardly shows; each place's usual colour ([`super::place_colour`]) sees it only
//! where the place's colour keeps still over the footage, and a camera that moves or changes
//! its exposure, or lamps that swing, change every place's colour while the contrast of the
//! seabed with its own surround stays what it was. Where the picture always has such a
//! contrast (the lamps' falloff, the edge of the vehicle, an object held at one place for most
//! of the footage) its usual value is high and it scores nothing there.
//!
//! Over the same smoothed frames as the place colour ([`super::place_colour::smoothed`]): a
//! pixel's contrast is the L1 distance (over R, G, B) between its smoothed colour and the box
//! mean of radius [`SURROUND_RADIUS`] around it; each place's usual contrast is its median over
//! the frames, plus [`super::place_colour::SPREAD_FLOOR`]. A pixel's score is its contrast over
//! the usual one; above the settings' `over` it adds `weight` × the excess to the difference
//! map (capped at 255), as the place colour does. Chosen on the third of J-EDI `train/` and
//! the synth validation dives (docs/results/2026-12-25-surround.md).

use super::mask::{box_blur, Map};
use super::place_colour::{distance, ExcessWeight, Planes, SPREAD_FLOOR};
use super::threshold::median_map;

/// Radius (model pixels) of the box the surround's mean colour is taken over: a few of the
/// autoencoder's bottleneck cells, so that an object of up to about that size stands out
/// from it.
pub const SURROUND_RADIUS: usize = 16;

/// The weight new detectors' and the shipped model's settings give it.
pub const DEFAULT: ExcessWeight = ExcessWeight { weight: 10.0, over: 3.0 };

/// Each place's usual contrast with its surround over one footage.
#[derive(Clone, Debug)]
pub struct Surround {
    /// Median contrast, plus [`SPREAD_FLOOR`].
    usual: Map,
}

impl Surround {
    /// Learns from the smoothed frames of one footage (one size, at least
    /// [`super::place_colour::MIN_FRAMES`]; [`super::place_colour::planes_of`] checks both).
    pub fn learn(planes: &[Planes]) -> Option<Self> {
        use rayon::prelude::*;
        let contrasts: Vec<Map> = planes.par_iter().map(contrast).collect();
        let mut usual = median_map(&contrasts)?;
        usual.data.iter_mut().for_each(|s| *s += SPREAD_FLOOR);
        Some(Surround { usual })
    }

    /// Adds the score of one smoothed image, weighted as `w` says, to its difference map `d`
    /// (same size), capping the sum at 255.
    pub fn add_to(&self, d: &mut Map, planes: &Planes, w: ExcessWeight) {
        if d.data.len() != self.usual.data.len() || planes[0].data.len() != self.usual.data.len() {
            return;
        }
        w.add_excess(d, &contrast(planes), &self.usual);
    }
}

/// Per pixel, the L1 distance between the smoothed colour and the box mean around it.
fn contrast(planes: &Planes) -> Map {
    let around: Planes = std::array::from_fn(|c| box_blur(&planes[c], SURROUND_RADIUS));
    distance(planes, &around)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::novelty::place_colour::{planes_of, smoothed};
    use crate::novelty::TrainImage;

    /// Sand whose ripples move with the camera, and the lamps' falloff: a bright middle.
    fn sand(t: usize, patch: Option<(usize, usize)>) -> TrainImage {
        TrainImage::painted(96, 96, t as f64, |x, y| {
            if let Some((px, py)) = patch {
                if (px..px + 10).contains(&x) && (py..py + 10).contains(&y) {
                    return [200.0, 196.0, 170.0];
                }
            }
            let lamp = if (24..72).contains(&x) { 30.0 } else { 0.0 };
            let v = 6.0 * (((x + 3 * t) as f32 * 0.5).sin() + ((y + 2 * t) as f32 * 0.4).cos());
            [60.0 + lamp + v, 70.0 + lamp + v, 80.0 + lamp + v]
        })
    }

    /// A small pale patch on dark sand scores; the sand's moving ripples and the lamps' fixed
    /// edge score nothing, nor does a patch at the one place it holds in most of the frames
    /// learnt from; too few frames learn nothing.
    #[test]
    fn an_object_unlike_its_surround_scores_and_the_seabed_and_the_lamps_edge_do_not() {
        let w = ExcessWeight { weight: 1.0, over: 3.0 };
        let frames: Vec<TrainImage> = (0..12).map(|t| sand(t, None)).collect();
        let refs: Vec<&TrainImage> = frames.iter().collect();
        let s = Surround::learn(&planes_of(&refs).unwrap()).unwrap();
        let score = |img: &TrainImage, s: &Surround| {
            let mut d = Map::new(96, 96);
            s.add_to(&mut d, &smoothed(img), w);
            d
        };
        let d = score(&sand(5, Some((8, 40))), &s);
        assert!(d.at(13, 45) > 5.0, "the patch's centre scores far above `over`: {}", d.at(13, 45));
        let plain = score(&sand(5, None), &s);
        let scoring = plain.data.iter().filter(|&&v| v > 0.0).count();
        let most = plain.data.iter().cloned().fold(0.0, f32::max);
        assert!(
            scoring * 50 < plain.data.len() && most < 0.1 * d.at(13, 45),
            "sand and the lamps' edge score next to nothing: {scoring} of {} pixels, at most {most}",
            plain.data.len()
        );
        let far: f32 = (0..96).flat_map(|y| (60..96).map(move |x| (x, y))).map(|(x, y)| d.at(x, y)).fold(0.0, f32::max);
        assert_eq!(far, 0.0, "far from the patch nothing scores");
        let held: Vec<TrainImage> = (0..12).map(|t| sand(t, (t % 4 != 0).then_some((8, 40)))).collect();
        let refs: Vec<&TrainImage> = held.iter().collect();
        let s = Surround::learn(&planes_of(&refs).unwrap()).unwrap();
        assert_eq!(score(&sand(5, Some((8, 40))), &s).at(13, 45), 0.0, "a place's usual contrast scores nothing");
        assert!(planes_of(&refs[..crate::novelty::place_colour::MIN_FRAMES - 1]).is_none(), "too few frames");
    }
}
