//! The options the simulation commands (`fly`, `eval`, `figures`, `synth frame`)
//! share, turned into the simulator's specs; and the simulator's errors as the
//! command line names its options.

use anyhow::Result;
use embedmatch_core::camera::Intrinsics;
use embedmatch_core::geo::{Crs, OpenOptions};
use embedmatch_online::Aligner;
use embedmatch_sim::world::{
    rule_separator, CameraSpec, Progress, RunError, WorldSpec, DEFAULT_ALTITUDE_M,
    DEFAULT_FRAME_PX, DEFAULT_HFOV_DEG,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

pub use embedmatch_sim::world::display_paths;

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
    pub fn spec(&self) -> CameraSpec {
        CameraSpec {
            altitude_m: self.altitude,
            hfov_deg: self.hfov,
            frame_px: self.frame_px,
        }
    }

    pub fn intrinsics(&self) -> Result<Intrinsics> {
        self.spec().intrinsics().map_err(cli_error)
    }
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

/// The world and the camera of a simulation command.
#[derive(clap::Args, Clone, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub world: WorldArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
}

impl WorldArgs {
    pub fn spec(&self) -> WorldSpec {
        WorldSpec {
            field: self.field.clone(),
            drone_raster: self.drone_raster.clone(),
            crs: self.crs.clone(),
            weights: self.weights.clone(),
            projection: self.projection.clone(),
            accept_rule: self.accept_rule.clone(),
        }
    }
}

/// How to open input rasters: with the CRS a `--crs` option gives world-file
/// inputs, if any.
pub fn raster_options(crs: Option<&str>) -> Result<OpenOptions> {
    let options = embedmatch_sim::world::raster_options(crs).map_err(cli_error)?;
    if let Some(c) = &options.crs {
        warn_of_missing_datum_grids(c);
    }
    Ok(options)
}

/// Says on stderr when `crs` comes from the EPSG registry with a datum-shift grid
/// this build cannot apply: its conversions to WGS84 (lat/lon output) may then be
/// off by the datum's offset, up to metres.
pub fn warn_of_missing_datum_grids(crs: &Crs) {
    if let Some(grids) = crs.missing_datum_grids() {
        eprintln!(
            "warning: EPSG:{} names the datum grid(s) {grids}, which this build does not apply: \
             latitude and longitude may be off by metres",
            crs.epsg()
        );
    }
}

/// Reads `path`, checks it was measured for the aligner's field, and makes its
/// align rule the aligner's.
pub fn apply_align_rule_file(aligner: &mut Aligner, path: &Path) -> Result<()> {
    let file = aligner.read_rule_file(path)?;
    aligner.set_accept_rule(file.align_rule()?);
    Ok(())
}

/// A simulator error as this command line says it: a setting is named by its
/// option (`prior_frac` → `--prior-frac`).
pub fn cli_error(e: RunError) -> anyhow::Error {
    match e {
        RunError::Setting { setting, rule } => anyhow::anyhow!(
            "--{}{}{rule}",
            setting.replace('_', "-"),
            rule_separator(&rule)
        ),
        other => anyhow::Error::new(other),
    }
}

/// A progress bar on stderr that a run's [`Progress`] reports move.
pub struct Bar {
    bar: Option<ProgressBar>,
    template: &'static str,
}

impl Bar {
    /// `template` is indicatif's, e.g. `"flying {bar:30} {pos}/{len} frames"`.
    pub fn new(template: &'static str) -> Bar {
        Bar {
            bar: None,
            template,
        }
    }

    pub fn update(&mut self, p: Progress) {
        let bar = self.bar.get_or_insert_with(|| {
            let bar = ProgressBar::new(p.total as u64);
            bar.set_style(
                ProgressStyle::with_template(self.template)
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar
        });
        bar.set_position(p.done as u64);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
