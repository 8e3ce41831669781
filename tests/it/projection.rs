//! `embedmatch model learn-projection` and `embedmatch-prep --projection` through
//! the command line, with the weight-free colour-statistics embedder: two seasons
//! of one procedural scene give a projection, a field prepared through it records
//! its hash and holds vectors of its output size; wrong inputs get one line and a
//! non-zero exit.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::cli::{EMBEDMATCH, PREP};

fn run(exe: &str, args: &[&str]) -> Output {
    crate::cli::output(exe, args)
}

/// `embedmatch-prep RASTER --embedder test-colour --out OUT EXTRA…`.
fn prep_colour(raster: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![s(raster), "--embedder", "test-colour", "--out", s(out)];
    args.extend_from_slice(extra);
    run(PREP, &args)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).trim().to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Summer and autumn test-colour fields of a 160 m scene.
fn two_seasons(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let scene = dir.join("scene");
    let o = run(
        EMBEDMATCH,
        &[
            "synth",
            "scene",
            "--out",
            s(&scene),
            "--size-m",
            "160",
            "--seed",
            "3",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let fields: Vec<PathBuf> = ["summer", "autumn"]
        .iter()
        .map(|season| {
            let out = dir.join(season);
            let o = prep_colour(&scene.join(format!("{season}.tif")), &out, &["--json"]);
            assert!(o.status.success(), "{}", stderr(&o));
            out
        })
        .collect();
    (scene, fields[0].clone(), fields[1].clone())
}

fn inspect(field: &Path) -> serde_json::Value {
    let o = run(EMBEDMATCH, &["inspect", s(field), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_field_prepared_through_a_learned_projection_records_it() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, summer, autumn) = two_seasons(dir.path());
    let p = dir.path().join("season.json");
    let o = run(
        EMBEDMATCH,
        &[
            "model",
            "learn-projection",
            "--a",
            s(&summer),
            "--b",
            s(&autumn),
            "--dims",
            "4",
            "--out",
            s(&p),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(said.contains("→ 4 dims from 1369 place pairs"), "{said}");
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    let raw_dims = inspect(&summer)["grid"]["dims"].as_u64().unwrap();
    assert_eq!(file["dims_in"].as_u64(), Some(raw_dims));
    assert_eq!(
        file["matrix"].as_array().unwrap().len() as u64,
        4 * raw_dims
    );
    let sha = said
        .split("sha256 ")
        .nth(1)
        .and_then(|r| r.split(';').next())
        .unwrap()
        .to_string();
    assert_eq!(sha.len(), 64);

    let projected = dir.path().join("projected");
    let o = prep_colour(
        &scene.join("summer.tif"),
        &projected,
        &["--projection", s(&p), "--json"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let info = inspect(&projected);
    assert_eq!(info["grid"]["dims"].as_u64(), Some(4));
    let pre = info["embedder"]["preprocessing"].as_str().unwrap();
    assert!(pre.contains(&format!("projection sha256:{sha}")), "{pre}");
    let meta = std::fs::read_to_string(projected.join("prep.json")).unwrap();
    assert!(
        meta.contains("--projection"),
        "the reproducing command omits it"
    );
}

#[test]
fn wrong_inputs_to_learning_and_prep_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, summer, autumn) = two_seasons(dir.path());
    let learn = |a: &Path, b: &Path, extra: &[&str], out: &Path| {
        let mut args = vec![
            "model",
            "learn-projection",
            "--a",
            s(a),
            "--b",
            s(b),
            "--out",
            s(out),
        ];
        args.extend_from_slice(extra);
        run(EMBEDMATCH, &args)
    };
    let out = dir.path().join("p.json");
    let refused = |o: &Output, needle: &str| {
        assert!(!o.status.success());
        let e = stderr(o);
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(e.contains(needle), "{needle:?} not in {e}");
        assert!(!out.exists(), "output written despite: {e}");
    };
    refused(&learn(&dir.path().join("none"), &autumn, &[], &out), "none");
    refused(
        &learn(&summer, &autumn, &["--dims", "0"], &out),
        "output dimensions",
    );
    // A field on another lattice: a synthetic field of another size.
    let other = dir.path().join("other.emf");
    let o = run(
        EMBEDMATCH,
        &[
            "synth-field",
            "--out",
            s(&other),
            "--size-m",
            "100",
            "100",
            "--cell-m",
            "4",
            "--dims",
            "20",
            "--corr-m",
            "10",
            "--seed",
            "1",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    refused(&learn(&summer, &other, &[], &out), "different embedders");
    // The same embedder on another lattice (8 m cells).
    let coarse = dir.path().join("coarse");
    let o = prep_colour(
        &scene.join("autumn.tif"),
        &coarse,
        &["--stride-m", "8", "--json"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    refused(&learn(&summer, &coarse, &[], &out), "different lattices");

    // Prep refuses a damaged projection file and writes no field.
    std::fs::write(&out, b"{\"format\": \"embedmatch-projection\"").unwrap();
    let field = dir.path().join("projected");
    let o = prep_colour(
        &scene.join("summer.tif"),
        &field,
        &["--projection", s(&out)],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("not a projection file") && e.contains("p.json"),
        "{e}"
    );
    assert!(!field.join("region.json").exists());
}
