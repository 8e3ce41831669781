//! What the simulation runs (`fly`, `eval`, the figures) share: the field and its
//! embedder, the drone-season raster in the field's CRS, the camera, and the part
//! of the map a frame can be taken over; and the one error type of those runs.

use crate::flight::{FlightError, FrameRenderer};
use embedmatch_core::camera::{Camera, CameraError, Intrinsics, Pose};
use embedmatch_core::geo::{Crs, CrsError, Mosaic, MosaicError, OpenOptions, RasterError};
use embedmatch_core::geom::{Extent, Point};
use embedmatch_online::rule_file::{LoadedRuleFile, RuleFileError};
use embedmatch_online::slam::{SlamError, TrajectoryError};
use embedmatch_online::{Aligner, AlignerSettings, EmbedderOptions, OnlineError};
use std::path::{Path, PathBuf};

/// The paper's frame: 512 px wide. At 100 m with this field of view it is 64 m on
/// the ground (0.125 m/px), four 16 m windows across.
pub const DEFAULT_FRAME_PX: u32 = 512;
pub const DEFAULT_HFOV_DEG: f64 = 35.489;
pub const DEFAULT_ALTITUDE_M: f64 = 100.0;
/// Smallest frame the runs render, pixels.
pub const MIN_FRAME_PX: u32 = 64;

/// Why a simulation run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A setting out of its range; `setting` is the name of the spec's field
    /// (`frames`, `prior_frac`), `rule` what it must be and what it was.
    #[error("{setting}{}{rule}", rule_separator(rule))]
    Setting { setting: &'static str, rule: String },
    /// Inputs that do not fit together (no overlap, no CRS, a raster of holes).
    #[error("{0}")]
    Inputs(String),
    /// A step that failed on its cause: `doing` says which (`field F`, `rendering
    /// frame 3`, `writing P`).
    #[error("{doing}")]
    Step {
        doing: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    #[error(transparent)]
    Online(#[from] OnlineError),
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Raster(#[from] RasterError),
    #[error(transparent)]
    Mosaic(#[from] MosaicError),
    #[error(transparent)]
    Flight(#[from] FlightError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    RuleFile(#[from] RuleFileError),
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    #[error(transparent)]
    Slam(#[from] SlamError),
}

/// A rule reads after its setting's name with a space, or directly when it starts
/// with punctuation (`field: empty path`).
pub fn rule_separator(rule: &str) -> &'static str {
    if rule.starts_with([':', ',']) {
        ""
    } else {
        " "
    }
}

impl RunError {
    /// `source` as the cause of the step `doing`.
    pub fn step(
        doing: impl Into<String>,
        source: impl Into<Box<dyn std::error::Error + Send + Sync + 'static>>,
    ) -> RunError {
        RunError::Step {
            doing: doing.into(),
            source: source.into(),
        }
    }

    pub(crate) fn setting(setting: &'static str, rule: impl Into<String>) -> RunError {
        RunError::Setting {
            setting,
            rule: rule.into(),
        }
    }
}

/// Adds the step a failure happened in, as anyhow's `with_context` does.
pub(crate) trait StepContext<T> {
    fn step(self, doing: impl FnOnce() -> String) -> Result<T, RunError>;
}

impl<T, E> StepContext<T> for Result<T, E>
where
    E: std::error::Error + Send + Sync + 'static,
{
    fn step(self, doing: impl FnOnce() -> String) -> Result<T, RunError> {
        self.map_err(|e| RunError::step(doing(), e))
    }
}

/// How far a long run has come: `done` of `total` steps of `what`.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub what: &'static str,
    pub done: usize,
    pub total: usize,
}

/// The simulated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// Flight altitude above ground, metres.
    pub altitude_m: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Frame width and height, pixels (square frames).
    pub frame_px: u32,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            altitude_m: DEFAULT_ALTITUDE_M,
            hfov_deg: DEFAULT_HFOV_DEG,
            frame_px: DEFAULT_FRAME_PX,
        }
    }
}

impl CameraSpec {
    pub fn intrinsics(&self) -> Result<Intrinsics, RunError> {
        if !(self.altitude_m.is_finite() && self.altitude_m > 0.0) {
            return Err(RunError::setting(
                "altitude",
                format!(
                    "must be a positive number of metres, got {}",
                    self.altitude_m
                ),
            ));
        }
        if self.frame_px < MIN_FRAME_PX {
            return Err(RunError::setting(
                "frame_px",
                format!("must be at least {MIN_FRAME_PX}, got {}", self.frame_px),
            ));
        }
        Intrinsics::from_hfov(self.frame_px, self.frame_px, self.hfov_deg)
            .map_err(|e| RunError::step(format!("--hfov {}", self.hfov_deg), e))
    }

    /// Ground width of a nadir frame, metres.
    pub fn frame_width_m(&self) -> f64 {
        2.0 * self.altitude_m * (self.hfov_deg.to_radians() / 2.0).tan()
    }
}

/// The inputs of a simulation run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldSpec {
    /// Embedding field of the satellite map: a region directory or an `.emf` file.
    pub field: PathBuf,
    /// Raster(s) the drone's frames are rendered from (another season or date of
    /// the same ground), GeoTIFF or image + world file.
    pub drone_raster: Vec<PathBuf>,
    /// CRS of world-file rasters (e.g. `EPSG:4326`).
    pub crs: Option<String>,
    /// Weights of the field's embedder (default: its file under cache/models).
    pub weights: Option<PathBuf>,
    /// Season projection file of a field prepared through one.
    pub projection: Option<PathBuf>,
    /// Acceptance rule file measured for this field's embedder and window.
    pub accept_rule: Option<PathBuf>,
}

/// Field, embedder and drone raster, opened and checked against each other.
pub struct SimWorld {
    pub aligner: Aligner,
    /// The accept-rule file, checked against the field ([`SimWorld::use_rule`]
    /// makes one of its rules the aligner's).
    pub rule_file: Option<LoadedRuleFile>,
    pub renderer: FrameRenderer,
    pub crs: Option<Crs>,
}

/// Which of a rule file's rules an aligner is to accept by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RuleUse {
    /// The precision-first rule `align` reports by.
    Align,
    /// The recall-first rule of a tracking loop (the align rule if the file has
    /// no loop rule).
    Loop,
}

impl WorldSpec {
    pub fn open(
        &self,
        camera: &CameraSpec,
        settings: AlignerSettings,
    ) -> Result<SimWorld, RunError> {
        if self.drone_raster.iter().any(|p| p.as_os_str().is_empty()) {
            return Err(RunError::setting("drone_raster", ": empty path"));
        }
        if self.field.as_os_str().is_empty() {
            return Err(RunError::setting("field", ": empty path"));
        }
        let options = EmbedderOptions {
            weights: self.weights.clone(),
            projection: self.projection.clone(),
            ..Default::default()
        };
        let aligner = Aligner::open(&self.field, &options, settings)
            .step(|| format!("field {}", self.field.display()))?;
        let rule_file = match &self.accept_rule {
            Some(path) => Some(aligner.read_rule_file(path)?),
            None => None,
        };
        let crs = aligner.field().crs().cloned();
        let opts = raster_options(self.crs.as_deref())?;
        let mosaic = Mosaic::open(&self.drone_raster, &opts, crs.clone())
            .step(|| format!("drone raster {}", display_paths(&self.drone_raster)))?;
        if crs.is_none() {
            return Err(RunError::Inputs(format!(
                "field {} has no CRS: the drone raster cannot be placed on it",
                self.field.display()
            )));
        }
        let renderer = FrameRenderer::new(mosaic, camera.intrinsics()?);
        Ok(SimWorld {
            aligner,
            rule_file,
            renderer,
            crs,
        })
    }
}

impl SimWorld {
    /// Accepts by the rule file's rule for this use, or by the field's built-in
    /// calibration for it.
    pub fn use_rule(&mut self, use_: RuleUse) -> Result<(), RunError> {
        match (&self.rule_file, use_) {
            (Some(file), RuleUse::Align) => self.aligner.set_accept_rule(file.align_rule()?),
            (Some(file), RuleUse::Loop) => self.aligner.set_accept_rule(file.loop_rule()),
            // Aligners start on the built-in align rule.
            (None, RuleUse::Align) => {}
            (None, RuleUse::Loop) => self.aligner.use_loop_rule(),
        }
        Ok(())
    }

    /// Where a camera at `altitude_m`, tilted up to `tilt_deg`, can be placed so
    /// that its whole footprint lies on both the field and the drone raster.
    pub fn usable_area(&self, altitude_m: f64, tilt_deg: f64) -> Result<Extent, RunError> {
        let grid = self.aligner.field().field().grid();
        let f = grid.extent();
        let m = self.renderer.mosaic().extent();
        let both = Extent {
            min_x: f.min_x.max(m.min_x),
            max_x: f.max_x.min(m.max_x),
            min_y: f.min_y.max(m.min_y),
            max_y: f.max_y.min(m.max_y),
        };
        if both.is_empty() {
            return Err(RunError::Inputs(
                "the drone raster and the field do not overlap".into(),
            ));
        }
        let reach = self.footprint_radius_m(altitude_m, tilt_deg)?;
        let area = both.shrunk(reach);
        if area.is_empty() || area.width() <= 0.0 || area.height() <= 0.0 {
            return Err(RunError::Inputs(format!(
                "at {altitude_m} m the frame reaches {reach:.0} m from the drone, more than the \
                 {:.0} m × {:.0} m the field and drone raster share allow: lower --altitude or use a larger map",
                both.width(),
                both.height()
            )));
        }
        Ok(area)
    }

    /// Farthest ground point of the frame from the point below the camera.
    fn footprint_radius_m(&self, altitude_m: f64, tilt_deg: f64) -> Result<f64, RunError> {
        let mut reach = 0.0f64;
        for (p, r) in [
            (tilt_deg, tilt_deg),
            (-tilt_deg, -tilt_deg),
            (tilt_deg, -tilt_deg),
            (-tilt_deg, tilt_deg),
        ] {
            let pose = Pose {
                position: Point::new(0.0, 0.0),
                altitude_m,
                heading_deg: 0.0,
                pitch_deg: p,
                roll_deg: r,
            };
            let cam = Camera::new(*self.renderer.intrinsics(), pose)?;
            for q in cam.footprint() {
                reach = reach.max(q.norm());
            }
        }
        Ok(reach)
    }

    /// Map point → WGS84 (lat, lon), or the map point itself without a CRS.
    pub fn to_lat_lon(&self, p: Point) -> (f64, f64) {
        match &self.crs {
            Some(c) => c
                .xy_to_wgs84(p.x, p.y)
                .map(|ll| (ll.lat, ll.lon))
                .unwrap_or((f64::NAN, f64::NAN)),
            None => (p.y, p.x),
        }
    }
}

/// How to open input rasters: with the CRS that world-file inputs are in, if any.
pub fn raster_options(crs: Option<&str>) -> Result<OpenOptions, RunError> {
    Ok(OpenOptions {
        crs: crs
            .map(|c| Crs::parse(c).map_err(|e: CrsError| RunError::step(format!("--crs {c}"), e)))
            .transpose()?,
        ..OpenOptions::default()
    })
}

pub fn display_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Creates the output directory; refuses an empty path or a file in its place.
pub fn output_dir(dir: &Path) -> Result<(), RunError> {
    if dir.as_os_str().is_empty() {
        return Err(RunError::setting("out", ": empty path"));
    }
    if dir.exists() && !dir.is_dir() {
        return Err(RunError::Inputs(format!(
            "--out {}: exists and is not a directory",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).step(|| format!("--out {}", dir.display()))
}

/// Writes a file under `dir` completely or not at all.
pub fn write_output(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, RunError> {
    let p = dir.join(name);
    embedmatch_core::fsutil::write_atomically(&p, bytes)
        .step(|| format!("writing {}", p.display()))?;
    Ok(p)
}
