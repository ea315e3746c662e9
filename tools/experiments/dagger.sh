#!/usr/bin/env bash
# DAgger (Ross, Gordon, Bagnell 2011) rounds in our simulator, issue 23 step 3:
#   0. the expert's data: the reactive expert on random layouts, from perturbed starts;
#   each round r = 1..ROUNDS:
#   1. roll out the current policy (ck_{r-1}) on new random training layouts, each step's action
#      the expert's with probability beta_r = BETA0 * DECAY^(r-1), and store every visited state
#      with the reactive expert's action as its label (`stvla sim record --policy`), aggregated
#      into one store;
#   2. continue training from ck_{r-1} on the whole store (`stvla train --base`, base statistics);
#   3. closed-loop GCS/SR on held-out random layouts (another seed) -> eval_r/eval_info.json,
#      collected into rounds.tsv.
# Usage: tools/experiments/dagger.sh EXP_DIR BASE_CHECKPOINT (default checkpoints/default).
# Each stage is skipped when its output exists, so a stopped run continues where it was (a
# stopped training resumes with `stvla train resume`). Every random choice is seeded.
set -euo pipefail
EXP=${1:?usage: dagger.sh EXP_DIR [BASE_CHECKPOINT]}
BASE=${2:-checkpoints/default}
if [ -z "${STVLA:-}" ]; then
  cargo build --release -p stvla
  STVLA=target/release/stvla
fi
ROUNDS=${ROUNDS:-4}
PER_ROUND=${PER_ROUND:-12}          # episodes per task and round
EXPERT_EPISODES=${EXPERT_EPISODES:-24}
BETA0=${BETA0:-0.5}
DECAY=${DECAY:-0.5}
TRAIN_SEED=${TRAIN_SEED:-100}       # layouts random:TRAIN_SEED for training
HELDOUT_SEED=${HELDOUT_SEED:-200}   # layouts random:HELDOUT_SEED for the per-round eval
EVAL_EPISODES=${EVAL_EPISODES:-0..8}
S=(--width 320 --height 240)
mkdir -p "$EXP"

if [ ! -f "$EXP/store/.expert_done" ]; then
  "$STVLA" sim --layouts "random:$TRAIN_SEED" record --tasks all --episodes "0..$EXPERT_EPISODES" \
    "${S[@]}" --expert reactive --perturb-steps 4 --seed 0 --out "$EXP/store"
  touch "$EXP/store/.expert_done"
fi
ln -sfn "$(realpath "$BASE")" "$EXP/ck_0"
printf 'round\tbeta\tepisodes\tmean_gcs\tmean_sr\n' > "$EXP/rounds.tsv.tmp"
for r in $(seq 1 "$ROUNDS"); do
  prev="$EXP/ck_$((r - 1))"
  beta=$(python3 -c "print($BETA0 * $DECAY ** ($r - 1))")
  lo=$((EXPERT_EPISODES + (r - 1) * PER_ROUND)); hi=$((lo + PER_ROUND))
  if [ ! -f "$EXP/store/.round_${r}_done" ]; then
    "$STVLA" sim --layouts "random:$TRAIN_SEED" record --tasks all --episodes "$lo..$hi" "${S[@]}" \
      --policy "$prev" --beta "$beta" --seed "$r" --out "$EXP/store"
    touch "$EXP/store/.round_${r}_done"
  fi
  if [ ! -f "$EXP/ck_$r/config.json" ]; then
    if [ -d "$EXP/run_$r" ]; then "$STVLA" train resume "$EXP/run_$r" --no-progress
    else "$STVLA" train --base "$prev" --data "$EXP/store" --stats base --val-episodes 6 \
      --traces none --lora-rank 32 --lora-alpha 32 --lr 5e-4 --epochs 1 --batch-size 8 \
      --seed "$r" --log-every 10 --checkpoint-every 200 --no-progress --out "$EXP/run_$r"; fi
    "$STVLA" train export "$EXP/run_$r" --out "$EXP/ck_$r"
  fi
  "$STVLA" eval --policy "$EXP/ck_$r" --layouts "random:$HELDOUT_SEED" --tasks all \
    --episodes "$EVAL_EPISODES" "${S[@]}" --seed 0 --jobs 2 --video-width 0 --out "$EXP/eval_$r"
  python3 - "$EXP/eval_$r/eval_info.json" "$r" "$beta" >> "$EXP/rounds.tsv.tmp" <<'PY'
import json, sys
info = json.load(open(sys.argv[1]))
gcs, sr = info["mean_over_tasks"][:2]
print(f"{sys.argv[2]}\t{sys.argv[3]}\t{len(info['episodes'])}\t{gcs:.4f}\t{sr:.4f}")
PY
done
mv "$EXP/rounds.tsv.tmp" "$EXP/rounds.tsv"
cat "$EXP/rounds.tsv"
