"""Two segregation sensitivities at twin scale, with error bars and brute-force cross-checks.

(a) d<S_r>/d gamma_s^bb, S_r averaged over revolutions 5-20 (the early radial peak), E twin
    (experiments/E_small.toml: 2,350 particles, D = 15, L = 60, mixed start);
(b) d S_a/d mu_bb at revolution 10 (mean over 9.5-10), T twin (experiments/T_small.toml:
    2,100 particles, L = 90, presegregated start, so two bands exist from the start), and
    again at revolution 40 (study "b40", h = 0.2), where the bands are mixing.

Each estimate is built from *jobs* (batches of seeds) so that the study can be stopped,
resumed and extended: a job is run once, its per-member numbers and its cost are written to
the JSON file (atomically) and never recomputed.  Jobs, in the order they run:

    crn      common-random-number central differences at theta +- h (sensitivity.crn_derivative)
    pathwise (a only) windowed pathwise derivatives of S_r(t + 50 steps), float64, 2 seeds x 4 times
    crn_h2   the same with h/2 (is the estimate stable when h is halved?)
    brute    independent seeds at theta - h, theta, theta + h (sensitivity.brute_force_slope)

    python experiments/sensitivity_study.py --out docs/sensitivity/study.json          # run / resume
    python experiments/sensitivity_study.py --out docs/sensitivity/study.json --report docs/sensitivity.md

The report rewrites the table between ``<!-- sensitivity-table -->`` markers of the page.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

STUDIES = {
    "a": dict(config="E_small.toml", key="params.gamma_s.bb", h=5.0, measure="S_r", window=(5.0, 20.0),
              what="d<S_r>(rev 5-20)/d gamma_s^bb, E twin",
              figure=dict(theta=r"$\gamma_s^{bb}$", y=r"$\langle S_r\rangle$, revolutions 5-20",
                          title="E twin (2,350 particles): big-big friction against the radial core")),
    "b": dict(config="T_small.toml", key="params.mu.bb", h=0.1, measure="S_a", window=(9.5, 10.0),
              what="d S_a(rev 10)/d mu_bb, T twin (presegregated)"),
    # (b) again where the presegregated bands are visibly mixing (S_a falls from 0.86 at revolution
    # 10 to 0.72 at 40, docs/reproduction/T_s*.npz), with a wider step: at revolution 10 the
    # response was below the noise (|dS_a/dmu_bb| < 0.04)
    "b40": dict(config="T_small.toml", key="params.mu.bb", h=0.2, measure="S_a", window=(39.5, 40.0),
                what="d S_a(rev 40)/d mu_bb, T twin (presegregated)",
                figure=dict(theta=r"$\mu_{bb}$", y=r"$S_a$, revolution 40",
                            title="T twin (2,100 particles, presegregated): big-big Coulomb friction against band mixing")),
    # a screen of the friction that sets the small band's angle of repose: T and U differ only in
    # the small particles' friction (mu and gamma_s of ss and sb) and U mixes faster
    # (docs/reproduction.md, claim 5), while mu_bb came out at zero
    "c": dict(config="T_small.toml", key="params.mu.ss", h=0.1, measure="S_a", window=(39.5, 40.0),
              what="d S_a(rev 40)/d mu_ss, T twin (presegregated)",
              figure=dict(theta=r"$\mu_{ss}$", y=r"$S_a$, revolution 40",
                          title="T twin (2,100 particles, presegregated): small-small Coulomb friction against band mixing")),
    # mu_ss came out at zero too: the other friction T and U differ in, viscous, where the bands meet
    "d": dict(config="T_small.toml", key="params.gamma_s.sb", h=2.0, measure="S_a", window=(39.5, 40.0),
              what="d S_a(rev 40)/d gamma_s^sb, T twin (presegregated)",
              figure=dict(theta=r"$\gamma_s^{sb}$", y=r"$S_a$, revolution 40",
                          title="T twin (2,100 particles, presegregated): small-big viscous friction against band mixing")),
    # issue 22 item 1, prepared 2026-12-18, not run yet: which friction makes the bands. Under the
    # smooth-wall default the E twin forms bands from a mixed start (onsets 13, 20, 27 in three seeds,
    # docs/reproduction.md), so S_a after onset, averaged over revolutions 30-40, is a band measure of
    # the mixed start; about 30 CPU-min per 4-seed CRN job on one core
    "e_mu_bb": dict(config="E_small.toml", onset=True, label="mu_bb", tex=r"$\mu_{bb}$", key="params.mu.bb", h=0.2, measure="S_a", window=(30.0, 40.0),
                    what="d<S_a>(rev 30-40)/d mu_bb, E twin (mixed start, bands)"),
    "e_gs_bb": dict(config="E_small.toml", onset=True, label="gamma_s^bb", tex=r"$\gamma_s^{bb}$", key="params.gamma_s.bb", h=5.0, measure="S_a", window=(30.0, 40.0),
                    what="d<S_a>(rev 30-40)/d gamma_s^bb, E twin (mixed start, bands)"),
    "e_mu_ss": dict(config="E_small.toml", onset=True, label="mu_ss", tex=r"$\mu_{ss}$", key="params.mu.ss", h=0.1, measure="S_a", window=(30.0, 40.0),
                    what="d<S_a>(rev 30-40)/d mu_ss, E twin (mixed start, bands)"),
    "e_k_s": dict(config="E_small.toml", onset=True, label="k_s", tex=r"$k_s$", key="params.k_s", h=250.0, measure="S_a", window=(30.0, 40.0),
                  what="d<S_a>(rev 30-40)/d k_s (pairs; the wall follows), E twin (mixed start, bands)"),
}
SEEDS_PER_JOB = {"crn": 4, "crn_h2": 4, "brute": 2}   # brute: 2 seeds at each of 3 values


def job_list(max_rounds: int):
    """The order jobs run in: every estimate gets data early, the costly (a) CRN and its
    brute-force check first, then more seeds.  (a)'s first h/2 job was the first job run
    (the study began with h = 2.5, measured a 37 % error bar with 4 seeds and moved to h = 5:
    the error bar of a central difference falls like 1/h)."""
    # (b) came out at zero within +-0.02 after its first CRN job (the bands of the presegregated
    # twin barely change by revolution 10): one brute-force job checks that, the rest go to (a)
    order = ["b:crn:0", "a:crn_h2:0", "a:crn:0", "a:brute:0", "b:brute:0", "a:pathwise:0", "a:crn:1",
             "a:brute:1", "a:crn:2",
             # session 3: (a) stood at 13 %; the time went to (b) where the bands mix
             "b40:crn:0", "b40:brute:0", "b40:crn:1", "c:crn:0", "b40:brute:1", "d:crn:0", "b40:crn:2",
             "c:crn:1", "d:crn:1", "a:brute:2", "a:crn:3",
             # issue 22 item 1 (session 5): one CRN job of each band derivative first, then their
             # brute-force checks, then more seeds where the error bars were widest (mu_ss, k_s)
             "e_mu_bb:crn:0", "e_gs_bb:crn:0", "e_mu_ss:crn:0", "e_k_s:crn:0",
             "e_mu_bb:brute:0", "e_gs_bb:brute:0", "e_mu_ss:brute:0", "e_k_s:brute:0",
             "e_mu_ss:crn:1", "e_k_s:crn:1", "e_mu_bb:crn:1", "e_gs_bb:crn:1"]
    for r in range(4, max_rounds):
        order += [f"a:crn:{r}", f"a:brute:{r}"]
    return order


def pathwise_job(spec, seeds, window_steps, times, log):
    """Windowed pathwise derivatives of S_r(t + w) from states at ``times`` (revolutions) of
    float64 runs (the pathwise derivative needs float64, docs/accuracy.md), ``seeds`` seeds."""
    import jax.numpy as jnp
    from jaxgran import Simulation, config as C, initial, measures, sensitivity as S
    key = spec["key"].split(".", 1)[1]
    out = []
    for seed in seeds:
        cfg = C.load(str(HERE / spec["config"]), [f"initial.seed={seed}", "scene.dtype='float64'"])
        sc = C.scene_from(cfg)
        spr = C.steps_per_revolution(cfg)
        sim = Simulation(sc, chunk=1000)
        ini = initial.drum_initial(sc, C.n_particles(cfg), seed=seed)
        state = initial.settle(sim, ini, stages=cfg["run"]["settle_stages"])
        done = 0
        for t in times:
            n = int(round(t * spr)) - done
            state = sim.run(state, n)
            done += n
            sp, m = state.particles.species, state.particles.mass
            obs = lambda s: measures.radial_segregation(s.position, sp, 2, mass=m)   # noqa: E731
            val, g = S.pathwise(sim, state, obs, window_steps, {key: S.config_value(cfg, spec["key"])})
            out.append(dict(seed=seed, revolution=t, S_r=val, derivative=g[key]))
            log(f"  pathwise seed {seed} rev {t}: S_r {val:.4f}, dS_r(t+{window_steps})/d{key} {g[key]:.3g}")
    return out


def progress_log(log, every=5.0):
    """An Ensemble callback that logs the members' mean S_a and S_r every ``every`` revolutions
    (a job runs for up to 40 minutes with nothing else to show)."""
    nxt = [every]

    def callback(ens, m):
        if ens.revolutions >= nxt[0] - 1e-9:
            sa, sr = np.asarray(m["S_a"])[: ens.B], np.asarray(m["S_r"])[: ens.B]
            log(f"  rev {ens.revolutions:.1f} ({time.strftime('%H:%M:%S')}): S_a {sa.mean():.3f} ± {sa.std():.3f}, "
                f"S_r {sr.mean():.3f} ± {sr.std():.3f}")
            nxt[0] += every
    return callback


def run_job(name, log):
    from jaxgran import config as C, sensitivity as S
    st, kind, r = name.split(":")
    r = int(r)
    if kind == "pathwise":
        spec = STUDIES[st]
        c0, t0 = time.process_time(), time.perf_counter()
        rows = pathwise_job(spec, [r * 2, r * 2 + 1], 50, [5.0, 10.0, 15.0, 20.0], log)
        return dict(rows=rows, window_steps=50, wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0,
                    members=0, revolutions=20.0)
    spec = STUDIES[st]
    cfg = C.load(str(HERE / spec["config"]))
    n = SEEDS_PER_JOB[kind]
    c0 = time.process_time()
    t0 = time.perf_counter()
    if kind in ("crn", "crn_h2"):
        h = spec["h"] * (0.5 if kind == "crn_h2" else 1.0)
        # crn_h2 reuses the crn seeds, so the two h are compared on the same members
        out = S.crn_derivative(cfg, spec["key"], h=h, seeds=n, measure=spec["measure"], window=spec["window"],
                               log=log, seed0=r * n, callback=progress_log(log))
        rec = dict(h=h, seeds=out["seeds"], lo=np.asarray(out["lo"]).tolist(), hi=np.asarray(out["hi"]).tolist(),
                   theta=float(out["theta"]))
        if spec.get("onset"):
            on, sa = member_onsets(out["series"])
            rec.update(onset_lo=on[:n], onset_hi=on[n:], S_a_lo=sa[:n], S_a_hi=sa[n:])
        members = 2 * n
    else:
        base = S.config_value(cfg, spec["key"])
        vals = [base - spec["h"], base, base + spec["h"]]
        out = S.brute_force_slope(cfg, spec["key"], vals, seeds=n, measure=spec["measure"], window=spec["window"],
                                  seed0=1000 + r * n * len(vals), log=log, callback=progress_log(log))
        rec = dict(values=vals, seeds=out["seeds_per_value"], y=np.asarray(out["y"]).tolist())
        if spec.get("onset"):
            on, sa = member_onsets(out["series"])
            rec.update(onset=[on[k * n:(k + 1) * n] for k in range(len(vals))],
                       S_a=[sa[k * n:(k + 1) * n] for k in range(len(vals))])
        members = n * len(vals)
    rec.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, members=members,
               revolutions=spec["window"][1], particles=C.n_particles(cfg))
    return rec


# the members' S_a series are kept at this spacing (revolutions) for the figure
SERIES_EVERY = 0.5


def member_onsets(series):
    """Per member: the band onset (revolution, :func:`jaxgran.outcomes.band_outcome`, None where
    no bands formed within the run) and S_a every ``SERIES_EVERY`` revolutions."""
    from jaxgran import outcomes
    rev = np.asarray(series["revolutions"], float)
    keep = np.flatnonzero(np.isclose(np.mod(rev + 1e-9, SERIES_EVERY), 0.0, atol=1e-6))
    on, sa = [], []
    for i in range(np.asarray(series["S_a"]).shape[0]):
        one = {k: np.asarray(series[k])[i] for k in ("S_a", "S_a_mixed", "bands")}
        on.append(outcomes.band_outcome(dict(revolutions=rev, **one))["onset"])
        sa.append(np.round(one["S_a"][keep], 4).tolist())
    return on, sa


def onset_summary(data, st):
    """The band onset's derivative by CRN (per seed (onset(theta+h) - onset(theta-h)) / 2h) and
    by brute force (least squares on independent seeds), over the members whose bands formed
    within the window; members without bands by then are counted, not guessed (their onset is
    only known to lie beyond the window: leaving them out biases the estimate towards early
    onsets, so the count is reported beside it)."""
    out = {}
    jobs = [j for j in _jobs(data, st, "crn") if "onset_lo" in j]
    if jobs:
        h = jobs[0]["h"]
        lo = [x for j in jobs for x in j["onset_lo"]]
        hi = [x for j in jobs for x in j["onset_hi"]]
        per = np.array([(b - a) / (2 * h) for a, b in zip(lo, hi) if a is not None and b is not None])
        n = len(per)
        both = [x for x in lo + hi if x is not None]
        # the censored members' onsets set to the window's end: they are later than that, so this
        # moves the estimate in the direction the censoring hides (a bound on the bias, not an estimate)
        end = float(STUDIES[st]["window"][1])
        per_end = np.array([((b if b is not None else end) - (a if a is not None else end)) / (2 * h)
                            for a, b in zip(lo, hi)])
        out["crn"] = dict(h=h, seeds=n, censored=sum(x is None for x in lo + hi), members=len(lo + hi),
                          derivative_censored_at_end=float(per_end.mean()),
                          derivative=float(per.mean()) if n else math.nan,
                          stderr=float(per.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                          value=float(np.mean(both)) if both else math.nan,
                          seed_spread=float(np.std(both, ddof=1)) if len(both) > 1 else math.nan,
                          cpu_s=float(sum(j["cpu_s"] for j in jobs)))
    jobs = [j for j in _jobs(data, st, "brute") if "onset" in j]
    if jobs:
        x = np.array([v for j in jobs for k, v in enumerate(j["values"]) for o in j["onset"][k] if o is not None])
        y = np.array([o for j in jobs for k in range(len(j["values"])) for o in j["onset"][k] if o is not None])
        total = sum(len(o) for j in jobs for o in j["onset"])
        e = dict(members=total, censored=total - len(y), cpu_s=float(sum(j["cpu_s"] for j in jobs)))
        slope, se = ols_slope(x, y) if len(y) > 2 and np.ptp(x) > 0 else (math.nan, math.nan)
        e.update(slope=slope, stderr=se)
        out["brute"] = e
    for e in out.values():
        add_cost(e)
    return out


def ols_slope(x, y):
    """Least-squares slope of y on x and its ordinary standard error (independent points)."""
    A = np.c_[x, np.ones_like(x)]
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    cov = (resid @ resid / max(len(x) - 2, 1)) * np.linalg.inv(A.T @ A)
    return float(coef[0]), float(math.sqrt(cov[0, 0]))


def add_cost(e):
    """An estimate's relative error and the CPU time a 20 % error bar would take (stderr ~ cost^-1/2)."""
    d = e.get("derivative", e.get("slope"))
    e["relative_error"] = abs(e["stderr"] / d) if d and math.isfinite(d) else math.inf
    e["cpu_s_for_20pct"] = (e["cpu_s"] * (e["relative_error"] / 0.2) ** 2 if math.isfinite(e["relative_error"])
                            else math.inf)


def _theta_of(data, st):
    """The coefficient's value the study differentiates at: the middle of a CRN pair or of a
    brute-force sweep (recorded with the jobs)."""
    for kind in ("crn", "crn_h2"):
        for j in _jobs(data, st, kind):
            if "theta" in j:
                return j["theta"]
    for j in _jobs(data, st, "brute"):
        return j["values"][len(j["values"]) // 2]
    return None


def _jobs(data, st, kind):
    """The finished jobs of study ``st`` and estimator ``kind``, in the order they ran."""
    return [v for k, v in data["jobs"].items() if k.startswith(f"{st}:{kind}:")]


def _brute_xy(jobs):
    """All brute-force members of ``jobs``: parameter values and measures, flattened."""
    x = np.concatenate([np.repeat(j["values"], len(j["y"][0])) for j in jobs])
    y = np.concatenate([np.ravel(j["y"]) for j in jobs])
    return x, y


# a value whose standard error is over half of it lies within two standard errors of zero: it is
# reported as zero with its bound, not with a relative error
ZERO_REL_ERROR = 0.5


def save(path, data):
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def add_job(path, name, rec, jax_version):
    """Add one finished job to the results file, under a lock and re-reading the file first, so
    that several study processes (``--only`` with disjoint jobs, one per core) can share it."""
    import fcntl
    with open(path.with_suffix(".lock"), "w") as lk:
        fcntl.flock(lk, fcntl.LOCK_EX)
        data = json.loads(path.read_text()) if path.exists() else {"jobs": {}}
        data["jobs"][name] = rec
        data["jax"] = jax_version
        save(path, data)
    return data


def summarise(data):
    """Per study: CRN (h and h/2) and brute-force estimates with standard errors."""
    out = {}
    for st, spec in STUDIES.items():
        res = dict(what=spec["what"], key=spec["key"], window=spec["window"])
        th = _theta_of(data, st)
        if th is not None:
            res["theta"] = th
        for kind in ("crn", "crn_h2"):
            jobs = _jobs(data, st, kind)
            if not jobs:
                continue
            h = jobs[0]["h"]
            lo = np.concatenate([j["lo"] for j in jobs])
            hi = np.concatenate([j["hi"] for j in jobs])
            per = (hi - lo) / (2 * h)
            n = len(per)
            res[kind] = dict(h=h, seeds=n, derivative=float(per.mean()),
                             stderr=float(per.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                             value=float(np.r_[lo, hi].mean()), seed_spread=float(np.r_[lo, hi].std(ddof=1)),
                             cpu_s=float(sum(j["cpu_s"] for j in jobs)), wall_s=float(sum(j["wall_s"] for j in jobs)),
                             member_revolutions=float(sum(j["members"] * j["revolutions"] for j in jobs)))
        jobs = _jobs(data, st, "brute")
        if jobs:
            x, y = _brute_xy(jobs)
            slope, se = ols_slope(x, y)
            # curvature: how far the middle value's members sit from the ends' secant (a central
            # difference over +-h is biased by the curvature, O(h^2))
            ys = [np.concatenate([np.ravel(j["y"][k]) for j in jobs]) for k in range(3)]
            bend = float((ys[0].mean() + ys[2].mean()) / 2 - ys[1].mean())
            bend_se = float(math.sqrt((ys[0].var(ddof=1) / ys[0].size + ys[2].var(ddof=1) / ys[2].size) / 4
                                      + ys[1].var(ddof=1) / ys[1].size)) if ys[1].size > 1 else math.nan
            res["brute"] = dict(values=jobs[0]["values"], members=len(y), slope=slope,
                                stderr=se, bend=bend, bend_stderr=bend_se,
                                cpu_s=float(sum(j["cpu_s"] for j in jobs)), wall_s=float(sum(j["wall_s"] for j in jobs)),
                                member_revolutions=float(sum(j["members"] * j["revolutions"] for j in jobs)))
        jobs = _jobs(data, st, "pathwise")
        if jobs:
            d = np.array([row["derivative"] for j in jobs for row in j["rows"]])
            res["pathwise"] = dict(window_steps=jobs[0]["window_steps"], windows=len(d), derivative=float(d.mean()),
                                   stderr=float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else math.nan,
                                   cpu_s=float(sum(j["cpu_s"] for j in jobs)), wall_s=float(sum(j["wall_s"] for j in jobs)))
        c, b = res.get("crn"), res.get("brute")
        if c and b and math.isfinite(c["stderr"]):
            res["crn_vs_brute_sigma"] = (c["derivative"] - b["slope"]) / math.hypot(c["stderr"], b["stderr"])
        if c and b and math.isfinite(c["stderr"]) and b["stderr"] > 0:
            # the two are independent (brute-force seeds are shared with nothing): inverse-variance mean
            w = np.array([c["stderr"], b["stderr"]]) ** -2.0
            res["combined"] = dict(derivative=float((w @ [c["derivative"], b["slope"]]) / w.sum()),
                                   stderr=float(w.sum() ** -0.5))
        if c and res.get("crn_h2") and math.isfinite(res["crn_h2"]["stderr"]):
            c2 = res["crn_h2"]
            res["h_vs_h2_sigma"] = (c["derivative"] - c2["derivative"]) / math.hypot(c["stderr"], c2["stderr"])
        for k in ("crn", "crn_h2", "brute", "pathwise"):
            e = res.get(k)
            if e:
                add_cost(e)
        if spec.get("onset"):
            on = onset_summary(data, st)
            if on:
                res["onset"] = on
        if any(k in res for k in ("crn", "crn_h2", "brute", "pathwise")):
            out[st] = res
    return out


def seeds_for_20pct(e):
    """Seeds (CRN pairs, or members) a 20 % error bar would need if the derivative is as large as
    its estimate, from stderr ~ seeds^-1/2 (inf for an estimate of exactly zero)."""
    d = abs(e.get("derivative", e.get("slope", math.nan)))
    n = e.get("seeds", e.get("members"))
    if isinstance(n, list):
        n = len(n)
    if not (d > 0 and math.isfinite(e["stderr"])):
        return math.inf
    return n * (e["stderr"] / (0.2 * d)) ** 2


def _row(quantity, estimator, h, members, value, e):
    """One table row; an estimate within two standard errors of zero (or none) gets no relative
    error and no cost extrapolation."""
    zero = not math.isfinite(e["relative_error"]) or e["relative_error"] > ZERO_REL_ERROR
    return (f"| {quantity} | {estimator} | {h} | {members} | {value} ± {e['stderr']:.2g} | "
            + ("≈ 0 | " if zero else f"{100 * e['relative_error']:.0f} % | ")
            + f"{e['cpu_s']:.0f} | " + ("– |" if zero else f"{e['cpu_s_for_20pct']:.0f} |"))


def markdown(summary):
    rows = ["| quantity | estimator | h | members | derivative ± s.e. | rel. error | CPU s | CPU s for 20 % |",
            "|---|---|---|---|---|---|---|---|"]
    for st, r in summary.items():
        for k, lab in (("crn", "CRN"), ("crn_h2", "CRN, h/2"), ("brute", "brute force (independent seeds)"),
                       ("pathwise", "pathwise, 50-step windows (a short-time response: another quantity)")):
            e = r.get(k)
            if not e:
                continue
            d = e.get("derivative", e.get("slope"))
            h = e.get("h", "")
            m = 2 * e["seeds"] if "seeds" in e else e.get("members", f"{e.get('windows')} windows")
            rows.append(_row(f"({st}) {r['what']}", lab, h, m, f"{d:.4g}", e))
    for st, r in summary.items():
        for k, lab in (("crn", "CRN"), ("brute", "brute force (independent seeds)")):
            e = r.get("onset", {}).get(k)
            if not e:
                continue
            d = e.get("derivative", e.get("slope"))
            m = (f"{e['seeds']} of {e['members'] // 2} pairs ({e['censored']} members without bands)" if k == "crn"
                 else f"{e['members'] - e['censored']} of {e['members']} ({e['censored']} without bands)")
            name = STUDIES[st].get("label", r["key"].split(".", 1)[1])
            rows.append(_row(f"({st}) d(band onset)/d {name} (revolutions per unit), E twin", lab, e.get("h", ""), m,
                             f"{d:.3g}", e))
    lines = ["\n".join(rows), ""]
    for st, r in summary.items():
        bits = []
        if "crn_vs_brute_sigma" in r:
            bits.append(f"CRN − brute force = {r['crn_vs_brute_sigma']:+.1f} combined standard errors")
        if "h_vs_h2_sigma" in r:
            bits.append(f"h − h/2 = {r['h_vs_h2_sigma']:+.1f} combined standard errors")
        if "combined" in r:
            bits.append(f"CRN and brute force combined (inverse-variance): {r['combined']['derivative']:.2g} ± "
                        f"{r['combined']['stderr']:.2g}")
        if "brute" in r and math.isfinite(r["brute"]["bend_stderr"]):
            bits.append(f"brute-force ends' mean − middle value = {r['brute']['bend']:+.2g} ± {r['brute']['bend_stderr']:.1g} "
                        "(the secant's curvature)")
        if "crn" in r and r["crn"]["relative_error"] > ZERO_REL_ERROR:
            bits.append(f"CRN: zero within two standard errors, |derivative| < "
                        f"{abs(r['crn']['derivative']) + 2 * r['crn']['stderr']:.2g}")
            bits.append(f"a 20 % bar at the estimate's size would need about {_count(seeds_for_20pct(r['crn']))} "
                        "CRN seeds")
        elif "crn" in r and r["crn"]["relative_error"] > 0.2:
            bits.append(f"a 20 % bar would need about {_count(seeds_for_20pct(r['crn']))} CRN seeds "
                        f"(it has {r['crn']['seeds']})")
        if "crn" in r:
            bits.append(f"ensemble mean of the measure {r['crn']['value']:.4f} (member spread {r['crn']['seed_spread']:.4f})")
        on = r.get("onset", {})
        if "crn" in on and math.isfinite(on["crn"]["stderr"]):
            e = on["crn"]
            bits.append(f"band onset at revolution {e['value']:.1f} on average (member spread {e['seed_spread']:.1f})")
            if e["relative_error"] > ZERO_REL_ERROR:
                bits.append(f"onset derivative zero within two standard errors, |d onset/d theta| < "
                            f"{abs(e['derivative']) + 2 * e['stderr']:.2g} revolutions per unit; a 20 % bar at the "
                            f"estimate's size would need about {_count(seeds_for_20pct(e))} CRN seeds")
            elif e["relative_error"] > 0.2:
                bits.append(f"a 20 % bar on the onset derivative would need about {_count(seeds_for_20pct(e))} "
                            f"CRN seeds (it has {e['seeds']})")
            if e["censored"]:
                bits.append(f"{e['censored']} of {e['members']} members formed no bands by revolution "
                            f"{STUDIES[st]['window'][1]:g} and are left out of the onset derivative (so are their "
                            f"partners); with their onsets set to revolution {STUDIES[st]['window'][1]:g} it would be "
                            f"{e['derivative_censored_at_end']:.3g} (their true onsets are later still), and an error bar "
                            f"from {e['seeds']} pairs is itself uncertain")
        if "crn" in on and "brute" in on and math.isfinite(on["crn"]["stderr"]) and math.isfinite(on["brute"]["stderr"]):
            bits.append(f"onset: CRN − brute force = "
                        f"{(on['crn']['derivative'] - on['brute']['slope']) / math.hypot(on['crn']['stderr'], on['brute']['stderr']):+.1f} "
                        "combined standard errors")
        if bits:
            lines.append(f"- ({st}): " + "; ".join(bits) + ".")
    return "\n".join(lines)


def _count(n):
    return "an unbounded number of" if not math.isfinite(n) else f"{int(math.ceil(n)):,}"


def plot_bands(summary, path):
    """The band studies side by side: relative sensitivities theta * d y / d theta (the change of
    y for a 100 % change of the coefficient, to first order) of <S_a> over the window (left) and
    of the band onset (right), CRN and brute force with their standard errors."""
    from matplotlib.figure import Figure
    sts = [st for st in summary if STUDIES[st].get("onset")]
    fig = Figure(figsize=(9, 3.4), constrained_layout=True)
    axes = fig.subplots(1, 2)
    for ax, which, ylab in ((axes[0], None, r"$\theta\,d\langle S_a\rangle/d\theta$, revolutions 30-40"),
                            (axes[1], "onset", r"$\theta\,d(\mathrm{onset})/d\theta$ (revolutions)")):
        for i, st in enumerate(sts):
            r = summary[st]
            theta = r.get("theta", STUDIES[st].get("theta"))
            src = r.get(which, {}) if which else r
            for off, k, c, lab in ((-0.12, "crn", "C0", "CRN"), (0.12, "brute", "C2", "brute force")):
                e = src.get(k)
                if not e or theta is None:
                    continue
                d = e.get("derivative", e.get("slope"))
                if not math.isfinite(d):
                    continue
                ax.errorbar(i + off, theta * d, theta * e["stderr"], fmt="s", color=c, capsize=4,
                            label=lab if i == 0 else None)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xticks(range(len(sts)), [STUDIES[st].get("tex", STUDIES[st]["key"]) for st in sts])
        ax.set_ylabel(ylab)
        ax.legend(fontsize=8)
    fig.suptitle("E twin (2,350 particles, mixed start): which friction makes the bands "
                 "(response to a 100 % change, ± s.e.)", fontsize=10)
    fig.savefig(path, dpi=120)


def plot(data, summary, st, path):
    """Per-seed CRN derivatives at h and h/2 with their means and the brute-force slope (left),
    and the brute-force members against the parameter with the fitted slope and the CRN slope
    through their mean (right), for study ``st``."""
    from matplotlib.figure import Figure
    lab = STUDIES[st]["figure"]
    fig = Figure(figsize=(9, 3.4), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2)
    res = summary[st]
    ticks, names = [], []
    for k, (kind, c) in enumerate((("crn", "C0"), ("crn_h2", "C1"))):
        jobs = _jobs(data, st, kind)
        if not jobs:
            continue
        per = np.concatenate([(np.array(j["hi"]) - np.array(j["lo"])) / (2 * j["h"]) for j in jobs])
        ax1.plot(k + np.linspace(-0.12, 0.12, per.size), per, "o", color=c, alpha=0.6)
        ax1.errorbar(k + 0.3, res[kind]["derivative"], res[kind]["stderr"], fmt="s", color=c, capsize=4)
        ticks.append(k)
        names.append(f"CRN h = {jobs[0]['h']:g}\n(per seed)")
    if "brute" in res:
        ax1.errorbar(2.3, res["brute"]["slope"], res["brute"]["stderr"], fmt="s", color="C2", capsize=4)
        ticks.append(2.3)
        names.append("brute force")
    ax1.axhline(0, color="k", lw=0.5)
    ax1.set_xticks(ticks, names)
    ax1.set_ylabel(f"d({lab['y'].split(',')[0]})/d{lab['theta']} (mean ± s.e.)")
    jobs = _jobs(data, st, "brute")
    if jobs:
        x, y = _brute_xy(jobs)
        ax2.plot(x, y, "o", color="C2", alpha=0.6, label="independent seeds")
        xs = np.array([x.min(), x.max()])
        b = res["brute"]
        ax2.plot(xs, y.mean() + b["slope"] * (xs - x.mean()), "C2-", label=f"fit: {b['slope']:.2g} ± {b['stderr']:.1g}")
        if "crn" in res:
            ax2.plot(xs, y.mean() + res["crn"]["derivative"] * (xs - x.mean()), "C0--",
                     label=f"CRN: {res['crn']['derivative']:.2g} ± {res['crn']['stderr']:.1g}")
        ax2.set_xlabel(lab["theta"])
        ax2.set_ylabel(lab["y"])
        ax2.legend(fontsize=8)
    fig.suptitle(lab["title"], fontsize=10)
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/sensitivity/study.json", help="results file (resumed if present)")
    ap.add_argument("--rounds", type=int, default=4, help="rounds of jobs (each adds seeds to every estimate)")
    ap.add_argument("--only", default=None, help="comma-separated job names to run (e.g. a:crn:0)")
    ap.add_argument("--report", default=None, help="rewrite the table in this markdown page and exit")
    a = ap.parse_args(argv)
    out = Path(a.out)
    data = json.loads(out.read_text()) if out.exists() else {"jobs": {}}
    if a.report:
        summ = summarise(data)
        page = Path(a.report)
        text = page.read_text()
        m0, m1 = "<!-- sensitivity-table -->", "<!-- /sensitivity-table -->"
        if m0 not in text:
            raise SystemExit(f"{page}: no {m0} marker")
        b0, b1 = "<!-- band-table -->", "<!-- /band-table -->"
        bands = {k: v for k, v in summ.items() if STUDIES[k].get("onset")}
        # the band studies get their own table where the page has its markers
        rest_ = {k: v for k, v in summ.items() if k not in bands} if b0 in text else summ
        head, rest = text.split(m0, 1)
        tail = rest.split(m1, 1)[1]
        text = head + m0 + "\n" + markdown(rest_) + "\n" + m1 + tail
        if b0 in text:
            head, rest = text.split(b0, 1)
            tail = rest.split(b1, 1)[1]
            text = head + b0 + "\n" + markdown(bands) + "\n" + b1 + tail
        page.write_text(text)
        (out.parent / "summary.json").write_text(json.dumps(summ, indent=1))
        for st in STUDIES:
            if st in summ and "figure" in STUDIES[st]:
                plot(data, summ, st, out.parent / f"sensitivity_{st}.png")
        if any(STUDIES[st].get("onset") for st in summ):
            plot_bands(summ, out.parent / "sensitivity_bands.png")
        print(markdown(summ))
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    todo = a.only.split(",") if a.only else job_list(a.rounds)
    log = lambda *x: print(*x, file=sys.stderr, flush=True)
    for name in todo:
        if name in (json.loads(out.read_text()) if out.exists() else {"jobs": {}})["jobs"]:
            continue      # done, by this process or by another sharing the file
        log(f"sensitivity study: job {name} ({time.strftime('%H:%M:%S')})")
        data = add_job(out, name, run_job(name, log), __import__("jax").__version__)
        log(f"  done in {data['jobs'][name]['wall_s']:.0f} s; " + json.dumps(
            {k: {kk: vv for kk, vv in v.items() if kk in ('derivative', 'slope', 'stderr')}
             for k, v in summarise(data)[name.split(':')[0]].items() if isinstance(v, dict)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
