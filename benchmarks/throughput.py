"""Study-level throughput on this machine: one job on all cores against jobs side by side with
the cores split between them, and a vmapped batch of seeds, alternated in one invocation.

    python benchmarks/throughput.py [--rounds 2] [--steps 6000] [--D 15 --L 60]   # E twin (default)
    python benchmarks/throughput.py --D 30 --L 60                                # the paper-size drum
    python benchmarks/throughput.py --trees /tmp/before,. --layouts 1x2,2x1       # before/after a change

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
import numpy as np, jax
from jaxgran import scenes
from jaxgran.driver import Simulation
from jaxgran.harness import bench
from jaxgran.state import make_particles
pos, diam, spec = bench.settled_bed(a["D"], a["L"], 0.3, 0, "caps")
sc = scenes.drum(D=a["D"], L=a["L"], ends="caps", dtype="float32", omega=0.2, skin=0.3)
sim = Simulation(sc, chunk=a["chunk"])
st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, spec)))
if a["batch"] > 1:
    # distinct members, as the seeds of an ensemble are (each with its own rebuild times): the
    # velocities perturbed by 0.05 per member (copies would rebuild together and hide that cost)
    import jax.numpy as jnp
    rng = np.random.default_rng(0)
    st = sim.stack([st.replace(velocity=st.velocity + jnp.asarray(0.05 * rng.normal(size=st.velocity.shape),
                                                                  st.velocity.dtype)) for _ in range(a["batch"])])
st = sim.run(st, a["warmup"])
jax.block_until_ready(st.position)
r0 = int(np.max(np.asarray(st.n_rebuilds)))
print("ready", flush=True)
sys.stdin.readline()                      # every process of the layout starts its timed steps together
t0 = time.time()
st = sim.run(st, a["steps"])
jax.block_until_ready(st.position)
t1 = time.time()
n = pos.shape[0]
print(json.dumps(dict(particles=n, batch=a["batch"], steps=a["steps"], t_start=t0, t_end=t1,
                      particle_steps_per_s=round(n * a["batch"] * a["steps"] / (t1 - t0)),
                      rebuilds_per_1000_steps=round(1000 * (int(np.max(np.asarray(st.n_rebuilds))) - r0) / a["steps"], 1),
                      kernel=sim.kernel, peak_rss_mb=round(bench.peak_rss_mb(), 1), device=bench.device_name(),
                      state_bytes_per_particle=round(sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(st))
                                                     / (n * a["batch"]), 1))), flush=True)
"""

def layout_procs(name):
    """(processes, threads per process, batch) of a layout name."""
    shape, _, batch = name.partition(" batch")
    n, t = (int(x) for x in shape.split("x"))
    return n, t, int(batch or 1)


def start_together(procs, what):
    """Release processes that each print "ready" once settled and compiled, then wait for a line
    on stdin, so that their timed steps start together; returns each one's last JSON line."""
    for p in procs:
        while (line := p.stdout.readline()).strip() != "ready":
            if not line:
                raise SystemExit(f"{what}: a process failed before its timed steps (rc {p.wait()})")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    rows = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"{what}: a process failed (rc {p.returncode})")
        rows.append(json.loads(out.strip().splitlines()[-1]))
    return rows


def aggregate(rows):
    """(first start, last end, all particle-steps) of processes' timed windows."""
    return (min(r["t_start"] for r in rows), max(r["t_end"] for r in rows),
            sum(r["particles"] * r.get("batch", 1) * r["steps"] for r in rows))


def run_layout(name, args, cores, tree=None):
    n, t, batch = layout_procs(name)
    procs = []
    for i in range(n):
        mine = cores[i * t:(i + 1) * t]
        env = dict(os.environ, JAXGRAN_NATIVE_THREADS=str(t))
        if tree:
            env["PYTHONPATH"] = tree
        spec = json.dumps(dict(D=args.D, L=args.L, steps=args.steps, warmup=args.warmup, chunk=args.chunk, batch=batch))
        procs.append(subprocess.Popen([sys.executable, "-c", CHILD, spec], env=env, stdout=subprocess.PIPE,
                                      stdin=subprocess.PIPE, text=True, cwd=tree or None,
                                      preexec_fn=lambda m=tuple(mine): os.sched_setaffinity(0, m)))
    rows = start_together(procs, f"layout {name}")
    t0, t1, work = aggregate(rows)
    overlap = (min(r["t_end"] for r in rows) - max(r["t_start"] for r in rows)) / (t1 - t0)
    return dict(layout=name, tree=tree or "(installed)", processes=n, threads=t, batch=batch, particles=rows[0]["particles"],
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
    ap.add_argument("--trees", default="",
                    help="comma-separated source trees to compare (each run with PYTHONPATH=TREE, e.g. a git "
                         "worktree of the code before a change); default: the installed jaxgran")
    a = ap.parse_args(argv)
    cores = sorted(os.sched_getaffinity(0))
    names = [s.strip() for s in a.layouts.split(",") if s.strip()]
    for name in names:
        n, t, _ = layout_procs(name)
        if n * t > len(cores):
            raise SystemExit(f"--layouts: {name!r} needs {n * t} cores, this process may use {len(cores)}")
    trees = [os.path.abspath(t) for t in a.trees.split(",") if t.strip()] or [None]
    for t in trees:
        if t and not os.path.isfile(os.path.join(t, "jaxgran", "__init__.py")):
            raise SystemExit(f"--trees: {t!r} holds no jaxgran/__init__.py")
    keys = [(t, nm) for t in trees for nm in names]
    res = {k: [] for k in keys}
    for r in range(a.rounds):
        for t, nm in keys:
            row = run_layout(nm, a, cores, t)
            row["round"] = r
            res[(t, nm)].append(row)
            print(json.dumps(row), flush=True)
    base = np.array([x["aggregate_particle_steps_per_s"] for x in res[keys[0]]], float)
    lab = lambda k: (f"{os.path.basename(k[0])}: " if k[0] else "") + k[1]   # noqa: E731
    print(f"\n| layout | aggregate p-steps/s (median of {a.rounds}) | ratio to {lab(keys[0])} (per round) |",
          file=sys.stderr)
    print("|---|---|---|", file=sys.stderr)
    for k in keys:
        v = np.array([x["aggregate_particle_steps_per_s"] for x in res[k]], float)
        print(f"| {lab(k)} | {np.median(v):,.0f} | " + ", ".join(f"{q:.2f}" for q in v / base) + " |", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
