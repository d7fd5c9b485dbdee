"""Where the time of one neighbour rebuild goes (the bench bed, float32, flowing).

    python benchmarks/rebuild_parts.py

Times (best of 3, ms) the window set-up with its overflow test, the masks of pairs
within reach (``count``: windows + fused distance test + popcount), the whole sweep
with compaction, and the history carry, each jitted on its own."""
import json
import time

import jax

from jaxgran import scenes
from jaxgran.harness import bench
from jaxgran.driver import Simulation, make_particles
from jaxgran.neighbours import carry_history


def best(f, *a):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t0)
    return round(min(ts) * 1e3, 2)


def main():
    pos, diam, spec = bench.settled_bed(30.0, 60.0, 0.3, 0, "caps")
    sc = scenes.drum(D=30.0, L=60.0, dtype="float32", omega=0.2)
    sim = Simulation(sc, chunk=250)
    st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, spec)))
    st = sim.run(st, 1000)
    nb, cap = sim.engine.nb, sim.capacity
    x, d, pr = st.position, st.particles.diameter, st.pairs
    (pi, pj), _, _ = jax.jit(lambda x, d: nb.sweep_pairs(x, d, cap))(x, d)
    out = {"particles": int(st.n), "pair_capacity": cap.pairs, "window": cap.window, "device": bench.device_name(),
           "windows + overflow test": best(jax.jit(lambda x: nb.sweep_windows(x, cap)[2]), x),
           "masks (count)": best(jax.jit(lambda x, d: nb.count(x, d, cap)), x, d),
           "sweep with compaction": best(jax.jit(lambda x, d: nb.sweep_pairs(x, d, cap)), x, d),
           "history carry": best(jax.jit(lambda a, b, u, c, e: carry_history(a, b, u, c, e, st.n)),
                                 pr.i, pr.j, pr.u, pi, pj),
           "whole rebuild": best(jax.jit(lambda s: sim.engine.rebuild(sim.lists, s)), st)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
