"""Where the time of one step goes: neighbour rebuild, pair forces, walls, integration.

    python benchmarks/profile_step.py [--dtype float32] [--L 60] [--kernel auto|jnp] [--neighbours auto|sweep]

Each part is jitted on its own on a settled, turning drum bed and timed over repeats
(best of 5 after warm-up); the rebuild is amortised with the measured rebuild rate."""
import argparse
import json
import time

import jax

from jaxgran import core, scenes
from jaxgran.harness import bench
from jaxgran.driver import Simulation, make_particles


def best(f, *a, reps=20):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            out = f(*a)
        jax.block_until_ready(out)
        ts.append((time.perf_counter() - t0) / reps)
    return min(ts) * 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--L", type=float, default=60.0)
    ap.add_argument("--kernel", default="auto", help="pair/wall kernel: auto (native where built) or jnp")
    ap.add_argument("--neighbours", default="auto", help="builder: auto (native where built), sweep, jaxmd")
    a = ap.parse_args()
    pos, diam, spec = bench.settled_bed(30.0, a.L, 0.3, 0, "caps")
    sc = scenes.drum(D=30.0, L=a.L, dtype=a.dtype, omega=0.2)
    sim = Simulation(sc, chunk=250, neighbours=a.neighbours, kernel=a.kernel)
    st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, spec)))   # as a run does after settling
    st = sim.run(st, 500)
    r0 = int(st.n_rebuilds)
    st = sim.run(st, 500)
    rate = (int(st.n_rebuilds) - r0) / 500
    fns = core.parts(sim.model, sc.params, sim.lists, neighbours=sim.neighbours, kernel=sim.kernel)
    parts = {
        "rebuild (pair search + history carry)": jax.jit(fns["rebuild"]),
        "pair forces summed onto particles (Eqs. 1-5)": jax.jit(fns["pairs"]),
        "cylinder wall + caps": jax.jit(fns["walls"]),
        "all forces (pairs + scatter + walls + gravity)": jax.jit(fns["forces"]),
        "integrate (forces + leapfrog + NaN check)": jax.jit(fns["integrate"]),
        "full step (integrate + rebuild test, no rebuild)": jax.jit(fns["advance"]),
    }
    out = {"particles": int(st.n), "dtype": a.dtype, "device": bench.device_name(),
           **core.kernel_of(sim.model, sim.neighbours, sim.kernel), "rebuilds_per_step": rate,
           "pair_capacity": int(sim.capacity.pairs)}
    for name, f in parts.items():
        out[name] = round(best(f, st), 3)
    reb = out["rebuild (pair search + history carry)"]
    out["amortised ms/step = integrate + rate x rebuild"] = round(
        out["integrate (forces + leapfrog + NaN check)"] + rate * reb, 3)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
