#![no_main]
//! Fuzz target `exif`: see harness.rs.

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    harness::init();
    harness::exif(data);
});
