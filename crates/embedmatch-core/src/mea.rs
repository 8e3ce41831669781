//! MEA — mean embedding alignment (paper §2): the mean cosine similarity between a
//! frame's window embeddings and the field's embeddings of the ground they cover.

use crate::field::{dot_and_norm2, EmbeddingField};
use crate::geom::Point;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Below this share of windows inside coverage a score is "not available": a mean
/// over a few windows at the map's edge is too noisy to compare with full frames.
pub const DEFAULT_MIN_VALID_FRACTION: f64 = 0.5;

/// Norm below which an interpolated field vector is treated as carrying no direction
/// (interpolating between opposite vectors can cancel them).
const MIN_FIELD_NORM: f32 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum WindowSetError {
    #[error("window vector has {got} values, the set holds {dims}-d vectors")]
    Dims { dims: usize, got: usize },
    #[error("window vector {index} is zero or not finite")]
    BadVector { index: usize },
    #[error("window offset {index} is not finite")]
    BadOffset { index: usize },
    #[error("invalid frame window layout: {0}")]
    Layout(String),
    #[error(
        "{got} window weights for {windows} windows, or a weight that is not a positive number"
    )]
    Weights { windows: usize, got: usize },
}

/// A frame's windows: offsets in metres from the frame centre (north-up), one
/// unit vector each and optionally a weight each (MEA is then the weighted mean).
#[derive(Clone, Debug, Default)]
pub struct WindowSet {
    dims: usize,
    offsets: Vec<Point>,
    vectors: Vec<f32>,
    weights: Option<Vec<f32>>,
}

impl WindowSet {
    pub fn new(dims: usize) -> Self {
        Self {
            dims,
            offsets: Vec::new(),
            vectors: Vec::new(),
            weights: None,
        }
    }

    /// Adds a window; its vector is L2-normalised here so callers cannot forget.
    pub fn push(&mut self, offset: Point, vector: &[f32]) -> Result<(), WindowSetError> {
        let index = self.offsets.len();
        if vector.len() != self.dims {
            return Err(WindowSetError::Dims {
                dims: self.dims,
                got: vector.len(),
            });
        }
        if !offset.is_finite() {
            return Err(WindowSetError::BadOffset { index });
        }
        let norm = vector.iter().map(|v| v * v).sum::<f32>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(WindowSetError::BadVector { index });
        }
        self.offsets.push(offset);
        self.vectors.extend(vector.iter().map(|v| v / norm));
        Ok(())
    }

    pub fn dims(&self) -> usize {
        self.dims
    }

    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    pub fn offsets(&self) -> &[Point] {
        &self.offsets
    }

    /// The same windows with their offsets multiplied by `factor`: the frame
    /// rectified at `factor` times the altitude, without re-embedding it.
    pub fn scaled(&self, factor: f64) -> WindowSet {
        WindowSet {
            dims: self.dims,
            offsets: self.offsets.iter().map(|&o| o * factor).collect(),
            vectors: self.vectors.clone(),
            weights: self.weights.clone(),
        }
    }

    /// The same windows weighted: one finite positive weight per window.
    pub fn with_weights(mut self, weights: Vec<f32>) -> Result<WindowSet, WindowSetError> {
        if weights.len() != self.len() || !weights.iter().all(|w| w.is_finite() && *w > 0.0) {
            return Err(WindowSetError::Weights {
                windows: self.len(),
                got: weights.len(),
            });
        }
        self.weights = Some(weights);
        Ok(self)
    }

    /// Weight of window `i` (1 when the set is unweighted).
    #[inline]
    pub fn weight(&self, i: usize) -> f64 {
        self.weights.as_ref().map_or(1.0, |w| f64::from(w[i]))
    }

    pub fn vector(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.dims..(i + 1) * self.dims]
    }
}

/// The square frame layout of the paper: windows of `window_m` laid at `stride_m`
/// over a `frame_m` frame, offsets measured from the frame centre. For the paper's
/// 512 px frame, 128 px windows and 32 px stride this gives 13×13 = 169 windows.
pub fn square_layout(
    frame_m: f64,
    window_m: f64,
    stride_m: f64,
) -> Result<Vec<Point>, WindowSetError> {
    let bad = |s: &str| Err(WindowSetError::Layout(s.to_string()));
    if !(frame_m.is_finite() && frame_m > 0.0) {
        return bad("frame width must be a positive number of metres");
    }
    if !(window_m.is_finite() && window_m > 0.0) {
        return bad("window size must be a positive number of metres");
    }
    if !(stride_m.is_finite() && stride_m > 0.0) {
        return bad("window stride must be a positive number of metres");
    }
    if window_m > frame_m {
        return bad("window is larger than the frame");
    }
    let span = frame_m - window_m;
    let steps = (span / stride_m + 1e-9).floor() as usize;
    if steps > 10_000 {
        return bad("more than 10000 windows per frame side");
    }
    // Centre the lattice so that the frame centre is its centre.
    let first = -0.5 * steps as f64 * stride_m;
    let coords: Vec<f64> = (0..=steps).map(|i| first + i as f64 * stride_m).collect();
    let mut offsets = Vec::with_capacity(coords.len() * coords.len());
    for &dy in coords.iter().rev() {
        for &dx in &coords {
            offsets.push(Point::new(dx, dy));
        }
    }
    Ok(offsets)
}

/// MEA at one position, with how many windows it averaged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeaSample {
    pub score: f64,
    pub valid_windows: usize,
}

/// Scores a window set against a field and counts evaluations, so optimisers can
/// report their cost honestly. Safe to share between threads.
pub struct Mea<'a> {
    field: &'a dyn EmbeddingField,
    windows: &'a WindowSet,
    min_valid_fraction: f64,
    evaluations: AtomicUsize,
}

impl<'a> Mea<'a> {
    pub fn new(field: &'a dyn EmbeddingField, windows: &'a WindowSet) -> Self {
        Self {
            field,
            windows,
            min_valid_fraction: DEFAULT_MIN_VALID_FRACTION,
            evaluations: AtomicUsize::new(0),
        }
    }

    pub fn with_min_valid_fraction(mut self, fraction: f64) -> Self {
        self.min_valid_fraction = fraction;
        self
    }

    pub fn field(&self) -> &dyn EmbeddingField {
        self.field
    }

    pub fn windows(&self) -> &WindowSet {
        self.windows
    }

    pub fn evaluations(&self) -> usize {
        self.evaluations.load(Ordering::Relaxed)
    }

    fn enough(&self, valid: usize) -> bool {
        valid > 0 && valid as f64 >= self.min_valid_fraction * self.windows.len() as f64
    }

    /// MEA with the frame centre at `position`; `None` when too few windows fall
    /// inside the field's coverage.
    pub fn score(&self, position: Point) -> Option<MeaSample> {
        self.score_into(position, None)
    }

    /// [`Self::score`], also writing each window's cosine similarity into
    /// `per_window` (NaN where the window falls outside coverage).
    pub fn score_windows(&self, position: Point, per_window: &mut [f32]) -> Option<MeaSample> {
        self.score_into(position, Some(per_window))
    }

    fn score_into(&self, position: Point, mut per_window: Option<&mut [f32]>) -> Option<MeaSample> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        if let Some(out) = per_window.as_deref_mut() {
            out.fill(f32::NAN);
        }
        let d = self.windows.dims();
        if self.field.dims() != d {
            return None;
        }
        let grid = self.field.grid();
        let mut f = vec![0.0f32; d];
        let (mut sum, mut weight) = (0.0f64, 0.0f64);
        let mut valid = 0usize;
        for (i, off) in self.windows.offsets().iter().enumerate() {
            let v = self.windows.vector(i);
            let p = position + *off;
            let on_node = grid
                .stencil(p)
                .filter(|s| s.frac_col == 0.0 && s.frac_row == 0.0);
            let dots = match on_node {
                // A window centred on a node reads the stored vector as it is.
                Some(s) => self.field.dot_cell(s.row, s.col, v),
                None => self
                    .field
                    .sample(p, &mut f)
                    .ok()
                    .map(|_| dot_and_norm2(v, &f)),
            };
            let Some((dot, ff)) = dots else {
                continue;
            };
            let norm = ff.sqrt();
            if norm < MIN_FIELD_NORM {
                continue;
            }
            let cos = dot / norm;
            if let Some(out) = per_window.as_deref_mut() {
                out[i] = cos;
            }
            let w = self.windows.weight(i);
            sum += w * cos as f64;
            weight += w;
            valid += 1;
        }
        self.enough(valid).then(|| MeaSample {
            score: sum / weight,
            valid_windows: valid,
        })
    }

    /// MEA and its analytic gradient with respect to the frame position (per metre).
    /// Windows are only counted where the field's gradient exists (all four
    /// interpolation corners present).
    pub fn score_with_gradient(&self, position: Point) -> Option<(MeaSample, Point)> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let d = self.windows.dims();
        if self.field.dims() != d {
            return None;
        }
        let (mut f, mut fx, mut fy) = (vec![0.0f32; d], vec![0.0f32; d], vec![0.0f32; d]);
        let (mut sum, mut gx, mut gy, mut weight) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut valid = 0usize;
        for (i, off) in self.windows.offsets().iter().enumerate() {
            if self
                .field
                .sample_with_gradient(position + *off, &mut f, &mut fx, &mut fy)
                .is_err()
            {
                continue;
            }
            let v = self.windows.vector(i);
            let (vf, ff) = dot_and_norm2(v, &f);
            let norm = ff.sqrt();
            if norm < MIN_FIELD_NORM {
                continue;
            }
            // d/dx (v·f / |f|) = v·f_x / |f| − (v·f)(f·f_x) / |f|³
            let (vfx, ffx) = dots(v, &f, &fx);
            let (vfy, ffy) = dots(v, &f, &fy);
            let n3 = norm * norm * norm;
            let w = self.windows.weight(i);
            sum += w * (vf / norm) as f64;
            gx += w * (vfx / norm - vf * ffx / n3) as f64;
            gy += w * (vfy / norm - vf * ffy / n3) as f64;
            weight += w;
            valid += 1;
        }
        if !self.enough(valid) {
            return None;
        }
        let n = weight;
        Some((
            MeaSample {
                score: sum / n,
                valid_windows: valid,
            },
            Point::new(gx / n, gy / n),
        ))
    }
}

/// (v·g, f·g).
#[inline]
fn dots(v: &[f32], f: &[f32], g: &[f32]) -> (f32, f32) {
    let mut a = 0.0f32;
    let mut b = 0.0f32;
    for ((x, y), z) in v.iter().zip(f).zip(g) {
        a += x * z;
        b += y * z;
    }
    (a, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_layout_has_169_windows_centred_on_the_frame() {
        // 512 px frame, 128 px windows, 32 px stride (paper §3) at 0.125 m/px.
        let offs = square_layout(64.0, 16.0, 4.0).unwrap();
        assert_eq!(offs.len(), 169);
        let mean = offs.iter().fold(Point::default(), |a, p| a + *p) * (1.0 / 169.0);
        assert!(mean.norm() < 1e-9);
        assert_eq!(offs[0], Point::new(-24.0, 24.0));
        assert_eq!(offs[168], Point::new(24.0, -24.0));
    }

    #[test]
    fn layout_rejects_nonsense() {
        assert!(square_layout(16.0, 32.0, 4.0).is_err());
        assert!(square_layout(64.0, 16.0, 0.0).is_err());
        assert!(square_layout(f64::NAN, 16.0, 4.0).is_err());
        assert!(square_layout(-64.0, 16.0, 4.0).is_err());
    }

    #[test]
    fn window_set_normalises_and_rejects_bad_vectors() {
        let mut w = WindowSet::new(2);
        w.push(Point::new(0.0, 0.0), &[3.0, 4.0]).unwrap();
        assert!((w.vector(0)[0] - 0.6).abs() < 1e-6);
        assert!(w.push(Point::default(), &[0.0, 0.0]).is_err());
        assert!(w.push(Point::default(), &[f32::NAN, 1.0]).is_err());
        assert!(w.push(Point::default(), &[1.0]).is_err());
        assert!(w.push(Point::new(f64::INFINITY, 0.0), &[1.0, 0.0]).is_err());
        assert_eq!(w.len(), 1);
    }
}
