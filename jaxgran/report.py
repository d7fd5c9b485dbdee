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
import os
import tomllib
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import io
from . import outcomes as O
from .config import differences, stored, upgrade_stored
from .errors import ConfigError
from .plots import CMAP, render
from .table1 import REPEATS, row_of, table1

CLAIMS = {
    1: "\"The radial component of the segregation may be transient or long lasting\": radial segregation "
       "appears first, peaking after 10-20 revolutions, with a core of small particles",
    2: "Without the restoring force (k_s = 0, runs M, N) radial segregation becomes inverted when axial bands "
       "appear; with it, the core is small particles (O, at high fill, forms no bands and keeps its core)",
    3: "High fill (rho >= 0.4: D, H, I, O) favours permanent radial segregation and suppresses axial "
       "segregation",
    4: "\"The axial component may or may not develop\": bands form over tens to hundreds of revolutions and "
       "coarsen, by end bands vanishing and big bands merging (run B: \"the initial 17 bands are eventually "
       "reduced to 11\"), the count falling roughly logarithmically with time, as in experiment",
    5: "From a presegregated start, equal friction for all pairs (U) mixes while unequal friction (T, V) keeps "
       "the bands; smaller size ratios (P: b = 1.5, Q: b = 1.3) give bands without radial segregation",
}


# configuration keys that do not change a run's trajectory: a job that differs from a collected
# result only in these is the same run (longer or shorter)
SAME_RUN_IGNORES = ("run.revolutions", "run.snapshot_every", "run.checkpoint_every", "run.name")


def replaces(old: dict, cfg: dict, revolutions: float):
    """Why collecting a run (``cfg``, ``revolutions``) over the collected result ``old`` (its index
    entry) would lose or mix something, or None when it only extends it.  Both configurations are
    read in today's keys (:func:`jaxgran.config.stored`): a result collected from a job's earlier
    segment, written by an earlier version, is the same run as the job resumed by a later one."""
    diff = differences(stored(cfg), stored(old["config"]), ignore=SAME_RUN_IGNORES) if "config" in old else []
    if diff:
        what = "; ".join(f"{k} = {b!r} there, {a!r} in the run" for k, a, b in diff[:3])
        return f"another configuration ({what})"
    if revolutions < float(old.get("revolutions", 0.0)) - 1e-6:
        return f"a shorter run ({revolutions:.1f} revolutions against the {old['revolutions']:.1f} collected)"
    return None


def collect(out, data, force=False, log=print) -> list:
    """Compact results of every job under ``out`` into ``data`` (keeps entries already there).
    A run that is shorter than the result already collected under its name, or of another
    configuration, is not collected (one line says so) unless ``force``: the committed results
    are not replaced by a shorter or different run by accident."""
    out, data = Path(out), Path(data)
    data.mkdir(parents=True, exist_ok=True)
    index_path = data / "index.json"
    index = _read_index(index_path) if index_path.exists() else {}
    for h5 in sorted(out.glob("*/s*/run.h5")):
        run_id, tail = h5.parent.parent.name, h5.parent.name[1:]
        if not tail.isdigit():
            log(f"jaxgran report: skipped {h5.parent}: not a job folder (expected <RUN>/s<seed>/)")
            continue
        seed = int(tail)
        try:
            r = io.read_run(h5, checkpoint=False)
        except Exception as e:   # a run being written right now, or damaged: keep the last collected copy
            log(f"jaxgran report: skipped {h5}: {e}")
            continue
        key = f"{run_id}_s{seed}"
        cfg = tomllib.loads(r["attrs"]["config"])
        revs = float(np.asarray(r["series"]["revolutions"])[-1]) if len(r["series"].get("revolutions", [])) else 0.0
        why = replaces(index[key], cfg, revs) if key in index else None
        if why and not force:
            log(f"jaxgran report: kept {data / key}.npz ({index[key].get('revolutions', 0):.1f} revolutions): "
                f"{h5} is {why}; --force replaces it")
            continue
        if why:
            log(f"jaxgran report: replaced {data / key}.npz with {h5}, {why} (--force)")
        s, st = r["series"], r["spacetime"]
        snaps = r["snapshots"]
        arrays = {f"series_{k}": np.asarray(s[k]) for k in s}
        arrays.update({f"spacetime_{k}": np.asarray(st[k], np.float16) for k in ("axial", "radial") if k in st})
        if "position" in snaps and len(snaps["position"]):
            arrays["final_position"] = np.asarray(snaps["position"][-1], np.float32)
            arrays["final_revolutions"] = np.asarray(snaps["revolutions"][-1])
            # the state at the scaling section's horizon too, for a run that went on past it: its radial
            # class at the horizon is read against the banded null of that state, not of a later one
            at = np.nonzero(np.asarray(snaps["revolutions"]) <= SCALING_HORIZON + 1e-6)[0]
            if len(at) and at[-1] < len(snaps["position"]) - 1:
                arrays["horizon_position"] = np.asarray(snaps["position"][at[-1]], np.float32)
                arrays["horizon_revolutions"] = np.asarray(snaps["revolutions"][at[-1]])
        arrays["diameter"] = np.asarray(r["particles"]["diameter"], np.float32)
        arrays["species"] = np.asarray(r["particles"]["species"], np.int8)
        tmp = data / f".{key}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, data / f"{key}.npz")
        index[key] = dict(run=run_id, seed=seed, config=cfg, n=int(r["attrs"]["n_particles"]),
                          wall_s=float(r["attrs"].get("wall_s", 0.0)), complete=bool(r["attrs"].get("complete")),
                          revolutions=float(np.asarray(s["revolutions"])[-1]))
    io.write_text_atomic(index_path, json.dumps(index, indent=1, sort_keys=True), "the results' index")
    return sorted(index)


def _save(fig, path, dpi=110):
    """A figure written atomically: a full disk or a file-size limit leaves the previous picture,
    never half of one."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_index(path: Path) -> dict:
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no compact results here (expected index.json beside the <RUN>_s<seed>.npz "
                          f"files; `jaxgran reproduce --report --out JOBS` collects them)") from None
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable index of compact results ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''}); restore it (it is committed with the data) "
                          f"or collect the runs again") from None
    if not isinstance(index, dict):
        raise ConfigError(f"{path}: not an index of compact results (expected a JSON object)")
    return index


def load(data):
    data = Path(data)
    index = _read_index(data / "index.json")
    runs = {}
    for key, meta in index.items():
        try:
            z = np.load(data / f"{key}.npz")
            z.files  # noqa: B018 (reads the archive's table)
        except Exception as e:   # zipfile.BadZipFile, OSError, ValueError, EOFError
            raise ConfigError(f"{data / key}.npz: a compact result that index.json lists cannot be read "
                              f"({type(e).__name__}); restore it or collect its run again") from None
        series = {k[7:]: z[k] for k in z.files if k.startswith("series_")}
        spacetime = {k[10:]: z[k].astype(np.float32) for k in z.files if k.startswith("spacetime_")}
        extra = {k: z[k] for k in z.files if not k.startswith(("series_", "spacetime_"))}
        runs[key] = dict(meta=meta, series=series, spacetime=spacetime, **extra)
    return runs


def _paper_row(meta, table=None):
    return row_of(meta["run"], meta["seed"], table)


def outcome(run, table=None) -> dict:
    """A run read as the paper reads its plots (:mod:`jaxgran.outcomes`): the radial class against
    the banded null of its last state, the band count's established initial and final values on the
    interior (end zones apart), the change events, the end zones, and whether the run is decided.
    Cached in the run's dict: the page reads each run several times."""
    if "_outcome" in run:
        return run["_outcome"]
    meta = run["meta"]
    sc = meta["config"]["scene"]
    pre = meta["config"]["initial"]["arrangement"] == "presegregated"
    L, per = float(sc["L"]), sc.get("ends") == "periodic"
    s = run["series"]
    st = run["spacetime"].get("axial")
    null = (O.banded_null(run["final_position"], run["species"], run["diameter"], L, periodic=per)
            if "final_position" in run else None)
    rad = O.radial_reading(s, null)
    band = O.band_outcome(s, presegregated=pre)
    paper = float(_paper_row(meta, table)["revolutions"])
    out = dict(**rad, **band, presegregated=pre, paper_revolutions=paper, null=null)
    if st is not None and len(st):
        h = O.band_history(s, st, L, pre, per)
        out.update(bands_onset=h["initial"], bands_end=h["final"], coarsened=h["coarsened"], events=h["events"],
                   ends=h["ends"], plateaus=h["plateaus"], counts=h["counts"],
                   bands_whole_drum=O.band_label(band))
        dec = O.decided(s, st, L, paper, pre, per, null)
    else:
        out.update(coarsened=False, events=[], ends=None, plateaus=[], counts=None)
        dec = dict(decided=False, bands=False, radial=False, why="no axial space-time data")
    banded = (band["onset"] is not None and band.get("banded_end", True) and out["bands_end"] is not None
              and out["bands_end"] >= 2)
    a, b = out["bands_onset"], out["bands_end"]
    out["bands"] = "none" if not banded else (f"{b}" if a in (None, b) else f"{a}->{b}")
    out["decided"] = dec
    run["_outcome"] = out
    return out


def _dec(x) -> str:
    d = x["decided"]
    return "decided" if d["decided"] else "undecided"


def by_run(runs):
    """The loaded runs (:func:`load`) grouped by their run id, each group in seed order."""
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
    _save(fig, path)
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
    _save(fig, path)
    return path


# the claims' runs, one panel each in the band-count figure
BAND_PANELS = (("claims 1, 4: mixed, with the spring", "ABCEJKLR"), ("claim 2: no spring", "MNO"),
               ("claim 3: high fill", "DHIO"), ("claim 5: presegregated; P, Q: size ratio", "TUVPQS"))


def _label_of(rid, seed):
    inv = {v: k for k, v in REPEATS.items()}
    return inv.get((rid, seed), rid) if seed else rid


def fig_bands(by, table, path):
    """Band count on the interior (10-revolution running median) against log(revolutions), one
    panel per claim, each line labelled where it ends; the paper's initial and final counts as
    points (the final at the paper's length, the initial at the time jaxgran's initial count was
    established, since the paper does not give that time)."""
    rows = {t["id"]: t for t in table}
    panels = [(t, [r for r in ids if r in by]) for t, ids in BAND_PANELS]
    panels = [p for p in panels if p[1]]
    if not panels:
        return None
    fig = Figure(figsize=(11, 3.0 * len(panels) + 0.4), constrained_layout=True)
    axs = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (title, ids) in zip(axs, panels):
        k = 0
        labels = []
        for rid in ids:
            for r in by[rid]:
                x = outcome(r)
                if x.get("counts") is None:
                    continue
                rev = np.asarray(r["series"]["revolutions"])
                ok = rev > 0.5
                name = _label_of(rid, r["meta"]["seed"])
                lab = f"{name}" + (f" (s{r['meta']['seed']})" if name == rid and r["meta"]["seed"] else "")
                col = f"C{k % 10}"
                k += 1
                ax.plot(rev[ok], x["counts"][ok], lw=1.1, color=col)
                labels.append([rev[-1] * 1.03, float(x["counts"][-1]), lab, col])
                paper = rows.get(name)
                if paper and paper["axial_bands"] not in ("none", ""):
                    nums = [int(v) for v in paper["axial_bands"].split()[0].split("->")]
                    prev = float(paper["revolutions"])
                    ax.plot([prev], [nums[-1]], marker="o", color=col, ms=5, mec="k", mew=0.5)
                    if len(nums) > 1:
                        t0 = next((p[0] for p in x["plateaus"] if p[2] == x["bands_onset"]), None) or 20.0
                        ax.plot([t0], [nums[0]], marker="s", color=col, ms=5, mec="k", mew=0.5)
        # direct labels at the lines' ends, nudged apart where lines end together
        top = max([y for _, y, _, _ in labels] + [2.0])
        gap = 0.07 * top
        labels.sort(key=lambda t: (t[1], t[0]))
        for i in range(1, len(labels)):
            if abs(labels[i][0] / labels[i - 1][0] - 1) < 0.5 and labels[i][1] - labels[i - 1][1] < gap:
                labels[i][1] = labels[i - 1][1] + gap
        for x_, y_, lab, col in labels:
            ax.text(x_, y_, lab, fontsize=7, color=col, va="center")
        ax.set_xscale("log")
        ax.set_xlim(0.8, 8000)
        ax.set_title(f"{title} (lines: jaxgran; circle: the paper's final count at its length; square: its initial "
                     f"count)", fontsize=9)
        ax.set_ylabel("bands in the interior", fontsize=8)
        ax.tick_params(labelsize=7)
    axs[-1].set_xlabel("revolutions (log scale)", fontsize=8)
    _save(fig, path)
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
    _save(fig, path)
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


def _keeps(items) -> str:
    """The runs that keep a claim from 'reproduced', each with its decided state and its cause."""
    if not items:
        return ""
    return (" Runs that keep it from 'reproduced': " + "; ".join(
        f"{r} s{x['seed']} ({what}; {_dec(x)} at {x['revolutions']:.0f} of the paper's {x['paper_revolutions']:.0f} "
        f"revolutions: {x['decided']['why']})" for r, x, what in items) + ".")


CLAIM_RUNS = {1: "ABCEFGJKLR", 2: "MNO", 3: "DHIO", 4: "ABCEFGJKLMNPQR", 5: "TUVPQ"}


def _decided_note(by, outs, k) -> str:
    xs = [x for r in CLAIM_RUNS[k] for x in outs.get(r, [])]
    n = sum(x["decided"]["decided"] for x in xs)
    return f"; {n} of {len(xs)} of its runs decided" if xs else ""


def _n_decided(items) -> str:
    n = sum(x["decided"]["decided"] for _, x in items)
    return f"{n} of {len(items)} of them decided"


def verdicts(by, outs, table=None):
    """One (verdict, evidence) per claim from the outcomes (rules in the text).  A claim is
    'reproduced' when every run it is judged on meets it; otherwise the runs that keep it from it
    are named with their decided state and why."""
    def o(rid):
        return [dict(x, seed=r["meta"]["seed"], revolutions=r["meta"]["revolutions"])
                for r, x in zip(by.get(rid, []), outs.get(rid, []))]

    v = {}
    mixed_spring = [r for r in "ABCEFGJKLR" if o(r)]
    peaks = [(r, x) for r in mixed_spring for x in o(r)]
    core = [x for _, x in peaks if x["radial"] in ("P", "T")]
    classes = sorted({x["radial"] for _, x in peaks})
    if peaks:
        ok = len(core) == len(peaks)
        ev = "; ".join(f"{r}: {x['radial']} (peak {x['peak']:.3f} at {x['peak_rev']:.0f} rev, end {x['end']:+.3f} "
                       f"against a banded null of {x['reference']:+.3f}, threshold {x['threshold_end']:.3f})" for r, x in peaks)
        keep = [(r, x, f"radial {x['radial']}") for r, x in peaks if x["radial"] not in ("P", "T")]
        rows = {t["id"]: t for t in (table or table1())}
        same = [(r, x) for r, x in peaks if x["radial"] == (rows[_label_of(r, x["seed"])]["radial"] or "none")]
        differ = [f"{_label_of(r, x['seed'])} {x['radial']} (paper {rows[_label_of(r, x['seed'])]['radial']}; {_dec(x)})"
                  for r, x in peaks if (r, x) not in same]
        v[1] = ("reproduced" if ok and len(classes) > 1 else "partly reproduced" if ok or core else "not reproduced",
                f"{len(core)} of {len(peaks)} mixed runs with the spring form a small-particle core that is "
                f"transient or permanent ({_n_decided(peaks)}); classes {classes}; row by row, the class is the "
                f"paper's in {len(same)} of {len(peaks)}" + (f" (not: {', '.join(differ)})" if differ else "")
                + f". {ev}." + _keeps(keep))
    ns = [(r, x) for r in "MN" if o(r) for x in o(r)]
    hi = [(r, x) for r in "O" if o(r) for x in o(r)]
    if ns or hi:
        inv = [x for _, x in ns if x["radial"] == "I"]
        with_bands = [x for x in inv if x["onset"] is not None]
        o_ok = [x for _, x in hi if x["radial"] != "I" and x["bands"] == "none"]
        ev = "; ".join(f"{r}: {x['radial']} (end {x['end']:+.3f}, banded null {x['reference']:+.3f}, bands {x['bands']})"
                       for r, x in ns + hi)
        good = len(with_bands) + len(o_ok)
        n = len(ns) + len(hi)
        keep = ([(r, x, f"radial {x['radial']}, bands {x['bands']}") for r, x in ns
                 if not (x["radial"] == "I" and x["onset"] is not None)]
                + [(r, x, f"radial {x['radial']}, bands {x['bands']}") for r, x in hi
                   if not (x["radial"] != "I" and x["bands"] == "none")])
        v[2] = ("reproduced" if good == n else "partly reproduced" if good or inv else "not reproduced",
                f"{len(inv)} of {len(ns)} mixed runs without the spring (M, N) end inverted beyond their bands' "
                f"null, {len(with_bands)} of them after bands formed ({_n_decided(ns + hi)}); {len(o_ok)} of {len(hi)} high-fill runs "
                f"without it (O) form no bands and are not inverted, as the paper's O. {ev}." + _keeps(keep))
    hf = [(r, x) for r in "DHIO" if o(r) for x in o(r)]
    if hf:
        good = [x for _, x in hf if x["radial"] == "P" and x["bands"] == "none"]
        ev = "; ".join(f"{r}: {x['radial']}, bands {x['bands']} (S_a {x['S_a_end']:.3f} vs mixed {x['S_a_mixed']:.3f}"
                       + (f"; end zones {x['ends']['late']['low']:.2f} and {x['ends']['late']['high']:.2f} against "
                          f"an interior of {x['ends']['late']['interior']:.2f}" if x.get("ends") else "") + ")"
                       for r, x in hf)
        keep = [(r, x, f"radial {x['radial']}, bands {x['bands']}") for r, x in hf
                if not (x["radial"] == "P" and x["bands"] == "none")]
        v[3] = ("reproduced" if len(good) == len(hf) else "partly reproduced" if good else "not reproduced",
                f"{len(good)} of {len(hf)} high-fill runs are permanent with no bands in the interior "
                f"({_n_decided(hf)}). {ev}."
                + _keeps(keep))
    band_runs = [(r, x) for r in "ABCEFGJKLMNPQR" if o(r) for x in o(r)]
    if band_runs:
        rows = {t["id"]: t for t in (table or table1())}
        formed = [(r, x) for r, x in band_runs if x["bands"] != "none"]
        ev = "; ".join(f"{r}: onset {_fmt(x['onset'], 0)} rev, bands {x['bands']}"
                       + (" (coarsened)" if x["coarsened"] else "") for r, x in band_runs)
        # the rows whose count falls in the paper (17->11, 6->3, ...) are where coarsening is judged
        falls = [(r, x) for r, x in band_runs if "->" in rows[_label_of(r, x["seed"])]["axial_bands"]]
        coarsen = [(r, x) for r, x in falls if x["coarsened"]]
        against = [(r, x) for r, x in falls if not x["coarsened"] and x["decided"]["decided"]]
        keep = [(r, x, f"bands {x['bands']}" + (", none formed" if x["bands"] == "none" else "")
                 + f"; paper {rows[_label_of(r, x['seed'])]['axial_bands']}")
                for r, x in falls if not x["coarsened"]] + \
               [(r, x, "no bands") for r, x in band_runs if x["bands"] == "none" and (r, x) not in falls]
        verdict = ("not reproduced" if not formed else
                   "reproduced" if len(formed) == len(band_runs) and coarsen and not against else "partly reproduced")
        v[4] = (verdict, f"bands formed in {len(formed)} of {len(band_runs)} runs ({_n_decided(band_runs)}); of "
                f"the {len(falls)} runs whose count falls in the paper "
                f"({', '.join(sorted({_label_of(r, x['seed']) for r, x in falls}))}), the count fell and held "
                f"(coarsened) in {len(coarsen)}"
                + (f" ({', '.join(_label_of(r, x['seed']) + ' s' + str(x['seed']) for r, x in coarsen)})" if coarsen
                   else "")
                + f", {len(against)} are decided without coarsening and {len(falls) - len(coarsen) - len(against)} "
                "undecided; with so few changes the log-time law cannot be judged yet. " + ev + "." + _keeps(keep))
    pre = {r: o(r) for r in "TUVPQ" if o(r)}
    if pre:
        parts, score, n, keep = [], 0, 0, []
        for r, want in (("T", "kept"), ("V", "kept"), ("U", "mixed")):
            for x in pre.get(r, []):
                n += 1
                got = "mixed" if x["bands"] == "none" else "kept"
                score += got == want
                parts.append(f"{r}: bands {x['bands']} ({got}; paper: {want})")
                if got != want:
                    keep.append((r, x, f"bands {got}"))
        for r in "PQ":
            for x in pre.get(r, []):
                n += 1
                good = x["radial"] == "none" and x["bands"] != "none"
                score += good
                parts.append(f"{r}: radial {x['radial']}, bands {x['bands']} (paper: none, bands)")
                if not good:
                    keep.append((r, x, f"radial {x['radial']}, bands {x['bands']}"))
        mix = mixing_contrast(by)
        if mix:
            r0, r1 = mix["runs"]
            faster = r1 if mix["diff"] > 0 else r0
            sig = f", {abs(mix['sigma']):.0f} standard errors" if mix["sigma"] is not None else ""
            parts.append(f"mixing rate: S_a over revolutions {mix['window'][0]:.0f}-{mix['window'][1]:.0f} "
                         + ", ".join(f"{r} {' '.join(f'{y:.3f}' for y in mix['S_a'][r])}" for r in mix["runs"])
                         + f"; {faster} mixes faster by {abs(mix['diff']):.3f}{sig}")
        v[5] = ("reproduced" if score == n else "partly reproduced" if score else "not reproduced",
                f"{score} of {n} runs as the paper ({_n_decided([(r, x) for r in pre for x in pre[r]])}). "
                + "; ".join(parts) + "." + _keeps(keep))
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
    _save(fig, path)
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
        other = by_run(load(d))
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


def standing(table, by, outs, vs, every=None, running=()) -> list:
    """The page's summary, every number from the data: which rows ran (``by``: the runs judged), how
    long and at what cost (``every``: all runs, both twins), which did not, and the verdicts in one
    line each."""
    ran, missing = [], []
    for t in table:
        rid = t["id"]
        if rid in REPEATS:
            parent, s = REPEATS[rid]
            ok = any(r["meta"]["seed"] == s for r in by.get(parent, []))
        else:
            ok = bool(by.get(rid))
        if ok or not running_of(rid, running):
            (ran if ok else missing).append(rid)
    jobs = [r for rs in (every or by).values() for r in rs]
    cpu = sum(r["meta"]["wall_s"] for r in jobs)
    steps = sum(r["meta"]["n"] * r["meta"]["revolutions"] * 2 * math.pi
                / (r["meta"]["config"]["scene"]["omega"] * r["meta"]["config"]["scene"]["dt"]) for r in jobs)
    out = [f"{len(ran)} of {len(table)} Table I rows are read ({', '.join(ran) or 'none'}); all runs: {len(jobs)} jobs "
           f"of {min((r['meta']['revolutions'] for r in jobs), default=0):.0f}-"
           f"{max((r['meta']['revolutions'] for r in jobs), default=0):.0f} revolutions, "
           f"{cpu / 3600:.1f} CPU hours at {steps / max(cpu, 1e-9) / 1e6:.1f} million particle-steps/s "
           f"per job (the jobs' own wall-clock).", ""]
    now = [t["id"] for t in table if t["id"] not in ran and t["id"] not in missing]
    if now:
        out += [f"Running, not read yet: {', '.join(now)} (the chosen twin's seeds still under way; the verdicts "
                "above count only the rows read).", ""]
    if missing:
        out += [f"**Not run yet: {', '.join(missing)}** (`jaxgran reproduce {' '.join(missing)}` runs them; the "
                f"verdicts above count only the rows that ran).", ""]
    out += ["Verdicts: " + "; ".join(f"claim {k} {vs[k][0]}" for k in sorted(vs)) + ".", ""]
    return out


def _budget(rs, paper_rev) -> float:
    """CPU hours for one seed of this row to the paper's revolutions, at the speed its jobs ran."""
    steps = sum(r["meta"]["n"] * r["meta"]["revolutions"] * 2 * math.pi
                / (r["meta"]["config"]["scene"]["omega"] * r["meta"]["config"]["scene"]["dt"]) for r in rs)
    wall = sum(r["meta"]["wall_s"] for r in rs)
    if not steps or not wall:
        return math.nan
    r = rs[0]
    sc = r["meta"]["config"]["scene"]
    return r["meta"]["n"] * paper_rev * 2 * math.pi / (sc["omega"] * sc["dt"]) / (steps / wall) / 3600


def _each(table, by):
    """(row id, run) for every run of Table I in table order, the repeats under their own ids."""
    for t in table:
        rid = t["id"]
        if rid in REPEATS:
            parent, seed = REPEATS[rid]
            rs = [r for r in by.get(parent, []) if r["meta"]["seed"] == seed]
        else:
            rs = [r for r in by.get(rid, []) if (rid, r["meta"]["seed"]) not in
                  {(p, s_) for p, s_ in REPEATS.values()}]
        for r in rs:
            yield rid, r


def events_section(table, by) -> list:
    L = ["## How the bands changed, run by run", "",
         "Every change between two established band counts (each held for at least "
         f"{O.ESTABLISHED_REV:g} revolutions), located in the axial space-time data: the band that vanished or "
         "appeared, where, and what became of its neighbours (`jaxgran.outcomes.band_events`), as the paper tells "
         "run B's story. Counts are of the interior.", ""]
    n = 0
    for rid, r in _each(table, by):
        x = outcome(r)
        ev = x.get("events") or []
        if not ev and x["bands"] == "none":
            continue
        n += 1
        story = "; ".join(f"rev {e['revolution']:.0f}, z = {e['z']:.0f}: {e['kind']}"
                          + (f" (the {e['band']} band between them dispersed)" if "merged" in e["kind"] else
                             f" ({e['band']})") + f", {e['before']} → {e['after']}" for e in ev)
        L.append(f"- **{rid}** (seed {r['meta']['seed']}, {r['meta']['revolutions']:.0f} rev): bands {x['bands']}"
                 + ("; coarsened" if x["coarsened"] else "") + (f". {story}." if story else "."))
    return L + ([""] if n else ["No run formed bands.", ""])


def decided_section(table, by) -> list:
    L = ["## Which outcomes are decided, and why", "",
         "A run is decided when its band count has held over the latter half of the run, in revolutions and in "
         "log-revolutions since onset (since min(T/2, √(onset·T)); the paper's reading of B: "
         "\"during the latter portion of the run, extending over more than half its total length, there is no "
         "suggestion of further pattern change\", on both time axes, as coarsening slows: docs/model.md), or, without bands, when none formed in at least "
         f"{O.NO_BANDS_MIN_REV:g} revolutions and S_a's trend does not reach the band threshold by the paper's "
         "length; and when its radial class is the same read at 2/3, 5/6 and all of the run and S_r's trend (where "
         f"{O.TREND_SIGMA:g} standard errors from zero) does not cross a class boundary by the paper's length; or "
         "when it has reached the paper's length. `jaxgran reproduce RUN --until-decided` continues a job until then.",
         "", "| run | seed | rev | paper rev | decided | why |", "|---|---|---|---|---|---|"]
    for rid, r in _each(table, by):
        x = outcome(r)
        L.append(f"| {rid} | {r['meta']['seed']} | {r['meta']['revolutions']:.0f} | {x['paper_revolutions']:.0f} | "
                 f"{_dec(x)} | {x['decided']['why']} |")
    return L + [""]


def end_zone_section(table, by) -> list:
    rows = [(rid, r, outcome(r)["ends"]) for rid, r in _each(table, by)
            if outcome(r).get("ends") and r["meta"]["config"]["initial"]["arrangement"] == "mixed"]
    if not rows:
        return []
    start = [e["start_excess_low"] for _, _, e in rows] + [e["start_excess_high"] for _, _, e in rows]
    unbanded = [(rid, r, e) for rid, r, e in rows if outcome(r)["bands"] == "none"]
    late_u = [e["excess_low"] for _, _, e in unbanded] + [e["excess_high"] for _, _, e in unbanded]
    small_caps = sum(v < -0.1 for _, _, e in rows for v in (e["excess_low"], e["excess_high"]))
    big_caps = sum(v > 0.1 for _, _, e in rows for v in (e["excess_low"], e["excess_high"]))
    L = ["## End zones: the slices next to the caps", "",
         f"The big volume fraction of the {rows[0][2]['width']} slices (of 2.5) next to each cap against the "
         "interior's, in the first revolution (the bed still mixed: what the measure itself does at a cap, where a "
         "big particle's centre cannot come within 0.9 and a small one's within 0.5) and over the last 10 % of the "
         f"run, mixed starts only. In the first revolution the end slices sit {np.mean(start):+.2f} on average "
         f"(range {min(start):+.2f} to {max(start):+.2f}) from the interior: the measure's share is that small. "
         f"Late in the run, {small_caps} of the {2 * len(rows)} caps are small-rich (excess below -0.1) and "
         f"{big_caps} big-rich: an end slice carries the band that reaches the cap, and in the runs without bands ("
         + ", ".join(sorted({rid for rid, _, _ in unbanded})) + ") the end zones still turn small-rich by "
         + (f"{-max(late_u):.2f} to {-min(late_u):.2f}" if late_u else "–")
         + " over tens of revolutions, at every drum size (the full-size E too, docs/model.md, 'End zones'): they "
         "are the model's, made by the dynamics at its smooth caps. The paper: \"There is no preferred particle "
         "type near the end caps nor a tendency for bands to nucleate there.\" Band counts are therefore read on "
         "the interior, and the end zones reported here beside them.", "",
         "| run | seed | start: z = 0, z = L (excess) | late: z = 0, z = L (big fraction) | late interior | late excess |",
         "|---|---|---|---|---|---|"]
    for rid, r, e in rows:
        L.append(f"| {rid} | {r['meta']['seed']} | {e['start_excess_low']:+.2f}, {e['start_excess_high']:+.2f} | "
                 f"{e['late']['low']:.2f}, {e['late']['high']:.2f} | {e['late']['interior']:.2f} | "
                 f"{e['excess_low']:+.2f}, {e['excess_high']:+.2f} |")
    return L + [""]


# the twins' scaling rule judged (issue 32 item 3): the rows run both ways
SCALING_ROWS = "BCJE"
FIXED, FROUDE = "fixed Ω", "Froude-matched (Ω × √2)"


def _froude(sc, g=5.0):
    return sc["omega"] ** 2 * sc["D"] / (2 * g)


def _late_mean(r, key, frac=0.5):
    rev = np.asarray(r["series"]["revolutions"])
    x = np.asarray(r["series"].get(key, np.full_like(rev, np.nan)), float)
    m = rev >= rev[-1] * (1 - frac)
    return float(np.nanmean(x[m])) if np.any(m) else math.nan


READY_REV = 150.0


def _ready(r) -> bool:
    """A run that is read: complete (its job reached the revolutions it was asked for), or at least
    READY_REV revolutions into a longer job.  A job collected early in its first stage is still running."""
    return bool(r["meta"].get("complete", True)) or r["meta"]["revolutions"] >= READY_REV - 1e-6


# the revolutions over which the scaling section reads both twins of a row (fewer where a run is shorter),
# and how far before it the kept state may be (the campaign's snapshots are 10 revolutions apart)
SCALING_HORIZON = 150.0
HORIZON_SNAPSHOT_GAP = 10.0


def scaling_rows(by):
    rows = []
    for rid in SCALING_ROWS:
        # runs still under way (short of 150 revolutions and not complete) wait: one run in progress
        # must not shorten the row's horizon for the others
        both = [r for key in (rid, f"{rid}_froude") for r in by.get(key, [])
                if not (key == rid and r["meta"]["seed"] > 1) and _ready(r)]
        if not by.get(f"{rid}_froude"):
            continue
        # one horizon for the row: both twins read over the same revolutions
        horizon = min([SCALING_HORIZON] + [r["meta"]["revolutions"] for r in both])
        for kind, key in ((FIXED, rid), (FROUDE, f"{rid}_froude")):
            for r in by.get(key, []):
                if (key == rid and r["meta"]["seed"] > 1) or not _ready(r):
                    continue
                x = outcome(r)
                sc = r["meta"]["config"]["scene"]
                keep = np.asarray(r["series"]["revolutions"]) <= horizon + 1e-9
                cut = dict(r, series={k: np.asarray(v)[keep] for k, v in r["series"].items()},
                           spacetime={k: np.asarray(v)[keep] for k, v in r["spacetime"].items()})
                cut.pop("_outcome", None)
                # a run read short of its end is read against the banded null of its state at the horizon
                # (kept by collect within one snapshot of it); the last state's would let the class at the
                # horizon change as the run goes on (J's Froude seed 0 read I at 150 revolutions once it
                # had run to 600, T at 355, the same S_r): only where no such state is kept, the last one's
                at = cut.pop("horizon_position", None)
                if at is not None and -1e-6 <= horizon - float(cut["horizon_revolutions"]) <= HORIZON_SNAPSHOT_GAP + 1e-6:
                    cut["final_position"] = at
                y = outcome(cut) if horizon < r["meta"]["revolutions"] - 0.01 else x
                rows.append(dict(run=rid, kind=kind, seed=r["meta"]["seed"], Fr=_froude(sc), omega=sc["omega"],
                                 horizon=horizon, radial=y["radial"], peak=y["peak"], peak_rev=y["peak_rev"],
                                 end=y["end"], bands=y["bands"], onset=y["onset"],
                                 speed=_late_mean(cut, "surface_speed"), repose=_late_mean(cut, "repose_deg")))
    return rows


def fig_scaling(by, path):
    rows = [rid for rid in SCALING_ROWS if by.get(f"{rid}_froude")]
    if not rows:
        return None
    fig = Figure(figsize=(11, 2.4 * len(rows) + 0.4), constrained_layout=True)
    axs = fig.subplots(len(rows), 2, squeeze=False)
    for (a1, a2), rid in zip(axs, rows):
        for key, ls in ((rid, "-"), (f"{rid}_froude", "--")):
            for r in by.get(key, [])[:2]:
                rev = np.asarray(r["series"]["revolutions"])
                lab = f"{key} s{r['meta']['seed']} (Fr {_froude(r['meta']['config']['scene']):.3f})"
                a1.plot(rev, O.smooth(rev, r["series"]["S_r"]), ls=ls, lw=1, label=lab)
                a2.plot(rev, O.smooth(rev, np.asarray(r["series"]["S_a"]) - np.asarray(r["series"]["S_a_mixed"])),
                        ls=ls, lw=1, label=lab)
        a1.set_ylabel(f"{rid}: S_r", fontsize=8)
        a2.set_ylabel(f"{rid}: S_a − mixed level", fontsize=8)
        a1.axhline(0, color="0.6", lw=0.6)
        a2.legend(fontsize=6)
        for a in (a1, a2):
            a.set_xlim(0, 150)
            a.tick_params(labelsize=7)
    for a in axs[-1]:
        a.set_xlabel("revolutions (2-revolution running mean)", fontsize=8)
    axs[0][0].set_title("S_r: solid fixed Ω, dashed Froude-matched", fontsize=9)
    axs[0][1].set_title("axial segregation above its mixed level", fontsize=9)
    _save(fig, path)
    return path


def paper_froude(t1=None) -> list:
    """Fr = Omega^2 D / 2g of every Table I run (g = 5)."""
    return [float(t["omega"]) ** 2 * float(t["D"]) / 10 for t in (t1 or table1())]


def scaling_section(by, fig, rows=None) -> list:
    """What the twin's scaling changes: the fixed-Omega twin halves the Froude number; the
    Froude-matched twin (Omega x sqrt 2) keeps the paper's."""
    t1 = table1()
    fr_paper = paper_froude(t1)
    slow = [float(t["omega"]) ** 2 * float(t["D"]) / 2 / 10 for t in t1 if float(t["omega"]) < 0.15]
    ids = ", ".join(t["id"] for t in t1 if float(t["omega"]) < 0.15)
    L = ["## What the twin's scaling changes: fixed Ω against the paper's Froude number", "",
         "The twins halve D at the paper's Ω (and g = 5), so Fr = Ω²D/2g is half the paper's: the Ω = 0.1 twins "
         f"({ids}) run at Fr {min(slow):.3f}-{max(slow):.3f}, below every run of the paper "
         f"({min(fr_paper):.2f}-{max(fr_paper):.2f}). The Froude-matched twins "
         "(`experiments/<RUN>_small_froude.toml`, `jaxgran reproduce RUN --twin froude`) run at Ω × √2, the "
         "paper's Fr. Both twins of a row are read over the same revolutions (150, or as far as every run of the "
         "row has gone); surface speed and repose are means over the second half of that; the radial class against "
         "the banded null of each run's last state. A row appears once its Froude-matched twin has run.", ""]
    rows = scaling_rows(by) if rows is None else rows
    if not any(r["kind"].startswith("Froude") for r in rows):
        return L + ["**Not run yet**: `jaxgran reproduce B C J E --seeds 2 --twin froude --max-revolutions 150` "
                    "runs them; until then the twin rule stays fixed Ω, chosen by nothing but precedent.", ""]
    L += ["| run | twin | seed | Ω | Fr | rev read | radial (peak at rev, end) | bands (onset) | surface speed | "
          "repose (°) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['run']} | {r['kind']} | {r['seed']} | {r['omega']:.3f} | {r['Fr']:.4f} | {r['horizon']:.0f} | "
                 f"{r['radial']} ({r['peak']:.3f} at {r['peak_rev']:.0f}, {r['end']:+.3f}) | {r['bands']}"
                 + (f" ({r['onset']:.0f})" if r["onset"] is not None else "")
                 + f" | {r['speed']:.2f} | {r['repose']:.1f} |")
    L += [""] + _scaling_reading(rows)
    if fig:
        L += ["", f"![Fixed Ω against Froude-matched twins]({fig})"]
    return L + [""]


def _twin_score(rows):
    """(score, missing): per twin kind [runs as the paper, runs counted] over the scaling rows (claim
    1: the paper's radial class; claim 4: bands formed), and the rows not yet run both ways with
    two Froude-matched seeds."""
    paper = {t["id"]: t for t in table1()}
    score, complete = {FIXED: [0, 0], FROUDE: [0, 0]}, []
    for rid in SCALING_ROWS:
        mine = [r for r in rows if r["run"] == rid]
        for kind in (FIXED, FROUDE):
            xs = [r for r in mine if r["kind"] == kind]
            want = paper[rid]["radial"] or "none"
            score[kind][0] += sum(x["radial"] == want for x in xs) + sum(x["bands"] != "none" for x in xs)
            score[kind][1] += 2 * len(xs)
        if len({r["kind"] for r in mine}) == 2 and sum(r["kind"] == FROUDE for r in mine) >= 2:
            complete.append(rid)
    return score, [r for r in SCALING_ROWS if r not in complete]


def _misses(score):
    """(runs each twin kind missed, whether the claims fail to tell the two apart: misses that
    differ by at most one run, within what one more seed changes)."""
    miss = {k: v[1] - v[0] for k, v in score.items() if v[1]}
    return miss, len(miss) == 2 and abs(miss[FIXED] - miss[FROUDE]) <= 1


def twin_choice(score) -> str:
    """The twin kind the rule chooses from ``score`` (see :func:`twin_rule`)."""
    if _misses(score)[1]:
        return FROUDE
    return max(score, key=lambda k: score[k][0] / max(score[k][1], 1))


def chosen_twin(by, rows=None) -> str:
    """The study's twin: fixed Ω (precedent) until every scaling row has run both ways with two
    Froude-matched seeds, then the twin rule's choice (``rows``: :func:`scaling_rows` of ``by``)."""
    score, missing = _twin_score(scaling_rows(by) if rows is None else rows)
    return FIXED if missing else twin_choice(score)


# a row is judged on the chosen twin once that many of its runs are read (two seeds: a row's outcome
# is never one seed's word against the other twin's); before that on the twin it has
JUDGE_SEEDS = 2


def judged(by, choice=None):
    """The runs each Table I row is judged on: ``(runs, twin, running)``.  ``runs`` maps a row's id
    to its read runs (:func:`_ready`) of one twin, ``twin`` the row to that twin's kind, ``running``
    lists the chosen twin's runs not judged (under way, or read in a row still short of its seeds).
    With the Froude-matched twin chosen, a row moves to it once JUDGE_SEEDS of its Froude-matched
    runs are read; repeats (F, G, N) follow their parent.  ``choice``: :func:`chosen_twin` of ``by``."""
    choice = chosen_twin(by) if choice is None else choice
    runs, twin, running = {}, {}, []
    for rid in sorted({k.removesuffix("_froude") for k in by}):
        fr = by.get(f"{rid}_froude", [])
        if choice == FROUDE and sum(_ready(r) for r in fr) >= JUDGE_SEEDS:
            runs[rid], twin[rid] = [r for r in fr if _ready(r)], FROUDE
            running += [r for r in fr if not _ready(r)]
        elif by.get(rid):
            runs[rid], twin[rid] = [r for r in by[rid] if _ready(r)], FIXED
            if choice == FROUDE:
                running += fr
        if not runs.get(rid):
            runs.pop(rid, None)
            twin.pop(rid, None)
    return runs, twin, running


def _scaling_reading(rows) -> list:
    """Per row, what the Froude-matched twin changes, and the twin rule chosen by the claims the
    rows touch (claim 1: the radial class as the paper's row; claim 4: bands formed) once every
    row of SCALING_ROWS has run both ways with two seeds."""
    paper = {t["id"]: t for t in table1()}
    out = []
    for rid in SCALING_ROWS:
        mine = [r for r in rows if r["run"] == rid]
        if not mine:
            continue
        parts = []
        for kind in (FIXED, FROUDE):
            xs = [r for r in mine if r["kind"] == kind]
            if xs:
                parts.append(f"{kind}: radial {', '.join(x['radial'] for x in xs)} (paper {paper[rid]['radial'] or 'none'}), "
                             f"S_r peak {np.mean([x['peak'] for x in xs]):.3f}, bands {', '.join(x['bands'] for x in xs)}, "
                             f"surface speed {np.mean([x['speed'] for x in xs]):.2f}")
        out.append(f"- **{rid}** (over {mine[0]['horizon']:.0f} revolutions): " + "; ".join(parts) + ".")
    score, missing = _twin_score(rows)
    tally = "; ".join(f"{k}: {v[0]} of {v[1]}" for k, v in score.items() if v[1])
    if missing:
        out += ["", f"**The twin rule is not chosen yet**: the rows {', '.join(missing)} have not run both ways with "
                f"two seeds. So far, the paper's radial class and the bands' forming, counted run by run: {tally}. "
                "Until every row is in, the study keeps the fixed-Ω twin."]
    else:
        out += ["", twin_rule(score, rows)]
    return out


def twin_rule(score, rows) -> str:
    """The twin for the rest of the study, from the claims the scaling rows touch (``score``: kind ->
    [runs as the paper, runs counted]).  Two twins whose misses differ by at most one run are not told
    apart by the claims (one run more or less as the paper is within what a second seed changes): the
    choice then rests on the physics, the Froude number that sets the drum's flow regime."""
    tally = "; ".join(f"{k}: {v[0]} of {v[1]}" for k, v in score.items() if v[1])
    miss, close = _misses(score)
    if close:
        speed = {k: np.mean([r["speed"] for r in rows if r["kind"] == k]) for k in miss}
        return (f"**The claims do not tell the two twins apart** (the paper's radial class and the bands' forming, "
                f"run by run: {tally}; misses {miss[FIXED]} and {miss[FROUDE]}, within what "
                "one more seed changes). **The twin for the rest of the study is the Froude-matched one, chosen by "
                "the physics**: Fr = Ω²D/2g sets a drum's flow regime (how fast the surface layer runs and how "
                "the bed cascades: here a mean surface speed of "
                f"{speed[FROUDE]:.2f} against {speed[FIXED]:.2f} at fixed Ω over the same "
                f"rows), the paper's runs lie at Fr {min(paper_froude()):.2f}-{max(paper_froude()):.2f}, and the fixed-Ω twins of the Ω = 0.1 rows run below "
                "every one of them. The rows already run at fixed Ω stay on the page as they are; the runs still "
                "to come (second seeds, continuations) are the Froude-matched twins' (`--twin froude`).")
    best = twin_choice(score)
    return (f"**The twin rule chosen by the claims these rows touch** (the paper's radial class and the "
            f"bands' forming, run by run): {tally}, so **{best}** is the twin for the rest of the study.")


def _twin_sentence(choice, twin) -> str:
    n = sum(k == FROUDE for k in twin.values())
    if choice != FROUDE:
        return "Every row is judged on its fixed-Ω twin (the twin rule is not chosen yet: 'What the twin's scaling changes')."
    return (f"The study's twin is the Froude-matched one (Ω × √2, `experiments/<RUN>_small_froude.toml`; chosen in "
            f"'What the twin's scaling changes'): a row is judged on it once {JUDGE_SEEDS} of its seeds are read "
            f"({n} of the {len(twin)} rows that ran), the others still on their fixed-Ω runs; column 'twin' says "
            "which, with its Ω.")


TABLE_HEAD = ("| run | twin (Ω) | L, D, fill, N (twin) | b, Ω, k_s, γ_s | start | paper: radial, bands | paper rev | "
              "jaxgran: radial (per seed) | S_r peak (rev) | S_r end − banded null | bands: initial → final (onset "
              "rev) | end zones: big fraction at z = 0, L / interior | rev | decided | seeds | CPU min | CPU h to "
              "the paper's length, one seed |")


def running_of(rid, running):
    """The runs still under way that are row ``rid``'s (repeats: their parent's seed)."""
    parent, seed = REPEATS.get(rid, (rid, None))
    return [r for r in running if r["meta"]["run"].removesuffix("_froude") == parent and not _ready(r)
            and (seed is None or r["meta"]["seed"] == seed)]


def main_table(table, by, twin, rows=None, running=()) -> list:
    """One line per Table I row (``rows``: only these ids), its runs as ``by`` holds them, on the
    twin ``twin`` names for the row; a row with none of them read shows the runs still under way."""
    L = [TABLE_HEAD, "|" + "---|" * TABLE_HEAD.count(" | ") + "---|"]
    for t in table:
        rid = t["id"]
        rs = by.get(rid, [])
        parent = REPEATS.get(rid, (rid,))[0]
        # repeats F, G, N are seeds of E and M
        if not rs and rid in REPEATS:
            rs = [r for r in by.get(parent, []) if r["meta"]["seed"] == REPEATS[rid][1]]
        if rows is not None and parent not in rows:
            continue
        oc = [outcome(r) for r in rs]
        geo = f"{t['L']}, {t['D']}, {t['fill']}, {rs[0]['meta']['n'] if rs else int(t['N']) // 8}"
        par = f"{t['b']}, {t['omega']}, {t['k_s']}, {t['gamma_s_all'] or '10/2'}"
        if not rs:
            now = running_of(rid, running)
            what = ("running: " + ", ".join(f"{r['meta']['run']} seed {r['meta']['seed']} at "
                                            f"{r['meta']['revolutions']:.0f} rev" for r in now)) if now else "not run"
            L.append(f"| {rid} | | {geo} | {par} | {t['initial']} | {t['radial'] or 'none'}, {t['axial_bands']} | "
                     f"{t['revolutions']} | {what} | | | | | | | | | |")
            continue
        kind = twin.get(parent, FIXED)
        tw = f"{'Froude' if kind == FROUDE else 'fixed Ω'} ({rs[0]['meta']['config']['scene']['omega']:.3f})"
        rad = ", ".join(x["radial"] for x in oc)
        peak = ", ".join(f"{x['peak']:.3f} ({x['peak_rev']:.0f})" for x in oc)
        rel = ", ".join(f"{x['end'] - x['reference']:+.3f}" for x in oc)
        bands = ", ".join(x["bands"] + (f" ({x['onset']:.0f})" if x["onset"] is not None and x["bands"] != "none"
                                        else "") for x in oc)
        ends = "; ".join(f"{x['ends']['late']['low']:.2f}, {x['ends']['late']['high']:.2f} / "
                         f"{x['ends']['late']['interior']:.2f}" if x.get("ends") else "–" for x in oc)
        rev = ", ".join(f"{r['meta']['revolutions']:.0f}" for r in rs)
        dec = ", ".join(_dec(x) for x in oc)
        cpu = sum(r["meta"]["wall_s"] for r in rs) / 60
        L.append(f"| {rid} | {tw} | {geo} | {par} | {t['initial']} | {t['radial'] or 'none'}, {t['axial_bands']} | "
                 f"{t['revolutions']} | {rad} | {peak} | {rel} | {bands} | {ends} | {rev} | {dec} | {len(rs)} | "
                 f"{cpu:.0f} | {_budget(rs, float(t['revolutions'])):.1f} |")
    return L


def write_page(data, page, experiments=None):
    data, page = Path(data), Path(page)
    runs = load(data)
    table = table1(Path(experiments) / "table1.csv" if experiments else None)
    by = by_run(runs)
    # every reading below is of the runs each row is judged on (the chosen twin's, once a row has its
    # seeds on it); the scaling section alone reads both twins side by side
    srows = scaling_rows(by)          # read once: the twin rule, the judged runs and the scaling section
    choice = chosen_twin(by, srows)
    jby, twin, running = judged(by, choice)
    outs = {rid: [outcome(r, table) for r in rs] for rid, rs in jby.items()}
    figs = Path(data)
    rel = lambda p: os.path.relpath(Path(p).resolve(), page.resolve().parent) if p else None   # noqa: E731
    f1 = rel(fig_spacetime(jby, table, figs / "spacetime_axial.png"))
    f2 = rel(fig_series(jby, figs / "segregation.png"))
    f3 = rel(fig_bands(jby, table, figs / "bands_log.png"))
    f6 = rel(fig_scaling(by, figs / "scaling.png"))
    f4 = rel(fig_end_states(jby, table, figs / "end_states.png"))
    sizes = by_run(load(data / "sizes")) if (data / "sizes" / "index.json").is_file() else {}
    f5 = rel(fig_sizes(by, sizes, figs / "sizes.png")) if sizes else None
    L = ["# Reproduction of Rapaport's Table I at laptop scale", "",
         f"Generated by `jaxgran reproduce --report` from the compact results in `{_rel_to_cwd(data)}/` "
         f"(regenerate without rerunning: `jaxgran reproduce --report --no-collect --data {_rel_to_cwd(data)} "
         f"--page {_rel_to_cwd(page)}`). "
         "Each run is the scaled-down twin of its Table I row (`experiments/<RUN>_small.toml`: D/2, L/2, "
         f"N/8), with the wall reading each configuration states ({wall_summary(runs)}; `docs/model.md`, "
         "'Wall readings'). " + _twin_sentence(choice, twin) + " "
         "Outcome rules: `jaxgran/outcomes.py` (the radial class from S_r(t) against a null that keeps the bands; "
         "bands from S_a against its shuffled-label level, counted on the interior with the end-cap zones apart; "
         "an outcome is marked decided or undecided by stated rules). **Most twins ran far fewer revolutions "
         "than the paper's runs (column 'rev'); the 'decided' column says which outcomes their length decides.**",
         "",
         ] + main_table(table, jby, twin, running=running)
    if running:
        L += ["", f"The chosen twin's runs not judged yet (a row moves to it once {JUDGE_SEEDS} of its seeds are read: "
              f"complete, or past {READY_REV:.0f} revolutions): " + "; ".join(
                  f"{_label_of(r['meta']['run'].removesuffix('_froude'), r['meta']['seed'])} "
                  f"({r['meta']['run']} seed {r['meta']['seed']}) at {r['meta']['revolutions']:.0f} revolutions, "
                  + (f"read ({_dec(outcome(r))}), its row waiting for another seed" if _ready(r) else "running")
                  for r in running) + "."]
    moved = sorted(rid for rid, k in twin.items() if k == FROUDE and by.get(rid))
    if moved:
        L += ["", f"The fixed-Ω twins of the rows now judged on the Froude-matched twin ({', '.join(moved)}), as they "
              "ran before the twin rule was chosen (read by the same rules, not judged):", ""]
        L += main_table(table, {rid: [r for r in by[rid] if _ready(r)] for rid in moved}, {}, rows=set(moved))
    L += ["", "Seeds: `s0` is the twin's own seed; F and G are E's seeds 1 and 2, N is M's seed 1. "
          "Spreads over seeds: " + "; ".join(
              f"{rid}: S_r peak {_spread([x['peak'] for x in oc], 3)}, S_a end {_spread([x['S_a_end'] for x in oc])}"
              for rid, oc in sorted(outs.items()) if len(oc) > 1 and rid in {t['id'] for t in table}) + ".", ""]
    L += ["How the columns read (`docs/model.md`, 'Outcome rules'): the radial class judges S_r's end against a "
          "null that keeps the bands (the labels shuffled within each axial slice of the last state) and the run's "
          "own late scatter; the band counts are read on the interior, the end zones (the two slices of 2.5 next to "
          "each cap) set apart and reported in their own column; the initial count is the highest count that held "
          f"for {O.ESTABLISHED_REV:g} revolutions after onset, the final count the running median at the end; a "
          "run is 'decided' by the stated rules of `jaxgran.outcomes.decided` (why, run by run, below). The budget "
          "column is one seed to the paper's revolutions at the speed these jobs ran (one core each).", ""]
    L += ["## Verdicts on the paper's central claims", ""]
    vs = verdicts(jby, outs, table)
    for k, text in CLAIMS.items():
        verdict, ev = vs.get(k, ("not run", "no run of this claim has been made yet"))
        L += [f"**Claim {k}. {text}.** Verdict: **{verdict}** (at twin scale and the revolutions run"
              f"{_decided_note(jby, outs, k)}). "
              f"Evidence: {ev}", ""]
    L += events_section(table, jby)
    L += decided_section(table, jby)
    L += end_zone_section(table, jby)
    L += scaling_section(by, f6, srows)
    L += size_section(by, sizes, f5)
    L += readings_section(data.parent, vs)
    L += ["## Where the study stands", ""]
    L += standing(table, jby, outs, vs, every=by, running=running)
    L += ["## Figures", ""]
    for title, f in (("Axial space-time plots in Table I order (first seed of each run)", f1),
                     ("S_a and S_r against revolutions, grouped by claim", f2),
                     ("Band count (interior, 10-revolution running median) against log(revolutions), one panel "
                      "per claim, the paper's initial and final counts as points", f3), ("End states", f4)):
        if f:
            L += [f"### {title}", "", f"![{title}]({f})", ""]
    io.write_text_atomic(page, "\n".join(L) + "\n", "the results page")
    return page


def main(out="runs/reproduce", data="docs/reproduction", page="docs/reproduction.md", collect=True,
         experiments=None, sizes_out="runs/sizes", force=False):
    # the folders this writes, checked before any work: a read-only one is one line here, not a
    # traceback after the collection
    for folder, what in ((Path(data), "--data"), (Path(page).parent, "--page's folder")):
        parent = io.unwritable(folder)
        if parent is not None:
            raise ConfigError(f"{what} {str(folder)!r} cannot be written ({parent} is read-only): choose another "
                              f"folder")
    if collect:
        keys = collect_(out, data, force=force)
        print(f"jaxgran report: {len(keys)} runs in {data}")
        if Path(sizes_out).is_dir():
            keys = collect_(sizes_out, Path(data) / "sizes", force=force)
            print(f"jaxgran report: {len(keys)} runs of other sizes in {Path(data) / 'sizes'}")
    p = write_page(data, page, experiments)
    print(f"jaxgran report: wrote {p}")


collect_ = collect
