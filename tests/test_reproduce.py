"""jaxgran reproduce: a two-run, few-revolution reproduction that resumes after a kill, skips
what is finished, and writes its results page from the compact results alone."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxgran import reproduce as R
from jaxgran.scene import ConfigError

ROOT = Path(__file__).resolve().parent.parent
TWIN = """
[scene]
D = 8.0
L = 10.0
ends = "periodic"
[params]
k_s = {ks}
[initial]
N = 120
seed = 0
[run]
revolutions = 0.1
measure_every = 0.02
checkpoint_every = 0.02
snapshot_every = 0.04
settle_stages = 2
name = "{id}_small"
"""


@pytest.fixture()
def experiments(tmp_path):
    d = tmp_path / "experiments"
    d.mkdir()
    shutil.copy(ROOT / "experiments" / "table1.csv", d / "table1.csv")
    (d / "E_small.toml").write_text(TWIN.format(id="E", ks=500.0))
    (d / "M_small.toml").write_text(TWIN.format(id="M", ks=0.0))
    return d


def test_jobs_order_seeds_and_repeats(experiments):
    assert R.jobs(["E", "M"], seeds=2, experiments=experiments) == [("E", 0), ("M", 0), ("E", 1), ("M", 1)]
    # F and G are E's seeds 1 and 2, N is M's seed 1
    assert R.jobs(["E", "F", "G", "N"], experiments=experiments) == [("E", 0), ("E", 1), ("E", 2), ("M", 1)]
    with pytest.raises(ConfigError, match="not in Table I"):
        R.jobs(["Z"], experiments=experiments)
    with pytest.raises(ConfigError, match="no twin configuration"):
        R.jobs(["A"], experiments=experiments)


def _cli(*args):
    return [sys.executable, "-c", "import sys; from jaxgran.cli import main; sys.exit(main())", *args]


def _steps(path):
    from jaxgran import io
    from jaxgran.scene import ConfigError
    try:
        return np.asarray(io.read_run(path, checkpoint=False, snapshots=False)["series"]["step"])
    except (OSError, KeyError, ConfigError):
        return np.zeros(0)


@pytest.mark.slow
def test_two_run_reproduction_resumes_after_a_kill_and_writes_its_page(tmp_path, experiments):
    out, env = tmp_path / "jobs", dict(os.environ, JAX_PLATFORMS="cpu")
    args = ["reproduce", "E", "M", "--experiments", str(experiments), "--out", str(out), "--quiet"]
    p = subprocess.Popen(_cli(*args), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = out / "E" / "s0" / "run.h5"
    t0 = time.time()
    while len(_steps(first)) < 3 and p.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    n_killed = len(_steps(first))
    assert n_killed >= 1
    q = subprocess.run(_cli(*args), env=env, capture_output=True, text=True, timeout=900)
    assert q.returncode == 0, q.stderr
    assert "resuming" in q.stdout or n_killed == len(_steps(first))
    for run in ("E", "M"):
        st = _steps(out / run / "s0" / "run.h5")
        assert np.all(np.diff(st) > 0) and st[-1] == round(0.1 * 2 * np.pi / (0.2 * 0.005))
    q = subprocess.run(_cli(*args), env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode == 0 and q.stdout.count("skipped") == 2          # finished jobs are skipped
    data, page = tmp_path / "data", tmp_path / "page.md"
    rep = ["reproduce", "--report", "--experiments", str(experiments), "--out", str(out), "--data", str(data),
           "--page", str(page)]
    q = subprocess.run(_cli(*rep), env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode == 0, q.stderr
    text = page.read_text()
    assert "| E |" in text and "| M |" in text and "Verdict" in text
    assert (data / "E_s0.npz").exists() and (data / "spacetime_axial.png").exists()
    # the page regenerates from the compact data alone
    shutil.rmtree(out)
    page.unlink()
    q = subprocess.run(_cli(*rep, "--no-collect"), env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode == 0 and page.read_text() == text


def test_mixing_contrast_of_presegregated_runs():
    """T against U: the late S_a of each seed over the revolutions both reached, which mixes
    faster, and the difference in standard errors; a seed that ran longer is cut to the
    common length."""
    from jaxgran import report

    def run(rate, seed, revs=100.0):
        t = np.arange(0, revs + 1e-9, 0.1)
        return dict(series=dict(revolutions=t, S_a=np.exp(-rate * t) + 0.002 * seed))

    by = {"T": [run(0.005, 0), run(0.005, 1, revs=120.0)], "U": [run(0.006, 0), run(0.006, 1)]}
    mix = report.mixing_contrast(by)
    assert mix["window"] == (95.0, 100.0)
    want_T = np.exp(-0.005 * np.arange(95.1, 100.01, 0.1)).mean()
    assert mix["S_a"]["T"][0] == pytest.approx(want_T, rel=1e-6)
    assert mix["diff"] > 0 and mix["sigma"] > 10          # T holds more S_a: U mixes faster
    by["U"] = by["U"][:1]
    assert report.mixing_contrast(by)["sigma"] is None    # one seed: no error bar claimed
    assert report.mixing_contrast({"T": by["T"]}) is None


def test_size_section_counts_bands_at_the_common_horizon_and_writes_the_figure(tmp_path):
    """E at three sizes: each row's band count is the median over the 10 revolutions before the
    horizon every run reached (the shortest run), the wavelength L/bands in units of D, and the
    page's sentence quotes the same numbers; the figure is written."""
    from jaxgran import report

    def run(rid, D, L, n, revs, bands_of_t, sr_peak):
        t = np.arange(0, revs + 1e-9, 0.1)
        b = np.array([bands_of_t(x) for x in t], float)
        sa = np.where(b >= 2, 0.5, 0.11)           # banded once the count reaches 2
        sr = sr_peak * np.exp(-((t - 8) / 4) ** 2)    # a core that forms and decays: class T
        cfg = dict(scene=dict(D=D, L=L, omega=0.2, dt=0.005), initial=dict(arrangement="mixed"))
        return dict(meta=dict(run=rid, seed=0, config=cfg, n=n, revolutions=revs, wall_s=60.0),
                    series=dict(revolutions=t, bands=b, S_a=sa, S_a_mixed=np.full_like(t, 0.11), S_r=sr,
                                S_r_mixed=np.zeros_like(t)),
                    spacetime=dict(axial=np.random.default_rng(0).random((t.size, 8))))

    by = {"E": [run("E", 15.0, 60.0, 2350, 150.0, lambda x: 0 if x < 20 else 4, 0.1)]}
    sizes = {"E_full": [run("E_full", 30.0, 120.0, 18800, 60.0, lambda x: 0 if x < 30 else 6, 0.2)],
             "E_halfL": [run("E_halfL", 30.0, 60.0, 9400, 80.0, lambda x: 0 if x < 25 else 3, 0.2)]}
    rows = {r["id"]: r for r in report.size_rows(by, sizes)}
    assert set(rows) == {"E", "E_halfL", "E_full"}
    assert all(r["horizon"] == pytest.approx(60.0) for r in rows.values())
    assert rows["E"]["bands_horizon"] == [4.0] and rows["E_full"]["bands_horizon"] == [6.0]
    assert rows["E_full"]["wavelength"][0] == pytest.approx(120 / 6 / 30)
    assert rows["E_halfL"]["outcomes"][0]["onset"] == pytest.approx(25.0, abs=1.0)   # the 2-revolution smoothing
    assert rows["E"]["outcomes"][0]["radial"] == "T"
    fig = report.fig_sizes(by, sizes, tmp_path / "sizes.png")
    assert fig.stat().st_size > 10_000
    text = "\n".join(report.size_section(by, sizes, "sizes.png"))
    assert "held 6.0 at revolution 60 (twin: 4.0)" in text and "bands at rev 60" in text
    assert "from revolution 30" in text
    assert report.size_section(by, {}, None) == []    # no larger drum: no section
    assert report.size_rows({}, {}) == []


def test_the_committed_results_page_is_what_its_committed_data_say(tmp_path, monkeypatch):
    """docs/reproduction.md regenerates, word for word, from docs/reproduction/ (and the
    wall-reading and earlier-wall data it quotes): no sentence on it is hand-written."""
    from jaxgran import report
    docs = tmp_path / "docs"
    docs.mkdir()
    for d in ("reproduction", "wall_readings", "reproduction_spheres"):
        shutil.copytree(ROOT / "docs" / d, docs / d)
    monkeypatch.chdir(tmp_path)
    report.write_page(Path("docs/reproduction"), Path("docs/reproduction.md"), experiments=ROOT / "experiments")
    assert (docs / "reproduction.md").read_text() == (ROOT / "docs" / "reproduction.md").read_text()


def test_until_decided_goes_on_in_stages_to_the_paper_length_and_is_then_skipped(experiments, tmp_path, capsys):
    """--until-decided: a job not decided at its configured revolutions goes on in stages; at the
    paper's revolutions (here a table whose E ran 0.16) it stops, decided as it stands, its reading
    in decided.json; the same command again runs nothing.  --twin froude uses <RUN>_small_froude."""
    import csv
    import json
    rows = list(csv.DictReader(open(experiments / "table1.csv")))
    for r in rows:
        if r["id"] == "E":
            r["revolutions"] = "0.16"
    with open(experiments / "table1.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (experiments / "E_small_froude.toml").write_text(TWIN.format(id="E", ks=500.0).replace(
        "[initial]", "[initial]").replace("D = 8.0", "D = 8.0\nomega = 0.2828427125"))
    out = tmp_path / "jobs"
    res = R.run_job("E", 0, out, progress=False, experiments=experiments, until_decided=True, twin="froude")
    assert res["revolutions"] == pytest.approx(0.16, abs=1e-3) and res["decided"]
    rd = json.loads((out / "E_froude" / "s0" / "decided.json").read_text())
    assert rd["decided"] and "paper's 0.16" in rd["why"] and rd["paper_revolutions"] == 0.16
    log = capsys.readouterr().out
    assert "running from 0.1 to 0.16" in log
    again = R.run_job("E", 0, out, progress=False, experiments=experiments, until_decided=True, twin="froude")
    assert again["status"] == "done"
    # a cap that the last step rounds below (0.3 revolutions of this drum end a little short of 0.3)
    capped = R.run_job("E", 1, out, cap=0.13, progress=False, experiments=experiments, until_decided=True)
    assert capped["revolutions"] == pytest.approx(0.13, abs=1e-3) and not capped["decided"]
    with pytest.raises(ConfigError, match="--twin 'half' is not allowed"):
        R.jobs(["E"], experiments=experiments, twin="half")


def test_collect_never_replaces_a_result_by_a_shorter_or_different_run(experiments, tmp_path):
    """The README's report step after a short trial run must not overwrite the committed,
    longer result of the same name: one line says so; --force replaces it and says what."""
    import json
    from jaxgran import report
    long_out, short_out, other_out, data = (tmp_path / n for n in ("long", "short", "other", "data"))
    R.run_job("E", 0, long_out, progress=False, experiments=experiments)
    R.run_job("E", 0, short_out, cap=0.04, progress=False, experiments=experiments)
    R.run_job("E", 0, other_out, cap=0.1, progress=False, experiments=experiments, sets=("params.gamma_n=4.0",))
    lines = []
    report.collect(long_out, data, log=lines.append)
    before = (data / "E_s0.npz").read_bytes()
    report.collect(short_out, data, log=lines.append)
    assert (data / "E_s0.npz").read_bytes() == before
    assert "kept" in lines[-1] and "a shorter run" in lines[-1] and "--force" in lines[-1]
    report.collect(other_out, data, log=lines.append)
    assert (data / "E_s0.npz").read_bytes() == before and "another configuration (params.gamma_n" in lines[-1]
    report.collect(short_out, data, force=True, log=lines.append)
    assert "replaced" in lines[-1] and json.loads((data / "index.json").read_text())["E_s0"]["revolutions"] < 0.05
    assert not list(data.glob("*.tmp*"))


def test_a_result_collected_by_an_earlier_version_is_the_same_run_as_its_job_resumed_by_a_later_one():
    """A job collected in an earlier version's keys (``scene.tangential = "paper"``, no cohesion
    table: as P_froude_s0 was collected in session 13, from a job started at 6b8f99d) and resumed by
    today's code (``scene.history = "spring"``, a zero cohesion table) is one run: collecting it
    extends the result.  A real change of sub-model is still another configuration."""
    import copy
    import json
    from jaxgran import report
    entry = json.loads((ROOT / "docs" / "reproduction" / "index.json").read_text())["P_froude_s0"]
    new = copy.deepcopy(entry["config"])
    assert new["scene"]["history"] == "spring" and new["params"]["cohesion"] == {"ss": 0.0, "sb": 0.0, "bb": 0.0}
    cfg = copy.deepcopy(new)                      # the same run in the keys of 6b8f99d
    cfg["scene"]["tangential"] = cfg["scene"].pop("history").replace("spring", "paper")
    cfg["params"].pop("cohesion")
    old = dict(entry, config=cfg)
    assert report.replaces(old, new, old["revolutions"] + 5) is None
    other = copy.deepcopy(new)
    other["scene"]["history"] = "lammps"
    assert "another configuration (scene.history = 'spring' there, 'lammps' in the run" in \
        report.replaces(old, other, old["revolutions"] + 5)
    assert "a shorter run" in report.replaces(old, new, old["revolutions"] - 5)


def test_the_report_reads_damaged_or_odd_data_folders_in_one_line(tmp_path, capsys):
    """A truncated index.json or compact .npz, a stray folder under --out, and a page written
    outside the data's folder: one line or the right result, no traceback."""
    from jaxgran import report
    from jaxgran.cli import main
    data = tmp_path / "data"
    shutil.copytree(ROOT / "docs" / "reproduction", data, ignore=shutil.ignore_patterns("*.png", "sizes"))
    # a page outside the data's folder: its figure links go up and across
    page = tmp_path / "elsewhere" / "page.md"
    page.parent.mkdir()
    assert main(["reproduce", "--report", "--no-collect", "--data", str(data), "--page", str(page)]) == 0
    assert "](../data/bands_log.png)" in page.read_text()
    capsys.readouterr()
    npz = data / "H_s0.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    assert main(["reproduce", "--report", "--no-collect", "--data", str(data), "--page", str(page)]) == 2
    err = capsys.readouterr().err
    assert "H_s0.npz: a compact result that index.json lists cannot be read" in err and err.count("\n") == 1
    (data / "index.json").write_text('{"E_s0": ')
    assert main(["reproduce", "--report", "--no-collect", "--data", str(data), "--page", str(page)]) == 2
    err = capsys.readouterr().err
    assert "not a readable index" in err and err.count("\n") == 1
    jobs = tmp_path / "jobs" / "E" / "scratch"
    jobs.mkdir(parents=True)
    (jobs / "run.h5").write_bytes(b"")
    lines = []
    report.collect(tmp_path / "jobs", tmp_path / "fresh", log=lines.append)
    assert lines == [f"jaxgran report: skipped {jobs}: not a job folder (expected <RUN>/s<seed>/)"]


def test_native_threads_that_are_not_a_number_are_one_line(tmp_path):
    env = dict(os.environ, JAXGRAN_NATIVE_THREADS="abc", JAX_PLATFORMS="cpu")
    cfg = tmp_path / "c.toml"
    cfg.write_text(TWIN.format(id="E", ks=500.0).replace("revolutions = 0.1", "revolutions = 0.02"))
    q = subprocess.run(_cli("run", str(cfg), "--out", str(tmp_path / "r"), "--quiet"), env=env, capture_output=True,
                       text=True, timeout=600)
    assert q.returncode == 2 and "JAXGRAN_NATIVE_THREADS = 'abc' is not allowed" in q.stderr
    assert "Traceback" not in q.stderr


def test_the_twin_rule_is_chosen_by_the_claims_only_where_they_tell_the_twins_apart():
    from jaxgran.report import twin_rule
    rows = [dict(kind="fixed Ω", speed=0.5), dict(kind="Froude-matched (Ω × √2)", speed=0.7)]
    close = twin_rule({"fixed Ω": [11, 12], "Froude-matched (Ω × √2)": [15, 16]}, rows)
    assert "do not tell the two twins apart" in close and "chosen by the physics" in close
    assert "0.70 against 0.50" in close
    # a clear difference decides by the claims, whichever way it goes
    clear = twin_rule({"fixed Ω": [12, 12], "Froude-matched (Ω × √2)": [10, 16]}, rows)
    assert "do not tell" not in clear and "**fixed Ω** is the twin" in clear
    clear = twin_rule({"fixed Ω": [8, 12], "Froude-matched (Ω × √2)": [16, 16]}, rows)
    assert "**Froude-matched (Ω × √2)** is the twin" in clear
    from jaxgran.report import FROUDE, twin_choice
    assert twin_choice({"fixed Ω": [11, 12], FROUDE: [15, 16]}) == FROUDE


def test_each_row_is_judged_on_the_chosen_twin_once_two_of_its_seeds_are_read(monkeypatch):
    """With the Froude-matched twin chosen, a row moves to it once two of its Froude-matched runs
    are read (complete, or 150 revolutions into a longer job); until then it stays on its fixed-Omega
    runs, and the chosen twin's runs not judged are listed apart, never read; with the
    fixed-Omega twin chosen nothing moves.  Runs still in their first stage are not read on either twin."""
    from jaxgran import report

    def run(rid, seed, rev, complete=True):
        return dict(meta=dict(run=rid, seed=seed, revolutions=rev, complete=complete))

    by = {"B": [run("B", 0, 150)], "B_froude": [run("B_froude", 0, 150), run("B_froude", 1, 150)],
          "H": [run("H", 0, 60)], "H_froude": [run("H_froude", 0, 20, complete=False)],
          "E": [run("E", s, 150) for s in range(3)],
          "E_froude": [run("E_froude", 0, 150), run("E_froude", 1, 160, complete=False),
                       run("E_froude", 2, 25, complete=False)],
          "D": [run("D", 0, 60), run("D", 1, 5, complete=False)]}
    monkeypatch.setattr(report, "chosen_twin", lambda by: report.FROUDE)
    runs, twin, running = report.judged(by)
    seeds = {rid: [(r["meta"]["run"], r["meta"]["seed"]) for r in rs] for rid, rs in runs.items()}
    assert seeds == {"B": [("B_froude", 0), ("B_froude", 1)], "H": [("H", 0)],
                     "E": [("E_froude", 0), ("E_froude", 1)], "D": [("D", 0)]}
    assert twin == {"B": report.FROUDE, "E": report.FROUDE, "H": report.FIXED, "D": report.FIXED}
    assert sorted((r["meta"]["run"], r["meta"]["seed"]) for r in running) == [("E_froude", 2), ("H_froude", 0)]
    # G is E's seed 2: its row shows the Froude-matched seed still running, not its fixed-Omega run
    assert [r["meta"]["seed"] for r in report.running_of("G", running)] == [2]
    assert report.running_of("F", running) == [] and report.running_of("B", running) == []
    by["H_froude"][0]["meta"].update(revolutions=106, complete=True)   # read, but the row's only Froude seed
    assert report.judged(by)[1]["H"] == report.FIXED and report.running_of("H", report.judged(by)[2]) == []
    by["B_froude"] = by["B_froude"][:1]                   # one Froude seed read: B stays on fixed Omega
    assert report.judged(by)[1]["B"] == report.FIXED
    monkeypatch.setattr(report, "chosen_twin", lambda by: report.FIXED)
    runs, twin, running = report.judged(by)
    assert set(twin.values()) == {report.FIXED} and running == []
    assert [r["meta"]["run"] for r in runs["E"]] == ["E"] * 3


def test_a_runs_reading_at_the_scaling_horizon_does_not_change_as_the_run_goes_on():
    """The scaling section reads both twins of a row over a common horizon (150 revolutions).  A run
    that went on past it is read against the banded null of its state at the horizon (kept by collect),
    so its class there is the class of the same run stopped at the horizon: J's Froude-matched seed 0,
    run to 600 revolutions (committed), read I at 150 against its last state's null and T as it stood
    at 150 (and at 355), which flipped the study's twin rule."""
    from jaxgran import report
    runs = report.load(ROOT / "docs" / "reproduction")
    full = runs["J_froude_s0"]
    assert full["meta"]["revolutions"] > report.SCALING_HORIZON + 100 and "horizon_position" in full
    rev = np.asarray(full["series"]["revolutions"])
    keep = rev <= float(full["horizon_revolutions"]) + 1e-9
    stopped = dict(meta=dict(full["meta"], revolutions=float(rev[keep][-1]), complete=True),   # a job of 150
                   series={k: np.asarray(v)[keep] for k, v in full["series"].items()},
                   spacetime={k: np.asarray(v)[keep] for k, v in full["spacetime"].items()},
                   final_position=full["horizon_position"], diameter=full["diameter"], species=full["species"])

    def at_horizon(run):
        rs = dict(runs, J_froude_s0=run)
        rows = report.scaling_rows(report.by_run(rs))
        return [(r["radial"], r["bands"]) for r in rows if r["run"] == "J" and r["kind"] == report.FROUDE and r["seed"] == 0]

    assert at_horizon(full) == at_horizon(stopped) != []
