#!/usr/bin/env bash
# The paper comparison's training round on this machine's CPU: every network on the same data root, one
# after another on both cores, each selected on one planner-in-the-loop validation (VALIDATION_SCENES fixed
# scenes of training objects; 64 give about 300 cases), resumable: run again, each network goes on from its
# resume file up to EPOCHS, and a finished one is skipped. The grid networks read a slim copy of the root,
# GIGA-HR and the edge networks the full root (its depth images).
#
#   bash scripts/comparison_round.sh OUT ROOT SEED EPOCHS
#   e.g. nohup bash scripts/comparison_round.sh /work/round /work/data/s6 6 3 > round.log 2>&1 &
#
# MODELS (default all): any of targo-net-lite targo-net-no-sc giga giga-hr vgn edge-grasp vn-edge-grasp
# targo-net-faithful. Networks with a shipped checkpoint start from it, the others from scratch (the
# faithful TARGO-Net trains its completion first). TRAIN_OPTS (split on spaces) go last to every `targo
# train`, e.g. "--max-steps 1" for a rehearsal. OUT gets <name>.pt, its logs, metrics and resume file.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 4 ] || { echo "usage: $0 OUT ROOT SEED EPOCHS" >&2; exit 2; }
OUT=$1 ROOT=$2 SEED=$3 EPOCHS=$4
TARGO=${TARGO:-.venv/bin/targo}
PY=${PY:-.venv/bin/python}
VALIDATION_SCENES=${VALIDATION_SCENES:-64}
MODELS=${MODELS:-"targo-net-lite targo-net-no-sc giga vgn giga-hr edge-grasp vn-edge-grasp targo-net-faithful"}
export PYTHONUNBUFFERED=1
"$PY" -c "import sys; from targo.models.learning.datagen import finalize; print(finalize(sys.argv[1], int(sys.argv[2])))" "$ROOT" "$SEED"
SLIM="$ROOT.slim"
"$TARGO" dataset slim "$ROOT" --out "$SLIM"
mkdir -p "$OUT"

train() {  # name, then `targo train grasp` options
  local name=$1 start=()
  shift
  [ -f "$OUT/$name.done" ] && return 0
  if [ -f "$OUT/$name.resume.pt" ]; then
    start=(--resume)
  elif [ -f "checkpoints/$name.pt" ]; then
    case $name in targo-net-*) cp "checkpoints/$name.pt" "$OUT/$name.pt" ;; *) start=(--init "checkpoints/$name.pt") ;; esac
  fi
  "$TARGO" train grasp --out "$OUT/$name.pt" --epochs "$EPOCHS" --batch 8 --queries 64 --threads 2 \
    --validation-scenes "$VALIDATION_SCENES" --occlusion-balance 0.5 "${start[@]}" "$@" ${TRAIN_OPTS:-} \
    >> "$OUT/$name.log" 2>&1
  touch "$OUT/$name.done"
}

for name in $MODELS; do
  case $name in
    targo-net-lite) train "$name" --model targo-net --config lite --data "$SLIM" --lr 1e-4 ;;
    targo-net-no-sc) train "$name" --model targo-net --config lite-no-sc --data "$SLIM" ;;
    giga | vgn) train "$name" --model "$name" --data "$SLIM" --lr 1e-4 --precision "$([ "$name" = vgn ] && echo bf16 || echo fp32)" ;;
    giga-hr) train "$name" --model giga-hr --data "$ROOT" ;;
    edge-grasp | vn-edge-grasp) train "$name" --model "$name" --data "$ROOT" --precision bf16 ;;
    targo-net-faithful)  # the completion first; its resume file steps aside for the grasp network's
      if [ ! -f "$OUT/$name.completion.done" ]; then
        resume=(); [ -f "$OUT/$name.resume.pt" ] && resume=(--resume)
        "$TARGO" train completion --config faithful --data "$SLIM" --out "$OUT/$name.pt" --epochs "$EPOCHS" \
          --threads 2 "${resume[@]}" ${TRAIN_OPTS:-} >> "$OUT/$name.log" 2>&1
        mv "$OUT/$name.resume.pt" "$OUT/$name.completion.resume.pt"
        touch "$OUT/$name.completion.done"
      fi
      train "$name" --model targo-net --config faithful --data "$SLIM" ;;
    *) echo "unknown network $name" >&2; exit 2 ;;
  esac
done
ls -l "$OUT"
