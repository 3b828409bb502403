#!/usr/bin/env bash
# `make demo`: a short, real pass through what cbfsac does, on a fresh SQLite store in $1 (default demo-out/).
set -euo pipefail
out="${1:-demo-out}"
mkdir -p "$out"
export CBFSAC_DB="sqlite:///$out/demo.db"
cbfsac=".venv/bin/cbfsac"
step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "store: create / migrate $CBFSAC_DB"
$cbfsac db upgrade
step "worlds: the project's test split"
$cbfsac worlds list test | head -n 12
step "worlds: one world as a picture"
$cbfsac worlds show 7 --png "$out/world7.png"
step "store contents"
$cbfsac db stats
echo
echo "demo finished: store $out/demo.db, picture $out/world7.png"
