#!/usr/bin/env bash
# The labels' round on all four tasks (EXPERIMENTS.md section 14): full training of
# checkpoints/default for one epoch on the aggregate of a dagger_all.sh run's store (section 13:
# 100 reactive-expert episodes plus 400 beta-0.5 rollouts of the default, every state labelled
# by the expert), on the expert's labels (`--targets actions`) with the statistics refitted to
# them (`--stats data`), the recipe section 14 found best on the eggplant; then SimplerEnv's 96
# canonical episodes (640x480) and 100 held-out layouts per task (random:200, 320x240).
# Usage: tools/experiments/labels_all.sh EXP STORE [STVLA]; TRACES=none by default. Every stage
# skips what is done; training resumes (`stvla train resume EXP/run`).
set -euo pipefail
EXP=${1:?usage: labels_all.sh EXP STORE [STVLA]}
STORE=${2:?usage: labels_all.sh EXP STORE [STVLA]}
B=${3:-stvla}
T=${TRACES:-none}
ROOT=${ROOT:-"$(cd "$(dirname "$0")/../.." && pwd)"}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
mkdir -p "$EXP"
RUN="$EXP/run"
if [ -f "$RUN/final/model.safetensors" ]; then :
elif [ -d "$RUN/checkpoints" ]; then "$B" train resume "$RUN" --no-progress
else
  "$B" train --base "$ROOT/checkpoints/default" --mode full --data "$STORE" --val-episodes 8 \
    --traces "$T" --targets actions --stats data --epochs 1 --batch-size 8 --lr 1e-4 \
    --warmup-steps 50 --schedule cosine --seed 0 --checkpoint-every 250 --no-progress --out "$RUN"
fi
[ -f "$EXP/ck/config.json" ] || "$B" train export "$RUN" --out "$EXP/ck"
"$B" eval --policy "$EXP/ck" --traces "$T" --tasks all --episodes 0..24 --seed 0 --jobs 2 \
  --out "$EXP/ev_canonical"
"$B" eval --policy "$EXP/ck" --traces "$T" --layouts random:200 --tasks all --episodes 0..100 \
  --width 320 --height 240 --seed 0 --jobs 2 --video-width 0 --out "$EXP/ev_heldout"
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_canonical"
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_heldout"
