"""Run files (HDF5), exports, and the file-system primitives every writer shares: atomic text
files (:func:`write_text_atomic`), the writability probe (:func:`unwritable`), the output-folder
check, the staged folder and its atomic swap (:func:`staging`, :func:`replace_folder`,
:func:`exchange`) and the run locks (:func:`lock_run`).

A run folder (format ``jaxgran-run``, version 3)::

    run.h5            attrs: format, version, config (TOML text of the run), effects,
                      n_particles, steps_per_revolution, dt, omega, jaxgran, jax, kernel, builder,
                      native_library, complete, wall_s, snapshot_files, record_files,
                      record_rows, digest
      /particles/     diameter (N,), species (N,) int32 (0 small, 1 big), mass, inertia
      /series/, /spacetime/   empty (the rows are in the records segments)
      /checkpoint/    the complete State (pairs and contact history included), in its own
                      dtype, and attrs step and capacity_{pairs,window,neighbours,cells}
    records/NNNNNN.h5 the rows measured since the previous checkpoint, attrs row0, digest:
      /series/        revolutions, step, wall_s, S_a, S_r, bands, kinetic, kinetic_rot,
                      repose_deg, surface_speed, ...                       (rows,)
      /spacetime/     axial (rows, n_axial_slices), radial (rows, n_depth_slices),
                      surface_big, surface_small (rows, n_x_columns)  big volume fractions / heights
    snapshots/NNNNNN.h5   one time each (below)

``run.h5``'s attributes ``record_files`` and ``record_rows`` say how many segments and rows
belong to the run; :func:`read_run` concatenates them into ``series`` and ``spacetime``
(version 1 kept them in ``run.h5`` itself, and is still read).  So nothing written is ever
rewritten except the checkpoint (the state, linear in N): the bytes a run writes grow
linearly with its length.

Snapshots (version 2) live beside it, one file each, written once:
``snapshots/000000.h5, 000001.h5, ...`` (group ``/snapshots/``: revolutions, step,
position (N, 3), velocity (N, 3), omega (N, 3) if the scene has spins; float32), and
``run.h5``'s attribute ``snapshot_files`` says how many of them belong to the run as of
its checkpoint (later ones, written before a crash, are ignored and rewritten on resume).
:func:`read_run` stacks them into ``snapshots`` (K, N, 3) as version 1 stored them.
So a checkpoint rewrites the series and the state, not every snapshot so far: the bytes
written over a run grow linearly with its snapshots, not with their square.

Integrity: every file (``run.h5``, each records segment, each snapshot) carries the attribute
``digest``, a SHA-256 over all its attributes and datasets, computed from what was written; every
read recomputes it, and a mismatch is a one-line :class:`RunFileError` naming the file (files of
earlier versions carry none and are read as before).  The checkpoint's arrays also carry HDF5's
Fletcher-32 checksums.

Atomicity: every file is written to ``NAME.tmp``, flushed and fsynced, and then renamed
over ``NAME`` with ``os.replace`` (atomic on POSIX); the snapshot files are on disk
before the ``run.h5`` that counts them.  A process killed at any moment leaves either
the previous complete run or the new one.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import h5py
import jax.numpy as jnp

from .scene import ConfigError
from .state import Pairs, Particles, State
from .precision import x64

FORMAT, VERSION = "jaxgran-run", 3
SNAPSHOT_DIR, RECORDS_DIR = "snapshots", "records"


def flat_state(state: State) -> dict:
    out = {}
    for f in dataclasses.fields(State):
        v = getattr(state, f.name)
        if v is None:
            continue
        if isinstance(v, (Particles, Pairs)):
            for g in dataclasses.fields(v):
                w = getattr(v, g.name)
                if w is not None:
                    out[f"{f.name}/{g.name}"] = np.asarray(w)
        else:
            out[f.name] = np.asarray(v)
    return out


def _unflat_state(d: dict) -> State:
    def get(k):
        return jnp.asarray(d[k]) if k in d else None
    parts = Particles(*(get(f"particles/{g.name}") for g in dataclasses.fields(Particles)))
    pairs = Pairs(*(get(f"pairs/{g.name}") for g in dataclasses.fields(Pairs)))
    kw = {}
    for f in dataclasses.fields(State):
        if f.name == "particles":
            kw[f.name] = parts
        elif f.name == "pairs":
            kw[f.name] = pairs
        else:
            kw[f.name] = get(f.name)
    return State(**kw)


# "members": an ensemble file's table of member labels (one entry per member and grid key)
GROUPS = ("particles", "series", "spacetime", "snapshots", "members")


def write_atomic(path, data: dict):
    """Write a run dict (see :func:`read_run`) to ``path`` atomically: to ``path.tmp``,
    synced, then renamed.  If writing fails (a full disk, a file-size limit), the
    temporary file is removed, ``path`` keeps its last good version and
    :class:`RunFileError` says so in one line."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        _write(tmp, data)
    except BaseException as e:
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        kept = (f"the last good {path.name} is kept and resumable" if path.exists() else
                f"no earlier {path.name} exists, so there is nothing to resume: run the same command again once "
                f"there is room")
        err = RunFileError(f"{path}: could not write {path.name} ({type(e).__name__}: {why}; is the disk "
                           f"full?); {kept}")
        err.reason = getattr(e, "strerror", None) or why     # for callers that word the failure themselves
        raise err from None
    os.replace(tmp, path)
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
        os.fsync(dfd)
        os.close(dfd)
    except OSError:
        pass


def unwritable(folder):
    """The folder that stops a write into ``folder`` (``folder`` itself, or its nearest existing
    ancestor when it does not exist yet) if it cannot be written, else None (also when nothing of it
    exists)."""
    res = Path(folder).resolve()
    parent = next((p for p in [res, *res.parents] if p.is_dir()), None)
    return parent if parent is not None and not os.access(parent, os.W_OK | os.X_OK) else None


def write_text_atomic(path, text: str, what: str = None):
    """``text`` into ``path`` atomically (a temporary file beside it, then renamed): a full disk, a
    file-size limit or a read-only folder leaves the earlier file as it was, no partial file, and is
    one line (:class:`jaxgran.errors.ConfigError`) naming the file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        kept = "; the earlier one is kept" if path.exists() else "; nothing was written"
        raise _write_failed(tmp, path, e, what or path.name, kept) from None
    return path


def _write_failed(tmp: Path, path: Path, e: OSError, what: str, then: str) -> ConfigError:
    """The one line of a failed write of ``path`` (its temporary ``tmp`` removed): what, why, and ``then``."""
    try:
        tmp.unlink()
    except OSError:
        pass
    return ConfigError(f"{path}: could not write {what} ({e.strerror or type(e).__name__}; a read-only folder or a "
                       f"full disk?){then}")


# The seal: a 512-byte block before the HDF5 image (HDF5 reads it as a user block and skips it)
# holding the SHA-256 of the image.  It is checked with plain Python before HDF5 parses anything:
# some damaged headers send libhdf5 into an endless loop at the first attribute read (found by the
# fault suite), which no digest inside the file can catch.
SEAL = b"JAXGRAN-SHA256 "
SEAL_SIZE = 512
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _seal_block(image: bytes) -> bytes:
    head = SEAL + hashlib.sha256(image).hexdigest().encode() + b"\n"
    return head + bytes(SEAL_SIZE - len(head))


def seal(path):
    """Recompute the seal of a file edited in place (a tool that knows the format; the files'
    digests and the run's checks still apply)."""
    path = Path(path)
    data = path.read_bytes()
    image = data[SEAL_SIZE:] if data.startswith(SEAL) else data
    path.write_bytes(_seal_block(image) + image)


def check_seal(path, what="run file", advice=None):
    """Refuse a sealed file whose bytes do not match its seal, before HDF5 opens it.  A file of
    the layouts before seals (the HDF5 signature at byte 0) passes to the checks after opening."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(SEAL_SIZE + len(HDF5_SIGNATURE))
            if head.startswith(SEAL):
                want = head[len(SEAL):len(SEAL) + 64].decode("ascii", "replace")
                fh.seek(SEAL_SIZE)
                h = hashlib.sha256()
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
                ok = h.hexdigest() == want
            else:
                # the HDF5 image where a sealed file has it, but no seal: the seal is what is damaged
                ok = head[SEAL_SIZE:SEAL_SIZE + len(HDF5_SIGNATURE)] != HDF5_SIGNATURE
    except OSError:
        return          # the open below says what is wrong with it
    if not ok:
        raise RunFileError(f"{path}: this {what} is damaged (its bytes do not match their checksum, the seal "
                           f"before its HDF5 image); it was not changed. " + (
                               advice or "A damaged run file cannot be resumed: start again with --force, or "
                                         "restore a copy"))


def _write(tmp, data):
    # the file is built in memory and written with plain os.write: a full disk or a file-size
    # limit is then one OSError here, never an HDF5 write failing inside h5py's deallocators
    # (which printed a traceback per object and could crash the process)
    image = _image(data)
    image = _seal_block(image) + image
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(image)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def _image(data) -> bytes:
    """The bytes of the HDF5 file holding ``data`` (see :func:`write_atomic`)."""
    with h5py.File(f"jaxgran-image-{id(data)}", "w", driver="core", backing_store=False) as f:
        for k, v in data["attrs"].items():
            f.attrs[k] = v
        for grp in GROUPS:
            if grp in ("snapshots", "members") and grp not in data:
                continue
            g = f.create_group(grp)
            for k, v in data.get(grp, {}).items():
                g.create_dataset(k, data=np.asarray(v), compression=None if np.asarray(v).size < 4096 else "gzip",
                                 compression_opts=None if np.asarray(v).size < 4096 else 1)
        if data.get("checkpoint") is not None:
            g = f.create_group("checkpoint")
            for k, v in flat_state(data["checkpoint"]).items():
                # a checksum on every array of the checkpoint: a flipped bit fails the read on resume
                g.create_dataset(k, data=v, fletcher32=v.ndim > 0 and v.size > 0)
            for k, v in data.get("checkpoint_attrs", {}).items():
                g.attrs[k] = v
        f.flush()
        # one digest of everything the file holds (attributes included), computed from what was
        # written, so that any later change to any byte that a reader uses is seen
        f.attrs[DIGEST] = digest(f)
        f.flush()
        return f.id.get_file_image()


DIGEST = "digest"
# one identity per run (a random hex string, made when the run is created), in run.h5 and in every
# records segment and snapshot it counts: files of two runs are never combined
RUN_ID = "run_id"


def _canonical(v) -> bytes:
    if isinstance(v, bytes):
        return b"b" + v
    if isinstance(v, str):
        return b"s" + v.encode("utf-8", "surrogatepass")
    a = np.asarray(v)
    if a.dtype.kind in "OUS":
        return b"o" + repr(a.tolist()).encode()
    return a.dtype.str.encode() + repr(a.shape).encode() + np.ascontiguousarray(a).tobytes()


def digest(f) -> str:
    """SHA-256 over every attribute and dataset of an open HDF5 file (but the digest itself)."""
    h = hashlib.sha256()
    names = [""]
    f.visit(names.append)
    for name in sorted(names):
        obj = f[name] if name else f
        h.update(b"\0" + name.encode())
        for k in sorted(obj.attrs):
            if name == "" and k == DIGEST:
                continue
            h.update(b"\1" + k.encode() + _canonical(obj.attrs[k]))
        if isinstance(obj, h5py.Dataset):
            h.update(b"\2" + _canonical(obj[()]))
    return h.hexdigest()


def verify(f, path, what="run file", advice=None):
    """Refuse a file whose digest does not match its contents (files of earlier versions carry
    none and are read as before)."""
    want = f.attrs.get(DIGEST)
    if want is None:
        return
    if isinstance(want, bytes):
        want = want.decode()
    if digest(f) != str(want):
        raise RunFileError(f"{path}: this {what} is damaged (its contents do not match their checksum); it was not "
                           f"changed. " + (advice or "A damaged run file cannot be resumed: start again with --force, "
                                                     "or restore a copy"))


class RunFileError(ConfigError):
    """A run file that cannot be read or written (damaged, not a run, disk full).  One line."""


def snapshot_path(run_dir, index: int) -> Path:
    return Path(run_dir) / SNAPSHOT_DIR / f"{index:06d}.h5"


def _identity(run_id):
    return {} if run_id is None else {RUN_ID: str(run_id)}


def write_snapshot(run_dir, index: int, snap: dict, run_id=None):
    """Write snapshot ``index`` of a run (arrays of one time) atomically, once, stamped with the
    run's identity."""
    path = snapshot_path(run_dir, index)
    path.parent.mkdir(exist_ok=True)
    write_atomic(path, dict(attrs=dict(format=FORMAT, version=VERSION, kind="snapshot", index=index,
                                       **_identity(run_id)),
                            snapshots={k: np.asarray(v) for k, v in snap.items()}))


def records_path(run_dir, index: int) -> Path:
    return Path(run_dir) / RECORDS_DIR / f"{index:06d}.h5"


def write_records(run_dir, index: int, series: dict, spacetime: dict, row0: int, run_id=None):
    """Write the measured rows since the last checkpoint (rows ``row0 ...``) as segment
    ``index``, atomically, once, stamped with the run's identity."""
    path = records_path(run_dir, index)
    path.parent.mkdir(exist_ok=True)
    write_atomic(path, dict(attrs=dict(format=FORMAT, version=VERSION, kind="records", index=index, row0=row0,
                                       **_identity(run_id)),
                            series={k: np.asarray(v) for k, v in series.items()},
                            spacetime={k: np.asarray(v) for k, v in spacetime.items()}))


def _counted(run_path: Path, path_of, count: int, what: str, run_id=None):
    """The ``count`` files (``path_of(dir, k)``) that ``run_path`` counts, opened in turn; each
    must carry a digest (files of the layouts before digests excepted) and, where the run has an
    identity, the same identity: a file copied from another run is refused, never combined."""
    for k in range(count):
        p = path_of(run_path.parent, k)
        if not p.exists():
            raise RunFileError(f"{p}: {what} {k} of {count} that {run_path.name} counts is missing; the run "
                               f"file was not changed")
        check_seal(p, what, advice=f"{run_path.name} and its checkpoint are not affected, but the run's {what}s "
                                   f"are incomplete: restore a copy of this file")
        try:
            f = h5py.File(p, "r")
        except (OSError, RuntimeError) as e:
            raise RunFileError(f"{p}: {what} {k} of the run cannot be read ({type(e).__name__}); {run_path.name} "
                               f"and its checkpoint are not affected, but the run's {what}s are incomplete: restore "
                               f"a copy of this file") from None
        with f:
            advice = (f"{run_path.name} and its checkpoint are not affected, but the run's {what}s are incomplete: "
                      f"restore a copy of this file")
            if f.attrs.get(DIGEST) is None and int(f.attrs.get("version", 0)) >= VERSION:
                raise RunFileError(f"{p}: this {what} carries no checksum, which every {what} of this layout has; "
                                   f"it was not changed. {advice}")
            verify(f, p, what, advice=advice)
            theirs = f.attrs.get(RUN_ID)
            theirs = theirs.decode() if isinstance(theirs, bytes) else theirs
            if run_id is not None and theirs != run_id:
                raise RunFileError(f"{p}: this {what} belongs to another run (run id {theirs or 'none'}, not "
                                   f"{run_id} of {run_path.name}); it was not changed and is not combined with "
                                   f"this run: restore this run's own file")
            yield f


def _read_records(run_path: Path, count: int, rows: int, run_id=None):
    series, spacetime = {}, {}
    for f in _counted(run_path, records_path, count, "record segment", run_id):
        for grp, out in (("series", series), ("spacetime", spacetime)):
            for name in f[grp]:
                out.setdefault(name, []).append(f[grp][name][()])
    cat = lambda d: {k: np.concatenate(v)[:rows] for k, v in d.items()}   # noqa: E731
    return cat(series), cat(spacetime)


def _read_snapshots(run_path: Path, count: int, arrays: bool, run_id=None) -> dict:
    out = {}
    for f in _counted(run_path, snapshot_path, count, "snapshot", run_id):
        for name in f["snapshots"]:
            if arrays or name in ("revolutions", "step"):
                out.setdefault(name, []).append(f["snapshots"][name][()])
    return {k: np.stack(v) for k, v in out.items()}


@x64
def read_run(path, checkpoint=True, snapshots=True) -> dict:
    """Read ``run.h5`` into a dict with keys attrs, particles, series, spacetime,
    snapshots, checkpoint (a :class:`State`) and checkpoint_attrs.  ``snapshots=False``
    reads only the snapshots' times (revolutions, step), not their arrays.

    A damaged, truncated or foreign file, or a checkpoint whose checksum fails, raises
    :class:`RunFileError` naming the file; nothing is written."""
    path = Path(path)
    if path.is_dir():
        path = path / "run.h5"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no run file here")
    try:
        return _read_run(path, checkpoint, snapshots)
    except RunFileError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise RunFileError(f"{path}: not a readable jaxgran run file ({type(e).__name__}: {why}); it was not "
                           f"changed. A damaged file cannot be resumed: start again with --force, or restore a copy")


def _read_run(path, checkpoint, snapshots=True):
    out = {}
    check_seal(path)
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise RunFileError(f"{path}: not a jaxgran run file (format = {f.attrs.get('format')!r}); it was not changed")
        kind = f.attrs.get("kind")
        if kind in ("snapshot", "records"):
            raise RunFileError(f"{path}: a jaxgran {kind} file, not a run's run.h5 (the run is the run.h5 in "
                               f"the folder above); it was not changed")
        if f.attrs.get(DIGEST) is None and int(f.attrs.get("version", 0)) >= VERSION:
            raise RunFileError(f"{path}: this run file carries no checksum, which every run file of this layout has; "
                               f"it was not changed. It cannot be resumed: start again with --force, or restore a copy")
        verify(f, path)
        out["attrs"] = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
        run_id = out["attrs"].get(RUN_ID)
        run_id = run_id.decode() if isinstance(run_id, bytes) else run_id
        for grp in GROUPS:
            out[grp] = {k: f[grp][k][()] for k in f[grp]} if grp in f else {}
        if "record_files" in f.attrs:
            out["series"], out["spacetime"] = _read_records(path, int(f.attrs["record_files"]),
                                                            int(f.attrs["record_rows"]), run_id)
        if "snapshot_files" in f.attrs:
            out["snapshots"] = _read_snapshots(path, int(f.attrs["snapshot_files"]), snapshots, run_id)
        out["checkpoint"] = None
        if checkpoint and "checkpoint" in f:
            g = f["checkpoint"]
            d = {}
            g.visititems(lambda name, obj: d.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
            out["checkpoint"] = _unflat_state(d)
            out["checkpoint_attrs"] = {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}
    return out


def export_xyz(run: dict, path, every: int = 1):
    """Snapshots as extended XYZ (OVITO, ParaView, ASE): one frame per snapshot.

    Columns: ``type`` (``small`` / ``big``: OVITO's particle types; ASE keeps them as the
    ``type`` array and reads the atoms as dummy symbols ``X``, not as chemical elements),
    position, radius, velocity as ``velo`` (OVITO) and as ``masses`` + ``momenta`` (ASE's
    ``get_velocities()``), the angular velocity as ``omega`` where the run has spins; the frame
    line carries the time as ``Time`` in revolutions (``Time_unit="revolutions"``), ``Step`` and
    ``Time_MD`` (in MD time units, step x dt), a cell around the drum and ``pbc`` (``F F T`` for an
    axially periodic drum).  Units: MD (docs/model.md, 'Units')."""
    if int(every) < 1:
        raise ConfigError(f"every = {every}: expected an integer >= 1 (keep every k-th snapshot)")
    snaps = run["snapshots"]
    if not snaps or "position" not in snaps:
        raise ConfigError("this run has no snapshots to export")
    d = np.asarray(run["particles"]["diameter"])
    sp = np.asarray(run["particles"]["species"])
    m = np.asarray(run["particles"]["mass"], float)
    names = np.where(sp == sp.max(), "big", "small") if sp.max() > 0 else np.full(sp.shape, "small")
    import tomllib
    cfg = tomllib.loads(run["attrs"]["config"])
    D, L = cfg["scene"]["D"], cfg["scene"]["L"]
    pbc = "F F T" if cfg["scene"].get("ends") == "periodic" else "F F F"
    lattice = f'Lattice="{D + 2} 0 0 0 {D + 2} 0 0 0 {L}" Origin="{-(D + 2) / 2} {-(D + 2) / 2} 0"'
    pos, vel = snaps["position"], snaps["velocity"]
    spin = snaps.get("omega")
    dt = float(run["attrs"].get("dt", cfg["scene"].get("dt", 0.0)))
    props = "type:S:1:pos:R:3:radius:R:1:velo:R:3:masses:R:1:momenta:R:3" + (":omega:R:3" if spin is not None else "")
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"-o {path}: is a directory; give a file name, e.g. {path / 'snapshots.xyz'}")
    tmp = Path(str(path) + ".tmp")
    try:
        with open(tmp, "w") as fh:
            for k in range(0, pos.shape[0], every):
                fh.write(f"{len(d)}\n")
                step = int(snaps["step"][k]) if "step" in snaps else -1
                fh.write(f'{lattice} Properties={props} Time={snaps["revolutions"][k]:.6f} Time_unit="revolutions" '
                         f'Step={step} Time_MD={step * dt:.6f} pbc="{pbc}"\n')
                cols = [pos[k], 0.5 * d, vel[k], m, m[:, None] * vel[k]] + ([spin[k]] if spin is not None else [])
                rows = np.column_stack(cols)
                for name, r in zip(names, rows):
                    fh.write(name + " " + " ".join(f"{x:.7g}" for x in r) + "\n")
        os.replace(tmp, path)
    except OSError as e:
        raise _write_failed(tmp, path, e, "the export", ": choose another place with -o FILE") from None
    return path


# ------------------------------------------------ the file-system primitives (one module: here)
def exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where the system
    cannot (then the caller falls back on two renames)."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), RENAME_EXCHANGE)
    return rc == 0


def replace_folder(new: Path, out: Path):
    """Put the staged folder ``new`` in the place of ``out`` (which may not exist), whole: one
    atomic exchange where the system has it (``out`` is never missing), else two renames."""
    if not out.exists():
        os.replace(new, out)
        return
    if exchange(new, out):
        shutil.rmtree(new)
        return
    old = out.parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    os.replace(out, old)
    os.replace(new, out)
    shutil.rmtree(old)


def check_output_folder(out: Path):
    """A run's output folder must be a folder of its own: not a symbolic link (``--force`` would
    replace the link, not the run it points to, and the run's lock would be another file), not the
    current folder or one above it (``--out .`` with ``--force`` would replace the working folder),
    and writable.  One line, before any work."""
    out = Path(out)
    if out.is_symlink():
        raise ConfigError(f"output {str(out)!r} is a symbolic link (to {os.readlink(out)!r}): give the folder itself "
                          f"as --out")
    res = out.resolve()
    cwd = Path.cwd().resolve()
    if res == cwd or res in cwd.parents or out.name in ("", ".", ".."):
        raise ConfigError(f"output {str(out)!r} is the current folder or one above it: a run needs a folder of its "
                          f"own, e.g. --out runs/NAME")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output {str(out)!r} is a file: expected a directory (use another --out)")
    parent = unwritable(out)
    if parent is not None:
        raise ConfigError(f"output {str(out)!r} cannot be written ({parent} is read-only): choose another --out")


def staging(out: Path) -> Path:
    """The hidden folder beside ``out`` where a new run is built before it replaces ``out``."""
    return out.parent / f".{out.name}.new"


_LOCKS = {}


def _lock_path(out) -> Path:
    """The lock file of the run ``out``: beside the folder the path resolves to (a symbolic link to a run
    folder must not be a way around it)."""
    res = Path(out).resolve()
    return res.parent / f".{res.name}.lock"


def lock_run(out: Path):
    """An exclusive lock on the run ``out`` (a hidden file beside it, so that it survives the
    folder's replacement), held until the process ends or :func:`unlock_run`; a second process
    writing the same run gets a clear error (within one process the lock is shared)."""
    import atexit
    import fcntl
    path = _lock_path(out)
    if str(path) in _LOCKS:
        return _LOCKS[str(path)]
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(f"{out}: another jaxgran process is writing this run (lock {path}); "
                              f"wait for it to finish or stop it first") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        # the holder removed the file between our open and our lock: lock the new one instead
        os.close(fd)
    if not _LOCKS:
        atexit.register(_release_locks)
    _LOCKS[str(path)] = fd
    return fd


def unlock_run(out: Path):
    """Release this process's lock on the run ``out`` (:func:`lock_run`), removing its file while still
    holding it, as at exit; nothing where this process holds none.  ``jaxgran reproduce`` releases each
    job when it is done with it: a queue of many jobs held every finished one until it exited, so a
    second process could not continue a job the first had long finished with (session 15's campaign
    queue stopped on one)."""
    path = str(_lock_path(out))
    fd = _LOCKS.pop(path, None)
    if fd is not None:
        _drop_lock(path, fd)


def _drop_lock(path, fd):
    """Remove a lock file while still holding it (so that no other process can lock the removed
    file; see the inode check in :func:`lock_run`), then release it."""
    try:
        os.unlink(path)
    except OSError:
        pass
    try:
        os.close(fd)
    except OSError:
        pass


def _release_locks():
    """At exit: remove the lock files this process holds (:func:`_drop_lock`)."""
    for path, fd in list(_LOCKS.items()):
        _drop_lock(path, fd)
    _LOCKS.clear()
