//! `embedmatch eval`: alignment accuracy on frames with known truth.
//!
//! Frames are rendered from the drone raster at random poses (any heading, tilt up
//! to `--tilt-deg`, a barometric altitude error) and aligned from priors up to
//! `--prior-frac` of the frame width off; a share of frames gets a prior whose
//! truth lies outside e_max, to measure how often a wrong fix is accepted. Every
//! method sees the same frames. `--export` writes the frames, rectified north-up,
//! and the satellite map for the classical baselines (`tools/baselines.py`);
//! `--baselines` also runs them and merges their rows into the table.

use super::sim::{output_dir, write_output, CameraArgs, RuleUse, SimWorld, WorldArgs};
use anyhow::{bail, Context, Result};
use embedmatch_core::align::{Method, MAX_EMAX_M};
use embedmatch_core::camera::{rectify, Camera, Pose, RectifyOptions};
use embedmatch_core::geo::{Mosaic, OpenOptions};
use embedmatch_core::geom::{Extent, Point};
use embedmatch_online::{AlignRequest, AlignerSettings, FrameInput, Lens, RefineSpec};
use embedmatch_sim::evaluation::{markdown_table, metrics, MethodMetrics, Outcome};
use embedmatch_sim::flight::{flight_rng, random_tilt};
use image::{Rgb, RgbImage, RgbaImage};
use indicatif::{ProgressBar, ProgressStyle};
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

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    #[command(flatten)]
    pub world: WorldArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Frames with a correct prior (wrong-prior frames come on top).
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Initial error: up to this share of the frame's ground width (uniform on a disk).
    #[arg(long, default_value_t = 0.3)]
    pub prior_frac: f64,
    /// Search radius around the prior, metres.
    #[arg(long, default_value_t = 30.0)]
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
    /// Export and run tools/baselines.py (python3 with opencv-python-headless).
    #[arg(long)]
    pub baselines: bool,
    /// Output directory: eval.json, table.md (and baseline_frames/).
    #[arg(long)]
    pub out: PathBuf,
}

/// A frame with its truth and prior.
#[derive(Clone, Copy)]
struct Case {
    truth: Pose,
    reported: Pose,
    prior: Point,
    wrong_prior: bool,
}

pub fn run(args: Args) -> Result<()> {
    let table = evaluate(&args)?;
    println!("{table}");
    println!("wrote {}", args.out.join("eval.json").display());
    Ok(())
}

/// Runs the evaluation and returns the table (markdown).
pub fn evaluate(args: &Args) -> Result<String> {
    if args.frames == 0 || args.frames > MAX_EVAL_FRAMES {
        bail!("--frames must be 1–{MAX_EVAL_FRAMES}, got {}", args.frames);
    }
    if !(args.prior_frac.is_finite() && (0.0..=2.0).contains(&args.prior_frac)) {
        bail!("--prior-frac must be 0–2, got {}", args.prior_frac);
    }
    if !(args.emax_m.is_finite() && args.emax_m > 0.0 && args.emax_m <= MAX_EMAX_M) {
        bail!(
            "--emax-m must be a positive number of metres up to {MAX_EMAX_M}, got {}",
            args.emax_m
        );
    }
    if !(args.tilt_deg.is_finite() && (0.0..=30.0).contains(&args.tilt_deg)) {
        bail!("--tilt-deg must be 0–30, got {}", args.tilt_deg);
    }
    if !(args.altitude_error.is_finite() && (0.0..0.5).contains(&args.altitude_error)) {
        bail!(
            "--altitude-error must be 0–0.5, got {}",
            args.altitude_error
        );
    }
    if !(args.wrong_prior_share.is_finite() && (0.0..=1.0).contains(&args.wrong_prior_share)) {
        bail!(
            "--wrong-prior-share must be 0–1, got {}",
            args.wrong_prior_share
        );
    }
    if !(args.photometric.is_finite() && (0.0..=1.0).contains(&args.photometric)) {
        bail!("--photometric must be 0–1, got {}", args.photometric);
    }
    if args.methods.is_empty() {
        bail!("--methods is empty");
    }
    RefineSpec {
        heading_deg: args.refine_heading,
        scale: args.refine_scale,
    }
    .validate()
    .context("--refine-heading / --refine-scale")?;
    let export = args.export || args.baselines;
    if export && args.map_raster.is_empty() {
        bail!("--export and --baselines need --map-raster (the satellite raster of the field)");
    }
    if !(args.export_gsd.is_finite() && args.export_gsd > 0.0) {
        bail!("--export-gsd must be positive, got {}", args.export_gsd);
    }
    output_dir(&args.out)?;
    let settings = AlignerSettings::default();
    let mut world = args.world.open(&args.camera, settings)?;
    world.use_rule(RuleUse::Align)?;
    let width_m = args.camera.frame_width_m();
    let area = world.usable_area(args.camera.altitude, args.tilt_deg)?;
    let mut rng = flight_rng(args.seed);
    let mut cases = draw_cases(args, area, width_m, &mut rng);
    let export_dir = args.out.join("baseline_frames");
    let map_top_left = if export {
        Some(export_map(args, &world, &export_dir)?)
    } else {
        None
    };
    let bar = ProgressBar::new((cases.len() * args.methods.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("evaluating {bar:30} {pos}/{len} alignments ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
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
                .with_context(|| format!("rendering frame {id}"))?;
            if f.valid_fraction() >= MIN_FRAME_VALID {
                break f;
            }
            tries += 1;
            if tries >= MAX_FRAME_DRAWS {
                bail!(
                    "no frame over imagery in {MAX_FRAME_DRAWS} random poses: the drone raster is mostly holes"
                );
            }
            *slot = draw_case(args, area, width_m, slot.wrong_prior, &mut rng);
        };
        let case = &*slot;
        if args.photometric > 0.0 {
            perturb(&mut frame.rgb, args.photometric, &mut rng);
        }
        let input = FrameInput {
            rgb: frame.rgb,
            valid: Some(frame.valid),
        };
        if export {
            exported.push(export_frame(args, &world, &export_dir, id, case, &input)?);
        }
        for &method in &args.methods {
            outcomes.push(align_case(&world, args, id, case, &input, method));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let mut rows: Vec<MethodMetrics> = args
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
                "gsd_m": args.export_gsd,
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
    if args.baselines {
        let out = args.out.join("baselines.json");
        run_baselines(&export_dir, &out)?;
        let text =
            std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", out.display()))?;
        if let Some(ms) = v.get("methods").and_then(|m| m.as_array()) {
            for m in ms {
                let row: MethodMetrics = serde_json::from_value(m.clone())
                    .with_context(|| format!("{}: a method row is malformed", out.display()))?;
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
        "accept_rule_file": args.world.accept_rule.as_ref().map(|p| p.display().to_string()),
        "field": args.world.field.display().to_string(),
        "drone_raster": args.world.drone_raster.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "frames": args.frames,
        "frame_px": args.camera.frame_px,
        "frame_width_m": width_m,
        "altitude_m": args.camera.altitude,
        "prior_frac": args.prior_frac,
        "emax_m": args.emax_m,
        "tilt_deg": args.tilt_deg,
        "altitude_error": args.altitude_error,
        "photometric": args.photometric,
        "refine_heading_deg": args.refine_heading,
        "refine_scale": args.refine_scale,
        "seed": args.seed,
        "methods": rows,
        "per_frame": outcomes,
        "baselines_opencv": baselines.get("opencv").cloned().unwrap_or(serde_json::Value::Null),
    });
    write_output(&args.out, "table.md", table.as_bytes())?;
    write_output(
        &args.out,
        "eval.json",
        serde_json::to_string_pretty(&doc)?.as_bytes(),
    )?;
    Ok(table)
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

fn draw_cases(args: &Args, area: Extent, width_m: f64, rng: &mut StdRng) -> Vec<Case> {
    let wrong = (args.wrong_prior_share * args.frames as f64).round() as usize;
    (0..args.frames + wrong)
        .map(|k| draw_case(args, area, width_m, k >= args.frames, rng))
        .collect()
}

fn draw_case(args: &Args, area: Extent, width_m: f64, wrong_prior: bool, rng: &mut StdRng) -> Case {
    let position = Point::new(
        rng.random_range(area.min_x..=area.max_x),
        rng.random_range(area.min_y..=area.max_y),
    );
    let truth = Pose {
        position,
        altitude_m: args.camera.altitude,
        heading_deg: rng.random_range(0.0..360.0),
        pitch_deg: random_tilt(args.tilt_deg, rng),
        roll_deg: random_tilt(args.tilt_deg, rng),
    };
    let e = args.altitude_error;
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
        args.emax_m + rng.random_range(WRONG_PRIOR_BEYOND_M.0..=WRONG_PRIOR_BEYOND_M.1)
    } else {
        // Uniform on the disk.
        args.prior_frac * width_m * rng.random::<f64>().sqrt()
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
    args: &Args,
    id: usize,
    case: &Case,
    input: &FrameInput,
    method: Method,
) -> Outcome {
    let req = AlignRequest {
        refine: RefineSpec {
            heading_deg: args.refine_heading,
            scale: args.refine_scale,
        },
        ..AlignRequest::at_pose(
            Lens::HfovDeg(args.camera.hfov),
            case.prior,
            &case.reported,
            args.emax_m,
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
fn export_map(args: &Args, world: &SimWorld, dir: &Path) -> Result<Point> {
    std::fs::create_dir_all(dir.join("frames"))
        .with_context(|| format!("creating {}", dir.display()))?;
    let opts = OpenOptions {
        crs: args
            .world
            .crs
            .as_deref()
            .map(embedmatch_core::geo::Crs::parse)
            .transpose()?,
        ..OpenOptions::default()
    };
    let mosaic = Mosaic::open(&args.map_raster, &opts, world.crs.clone())
        .with_context(|| format!("map raster {}", super::sim::display_paths(&args.map_raster)))?;
    let f = world.aligner.field().field().grid().extent();
    let w = world.aligner.field().field().grid().window_m / 2.0;
    let img = mosaic.render_extent(f.shrunk(-w), args.export_gsd)?;
    with_alpha(&img.rgb, Some(&img.valid))
        .save(dir.join("map.png"))
        .with_context(|| format!("writing {}", dir.join("map.png").display()))?;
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
    args: &Args,
    world: &SimWorld,
    dir: &Path,
    id: usize,
    case: &Case,
    input: &FrameInput,
) -> Result<serde_json::Value> {
    let pose = Pose {
        position: case.prior,
        ..case.reported
    };
    let camera = Camera::new(*world.renderer.intrinsics(), pose)?;
    let rect = rectify(
        &input.rgb,
        input.valid.as_ref(),
        &camera,
        &RectifyOptions::at_gsd(args.export_gsd),
    )?;
    let img = &rect.image;
    let rgba = with_alpha(&img.rgb, img.valid.as_ref());
    let name = format!("frames/{id:04}.png");
    rgba.save(dir.join(&name))
        .with_context(|| format!("writing {}", dir.join(&name).display()))?;
    Ok(json!({
        "id": id,
        "file": name,
        "gsd_m": args.export_gsd,
        "nadir_px": rect.nadir_px,
        "truth_x": case.truth.position.x,
        "truth_y": case.truth.position.y,
        "prior_x": case.prior.x,
        "prior_y": case.prior.y,
        "emax_m": args.emax_m,
        "wrong_prior": case.wrong_prior,
    }))
}

/// Runs tools/baselines.py on the exported frames.
fn run_baselines(export_dir: &Path, out: &Path) -> Result<()> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/baselines.py");
    if !script.is_file() {
        bail!("{} is missing", script.display());
    }
    let status = Command::new("python3")
        .arg(&script)
        .arg(export_dir)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .status()
        .context("running python3 (needed for --baselines)")?;
    if !status.success() {
        bail!(
            "{} failed ({status}); is opencv-python-headless installed (pip install opencv-python-headless)?",
            script.display()
        );
    }
    Ok(())
}
