//! The MEA surface a scan measured, kept with its fix so that it can be read
//! again at any position: the SLAM loop lays the surfaces of several frames
//! over each other (shifted by the odometry between them) to judge a fix by
//! more than one frame's evidence.

use crate::geom::Point;

/// The scanned nodes of one e_max disk on the field's lattice.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    /// Position of lattice index (0, 0): the smallest x and y scanned.
    origin: Point,
    cell_m: f64,
    window_m: f64,
    cols: usize,
    rows: usize,
    /// Row-major (`y` index outer); NaN where the scan did not reach.
    values: Vec<f32>,
}

/// A surface larger than this many nodes is not kept: the largest e_max disk the
/// loop searches (80 m on a 4 m lattice) has some 1 300.
const MAX_NODES: usize = 1 << 20;

impl Surface {
    /// The surface of `samples`, nodes of a lattice of `cell_m` metres; `None`
    /// where there are none, a position is not finite, or the nodes do not lie
    /// on one lattice.
    pub fn from_samples(samples: &[(Point, f64)], cell_m: f64, window_m: f64) -> Option<Self> {
        if samples.is_empty() || !(cell_m.is_finite() && cell_m > 0.0) {
            return None;
        }
        if samples.iter().any(|(p, _)| !p.is_finite()) {
            return None;
        }
        let min = |f: fn(&Point) -> f64| samples.iter().map(|(p, _)| f(p)).fold(f64::MAX, f64::min);
        let max = |f: fn(&Point) -> f64| samples.iter().map(|(p, _)| f(p)).fold(f64::MIN, f64::max);
        let origin = Point::new(min(|p| p.x), min(|p| p.y));
        let (cols, rows) = (
            ((max(|p| p.x) - origin.x) / cell_m).round() + 1.0,
            ((max(|p| p.y) - origin.y) / cell_m).round() + 1.0,
        );
        // In f64 first: positions far apart would overflow the node count.
        if cols * rows > MAX_NODES as f64 {
            return None;
        }
        let (cols, rows) = (cols as usize, rows as usize);
        let mut values = vec![f32::NAN; cols * rows];
        for &(p, v) in samples {
            let (fc, fr) = ((p.x - origin.x) / cell_m, (p.y - origin.y) / cell_m);
            let (c, r) = (fc.round(), fr.round());
            if (fc - c).abs() > 1e-3 || (fr - r).abs() > 1e-3 {
                return None;
            }
            values[r as usize * cols + c as usize] = v as f32;
        }
        Some(Self {
            origin,
            cell_m,
            window_m,
            cols,
            rows,
            values,
        })
    }

    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// The window side of the field the surface was scanned on.
    pub fn window_m(&self) -> f64 {
        self.window_m
    }

    fn node(&self, c: i64, r: i64) -> Option<f64> {
        if c < 0 || r < 0 || c as usize >= self.cols || r as usize >= self.rows {
            return None;
        }
        let v = self.values[r as usize * self.cols + c as usize];
        v.is_finite().then_some(v as f64)
    }

    /// MEA at `p`, interpolated bilinearly between the four scanned nodes
    /// around it; `None` where one of them was not scanned.
    pub fn at(&self, p: Point) -> Option<f64> {
        let (fc, fr) = (
            (p.x - self.origin.x) / self.cell_m,
            (p.y - self.origin.y) / self.cell_m,
        );
        if !(fc.is_finite() && fr.is_finite()) {
            return None;
        }
        let (c0, r0) = (fc.floor(), fr.floor());
        let (tc, tr) = (fc - c0, fr - r0);
        let (c0, r0) = (c0 as i64, r0 as i64);
        // A position on a node (or a lattice line) needs no neighbour past it.
        let pick = |c: i64, r: i64, w: f64| -> Option<f64> {
            if w == 0.0 {
                Some(0.0)
            } else {
                self.node(c, r).map(|v| v * w)
            }
        };
        Some(
            pick(c0, r0, (1.0 - tc) * (1.0 - tr))?
                + pick(c0 + 1, r0, tc * (1.0 - tr))?
                + pick(c0, r0 + 1, (1.0 - tc) * tr)?
                + pick(c0 + 1, r0 + 1, tc * tr)?,
        )
    }

    /// The scanned nodes with their MEA.
    pub fn samples(&self) -> impl Iterator<Item = (Point, f64)> + '_ {
        self.values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, &v)| {
                let (r, c) = (i / self.cols, i % self.cols);
                (
                    Point::new(
                        self.origin.x + c as f64 * self.cell_m,
                        self.origin.y + r as f64 * self.cell_m,
                    ),
                    v as f64,
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(cells: i64) -> Vec<(Point, f64)> {
        let mut v = Vec::new();
        for r in -cells..=cells {
            for c in -cells..=cells {
                let p = Point::new(100.0 + 4.0 * c as f64, 200.0 + 4.0 * r as f64);
                v.push((p, 0.01 * p.x + 0.002 * p.y));
            }
        }
        v
    }

    #[test]
    fn a_plane_is_read_back_exactly_between_nodes() {
        let s = Surface::from_samples(&plane(3), 4.0, 8.0).unwrap();
        for p in [
            Point::new(101.3, 203.9),
            Point::new(100.0, 200.0),
            Point::new(88.0, 212.0),
        ] {
            let want = 0.01 * p.x + 0.002 * p.y;
            assert!((s.at(p).unwrap() - want).abs() < 1e-5, "{p:?}");
        }
        assert_eq!(s.samples().count(), 49);
        // Outside the scan, and between a scanned node and an unscanned one.
        assert_eq!(s.at(Point::new(113.0, 200.0)), None);
        assert_eq!(s.at(Point::new(f64::NAN, 200.0)), None);
    }

    /// The rim of a scanned disk: between a scanned node and one outside the
    /// disk there is no value, on a node itself there is.
    #[test]
    fn a_disk_reads_nothing_past_its_rim() {
        let disk: Vec<(Point, f64)> = plane(3)
            .into_iter()
            .filter(|(p, _)| p.distance(Point::new(100.0, 200.0)) <= 12.0)
            .collect();
        let s = Surface::from_samples(&disk, 4.0, 8.0).unwrap();
        // (112, 200) is on the rim; (112, 204) lies outside the disk.
        assert!(s.at(Point::new(112.0, 200.0)).is_some());
        assert_eq!(s.at(Point::new(112.0, 202.0)), None);
        assert_eq!(s.at(Point::new(110.0, 206.0)), None);
        assert!(s.at(Point::new(106.0, 202.0)).is_some());
        assert!(disk.len() < 49 && s.samples().count() == disk.len());
    }

    #[test]
    fn positions_too_far_apart_are_refused() {
        let far = [(Point::new(0.0, 0.0), 0.1), (Point::new(4e20, 4e20), 0.1)];
        assert!(Surface::from_samples(&far, 4.0, 8.0).is_none());
    }

    #[test]
    fn nodes_off_one_lattice_or_not_finite_are_refused() {
        let mut v = plane(1);
        v.push((Point::new(101.0, 200.0), 0.5));
        assert!(Surface::from_samples(&v, 4.0, 8.0).is_none());
        assert!(Surface::from_samples(&[(Point::new(f64::NAN, 0.0), 0.1)], 4.0, 8.0).is_none());
        assert!(Surface::from_samples(&[], 4.0, 8.0).is_none());
        assert!(Surface::from_samples(&plane(1), 0.0, 8.0).is_none());
    }
}
