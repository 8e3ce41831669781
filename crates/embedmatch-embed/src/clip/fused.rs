//! A CPU forward pass of the CLIP vision tower written for speed, on the same
//! validated weights as [`super::model::CandleClip`] and checked against the same
//! PyTorch fixtures.
//!
//! Why it exists: candle-transformers' graph spends much of its time outside the
//! matrix products (separate bias, residual and activation passes over
//! `batch × 50 × 3072` tensors, transposed copies of q/k/v, and one
//! thread-dispatched matmul per (image, head) in attention). Here
//! - bias and residual are folded into the GEMMs (the output buffer is pre-filled
//!   with the bias, or is the residual stream itself, and accumulated into);
//! - q, k, v come from one GEMM with the three weights stacked, and attention reads
//!   them in place through strides (no transposes), one single-threaded task per
//!   image running all its heads;
//! - QuickGELU, softmax and layer norm are single passes with a vectorisable exp.

use rayon::prelude::*;

use super::{ClipError, ClipVisionShape};
use crate::amx::{self, PackedBf16};
use crate::weights::SafetensorsFile;

/// Layer-norm epsilon of CLIP (`layer_norm_eps` in the Hugging Face config).
const LAYER_NORM_EPS: f32 = 1e-5;

/// QuickGELU's sigmoid slope: `x · σ(1.702 x)`.
const QUICK_GELU_SLOPE: f32 = 1.702;

/// Rows per task for the row-wise passes (layer norm, activation).
const ROWS_PER_TASK: usize = 32;

/// A `Linear.weight` (`out × k`), in f32, or packed for the AMX bf16 tiles
/// when the pass computes in bf16 and the product's sizes allow.
enum Weight {
    F32(Vec<f32>),
    Bf16(PackedBf16),
}

impl Weight {
    fn new(w: Vec<f32>, k: usize, bf16: bool) -> Weight {
        if bf16 && k > 0 {
            if let Some(p) = PackedBf16::pack(&w, w.len() / k, k) {
                return Weight::Bf16(p);
            }
        }
        Weight::F32(w)
    }
}

struct Layer {
    ln1_w: Vec<f32>,
    ln1_b: Vec<f32>,
    /// q (pre-scaled by `head_dim^-0.5`), k, v stacked: `3D × D`.
    qkv_w: Weight,
    qkv_b: Vec<f32>,
    out_w: Weight,
    out_b: Vec<f32>,
    ln2_w: Vec<f32>,
    ln2_b: Vec<f32>,
    fc1_w: Weight,
    fc1_b: Vec<f32>,
    fc2_w: Weight,
    fc2_b: Vec<f32>,
}

pub struct FusedClip {
    shape: ClipVisionShape,
    /// `D × (3·P·P)`, the conv kernel flattened in `(c, ky, kx)` order.
    patch_w: Weight,
    class_emb: Vec<f32>,
    pos_emb: Vec<f32>,
    pre_ln_w: Vec<f32>,
    pre_ln_b: Vec<f32>,
    layers: Vec<Layer>,
    post_ln_w: Vec<f32>,
    post_ln_b: Vec<f32>,
    proj_w: Weight,
}

fn read(file: &SafetensorsFile, name: &str) -> Result<Vec<f32>, ClipError> {
    let t = file.to_candle(name, candle_core::DType::F32, &candle_core::Device::Cpu)?;
    t.flatten_all()
        .and_then(|t| t.to_vec1())
        .map_err(|source| ClipError::Tensor {
            name: name.to_string(),
            source,
        })
}

impl FusedClip {
    /// With `bf16`, the large products run on AMX tiles in bf16 (the caller
    /// checks [`amx::available`]).
    pub fn new(
        file: &SafetensorsFile,
        shape: &ClipVisionShape,
        bf16: bool,
    ) -> Result<Self, ClipError> {
        let (d, inter) = (shape.hidden_size, shape.intermediate_size);
        let patch_k = 3 * shape.patch_size * shape.patch_size;
        let scale = ((shape.hidden_size / shape.num_attention_heads) as f32).powf(-0.5);
        let v = |n: &str| read(file, &format!("vision_model.{n}"));
        let mut layers = Vec::with_capacity(shape.num_hidden_layers);
        for l in 0..shape.num_hidden_layers {
            let p = |n: &str| v(&format!("encoder.layers.{l}.{n}"));
            let mut qkv_w = p("self_attn.q_proj.weight")?;
            let mut qkv_b = p("self_attn.q_proj.bias")?;
            qkv_w.iter_mut().for_each(|x| *x *= scale);
            qkv_b.iter_mut().for_each(|x| *x *= scale);
            qkv_w.extend(p("self_attn.k_proj.weight")?);
            qkv_w.extend(p("self_attn.v_proj.weight")?);
            qkv_b.extend(p("self_attn.k_proj.bias")?);
            qkv_b.extend(p("self_attn.v_proj.bias")?);
            layers.push(Layer {
                ln1_w: p("layer_norm1.weight")?,
                ln1_b: p("layer_norm1.bias")?,
                qkv_w: Weight::new(qkv_w, d, bf16),
                qkv_b,
                out_w: Weight::new(p("self_attn.out_proj.weight")?, d, bf16),
                out_b: p("self_attn.out_proj.bias")?,
                ln2_w: p("layer_norm2.weight")?,
                ln2_b: p("layer_norm2.bias")?,
                fc1_w: Weight::new(p("mlp.fc1.weight")?, d, bf16),
                fc1_b: p("mlp.fc1.bias")?,
                fc2_w: Weight::new(p("mlp.fc2.weight")?, inter, bf16),
                fc2_b: p("mlp.fc2.bias")?,
            });
        }
        Ok(Self {
            shape: shape.clone(),
            patch_w: Weight::new(v("embeddings.patch_embedding.weight")?, patch_k, bf16),
            class_emb: v("embeddings.class_embedding")?,
            pos_emb: v("embeddings.position_embedding.weight")?,
            pre_ln_w: v("pre_layrnorm.weight")?,
            pre_ln_b: v("pre_layrnorm.bias")?,
            layers,
            post_ln_w: v("post_layernorm.weight")?,
            post_ln_b: v("post_layernorm.bias")?,
            proj_w: Weight::new(read(file, "visual_projection.weight")?, d, bf16),
        })
    }

    /// `pixels`: `n × 3 × S × S` planar normalised input; returns the projected,
    /// not normalised embeddings (`n × projection_dim`).
    pub fn forward(&self, pixels: &[f32], n: usize) -> Vec<f32> {
        let c = &self.shape;
        let (d, inter) = (c.hidden_size, c.intermediate_size);
        let t = c.num_positions();
        let rows = n * t;

        let mut x = self.embed_patches(pixels, n);
        layer_norm_rows(&mut x, None, d, &self.pre_ln_w, &self.pre_ln_b);

        let mut h = vec![0f32; rows * d];
        let mut qkv = vec![0f32; rows * 3 * d];
        let mut m = vec![0f32; rows * inter];
        for layer in &self.layers {
            // Attention block: x += out_proj(attn(ln1(x))).
            layer_norm_rows(&mut h, Some(&x), d, &layer.ln1_w, &layer.ln1_b);
            linear(
                &mut qkv,
                &h,
                rows,
                d,
                &layer.qkv_w,
                &layer.qkv_b,
                Init::Bias,
            );
            self.attention(&qkv, &mut h, n);
            linear(
                &mut x,
                &h,
                rows,
                d,
                &layer.out_w,
                &layer.out_b,
                Init::AddBias,
            );
            // MLP block: x += fc2(quick_gelu(fc1(ln2(x)))).
            layer_norm_rows(&mut h, Some(&x), d, &layer.ln2_w, &layer.ln2_b);
            linear(&mut m, &h, rows, d, &layer.fc1_w, &layer.fc1_b, Init::Bias);
            quick_gelu(&mut m);
            linear(
                &mut x,
                &m,
                rows,
                inter,
                &layer.fc2_w,
                &layer.fc2_b,
                Init::AddBias,
            );
        }

        // Pool the class token, post layer norm, project.
        let mut pooled: Vec<f32> = (0..n)
            .flat_map(|b| x[b * t * d..b * t * d + d].iter().copied())
            .collect();
        layer_norm_rows(&mut pooled, None, d, &self.post_ln_w, &self.post_ln_b);
        let mut out = vec![0f32; n * c.projection_dim];
        linear(&mut out, &pooled, n, d, &self.proj_w, &[], Init::Zero);
        out
    }

    /// Class token + patch embeddings (a GEMM on the unfolded patches) + positions.
    fn embed_patches(&self, pixels: &[f32], n: usize) -> Vec<f32> {
        let c = &self.shape;
        let (d, p, s) = (c.hidden_size, c.patch_size, c.image_size);
        let per_side = s / p;
        let np = per_side * per_side;
        let k = 3 * p * p;
        let t = np + 1;
        let mut cols = vec![0f32; n * np * k];
        cols.par_chunks_mut(np * k)
            .zip(pixels.par_chunks(3 * s * s))
            .for_each(|(dst, img)| {
                for py in 0..per_side {
                    for px in 0..per_side {
                        let row = &mut dst[(py * per_side + px) * k..][..k];
                        for ch in 0..3 {
                            for ky in 0..p {
                                let src = &img[ch * s * s + (py * p + ky) * s + px * p..][..p];
                                row[ch * p * p + ky * p..][..p].copy_from_slice(src);
                            }
                        }
                    }
                }
            });
        let mut patches = vec![0f32; n * np * d];
        linear(
            &mut patches,
            &cols,
            n * np,
            k,
            &self.patch_w,
            &[],
            Init::Zero,
        );
        let mut x = vec![0f32; n * t * d];
        x.par_chunks_mut(t * d)
            .zip(patches.par_chunks(np * d))
            .for_each(|(dst, pat)| {
                for (j, v) in dst[..d].iter_mut().enumerate() {
                    *v = self.class_emb[j] + self.pos_emb[j];
                }
                for ((o, pv), qv) in dst[d..].iter_mut().zip(pat).zip(&self.pos_emb[d..]) {
                    *o = pv + qv;
                }
            });
        x
    }

    /// Multi-head self-attention of each image, reading q/k/v in place from the
    /// stacked projection (`rows × 3D`) and writing heads side by side into `out`
    /// (`rows × D`).
    fn attention(&self, qkv: &[f32], out: &mut [f32], n: usize) {
        let c = &self.shape;
        let d = c.hidden_size;
        let heads = c.num_attention_heads;
        let hd = d / heads;
        let t = c.num_positions();
        let ld = 3 * d;
        out.par_chunks_mut(t * d)
            .zip(qkv.par_chunks(t * ld))
            .take(n)
            .for_each(|(o, src)| {
                let mut scores = vec![0f32; t * t];
                for h in 0..heads {
                    let q = &src[h * hd..];
                    let k = &src[d + h * hd..];
                    let v = &src[2 * d + h * hd..];
                    // scores = q · kᵀ (q is pre-scaled).
                    // SAFETY: q and k hold t rows of ld with hd valid columns from
                    // their start; scores is t × t.
                    unsafe {
                        gemm::gemm(
                            t,
                            t,
                            hd,
                            scores.as_mut_ptr(),
                            1,
                            t as isize,
                            false,
                            q.as_ptr(),
                            1,
                            ld as isize,
                            k.as_ptr(),
                            ld as isize,
                            1,
                            0.0,
                            1.0,
                            false,
                            false,
                            false,
                            gemm::Parallelism::None,
                        );
                    }
                    for row in scores.chunks_mut(t) {
                        softmax_in_place(row);
                    }
                    // out[:, h] = scores · v.
                    // SAFETY: v holds t rows of ld with hd valid columns; o holds t
                    // rows of d, of which columns h·hd.. h·hd+hd are written.
                    unsafe {
                        gemm::gemm(
                            t,
                            hd,
                            t,
                            o[h * hd..].as_mut_ptr(),
                            1,
                            d as isize,
                            false,
                            scores.as_ptr(),
                            1,
                            t as isize,
                            v.as_ptr(),
                            1,
                            ld as isize,
                            0.0,
                            1.0,
                            false,
                            false,
                            false,
                            gemm::Parallelism::None,
                        );
                    }
                }
            });
    }
}

/// What the output of [`linear`] starts from.
#[derive(Clone, Copy)]
enum Init {
    /// `y = x·Wᵀ`
    Zero,
    /// `y = x·Wᵀ + b`
    Bias,
    /// `y += x·Wᵀ + b` (the residual stream)
    AddBias,
}

/// `y (rows × out) ⊕= x (rows × k) · Wᵀ`, with `W` `out × k` row-major (PyTorch's
/// `Linear.weight`), bias folded in as `init` says.
fn linear(y: &mut [f32], x: &[f32], rows: usize, k: usize, w: &Weight, b: &[f32], init: Init) {
    let out = match w {
        Weight::F32(w) => w.len() / k,
        Weight::Bf16(p) => p.out(),
    };
    assert!(
        y.len() >= rows * out && x.len() >= rows * k,
        "linear: inconsistent buffer sizes"
    );
    let read_dst = match init {
        Init::Zero => false,
        Init::Bias => {
            y[..rows * out]
                .par_chunks_mut(out * ROWS_PER_TASK)
                .for_each(|c| c.chunks_mut(out).for_each(|r| r.copy_from_slice(b)));
            true
        }
        Init::AddBias => {
            y[..rows * out]
                .par_chunks_mut(out * ROWS_PER_TASK)
                .for_each(|c| {
                    c.chunks_mut(out)
                        .for_each(|r| r.iter_mut().zip(b).for_each(|(v, bb)| *v += bb))
                });
            true
        }
    };
    let w = match w {
        Weight::F32(w) => w,
        Weight::Bf16(p) => {
            if !read_dst {
                y[..rows * out].fill(0.0);
            }
            amx::matmul_acc(&mut y[..rows * out], &x[..rows * k], rows, p);
            return;
        }
    };
    assert_eq!(w.len(), out * k, "linear: inconsistent weight size");
    let parallelism = crate::gemm_parallelism();
    // SAFETY: sizes checked above; x is rows × k, W is out × k read transposed
    // (element (kk, o) at o·k + kk), y is rows × out.
    unsafe {
        gemm::gemm(
            rows,
            out,
            k,
            y.as_mut_ptr(),
            1,
            out as isize,
            read_dst,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            k as isize,
            1,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Layer norm of each `d`-row: of `src` into `dst`, or of `dst` in place.
fn layer_norm_rows(dst: &mut [f32], src: Option<&[f32]>, d: usize, w: &[f32], b: &[f32]) {
    let norm = |o: &mut [f32], i: &[f32]| {
        let mean = i.iter().sum::<f32>() / d as f32;
        let var = i.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
        for (((ov, iv), wv), bv) in o.iter_mut().zip(i).zip(w).zip(b) {
            *ov = (iv - mean) * inv * wv + bv;
        }
    };
    match src {
        Some(src) => dst
            .par_chunks_mut(d * ROWS_PER_TASK)
            .zip(src.par_chunks(d * ROWS_PER_TASK))
            .for_each(|(o, i)| {
                o.chunks_mut(d)
                    .zip(i.chunks(d))
                    .for_each(|(o, i)| norm(o, i))
            }),
        None => dst.par_chunks_mut(d * ROWS_PER_TASK).for_each(|o| {
            let mut tmp = vec![0f32; d];
            for row in o.chunks_mut(d) {
                tmp.copy_from_slice(row);
                norm(row, &tmp);
            }
        }),
    }
}

fn quick_gelu(v: &mut [f32]) {
    v.par_chunks_mut(1 << 14).for_each(simd::quick_gelu);
}

fn softmax_in_place(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    row.iter_mut().for_each(|v| *v -= max);
    simd::exp_in_place(row);
    let inv = 1.0 / row.iter().sum::<f32>();
    row.iter_mut().for_each(|v| *v *= inv);
}

/// Element-wise kernels with a branch-free exp that the compiler vectorises, built
/// for AVX2+FMA when the CPU has it and for the baseline otherwise.
mod simd {
    use super::QUICK_GELU_SLOPE;

    const LOG2E: f32 = std::f32::consts::LOG2_E;
    /// ln 2 split in a part exact in f32 and the remainder (Cody–Waite).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    /// Adding and subtracting 1.5·2²³ rounds an f32 to the nearest integer.
    const ROUND_MAGIC: f32 = 12_582_912.0;
    /// exp overflows / underflows f32 past these.
    const EXP_MAX: f32 = 88.0;
    const EXP_MIN: f32 = -87.0;

    /// e^x to about 1 ulp for x in [-87, 88] (Cephes `expf` polynomial).
    #[inline(always)]
    fn exp(x: f32) -> f32 {
        let x = x.clamp(EXP_MIN, EXP_MAX);
        let n = (x * LOG2E + ROUND_MAGIC) - ROUND_MAGIC;
        let r = x - n * LN2_HI - n * LN2_LO;
        // Plain multiply-adds: `mul_add` would be a library call without FMA.
        let p = 1.987_569_2e-4_f32;
        let p = p * r + 1.398_2e-3;
        let p = p * r + 8.333_452e-3;
        let p = p * r + 4.166_579_6e-2;
        let p = p * r + 1.666_666_5e-1;
        let p = p * r + 0.5;
        let e = p * (r * r) + r + 1.0;
        let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
        e * scale
    }

    #[inline(always)]
    fn gelu_kernel(v: &mut [f32]) {
        for x in v.iter_mut() {
            *x /= 1.0 + exp(-QUICK_GELU_SLOPE * *x);
        }
    }

    #[inline(always)]
    fn exp_kernel(v: &mut [f32]) {
        for x in v.iter_mut() {
            *x = exp(*x);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn gelu_avx2(v: &mut [f32]) {
        gelu_kernel(v)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn exp_avx2(v: &mut [f32]) {
        exp_kernel(v)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn gelu_avx512(v: &mut [f32]) {
        gelu_kernel(v)
    }

    pub fn quick_gelu(v: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the features were detected at run time (AVX-512F implies
            // AVX2 and FMA on every CPU that has it).
            return unsafe { gelu_avx512(v) };
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected at run time.
            return unsafe { gelu_avx2(v) };
        }
        gelu_kernel(v)
    }

    pub fn exp_in_place(v: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected at run time.
            return unsafe { exp_avx2(v) };
        }
        exp_kernel(v)
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn exp_is_accurate_over_the_range_used() {
            let mut worst = 0.0f64;
            let mut x = -80.0f32;
            while x < 80.0 {
                let got = f64::from(super::exp(x));
                let want = f64::from(x).exp();
                worst = worst.max(((got - want) / want).abs());
                x += 0.0137;
            }
            assert!(worst < 5e-7, "worst relative error {worst}");
        }
    }
}
