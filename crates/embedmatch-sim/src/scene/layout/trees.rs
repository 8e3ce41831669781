//! Trees: the one placement check every tree goes through, roadside and riverside
//! rows, hedgerows along farmland boundaries, and solitary field trees.

use super::super::landcover::DistrictKind;
use super::super::noise::{derive, unit2};
use super::super::shapes::Obb;
use super::{Builder, Line, LineKind, Tree, TreeKind};
use embedmatch_core::geom::Point;
use rand::Rng;

impl Builder {
    /// Adds a tree unless its trunk would stand in a building, a car, water or on
    /// a road, or outside the scene.
    pub(super) fn add_tree(&mut self, kind: TreeKind, c: Point, radius_m: f64, height_m: f64) {
        let probe = Obb::new(c.into(), 0.0, radius_m * 0.5, radius_m * 0.5);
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
            c: c.into(),
            radius_m,
            height_m,
            seed,
        });
    }

    /// Rows of trees along some roads and the river, shrubs along some tracks.
    pub(super) fn roadside_trees(&mut self) {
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
            let first = self.rng.random_range(0.0..spacing);
            self.walk_line(&line.points, first, |b, p, t_dir| {
                let gap = spacing * b.rng.random_range(0.8..1.2);
                if !b.inside(p, 10.0) {
                    return gap;
                }
                let dk = b.land.district_at(p.x, p.y).kind;
                if matches!(dk, DistrictKind::Village | DistrictKind::Forest)
                    && line.kind != LineKind::River
                {
                    return gap;
                }
                for side in [1.0, -1.0] {
                    if !b.rng.random_bool(keep) {
                        continue;
                    }
                    let (r, h) = match kind {
                        TreeKind::Shrub => {
                            (b.rng.random_range(1.2..2.5), b.rng.random_range(2.0..5.0))
                        }
                        _ => (b.rng.random_range(2.4..4.2), b.rng.random_range(9.0..18.0)),
                    };
                    let off = line.width_m / 2.0 + offset + r * 0.6 + b.rng.random_range(0.0..1.5);
                    let c = p + t_dir.perp() * (side * off);
                    b.add_tree(kind, c, r, h);
                }
                gap
            });
        }
    }

    /// Hedgerows along district boundaries between farmland, and solitary trees.
    pub(super) fn hedgerows(&mut self) {
        let step = 5.0;
        let hedge_seed = derive(self.seed, 77);
        let mut y = step / 2.0;
        while y < self.h {
            let mut x = step / 2.0;
            while x < self.w {
                let jx = x + (unit2(hedge_seed, x as i64, y as i64) - 0.5) * 3.0;
                let jy = y + (unit2(hedge_seed ^ 1, x as i64, y as i64) - 0.5) * 3.0;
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
                    self.add_tree(kind, Point::new(jx, jy), r, h);
                }
                x += step;
            }
            y += step;
        }
        let n_solitary = (self.w * self.h / 1e6 * 6.0) as usize;
        for _ in 0..n_solitary {
            let p = Point::new(
                self.rng.random_range(0.0..self.w),
                self.rng.random_range(0.0..self.h),
            );
            let d = self.land.district_at(p.x, p.y);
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
