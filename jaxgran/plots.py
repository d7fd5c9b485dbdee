"""Pictures of a run, in the paper's colour scheme (red big, blue small).

``make_all(run_dir)`` writes, next to ``run.h5``:

* ``spacetime_axial.png``  volume-weighted composition of slices normal to the axis
  against time (paper Figs. 1, 3, 8, 13);
* ``spacetime_radial.png`` composition of slices parallel to the free surface, by depth
  (paper Fig. 14);
* ``segregation.png``      S_a and S_r against revolutions, with their mixed-state levels
  (paper Figs. 5, 9);
* ``drum.png``             the last snapshot rendered as shaded spheres in depth order:
  the full drum obliquely with its outline, big only, small only, thin slices, the view
  along the axis with the end slices removed (paper Figs. 2, 4, 6, 7, 12);
* ``surface_profile.png``  surface profiles of big and small particles: particle centres,
  averaged along the axis, over up to 10 snapshots 6 revolutions apart (paper Fig. 15);
* ``tracking.png``         the big and small particles of one band at an early snapshot,
  shown then and at the last one, with the fractions still in the band (paper Figs. 10-11);
* ``bands.png``            band count against log(revolutions) (band coarsening);
* ``energy.png``           kinetic energy and dynamic angle of repose.

Figures are drawn on :class:`matplotlib.figure.Figure` objects directly, so importing this
module changes nothing in the caller's matplotlib (no backend switch, no pyplot state).
The paper's figure numbers: space-time plots Figs. 1, 3, 8, 13, 14; S_a and S_r Figs. 5, 9;
views of the drum Figs. 2, 4, 6, 7, 12; tracking Figs. 10, 11; surface profiles Fig. 15.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from . import io
from .measures import band_retention, surface_profiles
from .outcomes import smooth

BIG, SMALL = np.array([0.85, 0.12, 0.1]), np.array([0.12, 0.3, 0.9])
CMAP = LinearSegmentedColormap.from_list("small_big", [tuple(SMALL), (1, 1, 1), tuple(BIG)])
# an empty bin (no particle there: NaN) is drawn grey, never in the mixed colour: white is 50 % big
CMAP.set_bad((0.55, 0.55, 0.55))


def _cfg(run):
    return tomllib.loads(run["attrs"]["config"])


def spheres(ax, pos2, depth, radius, colour, light=(-0.45, 0.5), limits=None):
    """Draw spheres (projected centres ``pos2``) far-to-near with depth cueing and shading.

    Shading: each sphere is a stack of shrinking discs shifted toward the light and
    brightened, which reads as a lit sphere at any size; farther spheres are darker."""
    if len(pos2) == 0:
        ax.set_xticks([])
        ax.set_yticks([])
        if limits is not None:
            ax.set_xlim(limits[0], limits[1])
            ax.set_ylim(limits[2], limits[3])
        ax.set_aspect("equal")
        ax.text(0.5, 0.5, "none", transform=ax.transAxes, ha="center", va="center", color="0.5")
        return
    order = np.argsort(-depth)          # larger depth = farther, drawn first
    p, r, c, dz = pos2[order], radius[order], colour[order], depth[order]
    span = np.ptp(dz) if dz.size > 1 and np.ptp(dz) > 0 else 1.0
    fade = 0.5 + 0.5 * (1 - (dz - dz.min()) / span)[:, None]
    base = np.clip(c * fade, 0, 1)
    n = len(p)
    layers = [(1.0, 0.0, 0.0), (0.8, 0.12, 0.15), (0.55, 0.25, 0.35), (0.28, 0.36, 0.6)]
    offs, ws, cols = [], [], []
    for scale, shift, bright in layers:
        offs.append(p + np.array(light) * r[:, None] * shift)
        ws.append(2 * r * scale)
        cols.append(np.clip(base + bright * (1 - base) * fade, 0, 1))
    # interleave so that each sphere's layers are drawn together, in depth order
    P = np.stack(offs, 1).reshape(-1, 2)
    W = np.stack(ws, 1).reshape(-1)
    Ccol = np.stack(cols, 1).reshape(-1, 3)
    edge = np.zeros((n, len(layers), 4))
    edge[:, 0, 3] = 0.35
    ax.add_collection(EllipseCollection(W, W, 0, units="xy", offsets=P, offset_transform=ax.transData,
                                        facecolors=Ccol, edgecolors=edge.reshape(-1, 4), linewidths=0.25))
    if limits is None and n:
        lo, hi = (p - r[:, None]).min(0), (p + r[:, None]).max(0)
        limits = (lo[0], hi[0], lo[1], hi[1])
    if limits is not None:
        ax.set_xlim(limits[0], limits[1])
        ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _colours(species):
    big = species == species.max()
    return np.where(big[:, None], BIG, SMALL)


def _oblique(pos, elev=25.0, azim=-55.0):
    """Project onto a view plane: returns (2-D coordinates, depth)."""
    e, a = np.radians(elev), np.radians(azim)
    # view direction: from the camera to the scene; z (axis) runs left-right on screen
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    u = z * np.cos(a) + x * np.sin(a)
    depth0 = -z * np.sin(a) + x * np.cos(a)
    v = y * np.cos(e) + depth0 * np.sin(e)
    depth = depth0 * np.cos(e) - y * np.sin(e)
    return np.c_[u, v], depth


def _project(p, view):
    if view == "oblique":
        return _oblique(p)
    if view == "axis":       # looking along -z: x right, y up; nearer = larger z
        return p[:, :2], -p[:, 2]
    if view == "side":       # looking along -x: z right, y up
        return p[:, [2, 1]], -p[:, 0]
    raise ValueError(view)


def _end_rings(R, L, n=60):
    """Points on the drum's two end circles (for view extents)."""
    return np.array([[R * np.cos(a), R * np.sin(a), zz] for a in np.linspace(0, 2 * np.pi, n) for zz in (0, L)])


def render(ax, pos, diam, species, mask=None, view="oblique", title="", R=None, L=None):
    """Render the particles in ``mask`` (limits from all particles, so panels align)."""
    m = np.ones(len(pos), bool) if mask is None else mask
    xy_all, _ = _project(pos, view)
    ext = xy_all
    if R is not None and view == "oblique" and L is not None:
        ring = _end_rings(R, L)
        ext = np.r_[xy_all, _project(ring, view)[0]]
    pad = 0.5 * diam.max()
    lim = (ext[:, 0].min() - pad, ext[:, 0].max() + pad, ext[:, 1].min() - pad, ext[:, 1].max() + pad)
    if R is not None and view == "axis":
        lim = (-R - 0.5, R + 0.5, -R - 0.5, R + 0.5)
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(R * np.cos(t), R * np.sin(t), color="0.5", lw=0.8)
    xy, depth = xy_all[m], _project(pos[m], view)[1]
    spheres(ax, xy, depth, 0.5 * diam[m], _colours(species)[m], limits=lim)
    ax.set_title(title, fontsize=9)


def _time_extent(rev, n):
    r0, r1 = (float(rev[0]), float(rev[-1])) if len(rev) > 1 else (0.0, 1.0)
    return r0, r1 if r1 > r0 else r0 + 1


def plot_spacetime(run, kind, path):
    st = run["spacetime"][kind]
    rev = run["series"]["revolutions"]
    cfg = _cfg(run)
    L = cfg["scene"]["L"]
    fig = Figure(figsize=(8, 4.5) if kind == "axial" else (5, 5), constrained_layout=True)
    ax = fig.subplots()
    t0, t1 = _time_extent(rev, len(st))
    if kind == "axial":
        ext, xl = (0, L, t0, t1), "axial position z"
    else:
        filled = np.nonzero(np.any(np.isfinite(np.asarray(st, float)), axis=0))[0]
        st = st[:, : (filled.max() + 1 if filled.size else st.shape[1])]   # drop depths the bed never reaches
        ext, xl = (0, st.shape[1] * 2.5, t0, t1), "depth below the free surface (MD length units)"
    im = ax.imshow(np.asarray(st, float), origin="lower", aspect="auto", extent=ext, cmap=CMAP, vmin=0, vmax=1,
                   interpolation="nearest")
    ax.set_xlabel(xl)
    ax.set_ylabel("revolutions")
    ax.set_title(f"{'axial' if kind == 'axial' else 'radial'} space-time plot (red big, blue small"
                 + (", grey: no particle at that depth" if kind != "axial" and np.isnan(np.asarray(st, float)).any()
                    else "") + ")", fontsize=10)
    fig.colorbar(im, ax=ax, label="big-particle volume fraction")
    fig.savefig(path, dpi=110)


def _series_panels(run, path, panels):
    """Stacked time-series panels: ``panels`` = [(ylabel, [(key, label or None), ...], zero_line)]."""
    s = run["series"]
    fig = Figure(figsize=(7, 2.5 * len(panels)), constrained_layout=True)
    axs = fig.subplots(len(panels), 1, sharex=True)
    for ax, (ylabel, curves, zero) in zip(np.atleast_1d(axs), panels):
        for key, label in curves:
            if key not in s:
                continue
            style = {"color": "k"} if not label else ({"color": "0.5", "ls": ":"} if "mixed" in label else {})
            ax.plot(s["revolutions"], s[key], label=label, **style)
        if zero:
            ax.axhline(0, color="0.6", lw=0.8)
        if any(lab for _, lab in curves):
            ax.legend(fontsize=8)
        ax.set_ylabel(ylabel)
    np.atleast_1d(axs)[-1].set_xlabel("revolutions")
    fig.savefig(path, dpi=110)


def plot_segregation(run, path):
    if not np.any(np.isfinite(np.asarray(run["series"]["S_a"], float))):
        return False           # one species only: nothing to plot
    _series_panels(run, path, [("$S_a$ (axial)", [("S_a", "S_a"), ("S_a_mixed", "mixed level")], False),
                               ("$S_r$ (radial)", [("S_r", "S_r"), ("S_r_mixed", "mixed level")], True)])


def plot_bands(run, path):
    """Band count against log(revolutions): band coarsening."""
    s = run["series"]
    rev, n = np.asarray(s["revolutions"], float), np.asarray(s["bands"], float)
    ok = (rev > 0) & (n >= 0)
    if ok.sum() < 2:
        return False
    fig = Figure(figsize=(6, 3.5), constrained_layout=True)
    ax = fig.subplots()
    ax.plot(rev[ok], n[ok], color="0.75", lw=0.6, label="each record")
    ax.plot(rev[ok], smooth(rev[ok], n[ok], width=4.0), color="k", label="4-revolution mean")
    ax.set_xscale("log")
    ax.set_xlabel("revolutions (log scale)")
    ax.set_ylabel("band count")
    from matplotlib.ticker import MaxNLocator
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def plot_energy(run, path):
    _series_panels(run, path, [("kinetic energy", [("kinetic", "translational"), ("kinetic_rot", "rotational")], False),
                               ("dynamic angle of repose (deg)", [("repose_deg", None)], False)])


def plot_surface(run, path, n_configs=10, spacing=6.0):
    """Surface profiles of big and small particles (paper Fig. 15): per x column, the highest
    particle centre of each kind, median along the axis, averaged over up to ``n_configs``
    snapshots ``spacing`` revolutions apart (the last ones); falls back to the recorded
    profiles of the second half of the run when there are too few snapshots."""
    import warnings
    import jax.numpy as jnp
    cfg = _cfg(run)
    R, L = cfg["scene"]["D"] / 2, cfg["scene"]["L"]
    sn = run["snapshots"]
    revs = np.asarray(sn.get("revolutions", []), float)
    picks = []
    for k in range(len(revs) - 1, -1, -1):
        if not picks or revs[picks[-1]] - revs[k] >= spacing - 1e-6:
            picks.append(k)
        if len(picks) == n_configs:
            break
    d = np.asarray(run["particles"]["diameter"], float)
    sp = np.asarray(run["particles"]["species"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # columns no particle of a kind reached
        if len(picks) >= 2:
            prof = [surface_profiles(jnp.asarray(sn["position"][k]), jnp.asarray(d), jnp.asarray(sp), R, L=L)
                    for k in picks]
            hb = np.nanmean([np.asarray(p[0], float) for p in prof], axis=0)
            hs = np.nanmean([np.asarray(p[1], float) for p in prof], axis=0)
            what = (f"{len(picks)} snapshots {spacing:g} revolutions apart, {revs[picks[-1]]:.0f}-"
                    f"{revs[picks[0]]:.0f} rev")
        else:
            st = run["spacetime"]
            T = len(st["surface_big"])
            sl = slice(T // 2, None) if T > 4 else slice(None)
            hb = np.nanmean(np.asarray(st["surface_big"], float)[sl], axis=0)
            hs = np.nanmean(np.asarray(st["surface_small"], float)[sl], axis=0)
            what = "recorded profiles, second half of the run"
    x = -R + (np.arange(hb.shape[0]) + 0.5) * (2 * R / hb.shape[0])
    fig = Figure(figsize=(6, 4.2), constrained_layout=True)
    ax = fig.subplots()
    ax.plot(x, hb, color=BIG, label="big")
    ax.plot(x, hs, color=SMALL, label="small")
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(R * np.cos(t), R * np.sin(t), color="0.6", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("height y of the highest particle centre")
    ax.set_title(f"surface profiles ({what})", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def _outline(ax, R, L, view, periodic):
    """The drum's outline in an oblique or side view (ends as ellipses, the two silhouette lines)."""
    t = np.linspace(0, 2 * np.pi, 120)
    for z in (0.0, L):
        ring = np.c_[R * np.cos(t), R * np.sin(t), np.full_like(t, z)]
        xy, _ = _project(ring, view)
        ax.plot(xy[:, 0], xy[:, 1], color="0.55", lw=0.7, ls=":" if periodic else "-")
    for a in (0.0, np.pi / 2, np.pi, 1.5 * np.pi):
        line = np.array([[R * np.cos(a), R * np.sin(a), 0.0], [R * np.cos(a), R * np.sin(a), L]])
        xy, _ = _project(line, view)
        ax.plot(xy[:, 0], xy[:, 1], color="0.8", lw=0.5)


def _legend(fig):
    fig.legend(handles=[Line2D([], [], marker="o", ls="", color=BIG, label="big particles"),
                        Line2D([], [], marker="o", ls="", color=SMALL, label="small particles")],
               loc="outside lower center", fontsize=9, frameon=False, ncol=2)


def plot_drum(run, path, k=-1):
    sn = run["snapshots"]
    pos = np.asarray(sn["position"][k], float)
    d = np.asarray(run["particles"]["diameter"], float)
    sp = np.asarray(run["particles"]["species"])
    cfg = _cfg(run)
    L = cfg["scene"]["L"]
    R = cfg["scene"]["D"] / 2
    periodic = cfg["scene"]["ends"] == "periodic"
    big = sp == sp.max()
    z = np.mod(pos[:, 2], L) if periodic else pos[:, 2]
    pos = np.c_[pos[:, :2], z]
    # panel widths from the projected extents, so that no column is left half empty
    xy, _ = _project(np.c_[pos[:, :2], z], "oblique")
    ring = _end_rings(R, L)
    xr, _ = _project(ring, "oblique")
    ext = np.r_[xy, xr]
    w_o = np.ptp(ext[:, 0]) / max(np.ptp(ext[:, 1]), 1e-9)
    row_h = 2.7
    fig = Figure(figsize=(row_h * (w_o + 1.0) + 0.6, 3 * row_h + 0.9), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, width_ratios=(w_o, 1.0))
    t = float(sn["revolutions"][k])
    for row, (mask, title) in enumerate(((None, f"full drum, {t:.1f} revolutions"),
                                         (big, "big particles only"), (~big, "small particles only"))):
        ax = fig.add_subplot(gs[row, 0])
        render(ax, pos, d, sp, mask=mask, title=title, R=R, L=L)
        _outline(ax, R, L, "oblique", periodic)
    w = 2.0
    second = (L / 4, "thin slice at a quarter of the length") if periodic else \
        (min(3.0, L / 4), "thin slice near an end cap")
    for row, (zc, title) in enumerate(((L / 2, "thin slice at the middle"), second)):
        render(fig.add_subplot(gs[row, 1]), pos, d, sp, mask=np.abs(z - zc) < w / 2, view="axis", title=title, R=R)
    cut = 0.0 if periodic else min(5.0, L / 6)
    render(fig.add_subplot(gs[2, 1]), pos, d, sp, mask=(z > cut) & (z < L - cut), view="axis",
           title="along the axis" + ("" if periodic else ", end slices removed"), R=R)
    _legend(fig)
    fig.savefig(path, dpi=100)


def plot_tracking(run, path, k0=None, k1=-1):
    """The big and the small particles inside one axial band at snapshot ``k0``, drawn then
    and at ``k1`` (paper Figs. 10-11), with the fraction of each still inside the band's z
    range at ``k1`` (the paper: small particles leave a band of big ones more readily than
    the converse).  Returns the retention fractions."""
    sn = run["snapshots"]
    K = len(sn["revolutions"])
    if K < 2:
        return False
    k0 = (K // 3) if k0 is None else k0
    cfg = _cfg(run)
    L = cfg["scene"]["L"]
    periodic = cfg["scene"]["ends"] == "periodic"
    d = np.asarray(run["particles"]["diameter"], float)
    sp = np.asarray(run["particles"]["species"])
    big = sp == sp.max()
    p0 = np.asarray(sn["position"][k0], float)
    z0 = np.mod(p0[:, 2], L) if periodic else p0[:, 2]
    # the band: a window of width L/6 around the densest z of the big particles
    hist, edges = np.histogram(z0[big], bins=max(int(L / 2.5), 1), range=(0, L))
    zc = 0.5 * (edges[np.argmax(hist)] + edges[np.argmax(hist) + 1])
    p1 = np.asarray(sn["position"][k1], float)
    ret = band_retention(z0, p1[:, 2], zc, L / 12, L, periodic)
    sel = np.abs(z0 - zc) < L / 12
    fb, fs = float(np.mean(ret[sel & big])) if np.any(sel & big) else np.nan, \
        float(np.mean(ret[sel & ~big])) if np.any(sel & ~big) else np.nan
    ymin, ymax = p0[:, 1].min() - 1, p0[:, 1].max() + 1
    col_w = 5.5
    panel_h = col_w * (ymax - ymin) / (L + 2)            # equal aspect: no empty bands between rows
    fig = Figure(figsize=(2 * col_w + 0.4, 2 * panel_h + 1.9), constrained_layout=True)
    axs = fig.subplots(2, 2, sharex=True, sharey=True)
    for col, (kind, m) in enumerate((("big", big), ("small", ~big))):
        for row, k in enumerate((k0, k1)):
            ax = axs[row, col]
            p = np.asarray(sn["position"][k], float)
            p = np.c_[p[:, :2], np.mod(p[:, 2], L)] if periodic else p
            render(ax, p, d, sp, mask=sel & m, view="side",
                   title=f"{int((sel & m).sum())} {kind} particles of the band at "
                         f"{float(sn['revolutions'][k0]):.0f} rev, seen at {float(sn['revolutions'][k]):.0f} rev")
            ax.set_xlim(-1, L + 1)
            ax.set_ylim(ymin, ymax)
            ax.axvspan(zc - L / 12, zc + L / 12, color="0.9", zorder=-1)
            ax.set_xticks(np.linspace(0, L, 5))
            ax.set_yticks([])
            if row == 1:
                ax.set_xlabel("axial position z")
    fig.suptitle(f"still in the band (shaded) at {float(sn['revolutions'][k1]):.0f} rev: "
                 f"{100 * fb:.0f} % of its big, {100 * fs:.0f} % of its small particles", fontsize=10)
    fig.savefig(path, dpi=100)
    return dict(big=fb, small=fs)


def make_all(run_dir) -> list:
    """Write every picture of the run in ``run_dir``; returns the files written.

    Each picture is written to a temporary file and renamed, so a full disk leaves no
    truncated PNG (it raises :class:`~jaxgran.io.RunFileError` naming the picture)."""
    import os
    run_dir = Path(run_dir)
    run = io.read_run(run_dir / "run.h5", checkpoint=False)
    out = []
    todo = [(f"spacetime_{kind}", (lambda kind: lambda r, p: plot_spacetime(r, kind, p))(kind))
            for kind in ("axial", "radial")]
    todo += [("segregation", plot_segregation), ("bands", plot_bands), ("energy", plot_energy),
             ("surface_profile", plot_surface), ("drum", plot_drum), ("tracking", plot_tracking)]
    for name, fn in todo:
        p = run_dir / f"{name}.png"
        tmp = run_dir / f".{name}.tmp.png"
        try:
            drawn = fn(run, tmp)
            if drawn is not False and tmp.exists():
                os.replace(tmp, p)
                out.append(p)
        except OSError as e:
            raise io.RunFileError(f"{p}: could not write the picture ({type(e).__name__}: {e}; is the disk "
                                  f"full?); no partial file is left") from None
        finally:
            if tmp.exists():
                tmp.unlink()
    return out
