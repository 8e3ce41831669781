//! Per-pixel shading of a layout in one appearance domain. Each pixel is a pure
//! function of its ground position, so any window renders identically in any
//! tiling and on any number of threads.

use super::index::BucketGrid;
use super::landcover::{District, DistrictKind};
use super::layout::{
    Building, BuildingKind, Car, Layout, LineKind, RoofKind, Tree, TreeKind, VERGE_M,
};
use super::look::{self, Crop, Domain, Sun, Surface};
use super::noise::{fbm, hash2, smoothstep, unit, unit2, value_noise};
use super::shapes::segment_distance;
use rayon::prelude::*;
use std::sync::Arc;

/// Cell of the per-domain object index, metres.
const OBJECT_INDEX_CELL_M: f64 = 8.0;
/// Height of the forest canopy for the shadows it casts on open ground, metres.
const FOREST_HEIGHT_M: f64 = 18.0;
/// Spacing of canopy crowns in forests, metres.
const FOREST_CROWN_CELL_M: f64 = 3.4;
/// Sampling step of the march towards the sun for forest shadows, metres.
const FOREST_SHADOW_STEP_M: f64 = 3.0;
/// Bisection steps locating where that march enters the canopy.
const FOREST_SHADOW_REFINE: usize = 4;
/// Cell of the forest-shadow gate, metres.
const FOREST_GATE_CELL_M: f64 = 8.0;
/// Height of a car body for its shadow, metres.
const CAR_HEIGHT_M: f64 = 1.45;
/// Most linear features (roads, river) considered at one pixel.
const MAX_LINES_PER_PIXEL: usize = 8;
/// Most objects composited at one pixel.
const MAX_VISUALS_PER_PIXEL: usize = 6;

type Rgb = [f32; 3];

#[inline]
fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn scale(a: Rgb, k: f32) -> Rgb {
    [a[0] * k, a[1] * k, a[2] * k]
}

/// Share of a pixel of width `g` centred at `x` covered by the band `[c − w/2, c + w/2]`
/// (an exact 1-D box filter: thin lines fade instead of aliasing).
#[inline]
fn band(x: f64, c: f64, w: f64, g: f64) -> f32 {
    let lo = (x - g / 2.0).max(c - w / 2.0);
    let hi = (x + g / 2.0).min(c + w / 2.0);
    ((hi - lo).max(0.0) / g) as f32
}

/// Coverage of an edge at signed distance `inside` (positive inside) for pixel `g`.
#[inline]
fn edge(inside: f64, g: f64) -> f32 {
    (inside / g + 0.5).clamp(0.0, 1.0) as f32
}

/// Distance from `x` to the nearest multiple of `period` offset by `phase`.
#[inline]
fn periodic_dist(x: f64, period: f64, phase: f64) -> f64 {
    let t = (x - phase) / period;
    (t - t.round()).abs() * period
}

#[derive(Clone, Copy)]
enum Obj {
    Building(u32),
    Tree(u32),
    Car(u32),
}

/// A layout ready to shade in one domain.
pub struct Renderer<'a> {
    layout: &'a Layout,
    domain: Domain,
    sun: Sun,
    tex: u64,
    data: Arc<DomainData>,
}

/// What a domain adds to a layout before shading: objects indexed with their
/// shadows under this domain's sun, and where forest shadows can fall. Built once
/// per scene and domain, shared by every render.
pub struct DomainData {
    objects: Vec<Obj>,
    index: BucketGrid,
    gate: ForestGate,
}

/// A coarse mask of where forest canopy lies within one shadow length: pixels
/// elsewhere skip the shadow march.
struct ForestGate {
    cell_m: f64,
    min: [f64; 2],
    cols: usize,
    rows: usize,
    near: Vec<bool>,
}

impl ForestGate {
    fn build(layout: &Layout, reach_m: f64, toward: [f64; 2]) -> Self {
        let cell_m = FOREST_GATE_CELL_M;
        let min = [-reach_m, -reach_m];
        let cols = ((layout.width_m + 2.0 * reach_m) / cell_m).ceil() as usize + 1;
        let rows = ((layout.height_m + 2.0 * reach_m) / cell_m).ceil() as usize + 1;
        let land = &layout.land;
        let canopy: Vec<bool> = (0..rows * cols)
            .into_par_iter()
            .map(|i| {
                let (r, c) = (i / cols, i % cols);
                let x0 = min[0] + c as f64 * cell_m;
                let y0 = min[1] + r as f64 * cell_m;
                [(0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                    .iter()
                    .any(|&(fx, fy)| {
                        let (x, y) = (x0 + fx * cell_m, y0 + fy * cell_m);
                        land.is_canopy(&land.district_at(x, y), x, y)
                    })
            })
            .collect();
        // A cell is near when canopy lies within one reach of it towards the sun
        // (with one cell of slack sideways).
        let at = |c: i64, r: i64| {
            c >= 0
                && r >= 0
                && (c as usize) < cols
                && (r as usize) < rows
                && canopy[r as usize * cols + c as usize]
        };
        let steps = (reach_m / cell_m).ceil() as i64 + 1;
        let near: Vec<bool> = (0..rows * cols)
            .into_par_iter()
            .map(|i| {
                let (r, c) = ((i / cols) as f64 + 0.5, (i % cols) as f64 + 0.5);
                (0..=steps).any(|k| {
                    let qc = (c + toward[0] * k as f64).floor() as i64;
                    let qr = (r + toward[1] * k as f64).floor() as i64;
                    (-1..=1).any(|dr| (-1..=1).any(|dc| at(qc + dc, qr + dr)))
                })
            })
            .collect();
        Self {
            cell_m,
            min,
            cols,
            rows,
            near,
        }
    }

    /// Whether canopy may lie within one shadow length of `p` (outside the mapped
    /// area: maybe).
    #[inline]
    fn near(&self, p: [f64; 2]) -> bool {
        let c = ((p[0] - self.min[0]) / self.cell_m).floor();
        let r = ((p[1] - self.min[1]) / self.cell_m).floor();
        if c < 0.0 || r < 0.0 || c >= self.cols as f64 || r >= self.rows as f64 {
            return true;
        }
        self.near[r as usize * self.cols + c as usize]
    }
}

impl DomainData {
    pub fn build(layout: &Layout, domain: Domain) -> Self {
        let sun = domain.sun();
        let mut objects = Vec::new();
        let mut boxes = Vec::new();
        let shadow_box = |lo: [f64; 2], hi: [f64; 2], height: f64| {
            let l = height / sun.tan_elevation;
            let d = [-sun.toward[0] * l, -sun.toward[1] * l];
            (
                [lo[0].min(lo[0] + d[0]), lo[1].min(lo[1] + d[1])],
                [hi[0].max(hi[0] + d[0]), hi[1].max(hi[1] + d[1])],
            )
        };
        for (i, b) in layout.buildings.iter().enumerate() {
            let (lo, hi) = b.shape.bbox();
            objects.push(Obj::Building(i as u32));
            boxes.push(shadow_box(lo, hi, b.top_m()));
        }
        for (i, t) in layout.trees.iter().enumerate() {
            let r = t.radius_m * 1.25;
            objects.push(Obj::Tree(i as u32));
            boxes.push(shadow_box(
                [t.c[0] - r, t.c[1] - r],
                [t.c[0] + r, t.c[1] + r],
                t.height_m,
            ));
        }
        let bit = 1u8 << domain.index();
        for (i, c) in layout.cars.iter().enumerate() {
            if c.domains & bit == 0 {
                continue;
            }
            let (lo, hi) = c.shape.bbox();
            objects.push(Obj::Car(i as u32));
            boxes.push(shadow_box(lo, hi, CAR_HEIGHT_M));
        }
        let index = BucketGrid::build(
            OBJECT_INDEX_CELL_M,
            [0.0, 0.0],
            [layout.width_m, layout.height_m],
            &boxes,
        );
        let gate = ForestGate::build(
            layout,
            FOREST_HEIGHT_M / sun.tan_elevation + 12.0,
            sun.toward,
        );
        Self {
            objects,
            index,
            gate,
        }
    }
}

impl<'a> Renderer<'a> {
    /// A renderer with freshly built domain data.
    pub fn new(layout: &'a Layout, domain: Domain, seed: u64) -> Self {
        Self::with_data(
            layout,
            domain,
            seed,
            Arc::new(DomainData::build(layout, domain)),
        )
    }

    /// A renderer reusing domain data built for this layout and domain.
    pub fn with_data(layout: &'a Layout, domain: Domain, seed: u64, data: Arc<DomainData>) -> Self {
        Self {
            layout,
            domain,
            sun: domain.sun(),
            tex: hash2(seed, 0x7E7, domain.index() as i64),
            data,
        }
    }

    /// Renders `rows` rows of `width` pixels of side `gsd_m` whose first pixel's
    /// top-left corner is at scene point `(x0, y0)`, into `out` (RGB, row-major).
    pub fn render_block(
        &self,
        x0: f64,
        y0: f64,
        gsd_m: f64,
        width: usize,
        rows: usize,
        out: &mut [u8],
    ) {
        out[..width * rows * 3]
            .par_chunks_mut(width * 3)
            .enumerate()
            .for_each(|(r, row)| {
                let y = y0 + (r as f64 + 0.5) * gsd_m;
                for (c, px) in row.chunks_exact_mut(3).enumerate() {
                    let x = x0 + (c as f64 + 0.5) * gsd_m;
                    let v = self.pixel(x, y, gsd_m);
                    px.copy_from_slice(&v);
                }
            });
    }

    /// The colour at scene point (x east, y south) for pixels of side `g` metres.
    pub fn pixel(&self, x: f64, y: f64, g: f64) -> [u8; 3] {
        let d = self.layout.land.district_at(x, y);
        let (mut col, canopy) = self.ground(&d, x, y, g);
        col = self.lines(col, x, y, g);

        // Objects: ground-level ones (yards, cars) take shadows, raised ones do not.
        let mut shadow = 0.0f32;
        let mut raised: [(f64, Rgb, f32); MAX_VISUALS_PER_PIXEL] =
            [(0.0, [0.0; 3], 0.0); MAX_VISUALS_PER_PIXEL];
        let mut n_raised = 0;
        let p = [x, y];
        let ids = self.data.index.query(p);
        // Yards first, then cars: both sit on the ground.
        for pass in 0..2 {
            for &id in ids {
                match self.data.objects[id as usize] {
                    Obj::Building(i) if pass == 0 => {
                        let b = &self.layout.buildings[i as usize];
                        if b.kind == BuildingKind::Yard {
                            let sdf = b.shape.sdf(p);
                            if sdf < g {
                                col = mix(col, self.yard(b, p), edge(-sdf, g));
                            }
                        }
                    }
                    Obj::Car(i) if pass == 1 => {
                        let c = &self.layout.cars[i as usize];
                        if let Some((cc, a)) = self.car(c, p, g) {
                            col = mix(col, cc, a);
                        }
                    }
                    _ => {}
                }
            }
        }
        for &id in ids {
            match self.data.objects[id as usize] {
                Obj::Building(i) => {
                    let b = &self.layout.buildings[i as usize];
                    if b.kind == BuildingKind::Yard {
                        continue;
                    }
                    let sdf = b.shape.sdf(p);
                    if sdf < g && n_raised < MAX_VISUALS_PER_PIXEL {
                        raised[n_raised] = (b.top_m(), self.roof(b, p, g), edge(-sdf, g));
                        n_raised += 1;
                    }
                    if sdf > 0.0 && !canopy && shadow < 1.0 && self.building_shadow(b, p) {
                        shadow = 1.0;
                    }
                }
                Obj::Tree(i) => {
                    let t = &self.layout.trees[i as usize];
                    if n_raised < MAX_VISUALS_PER_PIXEL {
                        if let Some((tc, a)) = self.crown(t, p, g) {
                            raised[n_raised] = (t.height_m, tc, a);
                            n_raised += 1;
                        }
                    }
                    if !canopy && shadow < 1.0 {
                        shadow = shadow.max(self.tree_shadow(t, p));
                    }
                }
                Obj::Car(i) => {
                    let c = &self.layout.cars[i as usize];
                    if !canopy && shadow < 1.0 && c.shape.sdf(p) > 0.0 && self.box_shadow(c, p) {
                        shadow = shadow.max(0.85);
                    }
                }
            }
        }
        if !canopy && shadow < 1.0 {
            shadow = shadow.max(self.forest_edge_shadow(p));
        }
        if shadow > 0.0 {
            let tint = self.sun.shadow_tint();
            let k = [
                1.0 + (tint[0] - 1.0) * shadow,
                1.0 + (tint[1] - 1.0) * shadow,
                1.0 + (tint[2] - 1.0) * shadow,
            ];
            col = [col[0] * k[0], col[1] * k[1], col[2] * k[2]];
        }
        let raised = &mut raised[..n_raised];
        raised.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, c, a) in raised.iter() {
            col = mix(col, *c, *a);
        }
        // Slow brightness drift over the scene (terrain, sensor).
        let drift = 1.0 + 0.035 * fbm(self.tex ^ 0xD1, x, y, 260.0, 2) as f32;
        let out = look::grade(self.domain, scale(col, drift));
        out.map(|v| v.round().clamp(0.0, 255.0) as u8)
    }

    // ---- ground -------------------------------------------------------------

    /// Ground colour and whether it is forest canopy (which takes no ground shadows).
    fn ground(&self, d: &District, x: f64, y: f64, g: f64) -> (Rgb, bool) {
        let land = &self.layout.land;
        match d.kind {
            DistrictKind::StripFarm => (self.parcel(d, x, y, g, Crop::for_strip_farm), false),
            DistrictKind::LargeFarm => (self.parcel(d, x, y, g, Crop::for_large_farm), false),
            DistrictKind::Meadow => (
                self.parcel(d, x, y, g, |id| grass_or_fallow(id, 0.8)),
                false,
            ),
            DistrictKind::Village => (self.village(d, x, y, g), false),
            DistrictKind::Forest => {
                if land.is_canopy(d, x, y) {
                    self.canopy(d, x, y)
                } else {
                    // Scrub and rough grass at the forest edge.
                    let shrub = smoothstep(0.1, 0.35, fbm(d.id ^ 0x5C, x, y, 4.0, 2));
                    let grass = self.grass_tex(look::verge_grass(self.domain), x, y);
                    let bush = scale(
                        look::deciduous(
                            self.domain,
                            unit2(d.id, (x / 6.0) as i64, (y / 6.0) as i64),
                        ),
                        0.8,
                    );
                    (mix(grass, bush, shrub as f32), false)
                }
            }
            DistrictKind::Lake => {
                if land.lake_depth_m(d, x, y) < -40.0 {
                    (
                        self.parcel(d, x, y, g, |id| grass_or_fallow(id, 0.7)),
                        false,
                    )
                } else {
                    (self.lake(d, x, y, g), false)
                }
            }
        }
    }

    /// The parcel of farmland or grass under (x, y), its crop chosen from the
    /// parcel's id by `crop_of`, with the district's grass margin.
    fn parcel(&self, d: &District, x: f64, y: f64, g: f64, crop_of: impl Fn(u64) -> Crop) -> Rgb {
        let pc = self.layout.land.parcel_at(d, x, y);
        let col = self.field(d, pc.id, pc.a, pc.b, pc.edge_m, crop_of(pc.id), x, y, g);
        self.district_margin(d, col, x, y, g)
    }

    fn district_margin(&self, d: &District, col: Rgb, x: f64, y: f64, g: f64) -> Rgb {
        let w = 1.2 + 0.5 * value_noise(self.tex ^ 0x3A, x * 0.2, y * 0.2);
        if d.edge_m < w + g {
            let grass = self.grass_tex(look::verge_grass(self.domain), x, y);
            mix(col, grass, edge(w - d.edge_m, g))
        } else {
            col
        }
    }

    fn grass_tex(&self, c: Rgb, x: f64, y: f64) -> Rgb {
        let n = 0.07 * value_noise(self.tex ^ 0x6A, x * 1.7, y * 1.7)
            + 0.05 * fbm(self.tex ^ 0x6B, x, y, 6.0, 2);
        scale(c, 1.0 + n as f32)
    }

    #[allow(clippy::too_many_arguments)]
    fn field(
        &self,
        d: &District,
        id: u64,
        a: f64,
        b: f64,
        edge_m: f64,
        crop: Crop,
        x: f64,
        y: f64,
        g: f64,
    ) -> Rgb {
        let surf = look::surface(crop, self.domain, id);
        let across = unit(id.rotate_left(11)) < 0.15;
        // Rows run along `ra`; `rb` counts across them.
        let (ra, rb) = if across { (b, a) } else { (a, b) };
        let t = self.tex;
        let fine = value_noise(t ^ id, x * 1.6, y * 1.6);
        let patch = fbm(t ^ id ^ 0x55, x, y, 14.0, 2);
        let mut col = match surf {
            Surface::Cereal { colour } => {
                let period = if unit(id.rotate_left(23)) < 0.5 {
                    18.0
                } else {
                    24.0
                };
                let phase = unit(id.rotate_left(31)) * period;
                let dt = periodic_dist(rb, period, phase);
                let tram =
                    band(dt, 0.9, 0.45, g).max(band(-dt, 0.9, 0.45, g)) + band(dt, -0.9, 0.45, g);
                let c = scale(colour, (1.0 + 0.05 * fine + 0.06 * patch) as f32);
                mix(c, scale(c, 0.72), tram.min(1.0))
            }
            Surface::Rows {
                plant,
                soil,
                spacing_m,
                cover,
            } => {
                let dr = periodic_dist(rb, spacing_m, 0.0);
                let sharp = (cover * spacing_m / 2.0 - dr) / g + 0.5;
                let att = smoothstep(2.0, 4.0, spacing_m / g);
                let w = att * sharp.clamp(0.0, 1.0) + (1.0 - att) * cover;
                let plant = scale(plant, (1.0 + 0.08 * fine + 0.05 * patch) as f32);
                let soil = scale(soil, (1.0 + 0.05 * fine) as f32);
                mix(soil, plant, w as f32)
            }
            Surface::Grass { colour, stripes } => {
                let s = (rb * std::f64::consts::PI / 2.4).sin();
                let stripe = s.signum() * smoothstep(0.0, 0.3, s.abs());
                scale(
                    colour,
                    (1.0 + f64::from(stripes) * stripe + 0.06 * fine + 0.06 * patch) as f32,
                )
            }
            Surface::Mottled { a: ca, b: cb } => {
                let m = smoothstep(-0.2, 0.3, fbm(t ^ id ^ 0x77, x, y, 3.0, 3));
                scale(mix(ca, cb, m as f32), (1.0 + 0.08 * fine) as f32)
            }
            Surface::Soil { colour, ploughed } => {
                let clod = value_noise(t ^ id ^ 0x99, x * 3.3, y * 3.3);
                let k = if ploughed {
                    let lands = if (rb / 26.0).floor() as i64 % 2 == 0 {
                        1.04
                    } else {
                        0.96
                    };
                    let att = smoothstep(2.0, 4.0, 0.4 / g);
                    let furrow = (rb * std::f64::consts::TAU / 0.4).sin() * 0.08 * att;
                    lands * (1.0 + 0.08 * clod + furrow + 0.05 * patch)
                } else {
                    1.0 + 0.04 * clod + 0.07 * patch
                };
                scale(colour, k as f32)
            }
            Surface::Stubble { colour } => {
                let sw = periodic_dist(rb, 6.0, unit(id.rotate_left(5)) * 6.0);
                let straw = band(sw, 0.0, 1.6, g);
                let c = scale(colour, (1.0 + 0.07 * fine + 0.04 * patch) as f32);
                mix(scale(c, 0.93), scale(c, 1.1), straw)
            }
        };
        let _ = ra;
        let tone = 1.0 + 0.16 * (unit(id.rotate_left(47)) - 0.5);
        col = scale(col, tone as f32);
        let moist = 1.0 + 0.06 * fbm(id ^ 0x4D, x, y, 45.0, 2);
        col = scale(col, moist as f32);
        // Grass balks between parcels.
        let balk = 0.4 + 1.1 * unit(d.id.rotate_left(17));
        if edge_m < balk + g {
            let grass = self.grass_tex(look::verge_grass(self.domain), x, y);
            col = mix(col, grass, edge(balk - edge_m, g));
        }
        col
    }

    fn village(&self, d: &District, x: f64, y: f64, g: f64) -> Rgb {
        let pc = self.layout.land.parcel_at(d, x, y);
        let r = unit(pc.id.rotate_left(3));
        let fine = value_noise(self.tex ^ pc.id, x * 1.8, y * 1.8);
        let lawn = look::verge_grass(self.domain);
        let col = if r < 0.6 {
            let s = ((pc.a + pc.b) * 1.3).sin();
            scale(lawn, (1.05 + 0.04 * s.signum() + 0.07 * fine) as f32)
        } else if r < 0.8 {
            let soil = [128.0, 104.0, 80.0];
            let plant = match self.domain {
                Domain::Summer => [80.0, 124.0, 56.0],
                Domain::Autumn => [110.0, 108.0, 64.0],
            };
            let dr = periodic_dist(pc.b, 0.8, 0.0);
            let w = (((0.25 - dr) / g) + 0.5).clamp(0.0, 1.0);
            scale(mix(soil, plant, w as f32 * 0.9), (1.0 + 0.06 * fine) as f32)
        } else if r < 0.95 {
            let m = smoothstep(-0.1, 0.4, fbm(pc.id, x, y, 4.0, 2));
            scale(
                mix(lawn, [126.0, 120.0, 82.0], m as f32),
                (1.0 + 0.06 * fine) as f32,
            )
        } else {
            scale([142.0, 138.0, 128.0], (1.0 + 0.08 * fine) as f32)
        };
        // Fences and hedges between plots.
        if pc.edge_m < 0.35 + g {
            mix(col, scale(col, 0.7), edge(0.35 - pc.edge_m, g))
        } else {
            col
        }
    }

    fn lake(&self, d: &District, x: f64, y: f64, g: f64) -> Rgb {
        let depth = self.layout.land.lake_depth_m(d, x, y);
        let wet_grass = scale(look::verge_grass(self.domain), 0.9);
        let reeds = match self.domain {
            Domain::Summer => [104.0, 116.0, 66.0],
            Domain::Autumn => [150.0, 132.0, 84.0],
        };
        if depth > 0.0 {
            let ripple = 0.025 * value_noise(self.tex ^ 0x1A, x * 0.8, y * 0.8);
            let deep = 1.0 - 0.2 * smoothstep(0.0, 40.0, depth);
            let w = scale(look::water(self.domain), (deep + ripple) as f32);
            mix(reeds, w, edge(depth, g.max(0.5)))
        } else if depth > -7.0 {
            let tex = value_noise(self.tex ^ 0x1B, x * 2.5, y * 2.5);
            let r = scale(reeds, (1.0 + 0.12 * tex) as f32);
            mix(
                r,
                self.grass_tex(wet_grass, x, y),
                smoothstep(-5.0, -7.0, depth) as f32,
            )
        } else {
            self.grass_tex(wet_grass, x, y)
        }
    }

    fn canopy(&self, d: &District, x: f64, y: f64) -> (Rgb, bool) {
        let cell = FOREST_CROWN_CELL_M;
        let (ix, iy) = ((x / cell).floor() as i64, (y / cell).floor() as i64);
        let conifer_share = unit(d.id.rotate_left(33));
        let mut best: Option<(f64, [f64; 3], u64)> = None;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let h = hash2(self.tex ^ 0xF0, ix + dx, iy + dy);
                let sx = ((ix + dx) as f64 + 0.1 + 0.8 * unit(h)) * cell;
                let sy = ((iy + dy) as f64 + 0.1 + 0.8 * unit(h.rotate_left(17))) * cell;
                let r = cell * (0.55 + 0.35 * unit(h.rotate_left(29)));
                let (ddx, ddy) = (x - sx, y - sy);
                let rho2 = (ddx * ddx + ddy * ddy) / (r * r);
                if rho2 < 1.0 {
                    let z = (1.0 - rho2).sqrt();
                    let top = (0.75 + 0.25 * unit(h.rotate_left(41))) * (0.6 + 0.4 * z);
                    if best.is_none_or(|b| top > b.0) {
                        let n = [ddx / r, ddy / r, z.max(0.05)];
                        best = Some((top, n, h));
                    }
                }
            }
        }
        let Some((top, n, h)) = best else {
            return (scale(look::conifer(self.domain), 0.45), true);
        };
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let lit = self.sun.lambert([n[0] / len, n[1] / len, n[2] / len]);
        let stand =
            0.5 + 0.6 * fbm(d.id ^ 0x57, x, y, 35.0, 2) + 0.25 * (unit(h.rotate_left(7)) - 0.5);
        let base = if unit(h.rotate_left(3)) < conifer_share {
            look::conifer(self.domain)
        } else {
            look::deciduous(self.domain, stand.clamp(0.0, 0.999))
        };
        let clumps = 1.0
            + 0.14 * value_noise(self.tex ^ 0xF1, x * 2.2, y * 2.2)
            + 0.06 * fbm(d.id, x, y, 25.0, 2);
        let k = lit * clumps * (0.7 + 0.3 * top);
        (scale(base, k as f32), true)
    }

    // ---- roads and the river -----------------------------------------------

    fn lines(&self, mut col: Rgb, x: f64, y: f64, g: f64) -> Rgb {
        let p = [x, y];
        let mut near: [(u32, f64, f64); MAX_LINES_PER_PIXEL] =
            [(u32::MAX, f64::INFINITY, 0.0); MAX_LINES_PER_PIXEL];
        let mut n = 0;
        for &si in self.layout.line_index.query(p) {
            let s = &self.layout.segments[si as usize];
            let (dist, t) = segment_distance(p, s.a, s.b);
            let arc = s.s0 + t * s.len;
            match near[..n].iter_mut().find(|e| e.0 == s.line) {
                Some(e) if dist < e.1 => {
                    e.1 = dist;
                    e.2 = arc;
                }
                Some(_) => {}
                None if n < MAX_LINES_PER_PIXEL => {
                    near[n] = (s.line, dist, arc);
                    n += 1;
                }
                None => {}
            }
        }
        if n == 0 {
            return col;
        }
        let order = |k: LineKind| match k {
            LineKind::River => 0,
            LineKind::Track => 1,
            LineKind::Local => 2,
            LineKind::Main => 3,
        };
        let near = &mut near[..n];
        near.sort_by_key(|e| order(self.layout.lines[e.0 as usize].kind));
        for &(li, dist, arc) in near.iter() {
            let line = &self.layout.lines[li as usize];
            let half = line.width_m / 2.0;
            match line.kind {
                LineKind::River => {
                    let bank = [112.0, 104.0, 78.0];
                    if dist < half + 2.5 + g {
                        col = mix(
                            col,
                            self.grass_tex(bank, x, y),
                            0.6 * edge(half + 2.5 - dist, g),
                        );
                    }
                    if dist < half + g {
                        let depth = 1.0 - 0.25 * (1.0 - (dist / half).min(1.0));
                        let ripple = 0.03 * value_noise(self.tex ^ 0x2A, x * 0.9, y * 0.9);
                        let w = scale(look::water(self.domain), (depth + ripple) as f32);
                        col = mix(col, w, edge(half - dist, g));
                    }
                }
                LineKind::Track => {
                    let wobble = 0.25 * value_noise(line.seed, arc * 0.3, 0.0);
                    let h2 = half + wobble;
                    if dist < h2 + g {
                        let soil = match self.domain {
                            Domain::Summer => [160.0, 142.0, 112.0],
                            Domain::Autumn => [124.0, 106.0, 84.0],
                        };
                        let grass = look::verge_grass(self.domain);
                        let rut = band(dist, 0.8, 0.55, g);
                        let centre = band(dist, 0.0, 0.7, g) + band(-dist, 0.0, 0.7, g);
                        let worn = mix(soil, grass, 0.45);
                        let mut c = mix(worn, soil, rut);
                        c = mix(c, scale(grass, 0.95), centre.min(1.0) * 0.8);
                        let fine = value_noise(self.tex ^ 0x3B, x * 2.0, y * 2.0);
                        c = scale(c, (1.0 + 0.08 * fine) as f32);
                        col = mix(col, c, edge(h2 - dist, g));
                    }
                }
                LineKind::Local | LineKind::Main => {
                    let main = line.kind == LineKind::Main;
                    let verge_out = half + VERGE_M;
                    if dist < verge_out + g {
                        let gravel = [138.0, 134.0, 118.0];
                        let v =
                            self.grass_tex(mix(look::verge_grass(self.domain), gravel, 0.4), x, y);
                        col = mix(col, v, edge(verge_out - dist, g) * 0.8);
                    }
                    let crumble = if main {
                        0.0
                    } else {
                        0.2 * value_noise(line.seed, arc * 0.5, 0.0)
                    };
                    let h2 = half + crumble;
                    if dist < h2 + g {
                        let base: Rgb = if main {
                            [80.0, 82.0, 86.0]
                        } else {
                            [100.0, 100.0, 100.0]
                        };
                        let wear = 0.05 * fbm(self.tex ^ 0x4C, x, y, 3.0, 2)
                            + 0.04 * value_noise(self.tex ^ 0x4D, x * 2.5, y * 2.5);
                        let patchy = smoothstep(0.35, 0.45, fbm(line.seed, x, y, 9.0, 2));
                        let mut c = scale(base, (1.0 + wear) as f32);
                        c = mix(c, scale(c, 0.8), patchy as f32 * 0.6);
                        if main {
                            let paint = [222.0, 222.0, 214.0];
                            let edge_line = band(dist, half - 0.4, 0.15, g);
                            let dash_on = (arc.rem_euclid(12.0)) < 4.0;
                            let centre = if dash_on {
                                band(dist, 0.0, 0.15, g) + band(-dist, 0.0, 0.15, g)
                            } else {
                                0.0
                            };
                            c = mix(c, paint, (edge_line + centre).min(1.0));
                        }
                        col = mix(col, c, edge(h2 - dist, g));
                    }
                }
            }
        }
        col
    }

    // ---- objects ------------------------------------------------------------

    fn yard(&self, b: &Building, p: [f64; 2]) -> Rgb {
        let l = b.shape.local(p);
        let joints = periodic_dist(l[0], 6.0, 0.0).min(periodic_dist(l[1], 6.0, 0.0));
        let stain = smoothstep(0.3, 0.6, fbm(b.seed, p[0], p[1], 7.0, 2));
        let fine = value_noise(b.seed, p[0] * 2.0, p[1] * 2.0);
        let mut c = scale(b.colour, (1.0 + 0.05 * fine) as f32);
        c = mix(c, scale(c, 0.75), stain as f32 * 0.5);
        if joints < 0.08 {
            c = scale(c, 0.85);
        }
        c
    }

    fn roof(&self, b: &Building, p: [f64; 2], g: f64) -> Rgb {
        let l = b.shape.local(p);
        let u = b.shape.u;
        let v = [-u[1], u[0]];
        // Ridge runs along local x.
        let (x, y, hx, hy, xdir, ydir) = if b.ridge_along {
            (l[0], l[1], b.shape.hl, b.shape.hw, u, v)
        } else {
            (l[1], l[0], b.shape.hw, b.shape.hl, v, u)
        };
        let slope = if hy > 0.0 { b.rise_m / hy } else { 0.0 };
        let (nx, ny) = match b.roof {
            RoofKind::Flat => (0.0, 0.0),
            RoofKind::Gable => (0.0, y.signum() * slope),
            RoofKind::Hip => {
                if hx - x.abs() < hy - y.abs() {
                    (x.signum() * slope, 0.0)
                } else {
                    (0.0, y.signum() * slope)
                }
            }
        };
        let n = [
            nx * xdir[0] + ny * ydir[0],
            nx * xdir[1] + ny * ydir[1],
            1.0,
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
        let n = [n[0] / len, n[1] / len, n[2] / len];
        let lit = self.sun.lambert(n);
        let fine = value_noise(b.seed, p[0] * 2.4, p[1] * 2.4);
        let mut c = scale(b.colour, (lit * (1.0 + 0.04 * fine)) as f32);
        match b.roof {
            RoofKind::Flat => {
                let sky = periodic_dist(x, 7.0, 3.5);
                c = mix(c, [176.0, 188.0, 196.0], band(sky, 0.0, 1.2, g));
                let blotch = fbm(b.seed, p[0], p[1], 5.0, 2);
                c = scale(c, (1.0 + 0.05 * blotch) as f32);
            }
            _ => {
                // Ridge and hips catch the light; eaves are a dark line.
                let ridge = band(y, 0.0, 0.3, g);
                c = mix(c, scale(c, 1.15), ridge * 0.6);
                if b.solar_panels
                    && n[1] > 0.05
                    && x.abs() < hx - 1.0
                    && y.abs() > 0.6
                    && y.abs() < hy - 0.5
                {
                    let grid = band(periodic_dist(x, 1.05, 0.0), 0.0, 0.06, g)
                        + band(periodic_dist(y, 1.7, 0.0), 0.0, 0.06, g);
                    let panel = scale([34.0, 42.0, 70.0], lit as f32);
                    c = mix(panel, [96.0, 100.0, 116.0], grid.min(1.0));
                }
                let ch = unit(b.seed.rotate_left(9));
                let (cx, cy) = ((ch - 0.5) * hx, 0.7 * (if ch > 0.5 { 1.0 } else { -1.0 }));
                if (x - cx).abs() < 0.4 && (y - cy).abs() < 0.4 {
                    c = [72.0, 66.0, 62.0];
                }
            }
        }
        let sdf = b.shape.sdf(p);
        mix(c, scale(c, 0.7), band(sdf, -0.15, 0.3, g))
    }

    fn car(&self, car: &Car, p: [f64; 2], g: f64) -> Option<(Rgb, f32)> {
        let s = &car.shape;
        let l = s.local(p);
        // Rounded-box distance with corner radius 0.35 m.
        let rr = 0.35;
        let q = [l[0].abs() - (s.hl - rr), l[1].abs() - (s.hw - rr)];
        let sdf = q[0].max(0.0).hypot(q[1].max(0.0)) + q[0].max(q[1]).min(0.0) - rr;
        if sdf > g {
            return None;
        }
        let xn = l[0] / s.hl;
        let glass = [36.0, 40.0, 46.0];
        let mut c = scale(car.colour, self.sun.lambert([0.0, 0.0, 1.0]) as f32);
        let w = 1.0 - band(l[1].abs(), s.hw, 0.3, g);
        if (0.18..0.48).contains(&xn) || (-0.8..-0.58).contains(&xn) {
            c = mix(c, glass, 0.85 * w);
        } else if (-0.58..0.18).contains(&xn) {
            c = scale(c, 1.06);
        }
        Some((c, edge(-sdf, g)))
    }

    fn crown(&self, t: &Tree, p: [f64; 2], g: f64) -> Option<(Rgb, f32)> {
        let (dx, dy) = (p[0] - t.c[0], p[1] - t.c[1]);
        let dist = dx.hypot(dy);
        let r0 = t.radius_m;
        if dist > r0 * 1.2 + g {
            return None;
        }
        let lump = 0.14 * value_noise(t.seed, dx / r0 * 2.0 + 5.0, dy / r0 * 2.0 + 5.0);
        let r = r0 * (1.0 + lump);
        let a = edge(r - dist, g);
        if a <= 0.0 {
            return None;
        }
        let rho = (dist / r).min(1.0);
        let z = (1.0 - rho * rho).sqrt();
        let n = match t.kind {
            TreeKind::Conifer => {
                let k = if dist > 1e-9 { 1.0 / dist } else { 0.0 };
                [dx * k * 0.8, dy * k * 0.8, 0.6]
            }
            _ => [dx / r, dy / r, z.max(0.1)],
        };
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let lit = self.sun.lambert([n[0] / len, n[1] / len, n[2] / len]);
        let bare = self.domain == Domain::Autumn
            && t.kind != TreeKind::Conifer
            && unit(t.seed.rotate_left(13)) > 0.85;
        let base = match t.kind {
            TreeKind::Conifer => look::conifer(self.domain),
            TreeKind::Fruit => scale(look::deciduous(self.domain, unit(t.seed)), 1.08),
            TreeKind::Shrub => scale(look::deciduous(self.domain, unit(t.seed)), 1.02),
            TreeKind::Deciduous => look::deciduous(self.domain, unit(t.seed)),
        };
        let clumps = 1.0 + 0.16 * value_noise(t.seed ^ 0xC1, p[0] * 2.2, p[1] * 2.2);
        let mut c = scale(base, (lit * clumps * (0.75 + 0.25 * z)) as f32);
        let mut alpha = a;
        if bare {
            c = scale([118.0, 102.0, 86.0], lit as f32);
            alpha *= 0.55;
        }
        Some((c, alpha))
    }

    /// Whether the ray from ground point `p` towards the sun passes through the
    /// building.
    fn building_shadow(&self, b: &Building, p: [f64; 2]) -> bool {
        let Some((t0, t1)) = ray_box(&b.shape, p, self.sun.toward) else {
            return false;
        };
        let te = self.sun.tan_elevation;
        (0..4).any(|k| {
            let t = t0 + (t1 - t0) * f64::from(k) / 3.0;
            let q = [p[0] + self.sun.toward[0] * t, p[1] + self.sun.toward[1] * t];
            t * te < roof_height(b, q)
        })
    }

    fn box_shadow(&self, car: &Car, p: [f64; 2]) -> bool {
        ray_box(&car.shape, p, self.sun.toward)
            .is_some_and(|(t0, _)| t0 * self.sun.tan_elevation < CAR_HEIGHT_M)
    }

    /// Shadow strength in [0, 1] of a tree's crown (an ellipsoid) at ground point `p`.
    fn tree_shadow(&self, t: &Tree, p: [f64; 2]) -> f32 {
        let r = t.radius_m;
        let rv = match t.kind {
            TreeKind::Conifer => r * 2.2,
            _ => r * 0.85,
        };
        let zc = (t.height_m - rv).max(rv * 0.5);
        // Scale z so that the crown becomes a sphere of radius r.
        let k = r / rv;
        let dvec = [
            self.sun.toward[0],
            self.sun.toward[1],
            self.sun.tan_elevation * k,
        ];
        let oc = [p[0] - t.c[0], p[1] - t.c[1], -zc * k];
        let a = dvec[0] * dvec[0] + dvec[1] * dvec[1] + dvec[2] * dvec[2];
        let bq = oc[0] * dvec[0] + oc[1] * dvec[1] + oc[2] * dvec[2];
        let tstar = -bq / a;
        if tstar <= 0.0 {
            return 0.0;
        }
        let c2 = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2];
        let dmin = (c2 - bq * bq / a).max(0.0).sqrt();
        let porosity = if t.kind == TreeKind::Conifer {
            0.9
        } else {
            0.8
        };
        (smoothstep(r, 0.8 * r, dmin) * porosity) as f32
    }

    fn forest_edge_shadow(&self, p: [f64; 2]) -> f32 {
        if !self.data.gate.near(p) {
            return 0.0;
        }
        let land = &self.layout.land;
        let te = self.sun.tan_elevation;
        let reach = FOREST_HEIGHT_M / te;
        let canopy_at = |t: f64| {
            let q = [p[0] + self.sun.toward[0] * t, p[1] + self.sun.toward[1] * t];
            land.is_canopy(&land.district_at(q[0], q[1]), q[0], q[1])
        };
        let steps = ((reach / FOREST_SHADOW_STEP_M).ceil() as usize).clamp(3, 24);
        let step = reach / steps as f64;
        for k in 1..=steps {
            let t = step * k as f64;
            if canopy_at(t) {
                // Refine where the ray enters the canopy, then shade softly towards
                // the shadow's far end (crowns are rounded, not a wall).
                let (mut lo, mut hi) = (t - step, t);
                for _ in 0..FOREST_SHADOW_REFINE {
                    let mid = 0.5 * (lo + hi);
                    if canopy_at(mid) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                let q = [
                    p[0] + self.sun.toward[0] * hi,
                    p[1] + self.sun.toward[1] * hi,
                ];
                let hq = FOREST_HEIGHT_M
                    * (0.85 + 0.15 * value_noise(self.tex ^ 0xF5, q[0] / 5.0, q[1] / 5.0));
                return (0.9 * smoothstep(hq, hq - 3.0, hi * te)) as f32;
            }
        }
        0.0
    }
}

/// Ray `p + t·dir` (t ≥ 0) against an oriented rectangle: the entry and exit
/// parameters, or `None` when the ray misses.
fn ray_box(o: &super::shapes::Obb, p: [f64; 2], dir: [f64; 2]) -> Option<(f64, f64)> {
    let l = o.local(p);
    let dl = [
        dir[0] * o.u[0] + dir[1] * o.u[1],
        -dir[0] * o.u[1] + dir[1] * o.u[0],
    ];
    let half = [o.hl, o.hw];
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..2 {
        if dl[k].abs() < 1e-12 {
            if l[k].abs() > half[k] {
                return None;
            }
        } else {
            let a = (-half[k] - l[k]) / dl[k];
            let b = (half[k] - l[k]) / dl[k];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t1 > t0).then_some((t0, t1))
}

/// Roof height of a building above ground at scene point `q`, metres.
fn roof_height(b: &Building, q: [f64; 2]) -> f64 {
    let l = b.shape.local(q);
    let (x, y, hx, hy) = if b.ridge_along {
        (l[0], l[1], b.shape.hl, b.shape.hw)
    } else {
        (l[1], l[0], b.shape.hw, b.shape.hl)
    };
    let f = match b.roof {
        RoofKind::Flat => 0.0,
        RoofKind::Gable => 1.0 - y.abs() / hy,
        RoofKind::Hip => ((hy - y.abs()) / hy).min((hx - x.abs()) / hy),
    };
    b.eaves_m + b.rise_m * f.clamp(0.0, 1.0)
}

/// Grass on a share `grass_share` of parcels (by their id), fallow on the rest.
fn grass_or_fallow(id: u64, grass_share: f64) -> Crop {
    if unit(id.rotate_left(2)) < grass_share {
        Crop::Grass
    } else {
        Crop::Fallow
    }
}
