"""The native neighbour builder alone, before and after, alternated: ``python benchmarks/build_micro.py
[--trees OLD,NEW] [--rounds 8] [--reps 300] [--case twin|paper]``.

Dumps one flowing bed of the profile case (``jaxgran.harness.profile.bed``: the E twin or the paper-size
drum, float32): its positions, diameters, the pair array of its last rebuild (the "old" pairs whose
histories a rebuild carries) and the builder's geometry; compiles ``build_micro/bench_build.cc`` against
each tree's ``build.cc`` with the library's own flags and runs the binaries in alternation, pinned to core 0;
prints per tree the least and the median of the per-round best call times and the checksum of the pair
array and history sources (equal: the builders agree bit for bit).  Stop other work on the machine first
(the campaign: ``experiments/campaign/campaign.sh pause``)."""
from __future__ import annotations

import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def dump(case, paths, every=37):
    """The bed after 0, ``every``, 2 ``every``, ... further steps, one file each (the calls cycle
    through them, so that the branch predictor cannot learn one bed's pattern)."""
    from jaxgran.harness.profile import bed
    from jaxgran.neighbours import column_grid
    sc, sim, st, _ = bed(case, str(HERE.parent / "experiments"))
    grid = column_grid(sc.model)      # the native builder's geometry operand, as kernels.build_pairs packs it
    g = np.concatenate([grid["lo"], grid["box"], np.full(3, grid["cutoff"]), [sc.model.skin]]).astype(np.float64)
    for path in paths:
        N, P = _write(st, g, sc, path)
        st = sim.run(st, every)
    return N, P


def _write(st, g, sc, path):
    N, P = st.position.shape[0], st.pairs.i.shape[0]
    with open(path, "wb") as f:
        f.write(np.array([N, P, P, int(bool(sc.periodic_z))], np.int64).tobytes())
        f.write(np.asarray(st.position, np.float32).tobytes())
        f.write(np.asarray(st.particles.diameter, np.float32).tobytes())
        for a in (st.pairs.i, st.pairs.j):
            f.write(np.asarray(a, np.int32).tobytes())
        f.write(g.tobytes())
    return N, P


def main(argv=None):
    from pair_micro import alternate, bench_command, micro_parser     # the micro-benchmarks' shared parts
    a = micro_parser("runs/build_micro", __doc__.split("\n\n")[0]).parse_args(argv)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    beds = [work / f"{a.case}_{k}.bin" for k in range(4)]
    N, P = dump(a.case, beds)
    print(f"beds: {a.case}, {N} particles, {P} slots, {len(beds)} states 37 steps apart")
    runs = []
    for k, tree in enumerate(a.trees.split(",")):
        exe = work / f"build_{k}"
        subprocess.run(bench_command(tree, "build.cc", "BUILD_CC", HERE / "build_micro" / "bench_build.cc", exe),
                       check=True)
        runs.append((tree, [exe, a.reps, *beds]))
    best, sums = alternate(runs, a.rounds)
    for tree, _ in runs:
        b = best[tree]
        print(f"{tree}: least {min(b):.1f} us, median of the rounds' best {statistics.median(b):.1f} us per call "
              f"({N / (min(b) * 1e-6) / 1e6:.1f} M particles/s), checksum {', '.join(sorted(sums[tree]))}")


if __name__ == "__main__":
    sys.exit(main())
