//! `embedmatch eval`: alignment accuracy on frames with known truth
//! ([`embedmatch_sim::eval`]).

use super::sim::{cli_error, Bar, SimArgs};
use anyhow::Result;
use embedmatch_core::align::Method;
use embedmatch_online::DEFAULT_EMAX_M;
use embedmatch_sim::appearance::Appearance;
use embedmatch_sim::eval::{evaluate, Baselines, EvalSpec};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Frames with a correct prior (wrong-prior frames come on top).
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Initial error: up to this share of the frame's ground width (uniform on a disk).
    #[arg(long, default_value_t = 0.3)]
    pub prior_frac: f64,
    /// Search radius around the prior, metres.
    #[arg(long, default_value_t = DEFAULT_EMAX_M)]
    pub emax_m: f64,
    /// Methods, comma-separated: paper, adam, search, global.
    #[arg(
        long,
        value_parser = crate::choice::parser::<Method>(),
        value_delimiter = ',',
        default_value = "paper,adam,search"
    )]
    pub methods: Vec<Method>,
    /// Largest pitch and roll, degrees.
    #[arg(long, default_value_t = 20.0)]
    pub tilt_deg: f64,
    /// Least pitch, degrees: oblique frames, pitched by --min-tilt-deg to --tilt-deg.
    #[arg(long, default_value_t = 0.0)]
    pub min_tilt_deg: f64,
    /// Altitude told to the aligner is off by up to this share (uniform ±).
    #[arg(long, default_value_t = 0.05)]
    pub altitude_error: f64,
    /// Extra frames with a prior whose truth is outside e_max, as a share of --frames.
    #[arg(long, default_value_t = 0.25)]
    pub wrong_prior_share: f64,
    /// Photometric change of the frames (0: none): random colour gains, gamma and
    /// noise, for a drone raster that is the satellite map itself.
    #[arg(long, default_value_t = 0.0)]
    pub photometric: f64,
    /// Another camera on another day, of this strength (0–1): channel gains,
    /// gamma, haze, contrast loss, blur, noise and JPEG, drawn per frame.
    #[arg(long, conflicts_with = "season")]
    pub radiometric: Option<f64>,
    /// Another season, of this strength (0–1): vegetation and bare soil
    /// recoloured patch by patch, independently.
    #[arg(long)]
    pub season: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also search heading over ± this many degrees (every method).
    #[arg(long)]
    pub refine_heading: Option<f64>,
    /// Also search the altitude scale over 1 ± this fraction (every method).
    #[arg(long)]
    pub refine_scale: Option<f64>,
    /// Satellite raster the field was prepared from: needed by --export.
    #[arg(long, num_args = 1..)]
    pub map_raster: Vec<PathBuf>,
    /// Ground sample distance of the exported frames and map, metres per pixel.
    #[arg(long, default_value_t = 0.25)]
    pub export_gsd: f64,
    /// Write the frames and the map for tools/baselines.py under OUT/baseline_frames.
    #[arg(long)]
    pub export: bool,
    /// Export and run tools/baselines.py (OpenCV: `tools/setup-baselines.sh`).
    #[arg(long)]
    pub baselines: bool,
    /// Output directory: eval.json, table.md (and baseline_frames/).
    #[arg(long)]
    pub out: PathBuf,
}

/// The project's Python (OpenCV for the baselines, pymavlink for the MAVLink
/// test's vehicle end): `$EMBEDMATCH_PYTHON`, else the environment under
/// `cache/venv` that `tools/setup-baselines.sh` and `tools/setup-mavlink.sh`
/// make, else `python3`.
pub fn baselines_python() -> PathBuf {
    if let Some(p) = std::env::var_os("EMBEDMATCH_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("cache/venv/bin/python");
    if venv.is_file() {
        venv
    } else {
        PathBuf::from("python3")
    }
}

pub fn run(args: Args) -> Result<()> {
    let spec = EvalSpec {
        world: args.sim.world.spec(),
        camera: args.sim.camera.spec(),
        frames: args.frames,
        prior_frac: args.prior_frac,
        emax_m: args.emax_m,
        methods: args.methods,
        tilt_deg: args.tilt_deg,
        min_tilt_deg: args.min_tilt_deg,
        altitude_error: args.altitude_error,
        wrong_prior_share: args.wrong_prior_share,
        photometric: args.photometric,
        appearance: match (args.radiometric, args.season) {
            (Some(strength), _) => Appearance::Radiometric { strength },
            (None, Some(strength)) => Appearance::Season { strength },
            (None, None) => Appearance::None,
        },
        seed: args.seed,
        refine_heading: args.refine_heading,
        refine_scale: args.refine_scale,
        map_raster: args.map_raster,
        export_gsd: args.export_gsd,
        export: args.export,
        baselines: args.baselines.then(|| Baselines {
            script: Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/baselines.py"),
            python: baselines_python(),
        }),
        out: args.out,
    };
    let mut bar = Bar::new("evaluating {bar:30} {pos}/{len} alignments ETA {eta}");
    let table = evaluate(&spec, &mut |p| bar.update(p)).map_err(cli_error)?;
    drop(bar);
    outln!("{table}")?;
    outln!("wrote {}", spec.out.join("eval.json").display())?;
    Ok(())
}
