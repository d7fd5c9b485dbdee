"""Runs on disk: config validation, the CLI, kill-and-resume bit-for-bit, plots and export."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxgran import config as C
from jaxgran import io
from jaxgran.cli import main
from jaxgran.scene import ConfigError

TINY = """
[scene]
D = 8.0
L = 8.0
ends = "periodic"
[initial]
N = 150
seed = 3
[run]
revolutions = {rev}
measure_every = 0.02
checkpoint_every = 0.02
snapshot_every = 0.04
settle_stages = 2
name = "tiny"
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, words", [
    ("[scene]\nDD = 3\n", ["unknown key 'scene.DD'"]),
    ("[bogus]\nx = 1\n", ["unknown key 'bogus'"]),
    ("[scene]\ndt = -0.001\n", ["scene.dt", "-0.001", "0 < dt"]),
    ("[initial]\nfill = 1.5\n", ["initial.fill", "1.5", "0 < fill <= 1"]),
    ("[scene]\nD = 40.0\nomega = 0.8\n", ["Froude", "<= 1.0"]),
    ("[params]\nmu = 0.0\n", ["params.mu", "friction"]),
    ("[scene]\nfriction = \"auto\"\n", ["scene.friction", "'viscous_coulomb' or 'none'"]),
    ("[scene]\ndtype = \"float16\"\n", ["scene.dtype", "float16"]),
    ("[scene]\nD = \"wide\"\n", ["scene.D", "expected a number"]),
])
def test_bad_configs_are_named(tmp_path, text, words):
    with pytest.raises(ConfigError) as e:
        C.load(write(tmp_path, text))
    for w in words:
        assert w in str(e.value)


def test_cli_rejects_bad_config_before_any_work(tmp_path, capsys):
    out = tmp_path / "o"
    t0 = time.perf_counter()
    rc = main(["run", str(write(tmp_path, "[initial]\nfill = 1.5\n")), "--out", str(out)])
    assert rc == 2 and not out.exists()
    assert "initial.fill" in capsys.readouterr().err
    # N that does not fit the drum
    rc = main(["run", str(write(tmp_path, "[scene]\nD = 6.0\nL = 6.0\n[initial]\nN = 5000\n")), "--out", str(out)])
    assert rc == 2 and not out.exists()
    assert "does not fit" in capsys.readouterr().err
    assert time.perf_counter() - t0 < 20


def test_set_overrides_and_pairs():
    cfg = C.load(None, ["params.gamma_s.bb=2", "params.mu=0.3", "scene.dtype=float64"])
    assert cfg["params"]["gamma_s"] == {"ss": 2.0, "sb": 2.0, "bb": 2.0}
    assert cfg["params"]["mu"] == {"ss": 0.3, "sb": 0.3, "bb": 0.3}
    sc = C.scene_from(cfg)
    assert sc.dtype == "float64" and np.allclose(np.asarray(sc.params.mu), 0.3)
    # round trip through the TOML writer
    import tomllib
    assert C.merge(C.DEFAULTS, tomllib.loads(C.dumps(cfg))) == cfg


def test_existing_output_is_not_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc = main(["run", str(write(tmp_path, TINY.format(rev=0.02))), "--out", str(out)])
    assert rc == 2 and "--force" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"


def _cli(*args):
    return [sys.executable, "-m", "jaxgran.cli", *args]


def _n_series(path):
    try:
        return len(io.read_run(path, checkpoint=False, snapshots=False)["series"]["step"])
    except (OSError, KeyError, ConfigError):
        return 0


def test_kill_and_resume_is_bit_identical(tmp_path):
    cfg = write(tmp_path, TINY.format(rev=0.16))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    ref = tmp_path / "ref"
    subprocess.run(_cli("run", str(cfg), "--out", str(ref), "--quiet", "--no-plots"), check=True, env=env,
                   timeout=600)
    cut = tmp_path / "cut"
    p = subprocess.Popen(_cli("run", str(cfg), "--out", str(cut), "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while _n_series(cut / "run.h5") < 3 and p.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    n_at_kill = _n_series(cut / "run.h5")
    total = _n_series(ref / "run.h5")
    assert 1 <= n_at_kill < total, (n_at_kill, total)
    subprocess.run(_cli("resume", str(cut), "--quiet", "--no-plots"), check=True, env=env, timeout=600)
    a, b = io.read_run(ref), io.read_run(cut)
    for k, v in a["series"].items():
        if k != "wall_s":
            np.testing.assert_array_equal(v, b["series"][k], err_msg=k)
    for k, v in a["spacetime"].items():
        np.testing.assert_array_equal(v, b["spacetime"][k], err_msg=k)
    fa, fb = io.flat_state(a["checkpoint"]), io.flat_state(b["checkpoint"])
    assert fa.keys() == fb.keys()
    for k in fa:
        np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)
    assert a["attrs"]["complete"] and b["attrs"]["complete"]


def test_plots_and_export(tmp_path):
    out = tmp_path / "o"
    assert main(["run", str(write(tmp_path, TINY.format(rev=0.08))), "--out", str(out), "--quiet"]) == 0
    for name in ("spacetime_axial", "spacetime_radial", "segregation", "drum", "surface_profile", "tracking",
                 "energy"):
        f = out / f"{name}.png"
        assert f.exists() and f.stat().st_size > 5000, name
    assert main(["export", str(out)]) == 0
    lines = (out / "snapshots.xyz").read_text().splitlines()
    assert lines[0].strip() == "150"
    assert "Properties=type:S:1:pos:R:3:radius:R:1:velo:R:3:masses:R:1:momenta:R:3" in lines[1]
    frames = sum(1 for ln in lines if ln.strip() == "150")
    run = io.read_run(out, checkpoint=False)
    assert frames == len(run["snapshots"]["step"])
    # read back with ASE: types, velocities and periodicity as intended (not sulfur and boron)
    import ase.io
    atoms = ase.io.read(out / "snapshots.xyz", index=-1)
    sp = run["particles"]["species"]
    assert list(atoms.arrays["type"]) == ["big" if s == 1 else "small" for s in sp]
    assert set(atoms.get_chemical_symbols()) == {"X"}
    np.testing.assert_allclose(atoms.get_velocities(), run["snapshots"]["velocity"][-1], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(atoms.positions, run["snapshots"]["position"][-1], rtol=1e-6, atol=1e-5)
    assert list(atoms.pbc) == [False, False, True]                   # the TINY drum is axially periodic
    # masses, angular velocities and the time's unit travel with the frames
    np.testing.assert_allclose(atoms.get_masses(), run["particles"]["mass"], rtol=1e-6)
    np.testing.assert_allclose(atoms.arrays["omega"], run["snapshots"]["omega"][-1], rtol=1e-5, atol=1e-6)
    assert atoms.info["Time_unit"] == "revolutions" and atoms.info["Step"] == run["snapshots"]["step"][-1]
    # layout documented in io.py
    with h5py.File(out / "run.h5") as f:
        for k in ("checkpoint/position", "checkpoint/pairs/u", "checkpoint/wall_u"):
            assert k in f, k
        segments = int(f.attrs["record_files"])
        assert int(f.attrs["record_rows"]) == len(run["series"]["step"])
        assert "config" in f.attrs and int(f.attrs["snapshot_files"]) == frames
        assert f.attrs["kernel"] in ("native", "jnp") and f.attrs["builder"] in ("native", "sweep", "jaxmd")
        if f.attrs["kernel"] == "native":
            assert str(f.attrs["native_library"]).startswith("jaxgran_pairs_")
    with h5py.File(io.records_path(out, segments - 1)) as f:     # series rows: segments, written once
        for k in ("series/revolutions", "series/S_a", "series/S_r", "series/bands", "spacetime/axial",
                  "spacetime/radial"):
            assert k in f, k
    with h5py.File(io.snapshot_path(out, frames - 1)) as f:       # snapshots: one file each, beside run.h5
        assert f["snapshots/position"].shape == (150, 3) and "snapshots/velocity" in f


def test_the_configuration_reference_is_generated_from_the_schema():
    page = Path(__file__).resolve().parent.parent / "docs" / "config.md"
    assert page.read_text().strip() == C.markdown().strip(), "run: python -m jaxgran.config > docs/config.md"


def test_every_experiment_config_loads_and_fits():
    from jaxgran import initial
    root = Path(__file__).resolve().parent.parent / "experiments"
    files = sorted(root.glob("*.toml"))
    extra = {"E_halfL.toml", "calibration_drum.toml"}   # E at full D with L/2; the calibration drum
    assert len(files) == 66 + len(extra) and extra <= {f.name for f in files}   # 22 runs of Table I, their twins
    assert len(list(root.glob("*_small_froude.toml"))) == 22                   # and their Froude-matched twins
    for f in files:
        cfg = C.load(f)
        sc = C.scene_from(cfg)
        n = C.n_particles(cfg)
        sites = initial.lattice_sites(sc, sc.species[0].d + 0.02)
        assert n <= len(sites), f.name


EDITS = [
    (("scene", "omega", 0.3), "steps per revolution"),
    (("initial", "N", 120), "N = 120 in the config, 150 particles"),
    (("scene", "dtype", "float64"), "dtype = 'float64' in the config, float32"),
    (("scene", "D", 10.0), "D = 10.0 in the config"),
    (("scene", "L", 10.0), "L = 10.0 in the config"),
]


def test_a_stored_config_that_no_longer_describes_its_checkpoint_is_not_resumed(tmp_path, capsys):
    """Edited under a finished run, its digest recomputed (a tool or a hand that knows the
    format), a stored config that no longer matches the checkpoint is refused in one line, and
    the file is left as it was (one run, each edit on a copy of it)."""
    import shutil
    import tomllib
    run = tmp_path / "r"
    assert main(["run", str(write(tmp_path, TINY.format(rev=0.04))), "--out", str(run), "--quiet"]) == 0
    for k, ((sec, key, val), words) in enumerate(EDITS):
        out = tmp_path / f"edit{k}"
        shutil.copytree(run, out)
        with h5py.File(out / "run.h5", "r+") as f:
            cfg = tomllib.loads(f.attrs["config"])
            cfg[sec][key] = val
            f.attrs["config"] = C.dumps(cfg)
            f.attrs["digest"] = io.digest(f)
        io.seal(out / "run.h5")
        before = (out / "run.h5").read_bytes()
        capsys.readouterr()
        assert main(["resume", str(out), "--revolutions", "0.08"]) == 2, key
        err = capsys.readouterr().err
        assert "does not describe its checkpoint" in err and words in err and err.count("\n") == 1, (key, err)
        assert (out / "run.h5").read_bytes() == before


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """Two tiny finished runs of one drum, seeds 3 and 4 (made once for the module)."""
    root = tmp_path_factory.mktemp("two_seeds")
    for seed in (3, 4):
        text = TINY.format(rev=0.06).replace("seed = 3", f"seed = {seed}")
        assert main(["run", str(write(root, text, f"c{seed}.toml")), "--out", str(root / f"s{seed}"),
                     "--quiet"]) == 0
    return root / "s3", root / "s4"


@pytest.mark.parametrize("swap", ["run.h5", "records/000001.h5", "snapshots/000001.h5"])
def test_files_of_two_runs_are_never_combined(tmp_path, capsys, swap, two_seeds):
    """A run.h5, records segment or snapshot copied from a run of another seed into a run's
    folder: plot, export and resume used to exit 0 and mix one run's particles and checkpoint with
    the other's series.  Every file carries the run's identity; the mixed folder is refused in one
    line by every command, and nothing is changed."""
    import shutil
    a, b = tmp_path / "a", two_seeds[1]
    shutil.copytree(two_seeds[0], a)
    assert io.read_run(a)["attrs"][io.RUN_ID] != io.read_run(b)["attrs"][io.RUN_ID]
    shutil.copy(b / swap, a / swap)
    capsys.readouterr()
    for cmd in (["plot", str(a)], ["export", str(a), "-o", str(tmp_path / "x.xyz")],
                ["resume", str(a), "--revolutions", "0.1"]):
        assert main(cmd) == 2, cmd
        err = capsys.readouterr().err
        assert "belongs to another run" in err and err.count("\n") == 1, (cmd, err)
    assert not (tmp_path / "x.xyz").exists()


@pytest.mark.parametrize("args, words", [
    (["--revolutions", "1e308"], "'run.revolutions' = 1e+308 is not allowed: expected <="),
    (["--set", "run.snapshot_every=1e308"], "'run.snapshot_every' = 1e+308 is not allowed"),
])
def test_counts_beyond_the_step_counter_are_refused_before_any_work(tmp_path, capsys, args, words):
    out = tmp_path / "r"
    assert main(["run", str(write(tmp_path, TINY.format(rev=0.02))), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert words in err and "step counter" in err and err.count("\n") == 1 and not out.exists()


def test_output_folders_that_are_links_the_working_folder_or_read_only_are_one_line(tmp_path, capsys, monkeypatch):
    cfg = str(write(tmp_path, TINY.format(rev=0.02)))
    real = tmp_path / "real"
    assert main(["run", cfg, "--out", str(real), "--quiet"]) == 0
    link = tmp_path / "link"
    link.symlink_to(real)
    monkeypatch.chdir(tmp_path / "real")
    capsys.readouterr()
    for out, words in ((str(link), "is a symbolic link"), (".", "the current folder or one above it"),
                       ("..", "the current folder or one above it")):
        assert main(["run", cfg, "--out", out, "--force", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1
    assert (real / "run.h5").exists() and link.is_symlink()
    if os.geteuid() != 0:                       # root writes anywhere: the read-only case needs a user
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        assert main(["run", cfg, "--out", str(ro / "r"), "--quiet"]) == 2
        assert "read-only" in capsys.readouterr().err


def test_a_link_to_a_run_folder_shares_its_lock(tmp_path):
    from jaxgran import runner
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    fd = io.lock_run(real)
    assert io.lock_run(link) == fd          # one lock file for the folder and every link to it


def test_sweep_force_replaces_a_run_folder_whole(tmp_path, capsys):
    """`sweep --force` onto a finished run's folder used to replace config.toml and keep the old
    run.h5 (and its records and snapshots) beside the ensemble: a folder of two runs mixed."""
    cfg = str(write(tmp_path, TINY.format(rev=0.02)))
    out = tmp_path / "r"
    assert main(["run", cfg, "--out", str(out), "--quiet"]) == 0
    assert (out / "run.h5").exists()
    assert main(["sweep", cfg, "--seeds", "2", "--out", str(out), "--force", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    assert "run.h5" not in names and "records" not in names and "snapshots" not in names
    assert "ensemble.h5" in names and "config.toml" in names
    assert not list(tmp_path.glob(".r.sweep-*"))


def test_log_file_gets_plain_lines(tmp_path, capsys, monkeypatch):
    """--log FILE: the messages also go to FILE, as plain lines: progress is a line (no carriage
    returns), as whenever the output is not a terminal."""
    from jaxgran import runner
    monkeypatch.setattr(runner, "PLAIN_EVERY_S", 0.0)
    log = tmp_path / "run.log"
    out = tmp_path / "r"
    assert main(["run", str(write(tmp_path, TINY.format(rev=0.04))), "--out", str(out), "--no-plots",
                 "--log", str(log)]) == 0
    text = log.read_text()
    assert "\r" not in text and "jaxgran: 0.04 of 0.04 revolutions (100 %)" in text
    assert "settled in" in text and "particle-steps/s" in text
    assert main(["run", str(write(tmp_path, TINY.format(rev=0.04))), "--out", str(out), "--log",
                 str(tmp_path / "nowhere" / "x.log")]) == 2


def test_empty_space_time_bins_are_not_drawn_as_mixed():
    """spacetime_radial.png drew the depths the bed never reaches white, the colour of a 50 % mix."""
    from jaxgran.plots import CMAP
    nan, mixed = CMAP(np.ma.masked_invalid([np.nan, 0.5]))
    assert not np.allclose(nan, mixed) and np.allclose(nan[:3], nan[0])      # grey, not white
