#!/usr/bin/env bash
# The paper's comparison on the one task the default checkpoint solves (EXPERIMENTS.md section
# 11): fine-tune checkpoints/default on the same new eggplant episodes with and without Spatial
# Traces (variant C, buffer 30), then evaluate both on 100 held-out eggplant layouts.
# Usage: tools/experiments/traces_eggplant.sh EXP [STVLA]; every stage skips what is done, so
# running it again after an interruption resumes (training through `stvla train resume`).
set -euo pipefail
EXP=${1:?usage: traces_eggplant.sh EXP [STVLA]}
B=${2:-stvla}
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
mkdir -p "$EXP"
STORE="$EXP/store"
# New layouts (random:300, never the base's random:100 nor the evaluation's random:200): half
# plain, half starting after 6 random actions; successful episodes only. Reruns skip what is stored.
"$B" -q sim record --expert reactive --layouts random:300 --tasks eggplant --episodes 0..60 \
  --seed 11 --width 320 --height 240 --only-successful --out "$STORE"
"$B" -q sim record --expert reactive --layouts random:300 --tasks eggplant --episodes 60..120 \
  --perturb-steps 6 --seed 12 --width 320 --height 240 --only-successful --out "$STORE"
arm() {
  local T=$1 RUN="$EXP/run_$1"
  if [ -f "$RUN/final/model.safetensors" ] || [ -f "$RUN/final/adapter_config.json" ]; then :
  elif [ -d "$RUN/checkpoints" ]; then "$B" train resume "$RUN" --no-progress
  else
    "$B" train --base "$ROOT/checkpoints/default" --mode full --data "$STORE" --val-episodes 4 \
      --traces "$T" --stats base --epochs 1 --batch-size 8 --lr 1e-4 --warmup-steps 50 \
      --schedule cosine --seed 0 --checkpoint-every 250 --no-progress --out "$RUN"
  fi
  [ -f "$EXP/ck_$T/config.json" ] || "$B" train export "$RUN" --out "$EXP/ck_$T"
  "$B" eval --policy "$EXP/ck_$T" --traces "$T" --layouts random:200 --tasks eggplant \
    --episodes 0..100 --width 320 --height 240 --seed 0 --jobs 1 --video-width 0 \
    --out "$EXP/ev_$T"
}
# The two arms side by side, one thread each.
arm none > "$EXP/arm_none.log" 2>&1 &
arm c > "$EXP/arm_c.log" 2>&1 &
wait %1 && wait %2
# The base itself on the same episodes, for the paired comparison.
"$B" eval --policy "$ROOT/checkpoints/default" --traces none --layouts random:200 \
  --tasks eggplant --episodes 0..100 --width 320 --height 240 --seed 0 --jobs 1 \
  --video-width 0 --out "$EXP/ev_base"
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_base" "$EXP/ev_none" "$EXP/ev_c"
