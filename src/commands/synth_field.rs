//! `embedmatch synth-field`: writes a synthetic embedding field (a smooth random
//! unit-vector field, `synth::RandomField`) to an `.emf` file or, with `--tile-m`,
//! to a tiled region directory. Interrupted runs resume when rerun with the same
//! arguments.

use anyhow::{bail, Context};
use embedmatch_core::field::{
    fill_field, partial_path, tile_spans, write_region, FieldMetadata, FieldWriter, Grid,
    MmapField, StorageDtype,
};
use embedmatch_embed::EmbedderIdentity;
use embedmatch_sim::RandomField;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Embedder name recorded in synthetic fields.
const SYNTHETIC_EMBEDDER: &str = "synthetic";
/// Window size when none is given: a quarter of the paper's 64 m frame, as bench-synth.
const DEFAULT_WINDOW_M: f64 = 16.0;
/// Tolerance when turning a size in metres into a number of cells, so that
/// 256 m / 4 m gives 64 intervals despite rounding.
const CELL_COUNT_TOLERANCE: f64 = 1e-9;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Output: an `.emf` file, or a directory with `--tile-m`.
    #[arg(long)]
    out: PathBuf,
    /// Ground size W H of the field, metres (x east, y north from the origin).
    #[arg(long, num_args = 2, value_names = ["W", "H"], required = true)]
    size_m: Vec<f64>,
    /// Cell size (distance between cell centres), metres.
    #[arg(long)]
    cell_m: f64,
    /// Embedding dimension.
    #[arg(long)]
    dims: usize,
    /// Correlation length of the random field, metres.
    #[arg(long)]
    corr_m: f64,
    #[arg(long)]
    seed: u64,
    /// Storage dtype: f32, f16 or int8.
    #[arg(long, default_value = "f32")]
    dtype: StorageDtype,
    /// Write a region of square tiles of this side, metres.
    #[arg(long)]
    tile_m: Option<f64>,
    /// Ground side of the window each cell stands for, metres.
    #[arg(long, default_value_t = DEFAULT_WINDOW_M)]
    window_m: f64,
    /// Pause after each row (for crash-safety tests of the writer).
    #[arg(long, hide = true, default_value_t = 0)]
    row_delay_ms: u64,
}

fn positive(name: &str, v: f64) -> anyhow::Result<()> {
    if !(v.is_finite() && v > 0.0) {
        bail!(
            "--{name} must be a positive number of metres, got {}",
            embedmatch_core::numfmt::Shown(v)
        );
    }
    Ok(())
}

fn grid_of(a: &Args) -> anyhow::Result<Grid> {
    let (w, h) = (a.size_m[0], a.size_m[1]);
    positive("size-m", w)?;
    positive("size-m", h)?;
    positive("cell-m", a.cell_m)?;
    positive("corr-m", a.corr_m)?;
    positive("window-m", a.window_m)?;
    if a.dims == 0 {
        bail!("--dims must be at least 1");
    }
    let cells = |len: f64| (len / a.cell_m + CELL_COUNT_TOLERANCE).floor() as usize + 1;
    let grid = Grid::local(
        embedmatch_core::geom::Point::new(0.0, (cells(h) - 1) as f64 * a.cell_m),
        a.cell_m,
        a.window_m,
        [cells(h), cells(w)],
        a.dims,
    );
    grid.validate().context("--size-m / --cell-m")?;
    Ok(grid)
}

fn metadata(a: &Args, grid: Grid) -> FieldMetadata {
    let embedder = EmbedderIdentity {
        name: SYNTHETIC_EMBEDDER.into(),
        dims: a.dims,
        weights_sha256: String::new(),
        preprocessing: format!("synth::RandomField corr_m={} seed={}", a.corr_m, a.seed),
    };
    FieldMetadata::new(grid, embedder, Vec::new(), a.dtype)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let grid = grid_of(&a)?;
    let world = RandomField::new(a.dims, a.corr_m, a.seed).context("random field")?;
    let meta = metadata(&a, grid.clone());
    let delay = Duration::from_millis(a.row_delay_ms);
    let cell = |r: usize, c: usize, out: &mut [f32]| {
        world.eval(grid.cell_center(r, c), out);
        true
    };
    let bar = ProgressBar::new(grid.rows as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} rows, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = |n: usize| {
        if !delay.is_zero() {
            std::thread::sleep(delay);
        }
        bar.inc(n as u64);
    };
    match a.tile_m {
        Some(tile_m) => {
            positive("tile-m", tile_m)?;
            let tile_cells = (tile_m / a.cell_m + CELL_COUNT_TOLERANCE).floor() as usize;
            if tile_cells < 2 {
                bail!("--tile-m {tile_m} is less than two cells of {} m", a.cell_m);
            }
            bar.set_message("tiles");
            let tile_columns = tile_spans(grid.cols, tile_cells).len();
            bar.set_length((grid.rows * tile_columns) as u64);
            write_region(&a.out, &meta, tile_cells, |_, _| true, cell, &progress)
                .with_context(|| format!("writing region {}", a.out.display()))?;
            bar.finish_and_clear();
            outln!(
                "wrote region {}: {}×{} cells × {} dims in tiles of {tile_cells} cells, {}",
                a.out.display(),
                grid.rows,
                grid.cols,
                grid.dims,
                a.dtype
            )?;
        }
        None => {
            if a.out.exists() {
                return already_written(&a.out, &meta);
            }
            let writer = FieldWriter::create(&a.out, meta)
                .with_context(|| format!("writing {}", a.out.display()))?;
            if writer.resumed_blocks() > 0 {
                eprintln!(
                    "resuming {}: {} row blocks already done",
                    partial_path(&a.out).display(),
                    writer.resumed_blocks()
                );
            }
            bar.set_message("rows");
            bar.set_position((grid.rows - writer.missing_rows().len()) as u64);
            fill_field(&writer, cell, &progress)?;
            let path = writer.finish()?;
            bar.finish_and_clear();
            let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            outln!(
                "wrote {}: {}×{} cells × {} dims, {}, {bytes} bytes",
                path.display(),
                grid.rows,
                grid.cols,
                grid.dims,
                a.dtype
            )?;
        }
    }
    Ok(())
}

/// A finished file at the output path: fine if it is this very field.
fn already_written(path: &Path, meta: &FieldMetadata) -> anyhow::Result<()> {
    let existing = MmapField::open(path)?;
    match existing.metadata().first_difference(meta) {
        None => {
            outln!("{} is already complete", path.display())?;
            Ok(())
        }
        Some(field) => bail!(
            "{} already exists with a different {field}; remove it to rewrite",
            path.display()
        ),
    }
}
