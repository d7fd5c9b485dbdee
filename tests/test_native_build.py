"""The native library's build: one compile under concurrency, a timeout, a cache key that
follows the compiler, messages on stderr, and the numerical self-test.

A fake compiler (a shell script) stands in for g++ so that these run in seconds."""
import os
import subprocess
import sys
import textwrap

import pytest

from jaxgran import native


def _fake_cxx(tmp_path, sleep=1.0, version="fake-c++ 1.0"):
    log = tmp_path / "calls.txt"
    cxx = tmp_path / "fakecxx"
    cxx.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        if [ "$1" = "--version" ]; then echo "{version}"; exit 0; fi
        case " $* " in *" -c "*) echo object >> {log};; *) echo link >> {log};; esac
        sleep {sleep}
        out=""; prev=""
        for a in "$@"; do [ "$prev" = "-o" ] && out="$a"; prev="$a"; done
        echo binary > "$out"
    """))
    cxx.chmod(0o755)
    return cxx, log


def test_concurrent_first_builds_compile_once(tmp_path):
    cxx, log = _fake_cxx(tmp_path, sleep=2.0)
    env = dict(os.environ, CXX=str(cxx), JAXGRAN_CACHE=str(tmp_path / "cache"))
    code = "from jaxgran import native; print(native.build())"
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-500:] for o in outs]
    assert len({o[0].strip() for o in outs}) == 1
    assert log.read_text().count("link") == 1            # one build: its sources compiled side by side, one link
    import importlib
    assert log.read_text().count("object") == len(importlib.import_module("jaxgran.native.build").SRCS)


def test_build_timeout_is_a_clear_error_and_leaves_no_library(tmp_path, monkeypatch):
    cxx, _ = _fake_cxx(tmp_path, sleep=20)
    monkeypatch.setenv("CXX", str(cxx))
    monkeypatch.setenv("JAXGRAN_CACHE", str(tmp_path / "cache"))
    with pytest.raises(RuntimeError, match="JAXGRAN_BUILD_TIMEOUT"):
        native.build(timeout=1)
    assert not list((tmp_path / "cache").glob("*.so"))


def test_cache_key_follows_compiler_and_messages_go_to_stderr(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JAXGRAN_CACHE", str(tmp_path / "cache"))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, _ = _fake_cxx(tmp_path / "a", sleep=0, version="fake 1")
    b, _ = _fake_cxx(tmp_path / "b", sleep=0, version="fake 2")
    monkeypatch.setenv("CXX", str(a))
    pa = native.library_path()
    monkeypatch.setenv("CXX", str(b))
    pb = native.library_path()
    assert pa != pb                          # a compiler upgrade is a new library
    capsys.readouterr()
    native.build(verbose=True)
    out = capsys.readouterr()
    assert out.out == "" and "compiling the native CPU kernels" in out.err


@pytest.mark.skipif(not native.available(), reason="native kernels unavailable (no C++ compiler)")
def test_self_test_passes_on_the_real_library_and_catches_a_wrong_kernel(monkeypatch):
    import jax
    from jaxgran import core
    with jax.enable_x64(True):
        assert core.native_self_test() is None
    real = native.pair_kernel

    def off_by_a_ppm(scene):
        f = real(scene)
        return lambda *args: jax.tree_util.tree_map(lambda a: a * (1 + 1e-6), f(*args))

    monkeypatch.setattr(native, "pair_kernel", off_by_a_ppm)
    with jax.enable_x64(True):
        msg = core.native_self_test()
    assert msg and "differs from the jnp reference" in msg


def test_a_truncated_cached_library_is_rebuilt_not_loaded(tmp_path, monkeypatch, capsys):
    """A truncated (or overwritten) library in the cache used to be loaded as it was and crash
    every run with SIGBUS and no message.  The build writes the library's digest beside it; a
    library that does not match is said so in one line and rebuilt."""
    cxx, log = _fake_cxx(tmp_path, sleep=0.0)
    monkeypatch.setenv("CXX", str(cxx))
    monkeypatch.setenv("JAXGRAN_CACHE", str(tmp_path / "cache"))
    import importlib
    B = importlib.import_module("jaxgran.native.build")
    so = B.build()
    assert B.verified(so) and log.read_text().count("link") == 1
    assert B.build() == so and log.read_text().count("link") == 1      # cached and verified: no compile
    so.write_bytes(so.read_bytes()[:3])                                      # truncated
    assert not B.verified(so)
    capsys.readouterr()
    assert B.build() == so and log.read_text().count("link") == 2
    err = capsys.readouterr().err
    assert "does not match its digest" in err and "rebuilding" in err and err.count("\n") == 1
    assert B.verified(so)
    B.digest_path(so).unlink()                                              # a library cached before digests
    assert B.build() == so and log.read_text().count("link") == 3
