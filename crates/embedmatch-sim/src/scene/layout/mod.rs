//! The vector layout of a scene — roads, river, buildings, trees and cars — built
//! once per seed; every appearance domain renders this same layout.
//!
//! [`Layout::generate`] runs the stages in a fixed order on one random stream, so a
//! seed always gives the same layout. Each stage is an `impl Builder` block in its
//! own module: `roads` (traced by `walk`) lays the linear features; `buildings`,
//! `trees`, `cars` and `industrial` place objects, each checked against the
//! neighbour grids of `spatial` and the districts `districts` adjusts.

mod buildings;
mod cars;
mod districts;
mod industrial;
mod roads;
mod spatial;
mod trees;
mod types;
mod walk;

pub use types::*;

use super::index::BucketGrid;
use super::landcover::LandModel;
use super::noise::derive;
use embedmatch_core::geom::Point;
use rand::rngs::StdRng;
use rand::SeedableRng;
use spatial::{ObbSet, SegmentSet};

/// Roads and the river reach this far past the scene edges, so that they leave the
/// scene instead of ending inside it.
const EDGE_MARGIN_M: f64 = 80.0;
/// Cell of the rendering index of linear features, metres.
const LINE_INDEX_CELL_M: f64 = 16.0;

/// The layout while it grows: the one random stream every stage draws from, what
/// has been placed so far, and the neighbour grids that placement checks against.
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

/// The straight pieces of a stored polyline, as point pairs.
fn pieces(points: &[[f64; 2]]) -> impl Iterator<Item = (Point, Point)> + '_ {
    points
        .windows(2)
        .map(|w| (Point::from(w[0]), Point::from(w[1])))
}

impl Builder {
    /// Visits stations along a polyline, the first `first` metres from its start:
    /// `visit(self, p, dir)` handles the station at `p` (`dir` the unit direction of
    /// the line there) and returns the distance to the next station. Houses, cars
    /// and roadside trees are all strung along roads this way; the visitor draws its
    /// gap before anything else, so that each layout's random stream stays in the
    /// order its scenes were generated with.
    fn walk_line(
        &mut self,
        points: &[[f64; 2]],
        first: f64,
        mut visit: impl FnMut(&mut Self, Point, Point) -> f64,
    ) {
        let mut s_next = first;
        let mut s = 0.0;
        for (a, b) in pieces(points) {
            let len = b.distance(a);
            let dir = (b - a) / len.max(1e-9);
            while s_next < s + len {
                let t = (s_next - s) / len;
                s_next += visit(self, a + (b - a) * t, dir);
            }
            s += len;
        }
    }

    /// The main and local roads (what houses and traffic line up along).
    fn roads(&self) -> Vec<Line> {
        self.lines
            .iter()
            .filter(|l| matches!(l.kind, LineKind::Main | LineKind::Local))
            .cloned()
            .collect()
    }

    /// Whether `p` lies in the scene grown by `margin` (shrunk when negative).
    fn inside(&self, p: Point, margin: f64) -> bool {
        p.x >= -margin && p.y >= -margin && p.x <= self.w + margin && p.y <= self.h + margin
    }

    /// Whether `p` is in a lake or on its shore.
    fn in_water(&self, p: Point) -> bool {
        let d = self.land.district_at(p.x, p.y);
        self.land.lake_depth_m(&d, p.x, p.y) > -4.0
    }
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
    use super::super::shapes::segment_distance;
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
