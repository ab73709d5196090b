//! Deciding what an object is: features of its crops, a one-vs-rest SVM with Platt
//! probabilities, the learned stop rule that says when enough crops were seen to call the
//! object known or new and the class library.

pub mod features;
pub mod knowledge;
pub mod stop_rule;
pub mod svm;
