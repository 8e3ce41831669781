//! A field held in memory: the reference backend, and what synthetic fields use.

use super::{axpy, dot, EmbeddingField, FieldError, Grid};
use crate::geom::Point;
use rayon::prelude::*;

/// Vectors row-major `[rows][cols][dims]` in f32, with optional per-cell validity.
#[derive(Clone, Debug)]
pub struct InMemoryField {
    grid: Grid,
    data: Vec<f32>,
    /// `None`: every cell holds an embedding.
    valid: Option<Vec<bool>>,
    /// Squared norm of every cell's vector, so that a lattice scan needs one dot
    /// product per window instead of two.
    norms2: Vec<f32>,
}

impl InMemoryField {
    pub fn new(grid: Grid, data: Vec<f32>) -> Result<Self, FieldError> {
        grid.validate()?;
        let expected = grid.cells() * grid.dims;
        if data.len() != expected {
            return Err(FieldError::DataLength {
                expected,
                got: data.len(),
            });
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            let cell = i / grid.dims;
            return Err(FieldError::NotFinite {
                row: cell / grid.cols,
                col: cell % grid.cols,
            });
        }
        let norms2 = data
            .chunks_exact(grid.dims)
            .map(|v| v.iter().map(|x| x * x).sum())
            .collect();
        Ok(Self {
            grid,
            data,
            valid: None,
            norms2,
        })
    }

    /// Fills every cell with `f(cell centre, out)`, in parallel over rows.
    pub fn from_fn<F>(grid: Grid, f: F) -> Result<Self, FieldError>
    where
        F: Fn(Point, &mut [f32]) + Sync,
    {
        grid.validate()?;
        let row_len = grid.cols * grid.dims;
        let mut data = vec![0.0f32; grid.cells() * grid.dims];
        data.par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(row, chunk)| {
                for (col, v) in chunk.chunks_mut(grid.dims).enumerate() {
                    f(grid.cell_center(row, col), v);
                }
            });
        Self::new(grid, data)
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }

    pub fn vector(&self, row: usize, col: usize) -> &[f32] {
        let d = self.grid.dims;
        let i = (row * self.grid.cols + col) * d;
        &self.data[i..i + d]
    }

    pub fn is_valid(&self, row: usize, col: usize) -> bool {
        row < self.grid.rows
            && col < self.grid.cols
            && self
                .valid
                .as_ref()
                .is_none_or(|v| v[row * self.grid.cols + col])
    }

    /// Marks a cell as holding no embedding (a hole in the source imagery).
    pub fn set_missing(&mut self, row: usize, col: usize) -> Result<(), FieldError> {
        let (rows, cols) = (self.grid.rows, self.grid.cols);
        if row >= rows || col >= cols {
            return Err(FieldError::CellOutOfRange {
                row,
                col,
                rows,
                cols,
            });
        }
        let valid = self.valid.get_or_insert_with(|| vec![true; rows * cols]);
        valid[row * cols + col] = false;
        Ok(())
    }
}

impl EmbeddingField for InMemoryField {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn accumulate_cell(&self, row: usize, col: usize, terms: &mut [(f32, &mut [f32])]) -> bool {
        if !self.is_valid(row, col) {
            return false;
        }
        let v = self.vector(row, col);
        for (w, out) in terms.iter_mut() {
            axpy(*w, v, out);
        }
        true
    }

    fn dot_cell(&self, row: usize, col: usize, v: &[f32]) -> Option<(f32, f32)> {
        self.is_valid(row, col).then(|| {
            (
                dot(v, self.vector(row, col)),
                self.norms2[row * self.grid.cols + col],
            )
        })
    }
}

/// The cells of `field` whose centres lie inside `extent`, decoded once into an
/// in-memory f32 field on the same lattice (holes stay holes). Alignment reads
/// each cell under a frame once per window and scan node; from a memory-mapped
/// f16 region every read decodes and looks up its tile again, so a small patch
/// around the prior makes the scan several times cheaper with identical values.
/// `None` when `extent` holds no cell centre.
pub fn copy_patch(
    field: &dyn EmbeddingField,
    extent: crate::geom::Extent,
) -> Option<InMemoryField> {
    let g = field.grid();
    let c0 = ((extent.min_x - g.origin_x) / g.cell_m).ceil().max(0.0);
    let r0 = ((g.origin_y - extent.max_y) / g.cell_m).ceil().max(0.0);
    let c1 = ((extent.max_x - g.origin_x) / g.cell_m)
        .floor()
        .min((g.cols - 1) as f64);
    let r1 = ((g.origin_y - extent.min_y) / g.cell_m)
        .floor()
        .min((g.rows - 1) as f64);
    if !(c0 <= c1 && r0 <= r1) {
        return None;
    }
    let (c0, r0, c1, r1) = (c0 as usize, r0 as usize, c1 as usize, r1 as usize);
    let grid = Grid {
        origin_x: g.origin_x + c0 as f64 * g.cell_m,
        origin_y: g.origin_y - r0 as f64 * g.cell_m,
        rows: r1 - r0 + 1,
        cols: c1 - c0 + 1,
        ..g.clone()
    };
    let d = grid.dims;
    let cols = grid.cols;
    let mut data = vec![0.0f32; grid.cells() * d];
    // Rows in parallel: the per-cell tile lookup and f16 decoding dominate, and
    // the patch is copied on the latency path of every alignment.
    let missing: Vec<(usize, usize)> = data
        .par_chunks_mut(cols * d)
        .enumerate()
        .flat_map_iter(|(r, row)| {
            row.chunks_exact_mut(d)
                .enumerate()
                .filter_map(|(c, v)| {
                    (!field.accumulate_cell(r0 + r, c0 + c, &mut [(1.0, v)])).then_some((r, c))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let mut patch = InMemoryField::new(grid, data).ok()?;
    for (r, c) in missing {
        patch.set_missing(r, c).ok()?;
    }
    Some(patch)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn linear_field() -> InMemoryField {
        let grid = Grid::local(Point::new(0.0, 40.0), 4.0, 16.0, [11, 11], 2);
        InMemoryField::from_fn(grid, |p, out| {
            out[0] = p.x as f32;
            out[1] = (2.0 * p.y) as f32;
        })
        .unwrap()
    }

    #[test]
    fn bilinear_reproduces_a_linear_function_and_its_gradient() {
        let f = linear_field();
        let (mut v, mut dx, mut dy) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        f.sample_with_gradient(Point::new(13.0, 21.5), &mut v, &mut dx, &mut dy)
            .unwrap();
        assert!((v[0] - 13.0).abs() < 1e-4 && (v[1] - 43.0).abs() < 1e-4);
        assert!((dx[0] - 1.0).abs() < 1e-5 && dx[1].abs() < 1e-5);
        assert!(dy[0].abs() < 1e-5 && (dy[1] - 2.0).abs() < 1e-5);
    }

    #[test]
    fn holes_and_outside_points_are_not_covered() {
        let mut f = linear_field();
        let mut v = [0.0; 2];
        assert!(f.sample(Point::new(-0.1, 20.0), &mut v).is_err());
        f.set_missing(5, 5).unwrap();
        assert!(f.sample(Point::new(19.0, 20.0), &mut v).is_err());
        // Exactly on a neighbouring node the hole has zero weight.
        assert!(f.sample(Point::new(16.0, 20.0), &mut v).is_ok());
        assert!(f.set_missing(11, 0).is_err());
    }

    #[test]
    fn wrong_data_length_and_nan_are_rejected() {
        let g = linear_field().grid().clone();
        assert!(matches!(
            InMemoryField::new(g.clone(), vec![0.0; 3]),
            Err(FieldError::DataLength { .. })
        ));
        let mut data = vec![0.0; g.cells() * g.dims];
        data[7] = f32::NAN;
        assert!(matches!(
            InMemoryField::new(g, data),
            Err(FieldError::NotFinite { row: 0, col: 3 })
        ));
    }

    #[test]
    fn a_patch_samples_exactly_like_the_field_inside_it_and_keeps_holes() {
        let grid = Grid::local(Point::new(0.0, 100.0), 4.0, 16.0, [26, 26], 3);
        let mut f = InMemoryField::from_fn(grid, |p, out| {
            out.copy_from_slice(&[p.x.sin() as f32, (0.1 * p.y).cos() as f32, 1.0]);
        })
        .unwrap();
        f.set_missing(10, 10).unwrap();
        let extent = crate::geom::Extent {
            min_x: 21.0,
            max_x: 63.0,
            min_y: 37.0,
            max_y: 79.0,
        };
        let patch = copy_patch(&f, extent).unwrap();
        assert_eq!((patch.grid().rows, patch.grid().cols), (10, 10));
        let (mut a, mut b) = (vec![0.0; 3], vec![0.0; 3]);
        for p in [
            Point::new(30.3, 50.1),
            Point::new(24.0, 76.0),
            Point::new(59.9, 40.5),
        ] {
            f.sample(p, &mut a).unwrap();
            patch.sample(p, &mut b).unwrap();
            assert_eq!(a, b, "at {p:?}");
        }
        // Cell (10, 10) is at (40, 60): a hole in both.
        assert!(f.sample(Point::new(40.0, 60.0), &mut a).is_err());
        assert!(patch.sample(Point::new(40.0, 60.0), &mut b).is_err());
        assert!(copy_patch(
            &f,
            crate::geom::Extent {
                min_x: 500.0,
                max_x: 600.0,
                min_y: 0.0,
                max_y: 10.0
            }
        )
        .is_none());
    }
}
