//! stairsense: algorithms.
pub mod polar;
