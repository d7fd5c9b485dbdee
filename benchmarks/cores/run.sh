#!/bin/bash
# benchmarks/cores/run.sh: are this machine's two cores independent? An FMA loop (AVX-512 or whatever
# -march=native gives) and a memory stream, each alone on core 0 and then one copy on each of cores 0 and 1
# at once.  Siblings of one physical core would halve the FMA loop side by side; a shared memory path would
# halve the stream.  (2026-12-22, this CI machine: neither; docs/performance.md, session 18.)  Then what one core
# pays to read what the other has just written (handoff.c: a line's round trip, and random reads of an array
# written by the reader's own core or by the other; session 19).
set -e
here=$(cd "$(dirname "$0")" && pwd); tmp=$(mktemp -d)
gcc -O2 -march=native "$here/fma.c" -o "$tmp/fma"
gcc -O3 -march=native "$here/stream.c" -o "$tmp/stream"
gcc -O2 -march=native -pthread "$here/handoff.c" -o "$tmp/handoff"
for p in fma stream; do
  echo "$p alone:        $(taskset -c 0 "$tmp/$p")"
  echo "$p side by side: $( (taskset -c 0 "$tmp/$p" & taskset -c 1 "$tmp/$p"; wait) | tr '\n' ' ')"
done
"$tmp/handoff"
rm -rf "$tmp"
