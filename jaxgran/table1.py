"""The paper's Table I: its 22 runs (``experiments/table1.csv``), the repeats among them and
the folder of their laptop-scale twins (``experiments/<RUN>_small.toml``).  Read by
:mod:`jaxgran.reproduce` (the jobs) and :mod:`jaxgran.report` (the results page)."""
from __future__ import annotations

import csv
from pathlib import Path

from .errors import ConfigError

HERE = Path(__file__).resolve().parent
# the twins' configurations: ./experiments of a checkout, else the one beside the package
# (absolute: a later chdir must not move it)
EXPERIMENTS = (Path("experiments").resolve() if Path("experiments/table1.csv").is_file()
               else HERE.parent / "experiments")
REPEATS = {"F": ("E", 1), "G": ("E", 2), "N": ("M", 1)}   # Table I repeats: (parent, seed)
# the claim-deciding runs first (issue order: E and its repeats, M, H, T, U, Q), then the rest
PRIORITY = ["E", "M", "H", "T", "U", "Q"]


def table1(path=None):
    """Table I as a list of dicts (experiments/table1.csv)."""
    path = Path(path) if path else Path(EXPERIMENTS) / "table1.csv"
    with open(path) as f:
        return list(csv.DictReader(f))


# the twin's scaling rules: 'fixed' keeps the paper's Omega at D/2 (so Fr = Omega^2 D / 2g halves),
# 'froude' multiplies Omega by sqrt 2 so that Fr is the paper's (experiments/make_configs.py)
TWINS = {"fixed": "", "froude": "_froude"}


def twin_config(run_id: str, experiments=None, twin="fixed"):
    if twin not in TWINS:
        raise ConfigError(f"--twin {twin!r} is not allowed: expected one of {', '.join(TWINS)}")
    p = Path(experiments or EXPERIMENTS) / f"{run_id}_small{TWINS[twin]}.toml"
    if not p.is_file():
        raise ConfigError(f"run {run_id!r}: no twin configuration {p} (runs are A-V of Table I)")
    return p


def job_name(run_id: str, twin="fixed") -> str:
    """The folder name of a twin's jobs: ``E`` for the fixed-Omega twin, ``E_froude`` for the other."""
    return f"{run_id}{TWINS[twin]}"


def row_of(job: str, seed: int, table=None) -> dict:
    """The Table I row a job reproduces: a folder name (``E``, ``E_froude``) and a seed, the
    repeats mapped to their own rows (E seed 1 is F); seeds beyond the repeats are the parent's."""
    rows = {r["id"]: r for r in (table or table1())}
    base = job.split("_")[0]
    inv = {v: k for k, v in REPEATS.items()}
    return rows[inv.get((base, int(seed)), base)]
