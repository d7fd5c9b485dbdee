"""jaxgran reproduce --jobs K: queues balanced by cost, processes side by side, resumable."""
import os
import shutil
import subprocess
import sys

import numpy as np

from jaxgran import io
from jaxgran import reproduce as R
from test_reproduce import TWIN as R_TWIN

# the two-run fixture's tiny twin, shortened
TWIN = R_TWIN.replace("revolutions = 0.1", "revolutions = 0.03")


def test_split_balances_the_queues_by_cost():
    queues, load = R.split(["a", "b", "c", "d"], [5.0, 4.0, 3.0, 3.0], 2)
    assert sorted(load) == [7.0, 8.0] and sorted(map(len, queues)) == [2, 2]


def test_two_jobs_side_by_side_finish_and_are_skipped_next_time(tmp_path):
    d = tmp_path / "experiments"
    d.mkdir()
    shutil.copy(R.EXPERIMENTS / "table1.csv", d / "table1.csv")
    for rid in ("E", "M"):
        (d / f"{rid}_small.toml").write_text(TWIN.format(id=rid, ks=500.0))
    out = tmp_path / "jobs"
    cmd = [sys.executable, "-c", "import sys; from jaxgran.cli import main; sys.exit(main())", "reproduce", "E", "M",
           "--jobs", "2", "--experiments", str(d), "--out", str(out), "--quiet"]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    q = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert q.returncode == 0, q.stderr
    assert "process 1/2" in q.stdout and "process 2/2" in q.stdout
    for rid in ("E", "M"):
        st = io.read_run(out / rid / "s0", checkpoint=False, snapshots=False)["series"]["step"]
        assert np.asarray(st)[-1] == round(0.03 * 2 * np.pi / (0.2 * 0.005))
    q = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert q.returncode == 0 and q.stdout.count("skipped") == 2
    bad = subprocess.run(cmd[:-7] + ["E", "--jobs", "0", "--experiments", str(d)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2 and "--jobs 0 is not allowed" in bad.stderr
