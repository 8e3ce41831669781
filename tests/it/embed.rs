//! `embedmatch embed --embedder clip-vit-b32`: JSON output against the PyTorch
//! reference, and bad inputs failing with one line and no output.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use embedmatch_embed::weights::SafetensorsFile;

const F32_TOLERANCE: f32 = 1e-4;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/clip")
}

fn embedmatch(args: &[&str], cwd: &Path) -> std::process::Output {
    crate::cli::output_in(crate::cli::EMBEDMATCH, args, cwd)
}

/// `embedmatch embed` with the fixture's CLIP weights and config, then `rest`.
fn embed_clip(f: &Path, rest: &[&str]) -> std::process::Output {
    let weights = f.join("weights.safetensors");
    let config = f.join("config.json");
    let mut args = vec![
        "embed",
        "--embedder",
        "clip-vit-b32",
        "--weights",
        p(&weights),
        "--clip-config",
        p(&config),
    ];
    args.extend_from_slice(rest);
    embedmatch(&args, f)
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

#[test]
fn json_embedding_matches_pytorch() {
    let f = fixtures();
    let out = embed_clip(
        &f,
        &["--json", p(&f.join("whole.png")), p(&f.join("scene.png"))],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect();
    assert_eq!(lines.len(), 2);
    let first = &lines[0];
    assert!(first["image"]
        .as_str()
        .expect("image")
        .ends_with("whole.png"));
    assert_eq!(first["dims"], 16);
    let got: Vec<f32> = first["embedding"]
        .as_array()
        .expect("embedding")
        .iter()
        .map(|v| v.as_f64().expect("number") as f32)
        .collect();
    let want: Vec<f32> = SafetensorsFile::open(&f.join("expected.safetensors"))
        .and_then(|e| e.to_candle("whole_embed", DType::F32, &Device::Cpu))
        .expect("expected")
        .flatten_all()
        .and_then(|t| t.to_vec1())
        .expect("values");
    let diff = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(diff <= F32_TOLERANCE, "{diff}");
}

#[test]
fn missing_default_weights_name_where_to_put_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let img = fixtures().join("whole.png");
    let out = embedmatch(
        &["embed", "--embedder", "clip-vit-b32", p(&img)],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(out.stdout.is_empty());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cache/models/clip-vit-base-patch32.safetensors"),
        "{err}"
    );
    assert!(err.contains("--weights"), "{err}");
}

#[test]
fn one_unreadable_image_fails_the_run_without_output() {
    let f = fixtures();
    let out = embed_clip(&f, &[p(&f.join("whole.png")), p(&f.join("config.json"))]);
    assert!(!out.status.success());
    assert!(out.stdout.is_empty(), "no partial output");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("config.json"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn logits_are_refused_for_clip() {
    let f = fixtures();
    let out = embedmatch(
        &[
            "embed",
            "--embedder",
            "clip-vit-b32",
            "--logits",
            p(&f.join("whole.png")),
        ],
        &f,
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--logits"));
}
