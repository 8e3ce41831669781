//! Generation-time neighbour grids: which roads and solid objects lie near a
//! candidate, so that placing thousands of objects stays linear.

use super::super::shapes::{segment_distance, Obb};
use super::{pieces, Line, Segment};
use embedmatch_core::geom::Point;
use std::collections::HashMap;

/// Cell of the generation-time neighbour grids, metres.
const GEN_CELL_M: f64 = 32.0;

/// Segments indexed on a coarse hash grid while the layout grows.
pub(super) struct SegmentSet {
    pub(super) segs: Vec<(Segment, f64)>,
    cells: HashMap<(i64, i64), Vec<u32>>,
}

impl SegmentSet {
    pub(super) fn new() -> Self {
        Self {
            segs: Vec::new(),
            cells: HashMap::new(),
        }
    }

    pub(super) fn add_line(&mut self, idx: u32, line: &Line) {
        let mut s = 0.0;
        for (a, b) in pieces(&line.points) {
            let len = b.distance(a);
            let seg = Segment {
                a: a.into(),
                b: b.into(),
                line: idx,
                s0: s,
                len,
            };
            s += len;
            let id = self.segs.len() as u32;
            self.segs.push((seg, line.width_m / 2.0));
            let lo = [a.x.min(b.x), a.y.min(b.y)];
            let hi = [a.x.max(b.x), a.y.max(b.y)];
            for cy in (lo[1] / GEN_CELL_M).floor() as i64..=(hi[1] / GEN_CELL_M).floor() as i64 {
                for cx in (lo[0] / GEN_CELL_M).floor() as i64..=(hi[0] / GEN_CELL_M).floor() as i64
                {
                    self.cells.entry((cx, cy)).or_default().push(id);
                }
            }
        }
    }

    /// Clearance from `p` to the nearest paved edge (distance minus half width)
    /// within `radius`, the segment, and the closest point, skipping line `skip`.
    pub(super) fn nearest(
        &self,
        p: Point,
        radius: f64,
        skip: Option<u32>,
    ) -> Option<(f64, usize, Point)> {
        let mut best: Option<(f64, usize, Point)> = None;
        let (c0, c1) = (
            ((p.x - radius) / GEN_CELL_M).floor() as i64,
            ((p.x + radius) / GEN_CELL_M).floor() as i64,
        );
        let (r0, r1) = (
            ((p.y - radius) / GEN_CELL_M).floor() as i64,
            ((p.y + radius) / GEN_CELL_M).floor() as i64,
        );
        for cy in r0..=r1 {
            for cx in c0..=c1 {
                let Some(ids) = self.cells.get(&(cx, cy)) else {
                    continue;
                };
                for &id in ids {
                    let (seg, half) = &self.segs[id as usize];
                    if Some(seg.line) == skip {
                        continue;
                    }
                    let (d, t) = segment_distance(p.into(), seg.a, seg.b);
                    let clear = d - half;
                    if clear <= radius && best.is_none_or(|b| clear < b.0) {
                        let (a, b) = (Point::from(seg.a), Point::from(seg.b));
                        let q = a + (b - a) * t;
                        best = Some((clear, id as usize, q));
                    }
                }
            }
        }
        best
    }
}

/// Objects indexed on a coarse hash grid while the layout grows.
pub(super) struct ObbSet {
    shapes: Vec<Obb>,
    cells: HashMap<(i64, i64), Vec<u32>>,
}

impl ObbSet {
    pub(super) fn new() -> Self {
        Self {
            shapes: Vec::new(),
            cells: HashMap::new(),
        }
    }

    fn cells_of(lo: [f64; 2], hi: [f64; 2]) -> impl Iterator<Item = (i64, i64)> {
        let (c0, c1) = (
            (lo[0] / GEN_CELL_M).floor() as i64,
            (hi[0] / GEN_CELL_M).floor() as i64,
        );
        let (r0, r1) = (
            (lo[1] / GEN_CELL_M).floor() as i64,
            (hi[1] / GEN_CELL_M).floor() as i64,
        );
        (r0..=r1).flat_map(move |r| (c0..=c1).map(move |c| (c, r)))
    }

    pub(super) fn overlaps(&self, o: &Obb, margin: f64) -> bool {
        let (lo, hi) = o.bbox();
        let lo = [lo[0] - margin, lo[1] - margin];
        let hi = [hi[0] + margin, hi[1] + margin];
        Self::cells_of(lo, hi).any(|cell| {
            self.cells.get(&cell).is_some_and(|ids| {
                ids.iter()
                    .any(|&i| self.shapes[i as usize].overlaps(o, margin))
            })
        })
    }

    pub(super) fn add(&mut self, o: Obb) {
        let id = self.shapes.len() as u32;
        let (lo, hi) = o.bbox();
        for cell in Self::cells_of(lo, hi) {
            self.cells.entry(cell).or_default().push(id);
        }
        self.shapes.push(o);
    }
}
