//! The classical baselines (`tools/baselines.py`, OpenCV) place synthetic frames
//! cut from a map at known positions within 1 m and refuse bad input: the script's
//! own self-test, run when python3 with OpenCV is present (ignored otherwise;
//! `tools/ci-setup.sh` installs it).

use std::process::Command;

#[test]
#[cfg_attr(
    not(has_cv2),
    ignore = "needs python3 with OpenCV (tools/ci-setup.sh installs opencv-python-headless)"
)]
fn the_baselines_pass_their_self_test() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(embedmatch_cli::commands::eval::baselines_python())
        .args(["tools/baselines.py", "--self-test"])
        .current_dir(root)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "self-test failed: {}{}",
        stdout,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("self-test passed"), "{stdout}");
}
