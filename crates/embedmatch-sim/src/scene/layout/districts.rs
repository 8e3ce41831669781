//! District choices the layout makes on top of the land model.

use super::super::landcover::DistrictKind;
use super::Builder;
use embedmatch_core::geom::Point;
use rand::Rng;

impl Builder {
    /// Interior district sites of the scene (cell, site).
    fn interior_sites(&self) -> Vec<((i64, i64), [f64; 2])> {
        self.land
            .sites_in([0.0, 0.0], [self.w, self.h])
            .into_iter()
            .filter(|(_, s)| self.inside(Point::from(*s), -30.0))
            .collect()
    }

    /// Makes sure the scene has a village, a forest and a lake (the hard uniform
    /// area) whenever it is large enough to hold several districts.
    pub(super) fn ensure_variety(&mut self) {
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
}
