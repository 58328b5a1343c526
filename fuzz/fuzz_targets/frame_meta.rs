//! The CDR decoders of the dump's messages accept or reject any bytes without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use stairsense_drivers::dump::schema;
use stairsense_drivers::StreamId;

fuzz_target!(|data: &[u8]| {
    let _ = schema::decode_frame_meta(StreamId::PolLeft, data);
    let _ = schema::decode_image(data);
    let _ = schema::decode_camera_info(data);
});
