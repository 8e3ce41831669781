//! The vector layout of a scene — roads, river, buildings, trees and cars — built
//! once per seed; every appearance domain renders this same layout.

use super::index::BucketGrid;
use super::landcover::{DistrictKind, LandModel, DISTRICT_CELL_M};
use super::noise::{derive, fbm};
use super::shapes::{segment_distance, Obb};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Roads and the river reach this far past the scene edges, so that they leave the
/// scene instead of ending inside it.
const EDGE_MARGIN_M: f64 = 80.0;
/// Step of the random walks that trace roads and rivers, metres.
const WALK_STEP_M: f64 = 6.0;
/// Cell of the rendering index of linear features, metres.
const LINE_INDEX_CELL_M: f64 = 16.0;
/// Cell of the generation-time neighbour grids, metres.
const GEN_CELL_M: f64 = 32.0;
/// Grass verge beside a paved road, metres.
pub const VERGE_M: f64 = 1.5;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LineKind {
    Main,
    Local,
    Track,
    River,
}

/// A road or river centre line.
#[derive(Clone, Debug)]
pub struct Line {
    pub kind: LineKind,
    pub width_m: f64,
    pub points: Vec<[f64; 2]>,
    pub seed: u64,
}

/// One straight piece of a [`Line`], with arc length for dashed markings.
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub line: u32,
    /// Arc length along the line at `a`, metres.
    pub s0: f64,
    pub len: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoofKind {
    Gable,
    Hip,
    Flat,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuildingKind {
    House,
    Barn,
    Hall,
    /// Paved yard: drawn on the ground, casts no shadow.
    Yard,
}

#[derive(Clone, Copy, Debug)]
pub struct Building {
    pub kind: BuildingKind,
    pub shape: Obb,
    /// Roof ridge along the long axis (`true`) or the short one.
    pub ridge_along: bool,
    pub roof: RoofKind,
    pub eaves_m: f64,
    /// Height of the ridge above the eaves, metres.
    pub rise_m: f64,
    pub colour: [f32; 3],
    pub solar_panels: bool,
    pub seed: u64,
}

impl Building {
    pub fn top_m(&self) -> f64 {
        self.eaves_m + self.rise_m
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TreeKind {
    Deciduous,
    Conifer,
    Fruit,
    Shrub,
}

#[derive(Clone, Copy, Debug)]
pub struct Tree {
    pub kind: TreeKind,
    pub c: [f64; 2],
    pub radius_m: f64,
    pub height_m: f64,
    pub seed: u64,
}

/// A car; `domains` is a bit set over [`super::Domain::index`] of the domains it
/// appears in (moving cars differ between domains, parked ones mostly stay).
#[derive(Clone, Copy, Debug)]
pub struct Car {
    pub shape: Obb,
    pub colour: [f32; 3],
    pub domains: u8,
}

/// Everything placed in a scene, in scene metres (x east, y south from the top-left
/// corner).
#[derive(Clone, Debug)]
pub struct Layout {
    pub width_m: f64,
    pub height_m: f64,
    pub land: LandModel,
    pub lines: Vec<Line>,
    pub segments: Vec<Segment>,
    pub line_index: BucketGrid,
    pub buildings: Vec<Building>,
    pub trees: Vec<Tree>,
    pub cars: Vec<Car>,
}

/// Segments indexed on a coarse hash grid while the layout grows.
struct SegmentSet {
    segs: Vec<(Segment, f64)>,
    cells: HashMap<(i64, i64), Vec<u32>>,
}

impl SegmentSet {
    fn new() -> Self {
        Self {
            segs: Vec::new(),
            cells: HashMap::new(),
        }
    }

    fn add_line(&mut self, idx: u32, line: &Line) {
        let mut s = 0.0;
        for w in line.points.windows(2) {
            let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let seg = Segment {
                a: w[0],
                b: w[1],
                line: idx,
                s0: s,
                len,
            };
            s += len;
            let id = self.segs.len() as u32;
            self.segs.push((seg, line.width_m / 2.0));
            let lo = [w[0][0].min(w[1][0]), w[0][1].min(w[1][1])];
            let hi = [w[0][0].max(w[1][0]), w[0][1].max(w[1][1])];
            for cy in (lo[1] / GEN_CELL_M).floor() as i64..=(hi[1] / GEN_CELL_M).floor() as i64 {
                for cx in (lo[0] / GEN_CELL_M).floor() as i64..=(hi[0] / GEN_CELL_M).floor() as i64
                {
                    self.cells.entry((cx, cy)).or_default().push(id);
                }
            }
        }
    }

    /// Clearance from `p` to the nearest paved edge (distance minus half width)
    /// within `radius`, the segment, and the closest point, skipping line `skip`.
    fn nearest(
        &self,
        p: [f64; 2],
        radius: f64,
        skip: Option<u32>,
    ) -> Option<(f64, usize, [f64; 2])> {
        let mut best: Option<(f64, usize, [f64; 2])> = None;
        let (c0, c1) = (
            ((p[0] - radius) / GEN_CELL_M).floor() as i64,
            ((p[0] + radius) / GEN_CELL_M).floor() as i64,
        );
        let (r0, r1) = (
            ((p[1] - radius) / GEN_CELL_M).floor() as i64,
            ((p[1] + radius) / GEN_CELL_M).floor() as i64,
        );
        for cy in r0..=r1 {
            for cx in c0..=c1 {
                let Some(ids) = self.cells.get(&(cx, cy)) else {
                    continue;
                };
                for &id in ids {
                    let (seg, half) = &self.segs[id as usize];
                    if Some(seg.line) == skip {
                        continue;
                    }
                    let (d, t) = segment_distance(p, seg.a, seg.b);
                    let clear = d - half;
                    if clear <= radius && best.is_none_or(|b| clear < b.0) {
                        let q = [
                            seg.a[0] + t * (seg.b[0] - seg.a[0]),
                            seg.a[1] + t * (seg.b[1] - seg.a[1]),
                        ];
                        best = Some((clear, id as usize, q));
                    }
                }
            }
        }
        best
    }
}

/// Objects indexed on a coarse hash grid while the layout grows.
struct ObbSet {
    shapes: Vec<Obb>,
    cells: HashMap<(i64, i64), Vec<u32>>,
}

impl ObbSet {
    fn new() -> Self {
        Self {
            shapes: Vec::new(),
            cells: HashMap::new(),
        }
    }

    fn cells_of(lo: [f64; 2], hi: [f64; 2]) -> impl Iterator<Item = (i64, i64)> {
        let (c0, c1) = (
            (lo[0] / GEN_CELL_M).floor() as i64,
            (hi[0] / GEN_CELL_M).floor() as i64,
        );
        let (r0, r1) = (
            (lo[1] / GEN_CELL_M).floor() as i64,
            (hi[1] / GEN_CELL_M).floor() as i64,
        );
        (r0..=r1).flat_map(move |r| (c0..=c1).map(move |c| (c, r)))
    }

    fn overlaps(&self, o: &Obb, margin: f64) -> bool {
        let (lo, hi) = o.bbox();
        let lo = [lo[0] - margin, lo[1] - margin];
        let hi = [hi[0] + margin, hi[1] + margin];
        Self::cells_of(lo, hi).any(|cell| {
            self.cells.get(&cell).is_some_and(|ids| {
                ids.iter()
                    .any(|&i| self.shapes[i as usize].overlaps(o, margin))
            })
        })
    }

    fn add(&mut self, o: Obb) {
        let id = self.shapes.len() as u32;
        let (lo, hi) = o.bbox();
        for cell in Self::cells_of(lo, hi) {
            self.cells.entry(cell).or_default().push(id);
        }
        self.shapes.push(o);
    }
}

struct Builder {
    w: f64,
    h: f64,
    seed: u64,
    rng: StdRng,
    land: LandModel,
    lines: Vec<Line>,
    segs: SegmentSet,
    buildings: Vec<Building>,
    solid: ObbSet,
    trees: Vec<Tree>,
    cars: Vec<Car>,
}

fn dir(a: f64) -> [f64; 2] {
    [a.cos(), a.sin()]
}

fn add(p: [f64; 2], d: [f64; 2], k: f64) -> [f64; 2] {
    [p[0] + d[0] * k, p[1] + d[1] * k]
}

/// The right-hand normal of a direction on a north-up map drawn with y down.
fn right_of(d: [f64; 2]) -> [f64; 2] {
    [-d[1], d[0]]
}

fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// How a random walk (road, river) steers.
struct Walk {
    start: [f64; 2],
    heading: f64,
    aim: Option<[f64; 2]>,
    max_len: f64,
    /// Amplitude (radians) and wavelength (metres) of the meander.
    wiggle: (f64, f64),
    seed: u64,
    /// Join the first other road closer than this (after a short run), if set.
    join_within: Option<f64>,
}

impl Builder {
    fn inside(&self, p: [f64; 2], margin: f64) -> bool {
        p[0] >= -margin && p[1] >= -margin && p[0] <= self.w + margin && p[1] <= self.h + margin
    }

    fn walk(&self, spec: &Walk, stop: &dyn Fn(&Builder, [f64; 2]) -> bool) -> Vec<[f64; 2]> {
        let mut pts = vec![spec.start];
        let mut p = spec.start;
        let mut heading = spec.heading;
        let mut s = 0.0;
        while s < spec.max_len {
            let base = match spec.aim {
                Some(t) => {
                    let want = (t[1] - p[1]).atan2(t[0] - p[0]);
                    // Turn towards the aim at a bounded rate: smooth curves, no kinks.
                    heading + wrap_angle(want - heading).clamp(-0.06, 0.06)
                }
                None => heading,
            };
            heading = base;
            let wig = spec.wiggle.0 * fbm(spec.seed, s, 0.5, spec.wiggle.1, 2);
            let step_dir = heading + wig;
            p = add(p, dir(step_dir), WALK_STEP_M);
            s += WALK_STEP_M;
            pts.push(p);
            if !self.inside(p, EDGE_MARGIN_M) || stop(self, p) {
                break;
            }
            if let Some(t) = spec.aim {
                if (t[0] - p[0]).hypot(t[1] - p[1]) < WALK_STEP_M {
                    break;
                }
            }
            if let Some(j) = spec.join_within {
                if s > 40.0 {
                    if let Some((_, _, q)) = self.segs.nearest(p, j, None) {
                        pts.push(q);
                        break;
                    }
                }
            }
        }
        simplify(&pts)
    }

    fn push_line(&mut self, kind: LineKind, width_m: f64, points: Vec<[f64; 2]>) {
        if points.len() < 2 {
            return;
        }
        let line = Line {
            kind,
            width_m,
            points,
            seed: self.rng.random(),
        };
        let idx = self.lines.len() as u32;
        self.segs.add_line(idx, &line);
        self.lines.push(line);
    }

    fn edge_point(&mut self, side: u32) -> [f64; 2] {
        let t = self.rng.random_range(0.15..0.85);
        let m = EDGE_MARGIN_M - 10.0;
        match side % 4 {
            0 => [-m, t * self.h],
            1 => [self.w + m, t * self.h],
            2 => [t * self.w, -m],
            _ => [t * self.w, self.h + m],
        }
    }

    fn main_roads(&mut self) {
        let size_km = (self.w * self.h).sqrt() / 1000.0;
        let n = (2.0 * size_km).round().max(1.0) as u32;
        for i in 0..n {
            let side = if i % 2 == 0 { 0 } else { 2 };
            let (side, other) = if self.rng.random_bool(0.5) {
                (side, side + 1)
            } else {
                (side + 1, side)
            };
            let a = self.edge_point(side);
            let b = self.edge_point(other);
            let spec = Walk {
                start: a,
                heading: (b[1] - a[1]).atan2(b[0] - a[0]),
                aim: Some(b),
                max_len: 4.0 * (self.w + self.h),
                wiggle: (0.35, 700.0),
                seed: self.rng.random(),
                join_within: None,
            };
            let pts = self.walk(&spec, &|_, _| false);
            let width = self.rng.random_range(6.5..8.0);
            self.push_line(LineKind::Main, width, pts);
        }
    }

    fn local_roads(&mut self) {
        let parents: Vec<u32> = (0..self.lines.len() as u32).collect();
        for (level, prob) in [(0, 0.75), (1, 0.35)] {
            let current: Vec<u32> = if level == 0 {
                parents.clone()
            } else {
                (parents.len() as u32..self.lines.len() as u32).collect()
            };
            for li in current {
                let line = self.lines[li as usize].clone();
                let mut s_next = self.rng.random_range(80.0..300.0);
                let mut s = 0.0;
                for w in line.points.windows(2) {
                    let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                    while s_next < s + len {
                        let t = (s_next - s) / len;
                        let p = [
                            w[0][0] + t * (w[1][0] - w[0][0]),
                            w[0][1] + t * (w[1][1] - w[0][1]),
                        ];
                        s_next += self.rng.random_range(250.0..500.0);
                        if !self.inside(p, -20.0) || !self.rng.random_bool(prob) {
                            continue;
                        }
                        let along = (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]);
                        let side = if self.rng.random_bool(0.5) {
                            FRAC_PI_2
                        } else {
                            -FRAC_PI_2
                        };
                        let heading = along + side + self.rng.random_range(-0.35..0.35);
                        let start = add(p, dir(heading), line.width_m / 2.0);
                        let spec = Walk {
                            start,
                            heading,
                            aim: None,
                            max_len: self.rng.random_range(200.0..700.0),
                            wiggle: (0.45, 320.0),
                            seed: self.rng.random(),
                            join_within: Some(4.0),
                        };
                        let pts = self.walk(&spec, &|_, _| false);
                        let mut pts2 = vec![p];
                        pts2.extend(pts);
                        let width = self.rng.random_range(4.5..5.8);
                        self.push_line(LineKind::Local, width, pts2);
                    }
                    s += len;
                }
            }
        }
    }

    /// Interior district sites of the scene (cell, site).
    fn interior_sites(&self) -> Vec<((i64, i64), [f64; 2])> {
        self.land
            .sites_in([0.0, 0.0], [self.w, self.h])
            .into_iter()
            .filter(|(_, s)| self.inside(*s, -30.0))
            .collect()
    }

    /// Makes sure the scene has a village, a forest and a lake (the hard uniform
    /// area) whenever it is large enough to hold several districts.
    fn ensure_variety(&mut self) {
        let sites = self.interior_sites();
        if sites.len() < 4 {
            return;
        }
        let mut taken: Vec<(i64, i64)> = Vec::new();
        for kind in [
            DistrictKind::Village,
            DistrictKind::Forest,
            DistrictKind::Lake,
        ] {
            if sites
                .iter()
                .any(|(c, _)| self.land.kind_of_cell(*c) == kind)
            {
                continue;
            }
            let free: Vec<_> = sites
                .iter()
                .filter(|(c, _)| {
                    !taken.contains(c)
                        && !matches!(
                            self.land.kind_of_cell(*c),
                            DistrictKind::Village | DistrictKind::Forest | DistrictKind::Lake
                        )
                })
                .collect();
            if free.is_empty() {
                continue;
            }
            let pick = free[self.rng.random_range(0..free.len())].0;
            self.land.set_kind(pick, kind);
            taken.push(pick);
        }
    }

    fn village_streets(&mut self) {
        for (cell, site) in self
            .land
            .sites_in([-100.0, -100.0], [self.w + 100.0, self.h + 100.0])
        {
            if self.land.kind_of_cell(cell) != DistrictKind::Village {
                continue;
            }
            let near = self.segs.nearest(site, 400.0, None);
            if let Some((d, _, q)) = near {
                if d > 25.0 {
                    let spec = Walk {
                        start: q,
                        heading: (site[1] - q[1]).atan2(site[0] - q[0]),
                        aim: Some(site),
                        max_len: d + 50.0,
                        wiggle: (0.2, 200.0),
                        seed: self.rng.random(),
                        join_within: None,
                    };
                    let pts = self.walk(&spec, &|_, _| false);
                    self.push_line(LineKind::Local, 5.0, pts);
                }
            }
            // A through street across the village centre, with side streets off it.
            let heading = self.rng.random_range(0.0..PI);
            for h in [heading, heading + PI] {
                let spec = Walk {
                    start: site,
                    heading: h,
                    aim: None,
                    max_len: self.rng.random_range(110.0..200.0),
                    wiggle: (0.25, 150.0),
                    seed: self.rng.random(),
                    join_within: Some(3.0),
                };
                let pts = self.walk(&spec, &|_, _| false);
                self.push_line(LineKind::Local, 4.8, pts.clone());
                let mut s_next = self.rng.random_range(30.0..60.0);
                let mut s = 0.0;
                for w in pts.windows(2) {
                    let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                    if s + len >= s_next {
                        s_next += self.rng.random_range(55.0..85.0);
                        let along = (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]);
                        let side = if self.rng.random_bool(0.5) {
                            FRAC_PI_2
                        } else {
                            -FRAC_PI_2
                        };
                        let spec = Walk {
                            start: w[1],
                            heading: along + side + self.rng.random_range(-0.2..0.2),
                            aim: None,
                            max_len: self.rng.random_range(50.0..120.0),
                            wiggle: (0.2, 120.0),
                            seed: self.rng.random(),
                            join_within: Some(3.0),
                        };
                        let mut side_pts = vec![w[1]];
                        side_pts.extend(self.walk(&spec, &|_, _| false).into_iter().skip(1));
                        self.push_line(LineKind::Local, 4.2, side_pts);
                    }
                    s += len;
                }
            }
        }
    }

    fn tracks(&mut self) {
        for (cell, site) in self
            .land
            .sites_in([-100.0, -100.0], [self.w + 100.0, self.h + 100.0])
        {
            let kind = self.land.kind_of_cell(cell);
            if !matches!(
                kind,
                DistrictKind::StripFarm | DistrictKind::LargeFarm | DistrictKind::Meadow
            ) {
                continue;
            }
            if !self.rng.random_bool(0.85) {
                continue;
            }
            let d = self.land.district_at(site[0], site[1]);
            // Tracks cross the strips, giving every field an access at its end.
            let heading = d.angle + FRAC_PI_2;
            let offset = self.rng.random_range(-60.0..60.0);
            let start = add(site, dir(d.angle), offset);
            let id = d.id;
            for h in [heading, heading + PI] {
                let spec = Walk {
                    start,
                    heading: h,
                    aim: None,
                    max_len: 350.0,
                    wiggle: (0.06, 300.0),
                    seed: self.rng.random(),
                    join_within: Some(2.0),
                };
                let pts = self.walk(&spec, &move |b, p| b.land.district_at(p[0], p[1]).id != id);
                let width = self.rng.random_range(2.6..3.4);
                self.push_line(LineKind::Track, width, pts);
            }
        }
    }

    fn river(&mut self) {
        if !self.rng.random_bool(0.7) {
            return;
        }
        let side = self.rng.random_range(0..4);
        let a = self.edge_point(side);
        let b = self.edge_point(side ^ 1);
        let spec = Walk {
            start: a,
            heading: (b[1] - a[1]).atan2(b[0] - a[0]),
            aim: Some(b),
            max_len: 4.0 * (self.w + self.h),
            wiggle: (0.9, 380.0),
            seed: self.rng.random(),
            join_within: None,
        };
        let pts = self.walk(&spec, &|_, _| false);
        let width = self.rng.random_range(9.0..20.0);
        self.push_line(LineKind::River, width, pts);
    }

    fn in_water(&self, p: [f64; 2]) -> bool {
        let d = self.land.district_at(p[0], p[1]);
        self.land.lake_depth_m(&d, p[0], p[1]) > -4.0
    }

    /// Whether a building footprint is clear of roads, the river, water and other
    /// buildings.
    fn site_free(&self, o: &Obb, margin: f64) -> bool {
        if !self.inside(o.c, 20.0) {
            return false;
        }
        let mut pts = o.corners().to_vec();
        pts.push(o.c);
        for p in &pts {
            if self
                .segs
                .nearest(*p, margin + 2.0, None)
                .is_some_and(|(d, _, _)| d < margin + 1.5)
                || self.in_water(*p)
            {
                return false;
            }
        }
        // Long sides can straddle a road between corners.
        let r = o.hl.max(o.hw);
        if self
            .segs
            .nearest(o.c, r + 4.0, None)
            .is_some_and(|(d, _, _)| d < o.hw.min(o.hl) + margin)
        {
            return false;
        }
        !self.solid.overlaps(o, margin)
    }

    fn roof_colour(&mut self, kind: BuildingKind) -> [f32; 3] {
        let palette: &[[f32; 3]] = match kind {
            BuildingKind::House => &[
                [158.0, 64.0, 46.0],
                [128.0, 52.0, 40.0],
                [92.0, 88.0, 86.0],
                [60.0, 60.0, 64.0],
                [140.0, 96.0, 70.0],
                [176.0, 92.0, 60.0],
                [110.0, 116.0, 110.0],
            ],
            BuildingKind::Barn => &[
                [130.0, 132.0, 134.0],
                [150.0, 70.0, 50.0],
                [100.0, 104.0, 100.0],
                [88.0, 70.0, 60.0],
            ],
            BuildingKind::Hall => &[
                [176.0, 178.0, 180.0],
                [150.0, 154.0, 158.0],
                [120.0, 124.0, 130.0],
            ],
            BuildingKind::Yard => &[[150.0, 148.0, 142.0], [128.0, 128.0, 124.0]],
        };
        let base = palette[self.rng.random_range(0..palette.len())];
        let k = self.rng.random_range(0.9..1.1);
        base.map(|v| v * k)
    }

    fn place_building(
        &mut self,
        kind: BuildingKind,
        shape: Obb,
        ridge_along: bool,
        margin: f64,
    ) -> bool {
        if !self.site_free(&shape, margin) {
            return false;
        }
        let (roof, eaves, rise) = match kind {
            BuildingKind::House => {
                let roof = if self.rng.random_bool(0.7) {
                    RoofKind::Gable
                } else {
                    RoofKind::Hip
                };
                let span = if ridge_along { shape.hw } else { shape.hl };
                let eaves = self.rng.random_range(3.0..6.5);
                (roof, eaves, span * self.rng.random_range(0.65..1.0))
            }
            BuildingKind::Barn => {
                let span = if ridge_along { shape.hw } else { shape.hl };
                (
                    RoofKind::Gable,
                    self.rng.random_range(4.0..6.5),
                    span * self.rng.random_range(0.35..0.6),
                )
            }
            BuildingKind::Hall => (RoofKind::Flat, self.rng.random_range(6.0..10.0), 0.0),
            BuildingKind::Yard => (RoofKind::Flat, 0.02, 0.0),
        };
        let colour = self.roof_colour(kind);
        let solar_panels = kind == BuildingKind::House && self.rng.random_bool(0.2);
        let seed = self.rng.random();
        self.buildings.push(Building {
            kind,
            shape,
            ridge_along,
            roof,
            eaves_m: eaves,
            rise_m: rise,
            colour,
            solar_panels,
            seed,
        });
        if kind != BuildingKind::Yard {
            self.solid.add(shape);
        }
        true
    }

    fn add_tree(&mut self, kind: TreeKind, c: [f64; 2], radius_m: f64, height_m: f64) {
        let probe = Obb::new(c, 0.0, radius_m * 0.5, radius_m * 0.5);
        if self.solid.overlaps(&probe, 0.5) || self.in_water(c) || !self.inside(c, 10.0) {
            return;
        }
        if self
            .segs
            .nearest(c, radius_m, None)
            .is_some_and(|(d, _, _)| d < radius_m * 0.4)
        {
            return;
        }
        let seed = self.rng.random();
        self.trees.push(Tree {
            kind,
            c,
            radius_m,
            height_m,
            seed,
        });
    }

    /// Houses (with barns, garden trees and parked cars) along the roads through
    /// villages, and the odd farmstead along local roads elsewhere.
    fn houses(&mut self) {
        let roads: Vec<Line> = self
            .lines
            .iter()
            .filter(|l| matches!(l.kind, LineKind::Main | LineKind::Local))
            .cloned()
            .collect();
        for line in roads {
            let mut s_next = self.rng.random_range(5.0..20.0);
            let mut s = 0.0;
            for w in line.points.windows(2) {
                let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                let t_dir = [
                    (w[1][0] - w[0][0]) / len.max(1e-9),
                    (w[1][1] - w[0][1]) / len.max(1e-9),
                ];
                while s_next < s + len {
                    let t = (s_next - s) / len;
                    let p = [
                        w[0][0] + t * (w[1][0] - w[0][0]),
                        w[0][1] + t * (w[1][1] - w[0][1]),
                    ];
                    s_next += self.rng.random_range(16.0..26.0);
                    if !self.inside(p, 30.0) {
                        continue;
                    }
                    let kind = self.land.district_at(p[0], p[1]).kind;
                    let prob = match (kind, line.kind) {
                        (DistrictKind::Village, _) => 0.85,
                        (DistrictKind::Forest | DistrictKind::Lake, _) => 0.0,
                        (_, LineKind::Local) => 0.02,
                        _ => 0.006,
                    };
                    for side in [1.0, -1.0] {
                        if self.rng.random_bool(prob) {
                            let n = right_of(t_dir).map(|v| v * side);
                            self.house_plot(p, t_dir, n, line.width_m / 2.0);
                        }
                    }
                }
                s += len;
            }
        }
    }

    fn house_plot(&mut self, p: [f64; 2], t: [f64; 2], n: [f64; 2], road_half: f64) {
        let along = t[1].atan2(t[0]);
        let (hl, hw) = (
            self.rng.random_range(4.5..7.5),
            self.rng.random_range(3.8..5.3),
        );
        let parallel = self.rng.random_bool(0.6);
        let depth_half = if parallel { hw } else { hl };
        let setback = self.rng.random_range(4.0..10.0);
        let c = add(p, n, road_half + setback + depth_half);
        let angle = if parallel { along } else { along + FRAC_PI_2 };
        let house = Obb::new(c, angle + self.rng.random_range(-0.04..0.04), hl, hw);
        if !self.place_building(BuildingKind::House, house, true, 1.0) {
            return;
        }
        if self.rng.random_bool(0.55) {
            let (bl, bw) = (
                self.rng.random_range(6.0..12.0),
                self.rng.random_range(3.5..5.0),
            );
            let barn_parallel = self.rng.random_bool(0.5);
            let gap = self.rng.random_range(4.0..12.0);
            let bdepth = if barn_parallel { bw } else { bl };
            let bc = add(
                add(c, n, depth_half + gap + bdepth),
                t,
                self.rng.random_range(-6.0..6.0),
            );
            let ba = if barn_parallel {
                along
            } else {
                along + FRAC_PI_2
            };
            let barn = Obb::new(bc, ba, bl, bw);
            self.place_building(BuildingKind::Barn, barn, true, 1.0);
        }
        let n_trees = self.rng.random_range(0..5);
        for _ in 0..n_trees {
            let a = self.rng.random_range(0.0..TAU);
            let r = self.rng.random_range(7.0..20.0);
            let tc = add(c, dir(a), r);
            let kind = if self.rng.random_bool(0.35) {
                TreeKind::Fruit
            } else if self.rng.random_bool(0.2) {
                TreeKind::Conifer
            } else {
                TreeKind::Deciduous
            };
            let (rad, hgt) = match kind {
                TreeKind::Fruit => (
                    self.rng.random_range(1.8..3.0),
                    self.rng.random_range(3.0..5.0),
                ),
                TreeKind::Conifer => (
                    self.rng.random_range(1.5..2.8),
                    self.rng.random_range(7.0..15.0),
                ),
                _ => (
                    self.rng.random_range(2.5..4.8),
                    self.rng.random_range(7.0..16.0),
                ),
            };
            self.add_tree(kind, tc, rad, hgt);
        }
        if self.rng.random_bool(0.4) {
            // Parked on the drive beside the house, nose to the road.
            let side = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let cc = add(
                add(p, n, road_half + setback * 0.6),
                t,
                side * (hl.max(hw) + 3.0),
            );
            let car = Obb::new(
                cc,
                n[1].atan2(n[0]),
                self.rng.random_range(2.1..2.45),
                self.rng.random_range(0.87..0.95),
            );
            let domains = match self.rng.random_range(0..10) {
                0 => 0b01,
                1 => 0b10,
                _ => 0b11,
            };
            self.push_car(car, domains, true);
        }
    }

    fn car_colour(&mut self) -> [f32; 3] {
        let r: f64 = self.rng.random();
        let base = match r {
            r if r < 0.25 => [228.0, 228.0, 226.0],
            r if r < 0.40 => [28.0, 28.0, 30.0],
            r if r < 0.70 => [150.0, 152.0, 156.0],
            r if r < 0.80 => [40.0, 70.0, 140.0],
            r if r < 0.90 => [170.0, 30.0, 30.0],
            r if r < 0.95 => [60.0, 90.0, 60.0],
            _ => [200.0, 170.0, 60.0],
        };
        let k = self.rng.random_range(0.9..1.08);
        base.map(|v: f32| (v * k).min(255.0))
    }

    fn push_car(&mut self, shape: Obb, domains: u8, check: bool) {
        if check && self.solid.overlaps(&shape, 0.3) {
            return;
        }
        let colour = self.car_colour();
        self.cars.push(Car {
            shape,
            colour,
            domains,
        });
        self.solid.add(shape);
    }

    /// Cars in traffic: a different set per domain (bit `d` of `domains`).
    fn traffic(&mut self, domain_bit: u8) {
        let roads: Vec<Line> = self
            .lines
            .iter()
            .filter(|l| matches!(l.kind, LineKind::Main | LineKind::Local))
            .cloned()
            .collect();
        for line in roads {
            let mean_gap = if line.kind == LineKind::Main {
                70.0
            } else {
                260.0
            };
            let mut s_next = self.rng.random_range(0.0..mean_gap);
            let mut s = 0.0;
            for w in line.points.windows(2) {
                let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                let t_dir = [
                    (w[1][0] - w[0][0]) / len.max(1e-9),
                    (w[1][1] - w[0][1]) / len.max(1e-9),
                ];
                while s_next < s + len {
                    let t = (s_next - s) / len;
                    let p = [
                        w[0][0] + t * (w[1][0] - w[0][0]),
                        w[0][1] + t * (w[1][1] - w[0][1]),
                    ];
                    let u: f64 = self.rng.random_range(0.05..1.0);
                    s_next += -mean_gap * u.ln() + 8.0;
                    if !self.inside(p, 5.0) {
                        continue;
                    }
                    let lane = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    let d = t_dir.map(|v| v * lane);
                    let c = add(p, right_of(d), line.width_m / 4.0);
                    let shape = Obb::new(
                        c,
                        d[1].atan2(d[0]),
                        self.rng.random_range(2.1..2.45),
                        self.rng.random_range(0.87..0.95),
                    );
                    let colour = self.car_colour();
                    // Moving cars are not obstacles for each other across domains.
                    self.cars.push(Car {
                        shape,
                        colour,
                        domains: domain_bit,
                    });
                }
                s += len;
            }
        }
    }

    fn industrial(&mut self) {
        if !self.rng.random_bool(0.7) {
            return;
        }
        let mains: Vec<Line> = self
            .lines
            .iter()
            .filter(|l| l.kind == LineKind::Main)
            .cloned()
            .collect();
        for _ in 0..20 {
            let Some(line) = mains.get(self.rng.random_range(0..mains.len().max(1))) else {
                return;
            };
            let i = self.rng.random_range(0..line.points.len() - 1);
            let (a, b) = (line.points[i], line.points[i + 1]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-9);
            let t = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let n = right_of(t).map(|v| v * if self.rng.random_bool(0.5) { 1.0 } else { -1.0 });
            let along = t[1].atan2(t[0]);
            let (yl, yw) = (
                self.rng.random_range(45.0..80.0),
                self.rng.random_range(30.0..50.0),
            );
            let yc = add(a, n, line.width_m / 2.0 + 6.0 + yw);
            let yard = Obb::new(yc, along, yl, yw);
            let kind = self.land.district_at(yc[0], yc[1]).kind;
            if matches!(
                kind,
                DistrictKind::Village | DistrictKind::Forest | DistrictKind::Lake
            ) || !self.inside(yc, -60.0)
            {
                continue;
            }
            if !self.site_free(&yard, 1.0) {
                continue;
            }
            self.place_building(BuildingKind::Yard, yard, true, 0.0);
            // Halls inside the yard, in a row along the road.
            let mut x = -yl + 4.0;
            while x < yl - 15.0 {
                let hl = self
                    .rng
                    .random_range(8.0f64..22.0)
                    .min((yl - 4.0 - x) / 2.0);
                let hw = self.rng.random_range(8.0..(yw - 6.0));
                let c = add(
                    add(yc, dir(along), x + hl),
                    n,
                    self.rng.random_range(-3.0..3.0),
                );
                let hall = Obb::new(c, along, hl, hw);
                self.place_building(BuildingKind::Hall, hall, true, 0.5);
                x += 2.0 * hl + self.rng.random_range(6.0..14.0);
            }
            // A row of parked cars along the yard's road side.
            let mut x = -yl + 3.0;
            while x < yl - 3.0 {
                if self.rng.random_bool(0.5) {
                    let c = add(add(yc, dir(along), x), n, -yw + 3.5);
                    let car = Obb::new(c, along + FRAC_PI_2, 2.2, 0.9);
                    let domains = if self.rng.random_bool(0.7) {
                        0b11
                    } else {
                        0b01 << self.rng.random_range(0..2)
                    };
                    self.push_car(car, domains, true);
                }
                x += 2.8;
            }
            return;
        }
    }

    fn roadside_trees(&mut self) {
        let lines: Vec<Line> = self.lines.clone();
        for line in lines {
            let (spacing, offset, kind) = match line.kind {
                LineKind::Main | LineKind::Local => {
                    if !self.rng.random_bool(0.4) {
                        continue;
                    }
                    (self.rng.random_range(8.0..13.0), 2.5, TreeKind::Deciduous)
                }
                LineKind::River => (self.rng.random_range(5.0..9.0), 2.5, TreeKind::Deciduous),
                LineKind::Track => {
                    if !self.rng.random_bool(0.15) {
                        continue;
                    }
                    (self.rng.random_range(6.0..12.0), 1.8, TreeKind::Shrub)
                }
            };
            let keep = if line.kind == LineKind::River {
                0.55
            } else {
                0.9
            };
            let mut s_next = self.rng.random_range(0.0..spacing);
            let mut s = 0.0;
            for w in line.points.windows(2) {
                let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                let t_dir = [
                    (w[1][0] - w[0][0]) / len.max(1e-9),
                    (w[1][1] - w[0][1]) / len.max(1e-9),
                ];
                while s_next < s + len {
                    let t = (s_next - s) / len;
                    let p = [
                        w[0][0] + t * (w[1][0] - w[0][0]),
                        w[0][1] + t * (w[1][1] - w[0][1]),
                    ];
                    s_next += spacing * self.rng.random_range(0.8..1.2);
                    if !self.inside(p, 10.0) {
                        continue;
                    }
                    let dk = self.land.district_at(p[0], p[1]).kind;
                    if matches!(dk, DistrictKind::Village | DistrictKind::Forest)
                        && line.kind != LineKind::River
                    {
                        continue;
                    }
                    for side in [1.0, -1.0] {
                        if !self.rng.random_bool(keep) {
                            continue;
                        }
                        let (r, h) = match kind {
                            TreeKind::Shrub => (
                                self.rng.random_range(1.2..2.5),
                                self.rng.random_range(2.0..5.0),
                            ),
                            _ => (
                                self.rng.random_range(2.4..4.2),
                                self.rng.random_range(9.0..18.0),
                            ),
                        };
                        let off =
                            line.width_m / 2.0 + offset + r * 0.6 + self.rng.random_range(0.0..1.5);
                        let c = add(p, right_of(t_dir), side * off);
                        self.add_tree(kind, c, r, h);
                    }
                }
                s += len;
            }
        }
    }

    /// Hedgerows along district boundaries between farmland, and solitary trees.
    fn hedgerows(&mut self) {
        let step = 5.0;
        let hedge_seed = derive(self.seed, 77);
        let mut y = step / 2.0;
        while y < self.h {
            let mut x = step / 2.0;
            while x < self.w {
                let jx = x + (super::noise::unit2(hedge_seed, x as i64, y as i64) - 0.5) * 3.0;
                let jy = y + (super::noise::unit2(hedge_seed ^ 1, x as i64, y as i64) - 0.5) * 3.0;
                let d = self.land.district_at(jx, jy);
                let farm = |k: DistrictKind| {
                    matches!(
                        k,
                        DistrictKind::StripFarm | DistrictKind::LargeFarm | DistrictKind::Meadow
                    )
                };
                if d.edge_m < 1.6
                    && farm(d.kind)
                    && farm(d.neighbour_kind)
                    && self.rng.random_bool(0.45)
                {
                    let (r, h) = if self.rng.random_bool(0.2) {
                        (
                            self.rng.random_range(2.5..4.0),
                            self.rng.random_range(8.0..15.0),
                        )
                    } else {
                        (
                            self.rng.random_range(1.3..2.6),
                            self.rng.random_range(2.5..6.0),
                        )
                    };
                    let kind = if h > 7.0 {
                        TreeKind::Deciduous
                    } else {
                        TreeKind::Shrub
                    };
                    self.add_tree(kind, [jx, jy], r, h);
                }
                x += step;
            }
            y += step;
        }
        let n_solitary = (self.w * self.h / 1e6 * 6.0) as usize;
        for _ in 0..n_solitary {
            let p = [
                self.rng.random_range(0.0..self.w),
                self.rng.random_range(0.0..self.h),
            ];
            let d = self.land.district_at(p[0], p[1]);
            if matches!(
                d.kind,
                DistrictKind::StripFarm | DistrictKind::LargeFarm | DistrictKind::Meadow
            ) {
                let (r, h) = (
                    self.rng.random_range(3.0..5.5),
                    self.rng.random_range(10.0..20.0),
                );
                self.add_tree(TreeKind::Deciduous, p, r, h);
            }
        }
    }
}

/// Drops collinear points of a walk (keeps the shape within a few centimetres).
fn simplify(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let mut out = vec![pts[0]];
    for i in 1..pts.len() - 1 {
        let a = *out.last().unwrap_or(&pts[0]);
        let (d, _) = segment_distance(pts[i], a, pts[i + 1]);
        if d > 0.03 {
            out.push(pts[i]);
        }
    }
    out.push(pts[pts.len() - 1]);
    out
}

impl Layout {
    pub fn generate(width_m: f64, height_m: f64, seed: u64) -> Layout {
        let mut b = Builder {
            w: width_m,
            h: height_m,
            seed,
            rng: StdRng::seed_from_u64(derive(seed, 100)),
            land: LandModel::new(seed),
            lines: Vec::new(),
            segs: SegmentSet::new(),
            buildings: Vec::new(),
            solid: ObbSet::new(),
            trees: Vec::new(),
            cars: Vec::new(),
        };
        b.ensure_variety();
        b.main_roads();
        b.local_roads();
        b.village_streets();
        b.tracks();
        b.river();
        b.industrial();
        b.houses();
        b.roadside_trees();
        b.hedgerows();
        b.traffic(0b01);
        b.traffic(0b10);

        let segments: Vec<Segment> = b.segs.segs.iter().map(|(s, _)| *s).collect();
        let boxes: Vec<([f64; 2], [f64; 2])> = b
            .segs
            .segs
            .iter()
            .map(|(s, half)| {
                let r = half + VERGE_M + 2.0;
                (
                    [s.a[0].min(s.b[0]) - r, s.a[1].min(s.b[1]) - r],
                    [s.a[0].max(s.b[0]) + r, s.a[1].max(s.b[1]) + r],
                )
            })
            .collect();
        let line_index =
            BucketGrid::build(LINE_INDEX_CELL_M, [0.0, 0.0], [width_m, height_m], &boxes);
        let _ = DISTRICT_CELL_M;
        Layout {
            width_m,
            height_m,
            land: b.land,
            lines: b.lines,
            segments,
            line_index,
            buildings: b.buildings,
            trees: b.trees,
            cars: b.cars,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_has_every_feature_and_is_deterministic() {
        let a = Layout::generate(1000.0, 1000.0, 11);
        let b = Layout::generate(1000.0, 1000.0, 11);
        assert_eq!(a.lines.len(), b.lines.len());
        assert_eq!(a.buildings.len(), b.buildings.len());
        assert_eq!(a.trees.len(), b.trees.len());
        assert!(a.lines.iter().any(|l| l.kind == LineKind::Main));
        assert!(a.lines.iter().any(|l| l.kind == LineKind::Local));
        assert!(a.buildings.len() > 20, "{} buildings", a.buildings.len());
        assert!(a.trees.len() > 100, "{} trees", a.trees.len());
        assert!(
            a.cars.iter().any(|c| c.domains == 0b01) && a.cars.iter().any(|c| c.domains == 0b10)
        );
        for (x, y) in a.buildings.iter().zip(&b.buildings) {
            assert_eq!(x.shape, y.shape);
        }
    }

    #[test]
    fn buildings_do_not_overlap_each_other_or_roads() {
        let l = Layout::generate(800.0, 800.0, 3);
        let solid: Vec<&Building> = l
            .buildings
            .iter()
            .filter(|b| b.kind != BuildingKind::Yard)
            .collect();
        for (i, a) in solid.iter().enumerate() {
            for b in &solid[i + 1..] {
                assert!(
                    !a.shape.overlaps(&b.shape, 0.0),
                    "{:?} overlaps {:?}",
                    a.shape,
                    b.shape
                );
            }
            for s in &l.segments {
                let half = l.lines[s.line as usize].width_m / 2.0;
                let (d, _) = segment_distance(a.shape.c, s.a, s.b);
                assert!(d > half, "building centre {:?} on a road", a.shape.c);
            }
        }
    }
}
