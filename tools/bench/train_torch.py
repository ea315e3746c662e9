#!/usr/bin/env python3
"""PyTorch + transformers + peft side of the st-train throughput benchmark, and the driver.

  python3 tools/bench/train_torch.py time DIR MODE STEPS    # one torch measurement (JSON)
  python3 tools/bench/train_torch.py peft-check DIR OUT      # our saved adapters in peft
      # loads OUT (written by `bench_train adapter DIR OUT`) with PeftModel.from_pretrained
      # onto DIR and compares the logits with ours (prints the max abs difference as JSON)
  python3 tools/bench/train_torch.py drive BIN DIR ROUNDS STEPS
      # alternates `BIN time DIR MODE STEPS` (candle) and this script's `time` (torch) for
      # MODE in full, lora, ROUNDS times, and prints the minima and the ratios.

DIR is written by `bench_train write DIR`: the tiny config as a PaliGemma2-style checkpoint
(SigLIP 56 px / 2 layers / width 32, Gemma2 2 layers / width 64, vocab 8494) that
`PaliGemmaForConditionalGeneration` loads, plus `batch.safetensors` (8 examples: 16 image
tokens, bos, a 27-byte instruction, 12 action ids, eos; T = 57). One training step = forward
with `labels` (-100 on the prompt; the prefix-LM mask from `token_type_ids`), cross-entropy on
the 13 suffix ids, backward, clip_grad_norm_(1.0), AdamW(lr 5e-5, betas (0.9, 0.999), eps 1e-8,
weight decay 0), zero_grad. LoRA: peft r 32, alpha 32, dropout 0, on q/k/v/o/gate/up/down_proj,
out_proj, fc1, fc2 and the projector `linear`. CPU time of the process per step (`time.process_time`),
one thread on each side (torch.set_num_threads(1); RAYON_NUM_THREADS=1 for candle).
"""
import json
import os
import subprocess
import sys
import time

TARGETS = ["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj",
           "out_proj", "fc1", "fc2", "linear"]


def cpu():
    return time.process_time()


def time_model(d, mode, steps):
    import torch
    from safetensors.torch import load_file
    from transformers import PaliGemmaForConditionalGeneration

    torch.set_num_threads(1)
    torch.manual_seed(0)
    m = PaliGemmaForConditionalGeneration.from_pretrained(d, attn_implementation="eager")
    if mode == "lora":
        from peft import LoraConfig, get_peft_model
        m = get_peft_model(m, LoraConfig(r=32, lora_alpha=32, lora_dropout=0.0,
                                         target_modules=TARGETS, init_lora_weights="gaussian"))
    m.train()
    b = load_file(os.path.join(d, "batch.safetensors"))
    ids_all, px_all = b["input_ids"], (b["pixel_values"] - 0.5) / 0.5
    plen = int(b["prompt_len"][0])
    params = [p for p in m.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=5e-5, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
    fw, bw, op = [], [], []
    n = ids_all.shape[0]
    for i in range(steps + 2):
        k = i % n
        ids = ids_all[k:k + 1]
        px = px_all[k:k + 1]
        tt = torch.zeros_like(ids)
        tt[:, plen:] = 1
        labels = ids.clone()
        labels[:, :plen] = -100
        t0 = cpu()
        out = m(input_ids=ids, pixel_values=px, token_type_ids=tt, labels=labels,
                attention_mask=torch.ones_like(ids))
        loss = out.loss
        loss.item()
        t1 = cpu()
        loss.backward()
        t2 = cpu()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        t3 = cpu()
        if i >= 2:
            fw.append(t1 - t0)
            bw.append(t2 - t1)
            op.append(t3 - t2)
    tot = [a + b_ + c for a, b_, c in zip(fw, bw, op)]
    mean = lambda v: sum(v) / len(v)
    print(json.dumps({"step_cpu_s_min": min(tot), "step_cpu_s_mean": mean(tot),
                      "forward_cpu_s_mean": mean(fw), "backward_cpu_s_mean": mean(bw),
                      "optimizer_cpu_s_mean": mean(op),
                      "trainable_params": sum(p.numel() for p in params), "steps": steps}))


def peft_check(d, out):
    import torch
    from peft import PeftModel
    from safetensors.torch import load_file
    from transformers import PaliGemmaForConditionalGeneration

    base = PaliGemmaForConditionalGeneration.from_pretrained(d, attn_implementation="eager")
    m = PeftModel.from_pretrained(base, out).eval()
    b = load_file(os.path.join(d, "batch.safetensors"))
    ids, px = b["input_ids"][:1], (b["pixel_values"][:1] - 0.5) / 0.5
    plen = int(b["prompt_len"][0])
    tt = torch.zeros_like(ids)
    tt[:, plen:] = 1
    labels = ids.clone()
    labels[:, :plen] = -100
    with torch.no_grad():
        got = m(input_ids=ids, pixel_values=px, token_type_ids=tt, labels=labels,
                attention_mask=torch.ones_like(ids)).logits
        with m.disable_adapter():
            plain = m(input_ids=ids, pixel_values=px, token_type_ids=tt, labels=labels,
                      attention_mask=torch.ones_like(ids)).logits
    ours = load_file(os.path.join(out, "logits.safetensors"))["logits"]
    n_lora = sum(1 for k in m.state_dict() if "lora_" in k)
    print(json.dumps({"max_abs_diff": float((got - ours).abs().max()),
                      "adapter_effect_max_abs": float((plain - ours).abs().max()),
                      "max_abs_logit": float(ours.abs().max()), "lora_tensors": n_lora}))


def last_json(cmd, env):
    return json.loads(subprocess.check_output(cmd, env=env).decode().strip().splitlines()[-1])


def drive(binary, d, rounds, steps):
    env = dict(os.environ, RAYON_NUM_THREADS="1", OMP_NUM_THREADS="1")
    res = {}
    for mode in ("full", "lora"):
        ours, peer = [], []
        for _ in range(rounds):
            ours.append(last_json([binary, "time", d, mode, str(steps)], env))
            peer.append(last_json([sys.executable, __file__, "time", d, mode, str(steps)], env))
        r = {}
        for k in ("step_cpu_s_min", "step_cpu_s_mean", "forward_cpu_s_mean",
                  "backward_cpu_s_mean", "optimizer_cpu_s_mean"):
            a, p = min(o[k] for o in ours), min(q[k] for q in peer)
            r[k] = {"candle": a, "torch": p, "ratio_candle_over_torch": a / p}
        r["samples_per_s_mean"] = {"candle": 1 / r["step_cpu_s_mean"]["candle"],
                                   "torch": 1 / r["step_cpu_s_mean"]["torch"]}
        r["trainable_params"] = {"candle": ours[0]["trainable_params"],
                                 "torch": peer[0]["trainable_params"]}
        res[mode] = r
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "time":
        time_model(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    elif cmd == "peft-check":
        peft_check(sys.argv[2], sys.argv[3])
    elif cmd == "drive":
        drive(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    else:
        sys.exit(__doc__)
