#!/usr/bin/env bash
# A base that works in our simulator (issue 23, EXPERIMENTS.md section 8), end to end:
#   1. the store: the reactive expert on random layouts (random:100, never the 24 canonical
#      ones), 100 unperturbed episodes per task, then 100 more per task that start after 6
#      random actions; successes only; 320x240 frames with depth and the objects' positions
#      (the training-only auxiliary targets);
#   2. two `small` bases from scratch, no traces, run side by side with one thread each (at this
#      size a second thread slows a run down: BENCHMARKS.md "Base training"): with the auxiliary
#      object-position loss (run_aux) and without it (run_plain);
#   3. each exported and evaluated on SimplerEnv's 24 canonical layouts per task at 640x480 and
#      on 100 held-out random layouts per task (random:200).
# Usage: tools/experiments/base.sh [EXP_DIR] (default exp_base/); STVLA=path/to/stvla (default:
# the release build, built first); EPOCHS (default 4), EPISODES (default 400); PRESET (default
# small; a preset name or a config.json such as tools/experiments/presets/p28-224.json) and RUNS
# (default "aux plain": which of the two bases to train; section 9's p28-224 base is
# `PRESET=tools/experiments/presets/p28-224.json RUNS=aux`, its runs then named run_aux_p28-224).
# Each stage is skipped when its output exists and a stopped training resumes (`stvla train
# resume`), so rerunning continues a run.
set -euo pipefail
EXP=${1:-exp_base}
if [ -z "${STVLA:-}" ]; then
  cargo build --release -p stvla
  STVLA=target/release/stvla
fi
EPOCHS=${EPOCHS:-4}
EPISODES=${EPISODES:-400}     # training episodes per run (of the store's ~800; each holds ~83 samples)
PRESET=${PRESET:-small}
RUNS=${RUNS:-aux plain}
if [ "$PRESET" = small ]; then SUFFIX=""; else SUFFIX="_$(basename "$PRESET" .json)"; fi
mkdir -p "$EXP"

record() { # pass episodes perturb-steps seed
  if [ ! -f "$EXP/store/.$1_done" ]; then
    if [ -f "$EXP/store/index.json" ] && [ "$1" = a ]; then
      echo "$EXP/store holds a partial first pass: remove it and rerun" >&2; exit 1
    fi
    "$STVLA" sim --layouts random:100 record --tasks all --episodes "$2" --width 320 --height 240 \
      --expert reactive --perturb-steps "$3" --only-successful --seed "$4" --out "$EXP/store"
    touch "$EXP/store/.$1_done"
  fi
}
record a 0..100 0 0
record b 100..200 6 1

train() { # run aux-weight
  local run="$EXP/$1"
  if [ -f "$run/final/model.safetensors" ]; then return; fi
  if [ -f "$run/config.json" ]; then
    RAYON_NUM_THREADS=1 "$STVLA" train resume "$run" --no-progress
  else
    RAYON_NUM_THREADS=1 "$STVLA" train --preset "$PRESET" --data "$EXP/store" --episodes "$EPISODES" --val-episodes 16 \
      --traces none --epochs "$EPOCHS" --batch-size 8 --lr 1e-3 --warmup-steps 100 \
      --schedule cosine --aux-weight "$2" --seed 0 --log-every 20 --checkpoint-every 250 \
      --no-progress --out "$run"
  fi
}
for r in $RUNS; do
  w=$([ "$r" = aux ] && echo 1 || echo 0)
  train "run_$r$SUFFIX" "$w" > "$EXP/run_$r$SUFFIX.log" 2>&1 &
done
wait

for r in $RUNS; do
  n="$r$SUFFIX"
  [ -f "$EXP/ck_$n/config.json" ] || "$STVLA" train export "$EXP/run_$n" --out "$EXP/ck_$n"
  "$STVLA" eval --policy "$EXP/ck_$n" --traces none --tasks all --episodes 0..24 --seed 0 \
    --jobs 2 --video-width 0 --out "$EXP/eval_${n}_canonical"
  "$STVLA" eval --policy "$EXP/ck_$n" --traces none --layouts random:200 --tasks all \
    --episodes 0..100 --seed 0 --jobs 2 --video-width 0 --out "$EXP/eval_${n}_random"
done
