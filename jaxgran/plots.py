"""Pictures of a run, in the paper's colour scheme (red big, blue small).

``make_all(run_dir)`` writes, next to ``run.h5``:

* ``spacetime_axial.png``  volume-weighted composition of slices normal to the axis
  against time (paper Figs. 3, 5, 8);
* ``spacetime_radial.png`` composition of slices parallel to the free surface, by depth
  (paper Fig. 4);
* ``segregation.png``      S_a and S_r against revolutions (paper Figs. 2, 6, 7);
* ``drum.png``             the last snapshot rendered as shaded spheres in depth order:
  the full drum obliquely, big only, small only, thin slices at the middle and near an
  end, the view along the axis with the end slices removed (paper Figs. 1, 9, 12, 13);
* ``surface_profile.png``  time-averaged surface height of big and small particles;
* ``tracking.png``         particles chosen in one band at an early time, shown then and
  at the last snapshot (paper Figs. 10-11);
* ``energy.png``           kinetic energy and dynamic angle of repose.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

from . import io  # noqa: E402

BIG, SMALL = np.array([0.85, 0.12, 0.1]), np.array([0.12, 0.3, 0.9])
CMAP = LinearSegmentedColormap.from_list("small_big", [tuple(SMALL), (1, 1, 1), tuple(BIG)])


def _cfg(run):
    return tomllib.loads(run["attrs"]["config"])


def spheres(ax, pos2, depth, radius, colour, light=(-0.45, 0.5), limits=None):
    """Draw spheres (projected centres ``pos2``) far-to-near with depth cueing and shading.

    Shading: each sphere is a stack of shrinking discs shifted toward the light and
    brightened, which reads as a lit sphere at any size; farther spheres are darker."""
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


def render(ax, pos, diam, species, mask=None, view="oblique", title="", R=None):
    """Render the particles in ``mask`` (limits from all particles, so panels align)."""
    m = np.ones(len(pos), bool) if mask is None else mask
    xy_all, _ = _project(pos, view)
    pad = 0.5 * diam.max()
    lim = (xy_all[:, 0].min() - pad, xy_all[:, 0].max() + pad, xy_all[:, 1].min() - pad, xy_all[:, 1].max() + pad)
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
    fig, ax = plt.subplots(figsize=(8, 4.5) if kind == "axial" else (5, 5))
    t0, t1 = _time_extent(rev, len(st))
    if kind == "axial":
        ext, xl = (0, L, t0, t1), "axial position z"
    else:
        filled = np.nonzero(np.any(np.isfinite(np.asarray(st, float)), axis=0))[0]
        st = st[:, : (filled.max() + 1 if filled.size else st.shape[1])]   # drop depths the bed never reaches
        ext, xl = (0, st.shape[1] * 2.5, t0, t1), "depth below the free surface"
    im = ax.imshow(np.asarray(st, float), origin="lower", aspect="auto", extent=ext, cmap=CMAP, vmin=0, vmax=1,
                   interpolation="nearest")
    ax.set_xlabel(xl)
    ax.set_ylabel("revolutions")
    ax.set_title(f"{'axial' if kind == 'axial' else 'radial'} space-time plot (red big, blue small)", fontsize=10)
    fig.colorbar(im, ax=ax, label="big-particle volume fraction")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _series_panels(run, path, panels):
    """Stacked time-series panels: ``panels`` = [(ylabel, [(key, label or None), ...], zero_line)]."""
    s = run["series"]
    fig, axs = plt.subplots(len(panels), 1, figsize=(7, 2.5 * len(panels)), sharex=True)
    for ax, (ylabel, curves, zero) in zip(np.atleast_1d(axs), panels):
        for key, label in curves:
            ax.plot(s["revolutions"], s[key], label=label, **({} if label else {"color": "k"}))
        if zero:
            ax.axhline(0, color="0.6", lw=0.8)
        if any(lab for _, lab in curves):
            ax.legend(fontsize=8)
        ax.set_ylabel(ylabel)
    np.atleast_1d(axs)[-1].set_xlabel("revolutions")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_segregation(run, path):
    _series_panels(run, path, [("$S_a$ (axial)", [("S_a", None)], False),
                               ("$S_r$ (radial)", [("S_r", None)], True)])


def plot_energy(run, path):
    _series_panels(run, path, [("kinetic energy", [("kinetic", "translational"), ("kinetic_rot", "rotational")], False),
                               ("dynamic angle of repose (deg)", [("repose_deg", None)], False)])


def plot_surface(run, path):
    st = run["spacetime"]
    cfg = _cfg(run)
    R = cfg["scene"]["D"] / 2
    T = len(st["surface_big"])
    sl = slice(T // 2, None) if T > 4 else slice(None)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # columns no particle of a kind reached
        hb = np.nanmean(np.asarray(st["surface_big"], float)[sl], axis=0)
        hs = np.nanmean(np.asarray(st["surface_small"], float)[sl], axis=0)
    x = -R + (np.arange(hb.shape[0]) + 0.5) * (2 * R / hb.shape[0])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, hb, color=BIG, label="big")
    ax.plot(x, hs, color=SMALL, label="small")
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(R * np.cos(t), R * np.sin(t), color="0.6", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("surface height y")
    ax.set_title("time-averaged surface profile (second half of the run)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_drum(run, path, k=-1):
    sn = run["snapshots"]
    pos = np.asarray(sn["position"][k], float)
    d = np.asarray(run["particles"]["diameter"], float)
    sp = np.asarray(run["particles"]["species"])
    cfg = _cfg(run)
    L = cfg["scene"]["L"]
    R = cfg["scene"]["D"] / 2
    big = sp == sp.max()
    z = np.mod(pos[:, 2], L) if cfg["scene"]["ends"] == "periodic" else pos[:, 2]
    pos = np.c_[pos[:, :2], z]
    fig = plt.figure(figsize=(13, 9))
    gs = fig.add_gridspec(3, 3, width_ratios=(1.6, 1.6, 1))
    t = float(sn["revolutions"][k])
    render(fig.add_subplot(gs[0, :2]), pos, d, sp, title=f"full drum, {t:.1f} revolutions")
    render(fig.add_subplot(gs[1, :2]), pos, d, sp, mask=big, title="big particles only")
    render(fig.add_subplot(gs[2, :2]), pos, d, sp, mask=~big, title="small particles only")
    w = 2.0
    render(fig.add_subplot(gs[0, 2]), pos, d, sp, mask=np.abs(z - L / 2) < w / 2, view="axis",
           title="thin slice at the middle", R=R)
    render(fig.add_subplot(gs[1, 2]), pos, d, sp, mask=np.abs(z - min(3.0, L / 4)) < w / 2, view="axis",
           title="thin slice near an end", R=R)
    cut = min(5.0, L / 6)
    render(fig.add_subplot(gs[2, 2]), pos, d, sp, mask=(z > cut) & (z < L - cut), view="axis",
           title="along the axis, end slices removed", R=R)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_tracking(run, path, k0=None, k1=-1, species="big"):
    """Particles of one species inside the most populated axial band at snapshot ``k0``,
    drawn at ``k0`` and at ``k1`` (paper Figs. 10-11)."""
    sn = run["snapshots"]
    K = len(sn["revolutions"])
    if K < 2:
        return None
    k0 = (K // 3) if k0 is None else k0
    cfg = _cfg(run)
    L = cfg["scene"]["L"]
    d = np.asarray(run["particles"]["diameter"], float)
    sp = np.asarray(run["particles"]["species"])
    want = sp == (sp.max() if species == "big" else 0)
    p0 = np.asarray(sn["position"][k0], float)
    z0 = np.mod(p0[:, 2], L)
    # the band: a window of width L/6 around the densest z of the chosen species
    hist, edges = np.histogram(z0[want], bins=max(int(L / 2.5), 1), range=(0, L))
    zc = 0.5 * (edges[np.argmax(hist)] + edges[np.argmax(hist) + 1])
    sel = want & (np.abs(z0 - zc) < L / 12)
    fig, axs = plt.subplots(2, 1, figsize=(10, 6))
    for ax, k in zip(axs, (k0, k1)):
        p = np.asarray(sn["position"][k], float)
        p = np.c_[p[:, :2], np.mod(p[:, 2], L)] if cfg["scene"]["ends"] == "periodic" else p
        render(ax, p, d, sp, mask=sel, view="side",
               title=f"{sel.sum()} {species} particles chosen at {float(sn['revolutions'][k0]):.1f} rev, "
                     f"seen at {float(sn['revolutions'][k]):.1f} rev")
        ax.set_xlim(-1, L + 1)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return sel


def make_all(run_dir) -> list:
    run_dir = Path(run_dir)
    run = io.read_run(run_dir / "run.h5", checkpoint=False)
    out = []
    for kind in ("axial", "radial"):
        p = run_dir / f"spacetime_{kind}.png"
        plot_spacetime(run, kind, p)
        out.append(p)
    for name, fn in (("segregation", plot_segregation), ("energy", plot_energy), ("surface_profile", plot_surface),
                     ("drum", plot_drum), ("tracking", plot_tracking)):
        p = run_dir / f"{name}.png"
        if fn(run, p) is not False and p.exists():
            out.append(p)
    return out
