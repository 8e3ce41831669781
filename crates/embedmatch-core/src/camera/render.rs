//! What a camera at a pose sees of a north-up map raster: for every frame pixel,
//! the ray is traced to the ground plane and the raster is sampled there.

use super::model::Camera;
use super::raster::{resample_supersampled, sample_bilinear, MapRaster};
use super::CameraError;
use image::{GrayImage, RgbImage};

/// Largest frame rendered, pixels (a guard against absurd intrinsics).
pub const MAX_FRAME_PIXELS: u64 = 1 << 28;

/// Largest automatic supersampling factor per axis.
pub const MAX_AUTO_SUPERSAMPLE: u32 = 4;

/// How finely each output pixel is sampled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Supersample {
    /// The ratio of output to input pixel size at the image centre, rounded, up to
    /// [`MAX_AUTO_SUPERSAMPLE`] per axis: an output pixel that covers several input
    /// pixels averages them instead of aliasing.
    #[default]
    Auto,
    /// Exactly `n × n` samples per output pixel (`n ≥ 1`).
    Fixed(u32),
}

impl Supersample {
    pub(crate) fn factor(self, output_px_over_input_px: f64) -> Result<u32, CameraError> {
        match self {
            Supersample::Fixed(0) => Err(CameraError::InvalidSupersample),
            Supersample::Fixed(n) => Ok(n),
            Supersample::Auto => {
                let r = output_px_over_input_px;
                Ok(if r.is_finite() && r > 1.0 {
                    (r.round() as u32).clamp(1, MAX_AUTO_SUPERSAMPLE)
                } else {
                    1
                })
            }
        }
    }
}

/// A rendered camera frame: RGB and where it shows the raster (255) or nothing (0,
/// black pixels outside the raster).
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    pub rgb: RgbImage,
    pub valid: GrayImage,
}

impl RenderedFrame {
    /// Share of pixels that show the raster.
    pub fn valid_fraction(&self) -> f64 {
        let n = self.valid.as_raw().iter().filter(|&&v| v != 0).count();
        n as f64 / self.valid.as_raw().len().max(1) as f64
    }
}

/// Renders the frame `camera` would capture over the map `source`.
pub fn render_frame(
    source: &MapRaster,
    camera: &Camera,
    supersample: Supersample,
) -> Result<RenderedFrame, CameraError> {
    let intr = *camera.intrinsics();
    let pixels = u64::from(intr.width) * u64::from(intr.height);
    if pixels > MAX_FRAME_PIXELS {
        return Err(CameraError::OutputTooLarge {
            width: f64::from(intr.width),
            height: f64::from(intr.height),
            max_pixels: MAX_FRAME_PIXELS,
        });
    }
    let ss = supersample.factor(camera.gsd_at_principal_point_m() / source.gsd_m)?;
    let (w, h) = (intr.width as usize, intr.height as usize);
    let to_ground = camera.normalised_to_ground_offset();
    let pos = camera.pose().position;
    // Camera position in source pixel units, so ground offsets add directly.
    let origin_px = source.map_to_pixel(pos);
    let inv_gsd = 1.0 / source.gsd_m;
    let (rgb, valid) = resample_supersampled(w, h, ss, |x, y| {
        let g = to_ground.apply(intr.pixel_to_normalised([x, y]))?;
        let spx = [origin_px[0] + g[0] * inv_gsd, origin_px[1] - g[1] * inv_gsd];
        sample_bilinear(&source.rgb, None, spx)
    });
    let rgb = RgbImage::from_raw(intr.width, intr.height, rgb).ok_or(CameraError::EmptyImage {
        width: intr.width,
        height: intr.height,
    })?;
    let valid =
        GrayImage::from_raw(intr.width, intr.height, valid).ok_or(CameraError::EmptyImage {
            width: intr.width,
            height: intr.height,
        })?;
    Ok(RenderedFrame { rgb, valid })
}
