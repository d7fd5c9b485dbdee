"""A profile bed as it is and with its particles renumbered along the cells, alternated in one process:
``python benchmarks/renumbered.py [--case paper|twin] [--steps 1000] [--rounds 8]`` (set JAXGRAN_NATIVE_THREADS
for one or two threads).  Both beds start from the same flowing state; the renumbered one is sorted by column
(x, then y, in cells of 1.2 d_max) and z, its pair array rebuilt (histories zeroed in both, so they differ only
in the order).  Prints per bed the median and least ms per step and the per-round ratios: what renumbering
once buys the whole step (2026-12-22: nothing beyond the drift, on one thread or two; docs/performance.md)."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxgran.harness.profile import bed

HERE = Path(__file__).resolve().parent


def _cleared(sim, st, order=None):
    """``st`` with its particles in ``order`` (None: as they are) and an empty pair array, refitted."""
    take = (lambda a: a) if order is None else (lambda a: None if a is None else jnp.asarray(np.asarray(a)[order]))
    p = st.particles
    parts = p.replace(diameter=take(p.diameter), species=take(p.species), mass=take(p.mass),
                      inertia=take(p.inertia), spin_free=take(p.spin_free))
    N = st.n
    pairs = st.pairs.replace(i=jnp.full_like(st.pairs.i, N), j=jnp.full_like(st.pairs.j, N),
                             u=None if st.pairs.u is None else jnp.zeros_like(st.pairs.u))
    plane = st.plane_u if (order is None or st.plane_u is None) else jnp.asarray(np.asarray(st.plane_u)[:, order])
    st = st.replace(position=take(st.position), velocity=take(st.velocity), omega=take(st.omega), particles=parts,
                    wall_u=take(st.wall_u), ref_position=take(st.ref_position), pairs=pairs, plane_u=plane)
    return sim.fit(st)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="paper", choices=["paper", "twin"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--every", type=int, default=0,
                    help="renumber again every EVERY steps (0: once), as a library renumbering at its rebuilds "
                         "would; both beds are cleared the same way each time, only the cleared steps are timed")
    a = ap.parse_args(argv)
    sc, sim, st, _ = bed(a.case, str(HERE.parent / "experiments"))
    st = sim.run(st, 500)
    x = np.asarray(st.position)
    c = 1.2 * float(np.max(np.asarray(st.particles.diameter)))
    def along_cells(st):
        x = np.asarray(st.position)
        return np.lexsort((x[:, 2], np.floor(x[:, 1] / c), np.floor(x[:, 0] / c)))

    order = along_cells(st)
    beds = {"as-is": sim.run(_cleared(sim, st), 200), "renumbered": sim.run(_cleared(sim, st, order), 200)}
    T = {k: [] for k in beds}
    for r in range(a.rounds):
        for name in (list(beds) if r % 2 == 0 else list(beds)[::-1]):
            s = beds[name]
            if not a.every:
                jax.block_until_ready(s.position)
                t0 = time.perf_counter()
                jax.block_until_ready(sim.run(s, a.steps).position)
                T[name].append((time.perf_counter() - t0) / a.steps * 1e3)
                continue
            spent = 0.0
            for _ in range(a.steps // a.every):
                s = _cleared(sim, s, along_cells(s) if name == "renumbered" else None)
                jax.block_until_ready(s.position)
                t0 = time.perf_counter()
                s = sim.run(s, a.every)
                jax.block_until_ready(s.position)
                spent += time.perf_counter() - t0
            beds[name] = s
            T[name].append(spent / (a.steps // a.every * a.every) * 1e3)
    for k, v in T.items():
        print(f"{a.case} {k}: median {np.median(v):.4f}, least {np.min(v):.4f} ms/step;", " ".join(f"{b:.3f}" for b in v))
    print("as-is / renumbered per round:", " ".join(f"{x / y:.3f}" for x, y in zip(T["as-is"], T["renumbered"])))


if __name__ == "__main__":
    main()
