//! Flight-time alignment on procedural two-season scenes with the dense embedder:
//! the field is prepared from the summer map, frames are rendered from the autumn
//! map at random poses (heading 0–360°, tilt, altitude error) and aligned from a
//! prior `--prior-err` metres off. Prints the success rate, the acceptance share,
//! the precision of accepted fixes and stage timings; `--calibrate` also runs
//! priors whose truth lies outside e_max and searches the acceptance thresholds
//! for which at least 99 % of accepted fixes are within 2 m.
//!
//! ```text
//! cargo run --release --example online_eval -- --frames 60 --calibrate
//! ```

#[path = "../tests/support/online_common.rs"]
mod common;
#[path = "../tests/support/inputs.rs"]
mod inputs;

use common::*;
use embedmatch_core::align::{AcceptRule, Method};
use embedmatch_online::{AlignRequest, Aligner, AlignerSettings, EmbedderOptions, RefineSpec};

struct Args {
    frames: usize,
    seeds: Vec<u64>,
    tilt: f64,
    alt_err: f64,
    heading_err: f64,
    prior_err: f64,
    emax: f64,
    refine_heading: Option<f64>,
    refine_scale: Option<f64>,
    calibrate: bool,
    method: Method,
}

fn parse() -> Args {
    let mut a = Args {
        frames: 40,
        seeds: vec![5, 11],
        tilt: 20.0,
        alt_err: 0.05,
        heading_err: 0.0,
        prior_err: 0.3 * FRAME_WIDTH_M,
        emax: 30.0,
        refine_heading: None,
        refine_scale: None,
        calibrate: false,
        method: Method::Search,
    };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    let num = |i: usize| -> f64 {
        argv.get(i + 1)
            .and_then(|s| s.parse().ok())
            .expect("number")
    };
    while i < argv.len() {
        match argv[i].as_str() {
            "--frames" => a.frames = num(i) as usize,
            "--seeds" => {
                a.seeds = argv[i + 1]
                    .split(',')
                    .map(|s| s.parse().expect("seed"))
                    .collect()
            }
            "--tilt" => a.tilt = num(i),
            "--alt-err" => a.alt_err = num(i),
            "--heading-err" => a.heading_err = num(i),
            "--prior-err" => a.prior_err = num(i),
            "--emax" => a.emax = num(i),
            "--refine-heading" => a.refine_heading = Some(num(i)),
            "--refine-scale" => a.refine_scale = Some(num(i)),
            "--method" => {
                a.method = match argv[i + 1].as_str() {
                    "paper" => Method::Paper,
                    "adam" => Method::Adam,
                    "global" => Method::Global,
                    _ => Method::Search,
                }
            }
            "--calibrate" => {
                a.calibrate = true;
                i += 1;
                continue;
            }
            other => panic!("unknown argument {other}"),
        }
        i += 2;
    }
    a
}

#[derive(Clone, Copy)]
struct Record {
    error_m: f64,
    dx: f64,
    dy: f64,
    z: f64,
    margin: f64,
    on_rim: bool,
    peak_gap_ok: bool,
    wrong_prior: bool,
}

fn main() {
    let args = parse();
    let weights = inputs::effnet_weights();
    if !weights.is_file() {
        eprintln!(
            "error: {} not found: run tools/fetch-weights.sh",
            weights.display()
        );
        std::process::exit(1);
    }
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (cell_m, gsd) = (env("FIELD_CELL", CELL_M), env("EFFNET_GSD", FIELD_GSD_M));
    let config = embedmatch_embed::effnet::EffnetConfig {
        working_gsd_m: gsd,
        ..Default::default()
    };
    let embedder = load_effnet_with(config);
    let mut records = Vec::new();
    let mut times = Vec::new();
    for &seed in &args.seeds {
        let mut fx = SceneFixture::new(seed);
        if std::env::var_os("SUMMER_FRAMES").is_some() {
            let px = fx.autumn.rgb.width();
            fx.autumn = fx
                .scene
                .map_raster(
                    embedmatch_sim::scene::Domain::Summer,
                    fx.top_left(),
                    FRAME_MAP_GSD_M,
                    px,
                    px,
                )
                .unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let region =
            fx.prep_summer_region_with(&embedder, &dir.path().join("r"), |_, _| true, cell_m, gsd);
        let options = EmbedderOptions {
            weights: Some(weights.clone()),
            ..Default::default()
        };
        // Record raw statistics; thresholds are applied afterwards.
        let settings = AlignerSettings {
            accept: Some(AcceptRule {
                min_margin: f64::NEG_INFINITY,
                min_z: f64::NEG_INFINITY,
                ..Default::default()
            }),
            ..Default::default()
        };
        let aligner = Aligner::open(&region, &options, settings).unwrap();
        let runs: &[bool] = if args.calibrate {
            &[false, true]
        } else {
            &[false]
        };
        for &wrong in runs {
            let prior_err = if wrong {
                args.emax + 15.0
            } else {
                args.prior_err
            };
            for (k, case) in cases(
                &fx,
                args.frames,
                seed * 1000 + 7,
                args.tilt,
                args.alt_err,
                prior_err,
            )
            .iter()
            .enumerate()
            {
                let frame = fx.frame(case.truth);
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                let req = AlignRequest {
                    heading_deg: case.truth.heading_deg + sign * args.heading_err,
                    method: args.method,
                    refine: RefineSpec {
                        heading_deg: args.refine_heading,
                        scale: args.refine_scale,
                    },
                    ..request(case, args.emax)
                };
                match aligner.align_frame(&frame, &req) {
                    Ok(fix) => {
                        let c = &fix.fix.confidence;
                        let error_m = fix.fix.position.distance(case.truth.position);
                        records.push(Record {
                            error_m,
                            dx: fix.fix.position.x - case.truth.position.x,
                            dy: fix.fix.position.y - case.truth.position.y,
                            z: c.z,
                            margin: c.margin,
                            on_rim: c.on_rim,
                            peak_gap_ok: c.accepted,
                            wrong_prior: wrong,
                        });
                        times.push(fix.timings);
                    }
                    Err(e) => println!("seed {seed} case {k}: error {e}"),
                }
            }
        }
    }
    let right: Vec<&Record> = records.iter().filter(|r| !r.wrong_prior).collect();
    let n = right.len().max(1) as f64;
    let within = |m: f64| right.iter().filter(|r| r.error_m <= m).count() as f64 / n;
    let mut errs: Vec<f64> = right.iter().map(|r| r.error_m).collect();
    errs.sort_by(f64::total_cmp);
    println!(
        "frames {} (seeds {:?}), tilt ≤ {}°, altitude ±{} %, heading error {}°, prior {} m off, e_max {} m, method {:?}, refine heading {:?} scale {:?}",
        right.len(), args.seeds, args.tilt, 100.0 * args.alt_err, args.heading_err, args.prior_err, args.emax, args.method, args.refine_heading, args.refine_scale
    );
    println!(
        "within 1 m: {:.1} %   within 2 m: {:.1} %   median error {:.2} m   p90 {:.2} m",
        100.0 * within(1.0),
        100.0 * within(2.0),
        errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN),
        errs.get(errs.len() * 9 / 10).copied().unwrap_or(f64::NAN)
    );
    let med = |f: &dyn Fn(&embedmatch_online::StageTimings) -> f64| {
        let mut v: Vec<f64> = times.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    println!(
        "median ms: rectify {:.1} embed {:.1} align {:.2} total {:.1}",
        med(&|t| t.rectify_ms),
        med(&|t| t.embed_ms),
        med(&|t| t.align_ms),
        med(&|t| t.total_ms)
    );
    for r in &records {
        println!(
            "record wrong_prior={} error={:.2} d=({:+.2},{:+.2}) z={:.2} margin={:.4} rim={} ok={}",
            r.wrong_prior, r.error_m, r.dx, r.dy, r.z, r.margin, r.on_rim, r.peak_gap_ok
        );
    }
    if args.calibrate {
        calibrate(&records);
    }
}

/// The (min_z, min_margin) pair with the largest acceptance share of correct-prior
/// frames among those whose accepted fixes (correct and wrong priors together) are
/// at least 99 % within 2 m.
fn calibrate(records: &[Record]) {
    let mut best: Option<(f64, f64, f64, f64, usize)> = None;
    for zi in 0..=40 {
        let min_z = 1.0 + 0.1 * zi as f64;
        for mi in 0..=40 {
            let min_margin = 0.0025 * mi as f64;
            let acc: Vec<&Record> = records
                .iter()
                .filter(|r| r.peak_gap_ok && r.z >= min_z && r.margin >= min_margin)
                .collect();
            if acc.is_empty() {
                continue;
            }
            let good = acc.iter().filter(|r| r.error_m <= 2.0).count();
            let precision = good as f64 / acc.len() as f64;
            let share = records
                .iter()
                .filter(|r| {
                    !r.wrong_prior && r.peak_gap_ok && r.z >= min_z && r.margin >= min_margin
                })
                .count() as f64
                / records.iter().filter(|r| !r.wrong_prior).count().max(1) as f64;
            if precision >= 0.99 && best.is_none_or(|b| share > b.2) {
                best = Some((min_z, min_margin, share, precision, acc.len()));
            }
        }
    }
    match best {
        Some((z, m, share, precision, n)) => println!(
            "calibrated: min_z {z:.2} min_margin {m:.4}: accepts {:.1} % of correct-prior frames, {:.1} % of {n} accepted fixes within 2 m",
            100.0 * share,
            100.0 * precision
        ),
        None => println!("calibration: no thresholds reach 99 % precision"),
    }
}
