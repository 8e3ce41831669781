//! Depthwise convolution with TF-same padding, folded BatchNorm bias and optional
//! ReLU6, as one pass.
//!
//! candle's grouped `conv2d` runs one convolution per group, i.e. up to 1152 tiny
//! convolutions per layer here, which dominates the forward time; this op does the
//! whole layer in a single sweep per channel plane on the CPU. Other devices use
//! [`depthwise_generic`], a sum of k² shifted, per-channel-scaled views that any
//! backend runs (and that the CPU kernel is tested against).

use super::arch::{same_padding, RELU6_MAX};
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::sync::Arc;

#[derive(Clone)]
pub struct DepthwiseOp {
    pub kernel: usize,
    pub stride: usize,
    /// (channels, kernel, kernel), BatchNorm scale folded in.
    pub weights: Arc<Vec<f32>>,
    /// (channels), BatchNorm shift.
    pub bias: Arc<Vec<f32>>,
    pub relu6: bool,
}

impl DepthwiseOp {
    fn plane(&self, ch: usize, x: &[f32], h: usize, w: usize, out: &mut [f32]) {
        let k = self.kernel;
        let s = self.stride;
        let ho = h.div_ceil(s);
        let wo = w.div_ceil(s);
        let (pt, _) = same_padding(h, k, s);
        let (pl, _) = same_padding(w, k, s);
        let wk = &self.weights[ch * k * k..(ch + 1) * k * k];
        let b = self.bias[ch];
        for oy in 0..ho {
            let orow = &mut out[oy * wo..(oy + 1) * wo];
            orow.fill(b);
            for ky in 0..k {
                let iy = (oy * s + ky) as isize - pt as isize;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                let irow = &x[iy as usize * w..(iy as usize + 1) * w];
                for kx in 0..k {
                    let wv = wk[ky * k + kx];
                    // Output columns whose input column s·ox + kx − pl lies in [0, w).
                    let lo = pl.saturating_sub(kx).div_ceil(s);
                    let hi = ((w + pl).saturating_sub(kx)).div_ceil(s).min(wo);
                    if lo >= hi {
                        continue;
                    }
                    let first = lo * s + kx - pl;
                    if s == 1 {
                        let src = &irow[first..first + (hi - lo)];
                        for (o, i) in orow[lo..hi].iter_mut().zip(src) {
                            *o += wv * i;
                        }
                    } else {
                        let src = irow[first..].iter().step_by(s);
                        for (o, i) in orow[lo..hi].iter_mut().zip(src) {
                            *o += wv * i;
                        }
                    }
                }
            }
            if self.relu6 {
                for o in orow.iter_mut() {
                    *o = o.clamp(0.0, RELU6_MAX);
                }
            }
        }
    }
}

impl CustomOp1 for DepthwiseOp {
    fn name(&self) -> &'static str {
        "effnet-depthwise"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("depthwise: f32 input expected");
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("depthwise: contiguous input expected");
        };
        let &[c, h, w] = layout.dims() else {
            candle_core::bail!("depthwise: (channels, height, width) input expected");
        };
        if self.bias.len() != c || self.weights.len() != c * self.kernel * self.kernel {
            candle_core::bail!(
                "depthwise: {c} input channels, weights for {}",
                self.bias.len()
            );
        }
        let x = &data[start..end];
        let ho = h.div_ceil(self.stride);
        let wo = w.div_ceil(self.stride);
        let mut out = vec![0f32; c * ho * wo];
        if ho * wo > 0 {
            out.par_chunks_mut(ho * wo)
                .enumerate()
                .for_each(|(ch, o)| self.plane(ch, &x[ch * h * w..(ch + 1) * h * w], h, w, o));
        }
        Ok((CpuStorage::F32(out), Shape::from((c, ho, wo))))
    }
}

/// The same layer from ordinary tensor ops, for any device: `x` (C, H, W),
/// `weights` (C, k, k), `bias` (C).
pub fn depthwise_generic(
    x: &Tensor,
    weights: &Tensor,
    bias: &Tensor,
    kernel: usize,
    stride: usize,
    relu6: bool,
) -> candle_core::Result<Tensor> {
    let (c, h, w) = x.dims3()?;
    let (pt, _) = same_padding(h, kernel, stride);
    let (pl, _) = same_padding(w, kernel, stride);
    let ho = h.div_ceil(stride);
    let wo = w.div_ceil(stride);
    // Pad so that every shifted view of stride·ho rows exists.
    let need_h = kernel - 1 + stride * ho;
    let need_w = kernel - 1 + stride * wo;
    let xp = x
        .pad_with_zeros(1, pt, need_h - h - pt)?
        .pad_with_zeros(2, pl, need_w - w - pl)?;
    let mut acc = bias
        .reshape((c, 1, 1))?
        .broadcast_as((c, ho, wo))?
        .contiguous()?;
    for ky in 0..kernel {
        for kx in 0..kernel {
            let view = xp.narrow(1, ky, stride * ho)?.narrow(2, kx, stride * wo)?;
            let view = if stride == 1 {
                view
            } else {
                view.reshape((c, ho, stride, wo, stride))?
                    .narrow(2, 0, 1)?
                    .narrow(4, 0, 1)?
                    .reshape((c, ho, wo))?
            };
            let wv = weights.narrow(1, ky, 1)?.narrow(2, kx, 1)?; // (c, 1, 1)
            acc = (acc + view.broadcast_mul(&wv)?)?;
        }
    }
    if relu6 {
        acc = acc.clamp(0f32, RELU6_MAX)?;
    }
    Ok(acc)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32) * 4.0 - 2.0
            })
            .collect()
    }

    #[test]
    fn cpu_kernel_matches_generic_ops_for_odd_and_even_sizes() {
        let dev = Device::Cpu;
        for (k, s, h, w) in [
            (3, 1, 9, 8),
            (3, 2, 9, 8),
            (5, 2, 10, 7),
            (5, 1, 6, 11),
            (3, 2, 2, 2),
        ] {
            let c = 4;
            let x = Tensor::from_vec(pseudo_random(c * h * w, 1), (c, h, w), &dev).unwrap();
            let wv = pseudo_random(c * k * k, 2);
            let bv = pseudo_random(c, 3);
            let op = DepthwiseOp {
                kernel: k,
                stride: s,
                weights: Arc::new(wv.clone()),
                bias: Arc::new(bv.clone()),
                relu6: true,
            };
            let fast = x.apply_op1_no_bwd(&op).unwrap();
            let wt = Tensor::from_vec(wv, (c, k, k), &dev).unwrap();
            let bt = Tensor::from_vec(bv, c, &dev).unwrap();
            let slow = depthwise_generic(&x, &wt, &bt, k, s, true).unwrap();
            assert_eq!(fast.dims(), slow.dims(), "k{k} s{s} {h}x{w}");
            let diff = (fast - slow)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(diff < 1e-5, "k{k} s{s} {h}x{w}: max diff {diff}");
        }
    }
}
