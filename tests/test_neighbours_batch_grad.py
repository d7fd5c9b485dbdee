"""Neighbour builders, capacity overflow, vmap over seeds, gradients."""
import numpy as np
import pytest
import jax
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import scenes, initial
from jaxgran.neighbours import Capacity


def _pairs(s):
    i, j = np.asarray(s.pairs.i), np.asarray(s.pairs.j)
    N = s.position.shape[0]
    listed = list(zip(i[i < N].tolist(), j[i < N].tolist()))
    assert len(listed) == len(set(listed)), "a pair appears twice in the pair array"
    return set(listed)


def _brute(s, sc):
    pos = np.asarray(s.position, np.float64)
    d = np.asarray(s.particles.diameter, np.float64)
    dr = pos[:, None] - pos[None]
    if sc.periodic_z:
        L = sc.cylinder.L
        dr[..., 2] -= L * np.round(dr[..., 2] / L)
    r = np.linalg.norm(dr, axis=-1)
    reach = 0.5 * (d[:, None] + d[None]) + sc.skin
    i, j = np.nonzero((r < reach) & (np.arange(len(d))[:, None] > np.arange(len(d))[None]))
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize("ends", ["caps", "periodic"])
def test_sweep_jaxmd_and_native_builders_find_the_same_pairs(ends):
    sc = scenes.drum(D=12, L=12, ends=ends, dtype="float64")
    ini = initial.drum_initial(sc, 300, seed=3)
    pos = ini.position.copy()
    if ends == "periodic":  # particles straddling the periodic boundary
        pos[:, 2] = np.mod(pos[:, 2] + 5.3, 12.0)
    got = {}
    methods = ("sweep", "jaxmd") + (("native",) if jg.native.available() else ())
    for method in methods:
        sim = jg.Simulation(sc, neighbours=method)
        st = sim.init_state(pos, ini.velocity, diameter=ini.start_diameter, species=ini.species)
        got[method] = _pairs(st)
    ref = _brute(st, sc)
    assert len(ref) > 300
    for method in methods:
        assert got[method] == ref, method


@pytest.mark.parametrize("ends", ["caps", "periodic"])
def test_pairs_at_the_reach_across_column_boundaries_in_every_column(ends):
    """Big-big pairs just inside their reach, split across a column boundary and as far
    apart in z as possible, in every column of a wide drum: window starts are searched
    with the column stride of the sort keys (a rounded stride once shifted the starts
    of high-numbered columns by up to 1.7e-3 and lost such pairs)."""
    sc = scenes.drum(D=40, L=37.3, ends=ends, dtype="float64")
    nb = jg.neighbours.column_grid(sc)
    reach = sc.d_max + sc.skin
    lo = nb["lo"]
    pos = []
    for cx in range(int(nb["ncol"][0]) - 1):
        for cy in range(int(nb["ncol"][1])):
            x = lo[0] + (cx + 1) * nb["colw"][0]
            y = lo[1] + (cy + 0.5) * nb["colw"][1]
            if np.hypot(x, y) > sc.cylinder.R - 2.5:
                continue
            z = 5.0 + 0.37 * ((cx * 7 + cy * 3) % 11)
            pos += [(x - 0.01, y, z), (x + 0.01, y, z - (reach - 2e-4))]
    pos = np.array(pos)
    n = len(pos)
    for method in ("sweep",) + (("native",) if jg.native.available() else ()):
        sim = jg.Simulation(sc, neighbours=method)
        st = sim.init_state(pos, diameter=np.full(n, sc.d_max), species=np.ones(n, int))
        ref = _brute(st, sc)
        assert len(ref) >= n // 2
        assert _pairs(st) == ref, method


def test_overflow_is_detected_grown_and_replayed():
    sc = scenes.drum(D=10, L=10, dtype="float64")
    ini = initial.drum_initial(sc, 120, seed=1)
    ample = jg.Simulation(sc, chunk=100)
    st = ample.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    ref = ample.run(st, 300)
    assert ample.stats["replays"] == 0
    tight = jg.Simulation(sc, chunk=100)
    st2 = tight.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    # squeeze the pair array and the windows below what the settling bed needs
    n_used = int(np.sum(np.asarray(st2.pairs.i) < 120))
    st2 = tight.with_capacity(st2, Capacity(pairs=n_used + 1, window=3), False)
    out = tight.run(st2, 300)
    assert tight.stats["replays"] >= 1
    assert tight.capacity.pairs > n_used + 1
    np.testing.assert_allclose(np.asarray(out.position), np.asarray(ref.position), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(out.velocity), np.asarray(ref.velocity), rtol=0, atol=1e-8)


def test_batch_of_seeds_matches_separate_runs():
    sc = scenes.drum(D=10, L=10, dtype="float64")
    B = 3
    sim = jg.Simulation(sc, chunk=100)
    singles, inits = [], []
    for seed in range(B):
        ini = initial.drum_initial(sc, 80, seed=seed)
        inits.append(sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species))
    batch = sim.stack(inits)
    out_b = sim.run(batch, 200)
    for b in range(B):
        one = jg.Simulation(sc, chunk=100)
        s = one.run(jax.tree_util.tree_map(lambda a: a[b], batch), 200)
        # each member rebuilds when its own criterion fires: its solo run, bit for bit
        np.testing.assert_array_equal(np.asarray(out_b.position[b]), np.asarray(s.position))
        np.testing.assert_array_equal(np.asarray(out_b.omega[b]), np.asarray(s.omega))
        assert int(out_b.n_rebuilds[b]) == int(s.n_rebuilds)
    nr = np.asarray(out_b.n_rebuilds)
    assert len(set(nr.tolist())) > 1          # the seeds did rebuild at different steps


def _grad_setup():
    """A row of three particles pressed by gravity into a corner (floor and wall), sliding
    in z against each other and the walls.  Every contact persists for the whole horizon:
    the pathwise derivative does not see contact onsets (where the damping force jumps),
    so a fair finite-difference check has none."""
    from jaxgran import Plane
    planes = (Plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), rough=True), Plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), rough=True))
    sc = scenes.box_scene(half=8.0, planes=planes, gravity=(-5.0, -5.0, 0.0), dt=0.005, dtype="float64",
                          u_reset=10.0)
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    sp = np.array([0, 1, 0])
    dd = np.where(sp == 1, 1.8 * d, d)
    x = np.cumsum(np.r_[0.5 * dd[0] - 0.004, 0.5 * (dd[1:] + dd[:-1]) - 0.012])
    pos = np.column_stack([x, 0.5 * dd - 0.006, np.zeros(3)])
    vel = np.array([[0.0, 0.05, 0.4], [0.0, 0.0, -0.2], [0.0, -0.05, 0.3]])
    st = sim.init_state(pos, vel, diameter=dd, species=sp)
    return sc, sim, st


def test_gradients_match_central_differences():
    sc, sim, st = _grad_setup()
    w = jnp.asarray(np.random.default_rng(5).normal(size=st.position.shape))

    def loss(theta):
        p = sc.params.replace(mu=theta[0] * sc.params.mu, gamma_s=theta[1] * sc.params.gamma_s,
                              k_s=theta[2] * sc.params.k_s, gamma_n=theta[3] * sc.params.gamma_n)
        s, _ = sim.rollout(p, st, 200, checkpoint=True)
        return jnp.sum(w * s.position) + jnp.sum(s.velocity ** 2)

    theta = jnp.ones(4)
    g = jax.jit(jax.grad(loss))(theta)
    f = jax.jit(loss)
    eps = 1e-5
    fd = np.array([(f(theta.at[k].add(eps)) - f(theta.at[k].add(-eps))) / (2 * eps) for k in range(4)])
    assert np.all(np.isfinite(np.asarray(g)))
    assert np.all(np.abs(fd) > 1e-4), fd   # every parameter matters in this scene
    np.testing.assert_allclose(np.asarray(g), fd, rtol=0.03, atol=1e-6)


def test_gradient_is_finite_at_zero_sliding_and_coincident_centres():
    sc = scenes.box_scene(half=5.0, dtype="float64")
    sim = jg.Simulation(sc)
    d = jg.D_SMALL
    st = sim.init_state([[0.0, 0, 0], [0.0, 0, 0], [d - 0.05, 0, 0]], np.zeros((3, 3)),
                        diameter=[d, d, d], species=[0, 0, 0])

    def loss(mu, ks):
        p = sc.params.replace(mu=mu * sc.params.mu, k_s=ks * sc.params.k_s)
        s, _ = sim.rollout(p, st, 5)
        return jnp.sum(s.position ** 2) + jnp.sum(s.velocity)

    g = jax.grad(loss, argnums=(0, 1))(1.0, 1.0)
    assert all(np.isfinite(float(x)) for x in g)


@pytest.mark.skipif(not jg.native.available(), reason="the native builder is not built on this machine")
@pytest.mark.parametrize("ends", ["caps", "periodic"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_native_windows_read_from_the_z_bins_lose_no_pair_and_add_none(seed, ends):
    """The native sweep reads each direct window's bounds from its counting sort's z bins (a bin wider than
    the exact window at each end, the extra candidates masked by z; periodic images still walk): a random,
    overlapping bed of both species in a long drum (many bins per window), with particles on both end planes
    and big pairs at |dz| just under and just over their reach, must give exactly the brute-force pairs."""
    sc = scenes.drum(D=10, L=40, ends=ends, dtype="float64")
    rng = np.random.default_rng(seed)
    n = 700
    R = sc.cylinder.R - 1.0
    rad = R * np.sqrt(rng.uniform(0, 1, n))
    th = rng.uniform(0, 2 * np.pi, n)
    pos = np.stack([rad * np.cos(th), rad * np.sin(th), rng.uniform(0, 40, n)], 1)
    pos[:20, 2] = 0.0                                   # on the caps' planes
    pos[20:40, 2] = 40.0 - (1e-9 if ends == "periodic" else 0.0)
    big = rng.uniform(0, 1, n) < 0.3
    reach = sc.d_max + sc.skin
    for k, dz in enumerate((reach - 1e-9, reach + 1e-9, reach - 1e-3, 0.5 * reach)):
        p = 40 + 2 * k
        pos[p + 1] = pos[p] + np.array([0.0, 0.0, dz])
        big[p] = big[p + 1] = True
    d = np.where(big, sc.d_max, 1.0)                    # the drum: big 1.8, small 1
    sim = jg.Simulation(sc, neighbours="native")
    st = sim.init_state(pos, diameter=d, species=big.astype(int))
    assert _pairs(st) == _brute(st, sc)
