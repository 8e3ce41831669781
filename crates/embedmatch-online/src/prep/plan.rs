//! The layout of a prep run: the region lattice over the imagery, its tiles (those
//! that touch imagery), and each tile's bands of rows with the rectangle of imagery
//! rendered for them.
//!
//! Everything here is a pure function of the imagery's footprints and the settings,
//! so an interrupted run and its resume compute exactly the same bands from exactly
//! the same rendered pixels.

use super::{PrepError, PrepSettings};
use embedmatch_core::field::{tile_spans, Grid, TileEntry};
use embedmatch_core::geo::SourceFootprint;
use embedmatch_core::geom::{Extent, Point};

/// Rendered band images start on a global lattice of this many pixels, so that a
/// dense model's feature lattice (total stride 32 px) has the same phase in every band.
pub const PIXEL_ALIGN: u32 = 32;
/// A band's rows span at least this many times its rendering margins (window plus
/// context on both sides), so that margins cost at most about a quarter of the work.
const BAND_MARGIN_RATIO: f64 = 4.0;
/// Largest band image rendered at once (pixels): bounds the memory of a run.
pub const MAX_BAND_PIXELS: u64 = 32 << 20;
/// Tolerance, in strides, when placing the lattice on the imagery's extent.
const LATTICE_TOLERANCE: f64 = 1e-9;

/// The tiles and bands of a prep run.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepPlan {
    /// The region lattice (all tiles are blocks of it).
    pub grid: Grid,
    pub tile_cells: usize,
    /// Rows per band: a whole number of the writer's checksummed row blocks.
    pub band_rows: usize,
    pub block_rows: u32,
    /// Tiles that touch imagery, in row-major tile order.
    pub tiles: Vec<TileEntry>,
    /// Tiles of the lattice left out because no imagery reaches them.
    pub skipped_tiles: usize,
    pub gsd_m: f64,
    window_m: f64,
    context_m: f64,
}

/// The imagery rendered for one band.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandRender {
    /// Map position of the outer top-left corner of the band image.
    pub top_left: Point,
    pub width: u32,
    pub height: u32,
}

impl PrepPlan {
    /// Lays the lattice over `extent` (the imagery's bounding box in the target CRS):
    /// cell centres on multiples of the stride, every window inside the extent.
    /// Tiles whose windows miss every footprint are left out.
    pub fn new(
        footprints: &[SourceFootprint],
        extent: Extent,
        crs: &str,
        settings: &PrepSettings,
        dims: usize,
        block_rows: u32,
    ) -> Result<PrepPlan, PrepError> {
        settings.validate()?;
        let (s, w) = (settings.stride_m, settings.window_m);
        let half = 0.5 * w;
        let snap_up = |v: f64| (v / s - LATTICE_TOLERANCE).ceil() * s;
        let snap_down = |v: f64| (v / s + LATTICE_TOLERANCE).floor() * s;
        let x0 = snap_up(extent.min_x + half);
        let x1 = snap_down(extent.max_x - half);
        let y0 = snap_down(extent.max_y - half);
        let y1 = snap_up(extent.min_y + half);
        let count = |a: f64, b: f64| ((b - a) / s).round() as i64 + 1;
        let (cols, rows) = (count(x0, x1), count(y1, y0));
        if cols < 2 || rows < 2 {
            return Err(PrepError::TooSmall(format!(
                "the imagery covers {:.1} m × {:.1} m, too little for 2×2 windows of {w} m at a {s} m stride",
                extent.width(),
                extent.height()
            )));
        }
        let grid = Grid {
            crs: crs.to_string(),
            origin_x: x0,
            origin_y: y0,
            cell_m: s,
            rows: rows as usize,
            cols: cols as usize,
            dims,
            window_m: w,
        };
        grid.validate().map_err(PrepError::Grid)?;
        let tile_cells = settings.tile_cells();
        let mut tiles = Vec::new();
        let mut skipped = 0;
        for (tr, &(row0, nrows)) in tile_spans(grid.rows, tile_cells).iter().enumerate() {
            for (tc, &(col0, ncols)) in tile_spans(grid.cols, tile_cells).iter().enumerate() {
                let entry = TileEntry {
                    file: format!("tile_r{tr:03}_c{tc:03}.emf"),
                    row0,
                    col0,
                    rows: nrows,
                    cols: ncols,
                };
                let reach = windows_extent(&grid, &entry, 0..nrows);
                if footprints
                    .iter()
                    .any(|f| rect_meets_polygon(&reach, &f.outline))
                {
                    tiles.push(entry);
                } else {
                    skipped += 1;
                }
            }
        }
        let block = block_rows.max(1) as usize;
        let margin = w + 2.0 * settings.context_m;
        let mut band_rows = match settings.max_band_m {
            Some(max_m) => forward_band_rows(tile_cells, block, s, margin, settings.gsd_m, max_m),
            None => {
                let blocks = (BAND_MARGIN_RATIO * margin / (block as f64 * s))
                    .ceil()
                    .max(1.0) as usize;
                blocks.min(tile_cells.div_ceil(block)).max(1) * block
            }
        };
        let band_pixels = |rows: usize| {
            let wpx =
                ((tile_cells + 1) as f64 * s + margin) / settings.gsd_m + 2.0 * PIXEL_ALIGN as f64;
            let hpx = (rows as f64 * s + margin) / settings.gsd_m + 2.0 * PIXEL_ALIGN as f64;
            wpx * hpx
        };
        while band_rows > block && band_pixels(band_rows) > MAX_BAND_PIXELS as f64 {
            band_rows -= block;
        }
        if band_pixels(band_rows) > MAX_BAND_PIXELS as f64 {
            return Err(PrepError::Settings(format!(
                "one band of a {} m tile is {:.0} Mpx at {} m/px, more than {} Mpx; use a smaller --tile-m or a coarser --gsd",
                settings.tile_m,
                band_pixels(band_rows) / 1e6,
                settings.gsd_m,
                MAX_BAND_PIXELS >> 20
            )));
        }
        Ok(PrepPlan {
            grid,
            tile_cells,
            band_rows,
            block_rows,
            tiles,
            skipped_tiles: skipped,
            gsd_m: settings.gsd_m,
            window_m: w,
            context_m: settings.context_m,
        })
    }

    /// Tile-local row ranges of `tile`'s bands; each starts on a row block.
    pub fn bands(&self, tile: &TileEntry) -> Vec<std::ops::Range<usize>> {
        (0..tile.rows)
            .step_by(self.band_rows)
            .map(|r| r..(r + self.band_rows).min(tile.rows))
            .collect()
    }

    /// The imagery to render for the band of tile-local `rows` of `tile`: every
    /// window of the band plus the context, grown outwards onto the global
    /// [`PIXEL_ALIGN`] lattice.
    pub fn band_render(&self, tile: &TileEntry, rows: std::ops::Range<usize>) -> BandRender {
        let reach = windows_extent(&self.grid, tile, rows);
        let g = self.gsd_m;
        let pitch = f64::from(PIXEL_ALIGN) * g;
        let left = ((reach.min_x - self.context_m) / pitch).floor() * pitch;
        let top = ((reach.max_y + self.context_m) / pitch).ceil() * pitch;
        let right = reach.max_x + self.context_m;
        let bottom = reach.min_y - self.context_m;
        let px = |len: f64| {
            let n = (len / g - LATTICE_TOLERANCE).ceil().max(1.0) as u32;
            n.div_ceil(PIXEL_ALIGN) * PIXEL_ALIGN
        };
        BandRender {
            top_left: Point::new(left, top),
            width: px(right - left),
            height: px(top - bottom),
        }
    }

    /// Cells of the kept tiles.
    pub fn planned_cells(&self) -> usize {
        self.tiles.iter().map(|t| t.rows * t.cols).sum()
    }

    pub fn window_m(&self) -> f64 {
        self.window_m
    }
}

/// Band rows for a model that embeds at most `max_m` of height in one forward:
/// the most whole row blocks whose band (windows, margin and the snap to the
/// pixel lattice) still fits, then evened out over the tile, so that a tile
/// has as few bands — each one margin of recomputed imagery — as fit, and no
/// short last band that is mostly margin. At least one block.
fn forward_band_rows(
    tile_cells: usize,
    block: usize,
    stride_m: f64,
    margin_m: f64,
    gsd_m: f64,
    max_m: f64,
) -> usize {
    let align = f64::from(PIXEL_ALIGN);
    let band_px = |rows: usize| {
        let px = ((rows.max(1) - 1) as f64 * stride_m + margin_m) / gsd_m + align;
        (px / align).ceil() * align
    };
    let max_px = max_m / gsd_m;
    let most_blocks = tile_cells.div_ceil(block).max(1);
    let fit = (1..=most_blocks)
        .take_while(|&b| band_px(b * block) <= max_px + LATTICE_TOLERANCE)
        .last()
        .unwrap_or(1);
    let bands = most_blocks.div_ceil(fit);
    most_blocks.div_ceil(bands) * block
}

/// The ground reached by the windows of tile-local `rows` of `tile`.
fn windows_extent(grid: &Grid, tile: &TileEntry, rows: std::ops::Range<usize>) -> Extent {
    let half = 0.5 * grid.window_m;
    let nw = grid.cell_center(tile.row0 + rows.start, tile.col0);
    let se = grid.cell_center(tile.row0 + rows.end - 1, tile.col0 + tile.cols - 1);
    Extent {
        min_x: nw.x - half,
        max_x: se.x + half,
        min_y: se.y - half,
        max_y: nw.y + half,
    }
}

/// Whether the rectangle and the closed polygon share any point.
pub fn rect_meets_polygon(rect: &Extent, polygon: &[Point]) -> bool {
    if polygon.is_empty() {
        return false;
    }
    if polygon.iter().any(|p| rect.contains(*p)) {
        return true;
    }
    let corners = [
        Point::new(rect.min_x, rect.min_y),
        Point::new(rect.max_x, rect.min_y),
        Point::new(rect.max_x, rect.max_y),
        Point::new(rect.min_x, rect.max_y),
    ];
    if corners.iter().any(|c| point_in_polygon(*c, polygon)) {
        return true;
    }
    let n = polygon.len();
    (0..n).any(|i| {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        (0..4).any(|k| segments_cross(a, b, corners[k], corners[(k + 1) % 4]))
    })
}

pub(crate) fn point_in_polygon(p: Point, polygon: &[Point]) -> bool {
    let n = polygon.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

fn segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool {
    let orient =
        |p: Point, q: Point, r: Point| (q.x - p.x) * (r.y - p.y) - (q.y - p.y) * (r.x - p.x);
    let (o1, o2) = (orient(a, b, c), orient(a, b, d));
    let (o3, o4) = (orient(c, d, a), orient(c, d, b));
    o1 * o2 <= 0.0 && o3 * o4 <= 0.0 && (o1 != 0.0 || o2 != 0.0 || o3 != 0.0 || o4 != 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, side: f64) -> SourceFootprint {
        let outline = vec![
            Point::new(x0, y0),
            Point::new(x0 + side, y0),
            Point::new(x0 + side, y0 + side),
            Point::new(x0, y0 + side),
        ];
        SourceFootprint {
            path: "a.tif".into(),
            outline,
            extent: Extent {
                min_x: x0,
                min_y: y0,
                max_x: x0 + side,
                max_y: y0 + side,
            },
            gsd_m: 0.25,
        }
    }

    fn settings() -> PrepSettings {
        PrepSettings {
            tile_m: 64.0,
            ..PrepSettings::new(0.25)
        }
    }

    #[test]
    fn lattice_sits_on_stride_multiples_with_every_window_inside() {
        let fp = square(1001.0, 2003.0, 300.0);
        let plan = PrepPlan::new(
            std::slice::from_ref(&fp),
            fp.extent,
            "EPSG:32634",
            &settings(),
            3,
            16,
        )
        .unwrap();
        let g = &plan.grid;
        assert_eq!(g.origin_x % 4.0, 0.0);
        assert_eq!(g.origin_y % 4.0, 0.0);
        let e = g.extent();
        assert!(e.min_x - 8.0 >= fp.extent.min_x && e.max_x + 8.0 <= fp.extent.max_x);
        assert!(e.min_y - 8.0 >= fp.extent.min_y && e.max_y + 8.0 <= fp.extent.max_y);
        // One more column would not fit.
        assert!(e.max_x + 4.0 + 8.0 > fp.extent.max_x);
        assert_eq!(plan.skipped_tiles, 0);
        let covered: usize = plan.planned_cells();
        assert_eq!(covered, g.rows * g.cols);
    }

    /// A dense model's bound on one forward cuts a 1024 m tile (256 rows) into
    /// as few bands as fit it, of equal height, each rendered within the bound.
    #[test]
    fn bands_fit_the_models_forward_and_are_even() {
        let fp = square(0.0, 0.0, 1100.0);
        for (max_px, bands, rows) in [(1920.0, 3, 96), (1792.0, 4, 64), (700.0, 16, 16)] {
            let s = PrepSettings {
                tile_m: 1024.0,
                window_m: 8.0,
                context_m: 32.0,
                max_band_m: Some(max_px * 0.25),
                ..PrepSettings::new(0.25)
            };
            let plan = PrepPlan::new(
                std::slice::from_ref(&fp),
                fp.extent,
                "EPSG:32634",
                &s,
                3,
                16,
            )
            .unwrap();
            let full = plan
                .tiles
                .iter()
                .find(|t| t.rows == 256)
                .expect("a full tile");
            let cut = plan.bands(full);
            assert_eq!(
                (cut.len(), plan.band_rows),
                (bands, rows),
                "bound {max_px} px"
            );
            for r in cut {
                let h = plan.band_render(full, r.clone()).height;
                assert!(f64::from(h) <= max_px, "band {r:?}: {h} px > {max_px}");
            }
        }
    }

    #[test]
    fn tiles_away_from_every_footprint_are_skipped() {
        // Two squares at opposite corners of a 600 m box: the middle tiles see nothing.
        let a = square(0.0, 0.0, 100.0);
        let b = square(500.0, 500.0, 100.0);
        let extent = Extent {
            min_x: 0.0,
            min_y: 0.0,
            max_x: 600.0,
            max_y: 600.0,
        };
        let plan = PrepPlan::new(&[a, b], extent, "EPSG:32634", &settings(), 3, 16).unwrap();
        assert!(plan.skipped_tiles > 0);
        assert!(plan.tiles.len() >= 2);
        for t in &plan.tiles {
            let reach = windows_extent(&plan.grid, t, 0..t.rows);
            let near_a = reach.min_x <= 100.0 && reach.min_y <= 100.0;
            let near_b = reach.max_x >= 500.0 && reach.max_y >= 500.0;
            assert!(near_a || near_b, "{t:?} kept");
        }
    }

    #[test]
    fn bands_render_aligned_images_covering_their_windows() {
        let fp = square(0.0, 0.0, 300.0);
        let mut s = settings();
        s.context_m = 10.0;
        let plan =
            PrepPlan::new(std::slice::from_ref(&fp), fp.extent, "EPSG:32634", &s, 3, 4).unwrap();
        assert_eq!(plan.band_rows % 4, 0);
        let t = &plan.tiles[0];
        let bands = plan.bands(t);
        assert_eq!(bands.iter().map(|b| b.len()).sum::<usize>(), t.rows);
        for b in bands {
            let r = plan.band_render(t, b.clone());
            let reach = windows_extent(&plan.grid, t, b);
            let pitch = 32.0 * 0.25;
            assert_eq!((r.top_left.x / pitch).fract(), 0.0);
            assert_eq!((r.top_left.y / pitch).fract(), 0.0);
            assert_eq!(r.width % 32, 0);
            assert!(r.top_left.x <= reach.min_x - 10.0);
            assert!(r.top_left.y >= reach.max_y + 10.0);
            assert!(r.top_left.x + f64::from(r.width) * 0.25 >= reach.max_x + 10.0);
            assert!(r.top_left.y - f64::from(r.height) * 0.25 <= reach.min_y - 10.0);
        }
    }

    #[test]
    fn polygon_rectangle_meeting() {
        let tri = [
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(0.0, 10.0),
        ];
        let r = |a: f64, b: f64, c: f64, d: f64| Extent {
            min_x: a,
            min_y: b,
            max_x: c,
            max_y: d,
        };
        assert!(rect_meets_polygon(&r(1.0, 1.0, 2.0, 2.0), &tri)); // inside
        assert!(rect_meets_polygon(&r(-5.0, -5.0, 20.0, 20.0), &tri)); // contains
        assert!(rect_meets_polygon(&r(4.0, 4.0, 8.0, 8.0), &tri)); // crosses hypotenuse
        assert!(!rect_meets_polygon(&r(6.0, 6.0, 8.0, 8.0), &tri)); // beyond it
        assert!(!rect_meets_polygon(&r(11.0, 0.0, 12.0, 1.0), &tri));
    }
}
