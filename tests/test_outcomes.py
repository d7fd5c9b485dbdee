"""The outcome rules (jaxgran.outcomes) on constructed series with known classes."""
import numpy as np
import pytest

from jaxgran import outcomes as O


def series(sr, sa=None, bands=None, rev_max=100.0, noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    rev = np.linspace(0, rev_max, 1001)
    s = dict(revolutions=rev, S_r=sr(rev) + rng.normal(0, noise, rev.size),
             S_r_mixed=rng.normal(0, noise, rev.size))
    s["S_a"] = (sa(rev) if sa else np.zeros_like(rev)) + 0.12 + rng.normal(0, 0.01, rev.size)
    s["S_a_mixed"] = 0.12 + rng.normal(0, 0.01, rev.size)
    s["bands"] = bands(rev) if bands else np.zeros_like(rev)
    return s


@pytest.mark.parametrize("sr, want", [
    (lambda r: 0.15 * (1 - np.exp(-r / 5)), "P"),                          # core forms, stays
    (lambda r: 0.15 * np.exp(-((r - 15) / 8) ** 2), "T"),                  # peaks at 15, decays
    (lambda r: 0.1 * np.exp(-((r - 10) / 5) ** 2) - 0.1 * (r > 40), "I"),  # inverted once bands form
    (lambda r: 0.0 * r, "none"),
])
def test_radial_class(sr, want):
    assert O.radial_class(series(sr))["radial"] == want


def test_radial_class_is_judged_against_the_noise():
    # a 'peak' of 0.015 is below the floor; a mixed level that scatters widely raises the threshold
    out = O.radial_class(series(lambda r: 0.015 * np.exp(-((r - 15) / 8) ** 2), noise=0.02))
    assert out["radial"] == "none" and out["threshold"] >= 0.02
    s = series(lambda r: 0.05 * np.exp(-((r - 15) / 8) ** 2), noise=0.01)
    s["S_r_mixed"] = s["S_r_mixed"] + 0.03 * np.sin(s["revolutions"] / 3)   # slow scatter of a mixed bed
    out = O.radial_class(s)
    assert out["radial"] == "none" and out["threshold"] > 0.05


def test_band_onset_counts_and_label():
    sa = lambda r: 0.5 * (r > 40)
    bands = lambda r: np.where(r > 40, np.where(r < 70, 7, 4), 0)
    out = O.band_outcome(series(lambda r: 0 * r, sa, bands))
    assert out["onset"] == pytest.approx(40.0, abs=1.5)
    assert (out["bands_onset"], out["bands_end"]) == (7, 4)
    assert O.band_label(out) == "7->4"


def test_no_bands_in_a_mixed_bed_and_a_transient_excursion_is_not_an_onset():
    sa = lambda r: 0.3 * ((r > 20) & (r < 22))          # 2 revolutions above, not 5
    out = O.band_outcome(series(lambda r: 0 * r, sa, lambda r: 2 * ((r > 20) & (r < 22))))
    assert out["onset"] is None and O.band_label(out) == "none"


def test_presegregated_start_that_mixes_and_one_that_keeps_its_bands():
    keep = O.band_outcome(series(lambda r: 0 * r, lambda r: 0.8 + 0 * r, lambda r: 2 + 0 * r), presegregated=True)
    assert keep["onset"] == 0.0 and O.band_label(keep) == "2"
    mix = O.band_outcome(series(lambda r: 0 * r, lambda r: 0.8 * np.exp(-r / 10), lambda r: np.where(r < 30, 2, 0)),
                         presegregated=True)
    assert O.band_label(mix) == "none"


# --- the paper's reading (issue 32): established counts, end zones, banded null, decided --------

def _spacetime(rev, pattern, nq=24, seed=0):
    """An axial space-time array from ``pattern(rev) -> list of (z0, z1, big fraction)`` over a
    mixed background of 0.5, plus a little noise."""
    rng = np.random.default_rng(seed)
    st = np.full((len(rev), nq), 0.5)
    for i, r in enumerate(rev):
        for a, b, phi in pattern(r):
            st[i, a:b] = phi
    return st + rng.normal(0, 0.02, st.shape)


def _k_like(rev):
    """Bands that appear one after another (1 -> 3 -> 5 -> 7 over revolutions 20-30), hold 7,
    then a small band between two big ones disperses (two big bands merge) at revolution 80."""
    bands = [(2, 5, 0.9), (5, 8, 0.1), (8, 11, 0.9), (11, 14, 0.1), (14, 17, 0.9), (17, 20, 0.1), (20, 22, 0.9)]
    if rev < 20:
        return []
    n = 7 if rev >= 30 else 1 + 2 * int((rev - 20) / 3.5)
    out = bands[:n]
    if rev >= 80:
        out = [b for b in out if b != (11, 14, 0.1)] + [(11, 14, 0.9)]
    return out


def test_the_initial_count_is_the_established_pattern_not_the_count_while_bands_form():
    s = series(lambda r: 0 * r, lambda r: 0.5 * (r > 20), lambda r: 0 * r, rev_max=150)
    st = _spacetime(s["revolutions"], _k_like)
    s["bands"] = np.array([O.count_bands(row) for row in st], float)
    h = O.band_history(s, st, L=60.0)
    assert (h["initial"], h["final"], h["coarsened"]) == (7, 5, True)
    ev = h["events"][-1]
    assert ev["kind"] == "two big bands merged" and ev["band"] == "small"
    assert ev["revolution"] == pytest.approx(80, abs=6) and ev["z"] == pytest.approx(31.25, abs=3)
    # the previous rule took the count in the 5 revolutions after onset, while bands still formed
    old = O.band_outcome(s)
    assert old["bands_onset"] < h["initial"]


def test_an_end_band_that_vanishes_is_named_so():
    rev = np.linspace(0, 100, 1001)                     # the revolutions of series(rev_max=100)
    pat = lambda r: [(0, 5, 0.1), (5, 12, 0.9), (12, 17, 0.1), (17, 24, 0.9)] if r < 50 else \
        [(0, 12, 0.9), (12, 17, 0.1), (17, 24, 0.9)]                                  # noqa: E731
    st = _spacetime(rev, pat)
    s = series(lambda r: 0 * r, lambda r: 0.5 + 0 * r, rev_max=100)
    h = O.band_history(s, st, L=60.0)
    assert (h["initial"], h["final"]) == (4, 3)
    assert [e["kind"] for e in h["events"]] == ["end band vanished"]
    assert h["events"][0]["band"] == "small" and h["events"][0]["z"] < 15


def test_end_zones_are_not_counted_as_bands_and_are_measured():
    rev = np.linspace(0, 60, 1001)
    # an H-like bed: small-rich slices at both caps, an interior that stays near its mixed level
    st = _spacetime(rev, lambda r: [(0, 2, 0.2), (22, 24, 0.2), (2, 22, 0.55), (9, 15, 0.72)])
    raw = [O.count_bands(row) for row in st]
    assert np.median(raw) == 3            # the whole drum's count sees two end "bands" and a big middle
    assert np.median(O.interior_band_counts(st)) <= 1
    z = O.end_zones(rev, st)
    assert z["excess_low"] == pytest.approx(0.2 - 0.601, abs=0.03) and z["excess_high"] == pytest.approx(0.2 - 0.601, abs=0.03)


def _bed(n=6000, banded=False, radial=0.0, L=60.0, seed=0):
    """Particles in a half-full cylinder section: species by axial half when ``banded`` (big on
    the left) with the big half's bed standing higher (a fuller, coarser band: larger r for
    every particle there), ``radial`` > 0 putting big particles outward within each slice."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0, L, n)
    big = (z < L / 2) if banded else rng.random(n) < 0.5
    r = np.sqrt(rng.uniform(0, 1, n)) * np.where(z < L / 2, 7.0, 6.0) if banded else np.sqrt(rng.uniform(0, 1, n)) * 7
    r = r * (1 + radial * np.where(big, 1, -1))
    th = rng.uniform(np.pi, 2 * np.pi, n)
    pos = np.c_[r * np.cos(th), r * np.sin(th), z]
    sp = big.astype(int)
    return pos, sp, np.where(big, 2.0, 1.1)


def test_the_banded_null_keeps_what_the_bands_alone_give():
    pos, sp, d = _bed(banded=True)
    sr = O.radial_segregation_of(pos, sp, d)
    mean, sd, n = O.banded_null(pos, sp, d, 60.0)
    assert sr > 0.05                                    # the bands alone move S_r (here: bigs outward)
    assert mean == pytest.approx(sr, abs=3 * sd / np.sqrt(n) + 0.01)
    pos, sp, d = _bed(banded=False, radial=0.1)
    mean, sd, n = O.banded_null(pos, sp, d, 60.0)
    assert abs(mean) < 0.02 and O.radial_segregation_of(pos, sp, d) > 0.1


def test_a_run_at_its_banded_null_is_not_inverted():
    s = series(lambda r: -0.06 + 0 * r, rev_max=200)    # S_r at what its bands give, no radial order
    assert O.radial_class(s)["radial"] == "I"             # the whole-drum reading calls it inverted
    r = O.radial_reading(s, null=(-0.056, 0.01, 16))
    assert r["radial"] == "none"
    r = O.radial_reading(series(lambda r: -0.12 + 0 * r, rev_max=200), null=(-0.056, 0.01, 16))
    assert r["radial"] == "I"                             # beyond the bands' share it is


def test_decided_rules():
    rev = np.linspace(0, 200, 1001)
    st = _spacetime(rev, lambda r: [(2, 8, 0.9), (8, 14, 0.1), (14, 20, 0.9)] if r > 15 else [])
    s = series(lambda r: 0.12 * np.exp(-((r - 10) / 5) ** 2), lambda r: 0.5 * (r > 15), rev_max=200)
    d = O.decided(s, st, 60.0, paper_revolutions=2000)
    assert d["decided"], d["why"]
    # the same bands, but the last change at revolution 150 of 200: not decided
    st2 = _spacetime(rev, lambda r: ([(2, 8, 0.9), (8, 14, 0.1), (14, 20, 0.9)] if r < 150 else
                                     [(2, 8, 0.9), (8, 20, 0.1)]) if r > 15 else [])
    d2 = O.decided(s, st2, 60.0, paper_revolutions=2000)
    assert not d2["decided"] and not d2["bands"] and "holds only since" in d2["why"]
    # S_r still falling steadily: the trend would cross into I before the paper's length
    s3 = series(lambda r: 0.15 * (1 - np.exp(-r / 5)) - 0.0008 * r, lambda r: 0.5 * (r > 15), rev_max=200,
                noise=0.003)
    d3 = O.decided(s3, st, 60.0, paper_revolutions=2000)
    assert not d3["radial"] and "trend" in d3["why"]
    # the paper's length reached: decided as it stands
    assert O.decided(s3, st2, 60.0, paper_revolutions=200)["decided"]


def test_the_new_rules_on_the_committed_runs():
    """K's coarsening, H's end zones and T's bands, read from the committed compact results."""
    import json
    from pathlib import Path
    data = Path(__file__).resolve().parents[1] / "docs" / "reproduction"
    index = json.loads((data / "index.json").read_text())

    def load(key):
        z = np.load(data / f"{key}.npz")
        s = {k[7:]: z[k] for k in z.files if k.startswith("series_")}
        return s, z["spacetime_axial"].astype(float), index[key]["config"]["scene"]["L"], z

    s, st, L, _ = load("K_s0")
    h = O.band_history(s, st, L)
    assert h["coarsened"] and h["initial"] > h["final"]
    assert any(e["kind"] == "two big bands merged" for e in h["events"])
    old = O.band_outcome(s)
    assert not old["bands_end"] < old["bands_onset"]          # the onset-count rule saw no coarsening
    s, st, L, _ = load("H_s0")
    assert O.band_history(s, st, L)["final"] < 2 and O.band_outcome(s)["bands_end"] == 3
    ends = O.end_zones(s["revolutions"], st)
    assert ends["excess_low"] < -0.2 and ends["excess_high"] < -0.2       # small-rich end zones
    assert abs(ends["start_excess_low"]) < 0.1 and abs(ends["start_excess_high"]) < 0.1
    s, st, L, z = load("V_s0")
    null = O.banded_null(z["final_position"], z["species"], z["diameter"], L)
    assert O.radial_class(s)["radial"] == "I" and O.radial_reading(s, null)["radial"] != "I"


def test_a_short_run_without_bands_is_not_called_band_free():
    s = series(lambda r: 0.2 * (1 - np.exp(-r / 5)), rev_max=60)
    st = _spacetime(s["revolutions"], lambda r: [])
    d = O.decided(s, st, 60.0, paper_revolutions=500)
    assert not d["bands"] and "band-free" in d["why"]
    s = series(lambda r: 0.2 * (1 - np.exp(-r / 5)), rev_max=150)
    assert O.decided(s, _spacetime(s["revolutions"], lambda r: []), 60.0, paper_revolutions=500)["decided"]


def test_a_plateau_between_two_steps_of_a_log_time_fall_is_not_decided():
    """The fixed-Omega K seed 1 held 10 bands from revolution 112 to 257, then fell to 8 by 777: read at
    250 the last-half rule alone calls its count decided; the rule on log-revolutions since onset does not."""
    import json
    from pathlib import Path
    data = Path(__file__).resolve().parents[1] / "docs" / "reproduction"
    L = json.loads((data / "index.json").read_text())["K_s1"]["config"]["scene"]["L"]
    z = np.load(data / "K_s1.npz")
    s = {k[7:]: z[k] for k in z.files if k.startswith("series_")}
    st = z["spacetime_axial"].astype(float)
    cut = s["revolutions"] <= 250
    early = {k: v[cut] for k, v in s.items()}
    h = O.band_history(early, st[cut], L)
    assert h["final"] == 10 and h["final_since"] == pytest.approx(112, abs=2)
    assert h["final_since"] <= 0.5 * 250                       # the last half alone: "decided"
    d = O.decided(early, st[cut], L, paper_revolutions=2960)
    assert not d["bands"] and "log-revolutions" in d["why"]
    assert O.band_history(s, st, L)["final"] < 10              # and the count did fall later
    # the rule itself: the earlier of the two latter halves, onset floored at one revolution
    assert O.latter_half_since(250, 17.9) == pytest.approx((17.9 * 250) ** 0.5)
    assert O.latter_half_since(100, 80) == 50
    assert O.latter_half_since(100, 0.0) == 10
