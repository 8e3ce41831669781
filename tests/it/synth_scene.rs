//! `embedmatch synth scene` end to end: files, metadata, and clear refusals.

use std::process::Command;

fn embedmatch() -> Command {
    crate::cli::command(crate::cli::EMBEDMATCH)
}

#[test]
fn writes_both_seasons_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    let run = embedmatch()
        .args([
            "synth",
            "scene",
            "--size-m",
            "100",
            "--gsd",
            "0.5",
            "--seed",
            "3",
            "--preview-px",
            "64",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for name in ["summer", "autumn"] {
        let tif = out.join(format!("{name}.tif"));
        let mut dec = tiff::decoder::Decoder::new(std::fs::File::open(&tif).unwrap()).unwrap();
        assert_eq!(dec.dimensions().unwrap(), (200, 200), "{name}");
        let preview = image::open(out.join(format!("{name}_preview.png"))).unwrap();
        assert!(preview.width() <= 64 && preview.height() <= 64);
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(meta["crs"], "EPSG:32634");
    assert_eq!(meta["size_px"], serde_json::json!([200, 200]));
    assert_eq!(meta["spec"]["seed"], 3);
    let suns: Vec<f64> = meta["domains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["sun_azimuth_deg"].as_f64().unwrap())
        .collect();
    assert_eq!(suns.len(), 2);
    assert!(
        (suns[0] - suns[1]).abs() > 30.0,
        "the seasons have different suns: {suns:?}"
    );
}

fn refused(args: &[&str], needle: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let run = embedmatch()
        .args(["synth", "scene"])
        .args(args)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!run.status.success(), "{args:?} was accepted");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!out.join("summer.tif").exists() && !out.join("scene.json").exists());
}

#[test]
fn bad_arguments_are_refused_with_a_clear_error() {
    refused(
        &["--gsd", "0"],
        "ground sample distance must be a positive number",
    );
    refused(&["--size-m", "-5"], "width must be a positive number");
    refused(&["--size-m", "NaN"], "width must be a positive number");
    refused(&["--domains", "winter"], "unknown domain \"winter\"");
}

#[test]
fn an_output_path_that_is_a_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("f");
    std::fs::write(&file, b"x").unwrap();
    let run = embedmatch()
        .args(["synth", "scene", "--size-m", "50", "--out"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("is not a directory"));
}
