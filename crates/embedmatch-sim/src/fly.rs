//! A simulated flight over a drone-season raster (`embedmatch fly`): odometry
//! alone against odometry + Embed Match on the same frames.
//!
//! Frames are rendered from the drone raster at the true poses; odometry (phase
//! correlation) and Embed Match see only the frames and the reported poses
//! (heading and altitude with sensor errors). `summary.json` is written last: a
//! directory without it holds no finished flight.

use crate::flight::{
    flight_poses, flight_rng, lawnmower_spacing_to_cover, plan_path, FlightPose, FlightSpec,
    PathShape, LAWNMOWER_LINE_SPACING_OF_FRAME,
};
use crate::world::{
    output_dir, write_output, CameraSpec, Progress, RuleUse, RunError, SimWorld, StepContext,
    WorldSpec,
};
use embedmatch_core::align::Method;
use embedmatch_core::camera::Pose;
use embedmatch_core::geom::Point;
use embedmatch_core::stats::median;
use embedmatch_online::slam::report::flight_csv;
use embedmatch_online::slam::tracker::DEFAULT_FIX_SIGMA_M;
use embedmatch_online::slam::{
    write_geojson, AlignerMatcher, EmbedMatchSlam, FlightReport, GeoJsonOptions, ImagePoint,
    PhaseCorrelation, PoseFrame, SlamConfig, TumPose, WithPoseError,
};
use embedmatch_online::{AlignerSettings, FrameInput, Lens, StageTimings};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// An accepted fix farther than this from the truth counts as wrong in the summary.
pub const WRONG_FIX_M: f64 = 5.0;
/// How far the take-off position may be from the truth (a GNSS fix on the ground).
pub const DEFAULT_START_ERROR_M: f64 = 2.0;

/// The flight to simulate; [`FlySpec::new`] gives the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct FlySpec {
    pub world: WorldSpec,
    pub camera: CameraSpec,
    /// Distance flown, kilometres.
    pub length_km: f64,
    /// Distance between image points along the path, metres.
    pub spacing_m: f64,
    pub path: PathShape,
    /// Distance between lawnmower lines, metres (`None`: the flight's lines spread
    /// evenly over the map, at least 0.8 frame widths apart).
    pub line_spacing_m: Option<f64>,
    /// Compass bias σ, degrees: one error for the whole flight.
    pub heading_bias_deg: f64,
    /// Compass noise σ per frame, degrees, on top of the bias.
    pub heading_jitter_deg: f64,
    /// Barometric altitude error σ, as a share of the altitude.
    pub altitude_noise: f64,
    /// Largest camera pitch and roll, degrees (reported exactly by the gimbal).
    pub tilt_deg: f64,
    pub seed: u64,
    pub method: Method,
    /// σ of a fix's error, metres: accepted fixes are fused with the odometry
    /// prediction by inverse variance (0: a fix replaces the estimate, the paper).
    pub fix_sigma_m: f64,
    /// The paper's loop: fixes replace the estimate, no odometry bias calibration,
    /// no plausibility gate on odometry steps (for comparison).
    pub paper_loop: bool,
    /// Also accept fixes on the agreement of recent ones after odometry
    /// (`embedmatch_online::slam::sequence`) and on the mean of the recent
    /// frames' surfaces (`embedmatch_online::slam::stack`); off in the paper's
    /// loop.
    pub sequence: bool,
    /// Output directory: flight.csv, summary.json, track.geojson, TUM trajectories.
    pub out: PathBuf,
}

impl FlySpec {
    /// The demo's flight over `world` into `out`: 3 km of lawnmower lines, a frame
    /// every 10 m, the search method, the loop's fusion, calibration and gates.
    pub fn new(world: WorldSpec, out: PathBuf) -> FlySpec {
        FlySpec {
            world,
            camera: CameraSpec::default(),
            length_km: 3.0,
            spacing_m: 10.0,
            path: PathShape::Lawnmower,
            line_spacing_m: None,
            heading_bias_deg: 2.0,
            heading_jitter_deg: 0.5,
            altitude_noise: 0.03,
            tilt_deg: 5.0,
            seed: 1,
            method: Method::Search,
            fix_sigma_m: DEFAULT_FIX_SIGMA_M,
            paper_loop: false,
            sequence: true,
            out,
        }
    }
}

/// What a finished flight produced.
pub struct FlightOutcome {
    pub summary: serde_json::Value,
    pub out: PathBuf,
}

/// Flies `spec` and writes its outputs; `progress` hears of every frame.
pub fn fly(spec: &FlySpec, progress: &mut dyn FnMut(Progress)) -> Result<FlightOutcome, RunError> {
    output_dir(&spec.out)?;
    let summary_path = spec.out.join("summary.json");
    if summary_path.exists() {
        std::fs::remove_file(&summary_path)
            .step(|| format!("removing the old {}", summary_path.display()))?;
    }
    let mut flight = FlightSpec {
        shape: spec.path,
        length_m: 1000.0 * spec.length_km,
        spacing_m: spec.spacing_m,
        altitude_m: spec.camera.altitude_m,
        line_spacing_m: spec
            .line_spacing_m
            .unwrap_or(LAWNMOWER_LINE_SPACING_OF_FRAME * spec.camera.frame_width_m()),
        heading_bias_deg: spec.heading_bias_deg,
        heading_jitter_deg: spec.heading_jitter_deg,
        altitude_noise: spec.altitude_noise,
        tilt_deg: spec.tilt_deg,
        seed: spec.seed,
    };
    flight.validate()?;
    if !(spec.fix_sigma_m.is_finite() && spec.fix_sigma_m >= 0.0) {
        return Err(RunError::setting(
            "fix_sigma_m",
            format!(
                "must be a non-negative number of metres, got {}",
                spec.fix_sigma_m
            ),
        ));
    }
    let t_load = Instant::now();
    let mut world = spec.world.open(&spec.camera, AlignerSettings::default())?;
    // The loop fuses fixes weighted by σ and gates outliers: recall first.
    world.use_rule(RuleUse::Loop)?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let area = world.usable_area(flight.altitude_m, flight.tilt_deg)?;
    if spec.line_spacing_m.is_none() {
        flight.line_spacing_m =
            lawnmower_spacing_to_cover(area, flight.length_m, flight.line_spacing_m);
    }
    let mut rng = flight_rng(flight.seed);
    let path = plan_path(area, &flight, &mut rng)?;
    let poses = flight_poses(&path, &flight, &mut rng);
    let truth: Vec<Point> = poses.iter().map(|p| p.truth.position).collect();

    let (points, timings) = run_loop(&world, spec, &poses, progress)?;
    let report = FlightReport::new(&truth, &points, WRONG_FIX_M)?;
    let csv = flight_csv(&truth, &points, &report)?;
    write_output(&spec.out, "flight.csv", csv.as_bytes())?;
    let track = spec.out.join("track.geojson");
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
    .step(|| format!("writing {}", track.display()))?;
    write_tum(&spec.out, "truth.tum", &poses, |i| truth[i], |p| p.truth)?;
    write_tum(
        &spec.out,
        "odometry.tum",
        &poses,
        |i| points[i].odometry_only,
        |p| p.reported,
    )?;
    write_tum(
        &spec.out,
        "embedmatch.tum",
        &poses,
        |i| points[i].estimate,
        |p| p.reported,
    )?;

    let med = |f: fn(&StageTimings) -> f64| median(&timings.iter().map(f).collect::<Vec<_>>());
    let mut summary = serde_json::to_value(&report.summary)?;
    let obj = summary
        .as_object_mut()
        .ok_or_else(|| RunError::Inputs("flight summary is not a JSON object".into()))?;
    obj.insert(
        "embedder".into(),
        json!(world.aligner.embedder().identity().name),
    );
    obj.insert("method".into(), json!(spec.method));
    obj.insert("paper_loop".into(), json!(spec.paper_loop));
    obj.insert(
        "sequence_accept".into(),
        json!(spec.sequence && !spec.paper_loop),
    );
    obj.insert("crs".into(), json!(world.aligner.field().crs_name()));
    obj.insert(
        "field".into(),
        json!(spec.world.field.display().to_string()),
    );
    obj.insert("flight".into(), serde_json::to_value(&flight)?);
    obj.insert("frame_px".into(), json!(spec.camera.frame_px));
    obj.insert("hfov_deg".into(), json!(spec.camera.hfov_deg));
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
        &spec.out,
        "summary.json",
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(FlightOutcome {
        summary,
        out: spec.out.clone(),
    })
}

/// Flies the poses through the EmbedMatch loop; returns its image points and the
/// stage timings of every search (two where a fix on the rim was searched again).
fn run_loop(
    world: &SimWorld,
    spec: &FlySpec,
    poses: &[FlightPose],
    progress: &mut dyn FnMut(Progress),
) -> Result<(Vec<ImagePoint>, Vec<StageTimings>), RunError> {
    let intr = *world.renderer.intrinsics();
    let gsd = world.aligner.rectify_gsd_m();
    let matcher = AlignerMatcher::new(
        &world.aligner,
        Lens::HfovDeg(spec.camera.hfov_deg),
        spec.method,
    );
    let start = poses[0].truth.position;
    let mut config = SlamConfig {
        fix_sigma_m: (spec.fix_sigma_m > 0.0).then_some(spec.fix_sigma_m),
        ..SlamConfig::new(start, DEFAULT_START_ERROR_M)
    };
    if !spec.sequence {
        config.sequence = None;
        config.stack = None;
    }
    if spec.paper_loop {
        config.fix_sigma_m = None;
        config.calibrate_odometry = false;
        config.gate_odometry = false;
        config.sequence = None;
        config.stack = None;
        config.widen_on_rim = false;
    }
    let odometry = WithPoseError {
        inner: PhaseCorrelation::default(),
        relative_sigma: (spec.heading_bias_deg + spec.heading_jitter_deg).to_radians()
            + spec.altitude_noise,
    };
    let mut slam = EmbedMatchSlam::new(config, odometry, matcher)?;
    for (i, p) in poses.iter().enumerate() {
        let frame = world
            .renderer
            .render(p.truth)
            .step(|| format!("rendering frame {i}"))?;
        let input = FrameInput {
            rgb: frame.rgb,
            valid: Some(frame.valid),
        };
        let frame = PoseFrame::new(input, p.reported, intr, gsd)
            .step(|| format!("rectifying frame {i}"))?;
        if let Err(e) = slam.push(frame) {
            return Err(match slam.matcher().fatal.as_ref() {
                Some(s) => RunError::Inputs(format!("frame {i}: {s}")),
                None => RunError::Slam(e),
            });
        }
        progress(Progress {
            what: "frames",
            done: i + 1,
            total: poses.len(),
        });
    }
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
) -> Result<(), RunError> {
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
    embedmatch_online::slam::write_tum(&path, &tum).step(|| format!("writing {}", path.display()))
}
