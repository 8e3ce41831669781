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

#[cfg(test)]
mod tests {
    use super::*;

    fn linear_field() -> InMemoryField {
        let grid = Grid {
            crs: "LOCAL".into(),
            origin_x: 0.0,
            origin_y: 40.0,
            cell_m: 4.0,
            rows: 11,
            cols: 11,
            dims: 2,
            window_m: 16.0,
        };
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
}
