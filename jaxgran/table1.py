"""The paper's Table I: its 22 runs (``experiments/table1.csv``), the repeats among them and
the folder of their laptop-scale twins (``experiments/<RUN>_small.toml``).  Read by
:mod:`jaxgran.reproduce` (the jobs) and :mod:`jaxgran.report` (the results page)."""
from __future__ import annotations

import csv
from pathlib import Path

from .errors import ConfigError

HERE = Path(__file__).resolve().parent
# the twins' configurations: ./experiments of a checkout, else the one beside the package
EXPERIMENTS = Path("experiments") if Path("experiments/table1.csv").is_file() else HERE.parent / "experiments"
REPEATS = {"F": ("E", 1), "G": ("E", 2), "N": ("M", 1)}   # Table I repeats: (parent, seed)
# the claim-deciding runs first (issue order: E and its repeats, M, H, T, U, Q), then the rest
PRIORITY = ["E", "M", "H", "T", "U", "Q"]


def table1(path=None):
    """Table I as a list of dicts (experiments/table1.csv)."""
    path = Path(path) if path else Path(EXPERIMENTS) / "table1.csv"
    with open(path) as f:
        return list(csv.DictReader(f))


def twin_config(run_id: str, experiments=None):
    p = Path(experiments or EXPERIMENTS) / f"{run_id}_small.toml"
    if not p.is_file():
        raise ConfigError(f"run {run_id!r}: no twin configuration {p} (runs are A-V of Table I)")
    return p
