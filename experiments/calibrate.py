"""Calibration with optax: fit model parameters to measured targets.

    python experiments/calibrate.py [--out runs/calibrate] [--repose]

1. gamma_n to a target restitution coefficient (e = 0.5 for two small spheres): the loss
   is differentiated straight through the collision (pathwise gradient; a single contact
   is not chaotic); Adam converges from the default gamma_n = 5 (e = 0.71).  The fitted value is checked
   against the analytic inverse of e = exp(-pi beta / omega).
2. ``--repose``: mu (all pairs) to a target dynamic angle of repose in a small drum.  The
   angle is a long-time average of a chaotic flow, so the gradient comes from the
   common-random-numbers ensemble estimator (jaxgran.sensitivity.crn_derivative); the
   same loop takes any measure, e.g. the mean S_r for a segregation target.

Writes loss curves (PNG) and the fitted values (JSON) to --out.
"""
import argparse
import json
import math
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp
import optax

import jaxgran as jg
from jaxgran import scenes, sensitivity as S


def restitution_fn(dt=0.0005):
    """e(gamma_n) of a head-on small-small collision, differentiable in gamma_n."""
    sc = scenes.box_scene(half=6.0, dt=dt, dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    x = 0.5 * (d + 0.1)
    st = sim.init_state([[-x, 0, 0], [x, 0, 0]], [[0.5, 0, 0], [-0.5, 0, 0]], diameter=[d, d], species=[0, 0])
    n = int(round((0.1 + 3 * 0.1) / dt))
    base = sc.params.astype(jnp.float64)

    def e(theta):
        p = base.replace(gamma_n=jnp.full((2, 2), theta["gamma_n"]))
        s, _ = sim.rollout(p, st, n, checkpoint=True)
        return s.velocity[1, 0] - s.velocity[0, 0]      # v0 = 1
    return e


def fit_restitution(target=0.5, out=Path("."), steps=150):
    e = restitution_fn()

    def loss(theta):
        return (e(theta) - target) ** 2
    vg = jax.jit(jax.value_and_grad(loss))
    theta, hist = S.descend(vg, {"gamma_n": 5.0}, optax.adam(0.5), steps=steps, tol=1e-12)
    # analytic inverse: e = exp(-pi b / sqrt(w0^2 - b^2)), b = gamma/(2 m_eff), m_eff = 1/2
    lnE = -math.log(target)
    w0 = math.sqrt(1000.0 / 0.5)
    beta = lnE * w0 / math.sqrt(math.pi ** 2 + lnE ** 2)
    exact = 2 * 0.5 * beta
    res = dict(target_e=target, fitted_gamma_n=theta["gamma_n"], analytic_gamma_n=exact,
               final_e=float(e({"gamma_n": jnp.asarray(theta["gamma_n"])})), iterations=len(hist), loss=hist)
    plot(hist, out / "calibrate_restitution.png", f"gamma_n -> e = {target}: fitted {theta['gamma_n']:.3f} "
         f"(analytic {exact:.3f})")
    return res


def fit_repose(target_deg=30.0, out=Path("."), steps=6, seeds=6):
    from jaxgran import config as C
    base = ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=100", "scene.omega=0.5",
            "run.measure_every=0.02", "run.settle_stages=1", "params.gamma_s=10.0"]
    win = (0.3, 0.8)

    def vg(theta):
        mu = float(np.clip(theta["mu"], 0.12, 1.0))
        cfg = C.load(None, base + [f"params.mu={mu}"])
        d = S.crn_derivative(cfg, "params.mu", h=0.1, seeds=seeds, measure="repose_deg", window=win,
                             log=lambda *a: None)
        angle = d["value"]
        loss = (angle - target_deg) ** 2
        return jnp.asarray(loss), {"mu": jnp.asarray(2 * (angle - target_deg) * d["derivative"])}

    theta, hist = S.descend(vg, {"mu": 0.3}, optax.sgd(2e-4), steps=steps,
                              callback=lambda i, th, l: print(f"  repose iteration {i}: mu = {float(th['mu']):.3f}, "
                                                              f"loss = {l:.2f}", flush=True))
    plot(hist, out / "calibrate_repose.png", f"mu -> repose {target_deg} deg: mu = {theta['mu']:.3f}")
    return dict(target_deg=target_deg, fitted_mu=theta["mu"], loss=hist)


def plot(hist, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogy(np.arange(len(hist)), np.maximum(hist, 1e-16), marker=".")
    ax.set_xlabel("optax iteration")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/calibrate")
    ap.add_argument("--repose", action="store_true", help="also fit mu to an angle of repose (minutes)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"restitution": fit_restitution(out=out)}
    r = res["restitution"]
    print(f"gamma_n fitted {r['fitted_gamma_n']:.4f} (analytic {r['analytic_gamma_n']:.4f}), e = {r['final_e']:.5f} "
          f"after {r['iterations']} iterations")
    if a.repose:
        res["repose"] = fit_repose(out=out)
    (out / "calibrate.json").write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
