//! IPC benchmark (being written).
fn main() {}
