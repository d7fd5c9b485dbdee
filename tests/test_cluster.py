"""jaxgran reproduce --scheduler: Table I jobs as tasks of a real Dask scheduler and real workers,
started as a user starts them (``dask scheduler``, ``dask worker``), on this machine's loopback."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxgran import io
from jaxgran import reproduce as R
from jaxgran.cluster import task_key
from test_reproduce import TWIN

BIN = Path(sys.executable).parent
ENV = dict(os.environ, JAX_PLATFORMS="cpu", JAXGRAN_NATIVE_THREADS="1")


def _experiments(tmp_path, revolutions):
    d = tmp_path / "experiments"
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(R.EXPERIMENTS / "table1.csv", d / "table1.csv")
    for rid, ks in (("E", 500.0), ("M", 0.0)):
        (d / f"{rid}_small.toml").write_text(TWIN.format(id=rid, ks=ks).replace("revolutions = 0.1",
                                                                                f"revolutions = {revolutions}"))
    return d


class Cluster:
    """A scheduler and ``n`` one-thread workers on 127.0.0.1, stopped at the end."""

    def __init__(self, tmp_path, n=2):
        self.tmp = tmp_path
        self.file = tmp_path / "scheduler.json"
        self.scheduler = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                           "--no-dashboard", "--scheduler-file", str(self.file)], env=ENV,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t0 = time.time()
        while not self.file.exists() and time.time() - t0 < 60:
            time.sleep(0.1)
        import json
        time.sleep(0.2)
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [self.worker() for _ in range(n)]

    def worker(self):
        return subprocess.Popen([str(BIN / "dask"), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                                 "--no-dashboard", "--local-directory", str(self.tmp / "dask-worker")], env=ENV,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self):
        for p in self.workers + [self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait()


@pytest.fixture()
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.stop()


def _reproduce(*args, timeout=900):
    return subprocess.run([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                           "reproduce", *args, "--quiet"], env=ENV, capture_output=True, text=True, timeout=timeout)


def _series(out, job):
    s = io.read_run(out / job / "s0", checkpoint=False, snapshots=False)["series"]
    return {k: np.asarray(v) for k, v in s.items() if k != "wall_s"}


def _same(a, b):
    return a.keys() == b.keys() and all(a[k].tobytes() == b[k].tobytes() for k in a)


def test_jobs_on_a_dask_scheduler_give_the_local_results(tmp_path, cluster):
    d = _experiments(tmp_path, 0.04)
    on, local = tmp_path / "on_cluster", tmp_path / "local"
    q = _reproduce("E", "M", "--experiments", str(d), "--out", str(on), "--scheduler", cluster.address)
    assert q.returncode == 0, q.stderr[-2000:]
    assert "2 jobs to the scheduler" in q.stdout and "[2/2]" in q.stdout
    q = _reproduce("E", "M", "--experiments", str(d), "--out", str(local), "--jobs", "1")
    assert q.returncode == 0, q.stderr[-2000:]
    for job in ("E", "M"):
        assert _same(_series(on, job), _series(local, job)), job           # bit for bit
    # the same study again joins (nothing left to run: both jobs are found done)
    q = _reproduce("E", "M", "--experiments", str(d), "--out", str(on), "--scheduler", cluster.address)
    assert q.returncode == 0 and q.stdout.count(": done (") == 2, q.stdout
    assert task_key(on, "E", 0) == task_key(Path(str(on) + "/"), "E", 0) != task_key(local, "E", 0)


def _cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                           *args, "--quiet"], env=ENV, capture_output=True, text=True, timeout=timeout)


def _ensemble(path):
    r = io.read_run(path, checkpoint=True, snapshots=False)
    arrays = {f"series.{k}": np.asarray(v) for k, v in r["series"].items()}
    arrays.update({f"state.{k}": np.asarray(v) for k, v in io.flat_state(r["checkpoint"]).items()
                   if v is not None})
    return arrays, json.loads(r["attrs"]["member_labels"])


@pytest.mark.slow     # 75 s; the default suite keeps the jobs on the scheduler and the merge of parts
def test_a_sweep_on_a_dask_scheduler_gives_the_local_results(tmp_path, cluster):
    """``sweep --scheduler`` splits the members into tasks of --members-per-task and writes the same
    ensemble file as the same sweep run here (a calibration's evaluations: the slow test below)."""
    d = _experiments(tmp_path, 0.04)
    cfg = d / "E_small.toml"
    on, local = tmp_path / "sweep_on", tmp_path / "sweep_local"
    q = _cli("sweep", str(cfg), "--seeds", "3", "--members-per-task", "2", "--scheduler", cluster.address,
             "--out", str(on))
    assert q.returncode == 0, q.stderr[-2000:]
    assert "2 parts of 3 members to the scheduler" in q.stdout and "[2/2]" in q.stdout, q.stdout
    q = _cli("sweep", str(cfg), "--seeds", "3", "--members-per-task", "2", "--out", str(local))
    assert q.returncode == 0, q.stderr[-2000:]
    a, la = _ensemble(on / "ensemble.h5")
    b, lb = _ensemble(local / "ensemble.h5")
    assert la == lb == [{"initial.seed": s} for s in (0, 1, 2)]
    assert a.keys() == b.keys() and all(a[k].tobytes() == b[k].tobytes() for k in a), \
        [k for k in a if a[k].tobytes() != b[k].tobytes()]                 # bit for bit
    assert a["series.S_a"].shape[0] == 3


@pytest.mark.slow
def test_a_calibration_evaluation_on_a_dask_scheduler_gives_the_local_means(tmp_path, cluster):
    """A calibration's ensemble evaluation, its members split over the workers: the same means as here."""
    from jaxgran import calibration as K, config as C, ensemble
    c = C.load(_experiments(tmp_path, 0.04) / "E_small.toml")
    pts = [{"params.mu.bb": 0.4}, {"params.mu.bb": 0.6}]
    here = K.simulate_means(c, pts, ["S_r", "surface_speed"], 2, (0.0, 0.04), 7, parts=ensemble.Parts(per_task=2))
    there = K.simulate_means(c, pts, ["S_r", "surface_speed"], 2, (0.0, 0.04), 7,
                             parts=ensemble.Parts(cluster.address, per_task=2))
    for m in ("S_r", "surface_speed"):
        assert here[0][m].shape == (2, 2) and here[0][m].tobytes() == there[0][m].tobytes(), m
    assert here[1] == there[1]


def test_a_group_in_parts_is_merged_member_by_member(tmp_path):
    """The parts of a split ensemble, merged, hold each member where it belongs: the last member of
    three in parts of two is the member run alone, bit for bit (a part is its own program: chaos
    makes it a different trajectory from the whole group's, the same ensemble statistically)."""
    from jaxgran import config as C, ensemble
    d = _experiments(tmp_path, 0.04)
    cfg = C.load(d / "E_small.toml")
    mem = ensemble.members(cfg, seeds=3)
    split, = ensemble.run_parts([mem], 0.04, ensemble.Parts(per_task=2), progress=False, log=lambda *a: None)
    alone = ensemble.run_part(mem[2:], 0.04)
    assert split["labels"] == [lab for _, lab in mem] and split["parts"] == 2
    for k in ("S_a", "S_r", "kinetic"):
        assert split["series"][k].shape[0] == 3
        assert split["series"][k][2].tobytes() == alone["series"][k][0].tobytes(), k
        assert split["series"][k][1].tobytes() != alone["series"][k][0].tobytes(), k
    assert split["state"].position[2].tobytes() == alone["state"].position[0].tobytes()
    with pytest.raises(Exception, match="members-per-task 0"):
        ensemble.Parts(per_task=0)


def test_no_scheduler_is_one_line(tmp_path):
    d = _experiments(tmp_path, 0.04)
    q = subprocess.run([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                        "reproduce", "E", "--experiments", str(d), "--out", str(tmp_path / "o"), "--scheduler",
                        "tcp://127.0.0.1:9", "--quiet"], env=dict(ENV, JAXGRAN_SCHEDULER_TIMEOUT="2"),
                       capture_output=True, text=True, timeout=120)
    assert q.returncode == 2 and "no Dask scheduler answered" in q.stderr and q.stderr.count("\n") == 1


@pytest.mark.slow
def test_a_worker_killed_mid_job_loses_nothing_and_a_lost_scheduler_is_one_line(tmp_path, cluster):
    """A worker killed while it runs a job: the scheduler gives the task to another worker, which
    resumes the job's folder from its last checkpoint; the results equal the local run's.  Then a
    scheduler that goes away mid-study: one line, and the same command without it finishes."""
    d = _experiments(tmp_path, 0.3)
    on, local = tmp_path / "on_cluster", tmp_path / "local"
    p = subprocess.Popen([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                          "reproduce", "E", "M", "--experiments", str(d), "--out", str(on), "--scheduler",
                          cluster.address, "--quiet"], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.time()
    while not all(len(_steps(on / j / "s0")) > 3 for j in ("E", "M")) and time.time() - t0 < 600:
        time.sleep(0.2)
    cluster.workers[0].send_signal(signal.SIGKILL)          # one of the two busy workers dies mid-job
    cluster.workers.append(cluster.worker())                # and a fresh one joins
    out, err = p.communicate(timeout=1200)
    assert p.returncode == 0, err[-2000:]
    q = _reproduce("E", "M", "--experiments", str(d), "--out", str(local), "--jobs", "1")
    assert q.returncode == 0, q.stderr[-2000:]
    for job in ("E", "M"):
        assert _same(_series(on, job), _series(local, job)), job
    # the scheduler goes away in the middle of a study
    d2 = _experiments(tmp_path / "second", 0.3)
    on2 = tmp_path / "second_study"
    p = subprocess.Popen([sys.executable, "-c", "import sys; from jaxgran.cli import console; sys.exit(console())",
                          "reproduce", "E", "--experiments", str(d2), "--out", str(on2), "--scheduler",
                          cluster.address, "--quiet"], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.time()
    while len(_steps(on2 / "E" / "s0")) < 3 and time.time() - t0 < 600:
        time.sleep(0.2)
    cluster.scheduler.kill()
    out, err = p.communicate(timeout=300)
    assert p.returncode == 2 and "scheduler went away" in err and err.strip().count("\n") == 0, err[-1500:]
    for w in cluster.workers:
        w.kill()
        w.wait()
    q = _reproduce("E", "--experiments", str(d2), "--out", str(on2), "--jobs", "1")
    # resumed from its checkpoint, or found done (its worker may have finished it after the
    # scheduler went away: a running task's thread is not stopped)
    assert q.returncode == 0 and ("resuming" in q.stdout or ": done (" in q.stdout), q.stderr[-1500:]
    assert _steps(on2 / "E" / "s0")[-1] == round(0.3 * 2 * np.pi / (0.2 * 0.005))


def _steps(path):
    try:
        return io.read_run(path, checkpoint=False, snapshots=False)["series"]["step"]
    except Exception:   # noqa: BLE001 - not written yet, or being replaced
        return []
