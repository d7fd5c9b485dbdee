"""Calibration by gradient against brute force, on the small drum (docs/sensitivity.md, "Calibration").

    python experiments/calibration_study.py design [--only 'base|scene.omega=0.25'] [--out ...]   # ~3 CPU-min
    python experiments/calibration_study.py window [--out ...]   # the window gradient against CRN, ~5 CPU-min
    python experiments/calibration_study.py run [--only targets,calibration|grid] [--out ...]      # ~50 CPU-min
    python experiments/calibration_study.py report [--out ...]   # figure + the page's tables, from the JSON

(default --out docs/sensitivity/calibration.json; two processes, one per core, may share it.)

0. Design: which drums can a laboratory measure so that repose and flow speed tell gamma_s^bb from
   mu_bb?  The CRN Jacobian of both at the hidden values on five candidate drums (the configured
   one, Omega = 0.25 and 0.125, fill 0.2 and 0.5; 8 seeds), every member kept, so that the report
   can predict, for every set of one to three drums, the error bars a calibration would state and
   the t-ratio of its weak direction.  An earlier study on two speeds (Omega 0.5 and 0.25, 12 target
   seeds, 8 per difference; docs/sensitivity/calibration_v1.json) recovered mu_bb but not gamma_s^bb:
   on those drums the two columns of the Jacobian are nearly parallel.
   Window: the window (pathwise) gradient of both measures through 50 and 200 steps on the
   Omega = 0.25 drum, against the design's CRN derivative of the window means (it is far smaller:
   the calibration takes CRN differences).
1. Targets: repose angle and surface-flow speed of experiments/calibration_drum.toml at the hidden
   mu_bb = 0.5, gamma_s^bb = 10 (the paper's values) on the chosen drums (CONDITIONS), from
   TARGET_SEEDS independent seeds (revolutions 1-5): what a laboratory would have measured.
2. Calibration: ``jaxgran.calibration.calibrate`` from the wrong start mu_bb = 0.3, gamma_s^bb = 4,
   CAL_SEEDS seeds per difference (CRN), gamma_s^bb's difference step 50 % of its value (the CRN
   difference's noise does not shrink with the step, its signal grows), and, where the loop
   converges with gamma_s^bb not determined, the re-evaluation at that point with more seeds
   (up to CAL_MAX_SEEDS); the diagnostics of every iteration kept.
3. Brute force: a 5 x 5 grid over mu_bb in [0.3, 0.7] and gamma_s^bb in [4, 16] (the start and
   beyond the answer), GRID_SEEDS independent seeds per point on the same drums; the root of the
   targets is read off the interpolated grid, and the cost of a grid fine enough to reach the
   calibration's error bars is the number of points that spacing needs.

Each step's result is written into the JSON as it finishes; a step that is there is skipped (resumable).
"""
import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
KEYS = ["params.mu.bb", "params.gamma_s.bb"]
HIDDEN = {KEYS[0]: 0.5, KEYS[1]: 10.0}
START = {KEYS[0]: 0.3, KEYS[1]: 4.0}
NAMES = ["repose_deg", "surface_speed"]
CONDITIONS = ["scene.omega=0.125", "scene.omega=0.25", "initial.fill=0.2"]   # chosen by the design step
TARGET_SEEDS, CAL_SEEDS, GRID_SEEDS = 24, 16, 4
CAL_MAX_SEEDS = 64   # converged but gamma_s^bb not determined: re-evaluate with up to this many
CAL_H = {KEYS[1]: "50%"}   # mu_bb keeps the default 20 %
WINDOW = (1.0, 5.0)
GRID = {KEYS[0]: [0.3, 0.4, 0.5, 0.6, 0.7], KEYS[1]: [4.0, 7.0, 10.0, 13.0, 16.0]}
# the drums a laboratory could measure, for the design step: which of them tell gamma_s^bb from mu_bb?
CANDIDATES = ["", "scene.omega=0.25", "scene.omega=0.125", "initial.fill=0.2", "initial.fill=0.5"]
DESIGN_SEEDS = 8
DESIGN_H = {KEYS[0]: 0.1, KEYS[1]: 4.0}


def _log(s):
    print(s, file=sys.stderr, flush=True)


def _save(path, res):
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(path)


def _update(path, change):
    """Apply ``change(res)`` to the results file under a lock, re-reading it first, so that two
    study processes (one per core) can share it; returns the new contents."""
    import fcntl
    with open(path.with_suffix(".lock"), "w") as lk:
        fcntl.flock(lk, fcntl.LOCK_EX)
        res = json.loads(path.read_text()) if path.exists() else {}
        change(res)
        _save(path, res)
    return res


def design(out: Path, only=None):
    """The CRN Jacobian of repose and flow speed at the hidden coefficients on every candidate
    drum, with every member's value kept (the single-member scatter sets what a target from n
    seeds can resolve).  Resumable; ``only``: the candidates this process runs."""
    from jaxgran import calibration as K, config as C
    cfg = C.load(ROOT / "experiments" / "calibration_drum.toml")
    done = json.loads(out.read_text()).get("design", {}) if out.exists() else {}
    for cond in CANDIDATES:
        if cond in done or (only is not None and cond not in only):
            continue
        c = K.conditioned(cfg, cond)
        points = [dict(HIDDEN, **{k: HIDDEN[k] + sgn * DESIGN_H[k]}) for k in KEYS for sgn in (-1, 1)]
        y, cost, wall = K.simulate_means(c, points, NAMES, DESIGN_SEEDS, WINDOW, seed0=30_000, log=_log)
        rec = dict(y={n: v.tolist() for n, v in y.items()}, h=DESIGN_H, seeds=DESIGN_SEEDS, particle_steps=int(cost),
                   wall_s=wall, n_particles=C.n_particles(c), steps_per_revolution=C.steps_per_revolution(c))
        _update(out, lambda r: r.setdefault("design", {}).update({cond: rec}))
        _log(f"design {cond or 'base'}: {cost:.3g} particle-steps in {wall:.0f} s")


WINDOW_DRUM, WINDOW_SEEDS, WINDOW_TIMES, WINDOW_STEPS = "scene.omega=0.25", (0, 1), (2.0, 3.0, 4.0, 5.0), (50, 200)


def window_gradient(out: Path):
    """Is the window (pathwise) gradient usable here?  d repose(t + n)/d theta and d speed(t + n)/d theta
    by autodiff through n steps from states at WINDOW_TIMES revolutions of float64 runs on one of
    the study's drums, at the hidden values, to compare with the CRN derivative of the window means
    (the design step's).  Resumable per seed."""
    from jaxgran import Simulation, calibration as K, config as C, initial, measures, sensitivity as S
    base = K.conditioned(C.load(ROOT / "experiments" / "calibration_drum.toml"), WINDOW_DRUM)
    theta = {k.split(".", 1)[1]: HIDDEN[k] for k in KEYS}
    for seed in WINDOW_SEEDS:
        if out.exists() and str(seed) in json.loads(out.read_text()).get("pathwise", {}).get("runs", {}):
            continue
        cfg = C.apply_sets(base, [f"{k}={v!r}" for k, v in HIDDEN.items()] + [f"initial.seed={seed}",
                                                                              "scene.dtype='float64'"])
        cfg = C.validate(cfg)
        sc = C.scene_from(cfg)
        sim = Simulation(sc, chunk=1000)
        state = initial.settle(sim, initial.drum_initial(sc, C.n_particles(cfg), seed=seed),
                               stages=cfg["run"]["settle_stages"])
        R, L = sc.cylinder.R, sc.cylinder.L
        sp = state.particles.species
        obs = {"repose_deg": lambda s: measures.radial_profile(s.position, s.particles.diameter, sp, R,
                                                               sc.n_species, L=L)[1],
               "surface_speed": lambda s: measures.flowing_layer_speed(s.position, s.velocity, s.particles.diameter,
                                                                       R, L=L)}
        rows, done, t0 = [], 0, time.perf_counter()
        spr = C.steps_per_revolution(cfg)
        for t in WINDOW_TIMES:
            n = int(round(t * spr)) - done
            state = sim.run(state, n)
            done += n
            for m, f in obs.items():
                for w in WINDOW_STEPS:
                    val, g = S.pathwise(sim, state, f, w, theta)
                    if m == "repose_deg":   # the measure is the slope's angle: d angle = d slope / (1 + slope^2)
                        g = {k: float(np.degrees(np.sign(val) * v / (1 + val ** 2))) for k, v in g.items()}
                        val = float(np.degrees(np.arctan(abs(val))))
                    rows.append(dict(revolution=t, measure=m, steps=w, value=val,
                                     derivative={f"params.{k}": v for k, v in g.items()}))
                    _log(f"pathwise seed {seed} rev {t} {m} n={w}: " + ", ".join(f"{k} {v:.3g}" for k, v in g.items()))
        rec = dict(rows=rows, wall_s=time.perf_counter() - t0)
        _update(out, lambda r: r.setdefault("pathwise", dict(drum=WINDOW_DRUM, runs={}))["runs"].update({str(seed): rec}))


def run(out: Path, parts=("targets", "calibration", "grid")):
    """The study's steps (``parts``), each written into ``out`` as it finishes and skipped when
    there: the targets and calibration in one process, the grid in another (one per core)."""
    from jaxgran import calibration as K, config as C
    cfg = C.load(ROOT / "experiments" / "calibration_drum.toml")
    _update(out, lambda r: r.update(config="experiments/calibration_drum.toml", hidden=HIDDEN, start=START,
                                    window=WINDOW, conditions=CONDITIONS, n_particles=C.n_particles(cfg),
                                    steps_per_revolution=C.steps_per_revolution(cfg)))
    res = json.loads(out.read_text())
    labels = [K.label(c, n) for c in CONDITIONS for n in NAMES]
    if "targets" in parts and "targets" not in res:
        tg = K.measure_targets(cfg, HIDDEN, labels, seeds=TARGET_SEEDS, window=WINDOW, log=_log)
        res = _update(out, lambda r: r.update(targets={k: list(v) for k, v in tg.items()}))
        _log(f"targets: {res['targets']}")
    if "calibration" in parts and "calibration" not in res:
        tg = {k: tuple(v) for k, v in res["targets"].items()}
        cal = K.calibrate(cfg, tg, KEYS, start=START, seeds=CAL_SEEDS, window=WINDOW, h=CAL_H, steps=8, log=_log,
                          checkpoint=out.with_suffix(".evaluations.json"), max_seeds=CAL_MAX_SEEDS)   # a killed study resumes mid-calibration
        res = _update(out, lambda r: r.update(calibration=cal))
    if "grid" in parts:
        points = [{KEYS[0]: a, KEYS[1]: b} for a in GRID[KEYS[0]] for b in GRID[KEYS[1]]]
        for c in CONDITIONS:
            if c in res.get("grid", {}).get("runs", {}):
                continue
            y, cost, wall = K.simulate_means(K.conditioned(cfg, c), points, NAMES, GRID_SEEDS, WINDOW, seed0=20_000,
                                             log=_log)

            def add(r, c=c, y=y, cost=cost, wall=wall):
                g = r.setdefault("grid", dict(points=points, seeds=GRID_SEEDS, y={}, runs={}))
                g["y"].update({K.label(c, n): v.tolist() for n, v in y.items()})
                g["runs"][c] = dict(particle_steps=int(cost), wall_s=wall)
            res = _update(out, add)
            _log(f"grid {c}: {cost:.3g} particle-steps in {wall:.0f} s")
    return res


def grid_cost_total(res):
    return sum(r["particle_steps"] for r in res["grid"]["runs"].values())


def grid_root(res):
    """The grid's answer: the point of a fine interpolation of the grid means that fits the
    targets best (in units of the targets' errors), and its spread over bootstrap resamples of the
    grid's seeds."""
    g = res["grid"]
    a, b = np.array(GRID[KEYS[0]]), np.array(GRID[KEYS[1]])
    names = list(res["targets"])
    t = np.array([res["targets"][n][0] for n in names])
    te = np.array([res["targets"][n][1] for n in names])
    Y = {n: np.array(g["y"][n]).reshape(len(a), len(b), -1) for n in names}
    fa, fb = np.linspace(a[0], a[-1], 161), np.linspace(b[0], b[-1], 161)

    def interp(M):
        from scipy.interpolate import RegularGridInterpolator as R
        f = R((a, b), M, method="cubic" if min(len(a), len(b)) >= 4 else "linear")
        A, B = np.meshgrid(fa, fb, indexing="ij")
        return f(np.c_[A.ravel(), B.ravel()]).reshape(A.shape)

    def root(means):
        chi = sum(((interp(means[n]) - t[i]) / te[i]) ** 2 for i, n in enumerate(names))
        i, j = np.unravel_index(np.argmin(chi), chi.shape)
        return fa[i], fb[j], chi

    mean = {n: Y[n].mean(-1) for n in names}
    ra, rb, chi = root(mean)
    rng = np.random.default_rng(0)
    boots = []
    for _ in range(100):
        idx = rng.integers(0, Y[names[0]].shape[-1], Y[names[0]].shape[-1])
        tb = t + te * rng.standard_normal(t.shape)    # the targets' own error too
        chi_b = sum(((interp(Y[n][..., idx].mean(-1)) - tb[i]) / te[i]) ** 2 for i, n in enumerate(names))
        i, j = np.unravel_index(np.argmin(chi_b), chi_b.shape)
        boots.append((fa[i], fb[j]))
    boots = np.array(boots)
    return dict(theta={KEYS[0]: float(ra), KEYS[1]: float(rb)},
                stderr={KEYS[0]: float(boots[:, 0].std()), KEYS[1]: float(boots[:, 1].std())},
                chi=chi, fa=fa, fb=fb, mean=mean)


def _drum(c):
    return (c or "Ω 0.5, fill 0.35").replace("scene.omega=", "Ω ").replace("initial.fill=", "fill ")


def _label(n):
    cond, _, m = n.rpartition(":")
    return f"{_drum(cond)}: {m}"


def _columns(d, m):
    """The design record ``d``'s CRN Jacobian row of measure ``m`` (per unit of each coefficient),
    its standard errors, and the single-member scatter of ``m``."""
    from jaxgran.sensitivity import crn_estimate
    a = np.array(d["y"][m]).reshape(len(KEYS), 2, d["seeds"])
    J, J_se, _ = crn_estimate(a[:, 0], a[:, 1], [d["h"][k] for k in KEYS])
    return J, J_se, math.sqrt(a.var(axis=2, ddof=1).mean())


def design_rows(design, target_seeds=TARGET_SEEDS, cal_seeds=CAL_SEEDS, cal_h=None):
    """For every set of one to three candidate drums: the error bars a calibration on it would
    state (targets from ``target_seeds`` seeds, ``cal_seeds`` per difference), the t-ratio of its
    weak direction (its singular value over that value's noise, the rule of
    ``calibration.DETERMINED_T``) and the simulated particle-steps per seed and member.  The
    Jacobian and the single-member scatter are the design step's, the Jacobian's noise scaled
    to ``cal_seeds`` and, for gamma_s^bb, to the calibration's step at the hidden value."""
    import itertools
    from jaxgran import calibration as K
    info = {}
    for c, d in design.items():
        for m in NAMES:
            J, J_se, sd = _columns(d, m)
            info[c, m] = dict(J=J, J_se=J_se, sd=sd, seeds=d["seeds"], h=np.array([d["h"][k] for k in KEYS]))
        info[c] = d["particle_steps"] / (2 * len(KEYS) * d["seeds"])
    step = info[next(iter(design)), NAMES[0]]["h"]
    if cal_h:   # the calibration's steps at the hidden values: the CRN difference's noise goes as 1/h
        step = np.array([K.relative_step(cal_h[k], k) * HIDDEN[k] if k in cal_h else step[j]
                         for j, k in enumerate(KEYS)])
    rows = []
    for n in (1, 2, 3):
        for S in itertools.combinations(design, n):
            labs = [(c, m) for c in S for m in NAMES]
            J = np.array([info[x]["J"] for x in labs])
            J_se = np.array([info[x]["J_se"] * math.sqrt(info[x]["seeds"] / cal_seeds) * info[x]["h"] / step
                             for x in labs])
            sd = np.array([info[x]["sd"] for x in labs])
            s = sd * math.sqrt(1 / target_seeds + 1 / (2 * len(KEYS) * cal_seeds))
            ev = dict(J=J, J_se=J_se, y_se=np.zeros_like(s))
            idf = K.identifiability(ev, s)
            se = np.sqrt(np.diag(np.linalg.inv((J / s[:, None]).T @ (J / s[:, None]))))
            rows.append(dict(drums=list(S), stderr=dict(zip(KEYS, se.tolist())), t=idf["t"],
                             particle_steps=sum(info[c] for c in S)))
    return sorted(rows, key=lambda r: r["stderr"][KEYS[1]])


def design_table(res, top=8):
    d = res["design"]
    rows = design_rows(d, cal_h=CAL_H)
    lines = [f"Per drum at the hidden values (CRN, {d[next(iter(d))]['seeds']} seeds, h = "
             + ", ".join(f"{d[next(iter(d))]['h'][k]:g} in {k.split('.', 1)[1]}" for k in KEYS)
             + "; per unit of each coefficient):", "",
             "| drum | d repose/d mu_bb | d repose/d gamma_s^bb | d speed/d mu_bb | d speed/d gamma_s^bb "
             "| speed's ratio mu:gamma | particle-steps per member |", "|---|---|---|---|---|---|---|"]
    for c, r in d.items():
        cells = []
        ratio = None
        for m in NAMES:
            J, se, _ = _columns(r, m)
            cells += [f"{J[0]:.3g} ± {se[0]:.2g}", f"{J[1]:.3g} ± {se[1]:.2g}"]
            ratio = J[0] / J[1]
        lines.append(f"| {_drum(c)} | " + " | ".join(cells) + f" | {ratio:.0f} | {r['particle_steps'] / (2 * len(KEYS) * r['seeds']):.3g} |")
    lines += ["", f"Predicted for a calibration on a set of drums (targets from {TARGET_SEEDS} seeds, {CAL_SEEDS} seeds "
              f"per difference, gamma_s^bb's step {CAL_H[KEYS[1]]} of its value); the {top} best of "
              f"{len(rows)} sets by the error bar on gamma_s^bb:", "",
              "| drums | s.e. mu_bb | s.e. gamma_s^bb | weak direction's t (≥ 3: determined) | particle-steps per seed and member |",
              "|---|---|---|---|---|"]
    for r in rows[:top]:
        lines.append(f"| {' + '.join(_drum(c) for c in r['drums'])} | {r['stderr'][KEYS[0]]:.3f} | "
                     f"{r['stderr'][KEYS[1]]:.2f} | {r['t']:.1f} | {r['particle_steps']:.3g} |")
    old = [r for r in rows if sorted(r["drums"]) == sorted(["", "scene.omega=0.25"])]
    if old:
        lines += ["", f"The earlier study's pair (Ω 0.5 + Ω 0.25) would state ± {old[0]['stderr'][KEYS[1]]:.2f} on "
                  f"gamma_s^bb with t = {old[0]['t']:.1f} under the same seeds."]
    return "\n".join(lines)


def pathwise_table(res):
    """The window gradients against the CRN derivatives of the window means on the same drum."""
    pw = res["pathwise"]
    rows = [r for run in pw["runs"].values() for r in run["rows"]]
    d = res["design"][pw["drum"]]
    lines = [f"| measure | estimator | d/d mu_bb | d/d gamma_s^bb |", "|---|---|---|---|"]
    for m in NAMES:
        J, J_se, _ = _columns(d, m)
        lines.append(f"| {m} | CRN, mean over revolutions {WINDOW[0]:g}-{WINDOW[1]:g} ({d['seeds']} seeds) | "
                     + " | ".join(f"{J[j]:.3g} ± {J_se[j]:.2g}" for j in range(len(KEYS))) + " |")
        for w in WINDOW_STEPS:
            sel = [r for r in rows if r["measure"] == m and r["steps"] == w]
            cells = []
            for k in KEYS:
                x = np.array([r["derivative"][k] for r in sel])
                cells.append(f"{x.mean():.3g} ± {x.std(ddof=1) / math.sqrt(len(x)):.2g} (range {x.min():.2g} to {x.max():.2g})")
            lines.append(f"| {m} | window gradient, {w} steps ({len(sel)} windows) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(out: Path, fig_path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from jaxgran import calibration as K
    res = json.loads(out.read_text())
    cal = res["calibration"]
    lines = []
    hist = cal["history"]
    names = list(res["targets"])
    lines += ["| evaluation | seeds | mu_bb | gamma_s^bb | " + " | ".join(_label(n) for n in names)
              + " | loss ± noise | gain | |J|/se (per target: mu, gamma) | accepted |",
              "|---" * (len(names) + 8) + "|"]
    for e in hist:
        lines.append(f"| {e['iteration']} | {e.get('seeds', cal['seeds'])} | {e['theta'][KEYS[0]]:.3f} | {e['theta'][KEYS[1]]:.2f} | "
                     + " | ".join(f"{y:.3g} ± {s_:.2g}" for y, s_ in zip(e["y"], e["y_se"]))
                     + f" | {e['loss']:.3g} ± {e['loss_se']:.2g} | {e.get('gain', float('nan')):.2f} | "
                     + "; ".join(", ".join(f"{x:.1f}" for x in row) for row in e["t_ratio"])
                     + f" | {'yes' if e['accepted'] else 'no'} |")
    g = grid_root(res)
    pps_cal = cal["particle_steps"]
    gc = K.grid_cost(cal, {k: min(GRID[k]) for k in KEYS}, {k: max(GRID[k]) for k in KEYS})
    tgt = res["targets"]
    names = list(tgt)
    summ = [f"Targets ({TARGET_SEEDS} independent seeds at the hidden mu_bb = {HIDDEN[KEYS[0]]}, gamma_s^bb = {HIDDEN[KEYS[1]]}, "
            f"revolutions {WINDOW[0]:g}-{WINDOW[1]:g}): "
            + "; ".join(f"{_label(n)} {tgt[n][0]:.3f} ± {tgt[n][1]:.3f}" for n in names) + ".", "",
            "| method | mu_bb | gamma_s^bb | correlation | simulated particle-steps |", "|---|---|---|---|---|"]
    # the identifiability verdict under the current rule, from the stored last accepted evaluation
    last = [e for e in hist if e["accepted"]][-1]
    ev = {k: np.array(last[k]) for k in ("y", "y_se", "J", "J_se")}
    t_err = np.array([tgt[n][1] for n in names])
    idf = K.identifiability(ev, t_err)
    weak = ", ".join(f"{c:+.2f} {k.split('.', 1)[1]}" for c, k in zip(idf["weak_direction"], KEYS))
    det = {k: cal.get("determined", {}).get(k, True) and (idf["determined"] or abs(c) < 0.3)
           for k, c in zip(KEYS, idf["weak_direction"])}
    seeds_used = "then ".join(f"{n} " for n in dict.fromkeys(e.get("seeds", cal["seeds"]) for e in hist))
    summ.append(f"| calibration (CRN Gauss-Newton via optax, {len(hist)} evaluations, {seeds_used}seeds per difference, "
                f"{'converged' if cal['converged'] and idf['determined'] else 'not converged under the current rule'}) | "
                + " | ".join(f"{cal['theta'][k]:.3f} ± {cal['stderr'][k]:.3f}" + ("" if det[k] else " (not determined)")
                             for k in KEYS)
                + f" | {cal['correlation'][0][1]:+.2f} | {pps_cal:.3g} |")
    summ.append(f"| brute-force 5 x 5 grid, {GRID_SEEDS} seeds per point (bootstrap error) | "
                + " | ".join(f"{g['theta'][k]:.3f} ± {g['stderr'][k]:.3f}" for k in KEYS)
                + f" | | {grid_cost_total(res):.3g} |")
    summ.append(f"| a grid reaching the calibration's error bars ({gc['points']} points, as many members per point "
                f"as one evaluation) | | | | {gc['particle_steps']:.3g} ({gc['ratio']:.1f} x the calibration) |")
    summ.append(f"| hidden | {HIDDEN[KEYS[0]]} | {HIDDEN[KEYS[1]]} | | |")
    z = {k: (cal["theta"][k] - HIDDEN[k]) / cal["stderr"][k] for k in KEYS}
    summ += ["", "Calibration minus hidden, in its own error bars: "
             + ", ".join(f"{k.split('.', 1)[1]} {z[k]:+.1f}" for k in KEYS) + ". "
             f"Identifiability at the last evaluation: singular values of the Jacobian in noise units "
             + ", ".join(f"{x:.2f}" for x in idf["singular_values"]) + f"; the weak direction ({weak}) is "
             f"{idf['t']:.1f} of its own standard errors from zero, "
             + ("determined" if idf["determined"] else f"**not determined** under the rule (≥ {K.DETERMINED_T:g}): "
                "`jaxgran calibrate` now reports this run as not converged")
             + "."]
    # figure: the grid's chi^2 landscape with the calibration's path, and the loss per iteration
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw=dict(width_ratios=[1.5, 1]))
    A, B = np.meshgrid(g["fa"], g["fb"], indexing="ij")
    cs = a1.contourf(A, B, np.log10(g["chi"] + 1e-3), levels=20, cmap="viridis")
    fig.colorbar(cs, ax=a1, label="log10 chi^2 of the grid (interpolated)")
    path = np.array([[e["theta"][KEYS[0]], e["theta"][KEYS[1]]] for e in hist])
    a1.plot(path[:, 0], path[:, 1], "w.-", lw=1, label="calibration iterates")
    rej = [i for i, e in enumerate(hist) if not e["accepted"]]
    if rej:
        a1.plot(path[rej, 0], path[rej, 1], "rx", label="rejected steps")
    c = np.array(cal["covariance"])
    w, v = np.linalg.eigh(c)
    tt = np.linspace(0, 2 * np.pi, 100)
    ell = (v @ (2 * np.sqrt(np.maximum(w, 0))[:, None] * np.vstack([np.cos(tt), np.sin(tt)]))).T
    a1.plot(cal["theta"][KEYS[0]] + ell[:, 0], cal["theta"][KEYS[1]] + ell[:, 1], "w--", lw=1,
            label="calibration, 2 s.e.")
    a1.plot(*[HIDDEN[k] for k in KEYS], "r*", ms=12, label="hidden")
    a1.plot(*[g["theta"][k] for k in KEYS], "cs", ms=6, label="grid's root")
    a1.set_xlabel("mu_bb")
    a1.set_ylabel("gamma_s^bb")
    a1.set_xlim(GRID[KEYS[0]][0], GRID[KEYS[0]][-1])
    a1.set_ylim(GRID[KEYS[1]][0], GRID[KEYS[1]][-1])
    a1.legend(fontsize=7, loc="upper right")
    a2.errorbar(range(len(hist)), [e["loss"] for e in hist], yerr=[e["loss_se"] for e in hist], marker="o")
    a2.set_yscale("log")
    a2.set_xlabel(f"evaluation ({len(CONDITIONS)} drums x 4 members x {seeds_used.strip()} seeds)", fontsize=8)
    a2.set_ylabel("loss (chi^2 against the targets)")
    fig.tight_layout()
    fig.savefig(fig_path, dpi=110)
    return "\n".join(summ + ["", "Iterations (the diagnostics `jaxgran calibrate` prints):", ""] + lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["design", "window", "run", "report"])
    ap.add_argument("--only", help="design: the candidate drums this process runs, |-separated ('base' for the "
                    "configured one); run: the steps, of targets,calibration,grid")
    ap.add_argument("--out", default=str(ROOT / "docs" / "sensitivity" / "calibration.json"))
    ap.add_argument("--page", default=str(ROOT / "docs" / "sensitivity.md"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    if a.what == "design":
        out.parent.mkdir(parents=True, exist_ok=True)
        only = None if a.only is None else ["" if x == "base" else x for x in a.only.split("|")]
        design(out, only)
        return
    if a.what == "window":
        window_gradient(out)
        return
    if a.what == "run":
        out.parent.mkdir(parents=True, exist_ok=True)
        run(out, *([a.only.split(",")] if a.only else []))
        return
    res = json.loads(out.read_text())
    page = Path(a.page)
    s = page.read_text()
    tables = [("calibration-design", design_table, "design"), ("calibration-pathwise", pathwise_table, "pathwise"),
              ("calibration-table", lambda r: report(out, out.with_name("calibration.png")), "calibration")]
    for marker, make, needs in tables:
        if needs not in res:
            continue
        text = make(res)
        start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
        if start in s:
            s = s[:s.index(start) + len(start)] + "\n" + text + "\n" + s[s.index(end):]
        print(text)
    page.write_text(s)


if __name__ == "__main__":
    __import__("jax").config.update("jax_enable_x64", True)
    main()
