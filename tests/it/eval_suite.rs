//! `embedmatch eval-suite` from the outside: the built-in acceptance rule on a
//! domain it was not calibrated on (the real tiles under another season's
//! strength and frame seed) keeps its precision; a bad suite file is refused in
//! one line. (On a fresh procedural scene, seed 43, the rule accepts none of 60
//! cross-season frames: docs/CONFIDENCE.md.)

use crate::cli::{embedmatch, run, PREP};
use std::path::Path;

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
#[cfg_attr(
    not(all(has_effnet_weights, has_wildnav)),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh) and the wildnav tiles"
)]
fn the_built_in_rule_keeps_its_precision_on_a_held_out_domain() {
    // The tiles under another season at frame seed 5 and full strength with
    // 60 % of the recoloured patches' hue range: the suite the rule was chosen
    // on used frame seed 7 only.
    let dir = tempfile::tempdir().unwrap();
    let tiles: Vec<String> = (0..15)
        .map(|n| crate::inputs::wildnav_dir().join(format!("sat_map_{n:02}.png")))
        .filter(|p| p.is_file())
        .map(|p| s(&p))
        .collect();
    let field = dir.path().join("field");
    let mut prep: Vec<&str> = tiles.iter().map(String::as_str).collect();
    let field_s = s(&field);
    prep.extend(["--crs", "EPSG:4326", "--out", &field_s]);
    let (ok, _, err) = run(PREP, &prep);
    assert!(ok, "prep: {err}");
    let suite = dir.path().join("suite.json");
    let doc = serde_json::json!({
        "format": "embedmatch-suite", "version": 1,
        "defaults": {"frames": 40, "wrong_prior_share": 0.25, "seed": 5, "refine_scale": 0.05},
        "domains": [{"name": "tiles, another season, frame seed 5", "field": field_s,
                     "drone_raster": tiles, "crs": "EPSG:4326",
                     "appearance": {"kind": "season", "strength": 0.6}}]
    });
    std::fs::write(&suite, doc.to_string()).unwrap();
    let out = dir.path().join("out");
    let (ok, stdout, err) = embedmatch(&["eval-suite", &s(&suite), "--out", &s(&out)]);
    assert!(ok, "{err}");
    println!("{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("suite.json")).unwrap()).unwrap();
    let c = &report["run_rule_counts"][0];
    let n = |k: &str| c[k].as_u64().unwrap();
    assert_eq!(n("frames"), 40);
    assert_eq!(n("wrong_priors"), 10);
    assert_eq!(n("wrong_accepted"), 0, "{c}");
    assert!(n("accepted") >= 4, "the rule accepts next to nothing: {c}");
    let precision = n("accepted_good") as f64 / n("accepted") as f64;
    assert!(precision >= 0.99, "precision {precision:.3}: {c}");
    let md = std::fs::read_to_string(out.join("suite.md")).unwrap();
    assert!(
        md.contains("| tiles, another season, frame seed 5 |"),
        "{md}"
    );
}

#[test]
fn a_bad_suite_file_is_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let suite = dir.path().join("suite.json");
    let out = dir.path().join("out");
    for (text, expect) in [
        (
            r#"{"format": "embedmatch-suite", "version": 1, "domains": [{"name": "a", "field": "f", "drone_raster": "r", "frams": 3}]}"#,
            "frams",
        ),
        (
            r#"{"format": "embedmatch-suite", "version": 9, "domains": []}"#,
            "version 9",
        ),
        ("not json", "not a suite file"),
        (
            r#"{"format": "embedmatch-suite", "version": 1, "domains": [{"name": "a", "field": "missing", "drone_raster": "r"}]}"#,
            "missing",
        ),
    ] {
        std::fs::write(&suite, text).unwrap();
        let (ok, _, err) = embedmatch(&["eval-suite", &s(&suite), "--out", &s(&out)]);
        assert!(!ok, "{text}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(expect), "{expect}: {err}");
    }
    let (ok, _, err) = embedmatch(&[
        "eval-suite",
        &s(&dir.path().join("none.json")),
        "--out",
        &s(&out),
    ]);
    assert!(!ok && err.contains("none.json"), "{err}");
}
