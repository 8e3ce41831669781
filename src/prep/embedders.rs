//! The embedders `embedmatch-prep` can run, and how each wants its imagery.

use super::cheap::{ColourStatsEmbedder, TEST_COLOUR_NAME};
use super::PrepError;
use crate::embed::Embedder;
use std::path::{Path, PathBuf};

/// Render GSD of per-window embedders when none is given (the resolution the
/// throughput figures are quoted at).
pub const DEFAULT_PER_WINDOW_GSD_M: f64 = 0.25;
/// Windows per call of a per-window embedder: enough for full model batches, few
/// enough that progress moves.
pub const PER_WINDOW_CALL: usize = 256;

/// An embedder by its command-line name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EmbedderChoice {
    /// Dense EfficientNet-Lite0: one forward pass per band, pooled per window.
    #[value(name = "effnet-lite0")]
    EffnetLite0,
    /// CLIP ViT-B/32 (the paper's model): each window cropped and embedded.
    #[value(name = "clip-vit-b32")]
    ClipVitB32,
    /// Colour and gradient statistics: for testing prep itself, not for alignment.
    #[value(name = "test-colour", hide = true)]
    TestColour,
}

/// How an embedder wants its imagery rendered and its windows batched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbedderProfile {
    /// The render GSD the embedder works at.
    pub gsd_m: f64,
    /// Imagery around each band beyond its windows: a dense model's context.
    pub context_m: f64,
    /// Windows per call (`None`: a whole band in one call).
    pub windows_per_call: Option<usize>,
}

pub struct LoadedEmbedder {
    pub embedder: Box<dyn Embedder>,
    pub profile: EmbedderProfile,
    /// The weights file used, if any.
    pub weights: Option<PathBuf>,
}

impl EmbedderChoice {
    pub fn name(self) -> &'static str {
        match self {
            EmbedderChoice::EffnetLite0 => "effnet-lite0",
            EmbedderChoice::ClipVitB32 => "clip-vit-b32",
            EmbedderChoice::TestColour => TEST_COLOUR_NAME,
        }
    }

    /// Loads the embedder from `weights` (None: its default file under
    /// `cache/models/`), working at `gsd_m` (None: its own default).
    pub fn load(
        self,
        weights: Option<&Path>,
        gsd_m: Option<f64>,
    ) -> Result<LoadedEmbedder, PrepError> {
        match self {
            EmbedderChoice::TestColour => Ok(LoadedEmbedder {
                embedder: Box::new(ColourStatsEmbedder::new()),
                profile: EmbedderProfile {
                    gsd_m: gsd_m.unwrap_or(DEFAULT_PER_WINDOW_GSD_M),
                    context_m: 0.0,
                    windows_per_call: None,
                },
                weights: None,
            }),
            EmbedderChoice::EffnetLite0 | EmbedderChoice::ClipVitB32 => {
                let _ = weights;
                Err(PrepError::Embedder(format!(
                    "{} is not built into this version of embedmatch",
                    self.name()
                )))
            }
        }
    }
}
