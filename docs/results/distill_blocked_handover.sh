#!/usr/bin/env bash
# The chain of cfsr-distill runs behind the bundle distilled-ReachBlocked-v0, as they ran (one folder's
# dataset carried into the next; every label is the planner's, on training seeds 100000+, validation on
# 20000-20019). Each step resumes from the dataset it finds in its -o folder.
set -euo pipefail
# 1. behaviour cloning of an MLP student (its 49,326 planner labels, seeds 100000-100114, are what carries on)
cfsr-distill --env CFSR/ReachBlocked-v0 -n 40000 --iterations 0 --workers 1 --n-val 20 -o dblocked/run
# 2. a linear student, one DAgger round of its own (+31,681 labels, seeds to 100186)
mkdir -p dlin/blocked && cp dblocked/run/dataset.npz dlin/blocked/
cfsr-distill --env CFSR/ReachBlocked-v0 --student linear -n 80000 --iterations 1 --n-val 20 --workers 1 \
    -o dlin/blocked
# 3. two more linear DAgger rounds (to 147,105 labels, seeds to 100317): validation safe 0.00, then 0.35
mkdir -p dlin2 && cp -r dlin/blocked dlin2/blocked
cfsr-distill --env CFSR/ReachBlocked-v0 --student linear -n 140000 --iterations 3 --n-val 20 --workers 1 \
    -o dlin2/blocked
# 4. the handover: the same dataset refitted where the student acts (round 0), then DAgger rounds that fly
#    the student with the greedy reach finishing inside 0.2 m (rounds 1 and 2, +40k labels each)
mkdir -p dho/blocked && cp dlin2/blocked/dataset.npz dho/blocked/
cfsr-distill --env CFSR/ReachBlocked-v0 --student linear --handover 0.2 -n 187000 --iterations 1 --n-val 20 \
    --workers 2 -o dho/blocked
cfsr-distill --env CFSR/ReachBlocked-v0 --student linear --handover 0.2 -n 227000 --iterations 2 --n-val 20 \
    --workers 2 -o dho/blocked
python -m training.bundle dho/blocked distilled-ReachBlocked-v0
