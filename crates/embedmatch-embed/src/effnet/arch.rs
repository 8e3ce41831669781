//! The EfficientNet-Lite0 architecture as data: block table, tensor names and
//! shapes, feature strides. Import, loading and the forward pass all read it, so a
//! checkpoint is validated against exactly the network that runs.

/// Channels of the stem (fixed in the Lite variants, not width-scaled).
pub const STEM_CHANNELS: usize = 32;
/// Channels of the head convolution, the globally pooled feature size.
pub const HEAD_CHANNELS: usize = 1280;
pub const NUM_CLASSES: usize = 1000;
/// BatchNorm epsilon of the TensorFlow checkpoints.
pub const BN_EPS: f64 = 1e-3;
/// Upper clamp of ReLU6, the Lite variants' activation.
pub const RELU6_MAX: f32 = 6.0;
/// Input normalisation of the TF-Lite models: (x − mean) / std on 0–255 values.
pub const INPUT_MEAN: f32 = 127.0;
pub const INPUT_STD: f32 = 128.0;
/// Product of all convolution strides: the head's feature stride in input pixels.
pub const TOTAL_STRIDE: usize = 32;

/// One inverted-residual (MBConv) block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockSpec {
    pub kernel: usize,
    pub stride: usize,
    pub expand_ratio: usize,
    pub in_channels: usize,
    pub out_channels: usize,
}

impl BlockSpec {
    pub fn hidden_channels(&self) -> usize {
        self.in_channels * self.expand_ratio
    }

    /// Residual connection: only where the block keeps resolution and width.
    pub fn has_skip(&self) -> bool {
        self.stride == 1 && self.in_channels == self.out_channels
    }
}

/// (repeats, kernel, stride, expand ratio, in channels, out channels) per stage.
const STAGES: [(usize, usize, usize, usize, usize, usize); 7] = [
    (1, 3, 1, 1, 32, 16),
    (2, 3, 2, 6, 16, 24),
    (2, 5, 2, 6, 24, 40),
    (3, 3, 2, 6, 40, 80),
    (3, 5, 1, 6, 80, 112),
    (4, 5, 2, 6, 112, 192),
    (1, 3, 1, 6, 192, 320),
];

/// The 16 blocks in order.
pub fn block_specs() -> Vec<BlockSpec> {
    let mut out = Vec::new();
    for (repeats, kernel, stride, expand_ratio, cin, cout) in STAGES {
        for r in 0..repeats {
            out.push(BlockSpec {
                kernel,
                stride: if r == 0 { stride } else { 1 },
                expand_ratio,
                in_channels: if r == 0 { cin } else { cout },
                out_channels: cout,
            });
        }
    }
    out
}

pub fn num_blocks() -> usize {
    STAGES.iter().map(|s| s.0).sum()
}

/// Names and shapes of every tensor the network reads (the checkpoint's
/// `num_batches_tracked` counters are not among them).
pub fn expected_tensors() -> Vec<(String, Vec<usize>)> {
    let mut t = Vec::new();
    let bn = |t: &mut Vec<(String, Vec<usize>)>, p: &str, c: usize| {
        for s in ["weight", "bias", "running_mean", "running_var"] {
            t.push((format!("{p}.{s}"), vec![c]));
        }
    };
    t.push(("_conv_stem.weight".into(), vec![STEM_CHANNELS, 3, 3, 3]));
    bn(&mut t, "_bn0", STEM_CHANNELS);
    for (i, b) in block_specs().iter().enumerate() {
        let p = format!("_blocks.{i}");
        let hidden = b.hidden_channels();
        if b.expand_ratio != 1 {
            t.push((
                format!("{p}._expand_conv.weight"),
                vec![hidden, b.in_channels, 1, 1],
            ));
            bn(&mut t, &format!("{p}._bn0"), hidden);
        }
        t.push((
            format!("{p}._depthwise_conv.weight"),
            vec![hidden, 1, b.kernel, b.kernel],
        ));
        bn(&mut t, &format!("{p}._bn1"), hidden);
        t.push((
            format!("{p}._project_conv.weight"),
            vec![b.out_channels, hidden, 1, 1],
        ));
        bn(&mut t, &format!("{p}._bn2"), b.out_channels);
    }
    let last = block_specs().last().map_or(0, |b| b.out_channels);
    t.push(("_conv_head.weight".into(), vec![HEAD_CHANNELS, last, 1, 1]));
    bn(&mut t, "_bn1", HEAD_CHANNELS);
    t.push(("_fc.weight".into(), vec![NUM_CLASSES, HEAD_CHANNELS]));
    t.push(("_fc.bias".into(), vec![NUM_CLASSES]));
    t
}

/// TensorFlow "SAME" padding (before, after) of one axis for the actual input size:
/// the output has ceil(n / stride) samples, any odd pixel of padding goes after.
pub fn same_padding(n: usize, kernel: usize, stride: usize) -> (usize, usize) {
    let out = n.div_ceil(stride);
    let total = ((out.max(1) - 1) * stride + kernel).saturating_sub(n);
    (total / 2, total - total / 2)
}

/// A layer whose output can be pooled into window vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Tap {
    /// Output of block `i` (0-based, 0..16).
    Block(usize),
    /// Output of the head convolution (1280 channels, ReLU6).
    Head,
}

impl Tap {
    /// Channels of this tap's feature map.
    pub fn channels(self) -> usize {
        match self {
            Tap::Block(i) => block_specs().get(i).map_or(0, |b| b.out_channels),
            Tap::Head => HEAD_CHANNELS,
        }
    }

    /// Index into the forward pass's sequence (stem = 0, block i = i + 1, head last).
    pub fn depth(self) -> usize {
        match self {
            Tap::Block(i) => i + 1,
            Tap::Head => num_blocks() + 1,
        }
    }

    pub fn is_valid(self) -> bool {
        match self {
            Tap::Block(i) => i < num_blocks(),
            Tap::Head => true,
        }
    }

    /// Where feature cell j of this tap is centred, in input pixels (continuous
    /// coordinates, pixel i spans [i, i+1)), for inputs whose size at every level
    /// is even (the embedder pads to a multiple of [`TOTAL_STRIDE`]): centre =
    /// `origin + stride · j`. TF-same padding puts its odd pixel after, so every
    /// stride-2 layer shifts the lattice by a fraction of a pixel, which adds up.
    pub fn lattice(self) -> FeatureLattice {
        let mut origin = 0.5f64;
        let mut stride = 1usize;
        let mut apply = |kernel: usize, s: usize| {
            if s > 1 {
                // Even input: pad_before = (kernel - s) / 2 for s = 2.
                let (before, _) = same_padding(2 * TOTAL_STRIDE, kernel, s);
                origin += stride as f64 * ((kernel as f64 - 1.0) / 2.0 - before as f64);
                stride *= s;
            }
        };
        apply(3, 2);
        let blocks = match self {
            Tap::Block(i) => i + 1,
            Tap::Head => num_blocks(),
        };
        for b in block_specs().iter().take(blocks) {
            apply(b.kernel, b.stride);
        }
        FeatureLattice {
            origin_px: origin,
            stride_px: stride,
        }
    }

    /// Stable text form (`block10`, `head`) used in identities and on the CLI.
    pub fn name(self) -> String {
        match self {
            Tap::Block(i) => format!("block{i}"),
            Tap::Head => "head".into(),
        }
    }

    pub fn parse(s: &str) -> Option<Tap> {
        if s == "head" {
            return Some(Tap::Head);
        }
        let t = Tap::Block(s.strip_prefix("block")?.parse().ok()?);
        t.is_valid().then_some(t)
    }
}

/// Feature cell j is centred at `origin_px + stride_px · j` input pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureLattice {
    pub origin_px: f64,
    pub stride_px: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_blocks_ending_in_320_channels() {
        let b = block_specs();
        assert_eq!(b.len(), 16);
        assert_eq!(b[15].out_channels, 320);
        assert_eq!(b.iter().filter(|b| b.stride == 2).count(), 4);
        // Stem stride 2 times four stride-2 blocks.
        assert_eq!(2 * 2usize.pow(4), TOTAL_STRIDE);
    }

    #[test]
    fn tensor_count_matches_the_checkpoint() {
        // 296 entries in the checkpoint, minus its 49 num_batches_tracked counters.
        assert_eq!(expected_tensors().len(), 296 - 49);
    }

    #[test]
    fn same_padding_matches_tensorflow() {
        assert_eq!(same_padding(224, 3, 2), (0, 1));
        assert_eq!(same_padding(224, 5, 2), (1, 2));
        assert_eq!(same_padding(7, 3, 2), (1, 1));
        assert_eq!(same_padding(14, 5, 1), (2, 2));
    }

    #[test]
    fn lattice_strides_and_offsets() {
        let l = Tap::Block(10).lattice();
        assert_eq!(l.stride_px, 16);
        // Pixel centre 0.5, then stem +1, block1 +2, block3 +4, block5 +8.
        assert!((l.origin_px - 15.5).abs() < 1e-12);
        let h = Tap::Head.lattice();
        assert_eq!(h.stride_px, 32);
        // Block 11 adds +16.
        assert!((h.origin_px - 31.5).abs() < 1e-12);
    }

    #[test]
    fn tap_names_round_trip() {
        for t in [Tap::Block(0), Tap::Block(15), Tap::Head] {
            assert_eq!(Tap::parse(&t.name()), Some(t));
        }
        assert_eq!(Tap::parse("block16"), None);
        assert_eq!(Tap::parse("blockx"), None);
    }
}
