//! Regions: a directory of `.emf` tiles on one shared lattice, plus a manifest.
//!
//! All tiles of a region are blocks of one lattice (same CRS, cell size, window,
//! embedder; origins an integer number of cells apart), so the region is itself a
//! field on the union lattice: [`Region::accumulate_cell`] finds the tile holding a
//! cell and reads it there. Bilinear sampling near a tile edge therefore reaches
//! across into the neighbouring tile by itself, and tiles need no overlap. Cells no
//! tile covers (a tile that was never made) hold no embedding.
//!
//! Opening reads only the manifest: a region of a province lists 10⁴–10⁵ tiles and
//! a flight reads a handful of them, so a tile file is opened, checked against the
//! region and mapped the first time a cell of it is read, and at most
//! [`MAX_MAPPED_TILES`] stay mapped (the least recently used is unmapped first).
//! A tile that cannot be opened reads as holding no embedding and is reported by
//! [`EmbeddingField::damage`], like a damaged row block.

use super::format::FieldMetadata;
use super::writer::{fill_field, sync_filesystem_of, write_zero_field_unsynced, FieldWriter};
use super::{EmbeddingField, FieldError, Grid, MmapField, NoCoverage};
use crate::geom::Point;
use crate::EmbedderIdentity;
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{RTree, RTreeObject};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// File name of a region's manifest inside its directory.
pub const MANIFEST_NAME: &str = "region.json";
/// Largest manifest read: about 100 bytes per tile, so room for half a million
/// tiles; more is a damaged or hostile file.
const MAX_MANIFEST_BYTES: u64 = 64 << 20;
/// Most tiles a manifest may list: 524 288. A 10 000 km² region in tiles of 256 m
/// is about 1.5·10⁵; the bound keeps what one manifest can make this process hold
/// (its entries and their index, about 150 bytes a tile) below 100 MB.
pub const MAX_REGION_TILES: usize = 1 << 19;
/// Tiles kept mapped at once by default. An alignment reads the frame's footprint
/// plus its search radius, a few tiles; the bound keeps a long flight's mapped
/// (and so resident) tiles from growing with the distance flown.
pub const MAX_MAPPED_TILES: usize = 32;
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

/// Tile blocks in lattice coordinates: closed rectangles of (row, col), so that
/// tiles sharing an edge do not intersect and a point query is exact.
type BlockTree = RTree<GeomWithData<Rectangle<[i64; 2]>, usize>>;

/// Where the tile of a cell is found.
enum BlockIndex {
    /// Tiles laid out in bands, each tile one row band by one column band, as
    /// every region writer lays them: two binary searches and a table, built in
    /// a few milliseconds for 10⁵ tiles where the R-tree and its overlap check
    /// take ten times longer.
    Bands(Bands),
    /// Any other layout.
    Tree(BlockTree),
}

/// No tile in a band slot.
const NO_TILE: u32 = u32::MAX;
/// The band table may hold at most this many slots per listed tile (plus a
/// constant), so that a few tiles scattered over a huge lattice take the tree
/// instead of a table of empty slots.
const MAX_SLOTS_PER_TILE: usize = 4;
const MIN_SLOTS: usize = 1 << 16;

struct Bands {
    /// First row and height of each row band: ascending and disjoint.
    rows: Vec<(usize, usize)>,
    cols: Vec<(usize, usize)>,
    /// The tile of row band r and column band c at `r * cols.len() + c`.
    slots: Vec<u32>,
}

impl Bands {
    /// The band layout of `tiles` if they have one: `Ok(None)` if they do not,
    /// `Err((a, b))` for two tiles in one slot (they overlap).
    fn of(tiles: &[TileEntry]) -> Result<Option<Bands>, (usize, usize)> {
        let (Some(rows), Some(cols)) = (
            bands(tiles.iter().map(|e| (e.row0, e.rows))),
            bands(tiles.iter().map(|e| (e.col0, e.cols))),
        ) else {
            return Ok(None);
        };
        let cap = MAX_SLOTS_PER_TILE * tiles.len() + MIN_SLOTS;
        match rows.len().checked_mul(cols.len()) {
            Some(n) if n <= cap => {}
            _ => return Ok(None),
        }
        let mut slots = vec![NO_TILE; rows.len() * cols.len()];
        for (i, e) in tiles.iter().enumerate() {
            // Every tile's start is a band start: the bands were made of them.
            let (Ok(r), Ok(c)) = (
                rows.binary_search(&(e.row0, e.rows)),
                cols.binary_search(&(e.col0, e.cols)),
            ) else {
                return Ok(None);
            };
            let slot = &mut slots[r * cols.len() + c];
            if *slot != NO_TILE {
                return Err((*slot as usize, i));
            }
            // MAX_REGION_TILES is far below NO_TILE.
            *slot = i as u32;
        }
        Ok(Some(Bands { rows, cols, slots }))
    }

    #[inline]
    fn locate(&self, row: usize, col: usize) -> Option<usize> {
        let (r, c) = (band_of(&self.rows, row)?, band_of(&self.cols, col)?);
        let t = self.slots[r * self.cols.len() + c];
        (t != NO_TILE).then_some(t as usize)
    }
}

/// The distinct (start, length) spans, if they form disjoint bands: one length
/// per start, each ending before the next starts.
fn bands(spans: impl Iterator<Item = (usize, usize)>) -> Option<Vec<(usize, usize)>> {
    let mut v: Vec<(usize, usize)> = spans.collect();
    v.sort_unstable();
    v.dedup();
    v.windows(2).all(|w| w[0].0 + w[0].1 <= w[1].0).then_some(v)
}

/// The band holding `x`.
#[inline]
fn band_of(bands: &[(usize, usize)], x: usize) -> Option<usize> {
    let i = bands.partition_point(|b| b.0 <= x).checked_sub(1)?;
    (x - bands[i].0 < bands[i].1).then_some(i)
}

impl BlockIndex {
    /// The index of `tiles`, or the first two (in manifest order) that overlap.
    fn build(tiles: &[TileEntry]) -> Result<BlockIndex, (usize, usize)> {
        if let Some(bands) = Bands::of(tiles)? {
            return Ok(BlockIndex::Bands(bands));
        }
        let tree = BlockTree::bulk_load(
            tiles
                .iter()
                .enumerate()
                .map(|(i, e)| GeomWithData::new(block_rect(e), i))
                .collect(),
        );
        // In manifest order, so that the pair named does not depend on the tree.
        for (i, a) in tiles.iter().enumerate() {
            if let Some(j) = tree
                .locate_in_envelope_intersecting(&block_rect(a).envelope())
                .map(|o| o.data)
                .filter(|&j| j != i)
                .min()
            {
                return Err((i.min(j), i.max(j)));
            }
        }
        Ok(BlockIndex::Tree(tree))
    }

    #[inline]
    fn locate(&self, row: usize, col: usize) -> Option<usize> {
        match self {
            BlockIndex::Bands(b) => b.locate(row, col),
            BlockIndex::Tree(t) => {
                let p = [i64::try_from(row).ok()?, i64::try_from(col).ok()?];
                t.locate_at_point(&p).map(|g| g.data)
            }
        }
    }
}

/// Distinguishes regions in the per-thread tile cache.
static NEXT_REGION_ID: AtomicU64 = AtomicU64::new(0);

/// A mapped tile as a thread caches it: its block and its field.
struct CachedTile {
    region: u64,
    row0: usize,
    col0: usize,
    rows: usize,
    cols: usize,
    field: Arc<MmapField>,
}

impl CachedTile {
    #[inline]
    fn contains(&self, row: usize, col: usize) -> bool {
        row >= self.row0
            && col >= self.col0
            && row - self.row0 < self.rows
            && col - self.col0 < self.cols
    }
}

thread_local! {
    /// The last tile this thread read from. Consecutive cells almost always fall in
    /// the same tile, so this skips the R-tree query and the lock of the open
    /// tiles. It holds the map: a tile unmapped by its region meanwhile stays
    /// mapped until this thread moves to another tile (one map per thread at most).
    static LAST_TILE: RefCell<Option<CachedTile>> = const { RefCell::new(None) };
}

/// The tiles mapped now, and what went wrong with tiles so far.
#[derive(Default)]
struct OpenTiles {
    /// Tile index → its field and the tick of its last use.
    mapped: HashMap<usize, (Arc<MmapField>, u64)>,
    /// Tiles unmapped by the region while a thread still held them: kept until
    /// that thread lets go, so that damage found in them meanwhile is not lost.
    retired: Vec<Arc<MmapField>>,
    tick: u64,
    /// Tiles that could not be opened; not retried (that would be one failing
    /// open per cell read).
    failed: HashSet<usize>,
    /// The first problem found: a tile that did not open, or damage found in a
    /// tile since unmapped.
    first_problem: Option<Arc<FieldError>>,
    /// Tile opens so far, reopens after unmapping included.
    opens: usize,
}

impl OpenTiles {
    fn note(&mut self, problem: FieldError) {
        self.first_problem.get_or_insert_with(|| Arc::new(problem));
    }

    /// Lets go of a tile, recording damage found in it if nobody else holds it.
    fn release(&mut self, field: Arc<MmapField>) {
        if Arc::strong_count(&field) == 1 {
            if let Err(e) = field.damage() {
                self.note(e);
            }
        } else {
            self.retired.push(field);
        }
    }

    /// Drops retired tiles no thread holds any more.
    fn prune_retired(&mut self) {
        let retired = std::mem::take(&mut self.retired);
        for field in retired {
            self.release(field);
        }
    }
}

pub struct Region {
    dir: PathBuf,
    manifest: RegionManifest,
    index: BlockIndex,
    open: Mutex<OpenTiles>,
    max_mapped: usize,
    id: u64,
}

impl Region {
    /// Opens the region in directory `dir`: reads and checks the manifest and
    /// indexes its tiles. Tile files are opened when first read (see the module
    /// documentation); [`Region::verify`] opens and checks every one.
    pub fn open(dir: &Path) -> Result<Region, FieldError> {
        Self::open_with_mapped(dir, MAX_MAPPED_TILES)
    }

    /// [`Region::open`] keeping at most `max_mapped` (at least one) tiles mapped.
    pub fn open_with_mapped(dir: &Path, max_mapped: usize) -> Result<Region, FieldError> {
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
        drop(text);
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
        if manifest.tiles.len() > MAX_REGION_TILES {
            return Err(bad(format!(
                "the manifest lists {} tiles, more than the {MAX_REGION_TILES} a region may have",
                manifest.tiles.len()
            )));
        }
        for entry in &manifest.tiles {
            check_tile_name(&entry.file).map_err(&bad)?;
            check_tile_block(union, entry).map_err(&bad)?;
        }
        // One file listed for two blocks would be read as both. Sorted rather than
        // hashed: a hostile manifest cannot make a sort slow.
        let mut names: Vec<&str> = manifest.tiles.iter().map(|e| e.file.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(bad(format!("tile {} is listed twice", w[0])));
        }
        drop(names);
        // Overlapping tiles would make the answer for a cell depend on which tile a
        // thread happened to read last.
        let index = BlockIndex::build(&manifest.tiles).map_err(|(a, b)| {
            bad(format!(
                "tiles {} and {} overlap",
                manifest.tiles[a].file, manifest.tiles[b].file
            ))
        })?;
        Ok(Region {
            dir: dir.to_path_buf(),
            manifest,
            index,
            open: Mutex::new(OpenTiles::default()),
            max_mapped: max_mapped.max(1),
            id: NEXT_REGION_ID.fetch_add(1, Ordering::Relaxed),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &RegionManifest {
        &self.manifest
    }

    /// Each tile's manifest entry and its field, opened (and checked against the
    /// region) in turn and not kept: walking every tile of a large region maps
    /// one at a time.
    pub fn tiles(&self) -> impl Iterator<Item = (&TileEntry, Result<MmapField, FieldError>)> + '_ {
        self.manifest
            .tiles
            .iter()
            .map(|e| (e, self.open_tile_file(e)))
    }

    /// Opens every tile and checks its checksums; the first failure.
    pub fn verify(&self) -> Result<(), FieldError> {
        self.tiles().try_for_each(|(_, field)| field?.verify())
    }

    /// Indices (into the manifest's tiles) of the tiles mapped now, ascending.
    pub fn mapped_tiles(&self) -> Vec<usize> {
        let open = self.lock_open();
        let mut v: Vec<usize> = open.mapped.keys().copied().collect();
        v.sort_unstable();
        v
    }

    /// How many times a tile file was opened since the region was: each tile read
    /// counts once, and again each time it is read after being unmapped.
    pub fn tile_opens(&self) -> usize {
        self.lock_open().opens
    }

    fn lock_open(&self) -> MutexGuard<'_, OpenTiles> {
        // Every update of the open tiles is complete before any call that could
        // panic, so a panic elsewhere cannot leave them inconsistent.
        self.open
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Opens the file of `entry` and checks that it is that block of the region.
    fn open_tile_file(&self, entry: &TileEntry) -> Result<MmapField, FieldError> {
        let field = MmapField::open(&self.dir.join(&entry.file))?;
        check_tile_lattice(
            &self.manifest.grid,
            &self.manifest.embedder,
            entry,
            field.metadata(),
        )
        .map_err(|what| FieldError::Region {
            path: self.dir.join(MANIFEST_NAME),
            what,
        })?;
        Ok(field)
    }

    /// Tile `i`, mapped: from the open tiles, or opened now (unmapping the least
    /// recently used tile beyond the bound). `None` for a tile that cannot be
    /// opened; the reason is kept for [`EmbeddingField::damage`].
    #[cold]
    fn acquire(&self, i: usize) -> Option<Arc<MmapField>> {
        let mut open = self.lock_open();
        open.tick += 1;
        let tick = open.tick;
        if let Some((field, used)) = open.mapped.get_mut(&i) {
            *used = tick;
            return Some(field.clone());
        }
        if open.failed.contains(&i) {
            return None;
        }
        open.prune_retired();
        open.opens += 1;
        let field = match self.open_tile_file(&self.manifest.tiles[i]) {
            Ok(f) => Arc::new(f),
            Err(e) => {
                open.failed.insert(i);
                open.note(e);
                return None;
            }
        };
        while open.mapped.len() >= self.max_mapped {
            let Some(oldest) = open
                .mapped
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(&k, _)| k)
            else {
                break;
            };
            if let Some((old, _)) = open.mapped.remove(&oldest) {
                open.release(old);
            }
        }
        open.mapped.insert(i, (field.clone(), tick));
        Some(field)
    }

    /// Index of the tile whose block holds cell (row, col) of the union lattice.
    fn locate(&self, row: usize, col: usize) -> Option<usize> {
        self.index.locate(row, col)
    }

    /// Runs `f` on the tile holding cell (row, col); `None` where no usable tile
    /// holds it.
    #[inline]
    fn with_tile<R>(&self, row: usize, col: usize, f: impl FnOnce(&CachedTile) -> R) -> Option<R> {
        LAST_TILE.with(|last| {
            let mut last = last.borrow_mut();
            if let Some(t) = last.as_ref() {
                if t.region == self.id && t.contains(row, col) {
                    return Some(f(t));
                }
            }
            let i = self.locate(row, col)?;
            let field = self.acquire(i)?;
            let e = &self.manifest.tiles[i];
            let tile = last.insert(CachedTile {
                region: self.id,
                row0: e.row0,
                col0: e.col0,
                rows: e.rows,
                cols: e.cols,
                field,
            });
            Some(f(tile))
        })
    }
}

/// One tile seen through the union lattice. The shared bilinear code runs on union
/// coordinates either way, so sampling through the view is bit-identical to the
/// per-cell path; it only skips looking up the tile of every corner.
struct TileView<'a> {
    grid: &'a Grid,
    tile: &'a CachedTile,
}

impl EmbeddingField for TileView<'_> {
    fn grid(&self) -> &Grid {
        self.grid
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        let t = self.tile;
        t.contains(row, col) && t.field.accumulate_cell(row - t.row0, col - t.col0, terms)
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

impl Region {
    /// Runs `f` on the view of the tile holding the whole 2×2 interpolation
    /// stencil of `p`, if one does.
    #[inline]
    fn with_stencil_tile<R>(&self, p: Point, f: impl FnOnce(&TileView<'_>) -> R) -> Option<R> {
        let grid = &self.manifest.grid;
        let s = grid.stencil(p)?;
        self.with_tile(s.row, s.col, |tile| {
            tile.contains(s.row + 1, s.col + 1)
                .then(|| f(&TileView { grid, tile }))
        })
        .flatten()
    }
}

impl EmbeddingField for Region {
    fn grid(&self) -> &Grid {
        &self.manifest.grid
    }

    fn damage(&self) -> Result<(), FieldError> {
        let open = self.lock_open();
        if let Some(e) = &open.first_problem {
            return Err(FieldError::Tile(e.clone()));
        }
        open.mapped
            .values()
            .map(|(f, _)| f)
            .chain(&open.retired)
            .try_for_each(|f| f.damage())
    }

    fn sample(&self, p: Point, out: &mut [f32]) -> Result<(), NoCoverage> {
        match self.with_stencil_tile(p, |view| view.sample(p, &mut *out)) {
            Some(r) => r,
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
        match self.with_stencil_tile(p, |view| {
            view.sample_with_gradient(p, &mut *value, &mut *d_dx, &mut *d_dy)
        }) {
            Some(r) => r,
            None => PerCell(self).sample_with_gradient(p, value, d_dx, d_dy),
        }
    }

    #[inline]
    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        self.with_tile(row, col, |t| {
            t.field.accumulate_cell(row - t.row0, col - t.col0, terms)
        })
        .unwrap_or(false)
    }

    #[inline]
    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        self.with_tile(row, col, |t| {
            t.field.dot_cell(row - t.row0, col - t.col0, v)
        })
        .flatten()
    }
}

/// The closed rectangle of lattice cells a tile covers.
fn block_rect(e: &TileEntry) -> Rectangle<[i64; 2]> {
    // check_tile_block bounded every coordinate by the lattice, whose cell count
    // Grid::validate bounds far below i64::MAX.
    let at = |v: usize| v as i64;
    Rectangle::from_corners(
        [at(e.row0), at(e.col0)],
        [at(e.row0 + e.rows - 1), at(e.col0 + e.cols - 1)],
    )
}

/// A tile's block must be non-empty and inside the union lattice.
fn check_tile_block(union: &Grid, e: &TileEntry) -> Result<(), String> {
    if e.rows == 0 || e.cols == 0 {
        return Err(format!(
            "tile {} has no cells ({}×{})",
            e.file, e.rows, e.cols
        ));
    }
    let inside =
        |first: usize, len: usize, n: usize| first.checked_add(len).is_some_and(|end| end <= n);
    if !inside(e.row0, e.rows, union.rows) || !inside(e.col0, e.cols, union.cols) {
        return Err(format!(
            "tile {} reaches outside the region lattice",
            e.file
        ));
    }
    Ok(())
}

/// A tile name from the manifest must be a plain relative file name: one normal
/// path component (no separator, no `..`, not absolute), no backslash, and no
/// control character, which a terminal showing an error would obey (OSC/CSI
/// escapes) or which would cut the name short (NUL). It is quoted with `{:?}`,
/// which escapes what it refuses.
fn check_tile_name(name: &str) -> Result<(), String> {
    // What writers name tiles (`tile_r012_c034.emf`): plain without parsing a
    // path, which for 10⁵ names would be a good part of the open.
    let simple = |b: &u8| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.');
    if name.bytes().all(|b| simple(&b)) && !name.is_empty() && name != "." && name != ".." {
        return Ok(());
    }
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

/// What a region writer puts in one tile of the lattice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TileKind {
    /// A tile of the field's vectors.
    Data,
    /// A complete tile of zero vectors that costs no disk space for its data (a
    /// sparse file): a placeholder listed in the manifest, for synthetic regions of
    /// a province's size whose flights read only a few data tiles.
    Zero,
    /// No tile: its cells hold no embedding.
    Absent,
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
    let kind = |tr, tc| {
        if keep_tile(tr, tc) {
            TileKind::Data
        } else {
            TileKind::Absent
        }
    };
    write_region_with(dir, meta, tile_cells, kind, cell, progress)
}

/// [`write_region`] with each tile's kind given by `kind(tile_row, tile_col)`.
/// Zero tiles are written without a sync each (thousands of syncs would take
/// longer than the rest); the filesystem is synced once before the manifest, so a
/// region whose manifest exists is still whole after a power loss.
pub fn write_region_with<F, K>(
    dir: &Path,
    meta: &FieldMetadata,
    tile_cells: usize,
    kind: K,
    cell: F,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<PathBuf, FieldError>
where
    F: Fn(usize, usize, &mut [f32]) -> bool + Sync,
    K: Fn(usize, usize) -> TileKind,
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
    let mut unsynced = false;
    let col_spans = tile_spans(union.cols, tile_cells);
    for (tr, &(row0, rows)) in tile_spans(union.rows, tile_cells).iter().enumerate() {
        for (tc, &(col0, cols)) in col_spans.iter().enumerate() {
            let kind = kind(tr, tc);
            if kind == TileKind::Absent {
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
                // Left by a run that may have stopped before its sync.
                unsynced |= kind == TileKind::Zero;
            } else if kind == TileKind::Zero {
                write_zero_field_unsynced(&path, tile_meta)?;
                unsynced = true;
                progress(rows);
            } else {
                let writer = FieldWriter::create(&path, tile_meta)?;
                fill_field(&writer, |r, c, out| cell(row0 + r, col0 + c, out), progress)?;
                writer.finish()?;
            }
            tiles.push(entry);
        }
    }
    if tiles.is_empty() {
        return Err(FieldError::Region {
            path: manifest_path,
            what: "no tile to write: every tile of the lattice is absent".into(),
        });
    }
    if unsynced {
        sync_filesystem_of(dir)?;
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
    fn band_layouts_are_recognised_and_others_take_the_tree() {
        let t = |row0, col0, rows, cols| TileEntry {
            file: String::new(),
            row0,
            col0,
            rows,
            cols,
        };
        // Two row bands and two column bands, one slot empty.
        let b = Bands::of(&[t(0, 0, 3, 4), t(0, 4, 3, 2), t(3, 0, 5, 4)])
            .unwrap()
            .unwrap();
        assert_eq!(b.locate(2, 5), Some(1));
        assert_eq!(b.locate(7, 3), Some(2));
        assert_eq!(b.locate(4, 5), None, "the empty slot");
        assert_eq!(b.locate(8, 0), None, "below the last band");
        assert_eq!(b.locate(0, 6), None, "east of the last band");
        // A tile across two column bands: no band layout.
        assert!(Bands::of(&[t(0, 0, 3, 6), t(3, 0, 3, 4), t(3, 4, 3, 2)])
            .unwrap()
            .is_none());
        // One block twice: the two tiles overlap, named in manifest order.
        assert_eq!(
            Bands::of(&[t(0, 0, 3, 4), t(3, 0, 3, 4), t(0, 0, 3, 4)]).err(),
            Some((0, 2))
        );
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
