//! The raster an embedder reads and the windows it embeds.

/// A north-up RGB raster at a known ground sample distance, with an optional
/// validity mask (pixels outside the imaged area of a rectified frame, nodata).
#[derive(Clone, Debug)]
pub struct NorthUpImage {
    pub rgb: image::RgbImage,
    /// Metres per pixel, the same along x and y.
    pub gsd_m: f64,
    /// Non-zero where the pixel is imaged; `None` when every pixel is.
    pub valid: Option<image::GrayImage>,
}

/// Square windows on a [`NorthUpImage`], in metres from its top-left corner
/// (x right = east, y down = south).
#[derive(Clone, Debug, PartialEq)]
pub struct WindowSpec {
    pub side_m: f64,
    pub centres_m: Vec<[f64; 2]>,
}
