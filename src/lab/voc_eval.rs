//! The review's boxes scored against Pascal VOC boxes on real camera frames (`vip-lab
//! eval-detector --voc DIR`), such as Trash-ICRA19's JAMSTEC J-EDI frames: each sequence of
//! frames (`<seq>_frame<n>.jpg`) is reviewed as an image list, as a user would review it, and
//! the detector's boxes of each frame are held against that frame's annotated boxes.
//!
//! - an object (any box but the overlay's `timestamp`) is found when a detection covers at
//!   least [`COVER`] of it, or it covers at least [`COVER`] of a detection (a detection on part
//!   of a large object counts: the tracker joins pieces);
//! - a detection on the overlay is one lying mostly ([`ON_OVERLAY`]) inside a `timestamp` box
//!   that finds no object (the overlay's boxes span whole lines of text, and an object reaching
//!   into one, a bag's corner under the clock, is a detection of the object);
//! - a false box is a detection that touches no annotated box at all;
//! - a found object's coverage is the share of its box inside the box spanning the detections
//!   that found it (the pieces the tracker joins into one crop): how much of the object a crop
//!   shows.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::ingest::{IngestOptions, Sampling};
use crate::judge::knowledge::Decision;
use crate::novelty::infer::{DetectorTuning, ScoredFrame};
use crate::review::{review_with, DetectorChoice, KnowledgeChoice, ReviewConfig, DEFAULT_STRETCH_S};
use crate::sink::{Sink, SinkError};
use crate::track::Track;

/// Share of a box another must cover for the two to match.
pub const COVER: f64 = 0.25;
/// Share of a detection inside an overlay box for it to be a detection on the overlay.
pub const ON_OVERLAY: f64 = 0.5;
/// The class VOC files of ROV frames give the burned-in overlay.
pub const OVERLAY_CLASS: &str = "timestamp";
/// The class Trash-ICRA19 gives the vehicle's own parts (its arm, its tray), in view at one
/// place of the picture for whole sequences: not what a survey documents.
pub const VEHICLE_CLASS: &str = "rov";

#[derive(Debug, thiserror::Error)]
pub enum VocError {
    #[error("{path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("{path}: not a VOC annotation: {reason}")]
    Xml { path: PathBuf, reason: String },
    #[error(transparent)]
    Review(#[from] crate::review::ReviewError),
}

/// One annotated box, in the image's pixels (x1, y1 exclusive).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VocBox {
    pub class: String,
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl VocBox {
    fn area(&self) -> f64 {
        (self.x1 - self.x0).max(0.0) * (self.y1 - self.y0).max(0.0)
    }

    fn intersection(&self, o: &VocBox) -> f64 {
        (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0) * (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0)
    }
}

/// One annotated frame.
#[derive(Clone, Debug)]
pub struct VocFrame {
    pub image: PathBuf,
    /// Its number in the sequence (`…_frame<n>`).
    pub number: u64,
    pub boxes: Vec<VocBox>,
}

/// Reads one VOC XML file: the image's file name and its boxes.
pub fn read_annotation(path: &Path) -> Result<(String, Vec<VocBox>), VocError> {
    let text = std::fs::read_to_string(path).map_err(|e| VocError::Read { path: path.to_owned(), reason: e.to_string() })?;
    let xml = |reason: String| VocError::Xml { path: path.to_owned(), reason };
    let doc = roxmltree::Document::parse(&text).map_err(|e| xml(e.to_string()))?;
    let root = doc.root_element();
    let child = |n: roxmltree::Node, tag: &str| {
        n.children().find(|c| c.has_tag_name(tag)).and_then(|c| c.text()).map(str::trim).map(str::to_string)
    };
    let filename = child(root, "filename").ok_or_else(|| xml("no <filename>".into()))?;
    let mut boxes = Vec::new();
    for o in root.children().filter(|c| c.has_tag_name("object")) {
        let class = child(o, "name").ok_or_else(|| xml("an <object> without <name>".into()))?;
        let b = o.children().find(|c| c.has_tag_name("bndbox")).ok_or_else(|| xml(format!("object {class} without <bndbox>")))?;
        let num = |tag: &str| -> Result<f64, VocError> {
            let v = child(b, tag).ok_or_else(|| xml(format!("object {class}: no <{tag}>")))?;
            v.parse::<f64>().map_err(|_| xml(format!("object {class}: <{tag}> '{v}' is not a number")))
        };
        // VOC's max corner is inclusive.
        boxes.push(VocBox { x0: num("xmin")?, y0: num("ymin")?, x1: num("xmax")? + 1.0, y1: num("ymax")? + 1.0, class });
    }
    Ok((filename, boxes))
}

/// The annotated sequences of a folder: VOC `.xml` files in it (or in `Annotations/`), their
/// images beside them or in `images/` (or `JPEGImages/`), grouped by the name before
/// `_frame` and ordered by frame number.
pub fn read_sequences(dir: &Path) -> Result<BTreeMap<String, Vec<VocFrame>>, VocError> {
    let read_dir = |d: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d).map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
        v.sort();
        v
    };
    let xml_dir = if dir.join("Annotations").is_dir() { dir.join("Annotations") } else { dir.to_owned() };
    let xmls: Vec<PathBuf> =
        read_dir(&xml_dir).into_iter().filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml"))).collect();
    if xmls.is_empty() {
        return Err(VocError::Read { path: dir.to_owned(), reason: "no VOC .xml annotations here (nor in Annotations/)".into() });
    }
    let mut seqs: BTreeMap<String, Vec<VocFrame>> = BTreeMap::new();
    for x in xmls {
        let (filename, boxes) = read_annotation(&x)?;
        let image =
            ["images", "JPEGImages", ""].iter().map(|sub| dir.join(sub).join(&filename)).find(|p| p.is_file()).ok_or_else(|| {
                VocError::Read {
                    path: x.clone(),
                    reason: format!("its image {filename} is neither beside it nor in images/ or JPEGImages/"),
                }
            })?;
        let stem = Path::new(&filename).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let (seq, number) = match stem.rsplit_once("_frame") {
            Some((s, n)) => (s.to_string(), n.parse().unwrap_or(0)),
            None => (stem.clone(), 0),
        };
        seqs.entry(seq).or_default().push(VocFrame { image, number, boxes });
    }
    for frames in seqs.values_mut() {
        frames.sort_by_key(|f| f.number);
    }
    Ok(seqs)
}

/// The figures of one sequence or of all.
#[derive(Clone, Debug, Default, Serialize)]
pub struct VocScores {
    pub sequences: usize,
    /// Sequences the review could not analyse (its error is in `errors`).
    pub sequences_failed: usize,
    /// Sequences the review warned about (its health warnings: footage the detector may not
    /// be fit for).
    pub sequences_warned: usize,
    pub frames: usize,
    /// Annotated objects (not the overlay) and those found.
    pub objects: usize,
    pub objects_found: usize,
    /// Frames with at least one detection on an overlay box, of the frames with an overlay.
    pub frames_with_overlay: usize,
    pub frames_with_overlay_detection: usize,
    /// Detections touching no annotated box.
    pub false_boxes: usize,
    /// Sum over found objects of their coverage (see the module's notes).
    pub coverage_sum: f64,
    /// Per class: (objects, found).
    pub by_class: BTreeMap<String, (usize, usize)>,
    pub errors: Vec<String>,
}

impl VocScores {
    pub fn recall(&self) -> f64 {
        self.objects_found as f64 / self.objects.max(1) as f64
    }
    /// Recall of the objects not of `class`, with their count and those found.
    pub fn recall_without(&self, class: &str) -> (f64, usize, usize) {
        let (n, found) = self.by_class.iter().filter(|(c, _)| c.as_str() != class).fold((0, 0), |(n, f), (_, &(a, b))| (n + a, f + b));
        (found as f64 / n.max(1) as f64, n, found)
    }
    pub fn overlay_detection_share(&self) -> f64 {
        self.frames_with_overlay_detection as f64 / self.frames_with_overlay.max(1) as f64
    }
    pub fn false_boxes_per_frame(&self) -> f64 {
        self.false_boxes as f64 / self.frames.max(1) as f64
    }
    /// Mean coverage of the found objects (0 when none was found).
    pub fn mean_coverage(&self) -> f64 {
        self.coverage_sum / self.objects_found.max(1) as f64
    }

    fn add(&mut self, o: &VocScores) {
        self.sequences += o.sequences;
        self.sequences_failed += o.sequences_failed;
        self.sequences_warned += o.sequences_warned;
        self.frames += o.frames;
        self.objects += o.objects;
        self.objects_found += o.objects_found;
        self.frames_with_overlay += o.frames_with_overlay;
        self.frames_with_overlay_detection += o.frames_with_overlay_detection;
        self.false_boxes += o.false_boxes;
        self.coverage_sum += o.coverage_sum;
        for (k, (n, f)) in &o.by_class {
            let e = self.by_class.entry(k.clone()).or_default();
            e.0 += n;
            e.1 += f;
        }
        self.errors.extend(o.errors.iter().cloned());
    }
}

/// The most detections on the overlay, as a share of its frames, an oracle run may make
/// ([`best_per_sequence`]): the bound for the review.
pub const ORACLE_OVERLAY_SHARE: f64 = 0.02;

/// Over all sequences, each sequence's scores from the run that found most of its objects
/// among the review's own (`runs[0]`) and those (the same sequences reviewed at other
/// thresholds) that made at most `false_per_frame` false boxes a frame and detections on the
/// overlay in at most [`ORACLE_OVERLAY_SHARE`] of its frames; of those that tie, the one with
/// fewer false boxes, then the first. What a threshold chosen per footage by someone who knew
/// the boxes would find without more false boxes: the ceiling of any rule choosing among
/// those thresholds.
pub fn best_per_sequence(runs: &[&BTreeMap<String, VocScores>], false_per_frame: f64) -> VocScores {
    let mut all = VocScores::default();
    let Some(first) = runs.first() else { return all };
    for (name, own) in *first {
        let allowed = runs[1..]
            .iter()
            .filter_map(|r| r.get(name))
            .filter(|s| s.false_boxes_per_frame() <= false_per_frame && s.overlay_detection_share() <= ORACLE_OVERLAY_SHARE);
        let key = |s: &VocScores| (s.objects_found, std::cmp::Reverse(s.false_boxes));
        let best = allowed.fold(own, |a, b| if key(b) > key(a) { b } else { a });
        all.add(best);
    }
    all
}

/// Scores one frame's detections against its annotation.
pub fn score_frame(truth: &[VocBox], detections: &[VocBox], s: &mut VocScores) {
    s.frames += 1;
    let (overlay, objects): (Vec<&VocBox>, Vec<&VocBox>) = truth.iter().partition(|b| b.class == OVERLAY_CLASS);
    let matches = |a: &VocBox, d: &VocBox| {
        let i = a.intersection(d);
        i >= COVER * a.area() || i >= COVER * d.area()
    };
    for o in &objects {
        let finders: Vec<&VocBox> = detections.iter().filter(|d| matches(o, d)).collect();
        if let Some(first) = finders.first() {
            let span = finders.iter().fold((*first).clone(), |a, d| VocBox {
                class: a.class,
                x0: a.x0.min(d.x0),
                y0: a.y0.min(d.y0),
                x1: a.x1.max(d.x1),
                y1: a.y1.max(d.y1),
            });
            s.coverage_sum += o.intersection(&span) / o.area().max(f64::MIN_POSITIVE);
        }
        let found = !finders.is_empty();
        s.objects += 1;
        s.objects_found += found as usize;
        let e = s.by_class.entry(o.class.clone()).or_default();
        e.0 += 1;
        e.1 += found as usize;
    }
    if !overlay.is_empty() {
        s.frames_with_overlay += 1;
        s.frames_with_overlay_detection += detections
            .iter()
            .any(|d| !objects.iter().any(|o| matches(o, d)) && overlay.iter().any(|o| o.intersection(d) >= ON_OVERLAY * d.area()))
            as usize;
    }
    s.false_boxes += detections.iter().filter(|d| truth.iter().all(|t| t.intersection(d) <= 0.0)).count();
}

/// Each analysed frame's boxes, by frame index.
#[derive(Default)]
struct Boxes(HashMap<u64, Vec<VocBox>>);

impl Sink for Boxes {
    fn frames(&mut self, _: &Path, scored: &[ScoredFrame]) -> Result<(), SinkError> {
        for s in scored {
            let boxes = s.boxes.iter().map(|b| VocBox {
                class: "detection".into(),
                x0: b.x0 as f64,
                y0: b.y0 as f64,
                x1: b.x1 as f64,
                y1: b.y1 as f64,
            });
            self.0.entry(s.index).or_default().extend(boxes);
        }
        Ok(())
    }
    fn object(&mut self, _: &Path, _: &Track, _: Option<&Decision>) -> Result<(), SinkError> {
        Ok(())
    }
}

/// Reviews every sequence of `dir` with `detector` changed as `tuning` says (the default: as
/// a review; work files under `work`), and scores it; returns the scores per sequence and over
/// all.
pub fn eval_voc(
    dir: &Path,
    detector: &DetectorChoice,
    tuning: DetectorTuning,
    work: &Path,
    quiet: bool,
) -> Result<(BTreeMap<String, VocScores>, VocScores), VocError> {
    let seqs = read_sequences(dir)?;
    let mut per = BTreeMap::new();
    let mut all = VocScores::default();
    for (name, frames) in &seqs {
        let out = work.join(name);
        std::fs::create_dir_all(&out).map_err(|e| VocError::Read { path: out.clone(), reason: e.to_string() })?;
        let list = out.join("frames.lst");
        let text: String = frames.iter().map(|f| format!("{}\n", f.image.display())).collect();
        std::fs::write(&list, text).map_err(|e| VocError::Read { path: list.clone(), reason: e.to_string() })?;
        let cfg = ReviewConfig {
            inputs: vec![list],
            out: out.clone(),
            ingest: IngestOptions { sampling: Sampling::All, ..IngestOptions::default() },
            quiet,
            detector: detector.clone(),
            knowledge: KnowledgeChoice::Off,
            stretch_s: DEFAULT_STRETCH_S,
            jobs: 1,
            tuning,
        };
        let mut boxes = Boxes::default();
        let summary = review_with(&cfg, &mut boxes)?;
        let mut s = VocScores { sequences: 1, ..VocScores::default() };
        if let Some(e) = summary.inputs.first().and_then(|i| i.error.clone()) {
            s.errors.push(format!("{name}: {e}"));
            s.sequences_failed += (summary.inputs[0].frames_analysed == 0) as usize;
        }
        s.sequences_warned += summary.inputs.iter().any(|i| i.health.as_ref().is_some_and(|h| !h.warnings.is_empty())) as usize;
        for (i, f) in frames.iter().enumerate() {
            score_frame(&f.boxes, boxes.0.get(&(i as u64)).map_or(&[][..], Vec::as_slice), &mut s);
        }
        all.add(&s);
        per.insert(name.clone(), s);
    }
    Ok((per, all))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(class: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> VocBox {
        VocBox { class: class.into(), x0, y0, x1, y1 }
    }

    /// The oracle takes each sequence's best run on its own within the budget: a sequence
    /// found best at a low threshold and another at a high one both count their best, a run
    /// over the false-box or overlay budget is passed over (the review's own stays allowed),
    /// and fewer false boxes break a tie.
    #[test]
    fn the_oracle_takes_each_sequences_best_run_within_the_budget() {
        let s = |found: usize, false_boxes: usize, on_overlay: usize| VocScores {
            sequences: 1,
            frames: 10,
            objects: 4,
            objects_found: found,
            false_boxes,
            frames_with_overlay: 10,
            frames_with_overlay_detection: on_overlay,
            ..VocScores::default()
        };
        let run = |a: VocScores, b: VocScores| BTreeMap::from([("a".to_string(), a), ("b".to_string(), b)]);
        // a: its own 1; 4 at 5 false boxes (over a budget of 0.3 a frame); 2 within it.
        // b: its own 3 with 2 false boxes; 3 with 1 (a tie, fewer false); 4 on the overlay.
        let owned = [run(s(1, 0, 0), s(3, 2, 0)), run(s(4, 5, 0), s(3, 1, 0)), run(s(2, 0, 0), s(4, 0, 1))];
        let runs: Vec<_> = owned.iter().collect();
        let best = best_per_sequence(&runs, 0.3);
        assert_eq!((best.sequences, best.objects, best.objects_found, best.false_boxes), (2, 8, 5, 1));
        // With no false-box budget to speak of, a takes its 4; b's 4 stays over the overlay's.
        assert_eq!(best_per_sequence(&runs, 1.0).objects_found, 7);
        assert_eq!(best_per_sequence(&[], 1.0).sequences, 0);
    }

    #[test]
    fn a_detection_on_part_of_an_object_finds_it_and_one_on_the_overlay_is_counted_apart() {
        let truth =
            vec![b("plastic", 100.0, 100.0, 180.0, 160.0), b("bio", 300.0, 50.0, 310.0, 60.0), b(OVERLAY_CLASS, 30.0, 20.0, 430.0, 50.0)];
        let mut s = VocScores::default();
        // A 20-pixel box on part of the bag (a quarter of the detection inside it at least), one
        // on the overlay's text, one on bare seabed.
        let dets = vec![b("d", 150.0, 140.0, 170.0, 160.0), b("d", 100.0, 25.0, 140.0, 45.0), b("d", 400.0, 300.0, 420.0, 320.0)];
        score_frame(&truth, &dets, &mut s);
        assert_eq!((s.objects, s.objects_found), (2, 1));
        assert_eq!(s.by_class["plastic"], (1, 1));
        assert_eq!(s.by_class["bio"], (1, 0));
        assert_eq!((s.frames_with_overlay, s.frames_with_overlay_detection), (1, 1));
        assert_eq!(s.false_boxes, 1);
        // A detection of the bag reaching into the overlay's box is the bag's.
        let mut t = VocScores::default();
        let reaching = [b("plastic", 100.0, 30.0, 180.0, 160.0), b(OVERLAY_CLASS, 30.0, 20.0, 430.0, 50.0)];
        score_frame(&reaching, &[b("d", 120.0, 30.0, 160.0, 45.0)], &mut t);
        assert_eq!((t.objects_found, t.frames_with_overlay_detection, t.false_boxes), (1, 0, 0));
        // Two pieces of it: coverage of the box spanning both.
        let mut u = VocScores::default();
        score_frame(&reaching, &[b("d", 100.0, 30.0, 140.0, 95.0), b("d", 140.0, 95.0, 180.0, 160.0)], &mut u);
        assert!((u.mean_coverage() - 1.0).abs() < 1e-12, "{}", u.mean_coverage());
        score_frame(&truth, &[], &mut s);
        assert_eq!(s.frames, 2);
        assert!((s.recall() - 0.25).abs() < 1e-12 && (s.overlay_detection_share() - 0.5).abs() < 1e-12);
        // Without the bio class: the bag, found once of twice.
        assert_eq!(s.recall_without("bio"), (0.5, 2, 1));
        assert_eq!(s.recall_without(VEHICLE_CLASS), (0.25, 4, 1));
    }

    #[test]
    fn voc_files_are_read_with_their_boxes_and_grouped_into_ordered_sequences() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("images")).unwrap();
        for (name, n) in [("objA_frame0000010", 10), ("objA_frame0000002", 2), ("objB_frame0000001", 1)] {
            image::RgbImage::new(8, 6).save(dir.path().join("images").join(format!("{name}.jpg"))).unwrap();
            let xml = format!(
                "<annotation><filename>{name}.jpg</filename><object><name>plastic</name><bndbox><xmin>1</xmin><ymin>2</ymin><xmax>{n}</xmax><ymax>5</ymax></bndbox></object></annotation>"
            );
            std::fs::write(dir.path().join(format!("{name}.xml")), xml).unwrap();
        }
        let seqs = read_sequences(dir.path()).unwrap();
        assert_eq!(seqs.keys().collect::<Vec<_>>(), ["objA", "objB"]);
        assert_eq!(seqs["objA"].iter().map(|f| f.number).collect::<Vec<_>>(), [2, 10]);
        assert_eq!(seqs["objA"][1].boxes, vec![b("plastic", 1.0, 2.0, 11.0, 6.0)], "VOC's max corner is inclusive");
        // A broken file is named.
        std::fs::write(dir.path().join("objC_frame0000001.xml"), "<annotation><object>").unwrap();
        let e = read_sequences(dir.path()).unwrap_err().to_string();
        assert!(e.contains("objC_frame0000001.xml"), "{e}");
    }
}
