"""jaxgran: differentiable, vectorised DEM of granular matter in JAX."""
# Importing jaxgran changes nothing global: 64-bit JAX types are switched on only
# inside jaxgran's own entry points (jaxgran/precision.py explains why and how).
#
# The names below load on first use (PEP 562), so that ``import jaxgran`` and the command
# line start without JAX: an interrupt or an error while JAX loads is then handled by the
# command line's own one-line reporting.
import importlib

__version__ = "0.1.0"

_NAMES = {
    "ConfigError": "errors",
    **{k: "scene" for k in ("ContactModel", "Cylinder", "Params", "Plane", "Scene", "Species", "D_SMALL",
                            "default_params", "make_scene")},
    **{k: "state" for k in ("State", "Particles", "Pairs")},
    **{k: "driver" for k in ("Simulation", "SimulationError", "make_particles", "simulate", "overflowed")},
    **{k: "integrate" for k in ("BATCH_AXIS", "rollout")},
    "PairList": "neighbours",
    "Run": "runner",
}
_MODULES = ("core", "calibration", "cluster", "initial", "scenes", "neighbours", "measures", "config", "io",
            "native", "precision", "contact", "driver", "ensemble", "integrate", "outcomes", "plots", "report",
            "reproduce", "runner", "scene", "sensitivity", "state", "submodels", "table1", "walls", "cli", "errors",
            "harness")

__all__ = sorted(_NAMES) + list(_MODULES)


def __getattr__(name):
    if name in _NAMES:
        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    elif name in _MODULES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'jaxgran' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
