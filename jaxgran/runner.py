"""Drum runs: initial state, settling, the measured run, checkpoints and resume.

The notebook API::

    cfg = jaxgran.config.load("experiments/E_small.toml")        # or config.load() for the small default
    run = jaxgran.Run.create(cfg, "runs/E", force=True)
    run.execute(callback=lambda r, m: print(r.revolutions, m["S_r"]))
    data = jaxgran.io.read_run("runs/E")                         # series, space-time, snapshots
    jaxgran.plots.make_all("runs/E")

A run advances in chunks of ``measure_every`` revolutions (one compiled scan
per chunk); after each chunk the measures are computed on the device and
appended, every ``snapshot_every`` a snapshot is kept, and every
``checkpoint_every`` the whole run file is rewritten atomically (io.py).
Resuming reads the checkpoint, restores the exact capacities (so the compiled
program and the pair order are the same) and goes on: the resumed run is
bit-for-bit the uninterrupted one on the same machine.
"""
from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import jax

from . import config as C
from . import __version__, initial, io, native
from .driver import Simulation, SimulationError, chunk_length
from .measures import PROFILES, SERIES, append_record, make_measure
from .neighbours import Capacity
from .scene import ConfigError
from .precision import x64_class
from .errors import check_interrupt


@x64_class
class Run:
    """A drum run bound to an output directory."""

    def __init__(self, cfg: dict, out: Path):
        self.cfg = cfg
        self.out = Path(out)
        self.scene = C.scene_from(cfg)
        spr = C.steps_per_revolution(cfg)
        r = cfg["run"]
        self.spr = spr
        self.chunk = max(1, int(round(r["measure_every"] * spr)))
        self.snap_every = max(1, int(round(r["snapshot_every"] / r["measure_every"])))
        self.ckpt_every = max(1, int(round(r["checkpoint_every"] / r["measure_every"])))
        self.total_steps = self.steps_for(r["revolutions"])
        self.sim = Simulation(self.scene, chunk=self.chunk, kernel=r["kernel"], neighbours=r["neighbours"])
        self.measure = make_measure(self.scene)
        self.state = None
        self.series = {k: [] for k in ("revolutions", "step", "wall_s") + SERIES}
        self.spacetime = {k: [] for k in PROFILES}
        # the times of the snapshots; their arrays are written to snapshots/NNNNNN.h5 once
        self.snapshots = {k: [] for k in ("revolutions", "step")}
        self._pending = []
        self._snap_written = 0
        self._rows_written = 0     # series rows already in records/ segments
        self._segments = 0
        self.particles = {}
        self.wall_s = 0.0
        # the run's identity, stamped on run.h5 and every file it counts (jaxgran.io.RUN_ID); a run
        # opened from a file of a layout without one keeps none
        self.run_id = None

    def steps_for(self, revolutions: float) -> int:
        """Steps of a run of ``revolutions``: it ends at that step exactly (the last chunk
        is shorter when the measurement interval does not divide the run)."""
        return max(1, int(round(revolutions * self.spr)))

    # ---------------------------------------------------------------- create
    @classmethod
    def create(cls, cfg: dict, out, force: bool = False, log=print) -> "Run":
        """Validate, prepare ``out`` (refusing to overwrite without ``force``), build and
        settle the initial state, record t = 0 and write the first checkpoint.

        The run is built in a hidden sibling folder (``.NAME.new``) that replaces ``out``
        only once its first checkpoint is on disk: a run that fails or is killed while
        settling leaves the old results (``--force``) untouched and nothing to resume, and
        running the same command again starts it afresh."""
        out = Path(out)
        io.check_output_folder(out)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"output {str(out)!r} is a file: expected a directory (use another --out)")
        run = cls(cfg, out)
        n = C.n_particles(cfg)
        ini = cfg["initial"]
        fb = None if ini["big_fraction"] < 0 else ini["big_fraction"]
        init = initial.drum_initial(run.scene, n, seed=ini["seed"], big_number_fraction=fb,
                                    arrangement=ini["arrangement"])        # raises if N does not fit
        if out.exists() and any(out.iterdir()) and not force:
            raise ConfigError(f"output directory {str(out)!r} exists and is not empty: "
                              f"use --force to overwrite it, or another --out")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            run._lock = io.lock_run(out)
            tmp = io.staging(out)
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir()
        except OSError as e:
            raise ConfigError(f"output directory {str(out)!r} cannot be written ({e.strerror or e}): "
                              f"choose another --out") from None
        run.out = tmp
        run.run_id = os.urandom(16).hex()
        if init.species.min() == init.species.max():
            log(f"jaxgran: warning: only one species ({'big' if init.species[0] else 'small'}) in this bed: "
                f"S_a, S_r and the band count are undefined (NaN) and are not plotted")
        log(f"jaxgran: {n} particles, D = {cfg['scene']['D']}, L = {cfg['scene']['L']}, "
            f"{cfg['scene']['ends']}, effects {','.join(run.scene.effects)}, {cfg['scene']['dtype']}; "
            f"settling ...")
        t0 = time.perf_counter()
        try:
            st = initial.settle(run.sim, init, stages=cfg["run"]["settle_stages"])
        except SimulationError as e:
            shutil.rmtree(tmp, ignore_errors=True)
            raise _where(e, "it failed while settling, before any checkpoint: nothing was saved"
                         + (f" and {out} is unchanged" if out.exists() else "")) from None
        log(f"jaxgran: settled in {time.perf_counter() - t0:.1f} s")
        run.state = st
        p = st.particles
        run.particles = dict(diameter=np.asarray(p.diameter), species=np.asarray(p.species),
                             mass=np.asarray(p.mass), inertia=np.asarray(p.inertia))
        try:
            run._record(snapshot=True)
            run.save()
            (tmp / "config.toml").write_text(C.dumps(cfg))
        except (io.RunFileError, OSError) as e:
            # the staging folder is an implementation detail: name the user's folder, leave nothing behind
            shutil.rmtree(tmp, ignore_errors=True)
            why = getattr(e, "reason", None) or getattr(e, "strerror", None) or str(e)
            raise io.RunFileError(f"{out}: the first checkpoint could not be written ({why}; is the disk full or a "
                                  f"file-size limit set?): nothing was saved" + (f" and {out} is unchanged" if
                                                                                 out.exists() else "")
                                  + "; run the same command again once there is room") from None
        # --force: the old results go only now that the new run has its first checkpoint
        io.replace_folder(tmp, out)
        run.out = out
        return run

    # ---------------------------------------------------------------- resume
    @classmethod
    def open(cls, out) -> "Run":
        out = Path(out)
        if not (out / "run.h5").exists() and io.staging(out).exists():
            raise FileNotFoundError(f"{out}: the run was stopped before its first checkpoint, so there is nothing "
                                    f"to resume: start it again with the same `jaxgran run ... --out {out}`")
        lock = io.lock_run(out)
        data = io.read_run(out / "run.h5", snapshots=False)
        if data["attrs"].get("kind") == "ensemble":
            raise io.RunFileError(f"{out / 'run.h5'}: an ensemble file (jaxgran sweep), which has no checkpoint to "
                                  f"resume; jaxgran plot reads it")
        cfg = C.from_stored(data["attrs"].get("config"), where=str(out / "run.h5"))
        _stored_config_matches(cfg, data, out / "run.h5")
        run = cls(cfg, out)
        run._lock = lock
        was = (data["attrs"].get("kernel"), data["attrs"].get("builder"))
        now = (run.sim.kernel, run.sim.neighbours)
        if all(was) and was != now:
            # another kernel rounds differently: the resumed trajectory is valid, but not the one an
            # uninterrupted run would have followed
            print(f"jaxgran: warning: {out} was run with the {was[0]} kernels ({was[1]} neighbour builder) and "
                  f"resumes with the {now[0]} kernels ({now[1]}): the trajectory will differ from an "
                  f"uninterrupted run's (not bit-identical); set JAXGRAN_NATIVE or run.kernel to match",
                  file=sys.stderr)
        st = data["checkpoint"]
        ca = data["checkpoint_attrs"]
        cap = Capacity(pairs=int(ca["capacity_pairs"]), window=int(ca["capacity_window"]),
                       neighbours=int(ca["capacity_neighbours"]), cells=int(ca["capacity_cells"]))
        run.sim.set_capacity(st.position, cap)
        rid = data["attrs"].get(io.RUN_ID)
        run.run_id = rid.decode() if isinstance(rid, bytes) else rid
        run.state = st
        run.particles = data["particles"]
        run.wall_s = float(data["attrs"].get("wall_s", 0.0))
        for k in run.series:
            run.series[k] = list(data["series"].get(k, []))
        for k in run.spacetime:
            run.spacetime[k] = list(data["spacetime"].get(k, []))
        if "record_files" in data["attrs"]:
            run._segments = int(data["attrs"]["record_files"])
            run._rows_written = int(data["attrs"]["record_rows"])
        # the snapshots on disk stay there: only their times are kept, later ones are pending
        snaps = data["snapshots"]
        run.snapshots["revolutions"] = list(snaps.get("revolutions", []))
        run.snapshots["step"] = list(snaps.get("step", []))
        run._snap_written = len(run.snapshots["step"])
        if "snapshot_files" not in data["attrs"] and "position" in snaps:   # a version-1 file: move them out
            run._pending = [{k: snaps[k][i] for k in snaps} for i in range(run._snap_written)]
            run._snap_written = 0
        return run

    # ------------------------------------------------------------- recording
    @property
    def step(self) -> int:
        return int(self.state.step)

    @property
    def revolutions(self) -> float:
        return self.step / self.spr

    def _record(self, snapshot=False):
        m = jax.device_get(self.measure(self.state))
        s = self.series
        s["revolutions"].append(self.revolutions)
        s["step"].append(self.step)
        s["wall_s"].append(self.wall_s)
        append_record(s, self.spacetime, m, pick=lambda a: a.item() if a.ndim == 0 else a)
        if snapshot:
            sn = self.snapshots
            sn["revolutions"].append(self.revolutions)
            sn["step"].append(self.step)
            snap = dict(revolutions=np.float64(self.revolutions), step=np.int64(self.step),
                        position=np.asarray(self.state.position, np.float32),
                        velocity=np.asarray(self.state.velocity, np.float32))
            if self.state.omega is not None:
                snap["omega"] = np.asarray(self.state.omega, np.float32)
            self._pending.append(snap)     # written, once, at the next checkpoint
        return m

    def save(self):
        """Write pending snapshots (each once, atomically), then ``run.h5`` (atomically),
        which counts them: a crash between the two leaves extra snapshot files that the
        next resume ignores and rewrites."""
        cap = self.sim.capacity
        for snap in self._pending:
            io.write_snapshot(self.out, self._snap_written, snap, self.run_id)
            self._snap_written += 1
        self._pending = []
        r0, r1 = self._rows_written, len(self.series["step"])
        if r1 > r0:
            io.write_records(self.out, self._segments, {k: v[r0:r1] for k, v in self.series.items()},
                             {k: v[r0:r1] for k, v in self.spacetime.items()}, r0, self.run_id)
            self._segments += 1
            self._rows_written = r1
        data = dict(
            attrs=dict(format=io.FORMAT, version=io.VERSION, config=C.dumps(self.cfg),
                       effects=",".join(self.scene.effects), n_particles=int(self.state.n),
                       steps_per_revolution=self.spr, dt=self.scene.dt,
                       omega=self.cfg["scene"]["omega"], jaxgran=__version__, jax=jax.__version__,
                       kernel=self.sim.kernel, builder=self.sim.neighbours,
                       native_library=_native_library() if self.sim.kernel == "native" else "",
                       complete=self.step >= self.total_steps, wall_s=self.wall_s,
                       snapshot_files=self._snap_written, record_files=self._segments,
                       record_rows=self._rows_written, **({io.RUN_ID: self.run_id} if self.run_id else {})),
            particles=self.particles,
            series={}, spacetime={},
            checkpoint=self.state,
            checkpoint_attrs=dict(step=self.step, capacity_pairs=cap.pairs, capacity_window=cap.window,
                                  capacity_neighbours=cap.neighbours, capacity_cells=cap.cells))
        io.write_atomic(self.out / "run.h5", data)

    # ------------------------------------------------------------------- run
    def execute(self, progress: bool = True, callback=None, max_chunks: int = None):
        """Run to the configured number of revolutions (or ``max_chunks`` more chunks)."""
        from tqdm import tqdm
        # a terminal gets the progress bar; a file or a pipe (a log, a batch system) gets a plain
        # line every PLAIN_EVERY_S seconds instead of carriage-return redraws
        tty = progress and _isatty(sys.stderr)
        bar = tqdm(total=self.total_steps, initial=self.step, unit="rev", unit_scale=1.0 / self.spr,
                   disable=not tty, file=sys.stderr, mininterval=1.0,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} rev [{elapsed}<{remaining}{postfix}]")
        plain = _PlainProgress(self, enabled=progress and not tty)
        n_done = 0
        N = self.state.n
        try:
            while self.step < self.total_steps and (max_chunks is None or n_done < max_chunks):
                check_interrupt()
                t0 = time.perf_counter()
                k = len(self.series["step"])
                n = chunk_length(self.chunk, self.total_steps - self.step)
                self.state = self.sim.run(self.state, n)
                jax.block_until_ready(self.state.position)
                dt = time.perf_counter() - t0
                self.wall_s += dt
                m = self._record(snapshot=(k % self.snap_every == 0) or self.step >= self.total_steps)
                n_done += 1
                if k % self.ckpt_every == 0 or self.step >= self.total_steps:
                    self.save()
                bar.set_postfix_str(f"{N * n / dt:,.0f} p-steps/s, S_a={float(m['S_a']):.3f}, "
                                    f"S_r={float(m['S_r']):.3f}", refresh=False)
                bar.update(n)
                plain.update(N * n / dt, m)
                if callback is not None:
                    callback(self, m)
        except SimulationError as e:
            bar.close()
            done = self.series["revolutions"][-1] if self.series["revolutions"] else 0.0
            raise _where(e, f"the last checkpoint in {self.out} is the last good state (jaxgran resume "
                            f"{self.out} goes on from it; the records stop at {done:.3f} revolutions)") from None
        bar.close()
        if self.step >= self.total_steps:
            self.save()
        return self


def _stored_config_matches(cfg: dict, data: dict, path: Path):
    """The stored configuration must describe the checkpoint it sits beside: particle count,
    precision, particle sizes, the drum, and the steps per revolution the records were measured
    with (an edited config, its digest recomputed, used to resume with the checkpoint's values
    while reporting the new ones, the revolutions series stepping backwards)."""
    st, a = data["checkpoint"], data["attrs"]
    bad = []
    n = C.n_particles(cfg)
    if int(st.n) != n:
        bad.append(f"N = {n} in the config, {int(st.n)} particles in the checkpoint")
    dt_state = np.asarray(st.position).dtype.name
    if dt_state != cfg["scene"]["dtype"]:
        bad.append(f"dtype = {cfg['scene']['dtype']!r} in the config, {dt_state} in the checkpoint")
    spr = C.steps_per_revolution(cfg)
    rec = data.get("series", {})
    if len(rec.get("step", [])) and float(rec["revolutions"][-1]) > 0:
        spr_rec = float(rec["step"][-1]) / float(rec["revolutions"][-1])
        if abs(spr_rec / spr - 1) > 1e-6:
            bad.append(f"{spr:.6g} steps per revolution from the config's omega and dt, {spr_rec:.6g} in the "
                       f"records")
    for key, want in (("omega", cfg["scene"]["omega"]), ("dt", cfg["scene"]["dt"]),
                      ("n_particles", n)):
        if key in a and abs(float(a[key]) - float(want)) > 1e-12 * max(1.0, abs(float(want))):
            bad.append(f"{key} = {want!r} in the config, {a[key]!r} recorded with the checkpoint")
    d = np.asarray(data["particles"].get("diameter", []), float)
    if d.size:
        d_big = cfg["scene"]["b"] * C.D_SMALL
        if d.max() > d_big + 1e-6 or (np.any(np.asarray(data["particles"]["species"]) > 0)
                                       and d.max() < d_big - 0.2 - 1e-6):
            bad.append(f"b = {cfg['scene']['b']} in the config, largest particle {d.max():.4f} in the checkpoint")
    if cfg["scene"]["ends"] == "caps" and len(np.asarray(st.position)):
        z = np.asarray(st.position)[:, 2]
        if z.min() < -1.0 or z.max() > cfg["scene"]["L"] + 1.0:
            bad.append(f"L = {cfg['scene']['L']} in the config, particles at z = {z.min():.2f}..{z.max():.2f}")
    # the recorded profiles' widths follow the drum: L / 2.5 axial slices, D columns of the surface
    import math
    sp = data.get("spacetime", {})
    D, L = cfg["scene"]["D"], cfg["scene"]["L"]
    for key, want, what in (("axial", max(int(round(L / 2.5)), 1), f"L = {L}"),
                            ("surface_big", max(int(math.ceil(D)), 1), f"D = {D}")):
        a = np.asarray(sp.get(key, []))
        if a.ndim == 2 and a.shape[0] and a.shape[1] != want:
            bad.append(f"{what} in the config, records of {a.shape[1]} {key} columns (expected {want})")
    r = np.hypot(*np.asarray(st.position)[:, :2].T) if len(np.asarray(st.position)) else np.zeros(0)
    if r.size and r.max() > cfg["scene"]["D"] / 2 + 1.0:
        bad.append(f"D = {cfg['scene']['D']} in the config, a particle at r = {r.max():.2f} in the checkpoint")
    if bad:
        raise io.RunFileError(f"{path}: its stored configuration does not describe its checkpoint ({'; '.join(bad)}); "
                              f"the file was not changed and is not resumed: restore the run's own configuration, "
                              f"or start a new run")


PLAIN_EVERY_S = 30.0


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _PlainProgress:
    """Progress as plain lines (one every ``PLAIN_EVERY_S`` seconds and one at the end of the
    run), for output that is not a terminal."""

    def __init__(self, run, enabled):
        self.run, self.enabled = run, enabled
        self.t0 = self.last = time.perf_counter()
        self.rev0 = run.revolutions

    def update(self, rate, m):
        if not self.enabled:
            return
        now = time.perf_counter()
        r = self.run
        done = r.step >= r.total_steps
        if now - self.last < PLAIN_EVERY_S and not done:
            return
        self.last = now
        total = r.total_steps / r.spr
        per_rev = (now - self.t0) / max(r.revolutions - self.rev0, 1e-9)
        left = (total - r.revolutions) * per_rev
        print(f"jaxgran: {r.revolutions:.2f} of {total:.2f} revolutions ({100 * r.step / r.total_steps:.0f} %), "
              f"{rate:,.0f} particle-steps/s, S_a = {float(m['S_a']):.3f}, S_r = {float(m['S_r']):.3f}, "
              f"about {left / 60:.1f} min left", file=sys.stderr, flush=True)


def _where(e: SimulationError, what: str) -> SimulationError:
    """The same failure, with where it leaves the run on disk instead of the in-memory step."""
    msg = str(e).split(" The last good state")[0]
    return SimulationError(f"{msg} {what}.", step=e.step, particle=e.particle, quantity=e.quantity, member=e.member)


def _native_library() -> str:
    """The native kernels' library file (its name carries the hash of sources, jaxlib and CPU)."""
    return native.library_path().name

