#!/usr/bin/env bash
# sha256 of `slam replay` trajectories on Intel and FR079, seeds 0 and 1, 30 particles: run it on
# two checkouts to show that a refactor left the engine's output bit for bit the same.
# Usage: ops/bench/replay_hashes.sh CODE_DIR OUT_DIR   (CODE_DIR: a checkout, e.g. a git worktree)
set -euo pipefail
code=$(cd "$1" && pwd); out=$2; mkdir -p "$out"
here=$(cd "$(dirname "$0")/../.." && pwd)
data=${SLAM_DATASETS:-$here/../shared/datasets}
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$out/numba-cache}
for seed in 0 1; do
  for log in intel/intel-910-rawodom.clf fr079/fr079-corrected.log; do
    name=$(basename "${log%%-*}")
    PYTHONPATH=$code "$here/.venv/bin/slam" replay "$data/$log" --particles 30 --seed "$seed" \
      --out-traj "$out/${name}_s$seed.tum" > "$out/${name}_s$seed.log" 2>&1
  done
done
sha256sum "$out"/*.tum
