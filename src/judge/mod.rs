//! Deciding what an object is: features of its crops, a one-vs-rest SVM with Platt
//! probabilities, the learned stop rule that says when enough crops were seen to call the
//! object known or new, its training environment, and the class library.

pub mod env;
pub mod eval;
pub mod features;
pub mod knowledge;
pub mod knowledge_eval;
pub mod stop_eval;
pub mod stop_rule;
pub mod svm;
