#!/usr/bin/env python3
"""Parity fixtures for crates/st-model (run once, outputs committed).

Builds small random HF checkpoints with transformers==4.47.1 (torch, CPU, float32):
  siglip/     SiglipVisionModel           -> last_hidden_state
  gemma2/     Gemma2ForCausalLM (tied)    -> logits (causal and prefix-LM 4D mask), greedy ids
  paligemma2/ PaliGemmaForConditionalGeneration, Gemma2 text config -> logits, greedy ids
and NumPy references written from ../../shared/spec/spatialvla.md:
  ego3d.safetensors   back-projection, frequency encoding and MLP of a random depth map
  actions.safetensors action tokenizer encode/decode on the shipped grids (read from a
                      processor_config.json given on the command line) and quantile (un)normalisation

Usage: python3 tools/parity/make_fixtures.py PROCESSOR_CONFIG_JSON OUT_DIR
"""
import json
import os
import sys

import numpy as np
import torch
from safetensors.numpy import save_file as save_np

SEED = 1234


def perturb(model, scale=0.02):
    g = torch.Generator().manual_seed(SEED)
    with torch.no_grad():
        for _, p in sorted(model.named_parameters()):
            p.add_(scale * torch.randn(p.shape, generator=g))


def save_ckpt(model, out):
    model.save_pretrained(out, safe_serialization=True)
    for f in os.listdir(out):
        if f == "generation_config.json":
            os.remove(os.path.join(out, f))


def siglip(out):
    from transformers import SiglipVisionConfig, SiglipVisionModel

    cfg = SiglipVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                             num_attention_heads=2, image_size=28, patch_size=14,
                             vision_use_head=False)
    torch.manual_seed(SEED)
    m = SiglipVisionModel(cfg).eval()
    perturb(m)
    ck = os.path.join(out, "siglip")
    save_ckpt(m, ck)
    g = torch.Generator().manual_seed(SEED + 1)
    px = torch.rand((2, 3, 28, 28), generator=g) * 2 - 1
    with torch.no_grad():
        h = m(pixel_values=px).last_hidden_state
    save_np({"pixel_values": px.numpy(), "last_hidden_state": h.numpy()},
            os.path.join(out, "siglip_io.safetensors"))


def gemma_cfg():
    from transformers import Gemma2Config

    return Gemma2Config(vocab_size=256, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                        num_attention_heads=4, num_key_value_heads=2, head_dim=8,
                        query_pre_attn_scalar=8, attn_implementation="eager")


def gemma2(out):
    from transformers import Gemma2ForCausalLM

    cfg = gemma_cfg()
    torch.manual_seed(SEED)
    m = Gemma2ForCausalLM(cfg).eval()
    perturb(m)
    with torch.no_grad():
        m.model.embed_tokens.weight.mul_(8.0)  # wider greedy margins (tied head)
    ck = os.path.join(out, "gemma2")
    save_ckpt(m, ck)
    g = torch.Generator().manual_seed(SEED + 2)
    ids = torch.randint(3, 256, (1, 10), generator=g)
    ids[0, 0] = 2
    T, P = ids.shape[1], 6
    allowed = torch.tril(torch.ones(T, T, dtype=torch.bool))
    allowed[:P, :P] = True
    mask4 = torch.zeros(1, 1, T, T)
    mask4[0, 0][~allowed] = torch.finfo(torch.float32).min
    with torch.no_grad():
        causal = m(input_ids=ids).logits
        prefix = m(input_ids=ids, attention_mask=mask4).logits
        gen = m.generate(ids, max_new_tokens=6, min_new_tokens=6, do_sample=False)
    save_np({"input_ids": ids.numpy().astype(np.int64), "logits_causal": causal.numpy(),
             "logits_prefix6": prefix.numpy(), "prefix_len": np.array([P], dtype=np.int64),
             "generated": gen[:, T:].numpy().astype(np.int64)},
            os.path.join(out, "gemma2_io.safetensors"))


def paligemma2(out):
    from transformers import PaliGemmaConfig, PaliGemmaForConditionalGeneration

    tc = gemma_cfg().to_dict()
    vc = dict(model_type="siglip_vision_model", hidden_size=32, intermediate_size=64,
              num_hidden_layers=2, num_attention_heads=2, image_size=28, patch_size=14,
              projection_dim=32, vision_use_head=False)
    cfg = PaliGemmaConfig(vision_config=vc, text_config=tc, image_token_index=255,
                          vocab_size=256, projection_dim=32, hidden_size=32)
    cfg._attn_implementation = "eager"
    cfg.text_config._attn_implementation = "eager"
    torch.manual_seed(SEED)
    m = PaliGemmaForConditionalGeneration(cfg).eval()
    perturb(m)
    with torch.no_grad():
        m.language_model.lm_head.weight.mul_(8.0)
    ck = os.path.join(out, "paligemma2")
    save_ckpt(m, ck)
    g = torch.Generator().manual_seed(SEED + 3)
    px01 = torch.rand((1, 3, 28, 28), generator=g)
    text = torch.randint(3, 255, (1, 5), generator=g)
    ids = torch.cat([torch.full((1, 4), 255), torch.tensor([[2]]), text, torch.tensor([[108]])], 1)
    with torch.no_grad():
        px = (px01 - 0.5) / 0.5
        logits = m(input_ids=ids, pixel_values=px).logits
        feats = m.get_image_features(px)
        gen = m.generate(input_ids=ids, pixel_values=px, max_new_tokens=6, min_new_tokens=6,
                         do_sample=False)
    save_np({"input_ids": ids.numpy().astype(np.int64), "pixel_values": px01.numpy(),
             "logits": logits.numpy(), "image_features": feats.numpy(),
             "generated": gen[:, ids.shape[1]:].numpy().astype(np.int64)},
            os.path.join(out, "paligemma2_io.safetensors"))


# ---------------------------------------------------------------- NumPy references from the spec

def ego3d(out):
    rng = np.random.default_rng(SEED)
    B, S, patch, reso, nf, dv = 1, 56, 14, 2, 8, 16
    yy, xx = np.meshgrid(np.linspace(0, 1, S), np.linspace(0, 1, S), indexing="ij")
    depth = (0.8 + 1.2 * yy + 0.3 * np.cos(5 * xx) + 0.05 * rng.random((S, S)))[None].astype(np.float32)
    K = np.array([[623.588 * S / 640, 0, 319.501 * S / 640],
                  [0, 623.588 * S / 480, 239.545 * S / 480], [0, 0, 1]], dtype=np.float32)[None]
    hp = S // patch
    g = hp * reso
    blk = S // g
    pooled = depth.reshape(B, g, blk, g, blk).mean(axis=(2, 4))  # 7x7 block means
    c = (np.arange(g) + 0.5) * blk  # sub-patch centres 3.5, 10.5, ...
    fx, fy, cx, cy = K[0, 0, 0], K[0, 1, 1], K[0, 0, 2], K[0, 1, 2]
    xyz = np.zeros((B, hp * hp, 3 * reso * reso), dtype=np.float64)
    for py in range(hp):
        for px in range(hp):
            for sy in range(reso):
                for sx in range(reso):
                    gy, gx = py * reso + sy, px * reso + sx
                    d = pooled[0, gy, gx]
                    o = (sy * reso + sx) * 3
                    xyz[0, py * hp + px, o:o + 3] = [(c[gx] - cx) / fx * d, (c[gy] - cy) / fy * d, d]
    xyz = xyz.astype(np.float32)
    mean = np.tile(np.array([0, 0, 2], dtype=np.float32), reso * reso)
    xn = (xyz - mean) / 2.0
    f = 2.0 ** np.arange(nf, dtype=np.float32)
    xf = xn[..., None] * f
    enc = np.concatenate([xn[..., None], np.sin(xf), np.cos(xf)], -1).reshape(B, hp * hp, -1)
    fin = enc.shape[-1]
    w0 = (rng.standard_normal((dv, fin)) * 0.1).astype(np.float32)
    b0 = (rng.standard_normal(dv) * 0.1).astype(np.float32)
    lw = (1 + rng.standard_normal(dv) * 0.1).astype(np.float32)
    lb = (rng.standard_normal(dv) * 0.1).astype(np.float32)
    w3 = (rng.standard_normal((dv, dv)) * 0.1).astype(np.float32)
    b3 = (rng.standard_normal(dv) * 0.1).astype(np.float32)
    h = enc @ w0.T + b0
    mu, var = h.mean(-1, keepdims=True), h.var(-1, keepdims=True)
    h = (h - mu) / np.sqrt(var + 1e-5) * lw + lb
    h = np.maximum(h, 0)
    emb = h @ w3.T + b3
    save_np({"depth": depth, "intrinsics": K, "xyz": xyz, "encoding": enc.astype(np.float32),
             "embedding": emb.astype(np.float32),
             "position_embedding_head.0.weight": w0, "position_embedding_head.0.bias": b0,
             "position_embedding_head.1.weight": lw, "position_embedding_head.1.bias": lb,
             "position_embedding_head.3.weight": w3, "position_embedding_head.3.bias": b3},
            os.path.join(out, "ego3d.safetensors"))


def actions(proc_path, out):
    pc = json.load(open(proc_path))
    bp = pc["bin_policy"]
    T, R = bp["translation"], bp["rotation"]
    th, ph, rr = (np.array(T[k]) for k in ("theta_bins", "phi_bins", "r_bins"))
    ro, pi, ya = (np.array(R[k]) for k in ("roll_bins", "pitch_bins", "yaw_bins"))
    begin = 257153
    nth, nph, nr = len(th) - 1, len(ph) - 1, len(rr) - 1
    nro, npi, nya = len(ro) - 1, len(pi) - 1, len(ya) - 1
    rng = np.random.default_rng(SEED)
    a = np.concatenate([rng.uniform(-1, 1, (64, 6)), rng.uniform(0, 1, (64, 1))], 1)
    a[:4, :6] = [[0, 0, 0, -1, -1, -1], [1, 1, 1, 1, 1, 1], [-1, -1, -1, 0, 0, 0], [0.5, -0.5, 0.2, 0.9999, -0.9999, 0.0]]
    x, y, z = a[:, 0], a[:, 1], a[:, 2]
    theta = np.arctan2(np.sqrt(x ** 2 + y ** 2), z)
    phi = np.arctan2(y, x)
    r = np.sqrt(x ** 2 + y ** 2 + z ** 2)
    ti, pj, rk = np.digitize(theta, th[1:-1]), np.digitize(phi, ph[1:-1]), np.digitize(r, rr[1:-1])
    rot = lambda v, b, n: np.clip(np.digitize(v, b) - 1, 0, n - 1)
    roi, pii, yai = rot(a[:, 3], ro, nro), rot(a[:, 4], pi, npi), rot(a[:, 5], ya, nya)
    grip = (a[:, 6] >= 0.5).astype(np.int64)
    ntr = nth * nph * nr
    nrot = nro * npi * nya
    ids = np.stack([begin + ti * nph * nr + pj * nr + rk,
                    begin + ntr + roi * npi * nya + pii * nya + yai,
                    begin + ntr + nrot + grip], 1).astype(np.int64)
    mid = lambda b, i: 0.5 * (b[i] + b[i + 1])
    mt, mp, mr = mid(th, ti), mid(ph, pj), mid(rr, rk)
    dec = np.stack([np.clip(mr * np.sin(mt) * np.cos(mp), -1, 1), np.clip(mr * np.sin(mt) * np.sin(mp), -1, 1),
                    np.clip(mr * np.cos(mt), -1, 1), mid(ro, roi), mid(pi, pii), mid(ya, yai),
                    grip.astype(np.float64)], 1)
    st = pc["statistics"]["bridge_orig/1.0.0"]["action"]
    q01, q99 = np.array(st["q01"]), np.array(st["q99"])
    mask = np.array(st.get("mask", [True] * 6 + [False]))
    raw = np.where(mask, 0.5 * (a + 1) * (q99 - q01) + q01, a)
    norm = np.where(mask, np.clip(2 * (raw - q01) / (q99 - q01 + 1e-8) - 1, -1, 1), raw)
    unnorm_dec = np.where(mask, 0.5 * (dec + 1) * (q99 - q01) + q01, dec)
    save_np({"actions": a, "ids": ids, "decoded": dec, "raw": raw, "normalized": norm,
             "unnormalized_decoded": unnorm_dec}, os.path.join(out, "actions.safetensors"))


if __name__ == "__main__":
    proc, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    ego3d(out)
    actions(proc, out)
    siglip(out)
    gemma2(out)
    paligemma2(out)
    print("fixtures written to", out)
