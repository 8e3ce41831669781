//! The embedder a field records, loaded for the frame side, and the identity check
//! that refuses any other.

use super::OnlineError;
use candle_core::Device;
use embedmatch_embed::clip::{self, ComputeDtype};
use embedmatch_embed::effnet::{self, EffnetConfig, Tap, Tiling};
use embedmatch_embed::projection::{self, ProjectedEmbedder, Projection, ProjectionError};
use embedmatch_embed::registry::{self, EmbedderKind, LoadOptions};
use embedmatch_embed::{Embedder, EmbedderIdentity};
use std::path::PathBuf;

/// Embedders this build can load for alignment, by identity name.
pub const LOADABLE_EMBEDDERS: &[&str] = &[effnet::EMBEDDER_NAME, clip::CLIP_VIT_B32_NAME];

/// Where the weights are and which device runs the model.
#[derive(Clone, Debug)]
pub struct EmbedderOptions {
    /// Weights file; `None`: the embedder's default path under `cache/models/`.
    pub weights: Option<PathBuf>,
    /// Season projection file, for a field prepared through one; `None`: the
    /// file named by its hash under `cache/models/projections/`.
    pub projection: Option<PathBuf>,
    pub device: Device,
    /// Precision of a per-window model's forward pass (CLIP; bf16 needs
    /// AMX-BF16). The field's identity does not change with it: the vectors
    /// agree to ~1e-3.
    pub clip_dtype: ComputeDtype,
}

impl Default for EmbedderOptions {
    fn default() -> Self {
        Self {
            weights: None,
            projection: None,
            device: Device::Cpu,
            clip_dtype: ComputeDtype::F32,
        }
    }
}

/// An embedder with the rectification scale it works at.
pub struct LoadedEmbedder {
    pub embedder: Box<dyn Embedder>,
    /// The GSD the model resamples every raster to; rectifying straight to it
    /// saves a resampling pass. `None`: rectify at the frame's own GSD.
    pub working_gsd_m: Option<f64>,
    /// Period (metres) of the model's feature lattice on the ground, for a model
    /// whose features are computed on a strided lattice anchored at the raster's
    /// corner (a CNN): see [`crate::AlignerSettings::phase_lock`].
    pub feature_period_m: Option<f64>,
}

/// Loads the embedder that produced `identity` — the model, and the season
/// projection if the field went through one — and checks that it reproduces that
/// identity exactly (same weights hash, same preprocessing, same projection).
pub fn load_embedder_for(
    identity: &EmbedderIdentity,
    options: &EmbedderOptions,
) -> Result<LoadedEmbedder, OnlineError> {
    let loaded = match projection::split_identity(&identity.preprocessing) {
        None => {
            if let Some(p) = &options.projection {
                return Err(ProjectionError::File {
                    path: p.display().to_string(),
                    detail: "given, but the field was prepared without a season projection".into(),
                }
                .into());
            }
            load_model(&identity.name, &identity.preprocessing, options)?
        }
        Some((inner, sha)) => {
            let mut loaded = load_model(&identity.name, inner, options)?;
            let path = options
                .projection
                .clone()
                .unwrap_or_else(|| projection::default_path(sha));
            if !path.is_file() {
                return Err(ProjectionError::File {
                    path: path.display().to_string(),
                    detail: format!(
                        "not found; the field was prepared through season projection {sha} \
                         (give its file with --projection)"
                    ),
                }
                .into());
            }
            let (p, file_sha) = Projection::load(&path)?;
            if file_sha != sha {
                return Err(OnlineError::EmbedderMismatch {
                    what: "season projection",
                    field: format!("SHA-256 {sha}"),
                    loaded: format!("{} has SHA-256 {file_sha}", path.display()),
                });
            }
            loaded.embedder = Box::new(ProjectedEmbedder::new(loaded.embedder, p, &file_sha)?);
            loaded
        }
    };
    check_identity(identity, loaded.embedder.identity())?;
    Ok(loaded)
}

/// The model `name` configured as `preprocessing` spells it, through the one
/// registry that prep loads models with too.
fn load_model(
    name: &str,
    preprocessing: &str,
    options: &EmbedderOptions,
) -> Result<LoadedEmbedder, OnlineError> {
    let kind = EmbedderKind::from_name(name)
        .filter(|k| k.aligns())
        .ok_or_else(|| OnlineError::UnknownEmbedder {
            name: name.to_string(),
            known: LOADABLE_EMBEDDERS.join(", "),
        })?;
    let effnet = match kind {
        EmbedderKind::EffnetLite0 => effnet_config_from(preprocessing)?,
        _ => EffnetConfig::default(),
    };
    let model = registry::load(
        kind,
        &LoadOptions {
            weights: options.weights.clone(),
            effnet,
            per_window_gsd_m: None,
            clip_dtype: options.clip_dtype,
            device: options.device.clone(),
        },
    )
    .map_err(|e| OnlineError::Embed(e.into()))?;
    Ok(LoadedEmbedder {
        embedder: model.embedder,
        // A per-window model's frame is rectified at the GSD the field's windows
        // were rendered at (`LoadedField::source_gsd_m`), a dense model's at its
        // working GSD.
        working_gsd_m: (!kind.per_window()).then_some(model.gsd_m),
        feature_period_m: model.feature_period_m,
    })
}

/// Refuses a model whose vectors are not comparable with the field's, naming the
/// first part of the identity that differs.
pub fn check_identity(
    field: &EmbedderIdentity,
    loaded: &EmbedderIdentity,
) -> Result<(), OnlineError> {
    let mismatch = |what: &'static str, f: &str, l: &str| {
        Err(OnlineError::EmbedderMismatch {
            what,
            field: f.to_string(),
            loaded: l.to_string(),
        })
    };
    if field.name != loaded.name {
        return mismatch("embedder name", &field.name, &loaded.name);
    }
    if field.dims != loaded.dims {
        return mismatch(
            "vector length",
            &field.dims.to_string(),
            &loaded.dims.to_string(),
        );
    }
    if field.weights_sha256 != loaded.weights_sha256 {
        return mismatch(
            "weights SHA-256",
            &field.weights_sha256,
            &loaded.weights_sha256,
        );
    }
    if field.preprocessing != loaded.preprocessing {
        return mismatch("preprocessing", &field.preprocessing, &loaded.preprocessing);
    }
    Ok(())
}

/// The dense embedder's configuration as its identity spells it (feature taps,
/// working GSD, tile and halo), so that a field prepared with non-default settings
/// is matched by the same settings; the identity check afterwards confirms it.
fn effnet_config_from(preprocessing: &str) -> Result<EffnetConfig, OnlineError> {
    let bad = |what: &str| OnlineError::EmbedderMismatch {
        what: "preprocessing",
        field: preprocessing.to_string(),
        loaded: format!("cannot read the {what} from it"),
    };
    let mut config = EffnetConfig::default();
    for part in preprocessing.split(';').map(str::trim) {
        if let Some(version) = part.strip_prefix('v').and_then(|v| v.parse::<u32>().ok()) {
            config.tiling = Tiling::of_recipe_version(version)
                .ok_or_else(|| bad("recipe version (this build knows v1 and v2)"))?;
        } else if let Some(rest) = part.strip_prefix("gsd ") {
            let v = rest
                .split_whitespace()
                .next()
                .and_then(|t| t.parse::<f64>().ok())
                .ok_or_else(|| bad("working GSD"))?;
            config.working_gsd_m = v;
        } else if let Some(rest) = part.strip_prefix("taps ") {
            config.taps = rest
                .split('+')
                .map(|t| Tap::parse(t.trim()))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| bad("feature taps"))?;
        } else if let Some(rest) = part.strip_prefix("tile ") {
            let nums: Vec<usize> = rest
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            let [tile, halo] = nums[..] else {
                return Err(bad("tile and halo"));
            };
            config.tile_px = tile;
            config.halo_px = halo;
        }
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(name: &str, sha: &str) -> EmbedderIdentity {
        EmbedderIdentity {
            name: name.into(),
            dims: 8,
            weights_sha256: sha.into(),
            preprocessing: "p".into(),
        }
    }

    #[test]
    fn identity_check_names_what_differs() {
        let a = id("effnet-lite0", "aa");
        assert!(check_identity(&a, &a.clone()).is_ok());
        let e = check_identity(&a, &id("effnet-lite0", "bb")).unwrap_err();
        assert!(e.to_string().contains("weights SHA-256"), "{e}");
        let e = check_identity(&a, &id("clip-vit-b32", "aa")).unwrap_err();
        assert!(e.to_string().contains("embedder name"), "{e}");
    }

    #[test]
    fn unknown_embedders_are_refused() {
        let e = load_embedder_for(&id("synthetic", "00"), &EmbedderOptions::default());
        assert!(matches!(e, Err(OnlineError::UnknownEmbedder { .. })));
    }

    #[test]
    fn effnet_settings_are_read_from_the_identity() {
        let default = EffnetConfig::default();
        // The default identity text, as the embedder writes it, round-trips.
        let p = "v1; rgb (x-127)/128; tf-same padding; gsd 0.2500 m/px (triangle resample); \
                 taps block10+head; window mean by integral image, validity-weighted, \
                 l2 per tap, concatenated; tile 256 px halo 64 px";
        let c = effnet_config_from(p).unwrap();
        assert_eq!(c.working_gsd_m, 0.25);
        assert_eq!(c.taps, vec![Tap::Block(10), Tap::Head]);
        assert_eq!((c.tile_px, c.halo_px), (256, 64));
        assert_eq!(c.tiling, Tiling::Stepped, "v1 cuts tiles from the origin");
        let v2 = effnet_config_from(&p.replacen("v1;", "v2;", 1)).unwrap();
        assert_eq!(v2.tiling, Tiling::Balanced);
        let e = effnet_config_from(&p.replacen("v1;", "v9;", 1)).unwrap_err();
        assert!(e.to_string().contains("recipe version"), "{e}");
        assert_ne!(c, default);
        assert!(effnet_config_from("gsd x m/px").is_err());
        assert!(effnet_config_from("taps block99").is_err());
    }
}
