import os
import numpy as np
import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jaxgran as jg  # noqa: E402  (changes nothing global; see the fixture below)


def pytest_configure(config):
    """One XLA compilation cache per test process: many tests run the same small scenes, and
    compiling is most of such a run.  A test-only choice, in a folder of the process's own, removed
    at its end, never the library's: importing jaxgran changes nothing global.  One folder per
    pytest-xdist worker (the controller runs no test), since jax writes its entries in place and a
    reader beside a writer would see half an entry.  ``JAXGRAN_TEST_XLA_CACHE=0`` runs the suite
    without it.

    The cache is no longer shared with the processes the tests start (it was, through the
    environment, until session 14): on an AVX-512 (Zen 4) machine a child loading an entry that the
    test process wrote logged `cpu_aot_loader.cc: Loading XLA:CPU AOT result. Target machine feature
    +prefer-no-gather ...` on its stderr, which tests read line by line, and the two pinned job
    processes of `reproduce --jobs 2` did not write a checkpoint within 300 s (10 s without the shared
    cache): tests/test_reliability.py::test_read_only_folders_are_one_line_before_any_work and
    tests/test_reproduce_jobs.py::test_sigterm_to_reproduce_stops_its_job_processes_at_a_checkpoint
    failed there, at the session's first commit too.  The children compile for themselves."""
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
