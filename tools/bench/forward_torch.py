#!/usr/bin/env python3
"""transformers side of the st-model benchmark, and the interleaving driver.

  python3 tools/bench/forward_torch.py time DIR REPS    # one torch measurement (JSON)
  python3 tools/bench/forward_torch.py layers REPS      # real-size SigLIP / Gemma2 layer (JSON)
  python3 tools/bench/forward_torch.py drive BIN DIR ROUNDS REPS
      # alternates `BIN time DIR REPS` (candle) and this script's `time` (torch) ROUNDS times,
      # then `layers`, and prints the minima and ratios. Both sides use 2 threads.

CPU time (user + sys of the process), minimum over repetitions; DIR is the mid-size
PaliGemma2-style checkpoint written by `bench_forward write DIR` (same weights on both sides).
"""
import inspect
import json
import os
import subprocess
import sys
import time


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


def inputs(cfg, torch):
    n = (cfg.vision_config.image_size // cfg.vision_config.patch_size) ** 2
    ids = [cfg.image_token_index] * n + [2, 651, 2004, 611, 573, 14651, 611, 573, 10239, 108]
    s = cfg.vision_config.image_size
    px = torch.tensor([((i * 7919) % 1000) / 1000.0 for i in range(3 * s * s)],
                      dtype=torch.float32).reshape(1, 3, s, s)
    return torch.tensor([ids]), (px - 0.5) / 0.5


def time_model(d, reps):
    import torch
    from transformers import PaliGemmaForConditionalGeneration

    torch.set_num_threads(2)
    m = PaliGemmaForConditionalGeneration.from_pretrained(d, attn_implementation="eager").eval()
    ids, px = inputs(m.config, torch)
    # The whole prompt is the prefix (bidirectional), as in candle. transformers 4.47 treats every
    # prefill token so; >= 4.50 only those whose token type is 0, and is causal without them.
    kw = dict(input_ids=ids, pixel_values=px, token_type_ids=torch.zeros_like(ids),
              attention_mask=torch.ones_like(ids))
    out = {}
    with torch.no_grad():
        out["forward_cpu_s"] = min_cpu(reps, lambda: m(**kw))
        res = {}

        def gen():
            res["g"] = m.generate(**kw, max_new_tokens=13, min_new_tokens=13, do_sample=False)
        out["generate13_cpu_s"] = min_cpu(reps, gen)
    out["tokens"] = res["g"][0, ids.shape[1]:].tolist()
    print(json.dumps(out))


def time_layers(reps):
    import torch
    from transformers import Gemma2Config, SiglipVisionConfig
    from transformers.models.gemma2.modeling_gemma2 import Gemma2DecoderLayer, Gemma2RotaryEmbedding
    from transformers.models.siglip.modeling_siglip import SiglipEncoderLayer

    torch.set_num_threads(2)
    vc = SiglipVisionConfig(hidden_size=1152, intermediate_size=4304, num_attention_heads=16,
                            num_hidden_layers=1, patch_size=14, image_size=224)
    vc._attn_implementation = "eager"
    sl = SiglipEncoderLayer(vc).eval()
    tc = Gemma2Config(attn_implementation="eager")
    tc._attn_implementation = "eager"
    gl = Gemma2DecoderLayer(tc, 0).eval()
    x = torch.randn(1, 256, 1152)
    h = torch.randn(1, 267, 2304)
    pos = torch.arange(267)[None]
    kwargs = dict(attention_mask=None, position_ids=pos, cache_position=torch.arange(267))
    with torch.no_grad():
        if "position_embeddings" in inspect.signature(gl.forward).parameters:
            # transformers >= 4.48 passes the rotary tables in; 4.47 computes them in the layer.
            rope = Gemma2RotaryEmbedding(dim=256, max_position_embeddings=8192, base=10000.0)
            kwargs["position_embeddings"] = rope(h, pos)
        sig = min_cpu(reps, lambda: sl(x, None))
        gem = min_cpu(reps, lambda: gl(h, **kwargs))
    print(json.dumps({"siglip_so400m_layer_cpu_s": sig, "gemma2_2b_layer_t267_cpu_s": gem}))


def drive(binary, d, rounds, reps):
    env = dict(os.environ, RAYON_NUM_THREADS="2", OMP_NUM_THREADS="2")
    ours, peer = [], []
    for _ in range(rounds):
        ours.append(json.loads(subprocess.check_output([binary, "time", d, str(reps)], env=env).decode().strip().splitlines()[-1]))
        peer.append(json.loads(subprocess.check_output([sys.executable, __file__, "time", d, str(reps)], env=env).decode().strip().splitlines()[-1]))
    lo = json.loads(subprocess.check_output([binary, "layers", str(reps)], env=env).decode().strip().splitlines()[-1])
    lp = json.loads(subprocess.check_output([sys.executable, __file__, "layers", str(reps)], env=env).decode().strip().splitlines()[-1])
    res = {}
    for k in ("forward_cpu_s", "generate13_cpu_s"):
        a, b = min(o[k] for o in ours), min(p[k] for p in peer)
        res[k] = {"candle": a, "torch": b, "ratio_candle_over_torch": a / b}
    for k in lo:
        res[k] = {"candle": lo[k], "torch": lp[k], "ratio_candle_over_torch": lo[k] / lp[k]}
    res["tokens_equal"] = ours[0]["tokens"] == peer[0]["tokens"]
    res["tokens"] = {"candle": ours[0]["tokens"], "torch": peer[0]["tokens"]}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "time":
        time_model(sys.argv[2], int(sys.argv[3]))
    elif cmd == "layers":
        time_layers(int(sys.argv[2]))
    elif cmd == "drive":
        drive(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    else:
        sys.exit(__doc__)
