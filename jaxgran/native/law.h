// The contact law of jaxgran/contact.py (Eqs. 1-5), shared by the native pair and
// wall kernels, as the Python ContactLaw is shared by pairs and walls.  Sub-model
// choices are template parameters: one that is off is absent from the compiled loop.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "registry.h"   // codes, flag bits, table columns, scalar slots: generated from jaxgran/submodels.py

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace jaxgran {

// The indices q < n whose flag is nonzero, in order, into list; returns their count.  list must have room
// for n + 16 entries (the vector path stores 16 at a time).  The scalar loop's serial count was a tenth of
// the pair kernel's gather; with AVX-512, 16 flags at a time are packed in a register (vpcompressd to a
// register: to memory it is microcoded on AMD's cores) and stored whole, the count advanced by their
// popcount.  The same list either way.
inline int compact_indices(const int32_t* __restrict flag, int n, int32_t* __restrict list) {
  int nc = 0, q = 0;
#if defined(__AVX512F__)
  const __m512i step = _mm512_set1_epi32(16);
  __m512i idx = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (; q + 16 <= n; q += 16) {
    const __m512i f = _mm512_loadu_si512(reinterpret_cast<const void*>(flag + q));
    const __mmask16 m = _mm512_test_epi32_mask(f, f);
    _mm512_storeu_si512(reinterpret_cast<void*>(list + nc), _mm512_maskz_compress_epi32(m, idx));
    nc += __builtin_popcount(unsigned(m));
    idx = _mm512_add_epi32(idx, step);
  }
#endif
  for (; q < n; ++q) { list[nc] = q; nc += flag[q] != 0; }
  return nc;
}

// The kernels' ``flags`` attribute, decoded once for both kernels (the sub-models with more than
// one native choice come as their codes: attributes ``normal``, ``hcode``, ``rcode``).
struct Flags {
  bool damping, friction, spin, periodic, rough, caps;
  explicit Flags(int64_t f)
      : damping(f & FLAG_DAMPING), friction(f & FLAG_FRICTION), spin(f & FLAG_SPIN), periodic(f & FLAG_PERIODIC),
        rough(f & FLAG_ROUGH), caps(f & FLAG_CAPS) {}
};

// Number of species S of a flattened (S*S, N_COEFFS) coefficient table, or -1 if it is not one.
inline int64_t species_count(size_t table_elements) {
  int64_t S = 1;
  while (S * S * N_COEFFS < int64_t(table_elements)) ++S;
  return S * S * N_COEFFS == int64_t(table_elements) ? S : -1;
}

template <typename T>
inline T capscale(T f_abs, T limit) {
  // Coulomb cap of Eq. 3 (contact.coulomb_cap): scale = limit/|f| where |f| > limit
  return f_abs > limit ? limit / f_abs : T(1);
}

template <typename T>
inline T snorm(T x, T y, T z) {
  T s = x * x + y * y + z * z;
  return s > 0 ? std::sqrt(s) : T(0);
}

// Signed normal force (positive = repulsive) of a contact with overlap > 0 (ContactLaw.normal_force):
// each normal sub-model's C++ branch (submodels.NORMAL; the kernels dispatch on it with the generated
// with_normal).  c: the contact's coefficient row (a law reads its own tables there; nullptr on the
// SIMD lanes, whose laws read none, registry normal_in_lanes); reff: r_i r_j / (r_i + r_j) (the
// radius at a flat wall).
template <typename T, int NORMAL, bool DAMP>
inline T normal_force(T k_n, T gamma_n, T overlap, T dist, T reach, T v_n, T eps, const T* c, T reff) {
  static_assert(NORMAL == NORMAL_LINEAR || NORMAL == NORMAL_HERTZ || NORMAL == NORMAL_LJ || NORMAL == NORMAL_DMT,
                "a normal sub-model with a native code needs its branch here");
  T fn;
  if constexpr (NORMAL == NORMAL_LINEAR) {
    fn = k_n * overlap;                                      // Eq. 1
  } else if constexpr (NORMAL == NORMAL_HERTZ) {
    fn = k_n * overlap * std::sqrt(overlap);
  } else if constexpr (NORMAL == NORMAL_DMT) {                      // Hertz minus the DMT pull-off 4 pi w R_eff
    fn = k_n * overlap * std::sqrt(overlap) - T(4) * T(3.14159265358979323846) * c[C_COHESION] * reff;
  } else {                                                   // repulsive LJ, cut at reach
    const T sigma = reach / std::pow(T(2), T(1) / T(6));
    T s = dist / sigma;
    s = s > T(0.7) ? s : T(0.7);
    const T s2 = s * s, s6 = T(1) / (s2 * s2 * s2);
    fn = T(48) * eps / sigma * s6 * (s6 - T(0.5)) / s;
  }
  if (DAMP) fn = fn - gamma_n * v_n;                         // Eq. 2
  return fn;
}

// Transverse force t of a contact (ContactLaw.tangential_force) with sliding velocity s
// and unit normal n; u (history, HIST != HISTORY_NONE) is advanced in place, zeroed on reset.
template <typename T, bool FRIC, int HIST>
inline void tangential_force(T gamma_s, T mu, T k_s, T fn_abs, const T* s, const T* n, T* u, T dt,
                             T u_reset, T* t) {
  const T limit = mu * fn_abs;
  t[0] = t[1] = t[2] = T(0);
  if (FRIC) {                                                // Eq. 3
    const T sc = capscale(gamma_s * snorm(s[0], s[1], s[2]), limit);
    for (int k = 0; k < 3; ++k) t[k] = -gamma_s * s[k] * sc;
  }
  if (HIST != HISTORY_NONE) {                                // Eq. 5
    if (HIST == HISTORY_SPRING_PROJECTED) {              // rotate u into the tangent plane, keep |u|
      const T u0 = snorm(u[0], u[1], u[2]);
      const T un = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
      T p[3] = {u[0] - un * n[0], u[1] - un * n[1], u[2] - un * n[2]};
      const T u1 = snorm(p[0], p[1], p[2]);
      const T k = u1 > 0 ? u0 / u1 : T(0);
      for (int q = 0; q < 3; ++q) u[q] = p[q] * k;
    }
    for (int k = 0; k < 3; ++k) u[k] = u[k] + s[k] * dt;
    if (!(snorm(u[0], u[1], u[2]) <= u_reset)) u[0] = u[1] = u[2] = T(0);
    const T sc = capscale(k_s * snorm(u[0], u[1], u[2]), limit);
    for (int k = 0; k < 3; ++k) t[k] += -k_s * u[k] * sc;
  }
}

// Rolling force f_r of a contact (ContactLaw.rolling_force; its torque R_eff n x f_r is the
// caller's) with rolling velocity vrl, unit normal n, coefficient row c (C_* columns) and
// normal force |f_n|; u (ROLLING_FLOATS of history) is advanced in place.  One branch per
// rolling model of the registry (jaxgran/submodels.py, ROLLING); ROLLING_NONE is never called.
template <typename T, int ROLL>
inline void rolling_force(const T* c, T fn_abs, const T* vrl, const T* n, T* u, T dt, T* fr) {
  (void)c; (void)fn_abs; (void)vrl; (void)n; (void)u; (void)dt;
  fr[0] = fr[1] = fr[2] = T(0);
  if (ROLL == ROLLING_SDS) {  // LAMMPS rolling sds (submodels.sds): spring-dashpot-slider on xi_r
    const T k = c[C_K_R], g = c[C_GAMMA_R], limit = c[C_MU_R] * fn_abs;
    const T u0 = snorm(u[0], u[1], u[2]);                    // frame update: rotate xi_r into the plane, keep |xi_r|
    const T un = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
    T p[3] = {u[0] - un * n[0], u[1] - un * n[1], u[2] - un * n[2]};
    const T u1 = snorm(p[0], p[1], p[2]);
    const T sc = u1 > 0 ? u0 / u1 : T(0);
    for (int q = 0; q < 3; ++q) u[q] = p[q] * sc + vrl[q] * dt;
    for (int q = 0; q < 3; ++q) fr[q] = -k * u[q] - g * vrl[q];
    const T f_abs = snorm(fr[0], fr[1], fr[2]);
    if (f_abs > limit) {
      if (snorm(u[0], u[1], u[2]) > 0) {
        const T s = limit / f_abs;
        for (int q = 0; q < 3; ++q) fr[q] *= s;
        if (k > 0) for (int q = 0; q < 3; ++q) u[q] = -(fr[q] + g * vrl[q]) / k;
      } else {
        fr[0] = fr[1] = fr[2] = T(0);
      }
    }
  }
}

// The rolling torque of a contact: the rolling velocity v_rl = R_eff w x n of the relative spin w,
// the rolling force of the rolling model (rolling_force), the torque tq = R_eff n x f_r on the first
// body (its opposite on a pair's second); the history is read from u_in and written to u_out.
template <typename T, int ROLL>
inline void rolling_torque(const T* c, T fn_abs, const T* w, const T* n, T reff, const T* u_in, T* u_out, T dt,
                           T* tq) {
  const T vrl[3] = {reff * (w[1] * n[2] - w[2] * n[1]), reff * (w[2] * n[0] - w[0] * n[2]),
                    reff * (w[0] * n[1] - w[1] * n[0])};
  T u[ROLLING_FLOATS > 0 ? ROLLING_FLOATS : 1];
  for (int k = 0; k < ROLLING_FLOATS; ++k) u[k] = u_in[k];
  T fr[3];
  rolling_force<T, ROLL>(c, fn_abs, vrl, n, u, dt, fr);
  for (int k = 0; k < ROLLING_FLOATS; ++k) u_out[k] = u[k];
  tq[0] = reff * (n[1] * fr[2] - n[2] * fr[1]);
  tq[1] = reff * (n[2] * fr[0] - n[0] * fr[2]);
  tq[2] = reff * (n[0] * fr[1] - n[1] * fr[0]);
}

// A run of rows whose new histories are written over the old ones (the kernels' history output aliases
// their input, kernels.py): the `nc` listed contacts' old rows (H floats each) are set aside into `kept`,
// then the run's `n` rows from `first` are zeroed (a non-contact forgets its history); the caller then
// writes each contact's new row from its kept one.  No row is written before it is read.
// H is the kernel instance's own row width, a compile-time constant: with a run-time width the compiler
// made each row's copy a call to memcpy (3 floats a call: 5 % of the twin's step in the sample shares).
template <int H, typename T>
inline void set_aside_histories(const T* u, T* unew, int64_t first, int n, const int32_t* list, int nc,
                                T* kept) {
  static_assert(H > 0, "a kernel without histories sets none aside");
  for (int k = 0; k < nc; ++k) {
    const T* src = u + H * (first + list[k]);
#pragma GCC unroll 8
    for (int c = 0; c < H; ++c) kept[H * k + c] = src[c];
  }
  std::memset(unew + H * first, 0, sizeof(T) * size_t(H) * size_t(n));
}

}  // namespace jaxgran
