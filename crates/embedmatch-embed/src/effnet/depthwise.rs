//! Depthwise convolution with TF-same padding, folded BatchNorm bias and optional
//! ReLU6, as one pass.
//!
//! candle's grouped `conv2d` runs one convolution per group, i.e. up to 1152 tiny
//! convolutions per layer here, which dominates the forward time; this op does the
//! whole layer in a single sweep per channel plane on the CPU: the plane is
//! zero-padded and split into column phases once, then each block of output
//! columns gathers its k² taps in registers (AVX2 + FMA where the CPU has them)
//! and is stored once. Other devices use
//! [`depthwise_generic`], a sum of k² shifted, per-channel-scaled views that any
//! backend runs (and that the CPU kernel is tested against).

use super::arch::{same_padding, RELU6_MAX};
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;
use std::mem::MaybeUninit;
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

/// Output columns accumulated in registers at once: every tap is one fused
/// multiply-add over the block, and the block is stored once, not k² times.
const BLOCK: usize = 16;

/// The largest kernel's taps (5 × 5).
const MAX_TAPS: usize = 25;

/// One channel plane's geometry.
#[derive(Clone, Copy)]
struct Plane {
    kernel: usize,
    stride: usize,
    /// Output size.
    ho: usize,
    wo: usize,
    /// Rows and columns of each column phase of the zero-padded input.
    hp: usize,
    wq: usize,
}

impl DepthwiseOp {
    /// Copies a channel plane into `scratch` zero-padded and split into
    /// `stride` column phases (phase p holds padded columns p, p + s, p + 2s, …),
    /// so that the taps of consecutive output columns read consecutive values
    /// for any stride.
    #[inline(always)]
    fn pad_into(&self, x: &[f32], h: usize, w: usize, scratch: &mut Vec<f32>) -> Plane {
        let (k, s) = (self.kernel, self.stride);
        let (ho, wo) = (h.div_ceil(s), w.div_ceil(s));
        let (pt, _) = same_padding(h, k, s);
        let (pl, _) = same_padding(w, k, s);
        let hp = (ho - 1) * s + k;
        let wq = wo + (k - 1) / s;
        // Every value is written below (copied or zeroed), so a reused scratch
        // is not cleared first.
        scratch.resize(s * hp * wq, 0.0);
        for p in 0..s {
            // Phase columns j whose input column s·j + p − pl lies in [0, w).
            let j0 = pl.saturating_sub(p).div_ceil(s).min(wq);
            let j1 = (w + pl).saturating_sub(p).div_ceil(s).clamp(j0, wq);
            for r in 0..hp {
                let dst = &mut scratch[(p * hp + r) * wq..(p * hp + r + 1) * wq];
                let Some(iy) = r.checked_sub(pt).filter(|&iy| iy < h) else {
                    dst.fill(0.0);
                    continue;
                };
                dst[..j0].fill(0.0);
                dst[j1..].fill(0.0);
                if j0 == j1 {
                    continue;
                }
                let irow = &x[iy * w..(iy + 1) * w];
                let first = s * j0 + p - pl;
                if s == 1 {
                    dst[j0..j1].copy_from_slice(&irow[first..first + (j1 - j0)]);
                } else {
                    for (d, v) in dst[j0..j1].iter_mut().zip(irow[first..].iter().step_by(s)) {
                        *d = *v;
                    }
                }
            }
        }
        Plane {
            kernel: k,
            stride: s,
            ho,
            wo,
            hp,
            wq,
        }
    }

    /// One channel plane into `out` (every element written).
    fn plane(&self, input: ChannelPlane<'_>, out: &mut [MaybeUninit<f32>], scratch: &mut Vec<f32>) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU supports the features the function is compiled for.
                unsafe { plane_avx2(self, input, out, scratch) };
                return;
            }
        }
        plane_impl::<false>(self, input, out, scratch);
    }
}

/// One input channel: its index (which taps and bias apply) and its `h × w`
/// row-major plane.
#[derive(Clone, Copy)]
struct ChannelPlane<'a> {
    channel: usize,
    x: &'a [f32],
    h: usize,
    w: usize,
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn plane_avx2(
    op: &DepthwiseOp,
    input: ChannelPlane<'_>,
    out: &mut [MaybeUninit<f32>],
    scratch: &mut Vec<f32>,
) {
    plane_impl::<true>(op, input, out, scratch)
}

/// Padding and accumulation together, so that both are compiled for the
/// dispatched instruction set (the stride-2 phase split vectorises too).
#[inline(always)]
fn plane_impl<const FMA: bool>(
    op: &DepthwiseOp,
    input: ChannelPlane<'_>,
    out: &mut [MaybeUninit<f32>],
    scratch: &mut Vec<f32>,
) {
    let ChannelPlane {
        channel: ch,
        x,
        h,
        w,
    } = input;
    let geometry = op.pad_into(x, h, w, scratch);
    let k = op.kernel;
    let taps = &op.weights[ch * k * k..(ch + 1) * k * k];
    accumulate::<FMA>(geometry, taps, op.bias[ch], op.relu6, scratch, out);
}

/// The output plane from the padded phases: bias plus the k² taps, in the
/// order ky, kx, then ReLU6. `FMA`: fused multiply-add (only where the CPU has
/// it; elsewhere `mul_add` is a library call).
#[inline(always)]
fn accumulate<const FMA: bool>(
    g: Plane,
    taps: &[f32],
    bias: f32,
    relu6: bool,
    padded: &[f32],
    out: &mut [MaybeUninit<f32>],
) {
    let (k, s) = (g.kernel, g.stride);
    let madd = |acc: f32, w: f32, v: f32| if FMA { w.mul_add(v, acc) } else { acc + w * v };
    let finish = |v: f32| if relu6 { v.clamp(0.0, RELU6_MAX) } else { v };
    // Where tap (ky, kx) of output (0, 0) reads in `padded`; row oy adds s·oy rows.
    let mut base = [0usize; MAX_TAPS];
    for ky in 0..k {
        for kx in 0..k {
            base[ky * k + kx] = ((kx % s) * g.hp + ky) * g.wq + kx / s;
        }
    }
    let (base, taps) = (&base[..k * k], &taps[..k * k]);
    for oy in 0..g.ho {
        let row0 = s * oy * g.wq;
        let orow = &mut out[oy * g.wo..(oy + 1) * g.wo];
        let mut ox = 0;
        while ox + BLOCK <= g.wo {
            let mut acc = [bias; BLOCK];
            for (&b, &w) in base.iter().zip(taps) {
                let src = &padded[row0 + b + ox..row0 + b + ox + BLOCK];
                for (a, v) in acc.iter_mut().zip(src) {
                    *a = madd(*a, w, *v);
                }
            }
            for (o, a) in orow[ox..ox + BLOCK].iter_mut().zip(acc) {
                o.write(finish(a));
            }
            ox += BLOCK;
        }
        for (ox, o) in orow.iter_mut().enumerate().skip(ox) {
            let mut acc = bias;
            for (&b, &w) in base.iter().zip(taps) {
                acc = madd(acc, w, padded[row0 + b + ox]);
            }
            o.write(finish(acc));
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
        let mut out = Vec::new();
        let (ho, wo) = self.run_into(&data[start..end], c, h, w, &mut out)?;
        Ok((CpuStorage::F32(out), Shape::from((c, ho, wo))))
    }
}

impl DepthwiseOp {
    /// The layer on a `c × h × w` row-major input, into `out` (its allocation
    /// reused, as for [`super::pointwise::PointwiseOp::run_into`]); returns the
    /// output height and width.
    pub(super) fn run_into(
        &self,
        x: &[f32],
        c: usize,
        h: usize,
        w: usize,
        out: &mut Vec<f32>,
    ) -> candle_core::Result<(usize, usize)> {
        if self.bias.len() != c {
            candle_core::bail!(
                "depthwise: {c} input channels, weights for {}",
                self.bias.len()
            );
        }
        let (ho, wo) = (
            h.div_ceil(self.stride.max(1)),
            w.div_ceil(self.stride.max(1)),
        );
        let n = c * ho * wo;
        out.clear();
        out.reserve(n);
        self.channels_into(x, 0..c, (h, w), &mut out.spare_capacity_mut()[..n])?;
        // SAFETY: `channels_into` wrote every one of the first n values.
        unsafe { out.set_len(n) };
        Ok((ho, wo))
    }

    /// Channels `channels` of the layer: `x` holds just those input planes
    /// (`channels.len() × h × w`), `out` receives just their output planes, every
    /// value written. Returns the output height and width.
    pub(super) fn channels_into(
        &self,
        x: &[f32],
        channels: std::ops::Range<usize>,
        (h, w): (usize, usize),
        out: &mut [MaybeUninit<f32>],
    ) -> candle_core::Result<(usize, usize)> {
        let k2 = self.kernel * self.kernel;
        if self.stride == 0 || self.kernel == 0 || k2 > MAX_TAPS {
            candle_core::bail!(
                "depthwise: kernel {} stride {} unsupported",
                self.kernel,
                self.stride
            );
        }
        if channels.start > channels.end
            || channels.end > self.bias.len()
            || self.weights.len() != self.bias.len() * k2
        {
            candle_core::bail!(
                "depthwise: channels {channels:?}, weights for {}",
                self.bias.len()
            );
        }
        let ho = h.div_ceil(self.stride);
        let wo = w.div_ceil(self.stride);
        let c = channels.len();
        if x.len() < c * h * w || out.len() != c * ho * wo {
            candle_core::bail!("depthwise: buffers are not {c} planes of {h} × {w} → {ho} × {wo}");
        }
        if c * ho * wo > 0 {
            out.par_chunks_mut(ho * wo)
                .enumerate()
                .for_each_init(Vec::new, |scratch, (i, o)| {
                    self.plane(
                        ChannelPlane {
                            channel: channels.start + i,
                            x: &x[i * h * w..(i + 1) * h * w],
                            h,
                            w,
                        },
                        o,
                        scratch,
                    )
                });
        }
        Ok((ho, wo))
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
    use super::super::test_values::pseudo_random;
    use super::*;
    use candle_core::Device;

    #[test]
    fn portable_accumulation_matches_the_dispatched_one() {
        let (c, h, w, k, s) = (1, 23, 45, 5, 2);
        let x = pseudo_random(c * h * w, 4, 2.0);
        let op = DepthwiseOp {
            kernel: k,
            stride: s,
            weights: Arc::new(pseudo_random(k * k, 5, 2.0)),
            bias: Arc::new(pseudo_random(1, 6, 2.0)),
            relu6: false,
        };
        let mut scratch = Vec::new();
        let n = h.div_ceil(s) * w.div_ceil(s);
        // Written with zeros first, so reading them back is sound either way.
        let mut dispatched = vec![MaybeUninit::new(0f32); n];
        let input = ChannelPlane {
            channel: 0,
            x: &x,
            h,
            w,
        };
        op.plane(input, &mut dispatched, &mut scratch);
        let g = op.pad_into(&x, h, w, &mut scratch);
        let mut portable = vec![MaybeUninit::new(0f32); n];
        accumulate::<false>(g, &op.weights, op.bias[0], false, &scratch, &mut portable);
        // SAFETY: every element was initialised above.
        let read = |v: &[MaybeUninit<f32>]| -> Vec<f32> {
            v.iter().map(|x| unsafe { x.assume_init() }).collect()
        };
        let (dispatched, portable) = (read(&dispatched), read(&portable));
        let diff = dispatched
            .iter()
            .zip(&portable)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(diff < 1e-5, "max diff {diff}");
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
            // Wide enough for whole register blocks plus a tail.
            (3, 1, 20, 37),
            (5, 2, 33, 40),
            (3, 2, 64, 64),
            (5, 1, 17, 16),
        ] {
            let c = 4;
            let x = Tensor::from_vec(pseudo_random(c * h * w, 1, 2.0), (c, h, w), &dev).unwrap();
            let wv = pseudo_random(c * k * k, 2, 2.0);
            let bv = pseudo_random(c, 3, 2.0);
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
