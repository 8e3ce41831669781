//! The field commands end to end: `synth-field` killed with SIGKILL mid-write and
//! rerun produces the same data as an uninterrupted run (file and region),
//! argument errors are one line, and `bench-synth --field` runs on a file and on a
//! region of the same field with the same outcome.

use crate::field_common::data_section;
use embedmatch_core::field::{partial_path, EmfInfo, MANIFEST_NAME};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const EXE: &str = crate::cli::EMBEDMATCH;
/// 256 m × 400 m at 4 m: 65 cols × 101 rows, 7 row blocks of 16.
const FIELD_ARGS: [&str; 13] = [
    "--size-m", "256", "400", "--cell-m", "4", "--dims", "24", "--corr-m", "8", "--seed", "5",
    "--dtype", "int8",
];
const TRIALS: usize = 3;

fn synth_field(out: &Path, extra: &[&str]) -> Output {
    Command::new(EXE)
        .arg("synth-field")
        .arg("--out")
        .arg(out)
        .args(FIELD_ARGS)
        .args(extra)
        .output()
        .unwrap()
}

/// Starts `synth-field` slowed down, kills it with SIGKILL once `ready()` holds.
fn kill_when(out: &Path, extra: &[&str], ready: impl Fn() -> bool) {
    let mut cmd = Command::new(EXE);
    cmd.arg("synth-field")
        .arg("--out")
        .arg(out)
        .args(FIELD_ARGS)
        .args(extra)
        .args(["--row-delay-ms", "15"]);
    crate::cli::kill_when(cmd, "synth-field", ready);
}

fn blocks_done(path: &Path) -> usize {
    EmfInfo::read(path).map(|i| i.blocks_done()).unwrap_or(0)
}

#[test]
fn synth_field_killed_and_rerun_writes_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("reference.emf");
    assert!(synth_field(&reference, &[]).status.success());
    let ref_data = data_section(&reference);
    let blocks = EmfInfo::read(&reference).unwrap().done.len();
    let mut rng = rand::rngs::StdRng::seed_from_u64(8);
    for trial in 0..TRIALS {
        let out = dir.path().join(format!("t{trial}.emf"));
        let partial = partial_path(&out);
        let kill_at = rng.random_range(1..blocks - 1);
        kill_when(&out, &[], || blocks_done(&partial) >= kill_at);
        assert!(!out.exists() && partial.exists(), "trial {trial}");
        let rerun = synth_field(&out, &[]);
        assert!(
            rerun.status.success(),
            "{}",
            String::from_utf8_lossy(&rerun.stderr)
        );
        assert!(
            String::from_utf8_lossy(&rerun.stderr).contains("resuming"),
            "trial {trial}"
        );
        assert!(
            data_section(&out) == ref_data,
            "trial {trial}: data differs from the uninterrupted run"
        );
        assert_eq!(
            EmfInfo::read(&out).unwrap().block_crc,
            EmfInfo::read(&reference).unwrap().block_crc
        );
    }
    // Rerunning a finished output is a no-op; other parameters are refused.
    let again = synth_field(&reference, &[]);
    assert!(
        again.status.success()
            && String::from_utf8_lossy(&again.stdout).contains("already complete")
    );
    let other = Command::new(EXE)
        .args(["synth-field", "--out"])
        .arg(&reference)
        .args([
            "--size-m", "256", "400", "--cell-m", "4", "--dims", "24", "--corr-m", "8", "--seed",
            "6",
        ])
        .args(["--dtype", "int8"])
        .output()
        .unwrap();
    assert!(!other.status.success());
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(
        err.contains("embedder.preprocessing") && err.trim_end().lines().count() == 1,
        "{err}"
    );
}

fn tile_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "emf"));
    v.sort();
    v
}

#[test]
fn a_region_write_killed_between_tiles_resumes_to_the_same_region() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("reference");
    let tile = ["--tile-m", "120"];
    assert!(synth_field(&reference, &tile).status.success());
    let out = dir.path().join("killed");
    // Kill once two tiles are finished and a third is under way.
    kill_when(&out, &tile, || {
        tile_files(&out).len() >= 2 && std::fs::read_dir(&out).is_ok_and(|rd| rd.count() > 2)
    });
    assert!(
        !out.join(MANIFEST_NAME).exists(),
        "no manifest before every tile is in"
    );
    let rerun = synth_field(&out, &tile);
    assert!(
        rerun.status.success(),
        "{}",
        String::from_utf8_lossy(&rerun.stderr)
    );
    let (a, b) = (tile_files(&reference), tile_files(&out));
    assert_eq!(a.len(), b.len());
    assert!(a.len() >= 4);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.file_name(), y.file_name());
        assert!(data_section(x) == data_section(y), "{}", y.display());
    }
    assert_eq!(
        std::fs::read_to_string(reference.join(MANIFEST_NAME)).unwrap(),
        std::fs::read_to_string(out.join(MANIFEST_NAME)).unwrap()
    );
}

#[test]
fn bad_arguments_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.emf");
    for (args, expect) in [
        (vec!["--size-m", "256", "-3"], "--size-m must be a positive"),
        (vec!["--size-m", "2", "2"], "at least 2×2 cells"),
        (
            vec!["--size-m", "256", "256", "--tile-m", "5"],
            "less than two cells",
        ),
        (
            vec!["--size-m", "256", "256", "--dtype", "f64"],
            "unknown storage dtype",
        ),
    ] {
        let o = Command::new(EXE)
            .args(["synth-field", "--out"])
            .arg(&out)
            .args([
                "--cell-m", "4", "--dims", "8", "--corr-m", "8", "--seed", "1",
            ])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}");
        assert!(err.contains(expect), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            !out.exists() && !partial_path(&out).exists(),
            "{args:?} left output behind"
        );
    }
}

#[test]
fn bench_synth_runs_on_a_field_file_and_on_its_region_alike() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f.emf");
    let region = dir.path().join("r");
    let args = [
        "--size-m", "256", "256", "--cell-m", "4", "--dims", "64", "--corr-m", "8", "--seed", "2",
    ];
    for (out, extra) in [(&file, &[][..]), (&region, &["--tile-m", "100"][..])] {
        let o = Command::new(EXE)
            .args(["synth-field", "--out"])
            .arg(out)
            .args(args)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let run = |field: &Path| -> serde_json::Value {
        let o = Command::new(EXE)
            .args([
                "bench-synth",
                "--trials",
                "12",
                "--method",
                "search",
                "--json",
                "--field",
            ])
            .arg(field)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (a, b) = (run(&file), run(&region));
    assert_eq!(a["dims"], 64);
    let m = &a["methods"][0];
    assert!(m["success_rate_2m"].as_f64().unwrap() >= 0.9, "{m}");
    for key in [
        "success_rate_0_5m",
        "median_error_m",
        "p95_error_m",
        "mean_evaluations",
        "accepted",
    ] {
        assert_eq!(a["methods"][0][key], b["methods"][0][key], "{key}");
    }
    let missing = Command::new(EXE)
        .args(["bench-synth", "--field"])
        .arg(dir.path().join("none.emf"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        !missing.status.success()
            && err.contains("none.emf")
            && err.trim_end().lines().count() == 1,
        "{err}"
    );
}
