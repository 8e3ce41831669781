//! A uniform bucket grid over the scene: each cell lists the items whose bounding
//! box touches it, so a pixel only tests the few roads or objects near it.

/// Compressed (CSR) cell → item lists.
#[derive(Clone, Debug)]
pub struct BucketGrid {
    cell_m: f64,
    cols: usize,
    rows: usize,
    /// Cell origin in scene metres (may be negative: items reach past the edges).
    min: [f64; 2],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl BucketGrid {
    /// Builds the grid over `[min, max]` from item bounding boxes `(min, max)`;
    /// boxes are clipped to the grid.
    pub fn build(
        cell_m: f64,
        min: [f64; 2],
        max: [f64; 2],
        boxes: &[([f64; 2], [f64; 2])],
    ) -> Self {
        let cols = (((max[0] - min[0]) / cell_m).ceil() as usize).max(1);
        let rows = (((max[1] - min[1]) / cell_m).ceil() as usize).max(1);
        let span = |lo: f64, hi: f64, origin: f64, n: usize| {
            let a = ((lo - origin) / cell_m).floor().max(0.0) as usize;
            let b = (((hi - origin) / cell_m).floor().max(0.0) as usize).min(n - 1);
            (a.min(n - 1), b)
        };
        let mut counts = vec![0u32; cols * rows + 1];
        let visit = |f: &mut dyn FnMut(usize, u32)| {
            for (i, (lo, hi)) in boxes.iter().enumerate() {
                if hi[0] < min[0] || hi[1] < min[1] || lo[0] > max[0] || lo[1] > max[1] {
                    continue;
                }
                let (c0, c1) = span(lo[0], hi[0], min[0], cols);
                let (r0, r1) = span(lo[1], hi[1], min[1], rows);
                for r in r0..=r1 {
                    for c in c0..=c1 {
                        f(r * cols + c, i as u32);
                    }
                }
            }
        };
        visit(&mut |cell, _| counts[cell + 1] += 1);
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let starts = counts.clone();
        let mut fill = counts;
        let mut items = vec![0u32; starts[cols * rows] as usize];
        visit(&mut |cell, item| {
            items[fill[cell] as usize] = item;
            fill[cell] += 1;
        });
        Self {
            cell_m,
            cols,
            rows,
            min,
            starts,
            items,
        }
    }

    /// Items whose boxes touch the cell containing `p` (empty outside the grid).
    #[inline]
    pub fn query(&self, p: [f64; 2]) -> &[u32] {
        let c = ((p[0] - self.min[0]) / self.cell_m).floor();
        let r = ((p[1] - self.min[1]) / self.cell_m).floor();
        if c < 0.0 || r < 0.0 || c >= self.cols as f64 || r >= self.rows as f64 {
            return &[];
        }
        let cell = r as usize * self.cols + c as usize;
        &self.items[self.starts[cell] as usize..self.starts[cell + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_finds_exactly_the_touching_boxes() {
        let boxes = vec![
            ([0.0, 0.0], [5.0, 5.0]),
            ([20.0, 20.0], [40.0, 25.0]),
            ([-50.0, -50.0], [-40.0, -40.0]),
        ];
        let g = BucketGrid::build(10.0, [0.0, 0.0], [100.0, 100.0], &boxes);
        assert_eq!(g.query([2.0, 3.0]), &[0]);
        assert_eq!(g.query([35.0, 21.0]), &[1]);
        assert!(g.query([60.0, 60.0]).is_empty());
        assert!(g.query([-45.0, -45.0]).is_empty());
        assert!(g.query([500.0, 5.0]).is_empty());
    }
}
