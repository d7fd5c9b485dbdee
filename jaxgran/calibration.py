"""Calibration of contact coefficients to measured bulk observables of a drum.

    jaxgran calibrate CONFIG --target repose=31.2+-0.3,speed=1.25+-0.02 --fit params.mu.bb,params.gamma_s.bb

This is how DEM users calibrate: a drum is run in the laboratory, its dynamic angle of repose
and the speed of its flowing layer are measured, and the contact coefficients are chosen so
that the simulated drum shows the same.  Both observables are time averages of a chaotic
flow, so the derivative that matters is the derivative of the *ensemble mean* of the average.
The pathwise (window) gradient is the response within the chaos horizon, another and much
smaller quantity (docs/sensitivity.md: 270 times smaller for S_r), so it is biased here by
construction; the gradient is taken by central differences with common random numbers
(:func:`jaxgran.sensitivity.crn_derivative`'s estimator) for every fitted coefficient at
once: one vmapped ensemble of ``2 p x seeds`` members per iteration.

The step is Gauss-Newton on the residuals weighted by their noise, damped (Levenberg-Marquardt)
and applied through optax: the optimiser receives the Gauss-Newton direction as its gradient
(``optax.sgd(1.0)`` applies it as it is; ``optax.adam(lr)`` receives the plain gradient of
the loss instead, ``preconditioned=False``).

**Validity diagnostic, at every step**: the t-ratio |J|/stderr of every Jacobian entry (below
2 the column is noise, the step along it is not to be trusted), and the gain ratio of the
step just taken (the loss's actual change over the change its linear model predicted; near 1:
the model holds; a loss that rose by more than its noise rejects the step, which is undone
and the damping raised).

**Uncertainty**: the covariance of the fitted coefficients is (A^T A)^-1, A the Jacobian with
each row divided by the combined noise of its target and of the simulated mean; the Jacobian's
own noise is not propagated (its t-ratios say when it matters).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from . import config as C, ensemble, io
from .errors import ConfigError
from .measures import SERIES
from .precision import x64
from .io import check_output_folder
from .sensitivity import config_value, crn_estimate, time_mean

# the observables a target may name: short names for the two a drum is calibrated on, and any series
ALIASES = {"repose": "repose_deg", "speed": "surface_speed"}
REL_H = 0.2   # default difference step, relative to the coefficient's current value
DETERMINED_T = 3.0   # a direction is determined when its singular value is this many of its s.e. from zero
REFINE_T = 1.5 * DETERMINED_T   # the t a re-evaluation with more seeds aims at (t grows like sqrt(seeds))


def measure_name(name: str) -> str:
    m = ALIASES.get(name, name)
    if m not in SERIES:
        raise ConfigError(f"--target {name!r} is not a measure: expected one of "
                          f"{', '.join(list(ALIASES) + [s for s in SERIES if s not in ALIASES.values()])}")
    return m


def parse_targets(texts) -> dict:
    """``"repose=31.2+-0.3,speed=1.25"`` -> {"repose_deg": (31.2, 0.3), "surface_speed": (1.25, None)};
    ``"scene.omega=0.25: repose=28.6+-0.3"`` -> {"scene.omega=0.25:repose_deg": (28.6, 0.3)} (measured on
    the drum with that override; several ``;``-separated overrides allowed).  A list of such texts
    (one per --target) is merged."""
    out = {}
    for text in ([texts] if isinstance(texts, str) else list(texts or ())):
        cond, _, rest = text.rpartition(":")
        for m, v in _parse_measures(rest).items():
            lab = label(cond.strip(), m)
            if lab in out:
                raise ConfigError(f"--target {lab} is given twice")
            out[lab] = v
    if not out:
        raise ConfigError("--target: no targets given, e.g. --target repose=31.2+-0.3,speed=1.25+-0.02")
    return out


def _parse_measures(text: str) -> dict:
    out = {}
    for part in [p.strip() for p in (text or "").split(",") if p.strip()]:
        if "=" not in part:
            raise ConfigError(f"--target {part!r}: expected NAME=VALUE or NAME=VALUE+-ERROR, e.g. repose=31.2+-0.3")
        name, val = (s.strip() for s in part.split("=", 1))
        m = measure_name(name)
        if m in out:
            raise ConfigError(f"--target {name} is given twice")
        v, _, e = val.replace("±", "+-").partition("+-")
        try:
            value, err = float(v), (float(e) if e.strip() else None)
        except ValueError:
            raise ConfigError(f"--target {part!r}: {val!r} is not a number (or NUMBER+-ERROR)") from None
        if not math.isfinite(value) or (err is not None and not (math.isfinite(err) and err > 0)):
            raise ConfigError(f"--target {part!r}: expected a finite value and an error > 0")
        out[m] = (value, err)
    return out


def parse_assignments(text: str, what: str, percent: bool = False) -> dict:
    """``"params.mu.bb=0.3,params.gamma_s.bb=4"`` -> {key: float}; with ``percent``, a value may
    also be ``50%`` (kept as the text, a step relative to the coefficient's current value)."""
    out = {}
    for part in [p.strip() for p in (text or "").split(",") if p.strip()]:
        k, eq, v = part.partition("=")
        k, v = k.strip(), v.strip()
        if percent and eq and v.endswith("%"):
            relative_step(v, f"{what} {k}")
            out[k] = v
            continue
        try:
            out[k] = float(v)
        except ValueError:
            raise ConfigError(f"{what} {part!r}: expected KEY=NUMBER{' or KEY=PERCENT%' if percent else ''}, "
                              f"e.g. params.mu.bb=0.5") from None
        if not eq or not math.isfinite(out[k]):
            raise ConfigError(f"{what} {part!r}: expected KEY=NUMBER, e.g. params.mu.bb=0.5")
    return out


def relative_step(text: str, what: str) -> float:
    """``"50%"`` -> 0.5, refused outside 0 < step < 100 % (the difference runs at theta (1 -/+ step))."""
    try:
        r = float(text[:-1]) / 100
    except ValueError:
        r = math.nan
    if not (0 < r < 1):
        raise ConfigError(f"{what} = {text!r}: a relative difference step must lie in 0% < h < 100% "
                          f"(the difference runs at the value times 1 - h, which must stay > 0)")
    return r


def _apply(cfg, theta: dict, seed: int = None):
    """The config with ``theta``'s coefficients (and a seed), validated in the config's words."""
    sets = [f"{k}={v!r}" for k, v in theta.items()] + ([f"initial.seed={seed}"] if seed is not None else [])
    return C.validate(C.apply_sets(cfg, sets))


def fit_value(cfg, k) -> float:
    try:
        return config_value(cfg, k)
    except ConfigError as e:
        raise ConfigError(f"--fit {k}: {e} (coefficients are params.<name>.<pair> or wall.<name>.<species>, "
                          f"e.g. params.mu.bb; docs/config.md)") from None


def check_fit(cfg, keys, h: dict):
    """Refuse, before any work, a key that is not a single float coefficient, or a step h that
    would take it out of its allowed range (every coefficient here is >= 0)."""
    if not keys:
        raise ConfigError("--fit: no coefficients given, e.g. --fit params.mu.bb,params.gamma_s.bb")
    if len(set(keys)) < len(keys):
        raise ConfigError(f"--fit {','.join(keys)}: a coefficient is named twice")
    for k in keys:
        if not k.startswith(("params.", "wall.")):
            raise ConfigError(f"--fit {k}: only contact coefficients (params.* or wall.*) can be fitted")
        v = fit_value(cfg, k)
        if not h[k] > 0 or v - h[k] < 0:
            raise ConfigError(f"--fit {k} = {v:g} with step h = {h[k]:g}: expected 0 < h <= {k} "
                              f"(the difference runs at {k} - h, which must stay >= 0)")
        _apply(cfg, {k: v - h[k]})   # validated up front, in the config's words


def _window_means(series, names, window):
    return {m: time_mean(series, m, *window) for m in names}


@x64
def simulate_means(cfg, points, names, seeds, window, seed0, log=print, progress=False, parts=None):
    """Time means over ``window`` of every measure in ``names``, for every point in ``points``
    (dicts of coefficient values) x seeds seed0 ... seed0 + seeds - 1, as one ensemble (or in
    ``parts``, :class:`jaxgran.ensemble.Parts`: split into tasks, on a Dask scheduler where it names one).
    Returns ({name: array (points, seeds)}, particle-steps, wall seconds)."""
    mem = [(_apply(cfg, p, seed0 + s), dict(p, **{"initial.seed": seed0 + s}))
           for p in points for s in range(seeds)]
    res, = ensemble.run_parts([mem], window[1], parts or ensemble.Parts(), progress, log=lambda *a: None,
                              what="calibrate")
    y = _window_means(res["series"], names, window)
    steps = int(round(window[1] * C.steps_per_revolution(cfg)))
    return ({m: v.reshape(len(points), seeds) for m, v in y.items()},
            len(mem) * C.n_particles(cfg) * steps, res["wall_s"])


def split_label(label: str):
    """A target's label is ``MEASURE`` (measured on the configured drum) or ``CONDITION:MEASURE``,
    CONDITION being ``;``-separated config overrides of the drum it was measured on, e.g.
    ``scene.omega=0.25:repose_deg``: the same drum turned at another speed."""
    cond, _, m = label.rpartition(":")
    return cond.strip(), measure_name(m.strip())


def label(cond: str, measure: str) -> str:
    return f"{cond}:{measure}" if cond else measure


def conditioned(cfg, cond: str):
    """The drum of a condition (its overrides applied and validated before any work)."""
    return C.validate(C.apply_sets(cfg, [x.strip() for x in cond.split(";") if x.strip()])) if cond else cfg


def _by_condition(labels):
    out = {}
    for lab in labels:
        c, m = split_label(lab)
        out.setdefault(c, []).append((lab, m))
    return out


def measure_targets(cfg, theta: dict, labels, seeds: int = 6, window=(1.0, 4.0), seed0: int = 10_000, log=print,
                    progress=False, parts=None) -> dict:
    """Synthetic measurements: the ensemble mean (and its standard error) of each measure (a
    label, :func:`split_label`) at ``theta``, from independent seeds (seed0 and up: none shared
    with a calibration's)."""
    out = {}
    for cond, items in _by_condition(labels).items():
        y, cost, wall = simulate_means(conditioned(cfg, cond), [theta], [m for _, m in items], seeds, window, seed0,
                                       log, progress, parts=parts)
        for lab, m in items:
            v = y[m]
            out[lab] = (float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)))
    return out


def evaluate(cfg, theta: dict, keys, h: dict, labels, seeds, window, seed0, log=print, progress=False, parts=None):
    """Value and CRN Jacobian of the ensemble means of every target label at ``theta``, one
    ensemble per condition (drum), rows in the order of ``labels``."""
    rows = {}
    cost, wall = 0, 0.0
    for cond, items in _by_condition(labels).items():
        ev = _evaluate_one(conditioned(cfg, cond), theta, keys, h, [m for _, m in items], seeds, window, seed0, log,
                           progress, parts)
        cost += ev["particle_steps"]
        wall += ev["wall_s"]
        for i, (lab, _) in enumerate(items):
            rows[lab] = {k: ev[k][i] for k in ("y", "y_se", "J", "J_se")}
    return dict(theta=dict(theta), **{k: np.array([rows[lab][k] for lab in labels]) for k in ("y", "y_se", "J", "J_se")},
                particle_steps=cost, wall_s=wall)


def _evaluate_one(cfg, theta: dict, keys, h: dict, names, seeds, window, seed0, log=print, progress=False,
                  parts=None):
    """Value and CRN Jacobian of the measures' ensemble means at ``theta`` on one drum: member
    pairs at theta_k -/+ h_k from the same seed.  The value is the mean over every member (to O(h^2))."""
    points = []
    for k in keys:
        for sgn in (-1, 1):
            points.append(dict(theta, **{k: theta[k] + sgn * h[k]}))
    y, cost, wall = simulate_means(cfg, points, names, seeds, window, seed0, log, progress, parts=parts)
    m, p = len(names), len(keys)
    J, J_se = np.zeros((m, p)), np.zeros((m, p))
    val, val_se = np.zeros(m), np.zeros(m)
    for i, n in enumerate(names):
        a = y[n].reshape(p, 2, seeds)
        J[i], J_se[i], _ = crn_estimate(a[:, 0], a[:, 1], [h[k] for k in keys])   # (p, seeds) pairs
        # the seeds are the independent units: one mean per seed over its 2p members
        per_seed = a.mean(axis=(0, 1))
        val[i], val_se[i] = per_seed.mean(), per_seed.std(ddof=1) / math.sqrt(seeds)
    return dict(theta=dict(theta), y=val, y_se=val_se, J=J, J_se=J_se, particle_steps=cost, wall_s=wall)


def _gn(ev, t, scale, lam):
    """Damped Gauss-Newton step on r = (y - t)/scale, and the loss change its model predicts."""
    A = ev["J"] / scale[:, None]
    r = (ev["y"] - t) / scale
    H = A.T @ A
    g = A.T @ r
    step = -np.linalg.solve(H + lam * np.diag(np.diag(H)) + 1e-12 * np.eye(len(g)), g)
    predicted = float(np.sum((r + A @ step) ** 2) - np.sum(r ** 2))
    return step, 2 * g, predicted


def _covariance(ev, t_err):
    s = np.sqrt(t_err ** 2 + ev["y_se"] ** 2)
    A = ev["J"] / s[:, None]
    try:
        return np.linalg.inv(A.T @ A)
    except np.linalg.LinAlgError:
        return np.full((A.shape[1],) * 2, np.inf)


def identifiability(ev, t_err) -> dict:
    """Is every direction of the coefficients determined by the targets?  The smallest singular
    value of A (the Jacobian in units of the targets' noise) against its own noise (first order:
    the Jacobian's standard errors projected on its singular vectors).  A smallest singular value
    within two of its standard errors of zero means the targets fix only the other combinations:
    the linear error bars would then be finite only because of the Jacobian's noise."""
    s = np.sqrt(t_err ** 2 + ev["y_se"] ** 2)
    A, dA = ev["J"] / s[:, None], ev["J_se"] / s[:, None]
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    u, v = U[:, -1], Vt[-1]
    sd = float(np.sqrt(np.sum(np.outer(u, v) ** 2 * dA ** 2)))
    return dict(singular_values=sv.tolist(), smallest_se=sd, t=float(sv[-1] / max(sd, 1e-300)),
                weak_direction=v.tolist(), determined=bool(sv[-1] > DETERMINED_T * sd))


def root_spread(ev, t, t_err, theta, keys, draws: int = 400, seed: int = 0):
    """The linearised root's spread when both the targets and the Jacobian are redrawn within
    their errors (the Jacobian's noise propagated, which the linear covariance leaves out):
    half the 16-84 % range per coefficient, and the correlation of the draws."""
    rng = np.random.default_rng(seed)
    s = np.sqrt(t_err ** 2 + ev["y_se"] ** 2)
    out = []
    for _ in range(draws):
        Jb = ev["J"] + ev["J_se"] * rng.standard_normal(ev["J"].shape)
        rb = (ev["y"] + s * rng.standard_normal(s.shape) - t) / s
        step, *_ = np.linalg.lstsq(Jb / s[:, None], -rb, rcond=None)
        out.append([theta[k] + step[j] for j, k in enumerate(keys)])
    out = np.array(out)
    lo, hi = np.percentile(out, [16, 84], axis=0)
    half = 0.5 * (hi - lo)
    # a robust correlation: of the ranks, so that a few runaway draws along a weak direction do not rule it
    rk = np.argsort(np.argsort(out, axis=0), axis=0).astype(float)
    corr = np.corrcoef(rk.T) if len(keys) > 1 else np.ones((1, 1))
    return half, corr


class Evaluations:
    """The evaluations a calibration has made, kept in a JSON file rewritten atomically after each
    one.  The loop is deterministic given its evaluations, so the same calibration run again
    (same drum, targets, coefficients, start, seeds, window and steps) replays them instead of
    simulating: a killed run resumes where it stopped, and a run given more ``steps`` goes on."""

    def __init__(self, path, header: dict, log=print):
        self.path = None if path is None else Path(path)
        self.header = json.loads(json.dumps(header, sort_keys=True, default=str))
        self.done = []
        if self.path is not None and self.path.exists():
            try:
                d = json.loads(self.path.read_text())
                if not isinstance(d, dict) or not isinstance(d.get("evaluations"), list):
                    raise ValueError("not a calibration's evaluations")
            except (OSError, ValueError) as e:
                raise ConfigError(f"{self.path} cannot be read ({type(e).__name__}: {str(e).splitlines()[0][:80]}): "
                                  f"remove it to start the calibration afresh, or give another --out") from None
            if d.get("header") != self.header:
                diff = sorted(k for k in set(self.header) | set(d.get("header", {}))
                              if self.header.get(k) != d.get("header", {}).get(k))
                raise ConfigError(f"{self.path} holds the evaluations of another calibration (it differs in "
                                  f"{', '.join(diff)}): give another --out, or remove the file to start afresh")
            self.done = d["evaluations"]
            log(f"jaxgran calibrate: resuming, {len(self.done)} evaluations on file in {self.path}")

    def get(self, theta: dict, h: dict, simulate):
        for e in self.done:
            if e["theta"] == theta and e["h"] == h:
                return {k: (np.array(v) if k in ("y", "y_se", "J", "J_se") else v) for k, v in e.items()}
        ev = simulate()
        self.done.append(dict({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in ev.items()}, h=dict(h)))
        if self.path is not None:
            io.write_text_atomic(self.path, json.dumps(dict(header=self.header, evaluations=self.done)),
                                 "the calibration's evaluations")
        return ev


@x64
def calibrate(cfg, targets: dict, keys, start: dict = None, seeds: int = 6, window=(1.0, 4.0), h: dict = None,
              steps: int = 8, optimizer=None, preconditioned: bool = True, seed0: int = None, log=print,
              progress=False, checkpoint=None, max_seeds: int = None, parts=None) -> dict:
    """Fit the coefficients ``keys`` so that the ensemble means of the measures in ``targets``
    ({measure: (value, error or None)}) match them.  Starts at ``start`` (default: the config's
    values).  ``h``: {key: step} of the central differences, absolute (a number) or relative to the
    current value (a text, ``"50%"``); default ``REL_H`` = 20 % of each current value.  Beyond the
    chaos horizon the noise of a CRN difference barely depends on the step, so a weak coefficient's
    column gains t-ratio in proportion to a larger step, as long as the response stays near linear
    over it (docs/sensitivity.md, "Calibration").
    Returns dict(theta (the linearised root from the last evaluation), stderr, covariance,
    theta_evaluated, y, y_se, history (one entry per iteration, with its diagnostics),
    particle_steps, wall_s, converged).  ``checkpoint``: a file keeping every evaluation
    (:class:`Evaluations`): rerun with the same arguments to resume or to go on with more ``steps``.
    ``max_seeds``: when the loop converges but the weak direction is not determined (its t below
    ``DETERMINED_T``), re-evaluate at the converged point with the seeds that t asks for
    (``REFINE_T``, t growing like sqrt(seeds)), at most this many, instead of stopping there."""
    import optax
    keys = list(keys)
    start = dict(start or {})
    unknown = [k for k in start if k not in keys]
    if unknown:
        raise ConfigError(f"--start names {unknown}, which are not fitted (--fit {','.join(keys)})")
    if not keys:
        raise ConfigError("--fit: no coefficients given, e.g. --fit params.mu.bb,params.gamma_s.bb")
    theta = {k: float(start.get(k, fit_value(cfg, k))) for k in keys}
    # the difference steps: as given (absolute), else REL_H of the current value at every iteration
    # (a step that stays small while the coefficient grows drowns its column in seed noise)
    h = h_spec = dict(h or {})
    bad = [k for k in h if k not in keys]
    if bad:
        raise ConfigError(f"--h names {bad}, which are not fitted (--fit {','.join(keys)})")
    rel_h = {k: relative_step(v, f"--h {k}") for k, v in h.items() if isinstance(v, str)}
    fixed_h = {k: float(v) for k, v in h.items() if not isinstance(v, str)}
    steps_of = lambda th: {k: fixed_h.get(k, rel_h.get(k, REL_H) * abs(th[k])) for k in keys}   # noqa: E731
    h = steps_of(theta)
    check_fit(_apply(cfg, theta), keys, h)
    if int(seeds) < 2:
        raise ConfigError(f"--seeds {seeds}: expected >= 2 (the error bars are the scatter over seeds)")
    if max_seeds is not None and int(max_seeds) < int(seeds):
        raise ConfigError(f"--max-seeds {max_seeds}: expected >= --seeds {seeds} (the most seeds a re-evaluation "
                          f"at the converged point may use)")
    w0, w1 = map(float, window)
    if not (0 <= w0 < w1):
        raise ConfigError(f"--window {w0:g},{w1:g}: expected 0 <= start < end (revolutions)")
    names = list(targets)
    for cond in _by_condition(names):          # every drum validated before any work
        conditioned(_apply(cfg, theta), cond)
    t = np.array([targets[n][0] for n in names])
    t_err = np.array([targets[n][1] or 0.0 for n in names])
    seed0 = cfg["initial"]["seed"] if seed0 is None else int(seed0)
    memo = Evaluations(checkpoint, dict(config=cfg, targets={n: list(targets[n]) for n in names}, keys=keys,
                                        start=theta, seeds=int(seeds), window=[w0, w1], seed0=seed0, h=h_spec,
                                        optimizer=None if optimizer is None else repr(optimizer),
                                        preconditioned=preconditioned), log)
    opt = optimizer or optax.sgd(1.0)
    opt_state = opt.init({k: np.float64(v) for k, v in theta.items()})
    lo = {k: fixed_h.get(k, 0.0) for k in keys}   # theta_k - h_k must stay >= 0
    lam, history, cost, wall = 1e-3, [], 0, 0.0
    trust = 2.0   # the trust region: a coefficient moves by at most this factor per step
    best, scale = None, None
    converged = False
    for it in range(int(steps)):
        t0 = time.perf_counter()
        h = steps_of(theta)
        ev = memo.get(theta, h, lambda: evaluate(cfg, theta, keys, h, names, seeds, (w0, w1), seed0, log, progress,
                                                 parts))
        cost += ev["particle_steps"]
        wall += ev["wall_s"]
        if scale is None:   # fixed weights, so that losses are comparable between iterations
            scale = np.where(t_err > 0, np.sqrt(t_err ** 2 + ev["y_se"] ** 2), np.maximum(ev["y_se"], 1e-12))
        r = (ev["y"] - t) / scale
        loss = float(np.sum(r ** 2))
        # the loss's own noise, from the noise of the simulated means
        loss_se = float(2 * math.sqrt(np.sum((r * ev["y_se"] / scale) ** 2)) + np.sum((ev["y_se"] / scale) ** 2))
        tr = np.abs(ev["J"]) / np.maximum(ev["J_se"], 1e-300)
        entry = dict(iteration=it, theta=dict(theta), h=dict(h), y=ev["y"].tolist(), y_se=ev["y_se"].tolist(),
                     J=ev["J"].tolist(), J_se=ev["J_se"].tolist(), t_ratio=tr.tolist(), loss=loss, loss_se=loss_se,
                     particle_steps=ev["particle_steps"], seconds=time.perf_counter() - t0)
        accepted = True
        if best is not None:
            actual = loss - best["loss"]
            gain = actual / best["predicted"] if best["predicted"] < 0 else math.nan
            entry["gain"] = gain
            if actual > 2 * (loss_se + best["loss_se"]):   # worse beyond noise: undo, damp, shrink the region
                accepted = False
                lam = max(lam * 10, 1e-2)
                trust = math.sqrt(trust)
            else:
                lam = max(lam / 3, 1e-4)
                trust = min(2.0, trust * trust)
        entry["accepted"], entry["lambda"], entry["trust"] = accepted, lam, trust
        if accepted:
            best = dict(ev=ev, loss=loss, loss_se=loss_se, theta=dict(theta), opt_state=opt_state, entry=entry)
        ev_b = best["ev"]
        step, grad, predicted = _gn(ev_b, t, scale, lam)
        best["predicted"] = predicted
        resid_ok = bool(np.all(np.abs(ev_b["y"] - t) <= 2 * np.sqrt(t_err ** 2 + ev_b["y_se"] ** 2)))
        sig = np.sqrt(np.abs(np.diag(_covariance(ev_b, t_err))))
        entry["consistent"] = resid_ok
        history.append(entry)
        log(_line(entry, keys, names, t, accepted))
        # a coefficient whose Jacobian column is noise in every row is not determined by the targets
        # at this noise: its error bar would be an underestimate, so that is not convergence
        determined = np.max(np.abs(ev_b["J"]) / np.maximum(ev_b["J_se"], 1e-300), axis=0) >= 2
        entry["determined"] = determined.tolist()
        if accepted and resid_ok and np.all(np.abs(step) <= sig) and np.all(determined):
            converged = True
            break
        if it == int(steps) - 1:
            break
        # the optimiser's update from the stored point: the Gauss-Newton direction given as its
        # gradient (sgd(1) applies it), or the loss gradient (adam and friends)
        g = -step if preconditioned else grad
        upd, opt_state = opt.update({k: np.float64(g[j]) for j, k in enumerate(keys)}, best["opt_state"],
                                    best["theta"])
        # the trust region (a factor two per step, shrunk after a rejected step): a noisy Jacobian must
        # not throw theta across the range, nor back onto a point already rejected
        theta = {k: float(np.clip(best["theta"][k] + upd[k], max(lo[k], best["theta"][k] / trust),
                                  trust * best["theta"][k])) for k in keys}
        best["opt_state"] = opt_state
    ev_b = best["ev"]
    step, _, _ = _gn(ev_b, t, scale, 0.0)
    cov = _covariance(ev_b, t_err)
    root = {k: float(best["theta"][k] + step[j]) for j, k in enumerate(keys)}
    # the error bars: the linear ones, or the spread with the Jacobian's noise when that is larger
    sd_lin = np.sqrt(np.abs(np.diag(cov)))
    half, corr = root_spread(ev_b, t, t_err, best["theta"], keys)
    sd = np.maximum(sd_lin, half)
    ident = identifiability(ev_b, t_err)
    if converged and not ident["determined"] and max_seeds is not None and int(seeds) < int(max_seeds):
        return _refine(cfg, targets, keys, best["theta"], int(seeds), int(max_seeds), ident["t"], history, cost, wall,
                       checkpoint, dict(window=(w0, w1), h=h_spec, steps=max(2, int(steps) - len(history)),
                                        optimizer=optimizer, preconditioned=preconditioned, seed0=seed0, log=log,
                                        progress=progress, parts=parts))
    det = np.array(best["entry"].get("determined", [True] * len(keys)), bool)
    if not ident["determined"]:   # the coefficients along the weak direction are not determined
        det &= np.abs(np.array(ident["weak_direction"])) < 0.3
        converged = False
    return dict(theta=root, stderr={k: float(sd[j]) for j, k in enumerate(keys)},
                stderr_linear={k: float(sd_lin[j]) for j, k in enumerate(keys)}, identifiability=ident,
                determined=dict(zip(keys, map(bool, det))), correlation=corr.tolist(),
                covariance=cov.tolist(), theta_evaluated=best["theta"], y=dict(zip(names, ev_b["y"].tolist())),
                y_se=dict(zip(names, ev_b["y_se"].tolist())), targets={n: list(targets[n]) for n in names},
                keys=keys, h=best["entry"]["h"], seeds=int(seeds), window=[w0, w1], history=history, particle_steps=int(cost),
                wall_s=wall, converged=converged)


def _refine(cfg, targets, keys, theta, seeds, max_seeds, t, history, cost, wall, checkpoint, kw):
    """The loop converged at ``theta`` but its weak direction is not determined (``t``): the same
    calibration from there with more seeds (as many as ``REFINE_T`` asks for, at least twice as
    many, at most ``max_seeds``) and the steps left (at least two), its history appended to this
    one's and the cost of both counted; it may refine again, up to ``max_seeds``."""
    more = min(max_seeds, max(2 * seeds, math.ceil(seeds * (REFINE_T / max(t, 1e-3)) ** 2)))
    kw["log"](f"jaxgran calibrate: converged, but the weak direction is {t:.1f} of its standard errors from zero "
              f"(< {DETERMINED_T:g}): re-evaluating at the converged point with {more} seeds per difference")
    if checkpoint is not None:
        checkpoint = Path(checkpoint).with_name(f"{Path(checkpoint).stem}_seeds{more}{Path(checkpoint).suffix}")
    sub = calibrate(cfg, targets, keys, start=theta, seeds=more, checkpoint=checkpoint, max_seeds=max_seeds, **kw)
    for e in history:
        e.setdefault("seeds", seeds)
    for e in sub["history"]:
        e.setdefault("seeds", more)
        e["iteration"] += len(history)
    sub.update(history=history + sub["history"], particle_steps=sub["particle_steps"] + int(cost),
               wall_s=sub["wall_s"] + wall, refined=[dict(from_seeds=seeds, t=t, seeds=more)] + sub.get("refined", []))
    return sub


def _line(e, keys, names, t, accepted):
    th = ", ".join(f"{k.split('.', 1)[1]} = {e['theta'][k]:.4g}" for k in keys)
    ys = ", ".join(f"{n} {y:.4g}±{s:.2g} (target {tt:.4g})" for n, y, s, tt in zip(names, e["y"], e["y_se"], t))
    tr = " ".join(f"{x:.1f}" for row in e["t_ratio"] for x in row)
    gain = f", gain {e['gain']:.2f}" if "gain" in e and math.isfinite(e["gain"]) else ""
    weak = " (some |J|/se < 2: that direction is noise)" if min(x for row in e["t_ratio"] for x in row) < 2 else ""
    return (f"jaxgran calibrate: iteration {e['iteration']}: {th}: {ys}; loss {e['loss']:.3g}±{e['loss_se']:.2g}"
            f"{gain}{'' if accepted else ', rejected (loss rose beyond its noise): step undone, damping raised'}; "
            f"|J|/se {tr}{weak}")


def grid_cost(result, lo: dict, hi: dict) -> dict:
    """What a brute-force grid over the box [lo, hi] costs to reach the calibration's accuracy:
    a spacing of one standard error per coefficient (so that the nearest grid point is within
    half an error bar), each point run with as many members as one calibration evaluation
    averages (so that its value is as precise)."""
    keys = result["keys"]
    pts = 1
    for k in keys:
        pts *= int(math.ceil(abs(hi[k] - lo[k]) / result["stderr"][k])) + 1
    per_eval = result["history"][0]["particle_steps"]
    return dict(points=pts, particle_steps=pts * per_eval, ratio=pts * per_eval / result["particle_steps"])


def cli(a):
    import sys
    log = lambda s: print(s, file=sys.stderr, flush=True)   # noqa: E731  progress on stderr
    cfg = C.load(a.config, a.set)
    keys = [k.strip() for k in a.fit.split(",") if k.strip()]
    start = parse_assignments(a.start, "--start")
    h = parse_assignments(a.h, "--h", percent=True)
    window = [float(x) for x in a.window.split(",")] if a.window else [1.0, 4.0]
    if len(window) != 2:
        raise ConfigError(f"--window {a.window!r}: expected START,END in revolutions, e.g. 1,4")
    out = Path(a.out)
    check_output_folder(out)     # a read-only or linked folder is one line now, not after the evaluations
    parts = ensemble.Parts(a.scheduler, a.members_per_task) if (a.scheduler or a.members_per_task) else None
    if a.synthetic:
        hidden = parse_assignments(a.synthetic, "--synthetic")
        names = [label(c.strip(), measure_name(n.strip())) for c in (a.at or [""])
                 for n in (a.measures or "repose,speed").split(",")]
        if a.target:
            raise ConfigError("--target and --synthetic both give the targets: use one")
        check_fit(_apply(cfg, hidden), list(hidden), {k: 1e-12 for k in hidden})
        log(f"jaxgran calibrate: measuring the synthetic targets at {hidden} ({a.seeds} independent seeds)")
        targets = measure_targets(cfg, hidden, names, a.seeds, window, log=log, progress=not a.quiet, parts=parts)
    else:
        if not a.target:
            raise ConfigError("--target is required (or --synthetic KEY=VALUE,... to make the targets)")
        targets = parse_targets(a.target)
        hidden = None
    res = calibrate(cfg, targets, keys, start, a.seeds, window, h, a.steps, log=log, progress=not a.quiet,
                    checkpoint=out / "evaluations.json", max_seeds=a.max_seeds, parts=parts)
    res["hidden"] = hidden
    res["config"] = a.config
    io.write_text_atomic(out / "calibration.json", json.dumps(res, indent=1), "the calibration's result")
    for k in keys:
        print(f"{k} = {res['theta'][k]:.4g} ± {res['stderr'][k]:.2g}"
              + ("" if res["determined"][k] else "  (NOT determined by these targets at this noise: the error "
                 "bar is a lower bound)") + (f"   (hidden: {hidden[k]:g})" if hidden and k in hidden else ""))
    if len(keys) == 2 and math.isfinite(res["correlation"][0][1]):
        print(f"correlation of the two: {res['correlation'][0][1]:+.2f} (near +-1: the targets fix one combination)")
    idf = res["identifiability"]
    if not idf["determined"]:
        w = ", ".join(f"{c:+.2f} {k}" for c, k in zip(idf["weak_direction"], keys))
        print(f"the targets do not determine the direction ({w}): its singular value is {idf['t']:.1f} of its own "
              f"standard errors from zero; more seeds or a longer --window sharpen it (--max-seeds N re-evaluates "
              f"the converged point with the seeds that t asks for)"
              + ("; a target that moves along it separates it (e.g. the same drum at another speed, --at)"
                 if len(keys) > 1 else ""))
    print(f"{'converged' if res['converged'] else 'NOT converged'} after {len(res['history'])} evaluations, "
          f"{res['particle_steps']:.3g} particle-steps, {res['wall_s']:.0f} s; wrote {out / 'calibration.json'}")
