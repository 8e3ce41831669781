//! `embedmatch synth frame` end to end: a frame at a known pose over a scene
//! raster, and clear refusals that leave no file behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn embedmatch() -> Command {
    crate::cli::command(crate::cli::EMBEDMATCH)
}

/// A 200 m summer scene at 0.5 m/px.
fn scene(dir: &Path) -> PathBuf {
    let out = dir.join("scene");
    let run = embedmatch()
        .args([
            "synth",
            "scene",
            "--size-m",
            "200",
            "--gsd",
            "0.5",
            "--domains",
            "summer",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", stderr(&run));
    out.join("summer.tif")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A 128 px frame from 50 m unless `extra` sets the altitude.
fn frame(raster: &Path, out: &Path, extra: &[&str]) -> Output {
    let altitude = if extra.contains(&"--altitude") {
        &[][..]
    } else {
        &["--altitude", "50"][..]
    };
    embedmatch()
        .args(["synth", "frame", "--raster"])
        .arg(raster)
        .args(altitude)
        .args(["--frame-px", "128"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The camera position the command printed: "(x, y) EPSG:…".
fn printed_position(o: &Output) -> (f64, f64) {
    let text = String::from_utf8_lossy(&o.stdout);
    let inner = text.split('(').nth(1).unwrap().split(')').next().unwrap();
    let mut it = inner.split(',').map(|v| v.trim().parse::<f64>().unwrap());
    (it.next().unwrap(), it.next().unwrap())
}

fn mean_abs_diff(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    let s: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| u64::from(x.abs_diff(y)))
        .sum();
    s as f64 / a.as_raw().len() as f64
}

#[test]
fn a_turned_camera_sees_the_same_ground_turned() {
    let dir = tempfile::tempdir().unwrap();
    let raster = scene(dir.path());
    let north = dir.path().join("north.png");
    let run = frame(&raster, &north, &[]);
    assert!(run.status.success(), "{}", stderr(&run));
    let (x, y) = printed_position(&run);
    let south = dir.path().join("south.jpg");
    let run = frame(&raster, &south, &["--heading", "180"]);
    assert!(run.status.success(), "{}", stderr(&run));
    let shifted = dir.path().join("shifted.png");
    let at = |v: f64| format!("{v}");
    let run = frame(
        &raster,
        &shifted,
        &["--x", &at(x + 6.0), "--y", &at(y), "--heading", "180"],
    );
    assert!(run.status.success(), "{}", stderr(&run));

    let north = image::open(&north).unwrap().to_rgb8();
    assert_eq!(north.dimensions(), (128, 128));
    let turned = image::imageops::rotate180(&image::open(&south).unwrap().to_rgb8());
    let shifted = image::imageops::rotate180(&image::open(&shifted).unwrap().to_rgb8());
    let same = mean_abs_diff(&north, &turned);
    let other = mean_abs_diff(&north, &shifted);
    println!("heading 180° turned back: {same:.2} grey levels off; 6 m away: {other:.2}");
    // JPEG costs a few grey levels; 6 m of ground (10 % of the frame) many more.
    assert!(same < 4.0 && other > 2.0 * same, "{same} vs {other}");
}

#[test]
fn frames_off_the_raster_and_bad_options_are_refused_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let raster = scene(dir.path());
    let probe = dir.path().join("centre.png");
    let run = frame(&raster, &probe, &[]);
    assert!(run.status.success(), "{}", stderr(&run));
    let (x, y) = printed_position(&run);
    let edge = format!("{}", x + 100.0);
    let y = format!("{y}");
    let nan = "NaN".to_string();
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (
            vec!["--x", &edge, "--y", &y],
            "edge.png",
            "shows the raster in only",
        ),
        (vec!["--heading", &nan], "nan.png", "--heading"),
        (vec!["--altitude", "0"], "low.png", "--altitude"),
        (vec![], "frame.bmp", ".png or .jpg"),
    ];
    for (extra, name, needle) in cases {
        let out = dir.path().join(name);
        let run = frame(&raster, &out, &extra);
        let err = stderr(&run);
        assert!(!run.status.success(), "{extra:?} succeeded");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!out.exists(), "{name} written");
    }
    let missing = embedmatch()
        .args(["synth", "frame", "--raster", "/nonexistent.tif", "--out"])
        .arg(dir.path().join("m.png"))
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(
        stderr(&missing).contains("/nonexistent.tif"),
        "{}",
        stderr(&missing)
    );
}

#[test]
fn the_help_says_a_web_mercator_raster_takes_utm_x_and_y() {
    let o = embedmatch()
        .args(["synth", "frame", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let help = String::from_utf8_lossy(&o.stdout);
    let words: Vec<&str> = help.split_whitespace().collect();
    let text = words.join(" ");
    // The text of --x, up to the next option.
    let x = text
        .split("--x <X>")
        .nth(1)
        .and_then(|t| t.split("--y").next())
        .unwrap_or_default();
    assert!(
        x.contains("Web Mercator EPSG:3857") && x.contains("UTM zone of their centre"),
        "--x help: {x}"
    );
}
