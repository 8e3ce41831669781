//! `embedmatch fly`, `eval` and `figures` from the outside, on a small procedural
//! scene prepared with the dense embedder: the flight's files and numbers, the
//! evaluation table per method, the figures, and bad input refused with one line.

use crate::cli::embedmatch;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A 400 m two-season scene and its summer field, made once for all tests.
struct World {
    _dir: tempfile::TempDir,
    scene: PathBuf,
    field: PathBuf,
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("scene");
        let (ok, _, err) = embedmatch(&[
            "synth",
            "scene",
            "--out",
            &s(&scene),
            "--size-m",
            "400",
            "--seed",
            "3",
        ]);
        assert!(ok, "scene: {err}");
        let field = dir.path().join("field");
        let (ok, _, err) = crate::cli::run(
            crate::cli::PREP,
            &[&s(&scene.join("summer.tif")), "--out", &s(&field)],
        );
        assert!(ok, "prep: {err}");
        World {
            _dir: dir,
            scene,
            field,
        }
    })
}

impl World {
    /// `embedmatch COMMAND --field FIELD --drone-raster autumn.tif REST… --out OUT`.
    fn over_autumn(&self, command: &str, rest: &[&str], out: &Path) -> (bool, String, String) {
        let mut args = vec![
            command.to_string(),
            "--field".into(),
            s(&self.field),
            "--drone-raster".into(),
            s(&self.scene.join("autumn.tif")),
        ];
        args.extend(rest.iter().map(|a| a.to_string()));
        args.extend(["--out".to_string(), s(out)]);
        embedmatch(&args)
    }

    /// The summer map the field was prepared from.
    fn summer(&self) -> String {
        s(&self.scene.join("summer.tif"))
    }
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn a_flight_keeps_embed_match_error_below_odometry_drift() {
    let w = world();
    let out = tempfile::tempdir().unwrap();
    let flight = ["--length-km", "0.8", "--path", "smooth"];
    let (ok, stdout, err) = w.over_autumn("fly", &flight, out.path());
    assert!(ok, "{err}");
    println!("{stdout}");
    let summary = json(&out.path().join("summary.json"));
    for k in [
        "frames",
        "distance_m",
        "vo_max_error_m",
        "vo_final_error_m",
        "em_max_error_m",
        "em_final_error_m",
        "accepted_fixes",
    ] {
        assert!(summary.get(k).is_some(), "summary.json lacks {k}");
    }
    let f = |k: &str| summary[k].as_f64().unwrap();
    assert_eq!(f("frames"), 81.0);
    assert!((f("distance_m") - 800.0).abs() < 1.0, "{}", f("distance_m"));
    // Odometry alone drifts; Embed Match holds the error to a few metres.
    assert!(
        f("vo_max_error_m") > 5.0,
        "odometry max {}",
        f("vo_max_error_m")
    );
    assert!(
        f("em_max_error_m") < 0.5 * f("vo_max_error_m") && f("em_final_error_m") < 5.0,
        "Embed Match max {} final {} vs odometry max {}",
        f("em_max_error_m"),
        f("em_final_error_m"),
        f("vo_max_error_m")
    );
    assert!(f("accepted_fixes") >= 10.0);
    let csv = std::fs::read_to_string(out.path().join("flight.csv")).unwrap();
    assert_eq!(csv.lines().count(), 82, "header + one line per frame");
    for name in [
        "track.geojson",
        "truth.tum",
        "odometry.tum",
        "embedmatch.tum",
    ] {
        assert!(out.path().join(name).is_file(), "{name} missing");
    }
    let geo = json(&out.path().join("track.geojson"));
    assert_eq!(geo["type"], "FeatureCollection");
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn eval_reports_every_method_on_the_same_frames() {
    let w = world();
    let out = tempfile::tempdir().unwrap();
    let summer = w.summer();
    let eval = ["--frames", "10", "--export", "--map-raster", &summer];
    let (ok, stdout, err) = w.over_autumn("eval", &eval, out.path());
    assert!(ok, "{err}");
    println!("{stdout}");
    let doc = json(&out.path().join("eval.json"));
    let rows = doc["methods"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["embedmatch-paper", "embedmatch-adam", "embedmatch-search"]
    );
    for r in rows {
        assert_eq!(r["frames"], 10);
        assert_eq!(r["wrong_prior_frames"], 3);
        let within5 = r["within_5m"].as_f64().unwrap();
        assert!(within5 >= 0.5, "{}: {within5} within 5 m", r["method"]);
        assert!(r["within_1m"].as_f64().unwrap() <= r["within_2m"].as_f64().unwrap());
    }
    assert_eq!(doc["per_frame"].as_array().unwrap().len(), 3 * 13);
    // The baselines' input: the map and one rectified RGBA frame per case.
    let frames = json(&out.path().join("baseline_frames/eval_frames.json"));
    assert_eq!(frames["frames"].as_array().unwrap().len(), 13);
    let f0 = out
        .path()
        .join("baseline_frames")
        .join(frames["frames"][0]["file"].as_str().unwrap());
    let img = image::open(f0).unwrap();
    assert!(img.color().has_alpha() && img.width() > 100);
    assert!(out.path().join("table.md").is_file());
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn figures_render_from_a_field_and_a_flight() {
    let w = world();
    let out = tempfile::tempdir().unwrap();
    let fly = out.path().join("fly");
    let (ok, _, err) = w.over_autumn("fly", &["--length-km", "0.3"], &fly);
    assert!(ok, "{err}");
    let figs = out.path().join("figs");
    let (summer, flight) = (w.summer(), s(&fly));
    let figures = ["--map-raster", &summer, "--flight", &flight];
    let (ok, _, err) = w.over_autumn("figures", &figures, &figs);
    assert!(ok, "{err}");
    for name in [
        "fig3_pca_rgb.png",
        "fig4_mea_5x5.png",
        "fig4_mea_fine.png",
        "fig5_frames.png",
        "fig6_optimiser_path.png",
        "fig7_mea_per_iteration.png",
        "slam_error_log.png",
        "slam_error_linear.png",
    ] {
        let img = image::open(figs.join(name)).unwrap().to_rgb8();
        let (w, h) = img.dimensions();
        let drawn = img
            .pixels()
            .filter(|p| p.0.iter().any(|&c| c < 245))
            .count();
        assert!(w >= 600 && h >= 400, "{name}: {w}×{h}");
        assert!(
            drawn as f64 > 0.02 * (w * h) as f64,
            "{name}: {drawn} pixels drawn"
        );
    }
}

fn assert_refused(args: &[&str], needle: &str) {
    let (ok, _, err) = embedmatch(args);
    assert!(!ok, "{args:?} succeeded");
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "{args:?}: not one line: {line}");
    assert!(line.contains(needle), "{args:?}: {line:?} lacks {needle:?}");
}

/// `CMD --field F --drone-raster R --out O extra…` fails with one line naming `needle`.
fn assert_run_refused([cmd, field, raster, out]: [&str; 4], extra: &[&str], needle: &str) {
    let mut args = vec![
        cmd,
        "--field",
        field,
        "--drone-raster",
        raster,
        "--out",
        out,
    ];
    args.extend(extra);
    assert_refused(&args, needle);
}

#[test]
fn nonsense_flights_and_evaluations_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = s(&tmp.path().join("o"));
    let missing = s(&tmp.path().join("nowhere"));
    let refused = |cmd: &str, field: &str, raster: &str, extra: &[&str], needle: &str| {
        assert_run_refused([cmd, field, raster, &out], extra, needle)
    };
    refused("fly", "", "x.tif", &[], "--field");
    refused(
        "fly",
        &missing,
        "x.tif",
        &["--length-km", "0.005"],
        "fewer than two",
    );
    refused("fly", &missing, "x.tif", &["--spacing-m", "-3"], "spacing");
    refused("fly", &missing, "x.tif", &[], "nowhere");
    refused(
        "fly",
        &missing,
        "x.tif",
        &["--length-km", "1e6"],
        "more than 200000",
    );
    refused(
        "eval",
        &missing,
        "x.tif",
        &["--frames", "1000000000"],
        "--frames must be 1–100000",
    );
    refused("eval", &missing, "x.tif", &["--frames", "0"], "--frames");
    refused("eval", &missing, "x.tif", &["--export"], "--map-raster");
    refused(
        "figures",
        &missing,
        "x.tif",
        &["--flight", &missing],
        "flight.csv",
    );
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn nonsense_flights_and_evaluations_over_a_real_field_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = s(&tmp.path().join("o"));
    let missing = s(&tmp.path().join("nowhere"));
    let w = world();
    let (f, d) = (s(&w.field), s(&w.scene.join("autumn.tif")));
    let refused = |field: &str, raster: &str, cmd: &str, extra: &[&str], needle: &str| {
        assert_run_refused([cmd, field, raster, &out], extra, needle)
    };
    refused(&f, &d, "fly", &["--altitude", "2000"], "lower --altitude");
    refused(&f, &missing, "fly", &[], "nowhere");
    refused(&f, &d, "eval", &["--altitude", "0"], "--altitude");
}

/// A nadir frame rendered from the autumn map at `truth` with `heading`, written
/// as PNG; returns its path and the frame's CRS position.
fn autumn_frame(dir: &Path, name: &str, truth: (f64, f64), heading: f64) -> PathBuf {
    use embedmatch_core::camera::{Intrinsics, Pose};
    use embedmatch_core::geo::{Mosaic, OpenOptions};
    use embedmatch_sim::flight::FrameRenderer;
    let w = world();
    let mosaic =
        Mosaic::open(&[w.scene.join("autumn.tif")], &OpenOptions::default(), None).unwrap();
    let renderer = FrameRenderer::new(mosaic, Intrinsics::from_hfov(512, 512, 35.489).unwrap());
    let pose = Pose::nadir(
        embedmatch_core::geom::Point::new(truth.0, truth.1),
        100.0,
        heading,
    );
    let frame = renderer.render(pose).unwrap();
    let path = dir.join(name);
    frame.rgb.save(&path).unwrap();
    path
}

/// The scene's centre (EPSG:32634): `synth scene` puts its top-left corner at
/// (430000, 5551000) and the scene is 400 m wide.
const CENTRE: (f64, f64) = (430_200.0, 5_550_800.0);

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn the_stream_answers_each_line_and_survives_a_bad_one() {
    let w = world();
    let dir = tempfile::tempdir().unwrap();
    let frame = autumn_frame(dir.path(), "f.png", CENTRE, 30.0);
    let good = serde_json::json!({
        "id": 1, "frame": s(&frame), "prior": {"x": CENTRE.0 + 12.0, "y": CENTRE.1 - 9.0},
        "altitude_m": 100.0, "hfov_deg": 35.489, "heading_deg": 30.0,
    });
    let input = format!(
        "{good}\n{{\"id\": 2, \"frame\": \"{}\"}}\nnot json\n{good}\n",
        s(&dir.path().join("missing.png"))
    );
    let mut child = crate::cli::command(crate::cli::EMBEDMATCH)
        .args(["align", "--stream", "--field", &s(&w.field)])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{lines:?}");
    for k in [0, 3] {
        let (x, y) = (
            lines[k]["x"].as_f64().unwrap(),
            lines[k]["y"].as_f64().unwrap(),
        );
        let err = ((x - CENTRE.0).powi(2) + (y - CENTRE.1).powi(2)).sqrt();
        assert!(err < 3.0, "line {k}: fix {err:.2} m from the truth");
    }
    assert!(
        lines[1]["error"].as_str().unwrap().contains("missing.png"),
        "{}",
        lines[1]
    );
    assert!(lines[2].get("error").is_some(), "{}", lines[2]);
}

/// Heading refinement recovers a compass error. (Scale refinement is not
/// asserted: with the dense embedder the MEA peak barely changes within ±10 %
/// of altitude — told 80/88/95/100 m for a 100 m frame scored 0.766/0.784/0.784/
/// 0.779 — so altitude is not identifiable from it.)
#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn heading_refinement_recovers_a_known_compass_error() {
    let w = world();
    let dir = tempfile::tempdir().unwrap();
    // Truth: heading 40°; told 46°.
    let frame = autumn_frame(dir.path(), "f.png", CENTRE, 40.0);
    let base = |refine: &[&str]| {
        let (px, py) = ((CENTRE.0 - 8.0).to_string(), (CENTRE.1 + 10.0).to_string());
        let mut a: Vec<&str> = vec![
            "align",
            "--json",
            "--field",
            "",
            "--frame",
            "",
            "--prior-x",
            &px,
            "--prior-y",
            &py,
            "--altitude",
            "100",
            "--hfov",
            "35.489",
            "--heading",
            "46",
        ];
        let (field, f) = (s(&w.field), s(&frame));
        a[3] = &field;
        a[5] = &f;
        a.extend_from_slice(refine);
        let (ok, out, err) = embedmatch(&a);
        assert!(ok, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let plain = base(&[]);
    let refined = base(&["--refine-heading", "10"]);
    let heading = refined["heading_deg"].as_f64().unwrap();
    let score = |v: &serde_json::Value| v["score"].as_f64().unwrap();
    println!(
        "told 46°, truth 40°: refined heading {heading:.2}°, score {:.4} → {:.4}",
        score(&plain),
        score(&refined)
    );
    assert!((heading - 40.0).abs() < 2.5, "heading {heading}");
    assert!(score(&refined) > score(&plain));
    assert!(plain.get("heading_deg").is_none_or(|v| v.is_null()));
}

/// `--from-exif`: the prior, altitude and attitude come from the photo's DJI XMP
/// tags (the position 15 m off the truth, as a GNSS fix under interference).
#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn from_exif_takes_the_prior_and_pose_from_the_photo() {
    let w = world();
    let dir = tempfile::tempdir().unwrap();
    let png = autumn_frame(dir.path(), "f.png", CENTRE, 30.0);
    let mut jpeg = Vec::new();
    image::open(&png)
        .unwrap()
        .to_rgb8()
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let crs = embedmatch_core::geo::Crs::from_epsg(32634).unwrap();
    let ll = crs.xy_to_wgs84(CENTRE.0 + 9.0, CENTRE.1 - 12.0).unwrap();
    let xmp = format!(
        r#"<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF><rdf:Description
        drone-dji:GpsLatitude="{:.8}" drone-dji:GpsLongitude="{:.8}"
        drone-dji:RelativeAltitude="+100.00" drone-dji:GimbalYawDegree="+30.0"
        drone-dji:GimbalPitchDegree="-90.0" drone-dji:GimbalRollDegree="+0.0">
        </rdf:Description></rdf:RDF></x:xmpmeta>"#,
        ll.lat, ll.lon
    );
    let mut payload = b"http://ns.adobe.com/xap/1.0/\0".to_vec();
    payload.extend_from_slice(xmp.as_bytes());
    let len = (payload.len() + 2) as u16;
    let mut photo = jpeg[..2].to_vec();
    photo.extend_from_slice(&[0xFF, 0xE1]);
    photo.extend_from_slice(&len.to_be_bytes());
    photo.extend_from_slice(&payload);
    photo.extend_from_slice(&jpeg[2..]);
    let path = dir.path().join("dji.jpg");
    std::fs::write(&path, &photo).unwrap();
    let (ok, out, err) = embedmatch(&[
        "align",
        "--json",
        "--field",
        &s(&w.field),
        "--frame",
        &s(&path),
        "--from-exif",
        "--hfov",
        "35.489",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (x, y) = (v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap());
    let e = ((x - CENTRE.0).powi(2) + (y - CENTRE.1).powi(2)).sqrt();
    println!("from EXIF: prior 15 m off, fix {e:.2} m from the truth");
    assert!(e < 3.0, "fix {e:.2} m from the truth");
    // Without the EXIF the same command lacks a prior.
    let (ok, _, err) = embedmatch(&[
        "align",
        "--field",
        &s(&w.field),
        "--frame",
        &s(&path),
        "--hfov",
        "35.489",
        "--altitude",
        "100",
    ]);
    assert!(!ok && err.contains("prior"), "{err}");
}

/// Writes an acceptance rule file for the test world's field (effnet-lite0, its
/// prep default window) with these align bars.
fn rule_file(dir: &Path, name: &str, window_m: f64, align: serde_json::Value) -> String {
    let path = dir.join(name);
    let doc = serde_json::json!({
        "format": "embedmatch-accept-rule",
        "version": 1,
        "embedder": "effnet-lite0",
        "window_m": window_m,
        "align": align,
    });
    std::fs::write(&path, doc.to_string()).unwrap();
    s(&path)
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn an_accept_rule_file_decides_what_eval_and_fly_accept() {
    let w = world();
    let tmp = tempfile::tempdir().unwrap();
    let autumn = s(&w.scene.join("autumn.tif"));
    let field = s(&w.field);
    let eval = |out: &Path, rule: Option<&str>| -> serde_json::Value {
        let o = s(out);
        let mut args = vec![
            "eval",
            "--field",
            &field,
            "--drone-raster",
            &autumn,
            "--frames",
            "10",
            "--methods",
            "search",
            "--out",
            &o,
        ];
        if let Some(r) = rule {
            args.extend(["--accept-rule", r]);
        }
        let (ok, _, err) = embedmatch(&args);
        assert!(ok, "{err}");
        json(&out.join("eval.json"))
    };
    let built_in = eval(&tmp.path().join("built-in"), None);
    let window_m = built_in["window_m"].as_f64().unwrap();
    assert!(built_in["accept_rule_file"].is_null());

    // No bars: every fix whose surface allows acceptance is accepted.
    let open = rule_file(tmp.path(), "open.json", window_m, serde_json::json!({}));
    let doc = eval(&tmp.path().join("open"), Some(&open));
    assert_eq!(doc["accept_rule_file"], open.as_str());
    let records = doc["per_frame"].as_array().unwrap();
    assert_eq!(records.len(), 13);
    for r in records {
        let eligible = r["detail"]["eligible"].as_bool().unwrap_or(false);
        assert_eq!(r["accepted"].as_bool().unwrap(), eligible, "{r}");
    }
    let accepted = |d: &serde_json::Value| {
        d["per_frame"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["accepted"].as_bool().unwrap())
            .count()
    };
    assert!(accepted(&doc) >= accepted(&built_in));
    assert!(accepted(&doc) > 0);

    // A bar no fix can clear: nothing is accepted, and a flight gets no fix, so
    // its estimate is the odometry's.
    let never = rule_file(
        tmp.path(),
        "never.json",
        window_m,
        serde_json::json!({"min_peak": 1.0}),
    );
    let doc = eval(&tmp.path().join("never"), Some(&never));
    assert_eq!(accepted(&doc), 0);
    assert_eq!(doc["accept_rule"]["min_peak"], 1.0);
    let out = tmp.path().join("fly");
    let (ok, _, err) = embedmatch(&[
        "fly",
        "--field",
        &field,
        "--drone-raster",
        &autumn,
        "--length-km",
        "0.3",
        "--path",
        "smooth",
        "--accept-rule",
        &never,
        // Temporal evidence accepts fixes the frame's rule refuses (that is what
        // it is for): the frame's rule alone decides only without it.
        "--single-frame",
        "--out",
        &s(&out),
    ]);
    assert!(ok, "{err}");
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["accepted_fixes"], 0);
    assert_eq!(summary["em_max_error_m"], summary["vo_max_error_m"]);

    // A rule measured on another window is refused before anything runs.
    let other = rule_file(
        tmp.path(),
        "other.json",
        2.0 * window_m,
        serde_json::json!({}),
    );
    for cmd in ["eval", "fly"] {
        assert_refused(
            &[
                cmd,
                "--field",
                &field,
                "--drone-raster",
                &autumn,
                "--accept-rule",
                &other,
                "--out",
                &s(&tmp.path().join(format!("refused-{cmd}"))),
            ],
            "but the field is effnet-lite0",
        );
    }
}
