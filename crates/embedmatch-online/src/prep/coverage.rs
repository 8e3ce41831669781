//! Which cells of a region hold embeddings, and where the holes are.

use embedmatch_core::field::{EmbeddingField, FieldError, MmapField, Region};
use embedmatch_core::geom::Extent;
use rayon::prelude::*;
use serde::Serialize;

/// Holes smaller than this many cells are counted but not listed one by one.
pub const MIN_LISTED_HOLE_CELLS: usize = 4;

/// Cells with and without embeddings on a region's lattice.
#[derive(Clone, Debug, Serialize)]
pub struct Coverage {
    /// Cells of the lattice (tiles that were never made included).
    pub cells: usize,
    /// Cells holding an embedding.
    pub present: usize,
    /// Connected (4-neighbour) groups of empty cells of at least
    /// [`MIN_LISTED_HOLE_CELLS`], largest first.
    pub holes: Vec<HoleComponent>,
}

impl Coverage {
    pub fn present_fraction(&self) -> f64 {
        self.present as f64 / self.cells.max(1) as f64
    }
}

/// One connected hole.
#[derive(Clone, Debug, Serialize)]
pub struct HoleComponent {
    pub cells: usize,
    /// Ground covered by the hole's cells (cells × stride²).
    pub area_m2: f64,
    /// Bounding box of the hole's cell centres, map metres.
    pub extent: Extent,
    /// Whether it reaches the lattice edge (the imagery's outline rather than a gap
    /// inside it).
    pub touches_edge: bool,
}

/// Scans every tile of `region` for present cells and groups the empty ones.
///
/// Each tile is mapped afresh and unmapped after its scan, so the pages read stay
/// resident for one tile at a time rather than for the whole region.
pub fn region_coverage(region: &Region) -> Result<Coverage, FieldError> {
    let g = region.grid().clone();
    let (rows, cols) = (g.rows, g.cols);
    let mut present = vec![false; rows * cols];
    let zero = vec![0.0f32; g.dims];
    for entry in &region.manifest().tiles {
        let field = MmapField::open(&region.dir().join(&entry.file))?;
        let flags: Vec<(usize, Vec<bool>)> = (0..entry.rows)
            .into_par_iter()
            .map(|r| {
                let row = (0..entry.cols)
                    .map(|c| field.dot_cell(r, c, &zero).is_some())
                    .collect();
                (r, row)
            })
            .collect();
        for (r, row) in flags {
            let at = (entry.row0 + r) * cols + entry.col0;
            present[at..at + entry.cols].copy_from_slice(&row);
        }
    }
    let count = present.iter().filter(|p| **p).count();
    let mut seen = present.clone();
    let mut holes = Vec::new();
    let mut stack = Vec::new();
    for start in 0..rows * cols {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut n, mut edge) = (0usize, false);
        let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
        while let Some(i) = stack.pop() {
            let (r, c) = (i / cols, i % cols);
            n += 1;
            edge |= r == 0 || c == 0 || r + 1 == rows || c + 1 == cols;
            (r0, r1, c0, c1) = (r0.min(r), r1.max(r), c0.min(c), c1.max(c));
            let mut push = |j: usize| {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if r > 0 {
                push(i - cols);
            }
            if r + 1 < rows {
                push(i + cols);
            }
            if c > 0 {
                push(i - 1);
            }
            if c + 1 < cols {
                push(i + 1);
            }
        }
        if n >= MIN_LISTED_HOLE_CELLS {
            let nw = g.cell_center(r0, c0);
            let se = g.cell_center(r1, c1);
            holes.push(HoleComponent {
                cells: n,
                area_m2: n as f64 * g.cell_m * g.cell_m,
                extent: Extent {
                    min_x: nw.x,
                    max_x: se.x,
                    min_y: se.y,
                    max_y: nw.y,
                },
                touches_edge: edge,
            });
        }
    }
    holes.sort_by_key(|h| std::cmp::Reverse(h.cells));
    Ok(Coverage {
        cells: rows * cols,
        present: count,
        holes,
    })
}
