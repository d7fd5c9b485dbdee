"""The native (C++) pair kernel and builder against the jnp reference paths.

The native kernel re-implements contact.py's law in C++; these cross-checks are
what keeps the two code paths one model: every sub-model combination, periodic
z, the threaded split, dtype, a whole trajectory, and the fallback switch."""
import dataclasses
import re
import zlib

import numpy as np
import pytest
import jax
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import scenes
from jaxgran import core
from jaxgran.scene import ContactModel

pytestmark = pytest.mark.skipif(not jg.native.available(),
                                reason="native kernel not built on this machine (no C++ compiler)")


def _dense_state(sc, n, side, seed, ends=None):
    """A random, heavily overlapping packing with random velocities, spins and histories."""
    rng = np.random.default_rng(seed)
    if sc.cylinder is not None:
        R = sc.cylinder.R - 0.1                               # many touch the curved wall
        rho, phi = R * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
        pos = np.stack([rho * np.cos(phi), rho * np.sin(phi), sc.cylinder.L * rng.random(n)], 1)
        pos[2, :2] = 0.0                                      # a particle on the axis
    else:
        pos = (rng.random((n, 3)) - 0.5) * side
    pos[1] = pos[0]                                           # coincident centres
    species = rng.integers(0, 2, n)
    diam = np.where(species == 1, sc.d_max, 1.0) - 0.2 * rng.random(n)
    sim = jg.Simulation(sc, neighbours="sweep")
    om = rng.normal(size=(n, 3)) if sc.spin else None
    st = sim.init_state(pos, rng.normal(size=(n, 3)), omega=om, diameter=diam, species=species)
    if st.pairs.u is not None:
        u = 0.06 * rng.normal(size=st.pairs.u.shape)          # some beyond the reset threshold
        st = st.replace(pairs=st.pairs.replace(u=jnp.asarray(u, sc.jdtype)))
    return st


# the cross-check table: (normal, damping, friction, history, rolling)
# the default suite runs every template parameter at least once (each slot's every choice, both
# damping switches); the rest of the 2 x 2 x 3 linear grid is `slow` (about 14 s a row on CI)
_FAST = {("viscous", "viscous_coulomb", "spring"), ("viscous", "none", "none"), ("none", "viscous_coulomb", "spring_projected"),
         ("viscous", "viscous_coulomb", "none"), ("none", "none", "spring")}
CASES = [pytest.param(nm, d, f, h, "none", marks=() if (d, f, h) in _FAST else pytest.mark.slow)
         for nm in ("linear",) for d in ("viscous", "none") for f in ("viscous_coulomb", "none")
         for h in ("spring", "spring_projected", "none")] + [
    ("hertz", "viscous", "viscous_coulomb", "spring", "none"),
    ("lj", "viscous", "viscous_coulomb", "spring", "none"),
    ("dmt", "viscous", "viscous_coulomb", "spring", "none"),
    ("linear", "viscous", "viscous_coulomb", "spring", "sds"),
]
# coefficients of the sub-models beyond the paper's, so that each row's sub-models act
EXTRA = dict(k_r=300.0, gamma_r=0.5, mu_r=0.05, cohesion=0.3)


def _extra():
    return {k: v for k, v in EXTRA.items() if k in jg.submodels.COEFFS}


@pytest.mark.parametrize("normal,damping,friction,history,rolling", CASES)
def test_native_pair_kernel_matches_the_jnp_law(normal, damping, friction, history, rolling):
    cm = ContactModel(normal=normal, damping=damping, friction=friction, history=history, rolling=rolling)
    sc = scenes.box_scene(half=9.0, dtype="float64", contact=cm, **_extra())
    st = _dense_state(sc, 1500, 12.0,
                      seed=zlib.crc32(f"{normal}{damping}{friction}{history}".encode()) % 1000)
    assert int(jnp.sum(st.pairs.i < st.n)) > 4096                # the threaded split is used
    assert core.kernel_of(sc.model, kernel="native")["kernel"] == "native"
    got, want = _native_and_jnp_pairs(sc, st, rtol=1e-9, atol=1e-11)
    assert (got[1] is None) == (want[1] is None) == (not sc.spin)
    assert (got[2] is None) == (want[2] is None) == (history == "none" and rolling == "none")


def _native_and_jnp_pairs(sc, st, rtol, atol):
    """The pair kernel's (forces, torques, new histories) on both paths, asserted equal within ``rtol`` and
    ``atol`` x each output's scale, in the scene's dtype, with the same slots zeroed in the new histories."""
    got = jax.jit(core.parts(sc.model, sc.params, kernel="native")["pairs"])(st)
    want = jax.jit(core.parts(sc.model, sc.params, kernel="jnp")["pairs"])(st)
    for g, w in zip(got, want):
        if w is not None:
            scale = float(jnp.max(jnp.abs(w)))
            assert scale > 0 and g.dtype == w.dtype == sc.jdtype
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=rtol, atol=atol * scale)
    if got[2] is not None and want[2] is not None:   # resets happened and contacts ended: the same slots zeroed
        assert np.array_equal(np.asarray(got[2]) == 0, np.asarray(want[2]) == 0)
    return got, want


@pytest.mark.parametrize("history", ["spring", "none"])
def test_native_float32_lanes_match_the_jnp_law(history):
    """The float32 kernel fills its lanes sixteen slots at a time (pairs.cc, gather16, with AVX-512) or
    contact by contact: either way each contact's forces, torques and new history must be the law's, on
    a dense bed whose runs of slots end mid-group and whose histories are set (some past the reset)."""
    cm = ContactModel(normal="linear", damping="viscous", friction="viscous_coulomb", history=history)
    sc = scenes.box_scene(half=9.0, dtype="float32", contact=cm)
    st = _dense_state(sc, 1500, 12.0, seed=11)
    assert int(jnp.sum(st.pairs.i < st.n)) > 4096 and st.pairs.i.shape[0] % 16 != 0
    assert sc.jdtype == jnp.float32
    got, want = _native_and_jnp_pairs(sc, st, rtol=2e-4, atol=2e-5)
    assert (got[2] is None) == (want[2] is None) == (history == "none")


# (ends, rough, friction, history, rolling)
# default: both ends, rough and smooth, each tangential choice once; the rest of the grid is `slow`
_WALL_FAST = {("caps", True, "viscous_coulomb", "spring"), ("periodic", True, "viscous_coulomb", "spring_projected"),
              ("caps", True, "none", "spring"), ("periodic", True, "viscous_coulomb", "none"),
              ("caps", False, "viscous_coulomb", "spring"), ("periodic", False, "none", "none")}
WALL_CASES = [pytest.param(ends, rough, fric, hist, "none",
                           marks=() if (ends, rough, fric, hist) in _WALL_FAST else pytest.mark.slow)
              for ends in ("caps", "periodic") for rough in (True, False)
              for fric, hist in (("viscous_coulomb", "spring"), ("viscous_coulomb", "none"), ("none", "spring"),
                                 ("viscous_coulomb", "spring_projected"), ("none", "none"))] + [
    ("caps", True, "viscous_coulomb", "spring", "sds"),
]


@pytest.mark.parametrize("ends,rough,friction,history,rolling", WALL_CASES)
def test_native_wall_kernel_matches_the_jnp_walls(ends, rough, friction, history, rolling):
    cm = ContactModel(friction=friction, history=history, rolling=rolling)
    sc0 = scenes.drum(D=12, L=10, ends=ends, dtype="float64", contact=cm, **_extra())
    sc = dataclasses.replace(sc0, cylinder=jg.Cylinder(12.0, 10.0, ends=ends, rough=rough))
    st = _dense_state(sc, 900, None, seed=11)
    got = jax.jit(core.parts(sc.model, sc.params, kernel="native")["walls"])(st)
    want = jax.jit(core.parts(sc.model, sc.params, kernel="jnp")["walls_ref"])(st)   # cylinder + caps, jnp
    touching = np.asarray(jnp.linalg.norm(want[0], axis=-1) > 0)
    assert touching.sum() > 50                                # the wall acts
    assert np.all(np.isfinite(np.asarray(got[0])))            # also for the particle on the axis
    for g, w in zip(got, want):
        if w is None:
            assert g is None or not np.any(np.asarray(g))
            continue
        scale = float(jnp.max(jnp.abs(w)))
        assert scale > 0
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12 * scale)
    assert (got[2] is None) == (not (rough and (history != "none" or rolling != "none")))


@pytest.mark.parametrize("history", ["spring", "none"])
def test_native_wall_lanes_in_float32_match_the_jnp_walls(history):
    """The curved wall's law in SIMD lanes (walls.cc, wall_lanes) in float32, the study's dtype: 16 float32
    lanes per register, so more than one block and a part-filled last one (over 50 touching particles), the
    particle on the axis among them; within float32 rounding of the jnp walls."""
    cm = ContactModel(friction="viscous_coulomb", history=history)
    sc0 = scenes.drum(D=12, L=10, ends="caps", dtype="float32", contact=cm)
    sc = dataclasses.replace(sc0, cylinder=jg.Cylinder(12.0, 10.0, ends="caps", rough=True))
    st = _dense_state(sc, 900, None, seed=5)
    got = jax.jit(core.parts(sc.model, sc.params, kernel="native")["walls"])(st)
    want = jax.jit(core.parts(sc.model, sc.params, kernel="jnp")["walls_ref"])(st)
    touching = np.asarray(jnp.linalg.norm(want[0], axis=-1) > 0)
    assert touching.sum() > 50 and touching.sum() % 16 != 0
    for g, w in zip(got, want):
        if w is None:
            continue
        assert g.dtype == jnp.float32
        scale = float(jnp.max(jnp.abs(w)))
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-4, atol=1e-5 * scale)
        assert np.array_equal(np.asarray(g) == 0, np.asarray(w) == 0)   # the same particles touch


@pytest.mark.parametrize("ends,friction", [("caps", "viscous_coulomb"), ("periodic", "viscous_coulomb"),
                                           ("caps", "none")])
def test_native_bump_wall_matches_the_jnp_bumps(ends, friction):
    """The geometrically rough wall (fixed spheres turning with it), at a time when the
    lattice has turned by a non-trivial angle, native against jnp."""
    cm = ContactModel(friction=friction, history="spring")
    sc = scenes.drum(D=12, L=10, ends=ends, dtype="float64", contact=cm, wall_type="spheres", bumps=1.122)
    st = _dense_state(sc, 900, None, seed=12)
    st = st.replace(step=jnp.asarray(12345, st.step.dtype))
    p = sc.params.astype(sc.jdtype).replace(omega=jnp.asarray(0.2))
    got = jax.jit(core.parts(sc.model, p, kernel="native")["walls"])(st)
    want = jax.jit(core.parts(sc.model, p, kernel="jnp")["walls_ref"])(st)      # at t = step dt
    smooth = dataclasses.replace(sc, cylinder=jg.Cylinder(12.0, 10.0, ends=ends))
    plain = jax.jit(core.parts(smooth.model, p, kernel="jnp")["walls_ref"])(st)
    bumps_only = np.linalg.norm(np.asarray(want[0]) - np.asarray(plain[0]), axis=-1)
    assert (bumps_only > 0).sum() > 50                        # the bumps act
    for g, w in zip(got, want):
        if w is None:
            continue
        scale = float(jnp.max(jnp.abs(w)))
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12 * scale)


def test_native_kernel_periodic_float32_and_thread_count(monkeypatch):
    sc = scenes.drum(D=16, L=12, ends="periodic", dtype="float32")
    st = _dense_state(sc, 1500, None, seed=5)
    assert float(jnp.max(st.position[:, 2])) > 11.0 and int(jnp.sum(st.pairs.i < st.n)) > 4096
    p = sc.params.astype(sc.jdtype)
    want = jax.jit(lambda s: core.forces(sc.model, p, s, kernel="jnp"))(st)
    outs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("JAXGRAN_NATIVE_THREADS", threads)
        outs.append(jax.jit(lambda s: core.forces(sc.model, p, s, kernel="native"))(st))
    # the work is split into fixed chunks whatever the thread count: bit-identical results
    for a, b in zip(outs[0][:3], outs[1][:3]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for got in outs:
        for g, w in zip(got[:3], want[:3]):
            scale = float(jnp.max(jnp.abs(w)))
            assert g.dtype == jnp.float32
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=2e-4, atol=2e-5 * scale)


def test_a_vmapped_batch_is_one_native_call_and_each_member_keeps_its_solo_bits(monkeypatch):
    """vmap over members reaches the pair, wall and builder kernels as one call (no loop over
    members in the program), the members side by side on the threads; each member's forces,
    histories and pair array are those of its own unbatched call, bit for bit."""
    monkeypatch.setenv("JAXGRAN_NATIVE_THREADS", "2")
    sc = scenes.drum(D=12, L=10, ends="caps", dtype="float32")
    base = _dense_state(sc, 900, None, seed=31)
    rng = np.random.default_rng(7)
    dt_ = base.position.dtype

    def jitter(a, s):
        return a + jnp.asarray(s * rng.normal(size=a.shape), dt_)
    mems = [base.replace(position=jitter(base.position, 0.05), velocity=jitter(base.velocity, 0.5),
                         omega=jitter(base.omega, 0.5)) for _ in range(3)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *mems)
    parts = core.parts(sc.model, sc.params, kernel="native")
    for name in ("pairs", "walls"):
        f = parts[name]
        assert "while" not in jax.jit(jax.vmap(f)).lower(batch).as_text()     # one call, not a member loop
        got = jax.jit(jax.vmap(f))(batch)
        for k, m in enumerate(mems):
            for g, s in zip(got, jax.jit(f)(m)):
                if s is not None:
                    np.testing.assert_array_equal(np.asarray(g)[k], np.asarray(s))
    m_ = sc.model
    need = core.pairs_needed(m_, core.pair_list(m_, base.position, jg.neighbours.Capacity(pairs=64),
                                                neighbours="native"), base, neighbours="native")
    pl = core.pair_list(m_, base.position, jg.neighbours.Capacity(pairs=2 * need), neighbours="native")
    got = core.build(m_, pl, batch, batched=True, neighbours="native")
    for k, m in enumerate(mems):
        solo = core.build(m_, pl, m, neighbours="native")
        assert int(jnp.sum(solo.pairs.i < solo.n)) > 1000
        for g, s in ((got.pairs.i, solo.pairs.i), (got.pairs.j, solo.pairs.j), (got.pairs.u, solo.pairs.u)):
            np.testing.assert_array_equal(np.asarray(g)[k], np.asarray(s))
    # a member that keeps its old pairs (its own rebuild criterion did not fire) skips the build: an
    # empty array, which its caller discards; the others are their solo builds still
    part = core.build(m_, pl, got, batched=True, neighbours="native", active=jnp.array([True, False, True]))
    assert bool(jnp.all(part.pairs.i[1] == base.n)) and not bool(jnp.any(part.error[1]))
    for k in (0, 2):
        np.testing.assert_array_equal(np.asarray(part.pairs.i[k]), np.asarray(got.pairs.i[k]))
        np.testing.assert_array_equal(np.asarray(part.pairs.u[k]), np.asarray(got.pairs.u[k]))


def test_native_and_jnp_trajectories_agree():
    """A settling drum bed, 400 steps, float64: native kernel + native builder vs the
    jnp kernel + sweep builder (different pair orders, so agreement is to rounding growth)."""
    sc = scenes.drum(D=10, L=8, dtype="float64")
    ini = jg.initial.drum_initial(sc, 150, seed=4)
    out = {}
    for kern, nb in (("native", "native"), ("jnp", "sweep")):
        sim = jg.Simulation(sc, chunk=200, neighbours=nb, kernel=kern)
        assert sim.kernel == kern
        st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
        out[kern] = sim.run(st, 400)
        assert int(out[kern].n_rebuilds) > 3
    a, b = out["native"], out["jnp"]
    np.testing.assert_allclose(np.asarray(a.position), np.asarray(b.position), rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(a.omega), np.asarray(b.omega), rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(a.wall_u), np.asarray(b.wall_u), rtol=0, atol=1e-9)


def test_the_stepped_loop_carries_the_histories_in_place_and_a_live_input_keeps_its_values():
    """The pair and wall kernels write the new histories over the old (input_output_aliases), so the
    compiled loop's body copies neither history array back into its carry (a per-step copy of the
    (P, 3) array is what the aliasing removed); where the old history is still needed after the call,
    XLA keeps it intact: the kernel's outputs equal the outputs of a call whose input stays live."""
    sc = scenes.drum(D=10, L=8, ends="caps", dtype="float32")
    sim = jg.Simulation(sc)
    ini = jg.initial.drum_initial(sc, 150, seed=4)
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    assert st.pairs.u is not None and st.wall_u is not None
    text = jax.jit(lambda p, s: sim.rollout(p, s, 3)[0]).lower(sc.params.astype(sc.jdtype), st).compile().as_text()
    bodies = set(re.findall(r"\bbody=(%[\w.\-]+)", text))
    assert bodies
    comps = {m.group(1): m.group(2) for m in re.finditer(r"^(%[\w.\-]+) \([^\n]*\{\n(.*?)^\}", text, re.S | re.M)}
    shapes = {f"f32[{','.join(map(str, a.shape))}]" for a in (st.pairs.u, st.wall_u)}
    for b in bodies:
        copies = [ln for ln in comps[b].splitlines() if " copy(" in ln and any(f"= {s}" in ln for s in shapes)]
        assert not copies, copies
    parts = core.parts(sc.model, sc.params, kernel="native")
    for name, old in (("pairs", lambda s: s.pairs.u), ("walls", lambda s: s.wall_u)):
        f = parts[name]
        alone = jax.jit(f)(st)
        live = jax.jit(lambda s: (f(s), old(s)))(st)           # the old history is an output too
        np.testing.assert_array_equal(np.asarray(live[1]), np.asarray(old(st)))
        for a, b in zip(alone, live[0]):
            if a is not None:
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_native_builder_counts_beyond_capacity_and_carries_history_exactly():
    sc = scenes.box_scene(half=9.0, dtype="float64")
    st = _dense_state(sc, 600, 9.0, seed=2)
    m, Capacity = sc.model, jg.neighbours.Capacity

    def build(pairs):
        pl = core.pair_list(m, st.position, Capacity(pairs=pairs), neighbours="native")
        return pl, core.build(m, pl, st, neighbours="native")
    n_need = core.pairs_needed(m, build(64)[0], st, neighbours="native")
    assert n_need == int(jnp.sum(st.pairs.i < st.n))
    _, over = build(n_need - 7)
    assert int(over.error) & jg.state.ERR_PAIR_OVERFLOW
    _, fits = build(n_need + 9)
    assert int(fits.error) == 0
    pairs = fits.pairs
    old = {(int(a), int(b)): tuple(u) for a, b, u in zip(st.pairs.i, st.pairs.j, np.asarray(st.pairs.u))
           if a < st.n}
    new = {(int(a), int(b)): tuple(u) for a, b, u in zip(pairs.i, pairs.j, np.asarray(pairs.u)) if a < st.n}
    assert new == old                                     # same pairs, every u bit for bit
    assert np.all(np.asarray(pairs.i)[n_need:] == st.n)   # padding


def test_kernel_choice_is_validated_and_jnp_can_be_forced():
    sc = scenes.box_scene(dtype="float64")
    with pytest.raises(ValueError, match="kernel"):
        core.kernel_of(sc.model, kernel="fortran")
    with pytest.raises(ValueError, match="neighbour method"):
        core.kernel_of(sc.model, neighbours="octree")
    assert core.kernel_of(sc.model, kernel="jnp")["kernel"] == "jnp"
    assert core.kernel_of(sc.model)["kernel"] == "native"


def test_unbuildable_native_kernels_fall_back_with_a_warning_or_fail_when_required(monkeypatch, tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder should be")
    monkeypatch.setattr(jg.native.kernels, "load_state", {"loaded": None, "why": None})
    monkeypatch.setenv("JAXGRAN_CACHE", str(blocked / "cache"))
    with pytest.warns(UserWarning, match="native CPU kernels unavailable"):
        assert not jg.native.available()
    assert "Error" in jg.native.reason()
    monkeypatch.setattr(jg.native.kernels, "load_state", {"loaded": None, "why": None})
    monkeypatch.setenv("JAXGRAN_NATIVE", "1")
    with pytest.raises(OSError):
        jg.native.available()
    monkeypatch.setattr(jg.native.kernels, "load_state", {"loaded": None, "why": None})
    monkeypatch.setenv("JAXGRAN_NATIVE", "0")
    assert not jg.native.available() and jg.native.reason() == "JAXGRAN_NATIVE=0"
    assert core.kernel_of(scenes.box_scene(dtype="float64").model)["kernel"] == "jnp"


@pytest.mark.parametrize("wall_type", ["smooth", "spheres"])
def test_native_walls_match_the_jnp_walls_with_the_cohesive_law(wall_type):
    """The DMT normal law at the cylinder, the caps and the wall's fixed spheres (their R_eff: the
    particle's radius at the flat surfaces, r r_b / (r + r_b) at a sphere), native against jnp."""
    cm = ContactModel(normal="dmt")
    sc = scenes.drum(D=12, L=10, ends="caps", dtype="float64", contact=cm, wall_type=wall_type, **_extra())
    st = _dense_state(sc, 900, None, seed=13).replace(step=jnp.asarray(777, jnp.int32))
    p = sc.params.replace(omega=jnp.asarray(0.2))
    got = jax.jit(core.parts(sc.model, p, kernel="native")["walls"])(st)
    want = jax.jit(core.parts(sc.model, p, kernel="jnp")["walls_ref"])(st)
    hertz = sc.replace(contact=ContactModel(normal="hertz"))
    plain = jax.jit(core.parts(hertz.model, p, kernel="jnp")["walls_ref"])(st)
    pulled = np.linalg.norm(np.asarray(want[0]) - np.asarray(plain[0]), axis=-1) > 0
    assert pulled.sum() > 50                                          # the cohesion acts at the walls
    for g, w in zip(got, want):
        if w is not None:
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10,
                                       atol=1e-12 * float(jnp.max(jnp.abs(w))))


@pytest.mark.parametrize("dtype,periodic,frozen", [("float64", False, False), ("float32", True, True)])
def test_the_native_leapfrog_is_its_jnp_contract_and_differentiates_as_it(dtype, periodic, frozen):
    """The native update of positions, velocities and spins and its rebuild trigger against the
    jnp contract (Engine.leapfrog_ref, also its derivative rule): the same values to rounding, the same
    decision on both sides of the threshold, a NaN that triggers nothing (as jnp.max(...) > limit), and
    the reference's tangents."""
    sc = scenes.drum(D=10, L=8, ends="periodic" if periodic else "caps", dtype=dtype)
    rng = np.random.default_rng(3)
    n = 40
    st = _dense_state(sc, n, 0, 3)
    if frozen:
        st = st.replace(particles=st.particles.replace(spin_free=jnp.asarray(rng.random(n) > 0.3)))
    parts = core.parts(sc.model, sc.params, kernel="native")
    nat, ref_fn = parts["leapfrog"], parts["leapfrog_ref"]
    W = 6 if sc.spin else 3
    accp = jnp.asarray(rng.normal(size=(n, W)) * 50, sc.jdtype)
    accw = jnp.asarray(rng.normal(size=(n, W)) * 50, sc.jdtype)
    assert "jaxgran_leapfrog" in jax.jit(nat).lower(st, st.position, accp, accw).as_text()
    half = 0.5 * sc.skin
    tol = dict(rtol=1e-6, atol=1e-6) if dtype == "float32" else dict(rtol=1e-13, atol=1e-13)
    x = ref_fn(st, st.position, accp, accw)[0]
    for shift, expect in ((0.9 * half, False), (1.1 * half, True)):
        # the reference positions: the new ones, but particle 0's displaced by `shift` along x
        ref = x.at[0, 0].add(-shift)
        got, want = nat(st, ref, accp, accw), ref_fn(st, ref, accp, accw)
        for a, b in zip(got[:3], want[:3]):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), **tol)
        assert bool(got[3]) == bool(want[3]) == expect
        if frozen:
            keep = ~np.asarray(st.particles.spin_free)
            np.testing.assert_array_equal(np.asarray(got[2])[keep], np.asarray(st.omega)[keep])
    bad = accp.at[5, 1].set(jnp.nan)
    assert not bool(nat(st, st.position, bad, accw)[3]) and not bool(ref_fn(st, st.position, bad, accw)[3])
    # derivatives: the reference's tangents, through the native primal
    tv = jnp.asarray(rng.normal(size=st.velocity.shape), sc.jdtype)
    ta = jnp.asarray(rng.normal(size=accp.shape), sc.jdtype)

    def f(fun):
        return lambda vel, acc: fun(st.replace(velocity=vel), st.position, acc, accw)[:2]
    (_, dn), (_, dr) = (jax.jvp(f(g), (st.velocity, accp), (tv, ta)) for g in (nat, ref_fn))
    for a, b in zip(dn, dr):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), **tol)


@pytest.mark.parametrize("dtype,periodic", [("float64", False), ("float32", True)])
def test_the_native_leapfrog_names_the_first_bad_particle_as_the_jnp_check_does(dtype, periodic):
    """The step's check (Engine.bad_code) inside the native leapfrog: the first particle whose velocity,
    spin or position went non-finite or which left the drum, and which quantity, the same as the jnp
    check on the same new state, case by case; a healthy step names none."""
    from jaxgran.driver import BAD_QUANTITIES
    sc = scenes.drum(D=10, L=8, ends="periodic" if periodic else "caps", dtype=dtype)
    n = 40
    st = _dense_state(sc, n, 0, 5)
    parts = core.parts(sc.model, sc.params, kernel="native")
    nat, ref_fn = parts["leapfrog"], parts["leapfrog_ref"]
    W = 6 if sc.spin else 3
    zero = jnp.zeros((n, W), sc.jdtype)
    R, L, m = sc.cylinder.R, sc.cylinder.L, sc.d_max
    names = {v: k for k, v in BAD_QUANTITIES.items()}
    names["outside"] = names["position outside the domain"]
    cases = [  # (what is done to the state and the accumulators, the expected (particle, quantity) or None)
        ("healthy", st, zero, None),
        ("a NaN force on 7: its velocity, not the position it spoils", st, zero.at[7, 1].set(jnp.nan), (7, "velocity")),
        ("a NaN torque on 3 and a NaN force on 7: the lower index", st,
         zero.at[7, 0].set(jnp.nan).at[3, 5].set(jnp.nan), (3, "omega")),
        ("an infinite position on 9", st.replace(position=st.position.at[9, 2].set(jnp.inf)), zero, (9, "position")),
        ("12 beyond the curved wall by more than d_max",
         st.replace(position=st.position.at[12].set(jnp.asarray([R + 1.2 * m, 0.0, 1.0], sc.jdtype)),
                    velocity=st.velocity.at[12].set(0.0)), zero, (12, "outside")),
        ("12 just inside the tolerance", st.replace(position=st.position.at[12].set(
            jnp.asarray([0.0, R + 0.8 * m, 1.0], sc.jdtype)), velocity=st.velocity.at[12].set(0.0)), zero, None),
        ("20 beyond the far cap", st.replace(position=st.position.at[20].set(jnp.asarray([0.0, 0.0, L + 1.5 * m], sc.jdtype)),
                                             velocity=st.velocity.at[20].set(0.0)), zero,
         None if periodic else (20, "outside")),
    ]
    for what, s, acc, expect in cases:
        if what == "healthy" or expect is None:
            # a healthy state: no velocity that carries a particle out in one step
            s = s.replace(velocity=jnp.zeros_like(s.velocity))
        got = np.asarray(nat(s, s.position, acc, zero)[4])
        want = np.asarray(ref_fn(s, s.position, acc, zero)[4])
        np.testing.assert_array_equal(got, want, err_msg=what)
        if expect is None:
            assert tuple(got) == (-1, -1), what
        else:
            assert (int(got[0]), int(got[1])) == (expect[0], names[expect[1]]), what


def test_a_nan_in_a_native_drum_run_is_reported_with_step_particle_and_quantity():
    """The report of a NaN through Simulation.run where the check runs inside the native leapfrog."""
    sc = scenes.drum(D=10, L=8, dtype="float32")
    parts = core.parts(sc.model, sc.params, kernel="native")
    s4 = _dense_state(sc, 4, 0, 1)
    acc = jnp.zeros((4, 6), jnp.float32)
    assert "jaxgran_leapfrog" in jax.jit(parts["leapfrog"]).lower(s4, s4.position, acc, acc).as_text()
    g = np.arange(-3.0, 3.1, 1.5)                  # 25 particles apart on a grid, at rest
    pos = np.array([(x, y, 4.0) for x in g for y in g])
    sim = jg.Simulation(sc, kernel="native", chunk=20)
    st = sim.fit(sim.init_state(pos, np.zeros_like(pos), diameter=np.ones(len(pos)), species=np.zeros(len(pos), int)))
    st = sim.run(st, 5)
    bad = st.replace(velocity=st.velocity.at[17, 0].set(jnp.nan))
    with pytest.raises(jg.SimulationError) as e:
        sim.run(bad, 30)
    assert (e.value.particle, e.value.step, e.value.quantity) == (17, int(st.step) + 1, "velocity")


_XLA_THREADS_SCRIPT = """
import hashlib, sys
import numpy as np
import jaxgran as jg
from jaxgran import scenes
from jaxgran.harness.bench import settled_bed
from jaxgran.state import make_particles
pos, diam, species = settled_bed(30.0, 60.0)
sc = scenes.drum(D=30, L=60, dtype="float32", omega=0.2)
sim = jg.Simulation(sc, chunk=250)
st = sim.fit(sim.init_state(pos, particles=make_particles(sc, diam, species)))
st = sim.run(st, int(sys.argv[1]))
h = hashlib.sha256()
for a in (st.position, st.velocity, st.omega, st.pairs.u, st.wall_u):
    h.update(np.asarray(a).tobytes())
print("digest", sim.kernel, h.hexdigest())
"""


def test_the_step_gives_the_same_bits_on_one_core_as_on_two():
    """XLA:CPU splits an elementwise loop over the particles by its thread count, and its vector body
    and remainder loop rounded the leapfrog update's fused multiply-adds differently: the paper-size drum
    (9,415 particles) gave other bits in a process pinned to one core than in one on two (found in
    session 14; a kill-resume on a machine with another core count was not bit for bit).  The native
    leapfrog does the update in one loop of fixed arithmetic: 40 steps of that bed, in a process
    pinned to one core and in one on two, end in the same state digest."""
    import os
    import subprocess
    import sys
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        pytest.skip("needs two cores to compare a one-core process with a two-core one")

    def run(affinity):
        env = dict(os.environ, JAXGRAN_NATIVE_THREADS="1")
        # no shared compilation cache: XLA fixes a loop's partitions when it compiles, so a program compiled
        # on two cores and loaded on one would hide the difference this test looks for
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        pin = ["taskset", "-c", ",".join(map(str, sorted(affinity)))]   # set before XLA sizes its pool
        r = subprocess.run(pin + [sys.executable, "-c", _XLA_THREADS_SCRIPT, "1000"], capture_output=True, text=True,
                           env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        line = [ln for ln in r.stdout.splitlines() if ln.startswith("digest")][-1]
        assert line.split()[1] == "native"
        return line.split()[2]

    assert run({cores[0]}) == run(set(cores[:2]))
