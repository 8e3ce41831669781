//! The geometry of a regular embedding grid (DESIGN.md §2, "Coordinates").

use super::FieldError;
use crate::geom::{Extent, Point};
use crate::numfmt::Shown;
use serde::{Deserialize, Serialize};

/// A north-up lattice of window embeddings.
///
/// Cell (r, c) holds the embedding of the `window_m`×`window_m` window centred at
/// `(origin_x + c·cell_m, origin_y − r·cell_m)`: rows run south, columns east, so the
/// layout matches a north-up raster and row-major storage reads like the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Map CRS of the coordinates, e.g. `EPSG:32634`; `LOCAL` for synthetic fields.
    pub crs: String,
    /// Centre of cell row 0 / col 0 (the north-west cell), metres.
    pub origin_x: f64,
    pub origin_y: f64,
    /// Distance between neighbouring cell centres, metres (the prep stride).
    pub cell_m: f64,
    pub rows: usize,
    pub cols: usize,
    /// Length of every embedding vector.
    pub dims: usize,
    /// Ground side of the window each cell embeds, metres.
    pub window_m: f64,
}

/// A map point in continuous cell coordinates: `col` grows east, `row` grows south.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellCoord {
    pub col: f64,
    pub row: f64,
}

/// Bilinear interpolation stencil of a point: the north-west corner cell and the
/// fractional position inside the cell, both in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stencil {
    pub row: usize,
    pub col: usize,
    pub frac_col: f64,
    pub frac_row: f64,
}

/// Tolerance, in cells, for a point that lies on the outer edge of the grid up to
/// floating-point rounding: such a point is covered, anything further out is not.
const EDGE_TOLERANCE_CELLS: f64 = 1e-9;

/// Largest embedding dimension a field holds (the models here give 40–1280).
pub const MAX_DIMS: usize = 65_536;
/// Farthest a field may lie from its CRS origin, metres: projected coordinates on
/// Earth, false eastings and northings included, stay within a few 10⁷ m.
pub const MAX_MAP_COORD_M: f64 = 1e8;
/// The CRS name of fields in local metres with no georeference (synthetic fields).
pub const LOCAL_CRS_NAME: &str = "LOCAL";
/// Most values (rows × cols × dims) in one field file: 4 TiB as f32. A region
/// larger than that is several tiles.
pub const MAX_VALUES: usize = 1 << 40;

impl Grid {
    /// A lattice in local metres (CRS `LOCAL`, as synthetic fields use) whose
    /// north-west cell is centred at `north_west`, `[rows, cols]` cells of
    /// `cell_m`, each the embedding of a `window_m` window in `dims` dimensions.
    pub fn local(
        north_west: Point,
        cell_m: f64,
        window_m: f64,
        [rows, cols]: [usize; 2],
        dims: usize,
    ) -> Grid {
        Grid {
            crs: "LOCAL".into(),
            origin_x: north_west.x,
            origin_y: north_west.y,
            cell_m,
            rows,
            cols,
            dims,
            window_m,
        }
    }

    /// Checks that the grid describes a usable lattice.
    pub fn validate(&self) -> Result<(), FieldError> {
        let bad = |what: &str| Err(FieldError::InvalidGrid(what.to_string()));
        if !(self.origin_x.is_finite() && self.origin_y.is_finite()) {
            return bad("origin is not finite");
        }
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return bad("cell size must be a positive number of metres");
        }
        if !(self.window_m.is_finite() && self.window_m > 0.0) {
            return bad("window size must be a positive number of metres");
        }
        if self.rows < 2 || self.cols < 2 {
            return bad("a field needs at least 2×2 cells to interpolate");
        }
        if self.dims == 0 || self.dims > MAX_DIMS {
            return Err(FieldError::InvalidGrid(format!(
                "embedding dimension must be 1–{MAX_DIMS}, got {}",
                self.dims
            )));
        }
        match self
            .rows
            .checked_mul(self.cols)
            .and_then(|n| n.checked_mul(self.dims))
        {
            None => return bad("rows × cols × dims overflows"),
            Some(n) if n > MAX_VALUES => {
                return Err(FieldError::InvalidGrid(format!(
                    "{} × {} cells × {} dims is {n} values, more than the {MAX_VALUES} a field file holds",
                    self.rows, self.cols, self.dims
                )))
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// Checks that the grid is placed where a map can be: its CRS is `LOCAL` or a
    /// known projected one (coordinates in metres; a geographic CRS would make
    /// every metre offset a degree), and its whole extent lies within
    /// [`MAX_MAP_COORD_M`] of the CRS origin.
    pub fn check_map_placement(&self) -> Result<(), String> {
        let name = self.crs.trim();
        if !name.eq_ignore_ascii_case(LOCAL_CRS_NAME) {
            let crs = crate::geo::Crs::parse(name)
                .map_err(|e| format!("grid CRS {:?} is not usable: {e}", self.crs))?;
            if crs.is_geographic() {
                return Err(format!(
                    "grid CRS {:?} is geographic (degrees); a field's coordinates are metres in a projected CRS",
                    self.crs
                ));
            }
        }
        let far = self.cell_center(self.rows.saturating_sub(1), self.cols.saturating_sub(1));
        let coords = [self.origin_x, self.origin_y, far.x, far.y];
        if coords
            .iter()
            .any(|v| v.is_nan() || v.abs() > MAX_MAP_COORD_M)
        {
            return Err(format!(
                "grid origin ({}, {}) puts the field more than {} m from its CRS origin",
                Shown(self.origin_x),
                Shown(self.origin_y),
                Shown(MAX_MAP_COORD_M)
            ));
        }
        Ok(())
    }

    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }

    /// Map position of the centre of cell (row, col).
    pub fn cell_center(&self, row: usize, col: usize) -> Point {
        Point::new(
            self.origin_x + col as f64 * self.cell_m,
            self.origin_y - row as f64 * self.cell_m,
        )
    }

    pub fn to_cell(&self, p: Point) -> CellCoord {
        CellCoord {
            col: (p.x - self.origin_x) / self.cell_m,
            row: (self.origin_y - p.y) / self.cell_m,
        }
    }

    /// The rectangle spanned by the cell centres: where bilinear sampling is defined.
    pub fn extent(&self) -> Extent {
        Extent {
            min_x: self.origin_x,
            max_x: self.origin_x + (self.cols - 1) as f64 * self.cell_m,
            max_y: self.origin_y,
            min_y: self.origin_y - (self.rows - 1) as f64 * self.cell_m,
        }
    }

    /// The interpolation stencil of `p`, or `None` when `p` is outside the lattice.
    pub fn stencil(&self, p: Point) -> Option<Stencil> {
        let c = self.to_cell(p);
        let max_col = (self.cols - 1) as f64;
        let max_row = (self.rows - 1) as f64;
        if !(c.col >= -EDGE_TOLERANCE_CELLS
            && c.row >= -EDGE_TOLERANCE_CELLS
            && c.col <= max_col + EDGE_TOLERANCE_CELLS
            && c.row <= max_row + EDGE_TOLERANCE_CELLS)
        {
            return None;
        }
        let col_f = c.col.clamp(0.0, max_col);
        let row_f = c.row.clamp(0.0, max_row);
        // The last row/column is reached with a fraction of 1 in the cell before it.
        let col = (col_f.floor() as usize).min(self.cols - 2);
        let row = (row_f.floor() as usize).min(self.rows - 2);
        Some(Stencil {
            row,
            col,
            frac_col: col_f - col as f64,
            frac_row: row_f - row as f64,
        })
    }

    /// Nearest cell to `p`, if `p` is covered.
    pub fn nearest_cell(&self, p: Point) -> Option<(usize, usize)> {
        let c = self.to_cell(p);
        let col = c.col.round();
        let row = c.row.round();
        if col >= 0.0 && row >= 0.0 && col < self.cols as f64 && row < self.rows as f64 {
            Some((row as usize, col as usize))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid::local(Point::new(100.0, 500.0), 4.0, 16.0, [10, 20], 3)
    }

    #[test]
    fn stencil_covers_exactly_the_lattice() {
        let g = grid();
        let e = g.extent();
        assert_eq!(e.min_x, 100.0);
        assert_eq!(e.max_x, 176.0);
        assert_eq!(e.max_y, 500.0);
        assert_eq!(e.min_y, 464.0);
        let s = g.stencil(Point::new(176.0, 464.0)).unwrap();
        assert_eq!((s.row, s.col), (8, 18));
        assert!((s.frac_col - 1.0).abs() < 1e-12 && (s.frac_row - 1.0).abs() < 1e-12);
        assert!(g.stencil(Point::new(176.01, 470.0)).is_none());
        assert!(g.stencil(Point::new(120.0, 500.01)).is_none());
        assert!(g.stencil(Point::new(f64::NAN, 480.0)).is_none());
        let s = g.stencil(Point::new(102.0, 499.0)).unwrap();
        assert_eq!((s.row, s.col), (0, 0));
        assert!((s.frac_col - 0.5).abs() < 1e-12 && (s.frac_row - 0.25).abs() < 1e-12);
    }

    #[test]
    fn validation_rejects_degenerate_grids() {
        let mut g = grid();
        g.cell_m = -1.0;
        assert!(g.validate().is_err());
        let mut g = grid();
        g.rows = 1;
        assert!(g.validate().is_err());
        let mut g = grid();
        g.origin_x = f64::NAN;
        assert!(g.validate().is_err());
        assert!(grid().validate().is_ok());
        // Sizes no file can hold are refused before anything is allocated.
        let mut g = grid();
        g.dims = MAX_DIMS + 1;
        assert!(g.validate().unwrap_err().to_string().contains("1–65536"));
        let mut g = grid();
        (g.rows, g.cols) = (1 << 20, 1 << 20);
        assert!(g.validate().unwrap_err().to_string().contains("more than"));
    }
}
