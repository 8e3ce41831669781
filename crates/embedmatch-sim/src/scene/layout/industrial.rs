//! An industrial yard beside a main road: a paved yard, halls in a row and parked
//! cars.

use super::super::landcover::DistrictKind;
use super::super::shapes::Obb;
use super::{Builder, BuildingKind, Line, LineKind};
use embedmatch_core::geom::Point;
use rand::Rng;
use std::f64::consts::FRAC_PI_2;

impl Builder {
    /// With probability 0.7, one yard on a free site beside a main road (up to 20
    /// tries).
    pub(super) fn industrial(&mut self) {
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
            let (a, b) = (Point::from(line.points[i]), Point::from(line.points[i + 1]));
            let len = b.distance(a).max(1e-9);
            let t = (b - a) / len;
            // One random sign per component, x first: this is what the layouts of
            // every seed were generated with, so it stays (with unequal signs `n`
            // is `t` mirrored in the diagonal rather than a normal of it).
            let mut sign = || if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let right = t.perp();
            let n = Point::new(right.x * sign(), right.y * sign());
            let along = t.angle();
            let (yl, yw) = (
                self.rng.random_range(45.0..80.0),
                self.rng.random_range(30.0..50.0),
            );
            let yc = a + n * (line.width_m / 2.0 + 6.0 + yw);
            let yard = Obb::new(yc.into(), along, yl, yw);
            let kind = self.land.district_at(yc.x, yc.y).kind;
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
                let c =
                    yc + Point::from_angle(along) * (x + hl) + n * self.rng.random_range(-3.0..3.0);
                let hall = Obb::new(c.into(), along, hl, hw);
                self.place_building(BuildingKind::Hall, hall, true, 0.5);
                x += 2.0 * hl + self.rng.random_range(6.0..14.0);
            }
            // A row of parked cars along the yard's road side.
            let mut x = -yl + 3.0;
            while x < yl - 3.0 {
                if self.rng.random_bool(0.5) {
                    let c = yc + Point::from_angle(along) * x + n * (-yw + 3.5);
                    let car = Obb::new(c.into(), along + FRAC_PI_2, 2.2, 0.9);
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
}
