//! Appearance changes of a rendered frame: the ways a drone frame can differ from
//! the satellite map of the same ground other than by where it is.
//!
//! They stand in for the domains a field meets in use and was not calibrated on:
//! another camera on another day ([`Appearance::Radiometric`]: channel gains,
//! gamma, haze, lost contrast, blur, sensor noise, JPEG) and another season
//! ([`Appearance::Season`]: vegetation and bare soil recoloured patch by patch,
//! independently). Each frame draws its own change from the evaluation's random
//! stream, so a run is reproducible by its seed. The geometry is untouched:
//! shadows keep their sun (a change of sun direction needs the scene's heights,
//! which a real orthophoto does not have).

use image::{ImageBuffer, Rgb, RgbImage};
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Patches of one season change per this many frame widths (a 5 × 5 grid of
/// independent recolourings, smoothly blended).
pub const SEASON_PATCHES_PER_SIDE: u32 = 5;

/// A frame's change of appearance, of relative strength `strength` in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Appearance {
    #[default]
    None,
    /// Another camera on another day: per-channel gain (± 35 %), gamma
    /// (× e^±0.5), haze (up to 35 % toward a pale sky colour), contrast loss (up to
    /// 40 %), Gaussian blur (σ up to 1.5 px), sensor noise (σ up to 10 levels)
    /// and JPEG at quality 30–90, each drawn per frame and scaled by `strength`
    /// (JPEG is applied whenever `strength` > 0).
    Radiometric { strength: f64 },
    /// Another season: pixels that look like vegetation and pixels that look like
    /// bare soil each get their own hue shift (± 40°), saturation (× 1 ± 50 %) and
    /// brightness (× 1 ± 30 %) per patch, scaled by `strength`.
    Season { strength: f64 },
}

impl Appearance {
    pub fn strength(&self) -> f64 {
        match *self {
            Appearance::None => 0.0,
            Appearance::Radiometric { strength } | Appearance::Season { strength } => strength,
        }
    }

    /// `Err` with what is wrong when the strength is outside [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        let s = self.strength();
        if s.is_finite() && (0.0..=1.0).contains(&s) {
            Ok(())
        } else {
            Err(format!("strength must be 0–1, got {s}"))
        }
    }

    /// Changes `rgb` in place with draws from `rng`.
    pub fn apply(&self, rgb: &mut RgbImage, rng: &mut StdRng) {
        match *self {
            Appearance::None => {}
            Appearance::Radiometric { strength } if strength > 0.0 => {
                radiometric(rgb, strength, rng)
            }
            Appearance::Season { strength } if strength > 0.0 => season(rgb, strength, rng),
            _ => {}
        }
    }
}

fn radiometric(rgb: &mut RgbImage, s: f64, rng: &mut StdRng) {
    let gains: [f64; 3] = std::array::from_fn(|_| 1.0 + rng.random_range(-0.35 * s..=0.35 * s));
    let gamma = rng.random_range(-0.5 * s..=0.5 * s).exp();
    let haze = rng.random_range(0.0..=0.35 * s);
    const HAZE_RGB: [f64; 3] = [205.0, 212.0, 222.0];
    let contrast = 1.0 - rng.random_range(0.0..=0.4 * s);
    let blur_sigma = rng.random_range(0.0..=1.5 * s) as f32;
    let noise = Normal::new(0.0, rng.random_range(0.0..=10.0 * s)).expect("a non-negative σ");
    let quality = rng.random_range(30u8..=90);
    let mean: [f64; 3] = channel_means(rgb);
    for Rgb(p) in rgb.pixels_mut() {
        for c in 0..3 {
            let v = (f64::from(p[c]) / 255.0).powf(gamma) * 255.0 * gains[c];
            let v = mean[c] + (v - mean[c]) * contrast;
            let v = v * (1.0 - haze) + HAZE_RGB[c] * haze;
            p[c] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    if blur_sigma > 0.05 {
        *rgb = image::imageops::blur(rgb, blur_sigma);
    }
    for Rgb(p) in rgb.pixels_mut() {
        for v in p.iter_mut() {
            *v = (f64::from(*v) + noise.sample(rng))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    jpeg_round_trip(rgb, quality);
}

fn channel_means(rgb: &RgbImage) -> [f64; 3] {
    let mut sum = [0.0f64; 3];
    for Rgb(p) in rgb.pixels() {
        for c in 0..3 {
            sum[c] += f64::from(p[c]);
        }
    }
    let n = (rgb.width() as f64 * rgb.height() as f64).max(1.0);
    sum.map(|v| v / n)
}

/// Encodes and decodes at `quality`; a frame the codec refuses stays as it is.
fn jpeg_round_trip(rgb: &mut RgbImage, quality: u8) {
    let mut bytes = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality);
    if rgb.write_with_encoder(enc).is_err() {
        return;
    }
    if let Ok(img) = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg) {
        *rgb = img.to_rgb8();
    }
}

/// One patch's recolouring of one cover class.
#[derive(Clone, Copy)]
struct Recolour {
    hue_deg: f64,
    saturation: f64,
    brightness: f64,
}

impl Recolour {
    fn draw(s: f64, rng: &mut StdRng) -> Recolour {
        Recolour {
            hue_deg: rng.random_range(-40.0 * s..=40.0 * s),
            saturation: 1.0 + rng.random_range(-0.5 * s..=0.5 * s),
            brightness: 1.0 + rng.random_range(-0.3 * s..=0.3 * s),
        }
    }

    fn lerp(a: Recolour, b: Recolour, t: f64) -> Recolour {
        Recolour {
            hue_deg: a.hue_deg + (b.hue_deg - a.hue_deg) * t,
            saturation: a.saturation + (b.saturation - a.saturation) * t,
            brightness: a.brightness + (b.brightness - a.brightness) * t,
        }
    }
}

/// Which cover a pixel looks like: vegetation (green dominates), bare soil
/// (warm, red over blue, not green-dominated), or neither (roofs, roads, water).
fn cover_class(p: [u8; 3]) -> Option<usize> {
    let [r, g, b] = p.map(f64::from);
    let excess_green = 2.0 * g - r - b;
    if excess_green > 12.0 && g > 30.0 {
        Some(0)
    } else if r > b + 10.0 && r >= g - 5.0 && r > 50.0 {
        Some(1)
    } else {
        None
    }
}

fn season(rgb: &mut RgbImage, s: f64, rng: &mut StdRng) {
    let n = SEASON_PATCHES_PER_SIDE as usize + 1;
    // Recolourings on a (n × n) lattice per class, bilinearly blended.
    let lattice: Vec<[Recolour; 2]> = (0..n * n)
        .map(|_| [Recolour::draw(s, rng), Recolour::draw(s, rng)])
        .collect();
    let (w, h) = rgb.dimensions();
    let cells = SEASON_PATCHES_PER_SIDE as f64;
    let out: RgbImage = ImageBuffer::from_fn(w, h, |x, y| {
        let p = rgb.get_pixel(x, y).0;
        let Some(class) = cover_class(p) else {
            return Rgb(p);
        };
        let fx = (x as f64 + 0.5) / w as f64 * cells;
        let fy = (y as f64 + 0.5) / h as f64 * cells;
        let (ix, iy) = (
            (fx.floor() as usize).min(n - 2),
            (fy.floor() as usize).min(n - 2),
        );
        let (tx, ty) = (fx - ix as f64, fy - iy as f64);
        let at = |i: usize, j: usize| lattice[j * n + i][class];
        let top = Recolour::lerp(at(ix, iy), at(ix + 1, iy), tx);
        let bottom = Recolour::lerp(at(ix, iy + 1), at(ix + 1, iy + 1), tx);
        Rgb(recolour(p, Recolour::lerp(top, bottom, ty)))
    });
    *rgb = out;
}

fn recolour(p: [u8; 3], c: Recolour) -> [u8; 3] {
    let (h, s, v) = rgb_to_hsv(p.map(|x| f64::from(x) / 255.0));
    let h = (h + c.hue_deg).rem_euclid(360.0);
    let s = (s * c.saturation).clamp(0.0, 1.0);
    let v = (v * c.brightness).clamp(0.0, 1.0);
    hsv_to_rgb(h, s, v).map(|x| (x * 255.0).round().clamp(0.0, 255.0) as u8)
}

/// Hue in degrees, saturation and value in [0, 1].
fn rgb_to_hsv([r, g, b]: [f64; 3]) -> (f64, f64, f64) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max > 0.0 { d / max } else { 0.0 };
    (h, s, max)
}

fn hsv_to_rgb(h: f64, s: f64, v: f64) -> [f64; 3] {
    let c = v * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn field_and_road() -> RgbImage {
        ImageBuffer::from_fn(64, 64, |x, _| {
            if x < 32 {
                Rgb([70, 120, 50]) // vegetation
            } else {
                Rgb([128, 128, 130]) // asphalt
            }
        })
    }

    #[test]
    fn hsv_round_trips() {
        for p in [
            [10u8, 200, 30],
            [250, 12, 90],
            [128, 128, 128],
            [0, 0, 0],
            [40, 60, 250],
        ] {
            let (h, s, v) = rgb_to_hsv(p.map(|x| f64::from(x) / 255.0));
            let q = hsv_to_rgb(h, s, v).map(|x| (x * 255.0).round() as u8);
            assert_eq!(p, q, "h {h} s {s} v {v}");
        }
    }

    #[test]
    fn a_season_recolours_vegetation_and_leaves_grey_ground_alone() {
        let mut img = field_and_road();
        let mut rng = StdRng::seed_from_u64(3);
        Appearance::Season { strength: 1.0 }.apply(&mut img, &mut rng);
        let changed_veg = (0..32)
            .filter(|&x| img.get_pixel(x, 10).0 != [70, 120, 50])
            .count();
        assert!(
            changed_veg > 28,
            "vegetation changed in {changed_veg} of 32"
        );
        assert_eq!(img.get_pixel(50, 10).0, [128, 128, 130]);
    }

    #[test]
    fn radiometric_change_is_strong_and_seeded() {
        let base = field_and_road();
        let run = |seed| {
            let mut img = base.clone();
            Appearance::Radiometric { strength: 1.0 }
                .apply(&mut img, &mut StdRng::seed_from_u64(seed));
            img
        };
        assert_eq!(run(5), run(5));
        let diff: f64 = run(5)
            .pixels()
            .zip(base.pixels())
            .map(|(a, b)| {
                (0..3)
                    .map(|c| (f64::from(a[c]) - f64::from(b[c])).abs())
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (64.0 * 64.0 * 3.0);
        assert!(diff > 3.0, "mean absolute change {diff}");
        let mut untouched = base.clone();
        Appearance::Radiometric { strength: 0.0 }
            .apply(&mut untouched, &mut StdRng::seed_from_u64(5));
        assert_eq!(untouched, base);
        assert!(Appearance::Season { strength: 1.5 }.validate().is_err());
    }
}
