//! Shared by the online tests and the evaluation example: a procedural two-season
//! scene, a field prepared from its summer map with an embedder, and drone frames
//! rendered from its autumn map at known poses.
#![allow(dead_code)]

use embedmatch_core::align::Method;
use embedmatch_core::camera::{render_frame, Camera, Intrinsics, MapRaster, Pose, Supersample};
use embedmatch_core::field::{write_region, FieldMetadata, Grid, SourceRaster, StorageDtype};
use embedmatch_core::geom::Point;
use embedmatch_embed::effnet::{EffnetConfig, EffnetEmbedder};
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use embedmatch_online::{AlignRequest, FrameInput, Lens, PriorInput, RefineSpec};
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use std::path::{Path, PathBuf};

/// Scene side (metres): frames with their priors and e_max disks fit well inside.
pub const SCENE_M: f64 = 320.0;
/// Field: 16 m windows on a 4 m lattice (the paper's 128 px / 32 px on 512 px).
pub const WINDOW_M: f64 = 16.0;
pub const CELL_M: f64 = 4.0;
/// Field raster GSD: the dense embedder's working GSD, so prep does not resample.
pub const FIELD_GSD_M: f64 = 0.5;
/// Frames: 256 px, 35.5° HFOV at 100 m ≈ 64 m wide, 0.25 m/px at nadir.
pub const FRAME_PX: u32 = 256;
pub const FRAME_HFOV_DEG: f64 = 35.489;
pub const ALTITUDE_M: f64 = 100.0;
pub const FRAME_WIDTH_M: f64 = 64.0;
/// Autumn map the frames are rendered from.
pub const FRAME_MAP_GSD_M: f64 = 0.25;
/// Tiles of the prepared region, cells per side.
pub const TILE_CELLS: usize = 24;

/// The dense embedder's weights, for `EmbedderOptions::weights`.
pub fn weights_path() -> Option<PathBuf> {
    Some(crate::inputs::effnet_weights())
}

/// The dense embedder (tests that call it are ignored without its weights).
pub fn load_effnet() -> EffnetEmbedder {
    load_effnet_with(EffnetConfig::default())
}

pub fn load_effnet_with(config: EffnetConfig) -> EffnetEmbedder {
    let path = crate::inputs::effnet_weights();
    assert!(
        path.is_file(),
        "{}: absent (run tools/fetch-weights.sh)",
        path.display()
    );
    EffnetEmbedder::load(&path, config, &candle_core::Device::Cpu)
        .expect("weights present but not loadable")
}

pub struct SceneFixture {
    pub scene: Scene,
    pub autumn: MapRaster,
}

impl SceneFixture {
    pub fn new(seed: u64) -> SceneFixture {
        let scene = Scene::generate(SceneSpec::square(SCENE_M, FIELD_GSD_M, seed)).unwrap();
        let tl = scene.spec().top_left;
        let px = (SCENE_M / FRAME_MAP_GSD_M) as u32;
        let autumn = scene
            .map_raster(Domain::Autumn, tl, FRAME_MAP_GSD_M, px, px)
            .unwrap();
        SceneFixture { scene, autumn }
    }

    pub fn top_left(&self) -> Point {
        self.scene.spec().top_left
    }

    /// Map point `(east, south)` metres from the scene's top-left corner.
    pub fn at(&self, east: f64, south: f64) -> Point {
        self.top_left() + Point::new(east, -south)
    }

    /// Writes the summer map's field as a region in `dir`; tiles for which
    /// `keep_tile(tile_row, tile_col)` is false are left out (holes).
    pub fn prep_summer_region(
        &self,
        embedder: &dyn Embedder,
        dir: &Path,
        keep_tile: impl Fn(usize, usize) -> bool,
    ) -> PathBuf {
        self.prep_summer_region_with(embedder, dir, keep_tile, CELL_M, FIELD_GSD_M)
    }

    /// As [`Self::prep_summer_region`] on a lattice of `cell_m` from a summer map
    /// rendered at `raster_gsd_m`.
    pub fn prep_summer_region_with(
        &self,
        embedder: &dyn Embedder,
        dir: &Path,
        keep_tile: impl Fn(usize, usize) -> bool,
        cell_m: f64,
        raster_gsd_m: f64,
    ) -> PathBuf {
        self.prep_region(
            Domain::Summer,
            embedder,
            dir,
            keep_tile,
            WINDOW_M,
            cell_m,
            raster_gsd_m,
        )
    }

    /// The field of `domain`'s map as a region in `dir`, windows of `window_m`.
    #[allow(clippy::too_many_arguments)]
    pub fn prep_region(
        &self,
        domain: Domain,
        embedder: &dyn Embedder,
        dir: &Path,
        keep_tile: impl Fn(usize, usize) -> bool,
        window_m: f64,
        cell_m: f64,
        raster_gsd_m: f64,
    ) -> PathBuf {
        let px = (SCENE_M / raster_gsd_m) as u32;
        let tl = self.top_left();
        let summer = self
            .scene
            .render_window(domain, tl, raster_gsd_m, px, px)
            .unwrap();
        let n = ((SCENE_M - window_m) / cell_m).floor() as usize + 1;
        let half = window_m / 2.0;
        let mut centres = Vec::with_capacity(n * n);
        for r in 0..n {
            for c in 0..n {
                centres.push([half + c as f64 * cell_m, half + r as f64 * cell_m]);
            }
        }
        let image = NorthUpImage {
            rgb: summer,
            gsd_m: raster_gsd_m,
            valid: None,
        };
        let spec = WindowSpec {
            side_m: window_m,
            centres_m: centres,
        };
        let vectors = embedder.embed_windows(&image, &spec).unwrap();
        let id = embedder.identity().clone();
        let dims = id.dims;
        let grid = Grid {
            crs: "EPSG:32634".into(),
            origin_x: tl.x + half,
            origin_y: tl.y - half,
            cell_m,
            rows: n,
            cols: n,
            dims,
            window_m,
        };
        let source = SourceRaster {
            path: format!("scene seed {} {domain:?}", self.scene.spec().seed),
            sha256: "0".repeat(64),
        };
        let meta = FieldMetadata::new(grid, id, vec![source], StorageDtype::F32);
        write_region(
            dir,
            &meta,
            TILE_CELLS,
            keep_tile,
            |r, c, out| {
                let i = (r * n + c) * dims;
                out.copy_from_slice(&vectors[i..i + dims]);
                true
            },
            &|_| {},
        )
        .unwrap()
    }

    /// The frame a camera at `pose` takes of the autumn map.
    pub fn frame(&self, pose: Pose) -> FrameInput {
        let intr = Intrinsics::from_hfov(FRAME_PX, FRAME_PX, FRAME_HFOV_DEG).unwrap();
        let cam = Camera::new(intr, pose).unwrap();
        let f = render_frame(&self.autumn, &cam, Supersample::Auto).unwrap();
        FrameInput {
            rgb: f.rgb,
            valid: Some(f.valid),
        }
    }
}

/// A deterministic pseudo-random stream (SplitMix64) so tests need no RNG crate
/// setup and every run sees the same poses.
pub struct Mix(pub u64);

impl Mix {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// One evaluation case: the truth, the pose the aligner is told, and the prior.
#[derive(Clone, Copy, Debug)]
pub struct Case {
    pub truth: Pose,
    pub told_altitude_m: f64,
    pub prior: Point,
}

/// Cases with heading 0–360°, tilt up to `max_tilt_deg`, altitude told with up to
/// ±`alt_err` relative error, priors `prior_err_m` from the truth in a random
/// direction; truths in the scene's central square.
/// The request a test sends for `case`: the told altitude and the true attitude,
/// dense search, no refinement.
pub fn request(case: &Case, emax_m: f64) -> AlignRequest {
    AlignRequest {
        lens: Lens::HfovDeg(FRAME_HFOV_DEG),
        prior: PriorInput::MapXy(case.prior),
        altitude_m: case.told_altitude_m,
        heading_deg: case.truth.heading_deg,
        pitch_deg: case.truth.pitch_deg,
        roll_deg: case.truth.roll_deg,
        emax_m,
        method: Method::Search,
        refine: RefineSpec::default(),
    }
}

pub fn cases(
    fx: &SceneFixture,
    n: usize,
    seed: u64,
    max_tilt_deg: f64,
    alt_err: f64,
    prior_err_m: f64,
) -> Vec<Case> {
    let mut rng = Mix(seed);
    (0..n)
        .map(|i| {
            let east = rng.range(110.0, 210.0);
            let south = rng.range(110.0, 210.0);
            let heading = 360.0 * (i as f64 + rng.next_f64()) / n as f64;
            let tilt = rng.range(0.0, max_tilt_deg);
            let dir = rng.range(0.0, std::f64::consts::TAU);
            let pitch = tilt * dir.cos();
            let roll = tilt * dir.sin();
            let e = rng.range(-alt_err, alt_err);
            let a = rng.range(0.0, std::f64::consts::TAU);
            let truth = Pose {
                position: fx.at(east, south),
                altitude_m: ALTITUDE_M,
                heading_deg: heading,
                pitch_deg: pitch,
                roll_deg: roll,
            };
            Case {
                truth,
                told_altitude_m: ALTITUDE_M * (1.0 + e),
                prior: truth.position + Point::new(a.cos(), a.sin()) * prior_err_m,
            }
        })
        .collect()
}

/// A weight-free embedder for pipeline tests: each window is box-averaged into
/// 4×4 cells of RGB, mean-removed. It matches a frame to a map of the same season
/// (not across seasons), which is all the pipeline tests need.
pub struct ThumbEmbedder {
    pub identity: embedmatch_embed::EmbedderIdentity,
}

pub const THUMB_CELLS: usize = 4;

impl ThumbEmbedder {
    pub fn new() -> Self {
        Self::with_sha(&"a".repeat(64))
    }

    pub fn with_sha(sha: &str) -> Self {
        ThumbEmbedder {
            identity: embedmatch_embed::EmbedderIdentity {
                name: "test-thumbnail".into(),
                dims: THUMB_CELLS * THUMB_CELLS * 3,
                weights_sha256: sha.into(),
                preprocessing: "4x4 box means, rgb, mean removed".into(),
            },
        }
    }
}

impl Embedder for ThumbEmbedder {
    fn identity(&self) -> &embedmatch_embed::EmbedderIdentity {
        &self.identity
    }

    fn embed_windows(
        &self,
        image: &NorthUpImage,
        windows: &WindowSpec,
    ) -> embedmatch_embed::EmbedResult<Vec<f32>> {
        let (w, h) = image.rgb.dimensions();
        let g = image.gsd_m;
        let n = THUMB_CELLS;
        let mut out = Vec::with_capacity(windows.centres_m.len() * n * n * 3);
        for (index, &[cx, cy]) in windows.centres_m.iter().enumerate() {
            let half = windows.side_m / 2.0;
            let (x0, y0) = ((cx - half) / g, (cy - half) / g);
            let side = windows.side_m / g;
            if x0 < -1e-6
                || y0 < -1e-6
                || x0 + side > w as f64 + 1e-6
                || y0 + side > h as f64 + 1e-6
            {
                return Err(embedmatch_embed::EmbedError::window_outside(
                    index,
                    [cx, cy],
                    (w, h),
                ));
            }
            let mut v = vec![0f32; n * n * 3];
            let mut counts = vec![0f32; n * n];
            let (px0, py0) = (x0.round().max(0.0) as u32, y0.round().max(0.0) as u32);
            let (px1, py1) = (
                ((x0 + side).round() as u32).min(w),
                ((y0 + side).round() as u32).min(h),
            );
            for py in py0..py1 {
                for px in px0..px1 {
                    let i = (((f64::from(px) + 0.5 - x0) / side * n as f64) as usize).min(n - 1);
                    let j = (((f64::from(py) + 0.5 - y0) / side * n as f64) as usize).min(n - 1);
                    let p = image.rgb.get_pixel(px, py).0;
                    for c in 0..3 {
                        v[(j * n + i) * 3 + c] += f32::from(p[c]);
                    }
                    counts[j * n + i] += 1.0;
                }
            }
            for k in 0..n * n {
                for c in 0..3 {
                    v[k * 3 + c] /= counts[k].max(1.0);
                }
            }
            let mean = v.iter().sum::<f32>() / v.len() as f32;
            v.iter_mut().for_each(|x| *x -= mean);
            let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            out.extend(v.iter().map(|x| x / norm));
        }
        Ok(out)
    }
}

impl SceneFixture {
    /// Frames from the summer map instead of the autumn one (same season as the
    /// field), for embedders that do not bridge seasons.
    pub fn with_summer_frames(mut self) -> SceneFixture {
        let px = self.autumn.rgb.width();
        self.autumn = self
            .scene
            .map_raster(Domain::Summer, self.top_left(), FRAME_MAP_GSD_M, px, px)
            .unwrap();
        self
    }
}
