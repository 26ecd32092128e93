#!/bin/bash
# reps.sh scen mode reps seeds... -> lines "mode seed rep rmse last apcov relcov"
cd /work/main
scen=$1; mode=$2; reps=$3; shift 3
for r in $(seq 1 $reps); do for s in "$@"; do echo "$s $r"; done; done | xargs -P 2 -n 2 sh -c ".venv/bin/python /work/scratch/s31/rtsched.py scenarios/$scen.yaml \$0 0 /work/scratch/s31/rep/${TAG}${scen}_${mode}_s\$0_r\$1 $mode"
