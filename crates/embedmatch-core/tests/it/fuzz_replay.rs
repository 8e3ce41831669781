//! The fuzzing corpora and crash inputs of this crate's parsers (TIFF, `.emf`,
//! `region.json`, EXIF/XMP) replayed through the fuzz targets' own bodies
//! (`fuzz/harness.rs`); the weights and stream targets are replayed by the
//! workspace's tests/it/fuzz_replay.rs.

#[path = "../../../../tests/support/fuzz_corpus.rs"]
mod fuzz_corpus;
#[path = "../../../../fuzz/harness.rs"]
mod harness;

use fuzz_corpus::Target;

const TARGETS: [(&str, Target); 4] = [
    ("tiff", harness::tiff),
    ("emf", harness::emf),
    ("region", harness::region),
    ("exif", harness::exif),
];

#[test]
fn fuzz_corpora_and_crash_inputs_replay_without_a_panic() {
    let fuzz = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    fuzz_corpus::replay(&fuzz, &TARGETS);
}
