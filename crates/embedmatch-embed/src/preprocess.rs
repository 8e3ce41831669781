//! Image preprocessing shared by the embedders: window boxes in pixels, bicubic
//! resampling that reproduces Pillow's `Image.resize(size, BICUBIC, box)` bit for
//! bit (OpenAI CLIP's preprocessing is torchvision on PIL images, so this is what its
//! vectors were trained and measured with), short-side resize + centre crop, and
//! mean/std normalisation into planar f32.
//!
//! Pillow resamples in two separable passes (horizontal, then vertical), each
//! rounding to 8 bits, with 22-bit fixed-point filter coefficients; the kernel
//! support widens with the downscale factor (antialiasing). The same arithmetic is
//! reproduced here, including the sub-pixel crop box (held as f32, as Pillow does), so a window at a fractional
//! pixel position is resampled exactly where it lies instead of being snapped.

use image::RgbImage;

/// Fixed-point precision of Pillow's 8-bit resampling coefficients
/// (`PRECISION_BITS = 32 - 8 - 2` in Pillow's `Resample.c`).
const PRECISION_BITS: u32 = 22;

/// Support (half-width) of the bicubic kernel in input pixels at scale 1.
const BICUBIC_SUPPORT: f64 = 2.0;

/// The `a` of the Keys cubic convolution kernel used by Pillow (and by OpenCV's
/// `INTER_CUBIC` with a different value, -0.75): -0.5.
const BICUBIC_A: f64 = -0.5;

/// How far (in pixels) a crop box may stick out of the image before it counts as
/// outside: absorbs round-off in metres → pixels conversions.
pub const BOX_TOLERANCE_PX: f64 = 1e-6;

fn bicubic(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        ((BICUBIC_A + 2.0) * x - (BICUBIC_A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * BICUBIC_A
    } else {
        0.0
    }
}

/// Per output pixel: first input index, number of taps, and the taps' fixed-point
/// weights (`ksize` slots, zero-padded).
struct Coeffs {
    ksize: usize,
    starts: Vec<usize>,
    counts: Vec<usize>,
    weights: Vec<i32>,
}

/// Pillow's `precompute_coeffs` followed by `normalize_coeffs_8bpc`.
fn precompute_coeffs(in_size: usize, in0: f64, in1: f64, out_size: usize) -> Coeffs {
    // Pillow passes the box as C `float`: round it the same way.
    let (in0, in1) = (f64::from(in0 as f32), f64::from(in1 as f32));
    let scale = (in1 - in0) / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = BICUBIC_SUPPORT * filterscale;
    let ksize = support.ceil() as usize * 2 + 1;
    let mut starts = Vec::with_capacity(out_size);
    let mut counts = Vec::with_capacity(out_size);
    let mut weights = vec![0i32; out_size * ksize];
    let mut k = vec![0f64; ksize];
    for xx in 0..out_size {
        let center = in0 + (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        // C's `(int)` truncates toward zero; negatives clamp to 0 either way.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64)
            .min(in_size as i64)
            .max(xmin as i64) as usize;
        let n = (xmax - xmin).min(ksize);
        let mut ww = 0.0;
        for (x, kx) in k.iter_mut().enumerate().take(n) {
            let w = bicubic((x as f64 + xmin as f64 - center + 0.5) * ss);
            *kx = w;
            ww += w;
        }
        for (x, &kx) in k.iter().enumerate().take(n) {
            let w = if ww != 0.0 { kx / ww } else { kx };
            let fixed = w * f64::from(1u32 << PRECISION_BITS);
            weights[xx * ksize + x] = if w < 0.0 {
                (fixed - 0.5) as i32
            } else {
                (fixed + 0.5) as i32
            };
        }
        starts.push(xmin);
        counts.push(n);
    }
    Coeffs {
        ksize,
        starts,
        counts,
        weights,
    }
}

#[inline]
fn clip8(acc: i32) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

const ROUND_HALF: i32 = 1 << (PRECISION_BITS - 1);

/// Resample the region `crop = [x0, y0, x1, y1]` (pixels, fractional allowed, the
/// image spanning `[0, width] × [0, height]`) of `src` to `out_w × out_h`, exactly as
/// Pillow's `src.resize((out_w, out_h), Image.BICUBIC, box=crop)`.
pub fn resize_bicubic_box(src: &RgbImage, crop: [f64; 4], out_w: u32, out_h: u32) -> RgbImage {
    let (w, h) = (src.width() as usize, src.height() as usize);
    let (ow, oh) = (out_w as usize, out_h as usize);
    if ow == 0 || oh == 0 {
        return RgbImage::new(out_w, out_h);
    }
    let [x0, y0, x1, y1] = crop;
    let need_h = ow != w || x0 != 0.0 || x1 != w as f64;
    let need_v = oh != h || y0 != 0.0 || y1 != h as f64;
    if !need_h && !need_v {
        return src.clone();
    }
    let ch = precompute_coeffs(w, x0, x1, ow);
    let cv = precompute_coeffs(h, y0, y1, oh);
    let pixels = src.as_raw();

    // Horizontal pass over the rows the vertical pass will read.
    let (row_first, rows, horiz): (usize, usize, Vec<u8>) = if need_h {
        let first = cv.starts[0];
        let last = cv.starts[oh - 1] + cv.counts[oh - 1];
        let rows = last - first;
        let mut out = vec![0u8; rows * ow * 3];
        for r in 0..rows {
            let src_row = &pixels[(first + r) * w * 3..(first + r + 1) * w * 3];
            let dst_row = &mut out[r * ow * 3..(r + 1) * ow * 3];
            for xx in 0..ow {
                let k = &ch.weights[xx * ch.ksize..xx * ch.ksize + ch.counts[xx]];
                let base = ch.starts[xx] * 3;
                let mut acc = [ROUND_HALF; 3];
                for (x, &kw) in k.iter().enumerate() {
                    let p = &src_row[base + x * 3..base + x * 3 + 3];
                    acc[0] += i32::from(p[0]) * kw;
                    acc[1] += i32::from(p[1]) * kw;
                    acc[2] += i32::from(p[2]) * kw;
                }
                dst_row[xx * 3] = clip8(acc[0]);
                dst_row[xx * 3 + 1] = clip8(acc[1]);
                dst_row[xx * 3 + 2] = clip8(acc[2]);
            }
        }
        (first, rows, out)
    } else {
        (0, h, pixels.clone())
    };
    let row_w = if need_h { ow } else { w };
    if !need_v {
        return RgbImage::from_raw(row_w as u32, rows as u32, horiz)
            .unwrap_or_else(|| RgbImage::new(out_w, out_h));
    }

    // Vertical pass.
    let mut out = vec![0u8; oh * row_w * 3];
    for yy in 0..oh {
        let k = &cv.weights[yy * cv.ksize..yy * cv.ksize + cv.counts[yy]];
        let start = cv.starts[yy] - row_first;
        let dst_row = &mut out[yy * row_w * 3..(yy + 1) * row_w * 3];
        for (i, d) in dst_row.iter_mut().enumerate() {
            let mut acc = ROUND_HALF;
            for (y, &kw) in k.iter().enumerate() {
                acc += i32::from(horiz[(start + y) * row_w * 3 + i]) * kw;
            }
            *d = clip8(acc);
        }
    }
    // The buffer has exactly oh × row_w × 3 bytes, so from_raw cannot fail.
    RgbImage::from_raw(row_w as u32, oh as u32, out).unwrap_or_else(|| RgbImage::new(out_w, out_h))
}

/// torchvision's `Resize(size)` (short side to `size`, long side
/// `floor(size · long / short)`) then `CenterCrop(size)` (offsets
/// `round((dim − size) / 2)`, Python's round-half-to-even), as OpenAI CLIP does. An
/// image already `size × size` comes back unchanged.
pub fn resize_short_side_center_crop(src: &RgbImage, size: u32) -> RgbImage {
    let (w, h) = (src.width(), src.height());
    if w == size && h == size {
        return src.clone();
    }
    let (rw, rh) = if w <= h {
        (
            size,
            (u64::from(size) * u64::from(h) / u64::from(w).max(1)) as u32,
        )
    } else {
        (
            (u64::from(size) * u64::from(w) / u64::from(h).max(1)) as u32,
            size,
        )
    };
    let resized = resize_bicubic_box(src, [0.0, 0.0, w as f64, h as f64], rw, rh);
    let left = round_half_even(f64::from(rw.saturating_sub(size)) / 2.0);
    let top = round_half_even(f64::from(rh.saturating_sub(size)) / 2.0);
    image::imageops::crop_imm(&resized, left, top, size, size).to_image()
}

fn round_half_even(x: f64) -> u32 {
    let r = x.round();
    let r = if (x - x.trunc()).abs() == 0.5 && r % 2.0 != 0.0 {
        r - x.signum()
    } else {
        r
    };
    r.max(0.0) as u32
}

/// Planar (CHW) f32 of an RGB image, `(v / 255 − mean[c]) / std[c]`, written into
/// `out` (exactly `3 × width × height` values) so that a batch is filled in place.
pub fn normalize_to(img: &RgbImage, mean: [f32; 3], std: [f32; 3], out: &mut [f32]) {
    let plane = (img.width() * img.height()) as usize;
    assert_eq!(
        out.len(),
        3 * plane,
        "normalize_to: output is not 3 planes of the image"
    );
    // Same arithmetic as torchvision's ToTensor + Normalize: v/255 first, then
    // (x - mean) / std, so that results agree to the last bit.
    let (r, rest) = out.split_at_mut(plane);
    let (g, b) = rest.split_at_mut(plane);
    for (i, p) in img.pixels().enumerate() {
        r[i] = (f32::from(p.0[0]) / 255.0 - mean[0]) / std[0];
        g[i] = (f32::from(p.0[1]) / 255.0 - mean[1]) / std[1];
        b[i] = (f32::from(p.0[2]) / 255.0 - mean[2]) / std[2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 7 + y) as u8, (y * 5) as u8, 200])
        })
    }

    #[test]
    fn identity_resize_returns_input() {
        let img = ramp(17, 9);
        assert_eq!(resize_bicubic_box(&img, [0.0, 0.0, 17.0, 9.0], 17, 9), img);
        assert_eq!(
            resize_short_side_center_crop(&ramp(224, 224), 224),
            ramp(224, 224)
        );
    }

    #[test]
    fn constant_image_stays_constant_under_any_box() {
        let img = RgbImage::from_pixel(40, 30, image::Rgb([10, 128, 250]));
        for crop in [
            [0.0, 0.0, 40.0, 30.0],
            [3.25, 1.5, 20.75, 19.0],
            [0.0, 0.0, 5.0, 5.0],
        ] {
            let out = resize_bicubic_box(&img, crop, 23, 11);
            assert!(out.pixels().all(|p| p.0 == [10, 128, 250]), "{crop:?}");
        }
    }

    #[test]
    fn half_pixel_shift_of_integer_box_equals_plain_crop_when_scale_is_one() {
        // With scale 1 and an integer box, the kernel samples at pixel centres with
        // weight 1 on the centre tap: a plain crop.
        let img = ramp(30, 20);
        let out = resize_bicubic_box(&img, [4.0, 3.0, 14.0, 13.0], 10, 10);
        let crop = image::imageops::crop_imm(&img, 4, 3, 10, 10).to_image();
        assert_eq!(out, crop);
    }

    #[test]
    fn center_crop_uses_round_half_even_offsets() {
        assert_eq!(round_half_even(0.5), 0);
        assert_eq!(round_half_even(1.5), 2);
        assert_eq!(round_half_even(2.5), 2);
        assert_eq!(round_half_even(3.0), 3);
        let out = resize_short_side_center_crop(&ramp(300, 200), 100);
        assert_eq!(out.dimensions(), (100, 100));
    }

    #[test]
    fn normalize_is_planar_and_uses_mean_std() {
        let img = RgbImage::from_fn(2, 1, |x, _| image::Rgb([255 * x as u8, 0, 51]));
        let mut out = vec![9.0; 6];
        normalize_to(&img, [0.5, 0.0, 0.0], [0.5, 1.0, 0.1], &mut out);
        let want = [-1.0, 1.0, 0.0, 0.0, 2.0, 2.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{out:?}");
        }
    }
}
