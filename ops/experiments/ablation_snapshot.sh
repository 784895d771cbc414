#!/bin/sh
# The reduced ablation of docs/benchmarks.md (first study, snapshot 130453c8), run on a frozen
# copy of the engine: the engine was still being edited while the study ran, so every run
# imports slamcore from a snapshot (SNAP, a copy of slamcore/ taken once) instead of the
# working tree. The snapshot must hold what ablation.py imports (today: slamcore.engine.build).
# Usage: sh ops/experiments/ablation_snapshot.sh SNAP_DIR RESULTS_FILE PART   (PART = a to f)
set -e
SNAP=$1; RESULTS=$2; PART=$3
REPO=$(pwd)
export NUMBA_CACHE_DIR=$REPO/.venv/numba-cache SLAM_DATASETS=${SLAM_DATASETS:-$REPO/../shared/datasets}
run() { (cd "$SNAP" && PYTHONPATH="$SNAP" "$REPO/.venv/bin/python" "$REPO/ops/experiments/ablation.py" --seeds 0 --results "$RESULTS" "$@"); }
if [ "$PART" = a ]; then
  run --worlds corridor loop --particles 30 --methods baseline hessian_odom mlp_odom apso truncated
  run --worlds corridor loop --particles 30 --methods apso_corrected mlp_phi mlp_tempered all_corrected
  run --worlds corridor loop --particles 30 --methods truncated_faithful all_faithful mlp_faithful_phi
  run --worlds corridor loop --particles 30 --seeds 1 --methods baseline hessian_odom mlp_odom
else
  run --worlds intel --particles 30 --methods baseline
  run --worlds intel --particles 15 --methods hessian_odom baseline mlp_odom
  run --worlds corridor --particles 10 15 80 --methods baseline hessian_odom
  run --worlds hospital --particles 30 --methods baseline hessian_odom
  run --worlds loop --particles 15 --methods baseline hessian_odom
  run --worlds intel --particles 30 --seeds 1 --methods baseline
  run --worlds intel --particles 15 --seeds 1 --methods hessian_odom
fi
if [ "$PART" = c ]; then
  run --worlds intel --particles 15 --seeds 0 1 --methods mlp_phi
  run --worlds intel --particles 15 --seeds 1 --methods baseline
  run --worlds corridor loop --particles 30 --seeds 1 --methods mlp_phi
  run --worlds hospital --particles 30 --methods mlp_phi
  run --worlds corridor loop --particles 15 --methods mlp_phi
  run --worlds corridor loop --particles 30 --seeds 2 --methods baseline mlp_phi hessian_odom
  run --worlds corridor --particles 80 --methods mlp_phi
fi
if [ "$PART" = d ]; then
  run --worlds corridor loop --particles 30 --seeds 3 --methods baseline mlp_phi hessian_odom
  run --worlds corridor loop --particles 30 --seeds 1 --methods apso truncated truncated_faithful
  run --worlds corridor loop --particles 30 --seeds 1 --methods apso_corrected mlp_faithful_phi
fi
if [ "$PART" = e ]; then
  run --worlds intel --particles 30 --seeds 2 --methods baseline
  run --worlds intel --particles 15 --seeds 2 --methods baseline hessian_odom
  run --worlds corridor loop --particles 30 --seeds 4 --methods baseline mlp_phi hessian_odom
fi
if [ "$PART" = f ]; then
  run --worlds corridor loop --particles 30 --seeds 2 --methods mlp_odom apso truncated
  run --worlds corridor loop --particles 15 --seeds 0 --methods mlp_odom
fi
