//! Which EfficientNet-Lite0 layer to pool, at which working GSD: MEA peak
//! sharpness and alignment success on frames cut from real satellite tiles with
//! photometric and season changes.
//!
//! ```text
//! cargo run --release --example effnet_layers -- \
//!     --tiles ../shared/data/wildnav-tiles --weights cache/models/efficientnet-lite0.safetensors
//! ```
//!
//! For every tile, frame position and perturbation, the frame (64 m square) is
//! embedded as 13×13 windows of 16 m at a 4 m stride (the paper's 128/32 px on a
//! 512 px frame), the unchanged tile is embedded once, and MEA — the mean cosine
//! between frame windows and the map windows under them — is evaluated on a grid
//! of offsets ±16 m around the truth at 2 m spacing. Reported per layer and GSD:
//! success (argmax within one grid step of the truth), the margin MEA(truth) −
//! max MEA beyond 8 m, and the z-score of MEA(truth) over the search grid.

use candle_core::Device;
use embedmatch_core::stats::median;
use embedmatch_embed::effnet::{EffnetConfig, EffnetEmbedder, Tap};
use embedmatch_embed::{NorthUpImage, WindowSpec};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

const FRAME_M: f64 = 64.0;
const WINDOW_M: f64 = 16.0;
const WINDOW_STRIDE_M: f64 = 4.0;
const SEARCH_M: f64 = 20.0;
/// Frame magnified by this factor while its GSD is taken as unchanged.
const SCALE_ERROR: f64 = 1.06;
const SEARCH_STEP_M: f64 = 2.0;
const SIDELOBE_RADIUS_M: f64 = 8.0;
const METRES_PER_DEG_LAT: f64 = 110_574.0;
const METRES_PER_DEG_LON_EQUATOR: f64 = 111_320.0;

#[derive(Clone, Copy, Debug)]
enum Perturbation {
    Photometric,
    Season,
    BlurNoise,
    /// Season, photometric and blur together, and a 6 % scale error (altitude).
    Combined,
}

impl Perturbation {
    fn name(self) -> &'static str {
        match self {
            Perturbation::Photometric => "photometric",
            Perturbation::Season => "season",
            Perturbation::BlurNoise => "blur+noise",
            Perturbation::Combined => "all+6% scale",
        }
    }

    fn apply(self, img: &image::RgbImage, rng: &mut impl Rng) -> image::RgbImage {
        let noise = |rng: &mut dyn rand::RngCore, sigma: f64| -> f64 {
            // Sum of uniforms: close enough to Gaussian for a perturbation.
            let s: f64 = (0..4).map(|_| rng.random::<f64>() - 0.5).sum();
            s * sigma * (12.0f64 / 4.0).sqrt()
        };
        match self {
            Perturbation::Photometric => {
                let mut out = img.clone();
                for p in out.pixels_mut() {
                    for c in 0..3 {
                        let v = p.0[c] as f64 / 255.0;
                        let v = ((v - 0.5) * 0.8 + 0.5) * 1.2;
                        let v = v.clamp(0.0, 1.0).powf(1.3) * 255.0 + noise(rng, 6.0);
                        p.0[c] = v.round().clamp(0.0, 255.0) as u8;
                    }
                }
                out
            }
            Perturbation::Season => {
                // Late summer / autumn: greens to yellow-brown, less saturated, brighter.
                let mut out = img.clone();
                for p in out.pixels_mut() {
                    let [r, g, b] = p.0.map(|v| v as f64);
                    let grey = 0.3 * r + 0.59 * g + 0.11 * b;
                    let (r2, g2, b2) = (0.85 * r + 0.35 * g, 0.8 * g + 0.1 * r, 0.7 * b);
                    let mix = |x: f64| (0.6 * x + 0.4 * grey + 12.0).clamp(0.0, 255.0);
                    p.0 = [mix(r2) as u8, mix(g2) as u8, mix(b2) as u8];
                }
                out
            }
            Perturbation::Combined => {
                let (w, h) = img.dimensions();
                let zoomed = image::imageops::resize(
                    img,
                    (w as f64 * SCALE_ERROR).round() as u32,
                    (h as f64 * SCALE_ERROR).round() as u32,
                    image::imageops::FilterType::Triangle,
                );
                let (zw, zh) = zoomed.dimensions();
                let centred =
                    image::imageops::crop_imm(&zoomed, (zw - w) / 2, (zh - h) / 2, w, h).to_image();
                let s = Perturbation::Season.apply(&centred, rng);
                let p = Perturbation::Photometric.apply(&s, rng);
                Perturbation::BlurNoise.apply(&p, rng)
            }
            Perturbation::BlurNoise => {
                let mut out = image::imageops::blur(img, 1.5);
                for p in out.pixels_mut() {
                    for c in 0..3 {
                        p.0[c] = (p.0[c] as f64 + noise(rng, 5.0)).round().clamp(0.0, 255.0) as u8;
                    }
                }
                out
            }
        }
    }
}

/// Candidate pooled layers: a single tap or a concatenation of taps.
struct Candidate {
    name: String,
    taps: Vec<Tap>,
}

struct Stats {
    success: usize,
    n: usize,
    margin: Vec<f64>,
    z: Vec<f64>,
}

fn main() -> anyhow::Result<()> {
    let mut tiles_dir = PathBuf::from("../shared/data/wildnav-tiles");
    let mut weights = PathBuf::from("cache/models/efficientnet-lite0.safetensors");
    let mut gsds = vec![0.125, 0.25, 0.5];
    let mut frames_per_tile = 2usize;
    let mut max_tiles = 12usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || {
            args.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value"))
        };
        match a.as_str() {
            "--tiles" => tiles_dir = val()?.into(),
            "--weights" => weights = val()?.into(),
            "--gsd" => {
                gsds = val()?
                    .split(',')
                    .map(|s| s.parse())
                    .collect::<Result<_, _>>()?
            }
            "--frames-per-tile" => frames_per_tile = val()?.parse()?,
            "--max-tiles" => max_tiles = val()?.parse()?,
            other => anyhow::bail!("unknown argument {other}"),
        }
    }
    if !tiles_dir.exists() {
        println!("skipped: {} absent", tiles_dir.display());
        return Ok(());
    }
    let all_taps = vec![
        Tap::Block(4),
        Tap::Block(7),
        Tap::Block(10),
        Tap::Block(14),
        Tap::Block(15),
        Tap::Head,
    ];
    let mut candidates: Vec<Candidate> = all_taps
        .iter()
        .map(|t| Candidate {
            name: t.name(),
            taps: vec![*t],
        })
        .collect();
    candidates.push(Candidate {
        name: "block10+head".into(),
        taps: vec![Tap::Block(10), Tap::Head],
    });
    candidates.push(Candidate {
        name: "block7+block10".into(),
        taps: vec![Tap::Block(7), Tap::Block(10)],
    });
    let perturbations = [
        Perturbation::Photometric,
        Perturbation::Season,
        Perturbation::BlurNoise,
        Perturbation::Combined,
    ];

    let mut tiles: Vec<PathBuf> = std::fs::read_dir(&tiles_dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    tiles.sort();
    tiles.truncate(max_tiles);

    println!("| gsd m/px | layer | perturbation | success | median margin | median z |");
    println!("|---|---|---|---|---|---|");
    for &gsd in &gsds {
        let cfg = EffnetConfig {
            taps: all_taps.clone(),
            working_gsd_m: gsd,
            ..EffnetConfig::default()
        };
        let emb = EffnetEmbedder::load(&weights, cfg, &Device::Cpu)?;
        let offsets: Vec<usize> = all_taps
            .iter()
            .scan(0, |o, t| {
                let start = *o;
                *o += t.channels();
                Some(start)
            })
            .collect();
        // stats[candidate][perturbation]
        let mut stats: Vec<Vec<Stats>> = candidates
            .iter()
            .map(|_| {
                perturbations
                    .iter()
                    .map(|_| Stats {
                        success: 0,
                        n: 0,
                        margin: Vec::new(),
                        z: Vec::new(),
                    })
                    .collect()
            })
            .collect();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for tile in &tiles {
            let rgb = image::open(tile)?.to_rgb8();
            let tile_gsd = tile_gsd_m(&tile.with_extension("pgw"))?;
            let map = emb.dense_features(&NorthUpImage {
                rgb: rgb.clone(),
                gsd_m: tile_gsd,
                valid: None,
            })?;
            let (ext_x, ext_y) = (
                rgb.width() as f64 * tile_gsd,
                rgb.height() as f64 * tile_gsd,
            );
            for _ in 0..frames_per_tile {
                let margin = SEARCH_M + 1.0;
                let fx = rng.random_range(margin..ext_x - FRAME_M - margin);
                let fy = rng.random_range(margin..ext_y - FRAME_M - margin);
                let px = (fx / tile_gsd).round() as u32;
                let py = (fy / tile_gsd).round() as u32;
                let side_px = (FRAME_M / tile_gsd).ceil() as u32;
                let (fx, fy) = (px as f64 * tile_gsd, py as f64 * tile_gsd);
                let crop = image::imageops::crop_imm(&rgb, px, py, side_px, side_px).to_image();
                let frame_extent = side_px as f64 * tile_gsd;
                let local = window_grid(frame_extent);
                for (pi, pert) in perturbations.iter().enumerate() {
                    let frame_img = pert.apply(&crop, &mut rng);
                    let fv = emb.dense_features(&NorthUpImage {
                        rgb: frame_img,
                        gsd_m: tile_gsd,
                        valid: None,
                    })?;
                    let fvec = fv.pool(&WindowSpec {
                        side_m: WINDOW_M,
                        centres_m: local.clone(),
                    })?;
                    let steps = (SEARCH_M / SEARCH_STEP_M).round() as i32;
                    // mea[candidate][offset index]
                    let mut mea: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); candidates.len()];
                    for oy in -steps..=steps {
                        for ox in -steps..=steps {
                            let (dx, dy) = (ox as f64 * SEARCH_STEP_M, oy as f64 * SEARCH_STEP_M);
                            let centres: Vec<[f64; 2]> = local
                                .iter()
                                .map(|&[x, y]| [fx + x + dx, fy + y + dy])
                                .collect();
                            let mv = map.pool(&WindowSpec {
                                side_m: WINDOW_M,
                                centres_m: centres,
                            })?;
                            let d = map.dims();
                            for (ci, cand) in candidates.iter().enumerate() {
                                let mut total = 0.0;
                                for k in 0..local.len() {
                                    let mut c = 0.0;
                                    for t in &cand.taps {
                                        let ti = all_taps.iter().position(|x| x == t).unwrap_or(0);
                                        let (o, n) = (offsets[ti], t.channels());
                                        let a = &fvec[k * d + o..k * d + o + n];
                                        let b = &mv[k * d + o..k * d + o + n];
                                        // Segments are scaled by 1/sqrt(all taps): undo.
                                        c += a
                                            .iter()
                                            .zip(b)
                                            .map(|(x, y)| (x * y) as f64)
                                            .sum::<f64>()
                                            * all_taps.len() as f64;
                                    }
                                    total += c / cand.taps.len() as f64;
                                }
                                mea[ci].push((dx, dy, total / local.len() as f64));
                            }
                        }
                    }
                    for (ci, m) in mea.iter().enumerate() {
                        let truth = m
                            .iter()
                            .find(|(x, y, _)| *x == 0.0 && *y == 0.0)
                            .map_or(f64::NAN, |v| v.2);
                        let best = m
                            .iter()
                            .cloned()
                            .fold(
                                (0.0, 0.0, f64::NEG_INFINITY),
                                |a, b| if b.2 > a.2 { b } else { a },
                            );
                        let side = m
                            .iter()
                            .filter(|(x, y, _)| x.hypot(*y) >= SIDELOBE_RADIUS_M)
                            .map(|v| v.2)
                            .fold(f64::NEG_INFINITY, f64::max);
                        let mean = m.iter().map(|v| v.2).sum::<f64>() / m.len() as f64;
                        let sd = (m.iter().map(|v| (v.2 - mean).powi(2)).sum::<f64>()
                            / m.len() as f64)
                            .sqrt();
                        let s = &mut stats[ci][pi];
                        s.n += 1;
                        if best.0.abs() <= SEARCH_STEP_M && best.1.abs() <= SEARCH_STEP_M {
                            s.success += 1;
                        }
                        s.margin.push(truth - side);
                        s.z.push((truth - mean) / sd.max(1e-12));
                    }
                }
            }
        }
        for (ci, cand) in candidates.iter().enumerate() {
            for (pi, pert) in perturbations.iter().enumerate() {
                let s = &mut stats[ci][pi];
                println!(
                    "| {gsd} | {} | {} | {}/{} | {:.4} | {:.2} |",
                    cand.name,
                    pert.name(),
                    s.success,
                    s.n,
                    median(&s.margin),
                    median(&s.z)
                );
            }
        }
    }
    Ok(())
}

/// 13×13 window centres on the frame, metres from its top-left corner.
fn window_grid(extent: f64) -> Vec<[f64; 2]> {
    let n = ((FRAME_M - WINDOW_M) / WINDOW_STRIDE_M).round() as usize + 1;
    let start = (extent - (n - 1) as f64 * WINDOW_STRIDE_M) / 2.0;
    (0..n)
        .flat_map(|r| {
            (0..n).map(move |c| {
                [
                    start + c as f64 * WINDOW_STRIDE_M,
                    start + r as f64 * WINDOW_STRIDE_M,
                ]
            })
        })
        .collect()
}

/// Mean metres per pixel from an ESRI world file in EPSG:4326 degrees.
fn tile_gsd_m(pgw: &std::path::Path) -> anyhow::Result<f64> {
    let text = std::fs::read_to_string(pgw)?;
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    anyhow::ensure!(v.len() == 6, "{}: expected 6 numbers", pgw.display());
    let lat = v[5].to_radians();
    let dx = v[0].abs() * METRES_PER_DEG_LON_EQUATOR * lat.cos();
    let dy = v[3].abs() * METRES_PER_DEG_LAT;
    Ok((dx + dy) / 2.0)
}
