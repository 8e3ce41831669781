//! `embedmatch fly`: a simulated flight over a drone-season raster, odometry alone
//! against odometry + Embed Match on the same frames.
//!
//! Frames are rendered from the drone raster at the true poses; odometry (phase
//! correlation) and Embed Match see only the frames and the reported poses
//! (heading and altitude with sensor errors). `summary.json` is written last: a
//! directory without it holds no finished flight.

use super::sim::{output_dir, write_output, CameraArgs, RuleUse, SimWorld, WorldArgs};
use anyhow::{Context, Result};
use embedmatch_core::align::Method;
use embedmatch_core::camera::Pose;
use embedmatch_core::geom::Point;
use embedmatch_online::slam::report::flight_csv;
use embedmatch_online::slam::{
    write_geojson, AlignerMatcher, EmbedMatchSlam, FlightReport, GeoJsonOptions, ImagePoint,
    PhaseCorrelation, PoseFrame, SlamConfig, TumPose, WithPoseError,
};
use embedmatch_online::{AlignerSettings, FrameInput, Lens, StageTimings};
use embedmatch_sim::flight::{
    flight_poses, flight_rng, lawnmower_spacing_to_cover, plan_path, FlightPose, FlightSpec,
    PathShape, LAWNMOWER_LINE_SPACING_OF_FRAME,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// An accepted fix farther than this from the truth counts as wrong in the summary.
pub const WRONG_FIX_M: f64 = 5.0;
/// How far the take-off position may be from the truth (a GNSS fix on the ground).
pub const DEFAULT_START_ERROR_M: f64 = 2.0;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    #[command(flatten)]
    pub world: WorldArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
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
    /// Output directory: flight.csv, summary.json, track.geojson, TUM trajectories.
    #[arg(long)]
    pub out: PathBuf,
}

/// What a finished flight produced, for the demo's summary.
pub struct FlightOutcome {
    pub summary: serde_json::Value,
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let outcome = fly(&args)?;
    let s = &outcome.summary;
    println!(
        "{} frames over {:.2} km: odometry alone max {:.1} m, final {:.1} m; with Embed Match max {:.2} m, final {:.2} m; \
         {} fixes accepted ({} wrong), {} rejected, {} failed",
        s["frames"], s["distance_m"].as_f64().unwrap_or(0.0) / 1000.0,
        s["vo_max_error_m"].as_f64().unwrap_or(f64::NAN), s["vo_final_error_m"].as_f64().unwrap_or(f64::NAN),
        s["em_max_error_m"].as_f64().unwrap_or(f64::NAN), s["em_final_error_m"].as_f64().unwrap_or(f64::NAN),
        s["accepted_fixes"], s["wrong_accepted_fixes"], s["rejected_fixes"], s["failed_fixes"]
    );
    println!("wrote {}", outcome.out.display());
    Ok(())
}

pub fn fly(args: &Args) -> Result<FlightOutcome> {
    output_dir(&args.out)?;
    let summary_path = args.out.join("summary.json");
    if summary_path.exists() {
        std::fs::remove_file(&summary_path)
            .with_context(|| format!("removing the old {}", summary_path.display()))?;
    }
    let mut spec = FlightSpec {
        shape: args.path,
        length_m: 1000.0 * args.length_km,
        spacing_m: args.spacing_m,
        altitude_m: args.camera.altitude,
        line_spacing_m: args
            .line_spacing_m
            .unwrap_or(LAWNMOWER_LINE_SPACING_OF_FRAME * args.camera.frame_width_m()),
        heading_bias_deg: args.heading_bias_deg,
        heading_jitter_deg: args.heading_jitter_deg,
        altitude_noise: args.altitude_noise,
        tilt_deg: args.tilt_deg,
        seed: args.seed,
    };
    spec.validate()?;
    if !(args.fix_sigma_m.is_finite() && args.fix_sigma_m >= 0.0) {
        anyhow::bail!(
            "--fix-sigma-m must be a non-negative number of metres, got {}",
            args.fix_sigma_m
        );
    }
    let t_load = Instant::now();
    let mut world = args.world.open(&args.camera, AlignerSettings::default())?;
    // The loop fuses fixes weighted by σ and gates outliers: recall first.
    world.use_rule(RuleUse::Loop)?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let area = world.usable_area(spec.altitude_m, spec.tilt_deg)?;
    if args.line_spacing_m.is_none() {
        spec.line_spacing_m = lawnmower_spacing_to_cover(area, spec.length_m, spec.line_spacing_m);
    }
    let mut rng = flight_rng(spec.seed);
    let path = plan_path(area, &spec, &mut rng)?;
    let poses = flight_poses(&path, &spec, &mut rng);
    let truth: Vec<Point> = poses.iter().map(|p| p.truth.position).collect();

    let (points, timings) = run_loop(&world, args, &poses)?;
    let report = FlightReport::new(&truth, &points, WRONG_FIX_M)?;
    let csv = flight_csv(&truth, &points, &report)?;
    write_output(&args.out, "flight.csv", csv.as_bytes())?;
    let track = args.out.join("track.geojson");
    write_geojson(
        &track,
        &points,
        |p| world.to_lat_lon(p),
        &GeoJsonOptions {
            odometry_track: true,
            rejected_fixes: true,
            timestamps: None,
        },
    )
    .with_context(|| format!("writing {}", track.display()))?;
    write_tum(&args.out, "truth.tum", &poses, |i| truth[i], |p| p.truth)?;
    write_tum(
        &args.out,
        "odometry.tum",
        &poses,
        |i| points[i].odometry_only,
        |p| p.reported,
    )?;
    write_tum(
        &args.out,
        "embedmatch.tum",
        &poses,
        |i| points[i].estimate,
        |p| p.reported,
    )?;

    let med = |f: fn(&StageTimings) -> f64| median(timings.iter().map(f).collect());
    let mut summary = serde_json::to_value(&report.summary)?;
    let obj = summary
        .as_object_mut()
        .context("flight summary is not a JSON object")?;
    obj.insert(
        "embedder".into(),
        json!(world.aligner.embedder().identity().name),
    );
    obj.insert("method".into(), json!(args.method));
    obj.insert("paper_loop".into(), json!(args.paper_loop));
    obj.insert("crs".into(), json!(world.aligner.field().crs_name()));
    obj.insert(
        "field".into(),
        json!(args.world.field.display().to_string()),
    );
    obj.insert("flight".into(), serde_json::to_value(&spec)?);
    obj.insert("frame_px".into(), json!(args.camera.frame_px));
    obj.insert("hfov_deg".into(), json!(args.camera.hfov));
    obj.insert(
        "median_timings_ms".into(),
        json!({
            "load": load_ms,
            "rectify": med(|t| t.rectify_ms),
            "embed": med(|t| t.embed_ms),
            "align": med(|t| t.align_ms),
            "total": med(|t| t.total_ms),
        }),
    );
    write_output(
        &args.out,
        "summary.json",
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(FlightOutcome {
        summary,
        out: args.out.clone(),
    })
}

/// Flies the poses through the EmbedMatch loop; returns its image points and the
/// stage timings of every fix.
fn run_loop(
    world: &SimWorld,
    args: &Args,
    poses: &[FlightPose],
) -> Result<(Vec<ImagePoint>, Vec<StageTimings>)> {
    let intr = *world.renderer.intrinsics();
    let gsd = world.aligner.rectify_gsd_m();
    let matcher = AlignerMatcher::new(&world.aligner, Lens::HfovDeg(args.camera.hfov), args.method);
    let start = poses[0].truth.position;
    let mut config = SlamConfig {
        fix_sigma_m: (args.fix_sigma_m > 0.0).then_some(args.fix_sigma_m),
        ..SlamConfig::new(start, DEFAULT_START_ERROR_M)
    };
    if args.paper_loop {
        config.fix_sigma_m = None;
        config.calibrate_odometry = false;
        config.gate_odometry = false;
    }
    let odometry = WithPoseError {
        inner: PhaseCorrelation::default(),
        relative_sigma: (args.heading_bias_deg + args.heading_jitter_deg).to_radians()
            + args.altitude_noise,
    };
    let mut slam = EmbedMatchSlam::new(config, odometry, matcher)?;
    let bar = ProgressBar::new(poses.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("flying {bar:30} {pos}/{len} frames {per_sec} ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for (i, p) in poses.iter().enumerate() {
        let frame = world
            .renderer
            .render(p.truth)
            .with_context(|| format!("rendering frame {i}"))?;
        let input = FrameInput {
            rgb: frame.rgb,
            valid: Some(frame.valid),
        };
        let frame = PoseFrame::new(input, p.reported, intr, gsd)
            .with_context(|| format!("rectifying frame {i}"))?;
        if let Err(e) = slam.push(frame) {
            bar.abandon();
            return Err(match slam.matcher().fatal.as_ref() {
                Some(s) => anyhow::anyhow!("frame {i}: {s}"),
                None => anyhow::Error::new(e),
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if std::env::var_os("EMBEDMATCH_DEBUG_VO").is_some() {
        for p in slam.points() {
            if let Some(r) = &p.odometry_lost {
                eprintln!("odometry lost at {}: {r}", p.index);
            }
        }
    }
    let timings = slam.matcher().timings.clone();
    Ok((slam.into_points(), timings))
}

fn yaw_quaternion(heading_deg: f64) -> [f64; 4] {
    // TUM yaw is counter-clockwise from the x (east) axis.
    let yaw = (90.0 - heading_deg).to_radians();
    [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
}

/// Writes one trajectory in TUM format: position `pos(i)` of image point `i`,
/// at the altitude and heading of `attitude(i)`.
fn write_tum(
    dir: &Path,
    name: &str,
    poses: &[FlightPose],
    pos: impl Fn(usize) -> Point,
    attitude: impl Fn(&FlightPose) -> Pose,
) -> Result<()> {
    let tum: Vec<TumPose> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (q, a) = (pos(i), attitude(p));
            TumPose {
                timestamp: i as f64,
                t: [q.x, q.y, a.altitude_m],
                q: yaw_quaternion(a.heading_deg),
            }
        })
        .collect();
    let path = dir.join(name);
    embedmatch_online::slam::write_tum(&path, &tum)
        .with_context(|| format!("writing {}", path.display()))
}

pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
