"""64-bit JAX where jaxgran needs it, and nowhere else.

Importing jaxgran does not switch the user's process to 64-bit JAX (``jax_enable_x64``):
that would silently turn every ``jnp.array([1.0])`` in the user's own code into float64.
jaxgran needs 64-bit types in its own work - float64 scenes, and always the neighbour
builder's int64 sort keys and uint64 bit masks - so its public functions and classes run
inside ``jax.enable_x64(True)``, a context that is restored on return.  Arrays they return
keep their dtype (a float32 scene's state is float32, a float64 scene's float64); code of
the user's own that computes on float64 results in float64 needs x64 itself
(``jax.config.update("jax_enable_x64", True)`` or ``with jax.enable_x64(True):``).
The ``jaxgran`` command line runs each command inside the same context.

A jaxgran function reached from outside these wrappers (say, a private method traced in
the user's own ``jax.jit`` without x64) refuses in words (:func:`require`) instead of
running with silently truncated keys or a float32 "float64" scene.
"""
from __future__ import annotations

import functools
import inspect

import jax


def enabled() -> bool:
    return bool(jax.config.jax_enable_x64)


def x64(fn):
    """Run ``fn`` with 64-bit JAX types available (a no-op when they already are)."""
    if getattr(fn, "_jaxgran_x64", False):
        return fn

    @functools.wraps(fn)
    def wrapped(*a, **k):
        if enabled():
            return fn(*a, **k)
        with jax.enable_x64(True):
            return fn(*a, **k)

    wrapped._jaxgran_x64 = True
    return wrapped


def x64_class(cls):
    """Wrap every method defined on ``cls`` (``__init__`` included) with :func:`x64`."""
    for name, v in list(vars(cls).items()):
        if name.startswith("__") and name != "__init__":
            continue
        if isinstance(v, (staticmethod, classmethod)):
            setattr(cls, name, type(v)(x64(v.__func__)))
        elif inspect.isfunction(v):
            setattr(cls, name, x64(v))
    return cls


def require(what: str):
    """Refuse to trace ``what`` without 64-bit types (it would be silently wrong)."""
    if not enabled():
        raise RuntimeError(
            f"jaxgran: {what} needs 64-bit JAX types and was called outside jaxgran's own entry points "
            f"with jax_enable_x64 off; call it through the public API (Simulation, Engine, sensitivity, ...), "
            f"or inside `with jax.enable_x64(True):`")
