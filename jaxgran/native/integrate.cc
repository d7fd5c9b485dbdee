// jaxgran native leapfrog: the step's update of positions, velocities and spins from the pair and wall
// accumulators (jaxgran/integrate.py: Engine.integrate), and the rebuild trigger (neighbours.needs_rebuild),
// as one XLA FFI custom call for the CPU.
//
// Why: XLA:CPU splits an elementwise loop over the particles into partitions by its own thread count, and
// its vector body and remainder loop may round a fused multiply-add differently, so the same step gave other
// bits with two XLA threads than with one (the paper-size drum, 9,415 particles: a state digest that
// changed with the process's core affinity, found in session 14).  Here fixed chunks of particles, set by
// N alone and shared by however many threads there are (ranges, below), do the whole update: a run resumed
// on a machine with another core count goes on bit for bit (with the same library), and the step loses a
// dozen small XLA loops.
//
//   F = F_pairs (+ F_walls) (+ m g);   v' = v + F (dt / m);   x' = x + dt v'   (z wrapped when periodic)
//   T = T_pairs (+ T_walls);          w' = w + T (dt / I)   (w' = w where a particle's spin is frozen)
// (dt / m and dt / I come in as arrays: XLA computes them once, outside the stepped loop, as its own
// simplifier did for the jnp update; here they would be two divisions per particle and step)
//   rebuild when max_i |x'_i - x_ref,i|^2 > (skin / 2)^2   (z by its nearest image when periodic)
//   bad = the first particle whose v', w' or x' is not finite or whose x' left the domain, and which
//         (Engine.bad_code: velocity, then spin, then position, then outside), or -1
// The check was a dozen small XLA loops per step after the call (a twentieth of the paper-size drum's
// step on one thread, all of it serial on two); here it rides in the trigger's vector loop.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "parallel.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// bits of the `flags` attribute (kernels.py, LEAPFROG_*)
constexpr int64_t LF_SPIN = 1, LF_WALLS = 2, LF_GRAVITY = 4, LF_FROZEN = 8, LF_PERIODIC = 16;

template <typename T>
struct Member {
  int64_t N, W;
  const T *x, *v, *om, *ap, *aw, *m, *km, *kI, *ref, *g;
  const int32_t* spin_free;
  T dt, L, limit;
  // the domain (kernels.py, leapfrog_kernel): cylinder: rho > rlim, z < zlo or z > zhi (+-inf without caps);
  // box: any coordinate below lo or above hi
  bool cylinder;
  T rlim, zlo, zhi, lo[3], hi[3];
  T *xo, *vo, *oo;
  int32_t *need, *bad;
};

// a value is finite when its magnitude is at most the largest finite one (false for NaN and inf; vectorises)
template <typename T>
inline bool finite(T x) { return std::abs(x) <= std::numeric_limits<T>::max(); }

// whether a position is inside the domain by the check's tolerance (a non-finite one is not: a NaN fails every
// comparison, an inf exceeds a bound); `&`, not `&&`, so that the loop calling it vectorises
template <typename T, bool CYL>
inline int32_t inside(const Member<T>& a, T x0, T x1, T x2) {
  if (CYL) return int32_t(std::sqrt(x0 * x0 + x1 * x1) <= a.rlim) & int32_t(x2 >= a.zlo) & int32_t(x2 <= a.zhi);
  return int32_t(x0 >= a.lo[0]) & int32_t(x0 <= a.hi[0]) & int32_t(x1 >= a.lo[1]) & int32_t(x1 <= a.hi[1]) &
         int32_t(x2 >= a.lo[2]) & int32_t(x2 <= a.hi[2]);
}

// which quantity of particle i went bad, in Engine.bad_code's order (1 velocity, 2 spin, 0 position,
// 3 outside), or -1
template <typename T, bool SPIN>
inline int32_t bad_quantity(const Member<T>& a, int64_t i) {
  const T* x = a.xo + 3 * i;
  const T* v = a.vo + 3 * i;
  if (!(finite(v[0]) && finite(v[1]) && finite(v[2]))) return 1;
  if (SPIN) {
    const T* o = a.oo + 3 * i;
    if (!(finite(o[0]) && finite(o[1]) && finite(o[2]))) return 2;
  }
  if (!(finite(x[0]) && finite(x[1]) && finite(x[2]))) return 0;
  const int32_t in = a.cylinder ? inside<T, true>(a, x[0], x[1], x[2]) : inside<T, false>(a, x[0], x[1], x[2]);
  return in ? -1 : 3;
}

// jnp.mod's result for a positive period: the remainder with the divisor's sign (fmod is exact)
template <typename T>
inline T wrap(T z, T L) {
  T r = std::fmod(z, L);
  if (r != T(0) && ((r < T(0)) != (L < T(0)))) r += L;
  return r;
}

// The trigger, as jnp.max(r2) > limit, over the new positions: a NaN anywhere makes the maximum NaN, which is
// not above the limit, so the answer is "no NaN, and some r2 above the limit".  Or-ed flags carry no dependence
// from one particle to the next (the running maximum in the update's loop, a compare-and-branch chain, was two
// fifths of that loop's samples), so the loop vectorises.  The step's check rides in the same loop: one more
// or-ed flag, a particle not inside the domain or with a non-finite velocity or spin, combined with `&`, not
// `&&`: short-circuits were branches that kept the loop scalar (the check alone cost as much as the XLA loops
// it replaced).
template <typename T, bool SPIN, bool PERIODIC, bool CYL>
void trigger_check(const Member<T>& a, int64_t i0, int64_t i1, int32_t& over_out, int32_t& nan_out,
                   int32_t& bad_out) {
  const T* __restrict xo = a.xo;
  const T* __restrict ref = a.ref;
  const T* __restrict vo = a.vo;
  const T* __restrict oo = a.oo;
  const T limit = a.limit, L = a.L;
  int32_t over = 0, any_nan = 0, bad = 0;
  for (int64_t i = i0; i < i1; ++i) {
    T d[3];
    for (int c = 0; c < 3; ++c) d[c] = xo[3 * i + c] - ref[3 * i + c];
    if (PERIODIC) d[2] = d[2] - L * std::nearbyint(d[2] / L);
    const T r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    over |= int32_t(r2 > limit);
    any_nan |= int32_t(r2 != r2);
    int32_t ok = inside<T, CYL>(a, xo[3 * i], xo[3 * i + 1], xo[3 * i + 2]);
    ok &= int32_t(finite(vo[3 * i])) & int32_t(finite(vo[3 * i + 1])) & int32_t(finite(vo[3 * i + 2]));
    if (SPIN) ok &= int32_t(finite(oo[3 * i])) & int32_t(finite(oo[3 * i + 1])) & int32_t(finite(oo[3 * i + 2]));
    bad |= ok ^ 1;
  }
  over_out |= over;
  nan_out |= any_nan;
  bad_out = bad;
}

// The outputs may be the inputs' own buffers (kernels.py aliases x, v and omega): particle i's values are
// all read before its new ones are written, and no particle reads another's.
// Particles [i0, i1); the trigger's two flags are or-ed into over and any_nan, and the chunk's first bad
// particle and its quantity (-1, -1 where none) are bad_p and bad_q (a split of the particles between threads
// changes no value: each particle's update is its own, "or" does not care for order, and ranges takes the
// lowest chunk's first).
template <typename T, bool SPIN, bool WALLS, bool GRAV, bool FROZEN, bool PERIODIC>
void member(const Member<T>& a, int64_t i0, int64_t i1, int32_t& over_out, int32_t& nan_out, int32_t& bad_p,
            int32_t& bad_q) {
#pragma GCC ivdep
  for (int64_t i = i0; i < i1; ++i) {
    const T* pa = a.ap + a.W * i;
    const T* wa = a.aw + a.W * i;
    const T mi = a.m[i], km = a.km[i];
    T xn[3];
    for (int c = 0; c < 3; ++c) {
      T F = pa[c];
      if (WALLS) F = F + wa[c];
      if (GRAV) F = F + mi * a.g[c];
      const T vn = a.v[3 * i + c] + F * km;
      a.vo[3 * i + c] = vn;
      xn[c] = a.x[3 * i + c] + a.dt * vn;
    }
    if (PERIODIC) xn[2] = wrap(xn[2], a.L);
    for (int c = 0; c < 3; ++c) a.xo[3 * i + c] = xn[c];
    if (SPIN) {
      const bool free = !FROZEN || a.spin_free[i] != 0;
      const T kI = a.kI[i];
      for (int c = 0; c < 3; ++c) {
        T Tq = pa[3 + c];
        if (WALLS) Tq = Tq + wa[3 + c];
        const T o = a.om[3 * i + c];
        a.oo[3 * i + c] = free ? o + Tq * kI : o;
      }
    }
  }
  // The trigger and the check in their own loop over the new values, in the kind of domain's instance
  int32_t bad = 0;
  if (a.cylinder) trigger_check<T, SPIN, PERIODIC, true>(a, i0, i1, over_out, nan_out, bad);
  else trigger_check<T, SPIN, PERIODIC, false>(a, i0, i1, over_out, nan_out, bad);
  bad_p = -1;
  bad_q = -1;
  if (bad) {
    for (int64_t i = i0; i < i1; ++i) {
      const int32_t q = bad_quantity<T, SPIN>(a, i);
      if (q >= 0) { bad_p = int32_t(i); bad_q = q; break; }
    }
  }
}

// The particles in fixed chunks of CHUNK_N (at most MAX_CHUNKS), set by N alone, run on as many threads as
// there are: the same particles meet the same code (the trigger's vector body or its remainder) whatever
// the thread count, so the bits never depend on it.  On the paper-size drum the update alone on one thread
// was a serial twentieth of a two-thread step; the twins (under CHUNK_N particles) stay one chunk.
constexpr int64_t CHUNK_N = 4096, MAX_CHUNKS = 16;

template <typename T, bool SPIN, bool WALLS, bool GRAV, bool FROZEN, bool PERIODIC>
void ranges(const Member<T>& a, ffi::ThreadPool& pool, int64_t threads) {
  const int64_t nc = std::min<int64_t>(MAX_CHUNKS, std::max<int64_t>(1, (a.N + CHUNK_N - 1) / CHUNK_N));
  const int64_t part = std::max<int64_t>(CHUNK_N, (a.N + nc - 1) / nc);
  const int64_t nt = std::min<int64_t>(nc, std::max<int64_t>(1, threads));
  int32_t over[MAX_CHUNKS] = {0}, bad[MAX_CHUNKS] = {0}, bp[MAX_CHUNKS], bq[MAX_CHUNKS];
  jaxgran::parallel_chunks(pool, int(nc), int(nt - 1), [&](int r) {
    member<T, SPIN, WALLS, GRAV, FROZEN, PERIODIC>(a, std::min(a.N, r * part), std::min(a.N, (r + 1) * part),
                                                    over[r], bad[r], bp[r], bq[r]);
  });
  int32_t o = 0, n = 0;
  for (int64_t r = 0; r < nc; ++r) { o |= over[r]; n |= bad[r]; }
  a.need[0] = o & (n ^ 1);
  // the first bad particle: the lowest chunk that has one holds the lowest index
  a.bad[0] = -1;
  a.bad[1] = -1;
  for (int64_t r = 0; r < nc; ++r)
    if (bp[r] >= 0) { a.bad[0] = bp[r]; a.bad[1] = bq[r]; break; }
}

template <typename T, bool SPIN, bool WALLS, bool GRAV, bool FROZEN>
void d4(const Member<T>& a, ffi::ThreadPool& pool, int64_t nt, bool periodic) {
  if (periodic) ranges<T, SPIN, WALLS, GRAV, FROZEN, true>(a, pool, nt);
  else ranges<T, SPIN, WALLS, GRAV, FROZEN, false>(a, pool, nt);
}
template <typename T, bool SPIN, bool WALLS, bool GRAV>
void d3(const Member<T>& a, ffi::ThreadPool& pool, int64_t nt, bool frozen, bool periodic) {
  if (frozen && SPIN) d4<T, SPIN, WALLS, GRAV, SPIN>(a, pool, nt, periodic);
  else d4<T, SPIN, WALLS, GRAV, false>(a, pool, nt, periodic);
}
template <typename T, bool SPIN, bool WALLS>
void d2(const Member<T>& a, ffi::ThreadPool& pool, int64_t nt, bool grav, bool frozen, bool periodic) {
  if (grav) d3<T, SPIN, WALLS, true>(a, pool, nt, frozen, periodic);
  else d3<T, SPIN, WALLS, false>(a, pool, nt, frozen, periodic);
}
template <typename T, bool SPIN>
void d1(const Member<T>& a, ffi::ThreadPool& pool, int64_t nt, bool walls, bool grav, bool frozen, bool periodic) {
  if (walls) d2<T, SPIN, true>(a, pool, nt, grav, frozen, periodic);
  else d2<T, SPIN, false>(a, pool, nt, grav, frozen, periodic);
}

template <ffi::DataType DT>
ffi::Error Leapfrog(ffi::ThreadPool pool, ffi::Buffer<DT> x, ffi::Buffer<DT> v, ffi::Buffer<DT> om,
                    ffi::Buffer<DT> ap, ffi::Buffer<DT> aw, ffi::Buffer<DT> mass, ffi::Buffer<DT> dt_m,
                    ffi::Buffer<DT> dt_inertia,
                    ffi::Buffer<ffi::S32> spin_free, ffi::Buffer<DT> ref, ffi::Buffer<DT> scal,
                    ffi::Buffer<DT> dom, ffi::ResultBuffer<DT> xo, ffi::ResultBuffer<DT> vo,
                    ffi::ResultBuffer<DT> oo, ffi::ResultBuffer<ffi::S32> need, ffi::ResultBuffer<ffi::S32> bad,
                    int64_t flags, int64_t threads) {
  using T = ffi::NativeType<DT>;
  const bool spin = flags & LF_SPIN, walls = flags & LF_WALLS, grav = flags & LF_GRAVITY,
             frozen = flags & LF_FROZEN, periodic = flags & LF_PERIODIC;
  const int64_t B = jaxgran::batch_size(x.dimensions(), 2);
  if (B < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position must be (N, 3) (or (..., N, 3) batched)");
  const int64_t N = mass.element_count() / B, W = spin ? 6 : 3;
  if (x.element_count() != size_t(3 * N * B) || v.element_count() != size_t(3 * N * B) ||
      ref.element_count() != size_t(3 * N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "position, velocity, ref_position must be (N, 3)");
  if (ap.element_count() != size_t(W * N * B) || (walls && aw.element_count() != size_t(W * N * B)))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "the accumulators must be (N, 6) with spin, else (N, 3)");
  if (dt_m.element_count() != size_t(N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "dt / mass must be (N,)");
  if (spin && (om.element_count() != size_t(3 * N * B) || dt_inertia.element_count() != size_t(N * B)))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "omega must be (N, 3) and dt / inertia (N,)");
  if (frozen && spin_free.element_count() != size_t(N * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "spin_free must be (N,)");
  if (scal.element_count() != size_t(6 * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "scalars must be (dt, L, limit, g_x, g_y, g_z)");
  if (dom.element_count() != size_t(10 * B) || bad->element_count() != size_t(2 * B))
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "the domain must be (cylinder, rlim, zlo, zhi, lo[3], hi[3]) and bad (2,)");
  const int64_t nom = om.element_count() / B, naw = aw.element_count() / B, nin = dt_inertia.element_count() / B,
                nfr = spin_free.element_count() / B, noo = oo->element_count() / B;
  // the members one after another, each in fixed chunks shared by the threads (ranges)
  const int64_t nt = jaxgran::thread_count(pool, threads);
  for (int64_t b = 0; b < B; ++b) {
    Member<T> a;
    a.N = N; a.W = W;
    a.x = x.typed_data() + 3 * N * b; a.v = v.typed_data() + 3 * N * b; a.om = om.typed_data() + nom * b;
    a.ap = ap.typed_data() + W * N * b; a.aw = aw.typed_data() + naw * b;
    a.m = mass.typed_data() + N * b; a.km = dt_m.typed_data() + N * b; a.kI = dt_inertia.typed_data() + nin * b;
    a.spin_free = spin_free.typed_data() + nfr * b; a.ref = ref.typed_data() + 3 * N * b;
    const T* s = scal.typed_data() + 6 * b;
    a.dt = s[0]; a.L = s[1]; a.limit = s[2]; a.g = s + 3;
    a.xo = xo->typed_data() + 3 * N * b; a.vo = vo->typed_data() + 3 * N * b; a.oo = oo->typed_data() + noo * b;
    a.need = need->typed_data() + b;
    a.bad = bad->typed_data() + 2 * b;
    const T* d = dom.typed_data() + 10 * b;
    a.cylinder = d[0] != T(0); a.rlim = d[1]; a.zlo = d[2]; a.zhi = d[3];
    for (int c = 0; c < 3; ++c) { a.lo[c] = d[4 + c]; a.hi[c] = d[7 + c]; }
    if (spin) d1<T, true>(a, pool, nt, walls, grav, frozen, periodic);
    else d1<T, false>(a, pool, nt, walls, grav, frozen, periodic);
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXGRAN_BIND(DT)                                                                          \
  ffi::Ffi::Bind()                                                                                \
      .Ctx<ffi::ThreadPool>()                                                                     \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<ffi::S32>>() \
      .Ret<ffi::Buffer<ffi::S32>>()                                                               \
      .Attr<int64_t>("flags").Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_leapfrog_f32, Leapfrog<ffi::F32>, JAXGRAN_BIND(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxgran_leapfrog_f64, Leapfrog<ffi::F64>, JAXGRAN_BIND(ffi::F64));
