//! Regions: a directory of `.emf` tiles on one shared lattice, plus a manifest.
//!
//! All tiles of a region are blocks of one lattice (same CRS, cell size, window,
//! embedder; origins an integer number of cells apart), so the region is itself a
//! field on the union lattice: [`Region::accumulate_cell`] finds the tile holding a
//! cell and reads it there. Bilinear sampling near a tile edge therefore reaches
//! across into the neighbouring tile by itself, and tiles need no overlap. Cells no
//! tile covers (a tile that was never made) hold no embedding.

use super::format::FieldMetadata;
use super::writer::{fill_field, FieldWriter};
use super::{EmbeddingField, FieldError, Grid, MmapField, NoCoverage};
use crate::geom::Point;
use crate::EmbedderIdentity;
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{RTree, RTreeObject};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// File name of a region's manifest inside its directory.
pub const MANIFEST_NAME: &str = "region.json";
/// Largest manifest read: about 100 bytes per tile, so room for half a million
/// tiles; more is a damaged or hostile file.
const MAX_MANIFEST_BYTES: u64 = 64 << 20;
/// Newest manifest version this build reads and the one it writes.
pub const REGION_FORMAT_VERSION: u32 = 1;
/// Value of the manifest's `format` field.
const REGION_FORMAT_TAG: &str = "emf-region";
/// Tile origins must sit on the region lattice to within this fraction of a cell.
const LATTICE_TOLERANCE_CELLS: f64 = 1e-6;

/// One tile: a file in the region directory covering a block of the union lattice.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TileEntry {
    /// File name inside the region directory (no directories).
    pub file: String,
    /// First row and column of the tile on the union lattice.
    pub row0: usize,
    pub col0: usize,
    pub rows: usize,
    pub cols: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionManifest {
    pub format: String,
    pub version: u32,
    /// The union lattice: every tile is a block of it.
    pub grid: Grid,
    pub embedder: EmbedderIdentity,
    pub tiles: Vec<TileEntry>,
}

struct Tile {
    entry: TileEntry,
    field: MmapField,
}

impl Tile {
    #[inline]
    fn contains(&self, row: usize, col: usize) -> bool {
        row >= self.entry.row0
            && col >= self.entry.col0
            && row < self.entry.row0 + self.entry.rows
            && col < self.entry.col0 + self.entry.cols
    }
}

/// Distinguishes regions in the per-thread tile cache.
static NEXT_REGION_ID: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// (region id, tile index) of the last tile this thread read from. Consecutive
    /// cells almost always fall in the same tile, so this skips the R-tree query.
    static LAST_TILE: Cell<(u64, usize)> = const { Cell::new((u64::MAX, 0)) };
}

pub struct Region {
    dir: PathBuf,
    manifest: RegionManifest,
    tiles: Vec<Tile>,
    /// Tile footprints in map metres (cell centres ± half a cell).
    index: RTree<GeomWithData<Rectangle<[f64; 2]>, usize>>,
    id: u64,
}

impl Region {
    /// Opens the region in directory `dir`, opening (and validating) every tile.
    pub fn open(dir: &Path) -> Result<Region, FieldError> {
        let manifest_path = dir.join(MANIFEST_NAME);
        let bad = |what: String| FieldError::Region {
            path: manifest_path.clone(),
            what,
        };
        let text = match crate::fsutil::read_text_capped(&manifest_path, MAX_MANIFEST_BYTES) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(bad(
                    "no manifest: not a region, or its writing did not finish".into(),
                ))
            }
            Err(e) => return Err(FieldError::io(&manifest_path, "cannot read", e)),
        };
        let manifest: RegionManifest =
            serde_json::from_str(&text).map_err(|source| FieldError::ManifestJson {
                path: manifest_path.clone(),
                source,
            })?;
        if manifest.format != REGION_FORMAT_TAG {
            return Err(bad(format!(
                "format is {:?}, expected {REGION_FORMAT_TAG:?}",
                manifest.format
            )));
        }
        if manifest.version > REGION_FORMAT_VERSION {
            return Err(bad(format!(
                "manifest version {} is newer than this build reads (up to {REGION_FORMAT_VERSION})",
                manifest.version
            )));
        }
        let union = &manifest.grid;
        union.validate().map_err(|e| FieldError::RegionGrid {
            path: manifest_path.clone(),
            source: Box::new(e),
        })?;
        union.check_map_placement().map_err(&bad)?;
        if manifest.tiles.is_empty() {
            return Err(bad("the manifest lists no tiles".into()));
        }
        let mut tiles = Vec::with_capacity(manifest.tiles.len());
        for entry in &manifest.tiles {
            check_tile_name(&entry.file).map_err(&bad)?;
            if entry.row0 + entry.rows > union.rows || entry.col0 + entry.cols > union.cols {
                return Err(bad(format!(
                    "tile {} reaches outside the region lattice",
                    entry.file
                )));
            }
            let field = MmapField::open(&dir.join(&entry.file))?;
            check_tile_lattice(union, &manifest.embedder, entry, field.metadata()).map_err(&bad)?;
            tiles.push(Tile {
                entry: entry.clone(),
                field,
            });
        }
        let half = 0.5 * union.cell_m;
        let rects = tiles
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let e = t.field.grid().extent();
                let rect = Rectangle::from_corners(
                    [e.min_x - half, e.min_y - half],
                    [e.max_x + half, e.max_y + half],
                );
                GeomWithData::new(rect, i)
            })
            .collect();
        let index = RTree::bulk_load(rects);
        // Overlapping tiles would make the answer for a cell depend on which tile a
        // thread happened to read last.
        for entry in index.iter() {
            let a = &tiles[entry.data].entry;
            for other in index.locate_in_envelope_intersecting(&entry.envelope()) {
                let b = &tiles[other.data].entry;
                if other.data != entry.data && blocks_overlap(a, b) {
                    return Err(bad(format!("tiles {} and {} overlap", a.file, b.file)));
                }
            }
        }
        Ok(Region {
            dir: dir.to_path_buf(),
            manifest,
            tiles,
            index,
            id: NEXT_REGION_ID.fetch_add(1, Ordering::Relaxed),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &RegionManifest {
        &self.manifest
    }

    /// Each tile's manifest entry and open field.
    pub fn tiles(&self) -> impl Iterator<Item = (&TileEntry, &MmapField)> {
        self.tiles.iter().map(|t| (&t.entry, &t.field))
    }

    /// Checks every tile's checksums; the first failure.
    pub fn verify(&self) -> Result<(), FieldError> {
        self.tiles.iter().try_for_each(|t| t.field.verify())
    }

    /// Index of the tile holding cell (row, col) of the union lattice.
    #[inline]
    fn tile_of(&self, row: usize, col: usize) -> Option<usize> {
        let (id, last) = LAST_TILE.with(Cell::get);
        if id == self.id && self.tiles[last].contains(row, col) {
            return Some(last);
        }
        let c = self.manifest.grid.cell_center(row, col);
        let found = self
            .index
            .locate_all_at_point(&[c.x, c.y])
            .map(|g| g.data)
            .find(|&i| self.tiles[i].contains(row, col))?;
        LAST_TILE.with(|l| l.set((self.id, found)));
        Some(found)
    }
}

impl Region {
    /// The tile holding the whole 2×2 interpolation stencil of `p`, if one does.
    #[inline]
    fn stencil_tile(&self, p: Point) -> Option<TileView<'_>> {
        let s = self.manifest.grid.stencil(p)?;
        let tile = &self.tiles[self.tile_of(s.row, s.col)?];
        tile.contains(s.row + 1, s.col + 1).then_some(TileView {
            grid: &self.manifest.grid,
            tile,
        })
    }
}

/// One tile seen through the union lattice. The shared bilinear code runs on union
/// coordinates either way, so sampling through the view is bit-identical to the
/// per-cell path; it only skips looking up the tile of every corner.
struct TileView<'a> {
    grid: &'a Grid,
    tile: &'a Tile,
}

impl EmbeddingField for TileView<'_> {
    fn grid(&self) -> &Grid {
        self.grid
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        let t = self.tile;
        t.contains(row, col)
            && t.field
                .accumulate_cell(row - t.entry.row0, col - t.entry.col0, terms)
    }
}

/// The region with only per-cell access: the provided sampling code, for stencils
/// that span tiles.
struct PerCell<'a>(&'a Region);

impl EmbeddingField for PerCell<'_> {
    fn grid(&self) -> &Grid {
        &self.0.manifest.grid
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        self.0.accumulate_cell(row, col, terms)
    }
}

impl EmbeddingField for Region {
    fn grid(&self) -> &Grid {
        &self.manifest.grid
    }

    fn damage(&self) -> Result<(), FieldError> {
        self.tiles.iter().try_for_each(|t| t.field.damage())
    }

    fn sample(&self, p: Point, out: &mut [f32]) -> Result<(), NoCoverage> {
        match self.stencil_tile(p) {
            Some(view) => view.sample(p, out),
            None => PerCell(self).sample(p, out),
        }
    }

    fn sample_with_gradient(
        &self,
        p: Point,
        value: &mut [f32],
        d_dx: &mut [f32],
        d_dy: &mut [f32],
    ) -> Result<(), NoCoverage> {
        match self.stencil_tile(p) {
            Some(view) => view.sample_with_gradient(p, value, d_dx, d_dy),
            None => PerCell(self).sample_with_gradient(p, value, d_dx, d_dy),
        }
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        match self.tile_of(row, col) {
            Some(i) => {
                let t = &self.tiles[i];
                t.field
                    .accumulate_cell(row - t.entry.row0, col - t.entry.col0, terms)
            }
            None => false,
        }
    }

    #[inline]
    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        let t = &self.tiles[self.tile_of(row, col)?];
        t.field.dot_cell(row - t.entry.row0, col - t.entry.col0, v)
    }
}

fn blocks_overlap(a: &TileEntry, b: &TileEntry) -> bool {
    a.row0 < b.row0 + b.rows
        && b.row0 < a.row0 + a.rows
        && a.col0 < b.col0 + b.cols
        && b.col0 < a.col0 + a.cols
}

/// A tile name from the manifest must be a plain relative file name: one normal
/// path component (no separator, no `..`, not absolute), no backslash, and no
/// control character, which a terminal showing an error would obey (OSC/CSI
/// escapes) or which would cut the name short (NUL). It is quoted with `{:?}`,
/// which escapes what it refuses.
fn check_tile_name(name: &str) -> Result<(), String> {
    let p = Path::new(name);
    let plain = p.components().count() == 1
        && matches!(p.components().next(), Some(std::path::Component::Normal(_)))
        && !name.contains(['/', '\\']);
    if name.chars().any(char::is_control) {
        return Err(format!(
            "tile file {name:?} has a control character; a tile name is a plain file name"
        ));
    }
    if plain {
        Ok(())
    } else {
        Err(format!(
            "tile file {name:?} must be a plain file name inside the region directory"
        ))
    }
}

fn check_tile_lattice(
    union: &Grid,
    embedder: &EmbedderIdentity,
    entry: &TileEntry,
    meta: &FieldMetadata,
) -> Result<(), String> {
    let g = &meta.grid;
    let name = &entry.file;
    if g.crs != union.crs {
        return Err(format!(
            "tile {name} is in CRS {} but the region in {}",
            g.crs, union.crs
        ));
    }
    if g.cell_m != union.cell_m || g.window_m != union.window_m || g.dims != union.dims {
        return Err(format!(
            "tile {name} lattice (cell {} m, window {} m, {} dims) differs from the region's ({} m, {} m, {})",
            g.cell_m, g.window_m, g.dims, union.cell_m, union.window_m, union.dims
        ));
    }
    if &meta.embedder != embedder {
        return Err(format!(
            "tile {name} was made by embedder {:?}, the region by {:?}",
            meta.embedder.name, embedder.name
        ));
    }
    if g.rows != entry.rows || g.cols != entry.cols {
        return Err(format!(
            "tile {name} is {}×{} cells, the manifest says {}×{}",
            g.rows, g.cols, entry.rows, entry.cols
        ));
    }
    let expected = union.cell_center(entry.row0, entry.col0);
    let tol = LATTICE_TOLERANCE_CELLS * union.cell_m;
    if (g.origin_x - expected.x).abs() > tol || (g.origin_y - expected.y).abs() > tol {
        return Err(format!(
            "tile {name} origin ({}, {}) is not at cell ({}, {}) of the region lattice ({}, {})",
            g.origin_x, g.origin_y, entry.row0, entry.col0, expected.x, expected.y
        ));
    }
    Ok(())
}

/// Splits `n` cells into `(first, len)` spans of `tile` cells; a remainder too small to
/// interpolate in (one cell) joins the span before it.
pub fn tile_spans(n: usize, tile: usize) -> Vec<(usize, usize)> {
    let tile = tile.max(2);
    let mut out = Vec::new();
    let mut start = 0;
    while start < n {
        let mut len = tile.min(n - start);
        if n - start - len < 2 {
            len = n - start;
        }
        out.push((start, len));
        start += len;
    }
    out
}

/// Writes `union` as a region in `dir`: tiles of `tile_cells`×`tile_cells`, each a
/// crash-safe `.emf` (complete tiles with matching metadata are kept, partial ones
/// resumed), then the manifest, atomically, last. `cell(row, col, out)` fills the
/// vector of a union cell and returns `false` for a cell without data; tiles for
/// which `keep_tile(tile_row, tile_col)` is false are not written (holes).
pub fn write_region<F, K>(
    dir: &Path,
    meta: &FieldMetadata,
    tile_cells: usize,
    keep_tile: K,
    cell: F,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<PathBuf, FieldError>
where
    F: Fn(usize, usize, &mut [f32]) -> bool + Sync,
    K: Fn(usize, usize) -> bool,
{
    meta.validate()
        .map_err(|what| FieldError::InvalidMetadata {
            path: dir.to_path_buf(),
            what,
        })?;
    let manifest_path = dir.join(MANIFEST_NAME);
    if manifest_path.exists() {
        return Err(FieldError::AlreadyExists {
            path: manifest_path,
        });
    }
    std::fs::create_dir_all(dir).map_err(|e| FieldError::io(dir, "cannot create directory", e))?;
    let union = &meta.grid;
    let mut tiles = Vec::new();
    for (tr, &(row0, rows)) in tile_spans(union.rows, tile_cells).iter().enumerate() {
        for (tc, &(col0, cols)) in tile_spans(union.cols, tile_cells).iter().enumerate() {
            if !keep_tile(tr, tc) {
                continue;
            }
            let entry = TileEntry {
                file: format!("tile_r{tr:03}_c{tc:03}.emf"),
                row0,
                col0,
                rows,
                cols,
            };
            let origin = union.cell_center(row0, col0);
            let mut tile_meta = meta.clone();
            tile_meta.grid = Grid {
                origin_x: origin.x,
                origin_y: origin.y,
                rows,
                cols,
                ..union.clone()
            };
            let path = dir.join(&entry.file);
            if path.exists() {
                keep_existing_tile(&path, &tile_meta)?;
            } else {
                let writer = FieldWriter::create(&path, tile_meta)?;
                fill_field(&writer, |r, c, out| cell(row0 + r, col0 + c, out), progress)?;
                writer.finish()?;
            }
            tiles.push(entry);
        }
    }
    let manifest = RegionManifest::new(union.clone(), meta.embedder.clone(), tiles);
    write_manifest(dir, &manifest)?;
    Ok(dir.to_path_buf())
}

impl RegionManifest {
    /// The manifest of a region of `tiles` on the lattice `grid`, in the current format.
    pub fn new(grid: Grid, embedder: EmbedderIdentity, tiles: Vec<TileEntry>) -> Self {
        Self {
            format: REGION_FORMAT_TAG.into(),
            version: REGION_FORMAT_VERSION,
            grid,
            embedder,
            tiles,
        }
    }
}

/// Writes `manifest` as the manifest of the region in `dir`, atomically (temporary
/// file created new, never through a link planted under its name; sync; rename):
/// the last step of writing a region, after every tile listed is
/// complete, so that a region whose manifest exists is whole.
pub fn write_manifest(dir: &Path, manifest: &RegionManifest) -> Result<PathBuf, FieldError> {
    let manifest_path = dir.join(MANIFEST_NAME);
    let json =
        serde_json::to_vec_pretty(manifest).map_err(|source| FieldError::ManifestEncode {
            path: manifest_path.clone(),
            source,
        })?;
    let tmp = dir.join(format!("{MANIFEST_NAME}.partial"));
    crate::fsutil::write_via_temporary(&tmp, &manifest_path, &json)
        .map_err(|e| FieldError::io(&tmp, "cannot write", e))?;
    Ok(manifest_path)
}

/// A tile left complete by an interrupted region write is kept only if it is the
/// tile this write would produce.
fn keep_existing_tile(path: &Path, meta: &FieldMetadata) -> Result<(), FieldError> {
    let existing = MmapField::open(path)?;
    match existing.metadata().first_difference(meta) {
        None => Ok(()),
        Some(field) => Err(FieldError::MetadataMismatch {
            path: path.to_path_buf(),
            field,
        }),
    }
}

/// Opens a field file or a region directory behind the one trait.
pub fn open_field(path: &Path) -> Result<Box<dyn EmbeddingField>, FieldError> {
    if path.is_dir() {
        Ok(Box::new(Region::open(path)?))
    } else {
        Ok(Box::new(MmapField::open(path)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_cover_everything_without_single_cell_tails() {
        assert_eq!(tile_spans(10, 4), vec![(0, 4), (4, 4), (8, 2)]);
        assert_eq!(tile_spans(9, 4), vec![(0, 4), (4, 5)]);
        assert_eq!(tile_spans(3, 8), vec![(0, 3)]);
        for n in 2..40 {
            for t in 1..12 {
                let s = tile_spans(n, t);
                assert_eq!(s.iter().map(|x| x.1).sum::<usize>(), n);
                assert!(s.iter().all(|x| x.1 >= 2));
            }
        }
    }

    #[test]
    fn tile_names_cannot_escape_the_directory() {
        assert!(check_tile_name("a.emf").is_ok());
        assert!(check_tile_name("../a.emf").is_err());
        assert!(check_tile_name("/etc/passwd").is_err());
        assert!(check_tile_name("sub/a.emf").is_err());
        assert!(check_tile_name("a/").is_err());
        assert!(check_tile_name("..").is_err());
        assert!(check_tile_name("a\\b.emf").is_err());
        assert!(check_tile_name("\u{1b}]0;x\u{7}a.emf").is_err());
        assert!(check_tile_name("a\0.emf").is_err());
    }
}
