"""Walls: the rotating cylinder, its end caps and flat planes.

Walls reuse the pair :class:`~jaxgran.contact.ContactLaw`; a wall contact is a
pair contact whose partner has infinite mass and a prescribed surface
velocity.  The contact point lies on the wall surface, at distance ``h`` from
the particle centre, and ``h`` is also the torque arm (so angular momentum
about the contact point is exactly balanced, as for pairs).
Particle-wall coefficients come from the ``wall_*`` tables of the params (by default
the particle's own species-pair values).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .contact import ContactLaw, gather_wall_coeffs, safe_norm


def wall_contact(law: ContactLaw, params, species, diameter, h, n, v_rel, omega, u, dt, wall_spin=None):
    """Force and torque of one wall on every particle.

    h: (N,) distance centre-wall; n: (N,3) unit normal from wall into particle;
    v_rel: (N,3) particle velocity minus wall surface velocity at the contact;
    wall_spin: the wall's angular velocity (3,) (None: a wall at rest), which a rolling
    resistance measures the particle's spin against.
    Returns (force, torque or None, new u or None)."""
    c = gather_wall_coeffs(params, species)
    reach = 0.5 * diameter
    overlap = reach - h
    contact = overlap > 0
    v_n = jnp.sum(v_rel * n, -1)
    fn = law.normal_force(c, overlap, h, reach, v_n, params.epsilon, reach)   # R_eff: the radius (a flat wall)
    force = fn[:, None] * n
    torque = None
    hist = law.split_history(u)
    if law.tangential:
        v_s = v_rel - v_n[:, None] * n
        if omega is not None:
            # surface velocity of the particle at the contact point: omega x (-h n)  (Eq. 4 with the wall)
            v_s = v_s - h[:, None] * jnp.cross(omega, n)
        f_t, hist["history"] = law.tangential_force(c, v_s, jnp.abs(fn), hist.get("history"), contact, dt,
                                                    params.u_reset, n)
        force = force + f_t
        torque = -h[:, None] * jnp.cross(n, f_t)
    if law.rolls and omega is not None:
        # as LAMMPS's flat wall: R_eff = the particle's radius
        rel = omega if wall_spin is None else omega - wall_spin
        t_r, hist["rolling"] = law.rolling_torque(c, rel, n, reach[:, None], jnp.abs(fn), hist.get("rolling"),
                                                  contact, dt)
        torque = t_r if torque is None else torque + t_r
    return force, torque, law.join_history(hist)


def cylinder_geometry(position, R):
    """Distance to the curved wall and inward normal (safe for a particle on the axis)."""
    xy = position.at[:, 2].set(0.0)
    rho = safe_norm(xy)
    on_axis = rho <= 0
    n = jnp.where(on_axis[:, None], jnp.array([-1.0, 0.0, 0.0], position.dtype),
                  -xy / jnp.where(on_axis, 1.0, rho)[:, None])
    return R - rho, n


def cylinder_forces(law, scene, params, pos, vel, omega, parts, u, dt):
    R = scene.cylinder.R
    with jax.named_scope("cylinder"):
        h, n = cylinder_geometry(pos, R)
        c = -R * n                                       # contact point on the wall
        zhat = jnp.array([0.0, 0.0, 1.0], pos.dtype)
        v_wall = params.omega * jnp.cross(jnp.broadcast_to(zhat, c.shape), c)
        wlaw = law if scene.cylinder.rough else law.without_tangential()
        return wall_contact(wlaw, params, parts.species, parts.diameter, h, n, vel - v_wall,
                            omega, u, dt, wall_spin=params.omega * zhat)


def bump_lattice(cyl):
    """(angular spacing, number of rings along z, axial spacing) of the bump lattice."""
    n_th = max(int(math.floor(2 * math.pi * cyl.R / cyl.bumps)), 3)
    n_z = max(int(math.floor(cyl.L / cyl.bumps)), 1)
    return 2 * math.pi / n_th, n_z, cyl.L / n_z


def bump_phase(omega, t, dtype):
    """Angle of the bump lattice at time t, reduced to [0, 2 pi)."""
    return jnp.mod(jnp.asarray(omega, dtype) * jnp.asarray(t, dtype), 2 * math.pi)


def bump_forces(law, scene, params, pos, vel, omega, parts, t):
    """A geometrically rough wall: fixed spheres of diameter ``d_w = cylinder.bumps`` on
    a square (arc, z) lattice of spacing ~d_w with centres on the wall surface (radius
    R), turning with the drum (angle Omega t).  Each particle is tested against the 3x3
    lattice sites nearest to it; a bump is a pair partner of infinite mass moving with
    velocity Omega z x r_w and spin Omega z (Eqs. 1-4 with j = the bump; no restoring
    spring: bump contacts carry no history).  Returns (force, torque or None)."""
    cyl = scene.cylinder
    R, L, dw = cyl.R, cyl.L, cyl.bumps
    dth, n_z, dz = bump_lattice(cyl)
    dt_ = pos.dtype
    blaw = law.without_history()          # bump contacts carry no history (no spring, no rolling)
    with jax.named_scope("bumps"):
        om = jnp.asarray(params.omega, dt_)
        phi0 = bump_phase(params.omega, t, dt_)
        th = jnp.arctan2(pos[:, 1], pos[:, 0]) - phi0
        k_th = jnp.round(th / dth)
        k_z = jnp.round(pos[:, 2] / dz - 0.5)
        c = gather_wall_coeffs(params, parts.species)
        F = jnp.zeros_like(pos)
        T = None if omega is None else jnp.zeros_like(pos)
        zhat = jnp.array([0.0, 0.0, 1.0], dt_)
        for a in (-1.0, 0.0, 1.0):
            for b in (-1.0, 0.0, 1.0):
                ang = (k_th + a) * dth + phi0
                zb = (k_z + b + 0.5) * dz
                if scene.caps:
                    valid = (k_z + b >= 0) & (k_z + b <= n_z - 1)
                else:
                    valid = jnp.ones_like(zb, bool)
                    zb = jnp.mod(zb, L)
                rb = jnp.stack([R * jnp.cos(ang), R * jnp.sin(ang), zb], -1)
                rij = pos - rb
                if not scene.caps:
                    rij = rij.at[:, 2].set(rij[:, 2] - L * jnp.round(rij[:, 2] / L))
                r = safe_norm(rij)
                n = rij / jnp.where(r > 0, r, 1.0)[:, None]
                reach = 0.5 * (parts.diameter + dw)
                overlap = jnp.where(valid, reach - r, -1.0)
                contact = overlap > 0
                v_w = om * jnp.cross(jnp.broadcast_to(zhat, rb.shape), rb)
                vij = vel - v_w
                v_n = jnp.sum(vij * n, -1)
                reff = 0.5 * parts.diameter * dw / (parts.diameter + dw)
                fn = blaw.normal_force(c, overlap, r, reach, v_n, params.epsilon, reff)
                f = fn[:, None] * n
                if blaw.tangential:
                    wi = (parts.diameter / (parts.diameter + dw))[:, None]
                    v_s = vij - v_n[:, None] * n
                    spin = om * zhat * (1.0 - wi)
                    if omega is not None:
                        spin = spin + wi * omega
                    v_s = v_s - jnp.cross(spin, rij)
                    f_t, _ = blaw.tangential_force(c, v_s, jnp.abs(fn), None, contact, scene.dt,
                                                   params.u_reset, n)
                    f = f + f_t
                    if T is not None:
                        T = T - wi * jnp.cross(rij, f_t)
                F = F + f
        return F, T


def cap_forces(law, scene, params, pos, vel, parts, dt):
    """Smooth flat caps at z = 0 and z = L: normal force and damping only."""
    L = scene.cylinder.L
    slaw = law.without_tangential()
    with jax.named_scope("caps"):
        f = 0.0
        for h, nz in ((pos[:, 2], 1.0), (L - pos[:, 2], -1.0)):
            n = jnp.broadcast_to(jnp.array([0.0, 0.0, nz], pos.dtype), pos.shape)
            fk, _, _ = wall_contact(slaw, params, parts.species, parts.diameter, h, n, vel, None, None, dt)
            f = f + fk
        return f


def plane_forces(law, scene, params, pos, vel, omega, parts, plane_u, dt):
    """Static flat planes; rough ones carry per-particle history in ``plane_u``."""
    force = jnp.zeros_like(pos)
    torque = None if omega is None else jnp.zeros_like(pos)
    new_u = []
    k_rough = 0
    with jax.named_scope("planes"):
        for plane in scene.planes:
            p = jnp.asarray(plane.point, pos.dtype)
            nn = jnp.asarray(plane.normal, pos.dtype)
            h = (pos - p) @ nn
            n = jnp.broadcast_to(nn, pos.shape)
            if plane.rough:
                u = None if plane_u is None else plane_u[k_rough]
                f, t, un = wall_contact(law, params, parts.species, parts.diameter, h, n, vel, omega, u, dt)
                if un is not None:
                    new_u.append(un)
                k_rough += 1
            else:
                f, t, _ = wall_contact(law.without_tangential(), params, parts.species, parts.diameter,
                                       h, n, vel, None, None, dt)
            force = force + f
            if t is not None:
                torque = torque + t
    return force, torque, (jnp.stack(new_u) if new_u else None)
