"""Whole-step time of the E twin at one neighbour skin (one process; alternate skins in a shell loop):

    for r in 1 2; do for s in 0.2 0.3 0.45 0.6; do
        JAXGRAN_NATIVE_THREADS=1 taskset -c 0 python benchmarks/skin_sweep.py $s 1500; done; done

Settles the twin of experiments/E_small.toml with ``scene.skin`` set, flows 1,000 steps, then times three
runs of STEPS steps; prints the times per step, the rebuilds per 1,000 steps and the pair slots."""
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxgran import config as C, initial
from jaxgran.driver import Simulation
skin = float(sys.argv[1]); n = int(sys.argv[2])
cfg = C.load(Path(__file__).resolve().parent.parent / "experiments" / "E_small.toml", [f"scene.skin={skin}"])
sc = C.scene_from(cfg)
init = initial.drum_initial(sc, C.n_particles(cfg), seed=0, arrangement="mixed")
sim = Simulation(sc, chunk=250)
st = sim.fit(initial.settle(sim, init, stages=3, steps_per_stage=150, final_steps=150))
st = sim.run(st, 1000); jax.block_until_ready(st.position)
st = sim.fit(st)
r0 = int(st.n_rebuilds)
t = []
for k in range(3):
    t0 = time.perf_counter(); st = sim.run(st, n); jax.block_until_ready(st.position); t.append((time.perf_counter() - t0) / n)
print(json.dumps(dict(skin=skin, ms=[round(x * 1e3, 4) for x in t], rebuilds_per_1000=round(1000 * (int(st.n_rebuilds) - r0) / (3 * n), 1),
                      slots=int(st.pairs.i.shape[0]), used=int(np.sum(np.asarray(st.pairs.i) < st.position.shape[0])))))
