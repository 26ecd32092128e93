#!/bin/bash
# reps.sh scen mode reps seeds... -> lines "mode seed rep rmse last apcov relcov"
cd "$(git rev-parse --show-toplevel)"
scen=$1; mode=$2; reps=$3; shift 3
for r in $(seq 1 $reps); do for s in "$@"; do echo "$s $r"; done; done | xargs -P 2 -n 2 sh -c ".venv/bin/python docs/results/session31/rt-budget/rtsched.py scenarios/$scen.yaml \$0 0 ${OUT:-/tmp/rtsched}/${TAG}${scen}_${mode}_s\$0_r\$1 $mode"
