// jaxgran native neighbour builder: the pair array within d_ij + skin, from a 3-D
// cell list (half-shell stencil), and the history carry by pair identity.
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
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

template <ffi::DataType T>
ffi::Error Build(ffi::ThreadPool pool, ffi::Buffer<T> pos_b, ffi::Buffer<T> diam_b, ffi::Buffer<ffi::S32> oi_b,
                 ffi::Buffer<ffi::S32> oj_b, ffi::Buffer<ffi::F64> geo_b, ffi::ResultBuffer<ffi::S32> ni_b,
                 ffi::ResultBuffer<ffi::S32> nj_b, ffi::ResultBuffer<ffi::S32> src_b,
                 ffi::ResultBuffer<ffi::S32> count_b, int64_t periodic) {
  using R = ffi::NativeType<T>;
  const int64_t N = diam_b.element_count();
  const int64_t P = ni_b->element_count();
  const int64_t Po = oi_b.element_count();
  const R* pos = pos_b.typed_data();
  const R* diam = diam_b.typed_data();
  const int32_t* oi = oi_b.typed_data();
  const int32_t* oj = oj_b.typed_data();
  const double* g = geo_b.typed_data();  // lo[3], box[3], cell[3] (>= cutoff), skin
  const double skin = g[9];
  int32_t* ni = ni_b->typed_data();
  int32_t* nj = nj_b->typed_data();
  int32_t* src = src_b->typed_data();
  if (pos_b.element_count() != size_t(3 * N))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3)");

  int64_t nc[3];
  for (int k = 0; k < 3; ++k) nc[k] = std::max<int64_t>(1, int64_t(std::floor(g[3 + k] / g[6 + k])));
  if (periodic && nc[2] < 3) nc[2] = 1;  // wrapped neighbours must be distinct cells
  const double L = g[5];
  // boxed coordinates (as NeighbourBuilder._boxed: shift, wrap z if periodic, clamp)
  std::vector<double> x(3 * N);
  std::vector<int64_t> cell(N);
  for (int64_t i = 0; i < N; ++i) {
    int64_t c[3];
    for (int k = 0; k < 3; ++k) {
      double v = double(pos[3 * i + k]) - g[k];
      if (k == 2 && periodic) v = v - L * std::floor(v / L);
      v = std::min(std::max(v, 0.0), g[3 + k] * (1 - 1e-6));
      x[3 * i + k] = v;
      c[k] = std::min<int64_t>(nc[k] - 1, int64_t(v / (g[3 + k] / nc[k])));
    }
    cell[i] = (c[0] * nc[1] + c[1]) * nc[2] + c[2];
  }
  const int64_t NC = nc[0] * nc[1] * nc[2];
  std::vector<int32_t> start(NC + 1, 0), members(N);
  for (int64_t i = 0; i < N; ++i) start[cell[i] + 1]++;
  for (int64_t c = 0; c < NC; ++c) start[c + 1] += start[c];
  {
    std::vector<int32_t> fill(start.begin(), start.end() - 1);
    for (int64_t i = 0; i < N; ++i) members[fill[cell[i]]++] = int32_t(i);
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

  // particles in cell order, coordinates contiguous: the candidate loops stream memory
  std::vector<double> xs(N), ys(N), zs(N), rs(N);
  for (int64_t m = 0; m < N; ++m) {
    const int32_t i = members[m];
    xs[m] = x[3 * i]; ys[m] = x[3 * i + 1]; zs[m] = x[3 * i + 2]; rs[m] = 0.5 * double(diam[i]);
  }
  // half shell: the own cell (later members only) and the 13 cells lexicographically after it
  int offs[13][3];
  int no = 0;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz)
        if (dx > 0 || (dx == 0 && dy > 0) || (dx == 0 && dy == 0 && dz > 0)) {
          offs[no][0] = dx; offs[no][1] = dy; offs[no][2] = dz; ++no;
        }
  struct Found { int32_t i, j; };
  auto sweep = [&](int64_t c0, int64_t c1, std::vector<Found>& out) {
    for (int64_t c = c0; c < c1; ++c) {
      const int32_t a0 = start[c], a1 = start[c + 1];
      if (a0 == a1) continue;
      const int64_t cx = c / (nc[1] * nc[2]), cy = (c / nc[2]) % nc[1], cz = c % nc[2];
      int32_t nb0[14], nb1[14];
      int nn = 0;
      for (int k = 0; k < no; ++k) {
        const int64_t ax = cx + offs[k][0], ay = cy + offs[k][1];
        int64_t az = cz + offs[k][2];
        if (ax < 0 || ax >= nc[0] || ay < 0 || ay >= nc[1]) continue;
        if (periodic) {
          if (nc[2] == 1 && offs[k][2] != 0) continue;   // one cell holds all of z
          az = (az + nc[2]) % nc[2];
        } else if (az < 0 || az >= nc[2]) {
          continue;
        }
        const int64_t cc = (ax * nc[1] + ay) * nc[2] + az;
        if (start[cc] < start[cc + 1]) { nb0[nn] = start[cc]; nb1[nn] = start[cc + 1]; ++nn; }
      }
      for (int32_t a = a0; a < a1; ++a) {
        const double xa = xs[a], ya = ys[a], za = zs[a], ra = rs[a] + skin;
        auto scan = [&](int32_t b0, int32_t b1) {
          for (int32_t b = b0; b < b1; ++b) {
            const double ex = xa - xs[b], ey = ya - ys[b];
            double ez = za - zs[b];
            if (periodic) ez = ez - L * std::nearbyint(ez / L);
            const double reach = ra + rs[b];
            if (ex * ex + ey * ey + ez * ez < reach * reach) {
              const int32_t i = members[a], j = members[b];
              out.push_back(i > j ? Found{i, j} : Found{j, i});
            }
          }
        };
        scan(a + 1, a1);
        for (int k = 0; k < nn; ++k) scan(nb0[k], nb1[k]);
      }
    }
  };
  // split the cells over two threads with about equal particle counts; outputs are
  // concatenated in cell order, so the pair array does not depend on thread timing
  const int64_t nt = (N >= 2048 && pool.num_threads() > 1) ? 2 : 1;
  std::vector<std::vector<Found>> found(nt);
  for (auto& f : found) f.reserve(size_t(8 * N / nt + 64));
  if (nt == 1) {
    sweep(0, NC, found[0]);
  } else {
    const int32_t half = int32_t(N / 2);
    const int64_t cmid = std::upper_bound(start.begin(), start.end(), half) - start.begin() - 1;
    std::atomic<int> done{0};
    pool.Schedule([&] { sweep(cmid, NC, found[1]); done.store(1, std::memory_order_release); });
    sweep(0, cmid, found[0]);
    while (!done.load(std::memory_order_acquire)) {
    }
  }
  int64_t n = 0;
  for (auto& f : found) {
    for (const Found& q : f) {
      if (n < P) {
        ni[n] = q.i;
        nj[n] = q.j;
        int32_t s = -1;
        for (int32_t k = ostart[q.i]; k < ostart[q.i + 1]; ++k)
          if (oj[oslot[k]] == q.j) { s = oslot[k]; break; }
        src[n] = s;
      }
      ++n;
    }
  }
  for (int64_t s = std::min(n, P); s < P; ++s) {
    ni[s] = int32_t(N);
    nj[s] = int32_t(N);
    src[s] = -1;
  }
  count_b->typed_data()[0] = int32_t(std::min<int64_t>(n, INT32_MAX));
  return ffi::Error::Success();
}

}  // namespace

#define JAXGRAN_BIND_BUILD(DT)                                                                 \
  ffi::Ffi::Bind()                                                                             \
      .Ctx<ffi::ThreadPool>()                                                                  \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                                           \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::F64>>()  \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()  \
      .Ret<ffi::Buffer<ffi::S32>>()                                                            \
      .Attr<int64_t>("periodic")

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_build_pairs_f32, Build<ffi::F32>, JAXGRAN_BIND_BUILD(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_build_pairs_f64, Build<ffi::F64>, JAXGRAN_BIND_BUILD(ffi::F64));
