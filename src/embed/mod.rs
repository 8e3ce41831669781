//! Embedders: a north-up raster at a known ground sample distance and a grid of
//! square windows in metres in, one L2-normalised vector per window out.
//!
//! Two kinds share the one trait (DESIGN.md §2, "Embedders"): per-window models
//! (CLIP ViT-B/32, the paper's) crop and embed each window, dense models
//! (EfficientNet-Lite0) run once over the raster and pool their feature map per
//! window.

use serde::{Deserialize, Serialize};

/// What produced a set of embeddings; recorded in every field so that a frame is
/// never compared with vectors from another model or preprocessing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EmbedderIdentity {
    /// e.g. `clip-vit-b32`, `effnet-lite0`, `synthetic`.
    pub name: String,
    pub dims: usize,
    /// SHA-256 (hex) of the weights file the model was loaded from.
    pub weights_sha256: String,
    /// Everything about input preparation that changes the vectors (resize filter,
    /// normalisation, feature layer, working GSD), in a stable textual form.
    pub preprocessing: String,
}

#[cfg(test)]
impl EmbedderIdentity {
    /// An identity that only has a name (and 112 dims): what rules keyed by
    /// embedder name look at.
    pub(crate) fn named(name: &str) -> EmbedderIdentity {
        EmbedderIdentity {
            name: name.into(),
            dims: 112,
            weights_sha256: String::new(),
            preprocessing: String::new(),
        }
    }
}

/// A north-up RGB raster at a known ground sample distance, with an optional
/// validity mask (pixels outside the imaged area of a rectified frame, nodata).
#[derive(Clone, Debug)]
pub struct NorthUpImage {
    pub rgb: image::RgbImage,
    /// Metres per pixel, the same along x and y.
    pub gsd_m: f64,
    /// Non-zero where the pixel is imaged; `None` when every pixel is.
    pub valid: Option<image::GrayImage>,
}

/// Square windows on a [`NorthUpImage`], in metres from its top-left corner
/// (x right = east, y down = south).
#[derive(Clone, Debug, PartialEq)]
pub struct WindowSpec {
    pub side_m: f64,
    pub centres_m: Vec<[f64; 2]>,
}

#[derive(Debug, thiserror::Error)]
pub enum EmbedError {
    #[error(
        "window {index} at ({x:.1} m, {y:.1} m) does not fit inside the {width}×{height} px image"
    )]
    WindowOutside {
        index: usize,
        x: f64,
        y: f64,
        width: u32,
        height: u32,
    },
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("model: {0}")]
    Model(String),
}

/// A model that turns image windows into unit vectors.
pub trait Embedder: Send + Sync {
    fn identity(&self) -> &EmbedderIdentity;

    /// One L2-normalised vector per window, concatenated: `windows.len() × dims`.
    fn embed_windows(
        &self,
        image: &NorthUpImage,
        windows: &WindowSpec,
    ) -> Result<Vec<f32>, EmbedError>;
}

pub mod amx;
pub mod clip;
pub mod effnet;
pub mod pool;
pub mod preprocess;
pub mod projection;
pub mod torch_pickle;
pub mod weights;

/// gemm's threading for a product on the current rayon pool: all its threads,
/// or none when there is one.
pub(crate) fn gemm_parallelism() -> gemm::Parallelism {
    match rayon::current_num_threads() {
        0 | 1 => gemm::Parallelism::None,
        n => gemm::Parallelism::Rayon(n),
    }
}
