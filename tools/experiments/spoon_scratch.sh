#!/usr/bin/env bash
# Does a model that sees more learn the spoon? (EXPERIMENTS.md section 16, second part.) Two bases
# trained from scratch side by side, one thread each, on one task's store (section 16's spoon
# store: 119 reactive-expert episodes and 150 DAgger rollouts of the default): the `small` preset
# (112 px, 64 image tokens, the default's shape) and `p16-224` (224 px, 196 tokens), both on the
# expert's labels with the auxiliary object-position loss, then both on the same 100 held-out
# layouts as section 16. Every stage skips what is done (training resumes).
#   tools/experiments/spoon_scratch.sh EXP STORE [STVLA]
set -euo pipefail
EXP=${1:?usage: spoon_scratch.sh EXP STORE [STVLA]}
STORE=${2:?usage: spoon_scratch.sh EXP STORE [STVLA]}
B=${3:-stvla}
ROOT=${ROOT:-"$(cd "$(dirname "$0")/../.." && pwd)"}
TASK=${TASK:-spoon}
EPOCHS=${EPOCHS:-3}
mkdir -p "$EXP"
arm() { # preset
  local P=$1 RUN="$EXP/run_$1"
  if [ -f "$RUN/final/model.safetensors" ]; then :
  elif [ -f "$RUN/config.json" ]; then RAYON_NUM_THREADS=1 "$B" train resume "$RUN" --no-progress
  else
    RAYON_NUM_THREADS=1 "$B" train --preset "$ROOT/tools/experiments/presets/$P.json" --data "$STORE" \
      --val-episodes 4 --traces none --targets actions --epochs "$EPOCHS" --batch-size 8 --lr 1e-3 \
      --warmup-steps 100 --schedule cosine --aux-weight 1 --seed 0 --log-every 20 \
      --checkpoint-every 250 --no-progress --out "$RUN"
  fi
  [ -f "$EXP/ck_$P/config.json" ] || "$B" train export "$RUN" --out "$EXP/ck_$P"
  RAYON_NUM_THREADS=1 "$B" eval --policy "$EXP/ck_$P" --traces none --layouts random:200 --tasks "$TASK" \
    --episodes 0..100 --width 320 --height 240 --seed 0 --jobs 1 --video-width 0 --out "$EXP/ev_$P"
}
arm small > "$EXP/arm_small.log" 2>&1 &
arm p16-224 > "$EXP/arm_p16-224.log" 2>&1 &
wait %1 && wait %2
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_small" "$EXP/ev_p16-224"
