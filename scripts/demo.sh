#!/usr/bin/env bash
# `make demo`: a short but real pass through cbfsac on a fresh SQLite store in $1 (default demo-out/):
# worlds -> a few SAC training episodes -> a small evaluation of several Table-I rows -> summary.
set -euo pipefail
out="${1:-demo-out}"
rm -rf "$out"
mkdir -p "$out"
export CBFSAC_DB="sqlite:///$out/demo.db"
cbfsac=".venv/bin/cbfsac"
# Short episodes and a small training budget keep the demo to a few minutes on 2 cores.
quick=(--set episode.timeout_s=40 --set sac.batch_size=128)
step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "store: create $CBFSAC_DB"
$cbfsac db upgrade
step "worlds: the first test worlds of the project's set"
$cbfsac worlds list own:test | head -n 9
$cbfsac worlds show 7 --png "$out/world7.png" | tail -n 1
step "collect: SAC episodes with the PD controller, 20 updates after each (the paper uses 500)"
$cbfsac "${quick[@]}" collect --controller pd --worlds own:7,21 --episodes-per-world 2 --updates-per-episode 20 \
  --policy random --workers 2
step "train: one more round from the replay buffer"
$cbfsac "${quick[@]}" train --controller pd --updates 50 --seed 0
step "eval: PD without ZCBF, with constant alpha, with the SAC policy, and DWA, on 3 test worlds"
for row in "--controller pd --cbf none" "--controller pd --cbf const" "--controller pd --cbf sac" \
           "--controller dwa --cbf none" "--controller mpc --cbf const"; do
  # shellcheck disable=SC2086
  $cbfsac "${quick[@]}" eval $row --worlds own:2,14,21 --workers 2
done
step "store contents"
$cbfsac db stats
$cbfsac policy export latest --out "$out/alpha_policy.pt"
echo
echo "demo finished: store $out/demo.db, world picture $out/world7.png, policy $out/alpha_policy.pt"
