//! stairsense: algorithms.
pub mod polar;
pub mod inspect;
pub mod viz;
pub mod replay_report;
pub mod config;
