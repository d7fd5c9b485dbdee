"""The sub-model registry: every contact sub-model, declared once.

Each :class:`SubModel` names its slot (normal, damping, friction, history), the equation
it implements, the coefficients it reads, the history it carries per contact, whether it
needs particle spin, its jnp function, and its code in the native kernels (``None``: jnp
only).  Read by

* :class:`jaxgran.contact.ContactLaw` (the jnp law: pairs and walls),
* :func:`jaxgran.scene.make_scene` (the allowed names),
* :mod:`jaxgran.native` (which scenes the native kernels support, their ``flags`` bits,
  the layout of the coefficient table and of the scalar arguments),
* the C++ kernels, through ``jaxgran/native/registry.h``, generated from this module
  (``python -m jaxgran.submodels > jaxgran/native/registry.h``; a test checks it is current).

How to add a sub-model: docs/model.md, "Adding a sub-model".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import jax
import jax.numpy as jnp

LJ_RC = 2.0 ** (1.0 / 6.0)

# the paper's coefficient tables (Eqs. 1-5); a sub-model's own tables follow them, in registry order
CORE_COEFFS = ("k_n", "gamma_n", "gamma_s", "mu", "k_s")
# coefficients that are scalars, not species-pair tables
SCALAR_COEFFS = ("u_reset", "epsilon")
# the scalar arguments of the native pair and wall kernels, in order
PAIR_SCALARS = ("dt", "u_reset", "epsilon", "L")
WALL_SCALARS = ("dt", "u_reset", "epsilon", "L", "R", "omega", "bumps", "phi0", "dth", "nz", "dz")
# bit i of the kernels' ``flags`` attribute (on/off switches; the sub-models with more than one
# native choice, normal, history and rolling, are passed by their codes)
FLAG_BITS = ("damping", "friction", "spin", "periodic", "rough", "caps")
FLAGS = {name: 1 << i for i, name in enumerate(FLAG_BITS)}


def safe_norm(x, axis=-1, keepdims=False):
    """|x| with a finite (zero) gradient at x = 0."""
    s = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def coulomb_cap(f, f_abs, limit):
    """Scale vectors ``f`` (norm ``f_abs``) down to norm ``limit`` where they exceed it.

    Written as a ratio guarded on both branches so value and gradient stay
    finite at f = 0 (the ``min`` of Eq. 3)."""
    over = f_abs > limit
    scale = jnp.where(over, limit / jnp.where(over, f_abs, 1.0), 1.0)
    return f * scale[..., None]


@dataclass(frozen=True)
class SubModel:
    slot: str                        # "normal" | "damping" | "friction" | "history"
    name: str
    equation: str
    coefficients: tuple              # Params fields it reads
    history: int = 0                 # floats of history per contact
    spin: bool = False               # needs particle spin (a tangential force)
    native: Optional[int] = None     # code in the native kernels; None: jnp only
    fn: Optional[Callable] = None    # the jnp function (None for "none")
    effect: str = ""                 # its name in ``Scene.effects`` (and the step's named scopes)
    replaces_friction: bool = False  # a history model that is the whole tangential force (LAMMPS's)
    doc: dict = None                 # {coefficient: what it means}, for the config schema and docs
    # normal laws: the structural questions the scene asks of its law, answered here
    stiffness: Optional[Callable] = None   # (k_n, reach, epsilon) -> -df/d(overlap) for the time-step check
    exact_stiffness: bool = False    # the stiffness does not depend on the overlap (a linear spring)
    positive: tuple = ()             # coefficient tables that must be > 0 for every species pair
    lanes: bool = False              # native: the SIMD lanes path implements it (else the scalar loop)


# ---------------------------------------------------------------- normal
# fn(c, ov, dist, reach, epsilon, reff) -> the signed normal force (positive: repulsive) of a contact
# with overlap ov > 0 at centre distance dist; reach: the contact distance (d_ij for a pair, the
# radius for a flat wall); reff: the effective radius r_i r_j / (r_i + r_j) (the radius at a wall).
CHECK_OVERLAP = 0.05   # nonlinear laws: stiffness taken at a 5 % overlap (the paper's base-of-column load)


def linear(c, ov, dist, reach, epsilon, reff):
    """Eq. 1: f_r = k_n (d_ij - r)."""
    return c.k_n * ov


def hertz(c, ov, dist, reach, epsilon, reff):
    """f_r = k_n (d_ij - r)^{3/2}."""
    return c.k_n * ov * jnp.sqrt(ov)


def lj(c, ov, dist, reach, epsilon, reff):
    """The repulsive LJ part, sigma = reach / 2^{1/6}, cut at reach."""
    sigma = reach / LJ_RC
    # floor r/sigma at 0.7 so coincident centres give a large, finite push
    s = jnp.maximum(dist / sigma, 0.7)
    s6 = s ** -6
    return jnp.where(ov > 0, 48.0 * epsilon / sigma * s6 * (s6 - 0.5) / s, 0.0)


def dmt(c, ov, dist, reach, epsilon, reff):
    """DMT (Derjaguin-Muller-Toporov) cohesion, LAMMPS GRANULAR's ``normal dmt``
    (gran_sub_mod_normal.cpp): the Hertz force minus the constant pull-off force,

        f = k_n delta^{3/2} - 4 pi w R_eff,     w = ``cohesion`` (surface energy per area),

    acting while the spheres overlap (DMT is not "beyond contact"), so a resting pair sits at
    delta_0 = (4 pi w R_eff / k_n)^{2/3} and is pulled apart by a force of 4 pi w R_eff.  LAMMPS
    writes the elastic part k a delta with a = sqrt(delta R_eff), k = 4/3 E_eff: its k is
    k_n / sqrt(R_eff) here (docs/model.md, "Cohesion")."""
    return c.k_n * ov * jnp.sqrt(ov) - 4.0 * jnp.pi * c.cohesion * reff


def _linear_stiffness(k_n, reach, epsilon):
    return k_n


def _hertz_stiffness(k_n, reach, epsilon):
    """d/d delta of k_n delta^{3/2} at delta = CHECK_OVERLAP x reach (DMT's constant pull-off adds none)."""
    return 1.5 * k_n * math.sqrt(CHECK_OVERLAP * reach)


def _lj_stiffness(k_n, reach, epsilon):
    """-df/dr of the repulsive LJ law (:func:`lj`) at r = reach (1 - CHECK_OVERLAP), by central differences."""
    sigma = reach / LJ_RC

    def f(r):
        x = max(r / sigma, 0.7)
        return 48.0 * epsilon / sigma * x ** -7 * (x ** -6 - 0.5)
    r, h = reach * (1 - CHECK_OVERLAP), 1e-6 * reach
    return (f(r - h) - f(r + h)) / (2 * h)


# ---------------------------------------------------------------- damping, friction
def viscous(c, f, v_n, ov):
    """Eq. 2: f_d = -gamma_n (n . v_ij)."""
    return f - c.gamma_n * v_n


def tsuji(c, f, v_n, ov):
    """f_d = -gamma_n delta^{1/4} (n . v_ij) (Tsuji, Tanaka & Ishida 1992): with the Hertz
    normal law the restitution no longer depends on the impact speed (m delta'' = -k delta^{3/2}
    - eta delta^{1/4} delta' is invariant under delta ~ v^{4/5}, t ~ v^{-1/5}).  jnp only: added
    as the worked example of docs/model.md, "Adding a sub-model"."""
    return f - c.gamma_n * jnp.sqrt(jnp.sqrt(ov)) * v_n


def viscous_coulomb(c, v_s, limit):
    """Eq. 3: f_v = -min(gamma_s |v_s|, mu |f_n|) v_s/|v_s|."""
    f_v = -c.gamma_s[..., None] * v_s
    return coulomb_cap(f_v, c.gamma_s * safe_norm(v_s), limit)


# ---------------------------------------------------------------- history
def _rotate_into_plane(u, n):
    """u rotated into the tangent plane of n, keeping |u| (LAMMPS frame update)."""
    u0 = safe_norm(u)
    up = u - jnp.sum(u * n, -1, keepdims=True) * n
    u1 = safe_norm(up)
    return up * jnp.where(u1 > 0, u0 / jnp.where(u1 > 0, u1, 1.0), 0.0)[..., None]


def spring(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, friction, projected=False):
    """Eq. 5: u += v_s dt while in contact; u = 0 when |u| > u_reset or the contact ends;
    f_h = -k_s u capped at mu |f_n| apart from the viscous friction."""
    if projected:
        u = _rotate_into_plane(u, n)
    u_new = u + v_s * dt
    keep = in_contact & (safe_norm(u_new) <= u_reset)
    u_new = jnp.where(keep[..., None], u_new, 0.0)
    f_h = -c.k_s[..., None] * u_new
    return f_t + coulomb_cap(f_h, c.k_s * safe_norm(u_new), limit), u_new


def spring_projected(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, friction):
    """Eq. 5 with u rotated into the current tangent plane first, keeping |u|."""
    return spring(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, friction, projected=True)


def spring_dashpot_slider(k, gamma, v, limit, u, in_contact, dt, n):
    """LAMMPS GRANULAR's history spring with a dashpot and a slider, shared by its tangential
    ``linear_history`` and its ``rolling sds`` (gran_sub_mod_tangential.cpp, gran_sub_mod_rolling.cpp):

        xi <- |xi| (xi - (xi.n) n)/|xi - (xi.n) n|          (frame update)
        xi <- xi + v dt
        f = -k xi - gamma v
        |f| > limit:  f <- f limit/|f|,  xi <- -(f + gamma v)/k   (and f = 0 where xi = 0, as LAMMPS does)

    ``k``, ``gamma``, ``limit``: per contact; ``gamma`` may be 0.  Returns (f, xi), xi = 0 out of contact."""
    u = _rotate_into_plane(u, n)
    u_new = u + v * dt
    g = gamma[..., None] if jnp.ndim(gamma) else gamma
    f = -k[..., None] * u_new - g * v
    f_abs = safe_norm(f)
    over = f_abs > limit
    f_c = coulomb_cap(f, f_abs, limit)
    has_u = safe_norm(u_new) > 0
    f_c = jnp.where((over & ~has_u)[..., None], 0.0, f_c)
    ks = jnp.where(k > 0, k, 1.0)[..., None]
    u_cap = jnp.where((k > 0)[..., None], -(f_c + g * v) / ks, u_new)
    u_new = jnp.where((over & has_u)[..., None], u_cap, u_new)
    u_new = jnp.where(in_contact[..., None], u_new, 0.0)
    return f_c, u_new


def lammps(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, friction):
    """LAMMPS ``tangential linear_history`` + ``damping velocity`` (gran_sub_mod_tangential.cpp):
    :func:`spring_dashpot_slider` with k_t = k_s and gamma_t = gamma_s (0 without friction), one
    force -k_t xi - gamma_t v_s capped as a whole at mu |f_n|; it replaces the viscous friction."""
    return spring_dashpot_slider(c.k_s, c.gamma_s if friction else 0.0, v_s, limit, u, in_contact, dt, n)


NORMAL = {m.name: m for m in (
    SubModel("normal", "linear", "Eq. 1", ("k_n",), native=0, fn=linear, effect="normal",
             stiffness=_linear_stiffness, exact_stiffness=True, positive=("k_n",), lanes=True),
    SubModel("normal", "hertz", "Hertz, f = k_n delta^1.5", ("k_n",), native=1, fn=hertz, effect="normal_hertz",
             stiffness=_hertz_stiffness, positive=("k_n",), lanes=True),
    SubModel("normal", "lj", "repulsive Lennard-Jones", ("epsilon",), native=2, fn=lj, effect="normal_lj",
             stiffness=_lj_stiffness),
    SubModel("normal", "dmt", "DMT cohesion (LAMMPS normal dmt), f = k_n delta^1.5 - 4 pi w R_eff",
             ("k_n", "cohesion"), native=3, fn=dmt, effect="normal_dmt", stiffness=_hertz_stiffness,
             positive=("k_n",),
             doc=dict(cohesion="surface energy w of the DMT normal law: pull-off force 4 pi w R_eff (normal dmt)")),
)}
DAMPING = {m.name: m for m in (
    SubModel("damping", "viscous", "Eq. 2", ("gamma_n",), native=1, fn=viscous, effect="damping"),
    SubModel("damping", "tsuji", "f_d = -gamma_n delta^(1/4) v_n (Tsuji 1992)", ("gamma_n",), fn=tsuji,
             effect="damping_tsuji"),
    SubModel("damping", "none", "-", (), native=0),
)}
FRICTION = {m.name: m for m in (
    SubModel("friction", "viscous_coulomb", "Eq. 3", ("gamma_s", "mu"), spin=True, native=1, fn=viscous_coulomb,
             effect="friction"),
    SubModel("friction", "none", "-", (), native=0),
)}
HISTORY = {m.name: m for m in (
    SubModel("history", "spring", "Eq. 5", ("k_s", "mu", "u_reset"), history=3, spin=True, native=1, fn=spring,
             effect="history"),
    SubModel("history", "spring_projected", "Eq. 5, u in the tangent plane", ("k_s", "mu", "u_reset"),
             history=3, spin=True, native=2, fn=spring_projected, effect="history_projected"),
    SubModel("history", "lammps", "LAMMPS linear_history + damping velocity", ("k_s", "gamma_s", "mu"),
             history=3, spin=True, native=None, fn=lammps, effect="history_lammps", replaces_friction=True),
    SubModel("history", "none", "-", (), native=0),
)}
# ---------------------------------------------------------------- rolling resistance
def sds(c, v_rl, fn_abs, u, in_contact, dt, n):
    """LAMMPS GRANULAR ``rolling sds`` (gran_sub_mod_rolling.cpp): the spring-dashpot-slider of
    :func:`spring_dashpot_slider` on the rolling displacement, f_r = -k_r xi_r - gamma_r v_rl
    capped at mu_r |f_n|, with the rolling velocity v_rl = R_eff (omega_i - omega_j) x n; the
    torque R_eff n x f_r acts on i, its opposite on j."""
    return spring_dashpot_slider(c.k_r, c.gamma_r, v_rl, c.mu_r * fn_abs, u, in_contact, dt, n)


# fn(c, v_rl, fn_abs, u, in_contact, dt, n) -> (f_r, u_new): the rolling force f_r of a contact
# with rolling velocity v_rl = R_eff (omega_i - omega_j) x n; the torque R_eff n x f_r acts on i
# and its opposite on j (LAMMPS GRANULAR's rolling sub-models).
ROLLING = {m.name: m for m in (
    SubModel("rolling", "sds", "LAMMPS rolling sds: f_r = -k_r xi_r - gamma_r v_rl, capped at mu_r f_n",
             ("k_r", "gamma_r", "mu_r"), history=3, spin=True, native=1, fn=sds, effect="rolling_sds",
             doc=dict(k_r="rolling spring stiffness (rolling sds)", gamma_r="rolling damping (rolling sds)",
                      mu_r="rolling friction coefficient, the cap of f_r in units of f_n (rolling sds)")),
    SubModel("rolling", "none", "-", (), native=0),
)}
REGISTRY = {"normal": NORMAL, "damping": DAMPING, "friction": FRICTION, "history": HISTORY,
            "rolling": ROLLING}
# the slots whose sub-models carry history, in the order of their columns in the history arrays
HISTORY_SLOTS = ("history", "rolling")


def _table_coeffs():
    extra = [c for models in REGISTRY.values() for m in models.values() for c in m.coefficients
             if c not in CORE_COEFFS and c not in SCALAR_COEFFS]
    return CORE_COEFFS + tuple(dict.fromkeys(extra))


# the species-pair coefficient tables, by name: the fields of Params and of the per-contact
# Coeffs, the walls' tables, the config's entries and the columns of the native kernels' table
COEFFS = _table_coeffs()


def coefficient_docs() -> dict:
    """{table: what it means} of the registry's coefficient tables beyond the paper's."""
    out = {}
    for models in REGISTRY.values():
        for m in models.values():
            for c in m.coefficients:
                if c in COEFFS and c not in CORE_COEFFS:
                    out.setdefault(c, (m.doc or {}).get(c, f"coefficient of the {m.slot} model {m.name!r}"))
    return out


def history_layout(contact) -> dict:
    """{slot: (first column, width)} of the per-contact history of a ContactModel's sub-models
    (the tangential spring's first, then the rolling spring's)."""
    out, off = {}, 0
    for slot in HISTORY_SLOTS:
        w = REGISTRY[slot][getattr(contact, slot)].history
        if w:
            out[slot] = (off, w)
            off += w
    return out


def history_width(contact) -> int:
    """Floats of history per contact (0: the state carries no history arrays)."""
    return sum(w for _, w in history_layout(contact).values())


def register(model: SubModel) -> SubModel:
    """Add a sub-model to its slot (e.g. from a notebook or a test module); scenes, the jnp law
    and the effects read the registry live, so it can be used at once.  A name already taken
    is refused (the registry is the one source: no silent replacement)."""
    if model.slot not in REGISTRY:
        raise ValueError(f"slot = {model.slot!r}: expected one of {tuple(REGISTRY)}")
    if model.name in REGISTRY[model.slot]:
        raise ValueError(f"{model.slot} model {model.name!r} is already registered")
    if model.name != "none" and (model.fn is None or not model.effect):
        raise ValueError(f"{model.slot} model {model.name!r}: a jnp function (fn) and an effect name are needed")
    if model.slot == "normal" and model.stiffness is None:
        raise ValueError(f"normal model {model.name!r}: a stiffness(k_n, reach, epsilon) is needed (the scene's "
                         f"time-step check and collision time ask the law for it)")
    new = [c for c in model.coefficients if c not in COEFFS and c not in SCALAR_COEFFS]
    if new:
        raise ValueError(f"{model.slot} model {model.name!r}: coefficients {new} are not tables of Params "
                         f"{COEFFS}; the tables are made when jaxgran is imported, so a sub-model with "
                         f"coefficients of its own is declared in jaxgran/submodels.py (docs/model.md)")
    REGISTRY[model.slot][model.name] = model
    return model


def effect_names(contact) -> tuple:
    """The effect names of a :class:`~jaxgran.scene.ContactModel`'s sub-models (none for "none")."""
    return tuple(REGISTRY[slot][getattr(contact, slot)].effect for slot in REGISTRY
                 if getattr(contact, slot) != "none")


def native_supports(contact) -> bool:
    """Whether the native kernels implement every sub-model of a
    :class:`~jaxgran.scene.ContactModel` (each entry's ``native`` code; ``None``: jnp only)."""
    return all(REGISTRY[slot][getattr(contact, slot)].native is not None for slot in REGISTRY)


def header() -> str:
    """The C++ view of the registry (``jaxgran/native/registry.h``)."""
    def cname(prefix, m):
        return prefix + m.name.upper()        # the C++ name: SLOT_NAME, the registry's name, one rule

    def enum(name, models, prefix=""):
        items = ", ".join(f"{cname(prefix, m)} = {m.native}" for m in models.values() if m.native is not None)
        return f"enum {name} {{ {items} }};"

    def codes(macro, models, prefix):
        return f"#define {macro}(X) " + " ".join(f"X({cname(prefix, m)})" for m in models.values()
                                                 if m.native is not None)

    def dispatch(fn, macro):
        # with_<slot>(code, f) calls f(std::integral_constant<int, CODE>{}): the kernels' one dispatch
        return [f"template <typename F>", f"inline void {fn}(int64_t code, F&& f) {{",
                f"#define JAXGRAN_WITH(C) if (code == C) return f(std::integral_constant<int, C>{{}});",
                f"  {macro}(JAXGRAN_WITH)", "#undef JAXGRAN_WITH", "}"]
    widths = {slot: max(m.history for m in REGISTRY[slot].values()) for slot in HISTORY_SLOTS}
    lines = ["// Generated from jaxgran/submodels.py by `python -m jaxgran.submodels`; do not edit.",
             "// The sub-model codes, flag bits, coefficient columns and scalar slots that the",
             "// Python side passes to the native kernels.",
             "#pragma once", "#include <cstdint>", "#include <type_traits>", "", "namespace jaxgran {", "",
             enum("Normal", NORMAL, "NORMAL_"), enum("History", HISTORY, "HISTORY_"), enum("Rolling", ROLLING, "ROLLING_"), "",
             "// the normal, rolling and history codes the kernels are compiled for (their dispatch is generated from these)",
             codes("JAXGRAN_NORMAL_CODES", NORMAL, "NORMAL_"),
             codes("JAXGRAN_ROLLING_CODES", ROLLING, "ROLLING_"), codes("JAXGRAN_HISTORY_CODES", HISTORY, "HISTORY_"), "",
             *dispatch("with_normal", "JAXGRAN_NORMAL_CODES"),
             *dispatch("with_rolling", "JAXGRAN_ROLLING_CODES"), *dispatch("with_history", "JAXGRAN_HISTORY_CODES"), "",
             "// the normal laws that the pair kernel's SIMD lanes implement (the others take its scalar loop)",
             "constexpr bool normal_in_lanes(int code) {",
             "  return " + " || ".join(f"code == {cname('NORMAL_', m)}" for m in NORMAL.values()
                                       if m.native is not None and m.lanes) + ";", "}", "",
             "// floats of per-contact history of a tangential (HISTORY_FLOATS) and a rolling model",
             f"constexpr int HISTORY_FLOATS = {widths['history']};",
             f"constexpr int ROLLING_FLOATS = {widths['rolling']};", ""]
    lines += [f"constexpr int64_t FLAG_{n.upper()} = {v};" for n, v in FLAGS.items()]
    lines += [""] + [f"constexpr int C_{k.upper()} = {i};" for i, k in enumerate(COEFFS)]
    lines += [f"constexpr int N_COEFFS = {len(COEFFS)};", ""]
    lines += [f"constexpr int PAIR_{k.upper()} = {i};" for i, k in enumerate(PAIR_SCALARS)]
    lines += [f"constexpr int N_PAIR_SCALARS = {len(PAIR_SCALARS)};", ""]
    lines += [f"constexpr int WALL_{k.upper()} = {i};" for i, k in enumerate(WALL_SCALARS)]
    lines += [f"constexpr int N_WALL_SCALARS = {len(WALL_SCALARS)};", "", "}  // namespace jaxgran", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(header(), end="")
