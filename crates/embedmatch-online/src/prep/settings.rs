//! What a prep run computes: window, stride, render GSD, context, tiling, storage.
//!
//! Every number here changes the vectors or their layout, so all of them are
//! recorded in the field (see [`PrepSettings::to_json`]) and a resume must agree on
//! every one.

use super::PrepError;
use embedmatch_core::field::StorageDtype;

/// Window side when none is given: the paper's 128 px window of a 512 px frame over
/// a 64 m footprint (Karbowski et al., §3).
pub const DEFAULT_WINDOW_M: f64 = 16.0;
/// Window side when none is given for the dense embedder. Its block-10 features
/// already see ~50 m of context each, so pooling them over the paper's 16 m
/// window only blurs the MEA peak: on procedural two-season scenes (`embedmatch
/// eval --refine-scale 0.05`, 150 frames) 8 m windows align 37 % / 58 % of
/// autumn frames within 1 m where 16 m windows align 17 % / 35 %, and 97 % of
/// same-season frames where 16 m align 83 %; 24 m and 32 m are worse still,
/// 4 m (one feature cell) no better and harder to accept reliably.
pub const DENSE_DEFAULT_WINDOW_M: f64 = 8.0;
/// Stride when none is given: the paper's 32 px stride on the same frame.
pub const DEFAULT_STRIDE_M: f64 = 4.0;
/// Region tile side when none is given; at a 4 m stride a tile is 256×256 cells.
pub const DEFAULT_TILE_M: f64 = 1024.0;
/// The paper's window is a quarter of the frame's ground width (128 of 512 px).
pub const WINDOW_FRACTION_OF_FRAME: f64 = 0.25;
/// The paper's stride is a sixteenth of the frame's ground width (32 of 512 px).
pub const STRIDE_FRACTION_OF_FRAME: f64 = 1.0 / 16.0;
/// A window narrower than this many rendered pixels carries too little image to embed.
pub const MIN_WINDOW_PX: f64 = 8.0;
/// Fewest cells along a tile side: bilinear sampling needs 2, and smaller tiles
/// are all overhead.
pub const MIN_TILE_CELLS: usize = 4;
/// Most cells along a tile side, so that one tile file stays a manageable size.
pub const MAX_TILE_CELLS: usize = 4096;
/// A cell holds an embedding only when at least this fraction of its window is
/// imaged. Below 1 so that the few-pixel seams between abutting basemap tiles do
/// not punch lines of holes into a mosaic.
pub const MIN_WINDOW_COVERAGE: f64 = 0.9;
/// Tolerance when turning a length in metres into a whole number of strides.
const CELL_COUNT_TOLERANCE: f64 = 1e-9;

/// The geometry and storage of a prep run.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepSettings {
    /// Ground side of each embedded window, metres.
    pub window_m: f64,
    /// Distance between neighbouring window centres (the field's cell), metres.
    pub stride_m: f64,
    /// Ground sample distance the imagery is rendered at before embedding.
    pub gsd_m: f64,
    /// Imagery rendered around each band beyond its outermost windows, metres: the
    /// context a dense model needs so that band seams do not change its features.
    pub context_m: f64,
    /// Side of a region tile, metres (a whole number of strides).
    pub tile_m: f64,
    pub dtype: StorageDtype,
    /// See [`MIN_WINDOW_COVERAGE`].
    pub min_window_coverage: f64,
    /// A per-window model computed in bf16 (CLIP on AMX tiles): the vectors
    /// move by ~1e-3, so a resume must agree on it.
    pub bf16: bool,
    /// The tallest band the embedder takes in one forward pass (a dense model's
    /// tile plus halos), metres: bands are cut as tall as fit it and of equal
    /// height, so that a tile has as few band margins as its model allows.
    /// `None`: bands of four margins. Not a recorded setting: the embedder's
    /// identity implies it, and the band height is part of the resume key.
    pub max_band_m: Option<f64>,
}

impl PrepSettings {
    /// Settings with the paper's window and stride and the given render GSD.
    pub fn new(gsd_m: f64) -> Self {
        Self {
            window_m: DEFAULT_WINDOW_M,
            stride_m: DEFAULT_STRIDE_M,
            gsd_m,
            context_m: 0.0,
            max_band_m: None,
            tile_m: DEFAULT_TILE_M,
            dtype: StorageDtype::F16,
            min_window_coverage: MIN_WINDOW_COVERAGE,
            bf16: false,
        }
    }

    /// Checks that the numbers describe a computable field.
    pub fn validate(&self) -> Result<(), PrepError> {
        let bad = |what: String| Err(PrepError::Settings(what));
        let positive = |name: &str, v: f64| -> Result<(), PrepError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PrepError::Settings(format!(
                    "{name} must be a positive number of metres, got {}",
                    embedmatch_core::numfmt::Shown(v)
                )))
            }
        };
        positive("--window-m", self.window_m)?;
        positive("--stride-m", self.stride_m)?;
        positive("--gsd", self.gsd_m)?;
        positive("--tile-m", self.tile_m)?;
        if self.stride_m > self.window_m {
            return bad(format!(
                "--stride-m {} is larger than --window-m {}: windows would leave gaps between them",
                self.stride_m, self.window_m
            ));
        }
        if self.window_m / self.gsd_m < MIN_WINDOW_PX {
            return bad(format!(
                "a {} m window is only {:.1} px at {} m/px; use a finer --gsd or a larger --window-m (at least {MIN_WINDOW_PX} px)",
                self.window_m,
                self.window_m / self.gsd_m,
                self.gsd_m
            ));
        }
        if !(self.context_m.is_finite() && self.context_m >= 0.0) {
            return bad(format!(
                "context {} m must be zero or positive",
                self.context_m
            ));
        }
        if !(self.min_window_coverage > 0.0 && self.min_window_coverage <= 1.0) {
            return bad(format!(
                "minimum window coverage {} must be in (0, 1]",
                self.min_window_coverage
            ));
        }
        let cells = self.tile_m / self.stride_m;
        if (cells - cells.round()).abs() > CELL_COUNT_TOLERANCE * cells.max(1.0) {
            return bad(format!(
                "--tile-m {} is not a whole number of strides ({} m)",
                self.tile_m, self.stride_m
            ));
        }
        let cells = cells.round() as usize;
        if !(MIN_TILE_CELLS..=MAX_TILE_CELLS).contains(&cells) {
            return bad(format!(
                "--tile-m {} is {cells} strides; a tile must be {MIN_TILE_CELLS} to {MAX_TILE_CELLS} strides",
                self.tile_m
            ));
        }
        Ok(())
    }

    /// Cells along a tile side (valid settings only).
    pub fn tile_cells(&self) -> usize {
        (self.tile_m / self.stride_m).round() as usize
    }

    /// The settings as recorded in a field's provenance.
    pub fn to_json(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut m = serde_json::Map::new();
        m.insert("window_m".into(), self.window_m.into());
        m.insert("stride_m".into(), self.stride_m.into());
        m.insert("gsd_m".into(), self.gsd_m.into());
        m.insert("context_m".into(), self.context_m.into());
        m.insert("tile_m".into(), self.tile_m.into());
        m.insert("dtype".into(), self.dtype.to_string().into());
        // Only when set: fields made before the option keep their settings.
        if self.bf16 {
            m.insert("compute".into(), "bf16".into());
        }
        m.insert(
            "min_window_coverage".into(),
            self.min_window_coverage.into(),
        );
        m
    }
}

/// Window and stride from a camera: the frame's ground width at `altitude_m` above
/// ground for a horizontal field of view of `hfov_deg`, cut as the paper cuts its
/// 512 px frames (window ¼, stride 1/16 of the width). Returns (window, stride).
pub fn window_and_stride_from_camera(
    hfov_deg: f64,
    altitude_m: f64,
) -> Result<(f64, f64), PrepError> {
    if !(hfov_deg.is_finite() && hfov_deg > 0.0 && hfov_deg < 180.0) {
        return Err(PrepError::Settings(format!(
            "--hfov {hfov_deg} must be between 0 and 180 degrees"
        )));
    }
    if !(altitude_m.is_finite() && altitude_m > 0.0) {
        return Err(PrepError::Settings(format!(
            "--altitude {altitude_m} must be a positive number of metres above ground"
        )));
    }
    let width = 2.0 * altitude_m * (0.5 * hfov_deg.to_radians()).tan();
    Ok((
        width * WINDOW_FRACTION_OF_FRAME,
        width * STRIDE_FRACTION_OF_FRAME,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_gives_the_papers_proportions() {
        // 90° at 32 m: a 64 m frame, the paper's 16 m window at a 4 m stride.
        let (w, s) = window_and_stride_from_camera(90.0, 32.0).unwrap();
        assert!((w - 16.0).abs() < 1e-9 && (s - 4.0).abs() < 1e-9, "{w} {s}");
        assert!(window_and_stride_from_camera(0.0, 32.0).is_err());
        assert!(window_and_stride_from_camera(90.0, -1.0).is_err());
    }

    #[test]
    fn nonsense_settings_are_refused() {
        let ok = PrepSettings::new(0.25);
        assert!(ok.validate().is_ok());
        let cases = [
            PrepSettings {
                stride_m: 20.0,
                ..ok.clone()
            },
            PrepSettings {
                window_m: 0.0,
                ..ok.clone()
            },
            PrepSettings {
                stride_m: f64::NAN,
                ..ok.clone()
            },
            PrepSettings {
                gsd_m: 4.0,
                ..ok.clone()
            },
            PrepSettings {
                tile_m: 1026.0,
                ..ok.clone()
            },
            PrepSettings {
                tile_m: 8.0,
                ..ok.clone()
            },
        ];
        for c in cases {
            assert!(c.validate().is_err(), "{c:?} accepted");
        }
    }
}
