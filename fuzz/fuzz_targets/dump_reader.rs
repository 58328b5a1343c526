//! Any byte string given to the dump reader yields a dump or a typed error, never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use stairsense_drivers::dump::DumpReader;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = DumpReader::from_bytes(Path::new("fuzz.mcap"), data.to_vec()) {
        let mut cur = r.cursor();
        while let Some(rec) = cur.next() {
            if rec.is_err() {
                break;
            }
        }
        let _ = r.truths();
    }
});
