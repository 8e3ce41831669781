//! The forward pass through candle-transformers' CLIP vision tower plus the visual
//! projection. Device-generic (CPU, and CUDA with the `cuda` feature); the weights it
//! is built from have been validated by the caller, so candle's fallbacks for missing
//! tensors (a random `class_embedding`) can never be taken.

use std::collections::HashMap;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use candle_transformers::models::clip::text_model::Activation;
use candle_transformers::models::clip::vision_model::{ClipVisionConfig, ClipVisionTransformer};

use super::{layout, ClipError, ClipVisionShape};
use crate::weights::SafetensorsFile;

pub struct CandleClip {
    vision: ClipVisionTransformer,
    projection: Linear,
    device: Device,
    dtype: DType,
}

impl CandleClip {
    pub fn new(
        file: &SafetensorsFile,
        shape: &ClipVisionShape,
        dtype: DType,
        device: &Device,
    ) -> Result<Self, ClipError> {
        let mut tensors = HashMap::new();
        for t in layout::expected_tensors(shape) {
            let tensor = file.to_candle(&t.name, dtype, device)?;
            tensors.insert(t.name, tensor);
        }
        let vb = VarBuilder::from_tensors(tensors, dtype, device);
        let config = ClipVisionConfig {
            embed_dim: shape.hidden_size,
            activation: Activation::QuickGelu,
            intermediate_size: shape.intermediate_size,
            num_hidden_layers: shape.num_hidden_layers,
            num_attention_heads: shape.num_attention_heads,
            projection_dim: shape.projection_dim,
            num_channels: shape.num_channels,
            image_size: shape.image_size,
            patch_size: shape.patch_size,
        };
        let vision = ClipVisionTransformer::new(vb.pp("vision_model"), &config)?;
        let projection = candle_nn::linear_no_bias(
            shape.hidden_size,
            shape.projection_dim,
            vb.pp("visual_projection"),
        )?;
        Ok(Self {
            vision,
            projection,
            device: device.clone(),
            dtype,
        })
    }

    /// `pixels`: `n × 3 × S × S` normalised planar f32. Returns the projected,
    /// not yet normalised image embeddings, `n × projection_dim`, as f32.
    pub fn forward(
        &self,
        pixels: &[f32],
        n: usize,
        image_size: usize,
    ) -> candle_core::Result<Vec<f32>> {
        let x = Tensor::from_slice(pixels, (n, 3, image_size, image_size), &self.device)?
            .to_dtype(self.dtype)?;
        let pooled = self.vision.forward(&x)?;
        let embeds = self.projection.forward(&pooled)?;
        embeds.to_dtype(DType::F32)?.flatten_all()?.to_vec1()
    }
}
