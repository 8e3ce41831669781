//! `embedmatch embed`: whole-image embeddings, for checks and for users who want
//! the vectors. Every image is read and embedded before anything is printed, so a
//! bad input never leaves partial output behind.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use embedmatch_embed::clip::{
    ClipEmbedder, ClipOptions, ClipVisionShape, ComputeDtype, DEFAULT_BATCH_SIZE,
    HOW_TO_GET_WEIGHTS, WEIGHTS_CACHE_FILE,
};
use embedmatch_embed::registry::EmbedderKind;
use embedmatch_embed::weights::resolve_weights_path;
use embedmatch_embed::Embedder;

/// How many leading components the plain-text output shows.
const PREVIEW_COMPONENTS: usize = 6;

#[derive(clap::Args)]
pub struct Args {
    /// clip-vit-b32 (OpenAI CLIP image embeddings, 512-d, the paper's model) or
    /// effnet-lite0 (globally pooled features, 1280-d).
    #[arg(long, value_parser = crate::choice::parser::<EmbedderKind>())]
    pub embedder: EmbedderKind,
    /// Weights file (safetensors); default: the model's file under cache/models/.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Images to embed (PNG, JPEG, TIFF). Non-square images are resized on their
    /// short side and centre-cropped; an image already at the model input size is
    /// used as is.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Also give the 1000 ImageNet logits (EfficientNet only).
    #[arg(long)]
    pub logits: bool,
    /// One JSON object per image per line.
    #[arg(long)]
    pub json: bool,
    /// Images per forward pass.
    #[arg(long, default_value_t = DEFAULT_BATCH_SIZE)]
    pub batch_size: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Compute in f16 instead of f32.
    #[arg(long, conflicts_with = "bf16")]
    pub f16: bool,
    /// CLIP: compute the products in bf16 on AMX tiles (CPUs with AMX-BF16;
    /// about twice the f32 speed, embeddings within ~1e-3 of f32).
    #[arg(long)]
    pub bf16: bool,
    /// CLIP vision tower sizes as JSON (Hugging Face `vision_config` field names),
    /// for checkpoints other than ViT-B/32; default: ViT-B/32.
    #[arg(long)]
    pub clip_config: Option<PathBuf>,
}

/// One image's result.
#[derive(serde::Serialize)]
struct ImageEmbedding {
    image: String,
    embedder: String,
    dims: usize,
    embedding: Vec<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    logits: Option<Vec<f32>>,
}

pub fn run(args: Args) -> Result<()> {
    let images = args
        .images
        .iter()
        .map(|p| {
            image::open(p)
                .map(|i| i.to_rgb8())
                .with_context(|| format!("cannot read image {}", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    // Whole images go through the models' own image paths (CLIP of any vision
    // shape, EfficientNet with its logits), not the window embedders the
    // registry loads.
    let results = match args.embedder {
        EmbedderKind::ClipVitB32 => embed_clip(&args, &images)?,
        EmbedderKind::EffnetLite0 => embed_effnet(&args, &images)?,
        EmbedderKind::TestColour => {
            bail!("--embedder test-colour embeds prep's windows only, not whole images")
        }
    };
    for r in &results {
        if args.json {
            outln!("{}", serde_json::to_string(r)?)?;
        } else {
            let preview: Vec<String> = r
                .embedding
                .iter()
                .take(PREVIEW_COMPONENTS)
                .map(|v| format!("{v:+.4}"))
                .collect();
            outln!(
                "{}\t{} ({}-d)\t[{}, …]",
                r.image,
                r.embedder,
                r.dims,
                preview.join(", ")
            )?;
        }
    }
    Ok(())
}

fn embed_clip(args: &Args, images: &[image::RgbImage]) -> Result<Vec<ImageEmbedding>> {
    if args.logits {
        bail!("--logits is for effnet-lite0 only: CLIP has no ImageNet classifier");
    }
    let path = resolve_weights_path(
        args.weights.as_deref(),
        WEIGHTS_CACHE_FILE,
        HOW_TO_GET_WEIGHTS,
    )?;
    let options = ClipOptions {
        batch_size: args.batch_size,
        threads: args.threads,
        dtype: if args.f16 {
            ComputeDtype::F16
        } else if args.bf16 {
            ComputeDtype::Bf16
        } else {
            ComputeDtype::F32
        },
        ..ClipOptions::default()
    };
    let shape = match &args.clip_config {
        None => ClipVisionShape::VIT_B32,
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read CLIP config {}", p.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("CLIP config {} is not valid", p.display()))?
        }
    };
    // The error names the file and the problem already.
    let clip = ClipEmbedder::load(&path, &shape, options)?;
    let vectors = clip.embed_images(images).context("CLIP forward pass")?;
    let dims = clip.identity().dims;
    Ok(args
        .images
        .iter()
        .zip(vectors.chunks(dims))
        .map(|(p, v)| ImageEmbedding {
            image: p.display().to_string(),
            embedder: clip.identity().name.clone(),
            dims,
            embedding: v.to_vec(),
            logits: None,
        })
        .collect())
}

/// EfficientNet-Lite0: globally pooled 1280-d pre-classifier features (and, with
/// `--logits`, the ImageNet logits).
fn embed_effnet(args: &Args, images: &[image::RgbImage]) -> Result<Vec<ImageEmbedding>> {
    use embedmatch_embed::effnet::{EffnetConfig, EffnetEmbedder, DEFAULT_WEIGHTS_PATH};
    let path = args
        .weights
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_WEIGHTS_PATH));
    // The error names the file and how to fetch it.
    let net = EffnetEmbedder::load(&path, EffnetConfig::default(), &candle_core::Device::Cpu)?;
    args.images
        .iter()
        .zip(images)
        .map(|(p, rgb)| {
            let (embedding, logits) = net
                .embed_image(rgb)
                .with_context(|| format!("EfficientNet forward pass on {}", p.display()))?;
            Ok(ImageEmbedding {
                image: p.display().to_string(),
                embedder: embedmatch_embed::effnet::EMBEDDER_NAME.into(),
                dims: embedding.len(),
                embedding,
                logits: args.logits.then_some(logits),
            })
        })
        .collect()
}
