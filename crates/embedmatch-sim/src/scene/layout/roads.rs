//! Roads and the river: main roads across the scene, local roads branching off
//! them, village streets, field tracks, and a river.

use super::super::landcover::DistrictKind;
use super::walk::Walk;
use super::{pieces, Builder, Line, LineKind, EDGE_MARGIN_M};
use embedmatch_core::geom::Point;
use rand::Rng;
use std::f64::consts::{FRAC_PI_2, PI};

impl Builder {
    /// Adds a line (and its segments to the neighbour grid); fewer than two points
    /// make no line.
    fn push_line(&mut self, kind: LineKind, width_m: f64, points: Vec<Point>) {
        if points.len() < 2 {
            return;
        }
        let line = Line {
            kind,
            width_m,
            points: points.into_iter().map(<[f64; 2]>::from).collect(),
            seed: self.rng.random(),
        };
        let idx = self.lines.len() as u32;
        self.segs.add_line(idx, &line);
        self.lines.push(line);
    }

    /// A random point just outside side `side` (0 west, 1 east, 2 north, 3 south),
    /// away from the corners.
    fn edge_point(&mut self, side: u32) -> Point {
        let t = self.rng.random_range(0.15..0.85);
        let m = EDGE_MARGIN_M - 10.0;
        match side % 4 {
            0 => Point::new(-m, t * self.h),
            1 => Point::new(self.w + m, t * self.h),
            2 => Point::new(t * self.w, -m),
            _ => Point::new(t * self.w, self.h + m),
        }
    }

    pub(super) fn main_roads(&mut self) {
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
                heading: (b - a).angle(),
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

    pub(super) fn local_roads(&mut self) {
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
                for (a, b) in pieces(&line.points) {
                    let len = b.distance(a);
                    while s_next < s + len {
                        let t = (s_next - s) / len;
                        let p = a + (b - a) * t;
                        s_next += self.rng.random_range(250.0..500.0);
                        if !self.inside(p, -20.0) || !self.rng.random_bool(prob) {
                            continue;
                        }
                        let along = (b - a).angle();
                        let side = if self.rng.random_bool(0.5) {
                            FRAC_PI_2
                        } else {
                            -FRAC_PI_2
                        };
                        let heading = along + side + self.rng.random_range(-0.35..0.35);
                        let start = p + Point::from_angle(heading) * (line.width_m / 2.0);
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

    pub(super) fn village_streets(&mut self) {
        for (cell, site) in self
            .land
            .sites_in([-100.0, -100.0], [self.w + 100.0, self.h + 100.0])
        {
            if self.land.kind_of_cell(cell) != DistrictKind::Village {
                continue;
            }
            let site = Point::from(site);
            let near = self.segs.nearest(site, 400.0, None);
            if let Some((d, _, q)) = near {
                if d > 25.0 {
                    let spec = Walk {
                        start: q,
                        heading: (site - q).angle(),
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
                    let len = w[1].distance(w[0]);
                    if s + len >= s_next {
                        s_next += self.rng.random_range(55.0..85.0);
                        let along = (w[1] - w[0]).angle();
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

    pub(super) fn tracks(&mut self) {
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
            let site = Point::from(site);
            let d = self.land.district_at(site.x, site.y);
            // Tracks cross the strips, giving every field an access at its end.
            let heading = d.angle + FRAC_PI_2;
            let offset = self.rng.random_range(-60.0..60.0);
            let start = site + Point::from_angle(d.angle) * offset;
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
                let pts = self.walk(&spec, &move |b, p| b.land.district_at(p.x, p.y).id != id);
                let width = self.rng.random_range(2.6..3.4);
                self.push_line(LineKind::Track, width, pts);
            }
        }
    }

    pub(super) fn river(&mut self) {
        if !self.rng.random_bool(0.7) {
            return;
        }
        let side = self.rng.random_range(0..4);
        let a = self.edge_point(side);
        let b = self.edge_point(side ^ 1);
        let spec = Walk {
            start: a,
            heading: (b - a).angle(),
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
}
