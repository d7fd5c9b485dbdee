"""Native (C++) CPU kernels for pair forces, walls and the pair-array rebuild (XLA FFI).

The pure-jnp code (:meth:`jaxgran.integrate.Engine.pair_forces` plus a scatter,
:mod:`jaxgran.walls`, the sweep builder) is the reference: it runs on every
backend and is what ``jax.grad`` differentiates.  On the CPU, XLA splits the pair
law into ~25 loops over the pair array (no multi-output fusion on CPU), so
jaxgran also carries ``pairs.cc`` (the same law and the scatter in one loop, split
over XLA's intra-op threads), ``walls.cc`` (cylinder and caps; both share
``law.h``) and ``build.cc`` (a column-sweep builder, ~2 ms per rebuild of a
9,415-particle bed instead of ~14 ms, same contract: :func:`build_pairs`).

* The shared library is compiled on first use with the system C++ compiler
  (about a minute) into ``$JAXGRAN_CACHE`` (default ``~/.cache/jaxgran``), keyed by the
  sources, jaxlib, the compiler's identity, the flags and the CPU; written atomically,
  under a lock file (concurrent first runs compile once), with a timeout; messages go to
  stderr.  The first :class:`jaxgran.driver.Simulation` that may use the kernels runs a
  numerical self-test (native against jnp forces on a small settled bed,
  :func:`jaxgran.driver.check_native`) once per library; a library that fails it is not
  used.  (The test lives in the driver because it needs the engine, which sits above
  these kernels: the import graph has no cycle, ``tests/test_imports.py``.)
* ``JAXGRAN_NATIVE=0`` switches it off; without a compiler, or on a GPU, the
  reference path runs (a warning says why, once); ``JAXGRAN_NATIVE=1`` makes a
  failed build an error.
* The kernels here are pure functions of arrays (`pair_kernel(scene)`, `wall_kernel(scene)`,
  `build_pairs(geometry, ...)`); they are given no engine or builder object.
* Differentiation and forward-mode tangents go through the reference code: the engine
  (`jaxgran.integrate.with_reference_jvp`) wraps each kernel
  (a ``custom_jvp`` whose rule is the jnp kernel's own JVP), so gradients are
  those of the reference law; the primal values come from the native kernel.
  vmap runs the native call once per batch member.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp

from .. import submodels as _sm
from ..walls import bump_lattice, bump_phase

_SRCS = [Path(__file__).with_name(n) for n in ("pairs.cc", "walls.cc", "build.cc")]
_HEADERS = [Path(__file__).with_name(n) for n in ("law.h", "parallel.h", "registry.h")]
_lock = threading.Lock()
_state = {"loaded": None, "why": None}
# codes, flag bits and argument layouts from the sub-model registry, which also writes
# them for the C++ side (registry.h): one source for both
NORMAL_CODES = {n: m.native for n, m in _sm.NORMAL.items() if m.native is not None}
HISTORY_CODES = {n: m.native for n, m in _sm.HISTORY.items() if m.native is not None}
# bits of the kernels' ``flags`` attribute; each picks a template instance
FLAG_DAMPING, FLAG_FRICTION, FLAG_SPRING, FLAG_PROJECTED, FLAG_SPIN, FLAG_PERIODIC, FLAG_ROUGH, FLAG_CAPS = (
    _sm.FLAGS[n] for n in _sm.FLAG_BITS)


def effect_flags(scene) -> int:
    """The ``flags`` attribute the pair kernel is called with for ``scene``."""
    return ((FLAG_DAMPING if scene.damping else 0) | (FLAG_FRICTION if scene.friction else 0)
            | (FLAG_SPRING if scene.history == "spring" else 0)
            | (FLAG_PROJECTED if scene.history == "spring_projected" else 0)
            | (FLAG_SPIN if scene.spin else 0) | (FLAG_PERIODIC if scene.periodic_z else 0))


def pair_scopes(scene):
    """Nested named scopes of the native pair call: the sub-models compiled into it, by name
    (so the lowered program names the effects it has, as on the jnp path)."""
    return ["native_pairs", f"normal_{scene.normal}"] + [
        n for n, f in (("damping", scene.damping), ("friction", scene.friction),
                       ("history", scene.history != "none")) if f]


@contextlib.contextmanager
def scopes(names):
    with contextlib.ExitStack() as stack:
        for n in names:
            stack.enter_context(jax.named_scope(n))
        yield


def _cpu_id() -> str:
    """The CPU's identity as the compiler's -march=native sees it (x86: model and flags;
    ARM: implementer, part and features)."""
    keys = ("model name", "flags", "Features", "CPU implementer", "CPU architecture", "CPU variant", "CPU part")
    try:
        with open("/proc/cpuinfo") as f:
            seen, lines = set(), []
            for ln in f:
                k = ln.split(":")[0].strip()
                if k in keys and k not in seen:
                    seen.add(k)
                    lines.append(ln)
        if lines:
            return "".join(lines)
    except OSError:
        pass
    return platform.processor() + platform.machine()


def _compiler():
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")


def _compiler_id(cxx) -> str:
    """``cxx --version``'s first line and the binary's path (a compiler upgrade is a new library)."""
    if cxx is None:
        return "none"
    try:
        r = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30)
        return f"{os.path.realpath(shutil.which(cxx) or cxx)}: {r.stdout.splitlines()[0] if r.stdout else r.returncode}"
    except (OSError, subprocess.SubprocessError) as e:
        return f"{cxx}: {type(e).__name__}"


def _flags():
    march = ["-march=native"] if platform.machine() in ("x86_64", "AMD64", "aarch64", "arm64") else []
    return ["-O3", *march, "-shared", "-fPIC", "-std=c++17", "-w"]


def library_path() -> Path:
    """Cache path of the library, keyed by everything that changes the binary: sources,
    jaxlib (the FFI headers), compiler identity, flags, machine and CPU."""
    import jaxlib
    cxx = _compiler()
    src = b"".join(f.read_bytes() for f in _SRCS + _HEADERS)
    ident = "|".join([jaxlib.__version__, _compiler_id(cxx), " ".join(_flags()), platform.machine(), _cpu_id()])
    key = hashlib.sha256(src + ident.encode()).hexdigest()[:16]
    cache = Path(os.environ.get("JAXGRAN_CACHE", Path.home() / ".cache" / "jaxgran"))
    return cache / f"jaxgran_pairs_{key}.so"


def _say(msg):
    # stderr: a first `jaxgran bench > out.jsonl` must stay valid JSON lines
    print(msg, file=sys.stderr, flush=True)


@contextlib.contextmanager
def _file_lock(path: Path):
    """An exclusive lock between processes (two first runs must not compile twice at once)."""
    import fcntl
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build(verbose: bool = False, timeout: float = None) -> Path:
    """Compile the kernels (if not cached) and return the library path.

    One process compiles while others wait on a lock file next to the library and then
    use its result; the compiler is stopped after ``timeout`` seconds
    (``$JAXGRAN_BUILD_TIMEOUT``, default 900)."""
    so = library_path()
    if so.exists():
        return so
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set CXX or install g++)")
    timeout = float(os.environ.get("JAXGRAN_BUILD_TIMEOUT", 900) if timeout is None else timeout)
    so.parent.mkdir(parents=True, exist_ok=True)
    with _file_lock(so.with_name(so.name + ".lock")):
        if so.exists():             # another process built it while this one waited
            return so
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=so.parent)
        os.close(fd)
        cmd = [cxx, *_flags(), "-I", jax.ffi.include_dir(), *map(str, _SRCS), "-o", tmp]
        if verbose:
            _say("jaxgran: compiling the native CPU kernels once (about a minute): " + " ".join(cmd))
        try:
            try:
                r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                raise RuntimeError(f"{cxx} did not finish within {timeout:.0f} s (JAXGRAN_BUILD_TIMEOUT)") from None
            if r.returncode != 0:
                raise RuntimeError(f"{cxx} failed ({r.returncode}):\n{r.stderr[-2000:]}")
            os.replace(tmp, so)          # atomic: a concurrent or killed build never leaves half a library
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return so


def available() -> bool:
    """True when the native kernels are built, loaded and registered (CPU only) and have not
    failed their self-test (:func:`self_test_marker`)."""
    with _lock:
        if _state["loaded"] is not None:
            return _state["loaded"]
        why = None
        if os.environ.get("JAXGRAN_NATIVE", "1") == "0":
            why = "JAXGRAN_NATIVE=0"
        elif jax.default_backend() != "cpu":
            why = f"backend is {jax.default_backend()}"
        so = None
        if why is None:
            try:
                import ctypes
                so = build(verbose=True)
                lib = ctypes.cdll.LoadLibrary(str(so))
                for kind in ("pair_forces", "cylinder_forces", "build_pairs"):
                    for suffix in ("f32", "f64"):
                        name = f"jaxgran_{kind}_{suffix}"
                        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(lib, name)), platform="cpu")
            except Exception as e:   # no compiler, headers or loader: the reference path still works
                if os.environ.get("JAXGRAN_NATIVE") == "1":
                    _state["loaded"], _state["why"] = False, f"{type(e).__name__}: {e}"
                    raise
                why = f"{type(e).__name__}: {e}"
        _state["loaded"], _state["why"] = why is None, why
    if why is not None and why != "JAXGRAN_NATIVE=0" and not why.startswith("backend is"):
        # a failure (not a choice): say so once
        if os.environ.get("JAXGRAN_NATIVE") == "1":
            raise RuntimeError(f"jaxgran: native CPU kernels requested (JAXGRAN_NATIVE=1) but unavailable: {why}")
        warnings.warn(f"jaxgran: native CPU kernels unavailable, using the jnp kernels ({why})")
    return why is None


def self_test_marker() -> Path:
    """The file beside the library that says it passed the self-test against the jnp law
    (:func:`jaxgran.driver.check_native` runs the test: it needs the engine, which sits above
    the kernels)."""
    so = library_path()
    return so.with_name(so.name + ".ok")


def refuse(why: str):
    """Turn the native kernels off in this process (a failed self-test), saying why once."""
    with _lock:
        _state["loaded"], _state["why"] = False, why
    if os.environ.get("JAXGRAN_NATIVE") == "1":
        raise RuntimeError(f"jaxgran: native CPU kernels requested (JAXGRAN_NATIVE=1) but unavailable: {why}")
    warnings.warn(f"jaxgran: native CPU kernels unavailable, using the jnp kernels ({why})")


def reason() -> str | None:
    """Why the native kernels are off (None when they are on)."""
    available()
    return _state["why"]


def supports(scene) -> bool:
    return _sm.native_supports(scene.contact)


def _tables(params, dt_):
    return jnp.stack([jnp.asarray(getattr(params, k), dt_).reshape(-1)
                      for k in _sm.COEFFS], 1)


def _wall_tables(params, dt_):
    """The wall kernel reads the diagonal of an (S, S) table: put the wall tables there."""
    return jnp.stack([jnp.diag(params.wall_table(k).astype(dt_)).reshape(-1)
                      for k in _sm.COEFFS], 1)


def packed(F, T, spin):
    """(F, T) as the native kernels' accumulator layout: (N, 6) with spin, else (N, 3)."""
    if not spin:
        return F
    return jnp.concatenate([F, jnp.zeros_like(F) if T is None else T], 1)


def wall_kernel(scene):
    """The native cylinder + caps kernel of ``scene``, a pure function
    ``(params, pos, vel, om, parts, wall_u, t) -> (acc, wall_u or None)`` (acc: (N, 6) with
    spin, else (N, 3)); the same law as :func:`jaxgran.walls.cylinder_forces` and
    :func:`~jaxgran.walls.cap_forces` (law.h).  No derivative rule: the engine gives it the
    jnp walls' (``custom_jvp``)."""
    cyl = scene.cylinder
    spin = scene.spin
    hist = scene.history != "none" and cyl.rough
    flags = effect_flags(scene) | (FLAG_ROUGH if cyl.rough else 0) | (FLAG_CAPS if scene.caps else 0)
    attrs = dict(normal=np.int64(NORMAL_CODES[scene.normal]), flags=np.int64(flags))

    dth, nz, dz = bump_lattice(cyl) if cyl.lined else (1.0, 1, 1.0)

    def native(params, pos, vel, om, parts, wall_u, t):
        dt_ = pos.dtype
        N = pos.shape[0]
        phi0 = bump_phase(params.omega, t, dt_)
        vals = dict(dt=scene.dt, u_reset=params.u_reset, epsilon=params.epsilon, L=cyl.L, R=cyl.R,
                    omega=params.omega, bumps=cyl.bumps if cyl.lined else 0.0, phi0=phi0, dth=dth, nz=nz, dz=dz)
        scal = jnp.stack([jnp.asarray(vals[k], dt_) for k in _sm.WALL_SCALARS])
        dummy = jnp.zeros((1, 3), dt_)
        name = "jaxgran_cylinder_forces_" + ("f64" if dt_ == jnp.float64 else "f32")
        call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((N, 6 if spin else 3), dt_),
                                       jax.ShapeDtypeStruct((N if hist else 1, 3), dt_)),
                                vmap_method="sequential")
        acc, u = call(pos, vel, om if spin else dummy, parts.diameter, parts.species.astype(jnp.int32),
                      wall_u if hist else dummy, _wall_tables(params, dt_), scal, **attrs)
        return acc, (u if hist else None)

    return native


def wall_scopes(scene):
    """Named scopes of the native wall call: the walls and sub-models compiled into it."""
    cyl = scene.cylinder
    names = (["native_walls", "cylinder" if cyl.rough else "cylinder_smooth"] + (["bumps"] if cyl.lined else [])
             + (["caps"] if scene.caps else []))
    tang = [n for n, on in (("friction", scene.friction), ("history", scene.history != "none")) if on and cyl.rough]
    return names + [f"normal_{scene.normal}"] + (["damping"] if scene.damping else []) + tang


def pair_kernel(scene):
    """The native pair kernel of ``scene``, a pure function
    ``(params, pos, vel, om, parts, pairs) -> (acc, u_new or None)``: the pair law and its
    scatter onto particles in one loop; the same contract as the reference path
    (:meth:`jaxgran.integrate.Engine.pair_accumulate_ref`), whose derivatives the engine
    gives it."""
    spin = scene.spin
    hist = scene.history != "none"
    periodic = bool(scene.periodic_z)
    L = float(scene.cylinder.L) if periodic else 0.0
    attrs = dict(normal=np.int64(NORMAL_CODES[scene.normal]), flags=np.int64(effect_flags(scene)),
                 threads=np.int64(int(os.environ.get("JAXGRAN_NATIVE_THREADS", "0"))))

    def native(params, pos, vel, om, parts, pairs):
        dt_ = pos.dtype
        N, P = pos.shape[0], pairs.i.shape[0]
        W = 6 if spin else 3
        tab = _tables(params, dt_)
        vals = dict(dt=scene.dt, u_reset=params.u_reset, epsilon=params.epsilon, L=L)
        scal = jnp.stack([jnp.asarray(vals[k], dt_) for k in _sm.PAIR_SCALARS])
        dummy = jnp.zeros((1, 3), dt_)
        name = "jaxgran_pair_forces_" + ("f64" if dt_ == jnp.float64 else "f32")
        call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((N, W), dt_),
                                       jax.ShapeDtypeStruct((P if hist else 1, 3), dt_)),
                                vmap_method="sequential")
        acc, u = call(pos, vel, om if spin else dummy, parts.diameter, parts.species.astype(jnp.int32),
                      pairs.i.astype(jnp.int32), pairs.j.astype(jnp.int32),
                      pairs.u if hist else dummy, tab, scal, **attrs)
        return acc, (u if hist else None)

    return native


def build_pairs(geometry, periodic: bool, position, diameter, old_i, old_j, capacity: int):
    """Pairs within d_ij + skin with the native column sweep: (i, j, src, count).

    ``geometry`` = (lo (3,), box (3,), cutoff, skin) of the builder's domain, ``periodic``:
    wrap along z with the box length.
    ``src[s]`` is the slot of pair s in the old array (or -1); ``count`` the
    number of pairs found (> capacity means overflow).  No gradient flows
    through positions here (pair membership is discrete)."""
    position = jax.lax.stop_gradient(position)
    diameter = jax.lax.stop_gradient(diameter)
    dt_ = position.dtype
    lo, box, cutoff, skin = geometry
    geo = np.concatenate([lo, box, np.full(3, cutoff), [skin]]).astype(np.float64)
    name = "jaxgran_build_pairs_" + ("f64" if dt_ == jnp.float64 else "f32")
    i32 = jnp.int32
    call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((capacity,), i32), jax.ShapeDtypeStruct((capacity,), i32),
                                   jax.ShapeDtypeStruct((capacity,), i32), jax.ShapeDtypeStruct((1,), i32)),
                            vmap_method="sequential")
    pi, pj, src, n = call(position, diameter.astype(dt_), old_i.astype(i32), old_j.astype(i32),
                          jnp.asarray(geo), periodic=np.int64(bool(periodic)))
    return pi, pj, src, n[0]
