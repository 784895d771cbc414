#!/bin/sh
# Pilot of the ablation on the working tree (docs/benchmarks.md, history of reruns:
# "Pilot on the moving working tree").
# Priority order: baseline and all-corrected first, then each method alone, then Intel.
set -e
export NUMBA_CACHE_DIR=.venv/numba-cache
A="ops/experiments/ablation.py --seeds 0"
.venv/bin/python $A --worlds corridor loop --particles 30 --methods baseline all_corrected
.venv/bin/python $A --worlds intel --particles 30 --methods baseline
.venv/bin/python $A --worlds intel --particles 15 --methods all_corrected baseline
.venv/bin/python $A --worlds corridor loop --particles 30 --methods hessian_odom mlp_odom truncated apso
.venv/bin/python $A --worlds corridor loop --particles 30 --methods mlp_phi truncated_faithful all_faithful
.venv/bin/python $A --worlds corridor --particles 15 --methods baseline all_corrected
