#!/usr/bin/env python3
"""ZoeDepth parity fixtures for crates/st-model (run once, outputs committed).

Builds a small random `ZoeDepthForDepthEstimation` with transformers==4.47.1 (torch, CPU, float32):
a tiny BEiT backbone (4 layers, width 32, relative position bias, layer scale), the DPT neck, and
the metric-bins head with two bin configurations (nyu, kitti) plus the router. The weights are
rounded to bfloat16 (the checkpoint is stored in bf16 to stay small) and the references are
computed in float32 from those rounded values.

  zoedepth/                 config.json + model.safetensors (bf16)
  zoedepth_io.safetensors   pixel_values_{a,b,rect} -> predicted_depth_*, domain_logits_*
                            (a picks the first head, b the second; rect is a batch of 2 at a size
                            other than the config's image size, so the relative position bias
                            table is interpolated and the fusion resizes its residuals)
  resize_io.safetensors     F.interpolate(bicubic, align_corners=True) up and down, reflect pad
  zoe_path_io.safetensors   SpatialVLA's depth path on a 224x224 image (u8): pad 31 reflect,
                            bicubic to 384, (x-0.5)/0.5, model, bicubic to 286, crop 31

Usage: python3 tools/parity/make_zoedepth_fixtures.py OUT_DIR
"""
import os
import sys

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

SEED = 4321


def tiny_config():
    from transformers import BeitConfig, ZoeDepthConfig

    backbone = BeitConfig(
        image_size=64, patch_size=16, num_hidden_layers=4, hidden_size=32, intermediate_size=64,
        num_attention_heads=4, use_relative_position_bias=True, layer_scale_init_value=0.1,
        reshape_hidden_states=False, out_features=["stage1", "stage2", "stage3", "stage4"],
    )
    return ZoeDepthConfig(
        backbone_config=backbone.to_dict(),
        neck_hidden_sizes=[8, 16, 24, 32],
        fusion_hidden_size=16,
        bottleneck_features=16,
        num_relative_features=8,
        bin_embedding_dim=16,
        num_attractors=[4, 3, 2, 1],
        bin_configurations=[
            {"name": "nyu", "n_bins": 8, "min_depth": 1e-3, "max_depth": 10.0},
            {"name": "kitti", "n_bins": 12, "min_depth": 1e-3, "max_depth": 80.0},
        ],
        num_patch_transformer_layers=4,
        patch_transformer_hidden_size=128,
        patch_transformer_intermediate_size=32,
        patch_transformer_num_attention_heads=4,
    )


def randomize(model):
    g = torch.Generator().manual_seed(SEED)
    with torch.no_grad():
        for name, p in sorted(model.named_parameters()):
            if "relative_position_bias_table" in name:
                v = 0.5 * torch.randn(p.shape, generator=g)
            elif p.dim() == 1 and ("layernorm" in name or "norm" in name) and name.endswith("weight"):
                v = 1.0 + 0.1 * torch.randn(p.shape, generator=g)
            elif p.dim() <= 1:
                v = 0.1 * torch.randn(p.shape, generator=g)
            else:
                fan_in = p[0].numel()
                v = torch.randn(p.shape, generator=g) / fan_in ** 0.5
            p.copy_(v.to(torch.bfloat16).to(torch.float32))


def main(out):
    from transformers import ZoeDepthForDepthEstimation

    torch.manual_seed(SEED)
    m = ZoeDepthForDepthEstimation(tiny_config()).eval()
    randomize(m)

    g = torch.Generator().manual_seed(SEED + 1)
    # Centre the router between two random inputs so that each picks a different head.
    pxs = [torch.rand((1, 3, 64, 64), generator=g) * 2 - 1 for _ in range(8)]
    with torch.no_grad():
        d = [float((lambda l: l[0, 0] - l[0, 1])(m(pixel_values=px).domain_logits)) for px in pxs]
        hi, lo = max(range(8), key=lambda i: d[i]), min(range(8), key=lambda i: d[i])
        bias = m.metric_head.mlp_classifier.linear2.bias
        bias[0] += torch.tensor(-(d[hi] + d[lo]) / 2).to(torch.bfloat16).float()
        bias.copy_(bias.to(torch.bfloat16).float())
    io = {}
    for px, key, want in ((pxs[hi], "a", 0), (pxs[lo], "b", 1)):
        with torch.no_grad():
            o = m(pixel_values=px)
        logits = o.domain_logits[0]
        assert int(logits.argmax()) == want, (key, logits)
        print(key, "logits", logits.tolist())
        io[f"pixel_values_{key}"] = px
        io[f"predicted_depth_{key}"] = o.predicted_depth
        io[f"domain_logits_{key}"] = o.domain_logits
    px = torch.rand((2, 3, 48, 80), generator=g) * 2 - 1
    with torch.no_grad():
        o = m(pixel_values=px)
    io["pixel_values_rect"] = px
    io["predicted_depth_rect"] = o.predicted_depth
    io["domain_logits_rect"] = o.domain_logits

    ck = os.path.join(out, "zoedepth")
    m.to(torch.bfloat16).save_pretrained(ck, safe_serialization=True)
    m.to(torch.float32)
    save_file({k: v.contiguous() for k, v in io.items()}, os.path.join(out, "zoedepth_io.safetensors"))

    # Resizes.
    x = torch.rand((2, 3, 13, 17), generator=g) * 4 - 2
    rs = {
        "x": x,
        "up": F.interpolate(x, size=(29, 23), mode="bicubic", align_corners=True),
        "down": F.interpolate(x, size=(7, 5), mode="bicubic", align_corners=True),
        "one": F.interpolate(x, size=(1, 9), mode="bicubic", align_corners=True),
        "bilinear_ac": F.interpolate(x, size=(29, 8), mode="bilinear", align_corners=True),
        "bilinear": F.interpolate(x, size=(29, 8), mode="bilinear", align_corners=False),
        "reflect": F.pad(x, (5, 5, 5, 5), mode="reflect"),
    }
    save_file({k: v.contiguous() for k, v in rs.items()}, os.path.join(out, "resize_io.safetensors"))

    # SpatialVLA's depth path.
    img = (torch.rand((1, 3, 224, 224), generator=g) * 255).round().to(torch.uint8)
    x = img.float() / 255.0
    x = F.pad(x, (31, 31, 31, 31), mode="reflect")
    x = F.interpolate(x, size=(384, 384), mode="bicubic", align_corners=True)
    x = (x - 0.5) / 0.5
    with torch.no_grad():
        d = m(pixel_values=x).predicted_depth
    d = F.interpolate(d.unsqueeze(1), size=(286, 286), mode="bicubic", align_corners=True)
    d = d[:, 0, 31:-31, 31:-31]
    save_file({"image": img.contiguous(), "depth": d.contiguous()},
              os.path.join(out, "zoe_path_io.safetensors"))
    print("fixtures written to", out)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "crates/st-model/tests/fixtures")
