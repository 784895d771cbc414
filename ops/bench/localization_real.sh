#!/usr/bin/env bash
# Localization on real logs (issue 14): a map from each log's corrected poses (`slam map`), the
# odometry drifted (`slam perturb`, seed 1, its default drift model), then `slam localize` of the
# drifted log on that map from the first corrected pose, scored (ATE) against the corrected poses.
# Intel's rawodom log has real raw odometry: it is localized as it is, without perturb.
#
#   NUMBA_CACHE_DIR=.venv/numba-cache ops/bench/localization_real.sh [OUT_DIR] [DATASETS_DIR]
set -euo pipefail
out=${1:-/tmp/localization-real}
data=${2:-${SLAM_DATASETS:-../shared/datasets}}
slam=${SLAM:-.venv/bin/slam}
mkdir -p "$out"

first_pose() {  # x,y,theta of the log's first FLASER line (the logged, corrected pose)
    local cat=cat
    [[ $1 == *.gz ]] && cat=zcat
    $cat "$1" | awk '$1 == "FLASER" {n = $2; print $(n + 3) "," $(n + 4) "," $(n + 5); exit}'
}

run() {  # NAME LOG PERTURB(yes|no)
    local name=$1 log=$2 drifted=$2
    "$slam" map "$log" -o "$out/$name.yaml" -q > /dev/null
    if [[ $3 == yes ]]; then
        drifted="$out/$name-drifted.log"
        "$slam" perturb "$log" --out "$drifted" --seed 1 > /dev/null
    fi
    echo "== $name"
    "$slam" localize "$drifted" --map "$out/$name.yaml" --initial-pose="$(first_pose "$log")" \
        --gt "$log" --out "$out/$name" 2>/dev/null | grep -E "score|relocal|ATE|RMSE|scans /"
}

run intel "$data/intel/intel-910-rawodom.clf" no
run fr079 "$data/fr079/fr079-corrected.log" yes
for log in "$data"/radish-more/*.log.gz; do
    name=$(basename "$log" | cut -d- -f1)
    run "$name" "$log" yes
done
