//! Window weights by distinctiveness: how much a frame window differs from the
//! windows one window-width away in the same frame.
//!
//! A window over a uniform field or a closed canopy looks like its neighbours: it
//! cannot tell positions apart, so it only adds a flat term to MEA — plus, across
//! a season change, a bias (crops and shadows change texture most where there is
//! the least structure). Weighting each window by `(1 − mean cosine with its four
//! neighbours)^power` lets the windows that see edges, roads and parcel borders
//! place the peak. Measured with `embedmatch eval --frames 300 --methods search
//! --refine-scale 0.05` (8 m windows), within 1 m: scene 3 54 → 60 %, scene 1
//! 35 → 38 %, scene 2 59 → 59 % (within 2 m 79 → 82 %), scene 3 (seed 11)
//! 51 → 56 %, scene 1 (seed 11) 35 → 41 %; same season 98 → 96 %, wildnav tiles
//! 100 → 99 % (200 frames), all still within 2 m. Only the frame is needed: the
//! weights come from its own windows, so the field and its preparation are
//! unchanged.

use embedmatch_core::field::dot;
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{WindowSet, WindowSetError};
use std::collections::HashMap;

/// Exponent on `1 − mean neighbour cosine`. In a first version that averaged
/// over a 6–10 m ring of neighbours, 1 gave 61 / 37 % within 1 m on 150 frames of
/// scenes 3 / 1 and 2 gave 63 / 37 % (plain MEA 58 / 37 %).
pub const DISTINCTIVENESS_POWER: f32 = 2.0;
/// Floor on `1 − cosine` so that a window identical to its neighbours keeps a
/// tiny positive weight.
const MIN_DISTINCTIVENESS: f32 = 1e-3;

/// `set` weighted by distinctiveness. A window's neighbours are the windows
/// `side_m` away along the frame's axes (the windows lie on a north-up lattice);
/// one without any keeps the mean weight. Weights are normalised to mean 1.
pub fn weight_by_distinctiveness(
    set: WindowSet,
    side_m: f64,
    power: f32,
) -> Result<WindowSet, WindowSetError> {
    let n = set.len();
    if n == 0 || !(side_m.is_finite() && side_m > 0.0) {
        return Ok(set);
    }
    // Windows binned by offset; a neighbour is the window within a tenth of the
    // side of the expected offset, searched in the surrounding bins so that
    // rounding at a bin edge cannot hide it.
    let q = side_m / 4.0;
    let bin = |p: Point| ((p.x / q).floor() as i64, (p.y / q).floor() as i64);
    let mut bins: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, &o) in set.offsets().iter().enumerate() {
        bins.entry(bin(o)).or_default().push(i);
    }
    let find = |t: Point| -> Option<usize> {
        let (bx, by) = bin(t);
        (bx - 1..=bx + 1)
            .flat_map(|x| (by - 1..=by + 1).map(move |y| (x, y)))
            .filter_map(|b| bins.get(&b))
            .flatten()
            .copied()
            .find(|&j| set.offsets()[j].distance(t) <= 0.1 * side_m)
    };
    let steps = [
        Point::new(side_m, 0.0),
        Point::new(-side_m, 0.0),
        Point::new(0.0, side_m),
        Point::new(0.0, -side_m),
    ];
    let raw: Vec<Option<f32>> = (0..n)
        .map(|i| {
            let v = set.vector(i);
            let (mut sum, mut count) = (0.0f32, 0usize);
            for s in steps {
                if let Some(j) = find(set.offsets()[i] + s) {
                    sum += dot(v, set.vector(j));
                    count += 1;
                }
            }
            (count > 0).then(|| {
                (1.0 - sum / count as f32)
                    .max(MIN_DISTINCTIVENESS)
                    .powf(power)
            })
        })
        .collect();
    let known: Vec<f32> = raw.iter().flatten().copied().collect();
    if known.is_empty() {
        return Ok(set);
    }
    let mean = known.iter().sum::<f32>() / known.len() as f32;
    let weights = raw.iter().map(|w| w.unwrap_or(mean) / mean).collect();
    set.with_weights(weights)
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedmatch_core::field::{Grid, InMemoryField};
    use embedmatch_core::mea::Mea;

    /// A 5×5 frame of windows 8 m apart: uniform (all one vector) except the
    /// middle column, which alternates between two others.
    fn frame() -> WindowSet {
        let mut set = WindowSet::new(3);
        for r in 0..5 {
            for c in 0..5 {
                let v = if c == 2 {
                    if r % 2 == 0 {
                        [0.0, 1.0, 0.0]
                    } else {
                        [0.0, 0.0, 1.0]
                    }
                } else {
                    [1.0, 0.0, 0.0]
                };
                set.push(Point::new(8.0 * c as f64 - 16.0, 8.0 * r as f64 - 16.0), &v)
                    .unwrap();
            }
        }
        set
    }

    #[test]
    fn structured_windows_outweigh_uniform_ones() {
        let set = weight_by_distinctiveness(frame(), 8.0, DISTINCTIVENESS_POWER).unwrap();
        let w = |r: usize, c: usize| set.weight(r * 5 + c);
        // Far from the structure: identical to every neighbour.
        assert!(w(0, 0) < 0.01, "{}", w(0, 0));
        // The structured column differs from all its neighbours.
        assert!(w(2, 2) > 5.0 * w(2, 1), "{} vs {}", w(2, 2), w(2, 1));
        let mean = (0..25).map(|i| set.weight(i)).sum::<f64>() / 25.0;
        assert!((mean - 1.0).abs() < 1e-5, "{mean}");
    }

    #[test]
    fn weighted_mea_is_the_weighted_mean_of_the_window_cosines() {
        let grid = Grid::local(Point::new(0.0, 4.0), 4.0, 4.0, [2, 2], 2);
        // The west column of nodes holds x̂, the east one ŷ.
        let field = InMemoryField::new(grid, vec![1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]).unwrap();
        let mut set = WindowSet::new(2);
        set.push(Point::new(0.0, 0.0), &[1.0, 0.0]).unwrap();
        set.push(Point::new(4.0, 0.0), &[1.0, 0.0]).unwrap();
        // Cosines at the origin: 1 (on x̂) and 0 (on ŷ).
        let plain = Mea::new(&field, &set).score(Point::new(0.0, 0.0)).unwrap();
        assert!((plain.score - 0.5).abs() < 1e-9);
        let weighted = set.with_weights(vec![3.0, 1.0]).unwrap();
        let s = Mea::new(&field, &weighted)
            .score(Point::new(0.0, 0.0))
            .unwrap();
        assert!((s.score - 0.75).abs() < 1e-9, "{}", s.score);
    }

    #[test]
    fn bad_weights_are_refused() {
        let set = frame();
        assert!(set.clone().with_weights(vec![1.0; 3]).is_err());
        let mut w = vec![1.0; 25];
        w[4] = f32::NAN;
        assert!(set.clone().with_weights(w).is_err());
        assert!(set.with_weights(vec![0.0; 25]).is_err());
    }
}
