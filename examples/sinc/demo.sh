#!/usr/bin/env bash
# The learning path end to end on the ANFIS sinc benchmark:
# data -> fit -> check -> diff -> plot --compare -> export with rounding -> kill and resume.
#   bash examples/sinc/demo.sh [BIN] [OUT]      (BIN: where fuzzc and python live)
set -euo pipefail
BIN=${1:-.venv/bin}
OUT=${2:-build/sinc}
HERE=$(dirname "$0")
FIT=(--target z --epochs 300 --lr 0.1 --val-fraction 0 --checkpoint-every 10 -q)

"$BIN/python" "$HERE/make_data.py" "$OUT"
"$BIN/fuzzc" fit "$HERE/sinc.fz" "$OUT/train.csv" "${FIT[@]}" -o "$OUT/sinc.learned.fz"
"$BIN/fuzzc" check "$OUT/sinc.learned.fz"
"$BIN/fuzzc" diff "$HERE/sinc.fz" "$OUT/sinc.learned.fz"
"$BIN/fuzzc" plot "$HERE/sinc.fz" --compare "$OUT/sinc.learned.fz" -o "$OUT/mf.png"
"$BIN/fuzzc" export-learned "$OUT/sinc.learned.run" --digits 4 -o "$OUT/sinc.rounded.fz"

# Kill a fit with SIGKILL after its first checkpoint, resume it, compare with the unbroken run.
rm -rf "$OUT/killed.run" "$OUT/killed.fz"
"$BIN/fuzzc" fit "$HERE/sinc.fz" "$OUT/train.csv" "${FIT[@]}" -o "$OUT/killed.fz" &
PID=$!
while [ ! -f "$OUT/killed.run/last.pt" ]; do sleep 0.1; done
kill -9 "$PID"
wait "$PID" || echo "fit $PID killed"
"$BIN/fuzzc" fit "$HERE/sinc.fz" "$OUT/train.csv" "${FIT[@]}" -o "$OUT/killed.fz" --resume
cmp "$OUT/killed.fz" "$OUT/sinc.learned.fz" && echo "resumed fit is identical to the unbroken one"
