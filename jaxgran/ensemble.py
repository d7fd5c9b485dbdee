"""Ensembles of seeds and parameter sweeps as one vmapped, sharded program.

    members = ensemble.members(cfg, seeds=4, grid={"params.gamma_s.bb": [2.0, 10.0]})
    ens = ensemble.Ensemble(cfg, members)          # settles every member as one batch
    ens.run(revolutions=5)                         # one program for all members
    ens.save("runs/sweep/ensemble.h5"); ensemble.plot("runs/sweep")

* Members share one scene structure (N, D, L, effects, dtype): parameters that change
  shapes (N, L, D, b, the initial fill) cannot share a program; :func:`members` groups
  them and :func:`cli` runs one group after another.
* Per-member data: its seed (initial positions, sizes, velocities) and its coefficients
  (``Params`` with a leading member axis, ``params_batched=True``).
* The member axis is sharded over every visible device with a ``NamedSharding`` on a 1-D
  mesh ``('members',)`` made with ``jax.make_mesh(..., axis_types=(AxisType.Auto,))``.
  XLA's partitioner then runs each device's members locally; the only cross-device
  traffic is the batch-wide "rebuild now?" decision (one boolean per step).  The same
  code uses 1 CPU, 8 GPUs, or several hosts after ``jax.distributed.initialize()``
  (docs/api.md).  The member count is padded up to a multiple of the device count with
  copies of the last member, which are dropped from the outputs.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import shutil
import math
import time
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp
from jax.sharding import NamedSharding, PartitionSpec as P

from . import config as C
from . import initial, io
from .driver import Simulation, chunk_length
from .measures import PROFILES, SERIES, append_record, make_measure
from .scene import ConfigError
from .precision import x64, x64_class
from .errors import check_interrupt

SHAPE_KEYS = {"scene.D", "scene.L", "scene.b", "scene.ends", "scene.dtype", "scene.dt", "scene.omega",
              "scene.skin", "scene.normal", "initial.fill", "initial.N", "initial.arrangement",
              "initial.big_fraction"}


def parse_grid(specs) -> dict:
    """``["params.gamma_s.bb=2,10", ...]`` -> {"params.gamma_s.bb": [2.0, 10.0], ...}."""
    grid = {}
    for s in specs or ():
        if "=" not in s:
            raise ConfigError(f"--grid {s!r}: expected KEY=V1,V2,... e.g. params.gamma_s.bb=2,10")
        k, vals = s.split("=", 1)
        k = k.strip()
        if k in grid:
            raise ConfigError(f"--grid {k} is given twice: give all its values once, e.g. --grid {k}=V1,V2,V3")
        grid[k] = [C.parse_value(v.strip()) for v in vals.split(",") if v.strip()]
        if not grid[k]:
            raise ConfigError(f"--grid {s!r}: no values")
        if len(set(map(repr, grid[k]))) < len(grid[k]):
            raise ConfigError(f"--grid {s!r}: a value is repeated (members would be identical)")
    return grid


def members(cfg: dict, seeds: int = 4, grid: dict = None, seed0: int = None):
    """List of (config, label dict) for every grid point x seed, validated up front."""
    if int(seeds) < 1:
        raise ConfigError(f"seeds = {seeds}: expected >= 1")
    grid = dict(grid or {})
    seed_axis = "initial.seed" in grid
    if seed_axis and int(seeds) != 1:
        # both would choose the seeds: the grid's values would be overwritten by the seed count's
        raise ConfigError(f"--grid initial.seed and --seeds {seeds} both choose the seeds: give the seeds as "
                          f"the grid's values with --seeds 1, or drop the grid axis")
    keys = list(grid)
    if "run.name" in grid:
        raise ConfigError("--grid run.name is not allowed: a sweep writes one folder of one name (--out); the "
                          "members are told apart by their labels")
    s0 = cfg["initial"]["seed"] if seed0 is None else seed0
    out = []
    for combo in itertools.product(*(grid[k] for k in keys)) if keys else [()]:
        sets = [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in zip(keys, combo)]
        for s in range(int(seeds)):
            extra = [] if seed_axis else [f"initial.seed={s0 + s}"]
            c = C.validate(C.apply_sets(cfg, sets + extra))
            label = dict(zip(keys, combo))
            label["initial.seed"] = c["initial"]["seed"]
            out.append((c, label))
    return out


def groups(mem):
    """Split members into groups that can share one compiled program (same scene,
    initial-state shapes and *resolved* sub-models; seeds and coefficients may differ).

    The sub-models are the members' named choices (``scene.history``, ``scene.damping``,
    ``wall.type``, ...), never inferred from a value: a grid through zero (``params.k_s=0,500``)
    runs both members with the restoring spring, one of them at zero stiffness, in one program;
    members whose named sub-models differ (``--grid scene.history=spring,none``) get programs
    of their own."""
    by = {}
    for c, lab in mem:
        ini = {k: v for k, v in c["initial"].items() if k != "seed"}
        # the scene's static Model (geometry, named sub-models, wall tables, ...), the initial-state
        # shapes, the run options that pick kernels, and the scene table itself
        # every [run] key but the name: a group runs with its first member's [run] (revolutions,
        # measure and snapshot intervals, settling, kernels), so members differing there are apart
        key = (C.scene_from(c).model, json.dumps({"scene": c["scene"], "initial": ini, "run": {
            k: v for k, v in c["run"].items() if k != "name"}}, sort_keys=True))
        by.setdefault(key, []).append((c, lab))
    return list(by.values())


def member_mesh():
    """A 1-D mesh over all visible devices for the member axis."""
    from jax.sharding import AxisType
    return jax.make_mesh((jax.device_count(),), ("members",), axis_types=(AxisType.Auto,))


def shard(tree, mesh):
    """Place every leaf's leading (member) axis across the mesh."""
    s = NamedSharding(mesh, P("members"))
    return jax.tree_util.tree_map(lambda a: jax.device_put(a, s), tree)


def stack_params(params_list):
    return jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(x) for x in a]), *params_list)


@x64_class
class Ensemble:
    """Members of one group (same shapes), run as one vmapped program."""

    def __init__(self, cfg: dict, mem, sharded: bool = True, log=print):
        if not mem:
            raise ConfigError("an ensemble needs at least one member")
        g = groups(mem)
        if len(g) != 1:
            raise ConfigError(f"these members need {len(g)} different programs (shape-changing keys "
                              f"among {sorted(SHAPE_KEYS)}): run them with ensemble.run_groups")
        self.cfg = mem[0][0]
        self.labels = [lab for _, lab in mem]
        self.cfgs = [c for c, _ in mem]
        self.B = len(mem)
        self.scene = C.scene_from(self.cfg)
        self.spr = C.steps_per_revolution(self.cfg)
        r = self.cfg["run"]
        self.chunk = max(1, int(round(r["measure_every"] * self.spr)))
        self.sim = Simulation(self.scene, chunk=self.chunk, kernel=self.cfg["run"]["kernel"],
                              neighbours=self.cfg["run"]["neighbours"])
        self.measure = jax.jit(jax.vmap(make_measure(self.scene)))
        self.mesh = member_mesh() if sharded else None
        ndev = self.mesh.devices.size if sharded else 1
        self.Bp = int(math.ceil(self.B / ndev) * ndev)
        self.params = stack_params([C.scene_from(c).params.astype(self.scene.jdtype) for c in self._padded(self.cfgs)])
        self.log = log
        self.state = None
        self.series = {k: [] for k in ("revolutions",) + SERIES}
        self.spacetime = {k: [] for k in PROFILES}
        self.wall_s = 0.0

    def _padded(self, xs):
        return list(xs) + [xs[-1]] * (self.Bp - len(xs))

    def _place(self, tree):
        return shard(tree, self.mesh) if self.mesh is not None else tree

    def settle(self):
        """Initial lattice states of every member, inflated and settled as one batch."""
        n = C.n_particles(self.cfg)
        inits = [initial.drum_initial(self.scene, n, seed=c["initial"]["seed"], arrangement=c["initial"]["arrangement"],
                                      big_number_fraction=None if c["initial"]["big_fraction"] < 0
                                      else c["initial"]["big_fraction"])
                 for c in self._padded(self.cfgs)]
        t0 = time.perf_counter()
        st = initial.settle(self.sim, inits, stages=self.cfg["run"]["settle_stages"], params=self._place(self.params),
                            place=self._place)
        self.log(f"jaxgran: {self.B} members x {n} particles settled in {time.perf_counter() - t0:.1f} s "
                 f"on {jax.device_count()} device(s)")
        self.state = st
        self._record()
        return st

    @property
    def revolutions(self) -> float:
        return int(np.max(np.asarray(self.state.step))) / self.spr

    def _record(self):
        m = jax.device_get(self.measure(self.state))
        self.series["revolutions"].append(self.revolutions)
        append_record(self.series, self.spacetime, m, pick=lambda a: a[: self.B])
        return m

    def run(self, revolutions: float = None, progress: bool = True, callback=None):
        from tqdm import tqdm
        if self.state is None:
            self.settle()
        rev = self.cfg["run"]["revolutions"] if revolutions is None else revolutions
        # ends at the configured step exactly, as a Run does: the last chunk is shorter when the
        # measuring interval does not divide the run (it used to run one interval more)
        total = max(1, int(round(rev * self.spr)))
        params = self._place(self.params)
        bar = tqdm(total=total, unit="rev", unit_scale=1.0 / self.spr, disable=not progress, mininterval=1.0,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} rev [{elapsed}<{remaining}{postfix}]")
        N = self.state.position.shape[1]
        done = int(np.max(np.asarray(self.state.step)))
        while done < total:
            check_interrupt()
            t0 = time.perf_counter()
            n = chunk_length(self.chunk, total - done)
            self.state = self.sim.run(self.state, n, params=params, params_batched=True)
            jax.block_until_ready(self.state.position)
            dt = time.perf_counter() - t0
            self.wall_s += dt
            done += n
            m = self._record()
            sa, sr = np.asarray(m["S_a"])[: self.B], np.asarray(m["S_r"])[: self.B]
            bar.set_postfix_str(f"{N * self.Bp * n / dt:,.0f} p-steps/s, S_a={sa.mean():.3f}"
                                f"±{sa.std():.3f}, S_r={sr.mean():.3f}±{sr.std():.3f}", refresh=False)
            bar.update(n)
            if callback:
                callback(self, m)
        bar.close()
        return self

    def series_arrays(self) -> dict:
        """The recorded series as arrays: ``revolutions`` (T,) and every measure (B, T)."""
        series = {"revolutions": np.asarray(self.series["revolutions"])}
        for k in SERIES:
            series[k] = np.stack(self.series[k], 1)
        return series

    def result(self) -> dict:
        """What the run made, as plain arrays with a leading member axis (what a worker sends back,
        :func:`merge` joins and :func:`save_result` writes): labels, series (B, T), space-time
        (B, T, n), the final states, wall seconds."""
        return dict(labels=list(self.labels), series=self.series_arrays(),
                    spacetime={k: np.stack(v, 1) for k, v in self.spacetime.items()},
                    state=jax.tree_util.tree_map(lambda a: np.asarray(a)[: self.B], self.state),
                    wall_s=self.wall_s, devices=jax.device_count())

    def save(self, path):
        """One HDF5 file with a leading member axis (series (B, T), space-time (B, T, n))."""
        return save_result(path, self.cfg, self.result())


def save_result(path, cfg, res):
    """The ensemble file of a result (:meth:`Ensemble.result`, or the :func:`merge` of the parts a
    group was split into)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    labels = res["labels"]
    keys = sorted({k for lab in labels for k in lab})
    members_tbl = {k.replace(".", "__"): np.asarray([lab.get(k) for lab in labels]) for k in keys}
    data = dict(attrs=dict(format=io.FORMAT, version=io.VERSION, kind="ensemble", config=C.dumps(cfg),
                           members=len(labels), member_labels=json.dumps(labels),
                           effects=",".join(C.scene_from(cfg).effects), devices=res["devices"],
                           wall_s=res["wall_s"], steps_per_revolution=C.steps_per_revolution(cfg),
                           parts=res.get("parts", 1)),
                particles={}, series=res["series"], spacetime=res["spacetime"], members=members_tbl,
                checkpoint=res["state"])
    io.write_atomic(path, data)
    return path


def merge(results) -> dict:
    """The parts of one group, run apart (:func:`run_parts`), as one result, members in order.  The
    parts must share their sampling (the same revolutions); wall_s is their sum (CPU-seconds of the
    parts, not the span)."""
    results = list(results)
    if len(results) == 1:
        return results[0]
    rev = results[0]["series"]["revolutions"]
    if any(r["series"]["revolutions"].shape != rev.shape or np.any(r["series"]["revolutions"] != rev)
           for r in results):
        raise ValueError("the parts of one ensemble were sampled at different revolutions")
    cat = lambda *xs: np.concatenate(xs, 0)   # noqa: E731
    series = {k: (rev if k == "revolutions" else cat(*[r["series"][k] for r in results])) for k in results[0]["series"]}
    return dict(labels=[lab for r in results for lab in r["labels"]], series=series,
                spacetime={k: cat(*[r["spacetime"][k] for r in results]) for k in results[0]["spacetime"]},
                state=jax.tree_util.tree_map(cat, *[r["state"] for r in results]),
                wall_s=float(sum(r["wall_s"] for r in results)), devices=results[0]["devices"], parts=len(results))


@dataclasses.dataclass(frozen=True)
class Parts:
    """How an ensemble's members are run: in parts of ``per_task`` members (None: each group whole),
    on the Dask scheduler at ``scheduler`` (None: here, one part after another).

    A member's trajectory depends on the others of its part through the part's shared rebuild
    decision (one rebuild for all when any member needs it): a matter of rounding at first, which the
    bed's chaos grows, so a member run in another part is another trajectory of the same ensemble
    (statistically the same, not the same numbers).  A sweep in parts of ``per_task`` is therefore
    bit-identical to the same sweep run here with the same ``per_task``, whichever workers ran it."""
    scheduler: str = None
    per_task: int = None

    def __post_init__(self):
        if self.per_task is not None and int(self.per_task) < 1:
            raise ConfigError(f"--members-per-task {self.per_task}: expected an integer >= 1")

    def split(self, mem):
        n = len(mem) if self.per_task is None else int(self.per_task)
        return [mem[k:k + n] for k in range(0, len(mem), n)]


@x64
def run_part(mem, revolutions=None, progress=False, log=None):
    """One part (members of one group) run as one vmapped :class:`Ensemble`: its :meth:`~Ensemble.result`.
    Importable by name, so that a Dask worker runs it as a task."""
    ens = Ensemble(mem[0][0], mem, log=log or (lambda *a: None))
    ens.run(revolutions, progress=progress)
    return ens.result()


def run_parts(parts_of_groups, revolutions=None, parts: Parts = Parts(), progress=True, log=print, what="sweep"):
    """Every group of ``parts_of_groups`` (a list of member lists, one per group) run in ``parts``;
    returns one merged result per group."""
    jobs = [(g, part) for g, mem in enumerate(parts_of_groups) for part in parts.split(mem)]
    if parts.scheduler:
        from .cluster import gather
        calls = []
        for _, part in jobs:
            ident = hashlib.sha256(json.dumps([[C.dumps(c), lab] for c, lab in part] + [revolutions], sort_keys=True,
                                              default=str).encode()).hexdigest()[:16]
            calls.append((f"jaxgran-{what}-{ident}", run_part, (part, revolutions)))

        def done(res, k, n):
            log(f"jaxgran {what}: part of {len(res['labels'])} members done [{k}/{n}]")

        out = gather(parts.scheduler, calls, what=f"jaxgran {what}: {len(calls)} parts of {sum(len(p) for _, p in jobs)} "
                     f"members", resume=f"nothing of the {what} was kept: run the same command again",
                     on_done=done, log=log)
    else:
        out = [run_part(part, revolutions, progress=progress, log=log) for _, part in jobs]
    return [merge([r for (g, _), r in zip(jobs, out) if g == gi]) for gi in range(len(parts_of_groups))]


def plot(path, out_dir=None):
    """Mean ± spread of S_a and S_r, band-count histogram, every member's axial space-time plot."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
    from .plots import CMAP
    path = Path(path)
    run = io.read_run(path, checkpoint=False)
    out_dir = Path(out_dir) if out_dir else path.parent
    labels = json.loads(run["attrs"]["member_labels"])
    s = run["series"]
    rev = s["revolutions"]
    files = []
    groups_ = {}
    for b, lab in enumerate(labels):
        key = ", ".join(f"{k.split('.')[-2] + '.' + k.split('.')[-1] if k.count('.') > 1 else k}={v}"
                        for k, v in lab.items() if k != "initial.seed") or "all"
        groups_.setdefault(key, []).append(b)
    fig = Figure(figsize=(7, 5.5), constrained_layout=True)
    axs = fig.subplots(2, 1, sharex=True)
    for key, idx in groups_.items():
        for ax, q in zip(axs, ("S_a", "S_r")):
            y = s[q][idx]
            mu, sd = y.mean(0), y.std(0)
            ln, = ax.plot(rev, mu, label=f"{key} ({len(idx)} seeds)")
            ax.fill_between(rev, mu - sd, mu + sd, color=ln.get_color(), alpha=0.25)
            ax.set_ylabel(f"${q[0]}_{q[2]}$ mean ± s.d.")
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("revolutions")
    f = out_dir / "ensemble_segregation.png"
    fig.savefig(f, dpi=110)
    files.append(f)

    fig = Figure(figsize=(5, 3.5), constrained_layout=True)
    ax = fig.subplots()
    last = s["bands"][:, -1]
    for key, idx in groups_.items():
        ax.hist(last[idx], bins=np.arange(-0.5, max(last.max(), 1) + 1.5), alpha=0.6, label=key)
    ax.set_xlabel("number of axial bands at the end")
    ax.set_ylabel("members")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    f = out_dir / "ensemble_bands.png"
    fig.savefig(f, dpi=110)
    files.append(f)

    ax_st = run["spacetime"]["axial"]
    B = ax_st.shape[0]
    cfg = __import__("tomllib").loads(run["attrs"]["config"])
    L = cfg["scene"]["L"]
    fig = Figure(figsize=(min(2.2 * B + 2, 25), 4), constrained_layout=True)
    axs = fig.subplots(1, B, sharey=True, squeeze=False)
    for b in range(B):
        im = axs[0, b].imshow(ax_st[b].astype(float), origin="lower", aspect="auto", cmap=CMAP, vmin=0, vmax=1,
                         extent=(0, L, rev[0], rev[-1] if rev[-1] > rev[0] else rev[0] + 1), interpolation="nearest")
        axs[0, b].set_title(", ".join(f"{k.split('.')[-1]}={v}" for k, v in labels[b].items()), fontsize=7)
        axs[0, b].set_xlabel("z")
    axs[0, 0].set_ylabel("revolutions")
    fig.colorbar(im, ax=axs, shrink=0.8, label="big-particle volume fraction")
    f = out_dir / "ensemble_spacetime_axial.png"
    fig.savefig(f, dpi=100)
    files.append(f)
    return files


def run_groups(cfg, mem, out_dir, revolutions=None, progress=True, log=print, parts: Parts = Parts()):
    """Every group of ``mem`` (:func:`groups`) run (in ``parts``) and written to ``out_dir`` with
    its plots: ``ensemble.h5``, or ``ensemble_<g>.h5`` per group."""
    out_dir = Path(out_dir)
    paths = []
    gs = groups(mem)
    for gi, (g, res) in enumerate(zip(gs, run_parts(gs, revolutions, parts, progress, log))):
        p = save_result(out_dir / (f"ensemble_{gi}.h5" if len(gs) > 1 else "ensemble.h5"), g[0][0], res)
        plot(p)
        paths.append(p)
        s = res["series"]
        log(f"jaxgran: group {gi}: {len(res['labels'])} members, final S_a = {np.mean(s['S_a'][:, -1]):.3f} ± "
            f"{np.std(s['S_a'][:, -1]):.3f}, S_r = {np.mean(s['S_r'][:, -1]):.3f} ± {np.std(s['S_r'][:, -1]):.3f}, "
            f"{res['wall_s']:.0f} s -> {p}")
    return paths


def cli(a):
    sets = list(a.set)
    if a.revolutions is not None:
        sets.append(f"run.revolutions={a.revolutions}")
    cfg = C.load(a.config, sets)
    grid = parse_grid(a.grid)
    mem = members(cfg, a.seeds, grid)
    out = Path(a.out) if a.out else Path("runs") / (cfg["run"]["name"] + "-sweep")
    from .io import check_output_folder, replace_folder
    check_output_folder(out)
    if out.exists() and any(out.iterdir()) and not a.force:
        raise ConfigError(f"output directory {str(out)!r} exists and is not empty: use --force or another --out")
    # the sweep is written into a staging folder that replaces ``out`` whole once it is done:
    # --force onto a run's folder used to replace config.toml and keep the old run.h5 beside it
    tmp = out.parent / f".{out.name}.sweep-new"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        (tmp / "config.toml").write_text(C.dumps(cfg))
        run_groups(cfg, mem, tmp, progress=not a.quiet, log=lambda m: print(m.replace(str(tmp), str(out))),
                   parts=Parts(a.scheduler, a.members_per_task))
    except OSError as e:     # a full disk or a file-size limit while writing the files or the plots
        shutil.rmtree(tmp, ignore_errors=True)
        raise ConfigError(f"{out}: could not write the sweep ({e.strerror or type(e).__name__}; a full disk?); "
                          f"nothing was replaced: run it again once there is room") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_folder(tmp, out)
    print(f"jaxgran: sweep written to {out}")
