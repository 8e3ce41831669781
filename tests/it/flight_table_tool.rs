//! `tools/flight-table.sh` flies every scene × flight seed × path, writes one
//! table whose rows are the flights' own summaries, reuses what an earlier run
//! finished, and refuses a path it does not know.

use std::path::Path;
use std::process::Command;

const TOOL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/flight-table.sh");

fn bin_dir() -> &'static Path {
    Path::new(crate::cli::EMBEDMATCH).parent().unwrap()
}

/// Runs the tool on one small scene (300 m, two 0.3 km flights per seed).
fn run(out: &Path, paths: &str) -> std::process::Output {
    Command::new("bash")
        .arg(TOOL)
        .arg(out)
        .env("BIN_DIR", bin_dir())
        .env("FLIGHT_SCENES", "5")
        .env("FLIGHT_SEEDS", "3")
        .env("FLIGHT_PATHS", paths)
        .env("FLIGHT_SIZE_M", "300")
        .env("FLIGHT_LENGTH_KM", "0.3")
        .output()
        .unwrap()
}

#[test]
#[cfg_attr(
    not(all(has_effnet_weights, has_python3)),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh) and python3"
)]
fn the_table_holds_every_flight_s_summary_and_a_rerun_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "smooth lawnmower");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let table = std::fs::read_to_string(dir.path().join("table.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), table);
    for path in ["smooth", "lawnmower"] {
        let summary: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.path().join(format!("flights/5-3-{path}/summary.json"))).unwrap(),
        )
        .unwrap();
        let max = summary["em_max_error_m"].as_f64().unwrap();
        let goal = if path == "smooth" { 3.0 } else { 5.0 };
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| 5 | 3 | {path} |")))
            .unwrap_or_else(|| panic!("no {path} row in\n{table}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cells[5], format!("{max:.1} m"), "{row}");
        assert_eq!(cells[10], if max <= goal { "yes" } else { "no" }, "{row}");
        assert_eq!(
            cells[7].split(' ').next().unwrap(),
            summary["accepted_fixes"].to_string(),
            "{row}"
        );
    }
    assert!(
        table.contains("Within the goal (3 m smooth, 5 m lawnmower): smooth "),
        "{table}"
    );
    // A second run flies nothing again.
    let again = run(dir.path(), "smooth lawnmower");
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(!stderr.contains("flight 1 of"), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("table.md")).unwrap(),
        table
    );
}

#[test]
fn an_unknown_path_is_refused_before_anything_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "smooth spiral");
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("unknown path 'spiral'"), "{stderr}");
    assert!(!dir.path().join("scenes").exists());
}
