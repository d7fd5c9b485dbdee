"""Where the time of one step goes: ``jaxgran profile`` (or ``python -m jaxgran.harness.profile``).

On one flowing drum bed (the E twin, or the paper-size drum), each part of the step is compiled
alone and timed inside one ``lax.scan`` of many calls (so that dispatch does not count; each call's
input is nudged by the previous output so that XLA cannot hoist it out of the loop), and the whole
step is timed the way a run executes it.  Printed: each part's time per step and its share.

Parts:

* ``pairs``: the pair law and its scatter onto particles (the native kernel where built);
* ``walls``: the curved wall, its lining and the caps;
* ``gravity+sum``: ``forces`` minus the two above (the body force and the sums of the parts);
* ``leapfrog+check``: ``integrate`` minus ``forces`` (the update and the NaN/escape test);
* ``trigger``: the rebuild test (the largest displacement since the last rebuild) every step;
* ``rebuild``: one rebuild of the pair array times the measured rebuilds per step;
* ``glue``: the whole step minus all of the above: the ``cond``, the copies and the XLA ops
  between the custom calls, the scan's own overhead;
* ``measure``: the run's measurement per sample, spread over the steps between samples.

The shares are ratios from one run, so they hold on a busy machine too; the absolute times
are this machine's at the moment (say whether it was quiet).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp
from jax import lax

from .. import config as C
from .. import core, initial, scenes
from ..driver import Simulation
from ..measures import make_measure
from ..precision import x64
from .bench import device_name, settled_bed
from ..state import make_particles

CASES = {
    # the E twin of Table I (experiments/E_small.toml): the study's typical job
    "twin": dict(config="E_small.toml"),
    # the paper-size drum of docs/performance.md: D = 30, L = 60, fill 0.3
    "paper": dict(D=30.0, L=60.0),
}


def _nudge(state, eps):
    return state.replace(position=state.position + eps)


def _time(fn, *args, repeat=3):
    out = fn(*args)
    jax.block_until_ready(out)                  # compile
    secs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        secs.append(time.perf_counter() - t0)
    return float(np.median(secs))


def _looped(part, n):
    """``part(state) -> pytree`` called ``n`` times in one scan, each call on the state nudged by
    a zero built from the previous output (a data dependence XLA cannot see through)."""
    def f(state):
        def body(eps, _):
            out = part(_nudge(state, eps))
            leaf = jax.tree_util.tree_leaves(out)[0]
            return 0.0 * jnp.sum(leaf.ravel()[:1]).astype(state.position.dtype), None
        eps, _ = lax.scan(body, jnp.zeros((), state.position.dtype), None, length=n)
        return eps
    return jax.jit(f)


def bed(case: str, experiments="experiments"):
    """(scene, simulation, flowing state, steps per measurement) of a profile case."""
    spec = CASES[case]
    if "config" in spec:
        cfg = C.load(Path(experiments) / spec["config"])
        sc = C.scene_from(cfg)
        init = initial.drum_initial(sc, C.n_particles(cfg), seed=0, arrangement=cfg["initial"]["arrangement"])
        sim = Simulation(sc, chunk=250)
        st = sim.fit(initial.settle(sim, init, stages=3, steps_per_stage=150, final_steps=150))
        every = int(round(cfg["run"]["measure_every"] * C.steps_per_revolution(cfg)))
    else:
        pos, diam, species = settled_bed(spec["D"], spec["L"])
        sc = scenes.drum(D=spec["D"], L=spec["L"], dtype="float32", omega=0.2)
        sim = Simulation(sc, chunk=250)
        st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, species)))
        every = int(round(0.05 * sc.steps_per_revolution()))
    st = sim.run(st, 1000)                      # a flowing bed and its rebuild rate
    return sc, sim, st, every


@x64
def profile(case="twin", steps=400, repeat=3, experiments="experiments"):
    sc, sim, st, every = bed(case, experiments)
    lists = sim.lists
    p = sc.params.astype(sc.jdtype)
    N = int(st.position.shape[0])
    n = int(steps)
    fns = core.parts(sim.model, p, lists, neighbours=sim.neighbours, kernel=sim.kernel)
    parts = {k: fns[k] for k in ("pairs", "forces", "trigger")}
    parts["integrate"] = lambda s: fns["integrate"](s).position
    parts["rebuild"] = lambda s: fns["rebuild"](s).pairs.i
    if "walls" in fns:
        parts["walls"] = fns["walls"]
    per = {k: _time(_looped(f, n), st, repeat=repeat) / n for k, f in parts.items()}
    meas = jax.jit(make_measure(sc))
    t_meas = _time(lambda s: jax.tree_util.tree_leaves(meas(s))[0], st, repeat=repeat)
    r0 = int(st.n_rebuilds)
    run = core.chunk(sim.model, lists, n, neighbours=sim.neighbours, kernel=sim.kernel)
    t_step = _time(run, p, st, repeat=repeat) / n
    after = run(p, st)
    rate = (int(after.n_rebuilds) - r0) / n
    walls = per.get("walls", 0.0)
    rows = {
        "pairs": per["pairs"],
        "walls": walls,
        "gravity+sum": max(per["forces"] - per["pairs"] - walls, 0.0),
        "leapfrog+check": max(per["integrate"] - per["forces"], 0.0),
        "trigger": per["trigger"],
        "rebuild": per["rebuild"] * rate,
    }
    rows["glue"] = t_step - sum(rows.values())
    rows["measure"] = t_meas / every
    total = t_step + rows["measure"]
    return dict(case=case, particles=N, pairs=int(st.pairs.i.shape[0]),
                **core.kernel_of(sim.model, sim.neighbours, sim.kernel), device=device_name(),
                step_ms=round(1e3 * t_step, 4),
                particle_steps_per_s=round(N / t_step), rebuilds_per_1000_steps=round(1e3 * rate, 2),
                rebuild_ms_per_call=round(1e3 * per["rebuild"], 3), measure_every_steps=every,
                parts_ms={k: round(1e3 * v, 4) for k, v in rows.items()},
                shares={k: round(v / total, 4) for k, v in rows.items()}, jax=jax.__version__)


def print_table(row, out=sys.stdout):
    print(f"{row['case']}: {row['particles']} particles, {row['pairs']} pair slots, kernel {row['kernel']}, "
          f"builder {row['neighbours']}, {row['device']}", file=out)
    print(f"  one step {row['step_ms']:.3f} ms ({row['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s), "
          f"{row['rebuilds_per_1000_steps']} rebuilds per 1000 steps", file=out)
    for k, ms in row["parts_ms"].items():
        print(f"  {k:15s} {ms:8.4f} ms  {100 * row['shares'][k]:5.1f} %", file=out)


def report(cases, steps=400, repeat=3, experiments="experiments", as_json=False, out=sys.stdout):
    """Profile each case and print its table (or one JSON line)."""
    for case in cases or ["twin", "paper"]:
        row = profile(case, steps, repeat, experiments)
        if as_json:
            print(json.dumps(row), file=out, flush=True)
        else:
            print_table(row, out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxgran profile", description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="twin (E_small) and/or paper")
    ap.add_argument("--steps", type=int, default=400, help="calls per timed scan (default 400)")
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats, median (default 3)")
    ap.add_argument("--experiments", default="experiments", help="folder of the Table I twins")
    ap.add_argument("--json", action="store_true", help="one JSON line per case instead of the table")
    a = ap.parse_args(argv)
    report(a.case, a.steps, a.repeat, a.experiments, a.json)


if __name__ == "__main__":
    main()
