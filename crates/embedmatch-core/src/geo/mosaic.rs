//! One or more georeferenced rasters seen as one map in a metric target CRS.
//!
//! Sources may be in any supported CRS (e.g. EPSG:4326 tiles) and may leave gaps;
//! [`Mosaic::render`] resamples them on the fly (bilinear, supersampled when an
//! output pixel spans several source pixels) into a north-up image at a chosen
//! ground sample distance, reading only the source chunks it needs, with a validity
//! mask that is 0 wherever no source has data.

use super::crs::{utm_zone_for, Crs, CrsError, LatLon};
use super::error::RasterError;
use super::raster::{OpenOptions, PixelWindow, Raster, RgbWindow, MAX_WINDOW_PIXELS, VALID};
use crate::geom::{Extent, Point};
use image::{GrayImage, RgbImage};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Points per raster edge when its outline is projected into the target CRS.
const OUTLINE_POINTS_PER_EDGE: usize = 16;
/// Output pixels between exactly projected nodes of the resampling grid; between
/// them source coordinates are interpolated bilinearly. Over 16 px of a metric map
/// the projection is affine to far below a thousandth of a source pixel.
const GRID_STEP_PX: u32 = 16;
/// Source pixels read beyond the projected bounding box, for bilinear neighbours.
const WINDOW_MARGIN_PX: i64 = 2;
/// How far (source pixels) the output lattice may sit from the source's for a
/// render to copy pixels instead of interpolating them: well below what moves
/// a bilinear sample by a grey level.
const ALIGNED_TOLERANCE_PX: f64 = 1e-6;
/// Most sub-samples per axis when an output pixel covers many source pixels.
const MAX_SUPERSAMPLING: usize = 8;

#[derive(Debug, thiserror::Error)]
pub enum MosaicError {
    #[error("a mosaic needs at least one raster")]
    Empty,
    #[error(transparent)]
    Raster(#[from] RasterError),
    #[error("target CRS {0} is not ground-metric: render into a UTM zone, EPSG:2180 or EPSG:3035")]
    NotMetric(Crs),
    #[error("{}: its outline cannot be converted to {target}: {source}", path.display())]
    Footprint {
        path: PathBuf,
        target: Crs,
        source: CrsError,
    },
    #[error("invalid render request: {0}")]
    InvalidRequest(String),
}

/// Where one source lies in the target CRS.
#[derive(Clone, Debug)]
pub struct SourceFootprint {
    pub path: PathBuf,
    /// The source's outline (its four edges, sampled) in the target CRS.
    pub outline: Vec<Point>,
    /// Bounding box of `outline`.
    pub extent: Extent,
    /// Approximate ground size of one source pixel in metres (mean of x and y).
    pub gsd_m: f64,
}

/// A rendered piece of the mosaic.
#[derive(Clone, Debug)]
pub struct MosaicImage {
    pub rgb: RgbImage,
    /// [`VALID`] where some source has data, 0 elsewhere (holes, outside, nodata).
    pub valid: GrayImage,
    /// Target-CRS position of the outer top-left corner of pixel (0, 0).
    pub top_left: Point,
    pub gsd_m: f64,
}

impl MosaicImage {
    pub fn valid_fraction(&self) -> f64 {
        let n = self.valid.pixels().filter(|p| p.0[0] == VALID).count();
        n as f64 / (self.valid.width() as f64 * self.valid.height() as f64).max(1.0)
    }

    /// Target-CRS position of the centre of pixel (col, row).
    pub fn pixel_centre(&self, col: u32, row: u32) -> Point {
        Point::new(
            self.top_left.x + (f64::from(col) + 0.5) * self.gsd_m,
            self.top_left.y - (f64::from(row) + 0.5) * self.gsd_m,
        )
    }
}

/// Rasters rendered together in one metric CRS; earlier sources win where they overlap.
#[derive(Debug)]
pub struct Mosaic {
    sources: Vec<Raster>,
    target: Crs,
    footprints: Vec<SourceFootprint>,
    extent: Extent,
}

/// The CRS a mosaic is rendered in by default: the sources' own CRS when they share
/// one that is ground-metric, else the WGS84 UTM zone of the centre of their extent.
pub fn default_target_crs(sources: &[Raster]) -> Result<Crs, MosaicError> {
    let first = sources.first().ok_or(MosaicError::Empty)?;
    if first.crs().is_ground_metric() && sources.iter().all(|s| s.crs() == first.crs()) {
        return Ok(first.crs().clone());
    }
    let (mut lat0, mut lat1, mut lon0, mut lon1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in sources {
        for c in s.corners() {
            let ll = s
                .crs()
                .xy_to_wgs84(c.x, c.y)
                .map_err(|source| MosaicError::Footprint {
                    path: s.path().to_path_buf(),
                    target: Crs::wgs84(),
                    source,
                })?;
            lat0 = lat0.min(ll.lat);
            lat1 = lat1.max(ll.lat);
            lon0 = lon0.min(ll.lon);
            lon1 = lon1.max(ll.lon);
        }
    }
    let centre = LatLon::new(0.5 * (lat0 + lat1), 0.5 * (lon0 + lon1));
    Crs::from_epsg(utm_zone_for(centre.lat, centre.lon)).map_err(|source| MosaicError::Footprint {
        path: first.path().to_path_buf(),
        target: Crs::wgs84(),
        source,
    })
}

fn footprint(src: &Raster, target: &Crs) -> Result<SourceFootprint, MosaicError> {
    let err = |source| MosaicError::Footprint {
        path: src.path().to_path_buf(),
        target: target.clone(),
        source,
    };
    let (w, h) = (f64::from(src.width()), f64::from(src.height()));
    let n = OUTLINE_POINTS_PER_EDGE;
    let mut outline = Vec::with_capacity(4 * n);
    for k in 0..4 * n {
        let t = (k % n) as f64 / n as f64;
        let (c, r) = match k / n {
            0 => (t * w, 0.0),
            1 => (w, t * h),
            2 => ((1.0 - t) * w, h),
            _ => (0.0, (1.0 - t) * h),
        };
        let p = src.transform().pixel_to_map(c, r);
        let (x, y) = src.crs().convert_to(target, p.x, p.y).map_err(err)?;
        outline.push(Point::new(x, y));
    }
    let extent = bounding_box(&outline);
    // Ground size of a pixel from the outline: width and height over pixel counts.
    let gsd_m = 0.5 * (extent.width() / w + extent.height() / h);
    Ok(SourceFootprint {
        path: src.path().to_path_buf(),
        outline,
        extent,
        gsd_m,
    })
}

fn bounding_box(points: &[Point]) -> Extent {
    let mut e = Extent {
        min_x: f64::INFINITY,
        min_y: f64::INFINITY,
        max_x: f64::NEG_INFINITY,
        max_y: f64::NEG_INFINITY,
    };
    for p in points {
        e.min_x = e.min_x.min(p.x);
        e.min_y = e.min_y.min(p.y);
        e.max_x = e.max_x.max(p.x);
        e.max_y = e.max_y.max(p.y);
    }
    e
}

fn intersects(a: &Extent, b: &Extent) -> bool {
    a.min_x <= b.max_x && b.min_x <= a.max_x && a.min_y <= b.max_y && b.min_y <= a.max_y
}

impl Mosaic {
    /// A mosaic of `sources` in `target` (None: [`default_target_crs`]).
    pub fn new(sources: Vec<Raster>, target: Option<Crs>) -> Result<Mosaic, MosaicError> {
        if sources.is_empty() {
            return Err(MosaicError::Empty);
        }
        let target = match target {
            Some(t) => t,
            None => default_target_crs(&sources)?,
        };
        if !target.is_ground_metric() {
            return Err(MosaicError::NotMetric(target));
        }
        let footprints = sources
            .iter()
            .map(|s| footprint(s, &target))
            .collect::<Result<Vec<_>, _>>()?;
        let corners: Vec<Point> = footprints
            .iter()
            .flat_map(|f| {
                let e = f.extent;
                [Point::new(e.min_x, e.min_y), Point::new(e.max_x, e.max_y)]
            })
            .collect();
        let extent = bounding_box(&corners);
        Ok(Mosaic {
            sources,
            target,
            footprints,
            extent,
        })
    }

    /// Opens every path with `opts` and makes a mosaic of them.
    pub fn open<P: AsRef<Path>>(
        paths: &[P],
        opts: &OpenOptions,
        target: Option<Crs>,
    ) -> Result<Mosaic, MosaicError> {
        let sources = paths
            .iter()
            .map(|p| Raster::open(p, opts))
            .collect::<Result<Vec<_>, _>>()?;
        Mosaic::new(sources, target)
    }

    pub fn target_crs(&self) -> &Crs {
        &self.target
    }

    /// The bounding box of all sources in the target CRS (gaps included).
    pub fn extent(&self) -> Extent {
        self.extent
    }

    pub fn footprints(&self) -> &[SourceFootprint] {
        &self.footprints
    }

    pub fn sources(&self) -> &[Raster] {
        &self.sources
    }

    /// The finest source pixel size in metres: the natural GSD to render at.
    pub fn finest_gsd_m(&self) -> f64 {
        self.footprints
            .iter()
            .map(|f| f.gsd_m)
            .fold(f64::INFINITY, f64::min)
    }

    /// Renders the `extent` (grown to whole pixels from its top-left corner).
    pub fn render_extent(&self, extent: Extent, gsd_m: f64) -> Result<MosaicImage, MosaicError> {
        if extent.is_empty() || !(gsd_m > 0.0 && gsd_m.is_finite()) {
            return Err(MosaicError::InvalidRequest(format!(
                "extent {extent:?} at {gsd_m} m per pixel"
            )));
        }
        let w = (extent.width() / gsd_m).ceil().max(1.0);
        let h = (extent.height() / gsd_m).ceil().max(1.0);
        if w * h > MAX_WINDOW_PIXELS as f64 {
            return Err(MosaicError::InvalidRequest(format!(
                "{w}×{h} px is more than {MAX_WINDOW_PIXELS} pixels; render in tiles"
            )));
        }
        self.render(
            Point::new(extent.min_x, extent.max_y),
            w as u32,
            h as u32,
            gsd_m,
        )
    }

    /// Renders `width`×`height` pixels of `gsd_m` metres whose outer top-left corner is
    /// at `top_left` in the target CRS, north up. Sources not touched are released
    /// from memory.
    pub fn render(
        &self,
        top_left: Point,
        width: u32,
        height: u32,
        gsd_m: f64,
    ) -> Result<MosaicImage, MosaicError> {
        if width == 0 || height == 0 || !(gsd_m > 0.0 && gsd_m.is_finite()) || !top_left.is_finite()
        {
            return Err(MosaicError::InvalidRequest(format!(
                "{width}×{height} px at {gsd_m} m per pixel from {top_left:?}"
            )));
        }
        if u64::from(width) * u64::from(height) > MAX_WINDOW_PIXELS {
            return Err(MosaicError::InvalidRequest(format!(
                "{width}×{height} px is more than {MAX_WINDOW_PIXELS} pixels; render in tiles"
            )));
        }
        let (w, h) = (width as usize, height as usize);
        let mut rgb = vec![0u8; 3 * w * h];
        let mut valid = vec![0u8; w * h];
        let area = Extent {
            min_x: top_left.x,
            max_x: top_left.x + f64::from(width) * gsd_m,
            min_y: top_left.y - f64::from(height) * gsd_m,
            max_y: top_left.y,
        };
        for (src, fp) in self.sources.iter().zip(&self.footprints) {
            if !intersects(&fp.extent, &area) {
                src.release_cache();
                continue;
            }
            let grid = SourceGrid::new(src, &self.target, top_left, width, height, gsd_m);
            let Some(win) = grid.window(src) else {
                continue;
            };
            if u64::from(win.width) * u64::from(win.height) > MAX_WINDOW_PIXELS {
                return Err(MosaicError::InvalidRequest(format!(
                    "the request needs a {}×{} px window of {}; render smaller tiles",
                    win.width,
                    win.height,
                    src.path().display()
                )));
            }
            let pixels = src.read_window(win)?;
            let k = supersampling(gsd_m, fp.gsd_m);
            let origin = (win.col as f64, win.row as f64);
            if let Some(offset) = grid.integer_offset().filter(|_| k == 1) {
                copy_aligned(&pixels, &win, offset, w, &mut rgb, &mut valid);
                continue;
            }
            rgb.par_chunks_mut(3 * w)
                .zip(valid.par_chunks_mut(w))
                .enumerate()
                .for_each(|(r, (rgb_row, valid_row))| {
                    for c in 0..w {
                        if valid_row[c] == VALID {
                            continue;
                        }
                        if let Some(px) = sample_pixel(&grid, &pixels, origin, c, r, k) {
                            rgb_row[3 * c..3 * c + 3].copy_from_slice(&px);
                            valid_row[c] = VALID;
                        }
                    }
                });
        }
        let bad = || MosaicError::InvalidRequest("buffer size mismatch".into());
        Ok(MosaicImage {
            rgb: RgbImage::from_raw(width, height, rgb).ok_or_else(bad)?,
            valid: GrayImage::from_raw(width, height, valid).ok_or_else(bad)?,
            top_left,
            gsd_m,
        })
    }
}

/// Source pixel coordinates of output pixel centres, exact at grid nodes every
/// [`GRID_STEP_PX`] and bilinear between them.
struct SourceGrid {
    cols: usize,
    step: f64,
    /// (u, v) per node; NaN where the conversion failed.
    nodes: Vec<(f64, f64)>,
}

impl SourceGrid {
    fn new(src: &Raster, target: &Crs, top_left: Point, width: u32, height: u32, gsd: f64) -> Self {
        let step = GRID_STEP_PX;
        let cols = (width.div_ceil(step) + 1) as usize;
        let rows = (height.div_ceil(step) + 1) as usize;
        let mut nodes = Vec::with_capacity(cols * rows);
        for j in 0..rows {
            for i in 0..cols {
                let x = top_left.x + ((i as u32 * step) as f64 + 0.5) * gsd;
                let y = top_left.y - ((j as u32 * step) as f64 + 0.5) * gsd;
                let uv = target
                    .convert_to(src.crs(), x, y)
                    .ok()
                    .and_then(|(sx, sy)| src.transform().map_to_pixel(Point::new(sx, sy)))
                    .unwrap_or((f64::NAN, f64::NAN));
                nodes.push(uv);
            }
        }
        Self {
            cols,
            step: f64::from(step),
            nodes,
        }
    }

    /// `(du, dv)` when every output pixel (c, r) lies exactly on source pixel
    /// (c + du, r + dv): same CRS and GSD, on the source's pixel lattice, so
    /// that bilinear sampling would only copy pixels.
    fn integer_offset(&self) -> Option<(i64, i64)> {
        let &(u0, v0) = self.nodes.first()?;
        let (du, dv) = ((u0 - 0.5).round(), (v0 - 0.5).round());
        let exact = |got: f64, want: f64| (got - want).abs() <= ALIGNED_TOLERANCE_PX;
        let aligned = self.nodes.iter().enumerate().all(|(n, &(u, v))| {
            let (i, j) = ((n % self.cols) as f64, (n / self.cols) as f64);
            exact(u, i * self.step + 0.5 + du) && exact(v, j * self.step + 0.5 + dv)
        });
        (aligned && du.abs() < 1e15 && dv.abs() < 1e15).then_some((du as i64, dv as i64))
    }

    /// Source pixel coordinates of the centre of output pixel (c, r).
    #[cfg(test)]
    fn source_pixel(&self, c: usize, r: usize) -> Option<(f64, f64)> {
        self.source_at(c as f64, r as f64)
    }

    /// Source pixel coordinates at output position (cx, cy), in output pixels with
    /// the centre of pixel (c, r) at (c, r); slightly outside the grid it extrapolates.
    fn source_at(&self, cx: f64, cy: f64) -> Option<(f64, f64)> {
        let rows = self.nodes.len() / self.cols;
        let gi = ((cx / self.step).floor().max(0.0) as usize).min(self.cols - 2);
        let gj = ((cy / self.step).floor().max(0.0) as usize).min(rows - 2);
        let fx = cx / self.step - gi as f64;
        let fy = cy / self.step - gj as f64;
        let n = |i: usize, j: usize| self.nodes[j * self.cols + i];
        let (a, b, cc, d) = (n(gi, gj), n(gi + 1, gj), n(gi, gj + 1), n(gi + 1, gj + 1));
        let lerp = |p: f64, q: f64, t: f64| p + (q - p) * t;
        let u = lerp(lerp(a.0, b.0, fx), lerp(cc.0, d.0, fx), fy);
        let v = lerp(lerp(a.1, b.1, fx), lerp(cc.1, d.1, fx), fy);
        (u.is_finite() && v.is_finite()).then_some((u, v))
    }

    /// The source window covering every node (plus a margin), clipped to the raster;
    /// `None` when the request misses the raster.
    fn window(&self, src: &Raster) -> Option<PixelWindow> {
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(u, v) in &self.nodes {
            if u.is_finite() && v.is_finite() {
                u0 = u0.min(u);
                u1 = u1.max(u);
                v0 = v0.min(v);
                v1 = v1.max(v);
            }
        }
        if u0 > u1 {
            return None;
        }
        let c0 = (u0.floor() as i64 - WINDOW_MARGIN_PX).max(0);
        let r0 = (v0.floor() as i64 - WINDOW_MARGIN_PX).max(0);
        let c1 = (u1.ceil() as i64 + WINDOW_MARGIN_PX).min(i64::from(src.width()));
        let r1 = (v1.ceil() as i64 + WINDOW_MARGIN_PX).min(i64::from(src.height()));
        (c0 < c1 && r0 < r1).then(|| PixelWindow::new(c0, r0, (c1 - c0) as u32, (r1 - r0) as u32))
    }
}

/// The render of an output grid that lies on the source's pixel lattice
/// ([`SourceGrid::integer_offset`]): valid source pixels are copied, row by
/// row, where no earlier source filled the output — what [`sample_pixel`]
/// gives there, without its per-pixel interpolation (a prep band at the
/// source's own GSD spent a tenth of prep's CPU in it).
fn copy_aligned(
    pixels: &RgbWindow,
    win: &PixelWindow,
    (du, dv): (i64, i64),
    w: usize,
    rgb: &mut [u8],
    valid: &mut [u8],
) {
    let (ww, wh) = (
        i64::from(pixels.rgb.width()),
        i64::from(pixels.rgb.height()),
    );
    let (src_rgb, src_valid) = (pixels.rgb.as_raw(), pixels.valid.as_raw());
    rgb.par_chunks_mut(3 * w)
        .zip(valid.par_chunks_mut(w))
        .enumerate()
        .for_each(|(r, (rgb_row, valid_row))| {
            let sr = r as i64 + dv - win.row;
            if !(0..wh).contains(&sr) {
                return;
            }
            // Output columns whose source column lies inside the window.
            let first = (win.col - du).clamp(0, w as i64) as usize;
            let end = (win.col - du + ww).clamp(0, w as i64) as usize;
            for c in first..end {
                let sc = (c as i64 + du - win.col) as usize;
                let s = sr as usize * ww as usize + sc;
                if valid_row[c] != VALID && src_valid[s] == VALID {
                    rgb_row[3 * c..3 * c + 3].copy_from_slice(&src_rgb[3 * s..3 * s + 3]);
                    valid_row[c] = VALID;
                }
            }
        });
}

/// Sub-samples per axis for an output pixel of `out_gsd` over source pixels of
/// `src_gsd`: one when not downsampling, else about one per source pixel, so coarse
/// renders average the source instead of aliasing it.
fn supersampling(out_gsd: f64, src_gsd: f64) -> usize {
    let ratio = out_gsd / src_gsd;
    if ratio.is_finite() {
        (ratio.round() as usize).clamp(1, MAX_SUPERSAMPLING)
    } else {
        1
    }
}

/// The colour of output pixel (c, r): valid when the source is valid under its
/// centre; the mean of the valid bilinear sub-samples of a k×k grid over the pixel.
fn sample_pixel(
    grid: &SourceGrid,
    win: &RgbWindow,
    origin: (f64, f64),
    c: usize,
    r: usize,
    k: usize,
) -> Option<[u8; 3]> {
    let at = |cx: f64, cy: f64| {
        grid.source_at(cx, cy)
            .and_then(|(u, v)| sample_bilinear(win, u - origin.0, v - origin.1))
    };
    let centre = at(c as f64, r as f64)?;
    let mut acc = [0.0f64; 3];
    let mut n = 0usize;
    if k > 1 {
        for j in 0..k {
            for i in 0..k {
                let dx = (i as f64 + 0.5) / k as f64 - 0.5;
                let dy = (j as f64 + 0.5) / k as f64 - 0.5;
                if let Some(p) = at(c as f64 + dx, r as f64 + dy) {
                    for ch in 0..3 {
                        acc[ch] += p[ch];
                    }
                    n += 1;
                }
            }
        }
    }
    let mean = if n > 0 {
        acc.map(|a| a / n as f64)
    } else {
        centre
    };
    Some(mean.map(|a| a.round().clamp(0.0, 255.0) as u8))
}

/// Bilinear sample at continuous pixel (u, v) of the window (pixel centres at
/// i + 0.5). Valid only where the pixel under (u, v) is valid; invalid neighbours
/// are left out of the weights, so holes neither darken nor bleed into the colour.
fn sample_bilinear(win: &RgbWindow, u: f64, v: f64) -> Option<[f64; 3]> {
    let (w, h) = (i64::from(win.rgb.width()), i64::from(win.rgb.height()));
    let (pu, pv) = (u.floor() as i64, v.floor() as i64);
    let is_valid = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < w && y < h && win.valid.get_pixel(x as u32, y as u32).0[0] == VALID
    };
    if !is_valid(pu, pv) {
        return None;
    }
    let (x0, y0) = ((u - 0.5).floor() as i64, (v - 0.5).floor() as i64);
    let (fx, fy) = (u - 0.5 - x0 as f64, v - 0.5 - y0 as f64);
    let mut acc = [0.0f64; 3];
    let mut wsum = 0.0;
    for (dx, dy, wt) in [
        (0, 0, (1.0 - fx) * (1.0 - fy)),
        (1, 0, fx * (1.0 - fy)),
        (0, 1, (1.0 - fx) * fy),
        (1, 1, fx * fy),
    ] {
        let (x, y) = (x0 + dx, y0 + dy);
        if wt > 0.0 && is_valid(x, y) {
            let p = win.rgb.get_pixel(x as u32, y as u32).0;
            for k in 0..3 {
                acc[k] += wt * f64::from(p[k]);
            }
            wsum += wt;
        }
    }
    if wsum <= 0.0 {
        return Some(win.rgb.get_pixel(pu as u32, pv as u32).0.map(f64::from));
    }
    Some(acc.map(|a| a / wsum))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(w: u32, h: u32, f: impl Fn(u32, u32) -> ([u8; 3], bool)) -> RgbWindow {
        let mut rgb = RgbImage::new(w, h);
        let mut valid = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (p, ok) = f(x, y);
                rgb.put_pixel(x, y, image::Rgb(p));
                valid.put_pixel(x, y, image::Luma([if ok { VALID } else { 0 }]));
            }
        }
        RgbWindow { rgb, valid }
    }

    /// An output grid on the source's pixel lattice renders by copying, and
    /// the copy is exactly what per-pixel sampling gives — holes, window edges
    /// and pixels an earlier source filled included; a grid a tenth of a pixel
    /// off is not taken for aligned.
    #[test]
    fn aligned_renders_copy_exactly_what_sampling_gives() {
        let pixels = window(50, 40, |x, y| {
            (
                [(x * 5) as u8, (y * 6) as u8, (x * y) as u8],
                (x + 2 * y) % 7 != 0,
            )
        });
        let win = PixelWindow::new(100, 200, 50, 40);
        let (w, h) = (64usize, 48usize);
        let grid_at = |du: f64, dv: f64| {
            let step = f64::from(GRID_STEP_PX);
            let cols = w.div_ceil(GRID_STEP_PX as usize) + 1;
            let rows = h.div_ceil(GRID_STEP_PX as usize) + 1;
            let nodes = (0..rows)
                .flat_map(|j| {
                    (0..cols).map(move |i| (i as f64 * step + 0.5 + du, j as f64 * step + 0.5 + dv))
                })
                .collect();
            SourceGrid { cols, step, nodes }
        };
        assert_eq!(grid_at(0.1, 0.0).integer_offset(), None);
        // Output (0, 0) on source (93, 205): the window's corner is inside the output.
        let grid = grid_at(93.0, 205.0);
        let offset = grid.integer_offset().expect("aligned");
        assert_eq!(offset, (93, 205));
        // Pixels an earlier source filled stay as they were in both renders.
        let earlier = |c: usize, r: usize| (c + r).is_multiple_of(11);
        let mut rgb = vec![0u8; 3 * w * h];
        let mut valid = vec![0u8; w * h];
        for r in 0..h {
            for c in 0..w {
                if earlier(c, r) {
                    valid[r * w + c] = VALID;
                    rgb[3 * (r * w + c)] = 1;
                }
            }
        }
        let (mut copied_rgb, mut copied_valid) = (rgb.clone(), valid.clone());
        copy_aligned(&pixels, &win, offset, w, &mut copied_rgb, &mut copied_valid);
        let origin = (win.col as f64, win.row as f64);
        let mut copies = 0;
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                let want = if earlier(c, r) {
                    Some([1, 0, 0])
                } else {
                    sample_pixel(&grid, &pixels, origin, c, r, 1)
                };
                let got = (copied_valid[i] == VALID).then(|| {
                    [
                        copied_rgb[3 * i],
                        copied_rgb[3 * i + 1],
                        copied_rgb[3 * i + 2],
                    ]
                });
                assert_eq!(got, want, "pixel ({c}, {r})");
                copies += usize::from(got.is_some() && !earlier(c, r));
            }
        }
        assert!(copies > 1000, "{copies} pixels copied");
    }

    /// The interpolated grid against exact conversion of every pixel, for the case
    /// with the most curvature: a geographic source under a metric target.
    #[test]
    fn interpolated_source_coordinates_match_exact_conversion() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/geotiff/epsg4326.tif");
        let src = Raster::open(&path, &OpenOptions::default()).unwrap();
        let target = Crs::from_epsg(32634).unwrap();
        let (x0, y0) = target.wgs84_to_xy(LatLon::new(60.404, 22.46)).unwrap();
        let (w, h, gsd) = (400u32, 600u32, 0.1);
        let top_left = Point::new(x0 - 2.0, y0 + 2.0);
        let grid = SourceGrid::new(&src, &target, top_left, w, h, gsd);
        let mut worst = 0.0f64;
        for r in 0..h as usize {
            for c in 0..w as usize {
                let x = top_left.x + (c as f64 + 0.5) * gsd;
                let y = top_left.y - (r as f64 + 0.5) * gsd;
                let (lon, lat) = target.convert_to(src.crs(), x, y).unwrap();
                let (u, v) = src.transform().map_to_pixel(Point::new(lon, lat)).unwrap();
                let (gu, gv) = grid.source_pixel(c, r).unwrap();
                worst = worst.max((gu - u).hypot(gv - v));
            }
        }
        assert!(worst < 1e-4, "worst interpolation error {worst} source px");
    }

    #[test]
    fn bilinear_interpolates_between_pixel_centres() {
        let win = window(4, 1, |x, _| ([(x * 100) as u8, 0, 0], true));
        assert_eq!(sample_bilinear(&win, 0.5, 0.5).unwrap()[0], 0.0);
        assert_eq!(sample_bilinear(&win, 1.0, 0.5).unwrap()[0], 50.0);
        assert_eq!(sample_bilinear(&win, 2.25, 0.5).unwrap()[0], 175.0);
        assert!(sample_bilinear(&win, 4.01, 0.5).is_none());
        assert!(sample_bilinear(&win, -0.01, 0.5).is_none());
    }

    #[test]
    fn invalid_neighbours_neither_darken_nor_validate() {
        let win = window(4, 1, |x, _| ([200, 0, 0], x < 2));
        // Between the last valid pixel and an invalid one: colour of the valid one.
        assert_eq!(sample_bilinear(&win, 1.9, 0.5).unwrap()[0], 200.0);
        // Over the invalid pixel: invalid.
        assert!(sample_bilinear(&win, 2.1, 0.5).is_none());
    }
}
