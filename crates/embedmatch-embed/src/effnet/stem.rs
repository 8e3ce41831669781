//! The stem convolution (3×3, stride 2, 3 → 32 channels, TF-same padding,
//! folded BatchNorm, ReLU6) as im2col plus one GEMM on the CPU.
//!
//! candle's `conv2d` took 13 % of the block-10 forward of a 512 px frame for
//! this single layer; laid out as a 27-row patch matrix the same work is one
//! small-K matrix product through [`PointwiseOp`], bias and ReLU6 included.

use super::arch::same_padding;
use super::pointwise::{f32_input, PointwiseOp};
use candle_core::{CpuStorage, CustomOp1, Layout, Shape};
use rayon::prelude::*;

#[derive(Clone)]
pub struct StemOp {
    /// Weights (out, in·k·k) in (in, ky, kx) order, as the checkpoint stores them.
    pub pointwise: PointwiseOp,
    pub kernel: usize,
    pub stride: usize,
}

impl StemOp {
    /// The patch matrix: row (ci, ky, kx), column (oy, ox), zero where the tap
    /// falls in the padding.
    fn im2col_into(&self, x: &[f32], c: usize, h: usize, w: usize, cols: &mut Vec<f32>) {
        let (k, s) = (self.kernel, self.stride);
        let (ho, wo) = (h.div_ceil(s), w.div_ceil(s));
        let (pt, _) = same_padding(h, k, s);
        let (pl, _) = same_padding(w, k, s);
        let hw = ho * wo;
        cols.clear();
        cols.resize(c * k * k * hw, 0.0);
        if hw == 0 {
            return;
        }
        cols.par_chunks_mut(hw).enumerate().for_each(|(r, dst)| {
            let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
            let plane = &x[ci * h * w..(ci + 1) * h * w];
            // Output columns whose input column s·ox + kx − pl lies in [0, w).
            let lo = pl.saturating_sub(kx).div_ceil(s);
            let hi = (w + pl).saturating_sub(kx).div_ceil(s).min(wo);
            if lo >= hi {
                return;
            }
            let first = lo * s + kx - pl;
            for oy in 0..ho {
                let Some(iy) = (oy * s + ky).checked_sub(pt).filter(|&iy| iy < h) else {
                    continue;
                };
                let irow = &plane[iy * w..(iy + 1) * w];
                let drow = &mut dst[oy * wo + lo..oy * wo + hi];
                for (d, v) in drow.iter_mut().zip(irow[first..].iter().step_by(s)) {
                    *d = *v;
                }
            }
        });
    }

    /// The layer on a `c × h × w` input into `out`, with `cols` as the patch
    /// matrix; both allocations are reused. Returns the output height and width.
    pub(super) fn run_into(
        &self,
        x: &[f32],
        (c, h, w): (usize, usize, usize),
        cols: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) -> candle_core::Result<(usize, usize)> {
        if x.len() < c * h * w {
            candle_core::bail!("stem: input shorter than {c} × {h} × {w}");
        }
        let (ho, wo) = (h.div_ceil(self.stride), w.div_ceil(self.stride));
        self.im2col_into(x, c, h, w, cols);
        self.pointwise
            .run_into(cols, c * self.kernel * self.kernel, ho * wo, None, out)?;
        Ok((ho, wo))
    }
}

impl CustomOp1 for StemOp {
    fn name(&self) -> &'static str {
        "effnet-stem"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = f32_input(storage, layout, "input")?;
        let (mut cols, mut out) = (Vec::new(), Vec::new());
        let (ho, wo) = self.run_into(x, (c, h, w), &mut cols, &mut out)?;
        Ok((
            CpuStorage::F32(out),
            Shape::from((self.pointwise.out_channels, ho, wo)),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_values::pseudo_random;
    use super::*;
    use crate::effnet::arch::RELU6_MAX;
    use candle_core::{Device, Tensor};
    use std::sync::Arc;

    #[test]
    fn im2col_gemm_matches_candle_conv2d_with_same_padding() {
        let dev = Device::Cpu;
        for (h, w) in [(17, 22), (16, 16), (3, 40), (2, 2)] {
            let (co, ci, k, s) = (32, 3, 3, 2);
            let x = Tensor::from_vec(pseudo_random(ci * h * w, 1, 1.0), (ci, h, w), &dev).unwrap();
            let wv = pseudo_random(co * ci * k * k, 2, 1.0);
            let bv = pseudo_random(co, 3, 1.0);
            let op = StemOp {
                pointwise: PointwiseOp {
                    weights: Arc::new(wv.clone()),
                    bias: Arc::new(bv.clone()),
                    out_channels: co,
                    relu6: true,
                },
                kernel: k,
                stride: s,
            };
            let fast = x.apply_op1_no_bwd(&op).unwrap();
            let (pt, pb) = same_padding(h, k, s);
            let (pl, pr) = same_padding(w, k, s);
            let wt = Tensor::from_vec(wv, (co, ci, k, k), &dev).unwrap();
            let bt = Tensor::from_vec(bv, (1, co, 1, 1), &dev).unwrap();
            let slow = x
                .unsqueeze(0)
                .and_then(|t| t.pad_with_zeros(2, pt, pb))
                .and_then(|t| t.pad_with_zeros(3, pl, pr))
                .and_then(|t| t.conv2d(&wt, 0, s, 1, 1))
                .and_then(|t| t.broadcast_add(&bt))
                .and_then(|t| t.clamp(0f32, RELU6_MAX))
                .and_then(|t| t.squeeze(0))
                .unwrap();
            assert_eq!(fast.dims(), slow.dims(), "{h}x{w}");
            let diff = (fast - slow)
                .and_then(|d| d.abs())
                .and_then(|d| d.flatten_all())
                .and_then(|d| d.max(0))
                .and_then(|d| d.to_scalar::<f32>())
                .unwrap();
            assert!(diff < 1e-5, "{h}x{w}: max diff {diff}");
        }
    }
}
