// jaxgran native pair kernel: the pair contact law of jaxgran/contact.py (Eqs. 1-5)
// and its scatter onto particles, as one XLA FFI custom call for the CPU.
//
// Why: XLA:CPU has no multi-output loop fusion, so the pure-jnp pair kernel is
// split into ~25 loops that each recompute or re-read per-pair intermediates, and
// the scatter of forces back onto particles is a separate serial pass.  Here one
// loop over the padded pair array does the law and the accumulation.
//
// The law must stay *bit-for-bit in intent* the same as jaxgran/contact.py and
// jaxgran/integrate.py:Engine.pair_forces (tests/test_native.py compares the two
// paths on a flowing drum bed, every sub-model combination).  Sub-model choices are
// template parameters: a sub-model that is off is absent from the compiled loop.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include "law.h"
#include "parallel.h"
#include "xla/ffi/api/ffi.h"
#if defined(__FMA__) && defined(__SSE4_1__)
#include <immintrin.h>   // the scatter's row updates (lanes_scatter)
#endif

namespace ffi = xla::ffi;

namespace {

using namespace jaxgran;

template <typename T>
struct Args {
  int64_t N, P, S, H;   // H: floats of history per pair (the tangential spring's, then the rolling's)
  const T *pos, *vel, *om, *diam, *tab, *u;
  const int32_t *spec, *pi, *pj;
  T dt, u_reset, eps, L;
  T *unew;
  const T* p4;   // x, y, z, d of each particle in one 16-byte record: the contact test's and the gather's loads
};

// The geometry of slot p and whether it is a contact.  Padding slots and non-contacts forget their
// history (unew = 0) and return false.  Nearly half the used slots (the skin's shell) are not in
// contact: those well beyond reach skip the square root; the margin (1e-4 of d_ij^2) is far above
// rounding, so the exact test decides every slot it lets through as it always did (a NaN fails the
// first comparison and is decided by the exact one, as before).
template <typename T, bool HAS_U, bool PERIODIC>
struct Slot {
  int32_t i, j;
  T rx, ry, rz, r, dij, di, dj;
  inline bool contact(const Args<T>& a, int64_t p) {
    i = a.pi[p];
    j = a.pj[p];
    if (i < a.N && j < a.N) {
      const T* xi = a.pos + 3 * i;
      const T* xj = a.pos + 3 * j;
      rx = xi[0] - xj[0]; ry = xi[1] - xj[1]; rz = xi[2] - xj[2];
      if (PERIODIC) rz = rz - a.L * std::nearbyint(rz / a.L);
      di = a.diam[i]; dj = a.diam[j];
      dij = T(0.5) * (di + dj);
      const T r2 = rx * rx + ry * ry + rz * rz;
      if (!(r2 > dij * dij * T(1.0001))) {
        r = r2 > 0 ? std::sqrt(r2) : T(0);
        if (dij - r > 0) return true;
      }
    }
    if (HAS_U) for (int64_t k = 0; k < a.H; ++k) a.unew[a.H * p + k] = T(0);
    return false;
  }
};

// Pairs [p0, p1) into acc (N x W, W = 6 with spin, 3 without), zeroed by the caller.
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool PERIODIC, int ROLL>
void pair_range(const Args<T>& a, int64_t p0, int64_t p1, T* acc) {
  constexpr bool TANG = FRIC || HIST != HISTORY_NONE;
  constexpr bool HAS_U = HIST != HISTORY_NONE || ROLL != ROLLING_NONE;
  constexpr int UR = HIST != HISTORY_NONE ? HISTORY_FLOATS : 0;   // first column of the rolling history
  constexpr int W = SPIN ? 6 : 3;
  const int64_t S = a.S, H = a.H;
  Slot<T, HAS_U, PERIODIC> sl;
  for (int64_t p = p0; p < p1; ++p) {
    if (!sl.contact(a, p)) continue;
    const int32_t i = sl.i, j = sl.j;
    const T rx = sl.rx, ry = sl.ry, rz = sl.rz, r = sl.r, di = sl.di, dj = sl.dj, dij = sl.dij;
    const T overlap = dij - r;
    T nx = 1, ny = 0, nz = 0;  // coincident centres: push along x
    if (r > 0) { nx = rx / r; ny = ry / r; nz = rz / r; }
    const T* c = a.tab + N_COEFFS * (int64_t(a.spec[i]) * S + a.spec[j]);
    const T k_n = c[C_K_N], gamma_n = c[C_GAMMA_N], gamma_s = c[C_GAMMA_S], mu = c[C_MU], k_s = c[C_K_S];
    const T* vi = a.vel + 3 * i;
    const T* vj = a.vel + 3 * j;
    const T v[3] = {vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]};
    const T n[3] = {nx, ny, nz};
    const T v_n = v[0] * nx + v[1] * ny + v[2] * nz;
    const T reff = T(0.5) * di * dj / (di + dj);        // R_eff = r_i r_j / (r_i + r_j): the normal law's and the rolling's
    const T fn = normal_force<T, NORMAL, DAMP>(k_n, gamma_n, overlap, r, dij, v_n, a.eps, c, reff);
    T fx = fn * nx, fy = fn * ny, fz = fn * nz;
    T* ai = acc + W * int64_t(i);
    T* aj = acc + W * int64_t(j);
    if (TANG) {
      T sv[3] = {v[0] - v_n * nx, v[1] - v_n * ny, v[2] - v_n * nz};
      const T wi = di / (di + dj), wj = T(1) - wi;
      if (SPIN) {                                         // Eq. 4
        const T* oi = a.om + 3 * i;
        const T* oj = a.om + 3 * j;
        const T ox = wi * oi[0] + wj * oj[0], oy = wi * oi[1] + wj * oj[1], oz = wi * oi[2] + wj * oj[2];
        sv[0] -= oy * rz - oz * ry;
        sv[1] -= oz * rx - ox * rz;
        sv[2] -= ox * ry - oy * rx;
      }
      T t[3];
      T u[3] = {0, 0, 0};
      if (HIST != HISTORY_NONE) { u[0] = a.u[H * p]; u[1] = a.u[H * p + 1]; u[2] = a.u[H * p + 2]; }
      tangential_force<T, FRIC, HIST>(gamma_s, mu, k_s, std::fabs(fn), sv, n, u, a.dt, a.u_reset, t);
      if (HIST != HISTORY_NONE) { a.unew[H * p] = u[0]; a.unew[H * p + 1] = u[1]; a.unew[H * p + 2] = u[2]; }
      const T tx = t[0], ty = t[1], tz = t[2];
      fx += tx; fy += ty; fz += tz;
      if (SPIN) {
        const T ax = ry * tz - rz * ty, ay = rz * tx - rx * tz, az = rx * ty - ry * tx;
        ai[3] -= wi * ax; ai[4] -= wi * ay; ai[5] -= wi * az;
        aj[3] -= wj * ax; aj[4] -= wj * ay; aj[5] -= wj * az;
      }
    }
    if (ROLL != ROLLING_NONE && SPIN) {  // rolling resistance (law.h)
      const T* oi = a.om + 3 * i;
      const T* oj = a.om + 3 * j;
      const T w[3] = {oi[0] - oj[0], oi[1] - oj[1], oi[2] - oj[2]};
      T tr[3];
      rolling_torque<T, ROLL>(c, std::fabs(fn), w, n, reff, a.u + H * p + UR,
                              a.unew + H * p + UR, a.dt, tr);
      ai[3] += tr[0]; ai[4] += tr[1]; ai[5] += tr[2];
      aj[3] -= tr[0]; aj[4] -= tr[1]; aj[5] -= tr[2];
    }
    ai[0] += fx; ai[1] += fy; ai[2] += fz;
    aj[0] -= fx; aj[1] -= fy; aj[2] -= fz;
  }
}

// The same law, SIMD-friendly: the slot loop finds the contacts and gathers each one's inputs into
// a block of BLOCK lanes (structure of arrays); a branch-free loop over the lanes evaluates the law
// (the compiler vectorises it: no calls, selects for every branch, -fno-math-errno for the square
// roots); the forces and torques are then scattered in slot order, so every particle sums its
// contributions in the order of the scalar loop.  Rolling resistance and the normal laws outside the
// registry's normal_in_lanes (they read R_eff, cohesion or the distance itself) keep the
// scalar loop (pair_range).
constexpr int BLOCK = 16;

template <typename T>
struct Lanes {
  // the fields the gather fills hold two blocks: the vector gather (gather16) appends a run's contacts
  // sixteen slots at a time, and what passes the first block waits in the second for the next one
  alignas(64) T rx[2 * BLOCK], ry[2 * BLOCK], rz[2 * BLOCK], r2[2 * BLOCK], di[2 * BLOCK], dj[2 * BLOCK];
  alignas(64) T vx[BLOCK], vy[BLOCK], vz[BLOCK];
  alignas(64) T oix[BLOCK], oiy[BLOCK], oiz[BLOCK], ojx[BLOCK], ojy[BLOCK], ojz[BLOCK];
  alignas(64) T kn[BLOCK], gn[BLOCK], gs[BLOCK], mu[BLOCK], ks[BLOCK];
  alignas(64) T u0[2 * BLOCK], u1[2 * BLOCK], u2[2 * BLOCK];
  alignas(64) T fx[BLOCK], fy[BLOCK], fz[BLOCK], ax[BLOCK], ay[BLOCK], az[BLOCK], wi[BLOCK], wj[BLOCK];
  alignas(64) int32_t slot[2 * BLOCK], i[2 * BLOCK], j[2 * BLOCK];
  alignas(64) int32_t cls[2 * BLOCK];   // each lane's species pair (spec_i * S + spec_j): its coefficient row
};

// The lanes' coefficients (k_n, gamma_n, gamma_s, mu, k_s) from their species pairs.  With AVX-512, float32
// and at most 16 species pairs (S <= 4; the study has 2), each coefficient's column of the table is one
// register and a block's 16 values are one permute by the pairs' indices; otherwise the rows are read lane by
// lane.  The same values either way (copies of the table's entries); the five loads and stores per contact
// that they replace sat behind the species loads' latency in the gather (6 % of it in the samples).
template <typename T>
struct Coefficients {
  const T* tab;
#if defined(__AVX512F__)
  bool in_registers = false;
  __m512 col[5];
#endif
  Coefficients(const T* t, int64_t S) : tab(t) {
#if defined(__AVX512F__)
    if constexpr (std::is_same_v<T, float>) {
      if (S * S <= 16) {
        in_registers = true;
        const int which[5] = {C_K_N, C_GAMMA_N, C_GAMMA_S, C_MU, C_K_S};
        for (int c = 0; c < 5; ++c) {
          alignas(64) float v[16] = {0};
          for (int64_t k = 0; k < S * S; ++k) v[k] = t[N_COEFFS * k + which[c]];
          col[c] = _mm512_load_ps(v);
        }
      }
    }
#endif
  }
  inline void fill(Lanes<T>& L) const {
#if defined(__AVX512F__)
    if constexpr (std::is_same_v<T, float>) {
      if (in_registers) {
        const __m512i c = _mm512_load_si512(reinterpret_cast<const void*>(L.cls));
        _mm512_store_ps(L.kn, _mm512_permutexvar_ps(c, col[0]));
        _mm512_store_ps(L.gn, _mm512_permutexvar_ps(c, col[1]));
        _mm512_store_ps(L.gs, _mm512_permutexvar_ps(c, col[2]));
        _mm512_store_ps(L.mu, _mm512_permutexvar_ps(c, col[3]));
        _mm512_store_ps(L.ks, _mm512_permutexvar_ps(c, col[4]));
        return;
      }
    }
#endif
    for (int q = 0; q < BLOCK; ++q) {
      const T* r = tab + N_COEFFS * int64_t(L.cls[q]);
      L.kn[q] = r[C_K_N]; L.gn[q] = r[C_GAMMA_N]; L.gs[q] = r[C_GAMMA_S]; L.mu[q] = r[C_MU]; L.ks[q] = r[C_K_S];
    }
  }
};

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN>
void lanes_law(Lanes<T>& L, T dt, T u_reset, T eps) {
  constexpr bool TANG = FRIC || HIST != HISTORY_NONE;
#pragma GCC ivdep
  for (int q = 0; q < BLOCK; ++q) {
    const T dij = T(0.5) * (L.di[q] + L.dj[q]);   // d_ij in the lanes, not stored per contact: the same operations
    const T r2 = L.r2[q], rx = L.rx[q], ry = L.ry[q], rz = L.rz[q];
    const T r = r2 > 0 ? std::sqrt(r2) : T(0);          // the lanes hold r^2: the root in SIMD
    const T nx = r > 0 ? rx / r : T(1), ny = r > 0 ? ry / r : T(0), nz = r > 0 ? rz / r : T(0);
    const T overlap = dij - r;
    const T v[3] = {L.vx[q], L.vy[q], L.vz[q]};
    const T n[3] = {nx, ny, nz};
    const T v_n = v[0] * nx + v[1] * ny + v[2] * nz;
    // the lanes' laws (normal_in_lanes) read k_n and gamma_n only: no coefficient row passed on, no R_eff
    const T fn = normal_force<T, NORMAL, DAMP>(L.kn[q], L.gn[q], overlap, r, dij, v_n, eps, nullptr, T(0));
    T fx = fn * nx, fy = fn * ny, fz = fn * nz;
    if (TANG) {
      T sv[3] = {v[0] - v_n * nx, v[1] - v_n * ny, v[2] - v_n * nz};
      const T di = L.di[q], dj = L.dj[q];
      const T wi = di / (di + dj), wj = T(1) - wi;
      if (SPIN) {                                         // Eq. 4
        const T ox = wi * L.oix[q] + wj * L.ojx[q], oy = wi * L.oiy[q] + wj * L.ojy[q],
                oz = wi * L.oiz[q] + wj * L.ojz[q];
        sv[0] -= oy * rz - oz * ry;
        sv[1] -= oz * rx - ox * rz;
        sv[2] -= ox * ry - oy * rx;
      }
      T t[3];
      T u[3] = {L.u0[q], L.u1[q], L.u2[q]};
      tangential_force<T, FRIC, HIST>(L.gs[q], L.mu[q], L.ks[q], std::fabs(fn), sv, n, u, dt, u_reset, t);
      L.u0[q] = u[0]; L.u1[q] = u[1]; L.u2[q] = u[2];
      const T tx = t[0], ty = t[1], tz = t[2];
      fx += tx; fy += ty; fz += tz;
      L.ax[q] = ry * tz - rz * ty; L.ay[q] = rz * tx - rx * tz; L.az[q] = rx * ty - ry * tx;
      L.wi[q] = wi; L.wj[q] = wj;
    }
    L.fx[q] = fx; L.fy[q] = fy; L.fz[q] = fz;
  }
}

#if defined(__FMA__) && defined(__SSE4_1__)
// two floats in and out as one 8-byte access, through __m128i (declared may_alias: a double* here would break
// the strict-aliasing rule on float data, and GCC then reorders the accesses -- it did)
inline __m128 lo64(const float* p) { return _mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))); }
inline void store_lo64(float* p, __m128 v) { _mm_storel_epi64(reinterpret_cast<__m128i*>(p), _mm_castps_si128(v)); }
#endif

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN>
void lanes_scatter(const Lanes<T>& L, int nl, const Args<T>& a, T* acc) {
  constexpr bool TANG = FRIC || HIST != HISTORY_NONE;
  constexpr int W = SPIN ? 6 : 3;
  const int64_t H = a.H;
#if defined(__FMA__) && defined(__SSE4_1__)
  // float32 with spin and a tangential force: each particle's row of six (force, torque) updated by one
  // 16-byte and one 8-byte read-modify-write instead of six scalar ones (the scatter was an eighth of the
  // twin's step, most of it loads and stores).  The same operation on every element as the scalar loop:
  // acc + f (or acc - f) for the force, and for the torque the fused acc - w * a that GCC makes of
  // `ai[3] -= wi * ax` there (vfnmadd in its output), so the same bits; each row is always read and written
  // in the same two pieces, so a row read right after it was written is forwarded from the store.
  if constexpr (std::is_same_v<T, float> && TANG && SPIN) {
    alignas(64) float v4[4 * BLOCK], yz[2 * BLOCK];   // per contact (fx, fy, fz, ax) and (ay, az)
    for (int q = 0; q < BLOCK; ++q) {
      v4[4 * q] = L.fx[q]; v4[4 * q + 1] = L.fy[q]; v4[4 * q + 2] = L.fz[q]; v4[4 * q + 3] = L.ax[q];
      yz[2 * q] = L.ay[q]; yz[2 * q + 1] = L.az[q];
    }
    for (int q = 0; q < nl; ++q) {
      const int64_t p = L.slot[q];
      if (HIST != HISTORY_NONE) { a.unew[H * p] = L.u0[q]; a.unew[H * p + 1] = L.u1[q]; a.unew[H * p + 2] = L.u2[q]; }
      float* ai = acc + 6 * int64_t(L.i[q]);
      float* aj = acc + 6 * int64_t(L.j[q]);
      const __m128 v = _mm_load_ps(v4 + 4 * q);
      const __m128 t2 = lo64(yz + 2 * q);
      const __m128 wi = _mm_set1_ps(L.wi[q]), wj = _mm_set1_ps(L.wj[q]);
      const __m128 i0 = _mm_loadu_ps(ai);
      _mm_storeu_ps(ai, _mm_blend_ps(_mm_add_ps(i0, v), _mm_fnmadd_ps(wi, v, i0), 0x8));
      store_lo64(ai + 4, _mm_fnmadd_ps(wi, t2, lo64(ai + 4)));
      const __m128 j0 = _mm_loadu_ps(aj);
      _mm_storeu_ps(aj, _mm_blend_ps(_mm_sub_ps(j0, v), _mm_fnmadd_ps(wj, v, j0), 0x8));
      store_lo64(aj + 4, _mm_fnmadd_ps(wj, t2, lo64(aj + 4)));
    }
    return;
  }
#endif
  for (int q = 0; q < nl; ++q) {
    const int64_t p = L.slot[q];
    if (HIST != HISTORY_NONE) { a.unew[H * p] = L.u0[q]; a.unew[H * p + 1] = L.u1[q]; a.unew[H * p + 2] = L.u2[q]; }
    T* ai = acc + W * int64_t(L.i[q]);
    T* aj = acc + W * int64_t(L.j[q]);
    if (TANG && SPIN) {
      const T wi = L.wi[q], wj = L.wj[q], ax = L.ax[q], ay = L.ay[q], az = L.az[q];
      ai[3] -= wi * ax; ai[4] -= wi * ay; ai[5] -= wi * az;
      aj[3] -= wj * ax; aj[4] -= wj * ay; aj[5] -= wj * az;
    }
    ai[0] += L.fx[q]; ai[1] += L.fy[q]; ai[2] += L.fz[q];
    aj[0] -= L.fx[q]; aj[1] -= L.fy[q]; aj[2] -= L.fz[q];
  }
}

constexpr int SWEEP = 512;   // slots per run of the contact test (below)

// One run's per-slot geometry, written by the contact test and read by the gather of its contacts: the
// gather copies a contact's separation and diameters from here instead of loading both particles' records
// again and subtracting (the same values: the test's own operations).
template <typename T>
struct Geometry {
  alignas(64) T rx[SWEEP], ry[SWEEP], rz[SWEEP], r2[SWEEP], di[SWEEP], dj[SWEEP], dij[SWEEP];
};

#if defined(__AVX512F__)
// Four registers of four 16-byte rows each (16 particles' x, y, z, d) as four vectors of x, y, z and d:
// a 16 x 4 transpose by two-source permutes.
inline void transpose16(const __m512* R, __m512& X, __m512& Y, __m512& Z, __m512& D) {
  const __m512i xy = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 1, 5, 9, 13, 17, 21, 25, 29);
  const __m512i zd = _mm512_setr_epi32(2, 6, 10, 14, 18, 22, 26, 30, 3, 7, 11, 15, 19, 23, 27, 31);
  const __m512 a = _mm512_permutex2var_ps(R[0], xy, R[1]), b = _mm512_permutex2var_ps(R[2], xy, R[3]);
  const __m512 c = _mm512_permutex2var_ps(R[0], zd, R[1]), d = _mm512_permutex2var_ps(R[2], zd, R[3]);
  X = _mm512_shuffle_f32x4(a, b, 0x44); Y = _mm512_shuffle_f32x4(a, b, 0xEE);
  Z = _mm512_shuffle_f32x4(c, d, 0x44); D = _mm512_shuffle_f32x4(c, d, 0xEE);
}
#endif

#if defined(__AVX512F__) && defined(__AVX512VL__)
constexpr bool ROWS16 = true;
// Sixteen rows of STRIDE floats (the packed records x, y, z, d: STRIDE 4; an (N, 3) array of velocities or
// spins: STRIDE 3) as vectors of their first four columns: a 16-byte load per row, masked to the row's own
// floats (so an (N, 3) array's last row cannot fault; the fourth vector is then zero), transposed.
template <int STRIDE>
inline void rows16(const float* __restrict base, const int32_t* idx, __m512& X, __m512& Y, __m512& Z,
                   __m512& D) {
  static_assert(STRIDE == 3 || STRIDE == 4, "rows of 3 or 4 floats");
  constexpr __mmask8 M = STRIDE == 4 ? 0xF : 0x7;
  __m512 R[4];
  for (int g = 0; g < 4; ++g) {
    __m512 r = _mm512_castps128_ps512(_mm_maskz_loadu_ps(M, base + STRIDE * idx[4 * g]));
    r = _mm512_insertf32x4(r, _mm_maskz_loadu_ps(M, base + STRIDE * idx[4 * g + 1]), 1);
    r = _mm512_insertf32x4(r, _mm_maskz_loadu_ps(M, base + STRIDE * idx[4 * g + 2]), 2);
    r = _mm512_insertf32x4(r, _mm_maskz_loadu_ps(M, base + STRIDE * idx[4 * g + 3]), 3);
    R[g] = r;
  }
  transpose16(R, X, Y, Z, D);
}
#else
constexpr bool ROWS16 = false;
#endif

// A full block's relative velocities and both spins, sixteen lanes at a time (float32 with AVX-512): the
// same subtractions as the scalar gather's (so the same values), from the lanes' own particle indices.
template <typename T, bool SPIN>
inline void motion16(Lanes<T>& L, const Args<T>& a) {
#if defined(__AVX512F__) && defined(__AVX512VL__)
  if constexpr (std::is_same_v<T, float>) {
    __m512 Xi, Yi, Zi, Xj, Yj, Zj, unused;
    rows16<3>(a.vel, L.i, Xi, Yi, Zi, unused);
    rows16<3>(a.vel, L.j, Xj, Yj, Zj, unused);
    _mm512_store_ps(L.vx, _mm512_sub_ps(Xi, Xj));
    _mm512_store_ps(L.vy, _mm512_sub_ps(Yi, Yj));
    _mm512_store_ps(L.vz, _mm512_sub_ps(Zi, Zj));
    if (SPIN) {
      rows16<3>(a.om, L.i, Xi, Yi, Zi, unused);
      rows16<3>(a.om, L.j, Xj, Yj, Zj, unused);
      _mm512_store_ps(L.oix, Xi); _mm512_store_ps(L.oiy, Yi); _mm512_store_ps(L.oiz, Zi);
      _mm512_store_ps(L.ojx, Xj); _mm512_store_ps(L.ojy, Yj); _mm512_store_ps(L.ojz, Zj);
    }
  }
#else
  (void)L; (void)a;
#endif
}

// Which of the slots [p0, p0 + n) are contacts, without a data-dependent branch: the test of
// Slot::contact (the same operations, so the same decisions: a padding slot is none, a NaN distance is
// a contact at r = 0 as on the scalar path), and each slot's geometry (g), which the lanes reuse.  Nearly
// half the used slots are the skin's shell: as a branch the test was mispredicted about as often as not.
// Each side is one 16-byte load (x, y, z, d packed per particle).  With AVX-512 (float32, not periodic)
// sixteen slots at a time: their records transposed into lanes (rows16), the same subtractions, and
// r^2 by the FMAs GCC gives the scalar expression (r^2 = fma(rz, rz, fma(rx, rx, ry * ry)), read from its
// output), so the same bits; elsewhere the scalar loop (a vectorised test with AVX2 gathers was slower).
// Two passes: the loads and r^2, then the roots and the test over the whole run in SIMD lanes.  The
// operations are the same as in one pass (an IEEE root is exact to the last bit in either form), so the
// decisions are too; the root's latency no longer sits in every slot's chain.
template <typename T, bool PERIODIC>
inline void contact_flags(const Args<T>& a, int64_t p0, int n, int32_t* __restrict flag, Geometry<T>& g) {
  const int32_t N = int32_t(a.N);
  const int32_t* __restrict pi = a.pi + p0;
  const int32_t* __restrict pj = a.pj + p0;
  const T* __restrict p4 = a.p4;
  const T L = a.L;
  int q = 0;
#if defined(__AVX512F__) && defined(__AVX512VL__)
  if constexpr (std::is_same_v<T, float> && !PERIODIC) {
    const __m512i vN = _mm512_set1_epi32(N), one = _mm512_set1_epi32(1);
    const __m512 half = _mm512_set1_ps(0.5f);
    alignas(64) int32_t ii[16], jj[16];
    for (; q + 16 <= n; q += 16) {
      const __m512i I0 = _mm512_loadu_si512(reinterpret_cast<const void*>(pi + q));
      const __m512i J0 = _mm512_loadu_si512(reinterpret_cast<const void*>(pj + q));
      const __mmask16 ok = _mm512_cmpgt_epi32_mask(vN, I0) & _mm512_cmpgt_epi32_mask(vN, J0);
      _mm512_store_si512(reinterpret_cast<void*>(ii), _mm512_maskz_mov_epi32(ok, I0));
      _mm512_store_si512(reinterpret_cast<void*>(jj), _mm512_maskz_mov_epi32(ok, J0));
      __m512 Xi, Yi, Zi, Di, Xj, Yj, Zj, Dj;
      rows16<4>(p4, ii, Xi, Yi, Zi, Di);
      rows16<4>(p4, jj, Xj, Yj, Zj, Dj);
      const __m512 rx = _mm512_sub_ps(Xi, Xj), ry = _mm512_sub_ps(Yi, Yj), rz = _mm512_sub_ps(Zi, Zj);
      _mm512_storeu_ps(g.rx + q, rx); _mm512_storeu_ps(g.ry + q, ry); _mm512_storeu_ps(g.rz + q, rz);
      _mm512_storeu_ps(g.r2 + q, _mm512_fmadd_ps(rz, rz, _mm512_fmadd_ps(rx, rx, _mm512_mul_ps(ry, ry))));
      _mm512_storeu_ps(g.di + q, Di); _mm512_storeu_ps(g.dj + q, Dj);
      _mm512_storeu_ps(g.dij + q, _mm512_mul_ps(_mm512_add_ps(Di, Dj), half));
      _mm512_storeu_si512(reinterpret_cast<void*>(flag + q), _mm512_maskz_mov_epi32(ok, one));
    }
  }
#endif
  for (; q < n; ++q) {
    const int32_t i0 = pi[q], j0 = pj[q];
    const bool ok = (i0 < N) & (j0 < N);
    const int32_t i = ok ? i0 : 0, j = ok ? j0 : 0;
    const T* xi = p4 + 4 * i;
    const T* xj = p4 + 4 * j;
    const T rx = xi[0] - xj[0], ry = xi[1] - xj[1];
    T rz = xi[2] - xj[2];
    if (PERIODIC) rz = rz - L * std::nearbyint(rz / L);
    g.rx[q] = rx; g.ry[q] = ry; g.rz[q] = rz;
    g.di[q] = xi[3]; g.dj[q] = xj[3];
    g.dij[q] = T(0.5) * (xi[3] + xj[3]);
    g.r2[q] = rx * rx + ry * ry + rz * rz;
    flag[q] = int32_t(ok);
  }
  const T* __restrict r2s = g.r2;
  const T* __restrict dijs = g.dij;
#pragma GCC ivdep
  for (int q = 0; q < n; ++q) {
    const T r2 = r2s[q];
    const T r = r2 > 0 ? std::sqrt(r2) : T(0);
    flag[q] = flag[q] & int32_t(dijs[q] - r > 0);
  }
}

#if defined(__AVX512F__) && defined(__AVX512VL__)
// Sixteen slots' contacts appended to the lanes at nl, without a loop over the contacts (float32, AVX-512):
// each field of the sixteen slots is one register (the test's geometry, the pair indices, the slots, the
// species pairs by two gathers, the three history floats deinterleaved from the slots' rows), compressed
// by the contact mask and stored whole at nl (the second block takes what passes the first).  The same
// values in the same slot order as the scalar gather's copies, so the same bits.  The slots' new history
// rows are zeroed here, after their old rows are read (unew may be u's own buffer) and before any block
// holding their contacts is scattered.  Returns the new nl.
template <bool HAS_U>
inline int gather16(Lanes<float>& L, int nl, const Args<float>& a, const Geometry<float>& geo, const int32_t* flag,
                    int64_t b0, int q, int nb) {
  const int rows = std::min(16, nb - q);
  const __mmask16 in = rows == 16 ? __mmask16(0xFFFF) : __mmask16((1u << rows) - 1u);
  const __m512i f = _mm512_loadu_si512(reinterpret_cast<const void*>(flag + q));
  const __mmask16 m = _mm512_mask_test_epi32_mask(in, f, f);
  const int64_t p = b0 + q;
  if constexpr (HAS_U) {
    // rows slots' rows of three floats: at most 48 floats, the tail masked so no load passes the array
    const float* src = a.u + 3 * p;
    float* dst = a.unew + 3 * p;
    const int nf = 3 * rows;
    const __mmask16 m0 = nf >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nf) - 1u);
    const __mmask16 m1 = nf >= 32 ? __mmask16(0xFFFF) : nf > 16 ? __mmask16((1u << (nf - 16)) - 1u) : __mmask16(0);
    const __mmask16 m2 = nf >= 48 ? __mmask16(0xFFFF) : nf > 32 ? __mmask16((1u << (nf - 32)) - 1u) : __mmask16(0);
    const __m512 A = _mm512_maskz_loadu_ps(m0, src), B = _mm512_maskz_loadu_ps(m1, src + 16),
                 C = _mm512_maskz_loadu_ps(m2, src + 32);
    _mm512_mask_storeu_ps(dst, m0, _mm512_setzero_ps());
    _mm512_mask_storeu_ps(dst + 16, m1, _mm512_setzero_ps());
    _mm512_mask_storeu_ps(dst + 32, m2, _mm512_setzero_ps());
    if (m) {
      // component c of row r is float 3r + c: lanes from A and B first (3r + c < 32), then from C
      const __m512i ab0 = _mm512_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 0, 0, 0, 0, 0);
      const __m512i ab1 = _mm512_setr_epi32(1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 0, 0, 0, 0, 0);
      const __m512i ab2 = _mm512_setr_epi32(2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 0, 0, 0, 0, 0, 0);
      const __m512i c0 = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 17, 20, 23, 26, 29);
      const __m512i c1 = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 18, 21, 24, 27, 30);
      const __m512i c2 = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 19, 22, 25, 28, 31);
      const __m512 U0 = _mm512_permutex2var_ps(_mm512_permutex2var_ps(A, ab0, B), c0, C);
      const __m512 U1 = _mm512_permutex2var_ps(_mm512_permutex2var_ps(A, ab1, B), c1, C);
      const __m512 U2 = _mm512_permutex2var_ps(_mm512_permutex2var_ps(A, ab2, B), c2, C);
      _mm512_storeu_ps(L.u0 + nl, _mm512_maskz_compress_ps(m, U0));
      _mm512_storeu_ps(L.u1 + nl, _mm512_maskz_compress_ps(m, U1));
      _mm512_storeu_ps(L.u2 + nl, _mm512_maskz_compress_ps(m, U2));
    }
  }
  if (!m) return nl;
  _mm512_storeu_ps(L.rx + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.rx + q)));
  _mm512_storeu_ps(L.ry + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.ry + q)));
  _mm512_storeu_ps(L.rz + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.rz + q)));
  _mm512_storeu_ps(L.r2 + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.r2 + q)));
  _mm512_storeu_ps(L.di + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.di + q)));
  _mm512_storeu_ps(L.dj + nl, _mm512_maskz_compress_ps(m, _mm512_load_ps(geo.dj + q)));
  const __m512i I = _mm512_maskz_loadu_epi32(m, a.pi + p), J = _mm512_maskz_loadu_epi32(m, a.pj + p);
  const __m512i si = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, I, a.spec, 4);
  const __m512i sj = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, J, a.spec, 4);
  const __m512i cls = _mm512_add_epi32(_mm512_mullo_epi32(si, _mm512_set1_epi32(int32_t(a.S))), sj);
  const __m512i slot = _mm512_add_epi32(_mm512_set1_epi32(int32_t(p)),
                                        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
  _mm512_storeu_si512(reinterpret_cast<void*>(L.i + nl), _mm512_maskz_compress_epi32(m, I));
  _mm512_storeu_si512(reinterpret_cast<void*>(L.j + nl), _mm512_maskz_compress_epi32(m, J));
  _mm512_storeu_si512(reinterpret_cast<void*>(L.cls + nl), _mm512_maskz_compress_epi32(m, cls));
  _mm512_storeu_si512(reinterpret_cast<void*>(L.slot + nl), _mm512_maskz_compress_epi32(m, slot));
  return nl + __builtin_popcount(unsigned(m));
}

// The second block's lanes moved to the first (after the first was scattered).
template <bool HAS_U>
inline void carry16(Lanes<float>& L) {
  float* f[] = {L.rx, L.ry, L.rz, L.r2, L.di, L.dj, L.u0, L.u1, L.u2};
  for (int k = 0; k < (HAS_U ? 9 : 6); ++k) _mm512_store_ps(f[k], _mm512_load_ps(f[k] + BLOCK));
  int32_t* n[] = {L.i, L.j, L.cls, L.slot};
  for (int k = 0; k < 4; ++k)
    _mm512_store_si512(reinterpret_cast<void*>(n[k]), _mm512_load_si512(reinterpret_cast<const void*>(n[k] + BLOCK)));
}
#endif

// The law in SIMD lanes over the pairs [p0, p1): the contacts of each run of SWEEP slots are found
// (contact_flags) and listed without branches, every slot's new history is zeroed (a contact's is
// written by the scatter), and the listed contacts fill blocks of BLOCK lanes in slot order, so the
// forces are summed in the order of the scalar loop.

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool PERIODIC>
void pair_range_blocked(const Args<T>& a, int64_t p0, int64_t p1, T* acc) {
  constexpr bool HAS_U = HIST != HISTORY_NONE;
  const int64_t S = a.S;
  Lanes<T> L;
  // idle lanes hold a harmless contact (unit distance, at rest, the first species pair's coefficients):
  // the law runs on every lane, only the first nl are scattered
  auto idle_from = [&L](int q0) {
    for (int q = q0; q < BLOCK; ++q) {
      L.rx[q] = T(1); L.ry[q] = L.rz[q] = T(0); L.r2[q] = L.di[q] = L.dj[q] = T(1);
      L.vx[q] = L.vy[q] = L.vz[q] = L.oix[q] = L.oiy[q] = L.oiz[q] = L.ojx[q] = L.ojy[q] = L.ojz[q] = T(0);
      L.u0[q] = L.u1[q] = L.u2[q] = T(0);
      L.cls[q] = 0;   // an idle lane's coefficients (Coefficients::fill) are the first pair's: finite, never scattered
      L.i[q] = L.j[q] = 0;   // and its motion (motion16) particle 0's
    }
  };
  idle_from(0);
  constexpr bool VEC_MOTION = ROWS16 && std::is_same_v<T, float>;
  const Coefficients<T> coef(a.tab, S);
  alignas(64) int32_t flag[SWEEP];
  alignas(64) T uold[HAS_U ? HISTORY_FLOATS * SWEEP : 1];   // the blocked path's H: the spring's floats
  Geometry<T> geo;
  alignas(64) int32_t list[SWEEP + 16];
  int nl = 0;
  for (int64_t b0 = p0; b0 < p1; b0 += SWEEP) {
    const int nb = int(std::min<int64_t>(SWEEP, p1 - b0));
    contact_flags<T, PERIODIC>(a, b0, nb, flag, geo);
#if defined(__AVX512F__) && defined(__AVX512VL__)
    if constexpr (VEC_MOTION) {
      for (int q = 0; q < nb; q += 16) {
        nl = gather16<HAS_U>(L, nl, a, geo, flag, b0, q, nb);
        if (nl >= BLOCK) {
          motion16<T, SPIN>(L, a);
          coef.fill(L);
          lanes_law<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, a.dt, a.u_reset, a.eps);
          lanes_scatter<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, BLOCK, a, acc);
          carry16<HAS_U>(L);
          nl -= BLOCK;
        }
      }
      continue;
    }
#endif
    const int nc = compact_indices(flag, nb, list);
    // unew may be u's own buffer (kernels.py aliases them): the scatter writes the contacts' rows
    // the blocked path's rows are the spring's floats alone (rolling keeps the scalar loop): a.H == HISTORY_FLOATS
    if constexpr (HAS_U) set_aside_histories<HISTORY_FLOATS>(a.u, a.unew, b0, nb, list, nc, uold);
    for (int k = 0; k < nc; ++k) {
      const int s = list[k];
      const int64_t p = b0 + s;
      const int32_t i = a.pi[p], j = a.pj[p];
      // the test's own geometry (its separation, r^2 and diameters)
      L.rx[nl] = geo.rx[s]; L.ry[nl] = geo.ry[s]; L.rz[nl] = geo.rz[s]; L.r2[nl] = geo.r2[s];
      L.di[nl] = geo.di[s]; L.dj[nl] = geo.dj[s];
      if constexpr (!VEC_MOTION) {   // else motion16 at the block's end, from L.i and L.j
        const T* vi = a.vel + 3 * i;
        const T* vj = a.vel + 3 * j;
        L.vx[nl] = vi[0] - vj[0]; L.vy[nl] = vi[1] - vj[1]; L.vz[nl] = vi[2] - vj[2];
        if (SPIN) {
          const T* oi = a.om + 3 * i;
          const T* oj = a.om + 3 * j;
          L.oix[nl] = oi[0]; L.oiy[nl] = oi[1]; L.oiz[nl] = oi[2];
          L.ojx[nl] = oj[0]; L.ojy[nl] = oj[1]; L.ojz[nl] = oj[2];
        }
      }
      L.cls[nl] = a.spec[i] * int32_t(S) + a.spec[j];
      if (HAS_U) {
        const T* uk = uold + HISTORY_FLOATS * k;
        L.u0[nl] = uk[0]; L.u1[nl] = uk[1]; L.u2[nl] = uk[2];
      }
      L.slot[nl] = int32_t(p); L.i[nl] = i; L.j[nl] = j;
      if (++nl == BLOCK) {
        if constexpr (VEC_MOTION) motion16<T, SPIN>(L, a);
        coef.fill(L);
        lanes_law<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, a.dt, a.u_reset, a.eps);
        lanes_scatter<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, nl, a, acc);
        nl = 0;
      }
    }
  }
  if (nl) {
    idle_from(nl);   // the last block's idle lanes: the harmless contact again (the vector gather leaves zeros there)
    if constexpr (VEC_MOTION) motion16<T, SPIN>(L, a);
    coef.fill(L);
    lanes_law<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, a.dt, a.u_reset, a.eps);
    lanes_scatter<T, NORMAL, DAMP, FRIC, HIST, SPIN>(L, nl, a, acc);
  }
}

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool PERIODIC, int ROLL>
void run(const Args<T>& a, T* out, ffi::ThreadPool& pool, int64_t nthreads) {
  constexpr int W = SPIN ? 6 : 3;
  const int64_t NW = a.N * W;
  // The chunks are fixed by the pair count alone (one per 4096 pairs, at most 4), never
  // by the thread count: chunk k sums into its own buffer (chunk 0 into `out`), added in
  // chunk order, so the forces are bit-identical whichever and however many threads run
  // them (a run resumed on a machine with other cores continues bit for bit).
  const int64_t nc = std::min<int64_t>(4, std::max<int64_t>(1, a.P / 4096));
  const int64_t nt = std::min<int64_t>(std::max<int64_t>(nthreads, 1), nc);
  // The chunk buffers are the calling thread's, kept between calls (allocating and freeing them every
  // step cost the allocator's consolidation).  `bufs` is bound on the calling thread: inside the chunk
  // lambda, which may run on a helper, the thread_local's name means the helper's.
  thread_local std::vector<std::vector<T>> mine;
  std::vector<std::vector<T>>& bufs = mine;
  if (int64_t(bufs.size()) < nc - 1) bufs.resize(size_t(nc - 1));
  for (int64_t k = 0; k + 1 < nc; ++k) bufs[k].resize(size_t(NW));
  const int64_t chunk = (a.P + nc - 1) / nc;
  // each chunk zeroes its own buffer on the thread that fills it: on two threads the zeroing and the
  // sum below were a serial tenth of the paper-size drum's pair kernel
  parallel_chunks(pool, int(nc), int(nt - 1), [&](int k) {
    const int64_t p0 = std::min(a.P, k * chunk), p1 = std::min(a.P, (k + 1) * chunk);
    T* dst = k == 0 ? out : bufs[k - 1].data();
    std::memset(dst, 0, sizeof(T) * NW);
    if constexpr (ROLL == ROLLING_NONE && normal_in_lanes(NORMAL))
      pair_range_blocked<T, NORMAL, DAMP, FRIC, HIST, SPIN, PERIODIC>(a, p0, p1, dst);
    else
      pair_range<T, NORMAL, DAMP, FRIC, HIST, SPIN, PERIODIC, ROLL>(a, p0, p1, dst);
  });
  if (nc == 1) return;
  // the chunk sums added in chunk order, element by element (the same additions in the same order
  // whatever the split), the elements split between the threads
  const int64_t part = (NW + nt - 1) / nt;
  parallel_chunks(pool, int(nt), int(nt - 1), [&](int r) {
    const int64_t k0 = std::min(NW, r * part), k1 = std::min(NW, (r + 1) * part);
    for (int64_t c = 0; c + 1 < nc; ++c) {
      const T* b = bufs[c].data();
      for (int64_t k = k0; k < k1; ++k) out[k] += b[k];
    }
  });
}

// Dispatch the runtime flags onto the template instantiations.  The history and rolling models
// are dispatched by registry.h (with_history, with_rolling, generated), so a new one needs no
// edit here; rolling models exist only with spin (a rolling torque needs it).
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, int ROLL>
void d5(const Args<T>& a, T* out, ffi::ThreadPool& pool, int64_t nt, bool periodic) {
  if (periodic) run<T, NORMAL, DAMP, FRIC, HIST, SPIN, true, ROLL>(a, out, pool, nt);
  else run<T, NORMAL, DAMP, FRIC, HIST, SPIN, false, ROLL>(a, out, pool, nt);
}
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST>
void d4(const Args<T>& a, T* out, ffi::ThreadPool& pool, int64_t nt, bool spin, bool periodic, int64_t roll) {
  if (!spin) return d5<T, NORMAL, DAMP, FRIC, HIST, false, ROLLING_NONE>(a, out, pool, nt, periodic);
  with_rolling(roll, [&](auto R) { d5<T, NORMAL, DAMP, FRIC, HIST, true, decltype(R)::value>(a, out, pool, nt, periodic); });
}
template <typename T, int NORMAL, bool DAMP, bool FRIC>
void d3(const Args<T>& a, T* out, ffi::ThreadPool& pool, int64_t nt, int64_t hist, bool spin, bool periodic,
        int64_t roll) {
  with_history(hist, [&](auto H) { d4<T, NORMAL, DAMP, FRIC, decltype(H)::value>(a, out, pool, nt, spin, periodic, roll); });
}
template <typename T, int NORMAL>
void d2(const Args<T>& a, T* out, ffi::ThreadPool& pool, int64_t nt, bool damp, bool fric, int64_t hist,
        bool spin, bool periodic, int64_t roll) {
  if (damp && fric) d3<T, NORMAL, true, true>(a, out, pool, nt, hist, spin, periodic, roll);
  else if (damp) d3<T, NORMAL, true, false>(a, out, pool, nt, hist, spin, periodic, roll);
  else if (fric) d3<T, NORMAL, false, true>(a, out, pool, nt, hist, spin, periodic, roll);
  else d3<T, NORMAL, false, false>(a, out, pool, nt, hist, spin, periodic, roll);
}

template <ffi::DataType DT>
ffi::Error PairForces(ffi::ThreadPool pool, ffi::Buffer<DT> pos, ffi::Buffer<DT> vel, ffi::Buffer<DT> om,
                      ffi::Buffer<DT> diam, ffi::Buffer<ffi::S32> spec, ffi::Buffer<ffi::S32> pi,
                      ffi::Buffer<ffi::S32> pj, ffi::Buffer<DT> u, ffi::Buffer<DT> tab, ffi::Buffer<DT> scal,
                      ffi::ResultBuffer<DT> acc, ffi::ResultBuffer<DT> unew, int64_t normal, int64_t flags,
                      int64_t history, int64_t rolling, int64_t threads) {
  using T = ffi::NativeType<DT>;
  // flags: the sub-models switched on; attribute names carry no effect names, so the
  // lowered text of a scene names only the effects it has (through its named scopes)
  const Flags fl(flags);
  const int64_t damping = fl.damping, friction = fl.friction, spin = fl.spin, periodic = fl.periodic;
  // a vmapped batch: B members, each operand's slice b is member b's (batch_size, parallel.h)
  const int64_t B = batch_size(pos.dimensions(), 2);
  if (B < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3) (or (..., N, 3) batched)");
  const int64_t N = diam.element_count() / B, P = pi.element_count() / B;
  const int64_t ntab = tab.element_count() / B, nom = om.element_count() / B, nu = u.element_count() / B;
  const int64_t nunew = unew->element_count() / B;
  const int64_t S = species_count(ntab);
  if (S < 0) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "coefficient table is not S*S*N_COEFFS");
  if (pos.element_count() != size_t(3 * N * B) || vel.element_count() != size_t(3 * N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position/velocity must be (N, 3)");
  if (spin && nom != 3 * N)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "omega must be (N, 3)");
  const int64_t H = (history ? HISTORY_FLOATS : 0) + (rolling != ROLLING_NONE ? ROLLING_FLOATS : 0);
  if (H && nu != H * P)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "u must be (P, H): H floats of history per pair");
  if (scal.element_count() != size_t(N_PAIR_SCALARS * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "scalars must be N_PAIR_SCALARS");
  const int64_t W = spin ? 6 : 3;
  const bool d = damping, f = friction, sp = spin, per = periodic;
  batch_members(pool, B, thread_count(pool, threads), [&](int64_t b, int64_t nt) {
    Args<T> a;
    a.N = N; a.P = P; a.S = S; a.H = H;
    a.pos = pos.typed_data() + 3 * N * b; a.vel = vel.typed_data() + 3 * N * b; a.om = om.typed_data() + nom * b;
    a.diam = diam.typed_data() + N * b; a.tab = tab.typed_data() + ntab * b; a.u = u.typed_data() + nu * b;
    a.spec = spec.typed_data() + N * b; a.pi = pi.typed_data() + P * b; a.pj = pj.typed_data() + P * b;
    const T* s = scal.typed_data() + N_PAIR_SCALARS * b;
    a.dt = s[PAIR_DT]; a.u_reset = s[PAIR_U_RESET]; a.eps = s[PAIR_EPSILON]; a.L = s[PAIR_L];
    a.unew = unew->typed_data() + nunew * b;
    thread_local std::vector<T> p4;   // the packed records, the calling thread's, kept between calls
    p4.resize(size_t(4 * N));
    for (int64_t k = 0; k < N; ++k) {
      for (int c = 0; c < 3; ++c) p4[4 * k + c] = a.pos[3 * k + c];
      p4[4 * k + 3] = a.diam[k];
    }
    a.p4 = p4.data();
    T* out = acc->typed_data() + N * W * b;
    with_normal(normal, [&](auto Nl) { d2<T, decltype(Nl)::value>(a, out, pool, nt, d, f, history, sp, per, rolling); });
  });
  return ffi::Error::Success();
}

}  // namespace

#define JAXGRAN_BIND(DT)                                                                        \
  ffi::Ffi::Bind()                                                                              \
      .Ctx<ffi::ThreadPool>()                                                                   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                     \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                                            \
      .Attr<int64_t>("normal").Attr<int64_t>("flags").Attr<int64_t>("hcode").Attr<int64_t>("rcode")     \
      .Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_pair_forces_f32, PairForces<ffi::F32>, JAXGRAN_BIND(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_pair_forces_f64, PairForces<ffi::F64>, JAXGRAN_BIND(ffi::F64));
