//! `tools/calibrate_rule.py --write-rule` writes a rule file that `--accept-rule`
//! reads, with the threshold the table marks; runs from different fields are
//! refused and leave no file.

use embedmatch_online::rule_file::LoadedRuleFile;
use serde_json::json;
use std::path::Path;
use std::process::Command;

const TOOL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/calibrate_rule.py");

fn record(votes: f64, error_m: f64, wrong_prior: bool) -> serde_json::Value {
    json!({
        "method": "embedmatch-search",
        "error_m": error_m,
        "wrong_prior": wrong_prior,
        "accepted": false,
        "detail": {"margin": 0.05, "z": 3.0, "votes": votes, "eligible": true, "score": 0.7},
    })
}

/// An eval run: 20 correct priors with votes 0.5 fixed within 1 m, 5 with votes
/// 0.3 fixed 3 m off, 5 wrong priors with votes 0.25.
fn write_run(path: &Path, window_m: f64) {
    let mut frames: Vec<_> = (0..20).map(|_| record(0.5, 0.5, false)).collect();
    frames.extend((0..5).map(|_| record(0.3, 3.0, false)));
    frames.extend((0..5).map(|_| record(0.25, 40.0, true)));
    let doc = json!({"embedder": "effnet-lite0", "window_m": window_m, "per_frame": frames});
    std::fs::write(path, doc.to_string()).unwrap();
}

#[test]
#[cfg_attr(not(has_python3), ignore = "needs python3")]
fn the_written_rule_is_the_marked_threshold_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    write_run(&a, 8.0);
    write_run(&b, 16.0);
    let rule = dir.path().join("rule.json");
    let out = Command::new("python3")
        .arg(TOOL)
        .arg(&a)
        .arg("--write-rule")
        .arg(&rule)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let loaded = LoadedRuleFile::read(&rule).unwrap();
    assert_eq!(loaded.file.embedder, "effnet-lite0");
    assert_eq!(loaded.file.window_m, 8.0);
    // 0.30 still lets the 3 m fixes in (80 % within 2 m); 0.32 is the first
    // threshold of the sweep that keeps only the good ones.
    let r = loaded.align_rule().unwrap();
    assert_eq!(r.min_votes, Some(0.32));
    assert_eq!(r.min_peak, None);

    let mixed = dir.path().join("mixed.json");
    let out = Command::new("python3")
        .arg(TOOL)
        .arg(&a)
        .arg(&b)
        .arg("--write-rule")
        .arg(&mixed)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("different fields"), "{err}");
    assert!(!mixed.exists() && !dir.path().join("mixed.json.partial").exists());
}
