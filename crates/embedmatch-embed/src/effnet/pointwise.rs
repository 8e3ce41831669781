//! 1×1 convolution with folded BatchNorm bias, optional ReLU6 and optional
//! residual, as one GEMM on the CPU.
//!
//! candle's `matmul` + `broadcast_add` + `clamp` (+ the block's residual `add`)
//! walk the `C' × H·W` output up to four times and allocate for each; at the
//! dense frame sizes here the early layers' outputs are several MB, so those
//! passes cost as much as the products. Here the GEMM writes the product
//! without reading its destination, and one pass adds the bias (or the bias
//! plus the residual, summed first as the earlier bias-first accumulation did)
//! and clamps.

use super::arch::RELU6_MAX;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape};
use rayon::prelude::*;
use std::sync::Arc;

/// Output rows per task when filling and clamping.
const ROWS_PER_TASK: usize = 8;

#[derive(Clone)]
pub struct PointwiseOp {
    /// (out channels, in channels), BatchNorm scale folded in.
    pub weights: Arc<Vec<f32>>,
    /// (out channels), BatchNorm shift.
    pub bias: Arc<Vec<f32>>,
    pub out_channels: usize,
    pub relu6: bool,
}

pub(super) fn f32_input<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    what: &str,
) -> candle_core::Result<(&'a [f32], usize, usize, usize)> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("pointwise: f32 {what} expected");
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("pointwise: contiguous {what} expected");
    };
    let &[c, h, w] = layout.dims() else {
        candle_core::bail!("pointwise: (channels, height, width) {what} expected");
    };
    Ok((&data[start..end], c, h, w))
}

impl PointwiseOp {
    /// `W·x + bias` (plus `residual`), ReLU6 if set: `x` is `c × hw` row-major.
    pub(super) fn run(
        &self,
        x: &[f32],
        c: usize,
        hw: usize,
        residual: Option<&[f32]>,
    ) -> candle_core::Result<Vec<f32>> {
        let mut out = Vec::new();
        self.run_into(x, c, hw, residual, &mut out)?;
        Ok(out)
    }

    /// [`Self::run`] into `out`, whose allocation is reused: at prep's tile sizes
    /// an output is tens to hundreds of MB, and a fresh one per layer costs as
    /// much in page faults as the product itself.
    pub(super) fn run_into(
        &self,
        x: &[f32],
        c: usize,
        hw: usize,
        residual: Option<&[f32]>,
        out: &mut Vec<f32>,
    ) -> candle_core::Result<()> {
        self.rows_into(x, c, hw, 0..self.out_channels, residual, out)
    }

    /// Output channels `rows` only (their weights rows and biases), into `out`
    /// as a `rows.len() × hw` matrix: a slice of an expansion, for a depthwise
    /// layer to consume before the next slice is made.
    pub(super) fn rows_into(
        &self,
        x: &[f32],
        c: usize,
        hw: usize,
        rows: std::ops::Range<usize>,
        residual: Option<&[f32]>,
        out: &mut Vec<f32>,
    ) -> candle_core::Result<()> {
        if self.weights.len() != self.out_channels * c || self.bias.len() != self.out_channels {
            candle_core::bail!(
                "pointwise: {c} input channels, weights for {}",
                self.weights.len() / self.out_channels.max(1)
            );
        }
        if rows.start > rows.end || rows.end > self.out_channels {
            candle_core::bail!(
                "pointwise: rows {rows:?} of {} output channels",
                self.out_channels
            );
        }
        let co = rows.len();
        let weights = &self.weights[rows.start * c..rows.end * c];
        let bias = &self.bias[rows];
        if x.len() < c * hw || residual.is_some_and(|r| r.len() < co * hw) {
            candle_core::bail!("pointwise: input shorter than {c} × {hw}");
        }
        out.clear();
        if hw == 0 {
            return Ok(());
        }
        let n = co * hw;
        out.reserve(n);
        let parallelism = crate::gemm_parallelism();
        // SAFETY: W is co × c row-major, x is c × hw row-major, and the output
        // co × hw row-major in `out`'s reserved capacity; the lengths were
        // checked above. Without `read_dst` the product overwrites every value
        // of the output, which is therefore initialised afterwards.
        unsafe {
            gemm::gemm(
                co,
                hw,
                c,
                out.spare_capacity_mut().as_mut_ptr().cast::<f32>(),
                1,
                hw as isize,
                false,
                weights.as_ptr(),
                1,
                c as isize,
                x.as_ptr(),
                1,
                hw as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                parallelism,
            );
            out.set_len(n);
        }
        // Bias (plus the residual) and ReLU6 in one pass over the product.
        let relu6 = self.relu6;
        let finish = move |v: f32| if relu6 { v.clamp(0.0, RELU6_MAX) } else { v };
        out.par_chunks_mut(hw * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(t, rows)| {
                for (i, row) in rows.chunks_mut(hw).enumerate() {
                    let o = t * ROWS_PER_TASK + i;
                    let b = bias[o];
                    match residual {
                        Some(r) => row
                            .iter_mut()
                            .zip(&r[o * hw..(o + 1) * hw])
                            .for_each(|(v, rv)| *v = finish(*v + (b + rv))),
                        None => row.iter_mut().for_each(|v| *v = finish(*v + b)),
                    }
                }
            });
        Ok(())
    }
}

impl CustomOp1 for PointwiseOp {
    fn name(&self) -> &'static str {
        "effnet-pointwise"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = f32_input(storage, layout, "input")?;
        let out = self.run(x, c, h * w, None)?;
        Ok((CpuStorage::F32(out), Shape::from((self.out_channels, h, w))))
    }
}

/// The projection of a block with a skip connection: `op(x) + residual`.
impl CustomOp2 for PointwiseOp {
    fn name(&self) -> &'static str {
        "effnet-pointwise-residual"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, c, h, w) = f32_input(s1, l1, "input")?;
        let (r, rc, rh, rw) = f32_input(s2, l2, "residual")?;
        if (rc, rh, rw) != (self.out_channels, h, w) {
            candle_core::bail!(
                "pointwise: residual is {rc}×{rh}×{rw}, output {}×{h}×{w}",
                self.out_channels
            );
        }
        let out = self.run(x, c, h * w, Some(r))?;
        Ok((CpuStorage::F32(out), Shape::from((self.out_channels, h, w))))
    }
}
