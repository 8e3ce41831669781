//! Pairs of vectors of the same place from two fields of the same ground: what a
//! season projection (`embedmatch-embed`) is learned from.

use super::{EmbeddingField, FieldError};

/// The vectors of one place in the two conditions.
pub type PlacePair = (Vec<f32>, Vec<f32>);

/// Most place pairs read from two fields; larger fields are read on a regular
/// subsample of their cells (the scatter matrices converge long before).
pub const MAX_PAIRS: usize = 200_000;

/// Cells that hold a vector in both fields, as place pairs: the same lattice
/// (CRS, origin, cell, size, window) is required, so that a cell is one place.
pub fn place_pairs(
    a: &dyn EmbeddingField,
    b: &dyn EmbeddingField,
) -> Result<Vec<PlacePair>, FieldError> {
    let (ga, gb) = (a.grid(), b.grid());
    if ga != gb {
        return Err(FieldError::DifferentLattices {
            a: Box::new(ga.clone()),
            b: Box::new(gb.clone()),
        });
    }
    let cells = ga.rows * ga.cols;
    let step = cells.div_ceil(MAX_PAIRS).max(1);
    let d = ga.dims;
    let mut pairs = Vec::new();
    let (mut va, mut vb) = (vec![0f32; d], vec![0f32; d]);
    for k in (0..cells).step_by(step) {
        let (r, c) = (k / ga.cols, k % ga.cols);
        va.fill(0.0);
        vb.fill(0.0);
        if a.accumulate_cell(r, c, &mut [(1.0, &mut va)])
            && b.accumulate_cell(r, c, &mut [(1.0, &mut vb)])
        {
            pairs.push((va.clone(), vb.clone()));
        }
    }
    Ok(pairs)
}
