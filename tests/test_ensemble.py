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
    """Members share the batch's rebuild times, which changes the pair order and so the
    rounding; a batch of copies has the solo run's rebuild times and must equal it."""
    cfg = C.load(None, SETS)
    mem = E.members(cfg, seeds=2)
    quiet = dict(log=lambda *a: None)
    solo = E.Ensemble(cfg, [mem[1]], sharded=False, **quiet).run(progress=False)
    twin = E.Ensemble(cfg, [mem[1], mem[1]], sharded=True, **quiet).run(progress=False)
    for k in (0, 1):
        np.testing.assert_allclose(np.asarray(twin.state.position)[k], np.asarray(solo.state.position)[0],
                                   rtol=0, atol=1e-12)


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
