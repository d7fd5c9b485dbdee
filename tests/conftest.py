import os
import numpy as np
import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jaxgran as jg  # noqa: E402  (changes nothing global; see the fixture below)


def pytest_configure(config):
    """One XLA compilation cache per test process, shared with the jaxgran processes its tests
    start (they inherit the environment): many tests run the same small scenes, and compiling is
    most of such a run (a tiny `jaxgran run`: 12.2 s, 6.5 s with its programs cached).  A test-only
    choice, in a folder of the process's own, removed at its end, never the library's: importing
    jaxgran changes nothing global.  One folder per pytest-xdist worker (the controller runs no
    test), since jax writes its entries in place and a reader beside a writer would see half an
    entry.  ``JAXGRAN_TEST_XLA_CACHE=0`` runs the suite without it."""
    if os.environ.get("JAXGRAN_TEST_XLA_CACHE", "1") == "0" or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        return
    import atexit
    import shutil
    import tempfile
    import jax
    folder = tempfile.mkdtemp(prefix="jaxgran-tests-xla-")
    atexit.register(shutil.rmtree, folder, True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    # two processes a test starts side by side may still meet at one entry: jax then compiles
    # anew and warns; the warning must not reach the stderr that tests read line by line
    os.environ["PYTHONWARNINGS"] = ",".join(
        w for w in (os.environ.get("PYTHONWARNINGS"), "ignore:Error reading persistent compilation cache entry")
        if w)
    config.addinivalue_line("filterwarnings", "ignore:Error reading persistent compilation cache entry")
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(autouse=True)
def _x64_for_test_code():
    """Test code compares against float64 references with its own jnp arrays, so it runs
    with 64-bit types on; jaxgran itself switches them on only inside its entry points, and
    tests/test_precision.py checks the library from a fresh process with x64 off."""
    import jax
    with jax.enable_x64(True):
        yield
