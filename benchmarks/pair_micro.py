"""The native pair kernel alone, before and after, alternated: ``python benchmarks/pair_micro.py
[--trees OLD,NEW] [--rounds 8] [--reps 300] [--case twin|paper] [--orders as-built,cells]``.

Dumps one flowing bed of the profile case (``jaxgran.harness.profile.bed``: the E twin or the paper-size
drum, float32, the full effect set), compiles ``bench_pairs.cc`` against each tree's ``pairs.cc`` with the
library's own flags, and runs the binaries in alternation, pinned to core 0; prints per tree the least
and the median of the per-round best call times, and the checksums (equal: the kernels agree bit for
bit).  ``--orders as-built,cells`` also times each tree on the same bed renumbered along the cells (particles
sorted by cell, z slowest; slots sorted by their new first particle): what renumbering at each rebuild would
buy the kernel, measured before it is built (its checksum differs only by the order of the sums).  Stop other work on the machine first (the campaign: ``experiments/campaign/campaign.sh pause``)."""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def cell_order(pos, i, j, u, cell):
    """The bed renumbered along cells of side ``cell``: (perm of particles, new i, new j, new u)."""
    pos = np.asarray(pos, np.float64)
    c = np.floor((pos - pos.min(0)) / cell).astype(np.int64)
    n = c.max(0) + 1
    key = (c[:, 2] * n[1] + c[:, 1]) * n[0] + c[:, 0]
    perm = np.argsort(key, kind="stable")
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)
    N = pos.shape[0]
    i, j, u = np.asarray(i), np.asarray(j), np.asarray(u)
    used = i < N
    ni, nj = i.copy(), j.copy()
    ni[used], nj[used] = inv[i[used]], inv[j[used]]
    slot = np.lexsort((nj, np.where(used, ni, N)))
    return perm, ni[slot], nj[slot], u[slot]


def dump(case, path, order="as-built"):
    from jaxgran import submodels as sm
    from jaxgran.harness.profile import bed
    from jaxgran.native import kernels as K
    sc, sim, st, _ = bed(case, str(HERE.parent / "experiments"))
    p = sc.params.astype(sc.jdtype)
    tab = np.asarray(K.coefficient_table(p, st.position.dtype), np.float32)
    vals = dict(dt=sc.dt, u_reset=float(p.u_reset), epsilon=float(p.epsilon), L=0.0)
    scal = np.array([vals[k] for k in sm.PAIR_SCALARS], np.float32)
    N, P = st.position.shape[0], st.pairs.i.shape[0]
    per = [st.position, st.velocity, st.omega, st.particles.diameter, st.particles.species]
    pi, pj, pu = st.pairs.i, st.pairs.j, st.pairs.u
    if order == "cells":
        perm, pi, pj, pu = cell_order(st.position, pi, pj, pu, float(np.max(np.asarray(st.particles.diameter))))
        per = [np.asarray(a)[perm] for a in per]
    with open(path, "wb") as f:
        f.write(np.array([N, P, st.pairs.u.shape[1], tab.size, scal.size], np.int64).tobytes())
        for a in per[:4]:
            f.write(np.asarray(a, np.float32).tobytes())
        for a in (per[4], pi, pj):
            f.write(np.asarray(a, np.int32).tobytes())
        for a in (pu, tab, scal):
            f.write(np.asarray(a, np.float32).tobytes())
    ok = np.asarray(pi) < N
    return N, P, int(ok.sum())


def micro_parser(work, description):
    """The options the native micro-benchmarks share (this one and build_micro.py)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--trees", default=str(HERE.parent), help="comma-separated checkouts (default: this one)")
    ap.add_argument("--case", default="twin", choices=["twin", "paper"])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--reps", type=int, default=300)
    ap.add_argument("--work", default=work)
    return ap


def bench_command(tree, source, define, bench_cc, exe):
    """The compiler command for ``bench_cc`` against ``tree``'s ``jaxgran/native/<source>`` (included by the
    macro ``define``), with the library's own flags."""
    import jaxlib
    from jaxgran.native.build import _compiler, _flags
    inc = Path(jaxlib.__file__).parent / "include"
    flags = [f for f in _flags() if f not in ("-shared", "-fPIC")]
    src = Path(tree).resolve() / "jaxgran" / "native"
    return [_compiler(), *flags, "-I", str(inc), "-I", str(src), f'-D{define}="{src / source}"', str(bench_cc),
            "-o", str(exe)]


def alternate(runs, rounds):
    """Run each ``(key, argv)`` of ``runs`` in turn, ``rounds`` times, pinned to core 0: per key the rounds'
    best call times (us) and the set of checksums printed."""
    best = {k: [] for k, _ in runs}
    sums = {k: set() for k, _ in runs}
    for _ in range(rounds):
        for key, argv in runs:
            out = subprocess.run(["taskset", "-c", "0", *map(str, argv)], capture_output=True, text=True,
                                 check=True).stdout
            best[key].append(float(out.split("best ")[1].split(" us")[0]))
            sums[key].add(out.split("checksum ")[1].strip())
    return best, sums


def main(argv=None):
    ap = micro_parser("runs/pair_micro", __doc__.split("\n\n")[0])
    ap.add_argument("--orders", default="as-built", help="comma-separated: as-built, cells")
    ap.add_argument("--threads", action="store_true",
                    help="instead: the kernel's chunks on one thread, on two pinned threads, and two copies side by "
                         "side (pair_micro/bench_pairs_threads.cc), for each tree, without XLA's pool")
    a = ap.parse_args(argv)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    beds = {}
    for order in a.orders.split(","):
        beds[order] = work / f"{a.case}_{order}.bin"
        N, P, used = dump(a.case, beds[order], order)
    print(f"bed: {a.case}, {N} particles, {P} slots ({used} used); orders {', '.join(beds)}")
    if a.threads:
        for k, tree in enumerate(a.trees.split(",")):
            exe = work / f"pairs_threads_{k}"
            subprocess.run(bench_command(tree, "pairs.cc", "PAIRS_CC", HERE / "pair_micro" / "bench_pairs_threads.cc",
                                         exe) + ["-pthread"], check=True)
            for order, bedf in beds.items():
                print(f"{tree} [{order}]")
                print(subprocess.run([str(exe), str(bedf), str(a.reps)], capture_output=True, text=True, check=True).stdout, end="")
        return 0
    runs = []
    for k, tree in enumerate(a.trees.split(",")):
        exe = work / f"pairs_{k}"
        cmd = bench_command(tree, "pairs.cc", "PAIRS_CC", HERE / "pair_micro" / "bench_pairs.cc", exe)
        if subprocess.run(cmd, capture_output=True).returncode:       # a tree from before the registry's names
            subprocess.run(cmd + ["-DBENCH_NORMAL=LINEAR", "-DBENCH_HISTORY=SPRING"], check=True)
        runs.extend(((tree, order), [exe, bedf, a.reps]) for order, bedf in beds.items())
    best, sums = alternate(runs, a.rounds)
    for (tree, order), _ in runs:
        b = best[(tree, order)]
        print(f"{tree} [{order}]: least {min(b):.1f} us, median of the rounds' best {statistics.median(b):.1f} us "
              f"per call ({used / (min(b) * 1e-6) / 1e6:.0f} M used slots/s), "
              f"checksum {', '.join(sorted(sums[(tree, order)]))}")


if __name__ == "__main__":
    sys.exit(main())
