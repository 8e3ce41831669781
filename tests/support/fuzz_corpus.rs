// Shared by the fuzz-corpus replay tests of embedmatch-core (the parsers' targets)
// and of the workspace (the weights and stream targets): each target's saved
// corpus (`fuzz/corpus/TARGET`, grown and minimised by `tools/fuzz.sh`) and every
// input that once crashed it (`fuzz/regressions/TARGET`) run through the target's
// own body, so that a parser that regresses on any of them fails CI.

use std::path::{Path, PathBuf};

/// A fuzz target's body (`fuzz/harness.rs`, `fuzz/harness_models.rs`).
pub type Target = fn(&[u8]);

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    v.sort();
    v
}

/// Replays every saved input of `targets` under `fuzz_dir`; panics naming the
/// inputs that make a target panic, or a target whose corpus is empty.
pub fn replay(fuzz_dir: &Path, targets: &[(&str, Target)]) {
    let mut failures = Vec::new();
    for &(name, target) in targets {
        let corpus = files(&fuzz_dir.join("corpus").join(name));
        let crashes = files(&fuzz_dir.join("regressions").join(name));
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
