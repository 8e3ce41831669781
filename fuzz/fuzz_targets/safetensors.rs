#![no_main]
//! Fuzz target `safetensors`: see harness.rs.

#[path = "../harness.rs"]
mod harness;
#[path = "../harness_models.rs"]
mod harness_models;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    harness::init();
    harness_models::safetensors(data);
});
