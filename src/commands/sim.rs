//! What the simulation commands (`fly`, `eval`, `figures`) share: the field and
//! its embedder, the drone-season raster in the field's CRS, the camera, and the
//! part of the map a frame can be taken over.

use anyhow::{bail, Context, Result};
use embedmatch_core::camera::{Camera, Intrinsics, Pose};
use embedmatch_core::geo::{Crs, Mosaic, OpenOptions};
use embedmatch_core::geom::{Extent, Point};
use embedmatch_online::rule_file::LoadedRuleFile;
use embedmatch_online::{Aligner, AlignerSettings, EmbedderOptions};
use embedmatch_sim::flight::FrameRenderer;
use std::path::{Path, PathBuf};

/// The paper's frame: 512 px wide. At 100 m with this field of view it is 64 m on
/// the ground (0.125 m/px), four 16 m windows across.
pub const DEFAULT_FRAME_PX: u32 = 512;
pub const DEFAULT_HFOV_DEG: f64 = 35.489;
pub const DEFAULT_ALTITUDE_M: f64 = 100.0;

/// Camera options shared by the commands.
#[derive(clap::Args, Clone, Debug)]
pub struct CameraArgs {
    /// Flight altitude above ground, metres.
    #[arg(long, default_value_t = DEFAULT_ALTITUDE_M)]
    pub altitude: f64,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = DEFAULT_HFOV_DEG)]
    pub hfov: f64,
    /// Frame width and height, pixels (square frames).
    #[arg(long, default_value_t = DEFAULT_FRAME_PX)]
    pub frame_px: u32,
}

impl CameraArgs {
    pub fn intrinsics(&self) -> Result<Intrinsics> {
        if !(self.altitude.is_finite() && self.altitude > 0.0) {
            bail!(
                "--altitude must be a positive number of metres, got {}",
                self.altitude
            );
        }
        if self.frame_px < 64 {
            bail!("--frame-px must be at least 64, got {}", self.frame_px);
        }
        Intrinsics::from_hfov(self.frame_px, self.frame_px, self.hfov)
            .with_context(|| format!("--hfov {}", self.hfov))
    }

    /// Ground width of a nadir frame, metres.
    pub fn frame_width_m(&self) -> f64 {
        2.0 * self.altitude * (self.hfov.to_radians() / 2.0).tan()
    }
}

/// Field, embedder and drone raster, opened and checked against each other.
pub struct SimWorld {
    pub aligner: Aligner,
    /// The `--accept-rule` file, checked against the field
    /// ([`SimWorld::use_rule`] makes one of its rules the aligner's).
    pub rule_file: Option<LoadedRuleFile>,
    pub renderer: FrameRenderer,
    pub crs: Option<Crs>,
}

/// Inputs of the simulation commands.
#[derive(clap::Args, Clone, Debug)]
pub struct WorldArgs {
    /// Embedding field of the satellite map: a region directory or an .emf file.
    #[arg(long)]
    pub field: PathBuf,
    /// Raster(s) the drone's frames are rendered from (another season or date of
    /// the same ground), GeoTIFF or image + world file.
    #[arg(long, required = true, num_args = 1..)]
    pub drone_raster: Vec<PathBuf>,
    /// CRS of world-file rasters (e.g. EPSG:4326).
    #[arg(long)]
    pub crs: Option<String>,
    /// Weights of the field's embedder (default: its file under cache/models).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Season projection file of a field prepared through one (default: the file
    /// named by the hash the field records, under cache/models/projections).
    #[arg(long)]
    pub projection: Option<PathBuf>,
    /// Acceptance rule file measured for this field's embedder and window
    /// (`tools/calibrate_rule.py --write-rule`); default: the built-in rule.
    #[arg(long)]
    pub accept_rule: Option<PathBuf>,
}

impl WorldArgs {
    pub fn open(&self, camera: &CameraArgs, settings: AlignerSettings) -> Result<SimWorld> {
        for p in &self.drone_raster {
            if p.as_os_str().is_empty() {
                bail!("--drone-raster: empty path");
            }
        }
        if self.field.as_os_str().is_empty() {
            bail!("--field: empty path");
        }
        let options = EmbedderOptions {
            weights: self.weights.clone(),
            projection: self.projection.clone(),
            ..Default::default()
        };
        let aligner = Aligner::open(&self.field, &options, settings)
            .with_context(|| format!("field {}", self.field.display()))?;
        let rule_file = match &self.accept_rule {
            Some(path) => Some(aligner.read_rule_file(path)?),
            None => None,
        };
        let crs = aligner.field().crs().cloned();
        let opts = raster_options(self.crs.as_deref())?;
        let mosaic = Mosaic::open(&self.drone_raster, &opts, crs.clone())
            .with_context(|| format!("drone raster {}", display_paths(&self.drone_raster)))?;
        if crs.is_none() {
            bail!(
                "field {} has no CRS: the drone raster cannot be placed on it",
                self.field.display()
            );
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
    /// Accepts by the `--accept-rule` file's rule for this use, or by the
    /// field's built-in calibration for it.
    pub fn use_rule(&mut self, use_: RuleUse) -> Result<()> {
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
    pub fn usable_area(&self, altitude_m: f64, tilt_deg: f64) -> Result<Extent> {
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
            bail!("the drone raster and the field do not overlap");
        }
        let reach = self.footprint_radius_m(altitude_m, tilt_deg)?;
        let area = both.shrunk(reach);
        if area.is_empty() || area.width() <= 0.0 || area.height() <= 0.0 {
            bail!(
                "at {altitude_m} m the frame reaches {reach:.0} m from the drone, more than the \
                 {:.0} m × {:.0} m the field and drone raster share allow: lower --altitude or use a larger map",
                both.width(),
                both.height()
            );
        }
        Ok(area)
    }

    /// Farthest ground point of the frame from the point below the camera.
    fn footprint_radius_m(&self, altitude_m: f64, tilt_deg: f64) -> Result<f64> {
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

/// How to open input rasters: with the CRS a `--crs` option gives world-file
/// inputs, if any.
pub fn raster_options(crs: Option<&str>) -> Result<OpenOptions> {
    Ok(OpenOptions {
        crs: crs
            .map(|c| Crs::parse(c).with_context(|| format!("--crs {c}")))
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
pub fn output_dir(dir: &Path) -> Result<()> {
    if dir.as_os_str().is_empty() {
        bail!("--out: empty path");
    }
    if dir.exists() && !dir.is_dir() {
        bail!("--out {}: exists and is not a directory", dir.display());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("--out {}", dir.display()))
}

/// Writes a file under `dir` completely or not at all.
pub fn write_output(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf> {
    let p = dir.join(name);
    embedmatch_core::fsutil::write_atomically(&p, bytes)
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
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

/// Reads `path`, checks it was measured for the aligner's field, and makes its
/// align rule the aligner's.
pub fn apply_align_rule_file(aligner: &mut Aligner, path: &Path) -> Result<()> {
    let file = aligner.read_rule_file(path)?;
    aligner.set_accept_rule(file.align_rule()?);
    Ok(())
}
