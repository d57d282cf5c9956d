#!/usr/bin/env bash
# The main job: check every shipped rule file, compile one, evaluate it, then let the rules alone
# drive two benchmark environments.
set -euo pipefail
BIN=${1:-.venv/bin}
"$BIN/fuzzc" check rules/*.fz
"$BIN/fuzzc" compile rules/tipper.fz -o build/tipper.pt
"$BIN/fuzzc" eval rules/tipper.fz --set service=3 --set food=8
"$BIN/fuzzc" run rules/control.fz --env fuzzc/DriftCartPole-v0 --episodes 5 --seed 0
"$BIN/fuzzc" run rules/nav.fz --env fuzzc/DynamicNav-v0 --episodes 5 --seed 0
