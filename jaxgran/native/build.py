"""Build and cache of the native kernels' shared library: the compiler, the cache key (sources,
jaxlib, compiler, flags, CPU), a lock between processes, the compile itself (atomic, with a
timeout).  Loading and calling it: :mod:`jaxgran.native.kernels`."""
from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

SRCS = [Path(__file__).with_name(n) for n in ("pairs.cc", "walls.cc", "build.cc", "integrate.cc")]
HEADERS = [Path(__file__).with_name(n) for n in ("law.h", "parallel.h", "registry.h")]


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
    # -fno-math-errno -fno-trapping-math: square roots inline (no errno call) and a division or
    # root under a condition may be evaluated on every lane and selected, so the pair law's lanes
    # vectorise (pairs.cc, lanes_law).  Neither changes a value: IEEE roots and quotients, NaNs
    # propagated; only errno and the floating-point exception flags, which nothing here reads.
    return ["-O3", *march, "-fno-math-errno", "-fno-trapping-math", "-shared", "-fPIC", "-std=c++17", "-w"]


def library_path() -> Path:
    """Cache path of the library, keyed by everything that changes the binary: sources,
    jaxlib (the FFI headers), compiler identity, flags, machine and CPU."""
    import jaxlib
    cxx = _compiler()
    src = b"".join(f.read_bytes() for f in SRCS + HEADERS)
    ident = "|".join([jaxlib.__version__, _compiler_id(cxx), " ".join(_flags()), platform.machine(), _cpu_id()])
    key = hashlib.sha256(src + ident.encode()).hexdigest()[:16]
    cache = Path(os.environ.get("JAXGRAN_CACHE", Path.home() / ".cache" / "jaxgran"))
    return cache / f"jaxgran_pairs_{key}.so"


def say(msg):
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


def digest_path(so: Path) -> Path:
    return so.with_name(so.name + ".sha256")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verified(so: Path) -> bool:
    """Whether the cached library is the one its build wrote: its SHA-256 equals the digest file
    written beside it (a truncated or overwritten library, loaded, crashes the process with SIGBUS
    and no message; one from before digests has none and is rebuilt)."""
    try:
        return digest_path(so).read_text().strip() == _sha256(so)
    except OSError:
        return False


def build(verbose: bool = False, timeout: float = None) -> Path:
    """Compile the kernels (if not cached) and return the library path.

    One process compiles while others wait on a lock file next to the library and then
    use its result; the compiler is stopped after ``timeout`` seconds
    (``$JAXGRAN_BUILD_TIMEOUT``, default 900).  A cached library is used only if it matches its
    digest; one that does not (truncated, changed, or cached before digests) is said so in one
    line and rebuilt."""
    so = library_path()
    if so.exists() and verified(so):
        return so
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set CXX or install g++)")
    timeout = float(os.environ.get("JAXGRAN_BUILD_TIMEOUT", 900) if timeout is None else timeout)
    so.parent.mkdir(parents=True, exist_ok=True)
    with _file_lock(so.with_name(so.name + ".lock")):
        if so.exists() and verified(so):      # another process built it while this one waited
            return so
        if so.exists():
            say(f"jaxgran: the cached native library {so} does not match its digest (truncated, changed, or "
                f"cached before digests): rebuilding it")
            so.unlink()
        return _compile(cxx, so, timeout, verbose)


def _compile(cxx, so: Path, timeout: float, verbose: bool) -> Path:
    """Compile into a temporary file, write its digest, then rename both into place (atomic: a
    concurrent or killed build never leaves half a library that passes the check)."""
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=so.parent)
    os.close(fd)
    objs = tempfile.mkdtemp(dir=so.parent, prefix=".objects-")
    # one compiler per source file, side by side (the kernels' template instantiations make each file
    # a minute of work; on two cores this halves the first build), then one link
    jobs = [[cxx, *_flags(), "-c", "-I", jax.ffi.include_dir(), str(src), "-o", str(Path(objs) / f"{src.stem}.o")]
            for src in SRCS]
    link = [cxx, *_flags(), *(j[-1] for j in jobs), "-o", tmp]
    if verbose:
        say("jaxgran: compiling the native CPU kernels once (a few minutes): "
            + " & ".join(" ".join(j) for j in jobs) + "; " + " ".join(link))
    try:
        _run_all(cxx, jobs, timeout, parallel=max(1, min(len(jobs), os.cpu_count() or 1)))
        _run_all(cxx, [link], timeout, parallel=1)
        dg = digest_path(so)
        dg_tmp = dg.with_name(dg.name + ".tmp")
        dg_tmp.write_text(_sha256(Path(tmp)) + "\n")
        os.replace(dg_tmp, dg)
        os.replace(tmp, so)          # atomic: a concurrent or killed build never leaves half a library
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        shutil.rmtree(objs, ignore_errors=True)
    return so


def _run_all(cxx, cmds, timeout: float, parallel: int):
    """Run the compiler commands, ``parallel`` at a time, all within ``timeout`` seconds; the first
    failure stops the rest and is raised with the compiler's message."""
    deadline = time.monotonic() + timeout
    todo, running = list(cmds), []
    try:
        while todo or running:
            while todo and len(running) < parallel:
                running.append(subprocess.Popen(todo.pop(0), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                text=True))
            p = running[0]
            try:
                _, err = p.communicate(timeout=max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                raise RuntimeError(f"{cxx} did not finish within {timeout:.0f} s (JAXGRAN_BUILD_TIMEOUT)") from None
            running.pop(0)
            if p.returncode != 0:
                raise RuntimeError(f"{cxx} failed ({p.returncode}):\n{err[-2000:]}")
    finally:
        for p in running:
            p.kill()
            p.wait()
