"""Write one TOML per run of the paper's Table I, and a scaled-down twin of each.

    python experiments/make_configs.py [path/to/table1.csv]

``experiments/table1.csv`` is the paper's Table I as data (runs A-V: geometry, fill,
N, b, Omega, initial state, coefficients, revolutions, radial and axial outcome).

Paper-size runs keep D, L, fill, N, b, Omega, k_n, k_s and the initial arrangement of
Table I.  Readings: gamma_s_all = 10 sets gamma_s = 10 and mu = 0.5 for every pair
(MODEL.md: the mu ratio equals the gamma_s ratio); k_n = 2000 scales dt by
sqrt(1000/k_n) so the collision time stays the same number of steps; repeats (F, G of E;
N of M) differ only in the seed.  Twins halve D and L and hold exactly N / 8 of Table I's
particles (same L/D; T and U have 16,800 particles at L = 180, an effective fill of about
0.18, which N / 8 keeps), and run the revolutions their row's claim needs
(``TWIN_REVOLUTIONS``): 150 where axial bands must form and coarsen, 400 for E and M
(coarsening against log time), 200 for their repeats and the presegregated starts, 60
where the claim is radial segregation without bands (high fill).  Every config states
its wall reading in ``[wall]`` (docs/model.md, "Wall readings").

``X_small_froude.toml`` is the Froude-matched twin (issue 32): the same twin with Omega x sqrt 2,
so that Fr = Omega^2 D / 2g equals the paper's at half its diameter (the fixed-Omega twin halves
Fr: its Omega = 0.1 rows run at Fr 0.015-0.02, below every run of the paper).  The same number of
revolutions; dt unchanged (the collision time does not depend on Omega), so a revolution costs
1/sqrt 2 of the fixed-Omega twin's steps.
"""
import csv
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_TABLE = HERE / "table1.csv"
# revolutions of each twin: what its row's claim needs (docs/reproduction.md)
# (issue #19: bands rows at least 150, E and M at least 400 for coarsening against log time,
# presegregated rows at least 200)
TWIN_REVOLUTIONS = {**{r: 150.0 for r in "ABCJKLPQRS"}, **{r: 200.0 for r in "FGN"}, **{r: 400.0 for r in "EM"},
                    **{r: 200.0 for r in "TUV"}, **{r: 60.0 for r in "DHIO"}}


FROUDE = math.sqrt(2.0)


def toml(row, small, froude=False):
    D, L = float(row["D"]), float(row["L"])
    k_n = float(row["k_n"])
    dt = 0.005 * math.sqrt(1000.0 / k_n)
    seed = {"": 0}.get(row["repeat_of"], None)
    if seed is None:   # a repeat: seed from its position among the repeats of the same run
        seed = 1 + "FGN".index(row["id"]) % 2 if row["id"] in "FGN" else 1
    n = int(row["N"])
    rev = float(row["revolutions"])
    if small:
        D, L, n, rev = D / 2, L / 2, int(round(n / 8)), TWIN_REVOLUTIONS[row["id"]]
    omega = float(row["omega"]) * (FROUDE if froude else 1.0)
    lines = [f"# Table I run {row['id']}" + (f" (scaled-down twin: D/2, L/2, N/8, {rev:g} revolutions)" if small else
                                              f" at the paper's size ({row['revolutions']} revolutions)"),
             *([f"# Froude-matched: Omega = {float(row['omega'])} x sqrt 2, so that Omega^2 D / 2g is the paper's"]
               if froude else []),
             f"# paper's outcome: radial {row['radial'] or 'none'}, axial bands {row['axial_bands']}",
             "[scene]", f"D = {D}", f"L = {L}", 'ends = "caps"', f"b = {float(row['b'])}",
             f"omega = {omega:.10g}", f"dt = {dt:.6g}", 'dtype = "float32"']
    no_spring = float(row["k_s"]) == 0
    if no_spring:
        # the wall keeps its restoring spring (below), so the history sub-model is on; with k_s = 0
        # the pairs' spring exerts nothing
        lines.append('history = "spring"')
    lines += ["",
             "[params]", f"k_n = {k_n}", f"k_s = {float(row['k_s'])}"]
    if row["gamma_s_all"]:
        g = float(row["gamma_s_all"])
        lines += [f"gamma_s = {g}", "mu = 0.5"]
    lines += ["", "[wall]", "# the wall reading chosen by the wall-reading study (docs/model.md, 'Wall readings')",
              'type = "smooth"', 'coefficients = "own"']
    if no_spring:
        lines += ["# no restoring spring between particles (Table I: k_s = 0), but the wall keeps its own:",
                  "# the reading under which the bed tumbles, inverts and forms bands (docs/model.md)",
                  'spring = "own"', "own_k_s = 500.0"]
    else:
        lines += ['spring = "pairs"']
    lines += ["", "[initial]", f"fill = {float(row['fill'])}", f"N = {n}",
              f'arrangement = "{row["initial"]}"', f"seed = {seed}", "",
              "[run]", f"revolutions = {rev}", "measure_every = 0.1",
              f"snapshot_every = {2.0 if small else 10.0}", f"checkpoint_every = {1.0 if small else 2.0}",
              f'name = "{row["id"]}{"_small" if small else ""}{"_froude" if froude else ""}"', ""]
    return "\n".join(lines)


def main(table=DEFAULT_TABLE):
    rows = list(csv.DictReader(open(table)))
    for row in rows:
        for small in (False, True):
            name = f"{row['id']}{'_small' if small else ''}.toml"
            (HERE / name).write_text(toml(row, small))
        (HERE / f"{row['id']}_small_froude.toml").write_text(toml(row, True, froude=True))
    print(f"wrote {3 * len(rows)} configurations to {HERE}")


if __name__ == "__main__":
    main(*(sys.argv[1:2]))
