"""Ready-made scenes: the drum, and small test scenes (a pair, a sphere on a plane)."""
from __future__ import annotations

import numpy as np

from .scene import (BUMPS_DEFAULT, ContactModel, Cylinder, Plane, Species, D_SMALL, WALL_DEFAULT_TYPE, default_params,
                    make_scene, wall_reading)


def drum(D=30.0, L=60.0, omega=0.2, b=1.8, ends="caps", dtype="float32", dt=0.005, skin=0.3,
         contact=ContactModel(), wall="own", wall_overrides=None, wall_type=WALL_DEFAULT_TYPE, bumps=BUMPS_DEFAULT,
         **param_overrides):
    """The paper's rotating drum with its default coefficients (MODEL.md).

    ``wall``: the reading of the particle-wall coefficients (``'own'`` or ``'big'``,
    :func:`~jaxgran.scene.wall_reading`); ``wall_overrides`` = {coefficient: {species:
    value}} then sets single entries of the wall tables; ``wall_type``: the curved wall's
    kind by name, ``'smooth'`` or ``'spheres'`` (:class:`~jaxgran.scene.Cylinder`; the default
    is the evidence's, docs/model.md "Wall readings"); ``bumps``: the fixed spheres' diameter
    (default: the small nominal diameter)."""
    species = (Species("small", D_SMALL), Species("big", b * D_SMALL))
    params = default_params(2, omega=omega, **param_overrides)
    tabs = wall_reading(params, wall)
    for k, vals in (wall_overrides or {}).items():
        t = tabs.get("wall_" + k)
        t = np.diagonal(np.asarray(getattr(params, k), float)).copy() if t is None else t.copy()
        for i, v in vals.items():
            t[i] = v
        tabs["wall_" + k] = t
    params = default_params(2, omega=omega, **param_overrides, **tabs)   # validates the wall tables
    return make_scene(species=species, params=params, cylinder=Cylinder(D, L, ends=ends, wall=wall_type, bumps=bumps), dt=dt,
                      dtype=dtype, skin=skin, contact=contact)


def box_scene(half=6.0, dtype="float64", dt=0.005, gravity=None, planes=(),
              contact=ContactModel(), b=1.8, skin=0.3, **param_overrides):
    """A wall-less (or plane-bounded) cubic region for pair and plane tests; ``gravity``: a
    vector (gravity on) or ``None`` (off)."""
    species = (Species("small", D_SMALL), Species("big", b * D_SMALL))
    params = default_params(2, gravity=(0.0, 0.0, 0.0) if gravity is None else gravity, **param_overrides)
    return make_scene(species=species, params=params, planes=planes, domain_lo=(-half,) * 3,
                      domain_hi=(half,) * 3, dt=dt, dtype=dtype, contact=contact, skin=skin,
                      gravity=gravity is not None)


def floor_scene(rough=True, **kw):
    """A box with a floor plane at y = 0 (normal +y)."""
    return box_scene(planes=(Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rough=rough),), **kw)
