#!/usr/bin/env bash
# `make demo`: a short but real pass through cbfsac on a fresh SQLite store in $1 (default demo-out/):
# a few SAC training episodes per controller, a small Table-I matrix and an alpha sweep on a few test worlds,
# and the report.
set -euo pipefail
out="${1:-demo-out}"
rm -rf "$out"
mkdir -p "$out"
export CBFSAC_DB="sqlite:///$out/demo.db"
cbfsac=".venv/bin/cbfsac"
# Shorter episodes and a small training budget keep the demo to a few minutes on 2 cores
# (the paper's protocol is `cbfsac collect --worlds train --episodes-per-world 5`, 500 updates each).
quick=(--set episode.timeout_s=40 --set sac.batch_size=64)
step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "store: create $CBFSAC_DB"
$cbfsac db upgrade
step "worlds: the project's test split (first rows) and one world as a picture"
$cbfsac worlds list own:test | head -n 9
$cbfsac worlds show 7 --png "$out/world7.png" | tail -n 1
for ctrl in mpc pd; do
  step "collect: SAC episodes with the ${ctrl^^} controller, 20 updates after each"
  $cbfsac "${quick[@]}" collect --controller "$ctrl" --worlds own:7,21 --episodes-per-world 1 \
    --updates-per-episode 20 --policy random
done
step "train: one more round for the MPC policy from the replay buffer"
$cbfsac "${quick[@]}" train --controller mpc --updates 40 --seed 0
step "eval --matrix: every Table-I row on 3 test worlds"
$cbfsac "${quick[@]}" eval --matrix --worlds own:2,14,21 --trials 1 --workers 2
step "sweep: constant alpha from alpha_min to alpha_max (3 values) on the same 3 test worlds"
$cbfsac "${quick[@]}" sweep --controller mpc --steps 3 --worlds own:2,14,21 --trials 1 --workers 2
step "report"
$cbfsac report --out "$out/report"
$cbfsac policy export latest --out "$out/alpha_policy.pt2"
echo
echo "demo finished: report $out/report/report.html"
