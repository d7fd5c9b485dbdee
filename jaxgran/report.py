"""The reproduction study's results page, generated from compact results.

    jaxgran reproduce --report [--out runs/reproduce] [--data docs/reproduction] [--page docs/reproduction.md]

``collect`` reads each job's ``run.h5`` under ``out`` and keeps what the page needs in
``data/<RUN>_s<seed>.npz`` (series, axial and radial space-time arrays, the last
snapshot's positions; no other snapshots) plus ``data/index.json``; ``write_page``
builds ``docs/reproduction.md`` and its figures from ``data`` alone, so the page
regenerates without rerunning anything.  Outcomes follow :mod:`jaxgran.outcomes`.
"""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import io
from . import outcomes as O
from .config import upgrade_stored
from .plots import CMAP, render
from .table1 import REPEATS, table1

CLAIMS = {
    1: "Early radial segregation with a small-particle core, transient in some runs and permanent in others",
    2: "Without the restoring spring (M, N, O) radial segregation is inverted once bands form",
    3: "High fill (D, H, I, O) keeps radial segregation and forms no bands",
    4: "Bands form over tens to hundreds of revolutions and coarsen, the count falling roughly with log(time)",
    5: "From a presegregated start, equal friction for all pairs (U) mixes while unequal friction (T, V) keeps "
       "the bands; smaller size ratios (P: b = 1.5, Q: b = 1.3) give bands without radial segregation",
}


def collect(out, data) -> list:
    """Compact results of every job under ``out`` into ``data`` (keeps entries already there)."""
    out, data = Path(out), Path(data)
    data.mkdir(parents=True, exist_ok=True)
    index_path = data / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {}
    for h5 in sorted(out.glob("*/s*/run.h5")):
        run_id, seed = h5.parent.parent.name, int(h5.parent.name[1:])
        try:
            r = io.read_run(h5, checkpoint=False)
        except Exception as e:   # a run being written right now, or damaged: keep the last collected copy
            print(f"jaxgran report: skipped {h5}: {e}")
            continue
        s, st = r["series"], r["spacetime"]
        snaps = r["snapshots"]
        arrays = {f"series_{k}": np.asarray(s[k]) for k in s}
        arrays.update({f"spacetime_{k}": np.asarray(st[k], np.float16) for k in ("axial", "radial") if k in st})
        if "position" in snaps and len(snaps["position"]):
            arrays["final_position"] = np.asarray(snaps["position"][-1], np.float32)
            arrays["final_revolutions"] = np.asarray(snaps["revolutions"][-1])
        arrays["diameter"] = np.asarray(r["particles"]["diameter"], np.float32)
        arrays["species"] = np.asarray(r["particles"]["species"], np.int8)
        key = f"{run_id}_s{seed}"
        np.savez_compressed(data / f"{key}.npz", **arrays)
        cfg = tomllib.loads(r["attrs"]["config"])
        index[key] = dict(run=run_id, seed=seed, config=cfg, n=int(r["attrs"]["n_particles"]),
                          wall_s=float(r["attrs"].get("wall_s", 0.0)), complete=bool(r["attrs"].get("complete")),
                          revolutions=float(np.asarray(s["revolutions"])[-1]))
    index_path.write_text(json.dumps(index, indent=1, sort_keys=True))
    return sorted(index)


def load(data):
    data = Path(data)
    index = json.loads((data / "index.json").read_text())
    runs = {}
    for key, meta in index.items():
        z = np.load(data / f"{key}.npz")
        series = {k[7:]: z[k] for k in z.files if k.startswith("series_")}
        spacetime = {k[10:]: z[k].astype(np.float32) for k in z.files if k.startswith("spacetime_")}
        extra = {k: z[k] for k in z.files if not k.startswith(("series_", "spacetime_"))}
        runs[key] = dict(meta=meta, series=series, spacetime=spacetime, **extra)
    return runs


def outcome(run) -> dict:
    meta = run["meta"]
    pre = meta["config"]["initial"]["arrangement"] == "presegregated"
    rad = O.radial_class(run["series"])
    band = O.band_outcome(run["series"], presegregated=pre)
    return dict(**rad, **band, bands=O.band_label(band), presegregated=pre)


def _by_run(runs):
    out = {}
    for key, r in runs.items():
        out.setdefault(r["meta"]["run"], []).append(r)
    for v in out.values():
        v.sort(key=lambda r: r["meta"]["seed"])
    return out


def _fmt(x, nd=2):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _spread(vals, nd=2):
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    if not vals:
        return "–"
    if len(vals) == 1:
        return f"{vals[0]:.{nd}f}"
    return f"{np.mean(vals):.{nd}f} ± {np.std(vals, ddof=1):.{nd}f}"


def _axial_image(ax, r):
    """A run's axial space-time plot (big volume fraction against z and revolutions) on ``ax``."""
    st, rev = r["spacetime"].get("axial"), r["series"]["revolutions"]
    if st is None or not len(st):
        return None
    return ax.imshow(st.T, origin="lower", aspect="auto", cmap=CMAP, vmin=0, vmax=1,
                     extent=(rev[0], rev[-1], 0, r["meta"]["config"]["scene"]["L"]), interpolation="nearest")


def fig_spacetime(by, table, path):
    ids = [t["id"] for t in table if t["id"] in by]
    n = len(ids)
    if not n:
        return None
    cols = min(3, n)
    rows = int(math.ceil(n / cols))
    fig = Figure(figsize=(4.2 * cols, 2.2 * rows + 0.6), constrained_layout=True)
    axs = fig.subplots(rows, cols, squeeze=False)
    im = None
    for ax, rid in zip(axs.flat, ids):
        r = by[rid][0]
        im = _axial_image(ax, r) or im
        row = next(t for t in table if t["id"] == rid)
        ax.set_title(f"{rid} (seed {r['meta']['seed']}): paper {row['radial'] or 'none'}, {row['axial_bands']}",
                     fontsize=9)
        ax.set_xlabel("revolutions", fontsize=8)
        ax.set_ylabel("z", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[n:]:
        ax.set_visible(False)
    if im is not None:
        cb = fig.colorbar(im, ax=axs, shrink=0.6, location="right")
        cb.set_label("big volume fraction", fontsize=8)
    fig.savefig(path, dpi=110)
    return path


def fig_series(by, path):
    groups = [("E-like (mixed, spring): E F G J R", "EFGJR"), ("no spring: M N O", "MNO"),
              ("high fill: D H I O", "DHIO"), ("presegregated: T U V", "TUV"), ("size ratio, friction: P Q S", "PQS")]
    groups = [(t, [r for r in ids if r in by]) for t, ids in groups]
    groups = [g for g in groups if g[1]]
    if not groups:
        return None
    fig = Figure(figsize=(10, 2.3 * len(groups) + 0.4), constrained_layout=True)
    axs = fig.subplots(len(groups), 2, squeeze=False)
    for (title, ids), (a1, a2) in zip(groups, axs):
        for rid in ids:
            for r in by[rid]:
                s = r["series"]
                rev = s["revolutions"]
                lab = f"{rid} s{r['meta']['seed']}"
                l, = a1.plot(rev, O.smooth(rev, s["S_a"]), lw=1, label=lab)
                if "S_a_mixed" in s:
                    a1.plot(rev, O.smooth(rev, s["S_a_mixed"]), lw=0.6, ls=":", color=l.get_color())
                a2.plot(rev, O.smooth(rev, s["S_r"]), lw=1, color=l.get_color(), label=lab)
        a1.set_ylabel("S_a", fontsize=8)
        a2.set_ylabel("S_r", fontsize=8)
        a2.axhline(0, color="0.6", lw=0.6)
        a1.set_title(f"{title}: S_a (dotted: mixed level)", fontsize=9)
        a2.set_title(f"{title}: S_r", fontsize=9)
        a2.legend(fontsize=6, ncol=3, loc="best")
        for a in (a1, a2):
            a.tick_params(labelsize=7)
    for a in axs[-1]:
        a.set_xlabel("revolutions (2-revolution running mean)", fontsize=8)
    fig.savefig(path, dpi=110)
    return path


def fig_bands(by, path):
    fig = Figure(figsize=(6, 3.2), constrained_layout=True)
    ax = fig.subplots()
    any_ = False
    for rid, rs in sorted(by.items()):
        for r in rs:
            s = r["series"]
            rev = s["revolutions"]
            ok = rev > 0.5
            if np.nanmax(s["bands"][ok], initial=0) < 2:
                continue
            any_ = True
            ax.plot(rev[ok], O.smooth(rev[ok], s["bands"][ok], width=4.0), lw=1, label=f"{rid} s{r['meta']['seed']}")
    ax.set_xscale("log")
    ax.set_xlabel("revolutions (log scale)")
    ax.set_ylabel("band count (4-revolution mean)")
    if any_:
        ax.legend(fontsize=6, ncol=3)
    fig.savefig(path, dpi=110)
    return path


def fig_end_states(by, table, path):
    """The last snapshot of each run (first seed) from the side and as a mid slice along the
    axis, every drum to the same scale, its wall drawn (red big, blue small)."""
    ids = [t["id"] for t in table if t["id"] in by and "final_position" in by[t["id"]][0]]
    if not ids:
        return None
    Lmax = max(by[r][0]["meta"]["config"]["scene"]["L"] for r in ids)
    Rmax = max(by[r][0]["meta"]["config"]["scene"]["D"] / 2 for r in ids)
    side_w = 9.0
    row_h = side_w * (2 * Rmax + 1) / (Lmax + 2)
    fig = Figure(figsize=(side_w + row_h + 0.8, row_h * len(ids) + 0.8), constrained_layout=True)
    axs = fig.subplots(len(ids), 2, squeeze=False, gridspec_kw=dict(width_ratios=[side_w, row_h]))
    for (a1, a2), rid in zip(axs, ids):
        r = by[rid][0]
        sc = r["meta"]["config"]["scene"]
        pos, d, sp = r["final_position"], r["diameter"], r["species"].astype(np.int32)
        R, L = sc["D"] / 2, sc["L"]
        if sc.get("ends") == "periodic":
            pos = np.c_[pos[:, :2], np.mod(pos[:, 2], L)]
        render(a1, pos, d, sp, view="side")
        a1.plot([0, L, L, 0, 0], [-R, -R, R, R, -R], color="0.6", lw=0.7)
        a1.set_xlim(-1, Lmax + 1)
        a1.set_ylim(-Rmax - 0.5, Rmax + 0.5)
        a1.set_ylabel(f"{rid} ({float(r['final_revolutions']):.0f} rev)", fontsize=9)
        cut = np.abs(pos[:, 2] - 0.5 * L) < 1.5
        render(a2, pos, d, sp, mask=cut, view="axis", R=R)
        a2.set_xlim(-Rmax - 0.5, Rmax + 0.5)
        a2.set_ylim(-Rmax - 0.5, Rmax + 0.5)
    axs[0][0].set_title("from the side, every drum to the same scale (red big, blue small)", fontsize=9)
    axs[0][1].set_title("slice at L/2", fontsize=9)
    fig.savefig(path, dpi=110)
    return path


def mixing_contrast(by, runs=("T", "U"), width=5.0):
    """How fast two presegregated runs mix while both still hold their bands: S_a averaged over
    the last ``width`` revolutions that every seed of both runs reached, per seed, and the
    difference of the run means in units of its standard error (None where a run is missing).
    The paper's contrast (U mixes, T keeps its bands) shows first as a rate, long before a
    band count changes."""
    have = [r for r in runs if by.get(r)]
    if len(have) < 2:
        return None
    t_end = min(float(np.asarray(x["series"]["revolutions"])[-1]) for r in have for x in by[r])
    late = {}
    for r in have:
        vals = []
        for x in by[r]:
            rev, sa = np.asarray(x["series"]["revolutions"]), np.asarray(x["series"]["S_a"])
            vals.append(float(sa[(rev > t_end - width) & (rev <= t_end + 1e-9)].mean()))
        late[r] = vals
    a, b = (np.array(late[r]) for r in have)
    diff = float(a.mean() - b.mean())
    var = sum(v.var(ddof=1) / v.size for v in (a, b) if v.size > 1)
    sigma = diff / math.sqrt(var) if var > 0 and a.size > 1 and b.size > 1 else None
    return dict(runs=have, window=(t_end - width, t_end), S_a=late, diff=diff, sigma=sigma)


def verdicts(by, outs):
    """One (verdict, evidence) per claim from the outcomes (rules in the text)."""
    def o(rid):
        return outs.get(rid, [])

    v = {}
    mixed_spring = [r for r in "ABCEFGJKLR" if o(r)]
    peaks = [(r, x) for r in mixed_spring for x in o(r)]
    core = [x for _, x in peaks if x["radial"] in ("P", "T")]
    classes = sorted({x["radial"] for _, x in peaks})
    if peaks:
        ok = len(core) == len(peaks)
        ev = "; ".join(f"{r}: {x['radial']} (peak {x['peak']:.3f} at {x['peak_rev']:.0f} rev, end {x['end']:.3f})"
                       for r, x in peaks)
        v[1] = ("reproduced" if ok and len(classes) > 1 else "partly reproduced" if ok or core else "not reproduced",
                f"{len(core)} of {len(peaks)} mixed runs with the spring form a small-particle core; classes {classes}. {ev}")
    ns = [(r, x) for r in "MN" if o(r) for x in o(r)]
    hi = [(r, x) for r in "O" if o(r) for x in o(r)]
    if ns or hi:
        inv = [x for _, x in ns if x["radial"] == "I"]
        with_bands = [x for x in inv if x["onset"] is not None]
        # O (high fill, no spring) forms no bands in the paper and keeps its core (P): the claim says
        # the inversion follows the bands, so O is judged as "no bands, not inverted"
        o_ok = [x for _, x in hi if x["radial"] != "I" and x["bands"] == "none"]
        ev = "; ".join(f"{r}: {x['radial']} (end {x['end']:.3f}, bands {x['bands']})" for r, x in ns + hi)
        good = len(with_bands) + len(o_ok)
        n = len(ns) + len(hi)
        # the claim ties the inversion to band formation: inverted without bands is only part of it
        v[2] = ("reproduced" if good == n else "partly reproduced" if good or inv else "not reproduced",
                f"{len(inv)} of {len(ns)} mixed runs without the spring (M, N) end inverted, {len(with_bands)} of "
                f"them after bands formed; {len(o_ok)} of {len(hi)} high-fill runs without it (O) form no bands "
                f"and are not inverted, as the paper's O. {ev}")
    hf = [(r, x) for r in "DHIO" if o(r) for x in o(r)]
    if hf:
        good = [x for _, x in hf if x["radial"] == "P" and x["bands"] == "none"]
        ev = "; ".join(f"{r}: {x['radial']}, bands {x['bands']} (S_a {x['S_a_end']:.3f} vs mixed {x['S_a_mixed']:.3f})"
                       for r, x in hf)
        v[3] = ("reproduced" if len(good) == len(hf) else "partly reproduced" if good else "not reproduced",
                f"{len(good)} of {len(hf)} high-fill runs are permanent with no bands. {ev}")
    band_runs = [(r, x) for r in "ABCEFGJKLMNPQR" if o(r) for x in o(r)]
    if band_runs:
        formed = [(r, x) for r, x in band_runs if x["onset"] is not None]
        ev = "; ".join(f"{r}: onset {_fmt(x['onset'], 0)} rev, bands {x['bands']}" for r, x in band_runs)
        coarsen = [x for _, x in formed if x["bands_onset"] and x["bands_end"] and x["bands_end"] < x["bands_onset"]]
        verdict = ("not reproduced" if not formed else
                   "reproduced" if len(formed) == len(band_runs) and coarsen else "partly reproduced")
        v[4] = (verdict, f"bands formed in {len(formed)} of {len(band_runs)} runs, coarsened in {len(coarsen)}. {ev}")
    pre = {r: o(r) for r in "TUVPQ" if o(r)}
    if pre:
        parts, score, n = [], 0, 0
        for r, want in (("T", "kept"), ("V", "kept"), ("U", "mixed")):
            for x in pre.get(r, []):
                n += 1
                got = "mixed" if x["bands"] == "none" else "kept"
                score += got == want
                parts.append(f"{r}: bands {x['bands']} ({got}; paper: {want})")
        for r in "PQ":
            for x in pre.get(r, []):
                n += 1
                good = x["radial"] == "none" and x["bands"] != "none"
                score += good
                parts.append(f"{r}: radial {x['radial']}, bands {x['bands']} (paper: none, bands)")
        mix = mixing_contrast(by)
        if mix:
            r0, r1 = mix["runs"]
            faster = r1 if mix["diff"] > 0 else r0
            sig = f", {abs(mix['sigma']):.0f} standard errors" if mix["sigma"] is not None else ""
            parts.append(f"mixing rate: S_a over revolutions {mix['window'][0]:.0f}-{mix['window'][1]:.0f} "
                         + ", ".join(f"{r} {' '.join(f'{y:.3f}' for y in mix['S_a'][r])}" for r in mix["runs"])
                         + f"; {faster} mixes faster by {abs(mix['diff']):.3f}{sig}")
        v[5] = ("reproduced" if score == n else "partly reproduced" if score else "not reproduced",
                f"{score} of {n} runs as the paper. " + "; ".join(parts))
    return v


# what the twin's smaller drum changes: E as a twin (D/2, L/2), at full D with L/2, and at the
# paper's size; compact results in <data>/sizes/ (collected from runs/sizes/<NAME>/s<seed>/run.h5)
SIZES = (("E", "twin (D/2, L/2)", "experiments/E_small.toml"),
         ("E_halfL", "full D, L/2", "experiments/E_halfL.toml"),
         ("E_full", "the paper's size", "experiments/E.toml"))
PAPER_E = dict(bands=6, revolutions=2940, radial="T")


def _bands_at(series, rev0, width=10.0):
    """Median band count over the ``width`` revolutions before ``rev0``."""
    rev, b = np.asarray(series["revolutions"]), np.asarray(series["bands"])
    sel = (rev > rev0 - width) & (rev <= rev0 + 1e-9)
    return float(np.median(b[sel])) if np.any(sel) else math.nan


def size_rows(by, sizes) -> list:
    """One row per drum size of run E (the twin's seeds from the study, the larger drums from
    ``sizes``), every number from the series; the band counts also at the horizon all reached."""
    runs = []
    for rid, label, cfg in SIZES:
        rs = by.get(rid, []) if rid == "E" else sizes.get(rid, [])
        if rs:
            runs.append((rid, label, cfg, rs))
    if not runs:
        return []
    horizon = min(float(np.asarray(r["series"]["revolutions"])[-1]) for _, _, _, rs in runs for r in rs)
    rows = []
    for rid, label, cfg, rs in runs:
        sc = rs[0]["meta"]["config"]["scene"]
        oc = [outcome(r) for r in rs]
        at_h = [_bands_at(r["series"], horizon) for r in rs]
        rows.append(dict(id=rid, label=label, config=cfg, D=sc["D"], L=sc["L"], n=rs[0]["meta"]["n"],
                         seeds=[r["meta"]["seed"] for r in rs], revolutions=[r["meta"]["revolutions"] for r in rs],
                         outcomes=oc, bands_horizon=at_h, horizon=horizon,
                         run_min=sum(r["meta"]["wall_s"] for r in rs) / 60,
                         wavelength=[sc["L"] / b / sc["D"] if b and b > 0 else math.nan for b in at_h]))
    return rows


def fig_sizes(by, sizes, path):
    picks = [(rid, label, (by.get(rid) if rid == "E" else sizes.get(rid)) or []) for rid, label, _ in SIZES]
    picks = [(rid, label, rs[0]) for rid, label, rs in picks if rs]
    if len(picks) < 2:
        return None
    fig = Figure(figsize=(12, 5.6), constrained_layout=True)
    gs = fig.add_gridspec(2, len(picks), height_ratios=[1.2, 1])
    im = None
    for j, (rid, label, r) in enumerate(picks):
        ax = fig.add_subplot(gs[0, j])
        sc = r["meta"]["config"]["scene"]
        im = _axial_image(ax, r) or im
        ax.set_title(f"E, {label}: D = {sc['D']:g}, L = {sc['L']:g}, N = {r['meta']['n']}", fontsize=9)
        ax.set_xlabel("revolutions", fontsize=8)
        ax.set_ylabel("z", fontsize=8)
        ax.tick_params(labelsize=7)
    if im is not None:
        fig.colorbar(im, ax=fig.axes, shrink=0.5, location="right").set_label("big volume fraction", fontsize=8)
    ax = fig.add_subplot(gs[1, :])
    for rid, label, r in picks:
        s = r["series"]
        rev = s["revolutions"]
        ok = rev > 0.5
        ax.plot(rev[ok], O.smooth(rev[ok], s["bands"][ok], width=4.0), lw=1.2, label=f"E, {label}")
    ax.axhline(PAPER_E["bands"], color="0.5", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.text(0.01, PAPER_E["bands"], f"paper's E: {PAPER_E['bands']} bands at {PAPER_E['revolutions']} rev",
            fontsize=7, va="bottom", color="0.4", transform=ax.get_yaxis_transform())
    ax.set_xlabel("revolutions (log scale)", fontsize=8)
    ax.set_ylabel("band count (4-revolution mean)", fontsize=8)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    return path


def size_section(by, sizes, fig) -> list:
    rows = size_rows(by, sizes)
    if not any(r["id"] != "E" for r in rows):
        return []
    h = rows[0]["horizon"]
    L = ["## What the twin's size changes: run E at full diameter and at the paper's size", "",
         "The twins halve D and L. Run E was also run at the paper's diameter with half its length, and at the "
         "paper's size (its configurations below; `jaxgran run CONFIG --out runs/sizes/<NAME>/s0 --revolutions R`, "
         "continued in pieces by `jaxgran resume runs/sizes/<NAME>/s0 --revolutions R`; `jaxgran reproduce "
         "--report` collects `runs/sizes/` into `docs/reproduction/sizes/`). Band counts are the median over the "
         f"10 revolutions before revolution {h:.0f}, the horizon every run reached, and at the end; the "
         "wavelength is L / bands in units of D; 'run min' is each job's own wall-clock (one or two threads, "
         "other work beside it).", "",
         "| E as | config | D, L, N | rev | radial (S_r peak at rev, end) | bands onset (rev) | bands onset → end "
         f"| bands at rev {h:.0f} | wavelength / D | run min |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        oc = r["outcomes"]
        L.append(f"| {r['label']} | `{r['config']}` | {r['D']:g}, {r['L']:g}, {r['n']} | "
                 + ", ".join(f"{x:.0f}" for x in r["revolutions"]) + " | "
                 + ", ".join(f"{x['radial']} ({x['peak']:.3f} at {x['peak_rev']:.0f}, {x['end']:+.3f})" for x in oc)
                 + " | " + ", ".join(_fmt(x["onset"], 0) for x in oc) + " | " + ", ".join(x["bands"] for x in oc)
                 + " | " + ", ".join(_fmt(b, 1) for b in r["bands_horizon"]) + " | "
                 + ", ".join(_fmt(w, 2) for w in r["wavelength"]) + f" | {r['run_min']:.0f} |")
    L.append(f"| the paper's E | | 30, 120, 18800 | {PAPER_E['revolutions']} | {PAPER_E['radial']} | | "
             f"{PAPER_E['bands']} | | {120 / PAPER_E['bands'] / 30:.2f} | |")
    full = next((r for r in rows if r["id"] == "E_full"), None)
    twin = next((r for r in rows if r["id"] == "E"), None)
    if full and twin:
        fo, fb = full["outcomes"][0], full["bands_horizon"][0]
        tw = [w for w in twin["wavelength"] if math.isfinite(w)]
        L += ["", f"At the paper's size E formed bands from revolution {_fmt(fo['onset'], 0)} (the twin's seeds: "
              + ", ".join(_fmt(x["onset"], 0) for x in twin["outcomes"]) + f") and held {_fmt(fb, 1)} at revolution "
              f"{h:.0f} (twin: " + ", ".join(_fmt(b, 1) for b in twin["bands_horizon"])
              + f"); the paper's E ended with {PAPER_E['bands']} after {PAPER_E['revolutions']} revolutions. "
              f"In units of D the full-size wavelength is {_fmt(full['wavelength'][0], 2)} against the twin's "
              f"{_fmt(float(np.mean(tw)) if tw else math.nan, 2)} and the paper's {120 / PAPER_E['bands'] / 30:.2f}; "
              f"the full-size radial class is {fo['radial']} (paper: {PAPER_E['radial']}), peak S_r {fo['peak']:.3f}."]
    if fig:
        L += ["", f"![E at three sizes: axial space-time plots and band counts]({fig})"]
    return L + [""]


# the other wall readings tried, beside the default: the wall-reading study's table (docs/model.md)
# and the Table I study on the previous default wall (its compact results, judged by the same rules)
READINGS_TABLE = "wall_readings/table.json"
OTHER_STUDIES = (("reproduction_spheres", "a wall of fixed spheres (the default until 2026-12-17)"),)
READING_WORDS = {"smooth": "smooth wall, spring as the pairs (the default)", "smooth_ks500": "smooth wall keeping k_s = 500",
                 "spheres": "wall of fixed spheres", "smooth_big": "smooth wall, big-big coefficients, k_s = 500"}


def readings_section(docs, vs) -> list:
    """Every reading tried, from committed data: the wall-reading study's claim scores and, for
    each earlier Table I study, its verdicts under the same rules beside this page's."""
    docs = Path(docs)
    L = []
    t = docs / READINGS_TABLE
    if t.is_file():
        tab = json.loads(t.read_text())
        rows = tab["rows"]
        L += ["## Other wall readings tried", "",
              f"The wall-reading study (`docs/model.md`, 'Wall readings'; data `docs/{READINGS_TABLE}`) ran E, M, H, "
              f"U and Q under each reading, two seeds, {min(r['revolutions'] for r in rows):.0f} revolutions; claims "
              "met per reading (jobs whose outcome matches the paper's): "
              + "; ".join(f"{READING_WORDS.get(k, k)}: {a} of {b}" for k, (a, b) in tab["scores"].items())
              + ". Band onsets there: "
              + "; ".join(f"{k}: " + ", ".join(f"{r['run']} {_fmt(r['onset'], 0) if r['onset'] is not None else '–'}"
                                              for r in rows if r["reading"] == k) for k in tab["scores"]) + ".", ""]
    for folder, words in OTHER_STUDIES:
        d = docs / folder
        if not (d / "index.json").is_file():
            continue
        other = _by_run(load(d))
        ov = verdicts(other, {rid: [outcome(r) for r in rs] for rid, rs in other.items()})
        L += [f"Table I on {words} (`docs/{folder}.md`, rows {', '.join(sorted(other))}), the same rules: "
              + "; ".join(f"claim {k} {ov[k][0]} (here: {vs[k][0] if k in vs else 'not run'})" for k in sorted(ov))
              + ".", ""]
    return L


def _rel_to_cwd(p) -> str:
    p = Path(p).resolve()
    try:
        return p.relative_to(Path.cwd()).as_posix()
    except ValueError:
        return p.as_posix()


def wall_of(meta) -> str:
    """The wall reading a job ran with, in words, from its stored configuration (any version)."""
    w = upgrade_stored(meta["config"]).get("wall", {})
    kind = w.get("type", "smooth")
    spring = w.get("spring", "pairs")
    words = "a wall of fixed spheres" if kind == "spheres" else "a smooth wall"
    if spring == "own":
        words += f" keeping its own k_s = {w.get('own_k_s', 500.0):g}"
    return words


def wall_summary(runs) -> str:
    counts = {}
    for r in runs.values():
        counts.setdefault(wall_of(r["meta"]), []).append(r["meta"]["run"])
    if not counts:
        return "no runs yet"
    return "; ".join(f"{w}: {', '.join(sorted(set(ids)))}" for w, ids in sorted(counts.items()))


def standing(table, by, outs, vs) -> list:
    """The page's summary, every number from the data: which rows ran, how long, at what cost,
    which did not, and the verdicts in one line each."""
    ran, missing = [], []
    for t in table:
        rid = t["id"]
        if rid in REPEATS:
            parent, s = REPEATS[rid]
            ok = any(r["meta"]["seed"] == s for r in by.get(parent, []))
        else:
            ok = bool(by.get(rid))
        (ran if ok else missing).append(rid)
    jobs = [r for rs in by.values() for r in rs]
    cpu = sum(r["meta"]["wall_s"] for r in jobs)
    steps = sum(r["meta"]["n"] * r["meta"]["revolutions"] * 2 * math.pi
                / (r["meta"]["config"]["scene"]["omega"] * r["meta"]["config"]["scene"]["dt"]) for r in jobs)
    out = [f"{len(ran)} of {len(table)} Table I rows have run ({', '.join(ran) or 'none'}), in {len(jobs)} jobs "
           f"of {min((r['meta']['revolutions'] for r in jobs), default=0):.0f}-"
           f"{max((r['meta']['revolutions'] for r in jobs), default=0):.0f} revolutions, "
           f"{cpu / 3600:.1f} CPU hours at {steps / max(cpu, 1e-9) / 1e6:.1f} million particle-steps/s "
           f"per job (the jobs' own wall-clock).", ""]
    if missing:
        out += [f"**Not run yet: {', '.join(missing)}** (`jaxgran reproduce {' '.join(missing)}` runs them; the "
                f"verdicts above count only the rows that ran).", ""]
    out += ["Verdicts: " + "; ".join(f"claim {k} {vs[k][0]}" for k in sorted(vs)) + ".", ""]
    return out


def write_page(data, page, experiments=None):
    data, page = Path(data), Path(page)
    runs = load(data)
    table = table1(Path(experiments) / "table1.csv" if experiments else None)
    by = _by_run(runs)
    outs = {rid: [outcome(r) for r in rs] for rid, rs in by.items()}
    figs = Path(data)
    rel = lambda p: Path(p).relative_to(page.parent).as_posix() if p else None   # noqa: E731
    f1 = rel(fig_spacetime(by, table, figs / "spacetime_axial.png"))
    f2 = rel(fig_series(by, figs / "segregation.png"))
    f3 = rel(fig_bands(by, figs / "bands_log.png"))
    f4 = rel(fig_end_states(by, table, figs / "end_states.png"))
    sizes = _by_run(load(data / "sizes")) if (data / "sizes" / "index.json").is_file() else {}
    f5 = rel(fig_sizes(by, sizes, figs / "sizes.png")) if sizes else None
    L = ["# Reproduction of Rapaport's Table I at laptop scale", "",
         f"Generated by `jaxgran reproduce --report` from the compact results in `{_rel_to_cwd(data)}/` "
         f"(regenerate without rerunning: `jaxgran reproduce --report --no-collect --data {_rel_to_cwd(data)} "
         f"--page {_rel_to_cwd(page)}`). "
         "Each run is the scaled-down twin of its Table I row (`experiments/<RUN>_small.toml`: D/2, L/2, "
         f"N/8), with the wall reading each configuration states ({wall_summary(runs)}; `docs/model.md`, "
         "'Wall readings'). "
         "Outcome rules: `jaxgran/outcomes.py` (radial class from S_r(t) against its noise; bands from S_a "
         "against its shuffled-label level). **The twins ran far fewer revolutions than the paper's runs "
         "(column 'rev'); outcomes that need hundreds of revolutions are not decided by them.**", "",
         "| run | L, D, fill, N (twin) | b, Ω, k_s, γ_s | start | paper: radial, bands | paper rev | "
         "jaxgran: radial (per seed) | S_r peak (rev) | bands onset → end | S_a end / mixed | rev | seeds | CPU min |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        rid = t["id"]
        rs = by.get(rid, [])
        # repeats F, G, N are seeds of E and M
        if not rs and rid in REPEATS:
            parent, s = REPEATS[rid]
            rs = [r for r in by.get(parent, []) if r["meta"]["seed"] == s]
        oc = [outcome(r) for r in rs]
        geo = f"{t['L']}, {t['D']}, {t['fill']}, {rs[0]['meta']['n'] if rs else int(t['N']) // 8}"
        par = f"{t['b']}, {t['omega']}, {t['k_s']}, {t['gamma_s_all'] or '10/2'}"
        if not rs:
            L.append(f"| {rid} | {geo} | {par} | {t['initial']} | {t['radial'] or 'none'}, {t['axial_bands']} | "
                     f"{t['revolutions']} | not run | | | | | | |")
            continue
        rad = ", ".join(x["radial"] for x in oc)
        peak = ", ".join(f"{x['peak']:.3f} ({x['peak_rev']:.0f})" for x in oc)
        bands = ", ".join(x["bands"] + (f" @{x['onset']:.0f}" if x["onset"] is not None else "") for x in oc)
        sa = ", ".join(f"{x['S_a_end']:.2f}/{x['S_a_mixed']:.2f}" for x in oc)
        rev = ", ".join(f"{r['meta']['revolutions']:.0f}" for r in rs)
        cpu = sum(r["meta"]["wall_s"] for r in rs) / 60
        L.append(f"| {rid} | {geo} | {par} | {t['initial']} | {t['radial'] or 'none'}, {t['axial_bands']} | "
                 f"{t['revolutions']} | {rad} | {peak} | {bands} | {sa} | {rev} | {len(rs)} | {cpu:.0f} |")
    L += ["", "Seeds: `s0` is the twin's own seed; F and G are E's seeds 1 and 2, N is M's seed 1. "
          "Spreads over seeds: " + "; ".join(
              f"{rid}: S_r peak {_spread([x['peak'] for x in oc], 3)}, S_a end {_spread([x['S_a_end'] for x in oc])}"
              for rid, oc in sorted(outs.items()) if len(oc) > 1) + ".", ""]
    L += ["## Verdicts on the paper's central claims", ""]
    vs = verdicts(by, outs)
    for k, text in CLAIMS.items():
        verdict, ev = vs.get(k, ("not run", "no run of this claim has been made yet"))
        L += [f"**Claim {k}. {text}.** Verdict: **{verdict}** (at twin scale and the revolutions run). "
              f"Evidence: {ev}", ""]
    L += size_section(by, sizes, f5)
    L += readings_section(data.parent, vs)
    L += ["## Where the study stands", ""]
    L += standing(table, by, outs, vs)
    L += ["## Figures", ""]
    for title, f in (("Axial space-time plots in Table I order (first seed of each run)", f1),
                     ("S_a and S_r against revolutions, grouped by claim", f2),
                     ("Band count against log(revolutions)", f3), ("End states", f4)):
        if f:
            L += [f"### {title}", "", f"![{title}]({f})", ""]
    page.write_text("\n".join(L) + "\n")
    return page


def main(out="runs/reproduce", data="docs/reproduction", page="docs/reproduction.md", collect=True,
         experiments=None, sizes_out="runs/sizes"):
    if collect:
        keys = collect_(out, data)
        print(f"jaxgran report: {len(keys)} runs in {data}")
        if Path(sizes_out).is_dir():
            keys = collect_(sizes_out, Path(data) / "sizes")
            print(f"jaxgran report: {len(keys)} runs of other sizes in {Path(data) / 'sizes'}")
    p = write_page(data, page, experiments)
    print(f"jaxgran report: wrote {p}")


collect_ = collect
