"""Outcome rules: what a run's series say, classified as the paper's Table I does.

Everything here is a pure function of a run's recorded series (numpy), so the same
rules classify a fresh run, a resumed one and the compact results committed under
``docs/reproduction/``.  The rules (also in docs/model.md, "Outcome rules"):

* **Smoothing**: series are averaged over a window of ``SMOOTH_REV`` = 2 revolutions
  (a running mean over the samples within it).
* **Noise**: the noise of S_r is the standard deviation of the smoothed ``S_r_mixed``
  (S_r of the same positions with the species shuffled, averaged over the same
  2-revolution window as S_r): the scatter a mixed bed of this size shows at this
  smoothing; the threshold is ``thr = max(3 * noise, 0.02)``.
* **Radial class** from the smoothed S_r(t): ``peak`` = its maximum over the run,
  ``end`` = its mean over the last 10 % of the run (at least 2 revolutions), ``low`` =
  its minimum after the peak.
  - ``I`` (inverted): ``end < -thr``;
  - ``none``: ``peak <= thr`` (and not inverted);
  - ``P`` (permanent): ``end >= PERMANENT_KEEP * peak`` (half of the peak survives);
  - ``T`` (transient): otherwise (a core that formed and decayed).
* **Axial bands**: S_a is judged against its mixed level ``S_a_mixed``; bands have
  formed once the smoothed excess S_a - S_a_mixed exceeds ``BAND_EXCESS`` = 0.1 and stays
  above it for the next ``BAND_HOLD_REV`` = 5 revolutions (or to the end of the run).
  ``onset`` is the first such revolution (None: no bands).  The band count at onset is
  the median of ``bands`` over the ``BAND_HOLD_REV`` revolutions after it, the final
  count the median over the last 10 % of the run; a run whose excess has fallen back
  below ``BAND_EXCESS`` over that last 10 % ends mixed (label ``none``).  A presegregated start is banded
  from the beginning: its onset is 0 and its initial count is the count at t = 0.
"""
from __future__ import annotations

import math

import numpy as np

SMOOTH_REV = 2.0
PERMANENT_KEEP = 0.5
BAND_EXCESS = 0.1
BAND_HOLD_REV = 5.0
MIN_THRESHOLD = 0.02


def smooth(rev, x, width=SMOOTH_REV):
    """Running mean of ``x`` over the samples within ``width`` revolutions (centred)."""
    rev, x = np.asarray(rev, float), np.asarray(x, float)
    if len(x) < 2:
        return x.copy()
    dr = np.median(np.diff(rev)) if len(rev) > 1 else 1.0
    k = max(1, int(round(width / max(dr, 1e-12))))
    if k <= 1:
        return x.copy()
    c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
    n = len(x)
    lo = np.clip(np.arange(n) - k // 2, 0, n)
    hi = np.clip(np.arange(n) + (k - k // 2), 0, n)
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def _tail(rev, frac=0.1, min_rev=2.0):
    rev = np.asarray(rev, float)
    span = rev[-1] - rev[0]
    return rev >= rev[-1] - max(frac * span, min(min_rev, span))


def radial_class(series) -> dict:
    """Classify S_r(t) as 'P', 'T', 'I' or 'none' (module docstring), with the numbers used."""
    rev = np.asarray(series["revolutions"], float)
    sr = np.asarray(series["S_r"], float)
    if len(sr) < 3 or not np.all(np.isfinite(sr)):
        return dict(radial="undefined", peak=math.nan, end=math.nan, threshold=math.nan, peak_rev=math.nan)
    s = smooth(rev, sr)
    mixed = np.asarray(series.get("S_r_mixed", np.zeros_like(sr)), float)
    noise = float(np.nanstd(smooth(rev, mixed)))
    thr = max(3 * noise, MIN_THRESHOLD)
    ip = int(np.argmax(s))
    peak = float(s[ip])
    end = float(np.mean(s[_tail(rev)]))
    if end < -thr:
        cls = "I"
    elif peak <= thr:
        cls = "none"
    elif end >= PERMANENT_KEEP * peak:
        cls = "P"
    else:
        cls = "T"
    return dict(radial=cls, peak=peak, peak_rev=float(rev[ip]), end=end, threshold=thr,
                min_after_peak=float(np.min(s[ip:])))


def band_outcome(series, presegregated: bool = False) -> dict:
    """Band onset (revolution), count at onset and at the end (module docstring)."""
    rev = np.asarray(series["revolutions"], float)
    sa = np.asarray(series["S_a"], float)
    bands = np.asarray(series["bands"], float)
    mixed = np.asarray(series.get("S_a_mixed", np.zeros_like(sa)), float)
    if len(sa) < 3 or not np.all(np.isfinite(sa)):
        return dict(onset=None, bands_onset=None, bands_end=None, S_a_end=math.nan, S_a_mixed=math.nan)
    excess = smooth(rev, sa - mixed)
    above = excess > BAND_EXCESS
    onset = None
    if presegregated:
        onset = 0.0 if above[0] or bands[0] >= 2 else None
    if onset is None:
        for k in np.flatnonzero(above):
            hold = (rev >= rev[k]) & (rev <= rev[k] + BAND_HOLD_REV)
            if np.all(above[hold]):
                onset = float(rev[k])
                break
    tail = _tail(rev)
    out = dict(onset=onset, S_a_end=float(np.mean(sa[tail])), S_a_mixed=float(np.nanmean(mixed)),
               bands_end=None, bands_onset=None, banded_end=bool(np.mean(excess[tail]) > BAND_EXCESS))
    if presegregated:
        out["bands_initial"] = int(bands[0])
    if onset is not None:
        win = (rev >= onset) & (rev <= onset + BAND_HOLD_REV)
        out["bands_onset"] = int(np.median(bands[win]))
        if presegregated and onset == 0:
            out["bands_onset"] = int(bands[0])
        out["bands_end"] = int(np.median(bands[tail]))
    return out


def band_label(out) -> str:
    """'none', '6' or '7->4' from :func:`band_outcome`."""
    if out.get("onset") is None or out.get("bands_end") in (None, 0) or not out.get("banded_end", True):
        return "none"
    a, b = out["bands_onset"], out["bands_end"]
    return f"{b}" if a == b else f"{a}->{b}"


# ---------------------------------------------------------------------------------------------
# Readings of a run as the paper reads its plots (issue 32): the band count's history read from
# the axial space-time array with the end-cap zones set apart, the change events located, the
# radial class against a null that keeps the bands, and whether the run is long enough to
# decide its outcome.  All of it numpy on the recorded arrays, so it reads the committed
# compact results as well as a live run.
# ---------------------------------------------------------------------------------------------

END_SLICES = 2            # slices (of 2.5) next to each cap read as its end zone: 5 length units
MEDIAN_REV = 10.0         # running median of the band count (revolutions)
ESTABLISHED_REV = 10.0    # a count is established once its running median holds this long
PAPER_BAND_DELTA = 0.15   # the band classes' dead zone (measures.BAND_DELTA)
TREND_SIGMA = 2.0         # a trend counts when its slope is this many standard errors from zero
TREND_BLOCK_REV = 5.0     # samples this far apart are taken as independent for the trend's error
LATE_FRACTION = 1 / 3     # the radial class and trend are read over the last third
SCATTER_SIGMA = 2.0       # the end of S_r is judged against this many of the run's own late scatter
NO_BANDS_MIN_REV = 100.0  # no run is called band-free before this (the twins' latest onset is 68, A's)


def _band_classes(profile, delta=PAPER_BAND_DELTA, periodic=False):
    """Per slice: +1 big-rich, -1 small-rich, undecided slices filled with the previous decided
    class (0 before the first); the numpy twin of :func:`jaxgran.measures.band_count`'s classes."""
    p = np.where(np.isnan(profile), 0.5, np.asarray(profile, float))
    if p.shape[0] >= 3:
        if periodic:
            p = (np.roll(p, 1) + p + np.roll(p, -1)) / 3
        else:
            pad = np.concatenate([p[:1], p, p[-1:]])
            p = (pad[:-2] + pad[1:-1] + pad[2:]) / 3
    cls = np.where(p > 0.5 + delta, 1, np.where(p < 0.5 - delta, -1, 0))
    idx = np.where(cls != 0, np.arange(cls.shape[0]), -1)
    last = np.maximum.accumulate(idx)
    return np.where(last >= 0, cls[np.maximum(last, 0)], 0)


def _runs(filled):
    """[(class, first slice, last slice)] of the runs of equal non-zero class."""
    out, start = [], None
    for i, c in enumerate(filled):
        if start is None or c != filled[start]:
            if start is not None and filled[start] != 0:
                out.append((int(filled[start]), start, i - 1))
            start = i
    if start is not None and filled[start] != 0:
        out.append((int(filled[start]), start, len(filled) - 1))
    return out


def count_bands(profile, delta=PAPER_BAND_DELTA, periodic=False) -> int:
    """Band count of one big-fraction profile, as :func:`jaxgran.measures.band_count`."""
    runs = _runs(_band_classes(profile, delta, periodic))
    n = len(runs)
    if periodic and n > 1 and runs[0][0] == runs[-1][0] and runs[0][1] == 0 and runs[-1][2] == len(profile) - 1:
        n -= 1
    return n


def interior(spacetime_axial, end_slices=END_SLICES, periodic=False):
    """The axial space-time array without the end zones (both caps; periodic drums have none)."""
    st = np.asarray(spacetime_axial, float)
    if periodic or end_slices <= 0 or st.shape[1] <= 2 * end_slices + 2:
        return st
    return st[:, end_slices:-end_slices]


def interior_band_counts(spacetime_axial, end_slices=END_SLICES, periodic=False):
    """Band count of each recorded row, read on the interior (end zones set apart)."""
    st = interior(spacetime_axial, end_slices, periodic)
    return np.array([count_bands(row, periodic=periodic) for row in st], float)


def running_median(rev, x, width=MEDIAN_REV):
    """Centred running median of ``x`` over ``width`` revolutions."""
    rev, x = np.asarray(rev, float), np.asarray(x, float)
    if len(x) < 2:
        return x.copy()
    dr = max(float(np.median(np.diff(rev))), 1e-12)
    h = max(0, int(round(width / dr)) // 2)
    return np.array([np.median(x[max(0, i - h):i + h + 1]) for i in range(len(x))])


def plateaus(rev, counts, hold=ESTABLISHED_REV):
    """[(start, end, count)] of the stretches over which the (running-median) count is constant
    for at least ``hold`` revolutions, in time order."""
    rev, counts = np.asarray(rev, float), np.asarray(counts, float)
    out, i = [], 0
    while i < len(counts):
        j = i
        while j + 1 < len(counts) and counts[j + 1] == counts[i]:
            j += 1
        if rev[j] - rev[i] >= hold or (j == len(counts) - 1 and out and rev[j] - rev[i] >= 0.5 * hold):
            if out and out[-1][2] == int(counts[i]):
                # a blip shorter than ``hold`` between two stretches of one count does not end it
                out[-1] = (out[-1][0], float(rev[j]), out[-1][2])
            else:
                out.append((float(rev[i]), float(rev[j]), int(counts[i])))
        i = j + 1
    return out


def _bands_of(st, rev, t0, t1, periodic=False):
    win = (rev >= t0) & (rev <= t1)
    prof = np.nanmean(st[win], axis=0) if np.any(win) else st[np.argmin(np.abs(rev - t0))]
    return _runs(_band_classes(prof, periodic=periodic))


def band_events(rev, spacetime_axial, plateaus_, L, end_slices=END_SLICES, periodic=False):
    """Each change between consecutive established counts, located from the space-time data:
    [dict(revolution, z, kind, before, after)], ``kind`` one of 'end band vanished',
    'two big bands merged', 'two small bands merged', 'band appeared', 'band vanished'.
    The bands before and after are read on the interior profile averaged over the last (first)
    half of each plateau; a band of the earlier pattern that no band of its kind overlaps later
    has vanished (its neighbours merged where they are of one kind and are one band later); a
    later band that nothing of its kind overlaps earlier has appeared."""
    rev = np.asarray(rev, float)
    st = interior(spacetime_axial, end_slices, periodic)
    off = 0 if (periodic or st.shape[1] == np.asarray(spacetime_axial).shape[1]) else end_slices
    nq = np.asarray(spacetime_axial).shape[1]
    dz = L / nq
    ev = []
    for (a0, a1, na), (b0, b1, nb) in zip(plateaus_[:-1], plateaus_[1:]):
        if na == nb:
            continue
        before = _bands_of(st, rev, 0.5 * (a0 + a1), a1, periodic)
        after = _bands_of(st, rev, b0, 0.5 * (b0 + b1), periodic)
        n_int = st.shape[1]

        def overlaps(band, others):
            c, s, e = band
            return [o for o in others if o[0] == c and o[1] <= e and o[2] >= s]

        for k, band in enumerate(before):
            if overlaps(band, after):
                continue
            c, s, e = band
            z = (off + 0.5 * (s + e + 1)) * dz
            if not periodic and (s == 0 or e == n_int - 1):
                kind = "end band vanished"
            elif 0 < k < len(before) - 1 and before[k - 1][0] == before[k + 1][0] != c and \
                    any(o[1] <= before[k - 1][2] and o[2] >= before[k + 1][1] for o in overlaps(before[k - 1], after)):
                kind = f"two {'big' if before[k - 1][0] > 0 else 'small'} bands merged"
            else:
                kind = "band vanished"
            ev.append(dict(revolution=b0, z=float(z), kind=kind, band="big" if c > 0 else "small",
                           before=na, after=nb))
        for band in after:
            if overlaps(band, before):
                continue
            c, s, e = band
            ev.append(dict(revolution=b0, z=float((off + 0.5 * (s + e + 1)) * dz), kind="band appeared",
                           band="big" if c > 0 else "small", before=na, after=nb))
    return ev


def end_zones(rev, spacetime_axial, end_slices=END_SLICES, window=None):
    """The end-zone measure: the big volume fraction of the ``end_slices`` next to each cap and of
    the interior, averaged over ``window`` = (t0, t1) (default the last 10 % of the run), and at the
    start (the first revolution: a mixed bed's geometric offset, the measure's own part, since a
    big centre cannot come within d_b/2 of a cap and a small one's within d_s/2).  ``excess`` is
    end minus interior (negative: small-rich)."""
    rev = np.asarray(rev, float)
    st = np.asarray(spacetime_axial, float)
    if st.ndim != 2 or st.shape[1] <= 2 * end_slices + 2:
        return None
    late = (rev >= window[0]) & (rev <= window[1]) if window else _tail(rev)
    first = rev <= rev[0] + 1.0

    def at(mask):
        m = np.nanmean(st[mask], axis=0)
        return dict(low=float(np.nanmean(m[:end_slices])), high=float(np.nanmean(m[-end_slices:])),
                    interior=float(np.nanmean(m[end_slices:-end_slices])))

    a, s = at(late), at(first)
    return dict(late=a, start=s, excess_low=a["low"] - a["interior"], excess_high=a["high"] - a["interior"],
                start_excess_low=s["low"] - s["interior"], start_excess_high=s["high"] - s["interior"],
                width=end_slices)


def band_history(series, spacetime_axial, L, presegregated=False, periodic=False, end_slices=END_SLICES):
    """The band count as the paper reads it (module section above): the interior count's running
    median, its established plateaus, the initial count (the highest established count after
    onset; for a presegregated start the count at t = 0), the final count (the running median at
    the end), whether it coarsened (a fall from the initial count to a final count that has held
    for at least ``ESTABLISHED_REV``), the change events and the end zones."""
    rev = np.asarray(series["revolutions"], float)
    raw = interior_band_counts(spacetime_axial, end_slices, periodic)
    med = running_median(rev, raw)
    pl = plateaus(rev, med)
    onset = band_outcome(series, presegregated)["onset"]
    after = [p for p in pl if onset is not None and p[1] >= onset]
    if presegregated and pl and pl[0][0] <= rev[0] + 1e-9:
        initial = pl[0][2]
    else:
        initial = max((p[2] for p in after), default=None)
    final = int(med[-1]) if len(med) else None
    last = pl[-1] if pl else None
    final_held = bool(last and last[2] == final and last[1] >= rev[-1] - 1e-6 and last[1] - last[0] >= ESTABLISHED_REV)
    coarsened = bool(initial is not None and final is not None and final < initial and final_held)
    ev = band_events(rev, spacetime_axial, pl, L, end_slices, periodic)
    return dict(onset=onset, initial=initial, final=final, coarsened=coarsened, final_held=final_held,
                final_since=float(last[0]) if last and last[2] == final else None,
                plateaus=pl, events=ev, counts=med,
                ends=None if periodic else end_zones(rev, spacetime_axial, end_slices))


def radial_segregation_of(position, species, diameter):
    """S_r (Eq. 7, :func:`jaxgran.measures.radial_segregation`) in numpy, about the axis through
    the centre of mass (masses ~ d^3)."""
    xy = np.asarray(position, float)[:, :2]
    m = np.asarray(diameter, float) ** 3
    c = (m[:, None] * xy).sum(0) / m.sum()
    r = np.sqrt(((xy - c) ** 2).sum(1))
    big, small = species == species.max(), species == 0
    return (r[big].mean() - r[small].mean()) / r.mean()


def banded_null(position, species, diameter, L, n_shuffles=16, seed=0, width=2.5, periodic=False):
    """S_r of a bed whose species are shuffled *within each axial slice*: the bands (the axial
    pattern, slice by slice) kept and any radial order removed.  Returns (mean, standard deviation)
    over ``n_shuffles`` shuffles, and ``n_shuffles``; the diameters move with the labels."""
    pos = np.asarray(position, float)
    sp = np.asarray(species).astype(int)
    d = np.asarray(diameter, float)
    nq = max(int(round(L / width)), 1)
    z = np.mod(pos[:, 2], L) if periodic else pos[:, 2]
    q = np.clip(np.floor(z / (L / nq)).astype(int), 0, nq - 1)
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(q == k) for k in range(nq)]
    vals = []
    for _ in range(n_shuffles):
        sp2, d2 = sp.copy(), d.copy()
        for g in groups:
            if len(g) > 1:
                p = rng.permutation(g)
                sp2[g], d2[g] = sp[p], d[p]
        vals.append(radial_segregation_of(pos, sp2, d2))
    return float(np.mean(vals)), float(np.std(vals, ddof=1)), int(n_shuffles)


def trend(rev, x, t0=None):
    """Least-squares slope of ``x`` over revolutions >= ``t0`` (default: the last third) and its
    standard error, samples ``TREND_BLOCK_REV`` apart counted as independent (the series are
    smoothed and correlated over a few revolutions)."""
    rev, x = np.asarray(rev, float), np.asarray(x, float)
    if t0 is None:
        t0 = rev[-1] - LATE_FRACTION * (rev[-1] - rev[0])
    m = (rev >= t0) & np.isfinite(x)
    if m.sum() < 3:
        return 0.0, math.inf, 0.0
    r, y = rev[m], x[m]
    A = np.c_[r - r.mean(), np.ones_like(r)]
    (slope, mean), *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ np.array([slope, mean])
    span = r[-1] - r[0]
    n_eff = max(span / TREND_BLOCK_REV, 2.0)
    err = float(np.std(resid) * math.sqrt(12.0 / n_eff) / max(span, 1e-12))
    return float(slope), err, float(np.std(resid))


def radial_reading(series, null=None, upto=None) -> dict:
    """The radial class against a null that keeps the bands.

    ``null`` = (mean, sd, n) of :func:`banded_null` on the run's late state (None: the whole-drum
    mixed level, 0).  The peak is judged against the mixed bed's threshold as in
    :func:`radial_class`; the end (mean of the smoothed S_r over the last 10 %) against the banded
    null, with a threshold of the largest of: that threshold, 3 standard errors of the null's mean,
    and ``SCATTER_SIGMA`` times the run's own late scatter (the residual of smoothed S_r about its
    trend over the last third; it is 3-8 times the whole-drum shuffle's scatter).  ``I``: end below null - threshold; ``none``: no peak; ``P``: end
    above null + half of (peak - null); ``T`` otherwise.  ``upto`` reads the run as if it had
    stopped there."""
    rev = np.asarray(series["revolutions"], float)
    sr = np.asarray(series["S_r"], float)
    if upto is not None:
        keep = rev <= upto + 1e-9
        series = {k: np.asarray(v)[keep] for k, v in series.items() if np.ndim(v) and len(v) == len(rev)}
        rev, sr = rev[keep], sr[keep]
    base = radial_class(series)
    if base["radial"] == "undefined":
        return dict(base, reference=math.nan, threshold_end=math.nan, late_scatter=math.nan, slope=0.0,
                    slope_err=math.inf)
    s = smooth(rev, sr)
    slope, err, scatter = trend(rev, s)
    ref, ref_sd, n_null = (0.0, 0.0, 1) if null is None else null
    thr_end = max(base["threshold"], 3 * ref_sd / math.sqrt(max(n_null, 1)), SCATTER_SIGMA * scatter)
    peak, end = base["peak"], base["end"]
    if end < ref - thr_end:
        cls = "I"
    elif peak <= base["threshold"]:
        cls = "none"
    elif end - ref >= PERMANENT_KEEP * (peak - ref):
        cls = "P"
    else:
        cls = "T"
    return dict(base, radial=cls, radial_whole_drum=base["radial"], reference=ref, reference_sd=ref_sd,
                threshold_end=thr_end, late_scatter=scatter, slope=slope, slope_err=err)


def _class_of_end(r, end):
    """The radial class ``r`` (a :func:`radial_reading`) would have with its end at ``end``."""
    ref, thr = r["reference"], r["threshold_end"]
    if end < ref - thr:
        return "I"
    if r["peak"] <= r["threshold"]:
        return "none"
    return "P" if end - ref >= PERMANENT_KEEP * (r["peak"] - ref) else "T"


def latter_half_since(T, onset):
    """The revolution from which a banded run's count must have held for the run to be decided:
    the start of the latter half of the run in revolutions (``T / 2``, the paper's reading of B) and
    in log-revolutions since onset (``sqrt(onset * T)``), whichever is earlier.

    Why both: coarsening slows as it goes (the paper: "the experimentally observed long-term slowdown
    in the band merging rate", "the band count falling roughly logarithmically with time"), so a count
    that held over the last half in revolutions can still be a plateau between two steps of a log-time
    fall. The fixed-Omega K seed 1 held 10 bands from revolution 112 to 257, which the last-half rule
    alone calls decided from revolution 224; it then fell to 9 and, by 777, to 8. On the log axis it
    needed to hold to 112**2 / 18 = 697. ``onset`` below one revolution counts as one."""
    T = float(T)
    return min(0.5 * T, math.sqrt(max(float(onset if onset is not None else 1.0), 1.0) * T))


def decided(series, spacetime_axial, L, paper_revolutions, presegregated=False, periodic=False, null=None):
    """Whether a run is long enough to decide its outcome, by stated rules (docs/model.md,
    'Outcome rules'): returns dict(decided, bands, radial, why).

    * **bands**: a banded run is decided when its established count has not changed over the
      latter half of the run both in revolutions and in log-revolutions since onset, i.e. since
      ``min(T / 2, sqrt(onset * T))`` (the paper's reading of B, "during the latter portion of the
      run, extending over more than half its total length, there is no suggestion of further
      pattern change", read also on the logarithmic time axis on which coarsening proceeds: "the
      band count falling roughly logarithmically with time"; see ``latter_half_since``); a run without bands when the S_a excess stayed below
      ``BAND_EXCESS`` over the last half and its trend there, extrapolated to the paper's length,
      does not reach it, and it has run at least ``NO_BANDS_MIN_REV``; a presegregated run when its banded/mixed state holds over the last half
      and the excess's trend, so extrapolated, does not cross ``BAND_EXCESS``.
    * **radial**: the class read at 2/3, 5/6 and all of the run is the same, and S_r's trend over
      the last third (counted only where it is ``TREND_SIGMA`` standard errors from zero),
      extrapolated to the paper's length, does not move the end across a class boundary.
    * A run that has reached the paper's revolutions is decided as it stands."""
    rev = np.asarray(series["revolutions"], float)
    T = float(rev[-1])
    if T >= paper_revolutions - 1e-6:
        return dict(decided=True, bands=True, radial=True, why=f"reached the paper's {paper_revolutions:g} revolutions")
    why = []
    hist = band_history(series, spacetime_axial, L, presegregated, periodic)
    sa = np.asarray(series["S_a"], float) - np.asarray(series.get("S_a_mixed", np.zeros_like(rev)), float)
    ex = smooth(rev, sa)
    half = rev >= 0.5 * T
    s_ex, e_ex, _ = trend(rev, ex, 0.5 * T)
    s_ex = s_ex if abs(s_ex) > TREND_SIGMA * e_ex else 0.0
    ex_end = float(np.mean(ex[_tail(rev)]))
    ex_at_paper = ex_end + s_ex * (paper_revolutions - T)
    banded_now = hist["final"] is not None and hist["final"] >= 2 and ex_end > BAND_EXCESS
    if presegregated:
        state_held = bool(np.all(ex[half] > BAND_EXCESS) or np.all(ex[half] <= BAND_EXCESS))
        crosses = (ex_end > BAND_EXCESS) != (ex_at_paper > BAND_EXCESS)
        bands_ok = state_held and not crosses
        if not state_held:
            why.append("the bands' state changed in the last half")
        elif crosses:
            why.append(f"S_a's excess trends to {ex_at_paper:.2f} by the paper's length (threshold {BAND_EXCESS})")
    elif banded_now:
        since = hist["final_since"]
        need = latter_half_since(T, hist["onset"])
        bands_ok = since is not None and since <= need + 1e-6
        if not bands_ok:
            why.append(f"the band count {hist['final']} holds only since revolution "
                       f"{since if since is not None else T:.0f} (needs the latter half in revolutions and in "
                       f"log-revolutions since onset, from {need:.0f})")
    else:
        below = bool(np.all(ex[half] <= BAND_EXCESS))
        bands_ok = below and ex_at_paper <= BAND_EXCESS and T >= NO_BANDS_MIN_REV
        if not below:
            why.append("S_a's excess rose above the band threshold in the last half")
        elif ex_at_paper > BAND_EXCESS:
            why.append(f"S_a's excess trends to {ex_at_paper:.2f} by the paper's length")
        elif not bands_ok:
            why.append(f"no bands yet, but a run is not called band-free before {NO_BANDS_MIN_REV:g} revolutions")
    reads = [radial_reading(series, null, upto=f * T)["radial"] for f in (2 / 3, 5 / 6)]
    r = radial_reading(series, null)
    slope = r["slope"] if abs(r["slope"]) > TREND_SIGMA * r["slope_err"] else 0.0
    at_paper = _class_of_end(r, r["end"] + slope * (paper_revolutions - T))
    rad_ok = all(x == r["radial"] for x in reads) and at_paper == r["radial"]
    if not all(x == r["radial"] for x in reads):
        why.append(f"the radial class read at 2/3, 5/6 and all of the run: {reads + [r['radial']]}")
    elif at_paper != r["radial"]:
        why.append(f"S_r's trend ({slope:+.1e} per revolution) would make it {at_paper} by the paper's length")
    ok = bool(bands_ok and rad_ok)
    return dict(decided=ok, bands=bool(bands_ok), radial=bool(rad_ok),
                why="; ".join(why) if why else f"decided at revolution {T:.0f}")
