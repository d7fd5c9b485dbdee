import os
import numpy as np
import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jaxgran as jg  # noqa: E402  (enables x64)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
