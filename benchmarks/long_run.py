"""Long-run stability check (not in CI): >= 10^6 float32 steps of the paper-mixture drum.

    python benchmarks/long_run.py [--out runs/long] [--revolutions 160]

Runs the default small scene (714 particles, D = 16, L = 12, periodic, full model,
float32) through `jaxgran run` machinery with checkpoints, then checks: no NaN (the
driver would have stopped), no particle lost (all inside the drum), and the kinetic
energy statistically steady (means of the two halves after the first 10 revolutions agree
within three standard errors of block means).  Prints a JSON summary."""
import argparse
import json
import time

import numpy as np

from jaxgran import config as C, io
from jaxgran.runner import Run


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/long")
    ap.add_argument("--revolutions", type=float, default=160.0)
    ap.add_argument("--set", action="append", default=[], help="config overrides, e.g. scene.D=10.0")
    a = ap.parse_args()
    cfg = C.load(None, a.set + [f"run.revolutions={a.revolutions}", "run.snapshot_every=10.0",
                        "run.checkpoint_every=5.0", "run.measure_every=0.1", "run.name='long'"])
    t0 = time.perf_counter()
    try:
        run = Run.open(a.out)
        print("resuming", a.out)
    except FileNotFoundError:
        run = Run.create(cfg, a.out, force=True)
    run.execute(progress=False)
    data = io.read_run(a.out)
    st = data["checkpoint"]
    pos = np.asarray(st.position, np.float64)
    R = cfg["scene"]["D"] / 2
    s = data["series"]
    rev, ke = s["revolutions"], s["kinetic"]
    sel = rev >= 10
    k = ke[sel]
    half = len(k) // 2
    blocks = lambda x: x[: len(x) // 10 * 10].reshape(10, -1).mean(1)
    b1, b2 = blocks(k[:half]), blocks(k[half:])
    se = np.hypot(b1.std(ddof=1) / np.sqrt(10), b2.std(ddof=1) / np.sqrt(10))
    out = dict(steps=int(st.step), revolutions=float(rev[-1]), particles=int(pos.shape[0]),
               dtype=cfg["scene"]["dtype"], all_finite=bool(np.isfinite(pos).all()),
               max_radius=float(np.hypot(pos[:, 0], pos[:, 1]).max()), drum_radius=R,
               ke_first_half=float(k[:half].mean()), ke_second_half=float(k[half:].mean()),
               ke_diff_over_se=float(abs(b1.mean() - b2.mean()) / se), S_r_last10=float(s["S_r"][rev > rev[-1] - 10].mean()),
               wall_s=round(time.perf_counter() - t0, 1))
    out["steady"] = out["ke_diff_over_se"] < 3
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
