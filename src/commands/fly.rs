//! `embedmatch fly`: a simulated flight, odometry alone against odometry + Embed
//! Match on the same frames ([`embedmatch_sim::fly`]).

use super::sim::{cli_error, Bar, SimArgs};
use anyhow::Result;
use embedmatch_core::align::Method;
use embedmatch_sim::flight::PathShape;
use embedmatch_sim::fly::{fly, FlySpec};
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Distance flown, kilometres.
    #[arg(long, default_value_t = 3.0)]
    pub length_km: f64,
    /// Distance between image points along the path, metres.
    #[arg(long, default_value_t = 10.0)]
    pub spacing_m: f64,
    #[arg(long, value_parser = crate::choice::parser::<PathShape>(), default_value = "lawnmower")]
    pub path: PathShape,
    /// Distance between lawnmower lines, metres (default: the flight's lines spread
    /// evenly over the map, at least 0.8 frame widths apart).
    #[arg(long)]
    pub line_spacing_m: Option<f64>,
    /// Compass bias σ, degrees: one error for the whole flight.
    #[arg(long, default_value_t = 2.0)]
    pub heading_bias_deg: f64,
    /// Compass noise σ per frame, degrees, on top of the bias.
    #[arg(long, default_value_t = 0.5)]
    pub heading_jitter_deg: f64,
    /// Barometric altitude error σ, as a share of the altitude.
    #[arg(long, default_value_t = 0.03)]
    pub altitude_noise: f64,
    /// Largest camera pitch and roll, degrees (reported exactly by the gimbal).
    #[arg(long, default_value_t = 5.0)]
    pub tilt_deg: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, value_parser = crate::choice::parser::<Method>(), default_value = "search")]
    pub method: Method,
    /// σ of a fix's error, metres: accepted fixes are fused with the odometry
    /// prediction by inverse variance (0: a fix replaces the estimate, the paper).
    #[arg(long, default_value_t = embedmatch_online::slam::tracker::DEFAULT_FIX_SIGMA_M)]
    pub fix_sigma_m: f64,
    /// The paper's loop: fixes replace the estimate, no odometry bias
    /// calibration, no plausibility gate on odometry steps (for comparison).
    #[arg(long)]
    pub paper_loop: bool,
    /// Accept on this frame's confidence alone: no fix is accepted because the
    /// recent fixes agree with it after odometry, nor on the mean of the recent
    /// frames' surfaces (for comparison).
    #[arg(long)]
    pub single_frame: bool,
    /// Output directory: flight.csv, summary.json, track.geojson, TUM trajectories.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let spec = FlySpec {
        world: args.sim.world.spec(),
        camera: args.sim.camera.spec(),
        length_km: args.length_km,
        spacing_m: args.spacing_m,
        path: args.path,
        line_spacing_m: args.line_spacing_m,
        heading_bias_deg: args.heading_bias_deg,
        heading_jitter_deg: args.heading_jitter_deg,
        altitude_noise: args.altitude_noise,
        tilt_deg: args.tilt_deg,
        seed: args.seed,
        method: args.method,
        fix_sigma_m: args.fix_sigma_m,
        paper_loop: args.paper_loop,
        sequence: !args.single_frame,
        out: args.out,
    };
    let mut bar = Bar::new("flying {bar:30} {pos}/{len} frames {per_sec} ETA {eta}");
    let outcome = fly(&spec, &mut |p| bar.update(p)).map_err(cli_error)?;
    drop(bar);
    let s = &outcome.summary;
    outln!(
        "{} frames over {:.2} km: odometry alone max {:.1} m, final {:.1} m; with Embed Match max {:.2} m, final {:.2} m; \
         {} fixes accepted ({} wrong), {} rejected, {} failed",
        s["frames"], s["distance_m"].as_f64().unwrap_or(0.0) / 1000.0,
        s["vo_max_error_m"].as_f64().unwrap_or(f64::NAN), s["vo_final_error_m"].as_f64().unwrap_or(f64::NAN),
        s["em_max_error_m"].as_f64().unwrap_or(f64::NAN), s["em_final_error_m"].as_f64().unwrap_or(f64::NAN),
        s["accepted_fixes"], s["wrong_accepted_fixes"], s["rejected_fixes"], s["failed_fixes"]
    )?;
    outln!("wrote {}", outcome.out.display())?;
    Ok(())
}
