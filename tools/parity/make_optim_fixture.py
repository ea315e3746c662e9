#!/usr/bin/env python3
"""PyTorch's AdamW and gradient clip on given gradients, for crates/st-train's optimizer test.

Two parameters (a [3, 5] matrix and a [4] vector, as a weight and a bias), six steps. Each step:
the given gradients, `torch.nn.utils.clip_grad_norm_(params, 1.0)` (HF Trainer's global clip),
then `torch.optim.AdamW(lr=step's lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.01)`. The
gradients span scales from 1e-9 (below eps) to 10 (clipped), with sign flips; the learning rates
change every step (a warm-up and a decay). Written (float32):

  w0, b0               the initial values
  grad_w.K, grad_b.K   the gradients of step K (before clipping)
  lr                   [6] the learning rate of each step
  norm                 [6] the global norm clip_grad_norm_ returned (before clipping)
  w.K, b.K             the values after step K

Usage: python3 tools/parity/make_optim_fixture.py OUT.safetensors   (torch 2.15, CPU)
"""
import sys

import torch
from safetensors.torch import save_file

STEPS = 6


def main(out):
    g = torch.Generator().manual_seed(7)
    w = torch.nn.Parameter(torch.randn(3, 5, generator=g))
    b = torch.nn.Parameter(torch.randn(4, generator=g) * 0.1)
    t = {"w0": w.detach().clone(), "b0": b.detach().clone()}
    lrs = [1e-3, 2e-3, 3e-3, 2.5e-3, 1e-3, 1e-4]
    scales = [1.0, 10.0, 1e-9, 0.3, -2.0, 5.0]
    opt = torch.optim.AdamW([w, b], lr=lrs[0], betas=(0.9, 0.999), eps=1e-8, weight_decay=0.01)
    norms = []
    for k in range(STEPS):
        gw = torch.randn(3, 5, generator=g) * scales[k]
        gb = torch.randn(4, generator=g) * scales[k]
        t[f"grad_w.{k}"], t[f"grad_b.{k}"] = gw.clone(), gb.clone()
        w.grad, b.grad = gw, gb
        norms.append(float(torch.nn.utils.clip_grad_norm_([w, b], 1.0)))
        for group in opt.param_groups:
            group["lr"] = lrs[k]
        opt.step()
        t[f"w.{k}"], t[f"b.{k}"] = w.detach().clone(), b.detach().clone()
    t["lr"] = torch.tensor(lrs, dtype=torch.float32)
    t["norm"] = torch.tensor(norms, dtype=torch.float32)
    save_file({k: v.contiguous() for k, v in t.items()}, out)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
