//! Synthetic worlds for tests, benchmarks and the demo: smooth random embedding
//! fields, frames sampled from them with controllable noise, occlusion and domain
//! shift, and the robustness run built on both. Library code outside tests, tools
//! and the demo does not depend on this module.

pub mod appearance;
pub mod eval;
pub mod flight;
pub mod fly;
mod frame;
pub mod robustness;
pub mod scene;
pub mod suite;
pub mod world;

pub use embedmatch_core::field::RandomField;
pub use frame::{DomainShift, FrameNoise, FrameSynth};

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid synthetic setting: {0}")]
    Invalid(String),
    #[error(transparent)]
    Field(#[from] embedmatch_core::field::FieldError),
    #[error(transparent)]
    Windows(#[from] embedmatch_core::mea::WindowSetError),
}
