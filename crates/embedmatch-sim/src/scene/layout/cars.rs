//! Cars: parked ones (obstacles, mostly in every domain) and traffic (a different
//! set per domain).

use super::super::shapes::Obb;
use super::{pieces, Builder, Car, Line, LineKind};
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
            for (a, b) in pieces(&line.points) {
                let len = b.distance(a);
                let t_dir = (b - a) / len.max(1e-9);
                while s_next < s + len {
                    let t = (s_next - s) / len;
                    let p = a + (b - a) * t;
                    let u: f64 = self.rng.random_range(0.05..1.0);
                    s_next += -mean_gap * u.ln() + 8.0;
                    if !self.inside(p, 5.0) {
                        continue;
                    }
                    let lane = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    let d = t_dir * lane;
                    let c = p + d.perp() * (line.width_m / 4.0);
                    let shape = Obb::new(
                        c.into(),
                        d.angle(),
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
}
