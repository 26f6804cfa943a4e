//! The Pushback lab: everything that measures, compares and shows trained policies, built on the
//! training server ([`pushback_learner`]) but never imported by it. Evaluation (`eval`), the
//! paper's imitation learning (`distill`), Table 1 and learning curves (`report`), pictures
//! (`render`), the walking engine's measurements (`walk_probe`) and the benchmarks (`bench`).

pub mod bench;
pub mod distill;
pub mod eval;
pub mod experiment;
pub mod render;
pub mod report;
pub mod walk_probe;

#[cfg(test)]
mod walk_tests;
