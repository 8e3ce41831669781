//! PNG figures of the paper and of the SLAM loop: PCA-RGB of embedding fields
//! (Fig. 3), the MEA surface (Fig. 4), frame outlines over the map (Fig. 5), the
//! optimiser's path over the MEA surface (Fig. 6), MEA per iteration (Fig. 7) and
//! global error against distance flown.
//!
//! Text is drawn with DejaVu Sans embedded in the library (`assets/fonts/`), so
//! figures render the same on a machine with no system fonts. Every figure is
//! drawn into memory and written in one step: a failed figure leaves no file.

mod colour;
mod frames;
pub mod paper;
mod pca;
mod render;
mod series;
mod surface;

pub use colour::{viridis, Colormap};
pub use frames::{plot_frame_outlines, FrameOutline, MapImage};
pub use pca::{field_vectors, plot_pca_panels, FieldVectors, PcaBasis, PcaPanel};
pub use series::{plot_error_vs_distance, plot_mea_per_iteration, ErrorSeries, IterationSeries};
pub use surface::{
    plot_mea_surface, plot_optimiser_path, MeaSurface, OptimiserPath, SurfaceMarker,
};

/// The font family every figure uses (registered on first use).
pub const FONT: &str = "sans-serif";

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("invalid figure input: {0}")]
    Invalid(String),
    #[error("drawing: {0}")]
    Draw(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: PNG encoding: {source}")]
    Encode {
        path: String,
        #[source]
        source: image::ImageError,
    },
    #[error("the embedded font could not be loaded")]
    Font,
}
