//! A north-up map raster with a metric geotransform, and the bilinear sampler the
//! warps share.

use super::CameraError;
use crate::geom::{Extent, Point};
use image::RgbImage;

/// A north-up RGB raster in the map CRS: pixel (col, row) covers the square whose
/// top-left corner is `(top_left.x + col·gsd, top_left.y − row·gsd)`.
#[derive(Clone, Debug)]
pub struct MapRaster {
    pub rgb: RgbImage,
    /// Map coordinates of the top-left corner of pixel (0, 0).
    pub top_left: Point,
    /// Metres per pixel, along x and y.
    pub gsd_m: f64,
}

impl MapRaster {
    pub fn new(rgb: RgbImage, top_left: Point, gsd_m: f64) -> Result<Self, CameraError> {
        if !top_left.is_finite() {
            return Err(CameraError::NotFinite("raster origin"));
        }
        if !gsd_m.is_finite() || gsd_m <= 0.0 {
            return Err(CameraError::InvalidGsd(gsd_m));
        }
        if rgb.width() == 0 || rgb.height() == 0 {
            return Err(CameraError::EmptyImage {
                width: rgb.width(),
                height: rgb.height(),
            });
        }
        Ok(Self {
            rgb,
            top_left,
            gsd_m,
        })
    }

    pub fn extent(&self) -> Extent {
        Extent {
            min_x: self.top_left.x,
            max_x: self.top_left.x + f64::from(self.rgb.width()) * self.gsd_m,
            min_y: self.top_left.y - f64::from(self.rgb.height()) * self.gsd_m,
            max_y: self.top_left.y,
        }
    }

    /// Continuous pixel coordinates (edges at integers) of a map point.
    pub fn map_to_pixel(&self, p: Point) -> [f64; 2] {
        [
            (p.x - self.top_left.x) / self.gsd_m,
            (self.top_left.y - p.y) / self.gsd_m,
        ]
    }

    /// Map point at continuous pixel coordinates.
    pub fn pixel_to_map(&self, px: [f64; 2]) -> Point {
        Point::new(
            self.top_left.x + px[0] * self.gsd_m,
            self.top_left.y - px[1] * self.gsd_m,
        )
    }
}

/// A `w × h` RGB image and its validity mask (255 = valid), each pixel the mean of
/// `ss × ss` sub-pixel samples of `sample(x, y)` at continuous output coordinates
/// (edges at integers). A pixel is valid only when every sub-sample is: a pixel
/// that straddles the edge of the imaged area is dropped, never half-dark.
/// Rendering and rectification are both this loop with a different mapping.
pub(crate) fn resample_supersampled<F>(w: usize, h: usize, ss: u32, sample: F) -> (Vec<u8>, Vec<u8>)
where
    F: Fn(f64, f64) -> Option<[f32; 3]> + Sync,
{
    use rayon::prelude::*;
    let mut rgb = vec![0u8; w * h * 3];
    let mut valid = vec![0u8; w * h];
    let sub = |i: u32| (f64::from(i) + 0.5) / f64::from(ss);
    rgb.par_chunks_mut(w * 3)
        .zip(valid.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (rgb_row, valid_row))| {
            'pixel: for col in 0..w {
                let mut acc = [0.0f32; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let Some(v) = sample(col as f64 + sub(sx), row as f64 + sub(sy)) else {
                            continue 'pixel;
                        };
                        for c in 0..3 {
                            acc[c] += v[c];
                        }
                    }
                }
                let k = 1.0 / (ss * ss) as f32;
                for c in 0..3 {
                    rgb_row[col * 3 + c] = (acc[c] * k).round().clamp(0.0, 255.0) as u8;
                }
                valid_row[col] = 255;
            }
        });
    (rgb, valid)
}

/// Bilinear sample of `img` at continuous pixel coordinates `px` (edges at integers),
/// or `None` outside the image's pixel centres widened by half a pixel (the border
/// half-pixel is clamped). With a mask, a sample touching an invalid pixel is `None`.
pub(crate) fn sample_bilinear(
    img: &RgbImage,
    mask: Option<&image::GrayImage>,
    px: [f64; 2],
) -> Option<[f32; 3]> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let x = px[0] - 0.5;
    let y = px[1] - 0.5;
    if !(x >= -0.5 && y >= -0.5 && x <= w as f64 - 0.5 && y <= h as f64 - 0.5) {
        return None;
    }
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let x0 = (x.floor() as usize).min(w.saturating_sub(2));
    let y0 = (y.floor() as usize).min(h.saturating_sub(2));
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let fx = (x - x0 as f64) as f32;
    let fy = (y - y0 as f64) as f32;
    let raw = img.as_raw();
    let at = |xx: usize, yy: usize| (yy * w + xx) * 3;
    if let Some(m) = mask {
        let mr = m.as_raw();
        let touches = |xx: usize, yy: usize, wt: f32| wt > 0.0 && mr[yy * w + xx] == 0;
        if touches(x0, y0, (1.0 - fx) * (1.0 - fy))
            || touches(x1, y0, fx * (1.0 - fy))
            || touches(x0, y1, (1.0 - fx) * fy)
            || touches(x1, y1, fx * fy)
        {
            return None;
        }
    }
    let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
    let mut out = [0.0f32; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        let top = f32::from(raw[a + ch]) * (1.0 - fx) + f32::from(raw[b + ch]) * fx;
        let bot = f32::from(raw[c + ch]) * (1.0 - fx) + f32::from(raw[d + ch]) * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_sample_exactly_and_midpoints_average() {
        let img = RgbImage::from_fn(3, 2, |x, y| {
            image::Rgb([(x * 100) as u8, (y * 50) as u8, 7])
        });
        assert_eq!(
            sample_bilinear(&img, None, [1.5, 0.5]),
            Some([100.0, 0.0, 7.0])
        );
        assert_eq!(
            sample_bilinear(&img, None, [2.0, 1.0]),
            Some([150.0, 25.0, 7.0])
        );
        assert_eq!(
            sample_bilinear(&img, None, [3.0, 2.0]),
            Some([200.0, 50.0, 7.0])
        );
        assert_eq!(sample_bilinear(&img, None, [3.01, 1.0]), None);
        assert_eq!(sample_bilinear(&img, None, [-0.01, 1.0]), None);
    }

    #[test]
    fn masked_neighbours_invalidate_a_sample() {
        let img = RgbImage::new(4, 4);
        let mut mask = image::GrayImage::from_pixel(4, 4, image::Luma([255]));
        mask.put_pixel(2, 2, image::Luma([0]));
        assert!(sample_bilinear(&img, Some(&mask), [2.2, 2.2]).is_none());
        assert!(sample_bilinear(&img, Some(&mask), [1.5, 1.5]).is_some());
    }

    #[test]
    fn map_pixel_round_trip() {
        let r = MapRaster::new(
            RgbImage::new(10, 20),
            Point::new(430_000.0, 5_550_000.0),
            0.25,
        )
        .unwrap();
        let p = r.pixel_to_map([3.25, 7.5]);
        assert_eq!(r.map_to_pixel(p), [3.25, 7.5]);
        let e = r.extent();
        assert_eq!((e.width(), e.height()), (2.5, 5.0));
        assert!(MapRaster::new(RgbImage::new(1, 1), Point::new(0.0, 0.0), 0.0).is_err());
    }
}
