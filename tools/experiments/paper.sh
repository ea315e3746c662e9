#!/usr/bin/env bash
# The paper's experiment in our simulator (EXPERIMENTS.md, sections 3-5), end to end:
#   1. scripted demonstrations: the clean expert, then DART-style noisy passes (successes only);
#   2. the base: the `small` preset trained from scratch on them without traces (our stand-in for
#      the pre-trained SpatialVLA; its action grids fitted to the targets);
#   3. LoRA fine-tuning on 52 of them, without traces, with traces C/30 and TraceVLA-style, as the
#      paper does (statistics recomputed from the 52, as SpatialVLA does), and without traces and
#      with C/30 again keeping the base's statistics (--stats base), and each ablation setting
#      (C/15, C/7, A/30, A/15) and the TraceVLA-style baseline fine-tuned on its own the same way;
#   4. `stvla eval sweep` over every row of the paper's tables, and the scripted expert through
#      the base's action grid (what the grid alone allows).
# Usage: tools/experiments/paper.sh [EXP_DIR] (default exp/); STVLA=path/to/stvla (default: the
# release build, built first). Each stage is skipped when its output exists, so a stopped run
# continues where it was (training itself resumes with `stvla train resume RUN`).
set -euo pipefail
EXP=${1:-exp}
if [ -z "${STVLA:-}" ]; then
  cargo build --release -p stvla
  STVLA=target/release/stvla
fi
EPISODES=${EVAL_EPISODES:-0..8}
mkdir -p "$EXP"
S=(--width 320 --height 240)

if [ ! -f "$EXP/store/index.json" ]; then
  "$STVLA" sim record --tasks all --episodes 0..24 "${S[@]}" --only-successful --seed 0 --out "$EXP/store"
  "$STVLA" sim record --tasks all --episodes 0..24 "${S[@]}" --only-successful \
    --action-noise 0.004 --seed 1 --out "$EXP/store"
fi

train() { # RUN_NAME CHECKPOINT_NAME ARGS...
  local run=$1 ck=$2; shift 2
  if [ ! -f "$EXP/$ck/config.json" ]; then
    if [ -d "$EXP/$run" ]; then "$STVLA" train resume "$EXP/$run" --no-progress
    else "$STVLA" train --data "$EXP/store" --val-episodes 6 --batch-size 8 --seed 0 \
      --log-every 10 --checkpoint-every 200 --no-progress --out "$EXP/$run" "$@"; fi
    "$STVLA" train export "$EXP/$run" --out "$EXP/$ck"
  fi
}
train run_base ck_base --preset small --traces none --epochs 2 --lr 1e-3 --warmup-steps 40 \
  --schedule cosine
FT=(--base "$EXP/ck_base" --episodes 52 --lora-rank 32 --lora-alpha 32 --lr 5e-4 --epochs 1)
train run_ft_none ck_ft_none "${FT[@]}" --traces none
train run_ft_c30 ck_ft_c30 "${FT[@]}" --traces c --buffer 30 --trace-cache "$EXP/trcache"
train run_ft_tracevla ck_ft_tracevla "${FT[@]}" --traces tracevla --buffer 30 --trace-cache "$EXP/trcache"
train run_bs_none ck_bs_none "${FT[@]}" --stats base --traces none
train run_bs_c30 ck_bs_c30 "${FT[@]}" --stats base --traces c --buffer 30 --trace-cache "$EXP/trcache"
# Each ablation setting fine-tuned on its own, as the paper does (base statistics).
for vb in "c 15" "c 7" "a 30" "a 15"; do
  set -- $vb
  train "run_bs_$1$2" "ck_bs_$1$2" "${FT[@]}" --stats base --traces "$1" --buffer "$2" \
    --trace-cache "$EXP/trcache"
done
train run_bs_tracevla ck_bs_tracevla "${FT[@]}" --stats base --traces tracevla --buffer 30 \
  --trace-cache "$EXP/trcache"

cat > "$EXP/sweep.toml" <<TOML
out = "$EXP/sweep"
tasks = "all"
episodes = "$EPISODES"
seed = 0
jobs = 2
video_width = 0
width = 320
height = 240

[[run]]
label = "Base (SpatialVLA stand-in)"
policy = "$EXP/ck_base"
traces = "none"

[[run]]
label = "Base + traces C/30 (zero-shot)"
policy = "$EXP/ck_base"
traces = "c"
buffer = 30

[[run]]
label = "Base + traces C/15 (zero-shot)"
policy = "$EXP/ck_base"
traces = "c"
buffer = 15

[[run]]
label = "Base + traces C/7 (zero-shot)"
policy = "$EXP/ck_base"
traces = "c"
buffer = 7

[[run]]
label = "Base + traces A/30 (zero-shot)"
policy = "$EXP/ck_base"
traces = "a"
buffer = 30

[[run]]
label = "Base, TraceVLA-style (zero-shot)"
policy = "$EXP/ck_base"
traces = "tracevla"

[[run]]
label = "Scripted expert through the base's action grid"
policy = "scripted"
quantize = "$EXP/ck_base"

[[run]]
label = "Fine-tuned, no traces"
policy = "$EXP/ck_ft_none"
traces = "none"

[[run]]
label = "Fine-tuned TraceVLA-style"
policy = "$EXP/ck_ft_tracevla"
traces = "tracevla"
buffer = 30

[[run]]
label = "Fine-tuned, no traces, base statistics"
policy = "$EXP/ck_bs_none"
traces = "none"

[[run]]
label = "ST-VLA C/30, base statistics"
policy = "$EXP/ck_bs_c30"
traces = "c"
buffer = 30

[[run]]
label = "ST-VLA C/15, own fine-tune, base statistics"
policy = "$EXP/ck_bs_c15"
traces = "c"
buffer = 15

[[run]]
label = "ST-VLA C/7, own fine-tune, base statistics"
policy = "$EXP/ck_bs_c7"
traces = "c"
buffer = 7

[[run]]
label = "ST-VLA A/30, own fine-tune, base statistics"
policy = "$EXP/ck_bs_a30"
traces = "a"
buffer = 30

[[run]]
label = "ST-VLA A/15, own fine-tune, base statistics"
policy = "$EXP/ck_bs_a15"
traces = "a"
buffer = 15

[[run]]
label = "Fine-tuned TraceVLA-style, base statistics"
policy = "$EXP/ck_bs_tracevla"
traces = "tracevla"
buffer = 30

[[run]]
label = "ST-VLA C/30"
policy = "$EXP/ck_ft_c30"
traces = "c"
buffer = 30

[[run]]
label = "ST-VLA C/15"
policy = "$EXP/ck_ft_c30"
traces = "c"
buffer = 15

[[run]]
label = "ST-VLA C/7"
policy = "$EXP/ck_ft_c30"
traces = "c"
buffer = 7

[[run]]
label = "ST-VLA A/30"
policy = "$EXP/ck_ft_c30"
traces = "a"
buffer = 30

[[run]]
label = "ST-VLA A/15"
policy = "$EXP/ck_ft_c30"
traces = "a"
buffer = 15
TOML
"$STVLA" eval sweep "$EXP/sweep.toml"
