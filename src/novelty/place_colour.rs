//! Each place's usual colour: how far a pixel's smoothed colour is from the colour its place in
//! the picture usually has over the footage under review, in units of how far it usually is,
//! added to the autoencoder's difference. The autoencoder copies an object's low frequencies
//! (a white bag's brightness, a skate's pale body): its difference is left at the object's
//! edges and folds, and a large pale object on a pale seabed hardly shows. The seabed under a
//! moving camera changes from frame to frame at each place, the lamps' falloff and the water's
//! cast do not, and an object at a place is seldom there for most of the footage.
//!
//! Over frames spread over the footage (at the model's size): each channel box-blurred
//! ([`BLUR_RADIUS`]); each place's median colour over the frames, and the median over the
//! frames of the L1 distance (over R, G, B) of its colour to that median: its usual spread. A
//! pixel's score is its distance over the spread (plus [`SPREAD_FLOOR`], so that a place that
//! never changes is not scored on noise); above the settings' `over`, it adds `weight` × the
//! excess to the difference map (capped at 255, as the colour rarity caps it), before the
//! colour rarity, the smoothing and the baseline. Chosen on the third of
//! J-EDI `train/` and the synth validation dives (docs/results/2026-12-25-place-colour.md).

use serde::{Deserialize, Serialize};

use super::mask::{box_blur, Map};
use super::threshold::median_map;
use super::TrainImage;

/// Radius of the box blur each channel is taken through (model pixels).
pub const BLUR_RADIUS: usize = 4;
/// Added to each place's usual spread (summed channel levels, 0–765): a place whose colour
/// never changes (a still camera, a fixed part of the vehicle) is not scored on noise.
pub const SPREAD_FLOOR: f32 = 4.0;
/// The fewest frames the usual colours are learnt from.
pub const MIN_FRAMES: usize = 8;

/// How a score (a distance over its usual value) enters the difference: the settings'
/// `place_colour` and `surround` ([`super::surround`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExcessWeight {
    /// Difference units per unit of score above `over`.
    pub weight: f32,
    /// The score up to which a pixel adds nothing.
    pub over: f32,
}

impl ExcessWeight {
    /// Adds `weight` × (score − `over`) to `d` where a pixel's score, `distance` over `usual`,
    /// is above `over`, capping the sum at 255 (as the colour rarity caps it).
    pub(crate) fn add_excess(self, d: &mut Map, distance: &Map, usual: &Map) {
        for ((v, &x), &s) in d.data.iter_mut().zip(&distance.data).zip(&usual.data) {
            let z = x / s;
            if z > self.over {
                *v = (*v + self.weight * (z - self.over)).min(255.0);
            }
        }
    }
}

/// The weight new detectors' and the shipped model's settings give it.
pub const DEFAULT: ExcessWeight = ExcessWeight { weight: 5.0, over: 3.0 };

/// An image's three channels (R, G, B), each box-blurred by [`BLUR_RADIUS`].
pub type Planes = [Map; 3];

/// The smoothed planes of images of one size spread over the footage; None from fewer than
/// [`MIN_FRAMES`] images or images of several sizes.
pub fn planes_of(images: &[&TrainImage]) -> Option<Vec<Planes>> {
    use rayon::prelude::*;
    let first = images.first()?;
    if images.len() < MIN_FRAMES || images.iter().any(|i| (i.width, i.height) != (first.width, first.height)) {
        return None;
    }
    Some(images.par_iter().map(|i| smoothed(i)).collect())
}

/// The usual colour of each place of one footage, and its usual spread.
#[derive(Clone, Debug)]
pub struct PlaceColour {
    /// Median smoothed colour per channel (planar R, G, B).
    median: Planes,
    /// Median L1 distance to it, plus [`SPREAD_FLOOR`].
    spread: Map,
}

impl PlaceColour {
    /// Learns from the smoothed frames of one footage ([`planes_of`]).
    pub fn learn(planes: &[Planes]) -> Option<Self> {
        use rayon::prelude::*;
        let channel = |c: usize| median_map(&planes.iter().map(|p| p[c].clone()).collect::<Vec<Map>>());
        let median: Planes = [channel(0)?, channel(1)?, channel(2)?];
        let distances: Vec<Map> = planes.par_iter().map(|p| distance(p, &median)).collect();
        let mut spread = median_map(&distances)?;
        spread.data.iter_mut().for_each(|s| *s += SPREAD_FLOOR);
        Some(PlaceColour { median, spread })
    }

    /// Adds the score of one smoothed image ([`smoothed`]), weighted as `w` says, to its
    /// difference map `d` (same size), capping the sum at 255.
    pub fn add_to(&self, d: &mut Map, planes: &Planes, w: ExcessWeight) {
        if planes[0].data.len() != self.spread.data.len() || d.data.len() != self.spread.data.len() {
            return;
        }
        w.add_excess(d, &distance(planes, &self.median), &self.spread);
    }
}

/// The image's three channels, each box-blurred by [`BLUR_RADIUS`].
pub fn smoothed(img: &TrainImage) -> Planes {
    let (w, h) = (img.width, img.height);
    std::array::from_fn(|c| {
        let plane = Map { width: w, height: h, data: img.planar[c * w * h..(c + 1) * w * h].iter().map(|&v| v as f32).collect() };
        box_blur(&plane, BLUR_RADIUS)
    })
}

/// Per pixel, the L1 distance (over the channels) between two planar colour images.
pub(crate) fn distance(a: &Planes, b: &Planes) -> Map {
    let mut d = Map::new(a[0].width, a[0].height);
    for (pa, pb) in a.iter().zip(b) {
        for ((o, &x), &y) in d.data.iter_mut().zip(&pa.data).zip(&pb.data) {
            *o += (x - y).abs();
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A blue-green seabed whose texture moves with the camera, over 12 frames.
    fn seabed(t: usize, patch: Option<(usize, usize)>) -> TrainImage {
        TrainImage::painted(64, 64, t as f64, |x, y| {
            if let Some((px, py)) = patch {
                if (px..px + 16).contains(&x) && (py..py + 16).contains(&y) {
                    return [230.0, 230.0, 220.0];
                }
            }
            let v = 5.0 * (((x + 3 * t) as f32 * 0.4).sin() + ((y + 2 * t) as f32 * 0.3).cos());
            [40.0 + v, 90.0 + v, 100.0 + v]
        })
    }

    /// A pale patch at a place where the seabed is dark scores high above `over`, the seabed
    /// itself nothing; a patch that sits at one place for most of the footage is that place's
    /// usual colour and scores nothing there.
    #[test]
    fn an_object_away_from_its_places_usual_colour_scores_and_the_seabed_does_not() {
        let w = ExcessWeight { weight: 1.0, over: 3.0 };
        // The patch at another place in each of a few frames: the usual colours are the seabed's.
        let frames: Vec<TrainImage> = (0..12).map(|t| seabed(t, (t % 4 == 0).then_some((4 * t, 8)))).collect();
        let refs: Vec<&TrainImage> = frames.iter().collect();
        let pc = PlaceColour::learn(&planes_of(&refs).unwrap()).unwrap();
        let img = seabed(5, Some((24, 32)));
        let mut d = Map::new(64, 64);
        pc.add_to(&mut d, &smoothed(&img), w);
        assert!(d.at(32, 40) > 15.0, "the patch's centre scores far above `over`: {}", d.at(32, 40));
        let away: Vec<f32> = (0..64).flat_map(|y| (0..20).map(move |x| (x, y))).map(|(x, y)| d.at(x, y)).collect();
        let scoring = away.iter().filter(|&&v| v > 0.0).count();
        let most = away.iter().cloned().fold(0.0, f32::max);
        assert!(
            scoring * 100 < away.len() && most < 0.05 * d.at(32, 40),
            "the seabed away from the patch scores next to nothing: {scoring} of {} pixels, at most {most}",
            away.len()
        );
        // The patch at one place in 9 of 12 frames.
        let held: Vec<TrainImage> = (0..12).map(|t| seabed(t, (t % 4 != 0).then_some((24, 32)))).collect();
        let refs: Vec<&TrainImage> = held.iter().collect();
        let pc = PlaceColour::learn(&planes_of(&refs).unwrap()).unwrap();
        let mut d = Map::new(64, 64);
        pc.add_to(&mut d, &smoothed(&img), w);
        assert_eq!(d.at(32, 40), 0.0, "a place's usual colour scores nothing");
        assert!(planes_of(&refs[..MIN_FRAMES - 1]).is_none(), "too few frames learn nothing");
    }
}
