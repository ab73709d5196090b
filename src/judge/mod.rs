//! Deciding what an object is: features of its crops, a one-vs-rest SVM with Platt
//! probabilities, and (to come) the learned stop rule and the class library.

pub mod eval;
pub mod features;
pub mod svm;
