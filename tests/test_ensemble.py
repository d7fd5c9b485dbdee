"""Ensembles: vmapped members equal separate runs; sharding over 2 host devices changes nothing."""
import numpy as np
import pytest

from jaxgran import config as C
from jaxgran import ensemble as E
from jaxgran.scene import ConfigError

SETS = ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=100", "run.revolutions=0.06",
        "run.measure_every=0.02", "run.settle_stages=1", "scene.dtype='float64'"]


def test_grid_and_seeds_make_members_and_groups():
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=2, grid={"params.gamma_s.bb": [2.0, 10.0]})
    assert len(mem) == 4
    assert [m[1]["initial.seed"] for m in mem] == [0, 1, 0, 1]
    assert mem[2][0]["params"]["gamma_s"]["bb"] == 10.0
    assert len(E.groups(mem)) == 1
    mem2 = E.members(cfg, seeds=1, grid={"scene.L": [8.0, 10.0]})
    assert len(E.groups(mem2)) == 2
    with pytest.raises(ConfigError, match="params.gamma_s.bb"):
        E.members(cfg, seeds=1, grid={"params.gamma_s.bb": [-1.0]})
    with pytest.raises(ConfigError, match="expected KEY"):
        E.parse_grid(["gamma_s"])


@pytest.mark.slow
def test_sharded_ensemble_equals_unsharded_and_separate_members():
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=2, grid={"params.mu.bb": [0.3, 0.5]})   # 4 members, padded to none
    quiet = dict(log=lambda *a: None)
    a = E.Ensemble(cfg, mem, sharded=True, **quiet).run(progress=False)
    b = E.Ensemble(cfg, mem, sharded=False, **quiet).run(progress=False)
    assert len(a.state.position.sharding.device_set) == 2
    np.testing.assert_allclose(np.asarray(a.state.position), np.asarray(b.state.position), rtol=0, atol=1e-12)
    for k in ("S_a", "S_r"):
        np.testing.assert_allclose(np.stack(a.series[k]), np.stack(b.series[k]), rtol=0, atol=1e-12)



def test_member_in_a_batch_follows_its_solo_run():
    """A batch of copies of one member (sharded over two host devices) equals its solo run."""
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=2)
    quiet = dict(log=lambda *a: None)
    solo = E.Ensemble(cfg, [mem[1]], sharded=False, **quiet).run(progress=False)
    twin = E.Ensemble(cfg, [mem[1], mem[1]], sharded=True, **quiet).run(progress=False)
    for k in (0, 1):
        np.testing.assert_allclose(np.asarray(twin.state.position)[k], np.asarray(solo.state.position)[0],
                                   rtol=0, atol=1e-12)


def test_every_member_of_a_batch_is_its_solo_run_bit_for_bit():
    """Different seeds rebuild at different steps; the batch takes its rebuild branch when any
    member needs to, but each member keeps the new pairs only where its own criterion fired, so every member is
    its solo run to the last bit (it was so only to rounding before)."""
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=2)
    quiet = dict(log=lambda *a: None)
    both = E.Ensemble(cfg, mem, sharded=False, **quiet).run(progress=False)
    reb = np.asarray(both.state.n_rebuilds)
    assert reb.min() >= 2                 # rebuilt more than once each
    for k in (0, 1):
        solo = E.Ensemble(cfg, [mem[k]], sharded=False, **quiet).run(progress=False)
        assert int(np.asarray(solo.state.n_rebuilds)[0]) == reb[k]
        for f in ("position", "velocity", "omega"):
            np.testing.assert_array_equal(np.asarray(getattr(both.state, f))[k], np.asarray(getattr(solo.state, f))[0])
        np.testing.assert_array_equal(np.asarray(both.state.pairs.u)[k], np.asarray(solo.state.pairs.u)[0])


def test_odd_member_count_is_padded_and_saved(tmp_path):
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=3)
    ens = E.Ensemble(cfg, mem, log=lambda *a: None).run(progress=False)
    assert ens.Bp == 4 and ens.B == 3
    p = ens.save(tmp_path / "ens.h5")
    from jaxgran import io
    run = io.read_run(p)
    assert run["series"]["S_a"].shape == (3, len(run["series"]["revolutions"]))
    assert run["spacetime"]["axial"].shape[:2] == (3, len(run["series"]["revolutions"]))
    # member labels live in their own group, not among the snapshots
    assert run["snapshots"] == {} and list(run["members"]["initial__seed"]) == [0, 1, 2]
    files = E.plot(p)
    assert all(f.exists() and f.stat().st_size > 5000 for f in files)


def test_sweep_command_writes_one_file_with_a_member_axis(tmp_path):
    from jaxgran.cli import main
    from jaxgran import io
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scene]\nD = 8.0\nL = 8.0\nends = "periodic"\n[initial]\nN = 100\n'
                   '[run]\nrevolutions = 0.04\nmeasure_every = 0.02\nsettle_stages = 1\nname = "sw"\n')
    out = tmp_path / "sw"
    assert main(["sweep", str(cfg), "--seeds", "2", "--grid", "params.gamma_s.bb=2,10", "--out", str(out),
                 "--quiet"]) == 0
    run = io.read_run(out / "ensemble.h5", checkpoint=False)
    assert run["series"]["S_r"].shape[0] == 4
    for name in ("ensemble_segregation", "ensemble_bands", "ensemble_spacetime_axial"):
        assert (out / f"{name}.png").exists()
    assert main(["sweep", str(cfg), "--seeds", "2", "--out", str(out)]) == 2      # no overwrite without --force


# two valid values of every configuration key, for the grid walk below (a new key must be added here)
GRID_VALUES = {
    "scene.D": (8.0, 9.0), "scene.L": (8.0, 9.0), "scene.ends": ("periodic", "caps"), "scene.b": (1.8, 1.5),
    "scene.omega": (0.2, 0.3), "scene.dt": (0.005, 0.004), "scene.dtype": ("float32", "float64"),
    "scene.skin": (0.3, 0.4), "scene.normal": ("linear", "hertz"), "scene.damping": ("viscous", "none"),
    "scene.friction": ("viscous_coulomb", "none"), "scene.history": ("spring", "lammps"),
    "scene.rolling": ("none", "sds"), "params.k_n": (1000.0, 1200.0), "params.gamma_n": (5.0, 4.0),
    "params.k_s": (500.0, 400.0), "params.u_reset": (0.1, 0.2), "params.gravity_y": (-5.0, -4.0),
    "params.gamma_s.bb": (10.0, 8.0), "params.mu.bb": (0.5, 0.4), "params.k_r.bb": (0.0, 1.0),
    "params.gamma_r.bb": (0.0, 1.0), "params.mu_r.bb": (0.0, 0.1), "params.cohesion.bb": (0.0, 0.1), "wall.coefficients": ("own", "big"),
    "wall.type": ("smooth", "spheres"), "wall.bumps": (1.1, 1.2), "wall.spring": ("pairs", "own"),
    "wall.own_k_s": (500.0, 400.0), "wall.k_n.s": (-1.0, 900.0), "wall.gamma_n.s": (-1.0, 4.0),
    "wall.gamma_s.s": (-1.0, 3.0), "wall.mu.s": (-1.0, 0.2), "wall.k_s.s": (-1.0, 300.0),
    "wall.k_r.s": (-1.0, 1.0), "wall.gamma_r.s": (-1.0, 1.0), "wall.mu_r.s": (-1.0, 0.1), "wall.cohesion.s": (-1.0, 0.1),
    "initial.fill": (0.3, 0.35), "initial.N": (0, 60), "initial.arrangement": ("mixed", "presegregated"),
    "initial.seed": (0, 1), "initial.big_fraction": (-1.0, 0.3), "run.revolutions": (0.01, 0.03),
    "run.measure_every": (0.005, 0.01), "run.snapshot_every": (0.01, 0.02), "run.checkpoint_every": (0.01, 0.02),
    "run.settle_stages": (2, 3), "run.kernel": ("auto", "jnp"), "run.neighbours": ("auto", "sweep"),
}


def test_every_grid_key_is_honoured_per_member_or_refused():
    """jaxgran sweep --grid KEY=A,B: for every configuration key, the two members either run in
    programs of their own (so each uses its own value) or share one program whose stacked
    parameters carry their different values; none is silently run with the other's value
    (members used to be grouped on the scene and initial state only: a grid over run.revolutions
    ran both members for the first one's revolutions).  run.name is refused."""
    from jaxgran import config as C
    from jaxgran import ensemble as E
    keys = {f"{sec}.{k}" for sec, fs in C.SCHEMA.items() for k in fs}
    walked = {k.rsplit(".", 1)[0] if k.count(".") == 2 else k for k in GRID_VALUES}
    assert keys - {"run.name"} == walked, "add the new configuration keys to GRID_VALUES"
    base = C.load(None, ["scene.D=8.0", "scene.L=8.0", "scene.ends=periodic", "initial.N=60",
                         "run.revolutions=0.01", "run.measure_every=0.005", "run.snapshot_every=0.01",
                         "run.checkpoint_every=0.01", "run.settle_stages=2"])
    for key, vals in GRID_VALUES.items():
        # keys that only act beside another choice get it
        extra = {"wall.own_k_s": ["wall.spring=own"], "wall.bumps": ["wall.type=spheres"]}.get(key, [])
        cfg = C.apply_sets(base, extra) if extra else base
        mem = E.members(cfg, seeds=1, grid={key: list(vals)})
        assert [lab[key] for _, lab in mem] == list(vals)
        gs = E.groups(mem)
        if len(gs) == 2:
            continue
        (c0, _), (c1, _) = gs[0]
        p0, p1 = C.scene_from(c0).params, C.scene_from(c1).params
        leaves = zip(__import__("jax").tree_util.tree_leaves(p0), __import__("jax").tree_util.tree_leaves(p1))
        assert key == "initial.seed" or any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in leaves), \
            f"--grid {key}: both members in one program with the same parameters: the value would be dropped"
    with pytest.raises(ConfigError, match="run.name is not allowed"):
        E.members(base, seeds=1, grid={"run.name": ["a", "b"]})
