#!/usr/bin/env python3
"""transformers side of the ZoeDepth benchmark, and the interleaving driver.

  python3 tools/bench/zoedepth_torch.py time DIR REPS   # one torch measurement (JSON)
  python3 tools/bench/zoedepth_torch.py layer REPS      # one real-size BEiT-L layer at 384 (JSON)
  python3 tools/bench/zoedepth_torch.py drive BIN DIR ROUNDS REPS
      # alternates `BIN time DIR REPS` (candle) and this script's `time` (torch) ROUNDS times,
      # then `layer` on both, and prints the minima and ratios. Both sides use 2 threads.

CPU time (user + sys of the process), minimum over repetitions; DIR is the mid-size ZoeDepth
checkpoint written by `bench_zoedepth write DIR` (same weights on both sides).
"""
import json
import os
import subprocess
import sys


def cpu():
    t = os.times()
    return t.user + t.system


def min_cpu(reps, f):
    f()
    best = float("inf")
    for _ in range(reps):
        t0 = cpu()
        f()
        best = min(best, cpu() - t0)
    return best


def pixels(s, torch):
    px = torch.tensor([((i * 7919) % 1000) / 500.0 - 1.0 for i in range(3 * s * s)],
                      dtype=torch.float32)
    return px.reshape(1, 3, s, s)


def time_model(d, reps):
    import torch
    from transformers import ZoeDepthForDepthEstimation

    torch.set_num_threads(2)
    m = ZoeDepthForDepthEstimation.from_pretrained(d).eval()
    x = pixels(m.config.backbone_config.image_size, torch)
    res = {}
    with torch.no_grad():
        def fwd():
            res["d"] = m(pixel_values=x).predicted_depth
        t = min_cpu(reps, fwd)
    print(json.dumps({"forward_cpu_s": t, "mean_depth": float(res["d"].mean())}))


def time_layer(reps):
    import torch
    from transformers import BeitConfig
    from transformers.models.beit.modeling_beit import BeitLayer

    torch.set_num_threads(2)
    c = BeitConfig(hidden_size=1024, num_attention_heads=16, intermediate_size=4096,
                   image_size=384, patch_size=16, use_relative_position_bias=True,
                   layer_scale_init_value=0.1)
    layer = BeitLayer(c, window_size=(24, 24)).eval()
    x = torch.randn(1, 577, 1024)
    with torch.no_grad():
        t = min_cpu(reps, lambda: layer(x, resolution=(384, 384)))
    print(json.dumps({"beit_l_layer_384_cpu_s": t}))


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def drive(bin_, d, rounds, reps):
    cand, tor = [], []
    for _ in range(rounds):
        cand.append(run_json([bin_, "time", d, str(reps)]))
        tor.append(run_json([sys.executable, __file__, "time", d, str(reps)]))
    c = min(r["forward_cpu_s"] for r in cand)
    t = min(r["forward_cpu_s"] for r in tor)
    cl = run_json([bin_, "layer", str(reps)])["beit_l_layer_384_cpu_s"]
    tl = run_json([sys.executable, __file__, "layer", str(reps)])["beit_l_layer_384_cpu_s"]
    print(json.dumps({
        "candle_forward_cpu_s": c, "torch_forward_cpu_s": t, "ratio_forward": c / t,
        "candle_stages": min(cand, key=lambda r: r["forward_cpu_s"]),
        "mean_depth_candle": cand[0]["mean_depth"], "mean_depth_torch": tor[0]["mean_depth"],
        "candle_beit_l_layer_cpu_s": cl, "torch_beit_l_layer_cpu_s": tl, "ratio_layer": cl / tl,
    }, indent=1))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "time":
        time_model(sys.argv[2], int(sys.argv[3]))
    elif cmd == "layer":
        time_layer(int(sys.argv[2]))
    elif cmd == "drive":
        drive(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    else:
        raise SystemExit(__doc__)
