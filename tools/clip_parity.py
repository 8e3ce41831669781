#!/usr/bin/env python3
"""Reference outputs of the CLIP vision tower for the Rust parity tests.

Builds a randomly initialised Hugging Face `CLIPVisionModelWithProjection` (so no
weights need fetching), saves its weights in the `openai/clip-vit-base-patch32`
safetensors layout (f32 and f16), and the expected `image_embeds` for

  * random preprocessed inputs (`pixel_values` -> `image_embeds`): the model alone;
  * windows cut from a synthetic scene with Pillow's bicubic `resize(box=...)`,
    normalised with the OpenAI CLIP mean/std: preprocessing + model;
  * a whole non-square image through OpenAI CLIP's Resize(short side) +
    CenterCrop, as torchvision does it on PIL images.

    python tools/clip_parity.py --out tests/fixtures/clip          # small, committed
    python tools/clip_parity.py --full --out /tmp/clip-full         # ViT-B/32 shapes

Needs: torch, transformers, safetensors, numpy, pillow (CPU wheels suffice).
"""

import argparse
import json
import math
import os

import numpy as np
import torch
from PIL import Image
from safetensors.torch import save_file
from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

CLIP_MEAN = np.array([0.48145466, 0.4578275, 0.40821073], dtype=np.float32)
CLIP_STD = np.array([0.26862954, 0.26130258, 0.27577711], dtype=np.float32)

SMALL = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
             num_attention_heads=4, image_size=32, patch_size=8, projection_dim=16)
VIT_B32 = dict(hidden_size=768, intermediate_size=3072, num_hidden_layers=12,
               num_attention_heads=12, image_size=224, patch_size=32, projection_dim=512)


def randomise(model, gen):
    """Every parameter random, layer norms included, scaled so that activations
    stay O(1) through the depth (HF's default init leaves LN at 1/0, which would not
    test that weight and bias are applied the right way round)."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "norm" in name and name.endswith("weight"):
                p.copy_(1.0 + 0.2 * torch.randn(p.shape, generator=gen))
            elif name.endswith("bias"):
                p.copy_(0.1 * torch.randn(p.shape, generator=gen))
            elif p.dim() >= 2:
                fan_in = int(np.prod(p.shape[1:]))
                if "position_embedding" in name:
                    fan_in = 4
                p.copy_(torch.randn(p.shape, generator=gen) / math.sqrt(fan_in))
            else:
                p.copy_(0.5 * torch.randn(p.shape, generator=gen))


def scene(width, height, rng):
    """A smooth random RGB scene with some texture (uint8)."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    img = np.zeros((height, width, 3), np.float32)
    for c in range(3):
        for _ in range(4):
            fx, fy, ph = rng.uniform(0.02, 0.3), rng.uniform(0.02, 0.3), rng.uniform(0, 6.3)
            img[..., c] += np.sin(fx * xx + fy * yy + ph)
    img = 128 + 25 * img + rng.normal(0, 20, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def normalise(u8_hwc):
    x = u8_hwc.astype(np.float32) / 255.0
    x = (x - CLIP_MEAN) / CLIP_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def openai_resize_center_crop(img, size):
    """torchvision Resize(size, BICUBIC) + CenterCrop(size) on a PIL image, as in
    OpenAI CLIP's `_transform`."""
    w, h = img.size
    if (w, h) != (size, size):
        if w <= h:
            nw, nh = size, int(size * h / w)
        else:
            nw, nh = int(size * w / h), size
        img = img.resize((nw, nh), Image.BICUBIC)
        w, h = img.size
    left = int(round((w - size) / 2.0))
    top = int(round((h - size) / 2.0))
    return img.crop((left, top, left + size, top + size))


@torch.no_grad()
def embeds(model, pixels):
    return model(pixel_values=torch.from_numpy(pixels)).image_embeds.float().numpy()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--full", action="store_true", help="ViT-B/32 shapes instead of the small test config")
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--inputs", type=int, default=3)
    args = ap.parse_args()

    os.makedirs(args.out, exist_ok=True)
    shape = VIT_B32 if args.full else SMALL
    s = shape["image_size"]
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

    config = CLIPVisionConfig(hidden_act="quick_gelu", layer_norm_eps=1e-5, **shape)
    model = CLIPVisionModelWithProjection(config).eval()
    randomise(model, gen)
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, os.path.join(args.out, "weights.safetensors"))
    save_file({k: v.half() for k, v in state.items()}, os.path.join(args.out, "weights_f16.safetensors"))
    with open(os.path.join(args.out, "config.json"), "w") as f:
        json.dump(shape, f, indent=1)

    # 1. The model alone on random preprocessed inputs.
    pixel_values = rng.normal(0, 1, (args.inputs, 3, s, s)).astype(np.float32)
    out = {"pixel_values": pixel_values, "image_embeds": embeds(model, pixel_values)}

    # 2. Windows of a scene: sub-pixel boxes, up- and down-sampling.
    sides_px = [s * 0.75, s * 1.6]
    width, height = 2 * s + 13, int(math.ceil(max(sides_px))) + 5
    img_u8 = scene(width, height, rng)
    img = Image.fromarray(img_u8)
    img.save(os.path.join(args.out, "scene.png"))
    gsd = 0.5
    windows = []
    for side in sides_px:
        for cx, cy in [(side / 2, side / 2), (width - side / 2 - 1.3, height / 2 + 0.37), (width / 2 + 0.25, side / 2 + 0.6)]:
            windows.append(dict(side_m=side * gsd, centre_m=[cx * gsd, cy * gsd]))
    crops, crop_pixels = [], []
    for wdw in windows:
        half = wdw["side_m"] / gsd / 2
        cx, cy = wdw["centre_m"][0] / gsd, wdw["centre_m"][1] / gsd
        box = (cx - half, cy - half, cx + half, cy + half)
        crop = np.asarray(img.resize((s, s), Image.BICUBIC, box=box))
        crops.append(crop)
        crop_pixels.append(normalise(crop))
    e = embeds(model, np.stack(crop_pixels))
    out["window_crops_u8"] = np.stack(crops)
    out["window_embeds"] = e / np.linalg.norm(e, axis=1, keepdims=True)
    with open(os.path.join(args.out, "windows.json"), "w") as f:
        json.dump(dict(gsd_m=gsd, windows=windows), f, indent=1)

    # 3. A whole non-square image, resized on its short side and centre-cropped.
    whole = Image.fromarray(scene(s + 17, 2 * s + 3, rng))
    whole.save(os.path.join(args.out, "whole.png"))
    e = embeds(model, normalise(np.asarray(openai_resize_center_crop(whole, s)))[None])
    out["whole_embed"] = e / np.linalg.norm(e, axis=1, keepdims=True)

    # 4. The same model with its weights rounded to f16 (what the f16 file holds),
    # computed in f32: the reference for loading the f16 file.
    model.half().float()
    out["image_embeds_f16_weights"] = embeds(model, pixel_values)

    save_file({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in out.items()},
              os.path.join(args.out, "expected.safetensors"))
    print(f"wrote {args.out}: {sum(p.numel() for p in model.parameters())} parameters, "
          f"torch {torch.__version__}")


if __name__ == "__main__":
    main()
