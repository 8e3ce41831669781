//! `embedmatch-prep`: embeds every window of georeferenced imagery into an
//! embedding-field region, once, before a flight. Parses, calls `embedmatch_online::prep`,
//! prints.

mod finish;
mod plan;

use anyhow::Context;
use clap::Parser;
use embedmatch_core::field::{Provenance, StorageDtype};
use embedmatch_core::geo::Crs;
use embedmatch_embed::projection::{ProjectedEmbedder, Projection};
use embedmatch_online::prep::coverage::Coverage;
use embedmatch_online::prep::inputs::{absolute, default_region_name, fingerprint, open_mosaic};
use embedmatch_online::prep::settings::{DEFAULT_STRIDE_M, DEFAULT_TILE_M};
use embedmatch_online::prep::{
    default_window_m, load_embedder, run_prep, window_and_stride_from_camera, EmbedderKind,
    PrepError, PrepEvent, PrepJob, PrepOutcome, PrepSettings, Shard, TOOL_NAME,
};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::PathBuf;
use std::time::Duration;

/// Where regions go when `--out` is not given: `cache/fields/<name>/`.
const DEFAULT_FIELDS_DIR: &str = "cache/fields";

#[derive(Parser)]
#[command(
    name = "embedmatch-prep",
    allow_negative_numbers = true,
    version,
    about = "Embed every window of georeferenced imagery into an embedding-field region",
    long_about = "Embed every window of georeferenced imagery into an embedding-field region \
                  (a directory of .emf tiles and region.json) for online alignment.\n\n\
                  Several rasters make one region; gaps between them become holes. Geographic \
                  (degree) rasters are prepped in the UTM zone of their centre. An interrupted \
                  run (Ctrl-C, kill, crash) is continued with --resume and gives the same bytes. A large region can be split over many machines with --shard K/N and completed with --finish DIR."
)]
pub struct Args {
    /// Input rasters: GeoTIFFs, or PNG/JPEG/TIFF with a world file (then give --crs).
    rasters: Vec<PathBuf>,
    /// Output region directory [default: cache/fields/<name>/].
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, value_parser = crate::choice::parser::<EmbedderKind>(), default_value = "effnet-lite0")]
    embedder: EmbedderKind,
    /// Weights file [default: the embedder's file under cache/models/].
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Season projection learned by `embedmatch model learn-projection`: the field
    /// stores projected vectors and records the file's SHA-256.
    #[arg(long)]
    projection: Option<PathBuf>,
    /// Window side, metres [default: 8 for effnet-lite0, 16 (the paper's) for
    /// clip-vit-b32; or from --hfov/--altitude].
    #[arg(long)]
    window_m: Option<f64>,
    /// Distance between window centres (the field's cell), metres [default: 4].
    #[arg(long)]
    stride_m: Option<f64>,
    /// Camera horizontal field of view, degrees; with --altitude gives window = 1/4
    /// and stride = 1/16 of the frame's ground width (the paper's proportions).
    #[arg(long, conflicts_with_all = ["window_m", "stride_m"])]
    hfov: Option<f64>,
    /// Flight altitude above ground, metres (with --hfov).
    #[arg(long)]
    altitude: Option<f64>,
    /// Render GSD, metres per pixel [default: the embedder's working GSD].
    #[arg(long)]
    gsd: Option<f64>,
    /// Storage dtype: f32, f16 or int8.
    #[arg(long, default_value = "f16")]
    dtype: StorageDtype,
    /// clip-vit-b32: compute in bf16 on AMX tiles (CPUs with AMX-BF16; about
    /// twice as fast, vectors within ~1e-3 of f32). Recorded: a resume must agree.
    #[arg(long)]
    bf16: bool,
    /// Region tile side, metres (a whole number of strides).
    #[arg(long, default_value_t = DEFAULT_TILE_M)]
    tile_m: f64,
    /// Worker threads for decoding, resampling and the model [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Continue an interrupted run in --out (settings must be the same).
    #[arg(long)]
    resume: bool,
    /// Write only part K of N of the region (K from 0), balanced by imaged area,
    /// so that N processes (a Slurm array, a Kubernetes Indexed Job) share one
    /// --out on a shared file system; `--finish` then completes the region.
    #[arg(long, value_name = "K/N")]
    shard: Option<Shard>,
    /// Complete a sharded region: check that every shard finished to the same
    /// plan and write its region.json (no rasters or settings needed).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["rasters", "shard", "resume", "plan_only"])]
    finish: Option<PathBuf>,
    /// Print the plan and its cost (tiles, imaged area, field size per dtype,
    /// machine-hours from one band embedded here) and write nothing.
    #[arg(long, conflicts_with = "resume")]
    plan_only: bool,
    /// CRS of world-file inputs (overrides a GeoTIFF's own), e.g. EPSG:4326.
    #[arg(long)]
    crs: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Pause after each band (for interruption tests only).
    #[arg(long, hide = true, default_value_t = 0)]
    band_delay_ms: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(n) = args.threads {
        anyhow::ensure!(n > 0, "--threads must be at least 1");
        // Candle reads the same variable for its own thread count.
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("cannot start the worker threads")?;
    }
    if let Some(dir) = &args.finish {
        return finish::run(dir, args.json);
    }
    if args.rasters.is_empty() {
        return Err(PrepError::NoInputs.into());
    }
    let (window_m, stride_m) = match (args.hfov, args.altitude) {
        (Some(h), Some(a)) => window_and_stride_from_camera(h, a)?,
        (Some(_), None) => {
            anyhow::bail!("--hfov needs --altitude (the frame's height above ground)")
        }
        (None, Some(_)) => {
            anyhow::bail!("--altitude needs --hfov (the camera's horizontal field of view)")
        }
        (None, None) => (
            args.window_m
                .unwrap_or_else(|| default_window_m(args.embedder)),
            args.stride_m.unwrap_or(DEFAULT_STRIDE_M),
        ),
    };
    let crs = args
        .crs
        .as_deref()
        .map(|c| Crs::parse(c).with_context(|| format!("--crs {c}")))
        .transpose()?;
    let mosaic = open_mosaic(&args.rasters, crs, None)?;
    crate::commands::sim::warn_of_missing_datum_grids(mosaic.target_crs());
    let mut loaded = load_embedder(args.embedder, args.weights.as_deref(), args.gsd, args.bf16)?;
    if let Some(path) = &args.projection {
        let (projection, sha) = Projection::load(path)?;
        loaded.embedder = Box::new(ProjectedEmbedder::new(loaded.embedder, projection, &sha)?);
    }
    let settings = PrepSettings {
        window_m,
        stride_m,
        gsd_m: loaded.profile.gsd_m,
        context_m: loaded.profile.context_m,
        max_band_m: loaded.profile.max_band_m,
        tile_m: args.tile_m,
        dtype: args.dtype,
        bf16: args.bf16,
        ..PrepSettings::new(loaded.profile.gsd_m)
    };
    settings.validate()?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(DEFAULT_FIELDS_DIR).join(default_region_name(&args.rasters))
    });
    let sources = fingerprint(&args.rasters)?;
    let provenance = Provenance {
        tool: TOOL_NAME.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        command: reproducing_command(&args, &settings, loaded.weights.as_ref()),
        settings: serde_json::Map::new(),
    };
    let job = PrepJob {
        mosaic: &mosaic,
        embedder: loaded.embedder.as_ref(),
        settings,
        sources,
        provenance,
        out_dir: out.clone(),
        resume: args.resume,
        shard: args.shard,
        windows_per_call: loaded.profile.windows_per_call,
        band_delay: Duration::from_millis(args.band_delay_ms),
    };
    if args.plan_only {
        return plan::run(&job, args.shard.map(|s| s.count), args.json);
    }
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {human_pos}/{human_len} windows  {per_sec}  ETA {eta}  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let events = |e: PrepEvent| match e {
        PrepEvent::Started { total, done } => {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.reset_eta();
        }
        PrepEvent::Cells(n) => bar.inc(n as u64),
    };
    let outcome = run_prep(&job, &events).map_err(|e| {
        bar.abandon();
        with_resume_hint(e)
    })?;
    bar.finish_and_clear();
    if args.json {
        outln!("{}", serde_json::to_string(&summary_json(&outcome))?)?;
    } else {
        print_summary(&outcome, mosaic.target_crs())?;
    }
    Ok(())
}

/// The command line that remakes this field: what shapes the vectors, with input
/// and weights paths made absolute; not --out, --threads, --resume or --json.
fn reproducing_command(args: &Args, s: &PrepSettings, weights: Option<&PathBuf>) -> Vec<String> {
    let mut c = vec![TOOL_NAME.to_string()];
    c.extend(
        args.rasters
            .iter()
            .map(|p| absolute(p).display().to_string()),
    );
    c.extend(["--embedder".into(), args.embedder.name().into()]);
    if let Some(w) = weights {
        c.extend(["--weights".into(), absolute(w).display().to_string()]);
    }
    if let Some(p) = &args.projection {
        c.extend(["--projection".into(), absolute(p).display().to_string()]);
    }
    for (flag, v) in [
        ("--window-m", s.window_m),
        ("--stride-m", s.stride_m),
        ("--gsd", s.gsd_m),
        ("--tile-m", s.tile_m),
    ] {
        c.extend([flag.to_string(), v.to_string()]);
    }
    c.extend(["--dtype".into(), s.dtype.to_string()]);
    if s.bf16 {
        c.push("--bf16".into());
    }
    if let Some(crs) = &args.crs {
        c.extend(["--crs".into(), crs.clone()]);
    }
    c
}

/// Errors met while tiles were being written leave a resumable region: say so,
/// unless the error is one a rerun would meet again (a file name too long).
fn with_resume_hint(e: PrepError) -> anyhow::Error {
    let mid_run = resume_can_help(&e)
        && matches!(
            e,
            PrepError::Embed { .. }
                | PrepError::Embedder(_)
                | PrepError::Load(_)
                | PrepError::Field(_)
                | PrepError::Io { .. }
                | PrepError::Mosaic(_)
        );
    if mid_run {
        anyhow::Error::new(e).context(
            "prep stopped (what is written is kept: fix the cause and rerun with --resume)",
        )
    } else {
        e.into()
    }
}

/// Whether rerunning the same command with `--resume` can get past `e`: not when
/// an I/O error under it is about the path itself (a name too long for the file
/// system, a file where a directory must be), which the same `--out` meets again.
fn resume_can_help(e: &PrepError) -> bool {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cause {
        if c.downcast_ref::<std::io::Error>()
            .is_some_and(is_permanent_for_this_path)
        {
            return false;
        }
        cause = c.source();
    }
    true
}

fn is_permanent_for_this_path(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        e.kind(),
        K::InvalidFilename | K::NotADirectory | K::IsADirectory
    )
}

fn summary_json(o: &PrepOutcome) -> serde_json::Value {
    serde_json::json!({
        "outcome": o,
        "windows_per_second": o.windows_per_second(),
        "km2_per_minute": o.km2_per_minute(),
    })
}

fn print_summary(o: &PrepOutcome, crs: &Crs) -> anyhow::Result<()> {
    let g = &o.grid;
    let e = g.extent();
    let mode = match o.mode {
        embedmatch_online::prep::run::RunMode::Fresh => "written",
        embedmatch_online::prep::run::RunMode::Resumed => "resumed and finished",
        embedmatch_online::prep::run::RunMode::AlreadyComplete => "already complete",
    };
    match o.shard {
        Some(s) => outln!("shard {s} of region {} {mode}", o.dir.display())?,
        None => outln!("region {} {mode}", o.dir.display())?,
    }
    outln!("  lattice   {}", lattice(g, &crs.to_string()))?;
    outln!("  extent    {}", cell_centre_extent(&e))?;
    outln!(
        "  tiles     {} written, {} skipped (no imagery)",
        o.tiles,
        o.skipped_tiles
    )?;
    match &o.coverage {
        Some(c) => print_coverage(c)?,
        None => outln!(
            "  next      when every shard is done: embedmatch-prep --finish {}",
            o.dir.display()
        )?,
    }
    if o.cells_written > 0 {
        outln!(
            "  this run  {} cells, {} windows in {:.1} s: {:.0} windows/s, {:.3} km²/min (render {:.1} s, embed {:.1} s)",
            o.cells_written,
            o.windows_embedded,
            o.seconds,
            o.windows_per_second(),
            o.km2_per_minute(),
            o.render_seconds,
            o.embed_seconds
        )?;
    }
    if let Some(b) = o.peak_rss_bytes {
        outln!("  memory    peak resident {:.0} MB", b as f64 / 1e6)?;
    }
    Ok(())
}

/// The rectangle of a region's cell centres in one line, for `prep` and `inspect`.
pub(crate) fn cell_centre_extent(e: &embedmatch_core::geom::Extent) -> String {
    format!(
        "x {:.1}..{:.1}, y {:.1}..{:.1} (cell centres; {:.1} m × {:.1} m)",
        e.min_x,
        e.max_x,
        e.min_y,
        e.max_y,
        e.width(),
        e.height()
    )
}

/// The lattice of a region in one line: cells, stride, window, CRS, dims.
pub(crate) fn lattice(g: &embedmatch_core::field::Grid, crs: &str) -> String {
    format!(
        "{} × {} cells of {} m (window {} m) in {crs}, {} dims",
        g.rows, g.cols, g.cell_m, g.window_m, g.dims
    )
}

/// Present cells and the largest holes of a region.
pub(crate) fn print_coverage(c: &Coverage) -> anyhow::Result<()> {
    outln!(
        "  coverage  {} of {} cells ({:.1} %), {} holes of ≥ 4 cells",
        c.present,
        c.cells,
        100.0 * c.present_fraction(),
        c.holes.len()
    )?;
    for h in c.holes.iter().take(5) {
        outln!(
            "    hole    {} cells ({:.0} m²) x {:.0}..{:.0} y {:.0}..{:.0}{}",
            h.cells,
            h.area_m2,
            h.extent.min_x,
            h.extent.max_x,
            h.extent.min_y,
            h.extent.max_y,
            if h.touches_edge { " (at the edge)" } else { "" }
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ENAMETOOLONG under a prep error: no "rerun with --resume" (the same --out
    /// fails the same way); a full disk keeps the hint.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_name_too_long_gets_no_resume_hint() {
        let too_long = std::io::Error::from_raw_os_error(libc::ENAMETOOLONG);
        let e = with_resume_hint(PrepError::Io {
            path: "x".into(),
            op: "cannot create",
            error: too_long,
        });
        assert!(!crate::error_line::one_line(&e).contains("--resume"));
        let full = std::io::Error::from_raw_os_error(libc::ENOSPC);
        let e = with_resume_hint(PrepError::Io {
            path: "x".into(),
            op: "cannot write",
            error: full,
        });
        assert!(crate::error_line::one_line(&e).contains("rerun with --resume"));
    }
}
