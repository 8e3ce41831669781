//! Embedders: a north-up raster at a known ground sample distance and a grid of
//! square windows in metres in, one L2-normalised vector per window out.
//!
//! Two kinds share the one trait: per-window models (CLIP ViT-B/32, the paper's)
//! crop and embed each window, dense models (EfficientNet-Lite0) run once over the
//! raster and pool their feature map per window.

pub use embedmatch_core::geom::{NorthUpImage, WindowSpec};
pub use embedmatch_core::EmbedderIdentity;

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
    /// A model finding with no error under it (a feature map of the wrong size).
    #[error("model: {0}")]
    Model(String),
    #[error("model: {0}")]
    Effnet(#[source] Box<effnet::EffnetError>),
    #[error("model: {0}")]
    Clip(#[source] Box<clip::ClipError>),
    /// Loading CLIP from the weights file at `path`.
    #[error("model: {}: {source}", path.display())]
    ClipLoad {
        path: std::path::PathBuf,
        #[source]
        source: Box<clip::ClipError>,
    },
    #[error("model: {0}")]
    Weights(#[source] Box<weights::WeightsError>),
    #[error("model: {0}")]
    Load(#[source] Box<registry::LoadError>),
}

impl EmbedError {
    /// Window `index`, centred at `[x, y]` metres, does not fit the image of
    /// `(width, height)` pixels.
    pub fn window_outside(index: usize, [x, y]: [f64; 2], (width, height): (u32, u32)) -> Self {
        EmbedError::WindowOutside {
            index,
            x,
            y,
            width,
            height,
        }
    }
}

impl From<registry::LoadError> for EmbedError {
    fn from(e: registry::LoadError) -> Self {
        EmbedError::Load(Box::new(e))
    }
}

impl From<weights::WeightsError> for EmbedError {
    fn from(e: weights::WeightsError) -> Self {
        EmbedError::Weights(Box::new(e))
    }
}

/// What embedding work returns: its failures are [`EmbedError`]s (as
/// `candle_core::Result` is to candle's errors).
pub type EmbedResult<T> = Result<T, EmbedError>;

/// A model that turns image windows into unit vectors.
pub trait Embedder: Send + Sync {
    fn identity(&self) -> &EmbedderIdentity;

    /// One L2-normalised vector per window, concatenated: `windows.len() × dims`.
    fn embed_windows(&self, image: &NorthUpImage, windows: &WindowSpec) -> EmbedResult<Vec<f32>>;
}

pub mod amx;
pub mod clip;
pub mod colour_stats;
pub mod effnet;
pub mod pool;
pub mod preprocess;
pub mod projection;
pub mod registry;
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
