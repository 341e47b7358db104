#!/usr/bin/env bash
# Closed-loop and open-loop figures of the planning runs (docs/RESULTS.md, "The planner learns its loss").
#   bash scripts/evaluate_planning.sh [LABEL ...]    (default: planning-sim planning-sim-labelfree)
# Each LABEL is a run folder runs/cpu/train/LABEL (its best/ by closed-loop selection is evaluated), or
# LABEL=CHECKPOINT for another checkpoint folder (its figures are filed under LABEL).
# Unseen-world frames for the loss gap: indoor:970, forest:970, office:970 (seeds no suite uses).
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS="${RUNS:-runs/cpu}"
DL="${DL:-.venv/bin/dearllava}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
labels=("$@"); [ ${#labels[@]} -gt 0 ] || labels=(planning-sim planning-sim-labelfree)
for w in indoor:970 forest:970 office:970; do
  out="$RUNS/data_unseen/${w/:/_}"
  [ -f "$out/odom_ground_truth.txt" ] || "$DL" collect --world "$w" --frames 100 --image-scale 0.5 --out "$out"
done
refs() {  # the references, point robot and Hunter SE
  for robot in point hunter; do
    suite=paper; [ "$robot" = hunter ] && suite=paper_hunter
    for p in oracle straight lossopt:iterations=40,gamma=0.5; do
      label=${p%%:*}; [ "$p" = "lossopt:iterations=40,gamma=0.5" ] && label=lossopt-g0.5
      [ -f "$RUNS/eval/$suite/$label/results.json" ] || "$DL" eval --planner "$p" --scenario paper --robot "$robot" \
          --workers 2 --out "$RUNS/eval/$suite/$label"
    done
  done
  [ -f "$RUNS/eval/paper/lossopt/results.json" ] || "$DL" eval --planner lossopt:iterations=40 --scenario paper \
      --workers 2 --out "$RUNS/eval/paper/lossopt"
}
learned() {
  local label=${1%%=*} kind=vlm ckpt="$RUNS/train/$1/best"
  [ "$label" = "$1" ] || ckpt=${1#*=}
  case "$label" in iplanner*) kind=iplanner ;; esac
  "$DL" eval --planner "$kind:$ckpt" --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/$label"
  "$DL" eval --planner "$kind:$ckpt" --scenario paper --robot hunter --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper_hunter/$label"
  "$DL" loss-gap --planner "$kind:$ckpt" --data "$RUNS"/data_unseen/* --out "$RUNS/eval/loss_gap/$label.json"
}
[ "${LEARNED_ONLY:-0}" = 1 ] || refs
[ "${REFS_ONLY:-0}" = 1 ] || for l in "${labels[@]}"; do learned "$l"; done
