"""Engine physics: rolling, conservation laws, Coulomb limits, history, drum wall, effects."""

import dataclasses
import re
import numpy as np
import pytest
import jax
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import core, scenes
from jaxgran.contact import ContactLaw, Coeffs


def test_sphere_sliding_on_rough_plane_ends_rolling_at_5_7():
    sc = scenes.floor_scene(rough=True, gravity=(0.0, -5.0, 0.0), dt=0.001, dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    m = 1.0
    h0 = 0.5 * d - m * 5.0 / 1000.0          # static equilibrium overlap
    v0 = 1.0
    st = sim.init_state([[0.0, h0, 0.0]], [[v0, 0, 0]], diameter=[d], species=[0])
    n = 3000
    s, rec = sim.rollout(sc.params, st, n,
                                record=lambda s: (s.position, s.velocity, s.omega))
    pos, vel, om = (np.asarray(a) for a in rec)
    h = pos[:, 0, 1]
    I = m * d * d / 10
    # angular momentum about the contact point (on the plane below the centre)
    Lc = -m * h * vel[:, 0, 0] + I * om[:, 0, 2]
    assert np.max(np.abs(Lc - Lc[0])) < 1e-3 * abs(Lc[0])
    v_end = vel[-1, 0, 0]
    h_end = h[-1]
    expected = v0 / (1 + I / (m * h_end ** 2))       # rolling without slipping about the contact
    assert abs(v_end / expected - 1) < 2e-3, (v_end, expected)
    assert abs(v_end / v0 - 5 / 7) < 0.01
    # rolling: the surface does not slip
    assert abs(vel[-1, 0, 0] + h_end * om[-1, 0, 2]) < 1e-3


def _cloud(sc, n, rng, spin=True):
    lat = np.array([[x, y, z] for x in range(3) for y in range(3) for z in range(3)], float)[:n]
    pos = (lat - 1.0) * 1.05 + rng.normal(0, 0.02, (n, 3))
    vel = rng.normal(0, 1.0, (n, 3))
    vel -= vel.mean(0)
    om = rng.normal(0, 2.0, (n, 3)) if spin else None
    sp = (rng.random(n) < 0.3).astype(int)
    d = np.where(sp == 1, 1.8 * jg.D_SMALL, jg.D_SMALL) - 0.2 * rng.random(n)
    return pos * np.where(sp[:, None] == 1, 1.0, 1.0), vel, om, d, sp


def test_newton_third_law_conserves_momentum_and_angular_momentum(rng):
    sc = scenes.box_scene(half=30.0, dtype="float64")
    sim = jg.Simulation(sc)
    pos, vel, om, d, sp = _cloud(sc, 20, rng)
    pos = pos * 2.2  # no initial overlap
    vel = -0.4 * pos + 0.3 * vel      # converging: many collisions
    vel -= vel.mean(0)
    st = sim.init_state(pos, vel, omega=om, diameter=d, species=sp)
    m = np.asarray(st.particles.mass)[:, None]
    I = np.asarray(st.particles.inertia)[:, None]

    def totals(s):
        p = np.sum(m * np.asarray(s.velocity), 0)
        L = np.sum(m * np.cross(np.asarray(s.position), np.asarray(s.velocity)) + I * np.asarray(s.omega), 0)
        return p, L

    p0, L0 = totals(st)
    s1 = sim.run(st, 1500)
    assert int(s1.n_rebuilds) > 1
    # contacts really happened and dissipated energy
    ke = lambda s: 0.5 * np.sum(m * np.asarray(s.velocity) ** 2)
    assert ke(s1) < 0.95 * ke(st)
    p1, L1 = totals(s1)
    scale_p = np.sum(m * np.abs(vel))
    scale_L = np.sum(m * np.linalg.norm(np.cross(pos, vel), axis=1)[:, None]) + np.sum(I * np.abs(om))
    assert np.max(np.abs(p1 - p0)) < 1e-12 * scale_p
    assert np.max(np.abs(L1 - L0)) < 1e-11 * scale_L


def test_coulomb_caps_and_reset_unit():
    k = 200
    r = np.random.default_rng(0)
    c = Coeffs(*(jnp.asarray(x) for x in (np.full(k, 1000.), np.full(k, 5.), np.full(k, 10.),
                                          np.full(k, 0.3), np.full(k, 500.))))
    v_s = jnp.asarray(r.normal(0, 2, (k, 3)) * r.random((k, 1)) ** 4)
    u = jnp.asarray(r.normal(0, 0.04, (k, 3)))
    fn = jnp.asarray(np.abs(r.normal(0, 5, k)))
    n = jnp.asarray(np.tile([1.0, 0, 0], (k, 1)))
    contact = jnp.asarray(r.random(k) < 0.8)
    f_fric, _ = ContactLaw(friction="viscous_coulomb").tangential_force(c, v_s, fn, None, contact, 0.005, 0.1, n)
    f_hist, u_new = ContactLaw(history="spring").tangential_force(c, v_s, fn, u, contact, 0.005, 0.1, n)
    lim = 0.3 * np.asarray(fn)
    assert np.all(np.linalg.norm(np.asarray(f_fric), axis=1) <= lim * (1 + 1e-12))
    assert np.all(np.linalg.norm(np.asarray(f_hist), axis=1) <= lim * (1 + 1e-12))
    # below the cap the viscous force is exactly -gamma_s v_s
    free = np.asarray(contact) & (10 * np.linalg.norm(np.asarray(v_s), axis=1) < lim)
    assert free.any()
    np.testing.assert_allclose(np.asarray(f_fric)[free], -10 * np.asarray(v_s)[free])
    un = np.asarray(u_new)
    raw = np.asarray(u + 0.005 * v_s)
    reset = np.linalg.norm(raw, axis=1) > 0.1
    assert reset.any() and (~reset & np.asarray(contact)).any()
    assert np.all(un[reset] == 0) and np.all(un[~np.asarray(contact)] == 0)
    keep = ~reset & np.asarray(contact)
    np.testing.assert_array_equal(un[keep], raw[keep])


def _pressed_pair_scene(skin=0.2):
    """Two particles pressed by gravity into a corner (floor y=0, wall x=0), sliding in z
    against each other; a third particle far away moves fast and forces rebuilds."""
    from jaxgran import Plane
    planes = (Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rough=True), Plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), rough=True))
    sc = scenes.box_scene(half=10.0, planes=planes, gravity=(-5.0, -5.0, 0.0), dt=0.002, dtype="float64", skin=skin)
    d = jg.D_SMALL
    h = 0.5 * d - 0.005
    pos = [[h, h, 0.0], [h + d - 0.01, h, 0.0], [5.0, h + 3, 0.0]]
    vel = [[0.0, 0.0, 0.3], [0.0, 0.0, -0.3], [3.0, 0.0, 0.0]]
    return sc, pos, vel, [d, d, d]


def _pair_history(rec, n, a=1, b=0):
    out = []
    for k in range(n):
        sel = (np.asarray(rec.pairs.i[k]) == a) & (np.asarray(rec.pairs.j[k]) == b)
        assert sel.sum() == 1, f"pair ({a},{b}) missing at step {k}"
        out.append(np.asarray(rec.pairs.u[k])[sel][0])
    return np.asarray(out)


def test_coulomb_limits_hold_every_step_and_history_survives_rebuilds():
    n = 600
    runs = {}
    for skin in (0.2, 3.0):
        sc, pos, vel, d = _pressed_pair_scene(skin)
        sim = jg.Simulation(sc)
        st = sim.init_state(pos, vel, diameter=d, species=[0, 0, 0])
        s, rec = sim.rollout(sc.params, st, n, record=lambda s: s)
        runs[skin] = (sc, sim, s, rec)
    sc, sim, s, rec = runs[0.2]
    assert int(s.n_rebuilds) >= 20 and int(runs[3.0][2].n_rebuilds) <= 2
    # the same contacts seen by two other laws: friction without history, history without friction
    fric_sc = sc.replace(contact=jg.ContactModel(friction="viscous_coulomb", history="none"))
    hist_sc = sc.replace(contact=jg.ContactModel(friction="none", history="spring"))
    assert jg.contact.law_for(fric_sc) == ContactLaw(friction="viscous_coulomb")
    assert jg.contact.law_for(hist_sc) == ContactLaw(history="spring")
    fric = core.parts(fric_sc.model, sc.params)["pair_forces"]
    hist = core.parts(hist_sc.model, sc.params)["pair_forces"]
    mu = np.asarray(sc.params.mu)[0, 0]
    capped = 0
    for k in range(0, n - 1):
        sk = jax.tree_util.tree_map(lambda a: a[k], rec)
        pf = fric(sk)
        ph = hist(sk)
        lim = mu * np.abs(np.asarray(pf["fn"]))
        nf = np.linalg.norm(np.asarray(pf["f_t"]), axis=1)
        assert np.all(nf <= lim * (1 + 1e-12))
        assert np.all(np.linalg.norm(np.asarray(ph["f_t"]), axis=1) <= lim * (1 + 1e-12))
        capped += int(np.sum((nf > 0) & (nf >= lim * (1 - 1e-9))))
    assert capped > 0, "the test never reached the Coulomb limit"
    u_many = _pair_history(rec, n)
    u_few = _pair_history(runs[3.0][3], n)
    assert np.max(np.linalg.norm(u_many, axis=1)) > 1e-3
    # the contact's u is identical whether or not rebuilds moved it between slots
    np.testing.assert_array_equal(u_many, u_few)


def test_rebuild_carries_history_exactly():
    sc, pos, vel, d = _pressed_pair_scene()
    sim = jg.Simulation(sc)
    st = sim.init_state(pos, vel, diameter=d, species=[0, 0, 0])
    st = sim.run(st, 50)
    key = lambda s: {(int(a), int(b)): np.asarray(u) for a, b, u in zip(s.pairs.i, s.pairs.j, s.pairs.u)
                     if a < 3}
    before = key(st)
    assert np.linalg.norm(before[(1, 0)]) > 0
    # reversed slot order and a new capacity: pairs land in other slots
    P = st.pairs.i.shape[0]
    perm = np.arange(P)[::-1].copy()
    shuffled = st.replace(pairs=jax.tree_util.tree_map(lambda a: a[perm], st.pairs))
    big = sim.with_capacity(shuffled, jg.neighbours.Capacity(pairs=P + 37, window=sim.capacity.window), False)
    after = key(big)
    assert set(after) >= {(1, 0)}
    np.testing.assert_array_equal(after[(1, 0)], before[(1, 0)])
    # a pair not in contact has no history
    for k, v in after.items():
        if k != (1, 0):
            assert np.all(v == 0)


def test_history_forgotten_when_contact_ends():
    sc = scenes.box_scene(half=8.0, dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    # glancing collision: tangential sliding during contact, then separation
    st = sim.init_state([[-0.6, 0.3, 0], [0.6, -0.3, 0]], [[1.0, 0.0, 0.5], [-1.0, 0, -0.5]],
                        diameter=[d, d], species=[0, 0])
    s, rec = sim.rollout(sc.params, st, 200, record=lambda s: (s.pairs.u, s.position))
    u, pos = np.asarray(rec[0]), np.asarray(rec[1])
    gap = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1) - d
    contact = gap < 0
    assert contact.any() and not contact[-1]
    assert np.max(np.abs(u[contact.nonzero()[0][1]])) > 0
    assert np.all(u[-1] == 0)


@pytest.mark.parametrize("rough", [True, False])
def test_drum_wall_drags_a_sphere_only_when_rough(rough):
    sc = jg.make_scene(params=jg.default_params(omega=0.2), cylinder=jg.Cylinder(10.0, 10.0, rough=rough),
                       dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    R = 5.0
    st = sim.init_state([[0.0, -(R - 0.5 * d + 0.005), 5.0]], None, diameter=[d], species=[0])
    s, rec = sim.rollout(sc.params, st, 100, record=lambda s: (s.velocity, s.omega))
    v = np.asarray(rec[0])[:, 0]
    if rough:
        # the wall surface at the bottom moves along +x for Omega > 0 (speed Omega R = 1):
        # it drags the sphere along +x and spins it so that its bottom moves with the wall
        assert v[:, 0].max() > 0.05
        assert np.asarray(rec[1])[:, 0, 2].max() > 0.5
    else:
        assert np.max(np.abs(v[:, 0])) < 1e-12 and np.max(np.abs(v[:, 2])) < 1e-12
        if rec[1] is not None:
            assert np.all(np.asarray(rec[1]) == 0)


def test_caps_are_smooth():
    """A particle sliding along a cap in x keeps its tangential velocity (no friction)."""
    sc = jg.make_scene(params=jg.default_params(omega=0.0, gravity=(0, 0, -5.0)),
                       cylinder=jg.Cylinder(12.0, 10.0), dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    st = sim.init_state([[0.0, 0.0, 0.5 * d - 0.005]], [[0.5, 0.0, 0.0]], diameter=[d], species=[0])
    s = sim.run(st, 300)
    assert abs(float(s.velocity[0, 0]) - 0.5) < 1e-12
    assert np.all(np.asarray(s.omega) == 0)


def _lowered_text(sc, n=2):
    sim = jg.Simulation(sc)
    ini = jg.initial.drum_initial(sc, 30, seed=0)
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    f = jax.jit(lambda p, s: sim.rollout(p, s, n)[0])
    return f.lower(sc.params.astype(sc.jdtype), st).as_text(debug_info=True), st


def test_effects_absent_from_traced_step():
    full = scenes.drum(D=10, L=10, dtype="float32", wall_type="spheres")
    txt_full, st_full = _lowered_text(full)
    nofric = scenes.drum(D=10, L=10, dtype="float32", wall_type="spheres",
                         contact=jg.ContactModel(friction="none", history="none"))
    txt_nf, st_nf = _lowered_text(nofric)
    periodic = scenes.drum(D=10, L=10, ends="periodic", dtype="float32")
    txt_p, _ = _lowered_text(periodic)
    assert "friction" not in nofric.effects
    assert full.effects == ("normal", "damping", "friction", "history", "cylinder", "bumps", "caps", "gravity")
    assert nofric.effects == ("normal", "damping", "cylinder", "bumps", "caps", "gravity")
    smooth = scenes.drum(D=10, L=10, dtype="float32", wall_type="smooth")
    txt_s, _ = _lowered_text(smooth)
    assert "bumps" not in smooth.effects and "bumps" not in txt_s and "bumps" in txt_full
    for scope in ("friction", "history", "caps", "damping", "cylinder", "bumps"):
        assert f'"{scope}' in txt_full or f"/{scope}" in txt_full, scope
    assert "friction" not in txt_nf and "history" not in txt_nf
    assert "caps" not in txt_p and "caps" in txt_full
    if jg.native.available():
        # the native kernels: the template instance is picked by the flags and the history code
        def flags(t):
            found = {}
            for kind, f, h in re.findall(r"@jaxgran_(\w+?)_f(?:32|64)\([^\n]*?flags = (\d+) : i64, "
                                         r"hcode = (\d+) : i64", t):
                found.setdefault(kind, set()).add((int(f), int(h)))
            return found
        N = jg.native
        tang = (N.FLAG_DAMPING | N.FLAG_FRICTION | N.FLAG_SPIN, N.HISTORY_CODES["spring"])
        none = N.HISTORY_CODES["none"]

        def plus(fh, bits):
            return (fh[0] | bits, fh[1])
        assert flags(txt_full) == {"pair_forces": {tang}, "cylinder_forces": {plus(tang, N.FLAG_ROUGH | N.FLAG_CAPS)}}
        assert flags(txt_nf) == {"pair_forces": {(N.FLAG_DAMPING, none)},
                                 "cylinder_forces": {(N.FLAG_DAMPING | N.FLAG_ROUGH | N.FLAG_CAPS, none)}}
        assert flags(txt_p) == {"pair_forces": {plus(tang, N.FLAG_PERIODIC)},
                                "cylinder_forces": {plus(tang, N.FLAG_PERIODIC | N.FLAG_ROUGH)}}
    # no spin and no history arrays at all
    assert st_nf.omega is None and st_nf.pairs.u is None and st_nf.wall_u is None
    assert st_full.omega is not None and st_full.pairs.u is not None and st_full.wall_u is not None
    assert len(jax.tree_util.tree_leaves(st_nf)) < len(jax.tree_util.tree_leaves(st_full))


def test_the_contact_law_of_a_model_cannot_be_swapped():
    """The native kernels read the model's sub-model codes and the jnp law is made from the same
    model; neither a Model nor its ContactModel can be changed in place (a changed law is another
    model, so another engine and another program)."""
    m = scenes.drum(D=8, L=8).model
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.contact = jg.ContactModel(history="none")
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.contact.history = "none"


def test_float32_scene_stays_float32():
    sc = scenes.drum(D=10, L=10, dtype="float32")
    sim = jg.Simulation(sc)
    ini = jg.initial.drum_initial(sc, 40, seed=0)
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    s = sim.run(st, 20)
    for leaf in jax.tree_util.tree_leaves(s):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert leaf.dtype == jnp.float32


def test_fit_trims_the_pair_array_and_keeps_pairs_and_history():
    sc = scenes.drum(D=10, L=8, dtype="float64")
    ini = jg.initial.drum_initial(sc, 150, seed=2)
    sim = jg.Simulation(sc, chunk=100)
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species,
                        capacity=jg.neighbours.Capacity(pairs=5000, window=32))
    st = sim.run(st, 300)
    x = np.asarray(st.position)
    d = np.asarray(st.particles.diameter)
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    n = int(np.sum(np.triu(r < 0.5 * (d[:, None] + d[None]) + sc.skin, 1)))   # pairs needed now
    fitted = sim.fit(st, margin=1.1)
    assert fitted.pairs.i.shape[0] == int(np.ceil(n * 1.1)) + 16 < 5000
    assert sim.capacity.pairs == fitted.pairs.i.shape[0]
    key = lambda s: {(int(a), int(b)): tuple(np.asarray(u)) for a, b, u in zip(s.pairs.i, s.pairs.j, s.pairs.u)
                     if a < s.n}
    before, after = key(st), key(fitted)
    assert len(after) == n
    held = {k: u for k, u in before.items() if any(u)}
    assert len(held) > 20
    assert all(after[k] == u for k, u in held.items())          # every contact keeps its u exactly
    assert sim.fit(fitted) is fitted                    # already fitted: unchanged
    out = sim.run(fitted, 100)
    assert np.all(np.isfinite(np.asarray(out.position)))
    with pytest.raises(jg.ConfigError, match="margin"):
        sim.fit(st, margin=0.5)


def test_lammps_tangential_law_against_a_hand_computed_sliding_contact():
    """LAMMPS tangential linear_history + damping velocity: one cap on -k xi - gamma v,
    the spring rescaled to the cap, no reset (contact.ContactLaw._lammps_tangential).
    A contact sliding at v = 0.4 along x with |f_n| = 10, k = 500, gamma = 2, mu = 0.5, dt = 0.01."""
    from jaxgran.contact import ContactLaw, Coeffs
    law = ContactLaw(friction="viscous_coulomb", history="lammps")
    c = Coeffs(*(jnp.asarray(x) for x in (1000.0, 5.0, 2.0, 0.5, 500.0)))
    n = jnp.array([0.0, 0.0, 1.0])
    v = jnp.array([0.4, 0.0, 0.0])
    u = jnp.zeros(3)
    forces, hist = [], []
    for _ in range(4):
        f, u = law.tangential_force(c, v, jnp.asarray(10.0), u, jnp.asarray(True), 0.01, 0.1, n)
        forces.append(float(f[0]))
        hist.append(float(u[0]))
    # by hand: xi = 0.004 -> f = -2 - 0.8 = -2.8 (under the cap 5); xi = 0.008 -> -4.8;
    # xi = 0.012 -> -6.8 > 5: f = -5, xi = (5 - 0.8)/500 = 0.0084; then xi = 0.0124 -> -7.0 -> -5, xi = 0.0084
    np.testing.assert_allclose(forces, [-2.8, -4.8, -5.0, -5.0], rtol=1e-12)
    np.testing.assert_allclose(hist, [0.004, 0.008, 0.0084, 0.0084], rtol=1e-12)
    # the paper's law on the same contact caps f_v and f_h apart: |f_t| reaches 2 mu |f_n| = 10 ... here 0.8 + 5
    paper = ContactLaw(friction="viscous_coulomb", history="spring")
    u = jnp.zeros(3)
    for _ in range(4):
        f, u = paper.tangential_force(c, v, jnp.asarray(10.0), u, jnp.asarray(True), 0.01, 0.1, n)
    assert float(f[0]) == pytest.approx(-0.8 - 5.0)
    # history is rotated into the tangent plane keeping its length, and forgotten when the contact ends
    f, u2 = law.tangential_force(c, jnp.zeros(3), jnp.asarray(10.0), jnp.array([0.0, 0.003, 0.004]),
                                 jnp.asarray(True), 0.01, 0.1, n)
    np.testing.assert_allclose(np.asarray(u2), [0.0, 0.005, 0.0], atol=1e-15)
    f, u3 = law.tangential_force(c, v, jnp.asarray(10.0), u, jnp.asarray(False), 0.01, 0.1, n)
    assert float(jnp.abs(u3).sum()) == 0.0 and float(jnp.abs(f).sum()) == 0.0


def test_frozen_spin_slides_at_the_coulomb_deceleration_while_a_free_sphere_rolls():
    """Two spheres launched sliding on a rough floor; the one with frozen spin never rolls:
    it decelerates at mu g (wall mu = 0.1 for small particles; viscous friction only, so one
    cap) until it stops, its spin stays exactly zero; the free one rolls off at 5/7 of its speed."""
    sc = scenes.floor_scene(rough=True, gravity=(0.0, -5.0, 0.0), dt=0.001, dtype="float64", half=20.0,
                            contact=jg.ContactModel(history="none"))
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    h0 = 0.5 * d - 5.0 / 1000.0
    parts = jg.make_particles(sc, [d, d], [0, 0], frozen_spin=[1])
    st = sim.init_state([[-10.0, h0, 0.0], [-10.0, h0, 5.0]], [[1.0, 0, 0], [1.0, 0, 0]], particles=parts)
    s, rec = sim.rollout(sc.params, st, 1000, record=lambda s: (s.velocity, s.omega))
    vel, om = np.asarray(rec[0]), np.asarray(rec[1])
    assert np.all(om[:, 1] == 0.0)                                  # frozen: exactly no spin
    # sliding at the Coulomb limit: v(t) = 1 - mu g t (t = 1: 0.5)
    assert vel[-1, 1, 0] == pytest.approx(1.0 - 0.1 * 5.0 * 1.0, abs=5e-3)
    assert vel[-1, 0, 0] == pytest.approx(5 / 7, abs=0.01)          # the free one rolls
    with pytest.raises(jg.ConfigError, match="frozen_spin"):
        jg.make_particles(sc, [d, d], [0, 0], frozen_spin=[2])


def test_scene_replace_gives_a_new_cylinder_its_own_box():
    sc = scenes.drum(D=10.0, L=10.0, ends="periodic")
    big = sc.replace(cylinder=jg.Cylinder(20.0, 30.0, ends="periodic"))
    assert big.domain_hi[2] == 30.0 and big.domain_hi[0] > 10.0
    # an explicit box is still honoured
    boxed = sc.replace(cylinder=jg.Cylinder(20.0, 30.0), domain_lo=(-12, -12, -1), domain_hi=(12, 12, 31))
    assert boxed.domain_hi == (12.0, 12.0, 31.0)


def test_gravity_in_params_for_a_scene_built_without_it_is_refused():
    sc = scenes.box_scene(half=4.0, dtype="float64")          # no gravity
    sim = jg.Simulation(sc)
    st = sim.init_state([[0.0, 0, 0]], diameter=[1.0], species=[0])
    with pytest.raises(jg.ConfigError, match="without gravity"):
        sim.run(st, 10, params=sc.params.replace(gravity=np.array([0.0, -5.0, 0.0])))
