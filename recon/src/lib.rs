//! Issue 8: a metric surface of the staircase from polarization normals.
//!
//! Pure algorithms on preallocated planes (no I/O, no per-frame allocation in
//! steady state): stereo depth from the two polarization cameras, the azimuth
//! ambiguity resolved against stereo (eq. 19) and TOF (eq. 20), and the
//! corrected gradient field integrated to a surface. The daemon wires it in
//! `stairsense::recon`.
pub mod stereo;
