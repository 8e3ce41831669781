//! Window pooling of a dense feature map by integral image.
//!
//! A dense embedder computes one feature map per frame; every window's vector is
//! the (weighted) mean of the map over the window. With a summed-area table each
//! window costs four lookups per channel whatever its size, and windows need not
//! align with feature cells: the table is interpolated bilinearly, which is the
//! exact integral of the piecewise-constant map over a box with fractional edges.

/// Summed-area table of a (C, H, W) map, channels last: `sums[y][x][c]` is the
/// sum over cells [0, y) × [0, x), for y ∈ 0..=H, x ∈ 0..=W.
#[derive(Clone, Debug)]
pub struct IntegralMap {
    channels: usize,
    height: usize,
    width: usize,
    sums: Vec<f64>,
}

impl IntegralMap {
    /// `data` is (C, H, W) row-major; `cell_weights` (H, W), if given, multiplies
    /// each cell (e.g. the fraction of imaged pixels under it). Returns `None` when
    /// the lengths do not match the dimensions.
    pub fn new(
        data: &[f32],
        channels: usize,
        height: usize,
        width: usize,
        cell_weights: Option<&[f32]>,
    ) -> Option<Self> {
        let plane = height.checked_mul(width)?;
        if data.len() != channels.checked_mul(plane)? {
            return None;
        }
        if cell_weights.is_some_and(|w| w.len() != plane) {
            return None;
        }
        let row = (width + 1) * channels;
        let mut sums = vec![0f64; (height + 1) * row];
        let mut running = vec![0f64; channels];
        for y in 0..height {
            running.fill(0.0);
            for x in 0..width {
                let wgt = cell_weights.map_or(1.0, |w| w[y * width + x] as f64);
                let above = y * row + (x + 1) * channels;
                let here = (y + 1) * row + (x + 1) * channels;
                for c in 0..channels {
                    running[c] += wgt * data[c * plane + y * width + x] as f64;
                    sums[here + c] = sums[above + c] + running[c];
                }
            }
        }
        Some(Self {
            channels,
            height,
            width,
            sums,
        })
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn width(&self) -> usize {
        self.width
    }

    /// Adds `scale ×` the table at continuous cell coordinates (u, v), clamped to
    /// the map, to `out`.
    fn accumulate_at(&self, u: f64, v: f64, scale: f64, out: &mut [f64]) {
        let u = u.clamp(0.0, self.width as f64);
        let v = v.clamp(0.0, self.height as f64);
        let x = (u.floor() as usize).min(self.width.saturating_sub(1));
        let y = (v.floor() as usize).min(self.height.saturating_sub(1));
        let fx = u - x as f64;
        let fy = v - y as f64;
        let row = (self.width + 1) * self.channels;
        let corners = [
            (y * row + x * self.channels, (1.0 - fx) * (1.0 - fy)),
            (y * row + (x + 1) * self.channels, fx * (1.0 - fy)),
            ((y + 1) * row + x * self.channels, (1.0 - fx) * fy),
            ((y + 1) * row + (x + 1) * self.channels, fx * fy),
        ];
        for (base, w) in corners {
            let w = w * scale;
            if w == 0.0 {
                continue;
            }
            for (o, s) in out.iter_mut().zip(&self.sums[base..base + self.channels]) {
                *o += w * s;
            }
        }
    }

    /// Sum of the map over the box [u0, u1) × [v0, v1) in cell units (cell (y, x)
    /// spans [x, x+1) × [y, y+1)), partial cells weighted by their covered area.
    /// The box is clipped to the map. `out` has `channels` entries and is
    /// overwritten.
    pub fn box_sum(&self, u0: f64, v0: f64, u1: f64, v1: f64, out: &mut [f64]) {
        out.fill(0.0);
        if self.width == 0 || self.height == 0 {
            return;
        }
        self.accumulate_at(u1, v1, 1.0, out);
        self.accumulate_at(u0, v1, -1.0, out);
        self.accumulate_at(u1, v0, -1.0, out);
        self.accumulate_at(u0, v0, 1.0, out);
    }
}

/// Scales `v` to unit length; returns `false` (leaving it) when its norm is not a
/// positive finite number.
pub fn l2_normalise(v: &mut [f32]) -> bool {
    let n = v
        .iter()
        .map(|x| (*x as f64) * (*x as f64))
        .sum::<f64>()
        .sqrt();
    if !(n.is_finite() && n > 0.0) {
        return false;
    }
    for x in v.iter_mut() {
        *x = (*x as f64 / n) as f32;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Direct area-weighted sum, the definition `box_sum` must equal.
    fn brute(data: &[f32], c: usize, h: usize, w: usize, b: [f64; 4]) -> Vec<f64> {
        let mut out = vec![0.0; c];
        for y in 0..h {
            for x in 0..w {
                let ox = (b[2].min(x as f64 + 1.0) - b[0].max(x as f64)).max(0.0);
                let oy = (b[3].min(y as f64 + 1.0) - b[1].max(y as f64)).max(0.0);
                for (ch, o) in out.iter_mut().enumerate() {
                    *o += ox * oy * data[ch * h * w + y * w + x] as f64;
                }
            }
        }
        out
    }

    proptest! {
        #[test]
        fn box_sum_equals_area_weighted_sum(
            h in 1usize..7, w in 1usize..7, c in 1usize..4,
            seed in 0u32..1000,
            a in 0.0f64..1.0, b in 0.0f64..1.0, cc in 0.0f64..1.0, d in 0.0f64..1.0,
        ) {
            let data: Vec<f32> = (0..c * h * w)
                .map(|i| (((i as u32).wrapping_mul(2654435761) ^ seed) % 1000) as f32 / 100.0 - 5.0)
                .collect();
            let (u0, u1) = (a.min(b) * w as f64, a.max(b) * w as f64);
            let (v0, v1) = (cc.min(d) * h as f64, cc.max(d) * h as f64);
            let m = IntegralMap::new(&data, c, h, w, None).unwrap();
            let mut got = vec![0.0; c];
            m.box_sum(u0, v0, u1, v1, &mut got);
            let want = brute(&data, c, h, w, [u0, v0, u1, v1]);
            for (g, e) in got.iter().zip(&want) {
                prop_assert!((g - e).abs() < 1e-9, "got {g}, want {e}");
            }
        }
    }

    #[test]
    fn weights_multiply_cells_and_box_is_clipped() {
        let data = [1.0f32, 2.0, 3.0, 4.0];
        let weights = [1.0f32, 0.0, 0.5, 1.0];
        let m = IntegralMap::new(&data, 1, 2, 2, Some(&weights)).unwrap();
        let mut out = [0.0];
        m.box_sum(-5.0, -5.0, 9.0, 9.0, &mut out);
        assert!((out[0] - (1.0 + 0.0 + 1.5 + 4.0)).abs() < 1e-12);
        assert!(IntegralMap::new(&data, 1, 2, 3, None).is_none());
        assert!(IntegralMap::new(&data, 1, 2, 2, Some(&[1.0])).is_none());
    }

    #[test]
    fn normalise_rejects_zero() {
        let mut z = [0.0f32; 3];
        assert!(!l2_normalise(&mut z));
        let mut v = [3.0f32, 4.0];
        assert!(l2_normalise(&mut v));
        assert!((v[0] - 0.6).abs() < 1e-7 && (v[1] - 0.8).abs() < 1e-7);
    }
}
