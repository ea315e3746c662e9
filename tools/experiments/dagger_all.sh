#!/usr/bin/env bash
# One DAgger round of checkpoints/default on all four tasks with traces (EXPERIMENTS.md section
# 13): 25 new reactive-expert episodes per task, then `stvla train --dagger-rounds 1` (100
# rollouts per task of the default with traces TRACES, the expert executing half the steps,
# every state labelled by the expert; one epoch of full training from the default on the
# aggregate, on `stvla train`'s default state-delta targets: the executed motion, which section
# 12 found best for SR without traces and ruinous with them), then the round's checkpoint on SimplerEnv's 96 canonical episodes (640x480) and on
# 100 held-out layouts per task (random:200, 320x240).
# Usage: tools/experiments/dagger_all.sh EXP [STVLA]; TRACES=c by default. Every stage skips
# what is done; the round resumes (`stvla train resume EXP/dag`).
set -euo pipefail
EXP=${1:?usage: dagger_all.sh EXP [STVLA]}
B=${2:-stvla}
T=${TRACES:-c}
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
mkdir -p "$EXP"
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
# New layouts (random:400: neither the base's random:100, section 11's random:300 nor the
# evaluation's random:200); half plain, half after 6 random actions; reruns skip what is stored.
"$B" -q sim record --expert reactive --layouts random:400 --tasks all --episodes 0..13 \
  --seed 31 --width 320 --height 240 --only-successful --out "$EXP/store"
"$B" -q sim record --expert reactive --layouts random:400 --tasks all --episodes 13..25 \
  --perturb-steps 6 --seed 32 --width 320 --height 240 --only-successful --out "$EXP/store"
if [ -f "$EXP/dag/dagger.json" ]; then
  [ -s "$EXP/dag/rounds.jsonl" ] || "$B" train resume "$EXP/dag" --no-progress
else
  "$B" train --base "$ROOT/checkpoints/default" --mode full --data "$EXP/store" \
    --val-episodes 8 --traces "$T" --stats base --epochs 1 --batch-size 8 --lr 1e-4 \
    --warmup-steps 50 --schedule cosine --seed 0 --checkpoint-every 250 --dagger-rounds 1 \
    --dagger-episodes 100 --dagger-beta 0.5 --dagger-first-episode 1000 \
    --dagger-layouts random:400 --dagger-eval-layouts random:200 --dagger-eval-episodes 0..8 \
    --dagger-image 320x240 --no-progress --out "$EXP/dag"
fi
CK="$EXP/dag/round-01/ck"
"$B" eval --policy "$CK" --traces "$T" --tasks all --episodes 0..24 --seed 0 --jobs 2 \
  --out "$EXP/ev_canonical"
"$B" eval --policy "$CK" --traces "$T" --layouts random:200 --tasks all --episodes 0..100 \
  --width 320 --height 240 --seed 0 --jobs 2 --video-width 0 --out "$EXP/ev_heldout"
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_canonical"
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_heldout"
