#!/usr/bin/env bash
# The main job: check every shipped rule file, compile one, evaluate it, let the rules alone
# drive two benchmark environments, then train, evaluate and explain a short hybrid agent.
set -euo pipefail
BIN=${1:-.venv/bin}
"$BIN/fuzzc" check rules/*.fz
"$BIN/fuzzc" compile rules/tipper.fz -o build/tipper.pt
"$BIN/fuzzc" eval rules/tipper.fz --set service=3 --set food=8
"$BIN/fuzzc" run rules/control.fz --env fuzzc/DriftCartPole-v0 --episodes 5 --seed 0
"$BIN/fuzzc" run rules/nav.fz --env fuzzc/DynamicNav-v0 --episodes 5 --seed 0
# A short hybrid run: PPO fused with the pendulum rules (the actor starts at zero, so the first
# actions are the rules'), then the trained agent evaluated with its shield.
"$BIN/fuzzc" train --env fuzzc/DriftPendulum-v0 --rules rules/pendulum.fz --steps 4096 --seed 0 \
    --out build/runs/pendulum --force --quiet
"$BIN/fuzzc" evaluate build/runs/pendulum --episodes 10
# Why the trained agent acted as it did at one step, and which rules it used over 3 episodes.
"$BIN/fuzzc" explain build/runs/pendulum --episode 0 --step 40
"$BIN/fuzzc" explain build/runs/pendulum --episodes 3 --max-steps 100
