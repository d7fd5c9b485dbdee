"""Which reading of the particle-wall coefficients lets the drum tumble?  (docs/model.md)

    python experiments/wall_readings.py [--revolutions 30] [--D 15] [--L 10] [--out runs/wall_readings]

Runs a short axially periodic slab of the paper's mixture (fill 0.3) for every
reading of the particle-wall coefficients (``wall.coefficients``) with and without the
restoring spring (k_s = 500 and 0), and prints one row per case: dynamic repose angle,
wall slip (1 - angular velocity of the particles within one small diameter of the wall
/ Omega), flowing-layer speed, all averaged over the second half of the run, and S_r at
the end.  Writes the table as JSON next to the runs (``--json`` to put it elsewhere).
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np

import jaxgran
from jaxgran import config


def wall_slip(state, R, omega, band=1.122):
    """1 - <angular velocity about the axis>/Omega of the particles within ``band`` of the wall."""
    x = np.asarray(state.position, float)
    v = np.asarray(state.velocity, float)
    rho2 = x[:, 0] ** 2 + x[:, 1] ** 2
    near = np.sqrt(rho2) > R - band
    w = (x[near, 0] * v[near, 1] - x[near, 1] * v[near, 0]) / rho2[near]
    return 1.0 - float(np.mean(w)) / omega


def case(reading, k_s, args):
    bumps = 0.0
    if reading.startswith("bumps"):   # e.g. bumps1.0+own: a lattice of fixed spheres of diameter 1.0
        spec, reading = reading.split("+")
        bumps = float(spec[5:])
    sets = [f"wall.bumps={bumps}", f"scene.D={args.D}", f"scene.L={args.L}", 'scene.ends="periodic"', f"params.k_s={k_s}", "scene.tangential=" + ("'none'" if k_s == 0 else "'paper'"),
            f'wall.coefficients="{reading}"', f"run.revolutions={args.revolutions}", "run.measure_every=0.25",
            "run.snapshot_every=10", "run.checkpoint_every=10", "initial.fill=0.3", f"initial.seed={args.seed}",
            f'run.name="wall-{reading}-ks{k_s:g}"']
    cfg = config.load(None, sets, small_default=False)
    out = Path(args.out) / f"{reading}-b{bumps:g}-ks{k_s:g}"
    t0 = time.perf_counter()
    run = jaxgran.Run.create(cfg, out, force=True, log=lambda *a: None)
    R, om = cfg["scene"]["D"] / 2, cfg["scene"]["omega"]
    slips = []

    def cb(r, m):
        if r.revolutions >= args.revolutions / 2:
            slips.append(wall_slip(r.state, R, om))

    run.execute(progress=False, callback=cb)
    s = run.series
    rev = np.asarray(s["revolutions"])
    late = rev >= args.revolutions / 2
    row = dict(reading=reading, bumps=bumps, k_s=k_s, N=int(run.state.n), revolutions=float(rev[-1]),
               repose_deg=float(np.mean(np.asarray(s["repose_deg"])[late])),
               wall_slip=float(np.mean(slips)),
               surface_speed=float(np.mean(np.asarray(s["surface_speed"])[late])),
               S_r_end=float(np.mean(np.asarray(s["S_r"])[-4:])),
               S_r_late_mean=float(np.mean(np.asarray(s["S_r"])[late])),
               wall_s=round(time.perf_counter() - t0, 1))
    print(json.dumps(row), flush=True)
    return row


def write_markdown(table: Path, page: Path):
    rows = json.loads(table.read_text())["rows"]
    lines = ["| wall.coefficients | bumps | k_s | repose (°) | wall slip | surface speed | S_r at 30 rev | "
             "S_r, mean of rev 15-30 | wall-clock (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| %s | %s | %g | %.1f | %.2f | %.2f | %+.3f | %+.3f | %.0f |" % (
            r["reading"], ("%.3f" % r["bumps"]) if r["bumps"] else "none", r["k_s"], r["repose_deg"],
            r["wall_slip"], r["surface_speed"], r["S_r_end"], r["S_r_late_mean"], r["wall_s"]))
    text = page.read_text()
    head = text.index("<!-- wall-table")
    head = text.index("\n", head) + 1
    tail = text.index("<!-- /wall-table -->")
    page.write_text(text[:head] + "\n".join(lines) + "\n" + text[tail:])
    print(f"wrote the table into {page}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--revolutions", type=float, default=30.0, help="revolutions per case")
    ap.add_argument("--D", type=float, default=15.0, help="drum diameter (the twins' D)")
    ap.add_argument("--L", type=float, default=10.0, help="period of the slab")
    ap.add_argument("--seed", type=int, default=0, help="initial-state seed")
    ap.add_argument("--readings", default="own,big", help="comma-separated wall.coefficients readings; "
                    "bumpsD+READING adds a lattice of fixed spheres of diameter D")
    ap.add_argument("--k-s", default="0,500", help="comma-separated restoring-spring constants")
    ap.add_argument("--out", default="runs/wall_readings", help="folder for the runs")
    ap.add_argument("--json", default=None, help="where to write the table (default: OUT/table.json)")
    ap.add_argument("--markdown", default=None,
                    help="rewrite the table between the wall-table markers of this page from --json, and stop")
    a = ap.parse_args(argv)
    if a.markdown:
        return write_markdown(Path(a.json or Path(a.out) / "table.json"), Path(a.markdown))
    rows = [case(r, float(k), a) for r in a.readings.split(",") for k in a.k_s.split(",")]
    path = Path(a.json) if a.json else Path(a.out) / "table.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dict(command="python experiments/wall_readings.py", args=vars(a), rows=rows),
                               indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
