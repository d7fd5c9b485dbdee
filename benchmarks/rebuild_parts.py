"""Where the time of one neighbour rebuild goes (the bench bed, float32, flowing).

    python benchmarks/rebuild_parts.py

Times (best of 3, ms) the window set-up with its overflow test, the masks of pairs
within reach (``count``: windows + fused distance test + popcount), the whole sweep
with compaction, and the history carry, each jitted on its own."""
import json
import time

import jax

from jaxgran import core, scenes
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
    sim = Simulation(sc, chunk=250, neighbours="sweep")   # the jnp column sweep, stage by stage
    st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, spec)))
    st = sim.run(st, 1000)
    cap, pr = sim.capacity, st.pairs
    fns = core.parts(sim.model, sc.params, sim.lists, neighbours="sweep", kernel=sim.kernel)
    (pi, pj), _, _ = jax.jit(fns["sweep"])(st)
    out = {"particles": int(st.n), "pair_capacity": cap.pairs, "window": cap.window, "device": bench.device_name(),
           "windows + overflow test": best(jax.jit(fns["windows"]), st),
           "masks (count)": best(jax.jit(fns["count"]), st),
           "sweep with compaction": best(jax.jit(fns["sweep"]), st),
           "history carry": best(jax.jit(lambda a, b, u, c, e: carry_history(a, b, u, c, e, st.n)),
                                 pr.i, pr.j, pr.u, pi, pj),
           "whole rebuild": best(jax.jit(fns["rebuild"]), st)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
