//! A compact feature vector of an object crop (64×64 RGB) for the classifier: raw pixels are
//! 12 288 numbers, far too many for an RBF SVM that is retrained during the review.
//!
//! - colour of the object against its surroundings: mean and spread of R, G, B in the crop's
//!   centre, less those of its border ring (the seabed around it), which cancels most of the
//!   water's colour cast (6 values), and the centre's mean colour relative to the border (3);
//! - a hue histogram of the centre weighted by saturation (12) and a brightness histogram (8),
//!   both of the centre's pixels relative to the seabed around (each channel over the border
//!   ring's mean), so that a crab in green water has the hue of the same crab in blue water;
//! - gradient orientations, magnitude-weighted, that do not change when the object turns: in
//!   three rings about the crop's centre, each gradient's orientation relative to the radius
//!   through it (8 bins a ring), and the whole crop's orientation histogram turned to start at
//!   its strongest bin (8) — 32 in all. (A HOG over a 4×4 grid of cells, 128 numbers, is kept as
//!   [`Gradients::Cells`] for comparison: objects lie any way round, so a grid mostly tells how
//!   an object happens to lie; `vip-lab eval-classifier` compares them);
//! - shape of the object's silhouette (pixels whose colour is far from the seabed around):
//!   log colour ratios object/seabed (3), filled fraction, elongation, compactness, and the
//!   fraction of the silhouette in four rings around the centre (a tyre is a ring, a starfish
//!   thins out, a can fills its box) (7).
//!
//! 71 numbers in all; the classifier standardises them.

use crate::track::CROP_SIZE;

/// Length of [`features`]' output.
pub const FEATURES: usize = 9 + 12 + 8 + 32 + 10;

/// Length of [`object_features`]: a crop's [`FEATURES`] and the size of its box (2).
pub const OBJECT_FEATURES: usize = FEATURES + 2;

/// How much each of the two size features counts in the classifier's distance against one
/// (standardised) appearance feature. Size tells kinds apart where appearance does not (a soda
/// can and a tyre are both a dark round thing in turbid water): on the two three-dive series
/// (179 objects), `cargo run --release --example one_shot -- --size W`'s known/new AUROC of
/// the nearest individual went 0.615 (appearance alone) → 0.646 (W 2), 0.679 (4), 0.692 (6),
/// 0.695 (8), 0.689 (12); on cls-1…6 0.652 → 0.695 (4), 0.696 (6), 0.692 (8); size alone 0.631.
pub const SIZE_WEIGHT: f64 = 5.0;

/// The classifier's input for one view of an object: the crop's appearance ([`features`]) and
/// the log of its box's size in the picture ([`crate::track::box_size`]).
pub fn object_features(rgb: &[u8], box_size: [f64; 2]) -> Vec<f64> {
    let mut f = features(rgb);
    f.extend(box_size.map(|v| v.max(1e-4).ln()));
    f
}

/// Per-dimension weights of [`object_features`] for the classifier (appearance 1, size
/// [`SIZE_WEIGHT`]).
pub fn object_feature_weights() -> Vec<f64> {
    let mut w = vec![1.0; FEATURES];
    w.extend([SIZE_WEIGHT; 2]);
    w
}

/// How gradients are described.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gradients {
    /// 4×4 cells × 8 orientations (128): depends on how the object lies in the crop.
    Cells,
    /// Orientation relative to the direction from the crop's centre, in 3 rings × 8 bins, plus
    /// the whole crop's orientations turned to their strongest (32): the same for an object
    /// turned about the centre.
    Radial,
}

/// The feature vector of a `CROP_SIZE`² RGB crop, as the classifier uses it (rotation-invariant
/// gradients; see [`Gradients`]).
pub fn features(rgb: &[u8]) -> Vec<f64> {
    features_with(rgb, Gradients::Radial)
}

/// [`features`] with a choice of gradient description.
pub fn features_with(rgb: &[u8], gradients: Gradients) -> Vec<f64> {
    let n = CROP_SIZE;
    assert_eq!(rgb.len(), n * n * 3, "crop size");
    let px = |x: usize, y: usize| -> [f64; 3] {
        let i = (y * n + x) * 3;
        [rgb[i] as f64 / 255.0, rgb[i + 1] as f64 / 255.0, rgb[i + 2] as f64 / 255.0]
    };
    // The crop holds the object's box enlarged by 1.25: the centre is mostly object, the outer
    // eighth on each side mostly seabed.
    let ring = n / 8;
    let border = |x: usize, y: usize| x < ring || y < ring || x >= n - ring || y >= n - ring;
    let (mut bs, mut bn) = ([0.0f64; 3], 0.0);
    for y in 0..n {
        for x in (0..n).filter(|&x| border(x, y)) {
            let p = px(x, y);
            for c in 0..3 {
                bs[c] += p[c];
            }
            bn += 1.0;
        }
    }
    // Hue and brightness are read relative to the seabed around the object (each channel over
    // the border ring's mean, von Kries style): the water's colour cast and the lamps' falloff
    // multiply every channel, and a crab in green water is otherwise another hue than the same
    // crab in blue water.
    let white: [f64; 3] = std::array::from_fn(|c| 0.5 / (bs[c] / bn).max(0.02));
    let (mut cs, mut cs2, mut cn) = ([0.0f64; 3], [0.0f64; 3], 0.0);
    let mut rel = [0.0f64; 3];
    let mut hue = [0.0f64; 12];
    let mut val = [0.0f64; 8];
    for y in 0..n {
        for x in (0..n).filter(|&x| !border(x, y)) {
            let p = px(x, y);
            for c in 0..3 {
                cs[c] += p[c];
                cs2[c] += p[c] * p[c];
            }
            cn += 1.0;
            let q: [f64; 3] = std::array::from_fn(|c| (p[c] * white[c]).min(1.0));
            for c in 0..3 {
                rel[c] += q[c];
            }
            let (h, s, v) = hsv(q);
            hue[((h * 12.0) as usize).min(11)] += s;
            val[((v * 8.0) as usize).min(7)] += 1.0;
        }
    }
    let mut out = Vec::with_capacity(FEATURES);
    for c in 0..3 {
        let m = cs[c] / cn;
        out.push(m - bs[c] / bn);
        out.push((cs2[c] / cn - m * m).max(0.0).sqrt());
    }
    for c in 0..3 {
        out.push(rel[c] / cn);
    }
    let hs: f64 = hue.iter().sum::<f64>().max(1e-9);
    out.extend(hue.iter().map(|v| v / hs));
    out.extend(val.iter().map(|v| v / cn));
    match gradients {
        Gradients::Cells => out.extend(cell_hog(&px)),
        Gradients::Radial => out.extend(radial_hog(&px)),
    }
    // Silhouette: colour distance from the seabed's mean, thresholded halfway to its 95th
    // percentile.
    let bg = [bs[0] / bn, bs[1] / bn, bs[2] / bn];
    let dist: Vec<f64> = (0..n * n)
        .map(|i| {
            let p = px(i % n, i / n);
            ((p[0] - bg[0]).powi(2) + (p[1] - bg[1]).powi(2) + (p[2] - bg[2]).powi(2)).sqrt()
        })
        .collect();
    let mut sorted = dist.clone();
    sorted.sort_by(f64::total_cmp);
    let t = 0.5 * sorted[(sorted.len() * 95) / 100];
    let fg: Vec<bool> = dist.iter().map(|&d| d > t && t > 0.0).collect();
    let area = fg.iter().filter(|&&b| b).count() as f64;
    let (mut fs, mut fc) = ([0.0f64; 3], 0.0);
    for (i, _) in fg.iter().enumerate().filter(|(_, &b)| b) {
        let p = px(i % n, i / n);
        for c in 0..3 {
            fs[c] += p[c];
        }
        fc += 1.0;
    }
    for c in 0..3 {
        let obj = if fc > 0.0 { fs[c] / fc } else { bg[c] };
        out.push(((obj + 0.02) / (bg[c] + 0.02)).ln());
    }
    out.push(area / (n * n) as f64);
    let (mut mx, mut my) = (0.0, 0.0);
    for (i, _) in fg.iter().enumerate().filter(|(_, &b)| b) {
        mx += (i % n) as f64;
        my += (i / n) as f64;
    }
    let (mx, my) = if area > 0.0 { (mx / area, my / area) } else { (n as f64 / 2.0, n as f64 / 2.0) };
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    let mut perimeter = 0.0;
    let mut rings = [0.0f64; 4];
    for (i, _) in fg.iter().enumerate().filter(|(_, &b)| b) {
        let (x, y) = ((i % n) as f64 - mx, (i / n) as f64 - my);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
        let (cx, cy) = (i % n, i / n);
        let edge = cx == 0 || cy == 0 || cx == n - 1 || cy == n - 1 || !fg[i - 1] || !fg[i + 1] || !fg[i - n] || !fg[i + n];
        perimeter += edge as u8 as f64;
        let r = ((cx as f64 - n as f64 / 2.0).hypot(cy as f64 - n as f64 / 2.0) / (n as f64 / 2.0) * 4.0) as usize;
        rings[r.min(3)] += 1.0;
    }
    let (a, b, c) = (sxx / area.max(1.0), syy / area.max(1.0), sxy / area.max(1.0));
    let root = ((a - b).powi(2) + 4.0 * c * c).sqrt();
    let (l1, l2) = ((a + b + root) / 2.0, ((a + b - root) / 2.0).max(0.0));
    out.push(if l1 > 0.0 { (l2 / l1).sqrt() } else { 1.0 });
    out.push(if area > 0.0 { perimeter * perimeter / (4.0 * std::f64::consts::PI * area) / 10.0 } else { 0.0 });
    out.extend(rings.iter().map(|v| v / area.max(1.0)));
    out
}

type Pixel<'a> = &'a dyn Fn(usize, usize) -> [f64; 3];

/// Luma gradient (gx, gy) at (x, y), central differences clamped at the edges.
fn gradient(px: Pixel, x: usize, y: usize) -> (f64, f64) {
    let n = CROP_SIZE;
    let grey = |x: usize, y: usize| {
        let p = px(x.min(n - 1), y.min(n - 1));
        0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
    };
    (grey(x + 1, y) - grey(x.saturating_sub(1), y), grey(x, y + 1) - grey(x, y.saturating_sub(1)))
}

/// Unsigned orientation in [0, π) (a gradient pointing left is the same edge as one pointing
/// right: atan2's π folds to 0).
fn orientation(gx: f64, gy: f64) -> f64 {
    gy.atan2(gx).rem_euclid(std::f64::consts::PI)
}

/// Every pixel with a gradient: (x, y, unsigned orientation, magnitude).
fn gradients(px: Pixel<'_>) -> impl Iterator<Item = (usize, usize, f64, f64)> + '_ {
    let n = CROP_SIZE;
    (0..n * n).filter_map(move |i| {
        let (x, y) = (i % n, i / n);
        let (gx, gy) = gradient(px, x, y);
        let mag = gx.hypot(gy);
        (mag > 0.0).then(|| (x, y, orientation(gx, gy), mag))
    })
}

/// One of 8 bins over [0, π).
fn bin8(angle: f64) -> usize {
    ((angle / std::f64::consts::PI * 8.0) as usize).min(7)
}

fn normalised(c: &[f64]) -> impl Iterator<Item = f64> + '_ {
    let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt() + 1e-3;
    c.iter().map(move |v| v / norm)
}

/// Gradient orientation histograms: 4×4 cells of 16 pixels, 8 unsigned orientations,
/// magnitude-weighted, each cell normalised (128).
fn cell_hog(px: Pixel) -> Vec<f64> {
    let n = CROP_SIZE;
    let cell = n / 4;
    let mut hog = [[0.0f64; 8]; 16];
    for (x, y, o, mag) in gradients(px) {
        hog[(y / cell) * 4 + x / cell][bin8(o)] += mag;
    }
    hog.iter().flat_map(|c| normalised(c).collect::<Vec<_>>()).collect()
}

/// Rotation-invariant gradients (32): in three rings about the centre, the histogram (8 bins)
/// of each gradient's orientation relative to the radius through it (an edge running round
/// the object and one pointing out of it stay apart whichever way the object lies); and the
/// whole crop's orientation histogram (8) turned so that its strongest bin comes first.
fn radial_hog(px: Pixel) -> Vec<f64> {
    let n = CROP_SIZE;
    let pi = std::f64::consts::PI;
    let c = (n as f64 - 1.0) / 2.0;
    let mut rings = [[0.0f64; 8]; 3];
    let mut global = [0.0f64; 8];
    for (x, y, o, mag) in gradients(px) {
        global[bin8(o)] += mag;
        let (dx, dy) = (x as f64 - c, y as f64 - c);
        let r = dx.hypot(dy) / (n as f64 / 2.0);
        if !(1e-9..1.0).contains(&r) {
            continue;
        }
        rings[((r * 3.0) as usize).min(2)][bin8((o - orientation(dx, dy)).rem_euclid(pi))] += mag;
    }
    let peak = (0..8).max_by(|&a, &b| global[a].total_cmp(&global[b])).unwrap_or(0);
    let turned: Vec<f64> = (0..8).map(|k| global[(peak + k) % 8]).collect();
    let mut out: Vec<f64> = rings.iter().flat_map(|c| normalised(c).collect::<Vec<_>>()).collect();
    out.extend(normalised(&turned));
    out
}

/// Hue in [0, 1), saturation and value of an RGB triple in [0, 1].
fn hsv([r, g, b]: [f64; 3]) -> (f64, f64, f64) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        ((g - b) / d).rem_euclid(6.0) / 6.0
    } else if max == g {
        ((b - r) / d + 2.0) / 6.0
    } else {
        ((r - g) / d + 4.0) / 6.0
    };
    (h.clamp(0.0, 0.999_999), if max > 0.0 { d / max } else { 0.0 }, max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crop(f: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
        let mut v = Vec::with_capacity(CROP_SIZE * CROP_SIZE * 3);
        for y in 0..CROP_SIZE {
            for x in 0..CROP_SIZE {
                v.extend_from_slice(&f(x, y));
            }
        }
        v
    }

    #[test]
    fn features_tell_a_red_disc_from_a_striped_grey_object_on_the_same_seabed() {
        let seabed = [40u8, 110, 100];
        let red = crop(|x, y| if (x as f64 - 32.0).hypot(y as f64 - 32.0) < 18.0 { [200, 60, 50] } else { seabed });
        let stripes =
            crop(|x, y| if (16..48).contains(&x) && (16..48).contains(&y) && (x / 4) % 2 == 0 { [120, 120, 120] } else { seabed });
        let (a, b) = (features(&red), features(&stripes));
        assert_eq!(a.len(), FEATURES);
        assert!(a.iter().chain(&b).all(|v| v.is_finite()));
        // Red minus the seabed's red, in the centre: positive for the disc, about nil for grey.
        assert!(a[0] > 0.2 && b[0] < 0.1, "{} {}", a[0], b[0]);
        let dist: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
        assert!(dist > 1.0, "distance {dist}");
        // The same crop gives the same vector.
        assert_eq!(features(&red), a);
    }

    /// An object turned by a right angle keeps its features (the cell-grid HOG does not): a
    /// bar lying across the crop and the same bar standing up.
    #[test]
    fn an_object_turned_about_the_centre_keeps_its_features() {
        let seabed = [40u8, 110, 100];
        let bar = |x: usize, y: usize| (10..54).contains(&x) && (26..38).contains(&y) && !((20..24).contains(&x) && y > 32);
        let lying = crop(|x, y| if bar(x, y) { [180, 150, 60] } else { seabed });
        let standing = crop(|x, y| if bar(y, CROP_SIZE - 1 - x) { [180, 150, 60] } else { seabed });
        let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
        let (r1, r2) = (features_with(&lying, Gradients::Radial), features_with(&standing, Gradients::Radial));
        let (c1, c2) = (features_with(&lying, Gradients::Cells), features_with(&standing, Gradients::Cells));
        assert_eq!(r1.len(), FEATURES);
        assert!(dist(&r1, &r2) < 0.05, "turned: {}", dist(&r1, &r2));
        assert!(dist(&c1, &c2) > 1.0, "the cell grid sees a different object: {}", dist(&c1, &c2));
    }

    /// The same object on the same seabed seen through greener, dimmer water: its hue and
    /// brightness histograms and its colour relative to the seabed stay (read from the raw
    /// pixels, they shifted with the water).
    #[test]
    fn a_colour_cast_on_object_and_seabed_leaves_hue_and_brightness_features() {
        let disc = |cast: [f64; 3]| {
            let tint = |p: [u8; 3]| -> [u8; 3] { std::array::from_fn(|c| (p[c] as f64 * cast[c]).round() as u8) };
            crop(move |x, y| if (x as f64 - 32.0).hypot(y as f64 - 32.0) < 18.0 { tint([200, 90, 60]) } else { tint([120, 120, 110]) })
        };
        let (a, b) = (features(&disc([1.0, 1.0, 1.0])), features(&disc([0.55, 0.85, 0.7])));
        // Relative colour (6..9), hue (9..21) and brightness (21..29) histograms.
        let dist: f64 = a[6..29].iter().zip(&b[6..29]).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
        assert!(dist < 0.05, "histograms moved by {dist}: {:?} vs {:?}", &a[6..29], &b[6..29]);
        assert!((a[9..21].iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }

    /// Two kinds that look the same in their crops (a crop is scaled to 64 × 64 whatever the
    /// object's size) are told apart by the size of their boxes: a soda can and a tyre in
    /// turbid water are both a dark round thing.
    #[test]
    fn objects_that_look_alike_are_told_apart_by_their_size() {
        use crate::judge::svm::{Classifier, Sample, SvmSettings};
        use crate::rng::Rng;
        let seabed = [40u8, 110, 100];
        let mut rng = Rng::new(3);
        let mut view = |big: bool| {
            let rgb: Vec<u8> = crop(|x, y| if (x as f64 - 32.0).hypot(y as f64 - 32.0) < 20.0 { [30, 30, 32] } else { seabed })
                .into_iter()
                .map(|v| (v as f64 + rng.range(-10.0, 10.0)).clamp(0.0, 255.0) as u8)
                .collect();
            let side = if big { 0.12 } else { 0.03 } * rng.range(0.85, 1.15);
            (rgb, [side, side])
        };
        let mut samples = Vec::new();
        let mut held = Vec::new();
        for i in 0..40 {
            let big = i % 2 == 1;
            let (rgb, size) = view(big);
            let s = Sample { x: object_features(&rgb, size), class: big as usize, group: i };
            if i < 30 {
                samples.push(s)
            } else {
                held.push(s)
            }
        }
        assert_eq!(samples[0].x.len(), OBJECT_FEATURES);
        let names = ["soda-can".to_string(), "tyre".to_string()];
        let clf = Classifier::train_weighted(&names, &samples, SvmSettings::default(), &object_feature_weights()).unwrap();
        for s in &held {
            assert_eq!(clf.judge(&s.x).class, s.class, "a view of the {}", names[s.class]);
        }
        // Appearance alone cannot tell them apart: no better than chance on the held views.
        let strip = |s: &Sample| Sample { x: s.x[..FEATURES].to_vec(), class: s.class, group: s.group };
        let flat = Classifier::train(&names, &samples.iter().map(strip).collect::<Vec<_>>(), SvmSettings::default()).unwrap();
        let right = held.iter().filter(|s| flat.judge(&s.x[..FEATURES]).class == s.class).count();
        assert!(right <= 7, "{right} of 10 by appearance alone");
    }
}
