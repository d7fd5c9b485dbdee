"""Run configurations: TOML files, validated before any simulation starts.

A configuration has four tables (every key optional; defaults are the paper's)::

    [scene]    D, L, ends ("caps" | "periodic"), b, omega, dt, dtype, skin, and the sub-models
               by the registry's names (jaxgran.submodels): normal, damping, friction,
               history ("spring" | "spring_projected" | "lammps" | "none"), rolling
    [params]   k_n, gamma_n, k_s, u_reset, gravity_y, and per species pair
               gamma_s.{ss,sb,bb}, mu.{ss,sb,bb} (or a scalar for all pairs)
    [wall]     type ("smooth" | "spheres": the curved wall's kind), bumps (the fixed
               spheres' diameter, with type = "spheres"), spring ("pairs" | "own": the
               wall's restoring spring follows the pairs' k_s, or keeps its own own_k_s),
               coefficients ("own" | "big": the reading of the particle-wall values),
               and per species (s, b) overrides of k_n, gamma_n, gamma_s, mu, k_s
               against the wall (-1: from the reading)
    [initial]  fill or N, arrangement ("mixed" | "presegregated"), seed, big_fraction
    [run]      revolutions, measure_every, snapshot_every, checkpoint_every (revolutions),
               settle_stages, name, kernel, neighbours

The full reference, generated from :data:`SCHEMA`, is docs/config.md.

Unknown keys, wrong types and values out of range raise :class:`ConfigError`
naming the key, the value and the allowed range.  ``--set key=value`` on the
command line overrides any entry (``--set params.gamma_s.bb=2``).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Callable
import tomllib
from pathlib import Path

from . import submodels as _sm
from . import initial, scenes
from .scene import BUMPS_DEFAULT, ConfigError, ContactModel, D_SMALL, WALL_DEFAULT_TYPE, WALL_TYPES

PAIR_KEYS = ("ss", "sb", "bb")
# the spelling of scene.history before the registry's names became the config's (read from earlier
# files only, by upgrade(); the values meant these history sub-models, exactly)
LEGACY_TANGENTIAL = {"paper": "spring", "paper_projected": "spring_projected", "lammps": "lammps", "none": "none"}
SPECIES_KEYS = ("s", "b")
WALL_COEFFS = _sm.COEFFS        # the walls take every pair coefficient, by the registry's names
# the default reading of the particle-wall coefficients (docs/model.md, "Particle-wall coefficients")
WALL_DEFAULT = "own"
# the wall's restoring spring: 'pairs' (the wall's k_s is the coefficient reading's, i.e. the
# pairs' k_s) or 'own' (the wall keeps wall.own_k_s where the pairs may have none)
WALL_SPRINGS = ("pairs", "own")
WALL_SPRING_DEFAULT = "pairs"


@dataclass(frozen=True)
class Field:
    """One configuration entry: its default, its allowed range (a test and its words) and
    what it means.  The defaults, the validation and docs/config.md all come from
    :data:`SCHEMA`."""
    default: object
    ok: Callable
    allowed: str
    doc: str


def _pairs(d):
    return {"ss": d[0], "sb": d[1], "bb": d[2]}


def _species(v):
    return {"s": v, "b": v}


_choice = lambda *names: (lambda v: v in names, " or ".join(repr(n) for n in names))   # noqa: E731

SCHEMA = {
    "scene": {
        "D": Field(30.0, lambda v: v > 2, "> 2", "drum diameter, in small-particle diameters"),
        "L": Field(60.0, lambda v: v > 0, "> 0", "drum length"),
        "ends": Field("caps", *_choice("caps", "periodic"), "flat smooth end caps, or periodic along the axis"),
        "b": Field(1.8, lambda v: 1 <= v <= 4, "1 <= b <= 4", "big / small diameter ratio"),
        "omega": Field(0.2, lambda v: 0 < v <= 2, "0 < omega <= 2", "drum angular velocity (MD units)"),
        "dt": Field(0.005, lambda v: 0 < v <= 0.05, "0 < dt <= 0.05", "time step (also checked against the collision time)"),
        "dtype": Field("float32", *_choice("float32", "float64"), "floating-point type of the state"),
        "skin": Field(0.3, lambda v: 0 < v <= 5, "0 < skin <= 5", "neighbour skin: fewer rebuilds vs more pairs"),
        "normal": Field("linear", *_choice(*_sm.NORMAL), "normal sub-model (Eq. 1: linear)"),
        "damping": Field("viscous", *_choice(*_sm.DAMPING), "normal damping sub-model (Eq. 2)"),
        "friction": Field("viscous_coulomb", *_choice(*_sm.FRICTION),
                          "tangential viscous friction capped by Coulomb (Eq. 3)"),
        "history": Field("spring", *_choice(*_sm.HISTORY), "the restoring spring (Eqs. 4-5): "
                         + ", ".join(f"{n!r} {m.equation}" for n, m in _sm.HISTORY.items() if n != "none")
                         + ", or none"),
        "rolling": Field("none", *_choice(*_sm.ROLLING), "rolling resistance (not in the paper): "
                         + ", ".join(f"{n!r} {m.equation}" for n, m in _sm.ROLLING.items() if n != "none")
                         + (", or " if len(_sm.ROLLING) > 1 else "") + "none"),
    },
    "params": {
        "k_n": Field(1000.0, lambda v: v > 0, "> 0", "normal stiffness"),
        "gamma_n": Field(5.0, lambda v: v >= 0, ">= 0", "normal damping"),
        "k_s": Field(500.0, lambda v: v >= 0, ">= 0", "tangential spring stiffness"),
        "u_reset": Field(0.1, lambda v: v > 0, "> 0", "spring length at which the history resets"),
        "gravity_y": Field(-5.0, lambda v: v < 0, "< 0 (gravity along -y)", "gravity"),
        "gamma_s": Field(_pairs((2.0, 2.0, 10.0)), lambda v: v >= 0, ">= 0", "tangential viscous friction, per pair"),
        "mu": Field(_pairs((0.1, 0.1, 0.5)), lambda v: v >= 0, ">= 0", "Coulomb coefficient, per pair"),
        # the tables of further sub-models, from the registry (0 unless set; used only where named)
        **{k: Field(_pairs((0.0, 0.0, 0.0)), lambda v: v >= 0, ">= 0", doc + ", per pair")
           for k, doc in _sm.coefficient_docs().items() if k not in _sm.CORE_COEFFS},
    },
    "wall": {
        "coefficients": Field(WALL_DEFAULT, *_choice("own", "big"),
                              "particle-wall values: each species' own pair values, or the big-big ones"),
        "type": Field(WALL_DEFAULT_TYPE, *_choice(*WALL_TYPES),
                      "the curved wall's kind: geometrically smooth, or lined with fixed spheres "
                      "(both carry the contact law's friction; docs/model.md, 'Wall readings')"),
        "bumps": Field(BUMPS_DEFAULT, lambda v: 0.5 <= v <= 4, "a sphere diameter in [0.5, 4]",
                       "diameter of the fixed spheres lining the curved wall (with type = \"spheres\")"),
        "spring": Field(WALL_SPRING_DEFAULT, *_choice(*WALL_SPRINGS),
                        "the wall's restoring spring: its k_s follows the pairs' (pairs), or is own_k_s (own)"),
        "own_k_s": Field(500.0, lambda v: v >= 0, ">= 0", "the wall's k_s with spring = \"own\""),
        **{k: Field(_species(-1.0), lambda v: v == -1 or v >= 0, ">= 0 (or -1: from wall.coefficients)",
                    f"per-species override of {k} against the walls") for k in WALL_COEFFS},
    },
    "initial": {
        "fill": Field(0.3, lambda v: 0 < v <= 1, "0 < fill <= 1, and within what the initial lattice holds "
                      "(about 0.8 for D = 30; the limit for D and L is in the message)",
                      "filled fraction of the drum volume"),
        "N": Field(0, lambda v: v >= 0, ">= 0 (0: from fill)", "particle count"),
        "arrangement": Field("mixed", *_choice("mixed", "presegregated"), "initial arrangement"),
        "seed": Field(0, lambda v: v >= 0, ">= 0", "random seed of sizes, positions and velocities"),
        "big_fraction": Field(-1.0, lambda v: v == -1 or 0 <= v <= 1, "0..1 (or -1: equal volumes)",
                              "number fraction of big particles"),
    },
    "run": {
        "revolutions": Field(20.0, lambda v: v > 0, "> 0", "run length"),
        "measure_every": Field(0.05, lambda v: v > 0, "> 0 revolutions", "interval of the measured series"),
        "snapshot_every": Field(1.0, lambda v: v > 0, "> 0 revolutions", "interval of stored snapshots"),
        "checkpoint_every": Field(0.5, lambda v: v > 0, "> 0 revolutions", "interval of checkpoints"),
        "settle_stages": Field(10, lambda v: v >= 1, ">= 1", "inflation stages of the initial settling"),
        "name": Field("run", lambda v: bool(v), "a non-empty string", "run name (default output folder runs/NAME)"),
        "kernel": Field("auto", *_choice("auto", "native", "jnp"),
                        "pair and wall kernels: native C++ on the CPU where built (auto), or the jnp reference"),
        "neighbours": Field("auto", *_choice("auto", "native", "sweep", "jaxmd"),
                            "pair-array builder (auto: native where built, else the jnp sweep)"),
    },
}
DEFAULTS = {sec: {k: copy.deepcopy(f.default) for k, f in fields.items()} for sec, fields in SCHEMA.items()}
RANGES = {(sec, k): (f.ok, f.allowed) for sec, fields in SCHEMA.items() for k, f in fields.items()}

# the small default scene of `jaxgran run` with no CONFIG (about 25 s on 2 cores once compiled); a CONFIG's
# missing keys take the paper's defaults (DEFAULTS), not these
SMALL = {
    "scene": {"D": 16.0, "L": 12.0, "ends": "periodic", "omega": 0.2},
    "initial": {"fill": 0.4, "seed": 0},
    "run": {"revolutions": 12.0, "measure_every": 0.05, "snapshot_every": 1.0, "checkpoint_every": 0.5,
            "settle_stages": 6, "name": "small-default"},
}


def markdown() -> str:
    """The configuration reference (docs/config.md is this text)."""
    out = ["# Configuration reference", "",
           "Generated from `jaxgran.config.SCHEMA` (`python -m jaxgran.config > docs/config.md`); every key is "
           "optional, the defaults are the paper's. Per-pair entries take `ss`, `sb`, `bb` (or one number for all "
           "pairs); per-species wall entries take `s`, `b`. Values outside the range are refused before any work, "
           "with the key, the value and the range. Rules that tie keys together (the Froude number, the time step "
           "against the collision time, a Coulomb coefficient where friction is on) are the scene's own "
           "(`jaxgran.scene.make_scene`), applied to the configured scene.", ""]
    for sec, fields in SCHEMA.items():
        out += [f"## [{sec}]", "", "| key | default | allowed | meaning |", "|---|---|---|---|"]
        for k, f in fields.items():
            d = f.default
            d = ", ".join(f"{a} = {b}" for a, b in d.items()) if isinstance(d, dict) else repr(d)
            out.append(f"| `{k}` | {d} | {f.allowed} | {f.doc} |")
        out.append("")
    return "\n".join(out)


def merge(base: dict, over: dict, path=()) -> dict:
    """Deep merge, rejecting keys the schema does not know."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        where = ".".join(path + (k,))
        if k not in base:
            allowed = ", ".join(sorted(base)) if isinstance(base, dict) else ""
            raise ConfigError(f"unknown key '{where}': expected one of {allowed}")
        if isinstance(base[k], dict):
            if isinstance(v, dict):
                out[k] = merge(base[k], v, path + (k,))
            elif path and path[0] in ("params", "wall") and isinstance(v, (int, float)) and not isinstance(v, bool):
                out[k] = {p: float(v) for p in base[k]}
            else:
                raise ConfigError(f"'{where}' = {v!r}: expected a table")
        else:
            out[k] = _coerce(where, base[k], v)
    return out


def _coerce(where, default, v):
    if isinstance(default, bool) or isinstance(v, bool):
        raise ConfigError(f"'{where}' = {v!r}: booleans are not accepted here")
    if isinstance(default, float):
        if not isinstance(v, (int, float)):
            raise ConfigError(f"'{where}' = {v!r}: expected a number")
        return float(v)
    if isinstance(default, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int):
            raise ConfigError(f"'{where}' = {v!r}: expected an integer")
        return v
    if isinstance(default, str) and not isinstance(v, str):
        raise ConfigError(f"'{where}' = {v!r}: expected a string")
    return v


def parse_value(text: str):
    """A --set value: TOML syntax for numbers and strings, bare words as strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(cfg: dict, sets) -> dict:
    """Apply ``key.sub=value`` overrides."""
    for s in sets or ():
        if "=" not in s:
            raise ConfigError(f"--set {s!r}: expected KEY=VALUE, e.g. params.gamma_s.bb=2")
        key, val = s.split("=", 1)
        parts = key.strip().split(".")
        over = {}
        cur = over
        for p in parts[:-1]:
            cur[p] = {}
            cur = cur[p]
        cur[parts[-1]] = parse_value(val.strip())
        cfg = merge(cfg, upgrade(over))
    return cfg


def validate(cfg: dict) -> dict:
    import math as _m
    for (sec, key), (ok, allowed) in RANGES.items():
        v = cfg[sec][key]
        vals = v.items() if isinstance(v, dict) else [(None, v)]
        for sub, x in vals:
            name = f"{sec}.{key}" + (f".{sub}" if sub else "")
            if isinstance(x, float) and not _m.isfinite(x):
                raise ConfigError(f"'{name}' = {x!r} is not allowed: expected a finite number, {allowed}")
            if not ok(x):
                raise ConfigError(f"'{name}' = {x!r} is not allowed: expected {allowed}")
    _check_wall(cfg)
    _check_fits(cfg)
    # rules that tie keys together are the scene's own (one source): build it, and say what went
    # wrong in the configuration's own words (the scene names its fields, e.g. 'cylinder.L')
    try:
        scene_from(cfg)
    except ConfigError as e:
        msg = str(e)
        for internal, key in SCENE_NAMES.items():
            if msg.startswith(internal + " ="):
                msg = f"'{key}'" + msg[len(internal):]
            elif "." in internal:
                msg = msg.replace(internal, key)
        raise ConfigError(msg) from None
    if cfg["run"]["measure_every"] > cfg["run"]["revolutions"]:
        raise ConfigError(f"'run.measure_every' = {cfg['run']['measure_every']} is not allowed: expected "
                          f"<= run.revolutions = {cfg['run']['revolutions']}")
    check_steps(cfg)
    return cfg


# the step counter is a 32-bit integer in the state (and in every records row)
MAX_STEPS = 2 ** 31 - 1


def check_steps(cfg: dict, revolutions=None, what="run.revolutions"):
    """Every interval of the run in steps must be a count the state can hold: revolutions of
    1e308 used to pass validation and end in an OverflowError traceback."""
    spr = steps_per_revolution(cfg)
    for key in ("revolutions", "measure_every", "snapshot_every", "checkpoint_every"):
        v = cfg["run"][key] if (key != "revolutions" or revolutions is None) else revolutions
        name = what if key == "revolutions" else f"run.{key}"
        steps = v * spr
        if not math.isfinite(steps) or steps > MAX_STEPS:
            limit = MAX_STEPS / spr
            raise ConfigError(f"'{name}' = {v!r} is not allowed: expected <= {limit:.6g} revolutions (at "
                              f"{spr:.6g} steps per revolution the run's step counter holds {MAX_STEPS} steps)")


# the scene's field names -> the configuration keys that set them (for messages)
SCENE_NAMES = {"cylinder.D": "scene.D", "cylinder.L": "scene.L", "cylinder.ends": "scene.ends",
               "cylinder.wall": "wall.type", "cylinder.bumps": "wall.bumps", "dt": "scene.dt", "skin": "scene.skin",
               "dtype": "scene.dtype", "params.u_reset": "params.u_reset", "params.omega": "scene.omega"}


def _check_fits(cfg: dict):
    """The drum must hold a big particle and the initial lattice must hold N particles:
    refused here, before anything of size N is allocated."""
    sc = cfg["scene"]
    d_big = sc["b"] * D_SMALL
    if sc["D"] <= d_big:
        raise ConfigError(f"'scene.D' = {sc['D']!r} is not allowed: the drum cannot hold a big particle "
                          f"(diameter b * 2^(1/6) = {d_big:.3f}); expected D > {d_big:.3f}")
    if sc["ends"] == "caps" and sc["L"] <= d_big:
        raise ConfigError(f"'scene.L' = {sc['L']!r} is not allowed: the drum cannot hold a big particle "
                          f"between its caps (diameter {d_big:.3f}); expected L > {d_big:.3f}")
    cap = initial.lattice_capacity(sc["D"], sc["L"], sc["ends"], D_SMALL + initial.SITE_GAP)
    n = n_particles(cfg)
    if n > cap:
        fill_max = cap / (initial.TABLE1_DENSITY * math.pi * (sc["D"] / 2) ** 2 * sc["L"])
        key = "initial.N" if cfg["initial"]["N"] > 0 else "initial.fill"
        val = cfg["initial"]["N"] if key == "initial.N" else cfg["initial"]["fill"]
        raise ConfigError(f"'{key}' = {val!r} does not fit: the initial lattice of a drum with D = {sc['D']:g}, "
                          f"L = {sc['L']:g} holds at most {cap} particles (N <= {cap}, fill <= {fill_max:.3f})")


def _check_wall(cfg: dict):
    """The [wall] rules that tie keys together: every choice is a name, and a key that
    the named choice does not use is refused rather than ignored."""
    w = cfg["wall"]
    if w["type"] != "spheres" and w["bumps"] != BUMPS_DEFAULT:
        raise ConfigError(f"'wall.bumps' = {w['bumps']!r} has no effect with wall.type = {w['type']!r}: it is the "
                          f"diameter of the fixed spheres of wall.type = \"spheres\"")
    if w["spring"] == "own":
        set_ks = [f"wall.k_s.{k}" for k in SPECIES_KEYS if w["k_s"][k] != -1]
        if set_ks:
            raise ConfigError(f"{', '.join(set_ks)} and wall.spring = \"own\" both set the wall's k_s: "
                              f"use wall.own_k_s, or wall.spring = \"pairs\" with the per-species entries")
        if cfg["scene"]["history"] == "none":
            raise ConfigError("wall.spring = \"own\" needs a restoring-spring sub-model, but scene.history = "
                              "\"none\": set scene.history = \"spring\" (with params.k_s = 0 the pairs' spring "
                              "exerts nothing) or wall.spring = \"pairs\"")
    elif w["own_k_s"] != DEFAULTS["wall"]["own_k_s"]:
        raise ConfigError(f"'wall.own_k_s' = {w['own_k_s']!r} has no effect with wall.spring = \"pairs\": "
                          f"set wall.spring = \"own\"")


def upgrade(data: dict) -> dict:
    """A configuration file of an earlier version in today's keys, meaning the same run:
    ``scene.tangential = "paper" | "paper_projected" | "lammps" | "none"`` is
    ``scene.history = "spring" | "spring_projected" | "lammps" | "none"`` (the registry's
    names, one vocabulary since issue 35); both keys at once are refused."""
    data = copy.deepcopy(data)
    sc = data.get("scene")
    if isinstance(sc, dict) and "tangential" in sc:
        old = sc.pop("tangential")
        if "history" in sc:
            raise ConfigError(f"'scene.tangential' = {old!r} and 'scene.history' = {sc['history']!r} both name the "
                              f"history sub-model: keep scene.history (scene.tangential is its old spelling)")
        if old not in LEGACY_TANGENTIAL:
            raise ConfigError(f"'scene.tangential' = {old!r} is not allowed: it is the old spelling of scene.history, "
                              f"whose values were {tuple(LEGACY_TANGENTIAL)}; write scene.history = one of "
                              f"{tuple(_sm.HISTORY)}")
        sc["history"] = LEGACY_TANGENTIAL[old]
    return data


def upgrade_stored(data: dict) -> dict:
    """A configuration stored by an earlier version, in today's keys, meaning the same run:
    :func:`upgrade`'s spellings, and before ``wall.type`` a smooth wall was ``wall.bumps = 0``
    (and before ``wall.bumps`` existed every wall was smooth).  Without this, such a run would
    resume under today's default wall."""
    data = upgrade(data)
    w = data.setdefault("wall", {})
    if "type" not in w:
        bumps = w.pop("bumps", 0.0)
        w["type"] = "spheres" if bumps > 0 else "smooth"
        if bumps > 0:
            w["bumps"] = bumps
    w.setdefault("spring", "pairs")
    return data


def stored(data: dict) -> dict:
    """A configuration as a run of any version stored it (the parsed ``config`` attribute, or a
    collected result's copy of it), in today's keys with today's defaults filled in: two stored
    configurations of the same run compare equal whichever versions wrote them (a job started
    before ``scene.history`` and resumed after it is one run, not two)."""
    return validate(merge(DEFAULTS, upgrade_stored(data)))


def from_stored(text: str, where="the run file") -> dict:
    """The validated configuration of a run file's ``config`` attribute (any version); a
    damaged one is a one-line refusal, not a traceback."""
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, TypeError) as e:
        raise ConfigError(f"{where}: its stored configuration is damaged ({str(e).splitlines()[0]}); the run "
                          f"cannot be resumed: start it again with --force, or restore a copy") from None
    try:
        return stored(data)
    except ConfigError as e:
        raise ConfigError(f"{where}: its stored configuration is not valid ({e})") from None


def load(path=None, sets=(), small_default=True) -> dict:
    """Read, merge with defaults, apply overrides and validate."""
    cfg = copy.deepcopy(DEFAULTS)
    if path is None:
        if small_default:
            cfg = merge(cfg, SMALL)
    else:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {str(p)!r} does not exist")
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: not valid TOML: {e}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{p}: not a text file (a TOML configuration is UTF-8 text)") from None
        except OSError as e:
            raise ConfigError(f"{p}: cannot be read ({e.strerror or e})") from None
        cfg = merge(cfg, upgrade(data))
    cfg = apply_sets(cfg, sets)
    return validate(cfg)


def differences(a: dict, b: dict, ignore=()) -> list:
    """[(key, value in a, value in b)] of the entries where two configurations differ."""
    out = []
    for sec in a:
        for k in a[sec]:
            key = f"{sec}.{k}"
            if key in ignore:
                continue
            x, y = a[sec][k], b.get(sec, {}).get(k)
            if isinstance(x, dict):
                out += [(f"{key}.{p}", x[p], (y or {}).get(p)) for p in x if x[p] != (y or {}).get(p)]
            elif x != y:
                out.append((key, x, y))
    return out


def dumps(cfg: dict) -> str:
    """TOML text of a configuration (flat enough for a hand-written writer)."""
    lines = []

    def val(v):
        if isinstance(v, str):
            return '"' + v.replace('\\', '\\\\').replace('"', '\\"') + '"'
        if isinstance(v, float):
            return repr(v)
        return str(v)

    for sec in ("scene", "params", "wall", "initial", "run"):
        lines.append(f"[{sec}]")
        subs = []
        for k, v in cfg[sec].items():
            if isinstance(v, dict):
                subs.append((k, v))
            else:
                lines.append(f"{k} = {val(v)}")
        for k, v in subs:
            lines.append(f"{k} = {{ " + ", ".join(f"{a} = {val(b)}" for a, b in v.items()) + " }")
        lines.append("")
    return "\n".join(lines)


def scene_from(cfg: dict):
    """The :class:`~jaxgran.scene.Scene` a configuration describes."""
    import numpy as np
    sc, pa = cfg["scene"], cfg["params"]

    def table(name):
        t = pa[name]
        return np.array([[t["ss"], t["sb"]], [t["sb"], t["bb"]]])

    return scenes.drum(D=sc["D"], L=sc["L"], omega=sc["omega"], b=sc["b"], ends=sc["ends"], dtype=sc["dtype"],
                       dt=sc["dt"], skin=sc["skin"],
                       contact=ContactModel(normal=sc["normal"], damping=sc["damping"], friction=sc["friction"],
                                            history=sc["history"], rolling=sc["rolling"]),
                       wall=cfg["wall"]["coefficients"], wall_overrides=wall_overrides(cfg),
                       wall_type=cfg["wall"]["type"], bumps=cfg["wall"]["bumps"],
                       k_n=pa["k_n"], gamma_n=pa["gamma_n"], k_s=pa["k_s"], u_reset=pa["u_reset"],
                       gravity=(0.0, pa["gravity_y"], 0.0), gamma_s=table("gamma_s"), mu=table("mu"),
                       **{k: table(k) for k in _sm.COEFFS if k not in _sm.CORE_COEFFS})


def wall_overrides(cfg: dict) -> dict:
    """{coefficient: {species index: value}} of the [wall] entries set explicitly (not -1),
    and the wall's own k_s of ``wall.spring = "own"``."""
    out = {}
    for k in WALL_COEFFS:
        vals = {i: v for i, v in enumerate(cfg["wall"][k][s] for s in SPECIES_KEYS) if v != -1}
        if vals:
            out[k] = vals
    if cfg["wall"]["spring"] == "own":
        out["k_s"] = {i: cfg["wall"]["own_k_s"] for i in range(len(SPECIES_KEYS))}
    return out


def n_particles(cfg: dict) -> int:
    N = cfg["initial"]["N"]
    return N if N > 0 else initial.n_from_fill(cfg["initial"]["fill"], cfg["scene"]["D"], cfg["scene"]["L"])


def steps_per_revolution(cfg: dict) -> float:
    return 2 * math.pi / (cfg["scene"]["omega"] * cfg["scene"]["dt"]) if cfg["scene"]["omega"] > 0 else math.inf


if __name__ == "__main__":
    print(markdown())
