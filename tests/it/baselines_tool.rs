//! The baselines (`tools/baselines.py`) place synthetic frames cut from a map at
//! known positions within 1 m and refuse bad input: the script's own self-test.
//! The classical ones (OpenCV) run when python3 with OpenCV is present; the
//! learned peers (ALIKED / DISK + LightGlue) join when their environment
//! (`tools/setup-peers.sh`, cache/peers-venv) is present too. Each test is
//! ignored without what it needs (`tools/ci-setup.sh` installs OpenCV).

use std::process::{Command, Output};

fn self_test(extra: &[&str]) -> (Output, String) {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(embedmatch_cli::commands::eval::baselines_python())
        .arg("tools/baselines.py")
        .arg("--self-test")
        .args(extra)
        .current_dir(root)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    (out, stdout)
}

/// The methods the self-test's last line says passed.
fn passed(stdout: &str) -> Vec<String> {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("baselines: self-test passed"))
        .unwrap_or_else(|| panic!("no pass line: {stdout}"));
    let (_, methods) = line.split_once("): ").unwrap_or_default();
    methods.split(", ").map(str::to_string).collect()
}

#[test]
#[cfg_attr(
    not(has_cv2),
    ignore = "needs python3 with OpenCV (tools/ci-setup.sh installs opencv-python-headless)"
)]
fn the_baselines_pass_their_self_test() {
    let (out, stdout) = self_test(&["--no-peers"]);
    assert!(
        out.status.success(),
        "self-test failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(passed(&stdout), ["orb_ransac", "ncc", "ncc_edges"]);
}

#[test]
// One attribute for both needs: two `ignore`s on one test are refused where
// neither is met.
#[cfg_attr(
    not(all(has_cv2, has_peers)),
    ignore = "needs python3 with OpenCV (tools/ci-setup.sh) and the learned peers' environment (tools/setup-peers.sh makes cache/peers-venv)"
)]
fn the_learned_peers_pass_the_baselines_self_test() {
    // Run from the classical baselines' Python, which hands the peers to
    // theirs, as `embedmatch eval --baselines` does.
    let (out, stdout) = self_test(&[]);
    assert!(
        out.status.success(),
        "self-test failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        passed(&stdout),
        [
            "orb_ransac",
            "ncc",
            "ncc_edges",
            "aliked_lightglue",
            "disk_lightglue"
        ]
    );
}

#[test]
#[cfg_attr(
    not(has_cv2),
    ignore = "needs python3 with OpenCV (tools/ci-setup.sh installs opencv-python-headless)"
)]
fn peers_without_their_environment_are_skipped_with_one_line_or_refused_when_named() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let python = embedmatch_cli::commands::eval::baselines_python();
    let run = |args: &[&str]| {
        Command::new(&python)
            .arg("tools/baselines.py")
            .args(args)
            .current_dir(root)
            // A peers' Python that does not exist: the peers cannot run.
            .env("EMBEDMATCH_PEERS_PYTHON", dir.path().join("no-python"))
            .output()
            .unwrap()
    };
    let w = run(&["--write-synthetic", ds.to_str().unwrap(), "--frames", "4"]);
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    // Default methods: the classical rows, and one line saying the peers were skipped.
    let out = run(&[ds.to_str().unwrap(), "--quiet"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("baselines: aliked_lightglue, disk_lightglue skipped:"),
        "{stderr}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("baselines.json")).unwrap()).unwrap();
    let methods: Vec<&str> = doc["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["orb_ransac", "ncc", "ncc_edges"]);
    assert!(doc["peers"]["skipped"].is_string(), "{}", doc["peers"]);
    // Named explicitly, they are an error: one line, exit status 1.
    let out = run(&[ds.to_str().unwrap(), "--methods", "ncc,aliked_lightglue"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("aliked_lightglue cannot run"), "{stderr}");
}
