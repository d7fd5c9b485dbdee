"""Fault injection: damage a run's files at random and check that nothing is read wrong.

    python -m jaxgran.harness.faults [--cases 200] [--kills 4] [--fsize 2] [--seed 0] [--out runs/faults]

Makes a tiny run (a few checkpoints, records segments and snapshots), then tries
``--cases`` random faults on copies of it, each one of: a flipped byte at a random offset
of a random file of the run (``run.h5``, a records segment, a snapshot), a truncation at a
random length, a zeroed block, a deleted file.  Each damaged copy is read as ``jaxgran
resume`` and ``plot`` read it (:func:`jaxgran.io.read_run`, checkpoint included), and the
outcome is one of (a further kind, ``swap``, replaces one file by the same file of a run of
another seed):

* ``refused``: a one-line :class:`~jaxgran.io.RunFileError` naming the damaged file;
* ``unchanged``: the byte was one no reader uses (padding, free space): every array and
  attribute read equals the undamaged run's;
* ``SILENT``: different data came back without an error (the worst bug: the suite fails);
* ``CRASH``: any other exception (a traceback where one line is due: the suite fails).

``--kills`` more cases run the tiny run in a subprocess, stop it at a random moment with
SIGKILL, SIGINT (Ctrl-C) or SIGTERM, resume it, and compare the final series and state with
an uninterrupted run's (bit for bit); a stopped process must also have ended as a command
should (exit 130 or 0, no traceback, no crash).  ``--fsize`` cases run it under a random
file-size limit (``RLIMIT_FSIZE``: a full disk as one process sees it), which must end in one
line (exit 2) leaving no temporary file, and then continue it without the limit.  The cases
are drawn from ``--seed``, so a new seed finds new cases.
Prints a table of outcomes and writes it as JSON and Markdown under ``--out``
(docs/reliability.md holds the committed figures).
"""
from __future__ import annotations

import argparse
import json
import re
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import jax

from jaxgran import config as C
from jaxgran import ensemble as E
from jaxgran import io
from jaxgran.errors import ConfigError
from jaxgran.native.build import library_path
from jaxgran.runner import Run

TINY = """
[scene]
D = 8.0
L = 8.0
ends = "periodic"
dtype = "float64"
[initial]
N = 100
seed = 3
[run]
revolutions = 0.06
measure_every = 0.005
checkpoint_every = 0.01
snapshot_every = 0.01
settle_stages = 1
name = "faults"
"""
KINDS = ("flip", "truncate", "zero", "delete", "swap")
# "swap": a file replaced by the file of the same name from another run (another seed), as a
# copy between run folders does; the run's identity in every file must refuse it


def make_run(out: Path, revolutions=None, seed=None) -> Path:
    """The undamaged run, made in this process (``seed``: another run of the same drum)."""
    cfg_path = out.parent / "faults.toml"
    cfg_path.write_text(TINY)
    sets = [f"run.revolutions={revolutions}"] if revolutions else []
    sets += [f"initial.seed={seed}"] if seed is not None else []
    run = Run.create(C.load(cfg_path, sets), out, force=True, log=lambda *a: None)
    run.execute(progress=False)
    return out


def _flat(run: dict) -> dict:
    """Every array and attribute a reader gets, flattened for comparison."""
    out = {f"attrs/{k}": v for k, v in run["attrs"].items()}
    for grp in ("particles", "series", "spacetime", "snapshots"):
        for k, v in run.get(grp, {}).items():
            out[f"{grp}/{k}"] = np.asarray(v)
    st = run.get("checkpoint")
    if st is not None:
        import dataclasses
        import jax
        for path, leaf in jax.tree_util.tree_leaves_with_path(st):
            out["checkpoint/" + jax.tree_util.keystr(path)] = np.asarray(leaf)
    for k, v in (run.get("checkpoint_attrs") or {}).items():
        out[f"checkpoint_attrs/{k}"] = v
    return out


def _equal(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape or x.dtype != y.dtype or x.tobytes() != y.tobytes():
                return False
        elif x != y:
            return False
    return True


def damage(run_dir: Path, rng: random.Random, kind: str, other: Path = None):
    """Damage one random file of ``run_dir`` in place; returns (file, what was done).  ``swap``
    replaces it with ``other``'s file of the same name (a run of another seed)."""
    files = sorted(p for p in run_dir.rglob("*.h5"))
    if kind == "swap":
        files = [p for p in files if (other / p.relative_to(run_dir)).exists()]
    groups = {}
    for p in files:   # each kind of file as likely as another, whatever their numbers
        groups.setdefault(file_kind(p.relative_to(run_dir).as_posix()), []).append(p)
    f = rng.choice(groups[rng.choice(sorted(groups))])
    size = f.stat().st_size
    rel = f.relative_to(run_dir).as_posix()
    if kind == "delete":
        f.unlink()
        return rel, "deleted"
    if kind == "swap":
        shutil.copyfile(other / rel, f)
        return rel, "replaced by the same file of a run of another seed"
    data = bytearray(f.read_bytes())
    if kind == "flip":
        at = rng.randrange(size)
        data[at] ^= 1 << rng.randrange(8)
        what = f"bit flipped at byte {at} of {size}"
    elif kind == "truncate":
        at = rng.randrange(size)
        data = data[:at]
        what = f"truncated to {at} of {size} bytes"
    else:
        at = rng.randrange(size)
        n = min(rng.choice((8, 64, 512, 4096)), size - at)
        data[at:at + n] = bytes(n)
        what = f"{n} bytes zeroed at {at} of {size}"
    f.write_bytes(bytes(data))
    return rel, what


def file_kind(rel: str) -> str:
    return "run.h5" if rel == "run.h5" else rel.split("/")[0]


def damage_cases(ref_dir: Path, n: int, rng: random.Random, work: Path, log=print, other: Path = None) -> list:
    ref = _flat(io.read_run(ref_dir))
    kinds = KINDS if other is not None else tuple(k for k in KINDS if k != "swap")
    rows = []
    for k in range(n):
        kind = rng.choice(kinds)
        d = work / f"case{k:04d}"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(ref_dir, d)
        rel, what = damage(d, rng, kind, other)
        try:
            got = _flat(io.read_run(d))
            outcome = "unchanged" if _equal(got, ref) else "SILENT"
            msg = ""
        except (io.RunFileError, FileNotFoundError) as e:   # both are one line from the command line
            msg = str(e)
            outcome = "refused" if ("\n" not in msg and str(d) in msg) else "CRASH"
        except Exception as e:   # noqa: BLE001 - the harness reports whatever escapes
            outcome, msg = "CRASH", f"{type(e).__name__}: {e}"
        rows.append(dict(case=k, kind=kind, file=rel, file_kind=file_kind(rel), what=what, outcome=outcome,
                         message=msg.replace(str(d), "<run>")[:300]))
        if outcome in ("SILENT", "CRASH"):
            log(f"faults: case {k}: {kind} {rel} ({what}): {outcome} {msg[:200]}")
        shutil.rmtree(d, ignore_errors=True)
    return rows


def _cli(*args, fsize=None):
    # the installed command's entry (signals noted, one-line errors), not main() alone; a file-size
    # limit is set in the child itself (a fork of this multithreaded process could deadlock)
    limit = f"import resource; resource.setrlimit(resource.RLIMIT_FSIZE, ({fsize}, {fsize})); " if fsize else ""
    return [sys.executable, "-c", limit + "import sys; from jaxgran.cli import console; sys.exit(console())", *args]


SIGNALS = ("SIGKILL", "SIGINT", "SIGTERM")


def _one_line_exit(q, want_rc, allowed_signals=()) -> str:
    """'' if the process ended as a command should (exit ``want_rc``, no traceback, no crash), else why not.
    Death by ``allowed_signals`` is the signal's own default action, taken before the command
    could install its handler (it had written nothing yet)."""
    err = q.stderr if isinstance(q.stderr, str) else ""
    if q.returncode < 0 and -q.returncode not in allowed_signals:
        return f"died of signal {-q.returncode}"
    if "Traceback" in err or "Exception ignored" in err:
        return "traceback: " + " | ".join(err.strip().splitlines()[-2:])
    if q.returncode not in want_rc:
        return f"rc {q.returncode}: " + (err.strip().splitlines()[-1] if err.strip() else "")
    return ""


def kill_cases(n: int, rng: random.Random, work: Path, log=print, fsize: int = 0) -> list:
    """Stop a run at random moments (SIGKILL, SIGINT or SIGTERM), resume it, compare with an
    uninterrupted run (bit for bit); then ``fsize`` runs under a random file-size limit
    (``RLIMIT_FSIZE``, a full disk seen by one process), continued without it."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    cfg = work / "faults_kill.toml"
    # long enough (many checkpoints) that a kill at a random moment mostly falls mid-run
    cfg.write_text(TINY.replace("revolutions = 0.06", "revolutions = 1.0").replace("checkpoint_every = 0.01",
                                                                                   "checkpoint_every = 0.02"))
    ref_dir = work / "kill_ref"
    shutil.rmtree(ref_dir, ignore_errors=True)
    first_size = None
    t0 = time.perf_counter()
    p = subprocess.Popen(_cli("run", str(cfg), "--out", str(ref_dir), "--quiet", "--no-plots", "--force"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t_first = None
    while p.poll() is None:
        if t_first is None and (ref_dir / "run.h5").exists():
            t_first = time.perf_counter() - t0
            first_size = (ref_dir / "run.h5").stat().st_size     # renamed into place whole: the first checkpoint
        time.sleep(0.05)
    t_ref = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"the reference run failed: {p.stderr.read()[-500:]}")
    t_first = t_first or 0.5 * t_ref
    ref = _flat(io.read_run(ref_dir))
    ref_size = max(f.stat().st_size for f in ref_dir.rglob("*.h5"))     # the largest file (run.h5)
    first_size = min(first_size or ref_size, ref_size)
    rows = []

    def finish(k, d, kind, what, first):
        """Resume (or rerun) the stopped run without any fault and compare it with the reference."""
        started = (d / "run.h5").exists()
        try:
            done = started and bool(io.read_run(d, checkpoint=False, snapshots=False)["attrs"].get("complete"))
        except io.RunFileError:
            done = False
        cmd = (_cli("resume", str(d), "--quiet", "--no-plots") if started else
               _cli("run", str(cfg), "--out", str(d), "--quiet", "--no-plots"))
        q = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        bad = _one_line_exit(q, (0,))
        if first:
            outcome, msg = "CRASH", "the stopped process: " + first
        elif bad:
            outcome, msg = "CRASH", "the resume: " + bad
        else:
            got = _flat(io.read_run(d))
            # the wall-clock (and so the digest over it) and the run identity (random, one per created
            # run) differ between any two runs; nothing else may
            skip = ("attrs/wall_s", "series/wall_s", "attrs/digest", "attrs/run_id")
            g = {a: b for a, b in got.items() if a not in skip}
            r = {a: b for a, b in ref.items() if a not in skip}
            differ = sorted(k for k in set(g) | set(r) if k not in g or k not in r or not _equal({k: g[k]}, {k: r[k]}))
            outcome, msg = ("bit-identical", "") if not differ else ("SILENT", "differ: " + ", ".join(differ[:8]))
        rows.append(dict(case=k, kind=kind, file="(process)", file_kind="process",
                         what=what + " (" + ("it had finished" if done else "resumed" if started
                                             else "rerun: stopped before the first checkpoint") + ")",
                         outcome=outcome, message=msg[:300]))
        log(f"faults: {kind} {k}: {what}: {outcome} {msg[:200]}")
        shutil.rmtree(d, ignore_errors=True)
        shutil.rmtree(d.parent / f".{d.name}.new", ignore_errors=True)

    for k in range(n):
        d = work / f"kill{k:03d}"
        shutil.rmtree(d, ignore_errors=True)
        sig = rng.choice(SIGNALS)
        p = subprocess.Popen(_cli("run", str(cfg), "--out", str(d), "--quiet", "--no-plots"), env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0 = time.perf_counter()
        if rng.random() < 0.8:   # mostly mid-run: after the first checkpoint, before the last
            while not (d / "run.h5").exists() and p.poll() is None and time.perf_counter() - t0 < 600:
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 0.6) * max(t_ref - t_first, 0.1))
        else:                    # while importing or settling
            time.sleep(rng.uniform(0.05, 1.0) * t_first)
        delay = time.perf_counter() - t0
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=900)
        p.stderr = err
        # a noted SIGINT/SIGTERM ends the run at its next safe point, exit 130 (0 if it had just finished)
        first = "" if sig == "SIGKILL" else _one_line_exit(p, (0, 130), (getattr(signal, sig),))
        finish(k, d, sig.lower(), f"{sig} after {delay:.1f} s", first)
    for k in range(fsize):
        d = work / f"fsize{k:03d}"
        shutil.rmtree(d, ignore_errors=True)
        # a third of the limits stop the first checkpoint; the rest fall between run.h5's first and final
        # sizes, which would stop a later checkpoint (with today's layout the two sizes are equal: run.h5
        # does not grow, the records are files of their own, so those runs finish)
        limit = int(rng.uniform(0.3, 1.0) * first_size if rng.random() < 0.3 else rng.uniform(first_size, ref_size))
        q = subprocess.run(_cli("run", str(cfg), "--out", str(d), "--quiet", "--no-plots", fsize=limit), env=env,
                           capture_output=True, text=True, timeout=900)
        first = _one_line_exit(q, (0, 2))
        left = sorted(x.name for x in d.parent.glob(f".{d.name}.new*")) + sorted(
            str(x.relative_to(d)) for x in d.rglob("*.tmp")) if not first else []
        if left:
            first = "left behind: " + ", ".join(left)
        finish(k, d, "fsize", f"file-size limit {limit} bytes, run.h5 {first_size} to {ref_size} (rc {q.returncode})", first)
    return rows


def _grid_value(field, rng: random.Random):
    """A second valid value for a configuration entry (the first is its default), drawn at random."""
    d = field.default
    if isinstance(d, bool):
        return not d
    if isinstance(d, str):
        names = [n for n in re.findall(r"'([^']+)'", field.allowed) if n != d]
        return rng.choice(names) if names else d + "x"
    for _ in range(50):
        v = (d + rng.randint(1, 3)) if isinstance(d, int) else (
            rng.uniform(0.2, 1.0) if d in (0.0, -1.0) else d * rng.uniform(0.6, 1.5))
        if field.ok(v):
            return v
    return d


def _value_of(cfg, key):
    node = cfg
    for part in key.split("."):
        node = node[part]
    return node


def grid_cases(n: int, rng: random.Random, log=print) -> list:
    """``--grid KEY=A,B`` over random configuration keys (every section, table entries by species or
    pair): the sweep's members must either run in programs of their own, or share one whose stacked
    parameters differ, or be refused in one line; one program with equal parameters is a grid that
    does not vary what it names (SILENT).  Checked on the members and groups, without running."""
    base = C.load(None, ["scene.D=8.0", "scene.L=8.0", "scene.ends=periodic", "initial.N=60",
                         "run.revolutions=0.01", "run.measure_every=0.005", "run.snapshot_every=0.01",
                         "run.checkpoint_every=0.01", "run.settle_stages=2"])
    keys = []
    for sec, fields in C.SCHEMA.items():
        for k, f in fields.items():
            if isinstance(f.default, dict):
                keys += [(f"{sec}.{k}.{sub}", f, sub) for sub in f.default]
            else:
                keys.append((f"{sec}.{k}", f, None))
    rows = []
    for case in range(n):
        key, field, sub = rng.choice(keys)
        f0 = field.default[sub] if sub else field.default
        fld = C.Field(f0, field.ok, field.allowed, field.doc) if sub else field
        vals = [_value_of(base, key), _grid_value(fld, rng)]
        what = f"--grid {key}={vals[0]!r},{vals[1]!r}"
        try:
            mem = E.members(base, seeds=1, grid={key: vals})
            gs = E.groups(mem)
            if len(gs) == 2:
                outcome, msg = "honoured", "programs of their own"
            else:
                (c0, _), (c1, _) = gs[0]
                p0, p1 = C.scene_from(c0).params, C.scene_from(c1).params
                differ = any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
                             zip(jax.tree_util.tree_leaves(p0), jax.tree_util.tree_leaves(p1)))
                same_value = vals[0] == vals[1]
                outcome, msg = (("honoured", "one program, its stacked parameters differ") if differ or same_value
                                or key == "initial.seed" else ("SILENT", "one program with equal parameters"))
        except ConfigError as e:
            outcome, msg = "refused", str(e).splitlines()[0]
        except Exception as e:   # noqa: BLE001 - a traceback where one line is due
            outcome, msg = "CRASH", f"{type(e).__name__}: {e}"
        rows.append(dict(case=case, kind="grid", file="(sweep members)", file_kind="grid key", what=what,
                         outcome=outcome, message=msg[:300]))
        log(f"faults: grid {case}: {what}: {outcome} {msg[:160]}")
    return rows


def command_cases(n: int, rng: random.Random, work: Path, log=print) -> list:
    """Commands given a place or a setting they must refuse in one line: an output folder that is a
    symbolic link, the current folder, or read-only (for run, sweep, resume, calibrate and the
    report), before any work; a full disk (a file-size limit) for sweep, calibrate and the report,
    with nothing partial left; an overdamped contact whose fast relaxation the time step does not
    resolve."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    cfg = work / "faults_cmd.toml"
    cfg.write_text(TINY.replace("revolutions = 0.06", "revolutions = 0.02"))
    run = work / "cmd_run"
    if not (run / "run.h5").exists():
        q = subprocess.run(_cli("run", str(cfg), "--out", str(run), "--quiet", "--no-plots", "--force"), env=env,
                           capture_output=True, text=True, timeout=900)
        if q.returncode != 0:
            raise RuntimeError(f"the command cases' run failed: {q.stderr[-500:]}")
    target = work / "cmd_target"
    target.mkdir(exist_ok=True)
    link = work / "cmd_link"
    if not link.is_symlink():
        link.symlink_to(target)
    ro = work / "cmd_ro"
    ro.mkdir(exist_ok=True)

    def read_only(path, on):
        if os.geteuid() == 0:   # root writes through permission bits: an immutable folder stops it too
            subprocess.run(["chattr", "+i" if on else "-i", str(path)], capture_output=True)
        else:
            os.chmod(path, 0o555 if on else 0o755)

    cal = ["--synthetic", "params.mu.bb=0.5", "--fit", "params.mu.bb", "--seeds", "2", "--window", "0,0.01",
           "--steps", "1"]
    makers = {
        "link": lambda: rng.choice([["run", str(cfg), "--out", str(link), "--force"],
                                    ["sweep", str(cfg), "--seeds", "1", "--out", str(link), "--force"],
                                    ["calibrate", str(cfg), *cal, "--out", str(link)]]),
        "current folder": lambda: rng.choice([["run", str(cfg), "--out", ".", "--force"],
                                              ["sweep", str(cfg), "--seeds", "1", "--out", "..", "--force"]]),
        "read-only": lambda: rng.choice([["run", str(cfg), "--out", str(ro / "r")],
                                         ["sweep", str(cfg), "--seeds", "1", "--out", str(ro / "s")],
                                         ["resume", str(run), "--revolutions", "0.04"],
                                         ["calibrate", str(cfg), *cal, "--out", str(ro / "c")],
                                         ["reproduce", "--report", "--out", str(work), "--data", str(ro / "d"),
                                          "--page", str(work / "cmd_page.md")]]),
        "full disk": lambda: rng.choice([["sweep", str(cfg), "--seeds", "1", "--out", str(work / "cmd_fs_s"), "--force"],
                                         ["calibrate", str(cfg), *cal, "--out", str(work / "cmd_fs_c")],
                                         ["reproduce", "--report", "--out", str(work / "cmd_none"), "--data",
                                          str(work / "cmd_fs_d"), "--page", str(work / "cmd_fs_page.md")]]),
        "overdamped": lambda: ["run", str(cfg), "--out", str(work / "cmd_od"), "--force", "--set",
                               f"params.gamma_n={rng.uniform(30, 60):.1f}", "--set",
                               f"scene.dt={rng.uniform(0.012, 0.02):.4f}"],
    }
    rows = []
    kinds = list(makers)
    read_only(run, True)
    read_only(ro, True)
    try:
        for case in range(n):
            kind = kinds[case % len(kinds)]
            args = makers[kind]()
            # a full disk as one process sees it: a file-size limit below the first file it writes
            fsize = rng.randint(16, 200) if kind == "full disk" else None
            q = subprocess.run(_cli(*args, "--quiet", fsize=fsize), env=env, capture_output=True, text=True,
                               timeout=900, cwd=str(target))
            bad = _one_line_exit(q, (2,))
            err = q.stderr.strip()
            lines = err.splitlines()
            # one error line, the last (calibrate's progress lines on stderr may come before it)
            if not bad and (sum(ln.startswith("jaxgran: error") for ln in lines) != 1
                            or not lines[-1].startswith("jaxgran: error")):
                bad = "more than one line: " + " | ".join(lines[-2:])
            if not bad and fsize:
                left = [str(x) for x in work.rglob("*") if x.name.endswith((".tmp", ".sweep-new")) or ".tmp." in x.name]
                if left:
                    bad = "left behind: " + ", ".join(left[:3])
            outcome = "CRASH" if bad.startswith(("died", "traceback", "more")) else "SILENT" if bad else "refused"
            msg = bad or (err.splitlines()[-1] if err else "")
            rows.append(dict(case=case, kind=kind, file="(command)", file_kind=args[0], what=" ".join(args)[:200],
                             outcome=outcome, message=msg[:300]))
            log(f"faults: {kind} {case}: {args[0]}: {outcome} {msg[:160]}")
    finally:
        read_only(run, False)
        read_only(ro, False)
    return rows


def native_cache_cases(n: int, rng: random.Random, work: Path, log=print) -> list:
    """A damaged native library in a copy of the cache (truncated, a flipped byte, zeroed): a run must
    rebuild it (or refuse in one line), never crash (it used to die of SIGBUS, silently)."""
    so = library_path()
    rows = []
    if not so.exists():
        log("faults: native cache: no library built here; skipped")
        return rows
    cfg = work / "faults_native.toml"
    cfg.write_text(TINY.replace("revolutions = 0.06", "revolutions = 0.01"))
    for case in range(n):
        cache = work / f"native_cache{case}"
        shutil.rmtree(cache, ignore_errors=True)
        cache.mkdir()
        for f in so.parent.glob(so.name + "*"):
            shutil.copy(f, cache / f.name)
        lib = cache / so.name
        blob = bytearray(lib.read_bytes())
        how = rng.choice(["truncate", "flip", "zero"])
        if how == "truncate":
            blob = blob[: rng.randrange(1, len(blob))]
        elif how == "flip":
            blob[rng.randrange(len(blob))] ^= 0xFF
        else:
            k = rng.randrange(len(blob) - 4096)
            blob[k:k + 4096] = bytes(4096)
        lib.write_bytes(bytes(blob))
        env = dict(os.environ, JAX_PLATFORMS="cpu", JAXGRAN_CACHE=str(cache))
        q = subprocess.run(_cli("run", str(cfg), "--out", str(work / f"native_run{case}"), "--force", "--quiet",
                                "--no-plots"), env=env, capture_output=True, text=True, timeout=1800)
        bad = _one_line_exit(q, (0, 2))
        outcome = "CRASH" if bad else ("rebuilt" if q.returncode == 0 else "refused")
        rows.append(dict(case=case, kind="native cache", file=so.name, file_kind="native library",
                         what=f"{how}, then jaxgran run", outcome=outcome, message=(bad or "")[:300]))
        log(f"faults: native cache {case}: {how}: {outcome} {bad[:160]}")
        shutil.rmtree(cache, ignore_errors=True)
    return rows


def table(rows) -> str:
    outcomes = ("refused", "unchanged", "bit-identical", "honoured", "rebuilt", "SILENT", "CRASH")
    keys = sorted({(r["kind"], r["file_kind"]) for r in rows})
    lines = ["| fault | file | cases | " + " | ".join(outcomes) + " |", "|---|---|---|" + "---|" * len(outcomes)]
    for kind, fk in keys:
        sel = [r for r in rows if (r["kind"], r["file_kind"]) == (kind, fk)]
        lines.append(f"| {kind} | {fk} | {len(sel)} | " + " | ".join(str(sum(r["outcome"] == o for r in sel))
                                                                     for o in outcomes) + " |")
    tot = [sum(r["outcome"] == o for r in rows) for o in outcomes]
    lines.append(f"| all | | {len(rows)} | " + " | ".join(map(str, tot)) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=200, help="random damage cases")
    p.add_argument("--kills", type=int, default=4,
                   help="random stop-and-resume cases (SIGKILL, SIGINT, SIGTERM; subprocesses)")
    p.add_argument("--fsize", type=int, default=2, help="runs under a random file-size limit, then continued")
    p.add_argument("--grids", type=int, default=40, help="--grid cases over random configuration keys")
    p.add_argument("--commands", type=int, default=8,
                   help="commands given a linked, current or read-only folder, or an overdamped contact")
    p.add_argument("--native", type=int, default=1,
                   help="runs with a damaged native library in a copy of the cache (each rebuilds it: minutes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/faults")
    a = p.parse_args(argv)
    if min(a.cases, a.kills, a.fsize, a.grids, a.commands, a.native) < 0:
        print("jaxgran faults: error: --cases, --kills, --fsize, --grids, --commands and --native must be >= 0",
              file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(a.seed)
    t0 = time.perf_counter()
    ref_dir = make_run(out / "reference")
    other = make_run(out / "other_seed", seed=4)
    rows = damage_cases(ref_dir, a.cases, rng, out, other=other)
    rows += kill_cases(a.kills, rng, out, fsize=a.fsize) if a.kills or a.fsize else []
    rows += grid_cases(a.grids, rng)
    rows += command_cases(a.commands, rng, out) if a.commands else []
    rows += native_cache_cases(a.native, rng, out) if a.native else []
    bad = [r for r in rows if r["outcome"] in ("SILENT", "CRASH")]
    md = table(rows)
    (out / "faults.json").write_text(json.dumps(dict(seed=a.seed, seconds=round(time.perf_counter() - t0, 1),
                                                     rows=rows), indent=1))
    (out / "faults.md").write_text(md)
    print(md)
    print(f"jaxgran faults: {len(rows)} cases, {len(bad)} silent or crashed, "
          f"{time.perf_counter() - t0:.0f} s; {out / 'faults.json'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
