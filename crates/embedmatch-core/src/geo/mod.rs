//! Georeferenced rasters in and out, and coordinate systems.
//!
//! - [`raster`]: GeoTIFF (classic/BigTIFF, strips/tiles, chunky/planar, 8/16-bit,
//!   DEFLATE/LZW/JPEG/ZSTD/PackBits/LZMA/WEBP, YCbCr JPEG, alpha, nodata, GDAL's
//!   internal and external masks) and PNG/JPEG/TIFF with a world file,
//!   read window by window through a bounded cache of decoded chunks.
//! - [`crs`]: EPSG systems and conversion to and from WGS84.
//! - [`mosaic`]: one or more rasters rendered into any extent of a metric CRS at a
//!   chosen ground sample distance, with a validity mask.
//! - [`writer`]: tiled, DEFLATE-compressed RGB GeoTIFF written band by band, so
//!   memory is bounded by the raster's width, not its area.

mod cache;
mod chunk;
mod codec;
pub mod crs;
mod error;
mod geotiff;
pub mod mosaic;
pub mod raster;
mod tiff_file;
mod tiff_pixels;
pub mod transform;
pub mod world_file;
pub mod writer;

pub use crs::{utm_zone_for, Crs, CrsError, LatLon};
pub use error::RasterError;
pub use mosaic::{Mosaic, MosaicError, MosaicImage, SourceFootprint};
pub use raster::{OpenOptions, PixelWindow, Raster, RgbWindow};
pub use transform::GeoTransform;
pub use writer::{write_rgb_geotiff, GeoRef, GeoTiffWriteError};
