//! Land cover as pure functions of position: districts (a warped Voronoi partition
//! of the scene into farmland, villages, forest, meadows and lakes) and, inside
//! farmland and meadows, parcels (the long strip fields typical of southern Poland,
//! or larger blocks).

use super::noise::{derive, fbm, hash2, unit, unit2};

/// Mean spacing of district sites, metres.
pub const DISTRICT_CELL_M: f64 = 260.0;
/// Largest displacement of the district domain warp (irregular boundaries), metres.
pub const DISTRICT_WARP_M: f64 = 70.0;
const DISTRICT_WARP_SCALE_M: f64 = 420.0;
const DISTRICT_FINE_WARP_M: f64 = 22.0;
const DISTRICT_FINE_WARP_SCALE_M: f64 = 90.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DistrictKind {
    StripFarm,
    LargeFarm,
    Village,
    Forest,
    Meadow,
    Lake,
}

impl DistrictKind {
    fn from_unit(r: f64) -> Self {
        match r {
            r if r < 0.36 => DistrictKind::StripFarm,
            r if r < 0.52 => DistrictKind::LargeFarm,
            r if r < 0.66 => DistrictKind::Village,
            r if r < 0.81 => DistrictKind::Forest,
            r if r < 0.94 => DistrictKind::Meadow,
            _ => DistrictKind::Lake,
        }
    }
}

/// The district a point lies in.
#[derive(Clone, Copy, Debug)]
pub struct District {
    pub id: u64,
    pub kind: DistrictKind,
    /// Site (scene metres, x east, y south) after warping back: the district's centre.
    pub site: [f64; 2],
    /// Orientation of the district's field pattern, radians.
    pub angle: f64,
    /// Approximate distance (metres, in warped space) to the nearest other district.
    pub edge_m: f64,
    /// Kind of that nearest other district.
    pub neighbour_kind: DistrictKind,
    /// Site of that nearest other district (warped space).
    pub neighbour_site: [f64; 2],
    /// Distance from the warped point to the site, metres.
    pub site_dist_m: f64,
}

/// The parcel (field) a point lies in, with local field coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Parcel {
    pub id: u64,
    /// Coordinate along the field's long axis, metres.
    pub a: f64,
    /// Coordinate across it, metres.
    pub b: f64,
    /// Distance to the parcel's boundary, metres.
    pub edge_m: f64,
}

/// Land-cover lookups for one scene seed.
#[derive(Clone, Debug)]
pub struct LandModel {
    seed: u64,
    warp_seed_x: u64,
    warp_seed_y: u64,
    /// Kind overrides by district lattice cell (kept so that the layout can turn
    /// chosen districts into villages, e.g. where the roads meet).
    overrides: Vec<((i64, i64), DistrictKind)>,
}

impl LandModel {
    pub fn new(seed: u64) -> Self {
        Self {
            seed: derive(seed, 1),
            warp_seed_x: derive(seed, 2),
            warp_seed_y: derive(seed, 3),
            overrides: Vec::new(),
        }
    }

    pub fn set_kind(&mut self, cell: (i64, i64), kind: DistrictKind) {
        self.overrides.retain(|(c, _)| *c != cell);
        self.overrides.push((cell, kind));
    }

    /// The lattice cell and the site (in warped space) of every district whose cell
    /// intersects the rectangle.
    pub fn sites_in(&self, min: [f64; 2], max: [f64; 2]) -> Vec<((i64, i64), [f64; 2])> {
        let c0 = (
            (min[0] / DISTRICT_CELL_M).floor() as i64,
            (min[1] / DISTRICT_CELL_M).floor() as i64,
        );
        let c1 = (
            (max[0] / DISTRICT_CELL_M).floor() as i64,
            (max[1] / DISTRICT_CELL_M).floor() as i64,
        );
        let mut out = Vec::new();
        for cy in c0.1..=c1.1 {
            for cx in c0.0..=c1.0 {
                out.push(((cx, cy), self.site(cx, cy)));
            }
        }
        out
    }

    #[inline]
    fn site(&self, cx: i64, cy: i64) -> [f64; 2] {
        let h = hash2(self.seed, cx, cy);
        let jx = 0.15 + 0.7 * unit(h);
        let jy = 0.15 + 0.7 * unit(h.rotate_left(21));
        [
            (cx as f64 + jx) * DISTRICT_CELL_M,
            (cy as f64 + jy) * DISTRICT_CELL_M,
        ]
    }

    pub fn kind_of_cell(&self, cell: (i64, i64)) -> DistrictKind {
        if let Some((_, k)) = self.overrides.iter().find(|(c, _)| *c == cell) {
            return *k;
        }
        DistrictKind::from_unit(unit2(self.seed ^ 0xD15, cell.0, cell.1))
    }

    #[inline]
    pub fn warp(&self, x: f64, y: f64) -> [f64; 2] {
        // A broad warp bends the Voronoi edges; a finer one roughens them.
        let wx = DISTRICT_WARP_M * fbm(self.warp_seed_x, x, y, DISTRICT_WARP_SCALE_M, 3)
            + DISTRICT_FINE_WARP_M
                * fbm(self.warp_seed_x ^ 0xF1, x, y, DISTRICT_FINE_WARP_SCALE_M, 2);
        let wy = DISTRICT_WARP_M * fbm(self.warp_seed_y, x, y, DISTRICT_WARP_SCALE_M, 3)
            + DISTRICT_FINE_WARP_M
                * fbm(self.warp_seed_y ^ 0xF1, x, y, DISTRICT_FINE_WARP_SCALE_M, 2);
        [x + wx, y + wy]
    }

    /// The district at scene point (x east, y south), metres.
    pub fn district_at(&self, x: f64, y: f64) -> District {
        let [wx, wy] = self.warp(x, y);
        let cx = (wx / DISTRICT_CELL_M).floor() as i64;
        let cy = (wy / DISTRICT_CELL_M).floor() as i64;
        let mut best = (f64::INFINITY, (0i64, 0i64), [0.0; 2]);
        let mut second = (f64::INFINITY, (0i64, 0i64), [0.0; 2]);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let cell = (cx + dx, cy + dy);
                let s = self.site(cell.0, cell.1);
                let d2 = (s[0] - wx).powi(2) + (s[1] - wy).powi(2);
                if d2 < best.0 {
                    second = best;
                    best = (d2, cell, s);
                } else if d2 < second.0 {
                    second = (d2, cell, s);
                }
            }
        }
        let (s1, s2) = (best.2, second.2);
        let sep = ((s2[0] - s1[0]).powi(2) + (s2[1] - s1[1]).powi(2)).sqrt();
        // Distance to the perpendicular bisector of the two nearest sites.
        let edge_m = (second.0 - best.0) / (2.0 * sep.max(1e-9));
        let id = hash2(self.seed ^ 0x1D, best.1 .0, best.1 .1);
        District {
            id,
            kind: self.kind_of_cell(best.1),
            site: s1,
            angle: unit(id.rotate_left(7)) * std::f64::consts::PI,
            edge_m,
            neighbour_kind: self.kind_of_cell(second.1),
            neighbour_site: s2,
            site_dist_m: best.0.sqrt(),
        }
    }

    /// How far inside the lake of a lake district the point is, metres (negative:
    /// outside the water). Lakes are irregular blobs around the district's site.
    pub fn lake_depth_m(&self, d: &District, x: f64, y: f64) -> f64 {
        if d.kind != DistrictKind::Lake {
            return -1e9;
        }
        let r = DISTRICT_CELL_M * (0.22 + 0.12 * unit(d.id.rotate_left(29)));
        r + 28.0 * fbm(d.id ^ 0x1A4E, x, y, 140.0, 3) - d.site_dist_m
    }

    /// Depth of the ragged scrub margin inside a forest's boundary at a point,
    /// metres: the canopy starts this far inside the district.
    #[inline]
    pub fn forest_margin_m(&self, x: f64, y: f64) -> f64 {
        (5.0 + 6.0 * fbm(self.seed ^ 0xF0E, x, y, 28.0, 2)).max(0.0)
    }

    /// Whether a point is under forest canopy.
    #[inline]
    pub fn is_canopy(&self, d: &District, x: f64, y: f64) -> bool {
        d.kind == DistrictKind::Forest && d.edge_m > self.forest_margin_m(x, y)
    }

    /// The parcel at a point of a farmland or meadow district.
    pub fn parcel_at(&self, d: &District, x: f64, y: f64) -> Parcel {
        let (s, c) = d.angle.sin_cos();
        let a = x * c + y * s;
        let b0 = -x * s + y * c;
        let h = d.id;
        let (spacing, length) = match d.kind {
            DistrictKind::StripFarm => (
                14.0 + 30.0 * unit(h.rotate_left(3)),
                120.0 + 260.0 * unit(h.rotate_left(9)),
            ),
            DistrictKind::LargeFarm => (
                70.0 + 90.0 * unit(h.rotate_left(3)),
                150.0 + 250.0 * unit(h.rotate_left(9)),
            ),
            DistrictKind::Village => (
                12.0 + 12.0 * unit(h.rotate_left(3)),
                25.0 + 35.0 * unit(h.rotate_left(9)),
            ),
            _ => (
                35.0 + 60.0 * unit(h.rotate_left(3)),
                90.0 + 200.0 * unit(h.rotate_left(9)),
            ),
        };
        // Gently curved strips, as ploughing follows the terrain.
        let b = b0 + 5.0 * fbm(h ^ 0xB, a, b0, 260.0, 2);
        let k0 = (b / spacing).floor() as i64;
        let pos = |k: i64| (k as f64 + 0.5 + 0.7 * (unit2(h, k, 17) - 0.5)) * spacing;
        let mut k = k0;
        let mut dbest = f64::INFINITY;
        for kk in k0 - 1..=k0 + 1 {
            let dd = (pos(kk) - b).abs();
            if dd < dbest {
                dbest = dd;
                k = kk;
            }
        }
        let (pk, pl, pr) = (pos(k), pos(k - 1), pos(k + 1));
        let edge_b = (b - 0.5 * (pk + pl)).abs().min((0.5 * (pk + pr) - b).abs());
        let hk = hash2(h, k, 91);
        let len = length * (0.6 + 0.8 * unit(hk));
        let t = (a + unit(hk.rotate_left(13)) * len) / len;
        let j = t.floor() as i64;
        let f = t - t.floor();
        let edge_a = f.min(1.0 - f) * len;
        Parcel {
            id: hash2(hk, j, 5),
            a,
            b,
            edge_m: edge_a.min(edge_b),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn districts_cover_several_kinds_and_are_deterministic() {
        let m = LandModel::new(42);
        let mut kinds = std::collections::HashSet::new();
        for i in 0..60 {
            for j in 0..60 {
                let d = m.district_at(i as f64 * 50.0, j as f64 * 50.0);
                kinds.insert(d.kind);
                assert!(d.edge_m >= 0.0);
            }
        }
        assert!(kinds.len() >= 5, "{kinds:?}");
        let a = m.district_at(123.4, 567.8);
        let b = LandModel::new(42).district_at(123.4, 567.8);
        assert_eq!((a.id, a.kind), (b.id, b.kind));
    }

    #[test]
    fn parcels_change_across_strip_boundaries() {
        let m = LandModel::new(5);
        let d = District {
            id: 99,
            kind: DistrictKind::StripFarm,
            site: [0.0, 0.0],
            angle: 0.0,
            edge_m: 100.0,
            neighbour_kind: DistrictKind::StripFarm,
            neighbour_site: [100.0, 0.0],
            site_dist_m: 0.0,
        };
        let ids: std::collections::HashSet<u64> = (0..400)
            .map(|i| m.parcel_at(&d, 10.0, i as f64).id)
            .collect();
        // 400 m across strips of 14–44 m: at least 9 distinct strips.
        assert!(ids.len() >= 9, "{} parcels", ids.len());
    }
}
