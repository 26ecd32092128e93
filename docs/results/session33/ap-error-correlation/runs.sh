#!/bin/bash
cd /work/main
for j in 0 1; do for n in 1 4 8; do for s in 1 2 3 4 5; do echo "$j $n $s"; done; done; done | xargs -P 2 -n 3 sh -c '
  sets=$(PYTHONPATH=. .venv/bin/python docs/results/session33/ap-error-correlation/sets.py $1 $2)
  PYTHONPATH=. .venv/bin/python docs/results/session33/ap-error-correlation/jk.py $0 scenarios/paper_noise_$1db.yaml /tmp/corr/j$0-d$1-s$2 seed=$2 $sets > /tmp/corr/j$0-d$1-s$2.log 2>&1'
