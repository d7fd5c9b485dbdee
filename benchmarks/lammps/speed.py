"""Speed on one drum, jaxgran against LAMMPS GRANULAR on 1 and 2 MPI ranks, alternated in one run.

    .venv/bin/pip install 'lammps==2025.7.22.4.0' 'mpich>=4,<6'        # once (compare.py's install)
    .venv/bin/python benchmarks/lammps/speed.py [--rounds 2] [--steps 3000] [--N 8000]
    .venv/bin/python benchmarks/lammps/speed.py --trees /tmp/before,.    # jaxgran before/after a change

The scene is compare.py's drum (D = 30, L = 60, axially periodic, smooth curved wall turning at
Omega = 0.2, N = 8,000 of the paper's mixture, dt = 0.005), settled once by jaxgran; every
contestant starts from that bed at rest and runs ``--warmup`` steps, then ``--steps`` timed steps:

* LAMMPS 20250722 (PyPI wheel), ``pair_style granular`` hooke + linear_history + velocity damping,
  the wall a rotating region wall with the same law, ``fix nve/sphere``, on 1 and on 2 MPI ranks
  (``mpiexec -n 2``, the wheel's MPICH), one ``run`` command for the timed steps;
* jaxgran, the paper's law (native kernels, float32, the default), one process on both cores
  (2 native threads) and, as a study runs its jobs (``reproduce --jobs auto``), two processes of
  one core each on copies of the bed (their aggregate);

each in its own process, in turn, ``--rounds`` times, so that the machine's drift falls on all of
them alike.  The laws differ in the tangential detail (docs/performance.md); the work per step -- the
same pairs, one wall, gravity -- is the same.  Prints one JSON line per run and a table of medians
and of each contestant's ratio to LAMMPS on 2 ranks within each round.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
D, L, OMEGA, DT = 30.0, 60.0, 0.2, 0.005
CHUNK = 100           # jaxgran's chunk: --steps and --warmup are multiples of it


def settle_bed(N, path):
    from jaxgran import initial, scenes
    import jaxgran as jg
    sc = scenes.drum(D=D, L=L, omega=OMEGA, ends="periodic", dtype="float32", dt=DT, wall_type="smooth", wall="big")
    sim = jg.Simulation(sc, chunk=200)
    st = initial.settle(sim, initial.drum_initial(sc, N, seed=0))
    np.savez(path, position=np.asarray(st.position, np.float64), diameter=np.asarray(st.particles.diameter, np.float64),
             species=np.asarray(st.particles.species))


def child_lammps(bed, steps, warmup):
    sys.path.insert(0, str(HERE))
    import compare as C
    b = np.load(bed)
    pos, diam, spec = b["position"], b["diameter"], b["species"]
    lmp = C.lammps(DT, boundary="f f p", box=(-D / 2 - 1, D / 2 + 1, -D / 2 - 1, D / 2 + 1, 0, L))
    C.pair_coeffs(lmp)
    lmp.command(f"variable theta equal {OMEGA}*elapsed*dt")
    lmp.command(f"region drum cylinder z 0 0 {D / 2} INF INF side in move NULL NULL NULL rotate v_theta 0 0 0 0 0 1")
    lmp.command(f"fix w all wall/gran/region granular {C.granular('bb')} region drum")
    lmp.command("fix g all gravity 5.0 vector 0 -1 0")
    C.add_atoms(lmp, pos, diam, spec)
    lmp.command("fix 1 all nve/sphere")
    lmp.command(f"run {warmup} post no")
    t0 = time.perf_counter()
    lmp.command(f"run {steps} pre no post no")
    sec = time.perf_counter() - t0
    ranks = lmp.extract_setting("world_size")
    rank = lmp.extract_setting("world_rank")
    lmp.close()
    if rank == 0:
        print(json.dumps(dict(code="lammps", ranks=ranks, particles=len(diam), steps=steps, seconds=sec,
                              particle_steps_per_s=len(diam) * steps / sec)), flush=True)


def child_jaxgran(bed, steps, warmup):
    import jax
    import jaxgran as jg
    from jaxgran import scenes
    b = np.load(bed)
    sc = scenes.drum(D=D, L=L, omega=OMEGA, ends="periodic", dtype="float32", dt=DT, wall_type="smooth", wall="big")
    sim = jg.Simulation(sc, chunk=CHUNK)        # warmup and timed steps run the same compiled chunk
    pos = b["position"].astype(np.float32)
    st = sim.init_state(pos, np.zeros_like(pos), diameter=b["diameter"].astype(np.float32), species=b["species"])
    st = sim.run(st, warmup)
    jax.block_until_ready(st.position)
    print("ready", flush=True)
    sys.stdin.readline()
    t0 = time.time()
    st = sim.run(st, steps)
    jax.block_until_ready(st.position)
    t1 = time.time()
    print(json.dumps(dict(code="jaxgran", particles=len(pos), steps=steps, t_start=t0, t_end=t1, seconds=t1 - t0,
                          particle_steps_per_s=len(pos) * steps / (t1 - t0), kernel=sim.kernel,
                          jaxgran=jg.__file__)), flush=True)


def run_lammps(ranks, a, bed):
    py = sys.executable
    mpiexec = Path(py).with_name("mpiexec")
    cmd = [py, __file__, "--child", "lammps", "--bed", bed, "--steps", str(a.steps), "--warmup", str(a.warmup)]
    if ranks > 1:
        if not mpiexec.exists():
            raise SystemExit(f"{mpiexec}: not found (pip install 'mpich>=4,<6' into this venv)")
        cmd = [str(mpiexec), "-n", str(ranks)] + cmd
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"LAMMPS on {ranks} rank(s) failed:\n{out.stderr[-2000:]}")
    return json.loads([ln for ln in out.stdout.splitlines() if ln.startswith("{")][-1])


def run_jaxgran(procs, a, bed, tree):
    threads = max(1, len(os.sched_getaffinity(0)) // procs)
    cores = sorted(os.sched_getaffinity(0))
    env = dict(os.environ, JAXGRAN_NATIVE_THREADS=str(threads))
    if tree:
        env["PYTHONPATH"] = tree
    ps = []
    for k in range(procs):
        mine = tuple(cores[k * threads:(k + 1) * threads])
        ps.append(subprocess.Popen([sys.executable, __file__, "--child", "jaxgran", "--bed", bed, "--steps", str(a.steps),
                                    "--warmup", str(a.warmup)], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   text=True, cwd=tree or None, preexec_fn=lambda m=mine: os.sched_setaffinity(0, m)))
    sys.path.insert(0, str(HERE.parent))
    from throughput import aggregate, start_together      # the same start barrier as the throughput benchmark
    rows = start_together(ps, f"jaxgran ({tree or 'installed'})")
    t0, t1, n = aggregate(rows)
    return dict(code="jaxgran", processes=procs, threads=threads, tree=tree or "(installed)", particles=rows[0]["particles"],
                steps=a.steps, particle_steps_per_s=n / (t1 - t0), per_process=[r["particle_steps_per_s"] for r in rows])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--N", type=int, default=8000)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--trees", default="", help="comma-separated jaxgran source trees (PYTHONPATH) to time side by side")
    ap.add_argument("--child", choices=("lammps", "jaxgran"), help=argparse.SUPPRESS)
    ap.add_argument("--bed", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child == "lammps":
        return child_lammps(a.bed, a.steps, a.warmup)
    if a.child == "jaxgran":
        return child_jaxgran(a.bed, a.steps, a.warmup)
    for flag in ("N", "steps", "rounds"):
        if getattr(a, flag) < 1:
            raise SystemExit(f"--{flag} {getattr(a, flag)} is not allowed: expected an integer >= 1")
    for flag in ("steps", "warmup"):
        if getattr(a, flag) % CHUNK or getattr(a, flag) < CHUNK:
            raise SystemExit(f"--{flag} {getattr(a, flag)} is not allowed: expected a multiple of {CHUNK} "
                             f"(jaxgran's chunk, compiled once in the warmup)")
    trees = [os.path.abspath(t) for t in a.trees.split(",") if t.strip()] or [None]
    with tempfile.TemporaryDirectory() as tmp:
        bed = str(Path(tmp) / "bed.npz")
        settle_bed(a.N, bed)
        names = ["LAMMPS, 1 rank", "LAMMPS, 2 ranks"]
        for t in trees:
            lab = f"jaxgran{' ' + os.path.basename(t) if t else ''}"
            names += [f"{lab}, 1 process x 2 threads", f"{lab}, 2 processes x 1 thread (aggregate)"]
        res = {n: [] for n in names}
        for r in range(a.rounds):
            rows = [run_lammps(1, a, bed), run_lammps(2, a, bed)]
            for t in trees:
                rows += [run_jaxgran(1, a, bed, t), run_jaxgran(2, a, bed, t)]
            for n, row in zip(names, rows):
                row.update(round=r, label=n, time=time.strftime("%Y-%m-%d %H:%M:%S"))
                res[n].append(row["particle_steps_per_s"])
                print(json.dumps(row), flush=True)
    ref = np.array(res["LAMMPS, 2 ranks"])
    print(f"\n| code | particle-steps/s (median of {a.rounds}) | ratio to LAMMPS on 2 ranks (per round) |", file=sys.stderr)
    print("|---|---|---|", file=sys.stderr)
    for n in names:
        v = np.array(res[n])
        print(f"| {n} | {np.median(v):,.0f} | " + ", ".join(f"{q:.2f}" for q in v / ref) + " |", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
