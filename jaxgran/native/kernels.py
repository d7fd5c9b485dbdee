"""The native kernels as pure JAX functions (XLA FFI): loading and registering the library
(:mod:`jaxgran.native.build` makes it), which scenes it supports, and the pair, wall and
rebuild kernels.  The package docstring (:mod:`jaxgran.native`) says how they relate to the
jnp reference."""
from __future__ import annotations

import contextlib
import os
import threading
import warnings
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp

from .. import submodels as _sm
from ..errors import ConfigError
from .build import build, library_path
from ..walls import bump_lattice, bump_phase

_lock = threading.Lock()
# whether the library is loaded (None: not tried yet) and why not; a test may replace it to retry
load_state = {"loaded": None, "why": None}
# codes, flag bits and argument layouts from the sub-model registry, which also writes
# them for the C++ side (registry.h): one source for both
NORMAL_CODES = {n: m.native for n, m in _sm.NORMAL.items() if m.native is not None}
HISTORY_CODES = {n: m.native for n, m in _sm.HISTORY.items() if m.native is not None}
ROLLING_CODES = {n: m.native for n, m in _sm.ROLLING.items() if m.native is not None}
# bits of the kernels' ``flags`` attribute; each picks a template instance
FLAG_DAMPING, FLAG_FRICTION, FLAG_SPIN, FLAG_PERIODIC, FLAG_ROUGH, FLAG_CAPS = (_sm.FLAGS[n] for n in _sm.FLAG_BITS)


def native_threads() -> int:
    """``$JAXGRAN_NATIVE_THREADS``: the native kernels' thread count (0 or unset: every core)."""
    raw = os.environ.get("JAXGRAN_NATIVE_THREADS", "0").strip() or "0"
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        raise ConfigError(f"JAXGRAN_NATIVE_THREADS = {raw!r} is not allowed: expected an integer >= 0 "
                          f"(0: every core)")
    return n


def effect_flags(scene) -> int:
    """The ``flags`` attribute the pair kernel is called with for ``scene``."""
    return ((FLAG_DAMPING if scene.damping else 0) | (FLAG_FRICTION if scene.friction else 0)
            | (FLAG_SPIN if scene.spin else 0) | (FLAG_PERIODIC if scene.periodic_z else 0))


def model_codes(scene) -> dict:
    """The sub-models' codes the kernels are called with (attributes ``normal``, ``hcode``: the
    history model, ``rcode``: the rolling model), from the registry's entries.  The attribute names
    are no effect names, so the lowered text of a scene names only the effects it has."""
    return dict(normal=np.int64(NORMAL_CODES[scene.normal]), hcode=np.int64(HISTORY_CODES[scene.history]),
                rcode=np.int64(ROLLING_CODES[scene.rolling]))


def pair_scopes(scene):
    """Nested named scopes of the native pair call: the sub-models compiled into it, by name
    (so the lowered program names the effects it has, as on the jnp path)."""
    return ["native_pairs", f"normal_{scene.normal}"] + [
        n for n, f in (("damping", scene.damping), ("friction", scene.friction),
                       ("history", scene.history != "none")) if f] + _rolling_scope(scene)


def _rolling_scope(scene):
    return [_sm.ROLLING[scene.rolling].effect] if scene.rolling != "none" else []


@contextlib.contextmanager
def scopes(names):
    with contextlib.ExitStack() as stack:
        for n in names:
            stack.enter_context(jax.named_scope(n))
        yield


def available() -> bool:
    """True when the native kernels are built, loaded and registered (CPU only) and have not
    failed their self-test (:func:`self_test_marker`)."""
    with _lock:
        if load_state["loaded"] is not None:
            return load_state["loaded"]
        why = None
        if os.environ.get("JAXGRAN_NATIVE", "1") == "0":
            why = "JAXGRAN_NATIVE=0"
        elif jax.default_backend() != "cpu":
            why = f"backend is {jax.default_backend()}"
        so = None
        if why is None:
            try:
                import ctypes
                so = build(verbose=True)
                lib = ctypes.cdll.LoadLibrary(str(so))
                for kind in ("pair_forces", "cylinder_forces", "build_pairs", "leapfrog"):
                    for suffix in ("f32", "f64"):
                        name = f"jaxgran_{kind}_{suffix}"
                        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(lib, name)), platform="cpu")
            except Exception as e:   # no compiler, headers or loader: the reference path still works
                if os.environ.get("JAXGRAN_NATIVE") == "1":
                    load_state["loaded"], load_state["why"] = False, f"{type(e).__name__}: {e}"
                    raise
                why = f"{type(e).__name__}: {e}"
        load_state["loaded"], load_state["why"] = why is None, why
    if why is not None and why != "JAXGRAN_NATIVE=0" and not why.startswith("backend is"):
        # a failure (not a choice): say so once
        if os.environ.get("JAXGRAN_NATIVE") == "1":
            raise RuntimeError(f"jaxgran: native CPU kernels requested (JAXGRAN_NATIVE=1) but unavailable: {why}")
        warnings.warn(f"jaxgran: native CPU kernels unavailable, using the jnp kernels ({why})")
    return why is None


def self_test_marker() -> Path:
    """The file beside the library that says it passed the self-test against the jnp law
    (:func:`jaxgran.core.check_native` runs the test: it needs the engine, which sits above
    the kernels)."""
    so = library_path()
    return so.with_name(so.name + ".ok")


def refuse(why: str):
    """Turn the native kernels off in this process (a failed self-test), saying why once."""
    with _lock:
        load_state["loaded"], load_state["why"] = False, why
    if os.environ.get("JAXGRAN_NATIVE") == "1":
        raise RuntimeError(f"jaxgran: native CPU kernels requested (JAXGRAN_NATIVE=1) but unavailable: {why}")
    warnings.warn(f"jaxgran: native CPU kernels unavailable, using the jnp kernels ({why})")


def reason() -> str | None:
    """Why the native kernels are off (None when they are on)."""
    available()
    return load_state["why"]


def supports(scene) -> bool:
    return _sm.native_supports(scene.contact)


def coefficient_table(params, dt_):
    """The pair kernel's coefficient table: (S*S, N_COEFFS) rows of every species pair's coefficients."""
    return jnp.stack([jnp.asarray(getattr(params, k), dt_).reshape(-1)
                      for k in _sm.COEFFS], 1)


def _wall_tables(params, dt_):
    """The wall kernel reads the diagonal of an (S, S) table: put the wall tables there."""
    return jnp.stack([jnp.diag(params.wall_table(k).astype(dt_)).reshape(-1)
                      for k in _sm.COEFFS], 1)


def packed(F, T, spin):
    """(F, T) as the native kernels' accumulator layout: (N, 6) with spin, else (N, 3)."""
    if not spin:
        return F
    return jnp.concatenate([F, jnp.zeros_like(F) if T is None else T], 1)


def wall_kernel(scene):
    """The native cylinder + caps kernel of ``scene``, a pure function
    ``(params, pos, vel, om, parts, wall_u, t) -> (acc, wall_u or None)`` (acc: (N, 6) with
    spin, else (N, 3)); the same law as :func:`jaxgran.walls.cylinder_forces` and
    :func:`~jaxgran.walls.cap_forces` (law.h).  No derivative rule: the engine gives it the
    jnp walls' (``custom_jvp``)."""
    cyl = scene.cylinder
    spin = scene.spin
    H = scene.history_width if cyl.rough else 0     # the wall's history columns: the pairs' layout
    hist = H > 0
    flags = effect_flags(scene) | (FLAG_ROUGH if cyl.rough else 0) | (FLAG_CAPS if scene.caps else 0)
    attrs = dict(**model_codes(scene), flags=np.int64(flags), threads=np.int64(native_threads()))

    dth, nz, dz = bump_lattice(cyl) if cyl.lined else (1.0, 1, 1.0)

    def native(params, pos, vel, om, parts, wall_u, t):
        dt_ = pos.dtype
        N = pos.shape[0]
        phi0 = bump_phase(params.omega, t, dt_)
        vals = dict(dt=scene.dt, u_reset=params.u_reset, epsilon=params.epsilon, L=cyl.L, R=cyl.R,
                    omega=params.omega, bumps=cyl.bumps if cyl.lined else 0.0, phi0=phi0, dth=dth, nz=nz, dz=dz)
        scal = jnp.stack([jnp.asarray(vals[k], dt_) for k in _sm.WALL_SCALARS])
        dummy = jnp.zeros((1, 3), dt_)
        name = "jaxgran_cylinder_forces_" + ("f64" if dt_ == jnp.float64 else "f32")
        # the new wall history is written over the old (walls.cc reads each row before writing it), so
        # the loop carries it in one buffer instead of copying the kernel's output back every step
        call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((N, 6 if spin else 3), dt_),
                                       jax.ShapeDtypeStruct((N, H) if hist else (1, 3), dt_)),
                                vmap_method="broadcast_all", input_output_aliases={5: 1} if hist else None)
        acc, u = call(pos, vel, om if spin else dummy, parts.diameter, parts.species.astype(jnp.int32),
                      wall_u if hist else dummy, _wall_tables(params, dt_), scal, **attrs)
        return acc, (u if hist else None)

    return native


def wall_scopes(scene):
    """Named scopes of the native wall call: the walls and sub-models compiled into it."""
    cyl = scene.cylinder
    names = (["native_walls", "cylinder" if cyl.rough else "cylinder_smooth"] + (["bumps"] if cyl.lined else [])
             + (["caps"] if scene.caps else []))
    tang = [n for n, on in (("friction", scene.friction), ("history", scene.history != "none")) if on and cyl.rough]
    return (names + [f"normal_{scene.normal}"] + (["damping"] if scene.damping else []) + tang
            + (_rolling_scope(scene) if cyl.rough else []))


def pair_kernel(scene):
    """The native pair kernel of ``scene``, a pure function
    ``(params, pos, vel, om, parts, pairs) -> (acc, u_new or None)``: the pair law and its
    scatter onto particles in one loop; the same contract as the reference path
    (:meth:`jaxgran.integrate.Engine.pair_accumulate_ref`), whose derivatives the engine
    gives it."""
    spin = scene.spin
    H = scene.history_width
    hist = H > 0
    periodic = bool(scene.periodic_z)
    L = float(scene.cylinder.L) if periodic else 0.0
    attrs = dict(**model_codes(scene), flags=np.int64(effect_flags(scene)),
                 threads=np.int64(native_threads()))

    def native(params, pos, vel, om, parts, pairs):
        dt_ = pos.dtype
        N, P = pos.shape[0], pairs.i.shape[0]
        W = 6 if spin else 3
        tab = coefficient_table(params, dt_)
        vals = dict(dt=scene.dt, u_reset=params.u_reset, epsilon=params.epsilon, L=L)
        scal = jnp.stack([jnp.asarray(vals[k], dt_) for k in _sm.PAIR_SCALARS])
        dummy = jnp.zeros((1, 3), dt_)
        name = "jaxgran_pair_forces_" + ("f64" if dt_ == jnp.float64 else "f32")
        # the new history is written over the old (pairs.cc reads each slot before writing it): one
        # buffer for the loop's carry, no copy of the (P, H) array per step
        call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((N, W), dt_),
                                       jax.ShapeDtypeStruct((P, H) if hist else (1, 3), dt_)),
                                vmap_method="broadcast_all", input_output_aliases={7: 1} if hist else None)
        acc, u = call(pos, vel, om if spin else dummy, parts.diameter, parts.species.astype(jnp.int32),
                      pairs.i.astype(jnp.int32), pairs.j.astype(jnp.int32),
                      pairs.u if hist else dummy, tab, scal, **attrs)
        return acc, (u if hist else None)

    return native


# bits of the leapfrog kernel's ``flags`` (integrate.cc, LF_*)
LEAPFROG_SPIN, LEAPFROG_WALLS, LEAPFROG_GRAVITY, LEAPFROG_FROZEN, LEAPFROG_PERIODIC = 1, 2, 4, 8, 16


def leapfrog_kernel(scene, walls: bool):
    """The native leapfrog update and rebuild trigger of ``scene``, a pure function
    ``(params, pos, vel, om, parts, ref_position, acc_pairs, acc_walls) -> (pos, vel, om, need, bad)``:
    :meth:`jaxgran.integrate.Engine.integrate`'s update from the kernels' accumulators (``acc_walls``
    ignored unless ``walls``), :func:`jaxgran.neighbours.needs_rebuild` at the new positions and the
    step's check (``bad``: :meth:`jaxgran.integrate.Engine.bad_code` of the new state, int32 (2,)), in
    loops whose arithmetic does not depend on any thread count (integrate.cc says why).  No derivative
    rule: the engine gives it the jnp update's (``custom_jvp``)."""
    spin = scene.spin
    periodic = bool(scene.periodic_z)
    grav = "gravity" in scene.effects
    L = float(scene.cylinder.L) if periodic else 0.0
    limit = (0.5 * scene.skin) ** 2
    margin = scene.d_max
    if scene.cylinder is not None:
        inf = float("inf")
        zlo, zhi = (-margin, scene.cylinder.L + margin) if scene.caps else (-inf, inf)
        # the bounds as Engine.bad_code compares them: R + margin in double, rounded once to the state's dtype
        domain = [1.0, scene.cylinder.R + margin, zlo, zhi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    else:
        domain = None

    def native(params, pos, vel, om, parts, ref, accp, accw):
        dt_ = pos.dtype
        frozen = spin and parts.spin_free is not None
        flags = ((LEAPFROG_SPIN if spin else 0) | (LEAPFROG_WALLS if walls else 0) | (LEAPFROG_GRAVITY if grav else 0)
                 | (LEAPFROG_FROZEN if frozen else 0) | (LEAPFROG_PERIODIC if periodic else 0))
        dt = jnp.asarray(scene.dt, dt_)
        g = jnp.asarray(params.gravity, dt_).reshape(3) if grav else jnp.zeros((3,), dt_)
        scal = jnp.concatenate([jnp.stack([dt, jnp.asarray(L, dt_), jnp.asarray(limit, dt_)]), g])
        if domain is not None:
            dom = jnp.asarray(domain, dt_)
        else:   # a box: lo - margin and hi + margin as Engine.bad_code computes them
            dom = jnp.concatenate([jnp.zeros((4,), dt_), jnp.asarray(scene.domain_lo, dt_) - margin,
                                   jnp.asarray(scene.domain_hi, dt_) + margin])
        dummy = jnp.zeros((1, 3), dt_)
        name = "jaxgran_leapfrog_" + ("f64" if dt_ == jnp.float64 else "f32")
        call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct(pos.shape, dt_), jax.ShapeDtypeStruct(vel.shape, dt_),
                                       jax.ShapeDtypeStruct(om.shape if spin else (1, 3), dt_),
                                       jax.ShapeDtypeStruct((1,), jnp.int32), jax.ShapeDtypeStruct((2,), jnp.int32)),
                                # each particle's new position, velocity and spin are written over its old
                                # ones after they are read (integrate.cc): the loop carries them in place
                                vmap_method="broadcast_all", input_output_aliases={0: 0, 1: 1, 2: 2})
        # dt / m and dt / I as arrays: loop-invariant, so XLA computes them once outside the stepped loop
        x, v, o, need, bad = call(pos, vel, om if spin else dummy, accp, accw if walls else dummy, parts.mass,
                                  dt / parts.mass, dt / parts.inertia if spin else jnp.zeros((1,), dt_),
                                  parts.spin_free.astype(jnp.int32) if frozen else jnp.zeros((1,), jnp.int32),
                                  ref, scal, dom, flags=np.int64(flags), threads=np.int64(native_threads()))
        return x, v, (o if spin else om), need[0] > 0, bad

    return native


def build_pairs(geometry, periodic: bool, position, diameter, old_i, old_j, capacity: int, active=None):
    """Pairs within d_ij + skin with the native column sweep: (i, j, src, count).

    ``active`` (a bool scalar, per member under vmap; default True): False skips the build and
    returns an empty array (i = j = N, src = -1, count 0), for a batch member whose caller keeps
    its old pairs.

    ``geometry`` = (lo (3,), box (3,), cutoff, skin) of the builder's domain, ``periodic``:
    wrap along z with the box length.
    ``src[s]`` is the slot of pair s in the old array (or -1); ``count`` the
    number of pairs found (> capacity means overflow).  No gradient flows
    through positions here (pair membership is discrete)."""
    position = jax.lax.stop_gradient(position)
    diameter = jax.lax.stop_gradient(diameter)
    dt_ = position.dtype
    lo, box, cutoff, skin = geometry
    geo = np.concatenate([lo, box, np.full(3, cutoff), [skin]]).astype(np.float64)
    name = "jaxgran_build_pairs_" + ("f64" if dt_ == jnp.float64 else "f32")
    i32 = jnp.int32
    call = jax.ffi.ffi_call(name, (jax.ShapeDtypeStruct((capacity,), i32), jax.ShapeDtypeStruct((capacity,), i32),
                                   jax.ShapeDtypeStruct((capacity,), i32), jax.ShapeDtypeStruct((1,), i32)),
                            vmap_method="broadcast_all")
    act = jnp.ones((1,), i32) if active is None else jnp.reshape(jnp.asarray(active).astype(i32), (1,))
    pi, pj, src, n = call(position, diameter.astype(dt_), old_i.astype(i32), old_j.astype(i32),
                          jnp.asarray(geo), act, periodic=np.int64(bool(periodic)),
                          threads=np.int64(native_threads()))
    return pi, pj, src, n[0]
