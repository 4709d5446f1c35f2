#!/usr/bin/env bash
# A training round of the three shipped networks on this machine's CPU, resumable: the datagen roots are
# finalized and slimmed (only new targets are written), then TARGO-Net lite and GIGA train side by side (one
# core each) and VGN after them (both cores, bf16). Each network starts from its shipped checkpoint; run
# again, each goes on from its resume file (on the same or a grown data set) up to EPOCHS in all.
#
#   bash scripts/cpu_round.sh OUT SLIM EPOCHS ROOT:SEED [ROOT:SEED ...]
#   e.g. nohup bash scripts/cpu_round.sh /work/ck /work/data/slim5 2 /work/data/s3:3 /work/data/s4:4 > round.log 2>&1 &
#
# VGN_BESIDE=1 trains VGN (one thread) beside the other two instead of after them (on two).
# TRAIN_OPTS (split on spaces) go last to every `targo train grasp`, e.g. "--max-steps 1 --validation-scenes 1"
# for a rehearsal. OUT gets <name>.pt (the best epoch by the planner in the loop), its metrics CSV and .rrd, and the resume
# file; copy the .pt and .grasp.metrics.csv into checkpoints/ to ship them.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 4 ] || { echo "usage: $0 OUT SLIM EPOCHS ROOT:SEED [ROOT:SEED ...]" >&2; exit 2; }
OUT=$1 SLIM=$2 EPOCHS=$3
shift 3
TARGO=${TARGO:-.venv/bin/targo}
PY=${PY:-.venv/bin/python}
export PYTHONUNBUFFERED=1
roots=()
for spec in "$@"; do
  root=${spec%:*} seed=${spec##*:}
  "$PY" -c "import sys; from targo.models.learning.datagen import finalize; print(finalize(sys.argv[1], int(sys.argv[2])))" "$root" "$seed"
  roots+=("$root")
done
"$TARGO" dataset slim "${roots[@]}" --out "$SLIM"
mkdir -p "$OUT"

train() {  # model, file name, threads, extra options
  local model=$1 name=$2 threads=$3 start=()
  shift 3
  if [ -f "$OUT/$name.resume.pt" ]; then
    start=(--resume)
  else  # a start over (one cut off before its first epoch ended leaves metrics rows: they go)
    rm -f "$OUT/$name.grasp.metrics.csv" "$OUT/$name.grasp.metrics.rrd"
    if [ "$model" = targo-net ]; then
      cp "checkpoints/$name.pt" "$OUT/$name.pt"  # TARGO-Net trains its grasp network in the file it writes
    else
      start=(--init "checkpoints/$name.pt")
    fi
  fi
  "$TARGO" train grasp --model "$model" --data "$SLIM" --out "$OUT/$name.pt" --epochs "$EPOCHS" --batch 8 \
    --queries 64 --threads "$threads" --validation-scenes 24 --occlusion-balance 0.5 --lr 1e-4 "${start[@]}" "$@" ${TRAIN_OPTS:-} \
    > "$OUT/$name.log" 2>&1
}

train targo-net targo-net-lite 1 &
tn=$!
train giga giga 1 &
gi=$!
status=0
if [ "${VGN_BESIDE:-0}" = 1 ]; then  # all three at once, one thread each: no core idles while one finishes
  train vgn vgn 1 --precision bf16 || status=$?
fi
wait $tn || status=$?
wait $gi || status=$?
if [ "${VGN_BESIDE:-0}" != 1 ]; then
  train vgn vgn 2 --precision bf16 || status=$?
fi
ls -l "$OUT"
exit $status
