//! Rectification: a camera frame warped to a north-up, nadir view of the ground at
//! a chosen ground sample distance, so that its windows are W×W metres like the
//! field's.
//!
//! The output grid is aligned to the camera's nadir point (the ground straight below
//! the camera, i.e. the pose position): that point lies on a pixel corner, and
//! window grids built by [`Rectified::windows`] are laid at whole multiples of the
//! stride from it. Offsets of windows from the nadir point are what MEA compares
//! against the field around a candidate camera position.

use super::model::Camera;
use super::raster::{resample_supersampled, sample_bilinear};
use super::render::Supersample;
use super::CameraError;
use crate::geom::Point;
use crate::geom::{NorthUpImage, WindowSpec};
use image::{GrayImage, RgbImage};

/// Default cap on the rectified image size (pixels), so a grazing view or a tiny
/// GSD cannot ask for gigabytes.
pub const DEFAULT_MAX_RECTIFIED_PIXELS: u64 = 64 << 20;

/// Options of [`rectify`].
#[derive(Clone, Copy, Debug)]
pub struct RectifyOptions {
    /// Output metres per pixel.
    pub gsd_m: f64,
    pub supersample: Supersample,
    /// Refuse outputs larger than this many pixels.
    pub max_pixels: u64,
    /// `None`: the output covers the frame's whole footprint (bounding box).
    /// `Some([w, h])`: exactly `w × h` pixels with the nadir point at the centre
    /// (`[w/2, h/2]`), whatever part of it the frame covers.
    pub size_px: Option<[u32; 2]>,
}

impl RectifyOptions {
    pub fn at_gsd(gsd_m: f64) -> Self {
        Self {
            gsd_m,
            supersample: Supersample::Auto,
            max_pixels: DEFAULT_MAX_RECTIFIED_PIXELS,
            size_px: None,
        }
    }

    /// A `width × height` output centred on the nadir point.
    pub fn centred(gsd_m: f64, width: u32, height: u32) -> Self {
        Self {
            size_px: Some([width, height]),
            ..Self::at_gsd(gsd_m)
        }
    }
}

/// A frame rectified to north-up nadir.
#[derive(Clone, Debug)]
pub struct Rectified {
    /// The warped frame; `valid` is always `Some` (255 where the frame was imaged).
    pub image: NorthUpImage,
    /// Continuous pixel coordinates (edges at integers, x right = east, y down =
    /// south) of the nadir point, the ground below the camera.
    pub nadir_px: [f64; 2],
    /// Continuous pixel coordinates where the optical axis meets the ground.
    pub principal_px: [f64; 2],
    /// Map position of the nadir point (the pose position the frame was rectified
    /// with).
    pub camera_xy: Point,
}

/// Windows laid on a rectified frame, and where each lies relative to the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameWindows {
    /// Centres in metres from the image's top-left corner (x east, y south).
    pub spec: WindowSpec,
    /// Centres as map offsets from the nadir point (metres east, metres north).
    pub offsets_m: Vec<Point>,
}

impl Rectified {
    pub fn gsd_m(&self) -> f64 {
        self.image.gsd_m
    }

    /// Map point at continuous pixel coordinates of the rectified image.
    pub fn pixel_to_map(&self, px: [f64; 2]) -> Point {
        let g = self.image.gsd_m;
        self.camera_xy
            + Point::new(
                (px[0] - self.nadir_px[0]) * g,
                (self.nadir_px[1] - px[1]) * g,
            )
    }

    /// Continuous pixel coordinates of a map point.
    pub fn map_to_pixel(&self, p: Point) -> [f64; 2] {
        let g = self.image.gsd_m;
        let o = p - self.camera_xy;
        [self.nadir_px[0] + o.x / g, self.nadir_px[1] - o.y / g]
    }

    /// Share of output pixels that were imaged.
    pub fn valid_fraction(&self) -> f64 {
        match &self.image.valid {
            Some(m) => {
                m.as_raw().iter().filter(|&&v| v != 0).count() as f64
                    / m.as_raw().len().max(1) as f64
            }
            None => 1.0,
        }
    }

    /// Square windows of `side_m` metres on a north-up lattice of step `stride_m`
    /// anchored at the nadir point, keeping those whose imaged share is at least
    /// `min_valid_fraction` (1.0: entirely imaged).
    pub fn windows(
        &self,
        side_m: f64,
        stride_m: f64,
        min_valid_fraction: f64,
    ) -> Result<FrameWindows, CameraError> {
        for (name, v) in [("window side", side_m), ("window stride", stride_m)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(CameraError::InvalidWindows(format!(
                    "{name} must be positive, got {v}"
                )));
            }
        }
        if !(0.0..=1.0).contains(&min_valid_fraction) {
            return Err(CameraError::InvalidWindows(format!(
                "minimum valid fraction must be in [0, 1], got {min_valid_fraction}"
            )));
        }
        let g = self.image.gsd_m;
        let (w, h) = (
            self.image.rgb.width() as usize,
            self.image.rgb.height() as usize,
        );
        let integral = ValidIntegral::new(self.image.valid.as_ref(), w, h);
        let half_px = side_m / g / 2.0;
        let step_px = stride_m / g;
        let range = |nadir: f64, len: usize| {
            let lo = ((half_px - nadir) / step_px).ceil() as i64;
            let hi = ((len as f64 - half_px - nadir) / step_px).floor() as i64;
            lo..=hi
        };
        let mut spec = WindowSpec {
            side_m,
            centres_m: Vec::new(),
        };
        let mut offsets_m = Vec::new();
        for j in range(self.nadir_px[1], h) {
            for i in range(self.nadir_px[0], w) {
                let cx = self.nadir_px[0] + i as f64 * step_px;
                let cy = self.nadir_px[1] + j as f64 * step_px;
                let (x0, x1) = pixel_span(cx, half_px, w);
                let (y0, y1) = pixel_span(cy, half_px, h);
                let area = (x1 - x0) * (y1 - y0);
                if area == 0 {
                    continue;
                }
                let share = integral.sum(x0, y0, x1, y1) as f64 / area as f64;
                if share + 1e-12 >= min_valid_fraction {
                    spec.centres_m.push([cx * g, cy * g]);
                    offsets_m.push(Point::new(i as f64 * stride_m, -(j as f64) * stride_m));
                }
            }
        }
        Ok(FrameWindows { spec, offsets_m })
    }
}

/// Pixel index range `[lo, hi)` a window of half-size `half` centred at `c` covers
/// (pixels whose centres lie inside it).
fn pixel_span(c: f64, half: f64, len: usize) -> (usize, usize) {
    let lo = (c - half).round().max(0.0) as usize;
    let hi = ((c + half).round().max(0.0) as usize).min(len);
    (lo.min(hi), hi)
}

/// Summed-area table of the validity mask.
struct ValidIntegral {
    w: usize,
    sums: Vec<u32>,
}

impl ValidIntegral {
    fn new(mask: Option<&GrayImage>, w: usize, h: usize) -> Self {
        let mut sums = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                let v = mask.is_none_or(|m| m.as_raw()[y * w + x] != 0);
                row += u32::from(v);
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + row;
            }
        }
        Self { w, sums }
    }

    fn sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u32 {
        let s = |x: usize, y: usize| self.sums[y * (self.w + 1) + x];
        s(x1, y1) + s(x0, y0) - s(x0, y1) - s(x1, y0)
    }
}

/// Warps `frame` (taken by `camera`; `frame_valid` marks pixels that hold image
/// data, all when `None`) to a north-up nadir image covering its footprint.
pub fn rectify(
    frame: &RgbImage,
    frame_valid: Option<&GrayImage>,
    camera: &Camera,
    options: &RectifyOptions,
) -> Result<Rectified, CameraError> {
    let intr = *camera.intrinsics();
    if frame.width() != intr.width || frame.height() != intr.height {
        return Err(CameraError::FrameSizeMismatch {
            frame_width: frame.width(),
            frame_height: frame.height(),
            width: intr.width,
            height: intr.height,
        });
    }
    if let Some(m) = frame_valid {
        if m.dimensions() != frame.dimensions() {
            return Err(CameraError::FrameSizeMismatch {
                frame_width: m.width(),
                frame_height: m.height(),
                width: intr.width,
                height: intr.height,
            });
        }
    }
    let g = options.gsd_m;
    if !g.is_finite() || g <= 0.0 {
        return Err(CameraError::InvalidGsd(g));
    }
    let ss = options
        .supersample
        .factor(g / camera.gsd_at_principal_point_m())?;

    // Output grid: the footprint's bounding box, snapped to whole pixels from the
    // nadir point, or a fixed size centred on it.
    let pos = camera.pose().position;
    let (col0, row0, wf, hf) = match options.size_px {
        Some([w, h]) => {
            if w == 0 || h == 0 {
                return Err(CameraError::EmptyImage {
                    width: w,
                    height: h,
                });
            }
            (
                -f64::from(w) / 2.0,
                -f64::from(h) / 2.0,
                f64::from(w),
                f64::from(h),
            )
        }
        None => {
            let fp: Vec<Point> = camera.footprint().into_iter().map(|p| p - pos).collect();
            let min_x = fp.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
            let max_x = fp.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
            let min_y = fp.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
            let max_y = fp.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
            let col0 = (min_x / g).floor();
            let row0 = (-max_y / g).floor();
            (
                col0,
                row0,
                (max_x / g).ceil() - col0,
                (-min_y / g).ceil() - row0,
            )
        }
    };
    if !(wf.is_finite() && hf.is_finite()) || wf < 1.0 || hf < 1.0 {
        return Err(CameraError::OutputEmpty {
            width: wf,
            height: hf,
        });
    }
    if wf * hf > options.max_pixels as f64 {
        return Err(CameraError::OutputTooLarge {
            width: wf,
            height: hf,
            max_pixels: options.max_pixels,
        });
    }
    let (w, h) = (wf as usize, hf as usize);
    let nadir_px = [-col0, -row0];
    let to_image = camera.ground_offset_to_normalised();

    let (rgb, valid) = resample_supersampled(w, h, ss, |x, y| {
        let (ox, oy) = ((col0 + x) * g, -(row0 + y) * g);
        to_image
            .apply([ox, oy])
            .map(|n| intr.normalised_to_pixel(n))
            .and_then(|px| sample_bilinear(frame, frame_valid, px))
    });
    let (wu, hu) = (w as u32, h as u32);
    let empty = CameraError::EmptyImage {
        width: wu,
        height: hu,
    };
    let rgb = RgbImage::from_raw(wu, hu, rgb).ok_or(empty.clone())?;
    let valid = GrayImage::from_raw(wu, hu, valid).ok_or(empty)?;
    let pg = camera.principal_ground_point() - pos;
    Ok(Rectified {
        image: NorthUpImage {
            rgb,
            gsd_m: g,
            valid: Some(valid),
        },
        nadir_px,
        principal_px: [nadir_px[0] + pg.x / g, nadir_px[1] - pg.y / g],
        camera_xy: pos,
    })
}
