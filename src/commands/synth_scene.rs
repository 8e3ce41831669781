//! `embedmatch synth …`: synthetic data generators. `synth scene` writes a
//! procedural aerial scene as georeferenced GeoTIFFs, one per appearance domain;
//! `synth frame` (its own module) photographs a raster from a pose.

use anyhow::{bail, Context};
use embedmatch_core::geom::Point;
use embedmatch_sim::scene::{
    Domain, Preview, Scene, SceneSpec, DEFAULT_GSD_M, DEFAULT_SIZE_M, DEFAULT_TOP_LEFT,
    EPSG_UTM_34N,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct SynthArgs {
    #[command(subcommand)]
    pub command: SynthCommand,
}

#[derive(clap::Subcommand)]
pub enum SynthCommand {
    /// Procedural aerial scene (one layout) as GeoTIFFs in two seasons:
    /// summer.tif (the satellite map) and autumn.tif (what the drone sees).
    Scene(SceneArgs),
    /// A camera frame at a known pose over a georeferenced raster (PNG or JPEG),
    /// e.g. for trying `embedmatch align` on a frame whose truth is known.
    Frame(super::synth_frame::FrameArgs),
}

#[derive(clap::Args)]
pub struct SceneArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Side of the square scene, metres.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_SIZE_M)]
    pub size_m: f64,
    /// Ground sample distance, metres per pixel.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_GSD_M)]
    pub gsd: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Easting of the top-left corner in UTM 34N (EPSG:32634), metres.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_TOP_LEFT.x)]
    pub origin_e: f64,
    /// Northing of the top-left corner in UTM 34N (EPSG:32634), metres.
    #[arg(long, allow_negative_numbers = true, default_value_t = DEFAULT_TOP_LEFT.y)]
    pub origin_n: f64,
    /// Domains to render (comma-separated): summer, autumn.
    #[arg(long, value_delimiter = ',', default_value = "summer,autumn")]
    pub domains: Vec<String>,
    /// Also write `<domain>_preview.png` at most this many pixels on a side (0: none).
    #[arg(long, default_value_t = 0)]
    pub preview_px: u32,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    match args.command {
        SynthCommand::Scene(a) => run_scene(a),
        SynthCommand::Frame(a) => super::synth_frame::run(a),
    }
}

fn parse_domain(s: &str) -> anyhow::Result<Domain> {
    Domain::ALL
        .into_iter()
        .find(|d| d.name() == s.trim())
        .with_context(|| format!("unknown domain {s:?} (expected summer or autumn)"))
}

fn run_scene(a: SceneArgs) -> anyhow::Result<()> {
    let domains: Vec<Domain> = a
        .domains
        .iter()
        .map(|s| parse_domain(s))
        .collect::<anyhow::Result<_>>()?;
    if domains.is_empty() {
        bail!("--domains is empty");
    }
    let spec = SceneSpec {
        top_left: Point::new(a.origin_e, a.origin_n),
        epsg: EPSG_UTM_34N,
        ..SceneSpec::square(a.size_m, a.gsd, a.seed)
    };
    spec.validate().context("invalid scene options")?;
    if a.out.exists() && !a.out.is_dir() {
        bail!("{}: exists and is not a directory", a.out.display());
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let t0 = Instant::now();
    let scene = Scene::generate(spec.clone()).context("generating the scene")?;
    let (w, h) = spec.size_px();
    eprintln!(
        "layout: {} buildings, {} trees, {} roads in {:.2} s",
        scene.stats().buildings,
        scene.stats().trees,
        scene.layout().lines.len(),
        t0.elapsed().as_secs_f64()
    );
    let mut timings = Vec::new();
    for d in &domains {
        let path = a.out.join(format!("{}.tif", d.name()));
        let bar = ProgressBar::new(h);
        bar.set_style(
            ProgressStyle::with_template(
                "{msg:>7} [{bar:40}] {pos}/{len} rows {per_sec} ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_message(d.name());
        let mut preview =
            (a.preview_px > 0).then(|| Preview::new(w as u32, h as u32, a.preview_px));
        let t = Instant::now();
        scene
            .write_geotiff(
                *d,
                &path,
                &mut |done, _| bar.set_position(done),
                preview.as_mut(),
            )
            .with_context(|| format!("writing {}", path.display()))?;
        bar.finish_and_clear();
        let secs = t.elapsed().as_secs_f64();
        timings.push((d.name(), secs));
        eprintln!("{}: {w}×{h} px in {secs:.1} s", path.display());
        if let Some(p) = preview {
            let pp = a.out.join(format!("{}_preview.png", d.name()));
            p.image()
                .save(&pp)
                .with_context(|| format!("writing {}", pp.display()))?;
        }
    }
    let meta = serde_json::json!({
        "spec": spec,
        "crs": format!("EPSG:{}", spec.epsg),
        "size_px": [w, h],
        "domains": domains.iter().map(|d| {
            let s = d.sun();
            serde_json::json!({
                "name": d.name(),
                "file": format!("{}.tif", d.name()),
                "sun_azimuth_deg": s.azimuth_deg,
                "sun_elevation_deg": s.elevation_deg,
            })
        }).collect::<Vec<_>>(),
        "stats": scene.stats(),
        "render_seconds": timings.iter().map(|(n, s)| (n.to_string(), *s)).collect::<std::collections::BTreeMap<_, _>>(),
    });
    let meta_path = a.out.join("scene.json");
    std::fs::write(&meta_path, serde_json::to_string_pretty(&meta)?)
        .with_context(|| format!("writing {}", meta_path.display()))?;
    Ok(())
}
