//! Buildings and house plots: where a footprint fits, roofs, and houses with
//! their barns, garden trees and parked cars along village roads.

use super::super::landcover::DistrictKind;
use super::super::shapes::Obb;
use super::{Builder, Building, BuildingKind, LineKind, RoofKind, TreeKind};
use embedmatch_core::geom::Point;
use rand::Rng;
use std::f64::consts::{FRAC_PI_2, TAU};

impl Builder {
    /// Whether a building footprint is clear of roads, the river, water and other
    /// buildings.
    pub(super) fn site_free(&self, o: &Obb, margin: f64) -> bool {
        if !self.inside(o.c.into(), 20.0) {
            return false;
        }
        for p in o.corners().into_iter().chain([o.c]).map(Point::from) {
            if self
                .segs
                .nearest(p, margin + 2.0, None)
                .is_some_and(|(d, _, _)| d < margin + 1.5)
                || self.in_water(p)
            {
                return false;
            }
        }
        // Long sides can straddle a road between corners.
        let r = o.hl.max(o.hw);
        if self
            .segs
            .nearest(o.c.into(), r + 4.0, None)
            .is_some_and(|(d, _, _)| d < o.hw.min(o.hl) + margin)
        {
            return false;
        }
        !self.solid.overlaps(o, margin)
    }

    /// A roof colour from the kind's palette, a little lighter or darker.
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

    /// Places a building with a roof of its kind if its footprint is free; whether
    /// it was placed. Yards are ground, not obstacles.
    pub(super) fn place_building(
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

    /// Houses (with barns, garden trees and parked cars) along the roads through
    /// villages, and the odd farmstead along local roads elsewhere.
    pub(super) fn houses(&mut self) {
        for line in self.roads() {
            let first = self.rng.random_range(5.0..20.0);
            self.walk_line(&line.points, first, |b, p, t_dir| {
                let gap = b.rng.random_range(16.0..26.0);
                if !b.inside(p, 30.0) {
                    return gap;
                }
                let kind = b.land.district_at(p.x, p.y).kind;
                let prob = match (kind, line.kind) {
                    (DistrictKind::Village, _) => 0.85,
                    (DistrictKind::Forest | DistrictKind::Lake, _) => 0.0,
                    (_, LineKind::Local) => 0.02,
                    _ => 0.006,
                };
                for side in [1.0, -1.0] {
                    if b.rng.random_bool(prob) {
                        let n = t_dir.perp() * side;
                        b.house_plot(p, t_dir, n, line.width_m / 2.0);
                    }
                }
                gap
            });
        }
    }

    /// A house at road point `p` (road direction `t`, `n` the normal towards the
    /// plot), maybe with a barn behind it, garden trees and a car on the drive.
    fn house_plot(&mut self, p: Point, t: Point, n: Point, road_half: f64) {
        let along = t.angle();
        let (hl, hw) = (
            self.rng.random_range(4.5..7.5),
            self.rng.random_range(3.8..5.3),
        );
        let parallel = self.rng.random_bool(0.6);
        let depth_half = if parallel { hw } else { hl };
        let setback = self.rng.random_range(4.0..10.0);
        let c = p + n * (road_half + setback + depth_half);
        let angle = if parallel { along } else { along + FRAC_PI_2 };
        let house = Obb::new(c.into(), angle + self.rng.random_range(-0.04..0.04), hl, hw);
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
            let bc = c + n * (depth_half + gap + bdepth) + t * self.rng.random_range(-6.0..6.0);
            let ba = if barn_parallel {
                along
            } else {
                along + FRAC_PI_2
            };
            let barn = Obb::new(bc.into(), ba, bl, bw);
            self.place_building(BuildingKind::Barn, barn, true, 1.0);
        }
        let n_trees = self.rng.random_range(0..5);
        for _ in 0..n_trees {
            let a = self.rng.random_range(0.0..TAU);
            let r = self.rng.random_range(7.0..20.0);
            let tc = c + Point::from_angle(a) * r;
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
            let cc = p + n * (road_half + setback * 0.6) + t * (side * (hl.max(hw) + 3.0));
            let car = Obb::new(
                cc.into(),
                n.angle(),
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
}
