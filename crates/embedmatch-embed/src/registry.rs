//! One place that turns an embedder's name into a loaded model. Prep (which
//! embeds the map), online alignment (which must load the very model a field
//! records) and the command line all load through [`load`], so a model is found,
//! configured and refused the same way everywhere.

use crate::clip::{
    self, ClipEmbedder, ClipError, ClipOptions, ComputeDtype, HOW_TO_GET_WEIGHTS,
    WEIGHTS_CACHE_FILE,
};
use crate::colour_stats::{ColourStatsEmbedder, TEST_COLOUR_NAME};
use crate::effnet::{self, EffnetConfig, EffnetEmbedder, EffnetError, FETCH_HINT};
use crate::weights::{resolve_weights_path, WeightsError};
use crate::Embedder;
use candle_core::Device;
use std::path::PathBuf;

/// Render GSD of per-window embedders when none is given (the resolution the
/// throughput figures are quoted at), metres per pixel.
pub const DEFAULT_PER_WINDOW_GSD_M: f64 = 0.25;
/// Windows per call of a per-window embedder: enough for full model batches, few
/// enough that a long run's progress moves.
pub const PER_WINDOW_CALL: usize = 256;

/// The embedders this build can load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EmbedderKind {
    /// Dense EfficientNet-Lite0: one forward pass per raster, pooled per window.
    EffnetLite0,
    /// CLIP ViT-B/32 (the paper's model): each window cropped and embedded.
    ClipVitB32,
    /// Colour and gradient statistics: for testing prep itself, not for alignment.
    TestColour,
}

impl EmbedderKind {
    pub const ALL: [EmbedderKind; 3] = [
        EmbedderKind::EffnetLite0,
        EmbedderKind::ClipVitB32,
        EmbedderKind::TestColour,
    ];

    /// The name in a field's identity and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            EmbedderKind::EffnetLite0 => effnet::EMBEDDER_NAME,
            EmbedderKind::ClipVitB32 => clip::CLIP_VIT_B32_NAME,
            EmbedderKind::TestColour => TEST_COLOUR_NAME,
        }
    }

    pub fn from_name(name: &str) -> Option<EmbedderKind> {
        EmbedderKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether fields of this embedder can be aligned to (the test embedder's
    /// vectors are not comparable across a change of appearance).
    pub fn aligns(self) -> bool {
        self != EmbedderKind::TestColour
    }

    /// One embedding per window (crop, resize, embed) rather than one dense pass.
    pub fn per_window(self) -> bool {
        self != EmbedderKind::EffnetLite0
    }
}

/// Where the weights are, how the model is configured and what runs it.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Weights file; `None`: the embedder's default file under `cache/models/`.
    pub weights: Option<PathBuf>,
    /// The dense model's configuration (feature taps, working GSD, tiles) — a
    /// field's identity spells the one its vectors came from.
    pub effnet: EffnetConfig,
    /// Render GSD of a per-window model; `None`: [`DEFAULT_PER_WINDOW_GSD_M`].
    pub per_window_gsd_m: Option<f64>,
    /// Precision of a per-window model's forward pass (bf16 needs AMX-BF16).
    pub clip_dtype: ComputeDtype,
    pub device: Device,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            weights: None,
            effnet: EffnetConfig::default(),
            per_window_gsd_m: None,
            clip_dtype: ComputeDtype::F32,
            device: Device::Cpu,
        }
    }
}

/// A loaded model and how it wants its imagery.
pub struct LoadedModel {
    pub kind: EmbedderKind,
    pub embedder: Box<dyn Embedder>,
    /// The weights file used, if any.
    pub weights: Option<PathBuf>,
    /// The GSD the model works at: a dense model resamples every raster to it, a
    /// per-window model renders its windows at it.
    pub gsd_m: f64,
    /// Period (metres) of a dense model's feature lattice on the ground (its
    /// features sit on a strided lattice anchored at the raster's corner).
    pub feature_period_m: Option<f64>,
    /// Imagery a dense model wants around every band beyond its windows, metres:
    /// the context it adds around its own internal tiles.
    pub context_m: f64,
    /// Windows per call (`None`: a whole band in one call).
    pub windows_per_call: Option<usize>,
    /// The tallest raster a dense model embeds in one forward pass, metres (its
    /// tile plus both halos): a band no taller costs no tile seam inside it.
    pub max_forward_m: Option<f64>,
}

/// Why a model could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("EfficientNet-Lite0 weights {} not found; {FETCH_HINT}", path.display())]
    EffnetWeightsMissing { path: PathBuf },
    #[error(transparent)]
    Effnet(Box<EffnetError>),
    #[error(transparent)]
    Weights(WeightsError),
    /// Loading CLIP from the weights file at `path`.
    #[error("{}: {source}", path.display())]
    Clip {
        path: PathBuf,
        #[source]
        source: Box<ClipError>,
    },
    #[error("bf16 compute is for {}, not {}", clip::CLIP_VIT_B32_NAME, .0.name())]
    Bf16NotClip(EmbedderKind),
}

/// Loads `kind` as `options` configure it.
pub fn load(kind: EmbedderKind, options: &LoadOptions) -> Result<LoadedModel, LoadError> {
    if options.clip_dtype == ComputeDtype::Bf16 && kind != EmbedderKind::ClipVitB32 {
        return Err(LoadError::Bf16NotClip(kind));
    }
    match kind {
        EmbedderKind::EffnetLite0 => load_effnet(options),
        EmbedderKind::ClipVitB32 => load_clip(options),
        EmbedderKind::TestColour => Ok(LoadedModel {
            kind,
            embedder: Box::new(ColourStatsEmbedder::new()),
            weights: None,
            gsd_m: options.per_window_gsd_m.unwrap_or(DEFAULT_PER_WINDOW_GSD_M),
            feature_period_m: None,
            context_m: 0.0,
            windows_per_call: None,
            max_forward_m: None,
        }),
    }
}

/// The dense model, with the context it adds around its own tiles wanted around
/// every band too, so that band seams see the same context as the model's
/// internal tile seams.
fn load_effnet(options: &LoadOptions) -> Result<LoadedModel, LoadError> {
    let path = options
        .weights
        .clone()
        .unwrap_or_else(|| PathBuf::from(effnet::DEFAULT_WEIGHTS_PATH));
    if !path.is_file() {
        return Err(LoadError::EffnetWeightsMissing { path });
    }
    let config = options.effnet.clone();
    let gsd_m = config.working_gsd_m;
    let stride = config
        .taps
        .iter()
        .map(|t| t.lattice().stride_px)
        .max()
        .unwrap_or(1);
    let context_m = config.halo_px as f64 * gsd_m;
    let max_forward_m = (config.tile_px + 2 * config.halo_px) as f64 * gsd_m;
    let model = EffnetEmbedder::load(&path, config, &options.device)
        .map_err(|e| LoadError::Effnet(Box::new(e)))?;
    Ok(LoadedModel {
        kind: EmbedderKind::EffnetLite0,
        embedder: Box::new(model),
        weights: Some(path),
        gsd_m,
        feature_period_m: Some(stride as f64 * gsd_m),
        context_m,
        windows_per_call: None,
        max_forward_m: Some(max_forward_m),
    })
}

/// CLIP ViT-B/32: each window cropped and embedded on its own, so no context is
/// needed; windows go to the model in batches of [`PER_WINDOW_CALL`].
fn load_clip(options: &LoadOptions) -> Result<LoadedModel, LoadError> {
    let path = resolve_weights_path(
        options.weights.as_deref(),
        WEIGHTS_CACHE_FILE,
        HOW_TO_GET_WEIGHTS,
    )
    .map_err(LoadError::Weights)?;
    let clip_options = ClipOptions {
        device: options.device.clone(),
        dtype: options.clip_dtype,
        ..ClipOptions::default()
    };
    let model = ClipEmbedder::load_vit_b32(&path, clip_options).map_err(|e| LoadError::Clip {
        path: path.clone(),
        source: Box::new(e),
    })?;
    Ok(LoadedModel {
        kind: EmbedderKind::ClipVitB32,
        embedder: Box::new(model),
        weights: Some(path),
        gsd_m: options.per_window_gsd_m.unwrap_or(DEFAULT_PER_WINDOW_GSD_M),
        feature_period_m: None,
        context_m: 0.0,
        windows_per_call: Some(PER_WINDOW_CALL),
        max_forward_m: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_none() {
        for k in EmbedderKind::ALL {
            assert_eq!(EmbedderKind::from_name(k.name()), Some(k));
        }
        assert_eq!(EmbedderKind::from_name("resnet"), None);
        assert_eq!(EmbedderKind::EffnetLite0.name(), "effnet-lite0");
    }

    #[test]
    fn missing_weights_and_bf16_elsewhere_are_refused_with_their_reason() {
        let options = LoadOptions {
            weights: Some(PathBuf::from("/nonexistent/lite0.safetensors")),
            ..LoadOptions::default()
        };
        let Err(e) = load(EmbedderKind::EffnetLite0, &options) else {
            panic!("loaded without weights");
        };
        assert!(e.to_string().contains("not found"), "{e}");
        let bf16 = LoadOptions {
            clip_dtype: ComputeDtype::Bf16,
            ..LoadOptions::default()
        };
        let Err(e) = load(EmbedderKind::TestColour, &bf16) else {
            panic!("bf16 accepted for the test embedder");
        };
        assert!(matches!(
            e,
            LoadError::Bf16NotClip(EmbedderKind::TestColour)
        ));
        let m = load(EmbedderKind::TestColour, &LoadOptions::default()).unwrap();
        assert_eq!(m.embedder.identity().name, TEST_COLOUR_NAME);
        assert_eq!(m.gsd_m, DEFAULT_PER_WINDOW_GSD_M);
    }
}
