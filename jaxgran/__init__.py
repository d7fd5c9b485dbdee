"""jaxgran: differentiable, vectorised DEM of granular matter in JAX."""
# Importing jaxgran changes nothing global: 64-bit JAX types are switched on only
# inside jaxgran's own entry points (jaxgran/precision.py explains why and how).
from .scene import (ConfigError, ContactModel, Cylinder, Params, Plane, Scene, Species,
                    D_SMALL, default_params, make_scene)
from .state import State, Particles, Pairs
from .driver import Simulation, SimulationError, make_particles, simulate, overflowed
from .integrate import BATCH_AXIS, Engine, rollout
from .neighbours import PairList
__version__ = "0.1.0"

from . import initial, scenes, neighbours, measures, config, io, native, precision  # noqa: F401,E402
from .runner import Run  # noqa: F401,E402
