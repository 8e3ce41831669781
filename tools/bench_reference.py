#!/usr/bin/env python3
"""PyTorch reference timings for the CLIP ViT-B/32 vision tower on CPU.

Randomly initialised `CLIPVisionModelWithProjection` with the ViT-B/32 shapes (no
weights to fetch; speed does not depend on the values), f32, eval + no_grad.

  * forward: a batch of N preprocessed 224x224 inputs -> image_embeds;
  * frame:   a 512x512 frame cut into the paper's 13x13 = 169 windows of 128 px at a
             32 px stride, each resampled with Pillow bicubic to 224, normalised with
             the CLIP mean/std, then one batched forward and L2 normalisation.

Prints one JSON object. `benches/embed_clip.rs` runs this in the same process
tree, right after its own measurements, so the two share the machine state.

    python tools/bench_reference.py --threads 2 --batch 169 --repeats 3
"""

import argparse
import json
import time

import numpy as np
import torch
from PIL import Image
from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

CLIP_MEAN = np.array([0.48145466, 0.4578275, 0.40821073], dtype=np.float32)
CLIP_STD = np.array([0.26862954, 0.26130258, 0.27577711], dtype=np.float32)
FRAME_PX, WINDOW_PX, STRIDE_PX, INPUT_PX = 512, 128, 32, 224


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--batch", type=int, default=169)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dtype", choices=["f32", "bf16"], default="f32")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    config = CLIPVisionConfig(hidden_size=768, intermediate_size=3072, num_hidden_layers=12,
                              num_attention_heads=12, image_size=224, patch_size=32,
                              projection_dim=512, hidden_act="quick_gelu")
    model = CLIPVisionModelWithProjection(config).eval()
    dtype = torch.float32 if args.dtype == "f32" else torch.bfloat16
    model = model.to(dtype)

    pixels = torch.randn(args.batch, 3, INPUT_PX, INPUT_PX, dtype=dtype)

    @torch.inference_mode()
    def forward():
        return model(pixel_values=pixels).image_embeds

    rng = np.random.default_rng(0)
    frame = Image.fromarray(rng.integers(0, 256, (FRAME_PX, FRAME_PX, 3), dtype=np.uint8))
    n_side = (FRAME_PX - WINDOW_PX) // STRIDE_PX + 1

    @torch.inference_mode()
    def embed_frame():
        crops = []
        for r in range(n_side):
            for c in range(n_side):
                x0, y0 = c * STRIDE_PX, r * STRIDE_PX
                win = frame.resize((INPUT_PX, INPUT_PX), Image.BICUBIC,
                                   box=(x0, y0, x0 + WINDOW_PX, y0 + WINDOW_PX))
                crops.append(np.asarray(win))
        x = (np.stack(crops).astype(np.float32) / 255.0 - CLIP_MEAN) / CLIP_STD
        x = torch.from_numpy(x.transpose(0, 3, 1, 2).copy()).to(dtype)
        e = model(pixel_values=x).image_embeds.float()
        return e / e.norm(dim=1, keepdim=True)

    with torch.inference_mode():  # warm-up (allocator, kernel selection), small batch
        model(pixel_values=pixels[:8])
    fwd_best, fwd_median = best_of(forward, args.repeats)
    frame_best, frame_median = best_of(embed_frame, args.repeats)
    print(json.dumps(dict(
        implementation=f"pytorch {torch.__version__} {args.dtype}",
        threads=args.threads,
        batch=args.batch,
        forward_s_best=fwd_best,
        forward_s_median=fwd_median,
        forward_windows_per_s=args.batch / fwd_best,
        frame_windows=n_side * n_side,
        frame_s_best=frame_best,
        frame_s_median=frame_median,
        frame_windows_per_s=n_side * n_side / frame_best,
    )))


if __name__ == "__main__":
    main()
