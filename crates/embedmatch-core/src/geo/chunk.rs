//! A decoded chunk: 8-bit RGB plus a validity mask, the unit the cache holds.

/// Pixels of one strip or tile (or of a whole small image), converted to 8-bit RGB.
#[derive(Clone, Debug)]
pub(crate) struct RgbChunk {
    pub width: usize,
    pub height: usize,
    /// `3 * width * height` bytes, row-major.
    pub rgb: Vec<u8>,
    /// `width * height` bytes: 1 where the pixel is data, 0 where it is nodata or
    /// transparent.
    pub valid: Vec<u8>,
}

impl RgbChunk {
    pub fn byte_size(&self) -> usize {
        self.rgb.len() + self.valid.len()
    }
}
