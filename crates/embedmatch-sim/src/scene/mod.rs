//! Procedural aerial scenes: one layout (roads, strip fields with crop rows,
//! villages with roofs and cast shadows, trees and forest, water, cars) rendered in
//! several appearance domains, so that tests and demos have a realistic
//! cross-domain map/drone pair of any size without downloading anything.
//!
//! The layout is vector data generated once per seed ([`layout`]); a pixel is a
//! pure function of its ground position and the domain ([`render`]), so windows,
//! strips and whole rasters of the same scene agree exactly, whatever the thread
//! count. Rasters are written band by band ([`embedmatch_core::geo::writer`]):
//! memory is bounded by the raster width, not its area.

mod index;
pub mod landcover;
pub mod layout;
pub mod look;
mod noise;
pub mod render;
mod shapes;

pub use layout::Layout;
pub use look::{Domain, Sun};

use embedmatch_core::camera::MapRaster;
use embedmatch_core::geo::writer::{write_rgb_geotiff, GeoRef, GeoTiffWriteError};
use embedmatch_core::geom::{Extent, Point};
use image::RgbImage;
use render::{DomainData, Renderer};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// EPSG code of UTM zone 34N (WGS 84), the zone of Kraków.
pub const EPSG_UTM_34N: u16 = 32634;
/// Default top-left corner of a scene: near Kraków in UTM 34N.
pub const DEFAULT_TOP_LEFT: Point = Point::new(430_000.0, 5_551_000.0);
/// Default scene side, metres.
pub const DEFAULT_SIZE_M: f64 = 1000.0;
/// Default ground sample distance, metres per pixel.
pub const DEFAULT_GSD_M: f64 = 0.25;
/// Largest raster side accepted, pixels (TIFF dimensions are 32-bit; beyond this a
/// single scene is impractical anyway).
pub const MAX_SIDE_PX: u64 = 200_000;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("invalid scene: {0}")]
    InvalidSpec(String),
    #[error(transparent)]
    Write(#[from] GeoTiffWriteError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What to generate: size, resolution, seed and where on Earth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneSpec {
    pub width_m: f64,
    pub height_m: f64,
    pub gsd_m: f64,
    pub seed: u64,
    /// Map coordinates of the scene's top-left corner.
    pub top_left: Point,
    pub epsg: u16,
}

impl SceneSpec {
    /// A square scene of side `size_m` at the default place.
    pub fn square(size_m: f64, gsd_m: f64, seed: u64) -> Self {
        Self {
            width_m: size_m,
            height_m: size_m,
            gsd_m,
            seed,
            top_left: DEFAULT_TOP_LEFT,
            epsg: EPSG_UTM_34N,
        }
    }

    pub fn validate(&self) -> Result<(), SceneError> {
        let bad = |m: String| Err(SceneError::InvalidSpec(m));
        for (name, v) in [
            ("width", self.width_m),
            ("height", self.height_m),
            ("ground sample distance", self.gsd_m),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return bad(format!("{name} must be a positive number, got {v}"));
            }
        }
        if !self.top_left.is_finite() {
            return bad("origin is not finite".into());
        }
        let (w, h) = self.size_px();
        if w == 0 || h == 0 {
            return bad(format!(
                "{} × {} m at {} m/px has no whole pixel",
                self.width_m, self.height_m, self.gsd_m
            ));
        }
        if w > MAX_SIDE_PX || h > MAX_SIDE_PX {
            return bad(format!(
                "{w} × {h} px exceeds the {MAX_SIDE_PX} px side limit"
            ));
        }
        Ok(())
    }

    /// Raster size in pixels (whole pixels that fit in the scene).
    pub fn size_px(&self) -> (u64, u64) {
        let f = |m: f64| (m / self.gsd_m + 1e-9).floor().max(0.0) as u64;
        (f(self.width_m), f(self.height_m))
    }

    pub fn extent(&self) -> Extent {
        Extent {
            min_x: self.top_left.x,
            max_x: self.top_left.x + self.width_m,
            min_y: self.top_left.y - self.height_m,
            max_y: self.top_left.y,
        }
    }
}

/// Counts of what a scene holds (for logs and the scene's metadata file).
#[derive(Clone, Debug, Serialize)]
pub struct SceneStats {
    pub main_roads: usize,
    pub local_roads: usize,
    pub tracks: usize,
    pub rivers: usize,
    pub buildings: usize,
    pub trees: usize,
    pub cars_per_domain: Vec<(String, usize)>,
}

/// A generated scene: its spec and layout, ready to render in any domain.
pub struct Scene {
    spec: SceneSpec,
    layout: Layout,
    /// Per-domain shadow indices, built on first use.
    domain_data: [OnceLock<Arc<DomainData>>; 2],
}

impl Scene {
    pub fn generate(spec: SceneSpec) -> Result<Scene, SceneError> {
        spec.validate()?;
        let layout = Layout::generate(spec.width_m, spec.height_m, spec.seed);
        Ok(Scene {
            spec,
            layout,
            domain_data: [OnceLock::new(), OnceLock::new()],
        })
    }

    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    pub fn stats(&self) -> SceneStats {
        use layout::LineKind;
        let count = |k: LineKind| self.layout.lines.iter().filter(|l| l.kind == k).count();
        SceneStats {
            main_roads: count(LineKind::Main),
            local_roads: count(LineKind::Local),
            tracks: count(LineKind::Track),
            rivers: count(LineKind::River),
            buildings: self.layout.buildings.len(),
            trees: self.layout.trees.len(),
            cars_per_domain: Domain::ALL
                .iter()
                .map(|d| {
                    let bit = 1u8 << d.index();
                    (
                        d.name().to_string(),
                        self.layout
                            .cars
                            .iter()
                            .filter(|c| c.domains & bit != 0)
                            .count(),
                    )
                })
                .collect(),
        }
    }

    /// A renderer of this scene in `domain` (builds the domain's shadow index).
    pub fn renderer(&self, domain: Domain) -> Renderer<'_> {
        let data = self.domain_data[usize::from(domain.index())]
            .get_or_init(|| Arc::new(DomainData::build(&self.layout, domain)))
            .clone();
        Renderer::with_data(&self.layout, domain, self.spec.seed, data)
    }

    /// Renders any north-up window: `width × height` pixels of `gsd_m` metres whose
    /// top-left corner is at map point `top_left`. Ground outside the scene is
    /// rendered too (the land cover continues; the road network does not).
    pub fn render_window(
        &self,
        domain: Domain,
        top_left: Point,
        gsd_m: f64,
        width: u32,
        height: u32,
    ) -> Result<RgbImage, SceneError> {
        if !(gsd_m.is_finite() && gsd_m > 0.0 && top_left.is_finite()) || width == 0 || height == 0
        {
            return Err(SceneError::InvalidSpec(format!(
                "window {width}×{height} px at {gsd_m} m/px from {top_left:?} is empty or not finite"
            )));
        }
        let r = self.renderer(domain);
        let mut buf = vec![0u8; width as usize * height as usize * 3];
        let x0 = top_left.x - self.spec.top_left.x;
        let y0 = self.spec.top_left.y - top_left.y;
        r.render_block(x0, y0, gsd_m, width as usize, height as usize, &mut buf);
        RgbImage::from_raw(width, height, buf)
            .ok_or_else(|| SceneError::InvalidSpec("window buffer size".into()))
    }

    /// A window as a [`MapRaster`], ready for [`embedmatch_core::camera::render_frame`].
    pub fn map_raster(
        &self,
        domain: Domain,
        top_left: Point,
        gsd_m: f64,
        width: u32,
        height: u32,
    ) -> Result<MapRaster, SceneError> {
        let rgb = self.render_window(domain, top_left, gsd_m, width, height)?;
        MapRaster::new(rgb, top_left, gsd_m).map_err(|e| SceneError::InvalidSpec(e.to_string()))
    }

    /// Writes the whole scene in `domain` as a tiled GeoTIFF at the spec's GSD.
    /// `progress(rows_done, rows_total)` is called after every band; `preview`,
    /// when given, receives a box-filtered downscale (see [`Preview`]).
    pub fn write_geotiff(
        &self,
        domain: Domain,
        path: &Path,
        progress: &mut dyn FnMut(u64, u64),
        mut preview: Option<&mut Preview>,
    ) -> Result<(), SceneError> {
        let (w, h) = self.spec.size_px();
        let r = self.renderer(domain);
        let g = self.spec.gsd_m;
        let georef = GeoRef {
            top_left: self.spec.top_left,
            gsd_m: g,
            epsg: self.spec.epsg,
        };
        write_rgb_geotiff(path, w as u32, h as u32, &georef, &mut |row0, rows, buf| {
            r.render_block(0.0, f64::from(row0) * g, g, w as usize, rows as usize, buf);
            if let Some(p) = preview.as_deref_mut() {
                p.add_rows(row0, rows, w as u32, buf);
            }
            progress(u64::from(row0 + rows), h);
            Ok(())
        })?;
        Ok(())
    }
}

/// A small downscaled copy of a raster accumulated band by band (box filter), for
/// looking at a large scene without loading it.
pub struct Preview {
    factor: u32,
    width: u32,
    height: u32,
    sums: Vec<u32>,
    counts: Vec<u32>,
}

impl Preview {
    /// A preview of a `width × height` raster at most `max_side` pixels wide and high.
    pub fn new(width: u32, height: u32, max_side: u32) -> Self {
        let factor = width.max(height).div_ceil(max_side.max(1)).max(1);
        let (pw, ph) = (width.div_ceil(factor), height.div_ceil(factor));
        Self {
            factor,
            width: pw,
            height: ph,
            sums: vec![0; (pw * ph * 3) as usize],
            counts: vec![0; (pw * ph) as usize],
        }
    }

    pub fn add_rows(&mut self, row0: u32, rows: u32, width: u32, buf: &[u8]) {
        for r in 0..rows {
            let py = (row0 + r) / self.factor;
            for x in 0..width {
                let px = x / self.factor;
                let i = ((r * width + x) * 3) as usize;
                let o = (py * self.width + px) as usize;
                for c in 0..3 {
                    self.sums[o * 3 + c] += u32::from(buf[i + c]);
                }
                self.counts[o] += 1;
            }
        }
    }

    pub fn image(&self) -> RgbImage {
        RgbImage::from_fn(self.width, self.height, |x, y| {
            let o = (y * self.width + x) as usize;
            let n = self.counts[o].max(1);
            image::Rgb([0, 1, 2].map(|c| (self.sums[o * 3 + c] / n) as u8))
        })
    }
}
