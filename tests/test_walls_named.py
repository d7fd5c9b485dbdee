"""The wall's kind and its restoring spring are named choices (issue #19), and the sweep,
reproduce and chunking fixes of the reliability issue (#21)."""
import shutil

import numpy as np
import pytest
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import config as C
from jaxgran import ensemble as E
from jaxgran import initial, scenes
from jaxgran import reproduce as R
from jaxgran.driver import chunk_length
from jaxgran.scene import ConfigError

TWIN_E = """
[scene]
D = 8.0
L = 10.0
ends = "periodic"
[initial]
N = 120
[run]
revolutions = 0.02
measure_every = 0.01
checkpoint_every = 0.01
snapshot_every = 0.02
settle_stages = 1
name = "E_small"
"""
TINY = ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=100", "run.revolutions=0.06",
        "run.measure_every=0.02", "run.settle_stages=1", "scene.dtype='float64'"]


def test_wall_kind_is_a_name_and_bumps_only_a_diameter():
    sm = C.scene_from(C.load(None, ["wall.type='smooth'"]))
    sp = C.scene_from(C.load(None, ["wall.type='spheres'", "wall.bumps=1.5"]))
    assert sm.cylinder.wall == "smooth" and not sm.cylinder.lined and "bumps" not in sm.effects
    assert sp.cylinder.lined and sp.cylinder.bumps == 1.5 and "bumps" in sp.effects
    with pytest.raises(ConfigError, match=r"wall.bumps.*0.0.*sphere diameter"):
        C.load(None, ["wall.bumps=0"])                       # no value doubles as "smooth"
    with pytest.raises(ConfigError, match=r"wall.bumps.*no effect with wall.type = 'smooth'"):
        C.load(None, ["wall.type='smooth'", "wall.bumps=1.5"])
    with pytest.raises(ConfigError, match="wall.type"):
        C.load(None, ["wall.type='bumpy'"])
    with pytest.raises(ConfigError, match="cylinder.bumps"):
        jg.Cylinder(10.0, 10.0, bumps=0.0)


def test_wall_spring_is_named_and_refuses_what_it_cannot_do():
    own = C.scene_from(C.load(None, ["params.k_s=0", "wall.spring='own'", "wall.own_k_s=400"]))
    np.testing.assert_allclose(np.asarray(own.params.wall_table("k_s")), [400.0, 400.0])
    assert np.all(np.asarray(own.params.k_s) == 0.0)
    pairs = C.scene_from(C.load(None, ["params.k_s=0"]))
    np.testing.assert_allclose(np.asarray(pairs.params.wall_table("k_s")), [0.0, 0.0])
    with pytest.raises(ConfigError, match=r"wall.spring = \"own\" needs a restoring-spring sub-model"):
        C.load(None, ["params.k_s=0", "scene.history='none'", "wall.spring='own'"])
    with pytest.raises(ConfigError, match=r"wall.k_s.s and wall.spring"):
        C.load(None, ["wall.spring='own'", "wall.k_s.s=100"])
    with pytest.raises(ConfigError, match=r"wall.own_k_s.*no effect"):
        C.load(None, ["wall.own_k_s=100"])


def test_a_stored_configuration_of_an_earlier_version_keeps_its_wall():
    old = C.load(None)
    for bumps, kind in ((0.0, "smooth"), (1.122, "spheres")):
        text = C.dumps(old).replace('type = "%s"\n' % old["wall"]["type"], "").replace(
            'spring = "pairs"\n', "").replace(f"bumps = {old['wall']['bumps']!r}", f"bumps = {bumps!r}")
        assert "type =" not in text.split("[wall]")[1].split("[initial]")[0]
        cfg = C.from_stored(text)
        assert cfg["wall"]["type"] == kind and cfg["wall"]["spring"] == "pairs"
        if kind == "spheres":
            assert cfg["wall"]["bumps"] == 1.122
    assert C.from_stored(C.dumps(old)) == old


def _deepest_reach(sets, chunks=8):
    """Max over time and particles of rho + d/2 - R: > 0 where a particle touches the curved wall."""
    sc = C.scene_from(C.load(None, TINY + sets))
    sim = jg.Simulation(sc, chunk=250)
    ini = initial.drum_initial(sc, 100, seed=4)
    st = initial.settle(sim, ini, stages=1, steps_per_stage=200, final_steps=300)
    d = np.asarray(st.particles.diameter)
    worst = -np.inf
    for _ in range(chunks):
        st = sim.run(st, 250)
        x = np.asarray(st.position)
        worst = max(worst, float(np.max(np.hypot(x[:, 0], x[:, 1]) + d / 2 - sc.cylinder.R)))
    return worst


def test_behind_a_lining_of_spheres_no_particle_reaches_the_curved_wall():
    """docs/model.md, "Wall readings": behind touching fixed spheres no particle reaches the
    curved wall, and bump contacts carry no history, so the wall's restoring spring cannot act
    on the sphere-lined wall: its two spring readings are one reading.  On the smooth wall
    the particles touch it (so the check can fail)."""
    base = ["params.k_s=0", "scene.history='spring'", "wall.spring='own'"]
    assert _deepest_reach(base + ["wall.type='spheres'"]) < -0.05
    assert _deepest_reach(base + ["wall.type='smooth'"]) > 0.0


def test_sweep_grid_over_seeds_runs_those_seeds_and_duplicates_are_refused():
    cfg = C.load(None, TINY)
    mem = E.members(cfg, seeds=1, grid={"initial.seed": [5, 6]})
    assert [m[0]["initial"]["seed"] for m in mem] == [5, 6]
    assert [m[1]["initial.seed"] for m in mem] == [5, 6]
    with pytest.raises(ConfigError, match="both choose the seeds"):
        E.members(cfg, seeds=2, grid={"initial.seed": [5, 6]})
    with pytest.raises(ConfigError, match="given twice"):
        E.parse_grid(["params.mu.bb=0.3", "params.mu.bb=0.5"])
    with pytest.raises(ConfigError, match="repeated"):
        E.parse_grid(["params.mu.bb=0.3,0.3"])


def test_chunks_end_on_the_configured_step_without_a_sliver():
    assert chunk_length(314, 314 * 5) == 314
    assert chunk_length(314, 317) == 317          # 3 steps left join the last chunk
    assert chunk_length(314, 314 + 157) == 314    # half a chunk or more is a chunk of its own
    left, chunks = 6283, []
    while left:
        chunks.append(chunk_length(314, left))
        left -= chunks[-1]
    assert sum(chunks) == 6283 and min(chunks) >= 314


def test_sweep_runs_exactly_the_revolutions_asked_for():
    cfg = C.load(None, TINY + ["run.revolutions=0.05"])
    ens = E.Ensemble(cfg, E.members(cfg, seeds=1), log=lambda *a: None).run(progress=False)
    want = round(0.05 * 2 * np.pi / (0.2 * 0.005))
    assert int(np.max(np.asarray(ens.state.step))) == want
    assert ens.series["revolutions"][-1] == pytest.approx(want / ens.spr)
    assert np.all(np.diff(ens.series["revolutions"]) > 0.01)        # no sliver sample at the end


def test_reproduce_refuses_to_resume_a_job_under_other_values(tmp_path):
    d = tmp_path / "experiments"
    d.mkdir()
    shutil.copy(R.EXPERIMENTS / "table1.csv", d / "table1.csv")
    (d / "E_small.toml").write_text(TWIN_E)
    out = tmp_path / "jobs"
    quiet = dict(progress=False, log=lambda *a: None, experiments=d)
    R.run_job("E", 0, out, **quiet)
    with pytest.raises(ConfigError, match=r"params.gamma_s.bb = 10.0 there, 2.0 asked for"):
        R.run_job("E", 0, out, sets=["params.gamma_s.bb=2"], **quiet)
    assert R.run_job("E", 0, out, **quiet)["status"] == "done"     # the same values: skipped as before


def test_every_table1_config_states_its_wall_reading():
    """Each of the 44 configurations (paper size and twin) names the chosen wall reading;
    the rows without the restoring spring (M, N, O) keep the wall's own spring."""
    import csv
    import tomllib
    rows = {r["id"]: r for r in csv.DictReader(open(R.EXPERIMENTS / "table1.csv"))}
    seen = 0
    for rid, row in rows.items():
        for name in (f"{rid}.toml", f"{rid}_small.toml"):
            path = R.EXPERIMENTS / name
            raw = tomllib.loads(path.read_text())
            assert raw["wall"]["type"] == "smooth" and raw["wall"]["coefficients"] == "own", name
            cfg = C.load(path)
            no_spring = float(row["k_s"]) == 0
            assert cfg["wall"]["spring"] == ("own" if no_spring else "pairs"), name
            sc = C.scene_from(cfg)
            wall_ks = np.asarray(sc.params.wall_table("k_s"))
            np.testing.assert_allclose(wall_ks, 500.0)               # the wall always has its spring
            assert np.all(np.asarray(sc.params.k_s) == float(row["k_s"])), name
            assert sc.history == "spring" and not sc.cylinder.lined, name
            seen += 1
    assert seen == 44


@pytest.mark.slow
def test_a_small_mixed_drum_under_the_default_wall_forms_bands(tmp_path):
    """The paper's central phenomenon under the default model: the E twin from a mixed start
    forms axial bands (S_a well above its shuffled level for 5 revolutions) within 30
    revolutions (docs/model.md, 'Wall readings'; about 3 minutes on 2 cores)."""
    from jaxgran import outcomes as O
    cfg = C.load(R.EXPERIMENTS / "E_small.toml", ["run.revolutions=30", "run.snapshot_every=10",
                                                   "run.checkpoint_every=10"])
    run = jg.Run.create(cfg, tmp_path / "E", force=True, log=lambda *a: None)
    run.execute(progress=False)
    band = O.band_outcome({k: np.asarray(v) for k, v in run.series.items()})
    assert band["onset"] is not None and band["onset"] < 25, band
    assert band["bands_end"] >= 2
