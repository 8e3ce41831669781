//! Two-dimensional FFT over a row-major complex buffer, built from rustfft's 1-D
//! transforms: rows, transpose, rows, transpose.

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftDirection, FftPlanner};
use std::sync::Arc;

/// Cached forward and inverse plans for one `width × height` size.
pub(crate) struct Fft2d {
    pub width: usize,
    pub height: usize,
    row_fwd: Arc<dyn Fft<f32>>,
    row_inv: Arc<dyn Fft<f32>>,
    col_fwd: Arc<dyn Fft<f32>>,
    col_inv: Arc<dyn Fft<f32>>,
    scratch: Vec<Complex32>,
    transposed: Vec<Complex32>,
}

impl Fft2d {
    pub fn new(planner: &mut FftPlanner<f32>, width: usize, height: usize) -> Self {
        let row_fwd = planner.plan_fft(width, FftDirection::Forward);
        let row_inv = planner.plan_fft(width, FftDirection::Inverse);
        let col_fwd = planner.plan_fft(height, FftDirection::Forward);
        let col_inv = planner.plan_fft(height, FftDirection::Inverse);
        let scratch_len = [&row_fwd, &row_inv, &col_fwd, &col_inv]
            .iter()
            .map(|p| p.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        Self {
            width,
            height,
            row_fwd,
            row_inv,
            col_fwd,
            col_inv,
            scratch: vec![Complex32::default(); scratch_len],
            transposed: vec![Complex32::default(); width * height],
        }
    }

    /// In-place forward transform (unnormalised).
    pub fn forward(&mut self, data: &mut [Complex32]) {
        let (row, col) = (self.row_fwd.clone(), self.col_fwd.clone());
        self.run(data, &*row, &*col);
    }

    /// In-place inverse transform, unnormalised (scaled by `width × height`).
    pub fn inverse(&mut self, data: &mut [Complex32]) {
        let (row, col) = (self.row_inv.clone(), self.col_inv.clone());
        self.run(data, &*row, &*col);
    }

    fn run(&mut self, data: &mut [Complex32], row: &dyn Fft<f32>, col: &dyn Fft<f32>) {
        debug_assert_eq!(data.len(), self.width * self.height);
        row.process_with_scratch(data, &mut self.scratch);
        transpose(data, &mut self.transposed, self.width, self.height);
        col.process_with_scratch(&mut self.transposed, &mut self.scratch);
        transpose(&self.transposed, data, self.height, self.width);
    }
}

/// `dst[c][r] = src[r][c]` for a `rows × cols` (= `height × width`) source.
fn transpose(src: &[Complex32], dst: &mut [Complex32], width: usize, height: usize) {
    const BLOCK: usize = 32;
    for r0 in (0..height).step_by(BLOCK) {
        for c0 in (0..width).step_by(BLOCK) {
            for r in r0..(r0 + BLOCK).min(height) {
                for c in c0..(c0 + BLOCK).min(width) {
                    dst[c * height + r] = src[r * width + c];
                }
            }
        }
    }
}

/// Smallest n ≥ `len` whose only prime factors are 2, 3 and 5: rustfft is fastest
/// on such sizes, and padding a windowed signal with zeros changes nothing else.
pub(crate) fn fast_len(len: usize) -> usize {
    let mut n = len.max(1);
    loop {
        let mut m = n;
        for p in [2, 3, 5] {
            while m.is_multiple_of(p) {
                m /= p;
            }
        }
        if m == 1 {
            return n;
        }
        n += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_then_inverse_is_identity_times_size() {
        let (w, h) = (12, 10);
        let mut planner = FftPlanner::new();
        let mut fft = Fft2d::new(&mut planner, w, h);
        let orig: Vec<Complex32> = (0..w * h)
            .map(|i| Complex32::new((i as f32 * 0.37).sin(), 0.0))
            .collect();
        let mut d = orig.clone();
        fft.forward(&mut d);
        fft.inverse(&mut d);
        for (a, b) in d.iter().zip(&orig) {
            assert!((a.re / (w * h) as f32 - b.re).abs() < 1e-5);
            assert!(a.im.abs() / ((w * h) as f32) < 1e-5);
        }
    }

    #[test]
    fn a_pure_tone_lands_in_its_bin() {
        let (w, h) = (16, 8);
        let mut planner = FftPlanner::new();
        let mut fft = Fft2d::new(&mut planner, w, h);
        // 3 cycles across x, 1 along y.
        let mut d: Vec<Complex32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let a = std::f32::consts::TAU * (3.0 * x / w as f32 + y / h as f32);
                Complex32::new(a.cos(), a.sin())
            })
            .collect();
        fft.forward(&mut d);
        let (imax, _) = d
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.norm().total_cmp(&b.1.norm()))
            .unwrap();
        assert_eq!((imax % w, imax / w), (3, 1));
    }

    #[test]
    fn fast_lengths() {
        assert_eq!(fast_len(512), 512);
        assert_eq!(fast_len(257), 270);
        assert_eq!(fast_len(7), 8);
        assert_eq!(fast_len(0), 1);
    }
}
