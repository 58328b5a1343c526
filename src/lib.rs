//! stairsense: algorithms.
