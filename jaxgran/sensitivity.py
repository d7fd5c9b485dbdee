"""Sensitivities of drum measures to the friction parameters, with a validity check.

Dense granular flow is chaotic: a perturbation of the state grows like e^{lambda t}.
The pathwise (autodiff) derivative of a measure at time T contains that growth, so
beyond a horizon of order ln(tolerance)/lambda it measures the chaos, not the mean
response (a trial here: agreement with finite differences up to ~200 steps, then a
tenfold growth every ~100 steps).  jaxgran therefore offers

* :func:`pathwise` - value and ``jax.grad`` of any scalar of the final state with respect
  to ``mu``, ``gamma_s``, ``k_s`` (per species pair) and ``gamma_n``, through a
  checkpointed scan.  Exact for the realised trajectory; use it on short horizons.
* :func:`tangent_growth` - the validity diagnostic: a Benettin estimate of the leading
  Lyapunov exponent (two copies of the system, the whole state's separation renormalised
  every window, the alignment transient dropped, an error bar from blocks; float64 only)
  and the horizon ``reliable_steps = ln(tolerance) / lambda`` beyond which the pathwise
  derivative should not be trusted (``tolerance = 10`` by default).
* :func:`crn_derivative` - the long-horizon estimator used by default: central finite
  differences of a time-averaged measure over an ensemble of seeds with **common random
  numbers** (member k at theta + h and at theta - h starts from the same seed), run as one
  vmapped program.  Its error bar is the standard error over seeds.  It estimates the
  derivative of the *ensemble mean*, which is what a segregation study asks for, and its
  O(h^2) bias is checked against a brute-force sweep in the tests.
* :func:`window_pathwise` - the second candidate: pathwise derivatives over many short
  windows (shorter than the reliable horizon) averaged over windows and seeds.  It is
  cheap but measures the short-time response only; docs/accuracy.md compares both.

:func:`calibrate` runs an optax optimiser on any (value, grad) function, so the same
loop fits gamma_n to a restitution, mu to an angle of repose, or a segregation target.
"""
from __future__ import annotations

import math

import numpy as np
import jax
import jax.numpy as jnp

from .scene import ConfigError
from .precision import x64
from . import ensemble  # by module: callers (and tests) may swap ensemble.Ensemble

FRICTION_PARAMS = ("mu", "gamma_s", "k_s", "gamma_n")


def _with(params, theta: dict):
    """Params with entries replaced by traced values; scalars broadcast to all species pairs,
    ``name.ab`` (a, b in {s, b}) sets one pair."""
    idx = {"s": 0, "b": -1}
    for k, v in theta.items():
        if "." in k:
            name, pair = k.split(".")
            S = getattr(params, name).shape[0]
            a, b = (idx[c] % S for c in pair)
            params = params.set_pair(name, a, b, v)
        else:
            t = getattr(params, k)
            params = params.replace(**{k: jnp.broadcast_to(jnp.asarray(v, t.dtype), t.shape)})
    return params


def _objective(sim, state, observable, n_steps, params, block):
    """``f(theta, start) -> observable`` after ``n_steps`` from ``start``; the start state is an
    argument, so that one compiled program serves every start of the same shapes."""
    params = (sim.scene.params if params is None else params).astype(sim.scene.jdtype)
    if sim.lists is None:
        sim.adopt(state)
    lists = sim.lists

    def f(th, start):
        s, _ = sim.rollout(_with(params, th), start, n_steps, lists=lists, checkpoint=True, block=block)
        return observable(s)
    return f


def _theta(theta, dt):
    return {k: jnp.asarray(v, dt) for k, v in theta.items()}


@x64
def pathwise(sim, state, observable, n_steps: int, theta: dict, params=None, block: int = 0):
    """Value and gradient of ``observable(final_state)`` w.r.t. the entries of ``theta``.

    theta: e.g. {"mu": 0.1, "gamma_s.bb": 10.0, "k_s": 500.0, "gamma_n": 5.0}.
    Runs ``n_steps`` in one checkpointed scan (memory O(n_steps x state))."""
    f = _objective(sim, state, observable, n_steps, params, block)
    val, g = jax.jit(jax.value_and_grad(f))(_theta(theta, sim.scene.jdtype), state)
    return float(val), {k: float(v) for k, v in g.items()}


@x64
def pathwise_value(sim, state, observable, n_steps: int, params=None, block: int = 0):
    """The same objective as :func:`pathwise`, value only, compiled once: ``fn(theta) -> float``
    for finite-difference checks and scans over theta (one program for every theta with the
    same keys)."""
    f = jax.jit(_objective(sim, state, observable, n_steps, params, block))

    @x64
    def value(theta):
        return float(f(_theta(theta, sim.scene.jdtype), state))
    return value


def block_stderr(x, block: int):
    """Standard error of the mean of a correlated series ``x`` from non-overlapping blocks of
    ``block`` samples (blocks longer than the decorrelation time are nearly independent, so
    the spread of block means gives an honest error; the naive sigma/sqrt(n) underestimates it
    by sqrt(1 + 2 sum of the autocorrelations)).  Returns (mean, stderr, number of blocks)."""
    x = np.asarray(x, float)
    nb = len(x) // int(block)
    if nb < 2:
        raise ConfigError(f"block = {block}: expected at most {len(x) // 2} for {len(x)} samples (two blocks)")
    means = x[: nb * block].reshape(nb, block).mean(1)
    return float(x.mean()), float(means.std(ddof=1) / math.sqrt(nb)), nb


@x64
def tangent_growth(sim, state, n_steps: int, window: int = 50, eps: float = 1e-7, tolerance: float = 10.0,
                   params=None, seed: int = 0, transient: int = 2, block: int = 4):
    """Leading Lyapunov exponent (per step and per time unit) by the Benettin method.

    A copy of the state is displaced by ``eps`` (random direction in position space);
    both copies run ``window`` steps as a batch of two (so they share neighbour
    rebuilds), the separation of the *whole* state (positions; velocities and spins
    times dt; the tangential histories of the contacts both copies share, and of the
    walls) is measured and the copy is scaled back to ``eps`` along it.  The first
    ``transient`` windows (while the separation aligns with the growing direction) are
    dropped; the error bar is from blocks of ``block`` windows (:func:`block_stderr`).

    Refuses float32 scenes: their position resolution (~1e-7 of the drum size) is at or
    above any useful ``eps``, so the estimate measures rounding, not chaos.
    Returns dict(lambda_per_step, lambda_stderr, lambda_per_time, log_growth (per window),
    reliable_steps = ln(tolerance)/lambda, window)."""
    if sim.scene.dtype != "float64":
        raise ConfigError(f"tangent_growth needs a float64 scene (scene dtype is {sim.scene.dtype!r}): in float32 a "
                          f"perturbation of eps = {eps:g} is below the resolution of the positions and the "
                          f"exponent measures rounding noise; build the scene with dtype='float64'")
    if n_steps < window * (transient + 2):
        raise ConfigError(f"n_steps = {n_steps}: expected >= window x (transient + 2) = {window * (transient + 2)}")
    params = sim.scene.params if params is None else params
    rng = np.random.default_rng(seed)
    d = rng.normal(size=state.position.shape)
    d *= eps / np.linalg.norm(d)
    pert = state.replace(position=state.position + jnp.asarray(d, state.position.dtype))
    pair = sim.stack([state, pert])
    dt = sim.scene.dt
    logs = []

    def parts(s):
        """The (copy 0, copy 1, weight) pieces of the state that the separation counts."""
        out = [(s.position, 1.0), (s.velocity, dt)]
        if s.omega is not None:
            out.append((s.omega, dt))
        if s.wall_u is not None:
            out.append((s.wall_u, 1.0))
        return out

    def shared_u(s):
        same = (s.pairs.i[0] == s.pairs.i[1]) & (s.pairs.j[0] == s.pairs.j[1])
        return same[:, None]

    def sep(s):
        tot = sum(float(jnp.sum(((a[1] - a[0]) * w) ** 2)) for a, w in parts(s))
        if s.pairs.u is not None:
            tot += float(jnp.sum(jnp.where(shared_u(s), s.pairs.u[1] - s.pairs.u[0], 0.0) ** 2))
        return math.sqrt(tot)

    def rescale(s, scale):
        upd = {}
        for name in ("position", "velocity", "omega", "wall_u"):
            a = getattr(s, name)
            if a is not None:
                upd[name] = a.at[1].set(a[0] + (a[1] - a[0]) * scale)
        s = s.replace(**upd)
        if s.pairs.u is not None:
            u = s.pairs.u
            u1 = jnp.where(shared_u(s), u[0] + (u[1] - u[0]) * scale, u[1])
            s = s.replace(pairs=s.pairs.replace(u=u.at[1].set(u1)))
        return s

    for _ in range(n_steps // window):
        pair = sim.run(pair, window, params=params, chunk=window)
        g = sep(pair)
        logs.append(math.log(max(g, 1e-300) / eps))
        pair = rescale(pair, eps / max(g, 1e-300))
    kept = np.asarray(logs[transient:]) / window
    blk = max(1, min(int(block), len(kept) // 2))
    lam, err, _ = block_stderr(kept, blk)
    reliable = math.inf if lam <= 0 else math.log(tolerance) / lam
    return dict(lambda_per_step=lam, lambda_stderr=err, lambda_per_time=lam / dt, log_growth=np.asarray(logs),
                reliable_steps=reliable, window=window)


def time_mean(series, key, r0, r1):
    rev = np.asarray(series["revolutions"])
    y = np.stack(series[key], 1) if isinstance(series[key], list) else series[key]   # (B, T)
    sel = (rev >= r0) & (rev <= r1)
    if not np.any(sel):
        raise ConfigError(f"averaging window [{r0}, {r1}] revolutions holds no recorded time")
    return y[:, sel].mean(1)


def crn_estimate(lo, hi, h):
    """The common-random-numbers central difference, written once for the sensitivities and the
    calibration: ``lo`` and ``hi`` (..., seeds) are the measure of each seed's member pair run at
    theta - h and theta + h (``h``: a scalar or one per leading row).  Returns (derivative,
    stderr, per_seed): the mean over seeds of (hi - lo) / 2h, its standard error from the
    scatter over seeds (NaN for one seed; the seeds are the independent units), and each seed's."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    h = np.asarray(h, float)
    per = (hi - lo) / (2 * (h[..., None] if h.ndim else h))
    n = per.shape[-1]
    se = per.std(-1, ddof=1) / math.sqrt(n) if n > 1 else np.full(per.shape[:-1], math.nan)
    return per.mean(-1), se, per


@x64
def crn_derivative(cfg, key: str, h: float, seeds: int = 8, measure: str = "S_r", window=(0.5, 1.0),
                   sharded: bool = True, log=print, progress=False, seed0: int = None, callback=None):
    """d<measure>/d(key) of the ensemble mean by central differences with common random numbers.

    key: a config key such as "params.mu.bb" or "params.gamma_s.bb".  The time average of
    ``measure`` over ``window`` (revolutions) is taken per member.  Returns
    dict(value (ensemble mean at theta, to O(h^2)), derivative, stderr, per_seed, lo, hi, seeds, theta, h,
    series (every recorded measure, (members, samples): lo members first, as in :meth:`Ensemble.series_arrays`)).

    Choosing the window and h: the window should cover the phase of the process the question
    is about (segregation's early peak is revolutions 5-20, not the 0.5-1 revolution default,
    which suits the quick tests); beyond the chaos horizon (a few hundred steps) the two
    members of a pair decorrelate, so the error bar grows like 1/h, while the bias grows like
    h^2.  Check a result by halving h: the two estimates should agree within their errors
    (docs/sensitivity.md).  ``seed0`` picks the first seed (default: the config's), so
    batches of seeds can be added to a study.  ``callback(ensemble, measures)`` is called after
    every chunk (``Ensemble.run``), e.g. to log progress on long windows."""
    base = config_value(cfg, key)
    if h <= 0 or base - h < 0:
        raise ConfigError(f"h = {h}: expected 0 < h <= {key} = {base}")
    mem = ensemble.members(cfg, seeds=seeds, grid={key: [base - h, base + h]}, seed0=seed0)
    ens = ensemble.Ensemble(cfg, mem, sharded=sharded, log=log)
    ens.run(revolutions=window[1], progress=progress, callback=callback)
    y = time_mean(ens.series, measure, *window)
    lo, hi = y[:seeds], y[seeds:]
    der, se, per = crn_estimate(lo, hi, h)
    return dict(value=float(np.r_[lo, hi].mean()), derivative=float(der), stderr=float(se),
                per_seed=per, lo=lo, hi=hi, theta=base, h=h, wall_s=ens.wall_s,
                seeds=[lab["initial.seed"] for _, lab in mem[:seeds]], series=ens.series_arrays())


@x64
def brute_force_slope(cfg, key: str, values, seeds: int = 8, measure: str = "S_r", window=(0.5, 1.0),
                      seed0: int = 1000, sharded: bool = True, log=print, progress=False, callback=None):
    """Least-squares slope of the ensemble mean against ``values`` with **independent seeds**
    at every value (value k uses seeds seed0 + k*seeds ... seed0 + (k+1)*seeds - 1: no common
    random numbers, so the points are independent and the ordinary least-squares error of
    the slope, from the residual scatter of all members, is the right one).
    Returns dict(slope, stderr, means, sems, values, y (value x seed), seeds_per_value, series (members value-major)).
    ``progress`` and ``callback`` as for :func:`crn_derivative`."""
    mem = []
    for k, v in enumerate(values):
        mem += ensemble.members(cfg, seeds=seeds, grid={key: [v]}, seed0=seed0 + k * seeds)
    ens = ensemble.Ensemble(cfg, mem, sharded=sharded, log=log)
    ens.run(revolutions=window[1], progress=progress, callback=callback)
    y = time_mean(ens.series, measure, *window).reshape(len(values), seeds)
    x = np.repeat(np.asarray(values, float), seeds)
    A = np.c_[x, np.ones_like(x)]
    coef, res, *_ = np.linalg.lstsq(A, y.ravel(), rcond=None)
    resid = y.ravel() - A @ coef
    s2 = resid @ resid / max(len(x) - 2, 1)
    cov = s2 * np.linalg.inv(A.T @ A)
    return dict(slope=float(coef[0]), stderr=float(math.sqrt(cov[0, 0])), means=y.mean(1), values=list(values), y=y,
                sems=y.std(1, ddof=1) / math.sqrt(seeds), wall_s=ens.wall_s, series=ens.series_arrays(),
                seeds_per_value=[sorted({lab["initial.seed"] for c, lab in mem[k * seeds:(k + 1) * seeds]})
                                 for k in range(len(values))])


@x64
def window_pathwise(sim, states, observable, window: int, theta: dict, params=None):
    """Mean and standard error of pathwise derivatives over short windows started from
    each of ``states`` (e.g. snapshots of several seeds at several times).

    The standard error treats the windows as independent: that holds for windows started
    from different seeds, or from times of one trajectory further apart than its
    decorrelation time; for windows close together on one trajectory it is a **lower
    bound**.  The pathwise derivative is also biased by the trajectory's events (damping
    switching on at contact onset, the history reset at |u| = u_reset), which it does not
    differentiate (docs/accuracy.md)."""
    states = list(states)
    # one compiled value-and-gradient for every window (it was compiled once per window)
    vg = jax.jit(jax.value_and_grad(_objective(sim, states[0], observable, window, params, 0)))
    th = _theta(theta, sim.scene.jdtype)
    gs = []
    for st in states:
        _, g = vg(th, st)
        gs.append([float(g[k]) for k in theta])
    gs = np.asarray(gs)
    n = len(gs)
    return ({k: float(gs[:, i].mean()) for i, k in enumerate(theta)},
            {k: float(gs[:, i].std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan for i, k in enumerate(theta)})


def config_value(cfg, key):
    """The float value of ``key`` (e.g. "params.mu.bb") in a loaded config; a pair table must
    name one pair when its entries differ."""
    cur = cfg
    for p in key.split("."):
        if p not in cur:
            raise ConfigError(f"unknown key '{key}'")
        cur = cur[p]
    if isinstance(cur, dict):
        vals = set(cur.values())
        if len(vals) != 1:
            raise ConfigError(f"'{key}' = {cur} differs between pairs: name one pair, e.g. {key}.bb")
        cur = vals.pop()
    return float(cur)


@x64
def descend(value_and_grad, theta0: dict, optimizer=None, steps: int = 50, tol: float = 0.0, callback=None):
    """Minimise a loss by gradient descent with optax.  ``value_and_grad(theta) -> (loss, grads)``
    with dict pytrees; returns (theta, history of losses).  (The study's calibration against
    measured targets is :func:`jaxgran.calibration.calibrate`; this is the plain optimiser loop
    that the pathwise-gradient fits of experiments/calibrate.py use.)"""
    import optax
    opt = optimizer or optax.adam(0.05)
    theta = {k: jnp.asarray(v, jnp.float64) for k, v in theta0.items()}
    state = opt.init(theta)
    hist = []
    for it in range(steps):
        loss, g = value_and_grad(theta)
        hist.append(float(loss))
        if callback:
            callback(it, theta, float(loss))
        if float(loss) <= tol:
            break
        upd, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, upd)
    return {k: float(v) for k, v in theta.items()}, hist
