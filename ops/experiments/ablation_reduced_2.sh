#!/bin/sh
# Pilot, second part (docs/benchmarks.md, history of reruns: "Pilot on the moving working tree"):
# corrected APSO, tempered phi, the Intel timing pair with CPU time in its own results file,
# a particle sweep, hospital.
set -e
export NUMBA_CACHE_DIR=.venv/numba-cache
A="ops/experiments/ablation.py --seeds 0"
T="--results artifacts/ablation/intel_timing.jsonl"
.venv/bin/python $A $T --worlds intel --particles 30 --methods baseline
.venv/bin/python $A $T --worlds intel --particles 15 --methods hessian_odom baseline mlp_odom
.venv/bin/python $A --worlds corridor loop --particles 30 --methods apso_corrected mlp_tempered
.venv/bin/python $A --worlds corridor --particles 10 15 80 --methods baseline hessian_odom
.venv/bin/python $A --worlds hospital --particles 30 --methods baseline hessian_odom
.venv/bin/python $A --worlds loop --particles 15 --methods baseline hessian_odom
.venv/bin/python $A --worlds corridor loop --particles 30 --seeds 1 --methods baseline hessian_odom
