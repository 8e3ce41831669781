//! Alignment accuracy on frames with known truth (`embedmatch eval`).
//!
//! Frames are rendered from the drone raster at random poses (any heading, tilt up
//! to `tilt_deg`, a barometric altitude error) and aligned from priors up to
//! `prior_frac` of the frame width off; a share of frames gets a prior whose truth
//! lies outside e_max, to measure how often a wrong fix is accepted. Every method
//! sees the same frames. `export` writes the frames, rectified north-up, and the
//! satellite map for the classical baselines (`tools/baselines.py`); `baselines`
//! also runs them and merges their rows into the table.

pub mod metrics;

use crate::appearance::Appearance;
use crate::flight::{flight_rng, random_tilt};
use crate::world::{
    display_paths, output_dir, raster_options, write_output, CameraSpec, Progress, RuleUse,
    RunError, SimWorld, StepContext, WorldSpec,
};
use embedmatch_core::align::{Method, MAX_EMAX_M};
use embedmatch_core::camera::{rectify, Camera, Pose, RectifyOptions};
use embedmatch_core::geo::Mosaic;
use embedmatch_core::geom::{Extent, Point};
use embedmatch_online::{
    AlignRequest, AlignerSettings, FrameInput, Lens, RefineSpec, DEFAULT_EMAX_M,
};
use image::{Rgb, RgbImage, RgbaImage};
use metrics::{markdown_table, metrics, MethodMetrics, Outcome};
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A wrong prior puts the truth this far beyond e_max (uniform), metres.
pub const WRONG_PRIOR_BEYOND_M: (f64, f64) = (10.0, 30.0);
/// Least share of a frame that must show imagery; others are drawn again.
pub const MIN_FRAME_VALID: f64 = 0.9;
/// Random poses tried per frame before the raster is declared mostly holes.
pub const MAX_FRAME_DRAWS: usize = 200;
/// Most frames an evaluation may draw: hours of alignment, with every frame's
/// record kept for the report.
pub const MAX_EVAL_FRAMES: usize = 100_000;
/// Largest pitch and roll an evaluation draws, degrees.
pub const MAX_EVAL_TILT_DEG: f64 = 30.0;

/// What to evaluate, on which inputs; [`EvalSpec::new`] gives the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSpec {
    pub world: WorldSpec,
    pub camera: CameraSpec,
    /// Frames with a correct prior (wrong-prior frames come on top).
    pub frames: usize,
    /// Initial error: up to this share of the frame's ground width (uniform on a disk).
    pub prior_frac: f64,
    /// Search radius around the prior, metres.
    pub emax_m: f64,
    pub methods: Vec<Method>,
    /// Largest pitch and roll, degrees.
    pub tilt_deg: f64,
    /// Least pitch, degrees (0: pitch and roll both uniform within ± `tilt_deg`);
    /// above 0 the pitch's magnitude is uniform in [`min_tilt_deg`, `tilt_deg`]
    /// with either sign: oblique frames.
    ///
    /// [`min_tilt_deg`]: EvalSpec::min_tilt_deg
    pub min_tilt_deg: f64,
    /// Altitude told to the aligner is off by up to this share (uniform ±).
    pub altitude_error: f64,
    /// Extra frames with a prior whose truth is outside e_max, as a share of `frames`.
    pub wrong_prior_share: f64,
    /// Photometric change of the frames (0: none): random colour gains, gamma and
    /// noise, for a drone raster that is the satellite map itself.
    pub photometric: f64,
    /// A further change of the frames' appearance (another camera and day,
    /// another season), applied after `photometric`.
    pub appearance: Appearance,
    pub seed: u64,
    /// Also search heading over ± this many degrees (every method).
    pub refine_heading: Option<f64>,
    /// Also search the altitude scale over 1 ± this fraction (every method).
    pub refine_scale: Option<f64>,
    /// Satellite raster the field was prepared from: needed by `export`.
    pub map_raster: Vec<PathBuf>,
    /// Ground sample distance of the exported frames and map, metres per pixel.
    pub export_gsd: f64,
    /// Write the frames and the map for the baselines under `out/baseline_frames`.
    pub export: bool,
    /// Export and run the baselines (`tools/baselines.py`, which needs OpenCV).
    pub baselines: Option<Baselines>,
    /// Output directory: eval.json, table.md (and baseline_frames/).
    pub out: PathBuf,
}

impl EvalSpec {
    /// The demo's evaluation of `world` into `out`: 60 frames, priors up to 30 %
    /// of the frame width off, e_max 30 m, the paper's, Adam and search.
    pub fn new(world: WorldSpec, out: PathBuf) -> EvalSpec {
        EvalSpec {
            world,
            camera: CameraSpec::default(),
            frames: 60,
            prior_frac: 0.3,
            emax_m: DEFAULT_EMAX_M,
            methods: vec![Method::Paper, Method::Adam, Method::Search],
            tilt_deg: 20.0,
            min_tilt_deg: 0.0,
            altitude_error: 0.05,
            wrong_prior_share: 0.25,
            photometric: 0.0,
            appearance: Appearance::None,
            seed: 1,
            refine_heading: None,
            refine_scale: None,
            map_raster: Vec::new(),
            export_gsd: 0.25,
            export: false,
            baselines: None,
            out,
        }
    }

    fn validate(&self) -> Result<(), RunError> {
        let bad = |setting: &'static str, rule: String| Err(RunError::setting(setting, rule));
        if self.frames == 0 || self.frames > MAX_EVAL_FRAMES {
            return bad(
                "frames",
                format!("must be 1–{MAX_EVAL_FRAMES}, got {}", self.frames),
            );
        }
        if !(self.prior_frac.is_finite() && (0.0..=2.0).contains(&self.prior_frac)) {
            return bad(
                "prior_frac",
                format!("must be 0–2, got {}", self.prior_frac),
            );
        }
        if !(self.emax_m.is_finite() && self.emax_m > 0.0 && self.emax_m <= MAX_EMAX_M) {
            return bad(
                "emax_m",
                format!(
                    "must be a positive number of metres up to {MAX_EMAX_M}, got {}",
                    self.emax_m
                ),
            );
        }
        if !(self.tilt_deg.is_finite() && (0.0..=MAX_EVAL_TILT_DEG).contains(&self.tilt_deg)) {
            return bad(
                "tilt_deg",
                format!("must be 0–{MAX_EVAL_TILT_DEG}, got {}", self.tilt_deg),
            );
        }
        if !(self.min_tilt_deg.is_finite() && (0.0..=self.tilt_deg).contains(&self.min_tilt_deg)) {
            return bad(
                "min_tilt_deg",
                format!(
                    "must be 0–{} (tilt_deg), got {}",
                    self.tilt_deg, self.min_tilt_deg
                ),
            );
        }
        if let Err(e) = self.appearance.validate() {
            return bad("appearance", e);
        }
        if !(self.altitude_error.is_finite() && (0.0..0.5).contains(&self.altitude_error)) {
            return bad(
                "altitude_error",
                format!("must be 0–0.5, got {}", self.altitude_error),
            );
        }
        if !(self.wrong_prior_share.is_finite() && (0.0..=1.0).contains(&self.wrong_prior_share)) {
            return bad(
                "wrong_prior_share",
                format!("must be 0–1, got {}", self.wrong_prior_share),
            );
        }
        if !(self.photometric.is_finite() && (0.0..=1.0).contains(&self.photometric)) {
            return bad(
                "photometric",
                format!("must be 0–1, got {}", self.photometric),
            );
        }
        if self.methods.is_empty() {
            return bad("methods", "is empty".into());
        }
        RefineSpec {
            heading_deg: self.refine_heading,
            scale: self.refine_scale,
        }
        .validate()
        .map_err(|e| RunError::step("--refine-heading / --refine-scale", e))?;
        if self.exports() && self.map_raster.is_empty() {
            return Err(RunError::Inputs(
                "--export and --baselines need --map-raster (the satellite raster of the field)"
                    .into(),
            ));
        }
        if !(self.export_gsd.is_finite() && self.export_gsd > 0.0) {
            return bad(
                "export_gsd",
                format!("must be positive, got {}", self.export_gsd),
            );
        }
        Ok(())
    }

    fn exports(&self) -> bool {
        self.export || self.baselines.is_some()
    }
}

/// The baselines script and the Python that runs it.
#[derive(Clone, Debug, PartialEq)]
pub struct Baselines {
    pub script: PathBuf,
    /// An interpreter with opencv-python-headless and numpy.
    pub python: PathBuf,
}

/// A frame with its truth and prior.
#[derive(Clone, Copy)]
struct Case {
    truth: Pose,
    reported: Pose,
    prior: Point,
    wrong_prior: bool,
}

/// Runs the evaluation, writes `table.md` and `eval.json` under `spec.out`, and
/// returns the table (markdown). `progress` hears of every alignment.
pub fn evaluate(spec: &EvalSpec, progress: &mut dyn FnMut(Progress)) -> Result<String, RunError> {
    evaluate_with_outcomes(spec, progress).map(|r| r.table)
}

/// What an evaluation wrote, for a caller that goes on with it (the domain suite).
#[derive(Clone, Debug)]
pub struct EvalRun {
    /// The markdown table.
    pub table: String,
    /// Every (frame, method) outcome, as `eval.json`'s `per_frame`.
    pub outcomes: Vec<Outcome>,
    /// The rule behind `accepted`.
    pub rule: embedmatch_core::align::AcceptRule,
    pub embedder: String,
    /// Window side of the field, metres.
    pub window_m: f64,
    /// The table's rows: each method's, then the baselines' (when they ran).
    pub rows: Vec<MethodMetrics>,
}

/// As [`evaluate`], returning the outcomes too.
pub fn evaluate_with_outcomes(
    spec: &EvalSpec,
    progress: &mut dyn FnMut(Progress),
) -> Result<EvalRun, RunError> {
    spec.validate()?;
    let export = spec.exports();
    output_dir(&spec.out)?;
    let settings = AlignerSettings::default();
    let mut world = spec.world.open(&spec.camera, settings)?;
    world.use_rule(RuleUse::Align)?;
    let width_m = spec.camera.frame_width_m();
    let area = world.usable_area(spec.camera.altitude_m, spec.tilt_deg)?;
    let mut rng = flight_rng(spec.seed);
    let mut cases = draw_cases(spec, area, width_m, &mut rng);
    let export_dir = spec.out.join("baseline_frames");
    let map_top_left = if export {
        Some(export_map(spec, &world, &export_dir)?)
    } else {
        None
    };
    let total = cases.len() * spec.methods.len();
    let mut done = 0;
    let mut outcomes = Vec::new();
    let mut exported = Vec::new();
    for (id, slot) in cases.iter_mut().enumerate() {
        // Frames over the raster's holes are drawn again: the evaluation is of
        // alignment, not of coverage (which `align` reports as an error).
        let mut tries = 0;
        let mut frame = loop {
            let f = world
                .renderer
                .render(slot.truth)
                .step(|| format!("rendering frame {id}"))?;
            if f.valid_fraction() >= MIN_FRAME_VALID {
                break f;
            }
            tries += 1;
            if tries >= MAX_FRAME_DRAWS {
                return Err(RunError::Inputs(format!(
                    "no frame over imagery in {MAX_FRAME_DRAWS} random poses: the drone raster is mostly holes"
                )));
            }
            *slot = draw_case(spec, area, width_m, slot.wrong_prior, &mut rng);
        };
        let case = &*slot;
        if spec.photometric > 0.0 {
            perturb(&mut frame.rgb, spec.photometric, &mut rng);
        }
        spec.appearance.apply(&mut frame.rgb, &mut rng);
        let input = FrameInput {
            rgb: frame.rgb,
            valid: Some(frame.valid),
        };
        if export {
            exported.push(export_frame(spec, &world, &export_dir, id, case, &input)?);
        }
        for &method in &spec.methods {
            outcomes.push(align_case(&world, spec, id, case, &input, method));
            done += 1;
            progress(Progress {
                what: "alignments",
                done,
                total,
            });
        }
    }
    let mut rows: Vec<MethodMetrics> = spec
        .methods
        .iter()
        .map(|m| metrics(&method_name(*m), &outcomes))
        .collect();
    let embedder = world.aligner.embedder().identity().name.clone();
    let mut baselines = serde_json::Value::Null;
    if let Some(top_left) = map_top_left {
        let doc = json!({
            "map": {
                "file": "map.png",
                "gsd_m": spec.export_gsd,
                "top_left_x": top_left.x,
                "top_left_y": top_left.y,
                "crs": world.aligner.field().crs_name(),
            },
            "frames": exported,
        });
        write_output(
            &export_dir,
            "eval_frames.json",
            serde_json::to_string_pretty(&doc)?.as_bytes(),
        )?;
    }
    if let Some(tool) = &spec.baselines {
        let out = spec.out.join("baselines.json");
        run_baselines(tool, &export_dir, &out)?;
        let text = std::fs::read_to_string(&out).step(|| format!("reading {}", out.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).step(|| format!("{}: not JSON", out.display()))?;
        if let Some(ms) = v.get("methods").and_then(|m| m.as_array()) {
            for m in ms {
                let row: MethodMetrics = serde_json::from_value(m.clone())
                    .step(|| format!("{}: a method row is malformed", out.display()))?;
                rows.push(row);
            }
        }
        baselines = v;
    }
    let table = markdown_table(&rows, &embedder);
    let doc = json!({
        "embedder": embedder,
        "window_m": world.aligner.field().field().grid().window_m,
        // The rule behind the `accepted` columns; the records keep what any other
        // rule needs (tools/calibrate_rule.py).
        "accept_rule": world.aligner.accept_rule(),
        "accept_rule_file": spec.world.accept_rule.as_ref().map(|p| p.display().to_string()),
        "field": spec.world.field.display().to_string(),
        "drone_raster": spec.world.drone_raster.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "frames": spec.frames,
        "frame_px": spec.camera.frame_px,
        "frame_width_m": width_m,
        "altitude_m": spec.camera.altitude_m,
        "prior_frac": spec.prior_frac,
        "emax_m": spec.emax_m,
        "tilt_deg": spec.tilt_deg,
        "altitude_error": spec.altitude_error,
        "photometric": spec.photometric,
        "min_tilt_deg": spec.min_tilt_deg,
        "appearance": spec.appearance,
        "refine_heading_deg": spec.refine_heading,
        "refine_scale": spec.refine_scale,
        "seed": spec.seed,
        "methods": rows,
        "per_frame": &outcomes,
        "baselines_opencv": baselines.get("opencv").cloned().unwrap_or(serde_json::Value::Null),
    });
    write_output(&spec.out, "table.md", table.as_bytes())?;
    write_output(
        &spec.out,
        "eval.json",
        serde_json::to_string_pretty(&doc)?.as_bytes(),
    )?;
    Ok(EvalRun {
        table,
        outcomes,
        rule: world.aligner.accept_rule(),
        embedder,
        window_m: world.aligner.field().field().grid().window_m,
        rows,
    })
}

fn method_name(m: Method) -> String {
    format!(
        "embedmatch-{}",
        serde_json::to_value(m)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default()
    )
}

fn draw_cases(spec: &EvalSpec, area: Extent, width_m: f64, rng: &mut StdRng) -> Vec<Case> {
    let wrong = (spec.wrong_prior_share * spec.frames as f64).round() as usize;
    (0..spec.frames + wrong)
        .map(|k| draw_case(spec, area, width_m, k >= spec.frames, rng))
        .collect()
}

fn draw_case(
    spec: &EvalSpec,
    area: Extent,
    width_m: f64,
    wrong_prior: bool,
    rng: &mut StdRng,
) -> Case {
    let position = Point::new(
        rng.random_range(area.min_x..=area.max_x),
        rng.random_range(area.min_y..=area.max_y),
    );
    let truth = Pose {
        position,
        altitude_m: spec.camera.altitude_m,
        heading_deg: rng.random_range(0.0..360.0),
        pitch_deg: if spec.min_tilt_deg > 0.0 {
            let magnitude = rng.random_range(spec.min_tilt_deg..=spec.tilt_deg);
            if rng.random::<bool>() {
                magnitude
            } else {
                -magnitude
            }
        } else {
            random_tilt(spec.tilt_deg, rng)
        },
        roll_deg: random_tilt(spec.tilt_deg, rng),
    };
    let e = spec.altitude_error;
    let scale = if e > 0.0 {
        1.0 + rng.random_range(-e..=e)
    } else {
        1.0
    };
    let reported = Pose {
        altitude_m: truth.altitude_m * scale,
        ..truth
    };
    let r = if wrong_prior {
        spec.emax_m + rng.random_range(WRONG_PRIOR_BEYOND_M.0..=WRONG_PRIOR_BEYOND_M.1)
    } else {
        // Uniform on the disk.
        spec.prior_frac * width_m * rng.random::<f64>().sqrt()
    };
    let a = rng.random_range(0.0..std::f64::consts::TAU);
    Case {
        truth,
        reported,
        prior: position + Point::new(r * a.cos(), r * a.sin()),
        wrong_prior,
    }
}

/// Random colour gains, gamma and sensor noise of relative strength `s`.
fn perturb(rgb: &mut RgbImage, s: f64, rng: &mut StdRng) {
    let gains: [f64; 3] = std::array::from_fn(|_| 1.0 + rng.random_range(-0.3 * s..=0.3 * s));
    let gamma = 1.0 + rng.random_range(-0.4 * s..=0.4 * s);
    let noise = Normal::new(0.0, 8.0 * s).expect("a non-negative σ");
    for Rgb(p) in rgb.pixels_mut() {
        for c in 0..3 {
            let v = (f64::from(p[c]) / 255.0).powf(gamma) * 255.0 * gains[c] + noise.sample(rng);
            p[c] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
}

fn align_case(
    world: &SimWorld,
    spec: &EvalSpec,
    id: usize,
    case: &Case,
    input: &FrameInput,
    method: Method,
) -> Outcome {
    let req = AlignRequest {
        refine: RefineSpec {
            heading_deg: spec.refine_heading,
            scale: spec.refine_scale,
        },
        ..AlignRequest::at_pose(
            Lens::HfovDeg(spec.camera.hfov_deg),
            case.prior,
            &case.reported,
            spec.emax_m,
            method,
        )
    };
    let t = std::time::Instant::now();
    let result = world.aligner.align_frame(input, &req);
    let latency_ms = t.elapsed().as_secs_f64() * 1e3;
    let base = Outcome {
        id,
        method: method_name(method),
        x: None,
        y: None,
        error_m: None,
        accepted: false,
        latency_ms,
        wrong_prior: case.wrong_prior,
        detail: serde_json::Value::Null,
    };
    match result {
        Ok(fix) => {
            let p = fix.fix.position;
            let c = &fix.fix.confidence;
            Outcome {
                x: Some(p.x),
                y: Some(p.y),
                error_m: Some(p.distance(case.truth.position)),
                accepted: c.accepted,
                detail: json!({
                    "score": fix.fix.score,
                    "margin": c.margin,
                    "z": c.z,
                    "contrast": c.contrast,
                    "prominence": c.prominence,
                    "eligible": c.eligible,
                    "votes": c.votes,
                    "evaluations": fix.evaluations,
                    "scale": fix.scale_refined.then_some(fix.scale),
                    "scale_truth": case.truth.altitude_m / case.reported.altitude_m,
                }),
                ..base
            }
        }
        Err(e) => Outcome {
            detail: json!({"error": e.to_string()}),
            ..base
        },
    }
}

/// The satellite map for the baselines, at the export GSD over the field;
/// returns the map position of its outer top-left corner.
fn export_map(spec: &EvalSpec, world: &SimWorld, dir: &Path) -> Result<Point, RunError> {
    std::fs::create_dir_all(dir.join("frames")).step(|| format!("creating {}", dir.display()))?;
    // The world opened with these options already, so they parse.
    let opts = raster_options(spec.world.crs.as_deref())?;
    let mosaic = Mosaic::open(&spec.map_raster, &opts, world.crs.clone())
        .step(|| format!("map raster {}", display_paths(&spec.map_raster)))?;
    let f = world.aligner.field().field().grid().extent();
    let w = world.aligner.field().field().grid().window_m / 2.0;
    let img = mosaic.render_extent(f.shrunk(-w), spec.export_gsd)?;
    with_alpha(&img.rgb, Some(&img.valid))
        .save(dir.join("map.png"))
        .step(|| format!("writing {}", dir.join("map.png").display()))?;
    Ok(img.top_left)
}

/// RGB with a validity mask (255 = imaged) as RGBA.
fn with_alpha(rgb: &RgbImage, valid: Option<&image::GrayImage>) -> RgbaImage {
    RgbaImage::from_fn(rgb.width(), rgb.height(), |x, y| {
        let p = rgb.get_pixel(x, y).0;
        let a = valid.map_or(255, |v| v.get_pixel(x, y).0[0]);
        image::Rgba([p[0], p[1], p[2], a])
    })
}

/// The frame rectified north-up at the export GSD with the reported pose (what
/// the baselines know), as RGBA with the validity in alpha.
fn export_frame(
    spec: &EvalSpec,
    world: &SimWorld,
    dir: &Path,
    id: usize,
    case: &Case,
    input: &FrameInput,
) -> Result<serde_json::Value, RunError> {
    let pose = Pose {
        position: case.prior,
        ..case.reported
    };
    let camera = Camera::new(*world.renderer.intrinsics(), pose)?;
    let rect = rectify(
        &input.rgb,
        input.valid.as_ref(),
        &camera,
        &RectifyOptions::at_gsd(spec.export_gsd),
    )?;
    let img = &rect.image;
    let rgba = with_alpha(&img.rgb, img.valid.as_ref());
    let name = format!("frames/{id:04}.png");
    rgba.save(dir.join(&name))
        .step(|| format!("writing {}", dir.join(&name).display()))?;
    Ok(json!({
        "id": id,
        "file": name,
        "gsd_m": spec.export_gsd,
        "nadir_px": rect.nadir_px,
        "truth_x": case.truth.position.x,
        "truth_y": case.truth.position.y,
        "prior_x": case.prior.x,
        "prior_y": case.prior.y,
        "emax_m": spec.emax_m,
        "wrong_prior": case.wrong_prior,
    }))
}

/// Runs the baselines script (`tools/baselines.py`) on the exported frames.
fn run_baselines(baselines: &Baselines, export_dir: &Path, out: &Path) -> Result<(), RunError> {
    let script = &baselines.script;
    if !script.is_file() {
        return Err(RunError::Inputs(format!("{} is missing", script.display())));
    }
    let status = Command::new(&baselines.python)
        .arg(script)
        .arg(export_dir)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .status()
        .step(|| {
            format!(
                "running {} (needed for --baselines)",
                baselines.python.display()
            )
        })?;
    if !status.success() {
        return Err(RunError::Inputs(format!(
            "{} failed ({status}); does {} have OpenCV (tools/setup-baselines.sh)?",
            script.display(),
            baselines.python.display()
        )));
    }
    Ok(())
}
