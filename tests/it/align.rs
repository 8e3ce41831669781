//! `embedmatch align` from the outside: bad input gets one clear line and a
//! non-zero exit; with the dense embedder's weights, a frame gives the documented
//! JSON and a field made with other weights is refused.

use crate::cli::embedmatch;
use crate::online_common::*;
use embedmatch_embed::{EmbedResult, Embedder, EmbedderIdentity, NorthUpImage, WindowSpec};
use std::path::Path;

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn bad_input_is_refused_with_one_line_and_a_nonzero_exit() {
    let fx = SceneFixture::new(41).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_summer_region(&ThumbEmbedder::new(), &dir.path().join("r"), |_, _| true);
    let case = cases(&fx, 1, 2, 0.0, 0.0, 10.0)[0];
    let frame = dir.path().join("frame.png");
    fx.frame(case.truth).rgb.save(&frame).unwrap();
    let garbage = dir.path().join("garbage.jpg");
    std::fs::write(&garbage, b"not an image at all").unwrap();
    let (r, f) = (s(&region), s(&frame));
    let (px, py) = (case.prior.x.to_string(), case.prior.y.to_string());
    let base = |frame: &str, alt: &str, fov: &str, x: &str| -> Vec<String> {
        [
            "align",
            "--field",
            &r,
            "--frame",
            frame,
            "--prior-x",
            x,
            "--prior-y",
            &py,
            "--altitude",
            alt,
            "--hfov",
            fov,
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let fov = FRAME_HFOV_DEG.to_string();
    let checks: Vec<(Vec<String>, &str)> = vec![
        (
            base("/nonexistent/frame.jpg", "100", &fov, &px),
            "cannot read",
        ),
        (base(&s(&garbage), "100", &fov, &px), "not a readable image"),
        (base(&f, "0", &fov, &px), "altitude"),
        (base(&f, "-20", &fov, &px), "altitude"),
        (base(&f, "100", "190", &px), "field of view"),
        (base(&f, "100", "0", &px), "field of view"),
        (base(&f, "100", &fov, "NaN"), "prior"),
        // A radius in the wrong unit would be a scan that never ends.
        (
            [
                base(&f, "100", &fov, &px),
                vec!["--emax-m".into(), "1e9".into()],
            ]
            .concat(),
            "e_max must be a positive number of metres up to 1000",
        ),
        // A field from an embedder this build cannot load for the frame side.
        (base(&f, "100", &fov, &px), "test-thumbnail"),
    ];
    for (args, needle) in checks {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, stdout, stderr) = embedmatch(&a);
        assert!(!ok, "{a:?} succeeded");
        assert!(stdout.is_empty(), "{a:?} printed {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{a:?}: {stderr}");
        assert!(stderr.contains(needle), "{a:?}: {stderr}");
    }
    let (ok, _, stderr) = embedmatch(&[
        "align",
        "--field",
        &r,
        "--frame",
        &f,
        "--altitude",
        "100",
        "--hfov",
        "30",
    ]);
    assert!(!ok && stderr.contains("prior"), "{stderr}");
}

/// The dense embedder under another weights hash: a field it "made" is refused.
struct Relabelled<'a> {
    inner: &'a dyn Embedder,
    identity: EmbedderIdentity,
}

impl Embedder for Relabelled<'_> {
    fn identity(&self) -> &EmbedderIdentity {
        &self.identity
    }
    fn embed_windows(&self, i: &NorthUpImage, w: &WindowSpec) -> EmbedResult<Vec<f32>> {
        self.inner.embed_windows(i, w)
    }
}

#[test]
#[cfg_attr(
    not(has_effnet_weights),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh)"
)]
fn a_frame_gives_the_documented_json_and_other_weights_are_refused() {
    let effnet = load_effnet();
    let fx = SceneFixture::new(42);
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_summer_region(&effnet, &dir.path().join("r"), |_, _| true);
    let case = cases(&fx, 1, 8, 15.0, 0.03, 0.3 * FRAME_WIDTH_M)[0];
    let frame = dir.path().join("frame.png");
    fx.frame(case.truth).rgb.save(&frame).unwrap();
    let args = |region: &Path| -> Vec<String> {
        vec![
            "align".into(),
            "--field".into(),
            s(region),
            "--frame".into(),
            s(&frame),
            "--prior-x".into(),
            case.prior.x.to_string(),
            "--prior-y".into(),
            case.prior.y.to_string(),
            "--altitude".into(),
            case.told_altitude_m.to_string(),
            "--hfov".into(),
            FRAME_HFOV_DEG.to_string(),
            "--heading".into(),
            case.truth.heading_deg.to_string(),
            "--pitch".into(),
            case.truth.pitch_deg.to_string(),
            "--roll".into(),
            case.truth.roll_deg.to_string(),
            "--refine-scale".into(),
            "0.05".into(),
            "--json".into(),
        ]
    };
    let a = args(&region);
    let (ok, stdout, stderr) = embedmatch(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "confidence",
            "crs",
            "evaluations",
            "lat",
            "lon",
            "scale",
            "score",
            "timings_ms",
            "trace",
            "x",
            "y"
        ]
    );
    let mut t: Vec<&str> = v["timings_ms"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    t.sort();
    assert_eq!(t, ["align", "embed", "load", "rectify", "total"]);
    for k in ["margin", "z", "accepted"] {
        assert!(v["confidence"].get(k).is_some(), "{k}");
    }
    // The search scores every window at every node, so the votes are counted.
    let votes = v["confidence"]["votes"].as_f64().expect("votes counted");
    assert!((0.0..=1.0).contains(&votes), "{votes}");
    // A refused fix says which conditions it failed; an accepted one none.
    let refused = v["confidence"]["refused"]
        .as_array()
        .expect("refused listed");
    let accepted = v["confidence"]["accepted"].as_bool().unwrap();
    assert_eq!(accepted, refused.is_empty(), "{stdout}");
    let err = (v["x"].as_f64().unwrap() - case.truth.position.x)
        .hypot(v["y"].as_f64().unwrap() - case.truth.position.y);
    println!("cli fix {err:.2} m from the truth, scale {}", v["scale"]);
    assert!(err < 6.0, "{stdout}");
    assert!((v["lat"].as_f64().unwrap() - 50.1).abs() < 0.5, "{stdout}");

    // A prior in degrees where metres belong is far off the field: no coverage,
    // said as such.
    let mut a = args(&region);
    let at = a.iter().position(|x| x == "--prior-x").unwrap();
    a[at + 1] = "20.03".into();
    a[at + 3] = "50.10".into();
    let (ok, stdout, stderr) = embedmatch(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!ok && stdout.is_empty(), "{stdout}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("no coverage at (20.0, 50.1)")
            && stderr.contains("from the field's extent"),
        "{stderr}"
    );

    // A rule file replaces the built-in rule: a bar no fix clears refuses this
    // one with that reason; a file measured for another embedder is refused.
    let rule = |name: &str, embedder: &str| -> std::path::PathBuf {
        let p = dir.path().join(name);
        let doc = serde_json::json!({
            "format": "embedmatch-accept-rule",
            "version": 1,
            "embedder": embedder,
            "window_m": WINDOW_M,
            "align": {"min_peak": 1.0},
        });
        std::fs::write(&p, doc.to_string()).unwrap();
        p
    };
    let mut a = args(&region);
    a.extend([
        "--accept-rule".into(),
        s(&rule("never.json", "effnet-lite0")),
    ]);
    let (ok, stdout, stderr) = embedmatch(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["confidence"]["accepted"], false, "{stdout}");
    let reasons = v["confidence"]["refused"].to_string();
    assert!(
        reasons.contains("MEA at the fix") && reasons.contains("< 1.000"),
        "{reasons}"
    );
    let mut a = args(&region);
    a.extend([
        "--accept-rule".into(),
        s(&rule("clip.json", "clip-vit-b32")),
    ]);
    let (ok, stdout, stderr) = embedmatch(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!ok && stdout.is_empty(), "{stdout}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("clip.json") && stderr.contains("measured for clip-vit-b32"),
        "{stderr}"
    );

    let mut identity = effnet.identity().clone();
    identity.weights_sha256 = "0".repeat(64);
    let other = Relabelled {
        inner: &effnet,
        identity,
    };
    let region2 = fx.prep_summer_region(&other, &dir.path().join("r2"), |_, _| true);
    let a = args(&region2);
    let (ok, stdout, stderr) = embedmatch(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!ok && stdout.is_empty());
    assert!(stderr.contains("weights SHA-256"), "{stderr}");
}
