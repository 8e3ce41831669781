//! The embedders `embedmatch-prep` can run, and how each wants its imagery.

use super::cheap::{ColourStatsEmbedder, TEST_COLOUR_NAME};
use super::settings::{DEFAULT_WINDOW_M, DENSE_DEFAULT_WINDOW_M};
use super::PrepError;
use candle_core::Device;
use embedmatch_embed::clip::{
    ClipEmbedder, ClipOptions, ComputeDtype, HOW_TO_GET_WEIGHTS, WEIGHTS_CACHE_FILE,
};
use embedmatch_embed::effnet::{EffnetConfig, EffnetEmbedder, DEFAULT_WEIGHTS_PATH};
use embedmatch_embed::weights::resolve_weights_path;
use embedmatch_embed::Embedder;
use std::path::{Path, PathBuf};

/// Render GSD of per-window embedders when none is given (the resolution the
/// throughput figures are quoted at).
pub const DEFAULT_PER_WINDOW_GSD_M: f64 = 0.25;
/// Windows per call of a per-window embedder: enough for full model batches, few
/// enough that progress moves.
pub const PER_WINDOW_CALL: usize = 256;

/// An embedder by its command-line name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EmbedderChoice {
    /// Dense EfficientNet-Lite0: one forward pass per band, pooled per window.
    EffnetLite0,
    /// CLIP ViT-B/32 (the paper's model): each window cropped and embedded.
    ClipVitB32,
    /// Colour and gradient statistics: for testing prep itself, not for alignment.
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
    pub const ALL: [EmbedderChoice; 3] = [
        EmbedderChoice::EffnetLite0,
        EmbedderChoice::ClipVitB32,
        EmbedderChoice::TestColour,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EmbedderChoice::EffnetLite0 => "effnet-lite0",
            EmbedderChoice::ClipVitB32 => "clip-vit-b32",
            EmbedderChoice::TestColour => TEST_COLOUR_NAME,
        }
    }

    /// Window side when `--window-m` is not given: 8 m for the dense embedder
    /// (see [`DENSE_DEFAULT_WINDOW_M`]), the paper's 16 m otherwise.
    pub fn default_window_m(self) -> f64 {
        match self {
            EmbedderChoice::EffnetLite0 => DENSE_DEFAULT_WINDOW_M,
            EmbedderChoice::ClipVitB32 | EmbedderChoice::TestColour => DEFAULT_WINDOW_M,
        }
    }

    /// Loads the embedder from `weights` (None: its default file under
    /// `cache/models/`), working at `gsd_m` (None: its own default).
    pub fn load(
        self,
        weights: Option<&Path>,
        gsd_m: Option<f64>,
    ) -> Result<LoadedEmbedder, PrepError> {
        self.load_with(weights, gsd_m, false)
    }

    /// As [`Self::load`]; with `bf16`, CLIP computes in bf16 on AMX tiles
    /// (refused for the other embedders and on CPUs without AMX-BF16).
    pub fn load_with(
        self,
        weights: Option<&Path>,
        gsd_m: Option<f64>,
        bf16: bool,
    ) -> Result<LoadedEmbedder, PrepError> {
        if bf16 && self != EmbedderChoice::ClipVitB32 {
            return Err(PrepError::Embedder(format!(
                "--bf16 is for clip-vit-b32, not {}",
                self.name()
            )));
        }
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
            EmbedderChoice::EffnetLite0 => load_effnet(weights, gsd_m),
            EmbedderChoice::ClipVitB32 => load_clip(weights, gsd_m, bf16),
        }
    }
}

/// The dense model at `gsd_m` (its working GSD; default its own), with the context
/// it adds around its own tiles added around every band too, so that band seams
/// see the same context as the model's internal tile seams.
fn load_effnet(weights: Option<&Path>, gsd_m: Option<f64>) -> Result<LoadedEmbedder, PrepError> {
    let path = weights.map_or_else(|| PathBuf::from(DEFAULT_WEIGHTS_PATH), Path::to_path_buf);
    if !path.is_file() {
        return Err(PrepError::EffnetWeightsMissing { path });
    }
    let defaults = EffnetConfig::default();
    let config = EffnetConfig {
        working_gsd_m: gsd_m.unwrap_or(defaults.working_gsd_m),
        ..defaults
    };
    let profile = EmbedderProfile {
        gsd_m: config.working_gsd_m,
        context_m: config.halo_px as f64 * config.working_gsd_m,
        windows_per_call: None,
    };
    let embedder = EffnetEmbedder::load(&path, config, &Device::Cpu)
        .map_err(|e| PrepError::Effnet(Box::new(e)))?;
    Ok(LoadedEmbedder {
        embedder: Box::new(embedder),
        profile,
        weights: Some(path),
    })
}

/// CLIP ViT-B/32: each window cropped from the band and embedded on its own, so no
/// context is needed; windows go to the model in batches of [`PER_WINDOW_CALL`] so
/// that progress moves.
fn load_clip(
    weights: Option<&Path>,
    gsd_m: Option<f64>,
    bf16: bool,
) -> Result<LoadedEmbedder, PrepError> {
    let path = resolve_weights_path(weights, WEIGHTS_CACHE_FILE, HOW_TO_GET_WEIGHTS)
        .map_err(PrepError::Weights)?;
    let options = ClipOptions {
        dtype: if bf16 {
            ComputeDtype::Bf16
        } else {
            ComputeDtype::F32
        },
        ..ClipOptions::default()
    };
    let embedder =
        ClipEmbedder::load_vit_b32(&path, options).map_err(|e| PrepError::Clip(Box::new(e)))?;
    Ok(LoadedEmbedder {
        embedder: Box::new(embedder),
        profile: EmbedderProfile {
            gsd_m: gsd_m.unwrap_or(DEFAULT_PER_WINDOW_GSD_M),
            context_m: 0.0,
            windows_per_call: Some(PER_WINDOW_CALL),
        },
        weights: Some(path),
    })
}
