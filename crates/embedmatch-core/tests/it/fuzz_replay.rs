//! The fuzzing corpora (`fuzz/corpus/TARGET`, grown and minimised by
//! `tools/fuzz.sh`) and every input that once crashed a target
//! (`fuzz/regressions/TARGET`) replayed through the fuzz targets' own bodies
//! (`fuzz/harness.rs`), so that a parser that regresses on any of them fails CI.

#[path = "../../../../fuzz/harness.rs"]
mod harness;

use std::path::Path;

type Target = fn(&[u8]);
/// The targets of this crate's parsers (the weights and stream targets are
/// replayed by the workspace's tests/it/fuzz_replay.rs).
const TARGETS: [(&str, Target); 4] = [
    ("tiff", harness::tiff),
    ("emf", harness::emf),
    ("region", harness::region),
    ("exif", harness::exif),
];

fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    v.sort();
    v
}

#[test]
fn fuzz_corpora_and_crash_inputs_replay_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut failures = Vec::new();
    for (name, target) in TARGETS {
        let corpus = files(&root.join("corpus").join(name));
        let crashes = files(&root.join("regressions").join(name));
        assert!(!corpus.is_empty(), "fuzz/corpus/{name} is empty");
        for file in corpus.iter().chain(&crashes) {
            let bytes = std::fs::read(file).unwrap();
            if std::panic::catch_unwind(|| target(&bytes)).is_err() {
                failures.push(file.display().to_string());
            }
        }
        println!(
            "{name}: {} corpus inputs, {} crash inputs",
            corpus.len(),
            crashes.len()
        );
    }
    assert!(failures.is_empty(), "inputs that panic: {failures:?}");
}
