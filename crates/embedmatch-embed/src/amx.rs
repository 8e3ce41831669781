//! Matrix products on Intel AMX tiles in bf16 with f32 accumulation.
//!
//! A CPU with AMX-BF16 (Sapphire Rapids and later) multiplies 16×32 bf16 tiles
//! into 16×16 f32 tiles in one instruction; PyTorch reaches three times its
//! f32 CLIP throughput that way on our machines. Rust has no stable AMX
//! intrinsics, so the few instructions are inline assembly; the kernel keeps a
//! 32×32 block of the output in four tile registers while it walks the inner
//! dimension 32 at a time. Weights are packed once, on load, into the
//! pair-interleaved layout the instruction reads; activations are rounded to
//! bf16 per call. Inputs therefore carry 8 bits of mantissa: embeddings move by
//! about 1e-3 relative, which is what `ComputeDtype::Bf16` buys speed with.

use rayon::prelude::*;
use std::sync::OnceLock;

/// Output rows and columns per kernel block, and the inner step.
const BLOCK: usize = 32;
const TILE: usize = 16;
/// Row blocks per parallel task, and output columns per weight panel: a task
/// sweeps all its row blocks over one panel of the weights before the next, so
/// that the panel (128 columns × k bf16, at most 768 KiB for CLIP's k = 3072)
/// stays in L2 instead of streaming the whole matrix per 32 rows.
const TASK_ROW_BLOCKS: usize = 8;
const PANEL_COLS: usize = 128;

/// Whether this process may run AMX-BF16: the CPU has it and the kernel granted
/// the tile state (Linux asks each process to request it).
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        {
            // CPUID leaf 7: EDX bit 22 AMX-BF16, bit 24 AMX-TILE (feature
            // detection for AMX is not stable in std).
            // Leaf 7 is read only if the CPU reports it.
            if std::arch::x86_64::__cpuid(0).eax < 7 {
                return false;
            }
            let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
            if leaf7.edx & (1 << 22) == 0 || leaf7.edx & (1 << 24) == 0 {
                return false;
            }
            const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
            const XFEATURE_XTILEDATA: libc::c_long = 18;
            // SAFETY: a syscall with two integer arguments; no memory is shared.
            let r = unsafe {
                libc::syscall(
                    libc::SYS_arch_prctl,
                    ARCH_REQ_XCOMP_PERM,
                    XFEATURE_XTILEDATA,
                )
            };
            r == 0
        }
        #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
        {
            false
        }
    })
}

/// `W` (`out × k`, row-major, as PyTorch's `Linear.weight`) in bf16, laid out
/// per 16-column block and 32-deep step as the tiles read it.
#[derive(Clone, Debug)]
pub struct PackedBf16 {
    out: usize,
    k: usize,
    data: Vec<u16>,
}

/// Round to nearest even, as PyTorch converts; NaN stays NaN. Branch-free, so
/// that a loop of it vectorises.
#[inline(always)]
pub fn to_bf16(v: f32) -> u16 {
    let b = v.to_bits();
    let rounded = (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16;
    let quiet_nan = ((b >> 16) | 0x40) as u16;
    if (b & 0x7fff_ffff) > 0x7f80_0000 {
        quiet_nan
    } else {
        rounded
    }
}

/// [`to_bf16`] over a slice, built for AVX-512 where the CPU has it.
fn convert_row(dst: &mut [u16], src: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the feature was detected at run time.
        return unsafe { convert_row_avx512(dst, src) };
    }
    dst.iter_mut().zip(src).for_each(|(d, &v)| *d = to_bf16(v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
fn convert_row_avx512(dst: &mut [u16], src: &[f32]) {
    dst.iter_mut().zip(src).for_each(|(d, &v)| *d = to_bf16(v));
}

pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits(u32::from(h) << 16)
}

impl PackedBf16 {
    /// `None` unless `out` and `k` are multiples of 32 (every CLIP ViT-B/32
    /// product is).
    pub fn pack(w: &[f32], out: usize, k: usize) -> Option<PackedBf16> {
        if out == 0
            || k == 0
            || !out.is_multiple_of(BLOCK)
            || !k.is_multiple_of(BLOCK)
            || w.len() != out * k
        {
            return None;
        }
        let steps = k / BLOCK;
        let mut data = vec![0u16; out * k];
        data.par_chunks_mut(steps * TILE * BLOCK)
            .enumerate()
            .for_each(|(nb, dst)| {
                for step in 0..steps {
                    let tile = &mut dst[step * TILE * BLOCK..][..TILE * BLOCK];
                    // Row r of a B tile holds, for each of the 16 columns n, the
                    // pair of inner indices (2r, 2r + 1) of this step.
                    for r in 0..TILE {
                        for n in 0..TILE {
                            let src = &w[(nb * TILE + n) * k + step * BLOCK + 2 * r..][..2];
                            tile[r * BLOCK + 2 * n] = to_bf16(src[0]);
                            tile[r * BLOCK + 2 * n + 1] = to_bf16(src[1]);
                        }
                    }
                }
            });
        Some(PackedBf16 { out, k, data })
    }

    pub fn out(&self) -> usize {
        self.out
    }

    pub fn k(&self) -> usize {
        self.k
    }
}

/// `y (rows × out) += x (rows × k) · Wᵀ`. Panics unless [`available`] and the
/// buffers have those sizes.
pub fn matmul_acc(y: &mut [f32], x: &[f32], rows: usize, w: &PackedBf16) {
    assert!(available(), "AMX-BF16 is not available");
    let (out, k) = (w.out, w.k);
    assert!(y.len() >= rows * out && x.len() >= rows * k);
    let padded = rows.div_ceil(BLOCK) * BLOCK;
    let mut xb = vec![0u16; padded * k];
    xb.par_chunks_mut(k)
        .zip(x[..rows * k].par_chunks(k))
        .for_each(|(d, s)| convert_row(d, s));
    let full = rows / BLOCK * BLOCK;
    let run = |yb: &mut [f32], xb: &[u16]| {
        yb.par_chunks_mut(TASK_ROW_BLOCKS * BLOCK * out)
            .zip(xb.par_chunks(TASK_ROW_BLOCKS * BLOCK * k))
            .for_each(|(c, a)| {
                // SAFETY: c is whole BLOCK-row blocks of out f32 each, a the same
                // rows of k bf16, the packed weights cover out × k; AMX is
                // available (asserted above).
                unsafe { task(c, a, w) }
            })
    };
    run(&mut y[..full * out], &xb[..full * k]);
    if full < rows {
        // The last, partial block runs on a zero-padded copy of its rows.
        let mut tail = vec![0f32; BLOCK * out];
        tail[..(rows - full) * out].copy_from_slice(&y[full * out..rows * out]);
        run(&mut tail, &xb[full * k..]);
        y[full * out..rows * out].copy_from_slice(&tail[..(rows - full) * out]);
    }
}

#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// Palette 1; tiles 0–3 the 2×2 output block (16 rows × 16 f32), 4–5 two
/// 16-row slabs of x (16 × 32 bf16), 6–7 two 16-column slabs of W (16 pair rows
/// × 16 columns): every tile 16 rows of 64 bytes.
fn tile_config() -> TileConfig {
    let mut c = [0u8; 64];
    c[0] = 1;
    for t in 0..8 {
        c[16 + 2 * t] = 64;
        c[48 + t] = TILE as u8;
    }
    TileConfig(c)
}

/// A run of 32-row blocks of the output, weight panel by weight panel.
unsafe fn task(c: &mut [f32], a: &[u16], w: &PackedBf16) {
    use std::arch::asm;
    let (out, k) = (w.out, w.k);
    let blocks = c.len() / (BLOCK * out);
    let cfg = tile_config();
    asm!("ldtilecfg [{}]", in(reg) cfg.0.as_ptr(), options(nostack, readonly));
    for panel in (0..out).step_by(PANEL_COLS) {
        let cols = PANEL_COLS.min(out - panel);
        for b in 0..blocks {
            block(
                c.as_mut_ptr().add(b * BLOCK * out),
                a.as_ptr().add(b * BLOCK * k),
                w,
                panel..panel + cols,
            );
        }
    }
    asm!("tilerelease", options(nostack, nomem));
}

/// One 32-row block of the output over `cols` (whole 32-column blocks): the
/// inner dimension walked 32 at a time with each 32×32 output block in tiles.
unsafe fn block(c: *mut f32, a: *const u16, w: &PackedBf16, cols: std::ops::Range<usize>) {
    use std::arch::asm;
    let (out, k) = (w.out, w.k);
    let steps = k / BLOCK;
    let lda = (k * 2) as isize;
    let ldc = (out * 4) as isize;
    let ldb: isize = (BLOCK * 2) as isize;
    for nb in (cols.start / TILE..cols.end / TILE).step_by(2) {
        let c00 = c.add(nb * TILE);
        let c01 = c00.add(TILE);
        let c10 = c00.add(TILE * out);
        let c11 = c10.add(TILE);
        asm!(
            "tileloadd tmm0, [{c00} + {ldc}]",
            "tileloadd tmm1, [{c01} + {ldc}]",
            "tileloadd tmm2, [{c10} + {ldc}]",
            "tileloadd tmm3, [{c11} + {ldc}]",
            c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11,
            ldc = in(reg) ldc, options(nostack, readonly),
        );
        let b_cols0 = w.data.as_ptr().add(nb * steps * TILE * BLOCK);
        let b_cols1 = b_cols0.add(steps * TILE * BLOCK);
        for step in 0..steps {
            let a0 = a.add(step * BLOCK);
            let a1 = a0.add(TILE * k);
            let b0 = b_cols0.add(step * TILE * BLOCK);
            let b1 = b_cols1.add(step * TILE * BLOCK);
            asm!(
                "tileloadd tmm4, [{a0} + {lda}]",
                "tileloadd tmm5, [{a1} + {lda}]",
                "tileloadd tmm6, [{b0} + {ldb}]",
                "tileloadd tmm7, [{b1} + {ldb}]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                a0 = in(reg) a0, a1 = in(reg) a1, b0 = in(reg) b0, b1 = in(reg) b1,
                lda = in(reg) lda, ldb = in(reg) ldb, options(nostack, readonly),
            );
        }
        asm!(
            "tilestored [{c00} + {ldc}], tmm0",
            "tilestored [{c01} + {ldc}], tmm1",
            "tilestored [{c10} + {ldc}], tmm2",
            "tilestored [{c11} + {ldc}], tmm3",
            c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11,
            ldc = in(reg) ldc, options(nostack),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u64, scale: f32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                scale * (((s >> 33) as f32 / (1u64 << 31) as f32) - 0.5)
            })
            .collect()
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3f80);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        // 1 + 2^-8 is halfway between two bf16 values: ties go to even (1.0).
        assert_eq!(to_bf16(1.0 + f32::EPSILON * 32768.0), 0x3f80);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        assert!(PackedBf16::pack(&[0.0; 48 * 32], 48, 32).is_none());
    }

    #[test]
    fn tiles_give_the_f32_product_to_bf16_precision() {
        if !available() {
            println!(
                "skipped tiles_give_the_f32_product_to_bf16_precision: no AMX-BF16 on this CPU"
            );
            return;
        }
        // Rows not a multiple of 32 exercise the padded tail.
        for (rows, k, out) in [(70, 64, 96), (32, 768, 64), (5, 32, 32)] {
            let x = values(rows * k, 1, 2.0);
            let w = values(out * k, 2, 0.1);
            let y0 = values(rows * out, 3, 1.0);
            let packed = PackedBf16::pack(&w, out, k).unwrap();
            let mut y = y0.clone();
            matmul_acc(&mut y, &x, rows, &packed);
            for i in 0..rows {
                for o in 0..out {
                    // The same product on bf16-rounded inputs, in f64.
                    let exact: f64 = (0..k)
                        .map(|kk| {
                            f64::from(from_bf16(to_bf16(x[i * k + kk])))
                                * f64::from(from_bf16(to_bf16(w[o * k + kk])))
                        })
                        .sum::<f64>()
                        + f64::from(y0[i * out + o]);
                    let got = f64::from(y[i * out + o]);
                    assert!(
                        (got - exact).abs() < 1e-4 * (1.0 + exact.abs()),
                        "{rows}×{k}×{out} at ({i}, {o}): {got} vs {exact}"
                    );
                }
            }
        }
    }
}
