"""Every failure a one-line error and nothing lost (damaged files, full disks, bad resume
arguments, concurrent writers, kills before the first checkpoint, one-species beds)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxgran import io, measures
from jaxgran.cli import main

TINY = """
[scene]
D = 8.0
L = 8.0
ends = "periodic"
[initial]
N = 120
seed = 1
{extra}
[run]
revolutions = {rev}
measure_every = 0.02
checkpoint_every = 0.02
snapshot_every = 0.04
settle_stages = 2
name = "tiny"
"""


def cfg(tmp_path, rev=0.04, extra=""):
    p = tmp_path / "c.toml"
    p.write_text(TINY.format(rev=rev, extra=extra))
    return str(p)


def one_line_error(capsys, rc, *words):
    out = capsys.readouterr()
    assert rc not in (0, None)
    lines = [ln for ln in out.err.strip().splitlines() if ln.startswith("jaxgran: error")]
    assert len(lines) == 1, out.err
    assert "Traceback" not in out.err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    p = d / "c.toml"
    p.write_text(TINY.format(rev=0.04, extra=""))
    assert main(["run", str(p), "--out", str(d / "run"), "--quiet", "--no-plots"]) == 0
    return d / "run"


@pytest.mark.parametrize("damage", ["truncated", "zeroed", "empty", "overwritten", "foreign"])
def test_damaged_run_files_give_one_line_and_are_not_changed(tmp_path, good_run, capsys, damage):
    import shutil
    d = tmp_path / "r"
    shutil.copytree(good_run, d)
    f = d / "run.h5"
    raw = f.read_bytes()
    if damage == "truncated":
        f.write_bytes(raw[: len(raw) // 2])
    elif damage == "zeroed":
        f.write_bytes(bytes(len(raw)))
    elif damage == "empty":
        f.write_bytes(b"")
    elif damage == "overwritten":
        f.write_bytes(raw[:2048] + os.urandom(4096) + raw[2048 + 4096:])
    else:
        f.unlink()
        with h5py.File(f, "w") as h:
            h["x"] = np.arange(3)
    before = f.read_bytes()
    for cmd in (["resume", str(d), "--quiet", "--no-plots"], ["plot", str(d)], ["export", str(d)]):
        rc = main(cmd)
        one_line_error(capsys, rc, str(f))
        assert f.read_bytes() == before
        assert not (d / "run.h5.tmp").exists()


def test_a_flipped_bit_in_the_checkpoint_is_caught_by_its_checksum(tmp_path, good_run, capsys):
    import shutil
    d = tmp_path / "r"
    shutil.copytree(good_run, d)
    f = d / "run.h5"
    with h5py.File(f, "r") as h:
        ds = h["checkpoint/position"]
        assert ds.fletcher32
        # HDF5's addresses start after the user block (the file's seal, io.SEAL_SIZE bytes)
        off = ds.id.get_chunk_info(0).byte_offset + h.userblock_size
    raw = bytearray(f.read_bytes())
    raw[off + 5] ^= 0x10
    f.write_bytes(bytes(raw))
    rc = main(["resume", str(d), "--quiet", "--no-plots"])
    one_line_error(capsys, rc, str(f), "is damaged")           # the seal sees it before HDF5 opens the file
    io.seal(f)                                                  # a tool that reseals: the array's own checksum
    rc = main(["resume", str(d), "--quiet", "--no-plots"])
    one_line_error(capsys, rc, str(f), "not a readable")


def test_bad_outputs_and_arguments(tmp_path, good_run, capsys):
    c = cfg(tmp_path)
    afile = tmp_path / "afile"
    afile.write_text("x")
    one_line_error(capsys, main(["run", c, "--out", str(afile), "--quiet"]), "is a file")
    one_line_error(capsys, main(["run", c, "--out", "/proc/jaxgran-cannot", "--quiet"]), "cannot be written")
    for every in ("0", "-1"):
        one_line_error(capsys, main(["export", str(good_run), "--every", every]), "--every")
    done = float(io.read_run(good_run, checkpoint=False)["series"]["revolutions"][-1])
    cfg_before = (good_run / "run.h5").read_bytes()
    for rev in ("-1", "nan", "inf", f"{done / 2}"):
        one_line_error(capsys, main(["resume", str(good_run), "--revolutions", rev, "--quiet", "--no-plots"]),
                       "--revolutions")
    assert (good_run / "run.h5").read_bytes() == cfg_before       # nothing stored


def test_run_ends_exactly_at_the_requested_revolution(good_run):
    r = io.read_run(good_run)
    spr = r["attrs"]["steps_per_revolution"]
    assert r["series"]["step"][-1] == round(0.04 * spr)
    assert r["snapshots"]["step"][-1] == r["series"]["step"][-1] or len(r["snapshots"]["step"]) >= 1
    assert int(r["checkpoint"].step) == round(0.04 * spr)


def _cli(*args):
    return [sys.executable, "-c", "import sys; from jaxgran.cli import main; sys.exit(main())", *args]


def test_second_writer_is_refused_while_the_first_runs(tmp_path):
    c = cfg(tmp_path, rev=50.0)
    out = tmp_path / "r"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.Popen(_cli("run", c, "--out", str(out), "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while not (out / "run.h5").exists() and time.time() - t0 < 300:
            time.sleep(0.1)
        q = subprocess.run(_cli("resume", str(out), "--quiet", "--no-plots"), env=env, capture_output=True,
                           text=True, timeout=300)
        assert q.returncode != 0
        assert "another jaxgran process is writing this run" in q.stderr
        assert "Traceback" not in q.stderr
    finally:
        p.kill()
        p.wait()


def test_kill_while_settling_leaves_the_old_results_and_a_restartable_folder(tmp_path, good_run):
    import shutil
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    old = (out / "run.h5").read_bytes()
    c = cfg(tmp_path, rev=0.04, extra="fill = 0.3\n").replace("N = 120", "N = 0")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.Popen(_cli("run", c, "--out", str(out), "--force", "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    staging = tmp_path / ".r.new"
    t0 = time.time()
    while not staging.exists() and time.time() - t0 < 300:
        time.sleep(0.02)
    time.sleep(0.5)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (out / "run.h5").read_bytes() == old                 # --force replaced nothing yet
    # a fresh folder killed in settling: resume says what to do, a plain re-run starts again
    fresh = tmp_path / "fresh"
    p = subprocess.Popen(_cli("run", c, "--out", str(fresh), "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not (tmp_path / ".fresh.new").exists() and time.time() - t0 < 300:
        time.sleep(0.02)
    time.sleep(0.5)
    p.send_signal(signal.SIGKILL)
    p.wait()
    if not (fresh / "run.h5").exists():
        q = subprocess.run(_cli("resume", str(fresh)), env=env, capture_output=True, text=True, timeout=300)
        assert q.returncode != 0 and "stopped before its first checkpoint" in q.stderr
    q = subprocess.run(_cli("run", c, "--out", str(fresh), "--quiet", "--no-plots", *(
        ["--force"] if (fresh / "run.h5").exists() else [])), env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode == 0, q.stderr
    assert (fresh / "run.h5").exists()


FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # writes past the limit fail with EFBIG, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from jaxgran.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_full_disk_stops_with_one_line_and_keeps_the_last_good_file(tmp_path, good_run):
    import shutil
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    size = (out / "run.h5").stat().st_size
    old = (out / "run.h5").read_bytes()
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK.format(limit=size - 1000))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    q = subprocess.run([sys.executable, str(script), "resume", str(out), "--revolutions", "0.2", "--quiet",
                        "--no-plots"], env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode not in (0, -11, 139), q.stderr
    err = [ln for ln in q.stderr.splitlines() if ln.startswith("jaxgran: error")]
    assert len(err) == 1 and "could not write run.h5" in err[0] and "kept and resumable" in err[0] and "Traceback" not in q.stderr, q.stderr
    assert (out / "run.h5").read_bytes() == old
    assert not (out / "run.h5.tmp").exists()
    q = subprocess.run(_cli("resume", str(out), "--revolutions", "0.06", "--quiet", "--no-plots"), env=env,
                       capture_output=True, text=True, timeout=600)
    assert q.returncode == 0, q.stderr                              # still resumable


def _console(*args, fsize=None):
    """The installed ``jaxgran`` command's entry (cli.console), optionally under a file-size limit."""
    limit = f"import resource; resource.setrlimit(resource.RLIMIT_FSIZE, ({fsize}, {fsize})); " if fsize else ""
    return [sys.executable, "-c", limit + "import sys; from jaxgran.cli import console; sys.exit(console())", *args]


def test_full_disk_at_the_first_checkpoint_is_one_line_and_leaves_nothing(tmp_path, good_run):
    """Was: 16 h5py 'Exception ignored' tracebacks, a segfault and a staging folder left behind."""
    c = cfg(tmp_path, rev=0.04)
    out = tmp_path / "r"
    limit = (good_run / "run.h5").stat().st_size // 2
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    q = subprocess.run(_console("run", c, "--out", str(out), "--quiet", "--no-plots", fsize=limit), env=env,
                       capture_output=True, text=True, timeout=600)
    assert q.returncode == 2, q.stderr
    assert "Traceback" not in q.stderr and "Exception ignored" not in q.stderr, q.stderr
    err = [ln for ln in q.stderr.splitlines() if ln.startswith("jaxgran: error")]
    assert len(err) == 1 and err[0].startswith(f"jaxgran: error: {out}: the first checkpoint could not be written")
    assert "nothing was saved" in err[0] and ".new" not in err[0]
    assert not out.exists() and not list(tmp_path.glob(".r.new*")) and not list(tmp_path.rglob("*.tmp"))


def _interrupted(q):
    assert q.returncode == 130, (q.returncode, q.stderr)
    assert "Traceback" not in q.stderr and "Exception ignored" not in q.stderr, q.stderr
    assert q.stderr.strip().splitlines()[-1].startswith("jaxgran: interrupted")


@pytest.mark.parametrize("when", [0.3, 1.5])
def test_ctrl_c_while_jax_loads_or_the_bed_settles_is_one_line(tmp_path, when):
    """Was: a KeyboardInterrupt inside numpy's import (a RecursionError traceback), or one
    swallowed by XLA's garbage-collector callback (the run went on and exited 0)."""
    c = cfg(tmp_path, rev=0.04)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.Popen(_console("run", c, "--out", str(tmp_path / "r"), "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(when)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=300)
    _interrupted(subprocess.CompletedProcess(p.args, p.returncode, out, err))


def test_ctrl_c_during_resume_keeps_the_checkpoint_and_resumes(tmp_path, good_run):
    """Was: 2 of 8 segfaulted after 'interrupted'.  The stopped run resumes to the same end."""
    import shutil
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.Popen(_console("resume", str(out), "--revolutions", "1.0", "--quiet", "--no-plots"), env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rows0 = io.read_run(out, checkpoint=False, snapshots=False)["attrs"]["record_rows"]
    t0 = time.time()
    while time.time() - t0 < 240:       # interrupt once it has saved at least one new checkpoint
        time.sleep(0.3)
        try:
            if io.read_run(out, checkpoint=False, snapshots=False)["attrs"]["record_rows"] > rows0:
                break
        except io.RunFileError:
            pass
    p.send_signal(signal.SIGINT)
    o, e = p.communicate(timeout=300)
    _interrupted(subprocess.CompletedProcess(p.args, p.returncode, o, e))
    r = io.read_run(out)
    assert rows0 < r["attrs"]["record_rows"] and not r["attrs"].get("complete")
    q = subprocess.run(_console("resume", str(out), "--revolutions", "1.0", "--quiet", "--no-plots"), env=env,
                       capture_output=True, text=True, timeout=600)
    assert q.returncode == 0, q.stderr
    assert io.read_run(out, snapshots=False)["attrs"].get("complete")


def test_one_species_measures_are_undefined_not_perfect():
    import jax.numpy as jnp
    z = jnp.linspace(0, 60, 500)
    sp = jnp.zeros(500, jnp.int32)
    assert np.isnan(float(measures.axial_segregation(z, sp, 60.0, 1.8)))
    pos = jnp.stack([jnp.cos(z), jnp.sin(z), z], 1)
    assert np.isnan(float(measures.radial_segregation(pos, sp)))


def test_one_species_run_says_so_and_plots(tmp_path, capsys):
    c = cfg(tmp_path, rev=0.04, extra="big_fraction = 0.0\n")
    out = tmp_path / "r"
    assert main(["run", c, "--out", str(out), "--quiet"]) == 0
    assert "only one species" in capsys.readouterr().out
    r = io.read_run(out)
    assert np.all(np.isnan(r["series"]["S_a"])) and np.all(r["series"]["bands"] == -1)
    assert (out / "drum.png").exists() and (out / "energy.png").exists()   # what can be plotted is
    assert not (out / "segregation.png").exists()                          # S_a, S_r undefined: not drawn


def test_particles_outside_the_drum_are_refused():
    import jaxgran as jg
    from jaxgran import scenes
    sc = scenes.drum(D=10.0, L=10.0)
    sim = jg.Simulation(sc)
    with pytest.raises(jg.ConfigError, match="particle 1 at .* lies outside the drum"):
        sim.init_state([[0, 0, 5.0], [5.5, 0, 5.0]], diameter=[1.0, 1.0], species=[0, 0])
    with pytest.raises(jg.ConfigError, match="particle 0 .* outside"):
        sim.init_state([[0, 0, -0.5]], diameter=[1.0], species=[0])


def test_crash_while_writing_the_first_checkpoint_leaves_nothing_and_reruns(tmp_path, monkeypatch):
    """A crash inside the first checkpoint (here: the rename of the finished file) leaves no
    run folder and no temporary file beside it; the same command then starts afresh."""
    import jaxgran as jg
    from jaxgran import config as C
    c = C.load(cfg(tmp_path))
    out = tmp_path / "r"
    real = os.replace
    calls = {"n": 0}

    def boom(a, b):
        if str(a).endswith("run.h5.tmp") and calls["n"] == 0:
            calls["n"] += 1
            raise KeyboardInterrupt   # as a kill in the middle of the write
        return real(a, b)
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        jg.Run.create(c, out, log=lambda *a: None)
    assert not out.exists()
    monkeypatch.setattr(os, "replace", real)
    run = jg.Run.create(c, out, log=lambda *a: None)
    run.execute(progress=False)
    r = io.read_run(out)
    assert r["attrs"]["complete"] and r["snapshots"]["step"][-1] == r["series"]["step"][-1]   # final state kept


def test_full_disk_while_plotting_leaves_no_partial_picture(tmp_path, good_run):
    import shutil
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    for f in out.glob("*.png"):
        f.unlink()
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK.format(limit=20000))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    q = subprocess.run([sys.executable, str(script), "plot", str(out)], env=env, capture_output=True, text=True,
                       timeout=600)
    assert q.returncode != 0
    err = [ln for ln in q.stderr.splitlines() if ln.startswith("jaxgran: error")]
    assert len(err) == 1 and "could not write the picture" in err[0] and "Traceback" not in q.stderr, q.stderr
    for f in out.glob("*.png"):                                    # what is there is whole
        assert f.stat().st_size < 20000
    assert not list(out.glob(".*.tmp.png"))


def test_a_failure_while_settling_says_nothing_was_saved(tmp_path, good_run, capsys, monkeypatch):
    """A numerical failure while settling (made to happen here) is one line that says nothing was
    saved, and with --force the old results are still there."""
    import shutil
    from jaxgran import initial
    from jaxgran.driver import SimulationError

    def fail(*a, **k):
        raise SimulationError("non-finite or escaped state at step 17: particle 3, quantity 'velocity'. "
                              "The last good state is the one at step 0; reduce dt", step=17, particle=3,
                              quantity="velocity")
    monkeypatch.setattr(initial, "settle", fail)
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    old = (out / "run.h5").read_bytes()
    rc = main(["run", cfg(tmp_path), "--out", str(out), "--quiet", "--force"])
    err = capsys.readouterr().err
    assert rc == 3 and err.count("\n") == 1 and "Traceback" not in err
    assert "step 17" in err and "nothing was saved" in err and "unchanged" in err
    assert "last good state is the one at step 0" not in err
    assert (out / "run.h5").read_bytes() == old
    assert not (tmp_path / ".r.new").exists()


def test_snapshots_and_series_are_written_once_and_a_crash_between_files_is_harmless(tmp_path, good_run):
    """Checkpoints rewrite run.h5 (the state), never the snapshots or series rows so far: those
    are files of their own, written once; one written after the last checkpoint (a crash
    before run.h5 counted it) is ignored and rewritten on resume."""
    import shutil
    import h5py
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    r = io.read_run(out)
    K = int(r["attrs"]["snapshot_files"])
    assert K == len(r["snapshots"]["step"]) >= 2 and r["snapshots"]["position"].shape[0] == K
    with h5py.File(out / "run.h5", "r") as f:
        assert "snapshots" not in f
    first = io.snapshot_path(out, 0)
    before = (first.stat().st_ino, first.stat().st_mtime_ns)
    seg0 = io.records_path(out, 0)
    seg_before = (seg0.stat().st_ino, seg0.stat().st_mtime_ns)
    R = int(r["attrs"]["record_files"])
    rows = len(r["series"]["step"])
    io.snapshot_path(out, K).write_bytes(b"half a snapshot from a crashed checkpoint")
    io.records_path(out, R).write_bytes(b"half a segment from a crashed checkpoint")
    r1 = io.read_run(out)
    assert len(r1["snapshots"]["step"]) == K and len(r1["series"]["step"]) == rows   # not counted, not read
    assert main(["resume", str(out), "--revolutions", "0.12", "--quiet", "--no-plots"]) == 0
    r2 = io.read_run(out)
    assert int(r2["attrs"]["snapshot_files"]) > K and r2["snapshots"]["step"][K] > r["snapshots"]["step"][-1]
    assert (first.stat().st_ino, first.stat().st_mtime_ns) == before   # written once
    assert (seg0.stat().st_ino, seg0.stat().st_mtime_ns) == seg_before
    np.testing.assert_array_equal(r2["snapshots"]["position"][:K], r["snapshots"]["position"])
    np.testing.assert_array_equal(r2["series"]["step"][:rows], r["series"]["step"])
    assert int(r2["attrs"]["record_files"]) > R and np.all(np.diff(r2["series"]["step"]) > 0)


def test_a_version_1_run_file_is_read_and_resumed_into_the_new_layout(tmp_path, good_run):
    """Runs written before the snapshot and record files (everything inside run.h5) still read
    the same, and resume into files written once."""
    import shutil
    out = tmp_path / "r"
    shutil.copytree(good_run, out)
    r = io.read_run(out)
    old = {k: v for k, v in r.items() if k in ("particles", "series", "spacetime", "snapshots")}
    attrs = {k: v for k, v in r["attrs"].items() if k not in ("snapshot_files", "record_files", "record_rows")}
    attrs["version"] = 1
    shutil.rmtree(out / "snapshots")
    shutil.rmtree(out / "records")
    io.write_atomic(out / "run.h5", dict(attrs=attrs, **old, checkpoint=r["checkpoint"],
                                         checkpoint_attrs=r["checkpoint_attrs"]))
    v1 = io.read_run(out)
    for grp in ("series", "snapshots"):
        for k, v in r[grp].items():
            np.testing.assert_array_equal(v1[grp][k], v)
    assert main(["resume", str(out), "--revolutions", "0.08", "--quiet", "--no-plots"]) == 0
    r2 = io.read_run(out)
    assert int(r2["attrs"]["snapshot_files"]) == len(r2["snapshots"]["step"]) > len(r["snapshots"]["step"])
    np.testing.assert_array_equal(r2["snapshots"]["position"][: len(r["snapshots"]["step"])], r["snapshots"]["position"])
    np.testing.assert_array_equal(r2["series"]["step"][: len(r["series"]["step"])], r["series"]["step"])


def _read_only(path, on=True):
    """Make a folder read-only for this process: root writes through permission bits, so as root the
    folder is made immutable (``chattr +i``: no entry may be added or renamed there, root included)."""
    if os.geteuid() == 0:
        q = subprocess.run(["chattr", "+i" if on else "-i", str(path)], capture_output=True, text=True)
        if q.returncode != 0:
            pytest.fail(f"chattr unavailable for the read-only case as root: {q.stderr.strip()}")
    else:
        os.chmod(path, 0o555 if on else 0o755)


def test_read_only_folders_are_one_line_before_any_work(tmp_path):
    """run, sweep, resume, calibrate and the report, each given a folder it cannot write: exit 2 with
    one line naming it, at once (before settling, simulating or collecting anything)."""
    c = cfg(tmp_path, rev=0.02)
    run = tmp_path / "run"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    # in a process of its own: the run's lock is held until its process ends
    q = subprocess.run(_cli("run", c, "--out", str(run), "--quiet", "--no-plots"), env=env, capture_output=True,
                       text=True, timeout=300)
    assert q.returncode == 0, q.stderr[-500:]
    ro, data = tmp_path / "ro", tmp_path / "data"
    ro.mkdir()
    data.mkdir()
    cases = {
        "run": ["run", c, "--out", str(ro / "r"), "--quiet"],
        "sweep": ["sweep", c, "--seeds", "2", "--out", str(ro / "s"), "--quiet"],
        "resume": ["resume", str(run), "--revolutions", "0.04", "--quiet"],
        "calibrate": ["calibrate", c, "--synthetic", "params.mu.bb=0.5", "--fit", "params.mu.bb", "--out",
                      str(ro / "cal"), "--quiet"],
        "report": ["reproduce", "--report", "--out", str(tmp_path), "--data", str(data), "--page",
                   str(tmp_path / "page.md"), "--quiet"],
    }
    for d in (run, ro, data):
        _read_only(d)
    try:
        for name, args in cases.items():
            t0 = time.time()
            q = subprocess.run(_cli(*args), env=env, capture_output=True, text=True, timeout=300)
            err = q.stderr.strip()
            assert q.returncode == 2, (name, q.returncode, err[-800:])
            assert ("read-only" in err or "cannot be written" in err) and err.count("\n") == 0, (name, err)
            assert "settled" not in q.stdout + q.stderr and time.time() - t0 < 120, name
    finally:
        for d in (run, ro, data):
            _read_only(d, on=False)


def test_a_calibration_under_a_file_size_limit_or_with_a_truncated_file_is_one_line(tmp_path):
    """A full disk (a file-size limit) when the calibration writes its evaluations: one line, no partial
    file left; a truncated evaluations.json: one line saying what to do, not a JSON traceback."""
    c = cfg(tmp_path, rev=0.02)
    out = tmp_path / "cal"
    args = ["calibrate", c, "--target", "repose_deg=30+-1", "--fit", "params.mu.bb", "--seeds", "2",
            "--window", "0,0.02", "--steps", "1", "--out", str(out), "--quiet"]
    limit = "import resource; resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100)); "
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    q = subprocess.run([sys.executable, "-c", limit + "import sys; from jaxgran.cli import console; sys.exit(console())",
                        *args], env=env, capture_output=True, text=True, timeout=600)
    err = q.stderr.strip().splitlines()
    assert q.returncode == 2 and "could not write the calibration's evaluations" in err[-1], q.stderr[-800:]
    assert "Traceback" not in q.stderr
    assert not any(out.glob(".*.tmp")) and not (out / "calibration.json").exists()
    (out / "evaluations.json").write_text('{"header": {"config": ')          # cut short
    q = subprocess.run(_cli(*args), env=env, capture_output=True, text=True, timeout=600)
    err = q.stderr.strip().splitlines()
    assert q.returncode == 2 and "cannot be read" in err[-1] and "remove it" in err[-1], q.stderr[-800:]
    assert "Traceback" not in q.stderr


def test_a_sweep_on_a_full_disk_is_one_line_and_replaces_nothing(tmp_path):
    """Found by the fault suite's command cases: a sweep under a file-size limit died with a traceback
    writing its staging folder.  Now one line, no staging folder left, the old output kept."""
    c = cfg(tmp_path, rev=0.02)
    out = tmp_path / "s"
    out.mkdir()
    (out / "keep.txt").write_text("the earlier sweep")
    limit = "import resource; resource.setrlimit(resource.RLIMIT_FSIZE, (64, 64)); "
    q = subprocess.run([sys.executable, "-c", limit + "import sys; from jaxgran.cli import console; sys.exit(console())",
                        "sweep", c, "--seeds", "1", "--out", str(out), "--force", "--quiet"],
                       env=dict(os.environ, JAX_PLATFORMS="cpu"), capture_output=True, text=True, timeout=600)
    err = q.stderr.strip()
    assert q.returncode == 2 and "could not write the sweep" in err and err.count("\n") == 0, err[-800:]
    assert (out / "keep.txt").read_text() == "the earlier sweep"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
