"""The ``jaxgran`` command line: run, resume, plot, export, bench, profile, sweep, accuracy, reproduce, calibrate."""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

# nothing heavy at import: JAX loads inside main(), where Ctrl-C while it loads is an interrupt
# like any other (one line, exit 130) instead of a traceback from the entry script
from .errors import ConfigError


def _add_common_run(p):
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config entry, e.g. --set params.gamma_s.bb=2 --set scene.dtype=float64")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_parts(p, what):
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"run the {what}'s ensembles as tasks of the Dask scheduler at ADDRESS (e.g. tcp://host:8786), "
                        f"in parts of --members-per-task members; results come back to this process "
                        f"(pip install 'jaxgran[cluster]'; docs/cluster.md)")
    p.add_argument("--members-per-task", type=int, metavar="K",
                   help="members per vmapped program (default: each group whole); the same K here and on a "
                        "scheduler gives bit-identical results")


def cmd_run(a):
    from . import config as C
    from .runner import Run
    sets = list(a.set)
    if a.revolutions is not None:
        sets.append(f"run.revolutions={a.revolutions}")
    if a.seed is not None:
        sets.append(f"initial.seed={a.seed}")
    cfg = C.load(a.config, sets)
    out = Path(a.out) if a.out else Path("runs") / cfg["run"]["name"]
    t0 = time.perf_counter()
    run = Run.create(cfg, out, force=a.force)
    run.execute(progress=not a.quiet)
    _finish(run, out, t0, plots=not a.no_plots)


def _finish(run, out, t0, plots=True):
    s = run.series
    msg = (f"jaxgran: done, {run.revolutions:.2f} revolutions, {run.state.n} particles, "
           f"S_a = {s['S_a'][-1]:.3f}, S_r = {s['S_r'][-1]:.3f} (max {max(s['S_r']):.3f}), "
           f"bands = {s['bands'][-1]}, {time.perf_counter() - t0:.0f} s in all")
    if plots:
        from . import plots as P
        files = P.make_all(out)
        msg += f"; pictures: {', '.join(f.name for f in files)}"
    print(msg)
    print(f"jaxgran: results in {out / 'run.h5'}")


def cmd_resume(a):
    from .runner import Run
    out = Path(a.dir)
    t0 = time.perf_counter()
    run = Run.open(out)
    from .io import unwritable
    if unwritable(out) is not None:     # one line now, not after the first chunk of work
        raise ConfigError(f"{out} cannot be written (read-only): resume needs to write its checkpoints there; "
                          f"copy the run to a writable folder and resume the copy")
    if a.revolutions is not None:
        import math
        if not (math.isfinite(a.revolutions) and a.revolutions > 0):
            raise ConfigError(f"--revolutions {a.revolutions!r} is not allowed: expected a finite number > 0")
        from .config import check_steps
        check_steps(run.cfg, a.revolutions, what="--revolutions")
        if run.steps_for(a.revolutions) < run.step:
            raise ConfigError(f"--revolutions {a.revolutions!r} is not allowed: the run in {out} has already done "
                              f"{run.revolutions:.3f} revolutions (expected at least that)")
        run.cfg["run"]["revolutions"] = float(a.revolutions)
        run.total_steps = run.steps_for(a.revolutions)
    print(f"jaxgran: resuming {out} at {run.revolutions:.3f} of {run.total_steps / run.spr:.2f} revolutions")
    run.execute(progress=not a.quiet)
    _finish(run, out, t0, plots=not a.no_plots)


def cmd_plot(a):
    from . import plots as P
    files = P.make_all(Path(a.dir))
    for f in files:
        print(f)


def cmd_export(a):
    from . import io
    if a.every < 1:
        raise ConfigError(f"--every {a.every} is not allowed: expected an integer >= 1 (keep every k-th snapshot)")
    d = Path(a.dir)
    run = io.read_run(d / "run.h5", checkpoint=False)
    out = Path(a.output) if a.output else d / "snapshots.xyz"
    io.export_xyz(run, out, every=a.every)
    print(out)


def cmd_profile(a):
    for flag in ("steps", "repeat"):
        v = getattr(a, flag)
        if v < 1:
            raise ConfigError(f"--{flag} {v} is not allowed: expected an integer >= 1")
    from .harness import profile
    if not (Path(a.experiments) / "E_small.toml").is_file() and "twin" in (a.case or ["twin"]):
        raise ConfigError(f"--experiments {a.experiments!r}: no E_small.toml there (the E twin the 'twin' case "
                          f"profiles); run from the repository root or pass the folder")
    profile.report(a.case, a.steps, a.repeat, a.experiments, a.json)


def cmd_bench(a):
    from .harness import bench
    cases = bench.default_cases(quick=a.quick)
    if a.case:
        names = sorted({f"{c['name']}:{c['effects']}:{c['dtype']}" for c in cases} | {c["effects"] for c in cases}
                       | {c["name"] for c in cases})
        bad = [k for k in a.case if k not in names]
        if bad:
            raise ConfigError(f"--case {bad[0]!r} is not allowed: expected one of {', '.join(names)}")
        cases = [c for c in cases if f"{c['name']}:{c['effects']}:{c['dtype']}" in a.case
                 or c["effects"] in a.case or c["name"] in a.case]
    for flag in ("steps", "batch", "repeat"):
        v = getattr(a, flag)
        if v is not None and v < 1:
            raise ConfigError(f"--{flag} {v} is not allowed: expected an integer >= 1")
    for flag in ("D", "L"):
        v = getattr(a, flag)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ConfigError(f"--{flag} {v} is not allowed: expected a finite number > 0")
    common = {}
    if a.steps:
        common["steps"] = a.steps
    if a.batch:
        common["batch"] = a.batch
    if a.D:
        common["D"] = a.D
    if a.L:
        common["L"] = a.L
    if a.skin is not None:
        common["skin"] = a.skin
    if a.repeat:
        common["repeat"] = a.repeat
    common["kernel"], common["neighbours"] = a.kernel, a.neighbours
    bench.main(cases, **common)


def cmd_sweep(a):
    from . import ensemble
    ensemble.cli(a)


def cmd_calibrate(a):
    from . import calibration
    calibration.cli(a)


def cmd_accuracy(a):
    from .harness import accuracy
    parts = tuple(p.strip() for p in a.parts.split(",") if p.strip())
    known = ("collisions", "energy", "drum")
    bad = [p for p in parts if p not in known] or ([] if parts else [a.parts])
    if bad:   # before any work or any file is written
        raise ConfigError(f"--parts {bad[0]!r} is not allowed: expected some of {', '.join(known)} (comma-separated)")
    Path(a.out).mkdir(parents=True, exist_ok=True)
    accuracy.main(quick=a.quick, out=a.out, parts=parts)


def build_parser():
    p = argparse.ArgumentParser(prog="jaxgran", description="Differentiable DEM of granular matter in a rotating drum "
                                "(Rapaport, PRE 75, 031301, 2007) in JAX.",
                                epilog="Any command also takes --log FILE: its messages are appended to FILE as plain "
                                       "lines (progress as a line every 30 s instead of a bar, as whenever the output "
                                       "is not a terminal).")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="run a drum experiment (no CONFIG: the small default scene, "
                       "714 particles, about 25 s on 2 cores plus a one-time compile)")
    r.add_argument("config", nargs="?", help="TOML configuration (see experiments/); keys it leaves out take the "
                   "paper's defaults (the 9,415-particle paper drum), not the small default scene's")
    r.add_argument("--out", help="output directory (default runs/<run.name>)")
    r.add_argument("--revolutions", type=float, help="override run.revolutions")
    r.add_argument("--seed", type=int, help="override initial.seed")
    r.add_argument("--force", action="store_true", help="overwrite a non-empty output directory")
    r.add_argument("--no-plots", action="store_true", help="do not write pictures at the end")
    _add_common_run(r)
    r.set_defaults(fn=cmd_run)

    r = sub.add_parser("resume", help="resume a run from its last checkpoint")
    r.add_argument("dir", help="the run's output directory (holds run.h5)")
    r.add_argument("--revolutions", type=float, help="extend the run to this many revolutions (not fewer than done)")
    r.add_argument("--no-plots", action="store_true", help="do not write pictures at the end")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=cmd_resume)

    r = sub.add_parser("plot", help="write the pictures of a run next to its run.h5")
    r.add_argument("dir", help="the run's output directory (holds run.h5)")
    r.set_defaults(fn=cmd_plot)

    r = sub.add_parser("export", help="export snapshots as extended XYZ (OVITO, ParaView)")
    r.add_argument("dir", help="the run's output directory (holds run.h5)")
    r.add_argument("--output", "-o", help="output file (default DIR/snapshots.xyz)")
    r.add_argument("--every", type=int, default=1, help="keep every k-th snapshot")
    r.set_defaults(fn=cmd_export)

    r = sub.add_parser("bench", help="benchmark: one JSON line per case (particle-steps/s, memory, ...)")
    r.add_argument("--quick", action="store_true", help="few steps (smoke test)")
    r.add_argument("--case", action="append", help="only cases whose name/effects match (repeatable)")
    r.add_argument("--steps", type=int, help="timed steps per repeat (default: the case's)")
    r.add_argument("--batch", type=int, help="vmapped ensemble size")
    r.add_argument("--D", type=float, help="drum diameter (default 30)")
    r.add_argument("--L", type=float, help="drum length (default 60)")
    r.add_argument("--skin", type=float, help="neighbour skin (default 0.3): fewer rebuilds vs more pairs")
    r.add_argument("--repeat", type=int, help="timed repeats per case, median reported (default 3)")
    r.add_argument("--kernel", default="auto", choices=["auto", "native", "jnp"],
                   help="pair/wall kernel: native C++ on the CPU where built (auto) or the jnp reference")
    r.add_argument("--neighbours", default="auto", choices=["auto", "native", "sweep", "jaxmd"],
                   help="pair-array builder (auto: native where built)")
    r.set_defaults(fn=cmd_bench)

    r = sub.add_parser("sweep", help="an ensemble of seeds and/or a parameter grid as one vmapped program "
                       "(not resumable: a stopped sweep is run again; re-plot a saved one with "
                       "python -c \"from jaxgran import ensemble; ensemble.plot('DIR/ensemble.h5')\")")
    r.add_argument("config", nargs="?", help="TOML configuration (default: the small default scene)")
    r.add_argument("--seeds", type=int, default=4, help="seeds per parameter point")
    r.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a parameter axis, e.g. --grid params.gamma_s.bb=2,10 (repeatable: outer product)")
    r.add_argument("--out", help="output directory (default runs/<run.name>-sweep)")
    r.add_argument("--revolutions", type=float, help="override run.revolutions")
    r.add_argument("--force", action="store_true", help="overwrite a non-empty output directory")
    _add_parts(r, "sweep")
    _add_common_run(r)
    r.set_defaults(fn=cmd_sweep)

    from . import reproduce
    reproduce.add_parser(sub)

    r = sub.add_parser("calibrate", help="fit contact coefficients to a drum's measured repose angle and flow speed")
    r.add_argument("config", help="TOML configuration of the drum, e.g. experiments/calibration_drum.toml "
                   "(its values are the starting point)")
    r.add_argument("--target", action="append", default=[],
                   help="measured values, NAME=VALUE[+-ERROR],... (repose, speed or any series); prefixed "
                        "'KEY=VALUE[;KEY=VALUE]:' when measured on the drum with those overrides, e.g. "
                        "'scene.omega=0.25: repose=28.6+-0.3' (repeatable)")
    r.add_argument("--synthetic", metavar="KEY=VALUE,...",
                   help="make the targets with jaxgran at these hidden values (independent seeds), then fit")
    r.add_argument("--measures", help="with --synthetic: the measures to target (default repose,speed)")
    r.add_argument("--at", action="append", metavar="KEY=VALUE[;...]",
                   help="with --synthetic: measure also on the drum with these overrides (repeatable; '' is the "
                        "configured drum; default: the configured drum only)")
    r.add_argument("--fit", required=True, help="coefficients to fit, e.g. params.mu.bb,params.gamma_s.bb")
    r.add_argument("--start", default="", help="starting values KEY=VALUE,... (default: the config's)")
    r.add_argument("--h", default="", help="difference steps KEY=VALUE or KEY=PERCENT%%,... (absolute, or relative to "
                   "the current value; default: 20%% of each current value)")
    r.add_argument("--seeds", type=int, default=6, help="seeds per difference (default 6)")
    r.add_argument("--max-seeds", type=int, help="when converged but a direction is not determined, re-evaluate "
                   "at the converged point with more seeds, at most this many (default: stop and say so)")
    r.add_argument("--window", help="averaging window in revolutions, START,END (default 1,4)")
    r.add_argument("--steps", type=int, default=8, help="at most this many evaluations (default 8)")
    r.add_argument("--out", default="runs/calibrate", help="folder of calibration.json (default runs/calibrate)")
    _add_parts(r, "calibration")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config entry")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(fn=cmd_calibrate)

    r = sub.add_parser("accuracy", help="measure error against cost (the data of docs/accuracy.md)")
    r.add_argument("--quick", action="store_true", help="fewer time steps and seeds (about 20 minutes)")
    r.add_argument("--out", default="runs/accuracy",
                   help="folder for accuracy.json, the tables and the picture (docs/ holds the committed ones)")
    r.add_argument("--parts", default="collisions,energy,drum",
                   help="comma-separated subset of collisions,energy,drum (others kept from OUT/accuracy.json)")
    r.set_defaults(fn=cmd_accuracy)

    r = sub.add_parser("profile", help="where the time of one step goes: each part's share (pairs, walls, "
                                       "rebuild, integrator, glue, measurement) on the E twin and the paper drum")
    r.add_argument("--case", action="append", choices=("twin", "paper"), help="twin (E_small) and/or paper")
    r.add_argument("--steps", type=int, default=400, help="calls per timed scan (default 400)")
    r.add_argument("--repeat", type=int, default=3, help="timed repeats, median (default 3)")
    r.add_argument("--experiments", default="experiments", help="folder of the Table I twins")
    r.add_argument("--json", action="store_true", help="one JSON line per case instead of the table")
    r.set_defaults(fn=cmd_profile)
    return p


class _Tee:
    """A stream that also writes to a log file; the log gets plain lines (no carriage returns,
    and the runs, seeing no terminal, print plain progress lines instead of a bar)."""

    def __init__(self, stream, log):
        self.stream, self.log = stream, log

    def write(self, text):
        self.stream.write(text)
        self.log.write(text.replace("\r", "\n"))
        return len(text)

    def flush(self):
        self.stream.flush()
        self.log.flush()

    def isatty(self):
        return False

    def fileno(self):
        return self.stream.fileno()


def _split_log(argv):
    """``--log FILE`` (or ``--log=FILE``) anywhere on the command line: every command's messages
    are also written to FILE (appended), as plain lines."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for i, x in enumerate(argv):
        if x == "--log" and i + 1 < len(argv):
            return argv[:i] + argv[i + 2:], argv[i + 1]
        if x.startswith("--log="):
            return argv[:i] + argv[i + 1:], x[len("--log="):]
    return argv, None


def main(argv=None):
    argv, log_path = _split_log(argv)
    if log_path is None:
        return _main(argv)
    try:
        log = open(log_path, "a", buffering=1)
    except OSError as e:
        print(f"jaxgran: error: --log {log_path}: cannot be written ({e.strerror or type(e).__name__})",
              file=sys.stderr)
        return 2
    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Tee(out, log), _Tee(err, log)
    try:
        return _main(argv)
    finally:
        sys.stdout, sys.stderr = out, err
        log.close()


def _main(argv=None):
    a = build_parser().parse_args(argv)
    try:
        import jax
        with jax.enable_x64(True):   # scoped: main() may be called in a user's process
            a.fn(a)
    except ConfigError as e:
        print(f"jaxgran: error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"jaxgran: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxgran: interrupted; the last checkpoint is kept (jaxgran resume DIR)", file=sys.stderr)
        return 130
    except Exception as e:  # SimulationError and friends: one clear line, non-zero exit
        from .driver import SimulationError
        if isinstance(e, SimulationError):
            print(f"jaxgran: simulation failed: {e}", file=sys.stderr)
            return 3
        raise
    return 0


def console():
    """The ``jaxgran`` command: :func:`main` in a process of its own.  SIGINT and SIGTERM are
    noted and the run stops at its next safe point, its last checkpoint kept
    (:func:`jaxgran.errors.defer_interrupts`); an interrupted process ends at once once it has
    said so: tearing the interpreter down while XLA's threads are still in a kernel could crash
    after the message (every file is closed and on disk by then)."""
    import os
    from .errors import defer_interrupts, interrupt_pending
    defer_interrupts()
    rc = main()
    if rc == 0 and interrupt_pending():   # the work finished before a safe point saw the signal
        print("jaxgran: interrupted after the work was done; everything is saved", file=sys.stderr)
        rc = 130
    if rc == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    return rc


if __name__ == "__main__":
    sys.exit(console())
