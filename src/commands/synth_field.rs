//! `embedmatch synth-field`: writes a synthetic embedding field (a smooth random
//! unit-vector field, `synth::RandomField`) to an `.emf` file or, with `--tile-m`,
//! to a tiled region directory. Interrupted runs resume when rerun with the same
//! arguments. With `--data-box`, only the tiles meeting a box hold the field, so a
//! region of a province's extent (10⁴–10⁵ tiles) is written in seconds: the other
//! tiles are sparse zero-vector placeholders (`--outside zero`) or left out
//! (`--outside absent`).

use anyhow::{bail, Context};
use embedmatch_core::field::{
    fill_field, partial_path, tile_spans, write_region_with, FieldMetadata, FieldWriter, Grid,
    MmapField, StorageDtype, TileKind,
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
    /// With `--tile-m`: only tiles meeting this box (map metres, x east and y north
    /// as `--size-m`) hold the field; the others are as `--outside` says.
    #[arg(long, num_args = 4, value_names = ["MIN_X", "MIN_Y", "MAX_X", "MAX_Y"], requires = "tile_m")]
    data_box: Option<Vec<f64>>,
    /// With `--data-box`: the tiles outside it are `zero` (listed, complete tiles of
    /// zero vectors stored as sparse files, no disk space for their data) or
    /// `absent` (not written; their cells hold no embedding).
    #[arg(long, value_enum, default_value_t = Outside::Zero)]
    outside: Outside,
    /// Pause after each row (for crash-safety tests of the writer).
    #[arg(long, hide = true, default_value_t = 0)]
    row_delay_ms: u64,
}

/// What `--data-box` makes of the tiles outside the box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Outside {
    Zero,
    Absent,
}

/// The `--data-box` corners, checked.
fn data_box(v: &[f64]) -> anyhow::Result<[f64; 4]> {
    let [x0, y0, x1, y1] = <[f64; 4]>::try_from(v)
        .map_err(|_| anyhow::anyhow!("--data-box needs four numbers: MIN_X MIN_Y MAX_X MAX_Y"))?;
    if !(v.iter().all(|c| c.is_finite()) && x0 <= x1 && y0 <= y1) {
        bail!("--data-box must be finite with MIN_X <= MAX_X and MIN_Y <= MAX_Y");
    }
    Ok([x0, y0, x1, y1])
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
            let row_spans = tile_spans(grid.rows, tile_cells);
            let col_spans = tile_spans(grid.cols, tile_cells);
            bar.set_length((grid.rows * col_spans.len()) as u64);
            let boxed = a.data_box.as_deref().map(data_box).transpose()?;
            let kind = |tr: usize, tc: usize| {
                let Some([x0, y0, x1, y1]) = boxed else {
                    return TileKind::Data;
                };
                let ((r0, rows), (c0, cols)) = (row_spans[tr], col_spans[tc]);
                // The tile's footprint: its cell centres ± half a cell.
                let (nw, se) = (
                    grid.cell_center(r0, c0),
                    grid.cell_center(r0 + rows - 1, c0 + cols - 1),
                );
                let h = 0.5 * grid.cell_m;
                let meets = nw.x - h <= x1 && se.x + h >= x0 && se.y - h <= y1 && nw.y + h >= y0;
                match (meets, a.outside) {
                    (true, _) => TileKind::Data,
                    (false, Outside::Zero) => TileKind::Zero,
                    (false, Outside::Absent) => TileKind::Absent,
                }
            };
            write_region_with(&a.out, &meta, tile_cells, kind, cell, &progress)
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
