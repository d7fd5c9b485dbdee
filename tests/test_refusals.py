"""Inputs refused in one line before any work (issue #21): each case failed on the earlier
code with a traceback, a silent default or a late allocation."""
import time

import h5py
import numpy as np
import pytest

from jaxgran import config as C
from jaxgran import io
from jaxgran.cli import main
from jaxgran.scene import ConfigError


def _err(capsys, argv):
    rc = main(argv)
    return rc, capsys.readouterr().err


def test_bench_refuses_an_unknown_case_and_zero_steps(capsys):
    rc, err = _err(capsys, ["bench", "--quick", "--case", "nosuch"])
    assert rc == 2 and "--case 'nosuch' is not allowed" in err and "full" in err
    rc, err = _err(capsys, ["bench", "--quick", "--steps", "0"])
    assert rc == 2 and "--steps 0 is not allowed" in err


def test_profile_refuses_zero_steps_and_a_missing_twin(capsys, tmp_path):
    rc, err = _err(capsys, ["profile", "--steps", "0"])
    assert rc == 2 and "--steps 0 is not allowed" in err
    rc, err = _err(capsys, ["profile", "--case", "twin", "--experiments", str(tmp_path)])
    assert rc == 2 and "no E_small.toml there" in err


def test_accuracy_refuses_an_unknown_part_before_writing(tmp_path, capsys):
    rc, err = _err(capsys, ["accuracy", "--parts", "nosuch", "--out", str(tmp_path / "acc")])
    assert rc == 2 and "--parts 'nosuch'" in err and "collisions" in err
    assert not (tmp_path / "acc").exists()


def test_a_binary_config_and_an_unreadable_one_are_refused(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_bytes(bytes(range(256)))
    rc, err = _err(capsys, ["run", str(p), "--out", str(tmp_path / "o")])
    assert rc == 2 and "not a text file" in err and "Traceback" not in err
    d = tmp_path / "dir.toml"
    d.mkdir()
    rc, err = _err(capsys, ["run", str(d), "--out", str(tmp_path / "o")])
    assert rc == 2 and "jaxgran: error:" in err


def test_geometry_that_cannot_hold_a_particle_or_n_particles_is_refused_at_once():
    with pytest.raises(ConfigError, match=r"scene.D.*cannot hold a big particle"):
        C.load(None, ["scene.D=2.01"])
    with pytest.raises(ConfigError, match=r"scene.L.*between its caps"):
        C.load(None, ["scene.L=1.5", "scene.ends='caps'"])
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"initial.N' = 10000000000 does not fit.*holds at most \d+"):
        C.load(None, ["initial.N=1e10"])
    assert time.perf_counter() - t0 < 5.0          # refused from the geometry, nothing of size N allocated
    with pytest.raises(ConfigError, match=r"initial.fill' = 0.95 does not fit.*fill <= 0\.\d+"):
        C.load(None, ["initial.fill=0.95"])
    C.load(None, ["initial.fill=0.5"])              # the paper's highest fill is fine


def test_a_snapshot_file_or_a_damaged_config_attribute_is_a_one_line_refusal(tmp_path):
    io.write_snapshot(tmp_path, 0, dict(revolutions=np.float64(0.0), step=np.int64(0),
                                        position=np.zeros((2, 3), np.float32)))
    snap = io.snapshot_path(tmp_path, 0)
    with pytest.raises(io.RunFileError, match="a jaxgran snapshot file, not a run's run.h5"):
        io.read_run(snap)
    with pytest.raises(ConfigError, match="stored configuration is damaged"):
        C.from_stored("[scene\nD = ", where="x/run.h5")
    with pytest.raises(ConfigError, match="stored configuration is not valid.*scene.D"):
        C.from_stored("[scene]\nD = -1.0\n", where="x/run.h5")


from jaxgran.harness.faults import TINY as TINY_RUN  # noqa: E402  (0.06 revolutions, 100 particles)


def _cli(*args, env=None):
    import os
    import subprocess
    import sys
    e = dict(os.environ, JAX_PLATFORMS="cpu", **(env or {}))
    return subprocess.run([sys.executable, "-c", "import sys; from jaxgran.cli import main; sys.exit(main())", *args],
                          env=e, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_no_lock_file_is_left_and_resuming_with_another_kernel_says_so(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY_RUN)
    out = tmp_path / "r"
    q = _cli("run", str(cfg), "--out", str(out), "--quiet", "--no-plots")
    assert q.returncode == 0, q.stderr
    assert not (tmp_path / ".r.lock").exists()
    q = _cli("resume", str(out), "--revolutions", "0.07", "--quiet", "--no-plots", env=dict(JAXGRAN_NATIVE="0"))
    assert "warning" in q.stderr and "not bit-identical" in q.stderr, q.stderr
    q = _cli("resume", str(out), "--revolutions", "0.08", "--quiet", "--no-plots", env=dict(JAXGRAN_NATIVE="0"))
    assert "not bit-identical" not in q.stderr          # the same kernel as its last leg: no warning
    assert not (tmp_path / ".r.lock").exists()


def test_messages_name_the_configuration_keys_and_a_too_short_periodic_drum_is_refused():
    with pytest.raises(ConfigError, match=r"^'scene.L' = 2.5 is not allowed: expected >= 6.9\d+ with periodic ends"):
        C.load(None, ["scene.ends='periodic'", "scene.L=2.5", "scene.D=8", "initial.N=10"])
    # between two and three cutoffs the config used to pass and the neighbour builder refused
    # (in its own words, 'cylinder.L') only once the run had started
    with pytest.raises(ConfigError, match=r"^'scene.L' = 5.0 is not allowed"):
        C.load(None, ["scene.ends='periodic'", "scene.L=5.0", "scene.D=8", "initial.N=10"])
    with pytest.raises(ConfigError, match=r"^'scene.dt' = 0.04"):
        C.load(None, ["scene.dt=0.04"])
    with pytest.raises(ConfigError) as e:
        C.load(None, ["scene.L=3.0", "initial.N=10"])           # caps: the scene's rule, in the config's words
    assert "cylinder" not in str(e.value) and "scene.L" in str(e.value)


def test_export_refuses_a_directory_and_an_unwritable_place_in_one_line(tmp_path, capsys):
    from jaxgran.harness import faults as F
    run_dir = F.make_run(tmp_path / "r", revolutions=0.02)
    (tmp_path / "outdir").mkdir()
    rc, err = _err(capsys, ["export", str(run_dir), "-o", str(tmp_path / "outdir")])
    assert rc == 2 and "is a directory" in err
    rc, err = _err(capsys, ["export", str(run_dir), "-o", str(tmp_path / "nosuch" / "x.xyz")])
    assert rc == 2 and "could not write the export" in err and "Traceback" not in err
    assert not list((tmp_path / "outdir").iterdir())
    rc, _ = _err(capsys, ["export", str(run_dir), "-o", str(tmp_path / "ok.xyz")])
    assert rc == 0 and (tmp_path / "ok.xyz").stat().st_size > 1000 and not (tmp_path / "ok.xyz.tmp").exists()


def test_force_swaps_the_new_run_in_without_a_moment_when_the_folder_is_missing(tmp_path):
    from jaxgran.io import exchange
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("new")
    (b / "x").write_text("old")
    assert exchange(a, b)                                  # Linux: one atomic step
    assert (b / "x").read_text() == "new" and (a / "x").read_text() == "old"
    from jaxgran.harness import faults as F
    out = F.make_run(tmp_path / "r", revolutions=0.02)
    first = (out / "run.h5").read_bytes()
    F.make_run(tmp_path / "r", revolutions=0.03)            # --force over it
    assert (out / "run.h5").read_bytes() != first
    assert not (tmp_path / ".r.new").exists() and not (tmp_path / ".r.old").exists()   # nothing left beside it


@pytest.mark.parametrize("sig", ["SIGINT", pytest.param("SIGTERM", marks=pytest.mark.slow)])
def test_an_interrupted_run_says_so_exits_130_and_resumes(tmp_path, sig):
    import os
    import signal
    import subprocess
    import sys
    from jaxgran.harness import faults as F
    cfg = tmp_path / "c.toml"
    cfg.write_text(F.TINY.replace("revolutions = 0.06", "revolutions = 2.0"))
    out = tmp_path / "r"
    p = subprocess.Popen([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                          "run", str(cfg), "--out", str(out), "--quiet", "--no-plots"],
                         env=dict(os.environ, JAX_PLATFORMS="cpu"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.time()
    while not (out / "run.h5").exists() and p.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    time.sleep(1.0)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, err
    assert "interrupted; the last checkpoint is kept" in err and "Traceback" not in err
    q = _cli("resume", str(out), "--quiet", "--no-plots")
    assert q.returncode == 0, q.stderr


def test_the_old_spelling_of_the_history_key_is_read_as_the_same_run(tmp_path):
    """scene.tangential = "paper" | "paper_projected" | "lammps" | "none" (before the registry's names
    became the config's) is scene.history = "spring" | "spring_projected" | "lammps" | "none": files,
    --set and stored run configurations are read as the same runs; both keys, or an unknown old
    value, are one line naming the new key."""
    from jaxgran import config as C
    for old, new in (("paper", "spring"), ("paper_projected", "spring_projected"), ("lammps", "lammps"),
                     ("none", "none")):
        f = tmp_path / f"{old}.toml"
        f.write_text(f'[scene]\ntangential = "{old}"\n')
        assert C.load(f)["scene"]["history"] == new
        assert C.load(None, [f"scene.tangential='{old}'"])["scene"]["history"] == new
        stored = C.dumps(C.load(None)).replace('history = "spring"', f'tangential = "{old}"')
        assert C.from_stored(stored)["scene"]["history"] == new
    both = tmp_path / "both.toml"
    both.write_text('[scene]\ntangential = "paper"\nhistory = "spring"\n')
    with pytest.raises(C.ConfigError, match="both name the history sub-model"):
        C.load(both)
    with pytest.raises(C.ConfigError, match="scene.history"):
        C.load(None, ["scene.tangential='spring'"])
    assert "tangential" not in C.dumps(C.load(None))         # what is written is the new spelling
