// jaxgran native wall kernel: the rotating rough cylinder and its smooth end caps
// (jaxgran/walls.py), with the shared contact law of law.h.  A wall contact is a
// pair contact whose partner has infinite mass and a prescribed surface velocity;
// the contact point lies on the wall, at distance h from the centre, which is also
// the torque arm.  Particle-wall coefficients are the species' diagonal entries.
#include <cmath>
#include <cstdint>
#include <cstring>

#include <algorithm>

#include "law.h"
#include "parallel.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxgran;

template <typename T>
struct WallArgs {
  int64_t N, S, H;   // H: floats of wall history per particle (the tangential spring's, then the rolling's)
  const T *pos, *vel, *om, *diam, *tab, *u;
  const int32_t* spec;
  T dt, u_reset, eps, L, R, omega;
  T dw, phi0, dth, nz, dz;   // bumps (walls.bump_forces): diameter (0: none), lattice angle, spacings
  T* unew;
  int64_t threads;   // 0: the pool's
};

// The curved wall's contact with one particle (walls.cylinder_geometry: inward normal, (-1, 0, 0) on the
// axis; the wall's surface velocity at the contact point c = -R n is omega z x c): the particle at (x0, x1)
// with velocity v, spin o (read with SPIN) and reach; u its wall history (read and advanced with HIST).  Gives
// the force F, the torque Tq = -h n x f_t, the normal n and |f_n| (for the rolling part).  One copy of the law
// for the scalar wall_one and the SIMD lanes (wall_lanes_law): no branch, selects only, so it vectorises.
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH>
inline void cylinder_contact(T x0, T x1, const T* v, const T* o, T reach, T k_n, T gamma_n, T gamma_s, T mu, T k_s,
                             const T* c, T R, T omega, T eps, T dt, T u_reset, T* u, T* F, T* Tq, T* n,
                             T& fn_abs) {
  constexpr bool TANG = ROUGH && (FRIC || HIST != HISTORY_NONE);
  const T rho = snorm(x0, x1, T(0));
  const T h = R - rho;
  const T overlap = reach - h;
  n[0] = rho > 0 ? -x0 / rho : T(-1); n[1] = rho > 0 ? -x1 / rho : T(0); n[2] = T(0);
  const T cx = -R * n[0], cy = -R * n[1];
  const T vr[3] = {v[0] - omega * (-cy), v[1] - omega * cx, v[2]};
  const T v_n = vr[0] * n[0] + vr[1] * n[1] + vr[2] * n[2];
  const T fn = normal_force<T, NORMAL, DAMP>(k_n, gamma_n, overlap, h, reach, v_n, eps, c, reach);
  fn_abs = std::fabs(fn);
  for (int k = 0; k < 3; ++k) { F[k] = fn * n[k]; Tq[k] = T(0); }
  if (TANG) {
    T s[3] = {vr[0] - v_n * n[0], vr[1] - v_n * n[1], vr[2] - v_n * n[2]};
    if (SPIN) {  // particle surface velocity at the contact: omega x (-h n)
      s[0] -= h * (o[1] * n[2] - o[2] * n[1]);
      s[1] -= h * (o[2] * n[0] - o[0] * n[2]);
      s[2] -= h * (o[0] * n[1] - o[1] * n[0]);
    }
    T t[3];
    tangential_force<T, FRIC, HIST>(gamma_s, mu, k_s, fn_abs, s, n, u, dt, u_reset, t);
    for (int k = 0; k < 3; ++k) F[k] += t[k];
    if (SPIN) {
      Tq[0] = -h * (n[1] * t[2] - n[2] * t[1]);
      Tq[1] = -h * (n[2] * t[0] - n[0] * t[2]);
      Tq[2] = -h * (n[0] * t[1] - n[1] * t[0]);
    }
  }
}

// Particles [i0, i1): cylinder (rough: the scene's tangential law) and caps (normal only).
// One particle's curved-wall contact (CYL, a particle that touches it) or its bumps and caps (!CYL),
// added to its row of acc.  `ui`: the particle's old wall history (H floats; read only with CYL).
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH, bool CAPS, int ROLL, bool CYL>
inline void wall_one(const WallArgs<T>& a, int64_t i, T* acc, const T* ui) {
  constexpr bool TANG = ROUGH && (FRIC || HIST != HISTORY_NONE);
  constexpr bool ROLLS = ROUGH && SPIN && ROLL != ROLLING_NONE;
  constexpr int UR = HIST != HISTORY_NONE ? HISTORY_FLOATS : 0;   // first column of the rolling history
  constexpr int W = SPIN ? 6 : 3;
  const int64_t H = a.H;
  {
    const T* x = a.pos + 3 * i;
    const T* v = a.vel + 3 * i;
    const T* c = a.tab + N_COEFFS * (int64_t(a.spec[i]) * (a.S + 1));
    const T k_n = c[C_K_N], gamma_n = c[C_GAMMA_N], gamma_s = c[C_GAMMA_S], mu = c[C_MU], k_s = c[C_K_S];
    const T reach = T(0.5) * a.diam[i];
    T* out = acc + W * i;
    // the bumps and caps continue the sum from the cylinder's force (the order of the one-pass loop)
    T F[3] = {CYL ? T(0) : out[0], CYL ? T(0) : out[1], CYL ? T(0) : out[2]};
    T Tq[3] = {CYL || !SPIN ? T(0) : out[3 % W], CYL || !SPIN ? T(0) : out[4 % W], CYL || !SPIN ? T(0) : out[5 % W]};
    const T rho = snorm(x[0], x[1], T(0));   // the bumps' test below; the curved wall's in cylinder_contact
    if (CYL) {
      T u[3] = {0, 0, 0};
      if (HIST != HISTORY_NONE) { u[0] = ui[0]; u[1] = ui[1]; u[2] = ui[2]; }
      T n[3], fn_abs;
      cylinder_contact<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH>(x[0], x[1], v, a.om + 3 * i, reach, k_n, gamma_n,
                                                                 gamma_s, mu, k_s, c, a.R, a.omega, a.eps, a.dt,
                                                                 a.u_reset, u, F, Tq, n, fn_abs);
      if (TANG && HIST != HISTORY_NONE) { a.unew[H * i] = u[0]; a.unew[H * i + 1] = u[1]; a.unew[H * i + 2] = u[2]; }
      if (ROLLS) {  // rolling resistance against the wall's spin Omega z, R_eff = the radius (walls.wall_contact)
        const T* o = a.om + 3 * i;
        const T w[3] = {o[0], o[1], o[2] - a.omega};
        T tr[3];
        rolling_torque<T, ROLL>(c, fn_abs, w, n, reach, ui + UR, a.unew + H * i + UR, a.dt, tr);
        for (int k = 0; k < 3; ++k) Tq[k] += tr[k];
      }
    }
    // bumps: fixed spheres on the wall turning with it, the pair law without history
    // (walls.bump_forces); only particles that can reach the wall surface test them
    if (!CYL && a.dw > 0 && rho > a.R - reach - T(0.5) * a.dw) {
      const T breach = T(0.5) * (a.diam[i] + a.dw);
      const T wi = a.diam[i] / (a.diam[i] + a.dw);
      const T kth = std::nearbyint((std::atan2(x[1], x[0]) - a.phi0) / a.dth);
      const T kz = std::nearbyint(x[2] / a.dz - T(0.5));
      for (int ia = -1; ia <= 1; ++ia) {
        const T ang = (kth + T(ia)) * a.dth + a.phi0;
        const T bx = a.R * std::cos(ang), by = a.R * std::sin(ang);
        for (int ib = -1; ib <= 1; ++ib) {
          const T zi = kz + T(ib);
          if (CAPS && (zi < 0 || zi > a.nz - 1)) continue;
          T bz = (zi + T(0.5)) * a.dz;
          T rij[3] = {x[0] - bx, x[1] - by, x[2] - bz};
          if (!CAPS) {
            bz = bz - a.L * std::floor(bz / a.L);
            rij[2] = x[2] - bz;
            rij[2] -= a.L * std::nearbyint(rij[2] / a.L);
          }
          const T r = snorm(rij[0], rij[1], rij[2]);
          const T ov = breach - r;
          if (!(ov > 0) || !(r > 0)) continue;
          const T nb[3] = {rij[0] / r, rij[1] / r, rij[2] / r};
          const T vr[3] = {v[0] + a.omega * by, v[1] - a.omega * bx, v[2]};
          const T v_n = vr[0] * nb[0] + vr[1] * nb[1] + vr[2] * nb[2];
          const T fn = normal_force<T, NORMAL, DAMP>(k_n, gamma_n, ov, r, breach, v_n, a.eps, c,
                                                     T(0.5) * a.diam[i] * a.dw / (a.diam[i] + a.dw));
          for (int k = 0; k < 3; ++k) F[k] += fn * nb[k];
          if (FRIC) {
            T w[3] = {T(0), T(0), a.omega * (T(1) - wi)};
            if (SPIN) { const T* o = a.om + 3 * i; for (int k = 0; k < 3; ++k) w[k] += wi * o[k]; }
            const T s[3] = {vr[0] - v_n * nb[0] - (w[1] * rij[2] - w[2] * rij[1]),
                            vr[1] - v_n * nb[1] - (w[2] * rij[0] - w[0] * rij[2]),
                            vr[2] - v_n * nb[2] - (w[0] * rij[1] - w[1] * rij[0])};
            T t[3];
            tangential_force<T, true, HISTORY_NONE>(gamma_s, mu, k_s, std::fabs(fn), s, nb, nullptr, a.dt, a.u_reset, t);
            for (int k = 0; k < 3; ++k) F[k] += t[k];
            if (SPIN) {
              Tq[0] -= wi * (rij[1] * t[2] - rij[2] * t[1]);
              Tq[1] -= wi * (rij[2] * t[0] - rij[0] * t[2]);
              Tq[2] -= wi * (rij[0] * t[1] - rij[1] * t[0]);
            }
          }
        }
      }
    }
    if (!CYL && CAPS) {  // smooth flat caps at z = 0 (normal +z) and z = L (normal -z)
      const T hs[2] = {x[2], a.L - x[2]};
      const T nz[2] = {T(1), T(-1)};
      for (int q = 0; q < 2; ++q) {
        const T ov = reach - hs[q];
        if (ov > 0) F[2] += nz[q] * normal_force<T, NORMAL, DAMP>(k_n, gamma_n, ov, hs[q], reach, v[2] * nz[q], a.eps,
                                                                  c, reach);
      }
    }
    out[0] = F[0]; out[1] = F[1]; out[2] = F[2];
    if (SPIN) { out[3] = Tq[0]; out[4] = Tq[1]; out[5] = Tq[2]; }
  }
}

// The curved wall's law in SIMD lanes: a block of up to WBLOCK touching particles gathered into a
// structure of arrays, the same operations as wall_one's CYL branch in a branch-free loop over the lanes
// (the compiler vectorises it, as the pair kernel's lanes_law), then each particle's row written.  A wall
// contact's row is its particle's own, so there is nothing to sum in order.  Rolling resistance and the
// normal laws outside normal_in_lanes keep wall_one.
constexpr int WBLOCK = 16;

template <typename T>
struct WallLanes {
  alignas(64) T x[WBLOCK], y[WBLOCK], vx[WBLOCK], vy[WBLOCK], vz[WBLOCK], ox[WBLOCK], oy[WBLOCK], oz[WBLOCK];
  alignas(64) T reach[WBLOCK], kn[WBLOCK], gn[WBLOCK], gs[WBLOCK], mu[WBLOCK], ks[WBLOCK];
  alignas(64) T u0[WBLOCK], u1[WBLOCK], u2[WBLOCK];
  alignas(64) T fx[WBLOCK], fy[WBLOCK], fz[WBLOCK], tx[WBLOCK], ty[WBLOCK], tz[WBLOCK];
};

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH>
void wall_lanes_law(WallLanes<T>& L, const WallArgs<T>& a) {
  const T R = a.R, omega = a.omega, eps = a.eps, dt = a.dt, u_reset = a.u_reset;
#pragma GCC ivdep
  for (int q = 0; q < WBLOCK; ++q) {
    const T v[3] = {L.vx[q], L.vy[q], L.vz[q]}, o[3] = {L.ox[q], L.oy[q], L.oz[q]};
    T u[3] = {L.u0[q], L.u1[q], L.u2[q]};
    T F[3], Tq[3], n[3], fn_abs;
    // the lanes' laws (normal_in_lanes) read no coefficient row
    cylinder_contact<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH>(L.x[q], L.y[q], v, o, L.reach[q], L.kn[q], L.gn[q],
                                                               L.gs[q], L.mu[q], L.ks[q], nullptr, R, omega, eps, dt,
                                                               u_reset, u, F, Tq, n, fn_abs);
    L.u0[q] = u[0]; L.u1[q] = u[1]; L.u2[q] = u[2];
    L.fx[q] = F[0]; L.fy[q] = F[1]; L.fz[q] = F[2];
    L.tx[q] = Tq[0]; L.ty[q] = Tq[1]; L.tz[q] = Tq[2];
  }
}

// The touching particles b0 + list[k], k < nc, through the lanes; uold: their old histories (H floats each).
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH, int H>
void wall_lanes(const WallArgs<T>& a, int64_t b0, const int32_t* list, int nc, const T* uold, T* acc) {
  constexpr bool HASH = ROUGH && HIST != HISTORY_NONE;
  constexpr int W = SPIN ? 6 : 3;
  WallLanes<T> L;
  for (int k0 = 0; k0 < nc; k0 += WBLOCK) {
    const int nl = std::min(WBLOCK, nc - k0);
    for (int q = 0; q < WBLOCK; ++q) {
      if (q < nl) {
        const int64_t i = b0 + list[k0 + q];
        const T* x = a.pos + 3 * i;
        const T* v = a.vel + 3 * i;
        const T* c = a.tab + N_COEFFS * (int64_t(a.spec[i]) * (a.S + 1));
        L.x[q] = x[0]; L.y[q] = x[1];
        L.vx[q] = v[0]; L.vy[q] = v[1]; L.vz[q] = v[2];
        if (SPIN) { const T* o = a.om + 3 * i; L.ox[q] = o[0]; L.oy[q] = o[1]; L.oz[q] = o[2]; }
        L.reach[q] = T(0.5) * a.diam[i];
        L.kn[q] = c[C_K_N]; L.gn[q] = c[C_GAMMA_N]; L.gs[q] = c[C_GAMMA_S]; L.mu[q] = c[C_MU]; L.ks[q] = c[C_K_S];
        if (HASH) { const T* u = uold + H * (k0 + q); L.u0[q] = u[0]; L.u1[q] = u[1]; L.u2[q] = u[2]; }
      } else {   // an idle lane: a particle at rest on the axis' far side, touching nothing that is written
        L.x[q] = T(1); L.y[q] = T(0); L.vx[q] = L.vy[q] = L.vz[q] = T(0); L.ox[q] = L.oy[q] = L.oz[q] = T(0);
        L.reach[q] = T(0); L.kn[q] = L.gn[q] = L.gs[q] = L.mu[q] = L.ks[q] = T(0);
        L.u0[q] = L.u1[q] = L.u2[q] = T(0);
      }
    }
    wall_lanes_law<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH>(L, a);
    for (int q = 0; q < nl; ++q) {
      const int64_t i = b0 + list[k0 + q];
      T* out = acc + W * i;
      out[0] = L.fx[q]; out[1] = L.fy[q]; out[2] = L.fz[q];
      if (SPIN) { out[3] = L.tx[q]; out[4] = L.ty[q]; out[5] = L.tz[q]; }
      if (HASH) { T* un = a.unew + a.H * i; un[0] = L.u0[q]; un[1] = L.u1[q]; un[2] = L.u2[q]; }
    }
  }
}

// Particles [i0, i1) in runs of WSWEEP: which touch the curved wall, and which may touch the bumps or a
// cap, is decided for a run first, without a data-dependent branch (about a quarter of a drum's
// particles touch the wall: as a branch it was mispredicted often); then the listed particles get the
// wall's law, and the second list its bumps and caps.  Each particle's force sums cylinder, bumps, caps
// in that order, as before.
constexpr int WSWEEP = 256;

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH, bool CAPS, int ROLL>
void wall_range(const WallArgs<T>& a, int64_t i0, int64_t i1, T* acc) {
  constexpr bool ROLLS = ROUGH && SPIN && ROLL != ROLLING_NONE;
  constexpr bool HAS_U = ROUGH && (HIST != HISTORY_NONE || ROLLS);
  // the instance's history row: the tangential spring's floats, then the rolling model's (a.H, as a constant)
  constexpr int H = (ROUGH && HIST != HISTORY_NONE ? HISTORY_FLOATS : 0) + (ROLLS ? ROLLING_FLOATS : 0);
  alignas(64) int32_t flag[WSWEEP], near[WSWEEP];
  T uold[HAS_U ? (HISTORY_FLOATS + ROLLING_FLOATS) * WSWEEP : 1];   // H <= the two models' floats
  int32_t list[WSWEEP + 16], listn[WSWEEP + 16];                    // compact_indices stores 16 at a time
  const T R = a.R, Lz = a.L, dw = a.dw;
  const bool bumps = a.dw > 0;
  for (int64_t b0 = i0; b0 < i1; b0 += WSWEEP) {
    const int nb = int(std::min<int64_t>(WSWEEP, i1 - b0));
    // comparisons only, combined without a branch, so the compiler vectorises the run
#pragma GCC ivdep
    for (int q = 0; q < nb; ++q) {
      const T* x = a.pos + 3 * (b0 + q);
      const T reach = T(0.5) * a.diam[b0 + q];
      const T rho = snorm(x[0], x[1], T(0));
      flag[q] = int32_t(reach - (R - rho) > 0);
      // the particles the bumps or the caps may touch: wall_one's own tests, the bumps' widened by a thousandth
      // of a bump diameter (far above float rounding), so that no particle wall_one would take is left out
      // when the compiler contracts this copy of the expression differently from wall_one's; a particle let in
      // by the margin meets wall_one's exact test there and gets nothing
      const bool bump = bumps & (rho > R - reach - T(0.5) * dw - T(1e-3) * dw);
      const bool cap = CAPS & ((reach - x[2] > 0) | (reach - (Lz - x[2]) > 0));
      near[q] = int32_t(bump | cap);
    }
    const int nc = compact_indices(flag, nb, list), nn = compact_indices(near, nb, listn);
    // unew may be u's own buffer (kernels.py aliases them): wall_one writes the touching particles' rows
    if constexpr (HAS_U) set_aside_histories<H>(a.u, a.unew, b0, nb, list, nc, uold);
    if constexpr (!ROLLS && normal_in_lanes(NORMAL)) {
      wall_lanes<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, (H > 0 ? H : 1)>(a, b0, list, nc, uold, acc);
    } else {
      for (int k = 0; k < nc; ++k)
        wall_one<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, CAPS, ROLL, true>(a, b0 + list[k], acc, uold + H * k);
    }
    for (int k = 0; k < nn; ++k)
      wall_one<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, CAPS, ROLL, false>(a, b0 + listn[k], acc, nullptr);
  }
}

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH, bool CAPS, int ROLL>
void wall_run(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool) {
  constexpr int W = SPIN ? 6 : 3;
  std::memset(out, 0, sizeof(T) * a.N * W);
  // Each particle's row is its own, so chunks of particles give the same bits on any number of
  // threads; two chunks from 1,024 particles.
  const int64_t nc = a.N >= 1024 ? 2 : 1;
  const int64_t nt = std::min<int64_t>(nc, jaxgran::thread_count(pool, a.threads));
  const int64_t chunk = (a.N + nc - 1) / nc;
  jaxgran::parallel_chunks(pool, int(nc), int(nt - 1), [&](int k) {
    wall_range<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, CAPS, ROLL>(a, std::min(a.N, k * chunk),
                                                                      std::min(a.N, (k + 1) * chunk), out);
  });
}

template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST, bool SPIN, bool ROUGH, int ROLL>
void w6(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool, bool caps) {
  if (caps) wall_run<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, true, ROLL>(a, out, pool);
  else wall_run<T, NORMAL, DAMP, FRIC, HIST, SPIN, ROUGH, false, ROLL>(a, out, pool);
}
// the rolling models are dispatched by registry.h (with_rolling, generated): a new one needs no edit here
template <typename T, int NORMAL, bool DAMP, bool FRIC, int HIST>
void w4(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool, bool spin, bool rough, bool caps, int64_t roll) {
  if (spin && rough) {
    with_rolling(roll, [&](auto R) { w6<T, NORMAL, DAMP, FRIC, HIST, true, true, decltype(R)::value>(a, out, pool, caps); });
  } else if (spin) {
    w6<T, NORMAL, DAMP, FRIC, HIST, true, false, ROLLING_NONE>(a, out, pool, caps);
  } else {
    w6<T, NORMAL, DAMP, FRIC, HIST, false, false, ROLLING_NONE>(a, out, pool, caps);  // no spin: no tangential
  }
}
// the history models are dispatched by registry.h (with_history, generated): a new one needs no edit here
template <typename T, int NORMAL, bool DAMP, bool FRIC>
void w3(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool, int64_t hist, bool spin, bool rough, bool caps,
        int64_t roll) {
  with_history(hist, [&](auto H) { w4<T, NORMAL, DAMP, FRIC, decltype(H)::value>(a, out, pool, spin, rough, caps, roll); });
}
template <typename T, int NORMAL, bool DAMP>
void w2(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool, bool fric, int64_t hist, bool spin, bool rough,
        bool caps, int64_t roll) {
  if (fric) w3<T, NORMAL, DAMP, true>(a, out, pool, hist, spin, rough, caps, roll);
  else w3<T, NORMAL, DAMP, false>(a, out, pool, hist, spin, rough, caps, roll);
}
template <typename T, int NORMAL>
void w1(const WallArgs<T>& a, T* out, ffi::ThreadPool& pool, bool damp, bool fric, int64_t hist, bool spin,
        bool rough, bool caps, int64_t roll) {
  if (damp) w2<T, NORMAL, true>(a, out, pool, fric, hist, spin, rough, caps, roll);
  else w2<T, NORMAL, false>(a, out, pool, fric, hist, spin, rough, caps, roll);
}

template <ffi::DataType DT>
ffi::Error CylinderForces(ffi::ThreadPool pool, ffi::Buffer<DT> pos, ffi::Buffer<DT> vel, ffi::Buffer<DT> om,
                          ffi::Buffer<DT> diam, ffi::Buffer<ffi::S32> spec, ffi::Buffer<DT> u, ffi::Buffer<DT> tab,
                          ffi::Buffer<DT> scal, ffi::ResultBuffer<DT> acc, ffi::ResultBuffer<DT> unew,
                          int64_t normal, int64_t flags, int64_t history, int64_t rolling,
                          int64_t threads) {
  using T = ffi::NativeType<DT>;
  const Flags fl(flags);
  const bool damp = fl.damping, fric = fl.friction, spin = fl.spin, rough = fl.rough, caps = fl.caps;
  const int64_t hist = history;
  // a vmapped batch: B members, each operand's slice b is member b's (batch_size, parallel.h)
  const int64_t B = batch_size(pos.dimensions(), 2);
  if (B < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3) (or (..., N, 3) batched)");
  const int64_t N = diam.element_count() / B, ntab = tab.element_count() / B, nom = om.element_count() / B;
  const int64_t nu = u.element_count() / B, nunew = unew->element_count() / B;
  const int64_t S = species_count(ntab);
  if (S < 0) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "coefficient table is not S*S*N_COEFFS");
  if (pos.element_count() != size_t(3 * N * B) || vel.element_count() != size_t(3 * N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position/velocity must be (N, 3)");
  const int64_t H = rough ? (hist ? HISTORY_FLOATS : 0) + (spin && rolling != ROLLING_NONE ? ROLLING_FLOATS : 0) : 0;
  if (H && (nu != H * N || nunew != H * N))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "wall_u must be (N, H): H floats of history per particle");
  if (scal.element_count() != size_t(N_WALL_SCALARS * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "scalars must be N_WALL_SCALARS");
  const int64_t W = spin ? 6 : 3;
  batch_members(pool, B, jaxgran::thread_count(pool, threads), [&](int64_t b, int64_t nt) {
    WallArgs<T> a;
    a.N = N; a.S = S; a.H = H;
    a.pos = pos.typed_data() + 3 * N * b; a.vel = vel.typed_data() + 3 * N * b; a.om = om.typed_data() + nom * b;
    a.diam = diam.typed_data() + N * b; a.tab = tab.typed_data() + ntab * b; a.u = u.typed_data() + nu * b;
    a.spec = spec.typed_data() + N * b; a.unew = unew->typed_data() + nunew * b;
    const T* s = scal.typed_data() + N_WALL_SCALARS * b;
    a.dt = s[WALL_DT]; a.u_reset = s[WALL_U_RESET]; a.eps = s[WALL_EPSILON]; a.L = s[WALL_L]; a.R = s[WALL_R];
    a.omega = s[WALL_OMEGA]; a.dw = s[WALL_BUMPS]; a.phi0 = s[WALL_PHI0]; a.dth = s[WALL_DTH]; a.nz = s[WALL_NZ];
    a.dz = s[WALL_DZ];
    a.threads = nt;
    T* out = acc->typed_data() + N * W * b;
    with_normal(normal, [&](auto Nl) { w1<T, decltype(Nl)::value>(a, out, pool, damp, fric, hist, spin, rough, caps, rolling); });
  });
  return ffi::Error::Success();
}

}  // namespace

#define JAXGRAN_BIND_WALLS(DT)                                                                  \
  ffi::Ffi::Bind()                                                                              \
      .Ctx<ffi::ThreadPool>()                                                                   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                                            \
      .Attr<int64_t>("normal").Attr<int64_t>("flags").Attr<int64_t>("hcode").Attr<int64_t>("rcode")  \
      .Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_cylinder_forces_f32, CylinderForces<ffi::F32>, JAXGRAN_BIND_WALLS(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_cylinder_forces_f64, CylinderForces<ffi::F64>, JAXGRAN_BIND_WALLS(ffi::F64));
