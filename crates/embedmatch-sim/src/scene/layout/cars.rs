//! Cars: parked ones (obstacles, mostly in every domain) and traffic (a different
//! set per domain).

use super::super::shapes::Obb;
use super::{Builder, Car, LineKind};
use rand::Rng;

impl Builder {
    /// A car colour: mostly white, black and silver, a little lighter or darker.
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

    /// Adds a parked car, unless `check` is set and it would overlap an obstacle;
    /// a parked car is an obstacle in every domain.
    pub(super) fn push_car(&mut self, shape: Obb, domains: u8, check: bool) {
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
    pub(super) fn traffic(&mut self, domain_bit: u8) {
        for line in self.roads() {
            let mean_gap = if line.kind == LineKind::Main {
                70.0
            } else {
                260.0
            };
            let first = self.rng.random_range(0.0..mean_gap);
            self.walk_line(&line.points, first, |b, p, t_dir| {
                let u: f64 = b.rng.random_range(0.05..1.0);
                let gap = -mean_gap * u.ln() + 8.0;
                if !b.inside(p, 5.0) {
                    return gap;
                }
                let lane = if b.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let d = t_dir * lane;
                let c = p + d.perp() * (line.width_m / 4.0);
                let shape = Obb::new(
                    c.into(),
                    d.angle(),
                    b.rng.random_range(2.1..2.45),
                    b.rng.random_range(0.87..0.95),
                );
                let colour = b.car_colour();
                // Moving cars are not obstacles for each other across domains.
                b.cars.push(Car {
                    shape,
                    colour,
                    domains: domain_bit,
                });
                gap
            });
        }
    }
}
