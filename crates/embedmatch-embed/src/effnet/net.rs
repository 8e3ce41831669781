//! The EfficientNet-Lite0 forward pass on candle tensors, BatchNorm folded into the
//! convolution weights at load.
//!
//! Activations run as (channels, height, width) for one image: the dense embedder
//! has one frame (or tile) at a time, and 1×1 convolutions become one matrix
//! product each.

use super::arch::{block_specs, same_padding, BlockSpec, Tap, BN_EPS, RELU6_MAX};
use super::checkpoint::Checkpoint;
use super::depthwise::{depthwise_generic, DepthwiseOp};
use super::pointwise::PointwiseOp;
use super::stem::StemOp;
use super::EffnetError;
use candle_core::{Device, Tensor};
use std::sync::Arc;

/// A convolution's weights with its BatchNorm folded in.
struct Folded {
    /// (out, in·k·k) for pointwise layers; (out, in, k, k) for the stem.
    weight: Tensor,
    /// (out, 1, 1) or (out, 1).
    bias: Tensor,
    /// Host copies for the fused CPU op: weights (out × in) and bias (out).
    host: (Arc<Vec<f32>>, Arc<Vec<f32>>),
}

impl Folded {
    fn op(&self, relu6: bool) -> PointwiseOp {
        PointwiseOp {
            weights: self.host.0.clone(),
            bias: self.host.1.clone(),
            out_channels: self.host.1.len(),
            relu6,
        }
    }
}

struct Depthwise {
    op: DepthwiseOp,
    weight: Tensor,
    bias: Tensor,
}

struct Block {
    spec: BlockSpec,
    expand: Option<Folded>,
    depthwise: Depthwise,
    project: Folded,
}

/// A feature map copied to host memory: `data[c][y][x]`.
#[derive(Clone, Debug)]
pub struct FeatureMap {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

/// Activation buffers that the CPU forward reuses from tile to tile: at prep's
/// tile sizes a layer's output is tens to hundreds of MB, and a fresh
/// allocation per layer is returned to the kernel when dropped and faulted in
/// again page by page by the next (a fifth of prep's CPU time went to that).
/// One per concurrent forward.
#[derive(Default)]
pub struct Workspace {
    /// The current block's input; the block's output goes to `next`, then the two swap.
    x: Vec<f32>,
    next: Vec<f32>,
    /// A slice of an expansion (see [`expand_depthwise`]), and the head's output.
    hidden: Vec<f32>,
    depthwise: Vec<f32>,
    /// The stem's patch matrix.
    cols: Vec<f32>,
}

pub struct EffnetNet {
    device: Device,
    stem: Folded,
    blocks: Vec<Block>,
    head: Folded,
    fc_weight: Tensor,
    fc_bias: Tensor,
}

fn candle(e: candle_core::Error) -> EffnetError {
    EffnetError::Candle(e)
}

/// Per-channel scale and shift of an inference BatchNorm.
fn bn_affine(ck: &Checkpoint, prefix: &str) -> Result<(Vec<f32>, Vec<f32>), EffnetError> {
    let gamma = ck.get(&format!("{prefix}.weight"))?;
    let beta = ck.get(&format!("{prefix}.bias"))?;
    let mean = ck.get(&format!("{prefix}.running_mean"))?;
    let var = ck.get(&format!("{prefix}.running_var"))?;
    let mut scale = Vec::with_capacity(gamma.len());
    let mut shift = Vec::with_capacity(gamma.len());
    for i in 0..gamma.len() {
        let s = (gamma[i] as f64 / (var[i] as f64 + BN_EPS).sqrt()) as f32;
        scale.push(s);
        shift.push(beta[i] - mean[i] * s);
    }
    Ok((scale, shift))
}

/// Scales each output channel's weights (contiguous rows of `per_out` values).
fn fold(weight: &[f32], scale: &[f32]) -> Vec<f32> {
    let per_out = weight.len() / scale.len().max(1);
    weight
        .chunks(per_out.max(1))
        .zip(scale)
        .flat_map(|(row, &s)| row.iter().map(move |w| w * s))
        .collect()
}

impl EffnetNet {
    pub fn new(ck: &Checkpoint, device: &Device) -> Result<Self, EffnetError> {
        let folded = |conv: &str, bn: &str, shape: Vec<usize>| -> Result<Folded, EffnetError> {
            let (scale, shift) = bn_affine(ck, bn)?;
            let w = fold(ck.get(conv)?, &scale);
            let n = shift.len();
            Ok(Folded {
                weight: Tensor::from_vec(w.clone(), shape, device).map_err(candle)?,
                bias: Tensor::from_vec(shift.clone(), (n, 1), device).map_err(candle)?,
                host: (Arc::new(w), Arc::new(shift)),
            })
        };
        let stem = {
            let f = folded("_conv_stem.weight", "_bn0", vec![32, 3, 3, 3])?;
            Folded {
                bias: f.bias.reshape((1, 32, 1, 1)).map_err(candle)?,
                weight: f.weight,
                host: f.host,
            }
        };
        let mut blocks = Vec::new();
        for (i, spec) in block_specs().into_iter().enumerate() {
            let p = format!("_blocks.{i}");
            let hidden = spec.hidden_channels();
            let expand = if spec.expand_ratio != 1 {
                Some(folded(
                    &format!("{p}._expand_conv.weight"),
                    &format!("{p}._bn0"),
                    vec![hidden, spec.in_channels],
                )?)
            } else {
                None
            };
            let (scale, shift) = bn_affine(ck, &format!("{p}._bn1"))?;
            let w = fold(ck.get(&format!("{p}._depthwise_conv.weight"))?, &scale);
            let k = spec.kernel;
            let depthwise = Depthwise {
                weight: Tensor::from_vec(w.clone(), (hidden, k, k), device).map_err(candle)?,
                bias: Tensor::from_vec(shift.clone(), hidden, device).map_err(candle)?,
                op: DepthwiseOp {
                    kernel: k,
                    stride: spec.stride,
                    weights: Arc::new(w),
                    bias: Arc::new(shift),
                    relu6: true,
                },
            };
            let project = folded(
                &format!("{p}._project_conv.weight"),
                &format!("{p}._bn2"),
                vec![spec.out_channels, hidden],
            )?;
            blocks.push(Block {
                spec,
                expand,
                depthwise,
                project,
            });
        }
        let last = blocks.last().map_or(0, |b| b.spec.out_channels);
        let head = folded(
            "_conv_head.weight",
            "_bn1",
            vec![super::arch::HEAD_CHANNELS, last],
        )?;
        let fc_weight = Tensor::from_vec(
            ck.get("_fc.weight")?.to_vec(),
            (super::arch::NUM_CLASSES, super::arch::HEAD_CHANNELS),
            device,
        )
        .map_err(candle)?;
        let fc_bias = Tensor::from_vec(
            ck.get("_fc.bias")?.to_vec(),
            (1, super::arch::NUM_CLASSES),
            device,
        )
        .map_err(candle)?;
        Ok(Self {
            device: device.clone(),
            stem,
            blocks,
            head,
            fc_weight,
            fc_bias,
        })
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// 1×1 convolution on (C, H, W) → (C', H, W).
    fn pointwise(&self, f: &Folded, x: &Tensor, relu6: bool) -> candle_core::Result<Tensor> {
        if self.device.is_cpu() {
            return x.contiguous()?.apply_op1_no_bwd(&f.op(relu6));
        }
        let (c, h, w) = x.dims3()?;
        let y = f
            .weight
            .matmul(&x.reshape((c, h * w))?)?
            .broadcast_add(&f.bias)?;
        let y = if relu6 { y.clamp(0f32, RELU6_MAX)? } else { y };
        y.reshape(((), h, w))
    }

    fn depthwise(&self, d: &Depthwise, x: &Tensor) -> candle_core::Result<Tensor> {
        if self.device.is_cpu() {
            x.contiguous()?.apply_op1_no_bwd(&d.op)
        } else {
            depthwise_generic(x, &d.weight, &d.bias, d.op.kernel, d.op.stride, true)
        }
    }

    fn stem(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if self.device.is_cpu() {
            let op = StemOp {
                pointwise: self.stem.op(true),
                kernel: 3,
                stride: 2,
            };
            return x.contiguous()?.apply_op1_no_bwd(&op);
        }
        let (_, h, w) = x.dims3()?;
        let (pt, pb) = same_padding(h, 3, 2);
        let (pl, pr) = same_padding(w, 3, 2);
        let xp = x
            .unsqueeze(0)?
            .pad_with_zeros(2, pt, pb)?
            .pad_with_zeros(3, pl, pr)?;
        xp.conv2d(&self.stem.weight, 0, 2, 1, 1)?
            .broadcast_add(&self.stem.bias)?
            .clamp(0f32, RELU6_MAX)?
            .squeeze(0)
    }

    fn block(&self, b: &Block, x: &Tensor) -> candle_core::Result<Tensor> {
        let hidden = match &b.expand {
            Some(e) => self.pointwise(e, x, true)?,
            None => x.clone(),
        };
        let y = self.depthwise(&b.depthwise, &hidden)?;
        if b.spec.has_skip() && self.device.is_cpu() {
            return y.apply_op2_no_bwd(&x.contiguous()?, &b.project.op(false));
        }
        let y = self.pointwise(&b.project, &y, false)?;
        if b.spec.has_skip() {
            y + x
        } else {
            Ok(y)
        }
    }

    /// Runs the network on a normalised (3, H, W) input as far as the deepest of
    /// `taps` needs, returning those feature maps in the order asked.
    pub fn features(&self, input: &Tensor, taps: &[Tap]) -> Result<Vec<Tensor>, EffnetError> {
        let deepest = taps.iter().map(|t| t.depth()).max().unwrap_or(0);
        let mut out: Vec<Option<Tensor>> = vec![None; taps.len()];
        let mut x = self.stem(input).map_err(candle)?;
        for (i, b) in self.blocks.iter().enumerate() {
            if i + 1 > deepest {
                break;
            }
            x = self.block(b, &x).map_err(candle)?;
            for (slot, t) in out.iter_mut().zip(taps) {
                if *t == Tap::Block(i) {
                    *slot = Some(x.clone());
                }
            }
        }
        if taps.contains(&Tap::Head) {
            let head = self.pointwise(&self.head, &x, true).map_err(candle)?;
            for (slot, t) in out.iter_mut().zip(taps) {
                if *t == Tap::Head {
                    *slot = Some(head.clone());
                }
            }
        }
        in_tap_order(out, taps)
    }

    /// [`Self::features`] on the CPU, from a host (3, h, w) input, in `ws`'s
    /// buffers: the same custom ops without a tensor (and an allocation) per layer.
    pub fn features_host(
        &self,
        input: &[f32],
        (h, w): (usize, usize),
        taps: &[Tap],
        ws: &mut Workspace,
    ) -> Result<Vec<FeatureMap>, EffnetError> {
        let Workspace {
            x,
            next,
            hidden,
            depthwise,
            cols,
        } = ws;
        let deepest = taps.iter().map(|t| t.depth()).max().unwrap_or(0);
        let mut out: Vec<Option<FeatureMap>> = vec![None; taps.len()];
        let stem = StemOp {
            pointwise: self.stem.op(true),
            kernel: 3,
            stride: 2,
        };
        let (mut h, mut w) = stem.run_into(input, (3, h, w), cols, x).map_err(candle)?;
        let mut c = self.stem.host.1.len();
        let keep = |out: &mut [Option<FeatureMap>],
                    tap: Tap,
                    data: &[f32],
                    shape: (usize, usize, usize)| {
            for (slot, t) in out.iter_mut().zip(taps) {
                if *t == tap {
                    *slot = Some(FeatureMap {
                        channels: shape.0,
                        height: shape.1,
                        width: shape.2,
                        data: data.to_vec(),
                    });
                }
            }
        };
        for (i, b) in self.blocks.iter().enumerate() {
            if i + 1 > deepest {
                break;
            }
            let hidden_c = b.spec.hidden_channels();
            let dw = &b.depthwise.op;
            let (ho, wo) = match &b.expand {
                Some(e) => expand_depthwise(&e.op(true), dw, x, (c, h, w), hidden, depthwise),
                None => dw.run_into(x, hidden_c, h, w, depthwise),
            }
            .map_err(candle)?;
            let residual = b.spec.has_skip().then_some(x.as_slice());
            b.project
                .op(false)
                .run_into(depthwise, hidden_c, ho * wo, residual, next)
                .map_err(candle)?;
            std::mem::swap(x, next);
            (c, h, w) = (b.spec.out_channels, ho, wo);
            keep(&mut out, Tap::Block(i), x, (c, h, w));
        }
        if taps.contains(&Tap::Head) {
            self.head
                .op(true)
                .run_into(x, c, h * w, None, hidden)
                .map_err(candle)?;
            keep(&mut out, Tap::Head, hidden, (self.head.host.1.len(), h, w));
        }
        in_tap_order(out, taps)
    }

    /// Globally pooled head features (1280) and the 1000 ImageNet logits.
    pub fn classify(&self, input: &Tensor) -> Result<(Vec<f32>, Vec<f32>), EffnetError> {
        let head = self.features(input, &[Tap::Head])?.remove(0);
        let pooled = head
            .flatten_from(1)
            .and_then(|t| t.mean(1))
            .map_err(candle)?;
        let logits = pooled
            .unsqueeze(0)
            .and_then(|p| p.matmul(&self.fc_weight.t()?))
            .and_then(|l| l.broadcast_add(&self.fc_bias))
            .and_then(|l| l.squeeze(0))
            .map_err(candle)?;
        Ok((
            pooled.to_vec1::<f32>().map_err(candle)?,
            logits.to_vec1::<f32>().map_err(candle)?,
        ))
    }
}

/// Hidden channels expanded at a time by [`expand_depthwise`].
const EXPAND_SLICE: usize = 16;

/// A block's expansion and depthwise layer, [`EXPAND_SLICE`] hidden channels at
/// a time: each slice is expanded into `slice`, then convolved into its planes
/// of `out`. The whole expansion is never held: at a prep band's size block 1's
/// alone is 96 channels at half resolution, a quarter of a GB.
fn expand_depthwise(
    expand: &PointwiseOp,
    depthwise: &DepthwiseOp,
    x: &[f32],
    (c, h, w): (usize, usize, usize),
    slice: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> candle_core::Result<(usize, usize)> {
    let hidden = expand.out_channels;
    let s = depthwise.stride.max(1);
    let plane = h.div_ceil(s) * w.div_ceil(s);
    let n = hidden * plane;
    out.clear();
    out.reserve(n);
    let mut size = (h.div_ceil(s), w.div_ceil(s));
    for start in (0..hidden).step_by(EXPAND_SLICE) {
        let rows = start..(start + EXPAND_SLICE).min(hidden);
        expand.rows_into(x, c, h * w, rows.clone(), None, slice)?;
        let dst = &mut out.spare_capacity_mut()[rows.start * plane..rows.end * plane];
        size = depthwise.channels_into(slice, rows, (h, w), dst)?;
    }
    // SAFETY: the slices cover the first n values and `channels_into` wrote
    // every value of each.
    unsafe { out.set_len(n) };
    Ok(size)
}

/// The feature maps filled for `taps`, in their order; an error names a tap the
/// network never reached.
fn in_tap_order<T>(maps: Vec<Option<T>>, taps: &[Tap]) -> Result<Vec<T>, EffnetError> {
    maps.into_iter()
        .zip(taps)
        .map(|(m, tap)| {
            m.ok_or_else(|| EffnetError::InvalidConfig(format!("no feature layer {}", tap.name())))
        })
        .collect()
}

/// Copies a (C, H, W) tensor to the host.
pub fn to_feature_map(t: &Tensor) -> Result<FeatureMap, EffnetError> {
    let (channels, height, width) = t.dims3().map_err(candle)?;
    let data = t
        .flatten_all()
        .and_then(|f| f.to_vec1::<f32>())
        .map_err(candle)?;
    Ok(FeatureMap {
        channels,
        height,
        width,
        data,
    })
}
