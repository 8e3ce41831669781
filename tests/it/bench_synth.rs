//! `embedmatch bench-synth` refuses nonsense with one clear line and a non-zero exit.

/// `embedmatch bench-synth args…`.
fn run(args: &[&str]) -> (bool, String, String) {
    let mut all = vec!["bench-synth"];
    all.extend_from_slice(args);
    crate::cli::embedmatch(&all)
}

#[test]
fn nonsense_options_fail_with_one_line() {
    let cases: &[(&[&str], &str)] = &[
        (&["--frame-m", "-64"], "--frame-m"),
        (&["--window-m", "100"], "larger than the frame"),
        (&["--trials", "0"], "--trials"),
        (&["--cell-m", "NaN"], "--cell-m"),
        (&["--noise-deg", "NaN"], "noise"),
        (&["--dropout", "1.5"], "dropout"),
        (&["--field-m", "50"], "too small"),
        (&["--corr-m", "inf"], "--corr-m"),
    ];
    for (args, needle) in cases {
        let (ok, stdout, stderr) = run(args);
        assert!(!ok, "{args:?} succeeded");
        assert!(stdout.is_empty(), "{args:?} printed results: {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

#[test]
fn a_small_run_prints_json_with_the_documented_fields() {
    let (ok, stdout, stderr) = run(&[
        "--trials", "5", "--dims", "32", "--method", "search", "--json",
    ]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let m = &v["methods"][0];
    assert_eq!(m["method"], "search");
    for key in [
        "success_rate_1m",
        "median_error_m",
        "p95_error_m",
        "accepted_precision",
        "mean_evaluations",
        "mean_time_ms",
    ] {
        assert!(m[key].is_number(), "{key} missing: {m}");
    }
    assert!(m["success_rate_1m"].as_f64().unwrap() > 0.5);
}
