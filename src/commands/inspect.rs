//! `embedmatch inspect PATH [--verify] [--json]`: what an `.emf` file or a region
//! directory holds, whether it is complete, and (with `--verify`) whether every row
//! block still matches its checksum.

use anyhow::Context;
use embedmatch_core::field::{
    verify_file, EmbeddingField, EmfInfo, FieldError, Grid, Region, SourceRaster, StorageDtype,
    PARTIAL_SUFFIX,
};
use embedmatch_core::geom::Extent;
use embedmatch_embed::EmbedderIdentity;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A `.emf` file (complete, or `.partial` while being written) or a region directory.
    pub path: PathBuf,
    /// Check every row block against its checksum and name the first bad one.
    #[arg(long)]
    pub verify: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// What `inspect` says about one `.emf` file.
#[derive(Serialize)]
struct FileReport {
    path: PathBuf,
    format_version: u32,
    grid: Grid,
    /// Rectangle of the cell centres, map metres.
    extent: Extent,
    /// The extent in WGS84 lat/lon, or why it is not given.
    lat_lon: String,
    embedder: EmbedderIdentity,
    sources: Vec<SourceRaster>,
    dtype: StorageDtype,
    bytes_per_cell: usize,
    block_rows: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    created_utc: Option<String>,
    file_bytes: u64,
    complete: bool,
    blocks_done: usize,
    blocks_total: usize,
    /// `ok`, or the first bad block; absent without `--verify`.
    #[serde(skip_serializing_if = "Option::is_none")]
    checksums: Option<String>,
}

#[derive(Serialize)]
struct RegionReport {
    path: PathBuf,
    kind: &'static str,
    grid: Grid,
    extent: Extent,
    lat_lon: String,
    embedder: EmbedderIdentity,
    /// Cells of the union lattice that some tile covers.
    cells_covered: usize,
    tiles: Vec<FileReport>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.path.is_dir() {
        inspect_region(&args)
    } else {
        inspect_file(&args)
    }
}

/// The extent's south-west and north-east corners in WGS84, or why there are none.
fn lat_lon_note(grid: &Grid) -> String {
    if grid.crs.eq_ignore_ascii_case("LOCAL") {
        return "none: LOCAL coordinates are not georeferenced".into();
    }
    let crs = match embedmatch_core::geo::crs::Crs::parse(&grid.crs) {
        Ok(c) => c,
        Err(e) => return format!("not shown: {e}"),
    };
    let e = grid.extent();
    match (
        crs.xy_to_wgs84(e.min_x, e.min_y),
        crs.xy_to_wgs84(e.max_x, e.max_y),
    ) {
        (Ok(sw), Ok(ne)) => format!(
            "SW {:.6}, {:.6}  NE {:.6}, {:.6} (lat, lon)",
            sw.lat, sw.lon, ne.lat, ne.lon
        ),
        (Err(e), _) | (_, Err(e)) => format!("not shown: {e}"),
    }
}

fn file_report(info: &EmfInfo) -> anyhow::Result<FileReport> {
    let file_bytes = std::fs::metadata(&info.path)
        .with_context(|| format!("{}: cannot stat", info.path.display()))?
        .len();
    let m = &info.meta;
    Ok(FileReport {
        path: info.path.clone(),
        format_version: info.version,
        grid: m.grid.clone(),
        extent: m.grid.extent(),
        lat_lon: lat_lon_note(&m.grid),
        embedder: m.embedder.clone(),
        sources: m.sources.clone(),
        dtype: m.dtype,
        bytes_per_cell: m.dtype.cell_bytes(m.grid.dims),
        block_rows: m.block_rows,
        created_utc: m.created_utc.clone(),
        file_bytes,
        complete: info.complete,
        blocks_done: info.blocks_done(),
        blocks_total: info.done.len(),
        checksums: None,
    })
}

fn inspect_file(args: &Args) -> anyhow::Result<()> {
    let path = &args.path;
    let is_partial_name = path.to_string_lossy().ends_with(PARTIAL_SUFFIX);
    let (info, bad) = if args.verify {
        let (info, bad) = verify_file(path)?;
        (info, Some(bad))
    } else {
        (EmfInfo::read(path)?, None)
    };
    // Under its final name a file must be complete; only a `.partial` may be
    // described half-written.
    if !info.complete && !is_partial_name {
        return Err(incomplete(&info).into());
    }
    let mut report = file_report(&info)?;
    report.checksums = bad.map(|b| match b {
        None => "ok".to_string(),
        Some(b) => format!(
            "row block {} (rows {}..{}) is bad",
            b.block, b.first_row, b.end_row
        ),
    });
    print_file(&report, args.json)?;
    if let Some(Some(b)) = bad {
        return Err(b.to_error(path).into());
    }
    if args.verify && !info.complete {
        return Err(incomplete(&info).into());
    }
    Ok(())
}

fn incomplete(info: &EmfInfo) -> FieldError {
    FieldError::Incomplete {
        path: info.path.clone(),
        done: info.blocks_done(),
        total: info.done.len(),
    }
}

fn inspect_region(args: &Args) -> anyhow::Result<()> {
    let region = Region::open(&args.path)?;
    let mut tiles = Vec::new();
    let mut first_error = None;
    for (entry, field) in region.tiles() {
        let field = field?;
        let tile_path = args.path.join(&entry.file);
        let info = EmfInfo::read(&tile_path)?;
        let mut report = file_report(&info)?;
        if args.verify {
            match field.verify() {
                Ok(()) => report.checksums = Some("ok".into()),
                Err(e) => {
                    report.checksums = Some(e.to_string());
                    first_error.get_or_insert(e);
                }
            }
        }
        tiles.push(report);
    }
    let grid = region.grid().clone();
    let report = RegionReport {
        path: args.path.clone(),
        kind: "region",
        extent: grid.extent(),
        lat_lon: lat_lon_note(&grid),
        embedder: region.manifest().embedder.clone(),
        cells_covered: tiles.iter().map(|t| t.grid.cells()).sum(),
        tiles,
        grid,
    };
    if args.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        outln!("region:      {}", report.path.display())?;
        print_grid(&report.grid, &report.extent, &report.lat_lon)?;
        print_embedder(&report.embedder)?;
        let total = report.grid.cells();
        outln!(
            "tiles:       {} covering {} of {} cells ({:.1} %)",
            report.tiles.len(),
            report.cells_covered,
            total,
            100.0 * report.cells_covered as f64 / total as f64
        )?;
        for t in &report.tiles {
            let name = t
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let check = t
                .checksums
                .as_deref()
                .map(|c| format!(", checksums {c}"))
                .unwrap_or_default();
            outln!(
                "  {name}: {}×{} cells at ({:.3}, {:.3}), {}, {} bytes{check}",
                t.grid.rows,
                t.grid.cols,
                t.grid.origin_x,
                t.grid.origin_y,
                t.dtype,
                t.file_bytes
            )?;
        }
    }
    match first_error {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

fn print_grid(g: &Grid, e: &Extent, lat_lon: &str) -> anyhow::Result<()> {
    outln!(
        "grid:        {} rows × {} cols × {} dims, cell {} m, window {} m, CRS {}",
        g.rows,
        g.cols,
        g.dims,
        g.cell_m,
        g.window_m,
        g.crs
    )?;
    outln!("extent:      {}", super::prep::cell_centre_extent(e))?;
    outln!("lat/lon:     {lat_lon}")?;
    Ok(())
}

fn print_embedder(id: &EmbedderIdentity) -> anyhow::Result<()> {
    let weights = if id.weights_sha256.is_empty() {
        "none"
    } else {
        &id.weights_sha256
    };
    outln!(
        "embedder:    {} ({} dims), weights sha256 {weights}, preprocessing: {}",
        id.name,
        id.dims,
        id.preprocessing
    )?;
    Ok(())
}

fn print_file(r: &FileReport, json: bool) -> anyhow::Result<()> {
    if json {
        outln!("{}", serde_json::to_string(r)?)?;
        return Ok(());
    }
    outln!("file:        {}", r.path.display())?;
    outln!("format:      .emf version {}", r.format_version)?;
    print_grid(&r.grid, &r.extent, &r.lat_lon)?;
    print_embedder(&r.embedder)?;
    if r.sources.is_empty() {
        outln!("sources:     (none recorded)")?;
    }
    for s in &r.sources {
        outln!("source:      {} sha256 {}", s.path, s.sha256)?;
    }
    outln!(
        "dtype:       {} ({} bytes per cell, {} rows per checksummed block)",
        r.dtype,
        r.bytes_per_cell,
        r.block_rows
    )?;
    outln!(
        "created:     {}",
        r.created_utc.as_deref().unwrap_or(
            "not recorded (a prep tile: its bytes depend on the inputs and settings only)"
        )
    )?;
    outln!("size:        {} bytes", r.file_bytes)?;
    outln!(
        "complete:    {} ({} of {} row blocks)",
        if r.complete { "yes" } else { "no, partial" },
        r.blocks_done,
        r.blocks_total
    )?;
    if let Some(c) = &r.checksums {
        outln!("checksums:   {c}")?;
    }
    Ok(())
}
