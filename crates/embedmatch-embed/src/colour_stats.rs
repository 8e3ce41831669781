//! A cheap deterministic embedder for testing prep: colour and gradient statistics.
//!
//! Not a model and not for alignment quality: it lets the prep command and its
//! tests run end to end in milliseconds without weights. On the command line it is
//! the hidden `--embedder test-colour`.

use crate::{EmbedError, EmbedResult, Embedder, EmbedderIdentity, NorthUpImage, WindowSpec};
use rayon::prelude::*;

/// Name in identities and on the command line.
pub const TEST_COLOUR_NAME: &str = "test-colour";
/// Sub-squares per window side; each contributes its own statistics.
const GRID: usize = 2;
/// Statistics per sub-square: mean R, G, B and mean |∂/∂x|, |∂/∂y| of luminance.
const STATS: usize = 5;
/// Vector length.
pub const TEST_COLOUR_DIMS: usize = GRID * GRID * STATS;
/// Version of the recipe below; part of the identity.
const RECIPE: &str =
    "v1; 2x2 sub-squares; valid-weighted mean rgb/255-0.5 and mean |grad luma|/255; l2";
/// Added to every component so that an all-grey window still has a direction.
const BIAS: f64 = 1e-3;

/// Per window: validity-weighted mean colour and gradient of each of its 2×2
/// sub-squares, L2-normalised.
pub struct ColourStatsEmbedder {
    identity: EmbedderIdentity,
}

impl Default for ColourStatsEmbedder {
    fn default() -> Self {
        Self::new()
    }
}

impl ColourStatsEmbedder {
    pub fn new() -> Self {
        Self {
            identity: EmbedderIdentity {
                name: TEST_COLOUR_NAME.into(),
                dims: TEST_COLOUR_DIMS,
                weights_sha256: crate::weights::sha256_hex(RECIPE.as_bytes()),
                preprocessing: RECIPE.into(),
            },
        }
    }
}

/// Summed-area tables of the statistics and of validity, (w+1)×(h+1) each.
struct Tables {
    w: usize,
    /// Per pixel channel: STATS weighted sums, then the weight.
    sums: Vec<[f64; STATS + 1]>,
}

impl Tables {
    fn new(image: &NorthUpImage) -> Self {
        let (w, h) = (image.rgb.width() as usize, image.rgb.height() as usize);
        let luma = |x: usize, y: usize| {
            let p = image.rgb.get_pixel(x as u32, y as u32).0;
            0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])
        };
        let valid = |x: usize, y: usize| {
            image
                .valid
                .as_ref()
                .is_none_or(|v| v.get_pixel(x as u32, y as u32).0[0] != 0)
        };
        let stride = w + 1;
        let mut sums = vec![[0.0f64; STATS + 1]; stride * (h + 1)];
        for y in 0..h {
            let mut row = [0.0f64; STATS + 1];
            for x in 0..w {
                if valid(x, y) {
                    let p = image.rgb.get_pixel(x as u32, y as u32).0;
                    let gx = if x + 1 < w && valid(x + 1, y) {
                        (luma(x + 1, y) - luma(x, y)).abs()
                    } else {
                        0.0
                    };
                    let gy = if y + 1 < h && valid(x, y + 1) {
                        (luma(x, y + 1) - luma(x, y)).abs()
                    } else {
                        0.0
                    };
                    let v = [
                        f64::from(p[0]) / 255.0 - 0.5,
                        f64::from(p[1]) / 255.0 - 0.5,
                        f64::from(p[2]) / 255.0 - 0.5,
                        gx / 255.0,
                        gy / 255.0,
                        1.0,
                    ];
                    for k in 0..=STATS {
                        row[k] += v[k];
                    }
                }
                let above = sums[y * stride + x + 1];
                let cell = &mut sums[(y + 1) * stride + x + 1];
                for k in 0..=STATS {
                    cell[k] = above[k] + row[k];
                }
            }
        }
        Self { w, sums }
    }

    /// Sums over pixels [x0, x1) × [y0, y1).
    fn box_sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> [f64; STATS + 1] {
        let s = self.w + 1;
        let (a, b, c, d) = (
            self.sums[y0 * s + x0],
            self.sums[y0 * s + x1],
            self.sums[y1 * s + x0],
            self.sums[y1 * s + x1],
        );
        std::array::from_fn(|k| d[k] - b[k] - c[k] + a[k])
    }
}

impl Embedder for ColourStatsEmbedder {
    fn identity(&self) -> &EmbedderIdentity {
        &self.identity
    }

    fn embed_windows(&self, image: &NorthUpImage, windows: &WindowSpec) -> EmbedResult<Vec<f32>> {
        let (w, h) = image.rgb.dimensions();
        if !(image.gsd_m.is_finite() && image.gsd_m > 0.0) {
            return Err(EmbedError::InvalidInput(format!(
                "image GSD {} m/px is not positive",
                image.gsd_m
            )));
        }
        if image
            .valid
            .as_ref()
            .is_some_and(|v| v.dimensions() != (w, h))
        {
            return Err(EmbedError::InvalidInput(
                "validity mask and image differ in size".into(),
            ));
        }
        let g = image.gsd_m;
        let half = 0.5 * windows.side_m;
        // Pixel boxes first, so that a bad window is reported before any work.
        let boxes = windows
            .centres_m
            .iter()
            .enumerate()
            .map(|(index, &[x, y])| {
                let x0 = ((x - half) / g).round();
                let y0 = ((y - half) / g).round();
                let x1 = ((x + half) / g).round();
                let y1 = ((y + half) / g).round();
                let outside = !(x0 >= 0.0
                    && y0 >= 0.0
                    && x1 <= f64::from(w)
                    && y1 <= f64::from(h)
                    && x1 - x0 >= GRID as f64
                    && y1 - y0 >= GRID as f64);
                if outside {
                    return Err(EmbedError::window_outside(index, [x, y], (w, h)));
                }
                Ok([x0 as usize, y0 as usize, x1 as usize, y1 as usize])
            })
            .collect::<Result<Vec<_>, _>>()?;
        let tables = Tables::new(image);
        let mut out = vec![0.0f32; boxes.len() * TEST_COLOUR_DIMS];
        out.par_chunks_mut(TEST_COLOUR_DIMS)
            .zip(&boxes)
            .for_each(|(dst, &[x0, y0, x1, y1])| {
                let mut v = [0.0f64; TEST_COLOUR_DIMS];
                for j in 0..GRID {
                    for i in 0..GRID {
                        let sx0 = x0 + (x1 - x0) * i / GRID;
                        let sx1 = x0 + (x1 - x0) * (i + 1) / GRID;
                        let sy0 = y0 + (y1 - y0) * j / GRID;
                        let sy1 = y0 + (y1 - y0) * (j + 1) / GRID;
                        let s = tables.box_sum(sx0, sy0, sx1, sy1);
                        let n = s[STATS].max(1.0);
                        for k in 0..STATS {
                            v[(j * GRID + i) * STATS + k] = s[k] / n + BIAS;
                        }
                    }
                }
                let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
                for (d, a) in dst.iter_mut().zip(v) {
                    *d = (a / norm) as f32;
                }
            });
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(f: impl Fn(u32, u32) -> [u8; 3]) -> NorthUpImage {
        NorthUpImage {
            rgb: image::RgbImage::from_fn(64, 48, |x, y| image::Rgb(f(x, y))),
            gsd_m: 0.5,
            valid: None,
        }
    }

    #[test]
    fn vectors_are_unit_deterministic_and_see_the_image() {
        let e = ColourStatsEmbedder::new();
        let a = image(|x, y| [(x * 4) as u8, (y * 5) as u8, 90]);
        let spec = WindowSpec {
            side_m: 8.0,
            centres_m: vec![[4.0, 4.0], [20.0, 12.0], [4.0, 4.0]],
        };
        let v = e.embed_windows(&a, &spec).unwrap();
        assert_eq!(v.len(), 3 * TEST_COLOUR_DIMS);
        for c in v.chunks(TEST_COLOUR_DIMS) {
            let n: f32 = c.iter().map(|x| x * x).sum();
            assert!((n - 1.0).abs() < 1e-5);
        }
        assert_eq!(v[..TEST_COLOUR_DIMS], v[2 * TEST_COLOUR_DIMS..]);
        assert_ne!(
            v[..TEST_COLOUR_DIMS],
            v[TEST_COLOUR_DIMS..2 * TEST_COLOUR_DIMS]
        );
        let outside = WindowSpec {
            side_m: 8.0,
            centres_m: vec![[30.0, 22.0]],
        };
        assert!(matches!(
            e.embed_windows(&a, &outside),
            Err(EmbedError::WindowOutside { .. })
        ));
    }

    #[test]
    fn invalid_pixels_do_not_change_the_statistics() {
        let e = ColourStatsEmbedder::new();
        let mut a = image(|x, y| [(x * 3) as u8, (y * 2) as u8, 40]);
        let spec = WindowSpec {
            side_m: 16.0,
            centres_m: vec![[8.0, 8.0]],
        };
        // The right half of the right sub-squares is invalid in both: garbage there
        // must not matter.
        let mut mask = image::GrayImage::from_pixel(64, 48, image::Luma([255]));
        for y in 0..48 {
            for x in 24..64 {
                mask.put_pixel(x, y, image::Luma([0]));
            }
        }
        a.valid = Some(mask.clone());
        let v1 = e.embed_windows(&a, &spec).unwrap();
        for y in 0..48 {
            for x in 24..64 {
                a.rgb.put_pixel(x, y, image::Rgb([255, 0, 255]));
            }
        }
        let v2 = e.embed_windows(&a, &spec).unwrap();
        assert_eq!(v1, v2);
    }
}
