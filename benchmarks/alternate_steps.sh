#!/bin/bash
# benchmarks/alternate_steps.sh CASE STEPS THREADS ROUNDS TREE... : benchmarks/step_digest.py CASE STEPS run in
# each TREE (a worktree) in turn, ROUNDS times, with JAXGRAN_NATIVE_THREADS=THREADS (one thread: pinned to
# core 0).  Prints one line per run: round, tree, threads, the digest and ms per step.  Stop other work first
# (the campaign: experiments/campaign/campaign.sh pause).  PYTHON (default python3) runs every tree.
case=$1; steps=$2; th=$3; rounds=$4; shift 4
py=${PYTHON:-python3}
case $py in */*) py="$(cd "$(dirname "$py")" && pwd)/$(basename "$py")" ;; esac   # absolute (the runs cd into each tree), the venv kept
for r in $(seq "$rounds"); do
  for t in "$@"; do
    pin=(); [ "$th" = 1 ] && pin=(taskset -c 0)
    out=$(cd "$t" && PYTHONPATH="$t" JAXGRAN_NATIVE_THREADS=$th "${pin[@]}" "$py" benchmarks/step_digest.py "$case" "$steps" 2>&1 | tail -1)
    echo "r$r $(basename "$t") t$th $out"
  done
done
