//! Shared helpers of the prep tests: small georeferenced rasters made on the fly,
//! the files of a region, and a deterministic test embedder.
#![allow(dead_code)]

use embedmatch_core::field::EmfInfo;
use std::path::{Path, PathBuf};

/// UTM 34N near Kraków, on a multiple of 32 px × 0.25 m, so that prep's render
/// lattice coincides with the source pixels.
pub const ORIGIN_X: f64 = 430_000.0;
pub const ORIGIN_Y: f64 = 5_546_000.0;
pub const UTM34N: &str = "EPSG:32634";

/// Small-region prep settings of the library tests: 8 m windows on a 2 m
/// lattice at 0.25 m/px with 4 m of context, tiles of `tile_m`.
pub fn small_settings(
    tile_m: f64,
    dtype: embedmatch_core::field::StorageDtype,
) -> embedmatch_online::prep::PrepSettings {
    embedmatch_online::prep::PrepSettings {
        window_m: 8.0,
        stride_m: 2.0,
        context_m: 4.0,
        tile_m,
        dtype,
        ..embedmatch_online::prep::PrepSettings::new(0.25)
    }
}

/// A texture with structure at several scales, so that windows differ.
pub fn texture(x: u32, y: u32) -> [u8; 3] {
    let (xf, yf) = (f64::from(x), f64::from(y));
    let r = 128.0 + 60.0 * (xf / 23.0).sin() + 40.0 * (yf / 57.0).cos();
    let g = 128.0 + 70.0 * ((xf + 2.0 * yf) / 41.0).sin();
    let b = if (x / 37 + y / 29).is_multiple_of(3) {
        200.0
    } else {
        60.0
    } + 20.0 * (yf / 13.0).sin();
    [r, g, b].map(|v| v.round().clamp(0.0, 255.0) as u8)
}

/// Writes `name.png` with an ESRI world file: `w`×`h` px of `gsd` metres whose
/// outer top-left corner is at (`x0`, `y0`) in the CRS given at prep time.
pub fn png_raster(
    dir: &Path,
    name: &str,
    (x0, y0): (f64, f64),
    (w, h): (u32, u32),
    gsd: f64,
    colour: impl Fn(u32, u32) -> [u8; 3],
) -> PathBuf {
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb(colour(x, y)));
    let path = dir.join(format!("{name}.png"));
    img.save(&path).unwrap();
    let world = format!(
        "{gsd}\n0\n0\n{}\n{}\n{}\n",
        -gsd,
        x0 + 0.5 * gsd,
        y0 - 0.5 * gsd
    );
    std::fs::write(dir.join(format!("{name}.pgw")), world).unwrap();
    path
}

/// The `.emf` files of a region directory, sorted.
pub fn tile_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "emf"));
    v.sort();
    v
}

/// Asserts that two regions are the same bytes: the same tile files, each
/// identical (data, block checksums, metadata: prep keeps wall-clock time out of
/// them), and the same manifest.
pub fn assert_same_region(a: &Path, b: &Path) {
    let (ta, tb) = (tile_files(a), tile_files(b));
    assert!(!ta.is_empty());
    assert_eq!(
        ta.iter().map(|p| p.file_name()).collect::<Vec<_>>(),
        tb.iter().map(|p| p.file_name()).collect::<Vec<_>>()
    );
    for (x, y) in ta.iter().zip(&tb) {
        let (ix, iy) = (EmfInfo::read(x).unwrap(), EmfInfo::read(y).unwrap());
        assert!(ix.complete && iy.complete, "{}", y.display());
        assert_eq!(ix.meta.first_difference(&iy.meta), None, "{}", y.display());
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{}: bytes differ",
            y.display()
        );
    }
    let manifest = |d: &Path| std::fs::read(d.join("region.json")).unwrap();
    assert_eq!(manifest(a), manifest(b));
}

/// A deterministic test embedder: the validity-weighted mean colour of each of a
/// window's four quadrants (12 dims), plus a constant, L2-normalised.
pub struct QuadrantMeans {
    identity: embedmatch_embed::EmbedderIdentity,
}

impl QuadrantMeans {
    pub fn new() -> Self {
        Self {
            identity: embedmatch_embed::EmbedderIdentity {
                name: "test-quadrant-means".into(),
                dims: 13,
                weights_sha256: "0".repeat(64),
                preprocessing: "quadrant mean rgb, v1".into(),
            },
        }
    }
}

impl embedmatch_embed::Embedder for QuadrantMeans {
    fn identity(&self) -> &embedmatch_embed::EmbedderIdentity {
        &self.identity
    }

    fn embed_windows(
        &self,
        image: &embedmatch_embed::NorthUpImage,
        windows: &embedmatch_embed::WindowSpec,
    ) -> embedmatch_embed::EmbedResult<Vec<f32>> {
        let g = image.gsd_m;
        let (w, h) = image.rgb.dimensions();
        let mut out = Vec::with_capacity(windows.centres_m.len() * 13);
        for (index, &[cx, cy]) in windows.centres_m.iter().enumerate() {
            let half = 0.5 * windows.side_m;
            let x0 = ((cx - half) / g).round() as i64;
            let y0 = ((cy - half) / g).round() as i64;
            let n = (windows.side_m / g).round() as i64;
            if x0 < 0 || y0 < 0 || x0 + n > i64::from(w) || y0 + n > i64::from(h) {
                return Err(embedmatch_embed::EmbedError::window_outside(
                    index,
                    [cx, cy],
                    (w, h),
                ));
            }
            let mut v = [0.0f64; 13];
            let mut count = [0.0f64; 4];
            for y in y0..y0 + n {
                for x in x0..x0 + n {
                    let ok = image
                        .valid
                        .as_ref()
                        .is_none_or(|m| m.get_pixel(x as u32, y as u32).0[0] != 0);
                    if !ok {
                        continue;
                    }
                    let q = usize::from(x - x0 >= n / 2) + 2 * usize::from(y - y0 >= n / 2);
                    let p = image.rgb.get_pixel(x as u32, y as u32).0;
                    for k in 0..3 {
                        v[3 * q + k] += f64::from(p[k]);
                    }
                    count[q] += 1.0;
                }
            }
            for q in 0..4 {
                for k in 0..3 {
                    v[3 * q + k] /= count[q].max(1.0) * 255.0;
                }
            }
            v[12] = 0.1;
            let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
            out.extend(v.iter().map(|a| (a / norm) as f32));
        }
        Ok(out)
    }
}

/// Provenance for library-level test runs.
pub fn test_provenance() -> embedmatch_core::field::Provenance {
    embedmatch_core::field::Provenance {
        tool: "prep-test".into(),
        tool_version: "0".into(),
        command: vec!["prep-test".into()],
        settings: serde_json::Map::new(),
    }
}
