#!/usr/bin/env bash
# The paper comparison's training round on this machine's CPU: every network on the same data root, in
# queues side by side (two by default) on one thread each (two one-thread trainings get more done on 2 cores than one on
# two threads), each network selected on one planner-in-the-loop validation (VALIDATION_SCENES fixed scenes
# of training objects; 66 give at least 300 cases: 64 gave 298), resumable: run again, each network goes on
# from its resume file up to EPOCHS (an epoch cut off from its last save, every 10 minutes), and one already
# trained to EPOCHS is skipped (so EPOCHS=1 gives every network a full pass first, and the same command with
# EPOCHS=2 a second). The grid networks read a slim copy of the root, GIGA-HR and the edge networks the full
# root (its depth images).
#
#   bash scripts/comparison_round.sh OUT ROOT SEED EPOCHS
#   e.g. nohup bash scripts/comparison_round.sh /work/round /work/data/s6 6 1 > round.log 2>&1 &
#
# NETWORKS (default below) names the networks in the order they are taken up, any of targo-net-lite
# targo-net-no-sc giga giga-hr vgn vn-edge-grasp edge-grasp targo-net-faithful; QUEUES (default 2) trainings
# run side by side, each taking the next network not yet taken when its last one ends, THREADS (default 1)
# torch threads each.
# The faithful TARGO-Net's grasp network trains FAITHFUL_EPOCHS (default 4) epochs of FAITHFUL_STEPS (500) steps,
# each validated: at about 18 s a step beside another training, a whole pass would take 17 hours.
# TRAIN_OPTS (split on spaces) go last to every `targo train`, e.g. "--max-steps 1" for a rehearsal. OUT gets <name>.pt, its logs, metrics and resume file.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 4 ] || { echo "usage: $0 OUT ROOT SEED EPOCHS" >&2; exit 2; }
OUT=$1 ROOT=$2 SEED=$3 EPOCHS=$4
TARGO=${TARGO:-.venv/bin/targo}
PY=${PY:-.venv/bin/python}
VALIDATION_SCENES=${VALIDATION_SCENES:-66}
# the grid networks first (a pass of 1.5 to 3 hours each on one thread), then the edge networks and the
# faithful TARGO-Net (8 to 12 hours each), VN-EdgeGraspNet before EdgeGraspNet: it has no trained file yet
NETWORKS=${NETWORKS:-"targo-net-lite targo-net-no-sc giga vgn giga-hr vn-edge-grasp edge-grasp targo-net-faithful"}
QUEUES=${QUEUES:-2}
THREADS=${THREADS:-1}
export PYTHONUNBUFFERED=1
"$PY" -c "import sys; from targo.models.learning.datagen import finalize; print(finalize(sys.argv[1], int(sys.argv[2])))" "$ROOT" "$SEED"
SLIM="$ROOT.slim"
"$TARGO" dataset slim "$ROOT" --out "$SLIM"
mkdir -p "$OUT"

# where a network without a shipped file of its own starts: the file whose tensors cover its (`--init`), so
# the ablation and GIGA-HR start where TARGO-Net lite and GIGA stand
declare -A START=([targo-net-no-sc]=checkpoints/targo-net-lite.pt [giga-hr]=checkpoints/giga.pt)
[ -f checkpoints/giga-hr.pt ] && START[giga-hr]=checkpoints/giga-hr.pt

train() {  # name, then `targo train grasp` options
  local name=$1 start=()
  shift
  [ -f "$OUT/$name.done-$EPOCHS" ] && return 0
  local from=${START[$name]:-checkpoints/$name.pt}
  if [ -f "$OUT/$name.resume.pt" ] || [ -f "$OUT/$name.partial.pt" ]; then  # a whole epoch, or one cut off
    start=(--resume)
  elif [ -f "$from" ]; then
    case $name in targo-net-lite | targo-net-faithful) cp "$from" "$OUT/$name.pt" ;; *) start=(--init "$from") ;; esac
  fi
  "$TARGO" train grasp --out "$OUT/$name.pt" --epochs "$EPOCHS" --batch 8 --queries 64 --threads "$THREADS" \
    --validation-scenes "$VALIDATION_SCENES" --occlusion-balance 0.5 "${start[@]}" "$@" ${TRAIN_OPTS:-} \
    >> "$OUT/$name.log" 2>&1 || return 1
  touch "$OUT/$name.done-$EPOCHS"
}

one() {  # one network of the round
  local name=$1
  case $name in
    targo-net-lite) train "$name" --model targo-net --config lite --data "$SLIM" --lr 1e-4 ;;
    targo-net-no-sc) train "$name" --model targo-net --config lite-no-sc --data "$SLIM" ;;
    giga | vgn) train "$name" --model "$name" --data "$SLIM" --lr 1e-4 --precision "$([ "$name" = vgn ] && echo bf16 || echo fp32)" ;;
    giga-hr) train "$name" --model giga-hr --data "$ROOT" ;;
    edge-grasp | vn-edge-grasp) train "$name" --model "$name" --data "$ROOT" --precision bf16 ;;
    targo-net-faithful)  # the completion first; its resume file steps aside for the grasp network's
      if [ ! -f "$OUT/$name.completion.done" ]; then
        resume=(); { [ -f "$OUT/$name.resume.pt" ] || [ -f "$OUT/$name.partial.pt" ]; } && resume=(--resume)
        "$TARGO" train completion --config faithful --data "$SLIM" --out "$OUT/$name.pt" --epochs "$EPOCHS" \
          --threads "$THREADS" "${resume[@]}" ${TRAIN_OPTS:-} >> "$OUT/$name.log" 2>&1 || return 1
        mv "$OUT/$name.resume.pt" "$OUT/$name.completion.resume.pt"
        rm -f "$OUT/$name.partial.pt"
        touch "$OUT/$name.completion.done"
      fi
      # as far as the CPU allows: short epochs (FAITHFUL_STEPS steps each), each validated, so its curve
      # stands beside lite's whenever it stops (the last --epochs given wins)
      train "$name" --model targo-net --config faithful --data "$SLIM" --epochs "${FAITHFUL_EPOCHS:-4}" \
        --max-steps "${FAITHFUL_STEPS:-500}" ;;
    *) echo "unknown network $name" >&2; return 2 ;;
  esac
}

queue() {  # take the next network no queue has taken (mkdir is atomic) until none is left
  for name in $NETWORKS; do
    mkdir "$CLAIMS/$name" 2>/dev/null || continue
    one "$name" || { echo "$name failed: see $OUT/$name.log" >&2; return 1; }
  done
}

CLAIMS="$OUT/.taken"  # this run's claims; a run cut off leaves its networks to be taken up again
rm -rf "$CLAIMS"
mkdir -p "$CLAIMS"
pids=()
for _ in $(seq "$QUEUES"); do
  queue & pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
ls -l "$OUT"
exit $status
