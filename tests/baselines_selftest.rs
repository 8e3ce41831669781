//! The classical baselines (`tools/baselines.py`, OpenCV) place synthetic frames
//! cut from a map at known positions within 1 m and refuse bad input: the script's
//! own self-test, run when python3 with OpenCV is present (skipped with one line
//! otherwise; `tools/ci-setup.sh` installs it).

use std::process::Command;

#[test]
fn the_baselines_pass_their_self_test() {
    let root = env!("CARGO_MANIFEST_DIR");
    let has_cv2 = Command::new("python3")
        .args(["-c", "import cv2, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_cv2 {
        println!("skipped the_baselines_pass_their_self_test: python3 with cv2 (opencv-python-headless) not found");
        return;
    }
    let out = Command::new("python3")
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
