"""Which wall reading reproduces the paper?  Judged by every claim, on the twins (docs/model.md).

    python experiments/wall_readings.py run [--shard 0/2] [--revolutions 60] [--seeds 2] [--out runs/wall_readings]
    python experiments/wall_readings.py collect [--out runs/wall_readings] [--data docs/wall_readings]
    python experiments/wall_readings.py report [--data docs/wall_readings] [--page docs/model.md]

``run`` runs (or resumes, or skips) every job: the Table I twins of E, M, H, U and Q, each
under every wall reading of :data:`READINGS`, for ``--seeds`` seeds; ``--shard i/n`` takes
every n-th job (two shards for two cores).  Each job is an ordinary resumable run in
``OUT/<reading>/<RUN>/s<seed>/``.  ``collect`` keeps the compact results (series and the
wall slip of each snapshot) under ``--data``; ``report`` regenerates the table and the
figure in ``docs/model.md`` from ``--data`` alone.

A reading is a wall kind ("smooth": the rough curved wall of the contact law, no
lining; "spheres": the same wall lined with fixed spheres of the small diameter),
a wall restoring spring ("pairs": the wall's k_s follows the pairs' k_s; "own": the
wall keeps its own k_s = 500 where the pairs have none) and a reading of the
particle-wall coefficients ("own": each species' own pair values, "big": the
big-big values).  The spring reading only tells apart the runs without the
restoring spring (M): where the pairs have k_s = 500 the two readings are one run,
so the study runs it once.  Behind a lining of fixed spheres a particle cannot
reach the curved wall and bump contacts carry no history, so the wall's spring
does not act there (tests/test_walls_named.py checks that no particle reaches it); "spheres" has one spring reading.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

RUNS = ("E", "M", "H", "U", "Q")
# run -> the paper's claim the run decides (outcomes of Table I, docs/reproduction.md)
CLAIMS = {
    "E": "radial T, then bands",
    "M": "radial I, with bands",
    "H": "radial P, no bands",
    "U": "presegregated bands mix",
    "Q": "no radial segregation, bands",
}
# reading -> (wall kind, wall spring, coefficients)
READINGS = {
    "smooth": ("smooth", "pairs", "own"),
    "smooth_ks500": ("smooth", "own", "own"),
    "spheres": ("spheres", "pairs", "own"),
    "smooth_big": ("smooth", "own", "big"),
}
SLIP_BAND = 1.8
# the fixed-sphere wall was the default of the landed Table I study (docs/reproduction_spheres/:
# E x3, M x2, H x2, U x2, Q x2 at 100-200 revolutions): this study runs its seed 0 (for the wall
# slip, which needs snapshots) and takes the other seeds' first 60 revolutions from there
SPHERES_SEEDS = 1
SPHERES_STUDY = Path(__file__).resolve().parent.parent / "docs" / "reproduction_spheres"   # the near-wall layer for the slip: centres within one big diameter of the wall


def no_spring(run_id, experiments="experiments"):
    import tomllib
    cfg = tomllib.loads((Path(experiments) / f"{run_id}_small.toml").read_text())
    return float(cfg.get("params", {}).get("k_s", 500.0)) == 0.0


def reading_sets(reading, run_id, experiments="experiments"):
    """The ``--set`` entries of one reading for one twin (None: the reading is another's run)."""
    kind, spring, coeffs = READINGS[reading]
    sets = [f'wall.coefficients="{coeffs}"']
    if kind == "smooth":
        sets.append("wall.bumps=0")
    if spring == "own" and no_spring(run_id, experiments):
        # the wall keeps a restoring spring the pairs lack: the history sub-model must be on
        # (the pairs' k_s = 0 makes it exert nothing between particles)
        sets += ['scene.history="spring"', "wall.k_s.s=500", "wall.k_s.b=500"]
    elif spring == "own" and coeffs == "own":
        return None   # the pairs have k_s = 500 already: the same run as "smooth"
    return sets


def jobs(seeds=2, experiments="experiments"):
    out = []
    for seed in range(seeds):
        for run_id in RUNS:
            for reading in READINGS:
                sets = reading_sets(reading, run_id, experiments)
                if reading == "spheres" and seed >= SPHERES_SEEDS:
                    continue   # its other seeds: the landed Table I study on that wall (load())
                if sets is not None:
                    out.append((run_id, reading, seed, sets))
    # the fixed-sphere reading last: the landed Table I study already ran it (docs/reproduction.md)
    return sorted(out, key=lambda j: j[1] == "spheres")


def cmd_run(a):
    from jaxgran import reproduce
    todo = jobs(a.seeds, a.experiments)
    i, n = (int(x) for x in a.shard.split("/"))
    mine = todo[i::n]
    for k, (run_id, reading, seed, sets) in enumerate(mine):
        print(f"wall_readings: shard {a.shard} job {k + 1}/{len(mine)}: {run_id} {reading} seed {seed}", flush=True)
        reproduce.run_job(run_id, seed, Path(a.out) / reading, cap=a.revolutions, progress=False,
                          experiments=a.experiments, sets=sets)


def wall_slip(position, velocity, R, omega, band=SLIP_BAND):
    """1 - <angular velocity about the axis> / Omega of the particles whose centre lies within
    ``band`` of the curved wall (0: the layer turns with the drum, 1: it stands still)."""
    x, v = np.asarray(position, float), np.asarray(velocity, float)
    rho2 = x[:, 0] ** 2 + x[:, 1] ** 2
    near = np.sqrt(rho2) > R - band
    if not np.any(near):
        return math.nan
    w = (x[near, 0] * v[near, 1] - x[near, 1] * v[near, 0]) / rho2[near]
    return 1.0 - float(np.mean(w)) / omega


def cmd_collect(a):
    import tomllib
    from jaxgran import io
    data = Path(a.data)
    data.mkdir(parents=True, exist_ok=True)
    index_path = data / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    for h5 in sorted(Path(a.out).glob("*/*/s*/run.h5")):
        reading, run_id, seed = h5.parent.parent.parent.name, h5.parent.parent.name, int(h5.parent.name[1:])
        try:
            r = io.read_run(h5, checkpoint=False)
        except Exception as e:   # being written now, or damaged: keep the last collected copy
            print(f"wall_readings: skipped {h5}: {e}")
            continue
        cfg = tomllib.loads(r["attrs"]["config"])
        R, om = cfg["scene"]["D"] / 2, cfg["scene"]["omega"]
        s, sn = r["series"], r["snapshots"]
        slip = [wall_slip(p, v, R, om) for p, v in zip(sn.get("position", []), sn.get("velocity", []))]
        keep = ("revolutions", "S_a", "S_a_mixed", "S_r", "S_r_mixed", "bands", "repose_deg", "surface_speed")
        arrays = {f"series_{k}": np.asarray(s[k], np.float32) for k in keep if k in s}
        arrays["series_revolutions"] = np.asarray(s["revolutions"], np.float64)
        arrays["slip_revolutions"] = np.asarray(sn.get("revolutions", []), np.float64)
        arrays["slip"] = np.asarray(slip, np.float64)
        key = f"{run_id}_{reading}_s{seed}"
        np.savez_compressed(data / f"{key}.npz", **arrays)
        index[key] = dict(run=run_id, reading=reading, seed=seed, config=cfg, n=int(r["attrs"]["n_particles"]),
                          wall_s=float(r["attrs"].get("wall_s", 0.0)),
                          revolutions=float(np.asarray(s["revolutions"])[-1]))
        print(f"wall_readings: collected {key} ({index[key]['revolutions']:.1f} revolutions)")
    index.update(import_spheres_study(data, a.revolutions))
    index_path.write_text(json.dumps(index, indent=1, sort_keys=True))


def import_spheres_study(data, revolutions, study=SPHERES_STUDY):
    """The fixed-sphere reading's other seeds from the landed Table I study (its compact
    results), cut at ``revolutions``; no snapshots were kept there, so no wall slip."""
    study = Path(study)
    if not (study / "index.json").exists():
        return {}
    index = json.loads((study / "index.json").read_text())
    out = {}
    for key, meta in index.items():
        if meta["run"] not in RUNS or meta["seed"] < SPHERES_SEEDS:
            continue
        z = np.load(study / f"{key}.npz")
        rev = np.asarray(z["series_revolutions"], np.float64)
        keep = rev <= revolutions + 1e-9
        arrays = {f"series_{k}": np.asarray(z[f"series_{k}"])[keep].astype(np.float32)
                  for k in ("S_a", "S_a_mixed", "S_r", "S_r_mixed", "bands", "repose_deg", "surface_speed")}
        arrays["series_revolutions"] = rev[keep]
        arrays["slip_revolutions"] = np.zeros(0)
        arrays["slip"] = np.zeros(0)
        new = f"{meta['run']}_spheres_s{meta['seed']}"
        np.savez_compressed(Path(data) / f"{new}.npz", **arrays)
        out[new] = dict(run=meta["run"], reading="spheres", seed=meta["seed"], config=meta["config"], n=meta["n"],
                        wall_s=meta["wall_s"] * float(rev[keep][-1] / rev[-1]), revolutions=float(rev[keep][-1]),
                        source=f"{study.name}/{key}.npz (first {revolutions:g} revolutions)")
        print(f"wall_readings: imported {new} from {out[new]['source']}")
    return out


def load(data):
    """The compact jobs under ``data``: dicts with meta, series, slip_revolutions and slip."""
    from jaxgran.report import load as load_compact
    return load_compact(data)


def claim_met(run_id, o):
    """Does one job's outcome show its run's claim (:data:`CLAIMS`)?"""
    banded = o["bands"] != "none"
    if run_id == "E":
        return o["radial"] == "T" and banded
    if run_id == "M":
        return o["radial"] == "I" and banded
    if run_id == "H":
        return o["radial"] == "P" and not banded
    if run_id == "U":
        # the paper's U mixes over 2,440 revolutions: at 60 twin revolutions its bands mixing
        # (S_a falling by more than BAND_EXCESS) is not yet the claim, so it is undecided, not met
        if not banded:
            return True
        from jaxgran.outcomes import BAND_EXCESS
        return None if o["S_a_start"] - o["S_a_end"] > BAND_EXCESS else False
    if run_id == "Q":
        return o["radial"] == "none" and banded
    raise KeyError(run_id)


def row(job):
    """The table's numbers for one job (late means over the second half of the run)."""
    from jaxgran import outcomes as O
    meta, s = job["meta"], job["series"]
    rev = np.asarray(s["revolutions"], float)
    late = rev >= rev[-1] / 2
    pre = meta["config"]["initial"]["arrangement"] == "presegregated"
    band = O.band_outcome(s, presegregated=pre)
    rad = O.radial_class(s)
    o = dict(**rad, **band, bands=O.band_label(band))
    sa = np.asarray(s["S_a"], float)
    o["S_a_start"] = float(np.mean(sa[rev <= rev[0] + O.SMOOTH_REV]))
    slate = job["slip_revolutions"] >= rev[-1] / 2
    return dict(run=meta["run"], reading=meta["reading"], seed=meta["seed"], revolutions=float(rev[-1]),
                repose=float(np.nanmean(np.asarray(s["repose_deg"], float)[late])),
                slip=float(np.nanmean(job["slip"][slate])) if np.any(slate) else math.nan,
                speed=float(np.nanmean(np.asarray(s["surface_speed"], float)[late])),
                radial=o["radial"], S_r_peak=o["peak"], S_r_end=o["end"], onset=o["onset"], bands=o["bands"],
                S_a_start=o["S_a_start"], S_a_end=o["S_a_end"], S_a_mixed=o["S_a_mixed"],
                claim=claim_met(meta["run"], o))


def table(data):
    jobs_ = load(data)
    rows = sorted((row(j) for j in jobs_.values()),
                  key=lambda r: (RUNS.index(r["run"]), list(READINGS).index(r["reading"]), r["seed"]))
    return rows


def scores(rows):
    """reading -> (claims met, jobs judged); a reading that shares its run with another ("smooth"
    stands for "smooth_ks500" where the pairs have the spring) is credited with that run."""
    out = {}
    for reading in READINGS:
        mine = []
        for r in rows:
            if r["reading"] == reading:
                mine.append(r)
            elif reading == "smooth_ks500" and r["reading"] == "smooth" and r["run"] != "M":
                mine.append(r)
        decided = [r for r in mine if r["claim"] is not None]
        out[reading] = (sum(bool(r["claim"]) for r in decided), len(decided))
    return out


def _f(x, fmt):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt % x


def _claim_word(r):
    if r["claim"] is None:
        return f"undecided (S_a {r['S_a_start']:.2f} → {r['S_a_end']:.2f}: mixing)"
    return "yes" if r["claim"] else "no"


def markdown(rows):
    sc = scores(rows)
    lines = ["| run (claim) | reading | seed | rev | repose (°) | wall slip | surface speed | radial (peak, end) | "
             "band onset (rev) | bands | S_a end / shuffled | claim |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['run']} ({CLAIMS[r['run']]}) | {r['reading']} | {r['seed']} | {r['revolutions']:.0f} | "
                     f"{_f(r['repose'], '%.1f')} | {_f(r['slip'], '%.2f')} | {_f(r['speed'], '%.2f')} | "
                     f"{r['radial']} ({_f(r['S_r_peak'], '%+.3f')}, {_f(r['S_r_end'], '%+.3f')}) | "
                     f"{_f(r['onset'], '%.0f')} | {r['bands']} | {r['S_a_end']:.2f} / {r['S_a_mixed']:.2f} | "
                     f"{_claim_word(r)} |")
    lines += ["", "| reading (wall kind, wall spring, coefficients) | claims met (of the decided jobs) |", "|---|---|"]
    for reading, (k, n) in sc.items():
        kind, spring, coeffs = READINGS[reading]
        lines.append(f"| {reading} ({kind}, {spring}, {coeffs}) | {k} of {n} |")
    return "\n".join(lines) + "\n"


def best(rows):
    """The reading that meets the most claims (ties: the order of :data:`READINGS`)."""
    sc = scores(rows)
    return max(READINGS, key=lambda r: (sc[r][0] / max(sc[r][1], 1), -list(READINGS).index(r)))


def verdict(rows):
    """The decision, in words generated from the table (docs/model.md)."""
    sc = scores(rows)
    win = best(rows)
    kind, spring, coeffs = READINGS[win]

    def runs_of(reading, ok):
        mine = [r for r in rows if r["reading"] == reading or
                (reading == "smooth_ks500" and r["reading"] == "smooth" and r["run"] != "M")]
        return sorted({f"{r['run']} s{r['seed']}" for r in mine if r["claim"] is ok})

    lines = [f"**Chosen: `{win}`** ({kind} wall, wall spring {spring!r}, {coeffs!r} coefficients): "
             f"{sc[win][0]} of {sc[win][1]} jobs meet their run's claim."]
    missed = runs_of(win, False)
    if missed:
        lines.append(f"It misses {', '.join(missed)}.")
    for reading in READINGS:
        if reading == win:
            continue
        k, n = sc[reading]
        miss = runs_of(reading, False)
        lines.append(f"Rejected `{reading}`: {k} of {n}" + (f" (misses {', '.join(miss)})" if miss else "") + ".")
    ms = [r for r in rows if r["run"] == "M"]
    for reading in READINGS:
        mine = [r for r in ms if r["reading"] == reading]
        if mine:
            speed = ", ".join("%.2f" % r["speed"] for r in mine)
            s_r = ", ".join("%+.3f" % r["S_r_end"] for r in mine)
            bands = ", ".join(r["bands"] for r in mine)
            lines.append(f"M under `{reading}`: surface speed {speed}, S_r at the end {s_r}, bands {bands}.")
    return " ".join(lines[:1 + bool(missed)]) + "\n\n" + "\n".join(f"* {x}" for x in lines[1 + bool(missed):]) + "\n"


def _splice(text, tag, body):
    head = text.index(f"<!-- {tag}")
    head = text.index("\n", head) + 1
    tail = text.index(f"<!-- /{tag} -->")
    return text[:head] + body + text[tail:]


def figure(data, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from jaxgran import outcomes as O
    jobs_ = load(data)
    fig, ax = plt.subplots(2, len(RUNS), figsize=(3.2 * len(RUNS), 5.6), sharex=True, squeeze=False)
    colours = dict(zip(READINGS, ("C0", "C2", "C3", "C1")))
    for j in jobs_.values():
        m, s = j["meta"], j["series"]
        c = RUNS.index(m["run"])
        rev = np.asarray(s["revolutions"], float)
        ls = "-" if m["seed"] == 0 else "--"
        ax[0, c].plot(rev, O.smooth(rev, np.asarray(s["S_a"], float) - np.asarray(s["S_a_mixed"], float)),
                      ls, color=colours[m["reading"]], lw=1)
        ax[1, c].plot(rev, O.smooth(rev, np.asarray(s["S_r"], float)), ls, color=colours[m["reading"]], lw=1)
    for c, run_id in enumerate(RUNS):
        ax[0, c].set_title(f"{run_id}: {CLAIMS[run_id]}", fontsize=9)
        ax[0, c].axhline(O.BAND_EXCESS, color="k", lw=0.5, ls=":")
        ax[1, c].axhline(0, color="k", lw=0.5)
        ax[1, c].set_xlabel("revolutions")
    ax[0, 0].set_ylabel("S_a − shuffled (2-rev mean)")
    ax[1, 0].set_ylabel("S_r (2-rev mean)")
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=colours[r], label=r) for r in READINGS]
    handles += [Line2D([], [], color="k", ls="-", label="seed 0"), Line2D([], [], color="k", ls="--", label="seed 1")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_report(a):
    rows = table(a.data)
    page = Path(a.page)
    text = _splice(page.read_text(), "wall-table", markdown(rows))
    page.write_text(_splice(text, "wall-verdict", verdict(rows)))
    figure(a.data, Path(a.figure))
    (Path(a.data) / "table.json").write_text(json.dumps(dict(rows=rows, scores=scores(rows), best=best(rows)),
                                                       indent=1))
    print(markdown(rows))
    print(verdict(rows))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--shard", default="0/1")
    r.add_argument("--revolutions", type=float, default=60.0)
    r.add_argument("--seeds", type=int, default=2)
    r.add_argument("--out", default="runs/wall_readings")
    r.add_argument("--experiments", default="experiments")
    r.set_defaults(fn=cmd_run)
    c = sub.add_parser("collect")
    c.add_argument("--out", default="runs/wall_readings")
    c.add_argument("--revolutions", type=float, default=60.0, help="where imported series are cut")
    c.add_argument("--data", default="docs/wall_readings")
    c.set_defaults(fn=cmd_collect)
    g = sub.add_parser("report")
    g.add_argument("--data", default="docs/wall_readings")
    g.add_argument("--page", default="docs/model.md")
    g.add_argument("--figure", default="docs/wall_readings.png")
    g.set_defaults(fn=cmd_report)
    a = p.parse_args(argv)
    a.fn(a)


if __name__ == "__main__":
    sys.exit(main())
