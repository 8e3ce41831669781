//! The fuzzing corpora and crash inputs of the weights and stream parsers
//! (pickle, wheel, safetensors, stream requests) replayed through the fuzz
//! targets' own bodies (`fuzz/harness_models.rs`); the core parsers' targets are
//! replayed by crates/embedmatch-core/tests/it/fuzz_replay.rs.

#[path = "../support/fuzz_corpus.rs"]
mod fuzz_corpus;
#[path = "../../fuzz/harness.rs"]
mod harness;
#[path = "../../fuzz/harness_models.rs"]
mod harness_models;

use fuzz_corpus::Target;

const TARGETS: [(&str, Target); 4] = [
    ("pickle", harness_models::pickle),
    ("wheel", harness_models::wheel),
    ("safetensors", harness_models::safetensors),
    ("stream", harness_models::stream),
];

#[test]
fn fuzz_corpora_and_crash_inputs_replay_without_a_panic() {
    let fuzz = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    fuzz_corpus::replay(&fuzz, &TARGETS);
}
