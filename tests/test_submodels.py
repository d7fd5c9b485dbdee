"""The sub-model registry: one row per registered sub-model against its equation written
out by hand, the generated C++ header is current, and every native code has a kernel."""
from pathlib import Path

import numpy as np
import pytest
import jax.numpy as jnp

from jaxgran import submodels as SM
from jaxgran.contact import Coeffs, ContactLaw

K_N, G_N, G_S, MU, K_S = 1000.0, 5.0, 10.0, 0.5, 500.0
VALUES = dict(k_n=K_N, gamma_n=G_N, gamma_s=G_S, mu=MU, k_s=K_S)
C = Coeffs(**{k: jnp.asarray([VALUES.get(k, 0.0)]) for k in SM.COEFFS})     # by name, every table
N = jnp.asarray([[1.0, 0.0, 0.0]])
DT, U_RESET = 0.005, 0.1


def _normal(name, damping=False, ov=0.01, dist=1.0, reach=1.01, v_n=0.0, damping_model="viscous"):
    law = ContactLaw(normal=name, damping=damping_model if damping else "none")
    return float(law.normal_force(C, jnp.asarray([ov]), jnp.asarray([dist]), jnp.asarray([reach]),
                                  jnp.asarray([v_n]), 1.0, jnp.asarray([0.25]))[0])


def _tangential(friction, history, v_s, u=(0.0, 0.0, 0.0), fn=10.0):
    law = ContactLaw(friction="viscous_coulomb" if friction else "none", history=history)
    f, u_new = law.tangential_force(C, jnp.asarray([v_s]), jnp.asarray([fn]), jnp.asarray([u]),
                                    jnp.asarray([True]), DT, U_RESET, N)
    return np.asarray(f[0]), (None if u_new is None else np.asarray(u_new[0]))


def _lj_expected(dist=1.0, reach=1.01):
    sigma = reach / 2 ** (1 / 6)
    s = dist / sigma
    return 48.0 / sigma * s ** -7 * (s ** -6 - 0.5)


# (slot, name) -> a check of the sub-model against its equation, by hand
def _row_linear():
    assert _normal("linear") == pytest.approx(K_N * 0.01, rel=1e-12)                     # Eq. 1


def _row_hertz():
    assert _normal("hertz") == pytest.approx(K_N * 0.01 ** 1.5, rel=1e-12)


def _row_lj():
    assert _normal("lj") == pytest.approx(_lj_expected(), rel=1e-12)


def _row_dmt():
    # Hertz minus the pull-off 4 pi w R_eff (R_eff = 0.25 in _normal), w from the cohesion table
    c = Coeffs(**{**{f: C.__dict__[f] for f in SM.COEFFS}, "cohesion": jnp.asarray([0.3])})
    law = ContactLaw(normal="dmt", damping="none")
    f = float(law.normal_force(c, jnp.asarray([0.01]), jnp.asarray([1.0]), jnp.asarray([1.01]), jnp.asarray([0.0]),
                               1.0, jnp.asarray([0.25]))[0])
    assert f == pytest.approx(K_N * 0.01 ** 1.5 - 4 * np.pi * 0.3 * 0.25, rel=1e-12)


def _row_viscous():
    assert _normal("linear", True, v_n=-0.3) - _normal("linear") == pytest.approx(G_N * 0.3, rel=1e-12)   # Eq. 2


def _row_tsuji():
    # the force, by hand, and the reason for the model: with Hertz, a restitution independent
    # of the impact speed (and a contact time ~ v^-1/5)
    d = _normal("hertz", True, v_n=-0.3, damping_model="tsuji") - _normal("hertz")
    assert d == pytest.approx(G_N * 0.01 ** 0.25 * 0.3, rel=1e-12)
    from jaxgran import ContactModel
    from jaxgran.harness.accuracy import collide_pair
    law = ContactModel(normal="hertz", damping="tsuji", friction="none", history="none")
    (e1, t1, _), (e2, t2, _) = (collide_pair(1.1225, 1.1225, 0.0002, v0=v, contact=law) for v in (0.25, 4.0))
    assert e1 < 0.9 and abs(e1 - e2) < 1e-4
    assert t1 / t2 == pytest.approx(16 ** 0.2, rel=1e-3)


def _row_viscous_coulomb():
    slow, _ = _tangential(True, "none", (0.0, 0.01, 0.0))
    np.testing.assert_allclose(slow, [0.0, -G_S * 0.01, 0.0], rtol=1e-12)               # below the cap
    fast, _ = _tangential(True, "none", (0.0, 0.0, 3.0))
    np.testing.assert_allclose(fast, [0.0, 0.0, -MU * 10.0], rtol=1e-12)                # Eq. 3: capped


def _row_spring():
    f, u = _tangential(False, "spring", (0.0, 2.0, 0.0), u=(0.0, 0.01, 0.0), fn=100.0)
    np.testing.assert_allclose(u, [0.0, 0.01 + 2.0 * DT, 0.0], rtol=1e-12)              # Eq. 5
    np.testing.assert_allclose(f, -K_S * u, rtol=1e-12)                                 # below the cap
    f, _ = _tangential(False, "spring", (0.0, 2.0, 0.0), u=(0.0, 0.01, 0.0), fn=10.0)
    np.testing.assert_allclose(f, [0.0, -MU * 10.0, 0.0], rtol=1e-12)                   # capped at mu |f_n|
    _, u = _tangential(False, "spring", (0.0, 0.0, 30.0))
    np.testing.assert_array_equal(u, 0.0)                                               # |u| > u_reset


def _row_spring_projected():
    f, u = _tangential(False, "spring_projected", (0.0, 0.0, 0.0), u=(0.03, 0.04, 0.0), fn=100.0)
    np.testing.assert_allclose(u, [0.0, 0.05, 0.0], rtol=1e-12)                         # rotated, |u| kept
    np.testing.assert_allclose(f, -K_S * u, rtol=1e-12)


def _row_lammps():
    v = np.array([0.0, 0.1, 0.0])
    f, u = _tangential(True, "lammps", tuple(v), u=(0.0, 0.001, 0.0), fn=10.0)
    u_want = np.array([0.0, 0.001 + 0.1 * DT, 0.0])
    np.testing.assert_allclose(u, u_want, rtol=1e-12)
    np.testing.assert_allclose(f, -K_S * u_want - G_S * v, rtol=1e-12)                  # one force, uncapped


def _row_sds():
    k, g, mu_r, fn = 300.0, 0.5, 0.05, 10.0
    c = Coeffs(**{**{f: C.__dict__[f] for f in SM.COEFFS}, "k_r": jnp.asarray([k]), "gamma_r": jnp.asarray([g]),
                  "mu_r": jnp.asarray([mu_r])})
    law = ContactLaw(friction="viscous_coulomb", history="spring", rolling="sds")

    def roll(v, u):
        f, un = law.rolling_force(c, jnp.asarray([v]), jnp.asarray([fn]), jnp.asarray([u]), jnp.asarray([True]), DT, N)
        return np.asarray(f[0]), np.asarray(un[0])
    v = np.array([0.0, 0.2, 0.0])
    f, u = roll(v, (0.0, 0.0, 0.001))                       # below the slider's limit: spring + dashpot
    np.testing.assert_allclose(u, [0.0, 0.2 * DT, 0.001], rtol=1e-12)
    np.testing.assert_allclose(f, -k * u - g * v, rtol=1e-12)
    f, u = roll(v, (0.0, 0.01, 0.0))                        # beyond it: f on the limit, xi rescaled to it
    assert abs(np.linalg.norm(f) - mu_r * fn) < 1e-12
    np.testing.assert_allclose(u, -(f + g * v) / k, rtol=1e-12)
    f, u = roll(v, (0.01, 0.0, 0.0))                        # xi along n is rotated into the plane first
    assert abs(u[0]) < 1e-15


ROWS = {("normal", "linear"): _row_linear, ("normal", "hertz"): _row_hertz, ("normal", "lj"): _row_lj,
        ("normal", "dmt"): _row_dmt,
        ("damping", "viscous"): _row_viscous, ("damping", "tsuji"): _row_tsuji,
        ("friction", "viscous_coulomb"): _row_viscous_coulomb,
        ("history", "spring"): _row_spring, ("history", "spring_projected"): _row_spring_projected,
        ("history", "lammps"): _row_lammps, ("rolling", "sds"): _row_sds}


def test_every_registered_sub_model_has_a_row():
    registered = {(slot, n) for slot, models in SM.REGISTRY.items() for n in models if n != "none"}
    assert registered == set(ROWS), "add a row to ROWS for each new sub-model"
    for slot, models in SM.REGISTRY.items():
        for n, m in models.items():
            assert m.slot == slot and m.name == n and (m.fn is None) == (n == "none")


@pytest.mark.parametrize("key", sorted(ROWS))
def test_sub_model_against_its_equation(key):
    ROWS[key]()


def test_generated_header_is_current():
    path = Path(SM.__file__).with_name("native") / "registry.h"
    assert path.read_text() == SM.header(), "run: python -m jaxgran.submodels > jaxgran/native/registry.h"


def test_native_codes_and_flags_come_from_the_registry():
    from jaxgran import native
    assert native.NORMAL_CODES == {"linear": 0, "hertz": 1, "lj": 2, "dmt": 3}
    assert set(native.HISTORY_CODES) == {n for n, m in SM.HISTORY.items() if m.native is not None}
    bits = [native.FLAG_DAMPING, native.FLAG_FRICTION, native.FLAG_SPIN, native.FLAG_PERIODIC, native.FLAG_ROUGH,
            native.FLAG_CAPS]
    assert bits == [1 << i for i in range(6)]
    header = SM.header()
    for slot, macro in (("normal", "JAXGRAN_NORMAL_CODES"), ("history", "JAXGRAN_HISTORY_CODES"),
                        ("rolling", "JAXGRAN_ROLLING_CODES")):
        line = next(x for x in header.splitlines() if x.startswith(f"#define {macro}"))
        assert line.count("X(") == sum(m.native is not None for m in SM.REGISTRY[slot].values())


def test_no_code_compares_normal_law_names_by_hand():
    """Every structural question about a normal law (its stiffness for the time-step check, what
    it needs > 0, whether the SIMD lanes implement it, its native code) is its registry entry's;
    outside the registry (and law.h's one branch per law) no Python compares a normal law's name
    and no C++ names a law's code."""
    import re
    root = Path(SM.__file__).parent
    names = [n for n in SM.NORMAL]
    bad = []
    for p in root.rglob("*.py"):
        if p.name == "submodels.py":
            continue
        text = p.read_text()
        for n in names:
            for m in re.finditer(rf"""(==|!=|\bin\s*\(?)\s*["']{n}["']|["']{n}["']\s*(==|!=)""", text):
                bad.append(f"{p.name}: {m.group(0)}")
    codes = ["NORMAL_" + n.upper() for n in names]
    for p in list(root.rglob("*.cc")) + list(root.rglob("*.h")):
        if p.name == "registry.h":
            continue
        text = p.read_text()
        if p.name == "law.h":      # normal_force: each law's own branch
            text = re.sub(r"inline T normal_force\(.*?\n}\n", "", text, flags=re.S)
        for c in codes:
            bad += [f"{p.name}: {c}" for _ in re.finditer(rf"\b{c}\b", text)]
    assert not bad, bad


def test_gravity_is_a_named_switch_not_a_value():
    """(0, -1e-12, 0) and (0, 0, -5) are one Model (gravity on); off is said, and a vector that
    off would ignore is refused."""
    import pytest
    import jaxgran as jg
    from jaxgran import scenes
    tiny = jg.make_scene(params=jg.default_params(gravity=(0.0, -1e-12, 0.0)), domain_lo=(-5,) * 3, domain_hi=(5,) * 3)
    big = jg.make_scene(params=jg.default_params(gravity=(0.0, 0.0, -5.0)), domain_lo=(-5,) * 3, domain_hi=(5,) * 3)
    assert tiny.model == big.model and "gravity" in tiny.effects
    off = jg.make_scene(params=jg.default_params(gravity=(0.0, 0.0, 0.0)), domain_lo=(-5,) * 3, domain_hi=(5,) * 3,
                        gravity=False)
    assert "gravity" not in off.effects and off.model != big.model
    with pytest.raises(jg.ConfigError, match=r"params.gravity = \[0.0, -5.0, 0.0\] is not allowed: expected \(0, 0, 0\) "
                                             r"with gravity=False"):
        jg.make_scene(domain_lo=(-5,) * 3, domain_hi=(5,) * 3, gravity=False)
    with pytest.raises(jg.ConfigError, match="gravity = 'no'"):
        jg.make_scene(domain_lo=(-5,) * 3, domain_hi=(5,) * 3, gravity="no")
    assert "gravity" not in scenes.box_scene().effects
    assert "gravity" in scenes.box_scene(gravity=(0.0, -5.0, 0.0)).effects


def test_a_sub_model_registered_in_a_test_module_runs_and_is_the_one_used(monkeypatch):
    """Was: make_scene refused it (an import-time snapshot of the names), effects and model raised
    KeyError, and a second friction model would have run viscous Coulomb silently."""
    import jax.numpy as jnp
    import numpy as np
    import pytest
    import jaxgran as jg
    from jaxgran import contact, scenes, submodels

    def coulomb_only(c, v_s, limit):
        """Pure Coulomb sliding friction: -mu |f_n| v_s/|v_s|."""
        return -limit[..., None] * v_s / jnp.maximum(submodels.safe_norm(v_s), 1e-12)[..., None]

    mine = submodels.SubModel("friction", "coulomb_only", "f = -mu |f_n| v_s/|v_s|", ("mu",), spin=True,
                              fn=coulomb_only, effect="friction_coulomb")
    monkeypatch.setitem(submodels.FRICTION, "coulomb_only", mine)
    with pytest.raises(ValueError, match="already registered"):
        submodels.register(mine)
    # a normal law must answer the scene's structural questions: without a stiffness it is refused
    with pytest.raises(ValueError, match="stiffness"):
        submodels.register(submodels.SubModel("normal", "quadratic", "f = k_n delta^2", ("k_n",),
                                              fn=lambda c, ov, *a: c.k_n * ov * ov, effect="normal_quadratic"))
    assert "quadratic" not in submodels.NORMAL
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", dtype="float64",
                     contact=jg.ContactModel(friction="coulomb_only", history="none"))
    assert "friction_coulomb" in sc.effects and "friction" not in sc.effects
    assert sc.model.contact.friction == "coulomb_only"
    law = contact.law_for(sc)
    assert law.friction == "coulomb_only"
    c = contact.Coeffs(k_n=jnp.ones(2), gamma_n=jnp.ones(2), gamma_s=jnp.full(2, 10.0), mu=jnp.full(2, 0.5),
                       k_s=jnp.zeros(2))
    v_s = jnp.array([[1e-3, 0.0, 0.0], [0.0, 2.0, 0.0]])
    f, _ = law.tangential_force(c, v_s, jnp.array([2.0, 2.0]), None, jnp.array([True, True]), 0.005, 0.1, None)
    # pure Coulomb: |f| = mu |f_n| = 1 at any sliding speed (viscous Coulomb: 0.01 at the slow one)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(f), axis=1), [1.0, 1.0], rtol=1e-9)
    sim = jg.Simulation(sc, chunk=20)
    assert sim.kernel == "jnp"            # the native kernels do not implement it: not used
    ini = jg.initial.drum_initial(sc, 60, seed=0)
    st = sim.run(sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species), 40)
    assert np.all(np.isfinite(np.asarray(st.position)))
