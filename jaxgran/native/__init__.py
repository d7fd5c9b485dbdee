"""Native (C++) CPU kernels for pair forces, walls and the pair-array rebuild (XLA FFI).

The pure-jnp code (:meth:`jaxgran.integrate.Engine.pair_forces` plus a scatter,
:mod:`jaxgran.walls`, the sweep builder) is the reference: it runs on every
backend and is what ``jax.grad`` differentiates.  On the CPU, XLA splits the pair
law into ~25 loops over the pair array (no multi-output fusion on CPU), so
jaxgran also carries ``pairs.cc`` (the same law and the scatter in one loop, split
over XLA's intra-op threads), ``walls.cc`` (cylinder and caps; both share
``law.h``), ``build.cc`` (a column-sweep builder, ~2 ms per rebuild of a
9,415-particle bed instead of ~14 ms, same contract: :func:`build_pairs`) and
``integrate.cc`` (the leapfrog update and the rebuild trigger in one loop whose bits
do not depend on XLA's thread count: :func:`leapfrog_kernel`).

* The shared library is compiled on first use with the system C++ compiler
  (about a minute) into ``$JAXGRAN_CACHE`` (default ``~/.cache/jaxgran``), keyed by the
  sources, jaxlib, the compiler's identity, the flags and the CPU; written atomically,
  under a lock file (concurrent first runs compile once), with a timeout; messages go to
  stderr.  The first :class:`jaxgran.driver.Simulation` that may use the kernels runs a
  numerical self-test (native against jnp forces on a small settled bed,
  :func:`jaxgran.core.check_native`) once per library; a library that fails it is not
  used.  (The test lives in the driver because it needs the engine, which sits above
  these kernels: the import graph has no cycle, ``tests/test_imports.py``.)
* ``JAXGRAN_NATIVE=0`` switches it off; without a compiler, or on a GPU, the
  reference path runs (a warning says why, once); ``JAXGRAN_NATIVE=1`` makes a
  failed build an error.
* The kernels here are pure functions of arrays (`pair_kernel(scene)`, `wall_kernel(scene)`,
  `build_pairs(geometry, ...)`); they are given no engine or builder object.
* Differentiation and forward-mode tangents go through the reference code: the engine
  (`jaxgran.integrate.with_reference_jvp`) wraps each kernel
  (a ``custom_jvp`` whose rule is the jnp kernel's own JVP), so gradients are
  those of the reference law; the primal values come from the native kernel.
* vmap reaches each kernel as one call for the whole batch (``vmap_method="broadcast_all"``): the
  members run side by side on the intra-op threads (``parallel.h``, ``batch_members``), each with
  the bits of its own unbatched call.
"""
from __future__ import annotations

# by concern: build.py (compiler, cache key, lock, compile), kernels.py (load, FFI, the kernels);
# the kernels' self-test against the engine is jaxgran.core.check_native (it needs the engine)
from .build import build, library_path  # noqa: F401
from .kernels import (FLAG_CAPS, FLAG_DAMPING, FLAG_FRICTION, FLAG_PERIODIC, FLAG_ROUGH,  # noqa: F401
                      FLAG_SPIN, HISTORY_CODES, NORMAL_CODES, available, build_pairs, effect_flags,
                      leapfrog_kernel, pair_kernel, pair_scopes, packed, reason, refuse, scopes, self_test_marker, supports,
                      wall_kernel, wall_scopes)
