"""Study-level throughput on this machine: one job on all cores against jobs side by side with
the cores split between them, and a vmapped batch of seeds, alternated in one invocation.

    python benchmarks/throughput.py [--rounds 2] [--steps 6000] [--D 15 --L 60]   # E twin (default)
    python benchmarks/throughput.py --D 30 --L 60                                # the paper-size drum

Layouts (each a set of processes started together, each pinned to its cores with its native
kernels given that many threads, the way ``jaxgran reproduce --jobs K`` runs them):

    1x2        one process, both cores, 2 threads                  (one job on the machine)
    2x1        two processes, one core and one thread each         (``reproduce --jobs 2``)
    1x2 batchB one process, both cores, B seeds vmapped in one program (``jaxgran sweep``)
    2x1 batchB two processes of one core, B seeds each

Aggregate throughput = all particle-steps of the layout's timed windows / (last window's end -
first window's start), so processes that do not overlap are not credited.  The layouts are run
in rounds, in turn, so that the machine's drift (+-30 % between minutes on this shared VM)
falls on all of them alike; the table gives each layout's median over rounds and its ratio to
1x2 within each round.  One JSON line per process and per layout on stdout."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

CHILD = r"""
import json, sys, time
a = json.loads(sys.argv[1])
import jax
from jaxgran.harness import bench
row = bench.run_case(name="throughput", D=a["D"], L=a["L"], steps=a["steps"], warmup=a["warmup"],
                     chunk=a["chunk"], batch=a["batch"], repeat=1)
row["t_end"] = time.time()
row["t_start"] = row["t_end"] - row["seconds"]
print(json.dumps(row), flush=True)
"""


def layout_procs(name):
    """(processes, threads per process, batch) of a layout name."""
    shape, _, batch = name.partition(" batch")
    n, t = (int(x) for x in shape.split("x"))
    return n, t, int(batch or 1)


def run_layout(name, args, cores):
    n, t, batch = layout_procs(name)
    procs = []
    for i in range(n):
        mine = cores[i * t:(i + 1) * t]
        env = dict(os.environ, JAXGRAN_NATIVE_THREADS=str(t))
        spec = json.dumps(dict(D=args.D, L=args.L, steps=args.steps, warmup=args.warmup, chunk=args.chunk, batch=batch))
        procs.append(subprocess.Popen([sys.executable, "-c", CHILD, spec], env=env, stdout=subprocess.PIPE, text=True,
                                      preexec_fn=lambda m=tuple(mine): os.sched_setaffinity(0, m)))
    rows = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"layout {name}: a process failed (rc {p.returncode})")
        rows.append(json.loads(out.strip().splitlines()[-1]))
    t0 = min(r["t_start"] for r in rows)
    t1 = max(r["t_end"] for r in rows)
    work = sum(r["particles"] * r["batch"] * r["steps"] for r in rows)
    overlap = (min(r["t_end"] for r in rows) - max(r["t_start"] for r in rows)) / (t1 - t0)
    return dict(layout=name, processes=n, threads=t, batch=batch, particles=rows[0]["particles"],
                aggregate_particle_steps_per_s=round(work / (t1 - t0)),
                per_process=[r["particle_steps_per_s"] for r in rows], overlap=round(overlap, 3),
                kernel=rows[0]["kernel"], peak_rss_mb=[r["peak_rss_mb"] for r in rows],
                state_bytes_per_particle=rows[0]["state_bytes_per_particle"],
                rebuilds_per_1000_steps=rows[0]["rebuilds_per_1000_steps"], device=rows[0]["device"],
                time=time.strftime("%Y-%m-%d %H:%M:%S"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--D", type=float, default=15.0)
    ap.add_argument("--L", type=float, default=60.0)
    ap.add_argument("--steps", type=int, default=6000, help="timed steps per process (each member of a batch too)")
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--chunk", type=int, default=250)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--layouts", default="1x2,2x1,1x2 batch2,2x1 batch2")
    a = ap.parse_args(argv)
    cores = sorted(os.sched_getaffinity(0))
    names = [s.strip() for s in a.layouts.split(",") if s.strip()]
    for name in names:
        n, t, _ = layout_procs(name)
        if n * t > len(cores):
            raise SystemExit(f"--layouts: {name!r} needs {n * t} cores, this process may use {len(cores)}")
    res = {nm: [] for nm in names}
    for r in range(a.rounds):
        for nm in names:
            row = run_layout(nm, a, cores)
            row["round"] = r
            res[nm].append(row)
            print(json.dumps(row), flush=True)
    base = np.array([x["aggregate_particle_steps_per_s"] for x in res[names[0]]], float)
    print(f"\n| layout | aggregate p-steps/s (median of {a.rounds}) | ratio to {names[0]} (per round) |", file=sys.stderr)
    print("|---|---|---|", file=sys.stderr)
    for nm in names:
        v = np.array([x["aggregate_particle_steps_per_s"] for x in res[nm]], float)
        print(f"| {nm} | {np.median(v):,.0f} | " + ", ".join(f"{q:.2f}" for q in v / base) + " |", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
