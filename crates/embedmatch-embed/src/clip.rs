//! CLIP ViT-B/32 per-window embedder (the paper's model): each window is cropped
//! from the north-up raster at its ground size, resampled to the model input with
//! OpenAI CLIP's preprocessing (Pillow bicubic, `[0, 1]`, CLIP mean/std), embedded
//! in batches through the vision tower and the visual projection, and
//! L2-normalised.
//!
//! Weights come from a local safetensors file in the Hugging Face
//! `openai/clip-vit-base-patch32` layout (full CLIP or vision-only, f32/f16/bf16),
//! checked tensor by tensor before anything is built from it.

mod fused;
mod layout;
mod model;
pub mod random_weights;

use std::path::Path;

use candle_core::{DType, Device};
use image::RgbImage;
use rayon::prelude::*;
use safetensors::Dtype;
use serde::{Deserialize, Serialize};

use super::amx;
use super::preprocess::{self, BOX_TOLERANCE_PX};
use super::weights::{self, Expectation, SafetensorsFile, WeightsError};
use super::{EmbedError, EmbedResult, Embedder, EmbedderIdentity, NorthUpImage, WindowSpec};

pub use layout::expected_tensors;

/// Identity name of the ViT-B/32 embedder.
pub const CLIP_VIT_B32_NAME: &str = "clip-vit-b32";

/// OpenAI CLIP's normalisation (`clip/clip.py`, `_transform`).
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
/// OpenAI's published values, kept digit for digit so they can be checked.
#[allow(clippy::excessive_precision)]
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_58, 0.275_777_11];

/// Default forward batch: one paper frame (13 × 13 windows, DESIGN.md §1).
pub const DEFAULT_BATCH_SIZE: usize = 169;

/// Where `embedmatch` looks for the CLIP weights when no path is given.
pub const WEIGHTS_CACHE_FILE: &str = "clip-vit-base-patch32.safetensors";

/// What to tell a user who has no CLIP weights file.
pub const HOW_TO_GET_WEIGHTS: &str = "embedmatch never downloads weights: get model.safetensors \
    of openai/clip-vit-base-patch32 (e.g. `huggingface-cli download \
    openai/clip-vit-base-patch32 model.safetensors --local-dir cache/models`, then rename it to \
    cache/models/clip-vit-base-patch32.safetensors) or pass --weights PATH";

/// Weight dtypes accepted in the file (converted to the compute dtype on load).
const WEIGHT_DTYPES: &[Dtype] = &[Dtype::F32, Dtype::F16, Dtype::BF16];

/// Norms below this are treated as zero when normalising (an all-zero embedding
/// cannot come out of a working model; it is left as zeros rather than NaN).
const MIN_NORM: f32 = 1e-12;

/// The sizes of a CLIP vision tower; field names follow the Hugging Face
/// `vision_config` so that a config written by `tools/clip_parity.py` reads as is.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClipVisionShape {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub image_size: usize,
    pub patch_size: usize,
    pub projection_dim: usize,
    #[serde(default = "rgb_channels")]
    pub num_channels: usize,
}

fn rgb_channels() -> usize {
    3
}

impl ClipVisionShape {
    /// `openai/clip-vit-base-patch32`'s vision tower.
    pub const VIT_B32: Self = Self {
        hidden_size: 768,
        intermediate_size: 3072,
        num_hidden_layers: 12,
        num_attention_heads: 12,
        image_size: 224,
        patch_size: 32,
        projection_dim: 512,
        num_channels: 3,
    };

    /// Patch tokens plus the class token.
    pub fn num_positions(&self) -> usize {
        (self.image_size / self.patch_size).pow(2) + 1
    }

    fn validate(&self) -> Result<(), ClipError> {
        let positive = [
            self.hidden_size,
            self.intermediate_size,
            self.num_hidden_layers,
            self.num_attention_heads,
            self.image_size,
            self.patch_size,
            self.projection_dim,
        ];
        if positive.contains(&0) {
            return Err(ClipError::Config(format!(
                "every size must be positive: {self:?}"
            )));
        }
        if self.num_channels != 3 {
            return Err(ClipError::Config(format!(
                "only RGB input (3 channels) is supported, not {}",
                self.num_channels
            )));
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(ClipError::Config(format!(
                "hidden_size {} is not a multiple of num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            )));
        }
        if !self.image_size.is_multiple_of(self.patch_size) {
            return Err(ClipError::Config(format!(
                "image_size {} is not a multiple of patch_size {}",
                self.image_size, self.patch_size
            )));
        }
        Ok(())
    }

    fn identity_name(&self) -> String {
        if *self == Self::VIT_B32 {
            CLIP_VIT_B32_NAME.to_string()
        } else {
            format!(
                "clip-vit-custom-d{}-l{}-h{}-p{}-s{}-e{}",
                self.hidden_size,
                self.num_hidden_layers,
                self.num_attention_heads,
                self.patch_size,
                self.image_size,
                self.projection_dim
            )
        }
    }
}

/// Arithmetic precision of the forward pass (weights are converted on load).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ComputeDtype {
    #[default]
    F32,
    F16,
    /// bf16 products with f32 accumulation on AMX-BF16 tiles, in the fused
    /// pass ([`crate::amx`]): about twice the f32 speed. Refused on a
    /// CPU without AMX-BF16 (candle's CPU kernels have no bf16 matmul).
    Bf16,
}

impl ComputeDtype {
    fn candle(self) -> DType {
        match self {
            Self::F32 => DType::F32,
            Self::F16 => DType::F16,
            Self::Bf16 => DType::BF16,
        }
    }
}

/// Which implementation of the forward pass runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ClipBackend {
    /// The fused CPU pass for f32 on the CPU, candle-transformers otherwise.
    #[default]
    Auto,
    /// candle-transformers' `ClipVisionTransformer` (any device, f32 or f16).
    Candle,
    /// The fused CPU pass ([`fused`]): f32, CPU only.
    Fused,
}

#[derive(Clone, Debug)]
pub struct ClipOptions {
    /// Windows per forward pass.
    pub batch_size: usize,
    /// Worker threads for preprocessing and the forward pass; `None`: rayon's global
    /// pool (all cores unless `RAYON_NUM_THREADS` says otherwise).
    pub threads: Option<usize>,
    pub dtype: ComputeDtype,
    pub device: Device,
    pub backend: ClipBackend,
}

impl Default for ClipOptions {
    fn default() -> Self {
        Self {
            batch_size: DEFAULT_BATCH_SIZE,
            threads: None,
            dtype: ComputeDtype::F32,
            device: Device::Cpu,
            backend: ClipBackend::Auto,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("CLIP configuration: {0}")]
    Config(String),
    #[error("CLIP forward pass: {0}")]
    Model(#[from] candle_core::Error),
    /// Reading one weight tensor for the fused pass.
    #[error("CLIP forward pass: {name}: {source}")]
    Tensor {
        name: String,
        #[source]
        source: candle_core::Error,
    },
    #[error("CLIP worker threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
}

impl From<ClipError> for EmbedError {
    fn from(e: ClipError) -> Self {
        match e {
            ClipError::Config(m) => EmbedError::InvalidInput(m),
            other => EmbedError::Clip(Box::new(other)),
        }
    }
}

enum Forward {
    Candle(model::CandleClip),
    Fused(fused::FusedClip),
}

/// The CLIP per-window embedder; see the module documentation.
pub struct ClipEmbedder {
    identity: EmbedderIdentity,
    shape: ClipVisionShape,
    forward: Forward,
    batch_size: usize,
    pool: Option<rayon::ThreadPool>,
}

impl std::fmt::Debug for ClipEmbedder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClipEmbedder")
            .field("identity", &self.identity)
            .field("batch_size", &self.batch_size)
            .finish()
    }
}

/// Check a weights file against a CLIP vision shape without building the model:
/// every expected tensor present with its shape and a float dtype, no unexpected
/// vision tensors. Everything wrong is listed in one error.
pub fn check_weights(file: &SafetensorsFile, shape: &ClipVisionShape) -> Result<(), ClipError> {
    shape.validate()?;
    let expected = layout::expected_tensors(shape);
    let n_expected = expected.len();
    let diagnosis =
        move |f: &SafetensorsFile, missing: usize| layout::diagnose(f, n_expected, missing);
    let model = format!("CLIP vision model {}", shape.identity_name());
    file.check(&Expectation {
        model: &model,
        tensors: &expected,
        dtypes: WEIGHT_DTYPES,
        owned_prefixes: layout::VISION_PREFIXES,
        ignored: layout::IGNORED,
        diagnosis: Some(&diagnosis),
    })?;
    Ok(())
}

impl ClipEmbedder {
    /// Load ViT-B/32 from `path` (see [`ClipEmbedder::load`]).
    pub fn load_vit_b32(path: &Path, options: ClipOptions) -> Result<Self, ClipError> {
        Self::load(path, &ClipVisionShape::VIT_B32, options)
    }

    /// Open, validate and build. Nothing is built from a file that fails
    /// [`check_weights`].
    pub fn load(
        path: &Path,
        shape: &ClipVisionShape,
        options: ClipOptions,
    ) -> Result<Self, ClipError> {
        if options.batch_size == 0 {
            return Err(ClipError::Config("batch size must be at least 1".into()));
        }
        let file = SafetensorsFile::open(path)?;
        check_weights(&file, shape)?;
        let pool = match options.threads {
            None => None,
            Some(0) => return Err(ClipError::Config("threads must be at least 1".into())),
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(ClipError::Threads)?,
            ),
        };
        let on_cpu = matches!(options.device, Device::Cpu);
        let fused_bf16 = on_cpu && options.dtype == ComputeDtype::Bf16 && amx::available();
        // candle's CPU kernels have no bf16 matmul.
        if options.dtype == ComputeDtype::Bf16
            && !(fused_bf16 && options.backend != ClipBackend::Candle)
        {
            return Err(ClipError::Config(
                "bf16 compute runs in the fused pass on a CPU with AMX-BF16 only; use f32 or f16"
                    .into(),
            ));
        }
        let fused_fits = on_cpu && options.dtype == ComputeDtype::F32 || fused_bf16;
        let forward = match options.backend {
            ClipBackend::Fused if !fused_fits => return Err(ClipError::Config(
                "the fused backend computes in f32 on the CPU, or in bf16 on a CPU with AMX-BF16"
                    .into(),
            )),
            ClipBackend::Fused | ClipBackend::Auto if fused_fits => {
                Forward::Fused(fused::FusedClip::new(&file, shape, fused_bf16)?)
            }
            _ => Forward::Candle(model::CandleClip::new(
                &file,
                shape,
                options.dtype.candle(),
                &options.device,
            )?),
        };
        drop(file);
        let identity = EmbedderIdentity {
            name: shape.identity_name(),
            dims: shape.projection_dim,
            weights_sha256: weights::sha256_file(path)?,
            preprocessing: preprocessing_description(shape.image_size),
        };
        Ok(Self {
            identity,
            shape: shape.clone(),
            forward,
            batch_size: options.batch_size,
            pool,
        })
    }

    pub fn shape(&self) -> &ClipVisionShape {
        &self.shape
    }

    fn in_pool<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }

    /// CLIP's `image_embeds` (projected, not normalised) for `n` preprocessed inputs
    /// (`n × 3 × S × S`, planar, CLIP-normalised), in batches.
    pub fn project_pixels(&self, pixels: &[f32], n: usize) -> Result<Vec<f32>, ClipError> {
        let s = self.shape.image_size;
        let per = 3 * s * s;
        if pixels.len() != n * per {
            return Err(ClipError::Config(format!(
                "{} pixel values for {n} inputs of 3×{s}×{s}",
                pixels.len()
            )));
        }
        self.in_pool(|| {
            let mut out = Vec::with_capacity(n * self.shape.projection_dim);
            for chunk in pixels.chunks(self.batch_size * per) {
                let b = chunk.len() / per;
                match &self.forward {
                    Forward::Candle(m) => {
                        out.extend(m.forward(chunk, b, s).map_err(ClipError::Model)?)
                    }
                    Forward::Fused(m) => out.extend(m.forward(chunk, b)),
                }
            }
            Ok(out)
        })
    }

    /// Unit-length embeddings of preprocessed inputs.
    pub fn embed_pixels(&self, pixels: &[f32], n: usize) -> Result<Vec<f32>, ClipError> {
        let mut v = self.project_pixels(pixels, n)?;
        l2_normalise_rows(&mut v, self.shape.projection_dim);
        Ok(v)
    }

    /// Whole images, each resized on its short side and centre-cropped to the model
    /// input as OpenAI CLIP does (an input already `S × S` is used as is).
    pub fn embed_images(&self, images: &[RgbImage]) -> Result<Vec<f32>, ClipError> {
        let s = self.shape.image_size as u32;
        let per = 3 * (s as usize).pow(2);
        let mut pixels = vec![0f32; images.len() * per];
        self.in_pool(|| {
            pixels
                .par_chunks_mut(per)
                .zip(images.par_iter())
                .for_each(|(dst, img)| {
                    let img = preprocess::resize_short_side_center_crop(img, s);
                    preprocess::normalize_to(&img, CLIP_MEAN, CLIP_STD, dst);
                })
        });
        self.embed_pixels(&pixels, images.len())
    }
}

/// The stable description of the input preparation that goes into the identity.
pub fn preprocessing_description(image_size: usize) -> String {
    format!(
        "window crop at sub-pixel box; pillow-bicubic to {image_size}x{image_size}; rgb/255; \
         mean={:?}; std={:?}",
        CLIP_MEAN, CLIP_STD
    )
}

/// Pixel box `[x0, y0, x1, y1]` of each window, checked to lie inside the image.
pub fn window_boxes(
    image: &NorthUpImage,
    windows: &WindowSpec,
) -> Result<Vec<[f64; 4]>, EmbedError> {
    if !(image.gsd_m.is_finite() && image.gsd_m > 0.0) {
        return Err(EmbedError::InvalidInput(format!(
            "ground sample distance must be a positive number of metres, not {}",
            image.gsd_m
        )));
    }
    if !(windows.side_m.is_finite() && windows.side_m > 0.0) {
        return Err(EmbedError::InvalidInput(format!(
            "window side must be a positive number of metres, not {}",
            windows.side_m
        )));
    }
    let (w, h) = (image.rgb.width(), image.rgb.height());
    let half = windows.side_m / image.gsd_m / 2.0;
    windows
        .centres_m
        .iter()
        .enumerate()
        .map(|(index, &[x, y])| {
            let (cx, cy) = (x / image.gsd_m, y / image.gsd_m);
            let b = [cx - half, cy - half, cx + half, cy + half];
            let inside = b.iter().all(|v| v.is_finite())
                && b[0] >= -BOX_TOLERANCE_PX
                && b[1] >= -BOX_TOLERANCE_PX
                && b[2] <= f64::from(w) + BOX_TOLERANCE_PX
                && b[3] <= f64::from(h) + BOX_TOLERANCE_PX;
            if inside {
                Ok([
                    b[0].max(0.0),
                    b[1].max(0.0),
                    b[2].min(f64::from(w)),
                    b[3].min(f64::from(h)),
                ])
            } else {
                Err(EmbedError::window_outside(index, [x, y], (w, h)))
            }
        })
        .collect()
}

fn l2_normalise_rows(v: &mut [f32], dims: usize) {
    for row in v.chunks_mut(dims) {
        let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > MIN_NORM {
            row.iter_mut().for_each(|x| *x /= norm);
        }
    }
}

impl Embedder for ClipEmbedder {
    fn identity(&self) -> &EmbedderIdentity {
        &self.identity
    }

    /// The validity mask is not consulted: the window set is laid inside the imaged
    /// area by its builder, and CLIP embeds the pixels it is given.
    fn embed_windows(&self, image: &NorthUpImage, windows: &WindowSpec) -> EmbedResult<Vec<f32>> {
        let boxes = window_boxes(image, windows)?;
        let s = self.shape.image_size as u32;
        let per = 3 * (s as usize).pow(2);
        let mut pixels = vec![0f32; boxes.len() * per];
        self.in_pool(|| {
            pixels
                .par_chunks_mut(per)
                .zip(boxes.par_iter())
                .for_each(|(dst, &b)| {
                    let win = preprocess::resize_bicubic_box(&image.rgb, b, s, s);
                    preprocess::normalize_to(&win, CLIP_MEAN, CLIP_STD, dst);
                })
        });
        Ok(self.embed_pixels(&pixels, boxes.len())?)
    }
}
