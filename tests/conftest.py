import os
import numpy as np
import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jaxgran as jg  # noqa: E402  (changes nothing global; see the fixture below)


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
