#!/usr/bin/env bash
# CPU-scale reproduction of the paper's experiments; docs/REPRODUCE.md explains every step.
#   bash scripts/reproduce_cpu.sh                 # all steps, in order
#   bash scripts/reproduce_cpu.sh train_vlm eval_paper  # some steps (names: see the last lines)
# Outputs go to $RUNS (default runs/cpu). Steps skip work whose outputs exist; training resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS="${RUNS:-runs/cpu}"
DL="${DL:-.venv/bin/dearllava}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"   # one thread per job: 2-core machine, jobs run side by side

# Training set: 13 worlds from 6 families, seeds < 1000 (seeds >= 1000 are the evaluation suites').
TRAIN_WORLDS="indoor:1 indoor:2 indoor:3 forest:1 forest:2 office:1 office:2 campus:1 campus:2 warehouse:1 warehouse:2 maze:1 maze:2"
FRAMES=250          # frames per world -> 1250 image-goal pairs per world
SCALE=0.5           # 320x180 camera (iPlanner's 640x360 intrinsics scaled; same field of view)
# One budget for every planner: 5 epochs x 150 steps x batch 16 = 12,000 training samples.
BUDGET=(--epochs 5 --max-steps 150 --batch-size 16 --max-val-steps 20 --num-workers 0 --seed 0)

# Session 7: 13 more training worlds (seeds 3-6 of the same families), collected the same way
MORE_WORLDS="indoor:4 indoor:5 indoor:6 forest:3 forest:4 office:3 office:4 campus:3 campus:4 warehouse:3 warehouse:4 maze:3 maze:4"

data_dirs() {  # a world FAMILY:SEED is its folder under $RUNS/data; an entry with a slash is a folder under $RUNS
  for w in ${WORLDS:-$TRAIN_WORLDS}; do
    case $w in */*) printf '%s ' "$RUNS/$w" ;; *) printf '%s ' "$RUNS/data/${w/:/_}" ;; esac
  done
}

collect() {
  for w in ${WORLDS:-$TRAIN_WORLDS}; do
    out="$RUNS/data/${w/:/_}"
    [ -f "$out/odom_ground_truth.txt" ] || "$DL" collect --world "$w" --frames "$FRAMES" --image-scale "$SCALE" --out "$out"
  done
  "$DL" data info "$RUNS/data" --json > "$RUNS/data_info.json"
}

train_one() {  # label, extra args...
  local label=$1; shift
  local out="$RUNS/train/$label" resume=()
  [ -f "$out/metrics.csv" ] && [ -d "$out/best" ] && { echo "[train] $label: done"; return; }
  [ -d "$out/last" ] && resume=(--resume)
  "$DL" train "$@" --data $(data_dirs) --out "$out" "${BUDGET[@]}" "${resume[@]}"
}

train_iplanner()  { train_one iplanner --planner iplanner --image-size 144 256 --lr 1e-4; }
train_vlm()       { train_one vlm      --planner vlm --backbone tiny --pooling attention --goal-encoding embedding --modality depth --lr 1e-3; }
train_vlm_mean()  { train_one vlm-mean --planner vlm --backbone tiny --pooling mean      --goal-encoding embedding --modality depth --lr 1e-3; }
train_vlm_rgb()   { train_one vlm-rgb  --planner vlm --backbone tiny --pooling attention --goal-encoding embedding --modality rgb   --lr 1e-3; }

# The agent's backbone `tiny-sim`: the tiny backbone with its vision tower pretrained on simulator
# class/colour labels. It is shipped as package data; this step rebuilds it only when it is missing.
TINY_SIM=src/dearllava/assets/tiny-sim-llava-next
pretrain_tiny() {
  [ -f "$TINY_SIM/vision_pretrain.json" ] || "$DL" model pretrain-tiny --out "$TINY_SIM" --minutes 6
}
# The same tower also taught depth (floor/obstacle and depth-bin labels from the camera geometry of the
# training folders' depth images, laid out on the planner's 1x1 grid), RGB semantics kept: 8 minutes.
TINY_SIM_DEPTH="$RUNS/backbones/tiny-sim-depth"
pretrain_tiny_depth() {
  [ -f "$TINY_SIM_DEPTH/vision_pretrain.json" ] || "$DL" model pretrain-tiny --backbone tiny-sim --out "$TINY_SIM_DEPTH" \
      --minutes 8 --depth-data $(data_dirs)
}
train_vlm_sim()   { train_one vlm-sim  --planner vlm --backbone tiny-sim --pooling attention --goal-encoding embedding --modality depth --lr 1e-3; }

# The planning recipe that learns its loss (docs/vlm-planner.md, "Learning the loss"): on tiny-sim,
# straight-line residual head with the goal skipped to the MLP, Any-Res 1x1 grid and the short prompt
# (2.5x the samples/s), goals half odometry / half free space up to 15 m, the loss weights chosen with
# the lossopt reference (gamma, see LOSS), distillation of the loss's own optimum, best/ by closed-loop
# SPL on the val suite. Time-boxed: it resumes where it stopped (checkpoint every epoch).
LOSS=(${LOSS:---loss-gamma 0.5})
RECIPE=(--goal-source mixed --goal-max-distance 15 "${LOSS[@]}" --select-suite val)
train_planning_sim() {  # label [optimum weight [backbone [extra args...]]]
  local label=${1:-planning-sim} weight=${2:-1} backbone=${3:-tiny-sim}
  shift $(( $# < 3 ? $# : 3 ))
  local out="$RUNS/train/$label" resume=()
  [ -d "$out/last" ] && resume=(--resume)
  "$DL" train --planner vlm --backbone "$backbone" --pooling attention --goal-encoding embedding --modality depth \
      --head-keypoints straight_residual --head-goal-skip --grid 1 1 --prompt short "${RECIPE[@]}" --optimum-weight "$weight" \
      --data $(data_dirs) --out "$out" --epochs "${EPOCHS:-20}" --batch-size 16 --lr 1e-3 --max-val-steps 20 \
      --num-workers 0 --seed 0 --no-progress "$@" "${resume[@]}"
}
# Session 4: the same label-free recipe on the depth-pretrained tower with a cosine learning rate, 10 epochs.
train_planning_depth() {
  EPOCHS=10 train_planning_sim planning-depth-cosine 0 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5
}
train_planning_depth_distill() {  # the same with distillation of the loss's optimum, 8 epochs
  EPOCHS=8 train_planning_sim planning-depth-distill 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5
}
train_planning_depth_distill_w4() {  # session 5: the distillation weighted 4x (the optimum pulls harder), 8 epochs
  EPOCHS=8 train_planning_sim planning-depth-distill-w4 4 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5
}
train_planning_depth_hard() {  # session 5: distillation + worst-plan weighting (the worst quarter's obstacle cost again)
  EPOCHS=8 train_planning_sim planning-depth-hard 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5 \
      --hard-fraction 0.25 --hard-weight 1
}
copy_run() {  # src label -> dst label: a copy of a finished run to resume with more epochs (same targets cache)
  local src="$RUNS/train/$1" dst="$RUNS/train/$2"
  [ -d "$dst" ] || { mkdir -p "$dst" && cp -r "$src/last" "$src/best" "$src/metrics.csv" "$src/optimum_targets.npz" "$dst/"; }
}
train_planning_depth_distill_16() {  # session 5: the distilled run continued to 16 epochs (a second cosine
  # from half the base rate: the schedule spans the 16 epochs, the first 8 of them already done)
  copy_run planning-depth-distill planning-depth-distill-16
  EPOCHS=16 train_planning_sim planning-depth-distill-16 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5
}
train_planning_depth_distill_24() {  # session 5: and on to 24 epochs (the cosine restarts at a quarter of the base rate)
  copy_run planning-depth-distill-16 planning-depth-distill-24
  EPOCHS=24 train_planning_sim planning-depth-distill-24 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5
  # its best/ stayed epoch 10 (= the 16-epoch run's); the last epoch is evaluated as a row of its own
  LEARNED_ONLY=1 bash scripts/evaluate_planning.sh "planning-depth-distill-24-last=$RUNS/train/planning-depth-distill-24/last"
}
train_planning_depth_distill_36() {  # session 6: on to 36 epochs, best/ chosen on the 96-episode val-large suite
  # (the trainer drops the val-suite best score on this switch; the cosine resumes at a third of the base rate)
  copy_run planning-depth-distill-24 planning-depth-distill-36
  EPOCHS=36 train_planning_sim planning-depth-distill-36 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5 \
      --select-suite val-large
}
collect_more() { WORLDS="$TRAIN_WORLDS $MORE_WORLDS" collect; }
fine_tune_planning() {  # label init epochs lr [extra args...]: the recipe on $WORLDS from INIT's weights (--init-from: a fresh AdamW
  # and a cosine from LR down to 1e-5), best/ on val-large; a rerun resumes the run instead
  local label=$1 from=$2 epochs=$3 lr=$4 init=()
  shift 4
  # the shipped adapters' tower is the package's tiny-sim-depth: a machine without the session-4 folder links it
  [ -e "$TINY_SIM_DEPTH" ] || { mkdir -p "$(dirname "$TINY_SIM_DEPTH")" \
      && ln -sfn "$PWD/src/dearllava/assets/tiny-sim-depth-llava-next" "$TINY_SIM_DEPTH"; }  # -n: two steps at once
  # must not make a second link inside the tower (session 26 did)
  [ -d "$RUNS/train/$label/last" ] || init=(--init-from "$from")
  EPOCHS=$epochs train_planning_sim "$label" 1 "$TINY_SIM_DEPTH" \
      --lr-schedule cosine --lr "$lr" --min-lr 1e-5 --select-suite val-large "${init[@]}" "$@"
}
train_planning_more() {  # session 7: on all 26 worlds (twice the data), starting from the shipped 36-epoch
  # adapter's weights (a fresh AdamW and cosine from 3e-4), 10 epochs, best/ on val-large
  WORLDS="$TRAIN_WORLDS $MORE_WORLDS" fine_tune_planning planning-more "$RUNS/train/planning-depth-distill-36/best" 10 3e-4
}
train_planning_more_lr1e4() {  # session 7, measured after the pair shipped: the same from a 3x lower starting rate
  # (1e-4; is the early dip of planning-more's first epochs the rate?): measured on its first 2 epochs, then stopped
  local out="$RUNS/train/planning-more-lr1e-4"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-more/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$TRAIN_WORLDS $MORE_WORLDS" fine_tune_planning planning-more-lr1e-4 "$RUNS/train/planning-depth-distill-36/best" 10 1e-4
}
# Session 8: 18 more training worlds (44 in all), indoor and forest weighted (the paper suite's scenarios)
EXTRA_WORLDS="indoor:7 indoor:8 indoor:9 indoor:10 indoor:11 indoor:12 forest:5 forest:6 forest:7 forest:8 office:5 office:6 campus:5 campus:6 warehouse:5 warehouse:6 maze:5 maze:6"
collect_extra() { WORLDS="$TRAIN_WORLDS $MORE_WORLDS $EXTRA_WORLDS" collect; }
train_planning_extra() {  # session 8: on all 44 worlds from the shipped planning-more adapter's weights (a fresh
  # AdamW and cosine from 3e-4), 6 epochs (as many steps as planning-more's 10), best/ on val-large
  WORLDS="$TRAIN_WORLDS $MORE_WORLDS $EXTRA_WORLDS" fine_tune_planning planning-extra "$RUNS/train/planning-more/best" 6 3e-4
}
# Session 9: 40 more training worlds (84 in all), indoor and forest weighted again (the paper suite's two
# families; indoor is its weakest): indoor 13-32, forest 9-20, two more of each other family
WIDE_WORLDS="$(for i in $(seq 13 32); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 9 20); do printf 'forest:%s ' "$i"; done)office:7 office:8 campus:7 campus:8 warehouse:7 warehouse:8 maze:7 maze:8"
ALL_84="$TRAIN_WORLDS $MORE_WORLDS $EXTRA_WORLDS $WIDE_WORLDS"
collect_wide() { WORLDS="$ALL_84" collect; }
train_planning_wide() {  # session 9: on all 84 worlds from the shipped planning-extra adapter's weights (a fresh
  # AdamW and cosine from 3e-4), 3 epochs (about as many steps as planning-extra's 6), best/ on val-large
  WORLDS="$ALL_84" fine_tune_planning planning-wide "${PLANNING_INIT:-$RUNS/train/planning-extra/best}" 3 3e-4
}
# Session 9, after planning-wide lost realworld drives in office and campus worlds: 20 more of those (104 in all)
BALANCE_WORLDS="$(for i in $(seq 9 18); do printf 'office:%s campus:%s ' "$i" "$i"; done)"
collect_balanced() { WORLDS="$ALL_84 $BALANCE_WORLDS" collect; }
train_planning_balanced() {  # one epoch on all 104 worlds from planning-wide/best, cosine from 1e-4, best/ on val-large
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-balanced "$RUNS/train/planning-wide/best" 1 1e-4
}
train_planning_balanced_long() {  # session 10: the balanced 104-world mix trained longer from the shipped adapter:
  # 3 epochs (a fresh AdamW and cosine from 3e-4), every epoch kept (--keep-epochs), best/ on val-large
  local out="$RUNS/train/planning-balanced-long"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-balanced/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-balanced-long \
      "${PLANNING_INIT:-$RUNS/train/planning-extra/best}" 3 3e-4 --keep-epochs
}
train_planning_balanced_long_2() {  # session 10, after planning-balanced-long missed realworld by one trial: one more
  # epoch on the same 104 worlds from its best/ (epoch 3), a cosine from 1e-4, best/ on val-large
  local out="$RUNS/train/planning-balanced-long-2"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-balanced/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-balanced-long-2 \
      "$RUNS/train/planning-balanced-long/best" 1 1e-4
}
train_planning_lora_all() {  # session 11: the shipped adapter grown: LoRA on every projection of the language model
  # (q,k,v,o,gate,up,down; the new LoRA matrices start at B = 0, so the start drives exactly as the shipped
  # adapter), 2 epochs on the 104 worlds, a fresh AdamW and cosine from 3e-4, every epoch kept, best/ on val-large
  local out="$RUNS/train/planning-lora-all"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-balanced/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-lora-all \
      "$RUNS/train/planning-balanced-long-2/best" 2 3e-4 --keep-epochs --lora-targets q,k,v,o,gate,up,down
}
train_planning_lora_all_2() {  # session 11: one more epoch from planning-lora-all/best at 1e-4 (as planning-balanced-long-2
  # followed planning-balanced-long)
  local out="$RUNS/train/planning-lora-all-2"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-balanced/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-lora-all-2 \
      "$RUNS/train/planning-lora-all/best" 1 1e-4 --lora-targets q,k,v,o,gate,up,down
}
train_planning_tower() {  # session 14: the shipped adapter given its own LoRA inside the vision tower (layer 0's
  # q,k,v,out,fc1,fc2; they start at zero, so the start drives as the shipped adapter), 2 epochs on the 104 worlds, a
  # fresh AdamW and cosine from 3e-4, every epoch kept, best/ on val-large: planning_lora_all's recipe, the tower instead
  local out="$RUNS/train/planning-tower"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-balanced/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS" fine_tune_planning planning-tower \
      "${PLANNING_INIT:-$SHIPPED_PLANNING}" 2 3e-4 --keep-epochs --vision-lora-targets q,k,v,out,fc1,fc2
}
check_planning_tower() {  # session 14: planning-tower's best/ (by val-large) on the independent val-check suite,
  # paper (point robot, Hunter SE) and the loss gap
  local vc="$RUNS/eval/val-check"
  [ -f "$vc/planning-tower/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/planning-tower/best" \
      --scenario val-check --batch-episodes 8 --image-scale 0.5 --out "$vc/planning-tower"
  [ -f "$RUNS/eval/loss_gap/planning-tower.json" ] || LEARNED_ONLY=1 bash scripts/evaluate_planning.sh planning-tower
  [ -f "$RUNS/eval/paper/planning-tower-refine/results.json" ] || "$DL" eval --planner \
      "refine:vlm:$RUNS/train/planning-tower/best" --scenario paper --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper/planning-tower-refine"
  local root="$RUNS/checkpoints-tower"  # the agent with it and the shipped grounding adapter
  [ -d "$root/grounding" ] || { mkdir -p "$root" && cp -r "$RUNS/train/planning-tower/best" "$root/planning" \
      && cp -r "$SESSION8_GROUNDING" "$root/grounding"; }
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-tower/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$root" \
        --out "$RUNS/eval/$suite-tower"
  done
}
# Session 15: the loss gap is mostly far goals in offices (office:970 holds 73% of it), and offices are 18 of the
# 104 training worlds: 15 more offices (19-33; grounding's place set uses offices 34-45 for views, not for planning)
OFFICE_MORE_WORLDS="$(for i in $(seq 19 33); do printf 'office:%s ' "$i"; done)"
collect_office_more() { WORLDS="$ALL_84 $BALANCE_WORLDS $OFFICE_MORE_WORLDS" collect; }
train_planning_office() {  # session 15: the shipped adapter (planning-tower) 2 more epochs on the 119 worlds, a fresh
  # AdamW and cosine from 3e-4, every epoch kept, best/ on val-large. Session 15 stopped it after its first epoch
  # (time: best/ = epochs/epoch_001), and check_planning_office measured that epoch
  WORLDS="$ALL_84 $BALANCE_WORLDS $OFFICE_MORE_WORLDS" fine_tune_planning planning-office \
      "${PLANNING_INIT:-$SHIPPED_PLANNING}" 2 3e-4 --keep-epochs --vision-lora-targets q,k,v,out,fc1,fc2
}
check_planning_s15() {  # label: a session-15 run's best/ (by val-large) on val-check, the loss gap with its breakdown,
  # paper refined as the agent drives it, and the agent on both suites with the shipped grounding adapter
  local label=$1 vc="$RUNS/eval/val-check" r="$RUNS/train/$1/best" root="$RUNS/checkpoints-$1"
  [ -f "$vc/$label/results.json" ] || "$DL" eval --planner "vlm:$r" \
      --scenario val-check --batch-episodes 8 --image-scale 0.5 --out "$vc/$label"
  [ -f "$RUNS/eval/loss_gap/$label.json" ] || LEARNED_ONLY=1 bash scripts/evaluate_planning.sh "$label"
  [ -f "$RUNS/eval/paper/$label-refine/results.json" ] || "$DL" eval --planner "refine:vlm:$r" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/$label-refine"
  [ -d "$root/grounding" ] || { mkdir -p "$root" && cp -r "$r" "$root/planning" && cp -r "$SESSION8_GROUNDING" "$root/grounding"; }
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-$label/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$root" \
        --out "$RUNS/eval/$suite-$label"
  done
}
check_planning_office() {  # session 15 ran its val-check and loss gap only (the paper rows come with the loss gap):
  # its validation had failed the rule, so the refined paper run and the agent suites were not needed
  check_planning_s15 planning-office
}
# Session 15, a second run beside planning-office: data had paid where epochs flattened (sessions 7-10), so 100 worlds
# no run has trained on (half of them offices, the loss gap's family, then indoor, the paper suite's weakest), one epoch
FRESH_WORLDS="$(for i in $(seq 46 95); do printf 'office:%s ' "$i"; done)$(for i in $(seq 33 57); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 21 30); do printf 'forest:%s ' "$i"; done)$(for i in $(seq 19 25); do printf 'campus:%s ' "$i"; done)$(for i in $(seq 9 13); do printf 'warehouse:%s ' "$i"; done)$(for i in $(seq 9 11); do printf 'maze:%s ' "$i"; done)"
collect_fresh() { WORLDS="$FRESH_WORLDS" collect; }
train_planning_fresh() {  # session 15: the shipped adapter one epoch on the 100 fresh worlds, cosine from 3e-4, best/ on val-large
  WORLDS="$FRESH_WORLDS" fine_tune_planning planning-fresh "${PLANNING_INIT:-$SHIPPED_PLANNING}" 1 3e-4 --keep-epochs \
      --vision-lora-targets q,k,v,out,fc1,fc2
}
check_planning_fresh() {  # session 15 stopped it after the loss gap: its validation had failed the rule, so the
  # refined paper run and the agent suites were not needed
  check_planning_s15 planning-fresh
  local lg="$RUNS/eval/loss_gap_s15"  # and its plans mirrored, open loop
  [ -f "$lg/fresh_mirror.json" ] || "$DL" loss-gap --planner "mirror:vlm:$RUNS/train/planning-fresh/best" \
      --data "$RUNS"/data_unseen/* --out "$lg/fresh_mirror.json"
}
# Session 16: every planning world so far mixed (the 119 of planning-office and the 100 fresh ones, 246,375 training
# pairs), one epoch from the shipped adapter, cosine from 3e-4, best/ on val-large. A missing optimum-targets cache is
# recomputed (about 25 minutes); session 16 joined the two runs' caches (the same items in the same order)
ALL_219="$ALL_84 $BALANCE_WORLDS $OFFICE_MORE_WORLDS $FRESH_WORLDS"
collect_all() { WORLDS="$ALL_219" collect; }
train_planning_all() {
  WORLDS="$ALL_219" fine_tune_planning planning-all "${PLANNING_INIT:-$SHIPPED_PLANNING}" 1 3e-4 --keep-epochs \
      --vision-lora-targets q,k,v,out,fc1,fc2
}
# Session 17: the one-world fit check, scored every 500 steps, falls below 1.5x the optimum after about 3,000 steps
# (35 passes over one world), so a second pass over all 219 worlds (the cosine resumes at half its 3e-4); the whole
# pass ran, in 72 minutes (its 85-minute box was ignored, see train_planning_all_3m, and not reached)
train_planning_all_2() {
  copy_run planning-all planning-all-2
  WORLDS="$ALL_219" EPOCHS=2 train_planning_sim planning-all-2 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --lr 3e-4 \
      --min-lr 1e-5 --select-suite val-large --keep-epochs --vision-lora-targets q,k,v,out,fc1,fc2
}
check_planning_last() {  # label mirrored-gap.json: a run's last weights (best/ may stay an earlier epoch): val-check,
  # paper, Hunter SE paper, the loss gap plain and mirrored; the refined paper run and the agent suites only where pooled
  # validation beats the shipped 0.530
  local label=$1 mirrored=$2 ck="$RUNS/train/$1/last" vc="$RUNS/eval/val-check/$1"
  [ -f "$vc/results.json" ] || "$DL" eval --planner "vlm:$ck" --scenario val-check --batch-episodes 8 \
      --image-scale 0.5 --out "$vc"
  [ -f "$RUNS/eval/loss_gap/$label.json" ] || LEARNED_ONLY=1 bash scripts/evaluate_planning.sh "$label=$ck"
  [ -f "$mirrored" ] || "$DL" loss-gap --planner "mirror:vlm:$ck" --data "$RUNS"/data_unseen/* --out "$mirrored"
}
check_planning_all_2() { check_planning_last planning-all-2 "$RUNS/eval/loss_gap_s17/all2_mirror.json"; }
# Session 18: a third pass, now with mirror augmentation (--mirror-augment 0.5: half the samples shown flipped
# left-right with the goal mirrored, the plan mirrored back before the loss; twice the views a pass shows), from
# planning-all-2's last weights (a fresh AdamW; the cosine from half its 3e-4; seed 0 keeps the goals, the split and the
# targets cache, so the data order is the first pass's), one whole pass (15,399 steps, 106 minutes beside 2-4 other
# jobs). It and planning-all-2 were launched with --max-minutes 85, which a planner ignored until session 18; the box
# is left out here so that a rerun trains what the figures were measured on.
mirrored_pass() {  # label from: one more pass of the 219 worlds from FROM's last weights (its targets cache), mirror 0.5
  local out="$RUNS/train/$1"
  [ -f "$out/optimum_targets.npz" ] || { mkdir -p "$out" && cp "$RUNS/train/$2/optimum_targets.npz" "$out/"; }
  WORLDS="$ALL_219" fine_tune_planning "$1" "$RUNS/train/$2/last" 1 1.5e-4 --keep-epochs \
      --vision-lora-targets q,k,v,out,fc1,fc2 --mirror-augment 0.5
}
train_planning_all_3m() { mirrored_pass planning-all-3m planning-all-2; }
check_planning_all_3m() { check_planning_last planning-all-3m "$RUNS/eval/loss_gap_s18/all3m_mirror.json"; }
# Session 19: a fourth pass, the third's recipe again (mirror 0.5, a fresh AdamW and cosine from 1.5e-4 to 1e-5, one
# whole pass, seed 0 so the data order is the same) from planning-all-3m's last weights: what one more pass buys
train_planning_all_4m() { mirrored_pass planning-all-4m planning-all-3m; }
check_planning_all_4m() { check_planning_last planning-all-4m "$RUNS/eval/loss_gap_s19/all4m_mirror.json"; }
# Session 20: a fifth pass, the same recipe again from planning-all-4m's last weights
train_planning_all_5m() { mirrored_pass planning-all-5m planning-all-4m; }
check_planning_all_5m() { check_planning_last planning-all-5m "$RUNS/eval/loss_gap_s20/all5m_mirror.json"; }
# Session 22: the passes are fine-tunes one from another, each ending at a low rate; their uniform weight mean
# (dearllava model average), chosen by the loss gap on the selection frames (data_select, worlds 971, as agree_m was),
# then measured on the unseen frames and the validation suites
planning_soup() {  # label checkpoint...
  local label=$1 out="$RUNS/train/planning-soup-$1"; shift
  [ -d "$out" ] || "$DL" model average "$@" --out "$out"
}
planning_soups_select() {
  local t="$RUNS/train" lg="$RUNS/eval/loss_gap_s22" label
  planning_soup 4m-5m "$t/planning-all-4m/last" "$t/planning-all-5m/last"
  planning_soup 3m-5m "$t/planning-all-3m/last" "$t/planning-all-4m/last" "$t/planning-all-5m/last"
  planning_soup 2-5m "$t/planning-all-2/last" "$t/planning-all-3m/last" "$t/planning-all-4m/last" "$t/planning-all-5m/last"
  mkdir -p "$lg"
  [ -f "$lg/select_5m.json" ] || "$DL" loss-gap --planner "vlm:$t/planning-all-5m/last" --data "$RUNS"/data_select/* \
      --out "$lg/select_5m.json"
  for label in 4m-5m 3m-5m 2-5m; do
    [ -f "$lg/select_soup-$label.json" ] || "$DL" loss-gap --planner "vlm:$t/planning-soup-$label" \
        --data "$RUNS"/data_select/* --out "$lg/select_soup-$label.json"
  done
}
# Session 22: five passes over the 219 worlds had flattened (the validation loss rose in the fifth), and new worlds had
# paid where passes flattened (sessions 7-10, 15): 100 worlds no run has trained on, the loss gap's family and the paper
# suite's two (office 96-135, indoor 58-87, forest 31-60), one pass from planning-all-5m's last weights, the mirrored
# passes' recipe (a fresh AdamW, cosine from 1.5e-4 to 1e-5, mirror 0.5)
NEW_WORLDS="$(for i in $(seq 96 135); do printf 'office:%s ' "$i"; done)$(for i in $(seq 58 87); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 31 60); do printf 'forest:%s ' "$i"; done)"
collect_new() { WORLDS="$NEW_WORLDS" collect; }
new_worlds_pass() {  # label worlds from: one pass on WORLDS from planning-FROM's last weights, the mirrored passes' recipe
  WORLDS="$2" fine_tune_planning "$1" "$RUNS/train/planning-$3/last" 1 1.5e-4 --keep-epochs \
      --vision-lora-targets q,k,v,out,fc1,fc2 --mirror-augment 0.5
}
train_planning_new() { new_worlds_pass planning-new "$NEW_WORLDS" all-5m; }
check_planning_new() { check_planning_last planning-new "$RUNS/eval/loss_gap_s22/new_mirror.json"; }
# Session 23: the new worlds moved pooled validation from 0.531 to 0.568 where a sixth pass over the old ones would not;
# so 100 more worlds no run has trained on (the same families and shares: office 136-175, indoor 88-117, forest 61-90),
# one pass from planning-new's last weights with its recipe
NEW_WORLDS2="$(for i in $(seq 136 175); do printf 'office:%s ' "$i"; done)$(for i in $(seq 88 117); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 61 90); do printf 'forest:%s ' "$i"; done)"
collect_new2() { WORLDS="$NEW_WORLDS2" collect; }
train_planning_new2() { new_worlds_pass planning-new2 "$NEW_WORLDS2" new; }
check_planning_new2() { mkdir -p "$RUNS/eval/loss_gap_s23" && check_planning_last planning-new2 "$RUNS/eval/loss_gap_s23/new2_mirror.json"; }
planning_soup_5m_new() {  # session 23: the mean of planning-new and the weights it started from, on the selection frames
  local lg="$RUNS/eval/loss_gap_s23" label
  planning_soup 5m-new "$RUNS/train/planning-all-5m/last" "$RUNS/train/planning-new/last"
  mkdir -p "$lg"
  [ -f "$lg/select_planning-new.json" ] || "$DL" loss-gap --planner "vlm:$RUNS/train/planning-new/last" \
      --data "$RUNS"/data_select/* --out "$lg/select_planning-new.json"
  [ -f "$lg/select_planning-soup-5m-new.json" ] || "$DL" loss-gap --planner "vlm:$RUNS/train/planning-soup-5m-new" \
      --data "$RUNS"/data_select/* --out "$lg/select_planning-soup-5m-new.json"
}
# and 50 more (office 176-195, indoor 118-132, forest 91-105: half the dose, what the session's time left allowed), one
# pass from planning-new2's last weights
NEW_WORLDS3="$(for i in $(seq 176 195); do printf 'office:%s ' "$i"; done)$(for i in $(seq 118 132); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 91 105); do printf 'forest:%s ' "$i"; done)"
collect_new3() { WORLDS="$NEW_WORLDS3" collect; }
train_planning_new3() { new_worlds_pass planning-new3 "$NEW_WORLDS3" new2; }
check_planning_new3() { mkdir -p "$RUNS/eval/loss_gap_s23" && check_planning_last planning-new3 "$RUNS/eval/loss_gap_s23/new3_mirror.json"; }
# Session 24: 100 more (office 196-235, indoor 133-162, forest 106-135: new2's families and shares), one pass from
# planning-new3's last weights with the same recipe
NEW_WORLDS4="$(for i in $(seq 196 235); do printf 'office:%s ' "$i"; done)$(for i in $(seq 133 162); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 106 135); do printf 'forest:%s ' "$i"; done)"
collect_new4() { WORLDS="$NEW_WORLDS4" collect; }
train_planning_new4() { new_worlds_pass planning-new4 "$NEW_WORLDS4" new3; }
check_planning_new4() { mkdir -p "$RUNS/eval/loss_gap_s24" && check_planning_last planning-new4 "$RUNS/eval/loss_gap_s24/new4_mirror.json"; }
# and 50 more (office 236-255, indoor 163-177, forest 136-150), one pass from planning-new4's last weights
NEW_WORLDS5="$(for i in $(seq 236 255); do printf 'office:%s ' "$i"; done)$(for i in $(seq 163 177); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 136 150); do printf 'forest:%s ' "$i"; done)"
collect_new5() { WORLDS="$NEW_WORLDS5" collect; }
planning_soup_new234() {  # session 24: the mean of new2, new3 and new4 on the selection frames, beside each
  # pass alone (new5 too where it has run; the frames collected again on this machine)
  local t="$RUNS/train" lg="$RUNS/eval/loss_gap_s24" w label
  for w in indoor:971 forest:971 office:971; do
    [ -f "$RUNS/data_select/${w/:/_}/odom_ground_truth.txt" ] || "$DL" collect --world "$w" --frames 100 \
        --image-scale 0.5 --out "$RUNS/data_select/${w/:/_}"
  done
  local n2="$t/planning-new2/last"
  if grep -q '"tiny-sim-depth"' "$n2/config.json"; then  # a copy of the candidate folder, which names the packaged
    # tower; the passes after it name it by its path under $RUNS/backbones (the same tower): name it so
    n2="$t/planning-new2-tower-path"
    [ -d "$n2" ] || { cp -r "$t/planning-new2/last" "$n2" && sed -i "s#\"tiny-sim-depth\"#\"$TINY_SIM_DEPTH\"#g" "$n2/config.json"; }
  fi
  planning_soup new234 "$n2" "$t/planning-new3/last" "$t/planning-new4/last"
  mkdir -p "$lg"
  for label in new2 new3 new4 new5; do
    [ -d "$t/planning-$label/last" ] || continue
    [ -f "$lg/select_planning-$label.json" ] || "$DL" loss-gap --planner "vlm:$t/planning-$label/last" \
        --data "$RUNS"/data_select/* --out "$lg/select_planning-$label.json"
  done
  [ -f "$lg/select_planning-soup-new234.json" ] || "$DL" loss-gap --planner "vlm:$t/planning-soup-new234" \
      --data "$RUNS"/data_select/* --out "$lg/select_planning-soup-new234.json"
}
# Session 24 re-collected the loss gap's frames on a bare machine: forest:970's frames came out other than the archived
# ones (office and indoor identical), so the adapter shipped until then and planning-new2 were measured again on them
TOWER_PLANNING=docs/results/checkpoints/planning-tower  # the shipped planning adapter of sessions 14-23
loss_gap_frames24() {
  local lg="$RUNS/eval/loss_gap" s24="$RUNS/eval/loss_gap_s24"
  mkdir -p "$s24"
  [ -f "$lg/planning-tower-frames24.json" ] || "$DL" loss-gap --planner "vlm:$TOWER_PLANNING" \
      --data "$RUNS"/data_unseen/* --out "$lg/planning-tower-frames24.json"
  [ -f "$lg/planning-new2-frames24.json" ] || "$DL" loss-gap --planner "vlm:$RUNS/train/planning-new2/last" \
      --data "$RUNS"/data_unseen/* --out "$lg/planning-new2-frames24.json"
  [ -f "$s24/tower_mirror_frames24.json" ] || "$DL" loss-gap --planner "mirror:vlm:$TOWER_PLANNING" \
      --data "$RUNS"/data_unseen/* --out "$s24/tower_mirror_frames24.json"
  [ -f "$s24/new2_mirror_frames24.json" ] || "$DL" loss-gap --planner "mirror:vlm:$RUNS/train/planning-new2/last" \
      --data "$RUNS"/data_unseen/* --out "$s24/new2_mirror_frames24.json"
}
train_planning_new5() { new_worlds_pass planning-new5 "$NEW_WORLDS5" new4; }
check_planning_new5() { mkdir -p "$RUNS/eval/loss_gap_s24" && check_planning_last planning-new5 "$RUNS/eval/loss_gap_s24/new5_mirror.json"; }
hunter_refine_new5() {  # session 24: the shipped adapter's refined plans on the Hunter SE, as planning-tower's were
  [ -f "$RUNS/eval/paper_hunter/planning-new5-refine/results.json" ] || "$DL" eval --planner \
      "refine:vlm:$RUNS/train/planning-new5/last" --scenario paper --robot hunter --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper_hunter/planning-new5-refine"
}
ship_planning_new5() {  # session 24: planning-new5 passed the session-21 rule (pooled validation 0.579; refined paper
  # 0.838 with 0.6% collisions; the agent suites tied): its best/ (= last/, one epoch) becomes the shipped adapter, the
  # tower named as the grounding adapter names it, and its agent runs become the shipped realworld runs (session 24 then
  # wrote the previous adapter's and the rule's figures into its selection.json by hand)
  local dst=src/dearllava/assets/checkpoints/planning suite
  rm -rf "$dst" && cp -r "$RUNS/train/planning-new5/best" "$dst"
  sed -i 's#"[^"]*/backbones/tiny-sim-depth"#"tiny-sim-depth"#g' "$dst/config.json" "$dst/adapter/adapter_config.json"
  for suite in realworld realworld-check; do
    mkdir -p "$RUNS/eval/$suite" && cp "$RUNS/eval/$suite-new5/$suite".* "$RUNS/eval/$suite/"  # (other runs sit beside)
  done
}
# Session 25: on-policy frames (the data side of DAgger, beyond the paper). The passes so far trained on frames along
# collision-free routes; in closed loop the network reaches other states (near an obstacle after a bad plan, facing a
# wall). So the shipped adapter (planning-new5) drove its own 4-15 m episodes (fear stops off, point robot) in 80 worlds
# it had trained on (office 176-207, indoor 118-141, forest 91-114: the passes' family shares), and the
# frames of its re-planning points (every third, about 0.6 m apart; one drive per episode) became 80 folders of 250
# frames; one pass over them and the collected folders of 30 of those worlds, from planning-new5's last weights with
# the passes' recipe
ONPOLICY_WORLDS="$(for i in $(seq 176 207); do printf 'office:%s ' "$i"; done)$(for i in $(seq 118 141); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 91 114); do printf 'forest:%s ' "$i"; done)"
ONPOLICY_REGULAR="$(for i in $(seq 176 187); do printf 'office:%s ' "$i"; done)$(for i in $(seq 118 126); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 91 99); do printf 'forest:%s ' "$i"; done)"
shipped_as_new5() {  # a machine without session 24's runs: planning-new5's last weights are the adapter shipped in
  # sessions 24-26 (its best/ = last/, one epoch; the tower named tiny-sim-depth, the package's, which $TINY_SIM_DEPTH
  # links to). Session 26 ran so. Since session 27 the package holds another, so it is taken from the commit that named
  # its tower so (dbad9a6)
  local dst="$RUNS/train/planning-new5/last"
  [ -d "$dst" ] || { mkdir -p "$dst" && git archive dbad9a6 src/dearllava/assets/checkpoints/planning \
      | tar -x --strip-components=5 -C "$dst"; }
}
collect_onpolicy_regular() { WORLDS="$ONPOLICY_WORLDS" collect; }  # the 80 worlds' collected folders (new3's and new4's)
onpolicy_folders() {  # folder checkpoint worlds...: each world's on-policy frames of that planner under $RUNS/FOLDER
  local dir=$1 ck=$2 w out
  shift 2
  for w in "$@"; do
    out="$RUNS/$dir/${w/:/_}"
    [ -f "$out/odom_ground_truth.txt" ] || "$DL" collect --world "$w" --frames "$FRAMES" --image-scale "$SCALE" \
        --planner "vlm:$ck" --out "$out"
  done
}
collect_onpolicy() { shipped_as_new5 && onpolicy_folders data_onpolicy "$RUNS/train/planning-new5/last" $ONPOLICY_WORLDS; }
train_planning_onpolicy() {
  shipped_as_new5
  new_worlds_pass planning-onpolicy "$(for w in $ONPOLICY_WORLDS; do printf 'data_onpolicy/%s ' "${w/:/_}"; done)$ONPOLICY_REGULAR" new5
}
train_planning_onpolicy_control() {  # the control: the same pass from planning-new5 on the collected folders of the 80
  # worlds alone (no on-policy frames; 90,000 pairs against 123,750)
  shipped_as_new5
  new_worlds_pass planning-onpolicy-control "$(for w in $ONPOLICY_WORLDS; do printf '%s ' "$w"; done)" new5
}
check_planning_onpolicy_control() {  # as the candidate's: val-check, paper, Hunter SE paper, the loss gap plain and
  # mirrored
  mkdir -p "$RUNS/eval/loss_gap_s26" && check_planning_last planning-onpolicy-control "$RUNS/eval/loss_gap_s26/control_mirror.json"
}
check_planning_onpolicy() { mkdir -p "$RUNS/eval/loss_gap_s25" && check_planning_last planning-onpolicy "$RUNS/eval/loss_gap_s25/onpolicy_mirror.json"; }
agent_planning_onpolicy() { agent_planning_candidate onpolicy; }
hunter_refine_onpolicy() {  # session 26: its refined plans on the Hunter SE, as hunter_refine_new5
  [ -f "$RUNS/eval/paper_hunter/planning-onpolicy-refine/results.json" ] || "$DL" eval --planner \
      "refine:vlm:$RUNS/train/planning-onpolicy/last" --scenario paper --robot hunter --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper_hunter/planning-onpolicy-refine"
}
# Session 26: a second round, from planning-onpolicy: its own drives in 40 other worlds of planning-new4's (office 208-223,
# indoor 142-153, forest 115-126; the same shares), one pass over them and the collected folders of 15 of those worlds
ONPOLICY2_WORLDS="$(for i in $(seq 208 223); do printf 'office:%s ' "$i"; done)$(for i in $(seq 142 153); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 115 126); do printf 'forest:%s ' "$i"; done)"
ONPOLICY2_REGULAR="$(for i in $(seq 208 213); do printf 'office:%s ' "$i"; done)$(for i in $(seq 142 146); do printf 'indoor:%s ' "$i"; done)$(for i in $(seq 115 118); do printf 'forest:%s ' "$i"; done)"
collect_onpolicy2() {
  WORLDS="$ONPOLICY2_REGULAR" collect
  onpolicy_folders data_onpolicy2 "$RUNS/train/planning-onpolicy/last" $ONPOLICY2_WORLDS
}
train_planning_onpolicy2() {
  new_worlds_pass planning-onpolicy2 "$(for w in $ONPOLICY2_WORLDS; do printf 'data_onpolicy2/%s ' "${w/:/_}"; done)$ONPOLICY2_REGULAR" onpolicy
}
check_planning_onpolicy2() { check_planning_last planning-onpolicy2 "$RUNS/eval/loss_gap_s26/onpolicy2_mirror.json"; }
agent_planning_onpolicy2() { agent_planning_candidate onpolicy2; }
# Session 27: the uniform weight mean of two siblings, planning-onpolicy and its control (each one pass from new5's last
# weights, on different frames), judged by the session-26 rule like any next candidate
planning_mean() {  # label checkpoint...: their uniform weight mean as planning-LABEL's last weights
  local out="$RUNS/train/planning-$1"; shift
  [ -d "$out/last" ] || { mkdir -p "$out" && "$DL" model average "$@" --out "$out/last"; }
}
check_planning_mean() {  # label: val-large (the passes had it from training) beside check_planning_last's rows
  local vl="$RUNS/eval/val-large/planning-$1"
  [ -f "$vl/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/planning-$1/last" --scenario val-large \
      --batch-episodes 8 --image-scale 0.5 --out "$vl"
  mkdir -p "$RUNS/eval/loss_gap_s27" && check_planning_last "planning-$1" "$RUNS/eval/loss_gap_s27/${1//-/_}_mirror.json"
}
train_planning_soup_oc() {
  planning_mean soup-oc "$RUNS/train/planning-onpolicy/last" "$RUNS/train/planning-onpolicy-control/last"
}
check_planning_soup_oc() { check_planning_mean soup-oc; }
agent_planning_soup_oc() { agent_planning_candidate soup-oc; }
ship_planning_soup_oc() {  # session 27: planning-soup-oc passed the session-26 rule (pooled validation 0.610, paper 0.660
  # with 8.9% collisions, refined paper 0.810 with 1.2%, the agent suites tied) and had the higher network SPL on
  # paper-check of the two candidates: it becomes the shipped adapter (no selection.json: no run chose it; session 27
  # then wrote the rule's figures into its shipped.json by hand), the tower named as the
  # grounding adapter names it, the averaged runs named relative to the repository, its agent runs the shipped ones
  local dst=src/dearllava/assets/checkpoints/planning suite
  rm -rf "$dst" && cp -r "$RUNS/train/planning-soup-oc/last" "$dst"
  sed -i 's#"[^"]*/backbones/tiny-sim-depth"#"tiny-sim-depth"#g' "$dst/config.json" "$dst/adapter/adapter_config.json"
  sed -i "s#\"[^\"]*/\(runs/cpu/train/[^\"]*\)\"#\"\\1\"#g" "$dst/averaged.json"
  for suite in realworld realworld-check; do
    mkdir -p "$RUNS/eval/$suite" && cp "$RUNS/eval/$suite-soup-oc/$suite".* "$RUNS/eval/$suite/"
  done
}
shipped_as_soup_oc() {  # a machine without session 27's runs: the shipped adapter is planning-soup-oc's mean
  [ -d "$RUNS/train/planning-soup-oc/last" ] || { mkdir -p "$RUNS/train/planning-soup-oc" \
      && cp -r src/dearllava/assets/checkpoints/planning "$RUNS/train/planning-soup-oc/last"; }
}
# The soup of the two siblings drove as planning-onpolicy and scored the control's loss gap, so a third sibling: one pass
# from new5's last weights on planning-onpolicy2's frames (its optimum targets: the same data, so the same fingerprint)
train_planning_sib2() {
  local out="$RUNS/train/planning-sib2"
  [ -f "$out/optimum_targets.npz" ] || { mkdir -p "$out" && cp "$RUNS/train/planning-onpolicy2/optimum_targets.npz" "$out/"; }
  shipped_as_new5
  new_worlds_pass planning-sib2 "$(for w in $ONPOLICY2_WORLDS; do printf 'data_onpolicy2/%s ' "${w/:/_}"; done)$ONPOLICY2_REGULAR" new5
}
train_planning_soup3() {  # the mean of new5's three sibling passes
  local t="$RUNS/train"
  planning_mean soup3 "$t/planning-onpolicy/last" "$t/planning-onpolicy-control/last" "$t/planning-sib2/last"
}
check_planning_soup3() { check_planning_mean soup3; }
agent_planning_soup3() { agent_planning_candidate soup3; }
# A fourth sibling, sib2's control (as the control is planning-onpolicy's): one pass from new5 on the collected folders of
# the 40 worlds of the second round, and the mean of the four siblings
collect_sib3() { WORLDS="$ONPOLICY2_WORLDS" collect; }
train_planning_sib3() { shipped_as_new5 && new_worlds_pass planning-sib3 "$ONPOLICY2_WORLDS" new5; }
train_planning_soup4() {
  local t="$RUNS/train"
  planning_mean soup4 "$t/planning-onpolicy/last" "$t/planning-onpolicy-control/last" "$t/planning-sib2/last" \
      "$t/planning-sib3/last"
}
check_planning_soup4() { check_planning_mean soup4; }
agent_planning_soup4() { agent_planning_candidate soup4; }
paper_check() {  # label...: planning-LABEL's last weights on paper-check, the network alone and refined as the agent drives
  local l pc="$RUNS/eval/paper-check"
  for l in "$@"; do
    [ -f "$pc/$l/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/$l/last" --scenario paper-check \
        --batch-episodes 8 --image-scale 0.5 --out "$pc/$l"
    [ -f "$pc/$l-refine/results.json" ] || "$DL" eval --planner "refine:vlm:$RUNS/train/$l/last" \
        --scenario paper-check --batch-episodes 8 --image-scale 0.5 --out "$pc/$l-refine"
  done
}
paper_check_onpolicy() {  # session 27: the shipped adapter and planning-onpolicy (the rule in docs/vlm-planner.md,
  # "A second draw of the test")
  shipped_as_new5 && paper_check planning-new5 planning-onpolicy
}
paper_check_soup_oc() { paper_check planning-soup-oc; }  # the second candidate, beside them
fear_soup_oc() {  # the shipped soup's fear threshold chosen on pooled validation among 0.5, 0.7 and 0.9 as in session 26,
  # then paper once at it (the rule: fear_onpolicy's, written before any of these runs)
  shipped_as_soup_oc
  fear_thresholds planning-soup-oc "$RUNS/train/planning-soup-oc/last" 0.7 0.9
  # chosen: 0.9 (pooled validation 0.698, against 0.667 at 0.7 and 0.610 at 0.5)
  [ -f "$RUNS/eval/paper/planning-soup-oc-f0.9/results.json" ] || "$DL" eval --planner \
      "vlm:$RUNS/train/planning-soup-oc/last" --scenario paper --fear-threshold 0.9 --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper/planning-soup-oc-f0.9"
}
mirror_paper() {  # label checkpoint: the network's plans asked on each depth image and its mirror (session 15's option)
  [ -f "$RUNS/eval/paper/$1-mirror/results.json" ] || "$DL" eval --planner "mirror:vlm:$2" --scenario paper \
      --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/$1-mirror"
}
mirror_paper_new5() { shipped_as_new5 && mirror_paper planning-new5 "$RUNS/train/planning-new5/last"; }
mirror_paper_onpolicy() { mirror_paper planning-onpolicy "$RUNS/train/planning-onpolicy/last"; }
mirror_paper_soup_oc() { mirror_paper planning-soup-oc "$RUNS/train/planning-soup-oc/last"; }  # session 27, the shipped mean
hunter_refine_soup_oc() {  # session 27: the shipped mean's refined plans on the Hunter SE, as hunter_refine_new5
  [ -f "$RUNS/eval/paper_hunter/planning-soup-oc-refine/results.json" ] || "$DL" eval --planner \
      "refine:vlm:$RUNS/train/planning-soup-oc/last" --scenario paper --robot hunter --batch-episodes 8 --image-scale 0.5 \
      --out "$RUNS/eval/paper_hunter/planning-soup-oc-refine"
}
fear_thresholds() {  # label checkpoint thresholds...: the network alone on the validation suites at other fear thresholds
  # (named fear_sweep until session 27, when the session-6 step of that name, defined further down, was found to
  # replace it: a rerun of fear_onpolicy ran the session-6 sweep)
  local label=$1 ck=$2 f suite
  shift 2
  for f in "$@"; do
    for suite in val-large val-check; do
      [ -f "$RUNS/eval/$suite-fear/$label-f$f/results.json" ] || "$DL" eval --planner "vlm:$ck" --scenario "$suite" \
          --fear-threshold "$f" --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/$suite-fear/$label-f$f"
    done
  done
}
fear_onpolicy() {  # session 26: the on-policy network fear-stops half the indoor episodes; its threshold and the
  # shipped one's chosen on pooled validation among the thresholds both were run at (0.5, 0.7, 0.9), then paper once
  shipped_as_new5
  fear_thresholds planning-onpolicy "$RUNS/train/planning-onpolicy/last" 0.7 0.9 1.0
  fear_thresholds planning-new5 "$RUNS/train/planning-new5/last" 0.9 0.7
  local l
  for l in planning-onpolicy planning-new5; do
    [ -f "$RUNS/eval/paper/$l-f0.9/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/$l/last" --scenario paper \
        --fear-threshold 0.9 --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/$l-f0.9"
  done
}
paper_more_onpolicy_control() {  # the control's refined paper row, beside the candidate's
  local label=planning-onpolicy-control
  [ -f "$RUNS/eval/paper/$label-refine/results.json" ] || "$DL" eval --planner "refine:vlm:$RUNS/train/$label/last" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/$label-refine"
}
planning_soup_new_new2() {  # the mean of planning-new2 and the weights it started from, on the selection frames
  local lg="$RUNS/eval/loss_gap_s23"
  planning_soup new-new2 "$RUNS/train/planning-new/last" "$RUNS/train/planning-new2/last"
  [ -f "$lg/select_planning-new2.json" ] || "$DL" loss-gap --planner "vlm:$RUNS/train/planning-new2/last" \
      --data "$RUNS"/data_select/* --out "$lg/select_planning-new2.json"
  [ -f "$lg/select_planning-soup-new-new2.json" ] || "$DL" loss-gap --planner "vlm:$RUNS/train/planning-soup-new-new2" \
      --data "$RUNS"/data_select/* --out "$lg/select_planning-soup-new-new2.json"
}
agent_planning_candidate() {  # short: planning-SHORT's last weights by session 21's rule (pooled validation above
  # 0.530, then refined paper: SPL >= 0.814, collisions <= 2.4%, one better by a margin), the agent suites as a check
  # (not below the shipped pair) with the shipped grounding
  local ck="$RUNS/train/planning-$1/last" root="$RUNS/checkpoints-$1" suite
  [ -f "$RUNS/eval/paper/planning-$1-refine/results.json" ] || "$DL" eval --planner "refine:vlm:$ck" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/planning-$1-refine"
  [ -d "$root/grounding" ] || { mkdir -p "$root" && cp -r "$ck" "$root/planning" \
      && cp -r src/dearllava/assets/checkpoints/grounding "$root/grounding"; }
  sed -i 's#"[^"]*/backbones/tiny-sim-depth"#"tiny-sim-depth"#' "$root/planning/config.json"  # as agent_planning_all_5m
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-$1/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$root" \
        --out "$RUNS/eval/$suite-$1"
  done
}
agent_planning_new() { agent_planning_candidate new; }
agent_planning_new2() { agent_planning_candidate new2; }
agent_planning_new3() { agent_planning_candidate new3; }
agent_planning_new4() { agent_planning_candidate new4; }
agent_planning_new5() { agent_planning_candidate new5; }
agent_planning_all_5m() {  # its pooled validation, 0.531, beat the shipped 0.530: the refined paper run and the agent
  # suites with it and the shipped grounding adapter (ship only if realworld >= 16/35, realworld-check >= 30/70, one higher)
  local ck="$RUNS/train/planning-all-5m/last" root="$RUNS/checkpoints-5m"
  [ -d "$root/grounding" ] || { mkdir -p "$root" && cp -r "$ck" "$root/planning" \
      && cp -r "$SESSION8_GROUNDING" "$root/grounding"; }
  # the run named the tower by its path under $RUNS/backbones, a link to the packaged tiny-sim-depth: name it as the
  # grounding adapter does, so the agent sees one backbone
  sed -i 's#"[^"]*/backbones/tiny-sim-depth"#"tiny-sim-depth"#' "$root/planning/config.json"
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-5m/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$root" \
        --out "$RUNS/eval/$suite-5m"
  done
  [ -f "$RUNS/eval/paper/planning-all-5m-refine/results.json" ] || "$DL" eval --planner "refine:vlm:$ck" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/planning-all-5m-refine"
}
check_planning_all() {  # val-check, then paper, Hunter SE paper and the loss gap; the refined paper run and the agent
  # suites only where pooled validation beats the shipped 0.530 (session 16: 0.488, so they were not run)
  local vc="$RUNS/eval/val-check/planning-all"
  [ -f "$vc/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/planning-all/best" --scenario val-check \
      --batch-episodes 8 --image-scale 0.5 --out "$vc"
  [ -f "$RUNS/eval/loss_gap/planning-all.json" ] || LEARNED_ONLY=1 bash scripts/evaluate_planning.sh planning-all
  [ -f "$RUNS/eval/loss_gap_s16/all_mirror.json" ] || "$DL" loss-gap --planner "mirror:vlm:$RUNS/train/planning-all/best" \
      --data "$RUNS"/data_unseen/* --out "$RUNS/eval/loss_gap_s16/all_mirror.json"
}
# Session 16: the head proposes 3 candidate plans (the shipped plan, and it bent 1 m left and right) and scores them,
# each sample training its cheapest and the score learning to pick it (--head-hypotheses; beyond the paper). A pilot of
# 1,500 steps (24,000 samples) from the shipped adapter on the 119 worlds of planning-office (its targets cache)
train_planning_candidates_pilot() {
  local out="$RUNS/train/planning-cand3-pilot"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-office/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS $OFFICE_MORE_WORLDS" fine_tune_planning planning-cand3-pilot \
      "${PLANNING_INIT:-$SHIPPED_PLANNING}" 1 3e-4 --vision-lora-targets q,k,v,out,fc1,fc2 --head-hypotheses 3 \
      --candidate-choice cross_entropy --max-steps 1500
}
# Session 16, after the pilot (the score picked candidate 0 in 1,494 of 1,500 unseen pairs; the cheapest candidate was
# another in 16%): the score taught by the expected extra loss of its pick (--candidate-choice regret), one full epoch
# on the 119 worlds. Session 16 stopped it after 1,300 steps: the picked plan's loss rose (docs/vlm-planner.md)
train_planning_candidates() {
  local out="$RUNS/train/planning-cand3"
  mkdir -p "$out" && cp -n "$RUNS/train/planning-office/optimum_targets.npz" "$out/" 2>/dev/null || true
  WORLDS="$ALL_84 $BALANCE_WORLDS $OFFICE_MORE_WORLDS" fine_tune_planning planning-cand3 \
      "${PLANNING_INIT:-$SHIPPED_PLANNING}" 1 3e-4 --keep-epochs --vision-lora-targets q,k,v,out,fc1,fc2 \
      --head-hypotheses 3 --candidate-choice regret
}
mirror_planner() {  # session 15: the shipped planning adapter asked on its view and the view's mirror image, the two
  # plans averaged where every keypoint pair is within agree_m (mirror[agree_m=M]:vlm:CKPT): the loss gap for several
  # agree_m, then the network alone and refined (as the agent drives) on paper, and the network alone on val-check
  # agree_m chosen on frames of three other unseen worlds (971), then reported on the loss gap's own (970)
  local lg="$RUNS/eval/loss_gap_s15" spec="vlm:$SHIPPED_PLANNING"
  mkdir -p "$lg"
  for w in indoor:971 forest:971 office:971; do
    [ -f "$RUNS/data_select/${w/:/_}/odom_ground_truth.txt" ] || "$DL" collect --world "$w" --frames 100 \
        --image-scale 0.5 --out "$RUNS/data_select/${w/:/_}"
  done
  [ -f "$lg/select_plain.json" ] || "$DL" loss-gap --planner "$spec" --data "$RUNS"/data_select/* --out "$lg/select_plain.json"
  for a in 0.5 1.0 2.0 100; do
    [ -f "$lg/select_a$a.json" ] || "$DL" loss-gap --planner "mirror[agree_m=$a]:$spec" --data "$RUNS"/data_select/* \
        --out "$lg/select_a$a.json"
  done
  [ -f "$lg/mirror.json" ] || "$DL" loss-gap --planner "mirror[agree_m=0.5]:$spec" --data "$RUNS"/data_unseen/* \
      --out "$lg/mirror.json"
  for a in 1.0 0.25 100; do
    [ -f "$lg/mirror_a$a.json" ] || "$DL" loss-gap --planner "mirror[agree_m=$a]:$spec" --data "$RUNS"/data_unseen/* \
        --out "$lg/mirror_a$a.json"
  done
  [ -f "$RUNS/eval/paper/planning-tower-mirror/results.json" ] || "$DL" eval --planner "mirror:$spec" --scenario paper \
      --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/planning-tower-mirror"
  [ -f "$RUNS/eval/paper/planning-tower-mirror-refine/results.json" ] || "$DL" eval --planner "refine:mirror:$spec" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/planning-tower-mirror-refine"
  [ -f "$RUNS/eval/val-check/planning-tower-mirror/results.json" ] || "$DL" eval --planner "mirror:$spec" \
      --scenario val-check --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/val-check/planning-tower-mirror"
}
check_planning_balanced_long() {  # session 10: its best/ (epoch 3 on val-large) and epoch 2 on the independent val-check
  # suite, and the paper figures (paper, paper_hunter, loss gap) of both
  local r="$RUNS/train/planning-balanced-long" vc="$RUNS/eval/val-check"
  for c in planning-balanced-long="$r/best" planning-balanced-long-e2="$r/epochs/epoch_002"; do
    [ -f "$vc/${c%%=*}/results.json" ] || "$DL" eval --planner "vlm:${c#*=}" --scenario val-check --workers 2 \
        --batch-episodes 8 --image-scale 0.5 --out "$vc/${c%%=*}"
    [ -f "$RUNS/eval/loss_gap/${c%%=*}.json" ] || LEARNED_ONLY=1 bash scripts/evaluate_planning.sh "$c"
  done
}
check_planning_wide() {  # session 9: planning-wide's best/ (= its last epoch) against the shipped planning-extra on the
  # independent 192-episode val-check suite, and the weight averages of its last two / three epochs (`model average`
  # of copies of last/ taken after each epoch: planning-wide-snapshots/epoch_N)
  local s="$RUNS/train/planning-wide-snapshots" vc="$RUNS/eval/val-check"
  [ -f "$s/avg23/config.json" ] || "$DL" model average "$s/epoch_2" "$s/epoch_3" --out "$s/avg23"
  [ -f "$s/avg123/config.json" ] || "$DL" model average "$s/epoch_1" "$s/epoch_2" "$s/epoch_3" --out "$s/avg123"
  for c in planning-extra="$RUNS/train/planning-extra/best" planning-wide="$RUNS/train/planning-wide/best" \
           planning-wide-avg23="$s/avg23" planning-wide-avg123="$s/avg123"; do
    [ -f "$vc/${c%%=*}/results.json" ] || "$DL" eval --planner "vlm:${c#*=}" --scenario val-check --workers 2 \
        --batch-episodes 8 --image-scale 0.5 --out "$vc/${c%%=*}"
  done
}
fear_sweep() {  # session 6: is the fear head's stop a false alarm? The shipped planner on val-large with the stop
  # threshold raised (0.5 is the paper's; 1 never stops)
  for t in 0.65 0.8 1.0; do
    [ -f "$RUNS/eval/val-large-fear/t$t/results.json" ] || "$DL" eval \
        --planner "vlm:$RUNS/train/planning-depth-distill-24/last" --scenario val-large --batch-episodes 8 \
        --image-scale 0.5 --fear-threshold "$t" --out "$RUNS/eval/val-large-fear/t$t"
  done
}
train_planning_depth_distill_44() {  # session 6: and on to 44 epochs (a lever measured, not shipped)
  copy_run planning-depth-distill-36 planning-depth-distill-44
  EPOCHS=44 train_planning_sim planning-depth-distill-44 1 "$TINY_SIM_DEPTH" --lr-schedule cosine --min-lr 1e-5 \
      --select-suite val-large
}
train_iplanner_recipe() {  # PlannerNet on the same data, goals and label-free loss (4 x 350 steps: ~45 min here)
  local out="$RUNS/train/iplanner-recipe" resume=()
  [ -d "$out/last" ] && resume=(--resume)
  "$DL" train --planner iplanner --image-size 144 256 "${RECIPE[@]}" --optimum-weight 0 \
      --data $(data_dirs) --out "$out" --epochs "${EPOCHS:-4}" --max-steps 350 --batch-size 16 --lr 1e-4 --max-val-steps 20 \
      --num-workers 0 --seed 0 --no-progress "${resume[@]}"
}

train_planning_sim_labelfree() { train_planning_sim planning-sim-labelfree 0; }  # the shipped planning adapter

grounding() {
  local data="$RUNS/grounding_data"
  local worlds="office:1 office:2 office:3 office:4 campus:1 campus:2 campus:3 campus:4 indoor:1 indoor:2 indoor:3 warehouse:1 forest:1 maze:1"
  [ -d "$data/train" ] || "$DL" grounding collect --worlds $worlds \
      --val-worlds office:900 campus:900 indoor:900 --out "$data" --views 100 --size 320 180 --seed 0
  [ -d "$RUNS/grounding_data_extra/train" ] || "$DL" grounding collect --worlds $worlds \
      --out "$RUNS/grounding_data_extra" --views 200 --size 320 180 --seed 7
  [ -d "$RUNS/train/grounding-sim/best" ] || "$DL" train --planner grounding --backbone tiny-sim \
      --data "$data/train" "$RUNS/grounding_data_extra/train" --val-data "$data/val" \
      --out "$RUNS/train/grounding-sim" --epochs 40 --batch-size 8 --lr 1e-3 --patience 4 --max-minutes 40 --seed 0 --cpu
}

collect_grounding_data2() {  # session 4's view set: 14 training worlds, the held-out office/campus/indoor:900
  local worlds="office:1 office:2 office:3 office:4 campus:1 campus:2 campus:3 campus:4 indoor:1 indoor:2 indoor:3 warehouse:1 forest:1 maze:1"
  [ -d "$RUNS/grounding_data2/train" ] || "$DL" grounding collect --worlds $worlds --val-worlds office:900 campus:900 \
      indoor:900 --out "$RUNS/grounding_data2" --views 250 --size 320 180 --seed 11 --paraphrase-split
}
grounding_depth() {  # session 4: the grounding adapter on tiny-sim-depth, samples with every query kind (the shipped one)
  local data="$RUNS/grounding_data2"
  collect_grounding_data2
  [ -d "$RUNS/train/grounding-depthtower/best" ] || "$DL" train --planner grounding --backbone "$TINY_SIM_DEPTH" \
      --data "$data/train" --val-data "$data/val" --out "$RUNS/train/grounding-depthtower" --epochs 40 --batch-size 8 \
      --lr 1e-3 --patience 4 --max-minutes 45 --seed 0 --cpu
}

train_grounding_more() {  # out minutes [extra args...]: grounding on both view sets at lr 5e-4 (session 6)
  local out=$1 minutes=$2; shift 2
  "$DL" train --planner grounding --backbone "$TINY_SIM_DEPTH" --data "$RUNS/grounding_data2/train" \
      "$RUNS/grounding_data3/train" --val-data "$RUNS/grounding_data2/val" --out "$out" --epochs 40 --batch-size 8 \
      --lr 5e-4 --patience 4 --max-minutes "$minutes" --seed 0 --cpu "$@"
}
resume_grounding_once() {  # out minutes: one resume of a time-boxed run (the marker keeps it to once)
  [ -f "$1/resumed-once" ] || { train_grounding_more "$1" "$2" --resume && touch "$1/resumed-once"; }
}
grounding_more() {  # session 6: more views (14 further training worlds, the same held-out phrasings) and 85 more
  # minutes, continuing from the session-4 adapter at half its learning rate: 45 minutes, then resumed once for
  # 40 more (the held-out loss was still falling)
  local more="$RUNS/grounding_data3" out="$RUNS/train/grounding-more"
  [ -d "$more/train" ] || "$DL" grounding collect --worlds office:5 office:6 office:7 office:8 campus:5 campus:6 \
      campus:7 campus:8 indoor:4 indoor:5 indoor:6 warehouse:2 forest:2 maze:2 --out "$more" --views 250 --size 320 180 \
      --seed 13 --paraphrase-split
  [ -d "$out/best" ] || train_grounding_more "$out" 45 --init-from "$RUNS/train/grounding-depthtower/best"
  resume_grounding_once "$out" 40
}

# Session 18: people drawn with skin, shirt and trousers (--mesh-colours). grounding_data2 rendered again so (the same
# seed: the same views, queries and boxes; only people's pixels differ), then the shipped adapter fine-tuned on it for
# 40 minutes at 3e-4 (grounding_skin), beside the same fine-tune on the one-colour renders (grounding_flat_control),
# the two at once so that they share the machine alike
grounding_skin() {
  local data="$RUNS/grounding_data2_skin" out="$RUNS/train/grounding-skin"
  local worlds="office:1 office:2 office:3 office:4 campus:1 campus:2 campus:3 campus:4 indoor:1 indoor:2 indoor:3 warehouse:1 forest:1 maze:1"
  [ -d "$data/train" ] || "$DL" grounding collect --worlds $worlds --val-worlds office:900 campus:900 indoor:900 \
      --out "$data" --views 250 --size 320 180 --seed 11 --paraphrase-split --mesh-colours
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$data/train" --val-data "$data/val" --lr 3e-4 \
      --init-from "$SESSION8_GROUNDING" --backbone tiny-sim-depth  # the name the shipped adapter was saved with
}
grounding_flat_control() {
  local out="$RUNS/train/grounding-flat-control"
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$RUNS/grounding_data2/train" \
      --val-data "$RUNS/grounding_data2/val" --lr 3e-4 --init-from "$SESSION8_GROUNDING" --backbone tiny-sim-depth
}
# Session 20: the control's 40 minutes again with each training view mirrored at rate 0.5 ("left" / "right"
# swapped in the query) and moved up to 8 px sideways, the looks the agent's test-time views take
grounding_augment() {
  local out="$RUNS/train/grounding-augment"
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$RUNS/grounding_data2/train" \
      --val-data "$RUNS/grounding_data2/val" --lr 3e-4 --init-from "$SESSION8_GROUNDING" --backbone tiny-sim-depth \
      --mirror-augment 0.5 --shift-augment 8
}
grounding_augment_2() {  # a copy of grounding-augment resumed for 40 more minutes (its held-out loss still fell at 9e-5;
  # session 20 stopped it after two epochs without a lower held-out loss: 1.1384, 1.1389 against 1.1377)
  local out="$RUNS/train/grounding-augment-2"
  [ -d "$out" ] || { mkdir -p "$out" && cp -r "$RUNS/train/grounding-augment/"{last,best,metrics.csv} "$out/"; }
  [ -f "$out/resumed-once" ] || { train_grounding_more "$out" 40 --data "$RUNS/grounding_data2/train" \
      --val-data "$RUNS/grounding_data2/val" --lr 3e-4 --backbone tiny-sim-depth --mirror-augment 0.5 \
      --shift-augment 8 --resume && touch "$out/resumed-once"; }
}
agent_grounding() {  # label checkpoint suite...: the agent as shipped, with that grounding adapter, on each suite
  local label=$1 ck="$RUNS/checkpoints-$1" grounding=$2 suite; shift 2
  [ -d "$ck" ] || { mkdir -p "$ck" && cp -r src/dearllava/assets/checkpoints/planning "$ck/" \
      && cp -r "$grounding" "$ck/grounding"; }
  for suite in "$@"; do
    [ -f "$RUNS/eval/$suite-$label/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$ck" \
        --out "$RUNS/eval/$suite-$label"
  done
}
realworld_augment() { agent_grounding augment "$RUNS/train/grounding-augment/best" realworld; }  # 14/35: no check run
realworld_augment_more() { agent_grounding augment-more "$RUNS/train/grounding-augment-more/best" realworld; }
realworld_check_augment_more() {  # it held realworld at 16/35: realworld-check, the rule's second suite
  agent_grounding augment-more "$RUNS/train/grounding-augment-more/best" realworld-check
}
grounding_augment_more_views() { grounding_views augment-more "$RUNS/train/grounding-augment-more/best"; }
collect_grounding_data7() {
  [ -d "$RUNS/grounding_data7/train" ] || "$DL" grounding collect --worlds office:34 office:35 office:36 office:37 \
      office:38 office:39 office:40 office:41 office:42 campus:16 campus:17 indoor:14 indoor:15 warehouse:6 \
      --out "$RUNS/grounding_data7" --views 250 --size 320 180 --seed 29 --paraphrase-split
}
grounding_augment_more() {  # a new view set (14 worlds never used, 9 offices) beside grounding_data2, 40 minutes with
  # the same augmentation from grounding-augment's best epoch at 3e-4: do more views pay once they are augmented?
  local more="$RUNS/grounding_data7" out="$RUNS/train/grounding-augment-more"
  collect_grounding_data7
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$RUNS/grounding_data2/train" "$more/train" \
      --val-data "$RUNS/grounding_data2/val" --lr 3e-4 --init-from "$RUNS/train/grounding-augment/best" \
      --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8
}
# Session 21: one more augmented view set (16 worlds never used, 12 offices), 40 minutes from grounding-augment-more's
# best on the three sets at 3e-4: does a third set still pay?
collect_grounding_data8() {
  [ -d "$RUNS/grounding_data8/train" ] || "$DL" grounding collect --worlds office:43 office:44 office:45 office:46 \
      office:47 office:48 office:49 office:50 office:51 office:52 office:53 office:54 campus:18 campus:19 indoor:16 \
      indoor:17 --out "$RUNS/grounding_data8" --views 250 --size 320 180 --seed 31 --paraphrase-split
}
grounding_augment_more2() {
  local more="$RUNS/grounding_data8" out="$RUNS/train/grounding-augment-more2"
  collect_grounding_data8
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$RUNS/grounding_data2/train" "$RUNS/grounding_data7/train" \
      "$more/train" --val-data "$RUNS/grounding_data2/val" --lr 3e-4 \
      --init-from "$RUNS/train/grounding-augment-more/best" --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8
}
grounding_augment_more2_views() { grounding_views augment-more2 "$RUNS/train/grounding-augment-more2/best"; }
realworld_augment_more2() { agent_grounding augment-more2 "$RUNS/train/grounding-augment-more2/best" realworld; }
realworld_check_augment_more2() {
  agent_grounding augment-more2 "$RUNS/train/grounding-augment-more2/best" realworld-check
}
# Session 21, beside it: two more view sets (16 worlds each, 12 offices) and 60 minutes from grounding-augment-more's best
# on all five sets (44,465 samples): the lever at a larger dose
grounding_more_sets() {
  [ -d "$RUNS/grounding_data9/train" ] || "$DL" grounding collect --worlds $(for i in $(seq 55 66); do printf 'office:%s ' \
      "$i"; done) campus:20 campus:21 indoor:18 indoor:19 --out "$RUNS/grounding_data9" --views 250 --size 320 180 \
      --seed 37 --paraphrase-split
  [ -d "$RUNS/grounding_data10/train" ] || "$DL" grounding collect --worlds $(for i in $(seq 67 78); do \
      printf 'office:%s ' "$i"; done) campus:22 campus:23 indoor:20 indoor:21 --out "$RUNS/grounding_data10" --views 250 \
      --size 320 180 --seed 41 --paraphrase-split
}
grounding_augment_five() {
  local out="$RUNS/train/grounding-augment-five" set sets=()
  for set in 2 7 8 9 10; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 60 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$RUNS/train/grounding-augment-more/best" --backbone tiny-sim-depth --mirror-augment 0.5 \
      --shift-augment 8
}
realworld_augment_five() { agent_grounding augment-five "$RUNS/train/grounding-augment-five/best" realworld; }
realworld_check_augment_five() {
  agent_grounding augment-five "$RUNS/train/grounding-augment-five/best" realworld-check
}
grounding_augment_five_views() { grounding_views augment-five "$RUNS/train/grounding-augment-five/best"; }
# Session 21, after them: a fourth augmented view set (grounding_data11: 16 more worlds, 12 offices) and 40 minutes from
# grounding-augment-more2's best on the three sets it saw plus the new one (a candidate: realworld 18/35, check 31/70)
collect_grounding_data11() {
  [ -d "$RUNS/grounding_data11/train" ] || "$DL" grounding collect --worlds $(for i in $(seq 79 90); do \
      printf 'office:%s ' "$i"; done) campus:24 campus:25 indoor:22 indoor:23 --out "$RUNS/grounding_data11" --views 250 \
      --size 320 180 --seed 43 --paraphrase-split
}
grounding_augment_six() {
  local out="$RUNS/train/grounding-augment-six" set sets=()
  collect_grounding_data11
  for set in 2 7 8 11; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$RUNS/train/grounding-augment-more2/best" --backbone tiny-sim-depth \
      --mirror-augment 0.5 --shift-augment 8
}
realworld_augment_six() { agent_grounding augment-six "$RUNS/train/grounding-augment-six/best" realworld; }
realworld_check_augment_six() { agent_grounding augment-six "$RUNS/train/grounding-augment-six/best" realworld-check; }
grounding_augment_six_views() { grounding_views augment-six "$RUNS/train/grounding-augment-six/best"; }
# Session 27: the planner's soup of siblings, for grounding. The session-22 soup averaged a chain (more2, six = more2 +
# 40 min, seven = six + 40 min); here a sibling of six: one pass from more2 (six's best/ is its first) on sets 2, 7, 8 and
# another new set (data12: 12 offices, 2 campus, 2 indoor no set has used; seed 47), and the means, chosen on the
# selection set
grounding_sibling_sets() {  # the view sets six was trained on, the selection set, data12; more2 and six from the package
  # and the candidates folder where their runs are gone
  local t="$RUNS/train"
  mkdir -p "$t/grounding-augment-more2" "$t/grounding-augment-six"
  [ -d "$t/grounding-augment-more2/best" ] || cp -r src/dearllava/assets/checkpoints/grounding "$t/grounding-augment-more2/best"
  [ -d "$t/grounding-augment-six/best" ] || cp -r docs/results/candidates/grounding-augment-six "$t/grounding-augment-six/best"
  collect_grounding_data2 && collect_grounding_data7 && collect_grounding_data8 && collect_grounding_data11
  grounding_select_set
  [ -d "$RUNS/grounding_data12/train" ] || "$DL" grounding collect --worlds $(for i in $(seq 91 102); do \
      printf 'office:%s ' "$i"; done) campus:26 campus:27 indoor:24 indoor:25 --out "$RUNS/grounding_data12" --views 250 \
      --size 320 180 --seed 47 --paraphrase-split
}
grounding_sib12() {
  local set sets=()
  for set in 2 7 8 12; do sets+=("$RUNS/grounding_data$set/train"); done
  # one pass, as six's best/ is its first epoch (4,392 steps of its 40 minutes), so the machine's load does not set the dose
  [ -d "$RUNS/train/grounding-sib12/best" ] || train_grounding_more "$RUNS/train/grounding-sib12" 120 --data "${sets[@]}" \
      --val-data "$RUNS/grounding_data2/val" --lr 3e-4 --init-from "$RUNS/train/grounding-augment-more2/best" \
      --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8 --epochs 1
}
grounding_sibling_soups() {  # the two siblings' mean and the mean with their start, beside the three on the selection set
  local t="$RUNS/train"
  [ -d "$t/grounding-soup-six-sib12" ] || "$DL" model average "$t/grounding-augment-six/best" "$t/grounding-sib12/best" \
      --out "$t/grounding-soup-six-sib12"
  [ -d "$t/grounding-soup-more2-six-sib12" ] || "$DL" model average "$t/grounding-augment-more2/best" \
      "$t/grounding-augment-six/best" "$t/grounding-sib12/best" --out "$t/grounding-soup-more2-six-sib12"
  soup_select_eval more2 "$t/grounding-augment-more2/best"
  soup_select_eval six "$t/grounding-augment-six/best"
  soup_select_eval sib12 "$t/grounding-sib12/best"
  soup_select_eval soup-six-sib12 "$t/grounding-soup-six-sib12"
  soup_select_eval soup-more2-six-sib12 "$t/grounding-soup-more2-six-sib12"
}
grounding_sibling_candidate() {  # the mean with the higher one-view acc@IoU>=0.5 on the selection set: held-out with one
  # view, the agent suites (session 13's rule: neither lower than the shipped 17/35 and 34/70, one higher), then held-out
  # with six views by consensus
  local e="$RUNS/eval/grounding" label
  label=$("$(dirname "$DL")/python" -c 'import json, sys
acc = {l: json.load(open(f"{sys.argv[1]}/select_soup-{l}.json"))["accuracy_iou50"] for l in sys.argv[2:]}
print(max(acc, key=acc.get))' "$e" six-sib12 more2-six-sib12)
  echo "[grounding] candidate: the mean $label"
  [ -f "$e/soup_${label}_heldout.json" ] || "$DL" grounding eval --checkpoint "$RUNS/train/grounding-soup-$label" \
      --data "$RUNS/grounding_data2/val" --out "$e/soup_${label}_heldout.json"
  agent_grounding "soup-$label" "$RUNS/train/grounding-soup-$label" realworld realworld-check
  [ -f "$e/soup_${label}_views6c_heldout.json" ] || "$DL" grounding eval --checkpoint "$RUNS/train/grounding-soup-$label" \
      --data "$RUNS/grounding_data2/val" --mirror --view-shift 8 --shift-mirror --fuse consensus \
      --out "$e/soup_${label}_views6c_heldout.json"
}
# Session 22: "not found" by the views' vote (MirrorConfig.not_found_votes, navigate/grounding eval --not-found-votes K).
# One evaluation that grounds every view gives every vote count (scripts/not_found_votes.py re-fuses its views); the
# count is chosen on a selection set of three worlds no other set uses (office/campus/indoor:901), then measured on the
# held-out set once
grounding_select_set() {
  [ -d "$RUNS/grounding_select/val" ] || "$DL" grounding collect --worlds maze:1 --val-worlds office:901 campus:901 \
      indoor:901 --out "$RUNS/grounding_select" --views 100 --size 320 180 --seed 53 --paraphrase-split
}
not_found_votes_eval() {  # label checkpoint folder: six views by consensus, every view grounded, then every count
  local out="$RUNS/eval/grounding/votes_$1"
  [ -f "$out.jsonl" ] || "$DL" grounding eval --checkpoint "$2" --data "$3" --mirror --view-shift 8 --shift-mirror \
      --fuse consensus --not-found-votes 6 --predictions "$out.jsonl" --out "$out.json"
  [ -f "${out}_table.json" ] || "$(dirname "$DL")/python" scripts/not_found_votes.py "$out.jsonl" --fuse consensus \
      --out "${out}_table.json"
}
not_found_votes_select() {  # the shipped adapter on the selection set
  grounding_select_set
  not_found_votes_eval more2_select "$RUNS/train/grounding-augment-more2/best" "$RUNS/grounding_select/val"
}
not_found_votes_heldout() {
  not_found_votes_eval more2_heldout "$RUNS/train/grounding-augment-more2/best" "$RUNS/grounding_data2/val"
}
# Session 22: the chain's adapters are fine-tunes one from another (more2 -> six -> seven), each a noisy step: their
# uniform weight mean ("model soup", dearllava model average), scored on the held-out set with one view
grounding_soup() {  # label checkpoint...
  local label=$1 out="$RUNS/train/grounding-soup-$1"; shift
  [ -d "$out" ] || "$DL" model average "$@" --out "$out"
  [ -f "$RUNS/eval/grounding/soup_$label.json" ] || "$DL" grounding eval --checkpoint "$out" \
      --data "$RUNS/grounding_data2/val" --out "$RUNS/eval/grounding/soup_$label.json"
}
grounding_soups() {
  local t="$RUNS/train"
  grounding_soup more2-six "$t/grounding-augment-more2/best" "$t/grounding-augment-six/best"
  grounding_soup more2-six-seven "$t/grounding-augment-more2/best" "$t/grounding-augment-six/best" \
      "$t/grounding-augment-seven/best"
}
# Then the soup is chosen on the selection set (one view; the highest acc@IoU>=0.5), beside the chain's two best
# adapters, from means over more of the adapters that descend from session 8's (all on tiny-sim-depth, one config; session
# 8's own config.json predates two keys, so it is left out)
soup_select_eval() {  # label checkpoint
  [ -f "$RUNS/eval/grounding/select_$1.json" ] || "$DL" grounding eval --checkpoint "$2" \
      --data "$RUNS/grounding_select/val" --out "$RUNS/eval/grounding/select_$1.json"
}
grounding_soup_select() {
  local t="$RUNS/train" a=() label
  grounding_select_set
  for label in augment augment-more augment-more2 augment-five augment-six augment-seven augment-2 flat-control skin; do
    a+=("$t/grounding-$label/best")
  done
  # a[0..8]: augment, more, more2, five, six, seven, augment-2, flat-control, skin
  [ -d "$t/grounding-soup-more-more2-six-seven" ] || "$DL" model average "${a[1]}" "${a[2]}" "${a[4]}" "${a[5]}" \
      --out "$t/grounding-soup-more-more2-six-seven"
  [ -d "$t/grounding-soup-chain6" ] || "$DL" model average "${a[@]:0:6}" --out "$t/grounding-soup-chain6"
  [ -d "$t/grounding-soup-all9" ] || "$DL" model average "${a[@]}" --out "$t/grounding-soup-all9"
  soup_select_eval more2 "${a[2]}"
  soup_select_eval six "${a[4]}"
  for label in more2-six more2-six-seven more-more2-six-seven chain6 all9; do
    soup_select_eval "soup-$label" "$t/grounding-soup-$label"
  done
}
# the chosen soup (more2 + six + seven: 0.517 on the selection set, against 0.475 for six alone): the agent as shipped
# with it on both suites (it ships only if neither is lower than the shipped pair's 17/35 and 33/70, and one higher),
# and the held-out set with the agent's six views
SOUP="$RUNS/train/grounding-soup-more2-six-seven"
realworld_soup() { agent_grounding soup "$SOUP" realworld realworld-check; }
soup_views6c() {
  [ -f "$RUNS/eval/grounding/soup_views6c_heldout.json" ] || "$DL" grounding eval --checkpoint "$SOUP" \
      --data "$RUNS/grounding_data2/val" --mirror --view-shift 8 --shift-mirror --fuse consensus \
      --out "$RUNS/eval/grounding/soup_views6c_heldout.json"
}
# the soup drove realworld 19/35 but realworld-check 32/70 (one below), so it is a candidate, not shipped; then the
# chain goes on from it: 40 minutes on the five sets seven saw, from the soup's weights (same options)
grounding_soup_ft() {
  local out="$RUNS/train/grounding-soup-ft" set sets=()
  for set in 2 7 8 11 9; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$SOUP" --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8
}
realworld_soup_ft() { agent_grounding soup-ft "$RUNS/train/grounding-soup-ft/best" realworld realworld-check; }
# Session 23: the fine-tune from the soup fell back (0.541 one view against the soup's 0.575): is the mean of a soup and
# its fine-tunes ("children") above both, as weight means of one chain were? The mean with the one child there is, and
# two more children, each 40 minutes from the soup with the same recipe and another seed (data order, augmentation)
SOUP_FT="$RUNS/train/grounding-soup-ft/best"
soup_child() {  # seed: a child of the soup with that seed (grounding_soup_ft's recipe)
  local out="$RUNS/train/grounding-soup-child$1" set sets=()
  for set in 2 7 8 11 9; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$SOUP" --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8 --seed "$1"
}
soup_child1() { soup_child 1; }
soup_child2() { soup_child 2; }
# the mean with the one child there was (soup-wise, 0.507 on the selection set) fell below the soup's 0.517, so the
# children were not trained at 3e-4; one child at a third of the rate instead (does a smaller step keep the basin?);
# its run was cut off with session 23's machine and not measured
soup_child_low() {
  local out="$RUNS/train/grounding-soup-child-low" set sets=()
  for set in 2 7 8 11 9; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 1e-4 --init-from "$SOUP" --backbone tiny-sim-depth --mirror-augment 0.5 --shift-augment 8 --seed 1
  soup_select_eval soup-child-low "$out/best"
  [ -d "$RUNS/train/grounding-soup-wise-low" ] || "$DL" model average "$SOUP" "$out/best" \
      --out "$RUNS/train/grounding-soup-wise-low"
  soup_select_eval soup-wise-low "$RUNS/train/grounding-soup-wise-low"
}
soup_family_select() {  # the means of the soup with its children, on the selection set (one view), beside the soup's 0.517
  local t="$RUNS/train" kids=("$SOUP_FT") seed
  for seed in 1 2; do [ -d "$t/grounding-soup-child$seed/best" ] && kids+=("$t/grounding-soup-child$seed/best"); done
  [ -d "$t/grounding-soup-wise" ] || "$DL" model average "$SOUP" "$SOUP_FT" --out "$t/grounding-soup-wise"
  soup_select_eval soup-ft "$SOUP_FT"
  soup_select_eval soup-wise "$t/grounding-soup-wise"
  if [ ${#kids[@]} -eq 3 ]; then
    [ -d "$t/grounding-soup-kids" ] || "$DL" model average "${kids[@]}" --out "$t/grounding-soup-kids"
    [ -d "$t/grounding-soup-family" ] || "$DL" model average "$SOUP" "${kids[@]}" --out "$t/grounding-soup-family"
    soup_select_eval soup-kids "$t/grounding-soup-kids"
    soup_select_eval soup-family "$t/grounding-soup-family"
  fi
}
# The lever that paid was the mean of the chain's steps, not a step from the mean: so the chain goes on from seven, one
# set at a time (grounding_data10, the one set of session 21 that six and seven did not see), and the mean takes the
# last steps
grounding_augment_eight() {
  local out="$RUNS/train/grounding-augment-eight" set sets=()
  grounding_more_sets
  for set in 2 7 8 11 9 10; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$RUNS/train/grounding-augment-seven/best" --backbone tiny-sim-depth \
      --mirror-augment 0.5 --shift-augment 8
}
grounding_soup_eight_select() {  # the chain's last three and four steps averaged, and eight alone, on the selection set
  local t="$RUNS/train" a=()
  for label in more2 six seven eight; do a+=("$t/grounding-augment-$label/best"); done
  [ -d "$t/grounding-soup-six-seven-eight" ] || "$DL" model average "${a[@]:1}" --out "$t/grounding-soup-six-seven-eight"
  [ -d "$t/grounding-soup-more2-to-eight" ] || "$DL" model average "${a[@]}" --out "$t/grounding-soup-more2-to-eight"
  soup_select_eval eight "${a[3]}"
  soup_select_eval soup-six-seven-eight "$t/grounding-soup-six-seven-eight"
  soup_select_eval soup-more2-to-eight "$t/grounding-soup-more2-to-eight"
}
# Session 23: the projection options (mode_line_share, mode_fallback): the variant best on the selection set's goal
# error (true, predicted and correct boxes) in the agent as shipped, on both suites (its default only if neither is lower
# than 17/35 and 33/70 and one is higher)
PROJECTION_CANDIDATE="depth_mode[mode_line_share=0.05,mode_fallback=widest]"
projection_select() {
  local rules=(depth_mode "depth_mode[mode_fallback=widest]" "$PROJECTION_CANDIDATE"
      "depth_mode[mode_line_share=0.1,mode_fallback=widest]" "depth_mode[mode_line_share=0.1,min_mode_cover=0.5,mode_fallback=widest]")
  [ -f "$RUNS/eval/grounding/s23_projection_pred_select.json" ] || "$DL" grounding goal-error \
      --data "$RUNS/grounding_select/val" --rules "${rules[@]}" --out "$RUNS/eval/grounding/s23_projection_pred_select.json"
}
realworld_projection() {
  local suite
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-projection/$suite.json" ] || "$DL" navigate --suite "$suite" \
        --projection "$PROJECTION_CANDIDATE" --out "$RUNS/eval/$suite-projection"
  done
}
# it tied realworld (17/35) and raised realworld-check to 34/70, so it became the default; then the session-22 soup
# with it (the soup had driven 19/35 and 32/70 with the earlier rule), against the new default's 17/35 and 34/70
realworld_soup_projection() {
  local suite
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-soup-projection/$suite.json" ] || "$DL" navigate --suite "$suite" \
        --checkpoint "$RUNS/checkpoints-soup" --projection "$PROJECTION_CANDIDATE" --out "$RUNS/eval/$suite-soup-projection"
  done
}
# (32/70: not shipped). The new default's goal error on the held-out set, beside the earlier rule, with the shipped adapter
goal_error_s23() {
  local out="$RUNS/eval/grounding/s23_goal_error_heldout.json"
  [ -f "$out" ] || "$DL" grounding goal-error --data "$RUNS/grounding_data2/val" --rules depth_mode \
      "depth_mode[mode_line_share=0,mode_fallback=nearest]" --out "$out"
}
realworld_not_found_votes() {  # the count chosen on the selection set (6: "not found" only where every view finds
  # nothing) in the agent as shipped, on both suites (its default only if neither is lower and one is higher)
  local suite
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-votes6/$suite.json" ] || "$DL" navigate --suite "$suite" --not-found-votes 6 \
        --out "$RUNS/eval/$suite-votes6"
  done
}
# Session 22: the chain goes on from the candidate, one set at a time: grounding_data9 (collected in session 21 for the
# five-set run, which started from another adapter) beside the four sets grounding-augment-six saw, 40 minutes from its
# best at 3e-4
grounding_augment_seven() {
  local out="$RUNS/train/grounding-augment-seven" set sets=()
  grounding_more_sets
  for set in 2 7 8 11 9; do sets+=("$RUNS/grounding_data$set/train"); done
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "${sets[@]}" --val-data "$RUNS/grounding_data2/val" \
      --lr 3e-4 --init-from "$RUNS/train/grounding-augment-six/best" --backbone tiny-sim-depth \
      --mirror-augment 0.5 --shift-augment 8
}
realworld_augment_seven() {  # the agent as shipped (six views by consensus) with it, on both suites
  agent_grounding augment-seven "$RUNS/train/grounding-augment-seven/best" realworld realworld-check
}
agent_grounding_views6c() {  # label short: grounding-LABEL's best/ with six views by consensus on both agent suites
  local ck="$RUNS/checkpoints-$1" suite
  [ -d "$ck" ] || agent_grounding "$1" "$RUNS/train/grounding-$1/best"
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-views6c-$2/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$ck" \
        --shift-mirror --fuse consensus --out "$RUNS/eval/$suite-views6c-$2"
  done
}
# session 21: the shipped adapter with six views by consensus (the agent's default since), then the candidate so
realworld_views6c_more2() { agent_grounding_views6c augment-more2 more2; }
realworld_views6c_six() { agent_grounding_views6c augment-six six; }
goal_error_heldout() {  # label checkpoint: its goal error on the held-out positives, all boxes and the correct ones
  local out="$RUNS/eval/grounding/$1_goal_error_heldout.json"
  [ -f "$out" ] || "$DL" grounding goal-error --checkpoint "$2" --data "$RUNS/grounding_data2/val" --rules depth_mode \
      --out "$out"
}
goal_error_s21() {  # the session-20 and session-21 adapters and the session-21 candidate
  goal_error_heldout augment-more "$RUNS/train/grounding-augment-more/best"
  goal_error_heldout augment-more2 "$RUNS/train/grounding-augment-more2/best"
  goal_error_heldout augment-six "$RUNS/train/grounding-augment-six/best"
}
grounding_views() {  # label checkpoint: the held-out set with the agent's four views and with six by consensus
  local out="$RUNS/eval/grounding"
  [ -f "$out/$1_views4_heldout.json" ] || "$DL" grounding eval --checkpoint "$2" --data "$RUNS/grounding_data2/val" \
      --mirror --view-shift 8 --out "$out/$1_views4_heldout.json"
  [ -f "$out/$1_views6c_heldout.json" ] || "$DL" grounding eval --checkpoint "$2" --data "$RUNS/grounding_data2/val" \
      --mirror --view-shift 8 --shift-mirror --fuse consensus --out "$out/$1_views6c_heldout.json"
}
grounding_augment_views() { grounding_views augment "$RUNS/train/grounding-augment/best"; }
# Session 19: more pixels per person, and more worlds, as the tower probe sees them (docs/grounding.md, "Measured
# (session 19)"): towers pretrained 1,885 steps class-weighted like session 17's tiny-sim-depth-bal, at 640 x 360 on a
# 4 x 4 grid (flat, and with skin) and at 320 x 180 on 98 worlds, each probed at its own renders
tower_probes_s19() {
  local depth w="" o=docs/results/grounding bb="$RUNS/backbones" p="${PYTHON:-.venv/bin/python} scripts/tower_probe.py"
  depth=$(WORLDS= data_dirs | tr " " "\n" | sort)  # the 13 training worlds' depth images, in the order the towers saw
  for s in $(seq 101 128); do w="$w office:$s campus:$s"; done
  for s in $(seq 101 121); do w="$w indoor:$s"; done
  for s in $(seq 101 107); do w="$w warehouse:$s forest:$s maze:$s"; done
  local pre=("$DL" model pretrain-tiny --backbone "$TINY_SIM_DEPTH" --max-steps 1885 --class-weighting sqrt_inverse)
  [ -f $o/tower_probe_s19_320_2x2.json ] || $p --out $o/tower_probe_s19_320_2x2.json
  [ -f $o/tower_probe_s19_640_4x4.json ] || $p --size 640 360 --grid 4 4 --out $o/tower_probe_s19_640_4x4.json
  [ -f $o/tower_probe_s19_640_4x4_skin.json ] || $p --size 640 360 --grid 4 4 --mesh-colours \
      --out $o/tower_probe_s19_640_4x4_skin.json
  [ -d "$bb/tiny-sim-depth-bal-640" ] || "${pre[@]}" --out "$bb/tiny-sim-depth-bal-640" --minutes 60 --size 640 360 \
      --grid 4 4 --depth-data $depth
  [ -f $o/tower_probe_s19_bal640_640_4x4.json ] || $p --backbone "$bb/tiny-sim-depth-bal-640" --size 640 360 --grid 4 4 \
      --out $o/tower_probe_s19_bal640_640_4x4.json
  [ -d "$bb/tiny-sim-depth-bal-skin-640" ] || "${pre[@]}" --out "$bb/tiny-sim-depth-bal-skin-640" --minutes 60 \
      --size 640 360 --grid 4 4 --mesh-colours --depth-data $depth
  [ -f $o/tower_probe_s19_balskin640_640_4x4_skin.json ] || $p --backbone "$bb/tiny-sim-depth-bal-skin-640" --size 640 360 \
      --grid 4 4 --mesh-colours --out $o/tower_probe_s19_balskin640_640_4x4_skin.json
  [ -d "$bb/tiny-sim-depth-bal-div" ] || "${pre[@]}" --out "$bb/tiny-sim-depth-bal-div" --minutes 40 --views 29 \
      --worlds $w --depth-data $depth
  [ -f $o/tower_probe_s19_baldiv_320_2x2.json ] || $p --backbone "$bb/tiny-sim-depth-bal-div" \
      --out $o/tower_probe_s19_baldiv_320_2x2.json
}
# Session 19: grounding_skin on the tower pretrained on such renders (tiny-sim-depth-bal-skin, session 18: people read
# as some person in 0.62 of their tokens against the shipped tower's 0.55): does a tower that sees people help the adapter?
grounding_skin_tower() {
  local out="$RUNS/train/grounding-skin-tower" data="$RUNS/grounding_data2_skin" init="$RUNS/init/grounding-on-bal-skin"
  local tower="$RUNS/backbones/tiny-sim-depth-bal-skin"
  # the tower as session 18 pretrained it (the same as --mesh-colours, docs/grounding.md "Measured (session 18)")
  [ -d "$tower" ] || "$DL" model pretrain-tiny --backbone "$TINY_SIM_DEPTH" --out "$tower" --minutes 40 --max-steps 1885 \
      --class-weighting sqrt_inverse --mesh-colours --depth-data $(WORLDS= data_dirs | tr " " "\n" | sort)
  # the shipped adapter's weights, its config naming the new tower (the tower's shapes are the same; a checkpoint
  # refuses to load onto a backbone other than the one it names)
  [ -d "$init" ] || { mkdir -p "$init" && cp "$SESSION8_GROUNDING"/* "$init/" && .venv/bin/python -c "import json, sys
p = sys.argv[1] + '/config.json'; c = json.load(open(p)); c['backbone'] = sys.argv[2]
open(p, 'w').write(json.dumps(c, indent=2))" "$init" "$tower"; }
  [ -d "$out/best" ] || train_grounding_more "$out" 40 --data "$data/train" --val-data "$data/val" --lr 3e-4 \
      --init-from "$init" --backbone "$tower"
}

grounding_more_2() {  # session 6, measured after the pair shipped (not shipped): a copy of grounding-more resumed
  # for 22 more minutes (the plateau schedule cut the rate to 1.5e-4 in its second epoch)
  local out="$RUNS/train/grounding-more-2"
  [ -d "$out" ] || { mkdir -p "$out" && cp -r "$RUNS/train/grounding-more/"{last,best,metrics.csv} "$out/"; }
  resume_grounding_once "$out" 22
}

grounding_more_3() {  # session 7: a third view set (14 more worlds, half of them offices, office answers being the
  # weakest) and 90 more minutes, from grounding-more-2's best epoch at 3e-4
  local more="$RUNS/grounding_data4" out="$RUNS/train/grounding-more-3"
  [ -d "$more/train" ] || "$DL" grounding collect --worlds office:9 office:10 office:11 office:12 office:13 office:14 \
      office:15 campus:9 campus:10 campus:11 indoor:7 indoor:8 indoor:9 warehouse:3 --out "$more" --views 250 \
      --size 320 180 --seed 17 --paraphrase-split
  [ -d "$out/best" ] || train_grounding_more "$out" 90 --data "$RUNS/grounding_data2/train" "$RUNS/grounding_data3/train" \
      "$more/train" --lr 3e-4 --init-from "$RUNS/train/grounding-more-2/best"
}

grounding_more_4() {  # session 7, measured after the pair shipped: the shipped adapter 22 more minutes at 1e-4
  local out="$RUNS/train/grounding-more-4"
  [ -d "$out/best" ] || train_grounding_more "$out" 22 --data "$RUNS/grounding_data2/train" "$RUNS/grounding_data3/train" \
      "$RUNS/grounding_data4/train" --lr 1e-4 --init-from "$RUNS/train/grounding-more-3/best"
}

grounding_more_5() {  # session 8: a fourth view set (14 more worlds, 9 of them offices: office answers are still the
  # weakest) and 80 more minutes, from the shipped grounding-more-3's best epoch at 3e-4
  local more="$RUNS/grounding_data5" out="$RUNS/train/grounding-more-5"
  [ -d "$more/train" ] || "$DL" grounding collect --worlds office:16 office:17 office:18 office:19 office:20 office:21 \
      office:22 office:23 office:24 campus:12 campus:13 indoor:10 indoor:11 warehouse:4 --out "$more" --views 250 \
      --size 320 180 --seed 19 --paraphrase-split
  [ -d "$out/best" ] || train_grounding_more "$out" 80 --data "$RUNS/grounding_data2/train" "$RUNS/grounding_data3/train" \
      "$RUNS/grounding_data4/train" "$more/train" --lr 3e-4 --init-from "$RUNS/train/grounding-more-3/best"
}

grounding_more_6() {  # session 9: a fifth view set (14 more worlds, 9 offices) and 60 more minutes from the shipped
  # grounding-more-5's best epoch at 3e-4, with the first view set replayed (the second to fourth were not re-collected)
  local more="$RUNS/grounding_data6" out="$RUNS/train/grounding-more-6"
  [ -d "$more/train" ] || "$DL" grounding collect --worlds office:25 office:26 office:27 office:28 office:29 office:30 \
      office:31 office:32 office:33 campus:14 campus:15 indoor:12 indoor:13 warehouse:5 --out "$more" --views 250 \
      --size 320 180 --seed 23 --paraphrase-split
  [ -d "$out/best" ] || train_grounding_more "$out" 60 --data "$RUNS/grounding_data2/train" "$more/train" --lr 3e-4 \
      --init-from "${GROUNDING_INIT:-$RUNS/train/grounding-more-5/best}"
}
grounding_query_first() {  # session 10: the control of grounding_more_6 (same init, data, rate, 60 minutes) with the
  # query before the image in the prompt (--prompt-order query_first: every image token can attend to the query)
  local out="$RUNS/train/grounding-query-first"
  [ -d "$out/best" ] || train_grounding_more "$out" 60 --data "$RUNS/grounding_data2/train" "$RUNS/grounding_data6/train" \
      --lr 3e-4 --prompt-order query_first --init-from "${GROUNDING_INIT:-$RUNS/train/grounding-more-5/best}"
}

grounding_places() {  # session 11: the delivery query ("person sitting at the desk") was 72 of 13,000 training samples
  # and 1 of the held-out 1,762, against ~1,300 "desk" queries: the adapter boxed the desk (0 of 40 on realworld-check).
  # A view set of 12 new offices with queries that name a place drawn 6x as often, held-out views of 3 new offices
  # drawn the same way (the place-query measure), and 60 minutes from the shipped adapter (named by its backbone: the
  # package's tiny-sim-depth, as --init-from requires) on it with the first and
  # fifth view sets replayed, at 3e-4
  local more="$RUNS/grounding_places" out="$RUNS/train/grounding-places"
  [ -d "$more/train" ] || "$DL" grounding collect --worlds $(for i in $(seq 34 45); do printf 'office:%s ' "$i"; done) \
      --val-worlds office:901 office:902 office:903 --out "$more" --views 250 --size 320 180 --seed 29 \
      --paraphrase-split --relation-weight 6
  [ -d "$out/best" ] || train_grounding_more "$out" "${GROUNDING_MINUTES:-60}" --data "$RUNS/grounding_data2/train" \
      "$RUNS/grounding_data6/train" "$more/train" --lr 3e-4 --backbone tiny-sim-depth \
      --init-from "${GROUNDING_PLACES_INIT:-$RUNS/train/grounding-more-5/best}"
}
grounding_places_2() {  # session 11: does the place-query accuracy keep rising? 30 more minutes from grounding-places/last
  # on the place view set and the fifth view set only, at 1e-4
  local out="$RUNS/train/grounding-places-2"
  [ -d "$out/best" ] || train_grounding_more "$out" 30 --data "$RUNS/grounding_places/train" \
      "$RUNS/grounding_data6/train" --lr 1e-4 --backbone tiny-sim-depth \
      --init-from "$RUNS/train/grounding-places/last"
}
# Session 12: the shipped planning adapter's plans re-optimised at run time on the cost map of their own depth image
# (`refine[OPTIONS]:SPEC`, dearllava.refine; no training). Variants are chosen on val-large only, then checked once.
# The planning adapter shipped now (since session 24: planning-new5). Steps of earlier sessions that start from or measure
# "the shipped adapter" meant the one shipped then: for sessions 14-23 that is $TOWER_PLANNING (PLANNING_INIT= where a
# step takes it)
SHIPPED_PLANNING=src/dearllava/assets/checkpoints/planning
# The sweep's variants are overrides of the settings it started from (every plan re-optimised, the network's fear,
# 30 iterations, the straight start on, the training maps' radius), not of RefineConfig's present defaults.
REFINE_SWEEP_BASE="trigger=always,fear=net,iterations=30,straight_start=true,fit_footprint=false"
REFINE_VARIANTS=("plain" "straight_start=false,trigger=obstacle" "straight_start=false,trigger=obstacle,fear=min"
  "straight_start=false,trigger=obstacle,lateral_offsets=1/2.5" "trigger=obstacle,fear=min" "fear=min"
  "straight_start=false,fear=min" "straight_start=false,trigger=obstacle,fear=min,iterations=60"
  "straight_start=false,trigger=obstacle,fear=local" "straight_start=false,trigger=obstacle,fear=min,iterations=100"
  "straight_start=false,trigger=obstacle,fear=min,iterations=60,lateral_offsets=1/2.5")
refine_straight() {  # the control: the straight line refined the same way (no network)
  [ -f "$RUNS/eval/val-large-refine/refine_straight/results.json" ] || "$DL" eval --planner refine:straight \
      --scenario val-large --image-scale 0.5 --out "$RUNS/eval/val-large-refine/refine_straight"
  [ -f "$RUNS/eval/paper/refine-straight/results.json" ] || "$DL" eval --planner refine:straight --scenario paper \
      --image-scale 0.5 --out "$RUNS/eval/paper/refine-straight"
}
# The variant chosen on val-large (straight_start=false,trigger=obstacle,fear=min,iterations=60) is RefineConfig's
# default, with fit_footprint (the Hunter SE's own radius in the local map, chosen on the Hunter's val-large below).
REFINE="${REFINE:-}"
refine_label() { [ "$1" = plain ] && echo plain || echo "$1" | tr -c 'a-z0-9=\n' _; }
refine_spec() { [ "$1" = plain ] && echo "vlm:$SHIPPED_PLANNING" || echo "refine[$1]:vlm:$SHIPPED_PLANNING"; }
refine_sweep() {  # every variant on the 96-episode val-large suite (a later KEY=VALUE overrides an earlier one)
  for o in "${REFINE_VARIANTS[@]}"; do
    local out="$RUNS/eval/val-large-refine/$(refine_label "$o")" spec
    spec=$(refine_spec "$o"); [ "$o" = plain ] || spec=$(refine_spec "$REFINE_SWEEP_BASE,$o")
    [ -f "$out/results.json" ] || "$DL" eval --planner "$spec" --scenario val-large --batch-episodes 8 \
        --image-scale 0.5 --out "$out"
  done
}
refine_hunter_sweep() {  # the local map's inflation for the Hunter SE (0.4 m: the training maps'; 0.6 m: its
  # circumscribed radius, what fit_footprint gives), on val-large with the Hunter and on realworld-check
  for r in 0.4 0.5 0.6; do
    local o="straight_start=false,trigger=obstacle,fear=min,iterations=60,fit_footprint=false,robot_radius=$r"
    [ -f "$RUNS/eval/val-large-hunter-refine/r$r/results.json" ] || "$DL" eval --planner "$(refine_spec "$o")" \
        --scenario val-large --robot hunter --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/val-large-hunter-refine/r$r"
    [ -f "$RUNS/eval/realworld-check-refine-r$r/realworld-check.json" ] || "$DL" navigate --suite realworld-check \
        --refine "$o" --out "$RUNS/eval/realworld-check-refine-r$r"
  done
}
refine_check() {  # the chosen variant on val-check (the plain adapter's: val-check/planning-balanced-long-2),
  # paper (point, Hunter SE) and the loss gap
  [ -f "$RUNS/eval/val-check/planning-refine/results.json" ] || "$DL" eval --planner "$(refine_spec "$REFINE")" \
      --scenario val-check --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/val-check/planning-refine"
  [ -f "$RUNS/eval/paper/planning-refine/results.json" ] || "$DL" eval --planner "$(refine_spec "$REFINE")" \
      --scenario paper --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper/planning-refine"
  [ -f "$RUNS/eval/paper_hunter/planning-refine/results.json" ] || "$DL" eval --planner "$(refine_spec "$REFINE")" \
      --scenario paper --robot hunter --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/paper_hunter/planning-refine"
  [ -f "$RUNS/eval/loss_gap/planning-refine.json" ] || "$DL" loss-gap --planner "$(refine_spec "$REFINE")" \
      --data "$RUNS"/data_unseen/* --out "$RUNS/eval/loss_gap/planning-refine.json"
}
refine_realworld() {  # the shipped agent with refined plans on the realworld and realworld-check suites
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-refine/$suite.json" ] || "$DL" navigate --suite "$suite" --refine "$REFINE" \
        --traces --out "$RUNS/eval/$suite-refine"
  done
}
office_subset() {  # src dst: the office samples of a sample folder (images hard-linked: the reader takes no links out)
  [ -f "$2/samples.jsonl" ] && return
  mkdir -p "$2" && cp -al "$1/images" "$2/images" && cp "$1/meta.json" "$2/"
  .venv/bin/python -c 'import json, sys
with open(sys.argv[2], "w") as out:
    for line in open(sys.argv[1]):
        if json.loads(line)["world"].startswith("office"):
            out.write(line)' "$1/samples.jsonl" "$2/samples.jsonl"
}
grounding_grid() {  # session 8: is a finer Any-Res grid the lever for small office targets? One epoch on the fourth
  # view set's office samples from the shipped adapter, at its 2x2 grid and at 2x3; 198 held-out office samples
  office_subset "$RUNS/grounding_data5/train" "$RUNS/grounding_office5/train"
  office_subset "$RUNS/grounding_data2/val" "$RUNS/grounding_office5/val"
  for g in "2 2" "2 3"; do
    local out="$RUNS/train/grounding-grid${g/ /x}"
    [ -f "$out/metrics.json" ] || "$DL" train --planner grounding --backbone "$TINY_SIM_DEPTH" \
        --data "$RUNS/grounding_office5/train" --val-data "$RUNS/grounding_office5/val" --out "$out" --epochs 1 \
        --batch-size 8 --lr 3e-4 --max-minutes 12 --init-from "$RUNS/train/grounding-more-3/best" --eval-limit 198 \
        --max-val-steps 10 --num-workers 0 --seed 0 --cpu --no-progress --grid $g
  done
}

grounding_lm256() {  # session 5: is the language model the cap? The same grounding run on a tiny backbone whose
  # language model is 2 x 256 wide (tiny-sim-depth's vision tower copied in, projector random)
  local bb="$RUNS/backbones/tiny-sim-depth-lm256" data="$RUNS/grounding_data2"
  [ -f "$bb/config.json" ] || "$DL" model build-tiny --out "$bb" --text-hidden 256 --text-heads 8 --text-intermediate 1024 \
      --vision-from "$TINY_SIM_DEPTH"
  [ -d "$RUNS/train/grounding-lm256/best" ] || "$DL" train --planner grounding --backbone "$bb" \
      --data "$data/train" --val-data "$data/val" --out "$RUNS/train/grounding-lm256" --epochs 40 --batch-size 8 \
      --lr 1e-3 --patience 4 --max-minutes 45 --seed 0 --cpu
}

# Session 13: test-time views of the grounding adapter (no training) and a Hunter SE that may back up.
# The grounding adapter shipped from session 8 to 19 (grounding-more-5/best), which the steps below and those above that
# name it start from or pair with. Since session 20 the package holds another, so it is taken from the commit that
# shipped it.
SESSION8_GROUNDING="$RUNS/grounding-s8"
[ -f "$SESSION8_GROUNDING/adapter_model.safetensors" ] || { mkdir -p "$SESSION8_GROUNDING" && git archive 4dcab3d \
    src/dearllava/assets/checkpoints/grounding | tar -x --strip-components=5 -C "$SESSION8_GROUNDING"; } \
    || echo "warning: no git history here, so no session-8 grounding adapter in $SESSION8_GROUNDING" >&2
test_time_grounding() {  # the shipped adapter on the held-out set and the place set: one view, the view + its
  # mirror (boxes averaged where they agree), both and the view shifted 8 px left and right (the agent's default
  # since session 13), and a zoomed second look
  local gd="docs/results/grounding"
  for set in "grounding_data2/val:heldout" "grounding_places/val:places_val"; do
    local data="$RUNS/${set%%:*}" name="${set##*:}"
    [ -f "$RUNS/eval/grounding/shipped_${name}.json" ] || "$DL" grounding eval --checkpoint "$SESSION8_GROUNDING" \
        --data "$data" --out "$RUNS/eval/grounding/shipped_${name}.json"
    for view in "mirror:--mirror" "zoom:--zoom" "views4:--mirror --view-shift 8"; do
      # shellcheck disable=SC2086  # the flags are words
      [ -f "$RUNS/eval/grounding/shipped_${view%%:*}_${name}.json" ] || "$DL" grounding eval \
          --checkpoint "$SESSION8_GROUNDING" --data "$data" ${view#*:} --out "$RUNS/eval/grounding/shipped_${view%%:*}_${name}.json"
    done
  done
  mkdir -p "$gd" && cp "$RUNS"/eval/grounding/shipped_*.json "$gd/"
}
agent_session13() {  # the agent on both agent suites: the goal kept clear of what the depth image shows, that
  # and the mirrored view, both and the view shifted 8 px left and right (views4: the agent's defaults since session
  # 13), and the mirrored view alone (the session-12 agent: --no-goal-clearance --no-mirror --view-shift 0)
  local variant flags
  for suite in realworld realworld-check; do
    for variant in "clearance:--no-mirror --view-shift 0" "clearance-mirror:--view-shift 0" \
        "mirror:--no-goal-clearance --view-shift 0" "views4:"; do
      flags=${variant#*:}
      # shellcheck disable=SC2086  # the flags are words
      [ -f "$RUNS/eval/$suite-${variant%%:*}/$suite.json" ] || "$DL" navigate --suite "$suite" $flags \
          --out "$RUNS/eval/$suite-${variant%%:*}"
    done
  done
}
places_2_agent() {  # session 13: grounding_places + grounding_places_2 retrained (with
  # GROUNDING_PLACES_INIT=src/dearllava/assets/checkpoints/grounding, the shipped grounding-more-5/best), checked with
  # the session-13 agent
  local root="$RUNS/checkpoints-places-2"
  [ -d "$root/grounding" ] || { mkdir -p "$root" && cp -r "$SHIPPED_PLANNING" "$root/planning" \
      && cp -r "$RUNS/train/grounding-places-2/best" "$root/grounding"; }
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-places2/$suite.json" ] || "$DL" navigate --suite "$suite" --checkpoint "$root" \
        --view-shift 0 --out "$RUNS/eval/$suite-places2"
  done
  for set in "grounding_data2/val:heldout" "grounding_places/val:places_val"; do
    [ -f "$RUNS/eval/grounding/places2_${set##*:}.json" ] || "$DL" grounding eval --checkpoint \
        "$RUNS/train/grounding-places-2/best" --data "$RUNS/${set%%:*}" --out "$RUNS/eval/grounding/places2_${set##*:}.json"
  done
}
views_session14() {  # session 14: the view and its mirror each shifted 8 px (six views), boxes fused by consensus
  # (the box most views agree with), on the held-out and place sets, four views by consensus on the place set, and
  # both in the agent on both agent suites (the offline choice of the rule: docs/grounding.md)
  local out="$RUNS/eval/grounding"
  [ -f "$out/shipped_views6c_heldout.json" ] || "$DL" grounding eval --checkpoint "$SESSION8_GROUNDING" \
      --data "$RUNS/grounding_data2/val" --mirror --view-shift 8 --shift-mirror --fuse consensus --out "$out/shipped_views6c_heldout.json"
  [ -f "$out/shipped_views6c_places_val.json" ] || "$DL" grounding eval --checkpoint "$SESSION8_GROUNDING" \
      --data "$RUNS/grounding_places/val" --mirror --view-shift 8 --shift-mirror --fuse consensus --out "$out/shipped_views6c_places_val.json"
  [ -f "$out/shipped_views4c_places_val.json" ] || "$DL" grounding eval --checkpoint "$SESSION8_GROUNDING" \
      --data "$RUNS/grounding_places/val" --mirror --view-shift 8 --fuse consensus --out "$out/shipped_views4c_places_val.json"
  for suite in realworld realworld-check; do
    [ -f "$RUNS/eval/$suite-views6c/$suite.json" ] || "$DL" navigate --suite "$suite" --shift-mirror --fuse consensus \
        --out "$RUNS/eval/$suite-views6c"
    [ -f "$RUNS/eval/$suite-views4c/$suite.json" ] || "$DL" navigate --suite "$suite" --fuse consensus \
        --out "$RUNS/eval/$suite-views4c"
  done
}
reverse_hunter() {  # the Hunter SE allowed to back up (--reverse-speed 0.3): the geodesic oracle on paper, the
  # refined shipped planner on val-large (each against its forward-only run)
  [ -f "$RUNS/eval/paper_hunter/oracle-reverse/results.json" ] || "$DL" eval --planner oracle --scenario paper \
      --robot hunter --reverse-speed 0.3 --workers 2 --out "$RUNS/eval/paper_hunter/oracle-reverse"
  local v
  for v in "rev0:0:behind_or_sharp" "rev0.3:0.3:behind_or_sharp" "rev0.3_behind:0.3:behind"; do
    local label rev on
    IFS=: read -r label rev on <<< "$v"
    [ -f "$RUNS/eval/val-large-hunter-reverse/$label/results.json" ] || "$DL" eval \
        --planner "refine:vlm:$SHIPPED_PLANNING" --scenario val-large --robot hunter --reverse-speed "$rev" \
        --reverse-on "$on" --batch-episodes 8 --image-scale 0.5 --out "$RUNS/eval/val-large-hunter-reverse/$label"
  done
}

# The shipped pair (src/dearllava/assets/checkpoints): the runs whose best/ the `checkpoints` step copies
PLANNING_RUN="${PLANNING_RUN:-planning-tower}"  # session 14 (10: planning-balanced-long-2, 8: planning-extra, 7: planning-more, 6: planning-depth-distill-36)
GROUNDING_RUN="${GROUNDING_RUN:-grounding-augment-more2}"   # session 21 (20: grounding-augment-more, 8: grounding-more-5, 7: grounding-more-3, 6: grounding-more)
PREVIOUS_PLANNING_RUN="${PREVIOUS_PLANNING_RUN:-planning-balanced-long-2}"  # the adapter it replaced (its val-large score is recorded)
checkpoints() {  # the agent's checkpoint root (what src/dearllava/assets/checkpoints holds):
  # planning = $PLANNING_RUN's best epoch on the 96-episode val-large suite (the trainer's selection.json, plus
  # the session-5 adapter's val-large score it beat), grounding = $GROUNDING_RUN's best epoch; both name their
  # backbone by the `tiny-sim-depth` alias when the backbone they were trained on is the shipped one (else by
  # its path).
  rm -rf "$RUNS/checkpoints" && mkdir -p "$RUNS/checkpoints"
  cp -r "$RUNS/train/$PLANNING_RUN/best" "$RUNS/checkpoints/planning"
  local vl="$RUNS/eval/val-large" old=planning-depth-distill-24-last  # the session-5 adapter
  [ -f "$vl/$old/results.json" ] || "$DL" eval --planner "vlm:$RUNS/train/planning-depth-distill-24/last" \
      --scenario val-large --batch-episodes 8 --image-scale 0.5 --out "$vl/$old"
  .venv/bin/python - "$vl/$old/results.json" "$RUNS/checkpoints/planning/selection.json" <<'PY'
import json, sys
old = json.load(open(sys.argv[1]))["summary"]
rec = json.load(open(sys.argv[2]))
rec["compared_with"] = {"checkpoint": "runs/cpu/train/planning-depth-distill-24/last (epoch 24, session 5's adapter)",
                        "score": old["spl"],
                        "how": "dearllava eval --planner vlm:CKPT --scenario val-large --batch-episodes 8 --image-scale 0.5"}
json.dump(rec, open(sys.argv[2], "w"), indent=2)
PY
  local prev="$RUNS/train/$PREVIOUS_PLANNING_RUN/best/selection.json"  # the adapter it replaced, same suite
  [ "$PLANNING_RUN" = "$PREVIOUS_PLANNING_RUN" ] || [ ! -f "$prev" ] || .venv/bin/python - "$prev" \
      "$RUNS/checkpoints/planning/selection.json" "$PREVIOUS_PLANNING_RUN" <<'PY'
import json, sys
prev = json.load(open(sys.argv[1]))
rec = json.load(open(sys.argv[2]))
rec["previous_adapter"] = {"checkpoint": f"runs/cpu/train/{sys.argv[3]}/best (epoch {prev.get('epoch', '?')})",
                           "score": prev["score"], "suite": prev["selector"]["suite"]}
json.dump(rec, open(sys.argv[2], "w"), indent=2)
PY
  local vc="$RUNS/eval/val-check"  # the independent check of the choice (session 9 on), when it was run
  [ ! -f "$vc/$PLANNING_RUN/results.json" ] || [ ! -f "$vc/$PREVIOUS_PLANNING_RUN/results.json" ] || \
      .venv/bin/python - "$vc" "$RUNS/checkpoints/planning/selection.json" "$PLANNING_RUN" "$PREVIOUS_PLANNING_RUN" <<'PY'
import json, sys
vc, path, new, prev = sys.argv[1:]
rec = json.load(open(path))
rec["checked_on"] = {"suite": "val-check", "episodes": 192,
                     "score": json.load(open(f"{vc}/{new}/results.json"))["summary"]["spl"],
                     "previous_adapter_score": json.load(open(f"{vc}/{prev}/results.json"))["summary"]["spl"],
                     "how": "dearllava eval --planner vlm:CKPT --scenario val-check --workers 2 --batch-episodes 8 --image-scale 0.5"}
json.dump(rec, open(path, "w"), indent=2)
PY
  cp -r "$RUNS/train/$GROUNDING_RUN/best" "$RUNS/checkpoints/grounding"
  rm -f "$RUNS/checkpoints"/*/trainer_state.pt
  if cmp -s "$TINY_SIM_DEPTH/model.safetensors" src/dearllava/assets/tiny-sim-depth-llava-next/model.safetensors; then
    # (the path as the run saved it: relative, or absolute when RUNS was)
    grep -rl --include='*config.json' "$TINY_SIM_DEPTH\"" "$RUNS/checkpoints" \
        | xargs -r sed -i "s#\"[^\"]*$TINY_SIM_DEPTH\"#\"tiny-sim-depth\"#g"
  fi
  # the data and init folders the runs recorded, relative to the repository (an absolute RUNS wrote them absolute)
  grep -rl --include='*.json' "$PWD/" "$RUNS/checkpoints" | xargs -r sed -i "s#$PWD/##g"
  echo "[checkpoints] $RUNS/checkpoints (copy to src/dearllava/assets/checkpoints to ship them)"
}

eval_paper() {
  for p in oracle straight; do
    "$DL" eval --planner "$p" --scenario paper --workers 2 --out "$RUNS/eval/paper/$p"
  done
  for label in iplanner vlm vlm-mean vlm-rgb vlm-sim; do
    [ -d "$RUNS/train/$label/last" ] || continue
    kind=vlm; [ "$label" = iplanner ] && kind=iplanner
    "$DL" eval --planner "$kind:$RUNS/train/$label/last" --scenario paper --workers 2 --image-scale "$SCALE" \
        --out "$RUNS/eval/paper/$label"
  done
}

eval_realworld() {
  "$DL" navigate --suite realworld --checkpoint "$RUNS/checkpoints" --traces --out "$RUNS/eval/realworld"
}

evaluate_planning() { bash scripts/evaluate_planning.sh planning-sim planning-sim-labelfree; }

results() { "$DL" results --runs "$RUNS" --out docs/RESULTS.md --figures docs/results; }

steps=("$@")
[ ${#steps[@]} -gt 0 ] || steps=(collect train_iplanner train_vlm train_vlm_mean train_vlm_rgb pretrain_tiny train_vlm_sim train_planning_sim train_planning_sim_labelfree pretrain_tiny_depth train_planning_depth train_planning_depth_distill train_planning_depth_distill_16 train_planning_depth_distill_24 train_planning_depth_distill_36 train_iplanner_recipe grounding grounding_depth grounding_more checkpoints eval_paper evaluate_planning eval_realworld results)
for s in "${steps[@]}"; do echo "== $s"; "$s"; done
