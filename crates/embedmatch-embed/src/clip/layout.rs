//! The tensors a CLIP vision tower with projection needs, by Hugging Face name
//! (`openai/clip-vit-base-patch32` layout: the same names in a full CLIP checkpoint
//! and in a `CLIPVisionModelWithProjection` file), and a plain-words diagnosis of
//! files that are not that at all.

use super::ClipVisionShape;
use crate::weights::{ExpectedTensor, SafetensorsFile};

/// Name prefixes that belong to the vision tower: any tensor under them that the
/// model does not use is reported as unexpected.
pub const VISION_PREFIXES: &[&str] = &["vision_model.", "visual_projection."];

/// Buffers some checkpoints carry that the model recomputes.
pub const IGNORED: &[&str] = &["vision_model.embeddings.position_ids"];

/// Every tensor the vision tower and its projection read, with its shape.
pub fn expected_tensors(c: &ClipVisionShape) -> Vec<ExpectedTensor> {
    let d = c.hidden_size;
    let i = c.intermediate_size;
    let positions = c.num_positions();
    let mut v = vec![
        ExpectedTensor::new("vision_model.embeddings.class_embedding", &[d]),
        ExpectedTensor::new(
            "vision_model.embeddings.patch_embedding.weight",
            &[d, c.num_channels, c.patch_size, c.patch_size],
        ),
        ExpectedTensor::new(
            "vision_model.embeddings.position_embedding.weight",
            &[positions, d],
        ),
        ExpectedTensor::new("vision_model.pre_layrnorm.weight", &[d]),
        ExpectedTensor::new("vision_model.pre_layrnorm.bias", &[d]),
    ];
    for l in 0..c.num_hidden_layers {
        let p = format!("vision_model.encoder.layers.{l}");
        for proj in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            v.push(ExpectedTensor::new(
                format!("{p}.self_attn.{proj}.weight"),
                &[d, d],
            ));
            v.push(ExpectedTensor::new(
                format!("{p}.self_attn.{proj}.bias"),
                &[d],
            ));
        }
        for ln in ["layer_norm1", "layer_norm2"] {
            v.push(ExpectedTensor::new(format!("{p}.{ln}.weight"), &[d]));
            v.push(ExpectedTensor::new(format!("{p}.{ln}.bias"), &[d]));
        }
        v.push(ExpectedTensor::new(format!("{p}.mlp.fc1.weight"), &[i, d]));
        v.push(ExpectedTensor::new(format!("{p}.mlp.fc1.bias"), &[i]));
        v.push(ExpectedTensor::new(format!("{p}.mlp.fc2.weight"), &[d, i]));
        v.push(ExpectedTensor::new(format!("{p}.mlp.fc2.bias"), &[d]));
    }
    v.push(ExpectedTensor::new(
        "vision_model.post_layernorm.weight",
        &[d],
    ));
    v.push(ExpectedTensor::new(
        "vision_model.post_layernorm.bias",
        &[d],
    ));
    v.push(ExpectedTensor::new(
        "visual_projection.weight",
        &[c.projection_dim, d],
    ));
    v
}

/// When none of the vision tensors are there, say what the file seems to be.
pub fn diagnose(file: &SafetensorsFile, expected: usize, missing: usize) -> Option<String> {
    if missing < expected {
        return None;
    }
    let names: Vec<&str> = file.entries().iter().map(|e| e.name.as_str()).collect();
    if names.iter().any(|n| n.starts_with("vision_model.")) {
        return None;
    }
    if names.iter().any(|n| n.starts_with("text_model.")) {
        return Some(
            "it holds a CLIP text model only (text_model.* tensors, no vision_model.*)".into(),
        );
    }
    let sample: Vec<&str> = names.iter().take(3).copied().collect();
    Some(format!(
        "it holds no CLIP vision tensors at all ({} tensors named like {}): not a CLIP checkpoint",
        names.len(),
        if sample.is_empty() {
            "nothing".to_string()
        } else {
            sample.join(", ")
        }
    ))
}
