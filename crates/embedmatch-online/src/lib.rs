//! Flight-time alignment: a frame and a pose prior in, a corrected position with a
//! confidence out.
//!
//! An [`Aligner`] holds the field and the embedder that made it, loaded once and
//! checked against each other (DESIGN.md §2: a frame is never compared with vectors
//! from another model or preprocessing). Per frame it rectifies the image to
//! north-up nadir, lays the field's windows where the rectified frame is imaged,
//! embeds them, and maximises MEA over the e_max disk around the prior; optionally
//! it also searches heading and altitude scale, since an IMU heading and a
//! barometric altitude are each off by a little. The CLI (`embedmatch align`) and
//! the JSON-lines stream are thin layers over this module.

pub mod prep;
pub mod slam;

mod aligner;
mod calibration;
mod embedders;
mod field_handle;
pub mod mavlink;
mod refine;
mod report;
mod request;
pub mod rule_file;
pub mod stream;
pub mod window_weights;

pub use aligner::{Aligner, AlignerSettings, OnlineFix, StageTimings, DEFAULT_EMAX_M};
pub use calibration::{accept_rule_for, loop_rule_for, CalibratedRule, CALIBRATED_RULES};
pub use embedders::{check_identity, load_embedder_for, EmbedderOptions, LoadedEmbedder};
pub use field_handle::LoadedField;
pub use refine::{RefineSpec, MAX_REFINE_HEADING_DEG, MAX_REFINE_SCALE};
pub use report::{ConfidenceReport, FixReport, TimingsReport, TraceReport};
pub use request::{AlignRequest, FrameInput, Lens, PriorInput, RequestParts};

use embedmatch_core::align::AlignError;
use embedmatch_core::camera::exif::ExifError;
use embedmatch_core::camera::CameraError;
use embedmatch_core::field::FieldError;
use embedmatch_core::geo::CrsError;
use embedmatch_core::geom::coordinate_text;
use embedmatch_core::mea::WindowSetError;
use embedmatch_embed::EmbedError;

#[derive(Debug, thiserror::Error)]
pub enum OnlineError {
    #[error("{0}")]
    Field(#[from] FieldError),
    #[error(
        "the field was made by a different embedder: {what} differs (field: {field}; loaded model: {loaded})"
    )]
    EmbedderMismatch {
        what: &'static str,
        field: String,
        loaded: String,
    },
    #[error(
        "the field was made by embedder {name:?}, which this build cannot load (it loads: {known})"
    )]
    UnknownEmbedder { name: String, known: String },
    #[error("embedder: {0}")]
    Embed(#[from] EmbedError),
    /// The embedder's vectors refused by the frame's window set.
    #[error("embedder: model: {0}")]
    Vectors(#[source] WindowSetError),
    #[error(transparent)]
    Projection(#[from] embedmatch_embed::projection::ProjectionError),
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
    #[error("no coverage at ({}, {}): {detail}; the frame is outside the field or over missing tiles", coordinate_text(*.x), coordinate_text(*.y))]
    NoCoverage { x: f64, y: f64, detail: String },
    #[error("alignment: {0}")]
    Align(#[source] AlignError),
    #[error("invalid request: {0}")]
    InvalidRequest(String),
    #[error("invalid request: not a valid request: {0}")]
    RequestJson(#[source] serde_json::Error),
    #[error("CRS: {0}")]
    Crs(#[from] CrsError),
    #[error("frame {source_name}: {what}")]
    Frame { source_name: String, what: String },
    #[error("frame {source_name}: cannot read: {source}")]
    FrameRead {
        source_name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("frame {source_name}: cannot read {len} bytes at offset {offset}: {source}")]
    FrameSpan {
        source_name: String,
        len: u64,
        offset: u64,
        #[source]
        source: std::io::Error,
    },
    #[error("frame {source_name}: not a readable image: {source}")]
    FrameImage {
        source_name: String,
        #[source]
        source: image::ImageError,
    },
    #[error("frame {source_name}: {source}")]
    FrameExif {
        source_name: String,
        #[source]
        source: ExifError,
    },
}

impl OnlineError {
    /// A short machine-readable class of the error, for stream error lines.
    pub fn kind(&self) -> &'static str {
        match self {
            OnlineError::Field(_) => "field",
            OnlineError::EmbedderMismatch { .. } | OnlineError::UnknownEmbedder { .. } => {
                "embedder_mismatch"
            }
            OnlineError::Embed(_) | OnlineError::Vectors(_) | OnlineError::Projection(_) => "embed",
            OnlineError::Camera(_) => "camera",
            OnlineError::NoCoverage { .. } => "no_coverage",
            OnlineError::Align(_) => "align",
            OnlineError::InvalidRequest(_) | OnlineError::RequestJson(_) => "invalid_request",
            OnlineError::Crs(_) => "crs",
            OnlineError::Frame { .. }
            | OnlineError::FrameRead { .. }
            | OnlineError::FrameSpan { .. }
            | OnlineError::FrameImage { .. }
            | OnlineError::FrameExif { .. } => "frame",
        }
    }
}

impl From<AlignError> for OnlineError {
    fn from(e: AlignError) -> Self {
        match e {
            AlignError::NoCoverage { x, y } => OnlineError::NoCoverage {
                x,
                y,
                detail: "MEA is not available anywhere inside e_max".into(),
            },
            other => OnlineError::Align(other),
        }
    }
}
