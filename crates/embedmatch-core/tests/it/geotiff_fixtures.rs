//! The committed GeoTIFF fixtures (`tools/make_geotiff_fixtures.sh`, written with
//! GDAL from one source picture) and what every test of them knows about it.

use embedmatch_core::geo::{OpenOptions, Raster};
use std::path::PathBuf;

/// The black rectangle of the source picture (cols, rows), masked by
/// nodata, alpha or a mask in the layouts that have one.
pub const HOLE_COLS: std::ops::Range<u32> = 5..15;
pub const HOLE_ROWS: std::ops::Range<u32> = 5..10;
/// Our JPEG decoding against libjpeg's (GDAL's) decoding of the same file.
pub const JPEG_VS_GDAL_MEAN_TOL: f64 = 1.0;
pub const JPEG_VS_GDAL_MAX_TOL: u8 = 12;

pub fn fixture(name: &str) -> PathBuf {
    crate::inputs::fixture("geotiff").join(name)
}

/// The picture every fixture was written from.
pub fn source() -> image::RgbImage {
    image::open(fixture("source.png")).unwrap().to_rgb8()
}

pub fn open(name: &str) -> Raster {
    Raster::open(fixture(name), &OpenOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

pub fn in_hole(x: u32, y: u32) -> bool {
    HOLE_COLS.contains(&x) && HOLE_ROWS.contains(&y)
}
