"""jaxgran against LAMMPS GRANULAR where the two laws coincide, side by side.

Install (once, into the project's venv; LAMMPS's PyPI wheel needs an MPICH runtime):

    .venv/bin/pip install 'lammps==2025.7.22.4.0' 'mpich>=4,<6'
    .venv/bin/python benchmarks/lammps/compare.py [--quick] [--json out.json]

The law jaxgran runs here is ``scene.history = "lammps"`` (LAMMPS ``tangential
linear_history`` with ``damping velocity``: one cap on -k_t xi - gamma_t v_t, the spring
rescaled to the cap, history rotated, no reset), normal ``hooke`` with velocity damping
(Eqs. 1-2 of the paper); gamma_t = x_gamma_t * gamma_n, so x_gamma_t = gamma_s / gamma_n.
Integrators differ: LAMMPS velocity-Verlet (fix nve/sphere), jaxgran Rapaport's leapfrog.

Cases (each printed as one line per code, then a JSON summary):
1. head-on collisions of small-small, small-big and big-big pairs and of a small sphere
   against a flat wall: restitution e and contact time (and the analytic values);
2. a small sphere launched sliding (v = 1, no spin) on a rough floor under gravity: the
   speed once it rolls (5/7 for a solid sphere) and the time it slid;
3. a small sphere with its spin frozen on the rotating wall: the angle at which it is held
   (LAMMPS's law and the paper's, whose separate caps on f_v and f_h double the grip);
4. the 8,000-particle drum D = 30, L = 60 (axially periodic, smooth curved wall as a
   rotating LAMMPS region wall with the big-big wall coefficients for every particle),
   from one settled bed: bed tilt (free-surface angle) and the centre-of-mass angle about
   the axis over t = 30-50, and particle-steps/s of each code, measured in this run.
5. rolling resistance (``rolling sds``, the deck ``rolling_sds.in`` beside this script): a small
   sphere launched rolling without slipping on a rough floor stops where a constant rolling torque
   mu_r |f_n| R says it must (``--case rolling``)
6. cohesion (``normal dmt``, the deck ``cohesion_dmt.in``): two spheres leaving the DMT rest overlap
   just below and just above the analytic escape speed stay bound or separate, in jaxgran (jnp and
   native) and in LAMMPS alike, their separations step by step side by side (``--case cohesion``)
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

# the lammps wheel links libmpi.so.12, which the mpich wheel puts in <venv>/lib
for lib in (Path(sys.prefix) / "lib" / "libmpi.so.12",):
    if lib.exists():
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran import initial, measures, scenes  # noqa: E402
from jaxgran.harness import accuracy  # noqa: E402
from jaxgran.scene import ContactModel, D_SMALL  # noqa: E402

K_N, G_N, K_S, U_RESET = 1000.0, 5.0, 500.0, 0.1
GS = {"ss": 2.0, "sb": 2.0, "bb": 10.0}
MU = {"ss": 0.1, "sb": 0.1, "bb": 0.5}
RHO = 6.0 / (math.pi * D_SMALL ** 3)       # unit mass for a nominal small sphere (jaxgran's density)
LAMMPS_LAW = ContactModel(history="lammps")


def lammps(dt, *, boundary="f f f", box=(-8, 8, -8, 8, -8, 8), types=2):
    from lammps import lammps as L
    lmp = L(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    for c in ("units lj", "atom_style sphere", "dimension 3", f"boundary {boundary}", "atom_modify map array",
              f"region box block {' '.join(map(str, box))}", f"create_box {types} box", "comm_modify vel yes",
              f"timestep {dt}", "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes"):
        lmp.command(c)
    return lmp


def granular(pair):
    """LAMMPS granular coefficients of a species pair (or the wall: pair = 'bb' values)."""
    return (f"hooke {K_N} {G_N} tangential linear_history {K_S} {GS[pair] / G_N} {MU[pair]} "
            f"damping velocity")


def pair_coeffs(lmp):
    lmp.command("pair_style granular")
    for (a, b), p in {(1, 1): "ss", (1, 2): "sb", (2, 2): "bb"}.items():
        lmp.command(f"pair_coeff {a} {b} {granular(p)}")


def add_atoms(lmp, pos, diam, species, vel=None):
    for k, (x, d, s) in enumerate(zip(pos, diam, species)):
        lmp.command(f"create_atoms {int(s) + 1} single {x[0]:.10g} {x[1]:.10g} {x[2]:.10g} units box")
        lmp.command(f"set atom {k + 1} diameter {d:.10g} density {RHO:.10g}")
    if vel is not None:
        v = lmp.numpy.extract_atom("v")
        v[:] = vel


def run_steps(lmp, n, every=1):
    rec = []
    for _ in range(n // every):
        lmp.command(f"run {every} pre no post no")
        rec.append((lmp.numpy.extract_atom("x").copy(), lmp.numpy.extract_atom("v").copy()))
    return rec


# ----------------------------------------------------------------------------- 1. collisions
def lammps_collision(d1, d2, dt, v0=1.0, wall=False):
    lmp = lammps(dt)
    pair_coeffs(lmp)
    if wall:
        lmp.command(f"fix w all wall/gran granular {granular('ss')} yplane 0 NULL")
        add_atoms(lmp, [[0, 0.5 * d1 + 0.3, 0]], [d1], [0], vel=[[0, -v0, 0]])
    else:
        x = 0.5 * (0.5 * (d1 + d2) + 0.3)
        add_atoms(lmp, [[-x, 0, 0], [x, 0, 0]], [d1, d2], [0 if d1 < 1.5 else 1, 0 if d2 < 1.5 else 1],
                  vel=[[v0 / 2, 0, 0], [-v0 / 2, 0, 0]])
    lmp.command("fix 1 all nve/sphere")
    n = int(round((0.3 / v0 + 0.5) / dt))
    rec = run_steps(lmp, n)
    t = dt * np.arange(1, n + 1)
    if wall:
        gap = np.array([x[0, 1] for x, _ in rec]) - 0.5 * d1
        v_end = rec[-1][1][0, 1] / v0
    else:
        gap = np.array([x[1, 0] - x[0, 0] for x, _ in rec]) - 0.5 * (d1 + d2)
        v_end = (rec[-1][1][1, 0] - rec[-1][1][0, 0]) / v0
    tc = accuracy.crossings(t, gap)
    lmp.close()
    return v_end, tc[1] - tc[0]


def collisions(dt=0.005):
    rows = []
    ds, db = D_SMALL - 0.1, 1.8 * D_SMALL - 0.1
    for name, d1, d2 in (("small-small", ds, ds), ("small-big", ds, db), ("big-big", db, db), ("small-wall", ds, None)):
        if d2 is None:
            e_j, tc_j, m = accuracy.collide_wall(d1, dt, k_n=K_N, gamma_n=G_N)
            e_l, tc_l = lammps_collision(d1, None, dt, wall=True)
        else:
            e_j, tc_j, m = accuracy.collide_pair(d1, d2, dt, k_n=K_N, gamma_n=G_N)
            e_l, tc_l = lammps_collision(d1, d2, dt)
        e_a, tc_a = accuracy.analytic_collision(m, K_N, G_N)
        rows.append(dict(case=name, e_analytic=e_a, e_jaxgran=e_j, e_lammps=e_l, tc_analytic=tc_a,
                         tc_jaxgran=tc_j, tc_lammps=tc_l))
        print(f"{name:12s} e: analytic {e_a:.4f}  jaxgran {e_j:.4f}  LAMMPS {e_l:.4f}   "
              f"t_c: analytic {tc_a:.4f}  jaxgran {tc_j:.4f}  LAMMPS {tc_l:.4f}", flush=True)
    return rows


# ----------------------------------------------------------------------------- 2. sliding sphere
def sliding(dt=0.005, t_end=2.0, v0=1.0):
    d = D_SMALL - 0.1
    g = 5.0
    y0 = 0.5 * d - (RHO * math.pi * d ** 3 / 6) * g / K_N       # resting overlap
    n = int(round(t_end / dt))
    sc = scenes.floor_scene(rough=True, dt=dt, dtype="float64", contact=LAMMPS_LAW, gravity=(0.0, -g, 0.0),
                            k_n=K_N, gamma_n=G_N, k_s=K_S, gamma_s=np.array([[2.0, 2.0], [2.0, 10.0]]),
                            mu=np.array([[0.1, 0.1], [0.1, 0.5]]))
    sim = jg.Simulation(sc)
    st = sim.init_state([[0, y0, 0]], [[v0, 0, 0]], diameter=[d], species=[0])
    _, rec = sim.rollout(sc.params, st, n, record=lambda s: (s.velocity, s.omega))
    vj = np.asarray(rec[0])[:, 0, 0]
    wj = np.asarray(rec[1])[:, 0, 2]
    lmp = lammps(dt, box=(-2, 10, -1, 3, -2, 2))
    pair_coeffs(lmp)
    lmp.command(f"fix w all wall/gran granular {granular('ss')} yplane 0 NULL")
    lmp.command(f"fix g all gravity {g} vector 0 -1 0")
    add_atoms(lmp, [[0, y0, 0]], [d], [0], vel=[[v0, 0, 0]])
    lmp.command("fix 1 all nve/sphere")
    rec = run_steps(lmp, n, every=1)
    vl = np.array([v[0, 0] for _, v in rec])
    lmp.close()

    def slid(v, w):   # time until the contact point stops slipping: v + w r ~ 0
        slip = np.abs(v + w * 0.5 * d) if w is not None else None
        k = np.argmax(slip < 1e-3 * v0) if slip is not None and np.any(slip < 1e-3 * v0) else len(v) - 1
        return dt * (k + 1)

    out = dict(v_roll_theory=5 / 7 * v0, v_end_jaxgran=float(vj[-1]), v_end_lammps=float(vl[-1]),
               slid_until_jaxgran=slid(vj, wj),
               v_at_0p3_jaxgran=float(vj[int(0.3 / dt) - 1]), v_at_0p3_lammps=float(vl[int(0.3 / dt) - 1]))
    print(f"sliding      v_end: theory {5 / 7 * v0:.4f}  jaxgran {vj[-1]:.4f}  LAMMPS {vl[-1]:.4f};  "
          f"v(t=0.3): jaxgran {out['v_at_0p3_jaxgran']:.4f}  LAMMPS {out['v_at_0p3_lammps']:.4f}", flush=True)
    return out


# ----------------------------------------------------------------------------- 3. hold angle
def hold(dt=0.005, D=10.0, omega=0.2, t_end=60.0, window=(20.0, 60.0)):
    """A small sphere with its spin frozen on the rotating smooth wall: it slides and is held
    where gravity balances the friction; the mean angle from the bottom over ``window``
    (tan = mu for LAMMPS's single cap; the paper's separate caps add the spring's mu)."""
    d = D_SMALL - 0.1
    R = D / 2
    y0 = -(R - 0.5 * d + 0.01)
    n = int(round(t_end / dt))
    every = int(round(0.5 / dt))
    out = {}
    for law, cm in (("lammps", LAMMPS_LAW), ("paper", ContactModel())):
        sc = scenes.drum(D=D, L=8.0, omega=omega, ends="periodic", dtype="float64", dt=dt, wall_type="smooth",
                         wall="own", contact=cm)
        sim = jg.Simulation(sc, chunk=every)
        parts = jg.make_particles(sc, [d], [0], frozen_spin=[0])
        st = sim.init_state([[0.0, y0, 2.0]], [[0.0, 0.0, 0.0]], particles=parts, omega=np.zeros((1, 3)))
        ang = []
        for k in range(n // every):
            st = sim.run(st, every)
            if window[0] <= (k + 1) * every * dt <= window[1]:
                x = np.asarray(st.position)[0]
                ang.append(math.degrees(math.atan2(x[0], -x[1])))
        out[f"jaxgran_{law}_law"] = float(np.mean(ang))
    lmp = lammps(dt, boundary="f f p", box=(-R - 1, R + 1, -R - 1, R + 1, 0, 8.0))
    pair_coeffs(lmp)
    lmp.command(f"variable theta equal {omega}*elapsed*dt")
    lmp.command(f"region drum cylinder z 0 0 {R} INF INF side in move NULL NULL NULL rotate v_theta 0 0 0 0 0 1")
    lmp.command(f"fix w all wall/gran/region granular {granular('ss')} region drum")
    lmp.command("fix g all gravity 5.0 vector 0 -1 0")
    add_atoms(lmp, [[0.0, y0, 2.0]], [d], [0])
    lmp.command("fix 1 all nve")          # translation only: the spin stays frozen at zero
    ang = []
    for k in range(n // every):
        lmp.command(f"run {every} pre no post no")
        if window[0] <= (k + 1) * every * dt <= window[1]:
            x = lmp.numpy.extract_atom("x")[0]
            ang.append(math.degrees(math.atan2(x[0], -x[1])))
    lmp.close()
    out["lammps"] = float(np.mean(ang))
    out["atan_mu"] = math.degrees(math.atan(MU["ss"]))
    out["atan_2mu"] = math.degrees(math.atan(2 * MU["ss"]))
    print(f"hold angle   (deg, spin frozen, mu = {MU['ss']}): atan(mu) {out['atan_mu']:.2f}  LAMMPS {out['lammps']:.2f}  "
          f"jaxgran LAMMPS law {out['jaxgran_lammps_law']:.2f}  jaxgran paper law {out['jaxgran_paper_law']:.2f} "
          f"(atan(2 mu) {out['atan_2mu']:.2f})", flush=True)
    return out


# ----------------------------------------------------------------------------- 4. the drum
def bed_angles(pos, diam, R):
    """(bed tilt from the free-surface fit, centre-of-mass angle about the axis), degrees."""
    a, *_ = measures.surface_line(jnp.asarray(pos), jnp.asarray(diam), R)
    cm = pos[:, :2].mean(0)
    return math.degrees(math.atan(abs(float(a)))), math.degrees(math.atan2(cm[0], -cm[1]))


def drum(N=8000, D=30.0, L=60.0, omega=0.2, dt=0.005, t_end=50.0, window=(30.0, 50.0), seed=0):
    sc = scenes.drum(D=D, L=L, omega=omega, ends="periodic", dtype="float64", dt=dt, wall_type="smooth", wall="big",
                     contact=LAMMPS_LAW)
    ini = initial.drum_initial(sc, N, seed=seed)
    sim = jg.Simulation(sc, chunk=200)
    st0 = initial.settle(sim, ini)
    pos0 = np.asarray(st0.position)
    diam = np.asarray(st0.particles.diameter)
    spec = np.asarray(st0.particles.species)
    every = int(round(1.0 / dt))
    n = int(round(t_end / dt))
    # jaxgran, the LAMMPS law (jnp kernels: the native ones carry the paper's law only)
    ang_j, t0 = [], time.perf_counter()
    st = st0
    for k in range(n // every):
        st = sim.run(st, every)
        if window[0] <= (k + 1) * every * dt <= window[1]:
            ang_j.append(bed_angles(np.asarray(st.position), diam, D / 2))
    jax.block_until_ready(st.position)
    rate_j = N * n / (time.perf_counter() - t0)
    # the same bed under the paper's law with the native kernels (the default model, smooth wall)
    sp = scenes.drum(D=D, L=L, omega=omega, ends="periodic", dtype="float32", dt=dt, wall_type="smooth", wall="big")
    simp = jg.Simulation(sp, chunk=every)
    stp = simp.init_state(pos0, np.zeros_like(pos0), diameter=diam, species=spec)
    stp = simp.run(stp, every)
    t1 = time.perf_counter()
    stp = simp.run(stp, 4 * every)
    jax.block_until_ready(stp.position)
    rate_native = N * 4 * every / (time.perf_counter() - t1)
    # LAMMPS
    lmp = lammps(dt, boundary="f f p", box=(-D / 2 - 1, D / 2 + 1, -D / 2 - 1, D / 2 + 1, 0, L))
    pair_coeffs(lmp)
    lmp.command(f"variable theta equal {omega}*elapsed*dt")
    lmp.command(f"region drum cylinder z 0 0 {D / 2} INF INF side in move NULL NULL NULL "
                f"rotate v_theta 0 0 0 0 0 1")
    lmp.command(f"fix w all wall/gran/region granular {granular('bb')} region drum")
    lmp.command("fix g all gravity 5.0 vector 0 -1 0")
    add_atoms(lmp, pos0, diam, spec)
    lmp.command("fix 1 all nve/sphere")
    lmp.command("run 0 post no")
    ang_l, t0 = [], time.perf_counter()
    for k in range(n // every):
        lmp.command(f"run {every} pre no post no")
        if window[0] <= (k + 1) * every * dt <= window[1]:
            ang_l.append(bed_angles(lmp.numpy.extract_atom("x")[:N].copy(), diam, D / 2))
    rate_l = N * n / (time.perf_counter() - t0)
    lmp.close()
    aj, al = np.array(ang_j), np.array(ang_l)
    out = dict(N=N, D=D, L=L, t_end=t_end, window=window,
               tilt_jaxgran=[float(aj[:, 0].mean()), float(aj[:, 0].std())],
               tilt_lammps=[float(al[:, 0].mean()), float(al[:, 0].std())],
               com_angle_jaxgran=[float(aj[:, 1].mean()), float(aj[:, 1].std())],
               com_angle_lammps=[float(al[:, 1].mean()), float(al[:, 1].std())],
               particle_steps_per_s=dict(lammps_1_process=rate_l, jaxgran_lammps_law_jnp_f64=rate_j,
                                         jaxgran_paper_law_native_f32=rate_native))
    print(f"drum N={N}  tilt (deg): jaxgran {aj[:, 0].mean():.1f} ± {aj[:, 0].std():.1f}  LAMMPS "
          f"{al[:, 0].mean():.1f} ± {al[:, 0].std():.1f};  COM angle: jaxgran {aj[:, 1].mean():.1f}  LAMMPS "
          f"{al[:, 1].mean():.1f}", flush=True)
    print(f"drum speed (particle-steps/s): LAMMPS (1 process) {rate_l:,.0f};  jaxgran LAMMPS law (jnp, f64) "
          f"{rate_j:,.0f};  jaxgran paper law (native, f32) {rate_native:,.0f}", flush=True)
    return out


def run_deck(deck: Path, var: dict):
    """Run a committed LAMMPS deck with ``-var`` values (floats to 17 digits) and its ``out`` file
    in a temporary folder; returns the columns of that file."""
    import tempfile
    from lammps import lammps as L
    with tempfile.TemporaryDirectory() as tmp:
        var = dict(var, out=Path(tmp) / "out.txt")
        args = ["-log", "none", "-screen", "none", "-nocite"]
        for k, v in var.items():
            args += ["-var", k, f"{v:.17g}" if isinstance(v, float) else str(v)]
        lmp = L(cmdargs=args)
        lmp.file(str(deck))
        lmp.close()
        return np.loadtxt(var["out"], comments="#").T


# ----------------------------------------------------------------------------- 5. rolling to rest
DECK = Path(__file__).with_name("rolling_sds.in")
ROLL = dict(k_r=2000.0, gamma_r=1.0, mu=0.5, g=5.0, v0=1.0)


def rolling(dt=0.005, mu_rs=(0.1, 0.2), t_end=4.0):
    """Stopping distance of a sphere rolling on a rough floor under ``rolling sds``: analytic
    (a constant torque mu_r m g R, rolling about the arm h of jaxgran's wall contact), jaxgran
    (the paper's tangential law and LAMMPS's) and LAMMPS (the committed deck)."""
    d, g, v0 = D_SMALL, ROLL["g"], ROLL["v0"]
    m = RHO * math.pi * d ** 3 / 6
    h = 0.5 * d - m * g / K_N
    I = m * d ** 2 / 10
    n = int(round(t_end / dt))
    rows = []
    for mu_r in mu_rs:
        a = mu_r * g * 0.5 * d * h * m / (I + m * h * h)
        row = dict(mu_r=mu_r, analytic=v0 ** 2 / (2 * a), analytic_h_equals_R=7 * v0 ** 2 / (10 * mu_r * g))
        for name, hist in (("jaxgran_paper", "spring"), ("jaxgran_lammps", "lammps")):
            sc = scenes.floor_scene(rough=True, dt=dt, dtype="float64", gravity=(0.0, -g, 0.0),
                                    contact=ContactModel(history=hist, rolling="sds"), k_n=K_N, gamma_n=G_N,
                                    k_s=K_S, mu=ROLL["mu"], k_r=ROLL["k_r"], gamma_r=ROLL["gamma_r"], mu_r=mu_r)
            sim = jg.Simulation(sc)
            st = sim.init_state([[-3.0, h, 0.0]], [[v0, 0, 0]], omega=[[0, 0, -v0 / h]], diameter=[d], species=[0])
            _, rec = sim.rollout(sc.params, st, n, record=lambda s: (s.position, s.velocity))
            x, v = np.asarray(rec[0])[:, 0, 0] + 3.0, np.asarray(rec[1])[:, 0, 0]
            k = int(np.argmax(v <= 0))
            row[name], row[name + "_t"] = float(x[k]), dt * (k + 1)
        step, x, v = run_deck(DECK, dict(dt=dt, n=n, k_n=K_N, gamma_n=G_N, k_s=K_S, x_gt=GS["ss"] / G_N, mu=ROLL["mu"],
                                         k_r=ROLL["k_r"], gamma_r=ROLL["gamma_r"], mu_r=mu_r, g=g, d=d, rho=RHO, y0=h,
                                         v0=v0, w0=-v0 / h))
        k = int(np.argmax(v <= 0))
        row["lammps"], row["lammps_t"] = float(x[k]), float(step[k] * dt)
        rows.append(row)
        print(f"rolling mu_r={mu_r:g}  stop at: analytic {row['analytic']:.4f} (h = R: {row['analytic_h_equals_R']:.4f})  "
              f"jaxgran paper {row['jaxgran_paper']:.4f}  jaxgran lammps {row['jaxgran_lammps']:.4f}  "
              f"LAMMPS {row['lammps']:.4f}", flush=True)
    return rows


# ----------------------------------------------------------------------------- 6. cohesion (DMT)
COHESION_DECK = Path(__file__).with_name("cohesion_dmt.in")


def cohesion(dt=0.005, w=0.3, nu=0.3, t_end=20.0, fractions=(0.9, 0.97, 1.03, 1.1)):
    """Two equal spheres under the DMT law (``normal dmt``) leaving the rest overlap delta_0 at a
    fraction of the analytic escape speed sqrt(2 (3/5) F_po delta_0 / m_eff): jaxgran (jnp and
    native) and LAMMPS (the committed deck) side by side, their separations every step."""
    d = D_SMALL
    reff = d / 4
    f_po = 4 * math.pi * w * reff
    delta0 = (f_po / K_N) ** (2 / 3)
    m = RHO * math.pi * d ** 3 / 6
    v_star = math.sqrt(2 * 0.6 * f_po * delta0 / (m / 2))
    E = K_N / math.sqrt(reff) * 0.75 * 2 * (1 - nu ** 2)      # LAMMPS's k sqrt(R_eff) = jaxgran's k_n
    n = int(round(t_end / dt))
    sc = scenes.box_scene(half=6.0, dtype="float64", dt=dt, k_n=K_N, cohesion=w,
                          contact=ContactModel(normal="dmt", damping="none", friction="none", history="none"))
    r0 = d - delta0
    rows = []
    for f in fractions:
        v = f * v_star
        row = dict(fraction_of_escape_speed=f, v_rel=v, delta0=delta0, pull_off=f_po)
        seps = {}
        for kernel in ("jnp", "native"):
            sim = jg.Simulation(sc, kernel=kernel)
            st = sim.init_state([[-r0 / 2, 0, 0], [r0 / 2, 0, 0]], [[-v / 2, 0, 0], [v / 2, 0, 0]],
                                diameter=[d, d], species=[0, 0])
            _, rec = sim.rollout(sc.params, st, n, record=lambda s: s.position[1, 0] - s.position[0, 0])
            seps[kernel] = np.asarray(rec)
        step, sep = run_deck(COHESION_DECK, dict(dt=dt, n=n, E=E, nu=nu, w=w, d=d, rho=RHO, x0=r0 / 2, v_rel=v))
        seps["lammps"] = sep[1:n + 1] if len(sep) > n else sep
        k = min(len(seps["lammps"]), n)
        for name, s_ in seps.items():
            row[name + "_escaped"] = bool(s_[-1] > d + 0.01)
            row[name + "_max_overlap"] = float(d - s_.min())
        row["jnp_vs_native_max_diff"] = float(np.max(np.abs(seps["jnp"] - seps["native"])))
        row["jaxgran_vs_lammps_max_diff"] = float(np.max(np.abs(seps["jnp"][:k] - seps["lammps"][:k])))
        rows.append(row)
        print(f"cohesion v = {f:.2f} v*: escaped jaxgran {row['jnp_escaped']} (native {row['native_escaped']}), "
              f"LAMMPS {row['lammps_escaped']}; max |r_jaxgran - r_LAMMPS| = {row['jaxgran_vs_lammps_max_diff']:.3g} "
              f"(delta_0 = {delta0:.4g}); jnp vs native {row['jnp_vs_native_max_diff']:.3g}", flush=True)
    return rows


CASES = ("collisions", "sliding", "hold", "drum", "rolling", "cohesion")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a 2,000-particle drum for t = 20 (smoke test)")
    ap.add_argument("--case", action="append", choices=CASES, help="run only these cases (default: all)")
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args(argv)
    import lammps as _l
    res = dict(hardware=f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
               lammps=_l.__version__ if hasattr(_l, "__version__") else "", jaxgran=jg.__version__)
    todo = a.case or CASES
    if "collisions" in todo:
        res["collisions"] = collisions()
    if "sliding" in todo:
        res["sliding"] = sliding()
    if "hold" in todo:
        res["hold"] = hold(t_end=30.0, window=(10.0, 30.0)) if a.quick else hold()
    if "drum" in todo:
        res["drum"] = drum(N=2000, D=20.0, L=30.0, t_end=20.0, window=(10.0, 20.0)) if a.quick else drum()
    if "rolling" in todo:
        res["rolling"] = rolling()
    if "cohesion" in todo:
        res["cohesion"] = cohesion()
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    print(json.dumps(res))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
