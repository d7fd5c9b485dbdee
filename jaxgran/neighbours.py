"""Neighbours and contact history.

Two stages, each with its own capacity and its own overflow bit:

1. candidates within the single cutoff ``d_max + skin``: by default a column
   sweep (particles binned into x-y columns, sorted by z, fixed-length z windows;
   :class:`NeighbourBuilder`), or jax-md's cell list + ``OrderedSparse``
   neighbour list as the cross-checked reference.  Either is rebuilt *only when
   we decide* (the jax-md list is built with ``dr_threshold = 0``, i.e. "always
   rebuild when called", and we call it under our own ``lax.cond``; under vmap
   the decision is taken once for the whole batch instead of jax-md's per-member
   cond turning into a select that rebuilds every step);
2. the pair array (:class:`jaxgran.state.Pairs`) that keeps candidates within
   the pair-specific reach ``d_ij + skin``, one slot per pair, with the
   tangential history ``u`` carried over exactly by pair identity.  The sweep
   tests the reach inside the window walk and compacts with 64-bit masks and
   popcount searches (no scatter over the candidates).

Rebuild criterion: some particle moved more than ``skin/2`` since the last
rebuild (then no pair can have closed a gap of ``skin`` unseen).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import jax
import jax.numpy as jnp
from jax import lax

from . import native
from .scene import ConfigError

from .state import (Pairs, ERR_CELL_OVERFLOW, ERR_NEIGHBOUR_OVERFLOW, ERR_PAIR_OVERFLOW)
from .precision import require, x64_class


METHODS = ("auto", "native", "sweep", "jaxmd")


def make_displacement(scene) -> Callable:
    """Displacement r_a - r_b: free in x, y; minimum image in z for a periodic drum."""
    if scene.periodic_z:
        L = scene.cylinder.L

        def disp(ra, rb):
            d = ra - rb
            return d.at[..., 2].set(min_image(d[..., 2], L))
    else:
        def disp(ra, rb):
            return ra - rb
    return disp


def min_image(dz, L):
    """The periodic image of an axial separation nearest to zero."""
    return dz - L * jnp.round(dz / L)


def column_grid(scene) -> dict:
    """The column sweep's grid of a scene: domain corner ``lo``, ``hi``, ``box``, the single
    ``cutoff`` (largest diameter + skin), the x-y column counts ``ncol`` and widths ``colw``."""
    lo = np.asarray(scene.domain_lo, np.float64)
    hi = np.asarray(scene.domain_hi, np.float64)
    box = np.maximum(hi - lo, 1e-3)
    cut = scene.d_max + scene.skin + 1e-3
    ncol = np.maximum(np.floor(box[:2] / cut), 1).astype(int)
    return dict(lo=lo, hi=hi, box=box, cutoff=cut, ncol=ncol, colw=box[:2] / ncol)


@dataclass(frozen=True)
class Capacity:
    """Static capacities; changing one recompiles the step.

    pairs: slots of the pair array; window: candidates per neighbouring column
    (sweep builder); neighbours, cells: jax-md list and cell capacities (jax-md builder)."""
    pairs: int
    window: int = 0
    neighbours: int = 0
    cells: int = 0


@x64_class
class NeighbourBuilder:
    """Builds pair arrays for one scene.

    ``method='sweep'`` (default): particles are binned into x-y columns of width
    >= cutoff and sorted by z inside each column; the candidates of particle i
    are fixed-length windows in z of the own column (forward only) and of four
    neighbouring columns (a half shell, so every pair appears once).  The window
    length is a static capacity whose overflow is detected.  Periodic z is
    handled by cyclic windows.  It produces about 6x fewer padded candidates
    than a 27-cell stencil with per-cell capacity.

    ``method='jaxmd'``: jax-md's cell list and OrderedSparse neighbour list
    (reference implementation; the tests check both give the same pairs).

    ``method='native'``: the C++ column-sweep builder of :mod:`jaxgran.native`
    (CPU; about 5x faster than this sweep there).  ``'auto'`` (default) takes
    it where it is available, else the sweep."""

    def __init__(self, scene, method: str = "auto"):
        if method not in METHODS:
            raise ValueError(f"neighbour method = {method!r}: expected one of {METHODS}")
        if method == "auto":
            method = "native" if native.available() else "sweep"
        elif method == "native" and not native.available():
            raise RuntimeError(f"native neighbour builder requested but unavailable: {native.reason()}")
        self.scene = scene
        self.method = method
        self._compiled = {}
        self.disp = make_displacement(scene)
        g = column_grid(scene)
        self.lo, self.hi, self.box, self.ncol, self.colw = g["lo"], g["hi"], g["box"], g["ncol"], g["colw"]
        self.cutoff = cut = g["cutoff"]
        self.offset = -self.lo
        # what the native builder needs, as plain values (it is given no builder object)
        self._geometry = (self.lo, self.box, self.cutoff, scene.skin)
        if scene.periodic_z and scene.cylinder.L < 3 * cut:
            raise ConfigError(f"cylinder.L = {scene.cylinder.L}: periodic z needs L >= 3 x cutoff = {3 * cut:.3f}")
        if method == "jaxmd":
            from jax_md import partition   # imported only for this builder (seconds, hundreds of MB)
            self.fns = partition.neighbor_list(
                self._metric_disp, self.box, r_cutoff=cut, dr_threshold=0.0,
                format=partition.OrderedSparse, capacity_multiplier=1.25)

    def _metric_disp(self, ra, rb, **kw):
        if ra.shape[-1] != 3:  # jax-md probes dimensions 1..3 with eval_shape
            raise TypeError("jaxgran scenes are three-dimensional")
        return self.disp(ra, rb)

    def _boxed(self, pos):
        """Positions shifted into [0, box) (clamped: escapes are reported elsewhere)."""
        p = pos + jnp.asarray(self.offset, pos.dtype)
        if self.scene.periodic_z:
            p = p.at[:, 2].set(jnp.mod(p[:, 2], self.scene.cylinder.L))
        return jnp.clip(p, 0.0, jnp.asarray(self.box, pos.dtype) * (1 - 1e-6))

    # -- host-side allocation ---------------------------------------------------
    def template(self, position, capacity: Capacity | None = None):
        """jax-md builder only: a NeighborList used for its static capacities."""
        if self.method != "jaxmd":
            return None
        nb = self.fns.allocate(self._boxed(jnp.asarray(position)))
        if capacity is not None and capacity.neighbours:
            nb = dataclasses.replace(nb, max_occupancy=max(capacity.neighbours, 1),
                                     cell_list_capacity=(capacity.cells or nb.cell_list_capacity))
        nb = dataclasses.replace(nb, idx=jnp.zeros((2, 1), jnp.int32), reference_position=jnp.zeros((1, 3)))
        return nb

    def allocate_capacity(self, position, diameter, grow: float = 1.25) -> Capacity:
        """Measure what ``position`` needs and add a margin of ``grow`` (with floors:
        a loose initial state compacts, so leave room for a dense one)."""
        position = jnp.asarray(position)
        N = position.shape[0]
        if self.method == "native":
            cap = Capacity(pairs=4 * N)
        elif self.method == "sweep":
            w = int(self.compiled("max_window", self._max_window)(position))
            window = max(int(math.ceil(w * grow)) + 4, 8)
            cap = Capacity(pairs=4 * N, window=window)
        else:
            nb = self.fns.allocate(self._boxed(position))
            cap = Capacity(pairs=4 * N, neighbours=max(nb.max_occupancy, 8 * N), cells=nb.cell_list_capacity or 0)
        tmpl = self.template(position, cap)
        count = self.compiled(("count", cap), lambda p, d: self.count(p, d, cap, tmpl))
        need = int(count(position, jnp.asarray(diameter)))
        return dataclasses.replace(cap, pairs=max(int(math.ceil(need * grow)) + 16, 4 * N))

    def grown(self, cap: Capacity, error: int, factor: float = 1.5) -> Capacity:
        kw = {}
        if error & ERR_NEIGHBOUR_OVERFLOW:
            if self.method == "sweep":
                kw["window"] = int(cap.window * factor) + 2
            else:
                kw["neighbours"] = int(cap.neighbours * factor) + 16
        if error & ERR_CELL_OVERFLOW:
            kw["cells"] = int(cap.cells * factor) + 2
        if error & ERR_PAIR_OVERFLOW:
            kw["pairs"] = int(cap.pairs * factor) + 16
        return dataclasses.replace(cap, **kw)

    # -- sweep builder (traced) -------------------------------------------------
    def _columns(self, p):
        """Column index per particle and the sorted order (by column, then z)."""
        cxy = jnp.floor(p[:, :2] / jnp.asarray(self.colw, p.dtype)).astype(jnp.int32)
        cxy = jnp.clip(cxy, 0, jnp.asarray(self.ncol - 1, jnp.int32))
        return cxy

    def _sweep_setup(self, position):
        p = self._boxed(position).astype(jnp.float64)
        cxy = self._columns(p)
        ny = int(self.ncol[1])
        col = cxy[:, 0] * ny + cxy[:, 1]
        # z quantised to 1e-5 so that (column, z) packs into an int64 sort key with the index;
        # windows are searched with a 1e-3 margin, so the quantisation cannot drop a pair
        q = 1e5
        S = int((float(self.box[2]) + 4 * self.cutoff) * q)
        # the column stride used in searches must be the one in the keys (S / q, not the
        # unrounded span: col x the rounding reached 1.7e-3, beyond the margin, and shifted
        # window starts past particles within the cutoff)
        span = S / q
        ncols = int(self.ncol[0] * self.ncol[1])
        zq = jnp.floor(p[:, 2] * q).astype(jnp.int64)
        ikey = col.astype(jnp.int64) * S + zq
        sk, order = sort_with_index(ikey, ncols * S + 1)
        skey = sk.astype(jnp.float64) / q
        return p, cxy, col, span, order, skey

    def _window_starts(self, p, cxy, span, skey, dx, dy):
        """For column offset (dx, dy): (valid, column start, count, first index >= z - rc)."""
        nx, ny = int(self.ncol[0]), int(self.ncol[1])
        cx, cy = cxy[:, 0] + dx, cxy[:, 1] + dy
        ok = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
        ci = jnp.where(ok, cx * ny + cy, 0)
        c = ci.astype(jnp.float64)
        # column starts from a table of nx * ny + 1 searches, not two searches per particle
        starts = jnp.searchsorted(skey, jnp.arange(nx * ny + 1, dtype=jnp.float64) * span, side="left")
        s0 = starts[ci]
        nc = jnp.where(ok, starts[ci + 1] - s0, 0)
        z0 = p[:, 2] - self.cutoff
        if self.scene.periodic_z:
            z0 = jnp.where(z0 < 0, z0 + self.scene.cylinder.L, z0)
        k0 = jnp.searchsorted(skey, c * span + z0, side="left") - s0
        k0 = jnp.where(k0 >= nc, 0, k0)   # cyclic: past the end wraps to the column start
        return ok, s0, nc, k0

    def sweep_windows(self, position, cap: Capacity):
        """The five candidate windows of every particle, in sorted-array coordinates.

        Returns (order, windows, over): ``windows`` is a list of (index_fn, valid_fn,
        gap_fn, length) where ``index_fn(rows, t)`` gives the sorted-array index of
        candidate ``t`` of particle ``rows``, ``valid_fn(rows, t, j)`` whether that slot
        is a real, once-counted candidate (before the distance test) and ``gap_fn(j, rows)``
        the z distance that decides whether a window is long enough; ``over`` flags a
        window too short to hold every particle within the cutoff."""
        p, cxy, col, span, order, skey = self._sweep_setup(position)
        N = p.shape[0]
        W = cap.window
        W1 = max(W // 2 + 2, 4)
        rank = jnp.zeros(N, jnp.int32).at[order].set(jnp.arange(N, dtype=jnp.int32))
        z = p[:, 2]
        periodic = self.scene.periodic_z
        L = self.scene.cylinder.L if periodic else None
        # overflow test distance: inside the cutoff's 1e-3 margin, so that a cyclic walk that comes
        # all the way round a column to a particle a hair beyond z - cutoff (left out of the window
        # start by the 1e-5 key quantisation) is not mistaken for a window that is too short
        rc = self.cutoff - 5e-4

        def zgap(j, rows):
            dz = jnp.abs(p[j, 2] - z[rows])
            return jnp.minimum(dz, L - dz) if periodic else dz

        windows = []
        # own column, forward window (the half shell along z)
        _, s0, nc, _ = self._window_starts(p, cxy, span, skey, 0, 0)

        def own_index(rows, t, s0=s0, nc=nc):
            k = rank[rows] - s0[rows] + t + 1
            ncr = nc[rows]
            return s0[rows] + jnp.where(ncr > 0, jnp.mod(k, jnp.maximum(ncr, 1)), 0)

        def own_valid(rows, t, j, s0=s0, nc=nc):
            ncr = nc[rows]
            ok = t + 1 < ncr
            if not periodic:
                return ok & (rank[rows] - s0[rows] + t + 1 < ncr)
            # a cyclic walk may come round to particles *behind* i: count a pair from i only
            # when j lies less than half a period ahead, so each pair appears exactly once
            fwd = jnp.mod(p[j, 2] - z[rows], L)
            return ok & ((fwd < 0.5 * L) | ((fwd == 0.5 * L) & (rows > j)))

        def own_gap(j, rows):
            # the forward walk only needs the particles ahead of i
            return jnp.mod(p[j, 2] - z[rows], L) if periodic else zgap(j, rows)

        windows.append((own_index, own_valid, own_gap, W1))
        for dx, dy in ((1, -1), (1, 0), (1, 1), (0, 1)):
            ok, s0, nc, k0 = self._window_starts(p, cxy, span, skey, dx, dy)

            def nb_index(rows, t, s0=s0, nc=nc, k0=k0):
                k = k0[rows] + t
                if periodic:
                    k = jnp.mod(k, jnp.maximum(nc[rows], 1))
                return jnp.clip(s0[rows] + k, 0, N - 1)

            def nb_valid(rows, t, j, ok=ok, nc=nc, k0=k0):
                v = (t < nc[rows]) if periodic else (k0[rows] + t < nc[rows])
                return v & ok[rows]

            windows.append((nb_index, nb_valid, zgap, W))
        over = jnp.zeros((), bool)
        rows = jnp.arange(N, dtype=jnp.int32)
        for index_fn, valid_fn, gap_fn, length in windows:
            t = jnp.full((N,), length, jnp.int32)      # the slot one past the window
            j = order[index_fn(rows, t)]
            over = over | jnp.any(valid_fn(rows, t, j) & (gap_fn(j, rows) < rc))
        return order, windows, over

    def _sweep_words(self, position, diameter, cap: Capacity):
        """Candidate windows and, per run of <= 64 candidates, the bit mask of those within reach."""
        N = position.shape[0]
        order, windows, over = self.sweep_windows(position, cap)
        # component arrays: a trailing axis of 3 would keep XLA's CPU loops from vectorising
        comp = [position[:, k] for k in range(3)]
        comp_s = [c[order] for c in comp]
        diam_s = diameter[order]
        skin = self.scene.skin
        rows = jnp.arange(N, dtype=jnp.int32)
        words, seg_w, seg_c = [], [], []
        for w, (index_fn, valid_fn, _, length) in enumerate(windows):
            nch = -(-length // 64)
            t = jnp.arange(length, dtype=jnp.int32)[None, :]
            r2 = rows[:, None]
            si = index_fn(r2, t)
            d = [comp[k][:, None] - comp_s[k][si] for k in range(3)]
            if self.scene.periodic_z:
                d[2] = min_image(d[2], self.scene.cylinder.L)
            reach = 0.5 * (diameter[:, None] + diam_s[si]) + skin
            keep = valid_fn(r2, t, None if not self.scene.periodic_z else order[si])
            keep = keep & (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < reach * reach)
            keep = jnp.pad(keep, ((0, 0), (0, nch * 64 - length)))
            bits = keep.reshape(N, nch, 64).astype(jnp.uint64) << jnp.arange(64, dtype=jnp.uint64)
            words.append(jnp.sum(bits, -1, dtype=jnp.uint64))           # distinct bits: sum == or
            seg_w += [w] * nch
            seg_c += list(range(nch))
        words = jnp.concatenate(words, 1).reshape(-1)                  # (N * G,), row-major
        return order, windows, over, words, seg_w, seg_c

    def count(self, position, diameter, cap: Capacity, template=None):
        """Number of pairs within ``d_ij + skin`` (traced; no compaction)."""
        if self.method == "native":
            no = jnp.full((1,), position.shape[0], jnp.int32)
            return native.build_pairs(self._geometry, self.scene.periodic_z, position, diameter, no, no, 1)[3]
        if self.method == "sweep":
            words = self._sweep_words(position, diameter, cap)[3]
            return jnp.sum(lax.population_count(words).astype(jnp.int32))
        return self._build(template, position, diameter, None, cap)[2]

    def compiled(self, key, fn):
        """``jax.jit(fn)`` kept per builder and ``key`` (eager op-by-op tracing of the
        builder costs seconds per call; a kept jit compiles once per shape)."""
        if key not in self._compiled:
            self._compiled[key] = jax.jit(fn)
        return self._compiled[key]

    def sweep_pairs(self, position, diameter, cap: Capacity):
        """Pairs within ``d_ij + skin``, found in the column windows and compacted.

        Compaction without a scatter over the ~10^6 candidates (XLA's CPU scatter
        and cumsum cost ~5-10 ns per element): each run of up to 64 candidates of a
        window becomes one 64-bit mask; slot ``s`` of the pair array finds its mask by
        a binary search over the masks' running popcounts, and its bit by a binary
        search with popcounts inside the mask.  Work over the candidates is one fused
        distance test; the rest is O(P log) gathers."""
        N = position.shape[0]
        P = cap.pairs
        order, windows, over, words, seg_w, seg_c = self._sweep_words(position, diameter, cap)
        G = len(seg_w)
        cnt = lax.population_count(words).astype(jnp.int32)
        incl = jnp.cumsum(cnt)
        n = incl[-1]
        s = jnp.arange(P, dtype=jnp.int32)
        seg = jnp.minimum(jnp.searchsorted(incl, s, side="right"), N * G - 1).astype(jnp.int32)
        q = s - (incl[seg] - cnt[seg])                                 # rank inside the mask
        word = words[seg]
        # position of the q-th set bit: binary search on popcounts of low masks
        lo = jnp.zeros(P, jnp.uint64)
        one = jnp.uint64(1)
        for b in (32, 16, 8, 4, 2, 1):
            cand = lo + jnp.uint64(b)
            low = jnp.where(cand >= 64, ~jnp.uint64(0), (one << jnp.minimum(cand, 63)) - one)
            m = lax.population_count(word & low).astype(jnp.int32)
            lo = jnp.where(m <= q, cand, lo)
        bit = lo.astype(jnp.int32)
        row = seg // G
        g = seg % G
        w_of = jnp.asarray(np.asarray(seg_w, np.int32))[g]
        t = jnp.asarray(np.asarray(seg_c, np.int32))[g] * 64 + bit
        si = windows[0][0](row, t)
        for w in range(1, len(windows)):
            si = jnp.where(w_of == w, windows[w][0](row, t), si)
        j = order[si]
        used = s < n
        pi = jnp.where(used, jnp.maximum(row, j), N).astype(jnp.int32)
        pj = jnp.where(used, jnp.minimum(row, j), N).astype(jnp.int32)
        return (pi, pj), n, over

    def _max_window(self, position):
        """Largest number of particles in a z-window of length 2 rc of one column."""
        p, cxy, col, span, order, skey = self._sweep_setup(position)
        ok, s0, nc, k0 = self._window_starts(p, cxy, span, skey, 0, 0)
        z1 = p[:, 2] + self.cutoff
        c = col.astype(jnp.float64)
        k1 = jnp.searchsorted(skey, c * span + jnp.minimum(z1, float(self.box[2])), side="left") - s0
        cnt = k1 - k0
        if self.scene.periodic_z:
            cnt = jnp.where(cnt < 0, cnt + nc, cnt)
            extra = jnp.where(z1 > self.scene.cylinder.L,
                              jnp.searchsorted(skey, c * span + z1 - self.scene.cylinder.L) - s0, 0)
            cnt = cnt + extra
        return jnp.max(cnt)

    # -- shared (traced) ----------------------------------------------------------
    def _prune(self, pos, diam, i, j, cap_pairs):
        """Keep candidates with r < d_ij + skin; compact into the pair array."""
        N = pos.shape[0]
        valid = (i < N) & (j < N)
        ic = jnp.minimum(i, N - 1)
        jc = jnp.minimum(j, N - 1)
        d = self.disp(pos[ic], pos[jc])
        reach = 0.5 * (diam[ic] + diam[jc]) + self.scene.skin
        keep = valid & (jnp.sum(d * d, -1) < reach * reach)
        n = jnp.sum(keep.astype(jnp.int32))
        slot = jnp.where(keep, jnp.cumsum(keep.astype(jnp.int32)) - 1, cap_pairs)
        # store the larger index as i so that pair identity (i, j) is canonical
        hi_ = jnp.maximum(ic, jc)
        lo_ = jnp.minimum(ic, jc)
        pi = jnp.full((cap_pairs,), N, jnp.int32).at[slot].set(hi_.astype(jnp.int32), mode="drop")
        pj = jnp.full((cap_pairs,), N, jnp.int32).at[slot].set(lo_.astype(jnp.int32), mode="drop")
        return (pi, pj), n

    def _build(self, template, position, diameter, old, cap: Capacity, active=None):
        position = lax.stop_gradient(position)
        N = position.shape[0]
        if self.method == "native":
            no = jnp.full((1,), N, jnp.int32)
            oi, oj = (old.i, old.j) if old is not None else (no, no)
            pi, pj, src, n = native.build_pairs(self._geometry, self.scene.periodic_z, position, diameter, oi, oj,
                                                cap.pairs, active)
            err = jnp.where(n > cap.pairs, ERR_PAIR_OVERFLOW, 0)
            u = None
            if old is not None and old.u is not None:
                # exact copy of the old slot's u (a gather, so gradients flow through the carry)
                u = jnp.where((src >= 0)[:, None], old.u[jnp.maximum(src, 0)], 0.0)
            return Pairs(pi, pj, u), err.astype(jnp.int32), n
        if self.method == "sweep":
            (pi, pj), n, over = self.sweep_pairs(position, diameter, cap)
            err = jnp.where(over, ERR_NEIGHBOUR_OVERFLOW, 0)
        else:
            nb = self.fns.update(self._boxed(position), template)
            from jax_md import partition
            err = jnp.where(nb.error.code & partition.PEC.NEIGHBOR_LIST_OVERFLOW, ERR_NEIGHBOUR_OVERFLOW, 0)
            err = err | jnp.where(nb.error.code & partition.PEC.CELL_LIST_OVERFLOW, ERR_CELL_OVERFLOW, 0)
            j, i = nb.idx[0], nb.idx[1]
            (pi, pj), n = self._prune(position, diameter, i, j, cap.pairs)
        err = err | jnp.where(n > cap.pairs, ERR_PAIR_OVERFLOW, 0)
        u = None
        if old is not None and old.u is not None:
            u = carry_history(old.i, old.j, old.u, pi, pj, N)
        return Pairs(pi, pj, u), err.astype(jnp.int32), n

    def lists(self, position, cap: Capacity) -> "PairList":
        return PairList(cap, self.template(position, cap))

    def build(self, lists: "Lists", position, diameter, old: Pairs | None, active=None):
        """Rebuild the pair array at ``position``, carrying history from ``old``.

        ``active``: where False (a batch member that keeps its old pairs), the native builder skips
        the work and returns an empty array the caller discards; the other builders build anyway.
        Returns (Pairs, error bits)."""
        pairs, err, _ = self._build(lists.template, position, diameter, old, lists.cap, active)
        return pairs, err


@dataclass(frozen=True)
class PairList:
    """The static part of the neighbour structure, closed over by the compiled step:
    capacities and, for the jax-md builder, its template.  The dynamic pair array is
    ``State.pairs``; an overflow sets a bit in ``State.error``."""
    cap: Capacity
    template: object = None   # jax-md NeighborList (jaxmd builder) or None


Lists = PairList   # the earlier name


def sort_with_index(key, max_key: int):
    """(sorted keys, permutation) for non-negative int64 keys < max_key.

    XLA's argsort is ~6x slower than a plain sort on CPU, so where the bits
    allow, the slot index is packed into the low bits of the key."""
    require("sort_with_index (int64 keys)")
    n = key.shape[0]
    bits = max(1, int(n).bit_length())
    if int(max_key).bit_length() + bits <= 62:
        packed = jnp.sort((key << bits) | jnp.arange(n, dtype=jnp.int64))
        return packed >> bits, (packed & ((1 << bits) - 1)).astype(jnp.int32)
    order = jnp.argsort(key)
    return key[order], order


def carry_history(old_i, old_j, old_u, new_i, new_j, n_particles: int = 1 << 31):
    """History of the new pair slots, copied exactly from the old slot of the same pair.

    Pair identity is the key i * (N+1) + j; old keys are sorted once and the
    new ones looked up with a binary search (no N^2 table)."""
    P = old_i.shape[0]
    m = int(n_particles) + 1
    ko = old_i.astype(jnp.int64) * m + old_j.astype(jnp.int64)
    kn = new_i.astype(jnp.int64) * m + new_j.astype(jnp.int64)
    ks, order = sort_with_index(ko, m * m)
    pos = jnp.minimum(jnp.searchsorted(ks, kn), P - 1)
    found = ks[pos] == kn
    return jnp.where(found[:, None], old_u[order[pos]], 0.0)


def needs_rebuild(disp, position, ref_position, skin):
    d = disp(position, ref_position)
    return jnp.max(jnp.sum(d * d, -1)) > (0.5 * skin) ** 2
