//! Randomly initialised CLIP vision weights in the Hugging Face layout.
//!
//! No pretrained CLIP weights can be fetched where this project is built, yet the
//! CLIP path has to be exercised end to end (prep, align, the stream) and timed:
//! a forward pass costs the same whatever the values. These weights follow
//! Hugging Face's initialisation (normal, σ 0.02; layer-norm gains 1), so the
//! activations keep realistic magnitudes. Nothing they produce is a meaningful
//! embedding.

use super::{expected_tensors, ClipVisionShape};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

/// Standard deviation of the random weights (Hugging Face's CLIP init range).
pub const WEIGHT_STD: f32 = 0.02;

/// Writes every tensor `shape` needs, in f32, to a safetensors file at `path`.
pub fn write_random_weights(
    path: &Path,
    shape: &ClipVisionShape,
    seed: u64,
) -> Result<(), safetensors::SafeTensorError> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0f32, WEIGHT_STD).expect("a positive standard deviation");
    let tensors: Vec<(String, Vec<usize>, Vec<u8>)> = expected_tensors(shape)
        .into_iter()
        .map(|t| {
            let count: usize = t.shape.iter().product();
            let is_norm_gain = t.name.contains("norm") && t.name.ends_with("weight");
            let bytes: Vec<u8> = (0..count)
                .flat_map(|_| {
                    let v = if is_norm_gain {
                        1.0
                    } else {
                        normal.sample(&mut rng)
                    };
                    v.to_le_bytes()
                })
                .collect();
            (t.name, t.shape, bytes)
        })
        .collect();
    let views = tensors
        .iter()
        .map(|(n, s, b)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize_to_file(views, None, path)
}
