//! The public vector data of a layout: what the renderer draws.

use super::super::index::BucketGrid;
use super::super::landcover::LandModel;
use super::super::shapes::Obb;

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
