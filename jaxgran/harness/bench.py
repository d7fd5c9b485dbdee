"""Benchmarks: particle-steps per second, peak memory and compile time.

``jaxgran bench`` prints one JSON line per case.  Every case starts from the
same settled drum bed (D = 30, L = 60 by default, the paper's mixture at fill
0.3, about 8,000 particles), spins the drum up for ``warmup`` steps (so that the
timed steps see a flowing bed and realistic rebuild rates) and then times
``steps`` steps.  The compile time is measured separately (first call).
"""
from __future__ import annotations

import json
import platform
import resource
import sys
import time

import numpy as np
import jax

from .. import initial, scenes
from ..driver import Simulation, make_particles
from ..precision import x64
from ..scene import ContactModel
from ..errors import check_interrupt

# effect sets: name -> the sub-models named off (absent from the traced step)
EFFECT_SETS = {
    "full": ContactModel(),
    "no_history": ContactModel(history="none"),
    "no_friction": ContactModel(friction="none", history="none"),
    "no_damping_no_friction": ContactModel(damping="none", friction="none", history="none"),
}


def peak_rss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2 ** 20


def device_name() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    if d.platform == "cpu":
        return f"cpu ({platform.processor() or platform.machine()}, {jax.device_count()} device(s))"
    return f"{d.platform} ({kind})"


_BED_CACHE = {}


def settled_bed(D=30.0, L=60.0, fill=0.3, seed=0, ends="caps", quick=True):
    """A settled bed (positions, diameters, species) reused by every case."""
    key = (D, L, fill, seed, ends, quick)
    if key not in _BED_CACHE:
        sc = scenes.drum(D=D, L=L, ends=ends, dtype="float32")
        n = initial.n_from_fill(fill, D, L)
        init = initial.drum_initial(sc, n, seed=seed)
        sim = Simulation(sc, chunk=200)
        kw = dict(stages=4, steps_per_stage=150, final_steps=200) if quick else {}
        st = initial.settle(sim, init, **kw)
        _BED_CACHE[key] = (np.asarray(st.position, np.float64), np.asarray(init.diameter),
                           np.asarray(init.species))
    return _BED_CACHE[key]


def run_case(name="drum", effects="full", dtype="float32", D=30.0, L=60.0, fill=0.3, ends="caps",
             steps=1000, warmup=500, batch=1, chunk=250, omega=0.2, seed=0, skin=0.3, repeat=3,
             kernel="auto", neighbours="auto"):
    """One case; the ``steps`` are timed ``repeat`` times in a row and the median is reported
    (this shared 2-core machine varies by +-30 % between runs), the single runs alongside."""
    pos, diam, spec = settled_bed(D, L, fill, seed, ends)
    sc = scenes.drum(D=D, L=L, ends=ends, dtype=dtype, omega=omega, skin=skin, contact=EFFECT_SETS[effects])
    sim = Simulation(sc, chunk=chunk, neighbours=neighbours, kernel=kernel)
    parts = make_particles(sc, diam, spec)
    st = sim.fit(sim.init_state(pos, particles=parts))     # as a run does after settling
    if batch > 1:
        st = sim.stack([st] * batch)
    t0 = time.perf_counter()
    st = sim.run(st, chunk)            # compile + first chunk
    jax.block_until_ready(st.position)
    compile_s = time.perf_counter() - t0
    st = sim.run(st, max(warmup - chunk, 0))
    jax.block_until_ready(st.position)
    r0 = int(np.max(np.asarray(st.n_rebuilds)))
    secs = []
    for _ in range(max(int(repeat), 1)):
        t0 = time.perf_counter()
        st = sim.run(st, steps)
        jax.block_until_ready(st.position)
        secs.append(time.perf_counter() - t0)
    sec = float(np.median(secs))
    n = pos.shape[0]
    rebuilds = (int(np.max(np.asarray(st.n_rebuilds))) - r0) / len(secs)
    itemsize = 4 if dtype == "float32" else 8
    state_bytes = sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(st))
    return dict(case=name, particles=n, batch=batch, steps=steps, seconds=round(sec, 3),
                particle_steps_per_s=round(n * batch * steps / sec),
                runs_particle_steps_per_s=[round(n * batch * steps / t) for t in secs],
                dtype=dtype, device=device_name(), effects=",".join(sc.effects), skin=skin,
                kernel=sim.kernel, neighbours=sim.neighbours,
                peak_rss_mb=round(peak_rss_mb(), 1), compile_s=round(compile_s, 2),
                state_bytes_per_particle=round(state_bytes / (n * batch), 1),
                pair_capacity=int(sim.capacity.pairs), rebuilds_per_1000_steps=round(1000 * rebuilds / steps, 1),
                replays=sim.stats["replays"], jax=jax.__version__, itemsize=itemsize)


def default_cases(quick=False):
    """The cases of ``jaxgran bench`` (``quick``: fewer steps, for smoke tests)."""
    s = dict(steps=200, warmup=250, chunk=100, repeat=1) if quick else {}
    cases = [dict(name="drum", effects=e, dtype="float32", **s) for e in EFFECT_SETS]
    cases += [dict(name="drum", effects="full", dtype="float64", **s),
              dict(name="drum_periodic", effects="full", dtype="float32", ends="periodic", **s),
              # the E twin of the Table I study (experiments/E_small.toml's drum, about 2,350 particles)
              dict(name="twin", effects="full", dtype="float32", D=15.0, **s)]
    return cases


@x64
def main(cases=None, out=sys.stdout, **common):
    for c in (cases or default_cases()):
        check_interrupt()
        c = {**c, **common}
        row = run_case(**c)
        print(json.dumps(row), file=out, flush=True)
