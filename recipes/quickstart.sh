#!/usr/bin/env bash
# The README's main job: install, then a short HERDT run (warm-up and training) on FetchReach.
# Leaves curves, the evolved tree and the curriculum picture in runs/quickstart (or $1).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash .ci/setup
. .venv/bin/activate
out="${1:-runs/quickstart}"
resume=false
[ -f "$out/checkpoint.pt" ] && resume=true
python recipes/train.py preset=demo out_dir="$out" resume=$resume
echo "results in $out: metrics.csv curves.png tree.png tree.txt curriculum.png warmup_convergence.png"
