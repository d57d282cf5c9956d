#!/usr/bin/env bash
# The main job: check every shipped rule file, compile one, evaluate it.
set -euo pipefail
BIN=${1:-.venv/bin}
"$BIN/fuzzc" check rules/*.fz
"$BIN/fuzzc" compile rules/tipper.fz -o build/tipper.pt
"$BIN/fuzzc" eval rules/tipper.fz --set service=3 --set food=8
