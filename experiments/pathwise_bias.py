"""How far the pathwise (autodiff) derivative drifts from central differences in a flowing drum.

    python experiments/pathwise_bias.py [--steps 20,50,100,200,300] [--seeds 4] [--json out.json]

An 80-particle periodic drum (D = 8, L = 8, float64, the full model with its events: normal
damping switching on at contact onset, the history reset at |u| = u_reset, Coulomb caps) is
settled and turned for 400 steps; from there the kinetic energy after n steps is
differentiated with respect to mu (all pairs) and gamma_s_bb, pathwise and by central
differences (relative step 1e-4), for several seeds.  Printed per n: the median and the
largest relative difference over seeds.  The events make the trajectory piecewise smooth;
chaos makes both derivatives grow; the difference says where the pathwise number stops
meaning the derivative of this trajectory.
"""
import argparse
import json
import time

import numpy as np

import jaxgran as jg
from jaxgran import initial, measures, scenes, sensitivity as S


def ke(s):
    return measures.kinetic_energy(s)[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", default="20,50,100,200,300", help="horizons (steps)")
    ap.add_argument("--seeds", type=int, default=4, help="initial states")
    ap.add_argument("--json", help="write the table here")
    a = ap.parse_args(argv)
    horizons = [int(x) for x in a.steps.split(",")]
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", omega=0.2, dtype="float64")
    rows = []
    t0 = time.perf_counter()
    for seed in range(a.seeds):
        sim = jg.Simulation(sc, chunk=200)
        st = initial.settle(sim, initial.drum_initial(sc, 80, seed=seed), stages=1, steps_per_stage=200,
                            final_steps=200)
        st = sim.run(st, 400)
        for n in horizons:
            theta = {"mu": 0.1, "gamma_s.bb": 10.0}
            val, g = S.pathwise(sim, st, ke, n, theta)
            for k, v in theta.items():
                h = 1e-4 * v
                up = S.pathwise(sim, st, ke, n, {**theta, k: v + h})[0]
                dn = S.pathwise(sim, st, ke, n, {**theta, k: v - h})[0]
                fd = (up - dn) / (2 * h)
                rows.append(dict(seed=seed, steps=n, param=k, pathwise=g[k], central=fd,
                                 rel_diff=abs(g[k] - fd) / max(abs(fd), 1e-12)))
    out = []
    for n in horizons:
        for k in ("mu", "gamma_s.bb"):
            r = np.array([x["rel_diff"] for x in rows if x["steps"] == n and x["param"] == k])
            out.append(dict(steps=n, param=k, median_rel_diff=float(np.median(r)), max_rel_diff=float(r.max())))
            print(f"n = {n:4d}  d KE / d {k:10s}  |pathwise - central| / |central|: median {np.median(r):.3g}, "
                  f"max {r.max():.3g}  ({a.seeds} seeds)", flush=True)
    res = dict(command="python experiments/pathwise_bias.py " + " ".join(argv or []), table=out, rows=rows,
               wall_s=time.perf_counter() - t0)
    if a.json:
        open(a.json, "w").write(json.dumps(res, indent=1))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
