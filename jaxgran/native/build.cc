// jaxgran native neighbour builder: the pair array within d_ij + skin, from a 3-D
// column sweep (x-y columns, z-sorted, half shell), and the history carry by pair identity.
//
// Contract (the same as jaxgran/neighbours.py NeighbourBuilder.build, checked
// against brute force and the jnp builders in tests/test_native.py):
//   * every pair with |r_ij| < (d_i + d_j)/2 + skin appears exactly once, as
//     (i, j) with i > j; unused slots hold i = j = N;
//   * count = number of such pairs, even when it exceeds the capacity P (the
//     caller flags the overflow, grows P and replays);
//   * src[s] = slot of the same pair in the old array, or -1 (history is then
//     gathered in jnp, so gradients flow through the carry).
// The test runs in double precision whatever the state's dtype, as the jnp
// sweep builder does.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "parallel.h"
#include "xla/ffi/api/ffi.h"
#if defined(__AVX512F__) && defined(__FMA__)
#include <immintrin.h>
#define JAXGRAN_SWEEP_AVX512 1
#elif defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define JAXGRAN_SWEEP_AVX2 1
#endif
// the candidate test reads this many lanes past a window's end (padding of the sorted arrays)
constexpr int SWEEP_PAD = 8;
constexpr double kInf = std::numeric_limits<double>::infinity();

namespace ffi = xla::ffi;

namespace {

#ifdef JAXGRAN_SWEEP_AVX2
// For each 4-bit hit mask, the permutation that packs the hit lanes' (i, j) pairs (two int32 each)
// to the front in lane order: the candidate test's compaction four candidates at a time.
struct PackTable {
  alignas(32) int32_t idx[16][8];
  constexpr PackTable() : idx{} {
    for (int m = 0; m < 16; ++m) {
      int k = 0;
      for (int lane = 0; lane < 4; ++lane)
        if (m & (1 << lane)) { idx[m][k++] = 2 * lane; idx[m][k++] = 2 * lane + 1; }
      while (k < 8) idx[m][k++] = 0;
    }
  }
};
constexpr PackTable kPack{};
#endif

// One member's pair array (a batch runs its members side by side: Build below).  `threads` > 1 lets the
// sweep and the history carry use two fixed chunks each (the same arrays on any number of threads).
template <typename R>
void build_member(ffi::ThreadPool& pool, int64_t threads, const R* pos, const R* diam, int64_t N,
                  const int32_t* oi, const int32_t* oj, int64_t Po, const double* g, int32_t* ni, int32_t* nj,
                  int32_t* src, int64_t P, int32_t* count, bool periodic) {
  using jaxgran::parallel_chunks;
  const double skin = g[9];  // g: lo[3], box[3], cell[3] (>= cutoff), skin
  // x-y columns of width >= cutoff; inside a column particles are sorted by z, so the
  // candidates of particle a in a column are one contiguous z-window (two when it wraps)
  const double cut = g[6];
  const double L = g[5];
  int64_t ncx = std::max<int64_t>(1, int64_t(std::floor(g[3] / cut)));
  int64_t ncy = std::max<int64_t>(1, int64_t(std::floor(g[4] / cut)));
  const double wx = g[3] / ncx, wy = g[4] / ncy;
  const double zb_w = 0.25 * cut;                        // fine z bins: the counting sort is nearly a z sort
  const int64_t nzb = std::max<int64_t>(1, int64_t(std::ceil(g[5] / zb_w)));
  const int64_t NCOL = ncx * ncy;
  // a boxed z's fine bin: the sort key's and the sweep's windows' (they must agree for the windows to hold their
  // candidates); below zero (a window's lower end) is bin 0
  auto zbin = [=](double z) { return z <= 0 ? int64_t(0) : std::min<int64_t>(nzb - 1, int64_t(z / zb_w)); };
  std::vector<double> bx(3 * N);
  std::vector<int64_t> key(N);
  double rmax = 0;
  for (int64_t i = 0; i < N; ++i) {
    // boxed coordinates (as NeighbourBuilder._boxed: shift, wrap z if periodic, clamp)
    for (int k = 0; k < 3; ++k) {
      double v = double(pos[3 * i + k]) - g[k];
      if (k == 2 && periodic) v = v - L * std::floor(v / L);
      bx[3 * i + k] = std::min(std::max(v, 0.0), g[3 + k] * (1 - 1e-6));
    }
    const int64_t cx = std::min<int64_t>(ncx - 1, int64_t(bx[3 * i] / wx));
    const int64_t cy = std::min<int64_t>(ncy - 1, int64_t(bx[3 * i + 1] / wy));
    const int64_t zb = zbin(bx[3 * i + 2]);
    key[i] = (cx * ncy + cy) * nzb + zb;
    rmax = std::max(rmax, 0.5 * double(diam[i]));
  }
  // members and the sorted coordinates carry padding entries: the candidate test reads 4 or 8 at a time
  std::vector<int32_t> kstart(NCOL * nzb + 1, 0), members(N + SWEEP_PAD, 0);
  for (int64_t i = 0; i < N; ++i) kstart[key[i] + 1]++;
  for (int64_t k = 0; k < NCOL * nzb; ++k) kstart[k + 1] += kstart[k];
  {
    std::vector<int32_t> fill(kstart.begin(), kstart.end() - 1);
    for (int64_t i = 0; i < N; ++i) members[fill[key[i]]++] = int32_t(i);
  }
  std::vector<int32_t> cstart(NCOL + 1);
  for (int64_t c = 0; c <= NCOL; ++c) cstart[c] = kstart[c * nzb];
  std::vector<double> xs(N + SWEEP_PAD, 0.0), ys(N + SWEEP_PAD, 0.0), zs(N + SWEEP_PAD, 0.0), rs(N + SWEEP_PAD, 0.0);
  for (int64_t m = 0; m < N; ++m) {
    const int32_t i = members[m];
    xs[m] = bx[3 * i]; ys[m] = bx[3 * i + 1]; zs[m] = bx[3 * i + 2]; rs[m] = 0.5 * double(diam[i]);
  }
  // insertion sort by z inside each column (only within-bin disorder is left)
  for (int64_t c = 0; c < NCOL; ++c) {
    for (int32_t m = cstart[c] + 1; m < cstart[c + 1]; ++m) {
      int32_t q = m;
      while (q > cstart[c] && zs[q - 1] > zs[q]) {
        std::swap(zs[q - 1], zs[q]); std::swap(xs[q - 1], xs[q]); std::swap(ys[q - 1], ys[q]);
        std::swap(rs[q - 1], rs[q]); std::swap(members[q - 1], members[q]);
        --q;
      }
    }
  }
  // old pairs grouped by i (CSR) for the history lookup
  std::vector<int32_t> ostart(N + 2, 0), oslot;
  for (int64_t s = 0; s < Po; ++s)
    if (oi[s] >= 0 && oi[s] < N) ostart[oi[s] + 1]++;
  for (int64_t i = 0; i <= N; ++i) ostart[i + 1] += ostart[i];
  oslot.resize(ostart[N + 1] > 0 ? ostart[N + 1] : 1);
  {
    std::vector<int32_t> fill(ostart.begin(), ostart.end() - 1);
    for (int64_t s = 0; s < Po; ++s)
      if (oi[s] >= 0 && oi[s] < N) oslot[fill[oi[s]]++] = int32_t(s);
  }

  struct Found { int32_t i, j; };
  static_assert(sizeof(Found) == 8, "the vector sweeps store a hit as one 64-bit lane");
  // half shell of columns: the own column (later in z only) and 4 of the 8 neighbours
  const int nbo[4][2] = {{1, -1}, {1, 0}, {1, 1}, {0, 1}};
  const double* X = xs.data();
  const double* Y = ys.data();
  const double* Z = zs.data();
  const double* RS = rs.data();
  const int32_t* M = members.data();
  auto sweep = [=, &cstart, &kstart](int64_t c0, int64_t c1, std::vector<Found>& out) {
    size_t n = 0;
    out.resize(size_t(4 * N + 1024));
    // candidates b in [b0, b1) of particle a, partner images at z_b + zsh; hits are appended
    // without a branch
    // zlo <= z_b < zhi: the z range of the window whose bounds were walked exactly (the bins' windows below
    // are wider: their extra candidates are masked off here, so the same pairs come out in the same order)
    auto window = [&](int32_t a, int32_t b0, int32_t b1, double zsh, double zlo, double zhi) {
      if (b1 <= b0) return;
      if (n + size_t(b1 - b0) + SWEEP_PAD > out.size()) out.resize(2 * out.size() + size_t(b1 - b0) + SWEEP_PAD);
      Found* o = out.data();
      const double xa = X[a], ya = Y[a], za = Z[a] - zsh, ra = RS[a] + skin;
      const int32_t ia = M[a];
#if defined(JAXGRAN_SWEEP_AVX512)
      // eight candidates per step, the AVX2 path's operations in wider lanes (the same r^2, the same strict
      // test, so the same pairs in the same order); each hit's (i, j) is one 64-bit lane (i in its low half,
      // as Found lies in memory), packed by vpcompressq into a register and stored whole (the store's tail
      // is scratch the next store or the final resize drops; the memory form is microcoded on AMD's cores)
      const __m512d vxa = _mm512_set1_pd(xa), vya = _mm512_set1_pd(ya), vza = _mm512_set1_pd(za),
                    vra = _mm512_set1_pd(ra), vzlo = _mm512_set1_pd(zlo), vzhi = _mm512_set1_pd(zhi);
      const __m256i via = _mm256_set1_epi32(ia);
      for (int32_t b = b0; b < b1; b += 8) {
        const __m512d zb = _mm512_loadu_pd(Z + b);
        const __m512d ex = _mm512_sub_pd(vxa, _mm512_loadu_pd(X + b));
        const __m512d ey = _mm512_sub_pd(vya, _mm512_loadu_pd(Y + b));
        const __m512d ez = _mm512_sub_pd(vza, zb);
        const __m512d r2 = _mm512_fmadd_pd(ez, ez, _mm512_fmadd_pd(ey, ey, _mm512_mul_pd(ex, ex)));
        const __m512d reach = _mm512_add_pd(vra, _mm512_loadu_pd(RS + b));
        const __mmask8 inz = _mm512_cmp_pd_mask(zb, vzlo, _CMP_GE_OQ) & _mm512_cmp_pd_mask(zb, vzhi, _CMP_LT_OQ);
        unsigned m = _mm512_mask_cmp_pd_mask(inz, r2, _mm512_mul_pd(reach, reach), _CMP_LT_OQ);
        if (b1 - b < 8) m &= (1u << (b1 - b)) - 1u;
        const __m256i ib = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(M + b));
        const __m512i hi = _mm512_cvtepu32_epi64(_mm256_max_epi32(via, ib));
        const __m512i lo = _mm512_slli_epi64(_mm512_cvtepu32_epi64(_mm256_min_epi32(via, ib)), 32);
        const __m512i packed = _mm512_maskz_compress_epi64(__mmask8(m), _mm512_or_si512(hi, lo));
        _mm512_storeu_si512(reinterpret_cast<void*>(o + n), packed);
        n += size_t(__builtin_popcount(m));
      }
#elif defined(JAXGRAN_SWEEP_AVX2)
      // four candidates per step, the scalar loop's operations lane by lane (r^2 = fma(ez, ez, fma(ey,
      // ey, ex * ex)), as GCC contracts the scalar expression, and the same strict test), so the same
      // pairs in the same order; the hits' (i, j) are packed by a table permutation and stored 4 at a time
      // (the store's tail is scratch the next store or the final resize drops)
      const __m256d vxa = _mm256_set1_pd(xa), vya = _mm256_set1_pd(ya), vza = _mm256_set1_pd(za),
                    vra = _mm256_set1_pd(ra), vzlo = _mm256_set1_pd(zlo), vzhi = _mm256_set1_pd(zhi);
      const __m128i via = _mm_set1_epi32(ia);
      for (int32_t b = b0; b < b1; b += 4) {
        const __m256d zb = _mm256_loadu_pd(Z + b);
        const __m256d ex = _mm256_sub_pd(vxa, _mm256_loadu_pd(X + b));
        const __m256d ey = _mm256_sub_pd(vya, _mm256_loadu_pd(Y + b));
        const __m256d ez = _mm256_sub_pd(vza, zb);
        const __m256d r2 = _mm256_fmadd_pd(ez, ez, _mm256_fmadd_pd(ey, ey, _mm256_mul_pd(ex, ex)));
        const __m256d reach = _mm256_add_pd(vra, _mm256_loadu_pd(RS + b));
        const __m256d inz = _mm256_and_pd(_mm256_cmp_pd(zb, vzlo, _CMP_GE_OQ), _mm256_cmp_pd(zb, vzhi, _CMP_LT_OQ));
        int m = _mm256_movemask_pd(_mm256_and_pd(inz, _mm256_cmp_pd(r2, _mm256_mul_pd(reach, reach), _CMP_LT_OQ)));
        if (b1 - b < 4) m &= (1 << (b1 - b)) - 1;
        const __m128i ib = _mm_loadu_si128(reinterpret_cast<const __m128i*>(M + b));
        const __m128i hi = _mm_max_epi32(via, ib), lo = _mm_min_epi32(via, ib);
        const __m256i pr = _mm256_set_m128i(_mm_unpackhi_epi32(hi, lo), _mm_unpacklo_epi32(hi, lo));
        const __m256i packed =
            _mm256_permutevar8x32_epi32(pr, _mm256_load_si256(reinterpret_cast<const __m256i*>(kPack.idx[m])));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(o + n), packed);
        n += size_t(__builtin_popcount(unsigned(m)));
      }
#else
      for (int32_t b = b0; b < b1; ++b) {
        const double ex = xa - X[b], ey = ya - Y[b], ez = za - Z[b];
        const double reach = ra + RS[b];
        const int32_t ib = M[b];
        o[n] = ia > ib ? Found{ia, ib} : Found{ib, ia};
        n += (ex * ex + ey * ey + ez * ez < reach * reach) & (Z[b] >= zlo) & (Z[b] < zhi);
      }
#endif
    };
    // Windows use the largest reach Rm for every particle: one z range per particle, read from the bins
    // (below), and the periodic images' walked bounds only move forward as z grows along the own column.
    const double Rm = 2 * rmax + skin;
    for (int64_t c = c0; c < c1; ++c) {
      const int32_t a0 = cstart[c], a1 = cstart[c + 1];
      if (a0 == a1) continue;
      const int64_t cx = c / ncy, cy = c % ncy;
      int32_t nb0[4], nb1[4];
      int64_t nbc[4];   // each neighbour column's range and its first bin
      int nn = 0;
      for (int k = 0; k < 4; ++k) {
        const int64_t ax = cx + nbo[k][0], ay = cy + nbo[k][1];
        if (ax < 0 || ax >= ncx || ay < 0 || ay >= ncy) continue;
        const int64_t cc = ax * ncy + ay;
        if (cstart[cc] < cstart[cc + 1]) { nb0[nn] = cstart[cc]; nb1[nn] = cstart[cc + 1]; nbc[nn] = cc * nzb; ++nn; }
      }
      int32_t lo[4], hi[4], tl[4], hd[4];
      for (int k = 0; k < nn; ++k) { lo[k] = hi[k] = tl[k] = nb0[k]; hd[k] = nb0[k]; }
      int32_t ownw = a0;
      // Each direct window's bounds are read from the counting sort's z bins (kstart: a bin's particles are
      // contiguous and, after the insertion sort, z-ordered within their column): from the start of the bin
      // holding za - Rm to the end of the one holding za + Rm, two loads per window, no walk. The window is up to
      // a bin wider at each end; `window` masks those candidates off by the walked window's own z tests, so the
      // pairs and their order are the walk's. (Walking was a quarter of the sweep's samples: chains of dependent
      // loads.) The periodic images near the ends still walk: they start where the direct windows' exact
      // bounds end (lo, hi below), walked only for the particles whose reach wraps (a skipped step is caught up
      // at the next use: each bound only moves forward).
      const int32_t* ks = kstart.data();
      const int64_t own_bins = c * nzb;
      for (int32_t a = a0; a < a1; ++a) {
        const double za = Z[a];
        const double zlo = za - Rm, zhi = za + Rm;
        const int64_t blo = zbin(zlo), bhi = zbin(zhi) + 1;
        // own column, forward in z
        window(a, a + 1, std::max<int32_t>(a + 1, ks[own_bins + bhi]), 0.0, -kInf, zhi);
        const bool below = periodic && za - Rm < 0, above = periodic && za + Rm > L;
        if (above) {   // (for any other particle this window is empty: z_b + L >= L >= za + Rm)
          while (ownw < a && Z[ownw] + L < za + Rm) ++ownw;
          window(a, a0, std::min(ownw, a), L, -kInf, kInf);        // images one period above
        }
        // neighbour columns: the window |dz| < Rm, wrapped at the ends when periodic
        for (int k = 0; k < nn; ++k) {
          window(a, ks[nbc[k] + blo], ks[nbc[k] + bhi], 0.0, zlo, zhi);
          if (below || above) {
            while (lo[k] < nb1[k] && Z[lo[k]] < za - Rm) ++lo[k];
            if (hi[k] < lo[k]) hi[k] = lo[k];
            while (hi[k] < nb1[k] && Z[hi[k]] < za + Rm) ++hi[k];
          }
          if (below) {
            while (tl[k] < nb1[k] && Z[tl[k]] < za - Rm + L) ++tl[k];
            window(a, std::max(tl[k], hi[k]), nb1[k], -L, -kInf, kInf);   // images one period below
          }
          if (above) {
            while (hd[k] < nb1[k] && Z[hd[k]] < za + Rm - L) ++hd[k];
            window(a, nb0[k], std::min(hd[k], lo[k]), L, -kInf, kInf);    // images one period above
          }
        }
      }
    }
    out.resize(n);
  };
  // split the columns over two threads with about equal particle counts; outputs are
  // concatenated in column order, so the pair array does not depend on thread timing
  const int64_t nt = (N >= 2048 && threads > 1) ? 2 : 1;
  std::vector<std::vector<Found>> found(nt);
  const int64_t cmid = nt == 1 ? NCOL
                     : std::upper_bound(cstart.begin(), cstart.end(), int32_t(N / 2)) - cstart.begin() - 1;
  parallel_chunks(pool, int(nt), int(nt - 1), [&](int k) {
    if (k == 0) sweep(0, cmid, found[0]);
    else sweep(cmid, NCOL, found[1]);
  });
  // the history carry: each new pair's slot in the old array, looked up independently per pair, so
  // fixed chunks of the output (two from 2,048 pairs) run on any number of threads with the same result
  int64_t n = 0;
  for (auto& f : found) n += int64_t(f.size());
  const int64_t nw = std::min(n, P);
  const int64_t hc = (nw >= 2048 && threads > 1) ? 2 : 1;
  const int64_t hchunk = (nw + hc - 1) / hc;
  const size_t n0 = found[0].size();
  // Pairs keep their order from one rebuild to the next wherever particles keep their columns and
  // their z order, so the slot after the last one found is tried first (a hit is one predictable
  // test); a miss falls back to the search among i's old pairs.  A pair is at most once in the old
  // array, so both find the same slot: src does not depend on the guess.
  parallel_chunks(pool, int(hc), int(hc - 1), [&](int k) {
    const int64_t s0 = std::min(nw, k * hchunk), s1 = std::min(nw, (k + 1) * hchunk);
    int64_t next = -1;
    for (int64_t t = s0; t < s1; ++t) {
      const Found& q = size_t(t) < n0 ? found[0][t] : found[1][t - n0];
      ni[t] = q.i;
      nj[t] = q.j;
      int32_t s = -1;
      if (next >= 0 && next < Po && oi[next] == q.i && oj[next] == q.j) {
        s = int32_t(next);
      } else {
        for (int32_t m = ostart[q.i]; m < ostart[q.i + 1]; ++m)
          if (oj[oslot[m]] == q.j) { s = oslot[m]; break; }
      }
      src[t] = s;
      if (s >= 0) next = int64_t(s) + 1;
    }
  });
  for (int64_t s = std::min(n, P); s < P; ++s) {
    ni[s] = int32_t(N);
    nj[s] = int32_t(N);
    src[s] = -1;
  }
  count[0] = int32_t(std::min<int64_t>(n, INT32_MAX));
}

template <ffi::DataType T>
ffi::Error Build(ffi::ThreadPool pool, ffi::Buffer<T> pos_b, ffi::Buffer<T> diam_b, ffi::Buffer<ffi::S32> oi_b,
                 ffi::Buffer<ffi::S32> oj_b, ffi::Buffer<ffi::F64> geo_b, ffi::Buffer<ffi::S32> active_b,
                 ffi::ResultBuffer<ffi::S32> ni_b,
                 ffi::ResultBuffer<ffi::S32> nj_b, ffi::ResultBuffer<ffi::S32> src_b,
                 ffi::ResultBuffer<ffi::S32> count_b, int64_t periodic, int64_t threads) {
  using R = ffi::NativeType<T>;
  // a vmapped batch: B members, each operand's slice b is member b's (batch_size, parallel.h)
  const int64_t B = jaxgran::batch_size(pos_b.dimensions(), 2);
  if (B < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3) (or (..., N, 3) batched)");
  const int64_t N = diam_b.element_count() / B;
  const int64_t P = ni_b->element_count() / B;
  const int64_t Po = oi_b.element_count() / B;
  const int64_t ng = geo_b.element_count() / B;
  if (pos_b.element_count() != size_t(3 * N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3)");
  if (ng < 10) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "geometry must hold lo[3], box[3], cell[3], skin");
  const int64_t na = active_b.element_count() / B;
  if (na < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "active must be (1,) per member");
  jaxgran::batch_members(pool, B, jaxgran::thread_count(pool, threads), [&](int64_t b, int64_t nt) {
    // a member of a batch that does not need the rebuild (its caller keeps its old pairs) skips it
    if (active_b.typed_data()[na * b] == 0) {
      std::fill_n(ni_b->typed_data() + P * b, P, int32_t(N));
      std::fill_n(nj_b->typed_data() + P * b, P, int32_t(N));
      std::fill_n(src_b->typed_data() + P * b, P, int32_t(-1));
      count_b->typed_data()[b] = 0;
      return;
    }
    build_member<R>(pool, nt, pos_b.typed_data() + 3 * N * b, diam_b.typed_data() + N * b, N,
                    oi_b.typed_data() + Po * b, oj_b.typed_data() + Po * b, Po, geo_b.typed_data() + ng * b,
                    ni_b->typed_data() + P * b, nj_b->typed_data() + P * b, src_b->typed_data() + P * b, P,
                    count_b->typed_data() + b, periodic != 0);
  });
  return ffi::Error::Success();
}

}  // namespace

#define JAXGRAN_BIND_BUILD(DT)                                                                 \
  ffi::Ffi::Bind()                                                                             \
      .Ctx<ffi::ThreadPool>()                                                                  \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                                           \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::F64>>()  \
      .Arg<ffi::Buffer<ffi::S32>>()                                                            \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()  \
      .Ret<ffi::Buffer<ffi::S32>>()                                                            \
      .Attr<int64_t>("periodic").Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_build_pairs_f32, Build<ffi::F32>, JAXGRAN_BIND_BUILD(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_build_pairs_f64, Build<ffi::F64>, JAXGRAN_BIND_BUILD(ffi::F64));
