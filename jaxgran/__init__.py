"""jaxgran: differentiable, vectorised DEM of granular matter in JAX."""
import jax as _jax

# float64 must be available for the float64 mode and gradient checks; every
# array jaxgran makes carries the scene's dtype explicitly, so float32 scenes
# stay float32 (tested in tests/test_engine.py).
_jax.config.update("jax_enable_x64", True)

from .scene import (ConfigError, ContactModel, Cylinder, Params, Plane, Scene, Species,  # noqa: E402
                    D_SMALL, default_params, make_scene)
from .state import State, Particles, Pairs  # noqa: E402
from .driver import Simulation, SimulationError, make_particles  # noqa: E402
from .integrate import Engine  # noqa: E402
__version__ = "0.1.0"

from . import initial, scenes, neighbours, measures, config, io, native  # noqa: E402,F401
from .runner import Run  # noqa: E402,F401
