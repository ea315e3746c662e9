#!/usr/bin/env bash
# The paper's comparison on the eggplant task, the one the default checkpoint solves
# (EXPERIMENTS.md sections 11 and 12): each arm (traces C/30, no traces) fine-tunes
# checkpoints/default on 116 new expert episodes plus, for section 12, its own on-policy data:
# rollouts of the default with the arm's traces on new layouts, every visited state labelled by
# the reactive expert (DAgger, beta 0.5). Then both arms and the base are evaluated on the same
# 100 held-out eggplant layouts.
#   section 11: ROLLOUTS= TARGETS=state-deltas tools/experiments/traces_eggplant.sh EXP [STVLA]
#   section 12: tools/experiments/traces_eggplant.sh EXP [STVLA]   (TARGETS=state-deltas too)
#   section 14: STATS=data tools/experiments/traces_eggplant.sh EXP [STVLA]
#   section 16: TASK=spoon ARMS=none STATS=data tools/experiments/traces_eggplant.sh EXP [STVLA]
# TASK (default eggplant) runs the same recipe on another task; ARMS (default "none c") the arms.
# Every stage skips what is done, so running it again after an interruption resumes (training
# through `stvla train resume`).
set -euo pipefail
EXP=${1:?usage: traces_eggplant.sh EXP [STVLA]}
B=${2:-stvla}
ROOT=${ROOT:-"$(cd "$(dirname "$0")/../.." && pwd)"}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
ROLLOUTS=${ROLLOUTS-1000..1150}
# The training targets: `actions`, the recorded labels (the expert's actions: DAgger proper), or
# `state-deltas` (stvla train's default, SpatialVLA's): the executed motion, half of it the
# learner's own. Section 12 measured both (run folders /work/runs/t3 and /work/runs/t2).
TARGETS=${TARGETS:-actions}
# The action statistics: `base` (the default's, fitted to state deltas) or `data` (refitted to
# this store's targets; the base's action grids stay). Section 14 measured `data` on the labels.
STATS=${STATS:-base}
TASK=${TASK:-eggplant}
ARMS=${ARMS:-none c}
mkdir -p "$EXP"
STORE="$EXP/store"
# Section 11's expert episodes (random:300, 0..120): reruns skip what is stored.
"$B" -q sim record --expert reactive --layouts random:300 --tasks "$TASK" --episodes 0..60 \
  --seed 11 --width 320 --height 240 --only-successful --out "$STORE"
"$B" -q sim record --expert reactive --layouts random:300 --tasks "$TASK" --episodes 60..120 \
  --perturb-steps 6 --seed 12 --width 320 --height 240 --only-successful --out "$STORE"
arm() {
  local T=$1 S="$EXP/store_$1" RUN="$EXP/run_$1"
  [ -d "$S" ] || { cp -r "$STORE" "$S.tmp" && mv "$S.tmp" "$S"; }
  # On-policy data: the default with this arm's traces, the expert executing half the steps.
  [ -z "$ROLLOUTS" ] || "$B" -q sim record --policy "$ROOT/checkpoints/default" --traces "$T" --beta 0.5 \
    --layouts random:300 --tasks "$TASK" --episodes "$ROLLOUTS" --seed 21 --width 320 \
    --height 240 --out "$S"
  if [ -f "$RUN/final/model.safetensors" ]; then :
  elif [ -d "$RUN/checkpoints" ]; then "$B" train resume "$RUN" --no-progress
  else
    "$B" train --base "$ROOT/checkpoints/default" --mode full --data "$S" --val-episodes 4 \
      --traces "$T" --targets "$TARGETS" --stats "$STATS" --epochs 1 --batch-size 8 --lr 1e-4 --warmup-steps 50 \
      --schedule cosine --seed 0 --checkpoint-every 250 --no-progress --out "$RUN"
  fi
  [ -f "$EXP/ck_$T/config.json" ] || "$B" train export "$RUN" --out "$EXP/ck_$T"
  "$B" eval --policy "$EXP/ck_$T" --traces "$T" --layouts random:200 --tasks "$TASK" \
    --episodes 0..100 --width 320 --height 240 --seed 0 --jobs 1 --video-width 0 \
    --out "$EXP/ev_$T"
}
# The arms side by side, one thread each.
pids=()
for T in $ARMS; do arm "$T" > "$EXP/arm_$T.log" 2>&1 & pids+=($!); done
for p in "${pids[@]}"; do wait "$p"; done
# The base itself on the same episodes, for the paired comparison.
"$B" eval --policy "$ROOT/checkpoints/default" --traces none --layouts random:200 \
  --tasks "$TASK" --episodes 0..100 --width 320 --height 240 --seed 0 --jobs 1 \
  --video-width 0 --out "$EXP/ev_base"
evs=()
for T in $ARMS; do evs+=("$EXP/ev_$T"); done
python3 "$ROOT/tools/experiments/compare.py" "$EXP/ev_base" "${evs[@]}"
