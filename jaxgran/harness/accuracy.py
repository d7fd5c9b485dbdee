"""What accuracy costs: error against wall-clock cost for the choices a user makes.

``jaxgran accuracy [--quick]`` measures, on this machine,

1. **pair collisions** (analytic reference): restitution e and contact time t_c against
   the linear spring-dashpot solution, for dt in {0.0005, 0.001, 0.0025, 0.005, 0.0075}
   at k_n = 1000 and for k_n = 10^4, 10^5 with dt scaled by sqrt(1000/k_n) (ten times
   stiffer needs a sqrt(10) smaller step for the same steps per contact), in float32 and
   float64;
2. **energy drift** of an undamped, frictionless bed bouncing in a smooth drum at rest
   (reference: exact conservation), float32 and float64, for each dt;
3. **drum observables** (reference: a converged run, smallest dt, float64): the mean S_r,
   the dynamic angle of repose and the flowing-layer speed over a window of revolutions,
   each with the standard error over an ensemble of seeds, for dt, dtype, skin and the
   effect set; cost as seconds per revolution and particle-steps/s.

It writes ``accuracy.json``, ``accuracy_tables.md`` and ``accuracy.png`` into ``--out``.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import jax

from .. import scenes
from ..driver import Simulation
from ..scene import ContactModel, Cylinder, D_SMALL, Species, default_params, make_scene
from ..precision import x64
from ..errors import check_interrupt
from .. import config as C
from .. import initial
from ..ensemble import Ensemble, members

DT_LIST = (0.0005, 0.001, 0.0025, 0.005, 0.0075)


def analytic_collision(m_eff, k_n=1000.0, gamma_n=5.0):
    """(e, t_c) of the linear spring-dashpot: omega = sqrt(k/m - (g/2m)^2), e = exp(-pi beta/omega)."""
    beta = gamma_n / (2 * m_eff)
    w = math.sqrt(k_n / m_eff - beta ** 2)
    return math.exp(-math.pi * beta / w), math.pi / w


def crossings(t, gap):
    s = np.sign(gap)
    k = np.nonzero(s[:-1] != s[1:])[0]
    return t[k] + (t[k + 1] - t[k]) * gap[k] / (gap[k] - gap[k + 1])


def collide_pair(d1, d2, dt, v0=1.0, dtype="float64", phase=0.0, **params):
    """Head-on collision in free space; returns (e, t_c, m_eff) measured from the trajectory.

    ``phase`` in [0, 1) shifts the moment of first touch relative to the step grid (the
    discrete restitution depends on it: with the default gap the touch falls on a step)."""
    sc = scenes.box_scene(half=8.0, dt=dt, dtype=dtype, **params)
    sim = Simulation(sc)
    gap0 = 0.3 - phase * v0 * dt
    x = 0.5 * (0.5 * (d1 + d2) + gap0)
    st = sim.init_state([[-x, 0, 0], [x, 0, 0]], [[v0 / 2, 0, 0], [-v0 / 2, 0, 0]],
                        diameter=[d1, d2], species=[0 if d1 < 1.5 else 1, 0 if d2 < 1.5 else 1])
    tc_est = analytic_collision(0.5, params.get("k_n", 1000.0), params.get("gamma_n", 5.0))[1]
    n = int(round((gap0 / v0 + 3 * max(tc_est, 0.02)) / dt))
    s, rec = sim.rollout(sc.params, st, n, record=lambda s: (s.position, s.velocity))
    pos, vel = (np.asarray(a, np.float64) for a in rec)
    t = dt * np.arange(1, n + 1)
    tcs = crossings(t, (pos[:, 1, 0] - pos[:, 0, 0]) - 0.5 * (d1 + d2))
    if len(tcs) != 2:
        raise RuntimeError(f"expected one contact, saw {len(tcs)} crossings")
    m = sc.density * math.pi * np.array([d1, d2]) ** 3 / 6
    return (vel[-1, 1, 0] - vel[-1, 0, 0]) / v0, tcs[1] - tcs[0], m[0] * m[1] / (m[0] + m[1])


def collide_wall(d, dt, v0=1.0, dtype="float64", phase=0.0, **params):
    """A sphere dropped (no gravity) onto a smooth plane; returns (e, t_c, m)."""
    sc = scenes.floor_scene(rough=False, dt=dt, dtype=dtype, **params)
    sim = Simulation(sc)
    st = sim.init_state([[0, 0.5 * d + 0.3 - phase * v0 * dt, 0]], [[0, -v0, 0]], diameter=[d], species=[0])
    tc_est = analytic_collision(1.0, params.get("k_n", 1000.0), params.get("gamma_n", 5.0))[1]
    n = int(round((0.3 / v0 + 3 * max(tc_est, 0.02)) / dt))
    s, rec = sim.rollout(sc.params, st, n, record=lambda s: (s.position, s.velocity))
    pos, vel = (np.asarray(a, np.float64) for a in rec)
    t = dt * np.arange(1, n + 1)
    tcs = crossings(t, pos[:, 0, 1] - 0.5 * d)
    if len(tcs) != 2:
        raise RuntimeError(f"expected one contact, saw {len(tcs)} crossings")
    return vel[-1, 0, 1] / v0, tcs[1] - tcs[0], sc.density * math.pi * d ** 3 / 6


def collision_table(dts=DT_LIST, kns=(1000.0, 1e4, 1e5), dtypes=("float64", "float32"), phases=(0.0, 0.5)):
    """Errors of e and t_c, averaged over the touch phases (``e_spread``: max - min over phases)."""
    rows = []
    DS, DB = D_SMALL, 1.8 * D_SMALL
    cases = {"small-small": (DS, DS), "small-big": (DS, DB), "big-big": (DB, DB), "particle-wall": None}
    for kn in kns:
        scale = math.sqrt(1000.0 / kn)
        for dt0 in dts:
            dt = dt0 * scale
            for dtype in dtypes:
                for name, dd in cases.items():
                    check_interrupt()
                    try:
                        es, tcs = [], []
                        for ph in phases:
                            if dd is None:
                                e, tc, m = collide_wall(DS, dt, dtype=dtype, phase=ph, k_n=kn)
                            else:
                                e, tc, m = collide_pair(*dd, dt, dtype=dtype, phase=ph, k_n=kn)
                            es.append(e)
                            tcs.append(tc)
                    except Exception as ex:     # a dt the scene refuses is a row too
                        rows.append(dict(k_n=kn, dt=dt, dtype=dtype, case=name, error=str(ex).split(":")[0]))
                        continue
                    jax.clear_caches()      # ~240 small programs: without this LLVM runs out of memory
                    e_th, tc_th = analytic_collision(m, kn)
                    ee = np.asarray(es) / e_th - 1
                    rows.append(dict(k_n=kn, dt=dt, dt_equiv=dt0, dtype=dtype, case=name,
                                     steps_per_contact=tc_th / dt, e=float(np.mean(es)), e_err=float(ee.mean()),
                                     e_spread=float(ee.max() - ee.min()),
                                     tc_err=float(np.mean(tcs) / tc_th - 1)))
    return rows


def _smooth_drum(dt, dtype, D=10.0, L=10.0):
    params = default_params(2, gamma_n=0.0, gamma_s=0.0, k_s=0.0, omega=0.0)
    return make_scene(species=(Species("small", D_SMALL), Species("big", 1.8 * D_SMALL)), params=params,
                      cylinder=Cylinder(D, L, ends="caps", rough=False), dt=dt, dtype=dtype,
                      contact=ContactModel(damping="none", friction="none", history="none"))


def total_energy(sc, st):
    """Kinetic + gravitational + spring energy (O(N^2) numpy: small systems only).

    The leapfrog velocity is the half-step one; the kinetic energy uses the mean of the
    two half steps around t, which is second-order accurate."""
    x = np.asarray(st.position, np.float64)
    d = np.asarray(st.particles.diameter, np.float64)
    m = np.asarray(st.particles.mass, np.float64)
    kn = float(np.asarray(sc.params.k_n)[0, 0])
    g = np.asarray(sc.params.gravity, np.float64)
    pe = -np.sum(m * (x @ g))
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    ov = np.clip(0.5 * (d[:, None] + d[None]) - r, 0, None)
    np.fill_diagonal(ov, 0)
    pe += 0.25 * kn * np.sum(ov ** 2)
    cyl = sc.cylinder
    rho = np.hypot(x[:, 0], x[:, 1])
    pe += 0.5 * kn * np.sum(np.clip(rho + 0.5 * d - cyl.R, 0, None) ** 2)
    pe += 0.5 * kn * np.sum(np.clip(0.5 * d - x[:, 2], 0, None) ** 2)
    pe += 0.5 * kn * np.sum(np.clip(x[:, 2] + 0.5 * d - cyl.L, 0, None) ** 2)
    return pe


def energy_drift(dt, dtype, n=150, t_total=20.0, seed=0):
    """Relative drift of total energy of an undamped frictionless bed over ``t_total``."""
    sc = _smooth_drum(dt, dtype)
    init = initial.drum_initial(sc, n, seed=seed, v_scale=1.0)
    sim = Simulation(sc, chunk=max(1, int(round(1.0 / dt))))
    st = sim.init_state(init.position, init.velocity, diameter=init.start_diameter, species=init.species)

    def energy(s0):
        # advance one step to get v(t + dt/2); E(t) uses the average of the two half steps
        s1 = sim.run(s0, 1, chunk=1)
        v = 0.5 * (np.asarray(s0.velocity, np.float64) + np.asarray(s1.velocity, np.float64))
        m = np.asarray(s0.particles.mass, np.float64)
        return total_energy(sc, s0) + 0.5 * np.sum(m * np.sum(v ** 2, 1))

    e0 = energy(st)
    t0 = time.perf_counter()
    n_steps = int(round(t_total / dt))
    st = sim.run(st, n_steps)
    jax.block_until_ready(st.position)
    sec = time.perf_counter() - t0
    e1 = energy(st)
    return dict(dt=dt, dtype=dtype, drift=(e1 - e0) / abs(e0), steps=n_steps, seconds=sec)


# ------------------------------------------------------------------------- drum
def drum_case(dt=0.005, dtype="float32", skin=0.3, effects="full", seeds=4, window=(1.0, 4.0),
              D=12.0, L=10.0, fill=0.35, sharded=True):
    """Mean S_r, repose angle and flowing-layer speed over ``window`` revolutions, with
    standard errors over ``seeds`` members run as one ensemble."""
    sets = [f"scene.D={D}", f"scene.L={L}", "scene.ends='periodic'", f"initial.fill={fill}",
            f"scene.dt={dt}", f"scene.dtype='{dtype}'", f"scene.skin={skin}", "run.measure_every=0.05",
            "run.settle_stages=4"]
    if effects == "no_history":
        sets += ["params.k_s=0.0", "scene.history='none'"]
    cfg = C.load(None, sets)
    mem = members(cfg, seeds=seeds)
    ens = Ensemble(cfg, mem, sharded=sharded, log=lambda *a: None)
    ens.settle()
    t0 = time.perf_counter()
    ens.run(revolutions=window[1], progress=False)
    sec = time.perf_counter() - t0
    rev = np.asarray(ens.series["revolutions"])
    sel = (rev >= window[0]) & (rev <= window[1])
    out = dict(dt=dt, dtype=dtype, skin=skin, effects=effects, seeds=seeds, window=list(window),
               particles=int(ens.state.position.shape[1]),
               seconds_per_revolution=sec / window[1] / seeds,
               particle_steps_per_s=ens.state.position.shape[1] * seeds * window[1] * ens.spr / sec)
    for k in ("S_r", "repose_deg", "surface_speed"):
        y = np.stack(ens.series[k], 1)[:, sel].mean(1)
        out[k] = float(y.mean())
        out[k + "_sem"] = float(y.std(ddof=1) / math.sqrt(seeds))
    return out


def drum_table(quick=True):
    seeds = 4 if quick else 8
    window = (1.0, 4.0) if quick else (5.0, 20.0)
    cases = [dict(dt=0.0025, dtype="float64", tag="reference")]
    cases += [dict(dt=dt, dtype="float32") for dt in (0.0025, 0.005, 0.0075)]
    cases += [dict(dt=0.005, dtype="float64"), dict(dt=0.005, dtype="float32", skin=0.6),
              dict(dt=0.005, dtype="float32", effects="no_history")]
    rows = []
    for c in cases:
        tag = c.pop("tag", "")
        r = drum_case(seeds=seeds, window=window, **c)
        r["tag"] = tag
        rows.append(r)
        print(json.dumps(r), flush=True)
    return rows


# ------------------------------------------------------------------------ report
def write_report(res, out: Path):
    out.mkdir(parents=True, exist_ok=True)
    (out / "accuracy.json").write_text(json.dumps(res, indent=1))
    L = ["<!-- generated by `jaxgran accuracy`; do not edit by hand -->", ""]
    L += ["### Pair collisions against the analytic spring-dashpot", "",
          "e error: mean over the touch phases measured (on a step, half-way between steps); spread: their "
          "difference; '-' where only the touch-on-a-step phase was measured.", "",
          "| k_n | dt | steps/contact | dtype | case | e error | e spread | t_c error |", "|---|---|---|---|---|---|---|---|"]
    for r in res.get("collisions", []):
        if "error" in r:
            L.append(f"| {r['k_n']:g} | {r['dt']:.3g} | - | {r['dtype']} | {r['case']} | refused: {r['error']} | | |")
        else:
            L.append(f"| {r['k_n']:g} | {r['dt']:.3g} | {r['steps_per_contact']:.1f} | {r['dtype']} | {r['case']} | "
                     f"{100 * r['e_err']:+.2f} % | {_spread(r)} | {100 * r['tc_err']:+.2f} % |")
    L += ["", "### Energy drift, undamped frictionless bed (150 particles, 20 time units)", "",
          "| dt | dtype | relative drift | steps | seconds |", "|---|---|---|---|---|"]
    for r in res.get("energy", []):
        L.append(f"| {r['dt']:g} | {r['dtype']} | {r['drift']:+.2e} | {r['steps']} | {r['seconds']:.1f} |")
    if res.get("drum"):
        ref = next(r for r in res["drum"] if r["tag"] == "reference")
        L += ["", f"### Drum observables (periodic drum D = 12, L = 10, {ref['particles']} particles, "
              f"{ref['seeds']} seeds, revolutions {ref['window'][0]:g}-{ref['window'][1]:g})", "",
              "| dt | dtype | skin | effects | S_r | repose (deg) | flow speed | s/rev/member | p-steps/s |",
              "|---|---|---|---|---|---|---|---|---|"]
        for r in res["drum"]:
            L.append(f"| {r['dt']:g} | {r['dtype']} | {r['skin']} | {r['effects']}{' (ref)' if r['tag'] else ''} | "
                     f"{r['S_r']:.3f} ± {r['S_r_sem']:.3f} | {r['repose_deg']:.1f} ± {r['repose_deg_sem']:.1f} | "
                     f"{r['surface_speed']:.3f} ± {r['surface_speed_sem']:.3f} | {r['seconds_per_revolution']:.1f} | "
                     f"{r['particle_steps_per_s']:,.0f} |")
    (out / "accuracy_tables.md").write_text("\n".join(L) + "\n")
    plot_report(res, out / "accuracy.png")


def _spread(r):
    return f"{100 * r['e_spread']:.2f} %" if "e_spread" in r else "-"


def plot_report(res, path):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(15, 4.5))
    axs = fig.subplots(1, 3 if res.get("drum") else 2)
    ax = axs[0]
    for kn, mk in ((1000.0, "o"), (1e4, "s"), (1e5, "^")):
        for dtype, ls in (("float64", "-"), ("float32", "--")):
            rows = [r for r in res.get("collisions", []) if "error" not in r and r["k_n"] == kn and r["dtype"] == dtype
                    and r["case"] == "small-small"]
            if rows:
                ax.loglog([1 / r["dt"] for r in rows], [abs(r["e_err"]) + 1e-9 for r in rows], ls, marker=mk,
                          label=f"k_n={kn:g} {dtype}")
    ax.set_xlabel("cost: steps per time unit (1/dt)")
    ax.set_ylabel("|restitution error|, small-small")
    ax.legend(fontsize=7)
    ax = axs[1]
    for dtype, mk in (("float64", "o"), ("float32", "s")):
        rows = [r for r in res.get("energy", []) if r["dtype"] == dtype]
        ax.loglog([r["seconds"] for r in rows], [abs(r["drift"]) + 1e-12 for r in rows], marker=mk, label=dtype)
        for r in rows:
            ax.annotate(f"dt={r['dt']:g}", (r["seconds"], abs(r["drift"]) + 1e-12), fontsize=6)
    ax.set_xlabel("wall-clock seconds (20 time units, 150 particles)")
    ax.set_ylabel("|relative energy drift|")
    ax.legend(fontsize=7)
    if res.get("drum"):
        ax = axs[2]
        ref = next(r for r in res["drum"] if r["tag"] == "reference")
        for r in res["drum"]:
            err = abs(r["S_r"] - ref["S_r"])
            bar = math.hypot(r["S_r_sem"], ref["S_r_sem"])
            ax.errorbar(r["seconds_per_revolution"], err, yerr=bar, fmt="o")
            ax.annotate(f"{r['dt']:g} {r['dtype'][-2:]} s{r['skin']} {r['effects']}", (r["seconds_per_revolution"], err),
                        fontsize=6)
        ax.set_xscale("log")
        ax.set_xlabel("seconds per revolution per member (this CPU)")
        ax.set_ylabel("|S_r - S_r(reference)| (bar: 1 s.e.)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


@x64
def main(quick=False, out="runs/accuracy", parts=("collisions", "energy", "drum")):
    """Recompute ``parts`` and merge them into ``out/accuracy.json`` (others are kept)."""
    out = Path(out)
    f = out / "accuracy.json"
    res = json.loads(f.read_text()) if f.exists() else {}
    res.update({"device": jax.devices()[0].platform, "jax": jax.__version__})
    if "collisions" in parts:
        print("jaxgran accuracy: pair collisions ...", flush=True)
        res["collisions"] = collision_table(dts=DT_LIST, kns=(1000.0, 1e4, 1e5))
    if "energy" in parts:
        print("jaxgran accuracy: energy drift ...", flush=True)
        res["energy"] = [energy_drift(dt, dtype, t_total=5.0 if quick else 20.0)
                         for dtype in ("float64", "float32") for dt in (0.001, 0.0025, 0.005, 0.0075)]
    if "drum" in parts:
        print("jaxgran accuracy: drum observables ...", flush=True)
        res["drum"] = drum_table(quick=quick)
    write_report(res, out)
    print(f"jaxgran accuracy: wrote {out / 'accuracy_tables.md'}, {out / 'accuracy.png'}")
    return res
