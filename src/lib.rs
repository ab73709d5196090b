//! vip-review: reviews recorded ROV pipeline-inspection video for marine biologists.
//!
//! The modules follow the data flow: [`ingest`] (video or stills → frames) → novelty detection →
//! tracking → classification and stop rule → [`report`] (HTML, exports; the database in
//! [`store`]), with positions from [`nav`]. [`synth`] renders inspection footage with
//! exact ground truth, for samples, tests and training data. [`review`] wires the stages.

pub mod alloc;
pub mod encode;
pub mod files;
pub mod ingest;
pub mod judge;
pub mod lab;
pub mod nav;
pub mod novelty;
pub mod progress;
pub mod report;
pub mod review;
pub mod rng;
pub mod sink;
pub mod store;
pub mod synth;
pub mod timefmt;
pub mod track;
pub mod worker;
