//! Bad CLIP weights files: each gives one clear line naming the file and the
//! problem, and nothing is built from it.

use std::path::{Path, PathBuf};

use embedmatch_embed::clip::{ClipEmbedder, ClipOptions, ClipVisionShape, HOW_TO_GET_WEIGHTS};
use embedmatch_embed::weights::{resolve_weights_path, SafetensorsFile};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

fn fixtures() -> PathBuf {
    crate::inputs::fixture("clip")
}

fn small_shape() -> ClipVisionShape {
    let text = std::fs::read_to_string(fixtures().join("config.json")).expect("config.json");
    serde_json::from_str(&text).expect("config parses")
}

/// The fixture's tensors, each passed through `edit` (rename, reshape or drop).
fn rewritten(
    dir: &tempfile::TempDir,
    edit: impl Fn(&str, &[usize]) -> Option<(String, Vec<usize>)>,
) -> PathBuf {
    let src = SafetensorsFile::open(&fixtures().join("weights.safetensors")).expect("fixture");
    let kept: Vec<(String, Vec<usize>, Vec<u8>)> = src
        .entries()
        .iter()
        .filter_map(|e| edit(&e.name, &e.shape).map(|(n, s)| (n, s, src.bytes(e).to_vec())))
        .collect();
    write(dir, "edited.safetensors", &kept)
}

fn write(
    dir: &tempfile::TempDir,
    name: &str,
    tensors: &[(String, Vec<usize>, Vec<u8>)],
) -> PathBuf {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b).expect("view"),
            )
        })
        .collect();
    let path = dir.path().join(name);
    std::fs::write(
        &path,
        safetensors::serialize(views, None).expect("serialize"),
    )
    .expect("write");
    path
}

fn zeros(names_shapes: &[(&str, &[usize])]) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    names_shapes
        .iter()
        .map(|(n, s)| {
            (
                n.to_string(),
                s.to_vec(),
                vec![0u8; 4 * s.iter().product::<usize>()],
            )
        })
        .collect()
}

fn load_err(path: &Path, shape: &ClipVisionShape) -> String {
    let err = ClipEmbedder::load(path, shape, ClipOptions::default())
        .expect_err("bad weights must be refused")
        .to_string();
    println!("{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(&path.display().to_string()),
        "names the file: {err}"
    );
    err
}

#[test]
fn truncated_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bytes = std::fs::read(fixtures().join("weights.safetensors")).expect("fixture");
    let path = dir.path().join("truncated.safetensors");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    let err = load_err(&path, &small_shape());
    assert!(err.contains("truncated"), "{err}");
}

#[test]
fn not_safetensors_at_all() {
    let err = load_err(&fixtures().join("scene.png"), &small_shape());
    assert!(
        err.contains("does not look like a safetensors file"),
        "{err}"
    );
}

#[test]
fn wrong_tensor_names_are_listed_as_missing_and_unexpected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = rewritten(&dir, |n, s| {
        let n = n
            .replace("embeddings.class_embedding", "embeddings.cls_token")
            .replace("layers.1.mlp.fc2.bias", "layers.1.mlp.fc2.b");
        Some((n, s.to_vec()))
    });
    let err = load_err(&path, &small_shape());
    assert!(err.contains("2 missing"), "{err}");
    assert!(
        err.contains("vision_model.embeddings.class_embedding"),
        "{err}"
    );
    assert!(
        err.contains("vision_model.encoder.layers.1.mlp.fc2.bias"),
        "{err}"
    );
    assert!(err.contains("2 unexpected"), "{err}");
    assert!(err.contains("vision_model.embeddings.cls_token"), "{err}");
}

#[test]
fn missing_class_embedding_alone_is_refused_not_randomised() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = rewritten(&dir, |n, s| {
        (n != "vision_model.embeddings.class_embedding").then(|| (n.to_string(), s.to_vec()))
    });
    let err = load_err(&path, &small_shape());
    assert!(
        err.contains("1 missing: vision_model.embeddings.class_embedding"),
        "{err}"
    );
}

#[test]
fn wrong_shapes_are_listed_with_both_shapes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = rewritten(&dir, |n, s| {
        let s = if n.ends_with("layers.0.mlp.fc1.weight") {
            vec![s[1], s[0]]
        } else {
            s.to_vec()
        };
        Some((n.to_string(), s))
    });
    let err = load_err(&path, &small_shape());
    assert!(
        err.contains("vision_model.encoder.layers.0.mlp.fc1.weight is [32, 64], expected [64, 32]"),
        "{err}"
    );
    // The small file against the ViT-B/32 shape: everything mis-shaped, extra layers missing.
    let err = load_err(
        &fixtures().join("weights.safetensors"),
        &ClipVisionShape::VIT_B32,
    );
    assert!(
        err.contains("mis-shaped") && err.contains("missing"),
        "{err}"
    );
}

#[test]
fn text_only_clip_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write(
        &dir,
        "text.safetensors",
        &zeros(&[
            ("text_model.embeddings.token_embedding.weight", &[10, 8]),
            ("text_model.final_layer_norm.weight", &[8]),
            ("text_projection.weight", &[4, 8]),
        ]),
    );
    let err = load_err(&path, &small_shape());
    assert!(err.contains("CLIP text model only"), "{err}");
}

#[test]
fn efficientnet_file_given_as_clip() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write(
        &dir,
        "effnet.safetensors",
        &zeros(&[
            ("_conv_stem.weight", &[32, 3, 3, 3]),
            ("_bn0.weight", &[32]),
            ("_fc.weight", &[1000, 1280]),
        ]),
    );
    let err = load_err(&path, &ClipVisionShape::VIT_B32);
    assert!(err.contains("not a CLIP checkpoint"), "{err}");
    assert!(err.contains("_bn0.weight"), "{err}");
}

#[test]
fn integer_weights_are_refused_by_dtype() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = SafetensorsFile::open(&fixtures().join("weights.safetensors")).expect("fixture");
    let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = src
        .entries()
        .iter()
        .map(|e| (e.name.clone(), e.shape.clone(), src.bytes(e).to_vec()))
        .collect();
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            let dtype = if n.ends_with("post_layernorm.bias") {
                Dtype::I32
            } else {
                Dtype::F32
            };
            (
                n.clone(),
                TensorView::new(dtype, s.clone(), b).expect("view"),
            )
        })
        .collect();
    let path = dir.path().join("int.safetensors");
    std::fs::write(
        &path,
        safetensors::serialize(views, None).expect("serialize"),
    )
    .expect("write");
    let err = load_err(&path, &small_shape());
    assert!(err.contains("post_layernorm.bias is I32"), "{err}");
}

#[test]
fn missing_weights_file_says_how_to_get_it() {
    let err = resolve_weights_path(
        Some(Path::new("/nonexistent/clip.safetensors")),
        "clip-vit-base-patch32.safetensors",
        HOW_TO_GET_WEIGHTS,
    )
    .expect_err("missing")
    .to_string();
    assert!(err.contains("/nonexistent/clip.safetensors"), "{err}");
    assert!(err.contains("--weights"), "{err}");
    assert!(
        err.contains("cache/models/clip-vit-base-patch32.safetensors"),
        "{err}"
    );
}
