//! The embedders `embedmatch-prep` can run (through the one registry,
//! `embedmatch_embed::registry`), and how each wants its imagery.

use super::settings::{DEFAULT_WINDOW_M, DENSE_DEFAULT_WINDOW_M};
use super::PrepError;
use embedmatch_embed::clip::ComputeDtype;
use embedmatch_embed::effnet::EffnetConfig;
use embedmatch_embed::registry::{self, LoadOptions};
use embedmatch_embed::Embedder;
use std::path::{Path, PathBuf};

pub use embedmatch_embed::registry::{EmbedderKind, DEFAULT_PER_WINDOW_GSD_M, PER_WINDOW_CALL};

/// How an embedder wants its imagery rendered and its windows batched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbedderProfile {
    /// The render GSD the embedder works at.
    pub gsd_m: f64,
    /// Imagery around each band beyond its windows: a dense model's context.
    pub context_m: f64,
    /// Windows per call (`None`: a whole band in one call).
    pub windows_per_call: Option<usize>,
    /// The tallest band a dense model embeds in one forward, metres.
    pub max_band_m: Option<f64>,
}

pub struct LoadedEmbedder {
    pub embedder: Box<dyn Embedder>,
    pub profile: EmbedderProfile,
    /// The weights file used, if any.
    pub weights: Option<PathBuf>,
}

/// Window side when `--window-m` is not given: 8 m for the dense embedder (see
/// [`DENSE_DEFAULT_WINDOW_M`]), the paper's 16 m otherwise.
pub fn default_window_m(kind: EmbedderKind) -> f64 {
    match kind {
        EmbedderKind::EffnetLite0 => DENSE_DEFAULT_WINDOW_M,
        EmbedderKind::ClipVitB32 | EmbedderKind::TestColour => DEFAULT_WINDOW_M,
    }
}

/// Loads `kind` from `weights` (None: its default file under `cache/models/`),
/// working at `gsd_m` (None: its own default); with `bf16`, CLIP computes in bf16
/// on AMX tiles (refused for the other embedders and on CPUs without AMX-BF16).
pub fn load_embedder(
    kind: EmbedderKind,
    weights: Option<&Path>,
    gsd_m: Option<f64>,
    bf16: bool,
) -> Result<LoadedEmbedder, PrepError> {
    if bf16 && kind != EmbedderKind::ClipVitB32 {
        return Err(PrepError::Embedder(format!(
            "--bf16 is for clip-vit-b32, not {}",
            kind.name()
        )));
    }
    let defaults = EffnetConfig::default();
    let options = LoadOptions {
        weights: weights.map(Path::to_path_buf),
        effnet: EffnetConfig {
            working_gsd_m: gsd_m.unwrap_or(defaults.working_gsd_m),
            ..defaults
        },
        per_window_gsd_m: gsd_m,
        clip_dtype: if bf16 {
            ComputeDtype::Bf16
        } else {
            ComputeDtype::F32
        },
        ..LoadOptions::default()
    };
    let m = registry::load(kind, &options)?;
    Ok(LoadedEmbedder {
        embedder: m.embedder,
        profile: EmbedderProfile {
            gsd_m: m.gsd_m,
            context_m: m.context_m,
            windows_per_call: m.windows_per_call,
            max_band_m: m.max_forward_m,
        },
        weights: m.weights,
    })
}
