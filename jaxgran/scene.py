"""Scenes: an immutable, validated description of what is simulated.

A :class:`Scene` holds everything that fixes the *structure* of the compiled
step (which contact sub-models are on, which walls exist, the time step, the
dtype) plus the default values of the differentiable coefficients
(:class:`Params`).  Per-particle data (diameters, species, masses) live in the
state (:mod:`jaxgran.state`) so that an ensemble of seeds, each with its own
random sizes, runs as one vmapped program over one scene.

Every constructor validates its input and raises :class:`ConfigError` naming the
field, the value and the allowed range before any expensive work is done.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import jax
import jax.numpy as jnp

from . import submodels as _sm
from .errors import ConfigError  # noqa: F401 (re-exported: jaxgran.scene.ConfigError)
from .precision import require

D_SMALL = 2.0 ** (1.0 / 6.0)  # nominal small diameter (MODEL.md)



def _check(cond: bool, name: str, value, allowed: str):
    if not cond:
        raise ConfigError(f"{name} = {value!r} is not allowed: expected {allowed}")


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


# ----------------------------------------------------------------------------
# Differentiable coefficients
# ----------------------------------------------------------------------------
class _ParamsMethods:
    def wall_table(self, name: str):
        """The (S,) particle-wall table of coefficient ``name`` (e.g. ``'mu'``)."""
        t = getattr(self, "wall_" + name)
        return jnp.diagonal(jnp.asarray(getattr(self, name))) if t is None else jnp.asarray(t)

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)

    def astype(self, dtype) -> "Params":
        if np.dtype(dtype) == np.float64:
            require("float64 parameters")
        return jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), self)

    def set_pair(self, name: str, a: int, b: int, value) -> "Params":
        """Return a copy with ``name[a, b] = name[b, a] = value`` (works under trace)."""
        t = getattr(self, name)
        t = t.at[a, b].set(value).at[b, a].set(value)
        return dataclasses.replace(self, **{name: t})


def _params_class():
    """Params, with one species-pair table and one wall table per coefficient of the registry
    (submodels.COEFFS): a sub-model's own coefficients are fields like the paper's."""
    fields = ([(k, jax.Array) for k in _sm.COEFFS]
              + [("u_reset", jax.Array), ("epsilon", jax.Array), ("gravity", jax.Array), ("omega", jax.Array)]
              + [("wall_" + k, Optional[jax.Array], dataclasses.field(default=None)) for k in _sm.COEFFS])
    cls = dataclasses.make_dataclass("Params", fields, bases=(_ParamsMethods,), frozen=True)
    cls.__module__ = __name__
    cls.__qualname__ = "Params"
    cls.__doc__ = """Coefficients the step is differentiable in (and vmappable over).

    Species-pair tables are ``(S, S)`` symmetric arrays, one per coefficient of the sub-model
    registry (``jaxgran.submodels.COEFFS``: ``k_n``/``gamma_n`` Eqs. 1-2, ``gamma_s``/``mu``
    Eq. 3, ``k_s`` Eq. 5, then the tables of further sub-models, e.g. rolling resistance).
    Particle-wall coefficients are ``(S,)`` tables, one entry per species against the wall
    (``wall_k_n`` ...); ``None`` (the default of each) means the particle's own species-pair
    value, the diagonal entry, read live from the pair table so that a change of the pair table
    reaches the walls too (docs/model.md, "Particle-wall coefficients").  Scalars: ``u_reset``
    (|u| above which the restoring spring resets, Eq. 5), ``epsilon`` (the LJ normal model),
    ``gravity`` (3,), ``omega`` (the drum's angular velocity about +z)."""
    return jax.tree_util.register_dataclass(cls)


Params = _params_class()


PAIR_TABLES = _sm.COEFFS   # the per-pair tables are the contact coefficients, named once (submodels.COEFFS)
WALL_TABLES = tuple("wall_" + k for k in PAIR_TABLES)
# named readings of "the particle-wall values are identical" (docs/model.md)
WALL_READINGS = ("own", "big")


def wall_reading(params: "Params", reading: str) -> dict:
    """The ``wall_*`` tables of a named reading of the particle-wall coefficients.

    ``own``: each particle against the wall takes its own species-pair values (the
    diagonal entries; returned as ``None``, i.e. read live from the pair tables);
    ``big``: every particle takes the big-big values (the last species' diagonal)."""
    if reading not in WALL_READINGS:
        raise ConfigError(f"wall.coefficients = {reading!r} is not allowed: expected one of {WALL_READINGS}")
    if reading == "own":
        return {k: None for k in WALL_TABLES}
    out = {}
    for k in PAIR_TABLES:
        t = np.asarray(getattr(params, k), float)
        out["wall_" + k] = np.full(t.shape[0], t[-1, -1])
    return out


# ----------------------------------------------------------------------------
# Boundaries
# ----------------------------------------------------------------------------
# the curved wall's kinds (named choices; docs/model.md, "Wall readings")
WALL_TYPES = ("smooth", "spheres")
# the fixed spheres' default diameter: the nominal small diameter 2^(1/6)
BUMPS_DEFAULT = 2.0 ** (1.0 / 6.0)
# the default kind of a drum's curved wall (scenes.drum, config wall.type): chosen by the
# wall-reading study, every claim it touches (docs/model.md, "Wall readings")
WALL_DEFAULT_TYPE = "smooth"


@dataclass(frozen=True)
class Cylinder:
    """Rotating cylinder wall of diameter ``D`` about the z axis, ``0 <= z <= L``.

    ``ends='caps'``: flat smooth caps at z = 0 and z = L (only f_r and f_d act);
    ``ends='periodic'``: axial periodicity with period L and no caps.
    ``rough=True``: the curved wall applies the full contact law, using the wall's
    surface velocity Omega z x r_c at the contact point.
    ``wall``: the wall's kind, by name: ``'smooth'`` (geometrically smooth; with
    ``rough=True`` it still carries the contact law's friction and spring) or ``'spheres'``:
    the curved wall also carries a square lattice of fixed spheres of diameter ``bumps``
    (centres on the wall surface, spacing ``bumps``) turning with it, a geometrically rough
    wall (walls.bump_forces); the bump contacts use the pair law without the restoring
    spring.  ``bumps`` is only the spheres' diameter, never a switch.
    """
    D: float
    L: float
    ends: str = "caps"
    rough: bool = True
    wall: str = "smooth"
    bumps: float = BUMPS_DEFAULT

    def __post_init__(self):
        _check(self.wall in WALL_TYPES, "cylinder.wall", self.wall, " or ".join(map(repr, WALL_TYPES)))
        _check(_finite(self.bumps) and 0.5 <= self.bumps <= 4, "cylinder.bumps", self.bumps,
               "a sphere diameter in [0.5, 4] (a wall without spheres is wall='smooth', not bumps = 0)")
        _check(_finite(self.D) and self.D > 0, "cylinder.D", self.D, "a finite diameter > 0")
        _check(_finite(self.L) and self.L > 0, "cylinder.L", self.L, "a finite length > 0")
        _check(self.ends in ("caps", "periodic"), "cylinder.ends", self.ends, "'caps' or 'periodic'")

    @property
    def lined(self) -> bool:
        """Whether the curved wall carries fixed spheres (``wall == 'spheres'``)."""
        return self.wall == "spheres"

    @property
    def R(self) -> float:
        return 0.5 * self.D


@dataclass(frozen=True)
class Plane:
    """Flat wall through ``point`` with unit ``normal`` pointing into the domain."""
    point: Tuple[float, float, float]
    normal: Tuple[float, float, float]
    rough: bool = False

    def __post_init__(self):
        p = np.asarray(self.point, float)
        n = np.asarray(self.normal, float)
        _check(p.shape == (3,) and _finite(p), "plane.point", self.point, "3 finite numbers")
        _check(n.shape == (3,) and _finite(n) and np.linalg.norm(n) > 0, "plane.normal",
               self.normal, "a non-zero 3-vector")
        object.__setattr__(self, "point", tuple(float(x) for x in p))
        object.__setattr__(self, "normal", tuple(float(x) for x in n / np.linalg.norm(n)))


# ----------------------------------------------------------------------------
# Contact-law choice (trace-time composition, LAMMPS GRANULAR style)
# ----------------------------------------------------------------------------
# the allowed names, from the sub-model registry (jaxgran/submodels.py)


MAX_FROUDE = 1.0


@dataclass(frozen=True)
class ContactModel:
    """The sub-models of the contact law, by name; the defaults are the paper's law.

    The choice is explicit: a sub-model is compiled into the step because it is named
    here, never because a coefficient happens to be non-zero (a coefficient at 0 keeps its
    sub-model, so a sweep through 0 or a gradient at 0 is computed, not compiled away).
    Name ``"none"`` to leave an effect out of the compiled step."""
    normal: str = "linear"
    damping: str = "viscous"
    friction: str = "viscous_coulomb"
    history: str = "spring"
    rolling: str = "none"           # rolling resistance (not in the paper; LAMMPS's ``rolling`` slot)


# ----------------------------------------------------------------------------
# Species
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Species:
    """A particle species: nominal diameter and the width of its size spread.

    Actual diameters are uniform in [d - spread, d] (MODEL.md)."""
    name: str
    d: float
    spread: float = 0.2

    def __post_init__(self):
        _check(_finite(self.d) and self.d > 0, f"species[{self.name}].d", self.d, "> 0")
        _check(_finite(self.spread) and 0 <= self.spread < self.d, f"species[{self.name}].spread",
               self.spread, f"in [0, d={self.d})")


def _table(name, value, S):
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full((S, S), float(a))
    _check(a.shape == (S, S), name, value, f"a scalar or an {S}x{S} table")
    _check(_finite(a), name, value, "finite numbers")
    _check(np.allclose(a, a.T), name, value, "a symmetric species-pair table")
    _check(bool(np.all(a >= 0)), name, value, ">= 0 in every entry")
    return a


@dataclass(frozen=True)
class _Structure:
    """The fields a :class:`Model` and a :class:`Scene` share."""
    species: Tuple[Species, ...]
    dt: float
    density: float
    contact: ContactModel               # the sub-model names
    cylinder: Optional[Cylinder]
    planes: Tuple[Plane, ...]
    domain_lo: Tuple[float, float, float]
    domain_hi: Tuple[float, float, float]
    skin: float
    dtype: str
    # a switch by name, not by value: a gravity of (0, -1e-12, 0) is gravity on, and off is said
    gravity: bool = True

    # the sub-model switches, derived from the names (never stored twice)
    @property
    def normal(self) -> str:
        return self.contact.normal

    @property
    def damping(self) -> bool:
        return self.contact.damping != "none"

    @property
    def friction(self) -> bool:
        return self.contact.friction != "none"

    @property
    def history(self) -> str:
        return self.contact.history

    @property
    def rolling(self) -> str:
        return self.contact.rolling

    # -- derived, structural: a Model answers them as its Scene does ----------
    @property
    def n_species(self) -> int:
        return len(self.species)

    @property
    def periodic_z(self) -> bool:
        return self.cylinder is not None and self.cylinder.ends == "periodic"

    @property
    def caps(self) -> bool:
        return self.cylinder is not None and self.cylinder.ends == "caps"

    @property
    def rough_planes(self) -> Tuple[int, ...]:
        return tuple(k for k, p in enumerate(self.planes) if p.rough)

    @property
    def tangential(self) -> bool:
        """Whether any pair or wall contact carries a tangential force."""
        pair_t = self.friction or self.history != "none"
        wall_t = (self.cylinder is not None and self.cylinder.rough) or bool(self.rough_planes)
        return pair_t or (wall_t and (self.friction or self.history != "none"))

    @property
    def spin(self) -> bool:
        """Spins exist only when some tangential force or rolling torque can act."""
        return self.tangential or self.rolling != "none"

    @property
    def history_width(self) -> int:
        """Floats of history per contact (the registry's widths of the named sub-models)."""
        return _sm.history_width(self.contact)

    @property
    def d_max(self) -> float:
        return max(s.d for s in self.species)

    @property
    def effects(self) -> Tuple[str, ...]:
        e = list(_sm.effect_names(self.contact))      # the registry's names, read live
        if self.cylinder is not None:
            e.append("cylinder" if self.cylinder.rough else "cylinder_smooth")
            if self.cylinder.lined:
                e.append("bumps")
            e.append("caps" if self.caps else "periodic")
        if self.planes:
            e.append("planes")
        if self.gravity:
            e.append("gravity")
        return tuple(e)

    @property
    def jdtype(self):
        if self.dtype == "float64":
            # without x64, jnp.asarray(x, float64) quietly gives float32: refuse instead
            require("a float64 scene")
            return jnp.float64
        return jnp.float32


@dataclass(frozen=True)
class Model(_Structure):
    """The static structure of a scene, apart from its coefficients: everything that decides
    the compiled program (geometry, dt, dtype, skin, species sizes, the named sub-models for
    pairs and walls, which walls and which explicit wall tables exist, gravity on or off).
    Hashable: equal models share one program, whatever their ``Params`` (:mod:`jaxgran.core`)."""
    wall_tables: Tuple[str, ...] = ()

    @property
    def model(self) -> "Model":
        """A model is its own (so that the core takes a Model or a Scene alike)."""
        return self


@dataclass(frozen=True)
class Scene(_Structure):
    """What is simulated: a static :class:`Model` (``scene.model``) and default coefficient
    values (``scene.params``).  Build with :func:`make_scene` (validates everything)."""
    params: Params = None               # default coefficient values (numpy-backed)

    # -- derived, structural ------------------------------------------------
    @property
    def model(self) -> Model:
        """The static structure (hashable), apart from the coefficients."""
        walls = tuple(k for k in PAIR_TABLES
                      if getattr(self.params, "wall_" + k) is not None)
        shared = {f.name: getattr(self, f.name) for f in dataclasses.fields(_Structure)}
        return Model(**shared, wall_tables=walls)

    def replace(self, **kw) -> "Scene":
        """Copy with fields changed; re-validated and effects re-resolved."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if "cylinder" in kw and self.cylinder is not None and not ({"domain_lo", "domain_hi"} & set(kw)):
            # the box of a drum follows from its cylinder: a new cylinder gets its own box
            fields["domain_lo"] = fields["domain_hi"] = None
        fields.update(kw)
        p = fields.pop("params")
        return make_scene(params=p, **fields)

    def steps_per_revolution(self) -> float:
        om = float(np.asarray(self.params.omega))
        return math.inf if om == 0 else 2 * math.pi / (abs(om) * self.dt)

    def collision_time(self) -> float:
        """Shortest linear spring-dashpot contact time among species pairs (Eq. 1-2)."""
        return _collision_time(self.species, self.params, self.density, self.normal)


MIN_STEPS_PER_CONTACT = 6.0


def _stiffness(normal, k_n, reach, epsilon):
    """Contact stiffness -df/d(overlap) of a normal law, as its registry entry gives it (at an
    overlap of submodels.CHECK_OVERLAP x reach where it depends on the overlap)."""
    return _sm.NORMAL[normal].stiffness(k_n, reach, epsilon)


def _collision_time(species, params, density, normal="linear") -> float:
    """Shortest contact time among species pairs (the lightest particle of each species; a
    wall counts as infinite mass, m_eff = m).  Linear law (Eqs. 1-2): pi / omega of the
    damped oscillator; a nonlinear law (Hertz, DMT, LJ): pi / omega of the law linearised at a 5 %
    overlap (each law's stiffness comes from its registry entry).

    An overdamped pair (gamma_n / 2 m_eff > omega_0) has no collision time, but it has a
    response time: the overlap relaxes with rates beta -+ sqrt(beta^2 - omega_0^2), and the
    leapfrog must resolve the fast one, lambda = beta + sqrt(beta^2 - omega_0^2) (its explicit
    damping step is unstable once lambda dt ~ 2).  Such a pair counts with pi / lambda, the
    time the same check then asks to be resolved in MIN_STEPS_PER_CONTACT steps; at critical
    damping pi / lambda = pi / omega_0, the undamped collision time."""
    tc = math.inf
    kn = np.asarray(params.k_n)
    gn = np.asarray(params.gamma_n)
    eps = float(np.asarray(params.epsilon))
    for a, sa in enumerate(species):
        for b, sb in enumerate(species):
            ma = density * math.pi * (sa.d - sa.spread) ** 3 / 6
            mb = density * math.pi * (sb.d - sb.spread) ** 3 / 6
            meff = ma * mb / (ma + mb)
            k = _stiffness(normal, kn[a, b], 0.5 * ((sa.d - sa.spread) + (sb.d - sb.spread)), eps)
            beta = gn[a, b] / (2 * meff)
            w2 = k / meff - beta ** 2
            if k > 0 and w2 > 0:
                tc = min(tc, math.pi / math.sqrt(w2))
            elif k > 0 or beta > 0:
                # overdamped (or a pure dashpot): the fast relaxation rate must be resolved
                fast = beta + math.sqrt(max(-w2, 0.0))
                tc = min(tc, math.pi / fast)
    return tc


def default_params(n_species: int = 2, **kw) -> Params:
    """The paper's defaults (MODEL.md): species 0 = small, 1 = big."""
    S = n_species
    gs = np.full((S, S), 2.0)
    mu = np.full((S, S), 0.1)
    if S >= 2:
        gs[1, 1] = 10.0
        mu[1, 1] = 0.5
    base = dict(k_n=1000.0, gamma_n=5.0, gamma_s=gs, mu=mu, k_s=500.0, u_reset=0.1,
                epsilon=1.0, gravity=(0.0, -5.0, 0.0), omega=0.0)
    # a further sub-model's tables are 0 unless given (its sub-model is off unless named)
    base.update({k: 0.0 for k in PAIR_TABLES if k not in base})
    base.update(kw)
    return _make_params(base, S)


def _make_params(p, S) -> Params:
    if isinstance(p, Params):
        p = dataclasses.asdict(p)
    p = dict(p)
    unknown = set(p) - {f.name for f in dataclasses.fields(Params)}
    _check(not unknown, "params", sorted(unknown), f"keys among {[f.name for f in dataclasses.fields(Params)]}")
    out = {}
    for name in PAIR_TABLES:
        out[name] = _table(f"params.{name}", p[name], S)
    ur = float(np.asarray(p["u_reset"]))
    _check(_finite(ur) and ur > 0, "params.u_reset", ur, "> 0")
    eps = float(np.asarray(p["epsilon"]))
    _check(_finite(eps) and eps >= 0, "params.epsilon", eps, ">= 0")
    g = np.asarray(p["gravity"], float)
    _check(g.shape == (3,) and _finite(g), "params.gravity", p["gravity"], "3 finite numbers")
    om = float(np.asarray(p["omega"]))
    _check(_finite(om), "params.omega", om, "a finite number")
    for name in WALL_TABLES:
        v = p.get(name)
        if v is None:
            out[name] = None
            continue
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            a = np.full(S, float(a))
        _check(a.shape == (S,), f"params.{name}", v, f"a scalar or {S} values, one per species")
        _check(_finite(a) and bool(np.all(a >= 0)), f"params.{name}", v, "finite numbers >= 0")
        out[name] = a
    return Params(**out, u_reset=np.float64(ur), epsilon=np.float64(eps), gravity=g, omega=np.float64(om))


def make_scene(*, species=None, params=None, dt: float = 0.005, density: Optional[float] = None,
               contact: ContactModel = ContactModel(), cylinder: Optional[Cylinder] = None,
               planes=(), domain_lo=None, domain_hi=None, skin: float = 0.3,
               dtype: str = "float32", gravity: bool = True) -> Scene:
    """Build and validate a scene.

    ``density`` defaults to the value that gives a nominal small particle
    (d = 2^(1/6)) unit mass, so that m = (d/d_s)^3 (MODEL.md: mass ~ d^3).
    ``domain_lo/hi`` bound the region particles may occupy (cell-list grid and
    the "particle left the domain" check); for a drum they follow from D and L.
    ``gravity``: whether the body force ``m params.gravity`` is part of the step (a named
    switch: with ``False`` the vector must be zero, so that no value is silently ignored).
    """
    if species is None:
        species = (Species("small", D_SMALL), Species("big", 1.8 * D_SMALL))
    species = tuple(species)
    _check(len(species) >= 1, "species", species, "at least one species")
    S = len(species)
    params = default_params(S) if params is None else _make_params(params, S)
    _check(_finite(dt) and 0 < dt <= 0.05, "dt", dt, "0 < dt <= 0.05")
    if density is None:
        density = 6.0 / (math.pi * D_SMALL ** 3)
    _check(_finite(density) and density > 0, "density", density, "> 0")
    _check(_finite(skin) and 0 < skin <= 5, "skin", skin, "0 < skin <= 5")
    _check(dtype in ("float32", "float64"), "dtype", dtype, "'float32' or 'float64'")
    _check(isinstance(gravity, (bool, np.bool_)), "gravity", gravity, "True or False (gravity on or off)")
    if not gravity:
        _check(not np.any(np.asarray(params.gravity) != 0), "params.gravity", np.asarray(params.gravity).tolist(),
               "(0, 0, 0) with gravity=False (the vector would be ignored): pass gravity=True, or a zero vector")
    _check(isinstance(contact, ContactModel), "contact", contact, "a ContactModel")
    for slot, models in _sm.REGISTRY.items():      # live: a sub-model registered later is allowed
        _check(getattr(contact, slot) in models, f"contact.{slot}", getattr(contact, slot), str(tuple(models)))
    planes = tuple(planes)
    for p in planes:
        _check(isinstance(p, Plane), "planes", p, "Plane objects")
    if contact.rolling != "none":
        _check(cylinder is None or not cylinder.lined, "contact.rolling", contact.rolling,
               "'none' with a sphere-lined wall (its fixed spheres carry no history, so they would roll "
               "without resistance while the pairs have it): use wall type 'smooth'")

    normal = _sm.NORMAL[contact.normal]
    for name in normal.positive:           # what the normal law needs, from its registry entry
        t = np.asarray(getattr(params, name))
        _check(bool(np.all(t > 0)), f"params.{name}", t.tolist(),
               f"> 0 for every species pair (the {contact.normal} normal law)")

    if contact.friction != "none" or contact.history != "none":
        _check(bool(np.any(np.asarray(params.mu) > 0)), "params.mu", np.asarray(params.mu).tolist(),
               "> 0 somewhere when friction or the restoring spring is on (Coulomb limit)")

    if cylinder is not None:
        R = cylinder.R
        pad = 1.0
        lo = (-R - pad, -R - pad, 0.0 if cylinder.ends == "periodic" else -pad)
        hi = (R + pad, R + pad, cylinder.L if cylinder.ends == "periodic" else cylinder.L + pad)
        if cylinder.ends == "caps":
            _check(cylinder.L > 2 * max(s.d for s in species), "cylinder.L", cylinder.L,
                   "longer than two particle diameters")
        else:
            # the cell list needs three cells of one cutoff (largest diameter plus skin) along a
            # periodic axis, which also keeps a particle from reaching two images of one partner;
            # the same bound as neighbours.PairList's, so that it is refused here, before any work
            reach = 3 * (max(s.d for s in species) + skin + 1e-3)
            _check(cylinder.L >= reach, "cylinder.L", cylinder.L,
                   f">= {reach:.3f} with periodic ends (three times the largest diameter plus the skin)")
        domain_lo = lo if domain_lo is None else domain_lo
        domain_hi = hi if domain_hi is None else domain_hi
        g = float(np.linalg.norm(params.gravity))
        om = float(np.asarray(params.omega))
        if g == 0:
            _check(om == 0, "params.omega", om, "0 when gravity is 0 (a turning drum without gravity has no bed to "
                   "drive and no Froude number; set params.gravity)")
        else:
            fr = om ** 2 * cylinder.D / (2 * g)
            _check(fr <= MAX_FROUDE, "Froude number Omega^2 D/(2g)", round(fr, 4),
                   f"<= {MAX_FROUDE} (beyond it the bed centrifuges; the paper keeps Fr < 0.2)")
    tc = _collision_time(species, params, density, contact.normal)
    law = "" if normal.exact_stiffness else f" (the {contact.normal} law linearised at a 5 % overlap)"
    _check(tc / dt >= MIN_STEPS_PER_CONTACT, "dt", dt,
           f"<= collision time / {MIN_STEPS_PER_CONTACT} = {tc / MIN_STEPS_PER_CONTACT:.4g}: the shortest "
           f"contact{law} lasts {tc:.4g} (for an overdamped pair: pi over its fast relaxation rate), only "
           f"{tc / dt:.2f} steps, and a particle held by ~12 contacts makes the leapfrog unstable near 5 steps "
           f"per contact (docs/accuracy.md)")
    _check(domain_lo is not None and domain_hi is not None, "domain_lo/domain_hi",
           (domain_lo, domain_hi), "bounds for a scene without a cylinder")
    lo = np.asarray(domain_lo, float)
    hi = np.asarray(domain_hi, float)
    _check(lo.shape == (3,) and hi.shape == (3,) and _finite(lo) and _finite(hi) and bool(np.all(hi > lo)),
           "domain", (tuple(lo), tuple(hi)), "3-vectors with hi > lo")
    return Scene(species=species, params=params, dt=float(dt), density=float(density), contact=contact,
                 cylinder=cylinder, planes=planes, domain_lo=tuple(lo), domain_hi=tuple(hi),
                 skin=float(skin), dtype=dtype, gravity=bool(gravity))
