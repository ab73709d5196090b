//! The lab: evaluation and training tools on synthetic ground truth (`vip-lab`). It uses the
//! stages and the review; nothing in them uses it.
//!
//! [`detector_eval`] scores masks and boxes against synth's truth, [`objects_eval`] maps tracks
//! to truth objects, [`classifier_eval`] gathers crops of truth objects and scores the
//! classifier, [`episodes`] is the stop rule's training environment (the thesis's §3.1.4.1),
//! [`stop_rule_eval`] its Table 5.6, [`knowledge_eval`] replays dive series through one
//! class library, and [`voc_eval`] scores the review's boxes on real frames with VOC boxes.

pub mod classifier_eval;
pub mod detector_eval;
pub mod episodes;
pub mod knowledge_eval;
pub mod objects_eval;
pub mod stop_rule_eval;
pub mod voc_eval;
